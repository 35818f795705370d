"""The one place pymavlink is imported: fixes MAVLink 2 and our private dialect before anything else.

Every other module gets pymavlink through here::

    from protocol.mav import dialect, mavutil

`dialect` is the generated module of protocol/dialect/aerial_manipulator.xml (common.xml included), also
registered as `pymavlink.dialects.v20.aerial_manipulator` so that `mavutil.mavlink_connection(...)` and
tools that take a dialect name (MAVProxy's `--dialect`, mavlogdump's `--dialect`) find it in-process.
"""

from __future__ import annotations

import os
import sys

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "aerial_manipulator"

import pymavlink.dialects.v20 as _v20  # noqa: E402

from protocol.generated import aerial_manipulator as dialect  # noqa: E402

sys.modules["pymavlink.dialects.v20.aerial_manipulator"] = dialect
_v20.aerial_manipulator = dialect

from pymavlink import mavutil  # noqa: E402

mavutil.set_dialect("aerial_manipulator")

# The standard modes protocol's AVAILABLE_MODES (435) and CURRENT_MODE (436) are in development.xml in pymavlink
# 2.4.50, not in common.xml: their classes come from pymavlink's generated development module (packed with our
# encoder, each class carries its own CRC extra); receivers parse them with a dialect that includes them.
from pymavlink.dialects.v20 import development as standard_modes  # noqa: E402

DIALECT_NAME = "aerial_manipulator"

__all__ = ["dialect", "mavutil", "DIALECT_NAME", "standard_modes"]
