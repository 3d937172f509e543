"""Cylinder imbalance: per-cylinder Wiebe m and duration instead of shared ones."""
import math

import numpy as np

from ...model import ParamLayout
from ..model import Params
from . import ACCEPT_SCORE, WIEBE, Cause, Finding, Spec, register

HALF_ORDER_SHARE_MIN = 0.25  # cylinder imbalance must gain in the half orders
# cylinders differing by less than this (rms spread of the per-cylinder m or duration,
# relative to their mean) are not named an imbalance: measured on the evaluation, a
# repeatable half-order residual of about 2e-3 rad/s (its source not identified) fitted as
# 0.3-1.2 % spreads of m (scores 0.6-2.0) on recordings without one, while the drawn
# imbalances (10-15 % of m) were fitted as 5.9-8.1 %
IMBALANCE_MIN_SPREAD_REL = 0.02
# the first order a learned and applied wheel correction leaves in the fired residual is far
# below any wheel's run-out (3e-8 for a perfect wheel); above this it is the engine's, e.g.
# cylinders 1+4 against 2+3 (the value the previous good-wheel limit had: measured on the
# evaluation, such an imbalance leaves more, clean recordings less)
RESIDUAL_FIRST_ORDER_MIN_REL = 2.5e-4


def _imbalance(layout: ParamLayout, x) -> Params:
    """The imbalance variant's Params: per-cylinder m and duration, their means shared."""
    per = layout.from_vector(x)
    return Params(float(np.mean([c.form_factor for c in per])), float(np.mean([c.duration_deg for c in per])),
                  per_cylinder=per)


def _cylinder_spread(p: dict, n: int) -> float:
    """Largest rms spread, relative to the mean, of the per-cylinder m and duration in a
    finding's parameters (0 when they are not there)."""
    out = 0.0
    for name in WIEBE:
        v = np.array([p.get(f"{name}_{k}", np.nan) for k in range(1, n + 1)], dtype=float)
        if n > 1 and np.all(np.isfinite(v)) and v.mean() > 0:
            out = max(out, float(v.std() / v.mean()))
    return out


def _specs(dx) -> list[Spec]:
    n = dx.d.cfg.engine.cylinders
    if n < 2:  # one cylinder: nothing to be imbalanced
        return []
    lay = ParamLayout(n, params=WIEBE)
    return [Spec("cylinder_imbalance", "cylinder_imbalance", lay.names,
                 *(list(lay.uniform(dict(zip(WIEBE, v)))) for v in (dx.base_x, dx.base.lo, dx.base.hi)),
                 lambda x: _imbalance(lay, x), "per-cylinder Wiebe m and duration instead of shared ones")]


def _review(dx, f: Finding, findings: list[Finding]) -> None:
    """A real difference between cylinders breaks the 180 deg symmetry of an I4 and shows in
    the half orders; a 1+4 vs 2+3 split shows only at integer orders, where wheel errors are
    too: require half orders in the gain, unless the wheel was learned and the first order
    left after its correction is larger than a good wheel's whole run-out (then it is not a
    left-over of the wheel)."""
    p = f.parameters_after
    sb = np.fft.rfft(dx.d.trace_all - dx.base_om)
    sa = np.fft.rfft(dx.d.trace_all - f.omega_after)
    tot = float(np.sum(np.abs(sb[1:]) ** 2 - np.abs(sa[1:]) ** 2))
    half = float(np.sum(np.abs(sb[1::2]) ** 2 - np.abs(sa[1::2]) ** 2))
    share = half / tot if tot > 0 else 0.0
    f.evidence += f"; half-order share of the gain {share * 100:.0f} %"
    p["half_order_share"] = share
    spread = _cylinder_spread(p, dx.d.cfg.engine.cylinders)
    f.evidence += f"; cylinder spread {spread * 100:.1f} % (named above {IMBALANCE_MIN_SPREAD_REL * 100:g} %)"
    if spread <= IMBALANCE_MIN_SPREAD_REL:
        f.score = min(f.score, ACCEPT_SCORE)
    if share < HALF_ORDER_SHARE_MIN:
        ro = next((g for g in findings if g.cause == "runout" and "runout_a" in g.parameters_after), None)
        first = math.hypot(ro.parameters_after["runout_a"], ro.parameters_after["runout_b"]) if ro is not None else 0.0
        if dx.d.wheel_learned and first > RESIDUAL_FIRST_ORDER_MIN_REL:
            f.evidence += (f" (below {HALF_ORDER_SHARE_MIN * 100:.0f} %, but the first order left after the "
                           f"learned wheel correction, {first:.3g}, exceeds what a corrected wheel leaves)")
        else:
            f.score = min(f.score, 0.0)


register(Cause(("cylinder_imbalance",), 4, specs=_specs, review=_review))
