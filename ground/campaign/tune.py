"""Gain tuning over Monte Carlo draws: minimise a weighted cost of campaign metrics with scipy.optimize.

The spec's [tune] table names the gains (flight-stack parameters: NTSM lambda and eta, DOB K, admittance,
any other) with their search ranges, the cost (metric label = weight: cost = sum of weight x the metric's
mean over the draws; a draw that fails to give a metric costs PENALTY) and the number of draws. The draws
are the spec's [vary] quantities sampled `draws` times (the same draws for every candidate: common random
numbers, so the optimiser compares gains, not luck). The optimiser (Powell or Nelder-Mead, bounded) works in
coordinates scaled to [0, 1] per gain. Every evaluation is appended to OUT/tune.csv; the best gains go to
OUT/tuned.params in MAVProxy/QGC `NAME VALUE` form (`ground param load`, `start_sitl.sh --params`).
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import math
import os
import sys

import numpy as np

from ground.campaign.engine import check_runs, open_engine, tasks_for
from ground.campaign.sampling import build_runs
from ground.campaign.spec import CampaignSpec, SpecError

log = logging.getLogger(__name__)
PENALTY = 1e6
TUNED_PARAMS = "tuned.params"
TUNE_CSV = "tune.csv"


def cost_of(rows: list[dict], weights: dict[str, float]) -> float:
    """sum over the cost's metrics of weight x mean over the draws; PENALTY for each draw without the metric
    (or that failed to complete)."""
    total = 0.0
    for label, w in weights.items():
        vals = []
        for r in rows:
            v = r["metrics"].get(label, math.nan)
            vals.append(v if (math.isfinite(v) and r["end"] == "completed") else PENALTY)
        total += w * float(np.mean(vals))
    return total


def tune(spec: CampaignSpec, out_dir: str, workers: int | None = None, scheduler: str | None = None,
         progress: bool = True) -> dict:  # fmt: skip
    """Tune the spec's gains. Returns {"gains", "cost", "evaluations", "initial_cost", "params_file"}."""
    if spec.tune is None:
        raise SpecError(f"{spec.path}: no [tune] table")
    ts = spec.tune
    names = list(ts.gains)
    lo = np.array([ts.gains[n][0] for n in names])
    hi = np.array([ts.gains[n][1] for n in names])
    draws = build_runs(dataclasses.replace(spec, runs=ts.draws))
    os.makedirs(out_dir, exist_ok=True)
    # candidate gains are checked against the parameters' ranges at the box's corners before any run
    for corner in (lo, hi):
        probe = [dict(d, values={**d["values"], **{f"param.{n}": float(v) for n, v in zip(names, corner, strict=True)}})
                 for d in draws[:1]]  # fmt: skip
        check_runs(spec, probe)
    evals: list[tuple[list[float], float]] = []
    path_csv = os.path.join(out_dir, TUNE_CSV)
    fh = open(path_csv, "w", newline="", encoding="utf-8")  # noqa: SIM115
    w = csv.writer(fh)
    w.writerow(["evaluation", *names, "cost"])
    engine = open_engine(workers, scheduler, len(draws))

    def evaluate(u: np.ndarray) -> float:
        x = lo + np.clip(u, 0.0, 1.0) * (hi - lo)
        gains = {n: float(v) for n, v in zip(names, x, strict=True)}
        runs = [dict(d, values={**d["values"], **{f"param.{n}": v for n, v in gains.items()}}) for d in draws]
        tasks = tasks_for(spec, runs, os.path.join(out_dir, f"eval-{len(evals):04d}"), "none")
        rows = list(engine.rows(tasks))
        c = cost_of(rows, ts.cost)
        evals.append((list(x), c))
        w.writerow([len(evals) - 1, *[repr(v) for v in x], repr(c)])
        fh.flush()
        if progress:
            sys.stderr.write(f"tune: evaluation {len(evals)}/{ts.max_evals}: cost {c:.6g} at "
                             + ", ".join(f"{n}={v:.5g}" for n, v in gains.items()) + "\n")  # fmt: skip
        return c

    from scipy.optimize import minimize

    defaults = np.array([q if isinstance(q, int | float) else 0.5 for q in _defaults(names)], dtype=float)
    u0 = np.clip((defaults - lo) / (hi - lo), 0.0, 1.0)
    try:
        initial = evaluate(u0)
        res = minimize(evaluate, u0, method=ts.method, bounds=[(0.0, 1.0)] * len(names),
                       options={"maxfev": max(1, ts.max_evals - 1), "xtol": 1e-3, "ftol": 1e-6})  # fmt: skip
    finally:
        engine.close()
        fh.close()
    best_x, best_c = min(evals, key=lambda e: e[1])
    gains = {n: float(v) for n, v in zip(names, best_x, strict=True)}
    params_path = os.path.join(out_dir, TUNED_PARAMS)
    write_params(params_path, gains, f"tuned by ground campaign tune {spec.path}: cost {best_c:.6g} "
                 f"(initial {initial:.6g}) over {ts.draws} draws, {len(evals)} evaluations, {ts.method}")  # fmt: skip
    log.info("optimiser: %s", res.message)
    return {"gains": gains, "cost": best_c, "initial_cost": initial, "evaluations": len(evals),
            "params_file": params_path}  # fmt: skip


def _defaults(names: list[str]) -> list[float]:
    from ground.campaign import worker

    known = worker.runner().known_params()
    return [known[n] for n in names]


def write_params(path: str, gains: dict[str, float], comment: str) -> None:
    """MAVProxy/QGC `NAME VALUE` file (ground.commands.format_param_file: the one writer of the format)."""
    from ground.commands import Param, format_param_file
    from protocol.mav import mavutil

    real32 = mavutil.mavlink.MAV_PARAM_TYPE_REAL32
    params = {n: Param(n, v, real32, i) for i, (n, v) in enumerate(gains.items())}
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(f"# {comment}\n")
        fh.write(format_param_file(params))
