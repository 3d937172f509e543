"""Offline analysis of one recording: the function behind ``monitor identify``, the
diagnosis and the batch re-analysis (each Dask task calls exactly this).

Steps (what a test-bench engineer does by hand, in order):

1. Signal chain over the whole recording with wheel learning off; averaged blocks are
   grouped into segments by the operating point in force (``/bench/operating_point``).
2. Cranking segments (ignition off, ~250 rpm): compression ratio from the crank speed.
3. Wheel errors: if the recording has motored or cranking segments, a second pass learns
   tooth-pitch and run-out errors there, after removing the ripple the model predicts for
   that phase (inertia and compression torque, with the identified compression ratio),
   and applies them to the fired blocks. Without such a phase the wheel stays
   uncorrected and the result says so.
4. Fired segments: per-cylinder Wiebe m, duration and CF_alpha_w from the averaged crank
   speed (and/or from the pressure channel), compared through the measurement operator.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .engine.config import EngineConfig
from .signal.chain import SignalChain, SignalOptions
from .signal.oplabel import infer_mode
from .signal.types import DataLoss, EdgeBatch, OperatingPoint, PressureCycle
from .worker import fired_reference_ripple, inputs_from_op, wheel_reference_ripple
from .errors import MonitorError
from .segment import (_CHAIN_DAMAGE, FIRED_UNLEARNED_ORDERS, MIN_BLOCK_CYCLES, AnalysisError, Segment,
                      _label_after_loss, _min_cycles, _sum_counts, block_average, filter_engine_orders, fit_fired,
                      identification_block, is_steady, merge_same_operating_points)

SOURCES = ("speed", "pressure", "both")


def segment_events(cfg: EngineConfig, events, options: SignalOptions | None = None,
                   reference: dict | None = None, learn: bool = False,
                   wheel=None, min_block_cycles: int = MIN_BLOCK_CYCLES) -> tuple[list[Segment], SignalChain]:
    """Run the chain over recording events; blocks grouped by operating point.

    A block never spans two operating points: at each ``OperatingPoint`` the block in
    progress is closed (``SignalChain.flush``) and belongs to the phase it was measured in;
    the same at the end of the recording. ``reference``: {segment index: relative ripple
    (720)} to learn the wheel there (pass 2). ``wheel``: a ``WheelEstimate`` to apply
    (frozen) from the start (pass 3).
    """
    opts = options or SignalOptions(pitch_learning="gated" if learn else "off")
    chain = SignalChain(cfg, opts)
    if wheel is not None:
        chain.load_wheel_estimate(wheel)
    segs: list[Segment] = []
    cur = Segment(OperatingPoint(mode="fired"))
    have_op = False
    pending_rip = None

    def close(seg: Segment) -> Segment:
        if seg.after_loss is not None:
            _label_after_loss(cfg, seg)
        return seg

    for ev in events:
        if isinstance(ev, (OperatingPoint, DataLoss)):
            for b in chain.flush(_min_cycles(cur.op, min_block_cycles)):
                cur.add(b)
            # a segment after lost data that completed no block says nothing (another loss came
            # first): left out, so a run of damaged chunks does not list empty phases
            if have_op and not (cur.after_loss is not None and not cur.blocks and not cur.transient_blocks
                                and not cur.pressure) or cur.blocks:
                segs.append(close(cur))
            if isinstance(ev, DataLoss):
                # what follows may be another operating point whose message was lost: a
                # segment of its own, labelled from its data when it closes (never silently
                # taken to be the phase before the loss)
                cur = Segment(cur.op, t_start_ns=int(ev.log_time_ns or cur.t_end_ns), after_loss=ev.reason)
            else:
                cur = Segment(ev, t_start_ns=ev.log_time_ns)
                have_op = True
                chain.set_operating_point(ev)
            if learn:
                idx = len(segs)
                pending_rip = (reference or {}).get(idx)
                # learn only once the phase is steady (after its first steady block): the
                # speed ramp into the phase is not in the reference ripple
                chain.set_learning(False)
                chain.set_reference_ripple(pending_rip)
        elif isinstance(ev, EdgeBatch):
            for b in chain.feed(ev):
                cur.add(b)
                if learn and pending_rip is not None and is_steady(b):
                    chain.set_learning(True)
            cur.t_end_ns = ev.log_time_ns
        elif isinstance(ev, PressureCycle):
            cur.pressure.append(ev)
    for b in chain.finish() + chain.flush(_min_cycles(cur.op, min_block_cycles)):
        cur.add(b)
    if not segs or not (cur.after_loss is not None and not cur.blocks and not cur.transient_blocks
                        and not cur.pressure):
        segs.append(close(cur))
    return segs, chain


def operating_point_findings(segs: list[Segment], cfg: EngineConfig | None = None) -> list[str]:
    """One line per segment after lost data: the operating point inferred for it, and why;
    with ``cfg``, also one per labelled segment whose data contradict its operating-point
    message (``operating_point_mismatch``: flagged, the label is kept)."""
    out = []
    for f in inferred_operating_points(segs):
        what = (f"taken as {f['mode']}" if f["mode"] != "unknown"
                else "not used (neither cranking, motored nor fired could be told)")
        out.append(f"operating_point_inferred: segment {f['segment']} follows lost data ({f['after']}); "
                   f"its operating point is inferred from the data, {what}: {f['reason']}")
    if cfg is not None:
        for i, s in enumerate(segs):
            if s.after_loss is not None or not s.blocks:
                continue
            inf = infer_mode(s.blocks, cfg.engine.cylinders)
            if inf.mode is not None and inf.mode != s.mode:
                out.append(f"operating_point_mismatch: segment {i} is labelled {s.mode} by its operating-point "
                           f"message, but its data look {inf.mode} ({inf.reason}); the label is kept")
            elif inf.mode is None and any(m is not None and m != s.mode for m in inf.block_modes):
                out.append(f"operating_point_mismatch: segment {i} is labelled {s.mode} by its operating-point "
                           f"message, but {inf.reason}; the label is kept")
    return out


def inferred_operating_points(segs: list[Segment]) -> list[dict]:
    """The data-quality findings ``operating_point_inferred`` of segments after lost data."""
    out = []
    for i, s in enumerate(segs):
        if s.after_loss is None or s.inferred is None:
            continue
        out.append({"kind": "operating_point_inferred", "segment": i, "mode": s.mode,
                    "operating_point": s.op.to_json() if s.mode != "unknown" else None,
                    "after": s.after_loss, **{k: v for k, v in s.inferred.to_json().items() if k != "mode"}})
    return out


@dataclass
class AnalysisResult:
    path: str
    engine: str
    segments: list[dict]
    compression_ratio: float | None
    cranking: dict | None
    fired: list[dict]
    wheel: dict
    problems: list[str]
    wall_time_s: float

    def to_json(self) -> dict:
        """Everything, the traces included (``_omega_meas``/``_omega_sim`` per fired segment)."""
        return dict(self.__dict__)

    def to_dict(self) -> dict:
        """The result as JSON-able data without the traces (what ``monitor identify --json`` prints
        but the summary)."""
        d = dict(self.__dict__)
        d["fired"] = [{k: v for k, v in f.items() if not k.startswith("_")} for f in self.fired]
        return d

    def cylinder_rows(self) -> list[dict]:
        """One flat row per fired segment and cylinder of the speed fit: the segment's speed and
        cycles, the compression ratio, each parameter with its standard error, IMEP and the burn
        angles (``pyarrow.Table.from_pylist(rows)`` or ``pandas.DataFrame(rows)`` make a table)."""
        rows = []
        for i, f in enumerate(self.fired):
            sp = f.get("speed")
            if not sp:
                continue
            base = {"segment": i, "speed_rpm": sp["mean_speed_rpm"], "cycles": f["cycles_identified"],
                    "compression_ratio": self.compression_ratio, "residual_rms_rad_s": sp["residual_rms_rad_s"],
                    "load_torque_model": f.get("load_torque", {}).get("model")}
            for c in sp["cylinders"]:
                rows.append(base | {k: v for k, v in c.items() if isinstance(v, (int, float, bool, str)) or v is None})
        return rows


def _ripple_for(cfg: EngineConfig, seg: Segment, cr: float) -> np.ndarray | None:
    """Model-predicted relative speed ripple of a motored/cranking segment at its mean speed
    (``worker.wheel_reference_ripple``, the node's)."""
    from .identify.cranking import cycle_mean_speed_rpm

    if not seg.blocks:
        return None
    om, _, _ = seg.mean_omega()
    return wheel_reference_ripple(cfg, seg.op, cycle_mean_speed_rpm(om), cr)


def _fired_ripple_for(cfg: EngineConfig, seg: Segment, cr: float) -> np.ndarray | None:
    """Relative speed ripple the nominal fired model predicts for a fired segment at its mean
    speed (``worker.fired_reference_ripple``): the reference removed before learning the
    wheel while firing."""
    from .identify.cranking import cycle_mean_speed_rpm

    if not seg.blocks:
        return None
    om, _, _ = seg.mean_omega()
    return fired_reference_ripple(cfg, seg.op, cycle_mean_speed_rpm(om), cr)


def learn_wheel_errors(cfg: EngineConfig, events, segs: list[Segment], compression_ratio: float,
                       options: SignalOptions | None = None, engine_orders: tuple = (), fired: bool = True):
    """Wheel errors learned in the motored phases (model ripple, with the compression
    ratio identified from cranking, removed); without a steady motored phase (and
    ``fired``), in the steady fired phases against the nominal fired model's ripple, with
    the revolution orders ``FIRED_UNLEARNED_ORDERS`` left out (``info["orders_not_learned"]``).
    None when there is neither.

    ``engine_orders``: crank orders to drop from the learned pattern (see
    ``filter_engine_orders``). Off by default: measured on bench recordings, a random
    0.01 deg rms tooth error keeps about 6e-5 relative speed error at order 2 alone, as
    large as the combustion signature, so dropping those orders hurts more than the
    model error it avoids."""
    def references(mode: str, ripple) -> dict:
        out = {}
        for i, s in enumerate(segs):
            if s.mode == mode and s.blocks:
                rip = ripple(cfg, s, compression_ratio)
                if rip is not None:
                    out[i] = rip
        return out

    # motored phases first: the cranking ripple (+-19 %) is dominated by the compression
    # torque, whose model error would be learned as wheel error (measured: 0.17 deg rms
    # of spurious tooth error on a bench recording with a perfect wheel)
    ref = references("motored", _ripple_for)
    phase = "motored"
    if not ref and fired:
        # no motored phase: learn while firing, the nominal model's ripple removed and the
        # engine's low even orders left out (production ECUs learn while firing too)
        ref = references("fired", _fired_ripple_for)
        phase = "fired"
        engine_orders = tuple(sorted(set(engine_orders) | set(FIRED_UNLEARNED_ORDERS)))
    if not ref:
        return None, {"learned": False, "reason": "no steady motored or fired phase"}
    base = options or SignalOptions()
    from dataclasses import replace as dc_replace

    _, chain = segment_events(cfg, events, dc_replace(base, pitch_learning="gated"), reference=ref, learn=True)
    est = chain.wheel_estimate()
    if est.revolutions < 1:
        return None, {"learned": False, "reason": f"{phase} phase too short to learn"}
    filt = filter_engine_orders(cfg, est, engine_orders) if engine_orders else est
    info = {"learned": True, "phase": phase, "revolutions": int(est.revolutions),
            "revolutions_not_learned": int(chain.stats.revolutions_not_learned), "runout_rel": float(est.runout_rel),
            "runout_phase_deg": float(est.runout_phase_deg),
            "tooth_error_rms_deg": float(np.sqrt(np.mean(np.asarray(filt.tooth_error_deg) ** 2))),
            "engine_orders_removed": list(engine_orders), "orders_not_learned": list(engine_orders)}
    return filt, info


class NothingIdentifiable(MonitorError):
    """The recording is valid but holds nothing that can be identified (the message says why)."""


#: a cam sensor contradicting the phase on at least this fraction of revolutions is faulty
#: (a healthy one: none; noise or a late edge: a few)
CAM_FAULT_FRACTION = 0.5


def data_quality(rec, chain: SignalChain, engine: EngineConfig | None = None) -> dict:
    """What a command's result must say about its input: the reader's problems (lost or
    corrupt chunks, truncation, skipped messages, a defaulted engine configuration) and the
    signal chain's repairs (lost edges, sync losses, dropped cycles), with a dead or stuck
    sensor named. ``findings`` is a list of one-line texts, empty for a clean recording."""
    st = chain.stats
    counters = {k: int(getattr(st, k)) for k in _CHAIN_DAMAGE}
    findings = [f"{p.severity} {p.kind}: {p.message}" for p in rec.problems]
    if rec.truncated:
        findings.append("the recording is truncated (cut off without its summary)")
    if getattr(rec, "skipped_messages", 0):
        findings.append(f"{rec.skipped_messages} messages could not be read and were skipped")
    if engine is not None:
        findings.append(f"engine given ({engine.engine.name}, {engine.source}): the recording's "
                        + ("own /engine/config is not used" if rec.engine_from_recording else "has no /engine/config"))
    elif not rec.engine_from_recording:
        findings.append("no /engine/config in the recording: the default engine was used (--engine gives one)")
    losses = sum(isinstance(e, DataLoss) for e in getattr(rec, "events", ()))
    if losses:
        findings.append(f"operating_point_inferred: messages were lost at {losses} place(s); the operating point of "
                        f"the data after each is inferred from the data (speed level, firing-order ripple), not "
                        f"read from a message")
    for k, v in counters.items():
        if v:
            findings.append(f"signal chain: {v} {k.replace('_', ' ')}")
    if st.revolutions and st.cam_phase_errors >= CAM_FAULT_FRACTION * st.revolutions:
        findings.append(f"cam sensor: its level contradicts the cycle phase on {st.cam_phase_errors} of "
                        f"{st.revolutions} revolutions (a stuck, disconnected or inverted cam sensor); "
                        f"{st.cycles} cycles phased (check the cam sensor and its wiring)")
    if st.edges_in == 0:
        findings.append("dead sensor: the recording holds no crank edges (/crank/edges or /can/frames)")
    elif st.cycles == 0:
        findings.append(f"no complete cycle from {st.edges_in} edges: a stuck timer, a sensor that never "
                        f"synchronised (sync acquisitions {st.sync_acquisitions}) or too short a recording")
    return {"findings": findings, "chain": counters, "edges": int(st.edges_in), "cycles": int(st.cycles),
            "engine_from_recording": bool(rec.engine_from_recording), "truncated": bool(rec.truncated)}


#: fewest pressure cycles of one cylinder to learn the wheel's unlearned orders from them
PRESSURE_WHEEL_MIN_CYCLES = 10
#: a pressure cycle whose peak is below this fraction of the median peak is not burning
#: (a fired SI cycle's peak is 3-5x the motored one; cycle-to-cycle scatter is 5-15 %)
MISFIRE_PEAK_FRACTION = 0.6


def _relative_orders(om: np.ndarray, orders) -> np.ndarray:
    """Complex amplitudes z_q of the relative ripple om/mean - 1 (its cycle's linear trend
    removed) at revolution orders q on the 720-point crank-angle grid: r = Re(z e^{i q phi})."""
    phi = np.radians(np.arange(720.0))
    r = np.asarray(om, dtype=float) / np.mean(om) - 1.0
    A = np.vstack([np.ones(720), phi]).T
    r = r - A @ np.linalg.lstsq(A, r, rcond=None)[0]
    return np.array([2.0 * np.mean(r * np.exp(-1j * q * phi)) for q in orders])


def pressure_wheel_orders(cfg: EngineConfig, seg: Segment, om: np.ndarray, lam: float,
                          orders=FIRED_UNLEARNED_ORDERS) -> dict | None:
    """The wheel's error at revolution ``orders`` from the cylinder-pressure channel: the
    crank model driven by the measured pressure predicts the engine's own speed ripple
    there (the pressure-to-speed check, free of the combustion model); what the measured
    trace ``om`` (the wheel learned while firing, these orders uncorrected) has beyond it is
    the wheel's. The indicated cylinder stands for every cylinder (an I4's orders 2 and 4
    are the cylinders' mean; a cylinder unlike the others biases them by a quarter of its
    difference); its sensor offset from a polytropic fit of the compression stroke
    (-120..-40 deg ATDC); friction and inertia from the engine model. Measured on the
    foreign bench's foreign_01 (60 cycles of cylinder 2): order 2 within 5e-5 and order 4
    within 1.3e-5 of the true wheel's 2.9e-4 and 4.1e-4. None without enough pressure cycles.

    Returns {"orders", "z_rel" (complex as [re, im]), "cylinder", "cycles", "offset_pa"}."""
    from scipy.optimize import least_squares

    from .dynamics.crank import simulate_crank
    from .engine.geometry import Geometry, volume_array
    from .identify.cranking import cycle_mean_speed_rpm
    from .identify.measurement import MeasurementOperator

    by_cyl: dict[int, list[PressureCycle]] = {}
    for p in seg.pressure:
        by_cyl.setdefault(int(p.cylinder), []).append(p)
    if not by_cyl:
        return None
    k, pcs = max(by_cyl.items(), key=lambda kv: len(kv[1]))
    # the burning cycles only (as the speed trace, ``identification_block``): a misfiring
    # or partly burning cycle's peak is far below the others'
    peaks = np.array([np.max(p.pressure_pa) for p in pcs])
    pcs = [p for p, pk in zip(pcs, peaks) if pk >= MISFIRE_PEAK_FRACTION * np.median(peaks)]
    if len(pcs) < PRESSURE_WHEEL_MIN_CYCLES:
        return None
    n = min(len(p.pressure_pa) for p in pcs)
    P = np.mean([np.asarray(p.pressure_pa, dtype=float)[:n] for p in pcs], axis=0)
    a = pcs[0].angle_start_deg + pcs[0].step_deg * np.arange(n)
    sel = (a > -120.0) & (a < -40.0)
    if sel.sum() < 10 or not np.all(np.isfinite(P)):
        return None
    v = volume_array(np.radians(a[sel]), Geometry.from_config(cfg))

    def res(x):
        return (P[sel] - x[0]) - x[1] * v ** (-x[2])

    x0 = [0.0, float(P[sel][0] * v[0] ** 1.3), 1.3]
    fit = least_squares(res, x0, x_scale=[1e4, abs(x0[1]) or 1.0, 0.1])
    offset = float(fit.x[0])
    ang = np.mod(a, 720.0)
    order = np.argsort(ang)
    p720 = np.interp(np.arange(720.0), ang[order], P[order] - offset, period=720.0)
    pred = simulate_crank(cfg, np.vstack([p720] * cfg.engine.cylinders), cycle_mean_speed_rpm(om))
    z = _relative_orders(om, orders) - _relative_orders(MeasurementOperator(cfg, lam)(pred.omega_rad_s), orders)
    return {"orders": list(orders), "z_rel": [[float(c.real), float(c.imag)] for c in z], "cylinder": k,
            "cycles": len(pcs), "cycles_not_burning": int(len(peaks) - len(pcs)), "offset_pa": offset}


def add_wheel_orders(cfg: EngineConfig, est, orders_z: dict):
    """The estimate with the wheel errors ``pressure_wheel_orders`` found added. A relative
    speed error r(phi) = Re(z e^{i q phi}) is a tooth-position error e(phi) with
    de/dphi = -r (the chain reports nominal angle over measured time), so
    e = -(Re z sin(q phi) + Im z cos(q phi)) / q, evaluated at the teeth's crank angles and
    re-referenced to tooth 0 as the chain's estimates are."""
    from dataclasses import replace as dc_replace

    from .signal.sync import WheelLayout

    lay = WheelLayout.from_config(cfg)
    phi = np.radians(np.asarray(lay.tooth_angle_deg, dtype=float) + float(lay.tooth0_crank_angle_deg[0]))
    te = np.asarray(est.tooth_error_deg, dtype=float).copy()
    for q, (re, im) in zip(orders_z["orders"], orders_z["z_rel"]):
        # r(phi) = re cos(q phi) - im sin(q phi) = -de/dphi  ->  e = (-re sin(q phi) - im cos(q phi)) / q
        te += np.degrees((-re * np.sin(q * phi) - im * np.cos(q * phi)) / q)
    te = te - te[0]
    nxt = np.append(te[1:], 0.0)
    return dc_replace(est, tooth_error_deg=te, interval_error=(nxt - te) / lay.interval_deg, _m2=())


def complete_wheel_from_pressure(cfg: EngineConfig, events, est, info: dict, segs: list[Segment],
                                 options: SignalOptions | None = None):
    """After learning while firing: the orders left out, from the pressure channel of the
    steady fired segment with the most cycles where it has one (``pressure_wheel_orders``).
    Returns (estimate, segments corrected with it); unchanged without pressure. ``info``
    (the wheel info) gets ``orders_from_pressure`` and the orders that stay unlearned."""
    fired = [s for s in segs if s.mode == "fired" and s.blocks and s.pressure]
    if not fired:
        return est, segs
    s = max(fired, key=lambda s: sum(b.cycles_used for b in s.blocks))
    om, lam, _ = block_average([identification_block(cfg, b)[0] for b in s.blocks])
    pw = pressure_wheel_orders(cfg, s, om, lam, tuple(info.get("orders_not_learned", FIRED_UNLEARNED_ORDERS)))
    if pw is None:
        return est, segs
    est2 = add_wheel_orders(cfg, est, pw)
    segs2, _ = segment_events(cfg, events, options, wheel=est2)
    if len(segs2) != len(segs):
        return est, segs
    info.update(orders_from_pressure=pw, orders_not_learned=[])
    return est2, segs2


def analyze_recording(path: str | Path, *, source: str = "speed", learn_wheel: bool = True,
                      fit_blocks: bool = False, progress=None, cycles_per_block: int = 20,
                      engine: EngineConfig | None = None) -> AnalysisResult:
    """Identify compression ratio (from cranking) and per-cylinder combustion parameters.

    ``cycles_per_block``: cycles averaged per block; a phase shorter than a block is one
    short block down to ``MIN_BLOCK_CYCLES``. Raises ``NothingIdentifiable`` when neither a
    cranking phase (compression ratio) nor a steady fired phase (combustion) has a block.
    ``engine``: the engine to use instead of the recording's own (``/engine/config``; the
    shipped default when the recording has none); a data-quality finding says so."""
    from replay.reader import read_recording

    from .identify.cranking import cycle_mean_speed_rpm, fit_compression_ratio
    from .identify.measurement import MeasurementOperator

    if source not in SOURCES:
        raise AnalysisError(f"source must be one of {SOURCES}, got {source!r}")
    t0 = time.perf_counter()
    rec = read_recording(path)
    cfg = engine if engine is not None else rec.engine
    problems = [f"{p.kind}: {p.message}" if hasattr(p, "kind") else str(p) for p in rec.problems]
    sig = SignalOptions(cycles_per_block=cycles_per_block, pitch_learning="off")
    segs, chain = segment_events(cfg, rec.events, sig)
    quality = data_quality(rec, chain, engine)
    problems = problems + [f for f in quality["findings"] if f not in problems and not f.startswith(
        ("error ", "warning ", "info ", "operating_point_inferred"))]  # the last per segment, below
    if progress:
        progress("signal chain", 0.2)
    # -- compression ratio from cranking ---------------------------------------------------
    cranking = None
    cr = cfg.engine.compression_ratio
    crank_segs = [s for s in segs if s.mode == "cranking" and s.blocks]
    if crank_segs:
        s = max(crank_segs, key=lambda s: sum(b.cycles_used for b in s.blocks))
        om, lam, n = s.mean_omega()
        cf = fit_compression_ratio(cfg, om, inputs_from_op(s.op), measurement=MeasurementOperator(cfg, lam))
        cr = cf.compression_ratio
        cranking = cf.to_json() | {"cycles": n, "mean_speed_rpm": float(np.mean([b.mean_speed_rpm for b in s.blocks]))}
    cfg_id = cfg.replace(engine={"compression_ratio": cr})
    if progress:
        progress("compression ratio", 0.4)
    # -- wheel learning in motored phases (pass 2), applied frozen (pass 3) -------------------
    wheel = {"learned": False, "reason": "disabled"}
    if learn_wheel and source in ("speed", "both"):
        est, wheel = learn_wheel_errors(cfg, rec.events, segs, cr, sig)
        if est is not None:
            segs3, _ = segment_events(cfg, rec.events, sig, wheel=est)
            if wheel.get("phase") == "fired":
                est, segs3 = complete_wheel_from_pressure(cfg_id, rec.events, est, wheel, segs3, sig)
            if len(segs3) == len(segs):
                segs = segs3
    if progress:
        progress("wheel", 0.5)
    # -- fired segments --------------------------------------------------------------------
    fired = []
    segs = merge_same_operating_points(segs)
    fired_segs = [s for s in segs if s.mode == "fired" and s.blocks]
    for si, s in enumerate(fired_segs):
        entry = {"operating_point": s.op.to_json(), "blocks": len(s.blocks),
                 "cycles": int(sum(b.cycles_used for b in s.blocks)),
                 "flags": sorted({f for b in s.blocks for f in b.flags})}
        if source in ("speed", "both"):
            cleaned = [identification_block(cfg, b) for b in s.blocks]
            mis = [info for _, info in cleaned if info is not None and info["count"]]
            if mis:
                entry["misfires"] = {"cycles_excluded": int(sum(i["count"] for i in mis)),
                                     "blocks": len(mis),
                                     "cylinders": _sum_counts([i["cylinders"] for i in mis])}
            om, lam, n = block_average([b for b, _ in cleaned])
            entry["cycles_identified"] = n
            op = inputs_from_op(s.op)
            blocks = [b for b, _ in cleaned]
            wts = np.array([b.cycles_used for b in blocks], dtype=float)
            noise = float(np.sqrt(np.sum((wts * np.array([b.noise_rad_s for b in blocks])) ** 2)) / wts.sum())
            fit = fit_fired(cfg_id, om, op, MeasurementOperator(cfg_id, lam), op=s.op, noise_rad_s=noise,
                            misfire_excluded=bool(mis), unlearned_wheel_orders=tuple(
                                wheel.get("orders_not_learned", ())) if wheel.get("phase") == "fired" else ())
            entry["speed"] = {"cylinders": fit.cylinders, "residual_rms_rad_s": fit.residual_rms_rad_s,
                              "iterations": fit.fit.iterations, "model_evaluations": fit.fit.model_evaluations,
                              "wall_time_s": fit.fit.wall_time_s, "active_bounds": fit.fit.active_bounds,
                              "mean_speed_rpm": cycle_mean_speed_rpm(om),
                              "noise_rad_s": float(np.mean([b.noise_rad_s for b, _ in cleaned])),
                              "trace_noise_rad_s": noise, "smoothing_lambda": float(lam)}
            entry["_omega_meas"] = om
            entry["_omega_sim"] = fit.omega_sim_rad_s
            entry["start_of_combustion"] = {
                "convention": "ignition + model.ignition_delay_deg (the seed paper: at ignition, delay 0)",
                "ignition_delay_deg": float(cfg_id.model.ignition_delay_deg),
                "soc_deg_atdc": float(fit.cylinders[0]["soc_deg_atdc"]),
                "text": "m and duration depend on this convention; mfb10/50/90_deg_atdc do not"}
            entry["load_torque"] = dict(fit.load_torque, text=(
                "the measured mean load torque is one more residual of the speed fit (the paper's equation of motion)"
                if fit.load_torque["model"] == "measured" else
                "the load torque balancing the model's cycle (periodic steady state): "
                + ("the measured mean holds the misfiring cycles" if mis and s.op.load_torque_nm is not None
                   else "the recording gives no load_torque_nm")))
        if source in ("pressure", "both"):
            entry["pressure"] = _pressure_fits(cfg_id, s, segs)
        fired.append(entry)
        if progress:
            progress(f"fired segment {si + 1}/{len(fired_segs)}", 0.5 + 0.5 * (si + 1) / max(len(fired_segs), 1))
    if source == "pressure" and not any(f.get("pressure") for f in fired):
        raise NothingIdentifiable(f"{path}: --source pressure, but no fired phase has cylinder pressure cycles "
                                  f"(/cylinder/<k>/pressure): nothing to identify from pressure")
    if not fired and cranking is None:
        why = "; ".join(f"{s.mode} phase: {len(s.blocks)} steady blocks, {s.transient_blocks} transient" for s in segs)
        raise NothingIdentifiable(
            f"{path}: nothing identifiable: no cranking phase and no steady fired phase with at least one block of "
            f">= {MIN_BLOCK_CYCLES} cycles ({why or 'no complete cycle'}; chain: {chain.stats.cycles} cycles, "
            f"{chain.stats.discarded_cycles} in phases too short)"
            + (f"; {'; '.join(quality['findings'])}" if quality["findings"] else ""))
    seg_info = [{"mode": s.mode, "blocks": len(s.blocks), "transient_blocks": s.transient_blocks,
                 "cycles": int(sum(b.cycles_used for b in s.blocks)),
                 "speed_rpm": s.op.speed_rpm, "pressure_cycles": len(s.pressure)}
                | ({"operating_point_inferred": s.inferred.to_json()} if s.inferred is not None else {})
                for s in segs]
    problems = problems + operating_point_findings(segs, cfg)
    return AnalysisResult(path=str(path), engine=cfg.engine.name, segments=seg_info, compression_ratio=cr,
                          cranking=cranking, fired=fired, wheel=wheel, problems=problems,
                          wall_time_s=time.perf_counter() - t0)


def _avg_pressure(cycles: list[PressureCycle], cylinder: int):
    from .identify.pressure import PressureTrace

    cs = [c for c in cycles if c.cylinder == cylinder]
    if not cs:
        return None
    n = min(len(c.pressure_pa) for c in cs)
    p = np.mean(np.vstack([np.asarray(c.pressure_pa)[:n] for c in cs]), axis=0)
    a = cs[0].angle_start_deg + cs[0].step_deg * np.arange(n)
    return PressureTrace(np.mod(a, 720.0), p)


def _pressure_fits(cfg: EngineConfig, seg: Segment, segs: list[Segment]) -> dict:
    """Per cylinder: the pressure fit of the segment's averaged trace. An unpegged trace (a raw
    piezo channel, as ``monitor import-daq`` writes by default) is recognised from its own
    compression stroke and pegged polytropically first (``pegging_plan``: why from the trace
    and not from an import flag, and the intake pressure when the recording gives none)."""
    from .identify.pressure import calibrate_motored, fit_pressure, pegging_plan

    out = {}
    motored = [s for s in segs if s.mode in ("motored",) and s.pressure]
    for k in range(1, cfg.engine.cylinders + 1):
        tr = _avg_pressure(seg.pressure, k)
        if tr is None:
            continue
        shift = 0.0
        cal = None
        if motored:
            mt = _avg_pressure(motored[0].pressure, k)
            if mt is not None:
                cal = calibrate_motored(cfg, mt, inputs_from_op(motored[0].op))
                shift = cal.tdc_shift_deg
        inputs, offset_start, peg = pegging_plan(cfg, tr, inputs_from_op(seg.op), tdc_shift_deg=shift,
                                                 intake_known=seg.op.intake_pressure_pa is not None)
        pf = fit_pressure(cfg, tr, inputs, tdc_shift_deg=shift, offset_start=offset_start)
        out[str(k)] = pf.to_json() | {"pegging": peg} | ({"motored_offset_pa": cal.offset_pa} if cal else {})
    return out
