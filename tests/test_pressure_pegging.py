"""Polytropic pegging of an unpegged pressure trace before the pressure fit (issue 16).

``monitor/identify/pressure.py``: ``polytropic_peg`` (p V^n = const through the compression
stroke, Randolph 1990, SAE 900170), ``fit_pressure(..., offset_start="polytropic")`` and
``pegging_plan`` (does the trace need it?), used by ``monitor.analysis._pressure_fits``.
Model traces first (the cycle model of the genset engine file), then one real genset record
through ``monitor import-daq`` / ``analyze_recording`` (skipped without the data).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from monitor.engine.cylinder import CycleInputs, CycleModel
from monitor.identify.pressure import (PEG_TOLERANCE, PressureTrace, fit_pressure, model_pressure_at, pegging_plan,
                                       polytropic_peg)

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "tue-genset"
RECORD = DATA / "Group 14" / "E0" / "E0FullLoad" / "E0FULLOAD1.txt.gz"

#: a raw piezo channel's offset of the size the genset records show (21-29 bar at 13 bar/V)
OFFSET_PA = 25e5
#: bias of the constant-n line on the cycle model's compression: heat transfer and gamma(T)
#: bend the model's compression away from one polytrope, and the fitted line puts the offset
#: 0.09 x the intake pressure low (measured at 0.4 and 1.0 bar, 1500 and 3000 rpm, fired and
#: motored, genset and M202 engine files: -0.087..-0.093). The bound is that plus a third for
#: what this test's trace adds (the 0.5 deg grid, another load): 0.12 x the intake pressure,
#: about 1/200 of the offset it removes.
PEG_BIAS_BOUND = 0.12


ENGINE = ROOT / "monitor" / "engine" / "data" / "genset_gx200.toml"  # the conftest's cfg


def _model_trace(cfg, inputs: CycleInputs, offset_pa: float, step_deg: float = 0.5) -> PressureTrace:
    p = CycleModel(cfg).run(inputs).pressure_pa
    a = np.arange(0.0, 720.0, step_deg)
    return PressureTrace(a, model_pressure_at(p, a) + offset_pa)


@pytest.mark.parametrize("intake_pa", [0.5e5, 1.0e5])
def test_polytropic_peg_recovers_a_known_offset(cfg, intake_pa):
    inputs = CycleInputs(speed_rpm=3000.0, intake_pressure_pa=intake_pa, fired=True, form_factor=3.0,
                         duration_deg=70.0)
    peg = polytropic_peg(cfg, _model_trace(cfg, inputs, OFFSET_PA))
    assert abs(peg.offset_pa - OFFSET_PA) < PEG_BIAS_BOUND * intake_pa, peg
    assert peg.exponent_fitted and 1.2 < peg.exponent < 1.4
    # the pegged trace at intake BDC is the in-cylinder intake pressure (+ the same bias)
    assert abs(peg.bdc_pressure_pa - intake_pa) < PEG_BIAS_BOUND * intake_pa
    # the line is linear in the offset: another offset moves the peg by exactly that much
    peg0 = polytropic_peg(cfg, _model_trace(cfg, inputs, 0.0))
    assert peg.offset_pa - peg0.offset_pa == pytest.approx(OFFSET_PA, abs=1.0)
    # n held: still within the bound (n = 1.3 is nearer the model's own compression)
    held = polytropic_peg(cfg, _model_trace(cfg, inputs, OFFSET_PA), exponent=1.3)
    assert not held.exponent_fitted and held.exponent == 1.3
    assert abs(held.offset_pa - OFFSET_PA) < PEG_BIAS_BOUND * intake_pa


def test_fit_pressure_with_the_polytropic_start_recovers_the_offset(cfg):
    # a fired model trace at parameters away from the fit's start values, plus a 25 bar offset
    inputs = CycleInputs(speed_rpm=3000.0, intake_pressure_pa=0.8e5, fired=True)
    true = replace(inputs, form_factor=2.6, duration_deg=76.0, cf_heat=1.2)  # inside the default box
    tr = _model_trace(cfg, true, OFFSET_PA)
    zero = fit_pressure(cfg, tr, inputs)
    assert zero.fit.active_bounds.get("offset_pa") == "upper"  # the old start: 0 +- 5 bar cannot reach it
    pf = fit_pressure(cfg, tr, inputs, offset_start="polytropic")
    assert "offset_pa" not in pf.fit.active_bounds
    assert pf.offset_start["method"] == "polytropic"
    lo, hi = pf.offset_start["box_pa"]
    assert lo < OFFSET_PA < hi and hi - lo == pytest.approx(10e5)
    # the model is exact here: the fit removes the peg's bias and lands on the truth (the
    # spline of a 0.5-deg resampled model trace: residual well under 1 kPa)
    assert pf.offset_pa == pytest.approx(OFFSET_PA, abs=1e3)
    assert pf.form_factor == pytest.approx(2.6, rel=0.02)
    assert pf.duration_deg == pytest.approx(76.0, rel=0.02)
    assert pf.fit.residual_rms * 1e5 < 1e3 < zero.fit.residual_rms * 1e5
    with pytest.raises(ValueError, match="offset_start"):
        fit_pressure(cfg, tr, inputs, offset_start="bdc")


def test_pegging_plan_tells_pegged_from_raw_traces(cfg):
    inputs = CycleInputs(speed_rpm=3000.0, intake_pressure_pa=0.6e5, fired=True)
    # pegged (and nearly pegged: the bench simulator's 0.2 bar offset at 1 bar intake) -> zero start
    for p_in, off in ((0.6e5, 0.0), (1.0e5, 0.2e5)):
        inp = replace(inputs, intake_pressure_pa=p_in)
        got, start, info = pegging_plan(cfg, _model_trace(cfg, inp, off), inp, intake_known=False)
        assert start == "zero" and info["pegged"] is True and got == inp, info
    # raw piezo channel: polytropic start; the intake pressure from the pegged trace at BDC
    # when the recording gives none, kept when it does
    tr = _model_trace(cfg, inputs, OFFSET_PA)
    got, start, info = pegging_plan(cfg, tr, replace(inputs, intake_pressure_pa=1e5), intake_known=False)
    assert start == "polytropic" and info["pegged"] is False
    assert abs(info["polytropic"]["offset_pa"]) > PEG_TOLERANCE * info["polytropic"]["bdc_pressure_pa"]
    assert got.intake_pressure_pa == pytest.approx(0.6e5, rel=PEG_BIAS_BOUND)
    got, start, _ = pegging_plan(cfg, tr, inputs, intake_known=True)
    assert start == "polytropic" and got == inputs


def test_polytropic_peg_refuses_a_trace_without_compression_window(cfg):
    tr = PressureTrace(np.arange(0.0, 720.0, 30.0), np.full(24, 1e5))  # 2 samples in the window
    with pytest.raises(ValueError):
        polytropic_peg(cfg, tr)
    _, start, info = pegging_plan(cfg, tr, CycleInputs(speed_rpm=3000.0))
    assert start == "zero" and info["pegged"] is None


@pytest.mark.skipif(not RECORD.exists(), reason="TU/e genset data not available at ../shared/data/tue-genset")
def test_one_real_genset_record_is_pegged_before_the_fit(cfg, tmp_path, monkeypatch):
    """E0 full load, record 1, through ``monitor import-daq`` (raw, unpegged) and the product's
    pressure fit: with the old zero start the offset ends on its +5 bar bound (the record's
    offset is about 29 bar); pegged, it is inside its box and the residual falls."""
    import monitor.identify.pressure as P
    from monitor.analysis import analyze_recording
    from monitor.cli import main

    out = tmp_path / "e0full1.mcap"
    assert main(["import-daq", str(RECORD), "--out", str(out), "--wheel-column", "2", "--pressure-column", "3"]) == 0
    after = analyze_recording(out, source="pressure").fired[0]["pressure"]["1"]
    with monkeypatch.context() as m:  # the product before: offset started at 0, 1 bar intake assumed
        m.setattr(P, "pegging_plan", lambda cfg, tr, inputs, **kw: (inputs, "zero", {}))
        before = analyze_recording(out, source="pressure").fired[0]["pressure"]["1"]
    assert before["active_bounds"].get("offset_pa") == "upper", before["active_bounds"]
    assert after["pegging"]["pegged"] is False and after["offset_start"]["method"] == "polytropic"
    assert "offset_pa" not in after["active_bounds"], after["active_bounds"]
    lo, hi = after["offset_start"]["box_pa"]
    assert lo < after["offset_pa"] < hi
    # margin: more than the whole +-5 bar the old box let the offset move. A drop that large
    # cannot come from re-placing the offset (or trading it against m, duration, CF) inside
    # the old box; it is the part of the trace the old box could not reach
    margin = 5e5
    assert after["residual_rms_pa"] < before["residual_rms_pa"] - margin, (before["residual_rms_pa"],
                                                                           after["residual_rms_pa"])
