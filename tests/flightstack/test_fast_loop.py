"""The flight stack's compiled lockstep loop (flightstack.fast_loop) answers what the Python loop answers.

Two sim-link loops on real TCP links, one with the compiled tick and loop and one without (every tick
through the general path), fly the same paper-sim1 closed loop from one plant, then hold (a held
setpoint): each step's frame goes to both and their answers must be the same bytes. The simulator's side
is hostile now and then: sensor frames with a non-finite position, a frame cut in two, a duplicate frame
first, garbage bytes first, an answer awaited past the loop's poll slice; the reference's first candidates
are rejected (a tightened acceleration limit). A new contact-force target
(which no paper reference changes between two service ticks) is handed to Python, which sends
FORCE_TARGET first: tested on its own.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from flightstack.params import ParamStore
from flightstack.sim_link import LOOP_POLL_S, SimEndReason, SimLinkLoop
from flightstack.vehicle import SERVICE_EVERY_TICKS, VehicleApp
from protocol import codec, ids
from protocol import syscalls as sc
from protocol.links import open_link
from sitl import scenarios, wire
from sitl.params import load_sim_config
from sitl.plant import Plant
from tests.flightstack.test_fs_sim_link import _step_frame, _warm_plant
from tests.tcp import PairLink

INST = 138
PORTS = (ids.sim_port(INST), ids.sim_port(INST) + 300)
STEPS = 600
HOLD_AT_US = 400_000  # from here on the setpoint is held (the loop's other kind of setpoint)
MSG_FORCE_TARGET = codec.codec_for("FORCE_TARGET").msgid


class _Run:
    """One flight stack (VehicleApp + SimLinkLoop in a thread) on a TCP link to a socket of the test's."""

    def __init__(self, port: int, compiled: bool) -> None:
        srv = socket.socket()
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", port))
        srv.listen(1)
        params = ParamStore()
        # the reference's |a_y| = 0.25 cos(t/2) m/s^2 is over this limit for its first ~57 ms: those
        # candidates are rejected (each such tick handed back by the loop) and the setpoint in force is held
        assert params.set("POS_SP_AMAX", 0.2499) is None
        self.app = VehicleApp(params, gcs_urls=[], instance=INST, scenario="paper-sim1")
        guidance = self.app._guidance

        def guidance_then_hold(s, sched):  # at HOLD_AT_US (a service tick) the vehicle holds where it is
            if self.app.now_us == HOLD_AT_US:
                self.app.navigator.hold_at_reference(s)
            guidance(s, sched)

        self.app._guidance = guidance_then_hold
        self.link = open_link(f"tcp:127.0.0.1:{port}", connect_timeout_s=10.0)
        self.sock, _ = srv.accept()
        srv.close()
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(60)
        self.loop = SimLinkLoop(self.link, self.app, ids.vehicle_sysid(INST), ids.VEHICLE_COMPID,
                                duration_us=STEPS * 1000, compiled_loop=compiled, stall_timeout_s=60.0)  # fmt: skip
        self.result = None
        self.thread = threading.Thread(target=lambda: setattr(self, "result", self.loop.run()), daemon=True)
        self.thread.start()
        self.parser = codec.FrameParser()
        hb = self._frames()
        assert [f[0] for f in hb] == [codec.MSG_HEARTBEAT]

    def _frames(self) -> list:
        while True:
            got = self.parser.feed(self.sock.recv(65536))
            if got:
                return got

    def answer(self) -> list:
        """The parsed frames of one answer, up to its HIL_ACTUATOR_CONTROLS."""
        frames: list = []
        while not frames or frames[-1][0] != codec.MSG_HIL_ACTUATOR_CONTROLS:
            frames += self._frames()
        return frames

    def close(self) -> None:
        self.thread.join(10)
        self.sock.close()
        self.link.close()
        self.app.close()


def _fly():
    cfg, state = scenarios.setup("paper-sim1", load_sim_config(None, []))
    _warm_plant(cfg, state)
    plant = Plant(cfg, np.random.default_rng(3))
    plant.reset(state)
    runs = [_Run(PORTS[0], True), _Run(PORTS[1], False)]
    ss = codec.SeqState(ids.vehicle_sysid(INST), ids.SIM_COMPID)
    answers: list[list] = [[], []]
    prev = b""
    try:
        for k in range(STEPS):
            data = codec.encode_sensor_frame(_step_frame(plant, k), ss)
            for run in runs:
                if k == 61:  # cut in two
                    run.sock.sendall(data[:100])
                    time.sleep(0.002)
                    run.sock.sendall(data[100:])
                elif k == 90:  # the previous frame again first
                    run.sock.sendall(prev)
                    time.sleep(0.002)
                    run.sock.sendall(data)
                elif k == 122:  # garbage first
                    run.sock.sendall(b"\x01\x02garbage" + data)
                elif k == 201:  # late: past the compiled loop's poll slice
                    time.sleep(2 * LOOP_POLL_S)
                    run.sock.sendall(data)
                else:
                    run.sock.sendall(data)
            prev = data
            got = [run.answer() for run in runs]
            a, b = ([(f[0], f[4]) for f in g] for g in got)
            assert a == b, f"answers differ at step {k} (t = {plant.t_us} us)"
            for ans, g in zip(answers, got, strict=True):
                ans.append(g)
            act = codec.actuator_frame_from_payload(got[0][-1][4])
            assert act.time_usec == plant.t_us
            wire.step_with_actuators(plant, act)
    finally:
        for run in runs:
            run.close()
    return runs, answers


@pytest.fixture(scope="module")
def flown():
    from flightstack.__main__ import _warm_up

    _warm_up()
    return _fly()


def test_the_compiled_loop_answers_what_the_python_loop_answers(flown):
    runs, answers = flown
    a, b = runs
    assert a.result is SimEndReason.COMPLETED and b.result is SimEndReason.COMPLETED

    # every frame the same: ids, payloads, and the sequence numbers
    def frames(run_answers):
        return [[(f[0], f[3], f[4]) for f in s] for s in run_answers]

    assert frames(answers[0]) == frames(answers[1])
    # the loop took most ticks without services; the Python run never did
    assert a.loop.loop_ticks > STEPS // 2 and b.loop.loop_ticks == 0
    assert a.loop.counters() == b.loop.counters()
    assert a.loop.counters()["duplicates"] == 1 and a.loop.counters()["garbage_bytes"] > 0
    sa, sb = a.app.scheduler, b.app.scheduler
    assert (sa.tick_count, sa.rejected_count, sa.bad_measurement_count) == (
        sb.tick_count, sb.rejected_count, sb.bad_measurement_count)  # fmt: skip
    assert sa.bad_measurement_count == 3 and sa.rejected_count > 40
    assert np.array_equal(sa.controller.kernel_args()[1], sb.controller.kernel_args()[1])
    assert np.array_equal(sa.setpoint_vector, sb.setpoint_vector)
    assert sa.setpoint == sb.setpoint
    assert np.array_equal(sa.last_measurement.vec, sb.last_measurement.vec)
    assert np.array_equal(sa.last_output.vec, sb.last_output.vec)
    assert np.array_equal(a.app.controller_status_vector(), b.app.controller_status_vector())
    assert a.app.ticks == b.app.ticks == STEPS and a.app.now_us == b.app.now_us
    # the last 200 steps held a setpoint (no vector source): the loop ran them too
    assert sa.setpoint_vector_source is None and sb.setpoint_vector_source is None
    assert a.loop.loop_ticks > STEPS // 2 + (STEPS - HOLD_AT_US // 1000) // 2
    assert (a.link.bytes_in, a.link.bytes_out) == (b.link.bytes_in, b.link.bytes_out)


def test_a_new_force_target_hands_the_tick_to_python_and_goes_first():
    """The kernel does not conclude a tick whose contact-force target differs from the one last sent: the
    Python tick sends FORCE_TARGET, then the answer, in sequence (as sim_link does for the compiled tick)."""
    from flightstack import fast_loop as fl

    cfg, state = scenarios.setup("paper-sim3", load_sim_config(None, []))
    plant = Plant(cfg, np.random.default_rng(0))
    plant.reset(state)
    app = VehicleApp(ParamStore(), gcs_urls=[], instance=INST, scenario="paper-sim3")
    ours, theirs = socket.socketpair()
    loop = SimLinkLoop(PairLink(ours), app, ids.vehicle_sysid(INST), ids.VEHICLE_COMPID)
    ss = codec.SeqState(1, 1)
    try:
        assert loop._handle(codec.encode_sensor_frame(wire.sensor_frame(plant), ss)) is False  # t = 0, Python
        parser = codec.FrameParser()
        first = parser.feed(theirs.recv(65536))
        assert first[0][0] == MSG_FORCE_TARGET and loop.last_t_us == 0
        wire.step_with_actuators(plant, codec.actuator_frame_from_payload(first[-1][4]))
        assert loop._loop_ticks_ahead() == (0, -1)  # the second tick checks the step period, in Python
        assert loop._handle(codec.encode_sensor_frame(wire.sensor_frame(plant), ss)) is False  # t = 1000 us
        wire.step_with_actuators(plant, codec.actuator_frame_from_payload(parser.feed(theirs.recv(65536))[-1][4]))
        n, kind = loop._loop_ticks_ahead()
        assert (n, kind) == (SERVICE_EVERY_TICKS - 2, app._scenario.kind)  # the scenario's reference
        loop._force_sent = 1.0  # as if another target had been sent: the next tick's 4 N is new
        theirs.sendall(codec.encode_sensor_frame(wire.sensor_frame(plant), ss))
        reason, left, received = loop._run_loop(3, kind)
        assert (reason, left, received) == (fl.TICK_FOR_PYTHON, b"", True)
        got = parser.feed(theirs.recv(65536))
        assert [f[0] for f in got] == [MSG_FORCE_TARGET, codec.codec_for("CONTROLLER_STATUS").msgid,
                                       codec.MSG_HIL_ACTUATOR_CONTROLS]  # fmt: skip
        assert [(f[3] - got[0][3]) % 256 for f in got] == [0, 1, 2]
        assert codec.decode(got[0][0], got[0][4])[-1] == pytest.approx(4.0)
        assert loop.last_t_us == 2000 and loop.ticks == 3 and loop.loop_ticks == 0
        # and the next tick, with nothing new, runs whole in the loop
        wire.step_with_actuators(plant, codec.actuator_frame_from_payload(got[-1][4]))
        theirs.sendall(codec.encode_sensor_frame(wire.sensor_frame(plant), ss))
        theirs.setblocking(True)
        reason, _, _ = loop._run_loop(1, kind)
        assert reason == fl.DONE and loop.loop_ticks == 1 and loop.last_t_us == 3000
        assert [f[0] for f in parser.feed(theirs.recv(65536))][-1] == codec.MSG_HIL_ACTUATOR_CONTROLS
    finally:
        ours.close()
        theirs.close()
        app.close()


def test_the_loop_spins_while_lockstep_runs_fast_and_sleeps_when_the_simulator_paces():
    """The compiled loop's waits spin (protocol.syscalls.recv_or_poll) while simulated time runs faster than
    SPIN_MIN_RATE x wall time, and sleep in poll at once when the simulator paces the steps (--speed 1)."""
    cfg, state = scenarios.setup("paper-sim1", load_sim_config(None, []))
    _warm_plant(cfg, state)
    plant = Plant(cfg, np.random.default_rng(3))
    plant.reset(state)
    run = _Run(PORTS[0], True)
    ss = codec.SeqState(ids.vehicle_sysid(INST), ids.SIM_COMPID)
    spin_ns = run.loop._ws[sc.W_SPIN_NS]
    assert spin_ns == round(1e9 * sc.SPIN_S) > 0

    act = None

    def steps(n: int, period_s: float) -> None:
        nonlocal act
        if period_s == 0.0 and act is not None:
            # as fast as the peer can: the frames encoded beforehand (the plant stepped on the last answer),
            # so that the peer's own Python costs little of each step even on a loaded machine
            frames = []
            for _ in range(n):
                frames.append(codec.encode_sensor_frame(wire.sensor_frame(plant), ss))
                wire.step_with_actuators(plant, act)
            for data in frames:
                run.sock.sendall(data)
                act = codec.actuator_frame_from_payload(run.answer()[-1][4])
        else:
            for _ in range(n):
                t0 = time.perf_counter()
                run.sock.sendall(codec.encode_sensor_frame(wire.sensor_frame(plant), ss))
                act = codec.actuator_frame_from_payload(run.answer()[-1][4])
                wire.step_with_actuators(plant, act)
                while time.perf_counter() - t0 < period_s:
                    time.sleep(0.0002)
        time.sleep(0.02)  # the loop is waiting for the next frame, past its Python bookkeeping

    try:
        steps(20, 0.001)  # the first answer, then as fast as the peer can
        steps(100, 0.0)
        assert run.loop.loop_ticks > 0 and run.loop._ws[sc.W_SPIN_NS] == spin_ns
        steps(60, 0.002)  # paced at half real time
        assert run.loop._ws[sc.W_SPIN_NS] == 0
        steps(100, 0.0)
        assert run.loop._ws[sc.W_SPIN_NS] == spin_ns
    finally:
        run.sock.close()
        run.close()
