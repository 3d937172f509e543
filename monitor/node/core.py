"""The node's driver: events in, the signal chain, lifecycle and summary."""
from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Iterable

from ..acquisition.events import Problem
from ..engine.config import EngineConfig, default_engine
from ..segment import _CHAIN_DAMAGE
from ..signal.chain import SignalChain
from ..signal.types import EdgeBatch, OperatingPoint, PressureCycle
from ..worker import Identifier, SessionMemory, Worker, WorkItem
from .diagnosis import DiagnosisScheduler
from .edges import BenchClock, RawSpeedTrace
from .fanout import SinkFanout
from .oppoint import OperatingPoints
from .options import NodeError, NodeHooks, NodeOptions
from .queue import BlockQueue
from .wheel import WheelLearning


class Node(OperatingPoints, WheelLearning, DiagnosisScheduler, SinkFanout):
    """One monitoring session. Feed events with :meth:`process` (or :meth:`run`), then :meth:`close`.

    ``cfg``: the engine until the source delivers an ``EngineConfig`` (replays do, first);
    None = the project's default engine. ``sink``: a :class:`~monitor.sinks.base.Sink`
    (use ``MultiSink`` for several); None = no output besides :meth:`summary`.
    ``identifier_factory(options, memory, on_model_eval)``: replaces :class:`Identifier`
    (tests: slow or failing workers).
    """

    def __init__(self, cfg: EngineConfig | None = None, sink=None, options: NodeOptions | None = None, *,
                 hooks: NodeHooks | None = None, identifier_factory: Callable[..., Identifier] | None = None):
        self.options = options or NodeOptions()
        if not isinstance(self.options, NodeOptions):
            raise NodeError(f"options must be NodeOptions, got {type(self.options).__name__}")
        if cfg is not None and not isinstance(cfg, EngineConfig):
            raise NodeError(f"cfg must be an EngineConfig or None, got {type(cfg).__name__}")
        self.hooks = hooks or NodeHooks()
        self.sink = sink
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
        self._init_wheel()
        self._chain_damage_seen: dict[str, int] = {}  # the chain's damage counters at the last batch
        self._lock = threading.Lock()
        self.counts = collections.Counter()
        self._after_loss: str | None = None  # lost data that may have held an operating point (reason)
        self._init_fanout()
        self.queue = BlockQueue(self.options.queue_blocks, self.options.overflow, self.options.max_merge_blocks,
                                self.options.identify.speed_jump_rel)
        self.worker = Worker(self.queue.get, self._deliver, self._make_identifier,
                             before_identify=self.hooks.before_identify)
        self._opened = False
        self._closed = False
        self._abandoned: list[WorkItem] = []
        self._t_wall0: float | None = None
        self._bench_first: int | None = None
        self._bench_last: int | None = None
        self.last_summary: dict | None = None
        self._init_diagnosis()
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

    def _flush_chain(self) -> int:
        blocks = self.chain.finish()
        for blk in blocks:
            self._on_block(blk)
        if self.tracer is not None:
            self.tracer.flush()
        return len(blocks)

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

    def table(self) -> list[dict]:
        """Per-cylinder summary table (as :func:`monitor.sinks.summary.summarize_rows`)."""
        return self.summary_table.table()

