"""Log metrics on synthetic logs whose errors are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ground.logs import analyze as an
from ground.logs import synth
from ground.logs.reader import read_tlog

A_X, A_Y, E_Z = 0.05, 0.02, 0.01


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """25 s at 500 Hz (fewer messages to write; the metrics do not depend on the rate), no contact loss,
    no gap."""
    p = tmp_path_factory.mktemp("an") / "sim.tlog"
    spec = synth.SynthSpec(
        duration_s=25.0, rate_hz=500, contact_loss=None, gap=None, ex_amp_m=A_X, ey_amp_m=A_Y, ez_offset_m=E_Z
    )
    synth.write_sim_tlog(p, spec)
    log = read_tlog(p, messages=list(an.NEEDED_COLUMNS), columns={k: v for k, v in an.NEEDED_COLUMNS.items() if v})
    return p, spec, log, an.analyze(log)


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    """6.5 s with a loss of contact, a 10 ms gap and rotor saturation."""
    p = tmp_path_factory.mktemp("an") / "sim.tlog"
    spec = synth.SynthSpec(duration_s=6.5, contact_loss=(5.0, 5.5), gap=(3.0, 3.010), saturation=(1.0, 1.5))
    truth = synth.write_sim_tlog(p, spec)
    return p, spec, truth, an.analyze_file(p)


def test_tracking_error_known_sinusoid(clean):
    _, _, _, res = clean
    tr = res.tracking
    assert tr["reference"] == "CONTROLLER_STATUS.pos_ref" and tr["actual"] == "ODOMETRY"
    assert tr["window_s"] == [0.0, 20.0]
    x, y, z = (tr["axes"][k] for k in "xyz")
    assert x["window"]["max_abs_m"] == pytest.approx(A_X, abs=5e-6)
    assert x["window"]["rms_m"] == pytest.approx(A_X / math.sqrt(2), rel=1e-3)
    assert y["window"]["max_abs_m"] == pytest.approx(A_Y, abs=5e-6)
    assert y["window"]["rms_m"] == pytest.approx(A_Y / math.sqrt(2), rel=1e-3)
    # z: a constant offset (z up): steady-state mean = offset, sign as in the paper (reference - actual)
    assert z["steady_state"]["mean_m"] == pytest.approx(E_Z, abs=1e-5)
    assert z["window"]["rms_m"] == pytest.approx(E_Z, abs=1e-5)
    assert x["window"]["samples"] == 10001 and x["steady_state"]["samples"] == 2501


def test_attitude_error_known(clean):
    _, spec, _, res = clean
    at = res.attitude
    for k in ("roll", "pitch", "yaw"):
        assert at["axes"][k]["window"]["max_abs_rad"] == pytest.approx(spec.eroll_amp_rad, rel=1e-4)
        assert at["axes"][k]["window"]["rms_rad"] == pytest.approx(spec.eroll_amp_rad / math.sqrt(2), rel=2e-3)


def test_observer_against_truth(clean):
    _, spec, _, res = clean
    f = res.observer["force"]["axes"]
    b = spec.dob_bias_n  # estimate = truth + b on every NED axis, so (b, -b, -b) in NWU
    for k, sign in (("x", 1), ("y", -1), ("z", -1)):
        assert f[k]["window"]["mean_n"] == pytest.approx(sign * b, abs=1e-6)
        assert f[k]["window"]["rms_n"] == pytest.approx(b, abs=1e-6)
    assert f["z"]["truth_ss_mean_n"] == pytest.approx(-0.4905, abs=1e-6)  # Delta m g, z up (paper Fig. 7)
    assert res.observer["torque"]["axes"]["roll"]["window"]["max_abs_nm"] == 0.0


def test_contact_force_metrics(clean):
    _, spec, _, res = clean
    c = res.contact
    assert c["t_contact_s"] == pytest.approx(spec.contact_start_s)
    assert c["target"] == "CONTACT_STATUS.force_target"
    w = c["after_transient"]
    assert w["from_s"] == pytest.approx(spec.contact_start_s + 2.0) and w["to_s"] == pytest.approx(20.0)
    assert w["rms_n"] == pytest.approx(spec.force_err_amp_n / math.sqrt(2), rel=2e-3)
    assert w["max_abs_n"] == pytest.approx(spec.force_err_amp_n, rel=1e-4)
    assert w["mean_force_n"] == pytest.approx(spec.force_target_n, abs=1e-3)
    assert c["time_in_contact_s"] == pytest.approx(25.0 - spec.contact_start_s + 0.002, abs=1e-6)
    assert c["loss_of_contact_events"] == 0


def test_summary_modes_arming_failsafes(clean):
    _, _, _, res = clean
    s = res.summary
    assert s["duration_s"] == pytest.approx(25.0)
    assert [m["mode"] for m in s["modes"]] == ["POSCTL", "OFFBOARD", "CONTACT", "AUTO.LOITER"]
    assert [round(m["t_s"]) for m in s["modes"]] == [0, 1, 15, 22]
    assert [a["armed"] for a in s["arming"]] == [False, True]
    assert s["failsafes"][0]["text"].startswith("Failsafe") and s["failsafes"][0]["t_s"] == pytest.approx(12, abs=0.01)
    assert [e["text"] for e in s["statustext"]] == ["Armed by GCS", "Failsafe: offboard stream lost"]
    assert s["commands"]["acks"][0]["result"] == "MAV_RESULT_ACCEPTED"
    assert res.unavailable == []
    assert res.timing["gaps"] == 0 and res.timing["unanswered_steps"] == 0


def test_loss_gap_saturation(faulty):
    _, spec, truth, res = faulty
    c = res.contact
    assert c["loss_of_contact_events"] == 1
    assert c["losses"][0]["t_s"] == pytest.approx(5.0) and c["losses"][0]["duration_s"] == pytest.approx(0.5)
    ti = res.timing
    assert ti["gaps"] == 1 and ti["missing_steps"] == truth.missing_steps == 9 and ti["max_gap_us"] == 10_000
    assert ti["gap_list"][0]["t_s"] == pytest.approx(3.0)
    sa = res.saturation
    assert sa["rotor_s"]["rotor1"] == pytest.approx(0.5, abs=1e-9) and sa["rotor_s"]["rotor2"] == 0.0
    assert sa["episodes"] == 1
    # the log ends before the 20 s window does: said so
    assert "note" in res.tracking


def test_configurable_windows(clean):
    _, _, log, _ = clean
    res = an.analyze(log, an.AnalysisConfig(window_s=(5.0, 15.0), steady_state_s=2.0, force_settle_s=1.0))
    x = res.tracking["axes"]["x"]
    assert x["window"]["samples"] == 5001 and x["steady_state"]["samples"] == 1001
    assert res.contact["after_transient"]["from_s"] == pytest.approx(3.0)


def test_gcs_like_log_aligns_stream_rate_messages(clean):
    """Without ODOMETRY, the actual position comes from LOCAL_POSITION_NED (time_boot_ms, 50 Hz) and the
    reference (CONTROLLER_STATUS, time_usec) is held at its times."""
    p, _, _, _ = clean
    log = read_tlog(p, messages=["CONTROLLER_STATUS", "LOCAL_POSITION_NED", "ATTITUDE", "HEARTBEAT", "STATUSTEXT"])
    res = an.analyze(log)
    tr = res.tracking
    assert tr["actual"] == "LOCAL_POSITION_NED"
    assert tr["axes"]["x"]["window"]["samples"] == 1001
    assert tr["axes"]["x"]["window"]["rms_m"] == pytest.approx(A_X / math.sqrt(2), rel=2e-3)
    assert tr["axes"]["z"]["steady_state"]["mean_m"] == pytest.approx(E_Z, abs=1e-5)
    assert res.attitude["actual"] == "ATTITUDE"
    assert any(u.startswith("observer vs truth") for u in res.unavailable)


def test_other_autopilot_log(tmp_path):
    p = tmp_path / "ardupilot.tlog"
    synth.write_other_autopilot_tlog(p, duration_s=25.0, rate_hz=50, ex_amp_m=0.05)
    res = an.analyze_file(p)
    s = res.summary
    assert s["vehicle"] == "1/1" and s["systems"]["1/1"]["autopilot"] == "MAV_AUTOPILOT_ARDUPILOTMEGA"
    assert [m["mode"] for m in s["modes"]] == ["STABILIZE", "GUIDED"]
    assert [a["armed"] for a in s["arming"]] == [False, True]
    assert s["statustext"][0]["text"] == "Arming motors"
    assert s["start_s"] == pytest.approx(123.0)  # boot time; windows count from the run start
    tr = res.tracking
    assert tr["reference"] == "POSITION_TARGET_LOCAL_NED"
    assert tr["axes"]["x"]["window"]["rms_m"] == pytest.approx(0.05 / math.sqrt(2), rel=3e-3)
    assert tr["axes"]["y"]["window"]["max_abs_m"] < 1e-6
    joined = " ".join(res.unavailable)
    for what in ("observer", "contact force", "rotor saturation", "loop timing", "attitude error"):
        assert what in joined
    assert res.observer is None and res.contact is None
    d = res.to_dict()
    assert d["unavailable"] == res.unavailable


def test_helpers():
    t = np.array([0, 0, 0, 1000, 2000, 2000, 3000])
    idx = an.dedup_times(t)
    assert idx.tolist() == [2, 3, 5, 6]  # the last of each repeated time
    v, ok = an.hold(np.array([0.0, 1.0, 2.0]), np.array([10.0, 11.0, 12.0]), np.array([-1.0, 0.5, 2.0, 9.0]), 1.5)
    assert ok.tolist() == [False, True, True, False] and v[1:3].tolist() == [10.0, 12.0]
    q = np.array(synth.euler_to_quat(np.array([0.1]), np.array([-0.2]), np.array([3.0]))).T
    assert np.allclose(an.quat_to_euler(q), [[0.1, -0.2, 3.0]])
    assert an.px4_mode_name(an.ids.px4_custom_mode(an.ids.PX4_MAIN_AUTO, an.ids.PX4_AUTO_LAND)) == "AUTO.LAND"


def test_metrics_without_series_are_the_same(clean):
    _, _, log, res = clean
    lean = an.analyze(log, keep_series=False)
    assert lean.series == {} and set(res.series) >= {"tracking", "attitude", "observer_force", "contact"}
    assert lean.to_dict() == res.to_dict()


def test_unix_time_usec_does_not_become_the_run_clock(tmp_path):
    """GPS_RAW_INT.time_usec may hold Unix time; the run still starts at 0 and lasts what it lasted."""
    p = tmp_path / "mixed.tlog"
    synth.write_sim_tlog(p, synth.SynthSpec(duration_s=1.0, gcs_messages=False))
    mav = synth.dialect.MAVLink(None, 1, 1)
    msg = synth.dialect.MAVLink_gps_raw_int_message(synth.T0_UNIX_US, 3, 1, 2, 3, 100, 100, 0, 0, 10)
    with open(p, "ab") as f:
        f.write(synth._BE_Q.pack(synth.T0_UNIX_US + 500_000) + msg.pack(mav))
    log = read_tlog(p)
    assert "GPS_RAW_INT" not in log.run_clock_messages()
    res = an.analyze(log)
    assert res.summary["start_s"] == 0.0 and res.summary["duration_s"] == pytest.approx(1.0)


def test_same_definitions_as_paper_metrics(clean):
    """scripts/paper_metrics.py (the in-process runs' table) and this analysis agree on the same data."""
    paper_metrics = pytest.importorskip("paper_metrics")
    _, _, log, res = clean
    tr = res.series["tracking"]
    pm = paper_metrics.tracking_metrics(tr["t"], tr["e_nwu"])
    ax = res.tracking["axes"]
    assert ax["x"]["window"]["max_abs_m"] * 1e3 == pytest.approx(pm["ex_max_mm"], rel=1e-12)
    assert ax["x"]["window"]["rms_m"] * 1e3 == pytest.approx(pm["ex_rms_mm"], rel=1e-12)
    assert ax["y"]["window"]["max_abs_m"] * 1e3 == pytest.approx(pm["ey_max_mm"], rel=1e-12)
    assert ax["y"]["window"]["rms_m"] * 1e3 == pytest.approx(pm["ey_rms_mm"], rel=1e-12)
    assert ax["z"]["steady_state"]["mean_m"] * 1e3 == pytest.approx(pm["ez_ss_mm"], rel=1e-12)
    assert ax["x"]["steady_state"]["rms_m"] * 1e3 == pytest.approx(pm["ex_rms_ss_mm"], rel=1e-12)
    c = res.series["contact"]
    fm = paper_metrics.force_metrics(c["t"], c["force"], c["target"], c["in_contact"])
    w = res.contact["after_transient"]
    assert w["rms_n"] == pytest.approx(fm["force_rms_err_n"], rel=1e-12)
    assert w["max_abs_n"] == pytest.approx(fm["force_max_err_n"], rel=1e-12)
    assert w["mean_force_n"] == pytest.approx(fm["force_mean_n"], rel=1e-12)
    assert res.contact["t_contact_s"] == pytest.approx(fm["t_contact_s"])
    assert res.contact["force_peak_n"] == pytest.approx(fm["force_peak_n"])


def test_ground_plane_from_the_runs_json(tmp_path):
    """The synthetic flight (armed at 0.5 s, contact from 2 s) climbs at 1 m/s from z = 0: over a plane at 1 m it
    is on the ground until its CoM is 0.25 m above it (1.26 s: it flies 1 cm below its reference); over the
    paper scenarios' plane at -100 m, or with no ground, never. The plane comes from run.json beside the log,
    --ground-z overrides it."""
    import json as _json

    p = tmp_path / "sim.tlog"
    synth.write_sim_tlog(p, synth.SynthSpec(duration_s=3.0, rate_hz=500, gcs_messages=False))
    d = an.analyze_file(p, use_cache=False).phases
    assert d["duration_s"]["on_ground"] == 0.0 and d["sources"]["ground_plane_from"].startswith("default")

    def run_json(ground: dict) -> None:
        (tmp_path / "run.json").write_text(_json.dumps({"sim_config": {"config": {"ground": ground}}}))

    run_json({"enabled": True, "height_w_m": 1.0})
    d = an.analyze_file(p, use_cache=False).phases
    assert d["duration_s"]["on_ground"] == pytest.approx(0.76, abs=0.003)
    assert d["sources"]["ground_plane_z_m"] == 1.0
    assert d["sources"]["ground_plane_from"].endswith("run.json (sim_config ground)")
    assert [e["phase"] for e in d["intervals"]] == ["disarmed", "on_ground", "in_air", "in_contact"]
    run_json({"enabled": True, "height_w_m": -100.0})
    assert an.analyze_file(p, use_cache=False).phases["duration_s"]["on_ground"] == 0.0
    d = an.analyze_file(p, an.AnalysisConfig(ground_z_m=1.0), use_cache=False).phases
    assert d["duration_s"]["on_ground"] == pytest.approx(0.76, abs=0.003)
    assert d["sources"]["ground_plane_from"] == "--ground-z"
    run_json({"enabled": False, "height_w_m": 1.0})
    d = an.analyze_file(p, use_cache=False).phases
    assert d["duration_s"]["on_ground"] == 0.0 and d["sources"]["ground_plane_z_m"] is None
