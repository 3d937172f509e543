"""The genset engine file and the identifications behind it (gain, offset, TDC, rotating inertia).

Synthetic checks first (known truth), then the real motored records of
../shared/data/tue-genset (skipped when absent). The real-data figures asserted here were
measured (see the final report / README "A real engine"):

* gain from the motored cycles with CR 8.5 and 1 bar intake: 14.05..14.93 bar/V over the 8
  motored records (14.39..14.56 on the three slow coast-downs used by default); 13.0 bar/V
  fits 4-6x worse than the free gain, 51.9 bar/V about 130x worse (13 bar rms: impossible);
* TDC: with the engine file's 243.7 deg the remaining shift is -0.13..+0.17 deg;
* rotating inertia 0.0246..0.0250 kg m^2 on the five coast-downs at 1100..1330 rpm, forward
  and reverse regressions within 1 %. NOT reproduced at higher speed: 0.0236 at 1735 rpm,
  0.0201 (reverse 0.0219) at 2410 rpm, 0.0165 (reverse 0.0230) at 2508 rpm right after
  firing (offset drifting 13 bar/s); the speed trend is not explained by the fit's noise
  bias alone (the reverse estimate drops too) - asserted as a documented limitation.
"""
from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from monitor.engine.cylinder import CycleModel
from monitor.engine.geometry import Geometry, volume_array
from monitor.identify.pressure import CalibrationError, model_pressure_at, polytropic_fit
from monitor.realengine.calibration import fit_motored_gain, gain_consistency, motored_inputs
from monitor.realengine.inertia import InertiaError, fit_rotating_inertia, gas_work_j

ENGINE = Path(__file__).resolve().parents[1] / "monitor" / "engine" / "data" / "genset_gx200.toml"
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "tue-genset"
G14 = DATA / "Group 14"
need_data = pytest.mark.skipif(not (DATA / "FILE_SUMMARY_derived.csv").exists(),
                               reason="TU/e genset data not available at ../shared/data/tue-genset")


# --------------------------------------------------------------------------------------------
# the engine file


def test_engine_file_geometry(cfg):
    e = cfg.engine
    assert (e.cylinders, e.bore_mm, e.stroke_mm, e.conrod_mm, e.compression_ratio) == (1, 67.7, 55.0, 84.2, 8.5)
    assert e.displacement_m3 == pytest.approx(math.pi / 4 * 0.0677**2 * 0.055, rel=1e-12)
    assert e.displacement_m3 * 1e6 == pytest.approx(198.0, abs=0.1)  # "196 cm3 class"
    assert e.clearance_volume_m3 == pytest.approx(e.displacement_m3 / 7.5, rel=1e-12)
    assert cfg.wheel.teeth == 60 and cfg.wheel.missing == 2 and cfg.wheel.cam_sensor is False
    assert cfg.inertia.rotating_total_kgm2 == pytest.approx(0.0248, abs=1e-6)


def test_engine_file_every_value_has_a_source():
    """Every key line carries its source: data / identified / GX spec / assumed (or is
    structural: names, counts and lists that follow from 'one cylinder')."""
    structural = {"name", "cylinders", "firing_order", "firing_tdc_deg", "intake_per_cylinder",
                  "exhaust_per_cylinder", "missing", "timer_hz", "timer_bits", "formula", "lower_heating_value",
                  "stoich_air_fuel_ratio", "ethanol_volume_fraction", "shaft", "dynamometer"}
    text = ENGINE.read_text()
    tomllib.loads(text)
    untagged = []
    for line in text.splitlines():
        m = re.match(r"^([a-z_0-9]+)\s*=", line)
        if not m or m.group(1) in structural:
            continue
        comment = line.split("#", 1)[1] if "#" in line else ""
        in_table_header = False
        if not re.search(r"\b(data|identified|GX spec|assumed)\b", comment):
            untagged.append(m.group(1))
        del in_table_header
    # [masses] and [friction]/[walls] are tagged on their table line ("assumed ...")
    table_tagged = set()
    current = None
    for line in text.splitlines():
        h = re.match(r"^\[(\w+)\]\s*(#.*)?$", line)
        if h:
            current = h.group(1) if h.group(2) and "assumed" in h.group(2) else None
            continue
        m = re.match(r"^([a-z_0-9]+)\s*=", line)
        if m and current:
            table_tagged.add(m.group(1))
    assert sorted(set(untagged) - table_tagged) == []


# --------------------------------------------------------------------------------------------
# calibration: synthetic truth


def test_gain_offset_shift_recovered_from_model_trace(cfg):
    """A trace made from the motored model itself with G = 14.2 bar/V, v0 = 1.3 V, shift
    +0.4 deg and 3 mV noise: the separable fit returns them; of the candidate gains the true
    one fits best."""
    rng = np.random.default_rng(7)
    speed = 1300.0
    res = CycleModel(cfg).run(motored_inputs(speed))
    a = np.arange(-360.0, 360.0, 0.5)
    g_true, v0_true, sh_true = 14.2, 1.3, 0.4
    v = model_pressure_at(res.pressure_pa, a + sh_true) / (g_true * 1e5) + v0_true + rng.normal(0, 0.003, a.size)
    fit = fit_motored_gain(cfg, a, v, speed)
    assert fit.gain_bar_per_v == pytest.approx(g_true, rel=3e-3)
    assert fit.offset_v == pytest.approx(v0_true, abs=2e-3)
    assert fit.tdc_shift_deg == pytest.approx(sh_true, abs=0.03)
    assert fit.residual_rms_pa == pytest.approx(0.003 * g_true * 1e5, rel=0.15)
    cons = gain_consistency(cfg, a, v, speed, gains_bar_per_v=(51.9, 13.0, 14.2))
    rms = [c["residual_rms_pa"] for c in cons]
    assert rms[2] < rms[1] < rms[0]
    with pytest.raises(CalibrationError, match="does not follow"):
        fit_motored_gain(cfg, a, -v, speed)
    with pytest.raises(CalibrationError, match="matching"):
        fit_motored_gain(cfg, a[:50], v[:50], speed)


def test_polytropic_fit_exact(cfg):
    a = np.arange(-360.0, 360.0, 0.5)
    vol = volume_array(np.radians(a), Geometry.from_config(cfg))
    v = 2.0e-6 * vol ** -1.27 + 0.8
    pf = polytropic_fit(cfg, a, v)
    assert pf.exponent == pytest.approx(1.27, abs=1e-4)
    assert pf.offset_v == pytest.approx(0.8, abs=1e-5)


# --------------------------------------------------------------------------------------------
# inertia: synthetic truth from the equation of motion


def _simulate_coast(cfg, j_rot, drag_nm, omega0, n_cycles, pitch_eps, timing_noise_s, seed=0):
    """Integrate J(phi) omega domega/dphi + 1/2 J'(phi) omega^2 = T_G(phi) - T_D (derivative
    form, solve_ivp) with a motored model pressure; return tooth-interval data as the
    importer delivers it and the sample-level pressure."""
    from monitor.dynamics.inertia import engine_inertia

    from scipy.interpolate import CubicSpline

    res = CycleModel(cfg).run(motored_inputs(omega0 * 30 / math.pi))
    p720 = res.pressure_pa  # 0..719 deg ATDC
    e = cfg.engine
    # torque and inertia on a fine periodic grid, then splines (the ODE right-hand side is cheap)
    grid = np.linspace(0.0, 4 * math.pi, 7201)
    p = model_pressure_at(p720, np.degrees(grid))
    r, lam = e.crank_radius_m, e.crank_radius_m / e.conrod_m
    sn, cs = np.sin(grid), np.cos(grid)
    tq = (p - 1e5) * e.piston_area_m2 * r * (sn + lam * sn * cs / np.sqrt(1 - lam**2 * sn**2))
    j, dj = engine_inertia(cfg, grid)
    j = j - cfg.inertia.crankshaft + j_rot
    tq[-1], j[-1], dj[-1] = tq[0], j[0], dj[0]  # exactly periodic (round-off at 4 pi)
    tq_s = CubicSpline(grid, tq, bc_type="periodic")
    j_s = CubicSpline(grid, j, bc_type="periodic")
    dj_s = CubicSpline(grid, dj, bc_type="periodic")

    def rhs(phi, y):
        ph = phi % (4 * math.pi)
        w = y[0]
        return [(float(tq_s(ph)) - drag_nm - 0.5 * float(dj_s(ph)) * w * w) / (float(j_s(ph)) * w), 1.0 / w]

    phi0 = -math.pi
    span = 4 * math.pi * n_cycles
    sol = solve_ivp(rhs, (phi0, phi0 + span), [omega0, 0.0], rtol=1e-10, atol=1e-12, dense_output=True,
                    max_step=0.02)
    # teeth every 6 deg (58 per revolution: positions 58, 59 missing), tooth 0 at phi = 10 deg
    ang = []
    tooth = []
    for rev in range(int(span / (2 * math.pi)) + 1):
        for k in range(58):
            a = math.radians(10.0 + 6.0 * k) + 2 * math.pi * rev + phi0
            ang.append(a + math.radians(6.0) * pitch_eps[k])
            tooth.append(k)
    ang = np.array(ang)
    tooth = np.array(tooth)
    keep = ang < phi0 + span
    ang, tooth = ang[keep], tooth[keep]
    t = sol.sol(ang)[1] + np.random.default_rng(seed).normal(0, timing_noise_s, ang.size)
    nominal = ang - np.radians(6.0) * pitch_eps[tooth]
    ok = (np.diff(tooth) == 1) & (tooth[:-1] >= 1) & (tooth[1:] <= 56)
    i = np.flatnonzero(ok)
    om = np.radians(6.0) / np.diff(t)[i]
    mid = np.degrees(0.5 * (nominal[i] + nominal[i + 1]))
    cyc = np.floor((mid - math.degrees(phi0)) / 720.0).astype(int)
    s_ang = np.arange(math.degrees(phi0), math.degrees(phi0 + span), 0.2)
    s_p = model_pressure_at(p720, s_ang)
    return mid, om, tooth[i], cyc, s_ang, s_p, sol


def test_inertia_recovered_from_simulated_coast_down(cfg):
    """J_rot = 0.025 kg m^2, drag 1.1 N m, 1300 rpm, 3 cycles, wheel pitch errors up to
    +-1 % and 0.2 us edge jitter: the fit returns J within 0.5 %, the drag within 3 %
    and the pitch errors (correlation > 0.99); without the pitch terms it is worse."""
    rng = np.random.default_rng(3)
    eps = rng.uniform(-0.01, 0.01, 58)
    eps -= eps.mean()
    mid, om, tooth, cyc, s_ang, s_p, _ = _simulate_coast(cfg, 0.025, 1.1, 1300 * math.pi / 30, 3, eps, 2e-7)
    fit = fit_rotating_inertia(cfg, mid, om, tooth, cyc, s_ang, s_p)
    assert fit.rotating_inertia_kgm2 == pytest.approx(0.025, rel=5e-3)
    assert fit.reverse_inertia_kgm2 == pytest.approx(0.025, rel=5e-3)
    assert np.allclose(fit.drag_torque_nm, 1.1, rtol=0.03)
    used = np.unique(tooth)
    e_int = eps[used + 1] - eps[used]  # tooth k's position error 6 deg * eps[k]: interval k -> k+1
    assert np.corrcoef(fit.pitch_error, e_int - e_int.mean())[0, 1] > 0.99
    plain = fit_rotating_inertia(cfg, mid, om, tooth, cyc, s_ang, s_p, pitch_terms=False)
    assert abs(plain.rotating_inertia_kgm2 / 0.025 - 1) > 2 * abs(fit.rotating_inertia_kgm2 / 0.025 - 1)
    # noise-free and pitch-error-free: what remains is the method's own approximation, the
    # interval-mean (harmonic-mean) speed taken at mid interval: O(pitch^2 omega''/omega),
    # about (6 deg)^2 / 24 * 4 % / (40 deg)^2 ~ 4e-5 in omega, i.e. ~1e-3 in J here (measured 1.03e-3)
    mid, om, tooth, cyc, s_ang, s_p, _ = _simulate_coast(cfg, 0.025, 1.1, 1300 * math.pi / 30, 2, np.zeros(58), 0.0)
    exact = fit_rotating_inertia(cfg, mid, om, tooth, cyc, s_ang, s_p)
    assert exact.rotating_inertia_kgm2 == pytest.approx(0.025, rel=2e-3)


def test_gas_work_closed_form(cfg):
    """Constant pressure 3 bar over a stroke: W = (p - p_cc) * swept volume."""
    a = np.linspace(0.0, 180.0, 2001)
    w = gas_work_j(cfg, a, np.full(a.size, 3e5))
    assert w[-1] == pytest.approx(2e5 * cfg.engine.displacement_m3, rel=1e-9)
    with pytest.raises(InertiaError, match="non-finite"):
        gas_work_j(cfg, a, np.full(a.size, np.nan))
    with pytest.raises(InertiaError, match="span"):
        fit_rotating_inertia(cfg, np.arange(100.0) + 1e3, np.ones(100), np.arange(100) % 50, np.zeros(100), a,
                             np.full(a.size, 1e5))


# --------------------------------------------------------------------------------------------
# the real motored records


def _records(cfg, names):
    from monitor.realengine.genset import calibrate_record, record_inertia
    from monitor.daq_import import DaqOptions, analyse_file

    out = {}
    for n in names:
        fi = analyse_file(G14 / n, cfg, DaqOptions(), keep_signals=True)
        cal = calibrate_record(cfg, fi)
        out[n] = (fi, cal, record_inertia(cfg, fi, cal))
    return out


SLOW_COAST = ["EngineOff/ENGINEOFF3.txt.gz", "EngineOff/ENGINEOFF5.txt.gz", "EngineOffFinal/ENGINEOFF4.txt.gz"]
ALL_MOTORED = ["E0/E0FullLoad/E0FULLOAD4EngineOff.txt.gz", "E5/E5FullLoad/E5FULLOAD4EngineOff.txt.gz",
               "EngineOff/ENGINEOFF.txt.gz", "EngineOff/ENGINEOFF2.txt.gz", "EngineOff/ENGINEOFF3.txt.gz",
               "EngineOff/ENGINEOFF5.txt.gz", "EngineOff/ENGINEOFF6.txt.gz", "EngineOffFinal/ENGINEOFF4.txt.gz"]


@need_data
def test_real_calibration_and_inertia_stable(cfg):
    """Three slow coast-downs (1240-1330 rpm): gain, TDC and inertia agree (measured spreads:
    gain 14.39-14.56 bar/V, shift -0.13..-0.01 deg, J 0.0246-0.0250 kg m^2)."""
    recs = _records(cfg, SLOW_COAST)
    gains = np.array([c.fit.gain_bar_per_v for _, c, _ in recs.values()])
    shifts = np.array([c.fit.tdc_shift_deg for _, c, _ in recs.values()])
    js = np.array([j.rotating_inertia_kgm2 for _, _, j in recs.values()])
    assert np.all((gains > 14.2) & (gains < 14.7)) and np.ptp(gains) < 0.25
    assert np.all(np.abs(shifts) < 0.3) and np.ptp(shifts) < 0.25
    assert np.all((js > 0.0240) & (js < 0.0256)) and np.ptp(js) / js.mean() < 0.03
    for name, (_fi, cal, j) in recs.items():
        f = cal.fit
        assert f.residual_rms_pa < 0.13e5, name
        # the model-free polytropic offset agrees with the model-based one (0.02 V measured)
        assert abs(cal.polytropic_offset_v - f.offset_v) < 0.04, name
        assert 1.15 < cal.polytropic_exponent < 1.3, name
        # intake BDC close to the assumed 1 bar (measured 1.10-1.12 bar)
        assert 0.95e5 < f.bdc_pressure_pa < 1.2e5, name
        # forward and reverse regressions agree: the estimate is well conditioned here
        assert abs(j.reverse_inertia_kgm2 / j.rotating_inertia_kgm2 - 1) < 0.02, name
        assert np.all((j.drag_torque_nm > 0.9) & (j.drag_torque_nm < 1.3)), name
        assert j.speed_dip > 0.1, name
        assert abs(cal.offset_drift_v_per_s * f.gain_bar_per_v) < 2.0, name  # bar/s within a record
        cons = gain_consistency(cfg, cal.motored.angle_atdc_deg, cal.motored.mean_v, cal.motored.mean_speed_rpm)
        r519, r130 = (c["residual_rms_pa"] for c in cons)
        assert r130 > 3 * f.residual_rms_pa and r519 > 50 * f.residual_rms_pa, name


@need_data
@pytest.mark.slow
def test_real_all_motored_records(cfg):
    """All eight motored records: the gain and TDC are stable; the inertia is stable at low
    speed but falls with speed (documented limitation, see the module docstring); the
    assumed slider-crank masses hardly matter (the pitch terms absorb the 2nd order)."""
    from monitor.realengine.genset import record_inertia

    recs = _records(cfg, ALL_MOTORED)
    gains = np.array([c.fit.gain_bar_per_v for _, c, _ in recs.values()])
    shifts = np.array([c.fit.tdc_shift_deg for _, c, _ in recs.values()])
    assert np.all((gains > 13.9) & (gains < 15.1)) and gains.std() < 0.35
    assert np.all((shifts > -0.25) & (shifts < 0.3)) and shifts.std() < 0.15
    slow = {n: r for n, r in recs.items() if r[1].motored.mean_speed_rpm < 1400}
    assert len(slow) == 5
    j_slow = np.array([j.rotating_inertia_kgm2 for _, _, j in slow.values()])
    assert np.all((j_slow > 0.0244) & (j_slow < 0.0254))
    fi, cal, j2 = recs["EngineOff/ENGINEOFF2.txt.gz"]
    assert cal.motored.mean_speed_rpm > 2300
    assert j2.rotating_inertia_kgm2 < 0.9 * j_slow.mean()
    assert j2.reverse_inertia_kgm2 < 0.93 * j_slow.mean()  # not only the forward estimate's noise bias
    fi, cal, _ = recs["EngineOff/ENGINEOFF3.txt.gz"]
    j_masses = [record_inertia(cfg, fi, cal, mass_scale=m).rotating_inertia_kgm2 for m in (0.0, 1.0, 2.0)]
    assert np.ptp(j_masses) / j_masses[1] < 0.02
