"""Helpers for tests that run the real processes: start, wait, stop (always), and a scripted sim-link peer.

Every process started here is in its own session and is killed (group-wide) by `stop_all`; tests use
instance numbers of their own so that parallel runs never share a port.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
PY = sys.executable


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e


class Procs:
    """Processes of one test; `stop_all()` ends them all (SIGTERM, then SIGKILL), and then runs the
    `on_stop` callbacks (a test's sockets, so that a failed test leaves no port bound for the next)."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []
        self.on_stop: list = []

    def start(self, args: list[str], log_path: pathlib.Path | None = None, **kw) -> subprocess.Popen:
        out = open(log_path, "wb") if log_path else subprocess.DEVNULL  # noqa: SIM115 - closed in stop_all
        p = subprocess.Popen(args, cwd=ROOT, env=env(), stdout=out, stderr=subprocess.STDOUT,
                             start_new_session=True, **kw)
        p._log_file = out  # type: ignore[attr-defined]
        self.procs.append(p)
        return p

    def sitl(self, *args: str, log_path=None) -> subprocess.Popen:
        return self.start([PY, "-m", "sitl", *args], log_path)

    def flightstack(self, *args: str, log_path=None) -> subprocess.Popen:
        return self.start([PY, "-m", "flightstack", *args], log_path)

    def start_sitl_sh(self, *args: str, log_path=None) -> subprocess.Popen:
        return self.start(["bash", str(ROOT / "scripts" / "start_sitl.sh"), *args], log_path)

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)
            f = getattr(p, "_log_file", None)
            if f not in (None, subprocess.DEVNULL):
                f.close()
        while self.on_stop:
            self.on_stop.pop()()


def wait_port(port: int, timeout_s: float = 30.0) -> None:
    """Wait until something listens on 127.0.0.1:port (TCP)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on port {port} after {timeout_s} s")


def wait_exit(p: subprocess.Popen, timeout_s: float) -> int | None:
    try:
        return p.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return None


def group_alive(pid: int) -> bool:
    """True while any process of the session/group `pid` exists."""
    try:
        os.killpg(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def read_log(path: pathlib.Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""
