"""Synthetic flight logs with known errors, written with pymavlink (for tests, demos and the benchmark).

`write_sim_tlog` writes a sim.tlog-like file: the simulator's messages every step (HIL_SENSOR, ODOMETRY,
JOINT_STATE, CONTACT_WRENCH, DISTURBANCE_TRUTH), the flight stack's answers (HIL_ACTUATOR_CONTROLS,
CONTROLLER_STATUS), lower-rate HIL_STATE_QUATERNION / HIL_GPS / HEARTBEAT, plus GCS-side messages
(STATUSTEXT, COMMAND_LONG/ACK, CONTACT_STATUS, LOCAL_POSITION_NED, ATTITUDE) so that one file exercises
every analysis. The errors are chosen so that the metrics are known in closed form (`SynthTruth`).

`write_other_autopilot_tlog` writes a log with only common messages, as another autopilot would.

Frames as on the wire: local NED, body FRD. The paper's reference (Sim 1 spiral, world NWU:
x = sin 0.5t, y = cos 0.5t, z = t) is flipped to NED here.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass, field

import numpy as np

from protocol.ids import (
    PX4_AUTO_CONTACT,
    PX4_AUTO_LOITER,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    px4_custom_mode,
)
from protocol.mav import dialect

T0_UNIX_US = 1_760_000_000_000_000  # wall-clock start of the synthetic runs (2025-10-09)
_BE_Q = struct.Struct(">Q")


# the flight stack's HIL_ACTUATOR_CONTROLS.mode while armed (flightstack/scheduler.py ARMED_MODE)
ARMED_MODE = (
    dialect.MAV_MODE_FLAG_HIL_ENABLED | dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | dialect.MAV_MODE_FLAG_SAFETY_ARMED
)


@dataclass(frozen=True)
class SynthSpec:
    duration_s: float = 25.0
    rate_hz: int = 1000
    ex_amp_m: float = 0.05  # e_x = ex_amp sin(w_e t) (world NWU, e = reference - actual)
    ey_amp_m: float = 0.02  # e_y = ey_amp cos(w_e t)
    ez_offset_m: float = 0.01  # e_z = ez_offset (constant)
    err_omega_rad_s: float = 2 * math.pi  # 1 Hz: whole periods in every window of whole seconds
    eroll_amp_rad: float = 0.01  # attitude error amplitudes (roll, pitch, yaw), sinusoidal
    dob_bias_n: float = 0.1  # DOB force estimate = truth + bias on every axis (NED)
    contact_start_s: float = 2.0
    contact_loss: tuple[float, float] | None = (10.0, 10.5)  # one loss-of-contact interval
    force_target_n: float = 4.0
    force_err_amp_n: float = 0.2  # F = target - amp sin(2 pi t) while in contact
    saturation: tuple[float, float] | None = (1.0, 1.5)  # rotor 1 clipped in this interval
    gap: tuple[float, float] | None = (3.0, 3.010)  # steps in (a, b) missing (a lost stretch)
    sim_sysid: int = 1
    sim_compid: int = 51
    fs_sysid: int = 1
    fs_compid: int = 1
    gcs_messages: bool = True
    unknown_every: int = 0  # >0: a record with an unknown id every this many steps
    seed: int = 0


@dataclass
class SynthTruth:
    spec: SynthSpec
    n_steps: int
    missing_steps: int
    counts: dict[str, int] = field(default_factory=dict)


def euler_to_quat(roll, pitch, yaw):
    """ZYX Euler (rad) to quaternion (w, x, y, z)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def reference_ned(t):
    """Paper Sim 1 spiral, NED (m, m/s)."""
    pos = np.array([np.sin(0.5 * t), -np.cos(0.5 * t), -t])
    vel = np.array([0.5 * np.cos(0.5 * t), 0.5 * np.sin(0.5 * t), -1.0 + 0 * t])
    return pos, vel


def error_nwu(spec: SynthSpec, t):
    w = spec.err_omega_rad_s
    return np.array([spec.ex_amp_m * np.sin(w * t), spec.ey_amp_m * np.cos(w * t), spec.ez_offset_m + 0 * t])


def _in(iv, t):
    return iv is not None and iv[0] <= t < iv[1]


class _Writer:
    def __init__(self, f):
        self.f = f
        self.links: dict[tuple[int, int], dialect.MAVLink] = {}
        self.counts: dict[str, int] = {}

    def write(self, t_unix_us: int, sysid: int, compid: int, msg) -> None:
        mav = self.links.get((sysid, compid))
        if mav is None:
            mav = self.links[(sysid, compid)] = dialect.MAVLink(None, sysid, compid)
        self.f.write(_BE_Q.pack(t_unix_us) + msg.pack(mav))
        self.counts[msg.msgname] = self.counts.get(msg.msgname, 0) + 1

    def raw(self, t_unix_us: int, packet: bytes) -> None:
        self.f.write(_BE_Q.pack(t_unix_us) + packet)


def unknown_packet(msgid: int = 60001, payload: bytes = b"\x01\x02\x03\x04", seq: int = 0) -> bytes:
    """A well-framed MAVLink 2 packet with an id no dialect here knows (CRC computed with extra 0)."""
    hdr = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, 1, 1, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
    crc = dialect.x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([0]))
    return hdr + payload + struct.pack("<H", crc.crc)


def write_sim_tlog(path: str | os.PathLike, spec: SynthSpec = SynthSpec()) -> SynthTruth:  # noqa: C901
    """Write the synthetic sim.tlog-like file. Returns what was written."""
    n_steps = int(round(spec.duration_s * spec.rate_hz)) + 1
    dt_us = 1_000_000 // spec.rate_hz
    rng = np.random.default_rng(spec.seed)
    missing = 0
    hb_period = spec.rate_hz  # 1 Hz
    hsq_period = max(1, spec.rate_hz // 50)
    gps_period = max(1, spec.rate_hz // 10)
    gcs_period = max(1, spec.rate_hz // 50)
    # every per-step value, vectorised (the loop below only packs)
    tt = np.arange(n_steps) * dt_us * 1e-6
    p_ref, v_ref = reference_ned(tt)
    e_nwu = error_nwu(spec, tt)
    wa = spec.err_omega_rad_s
    att_ref = np.array([0.05 * np.sin(0.5 * tt), 0.03 * np.cos(0.5 * tt), 0.1 + 0 * tt])
    att = att_ref - spec.eroll_amp_rad * np.array([np.sin(wa * tt), np.cos(wa * tt), np.sin(wa * tt)])
    inc = tt >= spec.contact_start_s
    if spec.contact_loss is not None:
        inc &= ~((tt >= spec.contact_loss[0]) & (tt < spec.contact_loss[1]))
    fn_all = np.where(inc, spec.force_target_n - spec.force_err_amp_n * np.sin(2 * np.pi * tt), 0.0)
    P_ref = p_ref.T.tolist()
    V_ref = v_ref.T.tolist()
    P_act = (p_ref - e_nwu * np.array([[1.0], [-1.0], [-1.0]])).T.tolist()  # actual = ref - D e_nwu
    E = e_nwu.T.tolist()
    ATT_ref = att_ref.T.tolist()
    ATT = att.T.tolist()
    Q = np.array(euler_to_quat(*att)).T.tolist()
    INC = inc.tolist()
    FN = fn_all.tolist()
    LF = np.array([0.1 * np.sin(tt), 0.05 + 0 * tt, 0.4905 + 0 * tt]).T.tolist()
    LT = np.array([0.01 + 0 * tt, -0.02 * np.cos(tt), 0 * tt]).T.tolist()
    QJ = np.array([0.3 * np.sin(tt), 0.2 * np.sin(tt)]).T.tolist()
    ACC = (rng.normal(0, 0.05, (n_steps, 3)) - [0.0, 0.0, 9.81]).tolist()
    JIT = rng.integers(0, 200, n_steps).tolist()
    with open(path, "wb") as f:
        w = _Writer(f)
        S = (spec.sim_sysid, spec.sim_compid)
        F = (spec.fs_sysid, spec.fs_compid)
        G = (255, 190)
        for i in range(n_steps):
            t_us = i * dt_us
            t = t_us * 1e-6
            if _in(spec.gap, t) and t > spec.gap[0]:
                missing += 1
                continue
            tw = T0_UNIX_US + t_us + JIT[i]
            pos_ref, vel_ref, pos, vel = P_ref[i], V_ref[i], P_act[i], V_ref[i]
            att_ref, att, q, e = ATT_ref[i], ATT[i], Q[i], E[i]
            in_contact, fn = bool(INC[i]), FN[i]
            lumped_f, lumped_tau = LF[i], LT[i]
            sat = 1 if _in(spec.saturation, t) else 0
            rotors = [1.0 if (sat and k == 0) else 0.573 + 0.001 * k for k in range(4)]
            qj = QJ[i]

            if i % hb_period == 0:
                mode = px4_custom_mode(PX4_MAIN_OFFBOARD) if t >= 1.0 else px4_custom_mode(PX4_MAIN_POSCTL)
                if t >= 15.0:
                    mode = px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_CONTACT)
                if t >= 22.0:
                    mode = px4_custom_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER)
                base = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if t >= 0.5:
                    base |= dialect.MAV_MODE_FLAG_SAFETY_ARMED
                w.write(
                    tw,
                    *F,
                    dialect.MAVLink_heartbeat_message(
                        dialect.MAV_TYPE_QUADROTOR,
                        dialect.MAV_AUTOPILOT_PX4,
                        base,
                        mode,
                        dialect.MAV_STATE_ACTIVE,
                        3,
                    ),
                )
                w.write(
                    tw,
                    *S,
                    dialect.MAVLink_heartbeat_message(
                        dialect.MAV_TYPE_GENERIC,
                        dialect.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        dialect.MAV_STATE_ACTIVE,
                        3,
                    ),
                )
            acc = ACC[i]
            w.write(
                tw,
                *S,
                dialect.MAVLink_hil_sensor_message(
                    t_us,
                    acc[0],
                    acc[1],
                    acc[2],
                    0.01,
                    -0.02,
                    0.005,
                    0.2,
                    0.0,
                    0.4,
                    1013.0,
                    0.0,
                    -t,
                    20.0,
                    0x1FFF,
                    0,
                ),
            )
            w.write(
                tw,
                *S,
                dialect.MAVLink_odometry_message(
                    t_us,
                    dialect.MAV_FRAME_LOCAL_NED,
                    dialect.MAV_FRAME_LOCAL_NED,
                    *pos,
                    q,
                    *vel,
                    0.01,
                    -0.02,
                    0.005,
                    [math.nan] * 21,
                    [math.nan] * 21,
                    0,
                    dialect.MAV_ESTIMATOR_TYPE_MOCAP,
                    100,
                ),
            )
            w.write(
                tw,
                *S,
                dialect.MAVLink_joint_state_message(t_us, qj, [0.3 * math.cos(t), 0.2 * math.cos(t)], [0.1, 0.05]),
            )
            w.write(
                tw,
                *S,
                dialect.MAVLink_contact_wrench_message(t_us, [0.0, 0.3 * fn, -fn], fn, 1 if in_contact else 0),
            )
            w.write(
                tw,
                *S,
                dialect.MAVLink_disturbance_truth_message(
                    t_us,
                    lumped_f,
                    lumped_tau,
                    [0.0, 0.0, 0.0],
                    [0.0, 0.0, 0.0],
                    [0.0, 0.3 * fn, 0.0],
                ),
            )
            if spec.unknown_every and i % spec.unknown_every == 0:
                w.raw(tw, unknown_packet(seq=i))
            w.write(
                tw + 30,
                *F,
                dialect.MAVLink_hil_actuator_controls_message(
                    t_us,
                    rotors + [0.3 * math.sin(t) / 300, 0.0] + [0.0] * 10,
                    ARMED_MODE if t >= 0.5 else dialect.MAV_MODE_FLAG_HIL_ENABLED,  # armed at 0.5 s, as the HEARTBEAT
                    1,
                ),
            )
            w.write(
                tw + 40,
                *F,
                dialect.MAVLink_controller_status_message(
                    t_us,
                    pos_ref,
                    vel_ref,
                    att_ref,
                    [float(x) * 0.1 for x in e] + [0.0, 0.0, 0.0],
                    [float(x) + spec.dob_bias_n for x in lumped_f],
                    lumped_tau,
                    [24.0, 0.0, 0.0, 0.0],
                    sat,
                    0x3F,
                ),
            )
            if i % hsq_period == 0:
                w.write(
                    tw,
                    *S,
                    dialect.MAVLink_hil_state_quaternion_message(
                        t_us,
                        q,
                        0.01,
                        -0.02,
                        0.005,
                        473977420,
                        85455940,
                        int(-pos[2] * 1000) + 488000,
                        int(vel[0] * 100),
                        int(vel[1] * 100),
                        int(vel[2] * 100),
                        60,
                        0,
                        0,
                        0,
                        0,
                    ),
                )
            if i % gps_period == 0:
                w.write(
                    tw,
                    *S,
                    dialect.MAVLink_hil_gps_message(
                        t_us,
                        3,
                        473977420,
                        85455940,
                        int(-pos[2] * 1000) + 488000,
                        100,
                        100,
                        60,
                        int(vel[0] * 100),
                        int(vel[1] * 100),
                        int(vel[2] * 100),
                        0,
                        10,
                        0,
                        0,
                    ),
                )
            if spec.gcs_messages and i % gcs_period == 0:
                tb = t_us // 1000
                w.write(
                    tw + 50,
                    *F,
                    dialect.MAVLink_local_position_ned_message(tb, *pos, *vel),
                )
                w.write(
                    tw + 50,
                    *F,
                    dialect.MAVLink_attitude_message(tb, *att, 0.01, -0.02, 0.005),
                )
                w.write(
                    tw + 50,
                    *F,
                    dialect.MAVLink_contact_status_message(
                        t_us,
                        spec.force_target_n if t >= spec.contact_start_s - 1 else 0.0,
                        fn,
                        0.001,
                        qj,
                        3 if in_contact else 1,
                        1 if in_contact else 0,
                    ),
                )
                w.write(
                    tw + 50,
                    *F,
                    dialect.MAVLink_force_target_message(
                        t_us, 0, 0, spec.force_target_n if t >= spec.contact_start_s - 1 else 0.0
                    ),
                )
            if spec.gcs_messages:
                if i == 0:
                    w.write(
                        tw,
                        *G,
                        dialect.MAVLink_command_long_message(
                            1, 1, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                        ),
                    )
                if i == spec.rate_hz // 2:
                    w.write(
                        tw,
                        *F,
                        dialect.MAVLink_command_ack_message(
                            dialect.MAV_CMD_COMPONENT_ARM_DISARM, dialect.MAV_RESULT_ACCEPTED, 0, 0, 255, 190
                        ),
                    )
                    w.write(
                        tw,
                        *F,
                        dialect.MAVLink_statustext_message(dialect.MAV_SEVERITY_INFO, b"Armed by GCS", 0, 0),
                    )
                if i == int(12.0 * spec.rate_hz):
                    w.write(
                        tw,
                        *F,
                        dialect.MAVLink_statustext_message(
                            dialect.MAV_SEVERITY_CRITICAL, b"Failsafe: offboard stream lost", 0, 0
                        ),
                    )
    return SynthTruth(spec=spec, n_steps=n_steps, missing_steps=missing, counts=w.counts)


def write_other_autopilot_tlog(
    path: str | os.PathLike,
    duration_s: float = 25.0,
    rate_hz: int = 50,
    ex_amp_m: float = 0.05,
    boot_offset_ms: int = 123_000,
) -> dict:
    """A log with only common messages (HEARTBEAT, ATTITUDE, LOCAL_POSITION_NED, POSITION_TARGET_LOCAL_NED,
    GLOBAL_POSITION_INT, STATUSTEXT), as an ArduPilot-like autopilot writes it. e_x = ex_amp sin(2 pi t)."""
    counts: dict[str, int] = {}
    with open(path, "wb") as f:
        w = _Writer(f)
        n = int(duration_s * rate_hz) + 1
        for i in range(n):
            t = i / rate_hz
            tb = boot_offset_ms + int(round(t * 1000))
            tw = T0_UNIX_US + int(t * 1e6)
            if i % rate_hz == 0:
                armed = dialect.MAV_MODE_FLAG_SAFETY_ARMED if t >= 2 else 0
                w.write(
                    tw,
                    1,
                    1,
                    dialect.MAVLink_heartbeat_message(
                        dialect.MAV_TYPE_QUADROTOR,
                        dialect.MAV_AUTOPILOT_ARDUPILOTMEGA,
                        dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed,
                        4 if t >= 5 else 0,
                        dialect.MAV_STATE_ACTIVE,
                        3,
                    ),
                )
                w.write(
                    tw,
                    255,
                    190,
                    dialect.MAVLink_heartbeat_message(dialect.MAV_TYPE_GCS, dialect.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                )
            ref = (math.sin(0.5 * t), -math.cos(0.5 * t), -2.0)
            pos = (ref[0] - ex_amp_m * math.sin(2 * math.pi * t), ref[1], ref[2])
            w.write(
                tw,
                1,
                1,
                dialect.MAVLink_position_target_local_ned_message(
                    tb, dialect.MAV_FRAME_LOCAL_NED, 0b110111111000, *ref, 0, 0, 0, 0, 0, 0, 0, 0
                ),
            )
            w.write(tw, 1, 1, dialect.MAVLink_local_position_ned_message(tb, *pos, 0.0, 0.0, 0.0))
            w.write(tw, 1, 1, dialect.MAVLink_attitude_message(tb, 0.01, -0.02, 0.3, 0.0, 0.0, 0.0))
            w.write(
                tw,
                1,
                1,
                dialect.MAVLink_global_position_int_message(tb, 473977420, 85455940, 490000, 2000, 0, 0, 0, 0),
            )
            if i == 2 * rate_hz:
                w.write(
                    tw,
                    1,
                    1,
                    dialect.MAVLink_statustext_message(dialect.MAV_SEVERITY_INFO, b"Arming motors", 0, 0),
                )
        counts = w.counts
    return counts


_INT_RANGES = {
    "int8_t": (-128, 127),
    "uint8_t": (0, 255),
    "uint8_t_mavlink_version": (0, 255),
    "int16_t": (-(1 << 15), (1 << 15) - 1),
    "uint16_t": (0, (1 << 16) - 1),
    "int32_t": (-(1 << 31), (1 << 31) - 1),
    "uint32_t": (0, (1 << 32) - 1),
    "int64_t": (-(1 << 63), (1 << 63) - 1),
    "uint64_t": (0, (1 << 64) - 1),
}


def random_message(cls, rng: np.random.Generator):
    """An instance of a pymavlink message class with random values in every field (arrays, strings,
    extension fields, the odd NaN and all-zero tail that MAVLink 2 truncates)."""
    args = []
    alens = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    zero_tail = rng.random() < 0.2
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        alen = alens[name]
        n = max(alen, 1)
        if ftype == "char":
            k = int(rng.integers(0, n + 1))
            letters = rng.integers(32, 127, size=k).astype(np.uint8).tobytes()
            args.append(letters if alen else (letters[:1] or b"a"))
            continue
        if ftype in ("float", "double"):
            v = rng.normal(0.0, 100.0, size=n)
            if rng.random() < 0.05:
                v[0] = math.nan
            vals = [float(np.float32(x)) if ftype == "float" else float(x) for x in v]
        else:
            lo, hi = _INT_RANGES[ftype]
            vals = [
                int(x)
                for x in rng.integers(
                    lo, hi, size=n, endpoint=True, dtype=np.int64 if ftype != "uint64_t" else np.uint64
                )
            ]
        if zero_tail:
            vals = [0 * x for x in vals]
        args.append(vals if alen else vals[0])
    return cls(*args)


def write_every_message_tlog(
    path: str | os.PathLike, copies: int = 3, seed: int = 1, short_v1: bool = False
) -> dict[str, int]:
    """Every message type of the dialect (common.xml + ours), `copies` times each with random values,
    mixing MAVLink 2, MAVLink 1 (ids < 256) and signed MAVLink 2 packets.

    pymavlink's tlog reader mis-frames a MAVLink 1 packet shorter than 12 bytes (its parser reads ahead
    into the next record's timestamp), so such packets are written as MAVLink 2 unless `short_v1`."""
    rng = np.random.default_rng(seed)
    counts: dict[str, int] = {}
    with open(path, "wb") as f:
        mav2 = dialect.MAVLink(None, 7, 42)
        mav1 = dialect.MAVLink(None, 8, 43)
        signed = dialect.MAVLink(None, 9, 44)
        signed.signing.secret_key = bytes(range(32))
        signed.signing.link_id = 3
        signed.signing.sign_outgoing = True
        t = T0_UNIX_US
        for _ in range(copies):
            for mid in sorted(dialect.mavlink_map):
                cls = dialect.mavlink_map[mid]
                msg = random_message(cls, rng)
                r = rng.random()
                v1_len = 8 + cls.unpacker.size  # header + CRC + payload (upper bound without extensions)
                if mid < 256 and r < 0.3 and (short_v1 or v1_len >= 12):
                    pkt = msg.pack(mav1, force_mavlink1=True)
                elif r > 0.85:
                    pkt = msg.pack(signed)
                else:
                    pkt = msg.pack(mav2)
                t += int(rng.integers(1, 5000))
                f.write(_BE_Q.pack(t) + pkt)
                counts[cls.msgname] = counts.get(cls.msgname, 0) + 1
    return counts
