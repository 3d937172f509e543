"""Angle-dependent inertia of the crank train, J(phi) and dJ/dphi.

Model (the dynamically equivalent slider-crank used by
Hafner & Maass): every conrod is replaced by two point masses that keep its mass and its
centre of gravity,

    m_A = m_cr * l_B / l   at the crank pin (rotating),
    m_B = m_cr * l_A / l   at the piston pin (oscillating),

where l_A is the distance big-end centre to the rod's centre of gravity and l_B = l - l_A.
Two point masses reproduce the rod's kinetic energy only if the moment of inertia is
corrected by Delta J_cr = J_G - m_cr l_A l_B (usually slightly negative), acting with the
rod's angular velocity beta' omega. The kinetic energy of cylinder i is then
T_i = 1/2 J_i(phi_i) omega^2 with

    J_i(phi)  = m_A r^2 + m_osc s'(phi)^2 + Delta J_cr beta'(phi)^2,
    J_i'(phi) = 2 m_osc s' s'' + 2 Delta J_cr beta' beta'',

m_osc = m_piston + m_B (piston, pin and rings are in ``masses.piston_kg``), s' = ds/dphi
and beta' = dbeta/dphi of the exact slider-crank kinematics, phi_i = phi - phi_TDC,i the
angle after cylinder i's firing TDC. The engine inertia is

    J_E(phi) = J_crankshaft + sum_i J_i(phi - phi_TDC,i)

and the whole rigidly coupled train adds flywheel, connecting shaft and dynamometer:
J(phi) = J_E(phi) + J_FW + J_S + J_D (paper eq. 15; all inline cylinders share one axis).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..engine.config import EngineConfig
from ..engine.geometry import conrod_angle_d1, conrod_angle_d2, piston_accel_factor_m, piston_velocity_factor_m
from ..errors import MonitorError


@dataclass(frozen=True)
class InertiaParams:
    """Mass and inertia data of the crank train in SI units."""

    crank_radius_m: float
    conrod_m: float
    rotating_mass_kg: float  # m_A, per cylinder
    oscillating_mass_kg: float  # m_osc = m_piston + m_B, per cylinder
    conrod_inertia_correction_kgm2: float  # Delta J_cr = J_G - m_cr l_A l_B
    crankshaft_kgm2: float
    flywheel_kgm2: float
    shaft_kgm2: float
    dynamometer_kgm2: float
    firing_tdc_rad: tuple[float, ...]

    @classmethod
    def from_config(cls, cfg: EngineConfig) -> "InertiaParams":
        """Two-mass conrod split and the inertias of the train from an engine description.

        m_A = m_cr l_B / l (rotating), m_B = m_cr l_A / l (oscillating), Delta J_cr = J_G - m_cr l_A l_B.

        Parameters
        ----------
        cfg : EngineConfig
            The engine (geometry, ``masses``, ``inertia``, firing TDC angles).

        Returns
        -------
        InertiaParams
            Masses [kg], inertias [kg m^2] and firing offsets [rad].
        """
        e, m, j = cfg.engine, cfg.masses, cfg.inertia
        l = e.conrod_m
        l_a = m.conrod_cg_from_big_end_mm * 1e-3
        l_b = l - l_a
        m_a = m.conrod_kg * l_b / l
        m_b = m.conrod_kg * l_a / l
        return cls(
            crank_radius_m=e.crank_radius_m,
            conrod_m=l,
            rotating_mass_kg=m_a,
            oscillating_mass_kg=m.piston_kg + m_b,
            conrod_inertia_correction_kgm2=m.conrod_inertia_kgm2 - m.conrod_kg * l_a * l_b,
            crankshaft_kgm2=j.crankshaft,
            flywheel_kgm2=j.flywheel,
            shaft_kgm2=j.shaft,
            dynamometer_kgm2=j.dynamometer,
            firing_tdc_rad=tuple(math.radians(a) for a in e.firing_tdc_deg),
        )

    @property
    def driveline_kgm2(self) -> float:
        """Flywheel + connecting shaft + dynamometer (constant part outside the engine)."""
        return self.flywheel_kgm2 + self.shaft_kgm2 + self.dynamometer_kgm2

    @property
    def n_cylinders(self) -> int:
        """Number of cylinders (firing offsets)."""
        return len(self.firing_tdc_rad)

    def mean_engine_inertia_kgm2(self) -> float:
        """Cycle mean of J_E, exact for the two-mass model (Delta J_cr = 0 part) by quadrature."""
        phi = np.linspace(0.0, 4.0 * math.pi, 4096, endpoint=False)
        return float(engine_inertia(self, phi)[0].mean())


@njit(cache=True, nogil=True)
def _inertia_kernel(phi, offsets, r, l, m_rot, m_osc, dj, j_const, out_j, out_dj):
    """J and dJ/dphi on an array of crank angles [rad]; j_const is added to J."""
    n = phi.shape[0]
    for k in range(n):
        jk = j_const
        djk = 0.0
        for i in range(offsets.shape[0]):
            th = phi[k] - offsets[i]
            s1 = piston_velocity_factor_m(th, r, l)
            s2 = piston_accel_factor_m(th, r, l)
            b1 = conrod_angle_d1(th, r, l)
            b2 = conrod_angle_d2(th, r, l)
            jk += m_rot * r * r + m_osc * s1 * s1 + dj * b1 * b1
            djk += 2.0 * m_osc * s1 * s2 + 2.0 * dj * b1 * b2
        out_j[k] = jk
        out_dj[k] = djk


def _params(cfg_or_params: EngineConfig | InertiaParams) -> InertiaParams:
    if isinstance(cfg_or_params, InertiaParams):
        return cfg_or_params
    if isinstance(cfg_or_params, EngineConfig):
        return InertiaParams.from_config(cfg_or_params)
    raise TypeError(f"expected an EngineConfig or InertiaParams, got {type(cfg_or_params).__name__}")


def _inertia(p: InertiaParams, crank_angle_rad, j_const: float) -> tuple[np.ndarray, np.ndarray]:
    phi = np.atleast_1d(np.asarray(crank_angle_rad, dtype=np.float64))
    if phi.ndim != 1:
        phi = phi.ravel()
    if not np.all(np.isfinite(phi)):
        raise MonitorError("crank_angle_rad must be finite")
    out_j = np.empty_like(phi)
    out_dj = np.empty_like(phi)
    _inertia_kernel(phi, np.asarray(p.firing_tdc_rad, dtype=np.float64), p.crank_radius_m, p.conrod_m,
                    p.rotating_mass_kg, p.oscillating_mass_kg, p.conrod_inertia_correction_kgm2,
                    j_const, out_j, out_dj)
    return out_j, out_dj


def engine_inertia(cfg_or_params: EngineConfig | InertiaParams, crank_angle_rad) -> tuple[np.ndarray, np.ndarray]:
    """Engine inertia J_E(phi) [kg m^2] and dJ_E/dphi [kg m^2/rad] (crankshaft + all cylinders).

    ``crank_angle_rad``: crank angle(s), 0 = cylinder 1 firing TDC.

    J_i(phi) = m_A r^2 + m_osc s'(phi)^2 + Delta J_cr beta'(phi)^2 per cylinder,
    J_i' = 2 m_osc s' s'' + 2 Delta J_cr beta' beta''.

    Parameters
    ----------
    cfg_or_params : EngineConfig or InertiaParams
        The engine, or its prepared inertia data.
    crank_angle_rad : float or array_like
        Crank angle(s), in radians (flattened to 1-D).

    Returns
    -------
    tuple of numpy.ndarray
        J_E(phi) in kilogram square metres and dJ_E/dphi in kilogram square metres per
        radian.

    Notes
    -----
    [U] Hafner & Maass are the named source of the dynamically equivalent model, but which
    volume of the series was not confirmed. The kinematics and the two-mass identity with
    the inertia correction Delta J_cr = J_G - m_cr l_A l_B were verified symbolically.

    References
    ----------
    .. [1] K. E. Hafner, H. Maass, "Die Verbrennungskraftmaschine, Neue Folge", Springer,
           1984/1985 (dynamically equivalent crank train).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P, eq. 15.
    """
    p = _params(cfg_or_params)
    return _inertia(p, crank_angle_rad, p.crankshaft_kgm2)


def total_inertia(cfg_or_params: EngineConfig | InertiaParams, crank_angle_rad) -> tuple[np.ndarray, np.ndarray]:
    """J(phi) = J_E(phi) + J_flywheel + J_shaft + J_dynamometer and dJ/dphi, rigid coupling.

    Parameters
    ----------
    cfg_or_params : EngineConfig or InertiaParams
        The engine, or its prepared inertia data.
    crank_angle_rad : float or array_like
        Crank angle(s), 0 = cylinder 1 firing TDC, in radians.

    Returns
    -------
    tuple of numpy.ndarray
        J(phi) in kilogram square metres and dJ/dphi in kilogram square metres per radian.

    Notes
    -----
    [U] Hafner & Maass are the named source of the dynamically equivalent model, but which
    volume of the series was not confirmed. The kinematics and the two-mass identity with
    the inertia correction Delta J_cr = J_G - m_cr l_A l_B were verified symbolically.

    References
    ----------
    .. [1] K. E. Hafner, H. Maass, "Die Verbrennungskraftmaschine, Neue Folge", Springer,
           1984/1985 (dynamically equivalent crank train).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P, eq. 15.
    """
    p = _params(cfg_or_params)
    return _inertia(p, crank_angle_rad, p.crankshaft_kgm2 + p.driveline_kgm2)
