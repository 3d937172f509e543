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
``causes.wheel.TOOTH_PITCH_MIN_DEG`` rms tooth position, ``RUNOUT_MIN_REL`` first order.
The candidates and their own tests are a registry, one module per cause (``causes``).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np

from ..engine.combustion import burn_angle_deg
from ..engine.config import EngineConfig
from ..engine.cylinder import CycleInputs
from ..engine.geometry import Geometry, volume_array
from ..errors import MonitorError
from ..identify.lm import fit
from ..identify.pressure import fired_start_values
from ..identify.speed import smoothed_trace_dof, torque_sigma_nm
from ..model import cycle_mean_speed_rpm
from ..segment import block_average
from ..worker import inputs_from_op
from .causes import ACCEPT_SCORE, CAUSES, REGISTRY, WIEBE, Finding, Spec  # noqa: F401  (CAUSES: the catalogue)
from .model import (
    FIRED_ONLY_WHEEL_ORDERS,
    FULL_WHEEL_ORDERS,
    DiagModel,
    Params,
    apply_torsion,
    runout_amplitude,
    tooth_rms_deg,
    wheel_basis,
)
from .signatures import (
    order_spectrum,
    pressure_channel_summary,
    pressure_imep,
    pressure_imep_targets,
    rms,
    signature_text,
    window_energy,
)

# accepted candidates whose held-out chi2 is within this of the verdict's explain the data as
# well (about one parameter's worth: the Akaike criterion's 2 per parameter, twice): named
# with the verdict as ``verdict_alternatives``, the data cannot tell them apart
ALTERNATIVE_CHI2 = 4.0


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
    def sigma(self) -> float:
        """Per-point noise of a half trace: the two halves' shapes differ by noise only.

        Their mean speeds differ too (the dynamometer controller's level, on part-load
        recordings up to 12x the shape noise), but no model shapes the level (it is the
        measured mean speed), so the shapes are compared about their means here and in
        :meth:`Diagnoser.residual`."""
        return _half_noise(self.trace_a, self.trace_b)


class DiagnosisError(MonitorError):
    """A recording or setting the diagnosis cannot use."""


class Diagnoser:
    """``wheel_mode``: "chain" (default) - the fired traces come wheel-corrected from the
    signal chain (learned in the motored phase); run-out and tooth-pitch are candidate
    extensions like the others, named only above the magnitude limits. "joint" - the
    wheel pattern is identified with the model from the uncorrected motored + fired traces
    (see module docstring). Measured on bench recordings both have failure modes; see the
    README's diagnosis section for the confusion tables."""

    def __init__(self, data: DiagnosisInput, wheel_mode: str = "chain",
                 progress: Callable[[str, float], object] | None = None):
        self.d = data
        self.progress = progress  # (stage, fraction done) after each candidate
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
        self.mot_model = self.sigma_m = None
        if data.has_motored and wheel_mode == "joint":
            self.mot_model = DiagModel(data.cfg, data.motored_op, data.motored_lambda)
            self.mot_model._pcache = self.model._pcache  # motored pressures are keyed apart
            self.sigma_m = _half_noise(data.motored_a, data.motored_b)

    # ---- fitting (variable projection of the wheel pattern) ----------------------------------
    def _halves(self, half: str):
        d = self.d
        return getattr(d, f"trace_{half}"), getattr(d, f"motored_{half}") if self.mot_model is not None else None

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
        if not W.shape[1]:
            coef = np.zeros(0)
        elif coef is None:
            coef = np.linalg.lstsq(A, b, rcond=None)[0]
        r = np.concatenate([b - A @ coef if W.shape[1] else b, np.asarray(tail, dtype=float)])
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
        return fit(lambda x: self.residual(spec, x, half, orders=orders), x0, spec.lo, spec.hi, spec.names,
                   x_scale=scale, diff_step=1e-4, max_nfev=40, ftol=1e-8, xtol=1e-7)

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
        d_max = min(d0 * 2.0, self.d.cfg.valves.exhaust_open_deg - self.soc_deg - 2.0)
        return Spec("base", "none", list(WIEBE), [m0, min(d0, 0.9 * d_max)],
                    [m0 * 0.4, min(d0 * 0.5, 0.5 * d_max)], [m0 * 2.5, d_max], lambda x: Params(x[0], x[1]),
                    "shared Wiebe m and duration")

    @property
    def soc_deg(self) -> float:
        """Start of combustion (deg ATDC): the operating point's, else ignition + ``model.ignition_delay_deg``."""
        op = self.d.op
        return op.soc_deg_atdc if op.soc_deg_atdc is not None else \
            -op.ignition_deg_btdc + self.d.cfg.model.ignition_delay_deg

    # ---- run ------------------------------------------------------------------------------
    def fit_base(self) -> None:
        """The base model fitted on the whole trace (``base_x``), its held-out chi2 and wheel
        pattern, trace, residual RMS and parameters: what every candidate is measured against."""
        self.base = base = self.base_spec()
        self.base_x = base_x = self.fit(base, "all").x
        self.base_chi2 = self.held_out(base, x0=base_x)[0]
        _, self.base_coef = self.residual(base, base_x, "all", return_coef=True)
        self.base_om = self.trace_after(base, base_x)
        self.rms_before = rms(self.d.trace_all - self.base_om)
        self.params_before = self._params(base, base_x, self.model.omega(base.build(base_x))[1])

    def candidate(self, spec: Spec) -> Finding:
        """The finding of variant ``spec``: its held-out chi2 gain over the base model per
        effective point (both directions), its fit on the whole trace."""
        chi2_ho, fits = self.held_out(spec)
        fa = self.fit(spec, "all", x0=fits["a"].x)
        om = self.trace_after(spec, fa.x)
        tl = self.model.omega(spec.build(fa.x))[1]
        return Finding(spec.cause, (self.base_chi2 - chi2_ho) / (2 * self.df), self.evidence, spec.describe,
                       self.rms_before, rms(self.d.trace_all - om), self.params_before, self._params(spec, fa.x, tl),
                       omega_after=om)

    def run(self) -> dict:
        """The base fit, then the registered causes' stages (``causes``): every candidate
        variant fitted and scored, each finding reviewed by its cause, the findings of the
        causes' own evidence, their precedence; ranked by score, accepted above ``ACCEPT_SCORE``
        (unless a cause decided it), the verdict the best accepted one."""
        t0 = time.perf_counter()
        d = self.d
        self.fit_base()
        self.params_before.update(wheel_tooth_rms_deg=tooth_rms_deg(self.base_coef, self.orders),
                                  wheel_runout_rel=runout_amplitude(self.base_coef, self.orders))
        res_base = d.trace_all - self.base_om
        spectrum = order_spectrum(res_base)
        self.evidence = signature_text(spectrum, window_energy(res_base, d.cfg))
        findings: list[Finding] = []
        specs = [s for c in REGISTRY if c.specs for s in c.specs(self)]  # in registration order
        for i, spec in enumerate(specs):
            if self.progress is not None:
                self.progress(f"candidate {spec.name} ({i + 1}/{len(specs)})", i / len(specs))
            ts = time.perf_counter()
            spec.x0 = spec.start() if spec.start else spec.x0
            f = self.candidate(spec)
            spec.check(f)
            # one finding per cause: of the variants (the two places a torsion can sit), the one that explains more
            same = next((g for g in findings if g.cause == f.cause), None)
            if same is None:
                findings.append(f)
            elif f.score > same.score:
                findings[findings.index(same)] = f
            self.timings[spec.name] = time.perf_counter() - ts
        for c in REGISTRY:
            for f in (g for g in findings if c.review and g.cause in c.names):
                c.review(self, f, findings)
        findings += [f for c in REGISTRY if c.evidence for f in c.evidence(self)]
        for c in (c for c in REGISTRY if c.precede):
            c.precede(self, findings)
        pressure = self._pressure_evidence(findings) if d.pressure_imep_pa else None
        findings.sort(key=lambda f: f.score, reverse=True)
        for f in findings:
            f.accepted = f.score > ACCEPT_SCORE if f.accepted is None else f.accepted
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
                "noise_rad_s": self.sigma, "residual_rms_base_rad_s": self.rms_before,
                "base_chi2_held_out": self.base_chi2, "effective_points": self.df,
                "base_parameters": self.params_before, "order_spectrum": spectrum,
                "wheel_orders": list(self.orders), "motored_phase_used": d.has_motored,
                "pressure_channel": pressure,
                "model_evaluations": self.model.evaluations, "wall_time_s": time.perf_counter() - t0,
                "timings_s": self.timings, "_residual_base": res_base, "_omega_base": self.base_om,
                "_omega_after": {f.cause: f.omega_after for f in findings if f.omega_after is not None}}

    def _params(self, spec: Spec, x: np.ndarray, tl: float) -> dict:
        p = {k: float(v) for k, v in zip(spec.names, x) if not k.startswith("tooth_")}
        if any(k.startswith("tooth_") for k in spec.names):
            coef = np.asarray(x[2:])
            p["tooth_pattern_rms_rel"] = rms(self.model.tooth_basis @ coef)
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
        cfg, soc = self.d.cfg, self.soc_deg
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

    def _pressure_evidence(self, findings: list[Finding]) -> dict:
        """The pressure channel's signature, where recorded: per-cylinder net IMEP of the
        cycles that burned (model-free), misfiring cycles, the spread between cylinders; and
        for every finding the model's IMEP before and after its extension against it (an
        extension that moves the combustion parameters the right way moves the model IMEP
        towards the measured one)."""
        summ = pressure_channel_summary(self.d.pressure_imep_pa)
        meas = np.array([c["imep_bar"] for c in summ["cylinders"].values()])
        before = self._model_imep_pa(self.params_before)
        cyl_txt = "/".join(f"{v:.2f}" for v in meas)
        summ["imep_model_base_bar"] = None if before is None else float(before.mean() / 1e5)
        summ.update(self._pressure_to_speed_split(self.base.build(self.base_x)))
        for f in findings:
            after = self._model_imep_pa(f.parameters_after)
            txt = (f"; pressure channel: net IMEP {cyl_txt} bar (cylinders, burning cycles; spread "
                   f"{summ['imep_spread_rel'] * 100:.1f} %), {summ['misfiring_cycles']} misfiring cycle(s)")
            if before is not None and after is not None and meas.size == before.size:
                err_b, err_a = rms(before / 1e5 - meas), rms(after / 1e5 - meas)
                txt += f"; model IMEP off by {err_b:.2f} bar rms before, {err_a:.2f} after this extension"
                f.parameters_after.update(pressure_imep_error_before_bar=err_b, pressure_imep_error_after_bar=err_a)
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
        t_gas_sigma = n * rms(sig) * geom.displacement_m3 / (4.0 * math.pi)
        fr_meas = t_gas - float(self.d.load_torque_nm)
        fr_model = float(np.mean(self.model.crank(base_params).friction_torque_nm))
        return {"gas_torque_from_pressure_nm": t_gas, "gas_torque_from_pressure_sigma_nm": t_gas_sigma,
                "cylinders_measured": sorted(per_cyl), "load_torque_measured_nm": float(self.d.load_torque_nm),
                "friction_torque_from_pressure_nm": fr_meas, "friction_torque_model_nm": fr_model,
                "friction_model_error_rel": (fr_model - fr_meas) / fr_meas if fr_meas > 0 else None,
                "text": "friction = gas torque of the measured pressure - measured load torque, against the model's "
                        "friction at the base fit (the mechanical side's error, free of the combustion model)"}

    @contextmanager
    def fired_trace(self, trace: np.ndarray):
        """Within the block the whole fired trace is ``trace`` (a cleaned average)."""
        saved, self.d.trace_all = self.d.trace_all, trace
        try:
            yield
        finally:
            self.d.trace_all = saved

def base_fit_of(data: "DiagnosisInput") -> dict:
    """The base model's fit on ``data`` alone (no candidates): residual RMS, parameters,
    held-out chi2 (in units of this data's own noise) and the noise."""
    d = Diagnoser(data, wheel_mode="chain")
    d.fit_base()
    return {"rms_rad_s": d.rms_before, "residual": data.trace_all - d.base_om, "parameters": d.params_before,
            "chi2_held_out": float(d.base_chi2), "sigma_rad_s": float(d.sigma), "effective_points": float(d.df)}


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
    lambda of all blocks (one measurement operator for the three, ``segment.block_average``),
    each block's level trend removed first (:func:`level_trend_removed`)."""
    blocks = [level_trend_removed(b) for b in blocks]
    all_, lam, _ = block_average(blocks)
    a = block_average(blocks, slice(0, None, 2), lam)[0]
    b = block_average(blocks, slice(1, None, 2), lam)[0]
    return a, b, all_, lam


def diagnose_segments(cfg: EngineConfig, fired_segment, cranking_segment=None, motored_segment=None, *,
                      op: CycleInputs | None = None, wheel_mode: str = "chain", wheel_learned: bool = True,
                      wheel_reference_cr: float | None = None, wheel_free_orders: tuple = (),
                      progress: Callable[[str, float], object] | None = None) -> dict:
    """Diagnosis from analysis segments (``monitor.segment.Segment``); ``progress(stage,
    fraction)`` is called before each candidate."""
    return Diagnoser(diagnosis_input(cfg, fired_segment, cranking_segment, motored_segment, op=op,
                                     wheel_learned=wheel_learned, wheel_reference_cr=wheel_reference_cr,
                                     wheel_free_orders=wheel_free_orders), wheel_mode=wheel_mode,
                     progress=progress).run()


def diagnosis_input(cfg: EngineConfig, fired_segment, cranking_segment=None, motored_segment=None, *,
                    op: CycleInputs | None = None, wheel_learned: bool = True,
                    wheel_reference_cr: float | None = None, wheel_free_orders: tuple = ()) -> DiagnosisInput:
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
                          cycle_block=cb, wheel_learned=wheel_learned, wheel_free_orders=tuple(wheel_free_orders),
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
        data.motored_a, data.motored_b, data.motored_all, data.motored_lambda = _halves(motored_segment.blocks)
        data.motored_op = inputs_from_op(motored_segment.op, cycle_mean_speed_rpm(data.motored_all))
        data.motored_load_torque_nm = motored_segment.op.load_torque_nm
    if cranking_segment is not None and cranking_segment.blocks:
        data.cranking_omega, data.cranking_lambda, _ = cranking_segment.mean_omega()
        data.cranking_op = inputs_from_op(cranking_segment.op, cycle_mean_speed_rpm(data.cranking_omega))
    return data
