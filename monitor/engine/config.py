"""Engine description: load an engine TOML into typed dataclasses, with validation.

The shape is the one of ``engines/m202.toml`` (tables ``engine``, ``valves``, ``masses``,
``inertia``, ``wheel``, ``sensor``, ``fuel``, ``walls``), plus two optional tables with
documented defaults: ``friction`` (oil and friction-geometry data the engine file does
not give) and ``model`` (sub-model constants). Every field keeps the key name of the
file, units in the name; SI views (``bore_m`` ...) are properties.

Bad input raises :class:`EngineConfigError` naming the key path (``engine.conrod_mm``)
and the reason: unknown key, wrong type, missing required key, or a non-physical value.
Values that size memory or work (teeth, cylinders, timer frequency and width, ...) have
plausibility bounds (:data:`SIZING_BOUNDS`), checked before any other physics.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, get_args, get_origin
from ..errors import MonitorError

log = logging.getLogger(__name__)

DEFAULT_ENGINE_NAME = "m202.toml"


class EngineConfigError(MonitorError):
    """A bad engine description; ``path`` is the dotted key path of the offending value."""

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


@dataclass(frozen=True)
class EngineTable:
    """The ``[engine]`` table: cylinders, geometry [mm], compression ratio, firing order.

    Firing TDC angles in crank degrees (0 = cylinder 1); SI views as properties.
    """

    name: str = "unnamed engine"
    cylinders: int = 4
    bore_mm: float = 80.5
    stroke_mm: float = 67.4
    conrod_mm: float = 125.0
    compression_ratio: float = 9.2
    firing_order: tuple[int, ...] = (1, 3, 4, 2)
    firing_tdc_deg: tuple[float, ...] = (0.0, 540.0, 180.0, 360.0)
    max_power_kw: float = 0.0
    wrist_pin_offset_mm: float = 0.0

    @property
    def bore_m(self) -> float:
        """Cylinder bore, in metres."""
        return self.bore_mm * 1e-3

    @property
    def stroke_m(self) -> float:
        """Stroke, in metres."""
        return self.stroke_mm * 1e-3

    @property
    def crank_radius_m(self) -> float:
        """Crank radius (half the stroke), in metres."""
        return 0.5 * self.stroke_mm * 1e-3

    @property
    def conrod_m(self) -> float:
        """Connecting-rod length (big-end to small-end centres), in metres."""
        return self.conrod_mm * 1e-3

    @property
    def piston_area_m2(self) -> float:
        """Piston crown area pi B^2 / 4, in square metres."""
        return math.pi * 0.25 * self.bore_m**2

    @property
    def displacement_m3(self) -> float:
        """Swept volume of one cylinder, in cubic metres."""
        return self.piston_area_m2 * self.stroke_m

    @property
    def clearance_volume_m3(self) -> float:
        """Clearance volume V_h / (compression ratio - 1), in cubic metres."""
        return self.displacement_m3 / (self.compression_ratio - 1.0)


@dataclass(frozen=True)
class ValvesTable:
    """The ``[valves]`` table: valves per cylinder, diameters and maximum lifts [mm], timing.

    Event angles in degrees of the cylinder's own cycle (0 = its firing TDC).
    """

    intake_per_cylinder: int = 1
    exhaust_per_cylinder: int = 1
    intake_diameter_mm: float = 36.0
    exhaust_diameter_mm: float = 31.0
    intake_max_lift_mm: float = 9.0
    exhaust_max_lift_mm: float = 8.5
    intake_open_deg: float = 348.0
    intake_close_deg: float = 592.0
    exhaust_open_deg: float = 128.0
    exhaust_close_deg: float = 372.0


@dataclass(frozen=True)
class MassesTable:
    """The ``[masses]`` table: piston (with pin and rings) and conrod masses [kg].

    Also the conrod's centre of gravity from the big-end centre [mm] and its moment of
    inertia about that centre of gravity [kg m^2].
    """

    piston_kg: float = 0.42
    conrod_kg: float = 0.58
    conrod_cg_from_big_end_mm: float = 38.0
    conrod_inertia_kgm2: float = 1.9e-3


@dataclass(frozen=True)
class InertiaTable:
    """The ``[inertia]`` table: crankshaft, flywheel, shaft and dynamometer inertias [kg m^2]."""

    crankshaft: float = 0.018
    flywheel: float = 0.095
    shaft: float = 0.004
    dynamometer: float = 0.160

    @property
    def rotating_total_kgm2(self) -> float:
        """Crankshaft + flywheel + shaft + dynamometer inertia, in kilogram square metres."""
        return self.crankshaft + self.flywheel + self.shaft + self.dynamometer


@dataclass(frozen=True)
class WheelTable:
    """``unreliable_intervals_after_gap`` / ``_before_gap``: tooth intervals right after /
    before the missing-tooth gap whose times the signal chain must not trust (a weak or
    shifted pulse next to the gap). Their edges (teeth 0..after-1 and the last ``before``
    teeth of the revolution) are left out of the 1-deg reconstruction, which bridges the
    hole from the trusted edges on either side; the measurement operator does the same on
    a model trace. 0 (default): every edge is used."""

    teeth: int = 60
    missing: int = 2
    first_tooth_to_tdc1_deg: float = 90.0
    cam_sensor: bool = True
    unreliable_intervals_after_gap: int = 0
    unreliable_intervals_before_gap: int = 0


@dataclass(frozen=True)
class SensorTable:
    """The ``[sensor]`` table: timer frequency [Hz] and counter width [bits] of the tooth times."""

    timer_hz: float = 80_000_000
    timer_bits: int = 32


@dataclass(frozen=True)
class FuelTable:
    """The ``[fuel]`` table: name, formula (atoms per molecule), heating value, AFR, ethanol share.

    The cycle model takes the lower heating value and the stoichiometric air/fuel ratio from
    the NASA-9 surrogate of the formula (:mod:`monitor.engine.thermo`); the file's two values
    (J/kg and kg/kg) are validated only.
    """

    name: str = "gasoline (iso-octane surrogate)"
    formula: dict[str, float] = field(default_factory=lambda: {"C": 8.0, "H": 18.0})
    lower_heating_value: float = 44.0e6
    stoich_air_fuel_ratio: float = 15.05
    ethanol_volume_fraction: float = 0.0


@dataclass(frozen=True)
class WallsTable:
    """The ``[walls]`` table: piston, liner and head wall temperatures [degC]; kelvin views."""

    piston_c: float = 250.0
    liner_c: float = 130.0
    head_c: float = 180.0

    @property
    def piston_k(self) -> float:
        """Piston wall temperature, in kelvin."""
        return self.piston_c + 273.15

    @property
    def liner_k(self) -> float:
        """Liner wall temperature, in kelvin."""
        return self.liner_c + 273.15

    @property
    def head_k(self) -> float:
        """Cylinder-head wall temperature, in kelvin."""
        return self.head_c + 273.15


@dataclass(frozen=True)
class FrictionTable:
    """Friction geometry and oil data not in the engine file (documented assumed defaults).

    Every group has a scale factor (``*_scale``) that a fit may free.
    Defaults are plausible figures for a 1.6 l passenger-car SI engine; see
    ``monitor/dynamics/friction.py`` for the model of each group and where each
    default comes from. None of these values was measured on the reference engine.
    """

    oil_temperature_c: float = 90.0
    # Vogel viscosity mu = A exp(B / (T_c + C)), SAE 10W-40 like (assumed)
    vogel_a_pa_s: float = 6.9e-5
    vogel_b_c: float = 1000.0
    vogel_c_c: float = 95.0
    # oil film at the ring/skirt-liner contacts runs hotter than the sump oil by this much
    piston_oil_temperature_rise_c: float = 20.0
    # piston rings: ring 1 = top compression ring (full gas load behind it), rings
    # 2 .. ring_count-1 = further compression rings (a fraction of the gas load),
    # the last ring (when ring_count >= 2) = oil control ring (no gas load)
    ring_count: int = 3
    ring_width_mm: float = 1.2
    ring_tension_n: float = 15.0
    second_ring_gas_fraction: float = 0.25
    oil_ring_width_mm: float = 0.5          # contact width of both rails together
    oil_ring_tension_n: float = 30.0
    # Stribeck-type ring friction f = C_h sqrt(S) + f_b exp(-S / S_t), S = mu U / (p w)
    # C_h = 8: flooded parabolic-ring theory gives order 1; set so that the ring pack takes
    # ~0.35 bar (about a third of FMEP) at 3000 rpm WOT, as in published SI breakdowns
    ring_hydro_coeff: float = 8.0
    ring_boundary_coeff: float = 0.1
    ring_transition_duty: float = 2.0e-5
    # piston skirt (two thrust faces of skirt_arc_deg each)
    skirt_length_mm: float = 30.0
    skirt_clearance_um: float = 12.0       # hot running clearance per side
    skirt_arc_deg: float = 60.0
    skirt_boundary_coeff: float = 0.05
    skirt_mixed_film_um: float = 3.0
    # journal bearings (mains per cylinder + 1, one big end per cylinder)
    main_bearings: int = 5
    main_diameter_mm: float = 50.0
    main_length_mm: float = 18.0
    main_clearance_um: float = 30.0
    bigend_diameter_mm: float = 42.0
    bigend_length_mm: float = 16.0
    bigend_clearance_um: float = 30.0
    bearing_boundary_coeff: float = 0.05
    bearing_mixed_film_um: float = 1.0
    # fraction of the rotating conrod mass balanced by counterweights at each throw
    counterweight_fraction: float = 0.5
    # valve train (cam-tappet, flat follower)
    cam_base_radius_mm: float = 16.0
    cam_width_mm: float = 12.0
    valve_spring_preload_n: float = 250.0
    valve_spring_rate_n_mm: float = 25.0
    valvetrain_mass_g: float = 100.0        # moving mass per valve (valve, retainer, bucket, 1/3 spring)
    cam_boundary_coeff: float = 0.08
    cam_roughness_um: float = 0.3           # composite rms roughness of cam and tappet
    oil_pressure_viscosity_per_gpa: float = 20.0
    oil_eyring_stress_mpa: float = 5.0
    # auxiliaries (oil/water pump, alternator): T = a + b * omega
    aux_torque_nm: float = 1.5
    aux_torque_per_rad_s: float = 0.004
    # mean-value alternative (Chen-Flynn): FMEP = A + B p_max + C c_m + D c_m^2 [bar]
    chen_flynn_a_bar: float = 0.4
    chen_flynn_b: float = 0.005
    chen_flynn_c_bar_s_m: float = 0.09
    chen_flynn_d_bar_s2_m2: float = 0.0009
    # group scale factors (free in fits)
    ring_scale: float = 1.0
    skirt_scale: float = 1.0
    bearing_scale: float = 1.0
    valvetrain_scale: float = 1.0
    aux_scale: float = 1.0


@dataclass(frozen=True)
class ModelTable:
    """Sub-model constants with documented defaults (see docs in each engine module)."""

    wiebe_a: float = 6.908
    bonatesta_residual_coeff: float = 1.28
    chang_scale: float = 3.4
    ignition_delay_deg: float = 8.0
    # fraction of the trapped charge that burns (Heywood 1988, sec. 3.5: 0.95-0.98 for lean to
    # stoichiometric SI engines); 1 = complete combustion, the bench's truth
    combustion_efficiency: float = 1.0
    # closed-part heat transfer: "chang" (the seed paper's eq. 14, Chang et al. 2004) or
    # "woschni" (Woschni 1967, with its combustion term); the gas exchange uses Woschni
    closed_heat_transfer: str = "chang"
    crevice_volume_fraction: float = 0.015
    ring_gap_area_mm2: float = 0.08
    intake_discharge_coeff_max: float = 0.7
    exhaust_discharge_coeff_max: float = 0.7
    exhaust_pressure_pa: float = 105_000.0
    exhaust_temperature_k: float = 900.0


@dataclass(frozen=True)
class EngineConfig:
    """A whole engine description: one validated dataclass per table, SI views as properties."""

    engine: EngineTable = field(default_factory=EngineTable)
    valves: ValvesTable = field(default_factory=ValvesTable)
    masses: MassesTable = field(default_factory=MassesTable)
    inertia: InertiaTable = field(default_factory=InertiaTable)
    wheel: WheelTable = field(default_factory=WheelTable)
    sensor: SensorTable = field(default_factory=SensorTable)
    fuel: FuelTable = field(default_factory=FuelTable)
    walls: WallsTable = field(default_factory=WallsTable)
    friction: FrictionTable = field(default_factory=FrictionTable)
    model: ModelTable = field(default_factory=ModelTable)
    source: str = "<defaults>"

    def replace(self, **tables: Any) -> "EngineConfig":
        """A copy with some fields of some tables changed: ``cfg.replace(engine={"compression_ratio": 9.0})``.

        Parameters
        ----------
        **tables : dict
            Table name to {key: new value}; keys and units as in the engine file.

        Returns
        -------
        EngineConfig
            The validated copy.

        Raises
        ------
        EngineConfigError
            For an unknown table or key, or a non-physical result.
        """
        changes = {}
        for tname, values in tables.items():
            if tname not in _TABLES:
                raise EngineConfigError(tname, "unknown table")
            current = getattr(self, tname)
            merged = {f.name: getattr(current, f.name) for f in fields(current)}
            for k in values:
                if k not in merged:
                    raise EngineConfigError(f"{tname}.{k}", "unknown key")
            merged.update(values)
            changes[tname] = _build_table(tname, _TABLES[tname], merged, strict_types=False)
        cfg = dataclasses.replace(self, **changes)
        _check_physics(cfg)
        return cfg

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The engine tables as plain JSON-able dicts (the `/engine/config` payload).

        Returns
        -------
        dict of str to dict
            Table name to {key: value}, keys and units as in the engine file.
        """
        out: dict[str, dict[str, Any]] = {}
        for tname in _TABLES:
            t = getattr(self, tname)
            d = {}
            for f in fields(t):
                v = getattr(t, f.name)
                d[f.name] = list(v) if isinstance(v, tuple) else (dict(v) if isinstance(v, dict) else v)
            out[tname] = d
        return out


_TABLES: dict[str, type] = {
    "engine": EngineTable,
    "valves": ValvesTable,
    "masses": MassesTable,
    "inertia": InertiaTable,
    "wheel": WheelTable,
    "sensor": SensorTable,
    "fuel": FuelTable,
    "walls": WallsTable,
    "friction": FrictionTable,
    "model": ModelTable,
}


def _coerce(path: str, annotation: Any, value: Any, strict_types: bool) -> Any:
    origin = get_origin(annotation)
    if annotation is bool:
        if not isinstance(value, bool):
            raise EngineConfigError(path, f"expected true/false, got {type(value).__name__} {value!r}")
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if not strict_types and isinstance(value, float) and value.is_integer():
                return int(value)
            raise EngineConfigError(path, f"expected an integer, got {type(value).__name__} {value!r}")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise EngineConfigError(path, f"expected a number, got {type(value).__name__} {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise EngineConfigError(path, f"expected a finite number, got {value!r}")
        return v
    if annotation is str:
        if not isinstance(value, str):
            raise EngineConfigError(path, f"expected a string, got {type(value).__name__} {value!r}")
        return value
    if origin is tuple:
        (elem, _ellipsis) = get_args(annotation)
        if not isinstance(value, (list, tuple)):
            raise EngineConfigError(path, f"expected a list, got {type(value).__name__} {value!r}")
        return tuple(_coerce(f"{path}[{i}]", elem, v, strict_types) for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise EngineConfigError(path, f"expected a table, got {type(value).__name__} {value!r}")
        _k, vt = get_args(annotation)
        return {str(k): _coerce(f"{path}.{k}", vt, v, strict_types) for k, v in value.items()}
    raise EngineConfigError(path, f"unsupported field type {annotation!r}")  # pragma: no cover


def _build_table(tname: str, cls: type, raw: dict[str, Any], strict_types: bool = True) -> Any:
    if not isinstance(raw, dict):
        raise EngineConfigError(tname, f"expected a table, got {type(raw).__name__}")
    known = {f.name: f for f in fields(cls)}
    hints = {f.name: f.type for f in fields(cls)}
    # resolve string annotations (from __future__ annotations)
    import typing

    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in raw.items():
        if key not in known:
            raise EngineConfigError(f"{tname}.{key}", f"unknown key (known: {', '.join(sorted(known))})")
        kwargs[key] = _coerce(f"{tname}.{key}", hints[key], value, strict_types)
    return cls(**kwargs)


def _positive(path: str, value: float) -> None:
    if not value > 0:
        raise EngineConfigError(path, f"must be > 0, got {value!r}")


#: Plausibility bounds on the values that size memory or work (arrays per tooth, per
#: cylinder, per ring, ...): ``key: (low, high, reason)``, both ends inclusive. A value
#: outside is refused with the key, the bound and the reason, before anything is allocated.
SIZING_BOUNDS: dict[str, tuple[float, float, str]] = {
    "engine.cylinders": (1, 24, "per-cylinder models and arrays; no reciprocating engine has more than 24"),
    "valves.intake_per_cylinder": (1, 6, "a cylinder head holds at most a few valves"),
    "valves.exhaust_per_cylinder": (1, 6, "a cylinder head holds at most a few valves"),
    "wheel.teeth": (4, 720, "per-tooth arrays and work; a crank wheel has at most one tooth per half degree"),
    "sensor.timer_hz": (1.0e3, 1.0e12, "below 1 kHz a tooth is not resolved; no edge timer runs above 1 THz"),
    "sensor.timer_bits": (8, 62, "edge timers are 8..64-bit counters; ticks are unwrapped in signed 64-bit "
                          "integers, which leaves 62 bits with headroom for the difference of two readings"),
    "friction.ring_count": (1, 10, "work per ring and step; a piston carries a few rings"),
    "friction.main_bearings": (1, 25, "work per bearing; at most one more main bearing than cylinders"),
}

#: slowest crank speed the monitor handles [rpm]: the timer must not wrap within one
#: tooth gap (the missing-tooth gap included) at this speed
SLOWEST_RPM = 50.0


def _check_bound(path: str, value: float) -> None:
    low, high, reason = SIZING_BOUNDS[path]
    ok = low <= value <= high if isinstance(value, int) else (math.isfinite(value) and low <= value <= high)
    if not ok:
        shown = repr(value) if len(repr(value)) <= 24 else f"{repr(value)[:12]}...({len(repr(value))} digits)"
        raise EngineConfigError(path, f"must be in {low:g}..{high:g}, got {shown} ({reason})")


def _check_sizing(cfg: EngineConfig) -> None:
    for path in SIZING_BOUNDS:
        tname, key = path.split(".")
        _check_bound(path, getattr(getattr(cfg, tname), key))
    w, s = cfg.wheel, cfg.sensor
    if not 0 <= w.missing < w.teeth // 2:
        raise EngineConfigError("wheel.missing", f"must be in 0..teeth/2 - 1 (0..{w.teeth // 2 - 1}), got {w.missing}")
    na, nb = w.unreliable_intervals_after_gap, w.unreliable_intervals_before_gap
    for key, n in (("unreliable_intervals_after_gap", na), ("unreliable_intervals_before_gap", nb)):
        if n < 0:
            raise EngineConfigError(f"wheel.{key}", f"must be >= 0 (tooth intervals next to the gap), got {n}")
    if (na or nb) and w.missing < 1:
        raise EngineConfigError("wheel.unreliable_intervals_after_gap" if na else "wheel.unreliable_intervals_before_gap",
                                "needs a missing-tooth gap (wheel.missing >= 1)")
    if na + nb > 2 * (w.missing + 1):
        raise EngineConfigError(
            "wheel.unreliable_intervals_after_gap",
            f"unreliable_intervals_after_gap + unreliable_intervals_before_gap = {na} + {nb} must be at most "
            f"2 (missing + 1) = {2 * (w.missing + 1)}: the hole the chain bridges at the gap may be at most "
            "three times the gap")
    gap_s = (w.missing + 1) / w.teeth * 60.0 / SLOWEST_RPM
    wrap_s = 2.0**s.timer_bits / s.timer_hz
    if wrap_s <= gap_s:
        raise EngineConfigError(
            "sensor.timer_bits",
            f"a {s.timer_bits}-bit timer at {s.timer_hz:g} Hz wraps every {wrap_s:.3g} s, within one tooth gap "
            f"({gap_s:.3g} s at {SLOWEST_RPM:g} rpm): the edge times could not be unwrapped")


def _check_physics(cfg: EngineConfig) -> None:
    _check_sizing(cfg)
    e = cfg.engine
    for key in ("bore_mm", "stroke_mm", "conrod_mm"):
        _positive(f"engine.{key}", getattr(e, key))
    if e.conrod_mm <= 0.5 * e.stroke_mm:
        raise EngineConfigError(
            "engine.conrod_mm",
            f"conrod ({e.conrod_mm} mm) must be longer than the crank radius ({0.5 * e.stroke_mm} mm)",
        )
    if not e.compression_ratio > 1.0:
        raise EngineConfigError("engine.compression_ratio", f"must be > 1, got {e.compression_ratio}")
    if e.compression_ratio > 30:
        raise EngineConfigError("engine.compression_ratio", f"{e.compression_ratio} is not plausible (> 30)")
    if len(e.firing_tdc_deg) != e.cylinders:
        raise EngineConfigError(
            "engine.firing_tdc_deg", f"needs one angle per cylinder ({e.cylinders}), got {len(e.firing_tdc_deg)}"
        )
    if sorted(e.firing_order) != list(range(1, e.cylinders + 1)):
        raise EngineConfigError(
            "engine.firing_order", f"must be a permutation of 1..{e.cylinders}, got {list(e.firing_order)}"
        )
    for i, a in enumerate(e.firing_tdc_deg):
        if not 0.0 <= a < 720.0:
            raise EngineConfigError(f"engine.firing_tdc_deg[{i}]", f"must be in [0, 720), got {a}")
    v = cfg.valves
    for key in ("intake_diameter_mm", "exhaust_diameter_mm", "intake_max_lift_mm", "exhaust_max_lift_mm"):
        _positive(f"valves.{key}", getattr(v, key))
    if v.intake_diameter_mm * v.intake_per_cylinder > 1.5 * e.bore_mm:
        raise EngineConfigError("valves.intake_diameter_mm", "valves do not fit in the bore")
    for key in ("intake_open_deg", "intake_close_deg", "exhaust_open_deg", "exhaust_close_deg"):
        a = getattr(v, key)
        if not 0.0 <= a <= 720.0:
            raise EngineConfigError(f"valves.{key}", f"must be in [0, 720] deg, got {a}")
    if not v.intake_close_deg > v.intake_open_deg:
        raise EngineConfigError("valves.intake_close_deg", "intake must close after it opens")
    if not v.exhaust_close_deg > v.exhaust_open_deg:
        raise EngineConfigError("valves.exhaust_close_deg", "exhaust must close after it opens")
    if not v.exhaust_open_deg < 180.0 + 1e-9:
        raise EngineConfigError("valves.exhaust_open_deg", "exhaust must open before BDC of expansion (180 deg)")
    if not v.intake_close_deg > 540.0:
        raise EngineConfigError("valves.intake_close_deg", "intake must close after BDC of intake (540 deg)")
    m = cfg.masses
    for key in ("piston_kg", "conrod_kg"):
        _positive(f"masses.{key}", getattr(m, key))
    if m.conrod_inertia_kgm2 < 0:
        raise EngineConfigError("masses.conrod_inertia_kgm2", "must be >= 0")
    if not 0.0 <= m.conrod_cg_from_big_end_mm <= e.conrod_mm:
        raise EngineConfigError("masses.conrod_cg_from_big_end_mm", "centre of gravity must lie on the rod")
    for key in ("crankshaft", "flywheel", "shaft", "dynamometer"):
        val = getattr(cfg.inertia, key)
        if val < 0:
            raise EngineConfigError(f"inertia.{key}", f"must be >= 0 kg m^2, got {val}")
    if cfg.inertia.rotating_total_kgm2 <= 0:
        raise EngineConfigError("inertia", "total rotating inertia must be > 0")
    f = cfg.fuel
    _positive("fuel.lower_heating_value", f.lower_heating_value)
    _positive("fuel.stoich_air_fuel_ratio", f.stoich_air_fuel_ratio)
    for k in f.formula:
        if k not in ("C", "H", "O", "N"):
            raise EngineConfigError(f"fuel.formula.{k}", "only C, H, O, N are supported")
    if f.formula.get("C", 0) <= 0 or f.formula.get("H", 0) <= 0:
        raise EngineConfigError("fuel.formula", "a hydrocarbon fuel needs C > 0 and H > 0")
    if not 0.0 <= f.ethanol_volume_fraction <= 1.0:
        raise EngineConfigError("fuel.ethanol_volume_fraction", "must be in [0, 1]")
    for key in ("piston_c", "liner_c", "head_c"):
        t = getattr(cfg.walls, key)
        if not -50.0 < t < 800.0:
            raise EngineConfigError(f"walls.{key}", f"{t} degC is not a plausible wall temperature")
    fr = cfg.friction
    for fd in fields(fr):
        val = getattr(fr, fd.name)
        if fd.name in ("vogel_b_c", "vogel_c_c", "oil_temperature_c"):
            continue
        if val < 0:
            raise EngineConfigError(f"friction.{fd.name}", f"must be >= 0, got {val}")
    md = cfg.model
    _positive("model.wiebe_a", md.wiebe_a)
    _positive("model.chang_scale", md.chang_scale)
    if not 0.0 <= md.crevice_volume_fraction < 0.2:
        raise EngineConfigError("model.crevice_volume_fraction", "must be in [0, 0.2)")
    if md.closed_heat_transfer not in ("chang", "woschni"):
        raise EngineConfigError("model.closed_heat_transfer", f"must be 'chang' or 'woschni', got {md.closed_heat_transfer!r}")
    if not (isinstance(md.combustion_efficiency, (int, float)) and 0.5 <= md.combustion_efficiency <= 1.0):
        raise EngineConfigError("model.combustion_efficiency", f"must be in [0.5, 1], got {md.combustion_efficiency!r}")


def engine_from_dict(raw: dict[str, Any], source: str = "<dict>") -> EngineConfig:
    """Build an :class:`EngineConfig` from parsed TOML/JSON tables; absent keys take defaults.

    Parameters
    ----------
    raw : dict
        Table name to {key: value}, keys (with their units in the name) as in the engine
        file.
    source : str, optional
        Where the tables came from, for messages; default ``"<dict>"``.

    Returns
    -------
    EngineConfig
        The validated engine description.

    Raises
    ------
    EngineConfigError
        Naming the key path of the first bad value.
    """
    if not isinstance(raw, dict):
        raise EngineConfigError("<root>", f"expected a table of tables, got {type(raw).__name__}")
    tables = {}
    for tname, value in raw.items():
        if tname not in _TABLES:
            raise EngineConfigError(tname, f"unknown table (known: {', '.join(_TABLES)})")
        tables[tname] = _build_table(tname, _TABLES[tname], value)
    cfg = EngineConfig(**tables, source=source)
    _check_physics(cfg)
    return cfg


def load_engine(path: str | Path | None = None) -> EngineConfig:
    """Load an engine TOML; ``None`` loads the shipped reference engine (DMB M202PB13).

    Parameters
    ----------
    path : str, pathlib.Path or None, optional
        Engine file to read; default the shipped reference engine.

    Returns
    -------
    EngineConfig
        The validated engine description.

    Raises
    ------
    EngineConfigError
        If the file cannot be read, is not TOML, has no ``[engine]`` table or holds a bad
        value.
    """
    if path is None:
        text = resources.files("monitor.engine").joinpath("data", DEFAULT_ENGINE_NAME).read_text("utf-8")
        source = f"<package>/{DEFAULT_ENGINE_NAME}"
    else:
        p = Path(path)
        try:
            text = p.read_text("utf-8")
        except OSError as exc:
            raise EngineConfigError(str(p), f"cannot read engine file: {exc.strerror or exc}") from exc
        source = str(p)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise EngineConfigError(source, f"not valid TOML: {exc}") from exc
    if path is not None and "engine" not in raw:
        # an empty (or mistyped) file would silently become the reference engine
        raise EngineConfigError(source, "no [engine] table: an engine file describes at least the engine "
                                        "(cylinders, bore, stroke, conrod, compression ratio; docs: the shipped "
                                        f"{DEFAULT_ENGINE_NAME})" + (f"; tables found: {sorted(raw)}" if raw else
                                                                    "; the file is empty"))
    if path is not None:
        # the geometry keys a file leaves out take the reference engine's values: said, not silent
        missing = [k for k in ENGINE_GEOMETRY_KEYS if k not in raw["engine"]]
        if missing:
            log.warning("%s: [engine] gives no %s: the reference engine's (%s) values are used", source,
                        ", ".join(missing), DEFAULT_ENGINE_NAME)
    return engine_from_dict(raw, source=source)


#: the [engine] keys that fix the geometry and the compression: a file should give them all
ENGINE_GEOMETRY_KEYS = ("cylinders", "bore_mm", "stroke_mm", "conrod_mm", "compression_ratio")


def default_engine() -> EngineConfig:
    """The shipped reference engine (DMB M202PB13), as :func:`load_engine` with no path.

    Returns
    -------
    EngineConfig
        The reference engine description.
    """
    return load_engine(None)
