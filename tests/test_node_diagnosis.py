"""The node's periodic diagnosis (issue 7, online part): the shipped recording replayed through
the node with the diagnosis every few fired blocks; records in the headless log and the
rerun sink; the block records unchanged; a failing diagnosis reported, the node going on.

The replays use a stand-in identifier (every block ``ok``, no fit): the diagnosis works on the
signal chain's averaged blocks, not on the fits, and the full fits would cost ~15 s per
replay here. Which blocks a diagnosis gets depends only on block counts, and with
``overflow="wait"`` every due diagnosis runs, so the runs are deterministic.
"""
from __future__ import annotations

import argparse
import io
import json
import math
import pathlib
import types

import numpy as np
import pytest

from monitor.diagnose.diagnoser import CAUSES
from monitor.node import Node, NodeError, NodeHooks, NodeOptions
from monitor.results import DiagnosisResult
from monitor.sinks.base import Sink, SinkError, validate_diagnosis
from monitor.worker import base_result

RECORDING = pathlib.Path(__file__).resolve().parents[1] / "recordings" / "m202_3000rpm_wot.mcap"
EVERY = 3          # 10-cycle blocks: 8 steady fired blocks in the recording -> due at the 3rd and 6th
CYCLES = 10


class QuickIdentifier:
    """Stand-in for :class:`monitor.worker.Identifier`: every block ok, nothing fitted."""

    def __init__(self, options, memory, on_model_eval=None):
        self.memory = memory

    def identify(self, item):
        return base_result(item)


def _replay(log_dir, every, hooks=None):
    from monitor.sinks.headless import HeadlessLog
    from replay.player import Player

    node = Node(sink=HeadlessLog(log_dir, print_summary=False),
                options=NodeOptions(overflow="wait", cycles_per_block=CYCLES, diagnose_every_blocks=every),
                hooks=hooks, identifier_factory=QuickIdentifier)
    summary = node.run(Player(RECORDING))
    return node, summary


def _block_key(r):
    return (r["block_index"], r["status"], r["mode"], r["cycles_used"], r["t_start_ns"], r["t_end_ns"],
            r["mean_speed_rpm"], r["cylinder"], r["rows_in_block"])


@pytest.fixture(scope="module")
def off_run(tmp_path_factory):
    log = tmp_path_factory.mktemp("diag_off") / "log"
    node, summary = _replay(log, 0)
    return {"node": node, "summary": summary, "log": log}


@pytest.fixture(scope="module")
def on_run(tmp_path_factory):
    log = tmp_path_factory.mktemp("diag_on") / "log"
    got = []
    node, summary = _replay(log, EVERY, hooks=NodeHooks(on_diagnosis=got.append))
    return {"node": node, "summary": summary, "log": log, "delivered": got}


def test_recording_is_shipped():
    assert RECORDING.is_file(), RECORDING


def test_diagnosis_records_arrive_in_the_headless_log(on_run):
    import pyarrow.parquet as pq

    from monitor.sinks.headless import read_diagnoses, read_rows

    s, log = on_run["summary"], on_run["log"]
    d = s["diagnosis"]
    lines = [json.loads(x) for x in (log / "diagnoses.jsonl").read_text().splitlines()]
    assert lines == read_diagnoses(log)
    assert len(lines) >= 1 and all(r["type"] == "diagnosis" for r in lines)
    # overflow="wait": every due diagnosis ran (none skipped because the previous one still ran)
    assert d["due"] == 2 and d["ok"] == d["due"] and d["skipped_busy"] == 0
    assert d["ok"] == len(lines) and d["failed"] == 0 and d["late"] == 0 and d["abandoned"] == 0
    fired_ok = sorted({r["block_index"] for r in read_rows(log) if r["mode"] == "fired" and r["status"] == "ok"})
    assert len(fired_ok) >= 2 * EVERY
    first = lines[0]
    assert first["status"] == "ok" and first["error"] is None
    assert first["verdict"] in CAUSES
    # the shipped recording hides no model effect; its wheel (0.02 deg rms tooth errors, a
    # normal production wheel: below 0.05) is learned in the motored phase and corrected
    # without being named
    assert first["wheel_learned"] is True and first["verdict"] == "none"
    assert not any("wheel learned" in f["evidence"] for f in first["findings"])
    # the first EVERY steady fired blocks of the operating point, plus the session's cranking/motored phases
    assert first["block_indices"] == fired_ok[:EVERY] and first["blocks_used"] == EVERY
    assert first["cycles_used"] == EVERY * CYCLES
    assert first["cranking_blocks"] >= 1 and first["motored_blocks"] >= 2
    assert abs(first["mean_speed_rpm"] - 3000.0) < 30.0 and first["operating_point"]["mode"] == "fired"
    causes = [f["cause"] for f in first["findings"]]
    # one finding per candidate cause
    model_causes = [f["cause"] for f in first["findings"]]
    assert set(causes) <= set(CAUSES) and len(model_causes) == len(set(model_causes)) >= 5
    scores = [f["score"] for f in first["findings"]]
    assert all(math.isfinite(v) for v in scores) and scores == sorted(scores, reverse=True)
    for f in first["findings"]:
        assert {"evidence", "residual_rms_before_rad_s", "residual_rms_after_rad_s", "accepted"} <= set(f)
    # nothing passed the acceptance level
    assert [f["cause"] for f in first["findings"] if f["accepted"]] == []
    assert first["wall_time_s"] > 0 and first["latency_s"] >= first["wall_time_s"]
    blocks = {r["block_index"]: r for r in read_rows(log)}
    assert first["t_ns"] == blocks[fired_ok[EVERY - 1]]["t_end_ns"]
    # hook and Parquet table agree with the JSON lines
    assert [r.diagnosis_index for r in on_run["delivered"]] == [r["diagnosis_index"] for r in lines]
    tab = pq.read_table(log / "diagnoses.parquet").to_pylist()
    assert len(tab) == sum(len(r["findings"]) for r in lines)
    assert [t["cause"] for t in tab if t["diagnosis_index"] == 0] == causes
    assert all(t["verdict"] == "none" for t in tab if t["diagnosis_index"] == 0)
    assert [t["finding_rank"] for t in tab if t["diagnosis_index"] == 0] == list(range(1, len(causes) + 1))
    # the run summary (summary.json of the log too) names the last verdict
    assert d["last"]["verdict"] == "none" and d["last"]["blocks_used"] == 2 * EVERY
    assert json.loads((log / "summary.json").read_text())["run"]["diagnosis"]["ok"] == d["ok"]


def test_block_records_are_the_same_with_and_without_diagnosis(on_run, off_run):
    from monitor.sinks.headless import read_blocks, read_rows

    on, off = read_rows(on_run["log"]), read_rows(off_run["log"])
    assert len(on) == len(off) > 0
    assert [_block_key(r) for r in on] == [_block_key(r) for r in off]
    assert len(read_blocks(on_run["log"])) == len(read_blocks(off_run["log"])) == on_run["summary"]["blocks"]
    for s in (on_run["summary"], off_run["summary"]):
        assert s["blocks_unaccounted"] == 0 and s["duplicate_results"] == 0
    assert on_run["summary"]["results"] == off_run["summary"]["results"]
    assert not any("diagnosis" in k for r in on for k in r)  # the block schema is untouched
    # diagnosis off: nothing collected, no file content
    d = off_run["summary"]["diagnosis"]
    assert d["every_blocks"] == 0 and d["due"] == 0 and d["last"] is None
    assert (off_run["log"] / "diagnoses.jsonl").read_text() == ""
    assert not (off_run["log"] / "diagnoses.parquet").exists()


def test_a_failing_diagnosis_is_reported_and_the_node_goes_on(off_run, tmp_path, monkeypatch):
    from monitor.diagnose import diagnoser as engine
    from monitor.sinks.headless import read_diagnoses, read_events, read_rows

    calls = []

    def boom(self):
        calls.append(len(self.d.trace_all))
        raise FloatingPointError("injected diagnosis failure")

    monkeypatch.setattr(engine.Diagnoser, "run", boom)
    node, s = _replay(tmp_path / "log", EVERY)
    d = s["diagnosis"]
    recs = read_diagnoses(tmp_path / "log")
    assert calls and d["failed"] == len(recs) == len(calls) >= 1 and d["ok"] == 0
    assert d["failed"] == d["due"] == 2 and d["skipped_busy"] == 0
    for r in recs:
        assert r["type"] == "diagnosis" and r["status"] == "failed" and r["verdict"] is None
        assert "FloatingPointError: injected diagnosis failure" in r["error"] and "in boom" in r["error"]
        assert r["findings"] == [] and r["blocks_used"] >= 2
    ev = [e for e in read_events(tmp_path / "log") if e["kind"] == "diagnosis_failure"]
    assert len(ev) == len(recs) and "injected diagnosis failure" in ev[0]["text"]
    # the session went on: every block, also those after the failure, as without diagnosis
    assert [_block_key(r) for r in read_rows(tmp_path / "log")] == [_block_key(r) for r in read_rows(off_run["log"])]
    last_used = recs[0]["block_indices"][-1]
    assert any(r["block_index"] > last_used and r["status"] == "ok" for r in read_rows(tmp_path / "log"))
    assert s["blocks_unaccounted"] == 0 and s["worker_failures"] == 0 and s["sink_errors"] == 0
    assert d["last"]["status"] == "failed"
    assert f"({d['ok']} ok, {d['failed']} failed)" in _report(node, s)


def _report(node, summary) -> str:
    from monitor.commands.replay import report

    buf = io.StringIO()
    report(node, summary, out=buf)
    return buf.getvalue()


def test_replay_report_and_cli_flags(on_run):
    from monitor.commands.replay import add_node_arguments, node_options

    text = _report(on_run["node"], on_run["summary"])
    d = on_run["summary"]["diagnosis"]
    line = [x for x in text.splitlines() if x.startswith("diagnosis")]
    assert len(line) == 1 and f"every {EVERY} fired blocks: {d['ok']} run ({d['ok']} ok" in line[0]
    assert "last: verdict none" in line[0]
    p = argparse.ArgumentParser()
    p.add_argument("--speed-trace", action="store_true")
    add_node_arguments(p)
    assert node_options(p.parse_args([]), "wait").diagnose_every_blocks == 6
    o = node_options(p.parse_args(["--diagnose-every", "0"]), "merge")
    assert not o.diagnosis_on
    o = node_options(p.parse_args(["--diagnose-every", "4", "--diagnose-max-blocks", "8"]), "wait")
    assert (o.diagnose_every_blocks, o.diagnose_max_blocks) == (4, 8)
    with pytest.raises(ValueError, match="--diagnose-every"):
        node_options(p.parse_args(["--diagnose-every", "-1"]), "wait")
    with pytest.raises(ValueError, match="--diagnose-max-blocks"):
        node_options(p.parse_args(["--diagnose-max-blocks", "1"]), "wait")


@pytest.mark.parametrize("kw, match", [({"diagnose_every_blocks": -1}, "diagnose_every_blocks"),
                                       ({"diagnose_every_blocks": 2.0}, "diagnose_every_blocks"),
                                       ({"diagnose_max_blocks": 1}, "diagnose_max_blocks")])
def test_diagnosis_options_are_validated(kw, match):
    with pytest.raises(NodeError, match=match):
        NodeOptions(**kw)


# --------------------------------------------------------------------------- collection rules

class FakeRunner:
    """Records snapshots instead of running them; ``busy`` settable."""

    def __init__(self):
        self.snaps, self.busy, self.priority_lowered = [], False, False

    def submit(self, snap):
        self.snaps.append(snap)
        return True

    def wait(self, timeout_s):
        return True


def _blk(i, rpm=3000.0, flags=("wheel_corrected",)):
    return types.SimpleNamespace(block_index=i, mean_speed_rpm=rpm, cycles_used=10, flags=flags)


def _item(i, op_id, mode="fired", op=None):
    return types.SimpleNamespace(block_index=i, op_id=op_id, mode=mode, op=op, t_start_ns=1000 * i,
                                 t_end_ns=1000 * i + 900, t_ready=0.0)


def test_collection_window_operating_point_and_busy_rules(engine):
    node = Node(engine, options=NodeOptions(diagnose_every_blocks=2, diagnose_max_blocks=3))
    node.diagnosis = fake = FakeRunner()
    for i in range(2):
        node._diag_collect(_blk(i, 250.0), _item(i, 1, "cranking"))
    node._diag_collect(_blk(2, 1500.0), _item(2, 2, "motored"))  # one motored block: not passed on
    for i in range(3, 10):
        node._diag_collect(_blk(i), _item(i, 3))
    # due after 2, 4, 6 new fired blocks; at most the last 3 blocks
    assert [s.block_indices for s in fake.snaps] == [[3, 4], [4, 5, 6], [6, 7, 8]]
    assert [s.index for s in fake.snaps] == [0, 1, 2]
    s = fake.snaps[-1]
    assert len(s.cranking) == 2 and len(s.motored) == 1 and s.t_start_ns == 6000 and s.t_end_ns == 8900
    assert s.wheel_learned
    # a new operating point starts afresh; so does a mean-speed jump (> speed_jump_rel)
    node._diag_collect(_blk(10), _item(10, 4))
    node._diag_collect(_blk(11, flags=("wheel_uncorrected",)), _item(11, 4))
    assert fake.snaps[-1].block_indices == [10, 11] and not fake.snaps[-1].wheel_learned
    node._diag_collect(_blk(12, 3200.0), _item(12, 4))
    node._diag_collect(_blk(13, 3200.0), _item(13, 4))
    assert fake.snaps[-1].block_indices == [12, 13]
    # busy: counted, nothing started
    fake.busy = True
    node._diag_collect(_blk(14, 3200.0), _item(14, 4))
    node._diag_collect(_blk(15, 3200.0), _item(15, 4))
    assert len(fake.snaps) == 5
    d = node._diagnosis_summary()
    assert d["due"] == 6 and d["started"] == 5 and d["skipped_busy"] == 1
    node.close()


# --------------------------------------------------------------------------- sinks

def _diag(i=0, status="ok"):
    findings = [] if status != "ok" else [
        {"cause": "friction", "score": 3.5, "accepted": True, "evidence": "torque short by 2 %",
         "extension": "friction scales", "residual_rms_before_rad_s": 0.05, "residual_rms_after_rad_s": 0.03,
         "parameters_before": {"form_factor": 3.1}, "parameters_after": {"friction_level": 1.3}},
        {"cause": "heat_transfer", "score": 0.4, "accepted": False, "evidence": "-", "extension": "CF",
         "residual_rms_before_rad_s": 0.05, "residual_rms_after_rad_s": 0.049, "parameters_before": {},
         "parameters_after": {}}]
    return DiagnosisResult(diagnosis_index=i, t_start_ns=10_000_000_000 + i, t_ns=12_000_000_000 + i, op_id=3,
                           operating_point={"mode": "fired"}, mean_speed_rpm=3000.0, block_indices=[5, 6, 7],
                           cycles_used=60, status=status, verdict="friction" if status == "ok" else None,
                           findings=findings, wall_time_s=12.5,
                           error=None if status == "ok" else "diagnosis failed: ValueError: x")


def test_validate_diagnosis():
    validate_diagnosis(_diag())
    with pytest.raises(SinkError, match="needs a DiagnosisResult"):
        validate_diagnosis({"verdict": "none"})
    bad = _diag()
    bad.status = "maybe"
    with pytest.raises(SinkError, match="status"):
        validate_diagnosis(bad)
    bad = _diag()
    bad.verdict = None
    with pytest.raises(SinkError, match="verdict"):
        validate_diagnosis(bad)
    bad = _diag()
    bad.t_ns = bad.t_start_ns - 1
    with pytest.raises(SinkError, match="before"):
        validate_diagnosis(bad)


def test_a_sink_without_diagnosis_support_ignores_it():
    class Minimal(Sink):
        def _do_open(self): pass
        def _do_log_block(self, block): pass
        def _do_log_event(self, kind, text, t_ns): pass
        def _do_log_speed_trace(self, t_ns, omega_rad_s): pass
        def _do_close(self, summary): pass

    with Minimal() as m:
        m.log_diagnosis(_diag())


def test_rerun_sink_logs_verdict_text_and_scores(tmp_path):
    pytest.importorskip("rerun")
    from test_sinks_rerun import column, load_rrd, scalar_series

    from monitor.sinks import HeadlessLog, MultiSink, RerunSink, read_diagnoses
    from monitor.sinks import blueprint as bp

    path = tmp_path / "d.rrd"
    with MultiSink([RerunSink("save", path=path), HeadlessLog(tmp_path / "log", print_summary=False)]) as m:
        m.log_diagnosis(_diag(0))
        m.log_diagnosis(_diag(1, status="failed"))
    data, _ = load_rrd(path)
    texts = column(data, bp.LOG_DIAGNOSTICS, "TextLog:text")
    levels = column(data, bp.LOG_DIAGNOSTICS, "TextLog:level")
    assert len(texts) == 2
    assert "verdict: friction score 3.5 - torque short by 2 %" in texts[0][0] and levels[0] == ["WARN"]
    assert "diagnosis 1" in texts[1][0] and "failed: diagnosis failed: ValueError: x" in texts[1][0]
    assert levels[1] == ["ERROR"]
    s = scalar_series(data, bp.diagnosis_score_path("friction"))
    assert s == [(7, 12_000_000_000, 3.5)]
    assert scalar_series(data, bp.diagnosis_score_path("heat_transfer"))[0][2] == pytest.approx(0.4)
    assert [r[2] for r in scalar_series(data, bp.DIAGNOSIS_WALL_TIME)] == [12.5, 12.5]
    recs = read_diagnoses(tmp_path / "log")
    assert [r["status"] for r in recs] == ["ok", "failed"] and recs[0]["findings"][0]["cause"] == "friction"
    assert np.isnan(_diag().noise_rad_s) and recs[0]["noise_rad_s"] is None  # strict JSON


# ---- the learned wheel as a finding of the node's diagnosis -----------------------------------
def _wheel_session(path, tooth_error_deg, runout=1e-4, seed=11):
    from monitor.bench.effects import Effects
    from monitor.bench.output import write_recording
    from monitor.bench.runner import run_session
    from monitor.bench.session import Phase, SessionSpec
    from monitor.engine.config import load_engine

    spec = SessionSpec(phases=(Phase("cranking", 250.0, 12), Phase("motored", 1500.0, 40),
                               Phase("fired", 3000.0, 40, intake_pressure_pa=1e5)))
    eff = Effects.from_any({"jitter_ns": 10.0, "tooth_error_deg": tooth_error_deg, "runout": runout})
    write_recording(path, run_session(load_engine(), spec, eff, seed=seed))


@pytest.fixture(scope="module")
def bad_wheel(tmp_path_factory):
    """A wheel with 0.08 deg rms tooth errors (beyond a production wheel's 0.05): the learned
    estimate, the fired phase through the chain with and without the correction."""
    from monitor.analysis import learn_wheel_errors, segment_events
    from monitor.signal.chain import SignalOptions
    from replay.reader import read_recording

    path = tmp_path_factory.mktemp("wheel") / "bad_wheel.mcap"
    _wheel_session(path, 0.08)
    rec = read_recording(path)
    opts = SignalOptions(cycles_per_block=10, pitch_learning="off")
    segs, _ = segment_events(rec.engine, rec.events, opts)
    est, info = learn_wheel_errors(rec.engine, rec.events, segs, rec.engine.engine.compression_ratio, opts)
    assert info["learned"], info
    corr, _ = segment_events(rec.engine, rec.events, opts, wheel=est)
    fired = [s for s in segs if s.mode == "fired"][0]
    fired_c = [s for s in corr if s.mode == "fired"][0]
    return rec.engine, est, fired, fired_c


def test_uncorrected_blocks_reproduce_the_uncorrected_chain(bad_wheel):
    """What the node reconstructs from its corrected blocks is what the chain reports without
    the correction (the wheel's effect is ~2 rad/s rms on the 1-deg raw mean)."""
    from monitor.diagnose.online import uncorrected_blocks

    cfg, est, fired, fired_c = bad_wheel
    rec = uncorrected_blocks(cfg, fired_c.blocks, est)
    for r, raw, c in zip(rec, fired.blocks, fired_c.blocks):
        effect = np.sqrt(np.mean((raw.omega_raw_rad_s - c.omega_raw_rad_s) ** 2))
        err = np.sqrt(np.mean((r.omega_raw_rad_s - raw.omega_raw_rad_s) ** 2))
        assert effect > 0.5 and err < 0.01 * effect, (effect, err)
        assert r.smoothing_lambda == pytest.approx(raw.smoothing_lambda, rel=0.5)


def test_the_online_diagnosis_names_a_bad_wheel(bad_wheel):
    """The node's diagnosis (corrected blocks + the applied estimate) names the learned wheel
    as ``monitor diagnose`` does from the two passes of a recording."""
    from monitor.diagnose.online import DiagnosisSnapshot, diagnose_blocks

    cfg, est, fired, fired_c = bad_wheel
    snap = DiagnosisSnapshot(index=0, cfg=cfg, op_id=2, fired_op=fired_c.op, fired=list(fired_c.blocks),
                             block_indices=list(range(len(fired_c.blocks))), t_start_ns=0, t_end_ns=1,
                             wheel_estimate=est)
    res = diagnose_blocks(snap)
    assert res["verdict"] == "tooth_pitch", [(f["cause"], round(f["score"], 2)) for f in res["findings"][:3]]
    top = res["findings"][0]
    assert "wheel learned" in top["evidence"] and top["residual_rms_after_rad_s"] < top["residual_rms_before_rad_s"]
    # without the estimate the corrected data hold no wheel finding
    snap.wheel_estimate = None
    assert diagnose_blocks(snap)["verdict"] != "tooth_pitch"
