"""sitl.hil_messages: HIL_STATE_QUATERNION and HIL_GPS from a step's sensor vector, against the plain Python
conversions the bridge used to make (int() truncation, round() half to even, int16 / uint16 saturation),
through the struct codec and pymavlink."""

from __future__ import annotations

import math
import random

import numpy as np

from protocol import codec, fastcodec
from protocol.mav import dialect
from sitl import hil_messages as hm


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x)))) if math.isfinite(x) else 0


def _reference(vec: np.ndarray, lat: float, lon: float, alt_m: float) -> tuple[bytes, bytes]:
    f = fastcodec.sensor_frame_from_vector(vec)
    acc, vel, w = f.accel_frd_m_s2, f.vel_ned_m_s, f.omega_frd_rad_s
    speed = min(65535, int(math.sqrt(vel[0] ** 2 + vel[1] ** 2 + vel[2] ** 2) * 100.0))
    state = codec.pack_hil_state_quaternion(
        codec.SeqState(2, 51, 9), f.time_usec, f.quat_ned_frd, w[0], w[1], w[2],
        int(lat * 1e7), int(lon * 1e7), int(alt_m * 1000.0), _i16(vel[0] * 100.0), _i16(vel[1] * 100.0),
        _i16(vel[2] * 100.0), speed, speed, *(_i16(a / 9.80665 * 1000.0) for a in acc),
    )  # fmt: skip
    gs = int(math.sqrt(vel[0] * vel[0] + vel[1] * vel[1]) * 100.0)
    cog = int((math.degrees(math.atan2(vel[1], vel[0])) % 360.0) * 100.0) if gs > 10 else 65535
    gps = codec.pack_hil_gps(
        codec.SeqState(2, 51, 9), f.time_usec, 3, int(lat * 1e7), int(lon * 1e7), int(alt_m * 1000.0), 100, 100,
        min(65535, gs), *(_i16(v * 100.0) for v in vel), min(65535, cog), 10, 0, 0,
    )  # fmt: skip
    return state, gps


def _vectors(rng: random.Random, n: int):
    for k in range(n):
        vec = np.zeros(fastcodec.SENSOR_VECTOR_LEN)
        vec[0] = rng.randrange(0, 10**6) * 1000
        scale = rng.choice([1e-3, 0.1, 1.0, 30.0, 400.0, 1e5])  # 1e5: beyond int16 in cm/s and mG
        vec[1:] = np.float32([rng.uniform(-scale, scale) for _ in range(fastcodec.SENSOR_VECTOR_LEN - 1)])
        if k % 5 == 0:  # velocities on exact half centimetres per second: round() goes to even
            for name in ("vel_ned_m_s",):
                o, m = fastcodec.SENSOR_VECTOR_SLICES[name]
                vec[o : o + m] = [rng.randrange(-4000, 4000) / 100.0 + 0.005 for _ in range(m)]
        if k % 7 == 0:  # standing still: no course (65535)
            o, m = fastcodec.SENSOR_VECTOR_SLICES["vel_ned_m_s"]
            vec[o : o + m] = 0.0
        yield vec, rng.uniform(-90.0, 90.0), rng.uniform(-180.0, 180.0), rng.uniform(-400.0, 9000.0)


def test_fields_are_the_plain_python_conversions_and_pymavlink_reads_them():
    rng = random.Random(11)
    hs, hg = np.zeros(hm.N_HIL_STATE), np.zeros(hm.N_HIL_GPS)
    mav = dialect.MAVLink(None)
    n = 0
    for vec, lat, lon, alt in _vectors(rng, 20000):
        hm.hil_state_vector(vec, lat, lon, alt, hs)
        hm.hil_gps_vector(vec, lat, lon, alt, hg)
        state = fastcodec.HIL_STATE_ENCODER.encode(hs, codec.SeqState(2, 51, 9))
        gps = fastcodec.HIL_GPS_ENCODER.encode(hg, codec.SeqState(2, 51, 9))
        assert (state, gps) == _reference(vec, lat, lon, alt), (vec, lat, lon, alt)
        n += 1
    m = mav.parse_buffer(state + gps)
    assert [x.get_type() for x in m] == ["HIL_STATE_QUATERNION", "HIL_GPS"]
    assert m[1].lat == int(lat * 1e7) and m[1].fix_type == 3 and m[1].satellites_visible == 10
    assert n == 20000


def test_half_way_speeds_round_to_even_and_large_ones_saturate():
    vec = np.zeros(fastcodec.SENSOR_VECTOR_LEN)
    o = fastcodec.SENSOR_VECTOR_SLICES["vel_ned_m_s"][0]
    a = fastcodec.SENSOR_VECTOR_SLICES["accel_frd_m_s2"][0]
    vec[o : o + 3] = (0.125, -0.375, 1e6)  # 12.5 cm/s -> 12, -37.5 -> -38, 1e8 -> 32767
    vec[a] = -1e9
    hs, hg = np.zeros(hm.N_HIL_STATE), np.zeros(hm.N_HIL_GPS)
    hm.hil_state_vector(vec, 0.0, 0.0, 0.0, hs)
    hm.hil_gps_vector(vec, 0.0, 0.0, 0.0, hg)
    assert list(hs[11:16]) == [12.0, -38.0, 32767.0, 65535.0, 65535.0] and hs[16] == -32768.0
    assert list(hg[7:11]) == [39.0, 12.0, -38.0, 32767.0]  # ground speed |(0.125, -0.375)| = 39.5 cm/s
