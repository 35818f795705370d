"""The paper's metrics from a real SITL run's sim.tlog (through ground.logs) equal the in-process run's.

Positions, forces and the force target reach both computations as the same float32 values; the only
difference is the position reference, float64 in the in-process loop and float32 in CONTROLLER_STATUS,
which moves a metric by at most the float32 spacing of the reference (below 1e-4 mm here)."""

from __future__ import annotations

import math

import paper_sitl
import pytest
import reproduce_paper


@pytest.mark.parametrize(("sim", "variant", "duration"), [("sim3", "NTSM+DOB", 5.0), ("sim1", "NTSM", 3.0)])
def test_log_metrics_equal_in_process_metrics(tmp_path, sim, variant, duration):
    got = paper_sitl.run_sitl_one(sim, variant, duration, instance=61, log_dir=tmp_path / "run")
    ref = reproduce_paper.run_one(sim, variant, duration)
    for key, value in got.items():
        want = ref[key]
        if math.isnan(want):
            assert math.isnan(value), key
        else:
            assert value == pytest.approx(want, abs=1e-4, rel=1e-6), key
    if sim == "sim3":
        assert got["force_rms_err_n"] > 0  # the force metrics were computed from the log, not skipped
