"""``monitor diagnose RECORDING.mcap``: what the simulation gets wrong, named, extended, measured."""
from __future__ import annotations

import argparse
import json
import sys

from . import number, prepare_plots_dir, stage_progress


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording")
    p.add_argument("--engine", metavar="FILE.toml", help="engine file to use instead of the recording's own "
                   "/engine/config (docs/engine-file.md)")
    p.add_argument("--json", action="store_true", help="one JSON object: findings and verdict")
    p.add_argument("--plots", metavar="DIR", help="residual before/after (angle domain and order spectrum)")
    p.add_argument("--cycles-per-block", type=number(2, 1000, integer=True), default=10, metavar="N",
                   help="cycles averaged per block (10; the diagnosis needs two blocks)")
    p.add_argument("--wheel-mode", choices=("chain", "joint"), default="chain",
                   help="chain: wheel learned by the signal chain in the motored phase (default); "
                        "joint: wheel pattern identified with the model from motored + fired data")


def run(args: argparse.Namespace) -> int:
    from monitor.engine.config import load_engine
    from monitor.analysis import NothingIdentifiable
    from monitor.diagnose.run import diagnose_recording, public_json

    prepare_plots_dir(args.plots)  # before the work: a diagnosis must not end on a bad plot path
    try:
        res = diagnose_recording(args.recording, cycles_per_block=args.cycles_per_block, plots_dir=args.plots,
                                 wheel_mode=args.wheel_mode, progress=stage_progress(),
                                 engine=load_engine(args.engine) if args.engine else None)
    except NothingIdentifiable as exc:
        print(f"monitor diagnose: {exc}", file=sys.stderr)
        return 1
    out = public_json(res)
    for f in out["data_quality"]["findings"]:
        print(f"monitor diagnose: data: {f}", file=sys.stderr)
    if args.json:
        keep = {"findings": out["findings"], "verdict": out["verdict"],
                "verdict_alternatives": out.get("verdict_alternatives", [])}
        keep.update({k: out[k] for k in ("noise_rad_s", "residual_rms_base_rad_s", "base_parameters", "wheel",
                                         "wall_time_s", "plots", "pressure_channel", "data_quality")
                     if out.get(k) is not None})
        json.dump(keep, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    print(f"recording  {out['recording']}")
    print(f"verdict    {out['verdict']}")
    if out.get("verdict_alternatives"):
        print(f"           {out['verdict_alternatives_text']}")
    dq = out["data_quality"]["findings"]
    print(f"data       {'; '.join(dq) if dq else 'clean (no lost, skipped or repaired data)'}")
    print(f"noise      {out['noise_rad_s']:.2e} rad/s per point (half trace); base residual "
          f"{out['residual_rms_base_rad_s']:.2e} rad/s rms")
    pc = out.get("pressure_channel")
    if pc:
        cyl = ", ".join(f"{k}: {c['imep_bar']:.2f} bar ({c['misfiring_cycles']} misfiring)"
                        for k, c in pc["cylinders"].items())
        print(f"pressure   net IMEP of the burning cycles {cyl}; spread {pc['imep_spread_rel'] * 100:.1f} %")
        if pc.get("friction_torque_from_pressure_nm") is not None:
            print(f"split      friction from the measured pressure and load {pc['friction_torque_from_pressure_nm']:.2f} "
                  f"+- {pc['gas_torque_from_pressure_sigma_nm']:.2f} N m, the model's {pc['friction_torque_model_nm']:.2f} N m")
    print("\nrank  cause                   score      rms before  rms after   accepted  extension")
    for i, f in enumerate(out["findings"], 1):
        print(f"{i:>4}  {f['cause']:<22} {f['score']:>9.3f}  {f['residual_rms_before_rad_s']:.3e}  "
              f"{f['residual_rms_after_rad_s']:.3e}  {'yes' if f['accepted'] else 'no':<8}  {f['extension']}")
    if out["findings"]:
        f = out["findings"][0]
        print(f"\nevidence: {f['evidence']}")
        print(f"parameters before: {params_text(f['parameters_before'])}")
        print(f"parameters after:  {params_text(f['parameters_after'])}")
    for p in out.get("plots", []):
        print(f"plot: {p}")
    return 0


#: unit suffixes of the parameter names, longest first: (suffix, unit shown)
_UNITS = (("_deg_atdc", "deg ATDC"), ("_rad_s", "rad/s"), ("_nm", "N m"), ("_hz", "Hz"), ("_deg", "deg"),
          ("_pa", "Pa"), ("_rel", "(relative)"))


def params_text(params: dict) -> str:
    """A finding's parameters as 'name value unit' pairs (the unit read from the name's suffix)."""
    parts = []
    for name, v in params.items():
        unit = next((u for suf, u in _UNITS if name.endswith(suf)), "")
        label = name[: -len(next(suf for suf, u in _UNITS if u == unit))] if unit else name
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            parts.append(f"{label.replace('_', ' ')} {v:.4g}{' ' + unit if unit else ''}")
        else:
            parts.append(f"{label.replace('_', ' ')} {v}")
    return ", ".join(parts)
