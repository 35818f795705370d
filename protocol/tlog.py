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


WARN_EVERY_BYTES = 1 << 30  # a warning each time the file grows by another GiB


class TlogWriter:
    """A new .tlog file (truncated on open). `write(packet)` or `write_many([packet, ...])`, stamped with wall time.

    For long runs (a 1 kHz sim.tlog grows about 2.7 GB per simulated hour): `every_us` keeps the records of
    the steps whose time is a multiple of it only (0: every step; the caller asks `keeps(t_us)` and
    `steps_until_kept`: the one rule of decimation), `max_bytes` ends the logging (not the run) when the
    file reaches it, with an error in the log; a warning comes at every further GiB."""

    def __init__(self, path: str, clock=time.time, every_us: int = 0, max_bytes: int | None = None) -> None:
        self.path = path
        self._clock = clock
        self._fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self.records = 0
        self.write_errors = 0
        self.last_error: str | None = None
        self.every_us = int(every_us)
        self.max_bytes = max_bytes
        self.bytes = 0
        self._next_warn = WARN_EVERY_BYTES
        self.limit_reached = False

    # -- decimation (the only place its rule lives) --
    def keeps(self, t_us: int) -> bool:
        """Whether the records of the step at t_us (simulated us) go into the file."""
        return self.every_us <= 0 or t_us % self.every_us == 0

    def steps_until_kept(self, t_us: int, dt_us: int) -> int:
        """How many steps of dt_us, from t_us on, come before the next kept step (0: t_us is kept, as every
        step is with every_us 0)."""
        if self.every_us <= 0:
            return 0
        return -(-(-t_us % self.every_us) // dt_us)

    def _grew(self, n_bytes: int) -> None:
        self.bytes += n_bytes
        if self.bytes >= self._next_warn:
            self._next_warn += WARN_EVERY_BYTES
            limit = "none" if self.max_bytes is None else f"{self.max_bytes / 1e6:g} MB"
            log.warning("tlog %s: %.1f GB so far (limit %s); for long runs use a lower log rate or a size limit",
                        self.path, self.bytes / 1e9, limit)
        if self.max_bytes is not None and self.bytes >= self.max_bytes and not self.limit_reached:
            self.limit_reached = True
            log.error("tlog %s reached its size limit of %g MB: logging stopped, the run goes on",
                      self.path, self.max_bytes / 1e6)
            self.close()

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
            self._grew(len(buf))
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
        if records and self._fd is not None:
            with contextlib.suppress(OSError):
                self._grew(os.fstat(self._fd).st_size - self.bytes)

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
