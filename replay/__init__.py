"""MCAP recording and replay (profile ``crank-monitor/1``, see docs/recording-format.md).

:mod:`replay.writer` writes recordings, :mod:`replay.reader` reads them (on the bounded
linear scan of :mod:`replay.scanner` and the payload checks of :mod:`replay.codecs`),
:mod:`replay.format` holds the format's constants and errors, :mod:`replay.player` paces a
replay in real time.
"""
from monitor.acquisition.events import Event, TruthMessage  # noqa: F401
from replay.format import PROFILE, Progress, RecordingError, RecordingFormatError  # noqa: F401
from replay.player import PlaybackStats, Player  # noqa: F401
from replay.reader import Recording, RecordingReader, iter_events, read_recording  # noqa: F401
from replay.writer import RecordingWriter  # noqa: F401
