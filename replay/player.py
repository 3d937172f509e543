"""Feed a recording's events to a consumer, as fast as possible or paced at bench time.

The events are those of the live CAN source (:class:`~monitor.signal.types.EdgeBatch` and
:class:`~monitor.acquisition.events.Problem`) plus what only a recording has (the
``EngineConfig`` first, operating points, pressure cycles, and, if asked for, truth), so the
node can consume either source with the same code. Truth messages are left out unless
``include_truth=True``: the node must never see them.
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from monitor.acquisition.events import Problem
from monitor.acquisition.events import Event
from replay.format import Progress, RecordingError
from replay.reader import RecordingReader


@dataclass(frozen=True)
class PlaybackStats:
    events: int
    stopped: bool
    wall_s: float
    log_span_ns: int


class Player:
    """Replay one recording.

    ``realtime=False``: events as fast as the consumer takes them. ``realtime=True``: each event
    with a log time is delivered when ``(log_time - first log_time) / speed`` of wall time has
    passed since the first one (events without a log time, the engine config and problems, go
    at once). Iterate (``for ev in player``) or call :meth:`run` with a callback; :meth:`stop`
    (from any thread) ends playback at the next event. :attr:`progress` gives the fraction of
    the file read and, when the recording has a summary, of its log-time span, for a progress
    bar. ``clock``/``sleep`` can be replaced (tests); the default sleep wakes up on :meth:`stop`.
    """

    def __init__(self, path: str | os.PathLike, realtime: bool = False, speed: float = 1.0, *,
                 include_truth: bool = False, can_batch_edges: int = 256,
                 can_batch_span_ns: int | None = 100_000_000,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] | None = None):
        if not (isinstance(speed, (int, float)) and speed > 0 and speed < float("inf")):
            raise RecordingError(f"playback speed must be a finite number > 0, got {speed!r}")
        self.path = path
        self.realtime = bool(realtime)
        self.speed = float(speed)
        self.include_truth = include_truth
        self._reader_kw = dict(include_truth=include_truth, can_batch_edges=can_batch_edges,
                               can_batch_span_ns=can_batch_span_ns)
        self._reader: RecordingReader | None = None
        self._clock = clock
        self._stop = threading.Event()
        self._sleep = sleep if sleep is not None else (lambda dt: self._stop.wait(dt))
        self.events_delivered = 0
        self.slept_s = 0.0

    @property
    def progress(self) -> Progress:
        if self._reader is None:
            size = os.path.getsize(self.path) if os.path.exists(self.path) else 0
            return Progress(0, size, None, None, None)
        return self._reader.progress()

    @property
    def problems(self):
        return [] if self._reader is None else list(self._reader.problems)

    def stop(self) -> None:
        """Ask playback to end (thread-safe); the iterator finishes at the next event."""
        self._stop.set()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def __iter__(self) -> Iterator[Event]:
        self._reader = RecordingReader(self.path, **self._reader_kw)
        return self._play(self._reader)

    def _play(self, reader: RecordingReader) -> Iterator[Event]:
        t0_log: int | None = None
        t0_wall = 0.0
        for ev in reader:
            if self._stop.is_set():
                return
            if self.realtime:
                lt = getattr(ev, "log_time_ns", None)
                if lt is not None and not isinstance(ev, Problem):
                    if t0_log is None:
                        t0_log, t0_wall = lt, self._clock()
                    else:
                        due = t0_wall + (lt - t0_log) / 1e9 / self.speed
                        dt = due - self._clock()
                        if dt > 0:
                            self.slept_s += dt
                            self._sleep(dt)
                            if self._stop.is_set():
                                return
            self.events_delivered += 1
            yield ev

    def run(self, callback: Callable[[Event], object]) -> PlaybackStats:
        """Call ``callback(event)`` for every event; returns counts and timings."""
        w0 = time.perf_counter()
        first = last = None
        n = 0
        for ev in self:
            lt = getattr(ev, "log_time_ns", None)
            if lt is not None:
                first = lt if first is None else first
                last = lt
            callback(ev)
            n += 1
        return PlaybackStats(events=n, stopped=self._stop.is_set(), wall_s=time.perf_counter() - w0,
                             log_span_ns=0 if first is None else last - first)
