"""Diagnosis (issue 7): signature functions, and hidden-effect tests on bench recordings.

The hidden effect of each recording is drawn by ``monitor.diagnose.evaluate.draw_effect``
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

from monitor.diagnose.evaluate import fired_truth, gain_of, make_recording
from monitor.diagnose.model import apply_torsion, split_inertia, torsion_transfer
from monitor.diagnose.run import diagnose_recording
from monitor.diagnose.signatures import cycle_misfire_events, load_ripple_line, order_spectrum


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
    assert set(res) >= {"findings", "verdict"}
    for f in res["findings"]:
        assert set(f) >= {"cause", "score", "evidence", "extension", "residual_rms_before_rad_s",
                          "residual_rms_after_rad_s", "parameters_before", "parameters_after"}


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
