"""The node's periodic diagnosis: the batch diagnosis (:mod:`monitor.diagnose.diagnoser`) on the
latest blocks of a steady fired operating point, in a thread of its own.

The node (:class:`monitor.node.Node`) collects the averaged blocks the signal chain hands
it (references only, no copies: at most ``diagnose_max_blocks`` fired blocks of the current
operating point and as many of the session's latest cranking and motored phases). When
``diagnose_every_blocks`` new steady fired blocks have arrived it takes a
:class:`DiagnosisSnapshot` and gives it to :class:`DiagnosisRunner`, which runs
:func:`diagnose_blocks` in a new daemon thread with a raised nice value (Linux: the
scheduler gives the acquisition and the identification worker the CPU first; elsewhere the
thread simply runs at normal priority). At most one diagnosis runs at a time; one that is
due while another runs is refused and counted by the node. Any exception becomes a
:class:`~monitor.results.DiagnosisResult` with ``status="failed"``.

The fired blocks are split into halves A/B (even/odd blocks) by
:func:`~monitor.diagnose.diagnoser.diagnose_segments`, exactly as for a recording; the cranking
phase gives the compression ratio test; the wheel mode is ``"chain"`` (the node's blocks
come wheel-corrected once it has learned the wheel in a motored phase; ``wheel_learned`` is
False when any fired block was not corrected, so wheel causes are ranked first then). A
learned wheel worse than a good wheel is a finding of its own, as in ``monitor diagnose``.
"""
from __future__ import annotations

import os
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..engine.config import EngineConfig
from ..results import FINDING_KEYS, DiagnosisResult
from ..signal.types import OperatingPoint

#: Nice increment of the diagnosis thread (Linux, per thread; best effort).
DIAGNOSIS_NICE = 10


@dataclass
class DiagnosisSnapshot:
    """What one diagnosis works on (lists owned by the snapshot; the blocks are not mutated
    by the chain after they are emitted). Times are bench time (ns); ``t_due`` is
    ``time.perf_counter()`` when the block that made it due left the chain."""

    index: int
    cfg: EngineConfig
    op_id: int
    fired_op: OperatingPoint | None
    fired: list
    block_indices: list[int]
    t_start_ns: int
    t_end_ns: int
    cranking: list = field(default_factory=list)
    cranking_op: OperatingPoint | None = None
    motored: list = field(default_factory=list)
    motored_op: OperatingPoint | None = None
    t_due: float = 0.0
    wheel_reference_cr: float | None = None  # CR of the model ripple the node learned the wheel against
    wheel_estimate: object | None = None  # the applied WheelEstimate (a copy), for the learned-wheel finding

    @property
    def wheel_learned(self) -> bool:
        return not any("wheel_uncorrected" in getattr(b, "flags", ()) for b in self.fired)


def diagnose_blocks(s: DiagnosisSnapshot) -> dict:
    """``diagnose_segments`` on the snapshot's blocks (the documented diagnosis dict), with
    the learned wheel as a finding of its own when the node applied one (as ``monitor
    diagnose`` does for a recording; the uncorrected fired trace is reconstructed from the
    corrected blocks, :func:`uncorrected_blocks`)."""
    from ..segment import Segment
    from .diagnoser import diagnose_segments
    from .run import learned_wheel_finding

    fired = Segment(s.fired_op or OperatingPoint(mode="fired"), blocks=list(s.fired))
    crank = Segment(s.cranking_op or OperatingPoint(mode="cranking"), blocks=list(s.cranking)) if s.cranking else None
    mot = Segment(s.motored_op or OperatingPoint(mode="motored"), blocks=list(s.motored)) \
        if len(s.motored) >= 2 else None
    res = diagnose_segments(s.cfg, fired, crank, mot, wheel_mode="chain", wheel_learned=s.wheel_learned,
                            wheel_reference_cr=s.wheel_reference_cr)
    if s.wheel_estimate is not None and s.wheel_learned:
        raw = Segment(fired.op, blocks=uncorrected_blocks(s.cfg, s.fired, s.wheel_estimate))
        learned_wheel_finding(s.cfg, res, s.wheel_estimate, raw)
    return res


def uncorrected_blocks(cfg: EngineConfig, blocks: list, est) -> list:
    """The wheel-corrected averaged blocks as the chain would have reported them without
    the correction ``est``: each block's raw mean plus what the tooth errors do to the
    chain's reconstruction of it (edge times at the true tooth angles, reconstructed at
    the nominal ones, ``MeasurementOperator``), its cycle traces scaled by the same relative
    change, smoothed by the block's rule."""
    from dataclasses import replace

    from ..identify.measurement import MeasurementOperator
    from ..signal.smoothing import periodic_smoothing_spline

    op = MeasurementOperator(cfg, 0.0)
    err = np.asarray(est.tooth_error_deg, dtype=float)
    out = []
    for b in blocks:
        corr = np.asarray(b.omega_raw_rad_s, dtype=float)
        raw = corr + op(corr, err) - op(corr)
        cycles = np.asarray(b.cycle_omega_rad_s, dtype=float) * (raw / corr)[None, :]
        # the chain's smoothing rule on the uncorrected block (the wheel pattern is signal to
        # it, the same in every cycle: a fixed lambda of the corrected block would smooth it away)
        rule = getattr(b, "smoothing_rule", "fixed")
        sm = periodic_smoothing_spline(raw, 1.0, rule if rule in ("risk", "gcv") else float(b.smoothing_lambda),
                                       cycles=cycles)
        out.append(replace(b, omega_raw_rad_s=raw, omega_rad_s=sm.values, smoothing_lambda=sm.lam,
                           cycle_omega_rad_s=cycles))
    return out


def _base(s: DiagnosisSnapshot) -> dict:
    w = [int(b.cycles_used) for b in s.fired]
    speed = sum(w) / sum(c / float(b.mean_speed_rpm) for c, b in zip(w, s.fired)) if s.fired else float("nan")
    return {"diagnosis_index": s.index, "t_start_ns": int(s.t_start_ns), "t_ns": int(s.t_end_ns),
            "op_id": int(s.op_id), "operating_point": None if s.fired_op is None else s.fired_op.to_json(),
            "mean_speed_rpm": float(speed), "block_indices": list(s.block_indices), "cycles_used": sum(w),
            "cranking_blocks": len(s.cranking), "motored_blocks": len(s.motored) if len(s.motored) >= 2 else 0,
            "wheel_learned": s.wheel_learned}


def result_from(s: DiagnosisSnapshot, res: dict, wall_time_s: float) -> DiagnosisResult:
    findings = [{k: f.get(k) for k in FINDING_KEYS} for f in res.get("findings", [])]
    return DiagnosisResult(**_base(s), status="ok", verdict=str(res["verdict"]), findings=findings,
                           noise_rad_s=float(res.get("noise_rad_s", float("nan"))),
                           residual_rms_base_rad_s=float(res.get("residual_rms_base_rad_s", float("nan"))),
                           model_evaluations=int(res.get("model_evaluations", 0)), wall_time_s=wall_time_s)


def failed_from(s: DiagnosisSnapshot, exc: BaseException, wall_time_s: float) -> DiagnosisResult:
    tb = traceback.extract_tb(exc.__traceback__)
    loc = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno} in {tb[-1].name})" if tb else ""
    return DiagnosisResult(**_base(s), status="failed", error=f"diagnosis failed: {type(exc).__name__}: {exc}{loc}",
                           wall_time_s=wall_time_s)


def lower_thread_priority(increment: int = DIAGNOSIS_NICE) -> bool:
    """Raise the nice value of the calling thread only (Linux: a thread is a task with its
    own nice value). Returns whether it worked."""
    if increment <= 0 or not hasattr(os, "setpriority"):
        return False
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + int(increment)))
        return True
    except (OSError, AttributeError, ValueError):
        return False


class DiagnosisRunner:
    """Runs one diagnosis at a time, each in a fresh daemon thread at lower priority.

    ``deliver(result)`` is called in that thread with every :class:`DiagnosisResult` (ok or
    failed; it must not raise, what it raises is swallowed). ``run`` is the diagnosis
    function (default :func:`diagnose_blocks`, looked up at call time).
    """

    def __init__(self, deliver: Callable[[DiagnosisResult], object], *, nice: int = DIAGNOSIS_NICE,
                 run: Callable[[DiagnosisSnapshot], dict] | None = None, name: str = "diagnosis"):
        self._deliver = deliver
        self._run_fn = run
        self.nice = int(nice)
        self.name = name
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.started = 0
        self.priority_lowered = False

    @property
    def busy(self) -> bool:
        t = self._thread
        return t is not None and t.is_alive()

    def submit(self, snapshot: DiagnosisSnapshot) -> bool:
        """Start a diagnosis; False (nothing started) while the previous one still runs."""
        with self._lock:
            if self.busy:
                return False
            self._thread = threading.Thread(target=self._run, args=(snapshot,), name=f"{self.name}-{snapshot.index}",
                                            daemon=True)
            self.started += 1
            self._thread.start()
            return True

    def _run(self, s: DiagnosisSnapshot) -> None:
        self.priority_lowered = lower_thread_priority(self.nice) or self.priority_lowered
        t0 = time.perf_counter()
        try:
            fn = self._run_fn or diagnose_blocks
            out = result_from(s, fn(s), time.perf_counter() - t0)
        except BaseException as exc:  # noqa: BLE001 - any failure is a failed record; the node goes on
            out = failed_from(s, exc, time.perf_counter() - t0)
        out.latency_s = time.perf_counter() - s.t_due if s.t_due else 0.0
        try:
            self._deliver(out)
        except BaseException:  # noqa: BLE001 - the deliverer counts its own errors
            pass

    def wait(self, timeout_s: float | None) -> bool:
        """Wait for the running diagnosis (if any); True when none is running afterwards."""
        t = self._thread
        if t is None:
            return True
        t.join(timeout_s)
        return not t.is_alive()


__all__ = ["DiagnosisSnapshot", "DiagnosisRunner", "diagnose_blocks", "uncorrected_blocks", "result_from", "failed_from",
           "lower_thread_priority", "DIAGNOSIS_NICE"]
