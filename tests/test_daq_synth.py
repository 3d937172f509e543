"""Synthetic tests of the raw-DAQ importer: generated wheel/pressure voltages with known edges.

The generator defines time as a function of crank angle, t(phi), so every edge time is
exact (no root finding); the wheel signal is a trapezoid pulse train (linear ramps of
``ramp`` samples centred on the edge times, pulse height per tooth), the pressure a
Gaussian compression peak at the firing TDC. Edge times are compared with the truth in
samples, the recording with what the generator knew.
"""
from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.special import erf

from monitor.signal import daq as D
from monitor.daq_import import (DaqImportError, DaqOptions, analyse_samples, import_daq, read_daq_table)
from replay.reader import read_recording

ENGINE = Path(__file__).resolve().parents[1] / "monitor" / "engine" / "data" / "genset_gx200.toml"
FS = 100_000.0
LOW, HIGH = -0.7, 4.0


class Synth:
    """t(phi) = phi / w0 + dip term: speed dips by ``dip`` (relative) around each compression
    TDC (half width 40 deg); phi = 0 at the nominal position of tooth 0 of revolution 0.
    ``tdc_deg``: TDC after tooth 0; ``comp_parity``: revolutions r with r % 2 == parity hold
    the compression TDC."""

    def __init__(self, rpm=1500.0, dip=0.05, tdc_deg=243.7, comp_parity=1, phi0_deg=-200.0):
        self.w0 = rpm * 6.0  # deg/s
        self.dip = dip
        self.tdc = tdc_deg
        self.parity = comp_parity
        self.phi0 = phi0_deg

    def tdcs(self, phi_max):
        r = np.arange(-2, int(phi_max / 360.0) + 3)
        r = r[r % 2 == self.parity]
        return 360.0 * r + self.tdc

    def t_of_phi(self, phi):
        phi = np.asarray(phi, dtype=np.float64)
        t = (phi - self.phi0) / self.w0
        w = 40.0
        for c in self.tdcs(float(np.max(phi)) + 720.0):
            t = t + self.dip / self.w0 * w * 0.5 * math.sqrt(math.pi) * (erf((phi - c) / w) - erf((self.phi0 - c) / w))
        return t

    def phi_of_t(self, t, phi_max=None):
        """Inverse of t(phi) by interpolation on a 0.005 deg grid (error ~1e-7 deg)."""
        t = np.asarray(t, dtype=np.float64)
        top = self.phi0 + 1.2 * self.w0 * float(np.max(t)) + 60.0
        grid = np.arange(self.phi0, top, 0.005)
        return np.interp(t, self.t_of_phi(grid), grid)


def wheel_signal(s: Synth, n_samples, *, ramp=2.0, duty=0.35, weak_amp=None, noise=0.0, seed=0,
                 pitch_err_deg=None):
    """Returns (signal, rise_times_in_samples, tooth_numbers) for a 60-2 wheel."""
    phi_end = s.phi_of_t(np.array([n_samples / FS]))[0] + 30.0
    teeth = np.arange(58)
    revs = np.arange(int(math.floor(s.phi0 / 360.0)) - 1, int(phi_end / 360.0) + 2)
    ang = (360.0 * revs[:, None] + 6.0 * teeth[None, :]).ravel()
    tooth = np.tile(teeth, revs.size)
    if pitch_err_deg is not None:
        ang = ang + np.tile(pitch_err_deg, revs.size)
    keep = (ang > s.phi0 + 1.0) & (ang < phi_end)
    ang, tooth = ang[keep], tooth[keep]
    rise = s.t_of_phi(ang) * FS
    fall = s.t_of_phi(ang + duty * 6.0) * FS
    amp = np.full(rise.size, HIGH - LOW)
    if weak_amp is not None:
        amp[tooth == 0] = weak_amp
    t = np.arange(n_samples, dtype=np.float64)
    k = np.searchsorted(rise, t + ramp / 2.0) - 1
    ok = k >= 0
    kk = np.clip(k, 0, None)
    up = np.clip((t - rise[kk]) / ramp + 0.5, 0.0, 1.0)
    dn = np.clip((t - fall[kk]) / ramp + 0.5, 0.0, 1.0)
    x = LOW + np.where(ok, amp[kk] * (up - dn), 0.0)
    if noise:
        x = x + np.random.default_rng(seed).normal(0.0, noise, x.size)
    inside = (rise > 2) & (fall < n_samples - 3)
    return x, rise[inside], tooth[inside]


def pressure_signal(s: Synth, n_samples, base=1.0, swing=1.1, gx=0.02):
    phi = s.phi_of_t(np.arange(n_samples) / FS)
    v = np.full(n_samples, base)
    for c in s.tdcs(float(phi.max()) + 720.0):
        v = v + swing * np.exp(-((phi - c) / 25.0) ** 2) + gx * np.exp(-((phi - c - 360.0) / 25.0) ** 2)
    return v, phi


# --------------------------------------------------------------------------------------------
# edges


def test_trapezoid_edges_exact_subsample():
    """Linear ramps: the 50 % crossing lies between two samples on the ramp, so linear
    interpolation is exact; integer-sample timing would be off by up to half a sample."""
    s = Synth(rpm=1700.0, dip=0.08)
    x, rise, _ = wheel_signal(s, 20000, ramp=2.5)
    lv = D.signal_levels(x)
    assert lv.low_v == pytest.approx(LOW, abs=1e-9) and lv.high_v == pytest.approx(HIGH, abs=1e-9)
    pu = D.detect_pulses(x, D.auto_trigger(lv))
    assert len(pu) == rise.size
    err = pu.position - rise
    assert np.max(np.abs(err)) < 1e-6
    assert np.max(np.abs(np.round(rise) - rise)) > 0.3  # the sub-sample part matters


def test_fixed_level_timing_and_falling_edges():
    """Fixed-level timing at mid-level equals the constant fraction on full pulses; falling
    edges are timed on the falling ramp (known: rise + duty * pitch in angle)."""
    s = Synth(rpm=1200.0, dip=0.0)
    x, rise, _ = wheel_signal(s, 15000, ramp=3.0)
    lv = D.signal_levels(x)
    mid = 0.5 * (LOW + HIGH)
    tr = D.auto_trigger(lv, threshold_v=mid, fraction=0.0)
    pu = D.detect_pulses(x, tr)
    assert np.max(np.abs(pu.position - rise)) < 1e-6
    pf = D.detect_pulses(x, D.auto_trigger(lv, "falling"))
    fall = rise + 0.35 * 6.0 / (1200.0 * 6.0) * FS  # constant speed
    assert pf.position.size in (rise.size, rise.size - 1)
    assert np.max(np.abs(pf.position - fall[:pf.position.size])) < 1e-6


def test_noise_hysteresis():
    """Gaussian noise 0.05 V: the default band gives exactly one edge per tooth, timing rms
    about noise / slope; a band narrower than the noise chatters (extra edges)."""
    s = Synth(rpm=2400.0, dip=0.04)
    x, rise, _ = wheel_signal(s, 30000, ramp=2.0, noise=0.05, seed=3)
    lv = D.signal_levels(x)
    pu = D.detect_pulses(x, D.auto_trigger(lv))
    assert len(pu) == rise.size
    rms = float(np.sqrt(np.mean((pu.position - rise) ** 2)))
    slope = (HIGH - LOW) / 2.0  # V per sample
    assert rms < 3.0 * 0.05 / slope and rms > 0.2 * 0.05 / slope
    # slow flanks (30 samples at 600 rpm) + noise: with a 1 mV band the comparator chatters
    x6, rise6, _ = wheel_signal(Synth(rpm=600.0, dip=0.0), 30000, ramp=30.0, noise=0.05, seed=4)
    narrow = D.detect_pulses(x6, D.TriggerSettings(lower_v=1.649, upper_v=1.650, fraction=0.0, level_v=1.6495))
    good = D.detect_pulses(x6, D.auto_trigger(D.signal_levels(x6)))
    assert len(good) == rise6.size
    assert len(narrow) > rise6.size


def test_trigger_settings_errors():
    with pytest.raises(D.DaqSignalError, match="lower_v < upper_v"):
        D.TriggerSettings(lower_v=1.0, upper_v=0.5)
    with pytest.raises(D.DaqSignalError, match="polarity"):
        D.TriggerSettings(lower_v=0.0, upper_v=1.0, polarity="up")
    with pytest.raises(D.DaqSignalError, match="fixed timing level"):
        D.TriggerSettings(lower_v=0.0, upper_v=1.0, fraction=0.0, level_v=2.0)
    with pytest.raises(D.DaqSignalError, match="hysteresis"):
        D.auto_trigger(D.SignalLevels(0.0, 4.0, 0.01), threshold_v=1.0, hysteresis_v=0.0)


@pytest.mark.parametrize("bad, match", [
    (np.zeros(1000), "no two levels"),
    (np.r_[np.zeros(500), np.ones(500)] * 1e-12, "not separated from the noise"),
    (np.r_[np.zeros(10)], "too short"),
    (np.r_[np.zeros(500), np.nan, np.ones(500)], "non-finite value at sample 500"),
    (np.zeros((10, 10)), "1-D"),
])
def test_garbage_signal_errors(bad, match):
    with pytest.raises(D.DaqSignalError, match=match):
        D.signal_levels(bad)


def test_no_wheel_pattern_is_an_error():
    """A regular pulse train without a gap, or random noise, is not a 60-2 wheel."""
    t = np.arange(20000)
    square = np.where((t % 40) < 14, HIGH, LOW)
    lv = D.signal_levels(square)
    pu = D.detect_pulses(square, D.auto_trigger(lv))
    with pytest.raises(D.DaqSignalError, match="missing-tooth gap"):
        D.assign_teeth(pu, D.WheelSpec())
    rng = np.random.default_rng(1)
    noise = rng.choice([LOW, HIGH], 20000)
    pn = D.detect_pulses(noise, D.auto_trigger(D.signal_levels(noise)))
    with pytest.raises(D.DaqSignalError):
        tk = D.assign_teeth(pn, D.WheelSpec())
        if not D.valid_runs(tk):
            raise D.DaqSignalError("no valid revolution")
    with pytest.raises(D.DaqSignalError, match="not supported"):
        D.WheelSpec(60, 0)


# --------------------------------------------------------------------------------------------
# teeth, weak tooth, angle


def _track(x, **kw):
    lv = D.signal_levels(x)
    pu = D.detect_pulses(x, D.auto_trigger(lv))
    return D.assign_teeth(pu, D.WheelSpec(), signal_v=x, noise_v=lv.noise_v, **kw), pu


def test_teeth_numbering_with_speed_variation():
    """+-8 % speed dips and a 30 % coast-down over the record: every complete revolution has
    58 edges, tooth numbers match the generator, no pattern error."""
    base = Synth(rpm=1500.0, dip=0.08)

    def t_of_phi(phi, _b=base, _orig=base.t_of_phi):
        # deceleration: dt/dphi grows linearly by 30 % over 6000 deg
        phi = np.asarray(phi, dtype=np.float64)
        extra = 0.3 / _b.w0 * ((phi - _b.phi0) ** 2) / (2 * 6000.0)
        return _orig(phi) + extra

    base.t_of_phi = t_of_phi
    x, rise, tooth = wheel_signal(base, 40000)
    tk, _ = _track(x)
    c = tk.counts()
    assert c["pattern_errors"] == 0 and c["valid_revolutions"] == c["revolutions"] >= 5
    assert c["triggered_edges_per_revolution"] == {"58": c["revolutions"]}
    # positions and tooth numbers agree with the generator
    j = np.searchsorted(rise, tk.position)
    j = np.clip(j, 0, rise.size - 1)
    near = np.abs(rise[j] - tk.position) < 1e-6
    assert near.mean() > 0.99
    assert np.all(tooth[j[near]] == tk.tooth[near])


@pytest.mark.parametrize("weak_amp, expect", [(2.6, "triggered"), (0.6, "recovered"), (0.0, "lost")])
def test_weak_tooth(weak_amp, expect):
    """Tooth 0 with a small pulse: above the trigger band it is triggered and flagged weak;
    below it the gap looks 4 pitches long (57 triggered edges) and the pulse is recovered
    inside the gap, timed at half its own swing (exact on a trapezoid); with no pulse at all
    the edge is lost (never invented)."""
    s = Synth(rpm=2000.0, dip=0.05)
    x, rise, tooth = wheel_signal(s, 40000, weak_amp=weak_amp)
    tk, pu = _track(x)
    c = tk.counts()
    n = c["revolutions"]
    assert c["pattern_errors"] == 0 and c["valid_revolutions"] == n >= 5
    key = {"triggered": "weak_tooth_triggered", "recovered": "weak_tooth_recovered", "lost": "weak_tooth_lost"}[expect]
    assert c[key] == n
    assert c["triggered_edges_per_revolution"] == ({"58": n} if expect == "triggered" else {"57": n})
    t0 = rise[tooth == 0]
    found = tk.position[(tk.tooth == 0) & (tk.revolution >= 0)]
    if expect == "lost":
        assert found.size == 0
    else:
        j = np.searchsorted(t0, found)
        assert np.max(np.abs(t0[np.clip(j, 0, t0.size - 1)] - found)) < 1e-6
        assert np.all(tk.weak[tk.tooth == 0][tk.revolution[tk.tooth == 0] >= 0] ==
                      (D.WEAK_TRIGGERED if expect == "triggered" else D.WEAK_RECOVERED))


def test_weak_tooth_not_found_without_signal():
    """Without the raw signal the search cannot run: the weak edge is lost, not invented."""
    s = Synth(rpm=2000.0)
    x, _, _ = wheel_signal(s, 30000, weak_amp=0.6)
    lv = D.signal_levels(x)
    pu = D.detect_pulses(x, D.auto_trigger(lv))
    tk = D.assign_teeth(pu, D.WheelSpec())
    assert tk.counts()["weak_tooth_lost"] == tk.counts()["revolutions"]


def test_angle_map_accuracy():
    """Cubic spline through the regular teeth vs the generator's exact angle: < 0.01 deg over
    the map with 8 % speed dips (pitch 6 deg, 24 deg across the gap)."""
    s = Synth(rpm=1500.0, dip=0.08)
    x, _, _ = wheel_signal(s, 40000)
    tk, _ = _track(x)
    r0, r1 = D.valid_runs(tk)[0]
    amap = D.angle_map(tk, r0, r1)
    truth = s.phi_of_t(amap.sample_index / FS) - 360.0 * r0
    err = amap.sample_angle_deg - truth
    assert np.max(np.abs(err)) < 0.01
    # and it is not trivially so: a linear interpolation is worse by an order of magnitude
    lin = np.interp(amap.sample_index, amap.knots, amap.knot_angle_deg)
    assert np.max(np.abs(lin - truth)) > 10 * np.max(np.abs(err))


def test_tooth_pitch_error_does_not_move_reference():
    """A pitch error on tooth 0 alone (the weak tooth's bias) leaves the angle map unchanged:
    the reference is the regular tooth grid."""
    s = Synth(rpm=2000.0, dip=0.05)
    pe = np.zeros(58)
    pe[0] = 1.5
    x, _, _ = wheel_signal(s, 30000, pitch_err_deg=pe)
    tk, _ = _track(x)
    r0, r1 = D.valid_runs(tk)[0]
    amap = D.angle_map(tk, r0, r1)
    truth = s.phi_of_t(amap.sample_index / FS) - 360.0 * r0
    assert np.max(np.abs(amap.sample_angle_deg - truth)) < 0.01
    a0 = amap.angle_deg(tk.position[(tk.tooth == 0) & (tk.revolution > r0) & (tk.revolution <= r1)])
    assert np.allclose(np.mod(a0 + 180, 360) - 180, 1.5, atol=0.02)


# --------------------------------------------------------------------------------------------
# phase, firing indicator


@pytest.mark.parametrize("parity", [0, 1])
def test_phase_from_pressure(parity):
    s = Synth(rpm=1500.0, comp_parity=parity, tdc_deg=243.7)
    n = 40000
    x, _, _ = wheel_signal(s, n)
    v, _ = pressure_signal(s, n)
    tk, _ = _track(x)
    r0, r1 = D.valid_runs(tk)[0]
    amap = D.angle_map(tk, r0, r1)
    ph = D.find_phase(amap, v, 243.7)
    assert ph.compression_parity == (parity - r0) % 2
    assert ph.agreement == 1.0 and ph.peak_ratio_min > 20
    assert abs(ph.peak_offset_deg) < 0.3
    # a TDC angle off by 100 deg: the parity is still found, the offset reports the misfit
    ph2 = D.find_phase(amap, v, 143.7)
    assert ph2.compression_parity == ph.compression_parity
    assert ph2.peak_offset_deg == pytest.approx(100.0, abs=0.3)


def test_firing_indicator_offset_and_gain_free():
    a = np.arange(-360.0, 360.0, 0.5)
    motored = 1.0 + np.exp(-(a / 30.0) ** 2) - 0.02 * np.exp(-((a - 20.0) / 30.0) ** 2)
    fired = motored + 1.5 * np.exp(-((a - 25.0) / 25.0) ** 2)
    fm = D.firing_indicator(motored, -360.0, 0.5)
    ff = D.firing_indicator(fired, -360.0, 0.5)
    assert -0.05 < fm < 0.0 and ff > 0.5
    assert D.firing_indicator(3.0 * fired - 7.0, -360.0, 0.5) == pytest.approx(ff, rel=1e-12)
    assert math.isnan(D.firing_indicator(-motored, -360.0, 0.5))


# --------------------------------------------------------------------------------------------
# the importer end to end


def _write_daq(path: Path, s: Synth, n=50000, weak_amp=0.6, cols=("t", "w", "p"), pressure_base=1.0):
    x, rise, tooth = wheel_signal(s, n, weak_amp=weak_amp)
    v, phi = pressure_signal(s, n, base=pressure_base)
    data = {"t": np.arange(n) / FS, "w": x, "p": v}
    table = np.stack([data[c] for c in cols], axis=1)
    with gzip.open(path, "wt") as f:
        np.savetxt(f, table, fmt="%.9g", delimiter="\t")
    return rise, tooth, phi


def test_import_end_to_end(tmp_path, cfg):
    """A generated genset-like file: edges as 80 MHz ticks within 0.001 sample of the truth,
    counters consecutive and phase locked, per-cycle pressure = gain * voltage on the ATDC
    grid with the peak at TDC, and the signal chain's cycle sees the speed dip at TDC."""
    from monitor.signal.chain import SignalOptions, process_edges

    s = Synth(rpm=1500.0, dip=0.06, comp_parity=1, tdc_deg=cfg.wheel.first_tooth_to_tdc1_deg)
    f = tmp_path / "synth.txt.gz"
    rise, tooth, phi = _write_daq(f, s)
    out = tmp_path / "synth.mcap"
    rep = import_daq([f], out, cfg, DaqOptions(pressure_gain_bar_per_v=13.0))
    fr = rep["files"][0]
    assert fr["pattern_errors"] == 0 and fr["weak_tooth_recovered"] == fr["revolutions"]
    assert fr["phase"][0]["agreement"] == 1.0
    assert fr["speed_rpm"] == pytest.approx(1500.0 * (1 - 0.06 * 40 * math.sqrt(math.pi) / 720), rel=0.01)
    rec = read_recording(out)
    assert not rec.problems and rec.complete
    assert rec.engine.engine.name == cfg.engine.name
    ticks = rec.ticks()
    counters = rec.counters()
    t_true = rise / FS * cfg.sensor.timer_hz
    j = np.clip(np.searchsorted(t_true, ticks - 400), 0, t_true.size - 1)
    assert np.max(np.abs(t_true[j] - ticks)) < 0.001 * cfg.sensor.timer_hz / FS + 1
    assert np.all(np.diff(counters) == 1)
    # phase lock: tooth 0 of a gas-exchange revolution has counter = 0 mod 116
    ang = s.phi_of_t(ticks / cfg.sensor.timer_hz)
    rev = np.floor((ang + 3.0) / 360.0).astype(int)
    t0 = (np.abs(ang - 360.0 * rev) < 0.01)
    assert np.all((counters[t0] % 116 == 0) == (rev[t0] % 2 != s.parity))
    # operating point: motored (no combustion asymmetry), speed from the data
    assert [op.mode for op in rec.operating_points] == ["motored"]
    assert rec.operating_points[0].extra["source_file"] == "synth.txt.gz"
    # pressure: raw voltage * gain, peak at 0 ATDC
    assert len(rec.pressure) == fr["cycles"] >= 5
    for pc in rec.pressure:
        a = pc.angle_start_deg + pc.step_deg * np.arange(pc.pressure_pa.size)
        assert pc.angle_start_deg == -360.0 and pc.step_deg == 0.5 and pc.pressure_pa.size == 1440
        assert abs(a[np.argmax(pc.pressure_pa)]) <= 0.5
        assert pc.pressure_pa.max() == pytest.approx(13.0e5 * (1.0 + 1.1 + 0.0), rel=2e-3)
        assert pc.pressure_pa.min() == pytest.approx(13.0e5 * 1.0, rel=1e-3)
    # the signal chain syncs and puts the speed dip at its firing TDC
    blocks = process_edges(rec.engine, ticks, counters, None, SignalOptions(cycles_per_block=4,
                                                                            emit_partial_block=True))
    assert blocks
    for b in blocks:
        k = int(np.argmin(b.omega_raw_rad_s))
        assert min(k, 720 - k) <= 2


def test_import_two_files_and_pegging(tmp_path, cfg):
    """Two files -> one recording: bench time and counters continue (gap, phase lock kept);
    pegging sets the intake-BDC mean."""
    f1, f2 = tmp_path / "a.txt.gz", tmp_path / "b.txt"
    _write_daq(f1, Synth(rpm=1500.0, comp_parity=0), n=30000)
    rise, tooth, phi = _write_daq(tmp_path / "b.txt.gz", Synth(rpm=1800.0, comp_parity=1), n=30000)
    with gzip.open(tmp_path / "b.txt.gz", "rt") as g:
        f2.write_text(g.read())
    out = tmp_path / "ab.mcap"
    rep = import_daq([f1, f2], out, cfg, DaqOptions(peg_pa=1.0e5))
    rec = read_recording(out)
    assert not rec.problems
    starts = [f["bench_start_s"] for f in rep["recording"]["files"]]
    assert starts == [0.0, pytest.approx(0.3 + 1.0)]
    c = rec.counters()
    jumps = np.flatnonzero(np.diff(c) != 1)
    assert jumps.size == 1 and (c[jumps[0] + 1] - c[jumps[0]]) % 65536 > 4 * 58
    assert [op.extra["source_file"] for op in rec.operating_points] == ["a.txt.gz", "b.txt"]
    assert [round(op.speed_rpm, -2) for op in rec.operating_points] == [1500.0, 1800.0]
    for pc in rec.pressure:
        a = pc.angle_start_deg + pc.step_deg * np.arange(pc.pressure_pa.size)
        win = (a >= -185) & (a <= -175)
        assert pc.pressure_pa[win].mean() == pytest.approx(1.0e5, rel=1e-9)


def test_import_fired_then_motored_operating_points(tmp_path, cfg):
    """Combustion in the first cycles only: one operating point per mode change."""
    s = Synth(rpm=1500.0)
    n = 50000
    x, _, _ = wheel_signal(s, n, weak_amp=0.6)
    v, phi = pressure_signal(s, n)
    fired_end = 3 * 720.0 + s.tdc + 360.0 * s.parity
    for c in s.tdcs(float(phi.max())):
        if c < fired_end:
            v = v + 1.2 * np.exp(-((phi - c - 25.0) / 25.0) ** 2)
    fi = analyse_samples(x, v, cfg, DaqOptions())
    modes = [c.mode for c in fi.cycles]
    k = modes.index("motored")
    assert k >= 1 and all(m == "fired" for m in modes[:k]) and all(m == "motored" for m in modes[k:])
    from monitor.daq_import import write_recording

    write_recording(tmp_path / "fm.mcap", cfg, [fi], DaqOptions())
    rec = read_recording(tmp_path / "fm.mcap")
    assert [op.mode for op in rec.operating_points] == ["fired", "motored"]
    assert rec.operating_points[1].log_time_ns > rec.operating_points[0].log_time_ns


# --------------------------------------------------------------------------------------------
# bad input


def test_read_table_errors_and_truncation(tmp_path):
    good = tmp_path / "g.txt"
    good.write_text("0\t1.0\t2.0\n1e-5\t1.5\t2.5\n2e-5\t1.")
    data, warn = read_daq_table(good)
    assert data.shape == (2, 3) and "cut off" in warn[0]
    comma = tmp_path / "c.txt"
    comma.write_text("0\t1,5\t2,0\n1\t1,25\t3,0\n")
    data, warn = read_daq_table(comma)
    assert data[0, 1] == 1.5 and data[1, 1] == 1.25 and "decimal commas" in warn[0]
    cases = {
        "bad.txt": ("0\t1\t2\n1\tabc\t3\n2\t1\t2\n", "line 2 is not numeric"),
        "cols.txt": ("0\t1\t2\n1\t3\n2\t1\t2\n", "line 2 has 2 fields"),
        "empty.txt": ("\n\n", "empty file"),
        "nan.txt": ("0\t1\t2\n1\tnan\t3\n", "non-finite value at line 2, column 2"),
    }
    for name, (text, match) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(DaqImportError, match=match):
            read_daq_table(p)
    binary = tmp_path / "b.txt"
    binary.write_bytes(b"\x00\x01\x02garbage")
    with pytest.raises(DaqImportError, match="binary"):
        read_daq_table(binary)
    gz = tmp_path / "t.txt.gz"
    gz.write_bytes(gzip.compress(b"0\t1\t2\n" * 1000)[:-20])
    with pytest.raises(DaqImportError, match="damaged gzip"):
        read_daq_table(gz)
    with pytest.raises(DaqImportError, match="no such file"):
        read_daq_table(tmp_path / "missing.txt")
    with pytest.raises(DaqImportError, match="at least 4"):
        read_daq_table(good, min_columns=4)


def test_import_errors(tmp_path, cfg):
    f = tmp_path / "s.txt.gz"
    _write_daq(f, Synth(), n=20000)
    with pytest.raises(DaqImportError, match="sample rate"):
        import_daq([f], tmp_path / "o.mcap", cfg, DaqOptions(sample_rate_hz=50_000.0))
    with pytest.raises(DaqImportError, match="need at least 5"):
        import_daq([f], tmp_path / "o.mcap", cfg, DaqOptions(pressure_column=5))
    with pytest.raises(DaqImportError, match="no input files"):
        import_daq([], tmp_path / "o.mcap", cfg, DaqOptions())
    # the pressure column given as wheel: no two-level pulse train with a gap
    with pytest.raises(DaqImportError, match="s.txt.gz"):
        import_daq([f], tmp_path / "o.mcap", cfg, DaqOptions(wheel_column=3, pressure_column=2))
    short = tmp_path / "short.txt.gz"
    _write_daq(short, Synth(), n=2000)
    with pytest.raises(DaqImportError, match="too short"):
        import_daq([short], tmp_path / "o.mcap", cfg, DaqOptions())


@pytest.mark.parametrize("kw, match", [
    ({"wheel_column": 0}, "wheel_column"), ({"pressure_column": 2}, "must differ"),
    ({"sample_rate_hz": -1.0}, "sample_rate_hz"), ({"pressure_gain_bar_per_v": 0.0}, "gain"),
    ({"peg_pa": -5.0}, "peg_pa"), ({"polarity": "up"}, "polarity"), ({"mode": "idle"}, "mode"),
    ({"step_deg": 0.7}, "step_deg"), ({"pressure_column": None}, "phase must be given"),
    ({"timing_fraction": 0.0}, "needs threshold_v"), ({"phase_parity": 2}, "phase_parity"),
])
def test_option_errors(kw, match):
    with pytest.raises(DaqImportError, match=match):
        DaqOptions(**kw)


def test_cli_import(tmp_path, capsys):
    from monitor.cli import main

    f = tmp_path / "s.txt.gz"
    _write_daq(f, Synth(), n=30000)
    out = tmp_path / "cli.mcap"
    rc = main(["import-daq", str(f), "--wheel-column", "2", "--pressure-column", "3", "--out", str(out),
               "--report", str(tmp_path / "r.json")])
    assert rc == 0 and out.exists() and (tmp_path / "r.json").exists()
    text = capsys.readouterr().out
    assert "weak tooth" in text and "recovered" in text
    rc = main(["import-daq", str(tmp_path / "nope.txt"), "--wheel-column", "2", "--pressure-column", "3",
               "--out", str(out)])
    assert rc == 2 and "no such file" in capsys.readouterr().err


def test_glitch_splits_the_record_into_runs(tmp_path, cfg):
    """A spurious pulse between two teeth breaks one revolution: it is rejected (pattern
    error), the record is written as two runs with a counter jump between them, no
    pressure cycle spans the bad revolution, and the signal chain re-syncs after it."""
    from monitor.signal.chain import SignalChain, SignalOptions
    from monitor.daq_import import write_recording

    s = Synth(rpm=1500.0, comp_parity=1, tdc_deg=cfg.wheel.first_tooth_to_tdc1_deg)
    n = 100000
    x, rise, tooth = wheel_signal(s, n, weak_amp=0.6)
    v, phi = pressure_signal(s, n)
    mid_rev = int(np.median(np.flatnonzero(tooth == 20)))
    k = int(0.5 * (rise[mid_rev] + rise[mid_rev + 1])) + 5  # between teeth 20 and 21, on the low level
    x[k:k + 3] = HIGH
    fi = analyse_samples(x, v, cfg, DaqOptions())
    assert fi.report["pattern_errors"] == 1 and len(fi.report["runs"]) == 2
    bad = [r for r in range(fi.track.n_revolutions - 1) if not fi.track.rev_valid[r]]
    assert len(bad) == 1
    for c in fi.cycles:
        assert not (c.start_position <= k <= c.end_position)
    out = tmp_path / "glitch.mcap"
    write_recording(out, cfg, [fi], DaqOptions())
    rec = read_recording(out)
    assert not rec.problems
    c = rec.counters()
    jumps = np.flatnonzero(np.diff(c) != 1)
    assert jumps.size == 1 and (c[jumps[0] + 1] - c[jumps[0]]) % 65536 > 58
    chain = SignalChain(rec.engine, SignalOptions(cycles_per_block=2, emit_partial_block=True))
    blocks = chain.feed_edges(rec.ticks(), c) + chain.finish()
    st = chain.stats
    assert st.sync_acquisitions == 2 and st.cycles >= 4
    for b in blocks:  # the phase survives the jump (counter parity kept)
        kmin = int(np.argmin(b.omega_raw_rad_s))
        assert min(kmin, 720 - kmin) <= 2


def test_daq_source_gives_the_events_the_import_writes(tmp_path, cfg):
    """The DAQ adapter of the Source protocol yields the engine, then the same operating points,
    edge batches and pressure cycles as the recording ``import-daq`` writes from the same files."""
    from monitor.acquisition.events import Source
    from monitor.daq_import import DaqSource
    from monitor.signal.types import EdgeBatch, OperatingPoint, PressureCycle
    from replay.reader import RecordingReader

    s = Synth(rpm=1500.0, dip=0.06, comp_parity=1, tdc_deg=cfg.wheel.first_tooth_to_tdc1_deg)
    f = tmp_path / "synth.txt.gz"
    _write_daq(f, s, n=30000)
    opts = DaqOptions(pressure_gain_bar_per_v=13.0)
    import_daq([f], tmp_path / "synth.mcap", cfg, opts)
    src = DaqSource([f], cfg, opts)
    assert isinstance(src, Source)
    with src:
        direct = list(src)
    read = [e for e in RecordingReader(tmp_path / "synth.mcap")]
    assert direct[0] is cfg and read[0].engine.name == cfg.engine.name
    kinds = (OperatingPoint, EdgeBatch, PressureCycle)
    a = [e for e in direct[1:] if isinstance(e, kinds)]
    b = [e for e in read[1:] if isinstance(e, kinds)]
    assert len(a) == len(b) > 10
    for x, y in zip(a, b):
        assert type(x) is type(y)
        if isinstance(x, EdgeBatch):
            assert x.counter == y.counter and np.array_equal(x.ticks, y.ticks)
        elif isinstance(x, PressureCycle):
            assert x.cycle == y.cycle and np.allclose(x.pressure_pa, y.pressure_pa, rtol=1e-12)
        else:
            assert x.mode == y.mode and x.speed_rpm == pytest.approx(y.speed_rpm, rel=1e-12)
    with pytest.raises(DaqImportError, match="no input files"):
        DaqSource([], cfg, opts)
