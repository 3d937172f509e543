"""The extensible forward model the diagnosis fits: omega(phi) as the chain would report it.

Base model (the method of the paper, deliberately the simplest that can work): one
Wiebe form factor and combustion duration shared by all cylinders, CF_alpha_w = 1, the
declared compression ratio, nominal friction, a rigid crank train, no load ripple, and
the wheel as corrected by the signal chain. Every extension frees physically named
parameters on top of it:

* ``cf_heat``            heat-transfer correction factor (shared)
* ``compression_ratio``  engine compression ratio
* ``per_cylinder``       Wiebe m and duration per cylinder (imbalance)
* ``friction_level``     scale of all friction groups; ``friction_ring`` ring group shape
* ``torsion``            torsional flexibility, natural frequency and damping ratio, at one of
                          two places (``torsion_at``): the connecting shaft between engine +
                          flywheel (sensor side) and dyno (``"shaft"``, ``torsion_transfer``) or
                          the crankshaft between the engine's masses and the flywheel that
                          carries the sensor (``"crank"``, ``crank_torsion_transfer``)
* ``runout``             first crank-order relative speed error (Kiencke): a, b
* ``tooth``              360-deg periodic relative speed error in the odd orders >= 3 and the
                          orders >= 16 (tooth-pitch pattern; even low orders are left to the engine)
* ``misfire``            per-cylinder fraction of cycles without combustion

The load torque measured by the dynamometer, when the recording gives it, enters every
fit as one more residual (mean torque balance), weighted by its uncertainty.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs
from ..identify.measurement import MeasurementOperator
from ..model import CombustionParams, EngineModel

GROUPS = ("ring", "skirt", "bearing", "valvetrain", "aux")


def torsion_transfer(freq_hz: np.ndarray, j1: float, j2: float, fn_hz: float, zeta: float) -> np.ndarray:
    """Speed at the engine/flywheel mass of a two-mass system (J1 - k, c - J2) relative to
    the rigid response, for a torque applied at J1, at frequencies ``freq_hz``.

    Theta1/T = (J2 s^2 + c s + k) / (s^2 [J1 J2 s^2 + (J1 + J2)(c s + k)]), rigid
    Theta/T = 1 / (s^2 (J1 + J2)); k and c from the natural frequency of the free-free
    system omega_n^2 = k (J1 + J2) / (J1 J2) and the damping ratio zeta. H -> 1 at low
    frequency and -> (J1 + J2) / J1 far above resonance (the dyno decouples).
    """
    jr = j1 * j2 / (j1 + j2)
    wn = 2 * math.pi * fn_hz
    k = wn**2 * jr
    c = 2 * zeta * wn * jr
    s = 2j * math.pi * np.asarray(freq_hz, dtype=float)
    num = (j1 + j2) * (j2 * s**2 + c * s + k)
    den = j1 * j2 * s**2 + (j1 + j2) * (c * s + k)
    h = np.ones_like(s, dtype=complex)
    nz = np.abs(s) > 0
    h[nz] = num[nz] / den[nz]
    return h


def crank_torsion_transfer(freq_hz: np.ndarray, fn_hz: float, zeta: float) -> np.ndarray:
    """Speed of the flywheel (sensor) relative to the rigid response when the torque acts on
    the engine masses and reaches the flywheel through a flexible crankshaft (k, c).

    Two masses J_E - (k, c) - J_F, torque T on J_E, speed read on J_F:
    Omega_F / Omega_rigid = (J_E + J_F)(k + c s) / ((J_E + J_F)(k + c s) + J_E J_F s^2)
    = (wn^2 + 2 zeta wn s) / (s^2 + 2 zeta wn s + wn^2) with wn^2 = k (J_E + J_F) / (J_E J_F)
    and c = 2 zeta wn J_E J_F / (J_E + J_F): the base-excited single-degree-of-freedom
    response, so only the natural frequency and the damping ratio enter. H -> 1 at low
    frequency, resonant near fn, and it falls off above (the flywheel filters the engine).
    Linearised about the mean speed with the mean engine inertia (the angle-dependent part
    of J_E stays in the rigid response it multiplies); the dynamometer, behind the
    connecting shaft, is taken as decoupled at these frequencies or rigidly joined.
    """
    wn = 2 * math.pi * fn_hz
    s = 2j * math.pi * np.asarray(freq_hz, dtype=float)
    return (wn**2 + 2 * zeta * wn * s) / (s**2 + 2 * zeta * wn * s + wn**2)


def split_inertia(cfg: EngineConfig) -> tuple[float, float]:
    """(J1, J2): engine side (crankshaft, flywheel, half the shaft, mean reciprocating)
    and dynamometer side (dyno, half the shaft)."""
    e, m, i = cfg.engine, cfg.masses, cfg.inertia
    r = e.crank_radius_m
    lam = r / e.conrod_m
    l_a = m.conrod_cg_from_big_end_mm * 1e-3
    m_rot = m.conrod_kg * (1 - l_a / e.conrod_m)
    m_osc = m.piston_kg + m.conrod_kg * l_a / e.conrod_m
    recip = e.cylinders * (m_rot * r**2 + m_osc * r**2 * (0.5 + lam**2 / 8))
    return i.crankshaft + i.flywheel + 0.5 * i.shaft + recip, i.dynamometer + 0.5 * i.shaft


@dataclass
class Params:
    form_factor: float
    duration_deg: float
    cf_heat: float = 1.0
    compression_ratio: float | None = None
    per_cylinder: list[CombustionParams] | None = None  # their m and duration (CF: cf_heat)
    friction: dict = field(default_factory=dict)
    torsion: tuple[float, float] | None = None  # (fn_hz, zeta)
    torsion_at: str = "shaft"  # "shaft" (flywheel | dyno) or "crank" (engine masses | flywheel)
    runout: tuple[float, float] | None = None  # relative a cos(phi) + b sin(phi), phi crank angle
    tooth: np.ndarray | None = None  # coefficients of the tooth basis
    misfire: list[float] | None = None  # per-cylinder fraction of misfiring cycles
    combustion_efficiency: float | None = None  # None: the engine file's model.combustion_efficiency


class DiagModel:
    """Forward model with caches; ``omega(params)`` returns the chain-equivalent trace.

    A client of :class:`~monitor.model.EngineModel` (``engine``): every cylinder on one cycle
    model at the periodic tolerance 1e-7, warm-started from its last periodic state
    (``warm_start="last"``, ``shared_cycle_model``), and the crank labelled "motored" or
    "fired" by the operating point. What this class adds is the diagnosis's parametrisation
    (:class:`Params`: shared or per-cylinder combustion, compression ratio, combustion
    efficiency, friction level and groups, misfire mixing, torsion, wheel factors) and the
    measurement. ``_pcache`` (fired pressures) and ``_motored`` (motored pressures) are its
    caches, keyed by the parameters rounded to 12 digits and shared by the cylinders (the
    diagnosis may share ``_pcache`` between models, as ``monitor.diagnose.diagnoser`` does).
    """

    def __init__(self, cfg: EngineConfig, op: CycleInputs, smoothing_lambda: float):
        self.cfg = cfg
        self.op = op
        self.motored = not op.fired
        self.n = cfg.engine.cylinders
        self.engine = EngineModel(cfg, op, tol_rel=1e-7, warm_start="last", shared_cycle_model=True)
        self.j1, self.j2 = split_inertia(cfg)
        self._pcache: dict[tuple, np.ndarray] = {}
        self._motored: dict[float, np.ndarray] = {}
        self.evaluations = 0
        phi = np.arange(720.0)
        self.phi = phi
        self.tooth_orders = wheel_free_orders(self.n)
        self.tooth_basis = tooth_basis(phi, n_cylinders=self.n)
        self.last_crank = None
        self.set_measurement(MeasurementOperator(cfg, smoothing_lambda))

    def set_measurement(self, meas) -> None:
        """The measurement the model trace goes through: ``meas.sample(omega)`` gives its
        samples at ``meas.sample_angles_deg``, ``meas.to_grid`` the reported 720-point trace
        (``MeasurementOperator``: the chain's 1-deg trace; the real engine's interval
        operator: tooth-interval means). Wheel factors act on the samples, as a wheel does."""
        self.meas = meas
        ang = np.asarray(meas.sample_angles_deg, dtype=float)
        self._sample_rad = np.radians(ang)
        self._sample_tooth_basis = tooth_basis(ang, n_cylinders=self.n)

    def pressure(self, m: float, d: float, cf: float, cr: float, eta: float | None = None) -> np.ndarray:
        """Periodic fired pressure (720, 1 deg after firing TDC) of the shared cylinder model;
        ``eta`` None: the operating point's combustion efficiency (a recording's: the engine file's)."""
        key = (round(m, 12), round(d, 12), round(cf, 12), round(cr, 12), None if eta is None else round(eta, 12))
        p = self._pcache.get(key)
        if p is None:
            self.evaluations += 1
            em = self.engine
            p = em.run(0, em.inputs(CombustionParams(m, d, cf), compression_ratio=cr,
                                    combustion_efficiency=eta)).pressure_pa
            if len(self._pcache) > 256:
                self._pcache.clear()
            self._pcache[key] = p
        return p

    def motored_pressure(self, cr: float, cf: float) -> np.ndarray:
        """Periodic pressure with the ignition off at the operating point's speed and intake."""
        key = (round(cr, 12), round(cf, 12))
        p = self._motored.get(key)
        if p is None:
            em = self.engine
            p = em.run(0, replace(em.inputs(compression_ratio=cr, fired=False), cf_heat=cf)).pressure_pa
            self._motored[key] = p
        return p

    def friction_scales(self, x: Params) -> dict:
        """{group: scale} of ``x``: the engine file's scales times ``x.friction``'s level and group factors."""
        scales = {g: self.cfg.friction.__dict__[f"{g}_scale"] for g in GROUPS}
        lvl = x.friction.get("level", 1.0)
        for g in GROUPS:
            scales[g] *= lvl * x.friction.get(g, 1.0)
        return scales

    def crank(self, x: Params):
        cr = x.compression_ratio or self.cfg.engine.compression_ratio
        pcs = []
        for k in range(self.n):
            c = x.per_cylinder[k] if x.per_cylinder else x
            m, d = c.form_factor, c.duration_deg
            if self.motored:
                pcs.append(self.motored_pressure(cr, x.cf_heat))
                continue
            p = self.pressure(m, d, x.cf_heat, cr, x.combustion_efficiency)
            if x.misfire and x.misfire[k] > 0:
                # the mean of firing and non-firing cycles: the crank response is nearly linear in
                # the gas torque at these fluctuation levels, so the averaged speed follows
                f = min(max(x.misfire[k], 0.0), 1.0)
                p = (1 - f) * p + f * self.motored_pressure(cr, x.cf_heat)
            pcs.append(p)
        return self.engine.crank(np.vstack(pcs), friction_scales=self.friction_scales(x))

    def omega(self, x: Params) -> tuple[np.ndarray, float]:
        """(chain-equivalent omega trace, balancing load torque)."""
        cr = self.crank(x)
        self.last_crank = cr
        om = np.asarray(cr.omega_rad_s, dtype=float)
        if x.torsion is not None:
            om = apply_torsion(om, self.op.speed_rpm, self.j1, self.j2, *x.torsion, at=x.torsion_at)
        om = self.meas.sample(om)
        if x.runout is not None or x.tooth is not None:
            rel = np.zeros(om.size)
            if x.runout is not None:
                a, b = x.runout
                rel += a * np.cos(self._sample_rad) + b * np.sin(self._sample_rad)
            if x.tooth is not None:
                rel += self._sample_tooth_basis @ x.tooth
            om = om * (1.0 + rel)
        return self.meas.to_grid(om), float(cr.load_torque_nm)


def apply_torsion(omega: np.ndarray, speed_rpm: float, j1: float, j2: float, fn_hz: float, zeta: float,
                  at: str = "shaft") -> np.ndarray:
    """Rigid-model trace -> the sensor's trace with the flexible link ``at`` (``"shaft"``:
    :func:`torsion_transfer`; ``"crank"``: :func:`crank_torsion_transfer`), harmonic by harmonic."""
    f_cycle = speed_rpm / 60.0 / 2.0  # one 720 deg cycle
    spec = np.fft.rfft(omega - omega.mean())
    freq = np.arange(spec.size) * f_cycle
    if at == "shaft":
        h = torsion_transfer(freq, j1, j2, fn_hz, zeta)
    elif at == "crank":
        h = crank_torsion_transfer(freq, fn_hz, zeta)
    else:
        raise ValueError(f"torsion_at must be 'shaft' or 'crank', got {at!r}")
    spec = spec * h
    return omega.mean() + np.fft.irfft(spec, omega.size)


def wheel_free_orders(n_cylinders: int = 4, max_order: int = 29, min_order: int = 3) -> list[int]:
    """Crank orders (360-deg periodic) a wheel error excites but the engine's own ripple barely
    does: those that are not a multiple of the firing order n/2 (a balanced n-cylinder
    four-stroke ripples at k n/2), plus the high orders >= 16 where the engine content has
    decayed. I4: odd orders and 16..28; a single cylinder excites every half order, so only
    16..29 are left."""
    f = n_cylinders / 2.0
    return [q for q in range(min_order, max_order + 1) if abs(q / f - round(q / f)) > 1e-9 or q >= 16]


def tooth_basis(phi_deg: np.ndarray, max_order: int = 29, n_cylinders: int = 4) -> np.ndarray:
    """Columns cos/sin of :func:`wheel_free_orders` (default: a four-cylinder engine)."""
    orders = wheel_free_orders(n_cylinders, max_order)
    cols = []
    for q in orders:
        a = np.radians(q * phi_deg)
        cols += [np.cos(a), np.sin(a)]
    return np.array(cols).T


def wheel_basis(phi_deg: np.ndarray, orders) -> np.ndarray:
    """cos/sin columns of the given crank orders (360-deg periodic patterns)."""
    cols = []
    for q in orders:
        a = np.radians(q * phi_deg)
        cols += [np.cos(a), np.sin(a)]
    return np.array(cols).T if cols else np.zeros((phi_deg.size, 0))


FULL_WHEEL_ORDERS = tuple(range(1, 30))
FIRED_ONLY_WHEEL_ORDERS = tuple(q for q in range(1, 30) if q % 2 == 1 or q >= 16)


def tooth_rms_deg(coef: np.ndarray, orders) -> float:
    """RMS tooth-position error equivalent of a relative speed pattern, orders >= 2:
    a position error delta_q sin(q phi) gives a relative speed error q delta_q cos(q phi)."""
    tot = 0.0
    for i, q in enumerate(orders):
        if q >= 2:
            a = math.hypot(coef[2 * i], coef[2 * i + 1]) / q
            tot += 0.5 * a * a
    return math.degrees(math.sqrt(tot))


def runout_amplitude(coef: np.ndarray, orders) -> float:
    for i, q in enumerate(orders):
        if q == 1:
            return math.hypot(coef[2 * i], coef[2 * i + 1])
    return 0.0
