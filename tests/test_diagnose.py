"""Diagnosis (issue 7): signature functions, and hidden-effect tests on bench recordings.

The hidden effect of each recording is drawn by ``monitor.evaluate.diagnosis.draw_effect``
from a seeded generator the diagnosis never sees, on top of the usual imperfections
(quantisation, 10 ns jitter, 0.01 deg tooth errors, 1e-4 run-out, 3 % COV). The full
set (every cause at two operating points) is slow and runs with ``make test-slow``;
no case is marked as a known miss. Every named cause's extension must lower the residual
and bring m and duration closer to the bench truth.
"""
import math
import random

import numpy as np
import pytest

from monitor.segment import cycle_misfire_events, drift_free_mean
from monitor.evaluate.diagnosis import fired_truth, gain_of, make_recording
from monitor.diagnose.model import apply_torsion, crank_torsion_transfer, split_inertia, torsion_transfer
from monitor.diagnose.run import diagnose_recording
from monitor.diagnose.signatures import (load_ripple_line, order_spectrum, pressure_channel_summary, pressure_imep,
                                         pressure_imep_targets)


def test_a_level_trend_through_a_block_is_taken_out_of_its_mean_cycle():
    """Ten cycles of the same ripple on a level rising 0.03 rad/s per cycle (a dynamometer
    settling): their mean carries a 720-deg ramp of 0.03 rad/s; with the trend removed the
    mean is the ripple at the mean level, to the noise."""
    import dataclasses

    from monitor.diagnose.diagnoser import level_trend_removed

    @dataclasses.dataclass
    class Blk:
        omega_raw_rad_s: np.ndarray
        cycle_speed_rpm: np.ndarray

    theta = np.arange(720.0)
    ripple = 300.0 + 2.0 * np.sin(np.radians(2 * theta)) + 0.3 * np.sin(np.radians(0.5 * theta))
    rng = np.random.default_rng(1)
    cycles = np.array([ripple + 0.03 * (c + (theta + 0.5) / 720.0) + 1e-4 * rng.standard_normal(720)
                       for c in range(10)])
    blk = Blk(cycles.mean(axis=0), cycles.mean(axis=1) * 30 / math.pi)
    out = level_trend_removed(blk)
    shape = ripple - ripple.mean()
    before = blk.omega_raw_rad_s - blk.omega_raw_rad_s.mean() - shape
    after = out.omega_raw_rad_s - out.omega_raw_rad_s.mean() - shape
    assert np.sqrt(np.mean(before**2)) > 0.008  # the ramp: 0.03 / sqrt(12)
    assert np.sqrt(np.mean(after**2)) < 2e-4
    two = Blk(blk.omega_raw_rad_s, blk.cycle_speed_rpm[:2])
    assert level_trend_removed(two) is two  # fewer than three cycles: no trend to measure


def test_torsion_transfer_limits(engine):
    j1, j2 = split_inertia(engine)
    h = torsion_transfer(np.array([0.0, 0.1, 1e5]), j1, j2, 100.0, 0.05)
    assert abs(h[0] - 1) < 1e-12 and abs(h[1] - 1) < 1e-3
    assert abs(h[2] - (j1 + j2) / j1) < 1e-3  # the dyno decouples far above resonance
    # a very stiff shaft is the rigid model
    om = 300 + np.sin(np.radians(2 * np.arange(720.0)))
    assert np.max(np.abs(apply_torsion(om, 3000, j1, j2, 1e6, 0.05) - om)) < 1e-6


def test_order_spectrum_amplitudes():
    phi = np.radians(np.arange(720.0))
    r = 0.01 * np.cos(0.5 * phi) + 0.002 * np.sin(3 * phi)
    s = order_spectrum(r)
    assert abs(s["0.5"] - 0.01) < 1e-12 and abs(s["3"] - 0.002) < 1e-12 and s["2"] < 1e-12


def test_misfire_events_found_and_not_invented(engine):
    rng = np.random.default_rng(0)
    ang = np.arange(720.0)
    base = 314 + 0.5 * np.sin(np.radians(2 * ang))
    cycles = base + rng.normal(0, 0.02, (40, 720))
    none = cycle_misfire_events(cycles, engine)
    assert none["count"] == 0
    # cylinder 3 (firing TDC at 180 deg) loses its expansion stroke in cycle 17
    rel = (ang - 180.0 + 360.0) % 720.0 - 360.0
    drop = np.where((rel > 0) & (rel < 180), -4.0 * np.clip(rel, 0, 180) / 180, 0.0)
    cycles[17] += drop
    ev = cycle_misfire_events(cycles, engine)
    assert ev["count"] == 1 and ev["cylinders"] == {3: 1}
    assert ev["cycle_has_misfire"][17]


def test_drift_free_mean_removes_the_recovery_ramps():
    """After each misfire a speed controller recovers over a few cycles: ramps that no longer
    cancel in an average without the misfiring cycles. The drift-free mean of the kept
    cycles is the periodic shape again (up to its level), the plain mean is not."""
    ang = np.arange(720.0)
    shape = 0.5 * np.sin(np.radians(2 * ang)) + 0.1 * np.cos(np.radians(3 * ang))
    n, period = 60, 0.04
    level = np.zeros(n + 1)  # speed at each cycle start: -4 rad/s at a misfire, then recovery
    mis = np.zeros(n, bool)
    mis[5::10] = True
    for c in range(n):
        level[c + 1] = level[c] + (-4.0 if mis[c] else 0.5 * -level[c])
    u = (ang + 0.5) / 720.0
    cycles = 314 + shape + level[:-1, None] + np.diff(level)[:, None] * u[None, :]
    t0 = np.arange(n) * period
    out = drift_free_mean(cycles, t0, ~mis)
    err = out["mean"] - out["mean"].mean() - (shape - shape.mean())
    plain = cycles[~mis].mean(axis=0)
    err_plain = plain - plain.mean() - (shape - shape.mean())
    # left: the level is read over the first 30 deg of each cycle, whose mean sits 2 % into
    # the cycle, so 2 % of each change of drift leaks in (measured: 3.2 % of the plain error)
    assert np.sqrt(np.mean(err ** 2)) < 0.05 * np.sqrt(np.mean(err_plain ** 2)), (err.std(), err_plain.std())
    assert not out["used"][mis].any() and not out["used"][-1]  # the last cycle has no successor
    # a gap (a lost cycle) breaks the succession: that cycle is left out, nothing else
    t_gap = t0.copy()
    t_gap[30:] += period
    assert not drift_free_mean(cycles, t_gap, ~mis)["used"][29]
    with pytest.raises(ValueError, match="two consecutive cycles"):
        drift_free_mean(cycles[:1], t0[:1], np.ones(1, bool))


def test_load_ripple_leak_is_the_lines_mean_over_cycles():
    """What a line off the cycle harmonics leaves in the mean cycle is its per-angle mean over
    the cycles; load_ripple_line estimates it jointly with the mean."""
    rng = np.random.default_rng(2)
    n, rpm = 40, 3000.0
    t0 = np.arange(n) * 0.04
    ang = np.arange(720.0)
    t = t0[:, None] + ang[None, :] / (6 * rpm)
    line = 0.05 * np.sin(2 * np.pi * 37.3 * t + 0.4)
    cycles = 314 + 0.3 * np.sin(np.radians(2 * ang)) + line + rng.normal(0, 0.005, (n, 720))
    lr = load_ripple_line(cycles, t0, rpm, 0.28)
    true_leak = line.mean(axis=0)
    assert np.sqrt(np.mean((lr["mean_leak_rad_s"] - true_leak) ** 2)) < 0.1 * np.sqrt(np.mean(true_leak ** 2))


def test_load_ripple_line_frequency():
    rng = np.random.default_rng(1)
    n, rpm = 60, 3000.0
    t0 = np.arange(n) * 0.04
    ang = np.arange(720.0)
    t = t0[:, None] + ang[None, :] / (6 * rpm)
    cycles = 314 + 0.03 * np.sin(2 * np.pi * 37.3 * t) + rng.normal(0, 0.01, (n, 720))
    lr = load_ripple_line(cycles, t0, rpm, 0.28)
    assert lr is not None and abs(lr["frequency_hz"] - 37.3) < 0.1
    assert abs(lr["speed_amplitude_rad_s"] - 0.03) < 0.005
    assert lr["score"] > 1.0
    quiet = load_ripple_line(314 + rng.normal(0, 0.01, (n, 720)), t0, rpm, 0.28)
    assert quiet is None or quiet["score"] < 1.0


def _diagnose(tmp_path, cause, seed, speed, load):
    path = tmp_path / f"{cause}.mcap"
    truth = make_recording(path, cause, seed, speed, load)
    res = diagnose_recording(path)
    truth["cylinders"] = fired_truth(path)
    return truth, res


@pytest.mark.parametrize("cause", ["none", "torsional_flexibility"])
def test_hidden_effect_default_set(tmp_path, cause):
    truth, res = _diagnose(tmp_path, cause, 7 + len(cause), 3000.0, 1.0)
    assert res["verdict"] == cause, (truth, [(f["cause"], round(f["score"], 2)) for f in res["findings"][:4]])
    if cause != "none":
        best = res["findings"][0]
        assert best["residual_rms_after_rad_s"] < best["residual_rms_before_rad_s"]
    assert set(res) >= {"findings", "verdict", "verdict_alternatives"}
    from monitor.diagnose.diagnoser import ALTERNATIVE_CHI2

    acc = {f["cause"] for f in res["findings"] if f["accepted"]}
    for a in res["verdict_alternatives"]:  # accepted, and within the chi2 margin of the verdict
        assert a["cause"] in acc and a["cause"] != res["verdict"] and 0 <= a["held_out_chi2_behind"] < ALTERNATIVE_CHI2
    for f in res["findings"]:
        assert set(f) >= {"cause", "score", "evidence", "extension", "residual_rms_before_rad_s",
                          "residual_rms_after_rad_s", "parameters_before", "parameters_after"}
        # issue 15: convention-free burn angles beside m and duration, before and after
        for p in (f["parameters_before"], f["parameters_after"]):
            if "form_factor" in p or "form_factor_1" in p:
                assert p["mfb10_deg_atdc"] < p["mfb50_deg_atdc"] < p["mfb90_deg_atdc"]


@pytest.mark.parametrize("cause", ["none", "misfire"])
def test_hidden_effect_on_a_recording_like_those_from_elsewhere(tmp_path, cause):
    """Issue 15: the bench's recordings like the foreign ones (no motored phase, 6 cranking
    cycles, a production wheel of 0.03 deg rms and 0.04 deg run-out, 8 s fired): a clean one
    is 'none' (the normal wheel is learned while firing, not named), a misfire is named."""
    from monitor.evaluate.diagnosis import PRODUCTION, PRODUCTION_SESSION

    path = tmp_path / f"{cause}.mcap"
    truth = make_recording(path, cause, 31 + len(cause), 3000.0, 1.0, usual=PRODUCTION, **PRODUCTION_SESSION)
    assert truth["motored"] is False
    res = diagnose_recording(path)
    assert res["wheel"].get("phase") == "fired", res["wheel"]
    assert res["verdict"] == cause, [(f["cause"], round(f["score"], 2)) for f in res["findings"][:4]]


ALL = ["none", "torsional_flexibility", "friction", "compression_ratio", "cylinder_imbalance", "misfire",
       "tooth_pitch", "runout", "load_ripple", "heat_transfer"]


@pytest.mark.slow
@pytest.mark.parametrize("op", [(3000.0, 1.0), (2500.0, 0.8)], ids=["3000rpm_wot", "2500rpm_part"])
@pytest.mark.parametrize("cause", ALL)
def test_hidden_effect_every_cause(tmp_path, cause, op):
    seed = random.Random(f"{cause}{op}").randrange(1 << 30)
    truth, res = _diagnose(tmp_path, cause, seed, *op)
    assert res["verdict"] == cause, (truth, [(f["cause"], round(f["score"], 2)) for f in res["findings"][:4]])
    if cause != "none":
        f = next(f for f in res["findings"] if f["cause"] == cause)
        assert f["residual_rms_after_rad_s"] <= f["residual_rms_before_rad_s"], \
            (f["residual_rms_before_rad_s"], f["residual_rms_after_rad_s"])
        g = gain_of(f, truth["cylinders"])
        # closer to the bench truth than before the extension; "unchanged" (within 0.1 %)
        # passes only when the base fit was already within 1 % of the truth
        assert g["params_closer"] is True or (g["params_closer"] == "same" and g["param_err_before"] < 0.01), g


@pytest.mark.slow
@pytest.mark.parametrize("op", [(3000.0, 1.0), (2500.0, 0.8)], ids=["3000rpm_wot", "2500rpm_part"])
def test_hidden_crankshaft_torsion(tmp_path, op):
    """Torsion at the other place: the crankshaft between the engine masses and the flywheel
    that carries the sensor (a mode at 360-620 Hz, amplifying the engine's high orders). The
    shaft model alone does not represent it (the verdict was none, m off by 17-110 %)."""
    rng = random.Random(f"crank{op}")
    hidden = {"crank_stiffness": rng.uniform(1e5, 3e5)}
    path = tmp_path / "crank.mcap"
    truth = make_recording(path, "torsional_flexibility", rng.randrange(1 << 30), *op, hidden=hidden)
    res = diagnose_recording(path)
    assert res["verdict"] == "torsional_flexibility", (truth, [(f["cause"], round(f["score"], 2))
                                                               for f in res["findings"][:4]])
    f = res["findings"][0]
    assert "crankshaft" in f["extension"]
    assert f["residual_rms_after_rad_s"] < f["residual_rms_before_rad_s"]
    g = gain_of(f, fired_truth(path))
    assert g["params_closer"] is True, g


def test_crank_torsion_transfer_limits():
    f = np.array([0.0, 1.0, 400.0, 4000.0])
    h = crank_torsion_transfer(f, 400.0, 0.02)
    assert abs(h[0] - 1) < 1e-12 and abs(h[1] - 1) < 1e-4
    assert abs(abs(h[2]) - math.sqrt(1 + 4 * 0.02**2) / (2 * 0.02)) < 1e-9  # resonance: ~1 / (2 zeta)
    assert abs(h[3]) < 0.02  # the flywheel filters far above the mode
    om = 300 + np.sin(np.radians(2 * np.arange(720.0)))
    assert np.max(np.abs(apply_torsion(om, 3000, 1.0, 1.0, 1e6, 0.05, at="crank") - om)) < 1e-6
    with pytest.raises(ValueError, match="torsion_at"):
        apply_torsion(om, 3000, 1.0, 1.0, 400.0, 0.05, at="gearbox")


def test_pressure_imep_is_the_models_net_imep_and_ignores_an_offset(engine):
    """The pressure channel's IMEP (closed integral of p dV) of a model cycle is the model's
    net IMEP; a sensor offset does not change it."""
    from monitor.engine.cylinder import CycleInputs, CycleModel
    from monitor.signal.types import PressureCycle

    r = CycleModel(engine).run(CycleInputs(speed_rpm=3000.0))
    p = np.asarray(r.pressure_pa)
    # a window -360..359 deg ATDC as the bench publishes it
    win = np.roll(p, 360)
    cyc = [PressureCycle(cylinder=1, cycle=0, angle_start_deg=-360.0, step_deg=1.0, pressure_pa=win),
           PressureCycle(cylinder=1, cycle=1, angle_start_deg=-360.0, step_deg=1.0, pressure_pa=win + 0.3e5),
           PressureCycle(cylinder=2, cycle=0, angle_start_deg=-360.0, step_deg=1.0, pressure_pa=win[:500])]
    imep = pressure_imep(engine, cyc)
    assert set(imep) == {1}  # the short window is skipped
    assert np.allclose(imep[1], r.imep_net_pa, rtol=2e-4)
    s = pressure_channel_summary({1: np.r_[imep[1], 0.01 * imep[1][:1]]})
    assert s["cylinders"][1]["misfiring_cycles"] == 1 and abs(s["imep_bar"] - r.imep_net_pa / 1e5) < 1e-3


def test_pressure_imep_targets_uncertainty_from_the_tdc_and_gain(engine):
    """The measured IMEP a fit must reproduce: the burning cycles' mean (offset-free), with
    an uncertainty from the TDC assignment (the IMEP's change per degree of shift, measured
    on the cycles) and the gain, in quadrature with the statistics."""
    from monitor.engine.cylinder import CycleInputs, CycleModel
    from monitor.signal.types import PressureCycle

    r = CycleModel(engine).run(CycleInputs(speed_rpm=3000.0))
    win = np.roll(np.asarray(r.pressure_pa), 360)
    cyc = [PressureCycle(cylinder=3, cycle=i, angle_start_deg=-360.0, step_deg=1.0, pressure_pa=win + 1e4 * i)
           for i in range(4)]
    cyc.append(PressureCycle(cylinder=3, cycle=9, angle_start_deg=-360.0, step_deg=1.0, pressure_pa=0.05 * win))
    t = pressure_imep_targets(engine, cyc)[3]
    assert t["cycles"] == 4  # the cycle that did not burn is left out
    assert t["imep_pa"] == pytest.approx(r.imep_net_pa, rel=2e-4)
    # the per-degree sensitivity against shifting the window's angles by one degree
    shifted = [PressureCycle(cylinder=3, cycle=0, angle_start_deg=-359.0, step_deg=1.0, pressure_pa=win)]
    d1 = pressure_imep(engine, shifted)[3][0] - r.imep_net_pa
    assert t["imep_per_deg_tdc_pa"] == pytest.approx(d1, rel=0.05)
    expect = math.hypot(0.5 * t["imep_per_deg_tdc_pa"], 0.01 * t["imep_pa"])
    assert t["sigma_pa"] == pytest.approx(expect, rel=1e-6)  # identical cycles: no statistical part
    loose = pressure_imep_targets(engine, cyc, tdc_sigma_deg=1.0)[3]
    assert loose["sigma_pa"] > t["sigma_pa"]


@pytest.mark.slow
def test_pressure_channel_evidence_of_a_misfire(tmp_path):
    """With the pressure channel recorded, the diagnosis reports its signature: the same
    misfiring cycles as the speed-based detection, and the net IMEP of the burning cycles
    within 1 % of the bench truth."""
    seed = random.Random("misfire-pressure").randrange(1 << 30)
    path = tmp_path / "misfire_p.mcap"
    truth = make_recording(path, "misfire", seed, 2500.0, 0.8, pressure=True)
    res = diagnose_recording(path)
    assert res["verdict"] == "misfire"
    pc = res["pressure_channel"]
    mis = next(f for f in res["findings"] if f["cause"] == "misfire")
    cyl = truth["hidden"]["misfire_cylinder"]
    assert pc["cylinders"][cyl]["misfiring_cycles"] == mis["parameters_after"]["misfires"] >= 5
    assert sum(c["misfiring_cycles"] for k, c in pc["cylinders"].items() if k != cyl) == 0
    imep_truth = np.mean([t["imep_pa"] for t in fired_truth(path)]) / 1e5
    assert abs(pc["imep_bar"] / imep_truth - 1.0) < 0.01, (pc["imep_bar"], imep_truth)
    assert "pressure channel" in mis["evidence"]



def test_cylinder_spread_of_a_finding():
    from monitor.diagnose.causes.imbalance import IMBALANCE_MIN_SPREAD_REL, _cylinder_spread

    p = {f"form_factor_{k}": v for k, v in zip(range(1, 5), (3.0, 3.0, 3.0, 3.0))}
    p |= {f"duration_deg_{k}": v for k, v in zip(range(1, 5), (80.0, 88.0, 80.0, 88.0))}
    assert _cylinder_spread(p, 4) == pytest.approx(4.0 / 84.0)
    assert _cylinder_spread({"form_factor": 3.0}, 4) == 0.0  # shared parameters: no spread
    assert 4.0 / 84.0 > IMBALANCE_MIN_SPREAD_REL


def test_combustion_efficiency_is_a_candidate(tmp_path):
    """Issue 16's catalogue: a charge that burns only in part (92 %) is named as such, with the
    efficiency identified, when the motored phase pins friction and heat transfer."""
    path = tmp_path / "eta.mcap"
    make_recording(path, "combustion_efficiency", 5, 3000.0, 1.0, hidden={"combustion_efficiency": 0.92})
    res = diagnose_recording(path)
    assert res["verdict"] == "combustion_efficiency", [(f["cause"], round(f["score"], 2)) for f in res["findings"][:4]]
    best = res["findings"][0]
    assert best["parameters_after"]["combustion_efficiency"] == pytest.approx(0.92, abs=0.01)
    assert best["residual_rms_after_rad_s"] < best["residual_rms_before_rad_s"]


def test_the_cause_registry_gives_the_catalogue_and_the_fit_order(engine):
    """Issue 17: the causes are a registry. ``CAUSES`` keeps the catalogue's order (the
    evaluation's confusion tables); the candidates are fitted in registration order, the
    variants a setting excludes left out (joint mode: the wheel is in every fit; a cranking
    phase: the compression ratio comes from there; no second mass: no shaft torsion)."""
    from types import SimpleNamespace

    from monitor.diagnose.causes import CAUSES, REGISTRY, Spec
    from monitor.diagnose.model import Params

    assert CAUSES == ("none", "torsional_flexibility", "friction", "compression_ratio", "cylinder_imbalance", "misfire",
                      "tooth_pitch", "runout", "load_ripple", "heat_transfer", "combustion_efficiency")
    names = [n for c in REGISTRY for n in c.names]
    assert sorted(names) == sorted(CAUSES[1:]) and len(set(names)) == len(names)

    def fitted(wheel_mode="chain", cranking=None, j2=1.0):
        base = Spec("base", "none", ["form_factor", "duration_deg"], [2.0, 50.0], [1.0, 25.0], [5.0, 100.0],
                    lambda x: Params(x[0], x[1]), "base")
        dx = SimpleNamespace(base=base, base_x=np.array([2.1, 55.0]), wheel_mode=wheel_mode,
                             d=SimpleNamespace(cfg=engine, cranking_omega=cranking),
                             model=SimpleNamespace(j2=j2, tooth_basis=np.zeros((720, 3))))
        specs = [s for c in REGISTRY if c.specs for s in c.specs(dx)]
        for s in specs:  # every variant starts at the base fit, inside its box, and builds its Params
            assert s.x0[:2] == [2.1, 55.0] and len(s.names) == len(s.x0) == len(s.lo) == len(s.hi)
            assert all(lo <= x <= hi for x, lo, hi in zip(s.x0, s.lo, s.hi)), s.name
            assert isinstance(s.build(np.asarray(s.x0)), Params)
        return [s.name for s in specs]

    assert fitted() == ["heat_transfer", "combustion_efficiency", "friction", "torsional_flexibility",
                        "torsional_flexibility_crank", "cylinder_imbalance", "runout", "tooth_pitch",
                        "compression_ratio"]
    assert fitted("joint", cranking=np.ones(720), j2=0.0) == [
        "heat_transfer", "combustion_efficiency", "friction", "torsional_flexibility_crank", "cylinder_imbalance"]
