"""What identification sees of a fired block (``monitor.segment.identification_block``):
misfiring cycles left out, a speed drift inside the block removed, a clean block unchanged.

Synthetic cycles (a 4-cylinder firing ripple, white noise) for the rules; a bench recording
with a hidden misfire through the node for the effect on the per-block fits.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from monitor.segment import DRIFT_REL, identification_block
from monitor.signal.chain import AveragedCycle
from monitor.signal.smoothing import periodic_smoothing_spline

OMEGA0 = 314.0
N_CYC = 10


def _ripple(cfg) -> np.ndarray:
    th = np.arange(720.0)
    om = np.full(720, OMEGA0)
    for tdc in cfg.engine.firing_tdc_deg:
        # a speed rise over each cylinder's expansion stroke, a fall over the compression before it
        om += 2.0 * np.sin(np.deg2rad(((th - tdc) % 720.0)) * 2.0) * (((th - tdc) % 720.0) < 180.0)
    return om


def _block(cycles: np.ndarray) -> AveragedCycle:
    n = cycles.shape[0]
    period_ns = int(round(4.0 * math.pi / OMEGA0 * 1e9))
    raw = cycles.mean(axis=0)
    std = cycles.std(axis=0, ddof=1)
    return AveragedCycle(block_index=7, cycles_used=n, crank_angle_deg=np.arange(720.0), omega_rad_s=raw.copy(),
                         omega_raw_rad_s=raw, omega_std_rad_s=std, cycle_omega_rad_s=cycles,
                         mean_speed_rpm=OMEGA0 * 30 / math.pi, t_start_ns=0, t_end_ns=n * period_ns,
                         skipped_cycles=0, flags=("wheel_corrected",),
                         cycle_t_start_ns=np.arange(n, dtype=np.int64) * period_ns,
                         cycle_speed_rpm=np.full(n, OMEGA0 * 30 / math.pi),
                         noise_rad_s=float(np.sqrt(np.mean(std**2) / n)), smoothing_lambda=1e-4,
                         smoothing_rule="risk", wheel_revolutions=100)


def _cycles(cfg, seed: int = 1, noise: float = 0.02) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return _ripple(cfg)[None, :] + noise * rng.standard_normal((N_CYC, 720))


def _rms_about_mean(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - x.mean()) ** 2)))


def test_a_clean_block_is_left_as_it_came(cfg):
    for seed in range(20):
        blk = _block(_cycles(cfg, seed))
        out, info = identification_block(cfg, blk)
        assert info is None and out is blk


def test_a_misfire_is_left_out_and_the_recovery_drift_removed(cfg):
    c = _cycles(cfg, 3)
    tdc = int(round(cfg.engine.firing_tdc_deg[2]))  # cylinder 3's firing TDC
    th = np.arange(720)
    # cycle 4: no combustion in that cylinder (the speed it would have gained over the first
    # 120 deg of its expansion stroke is missing), then a dynamometer recovery: the 1.5 rad/s
    # lost regained linearly over cycles 5..8
    lost = 1.5
    c[4] -= np.where(th >= tdc, lost * np.minimum((th - tdc) / 120.0, 1.0), 0.0)
    for j, frac in zip(range(5, 9), (1.0, 0.75, 0.5, 0.25)):
        c[j] -= lost * (frac - 0.25 * th / 720.0)
    clean = _cycles(cfg, 3)
    out, info = identification_block(cfg, _block(c))
    assert info is not None and info["count"] == 1
    assert info["cylinders"] == {3: 1}
    assert "misfire_excluded" in out.flags and "drift_removed" in out.flags
    # the misfire cycle and the last one (no successor to measure its drift) are gone
    assert out.cycles_used == N_CYC - 2 and out.cycle_omega_rad_s.shape == (N_CYC - 2, 720)
    # the result is the clean mean (of the same cycles) to within the noise, the plain mean
    # of the block is not
    keep = np.ones(N_CYC, bool)
    keep[[4, 9]] = False
    # (the fit takes the mean speed from the trace: compared about the mean)
    ref = clean[keep].mean(axis=0)
    noise = 0.02 / math.sqrt(keep.sum())
    err_out = _rms_about_mean(out.omega_raw_rad_s - ref)
    err_plain = _rms_about_mean(c.mean(axis=0) - clean.mean(axis=0))
    assert err_out < 3 * noise < err_plain
    # its smoothing follows the kept cycles' scatter, not the misfire's
    lam_clean = periodic_smoothing_spline(ref, 1.0, "risk", cycles=clean[keep]).lam
    lam_plain = periodic_smoothing_spline(c.mean(axis=0), 1.0, "risk", cycles=c).lam
    assert abs(math.log(out.smoothing_lambda / lam_clean)) < math.log(1.5)
    assert lam_plain > 3 * lam_clean
    assert "1 misfire(s) in 10 cycles" in info["text"]


def test_a_drift_alone_is_removed_above_the_threshold_only(cfg):
    th = np.arange(720)
    for total, expect in ((2.0 * DRIFT_REL * OMEGA0, True), (0.3 * DRIFT_REL * OMEGA0, False)):
        c = _cycles(cfg, 5)
        per_cycle = total / (N_CYC - 1)
        for j in range(N_CYC):
            c[j] += per_cycle * (j + th / 720.0)
        out, info = identification_block(cfg, _block(c))
        assert (info is not None) is expect
        if expect:
            assert info["count"] == 0 and "drift_removed" in out.flags and "misfire_excluded" not in out.flags
            assert out.cycles_used == N_CYC - 1
            # the mean of the kept cycles is the clean one again (the ramp is gone)
            ref = _cycles(cfg, 5)[:-1].mean(axis=0)
            assert _rms_about_mean(out.omega_raw_rad_s - ref) < 3 * 0.02 / math.sqrt(N_CYC - 1) \
                < _rms_about_mean(c[:-1].mean(axis=0) - ref)
            assert "speed drift" in info["text"]


def test_too_few_cycles_are_not_judged(cfg):
    c = _cycles(cfg, 2)[:5]
    c[2] -= 3.0
    out, info = identification_block(cfg, _block(c))
    assert info is None and out.cycles_used == 5


def test_cycle_times_that_do_not_match_the_cycles_are_a_clear_error(cfg):
    from dataclasses import replace

    blk = _block(_cycles(cfg, 3))
    bad = replace(blk, cycle_t_start_ns=blk.cycle_t_start_ns[:-1])
    with pytest.raises(ValueError, match="cycle start times"):
        identification_block(cfg, bad)


def test_the_node_fits_the_burning_cycles_of_a_misfiring_engine(tmp_path):
    """A misfire every 11 cycles in one cylinder, 3000 rpm WOT, 10-cycle blocks: every fired
    block's fit within 6 % of the truth in m and 2 % in duration (the same bench without
    the misfire: 1-3 % and 1 %); before this rule the blocks with a misfire were smoothed
    flat and kept m 36 % high."""
    from monitor.evaluate.diagnosis import fired_truth, make_recording
    from monitor.node import Node, NodeOptions
    from monitor.sinks.headless import HeadlessLog
    from replay.player import Player

    rec = tmp_path / "misfire.mcap"
    make_recording(rec, "misfire", 11, 3000.0, 1.0)
    truth = fired_truth(rec)[0]
    log = tmp_path / "log"
    node = Node(sink=HeadlessLog(log, print_summary=False),
                options=NodeOptions(overflow="wait", cycles_per_block=10, diagnose_every_blocks=0))
    summary = node.run(Player(rec))
    rows = [json.loads(x) for x in open(log / "blocks.jsonl")]
    fired = [r for r in rows if r["mode"] == "fired" and r["status"] == "ok"]
    assert len(fired) >= 6 * 4
    for r in fired:
        assert abs(r["form_factor"] / truth["form_factor"] - 1) < 0.06, r
        assert abs(r["duration_deg"] / truth["duration_deg"] - 1) < 0.02, r
    assert node.counts["misfire_cycles"] >= 6
    events = [json.loads(x) for x in open(log / "events.jsonl")]
    assert sum(e["kind"] == "misfire" for e in events) == node.counts["misfire_blocks"] >= 6
    assert summary is not None
