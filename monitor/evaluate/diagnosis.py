"""Hidden-effect evaluation: bench recordings with one effect hidden (drawn and sized by a
seeded random draw), on top of the usual bench imperfections, diagnosed blind; writes a
confusion table. ``python -m monitor.evaluate.diagnosis --n 50 --out DIR`` (make diagnose-eval).

Usual imperfections in every recording: 80 MHz quantisation, 10 ns jitter, 0.01 deg rms
tooth errors, 1e-4 run-out, 3 % cycle-to-cycle COV of the form factor. Sessions: cranking
(24 cycles, 250 rpm), a 6 s motored phase at 1500 rpm (wheel learning), 4 s fired. The
wheel causes (tooth_pitch, runout) are found from the wheel the chain learns in the motored
phase when it is worse than a good wheel (``monitor.diagnose.run``); without a motored
phase (``make_recording(..., motored=False)``) they are found in the fired residual.
"""
from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

from monitor.errors import MonitorError

CAUSES = ("none", "torsional_flexibility", "friction", "compression_ratio", "cylinder_imbalance", "misfire",
          "tooth_pitch", "runout", "load_ripple", "heat_transfer")
USUAL = {"jitter_ns": 10.0, "tooth_error_deg": 0.01, "runout": 1e-4, "cov_form_factor": 0.03}
OPERATING_POINTS = ((3000.0, 1.0), (2500.0, 0.8), (3500.0, 1.0))
#: recordings like those from elsewhere (issue 15; what ``monitor bench`` writes by default):
#: no motored phase, 6 cranking cycles (about 3 s at 250 rpm), a production wheel (0.03 deg
#: rms pitch, 0.04 deg run-out), 8 s fired; ``production_pressure``: with the cylinder
#: pressure channel (every cylinder, every cycle)
PRODUCTION = {"jitter_ns": 10.0, "tooth_error_deg": 0.03, "runout": 7e-4, "cov_form_factor": 0.03}
PRODUCTION_SESSION = {"motored": False, "cranking_cycles": 6, "fired_seconds": 8.0}
#: ``other``: a check against what the thresholds were set on: other imperfections (twice the
#: jitter, 5 % COV of m plus 3 % of duration and 0.5 deg of start, a worse but still good
#: wheel) at operating points the default set never uses (``--variant other``)
VARIANTS = {
    "default": (USUAL, OPERATING_POINTS),
    "other": ({"jitter_ns": 20.0, "tooth_error_deg": 0.012, "runout": 1.5e-4, "cov_form_factor": 0.05,
               "cov_duration": 0.03, "soc_jitter_deg": 0.5}, ((2000.0, 0.6), (4000.0, 1.0))),
    "production": (PRODUCTION, OPERATING_POINTS, PRODUCTION_SESSION),
    "production_pressure": (PRODUCTION, OPERATING_POINTS, dict(PRODUCTION_SESSION, pressure=True)),
}


def draw_effect(cause: str, rng: random.Random) -> dict:
    """The hidden effect and its size (the diagnosis never sees this)."""
    if cause == "none":
        return {}
    if cause == "torsional_flexibility":
        # at either place: the connecting shaft to the dyno (a mode at 105-170 Hz) or the
        # crankshaft between the engine masses and the flywheel (a mode at 360-620 Hz)
        if rng.random() < 0.5:
            return {"shaft_stiffness": rng.uniform(3e4, 8e4)}
        return {"crank_stiffness": rng.uniform(1e5, 3e5)}
    if cause == "friction":
        return {"friction": rng.choice([rng.uniform(1.3, 1.5), rng.uniform(0.6, 0.75)])}
    if cause == "compression_ratio":
        return {"compression_ratio_error": rng.choice([-1, 1]) * rng.uniform(0.025, 0.04)}
    if cause == "cylinder_imbalance":
        return {"spread_form_factor": rng.uniform(0.1, 0.15), "spread_duration": rng.uniform(0.04, 0.08)}
    if cause == "misfire":
        return {"misfire_every": rng.randint(8, 12), "misfire_cylinder": rng.randint(1, 4)}
    # wheel causes beyond a production wheel (0.05 deg rms pitch, 0.05 deg run-out: a normal
    # wheel is no finding)
    if cause == "tooth_pitch":
        return {"tooth_error_deg": rng.uniform(0.07, 0.12)}
    if cause == "runout":
        return {"runout": rng.uniform(1.2e-3, 2.5e-3), "runout_phase_deg": rng.uniform(0, 360)}
    if cause == "load_ripple":
        return {"load_ripple_nm": rng.uniform(6, 12), "load_ripple_hz": rng.uniform(25, 60)}
    if cause == "heat_transfer":
        return {"cf_heat": rng.choice([rng.uniform(1.25, 1.4), rng.uniform(0.65, 0.75)])}
    raise ValueError(cause)


def make_recording(path: Path, cause: str, seed: int, speed_rpm: float, load: float, motored: bool = True,
                   usual: dict | None = None, pressure: bool = False, hidden: dict | None = None,
                   cranking_cycles: int = 24, fired_seconds: float = 4.0) -> dict:
    """Write a bench recording with ``cause`` hidden; ``pressure``: with the in-cylinder
    pressure channel (the default evaluation runs without it); ``hidden``: this effect
    instead of the seeded draw."""
    from monitor.bench.effects import Effects
    from monitor.bench.output import write_recording
    from monitor.bench.runner import run_session
    from monitor.bench.session import Phase, SessionSpec
    from monitor.engine.config import load_engine

    rng = random.Random(seed)
    effects = dict(USUAL if usual is None else usual)
    hidden = draw_effect(cause, rng) if hidden is None else dict(hidden)
    effects.update(hidden)
    phases = [Phase("cranking", 250.0, int(cranking_cycles))]
    if motored:
        phases.append(Phase("motored", 1500.0, 75))
    phases.append(Phase("fired", speed_rpm, int(round(fired_seconds * speed_rpm / 120.0)), intake_pressure_pa=load * 1e5))
    cfg = load_engine()
    events = run_session(cfg, SessionSpec(phases=tuple(phases), pressure=pressure), Effects.from_any(effects),
                         seed=seed)
    write_recording(path, events)
    return {"cause": cause, "hidden": hidden, "speed_rpm": speed_rpm, "load": load, "seed": seed, "motored": motored,
            "pressure": pressure, "cranking_cycles": int(cranking_cycles), "fired_seconds": float(fired_seconds)}


def fired_truth(path: Path) -> list[dict]:
    """Per-cylinder combustion truth of the recording's fired phase (``/truth/phase``)."""
    from replay.reader import read_recording

    rec = read_recording(path)
    for t in rec.truth:
        if t.subtopic == "phase" and t.data.get("mode") == "fired":
            return list(t.data["cylinders"])
    raise MonitorError(f"{path}: no fired-phase truth")


def parameter_error(params: dict, truth: list[dict]) -> float:
    """RMS over cylinders and over (m, duration) of the relative error of a finding's
    combustion parameters against the truth; shared parameters count for every cylinder,
    per-cylinder ones (``form_factor_k``) for their own."""
    errs = []
    for k, t in enumerate(truth, start=1):
        for name in ("form_factor", "duration_deg"):
            v = params.get(f"{name}_{k}", params.get(name))
            if v is None or t.get(name) is None:
                continue
            errs.append((float(v) / float(t[name]) - 1.0) ** 2)
    return float(sum(errs) / len(errs)) ** 0.5 if errs else float("nan")


def gain_of(finding: dict, truth: list[dict]) -> dict:
    """Measured gain of one finding: residual RMS and parameter error before and after."""
    eb = parameter_error(finding["parameters_before"], truth)
    ea = parameter_error(finding["parameters_after"], truth)
    return {"cause": finding["cause"], "rms_before": finding["residual_rms_before_rad_s"],
            "rms_after": finding["residual_rms_after_rad_s"], "param_err_before": eb, "param_err_after": ea,
            "residual_lower": finding["residual_rms_after_rad_s"] < finding["residual_rms_before_rad_s"],
            "params_closer": _closer(eb, ea)}


#: parameter errors within this (absolute, relative units) count as unchanged
PARAM_ERR_SAME = 1e-3


def _closer(before: float, after: float):
    """True / False / "same" (within PARAM_ERR_SAME) / None (no m, duration after)."""
    if not (before == before and after == after):
        return None
    if abs(after - before) <= PARAM_ERR_SAME:
        return "same"
    return after < before


def summarize(rows: list[dict], causes=CAUSES) -> tuple[dict, list[str]]:
    """Confusion table and gain table (markdown lines) of evaluation rows."""
    from monitor.diagnose.diagnoser import CAUSES as NAMEABLE

    # every cause the diagnosis can name is a column (combustion_efficiency is nameable but not
    # drawn as a hidden effect here)
    labels = list(causes) + [c for c in NAMEABLE if c not in causes] + ["error"]
    table = {c: {v: 0 for v in labels} for c in causes}
    for r in rows:
        table[r["cause"]][r["verdict"] if r["verdict"] in labels else "error"] += 1
    correct = sum(table[c][c] for c in causes)
    n = len(rows)
    result = {"n": n, "correct": correct, "accuracy": correct / max(n, 1), "confusion": table, "rows": rows}
    lines = ["| hidden \\ verdict | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
    for c in causes:
        lines.append(f"| {c} | " + " | ".join(str(table[c][v]) for v in labels) + " |")
    lines += ["", "Measured gain of the hidden cause's extension where the verdict named it (residual RMS "
              "and rms relative error of m and duration against the bench truth, before -> after):", "",
              "| hidden cause | named | residual lower | parameters closer (by > 0.1 %) | median param. error before -> after |",
              "|---|---|---|---|---|"]
    for c in causes:
        if c == "none":
            continue
        named = [r for r in rows if r["cause"] == c and r["verdict"] == c and r.get("gain")]
        for r in named:
            r["gain"]["params_closer"] = _closer(r["gain"]["param_err_before"], r["gain"]["param_err_after"])
        lower = sum(r["gain"]["residual_lower"] for r in named)
        with_p = [r for r in named if r["gain"]["params_closer"] is not None]
        closer = sum(r["gain"]["params_closer"] is True for r in with_p)
        same = sum(r["gain"]["params_closer"] == "same" for r in with_p)
        if with_p:
            eb = sorted(r["gain"]["param_err_before"] for r in with_p)[len(with_p) // 2]
            ea = sorted(r["gain"]["param_err_after"] for r in with_p)[len(with_p) // 2]
            med = f"{100 * eb:.1f} % -> {100 * ea:.1f} %"
        else:
            med = "-"
        closer_txt = (f"{closer}/{len(with_p)}" + (f" ({same} unchanged)" if same else "")) if with_p \
            else "n/a (no m, duration in the extension)"
        lines.append(f"| {c} | {len(named)}/{table[c][c] + sum(table[c][v] for v in labels if v != c)} | "
                     f"{lower}/{len(named)} | {closer_txt} | {med} |")
    return result, lines


def evaluate(n: int, out: Path, seed: int = 2026, causes=CAUSES, variant: str = "default") -> dict:
    from monitor.diagnose.run import diagnose_recording, public_json

    if variant not in VARIANTS:
        raise MonitorError(f"unknown variant {variant!r}; known: {sorted(VARIANTS)}")
    usual, points, *rest = VARIANTS[variant]
    session = rest[0] if rest else {}
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(seed)
    rows = []
    for i in range(n):
        cause = causes[i % len(causes)]
        sp, ld = points[(i // len(causes)) % len(points)]
        s = rng.randrange(1 << 30)
        path = out / f"hidden_{i:03d}.mcap"
        t0 = time.perf_counter()
        truth = make_recording(path, cause, s, sp, ld, usual=usual, **session)
        gain = None
        try:
            res = public_json(diagnose_recording(path))
            verdict = res["verdict"]
            err = None
        except Exception as exc:  # noqa: BLE001 - reported in the table
            verdict, err, res = "error", f"{type(exc).__name__}: {exc}", {}
        f = next((f for f in res.get("findings", []) if f["cause"] == cause), None)
        if f is not None and cause != "none":
            gain = gain_of(f, fired_truth(path))  # bookkeeping: an error here is ours, not the diagnosis'
        row = truth | {"verdict": verdict, "error": err, "wall_time_s": time.perf_counter() - t0,
                       "top": [(f["cause"], round(f["score"], 3)) for f in res.get("findings", [])[:3]],
                       "gain": gain}
        rows.append(row)
        print(json.dumps(row), flush=True)
        path.unlink(missing_ok=True)
    result, lines = summarize(rows, causes)
    result["variant"] = {"name": variant, "usual": usual, "operating_points": points, "session": session}
    (out / "confusion.json").write_text(json.dumps(result, indent=1))
    (out / "confusion.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"correct {result['correct']}/{result['n']}")
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--out", default="benchmarks/results/diagnose_eval")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--variant", default="default", choices=sorted(VARIANTS),
                    help="usual imperfections and operating points (other: not those the thresholds were set on)")
    a = ap.parse_args(argv)
    evaluate(a.n, Path(a.out), a.seed, variant=a.variant)
    return 0


if __name__ == "__main__":
    sys.exit(main())
