"""Virtual bench throughput: seconds of compute per second of engine time at 3000 rpm WOT.

Workloads (each 1 s of engine time = 25 cycles, fired 3000 rpm, ignition 25 deg BTDC, all
events generated and consumed, no file written):

* ``steady``: no effects (after warm-up the cylinder traces come from the process cache,
  so this is the transient crank dynamics + edge synthesis);
* ``realistic``: the shipped recordings' effects (tooth errors, run-out, jitter, 3 % COV of
  form factor and duration, SOC scatter): one cycle-model pass per cylinder cycle;
* ``torsion``: crank 5e4 N m/rad + shaft 3e3 N m/rad (three-mass RK4);
* ``recording``: ``realistic`` written to an MCAP file.

Baseline, same run: the cheapest way to 1 s of edges from the same model without transient
dynamics: ``simulate_engine`` (warm) + ``synthesize_edges`` of its periodic speed
(``PeriodicSpeed``) for 25 cycles. ``ratio`` = workload / baseline; ``realtime_factor`` =
compute time / engine time (< 1: faster than real time). Medians after one warm-up.
"""
from __future__ import annotations

import os
import tempfile
import time
from benchmarks._timing import median_time




def _median(fn, repeats: int, warm: int = 1) -> float:
    return median_time(fn, repeats, warm)


def run(quick: bool = False) -> dict:
    from monitor.bench.edges import PeriodicSpeed, synthesize_edges
    from monitor.bench.make_recordings import REALISTIC
    from monitor.bench.output import write_recording
    from monitor.bench.runner import run_session
    from monitor.bench.session import Phase, SessionSpec
    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs
    from monitor.simulation import simulate_engine

    cfg = load_engine()
    repeats = 1 if quick else 3
    n_cycles = 25
    engine_s = n_cycles * 120.0 / 3000.0
    spec = SessionSpec((Phase("fired", 3000.0, n_cycles, ignition_deg_btdc=25.0),))

    def session(effects):
        def go():
            for _ in run_session(cfg, spec, effects, 1):
                pass
        return go

    def baseline():
        sim = simulate_engine(cfg, CycleInputs(speed_rpm=3000.0, ignition_deg_btdc=25.0))
        synthesize_edges(cfg, PeriodicSpeed(sim.crank.omega_rad_s), n_cycles=n_cycles)

    t0 = time.perf_counter()
    session({})()
    first_s = time.perf_counter() - t0
    base = _median(baseline, repeats)
    out = {"engine_time_s": engine_s, "cycles": n_cycles, "first_session_s_incl_compile_and_cache": first_s,
           "baseline_s": base}
    workloads = {
        "steady": session({}),
        "realistic": session(REALISTIC),
        "torsion": session({"crank_stiffness": 5e4, "shaft_stiffness": 3e3}),
    }
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.mcap")

        def recording():
            write_recording(path, run_session(cfg, spec, REALISTIC, 1))

        workloads["recording"] = recording
        for name, fn in workloads.items():
            t = _median(fn, repeats)
            out[name] = {"median_s": t, "ratio": t / base, "realtime_factor": t / engine_s}
        out["recording"]["file_bytes"] = os.path.getsize(path)
    return out


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(run(quick=True), indent=2))
