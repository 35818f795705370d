"""The runs of a campaign (`ground campaign`): one scenario in the in-process closed loop, or one mission
through the real processes. A script, because only scripts and tests may import both `sitl` and
`flightstack` (design.md section 4); `ground.campaign` loads it by name (ground/campaign/worker.py) and
knows nothing of either package.

Each run writes a real `sim.tlog` (the sim-link messages of every step: what the simulator and the flight
stack send each other, packed by protocol.codec) and its metrics are `ground log analyze`'s on that file
(ground.logs.analyze): one implementation of every metric, and the log a run keeps is the one its metrics
came from.

    run(inputs: RunInputs dict, log_dir: str) -> {"metrics": {...}, "end": "completed" | reason}

inputs (all plain values, so a results row replays a run):
    kind "scenario" | "mission"; scenario (flightstack scenario name) or mission (file); variant;
    duration_s (simulated s); seed (int); sensors ("ideal"); sim {"section.key": value, ...};
    param {"NAME": value, ...}; force_target_n (for the analysis, N) or None; instance (mission runs).
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
HERE = ROOT / "scripts"
for _p in (ROOT, HERE):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

SENSOR_PROFILES = ("ideal",)  # the simulator's sensor profiles (design.md 9: lab/outdoor do not exist yet)
_WARM = False


def sim_overrides(sim: dict) -> list[str]:
    """`section.key=value` strings (sitl.params.parse_override) of the varied simulator values. A key with an
    index, `section.key[i]`, sets one element of a vector over the default configuration's vector."""
    from sitl.params import load_sim_config, to_dict

    base = None
    vectors: dict[str, list] = {}
    out = []
    for key, value in sim.items():
        if key.endswith("]") and "[" in key:
            name, idx = key[:-1].split("[")
            if base is None:
                base = to_dict(load_sim_config(None, []))
            sec, k = name.split(".")
            vec = vectors.setdefault(name, list(base[sec][k]))
            vec[int(idx)] = value
        else:
            out.append(f"{key}={_toml_value(value)}")
    out.extend(f"{name}=[{', '.join(_toml_value(v) for v in vec)}]" for name, vec in vectors.items())
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return str(v)


def check(inputs: dict) -> str | None:
    """Why these inputs cannot run (an unknown or out-of-range simulator key or parameter), or None. Cheap:
    builds the configuration and the parameter store only."""
    from flightstack.params import ParamStore
    from flightstack.scenarios import CONTROLLER_VARIANTS, get_scenario
    from sitl.params import ConfigError, load_sim_config

    if inputs.get("sensors", "ideal") not in SENSOR_PROFILES:
        return f"sensor profile {inputs['sensors']!r} does not exist (known: {', '.join(SENSOR_PROFILES)})"
    try:
        load_sim_config(None, sim_overrides(inputs.get("sim", {})))
    except (ConfigError, ValueError) as exc:
        return str(exc)
    store = ParamStore()
    values = {}
    if inputs.get("kind") == "scenario":
        try:
            values.update(get_scenario(inputs["scenario"]).params)
        except (KeyError, ValueError) as exc:
            return f"unknown scenario {inputs['scenario']!r}: {exc}"
        if inputs.get("variant", "NTSM+DOB") not in CONTROLLER_VARIANTS:
            return f"unknown variant {inputs['variant']!r} (known: {', '.join(sorted(CONTROLLER_VARIANTS))})"
        values.update(CONTROLLER_VARIANTS[inputs.get("variant", "NTSM+DOB")])
    values.update(inputs.get("param", {}))
    return store.set_many(values) or None


def known_sim_keys() -> dict[str, object]:
    """Every simulator configuration key (`section.key`) with its default value."""
    from sitl.params import load_sim_config, to_dict

    return {f"{s}.{k}": v for s, kv in to_dict(load_sim_config(None, [])).items() for k, v in kv.items()}


def known_params() -> dict[str, float]:
    """Every flight-stack parameter with its default."""
    from flightstack.params import all_param_defs

    return {p.name: p.default for p in all_param_defs()}


def warm_up() -> None:
    """Compile (or load from numba's cache) the plant's and the controller's kernels once in this process:
    one short closed-loop run."""
    global _WARM
    if _WARM:
        return
    import closed_loop

    closed_loop.build("paper-sim3").run(0.01, record=False)
    _WARM = True


def run(inputs: dict, log_dir: str) -> dict:
    """One run; writes `log_dir/sim.tlog` and returns its metrics (flattened `log analyze` output)."""
    os.makedirs(log_dir, exist_ok=True)
    if inputs["kind"] == "mission":
        end = _run_mission(inputs, log_dir)
    else:
        end = _run_scenario(inputs, log_dir)
    from ground.logs.analyze import AnalysisConfig, analyze_file

    tlog = os.path.join(log_dir, "sim.tlog")
    if not os.path.exists(tlog):
        return {"metrics": {}, "end": end}
    ft = inputs.get("force_target_n")
    cfg = AnalysisConfig(force_target_n=None if ft is None else float(ft))
    res = analyze_file(tlog, cfg, keep_series=False).to_dict()
    return {"metrics": res, "end": end}


def _run_scenario(inputs: dict, log_dir: str) -> str:
    """The closed loop of scripts/closed_loop.py, each step's sim-link messages packed into sim.tlog."""
    import closed_loop

    from flightstack.status import N_STATUS, YAW_INDEX, status_into
    from protocol import codec, frames, ids
    from protocol.tlog import TlogWriter
    from sitl import wire

    warm_up()
    loop = closed_loop.build(
        inputs["scenario"],
        inputs.get("variant", "NTSM+DOB"),
        dict(inputs.get("param", {})),
        tuple(sim_overrides(inputs.get("sim", {}))),
        seed=int(inputs["seed"]),
    )
    n = int(round(float(inputs["duration_s"]) * 1e6 / loop.plant.dt_us))
    p, sched = loop.plant, loop.scheduler
    sysid = ids.vehicle_sysid(0)
    ss_sim, ss_fs = codec.SeqState(sysid, ids.SIM_COMPID), codec.SeqState(sysid, ids.VEHICLE_COMPID)
    cs = np.zeros(N_STATUS)
    no_out = np.zeros(1)
    sensor_frame, on_frame, step_plant = wire.sensor_frame, sched.on_sensor_frame, wire.step_with_actuators
    enc_sensor, enc_act, pack_cs = codec.encode_sensor_frame, codec.encode_actuator_frame, codec.pack_controller_status
    tlog = TlogWriter(os.path.join(log_dir, "sim.tlog"))
    buf: list[bytes] = []
    end = "completed"
    try:
        for _ in range(n):
            frame = sensor_frame(p, True)
            act = on_frame(frame)
            out = sched.last_output
            if out is None:
                status_into(frame.time_usec, sched.setpoint_vector, no_out, False, 0, cs)
            else:
                status_into(frame.time_usec, sched.setpoint_vector, out.vec, True, out.dob_enabled_mask, cs)
                cs[YAW_INDEX] = frames.wrap_pi(cs[YAW_INDEX])
            v = cs.tolist()
            data = enc_sensor(frame, ss_sim)
            i = 0
            while i < len(data):  # one tlog record per message, as the simulator's bridge writes them
                ln = data[i + 1] + 12  # unsigned MAVLink 2: header 10 + payload + crc 2
                buf.append(data[i : i + ln])
                i += ln
            buf.append(pack_cs(ss_fs, int(v[0]), v[1:4], v[4:7], v[7:10], v[10:16], v[16:19], v[19:22], v[22:26],
                               int(v[26]), int(v[27])))  # fmt: skip
            buf.append(enc_act(act, ss_fs))
            if len(buf) >= 3000:
                tlog.write_many(buf)
                buf.clear()
            step_plant(p, act)
            if not np.isfinite(frame.pos_ned_m[2]) or abs(frame.pos_ned_m[2]) > 1e4:
                end = "diverged"
                break
    finally:
        if buf:
            tlog.write_many(buf)
        tlog.close()
    return end


def _run_mission(inputs: dict, log_dir: str) -> str:
    """The real processes (scripts/launch_sitl.py, as start_sitl.sh runs it) at --speed 0 on the run's instance
    (ports 4560+N, 14540+N: runs on different instances never collide)."""
    args = [sys.executable, str(HERE / "launch_sitl.py"), "--instance", str(int(inputs.get("instance", 0))),
            "--speed", "0", "--seed", str(int(inputs["seed"])), "--log-dir", log_dir, "--headless",
            "--duration", repr(float(inputs["duration_s"]))]  # fmt: skip
    if inputs.get("scenario_process"):
        args += ["--scenario", inputs["scenario_process"]]
    else:
        args += ["--mission", inputs["mission"]]
    for kv in sim_overrides(inputs.get("sim", {})):
        args += ["--sim-set", kv]
    for k, v in inputs.get("param", {}).items():
        args += ["--param", f"{k}={_toml_value(v)}"]
    timeout = 120.0 + 10.0 * float(inputs["duration_s"])
    try:
        r = subprocess.run(args, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return "timeout"
    with open(os.path.join(log_dir, "launch.log"), "w") as fh:
        fh.write(r.stdout + r.stderr)
    return "completed" if r.returncode == 0 else f"exit {r.returncode}"
