"""One self-contained HTML page of an analysed log: summary, metric tables and the figures (embedded as
base64 PNG, so the page can be mailed or archived on its own)."""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os

from ground.logs.analyze import Analysis

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
.note { color: #666; font-size: 0.9em; } .warn { color: #a40; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.9em; }
details pre { background: #f7f7f7; padding: 1em; overflow-x: auto; font-size: 0.8em; }
"""


def _e(x) -> str:
    return html.escape(str(x))


def _n(x, scale=1.0, fmt="{:.3f}") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return fmt.format(x * scale)


def _table(head: list[str], rows: list[list[str]], left_cols: int = 1) -> str:
    h = "".join(f'<th class="{"l" if i < left_cols else ""}">{_e(c)}</th>' for i, c in enumerate(head))
    body = []
    for r in rows:
        body.append(
            "<tr>" + "".join(f'<td class="{"l" if i < left_cols else ""}">{c}</td>' for i, c in enumerate(r)) + "</tr>"
        )
    return f"<table><tr>{h}</tr>{''.join(body)}</table>"


def _metric_rows(sec: dict, key: str, scale: float) -> list[list[str]]:
    rows = []
    for axis, st in sec["axes"].items():
        w = st.get("window") or {}
        s = st.get("steady_state") or {}
        a = st.get("all") or {}
        rows.append(
            [
                _e(axis),
                _n(w.get("max_abs_" + key), scale),
                _n(w.get("rms_" + key), scale),
                _n(s.get("mean_" + key), scale),
                _n(s.get("rms_" + key), scale),
                _n(a.get("max_abs_" + key), scale),
                _n(a.get("rms_" + key), scale),
            ]
        )
    return rows


def _png_b64(fig) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def render_html(res: Analysis, figures: bool = True) -> str:
    s = res.summary
    P: list[str] = []
    P.append(f"<h1>Flight log report: {_e(s['file'])}</h1>")
    P.append(
        _table(
            ["", ""],
            [
                ["run time", f"{s['duration_s']:.3f} s (from {s['start_s']:.3f} s)"],
                ["wall time", f"{s['wall_duration_s']:.1f} s, start {_e(s.get('wall_start_utc'))}"],
                ["messages", f"{s['messages']} ({s['file_bytes'] / 1e6:.1f} MB)"],
                ["vehicle", _e(s.get("vehicle", "–"))],
                ["modes", _e(", ".join(f"{m['t_s']:.2f} s {m['mode']}" for m in s["modes"][:40]) or "–")],
                [
                    "arming",
                    _e(
                        ", ".join(f"{a['t_s']:.2f} s {'armed' if a['armed'] else 'disarmed'}" for a in s["arming"][:40])
                        or "–"
                    ),
                ],
                ["failsafes", _e("; ".join(f"{f['t_s']:.2f} s {f['text']}" for f in s["failsafes"][:40]) or "none")],
            ],
            left_cols=2,
        )
    )
    from ground.logs.compare import run_report_html  # the run's identity and the paper's values (issue 20)

    P.append(run_report_html(res))
    if res.warnings:
        P.extend(f'<p class="warn">warning: {_e(w)}</p>' for w in res.warnings)

    p = res.phases
    if p:
        P.append("<h2>Flight phases</h2>")
        src = p["sources"]
        P.append(
            f'<p class="note">armed from {_e(src["armed"] or "-")}, contact from {_e(src["contact"] or "-")}, '
            f'height from {_e(src["height"] or "-")} (on the ground below {src["ground_height_m"]:.2f} m); '
            f"boundaries to {p['resolution_s']:.3f} s; whole log.</p>"
        )
        P.append(_table(["phase", "time [s]"], [[_e(k), f"{v:.3f}"] for k, v in p["duration_s"].items()], left_cols=2))
    tr = res.tracking
    if tr:
        P.append("<h2>Position tracking error</h2>")
        P.append(
            f'<p class="note">e = reference - actual ({_e(tr["reference"])} - {_e(tr["actual"])}), '
            f"{_e(tr['frame'])}; window {tr['window_s'][0]:.1f}-{tr['window_s'][1]:.1f} s, steady state "
            f"{tr['steady_state_s'][0]:.1f}-{tr['steady_state_s'][1]:.1f} s. Values in mm.</p>"
        )
        P.append(
            _table(
                ["axis", "e_max", "RMS", "ss mean", "ss RMS", "e_max (all)", "RMS (all)"], _metric_rows(tr, "m", 1000.0)
            )
        )
        if tr.get("note"):
            P.append(f'<p class="note">{_e(tr["note"])}</p>')
    at = res.attitude
    if at:
        P.append("<h2>Attitude error</h2>")
        P.append(
            f'<p class="note">{_e(at["reference"])} - {_e(at["actual"])}, {_e(at["frame"])}; window '
            f"{at['window_s'][0]:.1f}-{at['window_s'][1]:.1f} s, steady state "
            f"{at['steady_state_s'][0]:.1f}-{at['steady_state_s'][1]:.1f} s. Values in degrees.</p>"
        )
        P.append(
            _table(
                ["axis", "e_max", "RMS", "ss mean", "ss RMS", "e_max (all)", "RMS (all)"],
                _metric_rows(at, "rad", 180.0 / math.pi),
            )
        )
    ob = res.observer
    if ob:
        P.append("<h2>Disturbance observer vs truth</h2>")
        P.append(
            f'<p class="note">estimate - truth (lumped disturbance of the design model), {_e(ob["frame"])}; in the '
            f"air and in contact only (not on the ground, not disarmed); error over the window "
            f"{ob['window_s'][0]:.1f}-{ob['window_s'][1]:.1f} s, ss = steady state "
            f"{ob['steady_state_s'][0]:.1f}-{ob['steady_state_s'][1]:.1f} s.</p>"
        )
        rows = []
        for label, key, unit in (("force", "n", "N"), ("torque", "nm", "N m")):
            for axis, st in ob[label]["axes"].items():
                w = st.get("window") or {}
                rows.append(
                    [
                        f"{label} {_e(axis)} [{unit}]",
                        _n(w.get("rms_" + key), fmt="{:.4f}"),
                        _n(w.get("max_abs_" + key), fmt="{:.4f}"),
                        _n(st.get("estimate_ss_mean_" + key), fmt="{:.4f}"),
                        _n(st.get("truth_ss_mean_" + key), fmt="{:.4f}"),
                    ]
                )
        P.append(_table(["", "error RMS", "error max", "estimate ss mean", "truth ss mean"], rows))
    c = res.contact
    if c:
        P.append("<h2>Contact force</h2>")
        rows = [
            ["measured", _e(c["measured"])],
            ["target", _e(c.get("target", "–"))],
            ["first contact", _n(c.get("t_contact_s"), fmt="{:.3f} s")],
            ["time in contact", _n(c.get("time_in_contact_s"), fmt="{:.3f} s")],
            ["peak force in contact (whole log)", _n(c.get("force_peak_in_contact_n"), fmt="{:.3f} N")],
            [
                "peak force in the window {:.1f}-{:.1f} s".format(*c["force_peak_window_s"]),
                _n(c.get("force_peak_n"), fmt="{:.3f} N"),
            ],
            ["loss-of-contact events", _e(c.get("loss_of_contact_events", 0))],
        ]
        w = c.get("after_transient")
        if w and "rms_n" in w:
            rows += [
                [f"force error RMS on [{w['from_s']:.2f}, {w['to_s']:.2f}] s", f"{w['rms_n']:.4f} N"],
                ["force error max", f"{w['max_abs_n']:.4f} N"],
                ["mean force", f"{w['mean_force_n']:.4f} N"],
            ]
        P.append(_table(["", ""], rows, left_cols=2))
    sa = res.saturation
    if sa:
        P.append("<h2>Rotor saturation</h2>")
        P.append(
            _table(
                ["", "time [s]"],
                [["any rotor", f"{sa['any_rotor_s']:.3f} ({100 * sa['fraction']:.2f} %)"]]
                + [[k, f"{v:.3f}"] for k, v in sa["rotor_s"].items()],
            )
        )
    ti = res.timing
    if ti:
        P.append("<h2>Loop timing</h2>")
        P.append(_table(["", ""], [[_e(k), _e(v)] for k, v in ti.items() if k != "gap_list"], left_cols=2))
    if res.unavailable:
        P.append(
            "<h2>Not available in this log</h2><ul>" + "".join(f"<li>{_e(u)}</li>" for u in res.unavailable) + "</ul>"
        )
    if s["statustext"]:
        P.append("<h2>STATUSTEXT</h2>")
        P.append(
            _table(
                ["time [s]", "severity", "text"],
                [
                    [f"{e['t_s']:.3f}", _e(e["severity"].replace("MAV_SEVERITY_", "")), _e(e["text"])]
                    for e in s["statustext"]
                ],
                left_cols=3,
            )
        )
    if figures:
        from ground.logs import plots

        P.append("<h2>Figures</h2>")
        for name, fig in plots.render_all(res).items():
            title = fig._suptitle.get_text() if fig._suptitle is not None else name
            P.append(
                f'<figure><img alt="{_e(name)}" src="data:image/png;base64,{_png_b64(fig)}">'
                f"<figcaption>{_e(title)}</figcaption></figure>"
            )
    P.append(
        "<h2>All metrics (JSON)</h2><details><summary>show</summary><pre>"
        + _e(json.dumps(res.to_dict(), indent=1))
        + "</pre></details>"
    )
    body = "\n".join(P)
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_e(s['file'])} report</title><style>{_CSS}</style></head><body>\n{body}\n</body></html>\n"
    )


def write_report(res: Analysis, out_dir: str, name: str = "report.html") -> str:
    os.makedirs(out_dir, exist_ok=True)
    p = os.path.join(out_dir, name)
    with open(p, "w", encoding="utf-8") as f:
        f.write(render_html(res))
    return p
