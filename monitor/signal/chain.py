"""The signal chain: tooth edges -> clean, cycle-averaged crank speed on a 1 deg grid.

Stages (compiled, edge by edge, in :mod:`monitor.signal.kernels`): decode
(:mod:`~monitor.signal.decode`) -> missing-tooth sync and cam phase
(:mod:`~monitor.signal.sync`) -> tooth-pitch / run-out learning and correction
(:mod:`~monitor.signal.wheel`) -> per-cycle resampling to 0..719 deg
(:mod:`~monitor.signal.resample`); then, per block of ``cycles_per_block`` cycles, the
ensemble average, its scatter and a periodic cubic smoothing spline
(:mod:`~monitor.signal.smoothing`).

Two entry points with bit-identical results for any split of the input:
:class:`SignalChain` (``feed(batch)`` / ``feed_edges(...)`` then ``finish()``) and
:func:`process_edges` over whole arrays. Memory is bounded: a reorder window, three
revolutions, the wheel accumulators and at most one block of cycles.

``feed(batch)`` also puts whole edge batches back in counter order (a transport that swaps
two batches, e.g. two CAN frames or MCAP messages written out of order): a batch whose
first counter is ahead of the next expected one is held back, at most
``SignalOptions.reorder_batches`` of them, until the batch that fills the gap arrives
(then both go through in counter order, counted ``reordered_batches``) or the hold is full
(then the held batches go through in counter order and the gap is lost, as without the
hold). Only a gap that the held batches' sizes could fill is waited for (at most
``reorder_batches`` batches of the held batch's length): a counter jump goes through at
once. A batch wholly behind the next expected counter and older than the last batch fed
(later than the hold waited for, or a repeat) is dropped and counted ``stale``, as its
edges would be within the edge window (fed on, more than ``restart_threshold`` edges behind,
it would look like a counter restart and cost the intact edges after it). With batches in
order the result is the same as ``feed_edges`` over the concatenated arrays; the per-edge
entry points do not reorder batches (their edges keep the 16-edge ``reorder_window``).

Times in the output are edge-timer times (unwrapped ticks converted to ns), not bench time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..engine.config import SIZING_BOUNDS, EngineConfig
from . import kernels as K
from .errors import EdgeInputError, SignalConfigError, SignalError
from .smoothing import periodic_smoothing_spline, periodic_spline
from .sync import WheelLayout
from .types import EdgeBatch, OperatingPoint
from .wheel import (WheelEstimate, estimate_from_state, first_order_design, load_estimate_into_state,
                    reference_speed_factors, trusted_edges, wheel_table)

LEARNING_MODES = ("gated", "continuous", "off")


@dataclass(frozen=True)
class SignalOptions:
    """Options of the signal chain (defaults suit the reference engine).

    ``pitch_learning``: ``"gated"`` learns the wheel only while enabled by
    :meth:`SignalChain.set_learning` or, without an explicit setting, while the operating
    point mode is in ``learn_modes``; ``"continuous"`` learns from every revolution unless
    disabled; ``"off"`` never learns (use a loaded estimate). Fired operation must not be
    learned without a reference ripple: its firing-order fluctuation looks exactly like
    wheel errors. ``min_learn_revolutions``: learned revolutions before a correction is
    applied. ``learn_max_period_curvature``: a revolution is learned only when its two
    neighbours' periods P_a, P_b and its own P_m satisfy |P_a + P_b - 2 P_m| <= this x P_m
    (the trend correction is linear; 0: no limit). Measured on bench recordings: the last
    motored revolutions, where the dynamometer already starts the ramp into the next phase,
    taught a perfect wheel a run-out of 1e-5 to 5.5e-5 growing with the next phase's speed
    (``revolutions_not_learned`` counts them). ``smoothing``: ``"risk"``, ``"gcv"``,
    ``"none"`` or a number (see smoothing). ``reorder_batches``: whole edge batches
    ``feed`` holds back waiting for a batch that arrived late (0: none; see the module
    docstring).
    """

    cycles_per_block: int = 20
    reorder_window: int = 16
    reorder_batches: int = 4
    restart_threshold: int = 64
    gap_ratio: float | None = None
    pitch_learning: str = "gated"
    learn_modes: tuple[str, ...] = ("motored", "cranking")
    min_learn_revolutions: int = 20
    apply_pitch: bool = True
    apply_runout: bool = True
    ramp_compensation: bool = True
    learn_max_period_curvature: float = 1e-3
    smoothing: str | float = "risk"
    emit_partial_block: bool = False

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise SignalConfigError(f"SignalOptions.{name}: {why}")

        if not isinstance(self.cycles_per_block, int) or self.cycles_per_block < 1:
            bad("cycles_per_block", f"must be an integer >= 1, got {self.cycles_per_block!r}")
        w = self.reorder_window
        if not isinstance(w, int) or w < 1 or w > 4096 or (w & (w - 1)):
            bad("reorder_window", f"must be a power of two in 1..4096, got {w!r}")
        rb = self.reorder_batches
        if isinstance(rb, bool) or not isinstance(rb, int) or not 0 <= rb <= 64:
            bad("reorder_batches", f"must be an integer in 0..64 (edge batches held back), got {rb!r}")
        if not isinstance(self.restart_threshold, int) or not w <= self.restart_threshold <= 16384:
            bad("restart_threshold", f"must be an integer in reorder_window..16384, got {self.restart_threshold!r}")
        if self.gap_ratio is not None and not (1.05 < self.gap_ratio < 100 and math.isfinite(self.gap_ratio)):
            bad("gap_ratio", f"must be in (1.05, 100), got {self.gap_ratio!r}")
        if self.pitch_learning not in LEARNING_MODES:
            bad("pitch_learning", f"must be one of {LEARNING_MODES}, got {self.pitch_learning!r}")
        for m in self.learn_modes:
            if m not in OperatingPoint.MODES:
                bad("learn_modes", f"unknown mode {m!r} (known: {OperatingPoint.MODES})")
        if not isinstance(self.min_learn_revolutions, int) or self.min_learn_revolutions < 1:
            bad("min_learn_revolutions", f"must be an integer >= 1, got {self.min_learn_revolutions!r}")
        if not (isinstance(self.learn_max_period_curvature, (int, float)) and self.learn_max_period_curvature >= 0
                and math.isfinite(self.learn_max_period_curvature)):
            bad("learn_max_period_curvature", f"must be a number >= 0 (0: no limit), got {self.learn_max_period_curvature!r}")
        if isinstance(self.smoothing, str):
            if self.smoothing not in ("risk", "gcv", "none"):
                bad("smoothing", f"must be 'risk', 'gcv', 'none' or a number, got {self.smoothing!r}")
        elif not (isinstance(self.smoothing, (int, float)) and self.smoothing >= 0 and math.isfinite(self.smoothing)):
            bad("smoothing", f"must be 'risk', 'gcv', 'none' or a number >= 0, got {self.smoothing!r}")


@dataclass(frozen=True, eq=False)
class AveragedCycle:
    """One block of ``cycles_used`` complete 720 deg cycles, averaged on the 1 deg grid.

    ``omega_rad_s``: smoothed mean (node values of the periodic smoothing spline, evaluate
    between nodes with :meth:`omega_at`); ``omega_raw_rad_s``: unsmoothed mean;
    ``omega_std_rad_s``: cycle-to-cycle standard deviation (ddof 1; 0 for one cycle);
    ``cycle_omega_rad_s``: the cycle-resolved traces (n, 720); ``noise_rad_s``: rms over
    angle of the standard error of the raw mean; ``skipped_cycles``: cycles in and just
    before the block that could not be used (estimated from the time gaps).
    Flags: ``wheel_corrected`` (all cycles), ``wheel_uncorrected`` (some cycles),
    ``wheel_learning``, ``reference_ripple``, ``cam_phase_parity``, ``cam_phase_assumed``,
    ``gaps``. ``log_time_ns``: bench time of the :class:`EdgeBatch` whose edges completed
    the block (0 when fed through ``feed_edges`` / :func:`process_edges`); ``t_start_ns`` /
    ``t_end_ns`` are edge-timer times.
    """

    block_index: int
    cycles_used: int
    crank_angle_deg: np.ndarray
    omega_rad_s: np.ndarray
    omega_raw_rad_s: np.ndarray
    omega_std_rad_s: np.ndarray
    cycle_omega_rad_s: np.ndarray
    mean_speed_rpm: float
    t_start_ns: int
    t_end_ns: int
    skipped_cycles: int
    flags: tuple[str, ...]
    cycle_t_start_ns: np.ndarray
    cycle_speed_rpm: np.ndarray
    noise_rad_s: float
    smoothing_lambda: float
    smoothing_rule: str
    wheel_revolutions: int
    log_time_ns: int = 0
    _spline: list = field(default_factory=list, repr=False)

    def omega_at(self, crank_angle_deg: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """Smoothed omega (or its ``derivative``-th derivative per deg) anywhere on the cycle, periodic."""
        if not self._spline:
            self._spline.append(periodic_spline(self.omega_rad_s, 1.0))
        return self._spline[0](np.mod(np.asarray(crank_angle_deg, dtype=np.float64), 720.0), derivative)


@dataclass(frozen=True)
class ChainStats:
    """Counters of the chain (all since construction)."""

    edges_in: int
    edges_released: int
    invalid: int
    duplicates: int
    conflicts: int
    stale: int
    lost_edges: int
    lost_events: int
    counter_restarts: int
    bad_cam_values: int
    sync_acquisitions: int
    sync_losses: int
    sync_loss_gap_mismatch: int
    sync_loss_lost_edges: int
    sync_loss_implausible: int
    sync_loss_restart: int
    synced: bool
    revolutions: int
    cam_phase_errors: int
    cam_disagreements: int
    cam_phase_assumed: int
    revolutions_learned: int
    revolutions_not_learned: int
    cycles: int
    bad_cycles: int
    blocks: int
    discarded_cycles: int
    buffered_edges: int
    reordered_batches: int = 0
    held_batches: int = 0


_STAT_INDEX = {
    "edges_in": K.N_IN, "edges_released": K.N_RELEASED, "invalid": K.N_INVALID, "duplicates": K.N_DUP,
    "conflicts": K.N_CONFLICT, "stale": K.N_STALE, "lost_edges": K.N_LOST, "lost_events": K.N_LOST_EVENTS,
    "counter_restarts": K.N_RESTART, "bad_cam_values": K.N_BAD_CAM, "sync_acquisitions": K.N_ACQ,
    "sync_losses": K.N_SYNC_LOSS, "sync_loss_gap_mismatch": K.N_LOSS_GAP, "sync_loss_lost_edges": K.N_LOSS_LOST,
    "sync_loss_implausible": K.N_LOSS_IMPLAUSIBLE, "sync_loss_restart": K.N_LOSS_RESTART,
    "revolutions": K.N_REV, "cam_phase_errors": K.N_CAM_ERR, "cam_disagreements": K.N_CAM_DISAGREE,
    "cam_phase_assumed": K.N_PHASE_ASSUMED, "revolutions_learned": K.N_LEARN,
    "revolutions_not_learned": K.N_LEARN_SKIP, "cycles": K.N_CYCLES,
    "bad_cycles": K.N_BAD_CYCLE, "buffered_edges": K.BUF_COUNT,
}


def _as_int_array(name: str, v, n: int | None) -> np.ndarray:
    try:
        a = np.asarray(v)
    except (OverflowError, ValueError, TypeError) as exc:
        raise EdgeInputError(f"{name} cannot be read as an integer array: {exc}") from None
    if a.dtype == bool:
        a = a.astype(np.int64)
    if a.ndim != 1:
        raise EdgeInputError(f"{name} must be 1-D, got shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise EdgeInputError(f"{name} must hold integers, got dtype {a.dtype}")
    if n is not None and a.size != n:
        raise EdgeInputError(f"{name} has {a.size} values for {n} edges")
    if a.size and a.dtype == np.uint64 and a.max() > np.iinfo(np.int64).max:
        raise EdgeInputError(f"{name} values exceed the int64 range")
    return np.ascontiguousarray(a, dtype=np.int64)


#: a batch at most this many times ``reorder_batches`` batches behind the next expected
#: counter, and older than the last batch fed, is a late (stale) batch; further behind, a restart
STALE_BATCHES = 4


def _counter_ahead(counter: int, expected: int) -> int:
    """How far ``counter`` is ahead of ``expected`` (signed 16-bit difference, -32768..32767)."""
    return ((int(counter) - int(expected) + 32768) & 0xFFFF) - 32768


@dataclass
class _PendingCycle:
    omega: np.ndarray
    t_start: float
    t_end: float
    flags: int
    learned: int
    skipped_before: int


class SignalChain:
    """Streaming signal chain for one engine (``cfg``); see the module docstring."""

    def __init__(self, cfg: EngineConfig, options: SignalOptions | None = None):
        self.cfg = cfg
        self.options = options or SignalOptions()
        if not isinstance(self.options, SignalOptions):
            raise SignalConfigError(f"options must be SignalOptions, got {type(self.options).__name__}")
        self.layout = WheelLayout.from_config(cfg)
        bits = int(cfg.sensor.timer_bits)
        low, high, why = SIZING_BOUNDS["sensor.timer_bits"]
        if not low <= bits <= high:
            raise SignalConfigError(f"sensor.timer_bits = {bits}: must be {low:g}..{high:g} ({why})")
        nt = self.layout.n_teeth
        o = self.options
        self.timer_hz = float(cfg.sensor.timer_hz)
        self._iprm = np.zeros(K.IPRM_SIZE, np.int64)
        self._iprm[K.P_W] = o.reorder_window
        self._iprm[K.P_RESTART] = o.restart_threshold
        self._iprm[K.P_MASK] = (1 << bits) - 1
        self._iprm[K.P_NT] = nt
        self._iprm[K.P_RAMP] = int(o.ramp_compensation)
        self._iprm[K.P_APPLY_PITCH] = int(o.apply_pitch)
        self._iprm[K.P_APPLY_RUNOUT] = int(o.apply_runout)
        self._iprm[K.P_MIN_LEARN] = o.min_learn_revolutions
        self._fprm = np.zeros(K.FPRM_SIZE, np.float64)
        self._fprm[K.F_GAP_RATIO] = o.gap_ratio or self.layout.default_gap_ratio()
        self._fprm[K.F_TIMER_HZ] = self.timer_hz
        # edges next to the gap the engine file does not trust (wheel.unreliable_intervals_*):
        # left out of the 1-deg reconstruction (MeasurementOperator leaves out the same)
        na = int(getattr(cfg.wheel, "unreliable_intervals_after_gap", 0))
        nb = int(getattr(cfg.wheel, "unreliable_intervals_before_gap", 0))
        try:
            self._use_edge = trusted_edges(self.layout, na, nb)
        except SignalError as exc:
            raise SignalConfigError(f"wheel.unreliable_intervals_after_gap / _before_gap: {exc}") from None
        # a cycle needs two trusted edges before its start and after its end
        pitch = float(self.layout.pitch_deg)
        self._fprm[K.F_MARGIN] = max(3.0 * float(self.layout.interval_deg.max()), pitch * (na + 2),
                                     pitch * (self.layout.missing + 3 + nb))
        self._fprm[K.F_T0_A] = self.layout.tooth0_crank_angle_deg[0]
        self._fprm[K.F_T0_B] = self.layout.tooth0_crank_angle_deg[1]
        self._fprm[K.F_LEARN_CURV] = float(o.learn_max_period_curvature)
        self._wheel_f = wheel_table(self.layout, self._use_edge)
        self._exp_cam = np.ascontiguousarray(self.layout.expected_cam)
        self._pinv = np.ascontiguousarray(np.linalg.pinv(first_order_design(self.layout)))
        self._refspeed = np.ones((2, nt))
        self._state = K.new_state(nt, o.reorder_window)
        self._learning_override: bool | None = None
        self._mode: str | None = None
        self._pending: list[_PendingCycle] = []
        self._blocks = 0
        self._discarded = 0
        self._last_t_end: float | None = None
        self._last_period: float | None = None
        self._held: list[EdgeBatch] = []       # batches ahead of the next expected counter
        self._next_counter: int | None = None  # counter after the last batch fed to the kernel
        self._reordered = 0
        self._last_tick: int | None = None     # raw tick of that batch's last edge
        self._tick_mask = (1 << bits) - 1
        self._stale_batch_edges = 0            # edges of whole late batches dropped by feed

    # ------------------------------------------------------------------ control
    @property
    def learning(self) -> bool:
        """Whether the wheel estimator learns from the next revolutions."""
        mode = self.options.pitch_learning
        if mode == "off":
            return False
        if self._learning_override is not None:
            return self._learning_override
        if mode == "continuous":
            return True
        return self._mode in self.options.learn_modes

    def set_learning(self, enabled: bool | None) -> None:
        """Enable / disable (freeze) wheel learning; ``None`` returns to the operating-point rule."""
        if enabled is not None and not isinstance(enabled, bool):
            raise SignalConfigError(f"set_learning expects True, False or None, got {enabled!r}")
        if enabled and self.options.pitch_learning == "off":
            raise SignalConfigError("pitch_learning='off': learning cannot be enabled")
        self._learning_override = enabled

    def set_operating_point(self, op: OperatingPoint) -> None:
        if not isinstance(op, OperatingPoint):
            raise SignalConfigError(f"expected an OperatingPoint, got {type(op).__name__}")
        self._mode = op.mode

    def set_reference_ripple(self, ripple_rel: np.ndarray | None) -> None:
        """Expected relative speed ripple removed before wheel learning (see ``wheel.reference_speed_factors``)."""
        st = self._state[0]
        if ripple_rel is None:
            self._refspeed[:] = 1.0
            st[K.REF_SET] = 0
            return
        self._refspeed[:] = reference_speed_factors(self.layout, ripple_rel)
        st[K.REF_SET] = 1

    def wheel_estimate(self) -> WheelEstimate:
        return estimate_from_state(self._state, self.layout)

    def defer_correction(self, defer: bool) -> None:
        """While ``defer``, learned revolutions do not update the applied correction (the
        estimate is post-processed before it is applied, e.g. orders removed after learning
        while firing); ``False`` returns to applying from ``min_learn_revolutions`` on."""
        self._iprm[K.P_MIN_LEARN] = (1 << 62) if defer else self.options.min_learn_revolutions

    def load_wheel_estimate(self, est: WheelEstimate) -> None:
        """Use a previously learned estimate (applied at once if it has >= ``min_learn_revolutions``)."""
        if not isinstance(est, WheelEstimate):
            raise SignalConfigError(f"expected a WheelEstimate, got {type(est).__name__}")
        load_estimate_into_state(self._state, est, self.layout)
        st = self._state
        st[0][K.APPLY_VALID] = 0
        st[11][:] = 0.0
        if est.revolutions >= self.options.min_learn_revolutions:
            K.update_applied(st[0], st[10], self._pinv, self._wheel_f, self._iprm, st[11])

    def reset_wheel_estimate(self) -> None:
        st = self._state
        st[10][:] = 0.0
        st[11][:] = 0.0
        st[1][K.AB_MEAN_A:K.AB_C + 1] = 0.0
        st[0][K.N_LEARN] = 0
        st[0][K.APPLY_VALID] = 0

    @property
    def applied_tooth_correction_deg(self) -> np.ndarray:
        """The tooth correction currently applied (deg per tooth, tooth 0 = 0; zeros until one is applied)."""
        return self._state[11].copy()

    @property
    def cam_phase_flipped(self) -> bool:
        return bool(self._state[0][K.FLIP])

    def set_cam_phase(self, flipped: bool) -> None:
        """Set the external cam-phase inversion (for engines without a cam sensor, or an inverted one).

        A change drops the revolutions in progress and the cycles of the unfinished block
        (they were assembled with the other phase).
        """
        st = self._state[0]
        if bool(flipped) == bool(st[K.FLIP]):
            return
        st[K.FLIP] = int(bool(flipped))
        st[K.SEG_LEN] = 0
        self._discarded += len(self._pending)
        self._pending.clear()

    def flip_cam_phase(self) -> None:
        self.set_cam_phase(not self.cam_phase_flipped)

    @property
    def stats(self) -> ChainStats:
        st = self._state[0]
        kw = {k: int(st[i]) for k, i in _STAT_INDEX.items()}
        kw["stale"] += self._stale_batch_edges
        kw["edges_in"] += self._stale_batch_edges
        return ChainStats(synced=bool(st[K.SYNC]), blocks=self._blocks, discarded_cycles=self._discarded,
                          reordered_batches=self._reordered, held_batches=len(self._held), **kw)

    # ------------------------------------------------------------------ data
    def feed(self, batch: EdgeBatch) -> list[AveragedCycle]:
        """Process one :class:`EdgeBatch`; returns the blocks completed by it (and by batches
        held back before it that it put back in order, see the module docstring)."""
        if not isinstance(batch, EdgeBatch):
            raise EdgeInputError(f"feed expects an EdgeBatch, got {type(batch).__name__}")
        limit = self.options.reorder_batches
        if not len(batch) or limit == 0 or self._next_counter is None:
            return self._release_held() + self._feed_batch(batch)
        d = _counter_ahead(batch.counter, self._next_counter)
        if d == 0:
            # in order; it may fill the gap before the held batches
            out = self._feed_batch(batch)
            if self._held:
                self._reordered += 1
                out += self._release_contiguous()
            return out
        if 0 < d <= limit * len(batch):
            # ahead of the next expected counter by what a few late batches could fill: hold it
            if len(self._held) >= limit:
                out = self._release_held()
                return out + self.feed(batch)
            self._held.append(batch)
            return []
        if -STALE_BATCHES * limit * len(batch) <= d < 0 \
                and _counter_ahead((int(batch.counter) + len(batch)) % 65536, self._next_counter) <= 0 \
                and self._last_tick is not None \
                and ((self._last_tick - int(batch.ticks[-1])) & self._tick_mask) <= self._tick_mask // 2:
            # wholly behind in counter (by at most STALE_BATCHES x reorder_batches batches) and in
            # time: a batch later than the hold waits for, or a repeated one. Its edges were
            # declared lost already; dropped as stale. (Fed to the decode stage, more than
            # restart_threshold edges behind, it would be taken as a counter restart and cost the
            # intact edges after it.) Further behind it is left to the decode stage: a counter
            # restart (an acquisition reset, its timer too) must not be dropped.
            self._stale_batch_edges += len(batch)
            return self._release_contiguous()
        # a jump no late batch could fill, a counter restart, a partly new batch: as it came
        return self._release_held() + self._feed_batch(batch)

    def _feed_batch(self, batch: EdgeBatch) -> list[AveragedCycle]:
        n = len(batch)
        end = (int(batch.counter) + n) % 65536
        if n:
            nc = self._next_counter
            a = None if nc is None else _counter_ahead(batch.counter, nc)
            # the next expected counter moves forward, or follows a counter restart as the
            # decode stage does; a duplicate or stale batch leaves it
            if a is None or a >= 0 or a < -self.options.restart_threshold or _counter_ahead(end, nc) > 0:
                self._next_counter = end
                self._last_tick = int(batch.ticks[-1])
        counters = (int(batch.counter) + np.arange(n, dtype=np.int64)) % 65536
        cam = np.full(n, -1, np.int8) if batch.cam is None else np.ascontiguousarray(batch.cam, dtype=np.int8)
        return self._run(np.ascontiguousarray(batch.ticks, dtype=np.int64), counters, cam, False,
                         int(batch.log_time_ns))

    def _release_contiguous(self) -> list[AveragedCycle]:
        """Feed the held batches that are now in order (or behind), in counter order."""
        out: list[AveragedCycle] = []
        while self._held:
            ahead = [_counter_ahead(b.counter, self._next_counter) for b in self._held]
            i = int(np.argmin(ahead))
            if ahead[i] > 0:
                break  # another gap: keep waiting (bounded by reorder_batches)
            out += self._feed_batch(self._held.pop(i))
        return out

    def _release_held(self) -> list[AveragedCycle]:
        """Feed every held batch in counter order (the gap before them is lost)."""
        out: list[AveragedCycle] = []
        while self._held:
            ahead = [_counter_ahead(b.counter, self._next_counter) for b in self._held]
            out += self._feed_batch(self._held.pop(int(np.argmin(ahead))))
        return out

    def feed_edges(self, ticks, counters, cam=None) -> list[AveragedCycle]:
        """Process per-edge arrays (raw ticks, counters, optional cam 0/1, -1 = unknown) in arrival order."""
        t = _as_int_array("ticks", ticks, None)
        c = _as_int_array("counters", counters, t.size)
        if cam is None:
            cm = np.full(t.size, -1, np.int8)
        else:
            cm64 = _as_int_array("cam", cam, t.size)
            cm = np.where((cm64 >= -1) & (cm64 <= 1), cm64, 2).astype(np.int8)
        out = self._release_held()
        self._next_counter = self._last_tick = None  # per-edge input: no batch order to keep
        return out + self._run(t, c, cm, False)

    def finish(self) -> list[AveragedCycle]:
        """End of stream: release the reorder buffer; emit a partial block if ``emit_partial_block``."""
        out = self._release_held()
        out += self._run(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int8), True)
        if self.options.emit_partial_block and self._pending:
            out.append(self._finalize())
        return out

    @property
    def pending_cycles(self) -> int:
        """Complete cycles of the block in progress (not yet emitted)."""
        return len(self._pending)

    def flush(self, min_cycles: int = 1, log_time_ns: int = 0) -> list[AveragedCycle]:
        """Close the block in progress early, e.g. at an operating-point change: its cycles
        become a short block when there are at least ``min_cycles`` of them, otherwise they
        are dropped (counted in ``discarded_cycles``). Either way the next block starts
        with the next cycle, so no block mixes two operating points. Returns [] or [block]."""
        if isinstance(min_cycles, bool) or not isinstance(min_cycles, int) or min_cycles < 1:
            raise SignalConfigError(f"flush: min_cycles must be an integer >= 1, got {min_cycles!r}")
        # batches held back for a late one were measured before the change: they go first
        out = self._release_held()
        if not self._pending:
            return out
        if len(self._pending) < min_cycles:
            self._discarded += len(self._pending)
            self._pending.clear()
            return out
        return out + [self._finalize(log_time_ns)]

    def _run(self, ticks: np.ndarray, counters: np.ndarray, cam: np.ndarray, drain: bool,
             log_time_ns: int = 0) -> list[AveragedCycle]:
        st = self._state
        nt = self.layout.n_teeth
        cap = (ticks.size + self.options.reorder_window) // (2 * nt) + 2
        out_omega = np.empty((cap, K.CYCLE_POINTS))
        out_tt = np.empty((cap, 2))
        out_meta = np.empty((cap, 2), np.int64)
        st[0][K.N_OUT] = 0
        st[0][K.LEARN_ON] = int(self.learning)
        K.run_chain(st, self._iprm, self._fprm, self._wheel_f, self._exp_cam, self._pinv, self._refspeed,
                    ticks, counters, cam, drain, out_omega, out_tt, out_meta)
        if st[0][K.N_OVERFLOW]:  # pragma: no cover - the capacity bound above makes this impossible
            raise RuntimeError("signal chain output capacity exceeded")
        blocks = []
        for i in range(int(st[0][K.N_OUT])):
            t0, t1 = float(out_tt[i, 0]), float(out_tt[i, 1])
            skipped = 0
            if self._last_t_end is not None and self._last_period:
                period = 0.5 * (self._last_period + (t1 - t0))
                skipped = max(0, int(round((t0 - self._last_t_end) / period)))
            self._last_t_end, self._last_period = t1, t1 - t0
            self._pending.append(_PendingCycle(out_omega[i].copy(), t0, t1, int(out_meta[i, 0]),
                                               int(out_meta[i, 1]), skipped))
            if len(self._pending) == self.options.cycles_per_block:
                blocks.append(self._finalize(log_time_ns))
        return blocks

    def _ticks_to_ns(self, ticks: float) -> int:
        return int(round(ticks * 1e9 / self.timer_hz))

    def _finalize(self, log_time_ns: int = 0) -> AveragedCycle:
        cyc = self._pending
        self._pending = []
        om = np.stack([c.omega for c in cyc])
        n = om.shape[0]
        raw = om.mean(axis=0)
        std = om.std(axis=0, ddof=1) if n > 1 else np.zeros(K.CYCLE_POINTS)
        sm = periodic_smoothing_spline(raw, 1.0, self.options.smoothing, cycles=om)
        dur = np.array([c.t_end - c.t_start for c in cyc])
        rpm = 120.0 * self.timer_hz / dur
        flags_and = np.bitwise_and.reduce([c.flags for c in cyc])
        flags_or = np.bitwise_or.reduce([c.flags for c in cyc])
        skipped = sum(c.skipped_before for c in cyc)
        names = []
        if flags_and & K.FLAG_CORRECTED:
            names.append("wheel_corrected")
        if not flags_and & K.FLAG_CORRECTED:
            names.append("wheel_uncorrected")
        if flags_or & K.FLAG_LEARNING:
            names.append("wheel_learning")
        if flags_or & K.FLAG_REFERENCE:
            names.append("reference_ripple")
        if flags_or & K.FLAG_PHASE_PARITY:
            names.append("cam_phase_parity")
        if flags_or & K.FLAG_PHASE_ASSUMED:
            names.append("cam_phase_assumed")
        if skipped:
            names.append("gaps")
        blk = AveragedCycle(
            block_index=self._blocks, cycles_used=n, crank_angle_deg=np.arange(K.CYCLE_POINTS, dtype=np.float64),
            omega_rad_s=sm.values, omega_raw_rad_s=raw, omega_std_rad_s=std, cycle_omega_rad_s=om,
            mean_speed_rpm=float(120.0 * self.timer_hz * n / dur.sum()),
            t_start_ns=self._ticks_to_ns(cyc[0].t_start), t_end_ns=self._ticks_to_ns(cyc[-1].t_end),
            skipped_cycles=int(skipped), flags=tuple(names),
            cycle_t_start_ns=np.array([self._ticks_to_ns(c.t_start) for c in cyc], dtype=np.int64),
            cycle_speed_rpm=rpm, noise_rad_s=float(np.sqrt(np.mean(std**2) / n)),
            smoothing_lambda=sm.lam, smoothing_rule=sm.rule, wheel_revolutions=cyc[-1].learned,
            log_time_ns=int(log_time_ns))
        self._blocks += 1
        return blk


def process_edges(cfg: EngineConfig, ticks, counters, cam=None, options: SignalOptions | None = None,
                  *, reference_ripple: np.ndarray | None = None, wheel: WheelEstimate | None = None,
                  learning: bool | None = None) -> list[AveragedCycle]:
    """Batch API: the whole edge stream at once (then end of stream). Same result as streaming it."""
    chain = SignalChain(cfg, options)
    if reference_ripple is not None:
        chain.set_reference_ripple(reference_ripple)
    if wheel is not None:
        chain.load_wheel_estimate(wheel)
    if learning is not None:
        chain.set_learning(learning)
    return chain.feed_edges(ticks, counters, cam) + chain.finish()


__all__ = ["SignalOptions", "SignalChain", "AveragedCycle", "ChainStats", "process_edges"]
