"""One engine model (issue 17): the diagnosis's forward model, the whole-engine simulation and
the sensitivity study are clients of :class:`monitor.model.EngineModel`.

Their cycle and crank runs go through its API (``run``, ``cylinder``, ``motored``, ``crank``):
no module of theirs builds a ``CycleModel`` or ``CrankModel`` or calls ``simulate_crank``. The
options they need (periodic tolerance, warm start, one cycle model for all cylinders, crank
label, friction scales per call) are the model's, and a cold run is a function of its inputs
only: the same numbers as the virtual bench's base cycle, whatever ran before.
"""
from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from monitor.engine.cylinder import CycleInputs, ModelOptions
from monitor.model import WARM_STARTS, CombustionParams, EngineModel

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = ("monitor/diagnose/model.py", "monitor/simulation.py", "monitor/sensitivity.py", "monitor/identify/cranking.py",
           "monitor/bench/cylinders.py", "monitor/identify/speed.py")


@pytest.mark.parametrize("path", CLIENTS)
def test_clients_assemble_no_model_of_their_own(path):
    src = (ROOT / path).read_text(encoding="utf-8")
    hits = [f"{path}:{i}: {line.strip()}" for i, line in enumerate(src.splitlines(), 1)
            if re.search(r"\b(CycleModel|CrankModel)\s*[(.]|\bsimulate_crank\s*\(|import .*\b(CycleModel|CrankModel|simulate_crank)\b",
                         line)]
    assert hits == [], "\n".join(hits)
    assert "EngineModel" in src


def test_options(engine):
    op = CycleInputs(speed_rpm=2000.0)
    with pytest.raises(ValueError, match="warm_start"):
        EngineModel(engine, op, warm_start="hot")
    assert WARM_STARTS == ("predicted", "last", "cold")
    em = EngineModel(engine, op, tol_rel=1e-7, shared_cycle_model=True)
    assert len({id(m) for m in em.models}) == 1 and em.models[0].options.tol_rel == 1e-7
    assert len({id(m) for m in em.jac_models}) == engine.engine.cylinders
    assert em.crank_mode == "fired"
    assert EngineModel(engine, replace(op, fired=False)).crank_mode == "motored"
    em = EngineModel(engine, op, options=ModelOptions(step_deg=1.0, tol_rel=1e-6))
    assert em.models[0].options == ModelOptions(step_deg=1.0, tol_rel=1e-6)
    assert em.sweep_models[0].options.step_deg == 1.0
    assert EngineModel(engine, op).models[1].options == ModelOptions()  # the speed fit's default, 1e-8
    inp = EngineModel(engine, op).inputs(CombustionParams(3.0, 50.0, 1.1), compression_ratio=9.5,
                                         combustion_efficiency=0.95, fired=True)
    assert (inp.form_factor, inp.duration_deg, inp.cf_heat, inp.compression_ratio, inp.combustion_efficiency) == \
        (3.0, 50.0, 1.1, 9.5, 0.95)
    assert EngineModel(engine, op).inputs() is op


def test_cold_runs_are_history_independent_and_the_benchs(engine):
    """simulate_cylinders (cold) == the bench's periodic_cycle, bit for bit, per-cylinder inputs,
    after any other run; EngineModel's cold run too."""
    from monitor.bench.cylinders import periodic_cycle
    from monitor.simulation import simulate_cylinders, simulate_engine

    per = [CycleInputs(speed_rpm=2500.0, ignition_deg_btdc=30.0, form_factor=2.6 + 0.3 * k) for k in range(4)]
    _, first = simulate_cylinders(engine, per)
    simulate_engine(engine, replace(per[0], form_factor=3.5))  # something else at the same operating point
    _, again = simulate_cylinders(engine, list(reversed(per)))
    for k, r in enumerate(first):
        assert np.array_equal(r.pressure_pa, again[3 - k].pressure_pa)
        assert np.array_equal(r.pressure_pa, periodic_cycle(engine, ModelOptions(), per[k]).pressure_pa)
    em = EngineModel(engine, per[0], warm_start="cold")
    em.run(0, per[3])
    assert np.array_equal(em.run(0, per[0]).pressure_pa, first[0].pressure_pa)


def test_cylinder_motored_and_crank(engine):
    op = CycleInputs(speed_rpm=2000.0, ignition_deg_btdc=30.0)
    em = EngineModel(engine, op, tol_rel=1e-7, warm_start="last", shared_cycle_model=True)
    r = em.cylinder(0, 3.0, 55.0, 1.0, compression_ratio=9.4)
    assert em.cylinder(2, 3.0, 55.0, 1.0, compression_ratio=9.4) is r  # one slot for all cylinders
    assert r.compression_ratio == 9.4 and em.n_cylinder_runs == 1
    mot = em.motored(1, compression_ratio=9.4, cf_heat=1.2)
    assert em.motored(3, compression_ratio=9.4, cf_heat=1.2) is mot and mot.imep_gross_pa < 0 < r.imep_gross_pa
    pr = np.vstack([r.pressure_pa, mot.pressure_pa, r.pressure_pa, r.pressure_pa])
    nominal = em.crank(pr)
    assert nominal.mode == "fired"
    scaled = em.crank(pr, friction_scales={"ring": 2.0}, mode="cranking")
    assert scaled.mode == "cranking" and scaled.fmep_pa > nominal.fmep_pa
    assert np.array_equal(em.crank(pr).omega_rad_s, nominal.omega_rad_s)  # per call, not kept


def test_diagmodel_runs_through_its_engine_model(engine):
    from monitor.diagnose.model import DiagModel, Params

    op = CycleInputs(speed_rpm=2000.0, ignition_deg_btdc=30.0, form_factor=3.0, duration_deg=55.0)
    dm = DiagModel(engine, op, 0.0)
    assert dm.engine.options.tol_rel == 1e-7 and dm.engine.warm_start == "last" and dm.engine.shared_cycle_model
    om, load = dm.omega(Params(3.0, 55.0, misfire=[0.0, 0.2, 0.0, 0.0], friction={"level": 1.1}))
    assert om.shape == (720,) and np.isfinite(load)
    assert dm.evaluations == 1 and dm.engine.n_cylinder_runs == 2  # one fired, one motored pressure
    assert dm.last_crank.mode == "fired"
    assert dm.friction_scales(Params(3.0, 55.0, friction={"level": 1.1, "ring": 2.0}))["ring"] == \
        pytest.approx(engine.friction.ring_scale * 2.2, rel=1e-15)


def test_the_engine_model_imports_only_the_physics():
    """monitor.model sits on the physics (engine, dynamics) and the errors leaf; its clients
    (the diagnosis, simulation, sensitivity) import it, not the other way round."""
    import ast

    tree = ast.parse((ROOT / "monitor" / "model.py").read_text(encoding="utf-8"))
    mods = {("." * n.level) + (n.module or "") for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    project = {m for m in mods if m.startswith(".") or m.startswith("monitor")}
    assert project and all(re.match(r"^(\.|monitor\.)(engine|dynamics|errors)\b", m) for m in project), project
