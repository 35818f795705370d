#!/usr/bin/env python3
"""Median wall time per plant step (us) of the full coupled model, RK4 and semi-implicit Euler.

Runs `Plant.step` (the path the SITL runner uses: Python wrapper + compiled kernel) from the paper-sim3
start with the arm swinging and the tip touching the plane, so every part of the model is exercised
(rotors, drag, arm Newton-Euler and composite solve, contact with friction). Times are taken in blocks of
100 steps, each block from the same start (no controller flies the vehicle, so long open-loop runs would
drift away from the representative state); the median over blocks is reported. Compile time is excluded.

    .venv/bin/python scripts/bench_physics.py [--steps N]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time


def bench(method: str, steps: int, block: int = 100) -> tuple[float, float]:
    from sitl.params import load_sim_config
    from sitl.plant import Plant, PlantInputs
    from sitl.scenarios import hover_rotor_omega, setup

    cfg, s0 = setup("paper-sim3", load_sim_config(None, [f"integrator.method={method}"]))
    plant = Plant(cfg)
    w = hover_rotor_omega(cfg)
    # start 5 mm into the plane so that contact and friction are active from the first step
    start = s0.replace(pos_w_m=(0.0, 1.0, -0.015), vel_w_m_s=(0.0, 0.05, 0.0))
    plant.reset(start)
    inputs = [
        PlantInputs((w + 1.0, w - 1.0, w + 0.5, w - 0.5), (2.0 * math.sin(0.01 * k), -2.0 * math.cos(0.01 * k)))
        for k in range(block)
    ]
    plant.step(inputs[0])  # compile / load the cache
    per_step = []
    n_blocks = max(1, steps // block)
    for _ in range(n_blocks):
        plant.reset(start)  # every block from the same touching state, so the load stays representative
        t0 = time.perf_counter_ns()
        for u in inputs:
            plant.step(u)
        per_step.append((time.perf_counter_ns() - t0) / block / 1000.0)
    return statistics.median(per_step), min(per_step)


def bench_kernel(method: str, steps: int) -> float:
    """us per step of the compiled loop alone (`sitl.integrator.integrate`, inputs held): the Python cost of
    `Plant.step` is the difference to `bench`."""
    from sitl.dynamics import PlantInputs, pack_params
    from sitl.integrator import METHOD_EULER, METHOD_RK4, integrate
    from sitl.params import load_sim_config
    from sitl.scenarios import hover_rotor_omega, setup

    cfg, s0 = setup("paper-sim3", load_sim_config())
    w = hover_rotor_omega(cfg)
    x = s0.replace(pos_w_m=(0.0, 1.0, -0.015), vel_w_m_s=(0.0, 0.05, 0.0)).to_vector()
    u = PlantInputs((w + 1.0, w - 1.0, w + 0.5, w - 0.5), (2.0, -2.0)).to_vector()
    p = pack_params(cfg)
    m = METHOD_RK4 if method == "rk4" else METHOD_EULER
    integrate(0.0, 1e-3, 10, m, x, u, p)
    runs = []
    for _ in range(steps // 100):
        t0 = time.perf_counter_ns()
        integrate(0.0, 1e-3, 100, m, x, u, p)
        runs.append((time.perf_counter_ns() - t0) / 100 / 1000.0)
    return statistics.median(runs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000, help="steps per method (>= 10000)")
    args = ap.parse_args()
    steps = max(10_000, args.steps)
    for method in ("rk4", "euler"):
        med, best = bench(method, steps)
        kern = bench_kernel(method, steps)
        print(
            f"{method:6s} median {med:6.2f} us/step  (best block {best:6.2f} us/step, {steps} steps; "
            f"compiled loop alone {kern:5.2f} us/step)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
