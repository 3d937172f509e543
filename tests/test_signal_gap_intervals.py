"""Tooth intervals next to the gap that the chain must not trust (issue 16, "one path").

``wheel.unreliable_intervals_after_gap`` / ``_before_gap``: the edges bounding those
intervals are left out of the chain's 1-deg reconstruction and, identically, of
``MeasurementOperator`` on a model trace. The genset's weak tooth 0 comes 1.4 deg late
and its last tooth before the gap 0.8 deg early (data README): without the key the trace
shows a spike of about +118 rad/s here (+110 measured on the real engine), with it none.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from monitor.engine.config import EngineConfigError, load_engine
from monitor.identify.measurement import MeasurementOperator
from monitor.signal.chain import SignalOptions, process_edges
from monitor.signal.sync import WheelLayout, cam_level

ROOT = Path(__file__).resolve().parents[1]
ENGINE = ROOT / "monitor" / "engine" / "data" / "genset_gx200.toml"
DATA = ROOT.parent / "shared" / "data" / "tue-genset"
RECORD = DATA / "Group 14" / "E0" / "E0FullLoad" / "E0FULLOAD1.txt.gz"

# a single-cylinder fired ripple of the genset's size (12-29 rad/s peak to peak measured)
GRID = np.arange(720.0)
ORDERS = {0.5: (8.0, 0.3), 1.0: (5.0, 2.0), 1.5: (3.0, 1.0), 2.0: (2.0, 0.5), 3.0: (1.0, 1.3), 4.0: (0.5, 0.7)}
OMEGA = 314.0 + sum(a * np.cos(np.radians(o * GRID) - ph) for o, (a, ph) in ORDERS.items())
LATE_EDGES = {0: 1.4, 57: -0.8}  # deg: tooth 0 (weak, late), tooth 57 (last before the gap, early)
RAW = SignalOptions(cycles_per_block=1, smoothing="none", pitch_learning="off")


@pytest.fixture(scope="module")
def genset():
    """The shipped genset file with a 1 THz, 62-bit timer (edge times exact to 0.5 ps) and
    a cam level per edge (the phase is then known without the pressure)."""
    return load_engine(ENGINE).replace(sensor={"timer_hz": 1e12, "timer_bits": 62}, wheel={"cam_sensor": True})


def keyed(cfg, after: int, before: int):
    return cfg.replace(wheel={"unreliable_intervals_after_gap": after, "unreliable_intervals_before_gap": before})


def exact_edges(cfg, omega: np.ndarray, n_cycles: int = 6, tooth_error: dict | None = None):
    """(ticks, counters, cam) of the teeth of the periodic 1-deg trace ``omega``, with the
    time of an angle from the same periodic cubic spline of 1/omega that MeasurementOperator
    integrates (the exact edges of that model trace); ``tooth_error``: {tooth: deg} true
    minus nominal tooth position."""
    lay = WheelLayout.from_config(cfg)
    slow = CubicSpline(np.arange(721.0), np.append(1.0 / omega, 1.0 / omega[0]), bc_type="periodic")
    tint = slow.antiderivative()
    per = float(tint(720.0))
    err = np.zeros(lay.n_teeth)
    for p, e in (tooth_error or {}).items():
        err[p] = e
    m = np.arange(2 * n_cycles)
    nominal = (lay.tooth0_crank_angle_deg[0] + 360.0 * m[:, None] + lay.tooth_angle_deg[None, :]).ravel()
    true = nominal + np.tile(err, m.size)
    k = np.floor(true / 720.0)
    t = (tint(true - 720.0 * k) + k * per) * math.pi / 180.0
    ticks = np.round(t * cfg.sensor.timer_hz).astype(np.int64) + 1_000_000
    return ticks, np.arange(ticks.size) % 65536, cam_level(nominal).astype(np.int64)


def chain_trace(cfg, omega, options=RAW, tooth_error=None):
    out = process_edges(cfg, *exact_edges(cfg, omega, tooth_error=tooth_error), options)
    assert len(out) >= 3
    return out


# -- the engine-file key ---------------------------------------------------------------------

def test_shipped_genset_file_leaves_out_the_intervals_touching_the_gap_teeth():
    w = load_engine(ENGINE).wheel
    assert (w.unreliable_intervals_after_gap, w.unreliable_intervals_before_gap) == (1, 1)
    d = load_engine(None).wheel  # the reference engine: every edge, as before
    assert (d.unreliable_intervals_after_gap, d.unreliable_intervals_before_gap) == (0, 0)


@pytest.mark.parametrize("values, path, text", [
    ({"unreliable_intervals_after_gap": -1}, "wheel.unreliable_intervals_after_gap", "must be >= 0"),
    ({"unreliable_intervals_before_gap": -2}, "wheel.unreliable_intervals_before_gap", "must be >= 0"),
    ({"unreliable_intervals_after_gap": 4, "unreliable_intervals_before_gap": 3},
     "wheel.unreliable_intervals_after_gap", "at most 2 (missing + 1) = 6"),
    ({"unreliable_intervals_after_gap": 1.5}, "wheel.unreliable_intervals_after_gap", "expected an integer"),
    ({"missing": 0, "teeth": 36, "unreliable_intervals_before_gap": 1}, "wheel.unreliable_intervals_before_gap",
     "needs a missing-tooth gap"),
])
def test_key_is_validated_with_the_key_path(engine, values, path, text):
    with pytest.raises(EngineConfigError) as exc:
        engine.replace(wheel=values)
    assert exc.value.path == path and text in str(exc.value)


# -- synthetic edges with a late edge after the gap -------------------------------------------

def test_late_edge_after_the_gap_spikes_the_trace_without_the_key_not_with_it(genset):
    """Without the key the two intervals at the late tooth 0 read 23 % fast / 8 % slow:
    a spike of about +118 rad/s after the gap. With the key the trace with the shifted edges
    equals the trace with exact edges (the shifted ones are not used) and stays within the
    bridge's own interpolation error of the true speed (0.048 rad/s max over the 30-deg hole
    on this ripple: well below a 1 rad/s bound, 0.3 % of the ripple)."""
    plain = keyed(genset, 0, 0)
    spiky = chain_trace(plain, OMEGA, tooth_error=LATE_EDGES)[1].omega_rad_s
    clean = chain_trace(plain, OMEGA)[1].omega_rad_s
    assert np.max(spiky - OMEGA) > 50.0           # the spike (118 rad/s)
    assert np.max(np.abs(clean - OMEGA)) < 0.1    # exact edges: the cubic's own error (0.015)
    k = keyed(genset, 1, 1)
    a = chain_trace(k, OMEGA, tooth_error=LATE_EDGES)
    b = chain_trace(k, OMEGA)
    for x, y in zip(a, b):
        assert np.array_equal(x.cycle_omega_rad_s, y.cycle_omega_rad_s)
        assert np.max(np.abs(x.omega_rad_s - OMEGA)) < 1.0
    # the spike sat right after the gap: there the keyed trace is within 1 rad/s
    i = int(np.argmax(spiky - OMEGA))
    assert abs(a[1].omega_rad_s[i] - OMEGA[i]) < 1.0


@pytest.mark.parametrize("after, before", [(1, 1), (2, 0), (0, 3), (3, 3)])
def test_operator_on_a_model_trace_equals_the_chain_on_its_exact_edges(genset, after, before):
    """Both sides see the same processing: the chain's 1-deg trace from the exact edges of a
    model trace equals MeasurementOperator(model trace) to the edge-time resolution (0.5 ps
    rounding of a ~330 us tooth time, amplified by the 4-edge derivative: measured 1.0e-6
    rad/s; bound 1e-5 rad/s on 314 rad/s, 3e-8 relative). Also through the smoothing (a
    fixed lambda, the one the operator is given) and with the shifted edges of the late
    tooth, which the keyed operator ignores as the chain does."""
    cfg = keyed(genset, after, before)
    op = MeasurementOperator(cfg, 0.0)
    model = op(OMEGA)
    for blk in chain_trace(cfg, OMEGA):
        assert np.max(np.abs(blk.cycle_omega_rad_s[0] - model)) < 1e-5
    lam = 30.0
    sm = chain_trace(cfg, OMEGA, SignalOptions(cycles_per_block=1, smoothing=lam, pitch_learning="off"))
    model_sm = MeasurementOperator(cfg, lam)(OMEGA)
    assert all(np.max(np.abs(b.omega_rad_s - model_sm)) < 1e-5 for b in sm)
    if after and before:
        err = np.zeros(58)
        err[0], err[57] = LATE_EDGES[0], LATE_EDGES[57]
        assert np.array_equal(op(OMEGA, err), model)
        for blk in chain_trace(cfg, OMEGA, tooth_error=LATE_EDGES):
            assert np.max(np.abs(blk.cycle_omega_rad_s[0] - model)) < 1e-5
    # and the operator left out the edges: it differs from the unkeyed one only near the gap
    full = MeasurementOperator(keyed(genset, 0, 0), 0.0)(OMEGA)
    assert np.max(np.abs(full - model)) > 0


def test_default_key_leaves_the_chain_and_operator_unchanged(genset):
    """0/0 is today's behaviour: the operator's edges are every tooth's, and the chain's trace
    equals the operator on the exact edges as before."""
    cfg = keyed(genset, 0, 0)
    op = MeasurementOperator(cfg, 0.0)
    assert op.edges.size == 3 * 2 * 58
    assert np.allclose(np.diff(op.edges[op.edges >= 0][:58]).max(), 18.0)
    for blk in chain_trace(cfg, OMEGA):
        assert np.max(np.abs(blk.cycle_omega_rad_s[0] - op(OMEGA))) < 1e-5


# -- one real genset record through the product ---------------------------------------------

@pytest.mark.skipif(not RECORD.is_file(), reason="TU/e genset data not available at ../shared/data/tue-genset")
def test_real_record_speed_fit_residual_without_the_gap_spike(tmp_path):
    """``monitor import-daq`` of E0FULLOAD1 then ``monitor identify --source speed``, with the
    engine file as shipped and with the key set to 0 (every edge, the behaviour before).

    Measured: 18.17 rad/s without the key, 3.85 with it (block noise 0.27-0.28). What remains
    is not the gap: the wheel's pitch errors are not corrected in the product (no wheel is
    learned from 0.5 s fired), and the coast-down pitch errors (0.69 % rms, genset study)
    put through the operator on this fit's trace give 2.1 rad/s rms, correlated 0.78 with
    the residual. Bound: 5.9 rad/s, the measured tooth-to-tooth roughness of the uncorrected
    interval speeds on this wheel (README, "The method on the load points"): a fit left with
    the uncorrected wheel but no gap spike must not be rougher than the wheel itself; the
    spike alone gives three times that."""
    from monitor import cli

    base = ENGINE.read_text("utf-8")
    nokey = re.sub(r"(?m)^unreliable_intervals_(after|before)_gap = 1", r"unreliable_intervals_\1_gap = 0", base)
    assert nokey != base
    (tmp_path / "nokey.toml").write_text(nokey, "utf-8")
    res = {}
    for name, eng in (("shipped", ENGINE), ("nokey", tmp_path / "nokey.toml")):
        out = tmp_path / f"{name}.mcap"
        assert cli.main(["import-daq", str(RECORD), "--out", str(out), "--engine", str(eng),
                         "--wheel-column", "2", "--pressure-column", "3"]) == 0
        js = tmp_path / f"{name}.json"
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert cli.main(["identify", str(out), "--source", "speed", "--json"]) == 0
        js.write_text(buf.getvalue())
        d = json.loads(buf.getvalue())
        res[name] = (d["residual_rms_rad_s"], d["segments_fired"][0]["speed"]["noise_rad_s"])
    (r_new, noise), (r_old, _) = res["shipped"], res["nokey"]
    assert r_old > 15.0, res          # the gap spike (18 rad/s; the 18-21)
    assert r_new < 5.9, res           # see the docstring
    assert noise < 0.5, res
