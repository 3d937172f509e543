"""Temporary: the names of the former single module, while its last users move to
:mod:`replay.reader`, :mod:`replay.writer`, :mod:`replay.format` (removed in this change)."""
from monitor.acquisition.events import Event, TruthMessage  # noqa: F401
from replay.format import MAGIC, PROFILE, Progress, RecordingError, RecordingFormatError  # noqa: F401
from replay.reader import Recording, RecordingReader, iter_events, read_recording, refuse_folder  # noqa: F401
from replay.writer import RecordingWriter  # noqa: F401
