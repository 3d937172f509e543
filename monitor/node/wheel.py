"""Online wheel learning: tooth-pitch and run-out errors learned in a motored (or, without
one, the first steady fired) phase against the model's ripple, frozen when it ends."""
from __future__ import annotations

import threading
import time

import numpy as np

from ..segment import FIRED_UNLEARNED_ORDERS, filter_engine_orders
from ..signal.chain import AveragedCycle
from ..signal.types import OperatingPoint


class WheelLearning:
    """:class:`~monitor.node.Node` part: the wheel-learning state machine."""

    def _init_wheel(self) -> None:
        self._wheel_slot: tuple | None = None   # (op_id, ripple or exception) from the reference thread
        self._wheel_wanted: int | None = None   # op_id waiting for a reference (speed from its first block)
        self._wheel_lock = threading.Lock()
        self.wheel_phases = 0
        self._wheel_reference_cr: float | None = None  # CR of the model ripple the wheel was learned against
        self._fired_learning: int | None = None  # op_id of a fired phase the wheel is being learned in
        #: revolution orders the applied estimate left out (learned while firing): the fits
        #: carry their possible error in the standard errors, as ``monitor identify`` does
        self.unlearned_wheel_orders: tuple[int, ...] = ()

    def _wheel_new_op(self, op: OperatingPoint) -> None:
        """A new operating point: is the wheel to be learned in it?"""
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

    def _wheel_block(self, blk: AveragedCycle) -> None:
        """A block of the chain: learning starts at the first steady one, a fired phase's ends."""
        if self._wheel_wanted == self.op_id and self._steady(blk):
            self._wheel_wanted = None
            self._start_wheel_reference(self.op_id, self.op, float(blk.mean_speed_rpm))
        if self._fired_learning is not None and \
                self.chain.stats.revolutions_learned >= self.options.fired_learn_revolutions:
            self._stop_wheel_learning()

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
        from ..worker import fired_reference_ripple, wheel_reference_ripple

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
        if not fired:
            self.unlearned_wheel_orders = ()  # a motored phase learns every order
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
            self._fired_learning = None
            ch.defer_correction(False)
            est = ch.wheel_estimate()
            if est.revolutions >= 1:
                ch.load_wheel_estimate(filter_engine_orders(self.cfg, est, FIRED_UNLEARNED_ORDERS))
                self.unlearned_wheel_orders = FIRED_UNLEARNED_ORDERS
                self.event("info", f"wheel learned while firing ({est.revolutions} revolutions): revolution orders "
                           f"{list(FIRED_UNLEARNED_ORDERS)} left out (not separable from the engine's ripple)")
        st = ch.stats
        self.event("info", f"wheel learning off: {st.revolutions_learned} revolutions learned; the estimate is "
                   f"{'applied' if st.revolutions_learned >= ch.options.min_learn_revolutions else 'not applied yet'}")

    def _applied_wheel_estimate(self):
        """A copy of the chain's wheel estimate when one is applied (learned online or loaded)."""
        if self.chain is None:
            return None
        est = self.chain.wheel_estimate()
        return est if est.applied else None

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
