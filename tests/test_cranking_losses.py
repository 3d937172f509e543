"""Compression ratio from cranking jointly with the losses (issue 15; benchmarks/cranking_losses.py).

On our bench (the estimator's physics) with a perfect wheel, an engine with 2.5 times the
engine file's ring-gap area biases the CR-only fit by about -3 %; freeing the blow-by
factor with the CR recovers both. The crevice volume is not separable from the CR on a
cranking trace (correlation > 0.999): documented, not fitted.
"""
import numpy as np
import pytest

from benchmarks.cranking_losses import CR_TRUE, cranking_cycle, engine_file, record
from monitor.engine.config import load_engine
from monitor.engine.cylinder import CycleInputs
from monitor.identify.cranking import CrankingFitError, CrankingModel, fit_compression_ratio
from monitor.identify.measurement import MeasurementOperator


@pytest.fixture(scope="module")
def blowby_recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("cranking_losses")
    eng = engine_file(d / "eng.toml", CR_TRUE, 0.2, 0.015)  # shipped file: 0.08 mm2, 0.015
    return cranking_cycle(record(d / "rec.mcap", eng, 8, "perfect", 0))


def test_joint_fit_recovers_cr_and_blowby_where_cr_only_is_off(blowby_recording):
    rec, om, lam, n, op = blowby_recording
    assert rec.engine.model.ring_gap_area_mm2 == 0.2 and rec.engine.engine.compression_ratio == CR_TRUE
    cfg = load_engine(None)  # the estimator does not know the truth
    meas = MeasurementOperator(cfg, lam)
    only = fit_compression_ratio(cfg, om, op, measurement=meas)
    joint = fit_compression_ratio(cfg, om, op, measurement=meas, free=("ring_gap_area_mm2",))
    assert abs(only.compression_ratio / CR_TRUE - 1) > 0.02  # measured -3.2 %
    assert abs(joint.compression_ratio / CR_TRUE - 1) < 0.005  # issue 15's tolerance
    assert joint.factors["ring_gap_area_mm2"] == pytest.approx(0.2 / 0.08, abs=0.1)
    assert joint.residual_rms_rad_s < 0.2 * only.residual_rms_rad_s
    j = joint.to_json()
    assert j["names"] == ["compression_ratio", "ring_gap_area_mm2"]
    c = np.array(j["correlation"])
    assert c.shape == (2, 2) and 0.5 < c[0, 1] < 0.999  # correlated, yet separable
    assert joint.stderr[0] < 0.005 * CR_TRUE
    assert "loss_factors" not in only.to_json()


def test_crevice_is_not_separable_from_the_compression_ratio(engine):
    m = CrankingModel(engine, CycleInputs(speed_rpm=250.0, fired=False))
    cr = engine.engine.compression_ratio
    d_cr = (m.omega([cr * 1.001] * 4) - m.omega([cr / 1.001] * 4)) / (2 * np.log(1.001))
    d_crev = (m.omega([cr] * 4, {"crevice_volume_fraction": 1.02})
              - m.omega([cr] * 4, {"crevice_volume_fraction": 0.98})) / 0.04
    d_gap = (m.omega([cr] * 4, {"ring_gap_area_mm2": 1.02}) - m.omega([cr] * 4, {"ring_gap_area_mm2": 0.98})) / 0.04

    def corr(a, b):
        J = np.column_stack([a, b])
        cov = np.linalg.inv(J.T @ J)
        return cov[0, 1] / np.sqrt(cov[0, 0] * cov[1, 1])

    assert abs(corr(d_cr, d_crev)) > 0.999
    assert abs(corr(d_cr, d_gap)) < 0.98


def test_free_is_checked(engine):
    om = np.full(720, 26.0)
    op = CycleInputs(speed_rpm=250.0, fired=False)
    with pytest.raises(CrankingFitError, match="free"):
        fit_compression_ratio(engine, om, op, free=("blowby",))
    with pytest.raises(CrankingFitError, match="free"):
        fit_compression_ratio(engine, om, op, free=("cf_heat", "cf_heat"))
    with pytest.raises(CrankingFitError, match="free"):
        fit_compression_ratio(engine.replace(model={"ring_gap_area_mm2": 0.0}), om, op, free=("ring_gap_area_mm2",))
