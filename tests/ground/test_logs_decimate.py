"""Decimation for display keeps every column's extremes (min/max envelope): a one-hour figure shows the spikes."""

from __future__ import annotations

import numpy as np

from ground.logs import analyze as an
from ground.logs.decimate import envelope_indices
from ground.logs.plots import decimate


def test_envelope_keeps_spikes_of_every_column():
    rng = np.random.default_rng(1)
    n = 3_600_000  # one hour at 1 kHz
    a = rng.normal(0, 1e-3, (n, 3))
    a[1_234_567, 1] = 5.0  # one-sample spike up in y
    a[2_345_678, 2] = -7.0  # and down in z
    idx = envelope_indices([a], 4000)
    assert len(idx) <= 4000 and np.all(np.diff(idx) > 0)
    assert 1_234_567 in idx and 2_345_678 in idx
    kept = a[idx]
    for j in range(3):  # the envelope of each column equals the full column's range
        assert kept[:, j].max() == a[:, j].max() and kept[:, j].min() == a[:, j].min()
    t = np.arange(n) * 1e-3
    tt, yy = decimate(t, a[:, 1], 2000)
    assert yy.max() == 5.0 and tt[np.argmax(yy)] == t[1_234_567] and tt.size <= 2000
    assert envelope_indices([a[:10]], 4000) == slice(None)
    with_nan = np.full(1000, np.nan)
    with_nan[500] = 1.0
    assert 500 in envelope_indices([with_nan], 10)


def test_analysis_series_keep_spikes():
    n = an.MAX_SERIES_POINTS * 3
    t = np.arange(n) * 1e-3
    e = np.zeros((n, 3))
    e[777_777, 0] = 0.9
    series: dict = {}
    an._put(series, "tracking", t=t, e_nwu=e, flag=np.zeros(n, dtype=bool))
    s = series["tracking"]
    assert s["t"].size <= an.MAX_SERIES_POINTS and s["e_nwu"][:, 0].max() == 0.9
    assert s["t"][np.argmax(s["e_nwu"][:, 0])] == t[777_777]
