"""The paper's virtual identification experiments (issue 4).

1. Identity: crank speed made by the model itself, measured through the real chain
   (edges at 80 MHz with timer quantisation and timing jitter, signal chain, 20-cycle
   average, smoothing spline), fitted from start values displaced from the truth: the
   fit must recover m, duration and CF_alpha_w of every cylinder within 0.5 %.
2. Systematic error: data made with the compression ratio 2 % below the declared 9.2,
   fitted with 9.2: the errors in m, duration, CF and IMEP (paper: +10 %, +2.3 %, +9 %,
   about 1 kPa).
3. Remedy: the compression ratio identified first from a simulated 250 rpm cranking
   (same measurement chain), then the fired fit with it.

The truth per cylinder is the paper's Table 1 point (m = 4.03, duration 63.4 deg,
CF 1) with per-cylinder differences of a few per cent; bounds are the paper's around
that nominal point (m, CF +-40 %, duration +-10 %), start values displaced from the
truth (m -10 %, duration +4 %, CF +20 %).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs
from ..identify.cranking import CrankingModel, fit_compression_ratio
from ..identify.measurement import MeasurementOperator
from ..identify.speed import SpeedFitOptions, fit_speed
from ..model import PARAMS, EngineModel
from ..signal.errors import SignalError

NOMINAL = {"form_factor": 4.03, "duration_deg": 63.4, "cf_heat": 1.0}
TRUTH_FACTORS = [(1.00, 1.00, 1.00), (1.05, 0.97, 1.10), (0.95, 1.02, 0.90), (1.02, 1.00, 1.05)]
START_FACTORS = (0.90, 1.04, 1.20)
PAPER_SYSTEMATIC = {"form_factor": 0.10, "duration_deg": 0.023, "cf_heat": 0.09, "imep_pa": 1000.0}


def truth_parameters(n_cyl: int) -> list[tuple[float, float, float]]:
    f = TRUTH_FACTORS * (n_cyl // len(TRUTH_FACTORS) + 1)
    return [(NOMINAL["form_factor"] * a, NOMINAL["duration_deg"] * b, NOMINAL["cf_heat"] * c) for a, b, c in f[:n_cyl]]


def measure_omega(cfg: EngineConfig, omega_true_rad_s: np.ndarray, *, n_cycles: int = 20, jitter_s: float = 20e-9,
                  seed: int = 0) -> tuple[np.ndarray, float, float]:
    """What the bench would deliver: edges of the periodic motion omega_true (80 MHz timer,
    jitter), through the signal chain, averaged over ``n_cycles``. Returns (omega, noise, smoothing lambda)."""
    from ..bench.edges import PeriodicSpeed, synthesize_edges
    from ..signal.chain import SignalOptions, process_edges

    motion = PeriodicSpeed(np.asarray(omega_true_rad_s, dtype=float))
    syn = synthesize_edges(cfg, motion, n_cycles=n_cycles + 2, jitter_s=jitter_s, seed=seed)
    ticks, counters, cam = syn.edge_arrays()
    blocks = process_edges(cfg, ticks, counters, cam, SignalOptions(cycles_per_block=n_cycles, pitch_learning="off"))
    if not blocks:
        raise SignalError("the signal chain produced no averaged block")
    b = blocks[0]
    return np.asarray(b.omega_rad_s), float(b.noise_rad_s), float(b.smoothing_lambda)


@dataclass
class ExperimentResult:
    name: str
    truth: list[dict]
    fitted: list[dict]
    errors_rel: list[dict]
    max_abs_error_rel: float
    imep_error_pa: list[float]
    residual_rms_rad_s: float
    noise_rad_s: float
    wall_time_s: float
    extra: dict

    def to_json(self) -> dict:
        return dict(self.__dict__)


def _compare(name, truth, fit, truth_imep, noise, t0, extra) -> ExperimentResult:
    errs, fitted = [], []
    for tr, c in zip(truth, fit.cylinders):
        e = {p: c[p] / tr[q] - 1.0 for q, p in enumerate(PARAMS)}
        errs.append(e)
        fitted.append({p: c[p] for p in PARAMS} | {"imep_pa": c["imep_pa"]})
    imep_err = [c["imep_pa"] - ti for c, ti in zip(fit.cylinders, truth_imep)]
    return ExperimentResult(name=name, truth=[dict(zip(PARAMS, t)) for t in truth], fitted=fitted, errors_rel=errs,
                            max_abs_error_rel=float(max(abs(v) for e in errs for v in e.values())),
                            imep_error_pa=imep_err, residual_rms_rad_s=fit.residual_rms_rad_s, noise_rad_s=noise,
                            wall_time_s=time.perf_counter() - t0, extra=extra)


def _fired_truth(cfg_true: EngineConfig, op: CycleInputs, truth):
    sm = EngineModel(cfg_true, op)
    crank = sm.omega(truth, return_all=True)
    imeps = [sm.cylinder(k, *p).imep_net_pa for k, p in enumerate(truth)]
    return crank.omega_rad_s, imeps


def _fit(cfg_fit: EngineConfig, omega, op, n, lam):
    start = [dict(zip(PARAMS, (NOMINAL[p] * f for p, f in zip(PARAMS, START_FACTORS))))] * n
    return fit_speed(cfg_fit, omega, op, start=start, reference=NOMINAL, options=SpeedFitOptions(),
                     measurement=MeasurementOperator(cfg_fit, lam))


# Measurement of the experiments: 80 MHz timer quantisation plus 5 ns rms timing noise,
# 400 cycles averaged. With 20 cycles and 20 ns the averaged trace keeps ~3e-3 rad/s of
# noise, the size of a few per cent of form factor (see README, "Identification").
N_CYCLES = 400
JITTER_S = 5e-9


def identity(cfg: EngineConfig, op: CycleInputs | None = None, *, seed: int = 1, n_cycles: int = N_CYCLES,
             jitter_s: float = JITTER_S) -> ExperimentResult:
    t0 = time.perf_counter()
    op = op or CycleInputs(speed_rpm=3000.0, ignition_deg_btdc=35.0)
    truth = truth_parameters(cfg.engine.cylinders)
    om_true, imeps = _fired_truth(cfg, op, truth)
    om, noise, lam = measure_omega(cfg, om_true, n_cycles=n_cycles, jitter_s=jitter_s, seed=seed)
    fit = _fit(cfg, om, op, cfg.engine.cylinders, lam)
    return _compare("identity", truth, fit, imeps, noise, t0,
                    {"measurement_error_rms_rad_s": float(np.sqrt(np.mean((om - om_true) ** 2))),
                     "iterations": fit.fit.iterations, "model_evaluations": fit.fit.model_evaluations})


def systematic_cr(cfg: EngineConfig, op: CycleInputs | None = None, *, cr_error_rel: float = -0.02, seed: int = 2,
                  n_cycles: int = N_CYCLES, jitter_s: float = JITTER_S, remedy: bool = False,
                  cranking_rpm: float = 250.0) -> ExperimentResult:
    """Data with CR (1 + cr_error_rel) x declared; fit with the declared CR, or (remedy) with
    the CR identified first from a simulated cranking through the same measurement chain."""
    t0 = time.perf_counter()
    op = op or CycleInputs(speed_rpm=3000.0, ignition_deg_btdc=35.0)
    cr_true = cfg.engine.compression_ratio * (1.0 + cr_error_rel)
    cfg_true = cfg.replace(engine={"compression_ratio": cr_true})
    truth = truth_parameters(cfg.engine.cylinders)
    om_true, imeps = _fired_truth(cfg_true, op, truth)
    om, noise, lam = measure_omega(cfg, om_true, n_cycles=n_cycles, jitter_s=jitter_s, seed=seed)
    extra = {"compression_ratio_true": cr_true, "compression_ratio_declared": cfg.engine.compression_ratio}
    cfg_fit = cfg
    if remedy:
        crank_op = CycleInputs(speed_rpm=cranking_rpm, fired=False)
        om_c_true = CrankingModel(cfg_true, crank_op).omega([cr_true] * cfg.engine.cylinders)
        om_c, _, lam_c = measure_omega(cfg, om_c_true, n_cycles=20, jitter_s=jitter_s, seed=seed + 100)
        cf = fit_compression_ratio(cfg, om_c, crank_op, measurement=MeasurementOperator(cfg, lam_c))
        extra["compression_ratio_identified"] = cf.compression_ratio
        extra["cranking_iterations"] = cf.fit.iterations
        cfg_fit = cfg.replace(engine={"compression_ratio": cf.compression_ratio})
    fit = _fit(cfg_fit, om, op, cfg.engine.cylinders, lam)
    extra["iterations"] = fit.fit.iterations
    return _compare("systematic_cr_remedy" if remedy else "systematic_cr", truth, fit, imeps, noise, t0, extra)


def run_all(cfg: EngineConfig, noise_study: bool = True) -> dict:
    res = {"identity": identity(cfg).to_json(), "systematic_cr": systematic_cr(cfg).to_json(),
           "systematic_cr_remedy": systematic_cr(cfg, remedy=True).to_json(),
           "paper_systematic_errors": PAPER_SYSTEMATIC,
           "measurement": {"n_cycles": N_CYCLES, "jitter_s": JITTER_S, "timer_hz": cfg.sensor.timer_hz}}
    if noise_study:
        rows = []
        for n, j in ((20, 20e-9), (20, 5e-9), (200, 5e-9), (400, 5e-9), (400, 20e-9)):
            r = identity(cfg, n_cycles=n, jitter_s=j)
            rows.append({"n_cycles": n, "jitter_s": j, "max_abs_error_rel": r.max_abs_error_rel,
                         "noise_rad_s": r.noise_rad_s, "residual_rms_rad_s": r.residual_rms_rad_s})
        res["identity_vs_noise"] = rows
    return res
