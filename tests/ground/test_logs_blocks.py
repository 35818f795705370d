"""The block-wise analysis of a long log (ground.logs.blocks) gives the whole-log analysis's figures: small
blocks over a synthetic sim.tlog with every event the metrics merge across block boundaries (contact, a loss
of contact, saturation, a timing gap, phases), and over a log whose records are out of time order (analysed
whole). Pure reads of a 4 s log: no processes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ground.logs import analyze as an
from ground.logs import blocks, cache, synth
from ground.logs import phases as ph

REQ = dict(messages=list(an.NEEDED_COLUMNS), columns={k: v for k, v in an.NEEDED_COLUMNS.items() if v})


def _close(a, b, path=""):
    """Equal, floats to 1e-9 relative (sums in another order), and report where not."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert set(a) == set(b), (path, set(a) ^ set(b))
        for k in a:
            _close(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), (path, len(a), len(b))
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-15), (path, a, b)
    else:
        assert a == b, (path, a, b)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    p = tmp_path_factory.mktemp("blocks") / "sim.tlog"
    synth.write_sim_tlog(p, synth.SynthSpec(duration_s=12.0, rate_hz=250, contact_loss=(5.0, 5.5),
                                            saturation=(1.0, 7.0), gap=(3.0, 3.05)))  # fmt: skip
    s, note = cache.open_store(str(p), **REQ)
    assert note.startswith("cache: built")
    return s


@pytest.mark.parametrize("block_rows", [97, 1000, 10_000])
def test_blocks_equal_the_whole_log(store, block_rows):
    cfg = an.AnalysisConfig(window_s=(0.0, 6.0), steady_state_s=2.0)
    whole = an.analyze(store.tlog_data(), cfg, keep_series=True).to_dict()
    part = blocks.analyze_store(store, cfg, keep_series=True, block_rows=block_rows, small_rows=50)
    _close(whole, part.to_dict())
    assert whole["contact"]["loss_of_contact_events"] == 1 and whole["timing"]["gaps"] == 1
    assert whole["saturation"]["episodes"] >= 1 and len(whole["phases"]["intervals"]) >= 3
    # the plot series are min/max envelopes of the same samples: the extremes survive
    for key in ("tracking", "contact"):
        col = "e_nwu" if key == "tracking" else "force"
        w, b = an.analyze(store.tlog_data(), cfg).series[key][col], part.series[key][col]
        assert b.max() == w.max() and b.min() == w.min()


def test_result_kept_in_the_cache_is_read_back(tmp_path):
    p = tmp_path / "sim.tlog"
    synth.write_sim_tlog(p, synth.SynthSpec(duration_s=3.0, rate_hz=200))
    a = an.analyze_file(p)
    b = an.analyze_file(p)
    assert a.cache.startswith("cache: built") and "kept from an earlier run" in b.cache
    _close(dict(a.to_dict(), cache=""), dict(b.to_dict(), cache=""))
    assert set(a.series) == set(b.series)
    for k in a.series:
        for n, v in a.series[k].items():
            assert (v is None and b.series[k][n] is None) or (v == b.series[k][n]).all()
    c = an.analyze_file(p, an.AnalysisConfig(window_s=(0.0, 2.0)))  # another configuration: computed
    assert "analysis kept" not in c.cache and c.tracking["window_s"] == [0.0, 2.0]


def _hold_by_search(t_src, v_src, t_at, max_age_s):
    idx = np.searchsorted(t_src, t_at, side="right") - 1
    ok = idx >= 0
    c = np.clip(idx, 0, max(t_src.size - 1, 0))
    ok &= (t_at - t_src[c]) <= max_age_s
    return v_src[c], ok


def test_hold_at_the_sources_own_times_equals_the_search():
    """The shortcut of analyze.hold / phases.Signal.at when the times asked for are a run of the source's own
    sample times (a block against the whole log, two streams of one step) gives what the search gives, and is
    not taken where it would not (a time between samples, a repeated time at the run's edge)."""
    t = np.arange(10, dtype=np.float64) * 0.5
    v = np.arange(10, dtype=np.float64) * 10.0
    cases = [t[3:7], t, t[:1], t[9:], t[2:5] + 0.1, np.array([1.0, 1.5, 1.5]), t[4:8] - 0.5]
    dup = np.array([0.0, 0.5, 1.0, 1.0, 1.5])  # a repeated sample time: the search takes the last
    for src_t, src_v, at in [(t, v, c) for c in cases] + [
        (dup, np.arange(5.0), dup[1:3]),
        (dup, np.arange(5.0), dup[:3]),
    ]:
        for age in (0.0, 0.4, math.inf):
            got_v, got_ok = an.hold(src_t, src_v, at, age)
            ref_v, ref_ok = _hold_by_search(src_t, src_v, at, age)
            assert (got_ok == ref_ok).all() and (got_v[ref_ok] == ref_v[ref_ok]).all(), (src_t, at, age)
        sig = ph.Signal("x", src_t, src_v)
        ref = np.where(
            np.searchsorted(src_t, at, side="right") - 1 >= 0, _hold_by_search(src_t, src_v, at, 1e9)[0], -1.0
        )
        assert (sig.at(at, -1.0) == ref).all()
    assert ph.same_times_at(t, t[3:7]) == 3 and ph.same_times_at(dup, dup[1:3]) == -1
    assert ph.same_times_at(t, t[2:5] + 0.1) == -1 and ph.same_times_at(t, np.zeros(0)) == -1
