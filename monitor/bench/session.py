"""Bench sessions: a sequence of phases (cranking, motored, fired operating points) and the
per-cycle set-point schedule with smooth transitions between them.

A phase holds its set point for ``cycles`` engine cycles (720 deg) after a transition of
``ramp_cycles`` cycles from the previous phase's set point. During the transition the
speed and the intake pressure move linearly, cycle by cycle, from the old to the new
value (the last ramp cycle is at the new value); mode, ignition, lambda and the
combustion parameters are those of the new phase from its first ramp cycle on (the
ignition is switched on or off at the start of the transition). The first phase has no
transition.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import MonitorError

MODES = ("fired", "motored", "cranking")


class SessionError(MonitorError):
    """A session or phase the bench cannot run (what and why in the message)."""


@dataclass(frozen=True)
class Phase:
    """One bench phase; SI units (``intake_pressure_pa``) and the project's names.

    ``form_factor`` / ``duration_deg`` None: the cycle model's correlations (Bonatesta,
    Lindstrom) at the set point. ``ignition_deg_btdc`` and ``lambda_`` are ignored for
    motored and cranking phases (no combustion).
    """

    mode: str
    speed_rpm: float
    cycles: int
    intake_pressure_pa: float = 1.0e5
    intake_temperature_k: float = 305.0
    ignition_deg_btdc: float = 30.0
    lambda_: float = 1.0
    form_factor: float | None = None
    duration_deg: float | None = None
    cf_heat: float = 1.0
    ramp_cycles: int = 4

    def validate(self, index: int = 0) -> None:
        where = f"phase {index} ({self.mode})"
        if self.mode not in MODES:
            raise SessionError(f"phase {index}: mode must be one of {MODES}, got {self.mode!r}")
        for name in ("speed_rpm", "intake_pressure_pa", "intake_temperature_k", "ignition_deg_btdc", "lambda_",
                     "cf_heat"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise SessionError(f"{where}: {name} must be a finite number, got {v!r}")
        if not 50.0 <= self.speed_rpm <= 10000.0:
            raise SessionError(f"{where}: speed_rpm must be in [50, 10000], got {self.speed_rpm}")
        if not 1e4 <= self.intake_pressure_pa <= 4e5:
            raise SessionError(f"{where}: intake_pressure_pa must be in [1e4, 4e5] Pa, got {self.intake_pressure_pa}")
        if self.mode == "fired" and not 0.7 <= self.lambda_ <= 1.5:
            raise SessionError(f"{where}: lambda must be in [0.7, 1.5], got {self.lambda_}")
        if not 0.0 < self.cf_heat <= 10.0:
            raise SessionError(f"{where}: cf_heat must be in (0, 10], got {self.cf_heat}")
        for name in ("cycles", "ramp_cycles"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "cycles" else 0):
                raise SessionError(f"{where}: {name} must be an integer >= {1 if name == 'cycles' else 0}, got {v!r}")
        if self.form_factor is not None and not 0.0 < self.form_factor < 15.0:
            raise SessionError(f"{where}: form_factor must be in (0, 15), got {self.form_factor}")
        if self.duration_deg is not None and not 5.0 <= self.duration_deg <= 200.0:
            raise SessionError(f"{where}: duration_deg must be in [5, 200], got {self.duration_deg}")

    @property
    def fired(self) -> bool:
        return self.mode == "fired"


@dataclass(frozen=True)
class SessionSpec:
    """A bench session: phases in order, and what to publish.

    ``pressure``: publish ``/cylinder/<k>/pressure`` per cycle (window -360..359 deg ATDC,
    1 deg). ``truth_omega``: publish the true sensor speed of every cycle on
    ``/truth/omega`` (720 values per cycle). ``batch_edges``: edges per ``/crank/edges``
    batch (None: one revolution's teeth). ``friction_model``: "detailed" or "none".
    """

    phases: tuple[Phase, ...]
    coolant_temperature_k: float = 363.15
    pressure: bool = False
    truth_omega: bool = True
    batch_edges: int | None = None
    friction_model: str = "detailed"

    def validate(self) -> None:
        if not isinstance(self.phases, tuple) or not self.phases:
            raise SessionError("a session needs at least one phase (a tuple of Phase)")
        for i, ph in enumerate(self.phases):
            if not isinstance(ph, Phase):
                raise SessionError(f"phase {i}: expected a Phase, got {type(ph).__name__}")
            ph.validate(i)
        if self.friction_model not in ("detailed", "none"):
            raise SessionError(f"friction_model must be 'detailed' or 'none', got {self.friction_model!r}")
        if self.batch_edges is not None and (isinstance(self.batch_edges, bool) or not isinstance(self.batch_edges, int)
                                             or self.batch_edges < 1):
            raise SessionError(f"batch_edges must be an integer >= 1 or None, got {self.batch_edges!r}")

    @property
    def total_cycles(self) -> int:
        return sum(p.cycles + (p.ramp_cycles if i else 0) for i, p in enumerate(self.phases))


@dataclass(frozen=True)
class SetPoint:
    """The set point of one engine cycle."""

    phase: int
    mode: str
    speed_rpm: float
    intake_pressure_pa: float
    intake_temperature_k: float
    ignition_deg_btdc: float
    lambda_: float
    form_factor: float | None
    duration_deg: float | None
    cf_heat: float
    ramp: bool  # a transition cycle

    @property
    def fired(self) -> bool:
        return self.mode == "fired"


@dataclass(frozen=True)
class Schedule:
    """Per-cycle set points of a session; ``phase_start[i]``: first cycle of phase i (its ramp)."""

    cycles: tuple[SetPoint, ...]
    phase_start: tuple[int, ...]
    phase_steady_start: tuple[int, ...] = field(default=())

    def __len__(self) -> int:
        return len(self.cycles)

    def at(self, n: int) -> SetPoint:
        """Set point of cycle n, clamped to the session (cycles before 0 / after the end)."""
        return self.cycles[min(max(n, 0), len(self.cycles) - 1)]


def build_schedule(spec: SessionSpec) -> Schedule:
    spec.validate()
    out: list[SetPoint] = []
    starts, steady = [], []
    prev: Phase | None = None
    for i, ph in enumerate(spec.phases):
        starts.append(len(out))
        ramp = ph.ramp_cycles if prev is not None else 0
        for j in range(ramp):
            f = (j + 1) / ramp
            out.append(SetPoint(i, ph.mode, prev.speed_rpm + f * (ph.speed_rpm - prev.speed_rpm),
                                prev.intake_pressure_pa + f * (ph.intake_pressure_pa - prev.intake_pressure_pa),
                                prev.intake_temperature_k + f * (ph.intake_temperature_k - prev.intake_temperature_k),
                                ph.ignition_deg_btdc, ph.lambda_, ph.form_factor, ph.duration_deg, ph.cf_heat,
                                j < ramp - 1))
        steady.append(len(out))
        for _ in range(ph.cycles):
            out.append(SetPoint(i, ph.mode, float(ph.speed_rpm), float(ph.intake_pressure_pa),
                                float(ph.intake_temperature_k), float(ph.ignition_deg_btdc), float(ph.lambda_),
                                ph.form_factor, ph.duration_deg, float(ph.cf_heat), False))
        prev = ph
    return Schedule(tuple(out), tuple(starts), tuple(steady))


def cycles_for_seconds(seconds: float, speed_rpm: float) -> int:
    """Engine cycles (720 deg) in ``seconds`` at ``speed_rpm`` (at least 1)."""
    if not (math.isfinite(seconds) and seconds > 0):
        raise SessionError(f"seconds must be > 0, got {seconds!r}")
    if not (math.isfinite(speed_rpm) and speed_rpm > 0):
        raise SessionError(f"speed_rpm must be a finite number > 0, got {speed_rpm!r}")
    return max(1, int(round(seconds * speed_rpm / 120.0)))


def standard_session(*, fired: list[tuple[float, float]] | None = None, seconds: float = 2.0,
                     cranking_rpm: float | None = 250.0, cranking_cycles: int = 3,
                     motored_rpm: float | None = None, motored_seconds: float = 2.0,
                     ignition_deg_btdc: float = 30.0, lambda_: float = 1.0, ramp_cycles: int = 4,
                     pressure: bool = False, truth_omega: bool = True) -> SessionSpec:
    """Cranking (optional) -> motored (optional) -> fired phases.

    ``fired``: list of (speed_rpm, intake_pressure_pa) operating points, each held for
    ``seconds`` of engine time (default one point, 3000 rpm, 1 bar = WOT).
    """
    phases: list[Phase] = []
    if cranking_rpm:
        phases.append(Phase("cranking", float(cranking_rpm), int(cranking_cycles), ramp_cycles=ramp_cycles))
    if motored_rpm:
        phases.append(Phase("motored", float(motored_rpm), cycles_for_seconds(motored_seconds, motored_rpm),
                            ramp_cycles=ramp_cycles))
    for speed, p_in in (fired if fired is not None else [(3000.0, 1.0e5)]):
        phases.append(Phase("fired", float(speed), cycles_for_seconds(seconds, speed), intake_pressure_pa=float(p_in),
                            ignition_deg_btdc=ignition_deg_btdc, lambda_=lambda_, ramp_cycles=ramp_cycles))
    return SessionSpec(tuple(phases), pressure=pressure, truth_omega=truth_omega)
