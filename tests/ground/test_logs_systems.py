"""Which vehicle a log's analysis takes, what else the log holds, and STATUSTEXT chunk reassembly, on logs
written with pymavlink (the reference codec) whose contents are known."""

from __future__ import annotations

import pytest

from ground.logs import analyze as an
from ground.logs import synth
from ground.logs.reader import read_tlog
from ground.logs.systems import select_vehicle
from protocol.mav import dialect

T0 = 1_760_000_000_000_000


def _text(w, t, src, text: str, msg_id: int, seq: int, sev=dialect.MAV_SEVERITY_INFO):
    w.write(T0 + t, src[0], src[1], dialect.MAVLink_statustext_message(sev, text.encode(), msg_id, seq))


def _hb(w, t, src, mav_type=dialect.MAV_TYPE_QUADROTOR, ap=dialect.MAV_AUTOPILOT_PX4, base=0x81):
    w.write(T0 + t, src[0], src[1], dialect.MAVLink_heartbeat_message(mav_type, ap, base, 6 << 16, 4, 3))


A = "A" * 50
B = "B" * 50


@pytest.fixture
def chunky(tmp_path):
    """Vehicle 1/1 (most records), vehicle 2/1, a GCS 255/190; chunked texts with repeats, interleaving, a
    reused id, a missing chunk and a message cut by the end of the log."""
    p = tmp_path / "gcs.tlog"
    me, other, gcs = (1, 1), (2, 1), (255, 190)
    with open(p, "wb") as f:
        w = synth._Writer(f)
        for k in range(5):
            _hb(w, k * 1000, me)
            _hb(w, k * 1000 + 1, gcs, dialect.MAV_TYPE_GCS, dialect.MAV_AUTOPILOT_INVALID, 0)
            w.write(T0 + k * 1000 + 2, *me, dialect.MAVLink_local_position_ned_message(k * 100, 0, 0, -2, 0, 0, 0))
        _hb(w, 10, other)
        w.write(T0 + 11, *other, dialect.MAVLink_local_position_ned_message(0, 1000.0, 0, -5, 0, 0, 0))
        _text(w, 100, me, A, 5, 0)
        _text(w, 101, me, A, 5, 0)  # a repeat (the old gcs.tlog logged every frame twice)
        _text(w, 102, other, B, 5, 0)  # another system, same id: its own message
        _text(w, 103, me, "end one", 5, 1)
        _text(w, 104, other, "end two", 5, 1)
        _text(w, 105, me, "plain", 0, 0)
        _text(w, 106, me, B, 5, 0)  # id 5 reused: a new message
        _text(w, 107, me, "x" * 50, 5, 2)  # chunk 1 never arrives
        _text(w, 108, me, "end", 5, 3)
        _text(w, 109, me, A, 9, 0)  # cut by the end of the log
    return p


def test_statustext_chunks_per_source_and_id(chunky):
    log = read_tlog(chunky)
    texts = an.statustexts(log, 0.0)
    mine = [(e["text"], bool(e.get("incomplete"))) for e in texts if e["sysid"] == 1]
    assert mine == [(A + "end one", False), ("plain", False), (B + "x" * 50 + "end", True), (A, True)]
    assert [e["text"] for e in texts if e["sysid"] == 2] == [B + "end two"]


def test_own_vehicle_by_default_others_listed(chunky):
    log = read_tlog(chunky)
    sel, info = select_vehicle(log)
    assert info["vehicle"] == "1/1" and info["selected_by"].startswith("default")
    assert set(info["other_systems"]) == {"2/1", "255/190"}
    assert info["other_systems"]["2/1"]["type"] == "MAV_TYPE_QUADROTOR"
    assert info["other_systems"]["255/190"]["records"] == 5
    assert set(sel["LOCAL_POSITION_NED"].sysid.tolist()) == {1}
    sel2, info2 = select_vehicle(log, sysid=2)
    assert info2["vehicle"] == "2/1" and info2["selected_by"] == "option"
    assert sel2["LOCAL_POSITION_NED"]["x"].tolist() == [1000.0]
    res = an.analyze(log)
    assert res.summary["vehicle"] == "1/1" and "1/1" not in res.summary["other_systems"]
    assert any("other systems not analysed" in w for w in res.warnings)
    assert [e["text"] for e in res.summary["statustext"]][:2] == [A + "end one", "plain"]


def test_log_without_vehicle_heartbeat_is_taken_whole(tmp_path):
    p = tmp_path / "x.tlog"
    synth.write_other_autopilot_tlog(p, duration_s=2.0)
    log = read_tlog(p)
    log.messages.pop("HEARTBEAT", None)
    sel, info = select_vehicle(log)
    assert info["vehicle"] is None and sel is log
