"""End-to-end: the real SITL (scripts/start_sitl.sh) flown by the ground CLI alone, as subprocesses.

1. A full contact mission from the CLI: arm, takeoff, go to the surface, `force 4`, slide 1 m, retract, land,
   disarm; every command exits 0, and `status --json` (from a second ground station on the GCS port) shows the
   force within 0.2 N of the target while sliding.
2. The same mission from the shipped `.plan` file with `mission run --arm`, started on the ground.

Instance 97 (API port 14897, ids.api_port; 93, 89 if its ports are taken), 127.0.0.1 only; every process
started here is stopped.
GROUND_E2E_SPEED sets the simulator's --speed (default 2; the machine may run it slower).
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import signal
import subprocess
import threading
import time

import pytest

from protocol import ids
from tests.ground.cli_env import ENV, PY, ROOT

START = ROOT / "scripts" / "start_sitl.sh"
SPEED = float(os.environ.get("GROUND_E2E_SPEED", "2"))
PLAN = ROOT / "ground" / "missions" / "contact_task.plan"
# instance numbers whose four ports (4560, 14540, 14580, 18570 + N) no other test here uses (the GCS port 14550 is
# every instance's; tests run one vehicle at a time)
INSTANCES = (97, 93, 89)

pytestmark = [pytest.mark.slow, pytest.mark.skipif(not START.exists(), reason="scripts/start_sitl.sh missing")]


class Sitl:
    def __init__(self, instance: int, log_dir: pathlib.Path, duration_s: float = 400.0):
        self.instance = instance
        self.api = f"udpin:127.0.0.1:{ids.api_port(instance)}"
        self.gcs = f"udpin:127.0.0.1:{ids.GCS_PORT}"
        self.out = open(log_dir / "start_sitl.out", "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            ["bash", str(START), "--instance", str(instance), "--speed", str(SPEED), "--headless",
             "--log-dir", str(log_dir / "run"), "--duration", str(duration_s)],
            cwd=ROOT, stdout=self.out, stderr=subprocess.STDOUT, start_new_session=True, env=ENV)
        self.log_path = log_dir / "start_sitl.out"

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-3000:]

    def stop(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self.out.close()


def ground(url: str, *args: str, timeout: float = 120.0, cli_timeout: float = 5.0) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "ground", "--connect", url, "--timeout", str(cli_timeout), *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=ENV)


def ok(p: subprocess.CompletedProcess, what: str) -> dict | None:
    assert p.returncode == 0, f"{what}: exit {p.returncode}\nstdout: {p.stdout}\nstderr: {p.stderr[-2000:]}"
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        return None


def start(instances: tuple[int, ...], tmp_path: pathlib.Path) -> Sitl:
    """start_sitl.sh, then wait until `ground status` answers with a position. On a start that dies (a port of
    the instance taken by another test, or, on a loaded 2-core machine, the flight stack giving up before the
    simulator is up) the next instance number is tried."""
    logs = []
    for attempt, instance in enumerate(instances):
        d = tmp_path / f"try{attempt}-i{instance}"
        d.mkdir()
        s = Sitl(instance, d)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and s.proc.poll() is None:
            p = ground(s.api, "--json", "status", cli_timeout=3.0, timeout=30)
            if p.returncode == 0 and json.loads(p.stdout)["pos_ned_m"] is not None:
                return s
        s.stop()
        logs.append(f"instance {instance}: exit {s.proc.returncode}\n{s.log()}")
    pytest.fail("the SITL did not start:\n" + "\n".join(logs))


@pytest.fixture
def sitl(tmp_path_factory):
    """A fresh SITL for each mission: a failure in one leaves nothing behind for the other."""
    s = start(INSTANCES, tmp_path_factory.mktemp("sitl"))
    yield s
    s.stop()


def wait_disarmed(s: Sitl, timeout_s: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout_s
    snap = {}
    while time.monotonic() < deadline:
        p = ground(s.gcs, "--json", "status", timeout=30)
        if p.returncode == 0:
            snap = json.loads(p.stdout)
            if snap["armed"] is False and snap["landed_state"] == "ON_GROUND":
                return snap
        time.sleep(0.5)
    pytest.fail(f"still armed/in the air after {timeout_s} s: {snap}")


def test_contact_mission_from_the_cli(sitl):
    s = sitl
    # the vehicle starts sliding once the force is within AM_ENGAGE_TOL for AM_ENGAGE_T; hold it to 0.1 N
    r = ok(ground(s.api, "--json", "param", "set", "AM_ENGAGE_TOL", "0.1"), "param set")
    assert r["value"] == pytest.approx(0.1)
    # at --speed 2 on a loaded machine the seconds between two CLI processes are several simulated seconds:
    # give the arm -> takeoff gap more than the default 10 s before the vehicle disarms itself
    ok(ground(s.api, "--json", "param", "set", "COM_DISARM_PRFLT", "60"), "param set")
    ok(ground(s.api, "--json", "arm"), "arm")
    r = ok(ground(s.api, "--json", "takeoff", "2"), "takeoff 2")
    # PX4 raises a takeoff below MIS_TAKEOFF_ALT (default 2.5 m) to it, and the CLI follows
    assert r["effective_alt_m"] >= 2.0 and abs(r["alt_m"] - r["effective_alt_m"]) <= 0.2
    r = ok(ground(s.api, "--json", "goto", "0", "0", "-0.7"), "goto above the surface")
    assert r["error_m"] <= 0.1
    r = ok(ground(s.api, "--json", "force", "4"), "force 4")
    assert r["force_target_n"] == 4

    # slide 1 m north at 4 N, staying in contact; meanwhile a second ground station samples status --json
    slide = subprocess.Popen([PY, "-m", "ground", "--connect", s.api, "--timeout", "5", "--json", "contact", "task",
                              "--north", "1", "--speed", "0.15", "--stay"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    samples: list[dict] = []
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            p = ground(s.gcs, "--json", "status", timeout=30)
            if p.returncode == 0:
                samples.append(json.loads(p.stdout))

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    try:
        out, err = slide.communicate(timeout=240)
    finally:
        stop.set()
        th.join(40)
        if slide.poll() is None:
            slide.kill()
    assert slide.returncode == 0, f"contact task: exit {slide.returncode}\n{out}\n{err[-3000:]}"
    r = json.loads(out.strip().splitlines()[-1])
    assert abs(r["slid_m"] - 1.0) <= 0.1 and r["in_contact"] is True
    sliding = [x["contact"] for x in samples if x.get("contact") and x["contact"]["state"] == "SLIDE"]
    assert sliding, f"no status sample while sliding: {[x.get('contact') for x in samples]}"
    for c in sliding:
        assert c["force_target_n"] == pytest.approx(4.0)
        assert abs(c["force_measured_n"] - c["force_target_n"]) <= 0.2, c

    r = ok(ground(s.api, "--json", "contact", "retract"), "contact retract")
    assert r["in_contact"] is False
    ok(ground(s.api, "--json", "land"), "land")
    ok(ground(s.api, "--json", "disarm"), "disarm")
    snap = ok(ground(s.api, "--json", "status"), "status")
    assert snap["armed"] is False and snap["landed_state"] == "ON_GROUND"


def test_contact_mission_from_a_plan_file(sitl):
    s = sitl
    ok(ground(s.api, "--json", "param", "set", "AM_ENGAGE_TOL", "0.1"), "param set")
    # from the ground: `--arm` arms, MISSION_START starts it, the takeoff item lifts the vehicle
    p = ground(s.api, "--json", "--wait-timeout", "300", "mission", "run", "--arm", str(PLAN), timeout=330)
    r = ok(p, "mission run")
    assert r["reached"] == [0, 1, 2, 3, 4] and r["count"] == 5
    texts = [e["text"] for e in map(json.loads, p.stderr.splitlines()) if e.get("event") == "statustext"]
    assert any(t.startswith("Contact: engaged") for t in texts), texts  # the contact item really ran
    assert "Contact task done" in texts, texts
    wait_disarmed(s)
    ok(ground(s.api, "--json", "disarm"), "disarm")
    # the vehicle holds the mission: download it back and compare with the file
    down = ok(ground(s.api, "--json", "mission", "download", str(pathlib.Path(s.log_path).parent / "back.plan")),
              "mission download")
    assert [it["command"] for it in down["items"]] == [22, 16, 39100, 39101, 21]
