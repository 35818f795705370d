"""Reproduce the paper's Simulations 1-3 (paper-spec section 10) with NTSM and NTSM+DOB.

Runs each scenario in the in-process closed loop (scripts/closed_loop.py: the sitl plant and the flight
stack exchanging sim-link frames), computes the metrics of scripts/paper_metrics.py and prints them beside
the paper's table and the spec's reference implementation (section 11). With --sitl each run goes through
the real processes (scripts/start_sitl.sh --speed 0) and the metrics come from its sim.tlog through the
log analysis of `ground log analyze` (scripts/paper_sitl.py).

    .venv/bin/python scripts/reproduce_paper.py            # table
    .venv/bin/python scripts/reproduce_paper.py --json     # {"sim1": {"NTSM": {...}, "NTSM+DOB": {...}}, ...}
    .venv/bin/python scripts/reproduce_paper.py --sitl     # through the real processes, metrics from sim.tlog
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
from concurrent.futures import ProcessPoolExecutor

HERE = pathlib.Path(__file__).resolve().parent
for _p in (HERE.parent, HERE):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import paper_metrics as pm  # noqa: E402

SIMS = {"sim1": "paper-sim1", "sim2": "paper-sim2", "sim3": "paper-sim3"}
VARIANTS = ("NTSM", "NTSM+DOB")
METRICS = (
    "ex_max_mm",
    "ex_rms_mm",
    "ey_max_mm",
    "ey_rms_mm",
    "ez_ss_mm",
    "force_rms_err_n",
    "force_max_err_n",
)
EXTRA = ("ex_rms_ss_mm", "t_contact_s", "force_mean_n", "force_peak_n", "dob_fz_ss_n", "lumped_fz_ss_n",
         "rtf")  # fmt: skip


def metrics_of_log(log, duration_s: float) -> dict[str, float]:
    """All metrics of one run (NaN where a metric does not apply)."""
    import numpy as np

    m = pm.tracking_metrics(log.t_s, log.err_w_m)
    if log.in_contact.any():
        m.update(pm.force_metrics(log.t_s, log.force_n, log.force_target_n, log.in_contact))
    else:
        m.update(
            {
                "force_rms_err_n": math.nan,
                "force_max_err_n": math.nan,
                "t_contact_s": math.nan,
                "force_mean_n": math.nan,
                "force_peak_n": math.nan,
            }
        )
    ss = log.t_s >= log.t_s[-1] - pm.SS_LAST_S
    m["dob_fz_ss_n"] = float(np.mean(log.dob_hat[ss, 2]))
    m["lumped_fz_ss_n"] = float(np.mean(log.lumped_force_w_n[ss, 2]))
    m["rtf"] = duration_s / log.wall_s if log.wall_s > 0 else math.nan
    return m


def run_one(sim: str, variant: str, duration_s: float = 30.0, params: dict | None = None) -> dict[str, float]:
    import closed_loop

    loop = closed_loop.build(SIMS[sim], variant, params)
    log = loop.run(duration_s)
    return metrics_of_log(log, duration_s)


def _run_args(a):
    return a[0], a[1], run_one(*a)


def run_all(duration_s: float = 30.0, jobs: int = 1, params: dict | None = None) -> dict:
    tasks = [(s, v, duration_s, params) for s in SIMS for v in VARIANTS]
    res: dict = {s: {} for s in SIMS}
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            for s, v, m in ex.map(_run_args, tasks):
                res[s][v] = m
    else:
        for t in tasks:
            s, v, m = _run_args(t)
            res[s][v] = m
    return res


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.3f}" if abs(v) < 1 else f"{v:.1f}"


def print_table(res: dict) -> None:
    cols = METRICS + ("ex_rms_ss_mm",)
    head = ["sim", "controller", "source"] + [c.replace("_mm", "").replace("_n", "") for c in cols]
    rows = []
    for sim in SIMS:
        for var in VARIANTS:
            for src, table in (("paper", pm.PAPER_TABLE), ("spec ref", pm.SPEC_REFERENCE), ("ours", res)):
                d = table.get(sim, {}).get(var, {})
                if src != "ours" and not d:
                    continue
                rows.append([sim, var, src] + [_fmt(d.get(c)) for c in cols])
    widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)))
    for r in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)))
    print("\nlengths in mm (e = reference - actual; max/RMS on 0-20 s, ez_ss = mean e_z over the last 5 s,")
    print("ex_rms_ss = RMS e_x over the last 5 s); force errors in N on [t_contact + 2 s, 20 s].")
    for sim in SIMS:
        d = res[sim].get("NTSM+DOB", {})
        if sim != "sim3":
            print(
                f"{sim} NTSM+DOB: DOB f_hat_z (last 5 s) {d.get('dob_fz_ss_n', math.nan):.4f} N, "
                f"simulator's lumped d_z {d.get('lumped_fz_ss_n', math.nan):.4f} N"
            )
        else:
            print(
                f"{sim} NTSM+DOB: first contact {d.get('t_contact_s', math.nan):.3f} s, peak "
                f"{d.get('force_peak_n', math.nan):.2f} N, mean {d.get('force_mean_n', math.nan):.3f} N"
            )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Reproduce the paper's Sim 1-3 with NTSM and NTSM+DOB.")
    ap.add_argument("--json", action="store_true", help="print one JSON object sim -> controller -> metric")
    ap.add_argument("--sitl", action="store_true", help="run through the real SITL processes")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run (spec: 30)")
    ap.add_argument("--jobs", type=int, default=1, help="parallel runs (processes)")
    ap.add_argument("--param", action="append", default=[], help="NAME=VALUE flight-stack parameter")
    ap.add_argument("--log-dir", default=None, help="with --sitl: keep each run's logs in a folder here")
    args = ap.parse_args(argv)
    params = {}
    for kv in args.param:
        k, _, v = kv.partition("=")
        params[k] = float(v)
    if args.sitl:
        if params:
            print("--param is not supported with --sitl (the scenarios' own parameters are used)", file=sys.stderr)
            return 2
        import paper_sitl

        try:
            res = paper_sitl.run_sitl_all(args.duration, args.log_dir)
        except (RuntimeError, OSError) as exc:
            print(f"--sitl: {exc}", file=sys.stderr)
            return 1
    else:
        res = run_all(args.duration, args.jobs, params or None)
    if args.json:
        out = {
            s: {
                v: {k: (None if math.isnan(res[s][v][k]) else round(res[s][v][k], 4)) for k in METRICS}
                for v in VARIANTS
            }
            for s in SIMS
        }
        print(json.dumps(out, indent=2))
    else:
        print_table(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
