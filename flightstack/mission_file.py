"""A mission file given at start-up (`--mission FILE`): parsed, checked like an upload, stored.

The file formats (QGroundControl `.plan`, `QGC WPL 110`) are read by protocol.missionfiles, shared with the
ground CLI; each item then goes through the same check as an item uploaded over MAVLink
(flightstack.gcs.missions_service.validate_item), so a file the vehicle would refuse over the link is refused
here too, naming the item and the reason.
"""

from __future__ import annotations

from flightstack.gcs.missions_service import validate_item
from flightstack.navigator import MissionItem
from protocol import missionfiles
from protocol.mav import dialect


def load_mission_items(path: str, params) -> list[MissionItem]:
    """The stored-mission items of a mission file; ValueError naming the file and item when it is unusable."""
    try:
        mission = missionfiles.load(path)
    except (missionfiles.MissionFileError, OSError) as exc:
        raise ValueError(str(exc)) from None
    items = []
    for seq, it in enumerate(mission.items):
        x, y = missionfiles.to_wire_xy(it.frame, it.x, it.y)
        item = MissionItem(seq, it.frame, it.command, 1 if seq == 0 else 0, 1 if it.autocontinue else 0,
                           it.param1, it.param2, it.param3, it.param4, x, y, it.z)
        result, reason = validate_item(item, params)
        if result != dialect.MAV_MISSION_ACCEPTED:
            raise ValueError(f"{path}: item {seq} (command {it.command}): {reason}")
        items.append(item)
    if not items:
        raise ValueError(f"{path}: the mission has no items")
    return items
