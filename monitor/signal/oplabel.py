"""The operating mode (cranking, motored, fired) of averaged blocks, inferred from the speed.

Used where the recording lost the operating-point message that labels the data (a corrupt
chunk): the label is taken from the data, and the caller flags it as inferred. A pure
function of the blocks; no engine model.

Three cues, from the averaged crank speed on the 0..719 deg grid (crank angle 0 = cylinder
1 firing TDC):

* speed level: below ``cranking_max_rpm`` (600 rpm, as the node's default) the engine is
  cranking on the starter.
* asymmetry of the firing-order ripple about TDC: the relative speed ripple's component at
  the firing order (cylinders / 2 per revolution) is ``|z| cos(q theta + arg z)``. Compression
  and expansion of a motored cylinder, and the reciprocating inertia, give a torque odd
  about TDC, so a speed ripple even about TDC (arg z near 0 or 180 deg); combustion adds
  torque after TDC only and turns it. ``asymmetry_deg`` = the distance of arg z from 0 / 180
  deg (0..90).
* cycle-to-cycle scatter at the firing order: rms over cycles of (z_cycle - z_mean), over
  |z_mean|. A motored engine repeats its cycles; a fired one varies (the cyclic variability
  of combustion).

Measured on the bench (``recordings/`` and bench sessions, 60-2 wheel with production
errors, uncorrected): motored 1500 and 5000 rpm and cranking: asymmetry 2.4-9.6 deg, scatter
<= 0.001; fired 2000-3000 rpm (3 % COV of the form factor): asymmetry 31-68 deg, scatter
0.023-0.055. The limits below sit between. Not separable: fired operation without cyclic
variability (an ideal bench) at 4000-6000 rpm, where the inertia torque dominates the
firing-order ripple: asymmetry 0-5 deg, scatter <= 0.004, taken as motored.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: below this mean speed a block is cranking (the node's default ``cranking_max_rpm``)
CRANKING_MAX_RPM = 600.0
#: asymmetry of the firing-order ripple at or above which a block is fired (deg)
FIRED_ASYMMETRY_DEG = 20.0
#: cycle-to-cycle scatter (relative) at or above which a block is fired
FIRED_SCATTER = 0.01
#: a block is motored only with both below these
MOTORED_ASYMMETRY_DEG = 15.0
MOTORED_SCATTER = 0.005


@dataclass(frozen=True)
class ModeInference:
    """``mode``: "cranking", "motored", "fired", or None when the cues disagree or are
    missing (then the data must not be used as any phase). ``speed_rpm``: cycle-weighted mean
    speed; ``asymmetry_deg`` / ``scatter``: the cues (None where not measurable); ``reason``:
    one line for the finding."""

    mode: str | None
    speed_rpm: float
    asymmetry_deg: float | None
    scatter: float | None
    cycles: int
    reason: str
    block_modes: tuple = ()

    def to_json(self) -> dict:
        return {"mode": self.mode, "speed_rpm": self.speed_rpm, "asymmetry_deg": self.asymmetry_deg,
                "scatter": self.scatter, "cycles": self.cycles, "reason": self.reason,
                "block_modes": list(self.block_modes)}


def _relative(om: np.ndarray) -> np.ndarray:
    """om / (its linear trend) - 1, per row (a cycle's speed drift removed)."""
    om = np.atleast_2d(np.asarray(om, dtype=np.float64))
    x = np.arange(om.shape[1], dtype=np.float64)
    xc = x - x.mean()
    mean = om.mean(axis=1, keepdims=True)
    slope = (om - mean) @ xc / (xc @ xc)
    trend = mean + slope[:, None] * xc[None, :]
    return om / trend - 1.0


def firing_order_components(omega_rad_s: np.ndarray, cylinders: int) -> np.ndarray:
    """Complex amplitude z of the relative ripple at the firing order (cylinders / 2 per
    revolution) per row of ``omega_rad_s`` (n, 720) or (720,): r = Re(z e^{i q theta}) + ..."""
    r = _relative(omega_rad_s)
    theta = np.radians(np.arange(r.shape[1], dtype=np.float64) * 720.0 / r.shape[1])
    q = 0.5 * int(cylinders)
    return 2.0 * np.mean(r * np.exp(-1j * q * theta)[None, :], axis=1)


def infer_mode(blocks, cylinders: int, *, cranking_max_rpm: float = CRANKING_MAX_RPM) -> ModeInference:
    """The operating mode of ``blocks`` (averaged cycles of one phase, see the module
    docstring for the cues and their measured ranges). Each block is judged on its own
    first (``block_modes``): blocks that look like different phases (a segment that holds
    two, e.g. cranking and motored under one label) give no mode, with the blocks' modes in
    the reason; otherwise the mode they agree on, the cues from all of them together."""
    blocks = [b for b in blocks if int(b.cycles_used) > 0]
    per = tuple(_infer_group([b], cylinders, cranking_max_rpm).mode for b in blocks)
    decided = sorted({m for m in per if m is not None})
    res = _infer_group(blocks, cylinders, cranking_max_rpm)
    if len(decided) > 1:
        counts = ", ".join(f"{m} {per.count(m)}" for m in decided)
        return ModeInference(None, res.speed_rpm, None, None, res.cycles,
                             f"its blocks look like different phases ({counts} blocks)", per)
    if decided and res.mode != decided[0]:
        res = ModeInference(decided[0], res.speed_rpm, res.asymmetry_deg, res.scatter, res.cycles,
                            res.reason + f" (together; each block alone: {decided[0]})")
    return ModeInference(res.mode, res.speed_rpm, res.asymmetry_deg, res.scatter, res.cycles, res.reason, per)


def _infer_group(blocks, cylinders: int, cranking_max_rpm: float) -> ModeInference:
    """The rules of the module docstring on ``blocks`` taken together."""
    blocks = [b for b in blocks if int(b.cycles_used) > 0]
    if not blocks:
        return ModeInference(None, float("nan"), None, None, 0, "no complete cycle to infer the operating point from")
    w = np.array([b.cycles_used for b in blocks], dtype=np.float64)
    n = int(w.sum())
    rpm = float(np.sum(w * np.array([b.mean_speed_rpm for b in blocks])) / w.sum())
    if rpm < cranking_max_rpm:
        return ModeInference("cranking", rpm, None, None, n, f"mean speed {rpm:.0f} rpm < {cranking_max_rpm:.0f} rpm")
    cyc = np.concatenate([np.atleast_2d(b.cycle_omega_rad_s) for b in blocks])
    z = firing_order_components(cyc, cylinders)
    zm = complex(np.mean(z))
    if abs(zm) == 0.0:
        return ModeInference(None, rpm, None, None, n, "no firing-order ripple")
    ang = abs(np.degrees(np.angle(zm)))
    asym = float(min(ang, 180.0 - ang))
    scatter = float(np.sqrt(np.mean(np.abs(z - zm) ** 2)) / abs(zm)) if z.size >= 3 else None
    cues = (f"mean speed {rpm:.0f} rpm, firing-order ripple {abs(zm):.2e} at {asym:.1f} deg from symmetric about TDC"
            + (f", cycle-to-cycle scatter {scatter:.3f}" if scatter is not None else ", fewer than 3 cycles"))
    if asym >= FIRED_ASYMMETRY_DEG or (scatter is not None and scatter >= FIRED_SCATTER):
        return ModeInference("fired", rpm, asym, scatter, n, cues)
    if asym < MOTORED_ASYMMETRY_DEG and scatter is not None and scatter < MOTORED_SCATTER:
        return ModeInference("motored", rpm, asym, scatter, n, cues)
    return ModeInference(None, rpm, asym, scatter, n, cues + ": neither clearly motored nor fired")


__all__ = ["ModeInference", "infer_mode", "firing_order_components", "CRANKING_MAX_RPM"]
