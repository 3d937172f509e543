"""Synthetic bench sessions for the node tests, the soak test and ``benchmarks/bench_node.py``
(helpers), and checks of the helper itself.

A session is a sequence of phases (cranking at ~250 rpm with the compression ratio as the
truth, fired at a speed with per-cylinder Wiebe m, duration and CF_alpha_w as the truth),
each a periodic model crank speed (``EngineModel`` / ``CrankingModel`` of the engine with the
*true* compression ratio) turned into edges by the edge synthesiser (80 MHz timer, timing
jitter, counters and timer continuing across phases), written to an MCAP recording with
``/engine/config`` (declared engine), one ``/bench/operating_point`` per phase, the edges,
and ``/truth/phase`` (read by tests only).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from monitor.bench.edges import PeriodicSpeed, synthesize_edges
from monitor.engine.config import EngineConfig
from monitor.engine.cylinder import CycleInputs
from monitor.signal.types import EdgeBatch, OperatingPoint

#: per-cylinder truth as factors of the correlation values (m, duration) and CF itself
TRUTH_FACTORS = ((1.00, 1.00, 1.00), (1.08, 0.97, 1.10), (0.93, 1.03, 0.90), (1.04, 1.01, 1.05))


@dataclass
class Phase:
    mode: str  # "fired" | "cranking" | "motored"
    cycles: int
    speed_rpm: float
    truth: list[tuple[float, float, float]] | None = None  # fired: (m, duration, cf) per cylinder
    op: OperatingPoint | None = None
    omega_true: np.ndarray | None = None
    edges: int = 0
    t_start_s: float = 0.0
    t_end_s: float = 0.0


@dataclass
class Session:
    cfg: EngineConfig                 # declared engine (in /engine/config)
    compression_ratio_true: float
    phases: list[Phase]
    events: list = field(default_factory=list)  # OperatingPoint / EdgeBatch in file order
    path: object = None
    next_start: dict = field(default_factory=dict)

    @property
    def batches(self) -> list[EdgeBatch]:
        return [e for e in self.events if isinstance(e, EdgeBatch)]

    @property
    def duration_s(self) -> float:
        return self.phases[-1].t_end_s


def fired_truth(cfg: EngineConfig, speed_rpm: float = 3000.0, ignition_deg_btdc: float = 35.0,
                factors=TRUTH_FACTORS) -> list[tuple[float, float, float]]:
    """Per-cylinder truth around the correlation start values (inside the fit's bounds)."""
    from monitor.identify.pressure import fired_start_values

    m0, d0 = fired_start_values(cfg, CycleInputs(speed_rpm=speed_rpm, ignition_deg_btdc=ignition_deg_btdc))
    n = cfg.engine.cylinders
    f = list(factors) * (n // len(factors) + 1)
    return [(m0 * a, d0 * b, c) for a, b, c in f[:n]]


def make_session(cfg: EngineConfig, phases: list[Phase], *, compression_ratio_true: float | None = None,
                 jitter_s: float = 20e-9, seed: int | np.random.Generator = 0, batch_size: int = 64,
                 tick_start: int = 0, counter_start: int = 0, omega_cache: dict | None = None,
                 angle_start_deg: float = 0.0, t_start_s: float = 0.0, wheel=None) -> Session:
    """Build the events of a session (no file): operating point + edges per phase.

    ``tick_start``/``counter_start``/``angle_start_deg``/``t_start_s`` continue an earlier
    session (:func:`continuation` gives them), so a long run can be made chunk by chunk.
    ``wheel``: :class:`~monitor.bench.edges.WheelErrors` of the crank wheel (default none).
    """
    from monitor.identify.cranking import CrankingModel
    from monitor.model import EngineModel

    cr = float(compression_ratio_true if compression_ratio_true is not None else cfg.engine.compression_ratio)
    cfg_true = cfg.replace(engine={"compression_ratio": cr})
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    events: list = []
    angle = float(angle_start_deg)
    t_s = float(t_start_s)
    tick = int(tick_start)
    counter = int(counter_start)
    last_ns = -1
    bits = int(cfg.sensor.timer_bits)
    f = float(cfg.sensor.timer_hz)
    for ph in phases:
        key = (ph.mode, ph.speed_rpm, tuple(ph.truth or ()), cr)
        om = None if omega_cache is None else omega_cache.get(key)
        if om is None:
            if ph.mode == "fired":
                if ph.truth is None:
                    ph.truth = fired_truth(cfg_true, ph.speed_rpm)
                om = EngineModel(cfg_true, CycleInputs(speed_rpm=ph.speed_rpm, ignition_deg_btdc=35.0)).omega(ph.truth)
            else:
                om = CrankingModel(cfg_true, CycleInputs(speed_rpm=ph.speed_rpm, fired=False)).omega(
                    [cr] * cfg.engine.cylinders)
            if omega_cache is not None:
                omega_cache[key] = om
        ph.omega_true = np.asarray(om)
        ph.op = OperatingPoint(mode=ph.mode, speed_rpm=float(ph.speed_rpm), ignition_deg_btdc=35.0, lambda_=1.0,
                               intake_pressure_pa=1.0e5, intake_temperature_k=305.0,
                               log_time_ns=max(int(round(t_s * 1e9)), last_ns + 1))
        events.append(ph.op)
        motion = PeriodicSpeed(ph.omega_true, start_crank_angle_deg=angle)
        syn = synthesize_edges(cfg, motion, n_cycles=ph.cycles, jitter_s=jitter_s, tick_start=tick,
                               counter_start=counter, batch_size=batch_size, seed=rng, wheel=wheel)
        off_ns = int(round(t_s * 1e9))
        last_ns = ph.op.log_time_ns
        for b in syn.batches:
            last_ns = max(b.log_time_ns + off_ns, last_ns + 1)
            events.append(EdgeBatch(counter=b.counter, ticks=b.ticks, cam=b.cam, log_time_ns=last_ns))
        ph.edges = int(syn.truth.time_s.size)
        ph.t_start_s = t_s
        dur = float(motion.time_at(np.array([angle + 720.0 * ph.cycles]))[0])
        t_s += dur
        ph.t_end_s = t_s
        angle += 720.0 * ph.cycles
        tick = int((tick + math.floor(dur * f)) % (1 << bits))
        counter = int((counter + ph.edges) % 65536)
    sess = Session(cfg=cfg, compression_ratio_true=cr, phases=phases, events=events)
    sess.next_start = {"tick_start": tick, "counter_start": counter, "angle_start_deg": angle, "t_start_s": t_s}
    return sess


def continuation(session: Session) -> dict:
    """Keyword arguments of :func:`make_session` that continue ``session`` seamlessly."""
    return dict(session.next_start)


def write_session(path, session: Session) -> Session:
    """Write the session as a ``crank-monitor/1`` recording (with ``/truth/phase`` messages)."""
    from replay.writer import RecordingWriter

    with RecordingWriter(path) as w:
        w.write_engine_config(session.cfg)
        for ev in session.events:
            if isinstance(ev, OperatingPoint):
                w.write_operating_point(ev)
                ph = next(p for p in session.phases if p.op is ev)
                truth = {"mode": ph.mode, "speed_rpm": ph.speed_rpm, "compression_ratio": session.compression_ratio_true}
                if ph.truth is not None:
                    truth["cylinders"] = [{"cylinder": k + 1, "form_factor": m, "duration_deg": d, "cf_heat": c}
                                          for k, (m, d, c) in enumerate(ph.truth)]
                w.write_truth("phase", truth, ev.log_time_ns)
            else:
                w.write_edges(ev)
    session.path = path
    return session


# ---------------------------------------------------------------------------- helper checks

def test_session_phases_are_continuous_and_read_back(engine, tmp_path):
    """The helper's edges continue across phases (counter, timer, bench time) and the file
    reads back with the same operating points and truth; no node involved."""
    from replay.reader import read_recording

    # constant-speed phases: no model runs needed for this check
    om1 = np.full(720, 250 * math.pi / 30)
    om2 = np.full(720, 3000 * math.pi / 30)
    cache = {("cranking", 250.0, (), 9.2): om1, ("fired", 3000.0, ((1.0, 60.0, 1.0),) * 4, 9.2): om2}
    s = make_session(engine, [Phase("cranking", 3, 250.0), Phase("fired", 5, 3000.0, truth=[(1.0, 60.0, 1.0)] * 4)],
                     omega_cache=cache, jitter_s=0.0)
    b = s.batches
    counters = np.concatenate([(x.counter + np.arange(len(x))) % 65536 for x in b])
    assert np.all(np.diff(counters) % 65536 == 1)
    ticks = np.concatenate([x.ticks for x in b])
    dt = np.diff(ticks) / engine.sensor.timer_hz
    tooth_250 = 6 / (250 * 6)  # s per 6 deg tooth at 250 rpm
    tooth_3000 = 6 / (3000 * 6)
    assert np.all(dt > 0.9 * tooth_3000) and np.all(dt < 3.1 * tooth_250)
    lt = [x.log_time_ns for x in b]
    assert lt == sorted(lt)
    assert abs(s.phases[0].t_end_s - 3 * 720 / (250 * 6)) < 1e-9
    p = write_session(tmp_path / "s.mcap", s).path
    rec = read_recording(p)
    assert [o.mode for o in rec.operating_points] == ["cranking", "fired"]
    assert [t.data["mode"] for t in rec.truth] == ["cranking", "fired"]
    assert rec.edge_count == ticks.size and not rec.errors
