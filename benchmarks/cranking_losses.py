"""Cranking: can the trace tell the compression ratio from blow-by, crevice and heat transfer? (issue 15)

The compression ratio (CR) fit on the cranking phase (``fit_compression_ratio``) holds
blow-by (ring-gap area), crevice volume and heat transfer (CF) at the engine file's values.
An engine with other losses then gives a biased CR (foreign bench: +4.6..+5.8 %). This
benchmark frees the losses jointly with the CR (``free=``) and asks whether the cranking
trace separates them:

1. ``jacobian``: sensitivities of the model crank speed (250 rpm, reference engine, no
   measurement operator) to ln CR and to each loss factor, their symmetric/antisymmetric
   parts about cylinder-1 TDC, and the correlations of every parameter pair/set that a
   least-squares fit on that trace would have (independent of the noise level).
2. ``bench``: our bench (the same physics as the estimator) with a known truth: engine
   files with CR ``CR_TRUE`` and ring-gap area / crevice fraction from ``GAPS_MM2`` x
   ``CREVICES``, recorded by ``monitor bench`` for 3 (1.5 s) and 8 (4 s) cranking cycles,
   with the default production wheel and with ``--perfect-wheel``, seeds 0..2; identified
   with the shipped engine file (CR 9.2, 0.08 mm2, 0.015), the averaged cranking cycle
   exactly as ``analyze_recording`` gets it, by every fit in ``FITS``.
3. ``foreign``: the 8 foreign-bench recordings (a check only: nothing here is chosen from
   them), CR-only and joint against the CR in their key files.

4. ``crank_torques``: two crank-side torques of the foreign simulator that our cranking model
   leaves out (its starter's falling torque line, its valve springs), read by the fits to
   first order (``crank_torques``).

Findings (results/cranking_losses/cranking_losses.md):

* The crevice volume acts on the cranking trace as clearance volume (correlation with
  ln CR 0.9995): +-0.015 of crevice fraction reads as -+1.6 % CR. Freed jointly with CR and
  blow-by it is recovered only with a perfect wheel; with a production wheel it runs off
  (CR errors up to 8 %).
* Blow-by is separable from CR on our bench (correlation 0.95; its signature is partly
  antisymmetric about TDC): with a perfect wheel CR+gap recovers CR to 0.02 % and the
  ring-gap factor to 0.01 wherever the crevice is the engine file's; with the production
  wheel the wheel's pattern scatters CR by -0.9..+0.6 % (CR-only: the blow-by bias, -3.4..
  +2.4 %). 1 complete cycle (1.5 s) and 6 (4 s) give the same: the error is systematic.
* On the foreign bench the joint fits move CR the wrong way (CR+gap +5..+8.5 %, against
  +4.6..+5.8 % CR-only) with a ring-gap factor of 1.2..2.6 where the truth has no blow-by:
  the antisymmetric channel there holds something else. A falling starter torque line
  (the foreign key's) reads, to first order, as ring-gap factor +4 and CR +9 % in the CR+gap
  fit while it leaves the CR-only fit alone (-0.3 %): freeing blow-by from cranking needs the
  starter's torque-speed line in the model (a real DC starter has one).

Run: ``python -m benchmarks.cranking_losses --out benchmarks/results/cranking_losses``
(``--quick``: seed 0 only; ``--jobs N``: recordings in N processes).
"""
from __future__ import annotations

import argparse
import itertools
import json
import logging
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FOREIGN = ROOT.parent / "shared" / "data" / "foreign-bench"
log = logging.getLogger("cranking_losses")

CR_TRUE = 9.5  # the estimator's engine file says 9.2: the fit does not start at the truth
GAPS_MM2 = (0.0, 0.08, 0.2)
CREVICES = (0.0, 0.015, 0.03)
CRANKING_CYCLES = {"1.5s": 3, "4s": 8}
WHEELS = ("production", "perfect")
SEEDS = (0, 1, 2)
FITS = {"cr": (), "cr+gap": ("ring_gap_area_mm2",), "cr+crevice": ("crevice_volume_fraction",),
        "cr+cf": ("cf_heat",), "cr+gap+crevice": ("ring_gap_area_mm2", "crevice_volume_fraction"),
        "cr+gap+cf": ("ring_gap_area_mm2", "cf_heat"),
        "cr+gap+crevice+cf": ("ring_gap_area_mm2", "crevice_volume_fraction", "cf_heat")}
TOL_PCT = 0.5  # issue 15: CR within 0.5 %


def engine_file(path: Path, cr: float, gap_mm2: float, crevice: float) -> Path:
    """The shipped engine file with this CR, ring-gap area and crevice fraction."""
    src = (ROOT / "monitor" / "engine" / "data" / "m202.toml").read_text("utf-8")
    text = src.replace("compression_ratio = 9.2 ", f"compression_ratio = {cr} ")
    if cr != 9.2 and text == src:
        raise RuntimeError("m202.toml: compression_ratio line not found")
    path.write_text(text + f"\n[model]\ncrevice_volume_fraction = {crevice}\nring_gap_area_mm2 = {gap_mm2}\n")
    return path


def record(out: Path, engine: Path, cycles: int, wheel: str, seed: int) -> Path:
    """A ``monitor bench`` recording: cranking at 250 rpm, then a short fired phase."""
    from monitor.cli import main as cli

    argv = ["bench", "--out", str(out), "--overwrite", "--engine", str(engine), "--cranking-cycles", str(cycles),
            "--speed-rpm", "800", "--seconds", "0.2", "--ramp-cycles", "1", "--seed", str(seed)]
    if cli(argv + (["--perfect-wheel"] if wheel == "perfect" else [])) != 0:
        raise RuntimeError(f"monitor bench {argv} failed")
    return out


def cranking_cycle(path: Path):
    """The averaged cranking cycle of a recording as ``analyze_recording`` gets it."""
    from monitor.analysis import SignalOptions, segment_events
    from monitor.worker import inputs_from_op
    from replay.reader import read_recording

    rec = read_recording(path)
    segs, _ = segment_events(rec.engine, rec.events, SignalOptions(cycles_per_block=20, pitch_learning="off"))
    crank = [s for s in segs if s.mode == "cranking" and s.blocks]
    if not crank:
        return None
    s = max(crank, key=lambda s: sum(b.cycles_used for b in s.blocks))
    om, lam, n = s.mean_omega()
    return rec, om, lam, n, inputs_from_op(s.op)


def run_fits(cfg, om, lam, op, fits=FITS) -> dict:
    from monitor.identify.cranking import fit_compression_ratio
    from monitor.identify.measurement import MeasurementOperator

    out = {}
    for name, free in fits.items():
        f = fit_compression_ratio(cfg, om, op, measurement=MeasurementOperator(cfg, lam), free=free)
        r = f.fit
        out[name] = {"compression_ratio": f.compression_ratio, "params": r.params, "stderr": r.stderrs,
                     "correlation": np.round(r.correlation, 4).tolist(), "names": r.names,
                     "active_bounds": r.active_bounds, "residual_rms_rad_s": f.residual_rms_rad_s,
                     "model_evaluations": r.model_evaluations}
    return out


def bench_case(args) -> dict:
    gap, crev, dur, wheel, seed, work = args
    from monitor.engine.config import load_engine

    work = Path(work)
    eng = engine_file(work / f"eng_{gap}_{crev}_{dur}_{wheel}_{seed}.toml", CR_TRUE, gap, crev)
    rec = record(work / f"rec_{gap}_{crev}_{dur}_{wheel}_{seed}.mcap", eng, CRANKING_CYCLES[dur], wheel, seed)
    got = cranking_cycle(rec)
    case = {"ring_gap_area_mm2": gap, "crevice_volume_fraction": crev, "cranking": dur, "wheel": wheel, "seed": seed}
    if got is None:
        return case | {"cycles": 0, "fits": {}}
    _, om, lam, n, op = got
    cfg = load_engine(None)  # the estimator does not know the truth
    truth = {"ring_gap_area_mm2": gap / cfg.model.ring_gap_area_mm2,
             "crevice_volume_fraction": crev / cfg.model.crevice_volume_fraction, "cf_heat": 1.0}
    fits = run_fits(cfg, om, lam, op)
    for f in fits.values():
        f["cr_error_pct"] = 100.0 * (f["compression_ratio"] / CR_TRUE - 1.0)
        f["factor_error"] = {k: v - truth[k] for k, v in f["params"].items() if k in truth}
    rec.unlink()
    return case | {"cycles": n, "true_factors": truth, "fits": fits}


def jacobian() -> dict:
    """Sensitivities and correlations of the noise-free model trace (section 1)."""
    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs
    from monitor.identify.cranking import CrankingModel

    cfg = load_engine(None)
    m = CrankingModel(cfg, CycleInputs(speed_rpm=250.0, fired=False))
    cr = cfg.engine.compression_ratio

    def om(c=cr, **f):
        return m.omega([c] * cfg.engine.cylinders, f)

    cols = {"compression_ratio": (om(cr * 1.001) - om(cr / 1.001)) / (2 * np.log(1.001))}
    for k in ("ring_gap_area_mm2", "crevice_volume_fraction", "cf_heat"):
        cols[k] = (om(**{k: 1.02}) - om(**{k: 0.98})) / 0.04
    ph = np.arange(720)
    parts = {}
    for k, c in cols.items():
        c0 = c - c.mean()
        rev = c0[(-ph) % 720]  # mirror about cylinder-1 TDC
        parts[k] = {"rms_rad_s": float(np.sqrt(np.mean(c0**2))), "mean_rad_s": float(c.mean()),
                    "symmetric_rms_rad_s": float(np.sqrt(np.mean((0.5 * (c0 + rev))**2))),
                    "antisymmetric_rms_rad_s": float(np.sqrt(np.mean((0.5 * (c0 - rev))**2)))}
    sets = {}
    for name, free in FITS.items():
        J = np.column_stack([cols["compression_ratio"]] + [cols[k] for k in free])
        cov = np.linalg.inv(J.T @ J)
        d = np.sqrt(np.diag(cov))
        sets[name] = {"correlation": np.round(cov / np.outer(d, d), 5).tolist(),
                      # stderr of ln CR (x 100: %) and of each factor for a white residual of 0.01 rad/s rms
                      "stderr_at_0.01rad_s": {"compression_ratio_pct": float(100 * 0.01 * d[0]),
                                              **{k: float(0.01 * v) for k, v in zip(free, d[1:])}}}
    return {"speed_rpm": 250.0, "mean_omega_rad_s": float(om().mean()),
            "text": "columns: d omega / d ln CR and d omega / d factor (rad/s per unit); no measurement operator",
            "sensitivity": parts, "fit_sets": sets}


def crank_torques(data: Path) -> dict:
    """Section 4: two crank-side torques of the foreign simulator (from a key file) that our
    cranking model leaves out, read by the fits in ``FITS`` to first order.

    The starter's falling torque line T = T0 (1 - omega/omega0) adds -T0/omega0 (omega - mean)
    to our constant starter torque; the valve springs (F0 + k L + m_v L'' omega^2), with our cam
    lobes, add -F dL/dphi per valve. Linearised energy equation: J omega delta omega(phi) =
    integral of the torque (zero mean), J the key's rotating inertia, omega our model trace at
    250 rpm; then the least-squares reading of delta omega by each fit's Jacobian columns."""
    from monitor.dynamics.friction import cam_lobes
    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs
    from monitor.identify.cranking import CrankingModel

    keys = sorted(data.glob("foreign_*.key.json"))
    if not keys:
        return {}
    key = json.loads(keys[0].read_text())
    cfg = load_engine(None)
    m = CrankingModel(cfg, CycleInputs(speed_rpm=250.0, fired=False))
    cr = cfg.engine.compression_ratio

    def om(c=cr, **f):
        return m.omega([c] * cfg.engine.cylinders, f)

    base = om()
    w = float(base.mean())
    cols = {"compression_ratio": (om(cr * 1.001) - om(cr / 1.001)) / (2 * np.log(1.001))}
    for k in ("ring_gap_area_mm2", "crevice_volume_fraction", "cf_heat"):
        cols[k] = (om(**{k: 1.02}) - om(**{k: 0.98})) / 0.04
    vs, j = key["crank_dynamics"]["valve_spring"], float(key["crank_dynamics"]["J_rotating_total_kgm2"])
    phi = np.arange(720.0)
    t_valve = np.zeros(720)
    for tdc in cfg.engine.firing_tdc_deg:
        for lobe in cam_lobes(cfg):
            lift, dla, d2la = lobe.lift(phi - tdc)  # per cam radian; crank = 2 x cam
            force = np.where(lift > 0, vs["F0_n"] + vs["k_n_per_m"] * lift + vs["valve_mass_kg"] * d2la / 4 * w**2, 0)
            t_valve -= force * dla / 2
    st = key["cranking_drive"]
    slope = st["T0_nm"] / (st["w0_rpm"] * np.pi / 30)
    torques = {"starter_slope": -slope * (base - w), "valve_springs": t_valve}
    torques["both"] = torques["starter_slope"] + torques["valve_springs"]
    out: dict = {"key": keys[0].name, "starter_slope_nm_s_rad": slope, "inertia_kgm2": j, "torques": {}}
    for name, t in torques.items():
        e = np.cumsum(t - t.mean()) * np.pi / 180
        d = (e - e.mean()) / (j * w)
        reads = {}
        for fit_name in ("cr", "cr+gap", "cr+cf", "cr+gap+cf"):
            ks = ["compression_ratio", *FITS[fit_name]]
            a = np.column_stack([cols[k] - cols[k].mean() for k in ks])
            x = np.linalg.lstsq(a, d, rcond=None)[0]
            reads[fit_name] = {"cr_pct": float(100 * x[0]), **{k: float(v) for k, v in zip(ks[1:], x[1:])}}
        out["torques"][name] = {"torque_amplitude_nm": float(np.ptp(t) / 2), "delta_omega_rms_rad_s":
                                float(np.sqrt(np.mean(d**2))), "read_as": reads}
    return out


def foreign(data: Path) -> list[dict]:
    from monitor.engine.config import EngineConfig

    rows = []
    for rec_path in sorted(data.glob("foreign_*.mcap")):
        key = json.loads(rec_path.with_suffix(".key.json").read_text())
        cr_true = float(key["true_parameters"]["compression_ratio"])
        got = cranking_cycle(rec_path)
        row = {"recording": rec_path.stem, "true_compression_ratio": cr_true}
        if got is None:
            rows.append(row | {"cycles": 0, "fits": {}})
            continue
        rec, om, lam, n, op = got
        cfg: EngineConfig = rec.engine
        fits = run_fits(cfg, om, lam, op)
        for f in fits.values():
            f["cr_error_pct"] = 100.0 * (f["compression_ratio"] / cr_true - 1.0)
        rows.append(row | {"cycles": n, "fits": fits})
        log.info("%s: %s", rec_path.stem, {k: round(f["cr_error_pct"], 2) for k, f in fits.items()})
    return rows


def summarise(cases: list[dict]) -> dict:
    """Per fit, cranking length and wheel: CR error statistics and share within TOL_PCT."""
    out = {}
    for name in FITS:
        for dur, wheel in itertools.product(CRANKING_CYCLES, WHEELS):
            sel = [c["fits"][name] for c in cases if c["fits"] and c["cranking"] == dur and c["wheel"] == wheel]
            if not sel:
                continue
            e = np.array([f["cr_error_pct"] for f in sel])
            se = np.array([100 * f["stderr"]["compression_ratio"] / f["compression_ratio"] for f in sel])
            gap_err = [f["factor_error"]["ring_gap_area_mm2"] for f in sel if "ring_gap_area_mm2" in f["params"]]
            out[f"{name}|{dur}|{wheel}"] = {
                "fit": name, "cranking": dur, "wheel": wheel, "n": len(sel),
                "within_tol": int(np.sum(np.abs(e) <= TOL_PCT)), "cr_error_pct_max_abs": float(np.max(np.abs(e))),
                "cr_error_pct_rms": float(np.sqrt(np.mean(e**2))), "cr_error_pct_mean": float(np.mean(e)),
                "cr_stderr_pct_median": float(np.median(se)), "within_2_stderr": int(np.sum(np.abs(e) <= 2 * se)),
                "gap_factor_error_rms": float(np.sqrt(np.mean(np.square(gap_err)))) if gap_err else None,
                "max_abs_correlation_median": float(np.median([np.max(np.abs(np.array(f["correlation"])
                                                                            - np.eye(len(f["names"]))))
                                                               for f in sel])) if len(sel[0]["names"]) > 1 else None}
    return out


def render(o: dict) -> str:
    L = ["# Cranking: compression ratio jointly with blow-by, crevice and CF", "",
         f"Generated by `python -m benchmarks.cranking_losses`. Bench truth CR {CR_TRUE}, ring gap {GAPS_MM2} mm2 x "
         f"crevice {CREVICES}; estimator: the shipped engine file (CR 9.2, 0.08 mm2, 0.015). "
         f"Within tol: |CR error| <= {TOL_PCT} %.", ""]
    j = o["jacobian"]
    L += ["## 1. Sensitivities at 250 rpm (noise-free model trace)", "",
          "| parameter | rms [rad/s per unit] | symmetric | antisymmetric |", "|---|---|---|---|"]
    for k, p in j["sensitivity"].items():
        L.append(f"| {k} {'(ln CR)' if k == 'compression_ratio' else '(factor)'} | {p['rms_rad_s']:.4f} | "
                 f"{p['symmetric_rms_rad_s']:.4f} | {p['antisymmetric_rms_rad_s']:.4f} |")
    L += ["", "| fit | corr(CR, others) | CR stderr at 0.01 rad/s white residual [%] |", "|---|---|---|"]
    for name, s in j["fit_sets"].items():
        c = s["correlation"][0][1:]
        L.append(f"| {name} | {', '.join(f'{v:+.4f}' for v in c) or '-'} | "
                 f"{s['stderr_at_0.01rad_s']['compression_ratio_pct']:.3f} |")
    L += ["", "## 2. Our bench (same physics), CR error over all loss cases and seeds", "",
          "| fit | cranking | wheel | n | within tol | max abs CR err [%] | rms [%] | mean [%] | median CR stderr [%] "
          "| within 2 stderr | rms gap-factor err | median max abs corr |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in o["bench_summary"].values():
        g = "-" if s["gap_factor_error_rms"] is None else f"{s['gap_factor_error_rms']:.2f}"
        c = "-" if s["max_abs_correlation_median"] is None else f"{s['max_abs_correlation_median']:.3f}"
        L.append(f"| {s['fit']} | {s['cranking']} | {s['wheel']} | {s['n']} | {s['within_tol']}/{s['n']} | "
                 f"{s['cr_error_pct_max_abs']:.2f} | {s['cr_error_pct_rms']:.2f} | {s['cr_error_pct_mean']:+.2f} | "
                 f"{s['cr_stderr_pct_median']:.2f} | {s['within_2_stderr']}/{s['n']} | {g} | {c} |")
    L += ["", "Per loss case (truth ring gap, crevice), CR error [%], mean over the seeds (min..max):", "",
          "| gap mm2 | crevice | " + " | ".join(f"{f} {d} {w}" for f in ("cr", "cr+gap") for d in CRANKING_CYCLES
                                              for w in WHEELS) + " |", "|---|---|" + "---|" * 8]
    for gap, crev in itertools.product(GAPS_MM2, CREVICES):
        cells = []
        for f, d, w in itertools.product(("cr", "cr+gap"), CRANKING_CYCLES, WHEELS):
            e = [c["fits"][f]["cr_error_pct"] for c in o["bench"] if c["fits"] and (c["ring_gap_area_mm2"], c[
                "crevice_volume_fraction"], c["cranking"], c["wheel"]) == (gap, crev, d, w)]
            cells.append(f"{np.mean(e):+.2f} ({min(e):+.2f}..{max(e):+.2f})" if e else "-")
        L.append(f"| {gap} | {crev} | " + " | ".join(cells) + " |")
    L += ["", "Cases with the engine file's crevice fraction (0.015, so only blow-by differs from the estimator), "
          "CR error [%] min..max over ring gaps and seeds:", "", "| fit | " + " | ".join(
              f"{d} {w}" for d in CRANKING_CYCLES for w in WHEELS) + " |", "|---|" + "---|" * 4]
    for f in FITS:
        cells = []
        for d, w in itertools.product(CRANKING_CYCLES, WHEELS):
            e = [c["fits"][f]["cr_error_pct"] for c in o["bench"] if c["fits"] and c["crevice_volume_fraction"] == 0.015
                 and (c["cranking"], c["wheel"]) == (d, w)]
            cells.append(f"{min(e):+.2f}..{max(e):+.2f}" if e else "-")
        L.append(f"| {f} | " + " | ".join(cells) + " |")
    if o.get("foreign"):
        names = list(FITS)
        L += ["", "## 3. Foreign bench (check only), CR error [%]", "",
              "| recording | true CR | cycles | " + " | ".join(names) + " |", "|---|---|---|" + "---|" * len(names)]
        for r in o["foreign"]:
            L.append(f"| {r['recording']} | {r['true_compression_ratio']} | {r['cycles']} | " + " | ".join(
                f"{r['fits'][n]['cr_error_pct']:+.2f}" if n in r["fits"] else "-" for n in names) + " |")
    t = o.get("crank_torques")
    if t:
        L += ["", f"## 4. Crank-side torques our cranking model omits (foreign simulator, {t['key']}; first order)", "",
              f"Starter slope {t['starter_slope_nm_s_rad']:.3f} N m s/rad, valve springs with our cam lobes; "
              "read by each fit as CR error [%] and factor change:", "",
              "| torque | amplitude [N m] | delta omega rms [rad/s] | cr | cr+gap | cr+cf | cr+gap+cf |",
              "|---|---|---|---|---|---|---|"]
        for name, r in t["torques"].items():
            cells = [", ".join([f"CR {v['cr_pct']:+.2f} %"] + [f"{k.split('_')[0]} {x:+.2f}" for k, x in v.items()
                                                              if k != "cr_pct"]) for v in r["read_as"].values()]
            L.append(f"| {name} | {r['torque_amplitude_nm']:.2f} | {r['delta_omega_rms_rad_s']:.4f} | "
                     + " | ".join(cells) + " |")
    return "\n".join(L) + "\n"


def _json_safe(o):
    if isinstance(o, dict):
        return {k: _json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_json_safe(v) for v in o]
    if isinstance(o, float):
        return float(f"{o:.6g}") if np.isfinite(o) else None
    return o


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "cranking_losses"))
    ap.add_argument("--data", default=str(FOREIGN))
    ap.add_argument("--quick", action="store_true", help="seed 0 only")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--render", metavar="JSON", help="only write the .md of an earlier run's JSON")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    if a.render:
        Path(a.render).with_suffix(".md").write_text(render(json.loads(Path(a.render).read_text())))
        return 0
    o: dict = {"cr_true": CR_TRUE, "tol_pct": TOL_PCT, "fits": {k: list(v) for k, v in FITS.items()}}
    o["jacobian"] = jacobian()
    with tempfile.TemporaryDirectory(prefix="cranking_losses_") as work:
        grid = [(g, c, d, w, s, work) for g, c, d, w, s in itertools.product(
            GAPS_MM2, CREVICES, CRANKING_CYCLES, WHEELS, SEEDS[:1] if a.quick else SEEDS)]
        cases = []
        with ProcessPoolExecutor(max_workers=a.jobs) as ex:
            for c in ex.map(bench_case, grid):
                cases.append(c)
                log.info("%s: cycles %s CR err %s", {k: c[k] for k in ("ring_gap_area_mm2", "crevice_volume_fraction",
                         "cranking", "wheel", "seed")}, c["cycles"],
                         {k: round(f["cr_error_pct"], 2) for k, f in c["fits"].items()})
    o["bench"] = cases
    o["bench_summary"] = summarise(cases)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "cranking_losses.json").write_text(json.dumps(_json_safe(o), allow_nan=False))
    data = Path(a.data)
    o["foreign"] = foreign(data) if data.is_dir() else []
    o["crank_torques"] = crank_torques(data) if data.is_dir() else {}
    (out / "cranking_losses.json").write_text(json.dumps(_json_safe(o), allow_nan=False))
    (out / "cranking_losses.md").write_text(render(o))
    log.info("wrote %s", out / "cranking_losses.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
