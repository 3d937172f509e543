"""The true sensor-wheel motion of one stretch of a bench session, as the edge synthesiser wants it.

The dynamics deliver, at nodes of the sensor angle phi_i (deg, strictly increasing): the
time t_i, the slowness g_i = dt/dphi = 1/omega and its derivative g'_i = d2t/dphi2 =
-(domega/dt)/omega^3 (from the equation of motion at the node). Between nodes the
slowness is the cubic Hermite interpolant of (g, g'), and t(phi) is its exact integral
(a quartic): over a whole interval that is t_i + h (g_i + g_i+1)/2 + h^2 (g'_i - g'_i+1)/12,
the end-corrected trapezoid rule, which is how the integrators compute the node times.
So t(phi) is C1 with a C1 slowness, and node times are reproduced exactly.

:class:`HermiteMotion` implements the motion protocol of
:func:`monitor.bench.edges.synthesize_edges` (``start_crank_angle_deg``, ``time_at``,
``omega_at``); ``time_at`` returns *absolute* session time (s from the session start), so
edge ticks are latched from the absolute time and stay exact across stretches.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import MonitorError

DEG = math.pi / 180.0


class MotionError(MonitorError):
    """Angles outside a motion stretch, or nodes that are not a forward motion."""


class HermiteMotion:
    """Sensor motion between ``crank_angle_deg[0]`` and ``crank_angle_deg[-1]``.

    ``crank_angle_deg``: node angles (deg, strictly increasing); ``time_s``: node times (s,
    absolute); ``slowness_s_deg``: dt/dphi (s/deg, > 0); ``dslowness_s_deg2``: d2t/dphi2
    (s/deg^2).
    """

    def __init__(self, crank_angle_deg, time_s, slowness_s_deg, dslowness_s_deg2):
        x = np.ascontiguousarray(crank_angle_deg, dtype=np.float64)
        t = np.ascontiguousarray(time_s, dtype=np.float64)
        g = np.ascontiguousarray(slowness_s_deg, dtype=np.float64)
        dg = np.ascontiguousarray(dslowness_s_deg2, dtype=np.float64)
        if x.ndim != 1 or x.size < 2 or not (x.shape == t.shape == g.shape == dg.shape):
            raise MotionError("motion nodes must be 1-D arrays of equal length >= 2")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(t)) and np.all(np.isfinite(g)) and np.all(np.isfinite(dg))):
            raise MotionError("motion nodes must be finite")
        if np.any(np.diff(x) <= 0) or np.any(np.diff(t) <= 0) or np.any(g <= 0):
            raise MotionError("motion nodes must be a forward motion (angles and times increasing, slowness > 0)")
        self.x, self.t, self.g, self.dg = x, t, g, dg

    @property
    def start_crank_angle_deg(self) -> float:
        return float(self.x[0])

    @property
    def end_crank_angle_deg(self) -> float:
        return float(self.x[-1])

    def _locate(self, phi: np.ndarray):
        if phi.size and (phi.min() < self.x[0] - 1e-9 or phi.max() > self.x[-1] + 1e-9):
            raise MotionError(f"angles {phi.min():.6f}..{phi.max():.6f} deg outside the motion stretch "
                              f"{self.x[0]:.6f}..{self.x[-1]:.6f} deg")
        i = np.clip(np.searchsorted(self.x, phi, side="right") - 1, 0, self.x.size - 2)
        h = self.x[i + 1] - self.x[i]
        s = np.clip((phi - self.x[i]) / h, 0.0, 1.0)
        return i, h, s

    def time_at(self, crank_angle_deg) -> np.ndarray:
        """Absolute time (s) at which the sensor passes each angle."""
        phi = np.atleast_1d(np.asarray(crank_angle_deg, dtype=np.float64))
        i, h, s = self._locate(phi)
        s2 = s * s
        s3 = s2 * s
        s4 = s3 * s
        i00 = s - s3 + 0.5 * s4
        i10 = 0.5 * s2 - (2.0 / 3.0) * s3 + 0.25 * s4
        i01 = s3 - 0.5 * s4
        i11 = -s3 / 3.0 + 0.25 * s4
        j = i + 1
        return self.t[i] + h * (self.g[i] * i00 + h * self.dg[i] * i10 + self.g[j] * i01 + h * self.dg[j] * i11)

    def slowness_at(self, crank_angle_deg) -> np.ndarray:
        phi = np.atleast_1d(np.asarray(crank_angle_deg, dtype=np.float64))
        i, h, s = self._locate(phi)
        s2 = s * s
        s3 = s2 * s
        h00 = 2 * s3 - 3 * s2 + 1
        h10 = s3 - 2 * s2 + s
        h01 = -2 * s3 + 3 * s2
        h11 = s3 - s2
        j = i + 1
        return self.g[i] * h00 + h * self.dg[i] * h10 + self.g[j] * h01 + h * self.dg[j] * h11

    def omega_at(self, crank_angle_deg) -> np.ndarray:
        """True angular speed (rad/s) at each angle."""
        return DEG / self.slowness_at(crank_angle_deg)


def node_times(t0_s: float, x_deg: np.ndarray, g: np.ndarray, dg: np.ndarray) -> np.ndarray:
    """Node times of the end-corrected trapezoid rule (the exact integral of the Hermite slowness)."""
    h = np.diff(x_deg)
    inc = 0.5 * h * (g[1:] + g[:-1]) + h * h * (dg[:-1] - dg[1:]) / 12.0
    return t0_s + np.concatenate([[0.0], np.cumsum(inc)])
