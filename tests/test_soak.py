"""Soak: one hour of bench time through the monitor node as fast as possible (``pytest -m soak``).

The session is generated chunk by chunk (60 s of bench time each, continuing counter,
timer, angle and bench time) and fed straight to the node, so the test process never holds
more than one chunk: cranking (compression ratio), 30 min fired at 3001.7 rpm, 30 min fired
at 2001.3 rpm WOT, 20 ns edge jitter, 20-cycle blocks, headless log sink. Checked: every
block the chain completes is accounted for (ok / merged / skipped with a reason, none lost,
none twice), no failures, and the resident memory stays bounded: RSS growth between the
end of the first 10 minutes and the end is below 64 MB (the node keeps only bounded state;
the limit leaves room for allocator noise), and the queue never exceeds its capacity.
Figures (peak RSS, growth, blocks, fits, wall time) are printed (run with ``-s``).

``SOAK_MINUTES`` (environment) shortens the run for a try-out (default 60).
"""
from __future__ import annotations

import json
import os
import resource
import time

import numpy as np
import pytest

from test_node_session import Phase, continuation, make_session

pytestmark = pytest.mark.soak

MINUTES = float(os.environ.get("SOAK_MINUTES", "60"))


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _chunks(cfg, minutes: float, cache: dict):
    """(events, bench minute at the chunk end) for the whole session, 60 s at a time."""
    rng = np.random.default_rng(2024)
    s = make_session(cfg, [Phase("cranking", 42, 251.3)], seed=rng, omega_cache=cache)
    yield s.events, s.duration_s / 60
    cont = continuation(s)
    t_min = s.duration_s / 60
    half = minutes / 2
    while t_min < minutes:
        rpm = 3001.7 if t_min < half else 2001.3
        cycles = int(round(60.0 * rpm / 120.0))
        s = make_session(cfg, [Phase("fired", cycles, rpm)], seed=rng, omega_cache=cache, **cont)
        cont = continuation(s)
        t_min = cont["t_start_s"] / 60
        yield s.events, t_min


@pytest.mark.parametrize("overflow", ["wait", "merge"])
def test_soak_one_hour_bounded_memory_no_lost_blocks(engine, tmp_path, overflow):
    from monitor.node import Node, NodeHooks, NodeOptions
    from monitor.sinks.headless import HeadlessLog, read_rows

    cache: dict = {}
    qmax = {"n": 0}
    reasons = {"refused": 0, "jump": 0, "why": {}}

    def on_result(r):
        for w in r.warnings:
            if "refused" in w:
                reasons["refused"] += 1
                key = w.split("(")[1].split(" ")[0]
                reasons["why"][key] = reasons["why"].get(key, 0) + 1
        reasons["jump"] += any("jumped" in w for w in r.warnings)

    node = Node(sink=HeadlessLog(tmp_path / "log", print_summary=False, parquet=False, fsync=False),
                options=NodeOptions(overflow=overflow, diagnose_every_blocks=0),
                hooks=NodeHooks(on_block=lambda b, it: qmax.__setitem__("n", max(qmax["n"], len(node.queue))),
                                on_result=on_result))
    node.process(engine)
    t0 = time.perf_counter()
    rss = []
    node_s = 0.0
    for events, t_min in _chunks(engine, MINUTES, cache):
        t1 = time.perf_counter()
        for ev in events:
            node.process(ev)
        node_s += time.perf_counter() - t1
        rss.append((t_min, _rss_mb()))
    t1 = time.perf_counter()
    summary = node.close()
    node_s += time.perf_counter() - t1
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    after_10 = next(r for t, r in rss if t >= min(10.0, MINUTES / 2))
    growth = rss[-1][1] - after_10
    figures = {"overflow": overflow, "bench_minutes": rss[-1][0], "wall_s": wall, "node_s": node_s,
               "realtime_factor_node": rss[-1][0] * 60 / node_s, "reuse_refused": reasons["refused"], "refused_why": reasons["why"],
               "speed_jump_reseeds": reasons["jump"], "blocks": summary["blocks"], "results": summary["results"],
               "merge_operations": summary["merge_operations"], "cycles_dropped_at_changes": summary["cycles_dropped_at_changes"],
               "skipped_overflow": summary["skipped_overflow"], "full_fits": summary["full_fits"],
               "reuse_steps": summary["reuse_steps"], "cranking_fits": summary["cranking_fits"],
               "compression_ratio": summary["compression_ratio"], "queue_peak": summary["queue_peak"],
               "latency": summary["latency"], "peak_rss_mb": peak_mb, "rss_after_10_min_mb": after_10,
               "rss_end_mb": rss[-1][1], "rss_growth_mb": growth,
               "rss_trace_mb": [(round(t, 1), round(r, 1)) for t, r in rss[:: max(1, len(rss) // 12)]]}
    print("\nSOAK " + json.dumps(figures, default=float))
    # accounting: every chain block exactly once, no failures
    assert summary["blocks_accounted"] == summary["blocks"] and summary["duplicate_results"] == 0
    assert sorted(node.results_by_index) == list(range(summary["blocks"]))
    assert summary["results"]["failed"] == 0 and summary["worker_deaths"] == 0
    assert summary["results"]["skipped"] == (summary["skipped_overflow"]
                                            + summary["skipped_unsteady"] + summary["skipped_shutdown"])
    assert summary["skipped_shutdown"] == 0
    expect = MINUTES * 60 * (3001.7 + 2001.3) / 2 / 120 / 20  # blocks in the fired part
    assert summary["blocks"] > 0.95 * expect
    if overflow == "wait":
        assert summary["results"]["merged"] == 0 and summary["skipped_overflow"] == 0
        assert summary["results"]["ok"] >= summary["blocks"] - 3
    rows = read_rows(tmp_path / "log")
    assert {r["block_index"] for r in rows} == set(range(summary["blocks"]))
    # bounded memory
    assert qmax["n"] <= node.options.queue_blocks and summary["queue_peak"] <= node.options.queue_blocks
    assert growth < 64, figures
    assert abs(summary["compression_ratio"] - 9.2) < 0.01
