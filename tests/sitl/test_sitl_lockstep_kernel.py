"""sitl.lockstep_kernel: the simulator's one step and its compiled driver, over a real TCP link, against a
hostile flight stack, checked against the peer's own script and an in-process reference plant.

A LockstepRunner with noisy sensors (so the generator's draws must line up) is answered by a scripted peer
that sends, per step, one of: the usual answer, a stale answer first (in its own chunk or the same one),
garbage, a heartbeat and a FORCE_TARGET first, a frame with a bad CRC, NaN and out-of-range controls, an
answer cut in two, and now and then an answer later than the compiled driver's poll slice. The unusual
chunks go to the Python side (the general parser), the usual ones through the compiled driver: each step's
sensor frame in sim.tlog must be the reference plant's (same seed, stepped in-process with the controls the
peer meant), every count of bad input must be the script's, and the final state the reference's.
"""

from __future__ import annotations

import math
import random
import socket
import threading
import time

import numpy as np
import pytest
from _sitl_helpers import new_sensor_times

from protocol import codec, fastcodec, ids
from protocol.links import open_link
from protocol.mav import mavutil
from protocol.simlink import SimActuatorFrame
from protocol.tlog import TlogWriter
from sitl import lockstep_kernel as lk
from sitl import scenarios, wire
from sitl.bridge import SimBridge
from sitl.params import load_sim_config
from sitl.plant import Plant
from sitl.runner import COMPILED_POLL_S, EndReason, LockstepRunner, RunnerConfig
from tests.tcp import PairLink, assert_port_free

INST = 134
PORT = ids.sim_port(INST)
STEPS = 300
NOISE = [f"sensors.{k}=0.01" for k in ("accel_noise_m_s2", "gyro_noise_rad_s", "odom_pos_noise_m", "gps_pos_noise_m")]
BAD = (math.nan, math.inf, -3.0, 2.0)  # four bad channels: NaN, inf, below and above the range


def _hover_plant(seed: int, t_us: int = 0, noise: list[str] | None = None) -> Plant:
    """A hover-scenario plant at t_us (noiseless unless `noise` overrides are given)."""
    cfg, state = scenarios.setup("hover", load_sim_config(None, noise or []))
    plant = Plant(cfg, np.random.default_rng(seed))
    plant.reset(state, t_us=t_us)
    return plant


def _answer_chunks(rng: random.Random, t: int, ss: codec.SeqState, script: dict) -> list[bytes]:
    """The flight stack's answer to step t, with a random kind of bad input, cut into random chunks; what it
    means goes into script: the controls of step t, and counts of stale frames, bad CRCs and bad steps."""
    controls = tuple(rng.uniform(0.0, 1.0) for _ in range(4)) + (0.1, -0.2) + (0.0,) * 10
    if rng.random() < 0.1:
        controls = BAD + controls[4:]
        script["bad_steps"] += 1
    script["controls"][t] = controls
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
    script["stale"] += kind in (0, 1)
    script["bad_crc"] += kind == 4
    script["garbage"] += kind == 2
    if rng.random() < 0.3:  # and cut somewhere
        data = b"".join(chunks)
        k = rng.randrange(1, len(data))
        chunks = [data[:k], data[k:]]
    return chunks


def _records(path) -> list:
    m = mavutil.mavlink_connection(str(path))
    out = []
    while (msg := m.recv_msg()) is not None:
        out.append(msg)
    return out


def _peer(stop: threading.Event, late: set, chunks=None, script: dict | None = None) -> None:
    """The scripted flight stack: answers each new HIL_SENSOR time t with chunks(t), by default as
    _answer_chunks says (seeded by t, writing into script)."""
    ss = codec.SeqState(2, 1)
    for s, t in new_sensor_times(PORT, stop):
        if t in late:
            time.sleep(2 * COMPILED_POLL_S)
        for c in _answer_chunks(random.Random(t), t, ss, script) if chunks is None else chunks(t):
            s.sendall(c)
            time.sleep(0.0003)


def _reference(script: dict) -> tuple[Plant, dict]:
    """The plant the run should leave, stepped in-process with the script's controls (sitl.wire, the
    in-process closed loop's path), and the sensor frame of each step (same seed, same draws)."""
    ref = _hover_plant(7, noise=NOISE)
    frames = {}
    for _ in range(STEPS):
        t = ref.t_us
        frames[t] = wire.sensor_frame(ref)
        for period in (ids.HIL_STATE_PERIOD_US, ids.HIL_GPS_PERIOD_US):
            if t % period == 0:
                ref.geodetic()  # the fix's draws, as the simulator takes them
        wire.step_with_actuators(ref, SimActuatorFrame(t, script["controls"][t]))
    return ref, frames


def test_the_one_step_against_a_hostile_peer_flies_what_the_script_means(tmp_path):
    plant = _hover_plant(7, noise=NOISE)
    assert plant.sensors.noisy
    link = open_link(f"tcpin:127.0.0.1:{PORT}")
    tlog = TlogWriter(str(tmp_path / "sim.tlog"))
    bridge = SimBridge(link, tlog, sysid=ids.vehicle_sysid(INST))
    bridge.warm_up_compiled(plant)
    runner = LockstepRunner(plant, bridge, RunnerConfig(speed=0.0, duration_us=STEPS * 1000))
    script = {"controls": {}, "stale": 0, "bad_crc": 0, "garbage": 0, "bad_steps": 0}
    stop = threading.Event()
    peer = threading.Thread(target=_peer, args=(stop, {37_000, 38_000, 151_000}, None, script), daemon=True)
    peer.start()
    try:
        reason = runner.run()
    finally:
        stop.set()
        peer.join(5)
        link.close()
        tlog.close()
    assert reason is EndReason.COMPLETED
    counters = bridge.counters()
    # both sides of the step ran: the compiled driver took the usual chunks, Python the others
    assert STEPS // 5 < bridge.compiled_steps < STEPS
    # every kind of bad input happened and was counted as the script made it
    assert script["stale"] > 10 and script["bad_crc"] > 10 and script["bad_steps"] > 3 and script["garbage"] > 10
    assert counters["stale_actuators"] == script["stale"]
    assert counters["bad_controls"] == len(BAD) * script["bad_steps"]
    assert counters["bad_crc"] >= script["bad_crc"] and counters["garbage_bytes"] > 0
    # the state is the reference's, to the bit
    ref, frames = _reference(script)
    assert plant.t_us == ref.t_us == STEPS * 1000
    assert np.array_equal(plant.state_vector, ref.state_vector)
    assert np.array_equal(plant.input_vector, ref.input_vector)
    assert np.array_equal(plant.sensors.draw(), ref.sensors.draw())  # the generators stand at the same draw
    # sim.tlog: each step's sensor frame once, the reference's; each accepted answer once; every stale one
    recs = _records(tmp_path / "sim.tlog")
    assert tlog.records == len(recs) and tlog.write_errors == 0
    by_step: dict = {}
    for m in recs:
        if m.get_type() in ("HIL_SENSOR", "ODOMETRY", "JOINT_STATE", "CONTACT_WRENCH", "DISTURBANCE_TRUTH"):
            by_step.setdefault(m.time_usec, []).append(m.get_msgbuf())
    assert sorted(by_step) == sorted(frames)
    for t, parts in by_step.items():
        assert codec.decode_sensor_frame(b"".join(parts)) == frames[t].rounded(), t
    answers = [m.time_usec for m in recs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(answers) == STEPS + script["stale"] and set(frames) <= set(answers)
    assert sum(1 for m in recs if m.get_type() == "HIL_GPS") == STEPS // 100


def test_steps_ahead_stop_at_the_end_and_noise_rows_count_the_gps_fixes():
    assert lk.steps_ahead(0, 1000, None) == lk.MAX_STEPS_PER_CALL
    assert lk.steps_ahead(1000, 1000, 5000) == 4
    assert lk.steps_ahead(5000, 1000, 5000) == 0
    assert lk.steps_ahead(4500, 1000, 5000) == 1
    # a sample each step; a fix more with HIL_STATE_QUATERNION (every 20 ms) and with HIL_GPS (100 ms)
    assert lk.noise_rows(1000, 1000, 19) == 19
    assert lk.noise_rows(1000, 1000, 20) == 21  # t = 20 ms
    assert lk.noise_rows(0, 1000, 1) == 3  # t = 0 sends both
    assert lk.noise_rows(0, 1000, 200) == 200 + 10 + 2


def test_draw_block_then_commit_advances_the_generator_as_single_draws():
    cfg, state = scenarios.setup("hover", load_sim_config(None, NOISE))
    a, b = (Plant(cfg, np.random.default_rng(3)).sensors for _ in range(2))
    singles = [a.draw().copy() for _ in range(5)]
    block = b.draw_block(9).copy()
    b.commit_block(5)
    assert np.array_equal(np.array(singles), block[:5])
    assert np.array_equal(a.draw(), b.draw())  # the sixth draw: the block's unused rows were not consumed


@pytest.fixture(autouse=True)
def _free_port():
    yield
    assert_port_free(PORT)


def test_warm_up_with_no_link_compiles_and_does_nothing():
    plant = _hover_plant(0)
    before = plant.state_vector
    SimBridge(None, None, sysid=2).warm_up_compiled(plant)
    assert plant.t_us == 0 and np.array_equal(plant.state_vector, before)
    assert isinstance(SimActuatorFrame(0), SimActuatorFrame) and fastcodec.SENSOR_VECTOR_LEN > 0


def _unsendable_plant() -> Plant:
    """A plant whose frame the encoder refuses: its clock before 0 (time_usec is unsigned). (The sensor
    vector's floats are float32-rounded already, so no plant state is refused.)"""
    return _hover_plant(5, t_us=-1000, noise=NOISE)


def test_a_frame_the_encoder_refuses_is_left_to_python_unsent():
    plant = _unsendable_plant()
    ours, theirs = socket.socketpair()
    try:
        bridge = SimBridge(PairLink(ours), None, sysid=2)
        bridge.warm_up_compiled(plant)
        gen_before = plant.sensors._rng.bit_generator.state
        done, pending, _ = bridge.run_compiled(plant, 5, COMPILED_POLL_S, 1.0)
        assert (done, pending) == (0, False) and plant.t_us == -1000
        assert plant.sensors._rng.bit_generator.state == gen_before  # no draw used
        theirs.setblocking(False)
        with pytest.raises(BlockingIOError):
            theirs.recv(100)  # nothing was sent
    finally:
        ours.close()
        theirs.close()


def test_a_frame_the_encoder_refuses_ends_the_run_as_diverged(caplog):
    plant = _unsendable_plant()
    ours, theirs = socket.socketpair()
    try:
        runner = LockstepRunner(plant, SimBridge(PairLink(ours), None, sysid=2), RunnerConfig(speed=0.0))
        assert runner.run() is EndReason.PLANT_DIVERGED
        assert "cannot be encoded" in caplog.text
    finally:
        ours.close()
        theirs.close()


def _answer_for(t_us: int) -> bytes:
    """The flight stack's usual answer to step t_us (hover-ish controls)."""
    v = np.zeros(fastcodec.ANSWER_ENCODER.src_len)
    v[0] = t_us
    fastcodec.put_actuator_frame(v, SimActuatorFrame(t_us, (0.5,) * 4 + (0.0,) * 12, 0, 1))
    return fastcodec.ANSWER_ENCODER.encode(v, codec.SeqState(2, 1))


def test_a_step_that_leaves_the_state_non_finite_ends_the_compiled_run_there():
    plant = _hover_plant(0, t_us=1000)
    plant.lockstep_kernel_args()[0][0] = float("nan")  # the state itself: position north NaN
    ours, theirs = socket.socketpair()
    try:
        bridge = SimBridge(PairLink(ours), None, sysid=2)
        theirs.sendall(_answer_for(1000))  # already there when the loop looks
        done, pending, _ = bridge.run_compiled(plant, 5, COMPILED_POLL_S, 1.0)
        assert (done, pending) == (1, False) and plant.t_us == 2000
        assert not plant.state_is_finite()
    finally:
        ours.close()
        theirs.close()


def test_a_frame_sent_in_part_is_finished_by_send_rest():
    plant = _hover_plant(0, t_us=1000)
    ours, theirs = socket.socketpair()
    ours.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    try:
        link = PairLink(ours)
        junk = 0
        while True:  # fill the pair's buffers: the loop's send then goes out in part, or not at all
            try:
                junk += ours.send(b"\0" * 1024)
            except BlockingIOError:
                break
        bridge = SimBridge(link, None, sysid=2)
        done, pending, _ = bridge.run_compiled(plant, 5, COMPILED_POLL_S, 1.0)
        assert (done, pending) == (0, True) and bridge._unsent
        got = b""
        while len(got) < junk:
            got += theirs.recv(65536)
        rest = got[junk:]
        unsent = len(bridge._unsent)
        ours.setblocking(True)
        bridge.send_rest()
        theirs.settimeout(5)
        frame = bridge._last_sent[1]
        while len(rest) < len(frame):
            rest += theirs.recv(65536)
        assert rest == frame  # the whole frame, once, in order
        assert link.bytes_out == len(frame) - unsent  # what the loop sent itself (the link counts the rest)
        assert bridge._unsent == b""
        parsed = codec.FrameParser().feed(rest)
        assert parsed[0][0] == codec.MSG_HIL_SENSOR and codec.decode(parsed[0][0], parsed[0][4])[0] == 1000
    finally:
        ours.close()
        theirs.close()


def test_an_interrupted_run_keeps_its_wall_time_in_the_profile():
    """The step profile's wall time covers an interrupted run too (it used to be 0 unless completed)."""
    plant = _hover_plant(0)
    link = open_link(f"tcpin:127.0.0.1:{PORT}")
    runner = LockstepRunner(plant, SimBridge(link, None, sysid=2), RunnerConfig(speed=0.0))
    runner.bridge.warm_up_compiled(plant)
    stop = threading.Event()
    answered = []

    def chunks(t: int) -> list[bytes]:
        answered.append(t)
        if len(answered) == 300:
            runner.stop_requested = True
        return [_answer_for(t)]

    th = threading.Thread(target=_peer, args=(stop, set(), chunks), daemon=True)
    th.start()
    try:
        assert runner.run() is EndReason.INTERRUPTED
    finally:
        stop.set()
        th.join(5)
        link.close()
    prof = runner.profile.as_dict()
    assert prof["steps"] >= 298 and prof["wall_s"] > 0.0
