"""Issue 19, item 2: a lost chunk must not change the meaning of intact data.

Zeroing 4 KB at byte 600000 of ``recordings/m202_3000rpm_wot.mcap`` destroys the chunk
that holds the fired operating-point message (log time 17.93 s). Before: the 40+ intact
fired cycles after it were taken as motored (segments cranking / motored 6 blocks, no fired
result) and the wheel was learned on combustion data (207 revolutions instead of 77). Now the
reader marks the loss (``DataLoss``), the segment after it gets its operating point from
its data (``monitor.signal.oplabel.infer_mode``) and the result says so
(``operating_point_inferred``)."""
from __future__ import annotations

import pathlib
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

from monitor.analysis import analyze_recording, segment_events
from monitor.signal.chain import SignalOptions
from monitor.signal.oplabel import infer_mode
from monitor.signal.types import DataLoss
from replay.reader import read_recording

ROOT = pathlib.Path(__file__).resolve().parents[1]
RECORDING = ROOT / "recordings" / "m202_3000rpm_wot.mcap"


def _damaged(tmp_path, offset, name="d.mcap"):
    p = tmp_path / name
    shutil.copy(RECORDING, p)
    with open(p, "r+b") as f:
        f.seek(offset)
        f.write(b"\0" * 4096)
    return p


def test_lost_fired_operating_point_is_inferred_and_flagged(tmp_path):
    path = _damaged(tmp_path, 600000)
    rec = read_recording(path)
    # the offset still destroys the fired operating-point message of the shipped recording
    assert [o.mode for o in read_recording(RECORDING).operating_points] == ["cranking", "motored", "fired"]
    assert [o.mode for o in rec.operating_points] == ["cranking", "motored"]
    assert [p.kind for p in rec.problems] == ["corrupt_chunk"]
    assert sum(isinstance(e, DataLoss) for e in rec.events) == 1
    res = analyze_recording(path)
    modes = [s["mode"] for s in res.segments]
    assert modes == ["cranking", "motored", "fired"], res.segments
    motored, fired = res.segments[1], res.segments[2]
    assert motored["cycles"] == 59  # as in the intact recording: nothing fired added to it
    assert fired["operating_point_inferred"]["mode"] == "fired" and fired["cycles"] >= 40
    assert len(res.fired) == 1 and res.fired[0]["cycles_identified"] >= 40
    assert res.fired[0]["operating_point"]["mode"] == "fired"
    assert res.wheel["learned"] and res.wheel["phase"] == "motored" and res.wheel["revolutions"] < 100
    found = [p for p in res.problems if p.startswith("operating_point_inferred:")]
    assert len(found) == 1 and "taken as fired" in found[0] and "corrupt_chunk" in found[0]
    # the data-quality findings (what monitor diagnose prints) name it too
    from monitor.analysis import data_quality

    segs, chain = segment_events(rec.engine, rec.events, SignalOptions(pitch_learning="off"))
    assert any(f.startswith("operating_point_inferred:") for f in data_quality(rec, chain)["findings"])


def test_a_loss_inside_a_phase_keeps_its_operating_point(tmp_path):
    # 4 KB zeroed in the fired phase (chunk at log time 19.9..20.9 s): the data after it is
    # inferred fired at the same speed, so the operating point before the loss (load,
    # ignition, intake) is kept, and flagged
    path = _damaged(tmp_path, 950000)
    assert [o.mode for o in read_recording(path).operating_points] == ["cranking", "motored", "fired"]
    res = analyze_recording(path)
    after = [s for s in res.segments if "operating_point_inferred" in s]
    assert len(after) == 1 and after[0]["mode"] == "fired"
    ops = [f["operating_point"] for f in res.fired]
    assert len(ops) == 2 and ops[0] == ops[1] and ops[0]["ignition_deg_btdc"] == 30.0
    assert any(p.startswith("operating_point_inferred:") for p in res.problems)


def test_intact_recording_has_no_inference():
    rec = read_recording(RECORDING)
    assert not any(isinstance(e, DataLoss) for e in rec.events)
    segs, _ = segment_events(rec.engine, rec.events, SignalOptions(pitch_learning="off"))
    assert [s.mode for s in segs] == ["cranking", "motored", "fired"]
    assert all(s.inferred is None and s.after_loss is None for s in segs)


@pytest.mark.parametrize("name", ["m202_3000rpm_wot.mcap", "m202_2000rpm_part.mcap"])
def test_infer_mode_agrees_with_the_labels_of_the_shipped_recordings(name):
    rec = read_recording(ROOT / "recordings" / name)
    segs, _ = segment_events(rec.engine, rec.events, SignalOptions(pitch_learning="off"))
    for s in segs:
        inf = infer_mode(s.blocks, rec.engine.engine.cylinders)
        assert inf.mode == s.mode, (s.mode, inf)


def _blocks(phase_deg, scatter=0.0, rpm=2000.0, n=20, amp=2e-3, seed=0):
    rng = np.random.default_rng(seed)
    th = np.radians(np.arange(720.0))
    w0 = rpm * np.pi / 30.0
    cyc = np.array([w0 * (1.0 + amp * (1.0 + scatter * rng.standard_normal())
                          * np.cos(2.0 * th + np.radians(phase_deg + 57.3 * scatter * rng.standard_normal())))
                    for _ in range(n)])
    return [SimpleNamespace(cycles_used=n, mean_speed_rpm=rpm, cycle_omega_rad_s=cyc)]


@pytest.mark.parametrize("phase, scatter, mode", [
    (180.0, 0.0, "motored"), (5.0, 0.0, "motored"), (-170.0, 0.0, "motored"),
    (140.0, 0.0, "fired"), (-60.0, 0.0, "fired"), (175.0, 0.03, "fired"),
    (163.0, 0.0, None),            # 17 deg from symmetric, no scatter: undecided
    (178.0, 0.007, None),          # symmetric, some scatter: undecided
])
def test_infer_mode_rules(phase, scatter, mode):
    inf = infer_mode(_blocks(phase, scatter), 4)
    assert inf.mode == mode, inf


def test_infer_mode_speed_level_and_no_data():
    assert infer_mode(_blocks(40.0, rpm=250.0), 4).mode == "cranking"
    inf = infer_mode([], 4)
    assert inf.mode is None and "no complete cycle" in inf.reason
    # two cycles: no scatter; only a clear asymmetry decides
    assert infer_mode(_blocks(180.0, n=2), 4).mode is None
    assert infer_mode(_blocks(120.0, n=2), 4).mode == "fired"


def test_a_label_the_data_contradict_is_flagged_and_kept(tmp_path):
    # a valid recording whose fired operating-point message is simply absent: the fired
    # cycles are in the motored segment (as recorded); the result now says the data look fired
    from monitor.bench.output import write_recording
    from monitor.signal.types import OperatingPoint

    rec = read_recording(RECORDING)
    p = tmp_path / "nofired.mcap"
    write_recording(p, [e for e in rec.events if not (isinstance(e, OperatingPoint) and e.mode == "fired")])
    res = analyze_recording(p)
    assert [s["mode"] for s in res.segments] == ["cranking", "motored"]  # the label is kept
    mm = [q for q in res.problems if q.startswith("operating_point_mismatch:")]
    assert len(mm) == 1 and "labelled motored" in mm[0] and "look fired" in mm[0], res.problems
    # the intact recordings carry no such finding
    assert not [q for q in analyze_recording(RECORDING).problems if "operating_point_" in q]


def test_blocks_of_different_phases_give_no_mode():
    # a segment holding a motored and a fired block (one label over two phases): no mode,
    # the blocks' own modes in the reason; taken together they would have looked fired
    mixed = _blocks(180.0, seed=1) + _blocks(120.0, scatter=0.03, seed=2)
    inf = infer_mode(mixed, 4)
    assert inf.mode is None and inf.block_modes == ("motored", "fired")
    assert "different phases (fired 1, motored 1 blocks)" in inf.reason
    assert infer_mode(_blocks(180.0) + _blocks(175.0, seed=3), 4).mode == "motored"


def test_the_node_infers_the_operating_point_after_a_lost_chunk(tmp_path):
    # issue 19 item 2 in the streaming path: replay logged the 3000 rpm blocks after the loss
    # of the fired operating-point message as motored
    from monitor.node import Node, NodeHooks, NodeOptions
    from replay.player import Player
    from tests.test_node import CaptureSink

    path = _damaged(tmp_path, 600000)
    results, sink = [], CaptureSink()
    node = Node(sink=sink, options=NodeOptions(overflow="wait", diagnose_every_blocks=0),
                hooks=NodeHooks(on_result=results.append))
    node.run(Player(path))
    fast = [r for r in results if r.status == "ok" and r.mean_speed_rpm > 2500]
    assert fast and all(r.mode == "fired" for r in fast), sorted({(r.mode, round(r.mean_speed_rpm)) for r in results})
    warn = [txt for k, txt, _ in sink.events if k == "warning" and txt.startswith("operating_point_inferred")]
    assert len(warn) == 1 and "taken as fired" in warn[0] and "corrupt_chunk" in warn[0], warn
    assert any(r.mode == "fired" and r.cylinders for r in fast)


def test_the_operating_point_topic_is_one_name():
    # the rule for losses that may hold an operating point (monitor.acquisition.events) names
    # the topic the recording contract uses for it
    from monitor.acquisition.events import OPERATING_POINT_TOPIC
    from replay import schemas

    assert schemas.TOPIC_OPERATING_POINT == OPERATING_POINT_TOPIC
