"""The method on the TU/e genset: every load point and blend (README "A real engine").

Reads ../shared/data/tue-genset (validation data, never copied), then

1. the pressure gain and the rotating inertia / wheel pitch errors from the slow motored
   coast-downs (monitor/realengine: calibrate_record, record_inertia);
2. per operating point (blend x load, the 3-4 records of each): pressure-based
   reference, speed-based identification, diagnosis (monitor/realengine/study.py);
3. writes benchmarks/results/genset/study.json, table.md and the figure
   docs/genset_speed_pressure.png (measured vs simulated speed and pressure).

    python -m benchmarks.genset_study [--points E0-FullLoad,...] [--no-diagnose] [--out DIR]

Takes about 1-2 min per point with the diagnosis on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "tue-genset"
G14 = DATA / "Group 14"
ENGINE = ROOT / "monitor" / "engine" / "data" / "genset_gx200.toml"
SLOW_COAST = ["EngineOff/ENGINEOFF3.txt.gz", "EngineOff/ENGINEOFF5.txt.gz", "EngineOffFinal/ENGINEOFF4.txt.gz"]
BLENDS = {"E0": 0.0, "E5": 0.05, "E10": 0.10, "E15": 0.15}
LOADS = ("NoLoad", "HalfLoad", "FullLoad")


def point_files(blend: str, load: str) -> list[Path]:
    d = G14 / blend / f"{blend}{load}"
    return sorted(d.glob("*.txt.gz"))


def calibrate(cfg, log=print) -> dict:
    from monitor.realengine.genset import calibrate_record, record_inertia
    from monitor.realengine.speedtrace import mean_pitch_error
    from monitor.daq_import import DaqOptions, analyse_file

    cals, fits = [], []
    for n in SLOW_COAST:
        fi = analyse_file(G14 / n, cfg, DaqOptions(), keep_signals=True)
        cal = calibrate_record(cfg, fi)
        j = record_inertia(cfg, fi, cal)
        cals.append(cal)
        fits.append(j)
        log(f"  {n}: gain {cal.fit.gain_bar_per_v:.2f} bar/V, J_rot {j.rotating_inertia_kgm2:.5f} kg m^2")
    gain = float(np.mean([c.fit.gain_bar_per_v for c in cals]))
    eps = mean_pitch_error(fits, cfg.wheel.teeth)
    return {"gain_bar_per_v": gain, "gain_spread_bar_per_v": float(np.ptp([c.fit.gain_bar_per_v for c in cals])),
            "inertia_kgm2": [f.rotating_inertia_kgm2 for f in fits], "pitch_error": eps,
            "pitch_error_rms": float(np.sqrt(np.nanmean(eps**2))), "records": SLOW_COAST}


def run(points: list[tuple[str, str]], out: Path, diagnose: bool = True, figure: Path | None = None,
        log=print) -> dict:
    from monitor.engine.config import load_engine
    from monitor.realengine.study import fuel_for, study_point
    from monitor.daq_import import DaqOptions, analyse_file

    t0 = time.perf_counter()
    cfg0 = load_engine(ENGINE)
    log("calibration on the slow coast-downs")
    cal = calibrate(cfg0, log)
    results, studies = [], {}
    for i, (blend, load) in enumerate(points):
        cfg = fuel_for(cfg0, BLENDS[blend])
        files = point_files(blend, load)
        recs = [analyse_file(f, cfg, DaqOptions(pressure_gain_bar_per_v=cal["gain_bar_per_v"])) for f in files]
        name = f"{blend}-{load}"
        log(f"[{i + 1}/{len(points)}] {name}: {len(files)} records")
        st = study_point(cfg, name, recs, cal["gain_bar_per_v"], cal["pitch_error"], diagnose=diagnose,
                         progress=lambda s: log(f"    {s}"))
        studies[name] = st
        j = st.to_json()
        results.append(j)
        pm, sp = j["pressure_mean"], j["speed"]
        log(f"    pressure m {pm['form_factor']:.2f} d {pm['duration_deg']:.1f} CF {pm['cf_heat']:.2f} "
            f"SOC {pm['soc_deg_atdc']:.1f} p_in {pm['intake_pressure_pa'] / 1e5:.2f} bar | speed m "
            f"{sp['form_factor']:.2f} d {sp['duration_deg']:.1f} CF {sp['cf_heat']:.2f} rms "
            f"{sp['residual_rms_rad_s']:.2f} rad/s"
            + (f" | verdict {j['diagnosis']['verdict']}" if j["diagnosis"] else "") + f" ({st.wall_time_s:.0f} s)")
    out.mkdir(parents=True, exist_ok=True)
    cal_json = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in cal.items()}
    doc = {"calibration": cal_json, "points": results, "wall_time_s": time.perf_counter() - t0,
           "command": "python -m benchmarks.genset_study"}
    (out / "study.json").write_text(json.dumps(doc, indent=1, default=_jsonable))
    (out / "table.md").write_text(table_md(results))
    if figure is not None and studies:
        plot(studies, figure)
    return doc


def _jsonable(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.bool_):
        return bool(o)
    return str(o)


def table_md(results: list[dict]) -> str:
    head = ("| point | cycles | p-based m | s-based m | p-based dur [deg] | s-based dur [deg] | p-based CF | "
            "s-based CF | SOC [deg ATDC] | p_in [bar] | IMEP meas / p-fit / s-fit [bar] | p-fit rms [bar] | "
            "speed-fit rms [rad/s] (noise) | diagnosis rms before -> after [rad/s] | verdict |\n|" + "---|" * 15 + "\n")
    rows = []
    for r in results:
        pm, ps, s, d = r["pressure_mean"], r["pressure_spread"], r["speed"], r["diagnosis"]
        # "*": on a bound of its box in at least one record's pressure fit / in the speed fit
        pb = {k for p in r["pressure_records"] for k in p["active_bounds"]}
        sb = {k.rsplit("_", 1)[0] for k in s["active_bounds"]}

        def fp(key, val, fmt, _b=pb):
            return f"{val:{fmt}}" + ("*" if key in _b else "")

        def fs(key, val, fmt, _b=sb):
            return f"{val:{fmt}}" + ("*" if key in _b else "")
        before = d["findings"][0]["residual_rms_before_rad_s"] if d and d["findings"] else float("nan")
        after = d["findings"][0]["residual_rms_after_rad_s"] if d and d["findings"] else float("nan")
        rows.append(
            f"| {r['name']} | {r['cycles']} | {fp('form_factor', pm['form_factor'], '.2f')} ± {ps['form_factor']:.2f} | "
            f"{fs('form_factor', s['form_factor'], '.2f')} | "
            f"{fp('duration_deg', pm['duration_deg'], '.1f')} ± {ps['duration_deg']:.1f} | "
            f"{fs('duration_deg', s['duration_deg'], '.1f')} | "
            f"{fp('cf_heat', pm['cf_heat'], '.2f')} ± {ps['cf_heat']:.2f} | {fs('cf_heat', s['cf_heat'], '.2f')} | "
            f"{fp('soc_deg_atdc', pm['soc_deg_atdc'], '.1f')} | "
            f"{fp('intake_pressure_pa', pm['intake_pressure_pa'] / 1e5, '.2f')} | "
            f"{pm['imep_measured_pa'] / 1e5:.2f} / {pm['imep_model_pa'] / 1e5:.2f} / "
            f"{s['imep_pa'] / 1e5:.2f} | {pm['residual_rms_pa'] / 1e5:.2f} | {s['residual_rms_rad_s']:.2f} "
            f"({s['noise_rad_s']:.2f}) | {before:.2f} -> {after:.2f} | {d['verdict'] if d else '-'} |")
    return head + "\n".join(rows) + "\n\n* on a bound of its box (pressure: in at least one record).\n"


def plot(studies: dict, path: Path) -> None:
    os.environ.setdefault("MPLCONFIGDIR", "/tmp/mpl-crank-monitor")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in ("E0-FullLoad", "E0-HalfLoad", "E0-NoLoad") if n in studies] or list(studies)[:3]
    fig, ax = plt.subplots(2, len(names), figsize=(5 * len(names), 7), squeeze=False)
    phi = np.arange(720.0)
    for j, n in enumerate(names):
        st = studies[n]
        a = ax[0, j]
        a.plot(st.trace.mid_deg, st.trace.omega_rad_s * 30 / math.pi, "k.", ms=3, label="measured (interval means)")
        a.plot(phi, st.omega_sim_rad_s * 30 / math.pi, "r", lw=1, label="speed-based fit")
        a.set_title(f"{n}: crank speed")
        a.set_xlabel("crank angle [deg after firing TDC]")
        a.set_ylabel("speed [rpm]")
        a.legend(fontsize=7)
        b = ax[1, j]
        p = st.pressure[0]
        b.plot(p["_angle_deg"], p["_pressure_pa"] / 1e5, "k", lw=1, label="measured (mean, offset removed)")
        b.plot(np.where(phi >= 360, phi - 720, phi), p["_model_pressure_pa"] / 1e5, "r.", ms=1,
               label="pressure-based fit")
        b.set_xlim(-180, 180)
        b.set_title(f"{n}: cylinder pressure ({Path(p['source']).name})")
        b.set_xlabel("crank angle [deg ATDC]")
        b.set_ylabel("pressure [bar]")
        b.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", default=None, help="comma list like E0-FullLoad,E5-NoLoad (default: all 12)")
    ap.add_argument("--no-diagnose", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "genset"))
    ap.add_argument("--figure", default=str(ROOT / "docs" / "genset_speed_pressure.png"))
    a = ap.parse_args(argv)
    if not (DATA / "FILE_SUMMARY_derived.csv").exists():
        print(f"genset data not found at {DATA}", file=sys.stderr)
        return 2
    if a.points:
        pts = [tuple(p.split("-", 1)) for p in a.points.split(",")]
    else:
        pts = [(b, l) for b in BLENDS for l in LOADS]
    bad = [p for p in pts if len(p) != 2 or p[0] not in BLENDS or p[1] not in LOADS]
    if bad:
        print(f"unknown points {bad}; blends {list(BLENDS)}, loads {list(LOADS)}", file=sys.stderr)
        return 2
    run(pts, Path(a.out), diagnose=not a.no_diagnose, figure=Path(a.figure) if a.figure else None,
        log=lambda s: print(s, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
