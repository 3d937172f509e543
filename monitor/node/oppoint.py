"""Operating points and block gating: which operating point and mode a block belongs to,
and whether it goes to the worker or is skipped.

Operating points: every ``/bench/operating_point`` that differs from the one in force
gets a new ``op_id``; the first block completed after it is skipped as a transition when
cycles of the old point were already waiting in the chain. Without operating points (live
CAN) the mode is ``default_mode``, or ``cranking`` below ``cranking_max_rpm``, and a change
of that detected mode starts a new ``op_id`` (mean-speed jumps within a mode re-seed the
fit in the worker, see :mod:`monitor.worker`). Block times
in the results are bench time (the sources' ``log_time``), mapped from the edge timer.
"""
from __future__ import annotations

import time

import numpy as np

from ..acquisition.events import Problem, loses_operating_points
from ..segment import (MIN_BLOCK_CYCLES, STEADY_SPEED_SPREAD, _min_cycles, identification_block, is_steady,
                       operating_point_after_loss)
from ..signal.chain import AveragedCycle
from ..signal.types import OperatingPoint
from ..worker import WorkItem


class OperatingPoints:
    """:class:`~monitor.node.Node` part: operating points, the blocks of the chain."""

    def _set_op(self, op: OperatingPoint) -> None:
        if self.op is not None and op.to_json() == self.op.to_json() and op.extra == self.op.extra:
            self.counts["operating_points_repeated"] += 1
            return
        self.counts["operating_points"] += 1
        if self.chain is not None:
            pending = self.chain.pending_cycles
            if pending and not self._close_block_in_progress(op.log_time_ns):
                self.counts["cycles_dropped_at_changes"] += pending
        self.op = op
        self.op_id += 1
        if self.chain is not None:
            self.chain.set_operating_point(op)
            self._stop_wheel_learning()
        desc = ", ".join(f"{k} {v}" for k, v in op.to_json().items())
        self.event("operating_point", f"operating point {self.op_id}: {desc}", op.log_time_ns)
        self._wheel_new_op(op)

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
        if not loses_operating_points(problem) or self.chain is None or self.op is None:
            return
        self._close_block_in_progress(problem.log_time_ns)
        self._after_loss = f"{problem.kind}: {problem.message}"

    def _close_block_in_progress(self, log_time_ns: int | None) -> int:
        """The block in progress belongs to the phase it was measured in: closed with what it
        has (a short block from MIN_BLOCK_CYCLES cycles, a cranking one from one complete
        cycle, as ``monitor identify`` does), so no block straddles a change or a loss.
        Returns the number of blocks closed."""
        least = _min_cycles(self.op, MIN_BLOCK_CYCLES) if self.op is not None else MIN_BLOCK_CYCLES
        blocks = self.chain.flush(least, int(log_time_ns or 0))
        for blk in blocks:
            self._on_block(blk)
        return len(blocks)

    def _infer_after_loss(self, blk: AveragedCycle) -> None:
        """The operating point of the first block after lost data, from the block itself: the
        same mode at about the same speed keeps the operating point before the loss; another
        becomes a new one with the inferred mode and the measured speed only (flagged)."""
        from ..signal.oplabel import infer_mode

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
        self._wheel_block(blk)
        fit_blk = blk
        if mode == "fired":
            # identification sees the burning cycles only (the diagnosis gets the block as it came)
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
                        flags=tuple(fit_blk.flags), skipped_cycles=int(blk.skipped_cycles), t_ready=now,
                        unlearned_wheel_orders=self.unlearned_wheel_orders if mode == "fired" else ())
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
        spread = self.options.max_speed_spread_rel
        return is_steady(blk, STEADY_SPEED_SPREAD if spread is None else spread)
