"""Settings and test hooks of the node."""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from ..errors import MonitorError
from ..results import BlockResult, DiagnosisResult
from ..signal.chain import AveragedCycle, SignalOptions
from ..signal.types import OperatingPoint
from ..worker import IdentifyOptions, WorkItem

OVERFLOW_POLICIES = ("merge", "wait")


class NodeError(MonitorError):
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
    ``segment.MIN_BLOCK_CYCLES`` are dropped and counted in ``cycles_dropped_at_changes``).
    ``max_speed_spread_rel``: skip blocks whose mean speed trends by more than this
    fraction (first vs last quarter of its cycles, :func:`monitor.segment.is_steady`: a
    speed ramp; the models assume a periodic steady state, a single misfire is no trend);
    None keeps them. ``learn_wheel``: learn tooth-pitch and run-out errors
    online in the phases of ``learn_wheel_modes`` (motored: the compression ratio of an
    earlier cranking phase is known by then), after removing the ripple the model predicts
    there (:func:`~monitor.worker.wheel_reference_ripple`); the estimate is frozen when the
    phase ends and corrects every later block. ``learn_wheel_fired``: without such a
    phase before it, the first steady fired phase learns the wheel against the nominal fired
    model's ripple (:func:`~monitor.worker.fired_reference_ripple`) for
    ``fired_learn_revolutions`` revolutions; the estimate is applied without the revolution
    orders ``segment.FIRED_UNLEARNED_ORDERS`` (as ``monitor identify`` does). ``speed_trace``: log the raw per-tooth speed to the sinks in batches of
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

        def number(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool)

        for name, least in (("cycles_per_block", 1), ("queue_blocks", 1), ("max_merge_blocks", 2),
                            ("fired_learn_revolutions", 1), ("speed_trace_batch", 1), ("reorder_blocks", 1),
                            ("diagnose_max_blocks", 2)):  # diagnose_max_blocks: halves A/B
            v = getattr(self, name)
            if not (number(v) and isinstance(v, int)) or v < least:
                bad(name, f"must be an integer >= {least}, got {v!r}")
        if self.signal is not None and not isinstance(self.signal, SignalOptions):
            bad("signal", f"must be SignalOptions or None, got {type(self.signal).__name__}")
        for name, allowed in (("overflow", OVERFLOW_POLICIES), ("default_mode", OperatingPoint.MODES)):
            if getattr(self, name) not in allowed:
                bad(name, f"must be one of {allowed}, got {getattr(self, name)!r}")
        if not (number(self.cranking_max_rpm) and 0 <= self.cranking_max_rpm < math.inf):
            bad("cranking_max_rpm", f"must be a finite number >= 0, got {self.cranking_max_rpm!r}")
        if self.max_speed_spread_rel is not None and not (number(self.max_speed_spread_rel)
                                                          and 0 < self.max_speed_spread_rel < math.inf):
            bad("max_speed_spread_rel", f"must be None or a number > 0, got {self.max_speed_spread_rel!r}")
        for m in self.learn_wheel_modes:
            if m not in ("motored", "cranking"):
                bad("learn_wheel_modes", f"wheel learning needs a phase without combustion (motored, cranking), "
                                         f"got {m!r}")
        if not isinstance(self.identify, IdentifyOptions):
            bad("identify", f"must be IdentifyOptions, got {type(self.identify).__name__}")
        if self.drain_timeout_s is not None and not (number(self.drain_timeout_s) and self.drain_timeout_s >= 0):
            bad("drain_timeout_s", f"must be None or a number >= 0, got {self.drain_timeout_s!r}")
        if self.diagnose_every_blocks is not None and not (number(self.diagnose_every_blocks) and isinstance(
                self.diagnose_every_blocks, int) and self.diagnose_every_blocks >= 0):
            bad("diagnose_every_blocks", f"must be None or an integer >= 0, got {self.diagnose_every_blocks!r}")

    @property
    def diagnosis_on(self) -> bool:
        return bool(self.diagnose_every_blocks)

    def signal_options(self) -> SignalOptions:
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

