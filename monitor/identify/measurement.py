"""What the signal chain would report for a model trace: the measurement operator.

The chain does not sample omega at 1 deg: it sees edge times at the (nominal) tooth
angles, reconstructs omega(phi) = 1 / t'(phi) from local cubics through four edges
(``signal.resample.cubic_speed``; poor across the 18 deg gap, third order elsewhere) and
smooths the block average with a periodic smoothing spline of parameter lambda. For the
reference engine at 3000 rpm WOT this alone changes the trace by about 1e-3 rad/s rms
(combustion content up to order 14 on 6 deg teeth), which is of the order of the
signature of a 10 % form-factor change (~9e-3 rad/s rms). Comparing model and
measurement through the same operator removes that bias: the model trace is turned
into exact edge times (t = integral of dphi / omega) and passed through the same
reconstruction and the same smoothing (the chain reports its lambda per block).
Edges the engine file does not trust next to the gap (``wheel.unreliable_intervals_after_gap``
/ ``_before_gap``) are left out here exactly as the chain leaves them out.
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from ..engine.config import EngineConfig
from ..errors import MonitorError
from ..signal.resample import cubic_speed
from ..signal.smoothing import penalty_eigenvalues
from ..signal.sync import WheelLayout
from ..signal.wheel import trusted_edges

DEG = np.pi / 180.0


class MeasurementError(MonitorError):
    """A wheel description the measurement operator cannot use."""


class MeasurementOperator:
    """Callable: omega (720, 1 deg, crank angle) -> omega as the chain would report it."""

    def __init__(self, cfg: EngineConfig, smoothing_lambda: float = 0.0):
        lay = WheelLayout.from_config(cfg)
        raw = np.concatenate([np.mod(t0 + lay.tooth_angle_deg, 720.0) for t0 in lay.tooth0_crank_angle_deg])
        # physical tooth of each edge; the edges the engine file does not trust next to the
        # gap (wheel.unreliable_intervals_*) are left out, as the chain leaves them out
        tooth = np.tile(np.arange(lay.tooth_angle_deg.size), len(lay.tooth0_crank_angle_deg))
        use = trusted_edges(lay, int(getattr(cfg.wheel, "unreliable_intervals_after_gap", 0)),
                            int(getattr(cfg.wheel, "unreliable_intervals_before_gap", 0)))
        keep = use[tooth]
        raw, tooth = raw[keep], tooth[keep]
        order = np.argsort(raw, kind="stable")
        edges = raw[order]
        self.edges = np.concatenate([edges - 720.0, edges, edges + 720.0])
        self._n_teeth = int(lay.tooth_angle_deg.size)
        self._edge_tooth = np.tile(tooth[order], 3)
        self.grid = np.arange(720.0)
        self.lam = float(smoothing_lambda)
        self._filt = 1.0 / (1.0 + self.lam * penalty_eigenvalues(720, 1.0)) if self.lam > 0 else None

    def _edge_errors(self, tooth_error_deg: np.ndarray) -> np.ndarray:
        err = np.asarray(tooth_error_deg, dtype=float)
        if err.shape != (self._n_teeth,):
            raise MeasurementError(f"tooth_error_deg must have one value per tooth ({self._n_teeth}), "
                                   f"got shape {err.shape}")
        return err[self._edge_tooth]

    # staged form shared with other measurements (e.g. the real engine's interval means):
    # ``to_grid(sample(omega))`` is the reported trace, ``sample_angles_deg`` where the
    # samples sit; here the samples are the 1-deg grid itself
    @property
    def sample_angles_deg(self) -> np.ndarray:
        return self.grid

    def sample(self, omega_rad_s: np.ndarray) -> np.ndarray:
        return self(omega_rad_s)

    def to_grid(self, values: np.ndarray) -> np.ndarray:
        return values

    def __call__(self, omega_rad_s: np.ndarray, tooth_error_deg: np.ndarray | None = None) -> np.ndarray:
        """``tooth_error_deg`` (per physical tooth, tooth 0 first): the teeth sit at their
        nominal angles plus these errors, the reconstruction assumes the nominal ones (what
        an uncorrected chain reports for a wheel with those errors)."""
        om = np.asarray(omega_rad_s, dtype=float)
        slow = CubicSpline(np.arange(721.0), np.append(1.0 / om, 1.0 / om[0]), bc_type="periodic")
        tint = slow.antiderivative()
        per = float(tint(720.0))
        e = self.edges
        true = e if tooth_error_deg is None else e + self._edge_errors(tooth_error_deg)
        k = np.floor(true / 720.0)
        t = (tint(true - 720.0 * k) + k * per) * DEG
        out = cubic_speed(e, t, self.grid)
        if self._filt is not None:
            out = np.fft.irfft(np.fft.rfft(out) * self._filt, 720)
        return out
