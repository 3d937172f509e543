"""The monitor node: a live or replayed session through the signal chain and the
identification worker into the sinks.

Pipeline::

    source (CAN bus / recording player)  --events-->  Node.process()      [caller's thread]
        -> SignalChain.feed()  -> averaged blocks -> WorkItem -> BlockQueue (bounded)
    BlockQueue -> Worker thread -> Identifier.identify() -> BlockResult -> sinks

Acquisition never waits on the worker (``overflow="merge"``, the live default): the queue
holds ``queue_blocks`` items; when a block arrives at a full queue it is merged into the
newest queued item of the same operating point (cycle-weighted average, see
:meth:`~monitor.worker.WorkItem.merged_with`), or else the oldest adjacent pair of
mergeable items is merged, or else the oldest item is skipped. Every chain block ends up
in exactly one result: ``ok``/``failed`` (fitted, possibly holding merged blocks),
``merged`` (folded into the result of an earlier block, named in its warnings) or
``skipped`` (overflow, operating-point transition, speed ramp, shutdown), and each is counted.
Memory is bounded: the chain's own buffers, ``queue_blocks`` items of three 720-sample
curves, the identifier's reference point, running summary statistics and the raw speed
trace batch. A replay that is not paced may use ``overflow="wait"`` instead (the player
waits for the worker, so every block is fitted on its own and the result does not depend
on timing); that is the default of ``monitor replay`` without ``--realtime``.

Identification (:mod:`monitor.worker`): cranking blocks give the compression ratio used
by the later fired fits; the first fired block of an operating point is a full
Levenberg-Marquardt fit from the correlations, later ones Gauss-Newton steps with that
fit's Jacobian plus one step with the exact residual (``IdentifyOptions.refine_steps``),
warm-started full fits when a step leaves the trust region; blocks whose mean speed trends
by more than ``max_speed_spread_rel`` (ramps) are skipped. Tooth-pitch and run-out errors
are learned online in motored phases (``learn_wheel``), as the offline analysis does.

The worker is a thread: the project's numba kernels (signal chain, cycle model, crank
dynamics) run with ``nogil=True``, so acquisition and identification overlap on two
cores when the acquisition side is idle enough (measured in ``benchmarks/bench_node.py``: a
saturated acquisition loop, i.e. an unpaced replay, and a fit do serialise on the Python
parts of both; paced at real time, player and chain need about 1 % of a core and the CAN
receive thread a few per cent); a thread also keeps the session memory
(warm start, compression ratio) and the numba-compiled code in one process. A failure in
a fit is reported as ``BlockResult(status="failed", error=...)`` plus a
``worker_failure`` event, and the worker continues with a fresh identifier (the session
memory survives). A worker thread that dies outright (a test hook raises
:class:`~monitor.worker.WorkerKilled`) is detected by the supervisor on the next event;
its block in flight is reported failed and a new thread is started.

Operating points: every ``/bench/operating_point`` that differs from the one in force
gets a new ``op_id``; the first block completed after it is skipped as a transition when
cycles of the old point were already waiting in the chain. Without operating points (live
CAN) the mode is ``default_mode``, or ``cranking`` below ``cranking_max_rpm``, and a change
of that detected mode starts a new ``op_id`` (mean-speed jumps within a mode re-seed the
fit in the worker, see :mod:`monitor.worker`). Block times
in the results are bench time (the sources' ``log_time``), mapped from the edge timer.

Periodic diagnosis (``NodeOptions.diagnose_every_blocks``, :mod:`monitor.diagnose.online`):
the acquisition thread keeps references to the latest ``diagnose_max_blocks`` steady fired
blocks of the current operating point (a new ``op_id`` or a mean-speed jump starts afresh)
and to those of the session's latest cranking and motored phases. Every
``diagnose_every_blocks`` new fired blocks it hands a snapshot to a diagnosis thread of its
own (raised nice value), which runs :func:`monitor.diagnose.engine.diagnose_segments` on
it and delivers a :class:`~monitor.results.DiagnosisResult` to the sinks
(``log_diagnosis``). The signal chain and the worker never wait for it; a diagnosis due
while the previous one runs is skipped (``diagnosis.skipped_busy`` in the summary); an
exception gives a ``failed`` record and a ``diagnosis_failure`` event. :meth:`Node.close`
waits for a running diagnosis like for the worker (``drain_timeout_s``).
"""
from __future__ import annotations

import collections
import math
import statistics
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from .acquisition.events import Problem
from .engine.config import EngineConfig, default_engine
from .results import BlockResult, DiagnosisResult
from .signal.chain import AveragedCycle, SignalChain, SignalOptions
from .signal.types import EdgeBatch, OperatingPoint, PressureCycle
from .worker import IdentifyOptions, Identifier, SessionMemory, Worker, WorkItem, base_result

OVERFLOW_POLICIES = ("merge", "wait")


class NodeError(ValueError):
    """Bad node settings, or the node used out of order."""


@dataclass(frozen=True)
class NodeOptions:
    """Settings of the node (see the module docstring).

    ``cycles_per_block``: cycles averaged per block by the signal chain. ``signal``: further
    chain options (its ``cycles_per_block`` is replaced by ours); default: wheel learning
    off, as the first pass of ``monitor identify``. ``queue_blocks``: capacity of the queue
    to the worker. ``overflow``: ``"merge"`` (never wait) or ``"wait"``. ``max_merge_blocks``:
    most chain blocks one queued item may hold. ``default_mode``: mode of blocks without an
    operating point. ``cranking_max_rpm``: without an operating point, blocks slower than this
    are cranking. No block straddles an operating-point change: at each one the block in
    progress is closed with its cycles (``SignalChain.flush``; fewer than
    ``analysis.MIN_BLOCK_CYCLES`` are dropped and counted in ``cycles_dropped_at_changes``).
    ``max_speed_spread_rel``: skip blocks whose mean speed trends by more than this
    fraction (first vs last quarter of its cycles, :func:`monitor.analysis.is_steady`: a
    speed ramp; the models assume a periodic steady state, a single misfire is no trend);
    None keeps them. ``learn_wheel``: learn tooth-pitch and run-out errors
    online in the phases of ``learn_wheel_modes`` (motored: the compression ratio of an
    earlier cranking phase is known by then), after removing the ripple the model predicts
    there (:func:`~monitor.worker.wheel_reference_ripple`); the estimate is frozen when the
    phase ends and corrects every later block. ``learn_wheel_fired``: without such a
    phase before it, the first steady fired phase learns the wheel against the nominal fired
    model's ripple (:func:`~monitor.worker.fired_reference_ripple`) for
    ``fired_learn_revolutions`` revolutions; the estimate is applied without the revolution
    orders ``analysis.FIRED_UNLEARNED_ORDERS`` (as ``monitor identify`` does). ``speed_trace``: log the raw per-tooth speed to the sinks in batches of
    ``speed_trace_batch`` samples. ``identify``: worker options. ``drain_timeout_s``: how long
    :meth:`Node.close` waits for the worker to finish the queue (and for a running diagnosis).
    ``diagnose_every_blocks``: run the diagnosis (:mod:`monitor.diagnose.online`) each time the
    current fired operating point has this many new steady blocks, on its latest
    ``diagnose_max_blocks`` blocks (plus the session's latest cranking and motored phase);
    None or 0: off. It runs in a low-priority thread of its own; one due while the previous
    one still runs is skipped and counted. ``reorder_blocks``: most chain blocks whose results
    wait to reach the sinks in block order (:class:`BlockOrder`).
    """

    cycles_per_block: int = 20
    signal: SignalOptions | None = None
    queue_blocks: int = 4
    overflow: str = "merge"
    max_merge_blocks: int = 64
    default_mode: str = "fired"
    cranking_max_rpm: float = 600.0
    max_speed_spread_rel: float | None = 0.02
    learn_wheel: bool = True
    learn_wheel_modes: tuple[str, ...] = ("motored",)
    learn_wheel_fired: bool = True
    fired_learn_revolutions: int = 100
    speed_trace: bool = False
    speed_trace_batch: int = 4096
    identify: IdentifyOptions = field(default_factory=IdentifyOptions)
    drain_timeout_s: float | None = None
    diagnose_every_blocks: int | None = 6
    diagnose_max_blocks: int = 12
    reorder_blocks: int = 32

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise NodeError(f"NodeOptions.{name}: {why}")

        def is_int(v) -> bool:
            return isinstance(v, int) and not isinstance(v, bool)

        if not is_int(self.cycles_per_block) or self.cycles_per_block < 1:
            bad("cycles_per_block", f"must be an integer >= 1, got {self.cycles_per_block!r}")
        if self.signal is not None and not isinstance(self.signal, SignalOptions):
            bad("signal", f"must be SignalOptions or None, got {type(self.signal).__name__}")
        if not is_int(self.queue_blocks) or self.queue_blocks < 1:
            bad("queue_blocks", f"must be an integer >= 1, got {self.queue_blocks!r}")
        if self.overflow not in OVERFLOW_POLICIES:
            bad("overflow", f"must be one of {OVERFLOW_POLICIES}, got {self.overflow!r}")
        if not is_int(self.max_merge_blocks) or self.max_merge_blocks < 2:
            bad("max_merge_blocks", f"must be an integer >= 2, got {self.max_merge_blocks!r}")
        if self.default_mode not in OperatingPoint.MODES:
            bad("default_mode", f"must be one of {OperatingPoint.MODES}, got {self.default_mode!r}")
        if isinstance(self.cranking_max_rpm, bool) or not isinstance(self.cranking_max_rpm, (int, float)) \
                or not (0 <= self.cranking_max_rpm < math.inf):
            bad("cranking_max_rpm", f"must be a finite number >= 0, got {self.cranking_max_rpm!r}")
        if self.max_speed_spread_rel is not None and (isinstance(self.max_speed_spread_rel, bool) or not isinstance(
                self.max_speed_spread_rel, (int, float)) or not 0 < self.max_speed_spread_rel < math.inf):
            bad("max_speed_spread_rel", f"must be None or a number > 0, got {self.max_speed_spread_rel!r}")
        if not is_int(self.fired_learn_revolutions) or self.fired_learn_revolutions < 1:
            bad("fired_learn_revolutions", f"must be an integer >= 1, got {self.fired_learn_revolutions!r}")
        if not is_int(self.speed_trace_batch) or self.speed_trace_batch < 1:
            bad("speed_trace_batch", f"must be an integer >= 1, got {self.speed_trace_batch!r}")
        for m in self.learn_wheel_modes:
            if m not in ("motored", "cranking"):
                bad("learn_wheel_modes", f"wheel learning needs a phase without combustion (motored, cranking), "
                                         f"got {m!r}")
        if not isinstance(self.identify, IdentifyOptions):
            bad("identify", f"must be IdentifyOptions, got {type(self.identify).__name__}")
        if self.drain_timeout_s is not None and not (isinstance(self.drain_timeout_s, (int, float))
                                                     and self.drain_timeout_s >= 0):
            bad("drain_timeout_s", f"must be None or a number >= 0, got {self.drain_timeout_s!r}")
        if self.diagnose_every_blocks is not None and (not is_int(self.diagnose_every_blocks)
                                                       or self.diagnose_every_blocks < 0):
            bad("diagnose_every_blocks", f"must be None or an integer >= 0, got {self.diagnose_every_blocks!r}")
        if not is_int(self.diagnose_max_blocks) or self.diagnose_max_blocks < 2:
            bad("diagnose_max_blocks", f"must be an integer >= 2 (halves A/B), got {self.diagnose_max_blocks!r}")
        if not is_int(self.reorder_blocks) or self.reorder_blocks < 1:
            bad("reorder_blocks", f"must be an integer >= 1, got {self.reorder_blocks!r}")

    @property
    def diagnosis_on(self) -> bool:
        return bool(self.diagnose_every_blocks)

    def signal_options(self) -> SignalOptions:
        from dataclasses import replace

        base = self.signal if self.signal is not None else \
            SignalOptions(pitch_learning="gated" if self.learn_wheel else "off")
        return replace(base, cycles_per_block=self.cycles_per_block)


@dataclass
class NodeHooks:
    """Test and instrumentation hooks (all optional; called in the thread named).

    ``on_block(block, item)``: acquisition thread, every block the chain completes.
    ``on_model_eval()``: worker thread, before every model evaluation inside a fit (raise
    to inject a failure, :class:`~monitor.worker.WorkerKilled` to kill the worker).
    ``before_identify(item)``: worker thread, before each item is identified.
    ``on_result(result)``: every result, in block order (after the sinks; in the worker or
    the acquisition thread, whichever completed the order).
    ``on_diagnosis(result)``: diagnosis thread, every :class:`~monitor.results.DiagnosisResult`
    delivered (after the sinks).
    """

    on_block: Callable[[AveragedCycle, WorkItem], object] | None = None
    on_model_eval: Callable[[], object] | None = None
    before_identify: Callable[[WorkItem], object] | None = None
    on_result: Callable[[BlockResult], object] | None = None
    on_diagnosis: Callable[[DiagnosisResult], object] | None = None


# ------------------------------------------------------------------------------------ queue

class BlockQueue:
    """Bounded queue between acquisition and the worker, with merge/skip on overflow."""

    def __init__(self, capacity: int, policy: str = "merge", max_merge_blocks: int = 64, speed_jump_rel: float = 0.03):
        if capacity < 1:
            raise NodeError(f"queue capacity must be >= 1, got {capacity}")
        if policy not in OVERFLOW_POLICIES:
            raise NodeError(f"overflow policy must be one of {OVERFLOW_POLICIES}, got {policy!r}")
        self.capacity = int(capacity)
        self.policy = policy
        self.max_merge_blocks = int(max_merge_blocks)
        self.speed_jump_rel = float(speed_jump_rel)
        self._items: collections.deque[WorkItem] = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self.merges = 0          # merge operations = chain blocks that end up reported as merged
        self.skipped = 0         # items dropped because nothing could be merged
        self.peak = 0
        self.waits = 0

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    def _unlocked(self, fn: Callable[[], object]) -> None:
        """Call ``fn`` with the queue's lock released (the caller holds it; it is held again after)."""
        self._cond.release()
        try:
            fn()
        finally:
            self._cond.acquire()

    def put(self, item: WorkItem, on_wait: Callable[[], object] | None = None) -> list[WorkItem]:
        """Queue ``item``; returns the items skipped to make room (to be reported)."""
        with self._cond:
            if self._closed:
                raise NodeError("the block queue is closed")
            if self.policy == "wait":
                while len(self._items) >= self.capacity and not self._closed:
                    self.waits += 1
                    self._cond.wait(0.05)
                    if on_wait is not None:
                        self._unlocked(on_wait)
                self._append(item)
                return []
            skipped: list[WorkItem] = []
            if len(self._items) >= self.capacity:
                tail = self._items[-1]
                if tail.can_merge(item, self.speed_jump_rel, self.max_merge_blocks):
                    self._items[-1] = tail.merged_with(item)
                    self.merges += 1  # one more block reported as merged (the later item's first)
                    self._cond.notify()
                    return skipped
                for i in range(len(self._items) - 1):
                    a, b = self._items[i], self._items[i + 1]
                    if a.can_merge(b, self.speed_jump_rel, self.max_merge_blocks):
                        self._items[i] = a.merged_with(b)
                        del self._items[i + 1]
                        self.merges += 1
                        break
                else:
                    skipped.append(self._items.popleft())
                    self.skipped += 1
            self._append(item)
            return skipped

    def _append(self, item: WorkItem) -> None:
        self._items.append(item)
        self.peak = max(self.peak, len(self._items))
        self._cond.notify_all()

    def get(self) -> WorkItem | None:
        """Next item (blocks); None once the queue is closed and empty."""
        with self._cond:
            while not self._items:
                if self._closed:
                    return None
                self._cond.wait()
            item = self._items.popleft()
            self._cond.notify_all()
            return item

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def drain(self) -> list[WorkItem]:
        """Remove and return everything still queued."""
        with self._cond:
            items = list(self._items)
            self._items.clear()
            self._cond.notify_all()
            return items

    def wait_empty(self, timeout_s: float | None, poll: Callable[[], object] | None = None) -> bool:
        t_end = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while self._items:
                left = None if t_end is None else t_end - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cond.wait(0.05 if left is None else min(0.05, left))
                if poll is not None:
                    self._unlocked(poll)
            return True


class BlockOrder:
    """Hands block results to ``emit`` in chain-block order, whichever thread completes them.

    Skips are published by the acquisition thread at once, fits by the worker when done: in
    completion order a skipped block would overtake the fit of an earlier one. ``expect``
    (acquisition thread, every chain block) reserves a slot, ``put`` fills it; results leave
    from the oldest slot on as soon as it is filled. At most ``capacity`` slots: when full,
    ``wait=True`` (``overflow="wait"``) makes the acquisition wait for the worker (``poll``:
    its supervisor); otherwise the oldest unfilled slot is given up and its result, when it
    comes, is emitted at once (``out_of_order``). :meth:`flush` emits what is held (end).
    """

    def __init__(self, capacity: int, wait: bool, emit: Callable[[BlockResult], object]):
        self.capacity, self.wait, self._emit = int(capacity), bool(wait), emit
        self._slots: collections.deque[list] = collections.deque()  # [block_index, result | None], oldest first
        self._cond = threading.Condition()
        self._emitting = threading.Lock()  # one thread emits at a time, so the order holds
        self.out_of_order = 0

    def expect(self, index: int, poll: Callable[[], object] | None = None) -> None:
        with self._cond:
            while self.wait and len(self._slots) >= self.capacity:
                self._cond.wait(0.05)
                if poll is not None:
                    self._cond.release()
                    try:
                        poll()
                    finally:
                        self._cond.acquire()
            self._slots.append([int(index), None])
        self._release(keep=None if self.wait else self.capacity)

    def put(self, res: BlockResult) -> None:
        with self._cond:
            slot = next((s for s in self._slots if s[0] == res.block_index and s[1] is None), None)
            if slot is not None:
                slot[1] = res
            else:
                self.out_of_order += 1
        if slot is None:
            with self._emitting:
                self._emit(res)
        self._release()

    def flush(self) -> None:
        self._release(keep=0)

    def _release(self, keep: int | None = None) -> None:
        """Emit the filled slots from the oldest on; give up unfilled ones beyond ``keep`` left."""
        with self._emitting:
            while True:
                with self._cond:
                    if not self._slots or (self._slots[0][1] is None
                                           and (keep is None or len(self._slots) <= keep)):
                        return
                    res = self._slots.popleft()[1]
                    self._cond.notify_all()
                if res is not None:
                    self._emit(res)


# ------------------------------------------------------------------------------------ helpers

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


class RunningSummary:
    """The per-cylinder summary table of :func:`monitor.sinks.summary.summarize_rows`,
    accumulated block by block (constant memory: Welford mean/variance per cylinder and
    parameter over ``ok`` blocks)."""

    PARAMS = ("form_factor", "duration_deg", "cf_heat", "imep_pa", "mfb50_deg_atdc")
    STATUSES = ("ok", "failed", "skipped", "merged")

    def __init__(self) -> None:
        self._cyl: dict[int, dict] = {}
        self._eng = {s: 0 for s in self.STATUSES}
        self._eng_acc = {"compression_ratio": [0, 0.0], "residual_rms_rad_s": [0, 0.0]}
        self._lock = threading.Lock()

    @staticmethod
    def _finite(v) -> bool:
        return v is not None and not isinstance(v, bool) and isinstance(v, (int, float, np.floating)) \
            and math.isfinite(float(v))

    def add(self, r: BlockResult) -> None:
        with self._lock:
            self._eng[r.status] = self._eng.get(r.status, 0) + 1
            if r.status == "ok":
                for key in self._eng_acc:
                    v = getattr(r, key)
                    if self._finite(v):
                        acc = self._eng_acc[key]
                        acc[0] += 1
                        acc[1] += float(v)
            for c in r.cylinders:
                rec = self._cyl.setdefault(c.cylinder, {"counts": {s: 0 for s in self.STATUSES},
                                                        "acc": {p: [0, 0.0, 0.0] for p in self.PARAMS}})
                rec["counts"][r.status] = rec["counts"].get(r.status, 0) + 1
                if r.status != "ok":
                    continue
                for p in self.PARAMS:
                    v = getattr(c, p)
                    if self._finite(v):
                        a = rec["acc"][p]
                        a[0] += 1
                        d = float(v) - a[1]
                        a[1] += d / a[0]
                        a[2] += d * (float(v) - a[1])

    def table(self) -> list[dict]:
        with self._lock:
            out = []
            for cyl in sorted(self._cyl):
                rec = self._cyl[cyl]
                row: dict = {"cylinder": cyl}
                for s in self.STATUSES:
                    row[f"blocks_{s}"] = rec["counts"].get(s, 0)
                row["blocks_total"] = sum(rec["counts"].values())
                for p in self.PARAMS:
                    n, mean, m2 = rec["acc"][p]
                    row[f"n_{p}"] = n
                    row[f"{p}_mean"] = mean if n else math.nan
                    row[f"{p}_std"] = math.sqrt(m2 / (n - 1)) if n > 1 else math.nan
                out.append(row)
            eng: dict = {"cylinder": 0}
            for s in self.STATUSES:
                eng[f"blocks_{s}"] = self._eng.get(s, 0)
            eng["blocks_total"] = sum(self._eng.values())
            for p in self.PARAMS:
                eng[f"n_{p}"] = 0
                eng[f"{p}_mean"] = math.nan
                eng[f"{p}_std"] = math.nan
            for key, (n, s) in self._eng_acc.items():
                eng[f"{key}_mean"] = s / n if n else math.nan
            out.append(eng)
            return out


class _Latency:
    """Bounded record of latencies: count, max, and the last 4096 for median / p95."""

    def __init__(self) -> None:
        self.recent: collections.deque[float] = collections.deque(maxlen=4096)
        self.count = 0
        self.max = 0.0

    def add(self, v: float) -> None:
        self.recent.append(v)
        self.count += 1
        self.max = max(self.max, v)

    def to_json(self) -> dict:
        r = sorted(self.recent)
        if not r:
            return {"count": 0}
        return {"count": self.count, "median_s": statistics.median(r), "p95_s": r[min(len(r) - 1, int(0.95 * len(r)))],
                "max_s": self.max}


# ------------------------------------------------------------------------------------ node

class Node:
    """One monitoring session. Feed events with :meth:`process` (or :meth:`run`), then :meth:`close`.

    ``cfg``: the engine until the source delivers an ``EngineConfig`` (replays do, first);
    None = the project's default engine. ``sink``: a :class:`~monitor.sinks.base.Sink`
    (use ``MultiSink`` for several); None = no output besides :meth:`summary`.
    ``identifier_factory(options, memory, on_model_eval)``: replaces :class:`Identifier`
    (tests: slow or failing workers).
    """

    def __init__(self, cfg: EngineConfig | None = None, sink=None, options: NodeOptions | None = None, *,
                 hooks: NodeHooks | None = None, identifier_factory: Callable[..., Identifier] | None = None,
                 log: Callable[[str], object] | None = None):
        self.options = options or NodeOptions()
        if not isinstance(self.options, NodeOptions):
            raise NodeError(f"options must be NodeOptions, got {type(self.options).__name__}")
        if cfg is not None and not isinstance(cfg, EngineConfig):
            raise NodeError(f"cfg must be an EngineConfig or None, got {type(cfg).__name__}")
        self.hooks = hooks or NodeHooks()
        self.sink = sink
        self._log = log or (lambda msg: print(msg, file=sys.stderr))
        self._factory = identifier_factory or Identifier
        self.memory = SessionMemory()
        self.cfg: EngineConfig | None = None
        self.chain: SignalChain | None = None
        self.clock: BenchClock | None = None
        self.tracer: RawSpeedTrace | None = None
        self.op: OperatingPoint | None = None
        self.op_id = 0
        self._uncorrected_warned: int | None = None
        self._last_mode: str | None = None
        self._wheel_slot: tuple | None = None   # (op_id, ripple or exception) from the reference thread
        self._wheel_wanted: int | None = None   # op_id waiting for a reference (speed from its first block)
        self._wheel_lock = threading.Lock()
        self.wheel_phases = 0
        self._wheel_reference_cr: float | None = None  # CR of the model ripple the wheel was learned against
        self._fired_learning: int | None = None  # op_id of a fired phase the wheel is being learned in
        self._chain_damage_seen: dict[str, int] = {}  # the chain's damage counters at the last batch
        self._lock = threading.Lock()
        self.summary_table = RunningSummary()
        self.latency = _Latency()
        self.fit_time = _Latency()
        self.counts = collections.Counter()
        self.sink_errors = 0
        self._sink_error_reported = False
        self.results_by_index: dict[int, str] = {}  # chain block index -> status (bounded by the session length)
        self._after_loss: str | None = None  # lost data that may have held an operating point (reason)
        self._keep_index = True
        self.queue = BlockQueue(self.options.queue_blocks, self.options.overflow, self.options.max_merge_blocks,
                                self.options.identify.speed_jump_rel)
        self.worker = Worker(self.queue.get, self._deliver, self._make_identifier,
                             before_identify=self.hooks.before_identify)
        self._order = BlockOrder(self.options.reorder_blocks, self.options.overflow == "wait", self._emit)
        self._opened = False
        self._closed = False
        self._abandoned: list[WorkItem] = []
        self._t_wall0: float | None = None
        self._bench_first: int | None = None
        self._bench_last: int | None = None
        self.last_summary: dict | None = None
        # periodic diagnosis (acquisition thread collects, a diagnosis thread runs)
        from .diagnose.online import DiagnosisRunner

        self.diagnosis = DiagnosisRunner(self._deliver_diagnosis)
        self._diag_lock = threading.Lock()
        self._diag_closed = False
        self._diag_fired: collections.deque = collections.deque(maxlen=self.options.diagnose_max_blocks)
        self._diag_op_id: int | None = None
        self._diag_new = 0
        self._diag_phases: dict[str, tuple[int, OperatingPoint | None, collections.deque]] = {}
        self._diag_index = 0
        self.last_diagnosis: DiagnosisResult | None = None
        self.diagnosis_time = _Latency()
        if cfg is not None:
            self._set_engine(cfg, announce=False)

    # ---- lifecycle
    def _make_identifier(self) -> Identifier:
        return self._factory(self.options.identify, self.memory, self.hooks.on_model_eval)

    def open(self) -> "Node":
        if self._closed:
            raise NodeError("this node was closed; make a new one")
        if not self._opened:
            if self.sink is not None:
                self.sink.open()
            self.worker.start()
            self._opened = True
            self._t_wall0 = time.perf_counter()
        return self

    def __enter__(self) -> "Node":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(drain=exc_type is None)

    # ---- sinks (errors are counted, never allowed to stop the node)
    def _sink_call(self, method: str, *args) -> None:
        if self.sink is None:
            return
        try:
            getattr(self.sink, method)(*args)
        except Exception as exc:  # noqa: BLE001
            with self._lock:
                self.sink_errors += 1
                first = not self._sink_error_reported
                self._sink_error_reported = True
            if first:
                self._log(f"monitor node: sink {method}() failed ({type(exc).__name__}: {exc}); "
                          "further sink errors are only counted")

    def event(self, kind: str, text: str, t_ns: int | None = None) -> None:
        with self._lock:
            self.counts[f"events_{kind}"] += 1
        self._sink_call("log_event", kind, text, int(t_ns if t_ns is not None else (self._bench_last or 0)))

    # ---- events
    def process(self, ev) -> None:
        """Handle one source event (EngineConfig, OperatingPoint, EdgeBatch, PressureCycle, Problem)."""
        if not self._opened:
            self.open()
        self.worker.check()
        if self._wheel_slot is not None:
            self._apply_wheel_reference()
        if isinstance(ev, EdgeBatch):
            self._feed(ev)
        elif isinstance(ev, OperatingPoint):
            self._set_op(ev)
        elif isinstance(ev, EngineConfig):
            self._set_engine(ev)
        elif isinstance(ev, PressureCycle):
            self.counts["pressure_cycles"] += 1
        elif isinstance(ev, Problem):
            self.counts[f"problems_{ev.severity}"] += 1
            kind = {"error": "error", "warning": "warning"}.get(ev.severity, "info")
            self.event(kind, str(ev), ev.log_time_ns)
            self._mark_loss(ev)
        elif getattr(ev, "is_truth", False):
            # the node must never use truth: drop it (and say so once)
            if not self.counts["truth_ignored"]:
                self.event("warning", "a /truth message reached the node; truth is never used and was ignored")
            self.counts["truth_ignored"] += 1
        else:
            raise NodeError(f"the node cannot handle a {type(ev).__name__} event")

    def run(self, events: Iterable, progress: Callable[["Node"], object] | None = None,
            progress_every: int = 64) -> dict:
        """Process every event, then :meth:`close`; returns the summary."""
        self.open()
        try:
            for i, ev in enumerate(events):
                self.process(ev)
                if progress is not None and i % progress_every == 0:
                    progress(self)
        except BaseException:
            self.close(drain=False)
            raise
        return self.close()

    def _set_engine(self, cfg: EngineConfig, announce: bool = True) -> None:
        if self.chain is not None:
            pending = self._flush_chain()
            if announce:
                self.event("warning", f"engine configuration replaced mid-session ({cfg.engine.name}); the "
                           f"signal chain restarts ({pending} blocks flushed)")
            self.op_id += 1
        self.cfg = cfg
        self._diag_reset(all_phases=True)
        self.chain = SignalChain(cfg, self.options.signal_options())
        self._chain_damage_seen = {}
        if self.chain.options.pitch_learning == "gated":
            self.chain.set_learning(False)  # only with a model reference (see _start_wheel_reference)
        if self.op is not None:
            self.chain.set_operating_point(self.op)
        self.clock = BenchClock(cfg.sensor.timer_hz, cfg.sensor.timer_bits)
        if self.tracer is not None:
            self.tracer.flush()
        self.tracer = RawSpeedTrace(cfg, lambda t, w: self._sink_call("log_speed_trace", t, w),
                                    self.options.speed_trace_batch) if self.options.speed_trace else None

    def _ensure_chain(self) -> None:
        if self.chain is None:
            self._set_engine(default_engine(), announce=False)
            self.event("warning", "no engine configuration before the first edges: the default engine applies")

    def _set_op(self, op: OperatingPoint) -> None:
        if self.op is not None and op.to_json() == self.op.to_json() and op.extra == self.op.extra:
            self.counts["operating_points_repeated"] += 1
            return
        self.counts["operating_points"] += 1
        if self.chain is not None:
            # the block in progress belongs to the phase it was measured in: closed with what
            # it has (a short block from MIN_BLOCK_CYCLES cycles, as monitor identify does),
            # so no block straddles the change
            from .analysis import MIN_BLOCK_CYCLES, _min_cycles

            pending = self.chain.pending_cycles
            # a cranking phase from one complete cycle (MIN_CRANKING_BLOCK_CYCLES), as identify
            least = _min_cycles(self.op, MIN_BLOCK_CYCLES) if self.op is not None else MIN_BLOCK_CYCLES
            blocks = self.chain.flush(least, int(op.log_time_ns or 0))
            if pending and not blocks:
                self.counts["cycles_dropped_at_changes"] += pending
            for blk in blocks:
                self._on_block(blk)
        self.op = op
        self.op_id += 1
        if self.chain is not None:
            self.chain.set_operating_point(op)
            self._stop_wheel_learning()
        desc = ", ".join(f"{k} {v}" for k, v in op.to_json().items())
        self.event("operating_point", f"operating point {self.op_id}: {desc}", op.log_time_ns)
        if self.options.learn_wheel and op.mode in self.options.learn_wheel_modes:
            # learning starts after the first steady block of the phase (the ramp into it is
            # not in the model ripple), with that block's mean speed (as monitor.analysis)
            self._wheel_wanted = self.op_id
        elif (self.options.learn_wheel and self.options.learn_wheel_fired and op.mode == "fired"
              and self.chain is not None and self.chain.options.pitch_learning == "gated"
              and not self.chain.wheel_estimate().applied):
            # no wheel applied so far (no motored phase, or a fired phase that ended before
            # enough revolutions): learn while firing
            self._wheel_wanted = self.op_id

    def _feed(self, batch: EdgeBatch) -> None:
        self._ensure_chain()
        self.counts["edge_batches"] += 1
        self.counts["edges"] += len(batch)
        if self._bench_first is None:
            self._bench_first = int(batch.log_time_ns)
        self._bench_last = int(batch.log_time_ns)
        self.clock.update(batch)
        if self.tracer is not None:
            self.tracer.add(batch)
        blocks = self.chain.feed(batch)
        self._report_chain_damage(int(batch.log_time_ns))
        for blk in blocks:
            self._on_block(blk)

    #: most data-quality events of one kind per session; later ones are counted only
    MAX_DAMAGE_EVENTS = 20

    def _report_chain_damage(self, t_ns: int) -> None:
        """A data-quality event when the edges of a batch were lost, repaired or dropped
        (counter jumps and restarts, lost edges, sync losses, duplicates, stale or invalid
        edges): the counters alone do not say when it happened."""
        from .analysis import _CHAIN_DAMAGE

        st = self.chain.stats
        now = {k: int(getattr(st, k)) for k in _CHAIN_DAMAGE}
        last = self._chain_damage_seen
        self._chain_damage_seen = now
        for k, v in now.items():
            d = v - last.get(k, 0)
            if d <= 0:
                continue
            n = self.counts[f"damage_events_{k}"]
            self.counts[f"damage_events_{k}"] += 1
            if n < self.MAX_DAMAGE_EVENTS:
                more = " (later ones are counted only)" if n + 1 == self.MAX_DAMAGE_EVENTS else ""
                self.event("warning", f"signal chain: {d} {k.replace('_', ' ')} in this edge batch "
                           f"({v} in the session){more}", t_ns)

    def _mode_for(self, blk: AveragedCycle) -> str:
        if self.op is not None:
            return self.op.mode
        if blk.mean_speed_rpm < self.options.cranking_max_rpm:
            return "cranking"
        return self.options.default_mode

    def _mark_loss(self, problem: Problem) -> None:
        """Lost data that may have held an operating-point message
        (``acquisition.events.loses_operating_points``): the block in progress is closed under the operating point
        before the loss, and the first block after it is labelled from its data
        (``monitor.signal.oplabel.infer_mode``), as ``monitor identify`` does."""
        from .acquisition.events import loses_operating_points

        if not loses_operating_points(problem) or self.chain is None or self.op is None:
            return
        from .analysis import MIN_BLOCK_CYCLES, _min_cycles

        for blk in self.chain.flush(_min_cycles(self.op, MIN_BLOCK_CYCLES), int(problem.log_time_ns or 0)):
            self._on_block(blk)
        self._after_loss = f"{problem.kind}: {problem.message}"

    def _infer_after_loss(self, blk: AveragedCycle) -> None:
        """The operating point of the first block after lost data, from the block itself: the
        same mode at about the same speed keeps the operating point before the loss; another
        becomes a new one with the inferred mode and the measured speed only (flagged)."""
        from .analysis import operating_point_after_loss
        from .signal.oplabel import infer_mode

        why, self._after_loss = self._after_loss, None
        inf = infer_mode([blk], self.cfg.engine.cylinders)
        t = self.clock.to_bench(blk.t_start_ns)
        op = operating_point_after_loss(self.op, inf, t)
        if op is None:
            if inf.mode is None:
                self.event("warning", f"operating_point_inferred: after lost data ({why}) the block's operating "
                           f"point could not be told ({inf.reason}); the one before the loss is kept", t)
            else:
                self.event("info", f"operating_point_inferred: after lost data ({why}) the data look like the "
                           f"operating point before it ({inf.mode}, {inf.speed_rpm:.0f} rpm): kept", t)
            return
        self.counts["operating_points_inferred"] += 1
        self.op = op
        self.op_id += 1
        self.chain.set_operating_point(op)
        self._stop_wheel_learning()
        self.event("warning", f"operating_point_inferred: operating point {self.op_id} after lost data ({why}) "
                   f"taken as {inf.mode} from the data ({inf.reason}); load, ignition and intake unknown", t)

    def _on_block(self, blk: AveragedCycle) -> None:
        now = time.perf_counter()
        self.counts["blocks"] += 1
        if self._after_loss is not None and self.op is not None:
            self._infer_after_loss(blk)
        mode = self._mode_for(blk)
        if self.op is None and self._last_mode is not None and mode != self._last_mode:
            self.op_id += 1  # no operating points from the source: a detected mode change starts a new one
            self.event("operating_point", f"operating point {self.op_id}: {mode} detected from the mean speed "
                       f"({blk.mean_speed_rpm:.0f} rpm)", self.clock.to_bench(blk.t_start_ns))
        self._last_mode = mode
        if self._wheel_wanted == self.op_id and self._steady(blk):
            self._wheel_wanted = None
            self._start_wheel_reference(self.op_id, self.op, float(blk.mean_speed_rpm))
        if self._fired_learning is not None and \
                self.chain.stats.revolutions_learned >= self.options.fired_learn_revolutions:
            self._stop_wheel_learning()
        fit_blk = blk
        if mode == "fired":
            # identification sees the burning cycles only (the diagnosis gets the block as it came)
            from .analysis import identification_block

            fit_blk, mis = identification_block(self.cfg, blk, self.chain.options.smoothing)
            if mis is not None and mis["count"]:
                with self._lock:
                    self.counts["misfire_cycles"] += mis["count"]
                    self.counts["misfire_blocks"] += 1
                self.event("misfire", f"block {int(blk.block_index)}: {mis['text']}", self.clock.to_bench(blk.t_end_ns))
            elif mis is not None:
                with self._lock:
                    self.counts["drift_removed_blocks"] += 1
        item = WorkItem(block_indices=[int(blk.block_index)], op_id=self.op_id, op=self.op, mode=mode,
                        cfg=self.cfg, cycles_used=int(fit_blk.cycles_used),
                        omega_rad_s=np.array(fit_blk.omega_rad_s, dtype=float),
                        omega_raw_rad_s=np.array(fit_blk.omega_raw_rad_s, dtype=float),
                        omega_std_rad_s=np.array(fit_blk.omega_std_rad_s, dtype=float),
                        noise_rad_s=float(fit_blk.noise_rad_s), smoothing_lambda=float(fit_blk.smoothing_lambda),
                        mean_speed_rpm=float(fit_blk.mean_speed_rpm),
                        t_start_ns=self.clock.to_bench(blk.t_start_ns), t_end_ns=self.clock.to_bench(blk.t_end_ns),
                        flags=tuple(fit_blk.flags), skipped_cycles=int(blk.skipped_cycles), t_ready=now)
        if self.hooks.on_block is not None:
            self.hooks.on_block(blk, item)
        if item.mode == "fired" and "wheel_uncorrected" in item.flags and self._uncorrected_warned != self.op_id:
            self._uncorrected_warned = self.op_id
            self.event("warning", "fired blocks without tooth-pitch / run-out correction (no wheel estimate learned "
                       "or loaded): their fits include the wheel errors", item.t_end_ns)
        self._order.expect(item.block_index, poll=self.worker.check)  # from here on a result is published
        if self.options.max_speed_spread_rel is not None and not self._steady(blk):
            rpm = np.asarray(blk.cycle_speed_rpm, dtype=float)
            self._skip(item, f"not steady: the mean speed trends by more than "
                       f"{100 * self.options.max_speed_spread_rel:.1f} % within the block (cycle speeds "
                       f"{rpm.min():.0f}..{rpm.max():.0f} rpm)", "skipped_unsteady")
            return
        for old in self.queue.put(item, on_wait=self.worker.check):
            self._skip(old, "identification fell behind and no queued block could be merged", "skipped_overflow")
        if self.options.diagnosis_on:
            self._diag_collect(blk, item)

    def _steady(self, blk: AveragedCycle) -> bool:
        from .analysis import STEADY_SPEED_SPREAD, is_steady

        spread = self.options.max_speed_spread_rel
        return is_steady(blk, STEADY_SPEED_SPREAD if spread is None else spread)

    # ---- online wheel learning
    def _wait_worker_idle(self, timeout_s: float | None) -> bool:
        t_end = None if timeout_s is None else time.monotonic() + timeout_s
        if not self.queue.wait_empty(timeout_s, poll=self.worker.check):
            return False
        while self.worker.in_flight is not None:
            self.worker.check()
            if t_end is not None and time.monotonic() > t_end:
                return False
            time.sleep(0.005)
        return True

    def _start_wheel_reference(self, op_id: int, op: OperatingPoint | None, speed_rpm: float) -> None:
        """Compute the model ripple of this motored phase, then learn the wheel against it.

        The compression ratio is that of the cranking fits queued before (the worker is let
        finish them). With ``overflow="wait"`` this happens in the acquisition thread (a
        replay then learns from the same edges however fast it runs); otherwise in a helper
        thread, and learning starts at the first event after it is done.
        """
        from .worker import fired_reference_ripple, wheel_reference_ripple

        cfg = self.cfg
        reference = fired_reference_ripple if op is not None and op.mode == "fired" else wheel_reference_ripple

        def compute() -> None:
            waited = self._wait_worker_idle(None if self.options.overflow == "wait" else 30.0)
            cr = self.memory.compression_ratio or cfg.engine.compression_ratio
            try:
                rip = reference(cfg, op, speed_rpm, cr)
                result = (rip, cr, waited)
            except Exception as exc:  # noqa: BLE001 - reported, learning simply does not start
                result = exc
            with self._wheel_lock:
                self._wheel_slot = (op_id, result, speed_rpm)

        if self.options.overflow == "wait":
            compute()
            self._apply_wheel_reference()
        else:
            threading.Thread(target=compute, name="wheel-reference", daemon=True).start()

    def _apply_wheel_reference(self) -> None:
        with self._wheel_lock:
            slot, self._wheel_slot = self._wheel_slot, None
        if slot is None:
            return
        op_id, result, speed = slot
        if op_id != self.op_id or self.chain is None:
            return  # the phase ended before the reference was ready
        if isinstance(result, Exception):
            self.event("warning", f"wheel learning not started: model reference failed "
                       f"({type(result).__name__}: {result})")
            return
        rip, cr, waited = result
        fired = self.op is not None and self.op.mode == "fired"
        self.chain.set_reference_ripple(rip)
        if fired:
            # a partial estimate of an earlier phase (its own reference ripple) starts over
            if not self.chain.wheel_estimate().applied:
                self.chain.reset_wheel_estimate()
            # the estimate is applied only once learned, without the engine's low even orders
            self.chain.defer_correction(True)
            self._fired_learning = op_id
        self.chain.set_learning(True)
        self.wheel_phases += 1
        # the diagnosis models the learning contamination of a motored reference only
        self._wheel_reference_cr = None if fired else float(cr)
        self.event("info", f"wheel learning on (operating point {op_id}{', while firing' if fired else ''}): "
                   f"model ripple at {speed:.0f} rpm, compression ratio {cr:.3f}"
                   + ("" if waited else " (cranking fits still pending)"))

    def _stop_wheel_learning(self) -> None:
        ch = self.chain
        if ch.options.pitch_learning != "gated" or not ch.learning:
            return
        ch.set_learning(False)
        ch.set_reference_ripple(None)
        if self._fired_learning is not None:
            from .analysis import FIRED_UNLEARNED_ORDERS, filter_engine_orders

            self._fired_learning = None
            ch.defer_correction(False)
            est = ch.wheel_estimate()
            if est.revolutions >= 1:
                ch.load_wheel_estimate(filter_engine_orders(self.cfg, est, FIRED_UNLEARNED_ORDERS))
                self.event("info", f"wheel learned while firing ({est.revolutions} revolutions): revolution orders "
                           f"{list(FIRED_UNLEARNED_ORDERS)} left out (not separable from the engine's ripple)")
        st = ch.stats
        self.event("info", f"wheel learning off: {st.revolutions_learned} revolutions learned; the estimate is "
                   f"{'applied' if st.revolutions_learned >= ch.options.min_learn_revolutions else 'not applied yet'}")

    def _skip(self, item: WorkItem, why: str, counter: str) -> None:
        with self._lock:
            self.counts[counter] += len(item.block_indices)  # chain blocks, not queue items
        res = base_result(item, status="skipped", warnings=[why])
        self._publish(res, item)
        for idx in item.block_indices[1:]:
            self._publish(base_result(item, status="skipped", warnings=[why]), item, index=idx)

    def _flush_chain(self) -> int:
        blocks = self.chain.finish()
        for blk in blocks:
            self._on_block(blk)
        if self.tracer is not None:
            self.tracer.flush()
        return len(blocks)

    # ---- periodic diagnosis (collected in the acquisition thread, run in its own thread)
    def _diag_reset(self, all_phases: bool = False) -> None:
        self._diag_fired.clear()
        self._diag_op_id = None
        self._diag_new = 0
        if all_phases:
            self._diag_phases.clear()

    def _diag_collect(self, blk: AveragedCycle, item: WorkItem) -> None:
        """Keep a steady block for the diagnosis; start one when enough new fired blocks came."""
        n_max = self.options.diagnose_max_blocks
        if item.mode in ("cranking", "motored"):
            ph = self._diag_phases.get(item.mode)
            if ph is None or ph[0] != item.op_id:  # a new phase of that mode replaces the old one
                ph = (item.op_id, item.op, collections.deque(maxlen=n_max))
                self._diag_phases[item.mode] = ph
            ph[2].append(blk)
            return
        if item.mode != "fired":
            return
        if self._diag_fired:
            # one steady operating point: a new op_id or a mean-speed jump (live, without
            # operating points from the source) starts the collection afresh
            ref = statistics.fmean(float(b.mean_speed_rpm) for b, _ in self._diag_fired)
            if self._diag_op_id != item.op_id or \
                    abs(float(blk.mean_speed_rpm) / ref - 1.0) > self.options.identify.speed_jump_rel:
                self._diag_reset()
        self._diag_op_id = item.op_id
        self._diag_fired.append((blk, item))
        self._diag_new += 1
        if self._diag_new < self.options.diagnose_every_blocks or len(self._diag_fired) < 2:
            return
        self._diag_new = 0
        with self._lock:
            self.counts["diagnoses_due"] += 1
        self._diag_submit(item)

    def _diag_submit(self, due: WorkItem) -> None:
        from .diagnose.online import DiagnosisSnapshot

        if self.diagnosis.busy:
            with self._lock:
                self.counts["diagnoses_skipped_busy"] += 1
            return
        fired = list(self._diag_fired)
        phases = {m: (op, list(blocks)) for m, (_, op, blocks) in self._diag_phases.items()}
        snap = DiagnosisSnapshot(index=self._diag_index, cfg=self.cfg, op_id=due.op_id, fired_op=due.op,
                                 fired=[b for b, _ in fired], block_indices=[int(b.block_index) for b, _ in fired],
                                 t_start_ns=int(fired[0][1].t_start_ns), t_end_ns=int(fired[-1][1].t_end_ns),
                                 cranking=phases.get("cranking", (None, []))[1],
                                 cranking_op=phases.get("cranking", (None, []))[0],
                                 motored=phases.get("motored", (None, []))[1],
                                 motored_op=phases.get("motored", (None, []))[0], t_due=due.t_ready,
                                 # the contamination model needs the wheel learned in this one phase
                                 wheel_reference_cr=self._wheel_reference_cr if self.wheel_phases == 1 else None,
                                 wheel_estimate=self._applied_wheel_estimate())
        if self.diagnosis.submit(snap):
            self._diag_index += 1
            with self._lock:
                self.counts["diagnoses_started"] += 1
        else:  # pragma: no cover - only the acquisition thread submits
            with self._lock:
                self.counts["diagnoses_skipped_busy"] += 1

    def _applied_wheel_estimate(self):
        """A copy of the chain's wheel estimate when one is applied (learned online or loaded)."""
        if self.chain is None:
            return None
        est = self.chain.wheel_estimate()
        return est if est.applied else None

    def _deliver_diagnosis(self, res: DiagnosisResult) -> None:
        """Diagnosis thread: count, log to the sinks (errors counted), call the hook."""
        with self._diag_lock:
            if self._diag_closed:
                with self._lock:
                    self.counts["diagnoses_late"] += 1  # the session ended without waiting for it
                return
            with self._lock:
                self.counts[f"diagnoses_{res.status}"] += 1
                self.last_diagnosis = res
                self.diagnosis_time.add(res.wall_time_s)
            if res.status == "failed":
                self.event("diagnosis_failure", f"diagnosis {res.diagnosis_index} (blocks "
                           f"{res.block_indices[0]}..{res.block_indices[-1]}): {res.error}", res.t_ns)
            if self.sink is not None and hasattr(self.sink, "log_diagnosis"):
                self._sink_call("log_diagnosis", res)
            if self.hooks.on_diagnosis is not None:
                try:
                    self.hooks.on_diagnosis(res)
                except Exception as exc:  # noqa: BLE001 - a hook must not end the diagnosis thread silently
                    self._log(f"monitor node: on_diagnosis hook failed ({type(exc).__name__}: {exc})")

    def _diag_close(self, wait_s: float | None) -> None:
        if not self.diagnosis.wait(wait_s):
            with self._lock:
                self.counts["diagnoses_abandoned"] += 1
            self.event("warning", "the session ended while a diagnosis was running; its result is dropped")
        with self._diag_lock:
            self._diag_closed = True

    def _diagnosis_summary(self) -> dict:
        c = self.counts
        last = self.last_diagnosis
        out = {"every_blocks": self.options.diagnose_every_blocks or 0, "max_blocks": self.options.diagnose_max_blocks,
               "due": c["diagnoses_due"], "started": c["diagnoses_started"], "ok": c["diagnoses_ok"],
               "failed": c["diagnoses_failed"], "skipped_busy": c["diagnoses_skipped_busy"],
               "abandoned": c["diagnoses_abandoned"], "late": c["diagnoses_late"],
               "wall_time": self.diagnosis_time.to_json(), "priority_lowered": self.diagnosis.priority_lowered,
               "last": None}
        if last is not None:
            out["last"] = {"diagnosis_index": last.diagnosis_index, "status": last.status, "verdict": last.verdict,
                           "t_ns": last.t_ns, "op_id": last.op_id, "blocks_used": last.blocks_used,
                           "wall_time_s": last.wall_time_s, "error": last.error}
        return out

    # ---- results (worker thread, or acquisition thread for skips)
    def _publish(self, res: BlockResult, item: WorkItem, index: int | None = None) -> None:
        if index is not None:
            res.block_index = int(index)
        self._order.put(res)

    def _emit(self, res: BlockResult) -> None:
        """A result in block order (:class:`BlockOrder`): counted, to the sinks, to the hook."""
        with self._lock:
            self.summary_table.add(res)
            self.counts[f"results_{res.status}"] += 1
            if self._keep_index:
                if res.block_index in self.results_by_index:
                    self.counts["duplicate_results"] += 1
                self.results_by_index[res.block_index] = res.status
                if len(self.results_by_index) > 1_000_000:  # a week at 3000 rpm: stop keeping the map
                    self._keep_index = False
                    self.results_by_index.clear()
        self._sink_call("log_block", res)
        if self.hooks.on_result is not None:
            self.hooks.on_result(res)

    def _deliver(self, item: WorkItem, res: BlockResult, failure: str | None) -> None:
        if self._closed or any(item is a for a in self._abandoned):
            self.counts["late_results"] += 1  # the session ended without waiting for this block
            return
        res.latency_s = time.perf_counter() - item.t_ready
        extra = item.block_indices[1:]
        if extra:
            res.warnings = list(res.warnings) + [f"holds {len(item.block_indices)} blocks "
                                                 f"({item.block_indices[0]}..{item.block_indices[-1]}) merged: "
                                                 "identification had fallen behind"]
        with self._lock:
            self.latency.add(res.latency_s)
            if res.status == "ok":
                self.fit_time.add(res.fit_wall_time_s)
        if failure is not None:
            self.event("worker_failure", f"block {item.block_index}: {failure}", item.t_end_ns)
        self._publish(res, item)
        for idx in extra:
            m = base_result(item, status="merged",
                            warnings=[f"merged into the result of block {item.block_index}"])
            m.omega_meas_rad_s = res.omega_meas_rad_s
            self._publish(m, item, index=idx)

    # ---- end
    def close(self, drain: bool = True, summary_extra: dict | None = None, abort_wait_s: float = 2.0) -> dict:
        """Flush the chain, let the worker finish the queue (``drain``; else what is queued is
        skipped and the block in flight gets ``abort_wait_s``), wait for a running diagnosis (as
        long, else it is dropped and counted), close the sinks; returns the summary."""
        if self._closed:
            return self.last_summary or {}
        if not self._opened:
            self.open()
        if self.chain is not None and drain:
            self._flush_chain()
        elif self.tracer is not None:
            self.tracer.flush()
        if drain:
            ok = self.queue.wait_empty(self.options.drain_timeout_s, poll=self.worker.check)
            if not ok:
                self.event("warning", "the worker did not finish the queue in time; the rest is skipped")
        for item in self.queue.drain():
            self._skip(item, "session ended before this block was identified", "skipped_shutdown")
        self.queue.close()
        # wait for the block in flight; a worker that died meanwhile has it reported failed
        wait = self.options.drain_timeout_s if drain else abort_wait_s
        t_end = None if wait is None else time.monotonic() + wait
        while True:
            ended = self.worker.join(0.05)
            self.worker.check(restart=False)
            if ended:
                break
            if t_end is not None and time.monotonic() >= t_end:
                item = self.worker.in_flight
                if item is not None:
                    self._abandoned.append(item)
                    self._skip(item, "session ended while this block was being identified", "skipped_shutdown")
                break
        self._order.flush()
        self._diag_close(self.options.drain_timeout_s if drain else abort_wait_s)
        self._closed = True
        summary = self.summary()
        if summary_extra:
            summary.update(summary_extra)
        self.last_summary = summary
        if self.sink is not None:
            self._sink_call("close", summary)
        return summary

    def summary(self) -> dict:
        """Counters of the session (JSON-able)."""
        c = self.counts
        wall = time.perf_counter() - self._t_wall0 if self._t_wall0 is not None else 0.0
        span = (self._bench_last - self._bench_first) / 1e9 if self._bench_first is not None else 0.0
        chain = {}
        if self.chain is not None:
            st = self.chain.stats
            chain = {k: getattr(st, k) for k in ("edges_in", "lost_edges", "duplicates", "sync_acquisitions",
                                                  "sync_losses", "cycles", "bad_cycles", "blocks",
                                                  "discarded_cycles")}
        ident = self.worker.identifier
        mc = self.memory.counts

        def fits(key: str):
            return mc.get(key, 0) if mc else getattr(ident, key, None)

        results = {s: c[f"results_{s}"] for s in ("ok", "failed", "merged", "skipped")}
        accounted = sum(results.values())
        return {
            "engine": self.cfg.engine.name if self.cfg else None,
            "blocks": c["blocks"], "results": results, "blocks_accounted": accounted,
            "blocks_unaccounted": c["blocks"] - accounted,
            "duplicate_results": c["duplicate_results"], "results_out_of_order": self._order.out_of_order,
            "merge_operations": self.queue.merges, "skipped_overflow": c["skipped_overflow"],
            "cycles_dropped_at_changes": c["cycles_dropped_at_changes"], "skipped_unsteady": c["skipped_unsteady"],
            "skipped_shutdown": c["skipped_shutdown"],
            "queue_capacity": self.queue.capacity, "queue_peak": self.queue.peak, "queue_waits": self.queue.waits,
            "overflow_policy": self.queue.policy,
            "worker_failures": self.worker.failures, "worker_restarts": self.worker.restarts,
            "worker_deaths": self.worker.deaths, "worker_busy_s": self.worker.busy_s,
            "full_fits": fits("full_fits"), "reuse_steps": fits("reuse_steps"), "cranking_fits": fits("cranking_fits"),
            "compression_ratio": self.memory.compression_ratio,
            "latency": self.latency.to_json(), "fit_time": self.fit_time.to_json(),
            "operating_points": c["operating_points"], "edges": c["edges"], "edge_batches": c["edge_batches"],
            "pressure_cycles": c["pressure_cycles"],
            "problems": {s: c[f"problems_{s}"] for s in ("info", "warning", "error")},
            "wheel": self._wheel_summary(),
            "speed_trace_samples": self.tracer.samples if self.tracer is not None else 0,
            "sink_errors": self.sink_errors, "chain": chain, "diagnosis": self._diagnosis_summary(),
            "wall_s": wall, "bench_span_s": span, "realtime_factor": span / wall if wall > 0 else None,
        }

    def _wheel_summary(self) -> dict:
        if self.chain is None:
            return {"learned": False}
        n = int(self.chain.stats.revolutions_learned)
        out = {"learned": n >= self.chain.options.min_learn_revolutions, "revolutions": n,
               "phases": self.wheel_phases, "applied": bool(self.chain.wheel_estimate().applied)}
        if n:
            est = self.chain.wheel_estimate()
            out.update(runout_rel=float(est.runout_rel), runout_phase_deg=float(est.runout_phase_deg),
                       tooth_error_rms_deg=float(np.sqrt(np.mean(np.square(est.tooth_error_deg)))))
        return out

    def table(self) -> list[dict]:
        """Per-cylinder summary table (as :func:`monitor.sinks.summary.summarize_rows`)."""
        return self.summary_table.table()


def format_table(table: list[dict]) -> str:
    from .sinks.summary import format_summary

    return format_summary(table)


__all__ = ["Node", "NodeOptions", "NodeHooks", "NodeError", "BlockQueue", "BenchClock", "RawSpeedTrace",
           "RunningSummary", "format_table", "OVERFLOW_POLICIES"]
