"""Compression ratio from the cranking (or motored) crank speed.

With the ignition off, the crank-speed fluctuation at low speed is dominated by the
compression torque of the cylinders (about +-19 % at 250 rpm for the reference engine,
MAGNITUDES.md), so it carries the compression ratio far more strongly than the fired
signal carries the combustion parameters (paper Fig. 9: CR +-4 % gives about +-1.5 %
speed near TDC at 250 rpm). The forward model is the motored periodic cycle of each
cylinder at the measured mean speed, then the crank dynamics in cranking mode (the
starter torque balances the cycle). Fitted: one engine compression ratio, or one per
cylinder; everything else (heat transfer CF, friction) at its nominal value, unless
``free`` names loss factors to fit jointly with it (``LOSS_FACTORS``: the engine file's
ring-gap area (blow-by), crevice volume, and CF, each times a fitted factor; blow-by and
CF are irreversible and act asymmetrically about TDC, the crevice and the ratio
symmetrically). The result then carries the factors, their standard errors and the
correlation matrix of all the fitted parameters (``FitResult``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs
from ..errors import MonitorError
from ..model import EngineModel, cycle_mean_speed_rpm
from .lm import FitResult, fit


#: loss factors ``fit_compression_ratio(free=...)`` can fit, with their bounds: a factor times
#: the engine file's ``model`` value of that name (``cf_heat``: times the CF input); 0: no
#: such loss, 5: five times the engine file's value
LOSS_FACTORS = {"ring_gap_area_mm2": (0.0, 5.0), "crevice_volume_fraction": (0.0, 5.0), "cf_heat": (0.1, 5.0)}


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
    factors: dict[str, float] = field(default_factory=dict)  # fitted loss factors (``free``)

    def to_json(self) -> dict:
        extra = {"loss_factors": self.factors, "names": self.fit.names,
                 "correlation": self.fit.correlation.tolist()} if self.factors else {}
        return {"compression_ratio": self.compression_ratio, "compression_ratio_per_cylinder":
                self.compression_ratio_per_cylinder, "stderr": self.stderr, "residual_rms_rad_s":
                self.residual_rms_rad_s, "iterations": self.fit.iterations, "wall_time_s": self.fit.wall_time_s} | extra


class CrankingModel:
    """The cranking (ignition off) forward model: a client of :class:`~monitor.model.EngineModel`
    (periodic motored cycles at 1e-8, each from its cylinder's last periodic state; the crank in
    cranking mode, the starter balancing the cycle), with compression ratios and loss factors
    per evaluation."""

    def __init__(self, cfg: EngineConfig, op: CycleInputs, cf_heat: float = 1.0, friction_scales: dict | None = None):
        self.cfg, self.runs = cfg, 0
        self.engine = EngineModel(cfg, replace(op, fired=False, cf_heat=cf_heat), tol_rel=1e-8, warm_start="last",
                                  friction_scales=friction_scales, crank_mode="cranking")
        self.op = self.engine.op

    def omega(self, crs, factors: dict[str, float] | None = None) -> np.ndarray:
        """Crank speed with these compression ratios and loss factors (``LOSS_FACTORS``)."""
        f = dict(factors or {})
        op = replace(self.op, cf_heat=self.op.cf_heat * f.pop("cf_heat", 1.0))
        cfg = self.cfg.replace(model={k: getattr(self.cfg.model, k) * v for k, v in f.items()}) if f else self.cfg
        self.runs += len(crs)
        for m in self.engine.models:
            m.cfg = cfg
        pr = [self.engine.run(k, replace(op, compression_ratio=float(cr))).pressure_pa for k, cr in enumerate(crs)]
        return self.engine.crank(np.vstack(pr)).omega_rad_s


def fit_compression_ratio(cfg: EngineConfig, omega_meas_rad_s: np.ndarray, op: CycleInputs, *,
                          per_cylinder: bool = False, rel_bounds: float = 0.15, cf_heat: float = 1.0,
                          friction_scales: dict | None = None, measurement=None, stderr_tol: float | None = None,
                          free: tuple[str, ...] = ()) -> CrankingFit:
    """Identify the compression ratio from an averaged cranking/motored cycle omega(phi).

    ``stderr_tol``: stop when the next step would move the ratio by less than this fraction of
    its standard error (``lm.fit(stderr_tol=...)``; None: the usual ftol/xtol rules only).
    ``free``: loss factors (keys of ``LOSS_FACTORS``) fitted jointly, each starting at 1."""
    om = np.asarray(omega_meas_rad_s, dtype=float)
    if om.shape != (720,) or not np.all(np.isfinite(om)) or np.any(om <= 0):
        raise CrankingFitError("omega_meas_rad_s must be 720 finite positive samples (1 deg grid)")
    if len(set(free)) < len(free) or any(k not in LOSS_FACTORS or getattr(cfg.model, k, 1) <= 0 for k in free):
        raise CrankingFitError(f"free={free}: each at most once, of {list(LOSS_FACTORS)}, non-zero in the engine file")
    model = CrankingModel(cfg, replace(op, speed_rpm=cycle_mean_speed_rpm(om)), cf_heat, friction_scales)
    n = cfg.engine.cylinders
    k = n if per_cylinder else 1
    x0 = np.r_[np.full(k, cfg.engine.compression_ratio), np.ones(len(free))]
    bounds = np.vstack([np.outer(x0[:k], (1 - rel_bounds, 1 + rel_bounds))] + [LOSS_FACTORS[f] for f in free])
    meas = measurement if measurement is not None else (lambda v: v)

    def omega(x):
        return meas(model.omega(x[:k] if per_cylinder else np.full(n, x[0]), dict(zip(free, x[k:]))))

    names = [f"compression_ratio_{i + 1}" for i in range(n)] if per_cylinder else ["compression_ratio"]
    r = fit(lambda x: om - omega(x), x0, bounds[:, 0], bounds[:, 1], names + list(free), diff_step=1e-4,
            count_model=lambda: model.runs, stderr_tol=stderr_tol)
    sim, crs = omega(r.x), r.x[:k] if per_cylinder else np.full(n, r.x[0])
    return CrankingFit(float(np.mean(r.x[:k])), list(map(float, crs)), list(map(float, r.stderr)), r, sim,
                       float(np.sqrt(np.mean((om - sim)**2))), dict(zip(free, map(float, r.x[k:]))))
