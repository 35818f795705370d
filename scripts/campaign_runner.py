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
_DEFAULTS: dict | None = None  # the default simulator configuration as a dict (vector elements start from it)
_Z_INDEX = 0  # index of pos_ned_m[2] in the sensor vector (set on first use)


def sim_overrides(sim: dict) -> list[str]:
    """`section.key=value` strings (sitl.params.parse_override) of the varied simulator values. A key with an
    index, `section.key[i]`, sets one element of a vector over the default configuration's vector."""
    global _DEFAULTS
    from sitl.params import load_sim_config, to_dict

    base = _DEFAULTS
    vectors: dict[str, list] = {}
    out = []
    for key, value in sim.items():
        if key.endswith("]") and "[" in key:
            name, idx = key[:-1].split("[")
            if base is None:
                base = _DEFAULTS = to_dict(load_sim_config(None, []))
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
    """Compile (or load from numba's cache) the kernels a run uses, once in this process: one 10-step run
    through the same path as every run (simulate, then the analysis of its records)."""
    global _WARM
    if _WARM:
        return
    _WARM = True
    from ground.logs.analyze import analyze

    rec = simulate({"kind": "scenario", "scenario": "paper-sim3", "duration_s": 0.01, "seed": 0})
    analyze(rec.tlog_data("warm-up"), keep_series=False)


def run(inputs: dict, log_dir: str, keep_log=None) -> dict:
    """One run; returns {"metrics": `log analyze` output (dict), "end": reason, "log": sim.tlog or ""}.

    keep_log(metrics, end) -> bool decides, once the metrics are known, whether the run's sim.tlog is
    written into log_dir (default: always). Mission runs always write theirs (the processes do)."""
    from ground.logs.analyze import AnalysisConfig, analyze, analyze_file

    ft = inputs.get("force_target_n")
    cfg = AnalysisConfig(force_target_n=None if ft is None else float(ft))
    tlog = os.path.join(log_dir, "sim.tlog")
    if inputs["kind"] == "mission":
        os.makedirs(log_dir, exist_ok=True)
        end = _run_mission(inputs, log_dir)
        if not os.path.exists(tlog):
            return {"metrics": {}, "end": end, "log": ""}
        return {"metrics": analyze_file(tlog, cfg, keep_series=False).to_dict(), "end": end, "log": tlog}
    rec = simulate(inputs)
    metrics = analyze(rec.tlog_data(tlog), cfg, keep_series=False).to_dict()
    if keep_log is None or keep_log(metrics, rec.end):
        os.makedirs(log_dir, exist_ok=True)
        rec.write_tlog(tlog)
        with open(os.path.join(log_dir, "run.json"), "w") as fh:
            json.dump({"inputs": inputs, "end": rec.end}, fh, indent=1)
        return {"metrics": metrics, "end": rec.end, "log": tlog}
    return {"metrics": metrics, "end": rec.end, "log": ""}


class Records:
    """What crossed the sim link in each step of an in-process run: the simulator's sensor frames, the flight
    stack's CONTROLLER_STATUS values (flightstack.status layout) and actuator frames, with the wall time."""

    def __init__(self, n: int) -> None:
        from flightstack.status import N_STATUS
        from protocol.fastcodec import SENSOR_VECTOR_LEN
        from protocol.simlink import N_CONTROLS

        self.n = 0  # steps recorded
        self.sensor = np.zeros((n, SENSOR_VECTOR_LEN))  # protocol.fastcodec sensor vectors (wire frames)
        self.status = np.zeros((n, N_STATUS))  # flightstack.status CONTROLLER_STATUS values
        self.controls = np.zeros((n, N_CONTROLS))  # HIL_ACTUATOR_CONTROLS.controls (float32 values)
        self.act_time_us = np.zeros(n, dtype=np.uint64)
        self.act_mode_flags = np.zeros((n, 2), dtype=np.int64)
        self.wall_us = np.zeros(n, dtype=np.uint64)
        self.end = "completed"

    def tlog_data(self, path: str):
        """The records as ground.logs.reader.TlogData: the columns the reader decodes from the sim.tlog that
        write_tlog writes (message layouts from the reader's schemas, i.e. pymavlink's classes; the
        frame-to-message map from protocol.codec.SENSOR_FRAME_FIELDS / SENSOR_FRAME_CONSTANTS, the tables
        the sim link's own encoder is generated from). tests/campaign checks both give the same analysis."""
        from ground.logs.reader import SCHEMA_BY_NAME, MessageColumns, ReadStats, TlogData
        from protocol import codec, ids
        from protocol.fastcodec import SENSOR_VECTOR_SLICES

        n = self.n
        sysid = ids.vehicle_sysid(0)
        cols: dict[str, dict] = {m: {} for m in codec.SENSOR_FRAME_MESSAGES}
        sv = self.sensor[:n]
        t_us = sv[:, SENSOR_VECTOR_SLICES["time_usec"][0]].astype(np.uint64)
        for name, (msg, fields) in codec.SENSOR_FRAME_FIELDS.items():
            if name == "time_usec":
                continue
            o, w = SENSOR_VECTOR_SLICES[name]
            v = sv[:, o : o + w] if w else sv[:, o]
            if isinstance(fields, str):
                cols[msg][fields] = v
            else:
                for j, fld in enumerate(fields):
                    cols[msg][fld] = v[:, j]
        for (msg, fld), k in codec.SENSOR_FRAME_CONSTANTS.items():
            cols[msg][fld] = np.broadcast_to(np.asarray(k, dtype=np.float64), (n, *np.shape(k)))
        for msg in codec.SENSOR_FRAME_MESSAGES:
            cols[msg]["time_usec"] = t_us
        # CONTROLLER_STATUS: the status vector is the message's fields in XML order, arrays flattened
        st = self.status[:n]
        cs, i = {}, 0
        schema = SCHEMA_BY_NAME["CONTROLLER_STATUS"]
        for fld in schema.fieldnames:
            shape = schema.dtype[fld].shape
            w = shape[0] if shape else 1
            cs[fld] = st[:, i : i + w] if shape else st[:, i]
            i += w
        cs["time_usec"] = t_us
        cols["CONTROLLER_STATUS"] = cs
        cols["HIL_ACTUATOR_CONTROLS"] = {
            "time_usec": self.act_time_us[:n],
            "controls": self.controls[:n],
            "mode": self.act_mode_flags[:n, 0],
            "flags": self.act_mode_flags[:n, 1],
        }
        messages = {}
        stats = ReadStats()
        wall = self.wall_us[:n].copy()
        for msg, fields in cols.items():
            schema = SCHEMA_BY_NAME[msg]
            typed = {k: np.ascontiguousarray(v, dtype=schema.dtype[k].base) for k, v in fields.items()}
            compid = ids.SIM_COMPID if msg in codec.SENSOR_FRAME_MESSAGES else ids.VEHICLE_COMPID
            messages[msg] = MessageColumns(schema, typed, wall, np.full(n, sysid, np.uint8),
                                           np.full(n, compid, np.uint8))  # fmt: skip
            stats.counts[msg] = n
        stats.records = stats.decoded = n * len(messages)
        return TlogData(path, stats, messages)

    def write_tlog(self, path: str) -> None:
        """The records as a real sim.tlog: the bytes the simulator and the flight stack send each other
        (protocol.codec), one record per message, stamped with each step's wall time."""
        import struct

        from protocol import codec, ids
        from protocol.fastcodec import sensor_frame_from_vector
        from protocol.simlink import SimActuatorFrame

        sysid = ids.vehicle_sysid(0)
        ss_sim, ss_fs = codec.SeqState(sysid, ids.SIM_COMPID), codec.SeqState(sysid, ids.VEHICLE_COMPID)
        ts = struct.Struct(">Q").pack
        out = bytearray()
        for k in range(self.n):
            stamp = ts(int(self.wall_us[k]))
            data = codec.encode_sensor_frame(sensor_frame_from_vector(self.sensor[k]), ss_sim)
            i = 0
            while i < len(data):  # one tlog record per message, as the simulator's bridge writes them
                ln = data[i + 1] + 12  # unsigned MAVLink 2: header 10 + payload + crc 2
                out += stamp + data[i : i + ln]
                i += ln
            v = self.status[k].tolist()
            out += stamp + codec.pack_controller_status(ss_fs, int(v[0]), v[1:4], v[4:7], v[7:10], v[10:16],
                                                        v[16:19], v[19:22], v[22:26], int(v[26]), int(v[27]))
            act = SimActuatorFrame(int(self.act_time_us[k]), tuple(self.controls[k].tolist()),
                                   int(self.act_mode_flags[k, 0]), int(self.act_mode_flags[k, 1]))  # fmt: skip
            out += stamp + codec.encode_actuator_frame(act, ss_fs)
        with open(path, "wb") as fh:
            fh.write(out)


def simulate(inputs: dict) -> Records:
    """The closed loop of scripts/closed_loop.py for the inputs' duration, recording each step's sim-link
    values (Records). Ends early, as "diverged", when the position stops being finite or leaves 10 km."""
    global _Z_INDEX
    import gc
    import time

    import closed_loop

    from flightstack.status import YAW_INDEX, status_into
    from protocol import frames
    from protocol.fastcodec import SENSOR_VECTOR_SLICES
    from sitl import wire

    if inputs.get("sensors", "ideal") not in SENSOR_PROFILES:
        raise ValueError(f"sensor profile {inputs['sensors']!r} does not exist")
    _Z_INDEX = SENSOR_VECTOR_SLICES["pos_ned_m"][0] + 2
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
    rec = Records(n)
    sv, st, ctl, at, amf, wall = rec.sensor, rec.status, rec.controls, rec.act_time_us, rec.act_mode_flags, rec.wall_us
    no_out = np.zeros(1)
    sensor_vec, on_vec, step_plant = wire.sensor_frame_vector, sched.on_sensor_vector, wire.step_with_actuators
    wrap = frames.wrap_pi
    now_ns = time.time_ns
    gc_was = gc.isenabled()
    gc.disable()  # nothing here makes cycles; the collector would walk the growing records for nothing
    try:
        for k in range(n):
            v = sv[k]
            sensor_vec(p, v, True)
            act = on_vec(v)
            out = sched.last_output
            t_us = act.time_usec
            if out is None:
                status_into(t_us, sched.setpoint_vector, no_out, False, 0, st[k])
            else:
                status_into(t_us, sched.setpoint_vector, out.vec, True, out.dob_enabled_mask, st[k])
                st[k, YAW_INDEX] = wrap(st[k, YAW_INDEX])
            ctl[k] = act.controls
            at[k] = t_us
            amf[k, 0] = act.mode
            amf[k, 1] = act.flags
            wall[k] = now_ns() // 1000
            step_plant(p, act)
            rec.n = k + 1
            if not abs(v[_Z_INDEX]) < 1e4:  # NaN too
                rec.end = "diverged"
                break
    finally:
        if gc_was:
            gc.enable()
    return rec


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
