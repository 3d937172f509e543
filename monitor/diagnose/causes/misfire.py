"""Misfire: single cycles with a collapsed expansion stroke (cycle-resolved evidence); the
combustion refitted on the average cleaned of them."""
from dataclasses import replace

import numpy as np

from ...segment import cycle_misfire_events, drift_free_mean
from ...signal.smoothing import periodic_smoothing_spline
from ..signatures import rms
from . import ACCEPT_SCORE, Cause, Finding, register

MIN_CYCLES = 6  # cycle-resolved tests need at least this many cycles


def _events(dx) -> list[Finding]:
    from ..diagnoser import LEVEL_RAMP, level_trend_rad_s

    d = dx.d
    if d.cycles is None or len(d.cycles) < MIN_CYCLES:
        return []
    ev = cycle_misfire_events(d.cycles, d.cfg)
    if ev["count"] <= 0:
        return []
    # the cleaned average = the chain's (wheel-corrected, smoothed) average plus the
    # change that dropping the misfiring cycles and the kept cycles' slow drift (the
    # dynamometer's speed recovery after each misfire) makes to the raw cycle mean (the
    # wheel errors are the same in every cycle and cancel in that difference)
    clean = drift_free_mean(d.cycles, d.cycle_t_s, ~ev["cycle_has_misfire"])
    # against the raw cycle mean with the blocks' level trends out, as in trace_all
    raw_mean = d.cycles.mean(axis=0)
    if d.cycle_block is not None:
        for blk in np.unique(d.cycle_block):
            sel = d.cycle_block == blk
            raw_mean = raw_mean - sel.mean() * level_trend_rad_s(d.cycles[sel].mean(axis=1)) * LEVEL_RAMP
    delta = clean["mean"] - raw_mean
    delta -= delta.mean()  # the model runs at the measured mean speed: compare shapes
    if d.smoothing_lambda > 0:
        delta = periodic_smoothing_spline(delta, 1.0, d.smoothing_lambda).values
    y = d.trace_all + delta
    # the measured mean torque is left out: it holds the misfiring cycles (and the
    # recoveries) in proportions the recording does not give (which window the dyno
    # averaged, or whether it reports the set balance), the cleaned trace does not
    spec = replace(dx.base, name="misfire", cause="misfire", x0=list(dx.base_x), fit_torque=False,
                   describe="misfiring cycles detected and excluded before averaging, the kept cycles' "
                            "speed drift (the dynamometer's recovery) removed; fitted without the "
                            "measured mean torque, which still holds the misfires")
    with dx.fired_trace(y):
        fc = dx.fit(spec, "all", x0=dx.base_x)
        om = dx.trace_after(spec, fc.x)
    tl = dx.model.omega(spec.build(fc.x))[1]
    after = dx._params(spec, fc.x, tl) | {"misfires": int(ev["count"]), "misfire_cylinders": ev["cylinders"],
                                          "cycles_used": int(clean["used"].sum()), "cycles": len(d.cycles)}
    return [Finding("misfire", ev["score"], ev["text"], spec.describe, dx.rms_before, rms(y - om), dx.params_before,
                    after, omega_after=om)]


def _over_imbalance(dx, findings: list[Finding]) -> None:
    """Cycle-resolved evidence explains the averages: misfiring cycles of a cylinder make its
    averaged combustion look weak (an imbalance signature), so an accepted misfire finding
    ranks above the per-cylinder extension it would otherwise lose to."""
    mis = next((f for f in findings if f.cause == "misfire" and f.score > ACCEPT_SCORE), None)
    imb = next((f for f in findings if f.cause == "cylinder_imbalance"), None)
    if mis is not None and imb is not None and imb.score >= mis.score:
        mis.evidence += f"; ranked above cylinder_imbalance (score {imb.score:.2f}), which the misfires explain"
        mis.score = imb.score * 1.001 + 1e-9


register(Cause(("misfire",), 5, evidence=_events, precede=_over_imbalance))
