"""Benchmark of the flight-control tick and of the in-process closed loop.

Prints the median time per full control tick (observers, position NTSM, Eq.14 + command filter, attitude
NTSM, allocator, observer updates, admittance, IK, joint PID), at three levels:
    kernel      the compiled control step on its records (control_step)
    controller  Controller.update: Setpoint + Measurement -> ControllerOutput
    scheduler   Scheduler.on_sensor_frame: SimSensorFrame -> SimActuatorFrame (estimator, setpoint
                validation, controller, channel map), with a per-tick trajectory setpoint (Sim 2)
and the closed loop's real-time factor (plant + scheduler exchanging sim-link frames, no sockets) with
where its time goes.

    .venv/bin/python scripts/bench_control.py [--ticks 20000] [--loop-s 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
for _p in (HERE.parent, HERE):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import closed_loop  # noqa: E402
import numpy as np  # noqa: E402

from flightstack.control.controller import control_step  # noqa: E402
from flightstack.control.records import OUT  # noqa: E402
from flightstack.estimator import measurement_from_frame  # noqa: E402
from flightstack.scenarios import get_scenario  # noqa: E402
from protocol import fastcodec  # noqa: E402
from sitl import wire  # noqa: E402


def median_us(fn, n_calls: int, batch: int = 0) -> float:
    """Median time of one call in us, each call timed on its own (robust to other processes' bursts on a
    shared machine), minus the timer's own overhead."""
    pc = time.perf_counter_ns
    for _ in range(200):
        fn()
    n = max(200, n_calls if batch == 0 else n_calls)
    ts = [0] * n
    empty = [0] * n
    for k in range(n):
        t0 = pc()
        fn()
        t1 = pc()
        ts[k] = t1 - t0
        t0 = pc()
        t1 = pc()
        empty[k] = t1 - t0
    return (statistics.median(ts) - statistics.median(empty)) / 1e3


def bench(n_ticks: int, loop_s: float) -> dict:
    res: dict = {}
    # a state in mid-flight of Sim 2 (arm moving, observers converged)
    loop = closed_loop.build("paper-sim2", "NTSM+DOB")
    loop.run(2.0, record=False)
    sched = loop.scheduler
    ctl = sched.controller
    plant = loop.plant
    frame = wire.sample_to_frame(plant.sample(), plant.truth())
    meas = measurement_from_frame(frame)
    sp = sched.setpoint
    g, x, spv = ctl.gains, ctl.state_vector, sp.to_vector()
    out = np.empty(OUT.size)

    res["kernel_us"] = median_us(lambda: control_step(g, x, meas.vec, spv, out), n_ticks)
    res["controller_us"] = median_us(lambda: ctl.update(sp, meas), n_ticks)
    sc = get_scenario("paper-sim2")
    src = sc.setpoint_at_us
    sched.setpoint_vector_source = sc.vector_at_us
    res["scheduler_us"] = median_us(lambda: sched.on_sensor_frame(frame), n_ticks)
    fvec = fastcodec.sensor_vector(frame)
    res["scheduler_vec_us"] = median_us(lambda: sched.on_sensor_vector(fvec), n_ticks)
    sched.setpoint_vector_source = None
    sched.setpoint_source = src
    res["scheduler_obj_us"] = median_us(lambda: sched.on_sensor_frame(frame), n_ticks)
    sched.setpoint_source = None
    res["scheduler_const_sp_us"] = median_us(lambda: sched.on_sensor_frame(frame), n_ticks)
    # pieces of the scheduler tick
    res["estimator_us"] = median_us(lambda: measurement_from_frame(frame), n_ticks)
    res["setpoint_gen_us"] = median_us(lambda: src(1_234_000), n_ticks)
    res["setpoint_check_us"] = median_us(lambda: sched.set_setpoint(sp), n_ticks)

    # closed loop
    loop = closed_loop.build("paper-sim2", "NTSM+DOB")
    t0 = time.perf_counter()
    loop.run(loop_s, record=False)
    wall = time.perf_counter() - t0
    res["closed_loop_rtf"] = loop_s / wall
    res["closed_loop_step_us"] = wall / (loop_s * 1e3) * 1e6
    loop_nt = closed_loop.build("paper-sim2", "NTSM+DOB", with_truth=False)
    t0 = time.perf_counter()
    loop_nt.run(loop_s, record=False)
    wall = time.perf_counter() - t0
    res["closed_loop_no_truth_rtf"] = loop_s / wall
    # where the closed loop's time goes (per step)
    p = loop.plant
    smp, tr = p.sample(), p.truth()
    act = loop.scheduler.on_sensor_frame(frame)
    inputs, _ = wire.actuators_to_inputs(act)
    n = max(1000, n_ticks // 10)  # plant calls are slower: fewer of them

    def fresh(fn):
        def call():
            p._aux_valid = False  # as after a step: the plant's auxiliary outputs are recomputed once
            return fn()

        return call

    res["sensor_frame_us"] = median_us(fresh(lambda: wire.sensor_frame(p)), n)
    res["sensor_frame_vector_us"] = median_us(fresh(lambda: wire.sensor_frame_vector(p, fvec)), n)
    res["plant_sample_us"] = median_us(fresh(p.sample), n)
    res["plant_truth_us"] = median_us(fresh(p.truth), n)
    res["wire_sample_to_frame_us"] = median_us(lambda: wire.sample_to_frame(smp, tr), n)
    # the stepping measurements each start from the same state (n open-loop steps drift the vehicle away)
    st0, t0_us = p.state, p.t_us
    res["plant_step_us"] = median_us(lambda: p.step(inputs), n)
    res["wire_actuators_us"] = median_us(lambda: wire.actuators_to_inputs(wire.round_actuator_frame(act)), n)
    p.reset(st0, t0_us)
    res["step_with_actuators_us"] = median_us(lambda: wire.step_with_actuators(p, act), n)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Median us per control tick and closed-loop real-time factor.")
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--loop-s", type=float, default=5.0, help="simulated seconds of the closed-loop run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    r = bench(args.ticks, args.loop_s)
    if args.json:
        print(json.dumps({k: round(v, 3) for k, v in r.items()}, indent=2))
        return 0
    print("control tick (median us per tick; target <= 10 us for the full tick)")
    print(f"  kernel (compiled tick on flat vectors)        {r['kernel_us']:8.2f}")
    print(f"  controller (Setpoint + Measurement -> output) {r['controller_us']:8.2f}")
    print(f"  scheduler (frame -> actuator frame, Sim 2)    {r['scheduler_us']:8.2f}  (trajectory as a vector)")
    print(f"    same, from the sensor vector (the loop's)   {r['scheduler_vec_us']:8.2f}")
    print(f"    same, trajectory as Setpoint objects        {r['scheduler_obj_us']:8.2f}")
    print(f"    same, constant setpoint                     {r['scheduler_const_sp_us']:8.2f}")
    print(f"    estimator alone                             {r['estimator_us']:8.2f}")
    print(f"    Setpoint object of the trajectory           {r['setpoint_gen_us']:8.2f}")
    print(f"    set_setpoint (to_vector + validation)       {r['setpoint_check_us']:8.2f}")
    print("closed loop (plant RK4 + scheduler over sim-link frames; target >= 40x real time)")
    print(
        f"  real-time factor                              {r['closed_loop_rtf']:8.1f}x"
        f"  ({r['closed_loop_step_us']:.1f} us per step)"
    )
    print(f"  without DISTURBANCE_TRUTH                     {r['closed_loop_no_truth_rtf']:8.1f}x")
    print("  per step (median us):")
    print(f"    {'sensor frame (wire.sensor_frame: sitl side)':44s}{r['sensor_frame_us']:8.2f}")
    print(f"    {'  as its vector (wire.sensor_frame_vector)':44s}{r['sensor_frame_vector_us']:8.2f}   (the loop's)")
    print(
        f"      for reference: plant.sample {r['plant_sample_us']:.2f}, plant.truth {r['plant_truth_us']:.2f}, "
        f"wire.sample_to_frame {r['wire_sample_to_frame_us']:.2f}"
    )
    print(f"    {'scheduler tick (flight-stack side)':44s}{r['scheduler_us']:8.2f}")
    print(f"    {'  from the vector (on_sensor_vector)':44s}{r['scheduler_vec_us']:8.2f}   (the loop's)")
    print(f"    {'actuator frame -> plant inputs':44s}{r['wire_actuators_us']:8.2f}")
    print(f"    {'plant RK4 step':44s}{r['plant_step_us']:8.2f}")
    print(f"    {'both in one (wire.step_with_actuators)':44s}{r['step_with_actuators_us']:8.2f}   (the loop's path)")
    parts = r["sensor_frame_vector_us"] + r["scheduler_vec_us"] + r["step_with_actuators_us"]
    print(f"    {'sum of the parts':44s}{parts:8.2f}   (= {1e6 / parts / 1e3:.1f}x real time if nothing else ran)")
    la = os.getloadavg()
    print(
        f"machine load average during the run: {la[0]:.1f} / {la[1]:.1f} / {la[2]:.1f} on {os.cpu_count()} cores"
        " (a shared machine: the wall-clock real-time factor falls with the load, the medians much less)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
