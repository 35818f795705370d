"""start_sitl.sh keeps the command-line contract (protocol/exitcodes.py): a bad argument, parameter name,
simulator key, GCS URL or log option exits 2 before anything starts (no banner, no log folder, no process), with
a "did you mean" for near names; an instance whose ports are taken is refused the same way; --gcs-url sends the
GCS link where it says; instance 10's API port is not the GCS port. Real processes, real sockets."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import socket
import subprocess
import time

import pytest

from protocol import ids
from protocol.exitcodes import ExitCode
from protocol.mav import dialect, mavutil
from tests.system.procs import ROOT, Procs, env, wait_exit

START = ROOT / "scripts" / "start_sitl.sh"
_spec = importlib.util.spec_from_file_location("launch_sitl", ROOT / "scripts" / "launch_sitl.py")
LAUNCHER = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(LAUNCHER)


def start_sitl(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(START), *args], cwd=ROOT, env=env(), capture_output=True, text=True,
                          timeout=timeout_s)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--param", "NOPE=1"], "unknown parameter 'NOPE'"),
        (["--param", "NTSM_X_LAMM=1"], "did you mean NTSM_X_LAM"),
        (["--param", "DOB_EN"], "expected NAME=VALUE"),
        (["--sim-set", "foo.bar=1"], "unknown config section 'foo'"),
        (["--sim-set", "body.mas_kg=2.1"], "did you mean body.mass_kg"),
        (["--gcs-url", "serial:/dev/ttyUSB0"], "serial links are not supported"),
        (["--gcs-url", "udpin:0.0.0.0:14540"], "is the api port of instance 0"),
        (["--instance", "200"], "--instance must be in 0..199"),
        (["--sim-log-rate", "300"], "whole number of 1000 us steps"),
        (["--sim-log-max-mb", "0"], "--sim-log-max-mb must be > 0"),
        (["--no-such-option"], "unrecognized arguments"),
    ],
)
def test_bad_arguments_exit_2_before_anything_starts(tmp_path, capsys, args, says):
    """In-process (the launcher's own main), to keep the suite fast; two cases below go through the script."""
    log_dir = tmp_path / "run"
    with pytest.raises(SystemExit) as e:
        LAUNCHER.main(["--log-dir", str(log_dir), "--instance", "41", *args])
    out, err = capsys.readouterr()
    assert e.value.code == ExitCode.BAD_ARGS, err
    assert says in err, err
    assert "[start_sitl]" not in out + err  # no banner: nothing was started
    assert not log_dir.exists()


@pytest.mark.parametrize(("args", "says"), [(["--param", "NOPE=1"], "unknown parameter 'NOPE'"),
                                             (["--sim-set", "foo.bar=1"], "unknown config section 'foo'")])
def test_bad_arguments_through_start_sitl_sh(tmp_path, args, says):
    log_dir = tmp_path / "run"
    r = start_sitl("--log-dir", str(log_dir), "--instance", "41", *args)
    assert r.returncode == ExitCode.BAD_ARGS, r.stderr
    assert says in r.stderr, r.stderr
    assert "[start_sitl]" not in r.stdout + r.stderr
    assert not log_dir.exists()


def test_an_instance_whose_ports_are_taken_is_refused(tmp_path):
    n = 42
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", ids.api_local_port(n)))  # as a running instance 42's flight stack holds it
        r = start_sitl("--instance", str(n), "--log-dir", str(tmp_path / "run"), "--duration", "1")
    assert r.returncode == ExitCode.BAD_ARGS, r.stderr
    assert f"port {ids.api_local_port(n)} is in use" in r.stderr and "another --instance" in r.stderr
    assert not (tmp_path / "run").exists()


def test_port_scheme_has_no_collisions():
    seen: dict[tuple[str, int], str] = {("udp", ids.GCS_PORT): "GCS"}
    for n in range(ids.MAX_INSTANCE + 1):
        for role, port in ids.instance_ports(n).items():
            key = ("tcp" if role == "sim" else "udp", port)
            assert key not in seen, f"instance {n} {role} port {port} collides with {seen[key]}"
            seen[key] = f"instance {n} {role}"
    assert ids.api_port(9) == 14549 and ids.api_port(10) == 14810  # PX4's for 0..9, then clear of 14550
    with pytest.raises(ValueError):
        ids.instance_ports(ids.MAX_INSTANCE + 1)


def _heartbeat_on(url: str, timeout_s: float):
    c = mavutil.mavlink_connection(url, source_system=255, dialect="aerial_manipulator")
    try:
        return c.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout_s)
    finally:
        c.close()


def test_instance_10_api_port_and_gcs_url_elsewhere(tmp_path):
    """Instance 10 serves its API port 14810 (not 14550), and --gcs-url moves the GCS link to another port:
    the vehicle's heartbeats arrive there, and the GCS port 14550 stays silent."""
    n, gcs_port = 10, 24550
    p = Procs()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as quiet:
            quiet.bind(("127.0.0.1", ids.GCS_PORT))
            quiet.settimeout(0.1)
            proc = p.start_sitl_sh("--instance", str(n), "--speed", "1", "--duration", "600",
                                   "--gcs-url", f"udpout:127.0.0.1:{gcs_port}", "--log-dir", str(tmp_path / "run"),
                                   log_path=tmp_path / "out.txt")
            hb = _heartbeat_on(f"udpin:127.0.0.1:{gcs_port}", 90.0)
            assert hb is not None, (tmp_path / "out.txt").read_text()[-2000:]
            assert hb.get_srcSystem() == ids.vehicle_sysid(n)
            hb_api = _heartbeat_on(f"udpin:127.0.0.1:{ids.api_port(n)}", 10.0)
            assert hb_api is not None and ids.api_port(n) == 14810
            end = time.monotonic() + 1.5
            got = []
            while time.monotonic() < end:
                with contextlib.suppress(TimeoutError):
                    got.append(quiet.recv(4096))
            parser = dialect.MAVLink(None)
            parser.robust_parsing = True
            ours = [m for d in got for m in (parser.parse_buffer(d) or [])
                    if m.get_type() != "BAD_DATA" and m.get_srcSystem() == ids.vehicle_sysid(n)]
            assert ours == [], "the GCS port got our vehicle's traffic although --gcs-url moved the GCS link"
        out = (tmp_path / "out.txt").read_text()
        assert f"GCS link      : udpout:127.0.0.1:{gcs_port}" in out
        run = json.loads((tmp_path / "run" / "run.json").read_text())
        assert run["gcs_urls"][0].startswith(f"udpout:127.0.0.1:{gcs_port}?bind=127.0.0.1:{ids.gcs_local_port(n)}")
        assert proc.poll() is None
    finally:
        p.stop_all()
    assert wait_exit(proc, 5) is not None
