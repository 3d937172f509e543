"""Write and read MCAP recordings of profile ``crank-monitor/1`` (docs/recording-format.md).

Writer: :class:`RecordingWriter` (a context manager) puts each kind of data on its topic as
JSON (schema encoding ``jsonschema``), keeps ``log_time`` monotonic and closes the open chunk
at least once per ``flush_interval_ns`` of bench time, so a killed recorder loses at most
that much.

Reader: :func:`iter_events` (streaming, file order) and :func:`read_recording` (everything in
a :class:`Recording`). The reader scans the file linearly, record by record, the way
``mcap.reader.NonSeekingReader(...).iter_messages(log_time_order=False)`` does, but with its
own loop so that one bad record costs only that record:

* a truncated file (no summary/footer, cut anywhere) yields every message of every complete
  chunk before the cut, then a ``truncated`` problem;
* a chunk that does not decompress or fails its CRC is reported and skipped, the next chunk is
  read; channels and schemas are also taken from the summary section when the file has an
  intact one, so losing the chunk that defined a channel does not lose the later messages;
* a message that is not UTF-8 JSON (``malformed_json``) or does not match its topic's schema
  (``schema``) is reported with topic and log_time and skipped; nothing else is lost;
* unknown topics are ignored (one ``info`` problem each); ``/truth/...`` messages are delivered
  as :class:`TruthMessage` (flagged, never to be used for identification);
* a missing ``/engine/config`` yields the project's default engine plus a warning;
* ``/can/frames`` are decoded (``CrankEdge``) into :class:`EdgeBatch` es of consecutive edge
  counters: duplicated, out-of-order or missing edges start a new batch and are all delivered.

Every allocation is bounded by the file size, so arbitrary bytes cannot make the reader ask
for gigabytes. A file whose first bytes are not the MCAP magic raises
:class:`RecordingFormatError`; anything after a valid magic never raises.
"""
from __future__ import annotations

import io
import json
import math
import os
import re
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Channel, ChunkIndex, Header, Schema, Statistics
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from monitor.acquisition.events import Event, Problem, SourceBase, TruthMessage, loses_operating_points
from monitor.acquisition.frames import (
    CRANK_EDGE_DLC,
    CRANK_EDGE_ID,
    EdgeAssembler,
    decode_frame,
    is_crank_edge,
)
from monitor.engine.config import EngineConfig, EngineConfigError, default_engine, engine_from_dict
from monitor.signal.types import DataLoss, EdgeBatch, OperatingPoint, PressureCycle
from replay import schemas as S
from monitor.errors import MonitorError

__all__ = [
    "PROFILE", "RecordingError", "RecordingFormatError", "RecordingWriter", "TruthMessage", "Progress",
    "Recording", "RecordingReader", "iter_events", "read_recording", "Event",
]

PROFILE = S.PROFILE
MAGIC = b"\x89MCAP0\r\n"
LIBRARY = "crank-monitor replay"

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_CHUNK_INDEX, _OP_STATISTICS, _OP_DATA_END = 0x08, 0x0B, 0x0F
_MSG_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_REC_HEAD = struct.Struct("<BQ")
_MAX_CHUNK_UNCOMPRESSED = 1 << 30
_PRESSURE_TOPIC = re.compile(r"^/cylinder/(\d+)/pressure$")
_U64 = (1 << 64) - 1


class RecordingError(MonitorError):
    """Bad use of the writer or bad data handed to it (what and why in the message)."""


class RecordingFormatError(RecordingError):
    """The file is not an MCAP file at all (its first bytes are not the MCAP magic)."""


# --------------------------------------------------------------------------------------------
# event types




@dataclass(frozen=True)
class Progress:
    """How far a reader has got: by file bytes and, when the summary gives the end, by log time."""

    bytes_read: int
    total_bytes: int
    log_time_ns: int | None
    start_log_time_ns: int | None
    end_log_time_ns: int | None

    @property
    def fraction_file(self) -> float:
        return 1.0 if self.total_bytes <= 0 else min(1.0, self.bytes_read / self.total_bytes)

    @property
    def fraction_time(self) -> float | None:
        if None in (self.log_time_ns, self.start_log_time_ns, self.end_log_time_ns):
            return None
        span = self.end_log_time_ns - self.start_log_time_ns
        if span <= 0:
            return 1.0
        return min(1.0, max(0.0, (self.log_time_ns - self.start_log_time_ns) / span))


# --------------------------------------------------------------------------------------------
# writer


def _jsonable(obj: Any) -> Any:
    """Plain JSON values for numpy arrays/scalars, tuples and dataclasses (truth payloads)."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "__dataclass_fields__"):
        return {k: _jsonable(getattr(obj, k)) for k in obj.__dataclass_fields__}
    return obj


def _dumps(obj: Any, what: str) -> bytes:
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{what}: payload is not JSON-serialisable ({exc})") from exc


_COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE,
                 "": CompressionType.NONE}


class RecordingWriter:
    """Write a ``crank-monitor/1`` recording.

    ``compression``: ``"zstd"``, ``"lz4"`` or ``"none"``. ``flush_interval_ns``: the open chunk
    is closed and written out whenever a message's log_time is this much later than the last
    flush (mcap ``Writer.flush()``, no fsync). ``chunk_size``: a chunk is also closed when it
    exceeds this many bytes. Use as a context manager; leaving the block (also through
    ``KeyboardInterrupt``) finishes the file with its summary. If an interrupt lands inside a
    write, the file is closed without summary instead (a reader recovers it up to the last
    complete chunk) and :attr:`complete` is False.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = "zstd", profile: str = PROFILE,
                 flush_interval_ns: float = 1e9, chunk_size: int = 1 << 20, library: str = LIBRARY):
        comp = _COMPRESSIONS.get(str(compression).lower() if compression is not None else "none")
        if comp is None:
            raise RecordingError(f"compression must be one of zstd, lz4, none; got {compression!r}")
        if not flush_interval_ns > 0:
            raise RecordingError(f"flush_interval_ns must be > 0, got {flush_interval_ns!r}")
        if int(chunk_size) < 1:
            raise RecordingError(f"chunk_size must be >= 1 byte, got {chunk_size!r}")
        self.path = Path(path)
        self.profile = profile
        self.flush_interval_ns = int(flush_interval_ns)
        self._file = open(self.path, "wb")
        try:
            self._w = Writer(self._file, chunk_size=int(chunk_size), compression=comp)
            self._w.start(profile=profile, library=library)
        except BaseException:
            self._file.close()
            raise
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._last_log_time: int | None = None
        self._last_flush: int | None = None
        self._pending_config: bytes | None = None
        self._config_written = False
        self._crank_topic: str | None = None
        self._timer_bits = _default_engine().sensor.timer_bits
        self._dirty = False
        self.closed = False
        self.complete = False
        self.message_count = 0

    # ---- context manager
    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    # ---- internals
    def _channel(self, topic: str, schema_name: str) -> int:
        cid = self._channel_ids.get(topic)
        if cid is None:
            sid = self._schema_ids.get(schema_name)
            if sid is None:
                sid = self._w.register_schema(name=schema_name, encoding=SchemaEncoding.JSONSchema,
                                              data=S.schema_bytes(schema_name))
                self._schema_ids[schema_name] = sid
            cid = self._w.register_channel(topic=topic, message_encoding=MessageEncoding.JSON, schema_id=sid)
            self._channel_ids[topic] = cid
        return cid

    def _check_time(self, log_time_ns: Any, topic: str) -> int:
        if self.closed:
            raise RecordingError(f"{topic}: the recording {self.path} is already closed")
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, (int, np.integer)):
            raise RecordingError(f"{topic}: log_time_ns must be an integer (ns of bench time), got {log_time_ns!r}")
        t = int(log_time_ns)
        if not 0 <= t <= _U64:
            raise RecordingError(f"{topic}: log_time_ns must be in 0..2^64-1, got {t}")
        if self._last_log_time is not None and t < self._last_log_time:
            raise RecordingError(f"{topic}: log_time_ns {t} goes backwards (previous message at "
                                 f"{self._last_log_time}); log_time must be monotonic within a file")
        return t

    def _add(self, topic: str, schema_name: str, t: int, data: bytes) -> None:
        if self._pending_config is not None:
            pending, self._pending_config = self._pending_config, None
            self._add(S.TOPIC_ENGINE_CONFIG, "crank_monitor.EngineConfig", t, pending)
        if self._last_flush is None:
            self._last_flush = t
        elif t - self._last_flush >= self.flush_interval_ns:
            # the open chunk holds less than flush_interval_ns of bench time: write it out
            self.flush()
            self._last_flush = t
        self._dirty = True
        cid = self._channel(topic, schema_name)
        self._w.add_message(channel_id=cid, log_time=t, publish_time=t, data=data, sequence=self.message_count)
        self._dirty = False
        self.message_count += 1
        self._last_log_time = t

    def flush(self) -> None:
        """Close the open chunk and write it out now (no fsync)."""
        if not self.closed:
            self._dirty = True
            self._w.flush()
            self._dirty = False

    # ---- public writers
    def write_engine_config(self, cfg: EngineConfig | dict, log_time_ns: int | None = None) -> None:
        """The ``/engine/config`` message; must come first and once.

        Without ``log_time_ns`` it gets the log_time of the first message written after it.
        """
        if self._config_written or self._pending_config is not None:
            raise RecordingError("/engine/config: written twice; the engine description goes once per file")
        if self.message_count:
            raise RecordingError("/engine/config: must be the first message of the recording, "
                                 f"{self.message_count} messages were already written")
        payload = cfg.to_dict() if isinstance(cfg, EngineConfig) else cfg
        if not isinstance(payload, dict):
            raise RecordingError(f"/engine/config: expected an EngineConfig or a dict, got {type(cfg).__name__}")
        data = _dumps(_jsonable(payload), "/engine/config")
        bits = payload.get("sensor", {}).get("timer_bits") if isinstance(payload.get("sensor"), dict) else None
        if isinstance(bits, int) and not isinstance(bits, bool):
            self._timer_bits = bits
        self._config_written = True
        if log_time_ns is None:
            self._pending_config = data
        else:
            t = self._check_time(log_time_ns, S.TOPIC_ENGINE_CONFIG)
            self._add(S.TOPIC_ENGINE_CONFIG, "crank_monitor.EngineConfig", t, data)

    def write_operating_point(self, op: OperatingPoint | dict, log_time_ns: int | None = None) -> None:
        """A ``/bench/operating_point`` message (``log_time_ns`` defaults to ``op.log_time_ns``)."""
        if isinstance(op, OperatingPoint):
            payload = op.to_json()
            for k, v in op.extra.items():
                payload.setdefault(k, v)
            t_default = op.log_time_ns
        elif isinstance(op, dict):
            OperatingPoint.from_json(op)  # validates (raises ValueError naming the field)
            payload, t_default = op, None
        else:
            raise RecordingError(f"/bench/operating_point: expected an OperatingPoint or dict, got {type(op).__name__}")
        t = self._check_time(t_default if log_time_ns is None else log_time_ns, S.TOPIC_OPERATING_POINT)
        self._add(S.TOPIC_OPERATING_POINT, "crank_monitor.OperatingPoint", t,
                  _dumps(_jsonable(payload), S.TOPIC_OPERATING_POINT))

    def _set_crank_topic(self, topic: str) -> None:
        if self._crank_topic is None:
            self._crank_topic = topic
        elif self._crank_topic != topic:
            raise RecordingError(f"{topic}: this recording already carries the crank signal on "
                                 f"{self._crank_topic}; a recording holds /crank/edges or /can/frames, not both")

    def write_edges(self, batch: EdgeBatch, log_time_ns: int | None = None) -> None:
        """A ``/crank/edges`` message (``log_time_ns`` defaults to ``batch.log_time_ns``)."""
        if not isinstance(batch, EdgeBatch):
            raise RecordingError(f"/crank/edges: expected an EdgeBatch, got {type(batch).__name__}")
        t = self._check_time(batch.log_time_ns if log_time_ns is None else log_time_ns, S.TOPIC_EDGES)
        self._set_crank_topic(S.TOPIC_EDGES)
        ticks = batch.ticks
        if ticks.size and (int(ticks.min()) < 0 or int(ticks.max()) >= (1 << self._timer_bits)):
            raise RecordingError(f"/crank/edges: ticks must be raw {self._timer_bits}-bit timer values "
                                 f"(0..2^{self._timer_bits}-1), got range {int(ticks.min())}..{int(ticks.max())}")
        payload: dict[str, Any] = {"counter": int(batch.counter), "ticks": ticks.tolist()}
        if batch.cam is not None:
            payload["cam"] = batch.cam.tolist()
        self._add(S.TOPIC_EDGES, "crank_monitor.CrankEdges", t,
                  json.dumps(payload, separators=(",", ":")).encode("ascii"))

    def write_can_frame(self, data: bytes | Any, log_time_ns: int, arbitration_id: int = CRANK_EDGE_ID,
                        extended: bool = False) -> None:
        """A ``/can/frames`` message; ``data`` is the frame's data bytes or a ``can.Message``."""
        if hasattr(data, "arbitration_id") and hasattr(data, "data"):
            arbitration_id, extended, data = data.arbitration_id, bool(data.is_extended_id), bytes(data.data)
        t = self._check_time(log_time_ns, S.TOPIC_CAN_FRAMES)
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise RecordingError(f"/can/frames: data must be bytes, got {type(data).__name__}")
        data = bytes(data)
        if len(data) > 64:
            raise RecordingError(f"/can/frames: a CAN frame holds at most 64 data bytes, got {len(data)}")
        limit = 0x1FFFFFFF if extended else 0x7FF
        if isinstance(arbitration_id, bool) or not isinstance(arbitration_id, (int, np.integer)) \
                or not 0 <= int(arbitration_id) <= limit:
            raise RecordingError(f"/can/frames: arbitration id must be in 0..{limit:#x} "
                                 f"({'extended' if extended else 'standard'}), got {arbitration_id!r}")
        self._set_crank_topic(S.TOPIC_CAN_FRAMES)
        payload = f'{{"id":{int(arbitration_id)},"extended":{"true" if extended else "false"},"data":"{data.hex()}"}}'
        self._add(S.TOPIC_CAN_FRAMES, "crank_monitor.CanFrame", t, payload.encode("ascii"))

    def write_edges_as_can(self, batch: EdgeBatch, log_time_ns: int | None = None) -> None:
        """The edges of ``batch`` as CrankEdge frames on ``/can/frames`` (all at one log_time)."""
        from monitor.acquisition.frames import encode_batch

        t = batch.log_time_ns if log_time_ns is None else log_time_ns
        for frame in encode_batch(batch):
            self.write_can_frame(frame, t)

    def write_pressure(self, cycle: PressureCycle, log_time_ns: int | None = None) -> None:
        """A ``/cylinder/<k>/pressure`` message (``log_time_ns`` defaults to ``cycle.log_time_ns``)."""
        if not isinstance(cycle, PressureCycle):
            raise RecordingError(f"pressure: expected a PressureCycle, got {type(cycle).__name__}")
        k = int(cycle.cylinder)
        topic = S.TOPIC_PRESSURE_FMT.format(cylinder=k)
        if k < 1:
            raise RecordingError(f"{topic}: cylinder numbers are 1-based, got {k}")
        if not float(cycle.step_deg) > 0:
            raise RecordingError(f"{topic}: step_deg must be > 0, got {cycle.step_deg}")
        p = np.asarray(cycle.pressure_pa, dtype=float)
        if p.ndim != 1 or not np.all(np.isfinite(p)):
            raise RecordingError(f"{topic}: pressure_pa must be a 1-D array of finite values")
        t = self._check_time(cycle.log_time_ns if log_time_ns is None else log_time_ns, topic)
        payload = {"cycle": int(cycle.cycle), "angle_start_deg": float(cycle.angle_start_deg),
                   "step_deg": float(cycle.step_deg), "pressure_pa": p.tolist()}
        self._add(topic, "crank_monitor.PressureCycle", t, _dumps(payload, topic))

    def write_truth(self, subtopic: str, obj: Any, log_time_ns: int) -> None:
        """A ``/truth/<subtopic>`` message (synthetic recordings only); numpy values become lists."""
        sub = str(subtopic).strip("/")
        if not sub:
            raise RecordingError("write_truth: subtopic must not be empty")
        topic = S.TOPIC_TRUTH_PREFIX + sub
        t = self._check_time(log_time_ns, topic)
        self._add(topic, "crank_monitor.Truth", t, _dumps(_jsonable(obj), topic))

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        if self.closed:
            return
        try:
            if self._dirty:
                # interrupted inside a write: the open chunk may be torn, do not finish it
                return
            if self._pending_config is not None:
                pending, self._pending_config = self._pending_config, None
                t = self._last_log_time or 0
                self._add(S.TOPIC_ENGINE_CONFIG, "crank_monitor.EngineConfig", t, pending)
            self._w.finish()
            self.complete = True
        finally:
            self.closed = True
            self._file.close()


# --------------------------------------------------------------------------------------------
# reader: low-level linear scan


@lru_cache(maxsize=1)
def _default_engine() -> EngineConfig:
    return default_engine()


@lru_cache(maxsize=1)
def _default_tables() -> dict[str, dict[str, Any]]:
    return _default_engine().to_dict()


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


# --------------------------------------------------------------------------------------------
# reader: payload decoding


class _SchemaViolation(RecordingError):
    pass


def _reject_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


#: strict JSON: NaN / Infinity / -Infinity tokens are malformed (made once: json.loads(**kw) builds one per call)
_JSON = json.JSONDecoder(parse_constant=_reject_constant)


def _is_int(v: Any) -> bool:
    return type(v) is int


def _is_num(v: Any) -> bool:
    return (type(v) is int) or (type(v) is float and math.isfinite(v))


def _engine_from_payload(obj: Any, source: str) -> tuple[EngineConfig, list[str]]:
    """Merge an ``/engine/config`` payload on the project's default engine."""
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object of tables, got {type(obj).__name__}")
    base = {t: dict(v) for t, v in _default_tables().items()}
    notes: list[str] = []
    for tname, table in obj.items():
        if tname not in base:
            notes.append(f"unknown table {tname!r} ignored")
            continue
        if not isinstance(table, dict):
            raise _SchemaViolation(f"table {tname!r} must be a JSON object, got {type(table).__name__}")
        for key, value in table.items():
            if key not in base[tname]:
                notes.append(f"unknown key {tname}.{key} ignored")
                continue
            default = base[tname][key]
            if type(default) is int and type(value) is float and value.is_integer():
                value = int(value)  # JSON does not distinguish 4 from 4.0
            base[tname][key] = value
    try:
        return engine_from_dict(base, source=source), notes
    except EngineConfigError as exc:
        raise _SchemaViolation(f"invalid engine description: {exc}") from exc


def _decode_edges(obj: Any, log_time: int, timer_bits: int) -> EdgeBatch:
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object, got {type(obj).__name__}")
    counter = obj.get("counter")
    if not _is_int(counter) or not 0 <= counter < 65536:
        raise _SchemaViolation(f"counter must be an integer in 0..65535, got {counter!r}")
    ticks = obj.get("ticks")
    if type(ticks) is not list:
        raise _SchemaViolation(f"ticks must be an array of integers, got {type(ticks).__name__}")
    if ticks:
        if not set(map(type, ticks)) <= {int}:
            raise _SchemaViolation("ticks must hold integers only")
        limit = min(1 << timer_bits, 1 << 63)
        lo, hi = min(ticks), max(ticks)
        if lo < 0 or hi >= limit:
            raise _SchemaViolation(f"ticks must be raw {timer_bits}-bit timer values (0..{limit - 1}), "
                                   f"got range {lo}..{hi}")
    cam = obj.get("cam")
    if cam is not None:
        if type(cam) is not list or len(cam) != len(ticks):
            raise _SchemaViolation(f"cam must be an array with one 0/1 value per edge ({len(ticks)})")
        if cam and not (set(map(type, cam)) <= {int} and set(cam) <= {0, 1}):
            raise _SchemaViolation("cam values must be 0 or 1")
        cam = np.array(cam, dtype=np.int8)
    return EdgeBatch(counter=counter, ticks=np.array(ticks, dtype=np.int64), cam=cam, log_time_ns=log_time)


def _decode_can(obj: Any) -> tuple[int, bool, bytes]:
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object, got {type(obj).__name__}")
    cid, ext, hexdata = obj.get("id"), obj.get("extended"), obj.get("data")
    if type(ext) is not bool:
        raise _SchemaViolation(f"extended must be true or false, got {ext!r}")
    limit = 0x1FFFFFFF if ext else 0x7FF
    if not _is_int(cid) or not 0 <= cid <= limit:
        raise _SchemaViolation(f"id must be an integer in 0..{limit:#x}, got {cid!r}")
    if type(hexdata) is not str or len(hexdata) > 128:
        raise _SchemaViolation("data must be a hex string of at most 64 bytes")
    try:
        data = bytes.fromhex(hexdata)
    except ValueError as exc:
        raise _SchemaViolation(f"data is not a hex string ({exc})") from exc
    if len(data) * 2 != len(hexdata):
        raise _SchemaViolation("data hex string must have two digits per byte, no spaces")
    return cid, ext, data


def _decode_pressure(obj: Any, cylinder: int, log_time: int) -> PressureCycle:
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object, got {type(obj).__name__}")
    cycle, a0, step, p = obj.get("cycle"), obj.get("angle_start_deg"), obj.get("step_deg"), obj.get("pressure_pa")
    if not _is_int(cycle):
        raise _SchemaViolation(f"cycle must be an integer, got {cycle!r}")
    if not _is_num(a0):
        raise _SchemaViolation(f"angle_start_deg must be a finite number, got {a0!r}")
    if not _is_num(step) or not step > 0:
        raise _SchemaViolation(f"step_deg must be a finite number > 0, got {step!r}")
    if type(p) is not list or not all(map(_is_num, p)):
        raise _SchemaViolation("pressure_pa must be an array of finite numbers")
    return PressureCycle(cylinder=cylinder, cycle=cycle, angle_start_deg=float(a0), step_deg=float(step),
                         pressure_pa=np.array(p, dtype=float), log_time_ns=log_time)


def _decode_operating_point(obj: Any, log_time: int) -> OperatingPoint:
    if not isinstance(obj, dict):
        raise _SchemaViolation(f"must be a JSON object, got {type(obj).__name__}")
    for k, v in obj.items():
        if type(v) is float and not math.isfinite(v):
            raise _SchemaViolation(f"{k} must be finite, got {v!r}")
    try:
        return OperatingPoint.from_json(obj, log_time_ns=log_time)
    except (ValueError, TypeError) as exc:
        raise _SchemaViolation(str(exc)) from exc


# --------------------------------------------------------------------------------------------
# reader: events


def refuse_folder(path: str | os.PathLike) -> Path:
    """``path`` as a Path; a folder is refused (a recording is one file), with the way out."""
    p = Path(path)
    if p.is_dir():
        raise RecordingError(f"{p}: a folder, not a recording file (name an .mcap file; `monitor batch` takes folders)")
    return p


class RecordingReader(SourceBase):
    """Stream the events of one recording in file order (see the module docstring).

    Iterating yields :class:`EngineConfig` (first, from ``/engine/config`` or the defaults),
    :class:`OperatingPoint`, :class:`EdgeBatch`, :class:`PressureCycle`, :class:`TruthMessage`
    (unless ``include_truth=False``) and :class:`Problem` events. ``can_batch_edges`` /
    ``can_batch_span_ns`` bound the batches assembled from ``/can/frames``. :attr:`problems`
    collects every problem; :meth:`progress` says how far the scan is. A reader iterates once.
    """

    def __init__(self, path: str | os.PathLike, *, include_truth: bool = True, can_batch_edges: int = 256,
                 can_batch_span_ns: int | None = 100_000_000):
        self.path = refuse_folder(path)
        self.include_truth = include_truth
        self.can_batch_edges = can_batch_edges
        self.can_batch_span_ns = can_batch_span_ns
        self.problems: list[Problem] = []
        self.engine: EngineConfig | None = None
        self.engine_from_recording = False
        self.crank_sources: list[str] = []
        self.ignored_topics: dict[str, int] = {}
        self.foreign_can_frames: dict[tuple[int, bool], int] = {}
        self.message_count = 0
        self.skipped_messages = 0
        self.time_backwards = 0
        self._scanner: _Scanner | None = None
        self._size = 0
        self._last_log_time: int | None = None
        self._first_log_time: int | None = None
        self._started = False

    # ---- progress
    def progress(self) -> Progress:
        sc = self._scanner
        if sc is None:
            return Progress(0, self._size, None, None, None)
        start = sc.summary_start_time if sc.summary_start_time is not None else self._first_log_time
        return Progress(sc.offset, sc.size, self._last_log_time, start, sc.summary_end_time)

    @property
    def profile(self) -> str | None:
        return self._scanner.header.profile if self._scanner and self._scanner.header else None

    @property
    def library(self) -> str | None:
        return self._scanner.header.library if self._scanner and self._scanner.header else None

    @property
    def complete(self) -> bool:
        return bool(self._scanner and self._scanner.complete)

    @property
    def truncated(self) -> bool:
        return bool(self._scanner and self._scanner.truncated)

    # ---- iteration
    def __iter__(self) -> Iterator[Event]:
        if self._started:
            raise RecordingError("a RecordingReader iterates once; make a new one to read again")
        self._started = True
        self._iterator = self._events()
        return self._iterator

    def close(self) -> None:
        """Close the file of an iteration not run to its end (the Source protocol)."""
        it = getattr(self, "_iterator", None)
        if it is not None:
            it.close()

    def _events(self) -> Iterator[Event]:
        out: list[Event] = []  # problems raised by the scanner land here and are yielded in order

        def report(p: Problem) -> None:
            self.problems.append(p)
            out.append(p)

        with open(self.path, "rb") as f:
            self._size = size = os.fstat(f.fileno()).st_size
            sc = self._scanner = _Scanner(f, size, report)
            sc.read_summary()
            yield from out
            out.clear()
            asm = EdgeAssembler(max_edges=self.can_batch_edges, max_span_ns=self.can_batch_span_ns)
            state = _DecodeState()
            header_checked = False
            for cid, log_time, data, offset in sc.messages():
                if not header_checked and sc.header is not None:
                    header_checked = True
                    if sc.header.profile != PROFILE:
                        report(Problem("warning", "profile", f"profile is {sc.header.profile!r}, expected "
                                       f"{PROFILE!r}; reading it as {PROFILE}", offset=0))
                self._handle(cid, log_time, data, offset, asm, state, out, report)
                if out:
                    yield from out
                    out.clear()
            batch = asm.flush()
            if batch is not None:
                out.append(batch)
            if self.engine is None:
                self._emit_default_config(out, report)
            yield from out
            out.clear()

    def _emit_default_config(self, out: list, report) -> None:
        self.engine = _default_engine()
        report(Problem("warning", "missing_config",
                       "no /engine/config before the first data message: the project's default engine "
                       f"({self.engine.engine.name}) applies", topic=S.TOPIC_ENGINE_CONFIG))
        out.append(self.engine)

    def _emit(self, ev: Event, out: list, report, asm: EdgeAssembler) -> None:
        batch = asm.flush()  # edges assembled from earlier CAN frames come first (file order)
        if batch is not None:
            out.append(batch)
        if self.engine is None and not isinstance(ev, (EngineConfig, Problem)):
            self._emit_default_config(out, report)
        out.append(ev)

    def _handle(self, cid: int, log_time: int, data: bytes, offset: int, asm: EdgeAssembler,
                state: "_DecodeState", out: list, report) -> None:
        sc = self._scanner
        ch = sc.channel(cid)
        if ch is None:
            self.skipped_messages += 1
            if cid not in state.unknown_channels:
                state.unknown_channels.add(cid)
                report(Problem("error", "unknown_channel", f"message on channel id {cid} that was never defined "
                               "(its Channel record is lost); such messages are skipped", log_time_ns=log_time,
                               offset=offset))
            return
        topic = ch.topic
        self.message_count += 1
        if self._first_log_time is None:
            self._first_log_time = log_time
        if self._last_log_time is not None and log_time < self._last_log_time:
            self.time_backwards += 1
            if self.time_backwards <= 10:  # a file written out of order would flood the list otherwise
                more = "; further ones are only counted" if self.time_backwards == 10 else ""
                report(Problem("warning", "time_backwards", f"log_time {log_time} is before the latest "
                               f"message's {self._last_log_time}{more}", topic=topic, log_time_ns=log_time,
                               offset=offset))
        self._last_log_time = log_time if self._last_log_time is None else max(self._last_log_time, log_time)

        known = (topic in (S.TOPIC_ENGINE_CONFIG, S.TOPIC_OPERATING_POINT, S.TOPIC_EDGES, S.TOPIC_CAN_FRAMES)
                 or topic.startswith(S.TOPIC_TRUTH_PREFIX) or _PRESSURE_TOPIC.match(topic) is not None)
        if not known:
            n = self.ignored_topics.get(topic, 0)
            self.ignored_topics[topic] = n + 1
            if n == 0:
                report(Problem("info", "unknown_topic", "topic not in crank-monitor/1: ignored", topic=topic,
                               log_time_ns=log_time, offset=offset))
            return
        if ch.message_encoding != MessageEncoding.JSON:
            self.skipped_messages += 1
            if cid not in state.bad_encoding:
                state.bad_encoding.add(cid)
                report(Problem("error", "encoding", f"message encoding {ch.message_encoding!r} is not json; "
                               "messages of this channel are skipped", topic=topic, log_time_ns=log_time,
                               offset=offset))
            return
        if cid not in state.schema_checked:
            state.schema_checked.add(cid)
            schema = sc.schema(ch.schema_id) if ch.schema_id else None
            if schema is not None and schema.encoding != SchemaEncoding.JSONSchema:
                report(Problem("warning", "schema_encoding", f"schema encoding {schema.encoding!r} is not "
                               "jsonschema; payloads are read as crank-monitor/1 JSON anyway", topic=topic,
                               offset=offset))
        try:
            obj = _JSON.decode(bytes(data).decode("utf-8"))
        except (ValueError, RecursionError) as exc:
            self.skipped_messages += 1
            report(Problem("error", "malformed_json", f"payload is not UTF-8 JSON ({exc}); message skipped",
                           topic=topic, log_time_ns=log_time, offset=offset))
            return
        try:
            self._dispatch(topic, obj, log_time, offset, asm, state, out, report)
        except _SchemaViolation as exc:
            self.skipped_messages += 1
            report(Problem("error", "schema", f"{exc}; message skipped", topic=topic, log_time_ns=log_time,
                           offset=offset))

    def _crank_source(self, topic: str, log_time: int, report) -> None:
        if topic not in self.crank_sources:
            self.crank_sources.append(topic)
            if len(self.crank_sources) > 1:
                report(Problem("warning", "two_crank_sources", "the recording carries the crank signal on both "
                               "/crank/edges and /can/frames; both are delivered", topic=topic,
                               log_time_ns=log_time))

    def _timer_bits(self) -> int:
        return (self.engine or _default_engine()).sensor.timer_bits

    def _dispatch(self, topic: str, obj: Any, log_time: int, offset: int, asm: EdgeAssembler,
                  state: "_DecodeState", out: list, report) -> None:
        if topic == S.TOPIC_EDGES:
            batch = _decode_edges(obj, log_time, self._timer_bits())
            self._crank_source(topic, log_time, report)
            self._emit(batch, out, report, asm)
        elif topic == S.TOPIC_CAN_FRAMES:
            cid, ext, data = _decode_can(obj)
            self._crank_source(topic, log_time, report)
            if not is_crank_edge(cid, ext):
                key = (cid, ext)
                self.foreign_can_frames[key] = self.foreign_can_frames.get(key, 0) + 1
                return
            if len(data) != CRANK_EDGE_DLC:
                raise _SchemaViolation(f"CrankEdge frame (id {CRANK_EDGE_ID:#05x}) must have {CRANK_EDGE_DLC} "
                                       f"data bytes, got {len(data)}")
            fr = decode_frame(data)
            if fr.reserved_set and not state.reserved_warned:
                state.reserved_warned = True
                report(Problem("warning", "can_reserved_bits", "CrankEdge frame with reserved bits set "
                               "(flags bits 1-7 or byte 7); decoded anyway", topic=topic, log_time_ns=log_time))
            if self.engine is None:
                self._emit_default_config(out, report)
            if not state.can_checked:
                state.can_checked = True
                asm.keep_cam = bool(self.engine.wheel.cam_sensor)
                if self.engine.sensor.timer_bits != 32:
                    report(Problem("warning", "can_timer_bits", f"the engine's edge timer has "
                                   f"{self.engine.sensor.timer_bits} bits but CrankEdge carries 32: ticks from "
                                   "/can/frames wrap at 2^32", topic=topic, log_time_ns=log_time))
            batch = asm.add(fr.ticks, fr.counter, fr.cam, log_time)
            if batch is not None:
                out.append(batch)
        elif topic == S.TOPIC_OPERATING_POINT:
            self._emit(_decode_operating_point(obj, log_time), out, report, asm)
        elif topic == S.TOPIC_ENGINE_CONFIG:
            cfg, notes = _engine_from_payload(obj, source=f"{self.path}:{S.TOPIC_ENGINE_CONFIG}")
            for note in notes:
                report(Problem("warning", "config_key", note, topic=topic, log_time_ns=log_time))
            if self.engine is not None:
                report(Problem("warning", "config_not_first", "/engine/config is not the first message (or comes "
                               "twice); it applies from here on", topic=topic, log_time_ns=log_time))
            if not self.engine_from_recording:
                self.engine_from_recording = True
            self.engine = cfg
            self._emit(cfg, out, report, asm)
        elif topic.startswith(S.TOPIC_TRUTH_PREFIX):
            if self.include_truth:
                self._emit(TruthMessage(topic=topic, data=obj, log_time_ns=log_time), out, report, asm)
        else:
            m = _PRESSURE_TOPIC.match(topic)
            k = int(m.group(1))
            if k < 1:
                raise _SchemaViolation("cylinder numbers are 1-based")
            self._emit(_decode_pressure(obj, k, log_time), out, report, asm)


@dataclass
class _DecodeState:
    unknown_channels: set = field(default_factory=set)
    bad_encoding: set = field(default_factory=set)
    schema_checked: set = field(default_factory=set)
    reserved_warned: bool = False
    can_checked: bool = False


def iter_events(path: str | os.PathLike, *, include_truth: bool = True, can_batch_edges: int = 256,
                can_batch_span_ns: int | None = 100_000_000) -> Iterator[Event]:
    """Stream a recording's events in file order (see :class:`RecordingReader`)."""
    return iter(RecordingReader(path, include_truth=include_truth, can_batch_edges=can_batch_edges,
                                can_batch_span_ns=can_batch_span_ns))


# --------------------------------------------------------------------------------------------
# reader: everything at once


@dataclass
class Recording:
    """Everything in one recording; lists are in file order.

    ``engine``: the engine in effect (from ``/engine/config`` merged on the defaults, or the
    defaults when the topic is missing: then ``engine_from_recording`` is False and
    ``problems`` holds a ``missing_config`` warning). ``events``: the data events in file
    order (engine configs, operating points, edge batches, pressure cycles, and a
    :class:`~monitor.signal.types.DataLoss` marker where messages were lost that may have held
    an operating point; no truth, no problems). ``truth``: ``/truth/...`` messages, kept apart. ``complete``: the file ended
    with its data-end/footer; ``truncated``: it was cut off.
    """

    path: Path
    profile: str | None
    engine: EngineConfig
    engine_from_recording: bool
    events: list = field(default_factory=list)
    operating_points: list[OperatingPoint] = field(default_factory=list)
    edge_batches: list[EdgeBatch] = field(default_factory=list)
    pressure: list[PressureCycle] = field(default_factory=list)
    truth: list[TruthMessage] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    crank_sources: list[str] = field(default_factory=list)
    ignored_topics: dict[str, int] = field(default_factory=dict)
    message_count: int = 0
    skipped_messages: int = 0
    complete: bool = False
    truncated: bool = False

    @property
    def edge_count(self) -> int:
        return sum(len(b) for b in self.edge_batches)

    def ticks(self) -> np.ndarray:
        """All edge ticks in file order (raw timer values, not unwrapped)."""
        if not self.edge_batches:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([b.ticks for b in self.edge_batches])

    def counters(self) -> np.ndarray:
        """The 16-bit edge counter of every edge, in file order."""
        if not self.edge_batches:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([(b.counter + np.arange(len(b), dtype=np.int64)) % 65536 for b in self.edge_batches])

    def problems_of(self, kind: str) -> list[Problem]:
        return [p for p in self.problems if p.kind == kind]

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "warning"]


def _span_start(start: int, end: int) -> int | None:
    """A chunk header's message start time, when the header's time span is plausible."""
    return int(start) if 0 <= start <= end < 2**63 else None


def _span_text(start: int, end: int) -> str:
    if _span_start(start, end) is None:
        return ""
    return f" (log time {start / 1e9:.3f}..{end / 1e9:.3f} s by the chunk header)"


def read_recording(path: str | os.PathLike, *, can_batch_edges: int = 256,
                   can_batch_span_ns: int | None = 100_000_000) -> Recording:
    """Read a whole recording (see the module docstring for what it survives)."""
    rd = RecordingReader(path, include_truth=True, can_batch_edges=can_batch_edges,
                         can_batch_span_ns=can_batch_span_ns)
    events: list = []
    ops: list = []
    edges: list = []
    pressure: list = []
    truth: list = []
    for ev in rd:
        if isinstance(ev, EdgeBatch):
            edges.append(ev)
            events.append(ev)
        elif isinstance(ev, Problem):
            # where messages were lost, an operating-point change may have been among them: a
            # marker in the event stream tells the analysis to infer the operating point of
            # the data after it (monitor.analysis.segment_events)
            if loses_operating_points(ev):
                events.append(DataLoss(f"{ev.kind}: {ev.message}", ev.log_time_ns))
            continue
        elif isinstance(ev, TruthMessage):
            truth.append(ev)
        elif isinstance(ev, OperatingPoint):
            ops.append(ev)
            events.append(ev)
        elif isinstance(ev, PressureCycle):
            pressure.append(ev)
            events.append(ev)
        else:
            events.append(ev)
    return Recording(path=rd.path, profile=rd.profile, engine=rd.engine, engine_from_recording=rd.engine_from_recording,
                     events=events, operating_points=ops, edge_batches=edges, pressure=pressure, truth=truth,
                     problems=list(rd.problems), crank_sources=list(rd.crank_sources),
                     ignored_topics=dict(rd.ignored_topics), message_count=rd.message_count,
                     skipped_messages=rd.skipped_messages, complete=rd.complete, truncated=rd.truncated)
