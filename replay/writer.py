"""Write MCAP recordings of profile ``crank-monitor/1`` (docs/recording-format.md).

:class:`RecordingWriter` (a context manager) puts each kind of data on its topic as
JSON (schema encoding ``jsonschema``), keeps ``log_time`` monotonic and closes the open chunk
at least once per ``flush_interval_ns`` of bench time, so a killed recorder loses at most
that much.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from monitor.acquisition.frames import (
    CRANK_EDGE_ID,
)
from monitor.engine.config import EngineConfig
from monitor.signal.types import EdgeBatch, OperatingPoint, PressureCycle
from replay import schemas as S
from replay.format import _U64, LIBRARY, PROFILE, RecordingError, _default_engine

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
