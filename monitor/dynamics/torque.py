"""Phasing of per-cylinder pressure traces and the gas torque on the crankshaft.

Each cylinder delivers ``pressure_pa`` on its own grid ``angle_atdc_deg`` = 0, h, ..., 720 - h
(0 = its firing TDC; the cylinder model uses h = 1 deg). Cylinder i fires at crank angle
``engine.firing_tdc_deg[i]`` (crank angle 0 = cylinder 1 firing TDC), so on the common
crank-angle grid its pressure is p_i(phi) = trace_i((phi - phi_TDC,i) mod 720).

Gas torque (from the virtual work of the gas force
F = (p - p_cc) A_p on the piston moving with ds/dphi):

    T_G,i(phi) = (p_i(phi) - p_cc) * A_p * s'(phi - phi_TDC,i).

The inertia torque of the oscillating masses is NOT added here: it is contained in the
angle-dependent inertia J(phi) and the 1/2 J'(phi) omega^2 term of the equation of motion.
"""
from __future__ import annotations

import math

import numpy as np

from ..engine.config import EngineConfig
from ..errors import MonitorError

DEFAULT_CRANKCASE_PRESSURE_PA = 1.0e5


class PressureTraceError(MonitorError):
    """Pressure traces that cannot be used (wrong shape, non-finite or non-positive values)."""


def as_pressure_array(cfg: EngineConfig, pressures_pa) -> np.ndarray:
    """Validate per-cylinder traces (array (n_cyl, N) or a list of N-arrays) -> float64 (n_cyl, N).

    Parameters
    ----------
    cfg : EngineConfig
        The engine (cylinder count, firing TDC angles, geometry).
    pressures_pa : array_like or list of array_like
        One pressure trace per cylinder, in pascals, each on its own 720 deg grid
        (at least 72 samples).

    Returns
    -------
    numpy.ndarray
        C-contiguous float64 array (n_cyl, N), in pascals.

    Raises
    ------
    PressureTraceError
        For a wrong shape, a non-finite or a non-positive pressure.

    References
    ----------
    No formula: input validation only.
    """
    n_cyl = cfg.engine.cylinders
    if isinstance(pressures_pa, (list, tuple)):
        rows = [np.asarray(p, dtype=np.float64) for p in pressures_pa]
        lengths = {r.shape for r in rows}
        if len(lengths) > 1:
            raise PressureTraceError(f"pressure traces have different shapes: {sorted(lengths)}")
        arr = np.vstack(rows) if rows else np.empty((0, 0))
    else:
        arr = np.asarray(pressures_pa, dtype=np.float64)
    if arr.ndim != 2:
        raise PressureTraceError(f"pressures_pa must be (n_cyl, N), got shape {arr.shape}")
    if arr.shape[0] != n_cyl:
        raise PressureTraceError(f"need one pressure trace per cylinder ({n_cyl}), got {arr.shape[0]}")
    n = arr.shape[1]
    if n < 72:
        raise PressureTraceError(f"a pressure trace needs at least 72 samples per 720 deg, got {n}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise PressureTraceError(f"pressure of cylinder {bad[0] + 1} at sample {bad[1]} is not finite")
    if np.any(arr <= 0.0):
        bad = np.argwhere(arr <= 0.0)[0]
        raise PressureTraceError(
            f"pressure of cylinder {bad[0] + 1} at sample {bad[1]} is {arr[bad[0], bad[1]]} Pa (must be > 0)")
    return np.ascontiguousarray(arr)


def phase_to_crank_angle(cfg: EngineConfig, pressures_pa) -> np.ndarray:
    """Per-cylinder pressure (n_cyl, N) re-sampled on the common crank-angle grid 0, h, ..., 720 - h.

    An offset that is a whole number of samples is an exact shift; otherwise the trace is
    interpolated linearly and periodically between its samples.

    Parameters
    ----------
    cfg : EngineConfig
        The engine (cylinder count, firing TDC angles, geometry).
    pressures_pa : array_like or list of array_like
        One trace per cylinder on its own grid (0 = its firing TDC), in pascals.

    Returns
    -------
    numpy.ndarray
        p_i(phi) = trace_i((phi - phi_TDC,i) mod 720) on the crank-angle grid (0 = cylinder 1
        firing TDC), shape (n_cyl, N), in pascals.

    References
    ----------
    No external source: the phasing follows from the firing order (derived here).
    """
    arr = as_pressure_array(cfg, pressures_pa)
    n = arr.shape[1]
    step = 720.0 / n
    out = np.empty_like(arr)
    grid = np.arange(n) * step
    for i, off in enumerate(cfg.engine.firing_tdc_deg):
        shift = off / step
        k = round(shift)
        if abs(shift - k) < 1e-9:
            out[i] = np.roll(arr[i], k)
        else:
            local = np.mod(grid - off, 720.0) / step  # fractional sample index in the own trace
            j = np.floor(local).astype(np.int64) % n
            f = local - np.floor(local)
            out[i] = (1.0 - f) * arr[i][j] + f * arr[i][(j + 1) % n]
    return out


def local_angles_rad(cfg: EngineConfig, crank_angle_rad: np.ndarray) -> np.ndarray:
    """(n_cyl, len) angle after each cylinder's firing TDC, in rad (not wrapped).

    Parameters
    ----------
    cfg : EngineConfig
        The engine (cylinder count, firing TDC angles, geometry).
    crank_angle_rad : numpy.ndarray
        Crank angles, 0 = cylinder 1 firing TDC, in radians.

    Returns
    -------
    numpy.ndarray
        phi - phi_TDC,i for every cylinder i, shape (n_cyl, len), in radians.

    References
    ----------
    No formula: the definition of the cylinder's own angle.
    """
    phi = np.asarray(crank_angle_rad, dtype=np.float64)
    offs = np.radians(np.asarray(cfg.engine.firing_tdc_deg, dtype=np.float64))
    return phi[None, :] - offs[:, None]


def gas_torque_per_cylinder(cfg: EngineConfig, crank_pressures_pa: np.ndarray,
                            crankcase_pressure_pa: float = DEFAULT_CRANKCASE_PRESSURE_PA) -> np.ndarray:
    """T_G,i [N m], shape (n_cyl, N), from pressures already on the crank-angle grid.

    T_G,i(phi) = (p_i(phi) - p_cc) A_p s'(phi - phi_TDC,i), the virtual work of the gas force
    on the piston (the oscillating-mass inertia torque is in J(phi), not here).

    Parameters
    ----------
    cfg : EngineConfig
        The engine (cylinder count, firing TDC angles, geometry).
    crank_pressures_pa : numpy.ndarray
        Cylinder pressures on the crank-angle grid 0, 720/N, ..., shape (n_cyl, N), in
        pascals.
    crankcase_pressure_pa : float, optional
        Crankcase pressure p_cc, in pascals (>= 0); default 1e5.

    Returns
    -------
    numpy.ndarray
        Gas torque of each cylinder on the crankshaft, in newton metres, shape (n_cyl, N).

    Raises
    ------
    PressureTraceError
        For a wrong shape.
    ValueError
        For a bad crankcase pressure.

    References
    ----------
    .. [1] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    .. [2] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank kinematics).
    """
    p = np.asarray(crank_pressures_pa, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] != cfg.engine.cylinders:
        raise PressureTraceError(f"crank_pressures_pa must be (n_cyl, N), got shape {p.shape}")
    if not math.isfinite(crankcase_pressure_pa) or crankcase_pressure_pa < 0:
        raise PressureTraceError(f"crankcase_pressure_pa must be finite and >= 0, got {crankcase_pressure_pa}")
    n = p.shape[1]
    phi = np.arange(n) * (4.0 * math.pi / n)
    th = local_angles_rad(cfg, phi)
    e = cfg.engine
    r, l = e.crank_radius_m, e.conrod_m
    lam = r / l
    sn, cs = np.sin(th), np.cos(th)
    ds = r * (sn + lam * sn * cs / np.sqrt(1.0 - lam**2 * sn**2))
    return (p - crankcase_pressure_pa) * e.piston_area_m2 * ds


def gas_torque(cfg: EngineConfig, pressures_pa,
               crankcase_pressure_pa: float = DEFAULT_CRANKCASE_PRESSURE_PA) -> np.ndarray:
    """Total gas torque [N m] on the crank-angle grid from per-cylinder traces on their own grids.

    Parameters
    ----------
    cfg : EngineConfig
        The engine (cylinder count, firing TDC angles, geometry).
    pressures_pa : array_like or list of array_like
        One trace per cylinder on its own grid (0 = its firing TDC), in pascals.
    crankcase_pressure_pa : float, optional
        Crankcase pressure, in pascals; default 1e5.

    Returns
    -------
    numpy.ndarray
        Sum of the cylinders' gas torques, in newton metres, length N.

    References
    ----------
    .. [1] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P.
    .. [2] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank kinematics).
    """
    return gas_torque_per_cylinder(cfg, phase_to_crank_angle(cfg, pressures_pa), crankcase_pressure_pa).sum(axis=0)
