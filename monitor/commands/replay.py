"""``monitor replay FILE.mcap``: a recording through the monitor node (signal chain,
identification worker, sinks), with a progress bar and a final per-cylinder table.

Without ``--realtime`` the file is read as fast as the node takes it and the player waits
for the worker (``--overflow wait``): every block is identified on its own (``--speed`` only
applies with ``--realtime``; nothing throttles an unpaced replay to the wall clock).
``--reference-identification`` identifies as before the issue-15 replay speed-ups
(``IdentifyOptions.reference()``), for comparisons. With
``--realtime`` the recording is paced at bench time and the node behaves as on a live bus
(``--overflow merge``: acquisition never waits, late blocks are merged or skipped).

``--diagnose-every N`` (default 6; 0 = off) runs the diagnosis each time the fired operating
point has N new steady blocks, on its latest ``--diagnose-max-blocks`` blocks, in a
low-priority thread; the end-of-run text has a ``diagnosis`` line (count, last verdict) and
the headless log a ``diagnoses.jsonl``. The replay ends when a running diagnosis is done.

The output options are shared with ``monitor live`` (:func:`add_output_arguments`).

Exit status: 0 at least one block identified, 1 none (a valid recording without a result),
2 bad input, 130 / 143 / 129 interrupted by SIGINT / SIGTERM / SIGHUP (the log is finished
in each case: summary and Parquet tables).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

from . import FlagError, check_output_file, interrupt_exit_code, interrupt_name, number


# ------------------------------------------------------------------------------- shared parts

def add_output_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--viewer", action="store_true", help="start a rerun viewer (bound to 127.0.0.1) and stream to it")
    g.add_argument("--save", metavar="FILE.rrd", help="write a rerun recording (.rrd), no viewer")
    g.add_argument("--connect", metavar="URL", help="stream to a running rerun viewer/collector "
                   "(e.g. rerun+http://127.0.0.1:9876/proxy)")
    p.add_argument("--headless", action="store_true", help="no viewer; write the headless log (needs --log)")
    p.add_argument("--log", metavar="DIR", help="headless log directory: blocks.jsonl, events.jsonl, Parquet "
                   "tables and summary at the end (may be combined with --viewer/--save/--connect)")
    p.add_argument("--overwrite-log", action="store_true", help="replace an existing log in --log DIR")
    p.add_argument("--speed-trace", action="store_true", help="also log the raw per-tooth speed (batched)")
    p.add_argument("--summary-json", metavar="FILE", help="write the run summary (counters, latencies) as JSON")
    p.add_argument("--json", action="store_true", help="print the run summary and the per-cylinder table as one "
                   "JSON object on stdout instead of the text")


def add_node_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cycles-per-block", type=int, default=20, metavar="N", help="cycles averaged per block (20)")
    p.add_argument("--queue-blocks", type=int, default=4, metavar="N", help="queue capacity to the worker (4)")
    p.add_argument("--strategy", choices=("reuse", "full"), default="reuse",
                   help="reuse: Gauss-Newton steps with the reference Jacobian, full fit when needed (default); "
                        "full: a warm-started Levenberg-Marquardt fit on every block")
    p.add_argument("--refine-steps", type=int, default=1, metavar="N",
                   help="reuse: Gauss-Newton steps with the exact residual after the reuse step (default 1; "
                        "0 is about 4x faster and within about a third of the block noise of a full fit)")
    p.add_argument("--reference-identification", action="store_true",
                   help="identify as before the replay speed-ups of issue 15 (IdentifyOptions.reference(): no warm "
                        "Jacobian, no bounded reuse step, cranking fit to ftol/xtol, scipy measurement operator); "
                        "for comparisons, several times slower")
    p.add_argument("--diagnose-every", type=int, default=6, metavar="N",
                   help="run the diagnosis each time the fired operating point has N new steady blocks, on its "
                        "latest --diagnose-max-blocks blocks, in a low-priority thread (default 6; 0 = off)")
    p.add_argument("--diagnose-max-blocks", type=int, default=12, metavar="N",
                   help="most fired blocks one periodic diagnosis uses (default 12, at least 2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_sink(args: argparse.Namespace):
    """The sinks asked for on the command line (None when there is no output option)."""
    from monitor.sinks.base import MultiSink

    if args.headless and not args.log:
        raise FlagError("--headless needs --log DIR (where the headless log goes)")
    if args.headless and (args.viewer or args.save or args.connect):
        raise FlagError("--headless excludes --viewer, --save and --connect")
    if args.save:
        check_output_file(args.save, "--save")  # before the work: a bad path fails now, not at the end
    if getattr(args, "summary_json", None):
        check_output_file(args.summary_json, "--summary-json")
    sinks = []
    if args.log:
        from monitor.sinks.headless import HeadlessLog

        sinks.append(HeadlessLog(args.log, if_exists="overwrite" if args.overwrite_log else "error",
                                 speed_trace=args.speed_trace, print_summary=False,
                                 exists_hint="give --overwrite-log to replace it, or another --log directory"))
    if args.viewer or args.save or args.connect:
        from monitor.sinks.rerun_sink import RerunSink

        if args.viewer:
            sinks.append(RerunSink("spawn"))
        elif args.save:
            sinks.append(RerunSink("save", path=args.save))
        else:
            sinks.append(RerunSink("connect", url=args.connect))
    if not sinks:
        return None
    return sinks[0] if len(sinks) == 1 else MultiSink(sinks)


def node_options(args: argparse.Namespace, overflow: str, **kw):
    from monitor.node import NodeOptions
    from monitor.worker import IdentifyOptions

    if args.cycles_per_block < 1:
        raise FlagError(f"--cycles-per-block must be >= 1, got {args.cycles_per_block}")
    if args.queue_blocks < 1:
        raise FlagError(f"--queue-blocks must be >= 1, got {args.queue_blocks}")
    if args.diagnose_every < 0:
        raise FlagError(f"--diagnose-every must be >= 0 (0 = off), got {args.diagnose_every}")
    if args.diagnose_max_blocks < 2:
        raise FlagError(f"--diagnose-max-blocks must be >= 2, got {args.diagnose_max_blocks}")
    return NodeOptions(cycles_per_block=args.cycles_per_block, queue_blocks=args.queue_blocks, overflow=overflow,
                       speed_trace=bool(args.speed_trace), diagnose_every_blocks=args.diagnose_every,
                       diagnose_max_blocks=args.diagnose_max_blocks,
                       identify=(IdentifyOptions.reference if getattr(args, "reference_identification", False)
                                 else IdentifyOptions)(strategy=args.strategy, refine_steps=args.refine_steps), **kw)


def _fmt(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


def report(node, summary: dict, out=None, as_json: bool = False) -> None:
    """The end-of-run text: counters, timing and the per-cylinder table (``as_json``: the
    summary with the table as one JSON object)."""
    from monitor.node import format_table

    out = out or sys.stdout
    if as_json:
        from monitor.sinks.headless import to_jsonable

        json.dump(to_jsonable(dict(summary, table=node.table())), out, allow_nan=False)
        out.write("\n")
        return
    r = summary["results"]
    lat = summary["latency"]
    print(f"engine      {summary['engine']}", file=out)
    print(f"blocks      {summary['blocks']} from the signal chain: {r['ok']} ok, {r['failed']} failed, "
          f"{r['merged']} merged, {r['skipped']} skipped (overflow {summary['skipped_overflow']}, unsteady "
          f"{summary['skipped_unsteady']}, shutdown {summary['skipped_shutdown']}); "
          f"{summary['cycles_dropped_at_changes']} cycles dropped at operating-point changes", file=out)
    print(f"fits        {_fmt(summary['full_fits'])} full, {_fmt(summary['reuse_steps'])} Jacobian-reuse steps, "
          f"{_fmt(summary['cranking_fits'])} compression-ratio fits; worker failures {summary['worker_failures']} "
          f"(restarts {summary['worker_restarts']}, deaths {summary['worker_deaths']})", file=out)
    if summary["compression_ratio"] is not None:
        print(f"compression ratio {summary['compression_ratio']:.4f} (from cranking)", file=out)
    if lat.get("count"):
        print(f"latency     median {lat['median_s']:.3f} s, p95 {lat['p95_s']:.3f} s, max {lat['max_s']:.3f} s "
              "(end of block -> result)", file=out)
    rt = summary.get("realtime_factor")
    print(f"time        {summary['bench_span_s']:.1f} s of bench time in {summary['wall_s']:.1f} s"
          + (f" ({rt:.1f}x real time)" if rt else ""), file=out)
    dg = summary.get("diagnosis")
    if dg and dg.get("every_blocks"):
        print(f"diagnosis   {diagnosis_line(dg)}", file=out)
    pr = summary["problems"]
    if pr["warning"] or pr["error"]:
        print(f"problems    {pr['error']} errors, {pr['warning']} warnings (see the event log)", file=out)
    print("", file=out)
    print(format_table(node.table()), end="", file=out)


def diagnosis_line(dg: dict) -> str:
    """One line on the periodic diagnoses of a run summary (``summary["diagnosis"]``)."""
    text = (f"every {dg['every_blocks']} fired blocks: {dg['ok'] + dg['failed']} run ({dg['ok']} ok, "
            f"{dg['failed']} failed), {dg['skipped_busy']} skipped (previous one still running)")
    if dg.get("abandoned"):
        text += f", {dg['abandoned']} abandoned at the end"
    last = dg.get("last")
    if last is None:
        return text + "; none finished"
    wt = dg.get("wall_time") or {}
    when = f"{last['t_ns'] / 1e9:.1f} s" if last.get("t_ns") is not None else "-"
    what = f"verdict {last['verdict']}" if last["status"] == "ok" else f"failed ({last['error']})"
    text += (f"; last: {what} at {when} bench time on {last['blocks_used']} blocks, "
             f"{last['wall_time_s']:.1f} s wall")
    if wt.get("count", 0) > 1:
        text += f" (median {wt['median_s']:.1f} s)"
    return text


def write_summary_json(path: str | None, summary: dict) -> None:
    if not path:
        return
    from monitor.sinks.headless import to_jsonable

    with open(path, "w", encoding="utf-8") as f:
        json.dump(to_jsonable(summary), f, indent=2, allow_nan=False)
        f.write("\n")


class ProgressBar:
    """tqdm bar over the fraction of the recording (bench time, else file bytes)."""

    def __init__(self, disable: bool):
        self.bar = None
        if not disable:
            from tqdm import tqdm

            self.bar = tqdm(total=1000, unit="", file=sys.stderr, dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {elapsed}<{remaining} {postfix}")

    def update(self, fraction: float, node) -> None:
        if self.bar is None:
            return
        n = int(round(1000 * max(0.0, min(1.0, fraction))))
        if n > self.bar.n:
            self.bar.update(n - self.bar.n)
        c = node.counts
        self.bar.set_postfix_str(f"blocks {c['blocks']}, ok {c['results_ok']}, merged {c['results_merged']}, "
                                 f"skipped {c['results_skipped']}, failed {c['results_failed']}", refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ------------------------------------------------------------------------------- the command

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help="MCAP recording (profile crank-monitor/1)")
    p.add_argument("--realtime", action="store_true", help="pace the replay at bench time")
    p.add_argument("--speed", type=number(0.0, 1e6, low_open=True), default=1.0, metavar="X",
                   help="with --realtime: X times real time")
    p.add_argument("--overflow", choices=("wait", "merge"), default=None,
                   help="when the worker falls behind: wait (default without --realtime) or merge/skip blocks "
                        "(default with --realtime, as live)")
    add_node_arguments(p)
    add_output_arguments(p)


def run(args: argparse.Namespace) -> int:
    from monitor.node import Node
    from replay.reader import refuse_folder
    from replay.player import Player

    refuse_folder(args.recording)  # before any output is made
    if not os.path.isfile(args.recording):
        raise FileNotFoundError(f"no such recording: {args.recording}")
    overflow = args.overflow or ("merge" if args.realtime else "wait")
    opts = node_options(args, overflow)
    player = Player(args.recording, realtime=args.realtime, speed=args.speed)
    sink = build_sink(args)
    node = Node(sink=sink, options=opts)
    bar = ProgressBar(args.no_progress)

    def progress(n) -> None:
        p = player.progress
        ft = p.fraction_time
        bar.update(ft if ft is not None else p.fraction_file, n)

    # Ctrl-C, SIGTERM and SIGHUP (monitor.cli turns those into a KeyboardInterrupt) end the
    # replay the same way: queued blocks skipped, the log finished (summary, Parquet)
    interrupted: KeyboardInterrupt | None = None
    try:
        node.open()
        for i, ev in enumerate(player):
            node.process(ev)
            if i % 32 == 0:
                progress(node)
        progress(node)
    except KeyboardInterrupt as exc:
        interrupted = exc
        player.stop()
    except BaseException:
        bar.close()
        node.close(drain=False)
        raise
    bar.close()
    extra = {"recording": str(args.recording), "interrupted": interrupted is not None}
    if interrupted is not None:
        extra["interrupted_by"] = interrupt_name(interrupted)
    summary = node.close(drain=interrupted is None, summary_extra=extra)
    if interrupted is not None:
        print(f"replay interrupted ({interrupt_name(interrupted)}): queued blocks were skipped", file=sys.stderr)
    report(node, summary, as_json=args.json)
    write_summary_json(args.summary_json, summary)
    if interrupted is not None:
        return interrupt_exit_code(interrupted)
    if not summary["results"]["ok"]:  # a valid recording that gave no result: exit 1 (docs/bad-input.md)
        print(f"monitor replay: no result: no block was identified ({summary['blocks']} blocks from the signal "
              "chain)", file=sys.stderr)
        return 1
    return 0
