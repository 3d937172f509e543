"""``monitor experiment``: the paper's virtual identification experiments as a report."""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", help="engine TOML (default: the shipped DMB M202PB13)")
    p.add_argument("--no-noise-study", action="store_true", help="skip the identity-vs-noise table")
    p.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    from monitor.engine.config import load_engine
    from monitor.evaluate.experiments import run_all

    cfg = load_engine(args.engine)
    res = run_all(cfg, noise_study=not args.no_noise_study)
    if args.json:
        json.dump(res, sys.stdout, default=lambda o: o.item() if isinstance(o, np.generic) else str(o))
        sys.stdout.write("\n")
        return 0
    meas = res["measurement"]
    print(f"measurement: {meas['n_cycles']} cycles averaged, {meas['timer_hz'] / 1e6:.0f} MHz timer, "
          f"{meas['jitter_s'] * 1e9:.0f} ns rms timing noise")
    for key in ("identity", "systematic_cr", "systematic_cr_remedy"):
        r = res[key]
        print(f"\n{key}: max |error| {r['max_abs_error_rel'] * 100:.2f} %, residual {r['residual_rms_rad_s']:.2e} rad/s"
              f" (noise {r['noise_rad_s']:.1e}), {r['wall_time_s']:.1f} s")
        if "compression_ratio_identified" in r["extra"]:
            print(f"  compression ratio from cranking: {r['extra']['compression_ratio_identified']:.4f} "
                  f"(true {r['extra']['compression_ratio_true']:.4f})")
        print("  cyl   m error %   duration error %   CF error %   IMEP error kPa")
        for k, (e, di) in enumerate(zip(r["errors_rel"], r["imep_error_pa"])):
            print(f"  {k + 1:>3}   {e['form_factor'] * 100:8.3f}   {e['duration_deg'] * 100:10.3f}   "
                  f"{e['cf_heat'] * 100:10.3f}   {di / 1e3:10.2f}")
    p = res["paper_systematic_errors"]
    print(f"\npaper (CR -2 %): m +{p['form_factor'] * 100:.0f} %, duration +{p['duration_deg'] * 100:.1f} %, "
          f"CF +{p['cf_heat'] * 100:.0f} %, IMEP about {p['imep_pa'] / 1e3:.0f} kPa")
    if "identity_vs_noise" in res:
        print("\nidentity vs measurement noise:")
        for row in res["identity_vs_noise"]:
            print(f"  {row['n_cycles']:>4} cycles, {row['jitter_s'] * 1e9:4.0f} ns: max |error| "
                  f"{row['max_abs_error_rel'] * 100:6.2f} %, trace noise {row['noise_rad_s']:.1e} rad/s")
    return 0
