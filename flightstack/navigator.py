"""Navigator: turns the active behaviour (hold, takeoff, land, go-to, mission, trajectory, contact task,
offboard, scenario) into one controller Setpoint per 1 kHz tick, in simulated time.

Everything here is in the spec's world frame NWU (metres, seconds, rad, yaw about +z up). MAVLink
coordinates (NED, degE7, AMSL) are converted at the boundary (missions_service, commands) with
`LocalProjection` and protocol.frames. No I/O: messages to the ground (STATUSTEXT, MISSION_ITEM_REACHED,
MISSION_CURRENT) go through the `Outbox` the vehicle drains every service tick (100 Hz); completion of a behaviour is
reported to the commander as a `NavEvent`.

The contact task is a state machine (AM_CONTACT_STATE):
    APPROACH  deploy the arm to the contact tip target (admittance mode, force target 0), then descend:
              fast while the estimated tip is more than 0.6 m above the expected surface AM_SURF_Z, then at
              AM_APPR_SPEED, until the measured normal force exceeds AM_FORCE_DET;
    ENGAGE    hold the height where contact began, ramp the force target (AM_F_RAMP) to the task's force and
              wait until it is held within AM_ENGAGE_TOL for AM_ENGAGE_T;
    SLIDE     move along the requested horizontal displacement at the slide speed, force held;
    RETRACT   force target to 0, climb back to the approach height (at least AM_RETRACT_H above contact),
              stow the arm;
    DONE / FAILED (force limit, contact lost while sliding, no surface within AM_APPR_MAX, engage timeout).
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field

from flightstack import trajectories as tj
from flightstack.control.gains import gains_vector
from flightstack.control.ik import ik_solve
from flightstack.control.records import GAINS, MODEL_GAINS
from flightstack.control.types import ArmMode, Setpoint
from flightstack.params import ParamStore
from protocol import frames
from protocol.geodetic import LocalProjection
from protocol.mav import dialect

log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]

# MAV_SEVERITY
SEV_EMERGENCY, SEV_ALERT, SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 0, 1, 2, 3, 4, 5, 6

CS = dialect  # AM_CONTACT_STATE_* constants live in the generated dialect
YAW_ACC_RAD_S2 = 2.0  # peak yaw acceleration of generated yaw changes (chosen; the rate bound dominates above 0.3 rad)


# --- per-tick view of the vehicle ----------------------------------------------------------------------
@dataclass(slots=True)
class NavState:
    """What the navigator needs of one sensor frame, world NWU."""

    t_us: int
    pos_w_m: Vec3
    vel_w_m_s: Vec3
    yaw_rad: float  # about +z up (NWU)
    force_n: float
    in_contact: bool


def nav_state_from_frame(frame) -> NavState:
    q = frame.quat_ned_frd
    yaw_ned = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
    p, v = frame.pos_ned_m, frame.vel_ned_m_s
    return NavState(
        frame.time_usec,
        (p[0], -p[1], -p[2]),
        (v[0], -v[1], -v[2]),
        frames.wrap_pi(-yaw_ned),
        float(frame.normal_force_n),
        bool(frame.in_contact),
    )


class NavEvent(enum.Enum):
    TAKEOFF_DONE = "takeoff done"
    MOVE_DONE = "move done"
    TRAJECTORY_DONE = "trajectory done"
    CONTACT_DONE = "contact task done"
    CONTACT_FAILED = "contact task failed"
    MISSION_DONE = "mission done"
    MISSION_PAUSED = "mission paused"
    LAND_STARTED = "landing"


@dataclass
class Outbox:
    """What the navigator and commander want to tell the ground this tick."""

    texts: list[tuple[int, str]] = field(default_factory=list)
    items_reached: list[int] = field(default_factory=list)
    mission_current_changed: bool = False

    def text(self, severity: int, msg: str) -> None:
        log.info("STATUSTEXT[%d] %s", severity, msg)
        self.texts.append((severity, msg[:250]))


# --- behaviours ----------------------------------------------------------------------------------------
class Arm:
    """Arm part of a setpoint (mode, joint targets, tip target, force target)."""

    __slots__ = ("mode", "q", "qd", "qdd", "tip", "force")

    def __init__(self, mode=ArmMode.STOW, q=(0.0, 0.0), tip=(0.25, 0.0), force=0.0, qd=(0.0, 0.0), qdd=(0.0, 0.0)):
        self.mode, self.q, self.qd, self.qdd, self.tip, self.force = mode, q, qd, qdd, tip, force


def make_setpoint(
    pos: Vec3,
    vel: Vec3,
    acc: Vec3,
    yaw: float,
    arm: Arm,
    yaw_rate: float = 0.0,
    yaw_acc: float = 0.0,
    normal_w: Vec3 = (0.0, 0.0, 0.0),
) -> Setpoint:
    return Setpoint(
        pos_w_m=pos,
        vel_w_m_s=vel,
        acc_w_m_s2=acc,
        yaw_rad=yaw,
        yaw_rate_rad_s=yaw_rate,
        yaw_acc_rad_s2=yaw_acc,
        contact_normal_w=normal_w,
        force_target_n=arm.force,
        arm_mode=arm.mode,
        q_target_rad=arm.q,
        qd_target_rad_s=arm.qd,
        qdd_target_rad_s2=arm.qdd,
        tip_target_a_m=arm.tip,
    )


_Z: Vec3 = (0.0, 0.0, 0.0)


class Behaviour:
    """One thing the vehicle is doing. `update` returns the setpoint of this tick."""

    name = "idle"
    done = False

    def update(self, nav: Navigator, s: NavState) -> Setpoint:  # pragma: no cover - interface
        raise NotImplementedError


class Hold(Behaviour):
    name = "hold"

    def __init__(self, pos: Vec3, yaw: float) -> None:
        self.pos, self.yaw = tuple(pos), yaw
        self._sp = None
        self._key = None

    def update(self, nav, s):
        a = nav.arm
        key = (id(a), a.mode, a.force, a.q, a.tip)
        if key != self._key:  # the same Setpoint object while nothing changes (the scheduler skips it)
            self._key = key
            self._sp = make_setpoint(self.pos, _Z, _Z, self.yaw, a)
        return self._sp


class Move(Behaviour):
    """Follow a trajectory from its start tick, then hold its end point; `event` is raised once at the end.
    With `yaw_move` (trajectories.YawMove) the yaw follows it (yaw, rate and the acceleration feed-forward)
    and the move ends when both have; `yaw` is then its end."""

    name = "move"

    def __init__(
        self, traj, t0_us: int, yaw: float, event: NavEvent | None = NavEvent.MOVE_DONE, yaw_move=None
    ) -> None:
        self.traj, self.t0_us, self.yaw, self.event = traj, t0_us, yaw, event
        self.yaw_move = yaw_move
        if yaw_move is not None:
            self.yaw = yaw_move.end_rad
        self.duration_s = max(traj.duration_s, yaw_move.duration_s if yaw_move is not None else 0.0)
        self.end = traj.sample(1e9)[0]
        self._key = None
        self._sp = None

    def update(self, nav, s):
        if self.done:  # holding the end point: the same Setpoint object while the arm does not change
            a = nav.arm
            key = (id(a), a.mode, a.force, a.q, a.tip)
            if key != self._key:
                self._key = key
                self._sp = make_setpoint(self.end, _Z, _Z, self.yaw, a)
            return self._sp
        t = (s.t_us - self.t0_us) * 1e-6
        p, v, a = self.traj.sample(t)
        if t >= self.duration_s:
            self.done = True
            if self.event is not None:
                nav.events.append(self.event)
        if self.yaw_move is not None:
            yaw, yaw_rate, yaw_acc = self.yaw_move.sample(t)
            return make_setpoint(p, v, a, yaw, nav.arm, yaw_rate, yaw_acc)
        return make_setpoint(p, v, a, self.yaw, nav.arm)


class Land(Behaviour):
    """Descend at MPC_LAND_SPEED from where it starts; the reference never runs more than 0.5 m below the
    vehicle (no wind-up once on the ground). The commander's land detector ends it."""

    name = "land"

    def __init__(self, s: NavState, yaw: float, speed: float, xy: tuple[float, float] | None = None) -> None:
        self.x, self.y = xy if xy is not None else (s.pos_w_m[0], s.pos_w_m[1])
        self.z = s.pos_w_m[2]
        self.v = 0.0
        self.speed = speed
        self.yaw = yaw
        self.last_us = s.t_us

    def update(self, nav, s):
        dt = max(0, s.t_us - self.last_us) * 1e-6
        self.last_us = s.t_us
        self.v = min(self.speed, self.v + 1.0 * dt)  # 1 m/s^2 ramp into the descent
        self.z -= self.v * dt
        vz = -self.v
        if self.z < s.pos_w_m[2] - 0.5:
            self.z = s.pos_w_m[2] - 0.5
            vz = 0.0
        return make_setpoint((self.x, self.y, self.z), (0.0, 0.0, vz), _Z, self.yaw, nav.arm)


class Idle(Behaviour):
    """On the ground after landing: the reference pressed 0.2 m into the ground (no lift) until disarm."""

    name = "idle"

    def __init__(self, s: NavState) -> None:
        self.pos = (s.pos_w_m[0], s.pos_w_m[1], s.pos_w_m[2] - 0.2)
        self.yaw = s.yaw_rad

    def update(self, nav, s):
        return make_setpoint(self.pos, _Z, _Z, self.yaw, nav.arm)


class Rtl(Behaviour):
    """Return to launch: climb to the return height, fly above home, land."""

    name = "rtl"

    def __init__(self, nav: Navigator, s: NavState, above_home: Vec3) -> None:
        self.phase = "climb"
        self.above_home = above_home
        self.sub: Behaviour = nav.make_move(s, (s.pos_w_m[0], s.pos_w_m[1], above_home[2]), nav.yaw_target(s))

    def update(self, nav, s):
        sp = self.sub.update(nav, s)
        if self.phase == "climb" and self.sub.done:
            nav.last_setpoint = sp
            self.sub = nav.make_move(s, self.above_home, nav.yaw_target(s))
            self.phase = "return"
        elif self.phase == "return" and self.sub.done:
            self.sub = Land(s, nav.yaw_target(s), nav.params.get("MPC_LAND_SPEED"))
            self.phase = "land"
        return sp


class Scenario(Behaviour):
    """A paper scenario: the reference is a pure function of simulated time (flightstack.scenarios)."""

    name = "scenario"

    def __init__(self, scenario) -> None:
        self.scenario = scenario

    def update(self, nav, s):
        return self.scenario.setpoint_at_us(s.t_us)


class ContactTask(Behaviour):
    """The contact task state machine (see module docstring). Positions NWU."""

    name = "contact"

    def __init__(
        self,
        nav: Navigator,
        s: NavState,
        force_n: float,
        slide_w_m: tuple[float, float],
        speed_m_s: float,
        retract: bool,
    ) -> None:
        p = nav.params
        self.force_n = force_n
        self.slide = slide_w_m
        self.speed = speed_m_s if speed_m_s > 0 else p.get("AM_SLIDE_SPEED")
        self.retract_after = retract
        self.state = CS.AM_CONTACT_STATE_APPROACH
        self.failed_reason: str | None = None
        self.t_state_us = s.t_us
        self.start_pos = s.pos_w_m
        self.yaw = nav.yaw_target(s)
        self.x, self.y, self.z = s.pos_w_m
        self.vz = 0.0
        self.last_us = s.t_us
        self.fd = 0.0
        self.ok_since_us: int | None = None
        self.lost_since_us: int | None = None
        self.contact_z = None
        self.move: Move | None = None
        self.retract_goal = None
        self.normal_w: Vec3 = _Z  # the setpoint's contact normal: (0, 0, 0) pushes along x_A (down), the spec's
        self.yaw_rate = 0.0
        self.yaw_acc = 0.0
        # approach with the arm position-held at the IK pose of the nominal tip target; the admittance starts
        # (from a zero offset: the controller resets it outside CONTACT) only once the surface is touched, so no
        # state of an earlier task carries over into where the tip meets the surface
        self.tip = (p.get("IK_P_X"), p.get("IK_P_Y"))
        k_ik = gains_vector(p)[GAINS.at.ik : GAINS.end.ik]  # the controller's IK gains, by the one table
        q1, q2, _, _, _, _, _ = ik_solve(self.tip[0], self.tip[1], 0.0, 0.0, k_ik)
        nav.arm = Arm(ArmMode.HOLD, q=(q1, q2), tip=self.tip, force=0.0)

    # where the tip is, roughly: mount 0.05 m below the CoM, the tip target IK_P_X further down (level flight)
    def _tip_z(self, nav, s) -> float:
        return s.pos_w_m[2] - 0.05 - nav.params.get("IK_P_X")

    def _goto_state(self, nav, st: int, s: NavState) -> None:
        names = {v: k for k, v in vars(CS).items() if k.startswith("AM_CONTACT_STATE_") and isinstance(v, int)}
        log.info("contact task: %s -> %s", names.get(self.state), names.get(st))
        self.state = st
        self.t_state_us = s.t_us
        self.ok_since_us = None
        self.lost_since_us = None

    def abort(self, nav: Navigator, s: NavState, reason: str) -> None:
        """Leave the surface now (force limit, operator retract, failure); FAILED at the end unless operator."""
        if self.state in (CS.AM_CONTACT_STATE_RETRACT, CS.AM_CONTACT_STATE_DONE, CS.AM_CONTACT_STATE_FAILED):
            if self.state == CS.AM_CONTACT_STATE_DONE and reason == "operator":
                self._start_retract(nav, s)
            return
        if reason != "operator":
            self.failed_reason = reason
            nav.outbox.text(SEV_WARNING, f"Contact task: {reason}, retracting")
        self._start_retract(nav, s)

    def _start_retract(self, nav, s) -> None:
        self.fd = 0.0
        nav.arm.force = 0.0
        z_goal = max(self.start_pos[2], (self.contact_z or s.pos_w_m[2]) + nav.params.get("AM_RETRACT_H"))
        goal = (s.pos_w_m[0], s.pos_w_m[1], z_goal)
        traj = tj.MinJerkMove.between((self.x, self.y, self.z), goal, 1.0, 1.0, nav.params.get("MPC_Z_V_AUTO_UP"))
        self.move = Move(traj, s.t_us, self.yaw, None)
        self._goto_state(nav, CS.AM_CONTACT_STATE_RETRACT, s)

    def update(self, nav, s):
        p = nav.params
        dt = max(0, s.t_us - self.last_us) * 1e-6
        self.last_us = s.t_us
        t_in = (s.t_us - self.t_state_us) * 1e-6
        st = self.state
        vel: Vec3 = _Z
        acc: Vec3 = _Z
        if st == CS.AM_CONTACT_STATE_APPROACH:
            if t_in >= 1.0:  # arm deployed; descend
                far = self._tip_z(nav, s) > p.get("AM_SURF_Z") + 0.6
                v_goal = p.get("MPC_Z_V_AUTO_DN") if far else p.get("AM_APPR_SPEED")
                if self.vz < v_goal:
                    self.vz = min(v_goal, self.vz + 1.0 * dt)
                else:
                    self.vz = max(v_goal, self.vz - 2.0 * dt)
                self.z -= self.vz * dt
                vel = (0.0, 0.0, -self.vz)
            if s.force_n > p.get("AM_FORCE_DET"):
                self.contact_z = s.pos_w_m[2]
                self.z = s.pos_w_m[2]
                self.vz = 0.0
                vel = _Z
                nav.arm = Arm(ArmMode.CONTACT, tip=self.tip, force=0.0)
                self._goto_state(nav, CS.AM_CONTACT_STATE_ENGAGE, s)
                nav.outbox.text(SEV_INFO, f"Contact: surface touched at z={self.contact_z:.2f} m")
            elif self.start_pos[2] - self.z > p.get("AM_APPR_MAX"):
                self.abort(nav, s, f"no surface within {p.get('AM_APPR_MAX'):g} m")
        elif st == CS.AM_CONTACT_STATE_ENGAGE:
            self.fd = min(self.force_n, self.fd + p.get("AM_F_RAMP") * dt)
            nav.arm.force = self.fd
            if self.fd >= self.force_n and abs(s.force_n - self.force_n) <= p.get("AM_ENGAGE_TOL"):
                if self.ok_since_us is None:
                    self.ok_since_us = s.t_us
                if (s.t_us - self.ok_since_us) * 1e-6 >= p.get("AM_ENGAGE_T"):
                    traj = tj.line_toward((self.x, self.y, self.z), self._slide_disp(), self.speed,
                                          p.get("AM_SLIDE_RAMP"))  # fmt: skip
                    self.move = Move(traj, s.t_us, self.yaw, None)
                    self._goto_state(nav, CS.AM_CONTACT_STATE_SLIDE, s)
                    nav.outbox.text(SEV_INFO, f"Contact: engaged at {s.force_n:.2f} N, sliding")
            else:
                self.ok_since_us = None
            if self.state == CS.AM_CONTACT_STATE_ENGAGE and t_in > p.get("AM_ENGAGE_TOUT"):
                self.abort(nav, s, f"force not held within {p.get('AM_ENGAGE_TOUT'):g} s")
        elif st == CS.AM_CONTACT_STATE_SLIDE:
            nav.arm.force = self.force_n
            sp = self.move.update(nav, s)
            self._follow_slide(sp.pos_w_m)
            vel, acc = sp.vel_w_m_s, sp.acc_w_m_s2
            if s.force_n < 0.5 * p.get("AM_FORCE_DET"):
                if self.lost_since_us is None:
                    self.lost_since_us = s.t_us
                if (s.t_us - self.lost_since_us) * 1e-6 > p.get("AM_LOST_T"):
                    self.abort(nav, s, "contact lost while sliding")
            else:
                self.lost_since_us = None
            if self.state == CS.AM_CONTACT_STATE_SLIDE and self.move.done:
                if self.retract_after:
                    self._start_retract(nav, s)
                else:
                    self._goto_state(nav, CS.AM_CONTACT_STATE_DONE, s)
                    nav.events.append(NavEvent.CONTACT_DONE)
                    nav.outbox.text(SEV_INFO, "Contact task done (holding contact)")
        elif st == CS.AM_CONTACT_STATE_DONE and nav.arm.mode == ArmMode.CONTACT:
            nav.arm.force = self.force_n  # holding contact: a new force target (`force N`) applies at once
        elif st == CS.AM_CONTACT_STATE_RETRACT:
            sp = self.move.update(nav, s)
            self.x, self.y, self.z = sp.pos_w_m
            vel, acc = sp.vel_w_m_s, sp.acc_w_m_s2
            if self.move.done and t_in > 0.5:
                nav.arm = Arm(ArmMode.STOW)
                if self.failed_reason is None:
                    self._goto_state(nav, CS.AM_CONTACT_STATE_DONE, s)
                    nav.events.append(NavEvent.CONTACT_DONE)
                    nav.outbox.text(SEV_INFO, "Contact task done")
                else:
                    self._goto_state(nav, CS.AM_CONTACT_STATE_FAILED, s)
                    nav.events.append(NavEvent.CONTACT_FAILED)
                    nav.outbox.text(SEV_WARNING, f"Contact task failed: {self.failed_reason}")
                self.done = True
        return make_setpoint((self.x, self.y, self.z), vel, acc, self.yaw, nav.arm, self.yaw_rate, self.yaw_acc,
                             self.normal_w)  # fmt: skip

    def _slide_disp(self) -> Vec3:
        """The slide's displacement (NWU, m): horizontal on the floor below."""
        return (self.slide[0], self.slide[1], 0.0)

    def _follow_slide(self, pos: Vec3) -> None:
        self.x, self.y = pos[0], pos[1]  # the height stays where contact began


# --- contact on a plane of any pose (design.md 3) --------------------------------------------------------
@dataclass(frozen=True)
class ContactPlane:
    """The contact plane of a task: a point on it (where the tip is to touch, world NWU, m) and its unit
    outward normal (towards the vehicle, world NWU)."""

    point_w_m: Vec3
    normal_w: Vec3

    @staticmethod
    def from_ned(normal_ned: Vec3, point_ned_m: Vec3) -> ContactPlane:
        """From MAVLink's local NED (MAV_CMD_AM_SET_CONTACT_PLANE); ValueError for a zero or non-finite normal
        or a non-finite point."""
        if not all(math.isfinite(v) for v in (*normal_ned, *point_ned_m)):
            raise ValueError("the plane's normal and point must be finite")
        n = frames.ned_to_nwu(normal_ned)
        r = math.sqrt(sum(v * v for v in n))
        if r < 1e-6:
            raise ValueError("the plane's normal must not be zero")
        return ContactPlane(frames.ned_to_nwu(point_ned_m), tuple(v / r for v in n))


#: the tip-force direction (normal) of the plane lies within this of the vertical: a floor or a ceiling (any yaw)
_VERTICAL_NORMAL = 1e-3
#: the admittance's working range along the push direction that must stay inside reach and joint limits, m
#: (the 10 mm of penetration at 5 N and k_e = 500 N/m, the body's position errors, the slide's)
PUSH_RANGE_M = (-0.03, 0.06)
#: a rotor may be asked this much of its largest thrust while holding the reaction (the rest is control margin)
ROTOR_MARGIN = 0.8


@dataclass(frozen=True)
class ContactPlan:
    """What a contact task on a plane does, worked out before the approach (pure: `plan_contact`)."""

    yaw_rad: float  # body heading: x_B along the horizontal part of -normal (the arm's plane holds the normal)
    push_a: tuple[float, float]  # push direction in A at level attitude (x_A down, y_A forward), unit
    tip_a_m: tuple[float, float]  # the tip target P in A, m
    q_rad: tuple[float, float]  # IK of P
    tip_w_m: Vec3  # tip offset from the CoM at level attitude and that yaw, world NWU, m
    start_w_m: Vec3  # CoM where the slow approach starts (tip AM_APPR_DIST off the point), NWU
    contact_w_m: Vec3  # CoM when the tip touches the point, NWU
    slide_w_m: Vec3  # slide displacement projected onto the plane, NWU
    thrust_w_n: Vec3  # thrust vector that holds the weight and the reaction at the target force, NWU, N


def plane_yaw(normal_w: Vec3, yaw_now_rad: float) -> float:
    """Heading (rad, NWU, about +z) that puts x_B along the horizontal part of -normal, so that the arm's
    x-z plane contains the normal; a floor or a ceiling (normal vertical) keeps yaw_now_rad."""
    hx, hy = -normal_w[0], -normal_w[1]
    if math.hypot(hx, hy) < _VERTICAL_NORMAL:
        return yaw_now_rad
    return math.atan2(hy, hx)


def push_direction_level_a(normal_w: Vec3) -> tuple[float, float]:
    """Direction into the plane in A (x_A down, y_A forward) at level attitude after plane_yaw:
    -normal in B is (|n_h|, 0, -n_z), so (x_A, y_A) = (n_z, |n_h|)."""
    return (normal_w[2], math.hypot(normal_w[0], normal_w[1]))


def plan_contact(
    plane: ContactPlane, yaw_now_rad: float, force_n: float, slide_w_m: Vec3, p: ParamStore, ground_z_m: float
) -> ContactPlan | str:
    """The plan of a contact task on `plane`, or the reason it is refused (a string): the arm cannot push
    along the normal (joint limits ARM_Q1_MAX/ARM_Q2_MAX or the reach IK_REACH (L1 + L2) over the push range
    PUSH_RANGE_M), the vehicle would be below the ground (ground_z_m + 0.25 m at the CoM), or the force cannot
    be held (thrust vector beyond the tilt limit POS_TILT_MAX; the rotor thrusts that the torques of the tip
    force and of the slide's friction (AM_FRICTION) ask beyond ROTOR_MARGIN of their room to MIX_W_MIN and
    MIX_W_MAX). World NWU, m, N, rad."""
    n = plane.normal_w
    yaw = plane_yaw(n, yaw_now_rad)
    d_a = push_direction_level_a(n)
    r_nom = math.hypot(p.get("IK_P_X"), p.get("IK_P_Y"))
    tip = (r_nom * d_a[0], r_nom * d_a[1])
    k_ik = gains_vector(p)[GAINS.at.ik : GAINS.end.ik]
    L = p.get("IK_L1") + p.get("IK_L2")
    rmax = p.get("IK_REACH") * L
    q = (0.0, 0.0)
    for dx in (PUSH_RANGE_M[0], 0.0, PUSH_RANGE_M[1]):
        nx, ny = tip[0] + dx * d_a[0], tip[1] + dx * d_a[1]
        if math.hypot(nx, ny) > rmax:
            return (f"the arm cannot reach the plane: a tip {math.hypot(nx, ny):.3f} m from joint 1 is beyond "
                    f"its reach {rmax:.3f} m")  # fmt: skip
        q1, q2, *_ = ik_solve(nx, ny, 0.0, 0.0, k_ik)
        for j, (qj, lim) in enumerate(((q1, p.get("ARM_Q1_MAX")), (q2, p.get("ARM_Q2_MAX")))):
            if abs(qj) > lim:
                return (f"the arm cannot push along the plane's normal: joint {j + 1} would need {qj:.2f} rad, "
                        f"beyond ARM_Q{j + 1}_MAX {lim:.2f} rad")  # fmt: skip
        if dx == 0.0:
            q = (q1, q2)
    # tip offset from the CoM at level attitude: r_0 + (n_y, 0, -n_x) in B (spec 4), then the heading
    mount_z = -0.05  # r_0 = (0, 0, -0.05) m in B (spec 4, the arm's mount; the flight stack's IK is in A)
    bx, bz = tip[1], mount_z - tip[0]
    c, s = math.cos(yaw), math.sin(yaw)
    tip_w = (c * bx, s * bx, bz)
    contact = tuple(plane.point_w_m[i] - tip_w[i] for i in range(3))
    d_appr = p.get("AM_APPR_DIST")
    start = tuple(contact[i] + d_appr * n[i] for i in range(3))
    low = min(contact[2], start[2])
    if low < ground_z_m + 0.25:
        return (f"the plane cannot be reached: the vehicle would be {low - ground_z_m:.2f} m above the ground "
                f"(at least 0.25 m)")  # fmt: skip
    dn = sum(slide_w_m[i] * n[i] for i in range(3))
    slide = tuple(slide_w_m[i] - dn * n[i] for i in range(3))
    # the force: the surface pushes the tip with F n, and while sliding with the friction -mu F t (t the slide's
    # unit direction, mu = AM_FRICTION); the thrust U = m g e_z - F n + mu F t holds both and the weight
    gv = gains_vector(p)
    m = gv[GAINS.at.model + MODEL_GAINS.at.mass_kg]
    g = gv[GAINS.at.model + MODEL_GAINS.at.g_m_s2]
    ls = math.sqrt(sum(v * v for v in slide))
    t_dir = tuple(v / ls for v in slide) if ls > 1e-9 else (0.0, 0.0, 0.0)
    mu = p.get("AM_FRICTION")
    f_env = tuple(force_n * n[i] - mu * force_n * t_dir[i] for i in range(3))  # on the tip, NWU
    U = (-f_env[0], -f_env[1], m * g - f_env[2])
    tilt = math.degrees(math.atan2(math.hypot(U[0], U[1]), U[2]))
    tilt_max = p.get("POS_TILT_MAX")
    if U[2] <= 0.0 or tilt > tilt_max:
        return (f"a force of {force_n:g} N cannot be held: the thrust would tilt {tilt:.1f} deg, beyond "
                f"POS_TILT_MAX {tilt_max:g} deg")  # fmt: skip
    u1 = math.sqrt(U[0] ** 2 + U[1] ** 2 + U[2] ** 2)
    # torque of the tip force about the CoM in B (level, at the plan's heading): r_B x F_B
    fb = (c * f_env[0] + s * f_env[1], -s * f_env[0] + c * f_env[1], f_env[2])
    tau = (-bz * fb[1], bz * fb[0] - bx * fb[2], bx * fb[1])
    # rotor thrusts T0 +- share (the roll, pitch and yaw shares, the worst rotor of the X mixer, spec 3: lever
    # MIX_D / sqrt 2 about x_B and y_B, drag torque MIX_CM / MIX_CF per newton): T0 + share within ROTOR_MARGIN
    # of T_max (MIX_W_MAX), share within ROTOR_MARGIN of the room T0 - T_min down to MIX_W_MIN
    arm_l = p.get("MIX_D") / math.sqrt(2.0)
    cf = p.get("MIX_CF")
    t_max, t_min = cf * p.get("MIX_W_MAX") ** 2, cf * p.get("MIX_W_MIN") ** 2
    t0 = u1 / 4.0
    share = (abs(tau[0]) + abs(tau[1])) / (4.0 * arm_l) + abs(tau[2]) * cf / (4.0 * p.get("MIX_CM"))
    torques = f"the torques of the tip force ({tau[0]:.2f}, {tau[1]:.2f}, {tau[2]:.2f}) N m about x_B, y_B, z_B"
    if ls > 1e-9 and abs(tau[2]) > 1e-6:
        torques += f" (z_B: the slide's friction, AM_FRICTION {mu:g})"
    if t0 + share > ROTOR_MARGIN * t_max:
        return (f"a force of {force_n:g} N cannot be held: a rotor would need {t0 + share:.2f} N, beyond "
                f"{ROTOR_MARGIN:.0%} of its {t_max:.2f} N ({torques})")  # fmt: skip
    if share > ROTOR_MARGIN * (t0 - t_min):
        return (f"a force of {force_n:g} N cannot be held: {torques} ask {share:.2f} N of a rotor's thrust "
                f"{t0:.2f} N, beyond {ROTOR_MARGIN:.0%} of its room {t0 - t_min:.2f} N to MIX_W_MIN")  # fmt: skip
    return ContactPlan(yaw, d_a, tip, q, tip_w, start, contact, slide, U)


class PlaneContactTask(ContactTask):
    """The contact task on a plane of any pose (ContactPlan): APPROACH flies to the approach start (tip
    AM_APPR_DIST off the point along the normal) while turning to the plan's heading and deploying the arm,
    then moves along -normal at AM_APPR_SPEED until the force exceeds AM_FORCE_DET (FAILED after AM_APPR_MAX);
    ENGAGE and SLIDE as on the floor, the slide along the plane (the requested displacement projected onto
    it), the admittance pushing along -normal (Setpoint.contact_normal_w); RETRACT backs off along the normal
    by max(AM_RETRACT_H, AM_APPR_DIST) and stows the arm."""

    def __init__(self, nav, s, force_n, plan: ContactPlan, plane: ContactPlane, speed_m_s, retract) -> None:
        super().__init__(nav, s, force_n, (plan.slide_w_m[0], plan.slide_w_m[1]), speed_m_s, retract)
        self.plan, self.plane = plan, plane
        self.slide3 = plan.slide_w_m
        self.normal_w = plane.normal_w
        self.tip = plan.tip_a_m
        nav.arm = Arm(ArmMode.HOLD, q=plan.q_rad, tip=self.tip, force=0.0)
        self.phase = "position"
        self.move = nav.make_move(s, plan.start_w_m, plan.yaw_rad)
        self.yaw = plan.yaw_rad
        self.x, self.y, self.z = self.move.traj.sample(0.0)[0]
        self.v_appr = 0.0
        self.travel = 0.0

    def update(self, nav, s):
        if self.state != CS.AM_CONTACT_STATE_APPROACH:
            return super().update(nav, s)
        p = nav.params
        dt = max(0, s.t_us - self.last_us) * 1e-6
        self.last_us = s.t_us
        n = self.plane.normal_w
        vel, acc = _Z, _Z
        yaw, yr, ya = self.yaw, 0.0, 0.0
        if self.phase == "position":
            sp = self.move.update(nav, s)
            self.x, self.y, self.z = sp.pos_w_m
            vel, acc = sp.vel_w_m_s, sp.acc_w_m_s2
            yaw, yr, ya = sp.yaw_rad, sp.yaw_rate_rad_s, sp.yaw_acc_rad_s2
            if self.move.done and (s.t_us - self.t_state_us) * 1e-6 >= 1.0:
                self.phase = "close"
                nav.outbox.text(SEV_INFO, "Contact: at the approach point, approaching along the normal")
        else:
            v_goal = p.get("AM_APPR_SPEED")
            self.v_appr = min(v_goal, self.v_appr + 1.0 * dt)
            step = self.v_appr * dt
            self.travel += step
            self.x, self.y, self.z = (self.x - step * n[0], self.y - step * n[1], self.z - step * n[2])
            vel = (-self.v_appr * n[0], -self.v_appr * n[1], -self.v_appr * n[2])
        if s.force_n > p.get("AM_FORCE_DET"):
            self.x, self.y, self.z = s.pos_w_m
            self.contact_z = s.pos_w_m[2]
            nav.arm = Arm(ArmMode.CONTACT, tip=self.tip, force=0.0)
            self._goto_state(nav, CS.AM_CONTACT_STATE_ENGAGE, s)
            self.move = None
            px, py, pz = frames.nwu_to_ned(s.pos_w_m)
            nav.outbox.text(SEV_INFO, f"Contact: surface touched, vehicle at NED ({px:.2f}, {py:.2f}, {pz:.2f}) m")
            return make_setpoint((self.x, self.y, self.z), _Z, _Z, self.yaw, nav.arm, normal_w=self.normal_w)
        if self.phase == "close" and self.travel > p.get("AM_APPR_MAX"):
            self.abort(nav, s, f"no surface within {p.get('AM_APPR_MAX'):g} m")
        return make_setpoint((self.x, self.y, self.z), vel, acc, yaw, nav.arm, yr, ya, self.normal_w)

    def _slide_disp(self) -> Vec3:
        return self.slide3

    def _follow_slide(self, pos: Vec3) -> None:
        self.x, self.y, self.z = pos

    def _start_retract(self, nav, s) -> None:
        self.fd = 0.0
        nav.arm.force = 0.0
        n = self.plane.normal_w
        back = max(nav.params.get("AM_RETRACT_H"), nav.params.get("AM_APPR_DIST"))
        goal = tuple((self.x, self.y, self.z)[i] + back * n[i] for i in range(3))
        traj = tj.MinJerkMove.between((self.x, self.y, self.z), goal, 0.5, 1.0, 0.5)
        self.move = Move(traj, s.t_us, self.yaw, None)
        self._goto_state(nav, CS.AM_CONTACT_STATE_RETRACT, s)


# --- missions --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MissionItem:
    """One stored item, as MISSION_ITEM_INT carries it (x, y: degE7 for global frames, m*1e4 for local)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0


GLOBAL_FRAMES = (dialect.MAV_FRAME_GLOBAL, dialect.MAV_FRAME_GLOBAL_INT)
RELATIVE_FRAMES = (dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT, dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
LOCAL_FRAMES = (dialect.MAV_FRAME_LOCAL_NED,)
POSITION_FRAMES = GLOBAL_FRAMES + RELATIVE_FRAMES + LOCAL_FRAMES
NAV_POSITION_CMDS = (
    dialect.MAV_CMD_NAV_WAYPOINT,
    dialect.MAV_CMD_NAV_LOITER_TIME,
    dialect.MAV_CMD_NAV_LOITER_UNLIM,
    dialect.MAV_CMD_NAV_TAKEOFF,
    dialect.MAV_CMD_NAV_LAND,
)
OTHER_CMDS = (
    dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    dialect.MAV_CMD_DO_CHANGE_SPEED,
    dialect.MAV_CMD_AM_SET_FORCE_TARGET,
    dialect.MAV_CMD_AM_CONTACT_TASK,
    dialect.MAV_CMD_AM_TRAJECTORY,
    dialect.MAV_CMD_AM_CONTACT_RETRACT,
    dialect.MAV_CMD_AM_SET_CONTACT_PLANE,
)
SUPPORTED_MISSION_CMDS = NAV_POSITION_CMDS + OTHER_CMDS


class MissionRun(Behaviour):
    """Executes the stored mission from `nav.mission_current`, one item after the other."""

    name = "mission"

    def __init__(self, nav: Navigator, s: NavState) -> None:
        self.sub: Behaviour | None = None
        self.item_t0_us = s.t_us
        self.phase = "start"
        self.hold_until_us: int | None = None
        self.finished = False
        self._start_item(nav, s)

    def _target_w(self, nav: Navigator, it: MissionItem, s: NavState) -> Vec3:
        return nav.item_position_w(it, s)

    def _start_item(self, nav: Navigator, s: NavState) -> None:
        nav.outbox.mission_current_changed = True
        self.hold_until_us = None
        self.item_t0_us = s.t_us
        if nav.mission_current >= len(nav.mission):
            self.finished = True
            self.sub = Hold(s.pos_w_m, nav.yaw_target(s))
            nav.events.append(NavEvent.MISSION_DONE)
            nav.outbox.text(SEV_INFO, "Mission finished")
            return
        it = nav.mission[nav.mission_current]
        c = it.command
        yaw = nav.yaw_target(s)
        if c in (dialect.MAV_CMD_NAV_WAYPOINT, dialect.MAV_CMD_NAV_LOITER_TIME, dialect.MAV_CMD_NAV_LOITER_UNLIM):
            goal = self._target_w(nav, it, s)
            if c == dialect.MAV_CMD_NAV_WAYPOINT and math.isfinite(it.param4):
                yaw = frames.wrap_pi(-math.radians(it.param4))
            self.sub = nav.make_move(s, goal, yaw)
            self.phase = "moving"
        elif c == dialect.MAV_CMD_NAV_TAKEOFF:
            goal = self._target_w(nav, it, s)
            goal = (s.pos_w_m[0], s.pos_w_m[1], goal[2])
            self.sub = nav.make_move(s, goal, yaw, vz=nav.params.get("MPC_TKO_SPEED"))
            self.phase = "moving"
        elif c == dialect.MAV_CMD_NAV_LAND:
            goal = self._target_w(nav, it, s)
            if it.x == 0 and it.y == 0 and it.frame not in LOCAL_FRAMES:
                self.sub = Land(s, yaw, nav.params.get("MPC_LAND_SPEED"))
                nav.events.append(NavEvent.LAND_STARTED)
                self.phase = "landing"
            else:
                self.sub = nav.make_move(s, (goal[0], goal[1], s.pos_w_m[2]), yaw)
                self.phase = "to_land"
        elif c == dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            h = nav.home_w()
            self.sub = nav.make_move(s, (h[0], h[1], max(s.pos_w_m[2], h[2] + nav.params.get("RTL_RETURN_ALT"))), yaw)
            self.phase = "to_land"
        elif c == dialect.MAV_CMD_DO_CHANGE_SPEED:
            if it.param2 > 0:
                nav.cruise_speed = min(it.param2, nav.params.get("MPC_XY_VEL_MAX"))
            self._item_reached(nav, s)
        elif c == dialect.MAV_CMD_AM_SET_FORCE_TARGET:
            nav.force_target_n = it.param1
            self._item_reached(nav, s)
        elif c == dialect.MAV_CMD_AM_SET_CONTACT_PLANE:
            if round(it.param4) == 1:
                nav.contact_plane = None
            else:
                nav.contact_plane = ContactPlane.from_ned(
                    (it.param1, it.param2, it.param3), (it.x * 1e-4, it.y * 1e-4, it.z)
                )  # (the mission service refused an invalid plane when it was stored)
            self._item_reached(nav, s)
        elif c == dialect.MAV_CMD_AM_CONTACT_TASK:
            f = it.param1 if it.param1 > 0 else nav.force_target_n
            slide = (it.param2, -it.param3)  # NED (north, east) -> NWU (x, y)
            task = nav.make_contact_task(s, f, slide, it.param4, bool(round(_item_param5(it))))
            if isinstance(task, str):
                nav.events.append(NavEvent.MISSION_PAUSED)
                nav.outbox.text(SEV_WARNING, f"Mission paused at item {nav.mission_current}: contact task refused: "
                                f"{task}")  # fmt: skip
                self.sub = Hold(s.pos_w_m, yaw)
                self.phase = "paused"
                return
            self.sub = task
            self.phase = "task"
        elif c == dialect.MAV_CMD_AM_TRAJECTORY:
            traj = nav.make_trajectory(s, it.param1, it.param2, it.param3, it.param4, _item_param5(it) or 0.0)
            self.sub = Move(traj, s.t_us, yaw, None)
            self.phase = "task"
        elif c == dialect.MAV_CMD_AM_CONTACT_RETRACT:
            self._item_reached(nav, s)
        else:  # cannot happen: the mission service only stores supported items
            self._item_reached(nav, s)

    def _item_reached(self, nav: Navigator, s: NavState) -> None:
        nav.outbox.items_reached.append(nav.mission_current)
        nav.mission_current += 1
        self._start_item(nav, s)

    def update(self, nav, s):
        sub = self.sub
        sp = sub.update(nav, s)
        if self.finished:
            return sp
        it = nav.mission[nav.mission_current]
        c = it.command
        if self.phase == "moving":
            goal = sub.end if isinstance(sub, Move) else s.pos_w_m
            rad = it.param2 if c == dialect.MAV_CMD_NAV_WAYPOINT and it.param2 > 0 else nav.params.get("NAV_ACC_RAD")
            dxy = math.hypot(goal[0] - s.pos_w_m[0], goal[1] - s.pos_w_m[1])
            dz = abs(goal[2] - s.pos_w_m[2])
            if sub.done and dxy <= rad and dz <= nav.params.get("NAV_MC_ALT_RAD"):
                hold_s = it.param1 if c in (dialect.MAV_CMD_NAV_WAYPOINT, dialect.MAV_CMD_NAV_LOITER_TIME) else 0.0
                if c == dialect.MAV_CMD_NAV_LOITER_UNLIM:
                    self.phase = "loiter_unlim"
                    return sp
                self.hold_until_us = s.t_us + int(max(0.0, hold_s) * 1e6)
                self.phase = "holding"
        if self.phase == "holding" and s.t_us >= self.hold_until_us:
            self._item_reached(nav, s)
        elif self.phase == "to_land" and sub.done:
            self.sub = Land(s, nav.yaw_target(s), nav.params.get("MPC_LAND_SPEED"))
            nav.events.append(NavEvent.LAND_STARTED)
            self.phase = "landing"
        elif self.phase == "task" and sub.done:
            if isinstance(sub, ContactTask) and sub.state == CS.AM_CONTACT_STATE_FAILED:
                nav.events.append(NavEvent.MISSION_PAUSED)
                nav.outbox.text(SEV_WARNING, f"Mission paused at item {nav.mission_current}: contact task failed")
                self.phase = "paused"
            else:
                self._item_reached(nav, s)
        return sp

    def on_landed(self, nav: Navigator, s: NavState) -> None:
        """The commander detected touchdown during a land item."""
        if self.phase == "landing" and not self.finished:
            self.phase = "landed"
            self._item_reached(nav, s)


def _item_param5(it: MissionItem) -> float | None:
    """param5 of a non-position item: MISSION_ITEM_INT carries it in x as an integer."""
    return float(it.x)


# --- the navigator -----------------------------------------------------------------------------------------
class Navigator:
    """Owns the active behaviour, the arm configuration, the stored mission and the home position."""

    def __init__(self, params: ParamStore, projection: LocalProjection) -> None:
        self.params = params
        self.projection = projection  # local NED origin = world origin
        self.home_ned: Vec3 = (0.0, 0.0, 0.0)
        self.home_set = False
        self.arm = Arm(ArmMode.STOW)
        self.behaviour: Behaviour | None = None
        self.events: list[NavEvent] = []
        self.outbox = Outbox()
        self.mission: list[MissionItem] = []
        self.mission_current = 0
        self.mission_id = 0
        self.force_target_n = 0.0
        self.cruise_speed = params.get("MPC_XY_CRUISE")
        self._last_sp: Setpoint | None = None
        self.setpoint_provider = None  # a scenario: the setpoint in force comes from the scheduler
        self._yaw_hold: float | None = None
        self._last_contact: ContactTask | None = None
        self.contact_plane: ContactPlane | None = None  # MAV_CMD_AM_SET_CONTACT_PLANE; None: the floor below

    @property
    def last_setpoint(self) -> Setpoint | None:
        """The setpoint of the last tick (from the behaviour, or from the scheduler during a scenario)."""
        if self.setpoint_provider is not None:
            return self.setpoint_provider()
        return self._last_sp

    @last_setpoint.setter
    def last_setpoint(self, sp: Setpoint | None) -> None:
        self._last_sp = sp

    # --- helpers ------------------------------------------------------------------------------------
    def home_w(self) -> Vec3:
        return frames.ned_to_nwu(self.home_ned)

    def home_global(self) -> tuple[float, float, float]:
        return self.projection.to_global(self.home_ned)

    def yaw_target(self, s: NavState) -> float:
        sp = self.last_setpoint
        return sp.yaw_rad if sp is not None else s.yaw_rad

    def item_position_w(self, it: MissionItem, s: NavState) -> Vec3:
        """World NWU target of a position item; 0/0 lat-lon or NaN fields mean 'where the vehicle is'."""
        cur_ned = frames.nwu_to_ned(s.pos_w_m)
        if it.frame in LOCAL_FRAMES:
            ned = (it.x * 1e-4, it.y * 1e-4, it.z if math.isfinite(it.z) else cur_ned[2])
        else:
            have_ll = not (it.x == 0 and it.y == 0)
            if it.frame in RELATIVE_FRAMES:
                alt = self.home_global()[2] + it.z if math.isfinite(it.z) else None
            else:
                alt = it.z if math.isfinite(it.z) else None
            if have_ll:
                ned = self.projection.to_ned(it.x * 1e-7, it.y * 1e-7, alt if alt is not None else 0.0)
            else:
                ned = (cur_ned[0], cur_ned[1], self.projection.alt0_m - alt if alt is not None else 0.0)
            if alt is None:
                ned = (ned[0], ned[1], cur_ned[2])
        return frames.ned_to_nwu(ned)

    def yaw_move(self, s: NavState, yaw_goal: float) -> tj.YawMove | None:
        """A minimum-jerk yaw change from the reference's yaw to yaw_goal at MPC_YAWRAUTO_MAX (None if none is
        needed): the yaw setpoint, its rate and the acceleration feed-forward of the attitude law."""
        y0 = self.yaw_target(s)
        if abs(frames.wrap_pi(yaw_goal - y0)) < 1e-6:
            return None
        return tj.YawMove.between(y0, yaw_goal, math.radians(self.params.get("MPC_YAWRAUTO_MAX")), YAW_ACC_RAD_S2)

    def make_move(self, s: NavState, goal: Vec3, yaw: float, vz: float | None = None) -> Move:
        start = self.last_setpoint.pos_w_m if self.last_setpoint is not None else s.pos_w_m
        # start from where the vehicle is if the last reference is far from it (e.g. after a failsafe)
        if math.dist(start, s.pos_w_m) > 0.5:
            start = s.pos_w_m
        up = goal[2] > start[2]
        v_z = vz if vz is not None else self.params.get("MPC_Z_V_AUTO_UP" if up else "MPC_Z_V_AUTO_DN")
        traj = tj.MinJerkMove.between(start, goal, self.cruise_speed, self.params.get("MPC_ACC_HOR"), v_z)
        return Move(traj, s.t_us, yaw, yaw_move=self.yaw_move(s, yaw))

    def make_trajectory(self, s: NavState, kind: float, size: float, rate: float, p4: float, duration: float):
        start = s.pos_w_m
        k = int(kind)
        if k == dialect.AM_TRAJECTORY_SPIRAL:
            return tj.Spiral(start, size, rate, p4, duration)
        if k == dialect.AM_TRAJECTORY_CIRCLE:
            return tj.circle(start, size, rate, duration)
        if k == dialect.AM_TRAJECTORY_FIGURE_EIGHT:
            if p4 > 0.0:  # a peak acceleration, m/s^2: the rate that gives it
                return tj.FigureEight.for_peak_acc(start, size, p4, duration)
            return tj.FigureEight(start, size, rate, duration)
        length = size if size > 0 else rate * duration
        return tj.line_from_heading(start, p4, length, rate)

    def make_contact_task(
        self, s: NavState, force_n: float, slide_w_m: tuple[float, float], speed_m_s: float, retract: bool
    ) -> ContactTask | str:
        """The contact task on the plane in force (contact_plane), or on the surface below without one; the
        reason (a string) if the plan is refused before the approach (plan_contact)."""
        if self.contact_plane is None:
            return ContactTask(self, s, force_n, slide_w_m, speed_m_s, retract)
        plan = plan_contact(self.contact_plane, self.yaw_target(s), force_n, (*slide_w_m, 0.0), self.params,
                            self.home_w()[2])  # fmt: skip
        if isinstance(plan, str):
            return plan
        return PlaneContactTask(self, s, force_n, plan, self.contact_plane, speed_m_s, retract)

    # --- behaviour switches (called by the commander) ------------------------------------------------
    def set_behaviour(self, b: Behaviour) -> None:
        self.contact_task()  # remember the task being replaced, for contact_state()
        if self.setpoint_provider is not None:  # leaving a scenario: freeze its last setpoint as ours
            self._last_sp = self.setpoint_provider()
            self.setpoint_provider = None
        self.behaviour = b

    def hold(self, s: NavState) -> None:
        self.set_behaviour(Hold(s.pos_w_m, self.yaw_target(s)))

    def hold_at_reference(self, s: NavState) -> None:
        """Hold where the reference is (no jump) if it is near the vehicle, else where the vehicle is."""
        sp = self.last_setpoint
        if sp is not None and math.dist(sp.pos_w_m, s.pos_w_m) < 0.5:
            self.set_behaviour(Hold(sp.pos_w_m, sp.yaw_rad))
        else:
            self.hold(s)

    def contact_task(self) -> ContactTask | None:
        b = self.behaviour
        if isinstance(b, ContactTask):
            ct = b
        elif isinstance(b, MissionRun) and isinstance(b.sub, ContactTask):
            ct = b.sub
        else:
            return None
        self._last_contact = ct
        return ct

    def contact_state(self) -> int:
        """State of the running contact task; after it, its final DONE / FAILED until the next one."""
        ct = self.contact_task() or self._last_contact
        return ct.state if ct is not None else CS.AM_CONTACT_STATE_IDLE

    def is_landing(self) -> bool:
        b = self.behaviour
        if isinstance(b, Rtl):
            return b.phase == "land"
        return isinstance(b, Land) or (isinstance(b, MissionRun) and isinstance(b.sub, Land))

    # --- per service tick (100 Hz) --------------------------------------------------------------------------
    def update(self, s: NavState) -> Setpoint:
        b = self.behaviour
        if b is None:
            self.hold(s)
            b = self.behaviour
        if self.arm.mode == ArmMode.CONTACT and self.contact_task() is None:
            # no contact task owns the arm any more (another behaviour replaced it, e.g. a reposition away from
            # the surface while holding contact): stop pushing and stow, as a retract ends; otherwise the
            # admittance would stretch the arm to its reach after the force target in free air
            self.arm = Arm(ArmMode.STOW)
        sp = b.update(self, s)
        self.last_setpoint = sp
        return sp
