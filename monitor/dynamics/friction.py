"""Angle-resolved mechanical friction torque T_F(phi, omega), by group, and a mean-value alternative.

All torques are referred to the crankshaft and are dissipative (>= 0 for omega > 0): a
force F that opposes a sliding speed v = c(phi) omega costs the power F |v|, so the
equivalent crank torque is F |c(phi)|. Each group carries a scale factor
(``cfg.friction.<group>_scale``, overridable per call). The friction data that the engine
file does not give are documented defaults in :class:`monitor.engine.config.FrictionTable`.
The source tags [M] (standard literature from memory), [V] (verified by calculation) and
[U] (uncertain constants) mark how well each part is sourced; the project's own choices
are marked "(choice)".

Groups
------
ring
    After Taraza / Rezeka-Henein [M, U]. Ring j (width w_j) presses on the
    liner with p_j = p_e,j + g_j (p - p_cc)^+ : the elastic pressure p_e = 2 F_t/(B w) and
    the gas pressure behind the ring, g = 1 for the top ring, ``second_ring_gas_fraction``
    for further compression rings, 0 for the oil ring. With the duty parameter
    S = mu |U| / (p_j w_j) the Stribeck-type friction coefficient is
    f = C_h sqrt(S) + f_b exp(-S / S_t): the hydrodynamic branch of a parabolic ring face
    (friction per unit circumference C_h sqrt(mu U p w)) plus a boundary part that takes
    over near the dead centres and under high gas load. F_j = f pi B w_j p_j.
skirt
    Hydrodynamic shear plus side thrust [M] with an inclined-pad film (choice).
    Side force N = F_ax tan(beta), F_ax = (p - p_cc) A_p - m_osc s'' omega^2 (gas and
    inertia). The thrust face floats on the film of an optimally inclined plane slider,
    h_N = L_sk sqrt(6 K mu |U| b_sk / |N|), K = 0.0267 (Reynolds solution for the inclined
    pad, maximum load coefficient), limited by the radial clearance c; the opposite face
    sees 2c - h. Couette shear mu |U| A_face (1/h + 1/(2c - h)) plus boundary friction
    f_b |N| (1 - h / h_mix)^+ once the film is thinner than ``skirt_mixed_film_um``.
bearing
    Crank main and big-end journal bearings, Ocvirk short bearing [V]:
    W(eps) = mu U L^3/(4 c^2) eps/(1-eps^2)^2 sqrt(pi^2 (1-eps^2) + 16 eps^2) is solved
    quasi-statically for eps with W = |F(phi)| (squeeze and rotating-load effects are
    neglected), then T_f = 2 pi mu omega_rel R^3 L/(c sqrt(1-eps^2)) + (eps c/2) W sin(psi),
    tan(psi) = pi sqrt(1-eps^2)/(4 eps), plus boundary friction f_b W R (1 - h_min/h_mix)^+
    when the minimum film c (1 - eps) is thinner than ``bearing_mixed_film_um`` (choice).
    Big end: omega_rel = omega (1 + beta'), load = conrod force F_ax (-1, tan beta) plus the
    centrifugal force of the rotating rod mass m_A r omega^2; its torque is referred to the
    crank by the power ratio omega_rel/omega. Mains: the throw force (big-end force minus
    the counterweight share ``counterweight_fraction`` of m_A r omega^2) is shared half and
    half by the two neighbouring mains (when there are n_cyl + 1 mains, cylinders numbered
    along the crankshaft; otherwise the sum of |throw forces| is shared evenly). Inline
    cylinders, forces in the cylinder-axis frame, angular acceleration neglected in the loads.
valvetrain
    Cam-tappet contact after Teodorescu et al. [M, U], direct-acting flat
    tappet, one lobe per valve. Lift profile: see :class:`CamLobe` (opens and closes at the
    ``cfg.valves`` angles with the given maximum lift, convex for the flat follower).
    Load W = F_0 + k L + m_v L'' omega_c^2 (spring preload and rate, valve-train inertia;
    zero on the base circle and when the follower would lift off). Line contact with
    radius R = r_b + L + L'': Hertz half-width b = sqrt(8 w' R/(pi E')), Dowson-Higginson
    film h_min = 2.65 R U^0.70 G^0.54 W^-0.13 with the entrainment speed
    U_e = omega_c |r_b + L + 2 L''|/2; viscous shear with Barus viscosity mu0 exp(alpha p_mean)
    limited by the Eyring stress, tau = tau_E asinh(mu U_s/(h_c tau_E)) (h_c = 4/3 h_min,
    at most 0.1 p_mean; choice), sliding speed U_s = omega_c (r_b + L); boundary part
    f_b W_a with the Greenwood-Tripp asperity load W_a (F_5/2 fit 4.4086e-5 (4 - Lambda)^6.804,
    eta beta sigma = 0.04, sigma/beta = 1e-3; typical values, [M]). Cam torque F_f (r_b + L),
    referred to the crank x 1/2. Cam bearings, guides, seals and the timing drive are not
    modelled.
aux
    Auxiliaries (oil and water pump, alternator) as T = a + b omega (choice).

Defaults (``FrictionTable``; none measured on the reference engine)
-------------------------------------------------------------------
Geometry, oil (Vogel fit of an SAE 10W-40: 13.7 cSt at 100 degC), ring tensions, bearing
sizes and clearances, valve springs and cam base radius are typical passenger-car values.
Three defaults were set for plausible group shares at 3000 rpm WOT (about 1.1 bar FMEP
in total: piston group ~45 %, bearings ~25 %, auxiliaries ~20 %, cam-tappet ~6 %): the ring
coefficient C_h = 8 (flooded parabolic-ring theory gives order 1; starved, twisted rings
on a distorted liner run thinner films), the skirt's hot running clearance 12 um and the
auxiliary torque 1.5 N m + 0.004 N m s/rad. The cam-tappet share is low because cam
bearings, valve guides, seals and the timing drive are not modelled. Chen-Flynn with its
usual constants gives ~1.3 bar for the same cycle. Treat every group scale as a fit
parameter.

Mean-value alternative: Chen & Flynn [C form, U constants],
FMEP = A + B p_max + C c_m + D c_m^2 [bar] with the mean peak pressure in bar and the mean
piston speed c_m = 2 S n / 60, as a constant torque FMEP V_h,tot / (4 pi).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..engine.config import EngineConfig, EngineConfigError
from .inertia import InertiaParams
from ..errors import MonitorError

GROUPS: tuple[str, ...] = ("ring", "skirt", "bearing", "valvetrain", "aux")
N_GROUPS = len(GROUPS)

# inclined plane slider at its optimum inclination (h_in/h_out = 2.2): W = K 6 mu U L^2 b / h^2
INCLINED_PAD_LOAD_COEFF = 0.0267
# steel on steel: 2/E' = 2 (1 - 0.3^2) / 210 GPa
REDUCED_MODULUS_PA = 210.0e9 / (1.0 - 0.3**2)
# Greenwood-Tripp roughness parameters and the usual fit of the F_5/2 integral
GT_ETA_BETA_SIGMA = 0.04
GT_SIGMA_OVER_BETA = 1.0e-3
GT_F52_A = 4.4086e-5
GT_F52_Z = 6.804
EHL_LIMITING_SHEAR_COEFF = 0.1
# W_a = GT_LOAD_COEFF_PA * A * F_5/2(Lambda): (16 sqrt(2)/15) pi (eta beta sigma)^2 sqrt(sigma/beta) E'
GT_LOAD_COEFF_PA = (16.0 * math.sqrt(2.0) / 15.0) * math.pi * GT_ETA_BETA_SIGMA**2 * math.sqrt(GT_SIGMA_OVER_BETA) \
    * REDUCED_MODULUS_PA
# cam profile shape: fraction of the half event with positive acceleration, and of the
# blend from it to the constant nose deceleration (see CamLobe)
CAM_FLANK_FRACTION = 0.2
CAM_BLEND_FRACTION = 0.1


class FrictionModelError(MonitorError):
    """Friction data or options that the friction models cannot use."""


def vogel_viscosity_pa_s(temperature_c: float, a_pa_s: float, b_c: float, c_c: float) -> float:
    """Vogel equation mu = A exp(B/(T + C)), T in degC [M].

    Parameters
    ----------
    temperature_c : float
        Oil temperature, in degrees Celsius.
    a_pa_s : float
        Vogel coefficient A, in pascal seconds.
    b_c : float
        Vogel coefficient B, in degrees Celsius (kelvin).
    c_c : float
        Vogel coefficient C, in degrees Celsius; T + C must be > 0.

    Returns
    -------
    float
        Dynamic viscosity, in pascal seconds.

    Raises
    ------
    FrictionModelError
        If T + C <= 0.

    Notes
    -----
    The coefficients depend on the oil grade; the defaults of the engine file are a fit of
    an SAE 10W-40 (13.7 cSt at 100 degC), not a measurement on the reference engine.

    References
    ----------
    .. [1] H. Vogel, "Das Temperaturabhängigkeitsgesetz der Viskosität von Flüssigkeiten",
           Physikalische Zeitschrift 22, 1921 (citation from memory).
    """
    if not temperature_c + c_c > 0.0:
        raise FrictionModelError(
            f"Vogel viscosity needs T + C > 0, got T = {temperature_c} degC, C = {c_c} degC")
    return a_pa_s * math.exp(b_c / (temperature_c + c_c))


# --------------------------------------------------------------------------------------
# Ocvirk short bearing: W(eps), closed forms and the inverse eps(W) by table
# --------------------------------------------------------------------------------------

def ocvirk_load_factor(eps: float) -> float:
    """W c^2/(mu omega R L^3) * 4 = eps/(1-eps^2)^2 sqrt(pi^2 (1-eps^2) + 16 eps^2).

    Parameters
    ----------
    eps : float
        Eccentricity ratio e / c, in [0, 1) (dimensionless).

    Returns
    -------
    float
        Dimensionless load capacity of the short bearing.

    Raises
    ------
    ValueError
        If ``eps`` is outside [0, 1).

    Notes
    -----
    The closed forms were verified by numerical integration of the short-bearing pressure
    and cross-checked with a published table (eps = 0.5: W c^2/(mu Omega R L^3) = 0.750381,
    psi = 53.68 deg). The citation of Ocvirk's report is from memory, not re-read.

    References
    ----------
    .. [1] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
           1952.
    """
    if not 0.0 <= eps < 1.0:
        raise FrictionModelError(f"eccentricity ratio must be in [0, 1), got {eps}")
    z = (1.0 - eps) * (1.0 + eps)
    return eps / (z * z) * math.sqrt(math.pi**2 * z + 16.0 * eps * eps)


def ocvirk_load_n(eps: float, mu_pa_s: float, omega_rel_rad_s: float, radius_m: float, length_m: float,
                  clearance_m: float) -> float:
    """Load capacity W [N] of the short bearing at eccentricity ratio eps (Ocvirk).

    W = mu U L^3 / (4 c^2) eps/(1-eps^2)^2 sqrt(pi^2 (1-eps^2) + 16 eps^2), U = omega_rel R.

    Parameters
    ----------
    eps : float
        Eccentricity ratio, in [0, 1) (dimensionless).
    mu_pa_s : float
        Dynamic oil viscosity, in pascal seconds.
    omega_rel_rad_s : float
        Speed of the journal relative to the bearing, in radians per second.
    radius_m : float
        Journal radius R, in metres.
    length_m : float
        Bearing length L, in metres.
    clearance_m : float
        Radial clearance c, in metres.

    Returns
    -------
    float
        Load capacity, in newtons.

    Notes
    -----
    The closed forms were verified by numerical integration of the short-bearing pressure
    and cross-checked with a published table (eps = 0.5: W c^2/(mu Omega R L^3) = 0.750381,
    psi = 53.68 deg). The citation of Ocvirk's report is from memory, not re-read.

    References
    ----------
    .. [1] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
           1952.
    """
    return (mu_pa_s * omega_rel_rad_s * radius_m * length_m**3 / (4.0 * clearance_m**2)) * ocvirk_load_factor(eps)


def ocvirk_attitude_angle_rad(eps: float) -> float:
    """tan(psi) = pi sqrt(1 - eps^2)/(4 eps).

    Parameters
    ----------
    eps : float
        Eccentricity ratio, in [0, 1) (dimensionless).

    Returns
    -------
    float
        Attitude angle psi between load line and line of centres, in radians.

    References
    ----------
    .. [1] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
           1952.
    """
    return math.atan2(math.pi * math.sqrt((1.0 - eps) * (1.0 + eps)), 4.0 * eps)


def _build_ocvirk_table(x0: float = -30.0, x1: float = 46.0, dx: float = 0.02) -> np.ndarray:
    """Functions of x = ln(tau), tau = W / (mu U L^3 / 4c^2) the dimensionless load, with d/dx.

    Rows: x; q = ln(1 - eps^2), dq; r = ln(pi eps / tau), dr; g1 = 1/sqrt(1 - eps^2), dg1;
    g2 = eps sin(psi), dg2; w = 1 - eps, dw. eps(tau) is solved by bisection in w = 1 - eps on
    a log scale (so 1 - eps^2 keeps full precision near eps = 1) and polished by Newton
    steps in eps where eps is small. Cubic Hermite interpolation of these rows is accurate
    to about 1e-10 (dx = 0.02).
    """
    x = np.arange(x0, x1 + 0.5 * dx, dx)
    lo = np.full_like(x, -80.0)  # ln w
    hi = np.zeros_like(x)

    def lnf(lnw):
        w = np.exp(lnw)
        eps = 1.0 - w
        z = w * (2.0 - w)
        return np.log(np.maximum(eps, 1e-300)) - 2.0 * np.log(z) + 0.5 * np.log(np.pi**2 * z + 16.0 * eps**2)

    for _ in range(200):  # ln f decreases with w
        mid = 0.5 * (lo + hi)
        big = lnf(mid) > x
        lo = np.where(big, mid, lo)
        hi = np.where(big, hi, mid)
    w = np.exp(0.5 * (lo + hi))
    eps = 1.0 - w
    z = w * (2.0 - w)
    small = eps < 0.5
    e = np.where(small, np.maximum(eps, np.exp(x) / np.pi * 0.5), eps)
    for _ in range(8):
        zz = (1.0 - e) * (1.0 + e)
        f = np.log(e) - 2.0 * np.log(zz) + 0.5 * np.log(np.pi**2 * zz + 16.0 * e * e)
        d = 1.0 / e + 4.0 * e / zz + (16.0 - np.pi**2) * e / (np.pi**2 * zz + 16.0 * e * e)
        e = np.where(small, e - (f - x) / d, e)
    eps = np.where(small, e, eps)
    w = np.where(small, 1.0 - eps, w)
    z = np.where(small, (1.0 - eps) * (1.0 + eps), z)
    dd = np.pi**2 * z + 16.0 * eps**2
    dxde = 1.0 / eps + 4.0 * eps / z + (16.0 - np.pi**2) * eps / dd
    dedx = 1.0 / dxde
    q = np.log(z)
    dq = (-2.0 * eps / z) * dedx
    r = np.log(np.pi * eps) - x
    dr = dedx / eps - 1.0
    g1 = 1.0 / np.sqrt(z)
    dg1 = eps * z**-1.5 * dedx
    g2 = np.pi * eps * np.sqrt(z) / np.sqrt(dd)
    dg2 = g2 * (1.0 / eps - eps / z - (16.0 - np.pi**2) * eps / dd) * dedx
    dw = -dedx
    return np.ascontiguousarray(np.vstack([x, q, dq, r, dr, g1, dg1, g2, dg2, w, dw]).T)


OCVIRK_X0 = -30.0
OCVIRK_X1 = 46.0
OCVIRK_DX = 0.02
OCVIRK_TABLE = _build_ocvirk_table(OCVIRK_X0, OCVIRK_X1, OCVIRK_DX)
OCVIRK_INV_DX = 1.0 / OCVIRK_DX
OCVIRK_N = OCVIRK_TABLE.shape[0]
T_X, T_Q, T_DQ, T_R, T_DR, T_G1, T_DG1, T_G2, T_DG2, T_W, T_DW = range(11)


@njit(cache=True, nogil=True)
def _hermite(tab, row, drow, x):
    x0 = tab[0, 0]
    dx = tab[1, 0] - x0
    n = tab.shape[0]
    u = (x - x0) / dx
    k = int(math.floor(u))
    if k < 0:
        k = 0
    if k > n - 2:
        k = n - 2
    t = u - k
    t2 = t * t
    t3 = t2 * t
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * tab[k, row] + (t3 - 2.0 * t2 + t) * dx * tab[k, drow]
            + (-2.0 * t3 + 3.0 * t2) * tab[k + 1, row] + (t3 - t2) * dx * tab[k + 1, drow])


@njit(cache=True, nogil=True)
def _ocvirk_eps(tau, tab):
    """(eps, 1 - eps^2) for the dimensionless load tau >= 0."""
    if tau <= 0.0:
        return 0.0, 1.0
    x = math.log(tau)
    n = tab.shape[0]
    x0 = tab[0, 0]
    x1 = tab[n - 1, 0]
    if x <= x0:
        eps = tau / math.pi
        return eps, (1.0 - eps) * (1.0 + eps)
    if x >= x1:  # asymptote 1 - eps^2 ~ 2/sqrt(tau), joined to the table end
        z = math.exp(tab[n - 1, T_Q] - 0.5 * (x - x1))
        return math.sqrt(1.0 - z), z
    if x < 0.0:
        eps = tau / math.pi * math.exp(_hermite(tab, T_R, T_DR, x))
        return eps, (1.0 - eps) * (1.0 + eps)
    z = math.exp(_hermite(tab, T_Q, T_DQ, x))
    return math.sqrt(1.0 - z), z


def ocvirk_eccentricity(load_n: float, mu_pa_s: float, omega_rel_rad_s: float, radius_m: float, length_m: float,
                        clearance_m: float) -> float:
    """Eccentricity ratio eps with W(eps) = load_n (quasi-static short bearing).

    Inverts the Ocvirk load capacity with a Hermite table in ln(tau) of the dimensionless
    load (accurate to about 1e-10), with the asymptotes outside the table.

    Parameters
    ----------
    load_n : float
        Bearing load, in newtons (>= 0).
    mu_pa_s : float
        Dynamic oil viscosity, in pascal seconds.
    omega_rel_rad_s : float
        Speed of the journal relative to the bearing, in radians per second.
    radius_m : float
        Journal radius R, in metres.
    length_m : float
        Bearing length L, in metres.
    clearance_m : float
        Radial clearance c, in metres.

    Returns
    -------
    float
        Eccentricity ratio (dimensionless).

    Raises
    ------
    ValueError
        For a negative load or non-positive viscosity, speed or dimensions.

    Notes
    -----
    Quasi-static: the squeeze-film term and rotating-load effects are neglected.

    References
    ----------
    .. [1] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
           1952.
    """
    if load_n < 0 or mu_pa_s <= 0 or omega_rel_rad_s <= 0 or radius_m <= 0 or length_m <= 0 or clearance_m <= 0:
        raise FrictionModelError("ocvirk_eccentricity needs load >= 0 and positive viscosity, speed and dimensions")
    tau = load_n / (mu_pa_s * omega_rel_rad_s * radius_m * length_m**3 / (4.0 * clearance_m**2))
    return float(_ocvirk_eps(tau, OCVIRK_TABLE)[0])


def ocvirk_friction_torque_nm(load_n: float, mu_pa_s: float, omega_rel_rad_s: float, radius_m: float,
                              length_m: float, clearance_m: float) -> float:
    """Short-bearing friction torque [N m] (Couette + Poiseuille part) from the Ocvirk closed form.

    T_f = 2 pi mu omega_rel R^3 L / (c sqrt(1 - eps^2)) + (eps c / 2) W sin(psi); at eps -> 0
    this is Petroff's torque.

    Parameters
    ----------
    load_n : float
        Bearing load, in newtons (>= 0).
    mu_pa_s : float
        Dynamic oil viscosity, in pascal seconds.
    omega_rel_rad_s : float
        Speed of the journal relative to the bearing, in radians per second.
    radius_m : float
        Journal radius R, in metres.
    length_m : float
        Bearing length L, in metres.
    clearance_m : float
        Radial clearance c, in metres.

    Returns
    -------
    float
        Friction torque on the journal, in newton metres.

    Notes
    -----
    The closed forms were verified by numerical integration of the short-bearing pressure
    and cross-checked with a published table (eps = 0.5: W c^2/(mu Omega R L^3) = 0.750381,
    psi = 53.68 deg). The citation of Ocvirk's report is from memory, not re-read.

    References
    ----------
    .. [1] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
           1952.
    """
    eps = ocvirk_eccentricity(load_n, mu_pa_s, omega_rel_rad_s, radius_m, length_m, clearance_m)
    z = (1.0 - eps) * (1.0 + eps)
    couette = 2.0 * math.pi * mu_pa_s * omega_rel_rad_s * radius_m**3 * length_m / (clearance_m * math.sqrt(z))
    return couette + 0.5 * eps * clearance_m * load_n * math.sin(ocvirk_attitude_angle_rad(eps))


@dataclass(frozen=True)
class BearingTable:
    """Per bearing geometry: T_f = petroff_coef omega_rel G(tau) + boundary part, tau = W/(load_coef omega_rel).

    G = 1/sqrt(1 - eps^2) + (L/R)^2/(16 pi) tau eps sin(psi) combines the Couette and the
    Poiseuille term of the short-bearing torque (the second is (eps c/2) W sin(psi) written
    with W = load_coef omega_rel tau). ``table`` rows: x = ln(tau), G, dG/dx, w = 1 - eps, dw/dx.
    ``tau_mixed``: the load above which the minimum film c (1 - eps) is thinner than h_mix.
    """

    load_coef: float  # mu R L^3 / (4 c^2)
    petroff_coef: float  # 2 pi mu R^3 L / c
    ratio: float  # (L/R)^2 / (16 pi)
    clearance_m: float
    radius_m: float
    tau_mixed: float
    table: np.ndarray

    @classmethod
    def build(cls, mu_pa_s: float, radius_m: float, length_m: float, clearance_m: float,
              mixed_film_m: float) -> "BearingTable":
        """Per-bearing table of G(tau) and 1 - eps on the grid of the Ocvirk inverse table.

        Parameters
        ----------
        mu_pa_s : float
            Dynamic oil viscosity, in pascal seconds.
        radius_m : float
            Journal radius, in metres.
        length_m : float
            Bearing length, in metres.
        clearance_m : float
            Radial clearance, in metres.
        mixed_film_m : float
            Minimum film below which boundary friction sets in, in metres.

        Returns
        -------
        BearingTable
            Load and Petroff coefficients, the table and the mixed-friction load threshold.

        References
        ----------
        .. [1] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
               1952.
        """
        t = OCVIRK_TABLE
        ratio = (length_m / radius_m) ** 2 / (16.0 * math.pi)
        tau = np.exp(t[:, T_X])
        g = t[:, T_G1] + ratio * tau * t[:, T_G2]
        dg = t[:, T_DG1] + ratio * tau * (t[:, T_G2] + t[:, T_DG2])
        tab = np.ascontiguousarray(np.column_stack([t[:, T_X], g, dg, t[:, T_W], t[:, T_DW]]))
        w_mix = mixed_film_m / clearance_m
        if w_mix <= 0.0:
            tau_mixed = math.inf
        elif w_mix >= 1.0:
            tau_mixed = 0.0
        else:  # w decreases with x
            tau_mixed = float(np.exp(np.interp(-w_mix, -t[:, T_W], t[:, T_X])))
        return cls(mu_pa_s * radius_m * length_m**3 / (4.0 * clearance_m**2),
                   2.0 * math.pi * mu_pa_s * radius_m**3 * length_m / clearance_m,
                   ratio, clearance_m, radius_m, tau_mixed, tab)

    def torque_nm(self, load_n: float, omega_rel_rad_s: float, boundary_coeff: float = 0.0,
                  mixed_film_m: float = 0.0) -> float:
        """The kernel's bearing torque (table interpolation), for checks against the closed form.

        Parameters
        ----------
        load_n : float
            Bearing load, in newtons.
        omega_rel_rad_s : float
            Relative journal speed, in radians per second (> 0).
        boundary_coeff : float, optional
            Boundary friction coefficient (dimensionless), default 0.
        mixed_film_m : float, optional
            Film thickness below which boundary friction acts, in metres; default 0.

        Returns
        -------
        float
            Friction torque, in newton metres.
        """
        return float(_bearing_torque(load_n * load_n, omega_rel_rad_s, math.log(omega_rel_rad_s),
                                     math.log(self.load_coef), self.petroff_coef, self.ratio, self.clearance_m,
                                     self.radius_m, boundary_coeff, mixed_film_m, self.x_mixed, self.table,
                                     OCVIRK_TABLE))

    @property
    def x_mixed(self) -> float:
        """ln(tau_mixed), the dimensionless log-load above which the film is mixed (-inf if never)."""
        return math.log(self.tau_mixed) if self.tau_mixed > 0 else -math.inf


@njit(cache=True, nogil=True)
def _bearing_torque(f_sq, omega_rel, ln_omega_rel, ln_load_coef, petroff_coef, ratio, clr, rad, f_b, h_mix,
                    x_mixed, tab, base):
    """Friction torque [N m] on the journal of a short bearing; f_sq = |F|^2 [N^2], omega_rel > 0.

    ``tab`` is the bearing's own table (:class:`BearingTable`) on the grid of ``OCVIRK_TABLE``;
    x = ln(tau) = ln|F| - ln(load_coef) - ln(omega_rel); ``x_mixed`` = ln(tau_mixed).
    """
    if f_sq <= 0.0:
        return petroff_coef * omega_rel
    x = 0.5 * math.log(f_sq) - ln_load_coef - ln_omega_rel
    u = (x - OCVIRK_X0) * OCVIRK_INV_DX
    if u <= 0.0 or u >= OCVIRK_N - 1:  # outside the table: closed form from eps
        tau = math.exp(x)
        eps, z = _ocvirk_eps(tau, base)
        g = 1.0 / math.sqrt(z) + ratio * tau * math.pi * eps * math.sqrt(z) / math.sqrt(
            math.pi * math.pi * z + 16.0 * eps * eps)
        w = z / (1.0 + eps)
    else:
        k = int(u)
        t = u - k
        t2 = t * t
        t3 = t2 * t
        h00 = 2.0 * t3 - 3.0 * t2 + 1.0
        h10 = (t3 - 2.0 * t2 + t) * OCVIRK_DX
        h01 = -2.0 * t3 + 3.0 * t2
        h11 = (t3 - t2) * OCVIRK_DX
        g = h00 * tab[k, 1] + h10 * tab[k, 2] + h01 * tab[k + 1, 1] + h11 * tab[k + 1, 2]
        w = 1.0
        if x > x_mixed:
            w = h00 * tab[k, 3] + h10 * tab[k, 4] + h01 * tab[k + 1, 3] + h11 * tab[k + 1, 4]
    tq = petroff_coef * omega_rel * g
    if x > x_mixed:
        h_min = clr * w
        if h_min < h_mix:
            tq += f_b * math.sqrt(f_sq) * rad * (1.0 - h_min / h_mix)
    return tq


# --------------------------------------------------------------------------------------
# cam lobe
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CamLobe:
    """Symmetric cam lobe for a flat follower, designed through its radius of curvature.

    For a flat-faced follower the support function h(a) = r_b + L(a) of the cam
    (a = cam angle from the nose) has the radius of curvature rho = h + h''; the cam is
    convex, so the follower can follow it, iff rho > 0. The lobe is built from
    rho - r_b = A b1(t) - B b2(t) on the rising half (t = 1 - |a|/a_half in [0, 1]):
    b1 = sin^2(pi t / t1) on [0, t1] (positive acceleration on the flank), b2 rising as
    sin^2 from t1 to t1 + d and 1 up to the nose (constant deceleration). L follows from
    L'' + L = rho - r_b with L = L' = 0 at the opening angle:
    L(a) = integral rho(s) sin(a - s) ds. A and B are fixed by L(0) = L_max and L'(0) = 0.
    The lift, velocity and acceleration are continuous; lift starts at exactly the
    ``valves`` opening angle and ends at the closing angle (lash and ramps are not modelled).
    """

    center_deg: float  # angle after the cylinder's firing TDC of maximum lift [crank deg]
    half_width_deg: float  # half the event duration [crank deg]
    lift_max_m: float
    base_radius_m: float
    flank_accel_m: float  # A [m/rad^2 of cam]
    nose_decel_m: float  # B
    _t: np.ndarray = field(repr=False, compare=False)  # the lift tables of design()
    _lift: np.ndarray = field(repr=False, compare=False)
    _dlift: np.ndarray = field(repr=False, compare=False)

    @classmethod
    def design(cls, center_deg: float, half_width_deg: float, lift_max_m: float, base_radius_m: float,
               n_grid: int = 4001) -> "CamLobe":
        """Design a convex lobe with the given event and lift (see the class docstring).

        Parameters
        ----------
        center_deg : float
            Angle of maximum lift after the cylinder's firing TDC, in crank degrees.
        half_width_deg : float
            Half the valve event duration, in crank degrees.
        lift_max_m : float
            Maximum lift, in metres.
        base_radius_m : float
            Cam base-circle radius, in metres.
        n_grid : int, optional
            Points of the lift tables on the half event, default 4001.

        Returns
        -------
        CamLobe
            The lobe with its flank acceleration and nose deceleration coefficients [m/rad^2].

        Raises
        ------
        FrictionModelError
            For a non-positive duration, lift or base radius.
        EngineConfigError
            If the lobe would not be convex for a flat tappet with this base radius.

        Notes
        -----
        Derived here (flat-follower kinematics, design through the radius of curvature).
        """
        if not half_width_deg > 0 or not lift_max_m > 0 or not base_radius_m > 0:
            raise FrictionModelError("cam lobe needs positive duration, lift and base radius")
        a_half = math.radians(half_width_deg) / 2.0  # cam angle
        t = np.linspace(0.0, 1.0, n_grid)
        s = -a_half * (1.0 - t)  # cam angle from the nose (rising side)
        b1, b2 = _cam_bumps(t)
        ds = a_half / (n_grid - 1)

        def cum(y):
            return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * ds)])

        c1, c2 = cum(b1 * np.cos(s)), cum(b2 * np.cos(s))
        s1, s2 = cum(b1 * np.sin(s)), cum(b2 * np.sin(s))
        # L'(0) = C(1) = A c1 - B c2 = 0 ; L(0) = -S(1) = -(A s1 - B s2) = L_max
        mat = np.array([[c1[-1], -c2[-1]], [-s1[-1], s2[-1]]])
        a_coef, b_coef = np.linalg.solve(mat, np.array([0.0, lift_max_m]))
        rho_min = base_radius_m - b_coef
        if not rho_min > 0.0:
            raise EngineConfigError(
                "friction.cam_base_radius_mm",
                f"a cam for {lift_max_m * 1e3:.2f} mm lift over {2 * half_width_deg:.0f} crank deg is not convex "
                f"for a flat tappet with base radius {base_radius_m * 1e3:.1f} mm (nose radius of curvature "
                f"{rho_min * 1e3:.2f} mm); increase the base radius or the valve event duration")
        cc = a_coef * c1 - b_coef * c2
        ss = a_coef * s1 - b_coef * s2
        lift = np.sin(s) * cc - np.cos(s) * ss
        dlift = np.cos(s) * cc + np.sin(s) * ss
        return cls(center_deg, half_width_deg, lift_max_m, base_radius_m, float(a_coef), float(b_coef),
                   t, lift, dlift)

    @property
    def min_radius_of_curvature_m(self) -> float:
        """Smallest radius of curvature of the lobe (at the nose), in metres."""
        return self.base_radius_m - self.nose_decel_m

    def lift(self, angle_atdc_deg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lift L [m], dL/da [m/rad] and d2L/da2 [m/rad^2] (a = cam angle = crank angle/2).

        Parameters
        ----------
        angle_atdc_deg : float or array_like
            Crank angle(s) after the cylinder's firing TDC, in degrees.

        Returns
        -------
        tuple of numpy.ndarray
            Lift in metres, its first and second derivatives with respect to cam angle in
            metres per radian and metres per radian squared; zero outside the event.
        """
        ang = np.atleast_1d(np.asarray(angle_atdc_deg, dtype=np.float64))
        d = np.mod(ang - self.center_deg + 360.0, 720.0) - 360.0  # crank deg from the nose, [-360, 360)
        u = np.abs(d) / self.half_width_deg
        active = u < 1.0
        t = np.where(active, 1.0 - u, 0.0)
        lift = np.where(active, np.interp(t, self._t, self._lift), 0.0)
        dl = np.where(active, np.interp(t, self._t, self._dlift), 0.0)
        dl = np.where(d > 0.0, -dl, dl)
        b1, b2 = _cam_bumps(t)
        d2 = np.where(active, self.flank_accel_m * b1 - self.nose_decel_m * b2 - lift, 0.0)
        return lift, dl, d2


def _cam_bumps(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t1, dd = CAM_FLANK_FRACTION, CAM_BLEND_FRACTION
    b1 = np.where(t <= t1, np.sin(np.pi * t / t1) ** 2, 0.0)
    b2 = np.where(t >= t1 + dd, 1.0, np.where(t >= t1, np.sin(0.5 * np.pi * (t - t1) / dd) ** 2, 0.0))
    return b1, b2


def cam_lobes(cfg: EngineConfig) -> list[CamLobe]:
    """One lobe per valve of a cylinder (intakes first), from ``cfg.valves`` and the cam base radius.

    Parameters
    ----------
    cfg : EngineConfig
        The engine (valve timing and lifts, ``friction.cam_base_radius_mm``).

    Returns
    -------
    list of CamLobe
        One lobe per intake and exhaust valve of a cylinder.

    Raises
    ------
    EngineConfigError
        If a lobe cannot be convex for a flat tappet.

    References
    ----------
    Derived here: flat-follower lobes designed through the radius of curvature (no
    external source). The valve timing and lifts are the engine file's.
    """
    v = cfg.valves
    rb = cfg.friction.cam_base_radius_mm * 1e-3
    lobes = []
    for n, op, cl, lift in ((v.intake_per_cylinder, v.intake_open_deg, v.intake_close_deg, v.intake_max_lift_mm),
                            (v.exhaust_per_cylinder, v.exhaust_open_deg, v.exhaust_close_deg,
                             v.exhaust_max_lift_mm)):
        lobe = CamLobe.design(0.5 * (op + cl), 0.5 * (cl - op), lift * 1e-3, rb)
        lobes.extend([lobe] * n)
    return lobes


# --------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------

# indices into the float64 parameter vector of the kernels
(I_BORE, I_AP, I_PCC, I_MU_P, I_MU_B, I_CH, I_FB_RING, I_ST,
 I_SK_L, I_SK_B, I_SK_C, I_SK_FB, I_SK_HMIX, I_MOSC, I_MROT, I_CW, I_BR_FB, I_BR_HMIX,
 I_CAM_W, I_MV, I_CAM_FB, I_SIGMA, I_ALPHA, I_TAU_E,
 I_AUX_A, I_AUX_B, I_S_RING, I_S_SKIRT, I_S_BEARING, I_S_VALVE, I_S_AUX, I_N_MAIN,
 I_MAIN_LC, I_MAIN_PC, I_MAIN_K, I_MAIN_C, I_MAIN_R, I_MAIN_XM,
 I_BE_LC, I_BE_PC, I_BE_K, I_BE_C, I_BE_R, I_BE_XM, N_PARAMS) = range(45)

SCALE_KEYS = {"ring": I_S_RING, "skirt": I_S_SKIRT, "bearing": I_S_BEARING, "valvetrain": I_S_VALVE,
              "aux": I_S_AUX}


@dataclass(frozen=True)
class FrictionParams:
    """Everything the detailed friction kernel needs, in SI units."""

    vector: np.ndarray  # float64 [N_PARAMS]
    rings: np.ndarray  # (n_ring, 3): width [m], elastic pressure [Pa], gas-load fraction
    lobes: tuple[CamLobe, ...]
    main: BearingTable
    bigend: BearingTable
    n_cylinders: int
    cam_base_radius_m: float
    valve_spring_preload_n: float
    valve_spring_rate_n_m: float

    @classmethod
    def from_config(cls, cfg: EngineConfig, friction_scales: dict | None = None,
                    crankcase_pressure_pa: float = 1.0e5) -> "FrictionParams":
        """Friction parameters of an engine, with validation of the ``[friction]`` table.

        Parameters
        ----------
        cfg : EngineConfig
            The engine.
        friction_scales : dict or None, optional
            Group name to scale factor (dimensionless), overriding ``cfg.friction.*_scale``.
        crankcase_pressure_pa : float, optional
            Crankcase pressure, in pascals; default 1e5.

        Returns
        -------
        FrictionParams
            Kernel parameter vector (SI), ring data, cam lobes and bearing tables.

        Raises
        ------
        EngineConfigError
            Naming the key of a bad friction value.
        """
        f = cfg.friction
        e = cfg.engine
        ip = InertiaParams.from_config(cfg)
        if f.ring_count < 1:
            raise EngineConfigError("friction.ring_count", f"need at least one ring, got {f.ring_count}")
        if f.main_bearings < 1:
            raise EngineConfigError("friction.main_bearings", f"need at least one main bearing, got {f.main_bearings}")
        for key in ("ring_width_mm", "skirt_length_mm", "skirt_clearance_um", "main_diameter_mm", "main_length_mm",
                    "main_clearance_um", "bigend_diameter_mm", "bigend_length_mm", "bigend_clearance_um",
                    "cam_base_radius_mm", "cam_width_mm", "cam_roughness_um", "vogel_a_pa_s",
                    "oil_eyring_stress_mpa", "ring_transition_duty"):
            if not getattr(f, key) > 0:
                raise EngineConfigError(f"friction.{key}", f"must be > 0, got {getattr(f, key)}")
        if f.ring_count >= 2 and not f.oil_ring_width_mm > 0:
            raise EngineConfigError("friction.oil_ring_width_mm", f"must be > 0, got {f.oil_ring_width_mm}")
        if f.second_ring_gas_fraction > 1.0:
            raise EngineConfigError("friction.second_ring_gas_fraction",
                                    f"must be in [0, 1] (a share of the cylinder gas pressure), got "
                                    f"{f.second_ring_gas_fraction}")
        if f.counterweight_fraction > 2.0:
            raise EngineConfigError("friction.counterweight_fraction",
                                    f"{f.counterweight_fraction} is not plausible (expected 0..1, at most 2)")
        try:
            mu_b = vogel_viscosity_pa_s(f.oil_temperature_c, f.vogel_a_pa_s, f.vogel_b_c, f.vogel_c_c)
            mu_p = vogel_viscosity_pa_s(f.oil_temperature_c + f.piston_oil_temperature_rise_c, f.vogel_a_pa_s,
                                        f.vogel_b_c, f.vogel_c_c)
        except FrictionModelError as exc:
            raise EngineConfigError("friction.vogel_c_c", str(exc)) from exc
        bore = e.bore_m
        rings = []
        for j in range(f.ring_count):
            if j == f.ring_count - 1 and f.ring_count >= 2:  # oil control ring
                w, ft, g = f.oil_ring_width_mm * 1e-3, f.oil_ring_tension_n, 0.0
            else:
                w, ft = f.ring_width_mm * 1e-3, f.ring_tension_n
                g = 1.0 if j == 0 else f.second_ring_gas_fraction
            if not ft > 0:
                raise EngineConfigError("friction.ring_tension_n" if g else "friction.oil_ring_tension_n",
                                        f"ring tension must be > 0, got {ft}")
            rings.append((w, 2.0 * ft / (bore * w), g))
        scales = {"ring": f.ring_scale, "skirt": f.skirt_scale, "bearing": f.bearing_scale,
                  "valvetrain": f.valvetrain_scale, "aux": f.aux_scale}
        scales.update(check_scales(friction_scales, allowed=tuple(scales)))
        h_mix_b = f.bearing_mixed_film_um * 1e-6
        main = BearingTable.build(mu_b, 0.5 * f.main_diameter_mm * 1e-3, f.main_length_mm * 1e-3,
                                  f.main_clearance_um * 1e-6, h_mix_b)
        bigend = BearingTable.build(mu_b, 0.5 * f.bigend_diameter_mm * 1e-3, f.bigend_length_mm * 1e-3,
                                    f.bigend_clearance_um * 1e-6, h_mix_b)
        v = np.zeros(N_PARAMS)
        v[I_BORE] = bore
        v[I_AP] = e.piston_area_m2
        v[I_PCC] = crankcase_pressure_pa
        v[I_MU_P] = mu_p
        v[I_MU_B] = mu_b
        v[I_CH] = f.ring_hydro_coeff
        v[I_FB_RING] = f.ring_boundary_coeff
        v[I_ST] = f.ring_transition_duty
        v[I_SK_L] = f.skirt_length_mm * 1e-3
        v[I_SK_B] = f.skirt_arc_deg / 360.0 * math.pi * bore
        v[I_SK_C] = f.skirt_clearance_um * 1e-6
        v[I_SK_FB] = f.skirt_boundary_coeff
        v[I_SK_HMIX] = f.skirt_mixed_film_um * 1e-6
        v[I_MOSC] = ip.oscillating_mass_kg
        v[I_MROT] = ip.rotating_mass_kg * e.crank_radius_m  # times omega^2: centrifugal force [N]
        v[I_CW] = f.counterweight_fraction
        v[I_BR_FB] = f.bearing_boundary_coeff
        v[I_BR_HMIX] = h_mix_b
        v[I_CAM_W] = f.cam_width_mm * 1e-3
        v[I_MV] = f.valvetrain_mass_g * 1e-3
        v[I_CAM_FB] = f.cam_boundary_coeff
        v[I_SIGMA] = f.cam_roughness_um * 1e-6
        v[I_ALPHA] = f.oil_pressure_viscosity_per_gpa * 1e-9
        v[I_TAU_E] = f.oil_eyring_stress_mpa * 1e6
        v[I_AUX_A] = f.aux_torque_nm
        v[I_AUX_B] = f.aux_torque_per_rad_s
        for k, idx in SCALE_KEYS.items():
            v[idx] = scales[k]
        v[I_N_MAIN] = f.main_bearings
        for bt, (lc, pc, kk, cc, rr, xm) in ((main, (I_MAIN_LC, I_MAIN_PC, I_MAIN_K, I_MAIN_C, I_MAIN_R, I_MAIN_XM)),
                                             (bigend, (I_BE_LC, I_BE_PC, I_BE_K, I_BE_C, I_BE_R, I_BE_XM))):
            # I_*_LC holds ln(load_coef)
            v[lc], v[pc], v[kk], v[cc], v[rr], v[xm] = (math.log(bt.load_coef), bt.petroff_coef, bt.ratio,
                                                        bt.clearance_m, bt.radius_m, bt.x_mixed)
        return cls(v, np.ascontiguousarray(np.array(rings, dtype=np.float64)), tuple(cam_lobes(cfg)), main, bigend,
                   e.cylinders, f.cam_base_radius_mm * 1e-3, f.valve_spring_preload_n,
                   f.valve_spring_rate_n_mm * 1e3)


    def with_scales(self, friction_scales: dict | None) -> np.ndarray:
        """The parameter vector with some group scales replaced.

        Parameters
        ----------
        friction_scales : dict or None
            Group name to scale factor (dimensionless, >= 0).

        Returns
        -------
        numpy.ndarray
            The kernel parameter vector (a copy when a scale changes).
        """
        sc = check_scales(friction_scales, tuple(SCALE_KEYS))
        if not sc:
            return self.vector
        v = self.vector.copy()
        for k, val in sc.items():
            v[SCALE_KEYS[k]] = val
        return v


def check_scales(friction_scales: dict | None, allowed: tuple[str, ...]) -> dict[str, float]:
    """Validate a {group: scale} override: known keys, finite values >= 0.

    Parameters
    ----------
    friction_scales : dict or None
        Group name to scale factor (dimensionless).
    allowed : tuple of str
        The group names accepted.

    Returns
    -------
    dict of str to float
        The validated scales (empty for None).

    Raises
    ------
    FrictionModelError
        For an unknown group or a bad value.

    References
    ----------
    No formula: input validation only.
    """
    if friction_scales is None:
        return {}
    if not isinstance(friction_scales, dict):
        raise FrictionModelError(f"friction_scales must be a dict, got {type(friction_scales).__name__}")
    out = {}
    for k, val in friction_scales.items():
        if k not in allowed:
            raise FrictionModelError(f"unknown friction scale {k!r} (known: {', '.join(allowed) or 'none'})")
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) or val < 0:
            raise FrictionModelError(f"friction scale {k!r} must be a finite number >= 0, got {val!r}")
        out[k] = float(val)
    return out


# --------------------------------------------------------------------------------------
# geometry per node (omega independent)
# --------------------------------------------------------------------------------------

# kinematic columns
K_S1, K_S2, K_TANB, K_B1, K_COS, K_SIN, K_LNB1, N_KIN = range(8)
# cam-contact columns (one row per active contact); the omega dependence is written out in the kernel
(C_LOAD0, C_LOADW, C_ARM, C_US, C_BCOEF, C_FILM, C_LIFT, N_CAM) = range(8)


def node_geometry(cfg: EngineConfig, params: FrictionParams,
                  crank_angle_rad) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kinematics (M, n_cyl, N_KIN) and the active cam contacts at crank angles [rad].

    Cam contacts are stored only where a valve is open: ``cam_node`` (n_act,) the node index
    (increasing) and ``cam_data`` (n_act, N_CAM) with the columns: spring load F0 + k L [N],
    inertia-load coefficient m_v L''/4 [N s^2] (load = C_LOAD0 + C_LOADW omega^2), friction
    arm r_b + L [m], sliding-speed coefficient (r_b + L)/2 [m] (u_s = C_US omega), Hertz
    coefficient sqrt(8 R/(pi E' L_c)) (b = C_BCOEF sqrt(load)), film constant ln(h_min) -
    0.70 ln(omega) + 0.13 ln(load) of the Dowson-Higginson formula (-inf where the
    entrainment speed is zero) and the lift L [m].

    Parameters
    ----------
    cfg : EngineConfig
        The engine.
    params : FrictionParams
        Friction parameters (cam lobes, springs, oil).
    crank_angle_rad : float or array_like
        Crank angles, 0 = cylinder 1 firing TDC, in radians.

    Returns
    -------
    tuple of numpy.ndarray
        ``kin`` (M, n_cyl, N_KIN): s' [m/rad], s'' [m/rad^2], tan beta, beta', cos and sin
        of the cylinder angle, ln(1 + beta'); ``cam_node`` (n_act,) int64; ``cam_data``
        (n_act, N_CAM) as above.

    Notes
    -----
    [U] The Teodorescu et al. paper was not found; its structure (EHL viscous shear plus
    Greenwood-Tripp boundary load) is from the literature and its constants are typical
    values. The flat-follower kinematics were derived here.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (slider-crank kinematics).
    .. [2] M. Teodorescu, D. Taraza, N. A. Henein, W. Bryzik, "Simplified Elasto-Hydrodynamic
           Friction Model of the Cam-Tappet Contact", SAE 2003-01-0985, 2003.
    .. [3] D. Dowson, G. R. Higginson, "Elasto-Hydrodynamic Lubrication", Pergamon, 1966.
    """
    phi = np.atleast_1d(np.asarray(crank_angle_rad, dtype=np.float64))
    e = cfg.engine
    r, l = e.crank_radius_m, e.conrod_m
    lam = r / l
    offs = np.radians(np.asarray(e.firing_tdc_deg, dtype=np.float64))
    th = phi[:, None] - offs[None, :]
    sn, cs = np.sin(th), np.cos(th)
    q = 1.0 - lam**2 * sn**2
    sq = np.sqrt(q)
    kin = np.empty(th.shape + (N_KIN,))
    kin[..., K_S1] = r * (sn + lam * sn * cs / sq)
    kin[..., K_S2] = r * (cs + lam * (np.cos(2.0 * th) + lam**2 * sn**4) / (q * sq))
    kin[..., K_TANB] = lam * sn / sq
    kin[..., K_B1] = lam * cs / sq
    kin[..., K_COS] = cs
    kin[..., K_SIN] = sn
    kin[..., K_LNB1] = np.log1p(kin[..., K_B1])  # ln(omega_rel / omega) of the big end
    ang_deg = np.degrees(th).ravel()
    v = params.vector
    rb = params.cam_base_radius_m
    lc = v[I_CAM_W]
    nodes, rows = [], []
    node_of = np.repeat(np.arange(phi.size), th.shape[1])
    for lobe in params.lobes:
        lv, _l1, l2 = lobe.lift(ang_deg)
        on = lv > 0.0
        if not np.any(on):
            continue
        lv, l2 = lv[on], l2[on]
        rc = rb + lv + l2
        ue = 0.25 * np.abs(rb + lv + 2.0 * l2)  # u_e = ue * omega
        with np.errstate(divide="ignore"):
            film = (np.log(2.65 * rc) + 0.70 * np.log(v[I_MU_B] * ue / (REDUCED_MODULUS_PA * rc))
                    + 0.54 * math.log(v[I_ALPHA] * REDUCED_MODULUS_PA if v[I_ALPHA] > 0 else 1e-300)
                    + 0.13 * np.log(lc * REDUCED_MODULUS_PA * rc))
        data = np.empty((lv.size, N_CAM))
        data[:, C_LOAD0] = params.valve_spring_preload_n + params.valve_spring_rate_n_m * lv
        data[:, C_LOADW] = v[I_MV] * l2 * 0.25
        data[:, C_ARM] = rb + lv
        data[:, C_US] = 0.5 * (rb + lv)
        data[:, C_BCOEF] = np.sqrt(8.0 * rc / (math.pi * REDUCED_MODULUS_PA * lc))
        data[:, C_FILM] = np.where(ue > 0.0, film, -np.inf)
        data[:, C_LIFT] = lv
        nodes.append(node_of[on])
        rows.append(data)
    if nodes:
        cam_node = np.concatenate(nodes)
        cam_data = np.vstack(rows)
        order = np.argsort(cam_node, kind="stable")
        cam_node, cam_data = cam_node[order], cam_data[order]
    else:
        cam_node, cam_data = np.zeros(0, dtype=np.int64), np.zeros((0, N_CAM))
    return (np.ascontiguousarray(kin), np.ascontiguousarray(cam_node, dtype=np.int64),
            np.ascontiguousarray(cam_data))


# --------------------------------------------------------------------------------------
# kernel
# --------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def friction_pass(kin, cam_node, cam_data, p, ring_pre, omega, fp, tab_main, tab_be, base, out):
    """Crank-referred friction torques out[k, group] at nodes k = 0 .. len(omega) - 1.

    Node k uses the geometry kin[k % M], the cam contacts of node k % M, the pressures
    p[k % M] and the ring loads ring_pre[k % M] (from :func:`ring_prepare`; M nodes per
    cycle), so ``omega`` may carry one node more (720 deg) than the geometry. The groups are
    computed in separate loops (short loop bodies compile to much faster code here).

    Parameters
    ----------
    kin : numpy.ndarray
        Kinematics (M, n_cyl, N_KIN) of :func:`node_geometry`.
    cam_node : numpy.ndarray
        Node index of each active cam contact (int64).
    cam_data : numpy.ndarray
        Cam-contact data (n_act, N_CAM) of :func:`node_geometry`.
    p : numpy.ndarray
        Cylinder pressures (M, n_cyl), in pascals.
    ring_pre : numpy.ndarray
        Ring terms (M, n_cyl, n_ring, 3) of :func:`ring_prepare`.
    omega : numpy.ndarray
        Crank speed at the nodes, in radians per second.
    fp : numpy.ndarray
        Kernel parameter vector (:attr:`FrictionParams.vector`, SI units).
    tab_main, tab_be : numpy.ndarray
        Bearing tables of the main and big-end bearings.
    base : numpy.ndarray
        The Ocvirk inverse table ``OCVIRK_TABLE``.
    out : numpy.ndarray
        Output (len(omega), N_GROUPS): torque by group, in newton metres.

    Returns
    -------
    None
        The torques (ring, skirt, bearing, valvetrain, aux) are written into ``out``.

    Notes
    -----
    [U] The Taraza papers were confirmed to exist but their equations were not found;
    the structure follows the Wayne State (Rezeka-Henein) model family from the literature,
    and C_h, f_b and the transition duty are calibration constants (the SAE number of the
    Taraza paper is from memory).
    [U] The Teodorescu et al. paper was not found; its structure (EHL viscous shear plus
    Greenwood-Tripp boundary load) is from the literature and its constants are typical
    values. The flat-follower kinematics were derived here.
    The skirt film (inclined pad), the mixed-friction blends and the auxiliary torque
    a + b omega are the project's choices.

    References
    ----------
    .. [1] D. Taraza, N. A. Henein, W. Bryzik, "Friction Losses in Multi-Cylinder Diesel
           Engines", SAE 2000-01-0921, 2000.
    .. [2] Rezeka, Henein, SAE 840179, 1984 (ring friction model family).
    .. [3] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
           1952.
    .. [4] M. Teodorescu, D. Taraza, N. A. Henein, W. Bryzik, "Simplified Elasto-Hydrodynamic
           Friction Model of the Cam-Tappet Contact", SAE 2003-01-0985, 2003.
    .. [5] D. Dowson, G. R. Higginson, "Elasto-Hydrodynamic Lubrication", Pergamon, 1966
           (minimum film thickness of a line contact).
    .. [6] J. A. Greenwood, J. H. Tripp, "The contact of two nominally flat rough surfaces",
           Proc. IMechE 185, 1970 (asperity load).
    .. [7] O. Reynolds, Phil. Trans. R. Soc. 177, 1886 (inclined plane slider, skirt film).
    .. [8] C. Barus, Am. J. Sci. 45, 1893 (pressure-viscosity); H. Eyring, J. Chem. Phys. 4,
           1936 (limiting shear stress).
    """
    n = kin.shape[0]
    n_cyl = kin.shape[1]
    n_nodes = omega.shape[0]
    pcc = fp[I_PCC]
    a_p = fp[I_AP]
    mu_p = fp[I_MU_P]
    mu_b = fp[I_MU_B]
    m_osc = fp[I_MOSC]
    f_axial = np.empty((n_nodes, n_cyl))
    # ---- rings and skirt ----
    sk_l = fp[I_SK_L]
    sk_b = fp[I_SK_B]
    sk_c = fp[I_SK_C]
    a_face = sk_l * sk_b
    pad = 6.0 * INCLINED_PAD_LOAD_COEFF * mu_p * sk_b * sk_l * sk_l
    sk_fb = fp[I_SK_FB]
    sk_hmix = fp[I_SK_HMIX]
    n_ring = ring_pre.shape[2]
    for k in range(n_nodes):
        g = k % n
        omega_k = omega[k]
        w2 = omega_k * omega_k
        t_ring = 0.0
        t_skirt = 0.0
        for i in range(n_cyl):
            s1 = kin[g, i, K_S1]
            as1 = abs(s1)
            dp = p[g, i] - pcc
            speed = as1 * omega_k
            # rings: f = C_h sqrt(S) + f_b exp(-S/S_t), F = f pi B w p (load terms from ring_prepare)
            smu = math.sqrt(mu_p * speed)
            f_ring = 0.0
            for j in range(n_ring):
                f_ring += ring_pre[g, i, j, 0] * smu + ring_pre[g, i, j, 1] * math.exp(-ring_pre[g, i, j, 2] * speed)
            t_ring += f_ring * as1
            # skirt: axial piston force and side thrust
            f_ax = dp * a_p - m_osc * kin[g, i, K_S2] * w2
            f_axial[k, i] = f_ax
            side = abs(f_ax * kin[g, i, K_TANB])
            if speed > 0.0:
                h_t = sk_c
                if side > 0.0:
                    h_n = math.sqrt(pad * speed / side)
                    if h_n < sk_c:
                        h_t = h_n
                f_sk = mu_p * speed * a_face * (1.0 / h_t + 1.0 / (2.0 * sk_c - h_t))
            else:
                h_t = 0.0
                f_sk = 0.0
            if h_t < sk_hmix:
                f_sk += sk_fb * side * (1.0 - h_t / sk_hmix)
            t_skirt += f_sk * as1
        out[k, 0] = t_ring * fp[I_S_RING]
        out[k, 1] = t_skirt * fp[I_S_SKIRT]
    # ---- journal bearings ----
    mrot = fp[I_MROT]
    cw = fp[I_CW]
    br_fb = fp[I_BR_FB]
    br_hmix = fp[I_BR_HMIX]
    n_main = int(fp[I_N_MAIN])
    throw = np.empty((n_cyl, 2))
    for k in range(n_nodes):
        g = k % n
        omega_k = omega[k]
        ln_om = math.log(omega_k)
        f_rot = mrot * omega_k * omega_k  # centrifugal force of the rotating rod mass
        t_bear = 0.0
        for i in range(n_cyl):
            f_ax = f_axial[k, i]
            cs = kin[g, i, K_COS]
            sn = kin[g, i, K_SIN]
            b1 = 1.0 + kin[g, i, K_B1]
            fx = f_rot * cs - f_ax
            fy = f_rot * sn + f_ax * kin[g, i, K_TANB]
            t_bear += _bearing_torque(fx * fx + fy * fy, omega_k * b1, ln_om + kin[g, i, K_LNB1], fp[I_BE_LC],
                                      fp[I_BE_PC], fp[I_BE_K], fp[I_BE_C], fp[I_BE_R], br_fb, br_hmix,
                                      fp[I_BE_XM], tab_be, base) * b1
            throw[i, 0] = fx - cw * f_rot * cs
            throw[i, 1] = fy - cw * f_rot * sn
        if n_main == n_cyl + 1:
            for m in range(n_main):
                gx = 0.0
                gy = 0.0
                if m >= 1:
                    gx += 0.5 * throw[m - 1, 0]
                    gy += 0.5 * throw[m - 1, 1]
                if m < n_cyl:
                    gx += 0.5 * throw[m, 0]
                    gy += 0.5 * throw[m, 1]
                t_bear += _bearing_torque(gx * gx + gy * gy, omega_k, ln_om, fp[I_MAIN_LC], fp[I_MAIN_PC],
                                          fp[I_MAIN_K], fp[I_MAIN_C], fp[I_MAIN_R], br_fb, br_hmix,
                                          fp[I_MAIN_XM], tab_main, base)
        else:
            tot = 0.0
            for i in range(n_cyl):
                tot += math.sqrt(throw[i, 0] * throw[i, 0] + throw[i, 1] * throw[i, 1])
            w_one = tot / n_main
            t_bear += n_main * _bearing_torque(w_one * w_one, omega_k, ln_om, fp[I_MAIN_LC], fp[I_MAIN_PC],
                                               fp[I_MAIN_K], fp[I_MAIN_C], fp[I_MAIN_R], br_fb, br_hmix,
                                               fp[I_MAIN_XM], tab_main, base)
        out[k, 2] = t_bear * fp[I_S_BEARING]
    # ---- cam-tappet contacts ----
    lc = fp[I_CAM_W]
    alpha = fp[I_ALPHA]
    tau_e = fp[I_TAU_E]
    inv_sigma = 1.0 / fp[I_SIGMA]
    cam_fb = fp[I_CAM_FB]
    s_valve = fp[I_S_VALVE]
    for k in range(n_nodes):
        out[k, 3] = 0.0
        out[k, 4] = (fp[I_AUX_A] + fp[I_AUX_B] * omega[k]) * fp[I_S_AUX]
    n_act = cam_node.shape[0]
    for e in range(n_act):
        g = cam_node[e]
        # node g, and the extra end node (720 deg) that shares the geometry of node 0
        for k in (g, g + n):
            if k >= n_nodes:
                break
            omega_k = omega[k]
            load = cam_data[e, C_LOAD0] + cam_data[e, C_LOADW] * omega_k * omega_k
            if load <= 0.0:
                continue  # the tappet would lift off the cam
            half_w = cam_data[e, C_BCOEF] * math.sqrt(load)
            area = 2.0 * half_w * lc
            p_mean = load / area
            tau_lim = EHL_LIMITING_SHEAR_COEFF * p_mean
            h_min = math.exp(cam_data[e, C_FILM] + 0.70 * math.log(omega_k) - 0.13 * math.log(load))
            if h_min > 0.0:
                ex = alpha * p_mean
                if ex > 60.0:
                    ex = 60.0
                tau = tau_e * math.asinh(mu_b * math.exp(ex) * cam_data[e, C_US] * omega_k
                                         / (1.3333333333333333 * h_min * tau_e))
                if tau > tau_lim:
                    tau = tau_lim
            else:
                tau = tau_lim
            f_f = tau * area
            lam_film = h_min * inv_sigma
            if lam_film < 4.0:
                w_a = GT_LOAD_COEFF_PA * area * GT_F52_A * math.exp(GT_F52_Z * math.log(4.0 - lam_film))
                if w_a > load:
                    w_a = load
                f_f += cam_fb * w_a
            out[k, 3] += 0.5 * f_f * cam_data[e, C_ARM] * s_valve


@njit(cache=True, nogil=True)
def ring_prepare(p, fp, rings, ring_pre):
    """Pressure-dependent ring terms per node, cylinder and ring (omega independent):
    [C_h pi B sqrt(p_j w_j), f_b pi B p_j w_j, mu / (p_j w_j S_t)] with p_j = p_e,j + g_j (p - p_cc)^+.

    Parameters
    ----------
    p : numpy.ndarray
        Cylinder pressures (M, n_cyl), in pascals.
    fp : numpy.ndarray
        Kernel parameter vector (SI units).
    rings : numpy.ndarray
        (n_ring, 3): ring width [m], elastic pressure [Pa], gas-load fraction.
    ring_pre : numpy.ndarray
        Output (M, n_cyl, n_ring, 3): the hydrodynamic factor in sqrt(N m) (times
        sqrt(mu U) it gives newtons), the boundary force in newtons and the duty-parameter
        factor in seconds per metre (times U it gives S / S_t).

    Returns
    -------
    None
        The terms are written into ``ring_pre``.

    Notes
    -----
    [U] The Taraza papers were confirmed to exist but their equations were not found;
    the structure follows the Wayne State (Rezeka-Henein) model family from the literature,
    and C_h, f_b and the transition duty are calibration constants (the SAE number of the
    Taraza paper is from memory).

    References
    ----------
    .. [1] D. Taraza, N. A. Henein, W. Bryzik, "Friction Losses in Multi-Cylinder Diesel
           Engines", SAE 2000-01-0921, 2000.
    .. [2] Rezeka, Henein, SAE 840179, 1984 (ring friction model family).
    """
    circ = math.pi * fp[I_BORE]
    mu_p = fp[I_MU_P]
    inv_st = 1.0 / fp[I_ST]
    for g in range(p.shape[0]):
        for i in range(p.shape[1]):
            dp = p[g, i] - fp[I_PCC]
            pg = dp if dp > 0.0 else 0.0
            for j in range(rings.shape[0]):
                pw = (rings[j, 1] + rings[j, 2] * pg) * rings[j, 0]
                ring_pre[g, i, j, 0] = fp[I_CH] * circ * math.sqrt(pw)
                ring_pre[g, i, j, 1] = fp[I_FB_RING] * circ * pw
                ring_pre[g, i, j, 2] = mu_p * inv_st / pw


@njit(cache=True, nogil=True)
def friction_trace_kernel(kin, cam_node, cam_data, p, omega, fp, rings, tab_main, tab_be, base, out):
    """Friction torques out[k, group] at the nodes of kin/cam/p (see :func:`friction_pass`).

    Parameters
    ----------
    kin, cam_node, cam_data : numpy.ndarray
        Geometry of :func:`node_geometry`.
    p : numpy.ndarray
        Cylinder pressures (M, n_cyl), in pascals.
    omega : numpy.ndarray
        Crank speed at the nodes, in radians per second.
    fp : numpy.ndarray
        Kernel parameter vector (SI units).
    rings : numpy.ndarray
        Ring data (n_ring, 3).
    tab_main, tab_be, base : numpy.ndarray
        Bearing tables and the Ocvirk inverse table.
    out : numpy.ndarray
        Output (M, N_GROUPS), in newton metres.

    Returns
    -------
    None
        The torques are written into ``out``.

    References
    ----------
    .. [1] D. Taraza, N. A. Henein, W. Bryzik, "Friction Losses in Multi-Cylinder Diesel
           Engines", SAE 2000-01-0921, 2000.
    .. [2] Rezeka, Henein, SAE 840179, 1984 (ring friction model family).
    .. [3] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
           1952.
    .. [4] M. Teodorescu, D. Taraza, N. A. Henein, W. Bryzik, "Simplified Elasto-Hydrodynamic
           Friction Model of the Cam-Tappet Contact", SAE 2003-01-0985, 2003.
    .. [5] D. Dowson, G. R. Higginson, "Elasto-Hydrodynamic Lubrication", Pergamon, 1966
           (minimum film thickness of a line contact).
    .. [6] J. A. Greenwood, J. H. Tripp, "The contact of two nominally flat rough surfaces",
           Proc. IMechE 185, 1970 (asperity load).
    .. [7] O. Reynolds, Phil. Trans. R. Soc. 177, 1886 (inclined plane slider, skirt film).
    .. [8] C. Barus, Am. J. Sci. 45, 1893 (pressure-viscosity); H. Eyring, J. Chem. Phys. 4,
           1936 (limiting shear stress).
    """
    ring_pre = np.empty((p.shape[0], p.shape[1], rings.shape[0], 3))
    ring_prepare(p, fp, rings, ring_pre)
    friction_pass(kin, cam_node, cam_data, p, ring_pre, omega, fp, tab_main, tab_be, base, out)


def friction_torques(cfg: EngineConfig, crank_angle_rad, omega_rad_s, crank_pressures_pa, *,
                     friction_scales: dict | None = None, crankcase_pressure_pa: float = 1.0e5,
                     params: FrictionParams | None = None) -> dict[str, np.ndarray]:
    """Detailed friction torque [N m] by group at arbitrary crank angles.

    ``crank_angle_rad`` (M,), ``omega_rad_s`` (M,) or scalar, ``crank_pressures_pa`` (n_cyl, M):
    the pressure of every cylinder at these crank angles. Returns {group: (M,)} and "total".

    Parameters
    ----------
    cfg : EngineConfig
        The engine.
    crank_angle_rad : float or array_like
        Crank angles, 0 = cylinder 1 firing TDC, in radians.
    omega_rad_s : float or array_like
        Crank speed, in radians per second (> 0).
    crank_pressures_pa : array_like
        Pressure of every cylinder at these angles (n_cyl, M), in pascals.
    friction_scales : dict or None, optional
        Group name to scale factor (dimensionless).
    crankcase_pressure_pa : float, optional
        Crankcase pressure, in pascals; default 1e5.
    params : FrictionParams or None, optional
        Prepared parameters; default built from ``cfg``.

    Returns
    -------
    dict of str to numpy.ndarray
        Torque of each group (ring, skirt, bearing, valvetrain, aux) and ``total``, in
        newton metres.

    Raises
    ------
    FrictionModelError
        For a bad speed or pressure shape.

    Notes
    -----
    [U] The Taraza papers were confirmed to exist but their equations were not found;
    the structure follows the Wayne State (Rezeka-Henein) model family from the literature,
    and C_h, f_b and the transition duty are calibration constants (the SAE number of the
    Taraza paper is from memory).
    [U] The Teodorescu et al. paper was not found; its structure (EHL viscous shear plus
    Greenwood-Tripp boundary load) is from the literature and its constants are typical
    values. The flat-follower kinematics were derived here.

    References
    ----------
    .. [1] D. Taraza, N. A. Henein, W. Bryzik, "Friction Losses in Multi-Cylinder Diesel
           Engines", SAE 2000-01-0921, 2000.
    .. [2] Rezeka, Henein, SAE 840179, 1984 (ring friction model family).
    .. [3] F. W. Ocvirk, "Short-bearing approximation for full journal bearings", NACA TN 2808,
           1952.
    .. [4] M. Teodorescu, D. Taraza, N. A. Henein, W. Bryzik, "Simplified Elasto-Hydrodynamic
           Friction Model of the Cam-Tappet Contact", SAE 2003-01-0985, 2003.
    .. [5] D. Dowson, G. R. Higginson, "Elasto-Hydrodynamic Lubrication", Pergamon, 1966
           (minimum film thickness of a line contact).
    .. [6] J. A. Greenwood, J. H. Tripp, "The contact of two nominally flat rough surfaces",
           Proc. IMechE 185, 1970 (asperity load).
    .. [7] O. Reynolds, Phil. Trans. R. Soc. 177, 1886 (inclined plane slider, skirt film).
    .. [8] C. Barus, Am. J. Sci. 45, 1893 (pressure-viscosity); H. Eyring, J. Chem. Phys. 4,
           1936 (limiting shear stress).
    """
    phi = np.atleast_1d(np.asarray(crank_angle_rad, dtype=np.float64))
    om = np.broadcast_to(np.asarray(omega_rad_s, dtype=np.float64), phi.shape).copy()
    if np.any(~np.isfinite(om)) or np.any(om <= 0):
        raise FrictionModelError("omega_rad_s must be finite and > 0")
    p = np.asarray(crank_pressures_pa, dtype=np.float64)
    if p.ndim == 1:
        p = p[:, None]
    if p.shape != (cfg.engine.cylinders, phi.size):
        raise FrictionModelError(f"crank_pressures_pa must be (n_cyl, {phi.size}), got {p.shape}")
    fpar = params or FrictionParams.from_config(cfg, None, crankcase_pressure_pa)
    vec = fpar.with_scales(friction_scales)
    kin, cam_node, cam_data = node_geometry(cfg, fpar, phi)
    out = np.empty((phi.size, N_GROUPS))
    friction_trace_kernel(kin, cam_node, cam_data, np.ascontiguousarray(p.T), om, vec, fpar.rings, fpar.main.table,
                          fpar.bigend.table, OCVIRK_TABLE, out)
    res = {g: out[:, j].copy() for j, g in enumerate(GROUPS)}
    res["total"] = out.sum(axis=1)
    return res


# --------------------------------------------------------------------------------------
# mean-value model and FMEP
# --------------------------------------------------------------------------------------

def chen_flynn_fmep_pa(cfg: EngineConfig, peak_pressure_pa: float, speed_rpm: float) -> float:
    """FMEP [Pa] = A + B p_max + C c_m + D c_m^2 (bar, bar, m/s), Chen-Flynn form.

    Parameters
    ----------
    cfg : EngineConfig
        The engine (stroke, ``friction.chen_flynn_*`` constants).
    peak_pressure_pa : float
        Mean peak cylinder pressure, in pascals (> 0).
    speed_rpm : float
        Engine speed, in revolutions per minute (> 0).

    Returns
    -------
    float
        Friction mean effective pressure, in pascals.

    Raises
    ------
    FrictionModelError
        For a non-positive pressure or speed.

    Notes
    -----
    [U] The form is confirmed in several codes; the default constants (0.4 bar, 0.005,
    0.09 bar s/m, 9e-4 bar s^2/m^2) are commonly used values, not confirmed as those of the
    1965 paper, which was about a diesel research engine.

    References
    ----------
    .. [1] S. K. Chen, P. F. Flynn, "Development of a Single Cylinder Compression Ignition
           Research Engine", SAE 650733, 1965.
    """
    if not math.isfinite(peak_pressure_pa) or peak_pressure_pa <= 0:
        raise FrictionModelError(f"peak pressure must be finite and > 0, got {peak_pressure_pa}")
    if not math.isfinite(speed_rpm) or speed_rpm <= 0:
        raise FrictionModelError(f"speed_rpm must be finite and > 0, got {speed_rpm}")
    f = cfg.friction
    c_m = 2.0 * cfg.engine.stroke_m * speed_rpm / 60.0
    fmep_bar = (f.chen_flynn_a_bar + f.chen_flynn_b * peak_pressure_pa * 1e-5 + f.chen_flynn_c_bar_s_m * c_m
                + f.chen_flynn_d_bar_s2_m2 * c_m * c_m)
    return fmep_bar * 1e5


def mean_torque_from_mep_nm(cfg: EngineConfig, mep_pa: float) -> float:
    """Four-stroke mean torque of a mean effective pressure: MEP V_h,tot / (4 pi).

    Parameters
    ----------
    cfg : EngineConfig
        The engine (displacement and cylinders).
    mep_pa : float
        Mean effective pressure, in pascals.

    Returns
    -------
    float
        Mean torque, in newton metres.

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 2 (mean effective pressure and torque of a four-stroke engine).
    """
    return mep_pa * cfg.engine.displacement_m3 * cfg.engine.cylinders / (4.0 * math.pi)


