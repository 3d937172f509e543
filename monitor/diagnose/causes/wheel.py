"""The sensor wheel: tooth-pitch (position) errors and run-out (first order).

A normal wheel is not a finding: production 60-2 trigger wheels have 0.02-0.05 deg rms
pitch error and a run-out of the same size; they are learned and corrected without being
named. tooth_pitch / runout are for wheels beyond these limits, or for damage (one tooth
off the pattern by more than ``DAMAGED_TOOTH_DEG``). Chain mode: candidate extensions like
the others, named only above the limits; joint mode: parts of the wheel pattern every fit
carries, findings when leaving them out costs held-out chi2."""
import math

import numpy as np

from ..model import runout_amplitude, tooth_rms_deg
from ..signatures import rms
from . import ACCEPT_SCORE, Cause, Finding, extend, register

TOOTH_PITCH_MIN_DEG = 0.05
DAMAGED_TOOTH_DEG = 0.15
# a production wheel's run-out: 0.05 deg amplitude (8.7e-4 relative first-order speed error);
# the first-order part of random pitch errors is far below it
RUNOUT_MIN_REL = math.radians(0.05)
LIMIT = {"tooth_pitch": TOOTH_PITCH_MIN_DEG, "runout": RUNOUT_MIN_REL}


def _size(f: Finding) -> float:
    """The wheel error a chain-mode finding identified (tooth rms deg, run-out relative)."""
    p = f.parameters_after
    return p.get("tooth_rms_deg", 0.0) if f.cause == "tooth_pitch" else \
        math.hypot(p.get("runout_a", 0.0), p.get("runout_b", 0.0))


def _specs(dx) -> list:
    if dx.wheel_mode != "chain":
        return []
    n = dx.d.cfg.engine.cylinders
    nb = dx.model.tooth_basis.shape[1]
    tooth = extend(dx.base, dx.base_x, "tooth_pitch", {f"tooth_{i}": (0.0, -0.01, 0.01) for i in range(nb)},
                   lambda e: {"tooth": np.asarray(e)},
                   "tooth-pitch pattern (360 deg periodic, the orders the engine barely excites) identified")
    # a run-out is first order: not separable from an engine that ripples at order 1 (n <= 2)
    if abs(1.0 / (n / 2.0) - round(1.0 / (n / 2.0))) <= 1e-9:
        return [tooth]
    return [extend(dx.base, dx.base_x, "runout", {"runout_a": (0.0, -0.01, 0.01), "runout_b": (0.0, -0.01, 0.01)},
                   lambda e: {"runout": (e[0], e[1])},
                   "first-order (once per revolution) relative speed error of the sensor wheel identified"), tooth]


def _review(dx, f: Finding, findings: list) -> None:
    """Chain mode: named only above a good wheel's errors."""
    size, limit = _size(f), LIMIT[f.cause]
    f.evidence += f"; tooth pattern {size:.3g} deg rms (limit {limit:g} deg)" if f.cause == "tooth_pitch" else \
        f"; run-out {size:.3g} (limit of a good wheel {limit:g})"
    # an eccentric wheel is a pure angle error, the same in every phase: the chain learned and
    # removed it in the motored phase, so a first order left in the fired residual is not the
    # wheel's (a learned wheel worse than a good one is its own finding, monitor.diagnose.run)
    learned = f.cause == "runout" and size > limit and dx.d.wheel_learned
    f.evidence += "; the wheel was learned in the motored phase: not the wheel's run-out" if learned else ""
    if size <= limit or learned:
        f.score = min(f.score, ACCEPT_SCORE)


def _joint_findings(dx) -> list[Finding]:
    """Joint mode: the wheel pattern is in every fit; its parts are findings when they matter
    (held-out score) and are larger than a good wheel's (magnitude thresholds)."""
    if dx.wheel_mode != "joint":
        return []
    out = []
    base, coef = dx.base, dx.base_coef
    for cause, orders, size, limit, unit, what in (
            ("runout", tuple(q for q in dx.orders if q != 1), runout_amplitude(coef, dx.orders), RUNOUT_MIN_REL, "",
             "first-order (once per revolution) relative speed error of the wheel identified"),
            ("tooth_pitch", tuple(q for q in dx.orders if q == 1), tooth_rms_deg(coef, dx.orders), TOOTH_PITCH_MIN_DEG,
             " deg", "tooth-pitch pattern (360 deg periodic, orders 2..29) identified")):
        chi2_wo, fits = dx.held_out(base, orders=orders, x0=dx.base_x)
        score = (chi2_wo - dx.base_chi2) / (2 * dx.df)
        fw = dx.fit(base, "all", x0=fits["a"].x, orders=orders)
        om_wo = dx.trace_after(base, fw.x, orders=orders)
        ev = (f"wheel pattern ({'motored + fired' if dx.d.has_motored else 'fired only'}): {cause} "
              f"{size:.3g}{unit} (limit of a good wheel {limit:g}{unit}); held-out score {score:.2f}")
        f = Finding(cause, score, ev, what, rms(dx.d.trace_all - om_wo), dx.rms_before, dx._params(base, fw.x, 0.0),
                    dx.params_before | {"tooth_rms_deg" if cause == "tooth_pitch" else "runout_rel": size},
                    omega_after=dx.base_om)
        f.accepted = score > ACCEPT_SCORE and size > limit
        if size <= limit:
            f.score = min(f.score, ACCEPT_SCORE)
        out.append(f)
    return out


def _unlearned_first(dx, findings: list[Finding]) -> None:
    """An unlearned wheel is the first suspect: its errors are several times the engine's
    signature, and a flexible model (torsion, per-cylinder) soaks part of them up."""
    if dx.d.wheel_learned:
        return
    top = max((f.score for f in findings), default=0.0)
    for f in findings:
        if f.cause in ("tooth_pitch", "runout") and f.score > ACCEPT_SCORE and "(limit" in f.evidence \
                and _size(f) > LIMIT[f.cause]:
            f.evidence += "; wheel not learned (no motored phase): wheel causes ranked first"
            f.score = top * 1.001 + (0.001 if f.cause == "tooth_pitch" else 0.0)


register(Cause(("tooth_pitch", "runout"), 6, specs=_specs, review=_review, evidence=_joint_findings,
               precede=_unlearned_first))
