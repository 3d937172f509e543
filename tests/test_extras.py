"""The core installs without the extras (pyproject: live, viewer, batch); a command that needs
a missing one says which extra installs it (exit 2, one line), never an ImportError traceback."""
from __future__ import annotations

import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PART = ROOT / "recordings" / "m202_2000rpm_part.mcap"


@pytest.mark.parametrize("hidden, argv, extra", [
    (("can",), ["live", "--interface", "virtual", "--channel", "extras-test", "--idle-timeout", "0.2",
                "--headless", "--log", "LOG", "--no-progress"], "live"),
    (("rerun",), ["replay", str(PART), "--save", "OUT.rrd", "--no-progress"], "viewer"),
    (("distributed", "dask"), ["batch", str(PART), "--out", "OUT", "--scheduler", "local", "--no-progress",
                               "--no-diagnose"], "batch"),
])
def test_a_missing_extra_is_named(tmp_path, monkeypatch, capsys, hidden, argv, extra):
    from monitor.cli import main

    for mod in hidden:
        monkeypatch.setitem(sys.modules, mod, None)  # import of it fails as if not installed
    args = [a.replace("LOG", str(tmp_path / "log")).replace("OUT", str(tmp_path / "out")) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if extra == "viewer":
        assert "crank-monitor[viewer]" in err, err
    else:
        assert f"pip install 'crank-monitor[{extra}]'" in err, err


def test_the_core_needs_no_extra():
    """The package's own dependencies do not list the extras' packages."""
    import tomllib

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {d.split(">")[0].split("=")[0].split("<")[0].split("[")[0].strip() for d in deps}
    assert not names & {"python-can", "cantools", "rerun-sdk", "dask"}
