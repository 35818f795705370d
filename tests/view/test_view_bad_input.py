"""Bad input to the view commands: a clear one-line error and an exit code, never a traceback or a hang."""

from __future__ import annotations

import subprocess
import sys

from tests.system.procs import ROOT, env


def _ground(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ground", *args], cwd=ROOT, env=env(), capture_output=True,
                          text=True, timeout=timeout)


def test_log_view_of_a_bad_file_is_a_clear_error(tmp_path):
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(bytes(range(256)) * 40)
    for f in (tmp_path / "missing.tlog", empty, junk, tmp_path):
        r = _ground("log", "view", str(f), "--duration", "1")
        assert r.returncode == 6, (f, r.returncode, r.stdout, r.stderr)
        assert r.stderr.startswith("ground log view: error:") and "Traceback" not in r.stderr, r.stderr


def test_log_view_of_a_log_without_a_pose_says_so(tmp_path):
    from protocol.mav import dialect
    from protocol.tlog import TlogWriter

    p = tmp_path / "hb.tlog"
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    w = TlogWriter(str(p))
    for _ in range(5):
        hb = mav.heartbeat_encode(dialect.MAV_TYPE_QUADROTOR, dialect.MAV_AUTOPILOT_PX4, 0, 0, 3)
        w.write(bytes(hb.pack(mav)))
    w.close()
    r = _ground("log", "view", str(p), "--duration", "1")
    assert r.returncode == 6 and "no vehicle pose" in r.stderr, r.stderr


def test_live_view_without_a_vehicle_exits_3(tmp_path):
    r = _ground("--connect", "udpin:127.0.0.1:14599", "--timeout", "1", "view", "--duration", "1")
    assert r.returncode == 3 and "no heartbeat" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = _ground("view", "--run-dir", str(tmp_path / "nope"), "--duration", "1")
    assert r.returncode == 6 and "not a folder" in r.stderr
