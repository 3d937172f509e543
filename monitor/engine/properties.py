"""Gas-property tables for the cylinder model: fresh charge, frozen products, equilibrium burned gas.

Built once per (fuel, lambda) at start-up by :func:`build_gas_tables` and read in the hot loop
by the numba lookups :func:`fresh_props`, :func:`products_props`, :func:`burned_props`.

Energy basis: every u and h is absolute (NASA-9: h(298.15 K) = enthalpy of formation), per kg
of mixture, for the same kg of elements. Hence u_fresh(T) - u_burned(T, p) at equal T is the
chemical energy released by burning 1 kg of charge, and the cylinder model needs no LHV.

Compositions: fresh charge = fuel vapour + dry air at lambda (frozen); products = complete
combustion (:func:`monitor.engine.thermo.complete_combustion_products`, rich: water-gas shift
frozen at 1740 K), frozen, used for residual gas; burned = Olikara-Borman equilibrium
(:mod:`monitor.engine.equilibrium`, NASA-9 Kp) with its analytic partial derivatives.

Table layout (SI): ``meta = [t0_k, dt_k, n_t, lnp0, dlnp, n_p, r_fresh, r_products]`` with
nodes T_i = t0 + i dt (i < n_t) and ln p_j = lnp0 + j dlnp (j < n_p, p in Pa);
``fresh``/``products`` rows (u, cv, h)[i]; ``burned`` rows (u, R, du/dT, du/dp, dR/dT, dR/dp)[i, j].

Interpolation: frozen tables use a cubic Hermite spline in T through the node values and
node slopes cv = du/dT, so cv is the exact T-derivative of the returned u (C1). Burned-gas u
and R use a bicubic Hermite patch in (T, ln p) built from the node values, the analytic node
derivatives du/dT, p du/dp (and likewise for R), and cross derivatives d(p du/dp)/dT from
central differences along T. The returned du_dT, du_dp, dr_dT, dr_dp are therefore the exact
partial derivatives of the returned u and R, continuous everywhere (C1 surface), which is what
a fixed-step integrator of the two-zone equations needs. Outside the table: values continue
linearly in T with the end slope (so u(T) stays monotonic); pressure is clamped to the table
range (p <= 0 counts as below) and the boundary slopes are returned. Lookups never raise; a
NaN temperature or pressure gives NaN results.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .equilibrium import (
    BURNED_SPECIES,
    KP_NASA9,
    P_MAX_PA,
    P_MIN_PA,
    T_MAX_K,
    T_MIN_K,
    STATUS_OK,
    ElementAmounts,
    EquilibriumError,
    burned_state,
    burned_species_set,
)
from .thermo import (
    R_UNIVERSAL_J_MOLK,
    Fuel,
    ThermoError,
    as_fuel,
    complete_combustion_products,
    fresh_charge,
    frozen_mass_props,
    fuel_mass_fraction,
    lower_heating_value_j_kg,
    species_set,
    stoich_air_fuel_ratio,
)


class GasTableError(ThermoError):
    """Bad table request (grid, lambda, fuel)."""


@dataclass(frozen=True)
class GasTables:
    """Gas-property tables of one fuel at one lambda (layout in the module docstring).

    Energies are absolute (NASA-9 basis), per kilogram of mixture; see
    :func:`build_gas_tables`.
    """

    lambda_: float
    fuel_mass_fraction: float        # kg fuel per kg fresh charge (fuel+air)
    lower_heating_value_j_kg: float  # of the fuel (vapour), from the NASA data
    stoich_air_fuel_ratio: float
    meta: np.ndarray      # float64[8]: [t0_k, dt_k, n_t, lnp0 (ln Pa), dlnp, n_p, r_fresh_j_kgk, r_products_j_kgk]
    fresh: np.ndarray     # float64[3, n_t]: rows u_j_kg, cv_j_kgk, h_j_kg of fresh charge (fuel vapour + air), frozen
    products: np.ndarray  # float64[3, n_t]: same for complete-combustion products (frozen residual gas)
    burned: np.ndarray    # float64[6, n_t, n_p]: u_j_kg, r_j_kgk, du_dT, du_dp, dr_dT, dr_dp of equilibrium burned gas

    @property
    def t_nodes_k(self) -> np.ndarray:
        """Temperature nodes of the tables, in kelvin."""
        return self.meta[0] + self.meta[1] * np.arange(int(self.meta[2]))

    @property
    def p_nodes_pa(self) -> np.ndarray:
        """Pressure nodes of the burned-gas table, in pascals (uniform in ln p)."""
        return np.exp(self.meta[3] + self.meta[4] * np.arange(int(self.meta[5])))

    @property
    def r_fresh_j_kgk(self) -> float:
        """Specific gas constant of the fresh charge, in joules per kilogram and kelvin."""
        return float(self.meta[6])

    @property
    def r_products_j_kgk(self) -> float:
        """Specific gas constant of the frozen complete-combustion products, in J/(kg K)."""
        return float(self.meta[7])


# ---------------------------------------------------------------------------------------
# Lookups (hot path)
# ---------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _t_cell(meta, t_k):
    """(i, tau, dt, below, above): T cell index, local coordinate in [0, 1] (clamped)."""
    t0 = meta[0]
    dt = meta[1]
    n_t = int(meta[2])
    s = (t_k - t0) / dt
    if not (s >= 0.0):  # also catches NaN
        return 0, 0.0, dt, True, False
    if s >= n_t - 1:
        return n_t - 2, 1.0, dt, False, True
    i = int(s)
    if i > n_t - 2:
        i = n_t - 2
    return i, s - i, dt, False, False


@njit(cache=True, nogil=True)
def _hermite(y0, d0, y1, d1, tau, dt):
    """Cubic Hermite value and x-derivative on one cell of width dt."""
    t2 = tau * tau
    t3 = t2 * tau
    y = ((2.0 * t3 - 3.0 * t2 + 1.0) * y0 + (t3 - 2.0 * t2 + tau) * dt * d0
         + (-2.0 * t3 + 3.0 * t2) * y1 + (t3 - t2) * dt * d1)
    dy = ((6.0 * t2 - 6.0 * tau) * (y0 - y1) / dt + (3.0 * t2 - 4.0 * tau + 1.0) * d0
          + (3.0 * t2 - 2.0 * tau) * d1)
    return y, dy


@njit(cache=True, nogil=True)
def _frozen_lookup(meta, tab, t_k, r):
    i, tau, dt, below, above = _t_cell(meta, t_k)
    if below:
        u = tab[0, 0] + tab[1, 0] * (t_k - meta[0])
        cv = tab[1, 0]
    elif above:
        n = int(meta[2]) - 1
        u = tab[0, n] + tab[1, n] * (t_k - (meta[0] + n * dt))
        cv = tab[1, n]
    else:
        u, cv = _hermite(tab[0, i], tab[1, i], tab[0, i + 1], tab[1, i + 1], tau, dt)
    return u, cv, u + r * t_k


@njit(cache=True, nogil=True)
def fresh_props(meta, fresh, t_k):
    """(u_j_kg, cv_j_kgk, h_j_kg) of the fresh charge (fuel vapour + air, frozen) at ``t_k``.

    Cubic Hermite in T through the node values and node slopes cv, linear continuation
    outside the table.

    Parameters
    ----------
    meta : numpy.ndarray
        Table grid description ``GasTables.meta``.
    fresh : numpy.ndarray
        Table ``GasTables.fresh`` (3, n_t).
    t_k : float
        Temperature, in kelvin.

    Returns
    -------
    tuple of float
        u [J/kg], cv [J/(kg K)] and h [J/kg], absolute (NASA-9) energy basis.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002 (node values).
    .. [2] Interpolation derived here (cubic Hermite, so cv is the exact derivative of u).
    """
    return _frozen_lookup(meta, fresh, t_k, meta[6])


@njit(cache=True, nogil=True)
def products_props(meta, products, t_k):
    """(u_j_kg, cv_j_kgk, h_j_kg) of the frozen complete-combustion products at ``t_k``.

    Parameters
    ----------
    meta : numpy.ndarray
        Table grid description ``GasTables.meta``.
    products : numpy.ndarray
        Table ``GasTables.products`` (3, n_t).
    t_k : float
        Temperature, in kelvin.

    Returns
    -------
    tuple of float
        u [J/kg], cv [J/(kg K)] and h [J/kg], absolute (NASA-9) energy basis.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002 (node values).
    .. [2] Interpolation derived here (cubic Hermite, so cv is the exact derivative of u).
    """
    return _frozen_lookup(meta, products, t_k, meta[7])


@njit(cache=True, nogil=True)
def _hermite_basis(x):
    """Cubic Hermite basis on [0, 1]: values (h00, h10, h01, h11) and their x-derivatives."""
    x2 = x * x
    x3 = x2 * x
    return (2.0 * x3 - 3.0 * x2 + 1.0, x3 - 2.0 * x2 + x, -2.0 * x3 + 3.0 * x2, x3 - x2,
            6.0 * x2 - 6.0 * x, 3.0 * x2 - 4.0 * x + 1.0, -6.0 * x2 + 6.0 * x, 3.0 * x2 - 2.0 * x)


@njit(cache=True, nogil=True)
def _bicubic(burned, kv, kt, kp, i, j, tau, w, dt, dl, p_lo, p_hi, n_t):
    """Bicubic Hermite patch in (T, ln p) of row ``kv`` with T-slope row ``kt``, p-slope row ``kp``.

    Node data: value f, f_T = row kt, f_lnp = p * row kp, and the cross derivative
    f_T,lnp = d(p * row kp)/dT by central differences along T (one-sided at the ends).
    Returns (f, df/dT, df/dlnp, d2f/dT dlnp) at (tau, w) of cell (i, j).
    """
    a0, a1, a2, a3, da0, da1, da2, da3 = _hermite_basis(tau)
    b0, b1, b2, b3, db0, db1, db2, db3 = _hermite_basis(w)
    f = 0.0
    ft = 0.0
    fl = 0.0
    ftl = 0.0
    for ii in range(2):
        n = i + ii
        av = a0 if ii == 0 else a2
        asl = a1 if ii == 0 else a3
        dav = da0 if ii == 0 else da2
        dasl = da1 if ii == 0 else da3
        for jj in range(2):
            c = j + jj
            pn = p_lo if jj == 0 else p_hi
            bv = b0 if jj == 0 else b2
            bsl = b1 if jj == 0 else b3
            dbv = db0 if jj == 0 else db2
            dbsl = db1 if jj == 0 else db3
            v = burned[kv, n, c]
            vt = burned[kt, n, c] * dt
            vl = burned[kp, n, c] * pn * dl
            if n == 0:
                cr = (burned[kp, 1, c] - burned[kp, 0, c]) / dt
            elif n == n_t - 1:
                cr = (burned[kp, n, c] - burned[kp, n - 1, c]) / dt
            else:
                cr = (burned[kp, n + 1, c] - burned[kp, n - 1, c]) / (2.0 * dt)
            vtl = cr * pn * dt * dl
            f += av * bv * v + asl * bv * vt + av * bsl * vl + asl * bsl * vtl
            ft += dav * bv * v + dasl * bv * vt + dav * bsl * vl + dasl * bsl * vtl
            fl += av * dbv * v + asl * dbv * vt + av * dbsl * vl + asl * dbsl * vtl
            ftl += dav * dbv * v + dasl * dbv * vt + dav * dbsl * vl + dasl * dbsl * vtl
    return f, ft / dt, fl / dl, ftl / (dt * dl)


@njit(cache=True, nogil=True)
def burned_props(meta, burned, t_k, p_pa):
    """(u, r, du_dT, du_dp, dr_dT, dr_dp) of equilibrium burned gas at (t_k, p_pa).

    Units: J/kg, J/(kg K), J/(kg K), J/(kg Pa), J/(kg K^2), J/(kg K Pa). Bicubic Hermite in
    (T, ln p): the four derivatives are the exact partial derivatives of the returned u and r.
    Beyond the T range: linear continuation with the end slope; beyond the p range: values
    and slopes of the boundary (p clamped). NaN in, NaN out.

    Parameters
    ----------
    meta : numpy.ndarray
        Table grid description ``GasTables.meta``.
    burned : numpy.ndarray
        Table ``GasTables.burned`` (6, n_t, n_p).
    t_k : float
        Temperature, in kelvin.
    p_pa : float
        Pressure, in pascals.

    Returns
    -------
    tuple of float
        u [J/kg], R [J/(kg K)], du/dT [J/(kg K)], du/dp [J/(kg Pa)], dR/dT [J/(kg K^2)],
        dR/dp [J/(kg K Pa)].

    References
    ----------
    .. [1] C. Olikara, G. L. Borman, "A Computer Program for Calculating Properties of
           Equilibrium Combustion Products with Some Applications to I.C. Engines",
           SAE 750468, 1975 (equilibrium species set; node values from the NASA-9 Gibbs energies).
    .. [2] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    .. [3] Interpolation derived here (bicubic Hermite patch in T and ln p).
    """
    if p_pa != p_pa or t_k != t_k:
        nan = math.nan
        return nan, nan, nan, nan, nan, nan
    t0 = meta[0]
    dt = meta[1]
    n_t = int(meta[2])
    lnp0 = meta[3]
    dl = meta[4]
    n_p = int(meta[5])
    s = (t_k - t0) / dt
    if not (s >= 0.0):  # below the range, or NaN
        i = 0
        tau = 0.0
        ext = t_k - t0
    elif s >= n_t - 1:
        i = n_t - 2
        tau = 1.0
        ext = t_k - (t0 + (n_t - 1) * dt)
    else:
        i = int(s)
        if i > n_t - 2:
            i = n_t - 2
        tau = s - i
        ext = 0.0
    sp = (math.log(p_pa) - lnp0) / dl if p_pa > 0.0 else -1.0
    clamped = True
    if not (sp >= 0.0):
        j = 0
        w = 0.0
    elif sp >= n_p - 1:
        j = n_p - 2
        w = 1.0
    else:
        j = int(sp)
        if j > n_p - 2:
            j = n_p - 2
        w = sp - j
        clamped = False
    p_lo = math.exp(lnp0 + j * dl)
    p_hi = math.exp(lnp0 + (j + 1) * dl)
    p_eff = p_pa if not clamped else math.exp(lnp0 + (j + w) * dl)
    u, ut, ul, utl = _bicubic(burned, 0, 2, 3, i, j, tau, w, dt, dl, p_lo, p_hi, n_t)
    r, rt, rl, rtl = _bicubic(burned, 1, 4, 5, i, j, tau, w, dt, dl, p_lo, p_hi, n_t)
    if ext != 0.0:
        u += ut * ext
        r += rt * ext
        ul += utl * ext
        rl += rtl * ext
    return u, r, ut, ul / p_eff, rt, rl / p_eff


# ---------------------------------------------------------------------------------------
# Building
# ---------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _fill_frozen(coeffs, x, mm, t0, dt, n_t, out):
    for i in range(n_t):
        u, cv, h = frozen_mass_props(coeffs, x, mm, t0 + i * dt)
        out[0, i] = u
        out[1, i] = cv
        out[2, i] = h


@njit(cache=True, nogil=True)
def _fill_burned(coeffs, bred, b_ar, t0, dt, n_t, lnp0, dlnp, n_p, kp_mode, out):
    n = np.empty(12)
    res = np.empty(8)
    n_fail = 0
    for i in range(n_t):
        t = t0 + i * dt
        for j in range(n_p):
            status, _it = burned_state(coeffs, bred, b_ar, t, math.exp(lnp0 + j * dlnp), kp_mode, n, res)
            if status != STATUS_OK:
                n_fail += 1
            for k in range(6):
                out[k, i, j] = res[k]
    return n_fail


def _frozen_arrays(mole_fractions: dict[str, float]):
    names = tuple(sorted(mole_fractions))
    ss = species_set(names)
    x = np.array([mole_fractions[n] for n in names])
    mm = float(np.dot(x, ss.molar_mass_kg_mol))
    return ss.coeffs, x, mm


@functools.lru_cache(maxsize=32)
def _build_cached(fuel: Fuel, lambda_: float, t_min_k: float, t_max_k: float, dt_k: float,
                  p_min_pa: float, p_max_pa: float, n_p: int) -> GasTables:
    n_t = int(round((t_max_k - t_min_k) / dt_k)) + 1
    lnp0 = math.log(p_min_pa)
    dlnp = (math.log(p_max_pa) - lnp0) / (n_p - 1)
    fresh_x = fresh_charge(fuel, lambda_)
    prod_x = complete_combustion_products(fuel, lambda_)
    fresh = np.empty((3, n_t))
    products = np.empty((3, n_t))
    c, x, mm_f = _frozen_arrays(fresh_x)
    _fill_frozen(c, x, mm_f, t_min_k, dt_k, n_t, fresh)
    c, x, mm_p = _frozen_arrays(prod_x)
    _fill_frozen(c, x, mm_p, t_min_k, dt_k, n_t, products)
    el = ElementAmounts.from_fuel(fuel, lambda_)
    burned = np.empty((6, n_t, n_p))
    n_fail = _fill_burned(burned_species_set().coeffs, el.reduced(), el.ar, t_min_k, dt_k, n_t,
                          lnp0, dlnp, n_p, KP_NASA9, burned)
    if n_fail:
        raise EquilibriumError(f"equilibrium failed at {n_fail} table nodes (lambda {lambda_})")
    meta = np.array([t_min_k, dt_k, float(n_t), lnp0, dlnp, float(n_p),
                     R_UNIVERSAL_J_MOLK / mm_f, R_UNIVERSAL_J_MOLK / mm_p])
    for a in (meta, fresh, products, burned):
        a.setflags(write=False)
    return GasTables(
        lambda_=float(lambda_),
        fuel_mass_fraction=fuel_mass_fraction(fuel, lambda_),
        lower_heating_value_j_kg=lower_heating_value_j_kg(fuel),
        stoich_air_fuel_ratio=stoich_air_fuel_ratio(fuel),
        meta=meta, fresh=fresh, products=products, burned=burned,
    )


def build_gas_tables(fuel, lambda_: float, *, t_min_k=200.0, t_max_k=3500.0, dt_k=5.0,
                     p_min_pa=2e4, p_max_pa=3e7, n_p=48) -> GasTables:
    """Property tables for a fuel (``cfg.fuel``, a whole ``EngineConfig`` or a :class:`Fuel`) at lambda.

    Cached per (fuel, lambda, grid): repeated calls return the same (read-only) object.
    Raises :class:`GasTableError` for a bad grid or lambda outside 0.5..2.

    Parameters
    ----------
    fuel : Fuel, FuelTable or EngineConfig
        The fuel surrogate or what holds it.
    lambda_ : float
        Air-fuel equivalence ratio, in [0.5, 2] (dimensionless).
    t_min_k, t_max_k : float, optional
        Temperature range of the tables, in kelvin (default 200-3500).
    dt_k : float, optional
        Temperature step, in kelvin (default 5).
    p_min_pa, p_max_pa : float, optional
        Pressure range of the burned-gas table, in pascals (default 2e4-3e7).
    n_p : int, optional
        Number of pressure nodes (uniform in ln p), default 48.

    Returns
    -------
    GasTables
        Fresh-charge, frozen-product and equilibrium burned-gas tables with the fuel mass
        fraction, lower heating value [J/kg] and stoichiometric air/fuel ratio.

    Raises
    ------
    GasTableError
        For a bad grid or lambda.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    .. [2] C. Olikara, G. L. Borman, "A Computer Program for Calculating Properties of
           Equilibrium Combustion Products with Some Applications to I.C. Engines",
           SAE 750468, 1975.
    .. [3] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, sect. 4.2 (rich residual gas frozen at 1740 K).
    """
    fu = as_fuel(fuel)
    lam = float(lambda_)
    if not (math.isfinite(lam) and 0.5 <= lam <= 2.0):
        raise GasTableError(f"lambda must be in [0.5, 2.0] for the burned-gas tables, got {lambda_!r}")
    vals = dict(t_min_k=t_min_k, t_max_k=t_max_k, dt_k=dt_k, p_min_pa=p_min_pa, p_max_pa=p_max_pa)
    for k, v in vals.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise GasTableError(f"{k} must be a finite number > 0, got {v!r}")
    if not T_MIN_K <= t_min_k < t_max_k <= T_MAX_K:
        raise GasTableError(f"need {T_MIN_K:g} <= t_min_k < t_max_k <= {T_MAX_K:g} K, got {t_min_k}, {t_max_k}")
    if dt_k > (t_max_k - t_min_k) / 2:
        raise GasTableError(f"dt_k {dt_k} K too coarse for the range {t_min_k}..{t_max_k} K (need >= 3 nodes)")
    if abs((t_max_k - t_min_k) / dt_k - round((t_max_k - t_min_k) / dt_k)) > 1e-9:
        raise GasTableError(f"(t_max_k - t_min_k) / dt_k must be a whole number, got {(t_max_k - t_min_k) / dt_k}")
    if not P_MIN_PA <= p_min_pa < p_max_pa <= P_MAX_PA:
        raise GasTableError(f"need {P_MIN_PA:g} <= p_min_pa < p_max_pa <= {P_MAX_PA:g} Pa, got {p_min_pa}, {p_max_pa}")
    if isinstance(n_p, bool) or not isinstance(n_p, int) or n_p < 2:
        raise GasTableError(f"n_p must be an integer >= 2, got {n_p!r}")
    return _build_cached(fu, lam, float(t_min_k), float(t_max_k), float(dt_k), float(p_min_pa),
                         float(p_max_pa), int(n_p))


def table_error(tables: GasTables, fuel, *, n: int = 400, seed: int = 0,
                t_range_k: tuple[float, float] | None = None,
                p_range_pa: tuple[float, float] | None = None) -> dict[str, float]:
    """Largest table-vs-direct errors of the burned-gas lookup at ``n`` random off-node points.

    Direct values come from :func:`monitor.engine.equilibrium.equilibrate`. Returns the max
    absolute u error [J/kg], max relative errors of R, du_dT, dR_dT, the max of
    |du_dp error| / max|du_dp| and the same for dR_dp, and the max frozen-table u errors.
    Not for the hot path (one equilibrium solve per point).

    Parameters
    ----------
    tables : GasTables
        The tables to check.
    fuel : Fuel, FuelTable or EngineConfig
        The fuel the tables were built for.
    n : int, optional
        Number of random points, default 400.
    seed : int, optional
        Seed of the random generator, default 0.
    t_range_k : tuple of float or None, optional
        Temperature range of the points, in kelvin; default the table range.
    p_range_pa : tuple of float or None, optional
        Pressure range, in pascals; default the table range.

    Returns
    -------
    dict of str to float
        Error measures (J/kg for absolute u errors, dimensionless for the relative ones) and
        ``n_points``.

    References
    ----------
    No formula: a numerical check of the tables against :func:`equilibrate`.
    """
    from .equilibrium import equilibrate
    from .thermo import mixture_properties

    fu = as_fuel(fuel)
    rng = np.random.default_rng(seed)
    t_lo, t_hi = t_range_k or (float(tables.meta[0]), float(tables.t_nodes_k[-1]))
    p_lo, p_hi = p_range_pa or (float(tables.p_nodes_pa[0]), float(tables.p_nodes_pa[-1]))
    ts = rng.uniform(t_lo, t_hi, n)
    ps = np.exp(rng.uniform(math.log(p_lo), math.log(p_hi), n))
    got = np.array([burned_props(tables.meta, tables.burned, t, p) for t, p in zip(ts, ps)])
    rows = []
    for t, p in zip(ts, ps):
        st = equilibrate(fu, tables.lambda_, t, p)
        rows.append((st.u_j_kg, st.r_j_kgk, st.du_dt_j_kgk, st.du_dp_j_kgpa, st.dr_dt_j_kgk2, st.dr_dp_j_kgkpa))
    ref = np.array(rows)
    fx = fresh_charge(fu, tables.lambda_)
    px = complete_combustion_products(fu, tables.lambda_)
    fr = max(abs(fresh_props(tables.meta, tables.fresh, t)[0] - mixture_properties(fx, t).u_j_kg) for t in ts[:50])
    pr = max(abs(products_props(tables.meta, tables.products, t)[0] - mixture_properties(px, t).u_j_kg) for t in ts[:50])
    return {
        "u_abs_j_kg": float(np.max(np.abs(got[:, 0] - ref[:, 0]))),
        "u_rel_to_cv_t": float(np.max(np.abs(got[:, 0] - ref[:, 0]) / (ref[:, 2] * ts))),
        "r_rel": float(np.max(np.abs(got[:, 1] / ref[:, 1] - 1.0))),
        "du_dt_rel": float(np.max(np.abs(got[:, 2] / ref[:, 2] - 1.0))),
        "dr_dt_rel": float(np.max(np.abs(got[:, 4] - ref[:, 4]) / np.max(np.abs(ref[:, 4])))),
        "du_dp_rel_to_max": float(np.max(np.abs(got[:, 3] - ref[:, 3])) / np.max(np.abs(ref[:, 3]))),
        "dr_dp_rel_to_max": float(np.max(np.abs(got[:, 5] - ref[:, 5])) / np.max(np.abs(ref[:, 5]))),
        "fresh_u_abs_j_kg": float(fr),
        "products_u_abs_j_kg": float(pr),
        "n_points": int(n),
    }


__all__ = [
    "BURNED_SPECIES", "GasTables", "GasTableError", "build_gas_tables",
    "fresh_props", "products_props", "burned_props", "table_error",
]
