"""One-degree-of-freedom crank dynamics over a 720 deg cycle: omega(phi) from cylinder pressures.

Equation of motion of the rigid crank train (paper eq. 15; energy form verified symbolically):

    J(phi) phi'' + 1/2 J'(phi) phi'^2 = T_G(phi) - T_F(phi, omega) - T_L,

with J(phi) from :mod:`.inertia` (reciprocating inertia enters only here), T_G from
:mod:`.torque` and T_F from :mod:`.friction`. Multiplying by omega = phi' gives the exact
energy form d/dphi [1/2 J(phi) omega^2] = T_G - T_F - T_L, which is integrated in the
angle domain: E(phi) = 1/2 J omega^2, E_{k+1} = E_k + h (T_k + T_{k+1})/2 (the trapezoid rule
is exact for a torque that varies linearly between the samples), omega_k = sqrt(2 E_k / J_k).

Steady state: for a periodic solution the cycle integral of the torque must vanish, which
fixes the load torque T_L = mean(T_G - T_F) (reported as ``load_torque_nm``); the free
constant E_0 is chosen so that the cycle-mean speed (720 deg over the cycle time
integral dphi/omega) equals the requested speed. With a load torque given by the caller
the same E_0 condition is used and omega(720) - omega(0) is reported as the drift per
cycle. Friction depends on omega, so the solution is iterated (fixed point: friction from
the previous omega trace, starting from a frictionless pre-pass) until a pass changes omega
by less than ``tol`` (relative, default 1e-8). The map contracts strongly: at 3000 rpm WOT a
pass shrinks the change by ~1e-4 (2 friction passes), cranking at 250 rpm needs 3 passes,
at 100 rpm ~9 (a pass shrinks the change by ~0.1-0.2); near a stall (the speed dipping
towards zero over compression) it stops converging and a DynamicsError says so.

Motored and cranking operation are the same equations with the motored pressures (ignition
off); the driving torque of the starter or dynamometer is then -T_L (``drive_torque_nm``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..engine.config import EngineConfig
from . import friction as fr
from .friction import GROUPS, N_GROUPS, OCVIRK_TABLE, FrictionParams, friction_pass, ring_prepare
from .inertia import InertiaParams, total_inertia
from .torque import DEFAULT_CRANKCASE_PRESSURE_PA, as_pressure_array, gas_torque_per_cylinder, phase_to_crank_angle
from ..errors import MonitorError

MODES = ("fired", "motored", "cranking")
FRICTION_MODELS = ("detailed", "chen_flynn", "none")
RPM = 2.0 * math.pi / 60.0


class DynamicsError(MonitorError):
    """Inputs the crank dynamics cannot solve for, or a solution that did not converge."""


@dataclass(frozen=True)
class CrankModel:
    """Everything about the crank train that does not depend on pressures or speed, on the grid."""

    cfg: EngineConfig
    n_samples: int
    crank_angle_rad: np.ndarray
    inertia_kgm2: np.ndarray  # J(phi), whole rigid train
    dinertia_kgm2_rad: np.ndarray  # dJ/dphi
    inertia: InertiaParams
    friction: FrictionParams
    kin: np.ndarray  # (N, n_cyl, N_KIN) kinematics per node and cylinder
    cam_node: np.ndarray  # (n_act,) node index of each active cam contact
    cam_data: np.ndarray  # (n_act, N_CAM) cam-contact data
    gas_lever_m3: np.ndarray  # (n_cyl, N): A_p s'(phi - phi_TDC,i), gas torque = (p - p_cc) * lever
    shifts: np.ndarray  # (n_cyl,) firing offsets in samples (int64), or -1 if not a whole number
    crankcase_pressure_pa: float

    @classmethod
    def build(cls, cfg: EngineConfig, n_samples: int = 720,
              crankcase_pressure_pa: float = DEFAULT_CRANKCASE_PRESSURE_PA) -> "CrankModel":
        """Prepare the crank train on a grid of ``n_samples`` nodes over 720 deg.

        Parameters
        ----------
        cfg : EngineConfig
            The engine.
        n_samples : int, optional
            Nodes per cycle (>= 72), default 720 (1 deg).
        crankcase_pressure_pa : float, optional
            Crankcase pressure, in pascals (>= 0); default 1e5.

        Returns
        -------
        CrankModel
            Inertia J(phi) [kg m^2] and dJ/dphi [kg m^2/rad], friction parameters, kinematics,
            cam contacts and gas-torque levers A_p s' [m^3] on the grid.

        Raises
        ------
        TypeError
            If ``cfg`` is not an EngineConfig.
        DynamicsError
            For a bad grid size or crankcase pressure.
        """
        if not isinstance(cfg, EngineConfig):
            raise TypeError(f"expected an EngineConfig, got {type(cfg).__name__}")
        if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 72:
            raise DynamicsError(f"n_samples must be an integer >= 72, got {n_samples!r}")
        if not math.isfinite(crankcase_pressure_pa) or crankcase_pressure_pa < 0:
            raise DynamicsError(f"crankcase_pressure_pa must be finite and >= 0, got {crankcase_pressure_pa}")
        phi = np.arange(int(n_samples)) * (4.0 * math.pi / n_samples)
        ip = InertiaParams.from_config(cfg)
        j, dj = total_inertia(ip, phi)
        fpar = FrictionParams.from_config(cfg, None, crankcase_pressure_pa)
        kin, cam_node, cam_data = fr.node_geometry(cfg, fpar, phi)
        lever = np.ascontiguousarray(kin[:, :, fr.K_S1].T * cfg.engine.piston_area_m2)
        step = 720.0 / n_samples
        shifts = []
        for off in cfg.engine.firing_tdc_deg:
            k = round(off / step)
            shifts.append(k % n_samples if abs(off / step - k) < 1e-9 else -1)
        return cls(cfg, int(n_samples), phi, j, dj, ip, fpar, kin, cam_node, cam_data, lever,
                   np.array(shifts, dtype=np.int64),
                   float(crankcase_pressure_pa))

    @property
    def step_rad(self) -> float:
        """Grid step 4 pi / n_samples, in radians."""
        return 4.0 * math.pi / self.n_samples


@dataclass(frozen=True)
class CrankResult:
    """Crank speed and torques over one cycle on ``crank_angle_deg`` = 0, h, ..., 720 - h."""

    crank_angle_deg: np.ndarray
    omega_rad_s: np.ndarray
    omega_end_rad_s: float  # omega at 720 deg (= omega[0] for the periodic steady state)
    mean_speed_rpm: float
    load_torque_nm: float
    load_balanced: bool  # True: load_torque_nm was computed for a periodic solution
    drift_rad_s_per_cycle: float
    gas_torque_nm: np.ndarray  # total
    gas_torque_cyl_nm: np.ndarray  # (n_cyl, N)
    friction_torque_nm: np.ndarray  # total
    friction_groups_nm: dict[str, np.ndarray]
    inertia_kgm2: np.ndarray
    dinertia_kgm2_rad: np.ndarray
    fmep_pa: float
    fmep_groups_pa: dict[str, float]
    imep_pa: float  # net indicated, from the gas torque
    bmep_pa: float  # from the load torque
    friction_model: str
    mode: str
    iterations: int
    extra: dict = field(default_factory=dict)

    @property
    def drive_torque_nm(self) -> float:
        """Torque supplied by starter/dynamometer in motored or cranking operation (= -load)."""
        return -self.load_torque_nm

    @property
    def speed_fluctuation_pp(self) -> float:
        """(omega_max - omega_min) / omega_mean over the cycle (relative peak-to-peak)."""
        om = self.omega_rad_s
        return float((om.max() - om.min()) / (self.mean_speed_rpm * RPM))

    @property
    def kinetic_energy_j(self) -> np.ndarray:
        """Kinetic energy 1/2 J(phi) omega^2 of the rigid train at each node, in joules."""
        return 0.5 * self.inertia_kgm2 * self.omega_rad_s**2

    def to_json(self) -> dict:
        """The scalar results and the speed trace as JSON-able values.

        Returns
        -------
        dict
            Crank angle [deg] and omega [rad/s] lists, mean speed [rpm], load torque [N m], drift
            [rad/s per cycle], FMEP, IMEP and BMEP [Pa], friction model, mode and the relative
            peak-to-peak speed fluctuation.
        """
        return {
            "crank_angle_deg": self.crank_angle_deg.tolist(),
            "omega_rad_s": self.omega_rad_s.tolist(),
            "mean_speed_rpm": self.mean_speed_rpm,
            "load_torque_nm": self.load_torque_nm,
            "drift_rad_s_per_cycle": self.drift_rad_s_per_cycle,
            "fmep_pa": self.fmep_pa,
            "fmep_groups_pa": dict(self.fmep_groups_pa),
            "imep_pa": self.imep_pa,
            "bmep_pa": self.bmep_pa,
            "friction_model": self.friction_model,
            "mode": self.mode,
            "speed_fluctuation_pp": self.speed_fluctuation_pp,
        }


# --------------------------------------------------------------------------------------
# kernels
# --------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def energy_to_omega(de, j, h, t_target, e_init):
    """E_0 with h * trapz(1/omega) = t_target, omega_k = sqrt(2 (E_0 + dE_k)/J_k); returns E_0.

    Newton iteration on E_0 (kept above the floor -min dE_k where omega would vanish).

    Parameters
    ----------
    de : numpy.ndarray
        Kinetic-energy change from node 0, dE_k, in joules (length n + 1).
    j : numpy.ndarray
        Inertia J(phi_k), in kilogram square metres (length n; node n uses node 0).
    h : float
        Grid step, in radians.
    t_target : float
        Cycle time to reach, in seconds.
    e_init : float
        Starting value of E_0, in joules.

    Returns
    -------
    float
        Kinetic energy at node 0, E_0, in joules.

    References
    ----------
    Derived here: the energy form d/dphi (1/2 J omega^2) = T of the equation of motion
    (paper eq. 15; the identity was verified symbolically) fixes omega up to E_0, which the
    mean-speed condition determines.

    .. [1] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P, eq. 15.
    """
    n1 = de.shape[0]
    n = j.shape[0]
    de_min = de[0]
    for k in range(n1):
        if de[k] < de_min:
            de_min = de[k]
    floor = -de_min
    x = e_init
    if x <= floor:
        x = floor + abs(floor) * 1e-3 + 1e-9
    for _ in range(100):
        t = 0.0
        dt = 0.0
        for k in range(n1):
            wgt = 0.5 if (k == 0 or k == n1 - 1) else 1.0
            jk = j[k % n]
            om = math.sqrt(2.0 * (x + de[k]) / jk)
            t += wgt / om
            dt -= wgt / (jk * om * om * om)
        t *= h
        dt *= h
        f = t - t_target
        step = -f / dt
        xn = x + step
        if xn <= floor:
            xn = 0.5 * (x + floor)
        if abs(xn - x) <= 1e-15 * abs(xn) + 1e-300:
            x = xn
            break
        x = xn
    return x


@njit(cache=True, nogil=True)
def _solve_cycle(tg, j, h, omega_mean, fixed_load, t_load, mode, t_const, kin, cam_node, cam_data, p, fpar, rings,
                 tab_main, tab_be, base, max_iter, tol, omega, frg):
    """Fixed-point solution; omega (n+1) and frg (n+1, N_GROUPS) are outputs. Returns (T_L, iters, change)."""
    n = tg.shape[0]
    n1 = n + 1
    for k in range(n1):
        omega[k] = omega_mean
    de = np.empty(n1)
    tq = np.empty(n1)
    t_l = t_load
    t_target = 4.0 * math.pi / omega_mean
    e_guess = 0.0
    for k in range(n):
        e_guess += j[k]
    e_guess = 0.5 * e_guess / n * omega_mean * omega_mean
    change = 0.0
    it = 0
    n_pre = 1 if mode == 1 else 0
    ring_pre = np.empty((p.shape[0], p.shape[1], rings.shape[0], 3))
    if mode == 1:
        ring_prepare(p, fpar, rings, ring_pre)
    for it in range(1 - n_pre, max_iter + 1):
        # friction at the current omega trace (pass 0: a frictionless pre-pass for the shape);
        # periodic: node n is node 0
        if it == 0 or mode == 0:
            frg[:, :] = 0.0
        elif mode == 1:
            if fixed_load:
                friction_pass(kin, cam_node, cam_data, p, ring_pre, omega, fpar, tab_main, tab_be, base, frg)
            else:
                friction_pass(kin, cam_node, cam_data, p, ring_pre, omega[:n], fpar, tab_main, tab_be, base,
                              frg[:n])
        else:
            frg[:, :] = 0.0
            frg[:, 0] = t_const
        if not fixed_load:
            for q in range(N_GROUPS):
                frg[n, q] = frg[0, q]
        for k in range(n1):
            tf = 0.0
            for q in range(N_GROUPS):
                tf += frg[k, q]
            tq[k] = tg[k % n] - tf
        if not fixed_load:
            s = 0.0
            for k in range(n):
                s += tq[k]
            t_l = s / n
        de[0] = 0.0
        for k in range(n):
            de[k + 1] = de[k] + 0.5 * h * ((tq[k] - t_l) + (tq[k + 1] - t_l))
        if not fixed_load:
            de[n] = 0.0  # periodic: exact by construction of t_l (omega[n] = omega[0])
        e0 = energy_to_omega(de, j, h, t_target, e_guess - de.sum() / n1)
        e_guess = e0 + de.sum() / n1
        change = 0.0
        for k in range(n1):
            om = math.sqrt(2.0 * (e0 + de[k]) / j[k % n])
            c = abs(om - omega[k])
            if c > change:
                change = c
            omega[k] = om
        if not fixed_load:
            omega[n] = omega[0]
        change /= omega_mean
        if it >= 1 and (mode != 1 or change < tol):
            break
    return t_l, it, change



@njit(cache=True, nogil=True)
def _phase_and_gas_torque(arr, shifts, lever, pcc, p_nodes, tg_cyl, tg):
    """p_nodes[k, i] = arr[i, (k - shift_i) mod N]; gas torque per cylinder and total."""
    n_cyl, n = arr.shape
    for k in range(n):
        tg[k] = 0.0
    for i in range(n_cyl):
        sh = shifts[i]
        for k in range(n):
            q = k - sh
            if q < 0:
                q += n
            pk = arr[i, q]
            p_nodes[k, i] = pk
            t = (pk - pcc) * lever[i, k]
            tg_cyl[i, k] = t
            tg[k] += t


# --------------------------------------------------------------------------------------
# entry point
# --------------------------------------------------------------------------------------

def simulate_crank(cfg: EngineConfig | CrankModel, pressures_pa, speed_rpm: float, *,
                   load_torque_nm: float | None = None, drive_torque_nm: float | None = None,
                   friction_model: str = "detailed", friction_scales: dict | None = None,
                   mode: str = "fired", crankcase_pressure_pa: float | None = None,
                   tol: float = 1e-8, max_iter: int = 50) -> CrankResult:
    """Crank speed omega(phi) over one cycle from per-cylinder pressure traces.

    ``cfg``: the engine, or a prepared :class:`CrankModel` (reuse it in loops).
    ``pressures_pa``: (n_cyl, N) or a list of N-arrays, each on its own ``angle_atdc_deg``
    grid 0, 720/N, ... (N = 720: 1 deg). ``speed_rpm``: cycle-mean speed (720 deg divided by
    the cycle time). ``load_torque_nm``: None = the load that gives a periodic steady state
    (reported); a number = integrate one cycle with it and report the drift.
    ``drive_torque_nm``: the same as ``load_torque_nm = -drive_torque_nm`` (motored/cranking).
    ``friction_model``: "detailed" (angle resolved, by group), "chen_flynn" (constant mean
    torque) or "none". ``friction_scales``: {group: factor} overriding ``cfg.friction.*_scale``
    (groups ring, skirt, bearing, valvetrain, aux; "chen_flynn" for the mean-value model).

    Parameters
    ----------
    cfg : EngineConfig or CrankModel
        The engine, or a prepared crank model.
    pressures_pa : array_like or list of array_like
        Cylinder pressures, in pascals, each on its own grid (0 = its firing TDC).
    speed_rpm : float
        Cycle-mean crank speed, in revolutions per minute.
    load_torque_nm : float or None, optional
        Load torque, in newton metres; None for the periodic steady state.
    drive_torque_nm : float or None, optional
        Driving torque of starter or dynamometer, in newton metres (= -load).
    friction_model : {"detailed", "chen_flynn", "none"}, optional
        Friction model; default "detailed".
    friction_scales : dict or None, optional
        Group name to scale factor (dimensionless, >= 0).
    mode : {"fired", "motored", "cranking"}, optional
        Operating mode (labels the result; the equations are the same).
    crankcase_pressure_pa : float or None, optional
        Crankcase pressure, in pascals; default 1e5 (or the CrankModel's).
    tol : float, optional
        Relative change of omega that ends the friction/speed iteration, default 1e-8.
    max_iter : int, optional
        Maximum number of friction passes, default 50.

    Returns
    -------
    CrankResult
        omega [rad/s] on the grid, load torque [N m], gas and friction torques [N m] (by
        group), J and dJ/dphi, FMEP, IMEP and BMEP [Pa], iterations.

    Raises
    ------
    DynamicsError
        For bad inputs, a non-converging friction iteration (near a stall) or a speed that
        becomes non-positive.

    Notes
    -----
    Energy form of the one-degree-of-freedom equation of motion,
    d/dphi (1/2 J(phi) omega^2) = T_G - T_F - T_L, integrated with the trapezoid rule; the
    form was verified symbolically (derived here from Lagrange's equation). The periodic
    load torque and the mean-speed condition on E_0 are the project's choices. The
    Chen-Flynn constants are uncertain ([U], see
    :func:`monitor.dynamics.friction.chen_flynn_fmep_pa`).

    References
    ----------
    .. [1] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P, eq. 15.
    .. [2] K. E. Hafner, H. Maass, "Die Verbrennungskraftmaschine, Neue Folge", Springer,
           1984/1985 (dynamically equivalent crank train).
    """
    if mode not in MODES:
        raise DynamicsError(f"mode must be one of {MODES}, got {mode!r}")
    if friction_model not in FRICTION_MODELS:
        raise DynamicsError(f"friction_model must be one of {FRICTION_MODELS}, got {friction_model!r}")
    if isinstance(speed_rpm, bool) or not isinstance(speed_rpm, (int, float, np.floating, np.integer)) \
            or not math.isfinite(speed_rpm) or speed_rpm <= 0:
        raise DynamicsError(f"speed_rpm must be a finite number > 0, got {speed_rpm!r}")
    if load_torque_nm is not None and drive_torque_nm is not None:
        raise DynamicsError("give load_torque_nm or drive_torque_nm, not both")
    if drive_torque_nm is not None:
        load_torque_nm = -float(drive_torque_nm)
    if load_torque_nm is not None and (isinstance(load_torque_nm, bool) or not math.isfinite(load_torque_nm)):
        raise DynamicsError(f"load torque must be a finite number, got {load_torque_nm!r}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise DynamicsError(f"max_iter must be an integer >= 1, got {max_iter!r}")
    if not (isinstance(tol, (int, float)) and tol > 0):
        raise DynamicsError(f"tol must be > 0, got {tol!r}")

    if isinstance(cfg, CrankModel):
        model = cfg
        if crankcase_pressure_pa is not None and crankcase_pressure_pa != model.crankcase_pressure_pa:
            raise DynamicsError("crankcase_pressure_pa differs from the one the CrankModel was built with")
        arr = as_pressure_array(model.cfg, pressures_pa)
    elif isinstance(cfg, EngineConfig):
        arr = as_pressure_array(cfg, pressures_pa)
        model = _cached_model(cfg, arr.shape[1],
                              DEFAULT_CRANKCASE_PRESSURE_PA if crankcase_pressure_pa is None else crankcase_pressure_pa)
    else:
        raise TypeError(f"expected an EngineConfig or CrankModel, got {type(cfg).__name__}")
    ecfg = model.cfg
    n = model.n_samples
    if arr.shape[1] != n:
        raise DynamicsError(f"pressure traces have {arr.shape[1]} samples, the CrankModel {n}")
    n_cyl = arr.shape[0]
    tg_cyl = np.empty((n_cyl, n))
    tg = np.empty(n)
    p_nodes = np.empty((n, n_cyl))
    if np.all(model.shifts >= 0):
        _phase_and_gas_torque(arr, model.shifts, model.gas_lever_m3, model.crankcase_pressure_pa, p_nodes, tg_cyl, tg)
    else:
        p_crank = phase_to_crank_angle(ecfg, arr)
        tg_cyl[:] = gas_torque_per_cylinder(ecfg, p_crank, model.crankcase_pressure_pa)
        tg[:] = tg_cyl.sum(axis=0)
        p_nodes[:] = p_crank.T
    omega_mean = float(speed_rpm) * RPM

    t_const = 0.0
    mode_code = 0
    fvec = model.friction.vector
    if friction_model == "detailed":
        mode_code = 1
        fvec = model.friction.with_scales(friction_scales)
    elif friction_model == "chen_flynn":
        mode_code = 2
        sc = fr.check_scales(friction_scales, ("chen_flynn",))
        pmax = float(np.mean(arr.max(axis=1)))
        fmep_cf = fr.chen_flynn_fmep_pa(ecfg, pmax, float(speed_rpm)) * sc.get("chen_flynn", 1.0)
        t_const = fr.mean_torque_from_mep_nm(ecfg, fmep_cf)
    else:
        fr.check_scales(friction_scales, ())

    omega = np.empty(n + 1)
    frg = np.empty((n + 1, N_GROUPS))
    fp = model.friction
    t_l, iters, change = _solve_cycle(
        tg, model.inertia_kgm2, model.step_rad, omega_mean, load_torque_nm is not None,
        0.0 if load_torque_nm is None else float(load_torque_nm), mode_code, t_const, model.kin, model.cam_node,
        model.cam_data,
        p_nodes, fvec, fp.rings, fp.main.table, fp.bigend.table, OCVIRK_TABLE, int(max_iter), float(tol),
        omega, frg)
    if mode_code == 1 and not change < tol:
        dip = float(np.min(omega) / omega_mean)
        hint = (f"; the speed dips to {100 * dip:.0f} % of the mean: the crank nearly stalls (raise speed_rpm)"
                if dip < 0.3 else "")
        raise DynamicsError(f"friction/speed iteration did not converge in {max_iter} passes "
                            f"(last relative change {change:.3e}, tol {tol:.1e}){hint}")
    if not np.all(np.isfinite(omega)) or np.any(omega <= 0):
        raise DynamicsError("the crank speed became non-positive: the load/drive torque cannot be sustained")

    vtot = ecfg.engine.displacement_m3 * ecfg.engine.cylinders
    w = np.ones(n + 1)
    w[0] = w[-1] = 0.5
    h = model.step_rad

    def mep(trace_n1: np.ndarray) -> float:
        return float(h * np.dot(w, trace_n1) / vtot)

    if friction_model == "chen_flynn":
        groups = {"chen_flynn": frg[:n, 0].copy()}
        fmep_groups = {"chen_flynn": mep(frg[:, 0])}
    elif friction_model == "none":
        groups, fmep_groups = {}, {}
    else:
        groups = {g: frg[:n, q].copy() for q, g in enumerate(GROUPS)}
        fmep_groups = {g: mep(frg[:, q]) for q, g in enumerate(GROUPS)}
    ftot_n1 = frg.sum(axis=1)
    tg_n1 = np.append(tg, tg[0])
    # cycle-mean speed actually reached (trapezoid of dphi/omega)
    t_cycle = h * np.dot(w, 1.0 / omega)
    return CrankResult(
        crank_angle_deg=np.arange(n) * (720.0 / n),
        omega_rad_s=omega[:n].copy(),
        omega_end_rad_s=float(omega[n]),
        mean_speed_rpm=float(4.0 * math.pi / t_cycle / RPM),
        load_torque_nm=float(t_l),
        load_balanced=load_torque_nm is None,
        drift_rad_s_per_cycle=float(omega[n] - omega[0]),
        gas_torque_nm=tg,
        gas_torque_cyl_nm=tg_cyl,
        friction_torque_nm=ftot_n1[:n].copy(),
        friction_groups_nm=groups,
        inertia_kgm2=model.inertia_kgm2,
        dinertia_kgm2_rad=model.dinertia_kgm2_rad,
        fmep_pa=mep(ftot_n1),
        fmep_groups_pa=fmep_groups,
        imep_pa=mep(tg_n1),
        bmep_pa=float(4.0 * math.pi * t_l / vtot),
        friction_model=friction_model,
        mode=mode,
        iterations=int(iters),
        extra={"t_cycle_s": float(t_cycle), "last_change": float(change), "friction_end_nm": float(ftot_n1[n])},
    )


_MODEL_CACHE: dict[tuple, CrankModel] = {}
_ID_CACHE: dict[tuple, tuple] = {}


def _model_key(cfg: EngineConfig, n_samples: int, pcc: float) -> tuple:
    """What a CrankModel depends on: everything but the compression ratio, fuel, walls and model tables."""
    eng = dataclasses.replace(cfg.engine, compression_ratio=0.0, name="")
    return (eng, cfg.valves, cfg.masses, cfg.inertia, cfg.friction, int(n_samples), float(pcc))


def _cached_model(cfg: EngineConfig, n_samples: int, pcc: float) -> CrankModel:
    """One CrankModel per crank-train description (so that fits which change e.g. the compression
    ratio do not rebuild it; building takes a few ms); the cache keeps at most 16 entries."""
    fast = _ID_CACHE.get((id(cfg), n_samples, pcc))
    if fast is not None and fast[0] is cfg:
        return fast[1]
    key = _model_key(cfg, n_samples, pcc)
    m = _MODEL_CACHE.get(key)
    if m is None:
        if len(_MODEL_CACHE) >= 16:
            _MODEL_CACHE.pop(next(iter(_MODEL_CACHE)))
        m = CrankModel.build(cfg, n_samples, pcc)
        _MODEL_CACHE[key] = m
    if len(_ID_CACHE) >= 64:
        _ID_CACHE.clear()
    _ID_CACHE[(id(cfg), n_samples, pcc)] = (cfg, m)
    return m


# --------------------------------------------------------------------------------------
# tooth times
# --------------------------------------------------------------------------------------

def wheel_edge_angles_deg(cfg: EngineConfig) -> np.ndarray:
    """Crank angles [deg, 0..720) of the falling edges of the real teeth over one cycle, sorted.

    Tooth j of a revolution (j = 0 the first tooth after the gap) has its edge at
    -first_tooth_to_tdc1_deg + j 360/teeth (+360 for the second revolution); the
    ``missing`` positions before the first tooth carry no edge.

    Parameters
    ----------
    cfg : EngineConfig
        The engine (``cfg.wheel``: teeth, missing teeth, first tooth to TDC 1).

    Returns
    -------
    numpy.ndarray
        Edge angles of a nominal (error-free) wheel, in degrees, sorted.

    References
    ----------
    No formula: the nominal wheel geometry of the engine file (a convention of the project).
    """
    w = cfg.wheel
    pitch = 360.0 / w.teeth
    j = np.arange(w.teeth - w.missing)
    one = -w.first_tooth_to_tdc1_deg + j * pitch
    both = np.concatenate([one, one + 360.0])
    return np.sort(np.mod(both, 720.0))


def tooth_times_s(result: CrankResult | tuple, edge_angles_deg, *, n_cycles: int = 1,
                  t0_s: float = 0.0) -> np.ndarray:
    """Times [s] at which the crank passes the given angles: t = t0 + integral dphi/omega from phi = 0.

    ``result``: a :class:`CrankResult` or a tuple (crank_angle_deg, omega_rad_s[, omega_end_rad_s])
    on a uniform grid over 720 deg. With a CrankResult, 1/omega is a cubic Hermite
    interpolant between the samples, its slopes from the equation of motion
    d omega/d phi = (T - 1/2 J' omega^2)/(J omega) (error ~h^4); with a bare trace it is
    linear (the trapezoid rule). Over a whole cycle both give the same cycle time.
    ``edge_angles_deg``: angles in [0, 720), increasing; for ``n_cycles`` > 1 the cycle repeats
    (only for a periodic trace: drift below 1e-9 relative). Returns n_cycles * len(edges) times.

    Parameters
    ----------
    result : CrankResult or tuple
        The crank speed over one cycle, omega in radians per second on a grid in degrees.
    edge_angles_deg : array_like
        Crank angles of the tooth edges, in degrees, strictly increasing in [0, 720).
    n_cycles : int, optional
        Number of cycles to repeat (periodic traces only), default 1.
    t0_s : float, optional
        Time at crank angle 0 of the first cycle, in seconds; default 0.

    Returns
    -------
    numpy.ndarray
        Passing times, in seconds, length n_cycles * len(edge_angles_deg).

    Raises
    ------
    DynamicsError
        For a bad trace, bad edge angles or a non-periodic trace with n_cycles > 1.

    References
    ----------
    Derived here: the time integral of 1/omega with the slopes of the equation of motion
    (paper eq. 15).

    .. [1] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
           analysis of the instantaneous crankshaft angular speed", Thermal Science,
           DOI 10.2298/TSCI120907006P, eq. 15.
    """
    slopes = None
    if isinstance(result, CrankResult):
        ang, om, om_end = result.crank_angle_deg, result.omega_rad_s, result.omega_end_rad_s
        torque = result.gas_torque_nm - result.friction_torque_nm - result.load_torque_nm
        domega = (torque - 0.5 * result.dinertia_kgm2_rad * om**2) / (result.inertia_kgm2 * om)
        g1 = -domega / om**2  # d(1/omega)/dphi
        # the end node (720 deg) has the geometry and gas torque of node 0, its own speed
        f_end = torque[0] + result.friction_torque_nm[0] - _end_friction(result)
        d_end = (f_end - 0.5 * result.dinertia_kgm2_rad[0] * om_end**2) / (result.inertia_kgm2[0] * om_end)
        slopes = np.append(g1, -d_end / om_end**2)
    else:
        if len(result) not in (2, 3):
            raise DynamicsError("result must be a CrankResult or (crank_angle_deg, omega_rad_s[, omega_end])")
        ang = np.asarray(result[0], dtype=np.float64)
        om = np.asarray(result[1], dtype=np.float64)
        om_end = float(result[2]) if len(result) == 3 else float(om[0])
    n = om.size
    if ang.shape != om.shape or n < 2:
        raise DynamicsError("crank_angle_deg and omega_rad_s must be equal-length 1-D arrays")
    step = 720.0 / n
    if not np.allclose(ang, np.arange(n) * step, atol=1e-9):
        raise DynamicsError("crank_angle_deg must be the uniform grid 0, 720/N, ..., 720 - 720/N")
    if np.any(~np.isfinite(om)) or np.any(om <= 0) or not om_end > 0:
        raise DynamicsError("omega_rad_s must be finite and > 0")
    edges = np.atleast_1d(np.asarray(edge_angles_deg, dtype=np.float64))
    if edges.ndim != 1 or np.any(~np.isfinite(edges)) or np.any(edges < 0) or np.any(edges >= 720.0):
        raise DynamicsError("edge_angles_deg must be finite angles in [0, 720)")
    if np.any(np.diff(edges) <= 0):
        raise DynamicsError("edge_angles_deg must be strictly increasing")
    if isinstance(n_cycles, bool) or not isinstance(n_cycles, int) or n_cycles < 1:
        raise DynamicsError(f"n_cycles must be an integer >= 1, got {n_cycles!r}")
    if n_cycles > 1 and abs(om_end - om[0]) > 1e-9 * om[0]:
        raise DynamicsError("the trace is not periodic (drift per cycle); cannot repeat it over several cycles")
    g = np.append(1.0 / om, 1.0 / om_end)
    h = math.radians(step)
    m = np.zeros(n + 1) if slopes is None else h * slopes  # slopes per unit of the interval fraction
    seg = h * (0.5 * (g[1:] + g[:-1]) + (m[:-1] - m[1:]) / 12.0)
    t_nodes = np.concatenate([[0.0], np.cumsum(seg)])
    u = edges / step
    k = np.minimum(np.floor(u).astype(np.int64), n - 1)
    x = u - k
    x2, x3, x4 = x * x, x**3, x**4
    part = h * (g[k] * (x - x3 + 0.5 * x4) + m[k] * (0.5 * x2 - 2.0 * x3 / 3.0 + 0.25 * x4)
                + g[k + 1] * (x3 - 0.5 * x4) + m[k + 1] * (-x3 / 3.0 + 0.25 * x4))
    t_one = t_nodes[k] + part
    t_cycle = t_nodes[-1]
    reps = (np.arange(n_cycles)[:, None] * t_cycle + t_one[None, :]).ravel()
    return t0_s + reps


def _end_friction(result: CrankResult) -> float:
    """Friction torque at the 720 deg node (= node 0 for a periodic result)."""
    return float(result.extra.get("friction_end_nm", result.friction_torque_nm[0]))
