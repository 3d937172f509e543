"""Zero-dimensional two-zone SI cylinder over the full 720 deg cycle (paper eqs. 1-9).

The cycle is integrated in crank angle with a fixed-step classical Runge-Kutta scheme
(fixed step so that a least-squares fit sees a smooth model), from intake valve closing
(IVC) through compression, combustion, expansion, exhaust and intake back to IVC, and
repeated until the state at IVC is periodic (residual gas converged).

Zones and equations
-------------------
* One zone outside combustion: fresh charge (fuel vapour + air) mixed with a mass
  fraction ``x_r`` of frozen combustion products (residual gas); the properties are
  mass-weighted from the NASA-9 tables of ``properties.GasTables``.
* Two zones from the start of combustion to exhaust valve opening: unburned (frozen
  composition, temperature T_u) and burned (Olikara-Borman equilibrium, T_b) at a common
  pressure. The first law for each zone, the ideal-gas law and V_u + V_b = V give a
  linear 2x2 system for dT_b/dtheta and dp/dtheta once dT_u/dtheta is expressed through
  dp/dtheta (m_u cp_u dT_u = V_u dp - dQ_u + inflow terms; Pischinger-type two-zone
  balances); the pressure itself is recovered algebraically from the volume constraint,
  so the states can never violate it. The burn rate follows the Wiebe law applied to the
  mass still unburned: dm_b/dtheta = m_u (dx_b/dtheta)/(1 - x_b), which equals the usual
  m_c dx_b/dtheta without crevice flow and keeps m_u positive with it.
* Heat release is not a prescribed source: burned-zone energies are absolute (NASA
  enthalpies include formation), so chemical energy appears when mass crosses from the
  unburned to the burned zone at the unburned enthalpy.
* Wall heat: Woschni during gas exchange, Chang et al. for IVC-EVO, both times the
  correction factor ``cf_heat``; the flux of each zone uses its own temperature and its
  volume share of the wall area (a modelling choice).
* Crevice (Gatowski-type single volume at piston wall temperature in pressure equilibrium
  with the cylinder) and blow-by (ring-gap orifice to a 1 bar crankcase) in the closed
  part. Crevice gas flows out into the unburned zone while that zone holds more than 2 %
  of the charge, later into the burned zone (where it is burned: post-flame oxidation).
* Gas exchange: compressible valve flow (``flows``) from the intake (fresh charge at the
  intake state) and to/from the exhaust (back-flow = products at the exhaust
  temperature). Gas pushed back into the intake leaves the system (a simplification).

Angles: the kernel works in degrees of the cylinder's own cycle, 0 = its firing TDC,
valve events from ``cfg.valves`` (IVC = ``intake_close_deg``, EVO = ``exhaust_open_deg``).
Outputs are sampled every 1 deg on ``angle_atdc_deg`` = 0..719.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from . import combustion as comb
from .config import EngineConfig
from .flows import orifice_mass_flow_kg_s, valve_effective_area_m2, valve_lift_m
from .geometry import Geometry, dvolume_dphi_m3, volume_m3, wall_areas_m2
from .heat_transfer import (WOSCHNI_C1_HIGH_PRESSURE, WOSCHNI_C2_SI, chang_htc_w_m2k,
                            woschni_htc_w_m2k)
from .properties import burned_props, build_gas_tables, fresh_props, products_props

DEG = math.pi / 180.0
P_CRANKCASE_PA = 1.0e5

# ---- parameter vector layout (float64 array passed to the kernel) -------------------
(P_BORE, P_R, P_L, P_VC, P_AP, P_VD, P_OMEGA, P_CM,
 P_SOC, P_DUR, P_M, P_A, P_CF, P_CHANG, P_TWP, P_TWL, P_TWH,
 P_VCR, P_AGAP, P_PIN, P_TIN, P_PEX, P_TEX, P_IVO, P_IVC, P_EVO, P_EVC,
 P_DIN, P_DEX, P_LIN, P_LEX, P_CDIN, P_CDEX, P_NIN, P_NEX, P_HT, P_NPOLY,
 P_Y0, P_YF, P_LHV, P_REF_T, P_REF_P, P_REF_V, P_COMBUST) = range(44)
N_PAR = 44

# ---- state vector layout ------------------------------------------------------------
(S_MU, S_TU, S_XR, S_MB, S_TB, S_MCR, S_MBB, S_W, S_Q, S_HIN, S_HOUT, S_MIN, S_MOUT,
 S_HBB, S_QB, S_QCR) = range(16)
N_STATE = 16

# ---- recorded channels (per step) ---------------------------------------------------
(R_P, R_TU, R_TB, R_V, R_X, R_DQW, R_MU, R_MB, R_MCR, R_W) = range(10)
N_REC = 10


@njit(cache=True, nogil=True)
def _unburned(meta, fresh, prods, t, xr):
    uf, cvf, hf = fresh_props(meta, fresh, t)
    up, cvp, hp = products_props(meta, prods, t)
    r = (1.0 - xr) * meta[6] + xr * meta[7]
    u = (1.0 - xr) * uf + xr * up
    cv = (1.0 - xr) * cvf + xr * cvp
    return u, cv, r, up - uf


@njit(cache=True, nogil=True)
def _pressure_two_zone(meta, burned, v, mu, ru, tu, mb, tb, p_guess):
    """Pressure from V_u + V_b = V (R_b depends weakly on p: a few fixed-point steps)."""
    p = p_guess
    for _ in range(4):
        rb = burned_props(meta, burned, tb, p)[1]
        p_new = (mu * ru * tu + mb * rb * tb) / v
        if abs(p_new - p) < 1e-10 * p_new:
            p = p_new
            break
        p = p_new
    return p


@njit(cache=True, nogil=True)
def _wall_sum(par, theta):
    """sum_j A_j and sum_j A_j T_wj at crank angle theta [deg]."""
    phi = theta * DEG
    a_liner = wall_areas_m2(phi, par[P_BORE], par[P_R], par[P_L], par[P_VC], par[P_AP])[1]
    a_sum = 2.0 * par[P_AP] + a_liner
    at_sum = par[P_AP] * (par[P_TWP] + par[P_TWH]) + a_liner * par[P_TWL]
    return a_sum, at_sum


@njit(cache=True, nogil=True)
def _state_pressure(par, meta, fresh, prods, burned, theta, y, p_guess):
    v = volume_m3(theta * DEG, par[P_R], par[P_L], par[P_VC], par[P_AP])
    ru = (1.0 - y[S_XR]) * meta[6] + y[S_XR] * meta[7]
    if y[S_MB] > 0.0:
        return _pressure_two_zone(meta, burned, v, y[S_MU], ru, y[S_TU], y[S_MB], y[S_TB], p_guess)
    return y[S_MU] * ru * y[S_TU] / v


@njit(cache=True, nogil=True)
def _deriv_closed(par, meta, fresh, prods, burned, theta, y, dy, p_guess):
    """Closed part (IVC..EVO): one or two zones, crevice, blow-by. Returns p."""
    phi = theta * DEG
    v = volume_m3(phi, par[P_R], par[P_L], par[P_VC], par[P_AP])
    dv = dvolume_dphi_m3(phi, par[P_R], par[P_L], par[P_AP]) * DEG  # m^3/deg
    omega = par[P_OMEGA]
    dt_dth = DEG / omega  # s per deg
    mu, tu, xr, mb, tb = y[S_MU], y[S_TU], y[S_XR], y[S_MB], y[S_TB]
    uu, cvu, ru, _du_dx = _unburned(meta, fresh, prods, tu, xr)
    hu = uu + ru * tu
    cpu = cvu + ru
    two = mb > 0.0
    if two:
        p = _pressure_two_zone(meta, burned, v, mu, ru, tu, mb, tb, p_guess)
        ub, rb, ub_t, ub_p, rb_t, rb_p = burned_props(meta, burned, tb, p)
        hb = ub + rb * tb
        vb = mb * rb * tb / p
    else:
        p = mu * ru * tu / v
        ub = rb = ub_t = ub_p = rb_t = rb_p = hb = vb = 0.0
    vu = v - vb
    m_tot = mu + mb
    # ---- heat transfer (closed part: Chang, P_HT = 1, or Woschni 1967, P_HT = 2) ----
    q_u = 0.0
    q_b = 0.0
    if par[P_HT] > 0.0:
        t_bulk = p * v / (mu * ru + mb * rb)
        p_mot = par[P_REF_P] * (par[P_REF_V] / v) ** par[P_NPOLY]
        burning = theta >= par[P_SOC] and par[P_COMBUST] > 0.0
        if par[P_HT] > 1.5:
            hcoef = par[P_CF] * woschni_htc_w_m2k(par[P_BORE], p, t_bulk, par[P_CM], WOSCHNI_C1_HIGH_PRESSURE,
                                                  WOSCHNI_C2_SI if burning else 0.0, par[P_VD], par[P_REF_T],
                                                  par[P_REF_P], par[P_REF_V], p_mot)
        else:
            hcoef = par[P_CF] * chang_htc_w_m2k(v / par[P_AP], par[P_BORE], p, t_bulk, par[P_CM], burning, par[P_VD],
                                               par[P_REF_T], par[P_REF_P], par[P_REF_V], p_mot, par[P_CHANG])
        a_sum, at_sum = _wall_sum(par, theta)
        q_u = hcoef * (vu / v) * (a_sum * tu - at_sum) * dt_dth
        if two:
            q_b = hcoef * (vb / v) * (a_sum * tb - at_sum) * dt_dth
    # ---- combustion: mass from unburned to burned zone ----
    dm_burn = 0.0
    if par[P_COMBUST] > 0.0 and theta > par[P_SOC]:
        xb, rate = comb.wiebe_mfb_rate(theta, par[P_SOC], par[P_DUR], par[P_M], par[P_A])
        # P_COMBUST holds the combustion efficiency eta: eta x_b of the charge burns
        eta = par[P_COMBUST]
        dm_burn = mu * eta * rate / (1.0 - eta * xb) if eta * xb < 1.0 else 0.0
        if not two:
            dm_burn = 0.0  # the burned zone is created by the caller at y0
    # ---- blow-by (leaves at the state of the zone it comes from) ----
    bb_from_u = mu > 0.02 * m_tot or not two
    dm_bb = 0.0
    if par[P_AGAP] > 0.0 and p > P_CRANKCASE_PA:
        if bb_from_u:
            gam = cpu / cvu
            dm_bb = orifice_mass_flow_kg_s(par[P_AGAP], p, tu, P_CRANKCASE_PA, gam, ru) * dt_dth
        else:
            cvb = ub_t
            gam = (cvb + rb) / cvb
            dm_bb = orifice_mass_flow_kg_s(par[P_AGAP], p, tb, P_CRANKCASE_PA, gam, rb) * dt_dth
    # ---- crevice coefficient dm_cr = c dp ----
    c_cr = par[P_VCR] / (ru * par[P_TWP]) if par[P_VCR] > 0.0 else 0.0
    # assemble coefficient form: dm_u = Du0 + Du1 dp ; E_u = Eu0 + Eu1 dp ; dm_b = Db0 + Db1 dp ; F = F0 + F1 dp
    du0 = -dm_burn - (dm_bb if bb_from_u else 0.0)
    db0 = dm_burn - (0.0 if bb_from_u else dm_bb)
    uw, _cvw, _rw, _d = _unburned(meta, fresh, prods, par[P_TWP], xr)
    hw = uw + ru * par[P_TWP]
    f0 = (hu - hb) * dm_burn if two else 0.0
    dp = 0.0
    dtb = 0.0
    for attempt in range(2):
        outflow = attempt == 1
        du1 = -c_cr
        eu1 = 0.0
        db1 = 0.0
        f1 = 0.0
        if outflow:
            to_u = mu > 0.02 * m_tot or not two
            if to_u:
                eu1 = -c_cr * (hw - hu)
            else:
                du1 = 0.0
                db1 = -c_cr
                f1 = -c_cr * (hw - hb)
        a22 = ru * tu * du1 + (ru / cpu) * (vu + eu1) - vu
        b2 = p * dv - ru * tu * du0 - (ru / cpu) * (0.0 - q_u)
        if two:
            a11 = mb * (ub_t + tb * rb_t + rb)
            a12 = mb * (ub_p + tb * rb_p) - vb - f1
            a21 = mb * (tb * rb_t + rb)
            a22 += rb * tb * db1 + mb * tb * rb_p - vb
            b1 = -q_b + f0
            b2 -= rb * tb * db0
            det = a11 * a22 - a12 * a21
            dp = (a11 * b2 - a21 * b1) / det
            dtb = (b1 - a12 * dp) / a11
        else:
            dp = b2 / a22
            dtb = 0.0
        if dp >= 0.0 or c_cr == 0.0:
            break
    dtu = ((vu + eu1) * dp - q_u) / (mu * cpu)
    dy[S_MU] = du0 + du1 * dp
    dy[S_TU] = dtu
    dy[S_XR] = 0.0
    dy[S_MB] = db0 + db1 * dp
    dy[S_TB] = dtb
    dy[S_MCR] = c_cr * dp
    dy[S_MBB] = dm_bb
    dy[S_W] = p * dv
    dy[S_Q] = q_u + q_b
    dy[S_QB] = q_b
    dy[S_HIN] = 0.0
    dy[S_HOUT] = 0.0
    dy[S_MIN] = 0.0
    dy[S_MOUT] = 0.0
    dy[S_HBB] = dm_bb * (hu if bb_from_u else hb)
    # the crevice is isothermal at constant volume: the enthalpy that enters (h_u) or leaves
    # (h_w) beyond u_w dm is exchanged with its walls (Gatowski et al.)
    if c_cr > 0.0:
        dy[S_QCR] = c_cr * dp * ((hu - uw) if dp >= 0.0 else (hw - uw))
    else:
        dy[S_QCR] = 0.0
    return p


@njit(cache=True, nogil=True)
def _deriv_open(par, meta, fresh, prods, theta, y, dy):
    """Gas exchange (EVO..IVC): one open zone with valve flows. Returns p."""
    phi = theta * DEG
    v = volume_m3(phi, par[P_R], par[P_L], par[P_VC], par[P_AP])
    dv = dvolume_dphi_m3(phi, par[P_R], par[P_L], par[P_AP]) * DEG
    dt_dth = DEG / par[P_OMEGA]
    m, t, x = y[S_MU], y[S_TU], y[S_XR]
    u, cv, r, du_dx = _unburned(meta, fresh, prods, t, x)
    h = u + r * t
    p = m * r * t / v
    gam = (cv + r) / cv
    # intake valve
    lift_i = valve_lift_m(theta, par[P_IVO], par[P_IVC], par[P_LIN])
    a_i = valve_effective_area_m2(lift_i, par[P_DIN], par[P_CDIN], int(par[P_NIN]))
    lift_e = valve_lift_m(theta, par[P_EVO], par[P_EVC], par[P_LEX])
    a_e = valve_effective_area_m2(lift_e, par[P_DEX], par[P_CDEX], int(par[P_NEX]))
    m_in = 0.0  # kg/deg entering
    h_in_sum = 0.0  # sum h_in dm_in
    x_in_sum = 0.0  # sum x_in dm_in
    m_out = 0.0
    m_int_net = 0.0
    m_exh_net = 0.0
    if a_i > 0.0:
        uf, cvf, hf = fresh_props(meta, fresh, par[P_TIN])
        if par[P_PIN] > p:
            gf = (cvf + meta[6]) / cvf
            dm = orifice_mass_flow_kg_s(a_i, par[P_PIN], par[P_TIN], p, gf, meta[6]) * dt_dth
            m_in += dm
            h_in_sum += hf * dm
            m_int_net += dm
        else:
            dm = orifice_mass_flow_kg_s(a_i, p, t, par[P_PIN], gam, r) * dt_dth
            m_out += dm
            m_int_net -= dm
    if a_e > 0.0:
        if p > par[P_PEX]:
            dm = orifice_mass_flow_kg_s(a_e, p, t, par[P_PEX], gam, r) * dt_dth
            m_out += dm
            m_exh_net += dm
        else:
            upe, cvpe, hpe = products_props(meta, prods, par[P_TEX])
            gp = (cvpe + meta[7]) / cvpe
            dm = orifice_mass_flow_kg_s(a_e, par[P_PEX], par[P_TEX], p, gp, meta[7]) * dt_dth
            m_in += dm
            h_in_sum += hpe * dm
            x_in_sum += 1.0 * dm
            m_exh_net -= dm
    # heat transfer (Woschni, gas exchange constants)
    q = 0.0
    if par[P_HT] > 0.0:
        hcoef = par[P_CF] * woschni_htc_w_m2k(par[P_BORE], p, t, par[P_CM], 6.18, 0.0, par[P_VD], 1.0, 1.0, 1.0, p)
        a_sum, at_sum = _wall_sum(par, theta)
        q = hcoef * (a_sum * t - at_sum) * dt_dth
    dx = (x_in_sum - x * m_in) / m
    dt = (-p * dv - q + (h_in_sum - u * m_in) - r * t * m_out - m * du_dx * dx) / (m * cv)
    dy[S_MU] = m_in - m_out
    dy[S_TU] = dt
    dy[S_XR] = dx
    dy[S_MB] = 0.0
    dy[S_TB] = 0.0
    dy[S_MCR] = 0.0
    dy[S_MBB] = 0.0
    dy[S_W] = p * dv
    dy[S_Q] = q
    dy[S_QB] = 0.0
    dy[S_HIN] = h_in_sum
    dy[S_HOUT] = h * m_out
    dy[S_MIN] = m_int_net
    dy[S_MOUT] = m_exh_net
    dy[S_HBB] = 0.0
    dy[S_QCR] = 0.0
    return p


@njit(cache=True, nogil=True)
def _adiabatic_flame_t(meta, burned, h_target, p, t_guess):
    """Burned-gas temperature with h_b(T, p) = h_target (isobaric adiabatic combustion)."""
    t = t_guess
    for _ in range(50):
        ub, rb, ub_t, _ub_p, rb_t, _rb_p = burned_props(meta, burned, t, p)
        f = ub + rb * t - h_target
        fp = ub_t + rb + t * rb_t
        dt = f / fp
        t -= dt
        if t < 300.0:
            t = 300.0
        if abs(dt) < 1e-9 * t:
            break
    return t


@njit(cache=True, nogil=True)
def _merge_to_one_zone(par, meta, fresh, prods, burned, theta, y, p):
    """At EVO: burned + unburned + crevice excess -> one frozen zone, conserving U and mass."""
    mu, tu, xr, mb, tb = y[S_MU], y[S_TU], y[S_XR], y[S_MB], y[S_TB]
    uu = _unburned(meta, fresh, prods, tu, xr)[0]
    u_tot = mu * uu
    m_tot = mu
    xm = mu * xr
    if mb > 0.0:
        ub = burned_props(meta, burned, tb, p)[0]
        u_tot += mb * ub
        m_tot += mb
        xm += mb
    # crevice excess above its IVC content returns now (at wall temperature, unburned)
    excess = y[S_MCR] - par[P_YF]  # P_YF holds the crevice mass at IVC (see _run)
    if excess > 0.0:
        uw = _unburned(meta, fresh, prods, par[P_TWP], xr)[0]
        u_tot += excess * uw
        m_tot += excess
        xm += excess * xr
        y[S_MCR] -= excess
    x_new = xm / m_tot
    u_target = u_tot / m_tot
    t = tb if mb > 0.0 else tu
    for _ in range(60):
        u, cv, _r, _d = _unburned(meta, fresh, prods, t, x_new)
        dt = (u - u_target) / cv
        t -= dt
        if abs(dt) < 1e-10 * t:
            break
    y[S_MU] = m_tot
    y[S_TU] = t
    y[S_XR] = x_new
    y[S_MB] = 0.0
    y[S_TB] = 0.0


@njit(cache=True, nogil=True)
def _run(par, meta, fresh, prods, burned, y0, theta0, dth, n_steps, rec_every, evo_step, closed_only):
    """Integrate n_steps of RK4 from theta0; record every rec_every steps. Returns (y, rec, info, y_evo)."""
    n_rec = n_steps // rec_every + 1
    rec = np.full((N_REC, n_rec), np.nan)
    y = y0.copy()
    k1 = np.zeros(N_STATE)
    k2 = np.zeros(N_STATE)
    k3 = np.zeros(N_STATE)
    k4 = np.zeros(N_STATE)
    yt = np.zeros(N_STATE)
    info = np.zeros(8)  # [p_max, theta_pmax, burned_zone_start_theta, p_evo, ...]
    info[2] = np.nan
    y_evo = y0.copy()
    p = _state_pressure(par, meta, fresh, prods, burned, theta0, y, 1e5)
    closed = True
    ir = 0
    for i in range(n_steps + 1):
        th = theta0 + i * dth
        if i == evo_step and closed:
            y_evo[:] = y
            info[3] = p
            if not closed_only:
                _merge_to_one_zone(par, meta, fresh, prods, burned, th, y, p)
            closed = False
        # start of the burned zone: first step where the Wiebe argument exceeds y0
        if closed and par[P_COMBUST] > 0.0 and y[S_MB] == 0.0 and th > par[P_SOC]:
            if (th - par[P_SOC]) / par[P_DUR] >= par[P_Y0]:
                xb = comb.wiebe_mfb(th, par[P_SOC], par[P_DUR], par[P_M], par[P_A])
                mu, tu, xr = y[S_MU], y[S_TU], y[S_XR]
                uu, cvu, ru, _d = _unburned(meta, fresh, prods, tu, xr)
                mlump = mu * par[P_COMBUST] * xb
                tb = _adiabatic_flame_t(meta, burned, uu + ru * tu, p, 2200.0)
                y[S_MU] = mu - mlump
                y[S_MB] = mlump
                y[S_TB] = tb
                info[2] = th
        p = _state_pressure(par, meta, fresh, prods, burned, th, y, p)
        if i % rec_every == 0:
            phi = th * DEG
            rec[R_P, ir] = p
            rec[R_TU, ir] = y[S_TU]
            rec[R_TB, ir] = y[S_TB] if y[S_MB] > 0.0 else np.nan
            rec[R_V, ir] = volume_m3(phi, par[P_R], par[P_L], par[P_VC], par[P_AP])
            rec[R_MU, ir] = y[S_MU]
            rec[R_MB, ir] = y[S_MB]
            rec[R_MCR, ir] = y[S_MCR]
            rec[R_W, ir] = y[S_W]
            rec[R_DQW, ir] = y[S_Q]
            ir += 1
        if p > info[0]:
            info[0] = p
            info[1] = th
        if i == n_steps:
            break
        if closed:
            pg = p
            _deriv_closed(par, meta, fresh, prods, burned, th, y, k1, pg)
            for j in range(N_STATE):
                yt[j] = y[j] + 0.5 * dth * k1[j]
            _deriv_closed(par, meta, fresh, prods, burned, th + 0.5 * dth, yt, k2, pg)
            for j in range(N_STATE):
                yt[j] = y[j] + 0.5 * dth * k2[j]
            _deriv_closed(par, meta, fresh, prods, burned, th + 0.5 * dth, yt, k3, pg)
            for j in range(N_STATE):
                yt[j] = y[j] + dth * k3[j]
            _deriv_closed(par, meta, fresh, prods, burned, th + dth, yt, k4, pg)
        else:
            _deriv_open(par, meta, fresh, prods, th, y, k1)
            for j in range(N_STATE):
                yt[j] = y[j] + 0.5 * dth * k1[j]
            _deriv_open(par, meta, fresh, prods, th + 0.5 * dth, yt, k2)
            for j in range(N_STATE):
                yt[j] = y[j] + 0.5 * dth * k2[j]
            _deriv_open(par, meta, fresh, prods, th + 0.5 * dth, yt, k3)
            for j in range(N_STATE):
                yt[j] = y[j] + dth * k3[j]
            _deriv_open(par, meta, fresh, prods, th + dth, yt, k4)
        for j in range(N_STATE):
            y[j] += dth / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return y, rec, info, y_evo


# ======================================================================================
# Python API
# ======================================================================================


@dataclass(frozen=True)
class CycleInputs:
    """Operating point and combustion parameters of one cylinder cycle.

    ``form_factor`` / ``duration_deg`` None: start values from the Bonatesta and
    Lindstrom correlations (with the residual fraction of the converged cycle).
    ``soc_deg_atdc`` None: ignition + ``model.ignition_delay_deg``.
    ``combustion_efficiency``: the fraction of the trapped charge that burns (the Wiebe
    law x_b times it); the rest leaves unburned at exhaust valve opening (Heywood 1988,
    sec. 3.5: 0.95-0.98 for lean to stoichiometric SI engines); None:
    ``model.combustion_efficiency`` of the engine file.
    """

    speed_rpm: float = 3000.0
    intake_pressure_pa: float = 1.0e5
    intake_temperature_k: float = 305.0
    ignition_deg_btdc: float = 35.0
    lambda_: float = 1.0
    form_factor: float | None = None
    duration_deg: float | None = None
    soc_deg_atdc: float | None = None
    cf_heat: float = 1.0
    compression_ratio: float | None = None
    exhaust_pressure_pa: float | None = None
    fired: bool = True
    combustion_efficiency: float | None = None

    def validate(self) -> None:
        """Check the operating point and combustion inputs against their plausible ranges.

        Returns
        -------
        None

        Raises
        ------
        ValueError
            Naming the first field out of range.
        """
        checks = [
            (50.0 <= self.speed_rpm <= 10000.0, f"speed_rpm must be in [50, 10000], got {self.speed_rpm}"),
            (1e4 <= self.intake_pressure_pa <= 4e5, f"intake_pressure_pa must be in [1e4, 4e5], got {self.intake_pressure_pa}"),
            (200.0 <= self.intake_temperature_k <= 500.0, f"intake_temperature_k must be in [200, 500], got {self.intake_temperature_k}"),
            (-20.0 <= self.ignition_deg_btdc <= 70.0, f"ignition_deg_btdc must be in [-20, 70], got {self.ignition_deg_btdc}"),
            (0.7 <= self.lambda_ <= 1.5, f"lambda must be in [0.7, 1.5], got {self.lambda_}"),
            (self.form_factor is None or 0.0 < self.form_factor < 15.0, f"form_factor must be in (0, 15), got {self.form_factor}"),
            (self.duration_deg is None or 5.0 <= self.duration_deg <= 200.0, f"duration_deg must be in [5, 200], got {self.duration_deg}"),
            (0.0 < self.cf_heat <= 10.0, f"cf_heat must be in (0, 10], got {self.cf_heat}"),
            (self.compression_ratio is None or 2.0 < self.compression_ratio < 30.0, f"compression_ratio must be in (2, 30), got {self.compression_ratio}"),
            (self.combustion_efficiency is None or 0.5 <= self.combustion_efficiency <= 1.0,
             f"combustion_efficiency must be in [0.5, 1], got {self.combustion_efficiency}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise comb.ModelInputError(msg)


@dataclass(frozen=True)
class ModelOptions:
    """Numerical and physical switches of the cycle model."""

    step_deg: float = 0.5
    heat_transfer: bool = True
    crevice: bool = True
    blowby: bool = True
    max_cycles: int = 12
    tol_rel: float = 1e-8
    closed_only: bool = False  # integrate IVC..EVO only (from a given IVC state)
    n_poly_motored: float = 1.33
    burned_zone_start_steps: float = 3.0


@dataclass
class CycleResult:
    """One simulated cycle: traces on 0..719 deg after firing TDC and scalar results (SI).

    Pressures and mean effective pressures in Pa, temperatures in K, volume in m^3, masses
    in kg, heat rates in J/deg, angles in degrees after firing TDC.
    """

    angle_atdc_deg: np.ndarray
    pressure_pa: np.ndarray
    temperature_unburned_k: np.ndarray
    temperature_burned_k: np.ndarray
    volume_m3: np.ndarray
    mass_fraction_burned: np.ndarray
    heat_release_rate_j_deg: np.ndarray
    heat_loss_rate_j_deg: np.ndarray
    mass_unburned_kg: np.ndarray
    mass_burned_kg: np.ndarray
    mass_crevice_kg: np.ndarray
    imep_gross_pa: float
    imep_net_pa: float
    pmep_pa: float
    pmax_pa: float
    pmax_deg_atdc: float
    mfb10_deg_atdc: float
    mfb50_deg_atdc: float
    mfb90_deg_atdc: float
    trapped_mass_kg: float
    residual_fraction: float
    fuel_mass_kg: float
    form_factor: float
    duration_deg: float
    soc_deg_atdc: float
    cf_heat: float
    compression_ratio: float
    cycles: int
    converged: bool
    energy: dict = field(default_factory=dict)
    ivc_state: np.ndarray | None = None
    wall_time_s: float = 0.0

    def summary(self) -> dict:
        """The scalar results of the cycle (IMEP, peak pressure, burn angles, masses, inputs).

        Returns
        -------
        dict
            Field name to value, in the units of the field names (Pa, deg, kg; dimensionless
            otherwise).
        """
        keys = ["imep_gross_pa", "imep_net_pa", "pmep_pa", "pmax_pa", "pmax_deg_atdc", "mfb10_deg_atdc",
                "mfb50_deg_atdc", "mfb90_deg_atdc", "trapped_mass_kg", "residual_fraction", "fuel_mass_kg",
                "form_factor", "duration_deg", "soc_deg_atdc", "cf_heat", "compression_ratio", "cycles",
                "converged"]
        return {k: getattr(self, k) for k in keys}


class CycleModel:
    """One cylinder of an engine: tables, geometry and parameters prepared once, run many times."""

    def __init__(self, cfg: EngineConfig, options: ModelOptions | None = None):
        self.cfg = cfg
        self.options = options or ModelOptions()
        st = self.options.step_deg
        if isinstance(st, bool) or not isinstance(st, (int, float)) or not math.isfinite(st) or st <= 0:
            raise comb.ModelInputError(f"step_deg must be a finite number > 0 that divides 1 deg, got {st!r}")
        inv = 1.0 / st
        if abs(inv - round(inv)) > 1e-9 or self.options.step_deg > 1.0:
            raise comb.ModelInputError(f"step_deg must divide 1 deg exactly (e.g. 1, 0.5, 0.25), got {self.options.step_deg}")
        self._tables: dict[float, object] = {}
        self._last_ivc: dict[tuple, np.ndarray] = {}

    def tables(self, lambda_: float):
        """Gas-property tables for one lambda (built once per lambda and cached on the model).

        Parameters
        ----------
        lambda_ : float
            Air-fuel equivalence ratio (dimensionless), rounded to 6 decimals for the cache.

        Returns
        -------
        GasTables
            The tables of :func:`monitor.engine.properties.build_gas_tables`.
        """
        key = round(float(lambda_), 6)
        if key not in self._tables:
            self._tables[key] = build_gas_tables(self.cfg.fuel, key)
        return self._tables[key]

    # -- parameter vector ---------------------------------------------------------------
    def _params(self, inp: CycleInputs, geom: Geometry, tab, soc: float, dur: float, m: float) -> np.ndarray:
        cfg, opt = self.cfg, self.options
        v, md, w = cfg.valves, cfg.model, cfg.walls
        par = np.zeros(N_PAR)
        par[P_BORE] = geom.bore_m
        par[P_R] = geom.crank_radius_m
        par[P_L] = geom.conrod_m
        par[P_VC] = geom.clearance_volume_m3
        par[P_AP] = geom.piston_area_m2
        par[P_VD] = geom.displacement_m3
        par[P_OMEGA] = inp.speed_rpm * math.pi / 30.0
        par[P_CM] = geom.mean_piston_speed_m_s(inp.speed_rpm)
        par[P_SOC] = soc
        par[P_DUR] = dur
        par[P_M] = m
        par[P_A] = md.wiebe_a
        par[P_CF] = inp.cf_heat
        par[P_CHANG] = md.chang_scale
        par[P_TWP], par[P_TWL], par[P_TWH] = w.piston_k, w.liner_k, w.head_k
        par[P_VCR] = md.crevice_volume_fraction * geom.clearance_volume_m3 if opt.crevice else 0.0
        par[P_AGAP] = 0.7 * md.ring_gap_area_mm2 * 1e-6 if opt.blowby else 0.0
        par[P_PIN] = inp.intake_pressure_pa
        par[P_TIN] = inp.intake_temperature_k
        par[P_PEX] = inp.exhaust_pressure_pa or md.exhaust_pressure_pa
        par[P_TEX] = md.exhaust_temperature_k
        par[P_IVO] = v.intake_open_deg
        par[P_IVC] = v.intake_close_deg
        par[P_EVO] = v.exhaust_open_deg
        par[P_EVC] = v.exhaust_close_deg
        par[P_DIN] = v.intake_diameter_mm * 1e-3
        par[P_DEX] = v.exhaust_diameter_mm * 1e-3
        par[P_LIN] = v.intake_max_lift_mm * 1e-3
        par[P_LEX] = v.exhaust_max_lift_mm * 1e-3
        par[P_CDIN] = md.intake_discharge_coeff_max
        par[P_CDEX] = md.exhaust_discharge_coeff_max
        par[P_NIN] = v.intake_per_cylinder
        par[P_NEX] = v.exhaust_per_cylinder
        par[P_HT] = (2.0 if md.closed_heat_transfer == "woschni" else 1.0) if opt.heat_transfer else 0.0
        par[P_NPOLY] = opt.n_poly_motored
        par[P_Y0] = min(0.5, (m + 1.0) * opt.burned_zone_start_steps * opt.step_deg / dur)
        par[P_LHV] = tab.lower_heating_value_j_kg
        par[P_COMBUST] = self.combustion_efficiency(inp) if inp.fired else 0.0
        return par

    def combustion_efficiency(self, inp: CycleInputs) -> float:
        """The combustion efficiency of this cycle: the input's, else the engine file's.

        Parameters
        ----------
        inp : CycleInputs
            The cycle inputs.

        Returns
        -------
        float
            Fraction of the trapped charge that burns (dimensionless).
        """
        eta = inp.combustion_efficiency
        return float(self.cfg.model.combustion_efficiency if eta is None else eta)

    def initial_ivc_state(self, inp: CycleInputs, geom: Geometry, tab, residual_fraction: float = 0.05,
                          temperature_k: float | None = None) -> np.ndarray:
        """A first guess of the state at intake valve closing, before the cycle is made periodic.

        Parameters
        ----------
        inp : CycleInputs
            The cycle inputs (intake pressure and temperature).
        geom : Geometry
            Cylinder geometry.
        tab : GasTables
            Gas-property tables of the cycle's lambda.
        residual_fraction : float, optional
            Residual-gas mass fraction (dimensionless), default 0.05.
        temperature_k : float or None, optional
            Charge temperature, in kelvin; default the intake temperature + 40 K.

        Returns
        -------
        numpy.ndarray
            State vector (length ``N_STATE``): unburned mass [kg] from the ideal-gas law at the
            intake pressure, temperature [K] and residual fraction; the other entries 0.
        """
        y = np.zeros(N_STATE)
        ivc = self.cfg.valves.intake_close_deg
        v = geom.clearance_volume_m3 + geom.piston_area_m2 * _piston_s(ivc, geom)
        t = temperature_k or inp.intake_temperature_k + 40.0
        r = (1 - residual_fraction) * tab.meta[6] + residual_fraction * tab.meta[7]
        y[S_MU] = inp.intake_pressure_pa * v / (r * t)
        y[S_TU] = t
        y[S_XR] = residual_fraction
        return y

    def _combustion_values(self, inp: CycleInputs, geom: Geometry, residual_fraction: float):
        md = self.cfg.model
        if not inp.fired:  # no combustion: the Wiebe values are unused placeholders
            return 0.0, 60.0, 2.0
        m, dur = comb.wiebe_start_values(inp.speed_rpm, geom.mean_piston_speed_m_s(inp.speed_rpm), inp.ignition_deg_btdc,
                                         min(residual_fraction, 0.4), inp.lambda_, md.bonatesta_residual_coeff,
                                         inp.form_factor, inp.duration_deg)
        soc = inp.soc_deg_atdc if inp.soc_deg_atdc is not None else -inp.ignition_deg_btdc + md.ignition_delay_deg
        return soc, dur, m

    def run(self, inp: CycleInputs, ivc_state: np.ndarray | None = None) -> CycleResult:
        """Simulate until the IVC state is periodic (or ``max_cycles``); returns the last cycle.

        Parameters
        ----------
        inp : CycleInputs
            Operating point and combustion parameters.
        ivc_state : numpy.ndarray or None, optional
            State at intake valve closing to start from; default the last periodic state of
            the same operating point, else :meth:`initial_ivc_state`.

        Returns
        -------
        CycleResult
            Pressure [Pa], temperatures [K], volume [m^3], burn and heat rates [J/deg] on
            0..719 deg after firing TDC, IMEP [Pa], burn angles [deg] and the energy balance.

        Raises
        ------
        ValueError
            For inputs out of range or combustion that ends after exhaust valve opening.

        References
        ----------
        .. [1] S. J. Popović, M. V. Tomić, "Possibilities to identify engine combustion model parameters by
               analysis of the instantaneous crankshaft angular speed", Thermal Science,
               DOI 10.2298/TSCI120907006P, eqs. 1-9.
        .. [2] J. B. Heywood, "Internal Combustion Engine Fundamentals", McGraw-Hill,
               1988, ch. 9 and 14 (two-zone SI cycle models).
        .. [3] I. I. Wiebe (Vibe), 1962, the Wiebe burn law, as given in Heywood 1988, ch. 9.
        .. [4] G. Woschni, "A Universally Applicable Equation for the Instantaneous Heat Transfer
               Coefficient in the Internal Combustion Engine", SAE 670931, 1967.
        .. [5] J. Chang, O. Güralp, Z. Filipi, D. Assanis, T.-W. Kuo, P. Najt, R. Rask, "New Heat
               Transfer Correlation for an HCCI Engine Derived from Measurements of Instantaneous
               Surface Heat Flux", SAE 2004-01-2996, 2004.
        .. [6] C. Olikara, G. L. Borman, "A Computer Program for Calculating Properties of
               Equilibrium Combustion Products with Some Applications to I.C. Engines",
               SAE 750468, 1975.
        .. [7] B. J. McBride, M. J. Zehe, S. Gordon, "NASA Glenn Coefficients for Calculating
               Thermodynamic Properties of Individual Species",
               NASA/TP-2002-211556, 2002.
        .. [8] J. A. Gatowski et al., crevice model, SAE 841359, 1984.
        """
        t_wall = time.perf_counter()
        inp.validate()
        cfg, opt = self.cfg, self.options
        geom = Geometry.from_config(cfg, inp.compression_ratio)
        tab = self.tables(inp.lambda_)
        key = (inp.speed_rpm, inp.intake_pressure_pa, inp.lambda_, inp.fired)
        y0 = ivc_state if ivc_state is not None else self._last_ivc.get(key)
        if y0 is None:
            y0 = self.initial_ivc_state(inp, geom, tab)
        y0 = np.array(y0, dtype=float)
        ivc = cfg.valves.intake_close_deg
        evo = cfg.valves.exhaust_open_deg + 720.0
        dth = opt.step_deg
        rec_every = int(round(1.0 / dth))
        n_closed = int(round((evo - ivc) / dth))
        n_steps = n_closed if opt.closed_only else int(round(720.0 / dth))
        converged = False
        cycles = 0
        for cycles in range(1, opt.max_cycles + 1):  # noqa: B007 - the count goes into the result
            soc, dur, m = self._combustion_values(inp, geom, y0[S_XR])
            if inp.fired and soc + dur >= evo - 720.0:
                raise comb.ModelInputError(f"combustion ends at {soc + dur:.1f} deg ATDC, after exhaust valve opening "
                                           f"({evo - 720.0:.1f} deg): reduce duration or advance ignition")
            par = self._params(inp, geom, tab, soc + 720.0, dur, m)
            # reference state for the Woschni/Chang combustion term: IVC
            v_ivc = volume_m3(ivc * DEG, par[P_R], par[P_L], par[P_VC], par[P_AP])
            ru = (1 - y0[S_XR]) * tab.meta[6] + y0[S_XR] * tab.meta[7]
            par[P_REF_V] = v_ivc
            par[P_REF_T] = y0[S_TU]
            par[P_REF_P] = y0[S_MU] * ru * y0[S_TU] / v_ivc
            y0c = y0.copy()
            y0c[S_MCR] = par[P_REF_P] * par[P_VCR] / (ru * par[P_TWP]) if par[P_VCR] > 0 else 0.0
            par[P_YF] = y0c[S_MCR]
            y_end, rec, info, y_evo = _run(par, tab.meta, tab.fresh, tab.products, tab.burned, y0c, ivc, dth,
                                    n_steps, rec_every, n_closed, opt.closed_only)
            if opt.closed_only or not inp.fired and opt.max_cycles == 1:
                break
            y_new = y0.copy()
            y_new[S_MU], y_new[S_TU], y_new[S_XR] = y_end[S_MU], y_end[S_TU], y_end[S_XR]
            dm = abs(y_new[S_MU] - y0[S_MU]) / y0[S_MU]
            dtk = abs(y_new[S_TU] - y0[S_TU]) / y0[S_TU]
            dx = abs(y_new[S_XR] - y0[S_XR])
            y0 = y_new
            if max(dm, dtk, dx) < opt.tol_rel:
                converged = True
                break
        if not opt.closed_only:
            self._last_ivc[key] = y0.copy()
        res = self._result(inp, geom, tab, par, y0c, y_end, y_evo, rec, info, ivc, dth, n_closed, soc, dur, m,
                           cycles, converged)
        res.ivc_state = y0.copy()
        res.wall_time_s = time.perf_counter() - t_wall
        return res

    def _result(self, inp, geom, tab, par, y_start, y_end, y_evo, rec, info, ivc, dth, n_closed, soc, dur, m, cycles,
                converged) -> CycleResult:
        n = rec.shape[1]
        theta = ivc + np.arange(n)  # degrees, cycle frame starting at IVC
        idx = np.mod(np.round(theta).astype(int), 720)
        if n > 720:
            n = 720
        keep = slice(0, n)
        def put(row):
            out = np.full(720, np.nan)
            out[idx[keep]] = rec[row, keep]
            return out
        pressure = put(R_P)
        angle = np.arange(720.0)
        # Wiebe fraction on the output grid (cycle angle relative to firing TDC, wrap to [-360, 360))
        a_rel = np.where(angle >= 360.0, angle - 720.0, angle)
        mfb = comb.wiebe_mfb_array(a_rel, soc, dur, m, self.cfg.model.wiebe_a) if inp.fired else np.zeros(720)
        xr_ivc = y_start[S_XR]
        m_trapped = y_start[S_MU] + y_start[S_MCR]
        fuel_mass = m_trapped * (1.0 - xr_ivc) * tab.fuel_mass_fraction if inp.fired else 0.0
        rate = np.zeros(720)
        if inp.fired:
            y = np.clip((a_rel - soc) / dur, 0.0, 1.0)
            a = self.cfg.model.wiebe_a
            rate = np.where((y > 0) & (y < 1), a * (m + 1) / dur * y**m * np.exp(-a * y ** (m + 1)), 0.0)
            rate = rate * self.combustion_efficiency(inp) * fuel_mass * tab.lower_heating_value_j_kg
        heat_loss = _cyclic_rate(rec[R_DQW, keep], idx[keep])
        # IMEP: gross over -180..180 (cycle frame 540..900), net over the full cycle
        w_rec = rec[R_W]
        def w_at(t):
            j = int(round(t - ivc))
            return w_rec[j] if 0 <= j < w_rec.size else np.nan
        # compression starts at BDC (540), which lies before IVC in this frame: wrap it
        w_gross = (w_at(900.0) - w_at(ivc)) + (w_at(ivc + 720.0) - w_at(1260.0))
        vd = geom.displacement_m3
        if self.options.closed_only:
            w_net = np.nan
        else:
            w_net = y_end[S_W]
        pmax_i = int(np.nanargmax(pressure))
        pm, pmax_deg = _parabolic_peak(pressure, pmax_i)
        mfbs = [comb.burn_angle_deg(f, soc, dur, m, self.cfg.model.wiebe_a) if inp.fired else np.nan
                for f in (0.1, 0.5, 0.9)]
        energy = self._energy_balance(tab, par, y_start, y_evo, info[3], y_end, fuel_mass)
        return CycleResult(
            angle_atdc_deg=angle, pressure_pa=pressure, temperature_unburned_k=put(R_TU),
            temperature_burned_k=put(R_TB), volume_m3=put(R_V), mass_fraction_burned=mfb,
            heat_release_rate_j_deg=rate, heat_loss_rate_j_deg=heat_loss, mass_unburned_kg=put(R_MU),
            mass_burned_kg=put(R_MB), mass_crevice_kg=put(R_MCR),
            imep_gross_pa=w_gross / vd, imep_net_pa=w_net / vd, pmep_pa=(w_net - w_gross) / vd,
            pmax_pa=pm, pmax_deg_atdc=pmax_deg if pmax_deg < 360 else pmax_deg - 720.0,
            mfb10_deg_atdc=mfbs[0], mfb50_deg_atdc=mfbs[1], mfb90_deg_atdc=mfbs[2],
            trapped_mass_kg=m_trapped, residual_fraction=xr_ivc, fuel_mass_kg=fuel_mass,
            form_factor=m, duration_deg=dur, soc_deg_atdc=soc, cf_heat=inp.cf_heat,
            compression_ratio=geom.compression_ratio, cycles=cycles, converged=converged, energy=energy)

    def _energy_balance(self, tab, par, y_ivc, y_evo, p_evo, y_end, fuel_mass) -> dict:
        """Energy bookkeeping of the run, every term from the integrated states.

        Closed part (IVC..EVO): fuel energy m_f LHV_u (LHV at constant volume from the same
        tables) against indicated work, wall heat, blow-by enthalpy, the sensible-energy
        rise of the charge (burned gas including dissociation) and the energy of fuel left
        unburned (unburned zone + crevice). Full cycle: valve enthalpy in - out against
        net work, wall heat, blow-by and the change of cylinder energy (zero when periodic).
        ``closure_rel`` terms are divided by the fuel energy.
        """
        meta, fr, pr, bu = tab.meta, tab.fresh, tab.products, tab.burned
        t_ref = 298.15
        xr = y_ivc[S_XR]
        uu_ref = _unburned(meta, fr, pr, t_ref, xr)[0]
        up_ref = products_props(meta, pr, t_ref)[0]
        uf_ref = fresh_props(meta, fr, t_ref)[0]
        yf = tab.fuel_mass_fraction
        lhv_u = (uf_ref - up_ref) / yf if yf > 0 else 0.0
        tw = par[P_TWP]
        def u_unb(t):
            return _unburned(meta, fr, pr, t, xr)[0]
        u_ivc = y_ivc[S_MU] * u_unb(y_ivc[S_TU]) + y_ivc[S_MCR] * u_unb(tw)
        u_evo = y_evo[S_MU] * u_unb(y_evo[S_TU]) + y_evo[S_MCR] * u_unb(tw)
        if y_evo[S_MB] > 0:
            u_evo += y_evo[S_MB] * burned_props(meta, bu, y_evo[S_TB], p_evo)[0]
        w = y_evo[S_W] - y_ivc[S_W]
        q = y_evo[S_Q] - y_ivc[S_Q]
        q_cr = y_evo[S_QCR] - y_ivc[S_QCR]
        hbb = y_evo[S_HBB] - y_ivc[S_HBB]
        m_ivc = y_ivc[S_MU] + y_ivc[S_MCR] + y_ivc[S_MB]
        m_evo = y_evo[S_MU] + y_evo[S_MCR] + y_evo[S_MB] + (y_evo[S_MBB] - y_ivc[S_MBB])
        e_fuel = fuel_mass * lhv_u
        # sensible energies relative to 298.15 K of the respective composition
        us_ivc = u_ivc - (y_ivc[S_MU] + y_ivc[S_MCR]) * uu_ref
        us_evo = u_evo - (y_evo[S_MU] + y_evo[S_MCR]) * uu_ref - y_evo[S_MB] * up_ref
        unburned_fuel = (y_evo[S_MU] + y_evo[S_MCR]) * (1 - xr) * yf * lhv_u
        bb_mass = y_evo[S_MBB] - y_ivc[S_MBB]
        out = {
            "fuel_energy_j": e_fuel, "lhv_constant_volume_j_kg": lhv_u,
            "work_closed_j": w, "wall_heat_closed_j": q, "crevice_wall_heat_j": q_cr, "blowby_enthalpy_j": hbb,
            "sensible_energy_change_j": us_evo - us_ivc, "unburned_fuel_energy_j": unburned_fuel,
            "first_law_closed_residual_j": (u_evo - u_ivc) + w + q + q_cr + hbb,
            "mass_ivc_kg": m_ivc, "mass_evo_plus_blowby_kg": m_evo,
            "mass_conservation_rel": (m_evo - m_ivc) / m_ivc, "blowby_mass_kg": bb_mass,
        }
        if e_fuel > 0:
            # blow-by leaves with absolute enthalpy: its sensible part plus the fuel it carries
            bb_term = hbb - bb_mass * uu_ref + bb_mass * (1 - xr) * yf * lhv_u
            out["blowby_energy_j"] = bb_term
            balance = w + q + q_cr + bb_term + (us_evo - us_ivc) + unburned_fuel
            out["closure_closed_rel"] = (e_fuel - balance) / e_fuel
        if not self.options.closed_only:
            full = (y_end[S_HIN] - y_ivc[S_HIN]) - (y_end[S_HOUT] - y_ivc[S_HOUT]) - (y_end[S_W] - y_ivc[S_W]) \
                - (y_end[S_Q] - y_ivc[S_Q]) - (y_end[S_QCR] - y_ivc[S_QCR]) - (y_end[S_HBB] - y_ivc[S_HBB])
            u_end = y_end[S_MU] * _unburned(meta, fr, pr, y_end[S_TU], y_end[S_XR])[0] + y_ivc[S_MCR] * u_unb(tw)
            out["first_law_cycle_residual_j"] = full - (u_end - u_ivc)
            if e_fuel > 0:
                out["closure_cycle_rel"] = out["first_law_cycle_residual_j"] / e_fuel
        return out


def _piston_s(theta_deg: float, geom: Geometry) -> float:
    phi = math.radians(theta_deg)
    r, l = geom.crank_radius_m, geom.conrod_m
    lam = r / l
    return r * (1 - math.cos(phi)) + l * (1 - math.sqrt(1 - lam**2 * math.sin(phi) ** 2))


def _cyclic_rate(cum: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Per-degree increments of a cumulative quantity recorded every degree, placed on 0..719."""
    out = np.zeros(720)
    inc = np.diff(cum, append=np.nan)
    ok = np.isfinite(inc)
    out[idx[ok]] = inc[ok]
    return out


def _parabolic_peak(y: np.ndarray, i: int) -> tuple[float, float]:
    n = y.size
    a, b, c = y[(i - 1) % n], y[i], y[(i + 1) % n]
    den = a - 2 * b + c
    if not np.isfinite(den) or den == 0:
        return float(b), float(i)
    d = 0.5 * (a - c) / den
    return float(b - 0.25 * (a - c) * d), float(i + d)


