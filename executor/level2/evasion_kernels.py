"""Compiled (numba) kernels of the last-resort evasion (executor/level2/evasion.py): the trigger
over the candidate pairs (``threatened``) and the candidate choice (``choose``).

These kernels are the implementation, imported lazily by executor/level2/evasion.py.
tests/level2/reference_kernels.py defines the same trigger and choice in plain numpy; the tests
compare them on random scenes (tests/level2/test_evasion.py, test_obstacles.py).
``choose`` stops a candidate's evaluation as soon as it can no longer beat the best one so
far. Inputs: float64 / int64 / bool C-contiguous arrays; no fastmath (the same inputs give
the same bytes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from executor.level2.obstacle_kernels import elem_dist


@njit(cache=True)
def evasion_reach(v: np.ndarray, danger: np.ndarray, max_accel: np.ndarray, H: float,
                  margin: float, hold: float) -> np.ndarray:
    """(N,) reach [m] of each vehicle's evasion over the horizon H: (|v_i| + max_accel_i H / 2)
    H + danger_i + margin + hold (executor/level2/evasion.py, ``evasion_reach``).

    Parameters
    ----------
    v : (N, 2) float array [m/s], vehicle velocities.
    danger : (N,) float array [m], danger radii.
    max_accel : (N,) float array [m/s^2].
    H : float [s], the horizon.
    margin, hold : float [m], the evasion's margin and hold band.

    Returns
    -------
    (N,) float array [m], the reach of each vehicle.
    """
    n = v.shape[0]
    out = np.empty(n)
    for i in range(n):
        sp = np.hypot(v[i, 0], v[i, 1])
        out[i] = (sp + 0.5 * max_accel[i] * H) * H + danger[i] + margin + hold
    return out


@njit(cache=True)
def object_reach(v: np.ndarray, ctrl: np.ndarray, danger: np.ndarray, max_accel: np.ndarray,
                 v_obj: np.ndarray, obj_radius: np.ndarray, H: float, margin: float,
                 hold: float) -> tuple[np.ndarray, np.ndarray]:
    """The evasion's pair-search reach: vehicle i's (N,) and object j's (M,) [m] over the
    horizon H, speeds relative to the controlled vehicles' mean velocity vbar (NaN without
    one; |v_i - v_j| <= |v_i - vbar| + |v_j - vbar|, as in the reactions' pair search); a
    candidate's own displacement is at most 0.5 max_accel H^2 (limiting the speed is a
    projection onto a disc, which never lengthens the change of velocity).

    Parameters
    ----------
    v : (N, 2) float array [m/s], vehicle velocities.
    ctrl : (N,) bool array, controlled vehicles (they define vbar).
    danger : (N,) float array [m], danger radii.
    max_accel : (N,) float array [m/s^2].
    v_obj : (M, 2) float array [m/s], object velocities.
    obj_radius : (M,) float array [m], object body radii.
    H : float [s], the horizon.
    margin, hold : float [m], the evasion's margin and hold band.

    Returns
    -------
    ra : (N,) float array [m], (|v_i - vbar| + max_accel_i H / 2) H + danger_i + margin +
        hold.
    rb : (M,) float array [m], |v_j - vbar| H + obj_radius_j.
    """
    n = v.shape[0]
    s0 = 0.0
    s1 = 0.0
    cnt = 0
    for i in range(n):
        if ctrl[i]:
            s0 += v[i, 0]
            s1 += v[i, 1]
            cnt += 1
    b0 = s0 / cnt if cnt else np.nan
    b1 = s1 / cnt if cnt else np.nan
    ra = np.empty(n)
    for i in range(n):
        s = np.hypot(v[i, 0] - b0, v[i, 1] - b1)
        ra[i] = (s + 0.5 * max_accel[i] * H) * H + danger[i] + margin + hold
    m = v_obj.shape[0]
    rb = np.empty(m)
    for j in range(m):
        rb[j] = np.hypot(v_obj[j, 0] - b0, v_obj[j, 1] - b1) * H + obj_radius[j]
    return ra, rb


@njit(cache=True, inline="always")
def _clear(d: np.ndarray, w: np.ndarray, bound: np.ndarray, ks: np.ndarray, nk: int,
           ns: int, H: float, ax: float, ay: float, margin: float, pen: float,
           best: float) -> tuple[float, bool]:
    """Smallest distance minus bound over objects ks[:nk] and samples H (s + 1) / ns, the
    vehicle accelerating at (ax, ay), relative positions d + w t - a t^2 / 2.
    Stops early, returning True, once min(clear, margin) - pen <= best (the candidate can
    no longer win)."""
    cl = np.inf
    for kk in range(nk):
        k = ks[kk]
        for s in range(ns):
            t = H * (s + 1) / ns
            rx = (d[k, 0] + w[k, 0] * t) - (0.5 * ax) * (t * t)
            ry = (d[k, 1] + w[k, 1] * t) - (0.5 * ay) * (t * t)
            e = math.sqrt(rx * rx + ry * ry) - bound[k]
            if e < cl:
                cl = e
                if min(cl, margin) - pen <= best:
                    return cl, True
    return cl, False


@njit(cache=True, inline="always")
def _clear_obs(E: np.ndarray, oks: np.ndarray, no: int, ns: int, H: float, px: float,
               py: float, vx: float, vy: float, ax: float, ay: float, bound: float
               ) -> tuple[float, int]:
    """Smallest f_e - bound over elements oks[:no] and samples H (s + 1) / ns of the vehicle
    path p + v t + a t^2 / 2, and its element (the first in element-major order)."""
    cl = np.inf
    ce = -1
    for kk in range(no):
        e = oks[kk]
        for s in range(ns):
            t = H * (s + 1) / ns
            x = (px + vx * t) + (0.5 * ax) * (t * t)
            y = (py + vy * t) + (0.5 * ay) * (t * t)
            f = elem_dist(E, e, x, y) - bound
            if f < cl:
                cl = f
                ce = e
    return cl, ce


@njit(cache=True)
def _clear_all(d: np.ndarray, w: np.ndarray, bound: np.ndarray, ks: np.ndarray, nk: int,
               ns: int, H: float, ax: float, ay: float) -> tuple[float, int]:
    """``_clear`` without the early stop, and the pair that sets it (-1 without pairs)."""
    cl = np.inf
    ck = -1
    for kk in range(nk):
        k = ks[kk]
        for s in range(ns):
            t = H * (s + 1) / ns
            rx = (d[k, 0] + w[k, 0] * t) - (0.5 * ax) * (t * t)
            ry = (d[k, 1] + w[k, 1] * t) - (0.5 * ay) * (t * t)
            e = math.sqrt(rx * rx + ry * ry) - bound[k]
            if e < cl:
                cl = e
                ck = k
    return cl, ck


@njit(cache=True, inline="always")
def _candidates(A: np.ndarray, A0: np.ndarray, amax: float, anx: float, any_: float,
                vx0: float, vy0: float, vmax: float, dt: float) -> None:
    """A[:len(A0) + 1]: the candidates A0 x amax and the current acceleration, each limited
    so that |v + a dt| <= vmax (scaled onto that disc)."""
    c0 = A0.shape[0]
    for c in range(c0):
        A[c, 0] = A0[c, 0] * amax
        A[c, 1] = A0[c, 1] * amax
    A[c0, 0] = anx
    A[c0, 1] = any_
    if dt > 0:
        for c in range(c0 + 1):
            vx = vx0 + A[c, 0] * dt
            vy = vy0 + A[c, 1] * dt
            sp = math.hypot(vx, vy)
            if sp > vmax:
                f = vmax / sp
                vx = vx * f
                vy = vy * f
            A[c, 0] = (vx - vx0) / dt
            A[c, 1] = (vy - vy0) / dt


@njit(cache=True)
def choose(vehicles: np.ndarray, starts: np.ndarray, d: np.ndarray, w: np.ndarray,
           bound: np.ndarray, dmin: np.ndarray, v: np.ndarray, an: np.ndarray,
           max_accel: np.ndarray, max_speed: np.ndarray, was: np.ndarray, dt: float,
           A0: np.ndarray, H: float, margin: float, step: float, nmin: int, nmax: int,
           out: np.ndarray, p: np.ndarray, danger: np.ndarray, ostarts: np.ndarray,
           oelem: np.ndarray, odmin: np.ndarray, E: np.ndarray, wobs: float, A0m: np.ndarray,
           info: np.ndarray) -> None:
    """Fill out[i] (row i of vehicles[q]) with its evasive acceleration, or leave NaN.
    Pairs starts[q]:starts[q + 1] of d / w / bound / dmin belong to vehicles[q]; its map
    elements are oelem[ostarts[q]:ostarts[q + 1]] (constant-velocity minima odmin). A
    vehicle with elements in play takes its candidates from A0m (finer), scores min(clear,
    margin) - (pen - wobs (min(clear_map, margin) - margin)) over all of them and writes
    info[i] = [blocked, pair, element].

    For each threatened vehicle: the candidates A0 x max_accel and its current
    acceleration, limited by max_speed; only objects (and map elements) that some candidate
    could bring within the margin count (the others cannot change a score clipped at it);
    samples every ``step`` of relative motion (at least nmin, at most nmax). A vehicle not
    yet evading whose current acceleration keeps the margin(s) is left alone. Score
    min(clear, margin) - 1e-3 |A - a_now| / amax, the first best wins; with map elements
    the score also subtracts wobs (margin - min(clear_map, margin)), and blocked is set when
    the choice keeps one of the two margins short while the map cuts into some candidate's.

    Parameters
    ----------
    vehicles : (Q,) int64 array, rows of the threatened vehicles.
    starts : (Q + 1,) int64 array, their pair ranges.
    d : (P, 2) float array [m], offset p_j - p_i of each pair.
    w : (P, 2) float array [m/s], relative velocity v_j - v_i of each pair.
    bound : (P,) float array [m], danger_i + radius_j of each pair.
    dmin : (P,) float array [m], constant-velocity closest approach of each pair.
    v : (N, 2) float array [m/s], vehicle velocities.
    an : (N, 2) float array [m/s^2], the vehicles' current accelerations.
    max_accel, max_speed : (N,) float arrays [m/s^2], [m/s].
    was : (N,) bool array, vehicles evading at the previous step.
    dt : float [s], control period; with dt > 0 every candidate keeps |v + a dt| <=
        max_speed.
    A0 : (C0, 2) float array, candidate accelerations per unit max_accel.
    H : float [s], the horizon.
    margin : float [m], the clearance kept beyond the bounds.
    step : float [m], largest relative motion between two time samples.
    nmin, nmax : int, fewest and most time samples.
    out : (N, 2) float array [m/s^2], output: rows of the vehicles that evade (others
        untouched).
    p : (N, 2) float array [m], vehicle positions.
    danger : (N,) float array [m], danger radii (the map's bound).
    ostarts : (Q + 1,) int64 array, the map element ranges of the threatened vehicles.
    oelem : (L,) int64 array, element rows of ``E``.
    odmin : (L,) float array [m], constant-velocity minimum f_e of each.
    E : (M, 6) float array, the element table (executor/level2/obstacle_kernels.py).
    wobs : float, weight of the map margin's shortfall.
    A0m : (C1, 2) float array, the finer candidate table per unit max_accel (map in play).
    info : (N, 3) int64 array, output: [blocked (0 / 1), pair row of the closest object or
        -1, element row of the closest approach] of the vehicles with map elements in play
        (others untouched).
    """
    c0 = A0.shape[0]
    cm = A0m.shape[0]
    A = np.empty((max(c0, cm) + 1, 2))
    ks = np.empty(d.shape[0], np.int64)
    oks = np.empty(oelem.shape[0], np.int64)
    for q in range(vehicles.shape[0]):
        i = vehicles[q]
        amax = max_accel[i]
        _candidates(A, A0, amax, an[i, 0], an[i, 1], v[i, 0], v[i, 1], max_speed[i], dt)
        aeff = 0.0
        for c in range(c0 + 1):
            aeff = max(aeff, math.hypot(A[c, 0], A[c, 1]))
        reach = 0.5 * aeff * H * H
        nk = 0
        wmax = 0.0
        for k in range(starts[q], starts[q + 1]):
            if dmin[k] - reach < bound[k] + margin:
                ks[nk] = k
                nk += 1
                wmax = max(wmax, math.hypot(w[k, 0], w[k, 1]))
        no = 0
        for k in range(ostarts[q], ostarts[q + 1]):
            if odmin[k] - reach < danger[i] + margin:
                oks[no] = oelem[k]
                no += 1
        if no > 0:
            wmax = max(wmax, math.hypot(v[i, 0], v[i, 1]))
        wmax = wmax + amax * H
        ns = int(min(float(nmax), max(float(nmin), math.ceil(H * wmax / step))))
        if no > 0:
            # next to the map: the finer candidate table (its largest level is A0's)
            _candidates(A, A0m, amax, an[i, 0], an[i, 1], v[i, 0], v[i, 1], max_speed[i], dt)
            _choose_map(i, A, cm + 1, d, w, bound, ks, nk, oks, no, ns, H, margin, p, v, an,
                        amax, was[i], danger[i], E, wobs, out, info)
        else:
            _choose_objects(i, A, c0 + 1, d, w, bound, ks, nk, ns, H, margin, an, amax,
                            was[i], out)


@njit(cache=True)
def _choose_objects(i: int, A: np.ndarray, nc: int, d: np.ndarray, w: np.ndarray,
                    bound: np.ndarray, ks: np.ndarray, nk: int, ns: int, H: float,
                    margin: float, an: np.ndarray, amax: float, was: bool,
                    out: np.ndarray) -> None:
    """``choose`` for a vehicle without map elements in play: candidates A[:nc]."""
    if not was:
        cl, _ = _clear(d, w, bound, ks, nk, ns, H, an[i, 0], an[i, 1], margin, 0.0, -np.inf)
        if cl >= margin:
            return
    best = -np.inf
    bc = 0
    for c in range(nc):
        dev = math.hypot(A[c, 0] - an[i, 0], A[c, 1] - an[i, 1]) / max(amax, 1e-12)
        pen = 1e-3 * dev
        cl, dead = _clear(d, w, bound, ks, nk, ns, H, A[c, 0], A[c, 1], margin, pen, best)
        if dead:
            continue
        sc = min(cl, margin) - pen
        if sc > best:
            best = sc
            bc = c
    out[i, 0] = A[bc, 0]
    out[i, 1] = A[bc, 1]


@njit(cache=True)
def _choose_map(i: int, A: np.ndarray, nc: int, d: np.ndarray, w: np.ndarray,
                bound: np.ndarray, ks: np.ndarray, nk: int, oks: np.ndarray, no: int,
                ns: int, H: float, margin: float, p: np.ndarray, v: np.ndarray,
                an: np.ndarray, amax: float, was: bool, danger: float, E: np.ndarray,
                wobs: float, out: np.ndarray, info: np.ndarray) -> None:
    """``choose`` for a vehicle with map elements oks[:no] in play: candidates A[:nc],
    every one scored in full; writes info[i]."""
    px, py, vx, vy = p[i, 0], p[i, 1], v[i, 0], v[i, 1]
    if not was:
        co, _ = _clear_obs(E, oks, no, ns, H, px, py, vx, vy, an[i, 0], an[i, 1], danger)
        cl, _ = _clear_all(d, w, bound, ks, nk, ns, H, an[i, 0], an[i, 1])
        if cl >= margin and co >= margin:
            return
    best = -np.inf
    bc = 0
    map_cost = False
    short = False                     # the best candidate keeps a margin short
    for c in range(nc):
        co, _ = _clear_obs(E, oks, no, ns, H, px, py, vx, vy, A[c, 0], A[c, 1], danger)
        cl, _ = _clear_all(d, w, bound, ks, nk, ns, H, A[c, 0], A[c, 1])
        map_cost = map_cost or co < margin
        dev = math.hypot(A[c, 0] - an[i, 0], A[c, 1] - an[i, 1]) / max(amax, 1e-12)
        pen = 1e-3 * dev - wobs * (min(co, margin) - margin)
        sc = min(cl, margin) - pen
        if sc > best:
            best = sc
            bc = c
            short = co < margin or cl < margin
    out[i, 0] = A[bc, 0]
    out[i, 1] = A[bc, 1]
    _, ke = _clear_obs(E, oks, no, ns, H, px, py, vx, vy, A[bc, 0], A[bc, 1], danger)
    _, kp = _clear_all(d, w, bound, ks, nk, ns, H, A[bc, 0], A[bc, 1])
    info[i, 0] = 1 if short and map_cost else 0
    info[i, 1] = kp
    info[i, 2] = ke


@njit(cache=True)
def threat_flags(a: np.ndarray, j: np.ndarray, p: np.ndarray, v: np.ndarray, p_obj: np.ndarray,
                 v_obj: np.ndarray, danger: np.ndarray, orad: np.ndarray, evading: np.ndarray,
                 H: float, margin: float, band_held: float):
    """Per candidate pair (a, j) (see ``threatened``): the offset d = p_j - p_i, the
    relative velocity w = v_j - v_i, the bound danger_i + radius_j, the constant-velocity
    closest approach dmin over [0, H], and whether the pair threatens.

    Parameters
    ----------
    a : (P,) int64 array, the vehicle row of each pair.
    j : (P,) int64 array, the object row of each pair.
    p, v : (N, 2) float arrays [m], [m/s], vehicle positions and velocities.
    p_obj, v_obj : (M, 2) float arrays [m], [m/s], object positions and velocities.
    danger : (N,) float array [m], danger radii.
    orad : (M,) float array [m], object body radii.
    evading : (N,) bool array, vehicles evading at the previous step.
    H : float [s], the horizon.
    margin : float [m], the trigger band beyond the bound.
    band_held : float [m], the band while the vehicle evades.

    Returns
    -------
    d : (P, 2) float array [m], p_j - p_i.
    w : (P, 2) float array [m/s], v_j - v_i.
    bound : (P,) float array [m], danger_i + radius_j.
    dmin : (P,) float array [m], the closest approach over [0, H].
    thr : (P,) bool array, (j closes in or i evades) and dmin < bound + (band_held if i
        evades, else margin).
    """
    P = a.shape[0]
    d = np.empty((P, 2))
    w = np.empty((P, 2))
    bound = np.empty(P)
    dmin = np.empty(P)
    thr = np.zeros(P, np.bool_)
    for q in range(P):
        i, k = a[q], j[q]
        dx, dy = p_obj[k, 0] - p[i, 0], p_obj[k, 1] - p[i, 1]
        wx, wy = v_obj[k, 0] - v[i, 0], v_obj[k, 1] - v[i, 1]
        d[q, 0], d[q, 1], w[q, 0], w[q, 1] = dx, dy, wx, wy
        dot = dx * wx + dy * wy
        ts = -dot / max(wx * wx + wy * wy, 1e-12)
        ts = min(max(ts, 0.0), H)
        dmin[q] = math.hypot(dx + wx * ts, dy + wy * ts)
        bound[q] = danger[i] + orad[k]
        held = evading[i]
        band = band_held if held else margin
        thr[q] = (dot < 0.0 or held) and dmin[q] < bound[q] + band
    return d, w, bound, dmin, thr


@njit(cache=True)
def threatened(a: np.ndarray, j: np.ndarray, p: np.ndarray, v: np.ndarray, p_obj: np.ndarray,
               v_obj: np.ndarray, danger: np.ndarray, orad: np.ndarray, evading: np.ndarray,
               H: float, margin: float, band_held: float, extra: np.ndarray):
    """The trigger of ``evasion.evasion_accel`` over the candidate pairs (a, j) sorted by a:
    returns (vehicles, starts, d, w, bound, dmin, idx) for the vehicles with a threat (from
    an object, or ``extra[i]``: from the map), their pairs only (idx: their rows in a / j),
    in pair order. A pair threatens when j closes in (d.w < 0) or i evades already, and its
    constant-velocity closest approach over [0, H] comes within bound + margin (+ the hold
    band while evading).

    Parameters
    ----------
    a : (P,) int64 array, the vehicle row of each pair, ascending.
    j : (P,) int64 array, the object row of each pair.
    p, v : (N, 2) float arrays [m], [m/s], vehicle positions and velocities.
    p_obj, v_obj : (M, 2) float arrays [m], [m/s], object positions and velocities.
    danger : (N,) float array [m], danger radii.
    orad : (M,) float array [m], object body radii.
    evading : (N,) bool array, vehicles evading at the previous step.
    H : float [s], the horizon.
    margin : float [m], the trigger band beyond the bound.
    band_held : float [m], the band while the vehicle evades.
    extra : (N,) bool array, vehicles threatened by the map (counted for the vehicles with
        some pair).

    Returns
    -------
    vehicles : (Q,) int64 array, rows of the threatened vehicles, ascending.
    starts : (Q + 1,) int64 array, vehicles[q]'s pairs are rows starts[q]:starts[q + 1] of
        the arrays below.
    d, w, bound, dmin : (R, 2), (R, 2), (R,), (R,) float arrays [m], [m/s], [m], [m],
        ``threat_flags``'s values of every pair of those vehicles.
    idx : (R,) int64 array, the rows of those pairs in a / j.
    """
    P = a.shape[0]
    d, w, bound, dmin, thr = threat_flags(a, j, p, v, p_obj, v_obj, danger, orad, evading, H,
                                          margin, band_held)
    # keep every pair of each vehicle with a threat (a is sorted)
    keep = np.zeros(P, np.bool_)
    nv = 0
    q = 0
    while q < P:
        e = q
        hit = False
        while e < P and a[e] == a[q]:
            hit = hit or thr[e]
            e += 1
        hit = hit or extra[a[q]]
        if hit:
            keep[q:e] = True
            nv += 1
        q = e
    vehicles = np.empty(nv, np.int64)
    starts = np.empty(nv + 1, np.int64)
    idx = np.flatnonzero(keep)
    c = 0
    for r in range(idx.shape[0]):
        if r == 0 or a[idx[r]] != a[idx[r - 1]]:
            vehicles[c] = a[idx[r]]
            starts[c] = r
            c += 1
    starts[nv] = idx.shape[0]
    return vehicles, starts, d[idx], w[idx], bound[idx], dmin[idx], idx
