"""``monitor replay`` and ``monitor live`` end to end (in-process CLI, python-can virtual bus)."""
from __future__ import annotations

import _thread
import itertools
import json
import signal
import threading

import numpy as np
import pytest

from monitor.cli import main
from test_node_session import Phase, make_session, write_session

_chan = itertools.count()


@pytest.fixture(scope="module")
def cranking_session(engine, tmp_path_factory):
    """One 20-cycle cranking block (CR 9.0, 9.2 declared), at a speed whose cycle is not a
    whole number of timer ticks."""
    s = make_session(engine, [Phase("cranking", 22, 251.3)], compression_ratio_true=9.0, seed=3)
    return write_session(tmp_path_factory.mktemp("cmd") / "crank.mcap", s)


def test_replay_command_headless_log_and_table(cranking_session, tmp_path, capsys):
    from monitor.sinks.headless import read_rows

    log = tmp_path / "log"
    js = tmp_path / "summary.json"
    rc = main(["replay", str(cranking_session.path), "--headless", "--log", str(log), "--no-progress",
               "--summary-json", str(js)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "crank-monitor run summary" in out and "compression ratio 9.0" in out
    assert "1 ok, 0 failed, 0 merged, 0 skipped" in out
    rows = read_rows(log)
    assert len(rows) == 1 and rows[0]["mode"] == "cranking" and abs(rows[0]["compression_ratio"] - 9.0) < 1e-3
    for name in ("events.jsonl", "blocks.parquet", "summary.json", "summary.txt"):
        assert (log / name).exists(), name
    s = json.loads(js.read_text())
    assert s["results"]["ok"] == 1 and s["blocks_unaccounted"] == 0 and s["recording"] == str(cranking_session.path)
    # the log refuses to be overwritten silently
    rc = main(["replay", str(cranking_session.path), "--headless", "--log", str(log), "--no-progress"])
    assert rc == 2 and "already holds a log" in capsys.readouterr().err


def test_replay_command_errors_are_clear(tmp_path, capsys, cranking_session):
    assert main(["replay", str(tmp_path / "nope.mcap"), "--no-progress"]) == 2
    assert "no such recording" in capsys.readouterr().err
    assert main(["replay", str(cranking_session.path), "--headless", "--no-progress"]) == 2
    assert "--headless needs --log" in capsys.readouterr().err
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert main(["replay", str(bad), "--no-progress"]) == 2
    assert "error" in capsys.readouterr().err


def test_live_command_records_and_closes_cleanly_on_ctrl_c(cranking_session, tmp_path, capsys):
    """``monitor live`` on a virtual bus while a thread sends the session; Ctrl-C (an
    interrupt of the main thread) ends it: exit code 130 (interrupted, as every command; issue 19), the recording is complete (summary
    and footer) and holds every frame sent, with the engine and the operating point given
    on the command line, and it replays to the same edges."""
    import can

    from monitor.acquisition.can_source import start_sender_thread
    from replay.reader import RecordingReader, read_recording

    ch = f"h9-live-{next(_chan)}"
    rec = tmp_path / "live.mcap"
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    batches = cranking_session.batches
    done = threading.Event()

    def send_then_interrupt():
        # wait until the command listens (it prints a line), then send, then press Ctrl-C
        for _ in range(200):
            if started.is_set():
                break
            threading.Event().wait(0.05)
        start_sender_thread(tx, batches).join(20)
        threading.Event().wait(1.0)
        done.set()
        _thread.interrupt_main()

    started = threading.Event()
    import monitor.acquisition.can_source as cs

    orig_start = cs.CanEdgeSource.start

    def start(self):
        out = orig_start(self)
        started.set()
        return out

    cs.CanEdgeSource.start = start
    # the Ctrl-C of an interactive command-line process: Python's own SIGINT handler. Under
    # `.ci/run` started in the background the test process had none (SIGINT inherited as
    # ignored: a Python started that way reports SIG_IGN), the simulated interrupt did nothing and the session ran its
    # 60 s out (measured three times, once with the interrupt repeated every 3 s).
    found_handler = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    th = threading.Thread(target=send_then_interrupt, daemon=True)
    th.start()
    try:
        rc = main(["live", "--interface", "virtual", "--channel", ch, "--record", str(rec), "--duration", "60",
                   "--mode", "cranking", "--no-progress", "--headless", "--log", str(tmp_path / "log")])
    finally:
        cs.CanEdgeSource.start = orig_start
        signal.signal(signal.SIGINT, found_handler)
        tx.shutdown()
    th.join(5)
    assert done.is_set()
    assert rc == 130
    err = capsys.readouterr()
    assert "recorded" in err.err and "crank-monitor run summary" in err.out
    rd = RecordingReader(rec)
    evs = list(rd)
    assert rd.complete, "summary and footer written"
    r = read_recording(rec, can_batch_edges=58)
    assert r.engine_from_recording and [o.mode for o in r.operating_points] == ["cranking"]
    sent = np.concatenate([b.ticks for b in batches])
    assert np.array_equal(r.ticks(), sent)
    assert not [p for p in r.problems if p.severity == "error"] and evs
    s = json.loads((tmp_path / "log" / "summary.json").read_text())
    assert s["run"]["interrupted"] is True and s["run"]["recorded_frames"] == sent.size


def test_replay_command_saves_a_rerun_recording_and_a_log(cranking_session, tmp_path, capsys):
    """``--save FILE.rrd`` together with ``--log DIR``: both sinks get the run (MultiSink)."""
    pytest.importorskip("rerun")
    rrd = tmp_path / "run.rrd"
    rc = main(["replay", str(cranking_session.path), "--save", str(rrd), "--log", str(tmp_path / "log"),
               "--no-progress", "--speed-trace"])
    assert rc == 0, capsys.readouterr().err
    assert rrd.stat().st_size > 1000
    assert (tmp_path / "log" / "blocks.jsonl").read_text().count("\n") == 1
    assert (tmp_path / "log" / "speed_trace.i8f8").stat().st_size > 16 * 1000
