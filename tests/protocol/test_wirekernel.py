"""protocol.wirekernel / protocol.fastcodec: the compiled sim-link path writes and reads exactly what
protocol.codec (proven equal to pymavlink field by field in test_codec.py) and pymavlink write and read, and
hands everything it does not handle to the general parser."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from fastcrc.crc16 import mcrf4xx

from protocol import codec, fastcodec, wirekernel
from protocol.mav import dialect
from protocol.simlink import SimActuatorFrame, SimSensorFrame
from tests.protocol.test_codec import _cases, _pymav_parse, _same


def _flat_xml(name: str, fields: list) -> np.ndarray:
    out = []
    for v in fields:
        out += list(v) if isinstance(v, list) else [v]
    return np.array(out, np.float64)


def _fit_float64(name: str, fields: list) -> list:
    """The fields with 64-bit integers shifted into 53 bits: the fast path carries values as float64 (its
    messages' only 64-bit integers are time_usec in us and flags)."""
    c = codec.codec_for(name)
    out = []
    for ftype, v in zip(c.fieldtypes, fields, strict=True):
        if ftype in ("uint64_t", "int64_t"):
            fix = lambda x: x if abs(x) <= 2**53 else x >> 11  # noqa: E731
            v = [fix(x) for x in v] if isinstance(v, list) else fix(v)
        out.append(v)
    return out


def test_crc_equals_fastcrc_for_every_length_and_offset():
    rng = np.random.default_rng(3)
    for n in list(range(0, 40)) + [255, 280, 475, 1000]:
        data = rng.integers(0, 256, n).astype(np.uint8)
        for start in range(min(n, 5)):
            for crc0 in (0xFFFF, 0x1234):
                assert wirekernel.crc_accumulate(data, start, n, crc0) == mcrf4xx(bytes(data[start:]), crc0)


@pytest.mark.parametrize("name", codec.HOT_MESSAGES)
def test_fast_encoder_writes_the_codec_bytes_for_every_field(name):
    src, _ = fastcodec._xml_source((name,))
    enc = fastcodec.FastEncoder((name,), src, {})
    rng = random.Random(f"fast-{name}")
    n = 0
    for fields in _cases(name, 120):
        fields = _fit_float64(name, fields)
        seq = rng.randint(0, 255)
        ss_ref, ss_fast = codec.SeqState(7, 9, seq), codec.SeqState(7, 9, seq)
        try:
            ref = codec.encode(ss_ref, name, *fields)
        except codec.CodecError:
            with pytest.raises(codec.CodecError, match=name):
                enc.encode(_flat_xml(name, fields), ss_fast)
            continue
        assert enc.encode(_flat_xml(name, fields), ss_fast) == ref, fields
        assert ss_fast.seq == ss_ref.seq
        n += 1
    assert n > 100


@pytest.mark.parametrize("name", codec.HOT_MESSAGES)
def test_fast_parser_reads_what_pymavlink_reads(name):
    parser = fastcodec.FastParser((name,))
    c = codec.codec_for(name)
    rng = random.Random(f"parse-{name}")
    for fields in _cases(name, 60):
        fields = _fit_float64(name, fields)
        try:
            data = codec.encode(codec.SeqState(rng.randint(0, 255), rng.randint(0, 255), rng.randint(0, 255)),
                                name, *fields)  # fmt: skip
        except codec.CodecError:
            continue
        assert parser.parse(data) == 1
        msgid, sysid, compid, seq, start, length = parser.hdr[0].tolist()
        m = _pymav_parse(data)[0]
        assert (msgid, sysid, compid, seq, start, length) == (c.msgid, m.get_srcSystem(), m.get_srcComponent(),
                                                              m.get_seq(), 0, len(data))  # fmt: skip
        for fname in c.fieldnames:
            o, k = c.flat[fname]
            got = parser.vals[parser.slot[name] + o : parser.slot[name] + o + (k or 1)].tolist()
            want = getattr(m, fname)
            want = list(want) if k else [want]
            if c.fieldtypes[c.fieldnames.index(fname)].startswith(("uint64", "int64")):
                want = [float(x) for x in want]  # float64 on the fast path
            assert _same(got, want), (fname, got, want)


def _sensor_frame(rng: random.Random) -> SimSensorFrame:
    v = np.array([rng.uniform(-50, 50) for _ in range(fastcodec.SENSOR_VECTOR_LEN)], np.float32).astype(np.float64)
    v[0] = rng.randrange(0, 10**9) * 1000
    v[fastcodec.SENSOR_VECTOR_SLICES["in_contact"][0]] = rng.randrange(2)
    if rng.random() < 0.3:  # the truth fields zero (with_truth=False): DISTURBANCE_TRUTH truncates
        o = fastcodec.SENSOR_VECTOR_SLICES["lumped_force_ned_n"][0]
        v[o:] = 0.0
    if rng.random() < 0.2:  # a non-finite or negative-zero float field (not time_usec, not in_contact)
        k = rng.choice([i for i in range(1, len(v)) if i != fastcodec.SENSOR_VECTOR_SLICES["in_contact"][0]])
        v[k] = rng.choice([math.nan, math.inf, -math.inf, -0.0])
    return fastcodec.sensor_frame_from_vector(v)


def test_sensor_frame_fast_path_matches_the_codec_both_ways():
    rng = random.Random(11)
    sp = fastcodec.SensorFrameParser()
    for _ in range(200):
        f = _sensor_frame(rng)
        vec = fastcodec.sensor_vector(f)
        assert fastcodec.sensor_frame_from_vector(vec) == f or any(x != x for x in vec)
        seq = rng.randint(0, 255)
        ss_ref, ss_fast = codec.SeqState(2, 51, seq), codec.SeqState(2, 51, seq)
        data = fastcodec.SENSOR_ENCODER.encode(vec, ss_fast)
        assert data == codec.encode_sensor_frame(f, ss_ref)
        assert ss_fast.seq == ss_ref.seq
        got = sp.sensor_frame(data)
        want = codec.decode_sensor_frame(data)
        assert got is not None and sp.frames == 5
        for name in SimSensorFrame.__slots__:
            assert _same(getattr(got, name), getattr(want, name)), name
            assert type(getattr(got, name)) is type(getattr(want, name)), name
        assert [m.get_type() for m in _pymav_parse(data)] == list(codec.SENSOR_FRAME_MESSAGES)


def test_sensor_fast_path_takes_only_one_clean_frame():
    """Chunks that are not exactly one sensor frame go to the general parser (None here)."""
    rng = random.Random(5)
    sp = fastcodec.SensorFrameParser()
    f = _sensor_frame(rng)
    ss = codec.SeqState(2, 51)
    data = codec.encode_sensor_frame(f, ss)
    parts = codec.FrameParser(keep_raw=True)
    parts.feed(data)
    raw = parts.raw
    hsq = codec.pack_hil_state_quaternion(ss, f.time_usec, (1.0, 0, 0, 0), 0, 0, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0)
    assert sp.sensor_frame(data + hsq) is not None  # the lower-rate extras may come along
    assert sp.sensor_frame(hsq + data) is not None
    later = dataclasses.replace(f, time_usec=f.time_usec + 1000)
    mixed = raw[0] + codec.encode_sensor_frame(later, ss)[len(raw[0]) :]
    bad = {
        "empty": b"",
        "a part missing": b"".join(raw[:4]),
        # (ODOMETRY, the pose at its own rate, may come anywhere or not at all: it is held)
        "HIL_SENSOR not first": raw[2] + raw[0] + raw[1] + b"".join(raw[3:]),
        "two frames": data + codec.encode_sensor_frame(later, ss),
        "parts of two steps": mixed,
        "split across reads": data[:100],
        "a time_usec float64 cannot hold": codec.encode_sensor_frame(dataclasses.replace(f, time_usec=2**53 + 1), ss),
        "garbage after": data + b"\x00",
        "garbage before": b"\x55" + data,
        "bad CRC": data[:-1] + bytes([data[-1] ^ 1]),
        "signed frame": data + _signed_heartbeat(),
        "MAVLink 1": _v1_heartbeat() + data,
        "an unknown id": data
        + codec.encode(codec.SeqState(1, 1), "HEARTBEAT", 6, 8, 0, 0, 4, 3)[:7]
        + b"\x99\x99\x00"
        + b"\x00" * 11,
    }
    for why, chunk in bad.items():
        assert sp.sensor_frame(chunk) is None, why
    # and the general parser still reads what the fast path refused
    assert codec.decode_sensor_frame(hsq + data) == codec.decode_sensor_frame(data)


def _signed_heartbeat() -> bytes:
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = bytes(32)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 0
    mav.signing.timestamp = 1
    return dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)


def _v1_heartbeat() -> bytes:
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.WIRE_PROTOCOL_VERSION = "1.0"
    return dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav, force_mavlink1=True)


def test_answer_encoder_writes_controller_status_then_actuators():
    rng = random.Random(8)
    cs = codec.codec_for("CONTROLLER_STATUS")
    for fields in _cases("CONTROLLER_STATUS", 40):
        fields = _fit_float64("CONTROLLER_STATUS", fields)
        act = SimActuatorFrame(rng.randrange(10**9), tuple(rng.uniform(-1, 1) for _ in range(16)), rng.randrange(256),
                               rng.choice([0, 1]))  # fmt: skip
        ss_ref, ss_fast = codec.SeqState(3, 1, 250), codec.SeqState(3, 1, 250)
        try:
            ref = cs.pack(ss_ref, *fields) + codec.encode_actuator_frame(act, ss_ref)
        except (codec.CodecError, OverflowError, Exception):  # noqa: BLE001 - values the wire cannot carry
            continue
        v = np.zeros(fastcodec.ANSWER_ENCODER.src_len)
        fastcodec.put_status_fields(v, fields)
        fastcodec.put_actuator_frame(v, act)
        assert fastcodec.ANSWER_ENCODER.encode(v, ss_fast) == ref
        assert ss_fast.seq == ss_ref.seq == 252
        ap = fastcodec.AnswerParser()
        assert ap.parse(ref) == 2
        got = ap.actuator_frame()
        assert got == codec.decode_actuator_frame(ref)
    # a time_usec beyond 2**53 is left to the general parser, which reads it exactly
    far = codec.encode_actuator_frame(SimActuatorFrame(2**60 + 1, (0.0,) * 16), codec.SeqState(3, 1))
    ap = fastcodec.AnswerParser()
    assert ap.parse(far) == 1 and ap.actuator_frame() is None
    assert codec.decode_actuator_frame(far).time_usec == 2**60 + 1


def test_values_the_wire_cannot_carry_are_a_codec_error_naming_the_field():
    src, _ = fastcodec._xml_source(("HIL_ACTUATOR_CONTROLS",))
    enc = fastcodec.FastEncoder(("HIL_ACTUATOR_CONTROLS",), src, {})
    good = np.zeros(19)
    enc.encode(good, codec.SeqState(1, 1))
    for k, x, field in ((1, 1e39, "controls"), (17, 256.0, "mode"), (17, -1.0, "mode"), (17, math.nan, "mode"),
                        (0, 1.5, "time_usec"), (18, -3.0, "flags")):  # fmt: skip
        v = good.copy()
        v[k] = x
        with pytest.raises(codec.CodecError, match=f"HIL_ACTUATOR_CONTROLS.{field}"):
            enc.encode(v, codec.SeqState(1, 1))
    with pytest.raises(codec.CodecError, match="float64"):
        enc.encode(np.zeros(3), codec.SeqState(1, 1))


def test_plant_frame_vector_is_the_sensor_frame_flattened():
    from sitl import _sensor_kernel, wire
    from sitl.params import load_sim_config
    from sitl.plant import Plant

    assert _sensor_kernel.N_FRAME_VECTOR == fastcodec.SENSOR_VECTOR_LEN
    # with sensor noise, so that both paths must draw the same noise vectors in the same order
    cfg = load_sim_config(None, ["sensors.accel_noise_m_s2=0.05", "sensors.odom_pos_noise_m=0.01"])
    a, b = Plant(cfg, np.random.default_rng(4)), Plant(cfg, np.random.default_rng(4))
    out = np.empty(fastcodec.SENSOR_VECTOR_LEN)
    for k in range(30):
        for with_truth in (True, False):
            wire.sensor_frame_vector(a, out, with_truth)
            f = wire.sensor_frame(b, with_truth)
            got = fastcodec.sensor_frame_from_vector(out)
            for name in SimSensorFrame.__slots__:
                assert _same(getattr(got, name), getattr(f, name)), (k, name)
        a.step()
        b.step()
