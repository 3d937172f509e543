"""Diagnosis: fit, look at what the fit leaves, name the cause, extend, refit, measure the gain.

Data: the fired segment's averaged blocks (each with its level trend taken out of its mean
cycle, :func:`level_trend_removed`) split into two independent halves A (even blocks) and B
(odd blocks); their difference about its mean is pure noise and gives the per-point noise
variance sigma^2 of a half-trace (traces and models are compared about their means: the
level is the measured mean speed, which no model shapes). Each model (the base model and every extension, see
``model.py``) is fitted on A and scored on B and vice versa: an extension is accepted
only when it lowers the held-out chi^2 by more than ``ACCEPT_SCORE`` noise variances per
point (score = held-out chi^2 reduction / (2 N)), i.e. when it explains structure that
repeats in independent data, not noise; with no hidden effect the verdict is ``none``.
Cycle-resolved evidence (misfire: single cycles with a collapsed expansion stroke; load
ripple: a spectral line of the cycle-to-cycle residual at a frequency that is not a
multiple of the cycle frequency) and the cranking phase (compression ratio) enter as
their own tests. The reported gain is always measured: residual RMS before and after (on
the full trace; for misfire on the cleaned average, for load ripple on the cycle-resolved
residual), combustion parameters before and after (misfire and load ripple: refitted on
the average cleaned of the misfiring cycles and the dyno's recovery drift, or of the
line's leak into it).

Wheel errors, ``wheel_mode="chain"`` (default): the signal chain learned them in the
motored phase against the nominal model's ripple; whatever the nominal model gets wrong
there was learned as wheel error too, so every variant predicts the corrected trace with
the contamination its own hypothesis implies (``fired_omega``). A first order left in the
fired residual is then not the wheel's (an eccentric wheel is the same in every phase);
the learned wheel itself is a finding when it is worse than a good production wheel
(``monitor.diagnose.run``). ``wheel_mode="joint"``: every fit carries a common 360-degree
periodic relative speed pattern (crank orders 1..29) shared by the motored and the fired
phase, eliminated by linear least squares inside each evaluation (variable projection);
without a motored phase only the orders a balanced I4 barely excites (odd, >= 16) are
free. Wheel causes are named above what a good production wheel shows:
``TOOTH_PITCH_MIN_DEG`` rms tooth position, ``RUNOUT_MIN_REL`` first order.
"""
from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ..analysis import block_average, cycle_misfire_events, drift_free_mean
from ..engine.combustion import burn_angle_deg
from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs
from ..engine.geometry import Geometry, volume_array
from ..errors import MonitorError
from ..identify.cranking import fit_compression_ratio
from ..identify.lm import fit
from ..identify.measurement import MeasurementOperator
from ..identify.pressure import fired_start_values
from ..identify.speed import smoothed_trace_dof, torque_sigma_nm
from ..model import ParamLayout, cycle_mean_speed_rpm
from ..signal.smoothing import periodic_smoothing_spline
from ..worker import inputs_from_op
from .model import (FIRED_ONLY_WHEEL_ORDERS, FULL_WHEEL_ORDERS, DiagModel, Params, apply_torsion, runout_amplitude,
                    tooth_rms_deg, wheel_basis)
from .signatures import (load_ripple_line, order_spectrum, pressure_channel_summary, pressure_imep,
                         pressure_imep_targets, signature_text, window_energy)

CAUSES = ("none", "torsional_flexibility", "friction", "compression_ratio", "cylinder_imbalance", "misfire",
          "tooth_pitch", "runout", "load_ripple", "heat_transfer", "combustion_efficiency")
# lowest combustion efficiency the candidate may take (Heywood 1988, fig. 3-9: 0.95-0.98 for
# stoichiometric and lean SI engines, falling fast only in rich mixtures)
COMBUSTION_EFFICIENCY_MIN = 0.8
# held-out chi2 gain of half a noise variance per effective point (about 30 chi2 units on a
# 60-point trace). Set with the old noise estimate (which held the halves' level difference):
# at 1.0, heat-transfer changes of 30 % scored 0.73-0.92 and went unnamed. Re-measured with the
# noise about the halves' means, on both evaluation sets: recordings without a hidden effect
# score at most 0.111 on every non-wheel candidate but the capped imbalance (and the capped wheel
# candidates); the weakest correctly named causes score 1.28 (heat transfer) and 0.79 (load
# ripple at 4000 rpm).
ACCEPT_SCORE = 0.5
# accepted candidates whose held-out chi2 is within this of the verdict's explain the data as
# well (about one parameter's worth: the Akaike criterion's 2 per parameter, twice): named
# with the verdict as ``verdict_alternatives``, the data cannot tell them apart
ALTERNATIVE_CHI2 = 4.0
CRANK_ZETA_MAX = 0.2  # most damping of a crankshaft torsional mode the crank-torsion candidate may take
CRANK_FN_MAX_NYQUIST = 0.75  # a crank mode is named only below this fraction of the tooth-rate Nyquist frequency
# A normal wheel is not a finding: production 60-2 trigger wheels have 0.02-0.05 deg rms
# pitch error and a run-out of the same size; they are learned and corrected without being
# named. tooth_pitch / runout are for wheels beyond these limits, or for damage (one tooth
# off the pattern by more than DAMAGED_TOOTH_DEG).
TOOTH_PITCH_MIN_DEG = 0.05
DAMAGED_TOOTH_DEG = 0.15
CR_MIN_DEV_REL = 0.01  # cranking CR off the declared value by more than this is a finding
HALF_ORDER_SHARE_MIN = 0.25  # cylinder imbalance must gain in the half orders
# cylinders differing by less than this (rms spread of the per-cylinder m or duration,
# relative to their mean) are not named an imbalance: measured on the evaluation, a
# repeatable half-order residual of about 2e-3 rad/s (its source not identified) fitted as
# 0.3-1.2 % spreads of m (scores 0.6-2.0) on recordings without one, while the drawn
# imbalances (10-15 % of m) were fitted as 5.9-8.1 %
IMBALANCE_MIN_SPREAD_REL = 0.02
# a production wheel's run-out: 0.05 deg amplitude (8.7e-4 relative first-order speed error);
# the first-order part of random pitch errors is far below it
RUNOUT_MIN_REL = math.radians(0.05)
# the first order a learned and applied wheel correction leaves in the fired residual is far
# below any wheel's run-out (3e-8 for a perfect wheel); above this it is the engine's, e.g.
# cylinders 1+4 against 2+3 (the value the previous good-wheel limit had: measured on the
# evaluation, such an imbalance leaves more, clean recordings less)
RESIDUAL_FIRST_ORDER_MIN_REL = 2.5e-4


@dataclass
class Finding:
    cause: str
    score: float
    evidence: str
    extension: str
    residual_rms_before_rad_s: float
    residual_rms_after_rad_s: float
    parameters_before: dict
    parameters_after: dict
    accepted: bool = False
    omega_after: np.ndarray | None = None

    def to_json(self) -> dict:
        return {"cause": self.cause, "score": float(self.score), "evidence": self.evidence,
                "extension": self.extension, "residual_rms_before_rad_s": float(self.residual_rms_before_rad_s),
                "residual_rms_after_rad_s": float(self.residual_rms_after_rad_s),
                "parameters_before": _jsonable(self.parameters_before),
                "parameters_after": _jsonable(self.parameters_after), "accepted": self.accepted}


def _jsonable(d):
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_jsonable(v) for v in d]
    if isinstance(d, np.ndarray):
        return d.tolist()
    if isinstance(d, (np.floating, np.integer)):
        return d.item()
    return d


def _half_noise(a: np.ndarray, b: np.ndarray) -> float:
    """Per-point noise of one of two independent half traces from their difference about
    its mean (the mean-speed difference is the speed controller's, not noise of the shape)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d = d - d.mean()
    return float(max(np.sqrt(np.mean(d**2) / 2.0), 1e-6))


@dataclass
class DiagnosisInput:
    cfg: EngineConfig
    op: CycleInputs
    trace_a: np.ndarray
    trace_b: np.ndarray
    trace_all: np.ndarray
    smoothing_lambda: float
    load_torque_nm: float | None = None
    cycles: np.ndarray | None = None  # (n, 720) cycle-resolved traces in time order
    cycle_t_s: np.ndarray | None = None  # start time of each cycle
    cycle_block: np.ndarray | None = None  # block index of each cycle
    cranking_omega: np.ndarray | None = None
    cranking_lambda: float = 0.0
    cranking_op: CycleInputs | None = None
    cranking_sigma: float | None = None
    motored_a: np.ndarray | None = None
    motored_b: np.ndarray | None = None
    motored_all: np.ndarray | None = None
    motored_lambda: float = 0.0
    motored_op: CycleInputs | None = None
    motored_load_torque_nm: float | None = None
    wheel_learned: bool = True
    # compression ratio of the model ripple the signal chain removed when it learned the wheel
    # in the motored phase (from cranking, else the declared one); None: not learned there
    wheel_reference_cr: float | None = None
    # net IMEP of every fired cycle in the pressure channel, per cylinder, when recorded
    pressure_imep_pa: dict | None = None
    # per cylinder: the measured net IMEP of the burning cycles and its uncertainty
    # (``signatures.pressure_imep_targets``): one more residual of every fit, so the
    # combustion side is pinned by the pressure and the measured load torque then tells the
    # mechanical side (friction) apart - the pressure-to-speed split
    pressure_imep_targets: dict | None = None
    # revolution orders the chain's wheel estimate left uncorrected (learned while firing
    # without a pressure channel): a free wheel pattern there in every fit (chain mode)
    wheel_free_orders: tuple = ()

    @property
    def has_motored(self) -> bool:
        return self.motored_a is not None

    @property
    def sigma_motored(self) -> float:
        return _half_noise(self.motored_a, self.motored_b)

    @property
    def sigma(self) -> float:
        """Per-point noise of a half trace: the two halves' shapes differ by noise only.

        Their mean speeds differ too (the dynamometer controller's level, on part-load
        recordings up to 12x the shape noise), but no model shapes the level (it is the
        measured mean speed), so the shapes are compared about their means here and in
        :meth:`Diagnoser.residual`."""
        return _half_noise(self.trace_a, self.trace_b)


class DiagnosisError(MonitorError):
    """A recording or setting the diagnosis cannot use."""


WIEBE = ("form_factor", "duration_deg")  # the Wiebe parameters every variant fits


@dataclass
class Spec:
    """A model variant: names and bounds of the free parameters and how they map to Params."""

    name: str
    cause: str
    names: list[str]
    x0: list[float]
    lo: list[float]
    hi: list[float]
    build: Callable[[np.ndarray], Params]
    describe: str
    fit_torque: bool = True  # the measured mean load torque as one more residual (when measured)


class Diagnoser:
    """``wheel_mode``: "chain" (default) - the fired traces come wheel-corrected from the
    signal chain (learned in the motored phase); run-out and tooth-pitch are candidate
    extensions like the others, named only above the magnitude limits. "joint" - the
    wheel pattern is identified with the model from the uncorrected motored + fired traces
    (see module docstring). Measured on bench recordings both have failure modes; see the
    README's diagnosis section for the confusion tables."""

    def __init__(self, data: DiagnosisInput, wheel_mode: str = "chain"):
        self.d = data
        self.model = DiagModel(data.cfg, data.op, data.smoothing_lambda)
        # the correlations' start values at the engine's nominal compression ratio
        start = replace(data.op, form_factor=None, duration_deg=None, compression_ratio=None)
        try:
            self.ref = fired_start_values(data.cfg, start)
        except ValueError:  # outside Lindstrom's range
            self.ref = fired_start_values(data.cfg, replace(start, duration_deg=60.0))
        self.sigma = data.sigma
        self.sigma_t = torque_sigma_nm(data.load_torque_nm)
        # the motored phase's measured drive torque, for whichever motored model the wheel mode
        # uses: friction and heat loss differ there (no combustion, lower speed), which tells a
        # friction change from a heat-transfer change
        self.sigma_tm = torque_sigma_nm(data.motored_load_torque_nm)
        self.timings: dict[str, float] = {}
        self._bases: dict[tuple, np.ndarray] = {}
        self._dv: dict[float, np.ndarray] = {}
        self._base_om = None
        # the smoothed trace holds about df independent values, not 720 (the smoothing spline's
        # effective degrees of freedom): its chi2 is scaled by df / 720, so that the single
        # measured mean torque carries the weight its uncertainty gives it
        self.df = smoothed_trace_dof(data.smoothing_lambda)
        self.trace_w = math.sqrt(self.df / 720.0)
        if wheel_mode not in ("chain", "joint"):
            raise DiagnosisError(f"wheel_mode must be 'chain' or 'joint', got {wheel_mode!r}")
        self.wheel_mode = wheel_mode
        if wheel_mode == "chain":
            # the orders the learned wheel left uncorrected are free in every fit (variable
            # projection), so no candidate is scored on the wheel's error there
            self.orders = tuple(int(q) for q in data.wheel_free_orders)
        else:
            self.orders = FULL_WHEEL_ORDERS if data.has_motored else FIRED_ONLY_WHEEL_ORDERS
        # Chain mode: the wheel was learned in the motored phase against the nominal model's
        # ripple, so whatever the nominal model gets wrong there (friction, heat transfer,
        # compression ratio, torsion) was learned as wheel error and taken out of the fired
        # trace too (360-degree periodic part). Each model variant therefore predicts the
        # corrected trace with that contamination as it would be under its own hypothesis:
        # omega_f(P) (1 + r_nom - r(P)), r = revolution-averaged relative motored ripple.
        self.wheel_ref = None
        if (wheel_mode == "chain" and data.wheel_learned and data.motored_op is not None
                and data.wheel_reference_cr is not None):
            self.wheel_ref = DiagModel(data.cfg, replace(data.motored_op, fired=False), 0.0)
            self._rip_cache: dict[tuple, tuple[np.ndarray, float]] = {}
            self._rip_nominal = self._motored_ripple(Params(1.0, 1.0, compression_ratio=data.wheel_reference_cr))[0]
        self.mot_model = None
        self.sigma_m = None
        if data.has_motored and wheel_mode == "joint":
            self.mot_model = DiagModel(data.cfg, data.motored_op, data.motored_lambda)
            self.mot_model._pcache = self.model._pcache  # motored pressures are keyed apart
            self.sigma_m = data.sigma_motored

    # ---- fitting (variable projection of the wheel pattern) ----------------------------------
    def _halves(self, half: str):
        d = self.d
        yf = {"a": d.trace_a, "b": d.trace_b, "all": d.trace_all}[half]
        ym = None
        if d.has_motored and self.mot_model is not None:
            ym = {"a": d.motored_a, "b": d.motored_b, "all": d.motored_all}[half]
        return yf, ym

    def residual(self, spec: Spec, x: np.ndarray, half: str, coef: np.ndarray | None = None,
                 orders=None, return_coef: bool = False):
        """Scaled residual of model ``spec`` at ``x`` against half ``a``, ``b`` or ``all``.

        The wheel pattern is solved for (``coef`` None) or held (held-out evaluation)."""
        d = self.d
        P = spec.build(x)
        yf, ym = self._halves(half)
        mf, tf = self.fired_omega(P)
        orders = self.orders if orders is None else orders
        W = self._basis(orders)
        sf = self.sigma / self.trace_w
        # shapes about their means: the level is the measured mean speed, not modelled
        rf = yf - mf
        blocks_a, blocks_b = [(mf / sf)[:, None] * W], [(rf - rf.mean()) / sf]
        tail = []
        if self.sigma_t is not None and spec.fit_torque:
            tail.append((d.load_torque_nm - tf) / self.sigma_t)
        tail += self._imep_rows(P)
        if self.wheel_ref is not None and self.sigma_tm is not None:
            tail.append((d.motored_load_torque_nm - self._motored_ripple(P)[1]) / self.sigma_tm)
        if ym is not None:
            mm, tm = self.mot_model.omega(P)
            blocks_a.append((mm / self.sigma_m)[:, None] * W)
            rm = ym - mm
            blocks_b.append((rm - rm.mean()) / self.sigma_m)
            if self.sigma_tm is not None:
                tail.append((d.motored_load_torque_nm - tm) / self.sigma_tm)
        A = np.vstack(blocks_a)
        b = np.concatenate(blocks_b)
        if W.shape[1]:
            if coef is None:
                coef = np.linalg.lstsq(A, b, rcond=None)[0]
            r = b - A @ coef
        else:
            coef = np.zeros(0)
            r = b
        r = np.concatenate([r, np.asarray(tail, dtype=float)])
        return (r, coef) if return_coef else r

    def _cycle_imep_pa(self, p: np.ndarray, cr: float) -> float:
        """Net IMEP of a 720-point model pressure cycle (the cylinder's own angles)."""
        dv = self._dv.get(cr)
        if dv is None:
            geom = Geometry.from_config(self.d.cfg, cr)
            v = volume_array(np.radians(np.arange(720.0)), geom)
            dv = self._dv[cr] = ((np.roll(v, -1) - v) / geom.displacement_m3)
        return float(np.sum(0.5 * (p + np.roll(p, -1)) * dv))

    def _imep_rows(self, P: Params) -> list[float]:
        """The pressure channel's measured net IMEP against the hypothesis' (burning cycles,
        per measured cylinder), in units of its uncertainty; none without a channel."""
        tg = self.d.pressure_imep_targets
        if not tg or self.model.motored:
            return []
        cr = float(P.compression_ratio or self.d.cfg.engine.compression_ratio)
        rows = []
        for k, t in tg.items():
            if not 1 <= int(k) <= self.model.n:
                continue
            c = P.per_cylinder[int(k) - 1] if P.per_cylinder else P
            model = self._cycle_imep_pa(self.model.pressure(c.form_factor, c.duration_deg, P.cf_heat, cr, P.combustion_efficiency), cr)
            rows.append((float(t["imep_pa"]) - model) / float(t["sigma_pa"]))
        return rows

    def _motored_ripple(self, P: Params) -> tuple[np.ndarray, float]:
        """Revolution-averaged relative motored ripple of hypothesis P (720 points) and the
        motored phase's balancing torque under P."""
        cr = P.compression_ratio or self.d.cfg.engine.compression_ratio
        key = (round(cr, 12), round(P.cf_heat, 12), tuple(sorted((k, round(v, 12)) for k, v in P.friction.items())),
               None if P.torsion is None else tuple(round(v, 12) for v in P.torsion) + (P.torsion_at,))
        r = self._rip_cache.get(key)
        if r is None:
            c = self.wheel_ref.crank(replace(P, compression_ratio=cr, per_cylinder=None, misfire=None))
            om = np.asarray(c.omega_rad_s, dtype=float)
            if P.torsion is not None:
                om = apply_torsion(om, self.wheel_ref.op.speed_rpm, self.wheel_ref.j1, self.wheel_ref.j2, *P.torsion,
                                   at=P.torsion_at)
            rel = om / om.mean() - 1.0
            r = (np.tile(0.5 * (rel[:360] + rel[360:]), 2), float(c.load_torque_nm))
            if len(self._rip_cache) > 256:
                self._rip_cache.clear()
            self._rip_cache[key] = r
        return r

    def fired_omega(self, P: Params) -> tuple[np.ndarray, float]:
        """(fired trace as the chain reports it under hypothesis P, balancing load torque)."""
        mf, tf = self.model.omega(P)
        if self.wheel_ref is not None:
            mf = mf * (1.0 + self._rip_nominal - self._motored_ripple(P)[0])
        return mf, tf

    def _basis(self, orders) -> np.ndarray:
        key = tuple(orders)
        if key not in self._bases:
            self._bases[key] = wheel_basis(np.arange(720.0), key)
        return self._bases[key]

    def fit(self, spec: Spec, half: str, x0=None, orders=None):
        x0 = np.clip(np.asarray(spec.x0 if x0 is None else x0, dtype=float), np.array(spec.lo) + 1e-12,
                     np.array(spec.hi) - 1e-12)
        scale = np.where(np.abs(x0) > 1e-9, np.abs(x0), 1.0)
        r = fit(lambda x: self.residual(spec, x, half, orders=orders), x0, spec.lo, spec.hi, spec.names,
                x_scale=scale, diff_step=1e-4, max_nfev=40, ftol=1e-8, xtol=1e-7)
        return r

    def held_out(self, spec: Spec, orders=None, x0=None) -> tuple[float, dict]:
        """chi2 on B of the fit on A (wheel pattern held from A) + the same B -> A."""
        fa = self.fit(spec, "a", x0=x0, orders=orders)
        _, ca = self.residual(spec, fa.x, "a", orders=orders, return_coef=True)
        fb = self.fit(spec, "b", x0=fa.x, orders=orders)
        _, cb = self.residual(spec, fb.x, "b", orders=orders, return_coef=True)
        rb = self.residual(spec, fa.x, "b", coef=ca, orders=orders)
        ra = self.residual(spec, fb.x, "a", coef=cb, orders=orders)
        return float(rb @ rb + ra @ ra), {"a": fa, "b": fb}

    def trace_after(self, spec: Spec, x: np.ndarray, orders=None) -> np.ndarray:
        """Fired model trace including the identified wheel pattern (for residual plots)."""
        mf, _ = self.fired_omega(spec.build(x))
        _, c = self.residual(spec, x, "all", orders=orders, return_coef=True)
        W = self._basis(self.orders if orders is None else orders)
        return mf * (1.0 + W @ c) if W.shape[1] else mf

    # ---- model variants -------------------------------------------------------------------
    def base_spec(self) -> Spec:
        m0, d0 = self.ref
        # the start values are correlations (Bonatesta, Lindstrom), the box around them wide:
        # real and simulated engines burn 30 % longer than Lindstrom at part load (the bench
        # does), and a box edge near the truth pins the fit and hides every gain; combustion
        # must end 2 deg before exhaust valve opening (the cycle model refuses later ends)
        op = self.d.op
        soc = op.soc_deg_atdc if op.soc_deg_atdc is not None else \
            -op.ignition_deg_btdc + self.d.cfg.model.ignition_delay_deg
        d_max = min(d0 * 2.0, self.d.cfg.valves.exhaust_open_deg - soc - 2.0)
        return Spec("base", "none", ["form_factor", "duration_deg"], [m0, min(d0, 0.9 * d_max)],
                    [m0 * 0.4, min(d0 * 0.5, 0.5 * d_max)], [m0 * 2.5, d_max], lambda x: Params(x[0], x[1]),
                    "shared Wiebe m and duration")

    def specs(self, base_x: np.ndarray) -> list[Spec]:
        cfg = self.d.cfg
        n = cfg.engine.cylinders
        m, d = base_x
        bm, bd = self.base_spec().lo, self.base_spec().hi
        lay = ParamLayout(n, params=WIEBE)
        cr0 = cfg.engine.compression_ratio
        eta0 = float(cfg.model.combustion_efficiency)
        out = [
            Spec("heat_transfer", "heat_transfer", ["form_factor", "duration_deg", "cf_heat"], [m, d, 1.0],
                 [bm[0], bm[1], 0.3], [bd[0], bd[1], 3.0], lambda x: Params(x[0], x[1], cf_heat=x[2]),
                 "heat-transfer factor CF_alpha_w freed (shared)"),
            Spec("combustion_efficiency", "combustion_efficiency", ["form_factor", "duration_deg", "combustion_efficiency"],
                 [m, d, min(eta0, 0.999)], [bm[0], bm[1], COMBUSTION_EFFICIENCY_MIN], [bd[0], bd[1], 1.0],
                 lambda x: Params(x[0], x[1], combustion_efficiency=x[2]),
                 "combustion efficiency freed (shared): the share of the charge that burns, the released heat "
                 "against the fuel's heating value"),
            Spec("friction", "friction", ["form_factor", "duration_deg", "friction_level", "friction_ring"],
                 [m, d, 1.0, 1.0], [bm[0], bm[1], 0.3, 0.2], [bd[0], bd[1], 3.0, 5.0],
                 lambda x: Params(x[0], x[1], friction={"level": x[2], "ring": x[3]}),
                 "friction-group scale factors freed (all groups, piston rings)"),
            Spec("torsional_flexibility", "torsional_flexibility", ["form_factor", "duration_deg", "log10_fn_hz", "zeta"],
                 [m, d, math.log10(150.0), 0.05], [bm[0], bm[1], math.log10(15.0), 0.005], [bd[0], bd[1], math.log10(3000.0), 0.7],
                 lambda x: Params(x[0], x[1], torsion=(10 ** x[2], x[3])),
                 "two-mass torsional crank train (engine+flywheel | shaft k, c | dyno), natural frequency and damping identified"),
            Spec("torsional_flexibility_crank", "torsional_flexibility",
                 ["form_factor", "duration_deg", "log10_fn_hz", "zeta"],
                 # a crankshaft's own damping is a few per cent of critical (a viscous damper
                 # brings it to 0.1-0.15): a mode damped more than 0.2 is no crankshaft but a
                 # generic spectral tilt, which fits small model errors of every kind (clean
                 # recordings scored up to 0.7 with zeta at 0.6-0.7 and fn above 1.2 kHz)
                 [m, d, math.log10(400.0), 0.05], [bm[0], bm[1], math.log10(40.0), 0.005],
                 [bd[0], bd[1], math.log10(3000.0), CRANK_ZETA_MAX],
                 lambda x: Params(x[0], x[1], torsion=(10 ** x[2], x[3]), torsion_at="crank"),
                 "flexible crankshaft (engine masses | crank k, c | flywheel with the sensor), natural frequency "
                 "and damping identified"),
            Spec("cylinder_imbalance", "cylinder_imbalance", lay.names, *(list(lay.uniform(dict(zip(WIEBE, v))))
                                                                         for v in ((m, d), bm, bd)),
                 lambda x: _imbalance(lay, x), "per-cylinder Wiebe m and duration instead of shared ones"),
        ]
        # a run-out is first order: not separable from an engine that ripples at order 1 (n <= 2)
        runout_free = abs(1.0 / (n / 2.0) - round(1.0 / (n / 2.0))) > 1e-9
        if self.wheel_mode == "chain" and runout_free:
            out.append(Spec("runout", "runout", ["form_factor", "duration_deg", "runout_a", "runout_b"], [m, d, 0.0, 0.0],
                            [bm[0], bm[1], -0.01, -0.01], [bd[0], bd[1], 0.01, 0.01],
                            lambda x: Params(x[0], x[1], runout=(x[2], x[3])),
                            "first-order (once per revolution) relative speed error of the sensor wheel identified"))
        if self.wheel_mode == "chain":
            nb = self.model.tooth_basis.shape[1]
            out.append(Spec("tooth_pitch", "tooth_pitch", ["form_factor", "duration_deg"] + [f"tooth_{i}" for i in range(nb)],
                            [m, d] + [0.0] * nb, [bm[0], bm[1]] + [-0.01] * nb, [bd[0], bd[1]] + [0.01] * nb,
                            lambda x: Params(x[0], x[1], tooth=np.asarray(x[2:])),
                            "tooth-pitch pattern (360 deg periodic, the orders the engine barely excites) identified"))
        if self.d.cranking_omega is None:
            out.append(Spec("compression_ratio", "compression_ratio", ["form_factor", "duration_deg", "compression_ratio"],
                            [m, d, cr0], [bm[0], bm[1], cr0 * 0.85], [bd[0], bd[1], cr0 * 1.15],
                            lambda x: Params(x[0], x[1], compression_ratio=x[2]),
                            "compression ratio freed in the fired fit"))
        # candidates the engine cannot show: no torsion without a second mass (J2 = 0, e.g. a
        # genset whose generator rotor is lumped into the flywheel), no imbalance with one cylinder
        out = [s for s in out if not (s.name == "torsional_flexibility" and self.model.j2 <= 0.0)
               and not (s.name == "cylinder_imbalance" and n < 2)]
        return out

    # ---- run ------------------------------------------------------------------------------
    def run(self) -> dict:
        t0 = time.perf_counter()
        d = self.d
        base = self.base_spec()
        fit_all = self.fit(base, "all")
        base_chi2_ho, base_fits = self.held_out(base, x0=fit_all.x)
        _, coef_all = self.residual(base, fit_all.x, "all", return_coef=True)
        om_base = self.trace_after(base, fit_all.x)
        self._base_om = om_base
        tl_base = self.model.omega(base.build(fit_all.x))[1]
        res_base = d.trace_all - om_base
        rms_before = float(np.sqrt(np.mean(res_base**2)))
        params_before = self._params(base, fit_all.x, tl_base)
        params_before["wheel_tooth_rms_deg"] = tooth_rms_deg(coef_all, self.orders)
        params_before["wheel_runout_rel"] = runout_amplitude(coef_all, self.orders)
        spectrum = order_spectrum(res_base)
        evidence = signature_text(spectrum, window_energy(res_base, d.cfg))
        findings: list[Finding] = []
        for spec in self.specs(fit_all.x):
            ts = time.perf_counter()
            if spec.name.startswith("torsional_flexibility"):
                spec.x0 = self._torsion_start(fit_all.x, "crank" if spec.name.endswith("_crank") else "shaft")
            chi2_ho, fits = self.held_out(spec)
            score = (base_chi2_ho - chi2_ho) / (2 * self.df)
            fa = self.fit(spec, "all", x0=fits["a"].x)
            om = self.trace_after(spec, fa.x)
            tl = self.model.omega(spec.build(fa.x))[1]
            rms_after = float(np.sqrt(np.mean((d.trace_all - om) ** 2)))
            f = Finding(spec.cause, score, evidence, spec.describe, rms_before, rms_after, params_before,
                        self._params(spec, fa.x, tl), omega_after=om)
            if spec.name == "torsional_flexibility_crank":
                # the wheel samples the speed once per tooth: a mode near or above half the
                # tooth rate shows only as the tail of its response, a gentle tilt of the
                # high orders that any small model error can take (clean recordings: fits at
                # 1.3-1.5 kHz at 3000 rpm, 60 teeth -> Nyquist 1.5 kHz)
                fn = f.parameters_after.get("torsion_natural_frequency_hz", 0.0)
                f_lim = self._crank_fn_limit_hz()
                f.evidence = evidence + f"; crank mode {fn:.0f} Hz (resolvable below {f_lim:.0f} Hz)"
                if fn > f_lim:
                    f.score = min(f.score, 0.0)
            # one finding per cause: of the two places a torsion can sit, the one that explains more
            same = next((g for g in findings if g.cause == f.cause), None)
            if same is None:
                findings.append(f)
            elif f.score > same.score:
                findings[findings.index(same)] = f
            self.timings[spec.name] = time.perf_counter() - ts
        if self.wheel_mode == "joint":
            findings += self._wheel_findings(base, fit_all, base_chi2_ho, coef_all, om_base, rms_before,
                                             params_before)
        else:
            for f in findings:  # chain mode: wheel extensions named only above a good wheel's errors
                p = f.parameters_after
                if f.cause == "runout":
                    size = math.hypot(p.get("runout_a", 0.0), p.get("runout_b", 0.0))
                    f.evidence += f"; run-out {size:.3g} (limit of a good wheel {RUNOUT_MIN_REL:g})"
                    if size <= RUNOUT_MIN_REL:
                        f.score = min(f.score, ACCEPT_SCORE)
                    elif d.wheel_learned:
                        # an eccentric wheel is a pure angle error, the same in every phase: the
                        # chain learned and removed it in the motored phase, so a first order
                        # left in the fired residual is not the wheel's (a learned wheel worse
                        # than a good one is its own finding, monitor.diagnose.run)
                        f.evidence += "; the wheel was learned in the motored phase: not the wheel's run-out"
                        f.score = min(f.score, ACCEPT_SCORE)
                elif f.cause == "tooth_pitch":
                    size = p.get("tooth_rms_deg", 0.0)
                    f.evidence += f"; tooth pattern {size:.3g} deg rms (limit {TOOTH_PITCH_MIN_DEG:g} deg)"
                    if size <= TOOTH_PITCH_MIN_DEG:
                        f.score = min(f.score, ACCEPT_SCORE)
        if d.cranking_omega is not None:
            findings.append(self._compression_from_cranking(base, fit_all, base_chi2_ho, rms_before, params_before,
                                                            evidence))
        findings += self._cycle_findings(base, fit_all, rms_before, params_before)
        findings = self._physical_vetoes(findings)
        findings = self._precedence(findings)
        pressure = self._pressure_evidence(findings, params_before, base.build(fit_all.x)) \
            if d.pressure_imep_pa else None
        findings.sort(key=lambda f: f.score, reverse=True)
        for f in findings:
            if self.wheel_mode == "joint":
                f.accepted = f.accepted or (f.score > ACCEPT_SCORE and f.cause not in ("tooth_pitch", "runout"))
            else:
                f.accepted = f.score > ACCEPT_SCORE
        accepted = [f for f in findings if f.accepted]
        verdict = accepted[0].cause if accepted else "none"
        behind = [(f, (accepted[0].score - f.score) * 2 * self.df) for f in accepted[1:]]
        alternatives = [{"cause": f.cause, "score": f.score, "held_out_chi2_behind": chi2}
                        for f, chi2 in behind if chi2 < ALTERNATIVE_CHI2]
        return {"findings": [f.to_json() for f in findings], "verdict": verdict,
                "verdict_alternatives": alternatives,
                "verdict_alternatives_text": (
                    f"{', '.join(a['cause'] for a in alternatives)} explain the data as well (held-out chi2 within "
                    f"{ALTERNATIVE_CHI2:g} of the verdict's): this recording cannot tell them apart"
                    if alternatives else "no other candidate comes within "
                    f"{ALTERNATIVE_CHI2:g} held-out chi2 of the verdict"),
                "noise_rad_s": self.sigma, "residual_rms_base_rad_s": rms_before,
                "base_chi2_held_out": base_chi2_ho, "effective_points": self.df,
                "base_parameters": params_before, "order_spectrum": spectrum,
                "wheel_orders": list(self.orders), "motored_phase_used": d.has_motored,
                "pressure_channel": pressure,
                "model_evaluations": self.model.evaluations, "wall_time_s": time.perf_counter() - t0,
                "timings_s": self.timings, "_residual_base": res_base, "_omega_base": om_base,
                "_omega_after": {f.cause: f.omega_after for f in findings if f.omega_after is not None}}

    def _wheel_findings(self, base, fit_all, base_chi2_ho, coef_all, om_base, rms_before, params_before):
        """The wheel pattern is in every fit; its parts are findings when they matter
        (held-out score) and are larger than a good wheel's (magnitude thresholds)."""
        out = []
        tooth = tooth_rms_deg(coef_all, self.orders)
        runout = runout_amplitude(coef_all, self.orders)
        for cause, orders, size, limit, unit, what in (
                ("runout", tuple(q for q in self.orders if q != 1), runout, RUNOUT_MIN_REL, "",
                 "first-order (once per revolution) relative speed error of the wheel identified"),
                ("tooth_pitch", tuple(q for q in self.orders if q == 1), tooth, TOOTH_PITCH_MIN_DEG, " deg",
                 "tooth-pitch pattern (360 deg periodic, orders 2..29) identified")):
            chi2_wo, fits = self.held_out(base, orders=orders, x0=fit_all.x)
            score = (chi2_wo - base_chi2_ho) / (2 * self.df)
            fw = self.fit(base, "all", x0=fits["a"].x, orders=orders)
            om_wo = self.trace_after(base, fw.x, orders=orders)
            rms_wo = float(np.sqrt(np.mean((self.d.trace_all - om_wo) ** 2)))
            ev = (f"wheel pattern ({'motored + fired' if self.d.has_motored else 'fired only'}): {cause} "
                  f"{size:.3g}{unit} (limit of a good wheel {limit:g}{unit}); held-out score {score:.2f}")
            f = Finding(cause, score, ev, what, rms_wo, rms_before, self._params(base, fw.x, 0.0),
                        params_before | {"tooth_rms_deg" if cause == "tooth_pitch" else "runout_rel": size},
                        omega_after=om_base)
            f.accepted = score > ACCEPT_SCORE and size > limit
            if not f.accepted:
                f.score = min(f.score, ACCEPT_SCORE) if size <= limit else f.score
            out.append(f)
        return out

    def _crank_fn_limit_hz(self) -> float:
        """Highest crank mode the tooth sampling resolves well enough to be named:
        ``CRANK_FN_MAX_NYQUIST`` of half the tooth rate at the fired speed."""
        return CRANK_FN_MAX_NYQUIST * self.d.cfg.wheel.teeth / 2.0 * self.d.op.speed_rpm / 60.0

    def _torsion_start(self, base_x: np.ndarray, at: str = "shaft") -> list[float]:
        """Grid over natural frequency and damping with the base combustion (the response has
        sharp resonances, so a local solver needs a start in the right basin); ``at``: where
        the flexible link is (``model.apply_torsion``)."""
        cr = self.model.crank(Params(base_x[0], base_x[1]))
        rigid = np.asarray(cr.omega_rad_s, float)
        best = (np.inf, None)
        y = self.d.trace_all
        W = self._basis(self.orders)
        lo, hi = 20.0, 2500.0
        if at == "crank":  # only the modes it may name (see the veto in run())
            lo, hi = 50.0, min(hi, self._crank_fn_limit_hz())
        for fn in np.geomspace(lo, hi, 40):
            for zeta in ((0.01, 0.03, 0.1, 0.3) if at == "shaft" else (0.01, 0.03, 0.1, CRANK_ZETA_MAX)):
                om = self.model.meas(apply_torsion(rigid, self.d.op.speed_rpm, self.model.j1, self.model.j2, fn, zeta,
                                                   at=at))
                A = om[:, None] * W
                coef = np.linalg.lstsq(A, y - om, rcond=None)[0] if W.shape[1] else np.zeros(0)
                c = float(np.sum((y - om - A @ coef) ** 2))
                if c < best[0]:
                    best = (c, (fn, zeta))
        fn, zeta = best[1]
        return [base_x[0], base_x[1], math.log10(fn), zeta]

    def _params(self, spec: Spec, x: np.ndarray, tl: float) -> dict:
        p = {k: float(v) for k, v in zip(spec.names, x) if not k.startswith("tooth_")}
        if any(k.startswith("tooth_") for k in spec.names):
            coef = np.asarray(x[2:])
            p["tooth_pattern_rms_rel"] = float(np.sqrt(np.mean((self.model.tooth_basis @ coef) ** 2)))
            used = self.model.tooth_orders
            # random tooth errors spread over orders 2..29 alike; the basis sees some of the 28
            # (21 for an I4): scale to the whole-pattern equivalent
            p["tooth_rms_deg"] = tooth_rms_deg(coef, used) * math.sqrt(28.0 / len(used))
        if "log10_fn_hz" in p:
            p["torsion_natural_frequency_hz"] = 10 ** p.pop("log10_fn_hz")
        p["load_torque_sim_nm"] = tl
        if self.d.load_torque_nm is not None:
            p["load_torque_meas_nm"] = self.d.load_torque_nm
        p.update(self._burn_angles(p))
        return p

    def _burn_angles(self, p: dict) -> dict:
        """``mfb10/50/90_deg_atdc`` of a finding's Wiebe parameters (shared, and per cylinder
        where they are per cylinder): convention-free, unlike m and duration. The start of
        combustion is the model's: ignition + ``model.ignition_delay_deg``."""
        cfg, op = self.d.cfg, self.d.op
        soc = op.soc_deg_atdc if op.soc_deg_atdc is not None else -op.ignition_deg_btdc + cfg.model.ignition_delay_deg
        out = {}
        for sfx in [""] + [f"_{k}" for k in range(1, cfg.engine.cylinders + 1)]:
            m, d = p.get(f"form_factor{sfx}"), p.get(f"duration_deg{sfx}")
            if m is not None and d is not None:
                for f in (10, 50, 90):
                    out[f"mfb{f}_deg_atdc{sfx}"] = float(burn_angle_deg(f / 100.0, soc, float(d), float(m),
                                                                         cfg.model.wiebe_a))
        for f in (10, 50, 90):
            per = [v for k, v in out.items() if k.startswith(f"mfb{f}_deg_atdc_")]
            if f"mfb{f}_deg_atdc" not in out and per:
                out[f"mfb{f}_deg_atdc"] = float(np.mean(per))
        return out

    def _compression_from_cranking(self, base, fit_all, base_chi2_ho, rms_before, params_before, evidence) -> Finding:
        """CR from the cranking phase; the fired fit with it is scored held-out as any extension."""
        d = self.d
        cf = fit_compression_ratio(d.cfg, d.cranking_omega, d.cranking_op,
                                   measurement=MeasurementOperator(d.cfg, d.cranking_lambda))
        cr = cf.compression_ratio
        spec = Spec("compression_ratio", "compression_ratio", ["form_factor", "duration_deg"], list(fit_all.x),
                    base.lo, base.hi, lambda x, cr=cr: Params(x[0], x[1], compression_ratio=cr),
                    f"compression ratio identified from the cranking phase ({cr:.3f}) and used in the fired fit")
        chi2_ho, fits = self.held_out(spec)
        score = (base_chi2_ho - chi2_ho) / (2 * self.df)
        dev = cr / d.cfg.engine.compression_ratio - 1.0
        fa = self.fit(spec, "all", x0=fits["a"].x)
        om = self.trace_after(spec, fa.x)
        tl = self.model.omega(spec.build(fa.x))[1]
        after = self._params(spec, fa.x, tl) | {"compression_ratio": cr, "compression_ratio_stderr": cf.stderr[0]}
        ev = evidence + (f"; cranking: compression ratio {cr:.3f} vs declared {d.cfg.engine.compression_ratio:.3f} "
                         f"({dev * 100:+.2f} %, limit {CR_MIN_DEV_REL * 100:g} %); fired held-out score {score:.2f}")
        # the cranking phase is the strong evidence (speed +-19 % driven by compression); a
        # deviation beyond CR_MIN_DEV_REL (other effects, e.g. a 30 % heat-transfer change,
        # moved it by 0.6 % on the bench) scores as if it had passed the acceptance level
        score = max(score, abs(dev) / CR_MIN_DEV_REL * ACCEPT_SCORE * 1.01) if abs(dev) > CR_MIN_DEV_REL else score
        return Finding("compression_ratio", score, ev, spec.describe, rms_before,
                       float(np.sqrt(np.mean((d.trace_all - om) ** 2))), params_before, after, omega_after=om)

    def _cycle_findings(self, base, fit_all, rms_before, params_before) -> list[Finding]:
        d = self.d
        out = []
        if d.cycles is None or len(d.cycles) < 6:
            return out
        ev = cycle_misfire_events(d.cycles, d.cfg)
        if ev["count"] > 0:
            # the cleaned average = the chain's (wheel-corrected, smoothed) average plus the
            # change that dropping the misfiring cycles and the kept cycles' slow drift (the
            # dynamometer's speed recovery after each misfire) makes to the raw cycle mean (the
            # wheel errors are the same in every cycle and cancel in that difference)
            clean = drift_free_mean(d.cycles, d.cycle_t_s, ~ev["cycle_has_misfire"])
            # against the raw cycle mean with the blocks' level trends out, as in trace_all
            raw_mean = d.cycles.mean(axis=0)
            if d.cycle_block is not None:
                for blk in np.unique(d.cycle_block):
                    sel = d.cycle_block == blk
                    raw_mean = raw_mean - sel.mean() * level_trend_rad_s(d.cycles[sel].mean(axis=1)) * LEVEL_RAMP
            delta = clean["mean"] - raw_mean
            delta -= delta.mean()  # the model runs at the measured mean speed: compare shapes
            if d.smoothing_lambda > 0:
                delta = periodic_smoothing_spline(delta, 1.0, d.smoothing_lambda).values
            y = d.trace_all + delta
            # the measured mean torque is left out: it holds the misfiring cycles (and the
            # recoveries) in proportions the recording does not give (which window the dyno
            # averaged, or whether it reports the set balance), the cleaned trace does not
            n_cyc = len(d.cycles)
            spec = replace(base, name="misfire", cause="misfire", x0=list(fit_all.x), fit_torque=False,
                           describe="misfiring cycles detected and excluded before averaging, the kept cycles' "
                                    "speed drift (the dynamometer's recovery) removed; fitted without the "
                                    "measured mean torque, which still holds the misfires")
            with self._fired_trace(y):
                fc = self.fit(spec, "all", x0=fit_all.x)
                om = self.trace_after(spec, fc.x)
            tl = self.model.omega(spec.build(fc.x))[1]
            after = self._params(spec, fc.x, tl) | {"misfires": int(ev["count"]), "misfire_cylinders": ev["cylinders"],
                                                    "cycles_used": int(clean["used"].sum()), "cycles": n_cyc}
            score = ev["score"]
            out.append(Finding("misfire", score, ev["text"], spec.describe,
                               rms_before, float(np.sqrt(np.mean((y - om) ** 2))), params_before, after,
                               omega_after=om))
        lr = load_ripple_line(d.cycles, d.cycle_t_s, d.op.speed_rpm, self.model.j1 + self.model.j2)
        if lr is not None:
            # the combustion refit on the average without what the line leaves in it; the
            # residuals reported are the cycle-resolved ones (where the line is)
            leak = lr["mean_leak_rad_s"] - lr["mean_leak_rad_s"].mean()
            if d.smoothing_lambda > 0:
                leak = periodic_smoothing_spline(leak, 1.0, d.smoothing_lambda).values
            with self._fired_trace(d.trace_all - leak):
                fc = self.fit(base, "all", x0=fit_all.x)
            tl = self.model.omega(base.build(fc.x))[1]
            out.append(Finding("load_ripple", lr["score"], lr["text"],
                               "load-torque ripple of identified frequency and amplitude (cycle-resolved), "
                               "its leak into the averaged cycle removed before the combustion refit",
                               lr["rms_before"], lr["rms_after"], params_before,
                               self._params(base, fc.x, tl) | {
                                   "ripple_frequency_hz": lr["frequency_hz"],
                                   "ripple_torque_amplitude_nm": lr["torque_amplitude_nm"],
                                   "ripple_speed_amplitude_rad_s": lr["speed_amplitude_rad_s"],
                                   "ripple_leak_rms_rad_s": float(np.sqrt(np.mean(leak ** 2)))}))
        return out

    def _model_imep_pa(self, p: dict) -> np.ndarray | None:
        """Net IMEP per cylinder of the cycle model at a finding's parameters (None when it
        has no m and duration)."""
        cfg = self.d.cfg
        cr = float(p.get("compression_ratio", cfg.engine.compression_ratio))
        out = []
        for k in range(1, cfg.engine.cylinders + 1):
            m, dur = p.get(f"form_factor_{k}", p.get("form_factor")), p.get(f"duration_deg_{k}", p.get("duration_deg"))
            if m is None or dur is None:
                return None
            eta = p.get("combustion_efficiency")
            pr = self.model.pressure(float(m), float(dur), float(p.get("cf_heat", 1.0)), cr,
                                     None if eta is None else float(eta))
            out.append(self._cycle_imep_pa(pr, cr))
        return np.asarray(out)

    def _pressure_evidence(self, findings: list[Finding], params_before: dict, base_params: Params) -> dict:
        """The pressure channel's signature, where recorded: per-cylinder net IMEP of the
        cycles that burned (model-free), misfiring cycles, the spread between cylinders; and
        for every finding the model's IMEP before and after its extension against it (an
        extension that moves the combustion parameters the right way moves the model IMEP
        towards the measured one)."""
        summ = pressure_channel_summary(self.d.pressure_imep_pa)
        meas = np.array([c["imep_bar"] for c in summ["cylinders"].values()])
        before = self._model_imep_pa(params_before)
        cyl_txt = "/".join(f"{v:.2f}" for v in meas)
        summ["imep_model_base_bar"] = None if before is None else float(before.mean() / 1e5)
        summ.update(self._pressure_to_speed_split(base_params))
        for f in findings:
            after = self._model_imep_pa(f.parameters_after)
            txt = (f"; pressure channel: net IMEP {cyl_txt} bar (cylinders, burning cycles; spread "
                   f"{summ['imep_spread_rel'] * 100:.1f} %), {summ['misfiring_cycles']} misfiring cycle(s)")
            if before is not None and after is not None and meas.size == before.size:
                err_b = float(np.sqrt(np.mean((before / 1e5 - meas) ** 2)))
                err_a = float(np.sqrt(np.mean((after / 1e5 - meas) ** 2)))
                txt += f"; model IMEP off by {err_b:.2f} bar rms before, {err_a:.2f} after this extension"
                f.parameters_after["pressure_imep_error_before_bar"] = err_b
                f.parameters_after["pressure_imep_error_after_bar"] = err_a
            f.evidence += txt
        return summ

    def _pressure_to_speed_split(self, base_params: Params) -> dict:
        """Split the blame with the pressure channel: the mean gas torque from the measured
        net IMEP (cylinders without a channel at the measured ones' mean) minus the measured
        load torque is the engine's friction, free of the combustion model; against the
        model's friction at the base fit it tells the mechanical side's error apart."""
        tg = self.d.pressure_imep_targets
        if not tg or self.d.load_torque_nm is None:
            return {}
        geom = Geometry.from_config(self.d.cfg)
        n = self.d.cfg.engine.cylinders
        imep = np.array([float(t["imep_pa"]) for t in tg.values()])
        sig = np.array([float(t["sigma_pa"]) for t in tg.values()])
        per_cyl = {int(k): float(t["imep_pa"]) for k, t in tg.items()}
        total = sum(per_cyl.get(k, float(imep.mean())) for k in range(1, n + 1))
        # one cylinder's net work per cycle over 4 pi rad of crank angle
        t_gas = total * geom.displacement_m3 / (4.0 * math.pi)
        t_gas_sigma = n * float(np.sqrt(np.mean(sig**2))) * geom.displacement_m3 / (4.0 * math.pi)
        fr_meas = t_gas - float(self.d.load_torque_nm)
        fr_model = float(np.mean(self.model.crank(base_params).friction_torque_nm))
        return {"gas_torque_from_pressure_nm": t_gas, "gas_torque_from_pressure_sigma_nm": t_gas_sigma,
                "cylinders_measured": sorted(per_cyl), "load_torque_measured_nm": float(self.d.load_torque_nm),
                "friction_torque_from_pressure_nm": fr_meas, "friction_torque_model_nm": fr_model,
                "friction_model_error_rel": (fr_model - fr_meas) / fr_meas if fr_meas > 0 else None,
                "text": "friction = gas torque of the measured pressure - measured load torque, against the model's "
                        "friction at the base fit (the mechanical side's error, free of the combustion model)"}

    @contextmanager
    def _fired_trace(self, trace: np.ndarray):
        """Within the block the whole fired trace is ``trace`` (a cleaned average)."""
        saved, self.d.trace_all = self.d.trace_all, trace
        try:
            yield
        finally:
            self.d.trace_all = saved

    def _precedence(self, findings: list[Finding]) -> list[Finding]:
        """Cycle-resolved evidence explains the averages: misfiring cycles of a cylinder make
        its averaged combustion look weak (an imbalance signature), so an accepted misfire
        finding ranks above the per-cylinder extension it would otherwise lose to."""
        top = max((f.score for f in findings), default=0.0)
        if not self.d.wheel_learned:
            # an unlearned wheel is the first suspect: its errors are several times the engine's
            # signature, and a flexible model (torsion, per-cylinder) soaks part of them up
            for f in findings:
                if f.cause in ("tooth_pitch", "runout") and f.score > ACCEPT_SCORE and "limit" in f.evidence \
                        and "(limit" in f.evidence:
                    size_ok = f.parameters_after.get("tooth_rms_deg", 0.0) > TOOTH_PITCH_MIN_DEG \
                        if f.cause == "tooth_pitch" else math.hypot(f.parameters_after.get("runout_a", 0.0),
                                                                     f.parameters_after.get("runout_b", 0.0)) > RUNOUT_MIN_REL
                    if size_ok:
                        f.evidence += "; wheel not learned (no motored phase): wheel causes ranked first"
                        f.score = top * 1.001 + (0.001 if f.cause == "tooth_pitch" else 0.0)
        mis = next((f for f in findings if f.cause == "misfire" and f.score > ACCEPT_SCORE), None)
        imb = next((f for f in findings if f.cause == "cylinder_imbalance"), None)
        if mis is not None and imb is not None and imb.score >= mis.score:
            mis.evidence += f"; ranked above cylinder_imbalance (score {imb.score:.2f}), which the misfires explain"
            mis.score = imb.score * 1.001 + 1e-9
        return findings

    def _physical_vetoes(self, findings: list[Finding]) -> list[Finding]:
        """Extensions whose identified values are not physical for their cause lose their score."""
        y = self.d.trace_all
        base_om = self._base_om
        for f in findings:
            p = f.parameters_after
            if f.cause == "cylinder_imbalance" and f.omega_after is not None and base_om is not None:
                # a real difference between cylinders breaks the 180 deg symmetry of an I4 and
                # shows in the half orders; a 1+4 vs 2+3 split shows only at integer orders,
                # where wheel errors are too: require half orders in the gain, unless the wheel
                # was learned and the first order left after its correction is larger than a
                # good wheel's whole run-out (then it is not a left-over of the wheel)
                sb = np.fft.rfft(y - base_om)
                sa = np.fft.rfft(y - f.omega_after)
                tot = float(np.sum(np.abs(sb[1:]) ** 2 - np.abs(sa[1:]) ** 2))
                half = float(np.sum(np.abs(sb[1::2]) ** 2 - np.abs(sa[1::2]) ** 2))
                share = half / tot if tot > 0 else 0.0
                f.evidence += f"; half-order share of the gain {share * 100:.0f} %"
                p["half_order_share"] = share
                spread = _cylinder_spread(p, self.d.cfg.engine.cylinders)
                f.evidence += f"; cylinder spread {spread * 100:.1f} % (named above {IMBALANCE_MIN_SPREAD_REL * 100:g} %)"
                if spread <= IMBALANCE_MIN_SPREAD_REL:
                    f.score = min(f.score, ACCEPT_SCORE)
                if share < HALF_ORDER_SHARE_MIN:
                    ro = next((g for g in findings if g.cause == "runout" and "runout_a" in g.parameters_after), None)
                    first = math.hypot(ro.parameters_after["runout_a"], ro.parameters_after["runout_b"]) \
                        if ro is not None else 0.0
                    if self.d.wheel_learned and first > RESIDUAL_FIRST_ORDER_MIN_REL:
                        f.evidence += (f" (below {HALF_ORDER_SHARE_MIN * 100:.0f} %, but the first order left after the "
                                       f"learned wheel correction, {first:.3g}, exceeds what a corrected wheel leaves)")
                    else:
                        f.score = min(f.score, 0.0)
            if f.cause == "torsional_flexibility":
                fn = p.get("torsion_natural_frequency_hz", 0.0)
                if fn > 0.9 * 3000.0:  # stiff limit: the rigid model again
                    f.score = min(f.score, 0.0)
        return findings


def _imbalance(layout: ParamLayout, x) -> Params:
    """The imbalance variant's Params: per-cylinder m and duration, their means shared."""
    per = layout.from_vector(x)
    return Params(float(np.mean([c.form_factor for c in per])), float(np.mean([c.duration_deg for c in per])),
                  per_cylinder=per)


def _cylinder_spread(p: dict, n: int) -> float:
    """Largest rms spread, relative to the mean, of the per-cylinder m and duration in a
    finding's parameters (0 when they are not there)."""
    out = 0.0
    for name in ("form_factor", "duration_deg"):
        v = np.array([p.get(f"{name}_{k}", np.nan) for k in range(1, n + 1)], dtype=float)
        if n > 1 and np.all(np.isfinite(v)) and v.mean() > 0:
            out = max(out, float(v.std() / v.mean()))
    return out


def base_fit_of(data: "DiagnosisInput") -> dict:
    """The base model's fit on ``data`` alone (no candidates): residual RMS, parameters,
    held-out chi2 (in units of this data's own noise) and the noise."""
    d = Diagnoser(data, wheel_mode="chain")
    base = d.base_spec()
    fa = d.fit(base, "all")
    chi2_ho, _ = d.held_out(base, x0=fa.x)
    om = d.trace_after(base, fa.x)
    tl = d.model.omega(base.build(fa.x))[1]
    return {"rms_rad_s": float(np.sqrt(np.mean((data.trace_all - om) ** 2))), "residual": data.trace_all - om,
            "parameters": d._params(base, fa.x, tl),
            "chi2_held_out": float(chi2_ho), "sigma_rad_s": float(d.sigma), "effective_points": float(d.df)}


def level_trend_removed(block):
    """The block with the speed controller's level trend taken out of its mean cycle.

    A dynamometer settling after a transition or swinging slowly (the bench at 2500 rpm
    part load: about 1 Hz, 0.03 rad/s between neighbouring blocks) moves the level through
    a block's cycles; their mean is then not periodic but carries a ramp of the level change
    per cycle over its 720 deg, a repeatable 720-deg pattern (all orders, the half orders
    included) that no engine model has. The slope r of the cycles' mean speeds (a least-
    squares line over the cycle index: the engine's ripple is periodic and cancels in each
    cycle's mean) gives that ramp, r (theta / 720 - 1/2), which is subtracted. Blocks with
    fewer than three cycles are returned unchanged."""
    r = level_trend_rad_s(np.asarray(block.cycle_speed_rpm, dtype=float) * math.pi / 30.0)
    if r == 0.0:
        return block
    return replace(block, omega_raw_rad_s=np.asarray(block.omega_raw_rad_s, dtype=float) - r * LEVEL_RAMP)


#: the shape a level change of 1 rad/s per cycle leaves in the mean cycle (720 points)
LEVEL_RAMP = (np.arange(720.0) + 0.5) / 720.0 - 0.5


def level_trend_rad_s(cycle_mean_rad_s: np.ndarray) -> float:
    """Least-squares slope of consecutive cycles' mean speeds (rad/s per cycle); 0 for fewer
    than three cycles."""
    y = np.asarray(cycle_mean_rad_s, dtype=float)
    n = y.size
    if n < 3:
        return 0.0
    k = np.arange(n, dtype=float) - (n - 1) / 2.0
    return float(np.sum(k * y) / np.sum(k * k))


def _halves(blocks):
    """(A, B, all, lambda): A and B from the even and odd blocks, all three smoothed with the
    lambda of all blocks (one measurement operator for the three, ``analysis.block_average``),
    each block's level trend removed first (:func:`level_trend_removed`)."""
    blocks = [level_trend_removed(b) for b in blocks]
    all_, lam, _ = block_average(blocks)
    a = block_average(blocks, slice(0, None, 2), lam)[0]
    b = block_average(blocks, slice(1, None, 2), lam)[0]
    return a, b, all_, lam


def diagnose_segments(cfg: EngineConfig, fired_segment, cranking_segment=None, motored_segment=None, *,
                      op: CycleInputs | None = None, wheel_mode: str = "chain", wheel_learned: bool = True,
                      wheel_reference_cr: float | None = None, wheel_free_orders: tuple = ()) -> dict:
    """Diagnosis from analysis segments (``monitor.analysis.Segment``)."""
    data = diagnosis_input(cfg, fired_segment, cranking_segment, motored_segment, op=op, wheel_learned=wheel_learned,
                           wheel_reference_cr=wheel_reference_cr)
    data.wheel_free_orders = tuple(wheel_free_orders)
    return Diagnoser(data, wheel_mode=wheel_mode).run()


def diagnosis_input(cfg: EngineConfig, fired_segment, cranking_segment=None, motored_segment=None, *,
                    op: CycleInputs | None = None, wheel_learned: bool = True,
                    wheel_reference_cr: float | None = None) -> DiagnosisInput:
    """The :class:`DiagnosisInput` of analysis segments: halves A/B of the fired blocks,
    cycle-resolved traces, the motored and cranking phases where given."""
    blocks = fired_segment.blocks
    if len(blocks) < 2:
        raise DiagnosisError("diagnosis needs at least two averaged blocks of the fired phase (held-out check)")
    a, b, all_, lam = _halves(blocks)
    speed = cycle_mean_speed_rpm(all_)
    op = op or inputs_from_op(fired_segment.op, speed)
    op = replace(op, speed_rpm=speed)
    cycles = np.vstack([bl.cycle_omega_rad_s for bl in blocks])
    t = np.concatenate([np.asarray(bl.cycle_t_start_ns, float) * 1e-9 for bl in blocks])
    cb = np.concatenate([np.full(len(bl.cycle_omega_rad_s), i) for i, bl in enumerate(blocks)])
    data = DiagnosisInput(cfg=cfg, op=op, trace_a=a, trace_b=b, trace_all=all_, smoothing_lambda=lam,
                          load_torque_nm=fired_segment.op.load_torque_nm, cycles=cycles, cycle_t_s=t,
                          cycle_block=cb, wheel_learned=wheel_learned,
                          wheel_reference_cr=wheel_reference_cr if wheel_learned else None)
    if getattr(fired_segment, "pressure", None):
        # the cycles of the blocks' time span (the speed data's), not the transition into it
        t0, t1 = int(blocks[0].t_start_ns), int(blocks[-1].t_end_ns)
        cyc = [c for c in fired_segment.pressure if t0 < int(c.log_time_ns) <= t1 + (t1 - t0) // max(len(t), 1)]
        if not cyc:
            # the recording's log time is not the edge clock (a bench clock that started
            # elsewhere, a timer offset): the segment's own cycles, which the segmentation
            # already put after its operating-point change
            cyc = list(fired_segment.pressure)
        imep = pressure_imep(cfg, cyc)
        data.pressure_imep_pa = imep or None
        data.pressure_imep_targets = pressure_imep_targets(cfg, cyc) or None
    if motored_segment is not None and len(motored_segment.blocks) >= 2:
        ma, mb, mall, mlam = _halves(motored_segment.blocks)
        data.motored_a, data.motored_b, data.motored_all, data.motored_lambda = ma, mb, mall, mlam
        data.motored_op = inputs_from_op(motored_segment.op, cycle_mean_speed_rpm(mall))
        data.motored_load_torque_nm = motored_segment.op.load_torque_nm
    if cranking_segment is not None and cranking_segment.blocks:
        om, lc, _ = cranking_segment.mean_omega()
        data.cranking_omega = om
        data.cranking_lambda = lc
        data.cranking_op = inputs_from_op(cranking_segment.op, cycle_mean_speed_rpm(om))
    return data
