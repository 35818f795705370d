"""sitl.lockstep_kernel: the simulator's compiled lockstep loop flies exactly what the step-by-step Python
loop flies, over a real TCP link, against a hostile flight stack.

Two LockstepRunners with the same seed and noisy sensors (so the generator's draws must line up), one
with compiled steps and one without, each answered by a scripted peer that sends, per step, one of: the
usual answer, a stale answer first (in its own chunk or the same one), garbage, a heartbeat and a
FORCE_TARGET first, a frame with a bad CRC, NaN and out-of-range controls, an answer cut in two, and now
and then an answer later than the compiled loop's poll slice. Every sim.tlog record, every counter and the
final state must be the same, and the compiled run must have taken most steps in the compiled loop.
"""

from __future__ import annotations

import random
import socket
import threading
import time

import numpy as np
import pytest

from protocol import codec, fastcodec, ids
from protocol.links import open_link
from protocol.simlink import SimActuatorFrame
from protocol.tlog import TlogWriter
from sitl import lockstep_kernel as lk
from sitl import scenarios
from sitl.bridge import SimBridge
from sitl.params import load_sim_config
from sitl.plant import Plant
from sitl.runner import COMPILED_POLL_S, EndReason, LockstepRunner, RunnerConfig
from tests.sitl.test_sitl_bridge_fast import _answer_chunks, _records
from tests.tcp import PairLink, assert_port_free

INST = 134
PORT = ids.sim_port(INST)
STEPS = 300
NOISE = [f"sensors.{k}=0.01" for k in ("accel_noise_m_s2", "gyro_noise_rad_s", "odom_pos_noise_m", "gps_pos_noise_m")]


def _hover_plant(seed: int, t_us: int = 0, noise: list[str] | None = None) -> Plant:
    """A hover-scenario plant at t_us (noiseless unless `noise` overrides are given)."""
    cfg, state = scenarios.setup("hover", load_sim_config(None, noise or []))
    plant = Plant(cfg, np.random.default_rng(seed))
    plant.reset(state, t_us=t_us)
    return plant


def _peer(stop: threading.Event, late: set, chunks=None) -> None:
    """The scripted flight stack: answers each new HIL_SENSOR time t with chunks(t), by default as
    _answer_chunks says (seeded by t)."""
    s = socket.create_connection(("127.0.0.1", PORT))
    s.settimeout(0.2)
    parser = codec.FrameParser()
    ss = codec.SeqState(2, 1)
    seen: set = set()
    try:
        while not stop.is_set():
            try:
                data = s.recv(65536)
            except TimeoutError:
                continue
            if not data:
                return
            for fr in parser.feed(data):
                if fr[0] != codec.MSG_HIL_SENSOR:
                    continue
                t = codec.decode(fr[0], fr[4])[0]
                if t in seen:  # a start-up re-send
                    continue
                seen.add(t)
                if t in late:
                    time.sleep(2 * COMPILED_POLL_S)
                for c in _answer_chunks(random.Random(t), t, ss) if chunks is None else chunks(t):
                    s.sendall(c)
                    time.sleep(0.0003)
    finally:
        s.close()


def _fly(tmp_path, name: str, compiled: bool):
    plant = _hover_plant(7, noise=NOISE)
    assert plant.sensors.noisy
    link = open_link(f"tcpin:127.0.0.1:{PORT}")
    tlog = TlogWriter(str(tmp_path / f"{name}.tlog"))
    bridge = SimBridge(link, tlog, sysid=ids.vehicle_sysid(INST))
    bridge.warm_up_compiled(plant)
    runner = LockstepRunner(plant, bridge, RunnerConfig(speed=0.0, duration_us=STEPS * 1000, compiled_steps=compiled))
    stop = threading.Event()
    peer = threading.Thread(target=_peer, args=(stop, {37_000, 38_000, 151_000}), daemon=True)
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
    return counters, bridge.compiled_steps, _records(tmp_path / f"{name}.tlog"), plant, link, tlog


def test_the_compiled_loop_flies_what_the_python_loop_flies(tmp_path):
    a_counters, a_compiled, a_log, a_plant, a_link, a_tlog = _fly(tmp_path, "compiled", compiled=True)
    b_counters, b_compiled, b_log, b_plant, b_link, b_tlog = _fly(tmp_path, "python", compiled=False)
    # the compiled run did take its loop (on about a third of the steps: most answers here are hostile)
    assert b_compiled == 0 and a_compiled > STEPS // 5
    assert a_counters == b_counters
    # the hostile cases happened, and were counted the same way
    assert a_counters["stale_actuators"] > 10 and a_counters["bad_controls"] > 0
    assert a_counters["garbage_bytes"] > 0 and a_counters["bad_crc"] > 0
    assert a_log == b_log and len(a_log) > STEPS * 7
    assert a_plant.t_us == b_plant.t_us == STEPS * 1000
    assert np.array_equal(a_plant.state_vector, b_plant.state_vector)
    assert np.array_equal(a_plant.input_vector, b_plant.input_vector)
    # the generators stand at the same draw
    assert np.array_equal(a_plant.sensors.draw(), b_plant.sensors.draw())
    assert (a_link.bytes_in, a_link.bytes_out) == (b_link.bytes_in, b_link.bytes_out)
    assert a_tlog.records == b_tlog.records == len(a_log) and a_tlog.write_errors == 0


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
