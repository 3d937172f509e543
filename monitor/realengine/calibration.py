"""Pressure-sensor gain, offset and TDC position from motored cycles with a known compression ratio.

The raw channel is a voltage v with an unknown affine transfer p = G (v - v_0) (piezo
channel: the offset v_0 drifts between and within records; the gain G is quoted two ways
for this lab, 51.9 and 13.0 bar/V) and the angle encoder's TDC may be off by a few tenths
of a degree. With the compression ratio known, the motored cycle model fixes the absolute
pressure curve, so a motored trace determines all three:

    v(a) = p_model(a + tdc_shift_deg) / G + v_0        over the closed part IVC..EVO,

``a`` the importer's angle after its assumed TDC (the model's TDC lies at a = -shift).
For a given shift the problem is linear in (1/G, v_0) (separable least squares, Golub &
Pereyra); the shift is found by a bounded 1-D search. The result inherits the model's
assumptions: intake pressure (the model pressure scales with it, so G does too), intake
temperature, valve timing and heat transfer (the model's loss angle, about 0.25 deg for
the genset, sets where TDC lies relative to the measured peak).

Cross-checks that use the existing reference fit (:func:`monitor.identify.pressure.calibrate_motored`,
which fits offset and shift for a *given* gain) and a model-free polytropic fit of the
compression stroke (p V^n = C: v = C' V^-n + v_0, separable in (C', v_0) for each n;
:func:`monitor.identify.pressure.polytropic_fit`), whose offset does not depend on the cycle
model at all.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs, CycleModel, ModelOptions
from ..identify.pressure import (CalibrationError, PressureTrace, calibrate_motored, check_trace, closed_window,
                                 model_pressure_at)

__all__ = ["MotoredGainFit", "fit_motored_gain", "gain_consistency", "cycle_offsets_v", "motored_inputs"]


def motored_inputs(speed_rpm: float, intake_pressure_pa: float = 1.0e5,
                   intake_temperature_k: float = 300.0) -> CycleInputs:
    """Cycle-model inputs of a motored (ignition off, wide-open throttle) cycle."""
    return CycleInputs(speed_rpm=float(speed_rpm), intake_pressure_pa=float(intake_pressure_pa),
                       intake_temperature_k=float(intake_temperature_k), fired=False)


@dataclass(frozen=True)
class MotoredGainFit:
    """Result of :func:`fit_motored_gain`.

    ``gain_bar_per_v`` G and ``offset_v`` v_0 with p = G (v - v_0); ``tdc_shift_deg``: the
    model matches at a + shift, i.e. the TDC lies ``-tdc_shift_deg`` after the assumed one;
    ``residual_rms_pa`` over ``points`` closed-part samples; ``peak_angle_deg``: where the
    measured trace peaks (assumed-TDC angles), ``model_peak_deg_atdc``: where the model's
    motored pressure peaks (minus its loss angle); ``model_peak_pa``: its peak pressure;
    ``bdc_pressure_pa``: the calibrated trace at -180 deg (intake BDC).
    """

    gain_bar_per_v: float
    offset_v: float
    tdc_shift_deg: float
    residual_rms_pa: float
    points: int
    speed_rpm: float
    peak_angle_deg: float
    model_peak_deg_atdc: float
    model_peak_pa: float
    bdc_pressure_pa: float

    def pressure_pa(self, v: np.ndarray) -> np.ndarray:
        return self.gain_bar_per_v * 1e5 * (np.asarray(v, dtype=np.float64) - self.offset_v)

    def to_json(self) -> dict:
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}


def fit_motored_gain(cfg: EngineConfig, angle_atdc_deg, pressure_v, speed_rpm: float, *,
                     intake_pressure_pa: float = 1.0e5, intake_temperature_k: float = 300.0,
                     shift_bounds_deg: tuple[float, float] = (-6.0, 6.0),
                     options: ModelOptions | None = None) -> MotoredGainFit:
    """Gain, offset and TDC shift of a motored voltage trace (see the module docstring).

    ``angle_atdc_deg`` / ``pressure_v``: one (averaged) motored cycle on the importer's grid;
    ``speed_rpm``: its mean speed. Raises :class:`CalibrationError` when the trace has no
    compression (the fitted gain is not positive).
    """
    a, v = check_trace(angle_atdc_deg, pressure_v)
    if not 50.0 <= speed_rpm <= 10000.0:
        raise CalibrationError(f"speed_rpm must be in [50, 10000], got {speed_rpm}")
    res = CycleModel(cfg, options).run(motored_inputs(speed_rpm, intake_pressure_pa, intake_temperature_k))
    mask = closed_window(cfg, np.mod(a, 720.0))
    am, vm = a[mask], v[mask]
    if am.size < 50:
        raise CalibrationError(f"only {am.size} points in the closed part IVC..EVO")
    design = np.stack([vm, np.ones_like(vm)], axis=1)

    def solve(shift: float):
        pm = model_pressure_at(res.pressure_pa, am + shift)
        coef, *_ = np.linalg.lstsq(design, pm, rcond=None)
        r = pm - design @ coef
        return coef, float(np.sqrt(np.mean(r * r)))

    lo, hi = shift_bounds_deg
    grid = np.arange(lo, hi + 1e-9, 0.25)
    rms = [solve(s)[1] for s in grid]
    k = int(np.argmin(rms))
    opt = minimize_scalar(lambda s: solve(s)[1], bounds=(max(lo, grid[k] - 0.3), min(hi, grid[k] + 0.3)),
                          method="bounded", options={"xatol": 1e-4})
    shift = float(opt.x)
    (slope, icpt), r = solve(shift)
    if not slope > 0:
        raise CalibrationError(f"the trace does not follow the motored compression (fitted gain {slope / 1e5:.3g} "
                               "bar/V): is it motored, is it the pressure column?")
    gain = slope / 1e5
    offset = -icpt / slope
    i_pk = int(np.argmax(v))
    bdc = float(np.interp(-180.0, a, v)) if a[0] <= -180.0 <= a[-1] else float("nan")
    return MotoredGainFit(gain_bar_per_v=gain, offset_v=offset, tdc_shift_deg=shift, residual_rms_pa=r,
                          points=int(am.size), speed_rpm=float(speed_rpm), peak_angle_deg=float(a[i_pk]),
                          model_peak_deg_atdc=float(res.pmax_deg_atdc), model_peak_pa=float(res.pmax_pa),
                          bdc_pressure_pa=float(slope * bdc + icpt) if math.isfinite(bdc) else float("nan"))


def gain_consistency(cfg: EngineConfig, angle_atdc_deg, pressure_v, speed_rpm: float,
                     gains_bar_per_v=(51.9, 13.0), *, intake_pressure_pa: float = 1.0e5,
                     intake_temperature_k: float = 300.0) -> list[dict]:
    """For each candidate gain: the reference fit (offset + TDC shift, gain fixed) and its misfit.

    Returns one dict per gain: ``gain_bar_per_v``, ``offset_pa``, ``tdc_shift_deg``,
    ``residual_rms_pa``, ``swing_pa`` (the calibrated compression swing, max - min),
    ``swing_model_pa`` (the model's) and ``bdc_pressure_pa`` (the calibrated trace at intake
    BDC, -180 deg; the model has about the intake pressure there).
    """
    a, v = check_trace(angle_atdc_deg, pressure_v)
    inputs = motored_inputs(speed_rpm, intake_pressure_pa, intake_temperature_k)
    model = CycleModel(cfg).run(inputs)
    out = []
    for g in gains_bar_per_v:
        tr = PressureTrace(a, v * float(g) * 1e5)
        cm = calibrate_motored(cfg, tr, inputs)
        out.append({"gain_bar_per_v": float(g), "offset_pa": float(cm.offset_pa),
                    "tdc_shift_deg": float(cm.tdc_shift_deg), "residual_rms_pa": float(cm.fit.residual_rms * 1e5),
                    "swing_pa": float((v.max() - v.min()) * g * 1e5),
                    "swing_model_pa": float(model.pressure_pa.max() - model.pressure_pa.min()),
                    "bdc_pressure_pa": float(np.interp(-180.0, a, v) * g * 1e5 - cm.offset_pa)})
    return out


def cycle_offsets_v(cfg: EngineConfig, fit: MotoredGainFit, angle_atdc_deg, cycles_v, *,
                    intake_pressure_pa: float = 1.0e5, intake_temperature_k: float = 300.0) -> np.ndarray:
    """Per-cycle offset v_0 with gain and TDC shift held at ``fit``: mean of v - p_model / G over
    the closed part of each cycle (``cycles_v``: (n_cycles, n_points) on ``angle_atdc_deg``)."""
    a = np.asarray(angle_atdc_deg, dtype=np.float64)
    cv = np.atleast_2d(np.asarray(cycles_v, dtype=np.float64))
    if cv.shape[1] != a.size:
        raise CalibrationError(f"cycles have {cv.shape[1]} points, the angle grid {a.size}")
    res = CycleModel(cfg).run(motored_inputs(fit.speed_rpm, intake_pressure_pa, intake_temperature_k))
    mask = closed_window(cfg, np.mod(a, 720.0))
    pm = model_pressure_at(res.pressure_pa, a[mask] + fit.tdc_shift_deg)
    return np.mean(cv[:, mask] - pm / (fit.gain_bar_per_v * 1e5), axis=1)
