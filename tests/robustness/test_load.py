"""Three ground stations at once plus a flood of 20,000 messages per second to the vehicle's GCS socket
during paper-sim1 in lockstep (--speed 0, instance 71): the controller's outputs in sim.tlog (every
HIL_ACTUATOR_CONTROLS and ODOMETRY payload) are identical to an undisturbed run of the same scenario.
The real-time factor with and without the load is measured by scripts/bench_load.py, not asserted here.
"""

from __future__ import annotations

import pytest

from tests.robustness.load import run_scenario

DURATION_S = 10.0  # long enough, at the lockstep's speed, for the flood to send well over 10,000 messages


@pytest.mark.slow
def test_flood_and_three_stations_leave_the_controller_outputs_identical(tmp_path):
    quiet = run_scenario(tmp_path, 71, "paper-sim1", DURATION_S, loaded=False, name="quiet")
    loud = run_scenario(tmp_path, 71, "paper-sim1", DURATION_S, loaded=True, name="loud")
    assert quiet["rc"] == 0, quiet["text"][-3000:]
    assert loud["rc"] == 0, loud["text"][-3000:]
    n = int(DURATION_S * 1000)
    assert len(quiet["act"]) == len(loud["act"]) == n
    assert len(quiet["odo"]) == len(loud["odo"]) == n
    first = next((k for k, (a, b) in enumerate(zip(quiet["act"], loud["act"], strict=True)) if a != b), None)
    assert first is None, f"HIL_ACTUATOR_CONTROLS differ from step {first}"
    assert quiet["odo"] == loud["odo"]
    assert loud["flood_messages"] > 10_000, loud["flood_messages"]
    assert all(h > 0 for h in loud["stations_heard"]), loud["stations_heard"]  # all three were served
    assert "Traceback" not in loud["text"]
