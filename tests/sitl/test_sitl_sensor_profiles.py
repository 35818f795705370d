"""Sensor profiles at the wire (issue 18, design.md section 9).

The simulator's LockstepRunner over a real TCP link, answered by a scripted peer (open-loop controls, no gravity:
the vehicle at rest in the air), for a few simulated seconds with `lab` and `outdoor`; sim.tlog read back with
pymavlink and checked against the profile's TOML: each message's rate, the latency of the delayed ones (capture
stamp against the step they arrive in), noise statistics against GROUND_TRUTH (bounds derived below from the
sample counts, the run seeded), biases present in HIL_SENSOR as GROUND_TRUTH states them, the encoders'
quantisation, mocap dropouts. Also: GROUND_TRUTH equals the exact pose in `ideal`, the same seed gives the same
readings, the flight stack's parsers skip GROUND_TRUTH and hold ODOMETRY, bad profiles are refused with a message
naming the key.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from _sitl_helpers import new_sensor_times

from protocol import codec, fastcodec, ids
from protocol.links import open_link
from protocol.mav import mavutil
from protocol.simlink import SimActuatorFrame, SimSensorFrame
from protocol.tlog import TlogWriter
from sitl import lockstep_kernel as lk
from sitl import scenarios, sensor_models, sensor_step
from sitl.bridge import SimBridge
from sitl.params import load_sim_config
from sitl.plant import Plant
from sitl.runner import EndReason, LockstepRunner, RunnerConfig
from tests.tcp import assert_port_free

INST = 135
PORT = ids.sim_port(INST)


def _hover_plant(seed: int) -> tuple[Plant, float]:
    """The hover scenario's plant without gravity, so that the open-loop peer (rotors off) leaves it at rest
    in the air: the readings are the sensors' errors alone."""
    cfg, state = scenarios.setup("hover", load_sim_config(None, ["world.gravity_m_s2=0.0"]))
    plant = Plant(cfg, np.random.default_rng(seed))
    plant.reset(state)
    return plant, 0.0


def _peer(stop: threading.Event, hover: float) -> None:
    """Answers each new HIL_SENSOR time with the same open-loop controls (rotors at `hover`, joints held)."""
    ss = codec.SeqState(2, 1)
    v = np.zeros(fastcodec.ANSWER_ENCODER.src_len)
    for s, t in new_sensor_times(PORT, stop):
        v[0] = t
        fastcodec.put_actuator_frame(v, SimActuatorFrame(t, (hover,) * 4 + (0.0,) * 12, 0, 1))
        s.sendall(fastcodec.ANSWER_ENCODER.encode(v, ss))


def _fly(tmp_path, profile: str, overrides=(), steps: int = 3000, seed: int = 11) -> list:
    """Run `steps` lockstep steps with the profile; the sim.tlog's messages, in order."""
    plant, hover = _hover_plant(seed)
    link = open_link(f"tcpin:127.0.0.1:{PORT}")
    tlog = TlogWriter(str(tmp_path / "sim.tlog"))
    bridge = SimBridge(link, tlog, sysid=ids.vehicle_sysid(INST))
    bridge.warm_up_compiled(plant)
    bridge.use_profile(sensor_step.SensorProfile(profile, list(overrides)), plant)
    runner = LockstepRunner(plant, bridge, RunnerConfig(speed=0.0, duration_us=steps * 1000))
    stop = threading.Event()
    peer = threading.Thread(target=_peer, args=(stop, hover), daemon=True)
    peer.start()
    try:
        reason = runner.run()
    finally:
        stop.set()
        peer.join(5)
        link.close()
        tlog.close()
    assert reason is EndReason.COMPLETED
    assert bridge.compiled_steps > steps // 2  # the compiled driver took the steps
    m = mavutil.mavlink_connection(str(tmp_path / "sim.tlog"), dialect="aerial_manipulator")
    out = []
    while (msg := m.recv_msg()) is not None:
        out.append(msg)
    return out


def _by_step(recs) -> dict[int, dict[str, list]]:
    """{step time: {message type: [messages sent in that step]}} of the simulator's messages (the step of a
    message is the last HIL_SENSOR before it)."""
    out: dict[int, dict[str, list]] = {}
    t = None
    for m in recs:
        typ = m.get_type()
        if typ == "HIL_SENSOR":
            t = m.time_usec
            out[t] = {}
        if t is not None and typ != "HIL_ACTUATOR_CONTROLS" and typ != "CONTROLLER_STATUS":
            out[t].setdefault(typ, []).append(m)
    return out


def _std_bounds(sigma: float, n: int, k: float = 5.0) -> tuple[float, float]:
    """k-sigma bounds of a sample standard deviation of n independent normal draws: its relative standard error
    is 1 / sqrt(2 (n - 1))."""
    rel = k / math.sqrt(2.0 * (n - 1))
    return sigma * (1.0 - rel), sigma * (1.0 + rel)


@pytest.fixture(autouse=True)
def _free_port():
    yield
    assert_port_free(PORT)


def test_lab_profile_at_the_wire(tmp_path):
    steps = 3000
    prof = sensor_models.load_profile("lab")
    recs = _fly(tmp_path, "lab", ["mocap.dropout_start_prob=0.05"], steps)
    by = _by_step(recs)
    assert sorted(by) == [1000 * k for k in range(steps)]
    # every step: HIL_SENSOR, JOINT_STATE, CONTACT_WRENCH, DISTURBANCE_TRUTH, GROUND_TRUTH of the step's time
    for t, parts in by.items():
        for typ in ("HIL_SENSOR", "JOINT_STATE", "CONTACT_WRENCH", "DISTURBANCE_TRUTH", "GROUND_TRUTH"):
            assert [m.time_usec for m in parts[typ]] == [t], (t, typ)
        assert "HIL_GPS" not in parts  # no GPS in the lab
        assert len(parts.get("HIL_STATE_QUATERNION", [])) == (t % ids.HIL_STATE_PERIOD_US == 0)
        # the IMU every step, no magnetometer or barometer in the lab profile
        assert parts["HIL_SENSOR"][0].fields_updated == sensor_step.FIELDS_IMU
    truth = {t: p["GROUND_TRUTH"][0] for t, p in by.items()}
    # ODOMETRY: the mocap pose at 250 Hz, 5 ms late, stamped with its capture time, dropouts
    mc = prof["mocap"]
    per_us = int(1e6 / mc[sensor_models.MOCAP.at.rate_hz])
    lat_us = int(round(mc[sensor_models.MOCAP.at.latency_s] * 1e6))
    odo = [(t, m) for t, p in by.items() for m in p.get("ODOMETRY", [])]
    captured = [t for t in by if t % per_us == 0 and t + lat_us < steps * 1000]
    assert all(t - m.time_usec == lat_us for t, m in odo)
    assert all(m.time_usec % per_us == 0 for _, m in odo)
    assert all(m.estimator_type == sensor_step.MOCAP_ESTIMATOR_TYPE and m.quality == 100 for _, m in odo)
    assert all(m.frame_id == codec.ODOMETRY_FRAME_ID for _, m in odo)
    # dropouts: the chain drops L / (L + 1/p) of the frames (p = 0.05, L = 5: 20 %); its runs are correlated, so
    # the bounds are wide (the count of dropout starts, ~ 0.05 * 600, is Poisson: +-5 sigma ~ +-27)
    dropped = 1.0 - len(odo) / len(captured)
    assert 0.08 < dropped < 0.35, dropped
    # position noise against the truth at capture time: 0.2 mm per axis
    err = np.array([[m.x, m.y, m.z] for _, m in odo]) - np.array([truth[m.time_usec].position for _, m in odo], float)
    lo, hi = _std_bounds(mc[sensor_models.MOCAP.at.pos_std_m], err.size)
    assert lo < float(np.std(err)) < hi and abs(float(np.mean(err))) < 5 * hi / math.sqrt(err.size)
    # gyro: reading - true rate - true bias is white noise (density * sqrt(1 kHz)) and the LSB's quantisation
    g = prof["gyro"]
    gat = sensor_models.TRIAD.at
    gyro = np.array(
        [[p["HIL_SENSOR"][0].xgyro, p["HIL_SENSOR"][0].ygyro, p["HIL_SENSOR"][0].zgyro] for p in by.values()]
    )
    rates = np.array([truth[t].rates for t in by], float)
    bias = np.array([truth[t].gyro_bias for t in by], float)
    assert np.all(np.abs(bias[0]) > 1e-5)  # a turn-on bias was drawn (std 1 deg/s)
    noise = gyro - rates - bias
    sigma = math.sqrt((g[gat.noise_density] * math.sqrt(1000.0)) ** 2 + g[gat.quant_step] ** 2 / 12.0)
    lo, hi = _std_bounds(sigma, noise.size)
    assert lo < float(np.std(noise)) < hi
    # the bias is in the reading: the mean of reading - rate is GROUND_TRUTH's bias (within 5 sigma of the mean)
    assert np.all(np.abs(np.mean(gyro - rates, axis=0) - bias.mean(axis=0)) < 5 * sigma / math.sqrt(steps))
    # gyro and accelerometer readings on their LSB grid (float32 of a multiple of the step)
    acc = np.array([[p["HIL_SENSOR"][0].xacc, p["HIL_SENSOR"][0].yacc, p["HIL_SENSOR"][0].zacc] for p in by.values()])
    for vals, q in ((gyro, g[gat.quant_step]), (acc, prof["accel"][gat.quant_step])):
        assert np.all(np.abs(vals - np.round(vals / q) * q) <= np.abs(vals) * 2.0**-24 + 1e-12)
    # encoders: 4096 counts per revolution, within half a count of the truth
    lsb = 2 * math.pi / prof["encoder"][sensor_models.ENCODER.at.counts_per_rev]
    js = np.array([p["JOINT_STATE"][0].position for p in by.values()], float)
    qt = np.array([truth[t].joint_position for t in by], float)
    assert np.all(np.abs(js - np.round(js / lsb) * lsb) <= np.abs(js) * 2.0**-24 + 1e-12)
    assert np.max(np.abs(js - qt)) <= lsb / 2 + 1e-6
    # the tip F/T sensor, no contact: bias and noise on its resolution grid, the noise 0.01 N (+ quantisation)
    ft = prof["ft"]
    fat = sensor_models.FT.at
    f = np.array([p["CONTACT_WRENCH"][0].force_ned for p in by.values()], float)
    res = ft[fat.resolution_n : fat.resolution_n + 3]
    assert np.all(np.abs(f - np.round(f / res) * res) <= np.abs(f) * 2.0**-24 + 1e-12)
    assert all(np.all(np.array(truth[t].tip_force) == 0.0) for t in by)
    # the log analysis reads a log with GROUND_TRUTH and profile frames (it compares with truth later)
    from ground.logs.analyze import analyze_file

    assert analyze_file(tmp_path / "sim.tlog", keep_series=False, use_cache=False) is not None
    fx = f[:, 0] - np.mean(f[:, 0])
    lo, hi = _std_bounds(math.sqrt(ft[fat.noise_std_n] ** 2 + res[0] ** 2 / 12.0), steps, k=8.0)  # drift: k 8
    assert lo < float(np.std(fx)) < hi


def test_outdoor_profile_at_the_wire(tmp_path):
    steps = 2000
    prof = sensor_models.load_profile("outdoor")
    by = _by_step(_fly(tmp_path, "outdoor", (), steps))
    assert len(by) == steps
    gps = [(t, m) for t, p in by.items() for m in p.get("HIL_GPS", [])]
    per_us = int(1e6 / prof["gps"][sensor_models.GPS.at.rate_hz])
    lat_us = int(round(prof["gps"][sensor_models.GPS.at.latency_s] * 1e6))
    assert [m.time_usec for _, m in gps] == list(range(0, steps * 1000 - lat_us, per_us))
    assert all(t - m.time_usec == lat_us for t, m in gps)
    assert all(m.fix_type == 3 and m.eph == round(prof["gps"][sensor_models.GPS.at.h_std_m] * 100) for _, m in gps)
    assert not any("ODOMETRY" in p for p in by.values())  # no mocap outdoors
    # the magnetometer at 100 Hz and the barometer at 50 Hz, flagged on their steps
    for t, p in by.items():
        fu = p["HIL_SENSOR"][0].fields_updated
        assert fu & sensor_step.FIELDS_IMU == sensor_step.FIELDS_IMU
        assert bool(fu & sensor_step.FIELDS_MAG) == (t % 10_000 == 0), t
        assert bool(fu & sensor_step.FIELDS_BARO) == (t % 20_000 == 0), t
    # the barometer's altitude: the true one, its bias (GROUND_TRUTH) and noise (1.2 Pa ~ 0.1 m), 1 Pa steps
    home = prof["baro"][sensor_models.BARO.at.ground_alt_amsl_m]
    alt = [(p["HIL_SENSOR"][0].pressure_alt, by[t]["GROUND_TRUTH"][0]) for t, p in by.items() if t % 20_000 == 0]
    err = np.array([a - (home - g.position[2]) - g.baro_bias for a, g in alt])
    assert abs(alt[0][1].baro_bias) > 0.0 and np.max(np.abs(err)) < 0.6  # 5 sigma of 1.2 Pa + 1 Pa step, in m
    assert np.all(np.array([p["CONTACT_WRENCH"][0].force_ned for p in by.values()]) == 0.0)  # no F/T sensor


def test_ideal_ground_truth_is_the_exact_frame_and_seeds_repeat():
    plant, _ = _hover_plant(3)
    b = SimBridge(None, None, sysid=2)
    b.warm_up_compiled(plant)
    x, _, u, p, xdot, aux, _, sp, noisy = plant.lockstep_kernel_args()
    at = sensor_step.V_AT
    z = np.zeros((3, lk.N_NOISE))
    for name in ("ideal", "lab"):
        runs = []
        for _ in range(2):
            b.use_profile(sensor_step.SensorProfile(name), Plant(plant.config, np.random.default_rng(3)))
            vecs = []
            for t in range(0, 30_000, 1000):
                zp = b._profile_rows(1)
                lk.sense(t, x, u, p, xdot, aux, z, 0, sp, noisy, b._vec, b._hil_state, b._hil_gps, b._mode, b._pc,
                         b._ms, zp, 0)  # fmt: skip
                b._profile_commit(1)
                vecs.append(b._vec.copy())
            runs.append(np.array(vecs))
        assert np.array_equal(runs[0], runs[1])  # same seed, same readings
        v = runs[0][-1]
        if name == "ideal":
            assert np.array_equal(v[at.truth_position : at.truth_position + 3], v[at.pos_ned_m : at.pos_ned_m + 3])
            assert np.array_equal(v[at.truth_q : at.truth_q + 4], v[at.quat_ned_frd : at.quat_ned_frd + 4])
            assert not np.any(v[at.truth_gyro_bias : at.truth_baro_bias + 1])
        else:
            assert np.any(v[at.truth_gyro_bias : at.truth_gyro_bias + 3] != 0.0)


def test_flight_stack_parsers_skip_ground_truth_and_hold_odometry():
    ss = codec.SeqState(1, 51)
    f0 = SimSensorFrame(1000, pos_ned_m=(1.0, 2.0, -3.0), quat_ned_frd=(0.0, 1.0, 0.0, 0.0)).rounded()
    f1 = SimSensorFrame(2000, pos_ned_m=(9.0, 9.0, 9.0)).rounded()
    gt = sensor_step.TRUTH_ENCODER.encode(np.full(sensor_step.N_STEP_FRAME, 1.0), ss)
    with_odo = codec.encode_sensor_frame(f0, ss) + gt
    without = _frames_without(codec.encode_sensor_frame(f1, ss), codec.MSG_ODOMETRY) + gt
    fast = fastcodec.SensorFrameParser()
    first = fast.sensor_frame(without)  # before any ODOMETRY: level at the origin
    assert first is not None and first.pos_ned_m == (0.0, 0.0, 0.0) and first.quat_ned_frd == (1.0, 0.0, 0.0, 0.0)
    assert fast.sensor_frame(with_odo) == f0
    held = fast.sensor_frame(without)
    assert held.time_usec == 2000 and held.pos_ned_m == f0.pos_ned_m and held.quat_ned_frd == f0.quat_ned_frd
    asm = codec.SensorFrameAssembler()
    p = codec.FrameParser()
    got = [g for fr in p.feed(with_odo + without) if (g := asm.add(fr)) is not None]
    assert got[0] == f0 and got[1] == held
    assert asm.mismatched == 0 and asm.incomplete == 0


def _frames_without(data: bytes, msgid: int) -> bytes:
    out, i = b"", 0
    while i < len(data):
        n = 12 + data[i + 1]
        if int.from_bytes(data[i + 7 : i + 10], "little") != msgid:
            out += data[i : i + n]
        i += n
    return out


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["mocap.latency_s=0.5"], "mocap.latency_s"),
        (["gyro.rate_hz=300"], "gyro.rate_hz"),
        (["ft.noise_std_n=-1"], "ft.noise_std_n"),
        (["mocap.nope=1"], "mocap.nope"),
    ],
)
def test_bad_profile_values_are_refused_naming_the_key(overrides, match):
    with pytest.raises(sensor_models.ProfileError, match=match):
        sensor_step.SensorProfile("lab", overrides)


def test_sim_set_splits_profile_keys_from_simulator_keys():
    sim, prof = sensor_step.split_sim_set(
        ["sensors.gyro_noise_rad_s=0.1", "sensors.mocap.latency_s=0.01", "body.mass_kg=2"]
    )
    assert sim == ["sensors.gyro_noise_rad_s=0.1", "body.mass_kg=2"] and prof == ["mocap.latency_s=0.01"]
