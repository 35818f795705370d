"""The paper's scenarios: its table and the spec's reference values (paper-spec section 11), and the same
metrics of an analysed log, so that a run's report can stand beside them (`ground log report`).

Metrics as in scripts/paper_metrics.py: e = reference - actual; e_max = max |e| and RMS on [0, 20] s; z
steady-state error = mean e_z over the last 5 s; force errors on [t_contact + 2 s, 20 s]; lengths in mm,
forces in N. scripts/paper_metrics.py and scripts/paper_sitl.py import these from here.
"""

from __future__ import annotations

import math

#: scenario name (--scenario) -> the tables' key
SCENARIO_SIM = {"paper-sim1": "sim1", "paper-sim2": "sim2", "paper-sim3": "sim3"}

#: The paper's own table and the spec's reference implementation (paper-spec section 11), mm.
PAPER_TABLE = {
    "sim1": {
        "NTSM": {"ex_max_mm": 107.2, "ex_rms_mm": 20.5, "ey_max_mm": 23.0, "ey_rms_mm": 14.7},
        "NTSM+DOB": {
            "ex_max_mm": 106.7,
            "ex_rms_mm": 19.9,
            "ey_max_mm": 22.9,
            "ey_rms_mm": 14.7,
            "ez_ss_mm": 0.0,
        },
    },
    "sim2": {
        "NTSM": {"ex_max_mm": 179.5, "ex_rms_mm": 84.5, "ey_max_mm": 144.7, "ey_rms_mm": 29.3},
        "NTSM+DOB": {
            "ex_max_mm": 86.0,
            "ex_rms_mm": 27.3,
            "ey_max_mm": 71.7,
            "ey_rms_mm": 12.8,
            "ez_ss_mm": 0.0,
        },
    },
    "sim3": {"NTSM": {}, "NTSM+DOB": {}},
}
SPEC_REFERENCE = {
    "sim1": {
        "NTSM": {
            "ex_max_mm": 73.0,
            "ex_rms_mm": 10.1,
            "ey_max_mm": 12.1,
            "ey_rms_mm": 2.0,
            "ez_ss_mm": 20.0,
            "ex_rms_ss_mm": 0.3,
        },
        "NTSM+DOB": {
            "ex_max_mm": 73.1,
            "ex_rms_mm": 9.9,
            "ey_max_mm": 11.7,
            "ey_rms_mm": 2.0,
            "ez_ss_mm": 0.0,
            "ex_rms_ss_mm": 0.4,
        },
    },
    "sim2": {
        "NTSM": {
            "ex_max_mm": 75.5,
            "ex_rms_mm": 40.3,
            "ey_max_mm": 12.3,
            "ey_rms_mm": 2.0,
            "ez_ss_mm": 16.0,
            "ex_rms_ss_mm": 36.4,
        },
        "NTSM+DOB": {
            "ex_max_mm": 75.4,
            "ex_rms_mm": 10.2,
            "ey_max_mm": 12.0,
            "ey_rms_mm": 2.0,
            "ez_ss_mm": 0.0,
            "ex_rms_ss_mm": 3.0,
        },
    },
    "sim3": {
        "NTSM": {"force_rms_err_n": 2.06},
        "NTSM+DOB": {
            "ex_max_mm": 1.3,
            "ey_max_mm": 15.5,
            "ez_ss_mm": 0.2,
            "force_rms_err_n": 0.087,
            "force_max_err_n": 0.40,
        },
    },
}


def metrics_from_analysis(an) -> dict[str, float]:
    """The paper-table metrics (mm, N) of a ground.logs Analysis of a sim.tlog."""
    nan = math.nan
    out = {k: nan for k in ("ex_max_mm", "ex_rms_mm", "ey_max_mm", "ey_rms_mm", "ez_ss_mm", "ex_rms_ss_mm",
                            "force_rms_err_n", "force_max_err_n", "t_contact_s", "force_mean_n", "force_peak_n")}
    ax = (an.tracking or {}).get("axes", {})
    if ax:
        out["ex_max_mm"] = 1e3 * ax["x"]["window"]["max_abs_m"]
        out["ex_rms_mm"] = 1e3 * ax["x"]["window"]["rms_m"]
        out["ey_max_mm"] = 1e3 * ax["y"]["window"]["max_abs_m"]
        out["ey_rms_mm"] = 1e3 * ax["y"]["window"]["rms_m"]
        out["ez_ss_mm"] = 1e3 * ax["z"]["steady_state"]["mean_m"]
        out["ex_rms_ss_mm"] = 1e3 * ax["x"]["steady_state"]["rms_m"]
    c = an.contact or {}
    w = c.get("after_transient")
    if w:
        out["force_rms_err_n"] = w["rms_n"]
        out["force_max_err_n"] = w["max_abs_n"]
        out["force_mean_n"] = w["mean_force_n"]
    if c.get("t_contact_s") is not None:
        out["t_contact_s"] = c["t_contact_s"]
        out["force_peak_n"] = c.get("force_peak_n", nan)
    return out


def variant_of(flight_params: dict | None) -> str:
    """'NTSM' when the run's observers were off (DOB_EN = 0), else 'NTSM+DOB'."""
    if flight_params and "DOB_EN" in flight_params and not float(flight_params["DOB_EN"]):
        return "NTSM"
    return "NTSM+DOB"


def comparison(scenario: str | None, variant: str, ours: dict) -> list[dict] | None:
    """Rows (metric, unit, ours, paper, spec) for a paper scenario, or None for another scenario."""
    sim = SCENARIO_SIM.get(scenario or "")
    if sim is None:
        return None
    paper = PAPER_TABLE.get(sim, {}).get(variant, {})
    spec = SPEC_REFERENCE.get(sim, {}).get(variant, {})
    rows = []
    for k in ("ex_max_mm", "ex_rms_mm", "ey_max_mm", "ey_rms_mm", "ez_ss_mm", "ex_rms_ss_mm", "force_rms_err_n",
              "force_max_err_n"):
        v = ours.get(k, math.nan)
        if k not in paper and k not in spec and not math.isfinite(v):
            continue
        unit = "mm" if k.endswith("_mm") else "N"
        rows.append({"metric": k.rsplit("_", 1)[0], "unit": unit, "ours": v, "paper": paper.get(k),
                     "spec": spec.get(k)})
    return rows
