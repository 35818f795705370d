"""Figures that compare runs (`ground log plot A B ...`), as the paper compares NTSM with NTSM+DOB (Figs. 5-11):
each figure overlays every run, one colour per run, and its caption names each run's scenario, seed and key
parameters from the run.json beside its log. Output as PNG, SVG and/or PDF. 3-D plots keep equal aspect (a
millimetre wobble stays a millimetre, not a loop).

`run_info` reads run.json (written by scripts/start_sitl.sh): scenario, seed, commit, and what was changed from
the defaults (--param, --params file, --sim-set, --sim-config file), plus the observer switch DOB_EN from the
run's flight parameters.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ground.logs.plots import DPI, decimate  # noqa: E402

log = logging.getLogger(__name__)

FORMATS = ("png", "svg", "pdf")
KEY_PARAMS = ("DOB_EN",)
_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive")


@dataclass
class RunInfo:
    path: str
    name: str  # the run's folder name
    scenario: str | None = None
    seed: int | None = None
    commit: str | None = None
    changed: list[str] = field(default_factory=list)  # NAME=VALUE changed from the defaults
    key_params: dict[str, float] = field(default_factory=dict)
    flight_params: dict = field(default_factory=dict)
    has_run_json: bool = False

    @property
    def label(self) -> str:
        """Short legend label: scenario, controller variant, seed."""
        from ground.logs.paper import variant_of  # noqa: PLC0415

        parts = [self.scenario or self.name]
        if self.flight_params:
            parts.append(variant_of(self.flight_params))
        if self.seed is not None:
            parts.append(f"seed {self.seed}")
        return ", ".join(parts)

    def describe(self) -> str:
        """One line: scenario, seed, key and changed parameters, commit."""
        out = [f"scenario {self.scenario or '-'}", f"seed {self.seed if self.seed is not None else '-'}"]
        out += [f"{k}={_num(v)}" for k, v in self.key_params.items()]
        ch = [c for c in self.changed if c.split("=")[0] not in self.key_params]
        out.append("changed: " + (", ".join(ch) if ch else "none"))
        if self.commit:
            out.append(f"commit {self.commit[:10]}")
        if not self.has_run_json:
            out.append("(no run.json)")
        return "; ".join(out)


def _num(v) -> str:
    return f"{v:g}" if isinstance(v, int | float) else str(v)


def run_info(tlog_path: str | os.PathLike) -> RunInfo:
    p = os.path.abspath(tlog_path)
    d = os.path.dirname(p)
    info = RunInfo(path=p, name=os.path.basename(d) or os.path.basename(p))
    try:
        with open(os.path.join(d, "run.json")) as f:
            run = json.load(f)
    except (OSError, ValueError):
        return info
    if not isinstance(run, dict):
        return info
    info.has_run_json = True
    info.scenario = run.get("scenario") or (f"mission {os.path.basename(run['mission'])}" if run.get("mission")
                                            else None)
    info.seed = run.get("seed")
    info.commit = (run.get("versions") or {}).get("git")
    info.changed = [str(x) for x in (run.get("param_set") or [])] + [f"sim {x}" for x in (run.get("sim_set") or [])]
    if run.get("params_file"):
        info.changed.append(f"params file {run['params_file']}")
    if run.get("sim_config_file"):
        info.changed.append(f"sim config {run['sim_config_file']}")
    fp = run.get("flight_params")
    if not isinstance(fp, dict):
        try:
            with open(os.path.join(d, "params.json")) as f:
                fp = json.load(f)
        except (OSError, ValueError):
            fp = {}
    info.flight_params = fp if isinstance(fp, dict) else {}
    info.key_params = {k: info.flight_params[k] for k in KEY_PARAMS if k in info.flight_params}
    return info


def caption(infos: list[RunInfo]) -> str:
    return "\n".join(f"{chr(65 + i) if len(infos) > 1 else 'run'}: {r.describe()}" for i, r in enumerate(infos))


def equal_aspect_3d(ax, pts: np.ndarray) -> None:
    """Same scale on x, y and z of a 3-D axis, around the points' bounding box (at least 1 cm wide)."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = (lo + hi) / 2.0
    r = max(float(np.max(hi - lo)) / 2.0, 0.005)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def _finish(fig, title: str, infos: list[RunInfo]):
    fig.suptitle(title)
    cap = caption(infos)
    n = cap.count("\n") + 1
    fig.tight_layout(rect=(0, 0.035 * n + 0.02, 1, 1))
    fig.text(0.01, 0.01, cap, fontsize=7, va="bottom", ha="left", family="monospace")
    return fig


def _legend_name(i: int, r: RunInfo, n: int) -> str:
    return f"{chr(65 + i)}: {r.label}" if n > 1 else r.label


def fig_trajectory_3d(runs, infos):
    fig = plt.figure(figsize=(7.5, 7))
    ax = fig.add_subplot(111, projection="3d")
    pts = []
    drew_ref = False
    for i, (res, r) in enumerate(zip(runs, infos, strict=True)):
        tr = res.series.get("tracking")
        if tr is None:
            continue
        if not drew_ref:
            _, ref = decimate(tr["t"], tr["ref_nwu"])
            ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1.2, label="reference")
            pts.append(ref)
            drew_ref = True
        _, a = decimate(tr["t"], tr["act_nwu"])
        ax.plot(a[:, 0], a[:, 1], a[:, 2], color=_COLORS[i % len(_COLORS)], lw=1.0,
                label=_legend_name(i, r, len(infos)))
        pts.append(a)
    if not pts:
        plt.close(fig)
        return None
    equal_aspect_3d(ax, np.concatenate(pts))
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y west [m]")
    ax.set_zlabel("z up [m]")
    ax.legend(loc="upper left", fontsize=8)
    return _finish(fig, "3-D trajectory, world NWU, equal axes (paper Fig. 5)", infos)


def _overlay_axes(runs, infos, key, field_name, names, scale, unit, title, truth_field=None):
    have = [(i, res) for i, res in enumerate(runs) if res.series.get(key) is not None]
    if not have:
        return None
    fig, axes = plt.subplots(len(names), 1, figsize=(8.5, 2.1 * len(names) + 1.2), sharex=True, squeeze=False)
    for k, name in enumerate(names):
        ax = axes[k, 0]
        for n_drawn, (i, res) in enumerate(have):
            s = res.series[key]
            if truth_field is not None and n_drawn == 0:
                t, tru = decimate(s["t"], np.asarray(s[truth_field][:, k], dtype=np.float64) * scale)
                ax.plot(t, tru, "k--", lw=1.1, label="truth (lumped, run A)" if len(infos) > 1 else "truth")
            t, y = decimate(s["t"], np.asarray(s[field_name][:, k], dtype=np.float64) * scale)
            ax.plot(t, y, color=_COLORS[i % len(_COLORS)], lw=0.9, label=_legend_name(i, infos[i], len(infos)))
        ax.axhline(0.0, color="0.6", lw=0.5)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel("time [s]")
    return _finish(fig, title, infos)


def fig_position_errors(runs, infos):
    return _overlay_axes(runs, infos, "tracking", "e_nwu", ("e_x", "e_y", "e_z"), 1000.0, "mm",
                         "Position tracking error e = reference - actual, world NWU (paper Figs. 6, 8, 10)")


def fig_attitude_errors(runs, infos):
    return _overlay_axes(runs, infos, "attitude", "e", ("e_roll", "e_pitch", "e_yaw"), 180.0 / np.pi, "deg",
                         "Attitude error e = reference - actual (paper Euler angles)")


def fig_observer_force(runs, infos):
    return _overlay_axes(runs, infos, "observer_force", "est", ("f_x", "f_y", "f_z"), 1.0, "N",
                         "DOB force estimate vs truth, world NWU (paper Figs. 7, 9)", truth_field="truth")


def fig_contact_force(runs, infos):
    have = [(i, res) for i, res in enumerate(runs) if res.series.get("contact") is not None]
    if not have:
        return None
    fig, ax = plt.subplots(figsize=(8.5, 4.4))
    for n_drawn, (i, res) in enumerate(have):
        c = res.series["contact"]
        if n_drawn == 0 and c.get("target") is not None:
            tt, ft = decimate(c["t"], np.nan_to_num(np.asarray(c["target"], dtype=np.float64), nan=0.0))
            ax.plot(tt, ft, "k--", lw=1.2, label="desired force")
        t, f = decimate(c["t"], np.asarray(c["force"], dtype=np.float64))
        ax.plot(t, f, color=_COLORS[i % len(_COLORS)], lw=0.9, label=_legend_name(i, infos[i], len(infos)))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("normal force [N]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _finish(fig, "Desired vs actual contact force (paper Fig. 11)", infos)


FIGURES = (
    ("trajectory_3d", fig_trajectory_3d),
    ("position_errors", fig_position_errors),
    ("attitude_errors", fig_attitude_errors),
    ("observer_force", fig_observer_force),
    ("contact_force", fig_contact_force),
)


def write_overlays(runs, infos: list[RunInfo], out_dir: str, formats=("png",)) -> list[str]:
    """Write <out_dir>/compare_<name>.<fmt> for each figure that some run has data for; returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, fn in FIGURES:
        fig = fn(runs, infos)
        if fig is None:
            continue
        paths += _save(fig, os.path.join(out_dir, f"compare_{name}"), formats)
    return paths


def write_single(res, info: RunInfo, out_dir: str, formats=("png",)) -> list[str]:
    """The single-run figures of ground.logs.plots, titled with the run's description, 3-D axes made equal,
    in each format; returns the paths."""
    from ground.logs import plots  # noqa: PLC0415

    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name, fig in plots.render_all(res).items():
        for ax in fig.axes:
            if getattr(ax, "name", "") == "3d":
                pts = [np.column_stack(ln.get_data_3d()) for ln in ax.get_lines()]
                if pts:
                    equal_aspect_3d(ax, np.concatenate(pts))
        st = fig._suptitle.get_text() if fig._suptitle is not None else name
        fig.suptitle(f"{st}\n{info.describe()}", fontsize=9)
        fig.tight_layout()
        paths += _save(fig, os.path.join(out_dir, name), formats)
    return paths


def _save(fig, stem: str, formats) -> list[str]:
    """Write `fig` as stem.FMT for each format, close it; returns the paths."""
    paths = []
    for fmt in formats:
        p = f"{stem}.{fmt}"
        fig.savefig(p, dpi=DPI, format=fmt)
        paths.append(p)
    plt.close(fig)
    return paths


def run_report_html(res) -> str:
    """The report's "Run" section: what run this is (scenario, seed, parameters changed from the defaults,
    commit) and, for one of the paper's scenarios, its metrics beside the paper's table and the spec's
    reference values (ground.logs.paper)."""
    import html  # noqa: PLC0415
    import math  # noqa: PLC0415

    from ground.logs import paper  # noqa: PLC0415

    e = html.escape
    info = run_info(res.path)
    rows = [
        ("run", info.name),
        ("scenario", info.scenario or "-"),
        ("seed", "-" if info.seed is None else str(info.seed)),
        ("controller", paper.variant_of(info.flight_params) if info.flight_params else "-"),
        ("key parameters", ", ".join(f"{k}={_num(v)}" for k, v in info.key_params.items()) or "-"),
        ("changed from the defaults", ", ".join(info.changed) or "none"),
        ("commit", info.commit or "-"),
    ]
    if not info.has_run_json:
        rows.append(("note", "no run.json beside the log: the run is not identified"))
    out = ["<h2>Run</h2><table>"]
    out += [f"<tr><td>{e(k)}</td><td>{e(v)}</td></tr>" for k, v in rows]
    out.append("</table>")
    cmp_rows = paper.comparison(info.scenario, paper.variant_of(info.flight_params), paper.metrics_from_analysis(res))
    if cmp_rows is not None:

        def f(v):
            return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3f}"

        out.append(f"<h2>Against the paper ({e(info.scenario)}, {e(paper.variant_of(info.flight_params))})</h2>")
        out.append("<table><tr><th>metric</th><th>unit</th><th>this run</th><th>paper</th><th>spec reference</th>"
                   "</tr>")
        out += [f"<tr><td>{e(r['metric'])}</td><td>{r['unit']}</td><td>{f(r['ours'])}</td><td>{f(r['paper'])}</td>"
                f"<td>{f(r['spec'])}</td></tr>" for r in cmp_rows]
        out.append("</table><p>e = reference - actual; max and RMS on 0-20 s, ez_ss the mean e_z over the last 5 s; "
                   "force errors on [first contact + 2 s, 20 s] (paper-spec sections 10-11).</p>")
    return "\n".join(out)
