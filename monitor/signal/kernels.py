"""Numba core of the signal chain: decode -> sync -> wheel learning -> cycle resampling, edge by edge.

All compiled code of the chain lives in this one module on purpose: numba's cache key is
the hash of the file that holds a function, and a cached caller does not notice a changed
callee in another module (ECOSYSTEM_NOTES.md section 5). Keeping the kernels together
means any change recompiles all of them.

The state is a tuple of arrays (see :func:`new_state`), processed strictly in edge arrival
order; nothing depends on how the input is split into calls, so streaming over any batch
split gives bit-identical results to one call over the whole array. The stages and their
rules are documented where they are used: decode in :mod:`monitor.signal.decode`, sync in
:mod:`monitor.signal.sync`, learning in :mod:`monitor.signal.wheel`, resampling in
:mod:`monitor.signal.resample`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# ---- integer state (ist) -------------------------------------------------------------
STARTED = 0
EXPECT = 1          # next counter to release (0..65535)
PEND_LOST = 2       # lost edges since the last released edge
PEND_DISC = 3       # counter discontinuity (restart) pending
LAST_RAW = 4        # raw tick of the last released edge
LAST_T = 5          # unwrapped tick of the last released edge
HAVE_LAST = 6
SEQ = 7             # unwrapped edge sequence number of the last released edge
BUF_COUNT = 8       # edges waiting in the reorder buffer
N_IN = 9
N_RELEASED = 10
N_DUP = 11
N_CONFLICT = 12
N_STALE = 13
N_LOST = 14
N_LOST_EVENTS = 15
N_INVALID = 16
N_RESTART = 17
SYNC = 18
TOOTH = 19          # tooth index of the last edge in the current revolution
HAVE_PREV_D = 20
PREV_D = 21
REV_SEQ0 = 22       # sequence number of tooth 0 of the current revolution
N_ACQ = 23
N_SYNC_LOSS = 24
N_LOSS_GAP = 25
N_LOSS_LOST = 26
N_LOSS_IMPLAUSIBLE = 27
N_LOSS_RESTART = 28
HAVE_REF = 29
REF_SEQ = 30
REF_TYPE = 31
FLIP = 32
N_REV = 33
N_CAM_ERR = 34
N_CAM_DISAGREE = 35
N_PHASE_ASSUMED = 36
SEG_LEN = 37
HEAD = 38
LEARN_ON = 39
N_LEARN = 40
APPLY_VALID = 41
REF_SET = 42
N_OUT = 43
N_CYCLES = 44
N_BAD_CYCLE = 45
N_OVERFLOW = 46
N_BAD_CAM = 47
N_LEARN_SKIP = 48   # revolutions not learned: the speed trend around them was not linear
IST_SIZE = 49

# ---- float state (fst) ---------------------------------------------------------------
NEXT_C = 0          # crank angle (segment frame) of the next cycle start
AB_MEAN_A = 1       # Welford accumulators of the per-revolution first-order coefficients
AB_MEAN_B = 2
AB_M2_A = 3
AB_M2_B = 4
AB_C = 5
FST_SIZE = 8

# ---- integer parameters (iprm) -------------------------------------------------------
P_W = 0             # reorder window (power of two)
P_RESTART = 1       # an edge more than this far behind is a counter restart
P_MASK = 2          # 2**timer_bits - 1
P_NT = 3            # physical teeth per revolution
P_RAMP = 4          # compensate the mean-speed trend when learning
P_APPLY_PITCH = 5
P_APPLY_RUNOUT = 6
P_MIN_LEARN = 7
IPRM_SIZE = 8

# ---- float parameters (fprm) ---------------------------------------------------------
F_GAP_RATIO = 0
F_TIMER_HZ = 1
F_MARGIN = 2
F_T0_A = 3          # tooth-0 crank angle of a type-0 revolution
F_T0_B = 4          # ... of a type-1 revolution
F_LEARN_CURV = 5    # largest |P_a + P_b - 2 P_m| / P_m of a learned revolution (0: no limit)
FPRM_SIZE = 8

# ---- rows of the wheel table (wheel_f) -------------------------------------------------
W_TOOTH = 0         # nominal tooth angle after tooth 0, deg
W_IV = 1            # nominal interval angle, deg
W_COS = 2           # cos / sin of the tooth's nominal crank angle (run-out basis)
W_SIN = 3
W_FRAC = 4          # mid-interval angle as a fraction of the revolution
W_USE = 5           # 1: the tooth's edge is a resampling node; 0: not trusted (wheel.unreliable_intervals_*)

# ---- cycle flags ----------------------------------------------------------------------
FLAG_CORRECTED = 1
FLAG_LEARNING = 2
FLAG_REFERENCE = 4
FLAG_PHASE_PARITY = 8
FLAG_PHASE_ASSUMED = 16

CYCLE_POINTS = 720


def new_state(nt: int, window: int) -> tuple:
    """Fresh chain state arrays for a wheel with ``nt`` teeth and a reorder window ``window``."""
    return (
        np.zeros(IST_SIZE, np.int64),            # 0 ist
        np.zeros(FST_SIZE, np.float64),          # 1 fst
        np.zeros(window, np.int64),              # 2 rb_tick
        np.zeros(window, np.int8),               # 3 rb_cam
        np.zeros(window, np.uint8),              # 4 rb_valid
        np.zeros(nt + 1, np.int64),              # 5 cur_t
        np.zeros(nt, np.int8),                   # 6 cur_cam
        np.zeros((3, nt + 1), np.int64),         # 7 ring_t
        np.zeros(3, np.float64),                 # 8 ring_u
        np.zeros((3, 2), np.int64),              # 9 ring_i (type, phase source)
        np.zeros((4, nt), np.float64),           # 10 learn (eps mean, eps m2, delta mean, delta m2)
        np.zeros(nt, np.float64),                # 11 dapp (applied tooth correction, deg)
        np.zeros(3 * nt + 1, np.float64),        # 12 node_phi
        np.zeros(3 * nt + 1, np.int64),          # 13 node_t
        np.zeros(2 * window + 2, np.int64),      # 14 q_tick: edges released by decode, waiting for sync
        np.zeros(2 * window + 2, np.int8),       # 15 q_cam
        np.zeros(2 * window + 2, np.int64),      # 16 q_lost
        np.zeros(2 * window + 2, np.int64),      # 17 q_disc
    )


# ======================================================================================
# wheel correction
# ======================================================================================
@njit(cache=True, nogil=True)
def update_applied(ist, learn, pinv, wheel_f, iprm, dapp):
    """Applied tooth correction from the learned mean tooth errors (pitch and/or run-out part).

    The mean per-tooth error (relative to tooth 0) is split by least squares into an offset,
    the first crank order (run-out) and the rest (pitch); the applied correction is the
    selected parts, re-referenced to tooth 0, so nothing is applied twice.
    """
    nt = dapp.size
    c = 0.0
    a = 0.0
    b = 0.0
    for p in range(nt):
        c += pinv[0, p] * learn[2, p]
        a += pinv[1, p] * learn[2, p]
        b += pinv[2, p] * learn[2, p]
    ap = iprm[P_APPLY_PITCH]
    ar = iprm[P_APPLY_RUNOUT]
    x0 = 0.0
    for p in range(nt):
        ro = a * wheel_f[W_COS, p] + b * wheel_f[W_SIN, p]
        pitch = learn[2, p] - c - ro
        x = (pitch if ap else 0.0) + (ro if ar else 0.0)
        if p == 0:
            x0 = x
        dapp[p] = x - x0
    ist[APPLY_VALID] = 1


@njit(cache=True, nogil=True)
def _learn(S, iprm, fprm, wheel_f, pinv, refspeed):
    """One Fehrenbach-style learning step on the middle of the three newest revolutions."""
    ist, fst = S[0], S[1]
    ring_t, ring_i = S[7], S[9]
    learn, dapp = S[10], S[11]
    nt = iprm[P_NT]
    head = ist[HEAD]
    b = head
    m = (head + 2) % 3
    a = (head + 1) % 3
    pa = float(ring_t[a, nt] - ring_t[a, 0])
    pm = float(ring_t[m, nt] - ring_t[m, 0])
    pb = float(ring_t[b, nt] - ring_t[b, 0])
    # the trend correction is linear: a revolution whose neighbours' periods say the speed
    # bends (the dynamometer starting the ramp into the next phase) is not learned
    if fprm[F_LEARN_CURV] > 0.0 and abs(pa + pb - 2.0 * pm) > fprm[F_LEARN_CURV] * pm:
        ist[N_LEARN_SKIP] += 1
        return
    s = (pa - pb) / (2.0 * pm) if iprm[P_RAMP] else 0.0
    typ = ring_i[m, 0]
    x = np.empty(nt)
    tot = 0.0
    for k in range(nt):
        g = refspeed[typ, k] * (1.0 + s * (wheel_f[W_FRAC, k] - 0.5))
        x[k] = float(ring_t[m, k + 1] - ring_t[m, k]) * g
        tot += x[k]
    n = ist[N_LEARN] + 1
    inv_n = 1.0 / n
    delta = 0.0
    ca = 0.0
    cb = 0.0
    eps = np.empty(nt)
    for k in range(nt):
        eps[k] = x[k] * 360.0 / (wheel_f[W_IV, k] * tot) - 1.0
    for p in range(nt):
        if p > 0:
            delta += wheel_f[W_IV, p - 1] * eps[p - 1]
        ca += pinv[1, p] * delta
        cb += pinv[2, p] * delta
        # Welford updates: interval error and tooth error
        d1 = eps[p] - learn[0, p]
        learn[0, p] += d1 * inv_n
        learn[1, p] += d1 * (eps[p] - learn[0, p])
        d2 = delta - learn[2, p]
        learn[2, p] += d2 * inv_n
        learn[3, p] += d2 * (delta - learn[2, p])
    da = ca - fst[AB_MEAN_A]
    fst[AB_MEAN_A] += da * inv_n
    db = cb - fst[AB_MEAN_B]
    fst[AB_MEAN_B] += db * inv_n
    fst[AB_M2_A] += da * (ca - fst[AB_MEAN_A])
    fst[AB_M2_B] += db * (cb - fst[AB_MEAN_B])
    fst[AB_C] += da * (cb - fst[AB_MEAN_B])
    ist[N_LEARN] = n
    if n >= iprm[P_MIN_LEARN]:
        update_applied(ist, learn, pinv, wheel_f, iprm, dapp)


# ======================================================================================
# cycle assembly and resampling
# ======================================================================================
@njit(cache=True, nogil=True)
def _cycle(S, c0, nr, iprm, fprm, wheel_f, out_omega, out_tt, out_meta):
    """Resample one 720 deg cycle starting at segment angle ``c0`` onto the 1 deg grid.

    Nodes are (corrected tooth angle, edge time) of the trusted edges (``W_USE``; the
    untrusted ones next to the gap are bridged by the same cubics); omega at each grid angle is 1/t'(phi) of
    the cubic through the four nodes around it (two on each side), i.e. the derivative of
    local cubic interpolation of time over angle. It reproduces every tooth interval's
    exact time and is third-order accurate in the interval length, where a mid-interval
    assignment of Delta phi / Delta t is only second-order accurate.
    """
    ist = S[0]
    ring_t, ring_u, ring_i, dapp = S[7], S[8], S[9], S[11]
    node_phi, node_t = S[12], S[13]
    nt = iprm[P_NT]
    head = ist[HEAD]
    j = 0
    flags = 0
    for r in range(nr):
        slot = (head + 3 - (nr - 1) + r) % 3
        u = ring_u[slot]
        src = ring_i[slot, 1]
        if src == 1:
            flags |= FLAG_PHASE_PARITY
        elif src == 2:
            flags |= FLAG_PHASE_ASSUMED
        for p in range(nt):
            if wheel_f[W_USE, p] == 0.0:
                continue
            node_phi[j] = u + wheel_f[W_TOOTH, p] + dapp[p]
            node_t[j] = ring_t[slot, p]
            j += 1
    if wheel_f[W_USE, 0] != 0.0:
        node_phi[j] = ring_u[head] + 360.0
        node_t[j] = ring_t[head, nt]
        j += 1
    nn = j
    oc = ist[N_OUT]
    if oc >= out_omega.shape[0]:
        ist[N_OVERFLOW] += 1
        return
    kk = (math.pi / 180.0) * fprm[F_TIMER_HZ]
    q = 0
    t_start = 0.0
    t_end = 0.0
    bad = False
    for i in range(CYCLE_POINTS + 1):
        g = c0 + i
        while q + 2 < nn and node_phi[q + 1] <= g:
            q += 1
        if q < 1 or q + 2 >= nn:
            bad = True
            break
        ref = node_t[q]
        z0 = g - node_phi[q - 1]
        z1 = g - node_phi[q]
        z2 = g - node_phi[q + 1]
        z3 = g - node_phi[q + 2]
        x0 = -z0
        x1 = -z1
        x2 = -z2
        x3 = -z3
        y0 = float(node_t[q - 1] - ref)
        y2 = float(node_t[q + 1] - ref)
        y3 = float(node_t[q + 2] - ref)
        den0 = (x0 - x1) * (x0 - x2) * (x0 - x3)
        den2 = (x2 - x0) * (x2 - x1) * (x2 - x3)
        den3 = (x3 - x0) * (x3 - x1) * (x3 - x2)
        # derivative of the Lagrange basis at 0 (node 1 has y = 0 and is not needed)
        dl0 = (z1 * z2 + z1 * z3 + z2 * z3) / den0
        dl2 = (z0 * z1 + z0 * z3 + z1 * z3) / den2
        dl3 = (z0 * z1 + z0 * z2 + z1 * z2) / den3
        tp = y0 * dl0 + y2 * dl2 + y3 * dl3
        if i < CYCLE_POINTS:
            if not tp > 0.0:
                bad = True
                break
            out_omega[oc, i] = kk / tp
        if i == 0 or i == CYCLE_POINTS:
            val = y0 * (z1 * z2 * z3) / den0 + y2 * (z0 * z1 * z3) / den2 + y3 * (z0 * z1 * z2) / den3
            if i == 0:
                t_start = ref + val
            else:
                t_end = ref + val
    if bad:
        ist[N_BAD_CYCLE] += 1
        return
    if ist[APPLY_VALID]:
        flags |= FLAG_CORRECTED
    if ist[LEARN_ON]:
        flags |= FLAG_LEARNING
    if ist[REF_SET]:
        flags |= FLAG_REFERENCE
    out_tt[oc, 0] = t_start
    out_tt[oc, 1] = t_end
    out_meta[oc, 0] = flags
    out_meta[oc, 1] = ist[N_LEARN]
    ist[N_OUT] = oc + 1
    ist[N_CYCLES] += 1


@njit(cache=True, nogil=True)
def _revolution(S, iprm, fprm, wheel_f, exp_cam, pinv, refspeed, out_omega, out_tt, out_meta):
    """A verified revolution is complete: find its type, learn, and resample the cycles it completes."""
    ist, fst = S[0], S[1]
    cur_t, cur_cam = S[5], S[6]
    ring_t, ring_u, ring_i = S[7], S[8], S[9]
    nt = iprm[P_NT]
    m0 = 0
    m1 = 0
    nk = 0
    for p in range(nt):
        cv = cur_cam[p]
        if cv >= 0:
            nk += 1
            if cv == exp_cam[0, p]:
                m0 += 1
            else:
                m1 += 1
    if nk > 0 and m0 != m1:
        raw = 0 if m0 > m1 else 1
        src = 0
        if min(m0, m1) > 2:
            ist[N_CAM_DISAGREE] += 1
    elif ist[HAVE_REF] and (ist[REV_SEQ0] - ist[REF_SEQ]) % nt == 0:
        raw = ist[REF_TYPE] ^ (((ist[REV_SEQ0] - ist[REF_SEQ]) // nt) & 1)
        src = 1
    else:
        raw = 0
        src = 2
        ist[N_PHASE_ASSUMED] += 1
    ist[REF_SEQ] = ist[REV_SEQ0]
    ist[REF_TYPE] = raw
    ist[HAVE_REF] = 1
    typ = raw ^ ist[FLIP]
    ist[N_REV] += 1
    if ist[SEG_LEN] > 0 and ring_i[ist[HEAD], 0] == typ:
        ist[N_CAM_ERR] += 1
        ist[SEG_LEN] = 0
    slot = (ist[HEAD] + 1) % 3
    for p in range(nt + 1):
        ring_t[slot, p] = cur_t[p]
    ring_i[slot, 0] = typ
    ring_i[slot, 1] = src
    margin = fprm[F_MARGIN]
    if ist[SEG_LEN] == 0:
        u = fprm[F_T0_A] if typ == 0 else fprm[F_T0_B]
        fst[NEXT_C] = 720.0 * math.ceil((u + margin) / 720.0)
    else:
        u = ring_u[ist[HEAD]] + 360.0
    ring_u[slot] = u
    ist[HEAD] = slot
    ist[SEG_LEN] += 1
    if ist[SEG_LEN] >= 3 and ist[LEARN_ON]:
        _learn(S, iprm, fprm, wheel_f, pinv, refspeed)
    nr = min(ist[SEG_LEN], 3)
    s_deg = u - 360.0 * (nr - 1)
    e_deg = u + 360.0
    while fst[NEXT_C] + 720.0 + margin <= e_deg:
        if fst[NEXT_C] - margin >= s_deg:
            _cycle(S, fst[NEXT_C], nr, iprm, fprm, wheel_f, out_omega, out_tt, out_meta)
        fst[NEXT_C] += 720.0
    # keep the segment frame small: the next cycle always starts at 720 deg. Angles then keep
    # their full precision on long runs, and a cycle's result does not depend on how long the
    # segment has lasted (the shift is a multiple of 720, exact in floating point)
    shift = fst[NEXT_C] - 720.0
    if shift != 0.0:
        for r in range(3):
            ring_u[r] -= shift
        fst[NEXT_C] = 720.0


# ======================================================================================
# decode + sync, edge by edge
# ======================================================================================
@njit(cache=True, nogil=True)
def run_chain(S, iprm, fprm, wheel_f, exp_cam, pinv, refspeed, ticks, counters, cams, drain,
              out_omega, out_tt, out_meta):
    """Feed edges (raw ticks, 16-bit counters, cam -1/0/1) through the whole chain.

    Completed cycles are written to ``out_*`` (``ist[N_OUT]`` of them; the caller resets it).
    ``drain`` releases what waits in the reorder buffer at the end (end of stream).

    The per-edge path is written out in this one function on purpose: a numba call that
    passes the ~25 state arrays costs ~0.4 us in reference counting, more than all the
    per-edge work. Only per-revolution work (``_revolution``) is a call.
    """
    ist = S[0]
    rb_tick, rb_cam, rb_valid = S[2], S[3], S[4]
    cur_t, cur_cam = S[5], S[6]
    q_tick, q_cam, q_lost, q_disc = S[14], S[15], S[16], S[17]
    w = iprm[P_W]
    wm = w - 1
    mask = iprm[P_MASK]
    nt = iprm[P_NT]
    ratio = fprm[F_GAP_RATIO]
    n = ticks.size
    for i in range(n + 1 if drain else n):
        nq = 0
        # ---------------- decode: decide what to do with this edge ----------------
        insert = False
        restart = False
        adv = 0
        flush = False
        tk = 0
        c = 0
        cm = -1
        if i == n:
            flush = True
        else:
            tk = ticks[i]
            c = counters[i]
            cm = cams[i]
            ist[N_IN] += 1
            if tk < 0 or tk > mask or c < 0 or c > 65535:
                ist[N_INVALID] += 1
            else:
                if cm < -1 or cm > 1:
                    ist[N_BAD_CAM] += 1
                    cm = -1
                if ist[STARTED] == 0:
                    ist[STARTED] = 1
                    ist[EXPECT] = c
                d = ((c - ist[EXPECT] + 32768) & 0xFFFF) - 32768
                if d < 0:
                    if d >= -iprm[P_RESTART]:
                        ist[N_STALE] += 1
                    else:
                        restart = True
                        flush = True
                        insert = True
                else:
                    if d >= w:
                        adv = d - w + 1
                    insert = True
        # ---------------- decode: release edges (phase 0: advance / flush, phase 1: insert + contiguous)
        for phase in range(2):
            if phase == 1:
                if not insert:
                    break
                if restart:
                    ist[N_RESTART] += 1
                    ist[PEND_DISC] = 1
                    ist[PEND_LOST] = 0
                    ist[EXPECT] = c
                slot = c & wm
                if rb_valid[slot]:
                    if rb_tick[slot] == tk:
                        ist[N_DUP] += 1
                    else:
                        ist[N_CONFLICT] += 1
                    break
                rb_valid[slot] = 1
                rb_tick[slot] = tk
                rb_cam[slot] = cm
                ist[BUF_COUNT] += 1
                adv = 0
                flush = False
            elif adv == 0 and not flush:
                continue
            k = 0
            while True:
                if ist[BUF_COUNT] == 0:
                    if k < adv:
                        ist[PEND_LOST] += adv - k
                        ist[EXPECT] = (ist[EXPECT] + adv - k) & 0xFFFF
                    break
                slot = ist[EXPECT] & wm
                if k >= adv and not flush and not rb_valid[slot]:
                    break
                if rb_valid[slot]:
                    q_tick[nq] = rb_tick[slot]
                    q_cam[nq] = rb_cam[slot]
                    q_lost[nq] = ist[PEND_LOST]
                    q_disc[nq] = ist[PEND_DISC]
                    nq += 1
                    ist[PEND_LOST] = 0
                    ist[PEND_DISC] = 0
                    rb_valid[slot] = 0
                    ist[BUF_COUNT] -= 1
                else:
                    ist[PEND_LOST] += 1
                ist[EXPECT] = (ist[EXPECT] + 1) & 0xFFFF
                k += 1
        # ---------------- unwrap + sync of the released edges ----------------
        for r in range(nq):
            rtk = q_tick[r]
            rcm = q_cam[r]
            lost = q_lost[r]
            disc = q_disc[r]
            ist[N_RELEASED] += 1
            if lost > 0:
                ist[N_LOST] += lost
                ist[N_LOST_EVENTS] += 1
            if disc:
                ist[HAVE_REF] = 0
                ist[SEQ] += 1
            else:
                ist[SEQ] += 1 + lost
            have_d = ist[HAVE_LAST] == 1
            if have_d:
                t = ist[LAST_T] + ((rtk - ist[LAST_RAW]) & mask)
            else:
                t = rtk
            dt = t - ist[LAST_T]
            ist[LAST_T] = t
            ist[LAST_RAW] = rtk
            ist[HAVE_LAST] = 1
            if lost > 0 or disc:
                if ist[SYNC]:
                    ist[SYNC] = 0
                    ist[SEG_LEN] = 0
                    ist[N_SYNC_LOSS] += 1
                    ist[N_LOSS_RESTART if disc else N_LOSS_LOST] += 1
                ist[HAVE_PREV_D] = 0
                continue
            if not have_d:
                continue
            if dt <= 0:
                if ist[SYNC]:
                    ist[SYNC] = 0
                    ist[SEG_LEN] = 0
                    ist[N_SYNC_LOSS] += 1
                    ist[N_LOSS_IMPLAUSIBLE] += 1
                ist[HAVE_PREV_D] = 0
                continue
            try_acquire = True
            if ist[SYNC]:
                k = ist[TOOTH]
                vprev = ist[PREV_D] / wheel_f[W_IV, (k + nt - 1) % nt]
                v = dt / wheel_f[W_IV, k]
                if v > ratio * vprev or v * ratio < vprev:
                    ist[SYNC] = 0
                    ist[SEG_LEN] = 0
                    ist[N_SYNC_LOSS] += 1
                    ist[N_LOSS_GAP] += 1
                else:
                    try_acquire = False
                    if k + 1 < nt:
                        ist[TOOTH] = k + 1
                        cur_t[k + 1] = t
                        cur_cam[k + 1] = rcm
                    else:
                        cur_t[nt] = t
                        _revolution(S, iprm, fprm, wheel_f, exp_cam, pinv, refspeed, out_omega, out_tt, out_meta)
                        ist[TOOTH] = 0
                        cur_t[0] = t
                        cur_cam[0] = rcm
                        ist[REV_SEQ0] = ist[SEQ]
            if try_acquire and ist[HAVE_PREV_D] and dt > ratio * ist[PREV_D]:
                ist[SYNC] = 1
                ist[TOOTH] = 0
                cur_t[0] = t
                cur_cam[0] = rcm
                ist[REV_SEQ0] = ist[SEQ]
                ist[N_ACQ] += 1
            ist[PREV_D] = dt
            ist[HAVE_PREV_D] = 1
