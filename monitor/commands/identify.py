"""``monitor identify RECORDING.mcap``: compression ratio from cranking, then per-cylinder
Wiebe m, duration and CF_alpha_w of every fired operating point."""
from __future__ import annotations

import argparse
import json
import math
import sys

from . import stage_progress


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help="MCAP recording (profile crank-monitor/1)")
    p.add_argument("--engine", metavar="FILE.toml", help="engine file to use instead of the recording's own "
                   "/engine/config (docs/engine-file.md)")
    p.add_argument("--source", choices=("speed", "pressure", "both"), default="speed",
                   help="identify from the crank speed (default), the pressure channel, or both")
    p.add_argument("--no-wheel-learning", action="store_true", help="do not learn tooth/run-out errors")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--cycles-per-block", type=_block_cycles, default=20, metavar="N",
                   help="cycles averaged per block (default 20); a phase shorter than a block is identified "
                        "on what it has, down to 3 cycles")


def _block_cycles(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--cycles-per-block must be a whole number, got {text!r}") from None
    if not 1 <= n <= 1000:
        raise argparse.ArgumentTypeError(f"--cycles-per-block must be in 1..1000, got {n}")
    return n


def run(args: argparse.Namespace) -> int:
    from monitor.engine.config import load_engine
    from monitor.analysis import analyze_recording
    from monitor.results import summary_json

    from monitor.analysis import NothingIdentifiable

    try:
        res = analyze_recording(args.recording, source=args.source, learn_wheel=not args.no_wheel_learning,
                                progress=stage_progress(not args.json), cycles_per_block=args.cycles_per_block,
                                engine=load_engine(args.engine) if args.engine else None)
    except NothingIdentifiable as exc:
        print(f"monitor identify: {exc}", file=sys.stderr)
        return 1
    out = summary_json(res)
    if args.json:
        json.dump(out, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    print(f"recording   {res.path}  ({res.engine})")
    for s in res.segments:
        print(f"  segment   {s['mode']:<9} {s['speed_rpm'] or float('nan'):7.0f} rpm  {s['blocks']} blocks, "
              f"{s['cycles']} cycles, {s['pressure_cycles']} pressure cycles")
    src = "from cranking" if res.cranking else "declared (no cranking phase)"
    print(f"compression ratio {res.compression_ratio:.3f} ({src})")
    print(f"wheel       {_wheel_text(res.wheel)}")
    for f in res.fired:
        op = f["operating_point"]
        p_im = op.get("intake_pressure_pa")
        intake = f"intake {p_im:.0f} Pa" if p_im is not None and math.isfinite(p_im) else \
            "intake pressure not recorded (the model's default used)"
        print(f"\nfired at {op.get('speed_rpm', float('nan')):.0f} rpm, {intake}")
        if "misfires" in f:
            mf = f["misfires"]
            print(f"  misfires: {mf['cycles_excluded']} cycles in {mf['blocks']} blocks (per cylinder "
                  f"{mf['cylinders']}) left out; identified on the {f['cycles_identified']} burning cycles")
        if "speed" in f:
            sp = f["speed"]
            print(f"  speed fit: residual {sp['residual_rms_rad_s']:.2e} rad/s rms (noise {sp['noise_rad_s']:.1e} rad/s), "
                  f"{sp['iterations']} iterations, {sp['wall_time_s']:.2f} s")
            lt = f.get("load_torque", {})
            if lt.get("model") == "measured":
                print(f"  load torque: measured {lt['measured_nm']:.1f} N m held (the model balances "
                      f"{lt['model_balancing_nm']:.1f} N m)")
            elif lt:
                print(f"  load torque: the model's balancing {lt['model_balancing_nm']:.1f} N m (no measured one used)")
            print("  cyl   form_factor      duration_deg      cf_heat         IMEP [bar]  MFB10/50/90 [deg ATDC]")
            for c in sp["cylinders"]:
                print(f"  {c['cylinder']:>3}   {c['form_factor']:6.3f}+-{c['form_factor_stderr']:.3f}   "
                      f"{c['duration_deg']:6.2f}+-{c['duration_deg_stderr']:.2f}   "
                      f"{c['cf_heat']:5.3f}+-{c['cf_heat_stderr']:.3f}   {c['imep_pa'] / 1e5:7.3f}   "
                      f"{c['mfb10_deg_atdc']:5.1f} / {c['mfb50_deg_atdc']:5.1f}+-{c['mfb50_deg_atdc_stderr']:.1f}"
                      f" / {c['mfb90_deg_atdc']:5.1f}")
                if c.get("wheel_limited"):
                    print(f"        MFB50 uncertainty set by the wheel orders {c['wheel_orders_unidentified']} that "
                          f"could not be learned here (+-{c['mfb50_deg_atdc_stderr_wheel']:.1f} deg)")
        if "pressure" in f:
            for k, p in f["pressure"].items():
                print(f"  pressure cyl {k}: m {p['form_factor']:.3f}, duration {p['duration_deg']:.2f}, "
                      f"CF {p['cf_heat']:.3f}, offset {p['offset_pa']:.0f} Pa, TDC shift {p['tdc_shift_deg']:.2f} deg")
    for p in res.problems:
        print(f"problem: {p}")
    return 0


def _wheel_text(wheel: dict) -> str:
    """One line on the wheel correction: where it was learned and its size, or why not."""
    if not wheel.get("learned"):
        return f"not learned ({wheel.get('reason', 'no reason given')}): the fits include the wheel's errors"
    text = (f"learned in the {wheel.get('phase', '?')} phase over {wheel.get('revolutions', 0)} revolutions: "
            f"tooth error {wheel.get('tooth_error_rms_deg', float('nan')):.4f} deg rms, run-out "
            f"{wheel.get('runout_rel', float('nan')):.2e} (relative)")
    if wheel.get("orders_from_pressure"):
        text += f"; orders {wheel['orders_from_pressure']['orders']} from the pressure channel"
    if wheel.get("orders_not_learned"):
        text += f"; orders {list(wheel['orders_not_learned'])} not learned (in the standard errors)"
    return text
