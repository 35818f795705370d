"""Figures that compare runs, the report's run section, the view's geometry and its resampled track."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import matplotlib.pyplot as plt
import numpy as np

from ground.logs import compare, paper
from ground.logs.analyze import analyze_file
from ground.view.geometry import Geometry, arm_points_b_m, geometry_for_log
from ground.view.track import (
    _prune,
    load_cached_track,
    read_companion,
    read_view_log,
    save_cached_track,
    track_from_log,
)
from tests.system.procs import ROOT, env


def _ground(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ground", *args], cwd=ROOT, env=env(), capture_output=True,
                          text=True, timeout=300)


def test_plot_overlays_runs_in_png_svg_pdf_with_captions_from_run_json(recorded_run, recorded_ntsm_run, tmp_path):
    out = tmp_path / "figs"
    r = _ground("log", "plot", str(recorded_run), str(recorded_ntsm_run), "--out", str(out),
                "--format", "png", "--format", "svg", "--format", "pdf")
    assert r.returncode == 0, r.stderr
    for name in ("trajectory_3d", "position_errors", "observer_force", "contact_force"):
        assert (out / f"compare_{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / f"compare_{name}.pdf").read_bytes()[:5] == b"%PDF-"
        svg = (out / f"compare_{name}.svg").read_text()
        assert "<svg" in svg
    # matplotlib writes SVG text as glyph paths: check the caption through the figure's own text instead
    infos = [compare.run_info(recorded_run), compare.run_info(recorded_ntsm_run)]
    cap = compare.caption(infos)
    assert "A: scenario paper-sim3; seed 0; DOB_EN=63" in cap, cap
    assert "B: scenario paper-sim3; seed 0; DOB_EN=0" in cap, cap
    assert infos[1].changed == ["DOB_EN=0"] and infos[0].changed == []
    assert infos[0].commit == json.loads((recorded_run.parent / "run.json").read_text())["versions"]["git"]
    assert infos[0].label == "paper-sim3, NTSM+DOB, seed 0" and infos[1].label == "paper-sim3, NTSM, seed 0"
    # one run: the single-run figures, titled with the run's description
    r = _ground("log", "plot", str(recorded_ntsm_run), "--out", str(tmp_path / "one"), "--format", "svg")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "one" / "trajectory_3d.svg").exists() and not (tmp_path / "one" / "trajectory_3d.png").exists()
    r = _ground("log", "plot", str(recorded_run), str(tmp_path / "missing.tlog"), "--out", str(tmp_path / "x"))
    assert r.returncode == 6 and "missing.tlog" in r.stderr and "Traceback" not in r.stderr


def test_3d_axes_keep_equal_aspect():
    fig = plt.figure()
    ax = fig.add_subplot(111, projection="3d")
    pts = np.array([[0.0, 0.0, 2.0], [1.0, 0.002, 2.001]])  # a metre north, 2 mm west, 1 mm up
    compare.equal_aspect_3d(ax, pts)
    spans = [np.diff(lim)[0] for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    assert np.allclose(spans, spans[0]) and math.isclose(spans[0], 1.0)
    assert tuple(ax.get_box_aspect()) == (1.0, 1.0, 1.0) or np.allclose(ax.get_box_aspect() / ax.get_box_aspect()[0], 1)
    plt.close(fig)


def test_report_names_the_run_and_compares_with_the_paper(recorded_ntsm_run, tmp_path):
    r = _ground("log", "report", str(recorded_ntsm_run), "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "report.html").read_text()
    assert "<h2>Run</h2>" in page and "paper-sim3" in page and "DOB_EN=0" in page
    commit = json.loads((recorded_ntsm_run.parent / "run.json").read_text())["versions"]["git"]
    assert commit in page
    assert "Against the paper (paper-sim3, NTSM)" in page
    ours = paper.metrics_from_analysis(analyze_file(recorded_ntsm_run, keep_series=False))
    rows = paper.comparison("paper-sim3", "NTSM", ours)
    frms = next(x for x in rows if x["metric"] == "force_rms_err")
    assert frms["spec"] == paper.SPEC_REFERENCE["sim3"]["NTSM"]["force_rms_err_n"]
    assert f"<td>{frms['ours']:.3f}</td><td>-</td><td>{frms['spec']:.3f}</td>" in page
    assert paper.comparison("hover", "NTSM", ours) is None


def test_arm_points_agree_with_the_flight_stack_and_simulator_kinematics():
    from flightstack.control.ik import fk
    from sitl.arm import kinematics

    g = Geometry()
    L1, L2 = g.link_length_m
    arm = (L1, L2, 0.25, 0.15, *g.mount_b_m)
    rng = np.random.default_rng(3)
    q = rng.uniform(-2.5, 2.5, size=(20, 2))
    pts = arm_points_b_m(q, g)
    for i in range(20):
        nx, ny = fk(q[i, 0], q[i, 1], L1, L2)  # frame A: x_A = -z_B (down), y_A = x_B (forward)
        r0 = np.array(g.mount_b_m)
        assert np.allclose(pts[i, 2], r0 + np.array([ny, 0.0, -nx]), atol=1e-12)
        r_tip = kinematics(q[i, 0], q[i, 1], 0.0, 0.0, 0.0, 0.0, arm)[2]
        assert np.allclose(pts[i, 2], r_tip, atol=1e-12)


def test_track_holds_the_last_value_and_reads_the_runs_geometry(recorded_run, tmp_path):
    logd = read_view_log(recorded_run)
    tr = track_from_log(logd, companion=read_companion(recorded_run), max_samples=500)
    # 8 s at the view's 50 Hz: under the 500-sample cap; a smaller cap lowers the rate
    assert len(tr) == 400 and tr.sources["pose"] == "ODOMETRY" and tr.sources.get("events") == "gcs.tlog"
    assert len(track_from_log(logd, max_samples=100)) == 100
    odo = logd["ODOMETRY"]
    t_odo = logd.time_s("ODOMETRY") - (logd.time_s("ODOMETRY")[0] - tr.t_s[0])
    for i in (0, 137, 399):
        k = np.searchsorted(t_odo, tr.t_s[i], side="right") - 1  # the last record at or before the sample
        assert np.allclose(tr.pos_w_m[i], [odo["x"][k], -odo["y"][k], -odo["z"][k]])
    assert "AUTO.TRAJECTORY" in tr.mode_names and tr.armed[-1]
    assert any(label == "contact" for _, label in tr.events)
    # the cache gives the same track back, and none for a file that changed since
    cache = tmp_path / "cache"
    os.environ["XDG_CACHE_HOME"] = str(cache)
    try:
        save_cached_track(recorded_run, tr, 500)
        back = load_cached_track(recorded_run, 500)
        assert back is not None and back.events == tr.events and back.mode_names == tr.mode_names
        assert all(np.array_equal(getattr(back, k), getattr(tr, k)) for k in ("t_s", "pos_w_m", "quat_w_b", "armed"))
        assert load_cached_track(recorded_run, 400) is None
        copy = tmp_path / "sim.tlog"
        copy.write_bytes(recorded_run.read_bytes())
        assert load_cached_track(copy, 500) is None
        save_cached_track(copy, tr, 500)
        assert len(list((cache / "aerial-manipulator" / "view").glob("*.npz"))) == 2
        _prune(str(cache / "aerial-manipulator" / "view"), keep=1)  # the oldest goes
        assert load_cached_track(copy, 500) is not None and load_cached_track(recorded_run, 500) is None
    finally:
        del os.environ["XDG_CACHE_HOME"]
    g = geometry_for_log(recorded_run)
    cfg = json.loads((recorded_run.parent / "sim_config.json").read_text())["config"]
    assert g.plane_point_w_m == tuple(cfg["contact"]["plane_point_w_m"])
    assert g.ground_height_w_m == cfg["ground"]["height_w_m"]
