"""Virtual bench dynamics against independent references.

* steady fired phase vs ``simulate_engine`` (periodic omega, balancing load), from the start
  and after a cranking -> fired transition has settled;
* edge times vs ``monitor.dynamics.crank.tooth_times_s`` of the periodic solution;
* the rigid energy integrator and the edge synthesis vs scipy ``solve_ivp`` of the
  time-form equation of motion on the same torque (friction off);
* the flexible drive line: stiff limit -> rigid, resonance amplitude vs the linear
  two-mass frequency response;
* determinism.
"""
import functools
import math

import numpy as np
import pytest

from monitor.bench.runner import VirtualBench
from monitor.bench.session import Phase, SessionSpec
from monitor.signal.types import EdgeBatch

RPM = math.pi / 30.0


@functools.lru_cache(maxsize=None)
def _cfg():
    from monitor.engine.config import load_engine

    return load_engine()


class Run:
    def __init__(self, phases, effects=(), seed=0, **spec_kw):
        self.bench = VirtualBench(_cfg(), SessionSpec(tuple(phases), **spec_kw), dict(effects), seed)
        self.events = list(self.bench.events())
        self.batches = [e for e in self.events if isinstance(e, EdgeBatch)]
        self.truth = {}
        for e in self.events:
            sub = getattr(e, "subtopic", None)
            if sub is not None:
                self.truth.setdefault(sub, []).append(e.data)

    def ticks(self):
        return np.concatenate([b.ticks for b in self.batches])

    def counters(self):
        return np.concatenate([(b.counter + np.arange(len(b))) % 65536 for b in self.batches])

    def unwrapped(self):
        t = self.ticks()
        bits = _cfg().sensor.timer_bits
        return t[0] + np.concatenate([[0], np.cumsum(np.mod(np.diff(t), 1 << bits))])

    def omega(self, cycle):
        return np.array(self.truth["omega"][cycle]["omega_rad_s"])


@functools.lru_cache(maxsize=None)
def run(phases, effects=(), seed=0, **spec_kw):
    return Run(phases, effects, seed, **spec_kw)


FIRED = Phase("fired", 3000.0, 6, ignition_deg_btdc=25.0)


def nominal_edges(first_nominal_deg, n):
    """Nominal crank angles and tooth numbers of n successive edges from ``first_nominal_deg``."""
    from monitor.signal.sync import WheelLayout

    lay = WheelLayout.from_config(_cfg())
    revs = np.arange(math.floor(first_nominal_deg / 360.0) - 1, math.floor(first_nominal_deg / 360.0)
                     + n // lay.n_teeth + 3)
    ang = (lay.tooth0_crank_angle_deg[0] + 360.0 * revs[:, None] + lay.tooth_angle_deg[None, :]).ravel()
    tooth = np.tile(np.arange(lay.n_teeth), revs.size)
    i = int(np.argmin(np.abs(ang - first_nominal_deg)))
    assert abs(ang[i] - first_nominal_deg) < 1e-9 and ang.size >= i + n
    return ang[i:i + n], tooth[i:i + n]


@functools.lru_cache(maxsize=None)
def reference_3000():
    from monitor.engine.cylinder import CycleInputs
    from monitor.simulation import simulate_engine

    return simulate_engine(_cfg(), CycleInputs(speed_rpm=3000.0, ignition_deg_btdc=25.0), tol=1e-12, max_iter=200)


def test_steady_phase_reproduces_simulate_engine():
    """No effects, steady from the start: every cycle equals ``simulate_crank`` of the bench's own
    cylinder traces to 1e-12 relative, and ``simulate_engine`` as well (both run the engine model's
    periodic cycles from the same cold start, so their cylinder traces are the same; before
    simulate_engine warm-started from its previous run and agreed only to the 1e-8 periodic
    tolerance)."""
    from monitor.dynamics.crank import simulate_crank

    r = run((FIRED,))
    sim = reference_3000()
    cyl = r.bench.cyl
    sp = r.bench.schedule.cycles[0]
    traces = np.vstack([cyl.run_periodic(cyl.base_inputs(k, sp)).pressure_pa for k in (1, 2, 3, 4)])
    own = simulate_crank(_cfg(), traces, 3000.0, tol=1e-12, max_iter=200)
    for c in range(6):
        assert np.max(np.abs(r.omega(c) - own.omega_rad_s)) / own.omega_rad_s.mean() < 1e-12
        assert np.max(np.abs(r.omega(c) - sim.crank.omega_rad_s)) / sim.crank.omega_rad_s.mean() < 1e-12
        cyc = r.truth["cycle"][c]
        assert cyc["load_torque_nm"] == pytest.approx(own.load_torque_nm, rel=1e-10)
        assert cyc["load_torque_nm"] == pytest.approx(sim.crank.load_torque_nm, rel=1e-10)
        assert cyc["mean_speed_rpm"] == pytest.approx(3000.0, rel=1e-12)
    ph = r.truth["phase"][0]
    assert ph["balancing_load_torque_nm"] == pytest.approx(own.load_torque_nm, rel=1e-12)
    for k, c in enumerate(ph["cylinders"]):
        assert c["form_factor"] == sim.cylinders[k].form_factor
        assert c["duration_deg"] == sim.cylinders[k].duration_deg
        assert c["compression_ratio"] == _cfg().engine.compression_ratio


def test_edge_times_match_tooth_times_of_the_periodic_solution():
    """Edges (no effects) = floor(80 MHz * t) of dynamics.tooth_times_s (1/omega linear between 1 deg nodes):
    within one tick (the two inter-node interpolations differ by < 1 ns at 3000 rpm)."""
    from monitor.dynamics.crank import tooth_times_s, wheel_edge_angles_deg

    r = run((FIRED,))
    ang = wheel_edge_angles_deg(_cfg())
    t_ref = tooth_times_s(reference_3000().crank, ang, n_cycles=7)
    t_ref = t_ref[1:] if ang[0] == 0.0 else t_ref  # the session's edges start after crank angle 0
    ticks = r.unwrapped()
    assert ticks.size == 6 * ang.size
    expect = np.floor(t_ref[:ticks.size] * _cfg().sensor.timer_hz).astype(np.int64)
    assert np.max(np.abs(ticks - expect)) <= 1
    assert np.all(np.diff(r.counters()) % 65536 == 1)


def test_transition_settles_onto_the_periodic_solution():
    """Cranking 250 rpm -> 4-cycle ramp -> fired 3000 rpm: 30 cycles after the ramp the speed trace is
    within 1e-6 relative of the periodic solution (dyno PI; measured 1e-7 .. 2e-8), the load within
    1e-3 N m."""
    r = run((Phase("cranking", 250.0, 2), Phase("fired", 3000.0, 32, ignition_deg_btdc=25.0, ramp_cycles=4)))
    sim = reference_3000()
    ref = sim.crank.omega_rad_s
    cyc = r.truth["cycle"]
    assert [c["mode"] for c in cyc[:3]] == ["cranking", "cranking", "fired"]
    assert cyc[0]["mean_speed_rpm"] == pytest.approx(250.0, rel=1e-9)
    assert cyc[0]["load_torque_nm"] < 0  # the starter drives
    first = 2 + 4 + 30
    for c in range(first, len(cyc)):
        assert np.max(np.abs(r.omega(c) - ref)) / ref.mean() < 1e-6
        assert cyc[c]["load_torque_nm"] == pytest.approx(sim.crank.load_torque_nm, abs=1e-3)
    # it really was a transient: early fired cycles were far from it
    assert np.max(np.abs(r.omega(6) - ref)) / ref.mean() > 1e-3


def test_rigid_integrator_and_edges_vs_solve_ivp():
    """Friction off, motored 1500 rpm, two cycles: the bench's edges vs a DOP853 solution of
    J(phi) phi'' + 1/2 J'(phi) phi'^2 = T_G(phi) - T_L (torque linear between the 1 deg nodes,
    the bench's applied load), integrated in the angle domain: within one timer tick."""
    from scipy.integrate import solve_ivp

    from monitor.dynamics.inertia import total_inertia
    from monitor.dynamics.torque import gas_torque
    from monitor.engine.cylinder import CycleInputs
    from monitor.simulation import simulate_cylinders

    cfg = _cfg()
    r = run((Phase("motored", 1500.0, 2),), (("friction", 0.0),))
    cyc = r.truth["cycle"]
    t_l = cyc[0]["load_torque_nm"]
    assert cyc[1]["load_torque_nm"] == pytest.approx(t_l, abs=1e-9)
    _, res = simulate_cylinders(cfg, CycleInputs(speed_rpm=1500.0, fired=False))
    tg = gas_torque(cfg, np.vstack([c.pressure_pa for c in res]))
    nodes = np.radians(np.arange(721.0))
    tg = np.append(tg, tg[0])

    def rhs(phi, y):
        j, dj = total_inertia(cfg, np.array([phi % (4 * math.pi)]))
        tq = np.interp(phi % (4 * math.pi), nodes, tg) - t_l
        w = y[1]
        return [1.0 / w, (tq - 0.5 * dj[0] * w * w) / (j[0] * w)]

    w0 = r.omega(0)[0]
    n_edges = sum(c["edges"] for c in cyc)
    first = cyc[0]["first_edge_nominal_crank_angle_deg"]
    from monitor.dynamics.crank import wheel_edge_angles_deg

    ang = wheel_edge_angles_deg(cfg)
    edges = np.concatenate([ang, ang + 720.0, [1440.0]])
    edges = edges[edges >= first][:n_edges]
    sol = solve_ivp(rhs, (0.0, math.radians(edges[-1])), [0.0, w0], method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=np.radians(edges), max_step=math.radians(1.0))
    assert sol.success
    t_ref = sol.y[0]
    expect = np.floor(t_ref * cfg.sensor.timer_hz).astype(np.int64)
    assert np.max(np.abs(r.unwrapped() - expect)) <= 1
    # and the speed at the nodes: the trapezoid energy integral is exact for this torque model
    sol2 = solve_ivp(rhs, (0.0, 4 * math.pi), [0.0, w0], method="DOP853", rtol=1e-12, atol=1e-14,
                     t_eval=nodes[:720], max_step=math.radians(1.0))
    assert np.max(np.abs(sol2.y[1] - r.omega(0))) / w0 < 1e-9


def test_stiff_crankshaft_tends_to_the_rigid_solution():
    """The flexible RK4 integrator with a very stiff crankshaft converges to the rigid energy integrator:
    the sensor-speed difference is < 1e-6 relative at 1e8 N m/rad and shrinks ~1/k."""
    rigid = run((FIRED,))
    d = {}
    for k in (1e7, 1e8):
        flex = run((FIRED,), (("crank_stiffness", k),))
        d[k] = max(np.max(np.abs(flex.omega(c) - rigid.omega(c))) for c in range(3, 6)) / rigid.omega(0).mean()
    assert d[1e8] < 1e-6
    assert 3.0 < d[1e7] / d[1e8] < 30.0


def sinusoid_amplitude(r, b, f_hz, cycles):
    """Amplitude at f_hz of the sensor-speed difference r - b over ``cycles`` (least squares with
    offset and drift; times from the truth cycle start and 1/omega)."""
    ts, dw = [], []
    for c in cycles:
        w_b, w_r = b.omega(c), r.omega(c)
        t0 = r.truth["cycle"][c]["t_start_s"]
        ts.append(t0 + np.concatenate([[0.0], np.cumsum(math.radians(1.0) / w_r[:-1])]))
        dw.append(w_r - w_b)
    t, dw = np.concatenate(ts), np.concatenate(dw)
    w = 2 * math.pi * f_hz
    a = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), t - t.mean()])
    coef, *_ = np.linalg.lstsq(a, dw, rcond=None)
    return math.hypot(coef[0], coef[1])


def _ripple_response(k, f_hz, amp):
    """Sensor-speed response (rad/s) to a dyno ripple, cycles 18..29 of a 30-cycle run, friction off."""
    ph = Phase("fired", 3000.0, 30, ignition_deg_btdc=25.0)
    base = run((ph,), (("friction", 0.0), ("shaft_stiffness", k)))
    rip = run((ph,), (("friction", 0.0), ("shaft_stiffness", k), ("load_ripple_nm", amp), ("load_ripple_hz", f_hz)))
    return sinusoid_amplitude(rip, base, f_hz, range(18, 30))


@pytest.mark.parametrize("f_rel, tol", [(1.0, 0.08), (0.8, 0.03)])
def test_flexible_shaft_resonance(f_rel, tol):
    """Connecting-shaft flexibility adds a resonance: the sensor-speed response to a dyno torque ripple
    follows the linear two-mass model |Theta_1 omega| = A |Z| / (omega |J1 J2 omega^2 - Z (J1+J2)|),
    Z = k + i omega c, J1 with the mean J_E. Measured: 0.6 % off at 0.8 f_n; 4.4 % low at f_n, hence 8 % there
    (with Q = 25 the peak is sensitive to what the formula leaves out: J_E(phi) varies +-6 % about its
    mean, and the per-cycle speed controller; not separated further). At f_n the response is >= 10x the rigid one A / (omega J). Friction is off: its speed
    dependence adds damping the formula does not have."""
    from monitor.bench.effects import Effects
    from monitor.bench.torsion import DriveLine

    k, amp = 4300.0, 2.0
    dl = DriveLine.from_effects(_cfg(), Effects.from_any({"shaft_stiffness": k}))
    f = f_rel * float(dl.natural_frequencies_hz()[0])
    measured = _ripple_response(k, f, amp)
    w = 2 * math.pi * f
    j = dl.mass_matrix().diagonal()
    z = k + 1j * w * dl.damping_nms_rad[0]
    predicted = amp * abs(z) / (w * abs(j[0] * j[1] * w * w - z * (j[0] + j[1])))
    assert measured == pytest.approx(predicted, rel=tol)
    if f_rel == 1.0:
        assert measured > 10.0 * amp / (w * j.sum())


def test_same_seed_same_ticks_other_seed_other_ticks():
    eff = (("jitter_ns", 30.0), ("lost_edges", 0.02), ("tooth_error_deg", 0.03), ("cov_form_factor", 0.05),
           ("misfire_probability", 0.1))
    ph = (Phase("fired", 3000.0, 3, ignition_deg_btdc=25.0),)
    a = Run(ph, eff, seed=7)
    b = Run(ph, eff, seed=7)
    c = Run(ph, eff, seed=8)
    assert a.ticks().tobytes() == b.ticks().tobytes()
    assert a.counters().tobytes() == b.counters().tobytes()
    assert [x.log_time_ns for x in a.batches] == [x.log_time_ns for x in b.batches]
    assert a.ticks().size != c.ticks().size or not np.array_equal(a.ticks(), c.ticks())


def test_crank_that_cannot_be_driven_is_a_clear_error():
    from monitor.bench.runner import BenchError

    with pytest.raises(ValueError):
        VirtualBench(_cfg(), SessionSpec((FIRED,)), {"misfire_cylinder": 9, "misfire_every": 2}, 0)
    with pytest.raises(BenchError, match="seed"):
        VirtualBench(_cfg(), SessionSpec((FIRED,)), {}, -1)
