"""The combustion parameters' vector layout (issue 17): defined once, in ``monitor.model``.

Round trips of :class:`ParamLayout` for the three layouts in use (per-cylinder CF, shared CF,
m and duration only), and a scan of the package for per-cylinder indexing of a parameter
vector (``x[3 * k + 1]``, ``x[0::2]``) outside the owner.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from monitor.model import PARAMS, CombustionParams, ParamLayout, ParamLayoutError

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = [ParamLayout(4), ParamLayout(4, share_cf=True), ParamLayout(3, params=("form_factor", "duration_deg")),
           ParamLayout(1)]


def _cylinders(n: int) -> list[CombustionParams]:
    return [CombustionParams(3.0 + 0.1 * k, 60.0 - k, 1.0 + 0.01 * k) for k in range(n)]


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda lay: f"{lay.n_cylinders}-{lay.share_cf}-{len(lay.params)}")
def test_vector_round_trip(layout):
    x = np.arange(1.0, layout.size + 1.0) * 1.1
    back = layout.to_vector(layout.from_vector(x))
    assert np.array_equal(back, x)
    assert len(layout.names) == layout.size == len(set(layout.names))
    for j, name in enumerate(layout.names):  # names, index and entry agree
        k, p = layout.entry(j)
        assert name == (p if k is None else f"{p}_{k + 1}")
        assert layout.index(0 if k is None else k, p) == j
    cyl = _cylinders(layout.n_cylinders)
    got = layout.from_vector(layout.to_vector(cyl), default=CombustionParams(0.0, 0.0, 7.0))
    for c, g in zip(cyl, got):
        for p in PARAMS:
            if p in layout.per_cylinder:
                assert getattr(g, p) == getattr(c, p)
            elif p in layout.shared:
                assert getattr(g, p) == pytest.approx(np.mean([getattr(c, p) for c in cyl]), rel=1e-15)
            else:
                assert getattr(g, p) == 7.0


def test_the_layouts_in_use():
    assert ParamLayout(2).names == ["form_factor_1", "duration_deg_1", "cf_heat_1",
                                    "form_factor_2", "duration_deg_2", "cf_heat_2"]
    assert ParamLayout(2, share_cf=True).names == ["form_factor_1", "duration_deg_1", "form_factor_2",
                                                   "duration_deg_2", "cf_heat"]
    assert ParamLayout(2, params=("form_factor", "duration_deg")).names == [
        "form_factor_1", "duration_deg_1", "form_factor_2", "duration_deg_2"]
    lay = ParamLayout(2, share_cf=True)
    assert np.array_equal(lay.uniform({"form_factor": 1.0, "duration_deg": 2.0, "cf_heat": 3.0}),
                          [1.0, 2.0, 1.0, 2.0, 3.0])
    # further fit parameters after the combustion entries are not read
    assert lay.from_vector([1.0, 2.0, 3.0, 4.0, 5.0, 99.0])[1] == CombustionParams(3.0, 4.0, 5.0)


def test_combustion_params():
    c = CombustionParams(3.0, 60.0, 1.2)
    m, d, cf = c
    assert (m, d, cf) == (3.0, 60.0, 1.2)
    assert CombustionParams.from_dict(c.to_dict() | {"other": 1}) == c
    assert np.array_equal(c.as_array(), [3.0, 60.0, 1.2])
    from monitor.engine.cylinder import CycleInputs

    inp = c.inputs(CycleInputs(speed_rpm=2000.0))
    assert (inp.form_factor, inp.duration_deg, inp.cf_heat, inp.speed_rpm) == (3.0, 60.0, 1.2, 2000.0)
    with pytest.raises(AttributeError):
        c.form_factor = 2.0  # frozen


def test_bad_layouts_and_vectors_are_refused():
    with pytest.raises(ParamLayoutError):
        ParamLayout(0)
    with pytest.raises(ParamLayoutError):
        ParamLayout(2, params=("form_factor", "spark"))
    with pytest.raises(ParamLayoutError):
        ParamLayout(2).from_vector(np.zeros(5))
    with pytest.raises(ParamLayoutError):
        ParamLayout(2).to_vector(_cylinders(3))
    assert issubclass(ParamLayoutError, ValueError)


# a parameter vector indexed per cylinder: x[3 * k + 1], se[2 * k], upper[3 * k + q], x[0::2]
_VECTOR = r"\b(?:x|dx|x0|se|stderr|lo|hi|lower|upper|ref\.x)"
_PER_CYLINDER_INDEXING = re.compile(_VECTOR + r"\[[^\]]*\b\d+ \* k\b|" + _VECTOR + r"\[\d?::\d\]|reshape\(n, ?3\)")


def test_the_vector_layout_is_defined_once():
    hits = []
    for pkg in ("monitor", "replay"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if path == ROOT / "monitor" / "model.py":
                continue
            for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if _PER_CYLINDER_INDEXING.search(line) or re.search(r"def _unpack\b", line):
                    hits.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert hits == [], "per-cylinder vector indexing outside monitor.model:\n" + "\n".join(hits)
    # the scan finds what it is written for
    assert _PER_CYLINDER_INDEXING.search("per = [(x[3 * k], x[3 * k + 1]) for k in range(n)]")
    assert _PER_CYLINDER_INDEXING.search("Params(float(np.mean(x[0::2])))")


def test_no_module_writes_the_cycle_models_private_tables():
    """The gas-property tables are one set per process (``build_gas_tables`` caches them):
    the models of an :class:`EngineModel` share them without anyone assigning ``_tables``."""
    hits = [f"{p.relative_to(ROOT)}:{i}" for pkg in ("monitor", "replay") for p in sorted((ROOT / pkg).rglob("*.py"))
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if re.search(r"\._tables\s*=", line)]
    assert hits == []
    from monitor.engine.config import load_engine
    from monitor.engine.cylinder import CycleInputs
    from monitor.model import EngineModel

    em = EngineModel(load_engine(), CycleInputs(speed_rpm=2000.0))
    models = em.models + em.jac_models + em.closed_models + em.sweep_models
    assert len({id(m.tables(1.0)) for m in models}) == 1
