"""``monitor batch PATH_OR_GLOB...``: identification and diagnosis of many recordings on Dask.

Results go to ``--out``: ``results.parquet`` (one row per recording, fired segment and
cylinder), ``records/*.json`` (one per recording), ``plots/*.png`` and ``batch.json`` (it
lists the inputs that named no recording, with the reason, under ``inputs_not_found``). A re-run
skips recordings whose results are present and current (mtime and content key). Exit status:
0 all recordings analysed, 1 some failed (their error rows are in the table) or some paths
named no recording (reported on stderr, the others still run), 2 bad input (no recording at
all) or the batch could not run, 130 / 143 / 129 interrupted (SIGINT / SIGTERM / SIGHUP).
"""
from __future__ import annotations

import argparse
import json
import sys

from . import number


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recordings", nargs="+", metavar="PATH_OR_GLOB",
                   help="recordings, directories (every *.mcap below) or quoted glob patterns ('archive/**/*.mcap')")
    p.add_argument("--scheduler", default=None, metavar="local|sequential|tcp://HOST:PORT",
                   help="'local' (a cluster on 127.0.0.1, default unless DASK_SCHEDULER_ADDRESS is set), "
                        "'sequential' (this process, no Dask) or the address of a running Dask scheduler")
    p.add_argument("--workers", type=number(1, 4096, integer=True), default=None, metavar="N",
                   help="local: number of worker processes (default: CPU count); remote: wait for N workers")
    p.add_argument("--out", default="batch-results", metavar="DIR", help="output folder (default: batch-results)")
    p.add_argument("--timeout", type=number(0.0, 86400.0, low_open=True, unit="s"), default=30.0, metavar="S",
                   help="seconds to connect to a remote scheduler and to wait for --workers (default 30)")
    p.add_argument("--no-diagnose", action="store_true", help="identification only, no diagnosis")
    p.add_argument("--cycles-per-block", type=number(1, 1000, integer=True), default=20, metavar="N",
                   help="cycles averaged per block in the identification (default 20; a shorter phase is one block "
                        "down to 2 cycles)")
    p.add_argument("--force", action="store_true", help="re-analyse every recording, even up-to-date ones")
    p.add_argument("--retry-failed", action="store_true", help="re-analyse recordings that failed last time")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="no summary plots")
    p.add_argument("--json", action="store_true", help="print the batch report as one JSON object")


def expand_each(items: list[str]) -> tuple[list, dict[str, str]]:
    """The recordings each item names, and the items that name none (item -> why): one
    missing path is reported, the rest of the batch still runs."""
    from monitor.batch import BatchInputError, expand_inputs

    paths, missing = [], {}
    for item in items:
        try:
            paths.extend(expand_inputs([item]))
        except BatchInputError as exc:
            missing[item] = str(exc)
    return paths, missing


def run(args: argparse.Namespace) -> int:
    from monitor.batch import BatchError, BatchOptions, run_batch

    recordings, missing = expand_each(list(args.recordings))
    for why in missing.values():
        print(f"monitor batch: skipped: {why}", file=sys.stderr)
    if not recordings:
        print("monitor batch: error: no recording to analyse (every path was skipped)", file=sys.stderr)
        return 2
    try:
        report = run_batch(recordings, args.out, scheduler=args.scheduler, workers=args.workers,
                           options=BatchOptions(diagnose=not args.no_diagnose, cycles_per_block=args.cycles_per_block), force=args.force,
                           retry_failed=args.retry_failed, progress=not args.no_progress and not args.json,
                           plots=not args.no_plots, timeout_s=args.timeout, inputs_not_found=missing)
    except BatchError as exc:
        print(f"monitor batch: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(report.to_json(), sys.stdout, allow_nan=False)  # with inputs_not_found, as batch.json
        sys.stdout.write("\n")
    else:
        print(f"{report.recordings} recordings: {report.run} analysed, {report.skipped} up to date, "
              f"{report.failed} failed  ({report.scheduler}, {report.workers} worker(s), {report.wall_s:.1f} s)")
        for path, msg in report.failures.items():
            print(f"  failed: {path}: {msg}")
        for why in missing.values():
            print(f"  skipped: {why}")
        print(f"table   {report.table}")
        for p in report.plots:
            print(f"plot    {p}")
    return 1 if report.failed or missing else 0
