"""Writing .tlog files: per record an 8-byte big-endian Unix-microsecond timestamp and the raw packet.

That is the format pymavlink and MAVProxy write and read. Records go to the file with one unbuffered
`os.write` per call, so every record handed over before a SIGKILL is on disk (at worst the last one is
partial). A failing write (disk full, directory gone) never raises into the caller's control loop: the
writer counts it, logs it once, and keeps trying on later calls.
"""

from __future__ import annotations

import contextlib
import logging
import os
import struct
import time

log = logging.getLogger(__name__)

_TS = struct.Struct(">Q")


class TlogWriter:
    """A new .tlog file (truncated on open). `write(packet)` or `write_many([packet, ...])`, stamped with wall time."""

    def __init__(self, path: str, clock=time.time) -> None:
        self.path = path
        self._clock = clock
        self._fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self.records = 0
        self.write_errors = 0
        self.last_error: str | None = None

    def write(self, packet: bytes) -> None:
        self.write_many((packet,))

    def write_many(self, packets) -> None:
        """Write several packets, all with the current timestamp, in one system call."""
        if self._fd is None:
            return
        packets = tuple(packets)
        ts = _TS.pack(int(self._clock() * 1e6))
        buf = b"".join(ts + p for p in packets)
        if not buf:
            return
        try:
            n = os.write(self._fd, buf)
            while n < len(buf):  # a short write on a nearly full disk: keep the record boundaries honest
                n += os.write(self._fd, buf[n:])
            self.records += len(packets)
        except OSError as exc:
            self._failed(1, str(exc))

    def fileno(self) -> int | None:
        """The file's descriptor (append mode), for a compiled caller that writes whole records itself and
        reports them with `note_written`; None once closed."""
        return self._fd

    def note_written(self, records: int, failed_writes: int = 0) -> None:
        """Records a compiled caller wrote on `fileno()`, and the writes of it that failed."""
        self.records += records
        if failed_writes:
            self._failed(failed_writes, "write failed")

    def _failed(self, n: int, why: str) -> None:
        """n writes failed: counted, the first failure logged."""
        self.write_errors += n
        if self.last_error is None:
            log.error("tlog %s: write failed (%s); logging continues to be attempted", self.path, why)
        self.last_error = why

    def close(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None
