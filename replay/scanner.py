"""The reader's low-level linear, bounded scan of an MCAP byte stream (records, chunks,
summary), one bad record costing only that record (see :mod:`replay.reader`)."""
from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Channel, ChunkIndex, Header, Schema, Statistics

from monitor.acquisition.events import Problem
from replay.format import (
    _MAX_CHUNK_UNCOMPRESSED,
    _MSG_HEAD,
    _OP_CHANNEL,
    _OP_CHUNK,
    _OP_CHUNK_INDEX,
    _OP_DATA_END,
    _OP_FOOTER,
    _OP_HEADER,
    _OP_MESSAGE,
    _OP_SCHEMA,
    _OP_STATISTICS,
    _REC_HEAD,
    MAGIC,
    RecordingError,
    RecordingFormatError,
    _span_start,
    _span_text,
)

# --------------------------------------------------------------------------------------------
# reader: low-level linear scan


class _Scanner:
    """Linear, bounded scan of an MCAP byte stream, yielding ``(channel_id, log_time, data, offset)``."""

    def __init__(self, f: io.BufferedIOBase, size: int, report):
        self.f = f
        self.size = size
        self.report = report
        self.offset = 0
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.header: Header | None = None
        self.complete = False
        self.truncated = False
        self.summary_start_time: int | None = None
        self.summary_end_time: int | None = None
        self.summary_message_count: int | None = None
        self.summary_channels: dict[int, Channel] = {}
        self.summary_schemas: dict[int, Schema] = {}
        #: chunk start offset -> record length (9 + body), from an intact summary's chunk indexes
        self.chunk_index: dict[int, int] = {}
        self._chunk_starts: list[int] = []
        self.chunks = 0

    # ---- summary (optional, only to know channels/schemas and the time span up front)
    def read_summary(self) -> None:
        if self.size < 2 * len(MAGIC) + 29:
            return
        try:
            self.f.seek(self.size - len(MAGIC) - 29)
            tail = self.f.read(29 + len(MAGIC))
            if tail[-len(MAGIC):] != MAGIC:
                return
            opcode, length = _REC_HEAD.unpack_from(tail, 0)
            if opcode != _OP_FOOTER or length != 20:
                return
            summary_start, _summary_offset_start, summary_crc = struct.unpack_from("<QQI", tail, 9)
            footer_pos = self.size - len(MAGIC) - 29
            if summary_start == 0 or not len(MAGIC) <= summary_start < footer_pos:
                return
            self.f.seek(summary_start)
            buf = self.f.read(footer_pos - summary_start)
            if summary_crc:
                crc = zlib.crc32(tail[:1 + 8 + 8 + 8], zlib.crc32(buf))
                if crc != summary_crc:
                    self.report(Problem("warning", "corrupt_summary",
                                        "summary section fails its CRC; not used", offset=summary_start))
                    return
            self._parse_summary(buf, summary_start)
        except (OSError, struct.error, ValueError, McapError):
            return
        finally:
            self.f.seek(0)

    def _parse_summary(self, buf: bytes, base: int) -> None:
        pos, n = 0, len(buf)
        while pos + 9 <= n:
            opcode, length = _REC_HEAD.unpack_from(buf, pos)
            if length > n - pos - 9:
                return
            body = buf[pos + 9:pos + 9 + length]
            rec = self._parse_meta(opcode, body, base + pos)
            if isinstance(rec, Channel):
                self.summary_channels[rec.id] = rec
            elif isinstance(rec, Schema):
                self.summary_schemas[rec.id] = rec
            elif opcode == _OP_CHUNK_INDEX:
                try:
                    ci = ChunkIndex.read(ReadDataStream(io.BytesIO(body)))
                    if len(MAGIC) <= ci.chunk_start_offset and ci.chunk_start_offset + ci.chunk_length <= base:
                        self.chunk_index[ci.chunk_start_offset] = ci.chunk_length
                except (McapError, struct.error, ValueError):
                    pass
            elif opcode == _OP_STATISTICS:
                try:
                    st = Statistics.read(ReadDataStream(io.BytesIO(body)))
                    if st.message_count:
                        self.summary_start_time = st.message_start_time
                        self.summary_end_time = st.message_end_time
                    self.summary_message_count = st.message_count
                except (McapError, struct.error, ValueError):
                    pass
            pos += 9 + length
        self._chunk_starts = sorted(self.chunk_index)

    def _next_chunk_start(self, after: int) -> int | None:
        import bisect

        i = bisect.bisect_right(self._chunk_starts, after)
        return self._chunk_starts[i] if i < len(self._chunk_starts) else None

    def _resync(self, pos: int, why: str) -> bool:
        """After a corrupt record at ``pos``: jump to the next indexed chunk, if the summary knows one."""
        nxt = self._next_chunk_start(pos)
        if nxt is None:
            return False
        self.report(Problem("error", "corrupt_record", f"{why}; skipped {nxt - pos} bytes to the next chunk "
                            f"(byte {nxt}) known from the summary", offset=pos))
        self.f.seek(nxt)
        self.offset = nxt
        return True

    def _parse_meta(self, opcode: int, body: bytes, offset: int):
        """Parse a Schema/Channel/Header record body; None (and a problem) if it is corrupt."""
        cls = {_OP_SCHEMA: Schema, _OP_CHANNEL: Channel, _OP_HEADER: Header}.get(opcode)
        if cls is None:
            return None
        try:
            return cls.read(ReadDataStream(io.BytesIO(body)))
        except (McapError, struct.error, ValueError) as exc:
            self.report(Problem("error", "corrupt_record", f"{cls.__name__} record does not parse ({exc!r})",
                                offset=offset))
            return None

    def channel(self, cid: int) -> Channel | None:
        ch = self.channels.get(cid)
        if ch is None:
            ch = self.summary_channels.get(cid)
        return ch

    def schema(self, sid: int) -> Schema | None:
        s = self.schemas.get(sid)
        if s is None:
            s = self.summary_schemas.get(sid)
        return s

    def _meta(self, opcode: int, body: bytes, offset: int) -> None:
        rec = self._parse_meta(opcode, body, offset)
        if isinstance(rec, Channel):
            self.channels[rec.id] = rec
        elif isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Header):
            self.header = rec

    # ---- the data section
    def messages(self) -> Iterator[tuple[int, int, bytes, int]]:
        f = self.f
        magic = f.read(len(MAGIC))
        self.offset = len(magic)
        if magic != MAGIC:
            if MAGIC.startswith(magic):
                self.truncated = True
                self.report(Problem("warning", "truncated",
                                    f"file ends inside the MCAP magic ({len(magic)} bytes): no data", offset=0))
                return
            raise RecordingFormatError(f"not an MCAP file (first bytes {magic[:8]!r} are not the MCAP magic)")
        while True:
            pos = self.offset
            head = f.read(9)
            if len(head) < 9:
                self.truncated = True
                self.offset = pos + len(head)
                self.report(Problem("warning", "truncated",
                                    f"file ends at byte {pos + len(head)} without a footer (recording cut off); "
                                    "everything up to the last complete record was read", offset=pos))
                return
            opcode, length = _REC_HEAD.unpack(head)
            indexed = self.chunk_index.get(pos)
            if indexed is not None and (opcode != _OP_CHUNK or 9 + length != indexed):
                # a chunk the summary knows about, with a damaged record header: trust the index
                self.report(Problem("warning", "corrupt_record", "chunk record header does not match the "
                                    "summary's chunk index; using the index", offset=pos))
                opcode, length = _OP_CHUNK, indexed - 9
            end = pos + 9 + length
            if length > self.size - pos - 9:
                if self._resync(pos, f"record (opcode {opcode:#04x}) claims {length} bytes, past the end of file"):
                    continue
                self.truncated = True
                self.offset = self.size
                self.report(Problem("warning", "truncated",
                                    f"record (opcode {opcode:#04x}) at byte {pos} claims {length} bytes but the "
                                    f"file has {self.size - pos - 9} left: recording cut off; everything up to the "
                                    "last complete chunk was read", offset=pos))
                return
            nxt = self._next_chunk_start(pos)
            if nxt is not None and nxt < end and self._resync(pos, f"record (opcode {opcode:#04x}) of {length} "
                                                                    "bytes overlaps a chunk known from the summary"):
                continue
            body = f.read(length)
            self.offset = end
            if opcode == _OP_CHUNK:
                self.chunks += 1
                yield from self._chunk(body, pos)
            elif opcode == _OP_MESSAGE:
                if length < 22:
                    self.report(Problem("error", "corrupt_record", "message record shorter than its header",
                                        offset=pos))
                    continue
                cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(body, 0)
                yield cid, log_time, body[22:], pos
            elif opcode in (_OP_SCHEMA, _OP_CHANNEL, _OP_HEADER):
                self._meta(opcode, body, pos)
            elif opcode in (_OP_DATA_END, _OP_FOOTER):
                nxt = self._next_chunk_start(pos)
                if nxt is not None and self._resync(pos, "data-end record before the last indexed chunk"):
                    continue
                self.complete = True
                self.offset = self.size  # the rest is the summary, already read
                return
            # every other record (indexes, attachments, metadata, unknown opcodes) is skipped

    def _chunk(self, body: bytes, pos: int) -> Iterator[tuple[int, int, bytes, int]]:
        try:
            start, end, usize, ucrc, clen = struct.unpack_from("<QQQII", body, 0)
            compression = body[32:32 + clen].decode("utf-8")
            (dlen,) = struct.unpack_from("<Q", body, 32 + clen)
            dstart = 40 + clen
            if dlen > len(body) - dstart:
                raise RecordingError(f"chunk data length {dlen} exceeds the record ({len(body) - dstart} bytes)")
            cdata = body[dstart:dstart + dlen]
        except (struct.error, ValueError) as exc:
            self.report(Problem("error", "corrupt_chunk", f"chunk header does not parse ({exc}); chunk skipped",
                                offset=pos))
            return
        try:
            data = self._decompress(compression, cdata, usize)
        except Exception as exc:  # noqa: BLE001 - any decompressor failure means a corrupt chunk
            self.report(Problem("error", "corrupt_chunk", f"chunk ({compression or 'uncompressed'}, "
                                f"{dlen} bytes) does not decompress ({exc}); its messages are lost"
                                f"{_span_text(start, end)}", offset=pos, log_time_ns=_span_start(start, end)))
            return
        if ucrc and zlib.crc32(data) != ucrc:
            self.report(Problem("error", "corrupt_chunk",
                                f"chunk fails its CRC (data corrupted); its messages are lost{_span_text(start, end)}",
                                offset=pos, log_time_ns=_span_start(start, end)))
            return
        view = data
        p, n = 0, len(data)
        while p < n:
            if p + 9 > n:
                self.report(Problem("error", "corrupt_chunk", "chunk ends inside a record header", offset=pos))
                return
            opcode, length = _REC_HEAD.unpack_from(view, p)
            if length > n - p - 9:
                self.report(Problem("error", "corrupt_chunk",
                                    f"record inside the chunk claims {length} bytes, {n - p - 9} left; rest of "
                                    "the chunk skipped", offset=pos))
                return
            b = p + 9
            if opcode == _OP_MESSAGE:
                if length >= 22:
                    cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(view, b)
                    yield cid, log_time, view[b + 22:b + length], pos
                else:
                    self.report(Problem("error", "corrupt_record", "message record shorter than its header",
                                        offset=pos))
            elif opcode in (_OP_SCHEMA, _OP_CHANNEL):
                self._meta(opcode, view[b:b + length], pos)
            p = b + length

    @staticmethod
    def _decompress(compression: str, cdata: bytes, usize: int) -> bytes:
        if usize > _MAX_CHUNK_UNCOMPRESSED:
            raise RecordingError(f"uncompressed size {usize} is implausible (> 1 GiB)")
        if compression == "":
            if len(cdata) != usize:
                raise RecordingError(f"uncompressed chunk holds {len(cdata)} bytes, header says {usize}")
            return cdata
        if compression == "zstd":
            import zstandard

            declared = zstandard.get_frame_parameters(cdata).content_size
            if declared not in (usize, zstandard.CONTENTSIZE_UNKNOWN):
                raise RecordingError(f"zstd frame declares {declared} bytes, chunk header says {usize}")
            out = zstandard.ZstdDecompressor().decompress(cdata, max_output_size=usize)
        elif compression == "lz4":
            import lz4.frame

            declared = lz4.frame.get_frame_info(cdata).get("content_size", 0)
            if declared not in (0, usize):
                raise RecordingError(f"lz4 frame declares {declared} bytes, chunk header says {usize}")
            out = lz4.frame.decompress(cdata)
        else:
            raise RecordingError(f"unsupported compression {compression!r}")
        if len(out) != usize:
            raise RecordingError(f"decompressed to {len(out)} bytes, chunk header says {usize}")
        return out
