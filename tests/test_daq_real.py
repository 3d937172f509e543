"""The raw-DAQ importer on the real TU/e genset records (../shared/data/tue-genset, validation only).

Figures asserted here were measured on these files (see the final report / README "A real
engine"): every complete revolution fits the 60-2 wheel; the trigger sees 58 edges per
revolution where the weak tooth after the gap is strong enough and 57 where it is not
(Group 14 half / no load: always 57), and the weak pulse is then recovered inside the gap
in every revolution of every file; the compression revolution is unambiguous in every
cycle (agreement 1.0). The default run uses four files; the full sweep is ``slow``.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from monitor.daq_import import DaqOptions, analyse_file, import_daq
from replay.reader import read_recording

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "tue-genset"
ENGINE = Path(__file__).resolve().parents[1] / "monitor" / "engine" / "data" / "genset_gx200.toml"
G14 = DATA / "Group 14"

pytestmark = pytest.mark.skipif(not (DATA / "FILE_SUMMARY_derived.csv").exists(),
                                reason="TU/e genset data not available at ../shared/data/tue-genset")


def _summary() -> list[dict]:
    with open(DATA / "FILE_SUMMARY_derived.csv", newline="") as f:
        return list(csv.DictReader(f))


def _opts(row: dict) -> DaqOptions:
    return DaqOptions(wheel_column=int(row["encoder_col"]), pressure_column=int(row["pressure_col"]))


@pytest.mark.parametrize("name, edges_per_rev, weak_key", [
    ("E0/E0NoLoad/E0NOLOAD1.txt.gz", {"57"}, "weak_tooth_recovered"),
    ("E0/E0FullLoad/E0FULLOAD1.txt.gz", {"57", "58"}, None),
    ("EngineOff/ENGINEOFF3.txt.gz", {"58"}, "weak_tooth_triggered"),
])
def test_edges_per_revolution_and_weak_tooth(cfg, name, edges_per_rev, weak_key):
    """57 or 58 triggered edges per revolution; the weak tooth is flagged in every revolution
    (triggered-but-weak, or recovered in the gap), none lost, no pattern error."""
    fi = analyse_file(G14 / name, cfg, DaqOptions())
    r = fi.report
    assert r["pattern_errors"] == 0
    assert r["valid_revolutions"] == r["revolutions"] >= 9
    assert set(r["triggered_edges_per_revolution"]) == edges_per_rev
    assert r["weak_tooth_lost"] == 0
    if weak_key == "weak_tooth_recovered":
        assert r["weak_tooth_recovered"] == r["revolutions"]
    elif weak_key == "weak_tooth_triggered":
        assert r["weak_tooth_recovered"] == 0 and r["weak_tooth_triggered"] >= 4
    else:
        n57 = r["triggered_edges_per_revolution"]["57"]
        assert r["weak_tooth_recovered"] == n57
    # every written revolution has 58 edges: tooth numbers 0..57 once each
    tk = fi.track
    for rev in range(r["revolutions"]):
        teeth = tk.tooth[tk.revolution == rev]
        assert teeth.tolist() == list(range(58))
    # the weak tooth's edge is late against the regular grid, by a consistent amount
    wb = r["weak_tooth_bias_deg"]
    assert 0.5 < wb["mean"] < 2.0 and wb["std"] < 0.1
    ph = r["phase"][0]
    assert ph["agreement"] == 1.0 and ph["peak_ratio_min"] > 3.0


def test_motored_recording_replays_through_chain(cfg, tmp_path):
    """A motored coast-down: the recording conforms (no reader problem), the signal chain
    syncs once and never loses sync, and its cycle puts the speed minimum at firing TDC
    (phase from the pressure, carried by the counter parity) - away from the gap teeth,
    whose edges are not corrected here (wheel learning is the signal chain's job)."""
    from monitor.signal.chain import SignalChain, SignalOptions

    out = tmp_path / "eo3.mcap"
    rep = import_daq([G14 / "EngineOff" / "ENGINEOFF3.txt.gz"], out, cfg, DaqOptions())
    rec = read_recording(out)
    assert not rec.problems and rec.complete
    assert [op.mode for op in rec.operating_points] == ["motored"]
    assert rec.operating_points[0].speed_rpm == pytest.approx(rep["files"][0]["speed_rpm"], rel=0.02)
    assert 1150 < rec.operating_points[0].speed_rpm < 1400
    chain = SignalChain(rec.engine, SignalOptions(cycles_per_block=3, emit_partial_block=True))
    blocks = chain.feed_edges(rec.ticks(), rec.counters()) + chain.finish()
    st = chain.stats
    assert st.sync_acquisitions == 1 and st.sync_losses == 0 and st.lost_edges == 0
    assert blocks
    a = np.arange(720)
    alpha0 = (-cfg.wheel.first_tooth_to_tdc1_deg) % 360.0
    gap = np.zeros(720, dtype=bool)
    for t0 in (alpha0, alpha0 + 360.0):
        gap |= (a >= t0 - 25.0) & (a <= t0 + 13.0)
    for b in blocks:
        om = b.omega_raw_rad_s
        k = int(a[~gap][np.argmin(om[~gap])])
        assert min(k, 720 - k) <= 3
        assert (om[~gap].max() - om[~gap].min()) / om.mean() > 0.1  # 1250 rpm: a deep compression dip
    # pressure cycles: peak at TDC (motored; within the loss angle)
    for pc in rec.pressure:
        ang = pc.angle_start_deg + pc.step_deg * np.arange(pc.pressure_pa.size)
        assert -1.5 <= ang[np.argmax(pc.pressure_pa)] <= 1.5


def test_firing_to_motored_transition(cfg, tmp_path):
    """E0FULLOAD4EngineOff: fired cycles, then motored ones (README: motored from revolution
    12): one operating point per mode, in that order."""
    out = tmp_path / "e0off.mcap"
    rep = import_daq([G14 / "E0" / "E0FullLoad" / "E0FULLOAD4EngineOff.txt.gz"], out, cfg, DaqOptions())
    r = rep["files"][0]
    fi = np.asarray(r["firing_indicator"])
    modes = ["fired" if v > 0.15 else "motored" for v in fi]
    k = modes.index("motored")
    assert k == 5 and all(m == "motored" for m in modes[k:])
    assert fi[:k].min() > 0.8 and np.abs(fi[k:]).max() < 0.02  # far from the 0.15 threshold
    rec = read_recording(out)
    assert [op.mode for op in rec.operating_points] == ["fired", "motored"]
    fired_rpm, motored_rpm = (op.speed_rpm for op in rec.operating_points)
    assert fired_rpm > motored_rpm  # the coast-down


def test_training_set_tdc_mismatch_is_reported(cfg):
    """The course's training files (columns swapped, other sensor set-up) put the pressure peak
    ~155-175 deg from the Group 14 TDC: imported, but with a warning naming the angle."""
    fi = analyse_file(DATA / "Data" / "Training Set" / "full_load.txt.gz", cfg,
                      DaqOptions(wheel_column=3, pressure_column=2, pressure_gain_bar_per_v=51.9))
    r = fi.report
    assert r["pattern_errors"] == 0 and r["triggered_edges_per_revolution"] == {"58": r["revolutions"]}
    assert 150 < r["phase"][0]["peak_offset_deg"] < 180
    assert any("does not fit this data" in w for w in r["warnings"])


@pytest.mark.slow
def test_all_files_sweep(cfg):
    """Every one of the 58 records: all complete revolutions valid, no weak tooth lost,
    57/58 triggered edges per revolution, phase agreement 1.0, per-revolution speed (mean
    within 1 %, min and max within 2 %) as in the data set's derived summary (an independent
    count by the data set's author) wherever both count the same revolutions."""
    rows = _summary()
    assert len(rows) == 58
    per_folder: dict[str, set] = {}
    for row in rows:
        path = DATA / (row["file"] + ".gz")
        fi = analyse_file(path, cfg, _opts(row))
        r = fi.report
        assert r["pattern_errors"] == 0, row["file"]
        assert r["valid_revolutions"] == r["revolutions"], row["file"]
        assert r["weak_tooth_lost"] == 0, row["file"]
        assert set(r["triggered_edges_per_revolution"]) <= {"57", "58"}, row["file"]
        assert all(p["agreement"] == 1.0 for p in r["phase"]), row["file"]
        tk = fi.track
        p1 = tk.position[tk.tooth == 1]
        rev_rpm = 60.0 * fi.sample_rate_hz / np.diff(p1)  # per revolution, like the summary
        n_summary = int(row["n_revs_with_57or58_edges"])
        if abs(r["revolutions"] - n_summary) <= 1:
            assert rev_rpm.mean() == pytest.approx(float(row["rpm_mean"]), rel=0.01), row["file"]
            assert rev_rpm.min() == pytest.approx(float(row["rpm_min"]), rel=0.02), row["file"]
            assert rev_rpm.max() == pytest.approx(float(row["rpm_max"]), rel=0.02), row["file"]
        else:  # measured: only ENGINEOFF.txt (8 revolutions here, 6 in the summary: its last two, slowest, missing)
            assert row["file"].endswith("ENGINEOFF.txt") and r["revolutions"] == n_summary + 2
            assert rev_rpm.max() == pytest.approx(float(row["rpm_max"]), rel=0.02)
        per_folder.setdefault(str(Path(row["file"]).parent), set()).update(r["triggered_edges_per_revolution"])
    assert per_folder["Group 14/E0/E0NoLoad"] == {"57"}
    assert per_folder["Group 14/EngineOff"] == {"58"}
    assert per_folder["Data/Training Set"] == {"58"}


def test_one_short_record_identifies_through_the_cli(tmp_path, capsys):
    """Issue 16's first step: one 0.5 s E0 full-load record (11 cycles, less than a 20-cycle
    block) gives a per-cylinder result from pressure and from speed (before: no block, an
    empty result with exit 0). The quality of the speed result is not asserted here (the
    weak-tooth intervals are left out by the genset file's wheel.unreliable_intervals_* keys,
    tests/test_genset_product.py and tests/test_signal_gap_intervals.py bound the residual)."""
    import json

    from monitor.cli import main

    out = tmp_path / "e0full1.mcap"
    src = G14 / "E0" / "E0FullLoad" / "E0FULLOAD1.txt.gz"
    assert main(["import-daq", str(src), "--out", str(out), "--wheel-column", "2", "--pressure-column", "3"]) == 0
    for source in ("pressure", "speed"):
        capsys.readouterr()
        assert main(["identify", str(out), "--source", source, "--json"]) == 0
        d = json.loads(capsys.readouterr().out)
        fired = d["segments_fired"][d["steady_segment"]]
        assert fired["cycles"] >= 9
        if source == "speed":
            assert len(d["cylinders"]) == 1 and d["cylinders"][0]["imep_pa"] > 0
        else:
            assert set(d["pressure"]) == {"1"} and d["pressure"]["1"]["form_factor"] > 0
