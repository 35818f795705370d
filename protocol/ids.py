"""Ids, ports, modes and scalings of the wire contract (design.md section 1 and 5), in one place."""

from __future__ import annotations

# --- ports (design.md section 1); every port but the GCS port is offset by the instance number ----------
SIM_PORT_BASE = 4560  # sitl TCP server
GCS_PORT = 14550  # ground stations (QGroundControl, MAVProxy) listen here, for every instance (PX4)
API_PORT_BASE = 14540  # MAVSDK / offboard apps listen here
GCS_LOCAL_PORT_BASE = 18570  # flightstack's local port toward the GCS port
API_LOCAL_PORT_BASE = 14580  # flightstack's local port toward the API port
ZENOH_PORT = 7447  # loopback rendezvous of zenoh links without named endpoints (protocol.links)


MAX_INSTANCE = 199  # instances 0..199: every port below stays distinct (test_ids proves it)
PX4_INSTANCES = 10  # instances 0..9 use PX4's API ports 14540..14549 exactly
API_PORT_HIGH_BASE = 14800  # instance N >= 10: API port 14800+N (14810..14999), clear of 14550 and 14580+N


def sim_port(instance: int) -> int:
    return SIM_PORT_BASE + instance


def api_port(instance: int) -> int:
    """The instance's API port (MAVSDK, the ground CLI): PX4's 14540+N for N < 10; from N = 10, where PX4's
    scheme would land on the GCS port 14550, 14800+N."""
    return API_PORT_BASE + instance if instance < PX4_INSTANCES else API_PORT_HIGH_BASE + instance


def instance_ports(instance: int) -> dict[str, int]:
    """Every port an instance uses, by role (sim: TCP; the others UDP). ValueError outside 0..MAX_INSTANCE."""
    if not 0 <= instance <= MAX_INSTANCE:
        raise ValueError(f"instance {instance} is outside 0..{MAX_INSTANCE}")
    return {
        "sim": sim_port(instance),
        "api": api_port(instance),
        "gcs_local": gcs_local_port(instance),
        "api_local": api_local_port(instance),
    }


def port_owner(port: int) -> str | None:
    """Which role of which instance uses this UDP/TCP port ('the GCS port', 'API port of instance 3'...), or
    None: how a collision is named."""
    if port == GCS_PORT:
        return "the GCS port"
    for n in range(MAX_INSTANCE + 1):
        for role, p in instance_ports(n).items():
            if p == port:
                return f"the {role.replace('_', ' ')} port of instance {n}"
    return None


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
PX4_AUTO_VTOL_TAKEOFF = 10
PX4_AUTO_EXTERNAL1 = 11  # PX4's external-mode sub-modes (AUTO, EXTERNAL1..8 = 11..18): modes a component adds,
# named to ground stations through AVAILABLE_MODES (flightstack.gcs.streams.available_modes)
PX4_AUTO_CONTACT = PX4_AUTO_EXTERNAL1  # the contact task
PX4_AUTO_TRAJECTORY = PX4_AUTO_EXTERNAL1 + 1  # on-board trajectories and the scenarios (EXTERNAL2)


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
