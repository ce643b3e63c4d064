"""Compiled control kernels (numba): the formation error of every vehicle from the coupling
and the Level 2 reaction terms, the feed-forward mix of reacting vehicles, and the
FleetController law of executor/control/controller.py, each for the whole fleet in one call.

Arithmetic only, over float64 / bool C-contiguous arrays owned by FleetController; no state,
no I/O. ``cache=True`` (compiled once per machine), no fastmath (results stay deterministic).

Layout (built by FleetController): ``X`` (N, dim, nc) states [th, th', xk, z] per vehicle and
axis; ``r``, ``rd`` (N, dim) governor offset and rate; ``sat`` (N,) bool; ``M`` (nc + 2,
nc + 1): the row [X, e_c, e_c'] times M gives [X+ (unsaturated), u_fb]; ``bu`` (nc,) =
Bd[:, 2]; ``lim`` (N, 8) = [e_lin, v_lin, a_gov, v_gov, max_accel, max_speed, saturation
tolerance, unused]; ``par`` (4,) = [dt, -wn^2, -2 wn, 1 if governor else 0].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _factor(sq: float, limit: float) -> float:
    """Norm clip factor: 1 when |x| <= limit (|x|^2 = sq), else limit / |x|."""
    if sq <= limit * limit:
        return 1.0
    return limit / math.sqrt(sq)


@njit(cache=True)
def _governor(e, ed, r, rd, lim, w2, w2d, ec, ecd, rr, rrd, ag) -> None:
    """The reference governor of one vehicle: (e - r, e' - r') projected into the linear
    range (lim[0], lim[1]) by moving the offset r, into (ec, ecd) and the new offset
    (rr, rrd); ag the offset's critically damped acceleration back to zero, limited to
    lim[2]."""
    dim = e.shape[0]
    s1 = 0.0
    s2 = 0.0
    for d in range(dim):
        ec[d] = e[d] - r[d]
        ecd[d] = ed[d] - rd[d]
        s1 += ec[d] * ec[d]
        s2 += ecd[d] * ecd[d]
    f1 = _factor(s1, lim[0])
    f2 = _factor(s2, lim[1])
    s3 = 0.0
    for d in range(dim):
        ec[d] *= f1
        ecd[d] *= f2
        rr[d] = e[d] - ec[d]
        rrd[d] = ed[d] - ecd[d]
        ag[d] = w2 * rr[d] + w2d * rrd[d]
        s3 += ag[d] * ag[d]
    f3 = _factor(s3, lim[2])
    for d in range(dim):
        ag[d] *= f3


@njit(cache=True)
def _clip(u, uu, v, amax, vmax, dt, tol, gov, ag, acc, bu) -> bool:
    """One vehicle's command uu clipped to |u| <= amax and |v + u dt| <= vmax, into u; the
    clipped part goes to the governor's offset (``gov``) or to the controller states'
    anti-windup (acc); whether it changed the command by more than ``tol``."""
    dim, nc = uu.shape[0], bu.shape[0]
    su = 0.0
    for d in range(dim):
        su += uu[d] * uu[d]
    fa = _factor(su, amax)
    sv = 0.0
    for d in range(dim):
        w = v[d] + (uu[d] * fa) * dt
        u[d] = w                       # next velocity, clipped below
        sv += w * w
    fv = _factor(sv, vmax)
    sa = 0.0
    for d in range(dim):
        w = (u[d] * fv - v[d]) / dt
        u[d] = w
        sa += w * w
    fa = _factor(sa, amax)
    dmax = 0.0
    for d in range(dim):
        u[d] *= fa
        delta = u[d] - uu[d]
        if abs(delta) > dmax:
            dmax = abs(delta)
        # anti-windup: with the governor the clipped part moves the offset r (the IAS
        # keeps its own command), without it the IAS states see the applied command
        if gov:
            ag[d] += delta
        else:
            for c in range(nc):
                acc[d, c] += delta * bu[c]
    return dmax > tol


@njit(cache=True)
def controller_step(e, ed, v, aff, active, X, r, rd, sat, M, bu, lim, par, u) -> int:
    """One FleetController step for every vehicle (executor/control/controller.py documents the
    law): reference governor, exact-ZOH controller update, norm saturation of the
    acceleration and of the next velocity, anti-windup. Inactive rows get u = 0 and keep
    their states.

    Parameters
    ----------
    e, ed : (N, dim) float arrays [m], [m/s], formation error and its rate.
    v : (N, dim) float array [m/s], vehicle velocities.
    aff : (N, dim) float array [m/s^2], feed-forward acceleration, added before the limits.
    active : (N,) bool array, the rows to control.
    X : (N, dim, nc) float array, controller states, updated in place.
    r, rd : (N, dim) float arrays [m], [m/s], governor offset and its rate, updated in place
        (used only with the governor, par[3] != 0).
    sat : (N,) bool array, output: True where the limits changed the command by more than
        lim[:, 6] (False for inactive rows).
    M : (nc + 2, nc + 1) float array, the controller update (module docstring).
    bu : (nc,) float array, Bd[:, 2], the input column of the anti-windup without the
        governor.
    lim : (N, 8) float array, per-vehicle limits (module docstring) [m], [m/s], [m/s^2].
    par : (4,) float array, [dt [s], -wn^2, -2 wn, 1 if governor else 0].
    u : (N, dim) float array [m/s^2], output: the applied acceleration.

    Returns
    -------
    int, the number of rows whose ``sat`` is set by this step.
    """
    n, dim = e.shape
    nc = X.shape[2]
    dt, w2, w2d = par[0], par[1], par[2]
    gov = par[3] != 0.0
    half_dt2 = 0.5 * dt * dt
    buf = np.zeros((6, dim))
    ec, ecd, rr, rrd, ag, uu = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5]
    acc = np.empty((dim, nc + 1))
    nsat = 0
    for i in range(n):
        if not active[i]:
            for d in range(dim):
                u[i, d] = 0.0
            sat[i] = False
            continue
        # 1. reference governor: project (e - r, e' - r') into the linear range by moving r,
        #    then r's own saturated critically damped path back to zero
        if gov:
            _governor(e[i], ed[i], r[i], rd[i], lim[i], w2, w2d, ec, ecd, rr, rrd, ag)
        else:
            for d in range(dim):
                ec[d] = e[i, d]
                ecd[d] = ed[i, d]
        # 2. controller: [X, e_c, e_c'] M -> [X+, u_fb]
        for d in range(dim):
            a0 = ec[d]
            a1 = ecd[d]
            for c in range(nc + 1):
                acc[d, c] = a0 * M[nc, c] + a1 * M[nc + 1, c]
            for j in range(nc):
                xj = X[i, d, j]
                for c in range(nc + 1):
                    acc[d, c] += xj * M[j, c]
            uu[d] = (acc[d, nc] + ag[d]) + aff[i, d]
        # 3. limits: |u| <= max_accel and |v + u dt| <= max_speed
        su = 0.0
        sv = 0.0
        for d in range(dim):
            su += uu[d] * uu[d]
            w = uu[d] * dt + v[i, d]
            sv += w * w
        amax, vmax = lim[i, 4], lim[i, 5]
        s_i = False
        if su <= amax * amax and sv <= vmax * vmax:
            for d in range(dim):
                u[i, d] = uu[d]
        else:
            s_i = _clip(u[i], uu, v[i], amax, vmax, dt, lim[i, 6], gov, ag, acc, bu)
        for d in range(dim):
            for c in range(nc):
                X[i, d, c] = acc[d, c]
        if gov:
            # the offset moves along its path (exact for constant a_gov)
            s4 = 0.0
            for d in range(dim):
                r[i, d] = rr[d] + rrd[d] * dt + half_dt2 * ag[d]
                rd[i, d] = rrd[d] + ag[d] * dt
                s4 += rd[i, d] * rd[i, d]
            f4 = _factor(s4, lim[i, 3])
            for d in range(dim):
                rd[i, d] *= f4
        sat[i] = s_i
        if s_i:
            nsat += 1
    return nsat


@njit(cache=True)
def formation_error(k, As, R, slot, slot_v, ref_p, ref_v, ptr, idx, wt, w_ref, rvs, active,
                    skip, ex_i, ex_f, e, ed):
    """The formation error e = p - p_des and its rate ed (N, 2) of every vehicle at plan
    step k (executor/control/coupling.py documents the weighted mean it implements).

    As : (>= N, 6) sensed states [x, y, z, vx, vy, vz] (rows < N: the vehicles); R (N, N,
    4): what vehicle i knows of neighbour j over the radio [x, y, vx, vy]
    (executor/level2/channel.py), or an empty (0, 0, 4) array: the neighbours' sensed
    states arrive at once (a perfect radio); slot,
    slot_v (K, N, 2) and ref_p, ref_v (K, 2): the nominal plan; ptr (N + 1,), idx (E,), wt
    (E,): the coupling W in CSR (row i: the vehicles i reacts to, with weights); w_ref (N,);
    rvs : the RV's row after a handover (the slots are then taken relative to it), or -1;
    active (N,) bool: inactive vehicles are nobody's reaction node and get e = 0; skip (E,)
    bool: formation terms replaced by a reaction this step; ex_i (X,) int64 reacting rows,
    ascending, and ex_f (X, 9) their terms [target x, y, target velocity x, y, displacement
    x, y, weight, acceleration x, y]: the reacting vehicle belongs at target + displacement.

    Parameters
    ----------
    k : int, plan step (row of the plan arrays).
    As : (>= N, 6) float array [m], [m/s], sensed states [x, y, z, vx, vy, vz].
    R : (N, N, 4) or (0, 0, 4) float array [m], [m/s], the neighbours' states as received.
    slot, slot_v : (K, N, 2) float arrays [m], [m/s], the plan's slots and their velocities.
    ref_p, ref_v : (K, 2) float arrays [m], [m/s], the plan's reference point and velocity.
    ptr : (N + 1,) int64 array, row starts of the coupling W in CSR.
    idx : (E,) int64 array, the vehicle of each CSR entry.
    wt : (E,) float array, the weight of each CSR entry.
    w_ref : (N,) float array, each vehicle's weight of the reference point (taken as 1 where
        a vehicle has lost every formation node and w_ref is 0).
    rvs : int, the RV's row after a handover, or -1.
    active : (N,) bool array, active vehicles (the others: nobody's node, e = ed = 0).
    skip : (E,) bool array, CSR entries replaced by a reaction this step.
    ex_i : (X,) int64 array, the row of each reaction term, ascending.
    ex_f : (X, 9) float array, the reaction terms [target [m] (2), target velocity [m/s] (2),
        displacement [m] (2), weight, acceleration [m/s^2] (2)].
    e : (N, 2) float array [m], output: the formation error.
    ed : (N, 2) float array [m/s], output: its rate.
    """
    n = e.shape[0]
    srx = sry = svx = svy = 0.0
    if rvs >= 0:
        srx, sry = slot[k, rvs, 0], slot[k, rvs, 1]
        svx, svy = slot_v[k, rvs, 0], slot_v[k, rvs, 1]
    q = 0                                   # the next reaction term (ex_i ascending)
    nx = ex_i.shape[0]
    radio = R.shape[0] > 0
    for i in range(n):
        sx, sy = slot[k, i, 0] - srx, slot[k, i, 1] - sry
        vx, vy = slot_v[k, i, 0] - svx, slot_v[k, i, 1] - svy
        x0 = x1 = x2 = x3 = xt = 0.0
        while q < nx and ex_i[q] == i:
            w = ex_f[q, 6]
            x0 += w * (ex_f[q, 0] + ex_f[q, 4] - sx)
            x1 += w * (ex_f[q, 1] + ex_f[q, 5] - sy)
            x2 += w * (ex_f[q, 2] - vx)
            x3 += w * (ex_f[q, 3] - vy)
            xt += w
            q += 1
        if not active[i]:
            e[i, 0] = 0.0
            e[i, 1] = 0.0
            ed[i, 0] = 0.0
            ed[i, 1] = 0.0
            continue
        a0 = a1 = a2 = a3 = rw = 0.0
        for c in range(ptr[i], ptr[i + 1]):
            j = idx[c]
            if skip[c] or not active[j]:
                continue
            w = wt[c]
            if radio:
                jx, jy, jvx, jvy = R[i, j, 0], R[i, j, 1], R[i, j, 2], R[i, j, 3]
            else:
                jx, jy, jvx, jvy = As[j, 0], As[j, 1], As[j, 3], As[j, 4]
            a0 += w * (jx - (slot[k, j, 0] - srx))
            a1 += w * (jy - (slot[k, j, 1] - sry))
            a2 += w * (jvx - (slot_v[k, j, 0] - svx))
            a3 += w * (jvy - (slot_v[k, j, 1] - svy))
            rw += w
        wr = w_ref[i]
        if rw + wr <= 0.0:
            wr = 1.0                # lost every formation node: track the reference point
        a0 += wr * ref_p[k, 0] + x0
        a1 += wr * ref_p[k, 1] + x1
        a2 += wr * ref_v[k, 0] + x2
        a3 += wr * ref_v[k, 1] + x3
        s = rw + wr + xt
        e[i, 0] = As[i, 0] - (a0 / s + sx)
        e[i, 1] = As[i, 1] - (a1 / s + sy)
        ed[i, 0] = As[i, 3] - (a2 / s + vx)
        ed[i, 1] = As[i, 4] - (a3 / s + vy)


@njit(cache=True)
def mix_feed_forward(k, a_ff, ref_a, rv_shift, ptr, wt, w_ref, skip, ex_i, ex_f, mix, aff):
    """aff (N, 2): the plan's feed-forward at step k (relative to the RV row ``rv_shift``
    after a handover, -1 for none), and for a reacting vehicle, when ``mix``, the weighted
    mean of it (weight: its formation terms not replaced this step + w_ref) and its
    reactions' accelerations (ex_f columns 6 weight, 7-8 acceleration; ex_i ascending).

    Parameters
    ----------
    k : int, plan step (row of the plan arrays).
    a_ff : (K, N, 2) float array [m/s^2], the plan's feed-forward of each vehicle.
    ref_a : (K, 2) float array [m/s^2], the plan's reference acceleration.
    rv_shift : int, the RV's row after a handover, or -1.
    ptr : (N + 1,) int64 array, row starts of the coupling W in CSR.
    wt : (E,) float array, the weight of each CSR entry.
    w_ref : (N,) float array, each vehicle's weight of the reference point.
    skip : (E,) bool array, CSR entries replaced by a reaction this step.
    ex_i : (X,) int64 array, the row of each reaction term, ascending.
    ex_f : (X, 9) float array, the reaction terms (``formation_error``).
    mix : bool, mix the reactions' accelerations in (else the plan's feed-forward only).
    aff : (N, 2) float array [m/s^2], output: the feed-forward of each vehicle.
    """
    n = aff.shape[0]
    q = 0
    nx = ex_i.shape[0] if mix else 0
    for i in range(n):
        if rv_shift >= 0:
            aff[i, 0] = a_ff[k, i, 0] - a_ff[k, rv_shift, 0] + ref_a[k, 0]
            aff[i, 1] = a_ff[k, i, 1] - a_ff[k, rv_shift, 1] + ref_a[k, 1]
        else:
            aff[i, 0] = a_ff[k, i, 0]
            aff[i, 1] = a_ff[k, i, 1]
        xw = ax = ay = 0.0
        while q < nx and ex_i[q] == i:
            w = ex_f[q, 6]
            xw += w
            ax += w * ex_f[q, 7]
            ay += w * ex_f[q, 8]
            q += 1
        if xw == 0.0:
            continue
        fw = w_ref[i]
        for c in range(ptr[i], ptr[i + 1]):
            if not skip[c]:
                fw += wt[c]
        s = fw + xw
        if s < 1e-12:
            s = 1e-12
        aff[i, 0] = (aff[i, 0] * fw + ax) / s
        aff[i, 1] = (aff[i, 1] * fw + ay) / s
