"""Wheel learning: pitch-error and run-out estimates against the injected truth; reference ripple; gating."""
import math
from dataclasses import replace

import numpy as np
import pytest

from monitor.bench.edges import PeriodicSpeed, SpeedFunction, WheelErrors, harmonic_ripple, synthesize_edges
from monitor.signal.chain import SignalChain, SignalOptions
from monitor.signal.errors import SignalError
from monitor.signal.sync import WheelLayout
from monitor.signal.types import OperatingPoint
from monitor.signal.wheel import first_order_design, reference_speed_factors

W0 = 3000 * math.pi / 30
GRID = np.arange(7200) * 0.1
LEARN = SignalOptions(cycles_per_block=1, smoothing="none", pitch_learning="continuous", min_learn_revolutions=5)


def _pitch(seed, layout, orthogonal):
    e = np.random.default_rng(seed).normal(0, 0.02, layout.n_teeth)
    if orthogonal:  # remove offset and first order, so that all first order is run-out
        x = first_order_design(layout)
        e -= x @ np.linalg.lstsq(x, e, rcond=None)[0]
    return e


def _learn_trajectory(engine, s, targets, opts=LEARN, ref=None):
    chain = SignalChain(engine, opts)
    if ref is not None:
        chain.set_reference_ripple(ref)
    tk, c, cm = s.edge_arrays()
    got = {}
    for lo in range(0, tk.size, 58):
        chain.feed_edges(tk[lo:lo + 58], c[lo:lo + 58], cm[lo:lo + 58])
        n = chain.stats.revolutions_learned
        if n in targets and n not in got:
            got[n] = chain.wheel_estimate()
    return chain, got


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_exact_at_constant_speed_without_noise(engine):
    """No quantisation to speak of (1 THz timer), no jitter: the estimate is the injected wheel after 3 revolutions."""
    cfg = engine.replace(sensor={"timer_hz": 1e12, "timer_bits": 62})
    layout = WheelLayout.from_config(cfg)
    wheel = WheelErrors(_pitch(1, layout, False), runout_rel=3e-4, runout_phase_deg=40.0)
    s = synthesize_edges(cfg, PeriodicSpeed(np.full(720, W0)), n_cycles=4, wheel=wheel)
    chain, got = _learn_trajectory(cfg, s, {3})
    est = got[3]
    # what is left is the 1 ps timer step: ~3e-9 of a 333 us interval, ~2e-8 deg cumulated over teeth
    assert _rms(est.interval_error - wheel.interval_error(layout)) < 1e-8
    assert np.abs(est.tooth_error_deg - wheel.relative_tooth_error_deg(layout)).max() < 5e-8


def test_pitch_and_runout_converge_with_timer_noise(engine):
    """80 MHz timer + 20 ns rms jitter at 3000 rpm; 0.02 deg rms pitch errors, run-out 3e-4 at 40 deg.

    Measured (two wheel/noise seeds) rms error of the interval errors (true ~4e-3 rms) vs
    revolutions learned: 1 -> 8e-5, 5 -> 4e-5, 20 -> 1.8e-5, 80 -> 9e-6, 320 -> 5e-6
    (1/sqrt(n), matching the reported standard error); tooth positions 5e-4 deg rms after 1,
    3e-5 deg after 320; run-out amplitude error 0.06-2 % after 1 revolution, < 0.1 % after
    80, phase error 0.6 deg after 1, < 0.1 deg after 20.
    """
    layout = WheelLayout.from_config(engine)
    wheel = WheelErrors(_pitch(2, layout, True), runout_rel=3e-4, runout_phase_deg=40.0)
    s = synthesize_edges(engine, PeriodicSpeed(np.full(720, W0)), n_cycles=165, wheel=wheel, jitter_s=20e-9,
                         seed=6)
    targets = (5, 20, 80, 320)
    chain, got = _learn_trajectory(engine, s, set(targets))
    true_eps = wheel.interval_error(layout)
    assert _rms(true_eps) > 3e-3
    err = {n: _rms(got[n].interval_error - true_eps) for n in targets}
    se = {n: _rms(got[n].interval_error_se) for n in targets}
    for n in targets:
        assert 0.5 < err[n] / se[n] < 2.0, (n, err[n], se[n])  # the reported standard error is honest
    assert err[320] < 8e-6
    assert err[320] / err[20] < 0.4 and err[80] / err[5] < 0.4  # ~ 1/sqrt(n)
    est = got[320]
    assert abs(est.runout_rel / 3e-4 - 1) < 3e-3
    assert abs((est.runout_phase_deg - 40.0 + 180) % 360 - 180) < 0.1
    assert abs(est.runout_rel - 3e-4) < 5 * est.runout_rel_se + 1e-7
    tooth_err = est.tooth_error_deg - wheel.relative_tooth_error_deg(layout)
    assert _rms(tooth_err) < 2e-4 and _rms(est.tooth_error_se_deg) < 2e-4  # deg


def test_runout_absorbs_the_first_order_of_pitch_errors(engine):
    """With arbitrary pitch errors, the first crank order of the whole pattern is reported as run-out."""
    layout = WheelLayout.from_config(engine)
    pitch = _pitch(3, layout, False)
    wheel = WheelErrors(pitch, runout_rel=3e-4, runout_phase_deg=-120.0)
    s = synthesize_edges(engine, PeriodicSpeed(np.full(720, W0)), n_cycles=42, wheel=wheel, jitter_s=20e-9, seed=1)
    _, got = _learn_trajectory(engine, s, {80})
    est = got[80]
    x = first_order_design(layout)
    _, a, b = np.linalg.lstsq(x, wheel.tooth_error_deg(layout), rcond=None)[0]
    amp = math.radians(math.hypot(a, b))
    phase = math.degrees(math.atan2(-a, b))
    assert abs(amp / 3e-4 - 1) > 0.02  # the pitch errors really have a first-order part
    assert abs(est.runout_rel / amp - 1) < 0.01
    assert abs((est.runout_phase_deg - phase + 180) % 360 - 180) < 0.5
    # decomposition: offset + run-out + pitch = tooth error, with the run-out from the kernel's own average
    resid = est.tooth_error_deg - est.runout_tooth_error_deg(layout) - est.pitch_error_deg
    assert np.ptp(resid) < 1e-9
    assert np.abs(x[:, 1:].T @ est.pitch_error_deg).max() < 1e-9


def test_reference_ripple_is_needed_and_sufficient(engine):
    """A per-revolution ripple (inertia / compression, 2nd + 4th order) looks exactly like wheel errors.

    Without the reference the estimate absorbs it (error ~1e-3, the ripple's size); with it
    the estimate is as good as at constant speed.
    """
    layout = WheelLayout.from_config(engine)
    wheel = WheelErrors(_pitch(4, layout, False), runout_rel=2e-4, runout_phase_deg=10.0)
    rip = {2.0: (0.0015, 0.7), 4.0: (0.0003, 0.2)}
    motion = PeriodicSpeed(W0 * (1 + harmonic_ripple(rip, GRID)))
    s = synthesize_edges(engine, motion, n_cycles=42, wheel=wheel, jitter_s=20e-9, seed=2)
    true_eps = wheel.interval_error(layout)
    _, without = _learn_trajectory(engine, s, {80})
    _, with_grid = _learn_trajectory(engine, s, {80}, ref=harmonic_ripple(rip, np.arange(720.0)))
    # the same reference given per tooth interval: interval means of the ripple, 1 + r = 1 / mean(1 / (1 + ripple))
    g = reference_speed_factors(layout, harmonic_ripple(rip, np.arange(7200) * 0.1))
    _, with_intervals = _learn_trajectory(engine, s, {80}, ref=g - 1.0)
    assert _rms(without[80].interval_error - true_eps) > 5e-4
    assert _rms(with_grid[80].interval_error - true_eps) < 2e-5
    assert _rms(with_intervals[80].interval_error - true_eps) < 2e-5


def test_mean_speed_ramp_is_compensated(engine):
    layout = WheelLayout.from_config(engine)
    wheel = WheelErrors(_pitch(5, layout, False))
    s = synthesize_edges(engine, PeriodicSpeed(np.full(720, W0), ramp_rel_per_cycle=0.02), n_cycles=42,
                         wheel=wheel, jitter_s=20e-9, seed=3)
    true_eps = wheel.interval_error(layout)
    _, comp = _learn_trajectory(engine, s, {80})
    opts = SignalOptions(cycles_per_block=1, smoothing="none", pitch_learning="continuous", ramp_compensation=False)
    _, raw = _learn_trajectory(engine, s, {80}, opts=opts)
    assert _rms(comp[80].interval_error - true_eps) < 2e-5
    assert _rms(raw[80].interval_error - true_eps) > 1e-3  # +1 % speed per revolution, uncompensated


@pytest.fixture(scope="module")
def wheel_stream(engine):
    layout = WheelLayout.from_config(engine)
    wheel = WheelErrors(_pitch(6, layout, False), runout_rel=3e-4, runout_phase_deg=40.0)
    return synthesize_edges(engine, PeriodicSpeed(np.full(720, W0)), n_cycles=60, wheel=wheel, jitter_s=20e-9,
                            seed=4)


def test_learning_gates_and_freeze(engine, wheel_stream):
    tk, c, cm = wheel_stream.edge_arrays()
    parts = np.array_split(np.arange(tk.size), 6)

    def feed(chain, k):
        p = parts[k]
        return chain.feed_edges(tk[p], c[p], cm[p])

    chain = SignalChain(engine, SignalOptions(cycles_per_block=1, smoothing="none"))
    assert chain.options.pitch_learning == "gated" and not chain.learning
    feed(chain, 0)
    assert chain.stats.revolutions_learned == 0
    chain.set_operating_point(OperatingPoint(mode="fired"))
    feed(chain, 1)
    assert chain.stats.revolutions_learned == 0
    chain.set_operating_point(OperatingPoint(mode="motored"))
    out = feed(chain, 2)
    n = chain.stats.revolutions_learned
    assert n > 15 and chain.learning
    assert any("wheel_learning" in b.flags for b in out)
    chain.set_learning(False)  # freeze
    frozen = chain.wheel_estimate()
    out = feed(chain, 3)
    est = chain.wheel_estimate()
    assert est.revolutions == n and np.array_equal(est.interval_error, frozen.interval_error)
    assert all("wheel_corrected" in b.flags and "wheel_learning" not in b.flags for b in out)
    chain.set_learning(None)  # back to the operating point rule: motored
    feed(chain, 4)
    assert chain.stats.revolutions_learned > n
    chain.set_operating_point(OperatingPoint(mode="cranking"))
    assert chain.learning
    off = SignalChain(engine, SignalOptions(pitch_learning="off"))
    off.set_operating_point(OperatingPoint(mode="motored"))
    assert not off.learning


def test_correction_applied_once_and_by_parts(engine, wheel_stream):
    tk, c, cm = wheel_stream.edge_arrays()
    layout = WheelLayout.from_config(engine)
    corr = {}
    for ap, ar in ((True, True), (True, False), (False, True)):
        opts = SignalOptions(pitch_learning="continuous", apply_pitch=ap, apply_runout=ar, min_learn_revolutions=30)
        chain = SignalChain(engine, opts)
        chain.feed_edges(tk[:58 * 20], c[:58 * 20], cm[:58 * 20])
        assert chain.stats.revolutions_learned < 30
        assert not chain.applied_tooth_correction_deg.any() and not chain.wheel_estimate().applied
        chain.feed_edges(tk, c, cm)
        corr[ap, ar] = chain.applied_tooth_correction_deg
        est = chain.wheel_estimate()
    assert est.applied
    assert np.allclose(corr[True, True], est.tooth_error_deg, atol=1e-12)
    ro = est.runout_tooth_error_deg(layout)
    assert np.allclose(corr[False, True], ro - ro[0], atol=1e-12)
    assert np.allclose(corr[True, False], corr[True, True] - corr[False, True], atol=1e-12)
    assert corr[True, True][0] == 0.0


def test_estimate_save_and_load(engine, wheel_stream):
    tk, c, cm = wheel_stream.edge_arrays()
    half = tk.size // 2
    a = SignalChain(engine, SignalOptions(cycles_per_block=1, smoothing="none", pitch_learning="continuous"))
    a.feed_edges(tk[:half], c[:half], cm[:half])
    a.set_learning(False)
    est = a.wheel_estimate()
    b = SignalChain(engine, SignalOptions(cycles_per_block=1, smoothing="none", pitch_learning="off"))
    b.load_wheel_estimate(est)
    assert np.array_equal(b.applied_tooth_correction_deg, a.applied_tooth_correction_deg)
    out_a = {x.t_start_ns: x.cycle_omega_rad_s for x in a.feed_edges(tk[half:], c[half:], cm[half:])}
    out_b = {x.t_start_ns: x.cycle_omega_rad_s for x in b.feed_edges(tk[half:], c[half:], cm[half:])}
    common = out_a.keys() & out_b.keys()
    assert len(common) >= len(out_a) - 2
    for k in common:
        assert np.array_equal(out_a[k], out_b[k])
    e2 = b.wheel_estimate()
    assert e2.revolutions == est.revolutions and np.allclose(e2.interval_error_se, est.interval_error_se)
    with pytest.raises(SignalError):
        b.load_wheel_estimate(type(est)(**{**est.__dict__, "interval_error": np.zeros(3)}))
    b.reset_wheel_estimate()
    assert b.wheel_estimate().revolutions == 0 and not b.applied_tooth_correction_deg.any()


def test_reference_ripple_input_validation(engine):
    layout = WheelLayout.from_config(engine)
    with pytest.raises(SignalError):
        reference_speed_factors(layout, np.zeros((3, 58)))
    with pytest.raises(SignalError):
        reference_speed_factors(layout, np.array([0.0, np.nan, 0.0, 0.0]))
    g = reference_speed_factors(layout, np.zeros(720))
    assert np.allclose(g, 1.0)
    # a constant relative offset does not change the shape: factors are relative to the mean only
    r = harmonic_ripple({2.0: (0.01, 0.0)}, np.arange(720.0))
    g1 = reference_speed_factors(layout, r)
    # interval mean of cos(2 phi) over [a, a + w]: exact for the slowness of a small ripple to O(1e-4)
    a = layout.tooth0_crank_angle_deg[0] + layout.tooth_angle_deg
    w = layout.interval_deg
    mean_cos = (np.sin(np.radians(2 * (a + w))) - np.sin(np.radians(2 * a))) / (2 * np.radians(w))
    assert np.allclose(g1[0] - 1, 0.01 * mean_cos, atol=2e-4 * 0.01 + 1e-4 * 0.01)


def test_a_bending_speed_trend_is_not_learned(engine):
    """The dynamometer starting the ramp into the next phase within the last learned
    revolutions: the speed trend bends there, which the linear trend correction cannot
    follow. Those revolutions are left out, so a perfect wheel stays perfect (measured on a
    bench recording: a run-out of 5.5e-5 learned from the last motored revolutions)."""
    phi0 = 38 * 360.0 + 100.0

    def omega(phi):
        x = np.clip((phi - phi0) / 360.0, 0.0, None)
        return W0 * (1.0 + 0.03 * x**2)

    s = synthesize_edges(engine, SpeedFunction(omega), n_cycles=20, jitter_s=10e-9, seed=5)
    tk, c, cm = s.edge_arrays()
    est = {}
    for curv in (1e-3, 0.0):
        chain = SignalChain(engine, replace(LEARN, learn_max_period_curvature=curv))
        chain.feed_edges(tk, c, cm)
        est[curv] = (chain.wheel_estimate(), chain.stats)
    guarded, st = est[1e-3]
    assert 1 <= st.revolutions_not_learned <= 3 and st.revolutions_learned >= 34
    assert guarded.runout_rel < 2e-6, guarded.runout_rel
    assert est[0.0][0].runout_rel > 10 * guarded.runout_rel and est[0.0][1].revolutions_not_learned == 0


def test_learning_curvature_option_is_checked():
    from monitor.signal.errors import SignalConfigError

    with pytest.raises(SignalConfigError, match="learn_max_period_curvature"):
        SignalOptions(learn_max_period_curvature=-1.0)
