"""The diagnosis' cause catalogue: a registry, one module per cause (or family of causes).

Every module registers one :class:`Cause`: the causes it names and the hooks through which
it takes part in :meth:`monitor.diagnose.diagnoser.Diagnoser.run` (``dx``, the diagnoser,
holds the data, the model and the base fit: ``base``, ``base_x``, ``base_chi2``,
``base_coef``, ``base_om``, ``rms_before``, ``params_before``, ``evidence``). Each stage
calls the hooks in registration order (the import order below, which is the order the
candidates are fitted in); ``CAUSES`` lists the names in the catalogue's own order
(``table_rank``: the evaluation's confusion tables).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from ..model import Params

if TYPE_CHECKING:
    from ..diagnoser import Diagnoser

# held-out chi2 gain of half a noise variance per effective point (about 30 chi2 units on a
# 60-point trace). Set with the old noise estimate (which held the halves' level difference):
# at 1.0, heat-transfer changes of 30 % scored 0.73-0.92 and went unnamed. Re-measured with the
# noise about the halves' means, on both evaluation sets: recordings without a hidden effect
# score at most 0.111 on every non-wheel candidate but the capped imbalance (and the capped wheel
# candidates); the weakest correctly named causes score 1.28 (heat transfer) and 0.79 (load
# ripple at 4000 rpm).
ACCEPT_SCORE = 0.5
WIEBE = ("form_factor", "duration_deg")  # the Wiebe parameters every variant fits


@dataclass
class Spec:
    """A model variant: names and bounds of the free parameters and how they map to Params."""

    name: str
    cause: str
    names: list[str]
    x0: list[float]
    lo: list[float]
    hi: list[float]
    build: Callable[[np.ndarray], Params]
    describe: str
    fit_torque: bool = True  # the measured mean load torque as one more residual (when measured)
    start: Callable[[], list[float]] | None = None  # x0 found when its turn comes (before its fits)
    check: Callable[[Finding], None] = lambda f: None  # the variant's own test of its finding


def extend(base: Spec, x, name: str, free: dict[str, tuple[float, float, float]], params: Callable[[np.ndarray], dict],
           describe: str, cause: str | None = None, **kw) -> Spec:
    """The shared-Wiebe variant ``base`` started at its fit ``x``, with the parameters ``free``
    (name: (start, low, high)) freed too; ``params`` maps their values to Params fields."""
    v = list(free.values())
    return Spec(name, cause or name, base.names + list(free), list(x) + [s[0] for s in v], base.lo + [s[1] for s in v],
                base.hi + [s[2] for s in v], lambda y: Params(y[0], y[1], **params(y[2:])), describe, **kw)


@dataclass
class Finding:
    cause: str
    score: float
    evidence: str
    extension: str
    residual_rms_before_rad_s: float
    residual_rms_after_rad_s: float
    parameters_before: dict
    parameters_after: dict
    accepted: bool | None = None  # None: by the score (ACCEPT_SCORE), decided when the findings are ranked
    omega_after: np.ndarray | None = None

    def to_json(self) -> dict:
        out = _jsonable({k: v for k, v in vars(self).items() if k != "omega_after"})
        return out | {k: float(out[k]) for k in ("score", "residual_rms_before_rad_s", "residual_rms_after_rad_s")}


def _jsonable(d):
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_jsonable(v) for v in d]
    return d.tolist() if isinstance(d, (np.ndarray, np.floating, np.integer)) else d


@dataclass(frozen=True)
class Cause:
    """What one module adds to the diagnosis (every hook optional), stage by stage:
    ``specs(dx)``: candidate variants, fitted and scored held-out one after the other (one
    finding per cause: the better scoring of its variants); ``review(dx, f, findings)``: its
    own checks of its finding after that (magnitude limits, physical vetoes); ``evidence(dx)``:
    findings from evidence of its own (cranking phase, single cycles); ``precede(dx,
    findings)``: its precedence over other findings, before they are ranked."""

    names: tuple[str, ...]
    table_rank: int
    specs: Callable[[Diagnoser], list[Spec]] | None = None
    review: Callable[[Diagnoser, Finding, list[Finding]], None] | None = None
    evidence: Callable[[Diagnoser], list[Finding]] | None = None
    precede: Callable[[Diagnoser, list[Finding]], None] | None = None


REGISTRY: list[Cause] = []


register = REGISTRY.append


from . import (heat_transfer, combustion_efficiency, friction, torsion, imbalance, wheel,  # noqa: E402,F401,I001
               compression_ratio, misfire, load_ripple)

CAUSES = ("none",) + tuple(n for c in sorted(REGISTRY, key=lambda c: c.table_rank) for n in c.names)
