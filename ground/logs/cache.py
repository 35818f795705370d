"""A columnar sidecar cache of decoded .tlog columns: one raw little-endian file per column, read on demand.

The first `open_store` (or `read_cached`) of a log decodes it (ground.logs.reader) in one streaming pass: each
chunk's columns of each message type asked for are appended to `<message>.<column>.bin` as they are decoded,
so memory stays bounded by the reader's chunk whatever the log's length. `meta.json` holds the cache version,
the request (messages and columns), the reader's counters, each column's dtype and shape, per message its row
count, the range of its own time per system id and whether its timestamps never decrease, and the log's
fingerprint: size, mtime (ns), and SHA-1 of its first and last 64 KiB. Later reads with the same request
read the columns from these files (a row range with np.fromfile, or a whole column memory-mapped): nothing is
decoded.

A cache is rebuilt, and the message says why, when the fingerprint differs (the log changed: a run still
being written, a log cut or replaced), when its version is another (an older reader's layout: version 2 held
.npy files), when its request differs, or when it cannot be read (a column file of the wrong size). A log
that changes while it is read (still being written) is analysed up to where it was read, and no cache is kept
for it (its columns live in a temporary folder until the store is closed).

Two processes building the cache of one log at once (two `ground log analyze`) each build into their own
temporary folder and put it in place with an atomic rename; the one that comes second finds a valid cache
there and uses it (its own is removed), and a stale one (older version, the log changed) is renamed aside
before it is removed. A valid cache is never deleted under a reader, and a Store reads through descriptors
opened with it, so a reader keeps its cache even when the folder is removed or replaced meanwhile.

Where: beside the log (`<log>.cache/`), or under the folder named by `AM_LOG_CACHE` (or `cache_dir`), as
`<folder>/<log name>-<hash of its absolute path>.cache/`. Raw files and numpy need no new dependency (pyarrow
would bring ~100 MB for what np.fromfile does here). `clear(path)` and `clear_all(folder)` remove caches.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import logging
import os
import shutil
import weakref
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ground.logs.reader import MessageColumns, ReadStats, TlogData


def _r():
    """The reader module (numba, the dialect): loaded on first use, so that checking a cache is cheap."""
    from ground.logs import reader  # noqa: PLC0415

    return reader


def read_tlog(*a, **k) -> TlogData:
    """ground.logs.reader.read_tlog (loaded on first use)."""
    return _r().read_tlog(*a, **k)


log = logging.getLogger(__name__)

CACHE_VERSION = 3  # bump when the layout or the meaning of a cached column changes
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


def request_of(messages: Iterable[str] | None, columns: Mapping[str, Sequence[str]] | None) -> dict:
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
    s = _r().ReadStats(**{k: v for k, v in d.items() if k not in ("unknown_ids", "systems", "counts")})
    s.unknown_ids = {int(k): int(v) for k, v in d["unknown_ids"]}
    s.systems = {(int(a), int(b)): int(n) for a, b, n in d["systems"]}
    s.counts = dict(d["counts"])
    return s


class _ColumnFiles:
    """The writer of one message type while the cache is built (read_tlog's `writer`): each chunk's columns
    are appended to one raw file per column, so that memory stays bounded by the reader's chunk. It notes the
    row count, each column's dtype and shape, the range of the message's own time per system id, and whether
    the tlog timestamps and the own time never decrease (the block-wise analysis relies on it)."""

    def __init__(self, folder: str, schema):
        self.folder = folder
        self.schema = schema
        self.files: dict[str, object] = {}
        self.layout: dict[str, list] = {}
        self.n = 0
        self.bounds: dict[int, list[int]] = {}
        self.last_t_log = None
        self.last_own = None
        self.t_log_sorted = True
        self.own_sorted = True

    def append(self, arrays: dict[str, np.ndarray]) -> None:
        for c, v in arrays.items():
            f = self.files.get(c)
            if f is None:
                f = self.files[c] = open(os.path.join(self.folder, f"{self.schema.name}.{c}.bin"), "wb")  # noqa: SIM115
                self.layout[c] = [v.dtype.str, list(v.shape[1:])]
            f.write(memoryview(np.ascontiguousarray(v)).cast("B"))  # the reader's columns: contiguous already
        tl = arrays["__t_log_us"]
        self.n += int(tl.size)
        if tl.size:
            self.t_log_sorted = (
                self.t_log_sorted
                and bool(np.all(tl[1:] >= tl[:-1]))
                and (self.last_t_log is None or bool(tl[0] >= self.last_t_log))
            )
            self.last_t_log = int(tl[-1])
        tf = self.schema.time_field
        if tf in arrays and tl.size:
            own = arrays[tf].astype(np.int64)
            self.own_sorted = (
                self.own_sorted
                and bool(np.all(own[1:] >= own[:-1]))
                and (self.last_own is None or bool(own[0] >= self.last_own))
            )
            self.last_own = int(own[-1])
            sy = arrays["__sysid"]
            one = int(sy[0]) if int(sy.min()) == int(sy.max()) else None  # one vehicle (the usual case)
            for s in [one] if one is not None else np.unique(sy).tolist():
                v = own if one is not None else own[sy == s]
                lo, hi = int(v.min()), int(v.max())
                b = self.bounds.get(s)
                self.bounds[s] = [lo, hi] if b is None else [min(b[0], lo), max(b[1], hi)]

    def finish(self):
        for f in self.files.values():
            f.close()
        return None

    def meta(self) -> dict:
        return {"n": self.n, "columns": self.layout, "own_time_bounds": {str(k): v for k, v in self.bounds.items()},
                "t_log_sorted": self.t_log_sorted, "own_time_sorted": self.own_sorted}  # fmt: skip


def _close_fds(fds: dict) -> None:
    for fd in fds.values():
        with contextlib.suppress(OSError):
            os.close(fd)
    fds.clear()


class Store:
    """An opened columnar cache: what is in it (`meta`), and the columns read on demand: `read` copies a row
    range into memory (nothing stays mapped, so the resident memory is what the caller keeps), `memmap` maps
    a whole column, `tlog_data` gives a TlogData of memory-mapped columns.

    Every column file is opened when the store is: reads go through these descriptors, so a store keeps
    reading the cache it opened even when the folder is removed (`ground log cache clear`) or replaced by
    another process's build meanwhile."""

    def __init__(self, folder: str, path: str, meta: dict, temporary: bool = False):
        self.folder = folder
        self.path = path
        self.meta = meta
        self.temporary = temporary  # a cache of a log still being written: removed by close()
        self.stats = _stats_from_json(meta["stats"])
        self._fds: dict[tuple[str, str], int] = {}
        self._finalizer = weakref.finalize(self, _close_fds, self._fds)
        try:
            for name, m in meta["messages"].items():
                for c in m["columns"]:
                    self._fds[(name, c)] = os.open(os.path.join(folder, f"{name}.{c}.bin"), os.O_RDONLY)
        except BaseException:
            _close_fds(self._fds)
            raise

    def names(self) -> list[str]:
        return [n for n, m in self.meta["messages"].items() if m["n"]]

    def n(self, name: str) -> int:
        m = self.meta["messages"].get(name)
        return int(m["n"]) if m else 0

    def has(self, name: str, col: str) -> bool:
        m = self.meta["messages"].get(name)
        return bool(m) and col in m["columns"]

    def _file(self, name: str, col: str) -> tuple[int, np.dtype, tuple]:
        """(open descriptor, dtype, shape of a row) of one column."""
        dt, tail = self.meta["messages"][name]["columns"][col]
        return self._fds[(name, col)], np.dtype(dt), tuple(tail)

    def row_bytes(self, name: str, col: str) -> int:
        _fd, dt, tail = self._file(name, col)
        return dt.itemsize * int(np.prod(tail, dtype=np.int64))

    def read(self, name: str, col: str, i0: int = 0, i1: int | None = None, step: int = 1) -> np.ndarray:
        """Rows [i0, i1) (every step-th) of one column, in memory."""
        fd, dt, tail = self._file(name, col)
        n = self.n(name)
        i1 = n if i1 is None else min(i1, n)
        i0 = max(0, min(i0, i1))
        row = self.row_bytes(name, col)
        if step == 1:
            a = np.empty((i1 - i0) * row, dtype=np.uint8)
            got = 0
            while got < a.size:  # one pread returns at most ~2 GB
                k = os.preadv(fd, [memoryview(a)[got:]], i0 * row + got)
                if k <= 0:
                    raise OSError(f"{name}.{col}: the cache file is shorter than its meta.json says")
                got += k
            return a.view(dt).reshape((i1 - i0, *tail))
        # every step-th row, each read on its own: a strided look through a memory map would fault in (and
        # keep resident while mapped) most of the column's pages, as many as the log is long
        rows = range(i0, i1, step)
        buf = bytearray(len(rows) * row)
        for j, i in enumerate(rows):
            buf[j * row : (j + 1) * row] = os.pread(fd, row, i * row)
        return np.frombuffer(buf, dtype=dt).reshape((len(rows), *tail))

    def memmap(self, name: str, col: str) -> np.ndarray:
        fd, dt, tail = self._file(name, col)
        n = self.n(name)
        if n == 0:
            return np.zeros((0, *tail), dtype=dt)
        with os.fdopen(os.dup(fd), "rb") as f:  # the map holds its own reference to the file
            return np.memmap(f, dtype=dt, mode="r", shape=(n, *tail))

    def search(self, name: str, col: str, values: np.ndarray) -> np.ndarray:
        """Row indices where `values` would go (left) in a column that never decreases (block boundaries)."""
        mm = self.memmap(name, col)
        # values in the column's own dtype: a mixed comparison (uint64 against int64) would convert the whole
        # column in memory first
        out = np.searchsorted(mm, np.asarray(values).astype(mm.dtype), side="left")
        del mm
        return out

    def message(self, name: str, i0: int = 0, i1: int | None = None, mmap: bool = False) -> MessageColumns:
        cols = self.meta["messages"][name]["columns"]
        if mmap:
            arr = {c: self.memmap(name, c) for c in cols}
        else:
            arr = {c: self.read(name, c, i0, i1) for c in cols}
        t_log, sy, co = arr.pop("__t_log_us"), arr.pop("__sysid"), arr.pop("__compid")
        return _r().MessageColumns(_r().SCHEMA_BY_NAME[name], arr, t_log, sy, co)

    def tlog_data(self, names: Iterable[str] | None = None, mmap: bool = True) -> TlogData:
        names = list(self.meta["messages"]) if names is None else [n for n in names if n in self.meta["messages"]]
        msgs = {n: self.message(n, mmap=mmap) for n in names}
        return _r().TlogData(path=self.path, stats=self.stats, messages=msgs)

    def close(self) -> None:
        """Close the column files (maps made from them stay valid); remove a temporary cache."""
        self._finalizer()
        if self.temporary:
            shutil.rmtree(self.folder, ignore_errors=True)


def _load(folder: str, path: str, req: dict, fp: dict) -> tuple[Store | None, str]:
    """(the cache, "") or (None, why it cannot be used)."""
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
    store = None
    try:
        store = Store(folder, path, meta)
        for name, m in meta["messages"].items():
            if name not in _r().SCHEMA_BY_NAME:
                raise KeyError(name)
            for c in m["columns"]:
                fd = store._file(name, c)[0]
                if os.fstat(fd).st_size != m["n"] * store.row_bytes(name, c):
                    raise ValueError(f"{name}.{c}.bin has the wrong size")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        if store is not None:
            store.close()
        return None, f"cache unreadable ({exc})"
    return store, ""


def _build(folder: str, path: str, messages, columns, req: dict, fp: dict) -> Store:
    """Decode the log into folder (one streaming pass: the columns go to disk chunk by chunk)."""
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    writers: dict[str, _ColumnFiles] = {}

    def make(schema, _estimate):
        w = writers[schema.name] = _ColumnFiles(folder, schema)
        return w

    try:
        data = read_tlog(path, messages=messages, columns=columns, writer=make)
        meta = {"version": CACHE_VERSION, "log": os.path.abspath(path), "fingerprint": fp, "request": req,
                "stats": _stats_to_json(data.stats), "messages": {n: w.meta() for n, w in writers.items()}}  # fmt: skip
        with open(os.path.join(folder, "meta.json"), "w") as f:
            json.dump(meta, f)
    except BaseException:
        for w in writers.values():
            w.finish()
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return Store(folder, path, meta)


def open_store(
    path: str,
    messages: Iterable[str] | None = None,
    columns: Mapping[str, Sequence[str]] | None = None,
    cache_dir: str | None = None,
) -> tuple[Store, str]:
    """The log's columnar cache, built in one streaming pass when missing or stale: (store, what the cache did:
    "cache: used ...", "cache: built ...", "cache: rebuilt ... (why)", "cache: not kept (why)"). A store
    that is not kept lives in a temporary folder until `store.close()`."""
    messages = list(messages) if messages is not None else None
    req = request_of(messages, columns)
    folder = cache_path(path, cache_dir)
    fp = fingerprint(path)
    store, why = _load(folder, path, req, fp)
    if store is not None:
        return store, f"cache: used {folder}"
    tmp = f"{folder}.tmp{os.getpid()}"
    try:
        os.makedirs(os.path.dirname(folder) or ".", exist_ok=True)
        store = _build(tmp, path, messages, columns, req, fp)
    except OSError as exc:
        if isinstance(exc, FileNotFoundError) and not os.path.exists(path):
            raise
        shutil.rmtree(tmp, ignore_errors=True)
        # cannot write the cache folder: build it in a temporary one and drop it after use
        import tempfile  # noqa: PLC0415

        store = _build(tempfile.mkdtemp(prefix="am-log-cache-"), path, messages, columns, req, fp)
        store.temporary = True
        return store, f"cache: not kept (cannot write {folder}: {exc.strerror or exc})"
    if fingerprint(path) != fp:
        store.temporary = True
        return store, f"cache: not kept (the log grew while it was read: still being written; read {fp['size']} bytes)"
    kept, other = _install(tmp, folder, path, req, fp)
    if not kept:  # a cache that could not be put in place: use ours until closed
        store.temporary = True
        return store, f"cache: not kept (could not move it to {folder})"
    if other is not None:  # another process built the same cache at the same time and was first: use its copy
        store.close()
        shutil.rmtree(tmp, ignore_errors=True)
        return other, f"cache: built {folder} (another process built it at the same time; its copy is used)"
    store.folder = folder
    if why == "no cache yet":
        return store, f"cache: built {folder}"
    return store, f"cache: rebuilt {folder} ({why})"


def _install(tmp: str, folder: str, path: str, req: dict, fp: dict) -> tuple[bool, Store | None]:
    """Put the cache just built in `tmp` in place as `folder`, safe against other processes doing the same
    (two `ground log analyze` of one log at once): a rename, which is atomic and fails when the folder
    exists. When it exists and is a valid cache of this log as it is now (another builder was first), that
    one stays and is returned: (True, its store). When it is stale (another version, the log changed), it
    is renamed aside (atomic too) and removed, and the rename tried again. Returns (True, None) when ours
    was put in place, (False, None) when it could not be (the folder kept changing under us). A valid cache
    is never removed here: a process reading it keeps its files."""
    for _ in range(5):
        try:
            os.rename(tmp, folder)
            return True, None
        except OSError as exc:
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY, errno.EISDIR, errno.ENOTDIR):
                raise
        other, _why = _load(folder, path, req, fp)
        if other is not None:
            return True, other
        aside = f"{folder}.old{os.getpid()}"
        try:
            os.rename(folder, aside)
        except FileNotFoundError:
            continue  # another process moved it first
        except OSError as exc:
            if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                raise
            shutil.rmtree(aside, ignore_errors=True)  # a leftover of ours in the way: next turn
            continue
        shutil.rmtree(aside, ignore_errors=True)
    return False, None


def read_cached(
    path: str,
    messages: Iterable[str] | None = None,
    columns: Mapping[str, Sequence[str]] | None = None,
    cache_dir: str | None = None,
    use_cache: bool = True,
) -> tuple[TlogData, str]:
    """read_tlog through the cache: (data, what the cache did, as open_store says; "" with use_cache False).
    The columns are memory-mapped from the cache; a cache that is not kept is read into memory first."""
    if not use_cache:
        return read_tlog(path, messages=messages, columns=columns), ""
    store, note = open_store(path, messages, columns, cache_dir)
    if store.temporary:
        data = store.tlog_data(mmap=False)
        store.close()
        return data, note
    return store.tlog_data(mmap=True), note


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
