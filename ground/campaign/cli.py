"""`ground campaign run|replay|tune|summary`: Monte Carlo campaigns, parameter sweeps and gain tuning.

Exit codes: 0 done (replay: the same metrics to the bit), 1 runs failed their criteria (run) or a replay
differed, 2 bad arguments or a bad spec (nothing ran), 6 bad results file, 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from ground.campaign.spec import SpecError

EXIT_OK, EXIT_FAILED, EXIT_BAD_ARGS, EXIT_BAD_FILE, EXIT_INTERRUPTED = 0, 1, 2, 6, 130


def add_campaign_parser(sub) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser(
        "campaign",
        help="Monte Carlo campaigns, sweeps and gain tuning (run, replay, tune, summary)",
        description="Many runs from one TOML spec: scenarios in the in-process closed loop, missions through "
        "the real processes. The spec's format is in ground/campaign/spec.py (and README.md).",
        epilog="Exit codes: 0 done (replay: the same metrics to the bit), 1 some runs failed their criteria or "
        "are missing (run) or the replay differed, 2 bad spec or arguments (nothing ran), 6 bad results "
        "folder, 130 interrupted.",
        formatter_class=fmt,
    )
    csub = p.add_subparsers(dest="action", metavar="ACTION", required=True)

    def engine_args(q):
        q.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local worker processes (default: one per CPU)")  # fmt: skip
        q.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                       help="run on this Dask distributed scheduler instead of the local pool")  # fmt: skip
        q.add_argument("--quiet", action="store_true", help="no progress line on stderr")

    r = csub.add_parser("run", help="run (or resume) a campaign", formatter_class=fmt,
                        description="Run every run of SPEC not yet in OUT/runs.csv (so an interrupted campaign "
                        "resumes), then write OUT/runs.parquet and OUT/summary.html.")  # fmt: skip
    r.add_argument("spec", metavar="SPEC.toml")
    r.add_argument("--out", default=None, metavar="DIR", help="results folder (default campaigns/<spec name>)")
    r.add_argument("--keep-logs", choices=("all", "failures", "none"), default="failures",
                   help="which runs keep their sim.tlog in OUT/logs/ (default: failures)")  # fmt: skip
    r.add_argument("--limit", type=int, default=None, metavar="N", help="run at most N of the missing runs")
    engine_args(r)
    r.set_defaults(campaign_func=_cmd_run)

    rp = csub.add_parser("replay", help="replay one run bit for bit", formatter_class=fmt,
                         description="Run RUN_ID again from its seed and inputs (its row of RESULTS and "
                         "the campaign's spec.toml beside it); exit 0 when every metric is the same to the bit.")
    rp.add_argument("results", metavar="RESULTS", help="results folder, runs.csv or runs.parquet")
    rp.add_argument("run_id", type=int, metavar="RUN_ID")
    rp.add_argument("--log-dir", default=None, metavar="DIR", help="keep the replay's sim.tlog here")
    rp.add_argument("--json", action="store_true", dest="campaign_json", help="print the comparison as JSON")
    rp.set_defaults(campaign_func=_cmd_replay)

    t = csub.add_parser("tune", help="tune gains over Monte Carlo draws", formatter_class=fmt,
                        description="Minimise the [tune] cost of SPEC over its draws with scipy.optimize; "
                        "writes OUT/tuned.params (NAME VALUE) and OUT/tune.csv.")  # fmt: skip
    t.add_argument("spec", metavar="SPEC.toml")
    t.add_argument("--out", default=None, metavar="DIR", help="folder (default campaigns/<spec name>-tune)")
    engine_args(t)
    t.set_defaults(campaign_func=_cmd_tune)

    s = csub.add_parser("summary", help="write OUT/summary.html again from the results")
    s.add_argument("results", metavar="RESULTS", help="results folder or its runs.csv")
    s.set_defaults(campaign_func=_cmd_summary)


def load(spec_path: str):
    """The spec, checked against the simulator's keys, the parameters and `log analyze`'s metrics."""
    from ground.campaign import worker
    from ground.campaign.metrics import known_metric_paths
    from ground.campaign.spec import load_spec

    r = worker.runner()
    return load_spec(spec_path, r.known_sim_keys(), r.known_params(), known_metric_paths())


def _results_dir(path: str) -> tuple[str, str]:
    """(folder, table) of a results argument (folder, runs.csv or runs.parquet)."""
    from ground.campaign.store import RESULTS_CSV

    if os.path.isdir(path):
        return path, os.path.join(path, RESULTS_CSV)
    return os.path.dirname(os.path.abspath(path)), path


def _cmd_run(args) -> int:
    from ground.campaign.engine import run_campaign
    from ground.campaign.store import StoreError, write_parquet
    from ground.campaign.summary import write_summary

    try:
        spec = load(args.spec)
    except SpecError as e:
        print(f"campaign: bad spec: {e}", file=sys.stderr)
        return EXIT_BAD_ARGS
    out = args.out or os.path.join("campaigns", spec.name)
    try:
        res = run_campaign(spec, out, workers=args.workers, scheduler=args.scheduler, keep=args.keep_logs,
                           progress=not args.quiet, limit=args.limit)  # fmt: skip
    except SpecError as e:
        print(f"campaign: bad spec: {e}", file=sys.stderr)
        return EXIT_BAD_ARGS
    except StoreError as e:
        print(f"campaign: {e}", file=sys.stderr)
        return EXIT_BAD_FILE
    except KeyboardInterrupt:
        print(f"campaign: interrupted; `ground campaign run {args.spec} --out {out}` resumes", file=sys.stderr)
        return EXIT_INTERRUPTED
    pq = write_parquet(out, spec)
    html = write_summary(out, spec)
    from ground.campaign.store import RESULTS_CSV, load_table

    t = load_table(os.path.join(out, RESULTS_CSV), spec)
    n, k = len(t["run_id"]), sum(t["passed"])
    print(f"campaign {spec.name}: {n}/{res['runs']} runs in {out} ({res['ran']} now, {res['done_before']} before); "
          f"passed {k}/{n}; table {pq}; summary {html}")  # fmt: skip
    if n < res["runs"]:
        return EXIT_FAILED
    return EXIT_OK if k == n else EXIT_FAILED


def _same(a: float, b: float) -> bool:
    """Equal to the bit (NaN equals NaN)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return float(a).hex() == float(b).hex()


def replay(results: str, run_id: int, log_dir: str | None = None) -> dict:
    """Replay one run; {"run_id", "identical", "metrics": {label: [recorded, replayed]}, ...}."""
    from ground.campaign import worker
    from ground.campaign.sampling import build_runs, run_inputs
    from ground.campaign.spec import load_spec
    from ground.campaign.store import SPEC_COPY, StoreError, load_table, read_rows

    folder, table = _results_dir(results)
    spec_path = os.path.join(folder, SPEC_COPY)
    if not os.path.exists(table) or not os.path.exists(spec_path):
        raise StoreError(f"{results}: no campaign results here (need runs.csv and spec.toml)")
    r = worker.runner()
    spec = load_spec(spec_path, r.known_sim_keys(), r.known_params())
    rows = [x for x in read_rows(table) if int(x["run_id"]) == run_id]
    if not rows:
        raise StoreError(f"{table}: no run {run_id}")
    row = rows[0]
    t = load_table(table, spec)
    i = t["run_id"].index(run_id)
    inputs = json.loads(row["inputs"])
    # the row's inputs are the spec's line for this run (the table is rebuilt from the spec alone)
    line = next((x for x in build_runs(spec) if x["run_id"] == run_id), None)
    if line is None or run_inputs(spec, line) != inputs:
        raise StoreError(f"{table}: run {run_id}'s inputs are not those its spec gives")
    keep_dir = log_dir or os.path.join(folder, "replay", f"run-{run_id:06d}")
    task = {"run_id": run_id, "seed": int(row["seed"]), "values": line["values"], "inputs": inputs,
            "metrics": spec.metrics, "criteria": [(c.metric, c.min, c.max) for c in spec.criteria],
            "log_dir": keep_dir, "keep": "all" if log_dir else "none"}  # fmt: skip
    out = worker.execute(task)
    cmp = {k: [t[f"m.{k}"][i], out["metrics"][k]] for k in spec.metrics}
    identical = all(_same(a, b) for a, b in cmp.values()) and out["end"] == t["end"][i] and \
        bool(out["passed"]) == bool(t["passed"][i])
    return {"run_id": run_id, "identical": identical, "metrics": cmp, "end": [t["end"][i], out["end"]],
            "passed": [bool(t["passed"][i]), bool(out["passed"])], "log": out["log"]}  # fmt: skip


def _cmd_replay(args) -> int:
    from ground.campaign.store import StoreError

    try:
        res = replay(args.results, args.run_id, args.log_dir)
    except SpecError as e:
        print(f"campaign replay: bad spec: {e}", file=sys.stderr)
        return EXIT_BAD_ARGS
    except (StoreError, OSError, ValueError, KeyError) as e:
        print(f"campaign replay: {e}", file=sys.stderr)
        return EXIT_BAD_FILE
    if args.campaign_json:
        print(json.dumps(res, indent=2, default=repr))
    else:
        for k, (a, b) in res["metrics"].items():
            print(f"{k:24s} recorded {a!r:24s} replayed {b!r:24s} {'same' if _same(a, b) else 'DIFFERENT'}")
        print(f"run {res['run_id']}: {'identical to the bit' if res['identical'] else 'DIFFERENT'}"
              + (f"; log in {res['log']}" if res["log"] else ""))  # fmt: skip
    return EXIT_OK if res["identical"] else EXIT_FAILED


def _cmd_tune(args) -> int:
    from ground.campaign.tune import tune

    try:
        spec = load(args.spec)
        out = args.out or os.path.join("campaigns", spec.name + "-tune")
        res = tune(spec, out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet)
    except SpecError as e:
        print(f"campaign tune: bad spec: {e}", file=sys.stderr)
        return EXIT_BAD_ARGS
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    print(f"tuned gains (cost {res['cost']:.6g}, initial {res['initial_cost']:.6g}, {res['evaluations']} "
          f"evaluations): " + ", ".join(f"{k}={v:.6g}" for k, v in res["gains"].items())
          + f"; written to {res['params_file']}")  # fmt: skip
    return EXIT_OK


def _cmd_summary(args) -> int:
    from ground.campaign import worker
    from ground.campaign.spec import load_spec
    from ground.campaign.store import SPEC_COPY
    from ground.campaign.summary import write_summary

    folder, table = _results_dir(args.results)
    try:
        r = worker.runner()
        spec = load_spec(os.path.join(folder, SPEC_COPY), r.known_sim_keys(), r.known_params())
        print(write_summary(folder, spec, table))
    except SpecError as e:
        print(f"campaign summary: {e}", file=sys.stderr)
        return EXIT_BAD_FILE
    except (OSError, ValueError, KeyError) as e:
        print(f"campaign summary: {e}", file=sys.stderr)
        return EXIT_BAD_FILE
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ground")
    sub = ap.add_subparsers(dest="command", required=True)
    add_campaign_parser(sub)
    args = ap.parse_args(argv)
    return int(args.campaign_func(args))
