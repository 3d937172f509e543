"""Tooth-pitch (segment) error and flywheel run-out: online learning, exposure, reference ripple.

Method (Fehrenbach-style: compare measured tooth times with the expected ones; the
learning step itself is ``kernels._learn``). For each verified revolution r, with
measured tooth intervals dt_k (k = 0..57, nominal angles dphi_k of 6 deg, the gap 18 deg)
and an *expected* interval-mean speed factor g_k = omega_k / mean omega:

    1 + eps_k = (dt_k g_k / dphi_k) * 360 / sum_j (dt_j g_j)

This is exact when g is the true speed shape: dt_k = dphi_k (1 + eps_k) / (omega_bar g_k),
and the true angles close the revolution, sum_k dphi_k (1 + eps_k) = 360 deg, which fixes
omega_bar. g_k combines

* the caller's *reference ripple* (:func:`reference_speed_factors`) - in a 4-cylinder
  four-stroke the firing-order 2nd order and the angle-varying inertia ripple repeat every
  revolution and are indistinguishable from wheel errors (PHYSICS_REFERENCES.md 15), so a
  model of them (motored / overrun / cranking) must be removed before the rest is
  attributed to the wheel; without a reference g_k = 1, which is exact only at truly
  constant speed;
* a mean-speed trend from the neighbouring revolution periods P_{r-1}, P_{r+1} (the same
  physical tooth bounds each, so they carry no wheel error): the relative speed rise per
  revolution s = (P_{r-1} - P_{r+1}) / (2 P_r) gives g_k *= 1 + s (f_k - 1/2), f_k the
  mid-interval fraction of the revolution. Both neighbours are of the other cam phase,
  so a half-order (720 deg) speed difference between the two revolutions cancels.

The per-revolution estimates are averaged with Welford's algorithm (mean and standard
error per interval), as are the tooth position errors delta_p = sum_{k<p} dphi_k eps_k
(relative to tooth 0, the angle reference: ``first_tooth_to_tdc1_deg`` is defined at its
edge) and their first crank order. Run-out after Kiencke is a first-order angle error
delta(phi) = A sin(phi - psi); it is the least-squares first-order part of the tooth
pattern (fit of offset + cos + sin over the 58 nominal tooth angles), reported as
amplitude ``runout_rel`` = A in rad (equal to the relative speed error amplitude e/R_s)
and phase ``runout_phase_deg`` = psi. The *pitch* error is what remains; the chain applies
pitch and/or run-out parts, never both twice. (Pitch errors have a first-order part too:
by construction it is reported as run-out.)

Learning runs only while enabled (``SignalChain.set_learning`` / operating-point modes);
then the estimate can be frozen and applied, saved (:class:`WheelEstimate`) and loaded.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kernels as K
from .errors import SignalError
from .sync import CYCLE_DEG, WheelLayout


def first_order_design(layout: WheelLayout) -> np.ndarray:
    """(n_teeth, 3) design [1, cos phi_p, sin phi_p] at the teeth's nominal crank angles."""
    phi = np.radians(layout.nominal_crank_angles_deg(0))
    return np.stack([np.ones_like(phi), np.cos(phi), np.sin(phi)], axis=1)


def trusted_edges(layout: WheelLayout, after_gap: int = 0, before_gap: int = 0) -> np.ndarray:
    """Per physical tooth: whether its edge is used in the 1-deg reconstruction.

    ``after_gap`` / ``before_gap`` (the engine file's ``wheel.unreliable_intervals_*_gap``):
    tooth intervals right after / before the gap that are not trusted. Not trusting the
    first ``after_gap`` intervals after the gap means not trusting the edges of teeth
    0..after_gap-1 (each bounds an untrusted interval and the one before it, the gap
    included); likewise the last ``before_gap`` teeth before the gap. The time between the
    trusted edges on either side is still exact, so the hole is bridged from them."""
    nt = layout.n_teeth
    a, b = int(after_gap), int(before_gap)
    if a < 0 or b < 0 or a + b > nt - 4:
        raise SignalError(f"untrusted intervals after/before the gap ({a}, {b}) must be >= 0 and leave >= 4 "
                          f"of the {nt} edges")
    use = np.ones(nt, dtype=bool)
    use[:a] = False
    if b:
        use[nt - b:] = False
    return use


def wheel_table(layout: WheelLayout, use_edge: np.ndarray | None = None) -> np.ndarray:
    """The constant per-tooth rows the kernel needs (see ``kernels.W_*``); ``use_edge``: see
    :func:`trusted_edges` (None: every edge)."""
    x = first_order_design(layout)
    frac = (layout.tooth_angle_deg + 0.5 * layout.interval_deg) / 360.0
    use = np.ones(layout.n_teeth) if use_edge is None else np.asarray(use_edge, dtype=np.float64)
    return np.ascontiguousarray(np.stack([layout.tooth_angle_deg, layout.interval_deg, x[:, 1], x[:, 2], frac, use]))


def reference_speed_factors(layout: WheelLayout, ripple_rel: np.ndarray) -> np.ndarray:
    """Expected interval-mean speed factors g[type, k] (omega_k / mean omega) from a reference ripple.

    ``ripple_rel``: either a 1-D relative speed ripple omega(phi)/mean - 1 on the uniform
    grid ``j * 720 / M`` over the cycle (crank angle, 0 = cylinder-1 firing TDC; the
    slowness 1/(1 + ripple) is taken piecewise linear and integrated exactly over each
    tooth interval, since the interval time is the integral of the slowness), or a 2-D
    ``(2, n_teeth)`` array of per-interval relative ripple for revolutions of type 0 and 1.
    """
    r = np.asarray(ripple_rel, dtype=np.float64)
    nt = layout.n_teeth
    if not np.all(np.isfinite(r)):
        raise SignalError("reference ripple must be finite")
    if np.any(r <= -0.9):
        raise SignalError("reference ripple must be > -0.9 (speed stays positive)")
    if r.ndim == 2:
        if r.shape != (2, nt):
            raise SignalError(f"per-interval reference ripple must have shape (2, {nt}), got {r.shape}")
        return np.ascontiguousarray(1.0 + r)
    if r.ndim != 1 or r.size < 4:
        raise SignalError(f"reference ripple must be a 1-D grid over 720 deg (>= 4 points) or (2, {nt}), got {r.shape}")
    q = 1.0 / (1.0 + r)
    m = q.size
    h = CYCLE_DEG / m
    qn = np.append(q, q[0])
    cum = np.concatenate([[0.0], np.cumsum(0.5 * h * (qn[:-1] + qn[1:]))])

    def prim(x: np.ndarray) -> np.ndarray:
        n, rem = np.divmod(x, CYCLE_DEG)
        j = np.minimum((rem // h).astype(np.int64), m - 1)
        u = rem - j * h
        return n * cum[-1] + cum[j] + qn[j] * u + (qn[j + 1] - qn[j]) * u * u / (2 * h)

    out = np.empty((2, nt))
    for typ in (0, 1):
        a = layout.tooth0_crank_angle_deg[typ] + layout.tooth_angle_deg
        out[typ] = layout.interval_deg / (prim(a + layout.interval_deg) - prim(a))
    return out


@dataclass(frozen=True, eq=False)
class WheelEstimate:
    """Learned wheel errors with standard errors (``n`` = revolutions learned; se is nan for n < 2).

    ``interval_error[k]``: true / nominal angle - 1 of tooth interval k (k = 57 spans the gap);
    ``tooth_error_deg[p]``: true - nominal position of tooth p relative to tooth 0;
    ``pitch_error_deg``: the tooth error without its offset and first crank order;
    ``runout_rel`` / ``runout_phase_deg``: first-order angle error A sin(phi - psi), A in rad.
    """

    revolutions: int
    interval_error: np.ndarray
    interval_error_se: np.ndarray
    tooth_error_deg: np.ndarray
    tooth_error_se_deg: np.ndarray
    pitch_error_deg: np.ndarray
    runout_rel: float
    runout_phase_deg: float
    runout_rel_se: float
    runout_phase_se_deg: float
    applied: bool
    # raw accumulators, kept so that an estimate can be loaded into another chain exactly
    _m2: tuple = ()

    @property
    def runout_cos_sin_deg(self) -> tuple[float, float]:
        """First-order coefficients (a, b) of a cos(phi) + b sin(phi) in deg."""
        a = -math.degrees(self.runout_rel) * math.sin(math.radians(self.runout_phase_deg))
        b = math.degrees(self.runout_rel) * math.cos(math.radians(self.runout_phase_deg))
        return a, b

    def runout_tooth_error_deg(self, layout: WheelLayout) -> np.ndarray:
        """The run-out part of the tooth pattern at each tooth (deg, not re-referenced)."""
        a, b = self.runout_cos_sin_deg
        x = first_order_design(layout)
        return a * x[:, 1] + b * x[:, 2]


def estimate_from_state(state: tuple, layout: WheelLayout) -> WheelEstimate:
    """Build a :class:`WheelEstimate` from the kernel accumulators."""
    ist, fst, learn = state[0], state[1], state[10]
    n = int(ist[K.N_LEARN])
    eps = learn[0].copy()
    dl = learn[2].copy()
    x = first_order_design(layout)
    if n >= 1:
        coef, *_ = np.linalg.lstsq(x, dl, rcond=None)
    else:
        coef = np.zeros(3)
    pitch = dl - x @ coef
    a, b = float(fst[K.AB_MEAN_A]), float(fst[K.AB_MEAN_B])
    amp_deg = math.hypot(a, b)
    psi = math.degrees(math.atan2(-a, b)) % 360.0 if amp_deg > 0 else 0.0
    if n >= 2:
        f = 1.0 / (n * (n - 1))
        eps_se = np.sqrt(learn[1] * f)
        dl_se = np.sqrt(learn[3] * f)
        va, vb, cab = fst[K.AB_M2_A] * f, fst[K.AB_M2_B] * f, fst[K.AB_C] * f
        if amp_deg > 0:
            amp_se = math.sqrt(max(0.0, (a * a * va + b * b * vb + 2 * a * b * cab)) / amp_deg**2)
            psi_se = math.sqrt(max(0.0, (b * b * va + a * a * vb - 2 * a * b * cab)) / amp_deg**4)
        else:
            amp_se = psi_se = math.nan
    else:
        eps_se = np.full(layout.n_teeth, np.nan)
        dl_se = np.full(layout.n_teeth, np.nan)
        amp_se = psi_se = math.nan
    m2 = (learn[1].copy(), learn[3].copy(), float(fst[K.AB_M2_A]), float(fst[K.AB_M2_B]), float(fst[K.AB_C]))
    return WheelEstimate(revolutions=n, interval_error=eps, interval_error_se=eps_se, tooth_error_deg=dl,
                         tooth_error_se_deg=dl_se, pitch_error_deg=pitch, runout_rel=math.radians(amp_deg),
                         runout_phase_deg=psi, runout_rel_se=math.radians(amp_se),
                         runout_phase_se_deg=math.degrees(psi_se), applied=bool(ist[K.APPLY_VALID]), _m2=m2)


def load_estimate_into_state(state: tuple, est: WheelEstimate, layout: WheelLayout) -> None:
    """Set the kernel accumulators from ``est`` (learning may continue from there)."""
    nt = layout.n_teeth
    for name in ("interval_error", "tooth_error_deg"):
        v = np.asarray(getattr(est, name), dtype=np.float64)
        if v.shape != (nt,) or not np.all(np.isfinite(v)):
            raise SignalError(f"WheelEstimate.{name} must be {nt} finite values, got shape {v.shape}")
    if est.revolutions < 1:
        raise SignalError("cannot load a wheel estimate learned from 0 revolutions")
    ist, fst, learn = state[0], state[1], state[10]
    learn[0] = est.interval_error
    learn[2] = est.tooth_error_deg
    a, b = est.runout_cos_sin_deg
    fst[K.AB_MEAN_A] = a
    fst[K.AB_MEAN_B] = b
    if len(est._m2) == 5:
        learn[1], learn[3] = est._m2[0], est._m2[1]
        fst[K.AB_M2_A], fst[K.AB_M2_B], fst[K.AB_C] = est._m2[2], est._m2[3], est._m2[4]
    else:
        learn[1] = 0.0
        learn[3] = 0.0
        fst[K.AB_M2_A] = fst[K.AB_M2_B] = fst[K.AB_C] = 0.0
    ist[K.N_LEARN] = est.revolutions
