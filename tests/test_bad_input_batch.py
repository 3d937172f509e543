"""Issue 19, item 11 (the batch part): inputs that name no recording are listed, with the
reason, in ``batch.json`` (and in ``--json``), not only on stderr; the rest of the batch runs."""
from __future__ import annotations

import json
import pathlib

from monitor.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
RECORDING = ROOT / "recordings" / "m202_2000rpm_part.mcap"


def test_batch_json_lists_missing_inputs_with_the_reason(tmp_path, capsys):
    out = tmp_path / "out"
    missing, pattern = tmp_path / "missing.mcap", str(tmp_path / "nothing" / "*.mcap")
    argv = ["batch", str(missing), pattern, str(RECORDING), "--out", str(out), "--scheduler", "sequential",
            "--no-diagnose", "--no-plots", "--no-progress"]
    assert main(argv) == 1  # not every input was analysed
    capsys.readouterr()
    report = json.loads((out / "batch.json").read_text())
    nf = report["inputs_not_found"]
    assert set(nf) == {str(missing), pattern}, nf
    assert nf[str(missing)] == f"no such recording: '{missing}'"
    assert nf[pattern] == f"pattern '{pattern}' matches no recording"
    assert report["recordings"] == 1 and report["run"] == 1 and report["failed"] == 0
    # a re-run (the recording is up to date) with --json: the same list in the printed report
    assert main(argv + ["--json"]) == 1
    printed = json.loads(capsys.readouterr().out)
    assert printed["inputs_not_found"] == nf and printed["skipped"] == 1
    assert json.loads((out / "batch.json").read_text())["inputs_not_found"] == nf


def test_batch_json_without_missing_inputs_has_an_empty_list(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["batch", str(RECORDING), "--out", str(out), "--scheduler", "sequential", "--no-diagnose",
                 "--no-plots", "--no-progress"]) == 0
    assert json.loads((out / "batch.json").read_text())["inputs_not_found"] == {}
