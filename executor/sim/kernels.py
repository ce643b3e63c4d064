"""Compiled per-step kernels of the runtime (numba): safety update, obstacle distances, the
fused control step (formation error + controller + safety) and the log-rate metrics.

Arithmetic only, over float64 / int64 / bool C-contiguous arrays owned by the calling objects
(executor/control/controller.py's FleetController, executor/sim/safety.py's SafetyMonitor); it holds no
state, imports nothing but numba and numpy, and must not talk to PyBullet or write files.
Every kernel loops over vehicles inside, so one Python call does the whole fleet's step.
``cache=True`` (compiled once per machine), no fastmath (results stay deterministic).

Array layouts (built by the owners, documented here once):

* controller: see executor/control/kernels.py;
* safety: ``pairs`` (P, 2) int64 rows i < j (the pairs with at least one vehicle);
  ``pair_f`` (P, 3) = [danger bound, radius sum, class: 0 vehicle-vehicle, 1 vehicle-UO];
  ``pair_in`` (P,) bool; ``obj_f`` (N, 3) = [radius, danger radius, speed bound (<= 0: no
  bound)]; ``circles`` (C, 4) = [x, y, r, obstacle index]; ``edges`` (E, 7) = [ax, ay, by,
  abx, aby, 1 / |ab|^2, dx/dy slope]; ``polys`` (Q, 3) int64 = [obstacle index, first edge,
  end edge]; ``ob_in`` (N, n_obstacles) bool; ``ms`` (5,) = [min vehicle-vehicle surface
  gap, min vehicle obstacle clearance, next obstacle check time, clearance tracked exactly
  below this, min vehicle-UO surface gap]; ``ep_i`` (cap, 2) int64 / ``ep_d`` (cap,)
  episode buffer: (row a, row b or -1 - obstacle) and distance.

The per-step kernels of the runtime's default path (``control_step``, ``log_step``) take
their many arrays packed by :func:`pack` into one buffer per dtype plus a layout table and
take views of them inside: the dispatcher's cost per call grows with the number of array
arguments (~0.08 us each, here; ~2 us for the 28 arrays of the fused step unpacked).

Shapes are not checked here (no bounds checks in compiled code): the owners check them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from executor.control.kernels import controller_step, formation_error, mix_feed_forward
from executor.packing import _v1, _v2, _v3

# ====================================================================== safety

@njit(cache=True)
def _obstacle_row(px, py, circles, edges, polys, out) -> None:
    """Signed distances [m] from (px, py) to every obstacle into out (n_obstacles,)
    (< 0 inside): circles directly, polygons as the nearest edge with an even-odd sign."""
    for c in range(circles.shape[0]):
        out[int(circles[c, 3])] = math.hypot(px - circles[c, 0], py - circles[c, 1]) - circles[c, 2]
    for q in range(polys.shape[0]):
        dmin = np.inf
        odd = False
        for k in range(polys[q, 1], polys[q, 2]):
            ax, ay, by, abx, aby, inv, slope = (edges[k, 0], edges[k, 1], edges[k, 2], edges[k, 3],
                                                edges[k, 4], edges[k, 5], edges[k, 6])
            apx = px - ax
            apy = py - ay
            t = (apx * abx + apy * aby) * inv
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
            d = math.hypot(apx - t * abx, apy - t * aby)
            if d < dmin:
                dmin = d
            if ((ay > py) != (by > py)) and (px < ax + apy * slope):
                odd = not odd
        out[polys[q, 0]] = -dmin if odd else dmin


@njit(cache=True)
def obstacle_distances(p, circles, edges, polys, n_obstacles):
    """(N, n_obstacles) signed distances [m] from points p (N, 2) to each obstacle.

    Parameters
    ----------
    p : (N, 2) float array [m], the points.
    circles : (C, 4) float array, [x, y, r, obstacle index] (module docstring) [m].
    edges : (E, 7) float array, the polygon edges (module docstring).
    polys : (Q, 3) int64 array, [obstacle index, first edge, end edge].
    n_obstacles : int, number of obstacles (columns of the result).

    Returns
    -------
    (N, n_obstacles) float array [m], distance of point i to obstacle k (< 0 inside).
    """
    out = np.empty((p.shape[0], n_obstacles))
    for i in range(p.shape[0]):
        _obstacle_row(p[i, 0], p[i, 1], circles, edges, polys, out[i])
    return out


@njit(cache=True)
def safety_update(t, p, present, pairs, pair_f, pair_in, obj_f, circles, edges, polys, ob_in,
                  ms, ep_i, ep_d) -> int:
    """One SafetyMonitor update (executor/sim/safety.py documents the definitions): positions p
    (N, >= 2) [m] (columns 0, 1 are x, y) at time t [s]; present (N,) bool or None (all).
    Updates pair_in, ob_in, ms in place; writes the episodes that start now into ep_i, ep_d
    (pairs first, then obstacles row by row) and returns their number.

    Parameters
    ----------
    t : float [s], time of the positions.
    p : (N, >= 2) float array [m], positions of the N monitored bodies.
    present : (N,) bool array or None, bodies present (None: all).
    pairs : (P, 2) int64 array, the monitored pairs (rows i < j).
    pair_f : (P, 3) float array, [danger bound [m], radius sum [m], class].
    pair_in : (P,) bool array, pairs inside their danger bound, updated in place.
    obj_f : (N, 3) float array, [radius [m], danger radius [m], speed bound [m/s] (<= 0: no
        bound)].
    circles, edges, polys : the obstacle layouts (module docstring).
    ob_in : (N, n_obstacles) bool array, bodies within their danger radius of an obstacle,
        updated in place.
    ms : (5,) float array, the running minima and the next obstacle check time (module
        docstring) [m], [s], updated in place.
    ep_i : (cap, 2) int64 array, output: (row a, row b or -1 - obstacle) of each new episode.
    ep_d : (cap,) float array [m], output: the distance at the start of each new episode.

    Returns
    -------
    int, the number of episodes written into ep_i, ep_d.
    """
    n = p.shape[0]
    nep = 0
    # pairs: rising edges of "centre distance < danger bound", minimum surface gap of the
    # pair's class; the squared distance screens out pairs that can do neither (with a
    # margin: the exact test on hypot decides)
    msep = ms[0]
    muo = ms[4]
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        if present is not None and not (present[i] and present[j]):
            pair_in[k] = False
            continue
        dx = p[i, 0] - p[j, 0]
        dy = p[i, 1] - p[j, 1]
        vv = pair_f[k, 2] == 0.0
        lim = max(pair_f[k, 0], (msep if vv else muo) + pair_f[k, 1])
        if dx * dx + dy * dy > lim * lim * (1.0 + 1e-9):
            pair_in[k] = False
            continue
        d = math.hypot(dx, dy)
        g = d - pair_f[k, 1]
        if vv:
            if g < msep:
                msep = g
        elif g < muo:
            muo = g
        inside = d < pair_f[k, 0]
        if inside and not pair_in[k]:
            ep_i[nep, 0] = i
            ep_i[nep, 1] = j
            ep_d[nep] = d
            nep += 1
        pair_in[k] = inside
    ms[0] = msep
    ms[4] = muo
    # obstacles: skipped while no vehicle can have reached its danger radius or beaten the
    # running minimum clearance (speed bounds); exact below ms[3]
    n_ob = ob_in.shape[1]
    if n_ob == 0 or t < ms[2]:
        return nep
    row = np.empty(n_ob)
    mclear = ms[1]
    g_next = np.inf
    bounded = True
    dmins = np.empty(n)
    for a in range(n):
        ctrl = obj_f[a, 1] > 0.0 and (present is None or present[a])
        if not ctrl:
            dmins[a] = np.inf
            for k in range(n_ob):
                ob_in[a, k] = False
            continue
        _obstacle_row(p[a, 0], p[a, 1], circles, edges, polys, row)
        dmin = np.inf
        for k in range(n_ob):
            if row[k] < dmin:
                dmin = row[k]
            inside = row[k] < obj_f[a, 1]
            if inside and not ob_in[a, k]:
                ep_i[nep, 0] = a
                ep_i[nep, 1] = -1 - k
                ep_d[nep] = row[k]
                nep += 1
            ob_in[a, k] = inside
        dmins[a] = dmin
        if dmin - obj_f[a, 0] < mclear:
            mclear = dmin - obj_f[a, 0]
    ms[1] = mclear
    for a in range(n):
        if obj_f[a, 2] <= 0.0:
            bounded = False
            break
        thr = max(obj_f[a, 1], obj_f[a, 0] + min(mclear, ms[3]))
        g = (dmins[a] - thr) / obj_f[a, 2]
        if g < g_next:
            g_next = g
    if not bounded:
        ms[2] = -np.inf
    else:
        ms[2] = t + g_next - 1e-9 if g_next > 0 else -np.inf
    return nep


# ====================================================================== the control stage

#: :func:`control_step`'s packed arrays, in :func:`executor.packing.pack` order: the plan's
#: slot, slot_v (K, N, 2), ref_p, ref_v, ref_a (K, 2), a_ff (K, N, 2); scratch (4, N, 2);
#: FleetController.kernel_state() (8); SafetyMonitor.kernel_state() (11); override (N, 2)
#: (NaN rows: the controller's command); active (N,) bool; present (N + M,) bool.
CONTROL_SLOTS = 29


@njit(cache=True)
def control_step(k, t, A, As, fb, ib, bb, lay, ptr, idx, wt, w_ref, skip, ex_i, ex_f, rvs,
                 mix, vc, R, u):
    """The runtime's control stage at plan step k, time t [s], in one call: the formation
    error of every active vehicle from the sensed states As (>= N, 6) (the coupling in CSR
    ptr, idx, wt with w_ref, minus the ``skip`` entries, plus the reaction terms ex_i, ex_f:
    executor/control/kernels.py ``formation_error``), the feed-forward (``mix_feed_forward``;
    ``rvs`` the RV row after a handover or -1, ``mix`` the predictive mix), the controller
    step with the velocities through the water A[:N, 3:5] - vc (the speed limit acts on
    them), the override rows, and the safety update on the true positions of every body
    A (N + M, 6). Writes the applied accelerations into u
    (N, 2). (fb, ib, bb, lay) : the packed :data:`CONTROL_SLOTS` arrays. Returns (saturated
    rows, new danger episodes).

    Parameters
    ----------
    k : int, plan step (row of the plan arrays).
    t : float [s], time of the step.
    A : (N + M, 6) float array [m], [m/s], true states [x, y, z, vx, vy, vz] of every body.
    As : (>= N, 6) float array [m], [m/s], the vehicles' sensed states.
    fb, ib, bb : 1-d float64, int64 and bool buffers of :func:`executor.packing.pack`.
    lay : (CONTROL_SLOTS, 4) int64 array, their layout table.
    ptr, idx, wt : (N + 1,) int64, (E,) int64, (E,) float arrays, the coupling W in CSR.
    w_ref : (N,) float array, each vehicle's weight of the reference point.
    skip : (E,) bool array, CSR entries replaced by a reaction this step.
    ex_i : (X,) int64 array, the row of each reaction term, ascending.
    ex_f : (X, 9) float array, the reaction terms (executor/control/kernels.py
        ``formation_error``).
    rvs : int, the RV's row after a handover, or -1.
    mix : bool, the predictive feed-forward mix.
    vc : (N, 2) float array [m/s], the water's velocity at each vehicle (zeros in calm water).
    R : (N, N, 4) or (0, 0, 4) float array, the neighbours' states as received over the radio
        (executor/control/kernels.py ``formation_error``).
    u : (N, 2) float array [m/s^2], output: the applied accelerations.

    Returns
    -------
    nsat : int, the number of rows the controller saturated.
    nep : int, the number of danger episodes that start now (written into the packed
        ep_i, ep_d).
    """
    slot, slot_v = _v3(fb, lay, 0), _v3(fb, lay, 1)
    ref_p, ref_v, ref_a = _v2(fb, lay, 2), _v2(fb, lay, 3), _v2(fb, lay, 4)
    buf = _v3(fb, lay, 6)
    e, ed, v, aff = buf[0], buf[1], buf[2], buf[3]
    active = _v1(bb, lay, 27)
    n = e.shape[0]
    formation_error(k, As, R, slot, slot_v, ref_p, ref_v, ptr, idx, wt, w_ref, rvs, active,
                    skip, ex_i, ex_f, e, ed)
    mix_feed_forward(k, _v3(fb, lay, 5), ref_a, rvs, ptr, wt, w_ref, skip, ex_i, ex_f, mix, aff)
    for i in range(n):
        v[i, 0] = A[i, 3] - vc[i, 0]
        v[i, 1] = A[i, 4] - vc[i, 1]
    nsat = controller_step(e, ed, v, aff, active,
                           _v3(fb, lay, 7), _v2(fb, lay, 8), _v2(fb, lay, 9), _v1(bb, lay, 10),
                           _v2(fb, lay, 11), _v1(fb, lay, 12), _v2(fb, lay, 13), _v1(fb, lay, 14), u)
    over = _v2(fb, lay, 26)
    for i in range(n):
        if not math.isnan(over[i, 0]):
            u[i, 0] = over[i, 0]
            u[i, 1] = over[i, 1]
    nep = safety_update(t, A, _v1(bb, lay, 28), _v2(ib, lay, 15), _v2(fb, lay, 16),
                        _v1(bb, lay, 17), _v2(fb, lay, 18), _v2(fb, lay, 19), _v2(fb, lay, 20),
                        _v2(ib, lay, 21), _v2(bb, lay, 22), _v1(fb, lay, 23), _v2(ib, lay, 24),
                        _v1(fb, lay, 25))
    return nsat, nep


# ====================================================================== log-rate metrics

#: :func:`log_step`'s packed arrays (float64), in :func:`executor.packing.pack` order: ref_p
#: (K, 2); slot (K, N, 2) world-frame slots minus the reference point (relative to the
#: initial RV); wp (W, 2) map waypoints; hold (N,), err_max (N,), track_max (N,), wp_min (W,),
#: err_last (N,).
LOG_SLOTS = 8


@njit(cache=True)
def log_step(k, t, A, rv, rvs, hold_speed, fb, lay, members, upres, yaw, row):
    """Trajectory rows and log-rate metrics of control step k (docs/formats.md defines the
    quantities): A (N + M, 6) states; rv the RV's row, rvs the same after a handover (else
    -1: the plan's slots are relative to the initial RV); members (N,) bool (others get a
    NaN formation error and leave the maxima alone); upres (M,) bool, UOs present. The
    formation error of a non-RV i is |(p_i - p_rv) - (slot_i - slot_rv)|, its distance to
    where the nominal geometry puts it relative to the RV's actual position; the RV's is its
    distance to its own nominal point. (fb, lay) : the packed :data:`LOG_SLOTS` arrays,
    updated in place: hold (N,) course over ground held below hold_speed, err_max /
    track_max (N,) running maxima (of the formation error and of the distance to the
    nominal slot), wp_min (W,) RV distance minima, err_last (N,) this step's formation
    errors. Writes row[:R] (R = N + present UOs) = the trajectory.csv numbers [t, x, y, vx,
    vy, speed, heading, formation error, yaw], vehicles then present UOs; yaw is the
    hull's heading ``yaw[i]``, or the course ``heading`` where that is NaN (points) and for
    UOs. Returns (largest member formation error now, largest |z| or |vz|, R).

    Parameters
    ----------
    k : int, plan step (row of the plan arrays).
    t : float [s], time of the step.
    A : (N + M, 6) float array [m], [m/s], true states [x, y, z, vx, vy, vz] of every body.
    rv : int, the RV's row.
    rvs : int, the RV's row after a handover, or -1.
    hold_speed : float [m/s], the speed below which the course over ground is held.
    fb : 1-d float64 buffer of :func:`executor.packing.pack`.
    lay : (LOG_SLOTS, 4) int64 array, its layout table.
    members : (N,) bool array, formation members.
    upres : (M,) bool array, UOs present.
    yaw : (N,) float array [rad], the hull headings (NaN: a point vehicle).
    row : (>= N + M, 9) float array, output: the trajectory rows (first R written).

    Returns
    -------
    emax : float [m], the largest member formation error (0 without members).
    zmax : float, the largest |z| [m] or |vz| [m/s] of the vehicles.
    R : int, the number of rows written (N + present UOs).
    """
    ref_p, slot, wp = _v2(fb, lay, 0), _v3(fb, lay, 1), _v2(fb, lay, 2)
    hold, err_max, track_max, wp_min = (_v1(fb, lay, 3), _v1(fb, lay, 4), _v1(fb, lay, 5),
                                        _v1(fb, lay, 6))
    err_last = _v1(fb, lay, 7)
    n = hold.shape[0]
    zmax = 0.0
    for i in range(n):
        vx, vy = A[i, 3], A[i, 4]
        spd = math.hypot(vx, vy)
        if spd >= hold_speed:
            hold[i] = math.atan2(vy, vx)
        row[i, 0] = t
        row[i, 1] = A[i, 0]
        row[i, 2] = A[i, 1]
        row[i, 3] = vx
        row[i, 4] = vy
        row[i, 5] = spd
        row[i, 6] = hold[i]
        row[i, 8] = hold[i] if np.isnan(yaw[i]) else yaw[i]
        z = max(abs(A[i, 2]), abs(A[i, 5]))
        if z > zmax:
            zmax = z
    px, py = A[rv, 0], A[rv, 1]
    sx = sy = 0.0
    if rvs >= 0:
        sx, sy = slot[k, rvs, 0], slot[k, rvs, 1]
    r0x, r0y = slot[k, rv, 0], slot[k, rv, 1]
    emax = 0.0
    for i in range(n):
        if i == rv:
            dx = px - (ref_p[k, 0] + r0x - sx)
            dy = py - (ref_p[k, 1] + r0y - sy)
        else:
            dx = (A[i, 0] - px) - (slot[k, i, 0] - r0x)
            dy = (A[i, 1] - py) - (slot[k, i, 1] - r0y)
        if not members[i]:
            row[i, 7] = np.nan
            err_last[i] = np.nan
            continue
        err = math.hypot(dx, dy)
        row[i, 7] = err
        err_last[i] = err
        if err > err_max[i]:
            err_max[i] = err
        if err > emax:
            emax = err
        q = math.hypot(A[i, 0] - (ref_p[k, 0] + slot[k, i, 0] - sx),
                       A[i, 1] - (ref_p[k, 1] + slot[k, i, 1] - sy))
        if q > track_max[i]:
            track_max[i] = q
    for w in range(wp.shape[0]):
        d = math.hypot(wp[w, 0] - px, wp[w, 1] - py)
        if d < wp_min[w]:
            wp_min[w] = d
    r = n
    for j in range(upres.shape[0]):
        if not upres[j]:
            continue
        a = n + j
        vx, vy = A[a, 3], A[a, 4]
        row[r, 0] = t
        row[r, 1] = A[a, 0]
        row[r, 2] = A[a, 1]
        row[r, 3] = vx
        row[r, 4] = vy
        row[r, 5] = math.hypot(vx, vy)
        row[r, 6] = math.atan2(vy, vx)
        row[r, 7] = np.nan
        row[r, 8] = row[r, 6]
        r += 1
    return emax, zmax, r
