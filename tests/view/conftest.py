"""A run recorded by scripts/start_sitl.sh (paper-sim3, 8 simulated seconds at --speed 0), shared by the view
and export tests of this folder."""

from __future__ import annotations

import pytest

from tests.system.procs import Procs


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("view_run")
    procs = Procs()
    try:
        p = procs.start_sitl_sh("--instance", "63", "--speed", "0", "--scenario", "paper-sim3", "--duration", "8",
                                "--log-dir", str(d / "run"), "--headless", log_path=d / "run.out")
        assert p.wait(timeout=240) == 0, (d / "run.out").read_text()
    finally:
        procs.stop_all()
    return d / "run" / "sim.tlog"
