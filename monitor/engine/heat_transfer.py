"""In-cylinder wall heat transfer coefficients (Woschni 1967, Chang et al. 2004).

* Woschni (SAE 670931, 1967), used for gas exchange, in Pa units:
  h = 0.0130 B^-0.2 p^0.8 T^-0.53 w^0.8, w = C1 c_m + C2 (V_h T_1 / (p_1 V_1)) (p - p_mot),
  C1 = 6.18 (gas exchange) or 2.28 (high-pressure part), C2 = 3.24e-3 m/(s K) during
  combustion and expansion, 0 otherwise (no swirl: c_u = 0).
* Chang et al. (SAE 2004-01-2996), the revised Woschni the paper uses for the closed
  part (paper eq. 14): bore replaced by the instantaneous chamber height L = V / A_p,
  temperature exponent -0.73, combustion term reduced to C2/6. The constant is
  ``chang_scale`` x 0.0130. The paper prints 0.0130 (scale 1); the two public
  implementations that cite Chang use a factor 3.4 (0.0442 in Pa units), which gives
  Woschni-level coefficients. We default to 3.4 (``model.chang_scale``) because with 1
  the closed-cycle heat loss would be about a third of any established correlation; the
  fitted CF_alpha_w absorbs whatever remains. The chamber height is capped at the bore,
  as in those implementations.

Both return the coefficient in W/(m^2 K); the caller multiplies by CF_alpha_w.
"""
from __future__ import annotations


from numba import njit

WOSCHNI_CONST_PA = 0.0130
WOSCHNI_C1_GAS_EXCHANGE = 6.18
WOSCHNI_C1_HIGH_PRESSURE = 2.28
WOSCHNI_C2_SI = 3.24e-3


@njit(cache=True, nogil=True)
def woschni_htc_w_m2k(bore_m: float, pressure_pa: float, temperature_k: float, mean_piston_speed_m_s: float,
                      c1: float, c2_m_sk: float, displacement_m3: float, t_ref_k: float, p_ref_pa: float,
                      v_ref_m3: float, p_motored_pa: float) -> float:
    """Woschni 1967 coefficient [W/(m^2 K)] with the combustion term C2 (pass 0 outside combustion).

    h = 0.0130 B^-0.2 p^0.8 T^-0.53 w^0.8 (Pa units), w = C1 c_m + C2 V_h T_1/(p_1 V_1) (p - p_mot);
    the combustion term is used only for p > p_mot and w is floored at 1e-6 m/s.

    Parameters
    ----------
    bore_m : float
        Cylinder bore B, in metres.
    pressure_pa : float
        Cylinder pressure, in pascals.
    temperature_k : float
        Bulk (mass-averaged) gas temperature, in kelvin.
    mean_piston_speed_m_s : float
        Mean piston speed c_m, in metres per second.
    c1 : float
        Woschni C1 (dimensionless): 6.18 for gas exchange, 2.28 for compression,
        combustion and expansion (no swirl).
    c2_m_sk : float
        Woschni C2, in metres per second and kelvin: 3.24e-3 during combustion and
        expansion (SI and DI), 0 otherwise.
    displacement_m3 : float
        Swept volume of the cylinder V_h, in cubic metres.
    t_ref_k : float
        Temperature at the reference state (intake valve closing), in kelvin.
    p_ref_pa : float
        Pressure at the reference state, in pascals.
    v_ref_m3 : float
        Volume at the reference state, in cubic metres.
    p_motored_pa : float
        Motored pressure at the same crank angle, in pascals.

    Returns
    -------
    float
        Heat-transfer coefficient, in watts per square metre and kelvin.

    Notes
    -----
    Constants confirmed in public implementations. 130 in bar units equals 0.0130 in Pa
    units exactly (130 x (1e-5)^0.8).

    References
    ----------
    .. [1] G. Woschni, "A Universally Applicable Equation for the Instantaneous Heat Transfer
           Coefficient in the Internal Combustion Engine", SAE 670931, 1967.
    .. [2] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 12.
    """
    w = c1 * mean_piston_speed_m_s
    if c2_m_sk != 0.0:
        dp = pressure_pa - p_motored_pa
        if dp > 0.0:
            w += c2_m_sk * displacement_m3 * t_ref_k / (p_ref_pa * v_ref_m3) * dp
    if w < 1e-6:
        w = 1e-6
    return WOSCHNI_CONST_PA * bore_m**-0.2 * pressure_pa**0.8 * temperature_k**-0.53 * w**0.8


@njit(cache=True, nogil=True)
def chang_htc_w_m2k(chamber_height_m: float, bore_m: float, pressure_pa: float, temperature_k: float,
                    mean_piston_speed_m_s: float, combustion: bool, displacement_m3: float, t_ref_k: float,
                    p_ref_pa: float, v_ref_m3: float, p_motored_pa: float, chang_scale: float) -> float:
    """Chang et al. 2004 coefficient [W/(m^2 K)] (closed cycle).

    h = s_C 0.0130 L^-0.2 p^0.8 T^-0.73 v^0.8, v = 2.28 c_m + (C2/6) V_h T_1/(p_1 V_1) (p - p_mot),
    C2 = 3.24e-3 m/(s K), L = instantaneous chamber height capped at the bore.

    Parameters
    ----------
    chamber_height_m : float
        Instantaneous chamber height L = V / A_p, in metres.
    bore_m : float
        Cylinder bore, in metres (cap on L).
    pressure_pa : float
        Cylinder pressure, in pascals.
    temperature_k : float
        Bulk gas temperature, in kelvin.
    mean_piston_speed_m_s : float
        Mean piston speed, in metres per second.
    combustion : bool
        Whether the combustion term is active.
    displacement_m3 : float
        Swept volume of the cylinder V_h, in cubic metres.
    t_ref_k : float
        Temperature at the reference state (intake valve closing), in kelvin.
    p_ref_pa : float
        Pressure at the reference state, in pascals.
    v_ref_m3 : float
        Volume at the reference state, in cubic metres.
    p_motored_pa : float
        Motored pressure at the same crank angle, in pascals.
    chang_scale : float
        Scale s_C on the Woschni constant (dimensionless); 3.4 in the public
        implementations, 1 as printed in the method paper.

    Returns
    -------
    float
        Heat-transfer coefficient, in watts per square metre and kelvin.

    Notes
    -----
    [U] The structure (chamber height, T^-0.73, C2/6) is confirmed; the constant is not.
    Two public implementations that cite SAE 2004-01-2996 use 3.4 x the Woschni constant
    (0.0442 in Pa units); the method paper prints 0.0130, about 3.4 times lower. The cap of
    L at the bore follows those implementations, not Chang. The correlation was derived for
    the closed cycle of an HCCI engine.

    References
    ----------
    .. [1] J. Chang, O. Güralp, Z. Filipi, D. Assanis, T.-W. Kuo, P. Najt, R. Rask, "New Heat
           Transfer Correlation for an HCCI Engine Derived from Measurements of Instantaneous
           Surface Heat Flux", SAE 2004-01-2996, 2004.
    .. [2] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P, eq. 14.
    """
    w = WOSCHNI_C1_HIGH_PRESSURE * mean_piston_speed_m_s
    if combustion:
        dp = pressure_pa - p_motored_pa
        if dp > 0.0:
            w += WOSCHNI_C2_SI / 6.0 * displacement_m3 * t_ref_k / (p_ref_pa * v_ref_m3) * dp
    if w < 1e-6:
        w = 1e-6
    length = min(chamber_height_m, bore_m)
    return (chang_scale * WOSCHNI_CONST_PA * length**-0.2 * pressure_pa**0.8 * temperature_k**-0.73
            * w**0.8)


def woschni_bar_form(bore_m: float, pressure_bar: float, temperature_k: float, w_m_s: float) -> float:
    """The original bar-unit form 130 B^-0.2 p_bar^0.8 T^-0.53 w^0.8 (for cross-checks).

    Parameters
    ----------
    bore_m : float
        Cylinder bore, in metres.
    pressure_bar : float
        Cylinder pressure, in bar.
    temperature_k : float
        Gas temperature, in kelvin.
    w_m_s : float
        Characteristic gas velocity w, in metres per second.

    Returns
    -------
    float
        Heat-transfer coefficient, in watts per square metre and kelvin.

    References
    ----------
    .. [1] G. Woschni, "A Universally Applicable Equation for the Instantaneous Heat Transfer
           Coefficient in the Internal Combustion Engine", SAE 670931, 1967.
    """
    return 130.0 * bore_m**-0.2 * pressure_bar**0.8 * temperature_k**-0.53 * w_m_s**0.8


