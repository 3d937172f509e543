"""The monitor node (issue 6): replayed and live sessions through the signal chain, the
identification worker and the sinks.

Accuracy tolerances follow from the block noise, not from the observed errors: for every
averaged block the test projects each cycle's deviation from the block mean through the
chain's smoothing filter and the pseudo-inverse of the model Jacobian (finite differences at
the truth, through the measurement operator), which gives the parameter scatter sigma that
the cycle-to-cycle noise of that block implies (sigma = std over cycles / sqrt(n)). A
parameter passes within 4 sigma (36 comparisons per block set at 4 sigma: a false alarm
about once in 400 runs). With 20 cycles and 20 ns edge jitter sigma is about 1 % for m
and CF_alpha_w and 0.3 % for the duration, so the test is not vacuous (asserted).
"""
from __future__ import annotations

import itertools
import math
import threading
import time

import numpy as np
import pytest

from monitor.engine.cylinder import CycleInputs
from monitor.node import BenchClock, BlockQueue, Node, NodeError, NodeHooks, NodeOptions, RawSpeedTrace
from monitor.results import BlockResult
from monitor.signal.smoothing import penalty_eigenvalues
from monitor.sinks.base import Sink
from monitor.worker import (IdentifyOptions, Identifier, SessionMemory, WorkerError, WorkerKilled, WorkItem,
                            base_result)
from test_node_session import Phase, make_session, write_session

OMEGA_CACHE: dict = {}


class CaptureSink(Sink):
    """Keeps everything (tests only)."""

    def __init__(self):
        super().__init__()
        self.blocks, self.events, self.traces, self.summary = [], [], [], None

    def _do_open(self):
        pass

    def _do_log_block(self, block):
        self.blocks.append(block)

    def _do_log_event(self, kind, text, t_ns):
        self.events.append((kind, text, t_ns))

    def _do_log_speed_trace(self, t_ns, omega_rad_s):
        self.traces.append((t_ns.copy(), omega_rad_s.copy()))

    def _do_close(self, summary):
        self.summary = summary


def _smooth(dev: np.ndarray, lam: float) -> np.ndarray:
    filt = 1.0 / (1.0 + lam * penalty_eigenvalues(720, 1.0))
    return np.fft.irfft(np.fft.rfft(dev, axis=-1) * filt, 720, axis=-1)


def _sigma_from_block(blk, jac: np.ndarray) -> np.ndarray:
    """Parameter scatter implied by the block's cycle-to-cycle noise (see the module docstring)."""
    c = np.asarray(blk.cycle_omega_rad_s)
    dev = _smooth(c - c.mean(axis=0), blk.smoothing_lambda)
    pinv = np.linalg.pinv(jac)
    dx = dev @ pinv.T
    return dx.std(axis=0, ddof=1) / math.sqrt(c.shape[0])


# ------------------------------------------------------------------------------- the session

@pytest.fixture(scope="module")
def session(engine, tmp_path_factory):
    """Cranking at 250 rpm (CR 9.0 while 9.2 is declared), then fired at 3000 rpm, 3 blocks."""
    s = make_session(engine, [Phase("cranking", 22, 251.3), Phase("fired", 62, 3001.7)], compression_ratio_true=9.0,
                     seed=11, omega_cache=OMEGA_CACHE)
    return write_session(tmp_path_factory.mktemp("node") / "session.mcap", s)


@pytest.fixture(scope="module")
def replayed(session, tmp_path_factory):
    from monitor.sinks.headless import HeadlessLog
    from replay.player import Player

    log = tmp_path_factory.mktemp("log") / "run"
    blocks, items, results = [], [], []
    hooks = NodeHooks(on_block=lambda b, it: blocks.append(b), before_identify=items.append, on_result=results.append)
    node = Node(sink=HeadlessLog(log, print_summary=False, speed_trace=True),
                options=NodeOptions(overflow="wait", speed_trace=True), hooks=hooks)
    summary = node.run(Player(session.path))
    return {"node": node, "summary": summary, "blocks": blocks, "items": items, "results": results, "log": log}


@pytest.fixture(scope="module")
def fired_jacobian(engine, session):
    """d meas(omega)/dx at the truth (the engine with the true CR), 12 columns."""
    from monitor.identify.measurement import MeasurementOperator
    from monitor.model import EngineModel

    ph = session.phases[1]
    cfg = engine.replace(engine={"compression_ratio": session.compression_ratio_true})
    sm = EngineModel(cfg, CycleInputs(speed_rpm=ph.speed_rpm, ignition_deg_btdc=35.0))
    meas = MeasurementOperator(cfg, 150.0)
    x = np.array(ph.truth, dtype=float)
    om0 = meas(sm.omega([tuple(r) for r in x]))
    J = np.empty((720, x.size))
    for j in range(x.size):
        k, q = divmod(j, 3)
        xp = x.copy()
        h = 1e-3 * xp[k, q]
        xp[k, q] += h
        J[:, j] = (meas(sm.omega([tuple(r) for r in xp])) - om0) / h
    return J


def _by_index(results):
    return {r.block_index: r for r in results}


def test_replay_accounts_for_every_block_and_logs_it(replayed, session):
    from monitor.sinks.headless import SPEED_DTYPE, SPEED_FILE, read_rows

    s, node = replayed["summary"], replayed["node"]
    blocks = replayed["blocks"]
    assert s["blocks"] == len(blocks) >= 4
    assert s["blocks_accounted"] == s["blocks"] and s["blocks_unaccounted"] == 0 and s["duplicate_results"] == 0
    assert sorted(node.results_by_index) == [b.block_index for b in blocks]
    assert s["results"]["failed"] == 0 and s["worker_deaths"] == 0
    modes = [r.mode for r in sorted(replayed["results"], key=lambda r: r.block_index) if r.status == "ok"]
    assert modes[0] == "cranking" and set(modes[1:]) == {"fired"}
    # headless log: one row per cylinder of every fired block, the cranking block as one row
    rows = read_rows(replayed["log"])
    assert {r["block_index"] for r in rows} == {b.block_index for b in blocks}
    fired_rows = [r for r in rows if r["mode"] == "fired" and r["status"] == "ok"]
    assert len(fired_rows) == 4 * (len(modes) - 1)
    # bench time: blocks lie inside the session and in order
    ok = sorted((r for r in replayed["results"] if r.status == "ok"), key=lambda r: r.block_index)
    assert all(0 <= r.t_start_ns < r.t_end_ns <= session.duration_s * 1e9 + 1e6 for r in ok)
    assert all(a.t_end_ns <= b.t_start_ns + 1e6 for a, b in zip(ok, ok[1:]))
    fired0 = next(r for r in ok if r.mode == "fired")
    assert fired0.t_start_ns >= session.phases[1].t_start_s * 1e9 - 1e6
    # raw per-tooth speed written in batches, all samples present
    n = (replayed["log"] / SPEED_FILE).stat().st_size // SPEED_DTYPE.itemsize
    assert n == s["speed_trace_samples"] > 0.95 * sum(p.edges for p in session.phases)


def test_replay_recovers_compression_ratio_within_block_noise(replayed, session, engine):
    """Cranking block -> compression ratio (9.0 true, 9.2 declared) within 4 sigma of its noise."""
    from monitor.identify.cranking import CrankingModel
    from monitor.identify.measurement import MeasurementOperator

    res = _by_index(replayed["results"])
    blk = next(b for b in replayed["blocks"] if res[b.block_index].mode == "cranking")
    r = res[blk.block_index]
    cr_true = session.compression_ratio_true
    cm = CrankingModel(engine, CycleInputs(speed_rpm=blk.mean_speed_rpm, fired=False))
    meas = MeasurementOperator(engine, blk.smoothing_lambda)
    h = 1e-3
    jac = ((meas(cm.omega([cr_true + h] * 4)) - meas(cm.omega([cr_true] * 4))) / h)[:, None]
    sigma = float(_sigma_from_block(blk, jac)[0])
    assert 0 < sigma < 0.01 * cr_true
    assert abs(r.compression_ratio - cr_true) < 4 * sigma, (r.compression_ratio, sigma)
    assert abs(engine.engine.compression_ratio - cr_true) > 10 * sigma  # the declared value is clearly wrong
    assert replayed["summary"]["compression_ratio"] == pytest.approx(r.compression_ratio)
    fired = [x for x in replayed["results"] if x.mode == "fired"]
    assert all(x.compression_ratio == pytest.approx(r.compression_ratio) for x in fired)


def test_replay_recovers_fired_parameters_within_block_noise(replayed, session, fired_jacobian):
    """Every fired block (one full fit from the correlations, then Jacobian-reuse steps):
    each cylinder's m, duration and CF within 4 sigma of the truth, sigma from that
    block's own noise; the mean over the blocks within 4 sigma / sqrt(blocks)."""
    truth = np.array(session.phases[1].truth).ravel()
    res = _by_index(replayed["results"])
    errs, sigmas = [], []
    for blk in replayed["blocks"]:
        r = res[blk.block_index]
        if r.mode != "fired":
            continue
        assert r.status == "ok"
        x = np.array([[c.form_factor, c.duration_deg, c.cf_heat] for c in r.cylinders]).ravel()
        sig = _sigma_from_block(blk, fired_jacobian)
        rel = sig / truth
        assert np.all(rel[0::3] < 0.03) and np.all(rel[1::3] < 0.01) and np.all(rel[2::3] < 0.03), rel
        assert np.all(np.abs(x - truth) < 4 * sig), ((x - truth) / sig).reshape(4, 3)
        errs.append(x - truth)
        sigmas.append(sig)
    assert len(errs) >= 2
    s = replayed["summary"]
    assert s["full_fits"] == 1 and s["reuse_steps"] == len(errs) - 1
    mean_err = np.mean(errs, axis=0)
    mean_sig = np.sqrt(np.mean(np.square(sigmas), axis=0) / len(errs))
    assert np.all(np.abs(mean_err) < 4 * mean_sig)


def test_reuse_steps_agree_with_a_full_fit(replayed, fired_jacobian):
    """The second fired block by Jacobian reuse against a full warm-started
    Levenberg-Marquardt fit of the same block; sigma = the scatter the block noise causes
    (the LM standard errors assume white residuals and are smaller).

    * one Gauss-Newton step from the first block's solution (``refine_steps=0``): every
      parameter within 0.5 sigma (so the rms error grows by at most 12 %);
    * plus one step with the exact residual (``refine_steps=1``): within 0.1 sigma, the
      predicted residual equals the exact one (model re-run at that point) within 0.1 %,
      and the exact objective exceeds the full fit's minimum by less than 1 % of the excess
      the block noise itself causes in an estimate (noise projected on the 12 parameter
      directions, / n cycles).
    """
    from dataclasses import replace

    from monitor.identify.measurement import MeasurementOperator
    from monitor.model import EngineModel
    from monitor.model import cycle_mean_speed_rpm
    from monitor.worker import inputs_for

    items = [it for it in replayed["items"] if it.mode == "fired"]
    first, second = items[0], items[1]
    cr = replayed["summary"]["compression_ratio"]
    cfg_id = first.cfg.replace(engine={"compression_ratio": cr})

    def memory():
        mem = SessionMemory()
        mem.add_cranking(first.op_id - 1, cr, 1)
        return mem

    def params(r):
        return np.array([[c.form_factor, c.duration_deg, c.cf_heat] for c in r.cylinders]).ravel()

    # the replay's identifier still holds its reference point (the full fit of the first
    # fired block); step from it with both variants
    ident = replayed["node"].worker.identifier
    res = _by_index(replayed["results"])
    r1 = res[first.block_index]
    assert ident._ref is not None and ident._ref.block_index == first.block_index
    ident.options = replace(ident.options, refine_steps=0)
    plain = ident.identify(second)
    ident.options = replace(ident.options, refine_steps=1)
    refined = ident.identify(second)
    assert ident._ref.block_index == first.block_index, "no full fit in between"
    assert plain.iterations == refined.iterations == 0 and plain.model_evaluations == 0
    assert refined.model_evaluations == 4
    ident.options = IdentifyOptions()
    assert params(res[second.block_index]) == pytest.approx(params(ident.identify(second)), rel=1e-12)
    # the full fit of the second block, warm-started like the reuse steps
    mem = memory()
    mem.last_op_id, mem.last_cfg, mem.last_speed_rpm = first.op_id, cfg_id, first.mean_speed_rpm
    mem.last_start = [{"form_factor": c.form_factor, "duration_deg": c.duration_deg, "cf_heat": c.cf_heat}
                      for c in r1.cylinders]
    full = Identifier(IdentifyOptions(strategy="full"), mem).identify(second)
    assert full.warm_start and full.iterations >= 1

    blk = next(b for b in replayed["blocks"] if b.block_index == second.block_index)
    sigma = _sigma_from_block(blk, fired_jacobian)
    xb = params(full)
    assert np.all(np.abs(params(plain) - xb) < 0.5 * sigma), ((params(plain) - xb) / sigma).reshape(4, 3)
    xr = params(refined)
    assert np.all(np.abs(xr - xb) < 0.1 * sigma), ((xr - xb) / sigma).reshape(4, 3)
    for a, b in zip(refined.cylinders, full.cylinders):
        assert abs(a.imep_pa - b.imep_pa) < 1e-4 * abs(b.imep_pa)
        assert abs(a.mfb50_deg_atdc - b.mfb50_deg_atdc) < 0.01
    sm = EngineModel(cfg_id, replace(inputs_for(second.op, True), speed_rpm=cycle_mean_speed_rpm(second.omega_rad_s)))
    meas = MeasurementOperator(cfg_id, second.smoothing_lambda)
    exact = np.sqrt(np.mean((second.omega_rad_s - meas(sm.omega([tuple(xr[3 * k:3 * k + 3]) for k in range(4)]))) ** 2))
    assert refined.residual_rms_rad_s == pytest.approx(exact, rel=1e-3)
    c = np.asarray(blk.cycle_omega_rad_s)
    e = _smooth(c - c.mean(axis=0), blk.smoothing_lambda) @ (fired_jacobian @ np.linalg.pinv(fired_jacobian)).T
    noise_excess = float(np.mean(e ** 2)) / c.shape[0]
    assert exact ** 2 - full.residual_rms_rad_s ** 2 < 0.01 * noise_excess


# ------------------------------------------------------------------------------- live

_chan = itertools.count()


def test_live_virtual_bus_gives_the_same_answers_as_the_replay(session, replayed, engine):
    """The same session sent as CrankEdge frames over python-can's virtual bus: the CAN
    source batches the edges differently and there is no operating point (the mode comes
    from the speed), but the chain's blocks are the same, so every fit is the same."""
    import can

    from monitor.acquisition.can_source import CanEdgeSource, start_sender_thread
    from monitor.commands.live import run_session

    ch = f"h9-node-{next(_chan)}"
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    results, blocks = [], []
    node = Node(engine, options=NodeOptions(queue_blocks=8),
                hooks=NodeHooks(on_result=results.append, on_block=lambda b, it: blocks.append(b)))
    try:
        with CanEdgeSource("virtual", ch, batch_edges=58) as src:
            node.open()
            th = start_sender_thread(tx, session.batches)
            interrupted = run_session(src, node, idle_timeout_s=1.0)
            th.join(10)
    finally:
        tx.shutdown()
    summary = node.close()
    assert not interrupted
    assert summary["merge_operations"] == 0 and summary["results"]["skipped"] == 0
    rb = replayed["blocks"]
    assert [b.block_index for b in blocks] == [b.block_index for b in rb]
    for a, b in zip(blocks, rb):
        assert np.array_equal(a.omega_rad_s, b.omega_rad_s), "the chain's blocks are identical"
    live, rep = _by_index(results), _by_index(replayed["results"])
    assert live.keys() == rep.keys()
    for k in rep:
        a, b = live[k], rep[k]
        assert (a.status, a.mode) == (b.status, b.mode)
        assert a.compression_ratio == pytest.approx(b.compression_ratio, rel=1e-12)
        for ca, cb in zip(a.cylinders, b.cylinders):
            for p in ("form_factor", "duration_deg", "cf_heat", "imep_pa"):
                assert getattr(ca, p) == pytest.approx(getattr(cb, p), rel=1e-9)


# ------------------------------------------------------------------------------- failures

def test_worker_killed_mid_fit_and_failing_fit_are_survived(engine, tmp_path):
    """Cranking blocks; a hook kills the worker thread in the middle of block 0's fit (at its
    3rd model evaluation) and raises an exception inside block 1's fit. Both blocks come out
    failed with their cause (result and worker_failure event), the supervisor starts a new
    worker thread, the fit failure restarts the identifier, acquisition goes on and the
    later blocks are identified."""
    from replay.player import Player

    s = write_session(tmp_path / "crank.mcap", make_session(engine, [Phase("cranking", 4 * 20 + 2, 250.0)],
                                                             seed=5, omega_cache=OMEGA_CACHE))
    current = {"item": None, "evals": 0}

    def before(item):
        current["item"], current["evals"] = item.block_index, 0

    def on_eval():
        current["evals"] += 1
        if current["item"] == 0 and current["evals"] == 3:
            raise WorkerKilled("killed by the test")
        if current["item"] == 1 and current["evals"] == 2:
            raise RuntimeError("injected fit failure")

    sink = CaptureSink()
    node = Node(sink=sink, options=NodeOptions(overflow="merge"),
                hooks=NodeHooks(before_identify=before, on_model_eval=on_eval))
    summary = node.run(Player(s.path))
    res = _by_index(sink.blocks)
    assert res[0].status == "failed" and "WorkerKilled" in res[0].error and "worker died" in res[0].error
    assert res[1].status == "failed" and "RuntimeError: injected fit failure" in res[1].error
    assert "(at test_node.py:" in res[1].error  # where it was raised
    later = [res[k] for k in sorted(res) if k >= 2]
    assert later and all(r.status == "ok" and abs(r.compression_ratio - 9.2) < 0.05 for r in later)
    assert summary["worker_deaths"] == 1 and summary["worker_restarts"] == 1 and summary["worker_failures"] == 2
    assert summary["blocks_accounted"] == summary["blocks"] == len(res)
    fails = [e for e in sink.events if e[0] == "worker_failure"]
    assert len(fails) == 2 and "WorkerKilled" in fails[0][1] and "injected fit failure" in fails[1][1]
    assert sink.summary["results"]["failed"] == 2


class SlowIdentifier:
    """Stand-in identifier: no fit, just time (for the queue tests)."""

    def __init__(self, options=None, memory=None, on_model_eval=None, delay_s=0.03):
        self.delay_s = delay_s
        self.full_fits = self.reuse_steps = self.cranking_fits = 0

    def identify(self, item):
        time.sleep(self.delay_s)
        self.full_fits += 1
        return base_result(item)


def _flat_session(engine, phases, seed=0):
    """Cheap sessions: constant model speed per phase (no cycle model runs)."""
    cache = {}
    for ph in phases:
        ph.truth = ph.truth or [(3.0, 60.0, 1.0)] * 4
        w = ph.speed_rpm * math.pi / 30 * (1 + 0.002 * np.cos(np.radians(2 * np.arange(720.0))))
        cache[(ph.mode, ph.speed_rpm, tuple(ph.truth), engine.engine.compression_ratio)] = w
    return make_session(engine, phases, omega_cache=cache, seed=seed, jitter_s=5e-9)


def test_slow_worker_merges_blocks_and_memory_stays_bounded(engine):
    """A worker slower than the blocks arrive: acquisition never waits, the queue never holds
    more than its capacity, late blocks are merged (cycle-weighted) into the newest queued
    item, and every chain block is accounted for exactly once."""
    s = _flat_session(engine, [Phase("fired", 120, 3000.0)])
    blocks, items, sizes = {}, [], []
    node = Node(engine, options=NodeOptions(cycles_per_block=2, queue_blocks=2, overflow="merge"),
                identifier_factory=SlowIdentifier,
                hooks=NodeHooks(on_block=lambda b, it: (blocks.__setitem__(b.block_index, b),
                                                        sizes.append(len(node.queue))),
                                before_identify=items.append))
    for ev in s.events[:20]:  # compiles the chain if no earlier test did
        node.process(ev)
    t0 = time.perf_counter()
    for ev in s.events[20:]:
        node.process(ev)
    acq_s = time.perf_counter() - t0
    summary = node.close()
    n = summary["blocks"]
    assert n == len(blocks) >= 50
    assert acq_s < 0.5 * n * 0.03, "acquisition did not wait for the worker"
    assert max(sizes) <= 2 and summary["queue_peak"] <= 2 and summary["queue_waits"] == 0
    assert summary["merge_operations"] > 0 and summary["results"]["merged"] == summary["merge_operations"]
    assert summary["blocks_accounted"] == n and summary["duplicate_results"] == 0
    assert sorted(node.results_by_index) == sorted(blocks)
    merged = [it for it in items if len(it.block_indices) > 1]
    assert merged
    for it in merged:
        bs = [blocks[i] for i in it.block_indices]
        w = np.array([b.cycles_used for b in bs], float)
        assert it.cycles_used == w.sum()
        assert np.allclose(it.omega_rad_s, np.average([b.omega_rad_s for b in bs], axis=0, weights=w), rtol=1e-13)
        cyc = np.vstack([b.cycle_omega_rad_s for b in bs])
        assert np.allclose(it.omega_raw_rad_s, cyc.mean(axis=0), rtol=1e-13)
        assert np.allclose(it.omega_std_rad_s, cyc.std(axis=0, ddof=1), rtol=1e-9)
        assert it.mean_speed_rpm == pytest.approx(cyc.shape[0] / sum(b.cycles_used / b.mean_speed_rpm for b in bs))


def test_overflow_skips_when_nothing_can_be_merged(engine):
    """Operating point changes after every block: queued items never share an operating
    point, so a full queue drops its oldest item; drops are counted and reported skipped."""
    from monitor.signal.types import OperatingPoint

    s = _flat_session(engine, [Phase("fired", 40, 3000.0)])
    sink = CaptureSink()
    state = {"n": 0}
    node = Node(engine, sink=sink, identifier_factory=lambda *a: SlowIdentifier(delay_s=0.05),
                options=NodeOptions(cycles_per_block=2, queue_blocks=2),
                hooks=NodeHooks(on_block=lambda b, it: state.__setitem__("n", state["n"] + 1)))
    for ev in s.events:
        node.process(ev)
        if state["n"] and isinstance(ev, type(s.batches[0])):
            state["n"] = 0
            node.process(OperatingPoint(mode="fired", speed_rpm=3000.0 + node.op_id, log_time_ns=ev.log_time_ns))
    summary = node.close()
    assert summary["skipped_overflow"] > 0 and summary["merge_operations"] == 0
    assert summary["blocks_accounted"] == summary["blocks"]
    skipped = [b for b in sink.blocks if b.status == "skipped"]
    assert len(skipped) == summary["skipped_overflow"]
    assert all("fell behind" in b.warnings[0] for b in skipped)


def test_operating_point_change_mid_block_closes_the_block(engine):
    """A block never straddles an operating-point change: the block in progress is closed
    with its cycles of the old point (before: it averaged cycles of both points and was
    skipped as a transition)."""
    from monitor.signal.types import OperatingPoint

    s = _flat_session(engine, [Phase("fired", 35, 3000.0), Phase("fired", 35, 3300.0)])
    sink = CaptureSink()
    node = Node(engine, sink=sink, identifier_factory=lambda *a: SlowIdentifier(delay_s=0.0),
                options=NodeOptions(cycles_per_block=10, overflow="wait"))
    summary = node.run(s.events)
    assert "skipped_transition" not in summary
    ok = [b for b in sink.blocks if b.status == "ok"]
    short = [b for b in ok if b.cycles_used < 10]
    assert short and all(abs(b.mean_speed_rpm - 3000) < 1 for b in short[:1])  # the rest of the 3000 rpm phase
    # no ok block mixes the two points: each is at one of them, or was skipped as a ramp
    assert all(abs(b.mean_speed_rpm - 3000) < 1 or abs(b.mean_speed_rpm - 3300) < 1 for b in ok)
    ops = [e for e in sink.events if e[0] == "operating_point"]
    assert len(ops) == 2 and "3300" in ops[1][1]
    assert isinstance(s.events[0], OperatingPoint)
    assert summary["blocks_accounted"] == summary["blocks"]
    # without the second operating point the block spanning the ramp is caught as not steady
    sink2 = CaptureSink()
    node2 = Node(engine, sink=sink2, identifier_factory=lambda *a: SlowIdentifier(delay_s=0.0),
                 options=NodeOptions(cycles_per_block=10, overflow="wait"))
    summary2 = node2.run([e for e in s.events if not isinstance(e, OperatingPoint)])
    sk2 = [b for b in sink2.blocks if b.status == "skipped"]
    assert summary2["skipped_unsteady"] == 1 and len(sk2) == 1 and "not steady" in sk2[0].warnings[0]


def test_block_queue_rules():
    def item(i, op=1, n=20, rpm=3000.0):
        w = np.full(720, rpm * math.pi / 30)
        return WorkItem(block_indices=[i], op_id=op, op=None, mode="fired", cfg=CFG, cycles_used=n, omega_rad_s=w,
                        omega_raw_rad_s=w, omega_std_rad_s=np.zeros(720), noise_rad_s=0.0, smoothing_lambda=1.0,
                        mean_speed_rpm=rpm, t_start_ns=i, t_end_ns=i + 1)

    from monitor.engine.config import default_engine

    CFG = default_engine()
    q = BlockQueue(2)
    assert q.put(item(0, op=1)) == [] and q.put(item(1, op=2)) == []
    assert q.put(item(2, op=2)) == [] and len(q) == 2 and q.merges == 1  # into the tail (same op)
    # [0 (op 1), 1+2 (op 2)] is full and 3 (op 3) merges with nothing: the oldest (0) is skipped
    sk = q.put(item(3, op=3))
    assert [x.block_indices for x in sk] == [[0]] and q.skipped == 1 and len(q) == 2
    assert [x.block_indices for x in (q.get(), q.get())] == [[1, 2], [3]]
    # oldest adjacent mergeable pair is merged to make room
    q = BlockQueue(3)
    q.put(item(0, op=1))
    q.put(item(1, op=1))
    q.put(item(2, op=2))
    assert q.put(item(3, op=3)) == [] and len(q) == 3
    first = q.get()
    assert first.block_indices == [0, 1] and first.cycles_used == 40
    # a speed jump is not merged
    q = BlockQueue(1)
    q.put(item(0, rpm=3000.0))
    assert [x.block_index for x in q.put(item(1, rpm=3300.0))] == [0]
    # wait policy: put blocks until the worker takes one
    q = BlockQueue(1, policy="wait")
    q.put(item(0))
    threading.Timer(0.2, q.get).start()
    t0 = time.perf_counter()
    q.put(item(1))
    assert time.perf_counter() - t0 > 0.15 and q.waits > 0
    q.close()
    assert q.get().block_index == 1 and q.get() is None
    with pytest.raises(NodeError, match="closed"):
        q.put(item(2))


def test_fired_warm_start_and_reseeding_rules(engine):
    """Which blocks are warm-started (previous result) and which re-seeded from the
    correlations: same operating point -> warm; new op_id, a mean-speed jump > 3 % or a new
    compression ratio -> re-seeded (the full fit is replaced by a recorder here)."""
    calls = []

    def fake_full(item, cfg_id, inputs, speed, start):
        calls.append((item.block_index, start is not None, cfg_id.engine.compression_ratio))
        from monitor.results import CylinderResult

        cyl = [CylinderResult(k + 1, 3.0, 80.0, 1.0, 1e6, 20.0) for k in range(4)]
        return base_result(item, cylinders=cyl, warm_start=start is not None)

    ident = Identifier(IdentifyOptions(strategy="full"))
    ident._full_fit = fake_full

    def it(i, op, rpm, mode="fired"):
        w = np.full(720, rpm * math.pi / 30)
        return WorkItem([i], op, None, mode, engine, 20, w, w, np.zeros(720), 0.0, 1.0, rpm, 0, 1)

    ident.identify(it(0, 1, 3000))
    r1 = ident.identify(it(1, 1, 3010))
    ident.identify(it(2, 2, 3010))
    r3 = ident.identify(it(3, 2, 3200))
    ident.memory.add_cranking(5, 9.0, 20)
    ident.identify(it(4, 2, 3200))
    ident.identify(it(5, 2, 3200))
    assert calls == [(0, False, 9.2), (1, True, 9.2), (2, False, 9.2), (3, False, 9.2), (4, False, 9.0),
                     (5, True, 9.0)]
    assert not r1.warnings and "jumped" in r3.warnings[0]
    motored = ident.identify(it(6, 3, 1500, mode="motored"))
    assert motored.status == "ok" and not motored.cylinders and motored.compression_ratio == 9.0


def test_wheel_is_learned_online_in_the_motored_phase(engine):
    """Tooth-pitch errors (0.02 deg rms) and run-out (2e-4): the node starts learning after
    the first steady motored block (model ripple removed), freezes the estimate when the
    fired phase starts and every fired block is corrected. The learned tooth positions
    match the true ones within 10 % of their rms; without learning the fired blocks carry
    the wheel error."""
    from monitor.bench.edges import WheelErrors
    from monitor.signal.sync import WheelLayout

    lay = WheelLayout.from_config(engine)
    rng = np.random.default_rng(7)
    wheel = WheelErrors(rng.normal(0.0, 0.02, lay.n_teeth), runout_rel=2e-4, runout_phase_deg=40.0)
    fired_w = 3001.7 * math.pi / 30 * np.ones(720)
    cache = {("fired", 3001.7, ((3.0, 80.0, 1.0),) * 4, engine.engine.compression_ratio): fired_w}
    phases = [Phase("motored", 62, 1501.3), Phase("fired", 42, 3001.7, truth=[(3.0, 80.0, 1.0)] * 4)]
    s = make_session(engine, phases, omega_cache=cache, wheel=wheel, seed=4)
    out = {}
    for learn in (True, False):
        sink = CaptureSink()
        blocks = []
        node = Node(engine, sink=sink, identifier_factory=lambda *a: SlowIdentifier(delay_s=0.0),
                    options=NodeOptions(overflow="wait", learn_wheel=learn),
                    hooks=NodeHooks(on_block=lambda b, it, blocks=blocks: blocks.append((it.mode, b))))
        summary = node.run(s.events)
        out[learn] = (summary, blocks, sink, node)
    summary, blocks, sink, node = out[True]
    on = [e for e in sink.events if "wheel learning on" in e[1]]
    off = [e for e in sink.events if "wheel learning off" in e[1]]
    assert len(on) == 1 and len(off) == 1 and "1501 rpm" in on[0][1]
    motored = [b for m, b in blocks if m == "motored"]
    assert on[0][2] >= node.clock.to_bench(motored[0].t_end_ns) - 1e6  # after the first steady block
    w = summary["wheel"]
    assert w["learned"] and 2 * 30 <= w["revolutions"] <= 2 * 62
    est = node.chain.wheel_estimate()
    truth = wheel.relative_tooth_error_deg(lay)
    err = np.asarray(est.tooth_error_deg) - truth
    assert np.sqrt(np.mean(err ** 2)) < 0.1 * np.sqrt(np.mean(truth ** 2)), np.sqrt(np.mean(err ** 2))
    fired = [b for m, b in blocks if m == "fired"]
    assert fired and all("wheel_corrected" in b.flags for b in fired)
    dev_on = [np.sqrt(np.mean((b.omega_raw_rad_s - fired_w) ** 2)) for b in fired]
    dev_off = [np.sqrt(np.mean((b.omega_raw_rad_s - fired_w) ** 2)) for m, b in out[False][1] if m == "fired"]
    assert max(dev_on) < 0.2 * min(dev_off), (dev_on, dev_off)
    assert out[False][0]["wheel"]["learned"] is False


# ------------------------------------------------------------------------------- small parts

def test_raw_speed_trace_matches_a_constant_speed(engine):
    """Edges of a constant 3000 rpm without jitter: every per-tooth speed (the 18 deg gap
    included) equals 100 pi rad/s within the 80 MHz timer quantisation (1 tick in 26667)."""
    from monitor.bench.edges import PeriodicSpeed, synthesize_edges

    w0 = 100 * math.pi
    syn = synthesize_edges(engine, PeriodicSpeed(np.full(720, w0)), n_cycles=3, batch_size=50, tick_start=2**32 - 40000)
    got = []
    tr = RawSpeedTrace(engine, lambda t, w: got.append((t, w)), batch=100)
    for b in syn.batches:
        tr.add(b)
    tr.flush()
    t = np.concatenate([g[0] for g in got])
    w = np.concatenate([g[1] for g in got])
    assert w.size == tr.samples == sum(len(b) for b in syn.batches) - 1
    assert np.all(np.abs(w / w0 - 1) < 1 / 26667 * 1.5)
    assert np.all(np.diff(t) > 0) and abs(t[-1] - syn.batches[-1].log_time_ns) <= 1
    truth_t = syn.truth.time_s[1:] * 1e9
    assert np.max(np.abs(t - truth_t)) < 30  # ns: quantisation of the ticks and of log_time


def test_bench_clock_maps_timer_time_across_a_wrap(engine):
    from monitor.signal.types import EdgeBatch

    f = engine.sensor.timer_hz
    clock = BenchClock(f, 32)
    start = 2**32 - 1000
    for i in range(4):
        ticks = (start + np.arange(i * 100, (i + 1) * 100) * 1000) % 2**32
        clock.update(EdgeBatch(counter=i * 100, ticks=ticks, log_time_ns=5_000_000_000 + int(((i + 1) * 100 - 1) * 1000 / f * 1e9)))
    # the chain's timer time of the first edge is the raw first tick in ns
    assert abs(clock.to_bench(round(start * 1e9 / f)) - 5_000_000_000) < 5


def test_truth_never_reaches_the_node_and_bad_input_is_refused(engine):
    from monitor.acquisition.events import TruthMessage

    sink = CaptureSink()
    node = Node(engine, sink=sink, identifier_factory=lambda *a: SlowIdentifier(delay_s=0.0))
    node.process(TruthMessage("/truth/phase", {"cylinders": []}, 0))
    node.process(TruthMessage("/truth/phase", {"cylinders": []}, 1))
    assert node.counts["truth_ignored"] == 2
    assert sum("truth" in e[1] for e in sink.events) == 1
    with pytest.raises(NodeError, match="cannot handle"):
        node.process("not an event")
    node.close()
    with pytest.raises(NodeError, match="closed"):
        node.open()


@pytest.mark.parametrize("kw, match", [
    ({"cycles_per_block": 0}, "cycles_per_block"), ({"queue_blocks": 0}, "queue_blocks"),
    ({"overflow": "drop"}, "overflow"), ({"default_mode": "idle"}, "default_mode"),
    ({"max_merge_blocks": 1}, "max_merge_blocks"), ({"cranking_max_rpm": float("nan")}, "cranking_max_rpm"),
    ({"identify": "fast"}, "identify"), ({"speed_trace_batch": 0}, "speed_trace_batch"),
])
def test_node_options_are_validated(kw, match):
    with pytest.raises(NodeError, match=match):
        NodeOptions(**kw)


@pytest.mark.parametrize("kw, match", [
    ({"strategy": "newton"}, "strategy"), ({"trust_rel": 0}, "trust_rel"), ({"residual_growth": 0.5}, "residual_growth"),
    ({"refit_every": -1}, "refit_every"), ({"fit": {}}, "fit"),
])
def test_identify_options_are_validated(kw, match):
    with pytest.raises(WorkerError, match=match):
        IdentifyOptions(**kw)


def test_identifier_refuses_a_bad_block(engine):
    w = np.full(720, 300.0)
    w[5] = np.nan
    item = WorkItem([0], 1, None, "fired", engine, 20, w, w, np.zeros(720), 0.0, 1.0, 3000.0, 0, 1)
    with pytest.raises(WorkerError, match="finite positive"):
        Identifier().identify(item)
    assert isinstance(base_result(item), BlockResult)


@pytest.mark.slow
def test_shipped_recording_online_matches_the_offline_analysis():
    """``recordings/m202_3000rpm_wot.mcap`` (virtual bench: tooth errors, run-out, cycle-to-
    cycle variation, ramps): the node, online, learns the same wheel estimate as
    ``monitor identify`` (same revolutions, same run-out) and its fired blocks scatter
    around the offline fit of their mean within their own spread (3 standard deviations of
    the block values, per cylinder and parameter)."""
    import pathlib

    from monitor.analysis import analyze_recording
    from replay.player import Player

    path = pathlib.Path(__file__).resolve().parents[1] / "recordings" / "m202_3000rpm_wot.mcap"
    if not path.exists():
        pytest.skip(f"{path} is not there")
    off = analyze_recording(path)
    results = []
    node = Node(options=NodeOptions(overflow="wait"), hooks=NodeHooks(on_result=results.append))
    summary = node.run(Player(path))
    w = summary["wheel"]
    assert w["learned"] and w["revolutions"] == off.wheel["revolutions"]
    assert w["runout_rel"] == pytest.approx(off.wheel["runout_rel"], rel=1e-6)
    assert summary["compression_ratio"] == pytest.approx(off.compression_ratio, rel=1e-6)
    fired = [r for r in results if r.mode == "fired" and r.status == "ok"]
    assert len(fired) >= 2
    ref = off.fired[0]["speed"]["cylinders"]
    for k, c in enumerate(ref):
        for p in ("form_factor", "duration_deg", "cf_heat"):
            v = np.array([getattr(r.cylinders[k], p) for r in fired])
            assert abs(v.mean() - c[p]) < 3 * max(v.std(ddof=1), 1e-3 * abs(c[p])), (k, p, v, c[p])
