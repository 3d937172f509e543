"""Load ripple: a spectral line of the cycle-to-cycle residual at a frequency that is not a
multiple of the cycle frequency (``signatures.load_ripple_line``); the combustion refitted on
the average without the line's leak into it."""
from ...signal.smoothing import periodic_smoothing_spline
from ..signatures import load_ripple_line, rms
from . import Cause, Finding, register
from .misfire import MIN_CYCLES


def _line(dx) -> list[Finding]:
    d = dx.d
    if d.cycles is None or len(d.cycles) < MIN_CYCLES:
        return []
    lr = load_ripple_line(d.cycles, d.cycle_t_s, d.op.speed_rpm, dx.model.j1 + dx.model.j2)
    if lr is None:
        return []
    # the combustion refit on the average without what the line leaves in it; the
    # residuals reported are the cycle-resolved ones (where the line is)
    leak = lr["mean_leak_rad_s"] - lr["mean_leak_rad_s"].mean()
    if d.smoothing_lambda > 0:
        leak = periodic_smoothing_spline(leak, 1.0, d.smoothing_lambda).values
    with dx.fired_trace(d.trace_all - leak):
        fc = dx.fit(dx.base, "all", x0=dx.base_x)
    tl = dx.model.omega(dx.base.build(fc.x))[1]
    return [Finding("load_ripple", lr["score"], lr["text"],
                    "load-torque ripple of identified frequency and amplitude (cycle-resolved), "
                    "its leak into the averaged cycle removed before the combustion refit",
                    lr["rms_before"], lr["rms_after"], dx.params_before,
                    dx._params(dx.base, fc.x, tl) | {
                        "ripple_frequency_hz": lr["frequency_hz"],
                        "ripple_torque_amplitude_nm": lr["torque_amplitude_nm"],
                        "ripple_speed_amplitude_rad_s": lr["speed_amplitude_rad_s"],
                        "ripple_leak_rms_rad_s": rms(leak)})]


register(Cause(("load_ripple",), 7, evidence=_line))
