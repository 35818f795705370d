"""Killing a campaign half-way and running it again finishes it, with each run done (and written) once."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import time

from ground.campaign.store import RESULTS_CSV, read_rows
from tests.campaign.helpers import GROUND, ROOT, env, write_spec

N_RUNS = 16


def _rows(path) -> int:
    try:
        with open(path, encoding="utf-8") as fh:
            return max(0, sum(1 for ln in fh if ln.endswith("\n")) - 1)
    except FileNotFoundError:
        return 0


def test_kill_half_way_then_resume(tmp_path):
    spec = write_spec(tmp_path, runs=N_RUNS, duration=1.0)
    out = tmp_path / "out"
    csv_path = out / RESULTS_CSV
    cmd = [*GROUND, "campaign", "run", spec, "--out", str(out), "--workers", "1", "--keep-logs", "none"]
    p = subprocess.Popen(cmd, cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 240
        while _rows(csv_path) < 3 and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.01)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the campaign and its pool, at once
        p.communicate(timeout=30)
    before = read_rows(str(csv_path))
    assert 3 <= len(before) < N_RUNS, len(before)  # killed half-way
    # a row cut short by the kill (here: written by hand) is dropped, not read as a run
    with open(csv_path, "a", encoding="utf-8") as fh:
        fh.write(f"{N_RUNS - 1},123,2.0")
    r = subprocess.run(cmd + ["--quiet"], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr  # 1: some runs failed their criterion
    after = read_rows(str(csv_path))
    ids = [int(x["run_id"]) for x in after]
    assert sorted(ids) == list(range(N_RUNS))  # every run, each once
    assert after[: len(before)] == before  # what was written before the kill is kept as it was
    assert f"{N_RUNS}/{N_RUNS} runs" in r.stdout and f"{N_RUNS - len(before)} now, {len(before)} before" in r.stdout
    # once complete, running again runs nothing
    r2 = subprocess.run(cmd + ["--quiet"], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=300)
    assert "0 now" in r2.stdout
    assert len(read_rows(str(csv_path))) == N_RUNS


def test_results_folder_of_another_campaign_is_refused(tmp_path):
    a = write_spec(tmp_path, runs=1, duration=0.5, name="a.toml")
    b = write_spec(tmp_path, runs=2, duration=0.5, name="b.toml")
    out = tmp_path / "out"
    out.mkdir()
    (out / "spec.toml").write_text(pathlib.Path(a).read_text())  # a folder holding campaign a's results
    r = subprocess.run([*GROUND, "campaign", "run", b, "--out", str(out), "--workers", "1", "--quiet"], cwd=ROOT,
                       env=env(), capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 6 and "another campaign" in r.stderr
