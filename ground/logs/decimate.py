"""Decimation of long series for display: min/max envelopes, so that a one-hour figure still shows the spikes.

`envelope_indices(columns, max_points)` cuts the samples into equal buckets and keeps, in each bucket, the
samples where each column has its minimum and its maximum (sorted by index; NaN ignored). At most
max_points indices are kept; every extreme of every column survives at bucket resolution.
"""

from __future__ import annotations

import numpy as np


def envelope_indices(columns: list[np.ndarray], max_points: int) -> np.ndarray | slice:
    """Indices of the samples to keep (slice(None) when there are no more than max_points). columns: 1-D
    arrays of the same length (a 2-D array counts as its columns)."""
    cols = []
    for c in columns:
        c = np.asarray(c)
        cols.extend(c.reshape(c.shape[0], -1).T if c.ndim > 1 else [c])
    n = cols[0].shape[0] if cols else 0
    if n <= max_points or not cols:
        return slice(None)
    per_bucket = 2 * len(cols)
    m = max(1, max_points // per_bucket)  # buckets
    k = -(-n // m)  # samples per bucket
    m = -(-n // k)
    pad = m * k - n
    keep = []
    for c in cols:
        v = np.asarray(c, dtype=np.float64)
        if pad:
            v = np.concatenate([v, np.full(pad, np.nan)])
        b = v.reshape(m, k)
        ok = ~np.all(np.isnan(b), axis=1)
        lo = np.where(ok, np.argmin(np.where(np.isnan(b), np.inf, b), axis=1), 0)
        hi = np.where(ok, np.argmax(np.where(np.isnan(b), -np.inf, b), axis=1), 0)
        base = np.arange(m) * k
        keep.append(base + lo)
        keep.append(base + hi)
    idx = np.unique(np.concatenate(keep))
    return idx[idx < n]
