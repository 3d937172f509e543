"""The product's pressure fit on the genset recordings, before and after polytropic pegging (issue 16).

Reads the recordings ``make genset-product`` left in ``--work`` (default /tmp/genset_product;
run that first) and runs ``analyze_recording(X.mcap, source="pressure")`` twice per load
point: as the product does now (``monitor.identify.pressure.pegging_plan`` decides, an
unpegged trace is pegged polytropically and, without an intake pressure in the recording,
the model's intake pressure is the pegged trace at intake BDC) and with ``pegging_plan``
replaced by the old behaviour (offset started at 0 +- 5 bar, the operating point's intake
pressure: 1 bar when the recording gives none). Cylinder 1 of identify's steady segment, the
parameters on a bound from the fit's own ``active_bounds`` (genset_product.py reconstructs
the offset's box as 0 +- 5 bar, which no longer holds for a pegged trace). Writes
``pegging_before_after.json`` and ``.md`` next to this file.

    PYTHONPATH=. python benchmarks/results/genset_product/pegging_before_after.py [--work DIR]
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import subprocess
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
POINTS = ["E0-FullLoad-record1"] + [f"{f}-{ld}" for f in ("E0", "E5", "E10", "E15")
                                    for ld in ("NoLoad", "HalfLoad", "FullLoad")]


def _identify(path: Path) -> dict:
    from monitor.analysis import analyze_recording
    from monitor.results import summary_json

    t0 = time.perf_counter()
    d = summary_json(analyze_recording(path, source="pressure"))
    p = dict((d.get("pressure") or {}).get("1") or {})
    p["_wall_s"] = time.perf_counter() - t0
    seg = d["segments_fired"][d["steady_segment"]]
    p["_cycles"] = seg.get("cycles")
    return p


def main() -> int:
    import monitor.identify.pressure as P

    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, default=Path("/tmp/genset_product"))
    args = ap.parse_args()
    plan = P.pegging_plan
    rows = []
    for name in POINTS:
        path = args.work / f"{name}.mcap"
        if not path.exists():
            print(f"{name}: {path} missing (run make genset-product first)")
            continue
        P.pegging_plan = lambda cfg, tr, inputs, **kw: (inputs, "zero", {})
        try:
            before = _identify(path)
        finally:
            P.pegging_plan = plan
        after = _identify(path)
        rows.append({"load_point": name, "before": before, "after": after})
        print(f"{name}: rms {before['residual_rms_pa'] / 1e5:.2f} -> {after['residual_rms_pa'] / 1e5:.2f} bar, "
              f"offset {before['offset_pa'] / 1e5:.2f} -> {after['offset_pa'] / 1e5:.2f} bar, "
              f"bounds {sorted(before['active_bounds'])} -> {sorted(after['active_bounds'])}")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=HERE).stdout.strip()
    dirty = subprocess.run(["git", "status", "--short", "--untracked-files=no", "--", "monitor", "replay"],
                           capture_output=True, text=True, cwd=HERE).stdout.split("\n")
    out = {"generated_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "commit": commit,
           "uncommitted_product_changes": [s.strip() for s in dirty if s.strip()], "work": str(args.work),
           "rows": rows}
    (HERE / "pegging_before_after.json").write_text(json.dumps(out, indent=1, default=float))

    def b(p: dict) -> str:
        ab = p.get("active_bounds") or {}
        return ", ".join(f"{k} {v}" for k, v in ab.items()) or "none"

    lines = [
        "# Genset pressure fit: before / after polytropic pegging (issue 16)", "",
        f"Generated {out['generated_utc']} on commit {commit} by "
        "`PYTHONPATH=. python benchmarks/results/genset_product/pegging_before_after.py` on the recordings of "
        f"`make genset-product` ({args.work}; uncommitted changes to monitor/ and replay/ at the time: "
        f"{', '.join(out['uncommitted_product_changes']) or 'none'}). Both columns are "
        "`analyze_recording(X.mcap, source='pressure')`, cylinder 1 of identify's steady segment; *before*: "
        "`pegging_plan` replaced by the old behaviour (offset start 0, box +-5 bar, intake pressure 1 bar). "
        "Bounds: the fit's own `active_bounds`. Offset in bar of the import's 13.0 bar/V scale.", "",
        "| point | cycles | rms before [bar] | rms after [bar] | offset before [bar] | offset after [bar] | "
        "offset box after [bar] | polytropic offset [bar] (n) | intake used after [bar] | on bound before | "
        "on bound after | m / dur / CF after |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p0, p1 = r["before"], r["after"]
        peg = (p1.get("pegging") or {}).get("polytropic") or {}
        box = (p1.get("offset_start") or {}).get("box_pa") or [float("nan")] * 2
        pin = (p1.get("pegging") or {}).get("intake_pressure_pa")
        lines.append(
            f"| {r['load_point']} | {p1['_cycles']} | {p0['residual_rms_pa'] / 1e5:.2f} | "
            f"{p1['residual_rms_pa'] / 1e5:.2f} | {p0['offset_pa'] / 1e5:.2f} | {p1['offset_pa'] / 1e5:.2f} | "
            f"{box[0] / 1e5:.2f}..{box[1] / 1e5:.2f} | "
            f"{peg.get('offset_pa', float('nan')) / 1e5:.2f} ({peg.get('exponent', float('nan')):.3f}) | "
            f"{(pin if pin is not None else float('nan')) / 1e5:.3f} | {b(p0)} | {b(p1)} | "
            f"{p1['form_factor']:.2f} / {p1['duration_deg']:.1f} / {p1['cf_heat']:.2f} |")
    (HERE / "pegging_before_after.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {HERE / 'pegging_before_after.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
