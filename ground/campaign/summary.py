"""The campaign's HTML summary: one self-contained page (figures embedded as PNG).

- the pass rate with its 95 % Wilson confidence interval (scipy.stats.binomtest);
- each metric's distribution (histogram, with the pass bounds) and its quantiles;
- each metric's sensitivity to each numeric input: scatter plots and Spearman's rank correlation;
- the worst runs (by their smallest criterion margin, else the first metric), linked to the logs they kept
  and with the command that replays them.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os

import numpy as np

from ground.campaign.spec import CampaignSpec
from ground.campaign.store import RESULTS_CSV, load_table

SUMMARY_HTML = "summary.html"
N_WORST = 10


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a pass rate k/n (scipy.stats.binomtest)."""
    if n == 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def spearman(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Spearman's rank correlation and its p-value over the finite pairs (NaN when undefined)."""
    from scipy.stats import spearmanr

    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return math.nan, math.nan
    r = spearmanr(x[ok], y[ok])
    return float(r.statistic), float(r.pvalue)


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _fmt(v) -> str:
    if isinstance(v, float):
        return "NaN" if not math.isfinite(v) else f"{v:.6g}"
    return html.escape(str(v))


def _numeric_varied(col: list) -> bool:
    return all(isinstance(v, int | float) for v in col) and len(set(col)) > 1


def worst_runs(spec: CampaignSpec, t: dict[str, list], n: int = N_WORST) -> list[int]:
    """Row indices of the n worst runs: failed first, then by smallest criterion margin (or, without
    criteria, by the largest value of the first metric)."""
    rows = range(len(t["run_id"]))

    def badness(i):
        if spec.criteria:
            m = min(c.margin(t[f"m.{c.metric}"][i]) for c in spec.criteria)
            return (t["passed"][i], m)
        first = next(iter(spec.metrics), None)
        v = t[f"m.{first}"][i] if first else 0.0
        return (t["passed"][i], -(v if math.isfinite(v) else math.inf))

    return sorted(rows, key=badness)[:n]


def write_summary(out_dir: str, spec: CampaignSpec, results: str | None = None) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = results or os.path.join(out_dir, RESULTS_CSV)
    t = load_table(results, spec)
    n = len(t["run_id"])
    k = sum(t["passed"])
    lo, hi = wilson_interval(k, n)
    inputs = [q.name for q in spec.quantities if _numeric_varied(t[f"in.{q.name}"])]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>Campaign "
        f"{html.escape(spec.name)}</title><style>body{{font-family:sans-serif;margin:2em;max-width:1200px}}"
        "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}"
        "th{background:#eee}.fail{color:#b00}.pass{color:#070}img{max-width:100%}"
        "code.cmd{white-space:nowrap;font-size:85%}</style></head><body>",
        f"<h1>Campaign {html.escape(spec.name)}</h1>",
        f"<p>{html.escape(spec.kind)} <b>{html.escape(spec.target)}</b>"
        + (f" ({html.escape(spec.variant)})" if spec.kind == "scenario" else "")
        + f", {spec.duration_s:g} s simulated each, sampler {spec.sampler}, seed {spec.seed}; "
        f"{n} runs in <code>{html.escape(os.path.basename(results))}</code>.</p>",
    ]
    crit = ", ".join(f"{c.metric} {'&ge; ' + _fmt(c.min) if c.min is not None else ''}"
                     f"{' and ' if c.min is not None and c.max is not None else ''}"
                     f"{'&le; ' + _fmt(c.max) if c.max is not None else ''}" for c in spec.criteria)  # fmt: skip
    parts.append(
        f"<h2>Pass rate</h2><p id='pass-rate'><b>{k} / {n} = {100.0 * k / n if n else math.nan:.1f} %</b> "
        f"(95 % Wilson interval {100 * lo:.1f} - {100 * hi:.1f} %). A run passes when it completed"
        + (f" and {crit}" if crit else "") + ".</p>"
    )
    ends: dict[str, int] = {}
    for e in t["end"]:
        ends[e] = ends.get(e, 0) + 1
    parts.append("<p>Ends: " + ", ".join(f"{html.escape(e)}: {c}" for e, c in sorted(ends.items())) + "</p>")
    wall = np.array(t["wall_s"], dtype=float)
    if n:
        parts.append(f"<p>Wall time per run: median {np.median(wall):.3f} s, max {np.max(wall):.3f} s.</p>")

    parts.append("<h2>Metrics</h2><table><tr><th>metric</th><th>path</th><th>finite</th><th>min</th><th>median</th>"
                 "<th>mean</th><th>95 %</th><th>max</th></tr>")  # fmt: skip
    for label, path in spec.metrics.items():
        v = np.array(t[f"m.{label}"], dtype=float)
        f = v[np.isfinite(v)]
        q = [np.min(f), np.median(f), np.mean(f), np.quantile(f, 0.95), np.max(f)] if f.size else [math.nan] * 5
        parts.append(f"<tr><th>{html.escape(label)}</th><td><code>{html.escape(path)}</code></td><td>{f.size}</td>"
                     + "".join(f"<td>{_fmt(float(x))}</td>" for x in q) + "</tr>")  # fmt: skip
    parts.append("</table>")
    for label in spec.metrics:
        v = np.array(t[f"m.{label}"], dtype=float)
        f = v[np.isfinite(v)]
        fig, ax = plt.subplots(figsize=(5, 2.6))
        if f.size:
            ax.hist(f, bins=min(40, max(5, int(math.sqrt(f.size)))), color="#4a7ebb")
        for c in spec.criteria:
            if c.metric == label:
                for b in (c.min, c.max):
                    if b is not None:
                        ax.axvline(b, color="#b00", ls="--", lw=1)
        ax.set_title(f"{label}: distribution ({f.size} runs)")
        ax.set_xlabel(spec.metrics[label])
        ax.set_ylabel("runs")
        parts.append(f"<img alt='histogram {html.escape(label)}' src='{_png(fig)}'>")

    if inputs and spec.metrics:
        parts.append("<h2>Sensitivity</h2><p>Spearman's rank correlation of each metric with each input "
                     "(p-value in brackets).</p><table id='spearman'><tr><th>metric \\ input</th>"
                     + "".join(f"<th>{html.escape(x)}</th>" for x in inputs) + "</tr>")  # fmt: skip
        for label in spec.metrics:
            y = np.array(t[f"m.{label}"], dtype=float)
            cells = []
            for x in inputs:
                r, p = spearman(np.array(t[f"in.{x}"], dtype=float), y)
                cells.append(f"<td>{_fmt(r)} ({_fmt(p)})</td>")
            parts.append(f"<tr><th>{html.escape(label)}</th>{''.join(cells)}</tr>")
        parts.append("</table>")
        passed = np.array(t["passed"], dtype=bool)
        for label in spec.metrics:
            y = np.array(t[f"m.{label}"], dtype=float)
            fig, axes = plt.subplots(1, len(inputs), figsize=(3.2 * len(inputs), 2.6), squeeze=False)
            for ax, x in zip(axes[0], inputs, strict=True):
                xv = np.array(t[f"in.{x}"], dtype=float)
                ax.scatter(xv[passed], y[passed], s=6, c="#2a7", label="pass")
                ax.scatter(xv[~passed], y[~passed], s=8, c="#c22", marker="x", label="fail")
                r, _ = spearman(xv, y)
                ax.set_title(f"rho = {_fmt(r)}", fontsize=9)
                ax.set_xlabel(x, fontsize=8)
            axes[0][0].set_ylabel(label, fontsize=8)
            parts.append(f"<img alt='scatter {html.escape(label)}' src='{_png(fig)}'>")

    parts.append("<h2>Worst runs</h2><div style='overflow-x:auto'><table id='worst'>"
                 "<tr><th>run</th><th>passed</th><th>end</th>"
                 + "".join(f"<th>{html.escape(q.name)}</th>" for q in spec.quantities)
                 + "".join(f"<th>{html.escape(m)}</th>" for m in spec.metrics)
                 + "<th>log</th><th>replay</th></tr>")  # fmt: skip
    res_arg = os.path.dirname(results) or "."
    if os.path.isabs(res_arg) and not os.path.relpath(res_arg).startswith(".."):
        res_arg = os.path.relpath(res_arg)
    for i in worst_runs(spec, t):
        rid = t["run_id"][i]
        logd = t["log"][i]
        tlog = os.path.join(logd, "sim.tlog") if logd else ""
        if tlog and os.path.exists(tlog):
            link = f"<a href='{html.escape(os.path.relpath(tlog, out_dir))}'>sim.tlog</a>"
        else:
            link = "not kept"
        cmd = f"ground campaign replay {res_arg} {rid} --log-dir replay-{rid}"
        cls = "pass" if t["passed"][i] else "fail"
        parts.append(f"<tr><td>{rid}</td><td class='{cls}'>{'yes' if t['passed'][i] else 'no'}</td>"
                     f"<td>{html.escape(t['end'][i])}</td>"
                     + "".join(f"<td>{_fmt(t[f'in.{q.name}'][i])}</td>" for q in spec.quantities)
                     + "".join(f"<td>{_fmt(t[f'm.{m}'][i])}</td>" for m in spec.metrics)
                     + f"<td>{link}</td><td><code class='cmd'>{html.escape(cmd)}</code></td></tr>")  # fmt: skip
    parts.append("</table></div></body></html>")
    path = os.path.join(out_dir, SUMMARY_HTML)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(parts))
    return path
