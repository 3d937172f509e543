"""Diagnosis of a recording: segments from the analysis chain, then the diagnoser."""
from __future__ import annotations

import time
from pathlib import Path

from ..analysis import (NothingIdentifiable, complete_wheel_from_pressure, data_quality, learn_wheel_errors,
                        segment_events)
from ..segment import FIRED_UNLEARNED_ORDERS, merge_same_operating_points
from ..worker import inputs_from_op


def _pick_fired(segs, quality: dict | None = None):
    fired = [s for s in segs if s.mode == "fired" and len(s.blocks) >= 2]
    if not fired:
        extra = "; ".join((quality or {}).get("findings", []))
        raise NothingIdentifiable("the recording has no fired phase with at least two averaged blocks "
                                  "(diagnosis needs independent halves)" + (f"; {extra}" if extra else ""))
    return max(fired, key=lambda s: sum(b.cycles_used for b in s.blocks))


def diagnose_recording(path: str | Path, *, cycles_per_block: int = 10, plots_dir: str | Path | None = None,
                       wheel_mode: str = "chain", progress=None, engine=None) -> dict:
    """``{"findings": [...], "verdict": str, ...}`` for one recording (the documented JSON).
    ``progress(stage, fraction)``: called as the work goes on (the signal chain, the wheel, each
    candidate of the diagnosis). ``engine``: the engine to use instead of the recording's own."""
    def report(stage: str, frac: float) -> None:
        if progress is not None:
            progress(stage, frac)

    from replay.reader import read_recording

    from ..signal.chain import SignalOptions
    from .diagnoser import diagnose_segments

    t0 = time.perf_counter()
    rec = read_recording(path)
    cfg = engine if engine is not None else rec.engine
    opts = SignalOptions(cycles_per_block=cycles_per_block, pitch_learning="off")
    segs, chain0 = segment_events(cfg, rec.events, opts)
    quality = data_quality(rec, chain0, engine)
    report("signal chain", 0.05)
    wheel = {"mode": wheel_mode}
    cr = None
    est = segs_raw = None
    if wheel_mode == "chain":
        from ..identify.cranking import fit_compression_ratio
        from ..identify.measurement import MeasurementOperator

        crank = [s for s in segs if s.mode == "cranking" and s.blocks]
        cr = cfg.engine.compression_ratio
        if crank:  # the motored reference ripple needs the real compression ratio
            om, lam, _ = crank[0].mean_omega()
            cr = fit_compression_ratio(cfg, om, inputs_from_op(crank[0].op),
                                       measurement=MeasurementOperator(cfg, lam)).compression_ratio
        report("compression ratio from cranking" if crank else "wheel", 0.1)
        est, info = learn_wheel_errors(cfg, rec.events, segs, cr, opts)
        if est is not None:
            segs3, _ = segment_events(cfg, rec.events, opts, wheel=est)
            if info.get("phase") == "fired":
                est, segs3 = complete_wheel_from_pressure(cfg.replace(engine={"compression_ratio": cr}), rec.events,
                                                          est, info, segs3, opts)
        wheel.update(info)
        if est is not None:
            if len(segs3) == len(segs):
                segs_raw, segs = segs, segs3
            else:  # the corrected pass split the recording differently: use neither
                wheel.update(learned=False, reason="the wheel-corrected pass found other segments")
    segs = merge_same_operating_points(segs)
    if segs_raw is not None:
        segs_raw = merge_same_operating_points(segs_raw)
        if len(segs_raw) != len(segs):
            segs_raw = None
    fired = _pick_fired(segs, quality)
    crank = [s for s in segs if s.mode == "cranking" and s.blocks]
    motored = [s for s in segs if s.mode == "motored" and len(s.blocks) >= 2]
    # the learning contamination is modelled from one motored phase: only when the wheel was
    # learned in exactly that one (learn_wheel_errors learns in every motored phase with blocks)
    learned_in = [s for s in segs if s.mode == "motored" and s.blocks]
    ref_cr = cr if wheel_mode == "chain" and len(learned_in) == 1 and len(motored) == 1 else None
    if wheel_mode == "chain" and wheel.get("learned") and ref_cr is None:
        wheel["contamination_model"] = f"off: the wheel was learned in {len(learned_in)} motored phases"
    report("the diagnosis' base fit", 0.2)
    res = diagnose_segments(cfg, fired, crank[0] if crank else None,
                            max(motored, key=lambda s: len(s.blocks)) if motored else None, wheel_mode=wheel_mode,
                            wheel_learned=bool(wheel.get("learned")) if wheel_mode == "chain" else True,
                            wheel_reference_cr=ref_cr,
                            wheel_free_orders=_free_orders(wheel) if wheel_mode == "chain" else (),
                            progress=lambda stage, frac: report(stage, 0.2 + 0.75 * frac))
    if segs_raw is not None and est is not None:
        learned_wheel_finding(cfg, res, est, segs_raw[segs.index(fired)])
    res["wheel"] = wheel
    res["data_quality"] = quality
    res["recording"] = str(path)
    res["wall_time_s"] = time.perf_counter() - t0
    if plots_dir is not None:
        from .plots import plot_diagnosis

        res["plots"] = plot_diagnosis(res, plots_dir)
    return res


def _free_orders(wheel: dict) -> tuple:
    """Wheel orders left free in every diagnosis fit: those a wheel learned while firing
    could not separate from the engine's ripple, also when the pressure channel estimated
    them (to about a fifth of a normal wheel's error there: enough for the combustion fit,
    not to score causes on; with them fixed a clean bench recording named heat transfer)."""
    if wheel.get("phase") != "fired":
        return ()
    return tuple(sorted(set(wheel.get("orders_not_learned", ())) | set(FIRED_UNLEARNED_ORDERS)))


def learned_wheel_finding(cfg, res: dict, est, fired_raw) -> None:
    """The wheel the chain learned in the motored phase as a finding of its own, when it is
    worse than a good production wheel (pitch ``TOOTH_PITCH_MIN_DEG`` rms, run-out
    ``RUNOUT_MIN_REL``): the extension is the learned correction, its gain the base fit on
    the uncorrected against the corrected fired trace (held-out chi2 in the corrected
    trace's noise units, as for every other candidate). ``fired_raw``: the fired segment as
    the chain reports it without the wheel correction. Adds the finding to ``res`` and
    re-ranks it (in place)."""
    import math

    import numpy as np

    from . import diagnoser as E
    from .causes.wheel import DAMAGED_TOOTH_DEG, RUNOUT_MIN_REL, TOOTH_PITCH_MIN_DEG

    pe = np.asarray(est.pitch_error_deg, dtype=float)
    pitch = E.rms(pe)
    runout = float(est.runout_rel)
    runout_rms_deg = math.degrees(runout) / math.sqrt(2.0)
    # beyond a production wheel's pitch error, or one tooth far out of the pattern (damage)
    dev = np.abs(pe - np.median(pe))
    worst = int(np.argmax(dev))
    rp = max(pitch / TOOTH_PITCH_MIN_DEG, float(dev[worst]) / DAMAGED_TOOTH_DEG)
    # a run-out (eccentric wheel) is a dominant first order: above its limit and larger, in
    # tooth-angle rms, than the rest of the pattern; random pitch errors carry a first order
    # of their own (2/57 of their variance) that may pass the limit alone
    rr = runout / RUNOUT_MIN_REL if runout_rms_deg > pitch else 0.0
    if max(rp, rr) <= 1.0 or len(fired_raw.blocks) < 2:
        return
    raw = E.base_fit_of(E.diagnosis_input(cfg, fired_raw, wheel_learned=False))
    sig = res["noise_rad_s"]
    chi2_raw = raw["chi2_held_out"] * (raw["sigma_rad_s"] / sig) ** 2
    score = (chi2_raw - res["base_chi2_held_out"]) / (2.0 * res["effective_points"])
    # both over: the larger in tooth-angle terms
    over = {c: v for c, v, r in (("tooth_pitch", pitch, rp), ("runout", runout_rms_deg, rr)) if r > 1.0}
    cause = max(over, key=over.get)
    f = E.Finding(cause, float(score),
                  f"wheel learned ({est.revolutions} revolutions): pitch error {pitch:.3g} deg rms (limit of a "
                  f"production wheel {TOOTH_PITCH_MIN_DEG:g}), tooth {worst} {dev[worst]:.3g} deg off the pattern "
                  f"(damage above {DAMAGED_TOOTH_DEG:g}), run-out {runout:.3g} (limit {RUNOUT_MIN_REL:.3g})",
                  "tooth-pitch and run-out pattern learned in the motored phase, applied to the fired data",
                  raw["rms_rad_s"], res["residual_rms_base_rad_s"], raw["parameters"],
                  res["base_parameters"] | {"tooth_rms_deg": pitch, "runout_rel": runout},
                  accepted=bool(score > E.ACCEPT_SCORE and math.isfinite(score))).to_json()
    # the chain already applies this correction to the fired data the other candidates are
    # fitted on: when one of them is accepted too, it is what the model gets wrong, and the
    # (usually much larger) wheel gain ranks after it
    others = [g["score"] for g in res["findings"] if g["accepted"]]
    if others and f["accepted"] and f["score"] >= max(others):
        f["evidence"] += (f"; ranked after the accepted model finding(s) (its own gain score {score:.3g}): the "
                          "chain corrects the wheel before they are fitted")
        f["score"] = max(others) * (1.0 - 1e-6)
    res["findings"].append(f)
    res["_learned_wheel"] = {"cause": cause, "extension": f["extension"], "residual_before": raw["residual"]}
    res["findings"].sort(key=lambda g: g["score"], reverse=True)
    res["verdict"] = next((g["cause"] for g in res["findings"] if g["accepted"]), "none")


from ..results import public_json  # noqa: E402,F401  (re-exported: the documented JSON of a diagnosis)
