"""One run of a campaign on a worker (a process of the local pool or a Dask worker).

The run itself is done by `scripts/campaign_runner.py` (which may import both the simulator and the flight
stack; ground may not, design.md section 4): this module puts the checkout's scripts/ folder on sys.path
and imports it by name, once per process. What comes back is turned into a results row here: the spec's
metrics picked from the `log analyze` output, the pass/fail criteria, the wall time.
"""

from __future__ import annotations

import logging
import math
import os
import pathlib
import shutil
import sys
import time

from ground.campaign.spec import Criterion

log = logging.getLogger(__name__)

ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
RUNNER_MODULE = "campaign_runner"
_runner = None
_instance: int | None = None  # this worker's SITL instance (ports 4560+N, 14540+N) for mission runs
INSTANCE_BASE = 1  # instance 0 stays free for the user's own start_sitl.sh


def set_instance(slot: int) -> None:
    """Give this worker process its own instance number (the local pool's initializer does)."""
    global _instance
    _instance = INSTANCE_BASE + int(slot)


def instance() -> int:
    """This worker's instance: its pool slot, or its Dask worker name when that is a number (LocalCluster
    names workers 0, 1, ...); runs on one worker never overlap, so no two live runs share ports."""
    if _instance is not None:
        return _instance
    try:
        from distributed import get_worker

        name = get_worker().name
        return INSTANCE_BASE + int(name)
    except (ImportError, ValueError, TypeError):
        return INSTANCE_BASE + os.getpid() % 100


def runner():
    """scripts/campaign_runner.py of this checkout (imported once per process)."""
    global _runner
    if _runner is None:
        for p in (ROOT, ROOT / "scripts"):
            if str(p) not in sys.path:
                sys.path.insert(0, str(p))
        import importlib

        _runner = importlib.import_module(RUNNER_MODULE)
    return _runner


def warm_up() -> str:
    """Load (or compile once into numba's cache) the kernels in this worker process."""
    runner().warm_up()
    return str(os.getpid())


def flatten(d, prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a nested dict as {"a.b.c": value} (booleans and lists left out)."""
    out: dict[str, float] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(flatten(v, f"{prefix}{k}."))
    elif isinstance(d, int | float) and not isinstance(d, bool):
        out[prefix[:-1]] = float(d)
    return out


def pick_metrics(analysis: dict, metrics: dict[str, str]) -> dict[str, float]:
    """label -> value of the spec's metrics (NaN where the analysis has no number there)."""
    out = {}
    for label, path in metrics.items():
        v = analysis
        for part in path.split("."):
            v = v.get(part) if isinstance(v, dict) else None
        out[label] = float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan
    return out


def execute(task: dict) -> dict:
    """Run one task and return its results row (never raises: a failure is a row with its reason).

    task: run_id, seed, values, inputs (runner inputs), metrics {label: path}, criteria [(label, min, max)],
    log_dir, keep ("all" | "failures" | "none")."""
    t0 = time.perf_counter()
    c0 = time.process_time()
    log_dir = task["log_dir"]
    end, metrics = "error", {k: math.nan for k in task["metrics"]}
    inputs = dict(task["inputs"])
    if inputs.get("kind") == "mission":
        inputs["instance"] = instance()

    criteria = [Criterion(label, lo, hi) for label, lo, hi in task["criteria"]]

    def passes(m: dict, end_reason: str) -> bool:
        return end_reason == "completed" and all(c.holds(m.get(c.metric, math.nan)) for c in criteria)

    def keep_log(analysis: dict, end_reason: str) -> bool:
        return task["keep"] == "all" or (task["keep"] == "failures" and
                                         not passes(pick_metrics(analysis, task["metrics"]), end_reason))

    log_path = ""
    try:
        res = runner().run(inputs, log_dir, keep_log)
        end = res["end"]
        metrics = pick_metrics(res["metrics"], task["metrics"])
        log_path = res["log"]
    except Exception as exc:  # noqa: BLE001 - a run that raises is a failed run with its reason, not a lost campaign
        log.exception("run %s failed", task["run_id"])
        end = f"error: {type(exc).__name__}: {exc}"
    ok = passes(metrics, end)
    keep = task["keep"] == "all" or (task["keep"] == "failures" and not ok)
    if not keep:
        shutil.rmtree(log_dir, ignore_errors=True)
        log_path = ""
    return {
        "run_id": task["run_id"],
        "seed": task["seed"],
        "values": task["values"],
        "metrics": metrics,
        "passed": ok,
        "end": end,
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,  # this worker's CPU time for the run (not in the table)
        "log": os.path.dirname(log_path) if log_path else "",
        "worker": os.getpid(),
    }
