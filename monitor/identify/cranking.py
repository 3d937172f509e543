"""Compression ratio from the cranking (or motored) crank speed.

With the ignition off, the crank-speed fluctuation at low speed is dominated by the
compression torque of the cylinders (about +-19 % at 250 rpm for the reference engine,
MAGNITUDES.md), so it carries the compression ratio far more strongly than the fired
signal carries the combustion parameters (paper Fig. 9: CR +-4 % gives about +-1.5 %
speed near TDC at 250 rpm). The forward model is the motored periodic cycle of each
cylinder at the measured mean speed, then the crank dynamics in cranking mode (the
starter torque balances the cycle). Fitted: one engine compression ratio, or one per
cylinder; everything else (heat transfer CF, friction) at its nominal value.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..dynamics.crank import CrankModel, simulate_crank
from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs, CycleModel, ModelOptions
from ..errors import MonitorError
from ..model import cycle_mean_speed_rpm
from .lm import FitResult, fit


class CrankingFitError(MonitorError):
    """A cranking or motored trace the compression-ratio fit cannot use."""


@dataclass
class CrankingFit:
    compression_ratio: float
    compression_ratio_per_cylinder: list[float]
    stderr: list[float]
    fit: FitResult
    omega_sim_rad_s: np.ndarray
    residual_rms_rad_s: float

    def to_json(self) -> dict:
        return {"compression_ratio": self.compression_ratio,
                "compression_ratio_per_cylinder": self.compression_ratio_per_cylinder,
                "stderr": self.stderr, "residual_rms_rad_s": self.residual_rms_rad_s,
                "iterations": self.fit.iterations, "wall_time_s": self.fit.wall_time_s}


class CrankingModel:
    def __init__(self, cfg: EngineConfig, op: CycleInputs, cf_heat: float = 1.0,
                 friction_scales: dict | None = None):
        self.cfg = cfg
        self.op = replace(op, fired=False, cf_heat=cf_heat)
        mo = ModelOptions(tol_rel=1e-8)
        self.models = [CycleModel(cfg, mo) for _ in range(cfg.engine.cylinders)]  # one set of tables: cached
        self.crank_model = CrankModel.build(cfg)
        self.friction_scales = friction_scales
        self.runs = 0

    def omega(self, crs) -> np.ndarray:
        pr = []
        for k, cr in enumerate(crs):
            self.runs += 1
            pr.append(self.models[k].run(replace(self.op, compression_ratio=float(cr))).pressure_pa)
        return simulate_crank(self.crank_model, np.vstack(pr), self.op.speed_rpm, mode="cranking",
                              friction_scales=self.friction_scales).omega_rad_s


def fit_compression_ratio(cfg: EngineConfig, omega_meas_rad_s: np.ndarray, op: CycleInputs, *,
                          per_cylinder: bool = False, rel_bounds: float = 0.15, cf_heat: float = 1.0,
                          friction_scales: dict | None = None, measurement=None,
                          stderr_tol: float | None = None) -> CrankingFit:
    """Identify the compression ratio from an averaged cranking/motored cycle omega(phi).

    ``stderr_tol``: stop when the next step would move the ratio by less than this fraction of
    its standard error (``lm.fit(stderr_tol=...)``; None: the usual ftol/xtol rules only)."""
    om = np.asarray(omega_meas_rad_s, dtype=float)
    if om.shape != (720,) or not np.all(np.isfinite(om)) or np.any(om <= 0):
        raise CrankingFitError("omega_meas_rad_s must be 720 finite positive samples (1 deg grid)")
    op = replace(op, speed_rpm=cycle_mean_speed_rpm(om))
    model = CrankingModel(cfg, op, cf_heat, friction_scales)
    n = cfg.engine.cylinders
    cr0 = cfg.engine.compression_ratio
    k = n if per_cylinder else 1
    x0 = np.full(k, cr0)

    meas = measurement if measurement is not None else (lambda v: v)

    def residual(x):
        crs = x if per_cylinder else np.full(n, x[0])
        return om - meas(model.omega(crs))

    names = [f"compression_ratio_{i + 1}" for i in range(n)] if per_cylinder else ["compression_ratio"]
    r = fit(residual, x0, x0 * (1 - rel_bounds), x0 * (1 + rel_bounds), names, diff_step=1e-4,
            count_model=lambda: model.runs, stderr_tol=stderr_tol)
    crs = list(map(float, r.x)) if per_cylinder else [float(r.x[0])] * n
    sim = meas(model.omega(crs))
    res = om - sim
    return CrankingFit(compression_ratio=float(np.mean(r.x)), compression_ratio_per_cylinder=crs,
                       stderr=list(map(float, r.stderr)), fit=r, omega_sim_rad_s=sim,
                       residual_rms_rad_s=float(np.sqrt(np.mean(res**2))))
