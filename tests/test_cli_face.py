"""The command line's face (issue 18, first items): ``--version``, a top-level help that says what
the tool does, and ``identify`` text with the wheel in words and the load torque the fit held."""
from __future__ import annotations

import pathlib

import pytest

from monitor import __version__
from monitor.cli import main

REC = pathlib.Path(__file__).resolve().parents[1] / "recordings" / "m202_2000rpm_part.mcap"


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"monitor (crank-monitor) {__version__}"


def test_top_level_help_says_what_it_does(capsys):
    assert main([]) == 2
    out = capsys.readouterr().out
    assert "combustion diagnostics from the crank speed" in out and "Each sub-command lives" not in out


def test_identify_text_has_the_wheel_and_the_load_torque_in_words(capsys):
    if not REC.exists():
        pytest.skip(f"{REC} not in this checkout")
    assert main(["identify", str(REC)]) == 0
    out = capsys.readouterr().out
    wheel = next(line for line in out.splitlines() if line.startswith("wheel"))
    assert "{" not in wheel and ("learned in the" in wheel or "not learned (" in wheel)
    assert "deg rms" in wheel or "not learned" in wheel
    assert "load torque: measured" in out and "N m held" in out
    assert "rad/s rms (noise" in out and "rad/s)" in out


def test_diagnose_reports_progress_on_stderr(tmp_path, capsys):
    """``monitor diagnose`` takes 15-60 s: it says where it is (every candidate), on stderr; the
    findings' parameters print with their units."""
    if not REC.exists():
        pytest.skip(f"{REC} not in this checkout")
    assert main(["diagnose", str(REC)]) == 0
    cap = capsys.readouterr()
    lines = [line for line in cap.err.splitlines() if line.strip().startswith("[")]
    assert any("signal chain" in line for line in lines)
    cands = [line for line in lines if "candidate" in line]
    assert len(cands) >= 5 and "(1/" in cands[0]
    fracs = [float(line.split("%")[0].strip().lstrip("[")) for line in lines]
    assert fracs == sorted(fracs) and fracs[-1] < 100.0
    # the findings' parameters in words with units, not Python dicts
    params = [line for line in cap.out.splitlines() if line.startswith("parameters")]
    assert params and all("{" not in line for line in params)
    assert any("mfb50" in line and "deg ATDC" in line for line in params)
    assert not any(line.strip().startswith("[") for line in cap.out.splitlines())  # progress is not on stdout


def test_bench_json(tmp_path, capsys):
    import json

    out = tmp_path / "b.mcap"
    assert main(["bench", "--out", str(out), "--seconds", "0.3", "--cranking-rpm", "0", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["out"] == str(out) and out.exists()
    assert d["edges"] > 0 and d["operating_points"] >= 1 and d["cycles"] >= 1
    assert d["engine"] and d["seed"] == 0 and "tooth_error_deg" in d["effects"]  # the default production wheel


def test_replay_json(tmp_path, capsys):
    import json

    if not REC.exists():
        pytest.skip(f"{REC} not in this checkout")
    assert main(["replay", str(REC), "--headless", "--log", str(tmp_path / "log"), "--no-progress", "--json",
                 "--diagnose-every", "0"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["results"]["ok"] >= 1 and d["recording"] == str(REC)
    assert d["table"] and {"cylinder", "blocks_ok"} <= set(d["table"][0]) and any(k.startswith("form_factor") for k in d["table"][0])


def test_identify_engine_overrides_the_recordings(tmp_path, capsys):
    import json

    if not REC.exists():
        pytest.skip(f"{REC} not in this checkout")
    src = pathlib.Path(__file__).resolve().parents[1] / "monitor" / "engine" / "data" / "m202.toml"
    text = src.read_text(encoding="utf-8").replace('name = "DMB M202PB13"', 'name = "my engine"', 1)
    assert "my engine" in text
    eng = tmp_path / "mine.toml"
    eng.write_text(text, encoding="utf-8")
    assert main(["identify", str(REC), "--json", "--engine", str(eng)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["engine"] == "my engine"
    assert any(p.startswith("engine given (my engine") for p in d["problems"])
    assert main(["identify", str(REC), "--engine", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err
