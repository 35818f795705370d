"""flightstack.sim_link over a real TCP link: the compiled fast path (a chunk that is exactly one sensor
frame) gives exactly what the general parser and assembler give, for every chunking and every kind of bad
input: the same answers byte for byte, the same counters."""

from __future__ import annotations

import random
import socket
import threading

import numpy as np

from flightstack.params import ParamStore
from flightstack.sim_link import SimEndReason, SimLinkLoop
from flightstack.vehicle import VehicleApp
from protocol import codec, ids
from protocol.links import open_link
from sitl import scenarios, wire
from sitl.params import load_sim_config
from sitl.plant import Plant

INST = 134
STEPS = 150


def _frames(rng: random.Random, data: bytes, older: bytes | None, ss: codec.SeqState) -> list[bytes]:
    """One step's sensor frame (data), with a random kind of noise, cut into chunks."""
    kind = rng.randrange(8)
    if kind == 0 and older is not None:  # the previous step again first (a duplicate)
        chunks = [older, data]
    elif kind == 1:  # garbage before
        chunks = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 30))) + data]
    elif kind == 2:  # a heartbeat and an unknown id after
        chunks = [data + codec.pack_heartbeat(ss, 2, 12, 0, 0, 4, 3)]
    elif kind == 4:  # the start (HIL_SENSOR) of a step that never completes, alone in a chunk, first
        p = codec.FrameParser(keep_raw=True)
        p.feed(data)
        chunks = [codec.encode(ss, "HIL_SENSOR", *_bogus_hil_sensor(p.raw[0])), data]
    elif kind == 3:  # split into its parts
        p = codec.FrameParser(keep_raw=True)
        p.feed(data)
        chunks = list(p.raw)
    else:
        chunks = [data]
    if rng.random() < 0.2:
        joined = b"".join(chunks)
        k = rng.randrange(1, len(joined))
        chunks = [joined[:k], joined[k:]]
    return chunks


def _bogus_hil_sensor(raw: bytes) -> list:
    fields = list(codec.decode(codec.MSG_HIL_SENSOR, codec.FrameParser().feed(raw)[0][4]))
    fields[0] += 500  # another time_usec
    return fields


def _fly(fast: bool):
    # the kernels first, as the flightstack process does before it connects: on a fresh checkout their
    # first compile takes longer than the simulator side below waits
    from flightstack.__main__ import _warm_up

    _warm_up()
    port = ids.sim_port(INST)
    listener = socket.create_server(("127.0.0.1", port), reuse_port=False)
    cfg, state = scenarios.setup("paper-sim1", load_sim_config(None, []))
    plant = Plant(cfg, np.random.default_rng(0))
    plant.reset(state)
    app = VehicleApp(ParamStore(), gcs_urls=[], instance=INST, scenario="paper-sim1")
    link = open_link(f"tcp:127.0.0.1:{port}", connect_timeout_s=5.0)
    # stall timeout: this test's simulator side compiles its own kernels on first use (a fresh checkout)
    loop = SimLinkLoop(link, app, sysid=ids.vehicle_sysid(INST), compid=1, duration_us=STEPS * 1000,
                       stall_timeout_s=60.0)  # fmt: skip
    if not fast:
        loop._fast.sensor_vector = lambda data: None  # the general parser and assembler only
        loop._loop_ticks_ahead = lambda: (0, -1)  # (and not the compiled loop, whose parser is the fast one's)
    result = {}
    th = threading.Thread(target=lambda: result.setdefault("reason", loop.run()), daemon=True)
    th.start()
    conn, _ = listener.accept()
    conn.settimeout(60.0)
    rng = random.Random(9)
    ss = codec.SeqState(ids.vehicle_sysid(INST), 51)
    answers = []
    older = None
    buf = b""
    parser = codec.FrameParser(keep_raw=True)
    try:
        for _ in range(STEPS):
            data = codec.encode_sensor_frame(wire.sensor_frame(plant), ss)
            for c in _frames(rng, data, older, ss):
                conn.sendall(c)
            older = data
            act = None
            while act is None:
                buf = conn.recv(65536)
                assert buf, "flight stack closed the link"
                for fr, raw in zip(parser.feed(buf), parser.raw, strict=True):
                    answers.append(raw)
                    if fr[0] == codec.MSG_HIL_ACTUATOR_CONTROLS:
                        act = codec.actuator_frame_from_payload(fr[4])
            assert act.time_usec == plant.t_us
            wire.step_with_actuators(plant, act)
        th.join(10)
    finally:
        conn.close()
        listener.close()
        link.close()
        app.close()
    assert result.get("reason") is SimEndReason.COMPLETED
    return answers, loop.counters(), loop.fast_frames


def test_fast_path_gives_what_the_general_parser_gives():
    a_answers, a_counters, a_fast = _fly(fast=True)
    b_answers, b_counters, b_fast = _fly(fast=False)
    assert a_fast > 60 and b_fast == 0  # the fast run did take its path
    assert a_counters == b_counters
    assert a_counters["duplicates"] > 5 and a_counters["garbage_bytes"] > 0
    assert a_counters["assembler_incomplete"] > 5
    assert len(a_answers) == len(b_answers) >= 2 * STEPS
    assert a_answers == b_answers


def test_a_time_float64_cannot_hold_is_answered_exactly():
    """time_usec >= 2**53 (a hostile or broken simulator) takes the struct codec: the answer echoes it exactly."""
    from protocol.simlink import SimSensorFrame

    class _Capture:
        def __init__(self) -> None:
            self.sent = b""

        def send(self, data: bytes) -> None:
            self.sent += data

    app = VehicleApp(ParamStore(), gcs_urls=[], instance=INST)
    link = _Capture()
    loop = SimLinkLoop(link, app, sysid=ids.vehicle_sysid(INST), compid=1)
    try:
        for t in (1000, 2000, 2**53 + 1):  # (the first two a step apart: the period check)
            link.sent = b""
            loop._tick(SimSensorFrame(t, quat_ned_frd=(1.0, 0.0, 0.0, 0.0)))
            frames = codec.FrameParser().feed(link.sent)
            assert codec.decode_actuator_frame(frames).time_usec == t
            cs = [f for f in frames if f[0] == codec.codec_for("CONTROLLER_STATUS").msgid]
            assert codec.decode(cs[0][0], cs[0][4])[0] == t
    finally:
        app.close()
