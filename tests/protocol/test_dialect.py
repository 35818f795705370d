"""The private dialect: collides with no dialect shipped with pymavlink, its generated module is a fresh
generation of the XML, and pymavlink encodes and decodes every private message."""

from __future__ import annotations

import pathlib
import random
import struct
import xml.etree.ElementTree as ET

import gen_dialect
import pymavlink
import pytest

from protocol.mav import dialect

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUR_XML = ROOT / "protocol" / "dialect" / "aerial_manipulator.xml"
GENERATED = ROOT / "protocol" / "generated" / "aerial_manipulator.py"
V20 = pathlib.Path(pymavlink.__file__).parent / "dialects" / "v20"
INCLUDED = {"common.xml", "standard.xml", "minimal.xml"}  # ours includes these

MSG_ID_RANGE = range(24900, 24920)
CMD_RANGE = range(39100, 39120)


def _ours():
    root = ET.parse(OUR_XML).getroot()
    msgs = {int(m.get("id")): m.get("name") for m in root.iter("message")}
    cmds = {}
    enums = set()
    entries = set()
    for e in root.iter("enum"):
        if e.get("name") == "MAV_CMD":
            cmds.update({int(x.get("value")): x.get("name") for x in e.iter("entry")})
        else:
            enums.add(e.get("name"))
            entries.update(x.get("name") for x in e.iter("entry"))
    return msgs, cmds, enums, entries


def _theirs(path: pathlib.Path):
    root = ET.parse(path).getroot()
    msgs = {int(m.get("id")): m.get("name") for m in root.iter("message")}
    cmds = {}
    enums = set()
    entries = set()
    for e in root.iter("enum"):
        for x in e.iter("entry"):
            entries.add(x.get("name"))
            if e.get("name") == "MAV_CMD" and x.get("value") is not None:
                cmds[int(x.get("value"), 0)] = x.get("name")
        enums.add(e.get("name"))
    return msgs, cmds, enums, entries


def _shipped() -> list[pathlib.Path]:
    # (our own XML is there too after `scripts/gen_dialect.py --install`)
    paths = sorted(p for p in V20.glob("*.xml") if p.name not in INCLUDED and p.name != OUR_XML.name)
    assert len(paths) >= 10, f"expected pymavlink's dialect XMLs in {V20}"
    return paths


def test_our_ids_are_in_our_ranges():
    msgs, cmds, enums, _ = _ours()
    assert msgs and cmds and enums
    assert all(i in MSG_ID_RANGE for i in msgs), msgs
    assert all(c in CMD_RANGE for c in cmds), cmds


@pytest.mark.parametrize("path", _shipped(), ids=lambda p: p.name)
def test_no_collision_with_shipped_dialect(path):
    msgs, cmds, enums, entries = _ours()
    t_msgs, t_cmds, t_enums, t_entries = _theirs(path)
    assert not set(msgs) & set(t_msgs), f"message ids shared with {path.name}"
    assert not set(msgs.values()) & set(t_msgs.values()), f"message names shared with {path.name}"
    assert not set(cmds) & set(t_cmds), f"MAV_CMD values shared with {path.name}"
    assert not set(cmds.values()) & t_entries, f"MAV_CMD names shared with {path.name}"
    assert not enums & t_enums, f"enum names shared with {path.name}"
    assert not entries & t_entries, f"enum entry names shared with {path.name}"


def test_no_collision_with_included_common():
    msgs, cmds, enums, entries = _ours()
    for name in INCLUDED:
        t_msgs, t_cmds, t_enums, t_entries = _theirs(V20 / name)
        assert not set(msgs) & set(t_msgs)
        assert not set(cmds) & set(t_cmds)
        assert not enums & t_enums
        assert not (entries | set(cmds.values())) & t_entries


def test_generated_module_is_a_fresh_generation(tmp_path):
    out = tmp_path / "aerial_manipulator.py"
    gen_dialect.generate(out)
    fresh = out.read_text()
    committed = GENERATED.read_text()
    assert fresh == committed, "protocol/generated is stale or hand-edited: run scripts/gen_dialect.py"
    assert str(tmp_path) not in fresh


def test_install_puts_module_and_xml_where_pymavlink_tools_look(tmp_path):
    written = gen_dialect.install(GENERATED, tmp_path)
    assert sorted(p.name for p in written) == ["aerial_manipulator.py", "aerial_manipulator.xml"]
    assert (tmp_path / "aerial_manipulator.py").read_text() == GENERATED.read_text()
    assert gen_dialect.pymavlink_v20_dir() == V20


def _value(rng: random.Random, ftype: str):
    if ftype == "float":
        return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e3, 1e3)))[0]
    if ftype == "char":
        return "x"
    bits = int("".join(ch for ch in ftype if ch.isdigit()))
    if ftype.startswith("u"):
        return rng.randrange(2**bits)
    return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))


@pytest.mark.parametrize("msgid", sorted(_ours()[0]))
def test_pymavlink_encodes_and_decodes_private_message(msgid):
    cls = dialect.mavlink_map[msgid]
    assert cls.msgname == _ours()[0][msgid]
    rng = random.Random(msgid)
    for _ in range(20):
        fields = []
        for ftype, n in zip(cls.fieldtypes, [cls.array_lengths[o] for o in cls.orders], strict=True):
            fields.append([_value(rng, ftype) for _ in range(n)] if n else _value(rng, ftype))
        tx = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
        data = cls(*fields).pack(tx)
        rx = dialect.MAVLink(None, srcSystem=255, srcComponent=0)
        (m,) = rx.parse_buffer(data)
        assert m.get_msgId() == msgid
        for name, value in zip(cls.fieldnames, fields, strict=True):
            assert getattr(m, name) == value, name


@pytest.mark.parametrize("cmd", sorted(_ours()[1]))
def test_private_commands_travel_in_command_long(cmd):
    assert getattr(dialect, _ours()[1][cmd]) == cmd
    tx = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    data = dialect.MAVLink_command_long_message(1, 1, cmd, 0, 5.0, 0, 0, 0, 0, 0, 0).pack(tx)
    (m,) = dialect.MAVLink(None).parse_buffer(data)
    assert m.command == cmd and m.param1 == 5.0
