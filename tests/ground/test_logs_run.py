"""Logs of a real run (scripts/start_sitl.sh --mission ground/missions/contact_task.plan: armed on the
ground, take-off, contact at 4 N, slide, retract, land, disarm), with a foreign vehicle and a foreign ground
station talking to the flight stack's GCS link the whole time:

- gcs.tlog holds each frame once (no frame repeated within one write), both directions recoverable from the
  source ids (the vehicle's frames are the ones sent);
- `ground log analyze` takes the log's own vehicle and lists the others, never mixing a foreign position into
  the tracking error; `--sysid` analyses the foreign vehicle, whose chunked STATUSTEXT (each chunk sent twice,
  interleaved with another system's chunks of the same id) is reassembled exactly;
- the gcs.tlog and the sim.tlog of the run agree on every figure both can compute, to the GCS streams'
  sample period.

At --speed 4 (9 s of wall time in flight, whatever the machine's load: the foreign sender runs on wall time).
Instance 77 (sim 4637, API 14617, local ports 14657 and 18647); every process started here is stopped.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import threading
import time

import pytest

from ground.logs.reader import read_tlog
from protocol import ids
from protocol.mav import dialect
from tests.ground.cli_env import ENV, PY, ROOT

pytestmark = pytest.mark.slow

INSTANCE = 77
DURATION_S = 36.0  # the mission disarms at about 29 s
FOREIGN = 42  # a second vehicle heard on the shared GCS port
LONG_TEXT = "Foreign vehicle: kept the old mission because the upload was refused by the range check"  # 2 chunks


def _chunks(text: str, msg_id: int, src: int) -> list[bytes]:
    enc = dialect.MAVLink(None, src, 1)
    parts = [text[i : i + 50] for i in range(0, len(text), 50)]
    return [
        dialect.MAVLink_statustext_message(dialect.MAV_SEVERITY_WARNING, p.encode(), msg_id, k).pack(enc)
        for k, p in enumerate(parts)
    ]


def _foreign_sender(stop: threading.Event, port: int) -> None:
    """A foreign vehicle (HEARTBEAT, a position 1 km away, a chunked STATUSTEXT whose chunks come twice and
    interleaved with another system's chunks of the same id) and a foreign ground station, at 20 Hz."""
    veh = dialect.MAVLink(None, FOREIGN, 1)
    gcs = dialect.MAVLink(None, 254, 190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dest = ("127.0.0.1", port)
    k = 0
    try:
        deadline = time.monotonic() + 120
        while not stop.is_set() and time.monotonic() < deadline:
            frames = [
                dialect.MAVLink_heartbeat_message(
                    dialect.MAV_TYPE_QUADROTOR, dialect.MAV_AUTOPILOT_PX4, 0xD9, 0, dialect.MAV_STATE_ACTIVE, 3
                ).pack(veh),
                dialect.MAVLink_local_position_ned_message(k * 50, 1000.0, 0.0, -5.0, 0.0, 0.0, 0.0).pack(veh),
                dialect.MAVLink_heartbeat_message(
                    dialect.MAV_TYPE_GCS, dialect.MAV_AUTOPILOT_INVALID, 0, 0, dialect.MAV_STATE_ACTIVE, 3
                ).pack(gcs),
            ]
            if k % 20 == 5:  # once a second: chunk 0 twice, the other system's chunk 0, chunk 1 twice
                a = _chunks(LONG_TEXT, 7, FOREIGN)
                b = _chunks("Ground station says something else entirely, long enough for two", 7, 254)
                frames += [a[0], a[0], b[0], a[1], b[1], a[1]]
            for f in frames:
                with contextlib.suppress(OSError):
                    sock.sendto(bytes(f), dest)
            k += 1
            stop.wait(0.05)
    finally:
        sock.close()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("logrun")
    out = open(d / "start_sitl.out", "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(
        ["bash", str(ROOT / "scripts" / "start_sitl.sh"), "--instance", str(INSTANCE), "--speed", "4",
         "--mission", str(ROOT / "ground" / "missions" / "contact_task.plan"), "--duration", str(DURATION_S),
         "--headless", "--log-dir", str(d / "run")],
        cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True, env=ENV)  # fmt: skip
    stop = threading.Event()
    th = threading.Thread(target=_foreign_sender, args=(stop, ids.gcs_local_port(INSTANCE)), daemon=True)
    th.start()
    try:
        rc = proc.wait(180)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)
        rc = None
    finally:
        stop.set()
        th.join(5)
        out.close()
    assert rc == 0, (d / "start_sitl.out").read_text()[-3000:]
    return d / "run"


def _analyze(path, *extra) -> dict:
    p = subprocess.run([PY, "-m", "ground", "log", "analyze", str(path), "--json", *extra], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_gcs_tlog_holds_each_frame_once_and_both_directions(run):
    me = ids.vehicle_sysid(INSTANCE)
    seen: dict[tuple, int] = {}
    data = (run / "gcs.tlog").read_bytes()
    p, n_sent, n_recv, repeats = 0, 0, 0, 0
    while p + 9 <= len(data):
        ts, fr = data[p : p + 8], data[p + 8 :]
        assert fr[0] == 0xFD, "MAVLink 2 only"
        n = 10 + fr[1] + 2 + (13 if fr[2] & 1 else 0)
        if fr[5] == me and fr[6] == 1:  # sent (received frames may come twice: the sender repeats chunks)
            key = (ts, bytes(fr[:n]))  # same write (timestamp), same bytes: the same frame logged twice
            repeats += key in seen
            seen[key] = 1
            n_sent += 1
        else:
            n_recv += 1
        p += 8 + n
    assert p == len(data) and repeats == 0 and n_sent > 500 and n_recv > 60
    log = read_tlog(run / "gcs.tlog", messages=["HEARTBEAT"])
    hb = log["HEARTBEAT"]
    mine = int(((hb.sysid == me) & (hb.compid == 1)).sum())
    assert DURATION_S - 2 <= mine <= DURATION_S + 2, mine  # 1 Hz, once (it was twice: one copy per link)
    assert {(FOREIGN, 1), (254, 190)} <= set(zip(hb.sysid.tolist(), hb.compid.tolist(), strict=True))


def test_analysis_takes_its_own_vehicle_and_lists_the_others(run):
    me = ids.vehicle_sysid(INSTANCE)
    a = _analyze(run / "gcs.tlog")
    s = a["summary"]
    assert s["vehicle"] == f"{me}/1"
    assert s["other_systems"][f"{FOREIGN}/1"]["type"] == "MAV_TYPE_QUADROTOR"
    assert s["other_systems"][f"{FOREIGN}/1"]["records"] > 30 and s["other_systems"]["254/190"]["records"] > 30
    assert any("other systems not analysed" in w for w in a["warnings"])
    # the foreign vehicle sits 1 km away: mixed in, it would be a 1000 m error
    for axis in ("x", "y", "z"):
        assert a["tracking"]["axes"][axis]["all"]["max_abs_m"] < 1.0
    assert all(e["sysid"] == me for e in s["statustext"]) and s["statustext"], s["statustext"]
    assert s["modes"] and s["arming_source"] == "HEARTBEAT.base_mode"
    assert [x["armed"] for x in s["arming"]] == [True, False]
    # the foreign vehicle, chosen: its chunked text exactly, once per second it was sent
    f = _analyze(run / "gcs.tlog", "--sysid", str(FOREIGN))
    texts = [e for e in f["summary"]["statustext"] if e["text"].startswith("Foreign")]
    assert texts and all(e["text"] == LONG_TEXT and not e.get("incomplete") for e in texts), texts[:3]
    assert f["tracking"] is None or f["tracking"]["axes"]["x"]["all"]["max_abs_m"] > 900


def test_gcs_and_sim_logs_agree(run):
    """Every figure both logs give, to the GCS streams' sample periods: arming from the 1 Hz HEARTBEAT (sim.tlog:
    every step), positions, references and contact at 10 Hz (sim.tlog: 1 kHz)."""
    g = _analyze(run / "gcs.tlog")
    m = _analyze(run / "sim.tlog")
    assert g["summary"]["vehicle"] == m["summary"]["vehicle"]
    res = g["phases"]["resolution_s"]  # the coarsest period of the phase signals in gcs.tlog (heartbeat: 1 s)
    assert res <= 1.01 and m["phases"]["resolution_s"] <= 0.0011
    assert g["summary"]["duration_s"] == pytest.approx(m["summary"]["duration_s"], abs=0.2)
    assert [x["armed"] for x in g["summary"]["arming"]] == [x["armed"] for x in m["summary"]["arming"]] == [True, False]
    for a, b in zip(g["summary"]["arming"], m["summary"]["arming"], strict=True):
        assert a["t_s"] == pytest.approx(b["t_s"], abs=res)
    assert [e["phase"] for e in g["phases"]["intervals"]] == [e["phase"] for e in m["phases"]["intervals"]] == [
        "on_ground", "in_air", "in_contact", "in_air", "on_ground", "disarmed"]  # fmt: skip
    for k, v in m["phases"]["duration_s"].items():
        # in the air and in contact: bounded by 10 Hz samples; the others also by the 1 Hz arming
        tol = 0.25 if k in ("in_air", "in_contact") else res + 0.25
        assert g["phases"]["duration_s"][k] == pytest.approx(v, abs=tol), k
    for sec, unit, tol in (("tracking", "m", 0.002), ("attitude", "rad", 0.002)):
        assert g[sec]["window_s"] == pytest.approx(m[sec]["window_s"], abs=0.2)
        for axis, st in m[sec]["axes"].items():
            gs = g[sec]["axes"][axis]
            for part in ("window", "steady_state"):
                for key in (f"rms_{unit}", f"mean_{unit}"):
                    assert gs[part][key] == pytest.approx(st[part][key], rel=0.1, abs=tol), (sec, axis, part, key)
            for phase in ("in_air", "in_contact"):
                for key in (f"rms_{unit}", f"mean_{unit}"):
                    assert g[sec]["phases"][phase][axis][key] == pytest.approx(
                        m[sec]["phases"][phase][axis][key], rel=0.1, abs=tol
                    ), (sec, axis, phase, key)
    gc, mc = g["contact"], m["contact"]
    assert gc["t_contact_s"] == pytest.approx(mc["t_contact_s"], abs=0.15)
    assert gc["time_in_contact_s"] == pytest.approx(mc["time_in_contact_s"], abs=0.25)
    assert gc["force_peak_in_contact_n"] == pytest.approx(mc["force_peak_in_contact_n"], rel=0.02)
    for key in ("rms_n", "mean_force_n", "mean_target_n"):
        assert gc["after_transient"][key] == pytest.approx(mc["after_transient"][key], rel=0.05, abs=0.01), key
    assert g["saturation"]["any_rotor_s"] == pytest.approx(m["saturation"]["any_rotor_s"], abs=0.5)
