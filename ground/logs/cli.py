"""`ground log analyze|plot|report`: command functions and their argparse wiring.

The ground CLI hooks this in with `add_log_parser(subparsers)`; after `parse_args()`, `args.func(args)`
runs the command and returns the exit code. `python -m ground.logs analyze FILE` works on its own.

Exit codes: 0 done; 1 bad input (missing file, a directory, an empty file, not a .tlog) or an output
directory that cannot be written; 2 usage (argparse); 3 the log's last record is truncated (the results are
still printed; --allow-truncated makes this 0). Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from typing import TYPE_CHECKING

from ground.logs.errors import TlogError, check_path

if TYPE_CHECKING:  # the heavy modules (numba, the generated dialect) load only once the input checks out
    from ground.logs.analyze import Analysis, AnalysisConfig

log = logging.getLogger(__name__)

EXIT_OK = 0
EXIT_BAD_INPUT = 1
EXIT_TRUNCATED = 3
EXIT_INTERNAL = 70

PROG = "ground log"


def _err(msg: str) -> None:
    print(f"{PROG}: error: {msg}", file=sys.stderr)


def _warn(msg: str) -> None:
    print(f"{PROG}: warning: {msg}", file=sys.stderr)


def _config(args: argparse.Namespace | None) -> AnalysisConfig:
    from ground.logs.analyze import AnalysisConfig

    if args is None:
        return AnalysisConfig()
    return AnalysisConfig(
        window_s=tuple(args.window) if getattr(args, "window", None) else (0.0, 20.0),
        steady_state_s=getattr(args, "steady_state", 5.0),
        force_settle_s=getattr(args, "force_settle", 2.0),
        force_target_n=getattr(args, "force_target", None),
        contact_loss_min_s=getattr(args, "contact_loss_min", 0.0),
        step_us=getattr(args, "step_us", None),
    )


def _load(path: str, args: argparse.Namespace | None, keep_series: bool = True) -> Analysis:
    check_path(path)
    from ground.logs.analyze import analyze_file

    return analyze_file(path, _config(args), keep_series=keep_series)


def _guard(fn):
    """Run a command body; turn every failure into one line on stderr and an exit code."""

    def wrapper(*a, **k) -> int:
        try:
            return fn(*a, **k)
        except BrokenPipeError:  # e.g. `ground log analyze FILE | head`
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return EXIT_OK
        except TlogError as e:
            _err(str(e))
            return EXIT_BAD_INPUT
        except (OSError, ValueError) as e:
            _err(f"{type(e).__name__}: {e}")
            return EXIT_BAD_INPUT
        except KeyboardInterrupt:
            _err("interrupted")
            return 130
        except Exception as e:  # noqa: BLE001 - the CLI never shows a traceback
            log.debug("internal error", exc_info=True)
            _err(f"internal error: {type(e).__name__}: {e}")
            return EXIT_INTERNAL

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    return wrapper


def _exit_for(res: Analysis, allow_truncated: bool) -> int:
    st = res.reader
    if st.get("truncated_bytes"):
        msg = (
            f"{res.path}: truncated: last record incomplete ({st['truncated_bytes']} bytes ignored); "
            f"analysed the {st['records']} complete records"
        )
        if allow_truncated:
            _warn(msg)
            return EXIT_OK
        _err(msg)
        return EXIT_TRUNCATED
    return EXIT_OK


# ----------------------------------------------------------------------------------------------------
# text output


def _f(x, scale=1.0, fmt="{:.2f}") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return fmt.format(x * scale)


def _metric_table(sec: dict, unit_key: str, scale: float, unit: str) -> list[str]:
    lines = [f"    {'axis':<6}{'e_max':>10}{'RMS':>10}{'ss mean':>10}{'ss RMS':>10}   [{unit}]"]
    for axis, st in sec["axes"].items():
        w = st.get("window") or {}
        s = st.get("steady_state") or {}
        cells = [w.get("max_abs_" + unit_key), w.get("rms_" + unit_key)]
        cells += [s.get("mean_" + unit_key), s.get("rms_" + unit_key)]
        lines.append(f"    {axis:<6}" + "".join(f"{_f(c, scale):>10}" for c in cells))
    return lines


def format_text(res: Analysis) -> str:
    s = res.summary
    L: list[str] = []
    L.append(
        f"{s['file']}: {s['duration_s']:.3f} s of run time ({s['wall_duration_s']:.1f} s wall), "
        f"{s['messages']} messages, {s['file_bytes'] / 1e6:.1f} MB"
    )
    if s.get("vehicle"):
        v = s["systems"].get(s["vehicle"], {})
        L.append(f"vehicle {s['vehicle']}: {v.get('type', '?')}, {v.get('autopilot', '?')}")
    if s["modes"]:
        L.append("modes: " + ", ".join(f"{m['t_s']:.2f} s {m['mode']}" for m in s["modes"][:30]))
    if s["arming"]:
        L.append(
            "arming: "
            + ", ".join(f"{a['t_s']:.2f} s {'armed' if a['armed'] else 'disarmed'}" for a in s["arming"][:30])
        )
    if s["failsafes"]:
        L.append("failsafes:")
        L.extend(f"  {e['t_s']:9.3f} s  {e['text']}" for e in s["failsafes"][:30])
    if s["statustext"]:
        L.append("STATUSTEXT:")
        L.extend(
            f"  {e['t_s']:9.3f} s  {e['severity'].replace('MAV_SEVERITY_', ''):<9} {e['text']}"
            for e in s["statustext"][:50]
        )
    tr = res.tracking
    if tr:
        L.append(
            f"tracking error e = reference - actual ({tr['reference']} - {tr['actual']}, {tr['frame']}), "
            f"window {tr['window_s'][0]:.1f}-{tr['window_s'][1]:.1f} s, steady state "
            f"{tr['steady_state_s'][0]:.1f}-{tr['steady_state_s'][1]:.1f} s:"
        )
        L.extend(_metric_table(tr, "m", 1000.0, "mm"))
        if tr.get("note"):
            L.append(f"    note: {tr['note']}")
    at = res.attitude
    if at:
        L.append(f"attitude error ({at['reference']} - {at['actual']}, {at['frame']}):")
        L.extend(_metric_table(at, "rad", 180.0 / math.pi, "deg"))
    ob = res.observer
    if ob:
        L.append("observer estimate - truth (DOB vs DISTURBANCE_TRUTH lumped, paper frames):")
        for label, unit_key, unit in (("force", "n", "N"), ("torque", "nm", "N m")):
            L.append(f"    {label:<7}{'err RMS':>10}{'err max':>10}{'est ss':>10}{'truth ss':>10}   [{unit}]")
            for axis, st in ob[label]["axes"].items():
                w = st.get("window") or {}
                L.append(
                    f"    {axis:<7}{_f(w.get('rms_' + unit_key), fmt='{:.4f}'):>10}"
                    f"{_f(w.get('max_abs_' + unit_key), fmt='{:.4f}'):>10}"
                    f"{_f(st.get('estimate_ss_mean_' + unit_key), fmt='{:.4f}'):>10}"
                    f"{_f(st.get('truth_ss_mean_' + unit_key), fmt='{:.4f}'):>10}"
                )
    c = res.contact
    if c:
        if c.get("t_contact_s") is None:
            L.append(f"contact ({c['measured']}): no contact")
        else:
            L.append(
                f"contact ({c['measured']}): first contact {c['t_contact_s']:.3f} s, in contact "
                f"{c['time_in_contact_s']:.3f} s, peak {c['force_peak_n']:.3f} N, "
                f"{c['loss_of_contact_events']} loss-of-contact events"
            )
            for e in c.get("losses", [])[:10]:
                L.append(
                    f"    lost at {e['t_s']:.3f} s for {e['duration_s']:.3f} s"
                    + ("" if e["regained"] else " (not regained)")
                )
            w = c.get("after_transient")
            if w and "rms_n" in w:
                L.append(
                    f"    force error F_d - F on [{w['from_s']:.2f}, {w['to_s']:.2f}] s ({c['target']}): "
                    f"RMS {w['rms_n']:.4f} N, max {w['max_abs_n']:.4f} N, mean F {w['mean_force_n']:.4f} N"
                )
    sa = res.saturation
    if sa:
        L.append(
            f"rotor saturation ({sa['source']}): any rotor {sa['any_rotor_s']:.3f} s "
            f"({100 * sa['fraction']:.2f} %), {sa['episodes']} episodes; "
            + ", ".join(f"{k} {v:.3f} s" for k, v in sa["rotor_s"].items())
        )
    ti = res.timing
    if ti:
        line = (
            f"loop timing ({ti['clock']}): {ti['steps']} steps of {ti['step_us']} us, "
            f"{ti.get('gaps', 0)} gaps ({ti.get('missing_steps', 0)} missing steps, max "
            f"{ti.get('max_gap_us', 0) / 1000:.1f} ms), {ti['repeated_records']} repeated, "
            f"{ti['backward_jumps']} backward"
        )
        if "unanswered_steps" in ti:
            line += f", {ti['unanswered_steps']} unanswered"
        if ti.get("real_time_factor"):
            line += f"; {ti['real_time_factor']:.2f}x real time"
        L.append(line)
    if res.unavailable:
        L.append("unavailable:")
        L.extend(f"  - {u}" for u in res.unavailable)
    for w in res.warnings:
        L.append(f"warning: {w}")
    return "\n".join(L)


# ----------------------------------------------------------------------------------------------------
# commands


@_guard
def cmd_analyze(path: str, json_out: bool = False, args: argparse.Namespace | None = None) -> int:
    """Print the metrics of a .tlog (text, or JSON with json_out). Returns the exit code."""
    res = _load(path, args, keep_series=False)
    if json_out:
        print(json.dumps(res.to_dict(), indent=2, allow_nan=False))
    else:
        print(format_text(res))
    return _exit_for(res, getattr(args, "allow_truncated", False))


def _out_dir(out_dir: str) -> str:
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise TlogError(f"{out_dir}: exists and is not a directory")
    os.makedirs(out_dir, exist_ok=True)
    if not os.access(out_dir, os.W_OK):
        raise TlogError(f"{out_dir}: not writable")
    return out_dir


@_guard
def cmd_plot(path, out_dir: str, args: argparse.Namespace | None = None) -> int:
    """Write the figures of one .tlog, or of several overlaid (ground.logs.compare), into out_dir, as PNG (and
    SVG/PDF with --format). Returns the exit code."""
    from ground.logs import compare

    paths = [path] if isinstance(path, str) else list(path)
    formats = list(dict.fromkeys(getattr(args, "format", None) or ["png"]))
    out_dir = _out_dir(out_dir)
    results = [_load(p, args) for p in paths]
    infos = [compare.run_info(p) for p in paths]
    if len(results) == 1:
        files = compare.write_single(results[0], infos[0], out_dir, formats)
    else:
        files = compare.write_overlays(results, infos, out_dir, formats)
    for f in files:
        print(f)
    rc = [_exit_for(r, getattr(args, "allow_truncated", False)) for r in results]
    return max(rc)


@_guard
def cmd_report(path: str, out_dir: str, args: argparse.Namespace | None = None) -> int:
    """Write report.html (metrics and figures, self-contained) into out_dir. Returns the exit code."""
    from ground.logs import report

    out_dir = _out_dir(out_dir)
    res = _load(path, args)
    out = report.write_report(res, out_dir)
    print(out)
    return _exit_for(res, getattr(args, "allow_truncated", False))


# ----------------------------------------------------------------------------------------------------
# argparse


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="a .tlog file (sim.tlog or gcs.tlog of a run, or any MAVLink tlog)")
    p.add_argument(
        "--window",
        nargs=2,
        type=float,
        metavar=("T0_S", "T1_S"),
        default=None,
        help="metrics window in seconds after the run start (default: 0 20, as in the paper)",
    )
    p.add_argument(
        "--steady-state",
        type=float,
        default=5.0,
        metavar="S",
        help="steady state = the last S seconds of the run (default: 5 s)",
    )
    p.add_argument(
        "--force-target",
        type=float,
        default=None,
        metavar="N",
        help="contact-force target in newtons when the log carries none (CONTACT_STATUS, FORCE_TARGET)",
    )
    p.add_argument(
        "--force-settle",
        type=float,
        default=2.0,
        metavar="S",
        help="force metrics start S seconds after the first contact (default: 2 s)",
    )
    p.add_argument(
        "--contact-loss-min",
        type=float,
        default=0.0,
        metavar="S",
        help="count a loss of contact only if it lasts at least S seconds (default: 0 s)",
    )
    p.add_argument(
        "--step-us",
        type=int,
        default=None,
        metavar="US",
        help="expected loop step in microseconds (default: the median HIL_SENSOR step; 1000 us at 1 kHz)",
    )
    p.add_argument(
        "--allow-truncated",
        action="store_true",
        help="exit 0 (with a warning) when the last record is truncated, e.g. a run that was killed",
    )


def _run(args: argparse.Namespace) -> int:
    if args.log_command == "analyze":
        return cmd_analyze(args.file, bool(args.log_json or getattr(args, "json", False)), args)
    if args.log_command == "plot":
        return cmd_plot(args.file, args.out, args)
    if args.log_command == "report":
        return cmd_report(args.file, args.out, args)
    raise AssertionError(args.log_command)


def add_log_parser(subparsers) -> argparse.ArgumentParser:
    """Add `log analyze|plot|report` to a subparsers object; sets args.func (returns the exit code)."""
    p = subparsers.add_parser(
        "log",
        help="analyse MAVLink .tlog files: metrics, plots, HTML report",
        description="Analyse a MAVLink .tlog (metrics as in the paper: e = reference - actual; "
        "window 0-20 s; steady state the last 5 s; force metrics from first contact + 2 s).",
    )
    sub = p.add_subparsers(dest="log_command", metavar="{analyze,plot,report,view,export}", required=True)
    a = sub.add_parser(
        "analyze",
        help="print the metrics of a log (text or --json)",
        description="Run summary, tracking/attitude error (mm, deg), observer vs truth (N, N m), "
        "contact force (N), rotor saturation (s), loop timing (us).",
    )
    _common(a)
    a.add_argument("--json", dest="log_json", action="store_true", help="print JSON (SI units, keys name the unit)")
    pl = sub.add_parser(
        "plot",
        help="write figures (trajectory, errors, observer, force, joints, rotors); several FILEs: overlaid",
        description="Figures of one log, or of several overlaid one colour per run (e.g. NTSM against NTSM+DOB, "
        "the paper's Figs. 5-11); titles and captions name each run's scenario, seed and key parameters "
        "(run.json beside the log); 3-D plots keep equal aspect.",
    )
    _common(pl)
    for act in pl._actions:  # several logs to overlay (the other log commands take one)
        if act.dest == "file":
            act.nargs = "+"
            act.help = "one or more .tlog files (sim.tlog of runs); several are overlaid"
    pl.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    pl.add_argument("--format", action="append", choices=("png", "svg", "pdf"), default=None,
                    help="figure format; repeat for several (default png)")
    r = sub.add_parser("report", help="write one self-contained HTML page with the metrics and figures")
    _common(r)
    r.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    for sp in (a, pl, r):
        sp.set_defaults(func=_run, log_json=False)
    from ground.view.cli import add_log_view_parser  # noqa: PLC0415 - issue 20: replay in the browser

    add_log_view_parser(sub)
    from ground.logs.export import add_export_parser  # noqa: PLC0415 - issue 20: MCAP and CSV

    add_export_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ground.logs",
        description="MAVLink .tlog analysis: python -m ground.logs analyze FILE [--json] | plot FILE --out DIR "
        "| report FILE --out DIR (the same as `ground log ...`).",
        epilog="Exit codes: 0 done, 1 bad input, 2 usage, 3 truncated log (results still printed).",
    )
    sub = parser.add_subparsers(dest="cmd", required=True)
    add_log_parser(sub)
    # also accept `python -m ground.logs analyze FILE` (without the `log` word)
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("analyze", "plot", "report"):
        argv = ["log", *argv]
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return args.func(args)
