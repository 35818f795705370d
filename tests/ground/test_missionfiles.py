"""Mission files: QGC .plan and QGC WPL 110, good and malformed, and the shipped example missions."""

from __future__ import annotations

import json
import math
import pathlib

import pytest

from protocol import missionfiles as mf
from protocol.mav import dialect

MISSIONS = pathlib.Path(__file__).resolve().parents[2] / "ground" / "missions"


def test_shipped_examples_parse_and_agree():
    for name in ("contact_task", "paper_spiral"):
        plan = mf.load(MISSIONS / f"{name}.plan")
        wpl = mf.load(MISSIONS / f"{name}.waypoints")
        assert [(i.command, i.frame) for i in plan.items] == [(i.command, i.frame) for i in wpl.items]
        for a, b in zip(plan.items, wpl.items, strict=True):
            assert a.params == pytest.approx(b.params, nan_ok=True)
        assert plan.home == pytest.approx(wpl.home)


def test_contact_example_content():
    items = mf.load(MISSIONS / "contact_task.plan").items
    cmds = [i.command for i in items]
    assert cmds == [dialect.MAV_CMD_NAV_TAKEOFF, dialect.MAV_CMD_NAV_WAYPOINT, dialect.MAV_CMD_AM_SET_FORCE_TARGET,
                    dialect.MAV_CMD_AM_CONTACT_TASK, dialect.MAV_CMD_NAV_LAND]
    task = items[3]
    assert (task.param1, task.param2, task.param3) == (4.0, 1.0, 0.0)  # 4 N, slide 1 m north
    assert task.x == 1  # retract (param5 travels in MISSION_ITEM_INT x)


def test_spiral_example_is_the_papers():
    tr = [i for i in mf.load(MISSIONS / "paper_spiral.plan").items if i.command == dialect.MAV_CMD_AM_TRAJECTORY]
    assert len(tr) == 1
    t = tr[0]
    assert (t.param1, t.param2, t.param3, t.param4, t.x) == (dialect.AM_TRAJECTORY_SPIRAL, 1.0, 0.5, 1.0, 20)


def test_plan_roundtrip(tmp_path):
    m = mf.Mission([
        mf.MissionItem(22, 3, 0, 0, 0, math.nan, 47.1, 8.2, 10.0),
        mf.MissionItem(16, 1, 1.0, 0.3, 0, math.nan, 1.25, -2.5, -3.0, autocontinue=False),
        mf.MissionItem(39102, 2, 1, 2.0, 0.5, 0.0, 12, 0, 0),
    ], home=(47.1, 8.2, 400.0))
    for name in ("m.plan", "m.waypoints"):
        p = tmp_path / name
        mf.save(m, p)
        back = mf.load(p)
        assert back.home == pytest.approx(m.home)
        assert len(back.items) == 3
        for a, b in zip(back.items, m.items, strict=True):
            assert (a.command, a.frame, a.autocontinue) == (b.command, b.frame, b.autocontinue)
            assert a.params == pytest.approx(b.params, nan_ok=True)


def test_wire_xy_scaling():
    assert mf.to_wire_xy(3, 47.3977421, 8.5455941) == (473977421, 85455941)
    assert mf.to_wire_xy(1, 1.23456, -2.0) == (12346, -20000)  # local NED: metres * 1e4
    assert mf.to_wire_xy(2, 20.0, 1.0) == (20, 1)  # MAV_FRAME_MISSION: plain param5/param6
    assert mf.from_wire_xy(1, 12346, -20000) == pytest.approx((1.2346, -2.0))
    assert mf.to_wire_xy(1, math.nan, 0.0) == (0, 0)


def test_qgc_plan_with_nulls_and_altitude_field():
    doc = {"fileType": "Plan", "mission": {"items": [
        {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 47.0, 8.0, None],
         "Altitude": 12.5, "autoContinue": True}], "plannedHomePosition": [47.0, 8.0, 500]}, "version": 1}
    m = mf.parse_plan(json.dumps(doc))
    assert m.items[0].z == 12.5 and math.isnan(m.items[0].param4)
    assert m.home == (47.0, 8.0, 500.0)


@pytest.mark.parametrize("mutate, where", [
    (lambda d: d["mission"]["items"][1]["params"].__setitem__(4, "north"), "mission.items[1].params[4]"),
    (lambda d: d["mission"]["items"][0].__setitem__("command", "takeoff"), "mission.items[0].command"),
    (lambda d: d["mission"]["items"][0].__setitem__("command", 70000), "mission.items[0].command"),
    (lambda d: d["mission"]["items"][2].__setitem__("params", [1, 2, 3]), "mission.items[2].params"),
    (lambda d: d["mission"]["items"][2].__setitem__("frame", 77), "mission.items[2].frame"),
    (lambda d: d["mission"]["items"][3].__setitem__("autoContinue", "yes"), "mission.items[3].autoContinue"),
    (lambda d: d["mission"]["items"][0].update(type="ComplexItem", complexItemType="survey"),
     "mission.items[0].type"),
    (lambda d: d["mission"].__setitem__("items", {}), "mission.items"),
    (lambda d: d.__delitem__("mission"), "mission"),
    (lambda d: d.__setitem__("fileType", "GeoFence"), "fileType"),
    (lambda d: d["mission"].__setitem__("plannedHomePosition", [1, 2]), "mission.plannedHomePosition"),
])
def test_malformed_plan_names_the_field(tmp_path, mutate, where):
    doc = json.loads((MISSIONS / "contact_task.plan").read_text())
    mutate(doc)
    p = tmp_path / "bad.plan"
    p.write_text(json.dumps(doc))
    with pytest.raises(mf.MissionFileError) as e:
        mf.load(p)
    assert f"{where}:" in str(e.value) or f"{where}." in str(e.value)
    assert str(p) in str(e.value)


def test_plan_json_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "bad.plan"
    p.write_text('{\n  "fileType": "Plan",\n  "mission": {"items": [1,]\n}\n')
    with pytest.raises(mf.MissionFileError, match=r"line 3 column \d+: invalid JSON"):
        mf.load(p)


GOOD_WPL = ("QGC WPL 110\n"
            "0\t1\t0\t16\t0\t0\t0\t0\t47.39\t8.54\t488\t1\n"
            "1\t0\t1\t22\t0\t0\t0\tnan\t0\t0\t-2\t1\n"
            "2\t0\t2\t39101\t4\t1\t0\t0.2\t1\t0\t0\t1\n")


def test_wpl_good():
    m = mf.parse_wpl(GOOD_WPL)
    assert m.home == (47.39, 8.54, 488.0)
    assert [i.command for i in m.items] == [22, 39101]
    assert m.items[1].param4 == 0.2 and m.items[1].x == 1.0


def test_wpl_space_separated_is_accepted():
    m = mf.parse_wpl(GOOD_WPL.replace("\t", "  "))
    assert len(m.items) == 2


@pytest.mark.parametrize("text, match", [
    ("QGC WPL 100\n", r"line 1: expected header 'QGC WPL 110'"),
    ("", r"line 1: empty file"),
    (GOOD_WPL + "3\t0\t2\t16\t0\t0\t0\n", r"line 5: expected 12 fields"),
    (GOOD_WPL + "3\t0\t2\tsixteen\t0\t0\t0\t0\t0\t0\t0\t1\n", r"line 5: field command: 'sixteen' is not an integer"),
    (GOOD_WPL + "3\t0\t2\t16\t0\tx\t0\t0\t0\t0\t0\t1\n", r"line 5: field param2: 'x' is not a number"),
    (GOOD_WPL + "5\t0\t2\t16\t0\t0\t0\t0\t0\t0\t0\t1\n", r"line 5: field seq: expected 3, got 5"),
    (GOOD_WPL + "3\t0\t99\t16\t0\t0\t0\t0\t0\t0\t0\t1\n", r"line 5: field frame: unknown MAV_FRAME 99"),
    (GOOD_WPL + "3\t0\t2\t16\t0\t0\t0\t0\t0\t0\t0\t2\n", r"line 5: field autocontinue: 2 out of range"),
])
def test_wpl_malformed_names_the_line(text, match):
    with pytest.raises(mf.MissionFileError, match=match):
        mf.parse_wpl(text, name="x.waypoints")


def test_unknown_format_and_missing_file(tmp_path):
    p = tmp_path / "m.txt"
    p.write_text("hello\n")
    with pytest.raises(mf.MissionFileError, match="line 1: neither"):
        mf.load(p)
    with pytest.raises(mf.MissionFileError, match="cannot read"):
        mf.load(tmp_path / "missing.plan")
    b = tmp_path / "bin.plan"
    b.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(mf.MissionFileError, match="not a text file"):
        mf.load(b)
