"""MCAP recording and replay (profile ``crank-monitor/1``, see docs/recording-format.md)."""
from replay.mcap_io import (  # noqa: F401
    PROFILE,
    Event,
    Progress,
    Recording,
    RecordingError,
    RecordingFormatError,
    RecordingReader,
    RecordingWriter,
    TruthMessage,
    iter_events,
    read_recording,
)
from replay.player import PlaybackStats, Player  # noqa: F401
