"""The virtual bench: a session of the cycle model + transient crank dynamics, as bench events.

:func:`run_session` yields, in bench-time order, exactly what a recording holds:
the :class:`~monitor.engine.config.EngineConfig`, one
:class:`~monitor.signal.types.OperatingPoint` per phase, :class:`~monitor.signal.types.EdgeBatch`
es of crank edges (raw timer ticks, 16-bit counter, cam level), optional
:class:`~monitor.signal.types.PressureCycle` s, and :class:`~monitor.acquisition.events.TruthMessage` s
(``/truth/...``: what the generator knew). :mod:`monitor.bench.output` writes them to MCAP
or publishes the edges on a CAN bus.

Crank motion, continuous over the whole session (engine cycle n spans crank angles
720 n .. 720 (n+1), 0 = cylinder-1 firing TDC of cycle 0; the session starts there):

* gas torque T_G from per-cylinder, per-cycle pressures (:mod:`.cylinders`), friction T_F
  from :func:`monitor.dynamics.friction.friction_torques` (the detailed model, scaled per
  group by the friction effects), load T_L from the dynamometer, all at 1 deg nodes;
* rigid drive line (default): the exact energy form of the equation of motion
  (PHYSICS_REFERENCES.md section 10), d/dphi (1/2 J(phi) omega^2) = T_G - T_F - T_L with
  J(phi) the whole train (:func:`monitor.dynamics.inertia.total_inertia`), integrated by the
  trapezoid rule from node to node (exact for torques linear between nodes) and carried
  from cycle to cycle. This is the discretisation of :func:`monitor.dynamics.crank.simulate_crank`,
  so a steady phase converges to its periodic solution. Friction and a time-dependent
  load ripple depend on the solution: each cycle is iterated (friction and ripple from the
  previous pass) until omega changes by less than 1e-13 relative;
* flexible drive line (torsion effects): :mod:`.torsion`, engine-angle RK4 of the
  multi-mass chain; the sensor sits on the flywheel;
* node times by the end-corrected trapezoid rule of 1/omega (:mod:`.motion`), edges by
  :func:`monitor.bench.edges.synthesize_edges` from the true sensor motion.

Dynamometer / starter: the load torque is constant within a cycle (a bench controller
updating once per engine cycle):

    T_L,n = T_bal,n - 1/2 J(0) (b_n+1^2 - b_n^2) / (4 pi) + Kp e_n-1 + Ki sum_j<n e_j,

T_bal,n the balancing torque of the periodic solution of the cycle's deterministic
(effects included, no cycle-to-cycle variation) cylinder traces at its set speed
(``simulate_crank``); b_n the target speed at the start of cycle n (the mean of the set
speeds of cycles n-1 and n, times omega(0)/mean of that periodic solution), so the second
term is the energy of the set-point ramp; e the measured cycle-mean speed minus the mean
speed planned for the cycle (it runs from b_n to b_n+1: (s_n-1 + 2 s_n + s_n+1)/4 of the set
speeds s, = s_n in a steady phase); Kp = 0.4 J_mean / t_cycle, Ki = 0.1 J_mean / t_cycle
(closed-loop poles |z| ~ 0.77 per cycle for the plain inertia). So a steady phase without random effects sits exactly on
its periodic solution and balancing torque, and the deviations that random effects cause
(variation, misfire, ripple) are corrected by the PI with a few cycles' lag, like an
eddy-current dyno's speed controller. In cranking the same controller stands for the
starter (acting on the flywheel; negative load). The load ripple is added on top.
``load_torque_nm`` of a phase's operating point is that phase's balancing torque (what
the dyno settles to without random effects); the torque actually applied per cycle is in
``/truth/cycle``.

Initial state: the periodic solution of the first set point at its first node (rigid), all
masses at that speed with the static twists of the balancing torque (flexible).

Truth topics: ``session`` (seed, effects, phases, drive line, timer start), ``wheel``
(tooth errors, run-out), ``phase`` (per phase: per-cylinder form_factor, duration_deg,
soc_deg_atdc, cf_heat, compression_ratio, balancing torque, periodic omega), ``cycle``
(per cycle: times, mean speed, applied load, mean gas/friction torque, IMEP/FMEP from the
gas/friction torque over the engine cycle, the combustion parameters, misfire flag and
IMEP of each cylinder's cycle n (firing TDC in engine cycle n), edge counts, counter and
nominal angle of the first edge), ``omega`` (per cycle: true sensor omega at the sensor
angles 720 n + 0..719 deg; with a flexible drive line also the engine-mass omega).

Random effects draw from generators seeded with (seed, stream, ...) per purpose (wheel,
edges, combustion per cylinder cycle, misfire per cylinder cycle, per-cylinder spread),
so switching one effect on does not change the realisation of another, and the same seed
gives byte-identical ticks (the cycle traces are cold-started, see :mod:`.cylinders`).
Jitter and lost edges share the edge generator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import MonitorError
from ..dynamics.crank import simulate_crank
from ..dynamics.friction import FrictionParams, friction_torques
from ..dynamics.inertia import InertiaParams, total_inertia
from ..dynamics.torque import DEFAULT_CRANKCASE_PRESSURE_PA, gas_torque_per_cylinder
from ..engine.config import EngineConfig
from ..engine.cylinder import ModelOptions
from ..signal.sync import WheelLayout
from ..signal.types import OperatingPoint, PressureCycle
from .cylinders import CylinderCycles, crank_angle_ok
from .edges import WheelErrors, synthesize_edges
from .effects import FRICTION_GROUPS, Effects
from .motion import DEG, HermiteMotion, node_times
from .session import Schedule, SessionSpec, SetPoint, build_schedule
from .torsion import DriveLine, engine_inertia_table, torsion_cycle

RPM = math.pi / 30.0
STREAM_WHEEL = 21
STREAM_EDGES = 22
KP_REL = 0.4
KI_REL = 0.1
PRESSURE_WINDOW_START_DEG = -360.0


class BenchError(MonitorError):
    """The bench cannot run this session (what and why in the message)."""


class _FastFriction:
    """``friction_torques`` on the fixed 1 deg node grid with the omega-independent node geometry
    computed once (it is about 2/3 of a call). Built from the friction module's kernel API and used
    only if it reproduces ``friction_torques`` exactly on a sample; otherwise the bench falls back
    to ``friction_torques`` (the kernel API is internal to monitor.dynamics and may change)."""

    def __init__(self, fr, fpar, vec, geometry):
        self._fr, self._fpar, self._vec, self._geom = fr, fpar, vec, geometry

    @classmethod
    def try_build(cls, cfg, fpar, scales, phi_rad, p_sample, om_sample):
        from ..dynamics import friction as fr

        try:
            geom = fr.node_geometry(cfg, fpar, phi_rad)
            geom = tuple(geom) if isinstance(geom, tuple) else (geom,)
            fast = cls(fr, fpar, fpar.with_scales(scales), geom)
            got = fast(p_sample, om_sample)
            ref = friction_torques(cfg, phi_rad, om_sample, p_sample, friction_scales=scales, params=fpar)["total"]
            if got.shape == ref.shape and np.array_equal(got, ref):
                return fast
        except Exception:  # noqa: BLE001 - any mismatch of the internal API: use the public function
            pass
        return None

    def __call__(self, pressures: np.ndarray, omega: np.ndarray) -> np.ndarray:
        fr, fp = self._fr, self._fpar
        out = np.empty((omega.size, fr.N_GROUPS))
        fr.friction_trace_kernel(*self._geom, np.ascontiguousarray(pressures.T), np.ascontiguousarray(omega),
                                 self._vec, fp.rings, fp.main.table, fp.bigend.table, fr.OCVIRK_TABLE, out)
        return out.sum(axis=1)


def _truth(topic: str, data, t_ns: int):
    from ..acquisition.events import TruthMessage

    return TruthMessage("/truth/" + topic, data, int(t_ns))


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


@dataclass
class CycleState:
    """Continuity state between engine cycles."""

    energy_j: float  # rigid: 1/2 J omega^2 at the cycle start
    time_s: float
    omega_nodes: np.ndarray  # last cycle's engine omega at the 721 nodes (guess for the next)
    y: np.ndarray | None = None  # flexible: [t, w0, q1, w1, ...]


class VirtualBench:
    """One bench session. Iterate :meth:`events` once."""

    def __init__(self, cfg: EngineConfig, session: SessionSpec, effects=None, seed: int = 0, *,
                 options: ModelOptions | None = None):
        if not isinstance(cfg, EngineConfig):
            raise BenchError(f"expected an EngineConfig, got {type(cfg).__name__}")
        if not isinstance(session, SessionSpec):
            raise BenchError(f"expected a SessionSpec, got {type(session).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise BenchError(f"seed must be an integer >= 0, got {seed!r}")
        crank_angle_ok(cfg)
        self.cfg = cfg
        self.session = session
        self.effects = Effects.from_any(effects)
        self.effects.check_engine(cfg.engine.cylinders)
        self.seed = int(seed)
        self.schedule: Schedule = build_schedule(session)
        self.layout = WheelLayout.from_config(cfg)
        self.cyl = CylinderCycles(cfg, self.schedule, self.effects, self.seed, options)
        self.drive = DriveLine.from_effects(cfg, self.effects)
        e = self.effects
        # friction scales (they replace the engine file's scales, so multiply them in)
        fcfg = cfg.friction
        self.friction_scales = {g: float(getattr(fcfg, f"{g}_scale")) * e.friction_factor(g) for g in FRICTION_GROUPS}
        self.friction_model = session.friction_model
        self.fparams = FrictionParams.from_config(cfg, None, DEFAULT_CRANKCASE_PRESSURE_PA)
        # grids
        self.phi_rad = (np.arange(721) % 720) * (4.0 * math.pi / 720.0)
        self.j_total, self.dj_total = total_inertia(cfg, self.phi_rad)
        ip = InertiaParams.from_config(cfg)
        self.j_mean = float(ip.mean_engine_inertia_kgm2() + ip.driveline_kgm2)
        unit = np.full((cfg.engine.cylinders, 720), DEFAULT_CRANKCASE_PRESSURE_PA + 1.0)
        sf = gas_torque_per_cylinder(cfg, unit, DEFAULT_CRANKCASE_PRESSURE_PA)
        self.torque_factor = np.concatenate([sf, sf[:, :1]], axis=1)  # A_p s'(phi - phi_i), 721 nodes
        # wheel and acquisition
        rw = np.random.default_rng([self.seed, STREAM_WHEEL])
        sd = float(e.get("tooth_error_deg", 0.0))
        tooth_err = None
        if sd > 0:
            z = rw.standard_normal(self.layout.n_teeth) * sd
            tooth_err = z - z.mean()
        self.wheel = WheelErrors(tooth_angle_error_deg=tooth_err, runout_rel=float(e.get("runout", 0.0)),
                                 runout_phase_deg=float(e.get("runout_phase_deg", 0.0)))
        self.wheel.tooth_error_deg(self.layout)  # validates (quarter pitch)
        bits = int(cfg.sensor.timer_bits)
        self.timer_hz = float(cfg.sensor.timer_hz)
        wrap = e.get("timer_wrap_s")
        self.tick_start = 0 if wrap is None else int((1 << bits) - round(wrap * self.timer_hz)) % (1 << bits)
        self.jitter_s = float(e.get("jitter_ns", 0.0)) * 1e-9
        self.lost = float(e.get("lost_edges", 0.0))
        self.batch_edges = session.batch_edges or self.layout.n_teeth
        self.rng_edges = np.random.default_rng([self.seed, STREAM_EDGES])
        amp = float(e.get("load_ripple_nm", 0.0))
        self.ripple = (amp, float(e.get("load_ripple_hz", 0.0)), float(e.get("load_ripple_order", 0.0)),
                       math.radians(float(e.get("load_ripple_phase_deg", 0.0))))
        self._balance_cache: dict[tuple, object] = {}
        self._fast_friction = None
        self._trapz_w = np.ones(721)
        self._trapz_w[[0, -1]] = 0.5
        self.cycles_done = 0

    # ------------------------------------------------------------------------------------
    @property
    def total_cycles(self) -> int:
        return len(self.schedule)

    def _sp_key(self, sp: SetPoint) -> tuple:
        return (sp.mode, sp.speed_rpm, sp.intake_pressure_pa, sp.intake_temperature_k, sp.ignition_deg_btdc,
                sp.lambda_, sp.form_factor, sp.duration_deg, sp.cf_heat, sp.phase)

    def balance(self, sp: SetPoint):
        """Periodic solution (``CrankResult``) of the set point's deterministic cylinder traces."""
        key = self._sp_key(sp)
        res = self._balance_cache.get(key)
        if res is None:
            traces = [self.cyl.run_periodic(self.cyl.base_inputs(k, sp)).pressure_pa
                      for k in range(1, self.cfg.engine.cylinders + 1)]
            fm = "detailed" if self.friction_model == "detailed" else "none"
            res = simulate_crank(self.cfg, np.vstack(traces), sp.speed_rpm, friction_model=fm,
                                 friction_scales=self.friction_scales if fm == "detailed" else None,
                                 mode=sp.mode, tol=1e-12, max_iter=400)
            if len(self._balance_cache) > 64:
                self._balance_cache.clear()
            self._balance_cache[key] = res
        return res

    def _boundary_speed(self, n: int) -> float:
        """Target engine speed at the start of cycle n (node 0): between the set speeds of cycles n-1 and n,
        scaled by omega(0)/mean of the periodic solution (so a steady phase targets its own periodic state)."""
        sp = self.schedule.at(n)
        bal = self.balance(sp)
        ratio = float(bal.omega_rad_s[0]) / (bal.mean_speed_rpm * RPM)
        return ratio * 0.5 * (self.schedule.at(n - 1).speed_rpm + sp.speed_rpm) * RPM

    def _friction(self, pressures: np.ndarray, omega: np.ndarray) -> np.ndarray:
        if self.friction_model == "none":
            return np.zeros(omega.size)
        if self._fast_friction is None:
            self._fast_friction = _FastFriction.try_build(self.cfg, self.fparams, self.friction_scales, self.phi_rad,
                                                          pressures, omega) or False
        if self._fast_friction:
            return self._fast_friction(pressures, omega)
        return friction_torques(self.cfg, self.phi_rad, omega, pressures, friction_scales=self.friction_scales,
                                params=self.fparams)["total"]

    def _ripple(self, t_s: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
        amp, hz, order, ph = self.ripple
        if amp == 0.0:
            return np.zeros(t_s.size)
        if hz > 0:
            return amp * np.sin(2.0 * math.pi * hz * t_s + ph)
        return amp * np.sin(order * angle_rad + ph)

    # ------------------------------------------------------------------------------------
    def _rigid_cycle(self, n: int, st: CycleState, tg: np.ndarray, p_nodes: np.ndarray, t_load: float):
        j, dj = self.j_total, self.dj_total
        h = DEG
        x_deg = 720.0 * n + np.arange(721, dtype=np.float64)
        angle = x_deg * DEG
        w = st.omega_nodes * math.sqrt(2.0 * st.energy_j / j[0]) / st.omega_nodes[0]
        t = st.time_s + np.concatenate([[0.0], np.cumsum(h / w[:-1])])
        tf = np.zeros(721)
        change = np.inf
        for it in range(200):
            tf = self._friction(p_nodes, w)
            tl = t_load + self._ripple(t, angle)
            tq = tg - tf - tl
            e = st.energy_j + np.concatenate([[0.0], np.cumsum(0.5 * h * (tq[1:] + tq[:-1]))])
            if np.any(e <= 0.0):
                k = int(np.argmax(e <= 0.0))
                raise BenchError(f"the crank would stop in cycle {n} at {x_deg[k]:.0f} deg: the load/drive torque "
                                 f"({t_load:.1f} N m) cannot be sustained")
            w_new = np.sqrt(2.0 * e / j)
            dwdphi = (tq - 0.5 * dj * w_new * w_new) / (j * w_new)
            g = DEG / w_new
            dg = -dwdphi / (w_new * w_new) * DEG * DEG
            t_new = node_times(st.time_s, x_deg, g, dg)
            change = float(np.max(np.abs(w_new - w)) / np.mean(w_new))
            dt = float(np.max(np.abs(t_new - t)))
            w, t = w_new, t_new
            if it >= 1 and change < 1e-13 and dt < 1e-12:
                break
        else:
            raise BenchError(f"cycle {n}: friction/speed iteration did not converge (last change {change:.2e})")
        motion = HermiteMotion(x_deg, t, g, dg)
        st_next = CycleState(energy_j=float(e[-1]), time_s=float(t[-1]), omega_nodes=w)
        return motion, st_next, {"omega_engine": w, "t_engine": t, "tf": tf, "tl": tl, "tq": tq}

    def _flex_cycle(self, n: int, st: CycleState, tg: np.ndarray, p_nodes: np.ndarray, t_load: float,
                    sp: SetPoint):
        d = self.drive
        n_sub = d.substeps_per_degree(sp.speed_rpm)
        je, dje = engine_inertia_table(self.cfg, n_sub)
        jconst = np.array(d.inertia_kgm2, dtype=np.float64)
        kk = np.array(d.stiffness_nm_rad, dtype=np.float64)
        cc = np.array(d.damping_nms_rad, dtype=np.float64)
        load_mass = d.flywheel_mass if sp.mode == "cranking" else d.n_masses - 1
        amp, hz, order, ph = self.ripple
        kind = 0 if amp == 0.0 else (1 if hz > 0 else 2)
        nn = 720 * n_sub + 1
        out_t, out_off, out_ws, out_as = np.empty(nn), np.empty(nn), np.empty(nn), np.empty(nn)
        out_w0 = np.empty(721)
        w = st.omega_nodes * st.y[1] / st.omega_nodes[0]
        y_end = st.y
        change = np.inf
        for it in range(100):
            tf = self._friction(p_nodes, w)
            y_end = torsion_cycle(st.y, n_sub, tg, tf, je, dje, jconst, kk, cc, load_mass, float(t_load), amp,
                                  2.0 * math.pi * hz, order, ph, kind, 720.0 * n * DEG, d.sensor_mass,
                                  out_t, out_off, out_ws, out_as, out_w0)
            if not np.all(np.isfinite(out_w0)) or np.any(out_w0 <= 0) or np.any(out_ws <= 0):
                raise BenchError(f"cycle {n}: the flexible drive line became unstable or stopped "
                                 f"(check stiffness/damping)")
            change = float(np.max(np.abs(out_w0 - w)) / np.mean(out_w0))
            w = out_w0.copy()
            if self.friction_model == "none" or (it >= 1 and change < 1e-12):
                break
        else:
            raise BenchError(f"cycle {n}: friction/speed iteration did not converge (last change {change:.2e})")
        eng_deg = 720.0 * n + np.arange(nn) / n_sub
        x = eng_deg + np.degrees(out_off)
        g = DEG / out_ws
        dg = -out_as / out_ws**3 * DEG * DEG
        motion = HermiteMotion(x, out_t.copy(), g, dg)
        t_eng = out_t[::n_sub].copy()
        tl = t_load + self._ripple(t_eng, 720.0 * n * DEG + np.arange(721) * DEG)
        tq = tg - tf - tl
        st_next = CycleState(energy_j=0.0, time_s=float(y_end[0]), omega_nodes=w, y=y_end)
        return motion, st_next, {"omega_engine": w, "t_engine": t_eng, "tf": tf, "tl": tl, "tq": tq,
                                 "twist_rad": [y_end[2 * i] for i in range(1, d.n_masses)], "n_sub": n_sub}

    # ------------------------------------------------------------------------------------
    def _operating_point(self, sp: SetPoint, t_ns: int) -> OperatingPoint:
        tgt = self.schedule.cycles[self.schedule.phase_steady_start[sp.phase]]
        bal = self.balance(tgt)
        fired = tgt.fired
        return OperatingPoint(mode=tgt.mode, speed_rpm=float(tgt.speed_rpm), load_torque_nm=float(bal.load_torque_nm),
                              ignition_deg_btdc=float(tgt.ignition_deg_btdc) if fired else None,
                              lambda_=float(tgt.lambda_) if fired else None,
                              intake_pressure_pa=float(tgt.intake_pressure_pa),
                              intake_temperature_k=float(tgt.intake_temperature_k),
                              coolant_temperature_k=float(self.session.coolant_temperature_k), log_time_ns=t_ns)

    def _phase_truth(self, i: int) -> dict:
        sched = self.schedule
        tgt = sched.cycles[sched.phase_steady_start[i]]
        bal = self.balance(tgt)
        cyls = []
        for k in range(1, self.cfg.engine.cylinders + 1):
            r = self.cyl.run_periodic(self.cyl.base_inputs(k, tgt))
            cyls.append({"cylinder": k, "form_factor": r.form_factor if tgt.fired else None,
                         "duration_deg": r.duration_deg if tgt.fired else None,
                         "soc_deg_atdc": r.soc_deg_atdc if tgt.fired else None, "cf_heat": r.cf_heat,
                         "compression_ratio": r.compression_ratio, "imep_pa": r.imep_net_pa})
        ph = self.session.phases[i]
        return {"phase": i, "mode": ph.mode, "first_cycle": sched.phase_start[i],
                "steady_first_cycle": sched.phase_steady_start[i],
                "end_cycle": sched.phase_start[i + 1] if i + 1 < len(sched.phase_start) else len(sched),
                "speed_rpm": ph.speed_rpm, "intake_pressure_pa": ph.intake_pressure_pa,
                "intake_temperature_k": ph.intake_temperature_k,
                "ignition_deg_btdc": ph.ignition_deg_btdc if ph.fired else None,
                "lambda": ph.lambda_ if ph.fired else None, "cylinders": cyls,
                "balancing_load_torque_nm": bal.load_torque_nm, "imep_pa": bal.imep_pa, "fmep_pa": bal.fmep_pa,
                "fmep_groups_pa": dict(bal.fmep_groups_pa), "periodic_omega_rad_s": bal.omega_rad_s,
                "periodic_mean_speed_rpm": bal.mean_speed_rpm}

    def _session_truth(self) -> dict:
        return {"seed": self.seed, "effects": self.effects.as_dict(), "engine": self.cfg.engine.name,
                "total_cycles": self.total_cycles,
                "phases": [{"mode": p.mode, "speed_rpm": p.speed_rpm, "cycles": p.cycles, "ramp_cycles": p.ramp_cycles,
                            "intake_pressure_pa": p.intake_pressure_pa, "ignition_deg_btdc": p.ignition_deg_btdc,
                            "lambda": p.lambda_} for p in self.session.phases],
                "phase_start_cycle": list(self.schedule.phase_start),
                "phase_steady_start_cycle": list(self.schedule.phase_steady_start),
                "drive_line": None if self.drive is None else self.drive.to_json(),
                "timer_start_ticks": self.tick_start, "timer_hz": self.timer_hz,
                "friction_scales": self.friction_scales, "friction_model": self.friction_model,
                "controller": {"kp_rel": KP_REL, "ki_rel": KI_REL, "inertia_kgm2": self.j_mean},
                "cylinder_spread": {k: v.tolist() for k, v in self.cyl.spread.items()}}

    def _wheel_truth(self) -> dict:
        w, lay = self.wheel, self.layout
        return {"tooth_angle_error_deg": None if w.tooth_angle_error_deg is None else w.tooth_angle_error_deg,
                "runout_rel": w.runout_rel, "runout_phase_deg": w.runout_phase_deg,
                "total_tooth_error_deg": w.tooth_error_deg(lay), "relative_tooth_error_deg":
                    w.relative_tooth_error_deg(lay), "interval_error": w.interval_error(lay),
                "reference_offset_deg": float(w.tooth_error_deg(lay)[0])}

    def _pressure_cycles(self, n: int, t_engine: np.ndarray) -> list[PressureCycle]:
        out = []
        e = self.effects
        off = float(e.get("pressure_offset_pa", 0.0))
        dtdc = float(e.get("pressure_tdc_error_deg", 0.0))
        lo, hi = 720.0 * n, 720.0 * (n + 1)
        for k in range(1, self.cfg.engine.cylinders + 1):
            tdc = float(self.cfg.engine.firing_tdc_deg[k - 1])
            for m in range(n - 2, n + 2):
                end = tdc + 720.0 * m + 360.0
                if not (lo < end <= hi) or tdc + 720.0 * m - 360.0 - 4.0 < 0.0:
                    continue
                a = PRESSURE_WINDOW_START_DEG + np.arange(720, dtype=np.float64)
                if dtdc == 0.0:
                    p = self.cyl.local_pressure(k, m, a)
                else:
                    grid = np.arange(-364.0, 364.0 + 1.0)
                    p = CubicSpline(grid, self.cyl.local_pressure(k, m, grid))(a + dtdc)
                p = p + off
                t_end = float(np.interp(end - lo, np.arange(721.0), t_engine))
                out.append(PressureCycle(cylinder=k, cycle=m, angle_start_deg=PRESSURE_WINDOW_START_DEG, step_deg=1.0,
                                         pressure_pa=p, log_time_ns=_ns(t_end)))
        return out

    # ------------------------------------------------------------------------------------
    def events(self) -> Iterator:
        cfg, sched = self.cfg, self.schedule
        n_cyl = cfg.engine.cylinders
        vtot = cfg.engine.displacement_m3 * n_cyl
        sp0 = sched.cycles[0]
        bal0 = self.balance(sp0)
        w0 = np.append(bal0.omega_rad_s, bal0.omega_end_rad_s)
        st = CycleState(energy_j=0.5 * float(self.j_total[0]) * float(w0[0]) ** 2, time_s=0.0, omega_nodes=w0)
        if self.drive is not None:
            d = self.drive
            y = np.zeros(2 * d.n_masses)
            y[1] = w0[0]
            load_mass = d.flywheel_mass if sp0.mode == "cranking" else d.n_masses - 1
            for i, q in enumerate(d.static_twists(bal0.load_torque_nm)):
                # links between the engine and the load mass carry the load torque, the others nothing
                y[2 * (i + 1)] = q if i + 1 <= load_mass else 0.0
                y[2 * (i + 1) + 1] = w0[0]
            st.y = y
        yield cfg
        yield _truth("session", self._session_truth(), 0)
        yield _truth("wheel", self._wheel_truth(), 0)
        counter = 0
        integral = 0.0
        err_prev = 0.0
        prev_motion: HermiteMotion | None = None
        for n, sp in enumerate(sched.cycles):
            t_start = st.time_s
            evs: list = []
            if n in sched.phase_start:
                i = sched.phase_start.index(n)
                evs.append(self._operating_point(sp, _ns(t_start)))
                evs.append(_truth("phase", self._phase_truth(i), _ns(t_start)))
            phi_deg = 720.0 * n + np.arange(721, dtype=np.float64)
            p_nodes = self.cyl.crank_pressures(phi_deg)
            tg = ((p_nodes - DEFAULT_CRANKCASE_PRESSURE_PA) * self.torque_factor).sum(axis=0)
            # dynamometer / starter
            bal = self.balance(sp)
            w_set = sp.speed_rpm * RPM
            a = 4.0 * math.pi / w_set / self.j_mean
            ramp_nm = 0.5 * float(self.j_total[0]) * (self._boundary_speed(n + 1) ** 2
                                                       - self._boundary_speed(n) ** 2) / (4.0 * math.pi)
            t_load = bal.load_torque_nm - ramp_nm + (KP_REL / a) * err_prev + (KI_REL / a) * integral
            if self.drive is None:
                motion, st_next, info = self._rigid_cycle(n, st, tg, p_nodes, t_load)
            else:
                motion, st_next, info = self._flex_cycle(n, st, tg, p_nodes, t_load, sp)
            t_end = st_next.time_s
            # edges of this stretch of the sensor motion
            syn = synthesize_edges(cfg, motion, end_crank_angle_deg=motion.end_crank_angle_deg, wheel=self.wheel,
                                   jitter_s=self.jitter_s, tick_start=self.tick_start, counter_start=counter,
                                   lost_edges=self.lost if self.lost > 0 else None, batch_size=self.batch_edges,
                                   seed=self.rng_edges)
            n_edges = int(syn.truth.counter.size)
            counter = (counter + n_edges) % 65536
            evs.extend(syn.batches)
            if self.session.pressure:
                evs.extend(self._pressure_cycles(n, info["t_engine"]))
            # truth
            def mean(v):  # cycle mean of a 721-node trace (trapezoid)
                return float(np.dot(self._trapz_w, v) / 720.0)

            mean_speed = 4.0 * math.pi / (t_end - t_start)
            cyl_truth = [self.cyl.window(k, n).truth() for k in range(1, n_cyl + 1)]
            tl_mean = mean(info["tl"])
            ct = {"cycle": n, "phase": sp.phase, "mode": sp.mode, "ramp": sp.ramp, "t_start_s": t_start,
                  "t_end_s": t_end, "crank_angle_start_deg": 720.0 * n, "set_speed_rpm": sp.speed_rpm,
                  "mean_speed_rpm": mean_speed / RPM, "load_torque_nm": tl_mean,
                  "controller_torque_nm": t_load, "balancing_load_torque_nm": bal.load_torque_nm,
                  "gas_torque_mean_nm": mean(tg), "friction_torque_mean_nm": mean(info["tf"]),
                  "imep_pa": 4.0 * math.pi * mean(tg) / vtot, "fmep_pa": 4.0 * math.pi * mean(info["tf"]) / vtot,
                  "cylinders": cyl_truth, "edges": n_edges,
                  "edges_lost": int(np.count_nonzero(~syn.truth.delivered)),
                  "first_edge_counter": int(syn.truth.counter[0]) if n_edges else None,
                  "first_edge_nominal_crank_angle_deg":
                      float(syn.truth.nominal_crank_angle_deg[0]) if n_edges else None}
            if self.drive is not None:
                ct["twist_end_rad"] = info["twist_rad"]
                ct["substeps_per_deg"] = info["n_sub"]
            evs.append(_truth("cycle", ct, _ns(t_end)))
            if self.session.truth_omega:
                grid = 720.0 * n + np.arange(720, dtype=np.float64)
                om = np.empty(720)
                inside = grid >= motion.start_crank_angle_deg
                om[inside] = motion.omega_at(grid[inside])
                if not np.all(inside):
                    om[~inside] = prev_motion.omega_at(grid[~inside]) if prev_motion is not None else np.nan
                ot = {"cycle": n, "crank_angle_start_deg": 720.0 * n, "step_deg": 1.0,
                      "omega_rad_s": [None if not math.isfinite(v) else v for v in om.tolist()]}
                if self.drive is not None:
                    ot["engine_omega_rad_s"] = info["omega_engine"][:720]
                evs.append(_truth("omega", ot, _ns(t_end)))
            evs.sort(key=lambda ev: getattr(ev, "log_time_ns", 0))
            yield from evs
            # controller update from the measured cycle-mean speed
            sch = self.schedule
            w_ref = 0.25 * (sch.at(n - 1).speed_rpm + 2.0 * sp.speed_rpm + sch.at(n + 1).speed_rpm) * RPM
            err_prev = mean_speed - w_ref
            integral += err_prev
            st = st_next
            prev_motion = motion
            self.cycles_done = n + 1
            self.cyl.forget_before(n - 2)


def run_session(cfg: EngineConfig, session: SessionSpec, effects=None, seed: int = 0, *,
                options: ModelOptions | None = None) -> Iterator:
    """Events of a bench session in bench-time order (see the module docstring)."""
    return VirtualBench(cfg, session, effects, seed, options=options).events()
