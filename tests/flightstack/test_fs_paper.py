"""The paper's Simulations 1-3 (paper-spec section 10) against the targets of issue 3.

Each run is 20 simulated seconds (the 0-20 s window every metric here needs); the z steady-state error
is the mean e_z over the last 5 s of that run (the spec uses the last 5 s of 30 s; the z error has
settled long before 15 s). Runs are shared between tests through a module-scoped cache.
"""

from __future__ import annotations

import closed_loop
import numpy as np
import paper_metrics as pm
import pytest

pytestmark = pytest.mark.slow

DURATION_S = 20.0
_cache: dict = {}


def _run(scenario: str, variant: str):
    key = (scenario, variant)
    if key not in _cache:
        log = closed_loop.build(scenario, variant).run(DURATION_S)
        m = pm.tracking_metrics(log.t_s, log.err_w_m)
        if log.in_contact.any():
            m.update(pm.force_metrics(log.t_s, log.force_n, log.force_target_n, log.in_contact))
        _cache[key] = (log, m)
    return _cache[key]


def test_sim1_z_offset_without_dob_and_its_removal():
    _, ntsm = _run("paper-sim1", "NTSM")
    log, dob = _run("paper-sim1", "NTSM+DOB")
    assert ntsm["ez_ss_mm"] == pytest.approx(20.0, abs=1.0)  # the spec's closed form
    assert abs(dob["ez_ss_mm"]) < 1.0
    ss = log.t_s >= DURATION_S - 5.0
    assert np.mean(log.dob_hat[ss, 2]) == pytest.approx(-(2.45 - 2.40) * 9.81, rel=0.01)
    # cross-check with the spec's reference implementation (section 11), loosely
    assert dob["ex_max_mm"] == pytest.approx(73.1, rel=0.05)
    assert dob["ey_rms_mm"] < 3.0


def test_sim2_dob_cuts_the_arm_induced_x_error():
    _, ntsm = _run("paper-sim2", "NTSM")
    _, dob = _run("paper-sim2", "NTSM+DOB")
    assert dob["ex_rms_mm"] <= 15.0
    assert dob["ex_rms_mm"] <= 0.5 * ntsm["ex_rms_mm"]
    assert dob["ey_rms_mm"] <= 3.0


def test_sim3_holds_4n_while_sliding():
    log, dob = _run("paper-sim3", "NTSM+DOB")
    assert dob["force_rms_err_n"] <= 0.1
    assert dob["t_contact_s"] < 0.5
    w = log.t_s > dob["t_contact_s"] + 2.0
    assert log.in_contact[w].all()
    # it does slide: y follows cos(0.5 t) over its full +-1 m
    assert np.ptp(log.pos_w_m[:, 1]) > 1.9
    assert np.max(np.abs(log.err_w_m[w, 1])) < 0.03
