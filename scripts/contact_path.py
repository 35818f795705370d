#!/usr/bin/env python3
"""The tool tip's path on the contact plane during a contact task's slide, from a run's sim.tlog (with its
gcs.tlog beside it for the task's state, and its run.json for the plane): what `ground log analyze` does not
give (it reports the body's tracking and the force).

    .venv/bin/python scripts/contact_path.py logs/<run>/sim.tlog [--json]

The tip is the arm's forward kinematics (ground.view.geometry) on the logged pose (ODOMETRY) and joints
(JOINT_STATE), in world NWU, at the view's sample rate (50 Hz). In the SLIDE state (CONTACT_STATUS of
gcs.tlog) it reports, after the first `--settle` seconds of the slide:
- cross-track: the tip's distance from the straight path on the plane (the line through the tip at the start of
  the slide along the slide's direction, both in the plane; the component along the normal is left out: that is
  the penetration F / k_e, 10 mm at 5 N and 500 N/m, which the force loop sets), RMS and max, mm;
- along-track: the tip's progress minus the reference's (CONTROLLER_STATUS.pos_ref, the body's reference, which
  the tip follows 1:1 when the arm holds still relative to the body), RMS and max, mm;
- the force error F - F_d in the same window, RMS and max, N;
and the same force error over the hold before the slide (ENGAGE, after `--settle`).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ground.view.geometry import Geometry, arm_points_b_m  # noqa: E402
from ground.view.track import read_companion, read_view_log, track_from_log  # noqa: E402
from protocol.mav import dialect  # noqa: E402


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (n, 3) by unit quaternions q (n, 4) = (w, x, y, z)."""
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _window_stats(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"rms": math.nan, "max": math.nan, "n": 0}
    return {"rms": float(np.sqrt(np.mean(x * x))), "max": float(np.max(np.abs(x))), "n": int(x.size)}


def analyse(sim_tlog: str, settle_s: float) -> dict:
    logd = read_view_log(sim_tlog)
    tr = track_from_log(logd, companion=read_companion(sim_tlog))
    run = json.loads((pathlib.Path(sim_tlog).parent / "run.json").read_text())
    cfg = run["sim_config"]["config"]
    c = cfg["contact"]
    n = np.asarray(c["plane_normal_w"], dtype=float)
    n /= np.linalg.norm(n)
    geom = Geometry(mount_b_m=tuple(cfg["arm"]["mount_b_m"]),
                    link_length_m=tuple(cfg["arm"]["link_length_m"]))  # fmt: skip
    tip_b = arm_points_b_m(tr.q_rad, geom)[:, 2, :]
    tip_w = tr.pos_w_m + _rotate(tr.quat_w_b, tip_b)
    st = tr.contact_state
    out: dict = {"log": sim_tlog, "plane_normal_w": n.tolist(), "settle_s": settle_s}
    for name, code in (("hold", dialect.AM_CONTACT_STATE_ENGAGE), ("slide", dialect.AM_CONTACT_STATE_SLIDE)):
        idx = np.flatnonzero(st == code)
        if idx.size == 0:
            out[name] = None
            continue
        t0, t1 = tr.t_s[idx[0]], tr.t_s[idx[-1]]
        w = idx[tr.t_s[idx] >= t0 + settle_s]
        part = {"t_start_s": float(t0), "t_end_s": float(t1), "window_s": [float(t0 + settle_s), float(t1)],
                "force_err_n": _window_stats(tr.normal_force_n[w] - tr.force_target_n[w])}  # fmt: skip
        if name == "slide" and w.size > 1:
            ref = tr.pos_ref_w_m
            d = ref[idx[-1]] - ref[idx[0]]
            d -= np.dot(d, n) * n
            d /= max(np.linalg.norm(d), 1e-9)
            rel = tip_w[w] - tip_w[idx[0]]
            rel -= np.outer(rel @ n, n)  # in the plane
            along = rel @ d
            cross = rel - np.outer(along, d)
            ref_along = (ref[w] - ref[idx[0]]) @ d
            part["cross_track_mm"] = _window_stats(1e3 * np.linalg.norm(cross, axis=1))
            part["along_track_mm"] = _window_stats(1e3 * (along - ref_along))
            part["slid_m"] = float(along[-1])
        out[name] = part
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sim_tlog")
    ap.add_argument("--settle", type=float, default=2.0, metavar="S",
                    help="leave out the first S seconds of the hold and of the slide (default 2)")  # fmt: skip
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    r = analyse(a.sim_tlog, a.settle)
    if a.json:
        print(json.dumps(r, indent=2))
        return 0
    for name in ("hold", "slide"):
        p = r[name]
        if p is None:
            print(f"{name}: not in the log")
            continue
        f = p["force_err_n"]
        line = (f"{name} {p['t_start_s']:.2f}-{p['t_end_s']:.2f} s, window {p['window_s'][0]:.2f}-"
                f"{p['window_s'][1]:.2f} s: force error RMS {f['rms']:.3f} N, max {f['max']:.3f} N")  # fmt: skip
        if "cross_track_mm" in p:
            ct, at = p["cross_track_mm"], p["along_track_mm"]
            line += (f"; tip cross-track RMS {ct['rms']:.2f} mm, max {ct['max']:.2f} mm; along-track vs the "
                     f"reference RMS {at['rms']:.2f} mm, max {at['max']:.2f} mm; slid {p['slid_m']:.3f} m")  # fmt: skip
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
