"""Issue 19, item 7: SIGTERM and SIGHUP during ``replay --headless --log D`` finish the log
(summary and Parquet) as SIGINT does; exit 143 / 129 / 130.

The replay runs in a subprocess, paced (``--realtime --speed 0.5``, about 44 s for the
shipped 22 s recording) so that it is still running when the first block is logged; the
signal goes once ``blocks.jsonl`` holds a row (polled, bounded at 120 s), so nothing
depends on timing."""
from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
RECORDING = ROOT / "recordings" / "m202_2000rpm_part.mcap"


def _default_signals() -> None:
    # a test run started in the background or under nohup may hand SIGINT / SIGHUP down as
    # ignored; the command (rightly) keeps an ignored signal ignored, so restore the defaults
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_DFL)


def _wait_for(pred, proc, timeout_s=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if pred():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def _interrupt(proc, sig, ready) -> tuple[str, str]:
    """Send ``sig`` once ``ready(proc)`` returned (the stderr text it read), then collect the
    output (stdout, stderr); the process is killed if anything fails on the way."""
    try:
        pre = ready(proc)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
        return out, pre + err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130)])
def test_signal_during_headless_replay_finishes_the_log(tmp_path, sig, code):
    log = tmp_path / "log"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cli = "import sys; from monitor.cli import main; sys.exit(main())"
    proc = subprocess.Popen([sys.executable, "-c", cli, "replay", str(RECORDING), "--realtime", "--speed", "0.5",
                             "--cycles-per-block", "2", "--headless", "--log", str(log), "--no-progress",
                             "--diagnose-every", "0"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_signals)
    rows = log / "blocks.jsonl"

    def logged_a_block(p) -> str:
        if not _wait_for(lambda: rows.exists() and rows.stat().st_size > 0, p):
            _, err = p.communicate(timeout=60)
            pytest.fail(f"the replay logged no block before it ended (rc {p.returncode}): {err[-2000:]}")
        return ""
    _, err = _interrupt(proc, sig, logged_a_block)
    assert proc.returncode == code, err[-2000:]
    assert "Traceback" not in err
    assert f"interrupted ({signal.Signals(sig).name})" in err
    for name in ("summary.json", "summary.txt", "blocks.parquet", "summary.parquet"):
        assert (log / name).exists(), name
    run = json.loads((log / "summary.json").read_text())["run"]
    assert run["interrupted"] is True and run["interrupted_by"] == signal.Signals(sig).name
    import pyarrow.parquet as pq

    assert pq.read_table(log / "blocks.parquet").num_rows >= 1


def test_ignored_sighup_stays_ignored():
    """``nohup monitor ...``: a SIGHUP inherited as ignored is not turned into a shutdown."""
    from monitor.cli import shutdown_signals

    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with shutdown_signals():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_IGN, signal.SIG_DFL)
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, old)


def test_sigterm_in_process_becomes_an_interrupt_once():
    from monitor.cli import Interrupted, shutdown_signals
    from monitor.commands import interrupt_exit_code

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Interrupted) as ei:
        with shutdown_signals():
            signal.raise_signal(signal.SIGTERM)
            for _ in range(1000):  # the handler runs between bytecodes
                time.sleep(0.001)
    assert interrupt_exit_code(ei.value) == 143
    assert signal.getsignal(signal.SIGTERM) is before
    assert interrupt_exit_code(KeyboardInterrupt()) == 130


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_live_interrupted_exits_like_every_command(tmp_path, sig, code):
    """``monitor live`` ended by Ctrl-C exited 0 (SIGTERM 143): now 130 / 143, the convention
    of docs/bad-input.md; the recording and the log are finished first. python-can's virtual
    bus (no kernel CAN here); the signal goes once the command says it listens."""
    rec, log = tmp_path / "live.mcap", tmp_path / "log"
    cli = "import sys; from monitor.cli import main; sys.exit(main())"
    proc = subprocess.Popen([sys.executable, "-c", cli, "live", "--interface", "virtual", "--channel",
                             f"h1-live-{os.getpid()}-{code}", "--record", str(rec), "--duration", "600",
                             "--mode", "fired", "--no-progress", "--headless", "--log", str(log)],
                            cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals)
    def listening(p) -> str:
        lines = []
        for line in p.stderr:  # blocks until the command prints or ends; no clock involved
            lines.append(line)
            if "listening on virtual" in line:
                break
        assert p.poll() is None, "".join(lines)
        return "".join(lines)
    _, err = _interrupt(proc, sig, listening)
    assert proc.returncode == code, err[-2000:]
    assert "Traceback" not in err
    from replay.reader import RecordingReader

    rd = RecordingReader(rec)
    list(rd)
    assert rd.complete, "the recording is closed (summary and footer)"
    run = json.loads((log / "summary.json").read_text())["run"]
    assert run["interrupted"] is True and run["interrupted_by"] == signal.Signals(sig).name


def test_live_without_a_result_exits_1(tmp_path, capsys):
    """A live session that ran out (--idle-timeout) without a single frame is valid input
    without a result: 1, as ``replay`` of such a recording (it exited 0)."""
    from monitor.cli import main

    rc = main(["live", "--interface", "virtual", "--channel", f"h1-noframes-{os.getpid()}", "--idle-timeout", "0.3",
               "--no-progress", "--headless", "--log", str(tmp_path / "log")])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "monitor live: no result: no block was identified (0 blocks from the signal chain, 0 edges received)" in err
    assert (tmp_path / "log" / "summary.json").exists()


def test_sigkill_during_headless_replay_leaves_whole_json_lines(tmp_path):
    """SIGKILL cannot be handled: no summary, but every row already in ``blocks.jsonl`` is a
    whole JSON line (rows are written line by line and flushed), so nothing accepted is lost."""
    log = tmp_path / "log"
    cli = "import sys; from monitor.cli import main; sys.exit(main())"
    proc = subprocess.Popen([sys.executable, "-c", cli, "replay", str(RECORDING), "--realtime", "--speed", "0.5",
                             "--cycles-per-block", "2", "--headless", "--log", str(log), "--no-progress",
                             "--diagnose-every", "0"],
                            cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals)
    rows = log / "blocks.jsonl"

    def logged_two_blocks(p) -> str:
        if not _wait_for(lambda: rows.exists() and rows.read_bytes().count(b"\n") >= 2, p):
            _, err = p.communicate(timeout=60)
            pytest.fail(f"the replay logged fewer than 2 blocks before it ended (rc {p.returncode}): {err[-2000:]}")
        return ""
    _interrupt(proc, signal.SIGKILL, logged_two_blocks)
    assert proc.returncode == -signal.SIGKILL
    text = rows.read_text()
    assert text.endswith("\n"), "the last row is whole"
    parsed = [json.loads(line) for line in text.splitlines()]
    assert len(parsed) >= 2
    assert not (log / "summary.json").exists()


def test_batch_interrupted_then_resumed_analyses_only_the_rest(tmp_path):
    """``monitor batch`` stopped by SIGINT after its first recording: exit 130, the finished
    record kept; the same command again analyses only the recordings left (the first is up
    to date), and its table has every recording once."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("a", "b", "c"):
        (src / f"{name}.mcap").write_bytes(RECORDING.read_bytes())
    out = tmp_path / "out"
    cli = "import sys; from monitor.cli import main; sys.exit(main())"
    args = [sys.executable, "-c", cli, "batch", str(src), "--out", str(out), "--scheduler", "sequential",
            "--no-diagnose", "--no-plots", "--no-progress"]
    proc = subprocess.Popen(args, cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals)
    records = out / "records"

    def one_record(p) -> str:
        if not _wait_for(lambda: records.is_dir() and len(list(records.glob("*.json"))) >= 1, p, timeout_s=300):
            _, err = p.communicate(timeout=60)
            pytest.fail(f"the batch wrote no record before it ended (rc {p.returncode}): {err[-2000:]}")
        return ""
    _, err = _interrupt(proc, signal.SIGINT, one_record)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    done = sorted(p.name for p in records.glob("*.json"))
    assert 1 <= len(done) < 3, done
    for p in records.glob("*.json"):
        json.loads(p.read_text())
    again = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"{len(done)} up to date" in again.stdout, again.stdout
    assert f"{3 - len(done)} analysed" in again.stdout, again.stdout
    assert len(list(records.glob("*.json"))) == 3
