#!/usr/bin/env python3
"""Benchmark the 3-D view: replay of a one-hour sim.tlog, and what the live view costs the SITL.

1. Replay: writes a one-hour 1 kHz sim.tlog with scripts/bench_log.py's generator under /tmp (deleted
   afterwards unless --keep), then, median of --repeat runs:
   - `ground log view FILE --no-cache` as a user runs it the first time (a child process): wall time from the
     command's start to its "serving" line (the page is up, the track in memory); and the same opening again
     from the view's track cache;
   - in one process: reading the view's messages (read_view_log) and resampling them (track_from_log);
   - scrubbing: a jump to a random time and its redraw (Replay.seek + render), median over 200 jumps, the
     file never read again.
   Target: open <= 10 s.
2. Live view cost: the same scenario through scripts/start_sitl.sh at --speed 0, --repeat times without and
   --repeat times with `ground view` attached on the API port (alternating), real-time factor of each run
   from the simulator's step profile (simulated s / wall s); with --browser, a headless chromium shows the
   page during the runs (software WebGL: it costs CPU a real GPU would not). Target: at most 5 % lower.

    python scripts/bench_view.py [--duration-s 3600] [--repeat 3] [--scenario paper-sim1] [--sim-s 20]
                                 [--skip-replay] [--skip-live] [--browser] [--keep] [--json]
The machine may be shared: figures are medians of the runs of one invocation.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
for _p in (ROOT, ROOT / "scripts"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from protocol import ids  # noqa: E402

PY = sys.executable


def _env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e


def _time_to_serve(path: str, port: int, cache: bool = False) -> tuple[float, float]:
    """(wall s from the command's start to its "serving" line, peak RSS MB of the command)."""
    t0 = time.monotonic()
    extra = [] if cache else ["--no-track-cache"]
    p = subprocess.Popen([PY, "-m", "ground", "log", "view", path, "--port", str(port), "--duration", "0.5", *extra],
                         cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    dt = None
    for line in p.stdout:
        if "serving http" in line:
            dt = time.monotonic() - t0
    _pid, _status, ru = os.wait4(p.pid, 0)
    p.returncode = 0
    if dt is None:
        raise RuntimeError("ground log view did not serve")
    return dt, ru.ru_maxrss / 1024.0


def bench_replay(args) -> dict:
    import bench_log  # noqa: PLC0415

    from ground.logs import cache  # noqa: PLC0415
    from ground.view import replay  # noqa: PLC0415
    from ground.view.geometry import Geometry  # noqa: PLC0415
    from ground.view.track import open_view_store, track_from_store  # noqa: PLC0415

    own = args.file is None
    d = tempfile.mkdtemp(prefix="am-bench-view-", dir=args.dir) if own else None
    path = os.path.join(d, "sim.tlog") if own else args.file
    try:
        t0 = time.monotonic()
        n_msgs = bench_log.write_bench_log(path, args.duration_s) if own else None
        gen_s = time.monotonic() - t0
        size = os.path.getsize(path)
        cache.clear(path)
        cold = _time_to_serve(path, 8179)  # builds the log's columnar cache (as `ground log analyze` does)
        serve, rss, read = [], [], []
        track = None
        for k in range(args.repeat):
            dt, mb = _time_to_serve(path, 8180 + k)
            serve.append(dt)
            rss.append(mb)
            t0 = time.monotonic()
            store = open_view_store(path)
            track = track_from_store(store)
            store.close()
            read.append(time.monotonic() - t0)
        _time_to_serve(path, 8184, cache=True)  # fills the view's track cache
        cached = [_time_to_serve(path, 8185 + k, cache=True)[0] for k in range(args.repeat)]
        r = replay.Replay(track, Geometry(), "bench", port=8190)
        rng = np.random.default_rng(0)
        jumps = []
        for t in rng.uniform(0, track.duration_s, 200):
            t0 = time.perf_counter()
            r.seek(float(t))
            r._slow_at = 0.0
            r.render()
            jumps.append(time.perf_counter() - t0)
        r.stop()
        return {
            "file_mb": size / 1e6, "messages": n_msgs, "simulated_s": track.duration_s, "generate_s": gen_s,
            "samples": len(track), "view_hz": (len(track) - 1) / track.duration_s,
            "cold_open_to_serving_s": cold[0], "cold_peak_rss_mb": cold[1],
            "open_to_serving_s": statistics.median(serve), "open_runs_s": serve, "peak_rss_mb": max(rss),
            "cached_open_to_serving_s": statistics.median(cached),
            "read_resample_s": statistics.median(read),
            "scrub_ms": 1e3 * statistics.median(jumps), "scrub_max_ms": 1e3 * max(jumps),
        }
    finally:
        if own and not args.keep:
            cache.clear(path)
            for f in (path, path + ".part"):
                if os.path.exists(f):
                    os.remove(f)
            os.rmdir(d)


_PROFILE = re.compile(r"step profile (\{.*\})")


def _one_run(args, instance: int, with_view: bool, log_root: str, k: int) -> float:
    log_dir = os.path.join(log_root, f"{'view' if with_view else 'bare'}{k}")
    out = os.path.join(log_root, f"{'view' if with_view else 'bare'}{k}.out")
    sitl = subprocess.Popen(
        ["bash", str(ROOT / "scripts" / "start_sitl.sh"), "--instance", str(instance), "--speed", "0",
         "--scenario", args.scenario, "--duration", str(args.sim_s), "--log-dir", log_dir, "--headless"],
        cwd=ROOT, env=_env(), stdout=open(out, "wb"), stderr=subprocess.STDOUT, start_new_session=True,  # noqa: SIM115
    )
    view = browser = None
    sitl_cpu_s = view_cpu_s = browser_cpu_s = float("nan")
    try:
        if with_view:
            view = subprocess.Popen(
                [PY, "-m", "ground", "--connect", f"udpin:127.0.0.1:{ids.api_port(instance)}", "--timeout", "60",
                 "view", "--port", "8195", "--run-dir", log_dir],
                cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                start_new_session=True)
            if args.browser:
                for line in view.stdout:
                    if "serving http" in line:
                        break
                sys.path.insert(0, str(ROOT))
                from tests.view.browser import Browser  # noqa: PLC0415

                browser = Browser()
                browser.goto("http://127.0.0.1:8195/")
        rc, sitl_cpu_s = _wait_cpu(sitl, 600)
    finally:
        if browser is not None:
            browser_cpu_s = _group_cpu_s(browser.proc.pid)
            browser.close()
        if view is not None:
            done = _reap(view)  # the view may have ended with the vehicle; terminate() would reap it unseen
            if done is None:
                view.terminate()
                done = _wait_cpu(view, 10)
            view_cpu_s = done[1]
        if sitl.poll() is None:
            os.killpg(sitl.pid, 15)
            sitl.wait(timeout=10)
    text = pathlib.Path(out).read_text(errors="replace")
    m = _PROFILE.search(text)
    if rc != 0 or m is None:
        raise RuntimeError(f"SITL run failed (exit {rc}): {text[-2000:]}")
    prof = json.loads(m.group(1))
    return prof["steps"] * 1e-3 / prof["wall_s"], sitl_cpu_s, view_cpu_s, browser_cpu_s


def _group_cpu_s(pgid: int) -> float:
    """CPU seconds so far of the live processes of a process group (/proc: the browser and its renderers)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            f = pathlib.Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(f[2]) == pgid:  # fields after the command: state, ppid, pgrp, ..., utime (12), stime (13)
            total += int(f[11]) + int(f[12])
    return total / tick


def _reap(p: subprocess.Popen) -> tuple[int, float] | None:
    """(exit code, CPU seconds) of a child that has ended, reaped here with its rusage; None while it runs."""
    pid, status, ru = os.wait4(p.pid, os.WNOHANG)
    if not pid:
        return None
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, ru.ru_utime + ru.ru_stime


def _wait_cpu(p: subprocess.Popen, timeout_s: float) -> tuple[int, float]:
    """(exit code, CPU seconds of the process and the children it waited for), as os.wait4 reports them."""
    t_end = time.monotonic() + timeout_s
    while True:
        done = _reap(p)
        if done is not None:
            return done
        if time.monotonic() > t_end:
            raise subprocess.TimeoutExpired(p.args, timeout_s)
        time.sleep(0.05)


def bench_live(args) -> dict:
    root = tempfile.mkdtemp(prefix="am-bench-live-")
    bare, view, cpu_bare, cpu_view, cpu_viewer, cpu_browser = [], [], [], [], [], []
    load = [os.getloadavg()[0]]
    for k in range(args.repeat):
        r, c, _, _ = _one_run(args, 70, False, root, k)
        bare.append(r)
        cpu_bare.append(c)
        r, c, cv, cb = _one_run(args, 70, True, root, k)
        view.append(r)
        cpu_view.append(c)
        cpu_viewer.append(cv)
        cpu_browser.append(cb)
        load.append(os.getloadavg()[0])
    b, v = statistics.median(bare), statistics.median(view)
    subprocess.run(["rm", "-rf", root], check=False)
    return {"scenario": args.scenario, "simulated_s": args.sim_s, "browser": args.browser,
            "rtf_without_view": b, "rtf_with_view": v, "runs_without": bare, "runs_with": view,
            "cost_percent": 100.0 * (b - v) / b,
            "sitl_cpu_s_without": statistics.median(cpu_bare), "sitl_cpu_s_with": statistics.median(cpu_view),
            "view_cpu_s": statistics.median(cpu_viewer), "browser_cpu_s": statistics.median(cpu_browser),
            "cpu_runs_without": cpu_bare, "cpu_runs_with": cpu_view,
            "load_1min": load}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration-s", type=float, default=3600.0, help="simulated seconds of the replay log")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="paper-sim1", choices=sorted(ids.SCENARIO_DURATION_S))
    ap.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds of each live-cost run")
    ap.add_argument("--skip-replay", action="store_true")
    ap.add_argument("--skip-live", action="store_true")
    ap.add_argument("--browser", action="store_true", help="a headless chromium shows the live page")
    ap.add_argument("--keep", action="store_true", help="keep the generated one-hour log")
    ap.add_argument("--file", default=None, help="replay this sim.tlog instead of generating one")
    ap.add_argument("--dir", default=None, help="where the generated log goes (default: the temporary folder)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out = {}
    if not args.skip_replay:
        out["replay"] = r = bench_replay(args)
        if not args.json:
            print(f"replay of a {r['simulated_s']:.0f} s sim.tlog ({r['file_mb']:.0f} MB, {r['messages']} messages; "
                  f"{r['samples']} view samples at {r['view_hz']:.1f} Hz), medians of {args.repeat}:")
            print(f"  first opening (builds the log's columnar cache): {r['cold_open_to_serving_s']:.2f} s to serving, "
                  f"peak RSS {r['cold_peak_rss_mb']:.0f} MB")
            print(f"  ground log view: {r['open_to_serving_s']:.2f} s to serving (target <= 10 s; runs "
                  + ", ".join(f"{x:.2f}" for x in r["open_runs_s"]) + f"), peak RSS {r['peak_rss_mb']:.0f} MB")
            print(f"  again, from the view's track cache: {r['cached_open_to_serving_s']:.2f} s to serving")
            print(f"  in one process: track from the columnar cache {r['read_resample_s']:.2f} s")
            print(f"  scrub (seek + redraw, no reload): {r['scrub_ms']:.1f} ms median, {r['scrub_max_ms']:.1f} ms max")
    if not args.skip_live:
        out["live"] = r = bench_live(args)
        if not args.json:
            print(f"live view cost, {r['scenario']} {r['simulated_s']:.0f} s at --speed 0"
                  f"{' with a headless browser' if r['browser'] else ''}, medians of {args.repeat}:")
            print(f"  real-time factor without the view {r['rtf_without_view']:.2f}x, with it "
                  f"{r['rtf_with_view']:.2f}x: {r['cost_percent']:.1f} % lower (target <= 5 %)")
            print("  runs without: " + ", ".join(f"{x:.2f}" for x in r["runs_without"]) + "; with: "
                  + ", ".join(f"{x:.2f}" for x in r["runs_with"]))
            print(f"  CPU of the SITL (both processes) per run: {r['sitl_cpu_s_without']:.1f} s without, "
                  f"{r['sitl_cpu_s_with']:.1f} s with the view; the view itself {r['view_cpu_s']:.1f} s, "
                  f"the browser {r['browser_cpu_s']:.1f} s")
            print("  1-min load average during the runs: " + ", ".join(f"{x:.1f}" for x in r["load_1min"]))
    if args.json:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
