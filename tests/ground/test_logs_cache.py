"""The columnar cache of `ground log`: built once, used later, rebuilt when the log changes (a log still being
written, a truncated log completed, a cache of an older version), and removable; results equal the uncached
path's."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import time

import pytest

from ground.logs import analyze as an
from ground.logs import cache, synth
from ground.logs.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PY = os.path.join(ROOT, ".venv", "bin", "python")


@pytest.fixture(scope="module")
def src(tmp_path_factory):
    d = tmp_path_factory.mktemp("cache_src")
    p = d / "sim.tlog"
    synth.write_sim_tlog(p, synth.SynthSpec(duration_s=4.0, rate_hz=500))
    return p.read_bytes()


def _fresh(path) -> dict:
    return an.analyze_file(path, keep_series=False, use_cache=False).to_dict()


def _cached(path, **kw):
    res = an.analyze_file(path, keep_series=False, **kw)
    d = res.to_dict()
    d.pop("cache")
    return d, res.cache


def _same(a: dict, b: dict) -> None:
    a = dict(a, cache="")
    b = dict(b, cache="")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_built_then_used_with_equal_results(tmp_path, src):
    p = tmp_path / "sim.tlog"
    p.write_bytes(src)
    ref = _fresh(p)
    assert not os.path.exists(str(p) + ".cache")
    d1, n1 = _cached(p)
    assert n1.startswith("cache: built") and os.path.exists(str(p) + ".cache/meta.json")
    d2, n2 = _cached(p)
    assert n2.startswith("cache: used")
    _same(ref, d1)
    _same(ref, d2)
    data, _ = cache.read_cached(str(p), list(an.NEEDED_COLUMNS), {k: v for k, v in an.NEEDED_COLUMNS.items() if v})
    assert type(data["ODOMETRY"]["x"]).__name__ == "memmap"  # columns mapped, not decoded


def test_log_still_being_written_and_truncated(tmp_path, src):
    p = tmp_path / "sim.tlog"
    cut = len(src) // 2 + 7  # mid-record: what a reader sees of a log being written
    p.write_bytes(src[:cut])
    d1, n1 = _cached(p)
    assert n1.startswith("cache: built") and d1["reader"]["truncated_bytes"] > 0
    _same(_fresh(p), d1)
    with open(p, "ab") as f:  # the run goes on
        f.write(src[cut:])
    d2, n2 = _cached(p)
    assert n2.startswith("cache: rebuilt") and "the log changed" in n2 and "size" in n2, n2
    assert d2["reader"]["truncated_bytes"] == 0
    _same(_fresh(p), d2)
    assert d2["summary"]["duration_s"] == pytest.approx(4.0) and d1["summary"]["duration_s"] < 3.0


_WRITER = """
import sys, time
src = open(sys.argv[2], "rb").read()
with open(sys.argv[1], "ab", buffering=0) as f:
    for i in range(int(sys.argv[3]), len(src), 1000):
        f.write(src[i : i + 1000])
        time.sleep(0.002)
"""


def test_log_being_written_by_another_process(tmp_path, src, capsys):
    """A run still writing its log (a real writer process appending while `ground log analyze` reads): the
    analysis is of what was read and says so (truncated, cache not kept: still being written); once the
    writer is done, the cache is built and the figures are the whole log's."""
    p = tmp_path / "sim.tlog"
    whole = tmp_path / "whole.tlog"
    whole.write_bytes(src)
    cut = len(src) // 3
    p.write_bytes(src[:cut])
    w = subprocess.Popen([PY, "-c", _WRITER, str(p), str(whole), str(cut)])
    try:
        while os.path.getsize(p) < cut + 20_000:  # the writer is at work
            assert w.poll() is None, "the writer ended before the analysis started"
            time.sleep(0.01)
        assert main(["analyze", str(p), "--json"]) == 0
        out, err = capsys.readouterr()
        running = w.poll() is None
    finally:
        w.wait(timeout=120)
    assert running, "the writer ended during the analysis: no growing log seen"
    d = json.loads(out)
    assert "cache: not kept" in err and "still being written" in err, err
    assert d["cache"].startswith("cache: not kept") and not os.path.exists(str(p) + ".cache")
    assert cut < d["reader"]["file_bytes"] < len(src) and d["summary"]["duration_s"] < 4.0
    assert p.read_bytes() == src
    d2, note = _cached(p)
    assert note.startswith("cache: built"), note
    _same(_fresh(p), d2)
    assert d2["summary"]["duration_s"] == pytest.approx(4.0)


def test_cache_of_an_older_version_is_rebuilt(tmp_path, src):
    p = tmp_path / "sim.tlog"
    p.write_bytes(src)
    _cached(p)
    meta_p = pathlib.Path(str(p) + ".cache/meta.json")
    meta = json.loads(meta_p.read_text())
    meta["version"] = cache.CACHE_VERSION - 1
    meta_p.write_text(json.dumps(meta))
    d, note = _cached(p)
    assert note.startswith("cache: rebuilt") and "another version" in note, note
    _same(_fresh(p), d)
    assert json.loads(meta_p.read_text())["version"] == cache.CACHE_VERSION
    # a damaged cache is rebuilt too
    os.remove(str(p) + ".cache/ODOMETRY.x.bin")
    d, note = _cached(p)
    assert note.startswith("cache: rebuilt") and "unreadable" in note, note
    _same(_fresh(p), d)


def test_cache_location_and_clear_commands(tmp_path, src, monkeypatch, capsys):
    p = tmp_path / "logs" / "sim.tlog"
    p.parent.mkdir()
    p.write_bytes(src)
    where = tmp_path / "caches"
    monkeypatch.setenv(cache.ENV, str(where))
    _, note = _cached(p)
    folder = cache.cache_path(str(p))
    assert folder.startswith(str(where)) and os.path.exists(folder) and not os.path.exists(str(p) + ".cache")
    # the CLI: analyze says when it rebuilds; cache clear FILE; cache clear --all DIR; the codes
    os.utime(p, ns=(1, 1))
    assert main(["analyze", str(p)]) == 0
    assert "cache: rebuilt" in capsys.readouterr().err
    assert main(["cache", "clear", str(p)]) == 0
    assert f"removed {folder}" in capsys.readouterr().out and not os.path.exists(folder)
    assert main(["cache", "clear", str(p)]) == 0 and "no cache" in capsys.readouterr().out
    assert main(["analyze", str(p), "--cache-dir", str(tmp_path / "other")]) == 0
    assert main(["analyze", str(p)]) == 0
    capsys.readouterr()
    assert main(["cache", "clear", "--all", str(tmp_path)]) == 0
    assert capsys.readouterr().out.count("removed") == 2
    assert not any(n.endswith(".cache") for _, dirs, _ in os.walk(tmp_path) for n in dirs)
    assert main(["cache", "clear", str(tmp_path / "nope.tlog")]) == 6
    assert main(["cache", "clear", "--all", str(tmp_path / "nope")]) == 6
    with pytest.raises(SystemExit) as e:
        main(["cache", "clear"])
    assert e.value.code == 2
    capsys.readouterr()


def test_unwritable_cache_folder_is_not_an_error(tmp_path, src):
    p = tmp_path / "sim.tlog"
    p.write_bytes(src)
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder would go")
    d, note = _cached(p, cache_dir=str(blocker))
    assert note.startswith("cache: not kept") and "cannot write" in note
    _same(_fresh(p), d)
    r = subprocess.run([PY, "-m", "ground", "log", "analyze", str(p), "--cache-dir", str(blocker)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0 and "cache: not kept" in r.stderr and "tracking error" in r.stdout


def _analyze_json(p, env=None) -> subprocess.Popen:
    return subprocess.Popen([PY, "-m", "ground", "log", "analyze", str(p), "--json"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip


def test_two_processes_building_the_cache_at_once(tmp_path, src):
    """Two `ground log analyze` of one log without a cache, started together: both build, the renames race;
    both print the right figures and one valid cache stays (nothing half-built, nothing left over)."""
    p = tmp_path / "sim.tlog"
    p.write_bytes(src)
    ref = _fresh(p)
    procs = [_analyze_json(p), _analyze_json(p)]
    outs = [pr.communicate(timeout=300) for pr in procs]
    for pr, (out, err) in zip(procs, outs, strict=True):
        assert pr.returncode == 0, err
        d = json.loads(out)
        assert d["cache"].startswith(("cache: built", "cache: used")), d["cache"]
        _same(ref, d)
    assert sorted(os.listdir(tmp_path)) == ["sim.tlog", "sim.tlog.cache"]  # no temporary folder left over
    d, note = _cached(p)
    assert note.startswith("cache: used"), note
    _same(ref, d)


def test_second_builder_uses_the_first_ones_cache_and_replaces_a_stale_one(tmp_path, src):
    """The end of a build when another process was first (deterministic: both builds made here in turn):
    a valid cache in place stays and is used; a stale one is replaced; a store keeps reading its cache after
    the folder is removed."""
    p = tmp_path / "sim.tlog"
    p.write_bytes(src)
    req = (list(an.NEEDED_COLUMNS), {k: v for k, v in an.NEEDED_COLUMNS.items() if v})
    first, note = cache.open_store(str(p), *req)
    assert note.startswith("cache: built")
    folder = cache.cache_path(str(p))
    fp, rq = cache.fingerprint(str(p)), cache.request_of(*req)
    tmp = folder + ".tmp-second"
    second = cache._build(tmp, str(p), *req, rq, fp)
    kept, other = cache._install(tmp, folder, str(p), rq, fp)
    assert kept and other is not None and other.folder == folder and os.path.isdir(tmp)  # the caller drops tmp
    assert (other.read("ODOMETRY", "x") == second.read("ODOMETRY", "x")).all()
    second.close()
    other.close()
    meta_p = pathlib.Path(folder) / "meta.json"
    meta = json.loads(meta_p.read_text())
    meta_p.write_text(json.dumps(dict(meta, version=cache.CACHE_VERSION - 1)))  # now stale
    kept, other = cache._install(tmp, folder, str(p), rq, fp)
    assert kept and other is None and not os.path.exists(tmp)
    assert json.loads(meta_p.read_text())["version"] == cache.CACHE_VERSION
    assert sorted(os.listdir(tmp_path)) == ["sim.tlog", "sim.tlog.cache"]
    x = first.read("ODOMETRY", "x")
    assert cache.clear(str(p)) == folder and not os.path.exists(folder)
    assert (first.read("ODOMETRY", "x") == x).all() and first.memmap("ODOMETRY", "x").shape == x.shape
    first.close()
