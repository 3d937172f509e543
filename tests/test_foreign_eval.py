"""benchmarks/foreign_eval.py: the pure truth / comparison / table functions on small synthetic
dicts (no recordings, nothing read from ../shared)."""
from __future__ import annotations

import json
import math

import pytest

from benchmarks import foreign_eval as fe

A = 6.908


def _key(effect="null", m=4.0, dur=60.0, soc=-30.0, cr=9.2, cf=1.0, damaged=(), mfb50=None):
    y50 = (math.log(2.0) / A) ** (1.0 / (m + 1.0))
    per = [{"cylinder": k, "n_cycles": 100, "imep_net_mean_pa": 1.0e6, "m_mean": m, "dphi_cd_mean_deg": dur,
            "mfb50_mean_deg": soc + dur * y50 if mfb50 is None else mfb50, "n_misfires": 0} for k in (1, 2)]
    return {"file": "fake_01", "effect": effect, "operating_point_name": "wot2800",
            "operating_point": {"rpm": 2800.0, "p_im": 95200.0},
            "true_parameters": {"compression_ratio": cr, "heat_transfer_cf": cf, "wiebe_a": A,
                                "nominal_per_cylinder": [{"cylinder": k, "m": m, "dphi_cd_deg": dur, "soc_deg": soc,
                                                          "eta_comb": 0.95} for k in (1, 2)]},
            "sensing": {"wheel": {"damaged": list(damaged), "tooth_error_rms_deg": 0.03,
                                  "runout_amplitude_deg": 0.04}},
            "timeline_s": {"recording_start": 0.0, "end": 14.0},
            "summary": {"per_cylinder": per}}


def _summary(cr=9.2, m=4.0, dur=60.0, cf=1.0, mfb50=(0.0, 0.0), mfb10=None, mfb90=None, top=None):
    def cyls(shift=0.0):
        out = []
        for k in (1, 2):
            c = {"cylinder": k, "form_factor": m, "duration_deg": dur, "cf_heat": cf, "imep_pa": 1.01e6,
                 "mfb50_deg_atdc": mfb50[k - 1] + shift}
            if mfb10 is not None:
                c["mfb10_deg_atdc"], c["mfb90_deg_atdc"] = mfb10[k - 1], mfb90[k - 1]
            out.append(c)
        return out

    small = {"cycles": 10, "speed": {"cylinders": cyls(5.0), "residual_rms_rad_s": 9.0, "noise_rad_s": 1.0,
                                     "active_bounds": {"x": "lower"}}}
    steady = {"cycles": 200, "speed": {"cylinders": cyls(), "residual_rms_rad_s": 2e-3, "noise_rad_s": 1e-3,
                                       "active_bounds": {}}}
    s = {"compression_ratio": cr, "compression_ratio_from_cranking": True,
         "wheel": {"learned": False, "reason": "no steady motored phase"},
         "segments_fired": [small, steady], "cylinders": small["speed"]["cylinders"] if top is None else top,
         "residual_rms_rad_s": 9.0}
    return s


def test_wiebe_angle_inverts_the_law():
    th = fe.wiebe_angle_deg(0.5, -30.0, 60.0, 4.0, A)
    y = (th + 30.0) / 60.0
    assert 1.0 - math.exp(-A * y ** 5.0) == pytest.approx(0.5)
    assert fe.wiebe_angle_deg(0.1, -30, 60, 4, A) < th < fe.wiebe_angle_deg(0.9, -30, 60, 4, A)


@pytest.mark.parametrize("effect,damaged,cause", [
    ("null", (), "none"), ("null_partload", (), "none"), ("friction", (), "friction"),
    ("heat_transfer", (), "heat_transfer"), ("misfire", (), "misfire"),
    ("cylinder_imbalance", (), "cylinder_imbalance"), ("compression_ratio", (), "compression_ratio"),
    ("worse_wheel", (), "none"), ("wheel_damage", (7,), "tooth_pitch"), ("something_new", (), None)])
def test_expected_cause(effect, damaged, cause):
    assert fe.expected_cause(effect, list(damaged))[0] == cause


def test_combustion_changed():
    assert fe.combustion_changed("misfire") and fe.combustion_changed("cylinder_imbalance")
    assert not any(fe.combustion_changed(e) for e in ("null", "heat_transfer", "friction", "compression_ratio"))


def test_truth_from_key_sources_and_wiebe_fallback():
    t = fe.truth_from_key(_key(), {"effect": "null", "description": "d"})
    assert t["expected_cause"] == "none" and t["recording_s"] == 14.0 and t["compression_ratio"] == 9.2
    c = t["cylinders"][0]
    assert "summary.per_cylinder.mfb50_mean_deg" in c["source"]["mfb50_deg"]
    assert "Wiebe" in c["source"]["mfb10_deg"] and "nominal" in c["source"]["soc_deg"]
    assert c["mfb10_deg"] == pytest.approx(fe.wiebe_angle_deg(0.1, -30.0, 60.0, 4.0, A))
    assert c["burn_10_90_deg"] == pytest.approx(c["mfb90_deg"] - c["mfb10_deg"])
    assert "rpm" in t["operating_point"]


def test_steady_segment_is_the_one_with_most_cycles():
    s = _summary()
    assert fe.steady_segment(s)["cycles"] == 200
    ident = fe.identified_from_summary(s)
    assert ident["residual_rms_rad_s"] == 2e-3 and ident["active_bounds_count"] == 0
    assert ident["cylinders"][0]["mfb50_deg_atdc"] == 0.0  # not the top-level (first segment) values
    assert ident["cylinders"][0]["burn_10_90_deg"] is None
    assert fe.steady_segment({"segments_fired": []}) is None


def test_compare_row_errors_and_checks():
    key = _key()
    t = fe.truth_from_key(key, {"effect": "null"})
    m50 = [c["mfb50_deg"] for c in t["cylinders"]]
    m10 = [c["mfb10_deg"] for c in t["cylinders"]]
    m90 = [c["mfb90_deg"] + 0.2 * (c["mfb90_deg"] - c["mfb10_deg"]) * k for k, c in enumerate(t["cylinders"])]
    s = _summary(cr=9.2 * 1.002, cf=1.2, mfb50=(m50[0] + 0.5, m50[1] - 1.5), mfb10=m10, mfb90=m90)
    row = fe.compare(t, fe.identified_from_summary(s), {"verdict": "none", "findings": []},
                     {"identify": 7.0, "diagnose": 14.0})
    assert row["cr"]["error_pct"] == pytest.approx(0.2)
    c1, c2 = row["cylinders"]
    assert c1["mfb50_deg"]["error_deg"] == pytest.approx(0.5)
    assert c2["mfb50_deg"]["error_deg"] == pytest.approx(-1.5)
    assert c1["checks"] == {"mfb50_1deg": True, "burn_10_90_5pct": True, "cf_10pct": False}
    assert c2["checks"]["mfb50_1deg"] is False and c2["checks"]["burn_10_90_5pct"] is False
    assert c2["burn_10_90_deg"]["error_pct"] == pytest.approx(20.0)
    assert c1["cf"]["error_pct"] == pytest.approx(20.0)
    assert row["checks"] == {"mfb50_1deg": False, "burn_10_90_5pct": False, "cr_0p5pct": True,
                             "cf_10pct": False, "verdict": True}
    assert row["real_time_ratio"] == {"identify": 2.0, "diagnose": 1.0}
    assert row["wheel_text"].startswith("no (")


def test_compare_applicability():
    # combustion change: no MFB / burn-angle checks; heat transfer: no CF check
    t = fe.truth_from_key(_key(effect="misfire"), {"effect": "misfire"})
    row = fe.compare(t, fe.identified_from_summary(_summary(mfb50=(9.0, 9.0))),
                     {"verdict": "friction", "findings": [{"cause": "friction", "score": 3.0, "accepted": True},
                                                          {"cause": "misfire", "score": 0.1, "accepted": False,
                                                           "parameters_after": {"a": 1}}]})
    assert row["checks"]["mfb50_1deg"] is None and row["checks"]["burn_10_90_5pct"] is None
    assert row["checks"]["verdict"] is False
    assert row["expected_finding"]["score"] == 0.1 and row["top_finding"]["cause"] == "friction"
    t = fe.truth_from_key(_key(effect="heat_transfer", cf=0.75), {"effect": "heat_transfer"})
    row = fe.compare(t, fe.identified_from_summary(_summary(cf=1.0)), None)
    assert row["checks"]["cf_10pct"] is None and row["checks"]["verdict"] is None
    assert row["checks"]["burn_10_90_5pct"] is None  # identify gives no mfb10/mfb90: n/a, not a failure


def test_failed_steps_give_a_row_and_a_table():
    t = fe.truth_from_key(_key(), {"effect": "null"})
    bad = fe.compare(t, None, None, {"identify": 1.0}, {"identify": "ValueError: no fired phase"})
    assert bad["checks"] == {k: None for k in fe.CHECK_LABELS}
    good = fe.compare(t, fe.identified_from_summary(_summary()), {"verdict": "none", "findings": []})
    summ = fe.summarize([bad, good])
    assert summ["verdict"]["passed"] == 1 and summ["verdict"]["applicable"] == 1
    assert summ["mfb50_1deg"]["unit"] == "cylinders" and summ["mfb50_1deg"]["applicable"] == 2
    lines = fe.summary_lines(summ)
    assert any(s.startswith("MFB50 within 1 deg CA: ") and "/2 cylinders" in s for s in lines)
    report = {"commit": "abc1234", "date": "2024-01-01", "data_dir": "x", "skip_diagnose": False,
              "summary_lines": lines, "rows": [bad, good]}
    md = fe.render_markdown(report)
    assert "abc1234" in md and "ValueError: no fired phase" in md and lines[0] in md
    # per recording 2 rows, per cylinder 2 (the failed one has none), acceptance checks 2
    assert md.count("| fake_01 |") == 2 + 2 + 2
    json.dumps(fe.finite_json(report | {"x": float("nan")}), allow_nan=False)


def test_main_skips_without_data(tmp_path, capsys):
    assert fe.main(["--data", str(tmp_path / "absent"), "--out", str(tmp_path / "out")]) == 0
    assert "skipped" in capsys.readouterr().out
    assert not (tmp_path / "out").exists()


def test_wheel_text():
    assert fe.wheel_text(None) == "n/a"
    assert fe.wheel_text({"learned": False, "reason": "no steady motored phase"}) == "no (no steady motored phase)"
    t = fe.wheel_text({"learned": True, "phase": "fired", "revolutions": 333, "tooth_error_rms_deg": 0.05,
                       "runout_rel": 7.6e-4, "engine_orders_removed": [2, 4]})
    assert t.startswith("yes (in the fired phase, 333 rev") and "[2, 4]" in t


def test_null_case_model_difference_rule():
    # issue 15: on a case without a hidden effect, a named model difference counts when its
    # extension brings the convention-free burn angles measurably closer to the truth
    t = fe.truth_from_key(_key(effect="null"), {"effect": "null"})
    t50 = sum(c["mfb50_deg"] for c in t["cylinders"]) / len(t["cylinders"])
    tb = sum(c["burn_10_90_deg"] for c in t["cylinders"]) / len(t["cylinders"])

    def finding(e50_before, e50_after, burn_rel_before, burn_rel_after):
        def p(e50, br):
            b = tb * (1 + br)
            return {"mfb10_deg_atdc": t50 + e50 - b / 2, "mfb50_deg_atdc": t50 + e50, "mfb90_deg_atdc": t50 + e50 + b / 2}
        return {"verdict": "friction", "findings": [{"cause": "friction", "score": 3.0, "accepted": True,
                                                     "parameters_before": p(e50_before, burn_rel_before),
                                                     "parameters_after": p(e50_after, burn_rel_after)}]}
    closer = fe.compare(t, None, finding(2.0, 0.5, 0.30, 0.10))
    assert closer["model_difference"]["closer"] is True and closer["checks"]["verdict"] is True
    assert closer["model_difference"]["distance_before"] == pytest.approx(math.hypot(2.0, 6.0))
    same = fe.compare(t, None, finding(2.0, 1.9, 0.30, 0.29))
    assert same["model_difference"]["closer"] is False and same["checks"]["verdict"] is False
    none_named = fe.compare(t, None, {"verdict": "none", "findings": []})
    assert "model_difference" not in none_named and none_named["checks"]["verdict"] is True
