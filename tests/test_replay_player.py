"""Player: same events as the reader, truth withheld by default, pacing at bench time, progress, stop."""
import threading

import numpy as np
import pytest

from monitor.acquisition.events import Problem
from monitor.engine.config import EngineConfig, default_engine
from monitor.signal.types import EdgeBatch, OperatingPoint
from replay import Player, RecordingError, RecordingWriter, TruthMessage, iter_events


@pytest.fixture
def rec_path(tmp_path):
    p = tmp_path / "p.mcap"
    with RecordingWriter(p, flush_interval_ns=1e8) as w:
        w.write_engine_config(default_engine(), 5_000_000_000)
        w.write_operating_point(OperatingPoint(speed_rpm=3000.0), 5_000_000_000)
        for i in range(50):  # 50 batches, 20 ms apart: 0.98 s of bench time
            w.write_edges(EdgeBatch((58 * i) % 65536, np.arange(58) + 58 * i, None, 5_000_000_000 + 20_000_000 * i))
            if i % 10 == 0:
                w.write_truth("state", {"i": i}, 5_000_000_000 + 20_000_000 * i)
    return p


class FakeClock:
    def __init__(self):
        self.t = 100.0
        self.sleeps = []

    def clock(self):
        return self.t

    def sleep(self, dt):
        self.sleeps.append(dt)
        self.t += dt


def test_fast_playback_gives_the_reader_events_without_truth(rec_path):
    evs = list(Player(rec_path))
    ref = [e for e in iter_events(rec_path) if not isinstance(e, TruthMessage)]
    assert len(evs) == len(ref) == 52
    assert isinstance(evs[0], EngineConfig) and isinstance(evs[1], OperatingPoint)
    assert [e.counter for e in evs if isinstance(e, EdgeBatch)] == [e.counter for e in ref if isinstance(e, EdgeBatch)]
    assert not any(isinstance(e, TruthMessage) for e in evs)
    assert sum(isinstance(e, TruthMessage) for e in Player(rec_path, include_truth=True)) == 5


@pytest.mark.parametrize("speed", [1.0, 4.0])
def test_realtime_pacing_follows_log_time(rec_path, speed):
    fc = FakeClock()
    player = Player(rec_path, realtime=True, speed=speed, clock=fc.clock, sleep=fc.sleep)
    seen = []
    for ev in player:
        if isinstance(ev, EdgeBatch):
            seen.append((fc.t, ev.log_time_ns))
    # each batch is delivered (log_time - first log_time) / speed after the first one
    t0, l0 = 100.0, 5_000_000_000
    for t, lt in seen:
        assert t == pytest.approx(t0 + (lt - l0) / 1e9 / speed, abs=1e-9)
    assert sum(fc.sleeps) == pytest.approx(0.98 / speed)


def test_realtime_does_not_sleep_when_the_consumer_is_slow(rec_path):
    fc = FakeClock()
    player = Player(rec_path, realtime=True, clock=fc.clock, sleep=fc.sleep)
    for _ev in player:
        fc.t += 1.0  # the consumer takes 1 s per event, far behind bench time
    assert fc.sleeps == []


def test_progress_and_run_callback(rec_path):
    player = Player(rec_path)
    assert player.progress.fraction_file == 0.0 and player.progress.total_bytes == rec_path.stat().st_size
    fractions = []
    stats = player.run(lambda ev: fractions.append((player.progress.fraction_file, player.progress.fraction_time)))
    f_file = [f for f, _ in fractions]
    f_time = [t for _, t in fractions]
    assert f_file == sorted(f_file) and 0 < f_file[0] and f_file[-1] < 1.0  # the last chunk was being read
    assert player.progress.fraction_file == 1.0  # and the scan ended at the data end
    assert f_time[-1] == pytest.approx(1.0) and f_time == sorted(f_time)
    assert stats.events == 52 and not stats.stopped and stats.log_span_ns == 980_000_000


def test_stop_from_the_consumer_and_from_another_thread(rec_path):
    player = Player(rec_path)
    n = 0
    for _ev in player:
        n += 1
        if n == 10:
            player.stop()
    assert n == 10 and player.stopped

    # a realtime player blocked in its wait wakes up on stop()
    p2 = Player(rec_path, realtime=True, speed=0.01)  # 0.98 s of bench time would take 98 s
    threading.Timer(0.2, p2.stop).start()
    stats = p2.run(lambda ev: None)
    assert stats.stopped and stats.wall_s < 10 and stats.events < 52


def test_problems_come_through_like_the_live_source(tmp_path):
    from mcap.writer import Writer

    p = tmp_path / "bad.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="crank-monitor/1", library="t")
        ch = w.register_channel(topic="/crank/edges", message_encoding="json", schema_id=0)
        w.add_message(channel_id=ch, log_time=1, publish_time=1, data=b"{oops")
        w.add_message(channel_id=ch, log_time=2, publish_time=2, data=b'{"counter": 0, "ticks": [7]}')
        w.finish()
    evs = list(Player(p))
    kinds = [e.kind if isinstance(e, Problem) else type(e).__name__ for e in evs]
    assert kinds == ["malformed_json", "missing_config", "EngineConfig", "EdgeBatch"]


@pytest.mark.parametrize("speed", [0, -1, float("inf"), float("nan")])
def test_bad_speed(rec_path, speed):
    with pytest.raises(RecordingError, match="speed"):
        Player(rec_path, realtime=True, speed=speed)
