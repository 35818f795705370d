"""The flight stack's sim-link loop (flightstack.sim_link) around the one step, and the 100 Hz services.

A sim-link loop on an in-memory link (so every tick is the Python loop's: the scheduler's call of
flightstack.step.flight_step, which encodes the answer) flies the paper-sim1 closed loop through the unusual
cases: rejected setpoints, non-finite sensor frames (the held command), a contact-force target that changes
(its FORCE_TARGET goes before the answer), disarming and re-arming. A fault of the flight stack (not a bad
frame) ends the run with its reason instead of being taken for a malformed frame.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading

import numpy as np
import pytest

from flightstack.control.records import SETPOINT
from flightstack.params import ParamStore
from flightstack.sim_link import SimEndReason, SimLinkLoop
from flightstack.step import wrap_pi
from flightstack.vehicle import SERVICE_EVERY_TICKS, VehicleApp
from protocol import codec, frames, ids
from protocol.mav import dialect
from protocol.simlink import SimActuatorFrame, SimSensorFrame
from sitl import scenarios, wire
from sitl.params import load_sim_config
from sitl.plant import Plant

INST = 139  # (no sockets: the instance only names the system id)
MSG_FORCE_TARGET = dialect.MAVLINK_MSG_ID_FORCE_TARGET
STEPS = 400


class _QueueLink:
    """A sim link in memory: recv() takes what the test put, send() hands the bytes back."""

    def __init__(self) -> None:
        self.rx: queue.Queue = queue.Queue()
        self.tx: queue.Queue = queue.Queue()

    def recv(self, timeout_s: float) -> bytes:
        try:
            return self.rx.get(timeout=timeout_s)
        except queue.Empty:
            return b""

    def send(self, data: bytes) -> None:
        self.tx.put(data)


def _hostile_source(inner, t_bad: set, t_nan: set, t_force: dict):
    """The scenario's reference, out of range at t_bad, NaN at t_nan, with a new force target from t_force."""
    force = {"f": None}

    def source(t_us: int) -> np.ndarray:
        v = inner(t_us).copy()
        if t_us in t_force:
            force["f"] = t_force[t_us]
        if force["f"] is not None:
            v[SETPOINT.at.force_target_n] = force["f"]
        if t_us in t_bad:
            v[SETPOINT.at.pos_w_m] = 1e9
        if t_us in t_nan:
            v[SETPOINT.at.vel_w_m_s + 1] = math.nan
        return v

    return source


class _Hostile:
    """The paper-sim1 scenario with a hostile reference (_hostile_source)."""

    def __init__(self, scenario) -> None:
        self._sc = scenario
        self.vector_at_us = _hostile_source(
            scenario.vector_at_us, t_bad={7000, 8000, 9000, 50_000}, t_nan={12_000, 13_000},
            t_force={30_000: 3.0, 31_000: 3.5, 200_000: 2.0},
        )  # fmt: skip

    def __getattr__(self, name: str):
        return getattr(self._sc, name)


def _start():
    app = VehicleApp(ParamStore(), gcs_urls=[], instance=INST, scenario="paper-sim1")
    app._scenario = _Hostile(app._scenario)  # started at the first tick
    link = _QueueLink()
    loop = SimLinkLoop(link, app, ids.vehicle_sysid(INST), ids.VEHICLE_COMPID, duration_us=STEPS * 1000,
                       stall_timeout_s=60.0)  # fmt: skip
    # (the test is the simulator, and on a loaded machine may pause longer than a simulator would)
    th = threading.Thread(target=lambda: setattr(loop, "result", loop.run()), daemon=True)
    th.start()
    hb = codec.FrameParser().feed(link.tx.get(timeout=10))
    assert [fr[0] for fr in hb] == [codec.MSG_HEARTBEAT]  # the loop's first words
    return app, link, loop, th


def _warm_plant(cfg, state) -> None:
    """A few steps of a throwaway plant, so that the simulator's kernels are compiled before the loops wait."""
    spare = Plant(cfg, np.random.default_rng(0))
    spare.reset(state)
    for _ in range(3):
        codec.encode_sensor_frame(wire.sensor_frame(spare), codec.SeqState(1, 1))
        wire.step_with_actuators(spare, SimActuatorFrame(spare.t_us))


def _step_frame(plant, k: int) -> SimSensorFrame:
    """The sensor frame of step k, broken at steps 20, 21 and 150 (non-finite position and attitude)."""
    frame = wire.sensor_frame(plant)
    if k in (20, 21, 150):
        frame = dataclasses.replace(frame, pos_ned_m=(math.nan, 0.0, 0.0), quat_ned_frd=(math.inf, 0, 0, 0))
    return frame


def _fly():
    cfg, state = scenarios.setup("paper-sim1", load_sim_config(None, []))
    plant = Plant(cfg, np.random.default_rng(3))
    plant.reset(state)
    _warm_plant(cfg, state)
    runs = [_start()]
    ss = codec.SeqState(ids.vehicle_sysid(INST), ids.SIM_COMPID)
    answers: list[list[bytes]] = [[]]
    parser = codec.FrameParser()
    try:
        for k in range(STEPS):
            data = codec.encode_sensor_frame(_step_frame(plant, k), ss)
            if k == 100:  # disarmed for a while, then armed again
                for app, *_ in runs:
                    app.scheduler.disarm()
            if k == 140:
                for app, *_ in runs:
                    app.scheduler.arm()
            for (_, link, _, _), got in zip(runs, answers, strict=True):
                link.rx.put(data)
                got.append(link.tx.get(timeout=60))
            act = None
            for fr in parser.feed(answers[0][-1]):
                if fr[0] == codec.MSG_HIL_ACTUATOR_CONTROLS:
                    act = codec.actuator_frame_from_payload(fr[4])
            assert act is not None and act.time_usec == plant.t_us
            wire.step_with_actuators(plant, act)
        for _, _, _, th in runs:
            th.join(10)
    finally:
        for app, *_ in runs:
            app.close()
    return runs, answers


@pytest.fixture(scope="module")
def flown():
    from flightstack.__main__ import _warm_up

    _warm_up()  # the kernels compiled (or loaded) first, as the flightstack process does
    return _fly()


def test_the_hostile_run_completes_with_its_cases_counted(flown):
    runs, answers = flown
    ((app, _, loop, _),) = runs
    assert loop.result is SimEndReason.COMPLETED and len(answers[0]) == STEPS
    sched = app.scheduler
    assert sched.tick_count == STEPS and loop.ticks == STEPS
    assert sched.rejected_count >= 4 and sched.bad_measurement_count == 3  # the hostile cases happened
    assert loop.loop_ticks == 0  # (an in-memory link: no compiled loop)
    # the answer sent last is the scheduler's answer vector, which is also the vehicle's CONTROLLER_STATUS
    last = {fr[0]: fr for fr in codec.FrameParser().feed(answers[0][-1])}
    status = codec.decode(
        codec.codec_for("CONTROLLER_STATUS").msgid, last[codec.codec_for("CONTROLLER_STATUS").msgid][4]
    )
    assert status[0] == app.now_us == (STEPS - 1) * 1000
    assert np.allclose(np.array(status[1], np.float32), np.float32(app.controller_status_vector()[1:4]))


def test_a_changed_force_target_goes_before_the_answer(flown):
    _, answers = flown
    kinds = []
    for data in answers[0]:
        ids_ = [fr[0] for fr in codec.FrameParser().feed(data)]
        kinds.append(ids_)
    with_force = [k for k, ids_ in enumerate(kinds) if MSG_FORCE_TARGET in ids_]
    assert {30, 31, 200} <= set(with_force)  # 30 ms, 31 ms, 200 ms: the changes (and t = 0)
    for k in with_force:
        assert kinds[k][0] == MSG_FORCE_TARGET and kinds[k][-1] == codec.MSG_HIL_ACTUATOR_CONTROLS
        seqs = [fr[3] for fr in codec.FrameParser().feed(answers[0][k])]
        assert seqs == [(seqs[0] + i) % 256 for i in range(len(seqs))]  # consecutive, FORCE_TARGET first


def test_the_held_command_of_a_broken_frame_is_the_last_good_one(flown):
    _, answers = flown
    ctl = []
    for data in answers[0]:
        for fr in codec.FrameParser().feed(data):
            if fr[0] == codec.MSG_HIL_ACTUATOR_CONTROLS:
                ctl.append(codec.actuator_frame_from_payload(fr[4]).controls)
    assert ctl[20] == ctl[19] and ctl[21] == ctl[19]  # steps 20, 21: a non-finite frame holds step 19's
    assert ctl[150] == ctl[149]
    assert all(c == 0.0 for c in ctl[120])  # disarmed: zeros


def test_services_run_every_ten_ticks():
    app = VehicleApp(ParamStore(), gcs_urls=[], instance=INST, scenario="hover")
    calls = []
    update = app.commander.update
    app.commander.update = lambda s: (calls.append(app.now_us), update(s))[1]
    try:
        for k in range(25):
            app.on_sensor_frame(SimSensorFrame(k * 1000, quat_ned_frd=(1.0, 0.0, 0.0, 0.0)))
    finally:
        app.close()
    assert SERVICE_EVERY_TICKS == 10
    assert calls == [0, 10_000, 20_000]  # the first tick, then every tenth (100 Hz)
    assert app.scheduler.tick_count == 25  # the laws on every tick


def test_compiled_wrap_pi_is_protocol_frames_wrap_pi():
    rng = np.random.default_rng(0)
    vals = [
        0.0,
        math.pi,
        -math.pi,
        3 * math.pi,
        -3 * math.pi,
        2 * math.pi,
        -2 * math.pi,
        1e-300,
        -1e-300,
        1e6,
        float(np.nextafter(math.pi, 4.0)),
        float(np.nextafter(-math.pi, -4.0)),
        *rng.normal(0.0, 20.0, 2000),
    ]
    assert all(wrap_pi(v) == frames.wrap_pi(v) for v in vals)


def test_a_fault_of_the_flight_stack_ends_the_run_with_its_reason(caplog):
    """A fault in the tick (not a bad frame: here the controller's gain vector replaced by something the
    compiled step cannot take) is logged with its traceback and ends the run: no endless non-finite ticks."""
    app = VehicleApp(ParamStore(), gcs_urls=[], instance=INST, scenario="hover")
    link = _QueueLink()
    loop = SimLinkLoop(link, app, ids.vehicle_sysid(INST), ids.VEHICLE_COMPID, stall_timeout_s=5.0)
    ss = codec.SeqState(ids.vehicle_sysid(INST), ids.SIM_COMPID)
    for k in range(3):
        link.rx.put(codec.encode_sensor_frame(SimSensorFrame(k * 1000, quat_ned_frd=(1.0, 0.0, 0.0, 0.0)), ss))
    app.scheduler.controller.gains = object()
    try:
        with caplog.at_level("ERROR", logger="flightstack.sim_link"):
            assert loop.run() is SimEndReason.FAULT
    finally:
        app.close()
    assert any("flight stack fault" in r.getMessage() and r.exc_info for r in caplog.records)
    assert loop.ticks == 0 and app.scheduler.bad_measurement_count == 0
    assert [fr[0] for fr in codec.FrameParser().feed(link.tx.get_nowait())] == [codec.MSG_HEARTBEAT]
    assert link.tx.empty()  # no answer went out of the faulty tick
