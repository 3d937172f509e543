"""Crank speed of a real DAQ record as tooth-interval means, and the matching measurement operator.

Why not the signal chain's 1-deg reconstruction: on the genset the pulse after the gap is
weak and its edge comes 0.8..1.6 deg late (speed dependent), the last edge before the gap
about 0.8 deg early. Those two intervals read 20..30 % off (measured: a +110 rad/s spike on
a 306 rad/s trace), far above the combustion ripple, and a speed-dependent error cannot be
learned at one speed and applied at another (the product's chain leaves them out too, with the
engine file's ``wheel.unreliable_intervals_after_gap`` / ``_before_gap``; the study keeps this
operator for its pitch errors). Here the intervals touching the gap teeth are
left out (what the signal offers is 55 regular intervals per revolution, 110 per cycle),
each regular interval is corrected by the pitch error ``eps`` identified with the rotating
inertia on motored coast-downs (true interval angle = pitch (1 + eps); see
:mod:`.inertia`), and the cycle's trace is the mean over cycles of each interval's speed
(every cycle has its intervals at the same crank angles: the teeth are fixed to the crank).

The comparison with a model trace omega(phi) (1 deg grid over the cycle) goes through the
same operator (:class:`IntervalOperator`): the model's interval means pitch / integral of
dphi / omega over the same intervals, then both are put on the 720-point grid by the same
periodic cubic spline through the interval mid angles. So the fits see model and
measurement through identical processing; the interpolation over the 30-deg holes at the
gap carries no information and is the same on both sides.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import MonitorError
from ..signal.daq import tooth_intervals


class StudyInputError(MonitorError):
    """The records hold too little for the real-engine study (no fired cycle, too few cycles)."""

__all__ = ["IntervalTrace", "IntervalOperator", "interval_trace", "mean_pitch_error"]


def mean_pitch_error(fits, n_teeth: int) -> np.ndarray:
    """Mean pitch error per regular interval over several inertia fits, indexed by the
    interval's first tooth (0..n_teeth-1; NaN where no fit had that interval).

    ``fits``: :class:`~.inertia.InertiaFit` with ``pitch_error`` sorted by tooth, for the
    intervals of teeth 1..n_teeth-3 (tooth_intervals' default exclusions)."""
    rows = []
    for f in fits:
        e = np.asarray(f.pitch_error, dtype=float)
        row = np.full(n_teeth, np.nan)
        row[1:1 + e.size] = e
        rows.append(row)
    if not rows:
        return np.zeros(n_teeth)
    m = np.vstack(rows)
    have = np.isfinite(m).sum(axis=0)
    out = np.full(n_teeth, np.nan)
    out[have > 0] = np.nansum(m[:, have > 0], axis=0) / have[have > 0]
    return out


@dataclass(frozen=True, eq=False)
class IntervalTrace:
    """Interval-mean crank speed of a set of cycles.

    ``start_deg`` / ``end_deg``: interval bounds in crank degrees after the firing TDC
    (0..720, the cycle from 0 = firing TDC); ``omega_cycles_rad_s`` (n_cycles, n_intervals);
    ``omega_rad_s`` their mean; ``cycle_speed_rpm`` per cycle; ``sources``: record per cycle."""

    start_deg: np.ndarray
    end_deg: np.ndarray
    omega_cycles_rad_s: np.ndarray
    cycle_speed_rpm: np.ndarray
    sources: list
    cycle_t_s: np.ndarray | None = None  # TDC time of each cycle; records laid end to end, 1 s apart
    dropped_cycles: int = 0  # cycles of the mode left out because an interval was missing

    @property
    def mid_deg(self) -> np.ndarray:
        return 0.5 * (self.start_deg + self.end_deg)

    @property
    def omega_rad_s(self) -> np.ndarray:
        return self.omega_cycles_rad_s.mean(axis=0)

    @property
    def n_cycles(self) -> int:
        return int(self.omega_cycles_rad_s.shape[0])

    def subset(self, rows) -> "IntervalTrace":
        rows = np.asarray(rows)
        return IntervalTrace(self.start_deg, self.end_deg, self.omega_cycles_rad_s[rows],
                             self.cycle_speed_rpm[rows], [self.sources[i] for i in rows],
                             None if self.cycle_t_s is None else self.cycle_t_s[rows])


def interval_trace(records, pitch_error: np.ndarray | None = None, *, mode: str = "fired",
                   tdc_shift_deg: float = 0.0) -> IntervalTrace:
    """Per-cycle interval speeds of the ``mode`` cycles of several imported records.

    ``records``: :class:`monitor.daq_import.FileImport` (their track, maps and cycles);
    ``pitch_error``: per first tooth (see :func:`mean_pitch_error`; teeth without a value,
    NaN, are taken as exact), None = uncorrected; ``tdc_shift_deg``: the importer's TDC angle
    minus the true one (0 when the engine file's tooth angle is right). Only complete cycles
    are used: those with every regular interval (the largest interval set any cycle has;
    2 (n_teeth - 3) per cycle, one fewer when an interval straddles the cycle boundary).
    """
    cand = []
    t_file = 0.0
    for rec in records:
        nt = rec.track.wheel.n_teeth
        eps = np.zeros(nt) if pitch_error is None else np.nan_to_num(np.asarray(pitch_error, dtype=float))
        for mi, amap in enumerate(rec.maps):
            ti = tooth_intervals(rec.track, amap, rec.sample_rate_hz)
            pitch = rec.track.wheel.pitch_deg
            om_all = ti.omega_rad_s * (1.0 + eps[ti.tooth])
            for c in rec.cycles:
                if c.map_index != mi or c.mode != mode:
                    continue
                tdc = c.tdc_angle_deg - tdc_shift_deg
                rel0 = ti.mid_angle_deg - 0.5 * pitch - tdc
                sel = (rel0 >= -1e-9) & (rel0 + pitch <= 720.0 + 1e-9)
                k = np.round(rel0[sel] / pitch * 4.0).astype(np.int64)  # quarter-degree key
                cand.append((tuple(k), om_all[sel], c.speed_rpm, rec.source,
                             t_file + c.tdc_position / rec.sample_rate_hz, rel0[sel]))
        t_file += rec.n_samples / rec.sample_rate_hz + 1.0
    if not cand:
        raise StudyInputError(f"no complete {mode} cycle with regular tooth intervals in the records")
    # the complete interval set: the largest one seen (a cycle missing an interval is dropped)
    full = max({c[0] for c in cand}, key=len)
    use = [c for c in cand if c[0] == full]
    rows, rpm, src, tt = [c[1] for c in use], [c[2] for c in use], [c[3] for c in use], [c[4] for c in use]
    start = np.asarray(use[0][5], dtype=float)
    pitch = records[0].track.wheel.pitch_deg
    return IntervalTrace(start_deg=start, end_deg=start + pitch, omega_cycles_rad_s=np.vstack(rows),
                         cycle_speed_rpm=np.asarray(rpm, dtype=float), sources=src,
                         cycle_t_s=np.asarray(tt, dtype=float), dropped_cycles=len(cand) - len(use))


class IntervalOperator:
    """Callable: model omega (720, 1 deg after the firing TDC) -> the 720-point trace the
    measurement gives (interval means through the periodic spline); ``to_grid`` puts a
    measured interval trace on the same grid."""

    def __init__(self, start_deg: np.ndarray, end_deg: np.ndarray):
        self.start = np.asarray(start_deg, dtype=float)
        self.end = np.asarray(end_deg, dtype=float)
        mid = 0.5 * (self.start + self.end)
        order = np.argsort(mid)
        self._order = order
        self._mid = mid[order]
        self.grid = np.arange(720.0)

    @property
    def sample_angles_deg(self) -> np.ndarray:
        """Mid angles of the intervals, in the order of :meth:`interval_means`."""
        return 0.5 * (self.start + self.end)

    def sample(self, omega_rad_s: np.ndarray) -> np.ndarray:
        return self.interval_means(omega_rad_s)

    def interval_means(self, omega_rad_s: np.ndarray) -> np.ndarray:
        om = np.asarray(omega_rad_s, dtype=float)
        slow = CubicSpline(np.arange(721.0), np.append(1.0 / om, 1.0 / om[0]), bc_type="periodic")
        t = slow.antiderivative()
        per = float(t(720.0))

        def tt(a):
            n = np.floor(a / 720.0)
            return t(a - 720.0 * n) + n * per

        return (self.end - self.start) / (tt(self.end) - tt(self.start))

    def to_grid(self, interval_omega: np.ndarray) -> np.ndarray:
        y = np.asarray(interval_omega, dtype=float)[self._order]
        x = np.concatenate([self._mid, [self._mid[0] + 720.0]])
        sp = CubicSpline(x, np.append(y, y[0]), bc_type="periodic")
        return sp(np.mod(self.grid - self._mid[0], 720.0) + self._mid[0])

    def __call__(self, omega_rad_s: np.ndarray) -> np.ndarray:
        return self.to_grid(self.interval_means(omega_rad_s))


def speed_noise_rad_s(trace: IntervalTrace) -> float:
    """Standard error of the mean trace per interval (rms over the intervals) from the
    cycle-to-cycle spread: what a model cannot be asked to fit better."""
    if trace.n_cycles < 2:
        return math.nan
    se = trace.omega_cycles_rad_s.std(axis=0, ddof=1) / math.sqrt(trace.n_cycles)
    return float(np.sqrt(np.mean(se**2)))
