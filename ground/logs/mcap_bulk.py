"""An MCAP writer that takes messages a batch at a time (numpy), for `ground log export` of long logs.

The `mcap` library's Writer costs tens of microseconds of Python per message (a one-hour sim.tlog holds
25 M): here a batch of message records, the chunk that holds them and its message indexes are assembled with
numpy in one go. The other records (header, schemas, channels, chunk indexes, statistics, summary offsets,
footer) are the `mcap` library's own record classes, so the file is what its Writer would write: chunked
(zstd), indexed, with a summary; `mcap.reader.make_reader` and Foxglove read it. Message times are nanoseconds
(uint64), as MCAP's log_time and publish_time.
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

# a message record's fixed part: opcode, record length, channel id, sequence, log time, publish time
_MSG_HEAD = np.dtype([("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")])
_INDEX_ENTRY = np.dtype([("t", "<u8"), ("off", "<u8")])


class BulkWriter:
    """Write an MCAP file to a binary stream: `register_schema`, `register_channel`, `add_messages` (a batch in
    time order; each batch is cut into chunks of about chunk_bytes of records), `finish`."""

    def __init__(
        self, stream: BinaryIO, library: str, profile: str = "", chunk_bytes: int = 4 << 20, zstd_level: int = 3
    ) -> None:
        self.f = stream
        self.chunk_bytes = chunk_bytes
        self._zstd = zstandard.ZstdCompressor(level=zstd_level)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.chunk_indexes: list[ChunkIndex] = []
        self.seq = 0
        self.t_first: int | None = None
        self.t_last = 0
        self.f.write(MCAP0_MAGIC)
        self._put(Header(profile=profile, library=library))

    def _put(self, *records) -> None:
        b = RecordBuilder()
        for r in records:
            r.write(b)
        self.f.write(b.end())

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self.schemas) + 1
        self.schemas[sid] = s = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._put(s)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        cid = len(self.channels)
        self.channels[cid] = c = Channel(
            id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id, metadata={}
        )
        self.counts[cid] = 0
        self._put(c)
        return cid

    def add_messages(self, channel_id: np.ndarray, log_time_ns: np.ndarray, data: list[bytes]) -> None:
        """Messages in time order (log time = publish time, ns), `data` their payloads."""
        n = len(data)
        if n == 0:
            return
        sizes = np.fromiter((len(d) for d in data), dtype=np.int64, count=n)
        rec = _MSG_HEAD.itemsize + sizes
        ends = np.cumsum(rec)
        i0 = 0
        while i0 < n:
            base = int(ends[i0 - 1]) if i0 else 0
            i1 = max(i0 + 1, int(np.searchsorted(ends, base + self.chunk_bytes, side="right")))
            i1 = min(i1, n)
            self._chunk(
                channel_id[i0:i1], log_time_ns[i0:i1], data[i0:i1], sizes[i0:i1], ends[i0:i1] - base - rec[i0:i1]
            )
            i0 = i1

    def _chunk(self, ch, t_ns, data, sizes, offsets) -> None:
        m = len(data)
        head = np.zeros(m, dtype=_MSG_HEAD)
        head["op"] = int(Opcode.MESSAGE)
        head["len"] = sizes + (_MSG_HEAD.itemsize - 9)
        head["ch"] = ch
        head["seq"] = np.arange(self.seq, self.seq + m, dtype=np.uint64) & 0xFFFFFFFF
        head["log"] = head["pub"] = t_ns
        self.seq += m
        hb = head.view(np.uint8).reshape(m, _MSG_HEAD.itemsize)
        total = int(offsets[-1] + _MSG_HEAD.itemsize + sizes[-1])
        out = np.empty(total, dtype=np.uint8)
        is_head = np.zeros(total, dtype=bool)
        pos = (offsets[:, None] + np.arange(_MSG_HEAD.itemsize)).ravel()
        out[pos] = hb.ravel()
        is_head[pos] = True
        out[~is_head] = np.frombuffer(b"".join(data), dtype=np.uint8)
        raw = out.tobytes()
        comp = self._zstd.compress(raw)
        t0, t1 = int(t_ns.min()), int(t_ns.max())
        chunk = Chunk(
            message_start_time=t0,
            message_end_time=t1,
            uncompressed_size=len(raw),
            uncompressed_crc=zlib.crc32(raw),
            compression="zstd",
            data=comp,
        )
        start = self.f.tell()
        self._put(chunk)
        idx_start = self.f.tell()
        index_offsets: dict[int, int] = {}
        parts = []
        here = idx_start
        for c in np.unique(ch).tolist():
            sel = ch == c
            e = np.empty(int(sel.sum()), dtype=_INDEX_ENTRY)
            e["t"], e["off"] = t_ns[sel], offsets[sel]
            body = e.tobytes()
            rec = struct.pack("<BQHI", int(Opcode.MESSAGE_INDEX), 2 + 4 + len(body), c, len(body)) + body
            index_offsets[c] = here
            here += len(rec)
            parts.append(rec)
            self.counts[c] += len(e)
        self.f.write(b"".join(parts))
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=start, chunk_length=idx_start - start,
            message_index_offsets=index_offsets, message_index_length=here - idx_start, compression="zstd",
            compressed_size=len(comp), uncompressed_size=len(raw)))  # fmt: skip
        self.t_first = t0 if self.t_first is None else min(self.t_first, t0)
        self.t_last = max(self.t_last, t1)

    def finish(self) -> None:
        """The data end, the summary (schemas, channels, statistics, chunk indexes), its offsets and the footer."""
        self._put(DataEnd(data_section_crc=0))
        summary_start = self.f.tell()
        b = RecordBuilder()
        offsets = []
        stats = Statistics(
            message_count=sum(self.counts.values()), schema_count=len(self.schemas), channel_count=len(self.channels),
            attachment_count=0, metadata_count=0, chunk_count=len(self.chunk_indexes),
            message_start_time=self.t_first or 0, message_end_time=self.t_last,
            channel_message_counts=dict(self.counts))  # fmt: skip
        for op, recs in ((Opcode.SCHEMA, self.schemas.values()), (Opcode.CHANNEL, self.channels.values()),
                         (Opcode.STATISTICS, [stats]), (Opcode.CHUNK_INDEX, self.chunk_indexes)):  # fmt: skip
            g0 = b.count
            for r in recs:
                r.write(b)
            offsets.append(SummaryOffset(group_opcode=op, group_start=summary_start + g0, group_length=b.count - g0))
        offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=0).write(b)
        self.f.write(b.end())
        self.f.write(MCAP0_MAGIC)
