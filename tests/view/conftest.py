"""Runs recorded by scripts/start_sitl.sh (paper-sim3, 8 simulated seconds at --speed 0: NTSM+DOB, and NTSM with
--param DOB_EN=0), shared by the view, export and figure tests of this folder."""

from __future__ import annotations

import pytest

from tests.system.procs import Procs


def _record(d, name: str, instance: int, *extra: str):
    procs = Procs()
    try:
        p = procs.start_sitl_sh("--instance", str(instance), "--speed", "0", "--scenario", "paper-sim3",
                                "--duration", "8", "--log-dir", str(d / name), "--headless", *extra,
                                log_path=d / f"{name}.out")
        assert p.wait(timeout=240) == 0, (d / f"{name}.out").read_text()
    finally:
        procs.stop_all()
    return d / name / "sim.tlog"


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("view_run"), "run", 63)


@pytest.fixture(scope="session")
def recorded_ntsm_run(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("view_run_ntsm"), "run", 66, "--param", "DOB_EN=0")
