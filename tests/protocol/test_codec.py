"""protocol.codec: byte-identical to pymavlink for every hot message and field, a parser that survives
anything, and sim-link frames that round-trip."""

from __future__ import annotations

import math
import random
import struct

import pytest

from protocol import codec
from protocol.mav import dialect
from protocol.simlink import N_CONTROLS, SimActuatorFrame, SimSensorFrame

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
_F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
_F32_EDGE = [
    0.0, -0.0, 1.0, -1.0, math.inf, -math.inf, math.nan, _F32_MAX, -_F32_MAX,
    struct.unpack("<f", b"\x01\x00\x00\x00")[0],  # smallest subnormal
    struct.unpack("<f", b"\x00\x00\x80\x00")[0],  # smallest normal
    1e-30, 123456.789, 0.1,
]  # fmt: skip


def _rand_scalar(rng: random.Random, ftype: str, mode: str):
    if ftype in ("float", "double"):
        if mode == "zero":
            return 0.0
        if mode == "edge":
            return rng.choice(_F32_EDGE)
        r = rng.random()
        if r < 0.3:
            return struct.unpack("<f", rng.randbytes(4))[0]  # any bit pattern: NaNs, subnormals, huge values
        if r < 0.4:
            return rng.choice(_F32_EDGE)
        if r < 0.5:
            return 0.0
        return rng.uniform(-1e4, 1e4)
    lo, hi = _INT_RANGES[ftype]
    if mode == "zero":
        return 0
    if mode == "edge":
        return rng.choice([lo, hi, 0, 1, hi // 2])
    r = rng.random()
    if r < 0.2:
        return rng.choice([lo, hi, 0])
    return rng.randint(lo, hi)


def _rand_fields(rng: random.Random, c: codec.MessageCodec, mode: str) -> list:
    out = []
    for ftype, n in zip(c.fieldtypes, c.array_lengths, strict=True):
        if n:
            out.append([_rand_scalar(rng, ftype, mode) for _ in range(n)])
        else:
            out.append(_rand_scalar(rng, ftype, mode))
    return out


def _same(a, b) -> bool:
    """Field equality that treats NaN as equal to NaN and tells -0.0 from 0.0; sequences element-wise."""
    if isinstance(a, list | tuple):
        if not isinstance(b, list | tuple) or len(a) != len(b):
            return False
        return all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        a, b = float(a), float(b)
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
    return a == b


def _f32(x):
    if isinstance(x, float):
        return struct.unpack("<f", struct.pack("<f", x))[0]
    return x


def _pymav_pack(name: str, fields: list, sysid: int, compid: int, seq: int) -> bytes:
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    cls = getattr(dialect, f"MAVLink_{name.lower()}_message")
    return cls(*fields).pack(mav)


def _pymav_parse(data: bytes) -> list:
    mav = dialect.MAVLink(None, srcSystem=255, srcComponent=0)
    return mav.parse_buffer(data) or []


def _zero(x):
    return 0.0 if isinstance(x, float) else 0


def _cases(name: str, n: int):
    rng = random.Random(f"codec-{name}")
    c = codec.codec_for(name)
    yield _rand_fields(rng, c, "zero")  # all zeros: the payload truncates to one byte
    for _ in range(8):
        yield _rand_fields(rng, c, "edge")
    for _ in range(n):
        fields = _rand_fields(rng, c, "random")
        if rng.random() < 0.3:  # zero a tail of the wire order, so truncation cuts at many places
            k = rng.randrange(len(fields))
            for j in range(k, len(fields)):
                fields[j] = [_zero(x) for x in fields[j]] if isinstance(fields[j], list) else _zero(fields[j])
        yield fields


@pytest.mark.parametrize("name", codec.HOT_MESSAGES)
def test_layout_comes_from_pymavlink(name):
    c = codec.codec_for(name)
    cls = getattr(dialect, f"MAVLink_{name.lower()}_message")
    assert c.msgid == cls.id
    assert c.crc_extra == cls.crc_extra
    assert c.payload.format == cls.unpacker.format
    assert c.fieldnames == tuple(cls.fieldnames)


@pytest.mark.parametrize("name", codec.HOT_MESSAGES)
def test_bytes_identical_to_pymavlink_and_both_parse_each_other(name):
    c = codec.codec_for(name)
    rng = random.Random(f"ids-{name}")
    parser = codec.FrameParser()
    n_cases = 0
    for fields in _cases(name, 150):
        sysid, compid, seq = rng.randint(0, 255), rng.randint(0, 255), rng.randint(0, 255)
        ss = codec.SeqState(sysid, compid, seq)
        ours = codec.encode(ss, name, *fields)
        assert ss.seq == (seq + 1) % 256
        theirs = _pymav_pack(name, fields, sysid, compid, seq)
        assert ours == theirs, f"{name} {fields}"

        # pymavlink parses our bytes to the same values
        msgs = _pymav_parse(ours)
        assert len(msgs) == 1 and msgs[0].get_type() == name
        m = msgs[0]
        assert (m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) == (sysid, compid, seq)
        for fname, value in zip(c.fieldnames, fields, strict=True):
            expect = [_f32(x) for x in value] if isinstance(value, list) else _f32(value)
            assert _same(getattr(m, fname), expect), f"{name}.{fname}"

        # our parser + decoder read pymavlink's bytes to the same values
        frames = parser.feed(theirs)
        assert len(frames) == 1
        msgid, fsys, fcomp, fseq, payload = frames[0]
        assert (msgid, fsys, fcomp, fseq) == (c.msgid, sysid, compid, seq)
        decoded = codec.decode(msgid, payload)
        assert len(decoded) == len(c.fieldnames)
        for fname, value in zip(c.fieldnames, decoded, strict=True):
            assert _same(value, getattr(m, fname)), f"{name}.{fname}"
        n_cases += 1
    assert n_cases > 150
    assert parser.stats()["bad_crc"] == parser.stats()["garbage_bytes"] == 0


def test_packer_for_any_message_gives_pymavlinks_frames():
    """codec.packer_for (the flight stack's GCS output): every message of the dialect without a char
    field has a codec whose frames are pymavlink's, over random, edge and all-zero values."""
    packable = 0
    for msgid, cls in sorted(dialect.mavlink_map.items()):
        c = codec.packer_for(msgid)
        if any(t.startswith("char") for t in cls.fieldtypes):
            assert c is None, cls.msgname
            continue
        assert c is not None and c.msgid == msgid and c.fieldnames == tuple(cls.fieldnames), cls.msgname
        rng = random.Random(f"packer-{cls.msgname}")
        for mode in ("zero", "edge", "edge", *["random"] * 12):
            fields = _rand_fields(rng, c, mode)
            sysid, compid, seq = rng.randint(0, 255), rng.randint(0, 255), rng.randint(0, 255)
            ours = c.pack(codec.SeqState(sysid, compid, seq), *fields)
            assert ours == _pymav_pack(cls.msgname, fields, sysid, compid, seq), f"{cls.msgname} {fields}"
        packable += 1
    assert packable > 150  # (186 of the 216 messages when this was written; the rest have strings)
    assert codec.packer_for(999_999) is None


def test_decode_pads_truncated_and_ignores_longer_payloads():
    c = codec.codec_for("ODOMETRY")
    full = bytes(range(1, c.size + 1))
    short = full[:10]
    assert codec.decode(c.msgid, short) == c.decode(short + bytes(c.size - 10))
    assert codec.decode(c.msgid, full + b"\x07\x07") == codec.decode(c.msgid, full)
    assert codec.decode(c.msgid, bytearray(short)) == codec.decode(c.msgid, short)
    assert codec.decode(c.msgid, b"") == codec.decode(c.msgid, bytes(c.size))


def test_unencodable_values_raise_codec_error():
    ss = codec.SeqState(1, 1)
    with pytest.raises(codec.CodecError):
        codec.encode(ss, "JOINT_STATE", 0, [1e39, 0.0], [0.0, 0.0], [0.0, 0.0])  # beyond float32
    with pytest.raises(codec.CodecError):
        codec.encode(ss, "CONTACT_WRENCH", 0, [0.0] * 3, 0.0, 256)  # uint8 overflow
    with pytest.raises(codec.CodecError):
        codec.encode(ss, "JOINT_STATE", 0, [0.0], [0.0, 0.0], [0.0, 0.0])  # array too short
    assert ss.seq == 0  # a message that could not be packed uses no sequence number


def test_sequence_wraps():
    ss = codec.SeqState(3, 4, 254)
    frames = codec.FrameParser().feed(b"".join(codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3) for _ in range(4)))
    assert [f[3] for f in frames] == [254, 255, 0, 1]


def test_crc_matches_pymavlink_x25():
    for data in (b"", b"123456789", bytes(range(256))):
        assert codec.x25crc(data) == dialect.x25crc(data).crc


# --- parser robustness -------------------------------------------------------------------------------------


def _stream(rng: random.Random, n: int) -> list[bytes]:
    """n random valid frames of the hot messages."""
    out = []
    ss = codec.SeqState(1, 1)
    for _ in range(n):
        name = rng.choice(codec.HOT_MESSAGES)
        out.append(codec.encode(ss, name, *_rand_fields(rng, codec.codec_for(name), "random")))
    return out


def _frames_bytes(frames) -> list[bytes]:
    return [f[4] for f in frames]


def _payload_of(frame: bytes) -> bytes:
    return frame[10:-2]


def _is_subsequence(needles: list, hay: list) -> bool:
    it = iter(hay)
    return all(any(x == y for y in it) for x in needles)


def test_parser_random_garbage_never_raises():
    rng = random.Random(1)
    p = codec.FrameParser()
    total = 0
    for _ in range(200):
        chunk = bytes(rng.choice([0xFD, 0xFE, rng.randrange(256)]) for _ in range(rng.randrange(1, 300)))
        total += len(chunk)
        p.feed(chunk)
    s = p.stats()
    assert s["garbage_bytes"] > 0
    assert p.pending <= 280 + 300
    assert s["frames"] <= 2  # a random 16-bit CRC match is possible, never more than a handful


def test_parser_resyncs_between_garbage():
    rng = random.Random(2)
    frames = _stream(rng, 300)
    data = bytearray()
    for f in frames:
        if rng.random() < 0.5:
            n = rng.randrange(1, 40)
            data += bytes(rng.choice([0xFD, 0xFE, 0, rng.randrange(256)]) for _ in range(n))
        data += f
    p = codec.FrameParser()
    got = []
    i = 0
    while i < len(data):  # in random chunk sizes
        k = rng.randrange(1, 120)
        got += p.feed(bytes(data[i : i + k]))
        i += k
    assert _is_subsequence([_payload_of(f) for f in frames], _frames_bytes(got))
    s = p.stats()
    assert s["garbage_bytes"] > 0 and s["frames"] >= len(frames)


def test_parser_chunking_does_not_change_the_result():
    rng = random.Random(3)
    frames = _stream(rng, 200)
    data = b"".join(frames)
    whole = codec.FrameParser().feed(data)
    p = codec.FrameParser()
    parts = []
    for b in data:  # byte by byte
        parts += p.feed(bytes((b,)))
    assert whole == parts
    assert len(whole) == len(frames)
    assert p.pending == 0


def test_parser_truncated_frames_then_good_ones():
    rng = random.Random(4)
    frames = _stream(rng, 50)
    data = b""
    for f in frames:
        data += f[: rng.randrange(1, len(f))] + f  # a cut-off copy before each frame
    p = codec.FrameParser()
    got = p.feed(data)
    assert _is_subsequence([_payload_of(f) for f in frames], _frames_bytes(got))


def test_parser_wrong_crc_is_counted_and_dropped():
    ss = codec.SeqState(1, 1)
    good = codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3)
    bad = bytearray(codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3))
    bad[-1] ^= 0x55
    p = codec.FrameParser()
    got = p.feed(bytes(bad) + good)
    assert [f[3] for f in got] == [0]
    assert p.bad_crc == 1


def test_parser_huge_length_byte_does_not_hold_back_later_frames():
    ss = codec.SeqState(1, 1)
    a = bytearray(codec.pack_hil_sensor(ss, *([1] + [1.0] * 13 + [7, 0])))
    a[1] = 255  # claims a 255-byte payload
    b = codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3)
    p = codec.FrameParser()
    got = p.feed(bytes(a) + b)  # far less than 255 bytes in total: the heartbeat must still come out now
    assert [f[0] for f in got] == [codec.MSG_HEARTBEAT]
    assert p.garbage_bytes > 0


def test_parser_unknown_ids_are_counted_and_skipped():
    body = struct.pack("<BBBBBBHB", 3, 0, 0, 9, 1, 1, 24950 & 0xFFFF, 24950 >> 16) + b"abc"
    unknown = b"\xfd" + body + struct.pack("<H", codec.x25crc(body + b"\x11"))
    ss = codec.SeqState(1, 1)
    good = codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3)
    p = codec.FrameParser()
    got = p.feed(unknown + good + unknown + unknown)
    assert [f[0] for f in got] == [codec.MSG_HEARTBEAT]
    assert p.unknown_id == 3
    assert p.garbage_bytes == 0


def test_parser_bad_incompat_flags():
    ss = codec.SeqState(1, 1)
    hb = bytearray(codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3))
    hb[2] = 0x80
    p = codec.FrameParser()
    assert p.feed(bytes(hb) + codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3))[0][3] == 1
    assert p.bad_header == 1


def test_parser_reads_mavlink1_and_signed_frames_from_pymavlink():
    mav = dialect.MAVLink(None, srcSystem=7, srcComponent=8)
    hb = dialect.MAVLink_heartbeat_message(2, 12, 0, 0x030000, 3, 3)
    v1 = hb.pack(mav, force_mavlink1=True)
    assert v1[0] == 0xFE
    signer = dialect.MAVLink(None, srcSystem=7, srcComponent=8)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 1
    signed = hb.pack(signer)
    assert signed[2] & 1
    p = codec.FrameParser()
    got = p.feed(v1 + signed)
    assert len(got) == 2
    assert p.v1_frames == 1 and p.signed_frames == 1
    for f in got:
        assert f[:3] == (0, 7, 8)
        assert codec.decode(f[0], f[4]) == (2, 12, 0, 0x030000, 3, 3)


def test_parser_interleaved_everything():
    """Valid frames of both versions, garbage, bad CRCs, unknown ids and truncated frames, mixed."""
    rng = random.Random(5)
    frames = _stream(rng, 200)
    data = bytearray()
    for f in frames:
        r = rng.random()
        if r < 0.1:
            bad = bytearray(f)
            bad[rng.randrange(1, len(bad))] ^= 1 << rng.randrange(8)
            data += bad
        elif r < 0.2:
            data += f[: rng.randrange(1, len(f))]
        elif r < 0.3:
            data += rng.randbytes(rng.randrange(1, 30))
        data += f
    p = codec.FrameParser()
    got = []
    i = 0
    while i < len(data):
        k = rng.randrange(1, 500)
        got += p.feed(bytes(data[i : i + k]))
        i += k
    assert _is_subsequence([_payload_of(f) for f in frames], _frames_bytes(got))
    assert p.frames <= len(frames) + 2


# --- sim link frames -------------------------------------------------------------------------------------


def _rand_sensor_frame(rng: random.Random) -> SimSensorFrame:
    kw = {}
    for name in SimSensorFrame.__slots__:
        default = getattr(SimSensorFrame(0), name)
        if name == "time_usec":
            kw[name] = rng.randrange(0, 2**40)
        elif name == "in_contact":
            kw[name] = rng.randint(0, 1)
        elif isinstance(default, tuple):
            kw[name] = tuple(rng.uniform(-100, 100) for _ in default)
        else:
            kw[name] = rng.uniform(-2000, 2000)
    return SimSensorFrame(**kw)


def test_sensor_frame_round_trip_and_pymavlink_reads_it():
    rng = random.Random(6)
    ss = codec.SeqState(1, 51)
    for _ in range(100):
        f = _rand_sensor_frame(rng).rounded()
        data = codec.encode_sensor_frame(f, ss)
        assert codec.decode_sensor_frame(data) == f
        msgs = _pymav_parse(data)
        assert [m.get_type() for m in msgs] == [
            "HIL_SENSOR", "ODOMETRY", "JOINT_STATE", "CONTACT_WRENCH", "DISTURBANCE_TRUTH",
        ]  # fmt: skip
        hs, od, js, cw, dt = msgs
        assert all(m.time_usec == f.time_usec for m in msgs)
        assert (hs.xacc, hs.ygyro, hs.zmag) == (f.accel_frd_m_s2[0], f.gyro_frd_rad_s[1], f.mag_frd_gauss[2])
        assert hs.fields_updated == codec.SENSOR_FIELDS_UPDATED
        for bit in ("XACC", "YGYRO", "ZMAG", "ABS_PRESSURE", "PRESSURE_ALT", "TEMPERATURE"):
            assert hs.fields_updated & getattr(dialect, f"HIL_SENSOR_UPDATED_{bit}")
        assert od.frame_id == od.child_frame_id == dialect.MAV_FRAME_LOCAL_NED
        assert od.estimator_type == dialect.MAV_ESTIMATOR_TYPE_NAIVE
        assert math.isnan(od.pose_covariance[0]) and math.isnan(od.velocity_covariance[0])
        assert tuple(od.q) == f.quat_ned_frd and (od.vx, od.vy, od.vz) == f.vel_ned_m_s
        assert tuple(js.position) == f.q_rad and cw.in_contact == f.in_contact
        assert tuple(dt.arm_force) == f.arm_force_ned_n


def test_sensor_frame_missing_part_or_time_mismatch():
    ss = codec.SeqState(1, 51)
    data = codec.encode_sensor_frame(SimSensorFrame(5).rounded(), ss)
    frames = codec.FrameParser().feed(data)
    with pytest.raises(codec.CodecError, match="JOINT_STATE"):
        codec.decode_sensor_frame([f for f in frames if f[0] != codec.MSG_JOINT_STATE])
    other = codec.FrameParser().feed(codec.encode_sensor_frame(SimSensorFrame(6).rounded(), ss))
    mixed = [next(o for o in other if o[0] == f[0]) if f[0] == codec.MSG_ODOMETRY else f for f in frames]
    with pytest.raises(codec.CodecError, match="time_usec"):
        codec.decode_sensor_frame(mixed)


def test_sensor_frame_assembler():
    rng = random.Random(7)
    ss = codec.SeqState(1, 51)
    asm = codec.SensorFrameAssembler()
    p = codec.FrameParser()
    sent = [_rand_sensor_frame(rng).rounded() for _ in range(5)]
    data = b""
    for k, f in enumerate(sent):
        data += codec.encode_sensor_frame(f, ss)
        if k == 2:  # lower-rate messages in between
            data += codec.pack_hil_gps(ss, f.time_usec, 3, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11)
    got = [g for fr in p.feed(data) if (g := asm.add(fr)) is not None]
    assert got == sent
    # a step cut short, then a part of another time
    frames = codec.FrameParser().feed(codec.encode_sensor_frame(sent[0], ss))
    assert asm.add(frames[0]) is None and asm.add(frames[1]) is None
    frames2 = codec.FrameParser().feed(codec.encode_sensor_frame(sent[1], ss))
    assert asm.add(frames2[2]) is None
    assert asm.mismatched == 1
    assert [asm.add(f) for f in frames2][-1] == sent[1]
    assert asm.incomplete == 1


def test_actuator_frame_round_trip_and_pymavlink_reads_it():
    rng = random.Random(8)
    ss = codec.SeqState(1, 1)
    for _ in range(100):
        c = tuple(rng.uniform(-1, 1) for _ in range(N_CONTROLS))
        f = SimActuatorFrame(rng.randrange(2**40), c, rng.randrange(256), rng.choice([0, 1])).rounded()
        data = codec.encode_actuator_frame(f, ss)
        assert codec.decode_actuator_frame(data) == f
        frames = codec.FrameParser().feed(data)
        assert codec.actuator_frame_from_payload(frames[0][4]) == f
        (m,) = _pymav_parse(data)
        assert m.get_type() == "HIL_ACTUATOR_CONTROLS"
        assert (m.time_usec, tuple(m.controls), m.mode, m.flags) == (f.time_usec, f.controls, f.mode, f.flags)
    with pytest.raises(codec.CodecError):
        codec.encode_actuator_frame(SimActuatorFrame(0, (0.0,) * 3), ss)
    with pytest.raises(codec.CodecError):
        codec.decode_actuator_frame(codec.pack_heartbeat(ss, 2, 12, 0, 0, 3, 3))


def test_sensor_frame_bytes_equal_pymavlink_packing_the_five_messages():
    rng = random.Random(9)
    for _ in range(30):
        f = _rand_sensor_frame(rng).rounded()
        sysid, compid, seq = rng.randrange(256), rng.randrange(256), rng.randrange(256)
        ours = codec.encode_sensor_frame(f, codec.SeqState(sysid, compid, seq))
        mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.seq = seq
        t = f.time_usec
        msgs = [
            dialect.MAVLink_hil_sensor_message(
                t, *f.accel_frd_m_s2, *f.gyro_frd_rad_s, *f.mag_frd_gauss, f.abs_pressure_hpa, 0.0,
                f.pressure_alt_m, f.temperature_c, codec.SENSOR_FIELDS_UPDATED, 0,
            ),
            dialect.MAVLink_odometry_message(
                t, dialect.MAV_FRAME_LOCAL_NED, dialect.MAV_FRAME_LOCAL_NED, *f.pos_ned_m, f.quat_ned_frd,
                *f.vel_ned_m_s, *f.omega_frd_rad_s, [math.nan] + [0.0] * 20, [math.nan] + [0.0] * 20,
                0, dialect.MAV_ESTIMATOR_TYPE_NAIVE, 100,
            ),
            dialect.MAVLink_joint_state_message(t, f.q_rad, f.qd_rad_s, f.joint_torque_nm),
            dialect.MAVLink_contact_wrench_message(t, f.force_ee_ned_n, f.normal_force_n, f.in_contact),
            dialect.MAVLink_disturbance_truth_message(
                t, f.lumped_force_ned_n, f.lumped_torque_frd_nm, f.ext_force_ned_n, f.ext_torque_frd_nm,
                f.arm_force_ned_n,
            ),
        ]  # fmt: skip
        theirs = b""
        for m in msgs:
            theirs += m.pack(mav)
            mav.seq = (mav.seq + 1) % 256
        assert ours == theirs


def test_sensor_frame_unencodable_raises_codec_error():
    ss = codec.SeqState(1, 1)
    with pytest.raises(codec.CodecError):
        codec.encode_sensor_frame(SimSensorFrame(0, accel_frd_m_s2=(1e39, 0.0, 0.0)), ss)
    with pytest.raises(codec.CodecError):
        codec.encode_sensor_frame(SimSensorFrame(0, q_rad=(0.0,)), ss)
    with pytest.raises(codec.CodecError):
        codec.encode_sensor_frame(SimSensorFrame(-1), ss)
    assert ss.seq == 0


def test_parser_keep_raw_gives_the_exact_frame_bytes():
    rng = random.Random(10)
    frames = _stream(rng, 50)
    mav = dialect.MAVLink(None, srcSystem=7, srcComponent=8)
    v1 = dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav, force_mavlink1=True)
    data = b"junk" + b"".join(frames) + v1
    p = codec.FrameParser(keep_raw=True)
    got, raw = [], []
    for k in range(0, len(data), 97):
        got += p.feed(data[k : k + 97])
        raw += p.raw
        assert len(p.raw) == len(got) - (len(raw) - len(p.raw))
    assert raw == frames + [v1]
    assert len(got) == len(raw)


def test_bench_codec_runs():
    import bench_codec

    res = bench_codec.run(batches=2, per_batch=3)
    for name in ("sensor frame pack", "sensor frame parse", "actuator frame pack", "actuator frame parse"):
        assert res[name]["codec_us"] > 0 and res[name]["pymavlink_us"] > 0
