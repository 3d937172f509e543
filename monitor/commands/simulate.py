"""``monitor simulate``: one operating point of the reference (or given) engine."""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from . import check_output_file, number


#: finest integration step [deg]: bounds the work of one simulation (720 / step steps per cycle)
MIN_STEP_DEG = 0.01


def step_deg(text: str) -> float:
    """argparse type of ``--step-deg``: a step that divides 1 deg, in 0.01..1 deg."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and MIN_STEP_DEG <= v <= 1.0):
        raise argparse.ArgumentTypeError(f"must be in {MIN_STEP_DEG:g}..1 deg and divide 1 deg (1, 0.5, 0.25, 0.1, "
                                         f"...), got {text!r} (720 / step steps per cycle: the step sizes the work)")
    inv = 1.0 / v
    if abs(inv - round(inv)) > 1e-9:
        raise argparse.ArgumentTypeError(f"must divide 1 deg exactly (1, 0.5, 0.25, 0.2, 0.1, ...), got {text!r}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", help="engine TOML (default: the shipped DMB M202PB13)")
    p.add_argument("--speed-rpm", type=number(50.0, 10000.0, unit="rpm", reason="the cycle model's speed range"),
                   required=True)
    p.add_argument("--intake-pressure-pa", type=number(1e4, 4e5, unit="Pa"), default=1.0e5)
    p.add_argument("--intake-temperature-k", type=number(200.0, 500.0, unit="K"), default=305.0)
    p.add_argument("--ignition-deg-btdc", type=number(-20.0, 70.0, unit="deg BTDC"), default=35.0)
    p.add_argument("--lambda", dest="lambda_", type=number(0.7, 1.5), default=1.0)
    p.add_argument("--form-factor", type=number(0.0, 15.0, low_open=True, high_open=True),
                   help="Wiebe m (default: Bonatesta correlation)")
    p.add_argument("--duration-deg", type=number(5.0, 200.0, unit="deg"),
                   help="combustion duration (default: Lindstrom correlation)")
    p.add_argument("--cf-heat", type=number(0.0, 10.0, low_open=True), default=1.0,
                   help="heat-transfer correction factor CF_alpha_w")
    p.add_argument("--compression-ratio", type=number(2.0, 30.0, low_open=True, high_open=True),
                   help="override the engine's compression ratio")
    p.add_argument("--motored", action="store_true", help="ignition off")
    p.add_argument("--load-torque-nm", type=number(-1e4, 1e4, unit="N m"),
                   help="given dynamometer torque: report the speed drift per cycle instead of balancing")
    p.add_argument("--step-deg", type=step_deg, default=0.5, help="integration step (divides 1 deg; 0.01..1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="pressure, MFB and heat-release plot (paper Fig. 8a)")


def run(args: argparse.Namespace) -> int:
    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs, ModelOptions
    from monitor.simulation import simulate_engine

    if args.plot:
        check_output_file(args.plot, "--plot")  # before the work, not after it
    cfg = load_engine(args.engine)
    inp = CycleInputs(speed_rpm=args.speed_rpm, intake_pressure_pa=args.intake_pressure_pa,
                      intake_temperature_k=args.intake_temperature_k, ignition_deg_btdc=args.ignition_deg_btdc,
                      lambda_=args.lambda_, form_factor=args.form_factor, duration_deg=args.duration_deg,
                      cf_heat=args.cf_heat, compression_ratio=args.compression_ratio, fired=not args.motored)
    sim = simulate_engine(cfg, inp, options=ModelOptions(step_deg=args.step_deg), load_torque_nm=args.load_torque_nm)
    out = sim.to_json()
    if args.plot:
        from monitor.plots import plot_cycle

        plot_cycle(sim.cylinders[0], args.plot, title=f"{cfg.engine.name}, {args.speed_rpm:.0f} rpm")
    if args.json:
        json.dump(out, sys.stdout, allow_nan=False, default=_json_default)
        sys.stdout.write("\n")
    else:
        c = sim.cylinders[0]
        print(f"engine          {cfg.engine.name}   ({cfg.source})")
        print(f"speed           {args.speed_rpm:.0f} rpm, intake {args.intake_pressure_pa / 1e5:.3f} bar, "
              f"lambda {args.lambda_:.3f}, ignition {args.ignition_deg_btdc:.1f} deg BTDC")
        print(f"Wiebe           m = {c.form_factor:.3f}, duration = {c.duration_deg:.2f} deg, "
              f"SOC = {c.soc_deg_atdc:.1f} deg ATDC, CF_alpha_w = {c.cf_heat:.3f}")
        print(f"IMEP            gross {c.imep_gross_pa / 1e5:.3f} bar, net {c.imep_net_pa / 1e5:.3f} bar, "
              f"PMEP {c.pmep_pa / 1e5:.3f} bar")
        print(f"peak pressure   {c.pmax_pa / 1e5:.2f} bar at {c.pmax_deg_atdc:.1f} deg ATDC")
        print(f"MFB10/50/90     {c.mfb10_deg_atdc:.1f} / {c.mfb50_deg_atdc:.1f} / {c.mfb90_deg_atdc:.1f} deg ATDC")
        print(f"charge          trapped {c.trapped_mass_kg * 1e6:.1f} mg, residual {c.residual_fraction * 100:.2f} %, "
              f"fuel {c.fuel_mass_kg * 1e6:.2f} mg")
        for k, v in out.items():
            if k in ("omega_rad_s", "pressure_pa", "imep_pa_per_cylinder"):
                continue
            if k.startswith(("mean_speed", "fmep", "load_torque", "speed_fluct", "drift")):
                print(f"{k:<15} {v:.4g}")
        if args.plot:
            print(f"plot            {args.plot}")
    return 0


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o))
