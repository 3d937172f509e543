"""Ideal-gas thermodynamic properties from NASA 9-coefficient polynomials, and the fuel/air side.

Source of the polynomials: B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients
for Calculating Thermodynamic Properties of Individual Species", NASA/TP-2002-211556
(the CEA ``thermo.inp`` records shipped in ``data/nasa9_thermo_subset.inp``). Per
temperature interval, with the standard state p = 1 bar:

    cp/R    = a1 T^-2 + a2 T^-1 + a3 + a4 T + a5 T^2 + a6 T^3 + a7 T^4
    h/(R T) = -a1 T^-2 + a2 ln(T)/T + a3 + a4 T/2 + a5 T^2/3 + a6 T^3/4 + a7 T^4/5 + b1/T
    s/R     = -a1 T^-2/2 - a2/T + a3 ln T + a4 T + a5 T^2/2 + a6 T^3/3 + a7 T^4/4 + b2

(the enthalpy integration constant b1 places h on the absolute basis where h(298.15 K) is
the enthalpy of formation). Mixtures are ideal: molar cp, h are mole-fraction averages,
u_i = h_i - R T, and the entropy has the mixing term s_i = s_i° - R ln(x_i p / p°).

Fresh charge: fuel vapour + dry air. The dry-air composition used everywhere is the
standard one (mole fractions N2 0.78084, O2 0.209476, Ar 0.00934, CO2 0.000314,
renormalised to sum 1); with it the stoichiometric air/fuel ratio of iso-octane is 15.13
(Heywood, *Internal Combustion Engine Fundamentals*, eq. 3.9 gives the same for
M_air = 28.96). Fuel blends are surrogates of the NASA species iso-octane, n-heptane,
toluene and ethanol, mixed by liquid volume.

Hot paths are numba kernels working on a coefficient array ``coeffs[n_species, 3, 10]``
that holds per interval ``a1..a7, b1, b2, T_high`` (see :class:`SpeciesSet`).
"""
from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources

import numpy as np
from numba import njit
from ..errors import MonitorError

R_UNIVERSAL_J_MOLK = 8.314462618  # CODATA 2018, same as Cantera
P_STANDARD_PA = 1.0e5  # NASA-9 standard state (1 bar)
T_REFERENCE_K = 298.15
NASA9_RESOURCE = "nasa9_thermo_subset.inp"

#: Species names as spelled in the NASA file.
NASA9_SPECIES = (
    "N2", "O2", "Ar", "H2O", "CO2", "CO", "H2", "OH", "H", "O", "NO", "N",
    "C8H18,isooctane", "C2H5OH", "C7H16,n-heptane", "C7H8",
)
ELEMENTS = ("C", "H", "O", "N", "Ar")

#: Standard dry air (mole fractions; renormalised to 1 in :data:`AIR_MOLE_FRACTIONS`).
_DRY_AIR_RAW = {"N2": 0.78084, "O2": 0.209476, "Ar": 0.00934, "CO2": 0.000314}
AIR_MOLE_FRACTIONS: dict[str, float] = {
    k: v / sum(_DRY_AIR_RAW.values()) for k, v in _DRY_AIR_RAW.items()
}

#: Liquid densities at about 15-20 degC used to turn blend volume fractions into moles.
FUEL_LIQUID_DENSITY_KG_M3 = {
    "C8H18,isooctane": 692.0,
    "C2H5OH": 789.0,
    "C7H16,n-heptane": 684.0,
    "C7H8": 867.0,
}
ETHANOL = "C2H5OH"
ISOOCTANE = "C8H18,isooctane"

#: Fuel formulas (C, H, O, N atoms per molecule) the engine file may name, and their species.
_FORMULA_SPECIES = {
    (8.0, 18.0, 0.0, 0.0): ISOOCTANE,
    (7.0, 16.0, 0.0, 0.0): "C7H16,n-heptane",
    (7.0, 8.0, 0.0, 0.0): "C7H8",
    (2.0, 6.0, 1.0, 0.0): ETHANOL,
}


class ThermoError(MonitorError):
    """Bad thermodynamic input (unknown species, non-physical temperature, bad fuel...)."""


class Nasa9FormatError(ThermoError):
    """The NASA-9 text does not follow the fixed-column ``thermo.inp`` layout."""


# ---------------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Nasa9Interval:
    """One temperature interval of a NASA-9 record."""

    t_min_k: float
    t_max_k: float
    a: tuple[float, ...]  # a1..a7
    b1: float
    b2: float


@dataclass(frozen=True)
class Nasa9Species:
    """One NASA-9 record: name, elemental composition, molar mass, heat of formation, intervals."""

    name: str
    elements: tuple[tuple[str, float], ...]
    molar_mass_kg_mol: float
    h_formation_298_j_mol: float
    intervals: tuple[Nasa9Interval, ...]

    @property
    def composition(self) -> dict[str, float]:
        """Elemental composition as {element symbol: atoms per molecule}."""
        return dict(self.elements)


def _fortran_float(text: str, where: str) -> float:
    s = text.strip().replace("D", "E").replace("d", "e")
    if not s:
        return 0.0
    try:
        return float(s)
    except ValueError as exc:
        raise Nasa9FormatError(f"{where}: cannot read number {text!r}") from exc


def _element_symbol(sym: str) -> str:
    sym = sym.strip()
    return sym[0].upper() + sym[1:].lower() if sym else sym


def parse_nasa9(text: str) -> dict[str, Nasa9Species]:
    """Parse NASA-9 records in the CEA ``thermo.inp`` fixed-column layout.

    Layout (McBride et al. 2002, appendix A): line 1 name (cols 1-24) and comments; line 2
    number of intervals (cols 1-2), reference code, formula as five (symbol A2, count F6.2)
    pairs in cols 11-50, phase flag, molar mass [g/mol] and heat of formation [J/mol];
    per interval: range line (T_low, T_high in cols 1-22, exponents), then coefficient lines
    5D16.9 (a1..a5) and 2D16.9 + 16 blanks + 2D16.9 (a6, a7, b1, b2). Lines starting with
    ``!``, the ``thermo`` keyword with its line of global ranges, ``END ...`` lines and
    records with zero intervals (condensed species at one assigned temperature) are skipped.
    Only the standard exponent set (-2, -1, 0, 1, 2, 3, 4) is accepted.

    Parameters
    ----------
    text : str
        Contents of a ``thermo.inp``-style file.

    Returns
    -------
    dict of str to Nasa9Species
        The ideal-gas records by species name (molar mass in kg/mol, heat of formation in
        J/mol, temperatures in K).

    Raises
    ------
    Nasa9FormatError
        If the text does not follow the fixed-column layout.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002., appendix A (record layout).
    """
    lines = [ln.rstrip("\n") for ln in text.splitlines()]
    lines = [ln for ln in lines if ln.strip() and not ln.startswith("!")]
    out: dict[str, Nasa9Species] = {}
    i = 0
    while i < len(lines):
        head = lines[i]
        if head.split()[0].lower() == "thermo":
            i += 2  # keyword line + the line of global temperature ranges
            continue
        if head.strip().upper().startswith("END"):
            i += 1
            continue
        name = head[:24].split()[0]
        if i + 1 >= len(lines):
            raise Nasa9FormatError(f"{name}: record truncated after the name line")
        l2 = lines[i + 1].ljust(80)
        where = f"{name} (line 2)"
        try:
            n_int = int(l2[0:2])
        except ValueError as exc:
            raise Nasa9FormatError(f"{where}: bad interval count {l2[0:2]!r}") from exc
        elements: list[tuple[str, float]] = []
        for k in range(5):
            sym = _element_symbol(l2[10 + 8 * k: 12 + 8 * k])
            cnt = _fortran_float(l2[12 + 8 * k: 18 + 8 * k], where)
            if sym and cnt != 0.0:
                elements.append((sym, cnt))
        tail = l2[50:].split()
        if len(tail) < 3:
            raise Nasa9FormatError(f"{where}: expected phase, molar mass and heat of formation")
        molar_mass = _fortran_float(tail[1], where) * 1e-3
        hf = _fortran_float(tail[2], where)
        if n_int == 0:
            i += 3  # condensed species at one assigned temperature: not an ideal-gas record, skipped
            continue
        if n_int < 0:
            raise Nasa9FormatError(f"{name}: negative interval count {n_int}")
        if i + 2 + 3 * n_int > len(lines):
            raise Nasa9FormatError(f"{name}: record truncated, expected {n_int} intervals")
        intervals = []
        for k in range(n_int):
            r = lines[i + 2 + 3 * k].ljust(80)
            c1 = lines[i + 3 + 3 * k].ljust(80)
            c2 = lines[i + 4 + 3 * k].ljust(80)
            w = f"{name} interval {k + 1}"
            t_lo = _fortran_float(r[0:11], w)
            t_hi = _fortran_float(r[11:22], w)
            expo = [_fortran_float(r[23 + 5 * m: 28 + 5 * m], w) for m in range(7)]
            if expo != [-2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0]:
                raise Nasa9FormatError(f"{w}: unsupported exponents {expo}")
            a = [_fortran_float(c1[16 * m: 16 * (m + 1)], w) for m in range(5)]
            a += [_fortran_float(c2[0:16], w), _fortran_float(c2[16:32], w)]
            b1 = _fortran_float(c2[48:64], w)
            b2 = _fortran_float(c2[64:80], w)
            if not t_hi > t_lo > 0:
                raise Nasa9FormatError(f"{w}: bad temperature range {t_lo}..{t_hi}")
            intervals.append(Nasa9Interval(t_lo, t_hi, tuple(a), b1, b2))
        for k in range(1, n_int):
            if abs(intervals[k].t_min_k - intervals[k - 1].t_max_k) > 1e-6:
                raise Nasa9FormatError(f"{name}: temperature intervals are not contiguous")
        out[name] = Nasa9Species(name, tuple(elements), molar_mass, hf, tuple(intervals))
        i += 2 + 3 * n_int
    return out


@functools.lru_cache(maxsize=1)
def load_nasa9() -> dict[str, Nasa9Species]:
    """The shipped NASA-9 records (package data ``monitor/engine/data``).

    Returns
    -------
    dict of str to Nasa9Species
        The records of the species subset shipped with the package (cached).

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002 (the coefficients, as distributed in the NASA CEA ``thermo.inp``).
    """
    text = resources.files("monitor.engine").joinpath("data", NASA9_RESOURCE).read_text("utf-8")
    recs = parse_nasa9(text)
    missing = [s for s in NASA9_SPECIES if s not in recs]
    if missing:  # pragma: no cover - guards the package data
        raise Nasa9FormatError(f"package data lacks species {missing}")
    return recs


# ---------------------------------------------------------------------------------------
# Species sets and numba kernels
# ---------------------------------------------------------------------------------------

N_INTERVALS = 3


@dataclass(frozen=True, eq=False)
class SpeciesSet:
    """Species in a fixed order, with the arrays the numba kernels take.

    ``coeffs[k, i, :]`` = a1..a7, b1, b2, T_high of interval i of species k; species with
    fewer intervals repeat their last one. ``element_matrix[e, k]`` = atoms of element
    :data:`ELEMENTS` [e] in species k.
    """

    names: tuple[str, ...]
    molar_mass_kg_mol: np.ndarray
    coeffs: np.ndarray
    t_min_k: np.ndarray
    t_max_k: np.ndarray
    element_matrix: np.ndarray

    def index(self, name: str) -> int:
        """Position of a species in this set.

        Parameters
        ----------
        name : str
            Species name.

        Returns
        -------
        int
            Index into the set's arrays.

        Raises
        ------
        ThermoError
            If the species is not in the set.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise ThermoError(f"species {name!r} is not in this set {self.names}") from None

    def vector(self, mole_fractions: Mapping[str, float]) -> np.ndarray:
        """Mole-fraction vector in this set's order from a mapping (absent species = 0).

        Parameters
        ----------
        mole_fractions : Mapping[str, float]
            Mole fraction (dimensionless) by species name.

        Returns
        -------
        numpy.ndarray
            Mole fractions in the order of :attr:`names`.
        """
        x = np.zeros(len(self.names))
        for k, v in mole_fractions.items():
            x[self.index(k)] = float(v)
        return x


@functools.lru_cache(maxsize=16)
def species_set(names: tuple[str, ...] = NASA9_SPECIES) -> SpeciesSet:
    """A :class:`SpeciesSet` of the named NASA-9 species (cached; arrays are read-only).

    Parameters
    ----------
    names : tuple of str, optional
        Species names as spelled in the NASA file; default all shipped species.

    Returns
    -------
    SpeciesSet
        Coefficient array ``coeffs[k, i, :]`` = a1..a7, b1, b2, T_high of interval i,
        molar masses [kg/mol], temperature limits [K] and the element matrix.

    Raises
    ------
    ThermoError
        For an unknown species or an unsupported element.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    recs = load_nasa9()
    names = tuple(names)
    unknown = [n for n in names if n not in recs]
    if unknown:
        raise ThermoError(f"unknown species {unknown}; available: {sorted(recs)}")
    n = len(names)
    coeffs = np.zeros((n, N_INTERVALS, 10))
    mm = np.zeros(n)
    tmin = np.zeros(n)
    tmax = np.zeros(n)
    em = np.zeros((len(ELEMENTS), n))
    for k, nm in enumerate(names):
        r = recs[nm]
        mm[k] = r.molar_mass_kg_mol
        tmin[k] = r.intervals[0].t_min_k
        tmax[k] = r.intervals[-1].t_max_k
        for i in range(N_INTERVALS):
            iv = r.intervals[min(i, len(r.intervals) - 1)]
            coeffs[k, i, :7] = iv.a
            coeffs[k, i, 7] = iv.b1
            coeffs[k, i, 8] = iv.b2
            coeffs[k, i, 9] = iv.t_max_k if i < len(r.intervals) - 1 else np.inf
        for el, cnt in r.elements:
            if el not in ELEMENTS:
                raise ThermoError(f"{nm}: element {el} not supported")
            em[ELEMENTS.index(el), k] = cnt
    for arr in (coeffs, mm, tmin, tmax, em):
        arr.setflags(write=False)
    return SpeciesSet(names, mm, coeffs, tmin, tmax, em)


@njit(cache=True, nogil=True)
def species_thermo(coeffs, k, t_k):
    """(cp/R, h/(RT), s°/R) of species ``k`` at ``t_k`` [K] (NASA-9, McBride et al. 2002 eqs. 1-3).

    Below the first or above the last interval the nearest interval's polynomial is used.

    Parameters
    ----------
    coeffs : numpy.ndarray
        Coefficient array (n_species, 3, 10) of a :class:`SpeciesSet`.
    k : int
        Species index.
    t_k : float
        Temperature, in kelvin.

    Returns
    -------
    tuple of float
        Dimensionless cp/R, h/(R T) (absolute basis: h(298.15 K) = heat of formation) and
        standard-state (1 bar) entropy s°/R.

    Notes
    -----
    The NASA-9 OH data use the 2002 heat of formation (37.28 kJ/mol); older NASA-7 sets
    give about 39.35 kJ/mol.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    i = 0
    while i < N_INTERVALS - 1 and t_k > coeffs[k, i, 9]:
        i += 1
    c = coeffs[k, i]
    t = t_k
    ti = 1.0 / t
    ti2 = ti * ti
    lnt = math.log(t)
    t2 = t * t
    t3 = t2 * t
    t4 = t3 * t
    cp = c[0] * ti2 + c[1] * ti + c[2] + c[3] * t + c[4] * t2 + c[5] * t3 + c[6] * t4
    h = (-c[0] * ti2 + c[1] * lnt * ti + c[2] + c[3] * t / 2.0 + c[4] * t2 / 3.0
         + c[5] * t3 / 4.0 + c[6] * t4 / 5.0 + c[7] * ti)
    s = (-c[0] * ti2 / 2.0 - c[1] * ti + c[2] * lnt + c[3] * t + c[4] * t2 / 2.0
         + c[5] * t3 / 3.0 + c[6] * t4 / 4.0 + c[8])
    return cp, h, s


@njit(cache=True, nogil=True)
def mixture_thermo(coeffs, x, t_k):
    """Mole-fraction averages (cp/R, h/(RT), s°/R) of a mixture (no mixing entropy).

    Parameters
    ----------
    coeffs : numpy.ndarray
        Coefficient array (n_species, 3, 10) of a :class:`SpeciesSet`.
    x : numpy.ndarray
        Mole fractions in the set's order (dimensionless).
    t_k : float
        Temperature, in kelvin.

    Returns
    -------
    tuple of float
        Dimensionless cp/R, h/(R T) and s°/R of the ideal mixture, without the mixing and
        pressure terms of the entropy.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    cp = 0.0
    h = 0.0
    s = 0.0
    for k in range(x.shape[0]):
        if x[k] != 0.0:
            a, b, c = species_thermo(coeffs, k, t_k)
            cp += x[k] * a
            h += x[k] * b
            s += x[k] * c
    return cp, h, s


@njit(cache=True, nogil=True)
def frozen_mass_props(coeffs, x, molar_mass_mix, t_k):
    """(u, cv, h) [J/kg, J/(kg K), J/kg] of a frozen mixture of mole fractions ``x``.

    Parameters
    ----------
    coeffs : numpy.ndarray
        Coefficient array (n_species, 3, 10) of a :class:`SpeciesSet`.
    x : numpy.ndarray
        Mole fractions in the set's order (dimensionless).
    molar_mass_mix : float
        Molar mass of the mixture, in kilograms per mole.
    t_k : float
        Temperature, in kelvin.

    Returns
    -------
    tuple of float
        Specific internal energy u = h - R T [J/kg], cv = cp - R [J/(kg K)] and specific
        enthalpy h [J/kg], absolute basis.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    cp_r, h_rt, _s = mixture_thermo(coeffs, x, t_k)
    r = R_UNIVERSAL_J_MOLK / molar_mass_mix
    h = h_rt * r * t_k
    return h - r * t_k, (cp_r - 1.0) * r, h


# ---------------------------------------------------------------------------------------
# Python API: species
# ---------------------------------------------------------------------------------------


def _check_t(t_k) -> np.ndarray:
    t = np.asarray(t_k, dtype=float)
    if not np.all(np.isfinite(t)) or np.any(t <= 0.0):
        raise ThermoError(f"temperature must be finite and > 0 K, got {t_k!r}")
    return t


def _species_eval(name: str, t_k, which: int):
    ss = species_set()
    k = ss.index(name)
    t = _check_t(t_k)
    flat = np.array([species_thermo(ss.coeffs, k, float(v))[which] for v in t.ravel()])
    return float(flat[0]) if t.ndim == 0 else flat.reshape(t.shape)


def cp_over_r(name: str, t_k):
    """cp/R of a species (scalar or array of temperatures).

    Parameters
    ----------
    name : str
        Species name as spelled in the NASA file (e.g. ``"CO2"``, ``"C8H18,isooctane"``).
    t_k : float or array_like
        Temperature(s), in kelvin (> 0).

    Returns
    -------
    float or numpy.ndarray
        Dimensionless heat capacity cp/R, the shape of ``t_k``.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    return _species_eval(name, t_k, 0)


def h_over_rt(name: str, t_k):
    """h/(R T) of a species, absolute basis (h(298.15 K) = heat of formation).

    Parameters
    ----------
    name : str
        Species name as spelled in the NASA file (e.g. ``"CO2"``, ``"C8H18,isooctane"``).
    t_k : float or array_like
        Temperature(s), in kelvin (> 0).

    Returns
    -------
    float or numpy.ndarray
        Dimensionless enthalpy h/(R T), the shape of ``t_k``.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    return _species_eval(name, t_k, 1)


def s_over_r(name: str, t_k):
    """Standard-state (1 bar) entropy s°/R of a species.

    Parameters
    ----------
    name : str
        Species name as spelled in the NASA file (e.g. ``"CO2"``, ``"C8H18,isooctane"``).
    t_k : float or array_like
        Temperature(s), in kelvin (> 0).

    Returns
    -------
    float or numpy.ndarray
        Dimensionless entropy s°/R, the shape of ``t_k``.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    return _species_eval(name, t_k, 2)


def molar_cp_j_molk(name: str, t_k):
    """Molar heat capacity cp = R (cp/R) of a species.

    Parameters
    ----------
    name : str
        Species name as spelled in the NASA file (e.g. ``"CO2"``, ``"C8H18,isooctane"``).
    t_k : float or array_like
        Temperature(s), in kelvin (> 0).

    Returns
    -------
    float or numpy.ndarray
        Molar cp, in joules per mole and kelvin.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    return R_UNIVERSAL_J_MOLK * np.asarray(cp_over_r(name, t_k))[()]


def molar_h_j_mol(name: str, t_k):
    """Molar enthalpy h = R T (h/(R T)) of a species, absolute basis.

    Parameters
    ----------
    name : str
        Species name as spelled in the NASA file (e.g. ``"CO2"``, ``"C8H18,isooctane"``).
    t_k : float or array_like
        Temperature(s), in kelvin (> 0).

    Returns
    -------
    float or numpy.ndarray
        Molar enthalpy including the heat of formation, in joules per mole.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    return R_UNIVERSAL_J_MOLK * np.asarray(t_k, float) * np.asarray(h_over_rt(name, t_k))[()]


def molar_s_j_molk(name: str, t_k):
    """Standard-state molar entropy at 1 bar.

    Parameters
    ----------
    name : str
        Species name as spelled in the NASA file (e.g. ``"CO2"``, ``"C8H18,isooctane"``).
    t_k : float or array_like
        Temperature(s), in kelvin (> 0).

    Returns
    -------
    float or numpy.ndarray
        Molar entropy s°, in joules per mole and kelvin.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    return R_UNIVERSAL_J_MOLK * np.asarray(s_over_r(name, t_k))[()]


def molar_g_j_mol(name: str, t_k):
    """Standard-state molar Gibbs energy g° = h - T s° (absolute enthalpy basis).

    Parameters
    ----------
    name : str
        Species name as spelled in the NASA file (e.g. ``"CO2"``, ``"C8H18,isooctane"``).
    t_k : float or array_like
        Temperature(s), in kelvin (> 0).

    Returns
    -------
    float or numpy.ndarray
        Molar Gibbs energy at 1 bar, in joules per mole.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    return molar_h_j_mol(name, t_k) - np.asarray(t_k, float) * molar_s_j_molk(name, t_k)


# ---------------------------------------------------------------------------------------
# Python API: mixtures
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MixtureState:
    """Mass-specific properties of an ideal-gas mixture at (T, p)."""

    t_k: float
    pressure_pa: float
    molar_mass_kg_mol: float
    r_j_kgk: float
    cp_j_kgk: float
    cv_j_kgk: float
    h_j_kg: float
    u_j_kg: float
    s_j_kgk: float

    @property
    def gamma(self) -> float:
        """Ratio of specific heats cp / cv (dimensionless)."""
        return self.cp_j_kgk / self.cv_j_kgk


def normalise_composition(mole_fractions: Mapping[str, float]) -> dict[str, float]:
    """Check and normalise a mole-fraction mapping (non-negative, finite, sum > 0).

    Parameters
    ----------
    mole_fractions : Mapping[str, float]
        Amounts by species name (any positive scale: moles or mole fractions).

    Returns
    -------
    dict of str to float
        Mole fractions summing to 1 (dimensionless).

    Raises
    ------
    ThermoError
        For an empty mapping, negative or non-finite values, or a zero sum.

    References
    ----------
    No formula: input validation and normalisation only.
    """
    if not mole_fractions:
        raise ThermoError("empty composition")
    tot = 0.0
    for k, v in mole_fractions.items():
        if not (math.isfinite(v) and v >= 0.0):
            raise ThermoError(f"mole fraction of {k} must be finite and >= 0, got {v!r}")
        tot += v
    if not tot > 0.0:
        raise ThermoError("mole fractions sum to zero")
    return {k: v / tot for k, v in mole_fractions.items()}


def molar_mass_kg_mol(mole_fractions: Mapping[str, float]) -> float:
    """Molar mass of an ideal-gas mixture, M = sum x_i M_i.

    Parameters
    ----------
    mole_fractions : Mapping[str, float]
        Amounts by NASA species name (normalised here).

    Returns
    -------
    float
        Molar mass of the mixture, in kilograms per mole.

    Raises
    ------
    ThermoError
        For an unknown species or a bad composition.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002 (species molar masses).
    """
    recs = load_nasa9()
    x = normalise_composition(mole_fractions)
    try:
        return sum(v * recs[k].molar_mass_kg_mol for k, v in x.items())
    except KeyError as exc:
        raise ThermoError(f"unknown species {exc.args[0]!r}") from None


def mixture_properties(mole_fractions: Mapping[str, float], t_k: float,
                       pressure_pa: float = P_STANDARD_PA) -> MixtureState:
    """Mass-specific cp, cv, h, u, s and R of an ideal-gas mixture.

    h and u are on the NASA absolute basis (formation enthalpies included); s includes the
    ideal mixing term and the pressure term, s = sum x_i (s_i° - R ln(x_i p/p°)) / M.

    Parameters
    ----------
    mole_fractions : Mapping[str, float]
        Amounts by NASA species name (normalised here).
    t_k : float
        Temperature, in kelvin (> 0).
    pressure_pa : float, optional
        Pressure, in pascals; default the 1 bar standard state.

    Returns
    -------
    MixtureState
        Molar mass [kg/mol], R [J/(kg K)], cp and cv [J/(kg K)], h and u [J/kg] and s
        [J/(kg K)] at (T, p).

    Raises
    ------
    ThermoError
        For a bad composition, temperature or pressure.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    x = normalise_composition(mole_fractions)
    t = float(_check_t(t_k))
    if not (math.isfinite(pressure_pa) and pressure_pa > 0):
        raise ThermoError(f"pressure must be finite and > 0 Pa, got {pressure_pa!r}")
    names = tuple(sorted(x))
    ss = species_set(names)
    xv = np.array([x[n] for n in names])
    mm = float(np.dot(xv, ss.molar_mass_kg_mol))
    cp_r, h_rt, s_r = mixture_thermo(ss.coeffs, xv, t)
    mix = -float(np.sum(xv[xv > 0] * np.log(xv[xv > 0] * pressure_pa / P_STANDARD_PA)))
    r = R_UNIVERSAL_J_MOLK / mm
    h = h_rt * r * t
    return MixtureState(t, float(pressure_pa), mm, r, cp_r * r, (cp_r - 1.0) * r, h, h - r * t,
                        (s_r + mix) * r)


# ---------------------------------------------------------------------------------------
# Fuel, air, fresh charge, complete combustion
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fuel:
    """A gaseous fuel surrogate: NASA species and their mole fractions in the fuel vapour."""

    name: str
    species: tuple[str, ...]
    mole_fractions: tuple[float, ...]

    def __post_init__(self):
        if len(self.species) != len(self.mole_fractions) or not self.species:
            raise ThermoError("fuel needs one mole fraction per species")
        recs = load_nasa9()
        for s, x in zip(self.species, self.mole_fractions):
            if s not in recs:
                raise ThermoError(f"fuel species {s!r} has no NASA-9 record")
            if not (math.isfinite(x) and x >= 0.0):
                raise ThermoError(f"fuel mole fraction of {s} must be >= 0, got {x!r}")
        if abs(sum(self.mole_fractions) - 1.0) > 1e-9:
            raise ThermoError(f"fuel mole fractions must sum to 1, got {sum(self.mole_fractions)}")

    @property
    def atoms(self) -> dict[str, float]:
        """Average atoms per molecule of fuel vapour (C, H, O, N)."""
        recs = load_nasa9()
        out = {"C": 0.0, "H": 0.0, "O": 0.0, "N": 0.0}
        for s, x in zip(self.species, self.mole_fractions):
            for el, cnt in recs[s].elements:
                out[el] = out.get(el, 0.0) + x * cnt
        return out

    @property
    def molar_mass_kg_mol(self) -> float:
        """Mean molar mass of the fuel vapour, in kilograms per mole."""
        recs = load_nasa9()
        return sum(x * recs[s].molar_mass_kg_mol for s, x in zip(self.species, self.mole_fractions))

    @property
    def stoich_o2_mol_per_mol(self) -> float:
        """a_s = C + H/4 - O/2 mol O2 per mol fuel for complete combustion."""
        a = self.atoms
        return a["C"] + a["H"] / 4.0 - a["O"] / 2.0

    def composition(self) -> dict[str, float]:
        """Mole fractions of the fuel vapour as {species name: mole fraction}."""
        return dict(zip(self.species, self.mole_fractions))


def fuel_blend(base_species: str, ethanol_volume_fraction: float = 0.0, name: str | None = None) -> Fuel:
    """A blend of a NASA fuel species with ethanol by liquid volume (E0-E100).

    Moles per unit liquid volume are rho/M with the densities of
    :data:`FUEL_LIQUID_DENSITY_KG_M3`.

    Parameters
    ----------
    base_species : str
        NASA name of the base fuel (iso-octane, n-heptane, toluene or ethanol).
    ethanol_volume_fraction : float, optional
        Liquid-volume fraction of ethanol, in [0, 1] (dimensionless); default 0.
    name : str or None, optional
        Label of the fuel; default derived from the species.

    Returns
    -------
    Fuel
        The surrogate with the vapour mole fractions of its species.

    Raises
    ------
    ThermoError
        For an unknown base species or a fraction outside [0, 1].

    Notes
    -----
    The liquid densities (about 15-20 degC) are typical handbook values, not tied to a
    cited source.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002 (species molar masses).
    """
    if not 0.0 <= ethanol_volume_fraction <= 1.0:
        raise ThermoError(f"ethanol_volume_fraction must be in [0, 1], got {ethanol_volume_fraction!r}")
    recs = load_nasa9()
    if base_species not in FUEL_LIQUID_DENSITY_KG_M3:
        raise ThermoError(f"no liquid density for fuel species {base_species!r}; "
                          f"known: {sorted(FUEL_LIQUID_DENSITY_KG_M3)}")
    if ethanol_volume_fraction == 0.0 or base_species == ETHANOL:
        return Fuel(name or base_species, (base_species,), (1.0,))
    if ethanol_volume_fraction == 1.0:
        return Fuel(name or ETHANOL, (ETHANOL,), (1.0,))
    nb = (1.0 - ethanol_volume_fraction) * FUEL_LIQUID_DENSITY_KG_M3[base_species] / recs[base_species].molar_mass_kg_mol
    ne = ethanol_volume_fraction * FUEL_LIQUID_DENSITY_KG_M3[ETHANOL] / recs[ETHANOL].molar_mass_kg_mol
    tot = nb + ne
    label = name or f"{base_species} + E{100 * ethanol_volume_fraction:g}"
    return Fuel(label, (base_species, ETHANOL), (nb / tot, ne / tot))


def fuel_from_config(fuel_table) -> Fuel:
    """The surrogate for an engine file's ``[fuel]`` table (``cfg.fuel``).

    ``formula`` picks the base species (C8H18 iso-octane, C7H16 n-heptane, C7H8 toluene,
    C2H6O ethanol); ``ethanol_volume_fraction`` blends it with ethanol by volume. Other
    formulas raise :class:`ThermoError`: without a NASA record there is no enthalpy.

    Parameters
    ----------
    fuel_table : FuelTable
        The ``[fuel]`` table of an engine description.

    Returns
    -------
    Fuel
        The NASA-9 surrogate.

    Raises
    ------
    ThermoError
        If the formula has no NASA-9 surrogate.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002 (the surrogate species' data).
    """
    f = {k: float(v) for k, v in dict(fuel_table.formula).items()}
    key = (f.get("C", 0.0), f.get("H", 0.0), f.get("O", 0.0), f.get("N", 0.0))
    sp = _FORMULA_SPECIES.get(key)
    if sp is None:
        known = ", ".join(f"C{k[0]:g}H{k[1]:g}" + (f"O{k[2]:g}" if k[2] else "") for k in _FORMULA_SPECIES)
        raise ThermoError(f"fuel.formula {f} has no NASA-9 surrogate; supported formulas: {known}")
    return fuel_blend(sp, float(fuel_table.ethanol_volume_fraction), name=str(fuel_table.name))


def as_fuel(fuel) -> Fuel:
    """Accept a :class:`Fuel`, an engine ``FuelTable`` or a whole ``EngineConfig``.

    Parameters
    ----------
    fuel : Fuel, FuelTable or EngineConfig
        The fuel, or what holds it.

    Returns
    -------
    Fuel
        The fuel surrogate.

    Raises
    ------
    ThermoError
        For any other type.

    References
    ----------
    No formula: argument conversion only.
    """
    if isinstance(fuel, Fuel):
        return fuel
    if hasattr(fuel, "fuel") and hasattr(fuel, "engine"):
        fuel = fuel.fuel
    if hasattr(fuel, "formula") and hasattr(fuel, "ethanol_volume_fraction"):
        return fuel_from_config(fuel)
    raise ThermoError(f"expected a Fuel, FuelTable or EngineConfig, got {type(fuel).__name__}")


def air_molar_mass_kg_mol() -> float:
    """Molar mass of the standard dry air of :data:`AIR_MOLE_FRACTIONS`, in kilograms per mole.

    Returns
    -------
    float
        About 0.02896 kg/mol (N2 0.78084, O2 0.209476, Ar 0.00934, CO2 0.000314, renormalised).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 3 (composition of dry air, M_air = 28.96).
    .. [2] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002 (species molar masses).
    """
    return molar_mass_kg_mol(AIR_MOLE_FRACTIONS)


def stoich_air_fuel_ratio(fuel) -> float:
    """Stoichiometric air/fuel mass ratio with :data:`AIR_MOLE_FRACTIONS` (air CO2 is inert).

    AFR_s = (a_s / x_O2,air) M_air / M_fuel, a_s = C + H/4 - O/2.

    Parameters
    ----------
    fuel : Fuel, FuelTable or EngineConfig
        The fuel surrogate, an engine file's ``[fuel]`` table or a whole engine.

    Returns
    -------
    float
        Stoichiometric air/fuel ratio, in kilograms of air per kilogram of fuel (15.13 for
        iso-octane).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 3, eq. 3.9.
    """
    fu = as_fuel(fuel)
    n_air = fu.stoich_o2_mol_per_mol / AIR_MOLE_FRACTIONS["O2"]
    return n_air * air_molar_mass_kg_mol() / fu.molar_mass_kg_mol


def _check_lambda(lambda_: float) -> float:
    lam = float(lambda_)
    if not (math.isfinite(lam) and 0.3 <= lam <= 5.0):
        raise ThermoError(f"lambda must be in [0.3, 5] (air-fuel equivalence ratio), got {lambda_!r}")
    return lam


def fuel_mass_fraction(fuel, lambda_: float) -> float:
    """kg fuel per kg fresh charge: 1 / (1 + lambda * AFR_s).

    Parameters
    ----------
    fuel : Fuel, FuelTable or EngineConfig
        The fuel surrogate, an engine file's ``[fuel]`` table or a whole engine.
    lambda_ : float
        Air-fuel equivalence ratio lambda, in [0.3, 5] (dimensionless).

    Returns
    -------
    float
        Fuel mass fraction of the fresh charge (dimensionless).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 3 (air/fuel ratio and equivalence ratio).
    """
    return 1.0 / (1.0 + _check_lambda(lambda_) * stoich_air_fuel_ratio(fuel))


def lower_heating_value_j_kg(fuel) -> float:
    """Lower heating value of the fuel VAPOUR at 298.15 K from the NASA enthalpies of formation.

    LHV = [h_f(fuel) + a_s h_f(O2) - C h_f(CO2) - H/2 h_f(H2O, gas) - N/2 h_f(N2)] / M_fuel.
    (The liquid-fuel value is lower by the heat of vaporisation, which the gas data lack:
    about 0.31 MJ/kg for iso-octane.)

    Parameters
    ----------
    fuel : Fuel, FuelTable or EngineConfig
        The fuel surrogate, an engine file's ``[fuel]`` table or a whole engine.

    Returns
    -------
    float
        Lower heating value of the vapour, in joules per kilogram of fuel.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    .. [2] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 3 (heating values).
    """
    fu = as_fuel(fuel)
    a = fu.atoms
    t = T_REFERENCE_K
    h_fuel = sum(x * molar_h_j_mol(s, t) for s, x in zip(fu.species, fu.mole_fractions))
    h_prod = a["C"] * molar_h_j_mol("CO2", t) + a["H"] / 2.0 * molar_h_j_mol("H2O", t) + a["N"] / 2.0 * molar_h_j_mol("N2", t)
    h_react = h_fuel + fu.stoich_o2_mol_per_mol * molar_h_j_mol("O2", t)
    return float((h_react - h_prod) / fu.molar_mass_kg_mol)


def fresh_charge(fuel, lambda_: float) -> dict[str, float]:
    """Mole fractions of fuel vapour + dry air at air-fuel equivalence ratio ``lambda_``.

    Parameters
    ----------
    fuel : Fuel, FuelTable or EngineConfig
        The fuel surrogate, an engine file's ``[fuel]`` table or a whole engine.
    lambda_ : float
        Air-fuel equivalence ratio lambda, in [0.3, 5] (dimensionless).

    Returns
    -------
    dict of str to float
        Mole fractions of the fuel species and N2, O2, Ar, CO2 (dimensionless, sum 1).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 3 (combustion stoichiometry).
    """
    fu = as_fuel(fuel)
    lam = _check_lambda(lambda_)
    n_air = lam * fu.stoich_o2_mol_per_mol / AIR_MOLE_FRACTIONS["O2"]
    mol = {s: x for s, x in zip(fu.species, fu.mole_fractions)}
    for s, x in AIR_MOLE_FRACTIONS.items():
        mol[s] = mol.get(s, 0.0) + n_air * x
    return normalise_composition(mol)


def element_moles_per_kg(fuel, lambda_: float) -> dict[str, float]:
    """Moles of each element (C, H, O, N, Ar) in 1 kg of fresh charge.

    Parameters
    ----------
    fuel : Fuel, FuelTable or EngineConfig
        The fuel surrogate, an engine file's ``[fuel]`` table or a whole engine.
    lambda_ : float
        Air-fuel equivalence ratio lambda, in [0.3, 5] (dimensionless).

    Returns
    -------
    dict of str to float
        Element amounts, in moles per kilogram of charge.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002 (elemental formulas and molar masses).
    """
    x = fresh_charge(fuel, lambda_)
    recs = load_nasa9()
    mm = molar_mass_kg_mol(x)
    out = {e: 0.0 for e in ELEMENTS}
    for s, v in x.items():
        for el, cnt in recs[s].elements:
            out[el] += v * cnt / mm
    return out


def water_gas_shift_k(t_k: float) -> float:
    """K = x_CO2 x_H2 / (x_CO x_H2O) of CO + H2O <=> CO2 + H2 from the NASA-9 Gibbs energies.

    K = exp(-Delta g° / (R T)); no mole change, so K does not depend on pressure.

    Parameters
    ----------
    t_k : float
        Temperature, in kelvin.

    Returns
    -------
    float
        Equilibrium constant (dimensionless).

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    .. [2] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, ch. 4 (water-gas equilibrium in rich products).
    """
    dg = (molar_g_j_mol("CO2", t_k) + molar_g_j_mol("H2", t_k)
          - molar_g_j_mol("CO", t_k) - molar_g_j_mol("H2O", t_k))
    return float(math.exp(-dg / (R_UNIVERSAL_J_MOLK * float(t_k))))


def complete_combustion_products(fuel, lambda_: float, *, water_gas_t_k: float = 1740.0) -> dict[str, float]:
    """Mole fractions of the products of complete combustion (residual gas, low-T limit).

    Lean and stoichiometric: CO2, H2O, O2 (excess), N2, Ar. Rich: the oxygen deficit is shared
    between CO and H2 by the water-gas shift equilibrium CO + H2O <=> CO2 + H2 at the fixed
    temperature ``water_gas_t_k`` (default 1740 K, the freezing temperature Heywood uses for SI
    exhaust, sect. 4.2; K = 0.28 from the NASA-9 data). Solved in closed form (a quadratic).

    Parameters
    ----------
    fuel : Fuel, FuelTable or EngineConfig
        The fuel surrogate, an engine file's ``[fuel]`` table or a whole engine.
    lambda_ : float
        Air-fuel equivalence ratio lambda, in [0.3, 5] (dimensionless).
    water_gas_t_k : float, optional
        Temperature of the water-gas equilibrium, in kelvin; default 1740.

    Returns
    -------
    dict of str to float
        Mole fractions of CO2, CO, H2O, H2, O2, N2 and Ar (dimensionless, sum 1).

    Raises
    ------
    ThermoError
        If the mixture is too rich for CO and H2 alone (solid carbon would form).

    References
    ----------
    .. [1] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
           1988, sect. 4.2.
    .. [2] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    fu = as_fuel(fuel)
    lam = _check_lambda(lambda_)
    a = fu.atoms
    a_s = fu.stoich_o2_mol_per_mol
    n_air = lam * a_s / AIR_MOLE_FRACTIONS["O2"]
    c = a["C"] + n_air * AIR_MOLE_FRACTIONS["CO2"]
    h2 = a["H"] / 2.0
    n2 = n_air * AIR_MOLE_FRACTIONS["N2"] + a["N"] / 2.0
    ar = n_air * AIR_MOLE_FRACTIONS["Ar"]
    if lam >= 1.0:
        mol = {"CO2": c, "H2O": h2, "O2": (lam - 1.0) * a_s, "N2": n2, "Ar": ar, "CO": 0.0, "H2": 0.0}
    else:
        # O deficit d = 2 a_s (1 - lambda) atoms: z mol CO and (d - z) mol H2 (each "misses" one O).
        d = 2.0 * a_s * (1.0 - lam)
        if d >= c + h2:
            raise ThermoError(f"lambda {lam} too rich: not enough oxygen for CO and H2 (soot)")
        k = water_gas_shift_k(water_gas_t_k)
        # (c - z)(d - z) = K z (h2 - d + z)  ->  (1 - K) z^2 - (c + d + K (h2 - d)) z + c d = 0
        qa = 1.0 - k
        qb = -(c + d + k * (h2 - d))
        qc = c * d
        if abs(qa) < 1e-14:
            z = -qc / qb
        else:
            disc = math.sqrt(qb * qb - 4.0 * qa * qc)
            # the root in (0, min(c, d))
            roots = [(-qb - disc) / (2.0 * qa), (-qb + disc) / (2.0 * qa)]
            cand = [r for r in roots if -1e-12 <= r <= min(c, d) + 1e-12 and d - r <= h2 + 1e-12]
            if not cand:  # pragma: no cover - the quadratic always has one root in range
                raise ThermoError("water-gas shift has no admissible root")
            z = cand[0]
        mol = {"CO2": c - z, "CO": z, "H2O": h2 - (d - z), "H2": d - z, "O2": 0.0, "N2": n2, "Ar": ar}
    return normalise_composition(mol)


def nasa9_region_coeffs(name: str) -> list[float]:
    """A species' NASA-9 data as the flat list ``[n, T1lo, T1hi, a1..a7, b1, b2, T2lo, ...]``.

    This is the layout of ``cantera.Nasa9PolyMultiTempRegion(T_low, T_high, P_ref, coeffs)``,
    used by the tests and benchmarks to build Cantera species from the same data (no Cantera
    import here).

    Parameters
    ----------
    name : str
        Species name as spelled in the NASA file.

    Returns
    -------
    list of float
        Number of intervals, then per interval T_low [K], T_high [K], a1..a7, b1, b2.

    Raises
    ------
    ThermoError
        For an unknown species.

    References
    ----------
    .. [1] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
           Thermodynamic Properties of Individual Species",
           NASA/TP-2002-211556, 2002.
    """
    recs = load_nasa9()
    if name not in recs:
        raise ThermoError(f"unknown species {name!r}")
    r = recs[name]
    out: list[float] = [float(len(r.intervals))]
    for iv in r.intervals:
        out += [iv.t_min_k, iv.t_max_k, *iv.a, iv.b1, iv.b2]
    return out
