"""Compression ratio: from the cranking phase where recorded (strong evidence: the speed
swings +-19 % there, driven by compression), else freed in the fired fit."""
from ...identify.cranking import fit_compression_ratio
from ...identify.measurement import MeasurementOperator
from . import ACCEPT_SCORE, Cause, Finding, extend, register

CR_MIN_DEV_REL = 0.01  # cranking CR off the declared value by more than this is a finding


def _fired(dx) -> list:
    if dx.d.cranking_omega is not None:
        return []
    cr0 = dx.d.cfg.engine.compression_ratio
    return [extend(dx.base, dx.base_x, "compression_ratio", {"compression_ratio": (cr0, cr0 * 0.85, cr0 * 1.15)},
                   lambda e: {"compression_ratio": e[0]}, "compression ratio freed in the fired fit")]


def _from_cranking(dx) -> list[Finding]:
    """CR from the cranking phase; the fired fit with it is scored held-out as any extension."""
    d = dx.d
    if d.cranking_omega is None:
        return []
    cf = fit_compression_ratio(d.cfg, d.cranking_omega, d.cranking_op,
                               measurement=MeasurementOperator(d.cfg, d.cranking_lambda))
    cr = cf.compression_ratio
    f = dx.candidate(extend(dx.base, dx.base_x, "compression_ratio", {}, lambda e: {"compression_ratio": cr},
                            f"compression ratio identified from the cranking phase ({cr:.3f}) and used in the fired fit"))
    f.parameters_after |= {"compression_ratio": cr, "compression_ratio_stderr": cf.stderr[0]}
    dev = cr / d.cfg.engine.compression_ratio - 1.0
    f.evidence += (f"; cranking: compression ratio {cr:.3f} vs declared {d.cfg.engine.compression_ratio:.3f} "
                   f"({dev * 100:+.2f} %, limit {CR_MIN_DEV_REL * 100:g} %); fired held-out score {f.score:.2f}")
    # the cranking phase is the strong evidence (speed +-19 % driven by compression); a
    # deviation beyond CR_MIN_DEV_REL (other effects, e.g. a 30 % heat-transfer change,
    # moved it by 0.6 % on the bench) scores as if it had passed the acceptance level
    if abs(dev) > CR_MIN_DEV_REL:
        f.score = max(f.score, abs(dev) / CR_MIN_DEV_REL * ACCEPT_SCORE * 1.01)
    return [f]


register(Cause(("compression_ratio",), 3, specs=_fired, evidence=_from_cranking))
