"""The method on the real genset (monitor/realengine/study.py, speedtrace.py).

Synthetic checks of the pieces first (interval operator, model-free IMEP, pressure fit with
free start of combustion / intake pressure), then the real records of
../shared/data/tue-genset (skipped when absent). Real-data figures asserted here were
measured with ``python -m benchmarks.genset_study`` (README "A real engine"):

* the coast-down pitch errors (0.69 % rms) are repeatable between records (0.02-0.1 % apart)
  and halve the tooth-to-tooth roughness of the fired trace (5.9 -> 2.3 rad/s rms 2nd difference
  at E0 full load);
* every load point's pressure-based and speed-based fits converge (LM success flag);
* at full load the pressure fit with the declared CR 8.5 puts the start of combustion on its
  earliest bound; with the compression ratio freed it finds 9.5 on every record and a
  plausible start of combustion (documented, not explained: see the README).
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from monitor.engine.cylinder import CycleInputs, CycleModel, ModelOptions
from monitor.identify.pressure import PressureTrace, fit_pressure
from monitor.realengine.speedtrace import IntervalOperator
from monitor.realengine.study import measured_imep_pa

ROOT = Path(__file__).resolve().parents[1]
ENGINE = ROOT / "monitor" / "engine" / "data" / "genset_gx200.toml"
DATA = ROOT.parent / "shared" / "data" / "tue-genset"
need_data = pytest.mark.skipif(not (DATA / "FILE_SUMMARY_derived.csv").exists(),
                               reason="TU/e genset data not available at ../shared/data/tue-genset")


def test_interval_operator_exact_means():
    """Interval means of omega = w0 (1 + a sin(k phi)) against the integral done by brute force."""
    phi = np.arange(720.0)
    w = 300.0 * (1 + 0.04 * np.sin(np.radians(phi)) + 0.01 * np.sin(np.radians(4 * phi)))
    start = np.arange(3.0, 700.0, 6.0)
    start = start[(start % 360 < 320)]  # a hole, as at the wheel gap
    op = IntervalOperator(start, start + 6.0)
    got = op.interval_means(w)
    fine = np.linspace(0, 720, 720 * 200, endpoint=False)
    wf = 300.0 * (1 + 0.04 * np.sin(np.radians(fine)) + 0.01 * np.sin(np.radians(4 * fine)))
    ref = np.array([1.0 / np.mean(1.0 / wf[(fine >= s) & (fine < s + 6.0)]) for s in start])  # harmonic mean
    assert np.max(np.abs(got - ref)) < 2e-3  # rad/s, on 300
    # constant speed stays constant through the whole operator
    flat = op(np.full(720, 250.0))
    assert np.max(np.abs(flat - 250.0)) < 1e-9
    # the grid trace passes through the interval means at the mid angles
    g = op.to_grid(got)
    mid = (start + 3.0).astype(int)
    assert np.max(np.abs(g[mid] - got)) < 1e-9


def test_measured_imep_closed_form(cfg):
    """A pressure raised by dp on the expansion stroke only: net IMEP = dp (trapezoid), and an
    offset integrates to zero."""
    a = np.arange(-360.0, 360.0, 0.5)
    dp = 5.0e5
    p = np.full(a.size, 1.0e5) + np.where((a > 0) & (a < 180), dp, 0.0)
    assert measured_imep_pa(cfg, a, p) == pytest.approx(dp, rel=2e-2)
    assert measured_imep_pa(cfg, a, p + 3.3e6) == pytest.approx(measured_imep_pa(cfg, a, p), abs=1e-3)


def test_fit_pressure_frees_soc_and_intake_pressure(cfg):
    """A model trace with a known start of combustion, intake pressure and a 30 bar sensor
    offset: recovered from starts 4 deg / 20 % off."""
    truth = CycleInputs(speed_rpm=3000.0, intake_pressure_pa=0.8e5, soc_deg_atdc=-12.0, form_factor=2.5,
                        duration_deg=70.0, cf_heat=1.2)
    p = CycleModel(cfg, ModelOptions(tol_rel=1e-9)).run(truth).pressure_pa
    a = np.arange(720.0)
    tr = PressureTrace(a, p + 30e5)
    start = replace(truth, soc_deg_atdc=-16.0, intake_pressure_pa=1.0e5, form_factor=None, duration_deg=None,
                    cf_heat=1.0)
    pf = fit_pressure(cfg, tr, start, free=("soc_deg_atdc", "intake_pressure_pa"), offset_start="median",
                      rel_bounds={"form_factor": 0.6, "duration_deg": 0.5, "cf_heat": 0.8})
    assert pf.fit.success
    assert pf.extra["soc_deg_atdc"] == pytest.approx(-12.0, abs=0.05)
    assert pf.extra["intake_pressure_pa"] == pytest.approx(0.8e5, rel=2e-3)
    assert pf.offset_pa == pytest.approx(30e5, abs=300.0)
    assert pf.form_factor == pytest.approx(2.5, rel=5e-3)
    assert pf.duration_deg == pytest.approx(70.0, rel=5e-3)
    assert pf.cf_heat == pytest.approx(1.2, rel=2e-2)
    with pytest.raises(ValueError, match="cannot free"):
        fit_pressure(cfg, tr, start, free=("lambda_",))


def test_fit_pressure_bad_input(cfg):
    """Malformed options and a start the model refuses give clear errors before any fit."""
    p = CycleModel(cfg, ModelOptions(tol_rel=1e-7)).run(CycleInputs(speed_rpm=3000.0)).pressure_pa
    tr = PressureTrace(np.arange(720.0), p)
    inp = CycleInputs(speed_rpm=3000.0)
    with pytest.raises(ValueError, match="offset_start"):
        fit_pressure(cfg, tr, inp, offset_start="mean")
    with pytest.raises(ValueError, match="offset_box_pa"):
        fit_pressure(cfg, tr, inp, offset_box_pa=0.0)
    # start of combustion + duration past exhaust valve opening (135 deg ATDC in the engine file)
    with pytest.raises(ValueError, match="after exhaust valve opening"):
        fit_pressure(cfg, tr, replace(inp, soc_deg_atdc=10.0), free=("soc_deg_atdc",), start={"duration_deg": 130.0})


# --------------------------------------------------------------------------------------------
# the real records


@pytest.fixture(scope="module")
def calibration(cfg):
    from benchmarks.genset_study import calibrate

    return calibrate(cfg, log=lambda s: None)


def _records(cfg, blend, load, gain):
    from benchmarks.genset_study import point_files
    from monitor.daq_import import DaqOptions, analyse_file

    return [analyse_file(f, cfg, DaqOptions(pressure_gain_bar_per_v=gain)) for f in point_files(blend, load)]


@need_data
def test_real_pitch_correction_and_trace(cfg, calibration):
    from monitor.realengine.speedtrace import interval_trace, speed_noise_rad_s

    eps = calibration["pitch_error"]
    assert 0.004 < calibration["pitch_error_rms"] < 0.01
    assert calibration["gain_spread_bar_per_v"] < 0.25
    recs = _records(cfg, "E0", "FullLoad", calibration["gain_bar_per_v"])
    raw = interval_trace(recs, None)
    cor = interval_trace(recs, eps)
    assert cor.n_cycles >= 35 and cor.start_deg.size >= 108  # 110 regular intervals per cycle at most
    rough = [float(np.sqrt(np.mean(np.diff(t.omega_rad_s, 2) ** 2))) for t in (raw, cor)]
    assert rough[1] < 0.5 * rough[0], rough
    # single-cylinder ripple: 7-9 % peak to peak at full load (data README: about 8 %)
    om = cor.omega_rad_s
    assert 0.07 < np.ptp(om) / om.mean() < 0.10
    assert speed_noise_rad_s(cor) < 0.5


@need_data
def test_real_all_points_converge(cfg, calibration):
    """Pressure-based and speed-based fits converge at every load point and blend (no
    diagnosis here: benchmarks/genset_study.py runs it)."""
    from benchmarks.genset_study import BLENDS, LOADS
    from monitor.realengine.study import fuel_for, study_point

    g = calibration["gain_bar_per_v"]
    for blend in BLENDS:
        for load in LOADS:
            c = fuel_for(cfg, BLENDS[blend])
            st = study_point(c, f"{blend}-{load}", _records(c, blend, load, g), g, calibration["pitch_error"],
                             diagnose=False, free_compression_ratio=False)
            assert all(p["success"] for p in st.pressure), st.name
            assert st.speed["success"], st.name
            assert len(st.pressure) >= 3, st.name
            # the fits explain most of the signal (measured: pressure residual 1.0-3.1 % of the
            # peak, speed residual 7.1-15.7 % of the peak-to-peak ripple, largest at no load
            # where the ripple is smallest; a fit that failed to follow would be near 30-50 %)
            for p in st.pressure:
                assert p["residual_rms_pa"] < 1 / 12 * p["peak_pressure_measured_pa"], (st.name, p["source"])
            assert st.speed["residual_rms_rad_s"] < 0.2 * st.speed["ripple_pp_meas_rad_s"], st.name
            assert math.isfinite(st.pressure_mean("imep_measured_pa"))


@need_data
def test_real_full_load_compression_ratio_check(cfg, calibration):
    """Full load: with CR 8.5 the start of combustion goes to its earliest bound on most
    records; with the compression ratio freed it is 9.2-9.9 on every record and the start
    of combustion moves to -25..-5 deg ATDC (measured 9.47-9.57, -17.6..-15.0)."""
    from monitor.realengine.study import pressure_reference

    recs = _records(cfg, "E0", "FullLoad", calibration["gain_bar_per_v"])
    prs = [pressure_reference(cfg, r, calibration["gain_bar_per_v"]) for r in recs]
    assert sum(p["active_bounds"].get("soc_deg_atdc") == "lower" for p in prs) >= 2
    for p in prs:
        c = p["cr_free"]
        assert 9.2 < c["compression_ratio"] < 9.9, p["source"]
        assert -25.0 < c["soc_deg_atdc"] < -5.0, p["source"]
        assert c["residual_rms_pa"] < p["residual_rms_pa"], p["source"]
