"""Whole-engine simulation: one cycle model per cylinder plus the crank dynamics.

``simulate_engine`` runs the two-zone cycle of every cylinder (identical inputs are run
once and shared), then turns the pressures into the instantaneous crank speed with
``monitor.dynamics``. A client of :class:`monitor.model.EngineModel` (the forward model the
identification fits): every periodic cycle starts cold (``warm_start="cold"``), so a
simulation is a function of its inputs only, whatever ran before in the process, and each
cylinder's cycle equals the virtual bench's base cycle of the same inputs.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .engine.config import EngineConfig
from .engine.cylinder import CycleInputs, CycleResult, ModelOptions
from .model import EngineModel


@dataclass
class EngineSimulation:
    cfg: EngineConfig
    inputs: list[CycleInputs]
    cylinders: list[CycleResult]
    crank: object | None = None
    extra: dict = field(default_factory=dict)

    @property
    def pressures_pa(self) -> np.ndarray:
        """(n_cyl, 720) pressure of each cylinder on its own angle_atdc_deg grid."""
        return np.vstack([c.pressure_pa for c in self.cylinders])

    def to_json(self) -> dict:
        c0 = self.cylinders[0]
        out = {
            "engine": self.cfg.engine.name,
            "speed_rpm": self.inputs[0].speed_rpm,
            "imep_pa": float(np.mean([c.imep_net_pa for c in self.cylinders])),
            "imep_gross_pa": float(np.mean([c.imep_gross_pa for c in self.cylinders])),
            "pmep_pa": float(np.mean([c.pmep_pa for c in self.cylinders])),
            "pmax_pa": c0.pmax_pa,
            "pmax_deg_atdc": c0.pmax_deg_atdc,
            "mfb10_deg_atdc": c0.mfb10_deg_atdc,
            "mfb50_deg_atdc": c0.mfb50_deg_atdc,
            "mfb90_deg_atdc": c0.mfb90_deg_atdc,
            "form_factor": c0.form_factor,
            "duration_deg": c0.duration_deg,
            "soc_deg_atdc": c0.soc_deg_atdc,
            "cf_heat": c0.cf_heat,
            "compression_ratio": c0.compression_ratio,
            "residual_fraction": c0.residual_fraction,
            "trapped_mass_kg": c0.trapped_mass_kg,
            "fuel_mass_kg": c0.fuel_mass_kg,
            "angle_atdc_deg": c0.angle_atdc_deg,
            "pressure_pa": c0.pressure_pa,
            "imep_pa_per_cylinder": [c.imep_net_pa for c in self.cylinders],
        }
        if self.crank is not None:
            cr = self.crank
            out.update({
                "crank_angle_deg": np.asarray(cr.crank_angle_deg),
                "omega_rad_s": np.asarray(cr.omega_rad_s),
                "mean_speed_rpm": float(cr.mean_speed_rpm),
                "fmep_pa": float(cr.fmep_pa),
                "load_torque_nm": float(cr.load_torque_nm),
                "drift_rad_s_per_cycle": float(getattr(cr, "drift_rad_s_per_cycle", 0.0)),
            })
            om = np.asarray(cr.omega_rad_s)
            out["speed_fluctuation_pp_rel"] = float((om.max() - om.min()) / om.mean())
        out.update(self.extra)
        return out


#: ``simulate_engine``'s keywords that build the crank model; the others are ``EngineModel.crank``'s
_CRANK_MODEL_KWARGS = ("friction_model", "friction_scales", "crankcase_pressure_pa")


def _engine_model(cfg: EngineConfig, inputs: list[CycleInputs], options: ModelOptions | None,
                  **model_kwargs) -> EngineModel:
    if model_kwargs.get("crankcase_pressure_pa", 0.0) is None:  # simulate_crank's "default"
        del model_kwargs["crankcase_pressure_pa"]
    return EngineModel(cfg, inputs[0], options=options, warm_start="cold", crank_mode="fired", **model_kwargs)


def _run_cylinders(model: EngineModel, inputs: list[CycleInputs]) -> list[CycleResult]:
    done: dict[CycleInputs, CycleResult] = {}
    results = []
    for k, inp in enumerate(inputs):
        if inp not in done:
            done[inp] = model.run(k, inp)
        results.append(done[inp])
    return results


def _per_cylinder(cfg: EngineConfig, inputs: CycleInputs | Sequence[CycleInputs]) -> list[CycleInputs]:
    n = cfg.engine.cylinders
    if isinstance(inputs, CycleInputs):
        inputs = [inputs] * n
    inputs = list(inputs)
    if len(inputs) != n:
        raise ValueError(f"need one CycleInputs per cylinder ({n}), got {len(inputs)}")
    return inputs


def simulate_cylinders(cfg: EngineConfig, inputs: CycleInputs | Sequence[CycleInputs],
                       options: ModelOptions | None = None) -> tuple[list[CycleInputs], list[CycleResult]]:
    """The periodic cycle of every cylinder (``inputs``: one for all, or one per cylinder),
    each from a cold start."""
    inputs = _per_cylinder(cfg, inputs)
    return inputs, _run_cylinders(_engine_model(cfg, inputs, options), inputs)


def simulate_engine(cfg: EngineConfig, inputs: CycleInputs | Sequence[CycleInputs],
                    options: ModelOptions | None = None, *, load_torque_nm: float | None = None,
                    dynamics: bool = True, **crank_kwargs) -> EngineSimulation:
    """Cylinders (as :func:`simulate_cylinders`) and, with ``dynamics``, the crank at the first
    cylinder's speed: ``load_torque_nm`` None for the balancing load of the periodic steady
    state; ``crank_kwargs`` as ``simulate_crank`` (friction_model, friction_scales,
    crankcase_pressure_pa, drive_torque_nm, mode (default "fired"), tol, max_iter)."""
    inputs = _per_cylinder(cfg, inputs)
    model_kw = {k: crank_kwargs.pop(k) for k in _CRANK_MODEL_KWARGS if k in crank_kwargs}
    model = _engine_model(cfg, inputs, options, **model_kw)
    sim = EngineSimulation(cfg, inputs, _run_cylinders(model, inputs))
    if dynamics:
        sim.crank = model.crank(sim.pressures_pa, load_torque_nm=load_torque_nm, **crank_kwargs)
    return sim
