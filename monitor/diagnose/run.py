"""Diagnosis of a recording: segments from the analysis chain, then the diagnoser."""
from __future__ import annotations

import time
from pathlib import Path


from ..analysis import segment_events


def _pick_fired(segs):
    fired = [s for s in segs if s.mode == "fired" and len(s.blocks) >= 2]
    if not fired:
        raise ValueError("the recording has no fired phase with at least two averaged blocks "
                         "(diagnosis needs independent halves)")
    return max(fired, key=lambda s: sum(b.cycles_used for b in s.blocks))


def diagnose_recording(path: str | Path, *, cycles_per_block: int = 10, plots_dir: str | Path | None = None,
                       wheel_mode: str = "chain") -> dict:
    """``{"findings": [...], "verdict": str, ...}`` for one recording (the documented JSON)."""
    from replay.mcap_io import read_recording

    from ..signal.chain import SignalOptions
    from .engine import diagnose_segments

    t0 = time.perf_counter()
    rec = read_recording(path)
    cfg = rec.engine
    opts = SignalOptions(cycles_per_block=cycles_per_block, pitch_learning="off")
    segs, _ = segment_events(cfg, rec.events, opts)
    wheel = {"mode": wheel_mode}
    cr = None
    if wheel_mode == "chain":
        from ..analysis import inputs_from_op, learn_wheel_errors
        from ..identify.cranking import fit_compression_ratio
        from ..identify.measurement import MeasurementOperator

        crank = [s for s in segs if s.mode == "cranking" and s.blocks]
        cr = cfg.engine.compression_ratio
        if crank:  # the motored reference ripple needs the real compression ratio
            om, lam, _ = crank[0].mean_omega()
            cr = fit_compression_ratio(cfg, om, inputs_from_op(crank[0].op),
                                       measurement=MeasurementOperator(cfg, lam)).compression_ratio
        est, info = learn_wheel_errors(cfg, rec.events, segs, cr, opts)
        wheel.update(info)
        if est is not None:
            segs3, _ = segment_events(cfg, rec.events, opts, wheel=est)
            if len(segs3) == len(segs):
                segs = segs3
            else:  # the corrected pass split the recording differently: use neither
                wheel.update(learned=False, reason="the wheel-corrected pass found other segments")
    fired = _pick_fired(segs)
    crank = [s for s in segs if s.mode == "cranking" and s.blocks]
    motored = [s for s in segs if s.mode == "motored" and len(s.blocks) >= 2]
    # the learning contamination is modelled from one motored phase: only when the wheel was
    # learned in exactly that one (learn_wheel_errors learns in every motored phase with blocks)
    learned_in = [s for s in segs if s.mode == "motored" and s.blocks]
    ref_cr = cr if wheel_mode == "chain" and len(learned_in) == 1 and len(motored) == 1 else None
    if wheel_mode == "chain" and wheel.get("learned") and ref_cr is None:
        wheel["contamination_model"] = f"off: the wheel was learned in {len(learned_in)} motored phases"
    res = diagnose_segments(cfg, fired, crank[0] if crank else None,
                            max(motored, key=lambda s: len(s.blocks)) if motored else None, wheel_mode=wheel_mode,
                            wheel_learned=bool(wheel.get("learned")) if wheel_mode == "chain" else True,
                            wheel_reference_cr=ref_cr)
    res["wheel"] = wheel
    res["recording"] = str(path)
    res["wall_time_s"] = time.perf_counter() - t0
    if plots_dir is not None:
        from .plots import plot_diagnosis

        res["plots"] = plot_diagnosis(res, plots_dir)
    return res


from ..results import public_json  # noqa: E402,F401  (re-exported: the documented JSON of a diagnosis)
