"""Friction models: Ocvirk bearing (closed forms vs numerical integration), cam profile, group formulas, FMEP.

The FMEP check at 3000 rpm WOT uses the synthetic fired pressure of test_dynamics_synth
(IMEP 10 bar, peak ~54 bar at ~12 deg ATDC). With the FrictionTable defaults the detailed
model gives FMEP ~1.09 bar (rings ~0.36, skirt ~0.13, bearings ~0.29, cam-tappet ~0.07,
auxiliaries ~0.25 bar) against ~1.32 bar from Chen-Flynn. The defaults of the ring
coefficient, skirt clearance and auxiliaries were chosen for plausible group shares (see
FrictionTable), so this is a plausibility check, not a validation against a measurement.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize

from monitor.engine.config import EngineConfigError
from monitor.dynamics import friction as fr
from monitor.dynamics.crank import simulate_crank
from test_dynamics_synth import fired_pressures

MU, R, L, C = 0.0154, 0.025, 0.018, 30e-6


# ---------------------------------------------------------------- Ocvirk bearing

def test_ocvirk_public_table_value():
    """eps = 0.5: W c^2 / (mu Omega R L^3) = 0.750381 and psi = 53.68 deg (public table, section 12)."""
    w = fr.ocvirk_load_n(0.5, 1.0, 1.0, 1.0, 1.0, 1.0)
    assert w == pytest.approx(0.750381, abs=2e-6)
    assert math.degrees(fr.ocvirk_attitude_angle_rad(0.5)) == pytest.approx(53.68, abs=0.01)


def _numerical_bearing(eps: float, omega: float) -> tuple[float, float]:
    """Load and journal friction torque by integrating the short-bearing pressure and shear fields."""
    u = omega * R

    def p(th, z):
        return 3 * MU * u / (R * C**2) * (L**2 / 4 - z**2) * eps * math.sin(th) / (1 + eps * math.cos(th)) ** 3

    opts = dict(epsabs=0, epsrel=1e-11)
    # load components along and across the line of centres (pressure in 0 < theta < pi)
    w_par = integrate.dblquad(lambda z, th: -p(th, z) * math.cos(th) * R, 0, math.pi, -L / 2, L / 2, **opts)[0]
    w_perp = integrate.dblquad(lambda z, th: p(th, z) * math.sin(th) * R, 0, math.pi, -L / 2, L / 2, **opts)[0]
    load = math.hypot(w_par, w_perp)
    # shear on the journal: Couette mu U / h over the full film, Poiseuille (h/2R) dp/dtheta over the pressure film
    h = lambda th: C * (1 + eps * math.cos(th))  # noqa: E731
    couette = integrate.quad(lambda th: MU * u / h(th) * R * L * R, 0, 2 * math.pi, epsrel=1e-12)[0]

    def dpdth(th, z, d=1e-6):
        return (p(th + d, z) - p(th - d, z)) / (2 * d)

    pois = integrate.dblquad(lambda z, th: h(th) / (2 * R) * dpdth(th, z) * R * R, 1e-9, math.pi - 1e-9,
                             -L / 2, L / 2, epsabs=0, epsrel=1e-9)[0]
    return load, couette + pois


@pytest.mark.parametrize("eps", [0.2, 0.6, 0.9])
def test_ocvirk_closed_forms_match_numerical_integration(eps):
    omega = 300.0
    load, torque = _numerical_bearing(eps, omega)
    assert fr.ocvirk_load_n(eps, MU, omega, R, L, C) == pytest.approx(load, rel=1e-7)
    assert fr.ocvirk_friction_torque_nm(load, MU, omega, R, L, C) == pytest.approx(torque, rel=1e-6)


def test_ocvirk_eccentricity_inverts_the_load():
    for eps in (1e-6, 1e-3, 0.1, 0.5, 0.9, 0.99, 0.9999, 0.999999):
        w = fr.ocvirk_load_n(eps, MU, 314.0, R, L, C)
        got = fr.ocvirk_eccentricity(w, MU, 314.0, R, L, C)
        assert got == pytest.approx(eps, rel=1e-9)
        assert 1 - got == pytest.approx(1 - eps, rel=1e-6)


def test_kernel_bearing_table_matches_closed_form():
    """The kernel's tabulated torque (Hermite, table in ln tau) vs the closed form with eps by root finding."""
    bt = fr.BearingTable.build(MU, R, L, C, 0.0)
    for omega in (30.0, 314.0, 600.0):
        for load in (0.0, 1.0, 50.0, 500.0, 5e3, 2e4, 1e5, 1e7):
            lam0 = MU * omega * R * L**3 / (4 * C**2)
            if load == 0.0:
                eps, z = 0.0, 1.0
            else:  # root in w = 1 - eps on a log scale, so that 1 - eps^2 keeps its digits near eps = 1

                def g(lnw, load=load, lam0=lam0):
                    w = math.exp(lnw)
                    e, zz = 1 - w, w * (2 - w)
                    return math.log(e) - 2 * math.log(zz) + 0.5 * math.log(math.pi**2 * zz + 16 * e * e) - math.log(
                        load / lam0)

                lnw = optimize.brentq(g, -60.0, math.log(1 - 1e-12), xtol=1e-14, rtol=1e-15)
                w = math.exp(lnw)
                eps, z = 1 - w, w * (2 - w)
                if eps < 1e-3:  # small eps: solve for eps directly
                    eps = optimize.brentq(lambda e, load=load, lam0=lam0: math.log(fr.ocvirk_load_factor(e)) - math.log(load / lam0),
                                          1e-300, 0.5, xtol=1e-300, rtol=1e-15)
                    z = (1 - eps) * (1 + eps)
            exact = 2 * math.pi * MU * omega * R**3 * L / (C * math.sqrt(z)) + 0.5 * eps * C * load * math.sin(
                math.atan2(math.pi * math.sqrt(z), 4 * eps))
            assert bt.torque_nm(load, omega) == pytest.approx(exact, rel=1e-8)


def test_bearing_light_load_is_petroff_and_mixed_friction_adds():
    bt = fr.BearingTable.build(MU, R, L, C, 1e-6)
    petroff = 2 * math.pi * MU * 314.0 * R**3 * L / C
    assert bt.torque_nm(1e-3, 314.0) == pytest.approx(petroff, rel=1e-9)
    # at a very high load the minimum film falls below 1 um: boundary friction f_b W R (1 - h/h_mix) appears
    w = 2e6
    eps = fr.ocvirk_eccentricity(w, MU, 314.0, R, L, C)
    h_min = C * (1 - eps)
    assert h_min < 1e-6
    hydro = bt.torque_nm(w, 314.0, 0.0, 1e-6)
    mixed = bt.torque_nm(w, 314.0, 0.05, 1e-6)
    assert mixed - hydro == pytest.approx(0.05 * w * R * (1 - h_min / 1e-6), rel=1e-6)


# ---------------------------------------------------------------- cam lobe

def test_cam_lobe_timing_lift_and_convexity(engine):
    v = engine.valves
    lobes = fr.cam_lobes(engine)
    assert len(lobes) == v.intake_per_cylinder + v.exhaust_per_cylinder
    for lobe, (op, cl, lmax) in zip(lobes, [(v.intake_open_deg, v.intake_close_deg, v.intake_max_lift_mm),
                                            (v.exhaust_open_deg, v.exhaust_close_deg, v.exhaust_max_lift_mm)]):
        ang = np.arange(0.0, 720.0, 0.05)
        lift, d1, d2 = lobe.lift(ang)
        inside = (ang > op + 1e-9) & (ang < cl - 1e-9)
        assert np.all(lift[inside] > 0) and np.all(lift[~inside] == 0)
        assert lift.max() == pytest.approx(lmax * 1e-3, rel=1e-9)
        assert ang[np.argmax(lift)] == pytest.approx(0.5 * (op + cl), abs=0.05)
        # derivatives with respect to cam angle (= crank angle / 2) vs finite differences
        hc = math.radians(0.05) / 2
        fd1 = np.gradient(lift, hc)
        fd2 = np.gradient(d1, hc)
        core = inside & (ang > op + 1) & (ang < cl - 1)
        assert np.max(np.abs(d1[core] - fd1[core])) < 1e-4 * np.max(np.abs(d1))
        assert np.max(np.abs(d2[core] - fd2[core])) < 1e-3 * np.max(np.abs(d2))
        # convex for the flat tappet: radius of curvature r_b + L + L'' > 0
        rb = engine.friction.cam_base_radius_mm * 1e-3
        assert np.min(rb + lift + d2) > 0
        assert np.min(rb + lift + d2) == pytest.approx(lobe.min_radius_of_curvature_m, rel=1e-3)


def test_cam_not_convex_raises(engine):
    bad = engine.replace(friction={"cam_base_radius_mm": 6.0})
    with pytest.raises(EngineConfigError, match="not convex"):
        fr.cam_lobes(bad)


# ---------------------------------------------------------------- group formulas at single angles

def _single(engine):
    return engine.replace(engine={"cylinders": 1, "firing_tdc_deg": [0.0], "firing_order": [1]},
                          friction={"main_bearings": 2})


def test_ring_and_skirt_formulas_at_one_angle(engine):
    """Ring and skirt torque at 70 deg ATDC, 30 bar, 3000 rpm, recomputed from the documented formulas."""
    cfg = _single(engine)
    f, e = cfg.friction, cfg.engine
    phi, om, p = math.radians(70.0), 314.159, 30e5
    got = fr.friction_torques(cfg, [phi], om, [[p]])
    mu = fr.vogel_viscosity_pa_s(f.oil_temperature_c + f.piston_oil_temperature_rise_c, f.vogel_a_pa_s,
                                 f.vogel_b_c, f.vogel_c_c)
    r, l = e.crank_radius_m, e.conrod_m
    lam = r / l
    sp = r * (math.sin(phi) + lam * math.sin(phi) * math.cos(phi) / math.sqrt(1 - (lam * math.sin(phi)) ** 2))
    u = sp * om
    b = e.bore_m
    rings = [(f.ring_width_mm * 1e-3, f.ring_tension_n, 1.0), (f.ring_width_mm * 1e-3, f.ring_tension_n,
                                                              f.second_ring_gas_fraction),
             (f.oil_ring_width_mm * 1e-3, f.oil_ring_tension_n, 0.0)]
    force = 0.0
    for w, ft, g in rings:
        pr = 2 * ft / (b * w) + g * (p - 1e5)
        s = mu * u / (pr * w)
        force += (f.ring_hydro_coeff * math.sqrt(s) + f.ring_boundary_coeff * math.exp(-s / f.ring_transition_duty)) \
            * math.pi * b * w * pr
    assert got["ring"][0] == pytest.approx(force * sp, rel=1e-12)
    # skirt: side force from gas and inertia, inclined-pad film capped by the clearance
    m_osc = cfg.masses.piston_kg + cfg.masses.conrod_kg * cfg.masses.conrod_cg_from_big_end_mm * 1e-3 / l
    q = 1 - (lam * math.sin(phi)) ** 2
    spp = r * (math.cos(phi) + lam * (math.cos(2 * phi) + lam**2 * math.sin(phi) ** 4) / q**1.5)
    side = abs(((p - 1e5) * e.piston_area_m2 - m_osc * spp * om**2) * lam * math.sin(phi) / math.sqrt(q))
    bsk = f.skirt_arc_deg / 360 * math.pi * b
    lsk = f.skirt_length_mm * 1e-3
    c = f.skirt_clearance_um * 1e-6
    h = min(c, lsk * math.sqrt(6 * 0.0267 * mu * u * bsk / side))
    fsk = mu * u * bsk * lsk * (1 / h + 1 / (2 * c - h)) + f.skirt_boundary_coeff * side * max(
        0.0, 1 - h / (f.skirt_mixed_film_um * 1e-6))
    assert got["skirt"][0] == pytest.approx(fsk * sp, rel=1e-12)
    assert got["aux"][0] == pytest.approx(f.aux_torque_nm + f.aux_torque_per_rad_s * om, rel=1e-12)


def test_valvetrain_only_while_a_valve_is_open(engine):
    cfg = _single(engine)
    ang = np.radians(np.arange(0.0, 720.0, 1.0))
    p = np.full((1, ang.size), 1e5)
    got = fr.friction_torques(cfg, ang, 300.0, p)["valvetrain"]
    deg = np.degrees(ang)
    v = cfg.valves
    open_ = ((deg > v.intake_open_deg) & (deg < v.intake_close_deg)) | (
        (deg > v.exhaust_open_deg) & (deg < v.exhaust_close_deg))
    assert np.all(got[~open_] == 0.0)
    assert np.all(got[open_] > 0.0)


def test_torques_nonnegative_scales_linear_and_validated(engine):
    ang = np.radians(np.arange(0.0, 720.0, 2.0))
    rng = np.random.default_rng(1)
    p = 1e5 + rng.uniform(0, 50e5, (4, ang.size))
    base = fr.friction_torques(engine, ang, 300.0, p)
    for g in fr.GROUPS:
        assert np.all(base[g] >= 0.0)
        assert np.max(base[g]) > 0.0
    doubled = fr.friction_torques(engine, ang, 300.0, p, friction_scales={"bearing": 2.0, "ring": 0.0})
    assert np.allclose(doubled["bearing"], 2 * base["bearing"], rtol=1e-14)
    assert np.all(doubled["ring"] == 0.0)
    assert np.allclose(doubled["skirt"], base["skirt"], rtol=0)
    with pytest.raises(fr.FrictionModelError, match="unknown friction scale"):
        fr.friction_torques(engine, ang, 300.0, p, friction_scales={"piston": 1.0})
    with pytest.raises(fr.FrictionModelError, match=">= 0"):
        fr.friction_torques(engine, ang, 300.0, p, friction_scales={"ring": -1.0})
    with pytest.raises(fr.FrictionModelError, match="omega"):
        fr.friction_torques(engine, ang, 0.0, p)
    with pytest.raises(fr.FrictionModelError, match="crank_pressures_pa"):
        fr.friction_torques(engine, ang, 300.0, p[:2])


def test_bad_friction_data(engine):
    with pytest.raises(EngineConfigError, match="ring_count"):
        fr.FrictionParams.from_config(engine.replace(friction={"ring_count": 0}))
    with pytest.raises(EngineConfigError, match="vogel"):
        fr.FrictionParams.from_config(engine.replace(friction={"vogel_c_c": 0.0, "oil_temperature_c": -20.0}))
    with pytest.raises(EngineConfigError, match="second_ring_gas_fraction"):
        fr.FrictionParams.from_config(engine.replace(friction={"second_ring_gas_fraction": 1.5}))
    with pytest.raises(EngineConfigError, match="cam_width_mm"):
        fr.FrictionParams.from_config(engine.replace(friction={"cam_width_mm": 0.0}))


# ---------------------------------------------------------------- mean values

def test_chen_flynn_formula(engine):
    c_m = 2 * engine.engine.stroke_m * 3000 / 60
    expect = (0.4 + 0.005 * 55 + 0.09 * c_m + 0.0009 * c_m**2) * 1e5
    assert fr.chen_flynn_fmep_pa(engine, 55e5, 3000.0) == pytest.approx(expect, rel=1e-12)
    assert fr.mean_torque_from_mep_nm(engine, 1e5) == pytest.approx(
        1e5 * 4 * engine.engine.displacement_m3 / (4 * math.pi), rel=1e-12)
    with pytest.raises(fr.FrictionModelError):
        fr.chen_flynn_fmep_pa(engine, -1.0, 3000.0)


def test_fmep_plausible_at_3000_rpm_wot(engine):
    """FMEP 1.0-2.0 bar at 3000 rpm WOT; every group contributes; Chen-Flynn within +-40 %."""
    p = fired_pressures(engine)
    assert 50e5 < p.max() < 60e5
    res = simulate_crank(engine, p, 3000.0)
    assert 1.0e5 <= res.fmep_pa <= 2.0e5
    assert sum(res.fmep_groups_pa.values()) == pytest.approx(res.fmep_pa, rel=1e-12)
    for g in fr.GROUPS:
        assert res.fmep_groups_pa[g] > 0.02e5
    # piston group (rings + skirt) is the largest share in published SI breakdowns
    assert res.fmep_groups_pa["ring"] + res.fmep_groups_pa["skirt"] > 0.35 * res.fmep_pa
    cf = simulate_crank(engine, p, 3000.0, friction_model="chen_flynn")
    assert 0.6 < res.fmep_pa / cf.fmep_pa < 1.4


def test_fmep_rises_with_speed(engine):
    p = fired_pressures(engine)
    f = [simulate_crank(engine, p, n).fmep_pa for n in (1500.0, 3000.0, 5000.0)]
    assert f[0] < f[1] < f[2]


def test_friction_png(engine, tmp_path):
    from monitor.dynamics import plot_friction_png

    res = simulate_crank(engine, fired_pressures(engine), 3000.0)
    out = plot_friction_png(res, tmp_path / "friction.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000
    with pytest.raises(ValueError, match="no friction groups"):
        plot_friction_png(simulate_crank(engine, fired_pressures(engine), 3000.0, friction_model="none"),
                          tmp_path / "x.png")
