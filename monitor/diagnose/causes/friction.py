"""Friction: the scale of all friction groups and of the piston rings' freed."""
from . import Cause, extend, register

register(Cause(("friction",), 2, specs=lambda dx: [
    extend(dx.base, dx.base_x, "friction", {"friction_level": (1.0, 0.3, 3.0), "friction_ring": (1.0, 0.2, 5.0)},
           lambda e: {"friction": {"level": e[0], "ring": e[1]}},
           "friction-group scale factors freed (all groups, piston rings)")]))
