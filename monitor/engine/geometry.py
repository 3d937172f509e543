"""Slider-crank kinematics of one cylinder (centred piston pin).

Angles are measured from the cylinder's own firing TDC, in radians unless a name says
``_deg``. The formulas are the exact slider-crank relations (Heywood, *Internal
Combustion Engine Fundamentals*, ch. 2; derivatives checked symbolically):

    s(phi)  = r (1 - cos phi) + l (1 - sqrt(1 - lam^2 sin^2 phi)),   lam = r / l
    V(phi)  = V_c + A_p s(phi)

with the derivatives s', s'' with respect to crank angle and the conrod angle
beta = asin(lam sin phi) with beta', beta''. All functions are numba-compiled and accept
scalars; ``*_array`` helpers vectorise over numpy arrays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .config import EngineConfig


@dataclass(frozen=True)
class Geometry:
    """Cylinder geometry in SI units."""

    bore_m: float
    crank_radius_m: float
    conrod_m: float
    compression_ratio: float

    @classmethod
    def from_config(cls, cfg: EngineConfig, compression_ratio: float | None = None) -> "Geometry":
        """Geometry of one cylinder from an engine description.

        Parameters
        ----------
        cfg : EngineConfig
            The engine; bore, crank radius, conrod length and compression ratio come from
            ``cfg.engine``.
        compression_ratio : float or None, optional
            Overrides ``cfg.engine.compression_ratio`` (dimensionless) when given.

        Returns
        -------
        Geometry
            The cylinder geometry in SI units.
        """
        e = cfg.engine
        return cls(e.bore_m, e.crank_radius_m, e.conrod_m, compression_ratio or e.compression_ratio)

    @property
    def stroke_m(self) -> float:
        """Stroke S = 2 r, in metres."""
        return 2.0 * self.crank_radius_m

    @property
    def piston_area_m2(self) -> float:
        """Piston crown area A_p = pi B^2 / 4, in square metres."""
        return math.pi * 0.25 * self.bore_m**2

    @property
    def displacement_m3(self) -> float:
        """Swept volume of one cylinder V_h = A_p S, in cubic metres."""
        return self.piston_area_m2 * self.stroke_m

    @property
    def clearance_volume_m3(self) -> float:
        """Clearance volume V_c = V_h / (epsilon - 1), in cubic metres (epsilon = compression ratio)."""
        return self.displacement_m3 / (self.compression_ratio - 1.0)

    @property
    def lam(self) -> float:
        """Crank-radius to conrod-length ratio lambda = r / l (dimensionless)."""
        return self.crank_radius_m / self.conrod_m

    def mean_piston_speed_m_s(self, speed_rpm: float) -> float:
        """Mean piston speed c_m = 2 S n / 60.

        Parameters
        ----------
        speed_rpm : float
            Crankshaft speed, in revolutions per minute.

        Returns
        -------
        float
            Mean piston speed, in metres per second.

        References
        ----------
        .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
               1988, ch. 2 (mean piston speed).
        """
        return 2.0 * self.stroke_m * speed_rpm / 60.0

    def as_array(self) -> np.ndarray:
        """[bore, r, l, V_c, A_p] for numba kernels.

        Returns
        -------
        numpy.ndarray
            Bore [m], crank radius [m], conrod length [m], clearance volume [m^3] and piston
            area [m^2], in this order.
        """
        return np.array(
            [self.bore_m, self.crank_radius_m, self.conrod_m, self.clearance_volume_m3, self.piston_area_m2]
        )


@njit(cache=True, nogil=True)
def piston_position_m(phi_rad: float, r: float, l: float) -> float:
    """Piston displacement from TDC, s(phi).

    s(phi) = r (1 - cos phi) + l (1 - sqrt(1 - lambda^2 sin^2 phi)), lambda = r / l, for a
    centred piston pin.

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.

    Returns
    -------
    float
        Distance of the piston pin below its TDC position, in metres.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    lam = r / l
    sn = math.sin(phi_rad)
    return r * (1.0 - math.cos(phi_rad)) + l * (1.0 - math.sqrt(1.0 - lam * lam * sn * sn))


@njit(cache=True, nogil=True)
def piston_velocity_factor_m(phi_rad: float, r: float, l: float) -> float:
    """ds/dphi [m/rad]; piston speed = ds/dphi * omega.

    s'(phi) = r (sin phi + lambda sin phi cos phi / sqrt(1 - lambda^2 sin^2 phi)).

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.

    Returns
    -------
    float
        Derivative of the piston displacement with respect to crank angle, in metres per
        radian.

    Notes
    -----
    The derivative is exact (checked symbolically).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    lam = r / l
    sn = math.sin(phi_rad)
    cs = math.cos(phi_rad)
    return r * (sn + lam * sn * cs / math.sqrt(1.0 - lam * lam * sn * sn))


@njit(cache=True, nogil=True)
def piston_accel_factor_m(phi_rad: float, r: float, l: float) -> float:
    """d2s/dphi2 [m/rad^2]; piston acceleration = s'' omega^2 + s' domega/dt.

    s''(phi) = r (cos phi + lambda (cos 2 phi + lambda^2 sin^4 phi) / (1 - lambda^2 sin^2 phi)^1.5).

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.

    Returns
    -------
    float
        Second derivative of the piston displacement with respect to crank angle, in metres
        per radian squared.

    Notes
    -----
    The derivative is exact (checked symbolically).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    lam = r / l
    sn = math.sin(phi_rad)
    q = 1.0 - lam * lam * sn * sn
    return r * (math.cos(phi_rad) + lam * (math.cos(2.0 * phi_rad) + lam * lam * sn * sn * sn * sn) / (q * math.sqrt(q)))


@njit(cache=True, nogil=True)
def conrod_angle_rad(phi_rad: float, r: float, l: float) -> float:
    """Conrod angle beta = asin(lambda sin phi) to the cylinder axis.

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.

    Returns
    -------
    float
        Angle of the connecting rod to the cylinder axis, in radians.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    return math.asin(r / l * math.sin(phi_rad))


@njit(cache=True, nogil=True)
def conrod_angle_d1(phi_rad: float, r: float, l: float) -> float:
    """d beta / d phi.

    beta' = lambda cos phi / sqrt(1 - lambda^2 sin^2 phi).

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.

    Returns
    -------
    float
        Derivative of the conrod angle with respect to crank angle (radians per radian,
        dimensionless).

    Notes
    -----
    The derivative is exact (checked symbolically).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    lam = r / l
    sn = math.sin(phi_rad)
    return lam * math.cos(phi_rad) / math.sqrt(1.0 - lam * lam * sn * sn)


@njit(cache=True, nogil=True)
def conrod_angle_d2(phi_rad: float, r: float, l: float) -> float:
    """d2 beta / d phi2.

    beta'' = -lambda (1 - lambda^2) sin phi / (1 - lambda^2 sin^2 phi)^1.5.

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.

    Returns
    -------
    float
        Second derivative of the conrod angle with respect to crank angle, in radians per
        radian squared (1/rad).

    Notes
    -----
    The derivative is exact (checked symbolically).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    lam = r / l
    sn = math.sin(phi_rad)
    q = 1.0 - lam * lam * sn * sn
    return -lam * (1.0 - lam * lam) * sn / (q * math.sqrt(q))


@njit(cache=True, nogil=True)
def volume_m3(phi_rad: float, r: float, l: float, v_c: float, a_p: float) -> float:
    """Cylinder volume V(phi) = V_c + A_p s(phi).

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.
    v_c : float
        Clearance volume, in cubic metres.
    a_p : float
        Piston area, in square metres.

    Returns
    -------
    float
        Cylinder volume, in cubic metres.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    return v_c + a_p * piston_position_m(phi_rad, r, l)


@njit(cache=True, nogil=True)
def dvolume_dphi_m3(phi_rad: float, r: float, l: float, a_p: float) -> float:
    """Volume rate dV/dphi = A_p ds/dphi.

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.
    a_p : float
        Piston area, in square metres.

    Returns
    -------
    float
        Derivative of the cylinder volume with respect to crank angle, in cubic metres per
        radian.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    return a_p * piston_velocity_factor_m(phi_rad, r, l)


@njit(cache=True, nogil=True)
def chamber_height_m(phi_rad: float, r: float, l: float, v_c: float, a_p: float) -> float:
    """Instantaneous combustion-chamber height V / A_p (flat chamber), Chang's length scale.

    L(phi) = V_c / A_p + s(phi), the length that replaces the bore in the Chang et al.
    heat-transfer correlation.

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    r : float
        Crank radius (half the stroke), in metres.
    l : float
        Connecting-rod length between the big-end and small-end centres, in metres.
    v_c : float
        Clearance volume, in cubic metres.
    a_p : float
        Piston area, in square metres.

    Returns
    -------
    float
        Chamber height, in metres.

    References
    ----------
    .. [1] J. Chang, O. Güralp, Z. Filipi, D. Assanis, T.-W. Kuo, P. Najt, R. Rask, "New Heat
           Transfer Correlation for an HCCI Engine Derived from Measurements of Instantaneous
           Surface Heat Flux", SAE 2004-01-2996, 2004.
    .. [2] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    """
    return v_c / a_p + piston_position_m(phi_rad, r, l)


@njit(cache=True, nogil=True)
def wall_areas_m2(phi_rad: float, bore: float, r: float, l: float, v_c: float, a_p: float) -> tuple:
    """(piston, liner, head) heat-transfer areas; flat piston and head, liner = pi B (h_c + s).

    Parameters
    ----------
    phi_rad : float
        Crank angle after the cylinder's firing TDC, in radians.
    bore : float
        Cylinder bore, in metres.
    r : float
        Crank radius, in metres.
    l : float
        Conrod length, in metres.
    v_c : float
        Clearance volume, in cubic metres.
    a_p : float
        Piston area, in square metres.

    Returns
    -------
    tuple of float
        Piston, liner and head areas, in square metres. Piston and head are taken as flat
        (A_p each); the liner area is pi B (h_c + s(phi)), h_c = V_c / A_p.

    Notes
    -----
    Flat piston crown and head are a simplification (no area factor for a shaped crown or
    roof).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 and 12 (heat-transfer areas).
    """
    h = chamber_height_m(phi_rad, r, l, v_c, a_p)
    return a_p, math.pi * bore * h, a_p


def volume_array(phi_rad: np.ndarray, geom: Geometry) -> np.ndarray:
    """Cylinder volume [m^3] on an array of angles [rad].

    Parameters
    ----------
    phi_rad : numpy.ndarray
        Crank angles after the cylinder's firing TDC, in radians.
    geom : Geometry
        Cylinder geometry.

    Returns
    -------
    numpy.ndarray
        V(phi) = V_c + A_p s(phi), in cubic metres, same shape as ``phi_rad``.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank geometry).
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    """
    phi = np.asarray(phi_rad, dtype=float)
    r, l = geom.crank_radius_m, geom.conrod_m
    s = r * (1 - np.cos(phi)) + l * (1 - np.sqrt(1 - (r / l) ** 2 * np.sin(phi) ** 2))
    return geom.clearance_volume_m3 + geom.piston_area_m2 * s


