"""benchmarks/genset_product.py on one genset load point through the product's commands
(issue 16's first acceptance item): ``monitor import-daq`` of the 4 E0 full-load records of
../shared/data/tue-genset into one recording, then ``monitor identify --source pressure`` and
``--source speed`` each give a per-cylinder result. Skipped when the data is absent; the
recording goes to pytest's tmp_path. About 20-40 s (no diagnosis)."""
from __future__ import annotations

import pytest

from benchmarks import genset_product as gp

need_data = pytest.mark.skipif(not gp.have_data(), reason="TU/e genset data not available at ../shared/data/tue-genset")


@need_data
def test_identify_gives_a_per_cylinder_result_from_both_sources(tmp_path):
    files = gp.record_files("E0-FullLoad")
    assert len(files) == 4
    row = gp.run_load_point("E0-FullLoad", files, tmp_path, diagnose=False)
    codes = {k: v["exit_code"] for k, v in row["commands"].items()}
    assert codes == {"import_daq": 0, "identify_pressure": 0, "identify_speed": 0}, row["failures"]
    assert row["identify_per_cylinder"] == {"pressure": True, "speed": True}
    p = row["pressure_fit"]["steady"]
    s = row["speed_fit"]["steady"]
    for k in ("m", "duration_deg", "cf"):
        assert p[k] is not None and p[k] > 0
        assert s[k] is not None and s[k] > 0
    assert s["imep_bar"] > 0
    assert row["measured_imep"]["imep_bar"] > 0
    # the engine file's wheel.unreliable_intervals_*_gap keep the weak-tooth intervals out of
    # both sides of the speed fit: 17.95 rad/s before, 3.73 with them (block noise 0.29);
    # 5.9 rad/s is the uncorrected wheel's tooth-to-tooth roughness (see
    # tests/test_signal_gap_intervals.py), what the pitch errors left in the product allow
    assert s["residual_rms_rad_s"] < 5.9, s["residual_rms_rad_s"]


@need_data
def test_the_records_of_one_load_point_are_one_phase_and_diagnosable(tmp_path):
    # issue 16: 4 records of a load point (each its own operating-point message, a sync loss
    # between them) were 4 fired phases of 10-11 cycles; identify used one record and
    # diagnose exited 1 (it needs two blocks)
    from monitor.analysis import analyze_recording
    from monitor.cli import main
    from monitor.results import summary_json

    files = gp.record_files("E0-HalfLoad")
    out = tmp_path / "half.mcap"
    assert main(["import-daq", *map(str, files), "--out", str(out), "--wheel-column", "2", "--pressure-column", "3"]) == 0
    d = summary_json(analyze_recording(out))
    assert len(d["segments_fired"]) == 1
    seg = d["segments_fired"][0]
    assert seg["blocks"] == len(files) and seg["cycles"] >= 40
    assert main(["diagnose", str(out), "--json"]) == 0


def test_merge_same_operating_points_only_merges_one_point():
    import numpy as np

    from monitor.segment import Segment, merge_same_operating_points
    from monitor.signal.types import OperatingPoint

    class B:  # the block fields the merge reads
        def __init__(self, n):
            self.cycles_used = n

    def seg(rpm, load=None, mode="fired", after_loss=None):
        return Segment(OperatingPoint(mode=mode, speed_rpm=rpm, load_torque_nm=load), [B(10)], [], 0, 0, 0,
                       after_loss)
    m = merge_same_operating_points([seg(250.0, mode="cranking"), seg(3000.0), seg(3060.0), seg(3300.0),
                                     seg(3310.0, load=5.0), seg(3305.0, load=5.0, after_loss="lost chunk")])
    assert [(s.mode, len(s.blocks)) for s in m] == [("cranking", 1), ("fired", 2), ("fired", 1), ("fired", 1),
                                                   ("fired", 1)]
    assert np.isclose(m[1].op.speed_rpm, 3030.0) and m[1].op.extra["merged_phases"] == 2
