"""The paper's one-at-a-time sensitivity study (Table 1, Figs. 3-6 and 9).

Around the 3000 rpm wide-open-throttle reference (m = 4.03, duration 63.4 deg, CF 1,
CR 9.2; all four cylinders alike) each parameter is varied alone; for each variation the
pressure change and the relative angular-speed deviation (omega - omega_ref) / omega_ref
over the 720 deg cycle are reported with their extremes. The crank model balances the
load torque for the periodic steady state at the same mean speed (as on a speed-
controlled dynamometer), so the deviation is a shape change, not a drift.

The runs are those of two :class:`monitor.model.EngineModel` (fired at the reference speed,
cranking with the ignition off), all cylinders alike on one cycle model at the periodic
tolerance 1e-9, each variation warm-started from the previous one (``warm_start="last"``).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .engine.config import EngineConfig
from .engine.cylinder import CycleInputs
from .model import CombustionParams, EngineModel

REFERENCE = CycleInputs(speed_rpm=3000.0, intake_pressure_pa=1.0e5, ignition_deg_btdc=35.0, form_factor=4.03,
                        duration_deg=63.4, cf_heat=1.0)
VARIATIONS = {
    "form_factor": (-0.10, -0.05, 0.05, 0.10),
    "duration_deg": (-0.10, -0.05, 0.05, 0.10),
    "compression_ratio": (-0.04, -0.02, 0.02, 0.04),
    "cf_heat": (-0.20, -0.10, 0.10, 0.20),
}
PAPER_EXTREMES = {  # relative speed deviation extremes the paper reports (MAGNITUDES.md, issue 3)
    "form_factor +-10 %": "+-0.012 %",
    "duration_deg +-10 %": "-0.040 / +0.053 %",
    "cf_heat +-20 %": "+-0.008 %",
    "compression_ratio +4 %": "about -0.02 % near TDC, +0.006 % between TDCs",
    "cranking compression_ratio +-4 %": "about +-1.5 % near TDC",
}


def _engine_model(cfg: EngineConfig, op: CycleInputs, mode: str) -> EngineModel:
    return EngineModel(cfg, op, tol_rel=1e-9, warm_start="last", shared_cycle_model=True, crank_mode=mode)


def _engine_run(model: EngineModel, compression_ratio: float | None = None, **combustion):
    """(cylinder cycle, crank) with every cylinder alike: the operating point's combustion
    parameters changed by ``combustion`` (form_factor, duration_deg, cf_heat), the compression
    ratio (None: the engine's); a motored model runs with the ignition off."""
    if model.op.fired:
        c = replace(CombustionParams(model.op.form_factor, model.op.duration_deg, model.op.cf_heat), **combustion)
        r = model.cylinder(0, *c, compression_ratio=compression_ratio)
    else:
        r = model.motored(0, compression_ratio=compression_ratio)
    return r, model.crank(np.vstack([r.pressure_pa] * model.cfg.engine.cylinders))


def run_sensitivity(cfg: EngineConfig, speed_rpm: float = 3000.0, cranking_rpm: float = 250.0) -> dict:
    fired = _engine_model(cfg, replace(REFERENCE, speed_rpm=speed_rpm), "fired")
    r0, c0 = _engine_run(fired)
    om0 = np.asarray(c0.omega_rad_s)
    out = {"reference": {"speed_rpm": speed_rpm, "imep_pa": r0.imep_net_pa, "pmax_pa": r0.pmax_pa,
                         "pmax_deg_atdc": r0.pmax_deg_atdc, "speed_fluctuation_pp_rel": c0.speed_fluctuation_pp,
                         "fmep_pa": c0.fmep_pa, "omega_rad_s": om0},
           "variations": [], "paper_extremes": PAPER_EXTREMES}
    cr0 = cfg.engine.compression_ratio
    for name, rels in VARIATIONS.items():
        for rel in rels:
            if name == "compression_ratio":
                r, c = _engine_run(fired, compression_ratio=cr0 * (1 + rel))
            else:
                r, c = _engine_run(fired, **{name: getattr(fired.op, name) * (1 + rel)})
            dev = (np.asarray(c.omega_rad_s) - om0) / om0
            dp = r.pressure_pa - r0.pressure_pa
            out["variations"].append({
                "parameter": name, "relative_change": rel, "mode": "fired",
                "speed_dev_min_rel": float(dev.min()), "speed_dev_max_rel": float(dev.max()),
                "speed_dev_rel": dev, "pressure_change_pa": dp, "max_abs_pressure_change_pa": float(np.abs(dp).max()),
                "pmax_change_pa": float(r.pmax_pa - r0.pmax_pa), "imep_change_pa": float(r.imep_net_pa - r0.imep_net_pa)})
    # cranking, ignition off
    cranking = _engine_model(cfg, CycleInputs(speed_rpm=cranking_rpm, fired=False), "cranking")
    rc0, cc0 = _engine_run(cranking)
    omc0 = np.asarray(cc0.omega_rad_s)
    out["cranking_reference"] = {"speed_rpm": cranking_rpm, "speed_fluctuation_pp_rel": cc0.speed_fluctuation_pp,
                                 "omega_rad_s": omc0}
    for rel in (-0.04, 0.04):
        r, c = _engine_run(cranking, compression_ratio=cr0 * (1 + rel))
        dev = (np.asarray(c.omega_rad_s) - omc0) / omc0
        out["variations"].append({"parameter": "compression_ratio", "relative_change": rel, "mode": "cranking",
                                  "speed_dev_min_rel": float(dev.min()), "speed_dev_max_rel": float(dev.max()),
                                  "speed_dev_rel": dev, "pressure_change_pa": r.pressure_pa - rc0.pressure_pa,
                                  "max_abs_pressure_change_pa": float(np.abs(r.pressure_pa - rc0.pressure_pa).max()),
                                  "pmax_change_pa": float(r.pmax_pa - rc0.pmax_pa),
                                  "imep_change_pa": float(r.imep_net_pa - rc0.imep_net_pa)})
    return out


def plot_sensitivity(res: dict, out_dir) -> list[str]:
    from pathlib import Path

    from .plots import _plt

    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    groups = {}
    for v in res["variations"]:
        groups.setdefault((v["parameter"], v["mode"]), []).append(v)
    ang = np.arange(720)
    for (name, mode), vs in groups.items():
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for v in vs:
            lab = f"{v['relative_change'] * 100:+.0f} %"
            ax[0].plot(ang, np.asarray(v["pressure_change_pa"]) / 1e5, label=lab)
            ax[1].plot(ang, np.asarray(v["speed_dev_rel"]) * 100, label=lab)
        ax[0].set_ylabel("pressure change, cyl. 1 [bar]")
        ax[1].set_ylabel("speed deviation [%]")
        ax[1].set_xlabel("crank angle [deg] (pressure: cylinder 1 angle ATDC)")
        ax[0].set_title(f"sensitivity to {name} ({mode})")
        ax[0].legend(fontsize=8)
        for a in ax:
            a.grid(alpha=0.3)
        fig.tight_layout()
        f = out / f"sensitivity_{name}_{mode}.png"
        fig.savefig(f, dpi=100)
        plt.close(fig)
        files.append(str(f))
    return files
