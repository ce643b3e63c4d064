"""Compiled (numba) kernels of Level 2's obstacle geometry (executor/level2/obstacles.py): distances
from points to the map's obstacle elements, the elements near each vehicle, the predictive
side-step's free distances and its choice of step, a squeeze's map deficit and the
evasion's obstacle trigger.

These kernels are the implementation, imported lazily by executor/level2/obstacles.py and
evasion_kernels.py. tests/level2/reference_kernels.py holds plain numpy definitions that
tests/level2/test_obstacles.py compares with on random scenes. Inputs: float64 /
int64 / bool C-contiguous arrays; no fastmath (the same inputs give the same bytes).

Element table ``E`` (M, 6), one row per element (``obstacles.ObstacleField``):

* circle ``[0, cx, cy, r, 0, 0]``: f(x) = |x - c| - r;
* segment ``[1, ax, ay, ex, ey, e.e]`` (a polygon or box edge from a to a + e): f(x) =
  distance from x to the segment (the vehicle is outside every obstacle);
* half-plane ``[2, nx, ny, c, 0, 0]`` (a map bound, n pointing into the map): f(x) = n.x - c.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def elem_dist(E: np.ndarray, e: int, x: float, y: float) -> float:
    """f_e(x, y) [m] of element row e (module docstring).

    Parameters
    ----------
    E : (M, 6) float array, the element table.
    e : int, element row of E.
    x, y : float [m], the point.

    Returns
    -------
    float [m], f_e(x, y).
    """
    k = E[e, 0]
    if k == 0.0:
        dx = x - E[e, 1]
        dy = y - E[e, 2]
        return math.sqrt(dx * dx + dy * dy) - E[e, 3]
    if k == 1.0:
        qx = x - E[e, 1]
        qy = y - E[e, 2]
        ex = E[e, 3]
        ey = E[e, 4]
        tt = (qx * ex + qy * ey) / E[e, 5]
        tt = tt if tt > 0.0 else 0.0
        tt = tt if tt < 1.0 else 1.0
        dx = qx - tt * ex
        dy = qy - tt * ey
        return math.sqrt(dx * dx + dy * dy)
    return E[e, 1] * x + E[e, 2] * y - E[e, 3]


@njit(cache=True)
def distances(E: np.ndarray, elem: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(K,) f_{elem[k]}(x[k]) [m] for points x (K, 2).

    Parameters
    ----------
    E : (M, 6) float array, the element table.
    elem : (K,) int64 array, element rows of E.
    x : (K, 2) float array [m], the points.

    Returns
    -------
    (K,) float array [m], f_{elem[k]}(x[k]).
    """
    out = np.empty(elem.shape[0])
    for k in range(elem.shape[0]):
        out[k] = elem_dist(E, elem[k], x[k, 0], x[k, 1])
    return out


@njit(cache=True)
def path_deficits(E: np.ndarray, elems: np.ndarray, limit: np.ndarray, path: np.ndarray
                  ) -> np.ndarray:
    """(C,) max(0, max over samples t and elements k of limit[k] - f_{elems[k]}(path[c, t]))
    [m] for paths (C, T, 2) (``obstacles.path_deficits``).

    Parameters
    ----------
    E : (M, 6) float array, the element table.
    elems : (K,) int64 array, element rows of E.
    limit : (K,) float array [m], the distance to keep from each.
    path : (C, T, 2) float array [m], C paths of T sampled positions.

    Returns
    -------
    (C,) float array [m], each path's deficit (>= 0).
    """
    nc, nt = path.shape[0], path.shape[1]
    out = np.zeros(nc)
    for c in range(nc):
        for t in range(nt):
            for k in range(elems.shape[0]):
                e = limit[k] - elem_dist(E, elems[k], path[c, t, 0], path[c, t, 1])
                if e > out[c]:
                    out[c] = e
    return out


@njit(cache=True)
def inside_bounds(p: np.ndarray, act: np.ndarray, reach: np.ndarray, x0: float, y0: float,
                  x1: float, y1: float) -> bool:
    """Every active vehicle's reach lies strictly inside the bounds (x0, y0, x1, y1): the
    bounding box of the active positions, grown by the largest active reach (at least one
    vehicle active).

    Parameters
    ----------
    p : (N, 2) float array [m], vehicle positions.
    act : (N,) bool array, active vehicles.
    reach : (N,) float array [m], each vehicle's reach.
    x0, y0, x1, y1 : float [m], the bounds (xmin, ymin, xmax, ymax).

    Returns
    -------
    bool, True when the grown box lies strictly inside the bounds.
    """
    lo0 = np.inf
    lo1 = np.inf
    hi0 = -np.inf
    hi1 = -np.inf
    ra = -np.inf
    for i in range(p.shape[0]):
        if act[i]:
            lo0 = min(lo0, p[i, 0])
            lo1 = min(lo1, p[i, 1])
            hi0 = max(hi0, p[i, 0])
            hi1 = max(hi1, p[i, 1])
            ra = max(ra, reach[i])
    return lo0 - ra > x0 and lo1 - ra > y0 and hi0 + ra < x1 and hi1 + ra < y1


@njit(cache=True)
def map_threatened(p: np.ndarray, v: np.ndarray, act: np.ndarray, starts: np.ndarray,
                   elem: np.ndarray, E: np.ndarray, danger: np.ndarray, evading: np.ndarray,
                   H: float, margin: float, band_held: float) -> bool:
    """Some active vehicle is threatened by one of its near elements (CSR ``starts`` /
    ``elem`` of ``near_elements``): the evasion's map trigger, ``obstacle_threats``.

    Parameters
    ----------
    p, v : (N, 2) float arrays [m], [m/s], vehicle positions and velocities.
    act : (N,) bool array, the vehicles that count.
    starts : (N + 1,) int64 array, vehicle i's entries are starts[i]:starts[i + 1] of elem.
    elem : (K,) int64 array, element rows of E.
    E : (M, 6) float array, the element table.
    danger : (N,) float array [m], danger radii.
    evading : (N,) bool array, vehicles evading at the previous step.
    H : float [s], the horizon.
    margin : float [m], the trigger band beyond the danger radius.
    band_held : float [m], the band while the vehicle evades.

    Returns
    -------
    bool, True when ``obstacle_threats`` threatens some active vehicle.
    """
    _, threat = obstacle_threats(p, v, starts, elem, E, danger, evading, H, margin, band_held)
    for i in range(p.shape[0]):
        if threat[i] and act[i]:
            return True
    return False


@njit(cache=True)
def near_elements(p: np.ndarray, act: np.ndarray, reach: np.ndarray, E: np.ndarray):
    """Elements within reach[i] of each active vehicle i (f_e(p_i) <= reach_i).

    Returns (starts (N + 1,) int64, elem (K,) int64, dist (K,) float): vehicle i's elements
    are elem[starts[i]:starts[i + 1]], ascending, with their f_e(p_i).

    Parameters
    ----------
    p : (N, 2) float array [m], vehicle positions.
    act : (N,) bool array, the vehicles to search for (the others get no entries).
    reach : (N,) float array [m], each vehicle's reach.
    E : (M, 6) float array, the element table.

    Returns
    -------
    starts : (N + 1,) int64 array, vehicle i's entries are starts[i]:starts[i + 1].
    elem : (K,) int64 array, element rows of E.
    dist : (K,) float array [m], f_e(p_i) of each entry.
    """
    n = p.shape[0]
    m = E.shape[0]
    starts = np.zeros(n + 1, np.int64)
    idx = np.empty(n * m, np.int64)
    dd = np.empty(n * m)
    c = 0
    for i in range(n):
        starts[i] = c
        if act[i]:
            for e in range(m):
                d = elem_dist(E, e, p[i, 0], p[i, 1])
                if d <= reach[i]:
                    idx[c] = e
                    dd[c] = d
                    c += 1
    starts[n] = c
    return starts, idx[:c].copy(), dd[:c].copy()


@njit(cache=True)
def _free(E: np.ndarray, elem: np.ndarray, lo: int, hi: int, ox: float, oy: float,
          dx: float, dy: float, smax: float, R: float, h: float) -> tuple[float, int]:
    """Free distance [m] from (ox, oy) along the unit direction (dx, dy), up to smax: the
    last sample s_q = min(q h, smax) before one where some element e of elem[lo:hi] has
    f_e < min(R, f_e(origin)) (no closer than R, nor than now where it is closer already).
    Returns (free distance, the element that stopped it or -1)."""
    if smax <= 0.0:
        return 0.0, -1
    base = np.empty(hi - lo)
    for k in range(lo, hi):
        b = elem_dist(E, elem[k], ox, oy)
        base[k - lo] = b if b < R else R
    nq = int(math.ceil(smax / h))
    prev = 0.0
    for q in range(1, nq + 1):
        s = min(q * h, smax)
        x = ox + s * dx
        y = oy + s * dy
        for k in range(lo, hi):
            if elem_dist(E, elem[k], x, y) < base[k - lo]:
                return prev, elem[k]
        prev = s
    return smax, -1


@njit(cache=True)
def _free_swept(E, elem, lo, hi, px, py, vx, vy, tc, dx, dy, smax, R, h):
    """min of ``_free`` over the origins p + v tau, tau = 0, tc / 2, tc (the vehicle's
    predicted positions until the closest approach); the stopping element of the smallest."""
    best = np.inf
    be = -1
    for m in range(3):
        tau = tc * (0.5 * m)
        f, e = _free(E, elem, lo, hi, px + vx * tau, py + vy * tau, dx, dy, smax, R, h)
        if f < best:
            best = f
            be = e
    return best, be


@njit(cache=True)
def sidesteps(p: np.ndarray, vm: np.ndarray, ki: np.ndarray, sv: np.ndarray, gap: np.ndarray,
              tc: np.ndarray, R: np.ndarray, s_time: np.ndarray, starts: np.ndarray,
              elem: np.ndarray, E: np.ndarray, h: float, length_cost: float,
              out: np.ndarray, blocked: np.ndarray, label: np.ndarray) -> None:
    """The obstacle-aware side-step of reactions k (``obstacles.limit_sidesteps`` documents
    the rule). Writes out[k] (the step to take),
    blocked[k], label[k] (element that stopped the plain step, or -1).

    Parameters
    ----------
    p : (N, 2) float array [m], vehicle positions.
    vm : (N, 2) float array [m/s], the velocities the prediction assumed.
    ki : (K,) int64 array, the vehicle of each reaction.
    sv : (K, 2) float array [m], the side-steps asked for.
    gap : (K,) float array [m], the distance each reaction wants.
    tc : (K,) float array [s], time to the closest approach.
    R : (N,) float array [m], the distance to keep from every element (danger radius +
        margin).
    s_time : (K,) float array [m], the step the vehicle can make by the closest approach.
    starts : (N + 1,) int64 array, vehicle i's entries are starts[i]:starts[i + 1] of elem.
    elem : (L,) int64 array, element rows of E.
    E : (M, 6) float array, the element table.
    h : float [m], sample step of the free-distance rays.
    length_cost : float [m per m], cost of a step's length against the gap it leaves.
    out : (K, 2) float array [m], output: the step to take.
    blocked : (K,) bool array, output: the step leaves a gap deficit (> 1e-9 m).
    label : (K,) int64 array, output: the element row that stopped the plain step, or -1.
    """
    for k in range(ki.shape[0]):
        i = ki[k]
        out[k, 0] = sv[k, 0]
        out[k, 1] = sv[k, 1]
        blocked[k] = False
        label[k] = -1
        sa = math.sqrt(sv[k, 0] * sv[k, 0] + sv[k, 1] * sv[k, 1])
        lo, hi = starts[i], starts[i + 1]
        if sa <= 0.0 or hi == lo:
            continue
        nx = sv[k, 0] / sa
        ny = sv[k, 1] / sa
        g = gap[k]
        miss = g - sa
        fa, ea = _free_swept(E, elem, lo, hi, p[i, 0], p[i, 1], vm[i, 0], vm[i, 1], tc[k],
                             nx, ny, sa, R[i], h)
        if fa >= sa:
            continue
        label[k] = ea
        best = np.inf
        bx = 0.0
        by = 0.0
        bdef = 0.0
        for c in range(2):
            sgn = 1.0 if c == 0 else -1.0
            if c == 0:
                sd = fa
            else:
                sd, _ = _free_swept(E, elem, lo, hi, p[i, 0], p[i, 1], vm[i, 0], vm[i, 1],
                                    tc[k], -nx, -ny, g + miss, R[i], h)
            se = sd if c == 0 else min(sd, s_time[k])
            y = miss + sgn * se
            dfc = g - abs(y)
            dfc = dfc if dfc > 0.0 else 0.0
            cost = dfc + length_cost * sd
            if cost < best:
                best = cost
                bx = sgn * sd * nx
                by = sgn * sd * ny
                bdef = dfc
        out[k, 0] = bx
        out[k, 1] = by
        blocked[k] = bdef > 1e-9


@njit(cache=True, inline="always")
def _pseg(px: float, py: float, ax: float, ay: float, ex: float, ey: float,
          ee: float) -> float:
    """Distance [m] from (px, py) to the segment a -> a + e (ee = e.e, > 0)."""
    qx = px - ax
    qy = py - ay
    tt = (qx * ex + qy * ey) / ee
    tt = tt if tt > 0.0 else 0.0
    tt = tt if tt < 1.0 else 1.0
    dx = qx - tt * ex
    dy = qy - tt * ey
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def obstacle_threats(p: np.ndarray, v: np.ndarray, starts: np.ndarray, elem: np.ndarray,
                     E: np.ndarray, danger: np.ndarray, evading: np.ndarray, H: float,
                     margin: float, band_held: float):
    """The evasion's obstacle trigger over each vehicle's near elements (CSR ``starts`` /
    ``elem``): dmin[k], the smallest f_e over the vehicle's constant-velocity path p + v t,
    t in [0, H] (exact); threat[i] when an element it closes in on has dmin < danger_i +
    margin (+ the hold band while evading). Unlike an object's, a map threat needs the
    vehicle to close in also while it evades: the map never comes closer by itself.

    Parameters
    ----------
    p, v : (N, 2) float arrays [m], [m/s], vehicle positions and velocities.
    starts : (N + 1,) int64 array, vehicle i's entries are starts[i]:starts[i + 1] of elem.
    elem : (K,) int64 array, element rows of E.
    E : (M, 6) float array, the element table.
    danger : (N,) float array [m], danger radii.
    evading : (N,) bool array, vehicles evading at the previous step.
    H : float [s], the horizon.
    margin : float [m], the trigger band beyond the danger radius.
    band_held : float [m], the band while the vehicle evades.

    Returns
    -------
    dmin : (K,) float array [m], the smallest f_e of each entry over the path.
    threat : (N,) bool array, the threatened vehicles.
    """
    n = p.shape[0]
    K = elem.shape[0]
    dmin = np.empty(K)
    threat = np.zeros(n, np.bool_)
    for i in range(n):
        px, py = p[i, 0], p[i, 1]
        vx, vy = v[i, 0], v[i, 1]
        qx, qy = px + vx * H, py + vy * H
        held = evading[i]
        band = band_held if held else margin
        for k in range(starts[i], starts[i + 1]):
            e = elem[k]
            kind = E[e, 0]
            if kind == 0.0:
                dx, dy = E[e, 1] - px, E[e, 2] - py
                wx, wy = -vx, -vy
                dot = dx * wx + dy * wy
                ts = -dot / max(wx * wx + wy * wy, 1e-12)
                ts = min(max(ts, 0.0), H)
                dm = math.hypot(dx + wx * ts, dy + wy * ts) - E[e, 3]
                closing = dot < 0.0
            elif kind == 1.0:
                ax, ay, ex, ey, ee = E[e, 1], E[e, 2], E[e, 3], E[e, 4], E[e, 5]
                sx, sy = vx * H, vy * H
                ss = max(sx * sx + sy * sy, 1e-300)
                dm = min(min(_pseg(px, py, ax, ay, ex, ey, ee), _pseg(qx, qy, ax, ay, ex, ey, ee)),
                         min(_pseg(ax, ay, px, py, sx, sy, ss),
                             _pseg(ax + ex, ay + ey, px, py, sx, sy, ss)))
                # proper crossing of the path and the edge: distance 0
                c1 = sx * (ay - py) - sy * (ax - px)
                c2 = sx * (ay + ey - py) - sy * (ax + ex - px)
                c3 = ex * (py - ay) - ey * (px - ax)
                c4 = ex * (qy - ay) - ey * (qx - ax)
                if ((c1 > 0.0 and c2 < 0.0) or (c1 < 0.0 and c2 > 0.0)) and (
                        (c3 > 0.0 and c4 < 0.0) or (c3 < 0.0 and c4 > 0.0)):
                    dm = 0.0
                tt = ((px - ax) * ex + (py - ay) * ey) / ee
                tt = tt if tt > 0.0 else 0.0
                tt = tt if tt < 1.0 else 1.0
                closing = (px - (ax + tt * ex)) * vx + (py - (ay + tt * ey)) * vy < 0.0
            else:
                nx, ny, c = E[e, 1], E[e, 2], E[e, 3]
                dm = min(nx * px + ny * py - c, nx * qx + ny * qy - c)
                closing = nx * vx + ny * vy < 0.0
            dmin[k] = dm
            if closing and dm < danger[i] + band:
                threat[i] = True
    return dmin, threat
