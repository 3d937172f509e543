"""The assembled engine model (:class:`EngineModel`: the cylinders and the crank at one
operating point) and its parameters: per-cylinder combustion parameters and the one layout
of the flat vector the fits move.

:class:`CombustionParams` is one cylinder's Wiebe form factor, combustion duration and
heat-transfer factor. :class:`ParamLayout` is the only place that knows where they sit in a
fit's parameter vector: per cylinder in cylinder order (``form_factor_1, duration_deg_1,
cf_heat_1, form_factor_2, ...``), or with one CF shared by all cylinders at the end
(``share_cf``), or without CF (``params``: the diagnosis fits m and duration only). Further
fit parameters (wheel coefficients, ...) follow the ``size`` combustion entries.

Layer: above the physics (``monitor.engine``, ``monitor.dynamics``), below the estimators
(``monitor.identify``, ``monitor.diagnose``, ``monitor.worker``) and the virtual bench.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from .dynamics.crank import CrankModel, simulate_crank
from .dynamics.torque import DEFAULT_CRANKCASE_PRESSURE_PA
from .engine.config import EngineConfig
from .engine.cylinder import S_MU, S_TU, S_XR, CycleInputs, CycleModel, ModelOptions
from .engine.geometry import Geometry
from .errors import MonitorError

PARAMS = ("form_factor", "duration_deg", "cf_heat")
_IVC_IDX = [S_MU, S_TU, S_XR]  # the IVC state components the periodic iteration carries


def cycle_mean_speed_rpm(omega_rad_s: np.ndarray) -> float:
    """Mean speed of a 720-point (1 deg) cycle: 720 deg over the cycle time integral of dphi / omega."""
    om = np.asarray(omega_rad_s, dtype=float)
    return float(720.0 / np.sum(1.0 / om) * 30.0 / np.pi)


class ParamLayoutError(MonitorError):
    """A parameter vector or list that does not fit its layout."""


@dataclass(frozen=True)
class CombustionParams:
    """One cylinder's combustion: Wiebe form factor m [-], duration [deg], CF_alpha_w [-]."""

    form_factor: float
    duration_deg: float
    cf_heat: float = 1.0

    def __iter__(self):
        """m, duration, CF (``m, d, cf = params``; ``model.cylinder(k, *params)``)."""
        return iter((self.form_factor, self.duration_deg, self.cf_heat))

    def as_array(self) -> np.ndarray:
        return np.array([self.form_factor, self.duration_deg, self.cf_heat])

    def to_dict(self) -> dict:
        return {p: getattr(self, p) for p in PARAMS}

    @classmethod
    def from_dict(cls, d: dict) -> CombustionParams:
        return cls(*(d[p] for p in PARAMS))

    def inputs(self, op: CycleInputs) -> CycleInputs:
        """``op`` with these combustion parameters."""
        return replace(op, form_factor=self.form_factor, duration_deg=self.duration_deg, cf_heat=self.cf_heat)


@dataclass(frozen=True)
class ParamLayout:
    """Where each cylinder's combustion parameters sit in a flat fit vector."""

    n_cylinders: int
    share_cf: bool = False
    params: tuple[str, ...] = PARAMS  # the fitted ones (a subset of PARAMS, in PARAMS order)

    def __post_init__(self):
        if self.n_cylinders < 1 or any(p not in PARAMS for p in self.params):
            raise ParamLayoutError(f"bad parameter layout: {self.n_cylinders} cylinders, {self.params}")

    @property
    def per_cylinder(self) -> tuple[str, ...]:
        """The parameters each cylinder has its own entry for."""
        return tuple(p for p in self.params if not (self.share_cf and p == "cf_heat"))

    @property
    def shared(self) -> tuple[str, ...]:
        return ("cf_heat",) if self.share_cf and "cf_heat" in self.params else ()

    @property
    def size(self) -> int:
        return self.n_cylinders * len(self.per_cylinder) + len(self.shared)

    @property
    def names(self) -> list[str]:
        return [f"{p}_{k + 1}" for k in range(self.n_cylinders) for p in self.per_cylinder] + list(self.shared)

    def index(self, k: int, name: str) -> int:
        """Position of cylinder k's (0-based) parameter ``name``."""
        if name in self.shared:
            return self.n_cylinders * len(self.per_cylinder)
        return k * len(self.per_cylinder) + self.per_cylinder.index(name)

    def entry(self, j: int) -> tuple[int | None, str]:
        """(cylinder (0-based; None: shared by all), parameter) of entry j."""
        npk = len(self.per_cylinder)
        if j >= self.n_cylinders * npk:
            return None, self.shared[j - self.n_cylinders * npk]
        k, q = divmod(j, npk)
        return k, self.per_cylinder[q]

    def from_vector(self, x: Sequence[float], default: CombustionParams | None = None) -> list[CombustionParams]:
        """Per-cylinder parameters from the vector's first ``size`` entries; the parameters not
        in the layout from ``default`` (CF 1)."""
        if len(x) < self.size:
            raise ParamLayoutError(f"a vector of {len(x)} entries for a layout of {self.size}")
        base = default or CombustionParams(np.nan, np.nan)
        shared = {p: x[self.index(0, p)] for p in self.shared}
        return [replace(base, **{p: x[self.index(k, p)] for p in self.per_cylinder}, **shared)
                for k in range(self.n_cylinders)]

    def to_vector(self, cylinders: Sequence[CombustionParams]) -> np.ndarray:
        """The flat vector; a shared CF is the cylinders' mean."""
        if len(cylinders) != self.n_cylinders:
            raise ParamLayoutError(f"{self.n_cylinders} cylinders in the layout, got {len(cylinders)}")
        vals = [getattr(c, p) for c in cylinders for p in self.per_cylinder]
        vals += [float(np.mean([getattr(c, p) for c in cylinders])) for p in self.shared]
        return np.array(vals, dtype=float)

    def uniform(self, values: dict) -> np.ndarray:
        """The vector with the same value of each parameter in every cylinder (bounds)."""
        return np.array([values[p] for _ in range(self.n_cylinders) for p in self.per_cylinder]
                        + [values[p] for p in self.shared], dtype=float)


#: how a periodic run of :meth:`EngineModel.cylinder` (and :meth:`EngineModel.run`) starts
WARM_STARTS = ("predicted", "last", "cold")


class EngineModel:
    """The forward model "cylinders + crank" at one operating point: omega(per-cylinder
    :class:`CombustionParams`), with per-cylinder caches for structured Jacobians.

    It owns one periodic :class:`CycleModel` per cylinder (and the variants the Jacobians
    use: a looser periodic tolerance ``jacobian_tol_rel``, the closed part only, one cycle),
    the :class:`CrankModel`, and the warm-start state: the latest periodic IVC state of
    each cylinder and its first-order sensitivity to the parameters. The gas-property
    tables are one set for all of them (``build_gas_tables`` caches them per fuel and
    lambda). ``op``: the operating point (its speed is the crank's mean speed).

    Options (keyword only):

    ``options``
        The cycle model's :class:`ModelOptions` (default ``ModelOptions()``); ``tol_rel``,
        when given, replaces its periodic tolerance (the diagnosis runs at 1e-7, the
        sensitivity study at 1e-9, the speed fit at its ``model_tol_rel``).
    ``warm_start``
        Where a periodic run starts (:data:`WARM_STARTS`):

        * ``"predicted"`` (the fits): from the cylinder's latest periodic IVC state moved by
          its first-order sensitivity (:meth:`_predict`); the first run of a cylinder from the
          cycle model's own last state;
        * ``"last"``: from the cycle model's own last periodic state of the operating point
          (speed, intake pressure, lambda, fired), whatever parameters it had;
        * ``"cold"``: always from :meth:`cold_start`, the model's initial IVC guess, so that a
          result is a function of its inputs only (not of what ran before).

        A result differs between the three by the periodic tolerance at most.
    ``shared_cycle_model``
        One periodic :class:`CycleModel` for every cylinder (``models[k]`` is the same
        object), and one cache slot: a cylinder with the parameters of another gets that
        result, and with ``"last"`` the warm start carries from cylinder to cylinder (the
        diagnosis and the sensitivity study, whose cylinders are alike).
    ``friction_model``, ``friction_scales``
        The crank's friction (``simulate_crank``); :meth:`crank` takes scales per call.
    ``crank_mode``
        The label of the crank results (``"fired"``, ``"motored"``, ``"cranking"``);
        default ``"fired"`` for a fired ``op``, else ``"motored"``.
    ``crankcase_pressure_pa``
        The crankcase pressure the :class:`CrankModel` is built with (default 1e5 Pa).
    """

    def __init__(self, cfg: EngineConfig, op: CycleInputs, *, options: ModelOptions | None = None,
                 tol_rel: float | None = None, jacobian_tol_rel: float = 1e-6, friction_model: str = "detailed",
                 friction_scales: dict | None = None, warm_start: str = "predicted",
                 shared_cycle_model: bool = False, crank_mode: str | None = None,
                 crankcase_pressure_pa: float = DEFAULT_CRANKCASE_PRESSURE_PA):
        if warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {WARM_STARTS}, got {warm_start!r}")
        self.cfg = cfg
        self.op = op
        self.friction_model = friction_model
        self.friction_scales = friction_scales
        self.warm_start = warm_start
        self.shared_cycle_model = bool(shared_cycle_model)
        self.crank_mode = crank_mode or ("fired" if op.fired else "motored")
        mo = options or ModelOptions()
        if tol_rel is not None:
            mo = replace(mo, tol_rel=tol_rel)
        self.options = mo
        n = cfg.engine.cylinders
        self.models = [CycleModel(cfg, mo)] * n if self.shared_cycle_model else [CycleModel(cfg, mo) for _ in range(n)]
        self.jac_models = [CycleModel(cfg, replace(mo, tol_rel=jacobian_tol_rel)) for _ in range(n)]
        self.closed_models = [CycleModel(cfg, replace(mo, closed_only=True)) for _ in range(n)]
        self.sweep_models = [CycleModel(cfg, replace(mo, max_cycles=1)) for _ in range(n)]
        self.crank_model = CrankModel.build(cfg, crankcase_pressure_pa=crankcase_pressure_pa)
        self.n_cylinder_runs = 0
        self.n_cycles = 0  # simulated cylinder cycles (a periodic run counts all of its cycles)
        self._cache: dict[tuple, object] = {}
        # per cylinder: the latest estimate of the periodic IVC state, (parameters, state)
        self._state: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        # per cylinder: first-order sensitivity of the periodic IVC state (m_u, T_u, x_r)
        # to (m, duration, CF), from the finite-difference runs of the Jacobians
        self.ivc_sensitivity: dict[int, np.ndarray] = {}

    def inputs(self, params: CombustionParams | None = None, *, compression_ratio: float | None = None,
               combustion_efficiency: float | None = None, fired: bool | None = None) -> CycleInputs:
        """The operating point with these combustion parameters (None: the operating point's),
        compression ratio and combustion efficiency (None: the operating point's, which by
        default are the engine file's) and ignition (``fired``; None: the operating point's)."""
        inp = self.op if params is None else params.inputs(self.op)
        kw = {}
        if compression_ratio is not None:
            kw["compression_ratio"] = compression_ratio
        if combustion_efficiency is not None:
            kw["combustion_efficiency"] = combustion_efficiency
        if fired is not None:
            kw["fired"] = fired
        return replace(inp, **kw) if kw else inp

    def cold_start(self, k: int, inp: CycleInputs) -> np.ndarray:
        """The initial IVC state guess of ``inp`` (:meth:`CycleModel.initial_ivc_state`): where a
        history-independent periodic run starts."""
        inp.validate()
        model = self.models[k]
        return model.initial_ivc_state(inp, Geometry.from_config(self.cfg, inp.compression_ratio),
                                       model.tables(inp.lambda_))

    def run(self, k: int, inp: CycleInputs, *, start: np.ndarray | None = None):
        """The periodic cycle of cylinder k at the inputs ``inp``, not cached: from ``start``
        when given, else as ``warm_start`` says (``"cold"``: :meth:`cold_start`; otherwise the
        cycle model's own last periodic state of the operating point)."""
        if start is None and self.warm_start == "cold":
            start = self.cold_start(k, inp)
        self.n_cylinder_runs += 1
        r = self.models[k].run(inp, ivc_state=start)
        self.n_cycles += r.cycles
        return r

    def _slot(self, k: int) -> int:
        """The cache slot of cylinder k (one for all with ``shared_cycle_model``)."""
        return 0 if self.shared_cycle_model else k

    def _inputs(self, m: float, d: float, cf: float, cr: float | None = None, eta: float | None = None) -> CycleInputs:
        return self.inputs(CombustionParams(m, d, cf), compression_ratio=cr, combustion_efficiency=eta)

    def _store(self, key, r) -> None:
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = r

    def _predict(self, k: int, p: np.ndarray, p0: np.ndarray, y0: np.ndarray) -> np.ndarray:
        """IVC state at parameters p from the state y0 at p0 and the first-order sensitivity
        (y0 itself without a sensitivity or when the prediction leaves a sane range)."""
        y = np.array(y0, dtype=float)
        S = self.ivc_sensitivity.get(k)
        if S is not None:
            dy = S @ (p - p0)
            ref = np.array([y[S_MU], y[S_TU], 1.0])
            if np.all(np.abs(dy) < 0.05 * ref):
                y[_IVC_IDX] += dy
        return y

    def _learn(self, k: int, p: np.ndarray, base, y_new: np.ndarray) -> None:
        """Sensitivity column from a one-parameter finite-difference run started at ``base``."""
        dp = p - np.array([base.form_factor, base.duration_deg, base.cf_heat])
        nz = np.flatnonzero(dp)
        if nz.size == 1:
            S = self.ivc_sensitivity.setdefault(k, np.zeros((3, 3)))
            S[:, nz[0]] = (y_new[_IVC_IDX] - base.ivc_state[_IVC_IDX]) / dp[nz[0]]

    def cylinder(self, k: int, m: float, d: float, cf: float, *, compression_ratio: float | None = None,
                 combustion_efficiency: float | None = None):
        """Periodic (converged) cycle of cylinder k, cached by its parameters (and the
        compression ratio and combustion efficiency, None: the operating point's); with
        ``warm_start="predicted"`` the periodic iteration starts from the cylinder's latest IVC
        state, moved by the sensitivity to (m, duration, CF)."""
        cr, eta = compression_ratio, combustion_efficiency
        key = (self._slot(k), m, d, cf) if cr is None and eta is None else (self._slot(k), m, d, cf, cr, eta)
        p = np.array([m, d, cf])
        r = self._cache.get(key)
        if r is None:
            st = self._state.get(k) if self.warm_start == "predicted" else None
            y = self._predict(k, p, *st) if st is not None else None
            r = self.run(k, self._inputs(m, d, cf, cr, eta), start=y)
            self._store(key, r)
        self._state[k] = (p, r.ivc_state)
        return r

    def motored(self, k: int, *, compression_ratio: float | None = None, cf_heat: float | None = None):
        """Periodic cycle of cylinder k with the ignition off (the operating point's intake,
        speed and lambda), cached by the compression ratio and heat-transfer factor (None: the
        operating point's). Starts as ``warm_start`` says ("predicted": the cycle model's last
        motored state)."""
        key = ("motored", self._slot(k), compression_ratio, cf_heat)
        r = self._cache.get(key)
        if r is None:
            inp = self.inputs(compression_ratio=compression_ratio, fired=False)
            r = self.run(k, inp if cf_heat is None else replace(inp, cf_heat=cf_heat))
            self._store(key, r)
        return r

    def cylinder_sweep(self, k: int, m: float, d: float, cf: float):
        """One cycle of cylinder k from its predicted IVC state (one sweep of the periodic
        iteration): the trace errs by the error of the prediction (a fraction of a per
        cent of the parameter effect for steps of a few per cent); exact (and cached as
        the periodic result) when the start state already was periodic (``converged``)."""
        key = (self._slot(k), m, d, cf)
        r = self._cache.get(key)
        st = self._state.get(k)
        if r is not None or st is None:
            return self.cylinder(k, m, d, cf)
        p = np.array([m, d, cf])
        self.n_cylinder_runs += 1
        self.n_cycles += 1
        r = self.sweep_models[k].run(self._inputs(m, d, cf), ivc_state=self._predict(k, p, *st))
        self._state[k] = (p, r.ivc_state)  # one map iteration further than the start state
        if r.converged:
            self._store(key, r)
        return r

    def omega_sweep(self, per_cyl: Sequence[CombustionParams]) -> np.ndarray:
        """omega from one sweep per cylinder (see ``cylinder_sweep``)."""
        return self.crank(np.vstack([self.cylinder_sweep(k, *p).pressure_pa for k, p in enumerate(per_cyl)])).omega_rad_s

    def cylinder_pressure_closed(self, k: int, m: float, d: float, cf: float, base) -> np.ndarray:
        """Pressure with the closed part re-run from ``base``'s IVC state, the rest from ``base``."""
        self.n_cylinder_runs += 1
        self.n_cycles += 1
        r = self.closed_models[k].run(self._inputs(m, d, cf), ivc_state=base.ivc_state)
        return np.where(np.isfinite(r.pressure_pa), r.pressure_pa, base.pressure_pa)

    def cylinder_pressure_fd(self, k: int, m: float, d: float, cf: float, base) -> np.ndarray:
        """Periodic pressure for a finite-difference point, started from ``base``'s IVC state
        moved by the sensitivity (then usually periodic within the tolerance after one cycle)."""
        self.n_cylinder_runs += 1
        p = np.array([m, d, cf])
        p0 = np.array([base.form_factor, base.duration_deg, base.cf_heat])
        r = self.jac_models[k].run(self._inputs(m, d, cf), ivc_state=self._predict(k, p, p0, base.ivc_state))
        self.n_cycles += r.cycles
        if r.converged:
            self._learn(k, p, base, r.ivc_state)
        return r.pressure_pa

    def omega(self, per_cyl: Sequence[CombustionParams], *, return_all: bool = False):
        res = [self.cylinder(k, *p) for k, p in enumerate(per_cyl)]
        pr = np.vstack([r.pressure_pa for r in res])
        return self.crank(pr, res) if return_all else self.crank(pr, res).omega_rad_s

    def crank(self, pressures: np.ndarray, res=None, *, friction_scales: dict | None = None, mode: str | None = None,
              load_torque_nm: float | None = None, drive_torque_nm: float | None = None, tol: float = 1e-8,
              max_iter: int = 50):
        """The crank's periodic response (``simulate_crank``) to the cylinders' pressures
        (n_cyl, 720) at the operating point's mean speed. ``friction_scales``: {group: factor}
        for this call (None: the model's ``friction_scales``); ``mode``: the result's label
        (None: ``crank_mode``); ``load_torque_nm``/``drive_torque_nm``, ``tol``, ``max_iter``:
        as ``simulate_crank`` (default: the balancing load of the periodic steady state)."""
        return simulate_crank(self.crank_model, pressures, self.op.speed_rpm, friction_model=self.friction_model,
                              friction_scales=self.friction_scales if friction_scales is None else friction_scales,
                              mode=self.crank_mode if mode is None else mode, load_torque_nm=load_torque_nm,
                              drive_torque_nm=drive_torque_nm, tol=tol, max_iter=max_iter)
