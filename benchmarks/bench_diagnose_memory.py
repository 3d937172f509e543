"""Peak memory of ``monitor diagnose`` against recording length (issue 19: a 60 s recording
within 1.5x of a 10 s one).

Two bench recordings of the same session (cranking, a 2 s motored phase at 1500 rpm, fired at
3000 rpm WOT for 10 s and for 60 s) are diagnosed each in a fresh subprocess; its peak
resident set size (``ru_maxrss`` of that child, measured inside it) is
the figure. The ratio 60 s / 10 s is the result; both absolute sizes are reported too.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = r"""
import json, resource, sys
from monitor.diagnose.run import diagnose_recording
res = diagnose_recording(sys.argv[1])
print(json.dumps({"verdict": res["verdict"], "peak_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def _record(path: Path, seconds: float) -> None:
    from monitor.bench.output import write_recording
    from monitor.bench.runner import run_session
    from monitor.bench.session import standard_session
    from monitor.engine.config import load_engine

    spec = standard_session(fired=[(3000.0, 1.0e5)], seconds=seconds, cranking_cycles=6, motored_rpm=1500.0)
    write_recording(path, run_session(load_engine(), spec, {"jitter_ns": 10.0, "cov_form_factor": 0.03}, seed=5))


def _diagnose_peak(path: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, check=True,
                         env=dict(os.environ))
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(quick: bool = False) -> dict:
    lengths = (10.0, 20.0) if quick else (10.0, 60.0)
    res: dict = {"scenario": "monitor diagnose, bench session cranking + 2 s motored + fired 3000 rpm WOT",
                 "target": "peak RSS of the longer within 1.5x of the 10 s recording"}
    with tempfile.TemporaryDirectory() as d:
        for s in lengths:
            p = Path(d) / f"len{int(s)}.mcap"
            _record(p, s)
            r = _diagnose_peak(p)
            res[f"fired_{int(s)}s"] = {"peak_rss_mb": r["peak_rss_kb"] / 1024.0, "verdict": r["verdict"],
                                       "file_mb": p.stat().st_size / 1e6}
    a, b = (res[f"fired_{int(s)}s"]["peak_rss_mb"] for s in lengths)
    res["ratio"] = b / a
    res["meets_target"] = bool(b / a <= 1.5)
    return res
