"""The ``crank-monitor/1`` MCAP format's constants, errors and progress (see
:mod:`replay.reader`, :mod:`replay.writer`, docs/recording-format.md)."""
from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from monitor.engine.config import EngineConfig, default_engine
from monitor.errors import MonitorError
from replay import schemas as S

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


@lru_cache(maxsize=1)
def _default_engine() -> EngineConfig:
    return default_engine()


@lru_cache(maxsize=1)
def _default_tables() -> dict[str, dict[str, Any]]:
    return _default_engine().to_dict()


def _span_start(start: int, end: int) -> int | None:
    """A chunk header's message start time, when the header's time span is plausible."""
    return int(start) if 0 <= start <= end < 2**63 else None


def _span_text(start: int, end: int) -> str:
    if _span_start(start, end) is None:
        return ""
    return f" (log time {start / 1e9:.3f}..{end / 1e9:.3f} s by the chunk header)"
