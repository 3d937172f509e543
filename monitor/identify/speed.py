"""Identification from the instantaneous crank speed (the method of the seed paper).

Objective (paper eq. 16): F(X) = sum_i w_i (omega_meas,i - omega_sim,i(X))^2 over the
720 one-degree samples of an averaged cycle, X = per-cylinder (form factor m_k,
combustion duration, CF_alpha_w) or with a CF_alpha_w shared by all cylinders.

The forward model is the periodic two-zone cycle of each cylinder (``CycleModel``,
warm-started from its previous IVC state) followed by the crank dynamics at the measured
mean speed (``simulate_crank``; the load torque balancing the cycle). Structure used:
a change of cylinder k's parameters only re-simulates cylinder k, so the Jacobian
costs one cylinder run (plus one crank solve, ~1 ms) per parameter instead of a full
engine simulation. Start values and bounds come from the correlations (Bonatesta,
Lindstrom) unless given: m, duration and CF +-40 % (the paper: duration +-10 %; see
``DEFAULT_REL_BOUNDS``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs
from ..errors import MonitorError
from ..model import PARAMS, CombustionParams, EngineModel, ParamLayout, cycle_mean_speed_rpm
from .lm import FitResult, fit
from .pressure import fired_start_values
TORQUE_SIGMA_REL = 0.0025  # dynamometer torque: a class-0.1 torque flange with margin
TORQUE_SIGMA_MIN_NM = 0.2


class SpeedFitError(MonitorError):
    """A measured trace or fit setting the speed fit cannot use."""


def torque_sigma_nm(torque_nm: float | None) -> float | None:
    """Uncertainty of a measured (dynamometer) mean torque, None when it was not measured."""
    return None if torque_nm is None else max(TORQUE_SIGMA_MIN_NM, TORQUE_SIGMA_REL * abs(torque_nm))


def smoothed_trace_dof(smoothing_lambda: float) -> float:
    """Independent values in a 720-point trace smoothed with ``smoothing_lambda`` (the
    smoothing spline's effective degrees of freedom; 720 unsmoothed)."""
    from ..signal.smoothing import _weights, penalty_eigenvalues

    lam = max(float(smoothing_lambda), 0.0)
    return float(np.sum(_weights(720) / (1.0 + lam * penalty_eigenvalues(720, 1.0)))) if lam > 0 else 720.0
# the box around the correlations' start values: the paper's m and CF +-40 %; its duration
# +-10 % pinned every fit on data the model did not make (Lindstrom gives 86 deg at 2800 rpm WOT
# where the foreign bench burns in 61: measured, MFB50 3.3-3.8 deg late on its bound), so the
# duration gets the same +-40 % (foreign bench, identify: MFB50 within +-3 deg instead of +1..+5)
DEFAULT_REL_BOUNDS = {"form_factor": 0.4, "duration_deg": 0.4, "cf_heat": 0.4}


@dataclass(frozen=True)
class SpeedFitOptions:
    share_cf: bool = False
    rel_bounds: dict = field(default_factory=lambda: dict(DEFAULT_REL_BOUNDS))
    weights: str = "uniform"  # "uniform" | "combustion" (windows -30..90 deg ATDC of each cylinder x4)
    friction_model: str = "detailed"
    friction_scales: dict | None = None
    fd_rel_step: float = 1e-3
    max_nfev: int = 40
    model_tol_rel: float = 1e-8
    method: str = "lm"
    # Jacobian columns from the closed part only (IVC..EVO from the base IVC state, gas
    # exchange spliced from the base cycle): ~10x cheaper, misses the weak dependence of
    # the IVC state on the parameters; the residual itself always uses the full model.
    fast_jacobian: bool = False
    # periodic-state tolerance of the finite-difference runs (they start from the base
    # point's converged IVC state); its error enters the Jacobian as tol / fd_rel_step
    jacobian_model_tol_rel: float = 1e-6
    # warm start with a previous Jacobian (``fit_speed(..., jacobian=J)``): the LM steps
    # use one-cycle residuals (one sweep of the periodic iteration per cylinder from its
    # latest IVC state); the result is then confirmed with the full periodic model and a
    # fresh Jacobian (``warm_sweeps=False``: every residual is the full periodic model)
    warm_sweeps: bool = True
    # warm start: stop when the next step would move every parameter by less than this
    # fraction of its standard error (None: the usual ftol/xtol rules only)
    warm_stop_stderr: float | None = 0.02
    # revolution orders of a wheel error fitted with the combustion parameters (cos and sin
    # amplitude of the relative speed error each): the orders the wheel learning left out
    # (``segment.FIRED_UNLEARNED_ORDERS`` when learned while firing). Their covariance with
    # the combustion parameters is in the standard errors.
    wheel_orders: tuple[int, ...] = ()
    # bound of each wheel coefficient: a tooth-position error of this amplitude [deg] at
    # that order (relative speed error q x amplitude in rad)
    wheel_max_deg: float = 0.2
    # revolution orders of the wheel error left uncorrected and not fitted (learned while
    # firing, ``segment.FIRED_UNLEARNED_ORDERS``): a normal wheel's error there, of
    # ``wheel_order_sigma_deg`` per cos/sin coefficient (0.04 deg rms tooth error spread
    # over the 29 orders of a 60-2 wheel: 0.04 / sqrt(29)), is propagated through the fit into
    # ``<param>_stderr_wheel`` and the total ``mfb50_deg_atdc_stderr``
    unlearned_wheel_orders: tuple[int, ...] = ()
    wheel_order_sigma_deg: float = 0.0074

    def engine_model(self, cfg: EngineConfig, op: CycleInputs) -> EngineModel:
        """The forward model these options fit with."""
        return EngineModel(cfg, op, tol_rel=self.model_tol_rel, jacobian_tol_rel=self.jacobian_model_tol_rel,
                           friction_model=self.friction_model, friction_scales=self.friction_scales)



@dataclass
class SpeedFit:
    cylinders: list[dict]
    fit: FitResult
    omega_sim_rad_s: np.ndarray
    residual_rad_s: np.ndarray
    residual_rms_rad_s: float
    cylinder_results: list
    crank: object
    options: SpeedFitOptions
    wheel: list = field(default_factory=list)  # the wheel orders fitted with the combustion
    load_torque: dict = field(default_factory=dict)  # which load torque the fit used

    def to_json(self) -> dict:
        return {"cylinders": self.cylinders, "residual_rms_rad_s": self.residual_rms_rad_s,
                "wheel_orders_fitted": self.wheel, "load_torque": self.load_torque,
                "iterations": self.fit.iterations, "model_evaluations": self.fit.model_evaluations,
                "wall_time_s": self.fit.wall_time_s, "active_bounds": self.fit.active_bounds,
                "success": self.fit.success}


def combustion_weights(cfg: EngineConfig, emphasis: float = 4.0) -> np.ndarray:
    """Weights on the 720-point crank-angle grid: ``emphasis`` inside each cylinder's
    combustion window (-30..90 deg after its firing TDC), 1 elsewhere."""
    w = np.ones(720)
    ang = np.arange(720.0)
    for tdc in cfg.engine.firing_tdc_deg:
        rel = (ang - tdc + 360.0) % 720.0 - 360.0
        w[(rel > -30) & (rel < 90)] = emphasis
    return w


def torque_weight(load_torque_nm: float | None, noise_rad_s: float | None, smoothing_lambda: float) -> float:
    """Weight of the measured mean load torque's residual row beside a trace's rows (0: no
    row): its uncertainty (``torque_sigma_nm``) against the trace's noise per point, whose 720
    points hold only the smoothing spline's degrees of freedom."""
    if load_torque_nm is None or noise_rad_s is None or not noise_rad_s > 0:
        return 0.0
    return float(noise_rad_s) * np.sqrt(720.0 / smoothed_trace_dof(smoothing_lambda)) / torque_sigma_nm(load_torque_nm)


def fit_speed(cfg: EngineConfig, omega_meas_rad_s: np.ndarray, op: CycleInputs, *,
              start: Sequence[dict] | dict | None = None, reference: dict | None = None,
              options: SpeedFitOptions | None = None, weights: np.ndarray | None = None,
              model: EngineModel | None = None, measurement=None,
              jacobian: np.ndarray | None = None, load_torque_nm: float | None = None,
              noise_rad_s: float | None = None) -> SpeedFit:
    """Fit per-cylinder m, duration and CF_alpha_w to a measured averaged cycle omega(phi).

    ``op``: the operating point (speed = mean of the measured trace is used, ignition,
    lambda, intake state). ``start``: per-cylinder dicts of start values (warm start) or
    one dict for all; default from the correlations. Bounds are relative to the
    reference values (default: the correlations at this operating point; ``reference``
    overrides some or all of form_factor / duration_deg / cf_heat), not to a warm start,
    so a warm start cannot walk the bounds. ``measurement``: a callable applied to every
    simulated trace before comparison (``MeasurementOperator``: what the signal chain would
    report for it); None compares the model's 1-deg samples directly. ``jacobian``: the
    Jacobian of a previous fit (``SpeedFit.fit.jacobian``) for a warm start: Broyden-updated
    instead of recomputed while it keeps working.

    ``load_torque_nm``: the measured mean load torque (the paper's equation of motion uses
    it). With ``noise_rad_s`` (the trace's noise per point) it is one more residual: the
    model's balancing load torque against it, weighted by its uncertainty
    (``torque_sigma_nm``) against the trace's noise (whose 720 points hold only the
    smoothing spline's degrees of freedom: ``measurement.lam``). The trace itself is
    compared in its periodic steady state either way.
    """
    t0 = time.perf_counter()
    o = options or SpeedFitOptions()
    om = np.asarray(omega_meas_rad_s, dtype=float)
    if om.shape != (720,) or not np.all(np.isfinite(om)) or np.any(om <= 0):
        raise SpeedFitError("omega_meas_rad_s must be 720 finite positive samples (1 deg grid)")
    n = cfg.engine.cylinders
    speed = cycle_mean_speed_rpm(om)
    op = replace(op, speed_rpm=speed)
    sm = model if model is not None and model.op == op else o.engine_model(cfg, op)
    m0, d0 = fired_start_values(cfg, replace(op, form_factor=None, duration_deg=None))
    ref = {"form_factor": m0, "duration_deg": d0, "cf_heat": 1.0, **(reference or {})}
    if start is None:
        starts = [dict(ref)] * n
    elif isinstance(start, dict):
        starts = [dict(ref, **start)] * n
    else:
        starts = [dict(ref, **s) for s in start]
        if len(starts) != n:
            raise SpeedFitError(f"start needs {n} per-cylinder dicts, got {len(starts)}")
    rb = {**DEFAULT_REL_BOUNDS, **o.rel_bounds}
    layout = ParamLayout(n, o.share_cf)
    names = layout.names
    x0 = list(layout.to_vector([CombustionParams.from_dict(s) for s in starts]))
    lo = list(layout.uniform({p: ref[p] * (1 - rb[p]) for p in PARAMS}))
    hi = list(layout.uniform({p: ref[p] * (1 + rb[p]) for p in PARAMS}))
    n_comb = len(names)
    orders = tuple(int(q) for q in o.wheel_orders)
    phi = np.radians(np.arange(720.0))
    basis = np.empty((720, 2 * len(orders)))
    for i, q in enumerate(orders):
        if q < 1:
            raise SpeedFitError(f"wheel_orders must be revolution orders >= 1, got {q}")
        basis[:, 2 * i] = np.cos(q * phi)
        basis[:, 2 * i + 1] = np.sin(q * phi)
        amp = q * np.radians(o.wheel_max_deg)
        for c in ("cos", "sin"):
            names.append(f"wheel_{c}_{q}")
            x0.append(0.0)
            lo.append(-amp)
            hi.append(amp)
    x_scale = np.array([abs(v) if i < n_comb else hi[i] for i, v in enumerate(x0)])
    x0 = np.clip(np.array(x0), np.array(lo) + 1e-12, np.array(hi) - 1e-12)
    if weights is None:
        w = combustion_weights(cfg) if o.weights == "combustion" else np.ones(720)
    else:
        w = np.asarray(weights, dtype=float)
    sw = np.sqrt(w)

    meas = measurement if measurement is not None else (lambda v: v)
    torque_w = torque_weight(load_torque_nm, noise_rad_s, float(getattr(measurement, "lam", 0.0) or 0.0))

    def tail(crank_res) -> np.ndarray:
        """The measured mean load torque against the model's balancing one (0 or 1 rows)."""
        if not torque_w:
            return np.zeros(0)
        return np.array([torque_w * (float(load_torque_nm) - float(crank_res.load_torque_nm))])

    unpack = layout.from_vector

    def factor(x):
        """The measured trace's relative wheel error at the fitted orders (1 without)."""
        return 1.0 + basis @ x[n_comb:] if orders else 1.0

    def residual(x):
        if not torque_w:
            return sw * (om - meas(sm.omega(unpack(x))) * factor(x))
        c = sm.omega(unpack(x), return_all=True)
        return np.concatenate([sw * (om - meas(c.omega_rad_s) * factor(x)), tail(c)])

    def residual_sweep(x):
        per = unpack(x)
        if not torque_w:
            return sw * (om - meas(sm.omega_sweep(per)) * factor(x))
        res = [sm.cylinder_sweep(k, *p) for k, p in enumerate(per)]
        c = sm.crank(np.vstack([r.pressure_pa for r in res]), res)
        return np.concatenate([sw * (om - meas(c.omega_rad_s) * factor(x)), tail(c)])

    def jac(x, r, sweep=False):
        """Structured forward-difference Jacobian about the periodic model at x. ``sweep``:
        ``r`` may be a one-sweep residual, so the base omega is recomputed here. The wheel
        columns are analytic."""
        per = unpack(x)
        base = [sm.cylinder(k, *p) for k, p in enumerate(per)]
        pr = np.vstack([b.pressure_pa for b in base])
        fx = factor(x)
        if torque_w or sweep:
            c0 = sm.crank(pr)
            om_base, t_base = meas(c0.omega_rad_s), float(c0.load_torque_nm)
        else:
            om_base = (om - r[:720] / np.where(sw > 0, sw, 1)) / fx
        col = sm.cylinder_pressure_closed if o.fast_jacobian else sm.cylinder_pressure_fd
        J = np.zeros((720 + (1 if torque_w else 0), x.size))
        for j in range(n_comb, x.size):
            J[:720, j] = -sw * om_base * basis[:, j - n_comb]
        for j in range(n_comb):
            h = o.fd_rel_step * max(abs(x[j]), 1e-6)
            if x[j] + h > hi_arr[j]:
                h = -h
            k, name = layout.entry(j)
            if k is None:  # the shared CF
                pr2 = np.vstack([col(k, *replace(p, cf_heat=p.cf_heat + h), base[k]) for k, p in enumerate(per)])
            else:
                pr2 = pr.copy()
                pr2[k] = col(k, *replace(per[k], **{name: getattr(per[k], name) + h}), base[k])
            c2 = sm.crank(pr2)
            J[:720, j] = -sw * (meas(c2.omega_rad_s) - om_base) * fx / h
            if torque_w:
                J[720, j] = -torque_w * (float(c2.load_torque_nm) - t_base) / h
        return J

    hi_arr = np.array(hi)
    n_runs0 = sm.n_cylinder_runs
    count = lambda: sm.n_cylinder_runs - n_runs0  # noqa: E731
    warm = jacobian is not None and np.shape(jacobian) == (720 + (1 if torque_w else 0), x0.size)
    if warm and o.warm_sweeps and o.method == "lm":
        fr = _fit_warm(residual_sweep, residual, lambda x, r: jac(x, r, sweep=True), x0, lo, hi, names, jacobian, o,
                       count, sm, unpack, x_scale)
    else:
        fr = fit(residual, x0, lo, hi, names, jac=jac, x_scale=x_scale, max_nfev=o.max_nfev,
                 count_model=count, method=o.method, jac0=jacobian if warm else None,
                 stderr_tol=o.warm_stop_stderr if warm and o.method == "lm" else None)
    per = unpack(fr.x)
    crank = sm.omega(per, return_all=True)
    cyl_res = [sm.cylinder(k, *p) for k, p in enumerate(per)]
    stderr = fr.stderr
    cyls = []
    for k in range(n):
        d = {"cylinder": k + 1}
        for p in PARAMS:
            d[p] = getattr(per[k], p)
            d[f"{p}_stderr"] = float(stderr[layout.index(k, p)])
        d["imep_pa"] = float(cyl_res[k].imep_net_pa)
        for f in (10, 50, 90):
            d[f"mfb{f}_deg_atdc"] = float(getattr(cyl_res[k], f"mfb{f}_deg_atdc"))
        d["burn_10_90_deg"] = d["mfb90_deg_atdc"] - d["mfb10_deg_atdc"]
        d["soc_deg_atdc"] = float(cyl_res[k].soc_deg_atdc)
        cyls.append(d)
    _wheel_uncertainty(cfg, cyls, fr, layout, o, sw, meas(crank.omega_rad_s) * factor(fr.x), phi)
    wheel_out = []
    for i, q in enumerate(orders):
        a, b = fr.x[n_comb + 2 * i], fr.x[n_comb + 2 * i + 1]
        sa, sb = stderr[n_comb + 2 * i], stderr[n_comb + 2 * i + 1]
        amp = float(np.hypot(a, b))
        # a tooth-position error e(phi) of amplitude A at order q gives a relative speed
        # error of amplitude q A (rad): report the angle
        wheel_out.append({"order": q, "cos_rel": float(a), "sin_rel": float(b), "cos_rel_stderr": float(sa),
                          "sin_rel_stderr": float(sb), "tooth_error_amplitude_deg": float(np.degrees(amp / q)),
                          "tooth_error_amplitude_stderr_deg": float(np.degrees(np.hypot(sa, sb) / np.sqrt(2) / q))})
    resid = om - meas(crank.omega_rad_s) * factor(fr.x)
    load_info = {"model": "measured" if torque_w else "balanced",
                 "measured_nm": None if load_torque_nm is None else float(load_torque_nm),
                 "model_balancing_nm": float(crank.load_torque_nm),
                 "sigma_nm": torque_sigma_nm(load_torque_nm) if torque_w else None}
    fr.wall_time_s = time.perf_counter() - t0
    return SpeedFit(cylinders=cyls, fit=fr, omega_sim_rad_s=crank.omega_rad_s, residual_rad_s=resid, wheel=wheel_out,
                    load_torque=load_info,
                    residual_rms_rad_s=float(np.sqrt(np.mean(resid**2))), cylinder_results=cyl_res, crank=crank,
                    options=o)


def _mfb50_gradient(cfg: EngineConfig, c: dict) -> np.ndarray:
    """d MFB50 / d (form factor, duration) of one cylinder's Wiebe law [deg per unit]."""
    from ..engine.combustion import burn_angle_deg

    a = cfg.model.wiebe_a
    f = lambda m, d: burn_angle_deg(0.5, c["soc_deg_atdc"], d, m, a)  # noqa: E731
    hm, hd = 1e-4 * c["form_factor"], 1e-4 * c["duration_deg"]
    return np.array([(f(c["form_factor"] + hm, c["duration_deg"]) - f(c["form_factor"] - hm, c["duration_deg"])) / (2 * hm),
                     (f(c["form_factor"], c["duration_deg"] + hd) - f(c["form_factor"], c["duration_deg"] - hd)) / (2 * hd)])


def _wheel_uncertainty(cfg: EngineConfig, cyls: list[dict], fr: FitResult, layout: ParamLayout,
                       o: SpeedFitOptions, sw: np.ndarray, om_fit: np.ndarray, phi: np.ndarray) -> None:
    """Standard errors of the combustion parameters and MFB50, in place in ``cyls``.

    Statistical: from the fit's Jacobian and residual (``<p>_stderr``). Wheel: a wheel error
    at ``o.unlearned_wheel_orders`` (left uncorrected) of ``o.wheel_order_sigma_deg`` per
    coefficient moves the least-squares optimum by dx = -(J^T J)^-1 J^T J_w w, J_w the
    trace's change per wheel coefficient (relative speed error q x angle): its covariance
    A Sigma_w A^T gives ``<p>_stderr_wheel``. ``mfb50_deg_atdc_stderr`` combines both through
    the Wiebe law's MFB50 gradient; ``wheel_limited`` is set when the wheel part dominates."""
    J = fr.jacobian
    cov = None
    if J is not None and np.shape(J)[0] >= 720:
        J = np.asarray(J, dtype=float)
        dof = max(J.shape[0] - J.shape[1], 1)
        try:
            cov = np.linalg.pinv(J.T @ J) * float(np.sum(np.asarray(fr.residual) ** 2)) / dof
        except (np.linalg.LinAlgError, TypeError):
            cov = None
    cov_w = None
    uw = tuple(int(q) for q in o.unlearned_wheel_orders)
    if uw and J is not None and cov is not None:
        cols, sig = [], []
        for q in uw:
            for fn in (np.cos, np.sin):
                cols.append(-sw * om_fit * fn(q * phi))
                sig.append(q * np.radians(o.wheel_order_sigma_deg))
        Jw = np.zeros((J.shape[0], len(cols)))
        Jw[:720] = np.vstack(cols).T
        A = -np.linalg.pinv(J) @ Jw
        cov_w = (A * np.square(sig)) @ A.T
    for c in cyls:
        k = c["cylinder"] - 1
        idx = [layout.index(k, p) for p in ("form_factor", "duration_deg")]
        g = _mfb50_gradient(cfg, c)
        if cov is not None:
            sub = cov[np.ix_(idx, idx)]
            c["mfb50_deg_atdc_stderr_fit"] = float(np.sqrt(max(g @ sub @ g, 0.0)))
        if cov_w is not None:
            for p in PARAMS:
                j = layout.index(k, p)
                c[f"{p}_stderr_wheel"] = float(np.sqrt(max(cov_w[j, j], 0.0)))
            subw = cov_w[np.ix_(idx, idx)]
            c["mfb50_deg_atdc_stderr_wheel"] = float(np.sqrt(max(g @ subw @ g, 0.0)))
        parts = [c.get("mfb50_deg_atdc_stderr_fit", 0.0), c.get("mfb50_deg_atdc_stderr_wheel", 0.0)]
        c["mfb50_deg_atdc_stderr"] = float(np.hypot(*parts))
        if uw:
            c["wheel_orders_unidentified"] = list(uw)
            c["wheel_limited"] = bool(parts[1] > parts[0])


def _fit_warm(residual_sweep, residual, jac_sweep, x0, lo, hi, names, jacobian, o: SpeedFitOptions, count,
              sm: EngineModel, unpack, x_scale=None) -> FitResult:
    """Warm start from a previous Jacobian. First LM with Broyden updates on one-sweep
    residuals (the periodic IVC iteration advances with the parameters: one cycle per
    cylinder and step from the predicted IVC state, instead of a converged periodic run
    at every trial point). Then, at that result, the full periodic model and a fresh
    finite-difference Jacobian, and LM again on the full periodic model from there
    (Broyden updates of the fresh Jacobian): this round usually stops at once, its
    stopping rules met by the exact residual and Jacobian. Another round (fresh Jacobian
    again) follows only if it moved by more than one standard error. The answer thus
    satisfies the stationarity condition of a cold fit, with the full periodic model."""
    t0 = time.perf_counter()
    x, J = np.asarray(x0, dtype=float), np.asarray(jacobian, dtype=float)
    scale = np.abs(x) if x_scale is None else np.asarray(x_scale, dtype=float)
    nfev = njev = iterations = 0
    history: list[dict] = []
    last_jac_x = []

    def jac(xx, r):
        last_jac_x.append(np.array(xx))
        return jac_sweep(xx, r)

    fr = None
    for rnd in range(4):
        fr = fit(residual_sweep if rnd == 0 else residual, x, lo, hi, names, jac=jac, x_scale=scale,
                 max_nfev=max(o.max_nfev - nfev, 2), method="lm", jac0=J, stderr_tol=o.warm_stop_stderr,
                 broyden_restart=True)
        nfev += fr.nfev
        njev += fr.njev
        iterations += fr.iterations
        history += fr.history
        if nfev >= o.max_nfev:
            break
        if rnd > 0 and (fr.nfev == 1 or np.max(np.abs(fr.x - x) / np.where(fr.stderr > 0, fr.stderr, np.inf)) < 1.0):
            break  # converged from an exact residual and a fresh Jacobian (or within a step of one)
        # a result on a bound can come back a rounding error outside it: the next round starts inside
        x = np.clip(fr.x, lo, hi)
        for k, p in enumerate(unpack(x)):  # the full periodic model at this point
            sm.cylinder(k, *p)
        if fr.njev and last_jac_x and np.array_equal(last_jac_x[-1], x):
            J = fr.jacobian  # the LM already recomputed the Jacobian at its result
        else:
            J = jac(x, None)
            njev += 1
    fr.x0 = np.asarray(x0, dtype=float)
    fr.nfev, fr.njev, fr.iterations, fr.history = nfev, njev, iterations, history
    fr.model_evaluations = count()
    fr.wall_time_s = time.perf_counter() - t0
    return fr
