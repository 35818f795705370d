"""The suite's own set-up (tests/conftest.py): which tests count as tests of the processes."""

from __future__ import annotations

import pathlib
import re

from tests import conftest

TESTS = pathlib.Path(__file__).resolve().parent
FIXED_PORT = re.compile(r"ids\.sim_port\(|ids\.api_port\(|ids\.GCS_PORT|start_sitl")


def test_every_test_file_that_binds_an_instance_port_is_a_process_test():
    """Without a network namespace per worker, the tests that bind an instance's fixed ports must share one
    worker (xdist group "processes"): each such file outside PROCESS_DIRS is listed in PROCESS_FILES."""
    found = set()
    for f in TESTS.rglob("test_*.py"):
        rel = f.relative_to(TESTS)
        if len(rel.parts) > 1 and rel.parts[0] not in conftest.PROCESS_DIRS and FIXED_PORT.search(f.read_text()):
            found.add(rel.as_posix())
    assert found == set(conftest.PROCESS_FILES)
