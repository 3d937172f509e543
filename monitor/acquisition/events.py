"""The events every source delivers, and the one abstract :class:`Source`.

A source (python-can's idea of one abstract bus with thin adapters) is an iterable of
:data:`Event` s with a ``close()``: the live CAN source
(:class:`monitor.acquisition.can_source.CanEdgeSource`), a recording
(:class:`replay.reader.RecordingReader`), DAQ files (:class:`monitor.daq_import.DaqSource`)
or any iterable of events the node is given. Data events are the shared types of
:mod:`monitor.signal.types` (``EdgeBatch``, ``OperatingPoint``, ``PressureCycle``) and the
engine (``EngineConfig``, first, where the source knows it); the bench's ``/truth/``
messages are :class:`TruthMessage` (never used by the estimators); anything that went
wrong on the way is a :class:`Problem` event, which a consumer may log and otherwise
ignore (it never carries data).
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Protocol, Union, runtime_checkable

from ..engine.config import EngineConfig
from ..errors import MonitorError
from ..signal.types import EdgeBatch, OperatingPoint, PressureCycle

SEVERITIES = ("info", "warning", "error")


class AcquisitionError(MonitorError):
    """Bad input to an acquisition function (bad frame layout, value out of range ...)."""


@dataclass(frozen=True)
class Problem:
    """Something a source noticed and worked around.

    ``severity``: ``"info"``, ``"warning"`` (data kept, but something is unusual) or ``"error"``
    (something was skipped or lost). ``kind``: a short machine-readable tag such as
    ``"malformed_json"``, ``"schema"``, ``"truncated"``, ``"bus_error"``, ``"error_frame"``.
    ``topic``/``log_time_ns``/``offset`` locate it where known (offset = byte offset in a file).
    """

    severity: str
    kind: str
    message: str
    topic: str | None = None
    log_time_ns: int | None = None
    offset: int | None = None

    def __post_init__(self) -> None:
        if self.severity not in SEVERITIES:
            raise ValueError(f"Problem.severity must be one of {SEVERITIES}, got {self.severity!r}")

    def __str__(self) -> str:
        where = []
        if self.topic is not None:
            where.append(self.topic)
        if self.log_time_ns is not None:
            where.append(f"log_time={self.log_time_ns}")
        if self.offset is not None:
            where.append(f"offset={self.offset}")
        loc = f" [{', '.join(where)}]" if where else ""
        return f"{self.severity}: {self.kind}: {self.message}{loc}"


#: the topic prefix of the bench's truth messages (``replay.schemas.TOPIC_TRUTH_PREFIX``)
TRUTH_TOPIC_PREFIX = "/truth/"


@dataclass(frozen=True)
class TruthMessage:
    """A ``/truth/...`` message of a synthetic recording: what the generator knew.

    Kept apart from the data: the monitor must never use it for identification or diagnosis
    (tests and benchmarks may). ``subtopic`` is the topic without the ``/truth/`` prefix.
    """

    topic: str
    data: Any
    log_time_ns: int
    is_truth: bool = True

    @property
    def subtopic(self) -> str:
        return self.topic[len(TRUTH_TOPIC_PREFIX):]


#: what a source yields
Event = Union[EngineConfig, OperatingPoint, EdgeBatch, PressureCycle, TruthMessage, Problem]


@runtime_checkable
class Source(Protocol):
    """One abstract source of :data:`Event` s: iterate it once for its events, in order; ``close()``
    releases what it holds (a bus, a file) and may be called more than once."""

    def __iter__(self) -> Iterator[Event]: ...

    def close(self) -> None: ...


class SourceBase:
    """Context-manager behaviour of a :class:`Source` (``with source: for ev in source: ...``)."""

    def close(self) -> None:
        """Nothing to release (a subclass with a bus or a file overrides it)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


#: the topic of operating-point messages (``replay.schemas.TOPIC_OPERATING_POINT``)
OPERATING_POINT_TOPIC = "/bench/operating_point"


def loses_operating_points(p: Problem) -> bool:
    """Whether a source problem may have lost an operating-point message: an error not tied
    to another topic (a corrupt chunk or record, a resync) or one on the operating-point
    topic. The data after it then gets its operating point from the data."""
    return p.severity == "error" and p.topic in (None, OPERATING_POINT_TOPIC) and p.kind not in ("profile",)
