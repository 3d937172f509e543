"""``monitor bench``: run the virtual test bench and write a recording (or publish on a CAN bus).

A session: a cranking phase (starter, ``--cranking-rpm``), an optional motored phase
(dynamometer-driven, ``--motored-rpm``), then one fired phase per ``--speed-rpm`` value at
intake pressure ``--load`` (bar absolute; 1.0 = wide open throttle), each held for
``--seconds`` of engine time, with ``--ramp-cycles`` cycles of transition in between.

By default the bench makes what a bench elsewhere records: 6 cranking cycles (about 3 s at
250 rpm), no motored phase, and a normal production wheel (``DEFAULT_WHEEL``: 0.03 deg rms
pitch error, 0.04 deg run-out) unless ``--perfect-wheel`` or the wheel effects are given, 10 ns
of timer jitter and 3 % cycle-to-cycle variation of the form factor (``--ideal``: none of these).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from . import FlagError, check_output_file, number

#: the wheel of a default bench recording: a normal production wheel
DEFAULT_WHEEL = {"tooth_error_deg": 0.03, "runout": 7.0e-4}
#: and what every real bench has (the evaluation's usual imperfections): timer jitter and
#: cycle-to-cycle variation of the combustion
DEFAULT_IMPERFECTIONS = {"jitter_ns": 10.0, "cov_form_factor": 0.03}


def _epilog() -> str:
    from monitor.bench.effects import effects_help

    return ("effects (--effect NAME=VALUE, all off by default; see monitor/bench/effects.py):\n" + effects_help()
            + "\n\nexample:\n  monitor bench --out m202.mcap --speed-rpm 3000 --load 1.0 --seconds 2 "
              "--effect jitter_ns=20 --effect tooth_error_deg=0.02")


#: most engine time of one bench run [s]: keeps its memory and time bounded (one cycle
#: schedule entry per engine cycle, the recording written as it goes)
MAX_SESSION_S = 3600.0
#: speed range of the bench's cycle model [rpm] (monitor/bench/session.py Phase.validate)
SPEED_RANGE = (50.0, 10000.0)
MAX_FIRED_POINTS = 100


def add_arguments(p: argparse.ArgumentParser) -> None:
    rpm = number(*SPEED_RANGE, unit="rpm", reason="the speed range of the bench's cycle model")
    rpm_or_off = number(*SPEED_RANGE, unit="rpm", also=(0.0,), reason="the speed range of the bench's cycle model; "
                        "0 = no such phase")
    secs = number(0.0, MAX_SESSION_S, low_open=True, unit="s",
                  reason=f"engine time; at most {MAX_SESSION_S:g} s keeps one bench run's memory bounded")
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = _epilog()
    p.add_argument("--out", metavar="FILE.mcap", help="recording to write (crank-monitor/1)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file (refused otherwise)")
    p.add_argument("--engine", help="engine TOML (default: the shipped DMB M202PB13)")
    p.add_argument("--effect", action="append", default=[], metavar="NAME=VALUE",
                   help="switch on an effect with a magnitude (repeatable; list below)")
    p.add_argument("--seconds", type=secs, default=2.0,
                   help=f"engine time of each fired phase [s] (default 2, at most {MAX_SESSION_S:g} in all)")
    p.add_argument("--seed", type=number(0, 2**63 - 1, integer=True), default=0,
                   help="random seed (default 0): same seed, same ticks")
    p.add_argument("--speed-rpm", type=rpm, nargs="+", default=[3000.0],
                   help=f"fired phase speed(s) [rpm, {SPEED_RANGE[0]:g}..{SPEED_RANGE[1]:g}]")
    p.add_argument("--load", type=number(0.1, 4.0, unit="bar", reason="the intake pressure in bar, absolute; 1.0 = WOT"),
                   nargs="+",
                   default=[1.0],
                   help="intake pressure of the fired phase(s) [bar abs., 1.0 = WOT]; one value or one per speed")
    p.add_argument("--ignition-deg-btdc", type=number(-20.0, 70.0, unit="deg BTDC"), default=30.0,
                   help="spark advance [deg BTDC] (default 30)")
    p.add_argument("--lambda", dest="lambda_", type=number(0.7, 1.5), default=1.0,
                   help="air-fuel equivalence ratio (default 1)")
    p.add_argument("--cranking-rpm", type=rpm_or_off, default=250.0, help="cranking speed [rpm]; 0 = no cranking phase")
    p.add_argument("--cranking-cycles", type=number(1, 1000, integer=True), default=6,
                   help="cranking cycles (default 6, about 3 s at 250 rpm)")
    p.add_argument("--ideal", action="store_true",
                   help="no default imperfections (wheel, timer jitter, cycle-to-cycle variation): only --effect")
    p.add_argument("--perfect-wheel", action="store_true",
                   help="no tooth-pitch or run-out error (default: a production wheel, 0.03 deg rms pitch "
                        "and 0.04 deg run-out, unless --effect tooth_error_deg/runout are given)")
    p.add_argument("--motored-rpm", type=rpm_or_off, default=0.0,
                   help="motored (wheel-learning) phase speed [rpm]; 0 = none")
    p.add_argument("--motored-seconds", type=secs, default=2.0, help="engine time of the motored phase [s]")
    p.add_argument("--ramp-cycles", type=number(0, 1000, integer=True), default=4,
                   help="cycles of each transition (default 4)")
    p.add_argument("--can-frames", action="store_true", help="write the edges as CrankEdge frames on /can/frames")
    p.add_argument("--pressure", action="store_true", help="also write /cylinder/<k>/pressure per cycle")
    p.add_argument("--no-truth-omega", action="store_true", help="do not write the per-cycle true speed")
    p.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    p.add_argument("--json", action="store_true",
                   help="print one JSON object: what was written or published, the session and its effects")
    p.add_argument("--can-interface", help="publish the edges live on this python-can interface (e.g. socketcan)")
    p.add_argument("--can-channel", help="python-can channel for --can-interface (e.g. vcan0)")
    p.add_argument("--time-scale", type=number(0.0, 1e6), default=1.0,
                   help="live publication speed relative to real time (default 1; 0 = as fast as possible)")


def session_seconds(args: argparse.Namespace) -> float:
    """Engine time of the session the flags describe (ramps counted at their end speed)."""
    speeds = list(args.speed_rpm)
    t = args.seconds * len(speeds) + (args.motored_seconds if args.motored_rpm else 0.0)
    if args.cranking_rpm:
        t += args.cranking_cycles * 120.0 / args.cranking_rpm
    ramps = len(speeds) + bool(args.motored_rpm) + bool(args.cranking_rpm) - 1
    t += ramps * args.ramp_cycles * 120.0 / min(speeds + ([args.motored_rpm] if args.motored_rpm else []))
    return t


def check_args(args: argparse.Namespace) -> None:
    """The checks that need several flags; FlagError naming them."""
    if not args.out and not args.can_interface:
        raise FlagError("give --out FILE.mcap (recording) or --can-interface/--can-channel (live publication)")
    if args.can_interface and not args.can_channel:
        raise FlagError("--can-interface needs --can-channel")
    speeds, loads = list(args.speed_rpm), list(args.load)
    if len(speeds) > MAX_FIRED_POINTS:
        raise FlagError(f"--speed-rpm takes at most {MAX_FIRED_POINTS} values, got {len(speeds)}")
    if len(loads) not in (1, len(speeds)):
        raise FlagError(f"--load takes one value or one per --speed-rpm ({len(speeds)}), got {len(loads)}")
    t = session_seconds(args)
    if not t <= MAX_SESSION_S:
        raise FlagError(f"the session is {t:.0f} s of engine time (--seconds x {len(speeds)} --speed-rpm value(s) "
                        f"+ --motored-seconds + cranking and ramps); at most {MAX_SESSION_S:g} s keeps one bench "
                        "run's memory bounded")
    if args.out:
        check_output_file(args.out, "--out", overwrite=bool(getattr(args, "overwrite", False)))


def _partial_path(target: str) -> str:
    d, name = os.path.split(target)
    return os.path.join(d, f".{name}.partial-{os.getpid()}")


class _Progress:
    def __init__(self, total: int, stream=None):
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.last = 0.0
        self.t0 = time.perf_counter()

    def __call__(self, ev) -> None:
        topic = getattr(ev, "topic", None)
        if topic != "/truth/cycle":
            return
        d = ev.data
        now = time.perf_counter()
        n = d["cycle"] + 1
        if now - self.last < 0.2 and n < self.total:
            return
        self.last = now
        self.stream.write(f"\rbench: cycle {n}/{self.total}  {d['t_end_s']:.2f} s engine time  "
                          f"{d['mode']} {d['mean_speed_rpm']:.0f} rpm   ")
        self.stream.flush()

    def done(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def run(args: argparse.Namespace) -> int:
    from monitor.bench.effects import Effects
    from monitor.bench.output import publish_can, write_recording
    from monitor.bench.runner import VirtualBench
    from monitor.bench.session import standard_session
    from monitor.engine.config import load_engine

    check_args(args)
    speeds, loads = list(args.speed_rpm), list(args.load)
    if len(loads) == 1:
        loads = loads * len(speeds)
    effects = Effects.from_any(args.effect)
    if not args.ideal:
        given = effects.as_dict()
        defaults = {k: v for k, v in DEFAULT_IMPERFECTIONS.items() if k not in given}
        if not args.perfect_wheel and not ({"tooth_error_deg", "runout"} & set(given)):
            defaults.update(DEFAULT_WHEEL)
        effects = Effects.from_any({**defaults, **given})
    cfg = load_engine(args.engine)
    spec = standard_session(fired=[(s, l * 1e5) for s, l in zip(speeds, loads)], seconds=args.seconds,
                            cranking_rpm=args.cranking_rpm or None, cranking_cycles=args.cranking_cycles,
                            motored_rpm=args.motored_rpm or None, motored_seconds=args.motored_seconds,
                            ignition_deg_btdc=args.ignition_deg_btdc, lambda_=args.lambda_,
                            ramp_cycles=args.ramp_cycles, pressure=args.pressure,
                            truth_omega=not args.no_truth_omega)
    bench = VirtualBench(cfg, spec, effects, args.seed)
    prog = _Progress(bench.total_cycles)
    t0 = time.perf_counter()
    try:
        if args.can_interface:
            from monitor.acquisition.can_source import open_bus

            bus = open_bus(args.can_interface, args.can_channel)
            try:
                frames = publish_can(bus, bench.events(), time_scale=args.time_scale or None, on_event=prog)
            finally:
                bus.shutdown()
            prog.done()
            summary = {"published_frames": int(frames), "can": f"{args.can_interface}:{args.can_channel}"}
            if not args.json:
                print(f"published {frames} CrankEdge frames on {args.can_interface}:{args.can_channel}")
        else:
            target = args.out
            tmp = _partial_path(target) if os.path.lexists(target) else None  # --overwrite: the old file stays
            try:                                                                # until the new one is complete
                counts = write_recording(tmp or target, bench.events(), can_frames=args.can_frames,
                                         compression=args.compression, on_event=prog)
                if tmp:
                    os.replace(tmp, target)
            finally:
                if tmp and os.path.lexists(tmp):
                    os.unlink(tmp)
            prog.done()
            summary = {"out": str(args.out), **{k: int(v) for k, v in counts.items()}}
            if not args.json:
                print(f"wrote {args.out}: {bench.total_cycles} cycles, {counts['edges']} edges, "
                      f"{counts['operating_points']} operating points, {counts['pressure_cycles']} pressure cycles, "
                      f"{counts['truth']} truth messages ({time.perf_counter() - t0:.1f} s)")
    except BaseException:
        prog.done()
        raise
    if args.json:
        summary |= {"cycles": int(bench.total_cycles), "engine": cfg.engine.name, "seed": int(args.seed),
                    "effects": effects.as_dict(), "speed_rpm": speeds, "load_bar": loads,
                    "cranking_rpm": args.cranking_rpm, "motored_rpm": args.motored_rpm,
                    "wall_time_s": time.perf_counter() - t0}
        json.dump(summary, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    return 0
