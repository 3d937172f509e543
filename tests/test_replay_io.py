"""MCAP recording writer/reader: round trips, the contract's "what a reader must survive", truncation."""
import io
import json
import random
import shutil

import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from monitor.acquisition.events import Problem
from monitor.acquisition.frames import encode_frame
from monitor.acquisition.testsignal import constant_speed_batches
from monitor.engine.config import EngineConfig, default_engine
from monitor.signal.types import EdgeBatch, OperatingPoint, PressureCycle
from replay import (
    PROFILE,
    RecordingError,
    RecordingFormatError,
    RecordingReader,
    RecordingWriter,
    TruthMessage,
    iter_events,
    read_recording,
)

COMPRESSIONS = ["zstd", "lz4", "none"]
_MCAP_COMP = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def write_raw(path, messages, compression="zstd", chunk_size=1 << 20, profile=PROFILE):
    """An MCAP file with arbitrary payloads, written with the plain mcap writer (not ours)."""
    with open(path, "wb") as f:
        w = Writer(f, compression=_MCAP_COMP[compression], chunk_size=chunk_size)
        w.start(profile=profile, library="test")
        sid = w.register_schema(name="any", encoding="jsonschema", data=b"{}")
        chans = {}
        for topic, data, t in messages:
            if topic not in chans:
                chans[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            w.add_message(channel_id=chans[topic], log_time=t, publish_time=t,
                          data=data if isinstance(data, bytes) else json.dumps(data).encode())
        w.finish()


def sig(ev):
    """A comparable signature of a data event."""
    if isinstance(ev, EdgeBatch):
        return ("edges", ev.counter, tuple(ev.ticks.tolist()), None if ev.cam is None else tuple(ev.cam.tolist()))
    if isinstance(ev, OperatingPoint):
        return ("op", json.dumps(ev.to_json(), sort_keys=True), ev.log_time_ns)
    if isinstance(ev, PressureCycle):
        return ("p", ev.cylinder, ev.cycle, ev.angle_start_deg, ev.step_deg, tuple(ev.pressure_pa.tolist()))
    if isinstance(ev, TruthMessage):
        return ("truth", ev.topic, json.dumps(ev.data, sort_keys=True), ev.log_time_ns)
    if isinstance(ev, EngineConfig):
        return ("cfg", json.dumps(ev.to_dict(), sort_keys=True))
    raise AssertionError(type(ev))


def data_events(path, **kw):
    return [e for e in iter_events(path, **kw) if not isinstance(e, Problem)]


def make_session(path, compression="zstd", n_edges=58 * 40, chunk_size=1 << 20, flush_interval_ns=1e9,
                 can=False):
    cfg = default_engine().replace(engine={"compression_ratio": 9.4})
    batches = constant_speed_batches(n_edges, 58, first_counter=65000, start_ticks=2**32 - 26667 * 500,
                                     log_time0_ns=1_000_000)
    with RecordingWriter(path, compression=compression, chunk_size=chunk_size,
                         flush_interval_ns=flush_interval_ns) as w:
        w.write_engine_config(cfg)
        w.write_operating_point(OperatingPoint(mode="fired", speed_rpm=3000.0, load_torque_nm=40.0,
                                               ignition_deg_btdc=20.0, lambda_=1.0), 1_000_000)
        for i, b in enumerate(batches):
            if can:
                w.write_edges_as_can(b)
            else:
                w.write_edges(b)
            if i % 10 == 9:
                w.write_pressure(PressureCycle(cylinder=1 + (i // 10) % 4, cycle=i // 10, angle_start_deg=-360.0,
                                               step_deg=1.0, pressure_pa=np.linspace(1e5, 4e6, 720),
                                               log_time_ns=b.log_time_ns))
                w.write_truth("params", {"form_factor": 2.0 + i, "duration_deg": 50.0}, b.log_time_ns)
    return cfg, batches


# ---------------------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_round_trip_every_topic(tmp_path, compression):
    p = tmp_path / "r.mcap"
    cfg, batches = make_session(p, compression)
    rec = read_recording(p)
    assert rec.problems == [] and rec.complete and not rec.truncated and rec.profile == PROFILE
    assert rec.engine_from_recording and rec.engine.to_dict() == cfg.to_dict()
    assert rec.engine.engine.compression_ratio == 9.4
    assert [sig(b) for b in rec.edge_batches] == [sig(b) for b in batches]
    assert [b.log_time_ns for b in rec.edge_batches] == [b.log_time_ns for b in batches]
    assert len(rec.operating_points) == 1 and rec.operating_points[0].ignition_deg_btdc == 20.0
    assert rec.operating_points[0].lambda_ == 1.0 and rec.operating_points[0].log_time_ns == 1_000_000
    assert [pc.cylinder for pc in rec.pressure] == [1, 2, 3, 4]
    np.testing.assert_array_equal(rec.pressure[0].pressure_pa, np.linspace(1e5, 4e6, 720))
    assert len(rec.truth) == 4 and all(t.is_truth and t.subtopic == "params" for t in rec.truth)
    assert not any(isinstance(e, TruthMessage) for e in rec.events), "truth is kept apart from the data"
    assert isinstance(rec.events[0], EngineConfig)
    assert rec.crank_sources == ["/crank/edges"]
    np.testing.assert_array_equal(rec.ticks(), np.concatenate([b.ticks for b in batches]))


def test_official_mcap_reader_reads_our_files(tmp_path):
    p = tmp_path / "r.mcap"
    make_session(p, "zstd")
    with open(p, "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == PROFILE
        summ = r.get_summary()
        topics = {c.topic for c in summ.channels.values()}
        assert topics == {"/engine/config", "/bench/operating_point", "/crank/edges", "/cylinder/1/pressure",
                          "/cylinder/2/pressure", "/cylinder/3/pressure", "/cylinder/4/pressure", "/truth/params"}
        assert all(s.encoding == "jsonschema" and isinstance(json.loads(s.data), dict)
                   for s in summ.schemas.values())
        assert all(c.message_encoding == "json" for c in summ.channels.values())
        first = next(iter(r.iter_messages(log_time_order=False)))
        assert first[1].topic == "/engine/config"
        n = sum(1 for _ in r.iter_messages())
    assert n == summ.statistics.message_count == read_recording(p).message_count


def test_payloads_validate_against_their_json_schemas(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    p, q = tmp_path / "r.mcap", tmp_path / "c.mcap"
    make_session(p, "zstd", n_edges=58 * 10)
    make_session(q, "zstd", n_edges=58 * 2, can=True)
    seen = {}
    for path in (p, q):
        with open(path, "rb") as f:
            for schema, _channel, msg in make_reader(f).iter_messages():
                jsonschema.validate(json.loads(msg.data), json.loads(schema.data))
                seen[schema.name] = json.loads(schema.data)
    assert len(seen) == 6
    # and the schemas are not vacuous: each rejects a payload the reader rejects
    bad = {"crank_monitor.CrankEdges": {"counter": 70000, "ticks": [1]},
           "crank_monitor.CanFrame": {"id": 192, "extended": False, "data": "zz"},
           "crank_monitor.OperatingPoint": {"mode": "flying"},
           "crank_monitor.PressureCycle": {"cycle": 1, "angle_start_deg": 0, "step_deg": 0, "pressure_pa": []},
           "crank_monitor.EngineConfig": {"engine": 7}}
    for name, payload in bad.items():
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(payload, seen[name])


def test_can_frames_recording_replays_as_the_same_edges(tmp_path):
    p = tmp_path / "c.mcap"
    _, batches = make_session(p, "lz4", can=True)
    rec = read_recording(p, can_batch_edges=58)
    assert rec.problems == [] and rec.crank_sources == ["/can/frames"]
    flat = lambda bs: [(b.counter + i) % 65536 for b in bs for i in range(len(b))]  # noqa: E731
    assert flat(rec.edge_batches) == flat(batches)
    np.testing.assert_array_equal(rec.ticks(), np.concatenate([b.ticks for b in batches]))
    np.testing.assert_array_equal(np.concatenate([b.cam for b in rec.edge_batches]),
                                  np.concatenate([b.cam for b in batches]))
    # frames -> batches keeps file order with the other topics: each pressure cycle follows its batch
    kinds = [type(e).__name__ for e in rec.events]
    assert kinds.index("PressureCycle") > 0 and kinds[kinds.index("PressureCycle") - 1] == "EdgeBatch"


# ---------------------------------------------------------------------------------------- writer rules


def test_writer_rejects_log_time_going_backwards(tmp_path):
    with RecordingWriter(tmp_path / "w.mcap") as w:
        w.write_operating_point(OperatingPoint(), 10)
        w.write_operating_point(OperatingPoint(), 10)  # equal is fine
        with pytest.raises(RecordingError, match="backwards"):
            w.write_edges(EdgeBatch(0, np.arange(3)), 9)
        w.write_edges(EdgeBatch(0, np.arange(3)), 11)  # still usable after the rejection
    assert len(read_recording(tmp_path / "w.mcap").edge_batches) == 1


def test_writer_contract_errors(tmp_path):
    w = RecordingWriter(tmp_path / "w.mcap")
    w.write_engine_config(default_engine())
    with pytest.raises(RecordingError, match="twice"):
        w.write_engine_config(default_engine())
    w.write_edges(EdgeBatch(0, np.arange(3)), 0)
    with pytest.raises(RecordingError, match="not both"):
        w.write_can_frame(encode_frame(1, 2, 0), 1)
    with pytest.raises(RecordingError, match="32-bit"):
        w.write_edges(EdgeBatch(0, np.array([2**32])), 1)
    with pytest.raises(RecordingError, match="1-based"):
        w.write_pressure(PressureCycle(0, 0, 0.0, 1.0, np.ones(3)), 1)
    with pytest.raises(RecordingError, match="integer"):
        w.write_truth("x", {}, 1.5)
    with pytest.raises(RecordingError, match="JSON"):
        w.write_truth("x", {"f": object()}, 2)
    w.close()
    w.close()  # idempotent
    with pytest.raises(RecordingError, match="closed"):
        w.write_truth("x", {}, 3)
    with pytest.raises(RecordingError, match="compression"):
        RecordingWriter(tmp_path / "x.mcap", compression="gzip")
    w2 = RecordingWriter(tmp_path / "y.mcap")
    w2.write_operating_point(OperatingPoint(), 0)
    with pytest.raises(RecordingError, match="first message"):
        w2.write_engine_config(default_engine())
    with pytest.raises(RecordingError, match="11-bit|0x7ff"):
        w2.write_can_frame(b"\x00", 1, arbitration_id=0x800)
    w2.close()
    assert issubclass(RecordingError, ValueError)


def test_engine_config_without_log_time_takes_the_first_messages(tmp_path):
    p = tmp_path / "w.mcap"
    with RecordingWriter(p) as w:
        w.write_engine_config(default_engine())
        w.write_operating_point(OperatingPoint(), 5_000_000_000)
    with open(p, "rb") as f:
        times = [(c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == [("/engine/config", 5_000_000_000), ("/bench/operating_point", 5_000_000_000)]


def _chunk_indexes(path):
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def test_writer_flushes_once_per_second_of_bench_time(tmp_path):
    """A killed recorder (file as left on disk before close) loses at most the last second."""
    p = tmp_path / "w.mcap"
    w = RecordingWriter(p, chunk_size=1 << 30, flush_interval_ns=1e9)  # chunks only close by flushing
    w.write_engine_config(default_engine(), 0)
    times = list(range(0, 5_500_000_000, 20_000_000))  # 5.5 s, one batch per 20 ms
    for i, t in enumerate(times):
        w.write_edges(EdgeBatch((i * 58) % 65536, np.arange(58) + i), t)
    killed = tmp_path / "killed.mcap"
    shutil.copyfile(p, killed)  # what a SIGKILL now would leave behind (no summary)
    w.close()
    rec = read_recording(killed)
    assert rec.truncated and not rec.complete and rec.problems_of("truncated")
    lost = [t for t in times if t > max(b.log_time_ns for b in rec.edge_batches)]
    assert len(rec.edge_batches) + len(lost) == len(times)
    assert max(lost) - min(lost) < 1_000_000_000, "at most one second of bench time lost"
    assert [sig(b) for b in rec.edge_batches] == [sig(b) for b in read_recording(p).edge_batches[:len(rec.edge_batches)]]
    chunks = _chunk_indexes(p)
    assert len(chunks) >= 5
    assert all(c.message_end_time - c.message_start_time < 1_000_000_000 for c in chunks)


def test_keyboard_interrupt_closes_the_file_cleanly(tmp_path):
    p = tmp_path / "k.mcap"
    with pytest.raises(KeyboardInterrupt):
        with RecordingWriter(p) as w:
            w.write_engine_config(default_engine(), 0)
            for i in range(10):
                w.write_edges(EdgeBatch(i, np.arange(3)), i)
            raise KeyboardInterrupt
    assert w.complete
    with open(p, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 11
    rec = read_recording(p)
    assert rec.complete and rec.problems == [] and len(rec.edge_batches) == 10


def test_interrupt_inside_a_write_leaves_a_recoverable_file(tmp_path, monkeypatch):
    p = tmp_path / "k.mcap"
    w = RecordingWriter(p, flush_interval_ns=10)
    w.write_engine_config(default_engine(), 0)
    for i in range(5):
        w.write_edges(EdgeBatch(i, np.arange(3)), 100 * i)  # each one flushed (interval 10 ns)
    orig = w._w.add_message

    def torn(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(w._w, "add_message", torn)
    with pytest.raises(KeyboardInterrupt):
        with w:
            w.write_edges(EdgeBatch(9, np.arange(3)), 1000)
    monkeypatch.setattr(w._w, "add_message", orig)
    assert w.closed and not w.complete
    rec = read_recording(p)
    assert [b.counter for b in rec.edge_batches] == [0, 1, 2, 3, 4] and rec.truncated


# ---------------------------------------------------------------------------------------- must survive


def test_survives_counter_gap(tmp_path):
    p = tmp_path / "g.mcap"
    b1 = EdgeBatch(65530, np.arange(10) * 26667, np.zeros(10, int), 0)
    b2 = EdgeBatch(8, np.arange(10) * 26667 + 10**6, np.zeros(10, int), 1)  # 65530+10 = 4 expected: 4 lost
    with RecordingWriter(p) as w:
        w.write_engine_config(default_engine(), 0)
        w.write_edges(b1)
        w.write_edges(b2)
    rec = read_recording(p)
    assert [sig(b) for b in rec.edge_batches] == [sig(b1), sig(b2)] and rec.problems == []
    assert rec.counters().tolist() == [(65530 + i) % 65536 for i in range(10)] + list(range(8, 18))


def test_survives_timer_wrap(tmp_path):
    p = tmp_path / "w.mcap"
    batches = constant_speed_batches(58 * 4, 58, start_ticks=2**32 - 26667 * 100)
    with RecordingWriter(p) as w:
        for b in batches:
            w.write_edges(b)
    ticks = read_recording(p).ticks()
    assert np.count_nonzero(np.diff(ticks) < 0) == 1, "one wrap, delivered as raw values"
    np.testing.assert_array_equal(ticks, np.concatenate([b.ticks for b in batches]))
    assert ticks.max() < 2**32


def test_survives_duplicated_and_out_of_order_can_frames(tmp_path):
    p = tmp_path / "d.mcap"
    seq = [(65534, 1), (65535, 2), (0, 3), (0, 3), (2, 5), (1, 4), (3, 6), (3, 6), (4, 7)]
    with RecordingWriter(p) as w:
        w.write_engine_config(default_engine(), 0)
        for k, (c, t) in enumerate(seq):
            w.write_can_frame(encode_frame(t, c, k % 2), 10 * k)
        w.write_can_frame(b"\x00\x01", 200, arbitration_id=0x100)  # another node's frame
    rec = read_recording(p)
    got = [((b.counter + i) % 65536, int(b.ticks[i]), int(b.cam[i])) for b in rec.edge_batches for i in range(len(b))]
    assert got == [(c, t, k % 2) for k, (c, t) in enumerate(seq)], "every frame delivered, in file order"
    # each batch is a run of consecutive counters: a duplicate or a late frame starts a new one
    assert [(b.counter, len(b)) for b in rec.edge_batches] == [(65534, 3), (0, 1), (2, 1), (1, 1), (3, 1), (3, 2)]
    assert rec.problems == [] and rec.ignored_topics == {}


def test_survives_missing_engine_config(tmp_path):
    p = tmp_path / "m.mcap"
    write_raw(p, [("/bench/operating_point", {"mode": "motored", "speed_rpm": 1500.0}, 5),
                  ("/crank/edges", {"counter": 0, "ticks": [1, 2, 3]}, 6)])
    evs = list(iter_events(p))
    assert isinstance(evs[0], Problem) and evs[0].kind == "missing_config" and evs[0].severity == "warning"
    assert isinstance(evs[1], EngineConfig) and evs[1].to_dict() == default_engine().to_dict()
    rec = read_recording(p)
    assert not rec.engine_from_recording and rec.engine.engine.name == default_engine().engine.name
    assert [p.kind for p in rec.problems] == ["missing_config"]
    assert rec.operating_points[0].mode == "motored" and rec.edge_batches[0].ticks.tolist() == [1, 2, 3]
    assert rec.edge_batches[0].cam is None


def test_empty_recording_still_gives_the_engine(tmp_path):
    p = tmp_path / "e.mcap"
    write_raw(p, [])
    rec = read_recording(p)
    assert rec.complete and rec.engine.to_dict() == default_engine().to_dict()
    assert [p.kind for p in rec.problems] == ["missing_config"]


def test_survives_unknown_topics(tmp_path):
    p = tmp_path / "u.mcap"
    write_raw(p, [("/engine/config", {"engine": {"compression_ratio": 10.0}}, 0),
                  ("/camera/image", b"\x00\xff not json", 1),
                  ("/crank/edges", {"counter": 0, "ticks": [1, 2]}, 2),
                  ("/camera/image", b"{}", 3),
                  ("/crank/edges", {"counter": 2, "ticks": [3]}, 4)])
    rec = read_recording(p)
    assert [b.ticks.tolist() for b in rec.edge_batches] == [[1, 2], [3]]
    assert rec.ignored_topics == {"/camera/image": 2}
    assert [(q.kind, q.severity) for q in rec.problems] == [("unknown_topic", "info")]


def test_survives_malformed_json_in_one_message(tmp_path):
    p = tmp_path / "j.mcap"
    msgs = [("/engine/config", {}, 0)]
    msgs += [("/crank/edges", {"counter": i, "ticks": [i]}, 10 + i) for i in range(5)]
    msgs.insert(3, ("/crank/edges", b'{"counter": 2, "ticks": [2, ', 12))  # cut-off JSON
    write_raw(p, msgs)
    rec = read_recording(p)
    assert [b.counter for b in rec.edge_batches] == [0, 1, 2, 3, 4]
    (bad,) = rec.problems
    assert (bad.kind, bad.severity, bad.topic, bad.log_time_ns) == ("malformed_json", "error", "/crank/edges", 12)
    assert rec.skipped_messages == 1


@pytest.mark.parametrize("topic,payload,what", [
    ("/crank/edges", {"counter": 70000, "ticks": [1]}, "counter"),
    ("/crank/edges", {"counter": 1, "ticks": [1.5]}, "integers"),
    ("/crank/edges", {"counter": 1, "ticks": [True]}, "integers"),
    ("/crank/edges", {"counter": 1, "ticks": [-1]}, "32-bit"),
    ("/crank/edges", {"counter": 1, "ticks": [2**32]}, "32-bit"),
    ("/crank/edges", {"counter": 1, "ticks": [1, 2], "cam": [1]}, "cam"),
    ("/crank/edges", {"counter": 1, "ticks": [1], "cam": [2]}, "cam"),
    ("/crank/edges", [1, 2], "object"),
    ("/can/frames", {"id": 192, "extended": False, "data": "zz"}, "hex"),
    ("/can/frames", {"id": 192, "extended": 0, "data": "00"}, "extended"),
    ("/can/frames", {"id": 192, "extended": False, "data": "0001"}, "8 data bytes"),
    ("/can/frames", {"id": 4096, "extended": False, "data": "00"}, "id"),
    ("/bench/operating_point", {"mode": "flying"}, "mode"),
    ("/bench/operating_point", {"speed_rpm": "fast"}, "speed_rpm"),
    ("/bench/operating_point", b'{"speed_rpm": 1e400}', "finite"),
    ("/cylinder/2/pressure", {"cycle": 1, "angle_start_deg": 0, "step_deg": 0, "pressure_pa": [1]}, "step_deg"),
    ("/cylinder/2/pressure", {"cycle": 1, "angle_start_deg": 0, "step_deg": 1, "pressure_pa": ["x"]}, "pressure"),
    ("/cylinder/0/pressure", {"cycle": 1, "angle_start_deg": 0, "step_deg": 1, "pressure_pa": [1]}, "1-based"),
    ("/engine/config", {"engine": {"compression_ratio": 0.5}}, "compression_ratio"),
    ("/engine/config", {"engine": 7}, "engine"),
])
def test_schema_violations_are_reported_and_nothing_else_is_lost(tmp_path, topic, payload, what):
    p = tmp_path / "s.mcap"
    good = [("/bench/operating_point", {"mode": "fired", "speed_rpm": 2000.0}, 1),
            ("/crank/edges", {"counter": 10, "ticks": [5, 6]}, 3)]
    msgs = [good[0], (topic, payload, 2), good[1]]
    if topic != "/engine/config":
        msgs.insert(0, ("/engine/config", {}, 0))
    write_raw(p, msgs)
    rec = read_recording(p)
    errs = [q for q in rec.problems if q.severity == "error"]
    assert len(errs) == 1 and errs[0].kind == "schema" and errs[0].topic == topic and errs[0].log_time_ns == 2
    assert what in errs[0].message
    assert [o.speed_rpm for o in rec.operating_points] == [2000.0]
    assert [b.ticks.tolist() for b in rec.edge_batches] == [[5, 6]]
    assert rec.skipped_messages == 1


def test_nan_and_infinity_tokens_are_malformed_json(tmp_path):
    p = tmp_path / "n.mcap"
    write_raw(p, [("/engine/config", {}, 0), ("/bench/operating_point", b'{"speed_rpm": NaN}', 1)])
    assert [q.kind for q in read_recording(p).problems] == ["malformed_json"]


def test_engine_config_is_merged_on_the_defaults(tmp_path):
    p = tmp_path / "c.mcap"
    write_raw(p, [("/engine/config", {"engine": {"compression_ratio": 10.5, "cylinders": 4.0},
                                      "wheel": {"teeth": 36, "missing": 1}, "sensor": {},
                                      "future_table": {"x": 1}, "walls": {"piston_c": 200.0, "new_key": 3}}, 0)])
    rec = read_recording(p)
    d = default_engine()
    e = rec.engine
    assert rec.engine_from_recording
    assert (e.engine.compression_ratio, e.engine.cylinders, e.wheel.teeth, e.wheel.missing) == (10.5, 4, 36, 1)
    assert e.engine.bore_mm == d.engine.bore_mm and e.engine.name == d.engine.name  # absent -> project default
    assert e.walls.piston_c == 200.0 and e.walls.liner_c == d.walls.liner_c and e.sensor == d.sensor
    notes = sorted(q.message for q in rec.problems)
    assert notes == ["unknown key walls.new_key ignored", "unknown table 'future_table' ignored"]


def test_later_engine_config_applies_with_a_warning(tmp_path):
    p = tmp_path / "c2.mcap"
    write_raw(p, [("/crank/edges", {"counter": 0, "ticks": [1]}, 0),
                  ("/engine/config", {"engine": {"compression_ratio": 10.5}}, 1)])
    evs = [e for e in iter_events(p)]
    cfgs = [e for e in evs if isinstance(e, EngineConfig)]
    assert [c.engine.compression_ratio for c in cfgs] == [default_engine().engine.compression_ratio, 10.5]
    assert [q.kind for q in evs if isinstance(q, Problem)] == ["missing_config", "config_not_first"]


def test_other_profile_and_backwards_time_are_warnings(tmp_path):
    p = tmp_path / "o.mcap"
    write_raw(p, [("/engine/config", {}, 5), ("/crank/edges", {"counter": 0, "ticks": [1]}, 3)], profile="ros2")
    rec = read_recording(p)
    assert sorted(q.kind for q in rec.problems) == ["profile", "time_backwards"]
    assert len(rec.edge_batches) == 1


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"PK\x03\x04 this is a zip")
    with pytest.raises(RecordingFormatError, match="not an MCAP file"):
        read_recording(p)
    assert issubclass(RecordingFormatError, ValueError)


@pytest.mark.parametrize("n", [0, 3, 8])
def test_file_cut_inside_the_magic_or_just_after(tmp_path, n):
    p = tmp_path / "t.mcap"
    p.write_bytes(b"\x89MCAP0\r\n"[:n])
    rec = read_recording(p)
    assert rec.truncated and rec.message_count == 0 and rec.problems_of("truncated")
    assert rec.engine.to_dict() == default_engine().to_dict()


# ---------------------------------------------------------------------------------------- truncation


def _messages_in(chunk_record: bytes) -> int:
    n = 0
    try:
        for r in StreamReader(io.BytesIO(chunk_record), skip_magic=True).records:
            n += isinstance(r, McapMessage)
    except EndOfFile:
        pass
    return n


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_truncated_at_random_offsets_replays_up_to_the_last_complete_chunk(tmp_path, compression):
    full = tmp_path / "full.mcap"
    make_session(full, compression, n_edges=58 * 60, chunk_size=6000)
    data = full.read_bytes()
    chunks = _chunk_indexes(full)
    assert len(chunks) >= 8
    # reference: mcap's own stream reader, chunk by chunk, on the intact file
    per_chunk = [_messages_in(data[c.chunk_start_offset:c.chunk_start_offset + c.chunk_length]) for c in chunks]
    assert sum(per_chunk) == read_recording(full).message_count
    ref = data_events(full)
    rng = random.Random(1234 + len(compression))
    cuts = sorted({rng.randrange(0, len(data)) for _ in range(60)}
                  | {c.chunk_start_offset + d for c in chunks[:4] for d in (-1, 0, 1, c.chunk_length)})
    cut_file = tmp_path / "cut.mcap"
    for cut in cuts:
        cut_file.write_bytes(data[:cut])
        rd = RecordingReader(cut_file)
        evs = [e for e in rd if not isinstance(e, Problem)]  # never raises
        expected = sum(n for c, n in zip(chunks, per_chunk) if c.chunk_start_offset + c.chunk_length <= cut)
        assert rd.message_count >= expected, f"cut at {cut}: {rd.message_count} < {expected}"
        # what comes back is exactly the start of the intact recording (no damaged data)
        got = [sig(e) for e in evs if not isinstance(e, EngineConfig)]
        want = [sig(e) for e in ref if not isinstance(e, EngineConfig)]
        assert got == want[:len(got)], f"cut at {cut}"
        assert (cut >= len(data) - 9) or rd.truncated or rd.complete
        assert rd.progress().fraction_file <= 1.0


# ---------------------------------------------------------------------------------------- damage


def test_non_json_channel_is_reported_once_and_skipped(tmp_path):
    p = tmp_path / "pb.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile=PROFILE, library="t")
        pb = w.register_channel(topic="/crank/edges", message_encoding="protobuf", schema_id=0)
        js = w.register_channel(topic="/bench/operating_point", message_encoding="json", schema_id=0)
        for t in range(3):
            w.add_message(channel_id=pb, log_time=t, publish_time=t, data=b"\x08\x01")
        w.add_message(channel_id=js, log_time=5, publish_time=5, data=b'{"speed_rpm": 900}')
        w.finish()
    rec = read_recording(p)
    assert [q.kind for q in rec.errors] == ["encoding"] and rec.skipped_messages == 3
    assert [o.speed_rpm for o in rec.operating_points] == [900.0]


def test_both_crank_topics_are_delivered_with_a_warning(tmp_path):
    p = tmp_path / "both.mcap"
    write_raw(p, [("/engine/config", {}, 0), ("/crank/edges", {"counter": 0, "ticks": [1]}, 1),
                  ("/can/frames", {"id": 192, "extended": False, "data": encode_frame(2, 1, 0).hex()}, 2)])
    rec = read_recording(p)
    assert [q.kind for q in rec.problems] == ["two_crank_sources"]
    assert rec.ticks().tolist() == [1, 2] and rec.crank_sources == ["/crank/edges", "/can/frames"]


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_a_damaged_chunk_costs_only_its_own_messages(tmp_path, compression):
    full = tmp_path / "full.mcap"
    make_session(full, compression, n_edges=58 * 30, chunk_size=3000)
    chunks = _chunk_indexes(full)
    data = bytearray(full.read_bytes())
    k = 3
    c = chunks[k]
    per_chunk = [_messages_in(bytes(data[x.chunk_start_offset:x.chunk_start_offset + x.chunk_length])) for x in chunks]
    mid = c.chunk_start_offset + c.chunk_length // 2
    data[mid:mid + 4] = bytes(255 - b for b in data[mid:mid + 4])  # damage the chunk's data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rec = read_recording(bad)
    assert [q.kind for q in rec.errors] == ["corrupt_chunk"]
    assert rec.message_count == sum(per_chunk) - per_chunk[k]
    # the record header of the first chunk (which defines the channels) damaged as well: the
    # summary still knows the channels and where every chunk starts
    c0 = chunks[0].chunk_start_offset
    data[c0 + 1:c0 + 9] = b"\xff" * 8  # absurd record length
    bad.write_bytes(bytes(data))
    rec2 = read_recording(bad)
    assert rec2.message_count == sum(per_chunk) - per_chunk[k], "the index repairs the header"
    data[c0 + 9 + 40:c0 + 9 + 48] = b"\x00" * 8  # and now the chunk's data too
    bad.write_bytes(bytes(data))
    rec3 = read_recording(bad)
    assert rec3.message_count == sum(per_chunk) - per_chunk[k] - per_chunk[0]
    assert rec3.engine.engine.compression_ratio == default_engine().engine.compression_ratio  # config was in chunk 0
    assert rec3.problems_of("missing_config")
