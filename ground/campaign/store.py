"""A campaign's results folder.

    OUT/spec.toml        the campaign file as it was run (its digest names the campaign)
    OUT/runs.csv         one row per finished run, appended and flushed as each run ends
    OUT/runs.parquet     the same table (pyarrow), written when the campaign ends
    OUT/summary.html     the summary (ground/campaign/summary.py)
    OUT/logs/run-NNNNNN/ the logs a run kept (sim.tlog; failures by default)

Columns: run_id, seed, in.<quantity>..., m.<metric label>..., passed, end, wall_s, log, inputs (the run's
inputs as JSON: with the spec, what `ground campaign replay` needs). Floats are written with repr, so they
read back to the same bits. A run killed before its row was written is simply not in the table: resuming
runs it; a row is never written twice. A last line cut short by a kill is dropped on resume.
"""

from __future__ import annotations

import csv
import json
import math
import os

from ground.campaign.spec import CampaignSpec

RESULTS_CSV = "runs.csv"
RESULTS_PARQUET = "runs.parquet"
SPEC_COPY = "spec.toml"


class StoreError(ValueError):
    pass


def columns(spec: CampaignSpec) -> list[str]:
    return (["run_id", "seed"] + [f"in.{q.name}" for q in spec.quantities] + [f"m.{k}" for k in spec.metrics]
            + ["passed", "end", "wall_s", "log", "inputs"])  # fmt: skip


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _parse_float(s: str) -> float:
    return float(s) if s not in ("", "nan") else math.nan


class ResultsWriter:
    """Appends rows to OUT/runs.csv; knows which runs are done (for resuming)."""

    def __init__(self, out_dir: str, spec: CampaignSpec) -> None:
        self.out_dir = out_dir
        self.spec = spec
        self.cols = columns(spec)
        os.makedirs(out_dir, exist_ok=True)
        spec_path = os.path.join(out_dir, SPEC_COPY)
        self.path = os.path.join(out_dir, RESULTS_CSV)
        if os.path.exists(spec_path):
            with open(spec_path, encoding="utf-8") as fh:
                old = fh.read()
            if old != spec.text:
                raise StoreError(f"{out_dir} holds the results of another campaign (its spec.toml differs from "
                                 f"{spec.path}); give another --out or delete it")  # fmt: skip
        else:
            with open(spec_path, "w", encoding="utf-8") as fh:
                fh.write(spec.text)
        self.done: set[int] = set()
        if os.path.exists(self.path):
            self._repair()
            for row in read_rows(self.path):
                self.done.add(int(row["run_id"]))
        new = not os.path.exists(self.path) or os.path.getsize(self.path) == 0
        self._fh = open(self.path, "a", newline="", encoding="utf-8")  # noqa: SIM115 - held for the campaign
        self._w = csv.writer(self._fh)
        if new:
            self._w.writerow(self.cols)
            self._fh.flush()

    def _repair(self) -> None:
        """Drop a last line cut short (a kill while it was written)."""
        with open(self.path, "rb+") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):
                cut = data.rfind(b"\n") + 1
                fh.truncate(cut)
        with open(self.path, newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), None)
        if header is not None and header != self.cols:
            raise StoreError(f"{self.path}: its columns are not this campaign's")

    def write(self, row: dict, inputs: dict) -> None:
        rid = int(row["run_id"])
        if rid in self.done:
            raise StoreError(f"run {rid} is already in {self.path}")
        vals = [rid, row["seed"]]
        vals += [row["values"].get(q.name, "") for q in self.spec.quantities]
        vals += [row["metrics"].get(k, math.nan) for k in self.spec.metrics]
        vals += [bool(row["passed"]), row["end"], float(row["wall_s"]), row["log"], json.dumps(inputs)]
        self._w.writerow([_fmt(v) for v in vals])
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.done.add(rid)

    def close(self) -> None:
        self._fh.close()


def read_rows(path: str) -> list[dict]:
    """Rows of a runs.csv (or runs.parquet) as dicts of strings/values, in file order."""
    if path.endswith(".parquet"):
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def load_table(path: str, spec: CampaignSpec) -> dict[str, list]:
    """Typed columns of a results table: ints, floats (NaN for missing), bools, strings."""
    rows = read_rows(path)
    cols = columns(spec)
    out: dict[str, list] = {c: [] for c in cols}
    for r in rows:
        for c in cols:
            v = r.get(c, "")
            if c in ("run_id", "seed"):
                v = int(v)
            elif c.startswith("m.") or c == "wall_s":
                v = _parse_float(v) if isinstance(v, str) else float(v)
            elif c == "passed":
                v = v in ("1", "True", "true", True, 1)
            elif c.startswith("in.") and isinstance(v, str):
                v = _parse_value(v)
            out[c].append(v)
    return out


def _parse_value(s: str):
    """An input as written by _fmt: int, float (repr) or string."""
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


def write_parquet(out_dir: str, spec: CampaignSpec) -> str:
    """OUT/runs.parquet from runs.csv, rows sorted by run_id."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = load_table(os.path.join(out_dir, RESULTS_CSV), spec)
    order = sorted(range(len(t["run_id"])), key=lambda i: t["run_id"][i])
    data = {}
    for c, v in t.items():
        col = [v[i] for i in order]
        if c.startswith("in.") and not all(isinstance(x, int | float) for x in col):
            col = [str(x) for x in col]
        data[c] = col
    path = os.path.join(out_dir, RESULTS_PARQUET)
    pq.write_table(pa.table(data), path)
    return path
