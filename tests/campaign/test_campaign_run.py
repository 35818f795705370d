"""A small campaign end to end on the local pool: rows, Parquet, kept logs, replay to the bit, the summary,
and the same rows from a Dask LocalCluster with 2 worker processes."""

from __future__ import annotations

import math
import os
import pathlib
import subprocess

import pytest

from ground.campaign.engine import run_campaign
from ground.campaign.store import RESULTS_CSV, RESULTS_PARQUET, load_table, read_rows
from ground.campaign.summary import write_summary
from tests.campaign.helpers import GROUND, ROOT, comparable, env, load, write_spec

N_RUNS = 4


@pytest.fixture(scope="module")
def pool_campaign(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pool")
    spec = load(write_spec(tmp, runs=N_RUNS))
    out = tmp / "out"
    res = run_campaign(spec, str(out), workers=2, keep="failures", progress=False)
    return spec, out, res


def test_every_run_once_with_metrics(pool_campaign):
    spec, out, res = pool_campaign
    assert res["ran"] == N_RUNS and res["done_before"] == 0
    t = load_table(str(out / RESULTS_CSV), spec)
    assert sorted(t["run_id"]) == list(range(N_RUNS))
    assert all(e == "completed" for e in t["end"])
    for label in spec.metrics:
        assert all(math.isfinite(v) for v in t[f"m.{label}"]), label
    assert all(0.0 < v < 0.05 for v in t["m.ex_max_m"])  # mm-level tracking while pressing
    assert len({r["worker"] for r in res["rows"]}) >= 1
    # pass/fail follows the criterion
    for v, ok in zip(t["m.force_rms_n"], t["passed"], strict=True):
        assert ok == (v <= 0.17)


def test_failures_keep_a_real_tlog(pool_campaign):
    """Failed runs keep sim.tlog (pymavlink reads it) and passing ones keep nothing; `log analyze` of the kept
    file gives the campaign's metrics (the in-memory analysis is the file's)."""
    from ground.campaign.worker import pick_metrics
    from ground.logs.analyze import AnalysisConfig, analyze_file
    from protocol.mav import mavutil

    spec, out, _ = pool_campaign
    t = load_table(str(out / RESULTS_CSV), spec)
    assert not all(t["passed"])  # the spec's bound is set so that, with its seed, some runs fail
    for i, ok in enumerate(t["passed"]):
        if ok:
            assert t["log"][i] == ""
            continue
        tlog = os.path.join(t["log"][i], "sim.tlog")
        m = mavutil.mavlink_connection(tlog, dialect="aerial_manipulator")
        first = m.recv_match(type="HIL_SENSOR", blocking=False)
        assert first is not None and first.time_usec == 0
        a = analyze_file(tlog, AnalysisConfig(force_target_n=spec.force_target_n), keep_series=False).to_dict()
        got = pick_metrics(a, spec.metrics)
        for label in spec.metrics:
            assert got[label].hex() == float(t[f"m.{label}"][i]).hex(), label


def test_parquet_and_summary(pool_campaign, tmp_path):
    from ground.campaign.store import write_parquet

    spec, out, _ = pool_campaign
    pq = write_parquet(str(out), spec)
    assert pq.endswith(RESULTS_PARQUET)
    a = load_table(str(out / RESULTS_CSV), spec)
    b = load_table(pq, spec)
    order = sorted(range(N_RUNS), key=lambda i: a["run_id"][i])
    assert b["run_id"] == sorted(a["run_id"])
    for c in a:
        if c.startswith("m."):
            assert [float(a[c][i]).hex() for i in order] == [float(x).hex() for x in b[c]]
    html_path = write_summary(str(out), spec)
    text = pathlib.Path(html_path).read_text(encoding="utf-8")
    assert "Wilson" in text and "id='spearman'" in text and "id='worst'" in text
    assert text.count("<img") >= len(spec.metrics) * 2
    assert "ground campaign replay" in text


def test_replay_is_bit_identical(pool_campaign, tmp_path):
    """`ground campaign replay RESULTS RUN_ID` runs again from the seed and the spec's line: same metrics to the
    bit (exit 0), and writes the run's log when asked."""
    spec, out, _ = pool_campaign
    logd = tmp_path / "replay"
    r = subprocess.run([*GROUND, "campaign", "replay", str(out), "2", "--log-dir", str(logd), "--json"],
                       capture_output=True, text=True, cwd=ROOT, env=env(), timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert '"identical": true' in r.stdout
    assert (logd / "sim.tlog").stat().st_size > 0


def test_replay_detects_a_changed_result(pool_campaign, tmp_path):
    """A row whose recorded metric was altered does not replay as identical (exit 1)."""
    import shutil

    spec, out, _ = pool_campaign
    copy = tmp_path / "copy"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("logs"))
    rows = (copy / RESULTS_CSV).read_text().splitlines()
    hdr = rows[0].split(",")
    k = hdr.index("m.ex_max_m")
    fields = rows[1].split(",")
    rid = fields[0]
    fields[k] = repr(float(fields[k]) * (1 + 1e-15) + 1e-18)
    rows[1] = ",".join(fields)
    (copy / RESULTS_CSV).write_text("\n".join(rows) + "\n")
    r = subprocess.run([*GROUND, "campaign", "replay", str(copy), rid], capture_output=True, text=True, cwd=ROOT,
                       env=env(), timeout=300)  # fmt: skip
    assert r.returncode == 1, r.stdout + r.stderr
    assert "DIFFERENT" in r.stdout


def test_replay_bad_arguments(pool_campaign, tmp_path):
    _, out, _ = pool_campaign
    r = subprocess.run([*GROUND, "campaign", "replay", str(out), "999"], capture_output=True, text=True, cwd=ROOT,
                       env=env(), timeout=120)  # fmt: skip
    assert r.returncode == 6 and "no run 999" in r.stderr
    r = subprocess.run([*GROUND, "campaign", "replay", str(tmp_path), "0"], capture_output=True, text=True,
                       cwd=ROOT, env=env(), timeout=120)  # fmt: skip
    assert r.returncode == 6 and "no campaign results" in r.stderr


def test_dask_local_cluster_gives_the_same_rows(pool_campaign, tmp_path):
    """The same campaign on a Dask LocalCluster (2 worker processes, loopback only) gives identical rows."""
    from distributed import LocalCluster

    spec, out, res = pool_campaign
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, scheduler_port=0) as cluster:  # fmt: skip
        dres = run_campaign(spec, str(tmp_path / "dask"), scheduler=cluster.scheduler_address, keep="none",
                            progress=False)  # fmt: skip
    assert dres["ran"] == N_RUNS
    assert comparable(dres["rows"]) == comparable(res["rows"])
    a = {int(r["run_id"]): r for r in read_rows(str(out / RESULTS_CSV))}
    b = {int(r["run_id"]): r for r in read_rows(str(tmp_path / "dask" / RESULTS_CSV))}
    assert a.keys() == b.keys()
    for rid in a:
        for c in a[rid]:
            if c not in ("wall_s", "log"):
                assert a[rid][c] == b[rid][c], (rid, c)
