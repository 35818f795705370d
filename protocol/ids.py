"""Ids, ports, modes and scalings of the wire contract (design.md section 1 and 5), in one place."""

from __future__ import annotations

# --- ports (design.md section 1); every port but the GCS port is offset by the instance number ----------
SIM_PORT_BASE = 4560  # sitl TCP server
GCS_PORT = 14550  # ground stations (QGroundControl, MAVProxy) listen here, for every instance (PX4)
API_PORT_BASE = 14540  # MAVSDK / offboard apps listen here
GCS_LOCAL_PORT_BASE = 18570  # flightstack's local port toward the GCS port
API_LOCAL_PORT_BASE = 14580  # flightstack's local port toward the API port
ZENOH_PORT = 7447  # loopback rendezvous of zenoh links without named endpoints (protocol.links)


def sim_port(instance: int) -> int:
    return SIM_PORT_BASE + instance


def api_port(instance: int) -> int:
    return API_PORT_BASE + instance


def gcs_local_port(instance: int) -> int:
    return GCS_LOCAL_PORT_BASE + instance


def api_local_port(instance: int) -> int:
    return API_LOCAL_PORT_BASE + instance


ZENOH_SIM_PORT_BASE = 7447  # default loopback zenoh endpoint of the sim link (the simulator listens)


def zenoh_sim_port(instance: int) -> int:
    """Loopback TCP port of the sim link's zenoh endpoint when the URL names none."""
    return ZENOH_SIM_PORT_BASE + instance


def vehicle_sysid(instance: int) -> int:
    """System id of the vehicle (flight stack) of an instance."""
    return instance + 1


VEHICLE_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
SIM_COMPID = 51  # the simulator's component id on the sim link (arbitrary, not an autopilot)

# --- sim link scalings (dialect XML documents the channel map) ----------------------------------------
ROTOR_OMEGA_MAX_RAD_S = 1100.0  # controls[0..3] = omega_cmd / ROTOR_OMEGA_MAX_RAD_S
JOINT_QDD_MAX_RAD_S2 = 300.0  # controls[4..5] = qdd_cmd / JOINT_QDD_MAX_RAD_S2
SIM_STEP_US = 1000  # the step period of the whole system (1 kHz lockstep), us: its one definition
# (the simulator's default integrator.dt_us, the flight stack's control period; a flight stack refuses a
# simulator that steps at another period)
HIL_GPS_PERIOD_US = 100_000  # 10 Hz
HIL_STATE_PERIOD_US = 20_000  # 50 Hz

# --- PX4 custom modes (px4_custom_mode.h): custom_mode = main << 16 | sub << 24 ------------------------
PX4_MAIN_MANUAL = 1
PX4_MAIN_ALTCTL = 2
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_ACRO = 5
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_STABILIZED = 7

PX4_AUTO_READY = 1
PX4_AUTO_TAKEOFF = 2
PX4_AUTO_LOITER = 3
PX4_AUTO_MISSION = 4
PX4_AUTO_RTL = 5
PX4_AUTO_LAND = 6
PX4_AUTO_CONTACT = 20  # private sub-mode of AUTO for the contact task (not in PX4)
PX4_AUTO_TRAJECTORY = 21  # private sub-mode of AUTO for on-board trajectories and scenarios (not in PX4)


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def px4_mode_split(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


# PX4 mode names (as QGroundControl and MAVSDK show them) -> (main mode, sub mode)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (PX4_MAIN_MANUAL, 0),
    "STABILIZED": (PX4_MAIN_STABILIZED, 0),
    "ACRO": (PX4_MAIN_ACRO, 0),
    "ALTCTL": (PX4_MAIN_ALTCTL, 0),
    "POSCTL": (PX4_MAIN_POSCTL, 0),
    "OFFBOARD": (PX4_MAIN_OFFBOARD, 0),
    "AUTO.READY": (PX4_MAIN_AUTO, PX4_AUTO_READY),
    "AUTO.TAKEOFF": (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF),
    "AUTO.LOITER": (PX4_MAIN_AUTO, PX4_AUTO_LOITER),
    "AUTO.MISSION": (PX4_MAIN_AUTO, PX4_AUTO_MISSION),
    "AUTO.RTL": (PX4_MAIN_AUTO, PX4_AUTO_RTL),
    "AUTO.LAND": (PX4_MAIN_AUTO, PX4_AUTO_LAND),
    "CONTACT": (PX4_MAIN_AUTO, PX4_AUTO_CONTACT),
    "AUTO.TRAJECTORY": (PX4_MAIN_AUTO, PX4_AUTO_TRAJECTORY),
}


def px4_mode_name(custom_mode: int) -> str:
    """The PX4 mode decoder, the one of the system: the name (PX4_MODES) of a HEARTBEAT custom_mode; a main
    mode other than AUTO matches with any sub mode 0; unknown modes as `main=M,sub=S`."""
    main, sub = px4_mode_split(int(custom_mode))
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or (main != PX4_MAIN_AUTO and sub == 0)):
            return name
    return f"main={main},sub={sub}"

# --- scenarios (design.md section 6): armed and started at simulated time 0, ended after their duration --
SCENARIO_DURATION_S = {
    "hover": 20.0,
    "paper-sim1": 30.0,
    "paper-sim2": 30.0,
    "paper-sim3": 30.0,
}
