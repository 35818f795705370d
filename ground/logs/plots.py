"""PNG figures of an analysed log, like the paper's (matplotlib, Agg backend, no display needed).

Each `fig_*` function takes an `Analysis` (its `series`) and returns a matplotlib Figure, or None when the
log lacks the data. Long logs are decimated for plotting (min/max per bucket, so peaks survive).
Frames as in the metrics: world NWU (x north, y west, z up), paper Euler angles.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
# Agg draws a line in pieces of this many vertices. The min/max envelope of a signal that oscillates faster
# than a bucket is a zigzag from its minimum to its maximum and back, each segment across the whole axis:
# drawn as one path, Agg's memory for it grows with how much of the axis the zigzag covers, so that the
# figures of a four-hour log took 14 % more memory than those of a one-hour log (issue 23). In pieces, that
# memory is bounded by one piece; the image is the same but for the joins of the pieces.
matplotlib.rcParams["agg.path.chunksize"] = 1000

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ground.logs.analyze import Analysis  # noqa: E402
from ground.logs.decimate import envelope_indices  # noqa: E402
from protocol import ids  # noqa: E402

MAX_POINTS = 4000  # per line
DPI = 110
_AXIS_COLORS = ("tab:blue", "tab:orange", "tab:green")


def decimate(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS):
    """(t, y) with at most about max_points samples: the min/max envelope of each column of y
    (ground.logs.decimate), so that the peaks survive."""
    idx = envelope_indices([y], max_points)
    return t[idx], y[idx]


def _finish(fig, title: str):
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig_trajectory_3d(res: Analysis):
    tr = res.series.get("tracking")
    pos = res.series.get("position")
    if tr is None and pos is None:
        return None
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(111, projection="3d")
    if tr is not None:
        t, r = decimate(tr["t"], tr["ref_nwu"])
        ax.plot(r[:, 0], r[:, 1], r[:, 2], "k--", lw=1.2, label="reference")
        t, a = decimate(tr["t"], tr["act_nwu"])
    else:
        t, a = decimate(pos["t"], pos["act_nwu"])
    ax.plot(a[:, 0], a[:, 1], a[:, 2], color="tab:red", lw=1.0, label="actual")
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y west [m]")
    ax.set_zlabel("z up [m]")
    ax.legend(loc="upper left")
    return _finish(fig, "3-D trajectory (world NWU, whole log)")


def fig_position_errors(res: Analysis):
    tr = res.series.get("tracking")
    if tr is None:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("x", "y", "z"), strict=True)):
        t, e = decimate(tr["t"], tr["e_nwu"][:, i] * 1000.0)
        ax.plot(t, e, color=_AXIS_COLORS[i], lw=0.9)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"e_{name} [mm]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    src = f"{res.tracking['reference']} - {res.tracking['actual']}" if res.tracking else ""
    return _finish(fig, f"Position tracking error e = reference - actual\n({src}, whole log)")


def fig_attitude_errors(res: Analysis):
    at = res.series.get("attitude")
    if at is None:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("roll", "pitch", "yaw"), strict=True)):
        t, e = decimate(at["t"], np.degrees(at["e"][:, i]))
        ax.plot(t, e, color=_AXIS_COLORS[i], lw=0.9)
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_ylabel(f"e_{name} [deg]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return _finish(fig, "Attitude error e = reference - actual\n(paper Euler angles, whole log)")


def fig_observer(res: Analysis):
    f = res.series.get("observer_force")
    m = res.series.get("observer_torque")
    if f is None or m is None:
        return None
    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    for col, (s, names, unit, label) in enumerate(
        ((f, ("x", "y", "z"), "N", "f"), (m, ("roll", "pitch", "yaw"), "N m", "tau"))
    ):
        for i, name in enumerate(names):
            ax = axes[i, col]
            t, tru = decimate(s["t"], s["truth"][:, i])
            ax.plot(t, tru, "k--", lw=1.2, label="truth (lumped)")
            t, est = decimate(s["t"], s["est"][:, i])
            ax.plot(t, est, color=_AXIS_COLORS[i], lw=0.9, label="DOB estimate")
            ax.set_ylabel(f"{label}_{name} [{unit}]")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.legend(loc="best", fontsize=8)
        axes[-1, col].set_xlabel("time [s]")
    return _finish(fig, "Disturbance observer estimate vs truth\n(paper Fig. 7; force NWU, torque FLU; whole log)")


def fig_contact_force(res: Analysis):
    c = res.series.get("contact")
    if c is None:
        return None
    fig, ax = plt.subplots(figsize=(8, 4))
    t, f = decimate(c["t"], c["force"])
    ax.plot(t, f, color="tab:red", lw=0.9, label="measured normal force")
    if c.get("target") is not None:
        tt, ft = decimate(c["t"], np.nan_to_num(c["target"], nan=0.0))
        ax.plot(tt, ft, "k--", lw=1.2, label="desired force")
    inc = c["in_contact"]
    if inc.any():
        ti, ii = decimate(c["t"], inc.astype(float))
        ax.fill_between(
            ti,
            0,
            1,
            where=ii > 0.5,
            transform=ax.get_xaxis_transform(),
            color="tab:green",
            alpha=0.08,
            label="in contact",
        )
    cs = res.contact or {}
    if cs.get("t_contact_s") is not None and cs.get("after_transient"):
        ax.axvline(cs["after_transient"]["from_s"], color="0.5", lw=0.8, ls=":", label="metrics start")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _finish(fig, "Desired vs actual contact force (paper Fig. 11, whole log)")


def fig_joints(res: Analysis):
    j = res.series.get("joints")
    if j is None:
        return None
    fig, ax = plt.subplots(figsize=(8, 3.8))
    for i in range(j["q"].shape[1]):
        t, q = decimate(j["t"], np.degrees(j["q"][:, i].astype(np.float64)))
        ax.plot(t, q, lw=0.9, label=f"q{i + 1}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("joint angle [deg]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    return _finish(fig, "Arm joint angles\n(0 = straight down, positive toward forward; whole log)")


def fig_rotors(res: Analysis):
    r = res.series.get("rotors")
    if r is None:
        return None
    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(4):
        t, w = decimate(r["t"], r["omega"][:, i].astype(np.float64))
        ax.plot(t, w, lw=0.8, label=f"rotor {i + 1}")
    ax.axhline(ids.ROTOR_OMEGA_MAX_RAD_S, color="k", ls=":", lw=0.8, label="speed limits")
    ax.axhline(100.0, color="k", ls=":", lw=0.8)
    sat = res.series.get("saturation")
    if sat is not None and sat["any"].any():
        ts, ss = decimate(sat["t"], sat["any"].astype(float))
        ax.fill_between(
            ts, 0, 1, where=ss > 0.5, transform=ax.get_xaxis_transform(), color="tab:red", alpha=0.1, label="saturated"
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rotor speed command [rad/s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=2)
    return _finish(fig, "Rotor speed commands\n(HIL_ACTUATOR_CONTROLS x 1100 rad/s, whole log)")


FIGURES = (
    ("trajectory_3d", fig_trajectory_3d),
    ("position_errors", fig_position_errors),
    ("attitude_errors", fig_attitude_errors),
    ("observer", fig_observer),
    ("contact_force", fig_contact_force),
    ("joint_angles", fig_joints),
    ("rotor_speeds", fig_rotors),
)


def render_all(res: Analysis) -> dict[str, object]:
    """name -> Figure for every figure the log has data for."""
    out = {}
    for name, fn in FIGURES:
        fig = fn(res)
        if fig is not None:
            out[name] = fig
    return out


def write_all(res: Analysis, out_dir: str) -> list[str]:
    """Write <out_dir>/<name>.png for every figure the log supports; returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, fn in FIGURES:
        fig = fn(res)
        if fig is None:
            continue
        p = os.path.join(out_dir, f"{name}.png")
        fig.savefig(p, dpi=DPI)
        plt.close(fig)
        paths.append(p)
    return paths
