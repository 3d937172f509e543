"""Gas flows through valves and the ring gap (Heywood app. C; crevice after Wannatong [U]).

* Valve flow: quasi-steady, one-dimensional isentropic compressible flow through an
  orifice with choking (Heywood, *ICE Fundamentals*, appendix C). Upstream stagnation
  state (p0, T0, gamma, R), downstream static pressure pT. The flow direction follows
  the pressure difference; the caller passes the upstream gas. For pressure ratios very
  close to one the square-root law has an infinite slope, which makes explicit
  integration ring; below ``LINEAR_DP_FRACTION`` of relative pressure difference the
  mass flow is continued linearly (same value and a finite slope at the joint).
* Valve lift: L(theta) = L_max sin^2(pi (theta - open) / (close - open)) between the
  opening and closing angles (a smooth C1 profile without ramps; an assumption,
  documented because the engine file gives only timing and maximum lift).
* Effective area: A_eff = C_D,max pi D L / sqrt(1 + (4 L / D)^2): the curtain area
  pi D L at small lift, saturating at the port area pi D^2 / 4 at large lift, times a
  constant discharge coefficient (``model.*_discharge_coeff_max``, default 0.7). This
  smooth curve stands in for measured C_D(L/D) data, which the engine file lacks.
* Ring gap blow-by (the Wannatong-type model reduced to one volume; Wannatong's text was not found):
  cylinder -> crankcase through the top ring end gap, same orifice law with C_D 0.7.
"""
from __future__ import annotations

import math

from numba import njit

LINEAR_DP_FRACTION = 2e-3


@njit(cache=True, nogil=True)
def _orifice_unit(p0: float, t0: float, pt: float, gamma: float, r: float) -> float:
    """Mass flux [kg/(s m^2)] for p0 >= pt (isentropic, with choking)."""
    pr = pt / p0
    pr_crit = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
    base = p0 / math.sqrt(r * t0)
    if pr <= pr_crit:
        return base * math.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))
    return base * pr ** (1.0 / gamma) * math.sqrt(2.0 * gamma / (gamma - 1.0) * (1.0 - pr ** ((gamma - 1.0) / gamma)))


@njit(cache=True, nogil=True)
def orifice_mass_flow_kg_s(area_m2: float, p_up_pa: float, t_up_k: float, p_down_pa: float, gamma: float,
                           r_j_kgk: float) -> float:
    """Mass flow [kg/s] from the upstream to the downstream side (p_up >= p_down assumed by the caller).

    Quasi-steady one-dimensional isentropic flow with choking:
    m = A p_0/sqrt(R T_0) (p_T/p_0)^(1/gamma) sqrt(2 gamma/(gamma-1) (1 - (p_T/p_0)^((gamma-1)/gamma)))
    above the critical pressure ratio, the choked value below it.

    Parameters
    ----------
    area_m2 : float
        Effective flow area (discharge coefficient included), in square metres.
    p_up_pa : float
        Upstream stagnation pressure, in pascals.
    t_up_k : float
        Upstream stagnation temperature, in kelvin.
    p_down_pa : float
        Downstream static pressure, in pascals.
    gamma : float
        Ratio of specific heats of the upstream gas (dimensionless).
    r_j_kgk : float
        Specific gas constant of the upstream gas, in joules per kilogram and kelvin.

    Returns
    -------
    float
        Mass flow, in kilograms per second; 0 for a non-positive area or p_up <= p_down.

    Notes
    -----
    Derived here: below a relative pressure difference of ``LINEAR_DP_FRACTION`` the flow
    is continued linearly to zero (same value at the joint, finite slope), because the
    square-root law has an infinite slope at a pressure ratio of one.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, appendix C.
    """
    if area_m2 <= 0.0 or p_up_pa <= p_down_pa:
        return 0.0
    dp_lin = LINEAR_DP_FRACTION * p_up_pa
    if p_up_pa - p_down_pa >= dp_lin:
        return area_m2 * _orifice_unit(p_up_pa, t_up_k, p_down_pa, gamma, r_j_kgk)
    # linear continuation through zero: value at the joint scaled by dp / dp_lin
    joint = _orifice_unit(p_up_pa, t_up_k, p_up_pa - dp_lin, gamma, r_j_kgk)
    return area_m2 * joint * (p_up_pa - p_down_pa) / dp_lin


@njit(cache=True, nogil=True)
def valve_lift_m(theta_deg: float, open_deg: float, close_deg: float, max_lift_m: float) -> float:
    """Lift at cycle angle ``theta_deg`` (any real; the profile repeats every 720 deg).

    L(theta) = L_max sin^2(pi (theta - open) / (close - open)) between opening and closing.

    Parameters
    ----------
    theta_deg : float
        Cycle angle, in crank-angle degrees (same reference as the valve events).
    open_deg : float
        Valve opening angle, in crank-angle degrees.
    close_deg : float
        Valve closing angle, in crank-angle degrees.
    max_lift_m : float
        Maximum lift, in metres.

    Returns
    -------
    float
        Valve lift, in metres.

    References
    ----------
    No external source: derived here (a smooth C1 profile without ramps, an assumption
    because the engine file gives only the valve timing and the maximum lift).
    """
    span = close_deg - open_deg
    x = (theta_deg - open_deg) % 720.0
    if x >= span:
        return 0.0
    s = math.sin(math.pi * x / span)
    return max_lift_m * s * s


@njit(cache=True, nogil=True)
def valve_effective_area_m2(lift_m: float, diameter_m: float, cd_max: float, n_valves: int) -> float:
    """Effective flow area of the valves, A = n C_D,max pi D L / sqrt(1 + (4 L / D)^2).

    The curtain area pi D L at small lift, saturating at the port area pi D^2 / 4 at
    large lift, times a constant discharge coefficient.

    Parameters
    ----------
    lift_m : float
        Valve lift, in metres.
    diameter_m : float
        Valve (seat) diameter, in metres.
    cd_max : float
        Discharge coefficient (dimensionless).
    n_valves : int
        Number of valves of this kind per cylinder.

    Returns
    -------
    float
        Effective flow area, in square metres (0 at zero lift).

    Notes
    -----
    Derived here: the smooth curve stands in for measured C_D(L/D) data, which the engine
    file lacks.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, app. C and ch. 6 (curtain area).
    """
    if lift_m <= 0.0:
        return 0.0
    curtain = math.pi * diameter_m * lift_m
    return n_valves * cd_max * curtain / math.sqrt(1.0 + (4.0 * lift_m / diameter_m) ** 2)


def choked_pressure_ratio(gamma: float) -> float:
    """Critical pressure ratio (2/(gamma+1))^(gamma/(gamma-1)) below which the flow chokes.

    Parameters
    ----------
    gamma : float
        Ratio of specific heats (dimensionless).

    Returns
    -------
    float
        Downstream-to-upstream pressure ratio at choking (dimensionless).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, appendix C.
    """
    return (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
