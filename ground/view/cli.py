"""Command-line wiring of the view: `ground log view FILE` (replay) and `ground view` (live).

Both print `serving http://HOST:PORT/` on stdout once the page is up and serve until Ctrl-C (exit 130) or,
with --duration S, for S wall seconds (exit 0). Exit codes: 1 bad file (missing, empty, not a .tlog, no
pose), 2 usage, 3 no vehicle on the link (live), 130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time

from protocol.exitcodes import ExitCode  # the one scheme of every command (ground --help)

log = logging.getLogger(__name__)

SPEEDS = ("0.25", "0.5", "1", "2", "5", "10", "30")  # the replay's playback speeds (simulated s per wall s)



def _server_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="address the page is served on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080,
                   help="TCP port of the page (default 8080; the next free one if it is taken)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="serve for S wall seconds, then exit 0 (default: until Ctrl-C)")


def _serve(obj, what: str, duration_s: float | None) -> int:
    print(f"{what}: serving {obj.url} (Ctrl-C stops)", flush=True)
    try:
        t_end = None if duration_s is None else time.monotonic() + duration_s
        while t_end is None or time.monotonic() < t_end:
            time.sleep(0.2 if t_end is None else max(0.0, min(0.2, t_end - time.monotonic())))
        return ExitCode.OK
    except KeyboardInterrupt:
        return ExitCode.INTERRUPTED
    finally:
        obj.stop()


def cmd_log_view(args: argparse.Namespace) -> int:
    from ground.logs.errors import TlogError, check_path  # noqa: PLC0415

    try:
        check_path(args.file)
        from ground.view.replay import open_replay  # noqa: PLC0415 - viser loads only for this command

        r = open_replay(args.file, host=args.host, port=args.port, max_samples=args.max_samples, play=args.play,
                        use_cache=not args.no_cache, use_track_cache=not args.no_track_cache, speed=args.speed)
    except (TlogError, ValueError, OSError) as e:
        print(f"ground log view: error: {e}", file=sys.stderr)
        return ExitCode.BAD_FILE
    tr = r.track
    print(f"ground log view: {len(tr)} samples over {tr.duration_s:.1f} s, {len(tr.events)} events", flush=True)
    return _serve(r, "ground log view", args.duration)


def add_log_view_parser(sub) -> argparse.ArgumentParser:
    """`log view FILE`: add to the `ground log` subparsers."""
    p = sub.add_parser(
        "view",
        help="replay a log in a 3-D view in the browser (time slider, play/pause, speed, events)",
        description="Serve a page on localhost that replays FILE: the body with its rotors, the arm, the tip, the "
        "contact plane, the tip force and its target, the DOB force estimate, the reference and actual "
        "trajectories (world NWU), with plots of the force and the tracking errors, the mode, arming and "
        "contact. The log is read once; scrubbing never reloads it.",
    )
    p.add_argument("file", metavar="FILE", help="a .tlog (sim.tlog: its gcs.tlog beside it adds modes and events)")
    _server_options(p)
    p.add_argument("--play", action="store_true", help="start playing at once (default: paused at t = 0)")
    p.add_argument("--speed", default="1", choices=SPEEDS,
                   help="playback speed at the start, simulated seconds per wall second (default 1)")
    p.add_argument("--max-samples", type=int, default=None, metavar="N",
                   help="at most N view samples (default 200000; a one-hour 1 kHz log is shown at 50 Hz)")
    p.add_argument("--no-cache", action="store_true",
                   help="decode the log into memory: neither its columnar cache (FILE.cache/, as `ground log analyze` "
                   "keeps it) nor the view's track cache (~/.cache/aerial-manipulator/view)")
    p.add_argument("--no-track-cache", action="store_true",
                   help="build the track from the log's columnar cache even if an earlier view cached it")
    p.set_defaults(func=cmd_log_view)
    return p


def cmd_view(args: argparse.Namespace) -> int:
    from ground.link import LinkError  # noqa: PLC0415

    key = None
    if getattr(args, "signing_key", None):
        from protocol.keyfile import load_signing_key  # noqa: PLC0415

        try:
            key = load_signing_key(args.signing_key)
        except (OSError, ValueError) as e:
            print(f"ground view: error: signing key: {e}", file=sys.stderr)
            return ExitCode.BAD_FILE
    from ground.view.geometry import Geometry, geometry_for_log  # noqa: PLC0415
    from ground.view.live import LiveView  # noqa: PLC0415

    geom = Geometry()
    if args.run_dir:
        if not os.path.isdir(args.run_dir):
            print(f"ground view: error: {args.run_dir}: not a folder", file=sys.stderr)
            return ExitCode.BAD_FILE
        geom = geometry_for_log(os.path.join(args.run_dir, "sim.tlog"))
    try:
        v = LiveView(args.connect, host=args.host, port=args.port, sysid=args.sysid, rate_hz=args.rate,
                     timeout_s=args.timeout, signing_key=key, geom=geom).start()
    except LinkError as e:
        print(f"ground view: error: {e}", file=sys.stderr)
        return ExitCode.NO_CONNECTION
    return _serve(v, "ground view", args.duration)


def add_view_parser(sub, parents=()) -> argparse.ArgumentParser:
    """`view`: add to the ground CLI's subparsers (the global --connect, --sysid, --timeout apply)."""
    p = sub.add_parser(
        "view",
        help="live 3-D view of the vehicle in the browser (over --connect: the API port by default)",
        description="Serve a page on localhost that shows the vehicle live: the same scene and plots as "
        "`ground log view`. It connects like every ground command (--connect URL, e.g. udpin:127.0.0.1:14540+N, "
        "udpout:127.0.0.1:14580+N or zenoh:...) and asks for the pose, arm and contact streams at --rate.",
        parents=list(parents),
    )
    _server_options(p)
    p.add_argument("--rate", type=float, default=25.0, metavar="HZ",
                   help="stream rate asked of the vehicle (SET_MESSAGE_INTERVAL; default 25 Hz, at most 100)")
    p.add_argument("--run-dir", default=None, metavar="DIR",
                   help="the run's log folder (--log-dir of start_sitl.sh): its sim_config.json places the contact "
                   "plane, the ground and the arm (default: sitl/config/default.toml's values)")
    p.set_defaults(func=cmd_view)
    return p
