"""The step period is defined once (protocol.ids.SIM_STEP_US): a simulator configured to step at another
period is refused by the flight stack, through the real processes, with a clear error and before any tick
runs at the wrong period."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.params import ParamStore
from flightstack.scheduler import Scheduler, StepPeriodError
from sitl.params import load_sim_config
from sitl.plant import Plant
from tests.system.procs import Procs, read_log, wait_exit


@pytest.fixture
def procs():
    p = Procs()
    yield p
    p.stop_all()


def test_a_simulator_stepping_at_another_period_is_refused(procs, tmp_path):
    out = tmp_path / "out.txt"
    p = procs.start_sitl_sh("--instance", "64", "--speed", "0", "--duration", "2", "--scenario", "paper-sim1",
                            "--log-dir", str(tmp_path / "run"), "--sim-set", "integrator.dt_us=2000", log_path=out)
    rc = wait_exit(p, 120)
    text = read_log(out)
    assert rc == 1, text[-3000:]
    assert "the simulator steps every 2000 us" in text and "integrator.dt_us must be 1000" in text, text[-3000:]
    assert "Traceback" not in text
    assert "run ended after 1 ticks" in text  # t = 0 only: nothing ran at the wrong period


def test_the_default_period_flies(procs, tmp_path):
    out = tmp_path / "out.txt"
    p = procs.start_sitl_sh("--instance", "64", "--speed", "0", "--duration", "0.5", "--scenario", "paper-sim1",
                            "--log-dir", str(tmp_path / "run"), "--sim-set", "integrator.dt_us=1000", log_path=out)
    assert wait_exit(p, 120) == 0, read_log(out)[-3000:]


def test_the_in_process_closed_loop_refuses_another_period_too():
    from closed_loop import ClosedLoop

    plant = Plant(load_sim_config(overrides=["integrator.dt_us=500"]), np.random.default_rng(0))
    with pytest.raises(StepPeriodError, match="steps every 500 us"):
        ClosedLoop(plant, Scheduler(ParamStore()))
    assert load_sim_config().integrator.dt_us == 1000
