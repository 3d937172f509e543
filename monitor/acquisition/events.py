"""Event types that acquisition (live CAN) and replay (MCAP) deliver besides the shared data
types of :mod:`monitor.signal.types` (``EdgeBatch``, ``OperatingPoint``, ``PressureCycle``).

Both sources yield the same types, so the node can consume either one: data events are the
shared types, and anything that went wrong on the way is a :class:`Problem` event, which a
consumer may log and otherwise ignore (it never carries data).
"""
from __future__ import annotations

from dataclasses import dataclass
from ..errors import MonitorError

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


#: the topic of operating-point messages (``replay.schemas.TOPIC_OPERATING_POINT``)
OPERATING_POINT_TOPIC = "/bench/operating_point"


def loses_operating_points(p: Problem) -> bool:
    """Whether a source problem may have lost an operating-point message: an error not tied
    to another topic (a corrupt chunk or record, a resync) or one on the operating-point
    topic. The data after it then gets its operating point from the data."""
    return p.severity == "error" and p.topic in (None, OPERATING_POINT_TOPIC) and p.kind not in ("profile",)
