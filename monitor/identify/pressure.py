"""Identification from in-cylinder pressure: the classic reference method.

Two stages, as on an indicating bench:

1. Motored cycles (ignition off) with the compression ratio known: the sensor offset
   (piezo sensors are not absolute) and the TDC phase error of the angle encoder are
   identified so that the measured compression/expansion matches the motored model.
   Model of the measurement: p_meas(a) = p_true(a + tdc_shift_deg) + offset_pa, with
   ``a`` the indicating system's angle (relative to its assumed firing TDC).
2. Fired cycles: Wiebe form factor, combustion duration, heat-transfer factor CF_alpha_w
   and the offset again (it drifts between records), the TDC shift held from stage 1.

The residual is taken over the closed part (IVC..EVO) of the cycle, where the model's
pressure depends on the parameters; weights are uniform in angle.

Unpegged traces (a raw piezo channel: the sensor offset is unknown, tens of bar on the TU/e
genset) are pegged first as a bench engineer would (:func:`polytropic_peg`, polytropic
pegging after Randolph 1990, SAE 900170): the offset's start and box centre come from a
p V^n = const fit of the measured compression stroke (``fit_pressure(...,
offset_start="polytropic")``); :func:`pegging_plan` decides from the trace itself whether
that is needed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

from ..engine.combustion import wiebe_start_values
from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs, CycleModel, ModelOptions
from ..engine.geometry import Geometry, volume_array
from ..errors import MonitorError
from .lm import FitResult, fit


@dataclass(frozen=True)
class PressureTrace:
    """Averaged measured pressure of one cylinder on an angle grid (indicating-system angles)."""

    angle_atdc_deg: np.ndarray
    pressure_pa: np.ndarray

    def __post_init__(self) -> None:
        a = np.asarray(self.angle_atdc_deg, dtype=float)
        p = np.asarray(self.pressure_pa, dtype=float)
        if a.shape != p.shape or a.ndim != 1 or a.size < 20:
            raise PressureFitError("pressure trace needs matching 1-D angle and pressure arrays (>= 20 points)")
        if not np.all(np.isfinite(p)):
            raise PressureFitError("pressure trace contains non-finite values")
        object.__setattr__(self, "angle_atdc_deg", a)
        object.__setattr__(self, "pressure_pa", p)


def _periodic_spline(pressure_720: np.ndarray) -> CubicSpline:
    ang = np.arange(721.0)
    return CubicSpline(ang, np.append(pressure_720, pressure_720[0]), bc_type="periodic")


def model_pressure_at(pressure_720: np.ndarray, angles_deg: np.ndarray) -> np.ndarray:
    """Model pressure (1-deg grid over 0..719 ATDC) evaluated at arbitrary angles."""
    return _periodic_spline(pressure_720)(np.mod(angles_deg, 720.0))


def closed_window(cfg: EngineConfig, angles_deg: np.ndarray, margin_deg: float = 2.0) -> np.ndarray:
    """Mask of angles inside IVC..EVO (in -360..360 ATDC terms), ``margin_deg`` inside."""
    a = np.where(angles_deg >= 360.0, angles_deg - 720.0, angles_deg)
    ivc = cfg.valves.intake_close_deg - 720.0
    evo = cfg.valves.exhaust_open_deg
    return (a > ivc + margin_deg) & (a < evo - margin_deg)


@dataclass
class MotoredCalibration:
    offset_pa: float
    tdc_shift_deg: float
    fit: FitResult


def calibrate_motored(cfg: EngineConfig, trace: PressureTrace, inputs: CycleInputs,
                      options: ModelOptions | None = None) -> MotoredCalibration:
    """Sensor offset and TDC phase shift from a motored trace (compression ratio known)."""
    model = CycleModel(cfg, options)
    res = model.run(replace(inputs, fired=False))
    spline = _periodic_spline(res.pressure_pa)
    mask = closed_window(cfg, np.mod(trace.angle_atdc_deg, 720.0))
    a = trace.angle_atdc_deg[mask]
    pm = trace.pressure_pa[mask]

    def residual(x):
        return (pm - (spline(np.mod(a + x[1], 720.0)) + x[0])) / 1e5

    off0 = float(np.median(trace.pressure_pa) - np.median(res.pressure_pa))
    r = fit(residual, [off0, 0.0], [off0 - 5e5, -5.0], [off0 + 5e5, 5.0], ["offset_pa", "tdc_shift_deg"],
            x_scale=[1e4, 0.1])
    return MotoredCalibration(offset_pa=r.x[0], tdc_shift_deg=r.x[1], fit=r)


def fired_start_values(cfg: EngineConfig, inputs: CycleInputs, residual_fraction: float = 0.05) -> tuple[float, float]:
    geom = Geometry.from_config(cfg, inputs.compression_ratio)
    return wiebe_start_values(inputs.speed_rpm, geom.mean_piston_speed_m_s(inputs.speed_rpm), inputs.ignition_deg_btdc,
                              residual_fraction, inputs.lambda_, cfg.model.bonatesta_residual_coeff,
                              inputs.form_factor, inputs.duration_deg)


@dataclass
class PressureFit:
    form_factor: float
    duration_deg: float
    cf_heat: float
    offset_pa: float
    tdc_shift_deg: float
    fit: FitResult
    model_pressure_pa: np.ndarray
    extra: dict = field(default_factory=dict)  # freed extra parameters (soc_deg_atdc, intake_pressure_pa, ...)
    model_result: object = None  # the cycle model's result at the fit (CycleResult: IMEP, peak, ...)
    #: how the offset was started: {"method", "start_pa", "box_pa": [lo, hi]} (+ the polytropic
    #: peg's exponent, window, rms for "polytropic")
    offset_start: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"form_factor": self.form_factor, "duration_deg": self.duration_deg, "cf_heat": self.cf_heat,
                "offset_pa": self.offset_pa, "tdc_shift_deg": self.tdc_shift_deg, **self.extra,
                "stderr": self.fit.stderrs, "residual_rms_pa": self.fit.residual_rms * 1e5,
                "iterations": self.fit.iterations, "wall_time_s": self.fit.wall_time_s,
                "active_bounds": dict(self.fit.active_bounds), "offset_start": dict(self.offset_start)}


class CalibrationError(MonitorError):
    """Input a calibration cannot use (what and why)."""


class PressureFitError(MonitorError):
    """A pressure trace or fit setting the pressure fit cannot use."""


def check_trace(angle_atdc_deg, pressure_v) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(angle_atdc_deg, dtype=np.float64)
    v = np.asarray(pressure_v, dtype=np.float64)
    if a.ndim != 1 or a.shape != v.shape or a.size < 100:
        raise CalibrationError(f"need matching 1-D angle and voltage arrays (>= 100 points), got {a.shape} / {v.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(v))):
        raise CalibrationError("angle or voltage contains non-finite values")
    if np.any(np.diff(a) <= 0):
        raise CalibrationError("angles must increase")
    return a, v


@dataclass(frozen=True)
class PolytropicFit:
    """v = C' V^-n + v_0 over a compression window: ``exponent`` n, ``offset_v`` v_0, rms in V."""

    exponent: float
    offset_v: float
    residual_rms_v: float
    points: int


def polytropic_fit(cfg: EngineConfig, angle_atdc_deg, pressure_v, *, tdc_shift_deg: float = 0.0,
                   window_deg: tuple[float, float] = (-100.0, -30.0),
                   exponent_bounds: tuple[float, float] = (1.0, 1.6), exponent: float | None = None,
                   compression_ratio: float | None = None) -> PolytropicFit:
    """Model-free offset of the compression stroke: p V^n = const (separable in (C', v_0) per n).

    ``tdc_shift_deg`` moves the volume to the true TDC (same sign convention as
    :func:`monitor.realengine.calibration.fit_motored_gain`). Needs only the geometry and the compression ratio
    (``compression_ratio``; default the engine file's). ``exponent``: n held at this value
    (then only (C', v_0) are fitted); None: n fitted inside ``exponent_bounds``. Works in the
    unit of ``pressure_v`` (V or Pa: ``offset_v`` and ``residual_rms_v`` are in that unit).
    """
    a, v = check_trace(angle_atdc_deg, pressure_v)
    m = (a >= window_deg[0]) & (a <= window_deg[1])
    if m.sum() < 20:
        raise CalibrationError(f"only {int(m.sum())} points in the compression window {window_deg}")
    if exponent is not None and not (math.isfinite(exponent) and exponent > 0):
        raise CalibrationError(f"exponent must be a positive number, got {exponent!r}")
    geom = Geometry.from_config(cfg, compression_ratio)
    vol = volume_array(np.radians(a[m] + tdc_shift_deg), geom)
    vm = v[m]

    def solve(n: float):
        x = np.stack([vol ** -n, np.ones_like(vol)], axis=1)
        coef, *_ = np.linalg.lstsq(x, vm, rcond=None)
        r = vm - x @ coef
        return coef, float(np.sqrt(np.mean(r * r)))

    if exponent is None:
        n = float(minimize_scalar(lambda n: solve(n)[1], bounds=exponent_bounds, method="bounded",
                                  options={"xatol": 1e-5}).x)
    else:
        n = float(exponent)
    (c1, v0), rms = solve(n)
    if not c1 > 0:
        raise CalibrationError("the compression window shows no pressure rise")
    return PolytropicFit(exponent=n, offset_v=float(v0), residual_rms_v=rms, points=int(m.sum()))


#: polytropic pegging window [deg ATDC]: the compression stroke about 100..40 deg before TDC
#: (Randolph 1990, SAE 900170), after intake valve closing and before combustion; clipped to
#: IVC + 10 deg and to the start of combustion - 5 deg where those are later / earlier
PEG_WINDOW_DEG = (-100.0, -40.0)
#: the fitted exponent's range; on a bound of it the fit is not trusted and n is held at
#: PEG_FALLBACK_EXPONENT (a motored/compression polytrope of a small SI engine, about 1.3)
PEG_EXPONENT_BOUNDS = (1.0, 1.6)
PEG_FALLBACK_EXPONENT = 1.3
#: intake BDC window [deg ATDC] where the pegged trace is read as the in-cylinder intake
#: pressure (the importer's --peg-pa window)
BDC_WINDOW_DEG = (-185.0, -175.0)
#: a trace counts as pegged when its polytropic offset is within this fraction of its pegged
#: intake-BDC pressure. On the cycle model's own (pegged) traces the constant-n line puts the
#: offset at -0.09 x the intake pressure (heat transfer and gamma(T) bend the compression
#: away from one polytrope; 0.4 and 1.0 bar, 1500 and 3000 rpm, genset and M202 files):
#: 0.25 leaves a factor 2.8 over that; a raw piezo channel is off by tens of bar (the genset:
#: 21-29 bar against 0.4-0.8 bar at BDC)
PEG_TOLERANCE = 0.25


@dataclass(frozen=True)
class PolytropicPeg:
    """Result of :func:`polytropic_peg`: ``offset_pa`` (measured - true), the exponent n and
    whether it was fitted, the line's rms misfit, the window used, and ``bdc_pressure_pa``:
    the pegged trace (measured - offset) at intake BDC."""

    offset_pa: float
    exponent: float
    exponent_fitted: bool
    residual_rms_pa: float
    points: int
    window_deg: tuple[float, float]
    bdc_pressure_pa: float

    def to_json(self) -> dict:
        return {"offset_pa": self.offset_pa, "exponent": self.exponent, "exponent_fitted": self.exponent_fitted,
                "residual_rms_pa": self.residual_rms_pa, "points": self.points,
                "window_deg_atdc": list(self.window_deg), "bdc_pressure_pa": self.bdc_pressure_pa}


def _soc_nominal(cfg: EngineConfig, inputs: CycleInputs) -> float:
    return inputs.soc_deg_atdc if inputs.soc_deg_atdc is not None else \
        -inputs.ignition_deg_btdc + cfg.model.ignition_delay_deg


def polytropic_peg(cfg: EngineConfig, trace: PressureTrace, *, tdc_shift_deg: float = 0.0,
                   compression_ratio: float | None = None, exponent: float | None = None,
                   soc_deg_atdc: float | None = None,
                   window_deg: tuple[float, float] = PEG_WINDOW_DEG) -> PolytropicPeg:
    """Polytropic pegging (Randolph 1990, SAE 900170) of a measured trace.

    Fits p_meas = C V^-n + offset over the compression stroke (``window_deg``, clipped to
    IVC + 10 deg and ``soc_deg_atdc`` - 5 deg; V at the true TDC: angle + ``tdc_shift_deg``, as
    in :func:`fit_pressure`), separable in (C, offset) for each n
    (:func:`polytropic_fit`). ``exponent`` None: n fitted in
    :data:`PEG_EXPONENT_BOUNDS` (held at :data:`PEG_FALLBACK_EXPONENT` when the fit ends on a
    bound of them); a number: n held there. Model-free: needs the geometry and the
    compression ratio only (``compression_ratio``, default the engine file's). Raises
    ValueError when the window holds fewer than 20 samples or shows no pressure rise.
    """
    ivc = cfg.valves.intake_close_deg - 720.0
    w0 = max(float(window_deg[0]), ivc + 10.0)
    w1 = float(window_deg[1]) if soc_deg_atdc is None else min(float(window_deg[1]), float(soc_deg_atdc) - 5.0)
    if not w1 - w0 >= 10.0:
        raise PressureFitError(f"no compression window for polytropic pegging: {w0:.1f}..{w1:.1f} deg ATDC "
                               f"(IVC {ivc:.1f}, start of combustion {soc_deg_atdc})")
    a = np.mod(trace.angle_atdc_deg, 720.0)
    a = np.where(a >= 360.0, a - 720.0, a)
    order = np.argsort(a, kind="stable")
    a, p = a[order], trace.pressure_pa[order]
    keep = np.concatenate([[True], np.diff(a) > 0])
    a, p = a[keep], p[keep]
    kw = dict(tdc_shift_deg=tdc_shift_deg, window_deg=(w0, w1), compression_ratio=compression_ratio)
    fitted = exponent is None
    if fitted:
        pf = polytropic_fit(cfg, a, p, exponent_bounds=PEG_EXPONENT_BOUNDS, **kw)
        lo, hi = PEG_EXPONENT_BOUNDS
        if min(pf.exponent - lo, hi - pf.exponent) < 1e-3 * (hi - lo):
            pf, fitted = polytropic_fit(cfg, a, p, exponent=PEG_FALLBACK_EXPONENT, **kw), False
    else:
        pf = polytropic_fit(cfg, a, p, exponent=float(exponent), **kw)
    bdc = (a >= BDC_WINDOW_DEG[0]) & (a <= BDC_WINDOW_DEG[1])
    p_bdc = float(np.mean(p[bdc]) - pf.offset_v) if bdc.any() else \
        float(np.interp(-180.0, a, p, period=720.0) - pf.offset_v)
    return PolytropicPeg(offset_pa=float(pf.offset_v), exponent=float(pf.exponent), exponent_fitted=fitted,
                         residual_rms_pa=float(pf.residual_rms_v), points=int(pf.points), window_deg=(w0, w1),
                         bdc_pressure_pa=p_bdc)


def pegging_plan(cfg: EngineConfig, trace: PressureTrace, inputs: CycleInputs, *, tdc_shift_deg: float = 0.0,
                 intake_known: bool = True) -> tuple[CycleInputs, str, dict]:
    """Decide how :func:`fit_pressure` starts the sensor offset: ``(inputs, offset_start, info)``.

    How a recording's pressure is known to be unpegged: from the trace itself, not from an
    import flag. A recording carries no record of how its pressure was conditioned (the
    DAQ importer's ``--peg-pa`` is not written into it, and recordings from other indicating
    systems say nothing either), while the compression stroke always tells: pegged, the
    polytropic line of the compression (:func:`polytropic_peg`) has an offset near zero
    (within :data:`PEG_TOLERANCE` x the pegged intake-BDC pressure); a raw piezo channel's
    is tens of bar. Pegged (or the check impossible: too few compression samples):
    ``"zero"``, as before. Unpegged: ``"polytropic"``, and when the recording does not
    give the intake pressure (``intake_known`` False: the operating point has none, so the
    cycle model would assume 1 bar), the model's intake pressure is the pegged trace's
    level at intake BDC (pegging at BDC read the other way round: a throttled engine without
    a manifold sensor; the genset runs 0.4-0.8 bar), clipped to what the cycle model accepts.
    ``info``: the decision and the peg, for the output.
    """
    try:
        peg = polytropic_peg(cfg, trace, tdc_shift_deg=tdc_shift_deg, compression_ratio=inputs.compression_ratio,
                             soc_deg_atdc=_soc_nominal(cfg, inputs))
    except ValueError as exc:
        return inputs, "zero", {"pegged": None, "offset_start": "zero", "why": f"no polytropic check: {exc}"}
    tol = PEG_TOLERANCE * peg.bdc_pressure_pa
    pegged = bool(peg.bdc_pressure_pa > 0 and abs(peg.offset_pa) <= tol)
    info = {"pegged": pegged, "offset_start": "zero" if pegged else "polytropic", "tolerance_pa": tol,
            "polytropic": peg.to_json()}
    if pegged:
        return inputs, "zero", info
    if not intake_known:
        lo, hi = _EXTRA_LIMITS["intake_pressure_pa"]
        pin = float(np.clip(peg.bdc_pressure_pa, lo, hi))
        inputs = replace(inputs, intake_pressure_pa=pin)
        info["intake_pressure_pa"] = pin
        info["intake_pressure_from"] = "the pegged trace at intake BDC (the recording gives none)"
    return inputs, "polytropic", info


#: parameters ``fit_pressure`` can free beside the four of the reference method, with the
#: half-width of their default box around the start value: the start of combustion (when the
#: spark timing is not known, e.g. a magneto-ignition engine) and the intake pressure (when
#: the manifold pressure is not measured: the compression line fixes the trapped mass), the
#: compression ratio (a check of the declared one; relative half-width).
EXTRA_PRESSURE_PARAMS = {"soc_deg_atdc": 15.0, "intake_pressure_pa": 0.5, "compression_ratio": 0.15}
# what CycleInputs accepts for the relative extras (their boxes are clipped to it)
_EXTRA_LIMITS = {"intake_pressure_pa": (1.5e4, 3.9e5), "compression_ratio": (4.0, 20.0)}


def fit_pressure(cfg: EngineConfig, trace: PressureTrace, inputs: CycleInputs, *, tdc_shift_deg: float = 0.0,
                 options: ModelOptions | None = None, start: dict | None = None,
                 rel_bounds: dict | None = None, free: tuple[str, ...] = (),
                 offset_start: str = "zero", offset_box_pa: float = 5e5,
                 polytropic_exponent: float | None = None) -> PressureFit:
    """Wiebe m, duration, CF_alpha_w and sensor offset from a fired pressure trace.

    ``free``: further parameters from :data:`EXTRA_PRESSURE_PARAMS` (start of combustion
    [deg ATDC], box +-15 deg; intake pressure [Pa], box +-50 %; compression ratio, +-15 %), started at ``inputs``' values
    (SOC: ignition + delay when ``inputs.soc_deg_atdc`` is None). ``offset_start``: "zero"
    (a pegged or nearly pegged trace), "median" (an unpegged sensor: start at the median
    difference between the measured and the start model's pressure) or "polytropic" (an
    unpegged sensor, pegged as on a bench: the offset of a p V^n = const line through the
    measured compression stroke, :func:`polytropic_peg` after Randolph 1990, SAE 900170;
    model-free, so a wrong intake pressure or heat transfer in the start model does not
    move it; ``polytropic_exponent`` holds n, None fits it); the offset's box is
    +-``offset_box_pa`` around its start. :func:`pegging_plan` chooses between "zero" and
    "polytropic" from the trace. The start and box are in the result's ``offset_start``.
    """
    bad = [f for f in free if f not in EXTRA_PRESSURE_PARAMS]
    if bad:
        raise PressureFitError(f"fit_pressure cannot free {bad}; choose from {sorted(EXTRA_PRESSURE_PARAMS)}")
    if offset_start not in ("zero", "median", "polytropic"):
        raise PressureFitError(f"offset_start must be 'zero', 'median' or 'polytropic', got {offset_start!r}")
    model = CycleModel(cfg, options or ModelOptions(tol_rel=1e-7))
    m0, d0 = fired_start_values(cfg, inputs)
    start = dict(start or {})
    ang = np.mod(trace.angle_atdc_deg + tdc_shift_deg, 720.0)
    mask = closed_window(cfg, ang)
    a = ang[mask]
    pm = trace.pressure_pa[mask]
    off0 = 0.0
    if offset_start == "median" and "offset_pa" not in start:
        at_start = {k: start[k] for k in ("cf_heat", *EXTRA_PRESSURE_PARAMS) if k in start}
        p_start = model.run(replace(inputs, form_factor=start.get("form_factor", m0),
                                    duration_deg=start.get("duration_deg", d0), **at_start)).pressure_pa
        off0 = float(np.median(pm - model_pressure_at(p_start, a)))
    start_info: dict = {"method": "given" if "offset_pa" in start else offset_start}
    if offset_start == "polytropic" and "offset_pa" not in start:
        cr = start.get("compression_ratio", inputs.compression_ratio)
        peg = polytropic_peg(cfg, trace, tdc_shift_deg=tdc_shift_deg, compression_ratio=cr,
                             exponent=polytropic_exponent, soc_deg_atdc=start.get("soc_deg_atdc", _soc_nominal(cfg, inputs)))
        off0 = peg.offset_pa
        start_info["polytropic"] = peg.to_json()
    names = ["form_factor", "duration_deg", "cf_heat", "offset_pa"]
    x0 = [start.get("form_factor", m0), start.get("duration_deg", d0), start.get("cf_heat", 1.0),
          start.get("offset_pa", off0)]
    rb = {"form_factor": 0.4, "duration_deg": 0.1, "cf_heat": 0.4, **(rel_bounds or {})}
    if not offset_box_pa > 0:
        raise PressureFitError(f"offset_box_pa must be > 0, got {offset_box_pa!r}")
    ob = float(offset_box_pa)
    start_info |= {"start_pa": float(x0[3]), "box_pa": [float(x0[3] - ob), float(x0[3] + ob)]}
    lo = [x0[0] * (1 - rb["form_factor"]), x0[1] * (1 - rb["duration_deg"]), x0[2] * (1 - rb["cf_heat"]), x0[3] - ob]
    hi = [x0[0] * (1 + rb["form_factor"]), x0[1] * (1 + rb["duration_deg"]), x0[2] * (1 + rb["cf_heat"]), x0[3] + ob]
    scale = [x0[0], x0[1], x0[2], 1e4]
    soc_nominal = _soc_nominal(cfg, inputs)
    nominal = {"soc_deg_atdc": soc_nominal, "intake_pressure_pa": inputs.intake_pressure_pa,
               "compression_ratio": inputs.compression_ratio or cfg.engine.compression_ratio}
    for f in free:
        v = start.get(f, nominal[f])
        w = rb.get(f, EXTRA_PRESSURE_PARAMS[f])
        if f == "soc_deg_atdc":  # an absolute half-width in degrees
            box, sc = (v - w, v + w), 1.0
        else:  # relative, inside what the cycle model accepts
            box, sc = (max(v * (1 - w), _EXTRA_LIMITS[f][0]), min(v * (1 + w), _EXTRA_LIMITS[f][1])), v
        names.append(f)
        x0.append(v)
        lo.append(box[0])
        hi.append(box[1])
        scale.append(sc)
    x0 = np.array(x0)
    n_model = [0]

    def inputs_at(x) -> CycleInputs:
        kw = {n: float(v) for n, v in zip(names[4:], x[4:])}
        return replace(inputs, form_factor=x[0], duration_deg=x[1], cf_heat=x[2], **kw)

    def pressure(x):
        """The full periodic cycle at x (warm-started): the IVC state depends on the
        parameters through the gas exchange, and holding it fixed biases CF_alpha_w."""
        n_model[0] += 1
        return model.run(inputs_at(x)).pressure_pa

    evo = cfg.valves.exhaust_open_deg
    soc_i = names.index("soc_deg_atdc") if "soc_deg_atdc" in names else None

    def late_by(x) -> float:
        """How far combustion would run past exhaust valve opening at x [deg] (> 0: refused)."""
        soc = x[soc_i] if soc_i is not None else soc_nominal
        return soc + x[1] - (evo - 0.5)

    if late_by(x0) > 0:
        raise PressureFitError(f"start values put the end of combustion {late_by(x0) + 0.5:.1f} deg after exhaust "
                               f"valve opening ({evo} deg ATDC): shorten the duration or advance the start")

    def residual(x):
        v = late_by(x)
        if v > 0:
            # a corner of the box the model refuses (combustion still running at exhaust
            # valve opening): a residual that grows with the violation, so the solver
            # steps back
            return np.full(pm.size, 10.0 * (1.0 + v))
        return (pm - (model_pressure_at(pressure(x), a) + x[3])) / 1e5

    r = fit(residual, x0, lo, hi, names, x_scale=scale, count_model=lambda: n_model[0])
    extra = {n: float(v) for n, v in zip(names[4:], r.x[4:])}
    res = model.run(inputs_at(r.x))
    return PressureFit(form_factor=r.x[0], duration_deg=r.x[1], cf_heat=r.x[2], offset_pa=r.x[3],
                       tdc_shift_deg=tdc_shift_deg, fit=r, model_pressure_pa=res.pressure_pa, extra=extra,
                       model_result=res, offset_start=start_info)
