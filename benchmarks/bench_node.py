"""The monitor node: replay speed with full identification, block latency, thread overlap.

Workload: a synthetic 3000 rpm (3001.7 rpm: a cycle that is not a whole number of timer
ticks) WOT session of the reference engine, 20-cycle blocks, 20 ns edge jitter, written as
a recording (``tests/test_node_session.py``), replayed through :class:`monitor.node.Node`
with the headless log sink.

* ``replay``: as fast as possible with ``overflow="wait"`` (every block identified on its
  own), per identification strategy, pinned to one core (``sched_setaffinity``) and on
  all cores: bench time / wall time = multiple of real time. The first fired block is a
  full LM fit (seconds); the steady rate excludes it (``steady_realtime_factor``: blocks
  after the first, their bench time over their wall time, from the result timestamps).
* ``baseline``: the same recording through the player and the signal chain only (no
  identification) in the same run; ``ratio`` = node speed / chain-only speed.
* ``latency``: paced replay at real time (``--realtime``, ``overflow="merge"``, as live):
  end of a block (the chain emitted it) to its result, median/p95/max over the blocks after
  the first full fit, and the first one separately.
* ``overlap``: acquisition (player + chain) alone and while another thread runs full fits
  back to back, and a full fit alone and while acquisition loops: the slowdowns show how
  much the two threads serialise on the GIL (1 = none; on two cores the numba kernels run
  with ``nogil=True``, the Python parts of the fit and of the chain driver do not).
Figures are medians of ``repeats`` runs after a warm-up run (numba compile excluded).
"""
from __future__ import annotations

import os
import pathlib
import statistics
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))


def _session(cfg, path, blocks: int, seed: int = 1):
    from test_node_session import Phase, make_session, write_session

    s = make_session(cfg, [Phase("fired", 20 * blocks + 2, 3001.7)], seed=seed, jitter_s=20e-9)
    return write_session(path, s)


def _replay(path, options, sink_dir=None, realtime=False):
    from monitor.node import Node, NodeHooks
    from monitor.sinks.headless import HeadlessLog
    from replay.player import Player

    results = []
    sink = HeadlessLog(sink_dir, print_summary=False, if_exists="overwrite", parquet=False) if sink_dir else None
    node = Node(sink=sink, options=options, hooks=NodeHooks(on_result=lambda r: results.append((time.perf_counter(), r))))
    t0 = time.perf_counter()
    summary = node.run(Player(path, realtime=realtime))
    wall = time.perf_counter() - t0
    return summary, wall, results


def _steady(results, wall_t0_results) -> float | None:
    """Bench time over wall time of the blocks after the first fired one (result timestamps)."""
    ok = [(t, r) for t, r in results if r.status == "ok" and r.mode == "fired"]
    if len(ok) < 3:
        return None
    (t1, r1), (t2, r2) = ok[0], ok[-1]
    bench = (r2.t_end_ns - r1.t_end_ns) / 1e9
    return bench / (t2 - t1) if t2 > t1 else None


def _chain_only(path) -> float:
    from monitor.signal.chain import SignalChain, SignalOptions
    from monitor.signal.types import EdgeBatch, OperatingPoint
    from monitor.engine.config import EngineConfig
    from replay.player import Player

    t0 = time.perf_counter()
    chain = None
    for ev in Player(path):
        if isinstance(ev, EngineConfig):
            chain = SignalChain(ev, SignalOptions(pitch_learning="off"))
        elif isinstance(ev, OperatingPoint):
            chain.set_operating_point(ev)
        elif isinstance(ev, EdgeBatch):
            chain.feed(ev)
    chain.finish()
    return time.perf_counter() - t0


def _with_affinity(cpus, fn):
    if not hasattr(os, "sched_setaffinity"):
        return fn(), False
    old = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, cpus)
        return fn(), True
    finally:
        os.sched_setaffinity(0, old)


def run(quick: bool = False) -> dict:
    from monitor.engine.config import load_engine
    from monitor.node import NodeOptions
    from monitor.worker import IdentifyOptions

    cfg = load_engine()
    repeats = 1 if quick else 3
    n_blocks = 6 if quick else 20
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench-node-"))
    out: dict = {"workload": {"speed_rpm": 3001.7, "cycles_per_block": 20, "blocks": n_blocks, "jitter_ns": 20.0},
                 "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
                 "load_average_before": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
    rec = tmp / "s.mcap"
    _session(cfg, rec, n_blocks)
    warm = tmp / "warm.mcap"
    _session(cfg, warm, 3, seed=2)
    _replay(warm, NodeOptions(overflow="wait", diagnose_every_blocks=0))  # numba compile, caches
    bench_s = None

    strategies = {"reuse_refine1 (default)": IdentifyOptions(refine_steps=1),
                  "reuse_refine0": IdentifyOptions(refine_steps=0)}
    if not quick:
        strategies["full"] = IdentifyOptions(strategy="full")
    one_cpu = {min(os.sched_getaffinity(0))} if hasattr(os, "sched_getaffinity") else None
    replay = {}
    for name, io in strategies.items():
        for cpus_name, cpus in (("one_core", one_cpu), ("all_cores", None)):
            if name == "full" and cpus_name == "all_cores":
                continue
            walls, steadies, summ = [], [], None
            for _ in range(1 if name == "full" else repeats):
                def go(io=io):
                    return _replay(rec, NodeOptions(overflow="wait", identify=io, diagnose_every_blocks=0), sink_dir=tmp / "log")
                (summ, wall, results), pinned = _with_affinity(cpus, go) if cpus else (go(), False)
                walls.append(wall)
                st = _steady(results, None)
                if st:
                    steadies.append(st)
            bench_s = summ["bench_span_s"]
            replay[f"{name}/{cpus_name}"] = {
                "wall_s": statistics.median(walls), "bench_s": bench_s,
                "realtime_factor": bench_s / statistics.median(walls),
                "steady_realtime_factor": statistics.median(steadies) if steadies else None,
                "full_fits": summ["full_fits"], "reuse_steps": summ["reuse_steps"],
                "fit_time_median_s": summ["fit_time"].get("median_s"), "results": summ["results"]}
    out["replay"] = replay

    base = [_with_affinity(one_cpu, lambda: _chain_only(rec))[0] if one_cpu else _chain_only(rec)
            for _ in range(repeats)]
    out["baseline"] = {"what": "player + signal chain, no identification, one core",
                       "wall_s": statistics.median(base), "realtime_factor": bench_s / statistics.median(base)}
    r1 = replay["reuse_refine1 (default)/one_core"]
    out["ratio"] = {"node_reuse_refine1_vs_chain_only": r1["realtime_factor"] / out["baseline"]["realtime_factor"]}

    # latency at real-time pacing (live-like), default options
    lat_blocks = 5 if quick else 12
    lrec = tmp / "lat.mcap"
    _session(cfg, lrec, lat_blocks, seed=3)
    summ, wall, results = _replay(lrec, NodeOptions(overflow="merge", diagnose_every_blocks=0), realtime=True)
    ok = sorted(((t, r) for t, r in results if r.status == "ok"), key=lambda x: x[1].block_index)
    t_first = ok[0][0] if ok else 0.0
    # blocks that ended after the first (full-fit) result: no backlog from the first fit left
    after = [r.latency_s for t, r in ok[1:] if t - r.latency_s > t_first]
    out["latency"] = {"first_block_s": ok[0][1].latency_s if ok else None,
                      "all_s": [round(r.latency_s, 4) for _, r in ok],
                      "after_backlog_median_s": statistics.median(after) if after else None,
                      "after_backlog_max_s": max(after) if after else None, "after_backlog_blocks": len(after),
                      "block_duration_s": 20 * 120 / 3001.7, "merged": summ["results"]["merged"],
                      "skipped": summ["results"]["skipped"], "blocks": summ["blocks"]}

    # overlap: does a busy worker thread slow acquisition (player + chain) down?
    out["overlap"] = _overlap(rec, cfg, repeats)
    out["load_average_after"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    return out


def _overlap(rec, cfg, repeats: int) -> dict:
    """Acquisition (player + chain over the recording) alone and while a second thread runs
    full identification fits back to back; and the fits alone vs while acquisition loops.
    With kernels that release the GIL both stay near their solo times on two cores."""
    import threading

    from monitor.node import Node
    from monitor.worker import IdentifyOptions, Identifier, SessionMemory
    from replay.player import Player

    items = []
    Node(options=__import__("monitor.node", fromlist=["NodeOptions"]).NodeOptions(overflow="wait", diagnose_every_blocks=0),
         identifier_factory=lambda *a: _Collect(items)).run(Player(rec))
    fired = [it for it in items if it.mode == "fired"][:2]

    def fit_once():
        Identifier(IdentifyOptions(strategy="full"), SessionMemory()).identify(fired[0])

    def acq_once():
        return _chain_only(rec)

    acq_solo = statistics.median([acq_once() for _ in range(max(3, repeats))])
    t0 = time.perf_counter()
    fit_once()
    fit_solo = time.perf_counter() - t0
    stop = threading.Event()

    def fit_loop():
        while not stop.is_set():
            fit_once()

    th = threading.Thread(target=fit_loop, daemon=True)
    th.start()
    time.sleep(0.5)
    acq_busy = statistics.median([acq_once() for _ in range(max(3, repeats))])
    stop.set()
    th.join()
    # fit while acquisition loops
    stop2 = threading.Event()

    def acq_loop():
        while not stop2.is_set():
            acq_once()

    th2 = threading.Thread(target=acq_loop, daemon=True)
    th2.start()
    t0 = time.perf_counter()
    fit_once()
    fit_busy = time.perf_counter() - t0
    stop2.set()
    th2.join()
    return {"acquisition_solo_s": acq_solo, "acquisition_with_busy_worker_s": acq_busy,
            "acquisition_slowdown": acq_busy / acq_solo, "fit_solo_s": fit_solo,
            "fit_with_busy_acquisition_s": fit_busy, "fit_slowdown": fit_busy / fit_solo,
            "note": "2 = fully serialised (one core's worth), 1 = perfect overlap"}


class _Collect:
    """Identifier stand-in that only records the items (acquisition-only timing)."""

    def __init__(self, items):
        self.items = items
        self.full_fits = self.reuse_steps = self.cranking_fits = 0

    def identify(self, item):
        from monitor.worker import base_result

        self.items.append(item)
        return base_result(item)


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(quick="--quick" in sys.argv), indent=2, default=float))
