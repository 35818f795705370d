"""MAVLink 2 signing against the real processes (start_sitl.sh --signing-key FILE, instance 63).

- 100 % of unsigned, wrongly signed and replayed commands are rejected: no COMMAND_ACK for any of them, and
  the vehicle counts each one: live in SYS_STATUS.errors_comm (bad frames + signing rejections, summed;
  flightstack/vehicle.py endpoint_drop_count), which must grow by exactly the number of rejected frames, and by
  kind in the flight stack's log ("frames rejected by signing (unsigned N, bad signature N, replayed N)" at
  1, 2, 4, 8... rejections, and "GCS link counters at close: ... signing: SigningStats(...)"), which must hold
  the exact totals of this file when the run is stopped.
- Signed commands are accepted.
- The key never appears in any log file or in the processes' output (raw bytes, hex either case, base64).
"""

from __future__ import annotations

import base64
import re
import time

import pytest

from protocol import ids
from protocol.mav import dialect
from tests.robustness.rig import SitlRun
from tests.system.procs import Procs

M = dialect
INST = 63
KEY = bytes.fromhex("a5" * 4 + "0123456789abcdef" * 3 + "5a" * 4)
WRONG = bytes(reversed(KEY))
N = 50
EPOCH_2015_S = 1420070400


def signer(key: bytes, link_id: int = 1, src: int = 245):
    mav = M.MAVLink(None, src, 190)
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = int((time.time() - EPOCH_2015_S) * 100_000)
    return mav


def request_version(sysid: int):
    return M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                          M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)


@pytest.fixture(scope="module")
def signed_vehicle(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("signing")
    keyfile = tmp / "key.hex"
    keyfile.write_text(KEY.hex() + "\n")
    procs = Procs()
    run = SitlRun(procs, tmp, INST, "--signing-key", str(keyfile), speed=0.0, name="sig")
    g = run.gcs()
    try:
        assert g.wait("HEARTBEAT", timeout_s=90) is not None, run.text()[-3000:]
        yield run, g, procs
    finally:
        run.close()
        procs.stop_all()


def _errors_comm(g) -> int:
    m = g.wait("SYS_STATUS", timeout_s=10)
    assert m is not None
    return m.errors_comm


def _send(g, frames: list[bytes]) -> None:
    """Raw frames from the listening station's own socket: a COMMAND_ACK is addressed to the sender's system
    (245) and goes back where that system was heard (MAVLink routing), i.e. to this station."""
    sock = g.conn.port
    for f in frames:
        g.send(lambda _mav, f=f: sock.sendto(f, ("127.0.0.1", ids.gcs_local_port(INST))))
        time.sleep(0.002)


def _acks(g, since: int) -> int:
    return sum(1 for _, m in g.since("COMMAND_ACK", since) if m.command == M.MAV_CMD_REQUEST_MESSAGE)


def test_vehicle_signs_its_own_frames(signed_vehicle):
    run, g, _ = signed_vehicle
    hb = g.wait("HEARTBEAT", timeout_s=10)
    assert hb is not None and hb.get_msgbuf()[2] & 0x01, "the vehicle's frames are not signed"
    assert len(hb.get_msgbuf()) == 12 + hb.get_msgbuf()[1] + 13  # header, payload, signature


def test_signed_commands_are_accepted(signed_vehicle):
    run, g, _ = signed_vehicle
    mav = signer(KEY)
    i = g.mark()
    frames = []
    for _ in range(5):
        frames.append(bytes(request_version(run.sysid).pack(mav)))
    _send(g, frames)
    assert g.wait("COMMAND_ACK", lambda m: m.result == M.MAV_RESULT_ACCEPTED, timeout_s=10, since=i) is not None
    time.sleep(1.0)
    assert _acks(g, i) == 5
    assert g.wait("AUTOPILOT_VERSION", timeout_s=5, since=i) is not None


@pytest.mark.parametrize("kind", ["unsigned", "wrong-key", "replayed", "forged-timestamp-lockout"])
def test_bad_signatures_are_all_rejected_and_counted(signed_vehicle, kind):
    run, g, _ = signed_vehicle
    before = _errors_comm(g)
    if kind == "unsigned":
        mav = M.MAVLink(None, 245, 190)
        frames = [bytes(request_version(run.sysid).pack(mav)) for _ in range(N)]
    elif kind == "wrong-key":
        mav = signer(WRONG, link_id=2)
        frames = [bytes(request_version(run.sysid).pack(mav)) for _ in range(N)]
    elif kind == "replayed":
        mav = signer(KEY, link_id=4)
        good = bytes(request_version(run.sysid).pack(mav))
        i = g.mark()
        _send(g, [good])
        assert g.wait("COMMAND_ACK", timeout_s=10, since=i) is not None, "the original was not accepted"
        time.sleep(0.5)
        before = _errors_comm(g)
        frames = [good] * N
    else:
        # one forged frame (wrong key) with a huge timestamp must not lock out the genuine stream afterwards
        mav = signer(WRONG, link_id=5)
        mav.signing.timestamp += 10**12
        frames = [bytes(request_version(run.sysid).pack(mav)) for _ in range(N)]
    i = g.mark()
    _send(g, frames)
    time.sleep(1.5)
    assert _acks(g, i) == 0, f"{kind}: {_acks(g, i)} of {N} were answered"
    after = wait_errors(g, before + N)
    assert after - before == N, f"{kind}: errors_comm grew by {after - before}, {N} frames were rejected"
    if kind == "forged-timestamp-lockout":
        mav = signer(KEY, link_id=5)
        i = g.mark()
        _send(g, [bytes(request_version(run.sysid).pack(mav))])
        assert g.wait("COMMAND_ACK", timeout_s=10, since=i) is not None, "the genuine sender was locked out"


def wait_errors(g, target: int, timeout_s: float = 10.0) -> int:
    deadline = time.monotonic() + timeout_s
    v = _errors_comm(g)
    while v < target and time.monotonic() < deadline:
        v = _errors_comm(g)
    return v


def test_rejections_are_counted_by_kind_in_the_log(signed_vehicle):
    """Last but one: stops the run, then reads the flight stack's closing counters."""
    run, g, procs = signed_vehicle
    procs.stop_all()
    text = run.text()
    m = re.search(r"SigningStats\(accepted=(\d+), rejected_unsigned=(\d+), rejected_bad_signature=(\d+), "
                  r"rejected_replay=(\d+)\)", text)
    assert m, "no signing counters in the flight stack's log: " + text[-2000:]
    accepted, unsigned, bad, replay = map(int, m.groups())
    assert unsigned == N, unsigned  # 'unsigned'; GCS heartbeats are not sent by this test's listener
    assert bad == 2 * N, bad  # 'wrong-key' + 'forged-timestamp-lockout'
    assert replay == N, replay  # 'replayed'
    assert accepted == 5 + 1 + 1, accepted  # 5 signed, the replay's original, the genuine sender after the forgery
    assert re.search(r"frames rejected by signing \(unsigned \d+, bad signature \d+, replayed \d+\)", text)


def test_the_key_is_never_logged(signed_vehicle):
    run, g, procs = signed_vehicle
    procs.stop_all()
    needles = [KEY, KEY.hex().encode(), KEY.hex().upper().encode(), base64.b64encode(KEY),
               KEY[:16].hex().encode(), KEY[8:24]]
    files = [p for p in run.log_dir.rglob("*") if p.is_file()] + [run.out]
    assert any(p.name == "gcs.tlog" for p in files)
    for p in files:
        data = p.read_bytes()
        for n in needles:
            assert n not in data, f"the key (or part of it) appears in {p.name}"
