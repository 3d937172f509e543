"""Issue 15 (recordings it did not make): short phases, no motored phase, a normal wheel.

Each test reproduces one of the failures listed in the issue on our own bench (the foreign
bench is the judge in ``make foreign-eval``, never a fixture here)."""
from __future__ import annotations

import numpy as np
import pytest

from monitor.analysis import NothingIdentifiable, analyze_recording, learn_wheel_errors, segment_events
from monitor.segment import FIRED_UNLEARNED_ORDERS, MIN_BLOCK_CYCLES
from monitor.bench.output import write_recording
from monitor.bench.runner import VirtualBench, run_session
from monitor.bench.session import standard_session
from monitor.engine.cylinder import CycleInputs, CycleModel
from monitor.signal.chain import SignalChain, SignalOptions
from monitor.signal.sync import WheelLayout
from monitor.worker import inputs_from_op

WHEEL = {"tooth_error_deg": 0.03, "runout": 7e-4}  # a normal production wheel: 0.03 deg rms, 0.04 deg run-out


@pytest.fixture(scope="module")
def short_cranking_events(cfg):
    """Cranking 4 cycles (about 2 s at 250 rpm), then fired; no motored phase; a normal wheel."""
    spec = standard_session(fired=[(3000.0, 1.0e5)], seconds=2.5, cranking_rpm=250.0, cranking_cycles=4)
    return list(run_session(cfg, spec, WHEEL, seed=11))


def _segments(cfg, events):
    return segment_events(cfg, events, SignalOptions(pitch_learning="off"))[0]


def test_a_short_cranking_phase_is_one_short_block_of_its_own(cfg, short_cranking_events):
    # before: blocks ran across the operating-point change, the cranking phase had 0 blocks
    # and its cycles were averaged into a block labelled fired
    segs = _segments(cfg, short_cranking_events)
    crank = [s for s in segs if s.mode == "cranking"]
    assert crank and crank[0].blocks, [(s.mode, len(s.blocks)) for s in segs]
    assert MIN_BLOCK_CYCLES <= crank[0].blocks[0].cycles_used < 20
    assert all(b.mean_speed_rpm < 500 for b in crank[0].blocks)
    fired = [s for s in segs if s.mode == "fired"]
    assert all(b.mean_speed_rpm > 500 for s in fired for b in s.blocks)


def test_compression_ratio_from_four_cranking_cycles(cfg, short_cranking_events, tmp_path):
    path = tmp_path / "short.mcap"
    write_recording(path, short_cranking_events)
    res = analyze_recording(path)
    assert res.cranking is not None, res.segments
    assert res.cranking["cycles"] >= MIN_BLOCK_CYCLES
    # the bench's truth model is ours: the compression ratio must come back closely
    assert res.compression_ratio == pytest.approx(cfg.engine.compression_ratio, rel=5e-3)


def test_chain_flush_closes_a_short_block_and_drops_fewer_than_the_minimum(cfg, short_cranking_events):
    chain = SignalChain(cfg, SignalOptions(pitch_learning="off"))
    from monitor.signal.types import EdgeBatch

    batches = [e for e in short_cranking_events if isinstance(e, EdgeBatch)]
    for b in batches[:40]:
        chain.feed(b)
    n = chain.pending_cycles
    assert 0 < n < 20
    if n >= 2:
        assert chain.flush(min_cycles=n + 1) == []
        assert chain.stats.discarded_cycles == n and chain.pending_cycles == 0
    with pytest.raises(Exception, match="min_cycles"):
        chain.flush(min_cycles=0)


def test_compression_ratio_from_three_cranking_cycles(cfg, tmp_path):
    # issue 15 short data: 1.5 s of cranking at 250 rpm (3 cycles) leaves one complete cycle
    # after sync and cam phase; it was dropped (a block needed 2), the declared CR kept
    from monitor.segment import MIN_CRANKING_BLOCK_CYCLES

    spec = standard_session(fired=[(3000.0, 1.0e5)], seconds=2.0, cranking_rpm=250.0, cranking_cycles=3)
    path = tmp_path / "crank3.mcap"
    true_cr = cfg.engine.compression_ratio * 1.03
    write_recording(path, run_session(cfg, spec, dict(WHEEL, compression_ratio_error=0.03), seed=12))
    res = analyze_recording(path)
    assert res.cranking is not None, res.segments
    assert MIN_CRANKING_BLOCK_CYCLES <= res.cranking["cycles"] < MIN_BLOCK_CYCLES
    assert res.compression_ratio == pytest.approx(true_cr, rel=5e-3)


def test_nothing_identifiable_is_an_error_that_says_why(cfg, tmp_path):
    # before: `monitor identify` printed an empty result and exited 0
    spec = standard_session(fired=[], cranking_rpm=250.0, cranking_cycles=2)
    path = tmp_path / "nothing.mcap"
    write_recording(path, run_session(cfg, spec, {}, seed=1))
    with pytest.raises(NothingIdentifiable, match="nothing identifiable"):
        analyze_recording(path)
    from monitor.cli import main

    assert main(["identify", str(path), "--json"]) == 1


def test_top_level_result_is_the_steady_segment_with_mfb_angles(cfg, short_cranking_events, tmp_path):
    from monitor.results import summary_json

    path = tmp_path / "short.mcap"
    write_recording(path, short_cranking_events)
    d = summary_json(analyze_recording(path))
    fired = d["segments_fired"]
    i = d["steady_segment"]
    assert fired[i]["cycles_identified"] == max(f["cycles_identified"] for f in fired)
    assert d["cylinders"] == fired[i]["speed"]["cylinders"]
    for c in d["cylinders"]:
        assert c["mfb10_deg_atdc"] < c["mfb50_deg_atdc"] < c["mfb90_deg_atdc"]
        assert c["burn_10_90_deg"] == pytest.approx(c["mfb90_deg_atdc"] - c["mfb10_deg_atdc"])
    assert fired[i]["start_of_combustion"]["ignition_delay_deg"] == cfg.model.ignition_delay_deg
    lt = fired[i]["load_torque"]
    # the bench reports its dynamometer's mean torque: the speed fit uses it
    assert lt["model"] == "measured" and lt["measured_nm"] is not None
    assert lt["sigma_nm"] > 0 and lt["model_balancing_nm"] > 0


def test_the_speed_fit_uses_the_measured_load_torque(cfg):
    from monitor.segment import block_average, identification_block
    from monitor.identify.measurement import MeasurementOperator
    from monitor.identify.speed import fit_speed

    # a perfect wheel: the fit is then our bench's truth model and the torque balance holds
    spec = standard_session(fired=[(3000.0, 1.0e5)], seconds=2.5, cranking_rpm=250.0, cranking_cycles=4)
    segs = _segments(cfg, list(run_session(cfg, spec, {}, seed=11)))
    s = max([s for s in segs if s.mode == "fired" and s.blocks], key=lambda s: len(s.blocks))
    blocks = [identification_block(cfg, b)[0] for b in s.blocks]
    om, lam, _ = block_average(blocks)
    kw = dict(measurement=MeasurementOperator(cfg, lam), noise_rad_s=float(np.mean([b.noise_rad_s for b in blocks])))
    free = fit_speed(cfg, om, inputs_from_op(s.op), **kw)
    assert free.load_torque["model"] == "balanced"
    t_meas = s.op.load_torque_nm
    assert t_meas is not None
    # the free fit's balancing torque is the bench's measured torque (same model)
    assert abs(free.load_torque["model_balancing_nm"] - t_meas) < 0.005 * t_meas
    used = fit_speed(cfg, om, inputs_from_op(s.op), load_torque_nm=t_meas, **kw)
    assert used.load_torque["model"] == "measured" and used.fit.residual.size == 721
    # a load torque 10 % off the truth pulls the fit toward it (weighted by the torque's
    # 0.25 % uncertainty against the trace's noise: the trace, which carries IMEP through the
    # ripple amplitude, keeps most of the weight) and its row holds the mismatch
    off = fit_speed(cfg, om, inputs_from_op(s.op), load_torque_nm=1.1 * t_meas, **kw)
    assert off.load_torque["model_balancing_nm"] > used.load_torque["model_balancing_nm"] + 1e-3
    assert np.mean([c["imep_pa"] for c in off.cylinders]) > np.mean([c["imep_pa"] for c in used.cylinders])
    assert off.fit.residual[-1] > 0 and off.residual_rms_rad_s > used.residual_rms_rad_s


def test_wheel_learned_while_firing_without_a_motored_phase(cfg, short_cranking_events):
    # before: "no steady motored phase", the wheel stayed uncorrected (residual 1.8 rad/s
    # on the foreign bench)
    segs = _segments(cfg, short_cranking_events)
    est, info = learn_wheel_errors(cfg, short_cranking_events, segs, cfg.engine.compression_ratio)
    assert info["learned"] and info["phase"] == "fired", info
    assert info["orders_not_learned"] == list(FIRED_UNLEARNED_ORDERS)
    bench = VirtualBench(cfg, standard_session(fired=[(3000.0, 1.0e5)], seconds=2.5, cranking_cycles=4), WHEEL, 11)
    lay = WheelLayout.from_config(cfg)
    true = bench.wheel.relative_tooth_error_deg(lay)
    th = np.radians(lay.tooth_angle_deg)

    def without(x, orders):
        A = np.vstack([np.ones_like(th)] + [f(q * th) for q in orders for f in (np.cos, np.sin)]).T
        return x - A @ np.linalg.lstsq(A, x, rcond=None)[0]

    diff = without(np.asarray(est.tooth_error_deg) - true, FIRED_UNLEARNED_ORDERS)
    rms_true = float(np.sqrt(np.mean(without(true, ()) ** 2)))
    # the learnable part of the wheel comes back to a small fraction of the wheel's own size
    assert float(np.sqrt(np.mean(diff**2))) < 0.15 * rms_true


def test_unlearned_wheel_orders_widen_the_mfb50_uncertainty(cfg, short_cranking_events):
    from monitor.segment import block_average, identification_block
    from monitor.identify.measurement import MeasurementOperator
    from monitor.identify.speed import SpeedFitOptions, fit_speed

    segs = _segments(cfg, short_cranking_events)
    s = max([s for s in segs if s.mode == "fired" and s.blocks], key=lambda s: len(s.blocks))
    om, lam, _ = block_average([identification_block(cfg, b)[0] for b in s.blocks])
    kw = dict(measurement=MeasurementOperator(cfg, lam))
    a = fit_speed(cfg, om, inputs_from_op(s.op), **kw)
    b = fit_speed(cfg, om, inputs_from_op(s.op), options=SpeedFitOptions(unlearned_wheel_orders=(2, 4)), **kw)
    for ca, cb in zip(a.cylinders, b.cylinders):
        assert cb["mfb50_deg_atdc"] == pytest.approx(ca["mfb50_deg_atdc"])  # the same fit
        assert cb["mfb50_deg_atdc_stderr"] > ca["mfb50_deg_atdc_stderr"]
        assert cb["mfb50_deg_atdc_stderr_wheel"] > 0 and cb["wheel_orders_unidentified"] == [2, 4]
        assert "wheel_limited" not in ca


def test_wheel_orders_fitted_with_the_combustion(cfg, short_cranking_events):
    from monitor.segment import block_average, identification_block
    from monitor.identify.measurement import MeasurementOperator
    from monitor.identify.speed import SpeedFitOptions, fit_speed

    segs = _segments(cfg, short_cranking_events)
    s = max([s for s in segs if s.mode == "fired" and s.blocks], key=lambda s: len(s.blocks))
    om, lam, _ = block_average([identification_block(cfg, b)[0] for b in s.blocks])
    # a known order-2 error of 2e-3 relative put on the trace is found by the fit
    phi = np.radians(np.arange(720.0))
    om2 = om * (1 + 2e-3 * np.cos(2 * phi))
    f = fit_speed(cfg, om2, inputs_from_op(s.op), measurement=MeasurementOperator(cfg, lam),
                  options=SpeedFitOptions(wheel_orders=(2,)))
    w = f.wheel[0]
    assert w["order"] == 2
    assert w["cos_rel"] == pytest.approx(2e-3, abs=5 * w["cos_rel_stderr"] + 2e-4)


def test_combustion_efficiency_burns_less_of_the_charge(cfg):
    m = CycleModel(cfg)
    full = m.run(CycleInputs(speed_rpm=3000.0))
    part = m.run(CycleInputs(speed_rpm=3000.0, combustion_efficiency=0.9))
    assert part.imep_gross_pa < 0.95 * full.imep_gross_pa
    assert part.mass_burned_kg.max() == pytest.approx(0.9 * full.mass_burned_kg.max(), rel=0.03)
    assert part.mfb50_deg_atdc == pytest.approx(full.mfb50_deg_atdc, abs=0.5)  # the Wiebe law's shape is kept
    with pytest.raises(ValueError, match="combustion_efficiency"):
        m.run(CycleInputs(speed_rpm=3000.0, combustion_efficiency=1.2))


# ---- issue 19 items 3, 5, 10 on the analysis side: damage and dead sensors are reported

def test_dead_sensor_is_named_and_exits_1(cfg, short_cranking_events, tmp_path, capsys):
    from monitor.cli import main
    from monitor.signal.types import EdgeBatch

    path = tmp_path / "dead.mcap"
    write_recording(path, [e for e in short_cranking_events if not isinstance(e, EdgeBatch)])
    with pytest.raises(NothingIdentifiable, match="dead sensor"):
        analyze_recording(path)
    assert main(["identify", str(path)]) == 1
    assert "dead sensor" in capsys.readouterr().err
    assert main(["diagnose", str(path), "--json"]) == 1


def test_identify_source_pressure_without_pressure_exits_1(short_cranking_events, tmp_path):
    from monitor.cli import main

    path = tmp_path / "short.mcap"
    write_recording(path, short_cranking_events)
    with pytest.raises(NothingIdentifiable, match="no fired phase has cylinder pressure"):
        analyze_recording(path, source="pressure")
    assert main(["identify", str(path), "--source", "pressure"]) == 1


def test_lost_edges_are_reported_in_the_result(cfg, short_cranking_events, tmp_path):
    from dataclasses import replace as dc_replace

    from monitor.results import summary_json
    from monitor.signal.types import EdgeBatch

    # drop 30 edges from one fired batch: the chain resynchronises, the result must say so
    evs, cut = [], False
    for e in short_cranking_events:
        if isinstance(e, EdgeBatch) and not cut and e.log_time_ns > 3.5e9 and len(e) > 40:
            e = dc_replace(e, ticks=e.ticks[30:], counter=(e.counter + 30) % 65536,
                           cam=None if e.cam is None else e.cam[30:])
            cut = True
        evs.append(e)
    assert cut
    path = tmp_path / "lost.mcap"
    write_recording(path, evs)
    d = summary_json(analyze_recording(path))
    assert any("lost edges" in p for p in d["problems"]), d["problems"]


def test_node_learns_the_wheel_while_firing_and_applies_it(cfg, short_cranking_events):
    # before: the node learned only in motored phases; without one every fired block kept the
    # wheel's errors (residual 1.7 rad/s on the foreign bench)
    from monitor.node import Node, NodeHooks, NodeOptions
    from tests.test_node import CaptureSink

    sink = CaptureSink()
    flags = {}
    node = Node(cfg, sink=sink, options=NodeOptions(overflow="wait", diagnose_every_blocks=0, cycles_per_block=10,
                                                    fired_learn_revolutions=60),
                hooks=NodeHooks(on_block=lambda blk, item: flags.__setitem__(int(blk.block_index), item.flags)))
    summary = node.run(short_cranking_events)
    assert summary["wheel"]["applied"] and summary["wheel"]["revolutions"] >= 60
    texts = [t for k, t, _ in sink.events if "while firing" in t]
    assert any("left out" in t for t in texts), texts
    fired = [b for b in sink.blocks if b.mode == "fired" and b.status == "ok"]
    before = [b.residual_rms_rad_s for b in fired if "wheel_uncorrected" in flags[b.block_index]]
    after = [b.residual_rms_rad_s for b in fired if "wheel_corrected" in flags[b.block_index]]
    assert before and after
    assert max(after) < 0.5 * min(before)
    assert summary["compression_ratio"] == pytest.approx(cfg.engine.compression_ratio, rel=5e-3)


@pytest.fixture(scope="module")
def indicated_events(cfg):
    """No motored phase, a normal wheel, the cylinder pressure recorded (every cylinder)."""
    spec = standard_session(fired=[(3000.0, 1.0e5)], seconds=2.5, cranking_rpm=250.0, cranking_cycles=4,
                            pressure=True)
    return list(run_session(cfg, spec, WHEEL, seed=11))


def test_wheel_orders_left_out_while_firing_come_from_the_pressure_channel(cfg, indicated_events, tmp_path):
    # before: orders 2 and 4 stayed uncorrected and MFB50 was wheel-limited
    from monitor.results import summary_json

    path = tmp_path / "indicated.mcap"
    write_recording(path, indicated_events)
    d = summary_json(analyze_recording(path))
    w = d["wheel"]
    assert w["phase"] == "fired" and w["orders_not_learned"] == [] and w["orders_from_pressure"]["cycles"] >= 10
    # the bench is our model: with the whole wheel corrected MFB50 comes back to the bench's truth
    truth = CycleModel(cfg).run(CycleInputs(speed_rpm=3000.0, intake_pressure_pa=1.0e5, ignition_deg_btdc=30.0))
    for c in d["cylinders"]:
        assert "wheel_limited" not in c
        assert abs(c["mfb50_deg_atdc"] - truth.mfb50_deg_atdc) < 1.0, (c["mfb50_deg_atdc"], truth.mfb50_deg_atdc)


def test_bad_values_below_the_cli_are_clear_errors(cfg):
    from monitor.bench.session import SessionError, cycles_for_seconds
    from monitor.engine.cylinder import ModelOptions

    for bad in (float("inf"), float("nan"), 0.0, -1.0):
        with pytest.raises(SessionError, match="speed_rpm"):
            cycles_for_seconds(1.0, bad)
    for bad in (0.0, -0.5, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="step_deg"):
            CycleModel(cfg, ModelOptions(step_deg=bad))


def test_diagnose_refuses_a_plot_path_that_is_a_file_before_the_work(tmp_path, capsys):
    from monitor.cli import main

    f = tmp_path / "plots.png"
    f.write_text("x")
    assert main(["diagnose", str(tmp_path / "missing.mcap"), "--plots", str(f)]) == 2
    assert "--plots" in capsys.readouterr().err


def test_default_bench_recording_is_like_one_from_elsewhere_and_identifies(tmp_path, capsys):
    # before: `monitor bench` (3 cranking cycles, a perfect wheel) wrote a recording on which
    # `monitor identify` printed an empty result and exited 0
    import json

    from monitor.cli import main

    out = tmp_path / "default.mcap"
    assert main(["bench", "--out", str(out), "--seconds", "4"]) == 0
    capsys.readouterr()
    assert main(["identify", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["compression_ratio_from_cranking"] is True
    assert d["wheel"]["learned"] and d["wheel"]["phase"] == "fired"  # no motored phase by default
    assert d["wheel"]["tooth_error_rms_deg"] > 0.02  # the production wheel it was given
    assert len(d["cylinders"]) == 4
    # and its diagnosis: a production wheel and the usual imperfections are no finding
    # (before: tooth_pitch; then, with the wheel's orders 2 and 4 left uncorrected, torsion
    # at a score of 1e5, until those orders were left free in every diagnosis fit)
    assert main(["diagnose", str(out), "--json"]) == 0
    dg = json.loads(capsys.readouterr().out)
    assert dg["verdict"] == "none", [(f["cause"], round(f["score"], 2)) for f in dg["findings"][:4]]
    # and the perfect wheel on request
    out2 = tmp_path / "perfect.mcap"
    assert main(["bench", "--out", str(out2), "--seconds", "2", "--perfect-wheel"]) == 0
    capsys.readouterr()
    assert main(["identify", str(out2), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["wheel"]["tooth_error_rms_deg"] < 0.01


def test_combustion_efficiency_is_an_engine_file_key(cfg, tmp_path):
    from monitor.engine.config import EngineConfigError

    assert cfg.model.combustion_efficiency == 1.0  # the bench's truth: complete combustion
    c95 = cfg.replace(model={"combustion_efficiency": 0.95})
    full = CycleModel(cfg).run(CycleInputs(speed_rpm=3000.0))
    part = CycleModel(c95).run(CycleInputs(speed_rpm=3000.0))
    assert part.imep_gross_pa < 0.97 * full.imep_gross_pa
    # an explicit input wins over the engine file
    same = CycleModel(c95).run(CycleInputs(speed_rpm=3000.0, combustion_efficiency=1.0))
    assert same.imep_gross_pa == pytest.approx(full.imep_gross_pa, rel=1e-9)
    for bad in (0.3, 1.2):
        with pytest.raises(EngineConfigError, match="combustion_efficiency"):
            cfg.replace(model={"combustion_efficiency": bad})


def test_closed_heat_transfer_correlation_is_an_engine_file_choice(cfg):
    from monitor.engine.config import EngineConfigError

    assert cfg.model.closed_heat_transfer == "chang"  # the seed paper's eq. 14
    ch = CycleModel(cfg).run(CycleInputs(speed_rpm=3000.0))
    wo = CycleModel(cfg.replace(model={"closed_heat_transfer": "woschni"})).run(CycleInputs(speed_rpm=3000.0))
    q = lambda r: float(np.sum(r.heat_loss_rate_j_deg))  # noqa: E731
    # Woschni's full combustion term (Chang keeps a sixth of it) loses more heat while burning
    assert q(wo) > 1.05 * q(ch) and wo.imep_gross_pa < ch.imep_gross_pa
    with pytest.raises(EngineConfigError, match="closed_heat_transfer"):
        cfg.replace(model={"closed_heat_transfer": "annand"})


def test_batch_takes_cycles_per_block_and_reports_why_nothing_was_fitted(cfg, tmp_path):
    import monitor.batch as B

    with pytest.raises(B.BatchInputError, match="cycles_per_block"):
        B.BatchOptions(cycles_per_block=0)
    assert B.BatchOptions(cycles_per_block=10).fingerprint()["cycles_per_block"] == 10
    path = tmp_path / "nothing.mcap"
    write_recording(path, run_session(cfg, standard_session(fired=[], cranking_rpm=250.0, cranking_cycles=2), {}, seed=1))
    out = B.identify_task(str(path), 10)
    assert out["status"] == "no_fit" and "nothing identifiable" in out["error"]["message"]


def test_node_reports_a_counter_jump_as_an_event_when_it_happens(cfg, short_cranking_events):
    # issue 19 item 9: a 30000-edge counter jump appeared only as a counter
    from dataclasses import replace as dc_replace

    from monitor.node import Node, NodeOptions
    from monitor.signal.types import EdgeBatch
    from tests.test_node import CaptureSink

    evs, t_jump = [], None
    n_batches = 0
    for e in short_cranking_events:
        if isinstance(e, EdgeBatch):
            n_batches += 1
            if n_batches >= 60:  # every later batch's counter shifted: one jump, then contiguous
                if t_jump is None:
                    t_jump = e.log_time_ns
                e = dc_replace(e, counter=(e.counter + 30000) % 65536)
        evs.append(e)
    sink = CaptureSink()
    node = Node(cfg, sink=sink, options=NodeOptions(overflow="wait", diagnose_every_blocks=0, learn_wheel=False))
    node.run(evs)
    warn = [(t, txt) for k, txt, t in sink.events if k == "warning" and "signal chain:" in txt]
    assert warn, [e[:2] for e in sink.events]
    assert any(t == t_jump for t, _ in warn), (t_jump, warn[:3])
    clean = CaptureSink()
    Node(cfg, sink=clean, options=NodeOptions(overflow="wait", diagnose_every_blocks=0, learn_wheel=False)).run(
        short_cranking_events)
    assert not [txt for k, txt, _ in clean.events if "signal chain:" in txt]


def test_node_identifies_the_compression_ratio_from_three_cranking_cycles(cfg):
    # the node closes a cranking phase from one complete cycle, as identify does (it needed 2)
    from monitor.node import Node, NodeHooks, NodeOptions
    from tests.test_node import CaptureSink

    spec = standard_session(fired=[(3000.0, 1.0e5)], seconds=2.0, cranking_rpm=250.0, cranking_cycles=3)
    events = list(run_session(cfg, spec, dict(WHEEL, compression_ratio_error=0.03), seed=12))
    results = []
    node = Node(cfg, sink=CaptureSink(), options=NodeOptions(overflow="wait", diagnose_every_blocks=0,
                                                            learn_wheel=False),
                hooks=NodeHooks(on_result=results.append))
    node.run(events)
    crank = [r for r in results if r.mode == "cranking" and r.status == "ok"]
    assert crank, sorted((r.mode, r.status) for r in results)
    assert crank[0].compression_ratio == pytest.approx(cfg.engine.compression_ratio * 1.03, rel=5e-3)
