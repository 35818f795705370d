#!/usr/bin/env python3
"""Benchmark protocol.codec and the compiled path (protocol.fastcodec) against pymavlink on the sim link's frames.

Prints the median time (us) to pack and to parse a full sensor frame (HIL_SENSOR, ODOMETRY, JOINT_STATE,
CONTACT_WRENCH, DISTURBANCE_TRUTH) and an actuator frame (HIL_ACTUATOR_CONTROLS), with our codec and with
pymavlink, and the ratio; then the same through the compiled path that the two processes use each step
(the sensor frame from its vector; the answer: CONTROLLER_STATUS + HIL_ACTUATOR_CONTROLS). "parse" means
bytes in, field values out: our FrameParser + decode into a SimSensorFrame / SimActuatorFrame (compiled:
one checked chunk); pymavlink's parse_buffer into message objects.

    python scripts/bench_codec.py [--batches 40] [--per-batch 200] [--timer wall|cpu] [--json]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from protocol import codec, fastcodec  # noqa: E402
from protocol.mav import dialect  # noqa: E402
from protocol.simlink import SimActuatorFrame, SimSensorFrame  # noqa: E402

_TIMERS = {"wall": time.perf_counter_ns, "cpu": time.process_time_ns}


def _median_us(fn, batches: int, per_batch: int, timer=time.perf_counter_ns) -> float:
    for _ in range(per_batch):  # warm up
        fn()
    samples = []
    for _ in range(batches):
        t0 = timer()
        for _ in range(per_batch):
            fn()
        samples.append((timer() - t0) / per_batch / 1000.0)
    return statistics.median(samples)


def _sensor_frame() -> SimSensorFrame:
    return SimSensorFrame(
        time_usec=12_345_000,
        accel_frd_m_s2=(0.12, -0.05, -9.79),
        gyro_frd_rad_s=(0.01, -0.02, 0.003),
        mag_frd_gauss=(0.21, 0.01, 0.42),
        abs_pressure_hpa=1012.3,
        pressure_alt_m=12.5,
        temperature_c=21.0,
        pos_ned_m=(1.5, -0.25, -2.0),
        quat_ned_frd=(0.999, 0.01, -0.02, 0.03),
        vel_ned_m_s=(0.1, 0.2, -0.05),
        omega_frd_rad_s=(0.01, -0.02, 0.003),
        q_rad=(0.3, -0.4),
        qd_rad_s=(0.01, 0.02),
        joint_torque_nm=(0.05, -0.02),
        force_ee_ned_n=(0.1, 0.0, -5.0),
        normal_force_n=5.0,
        in_contact=1,
        lumped_force_ned_n=(0.5, -0.2, 0.1),
        lumped_torque_frd_nm=(0.01, 0.02, 0.0),
        ext_force_ned_n=(0.5, 0.0, 0.0),
        ext_torque_frd_nm=(0.0, 0.0, 0.01),
        arm_force_ned_n=(0.0, 0.1, 1.2),
    ).rounded()


def _pymav_pack_sensor(mav, f: SimSensorFrame) -> bytes:
    t = f.time_usec
    a, g, m = f.accel_frd_m_s2, f.gyro_frd_rad_s, f.mag_frd_gauss
    out = mav.hil_sensor_encode(
        t, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
        f.abs_pressure_hpa, 0.0, f.pressure_alt_m, f.temperature_c, codec.SENSOR_FIELDS_UPDATED, 0,
    ).pack(mav)  # fmt: skip
    mav.seq = (mav.seq + 1) % 256
    p, v, w = f.pos_ned_m, f.vel_ned_m_s, f.omega_frd_rad_s
    out += mav.odometry_encode(
        t, codec.ODOMETRY_FRAME_ID, codec.ODOMETRY_CHILD_FRAME_ID, p[0], p[1], p[2], f.quat_ned_frd,
        v[0], v[1], v[2], w[0], w[1], w[2], codec.COVARIANCE_UNKNOWN, codec.COVARIANCE_UNKNOWN,
        0, codec.ODOMETRY_ESTIMATOR_TYPE, codec.ODOMETRY_QUALITY,
    ).pack(mav)  # fmt: skip
    mav.seq = (mav.seq + 1) % 256
    out += mav.joint_state_encode(t, f.q_rad, f.qd_rad_s, f.joint_torque_nm).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    out += mav.contact_wrench_encode(t, f.force_ee_ned_n, f.normal_force_n, f.in_contact).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    out += mav.disturbance_truth_encode(
        t, f.lumped_force_ned_n, f.lumped_torque_frd_nm, f.ext_force_ned_n, f.ext_torque_frd_nm,
        f.arm_force_ned_n,
    ).pack(mav)  # fmt: skip
    mav.seq = (mav.seq + 1) % 256
    return out


def _pymav_pack_actuator(mav, f: SimActuatorFrame) -> bytes:
    out = mav.hil_actuator_controls_encode(f.time_usec, f.controls, f.mode, f.flags).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return out


def run(batches: int, per_batch: int, timer: str = "wall") -> dict:
    sf = _sensor_frame()
    af = SimActuatorFrame(12_345_000, (0.61, 0.62, 0.6, 0.59, 0.1, -0.2) + (0.0,) * 10, 129, 1).rounded()
    ss = codec.SeqState(1, 51)
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=51)
    mav.seq = ss.seq
    sensor_bytes = codec.encode_sensor_frame(sf, ss)
    assert sensor_bytes == _pymav_pack_sensor(mav, sf), "codec and pymavlink disagree"
    act_bytes = codec.encode_actuator_frame(af, ss)
    assert act_bytes == _pymav_pack_actuator(mav, af), "codec and pymavlink disagree"

    parser = codec.FrameParser()
    rx = dialect.MAVLink(None, srcSystem=255, srcComponent=0)
    assert codec.decode_sensor_frame(parser.feed(sensor_bytes)) == sf
    assert len(rx.parse_buffer(sensor_bytes)) == 5

    def our_parse_sensor():
        return codec.decode_sensor_frame(parser.feed(sensor_bytes))

    def our_parse_actuator():
        return codec.decode_actuator_frame(parser.feed(act_bytes))

    fastcodec.warm_up()
    vec = fastcodec.sensor_vector(sf)
    assert fastcodec.SENSOR_ENCODER.encode(vec, codec.SeqState(1, 51, 7)) == codec.encode_sensor_frame(
        sf, codec.SeqState(1, 51, 7)), "compiled path and codec disagree"  # fmt: skip
    sp, ap = fastcodec.SensorFrameParser(), fastcodec.AnswerParser()
    assert sp.sensor_frame(sensor_bytes) == sf
    cs_fields = (af.time_usec, (1.5, -0.25, -2.0), (0.1, 0.2, -0.05), (0.01, -0.02, 0.5),
                 (0.1, 0.2, 0.3, 0.01, 0.02, 0.03), (0.5, -0.2, 0.1), (0.01, 0.02, 0.0), (23.5, 0.1, 0.2, 0.0),
                 0, 0x3F)  # fmt: skip
    ans = np.zeros(fastcodec.ANSWER_ENCODER.src_len)
    fastcodec.put_status_fields(ans, cs_fields)
    fastcodec.put_actuator_frame(ans, af)
    answer_bytes = fastcodec.ANSWER_ENCODER.encode(ans, codec.SeqState(1, 1))

    def pymav_pack_answer():
        out = mav.controller_status_encode(*cs_fields).pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return out + _pymav_pack_actuator(mav, af)

    def compiled_parse_answer():
        ap.parse(answer_bytes)
        return ap.actuator_frame()

    results = {}
    cases = {
        "sensor frame pack": (lambda: codec.encode_sensor_frame(sf, ss), lambda: _pymav_pack_sensor(mav, sf)),
        "sensor frame parse": (our_parse_sensor, lambda: rx.parse_buffer(sensor_bytes)),
        "actuator frame pack": (
            lambda: codec.encode_actuator_frame(af, ss),
            lambda: _pymav_pack_actuator(mav, af),
        ),
        "actuator frame parse": (our_parse_actuator, lambda: rx.parse_buffer(act_bytes)),
        "compiled: sensor pack": (
            lambda: fastcodec.SENSOR_ENCODER.encode(vec, ss),
            lambda: _pymav_pack_sensor(mav, sf),
        ),
        "compiled: sensor parse": (lambda: sp.sensor_frame(sensor_bytes), lambda: rx.parse_buffer(sensor_bytes)),
        "compiled: answer pack": (lambda: fastcodec.ANSWER_ENCODER.encode(ans, ss), pymav_pack_answer),
        "compiled: answer parse": (compiled_parse_answer, lambda: rx.parse_buffer(answer_bytes)),
    }
    for name, (ours, theirs) in cases.items():
        o = _median_us(ours, batches, per_batch, _TIMERS[timer])
        t = _median_us(theirs, batches, per_batch, _TIMERS[timer])
        results[name] = {"codec_us": o, "pymavlink_us": t, "speedup": t / o}
    results["_bytes"] = {"sensor_frame": len(sensor_bytes), "actuator_frame": len(act_bytes)}
    results["_fastcrc"] = codec._FAST_CRC
    results["_timer"] = timer
    return results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, default=40)
    ap.add_argument("--per-batch", type=int, default=200)
    ap.add_argument(
        "--timer",
        choices=sorted(_TIMERS),
        default="wall",
        help="wall clock (default) or this process's CPU time (steadier on a busy machine)",
    )
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args()
    res = run(args.batches, args.per_batch, args.timer)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"median over {args.batches} batches of {args.per_batch} calls, {args.timer} time")
    print(f"{'':24s} {'ours us':>9s} {'pymavlink us':>13s} {'ratio':>7s}")
    for name, r in res.items():
        if name.startswith("_"):
            continue
        print(f"{name:24s} {r['codec_us']:9.2f} {r['pymavlink_us']:13.2f} {r['speedup']:6.1f}x")
    b = res["_bytes"]
    print(f"(sensor frame {b['sensor_frame']} bytes in 5 messages, actuator frame {b['actuator_frame']} bytes; "
          f"CRC: {'fastcrc C extension' if res['_fastcrc'] else 'pure Python table'})")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
