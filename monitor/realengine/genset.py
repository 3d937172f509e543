"""Glue between an imported DAQ record and the calibrations (pure: works on the analysed record).

``record`` is the analysis of one DAQ file (:class:`monitor.daq_import.FileImport`, imported
with ``keep_signals=True`` for the inertia): its tooth track, angle maps, cycles (raw
pressure voltage on the ATDC grid, mode, speed) and sample rate. The functions here only
read those attributes, so this package does not depend on the I/O layer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..engine.config import EngineConfig
from ..signal.daq import tooth_intervals
from ..identify.pressure import CalibrationError, polytropic_fit
from .calibration import MotoredGainFit, cycle_offsets_v, fit_motored_gain
from .inertia import InertiaFit, fit_rotating_inertia

__all__ = ["MotoredRecord", "motored_cycles", "calibrate_record", "RecordCalibration", "record_inertia"]


@dataclass(frozen=True, eq=False)
class MotoredRecord:
    """The motored cycles of one record: ``angle_atdc_deg`` grid, ``cycles_v`` (n, m) raw
    voltage, ``mean_v`` (their mean), ``speed_rpm`` per cycle, ``t_tdc_s`` (time of each
    cycle's TDC in the record), ``index`` (position in ``record.cycles``)."""

    angle_atdc_deg: np.ndarray
    cycles_v: np.ndarray
    mean_v: np.ndarray
    speed_rpm: np.ndarray
    t_tdc_s: np.ndarray
    index: np.ndarray

    @property
    def mean_speed_rpm(self) -> float:
        return float(np.mean(self.speed_rpm))


def motored_cycles(record, min_cycles: int = 2) -> MotoredRecord:
    """The record's motored cycles (mode from the importer); at least ``min_cycles``."""
    idx = [i for i, c in enumerate(record.cycles) if c.mode == "motored"]
    if len(idx) < min_cycles:
        raise CalibrationError(f"{getattr(record, 'source', 'record')}: {len(idx)} motored cycle(s), "
                               f"need {min_cycles}")
    cs = [record.cycles[i] for i in idx]
    grid = cs[0].angle_start_deg + cs[0].step_deg * np.arange(cs[0].pressure_v.size)
    v = np.stack([c.pressure_v for c in cs])
    return MotoredRecord(angle_atdc_deg=grid, cycles_v=v, mean_v=v.mean(axis=0),
                         speed_rpm=np.array([c.speed_rpm for c in cs]),
                         t_tdc_s=np.array([c.tdc_position / record.sample_rate_hz for c in cs]),
                         index=np.array(idx, dtype=np.int64))


@dataclass(frozen=True, eq=False)
class RecordCalibration:
    """Gain/offset/TDC fit of a record's mean motored cycle, the polytropic offset check, and
    the per-cycle offsets (``cycle_offset_v``, at ``t_tdc_s``) with their linear drift."""

    fit: MotoredGainFit
    polytropic_offset_v: float
    polytropic_exponent: float
    cycle_offset_v: np.ndarray
    t_tdc_s: np.ndarray
    offset_drift_v_per_s: float
    motored: MotoredRecord

    def to_json(self) -> dict:
        return {**self.fit.to_json(), "polytropic_offset_v": self.polytropic_offset_v,
                "polytropic_exponent": self.polytropic_exponent, "cycle_offset_v": self.cycle_offset_v.tolist(),
                "offset_drift_v_per_s": self.offset_drift_v_per_s,
                "offset_drift_pa_per_s": self.offset_drift_v_per_s * self.fit.gain_bar_per_v * 1e5,
                "cycles": int(self.cycle_offset_v.size)}


def calibrate_record(cfg: EngineConfig, record, *, intake_pressure_pa: float = 1.0e5,
                     intake_temperature_k: float = 300.0) -> RecordCalibration:
    """:func:`fit_motored_gain` on the record's mean motored cycle, plus the checks."""
    mc = motored_cycles(record)
    fit = fit_motored_gain(cfg, mc.angle_atdc_deg, mc.mean_v, mc.mean_speed_rpm,
                           intake_pressure_pa=intake_pressure_pa, intake_temperature_k=intake_temperature_k)
    poly = polytropic_fit(cfg, mc.angle_atdc_deg, mc.mean_v, tdc_shift_deg=fit.tdc_shift_deg)
    offs = cycle_offsets_v(cfg, fit, mc.angle_atdc_deg, mc.cycles_v, intake_pressure_pa=intake_pressure_pa,
                           intake_temperature_k=intake_temperature_k)
    drift = float(np.polyfit(mc.t_tdc_s, offs, 1)[0]) if offs.size >= 2 else float("nan")
    return RecordCalibration(fit=fit, polytropic_offset_v=poly.offset_v, polytropic_exponent=poly.exponent,
                             cycle_offset_v=offs, t_tdc_s=mc.t_tdc_s, offset_drift_v_per_s=drift, motored=mc)


def record_inertia(cfg: EngineConfig, record, cal: RecordCalibration, *, gain_bar_per_v: float | None = None,
                   tdc_shift_deg: float | None = None, mass_scale: float = 1.0) -> InertiaFit:
    """J_rot from the record's motored cycles (those of its longest run of consecutive ones).

    Pressure: p = G (v - v_0,cycle) with G and the TDC shift from ``cal`` unless given
    (e.g. a value common to all records) and each cycle's own offset. Needs the record's
    sample-level pressure (``keep_signals=True`` at import).
    """
    if getattr(record, "pressure_v", None) is None:
        raise CalibrationError("record_inertia needs the sample-level pressure (import with keep_signals=True)")
    g = cal.fit.gain_bar_per_v if gain_bar_per_v is None else float(gain_bar_per_v)
    shift = cal.fit.tdc_shift_deg if tdc_shift_deg is None else float(tdc_shift_deg)
    mc = cal.motored
    cycles = [record.cycles[i] for i in mc.index]
    # longest group of consecutive motored cycles in one angle map
    groups: list[list[int]] = []
    for k, c in enumerate(cycles):
        if groups and cycles[groups[-1][-1]].map_index == c.map_index and \
                abs(c.tdc_angle_deg - cycles[groups[-1][-1]].tdc_angle_deg - 720.0) < 1e-6:
            groups[-1].append(k)
        else:
            groups.append([k])
    grp = max(groups, key=len)
    amap = record.maps[cycles[grp[0]].map_index]
    tdc0 = cycles[grp[0]].tdc_angle_deg - shift  # true TDC of the first cycle, map angle
    a_lo = cycles[grp[0]].tdc_angle_deg - 360.0
    a_hi = cycles[grp[-1]].tdc_angle_deg + 360.0
    sa = amap.sample_angle_deg
    sm = (sa >= a_lo - 1.0) & (sa <= a_hi + 1.0)
    s_idx = amap.sample_index[sm]
    s_ang = sa[sm]
    # per-sample offset: that of the cycle the sample belongs to
    tdcs = np.array([cycles[k].tdc_angle_deg for k in grp])
    which = np.clip(np.searchsorted(tdcs - 360.0, s_ang, side="right") - 1, 0, len(grp) - 1)
    v0 = cal.cycle_offset_v[np.asarray(grp)][which]
    p = g * 1e5 * (record.pressure_v[s_idx] - v0)
    ti = tooth_intervals(record.track, amap, record.sample_rate_hz)
    im = (ti.mid_angle_deg >= a_lo) & (ti.mid_angle_deg < a_hi)
    i_ang = ti.mid_angle_deg[im]
    i_cyc = np.clip(np.searchsorted(tdcs - 360.0, i_ang, side="right") - 1, 0, len(grp) - 1)
    if not math.isfinite(tdc0):
        raise CalibrationError("TDC angle is not finite")
    return fit_rotating_inertia(cfg, i_ang - tdc0, ti.omega_rad_s[im], ti.tooth[im], i_cyc, s_ang - tdc0, p,
                                mass_scale=mass_scale)
