"""Mission files: QGroundControl `.plan` JSON and the `QGC WPL 110` text format, read and written.

A mission is a list of `MissionItem` in MAVLink's terms (command, frame, param1..7). Positions keep their
natural units here (degrees and metres for global frames, NED metres for local frames); the conversion to
the integer fields of MISSION_ITEM_INT happens in `to_wire_xy` / `from_wire_xy`, so a file written after a
download reads back the same numbers.

Errors: a malformed file raises `MissionFileError` whose message names the line (WPL) or the JSON field path
(`.plan`), e.g. ``mission.items[2].params[4]: expected a number or null, got "abc"``. Nothing is uploaded
from a file that does not parse completely.

`QGC WPL 110`: a header line, then one item per line, tab-separated (any whitespace accepted): ``seq current
frame command p1 p2 p3 p4 x y z autocontinue``. As QGroundControl reads and writes it, line seq 0 is the
planned home position and is not part of the mission that is uploaded.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import struct

# MAV_FRAME values (common.xml)
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})  # x, y are latitude, longitude in degrees
LOCAL_FRAMES = frozenset({1, 4, 7, 8, 9, 20, 21, 22, 23})  # x, y are metres
KNOWN_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES | {FRAME_MISSION}

WPL_HEADER = "QGC WPL 110"


class MissionFileError(ValueError):
    """A mission file that cannot be used; the message names the file and the line or field."""


@dataclasses.dataclass
class MissionItem:
    """One mission item, units as MAVLink defines them for its command.

    x, y: latitude, longitude in degrees (global frames), north, east metres (local NED frames), or plain
    param5/param6 values (MAV_FRAME_MISSION). z: altitude in metres as the frame says (AMSL, relative to
    home), local down in metres, or param7.
    """

    command: int
    frame: int = FRAME_MISSION
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True
    current: bool = False

    @property
    def params(self) -> list[float]:
        return [self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z]

    def to_json(self) -> dict:
        return {
            "command": self.command,
            "frame": self.frame,
            "params": [_json_num(v) for v in self.params],
            "autocontinue": self.autocontinue,
        }


@dataclasses.dataclass
class Mission:
    items: list[MissionItem]
    home: tuple[float, float, float] | None = None  # planned home: lat deg, lon deg, alt m AMSL


# --- wire conversion (MISSION_ITEM_INT x, y) ----------------------------------------------------------------
def to_wire_xy(frame: int, x: float, y: float) -> tuple[int, int]:
    """MISSION_ITEM_INT x, y: degE7 for global frames, metres * 1e4 for local frames, else rounded values."""
    if frame in GLOBAL_FRAMES:
        scale = 1e7
    elif frame in LOCAL_FRAMES:
        scale = 1e4
    else:
        scale = 1.0
    return _to_int32(x, scale), _to_int32(y, scale)


def from_wire_xy(frame: int, x: int, y: int) -> tuple[float, float]:
    if frame in GLOBAL_FRAMES:
        return x * 1e-7, y * 1e-7
    if frame in LOCAL_FRAMES:
        return x * 1e-4, y * 1e-4
    return float(x), float(y)


def _to_int32(v: float, scale: float) -> int:
    if not math.isfinite(v):
        return 0
    return max(-(2**31), min(2**31 - 1, int(round(v * scale))))


def _json_num(v: float):
    return None if not math.isfinite(v) else (int(v) if float(v).is_integer() and abs(v) < 1e15 else v)


# --- reading ------------------------------------------------------------------------------------------------
def load(path: str | pathlib.Path) -> Mission:
    """Read a `.plan` or `QGC WPL 110` file (recognised by content, not by name)."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise MissionFileError(f"{p}: cannot read: {e.strerror or e}") from e
    except UnicodeDecodeError as e:
        raise MissionFileError(f"{p}: not a text file ({e.reason} at byte {e.start})") from e
    stripped = text.lstrip()
    if stripped.startswith("QGC WPL"):
        return parse_wpl(text, name=str(p))
    if stripped.startswith("{"):
        return parse_plan(text, name=str(p))
    raise MissionFileError(f"{p}: line 1: neither a QGroundControl .plan (JSON) nor a '{WPL_HEADER}' file")


def parse_plan(text: str, name: str = "<plan>") -> Mission:
    """Parse QGroundControl `.plan` JSON (mission.items of type SimpleItem, mission.plannedHomePosition)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise MissionFileError(f"{name}: line {e.lineno} column {e.colno}: invalid JSON: {e.msg}") from e
    if not isinstance(doc, dict):
        raise MissionFileError(f"{name}: top level: expected a JSON object")
    if doc.get("fileType", "Plan") != "Plan":
        raise MissionFileError(f'{name}: fileType: expected "Plan", got {doc.get("fileType")!r}')
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise MissionFileError(f"{name}: mission: missing or not an object")
    items_json = mission.get("items")
    if not isinstance(items_json, list):
        raise MissionFileError(f"{name}: mission.items: missing or not a list")
    items: list[MissionItem] = []
    for i, it in enumerate(items_json):
        items.append(_plan_item(it, f"{name}: mission.items[{i}]"))
    home = None
    if "plannedHomePosition" in mission and mission["plannedHomePosition"] is not None:
        h = mission["plannedHomePosition"]
        where = f"{name}: mission.plannedHomePosition"
        if not isinstance(h, list) or len(h) != 3:
            raise MissionFileError(f"{where}: expected [latitude deg, longitude deg, altitude m AMSL]")
        home = tuple(_num(v, f"{where}[{k}]") for k, v in enumerate(h))
    return Mission(items=items, home=home)  # type: ignore[arg-type]


def _plan_item(it, where: str) -> MissionItem:
    if not isinstance(it, dict):
        raise MissionFileError(f"{where}: expected an object")
    kind = it.get("type", "SimpleItem")
    if kind != "SimpleItem":
        detail = it.get("complexItemType", kind)
        raise MissionFileError(f"{where}.type: only SimpleItem is supported, got {detail!r}")
    command = _int(it.get("command"), f"{where}.command", 0, 65535)
    frame = _int(it.get("frame", FRAME_MISSION), f"{where}.frame", 0, 255)
    if frame not in KNOWN_FRAMES:
        raise MissionFileError(f"{where}.frame: unknown MAV_FRAME {frame}")
    params = it.get("params")
    if not isinstance(params, list) or len(params) != 7:
        raise MissionFileError(f"{where}.params: expected a list of 7 numbers or nulls")
    vals = [_num_or_nan(v, f"{where}.params[{k}]") for k, v in enumerate(params)]
    if math.isnan(vals[6]) and isinstance(it.get("Altitude"), int | float) and frame in GLOBAL_FRAMES:
        vals[6] = float(it["Altitude"])
    autocontinue = it.get("autoContinue", True)
    if not isinstance(autocontinue, bool):
        raise MissionFileError(f"{where}.autoContinue: expected true or false, got {autocontinue!r}")
    return MissionItem(command, frame, *vals, autocontinue=autocontinue)


def _num(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise MissionFileError(f"{where}: expected a number, got {json.dumps(v)}")
    return float(v)


def _num_or_nan(v, where: str) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise MissionFileError(f"{where}: expected a number or null, got {json.dumps(v)}")
    return float(v)


def _int(v, where: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        else:
            raise MissionFileError(f"{where}: expected an integer, got {json.dumps(v)}")
    if not lo <= v <= hi:
        raise MissionFileError(f"{where}: {v} out of range {lo}..{hi}")
    return v


WPL_FIELDS = (
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "x",
    "y",
    "z",
    "autocontinue",
)


def parse_wpl(text: str, name: str = "<wpl>") -> Mission:
    """Parse `QGC WPL 110`; line seq 0 is the planned home position (not uploaded)."""
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if first is None:
        raise MissionFileError(f"{name}: line 1: empty file, expected '{WPL_HEADER}'")
    if lines[first].strip() != WPL_HEADER:
        raise MissionFileError(
            f"{name}: line {first + 1}: expected header '{WPL_HEADER}', got {lines[first]!r}"
        )
    rows: list[tuple[int, list[str]]] = []
    for i in range(first + 1, len(lines)):
        ln = lines[i].strip()
        if not ln or ln.startswith("#"):
            continue
        fields = ln.split("\t") if "\t" in ln else ln.split()
        fields = [f.strip() for f in fields]
        if len(fields) != 12:
            raise MissionFileError(
                f"{name}: line {i + 1}: expected 12 fields ({' '.join(WPL_FIELDS)}), got {len(fields)}"
            )
        rows.append((i + 1, fields))
    home = None
    items: list[MissionItem] = []
    for idx, (lineno, f) in enumerate(rows):
        seq = _wpl_int(f[0], name, lineno, "seq")
        if seq != idx:
            raise MissionFileError(f"{name}: line {lineno}: field seq: expected {idx}, got {seq}")
        current = _wpl_int(f[1], name, lineno, "current", 0, 1)
        frame = _wpl_int(f[2], name, lineno, "frame", 0, 255)
        if frame not in KNOWN_FRAMES:
            raise MissionFileError(f"{name}: line {lineno}: field frame: unknown MAV_FRAME {frame}")
        command = _wpl_int(f[3], name, lineno, "command", 0, 65535)
        vals = [_wpl_float(f[4 + k], name, lineno, WPL_FIELDS[4 + k]) for k in range(7)]
        autocontinue = _wpl_int(f[11], name, lineno, "autocontinue", 0, 1)
        if seq == 0:
            home = (vals[4], vals[5], vals[6])
            continue
        items.append(
            MissionItem(command, frame, *vals, autocontinue=bool(autocontinue), current=bool(current))
        )
    return Mission(items=items, home=home)


def _wpl_int(s: str, name: str, lineno: int, field: str, lo: int = -(2**31), hi: int = 2**31 - 1) -> int:
    try:
        v = int(s)
    except ValueError:
        try:
            fv = float(s)
        except ValueError:
            fv = math.nan
        if not (math.isfinite(fv) and fv.is_integer()):
            raise MissionFileError(f"{name}: line {lineno}: field {field}: {s!r} is not an integer") from None
        v = int(fv)
    if not lo <= v <= hi:
        raise MissionFileError(f"{name}: line {lineno}: field {field}: {v} out of range {lo}..{hi}")
    return v


def _wpl_float(s: str, name: str, lineno: int, field: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise MissionFileError(f"{name}: line {lineno}: field {field}: {s!r} is not a number") from None


# --- writing ------------------------------------------------------------------------------------------------
def dump_plan(mission: Mission) -> str:
    items = []
    for i, it in enumerate(mission.items):
        items.append(
            {
                "AMSLAltAboveTerrain": None,
                "Altitude": _json_num(it.z) if it.frame in GLOBAL_FRAMES else None,
                "AltitudeMode": 1 if it.frame == FRAME_GLOBAL_RELATIVE_ALT else 2,
                "autoContinue": it.autocontinue,
                "command": it.command,
                "doJumpId": i + 1,
                "frame": it.frame,
                "params": [_json_num(v) for v in it.params],
                "type": "SimpleItem",
            }
        )
    home = list(mission.home) if mission.home is not None else [0, 0, 0]
    doc = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 5,
            "firmwareType": 12,  # MAV_AUTOPILOT_PX4
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 2,
            "items": items,
            "plannedHomePosition": home,
            "vehicleType": 2,  # MAV_TYPE_QUADROTOR
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return json.dumps(doc, indent=4) + "\n"


def dump_wpl(mission: Mission) -> str:
    out = [WPL_HEADER]
    h = mission.home if mission.home is not None else (0.0, 0.0, 0.0)
    out.append(_wpl_line(0, True, FRAME_GLOBAL, 16, [0, 0, 0, 0, h[0], h[1], h[2]], True))
    for i, it in enumerate(mission.items):
        out.append(_wpl_line(i + 1, False, it.frame, it.command, it.params, it.autocontinue))
    return "\n".join(out) + "\n"


def _wpl_line(
    seq: int, current: bool, frame: int, command: int, params: list[float], autocontinue: bool
) -> str:
    def fmt(v: float) -> str:
        return "nan" if math.isnan(v) else _short(float(v))

    fields = [str(seq), str(int(current)), str(frame), str(command)] + [fmt(float(v)) for v in params]
    fields.append(str(int(autocontinue)))
    return "\t".join(fields)


def _short(v: float) -> str:
    """Shortest text of v; a value that is a float32 (downloaded from a vehicle) prints as its float32 text."""
    f32 = struct.unpack("<f", struct.pack("<f", v))[0] if abs(v) < 3.4e38 else None
    if f32 == v:
        for digits in range(1, 10):
            s = f"{v:.{digits}g}"
            if struct.unpack("<f", struct.pack("<f", float(s)))[0] == v:
                return repr(float(s))
    return repr(v)


def save(mission: Mission, path: str | pathlib.Path) -> None:
    """Write `.plan` JSON when the name ends in `.plan`, else `QGC WPL 110`."""
    p = pathlib.Path(path)
    text = dump_plan(mission) if p.suffix.lower() == ".plan" else dump_wpl(mission)
    p.write_text(text, encoding="utf-8")
