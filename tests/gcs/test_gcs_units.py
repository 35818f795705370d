"""Unit tests of the GCS endpoint pieces that need no simulation: frame splitting, signing, parameter
encoding, geography, trajectories."""

from __future__ import annotations

import math

import pytest

from flightstack import trajectories as tj
from flightstack.gcs.endpoint import split_frames
from flightstack.gcs.params_service import decode_int, encode_int
from flightstack.gcs.signing import Signer, load_key
from flightstack.navigator import LocalProjection
from protocol.mav import dialect

M = dialect
KEY = bytes(range(32))


def _packet(mav, msg) -> bytes:
    b = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return b


def test_split_frames_cuts_concatenated_and_counts_garbage():
    mav = M.MAVLink(None, 1, 1)
    a = _packet(mav, M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
    b = _packet(mav, M.MAVLink_param_request_list_message(1, 1))
    frames, bad = split_frames(b"\x01\x02" + a + b + a[:5])
    assert frames == [a, b]
    assert bad == 2 + 5


def test_signing_accepts_good_rejects_unsigned_bad_and_replayed():
    signer = Signer(KEY)
    tx = M.MAVLink(None, 255, 190)
    tx.signing.secret_key = KEY
    tx.signing.sign_outgoing = True
    tx.signing.timestamp = signer.timestamp + 10
    good = _packet(tx, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert signer.check(good)
    assert not signer.check(good), "the same frame again is a replay"
    good2 = _packet(tx, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert signer.check(good2)
    plain = _packet(M.MAVLink(None, 255, 190), M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert not signer.check(plain)
    wrong = M.MAVLink(None, 255, 191)
    wrong.signing.secret_key = bytes(32)
    wrong.signing.sign_outgoing = True
    wrong.signing.timestamp = signer.timestamp + 100
    assert not signer.check(_packet(wrong, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
    # a forged frame with a huge timestamp must not lock out the genuine stream
    forged = bytearray(_packet(tx, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
    forged[-12:-6] = b"\xff" * 6
    assert not signer.check(bytes(forged))
    assert signer.check(_packet(tx, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
    st = signer.stats
    assert (st.rejected_replay, st.rejected_unsigned, st.rejected_bad_signature) == (1, 1, 2)
    assert "hidden" in repr(signer) and KEY.hex() not in repr(signer)


def test_load_key_raw_and_hex(tmp_path):
    raw = tmp_path / "k.bin"
    raw.write_bytes(KEY)
    hexf = tmp_path / "k.hex"
    hexf.write_text(KEY.hex() + "\n")
    assert load_key(raw) == KEY == load_key(hexf)
    bad = tmp_path / "bad"
    bad.write_text("secret-but-short")
    with pytest.raises(ValueError) as e:
        load_key(bad)
    assert "secret" not in str(e.value)


@pytest.mark.parametrize("v", [0, 1, -1, 10016, 2**31 - 1, -(2**31)])
def test_param_bytewise_int_round_trip(v):
    assert decode_int(encode_int(v)) == v


def test_projection_round_trip():
    pr = LocalProjection(47.397742, 8.545594, 488.0)
    ned = (123.4, -56.7, -8.9)
    lat, lon, alt = pr.to_global(ned)
    back = pr.to_ned(lat, lon, alt)
    assert all(abs(a - b) < 1e-6 for a, b in zip(ned, back, strict=True))
    assert abs(alt - (488.0 + 8.9)) < 1e-9


@pytest.mark.parametrize(
    "traj",
    [
        tj.MinJerkMove.between((0, 0, 1), (3, -2, 4), 2.0, 2.0, 1.0),
        tj.Spiral((0, 1, 3), 1.0, 0.5, 0.2, 10.0),
        tj.circle((1, 2, 3), 2.0, -0.4, 8.0),
        tj.line_from_heading((0, 0, 3), math.pi / 2, 2.0, 0.5),
    ],
)
def test_trajectories_start_at_rest_and_are_continuous(traj):
    p0, v0, a0 = traj.sample(0.0)
    assert all(abs(x) < 1e-9 for x in v0) and all(abs(x) < 1e-9 for x in a0)
    dt = 1e-3
    prev = traj.sample(0.0)
    t = dt
    while t < traj.duration_s + 0.5:
        cur = traj.sample(t)
        for k in range(3):
            # velocity is the derivative of position; no jumps
            assert abs((cur[0][k] - prev[0][k]) / dt - 0.5 * (cur[1][k] + prev[1][k])) < 2e-3
            assert abs(cur[1][k] - prev[1][k]) < 0.05
        prev = cur
        t += dt
    end = traj.sample(traj.duration_s + 1.0)
    assert all(abs(x) < 1e-9 for x in end[1])


def test_line_heading_east_moves_west_negative_y_in_nwu():
    line = tj.line_from_heading((0, 0, 0), math.pi / 2, 2.0, 0.5)  # NED heading east
    end = line.sample(1e3)[0]
    assert abs(end[0]) < 1e-9 and abs(end[1] + 2.0) < 1e-9  # east = -y in NWU


def test_gcs_link_packs_what_pymavlink_packs_signed_or_not():
    """GcsLink.queue packs with the struct codec (codec.packer_for) where it can, else (a char field, a
    signing link) with pymavlink: the frames and their sequence numbers are pymavlink's either way."""
    from flightstack.gcs.endpoint import GcsLink

    msgs = [
        dialect.MAVLink_attitude_message(1234, 0.1, -0.2, 0.3, 0.01, 0.02, -0.03),
        dialect.MAVLink_local_position_ned_message(1234, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
        dialect.MAVLink_statustext_message(6, b"hello"),  # a char field: pymavlink
        dialect.MAVLink_heartbeat_message(2, 12, 209, 4, 4, 3),
        dialect.MAVLink_param_value_message(b"MPC_XY_VEL_MAX", 12.0, 9, 300, 7),  # a char field
        dialect.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190),
    ]
    for signer in (None, Signer(bytes(range(32)))):
        link = GcsLink("udpin:127.0.0.1:0", 0, 7, 1, signer)
        ref = dialect.MAVLink(None, 7, 1)
        if signer is not None:
            signer.setup_encoder(ref)
            ref.signing.link_id = 0
            ref.signing.timestamp = link.encoder.signing.timestamp
        try:
            for k in range(300):  # through a sequence-number wrap
                msg = msgs[k % len(msgs)]
                ours = link.queue(msg)
                theirs = msg.pack(ref)
                ref.seq = (ref.seq + 1) & 0xFF
                assert ours == theirs, (k, msg.get_type(), signer)
                link._tx.clear()
                link._tx_target.clear()
                link._tx_len = 0
        finally:
            link.close()


def test_endpoint_drops_unknown_incompat_flags_and_counts_them():
    from flightstack.gcs.endpoint import GcsEndpoint

    ep = GcsEndpoint(["udpin:127.0.0.1:0"], sysid=1)
    try:
        import socket
        import time

        port = ep.links[0].transport.sock.getsockname()[1]
        mav = M.MAVLink(None, 250, 190)
        good = _packet(mav, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        bad = bytearray(_packet(mav, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        bad[2] |= 0x04
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(bytes(bad) + good, ("127.0.0.1", port))
        got = []
        for _ in range(100):
            got += ep.poll()
            if got:
                break
            time.sleep(0.01)
        assert [m.get_type() for m, _ in got] == ["HEARTBEAT"]
        assert ep.links[0].stats.rx_bad_frames == 1
    finally:
        ep.close()


@pytest.mark.parametrize("scenario", ["paper-sim1", "paper-sim3", "hover"])
def test_vehicle_scenario_flies_the_closed_loop_bits(scenario):
    """A scenario through VehicleApp (commander, navigator, GCS endpoint with no links) gives exactly the
    actuator commands of the in-process closed loop (scripts/closed_loop.py)."""
    import closed_loop as cl

    from flightstack.params import ParamStore
    from flightstack.vehicle import VehicleApp
    from sitl import wire

    loop = cl.build(scenario)
    ref = [loop.step()[1].controls for _ in range(1500)]
    plant = cl.build(scenario).plant
    v = VehicleApp(ParamStore(), gcs_urls=[], scenario=scenario)
    try:
        got = []
        for _ in range(1500):
            act = v.on_sensor_frame(wire.sample_to_frame(plant.sample(), plant.truth()))
            plant.step(wire.actuators_to_inputs(wire.round_actuator_frame(act))[0])
            got.append(act.controls)
        assert got == ref
        assert v.commander.armed and v.commander.mode.name == "TRAJECTORY"
    finally:
        v.close()
