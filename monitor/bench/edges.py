"""Edge synthesiser: crank-tooth edge batches exactly as the acquisition sees them.

Given a true crank motion, the synthesiser computes the instant at which the true crank
angle reaches each (erroneous) tooth position and turns it into what the edge timer
latches: ``sensor.timer_hz`` ticks, wrapping modulo ``2**sensor.timer_bits``, a 16-bit
edge counter, the cam level, in :class:`~monitor.signal.types.EdgeBatch` batches. It
returns the truth alongside (true edge times and angles), for tests and the virtual bench.

Motion (all angles are unwrapped crank angles in deg, 0 = cylinder-1 firing TDC):

* :class:`PeriodicSpeed` - omega on a uniform grid over one 720 deg cycle (the truth is the
  periodic cubic spline through it), optionally times a slow mean-speed ramp
  ``1 + ramp_rel_per_cycle * (phi - phi_start) / 720``;
* :class:`SpeedFunction` - any vectorised omega(phi);
* :class:`AngleTable` - tabulated phi(t) (the truth is the monotone PCHIP through it).

Edge time: t(phi) = integral from phi_start to phi of dphi / omega(phi), evaluated with an
8-point Gauss-Legendre rule on every grid segment (0.1 deg for :class:`SpeedFunction` by
default) and cumulated; for a smooth omega the rule is exact to rounding, so the edge
times are accurate to ~1e-14 s relative (far better than the required 1e-9 s; checked
against closed forms in ``tests/test_edges_synth.py``). For :class:`AngleTable` the tooth
angle is reached by solving the PCHIP cubic of the segment (safeguarded Newton).

Wheel errors (:class:`WheelErrors`): per-tooth true-minus-nominal angle (pitch errors) and
flywheel run-out after Kiencke, a first-order angle error ``delta(phi) = runout_rel *
sin(phi - runout_phase)`` (rad; ``runout_rel`` = eccentricity / sensing radius, which is
also the amplitude of the relative speed error it causes, see PHYSICS_REFERENCES.md 15),
evaluated at the tooth's nominal crank angle.

Acquisition: Gaussian timing jitter (s rms) is added to the true time, then the timer
latches ``floor(t * timer_hz)`` plus a configurable start value (choose it just below the
wrap to have a wrap within a test). Lost edges consume counter values but are not
delivered (batches split there). The cam level follows
:func:`monitor.signal.sync.cam_level` of the tooth's nominal crank angle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator

from ..errors import MonitorError
from ..engine.config import EngineConfig
from ..signal.sync import CYCLE_DEG, WheelLayout, cam_level
from ..signal.types import EdgeBatch

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


class SynthesisError(MonitorError):
    """Invalid synthesiser input (non-positive speed, overlapping teeth, bad shapes)."""


def _gl_integral(fn_slowness: Callable[[np.ndarray], np.ndarray], a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Gauss-Legendre integral of ``fn_slowness`` over [a_i, b_i] (vectorised)."""
    half = 0.5 * (b - a)
    mid = 0.5 * (b + a)
    nodes = mid[:, None] + half[:, None] * _GL_X[None, :]
    return half * (fn_slowness(nodes) @ _GL_W)


class _SegmentIntegrator:
    """t(phi) from cumulated per-segment Gauss-Legendre integrals of 1/omega (phi in deg, t in s)."""

    def __init__(self, slowness_s_per_deg: Callable[[np.ndarray], np.ndarray], start_deg: float, seg_deg: float,
                 period_segments: int | None = None):
        self._u = slowness_s_per_deg
        self._start = float(start_deg)
        self._h = float(seg_deg)
        self._period = period_segments  # segments per period when the integrand is periodic
        self._j0 = math.floor(self._start / self._h)
        self._cum: np.ndarray | None = None
        self._cum_period: np.ndarray | None = None

    def _ensure(self, j_max: int) -> None:
        if self._period is not None:
            if self._cum_period is None:
                m = self._period
                a = np.arange(m + 1) * self._h
                seg = _gl_integral(self._u, a[:-1], a[1:])
                self._cum_period = np.concatenate([[0.0], np.cumsum(seg, dtype=np.longdouble).astype(np.float64)])
            return
        have = -1 if self._cum is None else self._j0 + self._cum.size - 1
        if have >= j_max + 1:
            return
        j_hi = max(j_max + 1, self._j0 + 2 * (self._cum.size if self._cum is not None else 1024))
        js = np.arange(self._j0, j_hi, dtype=np.float64)
        parts = []
        for lo in range(0, js.size, 200_000):
            jj = js[lo:lo + 200_000]
            # boundaries as j * h on both sides, so neighbouring segments share them exactly
            parts.append(_gl_integral(self._u, jj * self._h, (jj + 1.0) * self._h))
        # extended precision keeps the rounding of ~1e6 cumulated segments far below 1e-12 s
        self._cum = np.concatenate([[0.0], np.cumsum(np.concatenate(parts), dtype=np.longdouble).astype(np.float64)])

    def _boundary(self, j: np.ndarray) -> np.ndarray:
        """Integral from the boundary j0*h to the boundary j*h."""
        if self._period is not None:
            m = self._period
            total = self._cum_period[-1]

            def g(jj):
                q, r = np.divmod(jj, m)
                return q * total + self._cum_period[r]

            return g(j) - g(np.int64(self._j0))
        return self._cum[j - self._j0]

    def time_at(self, phi_deg: np.ndarray) -> np.ndarray:
        phi = np.asarray(phi_deg, dtype=np.float64)
        if phi.size == 0:
            return phi.copy()
        if np.any(phi < self._start):
            raise SynthesisError("angles before the start of the motion")
        j = np.floor(phi / self._h).astype(np.int64)
        j = np.maximum(j, self._j0)
        self._ensure(int(j.max()))
        base = self._boundary(j)
        part = _gl_integral(self._u, j * self._h, phi)
        start_part = _gl_integral(self._u, np.array([self._j0 * self._h]), np.array([self._start]))[0]
        return base + part - start_part


@dataclass(frozen=True, eq=False)
class PeriodicSpeed:
    """omega(phi) = w(phi mod 720) * (1 + ramp_rel_per_cycle * (phi - start) / 720).

    ``omega_rad_s``: samples of w on the uniform grid ``j * 720 / M`` (j = 0..M-1); the true
    w is the periodic cubic spline through them.
    """

    omega_rad_s: np.ndarray
    ramp_rel_per_cycle: float = 0.0
    start_crank_angle_deg: float = 0.0
    _spline: CubicSpline = field(init=False, repr=False)
    _integ: _SegmentIntegrator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        w = np.asarray(self.omega_rad_s, dtype=np.float64)
        if w.ndim != 1 or w.size < 4:
            raise SynthesisError(f"omega_rad_s must be a 1-D grid over 720 deg with >= 4 points, got shape {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise SynthesisError("omega_rad_s must be finite and > 0 everywhere")
        if not math.isfinite(self.ramp_rel_per_cycle) or not math.isfinite(self.start_crank_angle_deg):
            raise SynthesisError("ramp_rel_per_cycle and start_crank_angle_deg must be finite")
        object.__setattr__(self, "omega_rad_s", w)
        h = CYCLE_DEG / w.size
        x = np.arange(w.size + 1) * h
        spl = CubicSpline(x, np.append(w, w[0]), bc_type="periodic")
        object.__setattr__(self, "_spline", spl)
        if spl(np.linspace(0, CYCLE_DEG, 16 * w.size)).min() <= 0:
            raise SynthesisError("the periodic spline through omega_rad_s is not > 0 everywhere")
        per = w.size if self.ramp_rel_per_cycle == 0.0 else None
        object.__setattr__(self, "_integ", _SegmentIntegrator(self._slowness, self.start_crank_angle_deg, h, per))

    def _ramp(self, phi: np.ndarray) -> np.ndarray:
        return 1.0 + self.ramp_rel_per_cycle * (phi - self.start_crank_angle_deg) / CYCLE_DEG

    def omega_at(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        phi = np.asarray(crank_angle_deg, dtype=np.float64)
        return self._spline(np.mod(phi, CYCLE_DEG)) * self._ramp(phi)

    def _slowness(self, phi: np.ndarray) -> np.ndarray:
        return (math.pi / 180.0) / self.omega_at(phi)

    def time_at(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        """Seconds from the start of the motion to each (ascending or not) angle."""
        phi = np.asarray(crank_angle_deg, dtype=np.float64)
        if phi.size and self.ramp_rel_per_cycle != 0.0 and self._ramp(phi.max()) <= 0:
            raise SynthesisError("the mean-speed ramp reaches zero speed within the requested range")
        return self._integ.time_at(phi)


@dataclass(frozen=True, eq=False)
class SpeedFunction:
    """omega(phi) given as a vectorised callable of the unwrapped crank angle (deg) -> rad/s."""

    fn: Callable[[np.ndarray], np.ndarray]
    start_crank_angle_deg: float = 0.0
    segment_deg: float = 0.1
    _integ: _SegmentIntegrator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not callable(self.fn):
            raise SynthesisError("SpeedFunction.fn must be callable")
        if not self.segment_deg > 0:
            raise SynthesisError(f"segment_deg must be > 0, got {self.segment_deg}")
        object.__setattr__(self, "_integ",
                           _SegmentIntegrator(self._slowness, self.start_crank_angle_deg, self.segment_deg))

    def omega_at(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        return np.asarray(self.fn(np.asarray(crank_angle_deg, dtype=np.float64)), dtype=np.float64)

    def _slowness(self, phi: np.ndarray) -> np.ndarray:
        w = self.omega_at(phi)
        if not np.all(w > 0) or not np.all(np.isfinite(w)):
            raise SynthesisError("SpeedFunction returned a non-positive or non-finite speed")
        return (math.pi / 180.0) / w

    def time_at(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        return self._integ.time_at(crank_angle_deg)


@dataclass(frozen=True, eq=False)
class AngleTable:
    """Tabulated true motion phi(t): ``time_s`` strictly increasing, ``crank_angle_deg`` strictly increasing.

    The truth between samples is the monotone PCHIP interpolant; times are returned
    relative to ``time_s[0]``.
    """

    time_s: np.ndarray
    crank_angle_deg: np.ndarray
    _pchip: PchipInterpolator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.time_s, dtype=np.float64)
        a = np.asarray(self.crank_angle_deg, dtype=np.float64)
        if t.ndim != 1 or t.shape != a.shape or t.size < 2:
            raise SynthesisError(f"time_s and crank_angle_deg must be 1-D of equal length >= 2, got {t.shape}, {a.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
            raise SynthesisError("time_s and crank_angle_deg must be finite")
        if np.any(np.diff(t) <= 0) or np.any(np.diff(a) <= 0):
            raise SynthesisError("time_s and crank_angle_deg must both be strictly increasing (forward rotation)")
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "crank_angle_deg", a)
        object.__setattr__(self, "_pchip", PchipInterpolator(t, a))

    @property
    def start_crank_angle_deg(self) -> float:
        return float(self.crank_angle_deg[0])

    def time_at(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        phi = np.asarray(crank_angle_deg, dtype=np.float64)
        if phi.size and (phi.min() < self.crank_angle_deg[0] or phi.max() > self.crank_angle_deg[-1]):
            raise SynthesisError("angles outside the tabulated motion")
        c = self._pchip.c  # (4, n-1), highest power first, local variable u = t - t_j
        j = np.clip(np.searchsorted(self.crank_angle_deg, phi, side="right") - 1, 0, self.time_s.size - 2)
        c3, c2, c1, c0 = c[0, j], c[1, j], c[2, j], c[3, j] - phi
        hi = self.time_s[j + 1] - self.time_s[j]
        lo = np.zeros_like(phi)
        u = np.where(c1 > 0, np.clip(-c0 / np.where(c1 > 0, c1, 1.0), 0.0, hi), 0.5 * hi)
        for _ in range(100):
            f = ((c3 * u + c2) * u + c1) * u + c0
            lo = np.where(f <= 0, u, lo)
            hi = np.where(f > 0, u, hi)
            d = (3 * c3 * u + 2 * c2) * u + c1
            with np.errstate(divide="ignore", invalid="ignore"):
                un = u - f / d
            bad = ~np.isfinite(un) | (un <= lo) | (un >= hi)
            un = np.where(bad, 0.5 * (lo + hi), un)
            if np.all(np.abs(un - u) <= 1e-15 * (1.0 + np.abs(self.time_s[j]))):
                u = un
                break
            u = un
        return self.time_s[j] + u - self.time_s[0]

    def omega_at(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        t = self.time_at(crank_angle_deg) + self.time_s[0]
        return self._pchip(t, 1) * (math.pi / 180.0)


@dataclass(frozen=True, eq=False)
class WheelErrors:
    """True tooth positions: nominal + ``tooth_angle_error_deg[p]`` + run-out ``runout_rel * sin(phi - phase)`` (rad).

    ``tooth_angle_error_deg``: (n_teeth,) per physical tooth, tooth 0 first after the gap
    (None = no pitch error). The run-out is evaluated at the tooth's nominal crank angle.
    """

    tooth_angle_error_deg: np.ndarray | None = None
    runout_rel: float = 0.0
    runout_phase_deg: float = 0.0

    def tooth_error_deg(self, layout: WheelLayout) -> np.ndarray:
        """Total true-minus-nominal angle of each physical tooth (deg), run-out included."""
        nt = layout.n_teeth
        if self.tooth_angle_error_deg is None:
            e = np.zeros(nt)
        else:
            e = np.asarray(self.tooth_angle_error_deg, dtype=np.float64)
            if e.shape != (nt,):
                raise SynthesisError(f"tooth_angle_error_deg must have {nt} values (one per physical tooth), got {e.shape}")
        phi = layout.nominal_crank_angles_deg(0)
        ro = math.degrees(self.runout_rel) * np.sin(np.radians(phi - self.runout_phase_deg))
        tot = e + ro
        if not np.all(np.isfinite(tot)) or np.max(np.abs(tot)) >= 0.25 * layout.pitch_deg:
            raise SynthesisError(f"wheel errors must be finite and below a quarter pitch ({0.25 * layout.pitch_deg} deg)")
        return tot

    def relative_tooth_error_deg(self, layout: WheelLayout) -> np.ndarray:
        """Tooth errors relative to tooth 0 (the chain's angle reference, where tooth 0 is exact)."""
        e = self.tooth_error_deg(layout)
        return e - e[0]

    def interval_error(self, layout: WheelLayout) -> np.ndarray:
        """Relative error of each tooth interval: true / nominal angle - 1 (the last one spans the gap)."""
        e = self.tooth_error_deg(layout)
        return (np.roll(e, -1) - e) / layout.interval_deg


@dataclass(frozen=True, eq=False)
class EdgeTruth:
    """Truth of every generated edge (lost ones included), in edge order."""

    time_s: np.ndarray
    crank_angle_deg: np.ndarray
    nominal_crank_angle_deg: np.ndarray
    tooth: np.ndarray
    counter: np.ndarray
    ticks_unwrapped: np.ndarray
    ticks: np.ndarray
    cam: np.ndarray | None
    delivered: np.ndarray
    reference_offset_deg: float  # true angle of the chain's angle frame origin: phi_true = phi_chain + offset


@dataclass(frozen=True, eq=False)
class SyntheticEdges:
    batches: list[EdgeBatch]
    truth: EdgeTruth
    layout: WheelLayout
    wheel: WheelErrors
    motion: object
    timer_hz: float
    timer_bits: int
    tick_start: int = 0

    def edge_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Delivered edges as per-edge arrays ``(ticks, counters, cam)`` (cam None without cam sensor)."""
        d = self.truth.delivered
        cam = None if self.truth.cam is None else self.truth.cam[d]
        return self.truth.ticks[d], self.truth.counter[d], cam

    def true_omega_chain_frame(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        """True omega at angles of the chain's frame (tooth 0 taken as exact)."""
        return self.motion.omega_at(np.asarray(crank_angle_deg, dtype=np.float64) + self.truth.reference_offset_deg)

    def time_at_chain_angle_s(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        return self.motion.time_at(np.asarray(crank_angle_deg, dtype=np.float64) + self.truth.reference_offset_deg)

    def motion_time_from_chain_ns(self, t_ns: np.ndarray) -> np.ndarray:
        """Motion time (s) of a signal-chain timestamp (timer ns, unwrapped from the first delivered tick)."""
        d = int(np.flatnonzero(self.truth.delivered)[0])
        origin = int(self.truth.ticks_unwrapped[d] - self.truth.ticks[d])
        return (np.asarray(t_ns, dtype=np.float64) * self.timer_hz / 1e9 + origin - self.tick_start) / self.timer_hz

    def cycle_index_from_chain_ns(self, t_ns: np.ndarray) -> np.ndarray:
        """Index k of the cycle starting at chain crank angle 720 k nearest to each chain timestamp."""
        t = np.atleast_1d(self.motion_time_from_chain_ns(t_ns))
        a = self.truth.crank_angle_deg
        ks = np.arange(math.ceil((a[0] - self.truth.reference_offset_deg) / CYCLE_DEG),
                       math.floor((a[-1] - self.truth.reference_offset_deg) / CYCLE_DEG) + 1)
        tk = self.time_at_chain_angle_s(CYCLE_DEG * ks)
        return ks[np.abs(t[:, None] - tk[None, :]).argmin(axis=1)]

    def true_cycle_omega(self, k: int | np.ndarray, crank_angle_deg: np.ndarray | None = None) -> np.ndarray:
        """True omega on the chain's 1 deg grid (or ``crank_angle_deg``) of cycle(s) ``k``; shape (len(k), n)."""
        g = np.arange(720.0) if crank_angle_deg is None else np.asarray(crank_angle_deg, dtype=np.float64)
        ks = np.atleast_1d(k)
        return np.stack([self.true_omega_chain_frame(CYCLE_DEG * kk + g) for kk in ks])


def synthesize_edges(
    cfg: EngineConfig,
    motion,
    *,
    n_cycles: float | None = None,
    end_crank_angle_deg: float | None = None,
    wheel: WheelErrors | None = None,
    jitter_s: float = 0.0,
    tick_start: int = 0,
    counter_start: int = 0,
    lost_edges: np.ndarray | float | None = None,
    batch_size: int = 64,
    cam: bool | None = None,
    seed: int | np.random.Generator | None = 0,
) -> SyntheticEdges:
    """Edges of ``motion`` from its start to ``end_crank_angle_deg`` (or ``n_cycles`` 720 deg cycles).

    ``lost_edges``: indices of edges (into the full edge list) that are not delivered, or a
    fraction in [0, 1) of edges dropped at random. ``cam``: deliver cam levels (default
    ``cfg.wheel.cam_sensor``). ``seed`` drives jitter and random loss.
    """
    layout = WheelLayout.from_config(cfg)
    wheel = wheel or WheelErrors()
    start = float(motion.start_crank_angle_deg)
    if (n_cycles is None) == (end_crank_angle_deg is None):
        raise SynthesisError("give exactly one of n_cycles and end_crank_angle_deg")
    end = start + CYCLE_DEG * float(n_cycles) if n_cycles is not None else float(end_crank_angle_deg)
    if not end > start:
        raise SynthesisError(f"end angle {end} must be after the start angle {start}")
    if not (jitter_s >= 0 and math.isfinite(jitter_s)):
        raise SynthesisError(f"jitter_s must be >= 0, got {jitter_s}")
    if batch_size < 1:
        raise SynthesisError(f"batch_size must be >= 1, got {batch_size}")
    bits = int(cfg.sensor.timer_bits)
    if bits > 62:
        raise SynthesisError("timer_bits > 62 is not supported (ticks are carried in int64)")
    if not 0 <= int(tick_start) < (1 << bits):
        raise SynthesisError(f"tick_start must be in [0, 2**{bits}), got {tick_start}")
    if not 0 <= int(counter_start) < 65536:
        raise SynthesisError(f"counter_start must be in 0..65535, got {counter_start}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    use_cam = cfg.wheel.cam_sensor if cam is None else bool(cam)

    err = wheel.tooth_error_deg(layout)
    a0 = layout.tooth0_crank_angle_deg[0]
    m_lo = math.floor((start - a0) / 360.0) - 1
    m_hi = math.ceil((end - a0) / 360.0) + 1
    m = np.arange(m_lo, m_hi + 1)
    nominal = (a0 + 360.0 * m[:, None] + layout.tooth_angle_deg[None, :]).ravel()
    tooth = np.tile(np.arange(layout.n_teeth), m.size)
    true = nominal + np.tile(err, m.size)
    keep = (true > start) & (true <= end)
    nominal, tooth, true = nominal[keep], tooth[keep], true[keep]
    n = true.size

    t = motion.time_at(true)
    f = float(cfg.sensor.timer_hz)
    noisy = t + (rng.normal(0.0, jitter_s, n) if jitter_s > 0 else 0.0)
    ticks_unwrapped = int(tick_start) + np.floor(noisy * f).astype(np.int64)
    ticks = np.mod(ticks_unwrapped, np.int64(1) << bits)
    counter = ((int(counter_start) + np.arange(n)) % 65536).astype(np.int64)
    cam_arr = cam_level(nominal) if use_cam else None

    delivered = np.ones(n, dtype=bool)
    if lost_edges is not None:
        if np.isscalar(lost_edges) and isinstance(lost_edges, float):
            if not 0.0 <= lost_edges < 1.0:
                raise SynthesisError(f"lost edge fraction must be in [0, 1), got {lost_edges}")
            delivered &= rng.random(n) >= lost_edges
        else:
            idx = np.asarray(lost_edges, dtype=np.int64)
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise SynthesisError(f"lost edge indices must be in 0..{n - 1}")
            delivered[idx] = False

    batches: list[EdgeBatch] = []
    idx = np.flatnonzero(delivered)
    if idx.size:
        breaks = np.flatnonzero(np.diff(idx) != 1) + 1
        for run in np.split(idx, breaks):
            for lo in range(0, run.size, batch_size):
                sel = run[lo:lo + batch_size]
                batches.append(EdgeBatch(counter=int(counter[sel[0]]), ticks=ticks[sel],
                                         cam=None if cam_arr is None else cam_arr[sel],
                                         log_time_ns=int(round(t[sel[-1]] * 1e9))))
    truth = EdgeTruth(time_s=t, crank_angle_deg=true, nominal_crank_angle_deg=nominal, tooth=tooth, counter=counter,
                      ticks_unwrapped=ticks_unwrapped, ticks=ticks, cam=cam_arr, delivered=delivered,
                      reference_offset_deg=float(err[0]))
    return SyntheticEdges(batches=batches, truth=truth, layout=layout, wheel=wheel, motion=motion,
                          timer_hz=f, timer_bits=bits, tick_start=int(tick_start))


def scramble_edges(ticks: np.ndarray, counters: np.ndarray, cam: np.ndarray | None, *,
                   duplicate_fraction: float = 0.0, reorder_window: int = 1,
                   seed: int | np.random.Generator | None = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A CAN-like delivery of per-edge frames: some duplicated, reordered by less than ``reorder_window`` places."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    ticks = np.asarray(ticks, dtype=np.int64)
    counters = np.asarray(counters, dtype=np.int64)
    n = ticks.size
    if not 0.0 <= duplicate_fraction <= 1.0 or reorder_window < 1:
        raise SynthesisError("duplicate_fraction must be in [0, 1] and reorder_window >= 1")
    order = np.arange(n)
    dup = order[rng.random(n) < duplicate_fraction]
    src = np.concatenate([order, dup])
    key = np.concatenate([order, dup + 0.5]).astype(np.float64)
    if reorder_window > 1:
        key = key + rng.random(key.size) * (reorder_window - 1)
    perm = src[np.argsort(key, kind="stable")]
    return ticks[perm], counters[perm], None if cam is None else np.asarray(cam)[perm]


def harmonic_ripple(harmonics: dict[float, tuple[float, float]], crank_angle_deg: np.ndarray) -> np.ndarray:
    """Relative speed ripple sum_n a_n cos(n phi + p_n): orders n per crank revolution (0.5 = once per cycle).

    ``harmonics``: {order: (amplitude, phase_rad)}.
    """
    phi = np.radians(np.asarray(crank_angle_deg, dtype=np.float64))
    out = np.zeros_like(phi)
    for order, (amp, phase) in harmonics.items():
        out += amp * np.cos(order * phi + phase)
    return out


def harmonic_speed(speed_rpm: float, harmonics: dict[float, tuple[float, float]]) -> Callable[[np.ndarray], np.ndarray]:
    """omega(phi) = omega0 (1 + :func:`harmonic_ripple`) with omega0 from ``speed_rpm`` (for :class:`SpeedFunction`)."""
    w0 = float(speed_rpm) * math.pi / 30.0

    def fn(crank_angle_deg: np.ndarray) -> np.ndarray:
        return w0 * (1.0 + harmonic_ripple(harmonics, crank_angle_deg))

    return fn
