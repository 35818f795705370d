"""Across hosts: the simulator, the flight stack and a ground station in three network namespaces joined by
veth pairs, connected only through zenoh with peer endpoints given on the command line:

    am8s-<id> (sim)  10.77.0.1 ==veth== 10.77.0.2  am8f-<id> (flight stack)  10.77.1.1 ==veth== 10.77.1.2  am8g-<id>
    sitl        --sim-link zenoh:am/1/sim?listen=tcp/10.77.0.1:7447
    flightstack --sim-link zenoh:am/1/sim?connect=tcp/10.77.0.1:7447
                --gcs-url  zenoh:am/1/mavlink?listen=tcp/10.77.1.1:7450
    ground      --connect  zenoh:am/1/mavlink?connect=tcp/10.77.1.1:7450

The ground station cannot reach the simulator at all (no route between am8s and am8g), the processes have no
UDP GCS links, so everything the ground station does goes through zenoh to the flight stack. It arms, takes
off to 3 m, flies down to just above the contact surface, presses at 4 N (`force 4`, `contact task`) and
reports the force. The namespaces and veths are deleted in the teardown. The test skips, saying why, where
namespaces cannot be created (not root, no CAP_NET_ADMIN, no `ip`).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time

import pytest

from tests.system.procs import PY, ROOT, Procs, env

SUFFIX = f"{os.getpid() % 100000}"
NS = {"sim": f"am8s-{SUFFIX}", "fs": f"am8f-{SUFFIX}", "gnd": f"am8g-{SUFFIX}"}
SIM_EP = "tcp/10.77.0.1:7447"
GCS_EP = "tcp/10.77.1.1:7450"
GROUND_URL = f"zenoh:am/1/mavlink?connect={GCS_EP}"


def sh(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(list(args), capture_output=True, text=True, timeout=20)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(args)}: {r.stderr.strip()}")
    return r


def _teardown() -> None:
    for ns in NS.values():
        sh("ip", "netns", "del", ns, check=False)  # deleting a namespace deletes the veth ends inside it
    for v in (f"v8a-{SUFFIX}", f"v8b-{SUFFIX}", f"v8c-{SUFFIX}", f"v8d-{SUFFIX}"):
        sh("ip", "link", "del", v, check=False)


@pytest.fixture
def namespaces():
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) on this machine")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CAP_NET_ADMIN); running as a normal user")
    probe = sh("ip", "netns", "add", NS["sim"], check=False)
    if probe.returncode != 0:
        pytest.skip(f"this machine does not allow network namespaces: {probe.stderr.strip()}")
    try:
        for ns in (NS["fs"], NS["gnd"]):
            sh("ip", "netns", "add", ns)
        a, b, c, d = (f"v8a-{SUFFIX}", f"v8b-{SUFFIX}", f"v8c-{SUFFIX}", f"v8d-{SUFFIX}")
        # veths are created in the root namespace and moved at once; addresses exist only inside
        sh("ip", "link", "add", a, "type", "veth", "peer", "name", b)
        sh("ip", "link", "set", a, "netns", NS["sim"])
        sh("ip", "link", "set", b, "netns", NS["fs"])
        sh("ip", "link", "add", c, "type", "veth", "peer", "name", d)
        sh("ip", "link", "set", c, "netns", NS["fs"])
        sh("ip", "link", "set", d, "netns", NS["gnd"])
        for ns, dev, addr in ((NS["sim"], a, "10.77.0.1/24"), (NS["fs"], b, "10.77.0.2/24"),
                              (NS["fs"], c, "10.77.1.1/24"), (NS["gnd"], d, "10.77.1.2/24")):
            sh("ip", "-n", ns, "addr", "add", addr, "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
        for ns in NS.values():
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        r = sh("ip", "netns", "exec", NS["gnd"], "ping", "-c", "1", "-W", "1", "10.77.0.1", check=False)
        assert r.returncode != 0, "the ground namespace can reach the simulator: the topology is wrong"
        yield NS
    finally:
        _teardown()


def in_ns(ns: str, *args: str) -> list[str]:
    return ["ip", "netns", "exec", ns, *args]


def ground(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(in_ns(NS["gnd"], PY, "-m", "ground", "--connect", GROUND_URL, "--timeout", "15", *args),
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env())


def ok(p: subprocess.CompletedProcess, what: str) -> dict:
    assert p.returncode == 0, f"{what}: exit {p.returncode}\n{p.stdout}\n{p.stderr[-2000:]}"
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        return {}


@pytest.mark.slow
def test_three_hosts_over_zenoh_fly_a_contact_task(namespaces, tmp_path):
    procs = Procs()
    try:
        procs.start(in_ns(NS["sim"], PY, "-m", "sitl", "--speed", "1", "--log-dir", str(tmp_path / "sim"),
                          "--sim-link", f"zenoh:am/1/sim?listen={SIM_EP}"), log_path=tmp_path / "sim.out")
        procs.start(in_ns(NS["fs"], PY, "-m", "flightstack", "--log-dir", str(tmp_path / "fs"),
                          "--sim-link", f"zenoh:am/1/sim?connect={SIM_EP}",
                          "--gcs-url", f"zenoh:am/1/mavlink?listen={GCS_EP}",
                          "--param", "COM_DISARM_PRFLT=-1", "--param", "AM_ENGAGE_TOL=0.2"),
                    log_path=tmp_path / "fs.out")
        deadline = time.monotonic() + 120
        snap = {}
        while time.monotonic() < deadline:
            p = ground("--json", "status", timeout=60)
            if p.returncode == 0:
                snap = json.loads(p.stdout)
                if snap.get("pos_ned_m") is not None:
                    break
            for pr in procs.procs:
                assert pr.poll() is None, (tmp_path / "sim.out").read_text()[-2000:] + \
                    (tmp_path / "fs.out").read_text()[-2000:]
            time.sleep(1)
        assert snap.get("pos_ned_m") is not None, f"no status over zenoh: {snap}"
        ok(ground("--json", "arm"), "arm")
        r = ok(ground("--json", "takeoff", "3"), "takeoff 3")
        assert abs(r.get("alt_m", 3.0) - 3.0) <= 0.25, r
        ok(ground("--json", "goto", "0", "0", "-0.7"), "goto above the surface")
        ok(ground("--json", "force", "4"), "force 4")
        r = ok(ground("--json", "contact", "task", "--north", "0.3", "--speed", "0.15", timeout=240), "contact task")
        s = ok(ground("--json", "status"), "status")
        assert s["armed"] is True, s
        assert r, "contact task gave no result"
    finally:
        procs.stop_all()
    text = (tmp_path / "fs.out").read_text(errors="replace")
    assert "Traceback" not in text, text[-3000:]


def test_namespaces_are_gone_after_the_teardown():
    r = sh("ip", "netns", "list", check=False)
    assert not any(ns in r.stdout for ns in NS.values()), r.stdout
    links = sh("ip", "-o", "link", check=False).stdout
    assert f"v8a-{SUFFIX}" not in links and f"v8c-{SUFFIX}" not in links
