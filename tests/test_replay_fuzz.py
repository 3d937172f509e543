"""Fuzz the recording reader: arbitrary bytes never crash it, damage never costs valid messages.

Properties (hypothesis):
* any byte string: ``read_recording`` returns, or raises ``RecordingFormatError`` exactly when the
  file does not start with (a prefix of) the MCAP magic;
* a valid recording with bytes overwritten inside one chunk: every message of every other
  chunk is still delivered (channels come from the summary if the damaged chunk defined them),
  and nothing that was not in the original is delivered (chunk CRCs catch damaged data);
* bytes overwritten anywhere (summary and footer included): never a crash, never invented data;
* valid messages mixed with malformed ones: every valid one delivered in order, one error each
  for the others.
"""
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from monitor.acquisition.events import Problem
from monitor.engine.config import EngineConfig
from monitor.signal.types import EdgeBatch, OperatingPoint
from replay import RecordingFormatError, RecordingWriter, read_recording
from replay.format import MAGIC

FUZZ = settings(max_examples=60, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _edges_sig(rec):
    return [(b.counter, tuple(b.ticks.tolist())) for b in rec.edge_batches]


@pytest.fixture(scope="module", params=["zstd", "lz4", "none"])
def valid_file(request, tmp_path_factory):
    p = tmp_path_factory.mktemp("fuzz") / f"valid-{request.param}.mcap"
    rng = np.random.default_rng(7)
    with RecordingWriter(p, compression=request.param, chunk_size=1500) as w:
        w.write_engine_config({"engine": {"compression_ratio": 9.3}}, 0)
        w.write_operating_point(OperatingPoint(speed_rpm=3000.0), 0)
        for i in range(60):
            w.write_edges(EdgeBatch(i * 20, rng.integers(0, 2**32, 20), None, 1000 * (i + 1)))
    data = p.read_bytes()
    with open(p, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    ref = read_recording(p)
    assert ref.problems == [] and len(ref.edge_batches) == 60 and len(chunks) >= 10
    by_chunk = []  # edge signatures per chunk, via the official reader's per-chunk time ranges
    sigs = _edges_sig(ref)
    times = [b.log_time_ns for b in ref.edge_batches]
    for c in chunks:
        by_chunk.append({s for s, t in zip(sigs, times) if c.message_start_time <= t <= c.message_end_time})
    assert sum(len(s) for s in by_chunk) == 60, "edge log times are distinct, so chunks partition them"
    return p, data, chunks, by_chunk, set(sigs)


def _read_bytes(tmp_path, data):
    p = tmp_path / "f.mcap"
    p.write_bytes(data)
    return read_recording(p)


@FUZZ
@given(st.binary(max_size=3000))
def test_arbitrary_bytes_never_crash(tmp_path, data):
    try:
        rec = _read_bytes(tmp_path, data)
    except RecordingFormatError:
        assert not MAGIC.startswith(data[:8])
        return
    assert MAGIC.startswith(data[:8])
    assert isinstance(rec.engine, EngineConfig)


@FUZZ
@given(st.binary(max_size=3000))
def test_arbitrary_bytes_after_the_magic_never_crash(tmp_path, data):
    rec = _read_bytes(tmp_path, MAGIC + data)
    assert isinstance(rec.engine, EngineConfig) and all(isinstance(p, Problem) for p in rec.problems)


@FUZZ
@given(st.data())
def test_damage_inside_one_chunk_costs_only_that_chunk(tmp_path, valid_file, data):
    p, orig, chunks, by_chunk, all_sigs = valid_file
    k = data.draw(st.integers(0, len(chunks) - 1), label="chunk")
    c = chunks[k]
    buf = bytearray(orig)
    for _ in range(data.draw(st.integers(1, 6), label="n_bytes")):
        pos = data.draw(st.integers(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length - 1))
        buf[pos] = data.draw(st.integers(0, 255))
    rec = _read_bytes(tmp_path, bytes(buf))
    got = set(_edges_sig(rec))
    must = set().union(*(s for i, s in enumerate(by_chunk) if i != k))
    assert must <= got, f"lost {len(must - got)} edge batches outside the damaged chunk {k}"
    assert got <= all_sigs, "damaged data was delivered"


@FUZZ
@given(st.data())
def test_damage_anywhere_never_crashes_nor_invents_data(tmp_path, valid_file, data):
    p, orig, chunks, by_chunk, all_sigs = valid_file
    buf = bytearray(orig)
    for _ in range(data.draw(st.integers(1, 10), label="n_bytes")):
        pos = data.draw(st.integers(8, len(buf) - 1))
        buf[pos] = data.draw(st.integers(0, 255))
    cut = data.draw(st.one_of(st.none(), st.integers(8, len(buf))), label="cut")
    rec = _read_bytes(tmp_path, bytes(buf if cut is None else buf[:cut]))
    assert set(_edges_sig(rec)) <= all_sigs


_valid_edges = st.builds(lambda c, t: ("edges", {"counter": c, "ticks": t}),
                         st.integers(0, 65535), st.lists(st.integers(0, 2**32 - 1), max_size=8))
_valid_op = st.builds(lambda r: ("op", {"mode": "motored", "speed_rpm": r}),
                      st.floats(0, 8000, allow_nan=False))


def _not_an_edge_batch(b: bytes) -> bool:
    try:
        obj = json.loads(b)
    except Exception:  # noqa: BLE001
        return True
    return not (isinstance(obj, dict) and "ticks" in obj)


_malformed = st.one_of(
    st.binary(max_size=40).filter(_not_an_edge_batch).map(lambda b: ("bad", b)),
    _valid_edges.map(lambda x: ("bad", json.dumps(x[1]).encode()[:-1])),  # cut-off JSON
    st.sampled_from([{"counter": "1", "ticks": []}, {"counter": 1, "ticks": "1,2"}, {"ticks": [1]},
                     {"counter": 1, "ticks": [1, None]}, [1], "x", None, 3.5,
                     {"counter": 1, "ticks": [1], "cam": [0, 1]}]).map(lambda o: ("bad", json.dumps(o).encode())),
)


def write_raw_messages(path, msgs, compression):
    """Messages written with the plain mcap writer (ours refuses malformed payloads)."""
    from mcap.writer import CompressionType, Writer

    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
    with open(path, "wb") as f:
        w = Writer(f, compression=comp, chunk_size=300)
        w.start(profile="crank-monitor/1", library="fuzz")
        sid = w.register_schema(name="any", encoding="jsonschema", data=b"{}")
        chans = {}
        for t, (topic, data) in enumerate(msgs):
            if topic not in chans:
                chans[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            w.add_message(channel_id=chans[topic], log_time=t, publish_time=t, data=data)
        w.finish()


@FUZZ
@given(st.lists(st.one_of(_valid_edges, _valid_op, _malformed), max_size=40),
       st.sampled_from(["zstd", "lz4", "none"]))
def test_malformed_messages_never_drop_valid_ones(tmp_path, items, compression):
    msgs = [("/engine/config", b"{}")]
    for kind, obj in items:
        if kind == "edges":
            msgs.append(("/crank/edges", json.dumps(obj).encode()))
        elif kind == "op":
            msgs.append(("/bench/operating_point", json.dumps(obj).encode()))
        else:
            msgs.append(("/crank/edges", obj))
    p = tmp_path / "m.mcap"
    write_raw_messages(p, msgs, compression)
    rec = read_recording(p)
    want_edges = [(o["counter"], tuple(o["ticks"])) for k, o in items if k == "edges"]
    want_ops = [o["speed_rpm"] for k, o in items if k == "op"]
    assert _edges_sig(rec) == want_edges
    assert [op.speed_rpm for op in rec.operating_points] == want_ops
    bad = [i + 1 for i, (k, _) in enumerate(items) if k == "bad"]  # +1: the config is message 0
    errs = [q for q in rec.problems if q.severity == "error"]
    assert sorted(q.log_time_ns for q in errs) == bad
    assert all(q.kind in ("malformed_json", "schema") and q.topic == "/crank/edges" for q in errs)
    assert rec.skipped_messages == len(bad) and rec.complete
