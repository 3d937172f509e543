"""One per-segment core (issue 17): the batch driver (``monitor identify``:
``analysis.analyze_recording``) and the streaming driver (the node's worker,
``worker.Identifier``) fit a fired trace through the same function
(``segment.fit_fired``): the same trace, operating point and settings give the same
numbers, bit for bit. The segment the batch driver fitted is handed to the worker as one
block (its averaged trace, smoothing parameter and noise); the worker with the reference
path (every replay speed-up off, a full fit) and the measured load torque held, as
``monitor identify`` holds it, returns identical per-cylinder parameters and derived
figures."""
from __future__ import annotations

import pathlib

import numpy as np
import pytest

REC = pathlib.Path(__file__).resolve().parents[1] / "recordings" / "m202_2000rpm_part.mcap"


@pytest.fixture(scope="module")
def identified():
    if not REC.exists():
        pytest.skip(f"{REC} not in this checkout")
    from monitor.analysis import analyze_recording

    return analyze_recording(REC)


def _item(res, entry):
    from replay.reader import read_recording

    from monitor.signal.types import OperatingPoint
    from monitor.worker import WorkItem

    cfg = read_recording(REC).engine.replace(engine={"compression_ratio": res.compression_ratio})
    sp = entry["speed"]
    om = np.asarray(entry["_omega_meas"], dtype=float)
    unlearned = tuple(res.wheel.get("orders_not_learned", ())) if res.wheel.get("phase") == "fired" else ()
    return WorkItem(block_indices=[0], op_id=1, op=OperatingPoint.from_json(entry["operating_point"]), mode="fired",
                    cfg=cfg, cycles_used=int(entry["cycles_identified"]), omega_rad_s=om, omega_raw_rad_s=om,
                    omega_std_rad_s=np.zeros(720), noise_rad_s=float(sp["trace_noise_rad_s"]),
                    smoothing_lambda=float(sp["smoothing_lambda"]), mean_speed_rpm=float(sp["mean_speed_rpm"]),
                    t_start_ns=0, t_end_ns=1, flags=("misfire_excluded",) if entry.get("misfires") else (),
                    unlearned_wheel_orders=unlearned)


def test_batch_and_streaming_drivers_give_the_same_fit(identified):
    from monitor.worker import IdentifyOptions, Identifier

    fired = [f for f in identified.fired if "speed" in f]
    assert fired, "the recording has a fired segment"
    entry = max(fired, key=lambda f: f["cycles_identified"])
    assert entry["load_torque"]["model"] == "measured"  # the measured load torque is held: the row is exercised
    worker = Identifier(IdentifyOptions.reference(strategy="full", measured_load_torque=True))
    res = worker.identify(_item(identified, entry))
    assert res.status == "ok" and res.load_torque_model == "measured"
    batch = entry["speed"]["cylinders"]
    assert len(res.cylinders) == len(batch) == 4
    for c, b in zip(res.cylinders, batch):
        for key in ("form_factor", "duration_deg", "cf_heat", "imep_pa", "mfb50_deg_atdc", "form_factor_stderr",
                    "duration_deg_stderr", "cf_heat_stderr"):
            assert getattr(c, key) == b[key], (c.cylinder, key, getattr(c, key), b[key])
    assert res.residual_rms_rad_s == entry["speed"]["residual_rms_rad_s"]


def test_the_node_default_holds_the_balanced_load(identified):
    """The node's default stays the balanced load (``IdentifyOptions.measured_load_torque``,
    documented why): the same block then gives another answer, which says which load it held."""
    from monitor.worker import IdentifyOptions, Identifier

    entry = max((f for f in identified.fired if "speed" in f), key=lambda f: f["cycles_identified"])
    res = Identifier(IdentifyOptions.reference(strategy="full")).identify(_item(identified, entry))
    assert res.load_torque_model == "balanced"
    assert res.cylinders[0].form_factor != entry["speed"]["cylinders"][0]["form_factor"]
