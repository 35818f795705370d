"""Offboard control: SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET with PX4's rules.

- Entry: OFFBOARD can be selected only after setpoints have streamed above 2 Hz for 1 s (no gap > 0.5 s).
- Loss: in OFFBOARD, no setpoint for COM_OF_LOSS_T (simulated time) -> the commander's offboard-loss failsafe.
  Above real time the timeout and the entry rule's windows are multiplied by the speed factor (`time_scale`,
  px4_params.link_loss_scale), as PX4's SITL does, so a script streaming on the wall clock keeps offboard.
- SET_POSITION_TARGET_LOCAL_NED: per axis a position, a velocity and/or an acceleration (PX4 takes mixed
  axes too), followed through a velocity- and acceleration-limited reference (OffboardFollow).
  yaw and yaw rate optional. NaN in a used field = not set (as PX4); inf anywhere -> message ignored.
  The FORCE bit (9) matters only when accelerations are used (as in PX4): force setpoints are refused.
  Frames: MAV_FRAME_LOCAL_NED, LOCAL_OFFSET_NED (position relative to the vehicle), BODY_NED (velocity and
  acceleration rotated by the yaw), BODY_OFFSET_NED (both). Unsupported type masks (force setpoints, an axis
  with nothing set) and frames are ignored with one STATUSTEXT per distinct cause.
- SET_ATTITUDE_TARGET: our controller is the NTSM position cascade of the paper and takes no attitude or thrust
  reference, so an attitude target keeps the offboard signal alive but the vehicle holds its position
  (one STATUSTEXT says so). Honest, not an attitude controller.
"""

from __future__ import annotations

import math

from flightstack.navigator import Behaviour, NavState, make_setpoint
from protocol import frames
from protocol.mav import dialect

M = dialect
SEV_WARNING = 4
FORCE_BIT = 1 << 9
IGN_YAW = 1 << 10
IGN_YAW_RATE = 1 << 11
SUPPORTED_FRAMES = (
    M.MAV_FRAME_LOCAL_NED,
    M.MAV_FRAME_LOCAL_OFFSET_NED,
    M.MAV_FRAME_BODY_NED,
    M.MAV_FRAME_BODY_OFFSET_NED,
)
ENTRY_RATE_WINDOW_US = 1_000_000
MAX_GAP_US = 500_000


class OffboardTarget:
    """The last accepted offboard setpoint, NWU, per axis None = not set."""

    __slots__ = ("pos", "vel", "acc", "yaw", "yaw_rate", "attitude_only", "t_us")

    def __init__(self, pos, vel, acc, yaw, yaw_rate, t_us, attitude_only=False) -> None:
        self.pos, self.vel, self.acc, self.yaw, self.yaw_rate = pos, vel, acc, yaw, yaw_rate
        self.t_us = t_us
        self.attitude_only = attitude_only


class Offboard:
    def __init__(self, params, time_scale: float = 1.0) -> None:
        self.params = params
        self.time_scale = time_scale  # simulated s per s of the loss rules (px4_params.link_loss_scale)
        self.target: OffboardTarget | None = None
        self.stream_start_us: int | None = None
        self.last_us: int | None = None
        self.ignored = 0
        self._warned: set[str] = set()

    # --- stream state -------------------------------------------------------------------------------
    def _note(self, t_us: int) -> None:
        if self.last_us is None or t_us - self.last_us > MAX_GAP_US * self.time_scale:
            self.stream_start_us = t_us
        self.last_us = t_us

    def entry_ok(self, now_us: int) -> bool:
        return (
            self.last_us is not None
            and now_us - self.last_us <= MAX_GAP_US * self.time_scale
            and self.last_us - self.stream_start_us >= (ENTRY_RATE_WINDOW_US - MAX_GAP_US) * self.time_scale
            and now_us - self.stream_start_us >= ENTRY_RATE_WINDOW_US * self.time_scale
        )

    def signal_ok(self, now_us: int) -> bool:
        return self.last_us is not None and now_us - self.last_us <= MAX_GAP_US * self.time_scale

    def lost(self, now_us: int) -> bool:
        timeout_s = self.params.get("COM_OF_LOSS_T") * self.time_scale
        return self.last_us is None or (now_us - self.last_us) * 1e-6 > timeout_s

    def _warn(self, v, key: str, msg: str) -> None:
        self.ignored += 1
        if key not in self._warned:
            self._warned.add(key)
            v.text(SEV_WARNING, msg)

    # --- messages ------------------------------------------------------------------------------------------
    def handle(self, msg, v) -> None:
        t = msg.get_type()
        now = v.now_us
        if getattr(msg, "target_component", 0) not in (0, v.compid):
            return
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            self._local_ned(msg, v, now)
        elif t == "SET_ATTITUDE_TARGET":
            vals = (*msg.q, msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust)
            if any(math.isinf(x) for x in vals):
                self._warn(v, "att-inf", "Offboard: attitude target with inf ignored")
                return
            self._note(now)
            self.target = OffboardTarget(None, None, None, None, None, now, attitude_only=True)
            self._warn(v, "att", "Offboard: attitude target unsupported, holding")
        else:
            self._warn(v, "global", "Offboard: SET_POSITION_TARGET_GLOBAL_INT not supported; ignored")

    def _local_ned(self, msg, v, now: int) -> None:
        mask = msg.type_mask
        fr = msg.coordinate_frame
        if fr not in SUPPORTED_FRAMES:
            self._warn(v, f"frame{fr}", f"Offboard: frame {fr} not supported; ignored")
            return
        if mask & FORCE_BIT and (mask & 0b111_000_000) != 0b111_000_000:
            # PX4: the FORCE bit matters only when the acceleration fields are used
            self._warn(v, "force", "Offboard: force setpoints not supported; ignored")
            return
        vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz, msg.yaw, msg.yaw_rate)
        if any(math.isinf(x) for x in vals):
            self._warn(v, "inf", "Offboard: setpoint with inf ignored")
            return

        def group(shift, xs):
            return [xs[k] if not mask & (1 << (shift + k)) and not math.isnan(xs[k]) else None for k in range(3)]

        pos = group(0, (msg.x, msg.y, msg.z))
        vel = group(3, (msg.vx, msg.vy, msg.vz))
        acc = group(6, (msg.afx, msg.afy, msg.afz))
        for k in range(3):
            if pos[k] is None and vel[k] is None and acc[k] is None:
                self._warn(v, f"mask{mask}", f"Offboard: type_mask 0x{mask:x} sets no axis; ignored")
                return
        yaw = None if (mask & IGN_YAW or math.isnan(msg.yaw)) else msg.yaw
        yaw_rate = None if (mask & IGN_YAW_RATE or math.isnan(msg.yaw_rate)) else msg.yaw_rate
        s = v.commander.s
        if s is None:
            return
        cur = frames.nwu_to_ned(s.pos_w_m)
        yaw_ned = frames.wrap_pi(-s.yaw_rad)
        c, sn = math.cos(yaw_ned), math.sin(yaw_ned)

        def rot(vec):
            if vec[0] is None or vec[1] is None:
                return vec
            return [c * vec[0] - sn * vec[1], sn * vec[0] + c * vec[1], vec[2]]

        if fr in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            vel, acc = rot(vel), rot(acc)
        if fr == M.MAV_FRAME_BODY_OFFSET_NED:
            pos = rot(pos)
        if fr in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            pos = [None if p is None else p + cur[k] for k, p in enumerate(pos)]
        pos_w, vel_w, acc_w = (frames.flip_vec3_partial(x) for x in (pos, vel, acc))  # NED -> NWU, None kept
        lim_p = self.params.get("POS_SP_MAX")
        if any(p is not None and abs(p) > lim_p for p in pos_w):
            self._warn(v, "range", "Offboard: position beyond POS_SP_MAX ignored")
            return
        self._note(now)
        self.target = OffboardTarget(
            pos_w,
            vel_w,
            acc_w,
            None if yaw is None else frames.wrap_pi(-yaw),
            None if yaw_rate is None else -yaw_rate,
            now,
        )

    def behaviour(self, nav, s: NavState) -> OffboardFollow:
        return OffboardFollow(self, s, nav.yaw_target(s))


class OffboardFollow(Behaviour):
    """Follows the offboard target through a rate- and acceleration-limited reference (per axis), so that a
    position step from a client becomes a path the NTSM position loop can fly (PX4's own position controller
    limits velocity and acceleration in the same way): a position axis closes its error with a gain
    OFB_KP at most MPC_XY_CRUISE (z: MPC_Z_V_AUTO_UP/DN) plus the target's velocity; a velocity axis ramps to
    the target velocity; an acceleration-only axis integrates it. Acceleration limit MPC_ACC_HOR."""

    name = "offboard"
    KP = 1.5  # 1/s

    def __init__(self, ob: Offboard, s: NavState, yaw: float) -> None:
        self.ob = ob
        self.ref = list(s.pos_w_m)
        self.vref = [0.0, 0.0, 0.0]
        self.yaw = yaw
        self.last_us = s.t_us

    def update(self, nav, s):
        dt = max(0, s.t_us - self.last_us) * 1e-6
        self.last_us = s.t_us
        p = nav.params
        amax = p.get("MPC_ACC_HOR")
        vxy = p.get("MPC_XY_CRUISE")
        tg = self.ob.target
        acc = [0.0, 0.0, 0.0]
        yaw_rate = 0.0
        stale = self.ob.lost(s.t_us)
        v_des_all = []
        for k in range(3):
            if tg is None or tg.attitude_only or stale:
                v_des, a_ff = 0.0, 0.0
            elif tg.pos[k] is not None:
                vmax = vxy if k < 2 else p.get("MPC_Z_V_AUTO_UP" if tg.pos[k] > self.ref[k] else "MPC_Z_V_AUTO_DN")
                e = tg.pos[k] - self.ref[k]
                v_des = max(-vmax, min(vmax, self.KP * e)) + (tg.vel[k] or 0.0)
                a_ff = 0.0
            elif tg.vel[k] is not None:
                v_des, a_ff = tg.vel[k], 0.0
            else:
                v_des, a_ff = self.vref[k] + (tg.acc[k] or 0.0) * dt, tg.acc[k] or 0.0
            v_des_all.append((v_des, a_ff))
        # the velocity change is limited as a vector (|a| <= MPC_ACC_HOR), not per axis
        dvs = [vd - self.vref[k] for k, (vd, _) in enumerate(v_des_all)]
        n = math.sqrt(sum(d * d for d in dvs))
        scale = min(1.0, amax * dt / n) if n > 0 else 1.0
        for k in range(3):
            dv = dvs[k] * scale
            self.vref[k] += dv
            self.ref[k] += self.vref[k] * dt
            acc[k] = dv / dt if dt > 0 else v_des_all[k][1]
        if tg is not None and not tg.attitude_only and not stale:
            if tg.yaw is not None:
                self.yaw = tg.yaw
            if tg.yaw_rate is not None:
                yaw_rate = tg.yaw_rate
                if tg.yaw is None:
                    self.yaw = frames.wrap_pi(self.yaw + yaw_rate * dt)
        return make_setpoint(tuple(self.ref), tuple(self.vref), tuple(acc), self.yaw, nav.arm, yaw_rate)
