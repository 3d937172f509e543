"""``monitor sensitivity``: the paper's one-at-a-time sensitivity study."""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from . import number, prepare_plots_dir


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine")
    p.add_argument("--speed-rpm", type=number(500, 10000, unit="rpm", reason="the fired reference point"), default=3000.0)
    p.add_argument("--json", action="store_true")
    p.add_argument("--plots", metavar="DIR")


def run(args: argparse.Namespace) -> int:
    from monitor.engine.config import load_engine
    from monitor.sensitivity import plot_sensitivity, run_sensitivity

    prepare_plots_dir(args.plots)  # before the work: the study must not end on a bad plot path
    res = run_sensitivity(load_engine(args.engine), speed_rpm=args.speed_rpm)
    if args.plots:
        res["plots"] = plot_sensitivity(res, args.plots)
    if args.json:
        def d(o):
            if isinstance(o, np.ndarray):
                return o.tolist()
            if isinstance(o, np.generic):
                return o.item()
            raise TypeError(type(o))
        json.dump(res, sys.stdout, default=d)
        sys.stdout.write("\n")
        return 0
    r = res["reference"]
    print(f"reference {r['speed_rpm']:.0f} rpm WOT: IMEP {r['imep_pa'] / 1e5:.2f} bar, peak {r['pmax_pa'] / 1e5:.1f} bar at "
          f"{r['pmax_deg_atdc']:.1f} deg ATDC, speed fluctuation {r['speed_fluctuation_pp_rel'] * 100:.3f} % p-p, "
          f"FMEP {r['fmep_pa'] / 1e5:.2f} bar")
    print(f"cranking {res['cranking_reference']['speed_rpm']:.0f} rpm: fluctuation "
          f"{res['cranking_reference']['speed_fluctuation_pp_rel'] * 100:.1f} % p-p")
    print("\nparameter           change  mode      speed dev min %   max %    max |dp| bar   dIMEP kPa")
    for v in res["variations"]:
        print(f"{v['parameter']:<18} {v['relative_change'] * 100:+5.0f} %  {v['mode']:<8}  {v['speed_dev_min_rel'] * 100:9.4f}  "
              f"{v['speed_dev_max_rel'] * 100:9.4f}   {v['max_abs_pressure_change_pa'] / 1e5:9.3f}   "
              f"{v['imep_change_pa'] / 1e3:8.2f}")
    print("\npaper:", "; ".join(f"{k}: {v}" for k, v in res["paper_extremes"].items()))
    for f in res.get("plots", []):
        print("plot:", f)
    return 0
