"""Flight phases of a log: disarmed, on the ground, in the air, in contact.

A phase holds from one change of its signals to the next (zero-order hold of each signal):
- disarmed: the vehicle is not armed. Arming from HIL_ACTUATOR_CONTROLS.mode (sim.tlog: the flight stack's
  answer every step, MAV_MODE_FLAG_SAFETY_ARMED) where the log has it, else from the vehicle's HEARTBEAT
  base_mode (gcs.tlog, 1 Hz). A HEARTBEAT with base_mode 0 and custom_mode 0 reports no mode (the flight
  stack's one sim-link heartbeat) and is not read as "disarmed".
- in contact: armed and the tip in contact (CONTACT_WRENCH.in_contact in sim.tlog, CONTACT_STATUS.in_contact
  in gcs.tlog).
- on the ground: armed, not in contact, the body's centre of mass less than `ground_height_m` above the
  ground plane (the vehicle rests on its gear with its CoM 0.15 m up). The plane's height is the run's
  (run.json beside the log: sim_config ground.height_w_m, -100 m in the paper scenarios; no ground phase
  when the run's ground is disabled), else `--ground-z`, else z = 0.
- in the air: armed, not in contact, higher than that.
Before a signal's first sample its value is unknown; the phase is then taken from the signals known (a log
without any arming source counts as armed, and says so).
All times in seconds on the analysis clock (`TlogData.time_s`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground.logs.reader import TlogData
from ground.logs.result import run_ground_plane  # noqa: F401 - its one home; ph.run_ground_plane stays
from protocol.mav import dialect

DISARMED, GROUND, AIR, CONTACT = 0, 1, 2, 3
NAMES = ("disarmed", "on_ground", "in_air", "in_contact")
FLYING = (AIR, CONTACT)  # phases where the observers and the controller are at work

_ARMED = dialect.MAV_MODE_FLAG_SAFETY_ARMED


def same_times_at(t_src: np.ndarray, t_at: np.ndarray) -> int:
    """The offset o where t_at (strictly increasing) is exactly t_src[o : o + len(t_at)] and no later sample
    of t_src has t_at's last time, else -1. Then a hold of t_src's samples at t_at (the last sample at or
    before each time: searchsorted(side="right") - 1) is that run and needs no search: the usual case of
    two streams sent at each step, or of a block of the log against the whole."""
    n = t_at.size
    if n == 0 or t_src.size < n:
        return -1
    o = int(np.searchsorted(t_src, t_at[0], side="left"))
    if o + n > t_src.size or t_src[o] != t_at[0] or t_src[o + n - 1] != t_at[-1]:
        return -1
    if o + n < t_src.size and t_src[o + n] == t_at[-1]:
        return -1
    if not np.array_equal(t_src[o : o + n], t_at) or (n > 1 and not bool(np.all(t_at[1:] > t_at[:-1]))):
        return -1
    return o


@dataclass
class Signal:
    """A piecewise-constant signal: its sample times (sorted), values, and where it came from."""

    source: str
    t_s: np.ndarray
    v: np.ndarray

    def at(self, t_s: np.ndarray, default) -> np.ndarray:
        if t_s.size == self.t_s.size and np.array_equal(t_s, self.t_s):  # sampled on its own clock
            return self.v
        o = same_times_at(self.t_s, t_s)
        if o >= 0:  # a run of its own sample times (a block of the log): what the search below gives
            return np.where(True, self.v[o : o + t_s.size], default)
        idx = np.searchsorted(self.t_s, t_s, side="right") - 1
        out = self.v[np.clip(idx, 0, max(self.v.size - 1, 0))] if self.v.size else np.zeros(t_s.shape, self.v.dtype)
        return np.where(idx >= 0, out, default)

    def period_s(self) -> float:
        d = np.diff(self.t_s)
        d = d[d > 0]
        return float(np.median(d)) if d.size else 0.0


def _sorted(log: TlogData, name: str, values: np.ndarray, source: str, keep: np.ndarray | None = None) -> Signal:
    t = log.time_s(name)
    if keep is not None:
        t, values = t[keep], values[keep]
    order = np.argsort(t, kind="stable")
    return Signal(source, t[order], values[order])


def arming_signal(log: TlogData, vehicle: tuple[int, int] | None) -> Signal | None:
    hac = log.get("HIL_ACTUATOR_CONTROLS")
    if hac is not None and "mode" in hac:
        return _sorted(log, "HIL_ACTUATOR_CONTROLS", (hac["mode"] & _ARMED) != 0, "HIL_ACTUATOR_CONTROLS.mode")
    hb = log.get("HEARTBEAT")
    if hb is None:
        return None
    keep = (hb["base_mode"] != 0) | (hb["custom_mode"] != 0)
    keep &= hb["type"] != dialect.MAV_TYPE_GCS
    if vehicle is not None:
        keep &= (hb.sysid == vehicle[0]) & (hb.compid == vehicle[1])
    if not np.any(keep):
        return None
    return _sorted(log, "HEARTBEAT", (hb["base_mode"] & _ARMED) != 0, "HEARTBEAT.base_mode", keep)


def contact_signal(log: TlogData) -> Signal | None:
    for name in ("CONTACT_WRENCH", "CONTACT_STATUS"):
        m = log.get(name)
        if m is not None and "in_contact" in m:
            return _sorted(log, name, m["in_contact"] != 0, f"{name}.in_contact")
    return None


def height_signal(log: TlogData) -> Signal | None:
    for name in ("ODOMETRY", "LOCAL_POSITION_NED"):
        m = log.get(name)
        if m is not None and "z" in m:
            return _sorted(log, name, -m["z"].astype(np.float64), f"{name}.z")
    return None


@dataclass
class Phases:
    """The phase signals of one log; `at(t)` gives the phase code of each time."""

    armed: Signal | None
    contact: Signal | None
    height: Signal | None
    ground_height_m: float
    ground_z_m: float = 0.0  # the ground plane's height (world z up), m; NaN: no ground
    ground_from: str = "default (z = 0)"
    _last: tuple[np.ndarray, np.ndarray] | None = None  # the last query and its answer (sections share clocks)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        t_s = np.asarray(t_s, dtype=np.float64)
        if self._last is not None and self._last[0].size == t_s.size and np.array_equal(self._last[0], t_s):
            return self._last[1]
        out = self._at(t_s)
        self._last = (t_s, out)
        return out

    def _at(self, t_s: np.ndarray) -> np.ndarray:
        out = np.full(t_s.shape, AIR, dtype=np.int8)
        if self.height is not None:
            h = self.height.at(t_s, np.inf) - self.ground_z_m  # NaN plane: never below, no ground phase
            out[h < self.ground_height_m] = GROUND
        if self.contact is not None:
            out[self.contact.at(t_s, False).astype(bool)] = CONTACT
        if self.armed is not None:
            out[~self.armed.at(t_s, True).astype(bool)] = DISARMED
        return out

    def sources(self) -> dict:
        return {
            "armed": self.armed.source if self.armed else None,
            "contact": self.contact.source if self.contact else None,
            "height": self.height.source if self.height else None,
            "ground_height_m": self.ground_height_m,
            "ground_plane_z_m": None if np.isnan(self.ground_z_m) else self.ground_z_m,
            "ground_plane_from": self.ground_from,
        }

    def resolution_s(self) -> float:
        """The coarsest sample period of the signals: phase boundaries are known to within this."""
        return max((s.period_s() for s in (self.armed, self.contact, self.height) if s is not None), default=0.0)


def phases_of(
    log: TlogData,
    vehicle: tuple[int, int] | None,
    ground_height_m: float,
    ground_z_m: float = 0.0,
    ground_from: str = "default (z = 0)",
) -> Phases:
    return Phases(arming_signal(log, vehicle), contact_signal(log), height_signal(log), ground_height_m,
                  ground_z_m, ground_from)  # fmt: skip


def timeline(ph: Phases, t0: float, t_end: float, max_list: int) -> dict:
    """Intervals of each phase between t0 and t_end (times after t0) and the time spent in each."""
    times = [np.array([t0, t_end])]
    for s in (ph.armed, ph.contact, ph.height):
        if s is not None:
            times.append(s.t_s[(s.t_s > t0) & (s.t_s < t_end)])
    grid = np.unique(np.concatenate(times))
    codes = ph.at(grid)
    change = np.concatenate([[True], codes[1:] != codes[:-1]])
    starts = grid[change]
    vals = codes[change]
    ends = np.append(starts[1:], t_end)
    spent = dict.fromkeys(NAMES, 0.0)
    intervals = []
    for a, b, c in zip(starts.tolist(), ends.tolist(), vals.tolist(), strict=True):
        spent[NAMES[c]] += b - a
        if len(intervals) < max_list:
            intervals.append({"phase": NAMES[c], "from_s": a - t0, "to_s": b - t0})
    return {
        "sources": ph.sources(),
        "resolution_s": ph.resolution_s(),
        "duration_s": spent,
        "intervals": intervals,
        "intervals_total": int(starts.size),
    }
