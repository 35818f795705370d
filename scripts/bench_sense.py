#!/usr/bin/env python3
"""Median cost (us) of the simulator's per-step sensor path, the part of a lockstep step that is not physics.

From a representative paper-sim3 state (the in-process closed loop flown for 1.5 s: in contact, arm moving),
each step of a block of 100 steps (every block from the same start, inputs held) times, per call:

    sample        plant.sample()                 SensorSample (kernel aux + sensors + noise)
    truth         plant.truth()                  DisturbanceTruth
    sensor_frame  wire.sensor_frame(plant)       SimSensorFrame as the bridge builds it (sample + truth + wire)
    encode        codec.encode_sensor_frame      the five MAVLink messages of one step
    geodetic      wire.geodetic(plant)           lat/lon/alt for HIL_STATE_QUATERNION / HIL_GPS (50 / 10 Hz)
    step          plant.step(inputs)             RK4 physics

and `sitl_side`: sensor_frame + encode + step (+ geodetic at its rates) per step, as CPU time
(time.process_time) per block of 100 steps. The machine may be shared: medians over many calls/blocks.

and with `--profiles`, the compiled step's sensing as the simulator runs it (sitl.lockstep_kernel `sense` +
`encode`: the exact frame, GROUND_TRUTH, and a sensor profile's models) per sensor profile, interleaved, as
wall time per step over blocks of 100 steps (the plant stepped between, outside the timing):

    .venv/bin/python scripts/bench_sense.py [--blocks 200] [--noise]
    .venv/bin/python scripts/bench_sense.py --profiles [ideal,lab,outdoor] [--blocks 200]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "scripts")]

NOISE = (
    "sensors.accel_noise_m_s2=0.1", "sensors.gyro_noise_rad_s=0.002", "sensors.mag_noise_gauss=0.003",
    "sensors.odom_pos_noise_m=0.001", "sensors.odom_vel_noise_m_s=0.002", "sensors.odom_att_noise_rad=0.001",
    "sensors.odom_omega_noise_rad_s=0.002", "sensors.encoder_noise_rad=0.001",
    "sensors.encoder_rate_noise_rad_s=0.003", "sensors.joint_torque_noise_nm=0.01", "sensors.force_noise_n=0.05",
    "sensors.baro_noise_m=0.1", "sensors.gps_pos_noise_m=0.3", "sensors.gps_vel_noise_m_s=0.05",
)  # fmt: skip


def bench(blocks: int, noise: bool, block: int = 100) -> dict[str, float]:
    import closed_loop

    from protocol import codec, ids
    from sitl import wire

    loop = closed_loop.build("paper-sim3", sim_overrides=NOISE if noise else (), seed=1)
    for _ in range(1500):
        _, act = loop.step()
    plant = loop.plant
    start = plant.state
    t_start = plant.t_us
    inputs, _ = wire.actuators_to_inputs(wire.round_actuator_frame(act))
    ss = codec.SeqState(1, 1)
    pc = time.perf_counter_ns
    per = {k: [] for k in ("sample", "truth", "sensor_frame", "encode", "geodetic", "step")}
    sitl_side = []

    def restart() -> None:
        plant.reset(start, t_start)
        plant.set_inputs(inputs)

    for _ in range(blocks):
        # per call, each function on a fresh step (so the kernel's auxiliary outputs are stale as in the loop)
        restart()
        for _ in range(block):
            plant.step()
            t0 = pc()
            plant.sample()
            t1 = pc()
            plant.truth()
            t2 = pc()
            per["sample"].append(t1 - t0)
            per["truth"].append(t2 - t1)
        restart()
        for _ in range(block):
            t0 = pc()
            plant.step()
            t1 = pc()
            frame = wire.sensor_frame(plant)
            t2 = pc()
            codec.encode_sensor_frame(frame, ss)
            t3 = pc()
            wire.geodetic(plant)
            t4 = pc()
            per["step"].append(t1 - t0)
            per["sensor_frame"].append(t2 - t1)
            per["encode"].append(t3 - t2)
            per["geodetic"].append(t4 - t3)
        # the simulator's side of a lockstep step, no I/O, as CPU time per block
        restart()
        c0 = time.process_time()
        for _ in range(block):
            frame = wire.sensor_frame(plant)
            codec.encode_sensor_frame(frame, ss)
            t_us = plant.t_us
            if t_us % ids.HIL_STATE_PERIOD_US == 0:
                wire.geodetic(plant)
            if t_us % ids.HIL_GPS_PERIOD_US == 0:
                wire.geodetic(plant)
            plant.step()
        sitl_side.append((time.process_time() - c0) / block)
    res = {k: statistics.median(v) / 1000.0 for k, v in per.items()}
    res["sitl_side"] = statistics.median(sitl_side) * 1e6
    return res


def bench_profiles(names: list[str], blocks: int, block: int = 100) -> dict[str, float]:
    """Median wall us per step of lockstep_kernel.sense + encode for each profile (interleaved blocks)."""
    import numpy as np

    from sitl import lockstep_kernel as lk
    from sitl import scenarios
    from sitl.bridge import SimBridge
    from sitl.params import load_sim_config
    from sitl.plant import Plant
    from sitl.sensor_step import SensorProfile

    cfg, state = scenarios.setup("hover", load_sim_config(None, []))
    plant = Plant(cfg, np.random.default_rng(1))
    plant.reset(state)
    bridges = {}
    for name in names:
        b = SimBridge(None, None, sysid=1)
        b.use_profile(SensorProfile(name), plant)
        bridges[name] = b
    next(iter(bridges.values())).warm_up_compiled(plant)
    x, _, u, p, xdot, aux, _, sp, noisy = plant.lockstep_kernel_args()
    z = np.zeros((3 * block, lk.N_NOISE))
    per: dict[str, list] = {n: [] for n in names}
    pc = time.perf_counter
    for _ in range(blocks):
        for name, b in bridges.items():
            zp = b._profile_rows(block)
            t_sum = 0.0
            for i in range(block):
                t_us = plant.t_us + i * plant.dt_us
                t0 = pc()
                _, flags = lk.sense(t_us, x, u, p, xdot, aux, z, 0, sp, noisy, b._vec, b._hil_state, b._hil_gps,
                                    b._mode, b._pc, b._ms, zp, i)  # fmt: skip
                lk.encode(t_us, b._mode, flags, b._vec, b._hil_state, b._hil_gps, b._tabs, b._consts, 0, 1, 1, b._tx)
                t_sum += pc() - t0
            b._profile_commit(block)
            per[name].append(1e6 * t_sum / block)
        for _ in range(block):
            plant.step()
    return {n: statistics.median(v) for n, v in per.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=200, help="blocks of 100 steps")
    ap.add_argument("--noise", action="store_true", help="all sensor noise deviations non-zero")
    ap.add_argument(
        "--profiles",
        nargs="?",
        const="ideal,lab,outdoor",
        default=None,
        metavar="NAMES",
        help="time the compiled step's sense + encode per sensor profile (comma-separated)",
    )
    args = ap.parse_args()
    if args.profiles:
        res = bench_profiles(args.profiles.split(","), max(5, args.blocks))
        print("hover, compiled sense + encode per step (lockstep_kernel), median us per step over blocks of 100:")
        base = next(iter(res.values()))
        for k, v in res.items():
            print(f"  {k:10s} {v:7.2f} us   ({v / base:.2f} x the first)")
        return 0
    res = bench(max(5, args.blocks), args.noise)
    print(f"paper-sim3, {'all sensor noise on' if args.noise else 'noiseless'}, median us per call:")
    for k, v in res.items():
        print(f"  {k:13s} {v:7.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
