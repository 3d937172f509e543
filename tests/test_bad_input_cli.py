"""Issue 19, items 1 (bench flags), 6, 8 and 11: bad values on the command line give one line
on stderr naming the flag and exit 2, before any work; existing outputs are not replaced
without ``--overwrite``; one missing path does not abort a batch.

Everything here is argument checking or a tiny bench (0.05 s of engine time); a hypothesis
fuzz test drives the bench and simulate number flags through the argparse parser only."""
from __future__ import annotations

import contextlib
import io
import math
import pathlib
import types

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from monitor.cli import UsageError, build_parser, main

ROOT = pathlib.Path(__file__).resolve().parents[1]
RECORDING = ROOT / "recordings" / "m202_2000rpm_part.mcap"


def _one_line_error(capsys, *words):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, err)
    return lines[0]


# ------------------------------------------------------------------ item 8 / 11: values, not tracebacks

@pytest.mark.parametrize("argv, words", [
    (["--speed-rpm", "inf"], ["--speed-rpm", "finite"]),
    (["--speed-rpm", "nan"], ["--speed-rpm", "finite"]),
    (["--speed-rpm", "-inf"], ["--speed-rpm"]),
    (["--speed-rpm", "1e6"], ["--speed-rpm", "50..10000"]),
    (["--speed-rpm", "3000", "nan"], ["--speed-rpm"]),
    (["--seconds", "1e12"], ["--seconds", "3600", "memory"]),
    (["--seconds", "0"], ["--seconds"]),
    (["--seconds", "-1"], ["--seconds"]),
    (["--seconds", "nan"], ["--seconds", "finite"]),
    (["--motored-rpm", "1000", "--motored-seconds", "inf"], ["--motored-seconds"]),
    (["--motored-rpm", "nan"], ["--motored-rpm"]),
    (["--cranking-rpm", "inf"], ["--cranking-rpm"]),
    (["--cranking-cycles", "1e9"], ["--cranking-cycles", "integer"]),
    (["--cranking-cycles", "100000"], ["--cranking-cycles", "1..1000"]),
    (["--ramp-cycles", "-1"], ["--ramp-cycles"]),
    (["--seed", "-1"], ["--seed"]),
    (["--load", "nan"], ["--load"]),
    (["--lambda", "inf"], ["--lambda"]),
    (["--ignition-deg-btdc", "nan"], ["--ignition-deg-btdc"]),
    (["--time-scale", "-1"], ["--time-scale"]),
    (["--seconds", "3000", "--speed-rpm", "3000", "2000"], ["--seconds", "3600"]),
    (["--motored-rpm", "1000", "--motored-seconds", "3000", "--seconds", "1000"], ["--motored-seconds", "3600"]),
])
def test_bench_bad_numbers(tmp_path, capsys, argv, words):
    out = tmp_path / "x.mcap"
    assert main(["bench", "--out", str(out), *argv]) == 2
    _one_line_error(capsys, *words)
    assert not out.exists()


@pytest.mark.parametrize("value", ["0", "-0.5", "nan", "inf", "0.3", "2", "1e-9"])
def test_simulate_bad_step(capsys, value):
    assert main(["simulate", "--speed-rpm", "3000", "--step-deg", value]) == 2
    _one_line_error(capsys, "--step-deg")


@pytest.mark.parametrize("argv, flag", [
    (["--speed-rpm", "nan"], "--speed-rpm"), (["--speed-rpm", "3000", "--intake-pressure-pa", "inf"],
                                               "--intake-pressure-pa"),
    (["--speed-rpm", "3000", "--compression-ratio", "30"], "--compression-ratio"),
    (["--speed-rpm", "3000", "--load-torque-nm", "nan"], "--load-torque-nm"),
    (["--speed-rpm", "3000", "--cf-heat", "0"], "--cf-heat"),
    (["--speed-rpm", "3000", "--plot", "/proc/x.png"], "--plot"),
])
def test_simulate_errors_name_the_flag(capsys, argv, flag):
    assert main(["simulate", *argv]) == 2
    _one_line_error(capsys, flag)


def test_replay_save_to_unwritable_path_fails_before_the_work(tmp_path, capsys):
    log = tmp_path / "log"
    assert main(["replay", str(RECORDING), "--save", "/proc/x.rrd", "--log", str(log), "--no-progress"]) == 2
    _one_line_error(capsys, "--save", "/proc/x.rrd")
    assert not log.exists(), "refused before the node (and its log) started"


def test_replay_save_into_a_missing_directory(tmp_path, capsys):
    assert main(["replay", str(RECORDING), "--save", str(tmp_path / "no" / "x.rrd"), "--no-progress"]) == 2
    _one_line_error(capsys, "--save", "no such directory")


@pytest.mark.parametrize("argv, flag", [(["--speed", "0"], "--speed"), (["--speed", "nan"], "--speed"),
                                        (["--summary-json", "/proc/s.json"], "--summary-json")])
def test_replay_bad_values(capsys, argv, flag):
    assert main(["replay", str(RECORDING), "--no-progress", *argv]) == 2
    _one_line_error(capsys, flag)


@pytest.mark.parametrize("argv, flag", [(["--duration", "-1"], "--duration"),
                                        (["--idle-timeout", "nan"], "--idle-timeout"),
                                        (["--speed-rpm", "inf"], "--speed-rpm")])
def test_live_bad_values(capsys, argv, flag):
    assert main(["live", "--interface", "virtual", "--channel", "bad-input", *argv]) == 2
    _one_line_error(capsys, flag)


# ------------------------------------------------------------------ item 11: flags, not parameter names

def test_existing_log_error_names_the_flag(tmp_path, capsys):
    log = tmp_path / "log"
    log.mkdir()
    (log / "blocks.jsonl").write_text("")
    assert main(["replay", str(RECORDING), "--headless", "--log", str(log), "--no-progress"]) == 2
    line = _one_line_error(capsys, "already holds a log", "--overwrite-log")
    assert "if_exists" not in line


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "x"])
def test_batch_timeout_must_be_positive(tmp_path, capsys, value):
    assert main(["batch", str(RECORDING), "--out", str(tmp_path / "o"), f"--timeout={value}"]) == 2
    _one_line_error(capsys, "--timeout")


def test_batch_workers_must_be_positive(tmp_path, capsys):
    assert main(["batch", str(RECORDING), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    _one_line_error(capsys, "--workers")


def test_batch_one_missing_path_does_not_abort_the_batch(tmp_path, capsys):
    import monitor.batch as B

    seen = {}

    def fake_run_batch(recordings, out_dir, **kw):
        seen["recordings"] = list(recordings)
        return types.SimpleNamespace(recordings=len(seen["recordings"]), run=1, skipped=0, failed=0,
                                     scheduler="sequential", workers=1, wall_s=0.0, failures={}, table="t",
                                     plots=[], to_json=lambda: {"run": 1})

    orig = B.run_batch
    B.run_batch = fake_run_batch
    try:
        rc = main(["batch", str(tmp_path / "missing.mcap"), str(RECORDING), "--out", str(tmp_path / "o"),
                   "--scheduler", "sequential", "--no-progress"])
    finally:
        B.run_batch = orig
    cap = capsys.readouterr()
    assert [p.name for p in seen["recordings"]] == [RECORDING.name], "the rest of the batch ran"
    assert rc == 1, "not every input was analysed"
    assert "missing.mcap" in cap.err and "Traceback" not in cap.err
    assert "skipped" in cap.out


def test_batch_every_path_missing_is_bad_input(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--out", str(tmp_path / "o"),
                 "--scheduler", "sequential"]) == 2
    err = capsys.readouterr().err
    assert "a.mcap" in err and "b.mcap" in err and "no recording to analyse" in err


# ------------------------------------------------------------------ item 6: no silent overwrite

def test_bench_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "x.mcap"
    out.write_bytes(b"precious")
    assert main(["bench", "--out", str(out), "--seconds", "0.05", "--cranking-rpm", "0"]) == 2
    _one_line_error(capsys, "--out", "--overwrite", "exists")
    assert out.read_bytes() == b"precious"


def test_bench_overwrite_replaces_only_when_done(tmp_path, capsys):
    from replay.reader import read_recording

    out = tmp_path / "x.mcap"
    out.write_bytes(b"precious")
    assert main(["bench", "--out", str(out), "--seconds", "0.05", "--cranking-rpm", "0", "--overwrite"]) == 0
    assert not read_recording(out).errors
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap"], "no partial file left behind"
    # a run that fails keeps the old file
    out.write_bytes(b"precious")
    assert main(["bench", "--out", str(out), "--seconds", "0.05", "--cranking-rpm", "0", "--speed-rpm", "300",
                 "--overwrite"]) == 2
    assert out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap"]


def _daq_file(tmp_path):
    from test_daq_synth import Synth, _write_daq

    f = tmp_path / "s.txt.gz"
    _write_daq(f, Synth(), n=30000)
    return f


def test_import_daq_refuses_to_overwrite(tmp_path, capsys):
    f = _daq_file(tmp_path)
    out = tmp_path / "o.mcap"
    out.write_bytes(b"precious")
    argv = ["import-daq", str(f), "--wheel-column", "2", "--pressure-column", "3", "--out", str(out)]
    assert main(argv) == 2
    _one_line_error(capsys, "--out", "--overwrite")
    assert out.read_bytes() == b"precious"
    assert main(argv + ["--overwrite"]) == 0
    from replay.reader import read_recording

    assert not read_recording(out).errors
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.mcap", "s.txt.gz"]


def test_live_refuses_to_overwrite_its_recording(tmp_path, capsys):
    rec = tmp_path / "live.mcap"
    rec.write_bytes(b"precious")
    assert main(["live", "--interface", "virtual", "--channel", "bad-input-rec", "--record", str(rec),
                 "--duration", "1"]) == 2
    _one_line_error(capsys, "--record", "--overwrite")
    assert rec.read_bytes() == b"precious"


@pytest.mark.parametrize("argv, words", [
    (["--fixed-level"], ["--fixed-level", "--threshold-v"]),
    (["--sample-rate-hz", "0"], ["--sample-rate-hz"]),
    (["--sample-rate-hz", "nan"], ["--sample-rate-hz"]),
    (["--step-deg", "0.7"], ["--step-deg"]),
    (["--peg-pa", "-5"], ["--peg-pa"]),
    (["--wheel-column", "3"], ["--wheel-column"]),  # same as --pressure-column
])
def test_import_daq_errors_name_flags(tmp_path, capsys, argv, words):
    argv = ["import-daq", str(tmp_path / "none.txt"), "--wheel-column", "2", "--pressure-column", "3",
            "--out", str(tmp_path / "o.mcap"), *argv]
    assert main(argv) == 2
    line = _one_line_error(capsys, *words)
    assert "timing_fraction" not in line and "sample_rate_hz" not in line


def test_import_daq_without_pressure_names_phase_parity(tmp_path, capsys):
    assert main(["import-daq", str(tmp_path / "none.txt"), "--wheel-column", "2", "--out",
                 str(tmp_path / "o.mcap")]) == 2
    _one_line_error(capsys, "--phase-parity", "--pressure-column")


# ------------------------------------------------------------------ fuzz: the number flags, parsing only

_BENCH_FLAGS = ["--seconds", "--speed-rpm", "--load", "--ignition-deg-btdc", "--lambda", "--cranking-rpm",
                "--cranking-cycles", "--motored-rpm", "--motored-seconds", "--ramp-cycles", "--seed", "--time-scale"]
_SIM_FLAGS = ["--speed-rpm", "--intake-pressure-pa", "--intake-temperature-k", "--ignition-deg-btdc", "--lambda",
              "--form-factor", "--duration-deg", "--cf-heat", "--compression-ratio", "--load-torque-nm", "--step-deg"]

_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.sampled_from(["nan", "NaN", "inf", "-inf", "1e400", "-0", "0", "0x10", "1_000", " 5", "", "3000rpm",
                     "1e-320", "0.25", "3600", "3600.0000001", "50", "10000", "1e12"]),
    st.text(max_size=8),
)
_PARSER = build_parser()


def _parse(argv):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            return _PARSER.parse_args(argv), err.getvalue()
        except UsageError as exc:
            assert exc.code == 2
            return None, err.getvalue()


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(_BENCH_FLAGS), _values), min_size=1, max_size=4))
def test_fuzz_bench_numbers(tmp_path, pairs):
    from monitor.commands.bench import MAX_SESSION_S, check_args

    argv = ["bench", "--out", str(tmp_path / "fuzz.mcap")] + [f"{f}={v}" for f, v in pairs]
    args, err = _parse(argv)
    if args is None:
        assert err.count("\n") == 1 and "error: argument" in err and "Traceback" not in err
        return
    for v in [args.seconds, *args.speed_rpm, *args.load, args.ignition_deg_btdc, args.lambda_, args.cranking_rpm,
              args.motored_rpm, args.motored_seconds, args.time_scale]:
        assert math.isfinite(v)
    assert 0 < args.seconds <= MAX_SESSION_S and 0 < args.motored_seconds <= MAX_SESSION_S
    assert all(50 <= s <= 10000 for s in args.speed_rpm)
    try:
        check_args(args)  # the checks across flags: pass, or a ValueError naming them
    except ValueError as exc:
        assert "--" in str(exc)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(_SIM_FLAGS), _values), min_size=1, max_size=4))
def test_fuzz_simulate_numbers(pairs):
    from monitor.engine.cylinder import CycleInputs

    argv = ["simulate", "--speed-rpm=3000"] + [f"{f}={v}" for f, v in pairs]
    args, err = _parse(argv)
    if args is None:
        assert err.count("\n") == 1 and "error: argument" in err and "Traceback" not in err
        return
    assert math.isfinite(args.step_deg) and 0.01 <= args.step_deg <= 1.0
    assert abs(1.0 / args.step_deg - round(1.0 / args.step_deg)) <= 1e-9
    # what the parser lets through, the cycle model takes (no simulation here)
    CycleInputs(speed_rpm=args.speed_rpm, intake_pressure_pa=args.intake_pressure_pa,
                intake_temperature_k=args.intake_temperature_k, ignition_deg_btdc=args.ignition_deg_btdc,
                lambda_=args.lambda_, form_factor=args.form_factor, duration_deg=args.duration_deg,
                cf_heat=args.cf_heat, compression_ratio=args.compression_ratio).validate()


# ------------------------------------------------------------------ exit status 1: valid input, no result

@pytest.mark.parametrize("config", [{}, {"wheel": {"teeth": 100_000_000}}])
def test_replay_without_a_result_exits_1(tmp_path, capsys, config):
    from test_replay_io import write_raw

    p = tmp_path / "empty.mcap"
    write_raw(p, [("/engine/config", config, 0)])
    assert main(["replay", str(p), "--no-progress", "--headless", "--log", str(tmp_path / "log")]) == 1
    err = capsys.readouterr().err
    assert "no result" in err and "Traceback" not in err
    assert (tmp_path / "log" / "summary.json").exists()


GENSET_RECORD = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "data" / "tue-genset" / "Group 14" / "E0" \
    / "E0FullLoad" / "E0FULLOAD1.txt.gz"


@pytest.mark.skipif(not GENSET_RECORD.exists(), reason="TU/e genset data not available")
@pytest.mark.parametrize("args, words", [(["--time-column", "0", "--sample-rate-hz", "1"], "0.02921 rpm"),
                                         (["--time-column", "0", "--sample-rate-hz", "1e12"], "rpm"),
                                         (["--pressure-gain-bar-per-v", "1e300"], "charge amplifier")])
def test_import_daq_refuses_implausible_rates_and_gains(tmp_path, capsys, args, words):
    # issue 19 item 10: --sample-rate-hz 1 (or 1e12) wrote a recording at 0.029 (2.9e10) rpm
    from monitor.cli import main

    out = tmp_path / "x.mcap"
    rc = main(["import-daq", str(GENSET_RECORD), "--out", str(out), "--wheel-column", "2", "--pressure-column", "3",
               *args])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and "Traceback" not in err, err
    assert not out.exists()


@pytest.mark.parametrize("argv, words", [
    (["diagnose", "REC", "--cycles-per-block", "0"], "argument --cycles-per-block: must be in 2..1000"),
    (["sensitivity", "--speed-rpm", "nan"], "argument --speed-rpm: must be a finite number"),
    (["sensitivity", "--plots", "/proc/crank-monitor-x"], "--plots /proc/crank-monitor-x: cannot be created"),
    (["diagnose", "REC", "--plots", "/proc/crank-monitor-x"], "--plots /proc/crank-monitor-x: cannot be created"),
])
def test_messages_name_the_flag(capsys, argv, words):
    # issue 19 item 11: these named SignalOptions.cycles_per_block, speed_rpm, or only [Errno 2]
    from monitor.cli import main

    rec = str(pathlib.Path(__file__).resolve().parents[1] / "recordings" / "m202_3000rpm_wot.mcap")
    rc = main([rec if a == "REC" else a for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and "Traceback" not in err, err


@pytest.mark.parametrize("command", [["identify"], ["diagnose"], ["replay", "--headless", "--log", "LOG"]])
def test_a_folder_as_recording_says_so(tmp_path, capsys, command):
    """A folder where a recording belongs: exit 2 and a sentence (was ``[Errno 21] Is a directory``)."""
    from monitor.cli import main

    folder = tmp_path / "recs"
    folder.mkdir()
    args = [command[0], str(folder)] + [a.replace("LOG", str(tmp_path / "log")) for a in command[1:]]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "a folder, not a recording file" in err and "Errno" not in err


def test_a_stuck_cam_sensor_is_named(tmp_path, capsys):
    """Cam levels all 0 on an engine with a cam sensor: no cycle can be phased (exit 1, as
    before), and now the message names the cam sensor (was only 'nothing
    identifiable'). The signal chain reads the cam levels the edges carry whatever
    wheel.cam_sensor says, so no engine-file setting gets round a stuck one."""
    from dataclasses import replace

    import numpy as np

    from monitor.bench.output import write_recording
    from monitor.signal.types import DataLoss, EdgeBatch
    from replay.reader import read_recording

    part = pathlib.Path(__file__).resolve().parents[1] / "recordings" / "m202_2000rpm_part.mcap"
    evs = [replace(e, cam=np.zeros(len(e), np.int8)) if isinstance(e, EdgeBatch) and e.cam is not None else e
           for e in read_recording(part).events if not isinstance(e, DataLoss)]
    rec = tmp_path / "stuck_cam.mcap"
    write_recording(rec, evs)
    assert main(["identify", str(rec)]) == 1
    err = capsys.readouterr().err
    assert "cam sensor: its level contradicts the cycle phase on" in err, err
    assert "check the cam sensor" in err
