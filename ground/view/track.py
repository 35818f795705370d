"""What the view shows, as time-indexed samples in the spec's frames (world NWU, body FLU, SI units).

`track_from_store` (a log's columnar cache, read a block of records at a time: memory bounded by the view's
samples whatever the log's length) and `track_from_log` (a decoded log) build the same `Track` at a uniform
view rate (at most `max_samples` samples, so a one-hour 1 kHz sim.tlog becomes 50 Hz, a four-hour one 14 Hz):
each field is the last value of its message at or before the sample time (a sample-and-hold, so the view never
shows a value from the future). Sources, best first: pose ODOMETRY, else LOCAL_POSITION_NED +
ATTITUDE_QUATERNION; joints JOINT_STATE; tip force CONTACT_WRENCH; force target CONTACT_STATUS, else
FORCE_TARGET; contact-task state CONTACT_STATUS; reference and DOB force estimate CONTROLLER_STATUS, else
POSITION_TARGET_LOCAL_NED for the reference; mode the vehicle's HEARTBEAT, arming HIL_ACTUATOR_CONTROLS.mode
else the HEARTBEAT (as `ground log analyze` takes them). Events (mode changes, arming, failsafes, first contact
and losses of contact) are listed with their times. Wire frames are converted by protocol.frames only.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field

import numpy as np

from ground.logs.reader import TlogData, read_tlog
from protocol import frames
from protocol.mav import dialect

log = logging.getLogger(__name__)

DEFAULT_MAX_SAMPLES = 200_000
MAX_VIEW_HZ = 50.0

# the message types (and fields) the view reads: a small part of a sim.tlog, so that it opens fast
VIEW_COLUMNS: dict[str, list[str]] = {
    "ODOMETRY": ["x", "y", "z", "q"],
    "LOCAL_POSITION_NED": ["x", "y", "z"],
    "ATTITUDE_QUATERNION": ["q1", "q2", "q3", "q4"],
    "JOINT_STATE": ["position"],
    "CONTACT_WRENCH": ["force_ned", "normal_force", "in_contact"],
    "CONTACT_STATUS": ["force_target", "state", "in_contact"],
    "FORCE_TARGET": ["force"],
    "CONTROLLER_STATUS": ["pos_ref", "dob_force"],
    "POSITION_TARGET_LOCAL_NED": ["x", "y", "z", "type_mask"],
    "HIL_ACTUATOR_CONTROLS": ["time_usec", "mode"],  # arming, every step (as `ground log analyze` takes it)
    "HEARTBEAT": [],
    "STATUSTEXT": [],
}

CONTACT_STATE_NAMES = {
    int(k): v.name.replace("AM_CONTACT_STATE_", "") for k, v in dialect.enums.get("AM_CONTACT_STATE", {}).items()
}


@dataclass
class Sample:
    """The vehicle at one instant (world NWU, body FLU)."""

    t_s: float
    pos_w_m: np.ndarray  # (3,)
    quat_w_b: np.ndarray  # (4,) w, x, y, z of R_w_b
    q_rad: np.ndarray  # (2,) joint angles
    force_tip_w_n: np.ndarray  # (3,) environment force on the tip
    normal_force_n: float
    in_contact: bool
    force_target_n: float
    dob_force_w_n: np.ndarray  # (3,) DOB force estimate
    pos_ref_w_m: np.ndarray  # (3,) position reference
    mode: str
    armed: bool
    contact_state: str


@dataclass
class Track:
    """Samples of a run on one clock (`t_s`: seconds from the run start), plus its events."""

    t_s: np.ndarray
    pos_w_m: np.ndarray
    quat_w_b: np.ndarray
    q_rad: np.ndarray
    force_tip_w_n: np.ndarray
    normal_force_n: np.ndarray
    in_contact: np.ndarray
    force_target_n: np.ndarray
    dob_force_w_n: np.ndarray
    pos_ref_w_m: np.ndarray
    mode_idx: np.ndarray
    armed: np.ndarray
    contact_state: np.ndarray
    mode_names: list[str] = field(default_factory=lambda: ["?"])
    events: list[tuple[float, str]] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)
    has_ref: bool = False

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if len(self) else 0.0

    def index_at(self, t_s: float) -> int:
        """The last sample at or before t_s (clamped to the track)."""
        i = int(np.searchsorted(self.t_s, t_s, side="right")) - 1
        return min(max(i, 0), len(self) - 1)

    def sample(self, i: int) -> Sample:
        return Sample(
            t_s=float(self.t_s[i]),
            pos_w_m=self.pos_w_m[i],
            quat_w_b=self.quat_w_b[i],
            q_rad=self.q_rad[i],
            force_tip_w_n=self.force_tip_w_n[i],
            normal_force_n=float(self.normal_force_n[i]),
            in_contact=bool(self.in_contact[i]),
            force_target_n=float(self.force_target_n[i]),
            dob_force_w_n=self.dob_force_w_n[i],
            pos_ref_w_m=self.pos_ref_w_m[i],
            mode=self.mode_names[int(self.mode_idx[i])],
            armed=bool(self.armed[i]),
            contact_state=CONTACT_STATE_NAMES.get(int(self.contact_state[i]), str(int(self.contact_state[i]))),
        )


def _sorted_times(logd: TlogData, name: str):
    """(t_s sorted, order) of a message's records, or None when absent."""
    if name not in logd:
        return None
    t = logd.time_s(name)
    if t.size > 1 and np.any(np.diff(t) < 0):
        order = np.argsort(t, kind="stable")
        return t[order], order
    return t, slice(None)


def _hold_idx(t_src: np.ndarray, t_at: np.ndarray) -> np.ndarray:
    """Index of the last source sample at or before each t_at (0 before the first)."""
    return np.clip(np.searchsorted(t_src, t_at, side="right") - 1, 0, t_src.size - 1)


def _held(logd, name, t_at, cols):
    """Arrays of fields `cols` of message `name` held at t_at, or None."""
    st = _sorted_times(logd, name)
    if st is None:
        return None
    t, order = st
    idx = _hold_idx(t, t_at)
    m = logd[name]
    return [np.asarray(m[c][order])[idx] for c in cols]


class _Decoded:
    """The view's source: a log decoded into memory (or memory-mapped as a whole)."""

    def __init__(self, logd: TlogData) -> None:
        self.logd = logd
        self.path = logd.path

    def __contains__(self, name: str) -> bool:
        return name in self.logd

    def n(self, name: str) -> int:
        return len(self.logd[name]) if name in self.logd else 0

    def span_s(self, name: str) -> tuple[float, float]:
        t, _ = _sorted_times(self.logd, name)
        return float(t[0]), float(t[-1])

    def held(self, name: str, t_at: np.ndarray, cols: list[str]):
        return _held(self.logd, name, t_at, cols)

    def run_start(self) -> float:
        from ground.logs import analyze  # noqa: PLC0415

        return analyze.run_start(self.logd)

    def summarize(self, t0: float) -> dict:
        from ground.logs import analyze  # noqa: PLC0415

        return analyze.summarize(self.logd, t0)


STORE_BLOCK_ROWS = 1 << 20  # records of one message type read at once from the cache (at most ~30 MB)
# read whole from the cache for the events (the summary): the low-rate messages it looks at
_EVENT_MESSAGES = ("HEARTBEAT", "STATUSTEXT", "COMMAND_LONG", "COMMAND_ACK")


class _Stored:
    """The view's source: a log's columnar cache (ground.logs.cache.Store), read a block of records at a time,
    so that memory holds the view's samples and one block whatever the log's length. The held values equal
    `_Decoded`'s on the same log (records in time order, as the cache notes; a message out of order is read
    whole)."""

    def __init__(self, store, block_rows: int = STORE_BLOCK_ROWS) -> None:
        from ground.logs import blocks  # noqa: PLC0415

        self.store = store
        self.path = store.path
        self.block_rows = block_rows
        self.t0, self.t_end, self.span, self.first_us, self.clock = blocks.time_base(store)
        self._whole: dict[str, TlogData] = {}

    def __contains__(self, name: str) -> bool:
        return self.store.n(name) > 0

    def n(self, name: str) -> int:
        return self.store.n(name)

    def _time_field(self, name: str) -> str | None:
        from ground.logs.reader import SCHEMA_BY_NAME  # noqa: PLC0415

        tf = SCHEMA_BY_NAME[name].time_field
        m = self.store.meta["messages"][name]
        ok = tf is not None and tf in m["columns"] and m.get("own_time_sorted", False)
        return tf if ok else None

    def _own_s(self, name: str, tf: str, i0: int, i1: int, step: int = 1) -> np.ndarray:
        scale = 1e-6 if tf == "time_usec" else 1e-3
        return self.store.read(name, tf, i0, i1, step).astype(np.float64) * scale

    def _decoded(self, name: str) -> _Decoded:
        """One message type read whole (out of time order, or without its own time)."""
        from ground.logs.reader import TlogData  # noqa: PLC0415

        d = self._whole.get(name)
        if d is None:
            d = self._whole[name] = TlogData(path=self.path, stats=self.store.stats,
                                             messages={name: self.store.message(name)})
            d._clock = self.clock
        return _Decoded(d)

    def span_s(self, name: str) -> tuple[float, float]:
        tf = self._time_field(name)
        if tf is None:
            return self._decoded(name).span_s(name)
        n = self.store.n(name)
        return float(self._own_s(name, tf, 0, 1)[0]), float(self._own_s(name, tf, n - 1, n)[0])

    def held(self, name: str, t_at: np.ndarray, cols: list[str]):
        n = self.store.n(name)
        if n == 0:
            return None
        tf = self._time_field(name)
        if tf is None:
            return self._decoded(name).held(name, t_at, cols)
        out = [None] * len(cols)
        # block k holds the records whose time is in [first time of block k, first time of block k + 1): the
        # samples in that range are held from it (those before the first record, from record 0)
        firsts = self._own_s(name, tf, 0, n, self.block_rows)
        starts = np.searchsorted(t_at, firsts, side="left")
        starts[0] = 0
        ends = np.append(starts[1:], t_at.size)
        for k, (j0, j1) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
            if j1 <= j0:
                continue
            i0, i1 = k * self.block_rows, min(n, (k + 1) * self.block_rows)
            idx = _hold_idx(self._own_s(name, tf, i0, i1), t_at[j0:j1])
            r0, r1 = int(idx[0]), int(idx[-1]) + 1  # only the rows the samples take
            for c, col in enumerate(cols):
                v = self.store.read(name, col, i0 + r0, i0 + r1)[idx - r0]
                if out[c] is None:
                    out[c] = np.empty((t_at.size, *v.shape[1:]), dtype=v.dtype)
                out[c][j0:j1] = v
        return out

    def run_start(self) -> float:
        return self.t0

    def summarize(self, t0: float) -> dict:
        """analyze.summarize of the low-rate messages, plus the arming signal HIL_ACTUATOR_CONTROLS.mode (every
        step of a sim.tlog) kept as its changes only: the same modes, arming and failsafes as on the whole log."""
        from ground.logs import analyze  # noqa: PLC0415
        from ground.logs.reader import TlogData  # noqa: PLC0415

        names = [n for n in _EVENT_MESSAGES if self.store.n(n)]
        small = self.store.tlog_data(names, mmap=False)
        hac = self._mode_changes("HIL_ACTUATOR_CONTROLS")
        if hac is not None:
            small.messages["HIL_ACTUATOR_CONTROLS"] = hac
        small = TlogData(path=small.path, stats=small.stats, messages=small.messages)
        small._clock = self.clock
        return analyze.summarize(small, t0, bounds=(self.t0, self.t_end, self.span, self.first_us))

    def _mode_changes(self, name: str):
        """The records of `name` where its `mode` changes (and the first), block by block, or None."""
        from ground.logs.reader import SCHEMA_BY_NAME, MessageColumns  # noqa: PLC0415

        st = self.store
        n = st.n(name)
        if n == 0 or not st.has(name, "mode"):
            return None
        tf = self._time_field(name)
        if tf is None:
            return st.message(name)
        parts: list[dict[str, np.ndarray]] = []
        last = None
        for i0 in range(0, n, self.block_rows):
            i1 = min(n, i0 + self.block_rows)
            mode = st.read(name, "mode", i0, i1)
            prev = np.concatenate([mode[:1] if last is None else [last], mode[:-1]])
            ch = np.flatnonzero(mode != prev)
            if last is None:
                ch = np.concatenate([[0], ch[ch > 0]])
            last = mode[-1]
            if ch.size:
                parts.append({c: st.read(name, c, i0, i1)[ch] for c in (tf, "__t_log_us", "__sysid", "__compid")}
                             | {"mode": mode[ch]})
        cols = {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}
        return MessageColumns(SCHEMA_BY_NAME[name], {tf: cols[tf], "mode": cols["mode"]}, cols["__t_log_us"],
                              cols["__sysid"], cols["__compid"])


# from the run's gcs.tlog beside a sim.tlog: what the sim link does not carry (modes, arming, STATUSTEXT, the
# contact task's state); its clock is the same simulated time
COMPANION_COLUMNS: dict[str, list[str]] = {
    "HEARTBEAT": [], "STATUSTEXT": [], "CONTACT_STATUS": ["force_target", "state"],
}


def read_view_log(path: str | os.PathLike, use_cache: bool = True) -> TlogData:
    """What the view needs from a .tlog (TlogError for a missing or bad file): through the log's columnar cache
    (ground.logs.cache, the one `ground log analyze` builds and uses: memory-mapped columns, built on the first
    reading), or decoded into memory with use_cache False."""
    if not use_cache:
        return read_tlog(path, messages=list(VIEW_COLUMNS), columns={k: v for k, v in VIEW_COLUMNS.items() if v})
    from ground.logs import cache  # noqa: PLC0415
    from ground.logs.result import NEEDED_COLUMNS  # noqa: PLC0415

    cols = {k: v for k, v in NEEDED_COLUMNS.items() if v}
    logd, note = cache.read_cached(os.fspath(path), list(NEEDED_COLUMNS), cols)
    if note and not note.startswith(("cache: used", "cache: built")):
        log.info("%s", note)
    logd.messages = {k: v for k, v in logd.messages.items() if k in VIEW_COLUMNS}
    return logd


def open_view_store(path: str | os.PathLike):
    """The log's columnar cache (ground.logs.cache.open_store with the request `ground log analyze` makes, so that
    both share one cache: built on the first reading, in one streaming pass), for `track_from_store`; the caller
    closes it. TlogError for a missing or bad file."""
    from ground.logs import cache  # noqa: PLC0415
    from ground.logs.result import NEEDED_COLUMNS  # noqa: PLC0415

    cols = {k: v for k, v in NEEDED_COLUMNS.items() if v}
    store, note = cache.open_store(os.fspath(path), list(NEEDED_COLUMNS), cols)
    log.info("%s", note)
    return store


def read_companion(path: str | os.PathLike) -> TlogData | None:
    """The gcs.tlog of the same run when `path` is a sim.tlog with one beside it (else None)."""
    p = os.fspath(path)
    if os.path.basename(p) != "sim.tlog":
        return None
    g = os.path.join(os.path.dirname(os.path.abspath(p)), "gcs.tlog")
    if not os.path.isfile(g) or os.path.getsize(g) == 0:
        return None
    try:
        return read_tlog(g, messages=list(COMPANION_COLUMNS),
                         columns={k: v for k, v in COMPANION_COLUMNS.items() if v}, require_records=False)
    except Exception as exc:  # noqa: BLE001 - the replay works without it
        log.warning("%s: not used (%s)", g, exc)
        return None


def track_from_log(
    logd: TlogData, max_samples: int = DEFAULT_MAX_SAMPLES, max_hz: float = MAX_VIEW_HZ,
    companion: TlogData | None = None,
) -> Track:
    """Resample a decoded log for the view. `companion`: the run's gcs.tlog (`read_companion`), for modes,
    arming, failsafes and the contact task's state when `logd` lacks them. Raises ValueError when the log has
    no vehicle pose."""
    return _track(_Decoded(logd), max_samples, max_hz, companion)


def track_from_store(
    store, max_samples: int = DEFAULT_MAX_SAMPLES, max_hz: float = MAX_VIEW_HZ, companion: TlogData | None = None,
    block_rows: int = STORE_BLOCK_ROWS,
) -> Track:
    """track_from_log of the log in a columnar cache (ground.logs.cache.open_store), read a block at a time:
    the same track, in memory bounded by the view's samples and one block, whatever the log's length."""
    return _track(_Stored(store, block_rows), max_samples, max_hz, companion)


def _track(src, max_samples: int, max_hz: float, companion: TlogData | None) -> Track:
    from ground.logs import analyze  # noqa: PLC0415 - mode names and events: one implementation

    t0 = src.run_start()
    pname = next((nm for nm in ("ODOMETRY", "LOCAL_POSITION_NED") if nm in src), None)
    if pname is None:
        raise ValueError(f"{src.path}: no vehicle pose (ODOMETRY or LOCAL_POSITION_NED) to show")
    t_first, t_last = src.span_s(pname)
    span = max(t_last - t_first, 1e-3)
    hz = min(max_hz, max(1.0, (max_samples - 1) / span))
    n = max(2, min(max_samples, int(span * hz) + 1))
    t_at = np.linspace(t_first, t_last, n)
    sources = {"pose": pname}

    x, y, z = src.held(pname, t_at, ["x", "y", "z"])
    pos_w = frames.flip_vec3_array(np.stack([x, y, z], axis=1))
    quat = None
    if pname == "ODOMETRY":
        (q,) = src.held("ODOMETRY", t_at, ["q"])
        quat = q
    else:
        h = src.held("ATTITUDE_QUATERNION", t_at, ["q1", "q2", "q3", "q4"])
        if h is not None:
            quat = np.stack(h, axis=1)
            sources["attitude"] = "ATTITUDE_QUATERNION"
    quat_w_b = frames.flip_quat_array(quat) if quat is not None else np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))

    h = src.held("JOINT_STATE", t_at, ["position"])
    q_rad = h[0].astype(np.float64) if h is not None else np.zeros((n, 2))
    zeros3 = np.zeros((n, 3))
    h = src.held("CONTACT_WRENCH", t_at, ["force_ned", "normal_force", "in_contact"])
    if h is not None:
        force_tip, fn, inc = frames.flip_vec3_array(h[0]), h[1].astype(np.float64), h[2] != 0
        sources["force"] = "CONTACT_WRENCH"
    else:
        force_tip, fn, inc = zeros3, np.zeros(n), np.zeros(n, bool)
    cst = np.zeros(n, np.int64)
    h = src.held("CONTACT_STATUS", t_at, ["force_target", "state", "in_contact"])
    hc = _held(companion, "CONTACT_STATUS", t_at, ["force_target", "state"]) if companion is not None else None
    if h is not None:
        target, cst = h[0].astype(np.float64), h[1].astype(np.int64)
        if "force" not in sources:
            inc = h[2] != 0
        sources["target"] = "CONTACT_STATUS"
    elif hc is not None:
        target, cst = hc[0].astype(np.float64), hc[1].astype(np.int64)
        sources["target"] = "CONTACT_STATUS (gcs.tlog)"
    else:
        h = src.held("FORCE_TARGET", t_at, ["force"])
        target = h[0].astype(np.float64) if h is not None else np.zeros(n)
        if h is not None:
            sources["target"] = "FORCE_TARGET"
    has_ref = False
    h = src.held("CONTROLLER_STATUS", t_at, ["pos_ref", "dob_force"])
    if h is not None:
        ref, dob = frames.flip_vec3_array(h[0]), frames.flip_vec3_array(h[1])
        has_ref = True
        sources["reference"] = sources["dob"] = "CONTROLLER_STATUS"
    else:
        dob = zeros3
        h = src.held("POSITION_TARGET_LOCAL_NED", t_at, ["x", "y", "z"])
        if h is not None:
            ref = frames.flip_vec3_array(np.stack(h, axis=1))
            has_ref = True
            sources["reference"] = "POSITION_TARGET_LOCAL_NED"
        else:
            ref = pos_w.copy()

    mode_names = ["?"]
    mode_idx = np.zeros(n, np.int64)
    armed = np.zeros(n, bool)
    events: list[tuple[float, str]] = []
    if companion is not None and "HEARTBEAT" in companion and len(companion["HEARTBEAT"]) > src.n("HEARTBEAT"):
        summary = analyze.summarize(companion, t0)
        sources["events"] = "gcs.tlog"
    else:
        summary = src.summarize(t0)
    if summary["modes"]:
        mode_names = sorted({m["mode"] for m in summary["modes"]})
        tm = np.array([m["t_s"] + t0 for m in summary["modes"]])
        vals = np.array([mode_names.index(m["mode"]) for m in summary["modes"]])
        k = np.searchsorted(tm, t_at, side="right") - 1
        mode_idx = np.where(k >= 0, vals[np.clip(k, 0, None)], 0)
        if np.any(k < 0):
            mode_names.append("?")
            mode_idx = np.where(k >= 0, mode_idx, len(mode_names) - 1)
        events += [(m["t_s"], f"mode {m['mode']}") for m in summary["modes"]]
    if summary["arming"]:
        ta = np.array([a["t_s"] + t0 for a in summary["arming"]])
        va = np.array([a["armed"] for a in summary["arming"]])
        k = np.searchsorted(ta, t_at, side="right") - 1
        armed = np.where(k >= 0, va[np.clip(k, 0, None)], False)
        events += [(a["t_s"], "armed" if a["armed"] else "disarmed") for a in summary["arming"]]
    events += [(f["t_s"], f"failsafe: {f['text']}") for f in summary["failsafes"]]
    # contact: each start and end of in_contact on the view's samples
    edges = np.flatnonzero(np.diff(inc.astype(np.int8)))
    for i in edges[:500].tolist():
        events.append((float(t_at[i + 1] - t0), "contact" if inc[i + 1] else "contact lost"))
    events.sort(key=lambda e: e[0])
    return Track(
        t_s=t_at - t0,
        pos_w_m=pos_w,
        quat_w_b=quat_w_b,
        q_rad=q_rad,
        force_tip_w_n=force_tip,
        normal_force_n=fn,
        in_contact=inc,
        force_target_n=target,
        dob_force_w_n=dob,
        pos_ref_w_m=ref,
        mode_idx=mode_idx,
        armed=armed,
        contact_state=cst,
        mode_names=mode_names,
        events=[(max(0.0, t), label) for t, label in events],
        sources=sources,
        has_ref=has_ref,
    )


# --- a cache of resampled tracks: a second `ground log view` of the same file loads in well under a second --
TRACK_CACHE_VERSION = 1
CACHE_KEEP = 8
_ARRAYS = ("t_s", "pos_w_m", "quat_w_b", "q_rad", "force_tip_w_n", "normal_force_n", "in_contact", "force_target_n",
           "dob_force_w_n", "pos_ref_w_m", "mode_idx", "armed", "contact_state")


def cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "aerial-manipulator", "view")


def _cache_key(path: str | os.PathLike, max_samples: int) -> str:
    import hashlib  # noqa: PLC0415

    parts = [str(TRACK_CACHE_VERSION), str(max_samples)]
    p = os.path.abspath(os.fspath(path))
    for f in (p, os.path.join(os.path.dirname(p), "gcs.tlog")):
        try:
            st = os.stat(f)
            parts += [f, str(st.st_size), str(st.st_mtime_ns)]
        except OSError:
            parts.append("-")
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:32]


def load_cached_track(path: str | os.PathLike, max_samples: int = DEFAULT_MAX_SAMPLES) -> Track | None:
    """The track of this file (same size and modification time) if an earlier view cached it, else None."""
    import json  # noqa: PLC0415

    f = os.path.join(cache_dir(), _cache_key(path, max_samples) + ".npz")
    try:
        with np.load(f, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in _ARRAYS}
    except (OSError, KeyError, ValueError):
        return None
    return Track(**arrays, mode_names=meta["mode_names"], events=[tuple(e) for e in meta["events"]],
                 sources=meta["sources"], has_ref=meta["has_ref"])


def save_cached_track(path: str | os.PathLike, track: Track, max_samples: int = DEFAULT_MAX_SAMPLES) -> None:
    """Cache a track (best effort: a cache that cannot be written is only logged)."""
    import json  # noqa: PLC0415

    d = cache_dir()
    f = os.path.join(d, _cache_key(path, max_samples) + ".npz")
    meta = json.dumps({"mode_names": track.mode_names, "events": track.events, "sources": track.sources,
                       "has_ref": track.has_ref})
    try:
        os.makedirs(d, exist_ok=True)
        tmp = f + f".{os.getpid()}.part.npz"
        np.savez(tmp, meta=np.array(meta), **{k: getattr(track, k) for k in _ARRAYS})
        os.replace(tmp, f)
        _prune(d)
    except OSError as exc:
        log.warning("view cache not written (%s)", exc)


def _prune(d: str, keep: int = CACHE_KEEP) -> None:
    """Keep the `keep` most recently written tracks (a one-hour run's track is about 40 MB)."""
    files = sorted((os.path.join(d, f) for f in os.listdir(d) if f.endswith(".npz")), key=os.path.getmtime)
    for f in files[:-keep]:
        os.remove(f)
