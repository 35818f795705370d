"""The MAVLink 2 signing key file of `--signing-key FILE` (design.md section 6), read the same way by
start_sitl.sh's flight stack and by the ground CLI: 32 raw bytes, or 64 hex characters (surrounding white
space ignored)."""

from __future__ import annotations

import pathlib


def load_signing_key(path: str | pathlib.Path) -> bytes:
    """The 32-byte secret key. Raises OSError when the file cannot be read and ValueError when it holds
    something else; neither message quotes the file's content."""
    data = pathlib.Path(path).read_bytes()
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ValueError(f"signing key file {path}: expected 32 raw bytes or 64 hex characters, got {len(data)} bytes")
