import math


from monitor.engine import flows, heat_transfer as ht


def test_woschni_units_forms_agree():
    # 130 (bar units) == 0.0130 (Pa units) == Heywood 3.26 (kPa units)
    b, p_bar, t, w = 0.0805, 40.0, 1800.0, 15.0
    h_pa = ht.woschni_htc_w_m2k(b, p_bar * 1e5, t, w, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0)
    h_bar = ht.woschni_bar_form(b, p_bar, t, w)
    h_kpa = 3.26 * b**-0.2 * (p_bar * 100) ** 0.8 * t**-0.53 * w**0.8
    assert abs(h_pa / h_bar - 1) < 1e-3
    assert abs(h_kpa / h_bar - 1) < 2e-3


def test_chang_magnitude_against_reference_sheet():
    # PHYSICS_REFERENCES s.5: p = 40 bar, T = 1800 K, L = 12 mm, v = 22.8 m/s:
    # ~309 W/m2K with scale 1, ~1050 with 3.4 (v built from C1 c_m only here)
    cm = 22.8 / ht.WOSCHNI_C1_HIGH_PRESSURE
    h1 = ht.chang_htc_w_m2k(0.012, 0.0805, 40e5, 1800.0, cm, False, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0)
    h34 = ht.chang_htc_w_m2k(0.012, 0.0805, 40e5, 1800.0, cm, False, 1.0, 1.0, 1.0, 1.0, 0.0, 3.4)
    assert abs(h1 - 309) < 5
    assert abs(h34 - 1050) < 15
    # chamber height is capped at the bore
    hb = ht.chang_htc_w_m2k(0.5, 0.0805, 40e5, 1800.0, cm, False, 1.0, 1.0, 1.0, 1.0, 0.0, 3.4)
    hc = ht.chang_htc_w_m2k(0.0805, 0.0805, 40e5, 1800.0, cm, False, 1.0, 1.0, 1.0, 1.0, 0.0, 3.4)
    assert hb == hc


def test_orifice_choked_and_subsonic_limits():
    g, r, t0, p0 = 1.4, 287.0, 300.0, 2e5
    # choked: independent of downstream pressure below the critical ratio
    pc = flows.choked_pressure_ratio(g) * p0
    a = flows.orifice_mass_flow_kg_s(1e-4, p0, t0, 0.5 * pc, g, r)
    b = flows.orifice_mass_flow_kg_s(1e-4, p0, t0, 0.9 * pc, g, r)
    assert a == b
    # closed-form choked flux
    ref = 1e-4 * p0 / math.sqrt(r * t0) * math.sqrt(g) * (2 / (g + 1)) ** ((g + 1) / (2 * (g - 1)))
    assert abs(a / ref - 1) < 1e-12
    # continuous at the critical ratio and at the linear joint; zero without pressure difference
    below = flows.orifice_mass_flow_kg_s(1e-4, p0, t0, pc * (1 - 1e-9), g, r)
    above = flows.orifice_mass_flow_kg_s(1e-4, p0, t0, pc * (1 + 1e-9), g, r)
    assert abs(below - above) / below < 1e-6
    j = flows.LINEAR_DP_FRACTION * p0
    lo = flows.orifice_mass_flow_kg_s(1e-4, p0, t0, p0 - j * (1 - 1e-9), g, r)
    hi = flows.orifice_mass_flow_kg_s(1e-4, p0, t0, p0 - j * (1 + 1e-9), g, r)
    assert abs(lo - hi) / hi < 1e-6
    assert flows.orifice_mass_flow_kg_s(1e-4, p0, t0, p0, g, r) == 0.0
    # small pressure difference: incompressible Bernoulli limit rho A sqrt(2 dp / rho)
    dp = 0.01 * p0
    rho = p0 / (r * t0)
    mb = 1e-4 * math.sqrt(2 * rho * dp)
    assert abs(flows.orifice_mass_flow_kg_s(1e-4, p0, t0, p0 - dp, g, r) / mb - 1) < 0.01


def test_valve_lift_and_area():
    assert flows.valve_lift_m(348.0, 348.0, 592.0, 9e-3) == 0.0
    assert abs(flows.valve_lift_m(470.0, 348.0, 592.0, 9e-3) - 9e-3) < 1e-12
    assert flows.valve_lift_m(600.0, 348.0, 592.0, 9e-3) == 0.0
    # exhaust wraps past 720? (128..372 does not); periodic in 720
    assert flows.valve_lift_m(250.0 + 720.0, 128.0, 372.0, 8.5e-3) == flows.valve_lift_m(250.0, 128.0, 372.0, 8.5e-3)
    d = 0.036
    small = flows.valve_effective_area_m2(1e-4, d, 1.0, 1)
    assert abs(small / (math.pi * d * 1e-4) - 1) < 1e-3  # curtain at small lift
    big = flows.valve_effective_area_m2(1.0, d, 1.0, 1)
    assert abs(big / (math.pi * d * d / 4) - 1) < 1e-3  # port area at large lift
    assert flows.valve_effective_area_m2(0.0, d, 0.7, 1) == 0.0
