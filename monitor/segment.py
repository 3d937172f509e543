"""The per-segment core both drivers share: the offline one (``monitor identify``,
``batch``, the diagnosis: :mod:`monitor.analysis`) and the streaming one (the node,
:mod:`monitor.node`).

A segment is the steady blocks of one operating point (:class:`Segment`). What happens to
a block on its way to a fit is the same in both: steady or not (:func:`is_steady`); a
short block at an operating-point change down to :data:`MIN_BLOCK_CYCLES` (cranking
:data:`MIN_CRANKING_BLOCK_CYCLES`); misfiring cycles and a dynamometer's speed drift taken
out (:func:`identification_block`); the operating point after lost data from the data
(:func:`operating_point_after_loss`); the wheel orders not learned while firing
(:data:`FIRED_UNLEARNED_ORDERS`); and the fired fit itself with its settings
(:func:`fit_fired`: the measured load torque where the operating point gives it, the
unlearned wheel orders in the standard errors).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .engine.config import EngineConfig
from .errors import MonitorError
from .identify.speed import SpeedFitOptions, fit_speed
from .signal.chain import AveragedCycle
from .signal.oplabel import ModeInference, infer_mode
from .signal.smoothing import periodic_smoothing_spline
from .signal.sync import WheelLayout
from .signal.types import OperatingPoint, PressureCycle


class AnalysisError(MonitorError):
    """A recording or request the offline analysis cannot work with (too few blocks or
    cycles, an unknown source); unlike ``NothingIdentifiable`` it is bad input (exit 2)."""


STEADY_SPEED_SPREAD = 0.02  # a block is steady when its mean speed trends by less than 2 %


def is_steady(block: AveragedCycle, spread: float = STEADY_SPEED_SPREAD) -> bool:
    """True when the block's mean speed does not trend by more than ``spread``: the mean of
    its first and of its last quarter of cycles differ by less than that (relative). A block
    that straddles a speed ramp is not an averaged steady cycle; a single misfire (a dip
    the dyno controller recovers) is not a trend."""
    rpm = np.asarray(block.cycle_speed_rpm, dtype=float)
    if rpm.size == 0:
        return False
    q = max(1, rpm.size // 4)
    return bool(abs(rpm[-q:].mean() - rpm[:q].mean()) <= spread * rpm.mean())


@dataclass
class Segment:
    op: OperatingPoint
    blocks: list[AveragedCycle] = field(default_factory=list)
    pressure: list[PressureCycle] = field(default_factory=list)
    t_start_ns: int = 0
    t_end_ns: int = 0
    transient_blocks: int = 0
    #: the segment follows lost data (a ``DataLoss``: the reader's reason) before any
    #: operating-point message: its operating point was inferred from its blocks
    after_loss: str | None = None
    inferred: ModeInference | None = None

    def add(self, block: AveragedCycle) -> None:
        if is_steady(block):
            self.blocks.append(block)
        else:
            self.transient_blocks += 1

    @property
    def mode(self) -> str:
        """The operating mode; ``"unknown"`` after lost data when the blocks did not tell."""
        if self.inferred is not None and self.inferred.mode is None:
            return "unknown"
        return self.op.mode

    def mean_omega(self) -> tuple[np.ndarray, float, int]:
        """Cycle-weighted mean of the blocks, its smoothing lambda, cycles (``block_average``)."""
        return block_average(self.blocks)


def _same_point(a: OperatingPoint, b: OperatingPoint) -> bool:
    """Consecutive phases of one operating point (several DAQ records of one load point, each
    with its own operating-point message and a sync loss between them): the same mode and
    inputs, mean speeds within ``SAME_OPERATING_POINT_SPEED``."""
    if a.mode != b.mode or a.speed_rpm is None or b.speed_rpm is None:
        return False
    keys = ("load_torque_nm", "ignition_deg_btdc", "lambda_", "intake_pressure_pa", "intake_temperature_k",
            "coolant_temperature_k")
    if any(getattr(a, k, None) != getattr(b, k, None) for k in keys):
        return False
    return abs(a.speed_rpm - b.speed_rpm) <= SAME_OPERATING_POINT_SPEED * max(a.speed_rpm, b.speed_rpm)


def merge_same_operating_points(segs: list[Segment]) -> list[Segment]:
    """Consecutive segments of the same operating point (``_same_point``; not after lost
    data) as one: their steady blocks, transient counts and pressure cycles together, the
    first one's operating point with the cycle-weighted mean speed. Several 0.5 s DAQ
    records of one load point then give one phase with a block per record instead of
    phases too short to identify or to diagnose (which needs two blocks)."""
    out: list[Segment] = []
    for s in segs:
        prev = out[-1] if out else None
        if (prev is not None and s.after_loss is None and prev.after_loss is None and s.blocks and prev.blocks
                and _same_point(prev.op, s.op)):
            n_p = sum(b.cycles_used for b in prev.blocks)
            n_s = sum(b.cycles_used for b in s.blocks)
            speed = (prev.op.speed_rpm * n_p + s.op.speed_rpm * n_s) / (n_p + n_s)
            extra = dict(prev.op.extra or {})
            extra["merged_phases"] = int(extra.get("merged_phases", 1)) + 1
            merged = Segment(replace(prev.op, speed_rpm=speed, extra=extra), prev.blocks + s.blocks,
                             prev.pressure + s.pressure, prev.t_start_ns, s.t_end_ns,
                             prev.transient_blocks + s.transient_blocks)
            out[-1] = merged
        else:
            out.append(s)
    return out


def block_average(blocks, select: slice = slice(None),
                  smoothing_lambda: float | None = None) -> tuple[np.ndarray, float, int]:
    """Cycle-weighted mean of the averaged blocks ``blocks[select]`` as one smoothed trace.

    Each block comes smoothed with its own lambda; a mean of traces smoothed differently has
    no single smoothing operator a model could be passed through. So the blocks' raw means
    are averaged and smoothed once, with the cycle-weighted median of the blocks' lambdas
    (robust: a block whose cycle scatter is dominated by a single event, e.g. a misfire,
    gets a lambda that flattens it, and a mean of lambdas would follow that one block).
    Blocks with equal lambdas give exactly the mean of their smoothed traces.
    ``smoothing_lambda``: use this lambda instead (e.g. the whole segment's for its halves).
    Returns (omega (720,), lambda, cycles)."""
    sel = list(blocks)[select]
    if not sel:
        raise AnalysisError("block_average needs at least one block")
    w = np.array([b.cycles_used for b in sel], dtype=float)
    lam = _weighted_median(np.array([float(b.smoothing_lambda) for b in sel]), w) \
        if smoothing_lambda is None else float(smoothing_lambda)
    raw = np.average(np.vstack([b.omega_raw_rad_s for b in sel]), axis=0, weights=w)
    om = periodic_smoothing_spline(raw, 1.0, lam).values if lam > 0 else raw
    return om, lam, int(w.sum())


def cycle_misfire_events(cycles: np.ndarray, cfg: EngineConfig, z_threshold: float = 8.0,
                         pooled: bool = False) -> dict:
    """Misfires: cycles whose speed gain over one cylinder's expansion stroke collapses.

    Metric per cycle c and cylinder k: mean omega over 60..150 deg after TDC_k minus mean
    omega over -60..0 deg; a robust z-score against the median and MAD of that cylinder
    over all cycles; z below -``z_threshold`` is a misfire. Combustion variation (COV of
    IMEP of a few per cent) stays within a few MAD, a missing combustion is tens of MAD.
    The metric itself need not be positive: at high speed the reciprocating masses'
    inertia torque outweighs the gas torque over these windows; a misfire lowers it.
    ``pooled``: one MAD over all cylinders (deviations from each cylinder's median), for
    few cycles (one block of 10), where a MAD of 10 values is itself uncertain.
    """
    c = np.asarray(cycles, dtype=float)
    n_cyc, n_cyl = c.shape[0], cfg.engine.cylinders
    # the cycles are consecutive in time: windows that cross a cycle boundary (cylinder 1
    # fires at the boundary) take the neighbouring cycle's samples
    series = c.ravel()
    z = np.zeros((n_cyc, n_cyl))
    dev = np.full((n_cyc, n_cyl), np.nan)
    mads = np.full(n_cyl, np.nan)
    for k, tdc in enumerate(cfg.engine.firing_tdc_deg):
        i0 = np.arange(n_cyc) * 720 + int(round(tdc))
        ok = (i0 - 60 >= 0) & (i0 + 151 <= series.size)
        metric = np.full(n_cyc, np.nan)
        for j in np.flatnonzero(ok):
            metric[j] = series[i0[j] + 60:i0[j] + 151].mean() - series[i0[j] - 60:i0[j] + 1].mean()
        m_ok = metric[np.isfinite(metric)]
        if m_ok.size < 4:
            continue
        med = np.median(m_ok)
        dev[:, k] = metric - med
        mads[k] = 1.4826 * np.median(np.abs(m_ok - med))
    floor = 1e-6 * abs(np.mean(c))
    if pooled and np.isfinite(dev).sum() >= 4:
        d = dev[np.isfinite(dev)]
        mads = np.where(np.isfinite(mads), 1.4826 * np.median(np.abs(d)), np.nan)
    for k in range(n_cyl):
        if np.isfinite(mads[k]):
            z[:, k] = np.where(np.isfinite(dev[:, k]), dev[:, k] / max(mads[k], floor), 0.0)
    hits = z < -z_threshold
    count = int(hits.sum())
    cyls = {int(k + 1): int(hits[:, k].sum()) for k in range(n_cyl) if hits[:, k].any()}
    score = float(np.sum(np.clip(-z[hits] / z_threshold, 0, 10))) if count else 0.0
    text = (f"{count} misfire(s) in {n_cyc} cycles (robust z < -{z_threshold:g} of the expansion-stroke speed gain); "
            f"per cylinder {cyls}; most extreme z = {z.min():.1f}")
    return {"count": count, "cylinders": cyls, "cycle_has_misfire": hits.any(axis=1), "score": score, "text": text,
            "z_min": float(z.min())}


def drift_free_mean(cycles: np.ndarray, t_start_s: np.ndarray, keep: np.ndarray, window_deg: int = 30) -> dict:
    """Mean cycle of the ``keep`` cycles with each cycle's slow speed drift removed.

    A speed-controlled dynamometer answers a misfire (or any torque step) with a recovery
    over a few cycles; in those cycles the speed ramps, and an average without the
    misfiring cycles is no longer periodic (the ramps no longer cancel). The drift over
    cycle c is the change of its start level to the next cycle's (mean over the first
    ``window_deg`` degrees of both: same crank phase, so the engine's own ripple cancels);
    a linear ramp of that size, centred on the cycle, is subtracted. Cycles without a
    consecutive successor (end of the data, a gap) are left out. Returns
    ``{"mean": (720,), "used": bool mask, "drift_rad_s": per-cycle drift (nan unused),
    "cycles": the used cycles detrended (n_used, 720)}``.
    """
    c = np.asarray(cycles, float)
    t = np.asarray(t_start_s, float)
    keep = np.asarray(keep, bool)
    n, npts = c.shape
    if n < 2:
        raise AnalysisError("drift_free_mean needs at least two consecutive cycles")
    dt = np.diff(t)
    period = float(np.median(dt))
    consecutive = np.abs(dt - period) < 0.25 * period
    level = c[:, :window_deg].mean(axis=1)
    drift = np.full(n, np.nan)
    drift[:-1] = np.where(consecutive, level[1:] - level[:-1], np.nan)
    used = keep & np.isfinite(drift)
    if not used.any():
        raise AnalysisError("no kept cycle has a consecutive successor: the drift cannot be measured")
    ramp = (np.arange(npts) + 0.5) / npts - 0.5
    clean = c[used] - drift[used, None] * ramp[None, :]
    return {"mean": clean.mean(axis=0), "used": used, "drift_rad_s": np.where(used, drift, np.nan), "cycles": clean}


#: fewest cycles in a block for the misfire test (a robust scale from fewer is meaningless)
MISFIRE_MIN_CYCLES = 6


#: a block whose speed level moves by more than this fraction of its mean speed from its
#: first to its last cycle is detrended (clean steady blocks of the bench: < 4e-4; a
#: dynamometer's recovery after a misfire: 2e-3..1.5e-2)
DRIFT_REL = 1e-3


def identification_block(cfg: EngineConfig, block: AveragedCycle, smoothing: float | str = "risk"
                         ) -> tuple[AveragedCycle, dict | None]:
    """The fired block as identification should see it: misfiring cycles left out, the
    speed drift of the cycles removed.

    The models describe a periodic cycle in which every cylinder burns. A block mean that
    contains a misfire is no such cycle, and its cycle-to-cycle scatter makes the smoothing
    rule flatten the trace (the fit then has nothing left to fit and keeps its start
    values). A block in which the speed still ramps (a speed-controlled dynamometer
    recovering from a misfire over a few cycles) has a mean whose end does not meet its
    start, a jump of about the ramp over the number of cycles, which the fit absorbs into
    the combustion parameters.

    Misfires: :func:`cycle_misfire_events` on the block's cycles with the
    robust scale pooled over the cylinders (a MAD of one block's 10 values per cylinder is
    itself uncertain). Drift: each kept cycle's start level to the next cycle's
    (:func:`drift_free_mean`; the block's last cycle has no successor and is
    left out), removed as a linear ramp when misfires were found or the level moved by more than
    ``DRIFT_REL`` of the mean speed over the block, and each cycle's mean level brought to
    the block's (the scatter, ``omega_std_rad_s`` and ``noise_rad_s``, is then the engine's,
    not the speed controller's). The kept cycles are averaged and smoothed with
    ``smoothing`` against their own scatter.

    Returns (block, None) when neither applies (or the block has fewer than
    ``MISFIRE_MIN_CYCLES`` cycles); otherwise (a new block: ``cycles_used`` the kept count,
    flags ``misfire_excluded`` and/or ``drift_removed``, the cycle-resolved traces those
    kept and detrended; {"count", "cylinders", "cycles_kept", "drift_rad_s", "text"}).
    """
    c = np.asarray(block.cycle_omega_rad_s, dtype=float)
    if c.ndim != 2 or c.shape[0] < MISFIRE_MIN_CYCLES:
        return block, None
    t_s = np.asarray(block.cycle_t_start_ns, dtype=float) * 1e-9
    if t_s.shape != (c.shape[0],):
        raise ValueError(f"block starting at {block.t_start_ns} ns: {c.shape[0]} cycle traces but "
                         f"{t_s.size} cycle start times (cycle_t_start_ns); they must be one per cycle")
    ev = cycle_misfire_events(c, cfg, pooled=True)
    keep = ~np.asarray(ev["cycle_has_misfire"], dtype=bool)
    level = c[:, :30].mean(axis=1)
    moved = float(level[-1] - level[0])
    drifting = abs(moved) > DRIFT_REL * float(np.mean(c))
    if (not ev["count"] and not drifting) or keep.sum() < 2:
        return block, None
    try:
        dfm = drift_free_mean(c, t_s, keep)
    except ValueError:
        return block, None
    # a cycle without a consecutive successor (the block's last) has no measured drift and
    # is left out: in a recovery the drift changes from cycle to cycle, a neighbour's is no
    # estimate of it
    keep = dfm["used"]
    if keep.sum() < 2:
        return block, None
    kept = dfm["cycles"]
    # and each kept cycle's level brought to the block's (the mean is unchanged; the
    # controller's slow motion is no cycle-to-cycle scatter of the engine's cycle)
    kept = kept - (kept.mean(axis=1) - kept.mean())[:, None]
    n = kept.shape[0]
    raw = kept.mean(axis=0)
    std = kept.std(axis=0, ddof=1)
    sm = periodic_smoothing_spline(raw, 1.0, smoothing, cycles=kept)
    rpm = np.asarray(block.cycle_speed_rpm, dtype=float)[keep]
    flags = tuple(block.flags) + (("misfire_excluded",) if ev["count"] else ()) + ("drift_removed",)
    new = replace(block, cycles_used=int(n), omega_rad_s=sm.values, omega_raw_rad_s=raw, omega_std_rad_s=std,
                  cycle_omega_rad_s=kept, mean_speed_rpm=float(len(rpm) / np.sum(1.0 / rpm)), flags=flags,
                  cycle_t_start_ns=np.asarray(block.cycle_t_start_ns)[keep], cycle_speed_rpm=rpm,
                  noise_rad_s=float(np.sqrt(np.mean(std**2) / n)), smoothing_lambda=sm.lam,
                  smoothing_rule=sm.rule, _spline=[])
    text = (f"{ev['count']} misfire(s) in {c.shape[0]} cycles (cylinders {ev['cylinders']}), identified on the "
            f"{n} burning cycles" if ev["count"] else
            f"speed drift {moved:+.2f} rad/s over the block's {c.shape[0]} cycles removed")
    info = {"count": int(ev["count"]), "cylinders": ev["cylinders"], "cycles_kept": int(n),
            "drift_rad_s": moved, "text": text}
    return new, info


def _sum_counts(dicts: list[dict]) -> dict[int, int]:
    out: dict[int, int] = {}
    for d in dicts:
        for k, v in d.items():
            out[int(k)] = out.get(int(k), 0) + int(v)
    return dict(sorted(out.items()))


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    v, c = values[order], np.cumsum(weights[order])
    return float(v[int(np.searchsorted(c, 0.5 * c[-1]))])


#: fewest cycles of a short block: at an operating-point change (and at the end of the
#: recording) the block in progress is closed with what it has when it holds at least this
#: many complete cycles (two: a mean and a cycle-to-cycle scatter for the smoothing rule; an
#: 11-cycle DAQ record is one block); fewer are dropped and counted
#: (``ChainStats.discarded_cycles``). Measured on the bench: sync and cam phase cost about two
#: cycles from standstill, so 4 cranking cycles (2 s at 250 rpm) give 2 complete ones.
MIN_BLOCK_CYCLES = 2


#: a cranking phase is identified on one complete cycle (the compression ratio from the
#: compression peaks, no smoothing choice to make): 1.5 s of cranking at 250 rpm leaves one
#: after sync and cam phase (foreign_08: CR 9.636 from it, 9.623-9.629 from 4 cycles on the
#: other recordings of the same engine)
MIN_CRANKING_BLOCK_CYCLES = 1


def _min_cycles(op: OperatingPoint, min_block_cycles: int) -> int:
    return min(min_block_cycles, MIN_CRANKING_BLOCK_CYCLES) if op.mode == "cranking" else min_block_cycles


#: a segment after lost data keeps the operating point before the loss (its load, ignition,
#: intake state) when the inferred mode is the same and its speed within this fraction
SAME_OPERATING_POINT_SPEED = 0.05


def _label_after_loss(cfg: EngineConfig, seg: Segment) -> None:
    """The operating point of a segment after lost data, inferred from its steady blocks
    (``monitor.signal.oplabel.infer_mode``). The same mode at the same speed as before the
    loss keeps the operating point before it; otherwise a new one with the inferred mode and
    the measured speed only (load, ignition, intake unknown); undecided: ``mode`` "unknown",
    the segment is used as no phase."""
    inf = infer_mode(seg.blocks, cfg.engine.cylinders)
    seg.inferred = inf
    op = operating_point_after_loss(seg.op, inf, seg.t_start_ns)
    if op is not None:
        seg.op = op


def operating_point_after_loss(prev: OperatingPoint, inf: ModeInference, log_time_ns: int) -> OperatingPoint | None:
    """The operating point of data after lost data, from what its blocks look like: None to
    keep ``prev`` (the mode undecided, or the same mode at a speed within
    ``SAME_OPERATING_POINT_SPEED``), otherwise a new one with the inferred mode and the
    measured speed only (load, ignition and intake unknown), marked ``inferred``. Used by
    ``segment_events`` (offline) and the node (streaming)."""
    if inf.mode is None:
        return None
    same = (inf.mode == prev.mode and prev.speed_rpm is not None
            and abs(inf.speed_rpm - prev.speed_rpm) <= SAME_OPERATING_POINT_SPEED * prev.speed_rpm)
    if same:
        return None
    return OperatingPoint(mode=inf.mode, speed_rpm=round(float(inf.speed_rpm), 1), log_time_ns=int(log_time_ns),
                          extra={"inferred": True})


ENGINE_ORDERS = (2, 4, 6, 8)


#: revolution orders not learned while firing: there the engine's own ripple is large and
#: its model uncertain (combustion, heat transfer, friction of an I4 act at orders 2 and 4),
#: so whatever the nominal model gets wrong there would be learned as wheel error. They stay
#: uncorrected; their possible size goes into the parameters' standard errors.
FIRED_UNLEARNED_ORDERS = (2, 4)


def filter_engine_orders(cfg: EngineConfig, est, orders=ENGINE_ORDERS):
    """The learned wheel pattern without the even low crank orders.

    Those orders carry the engine's own ripple (firing frequency of an I4 and its
    harmonics, inertia): whatever the motored-phase model gets wrong there (compression
    ratio, friction, heat transfer at that speed) would be learned as wheel error and then
    subtracted from every fired cycle. A real wheel's tooth errors put little there: the
    speed error of a tooth-position error at order q scales with q, so random errors live
    mostly in the high orders (PHYSICS_REFERENCES.md 15, order separation). The projection
    is a least-squares fit of cos/sin(q theta) to the tooth positions, removed and
    re-referenced to tooth 0; the interval errors follow from the new positions.
    """
    lay = WheelLayout.from_config(cfg)
    th = np.radians(lay.tooth_angle_deg)
    te = np.asarray(est.tooth_error_deg, dtype=float)
    cols = [np.ones_like(th)]
    for q in orders:
        cols += [np.cos(q * th), np.sin(q * th)]
    A = np.vstack(cols).T
    coef, *_ = np.linalg.lstsq(A, te, rcond=None)
    te_f = te - A[:, 1:] @ coef[1:]
    te_f = te_f - te_f[0]
    nxt = np.append(te_f[1:], 0.0)  # tooth 0 of the next revolution
    interval = (nxt - te_f) / lay.interval_deg
    return replace(est, tooth_error_deg=te_f, interval_error=interval, _m2=())


#: chain counters that mean data was lost, skipped or repaired (reordered_batches: put back in order)
_CHAIN_DAMAGE = ("lost_edges", "lost_events", "duplicates", "conflicts", "stale", "counter_restarts",
                 "sync_losses", "bad_cycles", "discarded_cycles", "invalid", "bad_cam_values", "reordered_batches")


def fired_load_torque_nm(op: OperatingPoint | None, misfire_excluded: bool) -> float | None:
    """The measured mean load torque a fired fit holds the model to: the operating point's
    (the paper's equation of motion), unless misfiring cycles were taken out of the trace
    (the measured mean holds them too); None: the load balancing the model's cycle."""
    return None if misfire_excluded or op is None else op.load_torque_nm


def fit_fired(cfg: EngineConfig, omega_rad_s: np.ndarray, inputs, measurement, *, op: OperatingPoint | None,
              noise_rad_s: float, misfire_excluded: bool, unlearned_wheel_orders: tuple[int, ...] = (),
              options=None, start=None, model=None, jacobian=None):
    """The fired fit of one averaged trace, as both drivers run it: per-cylinder m, duration
    and CF (:func:`monitor.identify.speed.fit_speed`) with the measured mean load torque as
    one more residual where the operating point gives it (:func:`fired_load_torque_nm`) and
    the wheel orders left unlearned (``unlearned_wheel_orders``: learned while firing) in
    the standard errors. ``options``: :class:`~monitor.identify.speed.SpeedFitOptions`;
    ``start``, ``model``, ``jacobian``: warm starts (see ``fit_speed``)."""
    o = options or SpeedFitOptions()
    if unlearned_wheel_orders:
        o = replace(o, unlearned_wheel_orders=tuple(int(q) for q in unlearned_wheel_orders))
    return fit_speed(cfg, omega_rad_s, inputs, start=start, options=o, model=model, measurement=measurement,
                     jacobian=jacobian, load_torque_nm=fired_load_torque_nm(op, misfire_excluded),
                     noise_rad_s=noise_rad_s)
