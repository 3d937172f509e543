"""Issue 19, item 9: intact edge data dropped or only counted.

* Two swapped edge batches (58 edges each on the shipped recording) were both lost (116
  edges, 3 sync losses): the second batch moved the 16-edge reorder window past the first.
  ``SignalChain.feed`` now holds a batch that is ahead of the next expected counter (at
  most ``reorder_batches``) and puts it back in counter order, counted ``reordered_batches``.
* A 2^31 tick jump (half the 32-bit timer's period) must give a data-quality event at the
  batch it happens in, as the 30000-edge counter jump does
  (``tests/test_recordings_elsewhere.py::test_node_reports_a_counter_jump_as_an_event_when_it_happens``).
"""
from __future__ import annotations

import pathlib
from dataclasses import replace as dc_replace

import numpy as np
import pytest

from monitor.analysis import data_quality
from monitor.signal.chain import SignalChain, SignalOptions
from monitor.signal.errors import SignalConfigError
from monitor.signal.types import EdgeBatch
from replay.reader import read_recording

ROOT = pathlib.Path(__file__).resolve().parents[1]
RECORDING = ROOT / "recordings" / "m202_3000rpm_wot.mcap"
OPTS = SignalOptions(pitch_learning="off")


@pytest.fixture(scope="module")
def rec():
    return read_recording(RECORDING)


@pytest.fixture(scope="module")
def batches(rec):
    return [e for e in rec.events if isinstance(e, EdgeBatch)]


def _run(cfg, bs, options=OPTS):
    chain = SignalChain(cfg, options)
    out = []
    held_max = 0
    for b in bs:
        out += chain.feed(b)
        held_max = max(held_max, chain.stats.held_batches)
    out += chain.finish()
    return chain, out, held_max


def _same_blocks(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert np.array_equal(x.omega_raw_rad_s, y.omega_raw_rad_s)
        assert x.cycles_used == y.cycles_used and x.t_start_ns == y.t_start_ns


def test_two_swapped_edge_batches_are_put_back_in_order(rec, batches):
    # before: lost_edges 116, sync_losses 3, cycles 191 -> 188
    clean_chain, clean, _ = _run(rec.engine, batches)
    i = 300
    assert len(batches[i]) == len(batches[i + 1]) == 58
    swapped = batches[:i] + [batches[i + 1], batches[i]] + batches[i + 2:]
    chain, out, held_max = _run(rec.engine, swapped)
    st = chain.stats
    assert st.lost_edges == 0 and st.stale == 0 and st.sync_losses == 0, st
    assert st.reordered_batches == 1 and st.held_batches == 0 and held_max == 1
    assert st.cycles == clean_chain.stats.cycles
    _same_blocks(out, clean)
    # and the result says so (data quality finding of monitor identify / diagnose)
    assert "signal chain: 1 reordered batches" in data_quality(rec, chain)["findings"]


def test_a_batch_four_places_late_is_put_back_in_order(rec, batches):
    i = 200
    late = batches[:i] + batches[i + 1:i + 5] + [batches[i]] + batches[i + 5:]
    chain, out, held_max = _run(rec.engine, late)
    _, clean, _ = _run(rec.engine, batches)
    assert chain.stats.lost_edges == 0 and chain.stats.reordered_batches == 1 and held_max == 4
    _same_blocks(out, clean)


def test_the_hold_is_bounded_and_a_lost_batch_stays_lost(rec, batches):
    # a batch that never comes: the hold fills (reorder_batches) and the held batches go on
    # in order; the edges are lost as before, nothing is invented, nothing else is dropped
    i = 250
    lost = batches[:i] + batches[i + 1:]
    chain, out, held_max = _run(rec.engine, lost)
    ref, ref_out, _ = _run(rec.engine, lost, dc_replace(OPTS, reorder_batches=0))
    assert held_max == OPTS.reorder_batches
    assert chain.stats.lost_edges == ref.stats.lost_edges == 58
    assert chain.stats.reordered_batches == 0
    _same_blocks(out, ref_out)
    # a batch more than reorder_batches places late is dropped as stale: the result is that of
    # the batch never coming (before: 522 edges behind, it was taken as a counter restart, and
    # the 522 intact edges after it were lost too: 580 lost)
    very_late = batches[:i] + batches[i + 1:i + 10] + [batches[i]] + batches[i + 10:]
    ch2, out2, held2 = _run(rec.engine, very_late)
    assert held2 == OPTS.reorder_batches
    assert ch2.stats.lost_edges == 58 and ch2.stats.stale == 58 and ch2.stats.counter_restarts == 0
    assert ch2.stats.edges_in == sum(len(b) for b in very_late)
    _same_blocks(out2, ref_out)


def test_a_counter_jump_is_not_held(rec, batches):
    # a jump no late batch could fill goes through at once (its event stays at its batch)
    jumped = batches[:100] + [dc_replace(b, counter=(b.counter + 30000) % 65536) for b in batches[100:]]
    chain = SignalChain(rec.engine, OPTS)
    for b in jumped[:101]:
        chain.feed(b)
        assert chain.stats.held_batches == 0
    assert chain.stats.lost_edges > 0 or chain.stats.counter_restarts > 0


@pytest.mark.parametrize("value", [-1, 65, 2.0, True, "4"])
def test_reorder_batches_option_is_checked(value):
    with pytest.raises(SignalConfigError, match="reorder_batches"):
        SignalOptions(reorder_batches=value)


# ------------------------------------------------------------------ node events

@pytest.fixture(scope="module")
def session_events():
    from monitor.bench.runner import run_session
    from monitor.bench.session import standard_session
    from monitor.engine.config import load_engine

    cfg = load_engine()
    spec = standard_session(fired=[(3000.0, 1.0e5)], seconds=2.5, cranking_rpm=250.0, cranking_cycles=4)
    return cfg, list(run_session(cfg, spec, {"tooth_error_deg": 0.03, "runout": 7e-4}, seed=11))


def _node_events(cfg, events):
    from monitor.node import Node, NodeOptions
    from tests.test_node import CaptureSink

    sink = CaptureSink()
    Node(cfg, sink=sink, options=NodeOptions(overflow="wait", diagnose_every_blocks=0, learn_wheel=False)).run(events)
    return [(t, txt) for k, txt, t in sink.events if k == "warning" and "signal chain:" in txt]


def test_node_reports_a_2_31_tick_jump_as_an_event_when_it_happens(session_events):
    cfg, events = session_events
    assert cfg.sensor.timer_bits == 32
    mask = (1 << cfg.sensor.timer_bits) - 1
    out, n, t_jump = [], 0, None
    for e in events:
        if isinstance(e, EdgeBatch):
            n += 1
            if n >= 60:  # every later tick shifted by 2^31: one jump of half the timer period
                if t_jump is None:
                    t_jump = e.log_time_ns
                e = dc_replace(e, ticks=(np.asarray(e.ticks, np.int64) + (1 << 31)) & mask)
        out.append(e)
    warn = _node_events(cfg, out)
    assert any(t == t_jump and "sync losses" in txt for t, txt in warn), (t_jump, warn[:3])
    assert not _node_events(cfg, events)


def test_node_reports_swapped_batches_as_reordered(session_events):
    cfg, events = session_events
    idx = [i for i, e in enumerate(events) if isinstance(e, EdgeBatch)]
    a, b = idx[80], idx[81]
    assert b == a + 1
    out = list(events)
    out[a], out[b] = out[b], out[a]
    warn = _node_events(cfg, out)
    assert [txt for _, txt in warn] == ["signal chain: 1 reordered batches in this edge batch (1 in the session)"]
    assert warn[0][0] == events[a].log_time_ns  # at the late batch's time


def test_a_counter_and_timer_restart_is_not_taken_for_a_late_batch(rec, batches):
    # an acquisition reset: counter and timer start again from 0 at batch 250. Behind in
    # counter and "in the past" in ticks, like a late batch, but far behind: it must go to the
    # decode stage as a restart (it would otherwise be dropped as stale, and all after it)
    i = 250
    t0 = int(batches[i].ticks[0]) - 1000
    mask = (1 << rec.engine.sensor.timer_bits) - 1
    reset = batches[:i] + [dc_replace(b, counter=(k * 58) % 65536, ticks=(b.ticks - t0) & mask)
                           for k, b in enumerate(batches[i:])]
    assert _counter_ahead_of(reset[i], batches[i]) < -4 * 4 * 58
    chain, out, _ = _run(rec.engine, reset)
    ref, ref_out, _ = _run(rec.engine, reset, dc_replace(OPTS, reorder_batches=0))
    assert chain.stats.counter_restarts == ref.stats.counter_restarts == 1
    assert chain.stats.stale == 0 and chain.stats.edges_in == ref.stats.edges_in
    _same_blocks(out, ref_out)
    assert out[-1].t_end_ns > 0 and len(out) >= 8


def _counter_ahead_of(b, ref):
    return ((int(b.counter) - int(ref.counter) + 32768) & 0xFFFF) - 32768
