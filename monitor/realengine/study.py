"""The whole method on one operating point of a real engine (pure: works on imported records).

Per operating point (several records of one load and fuel):

1. **Pressure-based reference** per record (its own sensor offset): the mean fired cycle,
   calibrated with one gain for all records (identified on the motored coast-downs), fitted
   with :func:`monitor.identify.pressure.fit_pressure` for Wiebe m, duration, CF_alpha_w
   and the offset, plus the two unknowns a lab genset does not give: the start of
   combustion (magneto ignition, timing not in the data) and the intake pressure (no
   manifold sensor: the compression line fixes the trapped charge). The model-free net
   IMEP of the same trace (closed integral of p dV, independent of the offset) is reported
   beside it.
2. **Speed-based identification** of the same point: the interval-mean speed of all its
   fired cycles (:mod:`.speedtrace`, pitch errors from the coast-downs), fitted with
   :func:`monitor.identify.speed.fit_speed` for m, duration and CF at the start of
   combustion and intake pressure of step 1 (the paper's method with those taken as known,
   as an ECU would know the spark timing and the manifold pressure) through the
   interval operator. Bounds are centred on the correlations (Bonatesta, Lindstrom), as
   for a bench fit.
3. **Diagnosis** on the speed data (:class:`monitor.diagnose.diagnoser.Diagnoser`, halves =
   even / odd cycles) with the interval operator as measurement model: named causes,
   extensions, residual before and after.

Boxes are wider than the paper's (m and CF +-40 %, duration +-10 %): the model is not tuned
to this engine, and the paper's boxes would make most parameters sit on a bound; the
widths are in :data:`REAL_REL_BOUNDS`, stated in the report.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs
from ..engine.geometry import Geometry, volume_array
from ..identify.pressure import PressureTrace, fit_pressure
from ..identify.speed import SpeedFitOptions, fit_speed
from .speedtrace import IntervalOperator, StudyInputError, IntervalTrace, interval_trace, speed_noise_rad_s

__all__ = ["REAL_REL_BOUNDS", "PointStudy", "measured_imep_pa", "pressure_reference", "study_point",
           "fuel_for"]

#: relative half-widths of the boxes on the real engine (see the module docstring); SOC +-deg
REAL_REL_BOUNDS = {"form_factor": 0.6, "duration_deg": 0.7, "cf_heat": 0.8, "soc_deg_atdc": 25.0,
                   "intake_pressure_pa": 0.75}
#: start values where no correlation applies: SOC (magneto ~20-25 deg BTDC plus delay), CF
SOC_START_DEG_ATDC = -15.0
#: the sensor offset's box around its start (median of measured minus start model): the start
#: model's intake pressure may be far off at part load, so the median is a rough start
OFFSET_BOX_PA = 20e5
CF_START = 1.5
INTAKE_TEMPERATURE_K = 305.0
#: share of the engine file's flywheel entry (flywheel + fan + magneto + generator rotor) taken
#: as the generator rotor behind the crank's taper (assumed: a 2-3 kVA alternator rotor); it
#: matters only for the diagnosis' torsional candidate, the rigid total is unchanged
GENERATOR_SHARE = 0.4


def fuel_for(cfg: EngineConfig, ethanol_volume_fraction: float) -> EngineConfig:
    """The engine file with the blend's ethanol fraction (E0..E15)."""
    return cfg.replace(fuel={"ethanol_volume_fraction": float(ethanol_volume_fraction)})


def measured_imep_pa(cfg: EngineConfig, angle_atdc_deg: np.ndarray, pressure_pa: np.ndarray) -> float:
    """Net IMEP of a measured cycle [Pa]: closed integral of p dV over 720 deg / V_d
    (trapezoid on the sample grid; a constant offset integrates to zero)."""
    a = np.asarray(angle_atdc_deg, dtype=float)
    p = np.asarray(pressure_pa, dtype=float)
    geom = Geometry.from_config(cfg)
    v = volume_array(np.radians(np.append(a, a[0] + 720.0)), geom)
    pp = np.append(p, p[0])
    work = float(np.sum(0.5 * (pp[1:] + pp[:-1]) * np.diff(v)))
    return work / cfg.engine.displacement_m3


def _fired_mean_pressure(rec, gain_bar_per_v: float):
    cs = [c for c in rec.cycles if c.mode == "fired"]
    if not cs:
        return None
    a = cs[0].angle_start_deg + cs[0].step_deg * np.arange(cs[0].pressure_v.size)
    p = gain_bar_per_v * 1e5 * np.mean([c.pressure_v for c in cs], axis=0)
    return a, p, float(np.mean([c.speed_rpm for c in cs])), len(cs)


def pressure_reference(cfg: EngineConfig, rec, gain_bar_per_v: float, *, lambda_: float = 1.0,
                       free_compression_ratio: bool = True) -> dict | None:
    """Step 1 for one record: the fit and the model-free IMEP (None without fired cycles);
    with ``free_compression_ratio`` also a second fit with the compression ratio freed
    (key ``cr_free``: a check of the declared 8.5, not used downstream)."""
    got = _fired_mean_pressure(rec, gain_bar_per_v)
    if got is None:
        return None
    a, p, rpm, n = got
    inp = CycleInputs(speed_rpm=rpm, soc_deg_atdc=SOC_START_DEG_ATDC, intake_temperature_k=INTAKE_TEMPERATURE_K,
                      lambda_=lambda_)
    pf = fit_pressure(cfg, PressureTrace(np.mod(a, 720.0), p), inp, free=("soc_deg_atdc", "intake_pressure_pa"),
                      offset_start="median", rel_bounds=REAL_REL_BOUNDS, start={"cf_heat": CF_START},
                      offset_box_pa=OFFSET_BOX_PA)
    cr_free = None
    if free_compression_ratio:
        pc = fit_pressure(cfg, PressureTrace(np.mod(a, 720.0), p), inp,
                          free=("soc_deg_atdc", "intake_pressure_pa", "compression_ratio"), offset_start="median",
                          rel_bounds=REAL_REL_BOUNDS, start={"cf_heat": CF_START}, offset_box_pa=OFFSET_BOX_PA)
        cr_free = {"form_factor": pc.form_factor, "duration_deg": pc.duration_deg, "cf_heat": pc.cf_heat, **pc.extra,
                   "residual_rms_pa": pc.fit.residual_rms * 1e5, "active_bounds": pc.fit.active_bounds}
    return {"source": rec.source, "cycles": n, "cr_free": cr_free, "speed_rpm": rpm, "form_factor": pf.form_factor,
            "duration_deg": pf.duration_deg, "cf_heat": pf.cf_heat, "soc_deg_atdc": pf.extra["soc_deg_atdc"],
            "intake_pressure_pa": pf.extra["intake_pressure_pa"], "offset_pa": pf.offset_pa,
            "stderr": pf.fit.stderrs, "residual_rms_pa": pf.fit.residual_rms * 1e5,
            "active_bounds": pf.fit.active_bounds, "iterations": pf.fit.iterations, "success": bool(pf.fit.success),
            "imep_measured_pa": measured_imep_pa(cfg, a, p), "imep_model_pa": float(pf.model_result.imep_net_pa),
            "peak_pressure_measured_pa": float(np.max(p) - pf.offset_pa),
            "peak_pressure_model_pa": float(np.max(pf.model_pressure_pa)),
            "_angle_deg": a, "_pressure_pa": p - pf.offset_pa, "_model_pressure_pa": pf.model_pressure_pa}


@dataclass
class PointStudy:
    """Everything measured on one operating point (JSON via :meth:`to_json`)."""

    name: str
    pressure: list[dict]
    speed: dict
    diagnosis: dict | None
    trace: IntervalTrace
    omega_meas_rad_s: np.ndarray
    omega_sim_rad_s: np.ndarray
    wall_time_s: float
    notes: list[str] = field(default_factory=list)

    def pressure_mean(self, key: str) -> float:
        return float(np.mean([p[key] for p in self.pressure]))

    def pressure_spread(self, key: str) -> float:
        v = [p[key] for p in self.pressure]
        return float(np.std(v, ddof=1)) if len(v) > 1 else math.nan

    def to_json(self) -> dict:
        keys = ("form_factor", "duration_deg", "cf_heat", "soc_deg_atdc", "intake_pressure_pa", "imep_measured_pa",
                "imep_model_pa", "residual_rms_pa")
        return {"name": self.name,
                "pressure_records": [{k: v for k, v in p.items() if not k.startswith("_")} for p in self.pressure],
                "pressure_mean": {k: self.pressure_mean(k) for k in keys},
                "pressure_spread": {k: self.pressure_spread(k) for k in keys},
                "speed": self.speed, "diagnosis": self.diagnosis, "cycles": self.trace.n_cycles,
                "wall_time_s": self.wall_time_s, "notes": self.notes}


def _speed_fit(cfg, trace: IntervalTrace, op: CycleInputs):
    opr = IntervalOperator(trace.start_deg, trace.end_deg)
    meas = opr.to_grid(trace.omega_rad_s)
    rb = {k: REAL_REL_BOUNDS[k] for k in ("form_factor", "duration_deg", "cf_heat")}
    rb["duration_deg"] = min(rb["duration_deg"], 0.5)  # the speed fit keeps +-50 %: SOC + duration < EVO
    # max_nfev 80: on this data the LM creeps along a valley with m on its bound (E15 full
    # load needed more than the default 40 evaluations to meet the ftol rule)
    sf = fit_speed(cfg, meas, op, measurement=opr, options=SpeedFitOptions(rel_bounds=rb, max_nfev=80),
                   reference={"cf_heat": CF_START}, start={"cf_heat": CF_START})
    return sf, meas, opr


def study_point(cfg: EngineConfig, name: str, records, gain_bar_per_v: float, pitch_error: np.ndarray, *,
                diagnose: bool = True, lambda_: float = 1.0, free_compression_ratio: bool = True,
                progress=None) -> PointStudy:
    """Steps 1-3 of the module docstring on the fired cycles of ``records`` (FileImport)."""
    t0 = time.perf_counter()
    notes: list[str] = []
    pres = []
    for i, r in enumerate(records):
        pr = pressure_reference(cfg, r, gain_bar_per_v, lambda_=lambda_, free_compression_ratio=free_compression_ratio)
        if pr is not None:
            pres.append(pr)
        if progress:
            progress(f"{name}: pressure fit {i + 1}/{len(records)}")
    if not pres:
        raise StudyInputError(f"{name}: no fired cycles with pressure in the records")
    trace = interval_trace(records, pitch_error)
    soc = float(np.average([p["soc_deg_atdc"] for p in pres], weights=[p["cycles"] for p in pres]))
    pin = float(np.average([p["intake_pressure_pa"] for p in pres], weights=[p["cycles"] for p in pres]))
    op = CycleInputs(speed_rpm=float(trace.cycle_speed_rpm.mean()), soc_deg_atdc=soc, intake_pressure_pa=pin,
                     intake_temperature_k=INTAKE_TEMPERATURE_K, lambda_=lambda_)
    sf, meas, opr = _speed_fit(cfg, trace, op)
    c = sf.cylinders[0]
    noise = speed_noise_rad_s(trace)
    speed = {"form_factor": float(c["form_factor"]), "duration_deg": float(c["duration_deg"]),
             "cf_heat": float(c["cf_heat"]), "imep_pa": float(c["imep_pa"]),
             "stderr": {k: float(c[f"{k}_stderr"]) for k in ("form_factor", "duration_deg", "cf_heat")},
             "residual_rms_rad_s": float(sf.residual_rms_rad_s), "noise_rad_s": noise,
             "iterations": int(sf.fit.iterations), "success": bool(sf.fit.success),
             "active_bounds": sf.fit.active_bounds, "wall_time_s": float(sf.fit.wall_time_s),
             "ripple_pp_meas_rad_s": float(np.ptp(meas)), "ripple_pp_sim_rad_s": float(np.ptp(sf.omega_sim_rad_s)),
             "mean_speed_rpm": float(op.speed_rpm), "soc_deg_atdc": soc, "intake_pressure_pa": pin}
    if progress:
        progress(f"{name}: speed fit")
    diag = None
    if diagnose:
        diag = diagnose_point(cfg, trace, op, opr)
        if progress:
            progress(f"{name}: diagnosis")
    return PointStudy(name=name, pressure=pres, speed=speed, diagnosis=diag, trace=trace, omega_meas_rad_s=meas,
                      omega_sim_rad_s=sf.omega_sim_rad_s, wall_time_s=time.perf_counter() - t0, notes=notes)


def diagnose_point(cfg: EngineConfig, trace: IntervalTrace, op: CycleInputs, opr: IntervalOperator) -> dict:
    """The diagnoser on the interval trace: halves = even / odd cycles; the measurement model
    is the interval operator; the trace's chi2 weight is that of its independent values
    (the intervals, not the 720 grid points); no torque is measured on the genset."""
    from ..diagnose.diagnoser import DiagnosisInput, Diagnoser

    i = cfg.inertia
    if i.dynamometer <= 0.0 and i.shaft <= 0.0:
        # a second mass for the torsional candidate: the generator rotor, lumped into the
        # flywheel entry of the engine file, split off (assumed share, see GENERATOR_SHARE)
        j_gen = GENERATOR_SHARE * i.flywheel
        cfg = cfg.replace(inertia={"flywheel": i.flywheel - j_gen, "dynamometer": j_gen})
    n = trace.n_cycles
    if n < 4:
        raise StudyInputError(f"diagnosis needs at least 4 fired cycles, got {n}")
    grid = np.vstack([opr.to_grid(row) for row in trace.omega_cycles_rad_s])
    data = DiagnosisInput(cfg=cfg, op=op, trace_a=grid[0::2].mean(axis=0), trace_b=grid[1::2].mean(axis=0),
                          trace_all=grid.mean(axis=0), smoothing_lambda=0.0, load_torque_nm=None, cycles=grid,
                          cycle_t_s=trace.cycle_t_s,
                          cycle_block=np.arange(n) // 2, wheel_learned=True)
    d = Diagnoser(data, wheel_mode="chain")
    d.model.set_measurement(opr)  # wheel factors act on the intervals, not on the spline across the gap
    # the trace holds one independent value per interval, not 720: chi2 weight and the
    # score's normalisation both count the intervals
    d.df = float(trace.start_deg.size)
    d.trace_w = math.sqrt(d.df / 720.0)
    t0 = time.perf_counter()
    out = d.run()
    out["wall_time_s"] = time.perf_counter() - t0
    out["sigma_rad_s"] = data.sigma
    return out
