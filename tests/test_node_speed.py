"""The replay speed-ups of issue 15 keep the numbers: a whole replay with the default
identification options gives the same per-block and final results as the path before
them (``IdentifyOptions.reference()``: every speed-up switched off), on a short shipped
recording (``recordings/m202_2000rpm_part.mcap``: cranking, motored, fired, 22 s).

The reference is computed in the test, through the same node and recording, with the
reference options: no stored numbers.

Tolerance, from the fits' own stopping rules (not from the differences observed):

* fired blocks: a fit is stopped when its next step would move every parameter by less
  than ``SpeedFitOptions.warm_stop_stderr`` (0.02) of its standard error, or below xtol
  (1e-8 relative) in a cold fit; the periodic cycle model is converged to 1e-8 (residual)
  and 1e-6 (finite-difference runs), so the objective is only defined to that noise. Two
  converged answers of the same problem reached along different paths differ by a few of
  those last steps: each parameter of each block and of the final per-cylinder means within
  0.1 of that block's standard error (the reference fit's), IMEP and MFB50 within the same
  fraction propagated (0.1 x the duration's standard error for MFB50, 0.5 % for IMEP);
* the compression ratio from cranking: within 0.1 of its standard error (the reference's
  cranking fit of that block, recomputed here: about 0.017, so 0.0017 absolute);
* every block keeps its status (ok / skipped) and mode; residual rms within 1 %.
"""
from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

REC = pathlib.Path(__file__).resolve().parents[1] / "recordings" / "m202_2000rpm_part.mcap"
PARAMS = ("form_factor", "duration_deg", "cf_heat")
TOL_SE = 0.1


def _replay(identify):
    from monitor.node import Node, NodeHooks, NodeOptions
    from replay.player import Player

    results, items = [], []
    node = Node(options=NodeOptions(overflow="wait", diagnose_every_blocks=0, identify=identify),
                hooks=NodeHooks(on_result=results.append, before_identify=items.append))
    summary = node.run(Player(str(REC)))
    summary["_items"] = items
    return {r.block_index: r for r in results}, node.table(), summary


@pytest.fixture(scope="module")
def runs():
    if not REC.exists():
        pytest.skip(f"{REC} not in this checkout")
    from monitor.worker import IdentifyOptions

    ref = _replay(IdentifyOptions.reference())
    new = _replay(IdentifyOptions())
    return ref, new


def test_same_blocks_and_statuses(runs):
    (ref, _, sref), (new, _, snew) = runs
    assert sorted(ref) == sorted(new)
    assert [(i, ref[i].status, ref[i].mode) for i in sorted(ref)] == [(i, new[i].status, new[i].mode) for i in sorted(new)]
    fired = [i for i in ref if ref[i].status == "ok" and ref[i].mode == "fired"]
    assert len(fired) >= 2  # the test is not vacuous: several fired blocks are compared
    assert sref["compression_ratio"] is not None


def test_compression_ratio_within_its_tolerance(runs):
    from monitor.identify.cranking import fit_compression_ratio
    from monitor.identify.measurement import MeasurementOperator

    from monitor.worker import inputs_for

    (ref, _, sref), (new, _, snew) = runs
    items = [it for it in sref["_items"] if it.mode == "cranking"]
    assert items
    for it in items:
        # the standard error of this block's compression ratio: the cranking fit as the
        # reference worker runs it (same model, measurement operator and start)
        se = fit_compression_ratio(it.cfg, it.omega_rad_s, inputs_for(it.op, fired=False),
                                   measurement=MeasurementOperator(it.cfg, it.smoothing_lambda)).stderr[0]
        i = it.block_index
        assert math.isfinite(se) and 0 < se < 0.1
        assert abs(new[i].compression_ratio - ref[i].compression_ratio) <= TOL_SE * se, (i, se)
    assert abs(snew["compression_ratio"] - sref["compression_ratio"]) <= TOL_SE * se


def test_fired_blocks_within_the_fit_tolerance(runs):
    (ref, _, _), (new, _, _) = runs
    for i, r in ref.items():
        if r.status != "ok" or r.mode != "fired":
            continue
        n = new[i]
        assert n.residual_rms_rad_s == pytest.approx(r.residual_rms_rad_s, rel=0.01), i
        for c, cn in zip(r.cylinders, n.cylinders):
            for p in PARAMS:
                se = getattr(c, f"{p}_stderr")
                assert math.isfinite(se) and se > 0
                assert abs(getattr(cn, p) - getattr(c, p)) <= TOL_SE * se, (i, c.cylinder, p, getattr(cn, p),
                                                                            getattr(c, p), se)
                assert getattr(cn, f"{p}_stderr") == pytest.approx(se, rel=0.05), (i, c.cylinder, p)
            assert abs(cn.mfb50_deg_atdc - c.mfb50_deg_atdc) <= TOL_SE * c.duration_deg_stderr + 1e-3, (i, c.cylinder)
            assert cn.imep_pa == pytest.approx(c.imep_pa, rel=5e-3), (i, c.cylinder)


def test_final_table_within_the_fit_tolerance(runs):
    (ref, tref, _), (new, tnew, _) = runs
    se = {}
    for r in ref.values():
        if r.status == "ok" and r.mode == "fired":
            for c in r.cylinders:
                for p in PARAMS:
                    se.setdefault((c.cylinder, p), []).append(getattr(c, f"{p}_stderr"))
    rows_ref = {row["cylinder"]: row for row in tref if row["cylinder"]}
    rows_new = {row["cylinder"]: row for row in tnew if row["cylinder"]}
    assert sorted(rows_ref) == sorted(rows_new) and rows_ref
    for cyl, row in rows_ref.items():
        for p in PARAMS:
            tol = TOL_SE * float(np.median(se[(cyl, p)]))
            assert abs(rows_new[cyl][f"{p}_mean"] - row[f"{p}_mean"]) <= tol, (cyl, p)
            assert rows_new[cyl][f"n_{p}"] == row[f"n_{p}"]


def test_linear_measurement_equals_the_operator():
    """The worker's precomputed measurement matrix reports what MeasurementOperator does
    (to rounding), smoothed or not, on a fired-like and a cranking-like trace."""
    from monitor.engine.config import load_engine
    from monitor.identify.measurement import MeasurementOperator
    from monitor.worker import LinearMeasurement

    cfg = load_engine()
    phi = np.radians(np.arange(720.0))
    for mean, amp in ((300.0, 0.01), (26.0, 0.19)):
        om = mean * (1 + amp * np.sin(2 * phi) + 0.3 * amp * np.cos(4 * phi + 0.3) + 0.05 * amp * np.sin(14 * phi))
        for lam in (0.0, 3.0, 50.0):
            ref = MeasurementOperator(cfg, lam)(om)
            new = LinearMeasurement(cfg, lam)(om)
            assert np.max(np.abs(new - ref) / ref) < 1e-12, (mean, lam)
    err = np.linspace(-0.01, 0.01, int(cfg.wheel.teeth) - int(cfg.wheel.missing))
    assert np.array_equal(LinearMeasurement(cfg, 1.0)(om, err), MeasurementOperator(cfg, 1.0)(om, err))
