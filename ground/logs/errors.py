"""Input checks that need no heavy imports (so that the CLI fails fast on a bad path)."""

from __future__ import annotations

import os


class TlogError(Exception):
    """A file that cannot be read as a .tlog (missing, a directory, empty, no MAVLink records)."""


def check_path(path: str | os.PathLike) -> str:
    """The path as a string if it names a readable, non-empty regular file; else TlogError."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise TlogError(f"{p}: no such file")
    if os.path.isdir(p):
        raise TlogError(f"{p}: is a directory, not a .tlog file")
    if not os.access(p, os.R_OK):
        raise TlogError(f"{p}: not readable")
    if os.path.getsize(p) == 0:
        raise TlogError(f"{p}: empty file")
    return p
