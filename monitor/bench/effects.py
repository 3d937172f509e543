"""Bench effects: the extra physics and measurement imperfections a real test bench has.

Every effect is OFF by default (value 0 / unset) and is switched on with a magnitude,
``--effect NAME=VALUE`` on the command line or ``{"NAME": VALUE}`` in Python. The 80 MHz
edge timer always quantises (that is the acquisition itself, not an effect).

Acquisition and wheel
---------------------
``jitter_ns``            [ns rms]  Gaussian timing jitter added to every edge time before latching.
``timer_wrap_s``         [s]       the ``sensor.timer_bits`` timer wraps this long after the session
                                   start (start value 2**bits - s * timer_hz); unset = start at 0.
``tooth_error_deg``      [deg rms] tooth-pitch errors: every physical tooth edge sits at nominal +
                                   N(0, value) (seeded random pattern, fixed for the session, mean removed).
``runout``               [-]       flywheel run-out, eccentricity / sensing radius: angle error
                                   runout * sin(phi - runout_phase_deg) rad, i.e. a 1st-order relative
                                   speed error of amplitude ``runout`` (PHYSICS_REFERENCES.md 15).
``runout_phase_deg``     [deg]     phase of the run-out (crank angle of its maximum angle error + 90).
``lost_edges``           [-]       probability that an edge is not delivered (its counter value is used).

Combustion
----------
``cov_form_factor``      [-]       cycle-to-cycle variation: Wiebe m of every cylinder cycle is
                                   m_base * (1 + value * N(0,1)) (coefficient of variation).
``cov_duration``         [-]       the same for the combustion duration.
``soc_jitter_deg``       [deg rms] the same for the start of combustion (absolute, deg).
``spread_form_factor``   [-]       per-cylinder differences: cylinder k has m_nominal * (1 + value * z_k),
                                   z_k ~ N(0,1) drawn once per session (seeded).
``spread_duration``      [-]       the same for the combustion duration.
``spread_cf_heat``       [-]       the same for the heat-transfer factor CF_alpha_w.
``misfire_probability``  [-]       probability that a fired cylinder cycle does not burn (all cylinders,
                                   or only ``misfire_cylinder`` when that is given).
``misfire_every``        [cycles]  cylinder ``misfire_cylinder`` (default 1) misfires in every N-th
                                   cycle (cycles n with n % N == N - 1), N >= 2.
``misfire_cylinder``     [-]       1-based cylinder number for the two misfire effects.
``cf_heat``              [-]       heat-transfer factor relative to nominal (multiplies CF_alpha_w).
``combustion_efficiency``  [-]     share of the trapped charge that burns, absolute in [0.5, 1]
                                   (replaces the engine file's ``model.combustion_efficiency``).
``compression_ratio_error``      [-] relative compression-ratio error of the engine (all cylinders):
                                   epsilon = epsilon_nominal * (1 + value).
``compression_ratio_error_<k>``  [-] the same for cylinder k only (added to the engine-wide value).

Mechanics
---------
``friction``             [-]       scale of the whole friction torque (all groups).
``friction_<group>``     [-]       scale of one group: ring, skirt, bearing, valvetrain, aux
                                   (multiplies ``friction`` and the engine file's scale).
``crank_stiffness``      [N m/rad] torsional flexibility of the crankshaft between the engine masses
                                   and the flywheel (sensor wheel); unset = rigid.
``crank_damping``        [N m s/rad] its damping (default: 2 % of critical for the two masses it joins).
``shaft_stiffness``      [N m/rad] flexibility of the connecting shaft flywheel - dynamometer; unset = rigid.
``shaft_damping``        [N m s/rad] its damping (default: 2 % of critical).
``load_ripple_nm``       [N m]     dynamometer torque ripple amplitude, A sin(2 pi f t + phase) with
``load_ripple_hz``       [Hz]      its frequency, or
``load_ripple_order``    [-]       its engine order (A sin(order * dyno angle + phase));
``load_ripple_phase_deg`` [deg]    its phase.

Indicating (pressure channel, only with ``pressure=True`` sessions)
-------------------------------------------------------------------
``pressure_offset_pa``     [Pa]    additive sensor offset of every delivered pressure cycle.
``pressure_tdc_error_deg`` [deg]   TDC phase error: the sample labelled angle a holds the true pressure
                                   at a + value.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Iterable, Mapping

from ..errors import MonitorError

FRICTION_GROUPS = ("ring", "skirt", "bearing", "valvetrain", "aux")


class BenchEffectError(MonitorError):
    """An unknown effect name or a value outside what the effect accepts."""


@dataclass(frozen=True)
class EffectSpec:
    name: str
    unit: str
    meaning: str
    kind: str  # "nonneg", "prob", "float", "pos", "int_ge2", "cylinder", "rel", "eta"
    limit: float = math.inf  # upper bound of |value|


_SPECS: tuple[EffectSpec, ...] = (
    EffectSpec("jitter_ns", "ns rms", "Gaussian timing jitter of every edge", "nonneg", 1e6),
    EffectSpec("timer_wrap_s", "s", "edge timer wraps this long after the start", "nonneg", 1e6),
    EffectSpec("tooth_error_deg", "deg rms", "random tooth-pitch (position) errors, seeded", "nonneg", 0.3),
    EffectSpec("runout", "-", "flywheel run-out, eccentricity/sensing radius (1st-order speed error)", "nonneg", 0.01),
    EffectSpec("runout_phase_deg", "deg", "phase of the run-out", "float", 1e4),
    EffectSpec("lost_edges", "-", "probability that an edge is lost", "prob", 0.5),
    EffectSpec("cov_form_factor", "-", "cycle-to-cycle COV of the Wiebe form factor", "nonneg", 0.5),
    EffectSpec("cov_duration", "-", "cycle-to-cycle COV of the combustion duration", "nonneg", 0.5),
    EffectSpec("soc_jitter_deg", "deg rms", "cycle-to-cycle scatter of the start of combustion", "nonneg", 10.0),
    EffectSpec("spread_form_factor", "-", "per-cylinder relative spread of the form factor", "nonneg", 0.5),
    EffectSpec("spread_duration", "-", "per-cylinder relative spread of the duration", "nonneg", 0.5),
    EffectSpec("spread_cf_heat", "-", "per-cylinder relative spread of CF_alpha_w", "nonneg", 0.5),
    EffectSpec("misfire_probability", "-", "probability of a misfire per cylinder cycle", "prob", 1.0),
    EffectSpec("misfire_every", "cycles", "misfire_cylinder misfires every N-th cycle", "int_ge2", 1e9),
    EffectSpec("misfire_cylinder", "-", "cylinder (1-based) of the misfire effects", "cylinder", 64),
    EffectSpec("cf_heat", "-", "heat-transfer factor relative to nominal", "pos", 5.0),
    EffectSpec("combustion_efficiency", "-", "share of the trapped charge that burns", "eta", 1.0),
    EffectSpec("compression_ratio_error", "-", "relative compression-ratio error (all cylinders)", "rel", 0.3),
    EffectSpec("friction", "-", "scale of the whole friction torque", "nonneg", 10.0),
    *(EffectSpec(f"friction_{g}", "-", f"scale of the {g} friction group", "nonneg", 10.0) for g in FRICTION_GROUPS),
    EffectSpec("crank_stiffness", "N m/rad", "crankshaft torsional stiffness engine-flywheel", "pos", 1e9),
    EffectSpec("crank_damping", "N m s/rad", "crankshaft torsional damping", "nonneg", 1e6),
    EffectSpec("shaft_stiffness", "N m/rad", "connecting-shaft stiffness flywheel-dynamometer", "pos", 1e9),
    EffectSpec("shaft_damping", "N m s/rad", "connecting-shaft damping", "nonneg", 1e6),
    EffectSpec("load_ripple_nm", "N m", "dynamometer torque ripple amplitude", "nonneg", 1e4),
    EffectSpec("load_ripple_hz", "Hz", "load ripple frequency", "pos", 1e5),
    EffectSpec("load_ripple_order", "-", "load ripple engine order", "pos", 1e3),
    EffectSpec("load_ripple_phase_deg", "deg", "load ripple phase", "float", 1e4),
    EffectSpec("pressure_offset_pa", "Pa", "pressure sensor offset", "float", 1e7),
    EffectSpec("pressure_tdc_error_deg", "deg", "pressure TDC phase error", "float", 5.0),
)
SPECS: dict[str, EffectSpec] = {s.name: s for s in _SPECS}
_PER_CYL_CR = re.compile(r"^compression_ratio_error_(\d+)$")


def effect_names() -> list[str]:
    """Every valid effect name (``compression_ratio_error_<k>`` for cylinder k included as a pattern)."""
    return [s.name for s in _SPECS] + ["compression_ratio_error_<k>"]


def effects_help() -> str:
    """One line per effect: name, unit, meaning (for ``monitor bench --help``)."""
    lines = []
    for s in _SPECS:
        lines.append(f"  {s.name:<24} [{s.unit}] {s.meaning}")
    lines.append(f"  {'compression_ratio_error_<k>':<24} [-] relative compression-ratio error of cylinder k")
    return "\n".join(lines)


def _spec_for(name: str) -> EffectSpec:
    s = SPECS.get(name)
    if s is not None:
        return s
    if _PER_CYL_CR.match(name):
        return EffectSpec(name, "-", "per-cylinder compression-ratio error", "rel", 0.3)
    raise BenchEffectError(f"unknown effect {name!r}; valid effects: {', '.join(effect_names())}")


def _check_value(spec: EffectSpec, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BenchEffectError(f"effect {spec.name!r} needs a number [{spec.unit}], got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise BenchEffectError(f"effect {spec.name!r} must be finite, got {value!r}")
    k = spec.kind
    if k == "nonneg" and not 0.0 <= v <= spec.limit:
        raise BenchEffectError(f"effect {spec.name!r} [{spec.unit}] must be in [0, {spec.limit:g}], got {v:g}")
    if k == "pos" and not 0.0 < v <= spec.limit:
        raise BenchEffectError(f"effect {spec.name!r} [{spec.unit}] must be > 0 and <= {spec.limit:g}, got {v:g}")
    if k == "eta" and not 0.5 <= v <= spec.limit:
        raise BenchEffectError(f"effect {spec.name!r} is a share of the charge in [0.5, {spec.limit:g}], got {v:g}")
    if k == "prob" and not 0.0 <= v <= spec.limit:
        raise BenchEffectError(f"effect {spec.name!r} is a probability in [0, {spec.limit:g}], got {v:g}")
    if k in ("float", "rel") and not abs(v) <= spec.limit:
        raise BenchEffectError(f"effect {spec.name!r} [{spec.unit}] must be within +-{spec.limit:g}, got {v:g}")
    if k == "int_ge2" and (v != round(v) or v < 2 or v > spec.limit):
        raise BenchEffectError(f"effect {spec.name!r} must be an integer >= 2 (cycles), got {value!r}")
    if k == "cylinder" and (v != round(v) or v < 1 or v > spec.limit):
        raise BenchEffectError(f"effect {spec.name!r} must be a 1-based cylinder number, got {value!r}")
    return v


def parse_effect(text: str) -> tuple[str, float]:
    """``"NAME=VALUE"`` -> (name, value), validated."""
    if not isinstance(text, str) or "=" not in text:
        raise BenchEffectError(f"an effect is given as NAME=VALUE, got {text!r}; valid effects: "
                               f"{', '.join(effect_names())}")
    name, _, raw = text.partition("=")
    name = name.strip()
    spec = _spec_for(name)
    try:
        value = float(raw.strip())
    except ValueError:
        raise BenchEffectError(f"effect {name!r} needs a number [{spec.unit}], got {raw.strip()!r}") from None
    return name, _check_value(spec, value)


@dataclass(frozen=True)
class Effects:
    """A validated set of effects (name -> value); names not given are off."""

    values: tuple[tuple[str, float], ...] = ()

    @classmethod
    def from_any(cls, effects: "Effects | Mapping[str, float] | Iterable[str] | None") -> "Effects":
        if effects is None:
            return cls()
        if isinstance(effects, Effects):
            return effects
        items: dict[str, float] = {}
        if isinstance(effects, Mapping):
            for name, value in effects.items():
                if not isinstance(name, str):
                    raise BenchEffectError(f"effect names are strings, got {name!r}")
                items[name] = _check_value(_spec_for(name), value)
        else:
            for text in effects:
                name, value = parse_effect(text)
                items[name] = value
        eff = cls(tuple(sorted(items.items())))
        eff._check_combinations()
        return eff

    def as_dict(self) -> dict[str, float]:
        return dict(self.values)

    def get(self, name: str, default: float | None = None) -> float | None:
        _spec_for(name)
        for k, v in self.values:
            if k == name:
                return v
        return default

    def __contains__(self, name: str) -> bool:
        return any(k == name for k, _ in self.values)

    def _check_combinations(self) -> None:
        d = self.as_dict()
        if d.get("load_ripple_nm", 0.0) > 0:
            has_hz, has_order = "load_ripple_hz" in d, "load_ripple_order" in d
            if has_hz == has_order:
                raise BenchEffectError("load_ripple_nm needs exactly one of load_ripple_hz (Hz) and "
                                       "load_ripple_order (engine order)")
        for link in ("crank", "shaft"):
            if f"{link}_damping" in d and f"{link}_stiffness" not in d:
                raise BenchEffectError(f"{link}_damping given without {link}_stiffness (a rigid link has no damping)")
        if "misfire_cylinder" in d and "misfire_every" not in d and "misfire_probability" not in d:
            raise BenchEffectError("misfire_cylinder given without misfire_every or misfire_probability")

    def check_engine(self, n_cylinders: int) -> None:
        """Cylinder numbers within the engine."""
        for k, _ in self.values:
            m = _PER_CYL_CR.match(k)
            if m and not 1 <= int(m.group(1)) <= n_cylinders:
                raise BenchEffectError(f"effect {k!r}: the engine has cylinders 1..{n_cylinders}")
        c = self.get("misfire_cylinder")
        if c is not None and not 1 <= int(c) <= n_cylinders:
            raise BenchEffectError(f"misfire_cylinder={int(c)}: the engine has cylinders 1..{n_cylinders}")

    # ---- derived values ---------------------------------------------------------------
    def friction_factor(self, group: str) -> float:
        return float(self.get("friction", 1.0)) * float(self.get(f"friction_{group}", 1.0))

    def compression_ratio_factor(self, cylinder: int) -> float:
        return 1.0 + float(self.get("compression_ratio_error", 0.0)) \
            + float(self.get(f"compression_ratio_error_{cylinder}", 0.0))

    @property
    def any_compression_ratio_error(self) -> bool:
        return any(k.startswith("compression_ratio_error") for k, _ in self.values)
