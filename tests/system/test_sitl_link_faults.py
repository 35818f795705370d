"""The simulator process against a scripted flight-stack peer over real TCP: bad bytes, stale answers,
a stalled or vanished peer, a port in use. Each case ends with a defined exit and a log line saying why.
"""

from __future__ import annotations

import math
import random
import re
import socket
import struct
import time

import pytest

from protocol import codec, ids
from protocol.codec import FrameParser, SensorFrameAssembler, SeqState
from protocol.simlink import SimActuatorFrame
from tests.system.procs import Procs, read_log, wait_exit, wait_port

HOVER_C = 0.0  # rotors off: the default scenario rests on the ground


class FakeFlightStack:
    """A minimal flight-stack peer on the sim link, written against the wire contract only."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.parser = FrameParser()
        self.asm = SensorFrameAssembler()
        self.ss = SeqState(1, 1)
        self.last_t: int | None = None

    def next_frame(self, timeout_s: float = 10.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                return None
            for parsed in self.parser.feed(data):
                frame = self.asm.add(parsed)
                if frame is not None and (self.last_t is None or frame.time_usec > self.last_t):
                    self.last_t = frame.time_usec
                    return frame
        return None

    def answer(self, t_us: int, controls=None, prefix: bytes = b"") -> None:
        c = tuple(controls) if controls is not None else (0.0,) * 16
        self.sock.sendall(prefix + codec.encode_actuator_frame(SimActuatorFrame(t_us, c), self.ss))

    def close(self) -> None:
        self.sock.close()


def _counters(text: str) -> dict[str, int]:
    m = re.search(r"link counters (\{.*\})", text)
    assert m, f"no counters line in the sitl log:\n{text[-2000:]}"
    return {k: int(v) for k, v in re.findall(r"'(\w+)': (\d+)", m.group(1))}


@pytest.fixture
def procs():
    p = Procs()
    yield p
    p.stop_all()


def _unknown_frame(rng: random.Random) -> bytes:
    payload = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
    msgid = 0xABCDE  # not in any dialect
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 1, 1, msgid & 0xFFFF, msgid >> 16)
    return hdr + payload + b"\x12\x34"


def test_malformed_unknown_and_stale_input_is_counted_and_dropped(procs, tmp_path):
    """Garbage, unknown message ids, a frame with a wrong CRC, stale HIL_ACTUATOR_CONTROLS and NaN channels
    arrive before the real answers: the run completes in lockstep and every kind is counted."""
    inst = 41
    port = ids.sim_port(inst)
    log = tmp_path / "sitl.log"
    p = procs.sitl("--instance", str(inst), "--speed", "0", "--duration", "0.3", "--log-dir", str(tmp_path),
                   log_path=log)
    wait_port(port)
    fs = FakeFlightStack(port)
    rng = random.Random(7)
    n = 0
    while True:
        frame = fs.next_frame()
        if frame is None:
            break
        t = frame.time_usec
        good = codec.encode_actuator_frame(SimActuatorFrame(t, (0.0,) * 16), fs.ss)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        stale = codec.encode_actuator_frame(SimActuatorFrame(t + 5000, (0.3,) * 16), fs.ss)
        older = codec.encode_actuator_frame(SimActuatorFrame(max(0, t - 1000), (0.3,) * 16), fs.ss)
        garbage = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
        nan_controls = (math.nan, math.inf, -5.0, 2.0) + (0.0,) * 12 if n % 10 == 0 else None
        prefix = garbage + _unknown_frame(rng) + bytes(bad_crc) + stale + (older if t > 0 else b"")
        fs.answer(t, nan_controls, prefix=prefix)
        n += 1
    fs.close()
    rc = wait_exit(p, 20)
    text = read_log(log)
    assert rc == 0, text[-3000:]
    assert n == 300  # one answer per step, none lost to the noise
    c = _counters(text)
    assert c["stale_actuators"] >= 2 * 299
    assert c["garbage_bytes"] > 0
    assert c["bad_crc"] + c["unknown_id"] + c["garbage_bytes"] > 300
    assert c["bad_controls"] == 4 * 30  # NaN, inf, below 0 and above 1: four bad channels every 10th step


def _wait_text(path, text: str, timeout_s: float) -> float:
    """Wall seconds until `text` appears in the log file (inf if it does not within timeout_s)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if text in read_log(path):
            return time.monotonic() - t0
        time.sleep(0.01)
    return math.inf


def test_stalled_peer_is_noticed_within_two_seconds(procs, tmp_path):
    inst = 42
    port = ids.sim_port(inst)
    log = tmp_path / "sitl.log"
    p = procs.sitl("--instance", str(inst), "--speed", "0", "--log-dir", str(tmp_path), log_path=log)
    wait_port(port)
    fs = FakeFlightStack(port)
    for _ in range(50):
        frame = fs.next_frame()
        fs.answer(frame.time_usec)
    # the peer stays connected but never answers again: the stall timeout is 2 s of wall time
    noticed = _wait_text(log, "flight stack stalled", 10)
    assert 2.0 <= noticed < 3.0, (noticed, read_log(log)[-2000:])
    assert wait_exit(p, 10) == 1
    fs.close()


def test_vanished_peer_ends_the_run_with_a_reason(procs, tmp_path):
    inst = 43
    port = ids.sim_port(inst)
    log = tmp_path / "sitl.log"
    p = procs.sitl("--instance", str(inst), "--speed", "0", "--log-dir", str(tmp_path), log_path=log)
    wait_port(port)
    fs = FakeFlightStack(port)
    for _ in range(50):
        frame = fs.next_frame()
        fs.answer(frame.time_usec)
    fs.close()
    noticed = _wait_text(log, "sim link closed by the flight stack", 10)
    assert noticed < 1.0, read_log(log)[-2000:]
    assert wait_exit(p, 10) == 1


def test_a_probe_before_the_flight_stack_does_not_end_the_run(procs, tmp_path):
    """A client that connects and leaves before the first answer (a port probe) is not the flight stack."""
    inst = 44
    port = ids.sim_port(inst)
    p = procs.sitl("--instance", str(inst), "--speed", "0", "--duration", "0.05", log_path=tmp_path / "l")
    wait_port(port)  # this probe connects and disconnects
    socket.create_connection(("127.0.0.1", port)).close()
    fs = FakeFlightStack(port)
    steps = 0
    while (frame := fs.next_frame()) is not None:
        fs.answer(frame.time_usec)
        steps += 1
    assert wait_exit(p, 10) == 0
    assert steps == 50


def test_port_in_use_is_a_clear_error(procs, tmp_path):
    inst = 45
    port = ids.sim_port(inst)
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen(1)
        log = tmp_path / "sitl.log"
        p = procs.sitl("--instance", str(inst), log_path=log)
        rc = wait_exit(p, 30)
    assert rc == 3
    text = read_log(log)
    assert str(port) in text and "in use" in text
    assert "Traceback" not in text
