"""``monitor import-daq``: raw sampled wheel / pressure voltages -> a ``crank-monitor/1`` recording.

Example (a file of the TU/e genset's Group 14 layout: column 1 time, 2 wheel, 3 pressure)::

    monitor import-daq ENGINEOFF3.txt.gz \\
        --sample-rate-hz 100000 --wheel-column 2 --pressure-column 3 \\
        --engine monitor/engine/data/genset_gx200.toml --out engineoff3.mcap

Several files are concatenated in order into one recording (see monitor/daq_import.py).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

from . import FlagError, check_output_file, number


#: the command-line flag of each DaqOptions field (messages name flags, not field names)
FLAGS = {"wheel_column": "--wheel-column", "pressure_column": "--pressure-column", "time_column": "--time-column",
         "columns": "--wheel-column/--pressure-column/--time-column", "sample_rate_hz": "--sample-rate-hz",
         "pressure_gain_bar_per_v": "--pressure-gain-bar-per-v", "pressure_offset_v": "--pressure-offset-v",
         "peg_pa": "--peg-pa", "polarity": "--edge", "mode": "--mode", "step_deg": "--step-deg",
         "phase_parity": "--phase-parity", "timing_fraction": "--fixed-level", "threshold_v": "--threshold-v",
         "hysteresis_v": "--hysteresis-v"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="DAQ text tables (.gz read transparently)")
    p.add_argument("--out", required=True, metavar="FILE.mcap", help="recording to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file (refused otherwise)")
    p.add_argument("--engine", help="engine TOML (default: the shipped TU/e genset file genset_gx200.toml)")
    p.add_argument("--sample-rate-hz", type=number(0.0, None, low_open=True, unit="Hz"), default=100_000.0)
    p.add_argument("--wheel-column", type=number(1, 10_000, integer=True), required=True,
                   help="1-based column of the wheel voltage")
    p.add_argument("--pressure-column", type=number(1, 10_000, integer=True),
                   help="1-based column of the pressure voltage (omit: none)")
    p.add_argument("--time-column", type=number(0, 10_000, integer=True), default=1,
                   help="1-based time column, checked against --sample-rate-hz (0: none)")
    p.add_argument("--pressure-gain-bar-per-v", type=number(0.0, None, low_open=True, unit="bar/V"), default=None,
                   help="pressure gain (default 13.0, the Group 14 value; the motored fit gives 14.0-14.9; "
                        "the training-set files need about 52)")
    p.add_argument("--pressure-offset-v", type=number(unit="V"), default=0.0,
                   help="voltage subtracted before the gain")
    p.add_argument("--peg-pa", type=number(0.0, None, low_open=True, unit="Pa"),
                   help="peg each cycle: mean over 185..175 deg BTDC = this (default: no pegging)")
    p.add_argument("--edge", choices=("rising", "falling"), default="rising", help="wheel voltage edge to latch")
    p.add_argument("--threshold-v", type=number(unit="V"), help="trigger level (default: from the signal levels)")
    p.add_argument("--hysteresis-v", type=number(0.0, None, unit="V"), help="trigger hysteresis band width")
    p.add_argument("--fixed-level", action="store_true",
                   help="time edges at --threshold-v instead of at half of each pulse's own swing")
    p.add_argument("--mode", choices=("auto", "fired", "motored"), default="auto",
                   help="operating mode (auto: per cycle from the pressure)")
    p.add_argument("--phase-parity", type=int, choices=(0, 1),
                   help="force the 720 deg phase (which revolution holds the compression TDC)")
    p.add_argument("--step-deg", type=number(0.0, 10.0, low_open=True, unit="deg"), default=0.5,
                   help="pressure angle grid (divides 720 deg)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    p.add_argument("--report", metavar="FILE.json", help="write the import report as JSON")
    p.add_argument("--json", action="store_true", help="print the report as JSON")


def _options(args: argparse.Namespace, gain: float):
    from monitor.daq_import import DaqImportError, DaqOptions

    if args.fixed_level and args.threshold_v is None:
        raise FlagError("--fixed-level needs --threshold-v (the level the edges are timed at)")
    try:
        return DaqOptions(wheel_column=args.wheel_column, pressure_column=args.pressure_column,
                          time_column=args.time_column or None, sample_rate_hz=args.sample_rate_hz,
                          pressure_gain_bar_per_v=gain, pressure_offset_v=args.pressure_offset_v, peg_pa=args.peg_pa,
                          polarity=args.edge, threshold_v=args.threshold_v, hysteresis_v=args.hysteresis_v,
                          timing_fraction=0.0 if args.fixed_level else 0.5, mode=args.mode,
                          phase_parity=args.phase_parity, step_deg=args.step_deg)
    except DaqImportError as exc:
        if exc.option == "phase_parity" and args.pressure_column is None:
            raise FlagError("without --pressure-column the 720 deg phase must be given: --phase-parity 0 or 1") \
                from None
        if exc.option in FLAGS:
            raise FlagError(f"{FLAGS[exc.option]}: {exc.why}") from None
        raise


def run(args: argparse.Namespace) -> int:
    from importlib import resources

    from monitor.engine.config import load_engine
    from monitor.daq_import import DEFAULT_GAIN_BAR_PER_V, import_daq

    if args.engine:
        cfg = load_engine(args.engine)
    else:
        with resources.as_file(resources.files("monitor.engine").joinpath("data", "genset_gx200.toml")) as path:
            cfg = load_engine(path)
    gain = DEFAULT_GAIN_BAR_PER_V if args.pressure_gain_bar_per_v is None else args.pressure_gain_bar_per_v
    opts = _options(args, gain)
    for f in args.files:  # the inputs first: a typo in a file name is reported as such
        if not os.path.isfile(f):
            raise FlagError(f"{f}: no such file" if not os.path.exists(f) else f"{f}: not a file")
    check_output_file(args.out, "--out", overwrite=bool(args.overwrite))
    if args.report:
        check_output_file(args.report, "--report")
    target = args.out
    # --overwrite: the new recording goes to a sibling file that replaces the old one only when complete
    tmp = os.path.join(os.path.dirname(target), f".{os.path.basename(target)}.partial-{os.getpid()}") \
        if os.path.lexists(target) else None
    try:
        rep = import_daq(args.files, tmp or target, cfg, opts, compression=args.compression)
        if tmp:
            os.replace(tmp, target)
    finally:
        if tmp and os.path.lexists(tmp):
            os.unlink(tmp)
    if args.pressure_gain_bar_per_v is None and args.pressure_column is not None:
        rep.setdefault("notes", []).append(f"pressure gain assumed {gain} bar/V (not given)")
    if args.report:
        with open(args.report, "w", encoding="utf-8") as f:
            json.dump(rep, f, indent=2, allow_nan=True)
    if args.json:
        json.dump(rep, sys.stdout, allow_nan=True)
        sys.stdout.write("\n")
        return 0
    print(f"engine      {cfg.engine.name} ({cfg.source})")
    print(f"recording   {args.out}: {rep['recording']['messages']} messages, "
          f"{rep['recording']['pressure_cycles']} pressure cycles")
    for f in rep["files"]:
        ph = f["phase"][0] if f["phase"] else {}
        wb = f.get("weak_tooth_bias_deg") or {}
        ratio = f"{ph['peak_ratio_median']:.1f} (min {ph['peak_ratio_min']:.1f})" if "peak_ratio_median" in ph \
            else "given"
        print(f"{f['source']}")
        print(f"  {f['valid_revolutions']}/{f['revolutions']} revolutions valid, {f['pattern_errors']} pattern errors, "
              f"{f['speed_rpm']:.0f} rpm; triggered edges per revolution {f['triggered_edges_per_revolution']}")
        print(f"  weak tooth: {f['weak_tooth_triggered']} triggered, {f['weak_tooth_recovered']} recovered, "
              f"{f['weak_tooth_lost']} lost; its edge is {wb.get('mean', float('nan')):+.2f} deg off nominal")
        print(f"  phase: compression peak ratio {ratio}, agreement {ph.get('agreement', float('nan')):.2f}; "
              f"cycles {f['modes']}")
        for w in f.get("warnings", []):
            print(f"  warning: {w}")
    for n in rep.get("notes", []):
        print(f"note        {n}")
    return 0
