"""Combustion: Wiebe mass fraction burned and start-value correlations.

* Wiebe (paper eq. 10; Wiebe 1962, see Heywood ch. 9): x_b = 1 - exp(-a y^(m+1)),
  y = (theta - theta_SOC) / duration, frozen at y = 1. With a = 6.908 the function
  reaches 99.9 % at the end of the combustion duration.
* Bonatesta form factor (paper eq. 11, after Bonatesta, Waters & Shayler 2010):
  m = 3.46 c_m^-0.225 (1 + sqrt(ignition advance))^0.35 (1 - k_RG x_RG) - 1.
  The paper prints k_RG = 128, which makes m negative for any realistic residual
  fraction (x_RG = 0.05 gives m ~ -22). We read the residual term as x_RG in per cent
  times 0.0128, i.e. k_RG = 1.28 with x_RG as a mass fraction (the most plausible reading,
  unconfirmed: the original text was not found); it stays a parameter (``model.bonatesta_residual_coeff``).
  ``c_m`` is the mean piston speed in m/s.
* Lindstrom duration (paper eq. 12, after Lindstrom et al., SAE 2005-01-2106):
  duration = 23.7529 (3.51e-4 n + 5.71 - m) deg, n in rpm. The lean/rich correction
  is ours (the original was not available): the duration is scaled by the ratio of
  laminar burning velocities S_L(phi=1)/S_L(phi) to the power 0.5, with the
  Metghalchi-Keck iso-octane fit S_L = B_m + B_phi (phi - phi_m)^2 (B_m = 26.32 cm/s,
  B_phi = -84.72 cm/s, phi_m = 1.13; Heywood eq. 9.52, table 9.3). The square root is
  the usual turbulent-flame scaling S_T ~ S_L^0.5 (assumption, documented here).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..errors import MonitorError

WIEBE_A_DEFAULT = 6.908


class ModelInputError(MonitorError):
    """An operating point or model option outside the range the cycle model and its
    correlations hold for (the message names the value and the range)."""


@njit(cache=True, nogil=True)
def wiebe_mfb(theta_deg: float, soc_deg: float, duration_deg: float, form_factor: float, wiebe_a: float) -> float:
    """Mass fraction burned at crank angle ``theta_deg`` (same reference as ``soc_deg``).

    x_b = 1 - exp(-a y^(m+1)), y = (theta - theta_SOC) / duration, 0 before SOC and frozen at
    y = 1.

    Parameters
    ----------
    theta_deg : float
        Crank angle, in degrees.
    soc_deg : float
        Start of combustion, in crank-angle degrees (same reference as ``theta_deg``).
    duration_deg : float
        Combustion duration from start to end, in crank-angle degrees.
    form_factor : float
        Wiebe form factor m (dimensionless).
    wiebe_a : float
        Wiebe efficiency parameter a (dimensionless); 6.908 gives 99.9 % burned at the end
        of the duration.

    Returns
    -------
    float
        Mass fraction burned x_b in [0, 1 - exp(-a)] (dimensionless).

    References
    ----------
    .. [1] I. I. Wiebe (Vibe), 1962, the Wiebe burn law, as given in Heywood 1988, ch. 9.
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P (the Wiebe law as used there).
    """
    if theta_deg <= soc_deg:
        return 0.0
    y = (theta_deg - soc_deg) / duration_deg
    if y >= 1.0:
        y = 1.0
    return 1.0 - math.exp(-wiebe_a * y ** (form_factor + 1.0))


@njit(cache=True, nogil=True)
def wiebe_rate_per_deg(theta_deg: float, soc_deg: float, duration_deg: float, form_factor: float,
                       wiebe_a: float) -> float:
    """d x_b / d theta [1/deg]; zero before SOC and after SOC + duration.

    dx_b/dtheta = a (m + 1) / duration y^m exp(-a y^(m+1)).

    Parameters
    ----------
    theta_deg : float
        Crank angle, in degrees.
    soc_deg : float
        Start of combustion, in crank-angle degrees (same reference as ``theta_deg``).
    duration_deg : float
        Combustion duration from start to end, in crank-angle degrees.
    form_factor : float
        Wiebe form factor m (dimensionless).
    wiebe_a : float
        Wiebe efficiency parameter a (dimensionless); 6.908 gives 99.9 % burned at the end
        of the duration.

    Returns
    -------
    float
        Burn rate, in fraction of the charge per crank-angle degree.

    References
    ----------
    .. [1] I. I. Wiebe (Vibe), 1962, the Wiebe burn law, as given in Heywood 1988, ch. 9.
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P (the Wiebe law as used there).
    """
    return wiebe_mfb_rate(theta_deg, soc_deg, duration_deg, form_factor, wiebe_a)[1]


@njit(cache=True, nogil=True)
def wiebe_mfb_rate(theta_deg: float, soc_deg: float, duration_deg: float, form_factor: float,
                   wiebe_a: float) -> tuple[float, float]:
    """Mass fraction burned and its rate together (one power, one exponential), as the cycle
    model's right-hand side needs them at every step; zero before SOC, frozen at y = 1 after
    SOC + duration (as :func:`wiebe_mfb`).

    x_b = 1 - exp(-a y^(m+1)), dx_b/dtheta = a (m + 1) / duration y^m exp(-a y^(m+1)).

    Parameters
    ----------
    theta_deg : float
        Crank angle, in degrees.
    soc_deg : float
        Start of combustion, in crank-angle degrees (same reference as ``theta_deg``).
    duration_deg : float
        Combustion duration from start to end, in crank-angle degrees.
    form_factor : float
        Wiebe form factor m (dimensionless).
    wiebe_a : float
        Wiebe efficiency parameter a (dimensionless).

    Returns
    -------
    tuple of float
        (x_b (dimensionless), burn rate in fraction of the charge per crank-angle degree);
        (0, 0) before SOC, (1 - exp(-a), 0) from SOC + duration on.

    References
    ----------
    .. [1] I. I. Wiebe (Vibe), 1962, the Wiebe burn law, as given in Heywood 1988, ch. 9.
    """
    if theta_deg <= soc_deg:
        return 0.0, 0.0
    y = (theta_deg - soc_deg) / duration_deg
    if y >= 1.0:
        return 1.0 - math.exp(-wiebe_a), 0.0
    ym = y**form_factor
    e = math.exp(-wiebe_a * ym * y)
    return 1.0 - e, wiebe_a * (form_factor + 1.0) / duration_deg * ym * e


def wiebe_mfb_array(theta_deg: np.ndarray, soc_deg: float, duration_deg: float, form_factor: float,
                    wiebe_a: float = WIEBE_A_DEFAULT) -> np.ndarray:
    """Mass fraction burned of the Wiebe law on an array of crank angles.

    Parameters
    ----------
    theta_deg : numpy.ndarray
        Crank angles, in degrees (same reference as ``soc_deg``).
    soc_deg : float
        Start of combustion, in crank-angle degrees (same reference as ``theta_deg``).
    duration_deg : float
        Combustion duration from start to end, in crank-angle degrees.
    form_factor : float
        Wiebe form factor m (dimensionless).
    wiebe_a : float, optional
        Wiebe efficiency parameter a, default 6.908 (dimensionless); 6.908 gives 99.9 % burned at the end
        of the duration.

    Returns
    -------
    numpy.ndarray
        x_b = 1 - exp(-a y^(m+1)) with y clipped to [0, 1], same shape as ``theta_deg``
        (dimensionless).

    References
    ----------
    .. [1] I. I. Wiebe (Vibe), 1962, the Wiebe burn law, as given in Heywood 1988, ch. 9.
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P (the Wiebe law as used there).
    """
    y = np.clip((np.asarray(theta_deg, dtype=float) - soc_deg) / duration_deg, 0.0, 1.0)
    return 1.0 - np.exp(-wiebe_a * y ** (form_factor + 1.0))


def burn_angle_deg(fraction: float, soc_deg: float, duration_deg: float, form_factor: float,
                   wiebe_a: float = WIEBE_A_DEFAULT) -> float:
    """Crank angle at which the Wiebe function reaches ``fraction`` (e.g. 0.5 -> MFB50).

    theta_X = theta_SOC + duration (-ln(1 - X) / a)^(1/(m+1)).

    Parameters
    ----------
    fraction : float
        Mass fraction burned X, in (0, 1 - exp(-a)) (dimensionless).
    soc_deg : float
        Start of combustion, in crank-angle degrees (same reference as ``theta_deg``).
    duration_deg : float
        Combustion duration from start to end, in crank-angle degrees.
    form_factor : float
        Wiebe form factor m (dimensionless).
    wiebe_a : float, optional
        Wiebe efficiency parameter a (dimensionless); 6.908 gives 99.9 % burned at the end
        of the duration.

    Returns
    -------
    float
        Crank angle of X burned, in degrees (reference of ``soc_deg``).

    Raises
    ------
    ValueError
        If ``fraction`` is outside the range the Wiebe function reaches.

    References
    ----------
    .. [1] I. I. Wiebe (Vibe), 1962, the Wiebe burn law, as given in Heywood 1988, ch. 9.
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P (the Wiebe law as used there).
    """
    if not 0.0 < fraction < 1.0 - math.exp(-wiebe_a):
        raise ModelInputError(f"fraction must be in (0, {1 - math.exp(-wiebe_a):.4f}), got {fraction}")
    return soc_deg + duration_deg * (-math.log(1.0 - fraction) / wiebe_a) ** (1.0 / (form_factor + 1.0))


def bonatesta_form_factor(mean_piston_speed_m_s: float, ignition_deg_btdc: float, residual_fraction: float,
                          residual_coeff: float = 1.28) -> float:
    """Wiebe form factor start value (paper eq. 11 with the corrected residual term, see module doc).

    m = 3.46 c_m^-0.225 (1 + sqrt(theta_ign))^0.35 (1 - k_RG x_RG) - 1.

    Parameters
    ----------
    mean_piston_speed_m_s : float
        Mean piston speed c_m, in metres per second (> 0).
    ignition_deg_btdc : float
        Ignition advance, in crank-angle degrees before TDC (>= 0).
    residual_fraction : float
        Residual-gas mass fraction x_RG, in [0, 0.5) (dimensionless).
    residual_coeff : float, optional
        Coefficient k_RG of the residual term (dimensionless), default 1.28.

    Returns
    -------
    float
        Wiebe form factor m (dimensionless).

    Raises
    ------
    ValueError
        For a non-positive piston speed, a negative advance or a residual fraction out of
        range.

    Notes
    -----
    [U] The original text of the correlation was not found. The paper prints k_RG = 128,
    which gives m < -17 for any realistic residual fraction; 1.28 with x_RG as a fraction
    (equivalently 0.0128 with x_RG in per cent) gives m of about 2 to 3.6 and is the most
    plausible reading, not confirmed. Reading c_m as the mean piston speed (not the
    compression ratio) is an inference from the paper's notation. Validity range unknown.

    References
    ----------
    .. [1] F. Bonatesta, B. Waters, P. J. Shayler, "Burn angles and form factors for Wiebe
           function fits to mass fraction burned curves of a spark ignition engine with
           variable valve timing", Int. J. Engine Research 11(2), 2010, pp. 177-186.
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P, eq. 11.
    """
    if mean_piston_speed_m_s <= 0:
        raise ModelInputError(f"mean piston speed must be > 0 m/s, got {mean_piston_speed_m_s}")
    if ignition_deg_btdc < 0:
        raise ModelInputError(f"ignition advance must be >= 0 deg BTDC for this correlation, got {ignition_deg_btdc}")
    if not 0.0 <= residual_fraction < 0.5:
        raise ModelInputError(f"residual fraction must be in [0, 0.5), got {residual_fraction}")
    return (3.46 * mean_piston_speed_m_s**-0.225 * (1.0 + math.sqrt(ignition_deg_btdc)) ** 0.35
            * (1.0 - residual_coeff * residual_fraction) - 1.0)


def laminar_speed_ratio(lambda_: float) -> float:
    """S_L(lambda) / S_L(lambda = 1), Metghalchi-Keck iso-octane fit (Heywood eq. 9.52).

    S_L = B_m + B_phi (phi - phi_m)^2 with B_m = 26.32 cm/s, B_phi = -84.72 cm/s,
    phi_m = 1.13 and phi = 1 / lambda; below 1 cm/s (outside the fit's flammability range)
    S_L is held at 1 cm/s.

    Parameters
    ----------
    lambda_ : float
        Air-fuel equivalence ratio lambda, in [0.5, 2.0] (dimensionless).

    Returns
    -------
    float
        Ratio of the laminar burning velocities (dimensionless).

    Raises
    ------
    ValueError
        If ``lambda_`` is outside [0.5, 2.0].

    References
    ----------
    .. [1] M. Metghalchi, J. C. Keck, laminar burning velocity fit, as given in Heywood 1988,
           eq. 9.52 and table 9.3.
    """
    if not 0.5 <= lambda_ <= 2.0:
        raise ModelInputError(f"lambda must be in [0.5, 2.0], got {lambda_}")
    b_m, b_phi, phi_m = 26.32, -84.72, 1.13

    def s_l(phi: float) -> float:
        return b_m + b_phi * (phi - phi_m) ** 2

    s = s_l(1.0 / lambda_)
    if s <= 1.0:  # outside the flammability range of the fit
        s = 1.0
    return s / s_l(1.0)


def wiebe_start_values(speed_rpm: float, mean_piston_speed_m_s: float, ignition_deg_btdc: float,
                       residual_fraction: float, lambda_: float, residual_coeff: float,
                       form_factor: float | None = None, duration_deg: float | None = None) -> tuple[float, float]:
    """Wiebe form factor and duration from the correlations where they are not given: m from
    :func:`bonatesta_form_factor` (ignition advance clipped at 0), then the duration from
    :func:`lindstrom_duration_deg` with that m.

    Parameters
    ----------
    speed_rpm : float
        Engine speed, in revolutions per minute.
    mean_piston_speed_m_s : float
        Mean piston speed, in m/s.
    ignition_deg_btdc : float
        Ignition advance, in crank-angle degrees before TDC.
    residual_fraction : float
        Residual gas mass fraction (dimensionless).
    lambda_ : float
        Air-fuel equivalence ratio (dimensionless).
    residual_coeff : float
        The Bonatesta residual coefficient (``model.bonatesta_residual_coeff``).
    form_factor, duration_deg : float or None, optional
        Given values (None: from the correlation).

    Returns
    -------
    tuple of float
        (form factor m (dimensionless), duration in crank-angle degrees).

    References
    ----------
    .. [1] F. Bonatesta, B. Waters, P. J. Shayler, "Burn angles and form factors for Wiebe
           function fits to mass fraction burned curves of a spark ignition engine with a
           variable valve timing strategy", Int. J. Engine Res. 11, 2010.
    .. [2] F. Lindström et al., SAE 2005-01-2106, 2005.
    """
    m = form_factor if form_factor is not None else bonatesta_form_factor(
        mean_piston_speed_m_s, max(ignition_deg_btdc, 0.0), residual_fraction, residual_coeff)
    d = duration_deg if duration_deg is not None else lindstrom_duration_deg(speed_rpm, m, lambda_)
    return m, d


def lindstrom_duration_deg(speed_rpm: float, form_factor: float, lambda_: float = 1.0) -> float:
    """Combustion duration start value [deg] (paper eq. 12 with our lean/rich correction).

    duration = 23.7529 (3.51e-4 n + 5.71 - m) / sqrt(S_L(lambda) / S_L(1)).

    Parameters
    ----------
    speed_rpm : float
        Engine speed n, in revolutions per minute (> 0).
    form_factor : float
        Wiebe form factor m (dimensionless), e.g. from :func:`bonatesta_form_factor`.
    lambda_ : float, optional
        Air-fuel equivalence ratio (dimensionless), default 1.

    Returns
    -------
    float
        Combustion duration, in crank-angle degrees.

    Raises
    ------
    ValueError
        For a non-positive speed or when the correlation gives 5 deg or less.

    Notes
    -----
    [U] The original paper was not found, so the coefficients (as printed in the method
    paper) are unconfirmed; they give 60-150 deg, plausible for 0 to 99.9 % burned. The
    lean/rich factor is derived here: the duration scales with (S_L(1)/S_L(lambda))^0.5
    (turbulent flame speed taken proportional to S_L^0.5, an assumption) with the
    Metghalchi-Keck fit.

    References
    ----------
    .. [1] F. Lindström, H.-E. Ångström, G. Kalghatgi, C. E. Möller, "An Empirical SI
           Combustion Model Using Laminar Burning Velocity Correlations", SAE 2005-01-2106,
           2005.
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P, eq. 12.
    .. [3] M. Metghalchi, J. C. Keck, laminar burning velocity fit, as given in Heywood 1988,
           eq. 9.52 and table 9.3.
    """
    if speed_rpm <= 0:
        raise ModelInputError(f"speed must be > 0 rpm, got {speed_rpm}")
    base = 23.7529 * (3.51e-4 * speed_rpm + 5.71 - form_factor)
    if base <= 5.0:
        raise ModelInputError(f"Lindstrom correlation gives a non-physical duration ({base:.1f} deg) for m={form_factor}")
    return base / math.sqrt(laminar_speed_ratio(lambda_))
