"""The assembled engine model's parameters: per-cylinder combustion parameters and the one
layout of the flat vector the fits move.

:class:`CombustionParams` is one cylinder's Wiebe form factor, combustion duration and
heat-transfer factor. :class:`ParamLayout` is the only place that knows where they sit in a
fit's parameter vector: per cylinder in cylinder order (``form_factor_1, duration_deg_1,
cf_heat_1, form_factor_2, ...``), or with one CF shared by all cylinders at the end
(``share_cf``), or without CF (``params``: the diagnosis fits m and duration only). Further
fit parameters (wheel coefficients, ...) follow the ``size`` combustion entries.

Layer: above the physics (``monitor.engine``, ``monitor.dynamics``), below the estimators
(``monitor.identify``, ``monitor.diagnose``, ``monitor.worker``) and the virtual bench.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from .engine.cylinder import CycleInputs
from .errors import MonitorError

PARAMS = ("form_factor", "duration_deg", "cf_heat")


class ParamLayoutError(MonitorError):
    """A parameter vector or list that does not fit its layout."""


@dataclass(frozen=True)
class CombustionParams:
    """One cylinder's combustion: Wiebe form factor m [-], duration [deg], CF_alpha_w [-]."""

    form_factor: float
    duration_deg: float
    cf_heat: float = 1.0

    def __iter__(self):
        """m, duration, CF (``m, d, cf = params``; ``model.cylinder(k, *params)``)."""
        return iter((self.form_factor, self.duration_deg, self.cf_heat))

    def as_array(self) -> np.ndarray:
        return np.array([self.form_factor, self.duration_deg, self.cf_heat])

    def to_dict(self) -> dict:
        return {p: getattr(self, p) for p in PARAMS}

    @classmethod
    def from_dict(cls, d: dict) -> CombustionParams:
        return cls(*(d[p] for p in PARAMS))

    def inputs(self, op: CycleInputs) -> CycleInputs:
        """``op`` with these combustion parameters."""
        return replace(op, form_factor=self.form_factor, duration_deg=self.duration_deg, cf_heat=self.cf_heat)


@dataclass(frozen=True)
class ParamLayout:
    """Where each cylinder's combustion parameters sit in a flat fit vector."""

    n_cylinders: int
    share_cf: bool = False
    params: tuple[str, ...] = PARAMS  # the fitted ones (a subset of PARAMS, in PARAMS order)

    def __post_init__(self):
        if self.n_cylinders < 1 or any(p not in PARAMS for p in self.params):
            raise ParamLayoutError(f"bad parameter layout: {self.n_cylinders} cylinders, {self.params}")

    @property
    def per_cylinder(self) -> tuple[str, ...]:
        """The parameters each cylinder has its own entry for."""
        return tuple(p for p in self.params if not (self.share_cf and p == "cf_heat"))

    @property
    def shared(self) -> tuple[str, ...]:
        return ("cf_heat",) if self.share_cf and "cf_heat" in self.params else ()

    @property
    def size(self) -> int:
        return self.n_cylinders * len(self.per_cylinder) + len(self.shared)

    @property
    def names(self) -> list[str]:
        return [f"{p}_{k + 1}" for k in range(self.n_cylinders) for p in self.per_cylinder] + list(self.shared)

    def index(self, k: int, name: str) -> int:
        """Position of cylinder k's (0-based) parameter ``name``."""
        if name in self.shared:
            return self.n_cylinders * len(self.per_cylinder)
        return k * len(self.per_cylinder) + self.per_cylinder.index(name)

    def entry(self, j: int) -> tuple[int | None, str]:
        """(cylinder (0-based; None: shared by all), parameter) of entry j."""
        npk = len(self.per_cylinder)
        if j >= self.n_cylinders * npk:
            return None, self.shared[j - self.n_cylinders * npk]
        k, q = divmod(j, npk)
        return k, self.per_cylinder[q]

    def from_vector(self, x: Sequence[float], default: CombustionParams | None = None) -> list[CombustionParams]:
        """Per-cylinder parameters from the vector's first ``size`` entries; the parameters not
        in the layout from ``default`` (CF 1)."""
        if len(x) < self.size:
            raise ParamLayoutError(f"a vector of {len(x)} entries for a layout of {self.size}")
        base = default or CombustionParams(np.nan, np.nan)
        shared = {p: x[self.index(0, p)] for p in self.shared}
        return [replace(base, **{p: x[self.index(k, p)] for p in self.per_cylinder}, **shared)
                for k in range(self.n_cylinders)]

    def to_vector(self, cylinders: Sequence[CombustionParams]) -> np.ndarray:
        """The flat vector; a shared CF is the cylinders' mean."""
        if len(cylinders) != self.n_cylinders:
            raise ParamLayoutError(f"{self.n_cylinders} cylinders in the layout, got {len(cylinders)}")
        vals = [getattr(c, p) for c in cylinders for p in self.per_cylinder]
        vals += [float(np.mean([getattr(c, p) for c in cylinders])) for p in self.shared]
        return np.array(vals, dtype=float)

    def uniform(self, values: dict) -> np.ndarray:
        """The vector with the same value of each parameter in every cylinder (bounds)."""
        return np.array([values[p] for _ in range(self.n_cylinders) for p in self.per_cylinder]
                        + [values[p] for p in self.shared], dtype=float)
