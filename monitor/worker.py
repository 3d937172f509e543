"""The identification worker of the monitor node: averaged blocks in, :class:`BlockResult` s out.

:class:`Identifier` holds what one session has learned so far and turns one
:class:`WorkItem` (an averaged block, or several consecutive blocks merged by the node's
queue) into a :class:`~monitor.results.BlockResult`:

* **cranking** blocks: the compression ratio from the crank speed
  (:func:`monitor.identify.cranking.fit_compression_ratio`); the cycle-weighted mean over
  the blocks of the latest cranking phase is the compression ratio of the later fired fits;
* **motored** blocks: logged, nothing is fitted (no combustion);
* **fired** blocks: per-cylinder Wiebe form factor, duration and CF_alpha_w from the
  averaged crank speed (:func:`monitor.identify.speed.fit_speed`, the paper's eq. 16
  objective compared through the measurement operator).

Start values. The first fired block of an operating point is fitted from the correlations
(Bonatesta, Lindstrom: ``start=None``); every later one is warm-started from the previous
block's per-cylinder result. A new operating point (the node gives every
``/bench/operating_point`` change a new ``op_id``; one with the same cycle inputs counts as
the same point, ``IdentifyOptions.same_inputs_warm``), a mean-speed jump of more than
``speed_jump_rel`` or a new compression ratio re-seeds from the correlations.

Jacobian reuse (``strategy="reuse"``, the default). A full Levenberg-Marquardt fit costs
1.5-5 s here (4-13 iterations of 4 + 12 cylinder runs; 1.8 s median warm-started in
``bench_node``), two to six times the 0.8 s a 20-cycle block lasts at 3000 rpm. Between blocks of one steady operating point the
optimum only moves by the block noise (about 1 % in m and CF with 20 cycles and 20 ns
edge jitter), well inside the region where the problem is linear. So after a full fit
the worker keeps the reference point x_ref, its cylinder pressures P_ref and the
Jacobian J = d meas(omega_sim)/dx there (structured finite differences: one cylinder run
per parameter, as in ``fit_speed``), and fits each later block with one Gauss-Newton step
from x_ref: the residual r0 = omega_meas - meas(crank(P_ref, n_block)) needs only the
crank dynamics at the block's mean speed and the measurement operator (about 5 ms), then
x = x_ref + argmin ||r0 - J dx||. This is the simplified (frozen-Jacobian) Newton method
(Dennis & Schnabel, "Numerical methods for unconstrained optimization", 1983, sec. 5.5):
its fixed point differs from the exact optimum by (J(x) - J_ref)^T r, second order in the
step. Every step is measured from x_ref (errors do not accumulate). The step is accepted
while it stays within ``trust_rel`` of x_ref, inside the bounds (with
``reuse_active_bounds``: the step is solved within the bounds and keeps the reference's
active set), and the predicted residual is not above ``residual_growth`` times the
reference fit's (or the block noise); otherwise the block gets a full fit warm-started
from the previous block's result (and, ``warm_jacobian``, the previous full fit's
Jacobian), which becomes the new reference. IMEP and MFB50 follow from the same finite-difference runs to first order;
standard errors are the LM formula sqrt(diag((J^T J)^-1) * s^2) with the predicted
residual. A mean speed more than ``speed_tol_rel`` away from the reference's re-runs the
four cylinders at x_ref at the new speed (J is kept). ``refine_steps`` (default 1) adds
Gauss-Newton steps with the same J but the exact residual at the new point (four
cylinder runs each, reported as model evaluations): with one, the result agrees with a
full fit to a few per cent of the block noise (``tests/test_node.py``). ``strategy="full"`` runs the
warm-started full fit on every block.
"""
from __future__ import annotations

import math
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .engine.config import EngineConfig
from .engine.cylinder import CycleInputs
from .errors import MonitorError
from .model import CombustionParams, EngineModel, ParamLayout, cycle_mean_speed_rpm
from .results import BlockResult, CylinderResult
from .signal.types import OperatingPoint

STRATEGIES = ("reuse", "full")


class WorkerError(MonitorError):
    """Bad worker/identifier settings or input."""


class WorkerKilled(BaseException):
    """Raised by a test hook to kill the worker thread outright (it escapes ``except Exception``).

    The node's supervisor notices the dead thread, reports the block in flight as failed
    and starts a new worker.
    """


@dataclass(frozen=True)
class IdentifyOptions:
    """How the worker identifies blocks (see the module docstring).

    ``strategy``: ``"reuse"`` (Gauss-Newton steps with the reference Jacobian, full fit
    when needed) or ``"full"`` (warm-started LM fit on every block). ``trust_rel``: largest
    relative parameter change from the reference point accepted for a reuse step.
    ``residual_growth``: a reuse step is refused when its predicted residual rms exceeds
    this times max(reference residual rms, block noise). ``speed_tol_rel``: relative mean
    speed change from the reference that triggers re-running the reference cylinders.
    ``refit_every``: force a full fit after this many reuse steps (0: never).
    ``speed_jump_rel``: a relative change of mean speed (block to previous fired block of
    the same operating point) that counts as a new operating point (re-seeded start).
    ``jacobian_rel_step``: relative finite-difference step of the Jacobian.
    ``refine_steps``: after the reuse step, this many further Gauss-Newton steps with the
    same Jacobian but the exact residual at the new point (the four cylinder cycles re-run
    from the reference's IVC states, ~16-25 ms each): the result then agrees with a full
    fit to a few per cent of the block noise (0 steps: within about a third of it, at a
    tenth of the cost; see ``tests/test_node.py``). Re-running only the closed part (as
    ``SpeedFitOptions.fast_jacobian``) was tried and is not good enough here: it misses
    the dependence of the IVC state on CF_alpha_w.
    ``fit``: options of the full fit (:class:`~monitor.identify.speed.SpeedFitOptions`);
    None = its defaults. ``cranking_per_cylinder``: one compression ratio per cylinder.

    Speed-ups of the whole-recording replay (issue 15; ``IdentifyOptions.reference()`` turns
    them all off, the path before them). ``warm_jacobian``: a full fit of a block of the same
    operating point as the previous full fit starts from that fit's Jacobian
    (``fit_speed(jacobian=...)``: Broyden-updated one-sweep LM steps, then confirmed with the
    full periodic model and a fresh Jacobian; d residual / dx does not depend on the measured
    trace, so the previous block's is close). ``cranking_stderr_tol``: the compression-ratio
    fit stops when its next step is below this fraction of its standard error (None: the LM's
    ftol/xtol only; it then took up to 60 evaluations of steps at the periodic model's noise).
    ``linear_measurement``: the measurement operator as one precomputed matrix
    (:class:`LinearMeasurement`, the same numbers to 1e-13). ``reuse_active_bounds``: the
    reuse (and refinement) step is the Gauss-Newton step within the bounds (bounded-variable
    least squares, ``scipy.optimize.lsq_linear``): parameters may sit on a bound, as in the
    full fit's projected steps, the reference fit's active set kept: it is refused when it
    changes which parameters are on their bounds. Without it a step that reached a bound was refused, so every
    block whose reference fit had a parameter on a bound got a full fit (foreign recordings:
    all of them). ``same_inputs_warm``: a new operating point (``op_id``) whose cycle inputs
    equal the previous fired block's (:func:`inputs_for`: a change only in what the fits do
    not use, e.g. the foreign recordings' second ``/bench/operating_point`` that adds the
    measured load torque to the same point) keeps the warm start, the reference and the
    Jacobian; without it the first block after it is fitted from the correlations again.
    Only for blocks with an operating point from the source.

    ``measured_load_torque``: hold the model to the operating point's measured mean load
    torque (one more residual, as ``monitor identify`` does: ``segment.fit_fired``) instead
    of the load that balances the model's cycle. Off by default: with it, the replay
    speed-ups' equivalence (``tests/test_node_speed.py``, 0.1 standard errors) no longer holds
    on the shipped 2000 rpm recording. The cranking fit's stop rule moves the compression ratio
    by 5e-5 (0.003 of its standard error); through the wheel learned against that ratio's model
    ripple the fired trace moves by 6e-6 rad/s, coherently over the cycle, and the fit with the
    torque row moves m by 0.14 of its standard error (balanced: 0.006). Both fits are converged
    (the same end points with xtol 1e-8, 1e-10, 1e-12): it is the torque-row fit's sensitivity
    to such a coherent change, which that test's tolerance (the fits' stopping rules) does not
    cover.
    """

    strategy: str = "reuse"
    trust_rel: float = 0.10
    residual_growth: float = 2.0
    speed_tol_rel: float = 2e-3
    refit_every: int = 0
    speed_jump_rel: float = 0.03
    jacobian_rel_step: float = 1e-3
    refine_steps: int = 1
    fit: object = None
    cranking_per_cylinder: bool = False
    warm_jacobian: bool = True
    cranking_stderr_tol: float | None = 0.02
    linear_measurement: bool = True
    reuse_active_bounds: bool = True
    same_inputs_warm: bool = True
    measured_load_torque: bool = False

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise WorkerError(f"IdentifyOptions.{name}: {why}")

        if self.strategy not in STRATEGIES:
            bad("strategy", f"must be one of {STRATEGIES}, got {self.strategy!r}")
        for name in ("trust_rel", "speed_tol_rel", "speed_jump_rel", "jacobian_rel_step"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < 1):
                bad(name, f"must be a number in (0, 1), got {v!r}")
        if isinstance(self.residual_growth, bool) or not isinstance(self.residual_growth, (int, float)) \
                or not (1 <= self.residual_growth < math.inf):
            bad("residual_growth", f"must be a finite number >= 1, got {self.residual_growth!r}")
        if isinstance(self.refit_every, bool) or not isinstance(self.refit_every, int) or self.refit_every < 0:
            bad("refit_every", f"must be an integer >= 0, got {self.refit_every!r}")
        if isinstance(self.refine_steps, bool) or not isinstance(self.refine_steps, int) \
                or not 0 <= self.refine_steps <= 5:
            bad("refine_steps", f"must be an integer in 0..5, got {self.refine_steps!r}")
        if self.cranking_stderr_tol is not None and (isinstance(self.cranking_stderr_tol, bool) or not isinstance(
                self.cranking_stderr_tol, (int, float)) or not 0 < self.cranking_stderr_tol < 1):
            bad("cranking_stderr_tol", f"must be None or a number in (0, 1), got {self.cranking_stderr_tol!r}")
        if self.fit is not None:
            from .identify.speed import SpeedFitOptions

            if not isinstance(self.fit, SpeedFitOptions):
                bad("fit", f"must be SpeedFitOptions or None, got {type(self.fit).__name__}")

    @classmethod
    def reference(cls, **kw) -> "IdentifyOptions":
        """The identification path of commit 343ed7f, before the issue-15 replay speed-ups:
        every speed-up added since is switched off here (``tests/test_node_speed.py``
        computes its reference values with these options). ``kw``: further options."""
        return cls(**{"warm_jacobian": False, "cranking_stderr_tol": None, "linear_measurement": False,
                      "reuse_active_bounds": False,
                      "same_inputs_warm": False, **kw})


@dataclass(eq=False)
class WorkItem:
    """One averaged block (or consecutive blocks merged) waiting for identification.

    ``block_indices``: the signal chain's block indices it holds, oldest first (the result
    carries the first; the others are reported as ``merged``). Times are bench time (ns).
    ``t_ready``: ``time.perf_counter()`` when the newest of its blocks left the chain
    (latency reference). ``omega_*`` are on the 1 deg grid 0..719 (crank angle).
    """

    block_indices: list[int]
    op_id: int
    op: OperatingPoint | None
    mode: str
    cfg: EngineConfig
    cycles_used: int
    omega_rad_s: np.ndarray
    omega_raw_rad_s: np.ndarray
    omega_std_rad_s: np.ndarray
    noise_rad_s: float
    smoothing_lambda: float
    mean_speed_rpm: float
    t_start_ns: int
    t_end_ns: int
    flags: tuple[str, ...] = ()
    skipped_cycles: int = 0
    t_ready: float = 0.0
    #: revolution orders the applied wheel estimate left unlearned (learned while firing)
    unlearned_wheel_orders: tuple[int, ...] = ()

    @property
    def block_index(self) -> int:
        return self.block_indices[0]

    def can_merge(self, other: "WorkItem", speed_jump_rel: float, max_blocks: int) -> bool:
        return (other.op_id == self.op_id and other.mode == self.mode and other.cfg is self.cfg
                and len(self.block_indices) + len(other.block_indices) <= max_blocks
                and abs(other.mean_speed_rpm / self.mean_speed_rpm - 1.0) < speed_jump_rel)

    def merged_with(self, other: "WorkItem") -> "WorkItem":
        """Cycle-weighted average of ``self`` and the later ``other`` (same operating point).

        Means are cycle-weighted; the scatter is the pooled standard deviation of all
        cycles (within-block variances plus the spread of the block means); the mean
        speed is the harmonic (cycle-time) mean; the smoothing parameter is the
        cycle-weighted mean of the two (as ``segment.Segment.mean_omega``).
        """
        na, nb = self.cycles_used, other.cycles_used
        n = na + nb
        wa, wb = na / n, nb / n
        raw = wa * self.omega_raw_rad_s + wb * other.omega_raw_rad_s
        ss = ((na - 1) * self.omega_std_rad_s ** 2 + (nb - 1) * other.omega_std_rad_s ** 2
              + na * nb / n * (self.omega_raw_rad_s - other.omega_raw_rad_s) ** 2)
        std = np.sqrt(ss / max(n - 1, 1))
        return WorkItem(
            block_indices=self.block_indices + other.block_indices, op_id=self.op_id, op=self.op, mode=self.mode,
            cfg=self.cfg, cycles_used=n, omega_rad_s=wa * self.omega_rad_s + wb * other.omega_rad_s,
            omega_raw_rad_s=raw, omega_std_rad_s=std, noise_rad_s=float(np.sqrt(np.mean(std ** 2) / n)),
            smoothing_lambda=wa * self.smoothing_lambda + wb * other.smoothing_lambda,
            mean_speed_rpm=n / (na / self.mean_speed_rpm + nb / other.mean_speed_rpm),
            t_start_ns=self.t_start_ns, t_end_ns=other.t_end_ns,
            flags=tuple(sorted(set(self.flags) | set(other.flags))),
            skipped_cycles=self.skipped_cycles + other.skipped_cycles, t_ready=max(self.t_ready, other.t_ready),
            unlearned_wheel_orders=other.unlearned_wheel_orders)


def inputs_from_op(op: OperatingPoint, speed_rpm: float | None = None) -> CycleInputs:
    kw = {}
    if op.intake_pressure_pa is not None:
        kw["intake_pressure_pa"] = op.intake_pressure_pa
    if op.intake_temperature_k is not None:
        kw["intake_temperature_k"] = op.intake_temperature_k
    if op.ignition_deg_btdc is not None:
        kw["ignition_deg_btdc"] = op.ignition_deg_btdc
    if op.lambda_ is not None:
        kw["lambda_"] = op.lambda_
    return CycleInputs(speed_rpm=float(speed_rpm or op.speed_rpm or 3000.0), fired=op.mode == "fired", **kw)


def inputs_for(op: OperatingPoint | None, fired: bool) -> CycleInputs:
    """Cycle inputs of an operating point (unknown fields: the model defaults)."""
    inp = inputs_from_op(op if op is not None else OperatingPoint(mode="fired"))
    return replace(inp, fired=fired)


def wheel_reference_ripple(cfg: EngineConfig, op: OperatingPoint | None, speed_rpm: float,
                           compression_ratio: float) -> np.ndarray:
    """Relative speed ripple omega/mean - 1 (720, crank angle) the model predicts for a
    motored or cranking phase: what the signal chain must remove before it learns tooth
    and run-out errors there (inertia and compression ripple look like wheel errors); the
    offline analysis uses it too (``monitor.analysis._ripple_for``)."""
    from .identify.cranking import CrankingModel

    inputs = replace(inputs_for(op, fired=False), speed_rpm=float(speed_rpm))
    sim = CrankingModel(cfg, inputs).omega([float(compression_ratio)] * cfg.engine.cylinders)
    return sim / sim.mean() - 1.0


def fired_reference_ripple(cfg: EngineConfig, op: OperatingPoint | None, speed_rpm: float,
                           compression_ratio: float) -> np.ndarray:
    """Relative speed ripple (720) the nominal fired model (correlation start values)
    predicts: what the chain removes before it learns the wheel while firing (the engine's
    low even orders are then left out of the estimate, ``segment.FIRED_UNLEARNED_ORDERS``)."""
    from .identify.pressure import fired_start_values

    c = cfg.replace(engine={"compression_ratio": float(compression_ratio)})
    inputs = replace(inputs_for(op, fired=True), speed_rpm=float(speed_rpm))
    m0, d0 = fired_start_values(c, inputs)
    sim = EngineModel(c, inputs).omega([CombustionParams(m0, d0)] * c.engine.cylinders)
    return sim / sim.mean() - 1.0


def _params(c: CylinderResult) -> CombustionParams:
    return CombustionParams(c.form_factor, c.duration_deg, c.cf_heat)


def base_result(item: WorkItem, status: str = "ok", **kw) -> BlockResult:
    return BlockResult(block_index=item.block_index, t_start_ns=int(item.t_start_ns), t_end_ns=int(item.t_end_ns),
                       cycles_used=int(item.cycles_used), mode=item.mode, mean_speed_rpm=float(item.mean_speed_rpm),
                       crank_angle_deg=np.arange(720.0), omega_meas_rad_s=np.asarray(item.omega_rad_s, dtype=float),
                       status=status, **kw)


class LinearMeasurement:
    """:class:`monitor.identify.measurement.MeasurementOperator` (no tooth errors) as one
    precomputed matrix: the same numbers to rounding, about a tenth of the time.

    Every stage of that operator but one reciprocal is linear in the slowness y = 1/omega:
    the periodic cubic spline through y and its antiderivative at the (fixed) edge angles
    give the edge times t = M y; ``signal.resample.cubic_speed``'s derivative of the local
    four-edge cubics is t' = D t with weights that depend on the angles only (Lagrange
    derivative weights; the offset t_q it subtracts drops out since they sum to zero);
    omega = 1 deg / t'; then the smoothing spline's FFT filter. So omega_reported =
    filter(1 deg / (K y)) with K = D M (720 x 720), built once per wheel layout from the
    same ``CubicSpline`` applied to the unit vectors (``tests/test_node_speed.py``: equal
    to the operator to 1e-12 relative).
    """

    _cache: dict = {}
    _lock = threading.Lock()

    def __init__(self, cfg: EngineConfig, smoothing_lambda: float = 0.0):
        from .identify.measurement import MeasurementOperator

        self._op = MeasurementOperator(cfg, smoothing_lambda)
        self.lam = self._op.lam
        self._filt = self._op._filt
        key = self._op.edges.tobytes()
        with self._lock:
            K = self._cache.get(key)
            if K is None:
                K = self._cache[key] = self._build(self._op)
                if len(self._cache) > 8:  # a few wheels per process at most
                    self._cache.pop(next(iter(self._cache)))
        self._K = K

    @staticmethod
    def _build(op) -> np.ndarray:
        from scipy.interpolate import CubicSpline

        n = 720
        Y = np.vstack([np.eye(n), np.eye(n)[:1]])  # the periodic spline's 721 knots: y_720 = y_0
        tint = CubicSpline(np.arange(n + 1.0), Y, bc_type="periodic").antiderivative()
        per = tint(float(n))  # (720,): the cycle time as a row
        e = op.edges
        k = np.floor(e / 720.0)
        M = (tint(e - 720.0 * k) + k[:, None] * per[None, :]) * np.radians(1.0)  # edge times t = M y
        g = op.grid
        q = np.searchsorted(e, g, side="right") - 1
        idx = q[:, None] + np.arange(-1, 3)[None, :]
        x = e[idx] - g[:, None]
        D = np.zeros((g.size, e.size))
        rows = np.arange(g.size)
        for i in range(4):  # cubic_speed's Lagrange derivative weights at x = 0
            others = [m for m in range(4) if m != i]
            den = np.prod([x[:, i] - x[:, m] for m in others], axis=0)
            z = -x
            num = sum(np.prod([z[:, l] for l in others if l != m], axis=0) for m in others)
            np.add.at(D, (rows, idx[:, i]), num / den)
        return D @ M

    def __call__(self, omega_rad_s: np.ndarray, tooth_error_deg: np.ndarray | None = None) -> np.ndarray:
        if tooth_error_deg is not None:
            return self._op(omega_rad_s, tooth_error_deg)
        out = np.radians(1.0) / (self._K @ (1.0 / np.asarray(omega_rad_s, dtype=float)))
        if self._filt is not None:
            out = np.fft.irfft(np.fft.rfft(out) * self._filt, 720)
        return out


# ------------------------------------------------------------------------------------ memory

@dataclass
class SessionMemory:
    """What survives a worker restart: compression ratio and the last good per-cylinder result.

    Only updated from successful results, so a failed fit cannot corrupt it.
    """

    cr_cycles: int = 0
    cr_weighted_sum: float = 0.0
    cr_op_id: int | None = None
    last_op_id: int | None = None
    last_cfg: EngineConfig | None = None
    last_start: list[dict] | None = None
    last_speed_rpm: float | None = None
    last_inputs: CycleInputs | None = None
    counts: dict = field(default_factory=dict)  # full_fits, reuse_steps, cranking_fits (over restarts)
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def count(self, key: str) -> None:
        with self.lock:
            self.counts[key] = self.counts.get(key, 0) + 1

    @property
    def compression_ratio(self) -> float | None:
        return self.cr_weighted_sum / self.cr_cycles if self.cr_cycles else None

    def add_cranking(self, op_id: int, cr: float, cycles: int) -> None:
        with self.lock:
            if self.cr_op_id != op_id:  # a new cranking phase replaces the earlier estimate
                self.cr_op_id, self.cr_cycles, self.cr_weighted_sum = op_id, 0, 0.0
            self.cr_cycles += cycles
            self.cr_weighted_sum += cr * cycles


@dataclass
class _Reference:
    """Linearisation point of the reuse strategy (see the module docstring)."""

    op_id: int
    cfg_id: EngineConfig
    inputs: CycleInputs      # operating-point inputs (speed as given by the operating point)
    crank_model: object
    speed_rpm: float         # mean speed the pressures were computed at
    x: np.ndarray            # (n_cyl * 3,)
    lo: np.ndarray
    hi: np.ndarray
    pressures: np.ndarray    # (n_cyl, 720) at x, speed_rpm
    jac: np.ndarray          # (720, n_par) d meas(omega_sim)/dx at x
    imep_pa: np.ndarray      # (n_cyl,)
    mfb50_deg: np.ndarray
    imep_grad: np.ndarray    # (n_cyl, 3) d imep_k / d (m_k, d_k, cf_k)
    mfb50_grad: np.ndarray
    residual_rms: float
    block_index: int
    model: EngineModel | None = None  # the model the pressures come from (refinement runs)
    ivc_states: list = field(default_factory=list)
    steps: int = 0
    jac_t: np.ndarray | None = None  # (n_par,) d balancing load torque / dx at x (the fit held the measured one)


# ------------------------------------------------------------------------------------ identifier

class Identifier:
    """Identification of one session's blocks (not thread-safe: one worker uses it).

    ``memory``: shared :class:`SessionMemory` (kept across restarts). ``on_model_eval``:
    called before every evaluation of the measurement operator, i.e. once per model
    evaluation inside a fit (a test hook to inject failures mid-fit).
    """

    def __init__(self, options: IdentifyOptions | None = None, memory: SessionMemory | None = None,
                 on_model_eval: Callable[[], object] | None = None):
        self.options = options or IdentifyOptions()
        if not isinstance(self.options, IdentifyOptions):
            raise WorkerError(f"options must be IdentifyOptions, got {type(self.options).__name__}")
        self.memory = memory or SessionMemory()
        self.on_model_eval = on_model_eval
        self._ref: _Reference | None = None
        # the latest full fit's Jacobian: (op_id, cfg_id, inputs, jacobian), see warm_jacobian
        self._warm_jac: tuple | None = None
        self.last_refusal: str | None = None
        self.full_fits = 0
        self.reuse_steps = 0
        self.cranking_fits = 0

    # ---- helpers
    def _measurement(self, cfg: EngineConfig, lam: float):
        from .identify.measurement import MeasurementOperator

        op = LinearMeasurement(cfg, lam) if self.options.linear_measurement else MeasurementOperator(cfg, lam)
        hook = self.on_model_eval
        if hook is None:
            return op

        def measured(omega):
            hook()
            return op(omega)

        return measured

    def _fit_options(self):
        from .identify.speed import SpeedFitOptions

        return self.options.fit if self.options.fit is not None else SpeedFitOptions()

    def _weights(self, cfg: EngineConfig) -> np.ndarray:
        from .identify.speed import combustion_weights

        return combustion_weights(cfg) if self._fit_options().weights == "combustion" else np.ones(720)

    def identify(self, item: WorkItem) -> BlockResult:
        if not isinstance(item, WorkItem):
            raise WorkerError(f"identify expects a WorkItem, got {type(item).__name__}")
        om = np.asarray(item.omega_rad_s, dtype=float)
        if om.shape != (720,) or not np.all(np.isfinite(om)) or np.any(om <= 0):
            raise WorkerError(f"block {item.block_index}: omega_rad_s must be 720 finite positive samples")
        if item.mode == "cranking":
            return self._cranking(item)
        if item.mode == "motored":
            return base_result(item, compression_ratio=self.memory.compression_ratio,
                               warnings=["motored block: no combustion, nothing identified"])
        return self._fired(item)

    # ---- cranking
    def _cranking(self, item: WorkItem) -> BlockResult:
        from .identify.cranking import fit_compression_ratio

        t0 = time.perf_counter()
        cfg = item.cfg
        # with the LM's standard-error stop (cranking_stderr_tol): without it the fit went on with
        # steps of 1e-4 standard errors against the periodic model's own noise (foreign
        # recordings: 61 residual evaluations instead of 9; the ratio moved 0.08 standard errors)
        cf = fit_compression_ratio(cfg, item.omega_rad_s, inputs_for(item.op, fired=False),
                                   per_cylinder=self.options.cranking_per_cylinder,
                                   measurement=self._measurement(cfg, item.smoothing_lambda),
                                   stderr_tol=self.options.cranking_stderr_tol)
        self.cranking_fits += 1
        self.memory.count("cranking_fits")
        self.memory.add_cranking(item.op_id, cf.compression_ratio, item.cycles_used)
        sim = np.asarray(cf.omega_sim_rad_s, dtype=float)
        cyls = [CylinderResult(cylinder=k + 1, form_factor=math.nan, duration_deg=math.nan, cf_heat=math.nan,
                               imep_pa=math.nan, mfb50_deg_atdc=math.nan, compression_ratio=float(c))
                for k, c in enumerate(cf.compression_ratio_per_cylinder)] if self.options.cranking_per_cylinder else []
        return base_result(item, omega_sim_rad_s=sim, residual_rad_s=item.omega_rad_s - sim,
                           residual_rms_rad_s=cf.residual_rms_rad_s, compression_ratio=cf.compression_ratio,
                           iterations=cf.fit.iterations, model_evaluations=cf.fit.model_evaluations,
                           fit_wall_time_s=time.perf_counter() - t0, cylinders=cyls)

    # ---- fired
    def _fired(self, item: WorkItem) -> BlockResult:
        mem = self.memory
        cfg = item.cfg
        cr = mem.compression_ratio
        cfg_id = cfg.replace(engine={"compression_ratio": cr}) if cr is not None else cfg
        inputs = inputs_for(item.op, fired=True)
        speed = cycle_mean_speed_rpm(item.omega_rad_s)
        notes: list[str] = []
        # same operating point, same engine, no speed jump: warm start
        # (only with operating points from the source: without them an op_id change is all that
        # says the point changed)
        same_inputs = (self.options.same_inputs_warm and item.op is not None and mem.last_inputs is not None
                       and mem.last_inputs == inputs)
        same_point = mem.last_op_id == item.op_id or same_inputs
        same = (same_point and mem.last_cfg is not None and mem.last_cfg == cfg_id
                and mem.last_start is not None and mem.last_speed_rpm is not None
                and abs(speed / mem.last_speed_rpm - 1.0) < self.options.speed_jump_rel)
        if same_point and mem.last_speed_rpm is not None and not same \
                and abs(speed / mem.last_speed_rpm - 1.0) >= self.options.speed_jump_rel:
            notes.append(f"mean speed jumped {mem.last_speed_rpm:.0f} -> {speed:.0f} rpm: start values re-seeded "
                         "from the correlations")
        ref = self._ref
        if ref is not None and not (same and (ref.op_id == item.op_id or same_inputs) and ref.cfg_id == cfg_id
                                    and ref.inputs == inputs):
            ref = self._ref = None
        if self.options.strategy == "reuse" and ref is not None \
                and not (self.options.refit_every and ref.steps >= self.options.refit_every):
            res = self._reuse_step(item, ref, speed, cfg_id)
            if res is not None:
                res.warnings = notes + res.warnings
                self._remember(item, cfg_id, res, speed, inputs)
                return res
            notes.append(f"reuse step refused ({self.last_refusal}): full fit")
        start = mem.last_start if same else None
        res = self._full_fit(item, cfg_id, inputs, speed, start)
        res.warnings = notes + res.warnings
        self._remember(item, cfg_id, res, speed, inputs)
        return res

    def _remember(self, item: WorkItem, cfg_id: EngineConfig, res: BlockResult, speed: float,
                  inputs: CycleInputs | None = None) -> None:
        mem = self.memory
        with mem.lock:
            mem.last_op_id, mem.last_cfg, mem.last_speed_rpm = item.op_id, cfg_id, speed
            mem.last_inputs = inputs
            mem.last_start = [_params(c).to_dict() for c in res.cylinders]

    def _full_fit(self, item: WorkItem, cfg_id: EngineConfig, inputs: CycleInputs, speed: float,
                  start: list[dict] | None) -> BlockResult:
        from .segment import fit_fired

        t0 = time.perf_counter()
        fo = self._fit_options()
        model = fo.engine_model(cfg_id, replace(inputs, speed_rpm=speed))
        meas = self._measurement(cfg_id, item.smoothing_lambda)
        jac = None
        w = self._warm_jac
        wheel = "wheel_uncorrected" in item.flags
        if self.options.warm_jacobian and start is not None and w is not None \
                and (w[0] == item.op_id or self.options.same_inputs_warm) and w[1] == cfg_id and w[2] == inputs \
                and w[4] == wheel:
            # d residual / dx does not depend on the measured trace: a close start Jacobian. Not
            # across a change of the wheel correction: the optimum moves far, and the warm
            # path (one-sweep Broyden steps) then stopped in a worse point (foreign_07, the
            # first corrected block: residual 0.140 rad/s against 0.109 from the cold path)
            jac = w[3]
        fit = fit_fired(cfg_id, item.omega_rad_s, inputs, meas, op=item.op if self.options.measured_load_torque else None,
                        noise_rad_s=item.noise_rad_s,
                        misfire_excluded="misfire_excluded" in item.flags,
                        unlearned_wheel_orders=item.unlearned_wheel_orders, options=fo, start=start, model=model,
                        jacobian=jac)
        if fit.fit.jacobian is not None:
            self._warm_jac = (item.op_id, cfg_id, inputs, np.array(fit.fit.jacobian), wheel)
        self.full_fits += 1
        self.memory.count("full_fits")
        n = cfg_id.engine.cylinders
        cyls = [CylinderResult(cylinder=c["cylinder"], form_factor=float(c["form_factor"]),
                               duration_deg=float(c["duration_deg"]), cf_heat=float(c["cf_heat"]),
                               imep_pa=float(c["imep_pa"]), mfb50_deg_atdc=float(c["mfb50_deg_atdc"]),
                               form_factor_stderr=float(c["form_factor_stderr"]),
                               duration_deg_stderr=float(c["duration_deg_stderr"]),
                               cf_heat_stderr=float(c["cf_heat_stderr"]),
                               compression_ratio=float(cfg_id.engine.compression_ratio)) for c in fit.cylinders]
        resid = np.asarray(fit.residual_rad_s, dtype=float)
        warnings = []
        if fit.fit.active_bounds:
            warnings.append(f"parameters on their bounds: {fit.fit.active_bounds}")
        if not fit.fit.success:
            warnings.append(f"fit did not converge: {fit.fit.message}")
        res = base_result(item, omega_sim_rad_s=item.omega_rad_s - resid, residual_rad_s=resid,
                          residual_rms_rad_s=float(fit.residual_rms_rad_s), cylinders=cyls,
                          compression_ratio=float(cfg_id.engine.compression_ratio), iterations=fit.fit.iterations,
                          model_evaluations=fit.fit.model_evaluations, warm_start=start is not None,
                          warnings=warnings, load_torque_model=fit.load_torque["model"])
        if self.options.strategy == "reuse":
            self._ref = self._build_reference(item, cfg_id, inputs, model, [_params(c) for c in cyls],
                                              fit.fit.lower, fit.fit.upper, float(fit.residual_rms_rad_s),
                                              fo.share_cf, n, torque=fit.load_torque["model"] == "measured")
        res.fit_wall_time_s = time.perf_counter() - t0
        return res

    def _build_reference(self, item: WorkItem, cfg_id: EngineConfig, inputs: CycleInputs, model,
                         per: list[CombustionParams], lower, upper,
                         residual_rms: float, share_cf: bool, n: int, torque: bool = False) -> _Reference | None:
        """Pressures and Jacobian at the fit's solution (structured finite differences);
        ``torque``: also the balancing load torque's gradient (the fit held the measured one)."""
        if share_cf:  # the reuse step is written for per-cylinder CF; shared CF always gets full fits
            return None
        layout = ParamLayout(n)
        meas = self._measurement(cfg_id, item.smoothing_lambda)
        base = [model.cylinder(k, *p) for k, p in enumerate(per)]
        P = np.vstack([b.pressure_pa for b in base])
        c0 = model.crank(P)
        om0 = meas(c0.omega_rad_s)
        J = np.empty((720, layout.size))
        jt = np.empty(layout.size) if torque else None
        gi = np.empty((n, len(layout.per_cylinder)))
        gm = np.empty_like(gi)
        for j in range(layout.size):
            k, name = layout.entry(j)
            q = layout.per_cylinder.index(name)
            v = getattr(per[k], name)
            h = self.options.jacobian_rel_step * max(abs(v), 1e-6)
            if v + h > upper[j]:
                h = -h
            r = model.jac_models[k].run(replace(per[k], **{name: v + h}).inputs(model.op),
                                        ivc_state=base[k].ivc_state)
            P2 = P.copy()
            P2[k] = r.pressure_pa
            c2 = model.crank(P2)
            J[:, j] = (meas(c2.omega_rad_s) - om0) / h
            if jt is not None:
                jt[j] = (float(c2.load_torque_nm) - float(c0.load_torque_nm)) / h
            gi[k, q] = (r.imep_net_pa - base[k].imep_net_pa) / h
            gm[k, q] = (r.mfb50_deg_atdc - base[k].mfb50_deg_atdc) / h
        return _Reference(op_id=item.op_id, cfg_id=cfg_id, inputs=inputs, crank_model=model.crank_model,
                          speed_rpm=float(model.op.speed_rpm), x=layout.to_vector(per), lo=np.asarray(lower, float),
                          hi=np.asarray(upper, float), pressures=P, jac=J,
                          imep_pa=np.array([b.imep_net_pa for b in base]),
                          mfb50_deg=np.array([b.mfb50_deg_atdc for b in base]), imep_grad=gi, mfb50_grad=gm,
                          residual_rms=residual_rms, block_index=item.block_index, model=model,
                          ivc_states=[b.ivc_state for b in base], jac_t=jt)

    def _rebase(self, ref: _Reference, speed: float) -> None:
        """Re-run the reference cylinders at a new mean speed (the Jacobian is kept)."""
        model = self._fit_options().engine_model(ref.cfg_id, replace(ref.inputs, speed_rpm=speed))
        n = ref.cfg_id.engine.cylinders
        base = [model.cylinder(k, *p) for k, p in enumerate(ParamLayout(n).from_vector(ref.x))]
        ref.pressures = np.vstack([b.pressure_pa for b in base])
        ref.imep_pa = np.array([b.imep_net_pa for b in base])
        ref.mfb50_deg = np.array([b.mfb50_deg_atdc for b in base])
        ref.speed_rpm = speed
        ref.model = model
        ref.ivc_states = [b.ivc_state for b in base]

    def _reuse_step(self, item: WorkItem, ref: _Reference, speed: float, cfg_id: EngineConfig) -> BlockResult | None:
        from .dynamics.crank import simulate_crank
        from .identify.speed import torque_weight
        from .segment import fired_load_torque_nm

        t_start = time.perf_counter()
        o = self.options
        notes = []
        if abs(speed / ref.speed_rpm - 1.0) > o.speed_tol_rel:
            notes.append(f"reference cylinders re-run at {speed:.1f} rpm (reference {ref.speed_rpm:.1f} rpm)")
            self._rebase(ref, speed)
        cm = ref.crank_model
        fo = self._fit_options()
        meas = self._measurement(cfg_id, item.smoothing_lambda)
        om = np.asarray(item.omega_rad_s, dtype=float)
        # the measured mean load torque as in the full fit (segment.fit_fired): one more row
        t_meas = fired_load_torque_nm(item.op if o.measured_load_torque else None, "misfire_excluded" in item.flags)
        tw = torque_weight(t_meas, item.noise_rad_s, float(getattr(meas, "lam", 0.0) or 0.0))
        if (ref.jac_t is not None) != bool(tw):
            self.last_refusal = "the reference fit and this block differ in the load torque they hold (measured/balanced)"
            return None

        def crank(P):
            c = simulate_crank(cm, P, speed, friction_model=fo.friction_model, friction_scales=fo.friction_scales)
            return meas(c.omega_rad_s), float(c.load_torque_nm)

        def rows(r, rt):
            """The weighted residual: the trace's rows and the load torque's (when held)."""
            return np.concatenate([sw * r, [tw * rt]]) if tw else sw * r

        sw = np.sqrt(self._weights(cfg_id))
        Jw = ref.jac * sw[:, None]
        if tw:
            Jw = np.vstack([Jw, tw * ref.jac_t[None, :]])
        n = cfg_id.engine.cylinders
        layout = ParamLayout(n)
        limit = o.residual_growth * max(ref.residual_rms, float(item.noise_rad_s))

        bounded = o.reuse_active_bounds

        def step(r, rt, xb):
            """Gauss-Newton step from xb: least squares, or (``reuse_active_bounds``) the same
            within the box (bounded-variable least squares: what the LM's projected steps
            solve once the active set has settled)."""
            if not bounded:
                return np.linalg.lstsq(Jw, rows(r, rt), rcond=None)[0]
            from scipy.optimize import lsq_linear

            lb, ub = np.minimum(ref.lo - xb, 0.0), np.maximum(ref.hi - xb, 0.0)
            return lsq_linear(Jw, rows(r, rt), bounds=(lb, ub), method="bvls").x

        def t_lin(rt, dx):
            return rt - float(ref.jac_t @ dx) if tw else 0.0

        def on_bounds(x) -> np.ndarray:
            eps = 1e-9 * np.maximum(np.abs(ref.lo), np.abs(ref.hi))
            return np.where(x <= ref.lo + eps, -1, np.where(x >= ref.hi - eps, 1, 0))

        active_ref = on_bounds(ref.x)

        def refusal(x, rms) -> str | None:
            if not np.all(np.isfinite(x)):
                return "non-finite step"
            rel = float((np.abs(x - ref.x) / np.maximum(np.abs(ref.x), 1e-12)).max())
            if rel > o.trust_rel:
                return f"step {100 * rel:.1f} % from the reference > trust region {100 * o.trust_rel:.0f} %"
            if not bounded and not (np.all(x > ref.lo) and np.all(x < ref.hi)):
                return "step reaches a bound"
            if bounded and not np.array_equal(on_bounds(x), active_ref):
                # the box is kept by the step itself; the linearisation about the reference
                # holds for its active set, where that changes the full fit's answer was not a
                # step's (foreign_01: 0.7 standard errors away, at a higher residual)
                return "the step changes which parameters are on their bounds"
            if rms > limit:
                return f"predicted residual {rms:.2e} rad/s > {limit:.2e}"
            return None

        # Gauss-Newton step from the reference point (linear model about x_ref)
        om0, t0 = crank(ref.pressures)
        r0, rt0 = om - om0, (t_meas - t0 if tw else 0.0)
        dx = step(r0, rt0, ref.x)
        x = np.clip(ref.x + dx, ref.lo, ref.hi) if bounded else ref.x + dx
        r_lin = r0 - ref.jac @ (x - ref.x)
        rt_lin = t_lin(rt0, x - ref.x)
        rms = float(np.sqrt(np.mean(r_lin ** 2)))
        why = refusal(x, rms)
        if why is not None:
            self.last_refusal = why
            return None
        base_x, imep_base, mfb_base = ref.x, ref.imep_pa, ref.mfb50_deg
        for _ in range(o.refine_steps):
            # exact residual at x (cylinders re-run from the reference IVC states), one more step
            runs = [ref.model.jac_models[k].run(p.inputs(ref.model.op), ivc_state=ref.ivc_states[k])
                    for k, p in enumerate(layout.from_vector(x))]
            P1 = np.vstack([r.pressure_pa for r in runs])
            om1, t1 = crank(P1)
            r1, rt1 = om - om1, (t_meas - t1 if tw else 0.0)
            dx1 = step(r1, rt1, x)
            x1 = np.clip(x + dx1, ref.lo, ref.hi) if bounded else x + dx1
            r_lin1 = r1 - ref.jac @ (x1 - x)
            rt_lin1 = t_lin(rt1, x1 - x)
            rms1 = float(np.sqrt(np.mean(r_lin1 ** 2)))
            why = refusal(x1, rms1)
            if why is not None:
                self.last_refusal = why + " (after refinement)"
                return None
            base_x = x
            imep_base = np.array([r.imep_net_pa for r in runs])
            mfb_base = np.array([r.mfb50_deg_atdc for r in runs])
            x, r_lin, rt_lin, rms = x1, r_lin1, rt_lin1, rms1
        dx = x - base_x
        npar = x.size
        dof = max(Jw.shape[0] - npar, 1)
        s2 = float(np.sum(rows(r_lin, rt_lin) ** 2)) / dof
        try:
            cov = np.linalg.pinv(Jw.T @ Jw) * s2
            se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        except np.linalg.LinAlgError:  # pragma: no cover
            se = np.full(npar, np.nan)
        d3 = np.array([p.as_array() for p in layout.from_vector(dx)])
        imep = imep_base + np.sum(ref.imep_grad * d3, axis=1)
        mfb = mfb_base + np.sum(ref.mfb50_grad * d3, axis=1)
        cyls = [CylinderResult(cylinder=k + 1, form_factor=float(p.form_factor), duration_deg=float(p.duration_deg),
                               cf_heat=float(p.cf_heat), imep_pa=float(imep[k]), mfb50_deg_atdc=float(mfb[k]),
                               form_factor_stderr=float(e.form_factor), duration_deg_stderr=float(e.duration_deg),
                               cf_heat_stderr=float(e.cf_heat),
                               compression_ratio=float(cfg_id.engine.compression_ratio))
                for k, (p, e) in enumerate(zip(layout.from_vector(x), layout.from_vector(se)))]
        ref.steps += 1
        self.reuse_steps += 1
        self.memory.count("reuse_steps")
        return base_result(item, omega_sim_rad_s=item.omega_rad_s - r_lin, residual_rad_s=r_lin,
                           residual_rms_rad_s=rms, cylinders=cyls,
                           compression_ratio=float(cfg_id.engine.compression_ratio), iterations=0,
                           model_evaluations=n * o.refine_steps, warm_start=True,
                           fit_wall_time_s=time.perf_counter() - t_start, warnings=notes,
                           load_torque_model="measured" if tw else "balanced")


# ------------------------------------------------------------------------------------ worker thread

def failed_result(item: WorkItem, exc: BaseException, where: str = "fit") -> BlockResult:
    cause = f"{type(exc).__name__}: {exc}"
    tb = traceback.extract_tb(exc.__traceback__)
    loc = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno} in {tb[-1].name})" if tb else ""
    return base_result(item, status="failed", error=f"{where} failed: {cause}{loc}")


class Worker:
    """One identification thread, supervised: see :meth:`check`.

    ``get()`` blocks for the next :class:`WorkItem` (None: stop). ``deliver(item, result,
    failure)`` is called in the worker thread with every result (``failure``: the exception
    text of a failed block, else None). ``make_identifier()`` builds a fresh
    :class:`Identifier`; it is called at start and after every failure (the restart).
    """

    def __init__(self, get: Callable[[], WorkItem | None], deliver: Callable[[WorkItem, BlockResult, str | None], None],
                 make_identifier: Callable[[], Identifier], name: str = "identify-worker",
                 before_identify: Callable[[WorkItem], object] | None = None):
        self._get = get
        self._before = before_identify
        self._deliver = deliver
        self._make = make_identifier
        self.name = name
        self._thread: threading.Thread | None = None
        self._stopping = False
        self.in_flight: WorkItem | None = None
        self.fit_started: float | None = None
        self.death: BaseException | None = None
        self.failures = 0
        self.restarts = 0  # after an exception in a fit (same thread, fresh identifier)
        self.deaths = 0    # the thread itself died (supervisor restarted it)
        self.done = 0
        self.identifier: Identifier | None = None
        self.busy_s = 0.0
        self._lock = threading.Lock()
        self._check_lock = threading.RLock()

    def start(self) -> "Worker":
        if self._thread is not None and self._thread.is_alive():
            return self
        self.death = None
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - a killed worker: recorded, handled by check()
            self.death = exc

    def _loop(self) -> None:
        ident = self.identifier = self._make()
        while True:
            item = self._get()
            if item is None:
                return
            self.in_flight, self.fit_started = item, time.perf_counter()
            failure = None
            try:
                if self._before is not None:
                    self._before(item)
                res = ident.identify(item)
            except Exception as exc:  # noqa: BLE001 - any fit failure becomes a failed block
                res = failed_result(item, exc)
                failure = res.error
                with self._lock:
                    self.failures += 1
                    self.restarts += 1
                ident = self.identifier = self._make()  # restart from the session memory
            with self._lock:
                self.busy_s += time.perf_counter() - self.fit_started
                self.in_flight, self.fit_started = None, None
                self.done += 1
            self._deliver(item, res, failure)

    def check(self, restart: bool = True) -> BlockResult | None:
        """Supervisor: if the thread died, report its block in flight as failed and (unless
        stopping or ``restart=False``) start a new thread. Returns the failed result delivered."""
        if self._thread is None or self._thread.is_alive():
            return None
        with self._check_lock:  # the node's helper threads may call this too
            if self._thread.is_alive():
                return None
            return self._handle_death(restart)

    def _handle_death(self, restart: bool) -> BlockResult | None:
        if self.death is None and self.in_flight is None:
            # ended normally (queue closed): nothing to report
            if restart and not self._stopping:
                self.start()
            return None
        item, death = self.in_flight, self.death
        self.in_flight, self.fit_started, self.death = None, None, None
        with self._lock:
            self.deaths += 1
        res = None
        if item is not None:
            exc = death if death is not None else RuntimeError("worker thread ended unexpectedly")
            res = failed_result(item, exc, where="worker died during the fit;")
            with self._lock:
                self.failures += 1
                self.done += 1
            self._deliver(item, res, res.error)
        if restart and not self._stopping:
            self.start()
        return res

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the thread to end (the queue must hand it None); True if it ended."""
        self._stopping = True
        if self._thread is None:
            return True
        self._thread.join(timeout_s)
        return not self._thread.is_alive()


__all__ = ["IdentifyOptions", "WorkItem", "Identifier", "SessionMemory", "Worker", "WorkerKilled", "WorkerError",
           "failed_result", "inputs_for", "wheel_reference_ripple", "STRATEGIES"]
