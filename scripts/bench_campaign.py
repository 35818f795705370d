#!/usr/bin/env python3
"""Benchmark of `ground campaign run`: Sim 3 runs (20 s simulated each) with +-10 % mass, +-20 % friction,
random 1-cosine gusts (north and west peak, start, duration) and the `ideal` sensor profile (`lab` does not
exist yet), in the in-process closed loop; metrics from `log analyze` on each run's records.

Prints, as medians:
- the campaign: --runs runs (default 1000) on --workers processes (default 2), from the spec to the last
  row, including the pool's start (spawn, imports, numba's cache). With --runs below 1000 the figure for
  1000 is extrapolated from the measured time per run (stated as such);
- parallel efficiency: the same --eff-runs runs on 1 worker and on 2, alternated --repeats times, each on a
  pool already started and warmed (what a long campaign runs at): efficiency = t1 / (2 t2).

    .venv/bin/python scripts/bench_campaign.py                       # the full 1000-run campaign
    .venv/bin/python scripts/bench_campaign.py --runs 200 --eff-runs 40 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import statistics
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SPEC = ROOT / "ground" / "campaign" / "specs" / "sim3_robustness.toml"


def _spec(runs: int, seed: int, tmp: str):
    from ground.campaign.cli import load

    text = SPEC.read_text().replace("runs = 1000", f"runs = {runs}").replace("seed = 1\n", f"seed = {seed}\n")
    p = os.path.join(tmp, f"spec-{runs}-{seed}.toml")
    with open(p, "w") as fh:
        fh.write(text)
    return load(p)


def campaign_wall(runs: int, workers: int, tmp: str, out_dir: str | None) -> dict:
    from ground.campaign.engine import run_campaign
    from ground.campaign.store import write_parquet
    from ground.campaign.summary import write_summary

    t0 = time.perf_counter()
    spec = _spec(runs, 1, tmp)
    out = out_dir or os.path.join(tmp, f"full-{runs}")
    res = run_campaign(spec, out, workers=workers, keep="failures", progress=True)
    wall = time.perf_counter() - t0
    if out_dir:
        write_parquet(out, spec)
        write_summary(out, spec)
    walls = [r["wall_s"] for r in res["rows"]]
    return {"runs": res["ran"], "passed": res["passed"], "wall_s": wall, "run_wall_median_s": statistics.median(walls)}


def throughput(engine, runs: int, seed: int, tmp: str) -> tuple[float, float]:
    """(wall seconds, the workers' CPU seconds) for `runs` runs on an open, warm engine."""
    from ground.campaign.engine import run_campaign

    spec = _spec(runs, seed, tmp)
    out = os.path.join(tmp, f"eff-{seed}")
    t0 = time.perf_counter()
    res = run_campaign(spec, out, keep="none", progress=False, engine=engine)
    dt = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    return dt, sum(r["cpu_s"] for r in res["rows"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs of the campaign (default 1000)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--eff-runs", type=int, default=40, help="runs per efficiency measurement (default 40)")
    ap.add_argument("--repeats", type=int, default=3, help="alternated 1-worker / 2-worker measurements")
    ap.add_argument("--skip-campaign", action="store_true", help="only the efficiency measurement")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="keep the campaign's results folder (table, summary, failed runs' logs) here")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from ground.campaign.engine import open_engine

    out: dict = {"cpus": len(os.sched_getaffinity(0)), "load_avg_at_start": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        if not args.skip_campaign:
            c = campaign_wall(args.runs, args.workers, tmp, args.out)
            out["campaign"] = c
            per_run = c["wall_s"] / c["runs"]
            out["campaign"]["extrapolated_1000_runs_s"] = None if args.runs == 1000 else per_run * 1000
        e1 = open_engine(workers=1)
        e2 = open_engine(workers=2)
        try:
            throughput(e1, 2, 99, tmp)  # both pools started and warmed before timing
            throughput(e2, 4, 98, tmp)
            t1, t2, c1, c2 = [], [], [], []
            for k in range(args.repeats):
                w, c = throughput(e1, args.eff_runs, 100 + k, tmp)
                t1.append(w)
                c1.append(c)
                w, c = throughput(e2, args.eff_runs, 100 + k, tmp)
                t2.append(w)
                c2.append(c)
                print(f"repeat {k}: 1 worker {t1[-1]:.2f} s (CPU {c1[-1]:.2f} s), 2 workers {t2[-1]:.2f} s "
                      f"(CPU {c2[-1]:.2f} s)", file=sys.stderr)  # fmt: skip
        finally:
            e1.close()
            e2.close()
        m1, m2 = statistics.median(t1), statistics.median(t2)
        out["efficiency"] = {"runs": args.eff_runs, "t1_s": t1, "t2_s": t2, "t1_median_s": m1, "t2_median_s": m2,
                             "speedup": m1 / m2, "efficiency": m1 / (2 * m2),
                             "cpu1_s": c1, "cpu2_s": c2,
                             # CPU seconds the workers got per wall second (2.0 = both cores all the time)
                             "cpu_share_1": statistics.median(c / t for c, t in zip(c1, t1, strict=True)),
                             "cpu_share_2": statistics.median(c / t for c, t in zip(c2, t2, strict=True)),
                             # CPU seconds per run on 2 workers over 1 (1.0 = no interference between them)
                             "cpu_per_run_ratio": statistics.median(c2) / statistics.median(c1)}  # fmt: skip
    out["load_avg_at_end"] = os.getloadavg()
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        if "campaign" in out:
            c = out["campaign"]
            print(f"campaign: {c['runs']} Sim3 runs on {args.workers} workers in {c['wall_s']:.1f} s "
                  f"(median run {c['run_wall_median_s']:.3f} s; {c['passed']} passed)")  # fmt: skip
            if c["extrapolated_1000_runs_s"] is not None:
                print(f"  extrapolated to 1000 runs: {c['extrapolated_1000_runs_s']:.0f} s (target <= 300 s)")
        e = out["efficiency"]
        print(f"parallel efficiency ({e['runs']} runs, medians of {args.repeats} alternated): 1 worker "
              f"{e['t1_median_s']:.2f} s, 2 workers {e['t2_median_s']:.2f} s: speedup {e['speedup']:.2f}, "
              f"efficiency {100 * e['efficiency']:.0f} % (target >= 85 %)")  # fmt: skip
        print(f"  the workers got {e['cpu_share_1']:.2f} CPU (1 worker) and {e['cpu_share_2']:.2f} CPUs (2 workers) "
              f"per wall second; CPU per run on 2 workers / on 1: {e['cpu_per_run_ratio']:.2f}")  # fmt: skip
        print(f"load average at start {out['load_avg_at_start'][0]:.1f}, at end {out['load_avg_at_end'][0]:.1f} "
              f"on {out['cpus']} CPUs (shared with other sessions)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
