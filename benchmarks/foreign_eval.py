"""The method on recordings it did not make: the 8 foreign-bench recordings (README "foreign bench").

Reads ../shared/data/foreign-bench (an independent bench simulator's recordings with their
truth; validation data, not part of the repository, never copied), runs per recording

1. identification (``monitor identify --json``: compression ratio from cranking, per-cylinder
   Wiebe m, duration, CF, MFB50 of the steady fired segment),
2. diagnosis (``monitor diagnose --json``: verdict and findings),

and writes a table of truth vs identified and verdict vs hidden effect, with the acceptance
checks (MFB50 within 1 deg CA, 10-90 burn angle within 5 %, CR within 0.5 %, CF within 10 %,
verdict correct), to ``<out>/foreign_eval.json`` and ``<out>/foreign_eval.md``.

    python -m benchmarks.foreign_eval --out benchmarks/results/foreign_eval \
        [--only foreign_01,foreign_03] [--skip-diagnose] [--data DIR]

About 30 s per identification and up to 60 s per diagnosis on 2 cores. Without the data
directory the script says so and exits 0 (skipped). It exits non-zero only when it could not
write the table; a recording whose identification or diagnosis raises gets the error text in
its row and the run goes on.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
import math
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "foreign-bench"
WIEBE_A_DEFAULT = 6.908

log = logging.getLogger("foreign_eval")

# acceptance limits of the issue
MFB50_TOL_DEG = 1.0
BURN_10_90_TOL_REL = 0.05
CR_TOL_REL = 0.005
CF_TOL_REL = 0.10

# hidden effect (TRUTH.json cases[...]["effect"]) -> the diagnosis cause it should be named
# (monitor/diagnose/diagnoser.py CAUSES)
EFFECT_CAUSE = {
    "null": "none", "none": "none", "null_partload": "none",
    "friction": "friction", "heat_transfer": "heat_transfer", "misfire": "misfire",
    "cylinder_imbalance": "cylinder_imbalance", "imbalance": "cylinder_imbalance",
    "compression_ratio": "compression_ratio", "tooth_pitch": "tooth_pitch", "runout": "runout",
    "torsional_flexibility": "torsional_flexibility", "load_ripple": "load_ripple",
}


# -- truth ---------------------------------------------------------------------------------

def wiebe_angle_deg(x: float, soc_deg: float, duration_deg: float, m: float, a: float = WIEBE_A_DEFAULT) -> float:
    """Crank angle where the Wiebe law x = 1 - exp(-a y^(m+1)), y = (theta - soc)/duration,
    reaches the mass fraction burned ``x``."""
    return soc_deg + duration_deg * (-math.log(1.0 - x) / a) ** (1.0 / (m + 1.0))


def expected_cause(effect: str | None, damaged_teeth: list | None = None) -> tuple[str | None, str]:
    """(cause the diagnosis should name, why) for a hidden effect. A wheel effect is only a
    finding when the wheel is damaged: a normal undamaged wheel, even a worse one, is 'none'."""
    if effect is None:
        return None, "no effect given"
    e = str(effect).strip().lower()
    if "wheel" in e or e in ("edge_position", "tooth_error"):
        if damaged_teeth:
            return "tooth_pitch", f"damaged wheel (teeth {damaged_teeth})"
        return "none", "an undamaged wheel is not a finding"
    if e in EFFECT_CAUSE:
        return EFFECT_CAUSE[e], f"effect {effect!r}"
    if e.startswith("null"):
        return "none", f"effect {effect!r} (no hidden effect)"
    if "imbalance" in e or e.startswith("cylinder"):
        return "cylinder_imbalance", f"effect {effect!r}"
    if "misfire" in e:
        return "misfire", f"effect {effect!r}"
    return None, f"effect {effect!r} has no cause in the catalogue"


def combustion_changed(effect: str | None) -> bool:
    """The hidden effect changes the combustion of a cylinder (misfire, imbalance / a cylinder
    burning differently): the combustion acceptance checks do not apply."""
    e = str(effect or "").lower()
    return any(w in e for w in ("misfire", "imbalance", "burn")) or e.startswith("cylinder")


def truth_from_key(key: dict, case: dict | None = None) -> dict:
    """The truth of one recording from its ``<name>.key.json`` (and its TRUTH.json case),
    each per-cylinder figure with its source."""
    case = case or {}
    tp = key.get("true_parameters", {})
    a = float(tp.get("wiebe_a", WIEBE_A_DEFAULT))
    nominal = {int(c["cylinder"]): c for c in tp.get("nominal_per_cylinder", [])}
    steady = {int(c["cylinder"]): c for c in key.get("summary", {}).get("per_cylinder", [])}
    cyls = []
    for k in sorted(set(nominal) | set(steady)):
        nom, st = nominal.get(k, {}), steady.get(k, {})
        c: dict = {"cylinder": k, "source": {}}

        def pick(name, st_key, nom_key, c=c, st=st, nom=nom):
            if st.get(st_key) is not None:
                c[name] = float(st[st_key])
                c["source"][name] = f"key summary.per_cylinder.{st_key} (steady-cycle mean)"
            elif nom.get(nom_key) is not None:
                c[name] = float(nom[nom_key])
                c["source"][name] = f"key true_parameters.nominal_per_cylinder.{nom_key} (nominal)"
            else:
                c[name] = None
                c["source"][name] = "absent"

        pick("m", "m_mean", "m")
        pick("duration_deg", "dphi_cd_mean_deg", "dphi_cd_deg")
        pick("soc_deg", "soc_mean_deg", "soc_deg")
        c["m_nominal"] = nom.get("m")
        c["duration_deg_nominal"] = nom.get("dphi_cd_deg")
        c["imep_pa"] = st.get("imep_net_mean_pa")
        c["n_cycles"] = st.get("n_cycles")
        c["n_misfires"] = st.get("n_misfires")
        if st.get("mfb50_mean_deg") is not None:
            c["mfb50_deg"] = float(st["mfb50_mean_deg"])
            c["source"]["mfb50_deg"] = "key summary.per_cylinder.mfb50_mean_deg (steady-cycle mean)"
        else:
            c["mfb50_deg"] = None
        have_law = all(c.get(q) is not None for q in ("m", "duration_deg", "soc_deg"))
        law = (f"true Wiebe law x = 1-exp(-a y^(m+1)), a = {a:g} (key true_parameters.wiebe_a), with the "
               "cylinder's m, duration and soc as sourced above")
        if c["mfb50_deg"] is None and have_law:
            c["mfb50_deg"] = wiebe_angle_deg(0.5, c["soc_deg"], c["duration_deg"], c["m"], a)
            c["source"]["mfb50_deg"] = law
        for x, name in ((0.1, "mfb10_deg"), (0.9, "mfb90_deg")):
            kk = f"{name.split('_')[0]}_mean_deg"
            if st.get(kk) is not None:
                c[name] = float(st[kk])
                c["source"][name] = f"key summary.per_cylinder.{kk} (steady-cycle mean)"
            elif have_law:
                c[name] = wiebe_angle_deg(x, c["soc_deg"], c["duration_deg"], c["m"], a)
                c["source"][name] = law
            else:
                c[name] = None
                c["source"][name] = "absent"
        c["burn_10_90_deg"] = (c["mfb90_deg"] - c["mfb10_deg"]
                               if c["mfb10_deg"] is not None and c["mfb90_deg"] is not None else None)
        cyls.append(c)
    effect = case.get("effect", key.get("effect"))
    wheel = key.get("sensing", {}).get("wheel", {})
    cause, why = expected_cause(effect, wheel.get("damaged"))
    tl = key.get("timeline_s", {})
    dur = (float(tl["end"]) - float(tl.get("recording_start", 0.0))) if "end" in tl else None
    op = key.get("operating_point", {})
    op_name = key.get("operating_point_name", case.get("operating_point"))
    op_text = op_name or ""
    if op.get("rpm") is not None:
        op_text += f" ({op['rpm']:.0f} rpm"
        if op.get("p_im") is not None:
            op_text += f", p_im {op['p_im'] / 1e5:.3g} bar"
        op_text += ")"
    return {"file": key.get("file", case.get("file")), "effect": effect,
            "description": case.get("description", key.get("description")),
            "magnitude": case.get("magnitude", key.get("magnitude", {})),
            "operating_point": op_text.strip(), "expected_cause": cause, "expected_reason": why,
            "compression_ratio": tp.get("compression_ratio"), "heat_transfer_cf": tp.get("heat_transfer_cf"),
            "wiebe_a": a, "recording_s": dur, "timeline_s": tl,
            "wheel": {k: wheel.get(k) for k in ("tooth_error_rms_deg", "runout_amplitude_deg", "damaged")},
            "cylinders": cyls}


# -- the product (one function per step: easy to change the call) ----------------------------

def run_identify(path: Path) -> dict:
    """``monitor identify --json`` of one recording."""
    from monitor.analysis import analyze_recording
    from monitor.results import summary_json

    return summary_json(analyze_recording(path, source="speed"))


def run_diagnose(path: Path) -> dict:
    """``monitor diagnose --json`` of one recording (the documented JSON)."""
    from monitor.diagnose.run import diagnose_recording, public_json

    return public_json(diagnose_recording(path))


# -- comparison (pure) --------------------------------------------------------------------------

def steady_segment(summary: dict) -> dict | None:
    """The fired segment with the most cycles (the steady state)."""
    segs = [s for s in summary.get("segments_fired") or [] if isinstance(s, dict)]
    if not segs:
        return None
    return max(segs, key=lambda s: (s.get("cycles") or s.get("cycles_identified") or 0))


def identified_from_summary(summary: dict) -> dict:
    """The figures the table compares, from the identify JSON: the steady segment's fit."""
    seg = steady_segment(summary)
    sp = (seg or {}).get("speed") or {}
    cyls = [dict(c) for c in sp.get("cylinders") or []]
    source = "segments_fired[most cycles].speed.cylinders"
    top = summary.get("cylinders") or []
    if not cyls and top:
        cyls, source = [dict(c) for c in top], "cylinders (top level)"
    elif cyls and top:
        # a top-level list of the same segment (same MFB50s) may carry keys the segment lacks
        by = {c.get("cylinder"): c for c in top}
        same = all(by.get(c.get("cylinder"), {}).get("mfb50_deg_atdc") == c.get("mfb50_deg_atdc") for c in cyls)
        if same:
            for c in cyls:
                for k, v in by.get(c.get("cylinder"), {}).items():
                    c.setdefault(k, v)
    for c in cyls:
        m10, m90 = c.get("mfb10_deg_atdc"), c.get("mfb90_deg_atdc")
        c["burn_10_90_deg"] = (m90 - m10) if m10 is not None and m90 is not None else None
    ab = sp.get("active_bounds")
    return {"compression_ratio": summary.get("compression_ratio"),
            "compression_ratio_from_cranking": summary.get("compression_ratio_from_cranking"),
            "wheel": summary.get("wheel"), "cylinders": cyls, "cylinders_source": source,
            "segment": None if seg is None else {k: seg.get(k) for k in ("operating_point", "blocks", "cycles",
                                                                          "cycles_identified", "flags", "misfires")},
            "segments_fired": len(summary.get("segments_fired") or []),
            "residual_rms_rad_s": sp.get("residual_rms_rad_s", summary.get("residual_rms_rad_s")),
            "noise_rad_s": sp.get("noise_rad_s"), "active_bounds": ab,
            "active_bounds_count": None if ab is None else len(ab),
            "problems": summary.get("problems"), "product_wall_time_s": summary.get("wall_time_s")}


def wheel_text(wheel: dict | None) -> str:
    if not wheel:
        return "n/a"
    if wheel.get("learned"):
        parts = [f"in the {wheel['phase']} phase" if wheel.get("phase") else None,
                 f"{wheel['revolutions']} rev" if wheel.get("revolutions") is not None else None,
                 f"tooth {wheel['tooth_error_rms_deg']:.3g} deg rms" if wheel.get("tooth_error_rms_deg") is not None
                 else None,
                 f"run-out {wheel['runout_rel']:.2g}" if wheel.get("runout_rel") is not None else None,
                 f"orders {wheel['engine_orders_removed']} removed" if wheel.get("engine_orders_removed") else None]
        return "yes (" + ", ".join(p for p in parts if p) + ")"
    return f"no ({wheel.get('reason', 'no reason given')})"


def _rel_pct(v, t):
    if v is None or t is None or t == 0:
        return None
    return 100.0 * (float(v) / float(t) - 1.0)


def _all_or_none(flags):
    """pass when every applicable flag passes; None when none applies."""
    fl = [f for f in flags if f is not None]
    return None if not fl else all(fl)


MODEL_DIFF_MIN_GAIN = 0.2  # "measurably closer": the distance to the truth down by a fifth


def _burn_distance(p: dict, t50: float, t_burn: float) -> tuple[float | None, float | None, float | None]:
    """(MFB50 error [deg], 10-90 burn-angle error [%], distance in units of the acceptance
    tolerances: sqrt((e50 / 1 deg)^2 + (e_burn / 5 %)^2)) of a finding's shared burn angles."""
    m10, m50, m90 = (p.get(f"mfb{f}_deg_atdc") for f in (10, 50, 90))
    if m50 is None:
        return None, None, None
    e50 = float(m50) - t50
    eb = None if m10 is None or m90 is None else 100.0 * ((float(m90) - float(m10)) - t_burn) / t_burn
    dist = math.hypot(e50 / MFB50_TOL_DEG, (eb or 0.0) / (100.0 * BURN_10_90_TOL_REL))
    return e50, eb, dist


def model_difference_gain(truth: dict, finding: dict | None) -> dict:
    """Does the extension a finding names bring the combustion parameters closer to the truth?

    Compared in convention-free figures (the truth's simulator starts combustion at ignition,
    ours after a delay): the cylinders' mean MFB50 and 10-90 burn angle before and after the
    extension (``parameters_before`` / ``parameters_after``), as one distance in units of the
    acceptance tolerances (1 deg CA, 5 %). Closer: the distance falls by at least
    ``MODEL_DIFF_MIN_GAIN`` of itself."""
    cyls = truth.get("cylinders") or []
    t50 = [c.get("mfb50_deg") for c in cyls if c.get("mfb50_deg") is not None]
    tb = [c.get("burn_10_90_deg") for c in cyls if c.get("burn_10_90_deg") is not None]
    if finding is None or not t50 or not tb:
        return {"closer": False, "why": "no accepted finding of the verdict's cause" if finding is None
                else "no truth MFB50 / burn angle"}
    t50m, tbm = sum(t50) / len(t50), sum(tb) / len(tb)
    b = _burn_distance(finding.get("parameters_before") or {}, t50m, tbm)
    a = _burn_distance(finding.get("parameters_after") or {}, t50m, tbm)
    out = {"cause": finding.get("cause"), "truth_mfb50_deg": t50m, "truth_burn_10_90_deg": tbm,
           "mfb50_error_before_deg": b[0], "mfb50_error_after_deg": a[0],
           "burn_10_90_error_before_pct": b[1], "burn_10_90_error_after_pct": a[1],
           "distance_before": b[2], "distance_after": a[2], "min_gain": MODEL_DIFF_MIN_GAIN}
    if b[2] is None or a[2] is None:
        out.update(closer=False, why="the finding carries no burn angles")
    else:
        out["closer"] = a[2] <= (1.0 - MODEL_DIFF_MIN_GAIN) * b[2]
        out["why"] = (f"distance to the truth {b[2]:.2f} -> {a[2]:.2f} tolerance units "
                      f"({'closer' if out['closer'] else 'not measurably closer'})")
    return out


def compare(truth: dict, ident: dict | None, diag: dict | None, timings: dict | None = None,
            errors: dict | None = None) -> dict:
    """One table row: truth vs identified, verdict vs hidden effect, acceptance checks.
    ``ident``: ``identified_from_summary`` of the identify JSON (None: not run / failed);
    ``diag``: the diagnosis JSON (None: not run / failed)."""
    timings = dict(timings or {})
    errors = dict(errors or {})
    eff = truth.get("effect")
    comb = combustion_changed(eff)
    row = {"file": truth.get("file"), "effect": eff, "description": truth.get("description"),
           "operating_point": truth.get("operating_point"), "expected_cause": truth.get("expected_cause"),
           "expected_reason": truth.get("expected_reason"), "combustion_changed": comb, "errors": errors}
    # -- identification ------------------------------------------------------------------
    cr_t = truth.get("compression_ratio")
    cf_t = truth.get("heat_transfer_cf")
    cyl_rows = []
    if ident is not None:
        cr = ident.get("compression_ratio")
        row["cr"] = {"identified": cr, "truth": cr_t, "error_pct": _rel_pct(cr, cr_t),
                     "from_cranking": ident.get("compression_ratio_from_cranking")}
        by = {c.get("cylinder"): c for c in ident.get("cylinders", [])}
        for tc in truth.get("cylinders", []):
            ic = by.get(tc["cylinder"], {})
            r = {"cylinder": tc["cylinder"]}
            for name, ik, tk in (("mfb50_deg", "mfb50_deg_atdc", "mfb50_deg"),
                                 ("mfb10_deg", "mfb10_deg_atdc", "mfb10_deg"),
                                 ("mfb90_deg", "mfb90_deg_atdc", "mfb90_deg")):
                iv, tv = ic.get(ik), tc.get(tk)
                r[name] = {"identified": iv, "truth": tv,
                           "error_deg": None if iv is None or tv is None else float(iv) - float(tv)}
            ib, tb = ic.get("burn_10_90_deg"), tc.get("burn_10_90_deg")
            r["burn_10_90_deg"] = {"identified": ib, "truth": tb, "error_pct": _rel_pct(ib, tb),
                                   "identified_source": "mfb90 - mfb10 (identify)" if ib is not None else "n/a "
                                   "(identify gives no mfb10/mfb90)"}
            r["m"] = {"identified": ic.get("form_factor"), "truth": tc.get("m"),
                      "error_pct": _rel_pct(ic.get("form_factor"), tc.get("m"))}
            r["duration_deg"] = {"identified": ic.get("duration_deg"), "truth": tc.get("duration_deg"),
                                 "error_pct": _rel_pct(ic.get("duration_deg"), tc.get("duration_deg"))}
            r["cf"] = {"identified": ic.get("cf_heat"), "truth": cf_t, "error_pct": _rel_pct(ic.get("cf_heat"), cf_t)}
            r["imep_pa"] = {"identified": ic.get("imep_pa"), "truth": tc.get("imep_pa"),
                            "error_pct": _rel_pct(ic.get("imep_pa"), tc.get("imep_pa"))}
            r["truth_source"] = tc.get("source", {})
            e50 = r["mfb50_deg"]["error_deg"]
            eb = r["burn_10_90_deg"]["error_pct"]
            ecf = r["cf"]["error_pct"]
            r["checks"] = {
                "mfb50_1deg": None if comb or e50 is None else abs(e50) <= MFB50_TOL_DEG,
                "burn_10_90_5pct": None if comb or eb is None else abs(eb) <= 100.0 * BURN_10_90_TOL_REL,
                "cf_10pct": None if eff == "heat_transfer" or ecf is None else abs(ecf) <= 100.0 * CF_TOL_REL,
            }
            cyl_rows.append(r)
        row["residual_rms_rad_s"] = ident.get("residual_rms_rad_s")
        row["noise_rad_s"] = ident.get("noise_rad_s")
        row["active_bounds_count"] = ident.get("active_bounds_count")
        row["active_bounds"] = ident.get("active_bounds")
        row["wheel"] = ident.get("wheel")
        row["wheel_text"] = wheel_text(ident.get("wheel"))
        row["steady_segment"] = ident.get("segment")
        row["cylinders_source"] = ident.get("cylinders_source")
        cf_ids = [c["cf"]["identified"] for c in cyl_rows if c["cf"]["identified"] is not None]
        cf_mean = sum(cf_ids) / len(cf_ids) if cf_ids else None
        row["cf_mean"] = {"identified": cf_mean, "truth": cf_t, "error_pct": _rel_pct(cf_mean, cf_t)}
    row["cylinders"] = cyl_rows
    # -- diagnosis ------------------------------------------------------------------------
    exp = truth.get("expected_cause")
    if diag is not None:
        verdict = diag.get("verdict")
        fs = diag.get("findings") or []
        row["verdict"] = verdict
        row["verdict_correct"] = None if exp is None else verdict == exp
        alts = [a.get("cause") for a in diag.get("verdict_alternatives") or []]
        row["verdict_alternatives"] = alts
        row["expected_among_alternatives"] = None if exp is None or not alts else exp in alts
        if exp == "none" and verdict not in (None, "none"):
            # the issue's rule for a case without a hidden effect: a named model difference is
            # right when its extension brings the parameters measurably closer to the truth
            named = next((f for f in fs if f.get("cause") == verdict and f.get("accepted")), None)
            md = model_difference_gain(truth, named)
            row["model_difference"] = md
            row["verdict_correct"] = bool(md.get("closer"))
        row["findings"] = [{"cause": f.get("cause"), "score": f.get("score"), "accepted": f.get("accepted")}
                           for f in fs]
        fe = next((f for f in fs if f.get("cause") == exp), None)
        row["expected_finding"] = None if fe is None else {
            "score": fe.get("score"), "accepted": fe.get("accepted"), "evidence": fe.get("evidence"),
            "parameters_before": fe.get("parameters_before"), "parameters_after": fe.get("parameters_after")}
        top = fs[0] if fs else None
        row["top_finding"] = None if top is None else {
            "cause": top.get("cause"), "score": top.get("score"), "accepted": top.get("accepted"),
            "parameters_before": top.get("parameters_before"), "parameters_after": top.get("parameters_after")}
        row["diagnosis_wheel"] = diag.get("wheel")
        row["diagnosis_noise_rad_s"] = diag.get("noise_rad_s")
        row["diagnosis_residual_rms_base_rad_s"] = diag.get("residual_rms_base_rad_s")
    else:
        row["verdict"] = None
        row["verdict_correct"] = None
    # -- timing -----------------------------------------------------------------------------
    rec_s = truth.get("recording_s")
    row["recording_s"] = rec_s
    row["wall_s"] = timings
    row["real_time_ratio"] = {k: (rec_s / v if rec_s is not None and v else None) for k, v in timings.items()}
    # -- checks per recording ---------------------------------------------------------------
    cr_err = (row.get("cr") or {}).get("error_pct")
    row["checks"] = {
        "mfb50_1deg": _all_or_none([c["checks"]["mfb50_1deg"] for c in cyl_rows]),
        "burn_10_90_5pct": _all_or_none([c["checks"]["burn_10_90_5pct"] for c in cyl_rows]),
        "cr_0p5pct": None if cr_err is None else abs(cr_err) <= 100.0 * CR_TOL_REL,
        "cf_10pct": _all_or_none([c["checks"]["cf_10pct"] for c in cyl_rows]),
        "verdict": row["verdict_correct"],
    }
    return row


CHECK_LABELS = {"mfb50_1deg": f"MFB50 within {MFB50_TOL_DEG:g} deg CA",
                "burn_10_90_5pct": f"10-90 burn angle within {100 * BURN_10_90_TOL_REL:g} %",
                "cr_0p5pct": f"CR within {100 * CR_TOL_REL:g} %",
                "cf_10pct": f"CF within {100 * CF_TOL_REL:g} %",
                "verdict": "verdict correct"}
PER_CYLINDER_CHECKS = ("mfb50_1deg", "burn_10_90_5pct", "cf_10pct")


def summarize(rows: list[dict]) -> dict:
    """Counts of every acceptance check: per cylinder where it is one, else per recording;
    'applicable' excludes n/a (not applicable, or a figure the product does not give)."""
    out = {}
    for k, label in CHECK_LABELS.items():
        if k in PER_CYLINDER_CHECKS:
            flags = [c["checks"][k] for r in rows for c in r.get("cylinders", [])]
            unit = "cylinders"
        else:
            flags = [r["checks"][k] for r in rows]
            unit = "recordings"
        app = [f for f in flags if f is not None]
        out[k] = {"label": label, "passed": sum(bool(f) for f in app), "applicable": len(app),
                  "not_applicable": len(flags) - len(app), "unit": unit}
    return out


def summary_lines(summary: dict) -> list[str]:
    return [f"{v['label']}: {v['passed']}/{v['applicable']} {v['unit']}"
            + (f" ({v['not_applicable']} n/a)" if v["not_applicable"] else "") for v in summary.values()]


# -- Markdown ----------------------------------------------------------------------------------

def _f(v, fmt=".3g", none="n/a"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return none
    return format(v, fmt)


def _pf(flag):
    return "n/a" if flag is None else ("pass" if flag else "FAIL")


def _md_cell(s) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def render_markdown(report: dict) -> str:
    rows = report["rows"]
    L = ["# foreign-bench evaluation", "",
         f"commit `{report.get('commit')}`{' (work tree dirty)' if report.get('dirty') else ''}, "
         f"{report.get('date')}; data `{report.get('data_dir')}`; "
         f"diagnosis {'skipped' if report.get('skip_diagnose') else 'run'}", ""]
    L += [f"- {s}" for s in report.get("summary_lines", [])]
    L += ["", "## Per recording", "",
          "| file | hidden effect | operating point | expected | verdict (correct?) | CR id / truth (err %) "
          "| CR from cranking | CF mean id / truth (err %) | residual / noise [rad/s] | active bounds | wheel learned "
          "| identify wall [s] (RT) | diagnose wall [s] (RT) | recording [s] | errors |",
          "|" + "---|" * 15]
    for r in rows:
        cr = r.get("cr") or {}
        cf = r.get("cf_mean") or {}
        v = r.get("verdict")
        ok = r.get("verdict_correct")
        vc = "n/a" if v is None else f"{v} ({'?' if ok is None else 'correct' if ok else 'wrong'})"
        if r.get("verdict_alternatives"):
            vc += f"; as well explained by {', '.join(r['verdict_alternatives'])}"
        md = r.get("model_difference")
        if md:
            vc += f"; a model difference: {md.get('why')}"
        w, rt = r.get("wall_s", {}), r.get("real_time_ratio", {})

        def step(k, w=w, rt=rt):
            return "n/a" if w.get(k) is None else f"{w[k]:.1f} ({_f(rt.get(k), '.2f')})"
        res = r.get("residual_rms_rad_s")
        L.append("| " + " | ".join(_md_cell(x) for x in (
            r["file"], r.get("effect"), r.get("operating_point"), r.get("expected_cause"), vc,
            f"{_f(cr.get('identified'), '.3f')} / {_f(cr.get('truth'), '.3f')} ({_f(cr.get('error_pct'), '+.2f')})"
            if cr else "n/a",
            "n/a" if not cr else ("yes" if cr.get("from_cranking") else "no (declared)"),
            f"{_f(cf.get('identified'), '.3f')} / {_f(cf.get('truth'), '.3g')} ({_f(cf.get('error_pct'), '+.1f')})"
            if cf else "n/a",
            "n/a" if res is None else f"{_f(res, '.2e')} / {_f(r.get('noise_rad_s'), '.2e')}",
            _f(r.get("active_bounds_count"), "d"), r.get("wheel_text", "n/a"),
            step("identify"), step("diagnose"), _f(r.get("recording_s"), ".2f"),
            "; ".join(f"{k}: {e}" for k, e in (r.get("errors") or {}).items()) or "-")) + " |")
    L += ["", "## Per cylinder (errors: identified - truth)", "",
          "| file | cyl | MFB50 id / truth [deg] | MFB50 err [deg] | 10-90 id / truth [deg] | 10-90 err [%] "
          "| m id / truth | duration id / truth [deg] | CF id / truth (err %) |", "|" + "---|" * 9]
    for r in rows:
        for c in r.get("cylinders", []):
            m50, b, m, d, cf = c["mfb50_deg"], c["burn_10_90_deg"], c["m"], c["duration_deg"], c["cf"]
            L.append("| " + " | ".join(_md_cell(x) for x in (
                r["file"], c["cylinder"], f"{_f(m50['identified'], '.2f')} / {_f(m50['truth'], '.2f')}",
                _f(m50["error_deg"], "+.2f"), f"{_f(b['identified'], '.2f')} / {_f(b['truth'], '.2f')}",
                _f(b["error_pct"], "+.1f"), f"{_f(m['identified'], '.3f')} / {_f(m['truth'], '.3f')}",
                f"{_f(d['identified'], '.2f')} / {_f(d['truth'], '.2f')}",
                f"{_f(cf['identified'], '.3f')} / {_f(cf['truth'], '.3g')} ({_f(cf['error_pct'], '+.1f')})")) + " |")
    L += ["", "## Acceptance checks", "",
          "| file | " + " | ".join(CHECK_LABELS.values()) + " |", "|" + "---|" * (1 + len(CHECK_LABELS))]
    for r in rows:
        cells = []
        for k in CHECK_LABELS:
            s = _pf(r["checks"][k])
            if k in PER_CYLINDER_CHECKS:
                fl = [c["checks"][k] for c in r.get("cylinders", []) if c["checks"][k] is not None]
                if fl:
                    s += f" ({sum(fl)}/{len(fl)})"
            cells.append(s)
        L.append(f"| {r['file']} | " + " | ".join(cells) + " |")
    L += ["", "Checks: MFB50 and 10-90 burn angle only on recordings without a combustion change "
          "(not misfire, imbalance / a cylinder burning differently; heat transfer included); CF only where "
          "heat transfer is not the hidden effect; CR and verdict on every recording. n/a: not applicable, or "
          "the product does not give the figure (10-90 burn angle needs mfb10/mfb90 from identify)."]
    srcs = sorted({f"{q}: {s}" for r in rows for c in r.get("cylinders", [])
                   for q, s in c.get("truth_source", {}).items()})
    if srcs:
        L += ["", "Truth sources (per-cylinder figures):", ""] + [f"- {s}" for s in srcs]
    L += ["", "CR and CF truth: key true_parameters.compression_ratio / heat_transfer_cf. Expected diagnosis cause: "
          "the TRUTH.json effect mapped to the diagnosis' cause catalogue (null, null_partload and an undamaged "
          "wheel: none). Identified figures: the fired segment with the most cycles. RT: real-time ratio = "
          "recording seconds (key timeline) / wall seconds of the step.", ""]
    return "\n".join(L)


# -- driver ------------------------------------------------------------------------------------

def git_info() -> tuple[str | None, bool | None]:
    try:
        c = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                           timeout=30)
        d = subprocess.run(["git", "status", "--porcelain", "--", "monitor", "replay", "benchmarks/foreign_eval.py"],
                           cwd=ROOT, capture_output=True, text=True, timeout=30)
        return (c.stdout.strip() or None), (bool(d.stdout.strip()) if d.returncode == 0 else None)
    except (OSError, subprocess.SubprocessError):
        return None, None


def finite_json(o):
    """JSON-able copy with non-finite floats as None (the JSON is written with allow_nan=False)."""
    if isinstance(o, dict):
        return {str(k): finite_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [finite_json(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if hasattr(o, "item") and callable(o.item):  # numpy scalar
        try:
            return finite_json(o.item())
        except (TypeError, ValueError):
            return str(o)
    return o


def _err_text(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


def evaluate(data: Path, names: list[str], skip_diagnose: bool) -> list[dict]:
    truth_all = json.loads((data / "TRUTH.json").read_text()).get("cases", {})
    rows = []
    for i, name in enumerate(names, 1):
        case = truth_all.get(f"{name}.mcap") or truth_all.get(name) or {}
        rec, keyp = data / f"{name}.mcap", data / f"{name}.key.json"
        errors, timings = {}, {}
        log.info("[%d/%d] %s: effect %s", i, len(names), name, case.get("effect"))
        try:
            truth = truth_from_key(json.loads(keyp.read_text()), case)
        except (OSError, ValueError, KeyError, TypeError) as e:
            log.error("%s: truth not readable: %s", name, _err_text(e))
            truth = truth_from_key({"file": name}, case)
            errors["truth"] = _err_text(e)
        ident = diag = None
        if not rec.exists():
            errors["recording"] = f"not found: {rec}"
            log.error("%s: recording not found", name)
        else:
            t0 = time.perf_counter()
            try:
                ident = identified_from_summary(run_identify(rec))
            except Exception as e:  # noqa: BLE001  (any failure goes into the row)
                errors["identify"] = _err_text(e)
                log.error("%s: identify failed: %s", name, errors["identify"])
            timings["identify"] = time.perf_counter() - t0
            log.info("%s: identify %.1f s%s", name, timings["identify"],
                     "" if ident is None else f", CR {_f(ident['compression_ratio'], '.3f')}")
            if not skip_diagnose:
                t0 = time.perf_counter()
                try:
                    diag = run_diagnose(rec)
                except Exception as e:  # noqa: BLE001
                    errors["diagnose"] = _err_text(e)
                    log.error("%s: diagnose failed: %s", name, errors["diagnose"])
                timings["diagnose"] = time.perf_counter() - t0
                log.info("%s: diagnose %.1f s%s", name, timings["diagnose"],
                         "" if diag is None else f", verdict {diag.get('verdict')}")
        try:
            row = compare(truth, ident, diag, timings, errors)
        except Exception as e:  # noqa: BLE001  (a comparison bug must not lose the other rows)
            log.exception("%s: comparison failed", name)
            row = compare(truth, None, None, timings, errors | {"compare": _err_text(e)})
        rows.append(row)
    return rows


def build_report(rows: list[dict], data: Path, skip_diagnose: bool) -> dict:
    commit, dirty = git_info()
    summ = summarize(rows)
    return {"commit": commit, "dirty": dirty, "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
            "data_dir": str(data), "skip_diagnose": skip_diagnose,
            "limits": {"mfb50_deg": MFB50_TOL_DEG, "burn_10_90_rel": BURN_10_90_TOL_REL, "cr_rel": CR_TOL_REL,
                       "cf_rel": CF_TOL_REL},
            "summary": summ, "summary_lines": summary_lines(summ), "rows": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "foreign_eval"))
    ap.add_argument("--data", default=str(DATA),
                    help="the foreign-bench directory (default ../shared/data/foreign-bench)")
    ap.add_argument("--only", default=None, help="comma list of recordings, e.g. foreign_01,foreign_03")
    ap.add_argument("--skip-diagnose", action="store_true", help="identification only")
    a = ap.parse_args(argv)
    logging.basicConfig(stream=sys.stderr, level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    data = Path(a.data)
    if not (data / "TRUTH.json").exists():
        msg = (f"foreign-eval skipped: the foreign-bench data is not at {data} (TRUTH.json missing); it is "
               "validation data outside the repository (../shared/data/foreign-bench)")
        log.warning(msg)
        print(msg)
        return 0
    try:
        cases = json.loads((data / "TRUTH.json").read_text()).get("cases", {})
    except (OSError, ValueError) as e:
        log.error("TRUTH.json not readable: %s", _err_text(e))
        return 1
    all_names = sorted(k[:-5] if k.endswith(".mcap") else k for k in cases)
    names = [n.strip().removesuffix(".mcap") for n in a.only.split(",") if n.strip()] if a.only else all_names
    unknown = [n for n in names if n not in all_names]
    if unknown:
        log.warning("not in TRUTH.json: %s (known: %s)", unknown, all_names)
    rows = evaluate(data, names, a.skip_diagnose)
    report = build_report(rows, data, a.skip_diagnose)
    out = Path(a.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        text = json.dumps(finite_json(report), indent=1, allow_nan=False, default=str)
        (out / "foreign_eval.json").write_text(text + "\n")
        (out / "foreign_eval.md").write_text(render_markdown(report))
    except (OSError, ValueError, TypeError) as e:
        log.error("could not write the table to %s: %s", out, _err_text(e))
        return 1
    for s in report["summary_lines"]:
        log.info("%s", s)
    log.info("wrote %s and %s", out / "foreign_eval.json", out / "foreign_eval.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
