"""The ground CLI against the real SITL (scripts/start_sitl.sh, instance 44 or 45): the connection strings
pymavlink, MAVProxy and MAVSDK users type; an unknown parameter name is a bad argument (exit 2) with the
nearest names, at once; `ground watch` runs beside another command on the same API port; after a timeout or
Ctrl-C the CLI says what the vehicle is still doing and how to stop it. Exit codes: protocol/exitcodes.py."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest

from protocol import ids
from protocol.exitcodes import ExitCode
from tests.ground.cli_env import ENV, PY, ROOT
from tests.ground.test_cli_sitl import ground, ok, start

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    s = start((44, 45), tmp_path_factory.mktemp("sitl"))
    yield s
    s.stop()


def test_connection_strings_users_type(sitl):
    p = ids.api_port(sitl.instance)
    for url in (f"udp:127.0.0.1:{p}", f"udpin://0.0.0.0:{p}", f"udp://:{p}", f"127.0.0.1:{p}",
                f"udpout://127.0.0.1:{ids.api_local_port(sitl.instance)}"):
        r = ok(ground(url, "--json", "status"), f"status over {url}")
        assert r["sysid"] == ids.vehicle_sysid(sitl.instance), url
    for url, says in (("serial:/dev/ttyUSB0:57600", "serial links are not supported"),
                      ("udpbcast:127.255.255.255:14550", "not supported"), ("foo:1:2", "unknown scheme"),
                      ("udpout::14550", "needs the host")):
        r = ground(url, "status")
        assert r.returncode == ExitCode.BAD_ARGS, (url, r.stderr)
        assert says in r.stderr, r.stderr


def test_unknown_parameter_is_a_bad_argument_with_suggestions(sitl):
    for args in (("param", "get", "NTSM_X_LAMM"), ("param", "set", "NTSM_X_LAMM", "6")):
        t0 = time.monotonic()
        r = ground(sitl.api, "--json", *args)
        took = time.monotonic() - t0
        assert r.returncode == ExitCode.BAD_ARGS, r.stderr
        res = json.loads(r.stdout)
        assert res["outcome"] == "bad_args" and "NTSM_X_LAM" in res["suggestions"], res
        assert "did you mean NTSM_X_LAM" in r.stderr
        print(f"{' '.join(args)}: exit {r.returncode} after {took:.1f} s wall")
    r = ground(sitl.api, "param", "get", "NOT A NAME")
    assert r.returncode == ExitCode.BAD_ARGS and "not a parameter name" in r.stderr


def test_watch_beside_another_command_on_the_api_port(sitl):
    watch = subprocess.Popen([PY, "-m", "ground", "--connect", sitl.api, "--json", "watch", "--duration", "6"],
                             cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(2.5)  # watch holds the API port now
        r = ground(sitl.api, "--json", "status")
        assert r.returncode == 0, r.stderr
        assert f"using udpout:127.0.0.1:{ids.api_local_port(sitl.instance)}" in r.stderr
        out, err = watch.communicate(timeout=30)
    finally:
        if watch.poll() is None:
            watch.kill()
    assert watch.returncode == 0, err
    lines = [json.loads(ln) for ln in out.splitlines() if ln.strip()]
    assert len(lines) >= 4 and all(ln["event"] == "status" for ln in lines)


def test_after_a_timeout_or_ctrl_c_the_cli_says_what_the_vehicle_still_does(sitl):
    s = sitl
    ok(ground(s.api, "--json", "param", "set", "COM_DISARM_PRFLT", "60"), "param set")
    ok(ground(s.api, "--json", "arm"), "arm")
    ok(ground(s.api, "--json", "takeoff", "2"), "takeoff")
    r = ground(s.api, "--json", "--wait-timeout", "4", "goto", "40", "0", "-2")
    assert r.returncode == ExitCode.TIMEOUT, r.stderr
    res = json.loads(r.stdout)
    assert "still" in res.get("still_doing", ""), res
    assert "ground mode hold" in res["still_doing"] and "ground land" in res["still_doing"]
    # Ctrl-C while it flies back
    p = subprocess.Popen([PY, "-m", "ground", "--connect", s.api, "goto", "-40", "0", "-2"], cwd=ROOT, env=ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        for line in p.stderr:  # Ctrl-C once it is under way (reported as "flying")
            seen.append(line)
            if "ground goto: flying" in line:
                break
        time.sleep(2.0)
        p.send_signal(signal.SIGINT)
        err = "".join(seen) + p.stderr.read()
        p.wait(60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == ExitCode.INTERRUPTED, err
    assert "interrupted: Ctrl-C; the vehicle is still" in err and "ground mode hold" in err, err
    ok(ground(s.api, "--json", "mode", "hold"), "mode hold")
    ok(ground(s.api, "--json", "land"), "land")


def test_unknown_mode_suggests_the_nearest():
    r = ground("udpin:127.0.0.1:1", "mode", "poscl")  # checked before connecting
    assert r.returncode == ExitCode.BAD_ARGS and "did you mean POSCTL" in r.stderr, r.stderr
