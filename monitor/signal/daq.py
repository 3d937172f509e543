"""Raw sampled DAQ signals -> crank-wheel edges, crank angle, 720 deg phase and per-cycle pressure.

Pure functions (no I/O) used by :mod:`replay.daq_import`. They turn a sampled wheel-sensor
voltage and a sampled cylinder-pressure voltage into what an edge-timer ECU and an
indicating system would have delivered.

Edges (:func:`detect_pulses`). A Schmitt trigger on ``y`` (``y = v`` for rising edges,
``y = -v`` for falling ones): an edge is armed when ``y`` is below ``lower`` and fires when
it exceeds ``upper``; the pulse ends when ``y`` is below ``lower`` again. The hysteresis
only decides *whether* there is an edge. Its *time* is the linearly interpolated crossing
of a timing level on the flank (sub-sample): either a fixed level, or (default) the
constant fraction ``fraction`` of the pulse's own swing, from the trough before the edge to
the crest after it (constant-fraction timing: the time does not move when the amplitude of
a sensor pulse changes, as it does with a variable-reluctance sensor whose amplitude grows
with speed). Both are standard ways to time a comparator edge; linear interpolation
between the two samples that straddle the level gives an error of second order in the
sample interval for a smooth flank.

Wheel (:func:`assign_teeth`). A wheel with ``positions`` equal pitches of which ``missing``
carry no tooth (60-2: 58 teeth, one gap of 3 pitches). An interval longer than
``gap_threshold`` times the local pitch (running median of the intervals) is a gap. The
first tooth after the gap is tooth 0 (see :mod:`monitor.signal.sync`). On some wheels the
tooth next to the gap gives a weak sensor pulse that the trigger misses; the gap then
looks ``missing + 2`` pitches long and a revolution has ``n_teeth - 1`` edges.
:func:`find_weak_pulses` looks for that pulse in the raw signal inside the gap (a local
crest at least ``min_amplitude_v`` above its trough, timed with the same constant
fraction). Revolutions whose edge count or intervals do not fit the wheel are rejected
(``pattern_errors``), never patched.

Crank angle (:func:`angle_map`). The angle of each *regular* tooth (tooth 0 and the last
tooth before the gap excluded by default: their edges are biased by the gap) is its nominal
angle ``pitch * k`` after the *nominal* position of tooth 0, so the angle reference is the
regular tooth grid, not the (biased, amplitude dependent) edge of the weak tooth. Between
teeth the angle is a C2 cubic spline of time (exact for a polynomial motion of degree <= 3
between knots; the gap is bridged by the same spline).

Phase without a cam sensor (:func:`find_phase`). Of the two revolutions of a four-stroke
cycle, the one that holds the compression TDC has the pressure peak (fired or motored);
the parity of the revolutions with the higher peak is the compression parity. Reliability:
the ratio of the two revolutions' peak swings above the cycle minimum, and the fraction of
cycles that agree with the majority.

Fired or motored (:func:`firing_indicator`). Combustion raises the expansion pressure above
the compression pressure at the same volume: ``(p(+a) - p(-a)) / (p(0) - p(-180))`` is
independent of sensor offset and gain; a motored cycle gives a small negative value (heat
loss, blow-by), a fired one a clearly positive value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline

from .errors import SignalError

POLARITIES = ("rising", "falling")


class DaqSignalError(SignalError):
    """A sampled signal that cannot be turned into edges / angles (what and why in the message)."""


# --------------------------------------------------------------------------------------------
# levels and pulses


@dataclass(frozen=True)
class SignalLevels:
    """Two-level estimate of a pulse signal: ``low_v`` / ``high_v`` (medians of the two
    clusters), ``noise_v`` (robust std of the low level) and ``span_v = high_v - low_v``."""

    low_v: float
    high_v: float
    noise_v: float

    @property
    def span_v(self) -> float:
        return self.high_v - self.low_v


def signal_levels(signal_v: np.ndarray) -> SignalLevels:
    """Low and high level of a two-level (pulse) signal, robust to the duty cycle and outliers.

    The 2nd and 98th percentiles give a provisional midpoint; the levels are the medians of
    the samples below / above it, the noise the scaled median absolute deviation of the low
    cluster. Raises :class:`DaqSignalError` for a signal without two distinct levels.
    """
    x = _as_signal(signal_v, "wheel signal")
    p2, p98 = np.percentile(x, [2.0, 98.0])
    mid = 0.5 * (p2 + p98)
    lo_s = x[x < mid]
    hi_s = x[x >= mid]
    if lo_s.size < 0.02 * x.size or hi_s.size < 0.02 * x.size:
        raise DaqSignalError(
            f"wheel signal has no two levels (range {x.min():.4g}..{x.max():.4g} V, "
            f"{lo_s.size} samples below the midpoint, {hi_s.size} above): is this the wheel column?")
    low = float(np.median(lo_s))
    high = float(np.median(hi_s))
    noise = float(1.4826 * np.median(np.abs(lo_s - low)))
    if not high - low > max(10.0 * noise, 1e-9):
        raise DaqSignalError(
            f"wheel signal levels {low:.4g} V / {high:.4g} V are not separated from the noise "
            f"({noise:.3g} V rms): no edges can be detected")
    return SignalLevels(low_v=low, high_v=high, noise_v=noise)


def _as_signal(signal_v, what: str) -> np.ndarray:
    x = np.asarray(signal_v, dtype=np.float64)
    if x.ndim != 1:
        raise DaqSignalError(f"{what} must be 1-D, got shape {x.shape}")
    if x.size < 16:
        raise DaqSignalError(f"{what} has {x.size} samples; too short to find edges")
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise DaqSignalError(f"{what} has a non-finite value at sample {int(bad[0])} ({bad.size} in all)")
    return x


@njit(cache=True, nogil=True)
def _last_up_crossing(y, j0, j1, lev):
    """Interpolated sample position of the last upward crossing of ``lev`` in y[j0..j1]; -1 if none."""
    for j in range(j1 - 1, j0 - 1, -1):
        a = y[j]
        b = y[j + 1]
        if a < lev <= b:
            return j + (lev - a) / (b - a)
    return -1.0


@njit(cache=True, nogil=True)
def _pulse_kernel(y, lower, upper, level, fraction, out_t, out_amp, out_trough, out_crest, out_crest_i):
    """Schmitt trigger over y; one row per complete pulse (see :func:`detect_pulses`)."""
    n = y.shape[0]
    state = 0 if y[0] >= lower else 1  # 0: wait for y < lower, 1: armed, 2: in a pulse
    trough = y[0]
    trough_i = 0
    crest = y[0]
    crest_i = 0
    fire_i = 0
    k = 0
    for i in range(n):
        v = y[i]
        if state == 0:
            if v < lower:
                state = 1
                trough = v
                trough_i = i
        elif state == 1:
            if v < trough:
                trough = v
                trough_i = i
            if v > upper:
                state = 2
                fire_i = i
                crest = v
                crest_i = i
        else:
            if v > crest:
                crest = v
                crest_i = i
            if v < lower:
                if fraction > 0.0:
                    lev = trough + fraction * (crest - trough)
                    t = _last_up_crossing(y, trough_i, crest_i, lev)
                else:
                    t = _last_up_crossing(y, trough_i, fire_i, level)
                if t >= 0.0 and k < out_t.shape[0]:
                    out_t[k] = t
                    out_amp[k] = crest - trough
                    out_trough[k] = trough
                    out_crest[k] = crest
                    out_crest_i[k] = crest_i
                    k += 1
                state = 1
                trough = v
                trough_i = i
    return k


@dataclass(frozen=True)
class Pulses:
    """Detected edges: ``position`` (fractional sample index of the timed crossing),
    ``amplitude_v`` (crest - trough of the pulse in the trigger's orientation),
    ``crest_index`` (sample of the crest)."""

    position: np.ndarray
    amplitude_v: np.ndarray
    crest_index: np.ndarray

    def __len__(self) -> int:
        return int(self.position.size)


@dataclass(frozen=True)
class TriggerSettings:
    """Edge trigger in volts of the raw signal: ``lower_v`` < ``upper_v`` (hysteresis band),
    ``polarity`` "rising" / "falling", timing by ``fraction`` of the own swing (> 0) or, with
    ``fraction = 0``, at the fixed ``level_v`` (between ``lower_v`` and ``upper_v``)."""

    lower_v: float
    upper_v: float
    polarity: str = "rising"
    fraction: float = 0.5
    level_v: float | None = None

    def __post_init__(self) -> None:
        if self.polarity not in POLARITIES:
            raise DaqSignalError(f"edge polarity must be one of {POLARITIES}, got {self.polarity!r}")
        for name in ("lower_v", "upper_v"):
            if not math.isfinite(getattr(self, name)):
                raise DaqSignalError(f"trigger {name} must be finite, got {getattr(self, name)!r}")
        if not self.upper_v > self.lower_v:
            raise DaqSignalError(f"trigger needs lower_v < upper_v (hysteresis), got {self.lower_v} / {self.upper_v}")
        if not 0.0 <= self.fraction < 1.0:
            raise DaqSignalError(f"timing fraction must be in [0, 1), got {self.fraction}")
        if self.fraction == 0.0:
            if self.level_v is None or not self.lower_v <= self.level_v <= self.upper_v:
                raise DaqSignalError(f"fixed timing level {self.level_v!r} must lie in the hysteresis band "
                                     f"[{self.lower_v}, {self.upper_v}]")


def auto_trigger(levels: SignalLevels, polarity: str = "rising", *, threshold_v: float | None = None,
                 hysteresis_v: float | None = None, fraction: float = 0.5) -> TriggerSettings:
    """Trigger settings from the signal levels, each overridable.

    Default band: 25 % .. 50 % of the span above the low level for rising edges (mirrored,
    50 % .. 75 %, for falling ones, so that the trigger always fires on the side of the
    *pulse*): low enough for a weakened tooth pulse, a quarter span wide (far above the
    noise). ``threshold_v`` given: the band is ``threshold_v +- hysteresis_v / 2`` (default
    width 10 % of the span) and, with ``fraction = 0``, edges are timed at ``threshold_v``.
    """
    span = levels.span_v
    if threshold_v is None:
        if hysteresis_v is not None:
            h = float(hysteresis_v)
            centre = levels.low_v + (0.375 if polarity == "rising" else 0.625) * span
            lower, upper = centre - 0.5 * h, centre + 0.5 * h
        elif polarity == "rising":
            lower, upper = levels.low_v + 0.25 * span, levels.low_v + 0.5 * span
        else:
            lower, upper = levels.low_v + 0.5 * span, levels.low_v + 0.75 * span
        return TriggerSettings(lower_v=lower, upper_v=upper, polarity=polarity, fraction=fraction,
                               level_v=0.5 * (lower + upper))
    h = 0.1 * span if hysteresis_v is None else float(hysteresis_v)
    if not h > 0:
        raise DaqSignalError(f"hysteresis must be > 0 V, got {hysteresis_v}")
    t = float(threshold_v)
    return TriggerSettings(lower_v=t - 0.5 * h, upper_v=t + 0.5 * h, polarity=polarity, fraction=fraction,
                           level_v=t)


def detect_pulses(signal_v: np.ndarray, trigger: TriggerSettings) -> Pulses:
    """Edges of ``signal_v`` with hysteresis and sub-sample timing (see the module docstring).

    A pulse that has not ended (fallen back below the band) at the end of the data is not
    reported, nor is one in progress at the start.
    """
    x = _as_signal(signal_v, "wheel signal")
    if trigger.polarity == "rising":
        y, lower, upper, level = x, trigger.lower_v, trigger.upper_v, trigger.level_v
    else:
        y, lower, upper = -x, -trigger.upper_v, -trigger.lower_v
        level = None if trigger.level_v is None else -trigger.level_v
    y = np.ascontiguousarray(y)
    cap = x.size // 2 + 1
    t = np.empty(cap)
    amp = np.empty(cap)
    tr = np.empty(cap)
    cr = np.empty(cap)
    ci = np.empty(cap, dtype=np.int64)
    k = _pulse_kernel(y, float(lower), float(upper), float(level if level is not None else 0.5 * (lower + upper)),
                      float(trigger.fraction), t, amp, tr, cr, ci)
    return Pulses(position=t[:k].copy(), amplitude_v=amp[:k].copy(), crest_index=ci[:k].copy())


# --------------------------------------------------------------------------------------------
# wheel: gaps, tooth numbers, the weak tooth


@dataclass(frozen=True)
class WheelSpec:
    """The missing-tooth wheel: ``positions`` equal pitches, ``missing`` of them without tooth."""

    positions: int = 60
    missing: int = 2

    def __post_init__(self) -> None:
        if not (isinstance(self.positions, int) and isinstance(self.missing, int)):
            raise DaqSignalError("wheel positions and missing must be integers")
        if self.positions < 8 or not 1 <= self.missing < self.positions // 4:
            raise DaqSignalError(f"wheel {self.positions}-{self.missing} not supported "
                                 "(need >= 8 positions and 1 <= missing < positions / 4)")

    @property
    def n_teeth(self) -> int:
        return self.positions - self.missing

    @property
    def pitch_deg(self) -> float:
        return 360.0 / self.positions

    @property
    def gap_threshold(self) -> float:
        """Interval / local pitch above which an interval is a gap: 1 + missing / 2 (2 for 60-2)."""
        return 1.0 + 0.5 * self.missing


#: weak-tooth flag values
WEAK_NONE, WEAK_TRIGGERED, WEAK_RECOVERED = 0, 1, 2


@dataclass(frozen=True)
class ToothTrack:
    """Edges with tooth numbers.

    Per edge (increasing ``position``, fractional sample index): ``tooth`` 0..n_teeth-1,
    ``revolution`` (index of the revolution that starts at a tooth 0; edges before the first
    gap belong to revolution -1), ``weak`` (:data:`WEAK_NONE`, or for tooth 0:
    :data:`WEAK_TRIGGERED` = found by the trigger, :data:`WEAK_RECOVERED` = found by the
    weak-pulse search), ``amplitude_v``. Per revolution r = 0..n_revolutions-1:
    ``rev_valid`` (edge count and intervals fit the wheel), ``rev_weak`` (how tooth 0 was
    found; -1 = not found: the edge is lost), ``rev_gap_ratio`` (gap interval / local pitch
    as triggered). A revolution is *complete* when its end (the next tooth 0 position) is
    inside the data; the last, partial one is never valid.
    """

    wheel: WheelSpec
    position: np.ndarray
    tooth: np.ndarray
    revolution: np.ndarray
    weak: np.ndarray
    amplitude_v: np.ndarray
    rev_valid: np.ndarray
    rev_weak: np.ndarray
    rev_gap_ratio: np.ndarray
    pattern_errors: int

    @property
    def n_revolutions(self) -> int:
        return int(self.rev_valid.size)

    def counts(self) -> dict:
        """Per-revolution bookkeeping over the *complete* revolutions (all but the last)."""
        n = max(self.n_revolutions - 1, 0)
        rw = self.rev_weak[:n]
        ok = self.rev_valid[:n]
        per_rev = [int(np.count_nonzero((self.revolution == r) & (self.weak != WEAK_RECOVERED))) for r in range(n)]
        return {
            "revolutions": n,
            "valid_revolutions": int(np.count_nonzero(ok)),
            "pattern_errors": int(self.pattern_errors),
            "weak_tooth_triggered": int(np.count_nonzero(ok & (rw == WEAK_TRIGGERED))),
            "weak_tooth_recovered": int(np.count_nonzero(ok & (rw == WEAK_RECOVERED))),
            "weak_tooth_lost": int(np.count_nonzero(ok & (rw < 0))),
            "triggered_edges_per_revolution": {str(k): per_rev.count(k) for k in sorted(set(per_rev))},
        }


def _running_median(x: np.ndarray, half: int) -> np.ndarray:
    n = x.size
    if n == 0:
        return x.copy()
    w = 2 * half + 1
    if n < w:
        return np.full(n, np.median(x))
    pad = np.concatenate([np.full(half, np.median(x[:w])), x, np.full(half, np.median(x[-w:]))])
    return np.median(np.lib.stride_tricks.sliding_window_view(pad, w), axis=1)


def find_weak_pulse(signal_v: np.ndarray, start: float, stop: float, polarity: str, fraction: float,
                    min_amplitude_v: float) -> tuple[float, float] | None:
    """A weak pulse in samples [start, stop): (timed position, amplitude) or None.

    The crest is the maximum of ``y`` (``v`` or ``-v`` by polarity) in the window; it must not
    sit on the window's edges (then it is the flank of a neighbour) and must rise at least
    ``min_amplitude_v`` above the trough before it; the edge is timed at ``fraction`` of that
    swing on the flank, like the triggered edges.
    """
    a = max(int(math.ceil(start)), 0)
    b = min(int(math.floor(stop)), signal_v.size)
    if b - a < 4:
        return None
    y = signal_v[a:b] if polarity == "rising" else -signal_v[a:b]
    k = int(np.argmax(y))
    if k == 0 or k >= y.size - 1:
        return None
    j = int(np.argmin(y[:k + 1]))
    amp = float(y[k] - y[j])
    if amp < min_amplitude_v or y[k] - y[k:].min() < 0.5 * amp:
        return None
    t = _last_up_crossing(np.ascontiguousarray(y), j, k, float(y[j] + fraction * amp))
    if t < 0:
        return None
    return a + t, amp


def assign_teeth(pulses: Pulses, wheel: WheelSpec, *, signal_v: np.ndarray | None = None,
                 polarity: str = "rising", fraction: float = 0.5, weak_min_amplitude_v: float | None = None,
                 noise_v: float = 0.0, interval_tolerance: float = 0.45) -> ToothTrack:
    """Tooth numbers for the edges; find the weak tooth next to the gap where it was missed.

    ``signal_v`` (the raw wheel signal) enables the weak-pulse search; without it a missed
    tooth 0 stays lost. ``weak_min_amplitude_v``: least swing of a weak pulse (default: a
    tenth of the median triggered swing). ``interval_tolerance``: a regular interval must be
    within ``1 +- tolerance`` of the local pitch, the gap within ``+-tolerance`` pitches of
    ``missing + 1`` (tooth 0 triggered) or ``missing + 2`` (tooth 0 missed); otherwise the
    revolution is not valid.
    """
    pos = np.asarray(pulses.position, dtype=np.float64)
    amp = np.asarray(pulses.amplitude_v, dtype=np.float64)
    nt = wheel.n_teeth
    if pos.size < 2 * nt:
        raise DaqSignalError(f"{pos.size} edges found; a {wheel.positions}-{wheel.missing} wheel needs at least "
                             f"{2 * nt} (two revolutions): the record is too short or the trigger does not fire")
    d = np.diff(pos)
    if np.any(d <= 0):
        raise DaqSignalError("edge positions are not increasing")
    pitch = _running_median(d, 7)
    ratio = d / pitch
    gaps = np.flatnonzero(ratio > wheel.gap_threshold)  # interval i is between edge i and i+1
    if gaps.size < 2:
        raise DaqSignalError(f"found {gaps.size} missing-tooth gap(s) in {pos.size} edges (intervals longer than "
                             f"{wheel.gap_threshold:g} pitches); the wheel pattern {wheel.positions}-{wheel.missing} "
                             "does not match this signal (wrong column, polarity or wheel?)")
    if weak_min_amplitude_v is None:
        weak_min_amplitude_v = max(0.05 * float(np.median(amp)), 6.0 * float(noise_v))
    m = wheel.missing
    tol = float(interval_tolerance)
    out_pos: list[np.ndarray] = []
    out_tooth: list[np.ndarray] = []
    out_rev: list[np.ndarray] = []
    out_weak: list[np.ndarray] = []
    out_amp: list[np.ndarray] = []
    n_rev = gaps.size
    rev_valid = np.zeros(n_rev, dtype=bool)
    rev_weak = np.full(n_rev, -1, dtype=np.int8)
    rev_gap = ratio[gaps]
    errors = 0
    # edges before the first gap: teeth counted back from the last tooth (revolution -1)
    first = gaps[0]
    k_before = np.arange(first + 1)
    teeth_before = nt - 1 - (first - k_before)
    keep = teeth_before >= 1
    out_pos.append(pos[:first + 1][keep])
    out_tooth.append(teeth_before[keep].astype(np.int64))
    out_rev.append(np.full(int(keep.sum()), -1, dtype=np.int64))
    out_weak.append(np.zeros(int(keep.sum()), dtype=np.int8))
    out_amp.append(amp[:first + 1][keep])
    for r in range(n_rev):
        g = gaps[r]
        last = gaps[r + 1] if r + 1 < n_rev else pos.size - 1  # index of the last edge of revolution r
        count = last - g  # edges after the gap up to and including the last one
        seg = slice(g + 1, last + 1)
        seg_pos = pos[seg]
        complete = r + 1 < n_rev
        gr = ratio[g]
        weak_state = -1
        if complete:
            if count == nt and abs(gr - (m + 1)) <= tol + 0.5:
                first_tooth = 0
                weak_state = WEAK_TRIGGERED if amp[g + 1] < 0.75 * np.median(amp[seg]) else WEAK_NONE
            elif count == nt - 1 and abs(gr - (m + 2)) <= tol + 0.5:
                first_tooth = 1
            else:
                errors += 1
                continue
            inner = ratio[g + 1:last] if first_tooth == 1 else ratio[g + 2:last]
            if inner.size and np.any(np.abs(inner - 1.0) > tol):
                errors += 1
                continue
        else:
            # the last, partial revolution: tooth 0 present if the gap looks like missing + 1
            first_tooth = 0 if gr < m + 1.5 else 1
            weak_state = -1
            if first_tooth == 0:
                weak_state = WEAK_TRIGGERED if amp[g + 1] < 0.75 * np.median(amp) else WEAK_NONE
            inner = ratio[g + 1:last]
            bad = np.flatnonzero(np.abs(inner[1:] - 1.0) > tol) if inner.size > 1 else np.zeros(0, dtype=np.int64)
            if bad.size:
                seg = slice(g + 1, g + 2 + int(bad[0]))
                seg_pos = pos[seg]
        teeth = first_tooth + np.arange(seg_pos.size, dtype=np.int64)
        keep = teeth < nt
        seg_pos, teeth, seg_amp = seg_pos[keep], teeth[keep], amp[seg][keep]
        seg_weak = np.zeros(seg_pos.size, dtype=np.int8)
        if first_tooth == 0 and seg_weak.size:
            seg_weak[0] = max(weak_state, 0)
        if first_tooth == 1 and signal_v is not None:
            p_loc = pitch[g]
            found = find_weak_pulse(signal_v, pos[g] + (m + 0.2) * p_loc, pos[g + 1] - 0.35 * p_loc,
                                    polarity, fraction, weak_min_amplitude_v)
            if found is not None:
                weak_state = WEAK_RECOVERED
                seg_pos = np.concatenate([[found[0]], seg_pos])
                teeth = np.concatenate([[0], teeth])
                seg_amp = np.concatenate([[found[1]], seg_amp])
                seg_weak = np.concatenate([np.array([WEAK_RECOVERED], dtype=np.int8), seg_weak])
        rev_weak[r] = weak_state
        rev_valid[r] = complete
        out_pos.append(seg_pos)
        out_tooth.append(teeth)
        out_rev.append(np.full(seg_pos.size, r, dtype=np.int64))
        out_weak.append(seg_weak)
        out_amp.append(seg_amp)
    return ToothTrack(wheel=wheel, position=np.concatenate(out_pos), tooth=np.concatenate(out_tooth),
                      revolution=np.concatenate(out_rev), weak=np.concatenate(out_weak),
                      amplitude_v=np.concatenate(out_amp), rev_valid=rev_valid, rev_weak=rev_weak,
                      rev_gap_ratio=rev_gap, pattern_errors=errors)


# --------------------------------------------------------------------------------------------
# crank angle


@dataclass(frozen=True, eq=False)
class AngleMap:
    """Crank angle as a function of sample position over one run of valid revolutions.

    ``angle_deg(position)``: unwrapped angle after the nominal tooth-0 position of revolution
    ``first_revolution`` (revolution r's tooth 0 is at 360 (r - first_revolution));
    ``start`` / ``stop``: sample positions of the first / last knot (the map is only valid in
    between). ``knots``: positions of the teeth used; ``sample_index`` / ``sample_angle_deg``:
    the angle at every whole sample inside the map.
    """

    first_revolution: int
    n_revolutions: int
    start: float
    stop: float
    knots: np.ndarray
    knot_angle_deg: np.ndarray
    spline: CubicSpline
    sample_index: np.ndarray
    sample_angle_deg: np.ndarray

    def angle_deg(self, position) -> np.ndarray:
        return self.spline(np.asarray(position, dtype=np.float64))


    def position_of(self, angle_deg) -> np.ndarray:
        """Sample position at given unwrapped angles (NaN outside the map)."""
        a = np.asarray(angle_deg, dtype=np.float64)
        return np.interp(a, self.sample_angle_deg, self.sample_index.astype(np.float64), left=np.nan, right=np.nan)


def valid_runs(track: ToothTrack) -> list[tuple[int, int]]:
    """(first, last) revolution of each run of consecutive valid revolutions."""
    runs = []
    r = 0
    v = track.rev_valid
    while r < v.size:
        if v[r]:
            s = r
            while r + 1 < v.size and v[r + 1]:
                r += 1
            runs.append((s, r))
        r += 1
    return runs


def angle_map(track: ToothTrack, first_rev: int, last_rev: int, *, exclude_teeth: tuple[int, ...] | None = None
              ) -> AngleMap:
    """Angle spline through the regular teeth of revolutions first_rev..last_rev (all valid),
    plus tooth 1 of revolution last_rev + 1 when present (it closes the last gap)."""
    nt = track.wheel.n_teeth
    excl = (0, nt - 1) if exclude_teeth is None else tuple(exclude_teeth)
    sel = (track.revolution >= first_rev) & (track.revolution <= last_rev)
    nxt = (track.revolution == last_rev + 1) & (track.tooth >= 1) & (track.tooth <= 2)
    sel = (sel | nxt) & ~np.isin(track.tooth, excl)
    pos = track.position[sel]
    ang = 360.0 * (track.revolution[sel] - first_rev) + track.wheel.pitch_deg * track.tooth[sel]
    if pos.size < 8:
        raise DaqSignalError(f"revolutions {first_rev}..{last_rev}: only {pos.size} teeth for the angle map")
    order = np.argsort(pos)
    pos, ang = pos[order], ang[order]
    if np.any(np.diff(ang) <= 0):
        raise DaqSignalError("tooth angles are not increasing with time (tooth numbering is inconsistent)")
    spline = CubicSpline(pos, ang)
    idx = np.arange(int(math.ceil(pos[0])), int(math.floor(pos[-1])) + 1, dtype=np.int64)
    sa = spline(idx.astype(np.float64))
    if np.any(np.diff(sa) <= 0):
        raise DaqSignalError("the crank-angle spline is not increasing (tooth times are inconsistent)")
    return AngleMap(first_revolution=first_rev, n_revolutions=last_rev - first_rev + 1, start=float(pos[0]),
                    stop=float(pos[-1]), knots=pos, knot_angle_deg=ang, spline=spline, sample_index=idx,
                    sample_angle_deg=sa)


@dataclass(frozen=True)
class ToothIntervals:
    """Mean speed over each regular tooth interval of an angle map's revolutions.

    ``mid_angle_deg``: nominal mid angle of the interval in the map's (unwrapped) angle,
    ``mid_position``: sample position of its middle (mean of the two edges),
    ``omega_rad_s``: pitch / interval time, ``tooth``: index of the first tooth,
    ``revolution``: revolution index (track numbering).
    """

    mid_angle_deg: np.ndarray
    mid_position: np.ndarray
    omega_rad_s: np.ndarray
    tooth: np.ndarray
    revolution: np.ndarray


def tooth_intervals(track: ToothTrack, amap: AngleMap, sample_rate_hz: float,
                    exclude_teeth: tuple[int, ...] | None = None) -> ToothIntervals:
    """Intervals between consecutive regular teeth (same revolution, neither excluded)."""
    nt = track.wheel.n_teeth
    excl = np.asarray((0, nt - 1) if exclude_teeth is None else exclude_teeth, dtype=np.int64)
    r0 = amap.first_revolution
    r1 = r0 + amap.n_revolutions - 1
    sel = (track.revolution >= r0) & (track.revolution <= r1)
    pos, tooth, rev = track.position[sel], track.tooth[sel], track.revolution[sel]
    ok = (np.diff(rev) == 0) & (np.diff(tooth) == 1) & ~np.isin(tooth[:-1], excl) & ~np.isin(tooth[1:], excl)
    i = np.flatnonzero(ok)
    dt = (pos[i + 1] - pos[i]) / float(sample_rate_hz)
    pitch = track.wheel.pitch_deg
    return ToothIntervals(mid_angle_deg=360.0 * (rev[i] - r0) + pitch * (tooth[i] + 0.5),
                          mid_position=0.5 * (pos[i] + pos[i + 1]), omega_rad_s=math.radians(pitch) / dt,
                          tooth=tooth[i].copy(), revolution=rev[i].copy())


# --------------------------------------------------------------------------------------------
# phase, firing, per-cycle pressure


@dataclass(frozen=True)
class PhaseResult:
    """720 deg phase of one angle map: revolution parity ``compression_parity`` (0/1, relative to
    the map's first revolution) holds the compression TDC. ``peak_ratio_median`` /
    ``peak_ratio_min``: per cycle, swing of the compression-revolution peak above the cycle
    minimum over that of the other revolution's peak at the same place; ``agreement``:
    fraction of cycles whose own larger peak is in the chosen revolution; ``cycles``: cycles
    compared; ``peak_offset_deg``: median angle of the compression peak after the expected
    TDC (a motored cycle peaks about 1 deg before TDC, a fired one 10-30 deg after; tens of
    degrees more mean that ``tdc_after_tooth0_deg`` does not fit the data)."""

    compression_parity: int
    peak_ratio_median: float
    peak_ratio_min: float
    agreement: float
    cycles: int
    peak_offset_deg: float


def _window(amap: AngleMap, a0: float, a1: float) -> tuple[int, int] | None:
    sa = amap.sample_angle_deg
    if a0 < sa[0] or a1 > sa[-1]:
        return None
    i0 = int(np.searchsorted(sa, a0))
    i1 = int(np.searchsorted(sa, a1, side="right"))
    return (i0, i1) if i1 > i0 else None


def find_phase(amap: AngleMap, pressure: np.ndarray, tdc_after_tooth0_deg: float,
               half_window_deg: float = 45.0) -> PhaseResult:
    """Which revolutions hold the compression TDC, from the pressure peaks (no cam sensor needed).

    ``tdc_after_tooth0_deg``: angle from the nominal tooth-0 position to the TDC of the
    revolution (``wheel.first_tooth_to_tdc1_deg``). The parity is decided on the maxima of
    whole revolutions centred on the expected TDCs, so it is right even when that angle is
    off (then ``peak_offset_deg`` says by how much); the reliability ratio compares the two
    revolutions within ``half_window_deg`` of the located peak. Works for fired and motored
    cycles (the gas-exchange TDC has no compression peak). Raises :class:`DaqSignalError`
    without two covered revolutions.
    """
    p = np.asarray(pressure, dtype=np.float64)
    idx_s = amap.sample_index
    sa = amap.sample_angle_deg
    n = amap.n_revolutions
    peaks = np.full(n + 2, np.nan)
    where = np.full(n + 2, np.nan)
    for r in range(-1, n + 1):
        c = 360.0 * r + tdc_after_tooth0_deg
        w = _window(amap, c - 180.0, c + 180.0)
        if w is None:
            continue
        seg = p[idx_s[w[0]:w[1]]]
        k = int(np.argmax(seg))
        peaks[r + 1] = seg[k]
        where[r + 1] = sa[w[0] + k] - c
    ok = np.flatnonzero(np.isfinite(peaks))
    if ok.size < 2:
        raise DaqSignalError(f"only {ok.size} whole revolution(s) covered by the data: cannot find the 720 deg phase")
    revs = ok - 1
    means = [np.mean(peaks[ok[revs % 2 == q]]) if np.any(revs % 2 == q) else -np.inf for q in (0, 1)]
    q = int(np.argmax(means))
    comp = ok[revs % 2 == q]
    offset = float(np.median(where[comp]))
    ratios = []
    agree = 0
    for j in comp:
        r = j - 1
        c = 360.0 * r + tdc_after_tooth0_deg + offset
        wc = _window(amap, c - half_window_deg, c + half_window_deg)
        others = [_window(amap, c + s - half_window_deg, c + s + half_window_deg) for s in (-360.0, 360.0)]
        others = [o for o in others if o is not None]
        base_w = _window(amap, c - 360.0, c + 360.0) or _window(amap, c - 180.0, c + 180.0)
        if wc is None or not others or base_w is None:
            continue
        pk = float(p[idx_s[wc[0]:wc[1]]].max())
        other = float(np.mean([p[idx_s[o[0]:o[1]]].max() for o in others]))
        base = float(p[idx_s[base_w[0]:base_w[1]]].min())
        agree += int(pk > other)
        den = other - base
        ratios.append((pk - base) / den if den > 0 else float("inf"))
    if not ratios:
        raise DaqSignalError("no complete pair of revolutions: cannot rate the 720 deg phase")
    rr = np.asarray(ratios)
    return PhaseResult(compression_parity=q, peak_ratio_median=float(np.median(rr)), peak_ratio_min=float(rr.min()),
                       agreement=agree / rr.size, cycles=int(rr.size), peak_offset_deg=offset)


def resample_cycle(amap: AngleMap, values: np.ndarray, tdc_angle_deg: float, angle_start_deg: float,
                   step_deg: float, n_points: int) -> np.ndarray | None:
    """``values`` (one per sample) on the grid tdc + angle_start + k step, k < n_points, by
    linear interpolation in angle; None when the grid leaves the map."""
    a0 = tdc_angle_deg + angle_start_deg
    a1 = a0 + step_deg * (n_points - 1)
    sa = amap.sample_angle_deg
    if a0 < sa[0] or a1 > sa[-1]:
        return None
    i0 = max(int(np.searchsorted(sa, a0)) - 1, 0)
    i1 = min(int(np.searchsorted(sa, a1)) + 1, sa.size - 1)
    idx = amap.sample_index[i0:i1 + 1]
    grid = a0 + step_deg * np.arange(n_points)
    return np.interp(grid, sa[i0:i1 + 1], np.asarray(values, dtype=np.float64)[idx])


def firing_indicator(cycle_pressure: np.ndarray, angle_start_deg: float, step_deg: float,
                     probe_deg: float = 40.0) -> float:
    """(p(+probe) - p(-probe)) / (p(0) - p(-180)) of one cycle on its ATDC grid (offset and
    gain free): about -0.1..0 motored, clearly > 0 fired; NaN when the grid lacks the angles
    or the compression swing is not positive."""
    p = np.asarray(cycle_pressure, dtype=np.float64)
    ang = angle_start_deg + step_deg * np.arange(p.size)

    def at(a: float) -> float:
        if a < ang[0] or a > ang[-1]:
            return float("nan")
        return float(np.interp(a, ang, p))

    den = at(0.0) - at(-180.0)
    if not den > 0:
        return float("nan")
    return (at(probe_deg) - at(-probe_deg)) / den


__all__ = [
    "DaqSignalError", "SignalLevels", "signal_levels", "TriggerSettings", "auto_trigger", "Pulses",
    "detect_pulses", "WheelSpec", "ToothTrack", "assign_teeth", "find_weak_pulse", "WEAK_NONE", "WEAK_TRIGGERED",
    "WEAK_RECOVERED", "AngleMap", "angle_map", "valid_runs", "ToothIntervals", "tooth_intervals", "PhaseResult",
    "find_phase", "resample_cycle",
    "firing_indicator", "POLARITIES",
]
