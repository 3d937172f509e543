"""Torsional flexibility, in two places: the shaft to the dynamometer (engine+flywheel | shaft
k, c | dyno) and the crankshaft itself (engine masses | crank k, c | flywheel with the sensor);
one finding, the place that explains more."""
import math

import numpy as np

from ..model import Params, apply_torsion
from . import Cause, Finding, extend, register

CRANK_ZETA_MAX = 0.2  # most damping of a crankshaft torsional mode the crank-torsion candidate may take
CRANK_FN_MAX_NYQUIST = 0.75  # a crank mode is named only below this fraction of the tooth-rate Nyquist frequency
FN_MAX_HZ = 3000.0  # the stiffest mode either candidate may take: there it is the rigid model again


def crank_fn_limit_hz(dx) -> float:
    """Highest crank mode the tooth sampling resolves well enough to be named:
    ``CRANK_FN_MAX_NYQUIST`` of half the tooth rate at the fired speed."""
    return CRANK_FN_MAX_NYQUIST * dx.d.cfg.wheel.teeth / 2.0 * dx.d.op.speed_rpm / 60.0


def torsion_start(dx, base_x: np.ndarray, at: str = "shaft") -> list[float]:
    """Grid over natural frequency and damping with the base combustion (the response has
    sharp resonances, so a local solver needs a start in the right basin); ``at``: where
    the flexible link is (``model.apply_torsion``)."""
    cr = dx.model.crank(Params(base_x[0], base_x[1]))
    rigid = np.asarray(cr.omega_rad_s, float)
    best = (np.inf, None)
    y = dx.d.trace_all
    W = dx._basis(dx.orders)
    lo, hi = 20.0, 2500.0
    if at == "crank":  # only the modes it may name (see _resolvable)
        lo, hi = 50.0, min(hi, crank_fn_limit_hz(dx))
    for fn in np.geomspace(lo, hi, 40):
        for zeta in ((0.01, 0.03, 0.1, 0.3) if at == "shaft" else (0.01, 0.03, 0.1, CRANK_ZETA_MAX)):
            om = dx.model.meas(apply_torsion(rigid, dx.d.op.speed_rpm, dx.model.j1, dx.model.j2, fn, zeta, at=at))
            A = om[:, None] * W
            coef = np.linalg.lstsq(A, y - om, rcond=None)[0] if W.shape[1] else np.zeros(0)
            c = float(np.sum((y - om - A @ coef) ** 2))
            if c < best[0]:
                best = (c, (fn, zeta))
    fn, zeta = best[1]
    return [base_x[0], base_x[1], math.log10(fn), zeta]


def _resolvable(dx, f: Finding) -> None:
    """The wheel samples the speed once per tooth: a mode near or above half the tooth rate
    shows only as the tail of its response, a gentle tilt of the high orders that any small
    model error can take (clean recordings: fits at 1.3-1.5 kHz at 3000 rpm, 60 teeth ->
    Nyquist 1.5 kHz)."""
    fn = f.parameters_after.get("torsion_natural_frequency_hz", 0.0)
    f_lim = crank_fn_limit_hz(dx)
    f.evidence += f"; crank mode {fn:.0f} Hz (resolvable below {f_lim:.0f} Hz)"
    if fn > f_lim:
        f.score = min(f.score, 0.0)


def _specs(dx) -> list:
    x, lfn = dx.base_x, math.log10
    out = [] if dx.model.j2 <= 0.0 else [  # no torsion without a second mass (J2 = 0, e.g. a genset's
        # generator rotor lumped into the flywheel)
        extend(dx.base, x, "torsional_flexibility", {"log10_fn_hz": (lfn(150.0), lfn(15.0), lfn(FN_MAX_HZ)),
                                                     "zeta": (0.05, 0.005, 0.7)},
               lambda e: {"torsion": (10 ** e[0], e[1])},
               "two-mass torsional crank train (engine+flywheel | shaft k, c | dyno), natural frequency and damping "
               "identified", start=lambda: torsion_start(dx, x, "shaft"))]
    # a crankshaft's own damping is a few per cent of critical (a viscous damper brings it to
    # 0.1-0.15): a mode damped more than 0.2 is no crankshaft but a generic spectral tilt, which
    # fits small model errors of every kind (clean recordings scored up to 0.7 with zeta at
    # 0.6-0.7 and fn above 1.2 kHz)
    return out + [extend(dx.base, x, "torsional_flexibility_crank", {
        "log10_fn_hz": (lfn(400.0), lfn(40.0), lfn(FN_MAX_HZ)), "zeta": (0.05, 0.005, CRANK_ZETA_MAX)},
        lambda e: {"torsion": (10 ** e[0], e[1]), "torsion_at": "crank"},
        "flexible crankshaft (engine masses | crank k, c | flywheel with the sensor), natural frequency and "
        "damping identified", cause="torsional_flexibility", start=lambda: torsion_start(dx, x, "crank"),
        check=lambda f: _resolvable(dx, f))]


def _review(dx, f: Finding, findings: list) -> None:
    if f.parameters_after.get("torsion_natural_frequency_hz", 0.0) > 0.9 * FN_MAX_HZ:  # stiff limit: rigid again
        f.score = min(f.score, 0.0)


register(Cause(("torsional_flexibility",), 1, specs=_specs, review=_review))
