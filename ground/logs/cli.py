"""`ground log analyze|plot|report`: command functions and their argparse wiring.

The ground CLI hooks this in with `add_log_parser(subparsers)`; after `parse_args()`, `args.func(args)`
runs the command and returns the exit code. `python -m ground.logs analyze FILE` works on its own.

Exit codes: the ground CLI's scheme (ground.commands.Outcome, EXIT_CODES_HELP in ground/cli.py): 0 done
(a truncated last record, e.g. of a log still being written or of a killed run, is reported on stderr and
the complete records are analysed); 1 failed (an internal error); 2 bad arguments (argparse); 6 bad file
(missing, a directory, empty, not a .tlog, unreadable, or an output directory that cannot be written);
130 interrupted. Errors are one line on stderr, never a traceback.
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

EXIT_OK = 0  # ground.commands.Outcome.OK
EXIT_FAILED = 1  # Outcome.FAILED: an internal error
EXIT_BAD_ARGS = 2  # Outcome.BAD_ARGS (argparse)
EXIT_BAD_FILE = 6  # Outcome.BAD_FILE
EXIT_INTERRUPTED = 130  # Outcome.INTERRUPTED

PROG = "ground log"
EXIT_HELP = (
    "exit codes (the ground CLI's): 0 done (a truncated last record is a warning), 1 failed (internal error), "
    "2 bad arguments, 6 bad file (missing, empty, not a .tlog, unreadable; output folder not writable), "
    "130 interrupted"
)


def _err(msg: str) -> None:
    print(f"{PROG}: error: {msg}", file=sys.stderr)


def _note(msg: str) -> None:
    print(f"{PROG}: {msg}", file=sys.stderr)


def _warn(msg: str) -> None:
    print(f"{PROG}: warning: {msg}", file=sys.stderr)


def _config(args: argparse.Namespace | None) -> AnalysisConfig:
    from ground.logs.result import AnalysisConfig

    if args is None:
        return AnalysisConfig()
    return AnalysisConfig(
        window_s=tuple(args.window) if getattr(args, "window", None) else (0.0, 20.0),
        steady_state_s=getattr(args, "steady_state", 5.0),
        force_settle_s=getattr(args, "force_settle", 2.0),
        force_target_n=getattr(args, "force_target", None),
        contact_loss_min_s=getattr(args, "contact_loss_min", 0.0),
        step_us=getattr(args, "step_us", None),
        sysid=getattr(args, "sysid", None),
        compid=getattr(args, "compid", None),
        ground_height_m=getattr(args, "ground_height", 0.25),
        ground_z_m=getattr(args, "ground_z", None),
    )


def _load(path: str, args: argparse.Namespace | None, keep_series: bool = True) -> Analysis:
    check_path(path)
    from ground.logs.result import kept_result

    cfg = _config(args)
    res = None
    if not getattr(args, "no_cache", False):  # an unchanged log analysed before: read back, nothing loaded
        res = kept_result(path, cfg, keep_series, getattr(args, "cache_dir", None))
    if res is not None:
        return res
    from ground.logs.analyze import analyze_file

    res = analyze_file(
        path,
        cfg,
        keep_series=keep_series,
        cache_dir=getattr(args, "cache_dir", None),
        use_cache=not getattr(args, "no_cache", False),
    )
    if res.cache and not res.cache.startswith(("cache: used", "cache: built")):
        _note(res.cache)  # rebuilt (the log changed, an older cache) or not kept: say why
    return res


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
            return EXIT_BAD_FILE
        except OSError as e:
            _err(f"{type(e).__name__}: {e}")
            return EXIT_BAD_FILE
        except KeyboardInterrupt:
            _err("interrupted")
            return EXIT_INTERRUPTED
        except Exception as e:  # noqa: BLE001 - the CLI never shows a traceback
            log.debug("internal error", exc_info=True)
            _err(f"internal error: {type(e).__name__}: {e}")
            return EXIT_FAILED

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    return wrapper


def _exit_for(res: Analysis, allow_truncated: bool = True) -> int:
    """0, with a warning on stderr for a truncated last record (a log still being written, a killed run)."""
    st = res.reader
    if st.get("truncated_bytes"):
        _warn(
            f"{res.path}: truncated: last record incomplete ({st['truncated_bytes']} bytes ignored); "
            f"analysed the {st['records']} complete records"
        )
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


def _phase_table(sec: dict, unit_key: str, scale: float, unit: str) -> list[str]:
    """Per-phase e_max / RMS lines (whole log) of a section with 'phases'."""
    lines = []
    for name, axes in (sec.get("phases") or {}).items():
        cells = ", ".join(
            f"{a} {_f(st.get('max_abs_' + unit_key), scale)}/{_f(st.get('rms_' + unit_key), scale)}"
            for a, st in axes.items()
        )
        lines.append(f"    {name.replace('_', ' ')} (whole log), e_max/RMS [{unit}]: {cells}")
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
        L.append(
            f"vehicle {s['vehicle']}: {v.get('type', '?')}, {v.get('autopilot', '?')} ({s.get('vehicle_selected_by')})"
        )
    if s.get("other_systems"):
        L.append(
            "other systems in the log, not analysed (--sysid N to analyse one): "
            + ", ".join(
                f"{k} {e.get('type', 'no HEARTBEAT').replace('MAV_TYPE_', '')} {e['records']} records"
                for k, e in s["other_systems"].items()
            )
        )
    if s["modes"]:
        L.append(
            f"modes ({s['modes_source']}): " + ", ".join(f"{m['t_s']:.2f} s {m['mode']}" for m in s["modes"][:30])
        )
    if s["arming"]:
        L.append(
            f"arming ({s['arming_source']}): "
            + ", ".join(f"{a['t_s']:.2f} s {'armed' if a['armed'] else 'disarmed'}" for a in s["arming"][:30])
        )
    p = res.phases
    if p:
        d = p["duration_s"]
        L.append(
            f"phases (whole log, to {p['resolution_s']:.3f} s): "
            + ", ".join(f"{k.replace('_', ' ')} {v:.3f} s" for k, v in d.items())
            + "; "
            + ", ".join(f"{e['from_s']:.2f}-{e['to_s']:.2f} s {e['phase']}" for e in p["intervals"][:12])
            + (" ..." if p["intervals_total"] > 12 else "")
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
        L.extend(_phase_table(tr, "m", 1000.0, "mm"))
    at = res.attitude
    if at:
        L.append(
            f"attitude error ({at['reference']} - {at['actual']}, {at['frame']}), window "
            f"{at['window_s'][0]:.1f}-{at['window_s'][1]:.1f} s, steady state "
            f"{at['steady_state_s'][0]:.1f}-{at['steady_state_s'][1]:.1f} s:"
        )
        L.extend(_metric_table(at, "rad", 180.0 / math.pi, "deg"))
        L.extend(_phase_table(at, "rad", 180.0 / math.pi, "deg"))
    ob = res.observer
    if ob:
        L.append(
            "observer estimate - truth (DOB vs DISTURBANCE_TRUTH lumped, paper frames), in the air and in contact "
            f"only; err over the window {ob['window_s'][0]:.1f}-{ob['window_s'][1]:.1f} s, ss = steady state "
            f"{ob['steady_state_s'][0]:.1f}-{ob['steady_state_s'][1]:.1f} s:"
        )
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
            w0, w1 = c["force_peak_window_s"]
            L.append(
                f"contact ({c['measured']}, whole log): first contact {c['t_contact_s']:.3f} s, in contact "
                f"{c['time_in_contact_s']:.3f} s, peak {_f(c['force_peak_in_contact_n'], fmt='{:.3f}')} N in contact, "
                f"peak {_f(c['force_peak_n'], fmt='{:.3f}')} N in the window {w0:.1f}-{w1:.1f} s, "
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
            f"rotor saturation ({sa['source']}, whole log): any rotor {sa['any_rotor_s']:.3f} s "
            f"({100 * sa['fraction']:.2f} %), {sa['episodes']} episodes; "
            + ", ".join(f"{k} {v:.3f} s" for k, v in sa["rotor_s"].items())
        )
    ti = res.timing
    if ti:
        line = (
            f"loop timing ({ti['clock']}, whole log): {ti['steps']} steps of {ti['step_us']} us, "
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


@_guard
def cmd_cache_clear(files: list[str], all_dir: str | None, cache_dir: str | None = None) -> int:
    """Remove the columnar caches of the given logs, or every cache under all_dir. Returns the exit code."""
    from ground.logs import cache

    if all_dir is not None:
        if not os.path.isdir(all_dir):
            raise TlogError(f"{all_dir}: no such folder")
        for f in cache.clear_all(all_dir):
            print(f"removed {f}")
        return EXIT_OK
    for path in files:
        removed = cache.clear(path, cache_dir)
        if removed is None and not os.path.exists(path):
            raise TlogError(f"{path}: no such file, and no cache of it")
        print(f"removed {removed}" if removed else f"{path}: no cache")
    return EXIT_OK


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
        help="accepted for compatibility: a truncated last record (a killed run, a log still being written) "
        "is always a warning, the complete records are analysed, exit 0",
    )
    p.add_argument(
        "--sysid",
        type=_byte_id,
        default=None,
        metavar="N",
        help="analyse system N (default: the log's own vehicle: the vehicle HEARTBEAT whose system has the "
        "most records); other systems are listed, never mixed in",
    )
    p.add_argument("--compid", type=_byte_id, default=None, metavar="N",
                   help="the vehicle's component whose HEARTBEAT gives modes and arming (default: its autopilot)")
    p.add_argument(
        "--cache-dir",
        default=None,
        metavar="DIR",
        help="folder for the columnar cache of decoded columns (default: $AM_LOG_CACHE, else beside the log "
        "as FILE.cache/); built on the first read, used later, rebuilt when the log changes",
    )
    p.add_argument("--no-cache", action="store_true", help="decode the log without reading or writing a cache")
    p.add_argument(
        "--ground-height",
        type=float,
        default=0.25,
        metavar="M",
        help="phase 'on the ground': armed, not in contact, CoM below M metres above the ground (default 0.25)",
    )
    p.add_argument(
        "--ground-z",
        type=float,
        default=None,
        metavar="Z",
        help="the ground plane's height in metres, world z up (default: the run's, from run.json beside the log "
        "(-100 m in the paper scenarios), else 0)",
    )


def _byte_id(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"{v} is not a MAVLink id (1-255)")
    return v


def _run(args: argparse.Namespace) -> int:
    if args.log_command == "analyze":
        return cmd_analyze(args.file, bool(args.log_json or getattr(args, "json", False)), args)
    if args.log_command == "plot":
        return cmd_plot(args.file, args.out, args)
    if args.log_command == "report":
        return cmd_report(args.file, args.out, args)
    if args.log_command == "cache":
        if bool(args.files) == bool(args.all is not None):
            args.cache_parser.error("give FILE... or --all DIR")
        return cmd_cache_clear(args.files, args.all, args.cache_dir)
    raise AssertionError(args.log_command)


def add_log_parser(subparsers) -> argparse.ArgumentParser:
    """Add `log analyze|plot|report` to a subparsers object; sets args.func (returns the exit code)."""
    p = subparsers.add_parser(
        "log",
        help="analyse MAVLink .tlog files: metrics, plots, HTML report",
        description="Analyse a MAVLink .tlog (metrics as in the paper: e = reference - actual; "
        "window 0-20 s; steady state the last 5 s; force metrics from first contact + 2 s).",
        epilog=EXIT_HELP,
    )
    sub = p.add_subparsers(dest="log_command", metavar="{analyze,plot,report,view,export,cache}", required=True)
    a = sub.add_parser(
        "analyze",
        help="print the metrics of a log (text or --json)",
        description="Run summary, tracking/attitude error (mm, deg), observer vs truth (N, N m), "
        "contact force (N), rotor saturation (s), loop timing (us); each figure names its window, and "
        "the flight's phases (disarmed, on the ground, in the air, in contact) get their own metrics.",
        epilog=EXIT_HELP,
    )
    _common(a)
    a.add_argument("--json", dest="log_json", action="store_true", help="print JSON (SI units, keys name the unit)")
    pl = sub.add_parser(
        "plot",
        help="write figures (trajectory, errors, observer, force, joints, rotors); several FILEs: overlaid",
        description="Figures of one log, or of several overlaid one colour per run (e.g. NTSM against NTSM+DOB, "
        "the paper's Figs. 5-11); titles and captions name each run's scenario, seed and key parameters "
        "(run.json beside the log); 3-D plots keep equal aspect.",
        epilog=EXIT_HELP,
    )
    _common(pl)
    for act in pl._actions:  # several logs to overlay (the other log commands take one)
        if act.dest == "file":
            act.nargs = "+"
            act.help = "one or more .tlog files (sim.tlog of runs); several are overlaid"
    pl.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    pl.add_argument("--format", action="append", choices=("png", "svg", "pdf"), default=None,
                    help="figure format; repeat for several (default png)")
    r = sub.add_parser("report", help="write one self-contained HTML page with the metrics and figures",
                       epilog=EXIT_HELP)
    _common(r)
    r.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    c = sub.add_parser(
        "cache",
        help="remove columnar caches: cache clear FILE... | cache clear --all DIR",
        description="The columnar cache (FILE.cache/ beside the log, or under --cache-dir / $AM_LOG_CACHE) is "
        "built on the first analyze/plot/report of a log and rebuilt when the log changes; this removes it.",
        epilog=EXIT_HELP,
    )
    csub = c.add_subparsers(dest="cache_command", metavar="{clear}", required=True)
    cc = csub.add_parser("clear", help="remove the caches of the given logs, or all caches under a folder",
                         epilog=EXIT_HELP)
    cc.add_argument("files", nargs="*", metavar="FILE", help="logs whose caches to remove")
    cc.add_argument("--all", metavar="DIR", default=None, help="remove every *.cache folder under DIR (4 levels)")
    cc.add_argument("--cache-dir", default=None, metavar="DIR", help="the cache folder the caches were put in")
    cc.set_defaults(cache_parser=cc)
    for sp in (a, pl, r, cc):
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
        epilog=EXIT_HELP,
    )
    sub = parser.add_subparsers(dest="cmd", required=True)
    add_log_parser(sub)
    # also accept `python -m ground.logs analyze FILE` (without the `log` word)
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("analyze", "plot", "report", "view", "export", "cache"):
        argv = ["log", *argv]
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return args.func(args)
