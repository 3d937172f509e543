"""``monitor live --interface socketcan --channel can0``: the monitor node on a live CAN bus.

CrankEdge frames (``monitor/acquisition``) -> signal chain -> identification worker ->
sinks; ``--record FILE.mcap`` keeps every received frame (``/can/frames``) with the engine
description, so the session can be replayed bit for bit. A live bus carries no operating
point: give the known set point with ``--mode``/``--ignition-deg-btdc``/... (recorded as
``/bench/operating_point``); otherwise blocks below ``--cranking-max-rpm`` are cranking and
the rest fired. The session ends with Ctrl-C, after ``--duration`` seconds or after
``--idle-timeout`` seconds without frames; the recording is always closed cleanly
(summary and footer written), queued blocks are reported as skipped on Ctrl-C. Exit status:
0 the session ended by ``--duration`` / ``--idle-timeout`` with a result, 1 without one (no
block identified: no frames, a dead sensor, too short), 2 bad input (the bus cannot be
opened, a bad flag), 130 / 143 / 129 ended by SIGINT (Ctrl-C) / SIGTERM / SIGHUP (the
recording and log are finished first), as every command.
``--diagnose-every N`` (shared with ``monitor replay``; default 6, 0 = off) runs the
diagnosis in a low-priority background thread on the latest steady fired blocks; on Ctrl-C
a running diagnosis gets two seconds, then its result is dropped (counted).
"""
from __future__ import annotations

import argparse
import errno
import sys
import time

from . import check_output_file, interrupt_exit_code, interrupt_name, number
from .replay import (add_node_arguments, add_output_arguments, build_sink, node_options, report,
                     write_summary_json)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--interface", default="socketcan", help="python-can interface (socketcan; virtual in tests)")
    p.add_argument("--channel", default="can0", help="CAN channel (can0, vcan0, ...)")
    p.add_argument("--bitrate", type=int, default=None, help="bus bitrate (ignored by socketcan: set it with ip link)")
    p.add_argument("--engine", metavar="FILE.toml", default=None, help="engine description (default: the reference engine)")
    p.add_argument("--record", metavar="FILE.mcap", default=None, help="record the received frames")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --record file (refused otherwise)")
    secs = number(0.0, 1e7, low_open=True, unit="s")
    p.add_argument("--duration", type=secs, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--idle-timeout", type=secs, default=None, metavar="S", help="stop after S seconds without frames")
    op = p.add_argument_group("operating point (a live bus carries none)")
    op.add_argument("--mode", choices=("fired", "motored", "cranking"), default=None)
    op.add_argument("--speed-rpm", type=number(0.0, 1e5, low_open=True, unit="rpm"), default=None)
    op.add_argument("--ignition-deg-btdc", type=number(-90.0, 90.0, unit="deg"), default=None)
    op.add_argument("--lambda", dest="lambda_", type=number(0.0, 10.0, low_open=True), default=None)
    op.add_argument("--intake-pressure-pa", type=number(0.0, 1e7, low_open=True, unit="Pa"), default=None)
    op.add_argument("--intake-temperature-k", type=number(0.0, 2000.0, low_open=True, unit="K"), default=None)
    op.add_argument("--load-torque-nm", type=number(), default=None)
    p.add_argument("--cranking-max-rpm", type=number(0.0, 1e5, low_open=True, unit="rpm"), default=600.0,
                   help="without --mode: blocks slower than this are cranking (600)")
    add_node_arguments(p)
    add_output_arguments(p)


def operating_point_from_args(args: argparse.Namespace):
    from monitor.signal.types import OperatingPoint

    keys = ("speed_rpm", "ignition_deg_btdc", "lambda_", "intake_pressure_pa", "intake_temperature_k", "load_torque_nm")
    kw = {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}
    if args.mode is None and not kw:
        return None
    return OperatingPoint(mode=args.mode or "fired", **kw)


class Recorder:
    """Writes the frames the source hands to its ``frame_hook``; the engine description goes
    first and the operating point (if any) at the first frame's log time. A write error
    (disk full, clock stepping back) stops the recording, is reported once, and never stops
    the session."""

    def __init__(self, path, cfg, op=None, log=None):
        from replay.writer import RecordingWriter

        self.writer = RecordingWriter(path)
        self.writer.write_engine_config(cfg)
        self._op = op
        self.frames = 0
        self.error: str | None = None
        self._log = log or (lambda m: print(m, file=sys.stderr))

    def hook(self, data: bytes, arbitration_id: int, extended: bool, log_time_ns: int) -> None:
        if self.error is not None:
            return
        try:
            if self._op is not None:
                op, self._op = self._op, None
                self.writer.write_operating_point(op, log_time_ns)
            self.writer.write_can_frame(data, log_time_ns, arbitration_id, extended)
            self.frames += 1
        except Exception as exc:  # noqa: BLE001 - the session goes on without the recording
            self.error = f"{type(exc).__name__}: {exc}"
            self._log(f"monitor live: recording stopped: {self.error}")

    def close(self) -> None:
        self.writer.close()


def run_session(source, node, *, duration_s: float | None = None, idle_timeout_s: float | None = None):
    """Feed the source's events to the node until it ends; returns False, or the
    KeyboardInterrupt (true) that ended it: Ctrl-C, or SIGTERM / SIGHUP via monitor.cli."""
    try:
        for ev in source.events(duration_s=duration_s, idle_timeout_s=idle_timeout_s):
            node.process(ev)
    except KeyboardInterrupt as exc:
        return exc
    return False


def run(args: argparse.Namespace) -> int:
    from monitor.acquisition.can_source import CanEdgeSource
    from monitor.engine.config import load_engine
    from monitor.node import Node

    cfg = load_engine(args.engine)
    if args.record:
        check_output_file(args.record, "--record", overwrite=bool(args.overwrite), overwrite_flag="--overwrite")
    op = operating_point_from_args(args)
    opts = node_options(args, "merge", cranking_max_rpm=float(args.cranking_max_rpm))
    sink = build_sink(args)
    rec = Recorder(args.record, cfg, op) if args.record else None
    node = Node(cfg, sink=sink, options=opts)
    interrupted = False
    t0 = time.monotonic()
    try:
        source = CanEdgeSource(args.interface, args.channel, args.bitrate, keep_cam=bool(cfg.wheel.cam_sensor),
                               frame_hook=rec.hook if rec else None)
        try:
            source.start()  # raises (clear message) when the bus cannot be opened
        except OSError as exc:  # e.g. [Errno 97] from a kernel without SocketCAN: name the bus
            why = exc.strerror or str(exc)
            if exc.errno == errno.EAFNOSUPPORT:
                why += " (this kernel or container has no SocketCAN)"
            raise OSError(f"--interface {args.interface} --channel {args.channel}: cannot open the CAN bus: "
                          f"{why}") from None
        node.open()
        if op is not None:
            node.process(op)
        try:
            # said once the node is ready: an interrupt from here on ends the session cleanly
            print(f"monitor live: listening on {args.interface}:{args.channel} (Ctrl-C to stop)", file=sys.stderr)
            interrupted = run_session(source, node, duration_s=args.duration, idle_timeout_s=args.idle_timeout)
        except KeyboardInterrupt as exc:
            interrupted = exc
        finally:
            source.close()
    except BaseException:
        if rec is not None:
            rec.close()
        node.close(drain=False)
        raise
    if rec is not None:
        rec.close()  # first: the recording is complete even if closing the node is interrupted
        print(f"monitor live: recorded {rec.frames} frames to {args.record}"
              + (f" (stopped early: {rec.error})" if rec.error else ""), file=sys.stderr)
    summary = node.close(drain=not interrupted, summary_extra={
        "interface": args.interface, "channel": str(args.channel), "interrupted": bool(interrupted),
        "interrupted_by": interrupt_name(interrupted) if interrupted else None,
        "session_wall_s": time.monotonic() - t0, "source": {k: getattr(source.stats, k) for k in vars(source.stats)},
        "recorded_frames": rec.frames if rec else None})
    report(node, summary, as_json=args.json)
    write_summary_json(args.summary_json, summary)
    # the exit-code convention of every command (docs/bad-input.md): interrupted is 130 (Ctrl-C,
    # SIGINT), 143 (SIGTERM), 129 (SIGHUP), even though the session was closed cleanly
    if interrupted:
        return interrupt_exit_code(interrupted)
    if not summary["results"]["ok"]:  # the session ran out (--duration / --idle-timeout) without a result: 1
        print(f"monitor live: no result: no block was identified ({summary['blocks']} blocks from the signal chain, "
              f"{summary.get('edges', 0)} edges received)", file=sys.stderr)
        return 1
    return 0
