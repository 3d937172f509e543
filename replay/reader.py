"""Read MCAP recordings of profile ``crank-monitor/1`` (docs/recording-format.md).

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

import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding

from monitor.acquisition.events import Event, Problem, SourceBase, TruthMessage, loses_operating_points
from monitor.acquisition.frames import (
    CRANK_EDGE_DLC,
    CRANK_EDGE_ID,
    EdgeAssembler,
    decode_frame,
    is_crank_edge,
)
from monitor.engine.config import EngineConfig
from monitor.signal.types import DataLoss, EdgeBatch, OperatingPoint, PressureCycle
from replay import schemas as S
from replay.codecs import (
    _JSON,
    _decode_can,
    _decode_edges,
    _decode_operating_point,
    _decode_pressure,
    _engine_from_payload,
    _SchemaViolation,
)
from replay.format import _PRESSURE_TOPIC, PROFILE, Progress, RecordingError, _default_engine
from replay.scanner import _Scanner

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
        self._iterator: Iterator[Event] | None = None  # the iteration, for close()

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
        if self._iterator is not None:
            self._iterator.close()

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
