"""Rotating inertia of the crank train from motored coast-downs (crank speed + calibrated pressure).

Energy balance of the rigid crank train over a motored cycle (PHYSICS_REFERENCES.md
section 10 in integrated form; integrating J(phi) omega domega/dphi + 1/2 J'(phi) omega^2 =
T_G - T_D over angle):

    1/2 J(phi) omega(phi)^2 = E_0 + W_G(phi) - T_D phi,
    J(phi) = J_rot + J_sc(phi),    W_G(phi) = int (p - p_cc) dV   (gas work on the piston),

with J_rot the constant rotating inertia (crankshaft, flywheel, generator rotor: the
unknown), J_sc(phi) the slider-crank part from the (assumed) masses
(:func:`monitor.dynamics.inertia.engine_inertia` without the crankshaft), T_D a drag
torque (friction + generator load) constant over the cycle and E_0 the cycle's energy
level. The integrated form needs no derivative of the measured speed. Each tooth interval
k gives one equation at its mid angle, omega_k = pitch / interval time.

Wheel pitch errors: a tooth interval of true angle pitch (1 + eps_k) reads
omega_true = omega_meas (1 + eps_k), so 1/2 J omega_true^2 = 1/2 J omega_meas^2 + J eps_k omega_meas^2.
The terms beta_k omega_meas^2 (beta_k = J eps_k, one per tooth interval, sum zero) are solved for
with the rest: they repeat every revolution, while the gas work differs between the
compression and the gas-exchange revolution, which is what separates J_rot from them. A
consequence: the 2nd-order slider-crank term repeats every revolution too and is largely
absorbed by beta, so J_rot hardly depends on the assumed piston/rod masses.

Everything is linear in (J_rot, beta, T_D per cycle, E_0 per cycle): ordinary least squares
(the *forward* estimate, omega^2 as regressor). Noise in the measured omega^2 biases a
forward estimate low (errors in variables); the *reverse* regression of 1/2 omega^2 on
W_G (1/J as coefficient) is biased the other way by equation error. Both are returned;
where they agree the estimate is well conditioned.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..dynamics.inertia import InertiaParams, engine_inertia
from ..engine.config import EngineConfig
from ..engine.geometry import Geometry, volume_array
from ..errors import MonitorError

__all__ = ["InertiaError", "InertiaFit", "gas_work_j", "fit_rotating_inertia"]

DEFAULT_CRANKCASE_PRESSURE_PA = 1.0e5


class InertiaError(MonitorError):
    """Data the inertia fit cannot use (what and why)."""


def gas_work_j(cfg: EngineConfig, crank_angle_deg, pressure_pa,
               crankcase_pressure_pa: float = DEFAULT_CRANKCASE_PRESSURE_PA) -> np.ndarray:
    """Cumulative gas work on the piston W(phi) = int (p - p_cc) dV [J] along samples (trapezoid in V).

    ``crank_angle_deg``: angle after the firing TDC at each sample (increasing, unwrapped).
    """
    a = np.asarray(crank_angle_deg, dtype=np.float64)
    p = np.asarray(pressure_pa, dtype=np.float64)
    if a.shape != p.shape or a.ndim != 1 or a.size < 2:
        raise InertiaError(f"angle and pressure must be matching 1-D arrays, got {a.shape} / {p.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(p))):
        raise InertiaError("angle or pressure contains non-finite values")
    vol = volume_array(np.radians(a), Geometry.from_config(cfg))
    dw = (0.5 * (p[1:] + p[:-1]) - crankcase_pressure_pa) * np.diff(vol)
    return np.concatenate([[0.0], np.cumsum(dw)])


@dataclass(frozen=True)
class InertiaFit:
    """``rotating_inertia_kgm2``: forward estimate of J_rot with its standard error;
    ``reverse_inertia_kgm2``: the reverse-regression estimate; ``drag_torque_nm``: T_D per
    cycle; ``pitch_error``: eps per regular tooth interval (its true angle is pitch (1 + eps),
    mean zero over the intervals used; sorted by tooth number); ``residual_rms_j``: forward
    residual; ``points``, ``cycles``; ``mean_speed_rpm``; ``speed_dip``: mean over cycles
    of (max - min) / mean of omega."""

    rotating_inertia_kgm2: float
    stderr_kgm2: float
    reverse_inertia_kgm2: float
    drag_torque_nm: np.ndarray
    pitch_error: np.ndarray
    residual_rms_j: float
    points: int
    cycles: int
    mean_speed_rpm: float
    speed_dip: float

    def to_json(self) -> dict:
        return {"rotating_inertia_kgm2": self.rotating_inertia_kgm2, "stderr_kgm2": self.stderr_kgm2,
                "reverse_inertia_kgm2": self.reverse_inertia_kgm2, "drag_torque_nm": self.drag_torque_nm.tolist(),
                "residual_rms_j": self.residual_rms_j, "points": self.points, "cycles": self.cycles,
                "mean_speed_rpm": self.mean_speed_rpm, "speed_dip": self.speed_dip}


def fit_rotating_inertia(cfg: EngineConfig, interval_angle_deg, interval_omega_rad_s, interval_tooth,
                         interval_cycle, sample_angle_deg, sample_pressure_pa, *,
                         crankcase_pressure_pa: float = DEFAULT_CRANKCASE_PRESSURE_PA,
                         mass_scale: float = 1.0, pitch_terms: bool = True) -> InertiaFit:
    """J_rot from motored cycles (see the module docstring).

    Per tooth interval: ``interval_angle_deg`` (mid angle after the firing TDC, unwrapped,
    same scale as ``sample_angle_deg``), ``interval_omega_rad_s``, ``interval_tooth`` (tooth
    index, for the pitch terms) and ``interval_cycle`` (cycle label, one drag torque and
    energy level each). Per pressure sample: ``sample_angle_deg`` (increasing) and the
    calibrated absolute ``sample_pressure_pa`` covering the intervals. ``mass_scale``
    scales the assumed slider-crank masses (sensitivity studies).
    """
    ang = np.asarray(interval_angle_deg, dtype=np.float64)
    om = np.asarray(interval_omega_rad_s, dtype=np.float64)
    tooth = np.asarray(interval_tooth, dtype=np.int64)
    cyc = np.asarray(interval_cycle, dtype=np.int64)
    n = ang.size
    if not (om.shape == tooth.shape == cyc.shape == (n,)) or n < 50:
        raise InertiaError(f"interval arrays must be 1-D of equal length >= 50, got {ang.shape}, {om.shape}, "
                           f"{tooth.shape}, {cyc.shape}")
    if not (np.all(np.isfinite(ang)) and np.all(np.isfinite(om)) and np.all(om > 0)):
        raise InertiaError("interval angles and speeds must be finite, speeds > 0")
    sa = np.asarray(sample_angle_deg, dtype=np.float64)
    if ang.min() < sa[0] or ang.max() > sa[-1]:
        raise InertiaError(f"intervals span {ang.min():.1f}..{ang.max():.1f} deg, pressure samples only "
                           f"{sa[0]:.1f}..{sa[-1]:.1f} deg")
    if not mass_scale >= 0:
        raise InertiaError(f"mass_scale must be >= 0, got {mass_scale}")
    work = np.interp(ang, sa, gas_work_j(cfg, sa, sample_pressure_pa, crankcase_pressure_pa))
    ip = InertiaParams.from_config(cfg)
    ip = dataclasses.replace(ip, crankshaft_kgm2=0.0, rotating_mass_kg=ip.rotating_mass_kg * mass_scale,
                             oscillating_mass_kg=ip.oscillating_mass_kg * mass_scale,
                             conrod_inertia_correction_kgm2=ip.conrod_inertia_correction_kgm2 * mass_scale)
    phi = np.radians(ang)
    j_sc = engine_inertia(ip, phi)[0]
    labels, cyc_idx = np.unique(cyc, return_inverse=True)
    nc = labels.size
    teeth, tooth_idx = np.unique(tooth, return_inverse=True)
    w2 = om * om
    cols = [0.5 * w2]
    for c in range(nc):
        m = cyc_idx == c
        cols.append(np.where(m, phi, 0.0))
        cols.append(np.where(m, -1.0, 0.0))
    n_beta = teeth.size - 1 if pitch_terms else 0
    for k in range(1, n_beta + 1):  # J eps_k omega^2 with sum eps = 0: eps_0 = -sum(eps_k)
        cols.append(((tooth_idx == k).astype(np.float64) - (tooth_idx == 0).astype(np.float64)) * w2)
    x = np.stack(cols, axis=1)
    y = work - 0.5 * j_sc * w2
    if n <= x.shape[1] + 5:
        raise InertiaError(f"{n} intervals for {x.shape[1]} unknowns")
    sol, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ sol
    dof = n - x.shape[1]
    xtx_inv = np.linalg.pinv(x.T @ x)
    stderr = float(math.sqrt(xtx_inv[0, 0] * float(r @ r) / dof))
    j_rot = float(sol[0])
    beta = sol[1 + 2 * nc:]
    # the columns carry beta omega^2 with beta = J eps (true interval = pitch (1 + eps))
    eps = np.concatenate([[-beta.sum()], beta]) / j_rot if n_beta else np.zeros(teeth.size)
    # reverse regression: 1/2 w^2 (J_rot + J_sc) ~ ... written as 1/2 w^2 = (W - T phi + E0)/J_rot
    #   - (J_sc / J_rot) 1/2 w^2 + eps_k wbar_c^2; the small J_sc/J_rot term is moved with the
    #   forward J_rot (it is nearly absorbed by the pitch terms anyway)
    wbar2 = np.array([np.mean(w2[cyc_idx == c]) for c in range(nc)])[cyc_idx]
    rc = [work]
    for c in range(nc):
        m = cyc_idx == c
        rc.append(np.where(m, phi, 0.0))
        rc.append(np.where(m, 1.0, 0.0))
    for k in range(1, n_beta + 1):
        rc.append(((tooth_idx == k).astype(np.float64) - (tooth_idx == 0).astype(np.float64)) * wbar2)
    yr = 0.5 * w2 * (1.0 + j_sc / j_rot) if j_rot > 0 else 0.5 * w2
    sr, *_ = np.linalg.lstsq(np.stack(rc, axis=1), yr, rcond=None)
    j_rev = float(1.0 / sr[0]) if sr[0] > 0 else float("nan")
    dips = []
    for c in range(nc):
        oc = om[cyc_idx == c]
        dips.append((oc.max() - oc.min()) / oc.mean())
    return InertiaFit(rotating_inertia_kgm2=j_rot, stderr_kgm2=stderr, reverse_inertia_kgm2=j_rev,
                      drag_torque_nm=sol[1:1 + 2 * nc:2].copy(), pitch_error=eps,
                      residual_rms_j=float(np.sqrt(np.mean(r * r))), points=int(n), cycles=int(nc),
                      mean_speed_rpm=float(np.mean(om) * 30.0 / math.pi), speed_dip=float(np.mean(dips)))
