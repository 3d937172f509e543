"""The periodic diagnosis scheduler.

Periodic diagnosis (``NodeOptions.diagnose_every_blocks``, :mod:`monitor.diagnose.online`):
the acquisition thread keeps references to the latest ``diagnose_max_blocks`` steady fired
blocks of the current operating point (a new ``op_id`` or a mean-speed jump starts afresh)
and to those of the session's latest cranking and motored phases. Every
``diagnose_every_blocks`` new fired blocks it hands a snapshot to a diagnosis thread of its
own (raised nice value), which runs :func:`monitor.diagnose.diagnoser.diagnose_segments` on
it and delivers a :class:`~monitor.results.DiagnosisResult` to the sinks
(``log_diagnosis``). The worker never waits for it; a diagnosis due while the previous one
runs is skipped (``diagnosis.skipped_busy`` in the summary), except with
``overflow="wait"``: there the acquisition waits for it (and it runs at normal priority),
so a replay makes the same diagnoses whatever the machine's load. An exception gives a
``failed`` record and a ``diagnosis_failure`` event. :meth:`Node.close` waits for a
running diagnosis like for the worker (``drain_timeout_s``).
"""
from __future__ import annotations

import collections
import logging
import statistics
import threading

from ..results import DiagnosisResult
from ..signal.chain import AveragedCycle
from ..signal.types import OperatingPoint
from ..worker import WorkItem
from .fanout import Latency

log = logging.getLogger("monitor.node")


class DiagnosisScheduler:
    """:class:`~monitor.node.Node` part: blocks collected, diagnoses started and delivered."""

    def _init_diagnosis(self) -> None:
        from ..diagnose.online import DiagnosisRunner

        # with overflow="wait" the acquisition waits for it: a lowered priority would only slow the replay
        wait = {"nice": 0} if self.options.overflow == "wait" else {}
        self.diagnosis = DiagnosisRunner(self._deliver_diagnosis, **wait)
        self._diag_lock = threading.Lock()
        self._diag_closed = False
        self._diag_fired: collections.deque = collections.deque(maxlen=self.options.diagnose_max_blocks)
        self._diag_op_id: int | None = None
        self._diag_new = 0
        self._diag_phases: dict[str, tuple[int, OperatingPoint | None, collections.deque]] = {}
        self._diag_index = 0
        self.last_diagnosis: DiagnosisResult | None = None
        self.diagnosis_time = Latency()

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
        from ..diagnose.online import DiagnosisSnapshot

        if self.options.overflow == "wait":
            self.diagnosis.wait(None)  # a replay that waits for the worker runs every due diagnosis too
        if self.diagnosis.busy:
            with self._lock:
                self.counts["diagnoses_skipped_busy"] += 1
            return
        fired = list(self._diag_fired)
        (cranking_op, cranking), (motored_op, motored) = (
            (ph[1], list(ph[2])) if ph else (None, []) for ph in map(self._diag_phases.get, ("cranking", "motored")))
        snap = DiagnosisSnapshot(index=self._diag_index, cfg=self.cfg, op_id=due.op_id, fired_op=due.op,
                                 fired=[b for b, _ in fired], block_indices=[int(b.block_index) for b, _ in fired],
                                 t_start_ns=int(fired[0][1].t_start_ns), t_end_ns=int(fired[-1][1].t_end_ns),
                                 cranking=cranking, cranking_op=cranking_op, motored=motored, motored_op=motored_op,
                                 t_due=due.t_ready,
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
                    log.warning("monitor node: on_diagnosis hook failed (%s: %s)", type(exc).__name__, exc)

    def _diag_close(self, wait_s: float | None) -> None:
        if not self.diagnosis.wait(wait_s):
            with self._lock:
                self.counts["diagnoses_abandoned"] += 1
            self.event("warning", "the session ended while a diagnosis was running; its result is dropped")
        with self._diag_lock:
            self._diag_closed = True

    def _diagnosis_summary(self) -> dict:
        last = self.last_diagnosis
        return {"every_blocks": self.options.diagnose_every_blocks or 0, "max_blocks": self.options.diagnose_max_blocks,
                **{k: self.counts[f"diagnoses_{k}"] for k in ("due", "started", "ok", "failed", "skipped_busy",
                                                               "abandoned", "late")},
                "wall_time": self.diagnosis_time.to_json(), "priority_lowered": self.diagnosis.priority_lowered,
                "last": None if last is None else {k: getattr(last, k) for k in (
                    "diagnosis_index", "status", "verdict", "t_ns", "op_id", "blocks_used", "wall_time_s", "error")}}
