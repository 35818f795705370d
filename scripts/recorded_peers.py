"""Stand-in peers that replay a run's sim.tlog, so that one SITL process can be timed alone.

A lockstep step costs the simulator's work, the flight stack's work and the hand-over between them. To see
what each process costs by itself, `scripts/bench_sitl.py` runs it against a stand-in for the other one
that does (almost) nothing but replay what the real peer sent in a recorded run of the same scenario:

    play_flightstack(port, answers)   connects to a `sitl` and answers each sensor frame with the recorded
                                      answer of its time_usec (FORCE_TARGET, CONTROLLER_STATUS,
                                      HIL_ACTUATOR_CONTROLS, byte for byte); the simulator therefore flies
                                      exactly the recorded flight
    play_simulator(port, chunks)      serves a `flightstack` the recorded sensor frames, one per step, each
                                      after the answer to the previous one

The recording is read by `read_steps(path)` from the raw MAVLink 2 packets of the tlog (the simulator's
packets carry component id protocol.ids.SIM_COMPID). Both players run in the calling process, over TCP on
127.0.0.1, and return {"steps", "wall_s"} measured from the first answer to the last.
"""

from __future__ import annotations

import socket
import time

from protocol import ids

HIL_SENSOR_ID = 107
HIL_ACTUATOR_CONTROLS_ID = 93
HEARTBEAT_ID = 0
_STX = 0xFD
_HIL_SENSOR_TAG = HIL_SENSOR_ID.to_bytes(3, "little")


def _frame_len(buf: bytes, i: int) -> int:
    """Length of the MAVLink 2 frame starting at buf[i] (header, payload, CRC, and the signature if flagged)."""
    return 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)


def split_frames(buf: bytes) -> tuple[list[bytes], bytes]:
    """Whole MAVLink 2 frames at the start of buf, and the bytes left over (a partial frame). Bytes before a
    frame's start marker are skipped."""
    frames, i, n = [], 0, len(buf)
    while i < n:
        if buf[i] != _STX:
            j = buf.find(_STX, i + 1)
            if j < 0:
                return frames, b""
            i = j
            continue
        if i + 3 > n:
            break
        ln = _frame_len(buf, i)
        if i + ln > n:
            break
        frames.append(buf[i : i + ln])
        i += ln
    return frames, buf[i:]


def msgid(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16


def time_usec(frame: bytes) -> int:
    """The first uint64 of the payload (time_usec in HIL_SENSOR and HIL_ACTUATOR_CONTROLS), zeros restored
    where MAVLink 2 truncated them."""
    return int.from_bytes(frame[10 : 10 + min(8, frame[1])].ljust(8, b"\0"), "little")


def read_steps(path: str) -> tuple[list[bytes], dict[int, bytes]]:
    """(sensor chunks, answers) of a sim.tlog: the simulator's packets of each step concatenated, in order,
    and each step's answer from the flight stack (its packets up to and including HIL_ACTUATOR_CONTROLS,
    heartbeats left out) by time_usec. ValueError when the file holds no step."""
    with open(path, "rb") as f:
        data = f.read()
    chunks: list[bytearray] = []
    answers: dict[int, bytes] = {}
    pending = bytearray()
    i = 0
    while i + 8 + 12 <= len(data):
        start = i + 8  # after the record's timestamp
        end = start + _frame_len(data, start)
        if data[start] != _STX or end > len(data):
            raise ValueError(f"{path}: not a tlog of MAVLink 2 packets at byte {i}")
        fr = data[start:end]
        i = end
        mid = msgid(fr)
        if fr[6] == ids.SIM_COMPID:
            if mid == HIL_SENSOR_ID:
                chunks.append(bytearray())
            if chunks:
                chunks[-1] += fr
        elif mid != HEARTBEAT_ID:
            pending += fr
            if mid == HIL_ACTUATOR_CONTROLS_ID:
                answers[time_usec(fr)] = bytes(pending)
                pending = bytearray()
    if not chunks or not answers:
        raise ValueError(f"{path}: no lockstep step recorded")
    return [bytes(c) for c in chunks], answers


class _StepClock:
    """Steps and wall time from the first answered step to the last (the start-up is left out)."""

    def __init__(self) -> None:
        self.steps = 0
        self.t0: float | None = None
        self.t_end = 0.0

    def answered(self) -> None:
        self.t_end = time.perf_counter()
        if self.t0 is None:
            self.t0 = self.t_end
        else:
            self.steps += 1

    def result(self) -> dict:
        return {"steps": self.steps, "wall_s": 0.0 if self.t0 is None else self.t_end - self.t0}


def _connect(port: int, timeout_s: float) -> socket.socket:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=1.0)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    s.settimeout(timeout_s)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def play_flightstack(port: int, answers: dict[int, bytes], timeout_s: float = 30.0) -> dict:
    """Answer a simulator on 127.0.0.1:port with the recorded answers until it closes the link. A sensor
    frame of a time with no recorded answer ends the play (the simulator then stalls, by design)."""
    s = _connect(port, timeout_s)
    clock, rest, last = _StepClock(), b"", -1
    try:
        while True:
            data = s.recv(65536)
            if not data:
                break
            if not rest and data[7:10] == _HIL_SENSOR_TAG:  # the usual chunk: one step, HIL_SENSOR first
                times = [time_usec(data)]
            else:
                frames, rest = split_frames(rest + data)
                times = [time_usec(f) for f in frames if msgid(f) == HIL_SENSOR_ID]
            for t in times:
                if t <= last:  # a re-sent t = 0 frame from before the first answer
                    continue
                last = t
                ans = answers.get(t)
                if ans is None:
                    return clock.result()
                s.sendall(ans)
                clock.answered()
    finally:
        s.close()
    return clock.result()


def play_simulator(port: int, chunks: list[bytes], timeout_s: float = 30.0) -> dict:
    """Serve the recorded sensor chunks on 127.0.0.1:port to one flight stack, each after the answer
    (a HIL_ACTUATOR_CONTROLS) to the one before; then close the link."""
    srv = socket.create_server(("127.0.0.1", port))
    srv.settimeout(timeout_s)
    try:
        c, _ = srv.accept()
    finally:
        srv.close()
    c.settimeout(timeout_s)
    c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    clock, rest = _StepClock(), b""
    try:
        for chunk in chunks:
            c.sendall(chunk)
            answered = False
            while not answered:
                data = c.recv(65536)
                if not data:
                    raise ConnectionError("the flight stack closed the link")
                frames, rest = split_frames(rest + data)
                answered = any(msgid(f) == HIL_ACTUATOR_CONTROLS_ID for f in frames)
            clock.answered()
    finally:
        c.close()
    return clock.result()
