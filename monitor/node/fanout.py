"""Results and events to the sinks: a sink error is counted and reported once, never
allowed to stop the node; block results leave in block order (:class:`~.queue.BlockOrder`);
their latency statistics."""
from __future__ import annotations

import collections
import logging
import statistics
import time

from ..results import BlockResult
from ..sinks.summary import SummaryTable
from ..worker import WorkItem, base_result
from .queue import BlockOrder

log = logging.getLogger("monitor.node")


class Latency:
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


class SinkFanout:
    """:class:`~monitor.node.Node` part: sink calls, events, block results."""

    def _init_fanout(self) -> None:
        self.summary_table = SummaryTable()
        self.latency = Latency()
        self.fit_time = Latency()
        self.sink_errors = 0
        self._sink_error_reported = False
        self.results_by_index: dict[int, str] = {}  # chain block index -> status (bounded by the session length)
        self._keep_index = True
        self._order = BlockOrder(self.options.reorder_blocks, self.options.overflow == "wait", self._emit)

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
                log.warning("monitor node: sink %s() failed (%s: %s); further sink errors are only counted",
                            method, type(exc).__name__, exc)

    def event(self, kind: str, text: str, t_ns: int | None = None) -> None:
        with self._lock:
            self.counts[f"events_{kind}"] += 1
        self._sink_call("log_event", kind, text, int(t_ns if t_ns is not None else (self._bench_last or 0)))

    def _skip(self, item: WorkItem, why: str, counter: str) -> None:
        with self._lock:
            self.counts[counter] += len(item.block_indices)  # chain blocks, not queue items
        for idx in item.block_indices:
            res = base_result(item, status="skipped", warnings=[why])
            res.block_index = int(idx)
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
        self._order.put(res)
        for idx in extra:
            m = base_result(item, status="merged", warnings=[f"merged into the result of block {item.block_index}"])
            m.omega_meas_rad_s, m.block_index = res.omega_meas_rad_s, int(idx)
            self._order.put(m)
