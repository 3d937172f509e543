"""Issue 19, item 1: plausibility bounds on the engine-file / recording-config values that
size memory or work (teeth, cylinders, timer frequency and width, rings, bearings, valves).

Each error names the key, the bound and the reason; the CLI turns it into one line and
exit 2. A hypothesis fuzz test throws random values at the sizing keys: each gives either a
valid config or :class:`EngineConfigError`, never another exception."""
from __future__ import annotations

import glob
import math
import pathlib
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from monitor.engine.config import SIZING_BOUNDS, EngineConfigError, engine_from_dict, load_engine

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("raw, path, words", [
    ({"wheel": {"teeth": 100_000_000}}, "wheel.teeth", "4..720"),
    ({"wheel": {"teeth": 3, "missing": 0}}, "wheel.teeth", "4..720"),
    ({"wheel": {"teeth": 60, "missing": 30}}, "wheel.missing", "0..29"),
    ({"wheel": {"teeth": 60, "missing": -1}}, "wheel.missing", "0..29"),
    ({"sensor": {"timer_hz": 1e300}}, "sensor.timer_hz", "1000..1e+12"),
    ({"sensor": {"timer_hz": 10.0}}, "sensor.timer_hz", "1000..1e+12"),
    ({"sensor": {"timer_bits": 128}}, "sensor.timer_bits", "8..62"),
    ({"sensor": {"timer_bits": 63}}, "sensor.timer_bits", "8..62"),
    ({"sensor": {"timer_bits": 16}}, "sensor.timer_bits", "wraps every"),
    ({"engine": {"cylinders": 1000}}, "engine.cylinders", "1..24"),
    ({"engine": {"cylinders": 0}}, "engine.cylinders", "1..24"),
    ({"friction": {"ring_count": 10**9}}, "friction.ring_count", "1..10"),
    ({"friction": {"main_bearings": 10**9}}, "friction.main_bearings", "1..25"),
    ({"valves": {"intake_per_cylinder": 10**6}}, "valves.intake_per_cylinder", "1..6"),
])
def test_sizing_value_out_of_bounds_names_key_bound_and_reason(raw, path, words):
    with pytest.raises(EngineConfigError) as ei:
        engine_from_dict(raw)
    assert ei.value.path == path
    assert words in str(ei.value)
    if "wraps" not in words:
        assert "(" in ei.value.reason  # the reason follows the bound


def test_huge_integer_is_shown_short():
    with pytest.raises(EngineConfigError) as ei:
        engine_from_dict({"engine": {"cylinders": 10**400}})
    assert len(str(ei.value)) < 200


def test_replace_checks_the_bounds_too(engine):
    with pytest.raises(EngineConfigError, match="wheel.teeth"):
        engine.replace(wheel={"teeth": 100_000})


@pytest.mark.parametrize("path", sorted(glob.glob(str(ROOT / "monitor/engine/data/*.toml"))))
def test_shipped_engine_files_still_load(path):
    load_engine(path)


@pytest.mark.parametrize("path", sorted(glob.glob(str(ROOT / "recordings/*.mcap"))))
def test_shipped_recordings_keep_their_engine(path):
    from replay.reader import read_recording

    rec = read_recording(path)
    assert rec.engine_from_recording
    assert not [p for p in rec.problems if p.kind == "schema"]


def test_recording_config_with_huge_teeth_is_refused(tmp_path):
    sys.path.insert(0, str(ROOT / "tests"))
    from test_replay_io import write_raw

    from replay.reader import read_recording

    p = tmp_path / "t.mcap"
    write_raw(p, [("/engine/config", {"wheel": {"teeth": 100_000_000}}, 0)])
    rec = read_recording(p)
    assert not rec.engine_from_recording and rec.engine.wheel.teeth == 60
    assert any("wheel.teeth" in q.message and "4..720" in q.message for q in rec.problems)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


_numbers = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, 4, 60, 720, 721, 8, 64, 1e3, 1e12, 1e300, -1, 2**62]),
    st.booleans(),
    st.text(max_size=5),
)
_SIZING_KEYS = sorted(SIZING_BOUNDS) + ["wheel.missing"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(_SIZING_KEYS), _numbers, min_size=1, max_size=len(_SIZING_KEYS)))
def test_fuzz_engine_toml_sizing_keys(tmp_path_factory, values):
    tables: dict[str, dict] = {}
    for path, v in values.items():
        t, k = path.split(".")
        tables.setdefault(t, {})[k] = v
    tables.setdefault("engine", {})  # a file without an [engine] table is refused as such
    text = "".join(f"[{t}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in kv.items()) for t, kv in tables.items())
    f = tmp_path_factory.mktemp("fuzz") / "e.toml"
    f.write_text(text)
    try:
        cfg = load_engine(f)
    except EngineConfigError as exc:
        assert exc.path and exc.reason
        return
    for path, (low, high, _) in SIZING_BOUNDS.items():
        t, k = path.split(".")
        assert low <= getattr(getattr(cfg, t), k) <= high
    assert 0 <= cfg.wheel.missing < cfg.wheel.teeth // 2


def test_cli_bad_engine_file_is_one_line_exit_2(tmp_path, capsys):
    from monitor.cli import main

    f = tmp_path / "e.toml"
    f.write_text("[engine]\n[wheel]\nteeth = 100000000\n")
    rc = main(["simulate", "--engine", str(f), "--speed-rpm", "3000"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "wheel.teeth" in err and "4..720" in err and "Traceback" not in err


@pytest.mark.parametrize("text, words", [("", "the file is empty"), ("[wheel]\nteeth = 60\n", "tables found")])
def test_an_engine_file_without_an_engine_table_is_refused(tmp_path, text, words):
    # issue 19 item 10: an empty engine TOML silently became the reference engine
    f = tmp_path / "e.toml"
    f.write_text(text)
    with pytest.raises(EngineConfigError, match="no \\[engine\\] table") as ei:
        load_engine(f)
    assert words in str(ei.value)


def test_an_engine_file_missing_geometry_keys_says_so(tmp_path, caplog):
    # issue 19 item 10: missing engine keys were defaulted without a word
    import logging

    f = tmp_path / "e.toml"
    f.write_text("[engine]\nbore_mm = 70.0\n")
    with caplog.at_level(logging.WARNING, logger="monitor.engine.config"):
        cfg = load_engine(f)
    assert cfg.engine.bore_mm == 70.0
    msg = " ".join(r.getMessage() for r in caplog.records)
    assert "gives no cylinders, stroke_mm, conrod_mm, compression_ratio" in msg, msg
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="monitor.engine.config"):
        for path in sorted(glob.glob(str(ROOT / "monitor/engine/data/*.toml"))):
            load_engine(path)
    assert not caplog.records, [r.getMessage() for r in caplog.records]  # the shipped files give them all
