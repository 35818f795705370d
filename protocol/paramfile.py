"""The one parser of parameter files, the MAVProxy / QGroundControl format (design.md section 6), for the
flight stack's `--params FILE` and the ground CLI's `param load`.

Lines: `NAME VALUE` (MAVProxy; also `NAME,VALUE`) or QGC's `sysid compid NAME VALUE type`; `#` starts a
comment; blank lines are skipped. A name is at most 16 characters (MAVLink's param_id); a value is a finite
number. Anything else is a ParamFileError naming the file, the line and what is wrong.
"""

from __future__ import annotations

import math


class ParamFileError(ValueError):
    """A parameter file that does not parse; the message names the file and the line."""


def parse_param_file(text: str, name: str = "<params>") -> list[tuple[int, str, float]]:
    """(line number, parameter name, value) of each parameter line of `text` (the file `name`)."""
    out = []
    for i, raw in enumerate(text.splitlines(), start=1):
        ln = raw.split("#", 1)[0].strip()
        if not ln:
            continue
        fields = [f for f in ln.replace(",", " ").split() if f]
        if len(fields) == 5 and fields[0].isdigit() and fields[1].isdigit():
            fields = fields[2:4]
        if len(fields) != 2:
            raise ParamFileError(f"{name}: line {i}: expected NAME VALUE, got {raw.strip()!r}")
        pname, sval = fields
        if len(pname) > 16:
            raise ParamFileError(f"{name}: line {i}: parameter name {pname!r} is longer than 16 characters")
        try:
            val = float(sval)
        except ValueError:
            raise ParamFileError(f"{name}: line {i}: value {sval!r} of {pname} is not a number") from None
        if not math.isfinite(val):
            raise ParamFileError(f"{name}: line {i}: value {sval!r} of {pname} is not finite")
        out.append((i, pname, val))
    return out
