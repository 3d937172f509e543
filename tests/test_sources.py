"""The one abstract source (``monitor.acquisition.events.Source``): every adapter conforms,
the node consumes any of them, and closing a source part-way releases what it holds."""
from __future__ import annotations

import numpy as np

from monitor.acquisition.can_source import CanEdgeSource
from monitor.acquisition.events import Source, TruthMessage
from monitor.acquisition.testsignal import constant_speed_batches
from monitor.engine.config import default_engine
from monitor.signal.types import EdgeBatch, OperatingPoint
from replay.reader import RecordingReader
from replay.writer import RecordingWriter


def _write(path, n_edges=2000):
    cfg = default_engine()
    with RecordingWriter(path) as w:
        w.write_engine_config(cfg, log_time_ns=0)
        w.write_operating_point(OperatingPoint(mode="motored", speed_rpm=1500.0), log_time_ns=0)
        t = 0
        for b in constant_speed_batches(n_edges, speed_rpm=1500.0):
            w.write_edges(b)
            t = b.log_time_ns
        w.write_truth("note", {"x": 1}, log_time_ns=t)
    return cfg


def test_adapters_are_sources(tmp_path):
    _write(tmp_path / "r.mcap")
    assert isinstance(RecordingReader(tmp_path / "r.mcap"), Source)
    assert isinstance(CanEdgeSource("virtual", "src-test"), Source)  # not started: no bus opened
    assert isinstance([OperatingPoint(mode="fired")], Source) is False  # a list has no close()


def test_recording_reader_closed_part_way_releases_its_file(tmp_path):
    _write(tmp_path / "r.mcap")
    with RecordingReader(tmp_path / "r.mcap") as src:
        it = iter(src)
        first = next(it)
        assert first.engine.name
        assert next(it).mode == "motored"
    # the generator is closed with the file: nothing more comes
    assert list(it) == []
    src.close()  # twice is fine


def test_truth_messages_are_flagged_events(tmp_path):
    _write(tmp_path / "r.mcap")
    evs = list(RecordingReader(tmp_path / "r.mcap"))
    truth = [e for e in evs if isinstance(e, TruthMessage)]
    assert len(truth) == 1 and truth[0].subtopic == "note" and truth[0].is_truth
    edges = sum(e.ticks.size for e in evs if isinstance(e, EdgeBatch))
    assert edges == 2000 and np.all([isinstance(e, EdgeBatch) for e in evs[2:-1]])
