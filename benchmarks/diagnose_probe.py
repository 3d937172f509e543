"""Causes in forms the evaluation does not draw, each hidden once in a bench recording at
3000 rpm WOT on top of the usual imperfections, through the diagnosis:
``python -m benchmarks.diagnose_probe [--out FILE.json]`` (about 4 min).

Prints, per case, the verdict, the first findings and the rms relative error of m and
duration of the first finding before -> after its extension (against the bench truth).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

#: (name, hidden effect, seed of the bench run)
CASES = (
    ("crank_1e5", {"crank_stiffness": 1e5}, 100),
    ("crank_3e5", {"crank_stiffness": 3e5}, 100),
    ("misfire_random", {"misfire_probability": 0.02}, 101),
    ("friction_ring_only", {"friction_ring": 1.8}, 102),
    ("friction_bearing_only", {"friction_bearing": 0.5}, 103),
    ("compression_ratio_cyl2", {"compression_ratio_error_2": -0.05}, 104),
    ("load_ripple_order_1.5", {"load_ripple_nm": 10.0, "load_ripple_order": 1.5}, 105),
    ("cf_heat_spread", {"spread_cf_heat": 0.2}, 106),
)


def run_case(name: str, hidden: dict, seed: int, workdir: Path, speed_rpm: float = 3000.0, load: float = 1.0) -> dict:
    from monitor.evaluate.diagnosis import fired_truth, make_recording, parameter_error
    from monitor.diagnose.run import diagnose_recording

    t0 = time.perf_counter()
    path = workdir / f"{name}.mcap"
    make_recording(path, name, seed, speed_rpm, load, hidden=hidden)
    res = diagnose_recording(path)
    truth = fired_truth(path)
    f0 = res["findings"][0] if res["findings"] else None
    out = {"case": name, "hidden": hidden, "seed": seed, "verdict": res["verdict"],
           "findings": [(f["cause"], round(float(f["score"]), 3), bool(f["accepted"])) for f in res["findings"][:4]],
           "wall_time_s": time.perf_counter() - t0}
    if f0 is not None:
        out["param_err_before"] = parameter_error(f0["parameters_before"], truth)
        out["param_err_after"] = parameter_error(f0["parameters_after"], truth)
        out["extension"] = f0["extension"]
    path.unlink(missing_ok=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/diagnose_probe.json"))
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, hidden, seed) in enumerate(CASES):
            r = run_case(name, hidden, seed, Path(tmp))
            rows.append(r)
            err = (f"{r['param_err_before'] * 100:.1f} % -> {r['param_err_after'] * 100:.1f} %"
                   if "param_err_before" in r else "-")
            print(f"[{i + 1}/{len(CASES)}] {name:<24} verdict {r['verdict']:<22} {r['findings'][:3]}  m, duration {err} "
                  f"({r['wall_time_s']:.0f} s)", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
