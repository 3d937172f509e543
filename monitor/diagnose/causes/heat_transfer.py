"""Heat transfer: the Woschni heat-transfer factor CF_alpha_w freed (shared by the cylinders)."""
from . import Cause, extend, register

register(Cause(("heat_transfer",), 8, specs=lambda dx: [
    extend(dx.base, dx.base_x, "heat_transfer", {"cf_heat": (1.0, 0.3, 3.0)}, lambda e: {"cf_heat": e[0]},
           "heat-transfer factor CF_alpha_w freed (shared)")]))
