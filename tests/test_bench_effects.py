"""Bench effects and sessions: parsing, validation, schedules (no simulation)."""
import math

import pytest

from monitor.bench.effects import SPECS, BenchEffectError, Effects, effect_names, effects_help, parse_effect
from monitor.bench.session import (Phase, SessionError, SessionSpec, build_schedule, cycles_for_seconds,
                                   standard_session)


def test_parse_valid_effects():
    e = Effects.from_any(["jitter_ns=20", " runout = 3e-4", "friction_ring=1.5", "compression_ratio_error_3=-0.02"])
    assert e.as_dict() == {"jitter_ns": 20.0, "runout": 3e-4, "friction_ring": 1.5, "compression_ratio_error_3": -0.02}
    assert e.get("lost_edges") is None and e.get("lost_edges", 0.0) == 0.0
    assert "runout" in e and "jitter_ns" in e and "lost_edges" not in e


def test_effects_from_dict_equals_from_strings():
    a = Effects.from_any({"jitter_ns": 20, "cov_duration": 0.05})
    b = Effects.from_any(["cov_duration=0.05", "jitter_ns=20"])
    assert a == b


def test_unknown_effect_lists_valid_names():
    with pytest.raises(BenchEffectError) as exc:
        parse_effect("jiter_ns=20")
    msg = str(exc.value)
    assert "jiter_ns" in msg
    for name in ("jitter_ns", "runout", "misfire_every", "crank_stiffness", "compression_ratio_error_<k>"):
        assert name in msg
    with pytest.raises(BenchEffectError, match="unknown effect"):
        Effects.from_any({"nonsense": 1.0})


@pytest.mark.parametrize("text, fragment", [
    ("jitter_ns=-1", "must be in"),
    ("lost_edges=0.7", "probability"),
    ("misfire_every=1", "integer >= 2"),
    ("misfire_every=2.5", "integer >= 2"),
    ("runout=abc", "needs a number"),
    ("runout=nan", "finite"),
    ("crank_stiffness=0", "> 0"),
    ("cf_heat=0", "> 0"),
    ("compression_ratio_error=0.5", "within"),
    ("tooth_error_deg=1.0", "must be in"),
    ("jitter_ns", "NAME=VALUE"),
])
def test_bad_values_are_rejected_with_reason(text, fragment):
    with pytest.raises(BenchEffectError, match=fragment):
        Effects.from_any([text])


def test_bad_value_types_in_dicts():
    with pytest.raises(BenchEffectError, match="needs a number"):
        Effects.from_any({"jitter_ns": "20"})
    with pytest.raises(BenchEffectError, match="needs a number"):
        Effects.from_any({"jitter_ns": True})


@pytest.mark.parametrize("effects, fragment", [
    ({"load_ripple_nm": 5.0}, "exactly one of"),
    ({"load_ripple_nm": 5.0, "load_ripple_hz": 10.0, "load_ripple_order": 2.0}, "exactly one of"),
    ({"crank_damping": 1.0}, "without crank_stiffness"),
    ({"shaft_damping": 1.0}, "without shaft_stiffness"),
    ({"misfire_cylinder": 2}, "without misfire_every"),
])
def test_inconsistent_combinations(effects, fragment):
    with pytest.raises(BenchEffectError, match=fragment):
        Effects.from_any(effects)


def test_engine_checks_cylinder_numbers():
    Effects.from_any({"compression_ratio_error_4": 0.01}).check_engine(4)
    with pytest.raises(BenchEffectError, match="cylinders 1..4"):
        Effects.from_any({"compression_ratio_error_5": 0.01}).check_engine(4)
    with pytest.raises(BenchEffectError, match="cylinders 1..4"):
        Effects.from_any({"misfire_every": 3, "misfire_cylinder": 7}).check_engine(4)


def test_derived_factors():
    e = Effects.from_any({"friction": 1.2, "friction_ring": 1.5, "compression_ratio_error": 0.01,
                          "compression_ratio_error_2": 0.02})
    assert e.friction_factor("ring") == pytest.approx(1.8)
    assert e.friction_factor("bearing") == pytest.approx(1.2)
    assert e.compression_ratio_factor(2) == pytest.approx(1.03)
    assert e.compression_ratio_factor(1) == pytest.approx(1.01)
    assert Effects().friction_factor("aux") == 1.0 and not Effects().any_compression_ratio_error


def test_every_effect_is_documented_in_help_and_module_docstring():
    import monitor.bench.effects as mod

    text = effects_help()
    for name in SPECS:
        assert name in text
        assert f"``{name}" in mod.__doc__ or name.startswith("friction_"), name
    assert "friction_<group>" in mod.__doc__ and "compression_ratio_error_<k>" in mod.__doc__
    assert len(effect_names()) == len(SPECS) + 1


# ---- sessions ------------------------------------------------------------------------------

def test_schedule_ramps_and_holds():
    spec = SessionSpec((Phase("cranking", 250.0, 2), Phase("fired", 3250.0, 3, intake_pressure_pa=0.6e5,
                                                            ignition_deg_btdc=25.0, ramp_cycles=4)))
    s = build_schedule(spec)
    assert len(s) == spec.total_cycles == 2 + 4 + 3
    assert s.phase_start == (0, 2) and s.phase_steady_start == (0, 6)
    speeds = [c.speed_rpm for c in s.cycles]
    assert speeds[:2] == [250.0, 250.0]
    assert speeds[2:6] == pytest.approx([1000.0, 1750.0, 2500.0, 3250.0])
    assert speeds[6:] == [3250.0] * 3
    p = [c.intake_pressure_pa for c in s.cycles]
    assert p[2:6] == pytest.approx([0.9e5, 0.8e5, 0.7e5, 0.6e5])
    # the ignition is on from the first transition cycle; only the last ramp cycle is at the set point
    assert [c.mode for c in s.cycles] == ["cranking"] * 2 + ["fired"] * 7
    assert [c.ramp for c in s.cycles] == [False, False, True, True, True, False, False, False, False]
    assert s.at(-5) is s.cycles[0] and s.at(99) is s.cycles[-1]


@pytest.mark.parametrize("phase, fragment", [
    (Phase("idle", 800.0, 3), "mode must be one of"),
    (Phase("fired", 20.0, 3), "speed_rpm"),
    (Phase("fired", 2000.0, 0), "cycles"),
    (Phase("fired", 2000.0, 3, intake_pressure_pa=5e5), "intake_pressure_pa"),
    (Phase("fired", 2000.0, 3, lambda_=2.0), "lambda"),
    (Phase("fired", 2000.0, 3, ramp_cycles=-1), "ramp_cycles"),
    (Phase("fired", 2000.0, 3, form_factor=20.0), "form_factor"),
    (Phase("fired", math.nan, 3), "finite"),
])
def test_bad_phases(phase, fragment):
    with pytest.raises(SessionError, match=fragment):
        build_schedule(SessionSpec((phase,)))


def test_bad_sessions():
    with pytest.raises(SessionError, match="at least one phase"):
        build_schedule(SessionSpec(()))
    with pytest.raises(SessionError, match="friction_model"):
        build_schedule(SessionSpec((Phase("fired", 2000.0, 3),), friction_model="chen"))
    with pytest.raises(SessionError, match="batch_edges"):
        build_schedule(SessionSpec((Phase("fired", 2000.0, 3),), batch_edges=0))


def test_standard_session_and_seconds():
    assert cycles_for_seconds(2.0, 3000.0) == 50
    assert cycles_for_seconds(0.001, 3000.0) == 1
    with pytest.raises(SessionError):
        cycles_for_seconds(0.0, 3000.0)
    spec = standard_session(fired=[(2000.0, 0.5e5), (3000.0, 1e5)], seconds=1.2, motored_rpm=1500.0,
                            motored_seconds=0.8)
    assert [p.mode for p in spec.phases] == ["cranking", "motored", "fired", "fired"]
    assert [p.cycles for p in spec.phases] == [3, 10, 20, 30]
    assert spec.phases[2].intake_pressure_pa == 0.5e5
    only = standard_session(cranking_rpm=None)
    assert [p.mode for p in only.phases] == ["fired"]


def test_package_exports_are_lazy():
    import subprocess
    import sys

    code = ("import sys, monitor.bench as b; assert 'monitor.bench.runner' not in sys.modules; "
            "from monitor.bench import run_session, SessionSpec, Effects, write_recording; "
            "assert run_session.__module__ == 'monitor.bench.runner'")
    subprocess.run([sys.executable, "-c", code], check=True)
    import monitor.bench as b

    with pytest.raises(AttributeError, match="no attribute"):
        _ = b.not_there
