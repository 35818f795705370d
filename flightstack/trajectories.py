"""Reference trajectories generated on board at 1 kHz, in the spec's world frame (NWU, metres, seconds).

Each trajectory is a pure function of the time since its start: `sample(t_s) -> (pos_w_m, vel_w_m_s,
acc_w_m_s2)`, continuous in position and velocity (they start and end at rest: rates ramp in and out with a smoothstep
over `ramp_s`), so that a command given in flight causes no reference step. After `duration_s` a trajectory
holds its end point.

- MinJerkMove: point to point (quintic minimum-jerk profile); used for takeoff, waypoints, repositions.
- Spiral (AM_TRAJECTORY_SPIRAL, the paper's shape): x = cx + r sin(phase), y = cy + r cos(phase),
  z = z0 + climb * t, started at the current position (the centre is r to the east, -y in NWU, of it).
- Circle: the spiral with zero climb.
- Line: straight segment of a given length along a NED heading at a speed, ramping in and out.
- YawMove: minimum-jerk yaw change (yaw, rate, acceleration), for yaw setpoints with their feed-forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.frames import wrap_pi

Vec3 = tuple[float, float, float]
Sample = tuple[Vec3, Vec3, Vec3]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


def _ramp_phase(t_s: float, rate: float, ramp_s: float) -> tuple[float, float, float]:
    """Phase, its rate and acceleration of a rate that ramps from 0 to `rate` by a smoothstep over ramp_s."""
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0
    if ramp_s <= 0.0 or t_s >= ramp_s:
        tr = max(ramp_s, 0.0)
        return rate * (0.5 * tr + (t_s - tr)), rate, 0.0
    u = t_s / ramp_s
    phase = rate * ramp_s * (u**3 - 0.5 * u**4)
    return phase, rate * (3 * u * u - 2 * u**3), rate * (6 * u - 6 * u * u) / ramp_s


def _ramp_in_out(t_s: float, rate: float, ramp_s: float, total_s: float) -> tuple[float, float, float]:
    """Like _ramp_phase, with the rate also ramping back to 0 over the last ramp_s before total_s."""
    tr = min(ramp_s, 0.5 * total_s)
    if t_s >= total_s:
        return rate * (total_s - tr), 0.0, 0.0
    if t_s > total_s - tr:
        ph, r, a = _ramp_phase(total_s - t_s, rate, tr)
        return rate * (total_s - tr) - ph, r, -a
    return _ramp_phase(t_s, rate, tr)


def move_duration_s(dist_m: float, v_max: float, a_max: float) -> float:
    """Duration of a minimum-jerk move of dist_m that respects a peak speed and a peak acceleration."""
    if dist_m <= 0.0:
        return 0.0
    # quintic min-jerk: v_peak = 1.875 d / T, a_peak = 5.7735 d / T^2
    return max(1.875 * dist_m / max(v_max, 1e-6), math.sqrt(5.7735 * dist_m / max(a_max, 1e-6)), 0.2)


@dataclass(frozen=True)
class MinJerkMove:
    start_w_m: Vec3
    goal_w_m: Vec3
    duration_s: float

    @classmethod
    def between(cls, start: Vec3, goal: Vec3, v_max: float, a_max: float, v_max_z: float | None = None):
        dxy = math.hypot(goal[0] - start[0], goal[1] - start[1])
        dz = abs(goal[2] - start[2])
        t = max(move_duration_s(dxy, v_max, a_max), move_duration_s(dz, v_max_z or v_max, a_max))
        return cls(tuple(start), tuple(goal), t)

    def sample(self, t_s: float) -> Sample:
        T = self.duration_s
        if T <= 0.0 or t_s >= T:
            return self.goal_w_m, _ZERO, _ZERO
        if t_s <= 0.0:
            return self.start_w_m, _ZERO, _ZERO
        u = t_s / T
        s = u**3 * (10 - 15 * u + 6 * u * u)
        sd = (30 * u * u - 60 * u**3 + 30 * u**4) / T
        sdd = (60 * u - 180 * u * u + 120 * u**3) / (T * T)
        d = tuple(g - a for g, a in zip(self.goal_w_m, self.start_w_m, strict=True))
        p = tuple(a + s * di for a, di in zip(self.start_w_m, d, strict=True))
        return p, tuple(sd * di for di in d), tuple(sdd * di for di in d)


@dataclass(frozen=True)
class Spiral:
    """Paper spiral started at `start_w_m`: the centre is start - (0, r, 0) in NWU, so that phase 0
    (x = 0, y = r relative to the centre) is the start point. `duration_s` includes the 1 s ramps of the
    rate in and out; `rate_rad_s` may be negative."""

    start_w_m: Vec3
    radius_m: float
    rate_rad_s: float
    climb_m_s: float
    duration_s: float
    ramp_s: float = 1.0

    def sample(self, t_s: float) -> Sample:
        T = self.duration_s
        th, thd, thdd = _ramp_in_out(t_s, self.rate_rad_s, self.ramp_s, T)
        zs, zd, zdd = _ramp_in_out(t_s, self.climb_m_s, self.ramp_s, T)
        r = self.radius_m
        cx, cy = self.start_w_m[0], self.start_w_m[1] - r
        s, c = math.sin(th), math.cos(th)
        pos = (cx + r * s, cy + r * c, self.start_w_m[2] + zs)
        vel = (r * c * thd, -r * s * thd, zd)
        acc = (r * (c * thdd - s * thd * thd), r * (-s * thdd - c * thd * thd), zdd)
        return pos, vel, acc


def circle(start_w_m: Vec3, radius_m: float, rate_rad_s: float, duration_s: float) -> Spiral:
    return Spiral(tuple(start_w_m), radius_m, rate_rad_s, 0.0, duration_s)


@dataclass(frozen=True)
class Line:
    """Straight line from start along unit direction `dir_w` (NWU), `length_m` at `speed_m_s`."""

    start_w_m: Vec3
    dir_w: Vec3
    length_m: float
    speed_m_s: float
    ramp_s: float = 1.0

    @property
    def duration_s(self) -> float:
        v = max(self.speed_m_s, 1e-6)
        tr = min(self.ramp_s, self.length_m / v)  # short lines: shorter ramps
        return self.length_m / v + tr

    def _s(self, t: float) -> tuple[float, float, float]:
        v = max(self.speed_m_s, 1e-6)
        tr = min(self.ramp_s, self.length_m / v)
        T = self.duration_s
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t >= T:
            return self.length_m, 0.0, 0.0
        s1, v1, a1 = _ramp_phase(min(t, T), v, tr)
        if t > T - tr:  # ramp out: mirror of the ramp in
            s2, v2, a2 = _ramp_phase(T - t, v, tr)
            return self.length_m - s2, v2, -a2
        return s1, v1, a1

    def sample(self, t_s: float) -> Sample:
        s, sd, sdd = self._s(t_s)
        d = self.dir_w
        return (
            tuple(p + s * di for p, di in zip(self.start_w_m, d, strict=True)),
            tuple(sd * di for di in d),
            tuple(sdd * di for di in d),
        )


def line_from_heading(start_w_m: Vec3, heading_ned_rad: float, length_m: float, speed_m_s: float) -> Line:
    """A line along a NED heading (0 north, +pi/2 east) given in the spec's NWU world."""
    return Line(tuple(start_w_m), (math.cos(heading_ned_rad), -math.sin(heading_ned_rad), 0.0), length_m, speed_m_s)


def line_toward(start_w_m: Vec3, disp_w_m: Vec3, speed_m_s: float, ramp_s: float = 1.0) -> Line:
    """A line from start over displacement disp_w_m (NWU) at speed_m_s, reaching it over ramp_s seconds."""
    n = math.sqrt(sum(x * x for x in disp_w_m))
    if n < 1e-9:
        return Line(tuple(start_w_m), (1.0, 0.0, 0.0), 0.0, max(speed_m_s, 1e-3), ramp_s)
    return Line(tuple(start_w_m), tuple(x / n for x in disp_w_m), n, speed_m_s, ramp_s)


@dataclass(frozen=True)
class FigureEight:
    """Lemniscate of Gerono started at `start_w_m` (NWU): x = cx + a sin(phase), y = cy + (a/2) sin(2 phase),
    z constant, with the phase rate ramping in and out over `ramp_s` (smoothstep) inside `duration_s`.
    The centre is the start point (phase 0). The steady peak acceleration is about 2.1 a w^2 (near the lobes'
    tips); `for_peak_acc` picks w for a wanted peak in m/s^2."""

    start_w_m: Vec3
    half_width_m: float
    rate_rad_s: float
    duration_s: float
    ramp_s: float = 1.0

    @classmethod
    def for_peak_acc(cls, start: Vec3, half_width_m: float, peak_acc_m_s2: float, duration_s: float, ramp_s=1.0):
        """A figure-eight whose peak |acceleration| (ramps included, sampled at 10 ms) is peak_acc_m_s2."""
        w = math.sqrt(peak_acc_m_s2 / (2.2 * half_width_m))
        for _ in range(8):  # peak ~ w^2 (steady) or ~ w / ramp (ramps): a fixed point in a few steps
            f = cls(tuple(start), half_width_m, w, duration_s, ramp_s)
            n = int(min(duration_s, 2.0 * ramp_s + 2.0 * math.pi / w) * 100.0)
            peak = max(math.hypot(*f.sample(0.01 * i)[2][:2]) for i in range(n + 1))
            w *= math.sqrt(peak_acc_m_s2 / peak)
        return cls(tuple(start), half_width_m, w, duration_s, ramp_s)

    def sample(self, t_s: float) -> Sample:
        th, thd, thdd = _ramp_in_out(t_s, self.rate_rad_s, self.ramp_s, self.duration_s)
        a, b = self.half_width_m, 0.5 * self.half_width_m
        s1, c1, s2, c2 = math.sin(th), math.cos(th), math.sin(2 * th), math.cos(2 * th)
        x0, y0, z0 = self.start_w_m
        pos = (x0 + a * s1, y0 + b * s2, z0)
        vel = (a * c1 * thd, 2 * b * c2 * thd, 0.0)
        acc = (a * (c1 * thdd - s1 * thd * thd), 2 * b * (c2 * thdd - 2 * s2 * thd * thd), 0.0)
        return pos, vel, acc


@dataclass(frozen=True)
class YawMove:
    """Minimum-jerk yaw change (rad, about +z up, NWU) from `start_rad` by `delta_rad` (the short way when
    built by `between`) over `duration_s`: `sample(t_s) -> (yaw_rad wrapped to (-pi, pi], yaw_rate_rad_s,
    yaw_acc_rad_s2)`, at rest at both ends; the acceleration is the attitude law's feed-forward psi_dd_d."""

    start_rad: float
    delta_rad: float
    duration_s: float

    @classmethod
    def between(cls, start_rad: float, goal_rad: float, rate_max: float, acc_max: float, min_s: float = 0.0):
        d = math.remainder(goal_rad - start_rad, 2.0 * math.pi)
        return cls(start_rad, d, max(move_duration_s(abs(d), rate_max, acc_max), min_s) if d != 0.0 else 0.0)

    @property
    def end_rad(self) -> float:
        return wrap_pi(self.start_rad + self.delta_rad)

    def sample(self, t_s: float) -> tuple[float, float, float]:
        T = self.duration_s
        if T <= 0.0 or t_s >= T:
            return self.end_rad, 0.0, 0.0
        if t_s <= 0.0:
            return wrap_pi(self.start_rad), 0.0, 0.0
        u = t_s / T
        s = u**3 * (10 - 15 * u + 6 * u * u)
        sd = (30 * u * u - 60 * u**3 + 30 * u**4) / T
        sdd = (60 * u - 180 * u * u + 120 * u**3) / (T * T)
        d = self.delta_rad
        return wrap_pi(self.start_rad + s * d), sd * d, sdd * d
