"""Identification (issue 4): the solver, the pressure reference, cranking CR and the
paper's virtual experiments."""
from dataclasses import replace

import numpy as np
import pytest

from monitor.engine.cylinder import CycleInputs, CycleModel
from monitor.evaluate import experiments as ex
from monitor.identify.cranking import CrankingModel, fit_compression_ratio
from monitor.identify.lm import fit
from monitor.identify.pressure import PressureTrace, calibrate_motored, fit_pressure, model_pressure_at


# ---- the projected LM -------------------------------------------------------------------
def _rosenbrock(x):
    return np.array([10 * (x[1] - x[0] ** 2), 1 - x[0]])


def test_lm_solves_rosenbrock_unbounded_and_matches_scipy():
    r = fit(_rosenbrock, [-1.2, 1.0], [-5, -5], [5, 5], ["a", "b"], x_scale=[1, 1], max_nfev=200)
    assert r.success
    assert np.allclose(r.x, [1, 1], atol=1e-8)
    t = fit(_rosenbrock, [-1.2, 1.0], [-5, -5], [5, 5], ["a", "b"], x_scale=[1, 1], max_nfev=200, method="trf")
    assert np.allclose(t.x, r.x, atol=1e-6)
    assert len(r.history) == r.iterations >= 1


def test_lm_active_bound_reported():
    # minimum at x = 3 lies outside [0, 2]: solution on the upper bound
    r = fit(lambda x: np.array([x[0] - 3.0, 0.1 * x[1]]), [1.0, 1.0], [0.0, -1.0], [2.0, 1.0], ["x", "y"])
    assert abs(r.x[0] - 2.0) < 1e-12 and abs(r.x[1]) < 1e-6
    assert r.active_bounds == {"x": "upper"}


def test_lm_linear_fit_stderr_matches_closed_form():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 200)
    y = 2.0 + 3.0 * t + rng.normal(0, 0.1, t.size)
    r = fit(lambda x: y - (x[0] + x[1] * t), [1.0, 1.0], [-10, -10], [10, 10], ["a", "b"])
    A = np.vstack([np.ones_like(t), t]).T
    coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
    s2 = res[0] / (t.size - 2)
    se = np.sqrt(np.diag(np.linalg.inv(A.T @ A) * s2))
    assert np.allclose(r.x, coef, atol=1e-9)
    assert np.allclose(r.stderr, se, rtol=1e-6)


def test_lm_rejects_bad_start_and_bounds():
    with pytest.raises(ValueError, match="outside their bounds"):
        fit(_rosenbrock, [9.0, 0.0], [-5, -5], [5, 5], ["a", "b"])
    with pytest.raises(ValueError, match="empty bounds"):
        fit(_rosenbrock, [0.0, 0.0], [1, -5], [1, 5], ["a", "b"])
    with pytest.raises(ValueError, match="method"):
        fit(_rosenbrock, [0.0, 0.0], [-5, -5], [5, 5], ["a", "b"], method="nope")


# ---- pressure-based reference -----------------------------------------------------------
def test_pressure_reference_recovers_offset_shift_and_wiebe(engine):
    truth = CycleInputs(speed_rpm=3000, form_factor=4.03, duration_deg=63.4, cf_heat=1.1)
    m = CycleModel(engine)
    rng = np.random.default_rng(1)
    ang = np.arange(720.0)
    shift, off_m, off_f = 0.7, 0.35e5, 0.2e5
    mot = m.run(replace(truth, fired=False))
    pm = model_pressure_at(mot.pressure_pa, ang + shift) + off_m + rng.normal(0, 200, 720)
    cal = calibrate_motored(engine, PressureTrace(ang, pm), truth)
    assert abs(cal.tdc_shift_deg - shift) < 0.01
    assert abs(cal.offset_pa - off_m) < 300
    fired = m.run(truth)
    pf = model_pressure_at(fired.pressure_pa, ang + shift) + off_f + rng.normal(0, 200, 720)
    res = fit_pressure(engine, PressureTrace(ang, pf), truth, tdc_shift_deg=cal.tdc_shift_deg,
                       start=dict(form_factor=4.03 * 0.8, duration_deg=63.4 * 1.05, cf_heat=1.3))
    assert abs(res.form_factor / 4.03 - 1) < 2e-3
    assert abs(res.duration_deg / 63.4 - 1) < 1e-3
    assert abs(res.cf_heat / 1.1 - 1) < 5e-3
    assert abs(res.offset_pa - off_f) < 500
    assert res.fit.residual_rms * 1e5 < 300  # at the noise level (200 Pa)


def test_pressure_trace_validation():
    with pytest.raises(ValueError, match="matching"):
        PressureTrace(np.arange(10.0), np.ones(11))
    with pytest.raises(ValueError, match="non-finite"):
        PressureTrace(np.arange(30.0), np.r_[np.ones(29), np.nan])


# ---- cranking -------------------------------------------------------------------------
def test_compression_ratio_from_cranking(engine):
    op = CycleInputs(speed_rpm=250, fired=False)
    m = CrankingModel(engine, op)
    om = m.omega([9.2 * 0.98] * 4)
    fluct = (om.max() - om.min()) / om.mean()
    assert 0.25 < fluct < 0.5  # MAGNITUDES.md: about +-19 % at 250 rpm
    r = fit_compression_ratio(engine, om, op)
    assert abs(r.compression_ratio - 9.016) < 1e-3
    r4 = fit_compression_ratio(engine, m.omega([9.0, 9.2, 9.3, 9.1]), op, per_cylinder=True)
    assert np.allclose(r4.compression_ratio_per_cylinder, [9.0, 9.2, 9.3, 9.1], atol=2e-3)
    with pytest.raises(ValueError, match="720"):
        fit_compression_ratio(engine, om[:100], op)


# ---- the paper's virtual experiments -----------------------------------------------------
@pytest.fixture(scope="module")
def identity_result(engine):
    return ex.identity(engine)


def test_experiment_identity_within_half_percent(identity_result):
    """Model data through the real measurement chain (80 MHz, 5 ns jitter, 400 cycles):
    every cylinder's m, duration and CF within 0.5 %."""
    r = identity_result
    assert r.max_abs_error_rel < 5e-3, r.errors_rel
    assert r.residual_rms_rad_s < 2 * r.noise_rad_s + 1e-4


def test_experiment_systematic_cr_error_and_remedy(engine):
    """CR 2 % low in the data, 9.2 declared: the combustion parameters absorb it (we report
    our numbers beside the paper's in the README; ours differ in sign for m). With CR
    first identified from cranking, the errors drop to the identity level."""
    bad = ex.systematic_cr(engine)
    good = ex.systematic_cr(engine, remedy=True)
    assert bad.max_abs_error_rel > 0.05  # clearly biased
    assert abs(np.mean(bad.imep_error_pa)) > 5e3
    assert abs(good.extra["compression_ratio_identified"] / good.extra["compression_ratio_true"] - 1) < 1e-3
    assert good.max_abs_error_rel < 0.2 * bad.max_abs_error_rel
    assert good.max_abs_error_rel < 1e-2
    assert abs(np.mean(good.imep_error_pa)) < 1e3


# ---- speed fit: warm start -------------------------------------------------------------
def test_speed_warm_start_lands_on_the_cold_optimum(engine):
    """A warm start (previous Jacobian, one-sweep residuals, then the full periodic model
    and a fresh Jacobian) from 5 % off lands on the cold fit's optimum to a small fraction
    of the standard errors, with fewer model runs, and its final trace is the full
    periodic model (a new model started from scratch gives the same omega)."""
    from monitor.model import cycle_mean_speed_rpm
    from monitor.identify.speed import fit_speed
    from monitor.model import EngineModel
    from monitor.model import PARAMS

    op = CycleInputs(speed_rpm=3000.0, ignition_deg_btdc=35.0)
    truth = ex.truth_parameters(engine.engine.cylinders)
    om = EngineModel(engine, op).omega(truth) + np.random.default_rng(3).normal(0.0, 2e-3, 720)
    sm = EngineModel(engine, replace(op, speed_rpm=cycle_mean_speed_rpm(om)))
    start = [dict(zip(PARAMS, (ex.NOMINAL[p] * f for p, f in zip(PARAMS, ex.START_FACTORS))))] * len(truth)
    cold = fit_speed(engine, om, op, start=start, reference=ex.NOMINAL, model=sm)
    warm0 = [{p: c[p] * (1.05 if q % 2 == 0 else 0.95) for q, p in enumerate(PARAMS)} for c in cold.cylinders]
    warm = fit_speed(engine, om, op, start=warm0, reference=ex.NOMINAL, model=sm, jacobian=cold.fit.jacobian)
    assert warm.fit.success, warm.fit.message
    for cc, cw in zip(cold.cylinders, warm.cylinders):
        for p in PARAMS:
            assert abs(cw[p] - cc[p]) < 0.1 * cc[f"{p}_stderr"], (p, cw[p], cc[p], cc[f"{p}_stderr"])
            assert abs(cw[f"{p}_stderr"] / cc[f"{p}_stderr"] - 1) < 0.05
    assert warm.fit.model_evaluations < 0.5 * cold.fit.model_evaluations
    fresh = EngineModel(engine, sm.op).omega([tuple(c[p] for p in PARAMS) for c in warm.cylinders])
    assert np.max(np.abs(fresh - warm.omega_sim_rad_s)) < 1e-6


def test_shared_cf_with_fitted_wheel_orders(engine):
    """Shared CF and wheel orders together: the shared CF's Jacobian column is the CF of every
    cylinder (it is the last combustion entry, not the vector's last; an IndexError before
    the layout had one owner)."""
    from monitor.identify.pressure import fired_start_values
    from monitor.identify.speed import SpeedFitOptions, fit_speed
    from monitor.model import CombustionParams, EngineModel

    op = CycleInputs(speed_rpm=3000.0, ignition_deg_btdc=35.0)
    m0, d0 = fired_start_values(engine, op)
    om = EngineModel(engine, op).omega([CombustionParams(m0, d0, 1.1)] * engine.engine.cylinders)
    f = fit_speed(engine, om, op, options=SpeedFitOptions(share_cf=True, wheel_orders=(1,), max_nfev=3))
    names = f.fit.names
    assert names[-3:] == ["cf_heat", "wheel_cos_1", "wheel_sin_1"]
    J = np.asarray(f.fit.jacobian)
    assert np.all(np.isfinite(J)) and np.abs(J[:, names.index("cf_heat")]).max() > 0
    assert len({c["cf_heat"] for c in f.cylinders}) == 1
