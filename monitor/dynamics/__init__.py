"""Crank dynamics: angle-dependent inertia, gas torque, angle-resolved friction, omega(phi).

Entry point: :func:`simulate_crank` (pressures of every cylinder -> crank speed over a
720 deg cycle), :func:`tooth_times_s` (crank speed -> tooth passing times).
"""
from .crank import (CrankModel, CrankResult, DynamicsError, simulate_crank, tooth_times_s,
                    wheel_edge_angles_deg)
from .friction import (GROUPS, BearingTable, CamLobe, FrictionModelError, FrictionParams, cam_lobes,
                       chen_flynn_fmep_pa, friction_torques, ocvirk_eccentricity, ocvirk_friction_torque_nm,
                       ocvirk_load_n)
from .inertia import InertiaParams, engine_inertia, total_inertia
from .torque import PressureTraceError, gas_torque, gas_torque_per_cylinder, phase_to_crank_angle


def plot_friction_png(*args, **kwargs):
    """See :func:`monitor.dynamics.plot.plot_friction_png` (imports matplotlib on first use).

    Parameters
    ----------
    *args, **kwargs
        Passed on to :func:`monitor.dynamics.plot.plot_friction_png` (result, path, title,
        dpi).

    Returns
    -------
    pathlib.Path
        The PNG path written.
    """
    from .plot import plot_friction_png as _plot

    return _plot(*args, **kwargs)


__all__ = [
    "CrankModel", "CrankResult", "DynamicsError", "simulate_crank", "tooth_times_s", "wheel_edge_angles_deg",
    "GROUPS", "BearingTable", "CamLobe", "FrictionModelError", "FrictionParams", "cam_lobes", "chen_flynn_fmep_pa",
    "friction_torques", "ocvirk_eccentricity", "ocvirk_friction_torque_nm", "ocvirk_load_n",
    "InertiaParams", "engine_inertia", "total_inertia",
    "PressureTraceError", "gas_torque", "gas_torque_per_cylinder", "phase_to_crank_angle",
    "plot_friction_png",
]
