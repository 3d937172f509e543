"""Acceptance tests of the two-zone cycle model (issue 2)."""

import numpy as np
import pytest

from monitor.engine.cylinder import CycleInputs, CycleModel, ModelOptions

REF = CycleInputs(speed_rpm=3000.0, intake_pressure_pa=1.0e5, ignition_deg_btdc=35.0, form_factor=4.03,
                  duration_deg=63.4)


@pytest.fixture(scope="module")
def model(engine):
    return CycleModel(engine)


@pytest.fixture(scope="module")
def ref_result(model):
    return model.run(REF)


def test_motored_adiabatic_leak_free_closed_cycle_is_reversible(engine):
    """IVC and EVO sit symmetric about TDC (-128 / +128 deg) in the reference engine, so
    an adiabatic, leak-free, motored compression-expansion must end at the start pressure."""
    assert engine.valves.intake_close_deg - 720 == -engine.valves.exhaust_open_deg
    opts = ModelOptions(heat_transfer=False, crevice=False, blowby=False, closed_only=True)
    m = CycleModel(engine, opts)
    res = m.run(CycleInputs(speed_rpm=3000.0, fired=False))
    ivc, evo = int(engine.valves.intake_close_deg), int(engine.valves.exhaust_open_deg)
    p0, p1 = res.pressure_pa[ivc], res.pressure_pa[evo]
    assert abs(p1 / p0 - 1) < 1e-6, (p0, p1)
    # and the peak is at TDC (no heat loss, no leakage)
    assert abs(res.pmax_deg_atdc) < 0.05


def test_fired_energy_balance_and_mass(ref_result):
    e = ref_result.energy
    assert e["fuel_energy_j"] > 0
    # fuel energy = work + wall heat + sensible (exhaust) energy change + unburned + blow-by
    assert abs(e["closure_closed_rel"]) < 5e-3, e
    assert abs(e["closure_cycle_rel"]) < 5e-3, e
    # mass conserved exactly (to rounding) in the closed part, crevice and blow-by included
    assert abs(e["mass_conservation_rel"]) < 1e-12
    # the terms are physical: work 25-45 %, wall heat 5-30 % of the fuel energy
    assert 0.25 < e["work_closed_j"] / e["fuel_energy_j"] < 0.45
    assert 0.05 < e["wall_heat_closed_j"] / e["fuel_energy_j"] < 0.30


def test_halving_step_changes_imep_less_than_0p1_percent(engine):
    a = CycleModel(engine, ModelOptions(step_deg=0.5)).run(REF)
    b = CycleModel(engine, ModelOptions(step_deg=0.25)).run(REF)
    assert abs(a.imep_net_pa / b.imep_net_pa - 1) < 1e-3
    assert abs(a.imep_gross_pa / b.imep_gross_pa - 1) < 1e-3


def test_reference_point_plausible(ref_result):
    r = ref_result
    assert r.converged
    assert 9e5 <= r.imep_net_pa <= 12e5, r.summary()
    assert 10.0 <= r.pmax_deg_atdc <= 25.0, r.summary()
    assert 35e5 < r.pmax_pa < 90e5
    assert 0.02 < r.residual_fraction < 0.12
    assert r.pmep_pa < 0  # WOT still pumps a little (exhaust back pressure)
    # burned-zone temperature peaks at a flame-like level
    assert 2200 < np.nanmax(r.temperature_burned_k) < 3000


def test_motored_cycle_has_no_heat_release(model):
    r = model.run(CycleInputs(speed_rpm=3000.0, fired=False))
    assert np.all(r.heat_release_rate_j_deg == 0)
    assert np.all(np.isnan(r.temperature_burned_k))
    assert -3.0 < r.pmax_deg_atdc < 0.5  # heat loss moves the motored peak slightly before TDC
    assert r.imep_gross_pa < 0


def test_correlation_start_values_used_when_not_given(model):
    r = model.run(CycleInputs(speed_rpm=3000.0))
    assert 1.5 < r.form_factor < 4.5
    assert 40 < r.duration_deg < 90


def test_part_load_lower_imep_and_more_residual(model, ref_result):
    r = model.run(CycleInputs(speed_rpm=2000.0, intake_pressure_pa=0.5e5, form_factor=3.0, duration_deg=60.0))
    assert r.imep_net_pa < 0.6 * ref_result.imep_net_pa
    assert r.residual_fraction > ref_result.residual_fraction
    assert r.pmep_pa < ref_result.pmep_pa


@pytest.mark.parametrize("kw, words", [
    ({"speed_rpm": -5.0}, "speed_rpm"),
    ({"lambda_": 3.0}, "lambda"),
    ({"form_factor": -1.0}, "form_factor"),
    ({"cf_heat": 0.0}, "cf_heat"),
    ({"compression_ratio": 1.0}, "compression_ratio"),
])
def test_bad_inputs(model, kw, words):
    with pytest.raises(ValueError, match=words):
        model.run(CycleInputs(**kw))


def test_combustion_after_evo_rejected(model):
    with pytest.raises(ValueError, match="exhaust valve"):
        model.run(CycleInputs(ignition_deg_btdc=0.0, form_factor=3.0, duration_deg=160.0))


def test_bad_step(engine):
    with pytest.raises(ValueError, match="step_deg"):
        CycleModel(engine, ModelOptions(step_deg=0.3))
