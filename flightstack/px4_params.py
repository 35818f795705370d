"""Parameters of the commander, navigator and GCS endpoint, under PX4's names where PX4 has one.

MAVSDK, QGroundControl and MAVProxy read and set these names (MAVSDK's `set_takeoff_altitude` writes
MIS_TAKEOFF_ALT, `set_maximum_speed` MPC_XY_VEL_MAX, ...). Defaults follow PX4 except where this 2.4 kg
manipulator wants gentler values (speeds, acceptance radii), each noted. Our own additions use the `AM_`
prefix. Importing this module registers them into flightstack.params before any store is built.
"""

from __future__ import annotations

from flightstack.params import ParamDef, register_params


def _f(name: str, default: float, lo: float, hi: float, unit: str, desc: str) -> ParamDef:
    return ParamDef(name, "float", float(default), float(lo), float(hi), unit, desc)


def _i(name: str, default: int, lo: int, hi: int, unit: str, desc: str) -> ParamDef:
    return ParamDef(name, "int", float(default), float(lo), float(hi), unit, desc)


def link_loss_scale(speed: float) -> float:
    """How many simulated seconds count as one second of a link-loss timeout (COM_DL_LOSS_T, COM_OF_LOSS_T, and
    the offboard stream's rate rules) at a speed factor (simulated s per wall s): the factor itself when
    above 1, as PX4's SITL start-up script multiplies these parameters by PX4_SIM_SPEED_FACTOR, so that a
    ground station or an offboard script on the wall clock keeps its link at any speed; 1 at real time and
    slower, and at 0 (as fast as possible: no factor to scale by; scripted runs there need no live link)."""
    return speed if speed > 1.0 else 1.0


# NAV_DLL_ACT / GF_ACTION / COM_OBL_RC_ACT values (PX4's numbering)
DLL_DISABLED, DLL_HOLD, DLL_RTL, DLL_LAND = 0, 1, 2, 3
GF_NONE, GF_WARN, GF_HOLD, GF_RTL, GF_TERMINATE, GF_LAND = 0, 1, 2, 3, 4, 5
OBL_POSITION, OBL_RTL, OBL_LAND, OBL_HOLD = 0, 3, 4, 5

PX4_PARAMS: tuple[ParamDef, ...] = (
    # --- identity (PX4 SITL iris; changing them needs a restart, as on PX4) -------------------------
    _i("SYS_AUTOSTART", 10016, 0, 9999999, "", "Airframe id (PX4 SITL quadrotor); informational"),
    _i("MAV_SYS_ID", 1, 1, 250, "", "MAVLink system id (set from --instance at start; restart to apply)"),
    _i("MAV_TYPE", 2, 0, 50, "", "MAV_TYPE reported in HEARTBEAT (2 = quadrotor)"),
    # --- missions and navigation ---------------------------------------------------------------------
    _f("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "m", "Takeoff altitude above home when takeoff gives none"),
    _f("NAV_ACC_RAD", 0.3, 0.05, 200.0, "m", "Waypoint horizontal acceptance radius (PX4 10 m; manipulator 0.3)"),
    _f("NAV_MC_ALT_RAD", 0.3, 0.05, 200.0, "m", "Waypoint vertical acceptance radius (PX4 0.8 m)"),
    _f("MPC_XY_CRUISE", 2.0, 0.1, 20.0, "m/s", "Horizontal cruise speed in missions (PX4 5 m/s)"),
    _f("MPC_XY_VEL_MAX", 5.0, 0.1, 20.0, "m/s", "Largest horizontal speed (PX4 12 m/s)"),
    _f("MPC_Z_V_AUTO_UP", 1.5, 0.1, 8.0, "m/s", "Climb speed in auto modes (PX4 3 m/s)"),
    _f("MPC_Z_V_AUTO_DN", 1.0, 0.1, 4.0, "m/s", "Descent speed in auto modes (PX4 1.5 m/s)"),
    # PX4's 3 m/s^2 since issue 22 (the prioritised allocator and the bounded command filter,
    # POS_FILT_AMAX/RMAX, fly it: scripts/bench_aggressive.py)
    _f("MPC_ACC_HOR", 3.0, 0.2, 15.0, "m/s^2", "Acceleration of generated paths (PX4 3 m/s^2)"),
    _f("MPC_TKO_SPEED", 1.0, 0.1, 5.0, "m/s", "Takeoff climb speed (PX4 1.5 m/s)"),
    _f("MPC_LAND_SPEED", 0.5, 0.1, 3.0, "m/s", "Landing descent speed (PX4 0.7 m/s)"),
    _f("RTL_RETURN_ALT", 10.0, 0.0, 150.0, "m", "Return altitude above home (PX4 60 m)"),
    # --- arming / landing ----------------------------------------------------------------------------
    _f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "Disarm this long after landing (-1: never)"),
    _f("COM_DISARM_PRFLT", 10.0, -1.0, 60.0, "s", "Disarm if not taken off this long after arming (-1: never)"),
    # --- failsafes -----------------------------------------------------------------------------------
    _f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "Offboard setpoint stream timeout"),
    _i("COM_OBL_RC_ACT", OBL_HOLD, 0, 7, "", "Offboard loss action: 0,5 Hold; 3 RTL; 4 Land"),
    _i(
        "NAV_DLL_ACT",
        DLL_DISABLED,
        0,
        3,
        "",
        "GCS link loss action: 0 off (PX4 default), 1 Hold then Land, 2 RTL, 3 Land",
    ),
    _f("COM_DL_LOSS_T", 10.0, 1.0, 300.0, "s", "GCS heartbeat timeout (once a GCS was seen)"),
    _f("AM_DLL_LAND_T", 30.0, 0.0, 600.0, "s", "NAV_DLL_ACT=1: land after holding this long without GCS"),
    _f("GF_MAX_HOR_DIST", 200.0, 0.0, 10000.0, "m", "Geofence: largest distance from home (0: off)"),
    _f("GF_MAX_VER_DIST", 100.0, 0.0, 10000.0, "m", "Geofence: largest height above home (0: off)"),
    _i("GF_ACTION", GF_HOLD, 0, 5, "", "Geofence action: 0 none, 1 warn, 2 Hold, 3 RTL, 5 Land"),
    # --- contact task (ours) -------------------------------------------------------------------------
    _f("AM_FORCE_LIMIT", 15.0, 0.5, 200.0, "N", "Contact-force limit: above it the task retracts and holds"),
    _f("AM_FORCE_DET", 0.5, 0.01, 20.0, "N", "Normal force that counts as touching the surface"),
    _f("AM_APPR_SPEED", 0.1, 0.01, 1.0, "m/s", "Descent speed while approaching the surface"),
    _f(
        "AM_SURF_Z",
        0.0,
        -1000.0,
        1000.0,
        "m",
        "Expected contact-surface height (world z up): fast descent until near it",
    ),
    _f("AM_APPR_MAX", 5.0, 0.1, 50.0, "m", "Largest descent while approaching before the task fails"),
    _f("AM_SLIDE_SPEED", 0.05, 0.005, 1.0, "m/s", "Default slide speed"),
    _f(
        "AM_SLIDE_RAMP",
        3.0,
        0.1,
        30.0,
        "s",
        "Slide speed ramp-up (and down) time: a gentle start keeps the stick-slip transient off the normal force",
    ),
    _f("AM_ENGAGE_T", 1.0, 0.0, 30.0, "s", "Force within AM_ENGAGE_TOL this long before sliding"),
    _f("AM_ENGAGE_TOL", 0.5, 0.01, 20.0, "N", "Force error accepted as engaged"),
    _f("AM_ENGAGE_TOUT", 10.0, 0.5, 120.0, "s", "Engage timeout (then the task fails and retracts)"),
    _f("AM_F_RAMP", 4.0, 0.1, 100.0, "N/s", "Force-target ramp rate when engaging"),
    _f("AM_LOST_T", 0.5, 0.01, 10.0, "s", "Contact lost this long while sliding: task fails"),
    _f("AM_RETRACT_H", 0.5, 0.0, 10.0, "m", "Climb above the contact height when retracting"),
    _f("AM_APPR_DIST", 0.3, 0.05, 5.0, "m", "Contact plane: tip-to-plane distance of the slow approach"),
    _f("AM_FRICTION", 0.3, 0.0, 2.0, "", "Expected friction coefficient of contact planes (task refusals)"),
    _f("MPC_YAWRAUTO_MAX", 45.0, 1.0, 360.0, "deg/s", "Yaw rate of generated yaw changes (PX4 45 deg/s)"),
)

register_params(PX4_PARAMS)
