"""Identification benchmark (issue 4): a 4-cylinder, 12-parameter speed fit from an averaged
cycle, cold start and warm start (from a result 5 % off): wall time and model evaluations;
beside it, in the same run, the naive approach (scipy least_squares, trf, default 2-point
finite differences over the whole engine model) and the ratio; and our projected LM
against scipy's trf and dogbox on the same structured problem."""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np


def run(quick: bool = False) -> dict:
    from scipy.optimize import least_squares

    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs
    from monitor.evaluate.experiments import NOMINAL, START_FACTORS, truth_parameters
    from monitor.identify.speed import SpeedFitOptions, fit_speed
    from monitor.model import PARAMS, EngineModel, cycle_mean_speed_rpm

    cfg = load_engine()
    op = CycleInputs(speed_rpm=3000.0, ignition_deg_btdc=35.0)
    truth = truth_parameters(4)
    om = EngineModel(cfg, op).omega(truth)
    start = [dict(zip(PARAMS, (NOMINAL[p] * f for p, f in zip(PARAMS, START_FACTORS))))] * 4
    out = {}
    # warm-up compile
    fit_speed(cfg, om, op, start=start, reference=NOMINAL)

    def err(fit):
        return max(abs(c[p] / t - 1) for c, tr in zip(fit.cylinders, truth) for p, t in zip(PARAMS, tr))

    for method in ("lm", "trf", "dogbox"):
        t0 = time.perf_counter()
        f = fit_speed(cfg, om, op, start=start, reference=NOMINAL, options=SpeedFitOptions(method=method))
        out[f"cold_{method}"] = {"wall_time_s": time.perf_counter() - t0, "model_evaluations": f.fit.model_evaluations,
                                 "iterations": f.fit.iterations, "nfev": f.fit.nfev, "max_abs_error_rel": err(f)}
    # warm start from a result 5 % off. The model is built at the fit's operating point
    # (mean speed of the trace) so that fit_speed really reuses it, as a node keeping its
    # model between blocks would: IVC states and their parameter sensitivity carry over.
    warm = [{p: c[p] * (1.05 if q % 2 == 0 else 0.95) for q, p in enumerate(PARAMS)}
            for c in [dict(zip(PARAMS, t)) for t in truth]]
    op_fit = replace(op, speed_rpm=cycle_mean_speed_rpm(om))
    sm = EngineModel(cfg, op_fit)
    prev = fit_speed(cfg, om, op, start=start, reference=NOMINAL, model=sm)  # the previous block's fit
    t0 = time.perf_counter()
    f = fit_speed(cfg, om, op, start=warm, reference=NOMINAL, model=sm)
    out["warm_lm_params_only"] = {"wall_time_s": time.perf_counter() - t0,
                                  "model_evaluations": f.fit.model_evaluations,
                                  "iterations": f.fit.iterations, "max_abs_error_rel": err(f)}
    variants = {
        "warm_lm": (sm, SpeedFitOptions(), "start 5 % off, Jacobian of the previous fit: one-sweep residuals with "
                    "predicted IVC states, then the full periodic model and a fresh Jacobian"),
        "warm_lm_fresh_model": (None, SpeedFitOptions(), "as warm_lm with a new EngineModel (no IVC states or "
                                "sensitivities from the previous fit)"),
        "warm_lm_previous_method": (sm, SpeedFitOptions(warm_sweeps=False, warm_stop_stderr=None),
                                    "the method before: Broyden updates on full periodic residuals"),
    }
    for name, (model, opts, note) in variants.items():
        m = model if model is not None else EngineModel(cfg, op_fit)
        c0 = m.n_cycles
        t0 = time.perf_counter()
        f = fit_speed(cfg, om, op, start=warm, reference=NOMINAL, model=m, options=opts, jacobian=prev.fit.jacobian)
        out[name] = {"wall_time_s": time.perf_counter() - t0, "model_evaluations": f.fit.model_evaluations,
                     "cylinder_cycles": m.n_cycles - c0, "iterations": f.fit.iterations, "nfev": f.fit.nfev,
                     "njev": f.fit.njev, "max_abs_error_rel": err(f), "message": f.fit.message, "note": note}
    # naive: scipy least_squares with its default finite differences over the whole engine model
    sm2 = EngineModel(cfg, op)
    x0 = np.array([s[p] for s in start for p in PARAMS])
    lo = np.array([NOMINAL[p] * (1 - r) for _ in range(4) for p, r in zip(PARAMS, (0.4, 0.1, 0.4))])
    hi = np.array([NOMINAL[p] * (1 + r) for _ in range(4) for p, r in zip(PARAMS, (0.4, 0.1, 0.4))])
    n_runs0 = sm2.n_cylinder_runs

    def resid(x):
        per = [tuple(x[3 * k:3 * k + 3]) for k in range(4)]
        sm2._cache.clear()  # a naive user re-simulates every cylinder every time
        return om - sm2.omega(per)

    t0 = time.perf_counter()
    r = least_squares(resid, x0, bounds=(lo, hi), max_nfev=40 if quick else 200)
    xt = np.array([v for t in truth for v in t])
    out["naive_scipy_trf"] = {"wall_time_s": time.perf_counter() - t0,
                              "model_evaluations": sm2.n_cylinder_runs - n_runs0, "nfev": int(r.nfev),
                              "max_abs_error_rel": float(np.max(np.abs(r.x / xt - 1))), "message": r.message}
    out["speedup_cold_vs_naive"] = out["naive_scipy_trf"]["wall_time_s"] / out["cold_lm"]["wall_time_s"]
    out["targets"] = "cold < 2 s, warm < 0.3 s on one core"
    return out
