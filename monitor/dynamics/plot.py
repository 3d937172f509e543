"""PNG figures of the crank dynamics (matplotlib, Agg canvas; no display needed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .crank import CrankResult, DynamicsError

GROUP_LABELS = {
    "ring": "piston rings",
    "skirt": "piston skirt",
    "bearing": "main + big-end bearings",
    "valvetrain": "cam-tappet contacts",
    "aux": "auxiliaries",
    "chen_flynn": "Chen-Flynn (mean value)",
}


def plot_friction_png(result: CrankResult, path: str | Path, *, title: str | None = None,
                      dpi: int = 120) -> Path:
    """Angle-resolved friction torque by group (and total) over the cycle, written as a PNG.

    Top panel: each group's torque and the total; bottom panel: the crank speed in rpm.
    Returns the path written.

    Parameters
    ----------
    result : CrankResult
        A crank-dynamics result with friction groups (not ``friction_model="none"``).
    path : str or pathlib.Path
        PNG file to write (parent directories are created).
    title : str or None, optional
        Figure title; default the speed, IMEP and friction model.
    dpi : int, optional
        Resolution, in dots per inch; default 120.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    TypeError
        If ``result`` is not a CrankResult.
    ValueError
        If the result has no friction groups.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not isinstance(result, CrankResult):
        raise TypeError(f"expected a CrankResult, got {type(result).__name__}")
    if not result.friction_groups_nm:
        raise DynamicsError("the result has no friction groups (friction_model='none')")
    path = Path(path)
    fig = Figure(figsize=(9.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    phi = result.crank_angle_deg
    for g, tr in result.friction_groups_nm.items():
        fmep = result.fmep_groups_pa.get(g, float("nan")) * 1e-5
        ax.plot(phi, tr, lw=1.2, label=f"{GROUP_LABELS.get(g, g)} ({fmep:.3f} bar)")
    ax.plot(phi, result.friction_torque_nm, color="k", lw=1.6,
            label=f"total (FMEP {result.fmep_pa * 1e-5:.3f} bar)")
    ax.set_ylabel("friction torque [N m]")
    ax.set_ylim(min(0.0, float(np.min(result.friction_torque_nm))), 1.45 * float(np.max(result.friction_torque_nm)))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", ncol=3)
    ax.set_title(title or f"friction torque by group, {result.mean_speed_rpm:.0f} rpm, "
                          f"IMEP {result.imep_pa * 1e-5:.1f} bar ({result.friction_model})")
    ax2.plot(phi, result.omega_rad_s * 60.0 / (2.0 * np.pi), color="tab:blue", lw=1.2)
    ax2.set_ylabel("speed [rpm]")
    ax2.set_xlabel("crank angle [deg after cylinder 1 firing TDC]")
    ax2.set_xlim(0.0, 720.0)
    ax2.set_xticks(np.arange(0, 721, 90))
    ax2.grid(True, alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
