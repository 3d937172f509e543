"""Where bench events go: an MCAP recording (``crank-monitor/1``) or a live python-can bus.

:func:`write_recording` puts every event of :func:`monitor.bench.runner.run_session` on its
topic of docs/recording-format.md through :class:`replay.writer.RecordingWriter`: edges on
``/crank/edges`` (or, with ``can_frames=True``, as ``CrankEdge`` frames on ``/can/frames``),
operating points, pressure cycles and ``/truth/...``.

:func:`publish_can` sends the edge batches as ``CrankEdge`` frames with
:class:`monitor.acquisition.can_source.EdgeSender`, each batch when the wall clock reaches its
bench time (``time_scale`` > 1 runs faster than real time; None sends as fast as possible).
Other events are not on the CAN bus; ``on_event`` sees every event (e.g. to record the
truth alongside).
"""
from __future__ import annotations

import itertools
import os
import threading
import time
from typing import Callable, Iterable

from ..engine.config import EngineConfig
from ..errors import MonitorError
from ..signal.types import EdgeBatch, OperatingPoint, PressureCycle


def write_recording(path: str | os.PathLike, events: Iterable, *, can_frames: bool = False,
                    compression: str = "zstd", on_event: Callable[[object], None] | None = None) -> dict:
    """Write ``events`` to ``path``; returns counts per kind. The file is finished even on an exception."""
    from replay.writer import RecordingWriter

    from ..acquisition.events import TruthMessage

    counts = {"edge_batches": 0, "edges": 0, "operating_points": 0, "pressure_cycles": 0, "truth": 0,
              "can_frames": 0}
    it = iter(events)
    try:
        first = next(it)  # a session that cannot start fails before the file is created
    except StopIteration:
        first = None
    with RecordingWriter(path, compression=compression) as w:
        for ev in ([] if first is None else itertools.chain([first], it)):
            if isinstance(ev, EdgeBatch):
                if can_frames:
                    w.write_edges_as_can(ev)
                    counts["can_frames"] += len(ev)
                else:
                    w.write_edges(ev)
                counts["edge_batches"] += 1
                counts["edges"] += len(ev)
            elif isinstance(ev, OperatingPoint):
                w.write_operating_point(ev)
                counts["operating_points"] += 1
            elif isinstance(ev, PressureCycle):
                w.write_pressure(ev)
                counts["pressure_cycles"] += 1
            elif isinstance(ev, TruthMessage):
                w.write_truth(ev.subtopic, ev.data, ev.log_time_ns)
                counts["truth"] += 1
            elif isinstance(ev, EngineConfig):
                w.write_engine_config(ev, 0)
            else:
                raise TypeError(f"unknown bench event {type(ev).__name__}")
            if on_event is not None:
                on_event(ev)
    counts["messages"] = w.message_count
    return counts


def publish_can(bus, events: Iterable, *, time_scale: float | None = 1.0, timeout_s: float | None = 1.0,
                stop: threading.Event | None = None, on_event: Callable[[object], None] | None = None,
                clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> int:
    """Send the edges of ``events`` on ``bus`` paced by their bench time; returns frames sent."""
    from ..acquisition.can_source import EdgeSender

    if time_scale is not None and not time_scale > 0:
        raise MonitorError(f"time_scale must be > 0 or None, got {time_scale!r}")
    sender = EdgeSender(bus, timeout_s=timeout_s)
    t0 = None
    for ev in events:
        if stop is not None and stop.is_set():
            break
        if on_event is not None:
            on_event(ev)
        if not isinstance(ev, EdgeBatch):
            continue
        if time_scale is not None:
            now = clock()
            if t0 is None:
                t0 = now - ev.log_time_ns / 1e9 / time_scale
            wait = t0 + ev.log_time_ns / 1e9 / time_scale - now
            if wait > 0:
                sleep(wait)
        sender.send_batch(ev)
    return sender.frames_sent
