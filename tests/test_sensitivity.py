"""The paper's sensitivity study (issue 3): orders of magnitude and signs, not the paper's
exact figures (README states ours beside theirs)."""
import pytest

from monitor.sensitivity import run_sensitivity


@pytest.fixture(scope="module")
def sens(engine):
    return run_sensitivity(engine)


def _ext(sens, name, rel, mode="fired"):
    v = next(v for v in sens["variations"] if v["parameter"] == name and v["relative_change"] == rel
             and v["mode"] == mode)
    return max(abs(v["speed_dev_min_rel"]), abs(v["speed_dev_max_rel"])), v


def test_reference_fluctuation_and_friction(sens):
    r = sens["reference"]
    assert 0.002 < r["speed_fluctuation_pp_rel"] < 0.005  # paper Fig. 3b / MAGNITUDES: ~0.3 % p-p
    assert 1.0e5 <= r["fmep_pa"] <= 2.0e5  # plausible FMEP for this engine at 3000 rpm
    assert 0.25 < sens["cranking_reference"]["speed_fluctuation_pp_rel"] < 0.5


def test_sensitivities_are_small_and_ordered_like_the_paper(sens):
    m10, _ = _ext(sens, "form_factor", 0.10)
    d10, _ = _ext(sens, "duration_deg", 0.10)
    h20, _ = _ext(sens, "cf_heat", 0.20)
    c4, _ = _ext(sens, "compression_ratio", 0.04, "cranking")
    # same order of magnitude as the paper's 1.2e-4, 5.3e-4, 0.8e-4 and 1.5e-2
    assert 3e-5 < m10 < 3e-4
    assert 1e-4 < d10 < 1.2e-3
    assert 1e-5 < h20 < 2e-4
    assert 5e-3 < c4 < 3e-2
    # duration is the strongest combustion parameter, heat transfer the weakest (paper's ranking)
    assert d10 > m10 > h20
    # symmetric-ish responses: +-5 % halves +-10 %
    m5, _ = _ext(sens, "form_factor", 0.05)
    assert 0.4 < m5 / m10 < 0.6


def test_longer_combustion_lowers_imep(sens):
    _, v = _ext(sens, "duration_deg", 0.10)
    assert v["imep_change_pa"] < 0
    _, v = _ext(sens, "cf_heat", 0.20)
    assert v["imep_change_pa"] < 0
    _, v = _ext(sens, "compression_ratio", 0.04)
    assert v["imep_change_pa"] > 0


def test_output_keys(sens):
    """The study's output (what the CLI and the plots read) keeps its keys."""
    assert set(sens) == {"reference", "variations", "paper_extremes", "cranking_reference"}
    assert set(sens["reference"]) == {"speed_rpm", "imep_pa", "pmax_pa", "pmax_deg_atdc", "speed_fluctuation_pp_rel",
                                      "fmep_pa", "omega_rad_s"}
    assert set(sens["cranking_reference"]) == {"speed_rpm", "speed_fluctuation_pp_rel", "omega_rad_s"}
    keys = {"parameter", "relative_change", "mode", "speed_dev_min_rel", "speed_dev_max_rel", "speed_dev_rel",
            "pressure_change_pa", "max_abs_pressure_change_pa", "pmax_change_pa", "imep_change_pa"}
    assert all(set(v) == keys for v in sens["variations"]) and len(sens["variations"]) == 18
    assert [v["mode"] for v in sens["variations"]].count("cranking") == 2
