"""A columnar sidecar cache of decoded .tlog columns: numpy .npy files, memory-mapped on later reads.

The first `read_cached` of a log decodes it (ground.logs.reader) and writes one .npy file per column of each
message type asked for, plus `meta.json`: the cache version, the request (messages and columns), the
reader's counters, and the log's fingerprint: size, mtime (ns), and SHA-1 of its first and last 64 KiB.
Later reads with the same request memory-map the columns (np.load(mmap_mode="r")): nothing is decoded.

A cache is rebuilt, and the message says why, when the fingerprint differs (the log changed: a run still
being written, a log cut or replaced), when its version is another (an older reader's layout), when its
request differs, or when it cannot be read. A log that changes while it is read (still being written) is
analysed up to where it was read, and no cache is kept for it.

Where: beside the log (`<log>.cache/`), or under the folder named by `AM_LOG_CACHE` (or `cache_dir`), as
`<folder>/<log name>-<hash of its absolute path>.cache/`. numpy memmaps need no new dependency (pyarrow would
bring ~100 MB for what np.save/np.load do here). `clear(path)` and `clear_all(folder)` remove caches.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from ground.logs.reader import SCHEMA_BY_NAME, MessageColumns, ReadStats, TlogData, read_tlog

log = logging.getLogger(__name__)

CACHE_VERSION = 2  # bump when the layout or the meaning of a cached column changes
ENV = "AM_LOG_CACHE"
SUFFIX = ".cache"
_EDGE = 64 << 10


def fingerprint(path: str) -> dict:
    st = os.stat(path)
    with open(path, "rb") as f:
        head = f.read(_EDGE)
        f.seek(max(0, st.st_size - _EDGE))
        tail = f.read(_EDGE)
    return {
        "size": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "head_sha1": hashlib.sha1(head).hexdigest(),
        "tail_sha1": hashlib.sha1(tail).hexdigest(),
    }


def cache_path(path: str, cache_dir: str | None = None) -> str:
    """The cache folder of a log (see the module docstring)."""
    root = cache_dir if cache_dir is not None else os.environ.get(ENV) or None
    ap = os.path.abspath(path)
    if root is None:
        return ap + SUFFIX
    h = hashlib.sha1(ap.encode()).hexdigest()[:12]
    return os.path.join(root, f"{os.path.basename(ap)}-{h}{SUFFIX}")


def _request(messages: Iterable[str] | None, columns: Mapping[str, Sequence[str]] | None) -> dict:
    return {
        "messages": sorted(messages) if messages is not None else None,
        "columns": {k: list(v) for k, v in sorted((columns or {}).items())},
    }


def _stats_to_json(s: ReadStats) -> dict:
    d = s.to_dict()
    d["unknown_ids"] = [[int(k), v] for k, v in s.unknown_ids.items()]
    d["systems"] = [[a, b, n] for (a, b), n in s.systems.items()]
    return d


def _stats_from_json(d: dict) -> ReadStats:
    s = ReadStats(**{k: v for k, v in d.items() if k not in ("unknown_ids", "systems", "counts")})
    s.unknown_ids = {int(k): int(v) for k, v in d["unknown_ids"]}
    s.systems = {(int(a), int(b)): int(n) for a, b, n in d["systems"]}
    s.counts = dict(d["counts"])
    return s


def _load(folder: str, path: str, req: dict, fp: dict) -> tuple[TlogData | None, str]:
    """(the cached data, "") or (None, why the cache cannot be used)."""
    meta_p = os.path.join(folder, "meta.json")
    if not os.path.exists(meta_p):
        return None, "no cache yet"
    try:
        with open(meta_p) as f:
            meta = json.load(f)
    except (OSError, ValueError) as exc:
        return None, f"cache unreadable ({exc})"
    if meta.get("version") != CACHE_VERSION:
        return None, f"cache from another version (cache {meta.get('version')}, this reader {CACHE_VERSION})"
    old = meta.get("fingerprint", {})
    if old != fp:
        what = [k for k in fp if old.get(k) != fp[k]]
        detail = f"size {old.get('size')} -> {fp['size']} bytes" if "size" in what else ", ".join(what)
        return None, f"the log changed since the cache was written ({detail})"
    if meta.get("request") != req:
        return None, "cache holds other columns"
    try:
        messages = {}
        for name, cols in meta["messages"].items():
            arr = {c: np.load(os.path.join(folder, f"{name}.{c}.npy"), mmap_mode="r") for c in cols}
            t_log = arr.pop("__t_log_us")
            sy = arr.pop("__sysid")
            co = arr.pop("__compid")
            messages[name] = MessageColumns(SCHEMA_BY_NAME[name], arr, t_log, sy, co)
        stats = _stats_from_json(meta["stats"])
    except (OSError, ValueError, KeyError) as exc:
        return None, f"cache unreadable ({exc})"
    return TlogData(path=path, stats=stats, messages=messages), ""


def _store(folder: str, data: TlogData, req: dict, fp: dict) -> None:
    tmp = folder + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    names = {}
    for name, m in data.messages.items():
        cols = {**m.fields, "__t_log_us": m.t_log_us, "__sysid": m.sysid, "__compid": m.compid}
        for c, v in cols.items():
            np.save(os.path.join(tmp, f"{name}.{c}.npy"), np.ascontiguousarray(v))
        names[name] = list(cols)
    meta = {"version": CACHE_VERSION, "log": os.path.abspath(data.path), "fingerprint": fp, "request": req,
            "stats": _stats_to_json(data.stats), "messages": names}  # fmt: skip
    with open(os.path.join(tmp, "meta.json"), "w") as f:
        json.dump(meta, f)
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)


def read_cached(
    path: str,
    messages: Iterable[str] | None = None,
    columns: Mapping[str, Sequence[str]] | None = None,
    cache_dir: str | None = None,
    use_cache: bool = True,
) -> tuple[TlogData, str]:
    """read_tlog through the cache: (data, what the cache did: "cache: used ...", "cache: built ...",
    "cache: rebuilt (why)", "cache: not kept (why)", or "" with use_cache False)."""
    if not use_cache:
        return read_tlog(path, messages=messages, columns=columns), ""
    messages = list(messages) if messages is not None else None
    req = _request(messages, columns)
    folder = cache_path(path, cache_dir)
    fp = fingerprint(path)
    data, why = _load(folder, path, req, fp)
    if data is not None:
        return data, f"cache: used {folder}"
    data = read_tlog(path, messages=messages, columns=columns)
    if fingerprint(path) != fp:
        return data, f"cache: not kept (the log grew while it was read: still being written; read {fp['size']} bytes)"
    try:
        os.makedirs(os.path.dirname(folder) or ".", exist_ok=True)
        _store(folder, data, req, fp)
    except OSError as exc:
        with contextlib.suppress(OSError):
            shutil.rmtree(folder + ".tmp", ignore_errors=True)
        return data, f"cache: not kept (cannot write {folder}: {exc.strerror or exc})"
    if why == "no cache yet":
        return data, f"cache: built {folder}"
    return data, f"cache: rebuilt {folder} ({why})"


def clear(path: str, cache_dir: str | None = None) -> str | None:
    """Remove the cache of one log; the folder removed, or None when there was none."""
    folder = cache_path(path, cache_dir)
    if os.path.isdir(folder) and os.path.exists(os.path.join(folder, "meta.json")):
        shutil.rmtree(folder)
        return folder
    return None


def clear_all(folder: str, max_depth: int = 4) -> list[str]:
    """Remove every log cache (a `*.cache` folder holding meta.json) under `folder`, at most max_depth deep."""
    removed = []
    base = os.path.abspath(folder).rstrip(os.sep)
    for root, dirs, _files in os.walk(base):
        if root[len(base) :].count(os.sep) >= max_depth:
            dirs[:] = []
        for d in list(dirs):
            p = os.path.join(root, d)
            if d.endswith(SUFFIX) and os.path.exists(os.path.join(p, "meta.json")):
                shutil.rmtree(p)
                removed.append(p)
                dirs.remove(d)
    return removed
