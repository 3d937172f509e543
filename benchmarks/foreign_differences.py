"""What our model gets wrong on the foreign bench, measured part by part (issue 15).

The foreign recordings come from a simulator that is not ours; its README states its
physics (single-zone cycle, Woschni, combustion efficiency 0.95, no ignition delay, no
crevice or blow-by, a valve-train torque, cycle-to-cycle variation). This script separates
the sources of the identification errors on one recording (default foreign_01, no hidden
effect), each a measurement with our own functions:

1. ``truth_parameters``: our speed model at the key's true per-cylinder m and duration (CF 1)
   against the measured trace, with our default physics and with the foreign simulator's
   stated physics (engine-file keys): trace residual and balancing load torque against the
   measured one.
2. ``pressure``: our cylinder model at the truth against the recorded cylinder-2 pressure
   (ratio at chosen angles, after the stated sensor offset and phase error), and the pressure
   fit with the start of combustion and the intake pressure freed (the trapped mass).
3. ``wheel``: the wheel the product learns while firing (and completes from the pressure
   channel) against the true edges, per revolution order; the speed fit on the trace
   corrected with the true wheel.
4. ``cycle_averaging``: the 10-90 burn angle a Wiebe fit finds on the average of cycles
   that vary as the foreign simulator's do, against their mean parameters.
5. ``valve_train``: the conservative valve-spring and valve-inertia torque our crank model
   leaves out (the foreign one has it), per order, and the speed ripple it makes.
6. ``cranking``: the compression ratio from the cranking trace with our crevice volume and
   ring-gap (blow-by) area on and off: whether the trace itself tells them apart.

    python -m benchmarks.foreign_differences --out benchmarks/results/foreign_differences [--name foreign_01]

Without the data directory it says so and exits 0. About a minute on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "foreign-bench"
log = logging.getLogger("foreign_differences")

#: the foreign simulator's physics as its README states it, as engine-file keys of ours
STATED_PHYSICS = {"ignition_delay_deg": 0.0, "combustion_efficiency": 0.95, "closed_heat_transfer": "woschni",
                  "crevice_volume_fraction": 0.0, "ring_gap_area_mm2": 0.0}
PRESSURE_ANGLES_DEG = (-90, -40, -10, 0, 10, 20, 30, 60, 90)
WIEBE_A = 6.908


def _burn_10_90(m: float, d: float, a: float = WIEBE_A) -> float:
    y = lambda x: (-math.log(1.0 - x) / a) ** (1.0 / (m + 1.0))  # noqa: E731
    return d * (y(0.9) - y(0.1))


def _order_amplitudes(v: np.ndarray, orders=(2, 4, 6, 8)) -> dict:
    """Amplitudes of revolution orders of a 720-point cycle trace."""
    f = np.fft.rfft(np.asarray(v, float) - np.mean(v)) / (len(v) / 2)
    return {str(q): float(abs(f[2 * q])) for q in orders}


def _steady(cfg, events, sig, wheel=None):
    from monitor.analysis import segment_events
    from monitor.segment import block_average, identification_block

    segs, _ = segment_events(cfg, events, sig, wheel=wheel)
    s = max([s for s in segs if s.mode == "fired" and s.blocks], key=lambda s: len(s.blocks))
    blocks = [identification_block(cfg, b)[0] for b in s.blocks]
    om, lam, _ = block_average(blocks)
    noise = float(np.mean([b.noise_rad_s for b in blocks]))
    return segs, s, om, lam, noise


def _fit_summary(f, truth_cyl) -> dict:
    out = {"residual_rms_rad_s": f.residual_rms_rad_s, "active_bounds": sorted(f.fit.active_bounds),
           "load_torque": f.load_torque, "cylinders": []}
    for c, t in zip(f.cylinders, truth_cyl):
        tb = _burn_10_90(t["m_mean"], t["dphi_cd_mean_deg"])
        out["cylinders"].append({
            "cylinder": c["cylinder"], "m": c["form_factor"], "m_truth": t["m_mean"], "duration_deg": c["duration_deg"],
            "duration_truth_deg": t["dphi_cd_mean_deg"], "cf_heat": c["cf_heat"],
            "mfb50_error_deg": c["mfb50_deg_atdc"] - t["mfb50_mean_deg"],
            "burn_10_90_error_pct": 100.0 * (c["burn_10_90_deg"] / tb - 1.0)})
    return out


def analyse(name: str, data: Path = DATA) -> dict:
    from monitor.analysis import _avg_pressure, complete_wheel_from_pressure, learn_wheel_errors, segment_events
    from monitor.dynamics.friction import cam_lobes
    from monitor.engine.cylinder import CycleInputs, CycleModel, ModelOptions
    from monitor.identify.measurement import MeasurementOperator
    from monitor.identify.pressure import PressureTrace, fit_pressure, model_pressure_at
    from monitor.identify.speed import SpeedFitOptions, fit_speed
    from monitor.signal.chain import SignalOptions
    from monitor.signal.sync import WheelLayout
    from monitor.worker import inputs_from_op
    from replay.reader import read_recording

    rec = read_recording(data / f"{name}.mcap")
    key = json.loads((data / f"{name}.key.json").read_text())
    tp = key["true_parameters"]
    truth_cyl = key["summary"]["per_cylinder"]
    cr_true = float(tp["compression_ratio"])
    cfg = rec.engine.replace(engine={"compression_ratio": cr_true})
    stated = cfg.replace(model=STATED_PHYSICS)
    sig = SignalOptions(cycles_per_block=20, pitch_learning="off")
    out: dict = {"recording": name, "compression_ratio_used": cr_true, "stated_physics": STATED_PHYSICS}

    # -- the wheel the product learns, and the true one -------------------------------------------
    segs, _ = segment_events(rec.engine, rec.events, sig)
    est, info = learn_wheel_errors(rec.engine, rec.events, segs, cr_true, sig)
    segs2, _ = segment_events(rec.engine, rec.events, sig, wheel=est)
    est_p, _ = complete_wheel_from_pressure(cfg, rec.events, est, info, segs2, sig)
    w = key["sensing"]["wheel"]
    lay = WheelLayout.from_config(rec.engine)
    true_err = np.array(w["edge_true_deg"]) - np.array(w["nominal_edge_deg"])
    true_err -= true_err[0]
    th = np.radians(lay.tooth_angle_deg)

    def order_error(e) -> dict:
        d = np.asarray(e.tooth_error_deg, float) - true_err
        res = {}
        for q in (1, 2, 4, 6, 8, 10):
            A = np.vstack([np.ones_like(th), np.cos(q * th), np.sin(q * th)]).T
            c = np.linalg.lstsq(A, d, rcond=None)[0]
            res[str(q)] = float(np.hypot(c[1], c[2]))
        return res
    nxt = np.append(true_err[1:], 0.0)
    est_true = replace(est, tooth_error_deg=true_err, interval_error=(nxt - true_err) / lay.interval_deg, _m2=())
    out["wheel"] = {"learned_orders_not_learned": list(info.get("orders_not_learned", ())),
                    "learned_error_deg_by_order": order_error(est),
                    "learned_and_pressure_error_deg_by_order": order_error(est_p),
                    "text": "amplitude [deg] of the learned tooth-position error minus the true one at each revolution "
                            "order; a wheel error delta at order q is a relative speed error q delta (rad)"}

    # -- 1. the model at the truth, and fits, on the product's trace and on the true-wheel trace ---
    _, s, om, lam, noise = _steady(rec.engine, rec.events, sig, wheel=est_p)
    _, _, om_t, lam_t, noise_t = _steady(rec.engine, rec.events, sig, wheel=est_true)
    op = inputs_from_op(s.op)
    load = s.op.load_torque_nm
    out["measured_order_amplitudes_rad_s"] = _order_amplitudes(om)
    truth = [(t["m_mean"], t["dphi_cd_mean_deg"], float(tp["heat_transfer_cf"])) for t in truth_cyl]
    out["truth_parameters"] = {}
    out["fits"] = {}
    for label, c in (("default", cfg), ("stated", stated)):
        op_m = replace(op, speed_rpm=float(np.mean(om) * 30.0 / math.pi))
        r = SpeedFitOptions().engine_model(c, op_m).omega(truth, return_all=True)
        sim = MeasurementOperator(c, lam)(r.omega_rad_s)
        out["truth_parameters"][label] = {
            "residual_rms_rad_s": float(np.sqrt(np.mean((om - sim) ** 2))),
            "model_order_amplitudes_rad_s": _order_amplitudes(sim),
            "balancing_load_torque_nm": float(r.load_torque_nm), "measured_load_torque_nm": load,
            "model_friction_torque_nm": float(np.mean(r.friction_torque_nm)),
            "true_friction_torque_nm": key["summary"].get("steady_mean_friction_torque_nm")}
        for wl, trace, lm, nz in (("product_wheel", om, lam, noise), ("true_wheel", om_t, lam_t, noise_t)):
            f = fit_speed(c, trace, op, measurement=MeasurementOperator(c, lm), load_torque_nm=load, noise_rad_s=nz)
            out["fits"][f"{label}_{wl}"] = _fit_summary(f, truth_cyl)
        log.info("%s: truth residual %.4f rad/s", label, out["truth_parameters"][label]["residual_rms_rad_s"])

    # -- 2. the pressure channel -------------------------------------------------------------------
    ps = key.get("pressure_sensor", {})
    k_p = int(ps.get("cylinder", 2))
    tr = _avg_pressure(s.pressure, k_p)
    if tr is not None:
        t2 = truth_cyl[k_p - 1]
        inp = replace(op, form_factor=t2["m_mean"], duration_deg=t2["dphi_cd_mean_deg"], cf_heat=float(tp["heat_transfer_cf"]),
                      soc_deg_atdc=-float(key["operating_point"]["ign"]))
        res = CycleModel(stated, ModelOptions(tol_rel=1e-7)).run(inp)
        a = np.where(tr.angle_atdc_deg > 360, tr.angle_atdc_deg - 720, tr.angle_atdc_deg)
        o = np.argsort(a)
        phase = float(ps.get("tdc_phase_error_deg", 0.0))
        meas = np.interp(np.array(PRESSURE_ANGLES_DEG, float) - phase, a[o], tr.pressure_pa[o]) - float(ps.get("offset_pa", 0.0))
        mod = model_pressure_at(res.pressure_pa, np.mod(np.array(PRESSURE_ANGLES_DEG, float), 720.0))
        out["pressure"] = {"cylinder": k_p, "cycles": len([c for c in s.pressure if c.cylinder == k_p]),
                           "model_over_measured_at_truth": {str(x): float(m / v) for x, m, v in zip(PRESSURE_ANGLES_DEG, mod, meas)},
                           "model_trapped_mass_kg": float(getattr(res, "trapped_mass_kg", float("nan"))),
                           "true_trapped_mass_kg": t2.get("trapped_mass_mean_kg"), "fits": {}}
        for label, free in (("m_d_cf_offset", ()), ("plus_soc_intake_pressure", ("soc_deg_atdc", "intake_pressure_pa"))):
            pf = fit_pressure(stated, tr, op, tdc_shift_deg=phase, free=free, rel_bounds={"duration_deg": 0.4})
            r = pf.model_result
            out["pressure"]["fits"][label] = {
                "form_factor": pf.form_factor, "duration_deg": pf.duration_deg, "cf_heat": pf.cf_heat,
                "offset_pa": pf.offset_pa, "extra": pf.extra, "residual_rms_pa": float(pf.to_json()["residual_rms_pa"]),
                "mfb50_error_deg": float(r.mfb50_deg_atdc - t2["mfb50_mean_deg"]),
                "burn_10_90_error_pct": 100.0 * ((r.mfb90_deg_atdc - r.mfb10_deg_atdc)
                                                 / _burn_10_90(t2["m_mean"], t2["dphi_cd_mean_deg"]) - 1.0),
                "active_bounds": sorted(pf.fit.active_bounds)}

    # -- 4. cycle-to-cycle variation averaged ---------------------------------------------------------
    ccv = tp.get("cycle_to_cycle_variation_sigma", {})
    if ccv:
        opk = key["operating_point"]
        base = CycleInputs(speed_rpm=float(opk["rpm"]), intake_pressure_pa=float(opk["p_im"]),
                           intake_temperature_k=float(opk["T_im"]), ignition_deg_btdc=float(opk["ign"]),
                           soc_deg_atdc=-float(opk["ign"]), form_factor=float(opk["m"]), duration_deg=float(opk["dcd"]))
        model = CycleModel(stated, ModelOptions(tol_rel=1e-7))
        rng = np.random.default_rng(1)
        ps_, ms, ds = [], [], []
        for _ in range(150):
            m = base.form_factor * math.exp(ccv.get("ln_m", 0.0) * rng.standard_normal())
            d = base.duration_deg * math.exp(ccv.get("ln_dcd", 0.0) * rng.standard_normal())
            soc = base.soc_deg_atdc + ccv.get("soc_deg", 0.0) * rng.standard_normal()
            ms.append(m)
            ds.append(d)
            ps_.append(model.run(replace(base, form_factor=m, duration_deg=d, soc_deg_atdc=soc)).pressure_pa)
        ang = np.arange(720.0)
        pf = fit_pressure(stated, PressureTrace(np.where(ang >= 360, ang - 720, ang), np.mean(ps_, axis=0)),
                          replace(base, form_factor=None, duration_deg=None), rel_bounds={"duration_deg": 0.4})
        r = pf.model_result
        mean_burn = _burn_10_90(float(np.mean(ms)), float(np.mean(ds)))
        out["cycle_averaging"] = {"cycles": 150, "sigma": ccv, "burn_10_90_of_mean_parameters_deg": mean_burn,
                                  "burn_10_90_fitted_on_average_deg": float(r.mfb90_deg_atdc - r.mfb10_deg_atdc),
                                  "burn_10_90_bias_pct": 100.0 * ((r.mfb90_deg_atdc - r.mfb10_deg_atdc) / mean_burn - 1.0),
                                  "text": "our cylinder model with the stated physics, cycles drawn with the foreign "
                                          "simulator's variation; one Wiebe fit (m, duration, CF, offset) on the averaged "
                                          "pressure"}

    # -- 6. cranking: CR against crevice and blow-by ----------------------------------------------------
    from monitor.identify.cranking import fit_compression_ratio

    crank = [c for c in segs if c.mode == "cranking" and c.blocks]
    if crank:
        om_c, lam_c, n_c = crank[0].mean_omega()
        rows = []
        for crev in (rec.engine.model.crevice_volume_fraction, 0.0):
            for gap in (0.0, 0.04, rec.engine.model.ring_gap_area_mm2, 0.16):
                c = rec.engine.replace(model={"ring_gap_area_mm2": gap, "crevice_volume_fraction": crev})
                f = fit_compression_ratio(c, om_c, inputs_from_op(crank[0].op), measurement=MeasurementOperator(c, lam_c))
                rows.append({"crevice_volume_fraction": crev, "ring_gap_area_mm2": gap,
                             "compression_ratio": f.compression_ratio, "residual_rms_rad_s": f.residual_rms_rad_s})
        out["cranking"] = {"cycles": n_c, "true_compression_ratio": cr_true, "fits": rows}

    # -- 5. valve-train torque ---------------------------------------------------------------------------
    vs = key.get("crank_dynamics", {}).get("valve_spring", {})
    j = float(key.get("crank_dynamics", {}).get("J_rotating_total_kgm2", cfg.inertia.crankshaft + cfg.inertia.flywheel))
    rpm = float(key["operating_point"]["rpm"])
    w_ = rpm * math.pi / 30.0
    phi = np.arange(720.0)
    fr = cfg.friction
    vals = {"ours": (fr.valve_spring_preload_n, fr.valve_spring_rate_n_mm * 1e3, fr.valvetrain_mass_g * 1e-3)}
    if vs:
        vals["foreign_key"] = (float(vs["F0_n"]), float(vs["k_n_per_m"]), float(vs["valve_mass_kg"]))
    out["valve_train"] = {"text": "T = sum over valves (F0 + k L + m_v L'' omega^2) dL/dphi, our cam lobes; omitted by "
                                  "our crank model (its valve train is friction only); speed amplitude T_q / (J omega q)"}
    for label, (f0, kk, mv) in vals.items():
        t = np.zeros(720)
        for tdc in cfg.engine.firing_tdc_deg:
            for lobe in cam_lobes(cfg):
                lift, dla, d2la = lobe.lift(phi - tdc)
                dl, d2l = dla / 2.0, d2la / 4.0  # cam angle = crank angle / 2
                t += np.where(lift > 0, f0 + kk * lift + mv * d2l * w_**2, 0.0) * dl
        amp = _order_amplitudes(t)
        out["valve_train"][label] = {"torque_amplitude_nm": amp,
                                     "speed_amplitude_rad_s": {q: a / (j * w_ * int(q)) for q, a in amp.items()}}
    return out


def render(o: dict) -> str:
    L = [f"# What the model gets wrong on {o['recording']} (foreign bench)", "",
         "`python -m benchmarks.foreign_differences` (see its docstring). CR the true "
         f"{o['compression_ratio_used']}; 'stated' = the foreign simulator's stated physics as engine-file keys "
         f"{o['stated_physics']}.", ""]
    L += ["## Our model at the true parameters", "", "| physics | trace residual [rad/s] | balancing load [N m] | "
          "measured load [N m] | model friction [N m] | true friction [N m] | order 2 / 4 / 6 / 8 [rad/s] |", "|---" * 7 + "|"]
    for k, v in o["truth_parameters"].items():
        a = v["model_order_amplitudes_rad_s"]
        L.append(f"| {k} | {v['residual_rms_rad_s']:.4f} | {v['balancing_load_torque_nm']:.2f} | "
                 f"{v['measured_load_torque_nm']:.2f} | {v['model_friction_torque_nm']:.2f} | "
                 f"{v['true_friction_torque_nm']:.2f} | {a['2']:.3f} / {a['4']:.3f} / {a['6']:.3f} / {a['8']:.3f} |")
    m = o["measured_order_amplitudes_rad_s"]
    L += [f"| measured | | | | | | {m['2']:.3f} / {m['4']:.3f} / {m['6']:.3f} / {m['8']:.3f} |", ""]
    L += ["## Speed fits (per-cylinder mean errors)", "", "| physics, wheel | residual [rad/s] | bounds | m id/truth | "
          "duration id/truth | CF | MFB50 err [deg] | 10-90 err [%] |", "|---" * 8 + "|"]
    for k, v in o["fits"].items():
        c = v["cylinders"]
        mean = lambda key, c=c: float(np.mean([x[key] for x in c]))  # noqa: E731
        L.append(f"| {k} | {v['residual_rms_rad_s']:.4f} | {len(v['active_bounds'])} | {mean('m'):.2f}/{mean('m_truth'):.2f} | "
                 f"{mean('duration_deg'):.1f}/{mean('duration_truth_deg'):.1f} | {mean('cf_heat'):.3f} | "
                 f"{min(x['mfb50_error_deg'] for x in c):+.2f}..{max(x['mfb50_error_deg'] for x in c):+.2f} | "
                 f"{mean('burn_10_90_error_pct'):+.1f} |")
    w = o["wheel"]
    L += ["", "## The learned wheel against the true edges [deg, amplitude per revolution order]", "",
          "| | " + " | ".join(w["learned_error_deg_by_order"]) + " |", "|---" * (1 + len(w["learned_error_deg_by_order"])) + "|",
          "| learned while firing | " + " | ".join(f"{v:.5f}" for v in w["learned_error_deg_by_order"].values()) + " |",
          "| + orders from the pressure | " + " | ".join(f"{v:.5f}" for v in w["learned_and_pressure_error_deg_by_order"].values()) + " |"]
    p = o.get("pressure")
    if p:
        L += ["", f"## Pressure channel (cylinder {p['cylinder']}, {p['cycles']} cycles)", "",
              "Our cylinder model (stated physics) at the true parameters over the measured pressure (offset and phase "
              "error of the key removed): " + ", ".join(f"{k} deg {v:.3f}" for k, v in p["model_over_measured_at_truth"].items())
              + f"; trapped mass {p['model_trapped_mass_kg']:.4e} kg against {p['true_trapped_mass_kg']:.4e}.", "",
              "| pressure fit | residual [Pa] | m | duration | CF | offset [Pa] | freed | MFB50 err [deg] | 10-90 err [%] | bounds |",
              "|---" * 10 + "|"]
        for k, v in p["fits"].items():
            L.append(f"| {k} | {v['residual_rms_pa']:.0f} | {v['form_factor']:.2f} | {v['duration_deg']:.1f} | {v['cf_heat']:.3f} | "
                     f"{v['offset_pa']:.0f} | {json.dumps({a: round(b, 1) for a, b in v['extra'].items()})} | "
                     f"{v['mfb50_error_deg']:+.2f} | {v['burn_10_90_error_pct']:+.1f} | {v['active_bounds']} |")
    c = o.get("cycle_averaging")
    if c:
        L += ["", "## Averaging varying cycles", "",
              f"{c['cycles']} cycles with sigma {c['sigma']}: the 10-90 burn angle of the mean parameters "
              f"{c['burn_10_90_of_mean_parameters_deg']:.2f} deg, fitted on the averaged pressure "
              f"{c['burn_10_90_fitted_on_average_deg']:.2f} deg ({c['burn_10_90_bias_pct']:+.1f} %)."]
    c = o.get("cranking")
    if c:
        L += ["", f"## Cranking ({c['cycles']} cycles): CR against crevice and blow-by (true CR {c['true_compression_ratio']})", "",
              "| crevice fraction | ring gap [mm^2] | CR | residual [rad/s] |", "|---|---|---|---|"]
        for r in c["fits"]:
            L.append(f"| {r['crevice_volume_fraction']:g} | {r['ring_gap_area_mm2']:g} | {r['compression_ratio']:.3f} | "
                     f"{r['residual_rms_rad_s']:.4f} |")
    v = o["valve_train"]
    L += ["", "## Valve-train torque (left out of our crank model)", ""]
    for k in ("ours", "foreign_key"):
        if k in v:
            L.append(f"- {k}: torque amplitude " + ", ".join(f"order {q} {a:.2f} N m" for q, a in v[k]["torque_amplitude_nm"].items())
                     + "; speed " + ", ".join(f"{a:.4f}" for a in v[k]["speed_amplitude_rad_s"].values()) + " rad/s")
    return "\n".join(L) + "\n"


def _json_safe(o):
    if isinstance(o, dict):
        return {str(k): _json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_json_safe(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "foreign_differences"))
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--name", default="foreign_01")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    data = Path(a.data)
    if not (data / f"{a.name}.mcap").exists():
        log.warning("no %s in %s: skipped", a.name, data)
        return 0
    o = analyse(a.name, data)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{a.name}.json").write_text(json.dumps(_json_safe(o), indent=1, allow_nan=False))
    (out / f"{a.name}.md").write_text(render(o))
    log.info("wrote %s", out / f"{a.name}.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
