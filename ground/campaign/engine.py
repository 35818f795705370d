"""Run a campaign: check it, then hand its runs to an engine and write each row as it comes back.

Engines (no scheduler of our own):
- the local process pool (concurrent.futures.ProcessPoolExecutor, `workers` processes, default the CPUs),
  each worker warmed once (numba's kernels loaded or compiled) and given its own SITL instance number;
- Dask distributed (`scheduler="tcp://HOST:8786"`): the same tasks, the workers warmed once each with
  `Client.run`. A run's row depends only on its inputs, so both engines give the same rows.

The checkout must be at the same path on Dask workers (they import ground and scripts/campaign_runner.py).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from ground.campaign import worker
from ground.campaign.sampling import build_runs, run_inputs
from ground.campaign.spec import CampaignSpec, SpecError
from ground.campaign.store import ResultsWriter

log = logging.getLogger(__name__)
KEEP = ("all", "failures", "none")


def check_runs(spec: CampaignSpec, runs: list[dict]) -> None:
    """Every run's inputs must be valid (simulator keys and ranges, parameter ranges, sensor profile) before
    any run starts: SpecError naming the line of the quantity at fault."""
    r = worker.runner()
    seen: dict[str, str | None] = {}
    for run in runs:
        inp = run_inputs(spec, run)
        key = repr(sorted((k, v) for k, v in run["values"].items()))
        if key in seen:
            continue
        why = r.check(inp)
        seen[key] = why
        if why:
            line = spec.lines.get("vary", 0)
            for q in spec.quantities:
                base = q.name.split(".", 1)[-1].split("[")[0]
                if base in why or q.name in why or (q.name == "sensors" and "sensor profile" in why):
                    line = q.line
                    break
            vals = ", ".join(f"{k}={v!r}" for k, v in run["values"].items())
            raise SpecError(f"{spec.path}:{line}: run {run['run_id']} ({vals}) cannot run: {why}")


def tasks_for(spec: CampaignSpec, runs: list[dict], out_dir: str, keep: str) -> list[dict]:
    crit = [(c.metric, c.min, c.max) for c in spec.criteria]
    return [
        {
            "run_id": r["run_id"],
            "seed": r["seed"],
            "values": r["values"],
            "inputs": run_inputs(spec, r),
            "metrics": spec.metrics,
            "criteria": crit,
            "log_dir": os.path.join(out_dir, "logs", f"run-{r['run_id']:06d}"),
            "keep": keep,
        }
        for r in runs
    ]


class Progress:
    """One status line on stderr: done/total, running pass rate, rate and ETA (rewritten in place on a
    terminal, a line every 10 % otherwise)."""

    def __init__(self, total: int, already: int = 0, stream=None, enabled: bool = True) -> None:
        self.total, self.done, self.passed = total, already, 0
        self.new = 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.t0 = time.monotonic()
        self.t_first: float | None = None  # the first row: the rate leaves out the pool's start
        self._last = 0.0
        self._last_decile = -1
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def line(self) -> str:
        now = time.monotonic()
        if self.new >= 2 and self.t_first is not None and now > self.t_first:
            rate = (self.new - 1) / (now - self.t_first)
        else:
            rate = self.new / (now - self.t0) if now > self.t0 else 0.0
        left = self.total - self.done
        eta = left / rate if rate > 0 else float("nan")
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        pr = f"{100.0 * self.passed / self.new:5.1f} %" if self.new else "  -  "
        eta_s = f"{int(eta // 60)}m{int(eta % 60):02d}s" if eta == eta else "?"
        return (f"[{bar}] {self.done}/{self.total} {100 * frac:5.1f} % | pass {pr} | {rate:.2f} runs/s | "
                f"ETA {eta_s}")  # fmt: skip

    def update(self, passed: bool) -> None:
        if self.t_first is None:
            self.t_first = time.monotonic()
        self.done += 1
        self.new += 1
        self.passed += bool(passed)
        if not self.enabled:
            return
        now = time.monotonic()
        if self.tty:
            if now - self._last > 0.2 or self.done == self.total:
                self.stream.write("\r" + self.line())
                self.stream.flush()
                self._last = now
        else:
            dec = int(10 * self.done / max(self.total, 1))
            if dec != self._last_decile:
                self._last_decile = dec
                self.stream.write(self.line() + "\n")
                self.stream.flush()

    def finish(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _pool_init(slots) -> None:
    worker.set_instance(slots.get())
    worker.warm_up()


class LocalEngine:
    """A pool of `workers` processes (spawned: no inherited state), each warmed once and given its own
    SITL instance number; kept for several batches (tuning)."""

    def __init__(self, workers: int) -> None:
        # one thread per worker process: the workers are the parallelism (BLAS pools would oversubscribe)
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        ctx = multiprocessing.get_context("spawn")
        self._slots = ctx.Queue()
        for i in range(workers):
            self._slots.put(i)
        self.workers = workers
        self._ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_pool_init,
                                       initargs=(self._slots,))  # fmt: skip

    def rows(self, tasks: list[dict]) -> Iterator[dict]:
        """Rows in the order they finish."""
        pending = {self._ex.submit(worker.execute, t) for t in tasks}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        finally:
            for f in pending:
                f.cancel()

    def close(self) -> None:
        self._ex.shutdown(wait=True, cancel_futures=True)


class DaskEngine:
    """The Dask cluster at `scheduler` (tcp://HOST:PORT); every worker warmed once (Client.run)."""

    def __init__(self, scheduler: str) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - a dependency of the project
            raise SpecError(f"--scheduler needs dask distributed: {exc}") from exc
        try:
            self._client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise SpecError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
        self._client.run(worker.warm_up)
        self._batch = 0

    def rows(self, tasks: list[dict]) -> Iterator[dict]:
        from distributed import as_completed

        self._batch += 1
        tag = f"{os.getpid()}-{self._batch}"
        futs = [self._client.submit(worker.execute, t, key=f"am-run-{tag}-{t['run_id']}", pure=False)
                for t in tasks]  # fmt: skip
        try:
            for f in as_completed(futs):
                yield f.result()
        finally:
            self._client.cancel([f for f in futs if not f.done()])

    def close(self) -> None:
        self._client.close()


def open_engine(workers: int | None = None, scheduler: str | None = None, n_tasks: int | None = None):
    """The Dask engine when a scheduler is given, else the local pool (default: one worker per CPU)."""
    if scheduler:
        return DaskEngine(scheduler)
    w = workers or len(os.sched_getaffinity(0))
    if n_tasks is not None:
        w = min(w, max(1, n_tasks))
    return LocalEngine(max(1, w))


def run_campaign(spec: CampaignSpec, out_dir: str, workers: int | None = None, scheduler: str | None = None,
                 keep: str = "failures", progress: bool = True, limit: int | None = None,
                 on_row: Callable[[dict], None] | None = None, engine=None) -> dict:  # fmt: skip
    """Run (or resume) a campaign into out_dir. Returns {"runs", "done_before", "ran", "passed", "rows"}.
    limit: run at most this many of the missing runs (for tests and partial runs); engine: an open engine
    (open_engine) to use and leave open, instead of one opened and closed here."""
    if keep not in KEEP:
        raise SpecError(f"keep-logs must be one of {', '.join(KEEP)}")
    runs = build_runs(spec)
    check_runs(spec, runs)
    writer = ResultsWriter(out_dir, spec)
    todo = [r for r in runs if r["run_id"] not in writer.done]
    if limit is not None:
        todo = todo[:limit]
    tasks = tasks_for(spec, todo, out_dir, keep)
    prog = Progress(len(runs), len(writer.done), enabled=progress)
    done_before = len(writer.done)
    passed = 0
    rows = []
    by_id = {t["run_id"]: t for t in tasks}
    try:
        if tasks:
            own = engine is None
            if own:
                engine = open_engine(workers, scheduler, len(tasks))
            try:
                for row in engine.rows(tasks):
                    writer.write(row, by_id[row["run_id"]]["inputs"])
                    passed += bool(row["passed"])
                    rows.append(row)
                    prog.update(row["passed"])
                    if on_row is not None:
                        on_row(row)
            finally:
                if own:
                    engine.close()
    finally:
        prog.finish()
        writer.close()
    return {"runs": len(runs), "done_before": done_before, "ran": len(rows), "passed": passed, "rows": rows}
