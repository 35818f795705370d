"""sitl.bridge over a real TCP link: the compiled fast path (one chunk of whole frames ending with its only
HIL_ACTUATOR_CONTROLS) gives exactly what the general parser gives, for every chunking and every kind of
bad input: the same actuator frames, the same counters, the same sim.tlog records in the same order."""

from __future__ import annotations

import math
import random
import socket
import time

import numpy as np
import pytest

from protocol import codec, fastcodec, ids
from protocol.links import open_link
from protocol.mav import mavutil
from protocol.simlink import SimActuatorFrame
from protocol.tlog import TlogWriter
from sitl import scenarios
from sitl.bridge import SimBridge
from sitl.params import load_sim_config
from sitl.plant import Plant
from tests.tcp import assert_port_free

PORT = ids.sim_port(133)


def _answer_chunks(rng: random.Random, t: int, ss: codec.SeqState) -> list[bytes]:
    """The flight stack's answer to step t, with a random kind of noise, cut into random chunks."""
    controls = tuple(rng.uniform(0.0, 1.0) for _ in range(4)) + (0.1, -0.2) + (0.0,) * 10
    if rng.random() < 0.1:
        controls = (math.nan, math.inf, -3.0, 2.0) + controls[4:]
    v = np.zeros(fastcodec.ANSWER_ENCODER.src_len)
    v[0] = t  # CONTROLLER_STATUS.time_usec
    fastcodec.put_actuator_frame(v, SimActuatorFrame(t, controls, 0, 1))
    kind = rng.randrange(8)
    stale = codec.encode_actuator_frame(SimActuatorFrame(t + 7000, (0.5,) * 16), ss)
    if kind == 0:  # a stale answer in a chunk of its own first
        chunks = [stale, fastcodec.ANSWER_ENCODER.encode(v, ss)]
    elif kind == 1:  # a stale and the good one in one chunk
        chunks = [stale + fastcodec.ANSWER_ENCODER.encode(v, ss)]
    elif kind == 2:  # garbage before
        chunks = [
            bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40))) + fastcodec.ANSWER_ENCODER.encode(v, ss)
        ]
    elif kind == 3:  # a heartbeat and a FORCE_TARGET before
        chunks = [codec.pack_heartbeat(ss, 2, 12, 0, 0, 4, 3) + codec.encode(ss, "FORCE_TARGET", t, 0, 0, 4.0)
                  + fastcodec.ANSWER_ENCODER.encode(v, ss)]  # fmt: skip
    elif kind == 4:  # a frame with a bad CRC before
        bad = bytearray(codec.encode_actuator_frame(SimActuatorFrame(t, (0.9,) * 16), ss))
        bad[-1] ^= 0x55
        chunks = [bytes(bad) + fastcodec.ANSWER_ENCODER.encode(v, ss)]
    else:  # the usual chunk
        chunks = [fastcodec.ANSWER_ENCODER.encode(v, ss)]
    if rng.random() < 0.3:  # and cut somewhere
        data = b"".join(chunks)
        k = rng.randrange(1, len(data))
        chunks = [data[:k], data[k:]]
    return chunks


def _fly(tmp_path, name: str, fast: bool, steps: int = 120):
    """Run `steps` lockstep steps through a SimBridge on a real TCP link, answering from a plain socket."""
    fastcodec.warm_up()  # as the simulator process does before its link opens
    cfg, state = scenarios.setup("hover", load_sim_config(None, []))
    plant = Plant(cfg, np.random.default_rng(0))
    plant.reset(state)
    link = open_link(f"tcpin:127.0.0.1:{PORT}")
    tlog = TlogWriter(str(tmp_path / f"{name}.tlog"))
    bridge = SimBridge(link, tlog, sysid=ids.vehicle_sysid(133))
    if not fast:
        bridge._fast_path = lambda data, t_us: None  # the general parser only
    peer = socket.create_connection(("127.0.0.1", PORT))
    rng = random.Random(42)
    ss = codec.SeqState(2, 1)
    acts = []
    try:
        for _ in range(steps):
            bridge.send_sensor_frame(plant)
            t = plant.t_us
            for c in _answer_chunks(rng, t, ss):
                peer.sendall(c)
                time.sleep(0.0005)  # let each chunk arrive on its own
            act = bridge.wait_actuators(t, 2.0)
            assert act is not None, t
            acts.append(act)
            bridge.step_plant(plant, act)
    finally:
        peer.close()
        link.close()
        tlog.close()
    return (
        acts,
        dict(bridge.counters(), fast=bridge.fast_chunks),
        _records(tmp_path / f"{name}.tlog"),
        plant.state_vector,
    )


def _records(path) -> list[bytes]:
    m = mavutil.mavlink_connection(str(path))
    out = []
    while (msg := m.recv_msg()) is not None:
        out.append(msg.get_msgbuf())
    return out


def test_fast_path_gives_what_the_general_parser_gives(tmp_path):
    a_acts, a_counters, a_log, a_state = _fly(tmp_path, "fast", fast=True)
    b_acts, b_counters, b_log, b_state = _fly(tmp_path, "general", fast=False)
    assert len(a_acts) == len(b_acts) == 120
    for x, y in zip(a_acts, b_acts, strict=True):
        assert x.time_usec == y.time_usec and x.mode == y.mode and x.flags == y.flags
        assert [struct_bits(c) for c in x.controls] == [struct_bits(c) for c in y.controls]
    assert a_counters.pop("fast") > 40 and b_counters.pop("fast") == 0  # the fast run did take its path
    assert a_counters == b_counters
    assert a_counters["stale_actuators"] > 10 and a_counters["bad_controls"] > 0
    assert a_counters["garbage_bytes"] > 0 and a_counters["bad_crc"] > 0
    assert a_log == b_log and len(a_log) > 120 * 7
    assert np.array_equal(a_state, b_state)


def struct_bits(x: float) -> bytes:
    import struct

    return struct.pack("<d", x)


@pytest.fixture(autouse=True)
def _free_port():
    yield
    assert_port_free(PORT)  # both runs closed their listener: nothing left on the port
