"""MCAP recording throughput: our writer/reader vs the plain mcap writer/reader with json.

Two workloads: ``/crank/edges`` batches of 58 edges (one revolution of a 60-2 wheel) and
``/can/frames`` (one CrankEdge frame per message, decoded back into edge batches by our
reader). The baseline does the minimum with the same library: ``mcap.writer.Writer`` +
``json.dumps`` of the same payload, and ``NonSeekingReader.iter_messages(log_time_order=False)``
+ ``json.loads``. Our side adds validation, schema bookkeeping, EdgeBatch construction and
frame decoding. Also: CrankEdge decoding with cantools vs struct vs numpy.
Figures: medians over repeats after one warm-up; ``ratio`` = ours / baseline throughput.
"""
from __future__ import annotations

import json
import os
import tempfile

import numpy as np
from benchmarks._timing import median_time




def _edges_workload(tmp: str, n_batches: int, repeats: int) -> dict:
    from mcap.reader import NonSeekingReader
    from mcap.writer import CompressionType, Writer

    from monitor.acquisition.testsignal import constant_speed_batches
    from replay.reader import iter_events
    from replay.writer import RecordingWriter
    from monitor.signal.types import EdgeBatch

    batches = constant_speed_batches(58 * n_batches, 58, start_ticks=2**32 - 10**9)
    ours_p, base_p = os.path.join(tmp, "ours.mcap"), os.path.join(tmp, "base.mcap")

    def write_ours():
        with RecordingWriter(ours_p) as w:
            for b in batches:
                w.write_edges(b)

    def write_base():
        with open(base_p, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="crank-monitor/1", library="baseline")
            sid = w.register_schema(name="edges", encoding="jsonschema", data=b"{}")
            ch = w.register_channel(topic="/crank/edges", message_encoding="json", schema_id=sid)
            for b in batches:
                payload = {"counter": b.counter, "ticks": b.ticks.tolist(), "cam": b.cam.tolist()}
                w.add_message(channel_id=ch, log_time=b.log_time_ns, publish_time=b.log_time_ns,
                              data=json.dumps(payload).encode())
            w.finish()

    def read_ours():
        n = 0
        for ev in iter_events(ours_p):
            if isinstance(ev, EdgeBatch):
                n += len(ev)
        assert n == 58 * n_batches

    def read_base():
        n = 0
        with open(base_p, "rb") as f:
            for _s, _c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += len(json.loads(m.data)["ticks"])
        assert n == 58 * n_batches

    out = {"messages": n_batches, "edges": 58 * n_batches}
    for name, ours, base in (("write", write_ours, write_base), ("read", read_ours, read_base)):
        t_o, t_b = _median_time(ours, repeats), _median_time(base, repeats)
        out[name] = {"ours_s": t_o, "baseline_s": t_b,
                     "ours_msg_per_s": n_batches / t_o, "baseline_msg_per_s": n_batches / t_b,
                     "ours_edges_per_s": 58 * n_batches / t_o, "baseline_edges_per_s": 58 * n_batches / t_b,
                     "ratio": t_b / t_o}
    out["file_bytes"] = {"ours": os.path.getsize(ours_p), "baseline": os.path.getsize(base_p)}
    return out


def _can_workload(tmp: str, n_frames: int, repeats: int) -> dict:
    from mcap.reader import NonSeekingReader
    from mcap.writer import CompressionType, Writer

    from monitor.acquisition.frames import CRANK_EDGE_ID, encode_edges
    from monitor.acquisition.testsignal import constant_speed_ticks
    from monitor.signal.types import EdgeBatch
    from replay.reader import iter_events
    from replay.writer import RecordingWriter

    ticks, cam, t_ns = constant_speed_ticks(n_frames, start_ticks=2**32 - 10**9)
    buf = encode_edges(ticks, 0, cam)
    frames = [buf[i:i + 8] for i in range(0, len(buf), 8)]
    times = t_ns.tolist()
    ours_p, base_p = os.path.join(tmp, "ours_can.mcap"), os.path.join(tmp, "base_can.mcap")

    def write_ours():
        with RecordingWriter(ours_p) as w:
            for fr, t in zip(frames, times):
                w.write_can_frame(fr, t)

    def write_base():
        with open(base_p, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="crank-monitor/1", library="baseline")
            sid = w.register_schema(name="frame", encoding="jsonschema", data=b"{}")
            ch = w.register_channel(topic="/can/frames", message_encoding="json", schema_id=sid)
            for fr, t in zip(frames, times):
                w.add_message(channel_id=ch, log_time=t, publish_time=t, data=json.dumps(
                    {"id": CRANK_EDGE_ID, "extended": False, "data": fr.hex()}).encode())
            w.finish()

    def read_ours():
        n = 0
        for ev in iter_events(ours_p, can_batch_edges=58):
            if isinstance(ev, EdgeBatch):
                n += len(ev)
        assert n == n_frames

    def read_base():
        n = 0
        with open(base_p, "rb") as f:
            for _s, _c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                json.loads(m.data)
                n += 1
        assert n == n_frames

    out = {"messages": n_frames, "edges": n_frames}
    for name, ours, base in (("write", write_ours, write_base), ("read", read_ours, read_base)):
        t_o, t_b = _median_time(ours, repeats), _median_time(base, repeats)
        out[name] = {"ours_s": t_o, "baseline_s": t_b, "ours_msg_per_s": n_frames / t_o,
                     "baseline_msg_per_s": n_frames / t_b, "ours_edges_per_s": n_frames / t_o,
                     "baseline_edges_per_s": n_frames / t_b, "ratio": t_b / t_o}
    out["file_bytes"] = {"ours": os.path.getsize(ours_p), "baseline": os.path.getsize(base_p)}
    return out


def _decode_workload(n_frames: int, repeats: int) -> dict:
    from monitor.acquisition.frames import crank_edge_message, decode_frame, decode_frames, encode_edges

    rng = np.random.default_rng(0)
    buf = encode_edges(rng.integers(0, 2**32, n_frames), 0, rng.integers(0, 2, n_frames))
    frames = [buf[i:i + 8] for i in range(0, len(buf), 8)]
    msg = crank_edge_message()
    t_c = _median_time(lambda: [msg.decode(f, decode_choices=False, scaling=False) for f in frames], repeats)
    t_s = _median_time(lambda: [decode_frame(f) for f in frames], repeats)
    t_n = _median_time(lambda: decode_frames(b"".join(frames)), repeats)
    return {"frames": n_frames, "cantools_frames_per_s": n_frames / t_c, "struct_frames_per_s": n_frames / t_s,
            "numpy_frames_per_s": n_frames / t_n, "ratio_struct": t_c / t_s, "ratio_numpy": t_c / t_n,
            "baseline": "cantools Message.decode"}


def _median_time(fn, repeats: int, warm: int = 1) -> float:
    return median_time(fn, repeats, warm)


def run(quick: bool = False) -> dict:
    repeats = 3 if quick else 5
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        edges = _edges_workload(tmp, 500 if quick else 3000, repeats)
        can = _can_workload(tmp, 5000 if quick else 30000, repeats)
    dec = _decode_workload(5000 if quick else 50000, repeats)
    return {"crank_edges": edges, "can_frames": can, "frame_decode": dec, "compression": "zstd",
            "baseline": "mcap Writer/NonSeekingReader + json, same payloads"}


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(run(quick=True), indent=2))
