"""The public Python API: ``import monitor`` stays light, the documented names resolve, and the
README's Python example runs as written (issue 18)."""
from __future__ import annotations

import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_import_is_light_and_names_resolve():
    code = ("import sys, monitor; heavy = [m for m in ('numpy', 'numba', 'monitor.analysis') if m in sys.modules]; "
            "assert not heavy, heavy; assert callable(monitor.identify) and callable(monitor.diagnose); "
            "assert monitor.open_recording.__name__ == 'read_recording'; "
            "assert issubclass(monitor.MonitorError, Exception); print('ok')")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
    import monitor

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        monitor.nope  # noqa: B018
    assert {"identify", "diagnose", "simulate_engine"} <= set(dir(monitor))


def test_readme_python_example_runs_as_written():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    if not (ROOT / "recordings" / "m202_2000rpm_part.mcap").exists():
        pytest.skip("the shipped recording is not in this checkout")
    out = subprocess.run([sys.executable, "-c", blocks[0]], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("compression ratio 9.") and lines[0].endswith("from cranking: True")
    assert len([line for line in lines if "MFB50" in line]) == 4  # one fired segment, four cylinders
    assert re.match(r"IMEP \d+\.\d\d bar at 3000 rpm", lines[-1])
