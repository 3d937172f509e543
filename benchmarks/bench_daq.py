"""Raw-DAQ import throughput: edge trigger, whole-record analysis, file reading, calibrations.

Workloads (medians over repeats after one warm-up):

* ``trigger``: our hysteresis + constant-fraction edge timing (numba) over a 50,000-sample
  wheel record vs the plain numpy baseline (fixed threshold, no hysteresis, vectorised
  crossing search + linear interpolation) on the same samples; ratio = ours / baseline
  throughput (the baseline does less: it has no hysteresis, no per-pulse swing);
* ``analyse``: a whole record (levels, edges, teeth + weak-tooth search, angle spline,
  phase, per-cycle pressure resampling) in samples/s;
* ``read``: our table reader vs ``numpy.loadtxt`` on the same .gz file (real data) or a
  generated one;
* ``calibrate`` / ``inertia``: the gain/TDC fit and the inertia fit of one motored record
  (real data only).
Real files are read from ../shared/data/tue-genset when present (never copied).
"""
from __future__ import annotations

import gzip
import tempfile
from pathlib import Path

import numpy as np
from benchmarks._timing import median_time

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "tue-genset"
ENGINE = Path(__file__).resolve().parents[1] / "monitor" / "engine" / "data" / "genset_gx200.toml"
FS = 100_000.0




def _synthetic(n: int = 50_000, rpm: float = 3000.0):
    """60-2 wheel (weak tooth 0) with 4 % speed dips and a pressure peak, as voltages."""
    t = np.arange(n) / FS
    w0 = rpm * 6.0
    phi = w0 * t - 0.04 * 40.0 * np.sin(np.radians(w0 * t) / 2.0)
    pos = np.mod(phi, 360.0) / 6.0
    k = np.floor(pos).astype(int)
    frac = pos - k
    wheel = np.where((frac < 0.35) & (k < 58), 4.0, -0.7)
    wheel = np.where((k == 0) & (frac < 0.35), 0.0, wheel)
    cyc = np.mod(phi - 243.7, 720.0)
    pressure = 1.0 + 1.1 * np.exp(-(np.minimum(cyc, 720.0 - cyc) / 25.0) ** 2)
    return wheel, pressure


def _baseline_edges(x: np.ndarray, level: float) -> np.ndarray:
    i = np.flatnonzero((x[:-1] < level) & (x[1:] >= level))
    return i + (level - x[i]) / (x[i + 1] - x[i])


def _median_time(fn, repeats: int, warm: int = 1) -> float:
    return median_time(fn, repeats, warm)


def run(quick: bool = False) -> dict:
    from monitor.engine.config import load_engine
    from monitor.signal import daq as D
    from monitor.daq_import import DaqOptions, analyse_file, analyse_samples, read_daq_table

    reps = 3 if quick else 7
    cfg = load_engine(ENGINE)
    real = DATA / "Group 14" / "EngineOff" / "ENGINEOFF3.txt.gz"
    have_real = real.exists()
    if have_real:
        table = np.loadtxt(real)
        wheel, pressure = table[:, 1], table[:, 2]
        source = "ENGINEOFF3 (real)"
    else:
        wheel, pressure = _synthetic()
        source = "synthetic 3000 rpm"
    out: dict = {"record": source, "samples": int(wheel.size)}
    lv = D.signal_levels(wheel)
    trig = D.auto_trigger(lv)
    ours = _median_time(lambda: D.detect_pulses(wheel, trig), reps)
    level = 0.5 * (trig.lower_v + trig.upper_v)
    base = _median_time(lambda: _baseline_edges(wheel, level), reps)
    out["trigger"] = {"ours_s": ours, "baseline_s": base, "ours_msamples_per_s": wheel.size / ours / 1e6,
                      "baseline_msamples_per_s": wheel.size / base / 1e6, "ratio": base / ours,
                      "edges": len(D.detect_pulses(wheel, trig))}
    an = _median_time(lambda: analyse_samples(wheel, pressure, cfg, DaqOptions()), reps)
    out["analyse"] = {"record_s": an, "msamples_per_s": wheel.size / an / 1e6,
                      "realtime_factor": (wheel.size / FS) / an}
    with tempfile.TemporaryDirectory() as tmp:
        path = real if have_real else Path(tmp) / "synth.txt.gz"
        if not have_real:
            with gzip.open(path, "wt") as f:
                np.savetxt(f, np.stack([np.arange(wheel.size) / FS, wheel, pressure], 1), fmt="%.7g", delimiter="\t")
        r_ours = _median_time(lambda: read_daq_table(path), max(2, reps // 2))
        r_base = _median_time(lambda: np.loadtxt(path), max(2, reps // 2))
    out["read"] = {"ours_s": r_ours, "loadtxt_s": r_base, "ratio": r_base / r_ours}
    if have_real:
        from monitor.realengine.genset import calibrate_record, record_inertia

        fi = analyse_file(real, cfg, DaqOptions(), keep_signals=True)
        cal = calibrate_record(cfg, fi)
        out["calibrate"] = {"record_s": _median_time(lambda: calibrate_record(cfg, fi), max(2, reps // 2)),
                            "gain_bar_per_v": cal.fit.gain_bar_per_v}
        j = record_inertia(cfg, fi, cal)
        out["inertia"] = {"record_s": _median_time(lambda: record_inertia(cfg, fi, cal), max(2, reps // 2)),
                          "points": j.points, "rotating_inertia_kgm2": j.rotating_inertia_kgm2}
    out["note"] = ("ratio = baseline time / ours (> 1: ours faster); the trigger baseline has no hysteresis "
                   "and no per-pulse timing; real data read from ../shared when present")
    return {k: (float(v) if isinstance(v, (np.floating,)) else v) for k, v in out.items()}


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(quick=True), indent=2, default=float))
