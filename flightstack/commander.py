"""Commander: arming, flight modes, landed-state detection and failsafes, all in simulated time.

Modes follow PX4's (custom_mode = main << 16 | sub << 24, protocol/ids.py): Position (POSCTL), Hold
(AUTO_LOITER), Takeoff, Land, Mission, RTL, Offboard, plus two private AUTO sub-modes: Contact
(PX4_AUTO_CONTACT, the contact task) and Trajectory (PX4_AUTO_TRAJECTORY, on-board trajectories and the
paper scenarios). Without a remote control, Position behaves as Hold (PX4 does the same with centred sticks).

Landed state (MAV_LANDED_STATE), from the measurement and what the vehicle is asked to do:
- ON_GROUND -> TAKEOFF when armed and the reference is 0.2 m above the ground height seen while landed
  (takeoff command, a mission's takeoff item, offboard...); -> IN_AIR once the vehicle is 0.3 m above it (or
  climbs faster than 0.3 m/s);
- IN_AIR -> LANDING while a land behaviour runs;
- LANDING -> ON_GROUND when the vehicle has not moved (|v| < 0.1 m/s) for 1 s although the descending
  reference is already 0.15 m below it (the ground holds it up). Then auto-disarm after COM_DISARM_LAND.
Also: disarm COM_DISARM_PRFLT after arming when no takeoff followed.

Failsafes (each with a STATUSTEXT, a typed FailsafeReason and an action):
- GCS link loss: no HEARTBEAT from any ground station for COM_DL_LOSS_T (times the speed factor above real
  time, as PX4's SITL: px4_params.link_loss_scale) after one was seen; NAV_DLL_ACT
  (0 off as in PX4, 1 Hold then Land after AM_DLL_LAND_T, 2 RTL, 3 Land); cleared when heartbeats return.
- Offboard loss: in Offboard, no setpoint for COM_OF_LOSS_T -> COM_OBL_RC_ACT (Hold / Land / RTL).
- Sim link loss: reported by the process loop; STATUSTEXT, the vehicle can no longer fly (the loop ends).
- Geofence: horizontal distance from home > GF_MAX_HOR_DIST or height above home > GF_MAX_VER_DIST
  (0 = off) -> GF_ACTION (warn / Hold / RTL / Land); also a pre-arm check.
- Contact-force limit: measured normal force > AM_FORCE_LIMIT -> the contact task retracts; outside a task,
  Hold with the arm stowed.
"""

from __future__ import annotations

import enum
import logging
import math

from flightstack import px4_params as pp
from flightstack.control.types import ArmMode
from flightstack.navigator import (
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    Arm,
    Idle,
    Land,
    MissionRun,
    NavEvent,
    Navigator,
    NavState,
    Rtl,
    Scenario,
)
from protocol import ids
from protocol.mav import dialect

log = logging.getLogger(__name__)

ACCEPTED = dialect.MAV_RESULT_ACCEPTED
TEMP_REJECTED = dialect.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = dialect.MAV_RESULT_DENIED
UNSUPPORTED = dialect.MAV_RESULT_UNSUPPORTED
FAILED = dialect.MAV_RESULT_FAILED


SLOW_CHECK_US = 20_000


class FlightMode(enum.Enum):
    POSCTL = (ids.PX4_MAIN_POSCTL, 0)
    HOLD = (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_LOITER)
    TAKEOFF = (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_TAKEOFF)
    LAND = (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_LAND)
    MISSION = (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_MISSION)
    RTL = (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_RTL)
    OFFBOARD = (ids.PX4_MAIN_OFFBOARD, 0)
    CONTACT = (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_CONTACT)
    TRAJECTORY = (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_TRAJECTORY)

    @property
    def custom_mode(self) -> int:
        return ids.px4_custom_mode(*self.value)

    @classmethod
    def from_px4(cls, main: int, sub: int) -> FlightMode | None:
        if main == ids.PX4_MAIN_AUTO and sub == ids.PX4_AUTO_READY:
            return cls.HOLD
        for m in cls:
            if m.value == (main, sub) or (m.value[0] == main and main != ids.PX4_MAIN_AUTO and m.value[1] == 0):
                return m
        return None


class LandedState(enum.IntEnum):
    UNDEFINED = dialect.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = dialect.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = dialect.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = dialect.MAV_LANDED_STATE_TAKEOFF
    LANDING = dialect.MAV_LANDED_STATE_LANDING


class FailsafeReason(enum.Enum):
    GCS_LINK_LOST = "GCS link lost"
    OFFBOARD_LOST = "offboard setpoints lost"
    SIM_LINK_LOST = "sim link lost"
    GEOFENCE_HORIZONTAL = "geofence: too far from home"
    GEOFENCE_VERTICAL = "geofence: too high above home"
    FORCE_LIMIT = "contact force limit"


class DisarmReason(enum.Enum):
    COMMAND = "command"
    FORCED = "forced by command"
    AUTO_LANDED = "landed"
    AUTO_PREFLIGHT = "no takeoff after arming"
    SIM_LINK_LOST = "sim link lost"


class Commander:
    """Arming, modes, landed state and failsafes of one vehicle. `update()` once per service tick (100 Hz)
    before the navigator; the `request_*` methods return (MAV_RESULT, reason or None)."""

    def __init__(self, params, navigator: Navigator, scheduler, offboard=None) -> None:
        self.params = params
        self.nav = navigator
        self.sched = scheduler
        self.offboard = offboard
        self.armed = False
        self.mode = FlightMode.HOLD
        self.landed = LandedState.ON_GROUND
        self.ground_z: float | None = None
        self.failsafes: set[FailsafeReason] = set()
        self.last_disarm_reason: DisarmReason | None = None
        self.armed_at_us: int | None = None
        self.took_off = False
        self.landed_at_us: int | None = None
        self._still_since_us: int | None = None
        self.last_gcs_heartbeat_us: int | None = None
        self.link_time_scale = 1.0  # simulated s per s of COM_DL_LOSS_T (px4_params.link_loss_scale)
        self._dll_since_us: int | None = None
        self._dll_landed = False
        self.sensors_ok = False
        self.s: NavState | None = None
        self.sim_link_lost = False
        self._next_slow_us = 0

    # --- reporting ----------------------------------------------------------------------------------
    def text(self, sev: int, msg: str) -> None:
        self.nav.outbox.text(sev, msg)

    @property
    def system_status(self) -> int:
        if self.sim_link_lost:
            return dialect.MAV_STATE_EMERGENCY
        if self.failsafes:
            return dialect.MAV_STATE_CRITICAL
        return dialect.MAV_STATE_ACTIVE if self.armed else dialect.MAV_STATE_STANDBY

    def base_mode(self) -> int:
        m = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            m |= dialect.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == FlightMode.POSCTL:
            m |= dialect.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | dialect.MAV_MODE_FLAG_STABILIZE_ENABLED
            m |= dialect.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            m |= dialect.MAV_MODE_FLAG_AUTO_ENABLED | dialect.MAV_MODE_FLAG_GUIDED_ENABLED
            m |= dialect.MAV_MODE_FLAG_STABILIZE_ENABLED
        return m

    # --- pre-arm checks -------------------------------------------------------------------------------
    def prearm_failures(self) -> list[str]:
        out = []
        s = self.s
        if s is None or not self.sensors_ok:
            out.append("sensors not yet received")
            return out
        vals = (*s.pos_w_m, *s.vel_w_m_s, s.yaw_rad)
        if not all(math.isfinite(v) for v in vals):
            out.append("state estimate not finite")
        if not math.isfinite(s.force_n):
            out.append("force sensor invalid")
        elif s.force_n > self.params.get("AM_FORCE_LIMIT"):
            out.append(f"force sensor reads {s.force_n:.1f} N above AM_FORCE_LIMIT")
        g = self.geofence_violation(s)
        if g is not None:
            out.append(g.value)
        if self.sim_link_lost:
            out.append("sim link lost")
        return out

    def geofence_violation(self, s: NavState) -> FailsafeReason | None:
        h = self.nav.home_w()
        hor = self.params.get("GF_MAX_HOR_DIST")
        ver = self.params.get("GF_MAX_VER_DIST")
        if hor > 0 and math.hypot(s.pos_w_m[0] - h[0], s.pos_w_m[1] - h[1]) > hor:
            return FailsafeReason.GEOFENCE_HORIZONTAL
        if ver > 0 and s.pos_w_m[2] - h[2] > ver:
            return FailsafeReason.GEOFENCE_VERTICAL
        return None

    # --- requests -------------------------------------------------------------------------------------------
    def request_arm(self, force: bool = False) -> tuple[int, str | None]:
        if self.armed:
            return ACCEPTED, None  # PX4 acks an arm of an armed vehicle as accepted (no change)
        if self.mode == FlightMode.OFFBOARD and not (self.offboard and self.offboard.signal_ok(self.now_us)):
            return DENIED, "Arming denied: no offboard setpoints"
        if self.mode in (FlightMode.LAND, FlightMode.RTL) and not force:
            return DENIED, f"Arming denied: not in an armable mode ({self.mode.name})"
        fails = self.prearm_failures()
        if fails and not force:
            return DENIED, "Arming denied: " + "; ".join(fails)
        if self.s is None:
            return DENIED, "Arming denied: sensors not yet received"
        self._arm()
        return ACCEPTED, None

    def _arm(self) -> None:
        s = self.s
        self.armed = True
        self.sched.arm()
        self.armed_at_us = s.t_us
        self.took_off = self.landed not in (LandedState.ON_GROUND, LandedState.UNDEFINED)
        if not self.nav.home_set:  # PX4: home is where the vehicle arms, unless a GCS set it
            self.nav.home_ned = (s.pos_w_m[0], -s.pos_w_m[1], -s.pos_w_m[2])
        if self.mode not in (FlightMode.MISSION, FlightMode.OFFBOARD, FlightMode.TAKEOFF):
            self.nav.hold(s)
        self.text(SEV_INFO, "Armed")

    def request_disarm(self, force: bool = False) -> tuple[int, str | None]:
        if not self.armed:
            return ACCEPTED, None
        if not force and self.landed not in (LandedState.ON_GROUND,):
            return DENIED, "Disarming denied: not landed (use force to disarm in flight)"
        self.disarm(DisarmReason.FORCED if force else DisarmReason.COMMAND)
        return ACCEPTED, None

    def disarm(self, reason: DisarmReason) -> None:
        if not self.armed:
            return
        self.armed = False
        self.sched.disarm()
        self.last_disarm_reason = reason
        self.nav.arm = Arm(ArmMode.STOW)
        self.text(SEV_INFO, f"Disarmed ({reason.value})")
        self.mode = FlightMode.HOLD
        if self.s is not None:
            self.nav.hold(self.s)

    @property
    def now_us(self) -> int:
        return self.s.t_us if self.s is not None else 0

    def in_air(self) -> bool:
        return self.landed in (LandedState.IN_AIR, LandedState.LANDING)

    def set_mode(self, mode: FlightMode, source: str = "command") -> tuple[int, str | None]:
        s = self.s
        if s is None:
            return TEMP_REJECTED, "Mode change rejected: no sensor data yet"
        if mode == self.mode and mode not in (FlightMode.MISSION,):
            return ACCEPTED, None
        if mode == FlightMode.OFFBOARD:
            if self.offboard is None or not self.offboard.entry_ok(s.t_us):
                return DENIED, "Offboard denied: setpoint stream must run above 2 Hz for 1 s first"
            self.nav.set_behaviour(self.offboard.behaviour(self.nav, s))
        elif mode == FlightMode.TAKEOFF:
            return self.request_takeoff(float("nan"))
        elif mode == FlightMode.LAND:
            if not self.armed or not self.in_air():
                return DENIED, "Land denied: not flying"
            self.nav.set_behaviour(Land(s, self.nav.yaw_target(s), self.params.get("MPC_LAND_SPEED")))
        elif mode == FlightMode.RTL:
            if not self.armed or not self.in_air():
                return DENIED, "RTL denied: not flying"
            self._start_rtl(s)
        elif mode == FlightMode.MISSION:
            if not self.nav.mission:
                return DENIED, "Mission denied: no mission uploaded"
            if self.nav.mission_current >= len(self.nav.mission):
                self.nav.mission_current = 0
            self.nav.set_behaviour(MissionRun(self.nav, s))
        elif mode in (FlightMode.HOLD, FlightMode.POSCTL):
            self.nav.hold_at_reference(s)
        elif mode in (FlightMode.CONTACT, FlightMode.TRAJECTORY):
            return DENIED, f"{mode.name.title()} mode is entered by its command (MAV_CMD_AM_*)"
        self.mode = mode
        log.info("mode -> %s (%s)", mode.name, source)
        return ACCEPTED, None

    def _start_rtl(self, s: NavState) -> None:
        h = self.nav.home_w()
        z = max(s.pos_w_m[2], h[2] + self.params.get("RTL_RETURN_ALT"))
        self.nav.set_behaviour(Rtl(self.nav, s, (h[0], h[1], z)))

    def request_takeoff(self, alt_amsl_m: float, lat_deg: float = math.nan, lon_deg: float = math.nan):
        s = self.s
        if s is None:
            return TEMP_REJECTED, "Takeoff rejected: no sensor data yet"
        if not self.armed:
            return DENIED, "Takeoff denied: disarmed (arm first)"
        if self.in_air() and self.mode == FlightMode.TAKEOFF:
            return ACCEPTED, None
        home_alt = self.nav.home_global()[2]
        if math.isnan(alt_amsl_m):
            alt_amsl_m = home_alt + self.params.get("MIS_TAKEOFF_ALT")
        if not math.isfinite(alt_amsl_m):
            return DENIED, "Takeoff denied: altitude not finite"
        min_amsl = home_alt + self.params.get("MIS_TAKEOFF_ALT")
        if alt_amsl_m < min_amsl:  # PX4: a takeoff altitude below home + MIS_TAKEOFF_ALT is raised to it
            if alt_amsl_m < min_amsl - 0.1:
                self.text(SEV_WARNING, f"Using minimum takeoff altitude: {self.params.get('MIS_TAKEOFF_ALT'):.2f} m")
            alt_amsl_m = min_amsl
        z_goal = alt_amsl_m - self.nav.projection.alt0_m  # world z up
        if z_goal - self.nav.home_w()[2] < 0.5:
            return DENIED, "Takeoff denied: MIS_TAKEOFF_ALT is less than 0.5 m"
        if self.params.get("GF_MAX_VER_DIST") > 0 and z_goal - self.nav.home_w()[2] > self.params.get(
            "GF_MAX_VER_DIST"
        ):
            return DENIED, "Takeoff denied: altitude beyond the geofence"
        goal = (s.pos_w_m[0], s.pos_w_m[1], z_goal)
        self.nav.set_behaviour(self.nav.make_move(s, goal, self.nav.yaw_target(s), vz=self.params.get("MPC_TKO_SPEED")))
        self.nav.behaviour.event = NavEvent.TAKEOFF_DONE
        if not self.in_air():
            self.landed = LandedState.TAKEOFF
        self.mode = FlightMode.TAKEOFF
        self.text(SEV_INFO, f"Takeoff to {z_goal - self.nav.home_w()[2]:.1f} m above home")
        return ACCEPTED, None

    def request_reposition(self, goal_w, yaw_w: float | None):
        s = self.s
        if s is None:
            return TEMP_REJECTED, "Reposition rejected: no sensor data yet"
        if not self.armed or not self.in_air():
            return DENIED, "Reposition denied: not flying"
        yaw = yaw_w if yaw_w is not None else self.nav.yaw_target(s)
        self.nav.set_behaviour(self.nav.make_move(s, goal_w, yaw))
        self.mode = FlightMode.HOLD
        return ACCEPTED, None

    def start_behaviour(self, mode: FlightMode, factory, what: str):
        """Contact task / trajectory: armed and flying; factory(nav, s) builds the behaviour."""
        s = self.s
        if s is None:
            return TEMP_REJECTED, f"{what} rejected: no sensor data yet"
        if not self.armed or not self.in_air():
            return DENIED, f"{what} denied: not flying"
        if self.failsafes:
            return TEMP_REJECTED, f"{what} rejected: failsafe active ({', '.join(f.value for f in self.failsafes)})"
        self.nav.set_behaviour(factory(self.nav, s))
        self.mode = mode
        self.text(SEV_INFO, f"{what} started")
        return ACCEPTED, None

    def request_retract(self):
        ct = self.nav.contact_task()
        if ct is None:
            return DENIED, "Retract denied: no contact task"
        ct.abort(self.nav, self.s, "operator")
        return ACCEPTED, None

    def start_scenario(self, scenario) -> None:
        """Scenario at t = 0: armed, reference from flightstack.scenarios. The paper's start in the air; "hover"
        starts on the ground (sitl's hover start) and its climb is seen by the land detector."""
        on_ground = getattr(scenario, "starts_on_ground", scenario.name == "hover")
        self.landed = LandedState.ON_GROUND if on_ground else LandedState.IN_AIR
        self.took_off = not on_ground
        if self.s is not None:
            self.ground_z = self.s.pos_w_m[2]
        self.armed = True
        self.sched.arm()
        self.armed_at_us = self.now_us
        self.nav.home_set = True
        self.nav.set_behaviour(Scenario(scenario))
        self.mode = FlightMode.TRAJECTORY
        self.text(SEV_INFO, f"Scenario {scenario.name} started")

    # --- per service tick (100 Hz) ---------------------------------------------------------------------------
    def update(self, s: NavState) -> None:
        self.s = s
        self.sensors_ok = True
        self._events()
        self._landed_state(s)
        self._auto_disarm(s)
        if self.armed:
            self._failsafes(s)

    def _events(self) -> None:
        evs = self.nav.events
        if not evs:
            return
        self.nav.events = []
        s = self.s
        for ev in evs:
            if ev == NavEvent.TAKEOFF_DONE and self.mode == FlightMode.TAKEOFF:
                self.mode = FlightMode.HOLD
                self.text(SEV_INFO, "Takeoff complete, holding")
            elif ev in (NavEvent.TRAJECTORY_DONE,) and self.mode == FlightMode.TRAJECTORY:
                self.mode = FlightMode.HOLD
                self.nav.hold_at_reference(s)
            elif ev in (NavEvent.CONTACT_DONE, NavEvent.CONTACT_FAILED) and self.mode == FlightMode.CONTACT:
                ct = self.nav.contact_task()
                if (
                    ev == NavEvent.CONTACT_FAILED
                    or (ct is not None and ct.state != dialect.AM_CONTACT_STATE_DONE)
                    or (ct is not None and ct.retract_after)
                ):
                    self.mode = FlightMode.HOLD
                    if ct is not None and ct.state == dialect.AM_CONTACT_STATE_FAILED:
                        self.nav.hold_at_reference(s)
            elif ev == NavEvent.MISSION_PAUSED and self.mode == FlightMode.MISSION:
                self.mode = FlightMode.HOLD
                self.nav.hold_at_reference(s)

    def _landed_state(self, s: NavState) -> None:
        L = LandedState
        st = self.landed
        if st == L.ON_GROUND:
            if not self.armed or self.ground_z is None:
                self.ground_z = s.pos_w_m[2]
                return
            # armed on the ground: whatever lifts the vehicle (takeoff command, a mission's takeoff item,
            # offboard, a reposition) is seen from the reference and the measurement
            sp = self.nav.last_setpoint
            if sp is not None and sp.pos_w_m[2] > self.ground_z + 0.2:
                self.landed = L.TAKEOFF
                st = L.TAKEOFF
            elif s.pos_w_m[2] > self.ground_z + 0.3 or s.vel_w_m_s[2] > 0.3:
                self.landed = L.IN_AIR
                self.took_off = True
                return
            else:
                return
        if not self.armed:  # disarmed off the ground (forced disarm, sim restart): on ground once still 1 s
            v = s.vel_w_m_s
            if abs(v[0]) + abs(v[1]) + abs(v[2]) < 0.1:
                if self._still_since_us is None:
                    self._still_since_us = s.t_us
                if s.t_us - self._still_since_us >= 1_000_000:
                    self.landed = L.ON_GROUND
                    self.ground_z = s.pos_w_m[2]
            else:
                self._still_since_us = None
            return
        if st == L.TAKEOFF:
            gz = self.ground_z if self.ground_z is not None else s.pos_w_m[2]
            if s.pos_w_m[2] > gz + 0.3 or s.vel_w_m_s[2] > 0.3:
                self.landed = L.IN_AIR
                self.took_off = True
            return
        if st == L.IN_AIR and self.nav.is_landing():
            self.landed = L.LANDING
            self._still_since_us = None
            return
        if st == L.LANDING:
            if not self.nav.is_landing():
                self.landed = L.IN_AIR
                return
            sp = self.nav.last_setpoint
            v = s.vel_w_m_s
            still = abs(v[2]) < 0.1 and math.hypot(v[0], v[1]) < 0.2
            pushing = sp is not None and sp.pos_w_m[2] < s.pos_w_m[2] - 0.15
            if still and pushing:
                if self._still_since_us is None:
                    self._still_since_us = s.t_us
                if s.t_us - self._still_since_us >= 1_000_000:
                    self.landed = L.ON_GROUND
                    self.ground_z = s.pos_w_m[2]
                    self.landed_at_us = s.t_us
                    self.text(SEV_INFO, "Landing detected")
                    b = self.nav.behaviour
                    if isinstance(b, MissionRun):
                        b.on_landed(self.nav, s)
                    self.nav.set_behaviour(Idle(s))
                    self.mode = FlightMode.HOLD if not isinstance(b, MissionRun) else self.mode
            else:
                self._still_since_us = None

    def _auto_disarm(self, s: NavState) -> None:
        if not self.armed or self.landed != LandedState.ON_GROUND:
            return
        t_land = self.params.get("COM_DISARM_LAND")
        landed_for_s = (s.t_us - self.landed_at_us) * 1e-6 if self.landed_at_us is not None else -1.0
        if self.took_off and t_land >= 0 and landed_for_s >= t_land:
            self.disarm(DisarmReason.AUTO_LANDED)
            self.landed_at_us = None
            return
        t_pre = self.params.get("COM_DISARM_PRFLT")
        armed_for_s = (s.t_us - self.armed_at_us) * 1e-6 if self.armed_at_us is not None else -1.0
        if not self.took_off and t_pre >= 0 and armed_for_s >= t_pre:
            self.disarm(DisarmReason.AUTO_PREFLIGHT)

    # --- failsafes --------------------------------------------------------------------------------------------
    def _raise(self, reason: FailsafeReason, action: str) -> bool:
        if reason in self.failsafes:
            return False
        self.failsafes.add(reason)
        self.text(SEV_CRITICAL, f"Failsafe: {reason.value}, {action}")
        return True

    def _clear(self, reason: FailsafeReason, msg: str | None = None) -> None:
        if reason in self.failsafes:
            self.failsafes.discard(reason)
            self.text(SEV_INFO, msg or f"{reason.value}: cleared")

    def _action(self, s: NavState, action: str) -> None:
        if not self.in_air():
            return
        if action == "hold":
            self.mode = FlightMode.HOLD
            self.nav.hold(s)
        elif action == "land":
            self.mode = FlightMode.LAND
            self.nav.set_behaviour(Land(s, self.nav.yaw_target(s), self.params.get("MPC_LAND_SPEED")))
        elif action == "rtl":
            self.mode = FlightMode.RTL
            self._start_rtl(s)

    def _failsafes(self, s: NavState) -> None:
        p = self.params
        if s.force_n > p.get("AM_FORCE_LIMIT") or FailsafeReason.FORCE_LIMIT in self.failsafes:
            self._force_limit(s)
        # the slower checks run at 50 Hz of simulated time: a 20 ms reaction is plenty for them
        if s.t_us < self._next_slow_us:
            return
        self._next_slow_us = s.t_us + SLOW_CHECK_US
        self._slow_failsafes(s)

    def _force_limit(self, s: NavState) -> None:
        p = self.params
        # contact-force limit
        if s.force_n > p.get("AM_FORCE_LIMIT"):
            if self._raise(FailsafeReason.FORCE_LIMIT, "retracting"):
                ct = self.nav.contact_task()
                if ct is not None:
                    ct.abort(self.nav, s, f"force {s.force_n:.1f} N above AM_FORCE_LIMIT")
                elif not isinstance(self.nav.behaviour, Scenario):
                    self.nav.arm = Arm(ArmMode.STOW)
                    self._action(s, "hold")
        elif FailsafeReason.FORCE_LIMIT in self.failsafes and s.force_n < 0.5 * p.get("AM_FORCE_LIMIT"):
            self._clear(FailsafeReason.FORCE_LIMIT)

    def _slow_failsafes(self, s: NavState) -> None:
        p = self.params
        # geofence
        g = self.geofence_violation(s) if self.in_air() else None
        for r in (FailsafeReason.GEOFENCE_HORIZONTAL, FailsafeReason.GEOFENCE_VERTICAL):
            if g == r:
                act = int(p.get("GF_ACTION"))
                name = {
                    pp.GF_NONE: "no action",
                    pp.GF_WARN: "warning only",
                    pp.GF_HOLD: "holding",
                    pp.GF_RTL: "returning",
                    pp.GF_TERMINATE: "holding (termination not supported)",
                    pp.GF_LAND: "landing",
                }.get(act, "holding")
                if self._raise(r, name):
                    if act in (pp.GF_HOLD, pp.GF_TERMINATE):
                        self._action(s, "hold")
                    elif act == pp.GF_RTL:
                        self._action(s, "rtl")
                    elif act == pp.GF_LAND:
                        self._action(s, "land")
            elif r in self.failsafes:
                self._clear(r)
        # offboard loss
        if self.mode == FlightMode.OFFBOARD and self.offboard is not None:
            if self.offboard.lost(s.t_us):
                act = int(p.get("COM_OBL_RC_ACT"))
                a = {pp.OBL_LAND: "land", pp.OBL_RTL: "rtl"}.get(act, "hold")
                self._raise(FailsafeReason.OFFBOARD_LOST, {"land": "landing", "rtl": "returning"}.get(a, "holding"))
                self._action(s, a)
        elif (
            FailsafeReason.OFFBOARD_LOST in self.failsafes
            and self.offboard is not None
            and not self.offboard.lost(s.t_us)
        ):
            self._clear(FailsafeReason.OFFBOARD_LOST)
        # GCS link loss
        act = int(p.get("NAV_DLL_ACT"))
        hb = self.last_gcs_heartbeat_us
        if act != pp.DLL_DISABLED and hb is not None:
            lost = (s.t_us - hb) * 1e-6 > p.get("COM_DL_LOSS_T") * self.link_time_scale
            if lost:
                if self._dll_since_us is None:
                    self._dll_since_us = s.t_us
                    self._dll_landed = False
                    a = {pp.DLL_HOLD: "hold", pp.DLL_RTL: "rtl", pp.DLL_LAND: "land"}[act]
                    self._raise(
                        FailsafeReason.GCS_LINK_LOST, {"hold": "holding", "rtl": "returning", "land": "landing"}[a]
                    )
                    if not isinstance(self.nav.behaviour, Scenario):
                        self._action(s, a)
                elif (
                    act == pp.DLL_HOLD
                    and not self._dll_landed
                    and (s.t_us - self._dll_since_us) * 1e-6 > p.get("AM_DLL_LAND_T")
                ):
                    self._dll_landed = True
                    self.text(SEV_CRITICAL, "Failsafe: GCS link still lost, landing")
                    self._action(s, "land")
            elif self._dll_since_us is not None:
                self._dll_since_us = None
                self._clear(FailsafeReason.GCS_LINK_LOST, "GCS link regained")
        elif FailsafeReason.GCS_LINK_LOST in self.failsafes:
            self._dll_since_us = None
            self._clear(FailsafeReason.GCS_LINK_LOST)

    def on_gcs_heartbeat(self, t_us: int) -> None:
        self.last_gcs_heartbeat_us = t_us

    def on_sim_link_lost(self, reason: str) -> None:
        self.sim_link_lost = True
        self.failsafes.add(FailsafeReason.SIM_LINK_LOST)
        self.text(SEV_CRITICAL, f"Failsafe: sim link lost ({reason}); vehicle cannot be controlled")
        if self.armed:
            self.armed = False
            self.last_disarm_reason = DisarmReason.SIM_LINK_LOST
