"""The TU/e genset through the product's commands, as a new user would run them (issue 16).

Reads ../shared/data/tue-genset (validation data; read in place, never copied into the
project: the recordings this script writes go to ``--work``, a temporary directory by
default) and runs, per load point (E0, E5, E10, E15 x NoLoad, HalfLoad, FullLoad, all 4
Group 14 records of the point in one recording) and once for one record (E0 full load,
record 1):

1. ``monitor import-daq FILES --out X.mcap --wheel-column 2 --pressure-column 3 --json``
2. ``monitor identify X.mcap --source pressure --json``
3. ``monitor identify X.mcap --source speed --json``
4. ``monitor diagnose X.mcap --json`` (when it exits 1, also ``--cycles-per-block 5``,
   recorded apart as a second attempt; the default's exit code and error stay in the table)

each through ``monitor.cli.main([...])`` in this process with stdout/stderr captured, and
writes ``<out>/genset_product.json`` and ``<out>/genset_product.md``: per load point the
records and cycles, the pressure channel's measured net IMEP (closed p dV integral of the
recording's pressure cycles, ``monitor.diagnose.signatures.pressure_imep``; and the
diagnosis' own ``pressure_channel`` block), the pressure-fit and speed-fit parameters with
the ones on a bound, speed against pressure / measured figures, the diagnosis verdict and
findings, wall times, every command's exit code and error text.

    python -m benchmarks.genset_product [--out DIR] [--work DIR] [--only E0-FullLoad,...]
        [--no-single] [--skip-diagnose] [--data DIR]

About 40-90 s per load point on the shared 2-core machine. Without the data directory the
script says so and exits 0 (skipped). A command that fails gets its exit code and error text
in the row and the run goes on; the script does not fix or work around the product.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import io
import json
import math
import shlex
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "tue-genset"
FUELS = ("E0", "E5", "E10", "E15")
LOADS = ("NoLoad", "HalfLoad", "FullLoad")
LOAD_POINTS = tuple(f"{f}-{ld}" for f in FUELS for ld in LOADS)
SINGLE = ("E0-FullLoad", 1)  # the one-record case: E0 full load, record 1
IMPORT_FLAGS = ["--wheel-column", "2", "--pressure-column", "3"]
DIAGNOSE_FALLBACK_BLOCK = 5
# fit_pressure's default box (monitor/identify/pressure.py, as monitor identify calls it):
# relative half-widths around the start values, CF started at 1, the offset at 0 +- 5 bar
PRESSURE_REL_BOX = {"form_factor": 0.4, "duration_deg": 0.1, "cf_heat": 0.4}
PRESSURE_OFFSET_BOX_PA = 5e5
BOUND_TOL_REL = 1e-4  # of the box width
STDERR_KEEP = 4000


def have_data(data: Path = DATA) -> bool:
    return (data / "Group 14").is_dir()


def record_files(point: str, data: Path = DATA) -> list[Path]:
    """The Group 14 records of a load point ``"E0-FullLoad"``, sorted by name."""
    fuel, load = point.split("-", 1)
    if fuel not in FUELS or load not in LOADS:
        raise ValueError(f"unknown load point {point!r}; choose from {', '.join(LOAD_POINTS)}")
    return sorted((data / "Group 14" / fuel / f"{fuel}{load}").glob("*.txt.gz"))


# -- the product ------------------------------------------------------------------------------

def run_cli(argv: list[str]) -> dict:
    """``monitor ARGV`` through ``monitor.cli.main`` in this process: exit code, stdout's JSON
    (None if it printed none), stderr text, wall time, and the shell command that repeats it."""
    from monitor import cli

    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    exc_text = None
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse --help and the like
        rc = exc.code if isinstance(exc.code, int) else 2
    except Exception as exc:  # a traceback escaped the CLI: that is a finding, keep it
        rc = None
        exc_text = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
    wall = time.perf_counter() - t0
    text = out.getvalue()
    parsed, parse_error = None, None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if lines:
        try:
            parsed = json.loads(lines[-1])
        except json.JSONDecodeError as exc:
            parse_error = f"stdout is not JSON: {exc}"
    stderr = err.getvalue()
    if exc_text:
        stderr += ("\n" if stderr else "") + exc_text
    return {"command": shlex.join(["monitor", *[str(a) for a in argv]]), "exit_code": rc, "wall_s": wall,
            "stderr": stderr[-STDERR_KEEP:].strip(), "json": parsed, "json_error": parse_error,
            "uncaught_exception": exc_text is not None}


def _strip(run: dict) -> dict:
    return {k: v for k, v in run.items() if k != "json"}


def error_text(run: dict) -> str:
    """The command's error in one line ('' when it gave a result)."""
    if run["exit_code"] == 0 and run["json"] is not None:
        return ""
    if run.get("json_error"):
        return run["json_error"]
    lines = [ln for ln in run["stderr"].splitlines() if ln.strip()]
    return lines[0] if lines else f"exit {run['exit_code']} without a message"


# -- what the JSON says ------------------------------------------------------------------------

def _f(x):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else float(x)


def _pct(a, b):
    a, b = _f(a), _f(b)
    return None if a is None or b is None or b == 0 else 100.0 * (a - b) / b


def measured_imep(recording: Path, import_report: dict | None) -> dict:
    """The pressure channel's net IMEP from the recording itself (closed p dV integral of every
    pressure cycle, ``pressure_imep``; mean over the burning cycles, ``pressure_channel_summary``),
    over all records and per record (cycles grouped by the records' log-time windows)."""
    from monitor.diagnose.signatures import pressure_channel_summary, pressure_imep
    from replay.reader import read_recording

    rec = read_recording(recording)
    im = pressure_imep(rec.engine, rec.pressure)
    if not im:
        return {"imep_bar": None, "cycles": 0, "text": "no pressure cycles in the recording"}
    summ = pressure_channel_summary(im)
    c1 = summ["cylinders"][min(summ["cylinders"])]
    out = {"imep_bar": summ["imep_bar"], "cycles": c1["cycles"], "burning_cycles": c1["cycles"] - c1["misfiring_cycles"],
           "non_burning_cycles": c1["misfiring_cycles"], "cov": c1["cov"],
           "text": "closed p dV integral of every pressure cycle in the recording at the import's gain; mean over "
                   "the cycles that burned (monitor.diagnose.signatures.pressure_imep / pressure_channel_summary)"}
    files = ((import_report or {}).get("recording") or {}).get("files") or []
    durs = {f.get("source"): f.get("duration_s") for f in (import_report or {}).get("files") or []}
    per = []
    for f in files:
        t0 = float(f.get("bench_start_s", 0.0))
        t1 = t0 + float(durs.get(f.get("source")) or 0.5)
        cyc = [c for c in rec.pressure if t0 - 0.05 <= c.log_time_ns / 1e9 <= t1 + 0.05]
        sub = pressure_imep(rec.engine, cyc)
        if sub:
            s = pressure_channel_summary(sub)
            s1 = s["cylinders"][min(s["cylinders"])]
            per.append({"file": Path(f["source"]).name, "imep_bar": s["imep_bar"], "cycles": s1["cycles"],
                        "non_burning_cycles": s1["misfiring_cycles"]})
        else:
            per.append({"file": Path(f["source"]).name, "imep_bar": None, "cycles": 0})
    out["per_record"] = per
    return out


def pressure_box(engine_cfg, op_json: dict, compression_ratio: float | None) -> dict:
    """The box ``fit_pressure`` used (its defaults as ``monitor identify`` calls it): m and
    duration around ``fired_start_values`` of the segment's operating point, CF around 1,
    the offset around 0."""
    from monitor.worker import inputs_from_op
    from monitor.identify.pressure import fired_start_values
    from monitor.signal.types import OperatingPoint

    cfg = engine_cfg if compression_ratio is None else engine_cfg.replace(engine={"compression_ratio": compression_ratio})
    op = OperatingPoint.from_json({k: v for k, v in op_json.items() if v is not None})
    m0, d0 = fired_start_values(cfg, inputs_from_op(op))
    rb = PRESSURE_REL_BOX
    return {"form_factor": (m0 * (1 - rb["form_factor"]), m0 * (1 + rb["form_factor"])),
            "duration_deg": (d0 * (1 - rb["duration_deg"]), d0 * (1 + rb["duration_deg"])),
            "cf_heat": (1.0 - rb["cf_heat"], 1.0 + rb["cf_heat"]),
            "offset_pa": (-PRESSURE_OFFSET_BOX_PA, PRESSURE_OFFSET_BOX_PA)}


def on_bound(values: dict, box: dict) -> dict:
    out = {}
    for k, (lo, hi) in box.items():
        v = _f(values.get(k))
        if v is None:
            continue
        tol = BOUND_TOL_REL * (hi - lo)
        if v <= lo + tol:
            out[k] = "lower"
        elif v >= hi - tol:
            out[k] = "upper"
    return out


def pressure_fit_summary(summary: dict | None, engine_cfg) -> dict | None:
    """Cylinder 1's pressure fit of the steady segment (identify's top level) and of every
    fired segment, with the parameters on a bound of the box."""
    if not summary:
        return None
    cr = summary.get("compression_ratio")

    def one(seg_op: dict, p: dict) -> dict:
        box = pressure_box(engine_cfg, seg_op, cr)
        return {"m": p.get("form_factor"), "duration_deg": p.get("duration_deg"), "cf": p.get("cf_heat"),
                "offset_bar": _f(p.get("offset_pa")) / 1e5 if p.get("offset_pa") is not None else None,
                "tdc_shift_deg": p.get("tdc_shift_deg"),
                "residual_rms_bar": _f(p.get("residual_rms_pa")) / 1e5 if p.get("residual_rms_pa") is not None else None,
                "stderr": p.get("stderr"), "iterations": p.get("iterations"), "fit_wall_s": p.get("wall_time_s"),
                "on_bound": on_bound(p, box), "box": {k: list(v) for k, v in box.items()}}

    segs = []
    for i, s in enumerate(summary.get("segments_fired") or []):
        p = (s.get("pressure") or {}).get("1")
        if p:
            segs.append({"segment": i, "cycles": s.get("cycles"), "speed_rpm": s.get("operating_point", {}).get("speed_rpm"),
                         **one(s.get("operating_point") or {}, p)})
    i0 = summary.get("steady_segment")
    top = next((s for s in segs if s["segment"] == i0), None)
    return {"steady_segment": i0, "steady": top, "segments": segs}


def speed_fit_summary(summary: dict | None) -> dict | None:
    if not summary:
        return None
    segs = []
    for i, s in enumerate(summary.get("segments_fired") or []):
        sp = s.get("speed") or {}
        cyls = sp.get("cylinders") or []
        if not cyls:
            continue
        c = cyls[0]
        segs.append({"segment": i, "cycles": s.get("cycles"), "cycles_identified": s.get("cycles_identified"),
                     "speed_rpm": sp.get("mean_speed_rpm"), "m": c.get("form_factor"),
                     "duration_deg": c.get("duration_deg"), "cf": c.get("cf_heat"),
                     "imep_bar": _f(c.get("imep_pa")) / 1e5 if c.get("imep_pa") is not None else None,
                     "mfb50_deg_atdc": c.get("mfb50_deg_atdc"), "mfb50_stderr_deg": c.get("mfb50_deg_atdc_stderr"),
                     "burn_10_90_deg": c.get("burn_10_90_deg"), "soc_deg_atdc": c.get("soc_deg_atdc"),
                     "stderr": {k: c.get(f"{k}_stderr") for k in ("form_factor", "duration_deg", "cf_heat")},
                     "residual_rms_rad_s": sp.get("residual_rms_rad_s"), "noise_rad_s": sp.get("noise_rad_s"),
                     "active_bounds": sp.get("active_bounds") or {}, "iterations": sp.get("iterations"),
                     "fit_wall_s": sp.get("wall_time_s"), "load_torque": s.get("load_torque"),
                     "flags": s.get("flags")})
    i0 = summary.get("steady_segment")
    top = next((s for s in segs if s["segment"] == i0), None)
    return {"steady_segment": i0, "steady": top, "segments": segs, "wheel": summary.get("wheel"),
            "problems": summary.get("problems")}


def diagnosis_summary(d: dict | None, top: int = 3) -> dict | None:
    if not d:
        return None
    fs = d.get("findings") or []
    return {"verdict": d.get("verdict"),
            "top_findings": [{"cause": f.get("cause"), "score": f.get("score"), "accepted": f.get("accepted"),
                              "residual_rms_before_rad_s": f.get("residual_rms_before_rad_s"),
                              "residual_rms_after_rad_s": f.get("residual_rms_after_rad_s"),
                              "extension": f.get("extension")} for f in fs[:top]],
            "findings": len(fs), "noise_rad_s": d.get("noise_rad_s"),
            "residual_rms_base_rad_s": d.get("residual_rms_base_rad_s"), "base_parameters": d.get("base_parameters"),
            "pressure_channel": d.get("pressure_channel"), "wheel": d.get("wheel"),
            "data_quality": (d.get("data_quality") or {}).get("findings"), "wall_time_s": d.get("wall_time_s")}


def segments_text(summary: dict | None) -> list:
    return (summary or {}).get("segments") or []


# -- one load point -----------------------------------------------------------------------------

def run_load_point(name: str, files: list[Path], work: Path, *, diagnose: bool = True) -> dict:
    """Import ``files`` into ``work/<name>.mcap`` and run identify (pressure, speed) and
    diagnose on it through the CLI; the row of the table."""
    from monitor.engine.config import load_engine

    work.mkdir(parents=True, exist_ok=True)
    mcap = work / f"{name}.mcap"
    row: dict = {"load_point": name, "records": len(files), "files": [f.name for f in files],
                 "recording": str(mcap), "commands": {}, "failures": []}
    t_all = time.perf_counter()

    def note(key: str, run: dict) -> dict:
        row["commands"][key] = _strip(run)
        if error_text(run):
            row["failures"].append({"step": key, "command": run["command"], "exit_code": run["exit_code"],
                                    "error": error_text(run)})
        return run

    imp = note("import_daq", run_cli(["import-daq", *[str(f) for f in files], "--out", str(mcap), "--overwrite",
                                      *IMPORT_FLAGS, "--json"]))
    rep = imp["json"]
    if rep is not None:
        per = rep.get("files") or []
        row["import"] = {"cycles": sum(int(f.get("cycles") or 0) for f in per),
                         "pressure_cycles": (rep.get("recording") or {}).get("pressure_cycles"),
                         "modes": {m: sum(int((f.get("modes") or {}).get(m, 0)) for f in per) for m in ("fired", "motored")},
                         "notes": rep.get("notes"),
                         "per_file": [{"file": Path(f.get("source", "")).name, "cycles": f.get("cycles"),
                                       "modes": f.get("modes"), "speed_rpm": f.get("speed_rpm"),
                                       "revolutions": f.get("revolutions"), "pattern_errors": f.get("pattern_errors"),
                                       "weak_tooth_lost": f.get("weak_tooth_lost")} for f in per]}
    if imp["exit_code"] != 0 or not mcap.exists():
        row["wall_s"] = {"total": time.perf_counter() - t_all}
        return row
    try:
        row["measured_imep"] = measured_imep(mcap, rep)
    except Exception as exc:  # reading our own import back failed: a finding
        row["measured_imep"] = {"imep_bar": None, "error": f"{type(exc).__name__}: {exc}"}
        row["failures"].append({"step": "measured_imep", "command": f"read_recording({mcap})", "exit_code": None,
                                "error": f"{type(exc).__name__}: {exc}"})
    cfg = load_engine(ROOT / "monitor" / "engine" / "data" / "genset_gx200.toml")
    idp = note("identify_pressure", run_cli(["identify", str(mcap), "--source", "pressure", "--json"]))
    ids = note("identify_speed", run_cli(["identify", str(mcap), "--source", "speed", "--json"]))
    row["segments"] = segments_text(ids["json"] or idp["json"])
    row["pressure_fit"] = pressure_fit_summary(idp["json"], cfg)
    row["speed_fit"] = speed_fit_summary(ids["json"])
    row["identify_per_cylinder"] = {
        "pressure": bool(idp["json"] and (idp["json"].get("pressure") or {}).get("1")),
        "speed": bool(ids["json"] and ids["json"].get("cylinders"))}
    if diagnose:
        dg = note("diagnose", run_cli(["diagnose", str(mcap), "--json"]))
        row["diagnosis"] = diagnosis_summary(dg["json"])
        row["diagnosis_command"] = "default"
        if dg["exit_code"] == 1:
            dg2 = run_cli(["diagnose", str(mcap), "--json", "--cycles-per-block", str(DIAGNOSE_FALLBACK_BLOCK)])
            row["commands"]["diagnose_fallback"] = _strip(dg2)
            if error_text(dg2):
                row["failures"].append({"step": "diagnose_fallback", "command": dg2["command"],
                                        "exit_code": dg2["exit_code"], "error": error_text(dg2)})
            else:
                row["diagnosis"] = diagnosis_summary(dg2["json"])
                row["diagnosis_command"] = f"--cycles-per-block {DIAGNOSE_FALLBACK_BLOCK} (the default exited 1)"
    ps = (row.get("pressure_fit") or {}).get("steady") or {}
    ss = (row.get("speed_fit") or {}).get("steady") or {}
    meas = (row.get("measured_imep") or {}).get("imep_bar")
    row["compare"] = {"speed_imep_vs_measured_pct": _pct(ss.get("imep_bar"), meas),
                      "m_speed_vs_pressure_pct": _pct(ss.get("m"), ps.get("m")),
                      "duration_speed_vs_pressure_pct": _pct(ss.get("duration_deg"), ps.get("duration_deg")),
                      "same_steady_segment": (row.get("pressure_fit") or {}).get("steady_segment")
                      == (row.get("speed_fit") or {}).get("steady_segment"),
                      "text": "the steady fired segment of each identify run (its top-level result); measured IMEP "
                              "over all burning cycles of the recording"}
    row["wall_s"] = {k: v["wall_s"] for k, v in row["commands"].items()} | {"total": time.perf_counter() - t_all}
    return row


# -- table ---------------------------------------------------------------------------------------

def _n(x, fmt="{:.2f}", star=False):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return fmt.format(x) + ("*" if star else "")


def _wheel_text(w: dict | None) -> str:
    if not w:
        return "-"
    return "learned" + (f" ({w['phase']})" if w.get("phase") else "") if w.get("learned") else \
        f"not learned ({w.get('reason', '?')})"


def _bounds_text(b: dict | None) -> str:
    return ", ".join(f"{k} {v}" for k, v in (b or {}).items()) or "none"


def markdown(result: dict) -> str:
    rows = result["rows"]
    L = ["# The TU/e genset through the product (issue 16)", "",
         f"Generated {result['generated_utc']} on commit {result['commit']} by `python -m benchmarks.genset_product` "
         f"({result['wall_s']:.0f} s; uncommitted changes to monitor/ and replay/ in the working tree at the time: "
         f"{', '.join(result.get('uncommitted_product_changes') or []) or 'none'}). Commands per load point: `monitor import-daq FILES --out X.mcap "
         f"{' '.join(IMPORT_FLAGS)}` (all Group 14 records of the point in one recording; default gain of the "
         "import, 13.0 bar/V), `monitor identify X.mcap --source pressure --json`, `--source speed --json`, "
         f"`monitor diagnose X.mcap --json` (when it exits 1, also `--cycles-per-block {DIAGNOSE_FALLBACK_BLOCK}`, "
         "marked `(cpb 5)`). Recordings in a temporary directory, not in the repository.", "",
         "Pressure/speed parameters: cylinder 1 of the steady fired segment (identify's top-level result). "
         "`*` = on a bound (pressure: fit_pressure's default box around its start values, reconstructed here; "
         "speed: the fit's `active_bounds`). Measured IMEP: closed p dV integral of all the recording's pressure "
         "cycles, mean over the burning ones, at the import's default gain 13.0 bar/V (the genset study's gain "
         "is 14.46 bar/V: its IMEP is 1.112x these). The import does not peg by default (no `--peg-pa`). "
         "E0 and E5 full load: the 4th record is the engine-off record (firing, then motored).", "",
         "| point | records | cycles (import / steady seg.) | IMEP meas [bar] | p-fit m | p-fit dur [deg] | p-fit CF | "
         "p-fit offset [bar] | p-fit rms [bar] | p-fit on bound | s-fit m | s-fit dur [deg] | s-fit CF | s-fit IMEP [bar] | "
         "s-fit rms [rad/s] | s-fit bounds | MFB50 [deg ATDC] | IMEP s vs meas [%] | m s vs p [%] | dur s vs p [%] | "
         "verdict (top findings: score) | exit codes imp/idp/ids/diag |", "|" + "---|" * 22]
    for r in rows:
        ps = (r.get("pressure_fit") or {}).get("steady") or {}
        ss = (r.get("speed_fit") or {}).get("steady") or {}
        pb, sb = ps.get("on_bound") or {}, ss.get("active_bounds") or {}
        cmp_ = r.get("compare") or {}
        dg = r.get("diagnosis")
        if dg:
            tops = "; ".join(f"{f['cause']} {f['score']:.1f}" for f in dg["top_findings"])
            verdict = f"{dg['verdict']}{' (cpb 5)' if r.get('diagnosis_command') != 'default' else ''} ({tops})"
        else:
            verdict = "- (no diagnosis)" if "diagnose" in r["commands"] else "not run"
        codes = "/".join(str(r["commands"].get(k, {}).get("exit_code", "-"))
                         for k in ("import_daq", "identify_pressure", "identify_speed", "diagnose"))
        if "diagnose_fallback" in r["commands"]:
            codes += f" (cpb 5: {r['commands']['diagnose_fallback']['exit_code']})"
        cyc = f"{(r.get('import') or {}).get('cycles', '-')} / {ss.get('cycles', ps.get('cycles', '-'))}"
        L.append("| " + " | ".join([
            r["load_point"], str(r["records"]), cyc, _n((r.get("measured_imep") or {}).get("imep_bar")),
            _n(ps.get("m"), star="form_factor" in pb), _n(ps.get("duration_deg"), "{:.1f}", "duration_deg" in pb),
            _n(ps.get("cf"), star="cf_heat" in pb), _n(ps.get("offset_bar"), star="offset_pa" in pb),
            _n(ps.get("residual_rms_bar")), _bounds_text(pb),
            _n(ss.get("m"), star=any(k.startswith("form_factor") for k in sb)),
            _n(ss.get("duration_deg"), "{:.1f}", any(k.startswith("duration") for k in sb)),
            _n(ss.get("cf"), star=any(k.startswith("cf_heat") for k in sb)), _n(ss.get("imep_bar")),
            _n(ss.get("residual_rms_rad_s")), _bounds_text(sb), _n(ss.get("mfb50_deg_atdc"), "{:.1f}"),
            _n(cmp_.get("speed_imep_vs_measured_pct"), "{:+.1f}"), _n(cmp_.get("m_speed_vs_pressure_pct"), "{:+.1f}"),
            _n(cmp_.get("duration_speed_vs_pressure_pct"), "{:+.1f}"), verdict, codes]) + " |")
    L += ["", "## Pressure channel in the diagnosis, segments, wall times", "",
          "| point | diag. pressure_channel IMEP [bar] (cycles) | model IMEP base [bar] | pressure-to-speed split | "
          "measured IMEP per record [bar] | fired segments (cycles) | s-fit IMEP per segment [bar] | "
          "p-fit m per segment | p-fit TDC shift [deg] | s-fit noise [rad/s] | wheel (speed identify) | "
          "diagnosis base rms / noise [rad/s] | wall import/idp/ids/diag(/cpb 5) [s] | files |", "|" + "---|" * 14]
    for r in rows:
        dg = r.get("diagnosis") or {}
        pc = dg.get("pressure_channel") or {}
        cyl = (pc.get("cylinders") or {})
        c1 = cyl.get("1") or cyl.get(1) or {}
        split = {k: v for k, v in pc.items() if k not in ("cylinders", "imep_bar", "imep_spread_rel", "misfiring_cycles",
                                                          "imep_model_base_bar")}
        split_txt = ", ".join(f"{k} {_n(v, '{:.3g}') if isinstance(v, (int, float)) else v}" for k, v in split.items()) \
            if split else ("absent (no measured load torque in the recording)" if pc else "-")
        per_rec = ", ".join(_n(p.get("imep_bar")) for p in (r.get("measured_imep") or {}).get("per_record", []))
        sf = (r.get("speed_fit") or {}).get("segments") or []
        pf = (r.get("pressure_fit") or {}).get("segments") or []
        w = r.get("wall_s") or {}
        walls = "/".join(_n(w.get(k), "{:.1f}") for k in ("import_daq", "identify_pressure", "identify_speed", "diagnose"))
        if "diagnose_fallback" in w:
            walls += f"/{w['diagnose_fallback']:.1f}"
        L.append("| " + " | ".join([
            r["load_point"], f"{_n(pc.get('imep_bar'))} ({c1.get('cycles', '-')})" if pc else "-",
            _n(pc.get("imep_model_base_bar")), split_txt, per_rec or "-",
            ", ".join(str(s.get("cycles")) for s in segments_text({"segments": r.get("segments")}) if s.get("mode") == "fired") or "-",
            ", ".join(_n(s.get("imep_bar")) for s in sf) or "-", ", ".join(_n(s.get("m")) for s in pf) or "-",
            _n(((r.get("pressure_fit") or {}).get("steady") or {}).get("tdc_shift_deg")),
            _n(((r.get("speed_fit") or {}).get("steady") or {}).get("noise_rad_s")),
            _wheel_text((r.get("speed_fit") or {}).get("wheel")),
            f"{_n(dg.get('residual_rms_base_rad_s'))} / {_n(dg.get('noise_rad_s'))}" if dg else "-",
            walls, ", ".join(r["files"])]) + " |")
    fails = [(r["load_point"], f) for r in rows for f in r["failures"]]
    L += ["", "## Failures (exit code, error text, command to reproduce)", ""]
    if not fails:
        L.append("None.")
    for lp, f in fails:
        L.append(f"- **{lp}**, {f['step']}: exit {f['exit_code']}: {f['error']}  ")
        L.append(f"  `{f['command']}`")
    L += ["", "## Results on a bound or off the measurement (from the rows above; command to reproduce)", ""]
    n0 = len(L)
    for r in rows:
        ps = (r.get("pressure_fit") or {}).get("steady") or {}
        ss = (r.get("speed_fit") or {}).get("steady") or {}
        cmds = r["commands"]
        if ps.get("on_bound"):
            L.append(f"- **{r['load_point']}** pressure fit on a bound ({_bounds_text(ps['on_bound'])}), residual "
                     f"{_n(ps.get('residual_rms_bar'))} bar rms: `{cmds['identify_pressure']['command']}`")
        if ss.get("active_bounds"):
            L.append(f"- **{r['load_point']}** speed fit on a bound ({_bounds_text(ss['active_bounds'])}), residual "
                     f"{_n(ss.get('residual_rms_rad_s'))} rad/s rms: `{cmds['identify_speed']['command']}`")
        e = (r.get("compare") or {}).get("speed_imep_vs_measured_pct")
        if e is not None and abs(e) > 10.0:
            L.append(f"- **{r['load_point']}** speed-fit IMEP {_n(ss.get('imep_bar'))} bar against "
                     f"{_n((r.get('measured_imep') or {}).get('imep_bar'))} bar measured ({e:+.1f} %)")
    if len(L) == n0:
        L.append("None.")
    L += ["", "Reproduce a recording: the `import_daq` command of its row in genset_product.json "
              "(`commands.import_daq.command`).", ""]
    return "\n".join(L)


def _finite(x):
    """JSON without NaN/inf (None instead)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except Exception:  # pragma: no cover
        return "unknown"


def _dirty() -> list[str]:
    """Uncommitted changes to the product code (monitor/, replay/) at run time: the results are
    of the working tree, which other developers share."""
    try:
        out = subprocess.run(["git", "status", "--short", "--", "monitor", "replay"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
    except Exception:  # pragma: no cover
        return ["unknown"]
    return [ln.strip() for ln in out.splitlines() if ln.strip()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "genset_product")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "genset_product",
                    help="where the imported recordings go (never the repository)")
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--only", default="", help="comma-separated load points (E0-FullLoad,...)")
    ap.add_argument("--no-single", action="store_true", help="skip the one-record case")
    ap.add_argument("--skip-diagnose", action="store_true")
    a = ap.parse_args(argv)
    if not have_data(a.data):
        print(f"genset_product: {a.data} not found: skipped")
        return 0
    points = [p.strip() for p in a.only.split(",") if p.strip()] or list(LOAD_POINTS)
    t0 = time.perf_counter()
    rows = []
    jobs = []
    if not a.no_single:
        lp, k = SINGLE
        jobs.append((f"{lp}-record{k}", record_files(lp, a.data)[k - 1:k]))
    jobs += [(p, record_files(p, a.data)) for p in points]
    for name, files in jobs:
        print(f"{name}: {len(files)} record(s) ...", flush=True)
        r = run_load_point(name, files, a.work, diagnose=not a.skip_diagnose)
        ps = (r.get("pressure_fit") or {}).get("steady") or {}
        ss = (r.get("speed_fit") or {}).get("steady") or {}
        print(f"  IMEP meas {_n((r.get('measured_imep') or {}).get('imep_bar'))} bar, p-fit m {_n(ps.get('m'))} "
              f"rms {_n(ps.get('residual_rms_bar'))} bar, s-fit IMEP {_n(ss.get('imep_bar'))} bar, verdict "
              f"{(r.get('diagnosis') or {}).get('verdict')}, {len(r['failures'])} failure(s), "
              f"{r['wall_s']['total']:.0f} s", flush=True)
        rows.append(r)
    result = {"generated_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "commit": _commit(),
              "uncommitted_product_changes": _dirty(), "data": str(a.data), "work": str(a.work), "import_flags": IMPORT_FLAGS,
              "wall_s": time.perf_counter() - t0, "rows": rows}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "genset_product.json").write_text(json.dumps(_finite(result), indent=1, allow_nan=False, default=str) + "\n")
    (a.out / "genset_product.md").write_text(markdown(result))
    print(f"wrote {a.out / 'genset_product.json'} and {a.out / 'genset_product.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
