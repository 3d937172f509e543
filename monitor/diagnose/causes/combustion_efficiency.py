"""Combustion efficiency: the share of the charge that burns, freed (shared by the cylinders)."""
from . import Cause, extend, register

# lowest combustion efficiency the candidate may take (Heywood 1988, fig. 3-9: 0.95-0.98 for
# stoichiometric and lean SI engines, falling fast only in rich mixtures)
COMBUSTION_EFFICIENCY_MIN = 0.8

register(Cause(("combustion_efficiency",), 9, specs=lambda dx: [
    extend(dx.base, dx.base_x, "combustion_efficiency",
           {"combustion_efficiency": (min(float(dx.d.cfg.model.combustion_efficiency), 0.999),
                                      COMBUSTION_EFFICIENCY_MIN, 1.0)},
           lambda e: {"combustion_efficiency": e[0]},
           "combustion efficiency freed (shared): the share of the charge that burns, the released heat "
           "against the fuel's heating value")]))
