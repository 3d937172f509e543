"""Deterministic replay (issue 17): block results reach the sinks in block order whichever
thread completes them, so a replay as fast as possible writes the same log rows in the same
order on an idle and on a loaded machine.

The out-of-order completion is forced, not timed: the worker holds the fit of the last
motored block (10) until the acquisition thread has published the skip of the unsteady
block after it (11) and moved on to block 12 (events, no sleeps).
"""
from __future__ import annotations

import threading
import types

import pytest

from monitor.node import BlockOrder, Node, NodeError, NodeHooks, NodeOptions
from monitor.sinks.headless import read_blocks, read_events, read_rows
from tests.test_node_diagnosis import CYCLES, RECORDING, QuickIdentifier

HELD, SKIPPED, RELEASE = 10, 11, 12          # in the shipped recording at 10-cycle blocks
WALL_CLOCK = ("fit_wall_time_s", "latency_s")


def _replay(log_dir, hold: bool, **opt):
    from monitor.sinks.headless import HeadlessLog
    from replay.player import Player

    release, seen = threading.Event(), {}

    def before_identify(item):
        if hold and item.block_indices[0] == HELD:
            seen["released"] = release.wait(60.0)

    def on_block(blk, item):
        if blk.block_index == RELEASE:
            release.set()

    options = NodeOptions(overflow=opt.pop("overflow", "wait"), cycles_per_block=CYCLES, diagnose_every_blocks=0,
                          **opt)
    node = Node(sink=HeadlessLog(log_dir, print_summary=False), options=options,
                hooks=NodeHooks(before_identify=before_identify, on_block=on_block),
                identifier_factory=QuickIdentifier)
    summary = node.run(Player(RECORDING))
    return summary, seen


def _rows(log):
    return [{k: v for k, v in r.items() if k not in WALL_CLOCK} for r in read_rows(log)]


def test_a_skip_overtaking_a_fit_is_written_in_block_order(tmp_path):
    s, seen = _replay(tmp_path / "held", hold=True)
    assert seen == {"released": True}  # the fit of block 10 ended after block 11 was skipped
    rows = read_rows(tmp_path / "held")
    status = {r["block_index"]: r["status"] for r in rows}
    assert status[HELD] == "ok" and status[SKIPPED] == "skipped"
    order = [r["block_index"] for r in rows]
    assert order == sorted(order) and len(set(order)) == s["blocks"]
    assert [b["block_index"] for b in read_blocks(tmp_path / "held")] == list(range(s["blocks"]))
    assert s["results_out_of_order"] == 0 and s["blocks_unaccounted"] == 0
    # the same rows, in the same order, as a replay whose fits all came in time, and twice so
    _replay(tmp_path / "free1", hold=False)
    _replay(tmp_path / "free2", hold=False)
    assert _rows(tmp_path / "held") == _rows(tmp_path / "free1") == _rows(tmp_path / "free2")
    full = [[{k: v for k, v in b.items() if k not in WALL_CLOCK} for b in read_blocks(tmp_path / d)]
            for d in ("held", "free1")]
    assert full[0] == full[1]
    ev = [[(e["t_ns"], e["kind"], e["text"]) for e in read_events(tmp_path / d)] for d in ("free1", "free2")]
    assert ev[0] == ev[1]


def test_live_mode_gives_up_a_missing_result_instead_of_waiting(tmp_path):
    # merge mode never waits: with room for one result the skip of 11 passes the held fit of 10
    s, seen = _replay(tmp_path / "log", hold=True, overflow="merge", reorder_blocks=1)
    assert seen == {"released": True}
    order = [b["block_index"] for b in read_blocks(tmp_path / "log")]
    assert order.index(SKIPPED) < order.index(HELD) and sorted(order) == list(range(s["blocks"]))
    assert s["results_out_of_order"] >= 1 and s["blocks_unaccounted"] == 0


def _res(i):
    return types.SimpleNamespace(block_index=i)


def test_block_order_releases_in_order_bounded_and_flushes():
    out = []
    order = BlockOrder(3, wait=False, emit=lambda r: out.append(r.block_index))
    for i in range(3):
        order.expect(i)
    order.put(_res(2))
    order.put(_res(1))
    assert out == []                 # 0 missing: 1 and 2 are held
    order.put(_res(0))
    assert out == [0, 1, 2]
    for i in range(3, 7):            # 4 slots for room 3: the oldest missing one (3) is given up
        order.expect(i)
    order.put(_res(4))
    assert out == [0, 1, 2, 4]
    order.put(_res(3))               # late: emitted at once, counted
    assert out[-1] == 3 and order.out_of_order == 1
    order.put(_res(6))
    order.flush()                    # the end: what is held goes out, the gap (5) is given up
    assert out == [0, 1, 2, 4, 3, 6]


def test_block_order_waits_for_room_when_asked():
    out, polls = [], []
    order = BlockOrder(2, wait=True, emit=lambda r: out.append(r.block_index))
    order.expect(0)
    order.expect(1)
    waiting = threading.Thread(target=order.expect, args=(2,), kwargs={"poll": lambda: polls.append(1)})
    waiting.start()
    waiting.join(0.2)
    assert waiting.is_alive()        # full: the acquisition waits for the worker
    order.put(_res(1))
    assert waiting.is_alive() and out == []
    order.put(_res(0))
    waiting.join(10.0)
    assert not waiting.is_alive() and out == [0, 1] and polls


def test_reorder_blocks_is_validated():
    with pytest.raises(NodeError, match="reorder_blocks"):
        NodeOptions(reorder_blocks=0)


def test_the_diagnoses_of_a_replay_do_not_depend_on_timing(tmp_path):
    # overflow="wait": every due diagnosis runs (none skipped because the previous one was
    # still running), so two replays write the same diagnoses
    from monitor.sinks.headless import HeadlessLog, read_diagnoses
    from replay.player import Player

    runs = []
    for name in ("a", "b"):
        node = Node(sink=HeadlessLog(tmp_path / name, print_summary=False),
                    options=NodeOptions(overflow="wait", cycles_per_block=CYCLES, diagnose_every_blocks=3),
                    identifier_factory=QuickIdentifier)
        d = node.run(Player(RECORDING))["diagnosis"]
        assert d["due"] == d["ok"] == 2 and d["skipped_busy"] == 0
        runs.append([{k: v for k, v in r.items() if k not in ("wall_time_s", "latency_s")}
                     for r in read_diagnoses(tmp_path / name)])
    assert runs[0] == runs[1] and len(runs[0]) == 2
