"""Metrics of the paper's tables (paper-spec section 10), as pure functions of logged time series.

Shared by scripts/reproduce_paper.py (in-process runs) and the log analysis of real SITL runs, so both
compute the same numbers from the same definitions:
    e = reference - actual; e_max = max |e| and RMS = sqrt(mean e^2) on the window [0, 20] s;
    z steady-state error = mean e_z over the last 5 s of the run;
    RMS_x ss = RMS of e_x over the last 5 s;
    force metrics on [t_contact + 2 s, 20 s], t_contact = first sample in contact.
All lengths in the returned dicts are in mm, forces in N.
"""

from __future__ import annotations

import math

import numpy as np

WINDOW_S = (0.0, 20.0)
SS_LAST_S = 5.0
FORCE_SETTLE_S = 2.0


def _mask(t_s: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (t_s >= lo - 1e-9) & (t_s <= hi + 1e-9)


def tracking_metrics(t_s, err_w_m, window_s=WINDOW_S, ss_last_s=SS_LAST_S) -> dict[str, float]:
    """t_s (N,), err_w_m (N, 3) = reference - actual position in world NWU, m."""
    t = np.asarray(t_s, dtype=float)
    e = np.asarray(err_w_m, dtype=float)
    w = _mask(t, *window_s)
    ss = t >= t[-1] - ss_last_s - 1e-9
    out = {
        "ex_max_mm": 1e3 * float(np.max(np.abs(e[w, 0]))),
        "ex_rms_mm": 1e3 * float(np.sqrt(np.mean(e[w, 0] ** 2))),
        "ey_max_mm": 1e3 * float(np.max(np.abs(e[w, 1]))),
        "ey_rms_mm": 1e3 * float(np.sqrt(np.mean(e[w, 1] ** 2))),
        "ez_ss_mm": 1e3 * float(np.mean(e[ss, 2])),
        "ex_rms_ss_mm": 1e3 * float(np.sqrt(np.mean(e[ss, 0] ** 2))),
    }
    return out


def force_metrics(
    t_s, force_n, force_target_n, in_contact, window_end_s=WINDOW_S[1], settle_s=FORCE_SETTLE_S
) -> dict[str, float]:
    """Contact-force errors (target - measured normal force, N) on [t_contact + settle_s, window_end_s].

    NaN metrics when the tip never touched."""
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(force_n, dtype=float)
    fd = np.broadcast_to(np.asarray(force_target_n, dtype=float), f.shape)
    c = np.asarray(in_contact).astype(bool)
    if not c.any():
        return {
            "t_contact_s": math.nan,
            "force_rms_err_n": math.nan,
            "force_max_err_n": math.nan,
            "force_mean_n": math.nan,
            "force_peak_n": math.nan,
        }
    t_c = float(t[np.argmax(c)])
    w = _mask(t, t_c + settle_s, window_end_s)
    err = fd[w] - f[w]
    return {
        "t_contact_s": t_c,
        "force_rms_err_n": float(np.sqrt(np.mean(err**2))),
        "force_max_err_n": float(np.max(np.abs(err))),
        "force_mean_n": float(np.mean(f[w])),
        "force_peak_n": float(np.max(f[_mask(t, 0.0, window_end_s)])),
    }


# The paper's own table and the spec's reference implementation (paper-spec section 11) live with the log
# analysis, which compares a run's log with them (`ground log report`): one copy.
from ground.logs.paper import PAPER_TABLE, SPEC_REFERENCE  # noqa: E402, F401
