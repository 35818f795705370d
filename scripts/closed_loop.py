"""In-process closed loop: the sitl plant and the flight-stack scheduler in one process, no sockets.

Each step exchanges exactly what the two processes exchange over the sim link:
    plant -> sitl.wire.sensor_frame (SensorSample + DisturbanceTruth in NED/FRD, float32; the bridge's path)
          -> Scheduler.on_sensor_vector (the flight stack's one step) -> SimActuatorFrame -> float32 controls
          -> sitl.wire.step_with_actuators (omega = c 1100 rad/s, qdd = c 300 rad/s^2) -> plant.step
so a run here and a run through the real processes see the same bits.

    loop = build("paper-sim1", variant="NTSM+DOB")
    log = loop.run(30.0)
    log.t_s, log.pos_w_m, log.ref_pos_w_m, log.dob_hat, log.force_n, ...

Usable as a module by tests and scripts (tests/conftest.py puts scripts/ on sys.path) and as a command:
    .venv/bin/python scripts/closed_loop.py paper-sim1 --variant NTSM --duration 30
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from dataclasses import dataclass

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from flightstack.control.records import OUT, SETPOINT  # noqa: E402
from flightstack.control.types import Setpoint  # noqa: E402
from flightstack.params import ParamStore  # noqa: E402
from flightstack.scenarios import CONTROLLER_VARIANTS, get_scenario  # noqa: E402
from flightstack.scheduler import Scheduler, check_step_period  # noqa: E402
from protocol import frames  # noqa: E402
from protocol.simlink import SENSOR_FRAME  # noqa: E402
from sitl import scenarios as sitl_scenarios  # noqa: E402
from sitl import wire  # noqa: E402
from sitl.params import load_sim_config  # noqa: E402
from sitl.plant import Plant  # noqa: E402
from sitl.state import PlantState  # noqa: E402

# plant set-up used for each flight-stack scenario (sitl's "hover" starts on the ground; the closed-loop
# hover starts in the air at the paper's initial state)
_PLANT_SCENARIO = {
    "hover": "hover",
    "paper-sim1": "paper-sim1",
    "paper-sim2": "paper-sim2",
    "paper-sim3": "paper-sim3",
}


@dataclass
class RunLog:
    """Per-tick records (N = ticks). World NWU, SI units; `out` rows are ControllerOutput vectors (record OUT)."""

    t_s: np.ndarray  # (N,)
    pos_w_m: np.ndarray  # (N, 3) measured position (wire float32)
    ref_pos_w_m: np.ndarray  # (N, 3) position setpoint
    force_n: np.ndarray  # (N,) measured normal force
    force_target_n: np.ndarray  # (N,)
    in_contact: np.ndarray  # (N,) bool
    q_rad: np.ndarray  # (N, 2)
    out: np.ndarray  # (N, NO) controller outputs
    lumped_force_w_n: np.ndarray  # (N, 3) simulator's truth of the design-model force disturbance
    wall_s: float = 0.0

    @property
    def err_w_m(self) -> np.ndarray:
        return self.ref_pos_w_m - self.pos_w_m

    @property
    def dob_hat(self) -> np.ndarray:
        return self.out[:, OUT.slices["dob_hat"]]

    @property
    def rotor_omega(self) -> np.ndarray:
        return self.out[:, OUT.slices["rotor_omega_cmd_rad_s"]]


class ClosedLoop:
    """Plant + scheduler in lockstep; `step()` is one sim-link exchange."""

    def __init__(self, plant: Plant, scheduler: Scheduler, with_truth: bool = True) -> None:
        check_step_period(plant.dt_us)  # (StepPeriodError: the laws run at protocol.ids.SIM_STEP_US)
        self.plant = plant
        self.scheduler = scheduler
        self.with_truth = with_truth

    def step(self):
        """One exchange: sensor frame -> one control tick -> actuator frame -> one plant step."""
        p = self.plant
        frame = wire.sensor_frame(p, self.with_truth)  # = sample_to_frame(p.sample(), p.truth()), same bits
        act = self.scheduler.on_sensor_frame(frame)
        wire.step_with_actuators(p, act)  # = p.step(actuators_to_inputs(round_actuator_frame(act))), same bits
        return frame, act

    def run(self, duration_s: float, record: bool = True) -> RunLog | None:
        """`duration_s` of simulated time, step() after step() on the frame's sensor vector (the sim link's
        own path: sitl.wire.sensor_frame_vector, the same bits as sensor_frame, into
        Scheduler.on_sensor_vector, the same tick as on_sensor_frame)."""
        n = int(round(duration_s * 1e6 / self.plant.dt_us))
        vecs, outs, sps = [], [], []
        sched = self.scheduler
        p, with_truth = self.plant, self.with_truth
        # step() inlined, with the calls bound once (the loop's own overhead is a few us of a ~10 us step)
        frame_vector, on_vec, step_plant = wire.sensor_frame_vector, sched.on_sensor_vector, wire.step_with_actuators
        vec = np.empty(SENSOR_FRAME.size)
        t0 = time.perf_counter()
        if record:
            for _ in range(n):
                frame_vector(p, vec, with_truth)
                step_plant(p, on_vec(vec))
                vecs.append(vec.copy())
                outs.append(sched.last_output)
                sps.append(sched.setpoint_vector)
        else:
            for _ in range(n):
                frame_vector(p, vec, with_truth)
                step_plant(p, on_vec(vec))
        wall = time.perf_counter() - t0
        if not record:
            return None
        return _make_log(vecs, outs, sps, wall)


def _make_log(vecs, outs, sps, wall) -> RunLog:
    n = len(vecs)
    zero = np.zeros(OUT.size)
    out = np.stack([o.vec if o is not None else zero for o in outs]) if n else np.zeros((0, OUT.size))
    fv = np.stack(vecs) if n else np.zeros((0, SENSOR_FRAME.size))
    f = SENSOR_FRAME.slices
    sp = np.stack(sps) if n else np.zeros((0, SETPOINT.size))
    return RunLog(
        t_s=fv[:, SENSOR_FRAME.at.time_usec] * 1e-6,
        pos_w_m=frames.flip_vec3_array(fv[:, f["pos_ned_m"]]),
        ref_pos_w_m=sp[:, SETPOINT.slices["pos_w_m"]],
        force_n=fv[:, SENSOR_FRAME.at.normal_force_n].copy(),
        force_target_n=sp[:, SETPOINT.at.force_target_n],
        in_contact=fv[:, SENSOR_FRAME.at.in_contact].astype(bool),
        q_rad=fv[:, f["q_rad"]].copy(),
        out=out,
        lumped_force_w_n=frames.flip_vec3_array(fv[:, f["lumped_force_ned_n"]]),
        wall_s=wall,
    )


def build(
    scenario: str = "paper-sim1",
    variant: str = "NTSM+DOB",
    params: dict[str, float] | None = None,
    sim_overrides: tuple[str, ...] = (),
    seed: int = 0,
    plant_scenario: str | None = None,
    setpoint: Setpoint | None = None,
    initial_state: PlantState | None = None,
    with_truth: bool = True,
) -> ClosedLoop:
    """A closed loop for a flight-stack scenario (flightstack.scenarios) and controller variant
    ("NTSM": DOB_EN = 0, "NTSM+DOB": all observers). `params`: extra parameter values; `sim_overrides`:
    sitl "section.key=value" strings; `setpoint`: a constant setpoint instead of the scenario's trajectory."""
    fs = get_scenario(scenario)
    store = ParamStore()
    values = dict(fs.params)
    values.update(CONTROLLER_VARIANTS[variant])
    values.update(params or {})
    reason = store.set_many(values)
    if reason:
        raise ValueError(reason)
    cfg = load_sim_config(None, list(sim_overrides))
    cfg2, state = sitl_scenarios.setup(plant_scenario or _PLANT_SCENARIO[scenario], cfg)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    plant = Plant(cfg2, rng)
    plant.reset(initial_state if initial_state is not None else state)
    if setpoint is not None:
        sched = Scheduler(store, setpoint=setpoint)
    else:
        sched = Scheduler(store, setpoint=fs.setpoint_at_us(0), setpoint_vector_source=fs.vector_at_us)
    sched.arm()
    return ClosedLoop(plant, sched, with_truth=with_truth)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default="paper-sim1")
    ap.add_argument("--variant", default="NTSM+DOB", choices=sorted(CONTROLLER_VARIANTS))
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: scenario's)")
    ap.add_argument("--param", action="append", default=[], help="NAME=VALUE flight-stack parameter")
    ap.add_argument("--sim-set", action="append", default=[], help="section.key=value plant override")
    args = ap.parse_args(argv)
    params = {}
    for kv in args.param:
        k, _, v = kv.partition("=")
        params[k] = float(v)
    loop = build(args.scenario, args.variant, params, tuple(args.sim_set))
    dur = args.duration if args.duration is not None else get_scenario(args.scenario).duration_s
    log = loop.run(dur)
    e = log.err_w_m
    summary = {
        "scenario": args.scenario,
        "variant": args.variant,
        "duration_s": dur,
        "wall_s": round(log.wall_s, 3),
        "real_time_factor": round(dur / log.wall_s, 2),
        "final_err_mm": [round(1e3 * v, 3) for v in e[-1]],
        "max_abs_err_mm": [round(1e3 * v, 3) for v in np.max(np.abs(e), axis=0)],
        "final_dob_hat": [round(v, 4) for v in log.dob_hat[-1]],
    }
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
