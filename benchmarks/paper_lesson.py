"""The seed paper's real-data lesson on the virtual bench (README, issue 7).

The paper's speed-based fit on a real engine returned wrong combustion parameters because
the bench's friction differed from the model's. Reproduced here: a bench whose friction
differs from the model in level (x FRICTION_LEVEL) and shape (piston rings x RING_SCALE),
known combustion truth, the usual imperfections. Reported side by side:

* the speed-based fit before diagnosis (``monitor identify``'s fit: m, duration, CF per cylinder),
* the diagnosis' base fit and its fit after the friction extension (``monitor diagnose``),
* the pressure-based reference fit of the same recording (``monitor identify --source pressure``),

each against the truth. Writes benchmarks/results/paper_lesson.json and .md.

    python -m benchmarks.paper_lesson [--speed-rpm 3000] [--seed 11]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FRICTION_LEVEL = 1.3
RING_SCALE = 1.8
TRUTH = {"form_factor": 3.4, "duration_deg": 82.0, "cf_heat": 1.0}  # inside the correlation boxes (m0 3.15, d0 85.9 at 3000 rpm WOT)


def make(path: Path, speed_rpm: float, seed: int) -> dict:
    from monitor.bench.effects import Effects
    from monitor.bench.output import write_recording
    from monitor.bench.runner import run_session
    from monitor.bench.session import Phase, SessionSpec
    from monitor.evaluate.diagnosis import USUAL
    from monitor.engine.config import load_engine

    effects = dict(USUAL, friction=FRICTION_LEVEL, friction_ring=RING_SCALE)
    phases = (Phase("cranking", 250.0, 24), Phase("motored", 1500.0, 75),
              Phase("fired", speed_rpm, int(round(4.0 * speed_rpm / 120.0)), **TRUTH))
    events = run_session(load_engine(), SessionSpec(phases=phases, pressure=True), Effects.from_any(effects), seed=seed)
    write_recording(path, events)
    return {"effects": effects, "truth": TRUTH, "speed_rpm": speed_rpm, "seed": seed}


def _err(v: float, key: str) -> float:
    return 100.0 * (v / TRUTH[key] - 1.0)


def run(speed_rpm: float = 3000.0, seed: int = 11, out: Path | None = None) -> dict:
    from monitor.analysis import analyze_recording
    from monitor.diagnose.run import diagnose_recording, public_json

    out = out or ROOT / "benchmarks" / "results"
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as td:
        rec = Path(td) / "friction_bench.mcap"
        info = make(rec, speed_rpm, seed)
        ana = analyze_recording(rec, source="both")
        diag = public_json(diagnose_recording(rec))
    fired = ana.fired[0]
    rows = {}
    cyl = fired["speed"]["cylinders"]
    rows["speed fit before diagnosis"] = {k: float(np.mean([c[k] for c in cyl])) for k in TRUTH}
    pres = fired["pressure"]
    pk = [v for v in pres.values() if isinstance(v, dict) and "form_factor" in v]
    rows["pressure-based reference"] = {k: float(np.mean([v[k] for v in pk])) for k in TRUTH}
    fr = next((f for f in diag["findings"] if f["cause"] == "friction"), None)
    base = diag["findings"][0]["parameters_before"] if diag["findings"] else {}
    rows["diagnosis base fit (m, duration; CF fixed 1)"] = {"form_factor": base.get("form_factor"),
                                                            "duration_deg": base.get("duration_deg"),
                                                            "cf_heat": base.get("cf_heat", 1.0)}
    if fr is not None:
        pa = fr["parameters_after"]
        rows["after the friction extension"] = {"form_factor": pa.get("form_factor"),
                                                "duration_deg": pa.get("duration_deg"),
                                                "cf_heat": pa.get("cf_heat", 1.0),
                                                "friction_level": pa.get("friction_level"),
                                                "friction_ring": pa.get("friction_ring")}
    doc = {"bench": info, "rows": rows, "verdict": diag["verdict"],
           "findings": [(f["cause"], f["score"], f["residual_rms_before_rad_s"], f["residual_rms_after_rad_s"])
                        for f in diag["findings"][:5]],
           "speed_fit_residual_rms_rad_s": fired["speed"]["residual_rms_rad_s"],
           "wall_time_s": time.perf_counter() - t0, "command": "python -m benchmarks.paper_lesson"}
    lines = [f"Bench friction x{FRICTION_LEVEL} overall, piston rings x{RING_SCALE} on top; truth m "
             f"{TRUTH['form_factor']}, duration {TRUTH['duration_deg']} deg, CF {TRUTH['cf_heat']}; "
             f"{speed_rpm:.0f} rpm WOT; verdict **{diag['verdict']}**.", "",
             "| fit | m (error) | duration [deg] (error) | CF (error) |", "|---|---|---|---|"]
    for name, r in rows.items():
        cells = []
        for k in TRUTH:
            v = r.get(k)
            cells.append("-" if v is None else f"{v:.3f} ({_err(v, k):+.1f} %)")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if fr is not None:
        lines.append("")
        lines.append(f"Friction extension: level {fr['parameters_after'].get('friction_level', float('nan')):.3f}, "
                     f"rings {fr['parameters_after'].get('friction_ring', float('nan')):.3f} "
                     f"(truth: x{FRICTION_LEVEL} overall, rings x{RING_SCALE}); speed residual "
                     f"{fr['residual_rms_before_rad_s']:.4f} -> {fr['residual_rms_after_rad_s']:.4f} rad/s.")
    md = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / "paper_lesson.json").write_text(json.dumps(doc, indent=1, default=float))
    (out / "paper_lesson.md").write_text(md)
    print(md)
    return doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speed-rpm", type=float, default=3000.0)
    ap.add_argument("--seed", type=int, default=11)
    a = ap.parse_args(argv)
    run(a.speed_rpm, a.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
