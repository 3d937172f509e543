"""Per-cylinder, per-cycle pressure traces of the virtual bench (the cycle model, cycle by cycle).

Cycle window: cycle m of cylinder k is the one whose firing TDC lies at crank angle
``firing_tdc_deg[k] + 720 m`` (so it belongs to engine cycle m). Its trace covers the
cylinder's own angles from intake valve closing of that cycle to the next IVC,
``angle_atdc_deg`` in [IVC - 720, IVC) (-128 .. 591 deg for the reference engine): the
compression, combustion, expansion, exhaust and intake of that cycle. Windows are joined
at IVC, early in compression where the pressure is near the intake pressure.

Traces:

* base cycle: the periodic (converged) solution of the engine model
  (:class:`~monitor.model.EngineModel`, ``warm_start="cold"``) for the cylinder's
  deterministic inputs at the cycle's set point (the set point plus the per-cylinder spread,
  compression-ratio error and heat-transfer factor), always from the model's cold initial
  IVC state, so that it depends on its inputs only. With no effects these are the inputs
  and the start ``simulate_engine`` uses: the same cycles.
* varied cycle (cycle-to-cycle variation, misfire): one pass of the cycle model
  (``max_cycles = 1``) from the base cycle's IVC state with the varied combustion
  parameters; a misfire is a pass with the ignition off. The pass ends at the next IVC
  with a slightly different state than the next cycle starts from (the residual-gas
  coupling between cycles is neglected), a pressure step of a few 1e-4 relative at
  about 1 bar.
* transition cycles (set point between two phases): the combustion parameters of the
  phase being entered (its form factor, duration, ignition and lambda; the correlations
  fail at cranking speed), at the ramped speed and intake pressure.

Random numbers: each cylinder cycle draws from its own generator seeded with
(seed, stream, cylinder, cycle), so results do not depend on the order of evaluation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import MonitorError
from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs, CycleResult, ModelOptions
from ..model import EngineModel
from .effects import Effects
from .session import Schedule, SetPoint

STREAM_SPREAD = 11
STREAM_COMBUSTION = 12
STREAM_MISFIRE = 13
_CYCLE_OFFSET = 1 << 20  # keeps seed words non-negative for cycles before the start


@dataclass(frozen=True, eq=False)
class CycleWindow:
    """One cycle of one cylinder. ``pressure_pa[i]``: pressure at angle_atdc_deg i (mod 720) of this window."""

    cylinder: int  # 1-based
    cycle: int
    pressure_pa: np.ndarray
    fired: bool
    misfire: bool
    varied: bool
    form_factor: float
    duration_deg: float
    soc_deg_atdc: float
    cf_heat: float
    compression_ratio: float
    imep_net_pa: float
    inputs: CycleInputs

    def truth(self) -> dict:
        return {"cylinder": self.cylinder, "fired": self.fired, "misfire": self.misfire,
                "form_factor": self.form_factor if self.fired else None,
                "duration_deg": self.duration_deg if self.fired else None,
                "soc_deg_atdc": self.soc_deg_atdc if self.fired else None,
                "cf_heat": self.cf_heat, "compression_ratio": self.compression_ratio,
                "imep_pa": self.imep_net_pa}


class CycleInputError(MonitorError):
    """The cycle model cannot run a cylinder cycle of the session (which one, and why)."""


def _rng(seed: int, stream: int, *words: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, stream, *[int(w) for w in words]])


# The bench's own engine models (not the ones the fits use): history independent
# (``warm_start="cold"``: every periodic run starts from the cycle model's initial IVC guess;
# single passes from the base cycle's state), so every trace is a function of its inputs
# alone and the periodic results can be cached for the whole process.
_MODELS: dict[tuple, EngineModel] = {}
_PERIODIC: dict[tuple, tuple[EngineConfig, CycleResult]] = {}
_PERIODIC_MAX = 256


def bench_engine_model(cfg: EngineConfig, options: ModelOptions) -> EngineModel:
    """The bench's :class:`~monitor.model.EngineModel` for ``options`` (one per engine and
    options; its cycle runs go through ``run(0, inputs)``, which names the inputs)."""
    key = (id(cfg), options)
    m = _MODELS.get(key)
    if m is None or m.cfg is not cfg:
        if len(_MODELS) > 8:
            _MODELS.clear()
        m = EngineModel(cfg, CycleInputs(speed_rpm=1000.0), options=options, warm_start="cold",
                        shared_cycle_model=True)
        _MODELS[key] = m
    return m


def periodic_cycle(cfg: EngineConfig, options: ModelOptions, inp: CycleInputs) -> CycleResult:
    """Periodic solution of ``inp`` from a cold start (history independent), cached per process."""
    key = (id(cfg), options, inp)
    hit = _PERIODIC.get(key)
    if hit is not None and hit[0] is cfg:
        return hit[1]
    r = bench_engine_model(cfg, options).run(0, inp)
    if len(_PERIODIC) >= _PERIODIC_MAX:
        _PERIODIC.pop(next(iter(_PERIODIC)))
    _PERIODIC[key] = (cfg, r)
    return r


class CylinderCycles:
    """Lazily computed cycle windows of every cylinder, with a bounded cache."""

    def __init__(self, cfg: EngineConfig, schedule: Schedule, effects: Effects, seed: int,
                 options: ModelOptions | None = None):
        self.cfg = cfg
        self.schedule = schedule
        self.effects = effects
        self.seed = int(seed)
        self.n_cyl = cfg.engine.cylinders
        self.options = options or ModelOptions()
        self.single = bench_engine_model(cfg, replace(self.options, max_cycles=1))
        self.ivc_deg = float(cfg.valves.intake_close_deg)
        self.window_start_deg = self.ivc_deg - 720.0
        self.firing_tdc_deg = np.asarray(cfg.engine.firing_tdc_deg, dtype=np.float64)
        rs = _rng(self.seed, STREAM_SPREAD)
        z = rs.standard_normal((3, self.n_cyl))
        e = effects
        self.spread = {
            "form_factor": 1.0 + float(e.get("spread_form_factor", 0.0)) * z[0],
            "duration_deg": 1.0 + float(e.get("spread_duration", 0.0)) * z[1],
            "cf_heat": 1.0 + float(e.get("spread_cf_heat", 0.0)) * z[2],
        }
        for k, v in self.spread.items():
            if np.any(v <= 0.05):
                raise CycleInputError(f"spread_{k}: the drawn per-cylinder factors {np.round(v, 3).tolist()} include "
                                 "values <= 0.05; use a smaller spread")
        self._windows: dict[tuple[int, int], CycleWindow] = {}
        self._varied_cycles = any(e.get(n, 0.0) for n in ("cov_form_factor", "cov_duration", "soc_jitter_deg",
                                                          "misfire_probability", "misfire_every"))

    # ---- inputs ---------------------------------------------------------------------------
    def run_periodic(self, inp: CycleInputs) -> CycleResult:
        try:
            return periodic_cycle(self.cfg, self.options, inp)
        except ValueError as exc:
            raise CycleInputError(f"cycle model failed at {inp.speed_rpm:.0f} rpm, intake {inp.intake_pressure_pa:.0f} Pa, "
                                  f"{'fired' if inp.fired else 'motored'}: {exc}") from exc

    def _target(self, sp: SetPoint) -> SetPoint:
        """The steady set point of the phase this cycle belongs to."""
        s = self.schedule
        return s.cycles[s.phase_steady_start[sp.phase]] if s.phase_steady_start[sp.phase] < len(s) else sp

    def nominal_inputs(self, sp: SetPoint) -> CycleInputs:
        """The set point's cylinder inputs without any effect (what simulate_engine would get)."""
        return CycleInputs(speed_rpm=sp.speed_rpm, intake_pressure_pa=sp.intake_pressure_pa,
                           intake_temperature_k=sp.intake_temperature_k, ignition_deg_btdc=sp.ignition_deg_btdc,
                           lambda_=sp.lambda_, form_factor=sp.form_factor if sp.fired else None,
                           duration_deg=sp.duration_deg if sp.fired else None, cf_heat=sp.cf_heat,
                           fired=sp.fired)

    def base_inputs(self, cylinder: int, sp: SetPoint) -> CycleInputs:
        """Deterministic inputs of ``cylinder`` (1-based) at set point ``sp`` (effects included)."""
        e = self.effects
        i = cylinder - 1
        inp = self.nominal_inputs(sp)
        tgt = self._target(sp)
        in_transition = (sp.speed_rpm, sp.intake_pressure_pa, sp.intake_temperature_k) != \
            (tgt.speed_rpm, tgt.intake_pressure_pa, tgt.intake_temperature_k)
        if sp.fired:
            sm, sd = self.spread["form_factor"][i], self.spread["duration_deg"][i]
            if in_transition or sm != 1.0 or sd != 1.0:
                m, d = inp.form_factor, inp.duration_deg
                if m is None or d is None:  # the correlations' values at the phase's own set point
                    ref = self.run_periodic(self.nominal_inputs(tgt))
                    m = ref.form_factor if m is None else m
                    d = ref.duration_deg if d is None else d
                inp = replace(inp, form_factor=float(m * sm), duration_deg=float(d * sd))
        cf = inp.cf_heat * float(e.get("cf_heat", 1.0)) * self.spread["cf_heat"][i]
        if cf != inp.cf_heat:
            inp = replace(inp, cf_heat=float(cf))
        if sp.fired and e.get("combustion_efficiency") is not None:
            inp = replace(inp, combustion_efficiency=float(e.get("combustion_efficiency")))
        if e.any_compression_ratio_error:
            inp = replace(inp, compression_ratio=float(self.cfg.engine.compression_ratio
                                                       * e.compression_ratio_factor(cylinder)))
        return inp

    # ---- windows --------------------------------------------------------------------------
    def window_index(self, cylinder: int, crank_angle_deg: np.ndarray) -> np.ndarray:
        """Cycle index m of cylinder ``cylinder``'s window holding each crank angle."""
        a = np.asarray(crank_angle_deg, dtype=np.float64) - self.firing_tdc_deg[cylinder - 1]
        return np.floor((a - self.window_start_deg) / 720.0).astype(np.int64)

    def window(self, cylinder: int, cycle: int) -> CycleWindow:
        key = (cylinder, cycle)
        w = self._windows.get(key)
        if w is None:
            try:
                w = self._make_window(cylinder, cycle)
            except CycleInputError:
                raise
            except ValueError as exc:
                sp = self.schedule.at(cycle)
                raise CycleInputError(f"cycle model failed for cylinder {cylinder}, cycle {cycle} (phase {sp.phase}, "
                                      f"{sp.mode} at {sp.speed_rpm:.0f} rpm, intake {sp.intake_pressure_pa:.0f} Pa): "
                                      f"{exc}") from exc
            self._windows[key] = w
        return w

    def forget_before(self, cycle: int) -> None:
        for key in [k for k in self._windows if k[1] < cycle]:
            del self._windows[key]

    def _make_window(self, cylinder: int, cycle: int) -> CycleWindow:
        e = self.effects
        n_sched = len(self.schedule)
        sp = self.schedule.at(cycle)
        inside = 0 <= cycle < n_sched
        base_inp = self.base_inputs(cylinder, sp)
        base = self.run_periodic(base_inp)
        inp = base_inp
        misfire = False
        varied = False
        if sp.fired and inside and self._varied_cycles:
            rc = _rng(self.seed, STREAM_COMBUSTION, cylinder, cycle + _CYCLE_OFFSET)
            zm, zd, zs = rc.standard_normal(3)
            m = base.form_factor * (1.0 + float(e.get("cov_form_factor", 0.0)) * zm)
            d = base.duration_deg * (1.0 + float(e.get("cov_duration", 0.0)) * zd)
            soc = base.soc_deg_atdc + float(e.get("soc_jitter_deg", 0.0)) * zs
            m = float(min(max(m, 0.1), 10.0))
            evo = float(self.cfg.valves.exhaust_open_deg)
            d = float(min(max(d, 10.0), 180.0, evo - 1.0 - soc))
            mc = e.get("misfire_cylinder")
            p = float(e.get("misfire_probability", 0.0))
            if p > 0 and (mc is None or int(mc) == cylinder):
                misfire = bool(_rng(self.seed, STREAM_MISFIRE, cylinder, cycle + _CYCLE_OFFSET).random() < p)
            every = e.get("misfire_every")
            if every and cylinder == int(mc or 1) and cycle % int(every) == int(every) - 1:
                misfire = True
            changed = (m, d, soc) != (base.form_factor, base.duration_deg, base.soc_deg_atdc)
            if changed or misfire:
                inp = replace(base_inp, form_factor=m, duration_deg=d, soc_deg_atdc=float(soc), fired=not misfire)
                res = self.single.run(0, inp, start=base.ivc_state)
                varied = True
            else:
                res = base
        else:
            res = base
        p = np.asarray(res.pressure_pa, dtype=np.float64)
        if p.shape != (720,) or not np.all(np.isfinite(p)):
            raise RuntimeError(f"cycle model returned an incomplete pressure trace for cylinder {cylinder}, "
                               f"cycle {cycle}")
        fired = sp.fired and not misfire
        return CycleWindow(cylinder=cylinder, cycle=cycle, pressure_pa=p, fired=fired, misfire=misfire, varied=varied,
                           form_factor=float(res.form_factor), duration_deg=float(res.duration_deg),
                           soc_deg_atdc=float(res.soc_deg_atdc), cf_heat=float(res.cf_heat),
                           compression_ratio=float(res.compression_ratio), imep_net_pa=float(res.imep_net_pa),
                           inputs=inp)

    def crank_pressures(self, crank_angle_deg: np.ndarray) -> np.ndarray:
        """(n_cyl, len) pressure of every cylinder at the given crank angles (deg)."""
        phi = np.asarray(crank_angle_deg, dtype=np.float64)
        return np.vstack([self.cylinder_pressure(k, phi) for k in range(1, self.n_cyl + 1)])

    def local_pressure(self, cylinder: int, cycle: int, angle_atdc_deg: np.ndarray) -> np.ndarray:
        """True pressure of ``cylinder`` at its own angles relative to the firing TDC of ``cycle``."""
        a = np.asarray(angle_atdc_deg, dtype=np.float64)
        return self.cylinder_pressure(cylinder, a + self.firing_tdc_deg[cylinder - 1] + 720.0 * cycle)

    def cylinder_pressure(self, cylinder: int, crank_angle_deg: np.ndarray) -> np.ndarray:
        """Pressure of one cylinder at crank angles (deg); between 1 deg samples linear within a window."""
        phi = np.asarray(crank_angle_deg, dtype=np.float64)
        a = phi - self.firing_tdc_deg[cylinder - 1]
        m = self.window_index(cylinder, phi)
        u = np.mod(a, 720.0)
        i0 = np.floor(u).astype(np.int64)
        f = u - i0
        i0 %= 720
        out = np.empty(phi.size)
        for mm in np.unique(m):
            sel = m == mm
            tr = self.window(cylinder, int(mm)).pressure_pa
            j = i0[sel]
            fs = f[sel]
            out[sel] = tr[j] if not fs.any() else (1.0 - fs) * tr[j] + fs * tr[(j + 1) % 720]
        return out


def crank_angle_ok(cfg: EngineConfig) -> None:
    """The bench needs firing TDCs in [0, 720)."""
    for k, a in enumerate(cfg.engine.firing_tdc_deg):
        if not (0.0 <= a < 720.0 and math.isfinite(a)):
            raise CycleInputError(f"engine.firing_tdc_deg[{k}] = {a}: the bench needs angles in [0, 720)")
