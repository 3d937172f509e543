"""Whole-recording replay with full identification: the real-time factor (issue 15).

What ``monitor replay REC --headless --log DIR --diagnose-every 0`` does, in-process: the
recording through :class:`monitor.node.Node` (player unpaced, ``overflow="wait"``: every
block identified on its own, nothing merged or skipped for lack of time) with the headless
log sink, on ``recordings/m202_3000rpm_wot.mcap`` and the 8 foreign-bench recordings
(``../shared/data/foreign-bench``; listed as skipped when absent).

Per recording, in the same run: ``reference`` = ``IdentifyOptions.reference()`` (the
identification path before the issue-15 speed-ups) and ``default`` = ``IdentifyOptions()``;
``realtime_factor`` = bench time / wall time of the replay; ``ratio`` = default / reference
real-time factor. ``agreement``: the largest difference of a fired block's parameter
between the two runs in units of the reference block's standard error, and of the
compression ratio, and the relative change of each block's residual rms (the result
check; ``tests/test_node_speed.py`` is the test). ``reference_reproducibility`` (foreign
recordings, not with --quick): the reference path itself on the same blocks with every
warm start moved by a relative 1e-3 (about 0.005-0.01 standard errors), its largest
difference from the unperturbed reference in the same units: how far these fits' answers
are defined (their own tolerance). One warm-up replay first (numba compile excluded). Wall times on a shared 2-core machine are
noisy: the load average is recorded; the ratio is the robust figure.
"""
from __future__ import annotations

import os
import pathlib
import statistics
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
FOREIGN = ROOT.parent / "shared" / "data" / "foreign-bench"
OWN = ROOT / "recordings" / "m202_3000rpm_wot.mcap"
PARAMS = ("form_factor", "duration_deg", "cf_heat")


START_PERTURBATION_REL = 1e-3


def _replay(path, identify, log_dir, items=None):
    from monitor.node import Node, NodeHooks, NodeOptions
    from monitor.sinks.headless import HeadlessLog
    from replay.player import Player

    results = []
    sink = HeadlessLog(str(log_dir), print_summary=False, if_exists="overwrite")
    node = Node(sink=sink, options=NodeOptions(overflow="wait", diagnose_every_blocks=0, identify=identify),
                hooks=NodeHooks(on_result=results.append,
                                before_identify=items.append if items is not None else None))
    t0 = time.perf_counter()
    summary = node.run(Player(str(path)))
    wall = time.perf_counter() - t0
    return summary, wall, {r.block_index: r for r in results}


def _perturbed_reference(items) -> dict:
    """The reference path on the same blocks, every warm start moved by START_PERTURBATION_REL."""
    from monitor.worker import Identifier, IdentifyOptions, SessionMemory

    class Perturbed(Identifier):
        def _remember(self, *a, **k):
            super()._remember(*a, **k)
            self.memory.last_start = [{p: v * (1 + START_PERTURBATION_REL) for p, v in d.items()}
                                      for d in self.memory.last_start]

    ident = Perturbed(IdentifyOptions.reference(), SessionMemory())
    return {it.block_index: ident.identify(it) for it in items}


def _agreement(ref: dict, new: dict) -> dict:
    worst, worst_at, cr = 0.0, None, 0.0
    rms_rel = []
    for i, r in ref.items():
        n = new.get(i)
        if n is None or r.status != "ok" or n.status != "ok":
            continue
        if r.mode == "cranking":
            cr = max(cr, abs(n.compression_ratio - r.compression_ratio))
        elif r.mode == "fired" and r.residual_rms_rad_s and r.residual_rms_rad_s == r.residual_rms_rad_s:
            rms_rel.append(n.residual_rms_rad_s / r.residual_rms_rad_s - 1.0)
        for c, cn in zip(r.cylinders, n.cylinders):
            for p in PARAMS:
                se = getattr(c, f"{p}_stderr")
                if se and se > 0:
                    z = abs(getattr(cn, p) - getattr(c, p)) / se
                    if z > worst:
                        worst, worst_at = z, f"block {i} cylinder {c.cylinder} {p}"
    same_status = sorted((i, r.status) for i, r in ref.items()) == sorted((i, r.status) for i, r in new.items())
    return {"max_param_diff_stderr": worst, "at": worst_at, "max_compression_ratio_diff": cr,
            "residual_rms_rel_change": [min(rms_rel), max(rms_rel)] if rms_rel else None,
            "same_block_statuses": same_status}


def _one(path, tmp, reproducibility: bool = False) -> dict:
    from monitor.worker import IdentifyOptions

    out = {}
    runs = {}
    items: list = []
    for name, io in (("reference", IdentifyOptions.reference()), ("default", IdentifyOptions())):
        summary, wall, res = _replay(path, io, tmp / f"log-{name}", items if name == "reference" else None)
        span = summary["bench_span_s"]
        runs[name] = res
        out[name] = {"wall_s": wall, "bench_s": span, "realtime_factor": span / wall,
                     "full_fits": summary["full_fits"], "reuse_steps": summary["reuse_steps"],
                     "cranking_fits": summary["cranking_fits"], "worker_busy_s": summary["worker_busy_s"],
                     "results": summary["results"]}
    out["ratio"] = out["default"]["realtime_factor"] / out["reference"]["realtime_factor"]
    out["agreement"] = _agreement(runs["reference"], runs["default"])
    if reproducibility:
        rep = _agreement(runs["reference"], _perturbed_reference(items))
        out["reference_reproducibility"] = dict(rep, start_perturbation_rel=START_PERTURBATION_REL)
    return out


def run(quick: bool = False) -> dict:
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench-node-replay-"))
    recs = [OWN]
    skipped = None
    if FOREIGN.is_dir() and sorted(FOREIGN.glob("*.mcap")):
        foreign = sorted(FOREIGN.glob("*.mcap"))
        recs += foreign[:2] if quick else foreign
    else:
        skipped = f"foreign-bench recordings not found at {FOREIGN}"
    out: dict = {"what": "monitor replay --headless --diagnose-every 0 (unpaced, overflow wait), "
                         "IdentifyOptions.reference() vs IdentifyOptions()",
                 "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
                 "load_average_before": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
                 "foreign_skipped": skipped, "target_realtime_factor": 10.0, "recordings": {}}
    from monitor.worker import IdentifyOptions

    _replay(ROOT / "recordings" / "m202_2000rpm_part.mcap", IdentifyOptions(), tmp / "warm")  # numba, caches
    for p in recs:
        t0 = time.perf_counter()
        out["recordings"][p.stem] = r = _one(p, tmp, reproducibility=not quick and p != OWN)
        print(f"{p.stem}: reference {r['reference']['realtime_factor']:.2f}x, default "
              f"{r['default']['realtime_factor']:.2f}x (ratio {r['ratio']:.2f}; max diff "
              f"{r['agreement']['max_param_diff_stderr']:.3f} stderr; the reference perturbed: "
              f"{r.get('reference_reproducibility', {}).get('max_param_diff_stderr', float('nan')):.3f}) "
              f"[{time.perf_counter() - t0:.0f} s]",
              file=sys.stderr, flush=True)
    f = [v for k, v in out["recordings"].items() if k.startswith("foreign")]
    if f:
        out["foreign_summary"] = {
            "reference_realtime_factor": [min(v["reference"]["realtime_factor"] for v in f),
                                          max(v["reference"]["realtime_factor"] for v in f)],
            "default_realtime_factor": [min(v["default"]["realtime_factor"] for v in f),
                                        max(v["default"]["realtime_factor"] for v in f)],
            "ratio_median": statistics.median(v["ratio"] for v in f),
            "max_param_diff_stderr": max(v["agreement"]["max_param_diff_stderr"] for v in f),
            "reference_reproducibility_max_stderr": max((v["reference_reproducibility"]["max_param_diff_stderr"]
                                                         for v in f if "reference_reproducibility" in v), default=None),
            "at_target": sum(v["default"]["realtime_factor"] >= 10.0 for v in f), "of": len(f)}
    out["load_average_after"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    return out


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(quick="--quick" in sys.argv), indent=2, default=float))
