"""What the node derives from the edge batches itself: bench time, the raw speed trace."""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..engine.config import EngineConfig
from ..signal.types import EdgeBatch


class BenchClock:
    """Maps edge-timer time (the chain's unwrapped ticks in ns) to bench time (log_time ns).

    The chain unwraps ticks from the first edge's raw value; this does the same with the
    last edge of every batch and keeps ``offset = log_time - timer time`` of the latest batch.
    """

    def __init__(self, timer_hz: float, timer_bits: int):
        self.timer_hz = float(timer_hz)
        self.mask = (1 << int(timer_bits)) - 1
        self._raw: int | None = None
        self._unwrapped = 0
        self.offset_ns: int | None = None

    def update(self, batch: EdgeBatch) -> None:
        if not len(batch):
            return
        last = int(batch.ticks[-1])
        if self._raw is None:
            first = int(batch.ticks[0])
            self._raw, self._unwrapped = first, first
        d = (last - self._raw) & self.mask
        if d > self.mask // 2:  # reordered / stale edge: keep the mapping
            return
        self._unwrapped += d
        self._raw = last
        self.offset_ns = int(batch.log_time_ns) - int(round(self._unwrapped * 1e9 / self.timer_hz))

    def to_bench(self, timer_ns: int) -> int:
        return int(timer_ns) + (self.offset_ns or 0)


class RawSpeedTrace:
    """Raw per-tooth speed from edge batches (no wheel correction), handed out in batches.

    omega_k = pitch / (t_k - t_{k-1}) with the nominal pitch 360/teeth; an interval longer
    than 1.8 times the median of its batch spans the missing-tooth gap ((missing + 1)
    pitches). Edges after a counter gap start afresh. Time stamps are bench time.
    """

    def __init__(self, cfg: EngineConfig, emit: Callable[[np.ndarray, np.ndarray], object], batch: int = 4096):
        self.pitch_rad = 2.0 * math.pi / int(cfg.wheel.teeth)
        self.gap_pitches = int(cfg.wheel.missing) + 1
        self.timer_hz = float(cfg.sensor.timer_hz)
        self.mask = (1 << int(cfg.sensor.timer_bits)) - 1
        self.emit = emit
        self.batch = int(batch)
        self._t: list[np.ndarray] = []
        self._w: list[np.ndarray] = []
        self._n = 0
        self._last_tick: int | None = None
        self._next_counter: int | None = None
        self.samples = 0

    def add(self, b: EdgeBatch) -> None:
        n = len(b)
        if n == 0:
            return
        ticks = b.ticks
        if self._last_tick is not None and self._next_counter == b.counter:
            ticks = np.concatenate([[self._last_tick], ticks])
        self._last_tick = int(b.ticks[-1])
        self._next_counter = (b.counter + n) % 65536
        if ticks.size < 2:
            return
        dt = (np.diff(ticks) & self.mask).astype(np.float64) / self.timer_hz
        ok = dt > 0
        if not np.any(ok):
            return
        med = float(np.median(dt[ok]))
        pitches = np.where(dt > 1.8 * med, self.gap_pitches, 1)
        omega = np.where(ok, pitches * self.pitch_rad / np.where(ok, dt, 1.0), np.nan)
        t_last = int(b.log_time_ns)
        back = np.cumsum((dt[::-1] * 1e9))[::-1] - dt * 1e9  # ns from edge k to the last edge
        t_ns = (t_last - np.round(back)).astype(np.int64)
        self._t.append(t_ns)
        self._w.append(omega)
        self._n += t_ns.size
        if self._n >= self.batch:
            self.flush()

    def flush(self) -> None:
        if not self._n:
            return
        t, w = np.concatenate(self._t), np.concatenate(self._w)
        self._t, self._w, self._n = [], [], 0
        self.samples += t.size
        self.emit(t, w)

