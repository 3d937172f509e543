"""Cycle-model benchmark (issue 2): one full 720 deg cycle and the closed part (IVC..EVO)
on one core, median after warm-up; beside it the same cycle with properties and
equilibrium from Cantera (see ``_cantera_cycle.py``), and the ratio."""
from __future__ import annotations

import json
import os
import subprocess
import sys

from benchmarks._timing import median_time




def _median_time(fn, repeats: int, warm: int = 1) -> float:
    return median_time(fn, repeats, warm)


def run(quick: bool = False) -> dict:
    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs, CycleModel, ModelOptions

    cfg = load_engine()
    inp = CycleInputs(speed_rpm=3000.0, form_factor=4.03, duration_deg=63.4)
    base = CycleModel(cfg)
    ref = base.run(inp)
    ivc = ref.ivc_state
    n = 20 if quick else 200
    full = CycleModel(cfg, ModelOptions(max_cycles=1))
    closed = CycleModel(cfg, ModelOptions(max_cycles=1, closed_only=True))
    t_full = _median_time(lambda: full.run(inp, ivc_state=ivc), n)
    t_closed = _median_time(lambda: closed.run(inp, ivc_state=ivc), n)
    t_periodic = _median_time(lambda: CycleModel(cfg).run(inp, ivc_state=None), max(3, n // 20))
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-m", "benchmarks._cantera_cycle", "1" if quick else "3"],
                         capture_output=True, text=True, env=env, check=True)
    ct = json.loads(out.stdout.strip().splitlines()[-1])
    return {
        "full_cycle_s": t_full,
        "closed_part_s": t_closed,
        "periodic_from_cold_state_s": t_periodic,
        "periodic_cycles_from_cold_state": CycleModel(cfg).run(inp).cycles,
        "cantera_full_cycle_s": ct["full_cycle"]["median_s"],
        "cantera_closed_part_s": ct["closed_part"]["median_s"],
        "speedup_full_vs_cantera": ct["full_cycle"]["median_s"] / t_full,
        "speedup_closed_vs_cantera": ct["closed_part"]["median_s"] / t_closed,
        "imep_gross_pa": ref.imep_gross_pa,
        "cantera_imep_gross_pa": ct["full_cycle"]["imep_gross_pa"],
        "pmax_pa": ref.pmax_pa,
        "cantera_pmax_pa": ct["full_cycle"]["pmax_pa"],
        "target": "full cycle < 5 ms and >= 50x faster than the Cantera version",
        "repeats": n,
    }
