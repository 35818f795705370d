"""What an analysis of a log is, without the machinery that computes it: the configuration, the result, and
the result kept in a log's cache (`results/` in the cache folder), so that `ground log analyze|plot|report`
of an unchanged log read it back without loading the reader (numba, the generated dialect).

A kept result is keyed by the configuration, whether plot series are kept, the run's ground plane (run.json),
and a hash of the analysis code (ground/logs/*.py that compute it): any change of these, or of the log (the
cache's fingerprint), means the analysis runs again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass, field

import numpy as np

# what analyze and the replay view (ground.view.track) need from a log: the fields the cache holds
NEEDED_COLUMNS: dict[str, list[str] | None] = {
    "ODOMETRY": ["time_usec", "x", "y", "z", "q", "vx", "vy", "vz"],
    "CONTROLLER_STATUS": ["time_usec", "pos_ref", "att_ref", "dob_force", "dob_torque", "saturated"],
    "DISTURBANCE_TRUTH": ["time_usec", "lumped_force", "lumped_torque"],
    "CONTACT_WRENCH": ["time_usec", "normal_force", "in_contact", "force_ned"],
    "CONTACT_STATUS": ["time_usec", "force_target", "force_measured", "in_contact", "state"],
    "FORCE_TARGET": ["time_usec", "force"],
    "HIL_SENSOR": ["time_usec"],
    "HIL_ACTUATOR_CONTROLS": ["time_usec", "controls[0:6]", "mode"],
    "JOINT_STATE": ["time_usec", "position"],
    "HEARTBEAT": None,
    "STATUSTEXT": None,
    "COMMAND_LONG": ["command", "target_system"],
    "COMMAND_ACK": ["command", "result"],
    "LOCAL_POSITION_NED": ["time_boot_ms", "x", "y", "z"],
    "POSITION_TARGET_LOCAL_NED": ["time_boot_ms", "type_mask", "x", "y", "z"],
    "ATTITUDE": ["time_boot_ms", "roll", "pitch", "yaw"],
    "ATTITUDE_TARGET": ["time_boot_ms", "type_mask", "q"],
    "GLOBAL_POSITION_INT": ["time_boot_ms", "lat", "lon", "relative_alt"],
    "ATTITUDE_QUATERNION": ["time_boot_ms", "q1", "q2", "q3", "q4"],  # for the replay view (one cache for both)
}


@dataclass(frozen=True)
class AnalysisConfig:
    window_s: tuple[float, float] = (0.0, 20.0)  # metrics window after the run start, s
    steady_state_s: float = 5.0  # steady state = the last this many seconds of the run
    force_settle_s: float = 2.0  # force metrics start this long after the first contact
    force_target_n: float | None = None  # used when the log carries no force target
    contact_loss_min_s: float = 0.0  # shorter losses of contact are not counted as events
    step_us: int | None = None  # expected loop step (default: the median step of HIL_SENSOR)
    sysid: int | None = None  # the vehicle analysed (default: the log's own, ground.logs.systems)
    compid: int | None = None
    ground_height_m: float = 0.25  # "on the ground" below this CoM height above the ground (ground.logs.phases)
    ground_z_m: float | None = None  # ground plane height (world z up), m; None: the run's (run.json), else 0


@dataclass
class Analysis:
    path: str
    config: dict
    summary: dict
    tracking: dict | None = None
    attitude: dict | None = None
    observer: dict | None = None
    contact: dict | None = None
    saturation: dict | None = None
    timing: dict | None = None
    phases: dict | None = None
    cache: str = ""  # what the columnar cache did (ground.logs.cache), "" when not used
    unavailable: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    reader: dict = field(default_factory=dict)
    series: dict = field(default_factory=dict, repr=False)  # time series for plots (not serialised)

    def to_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k != "series"}
        return _jsonable(d)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


CODE_FILES = ("analyze.py", "blocks.py", "phases.py", "systems.py", "decimate.py", "reader.py", "cache.py",
              "_scan.py", "result.py")  # fmt: skip


def run_ground_plane(log_path: str) -> tuple[float, str] | None:
    """(ground plane height in m, world z up, or NaN when the run had no ground; where it came from) from the
    run.json beside a log, or None when there is none or it does not say."""
    p = os.path.join(os.path.dirname(os.path.abspath(log_path)), "run.json")
    try:
        with open(p) as f:
            g = json.load(f)["sim_config"]["config"]["ground"]
        z = float(g["height_w_m"]) if g.get("enabled", True) else math.nan
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return z, f"{p} (sim_config ground)"


def result_key(cfg: AnalysisConfig, keep_series: bool, ground_plane) -> str:
    h = hashlib.sha1()
    here = os.path.dirname(os.path.abspath(__file__))
    for f in CODE_FILES:
        with open(os.path.join(here, f), "rb") as fh:
            h.update(fh.read())
    gp = list(ground_plane) if ground_plane else None
    h.update(json.dumps([asdict(cfg), keep_series, gp], default=str, sort_keys=True).encode())
    return h.hexdigest()[:16]


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def save_result(folder: str, key: str, res: Analysis) -> None:
    """Keep `res` in the cache folder (nothing when it cannot be written)."""
    d = os.path.join(folder, "results")
    with contextlib.suppress(OSError):
        os.makedirs(d, exist_ok=True)
        body = {k: _plain(v) for k, v in asdict(res).items() if k not in ("series", "cache")}
        arrays = {f"{k}|{n}": v for k, s in res.series.items() for n, v in s.items() if isinstance(v, np.ndarray)}
        nones = [[k, n] for k, s in res.series.items() for n, v in s.items() if not isinstance(v, np.ndarray)]
        tmp = f"{key}.tmp{os.getpid()}"  # two processes saving the same result at once: each its own files
        np.savez(os.path.join(d, tmp + ".npz"), **arrays)
        with open(os.path.join(d, tmp + ".json"), "w") as f:
            json.dump({"analysis": body, "series_none": nones}, f)
        os.replace(os.path.join(d, tmp + ".npz"), os.path.join(d, key + ".npz"))
        os.replace(os.path.join(d, tmp + ".json"), os.path.join(d, key + ".json"))


def load_result(folder: str, key: str) -> Analysis | None:
    """The result kept under `key`, or None."""
    d = os.path.join(folder, "results")
    try:
        with open(os.path.join(d, key + ".json")) as f:
            body = json.load(f)
        series: dict = {}
        with np.load(os.path.join(d, key + ".npz")) as z:
            for k in z.files:
                a, b = k.split("|", 1)
                series.setdefault(a, {})[b] = z[k]
        for a, b in body["series_none"]:
            series.setdefault(a, {})[b] = None
        return Analysis(**body["analysis"], series=series)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def kept_result(path: str, cfg: AnalysisConfig, keep_series: bool, cache_dir: str | None) -> Analysis | None:
    """The analysis kept in the log's cache when the cache is valid for the log as it is now (its version,
    fingerprint and columns: ground.logs.cache), else None. Loads neither the reader nor the dialect."""
    from ground.logs import cache  # noqa: PLC0415

    folder = cache.cache_path(path, cache_dir)
    try:
        with open(os.path.join(folder, "meta.json")) as f:
            meta = json.load(f)
        ok = (meta.get("version") == cache.CACHE_VERSION and meta.get("fingerprint") == cache.fingerprint(path)
              and meta.get("request") == cache.request_of(list(NEEDED_COLUMNS),
                                                          {k: v for k, v in NEEDED_COLUMNS.items() if v}))  # fmt: skip
    except (OSError, ValueError):
        return None
    if not ok:
        return None
    res = load_result(folder, result_key(cfg, keep_series, run_ground_plane(path)))
    if res is not None:
        res.cache = f"cache: used {folder} (analysis kept from an earlier run)"
    return res
