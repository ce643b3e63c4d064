"""Compiled (numba) kernels of Level 2's per-step avoidance in the plane, one public kernel
per step of the method; executor/level2/step.py composes them into the one Level 2 step.

* pairs: ``candidate_pairs`` (``find_pairs`` fills in its defaults);
* the paper rule: ``paper_reactions`` (Algorithms 1/2, annotated with their lines);
* the predictive reaction: ``policy_reactions`` (members by the paper rule, the rest
  predicted with hysteresis);
* the squeeze: ``squeeze_points``;
* the evasion's trigger: ``evasion_threats`` (its choice: executor/level2/evasion_kernels.py);
* the filter: ``alpha_beta_update``;
* the control step: ``step.level2_step`` (executor/level2/step.py).

Every other kernel here (a leading underscore) is a helper of these, private to
executor/level2: the prelude of the predictive step, the map's reach and the side-steps kept
off it, the feed-forward, the sensing, the certificate cache's key and factors, the reaction
events' set differences, the comm-range test. The kernels are the implementation (2-D only,
the runtime's case). They are imported lazily, never at ``formca --help`` time.
tests/level2/reference_reactions.py and reference_kernels.py hold plain numpy definitions of
the same quantities, which the tests compare with a stated tolerance on random scenes.
Inputs: float64 / int64 / bool C-contiguous arrays and the named records of step.py; no
fastmath, so the same inputs give the same bytes on every run.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from executor.level2.evasion_kernels import evasion_reach as _evasion_reach
from executor.level2.evasion_kernels import object_reach as _object_reach
from executor.level2.evasion_kernels import threat_flags as _threat_flags
from executor.level2.evasion_kernels import threatened as _threatened
from executor.level2.obstacle_kernels import inside_bounds as _inside_bounds
from executor.level2.obstacle_kernels import map_threatened as _map_threatened
from executor.level2.obstacle_kernels import near_elements as _near_elements
from executor.level2.obstacle_kernels import path_deficits as _path_deficits
from executor.level2.obstacle_kernels import sidesteps as _sidesteps

#: the pair search tests every vehicle x object pair below this many pairs and bins the
#: objects on two uniform grids above; both cost the same near 6000 pairs
#: (bench/avoidance_bench.py, pair-search table)
BRUTE_MAX_PAIRS = 6000
#: Integration step [s] of a vessel's predicted way to a squeeze velocity
#: (tests/level2/test_vessel_predictions.py: within 1 mm of a 1 ms reference).
VESSEL_REACH_STEP_S = 0.05

_F64 = np.dtype(np.float64)


def as_f64(x: object, shape: tuple[int, ...]) -> np.ndarray:
    """x as a C-contiguous float64 array of ``shape``: a scalar repeated, an array of that
    shape as it is (no copy when it already is one), anything else broadcast.

    Parameters
    ----------
    x : a scalar or an array-like broadcastable to ``shape``.
    shape : the shape wanted.

    Returns
    -------
    float64 C-contiguous array of ``shape``.
    """
    if type(x) is np.ndarray and x.dtype is _F64 and x.shape == shape and x.flags.c_contiguous:
        return x                                   # the usual case, checked first
    a = np.asarray(x, dtype=float)
    if a.shape == shape:
        return a if a.flags.c_contiguous else np.ascontiguousarray(a)
    if a.ndim == 0:
        return np.full(shape, float(a))
    return np.ascontiguousarray(np.broadcast_to(a, shape))


def find_pairs(p_vehicles: np.ndarray, p_objects: np.ndarray, reach_a: np.ndarray,
               reach_b: np.ndarray | None = None, *, cap: np.ndarray | None = None,
               active: np.ndarray | None = None, object_vehicle: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (vehicle i, object j) pair within reach: ``candidate_pairs`` with the defaults
    filled in and the inputs made contiguous.

    Parameters
    ----------
    p_vehicles : (N, 2) float [m]; p_objects : (M, 2) float [m].
    reach_a : (N,) float [m]; reach_b : (M,) float [m] or None (0): the pair (i, j) is
        found when |p_j - p_i| <= min(reach_a[i] + reach_b[j], cap[i]).
    cap : (N,) float [m] or None (no cap); active : (N,) bool or None (every vehicle).
    object_vehicle : (M,) int, the vehicle row each object is (-1: none) or None; a
        vehicle is never paired with itself.

    Returns
    -------
    (i, j, dist): (K,) int64, int64, float [m], sorted by (i, j).
    """
    pv = np.ascontiguousarray(p_vehicles, dtype=float)
    po = np.ascontiguousarray(p_objects, dtype=float)
    n, m = pv.shape[0], po.shape[0]
    if n == 0 or m == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    if pv.ndim != 2 or pv.shape[1] != 2 or po.ndim != 2 or po.shape[1] != 2:
        raise ValueError(f"positions must be (N, 2) and (M, 2), got {pv.shape} and {po.shape}")
    a = as_f64(reach_a, (n,))
    b = np.zeros(m) if reach_b is None else as_f64(reach_b, (m,))
    c = np.full(n, np.inf) if cap is None else as_f64(cap, (n,))
    act = np.ones(n, bool) if active is None else np.ascontiguousarray(active, dtype=bool)
    ov = (np.full(m, -1, np.int64) if object_vehicle is None
          else np.ascontiguousarray(object_vehicle, dtype=np.int64))
    return candidate_pairs(pv, po, ov, a, b, c, act, BRUTE_MAX_PAIRS)


# ============================================================ the pair search


@njit(cache=True)
def _sort_segment(jb: np.ndarray, db: np.ndarray, s: int, e: int) -> None:
    """Sort jb[s:e] ascending (unique values), permuting db[s:e] alike."""
    if e - s > 48:
        o = np.argsort(jb[s:e])
        jj = jb[s:e][o].copy()
        dd = db[s:e][o].copy()
        jb[s:e] = jj
        db[s:e] = dd
        return
    for k in range(s + 1, e):
        jk, dk = jb[k], db[k]
        q = k - 1
        while q >= s and jb[q] > jk:
            jb[q + 1] = jb[q]
            db[q + 1] = db[q]
            q -= 1
        jb[q + 1] = jk
        db[q + 1] = dk


@njit(cache=True)
def _grow(ib: np.ndarray, jb: np.ndarray, db: np.ndarray, k: int, need: int):
    """Copies of the pair buffers with capacity >= need (the first k entries kept)."""
    size = max(2 * ib.shape[0], need)
    ib2 = np.empty(size, np.int64)
    jb2 = np.empty(size, np.int64)
    db2 = np.empty(size)
    ib2[:k] = ib[:k]
    jb2[:k] = jb[:k]
    db2[:k] = db[:k]
    return ib2, jb2, db2


@njit(cache=True)
def _query_radii(a: np.ndarray, cap: np.ndarray, act: np.ndarray, bmax: float):
    """Per-vehicle query radius min(a_i + bmax, cap_i) (1 + 1e-9) + 1e-12 (covers every exact
    reach_ij with b_j <= bmax, whatever the rounding) and the largest over active vehicles."""
    n = a.shape[0]
    rq = np.empty(n)
    hmax = 0.0
    for i in range(n):
        r = a[i] + bmax
        if cap[i] < r:
            r = cap[i]
        r = r * (1.0 + 1e-9) + 1e-12
        rq[i] = r
        if act[i] and r > hmax:
            hmax = r
    return rq, hmax


@njit(cache=True, inline="always")
def _dist_within(dx: float, dy: float, R: float) -> float:
    """|(dx, dy)| when it is <= R, else -1.0. A cheap reject on the squared distance first,
    d^2 > R^2 (1 + 1e-9) (certainly farther than R, whatever the rounding), then the exact
    test on sqrt(dx dx + dy dy)."""
    d2 = dx * dx + dy * dy
    if d2 > R * R * (1.0 + 1e-9) + 1e-300:
        return -1.0
    dist = np.sqrt(d2)
    return dist if dist <= R else -1.0


@njit(cache=True)
def _all_finite(pv: np.ndarray, po: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Every position and reach finite (the grids need it)."""
    for i in range(pv.shape[0]):
        if not (np.isfinite(pv[i, 0]) and np.isfinite(pv[i, 1]) and np.isfinite(a[i])):
            return False
    for j in range(po.shape[0]):
        if not (np.isfinite(po[j, 0]) and np.isfinite(po[j, 1]) and np.isfinite(b[j])):
            return False
    return True


@njit(cache=True)
def candidate_pairs(pv: np.ndarray, po: np.ndarray, ov: np.ndarray, a: np.ndarray,
                    b: np.ndarray, cap: np.ndarray, act: np.ndarray, brute_max_pairs: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, dist) with act[i], ov[j] != i and dist = |po[j] - pv[i]| <= min(a_i + b_j,
    cap_i), sorted by (i, j).

    Below ``brute_max_pairs`` vehicle x object pairs every pair is tested
    (``_pairs_every``); above, the objects are binned on two uniform grids
    (``_pairs_grid``). Both test a pair with ``_dist_within``. A non-finite position or
    reach (NaN / inf) leaves that vehicle's or object's pairs out (every pair is then
    tested: the grids need finite inputs).

    Parameters
    ----------
    pv : (N, 2) float [m], vehicle positions. po : (M, 2) float [m], object positions.
    ov : (M,) int64, each object's vehicle row or -1 (never paired with itself).
    a : (N,) float [m], b : (M,) float [m], the reaches. cap : (N,) float [m], each
        vehicle's cap (its sensing range). act : (N,) bool, the vehicles searched.
    brute_max_pairs : int, the brute-force / grid threshold (``BRUTE_MAX_PAIRS``).

    Returns
    -------
    (i, j, dist): (K,) int64, (K,) int64, (K,) float [m], sorted by (i, j).
    """
    n = pv.shape[0]
    m = po.shape[0]
    if n * m < brute_max_pairs or not _all_finite(pv, po, a, b):
        return _pairs_every(pv, po, ov, a, b, cap, act)
    return _pairs_grid(pv, po, ov, a, b, cap, act)


@njit(cache=True)
def _pairs_every(pv: np.ndarray, po: np.ndarray, ov: np.ndarray, a: np.ndarray,
                 b: np.ndarray, cap: np.ndarray, act: np.ndarray):
    """``candidate_pairs`` testing every vehicle x object pair (NaN pairs fail the tests)."""
    n = pv.shape[0]
    m = po.shape[0]
    size = 64 if n < 16 else 4 * n
    ib = np.empty(size, np.int64)
    jb = np.empty(size, np.int64)
    db = np.empty(size)
    k = 0
    for i in range(n):
        if not act[i]:
            continue
        if k + m > ib.shape[0]:
            ib, jb, db = _grow(ib, jb, db, k, k + m)
        xi, yi, ai, ci = pv[i, 0], pv[i, 1], a[i], cap[i]
        for j in range(m):
            R = ai + b[j]
            if not R < ci:                          # min(a_i + b_j, cap_i)
                R = ci
            dist = _dist_within(po[j, 0] - xi, po[j, 1] - yi, R)
            if dist >= 0.0 and ov[j] != i:
                ib[k], jb[k], db[k] = i, j, dist
                k += 1
    return ib[:k].copy(), jb[:k].copy(), db[:k].copy()


@njit(cache=True)
def _grid_dims(po: np.ndarray, idx: np.ndarray, h: float):
    """(x0, y0, cell size, nx, ny) of a uniform grid over the bounding box of the objects
    ``idx``: cell >= h, doubled until there are at most ~4 cells per object."""
    m = idx.shape[0]
    x0 = y0 = x1 = y1 = 0.0
    if m:
        x0 = x1 = po[idx[0], 0]
        y0 = y1 = po[idx[0], 1]
    for q in range(1, m):
        x, y = po[idx[q], 0], po[idx[q], 1]
        if x < x0:
            x0 = x
        if x > x1:
            x1 = x
        if y < y0:
            y0 = y
        if y > y1:
            y1 = y
    h = h if h > 0.0 else 1.0
    while True:
        nx = int((x1 - x0) / h) + 1
        ny = int((y1 - y0) / h) + 1
        if nx * ny <= 4 * m + 64:
            break
        h *= 2.0
    return x0, y0, h, nx, ny


@njit(cache=True)
def _bin_objects(po: np.ndarray, b: np.ndarray, h0: float, h1: float):
    """The objects on two uniform grids: slow ones (b_j <= max b / 2, e.g. the formation,
    cells >= h0) and fast ones (UOs, cells >= h1), so the fast objects' long reach does not
    widen the query over the dense slow ones. Both grids live in one cell array (grid g's
    cells start at goff[g]); the objects of cell c are objs[start[c]:start[c + 1]],
    ascending. Returns (x0, y0, cell size, nx, ny) per grid (arrays of 2), goff, start,
    objs and the number of objects on each grid."""
    m = po.shape[0]
    bmax = 0.0
    for q in range(m):
        if b[q] > bmax:
            bmax = b[q]
    cls = np.empty(m, np.int64)
    cnt = np.zeros(2, np.int64)
    for j in range(m):
        c = 0 if b[j] <= 0.5 * bmax else 1
        cls[j] = c
        cnt[c] += 1
    idx = np.empty(m, np.int64)                 # class 0 first, then class 1 (ascending j)
    pos = np.array([0, cnt[0]])
    for j in range(m):
        idx[pos[cls[j]]] = j
        pos[cls[j]] += 1
    gx0, gy0, gh = np.zeros(2), np.zeros(2), np.ones(2)
    gnx, gny = np.ones(2, np.int64), np.ones(2, np.int64)
    goff = np.zeros(3, np.int64)
    for g in range(2):
        lo = 0 if g == 0 else cnt[0]
        x0, y0, hh, nx, ny = _grid_dims(po, idx[lo:lo + cnt[g]], h0 if g == 0 else h1)
        gx0[g], gy0[g], gh[g], gnx[g], gny[g] = x0, y0, hh, nx, ny
        goff[g + 1] = goff[g] + nx * ny
    start = np.zeros(goff[2] + 1, np.int64)
    cell = np.empty(m, np.int64)
    for q in range(m):
        j = idx[q]
        g = cls[j]
        cx = min(int((po[j, 0] - gx0[g]) / gh[g]), gnx[g] - 1)
        cy = min(int((po[j, 1] - gy0[g]) / gh[g]), gny[g] - 1)
        c = goff[g] + cy * gnx[g] + cx
        cell[q] = c
        start[c + 1] += 1
    for c in range(goff[2]):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    objs = np.empty(m, np.int64)
    for q in range(m):                          # stable: ascending j inside each cell
        c = cell[q]
        objs[fill[c]] = idx[q]
        fill[c] += 1
    return gx0, gy0, gh, gnx, gny, goff, start, objs, cnt


@njit(cache=True)
def _cell_ranges(xi: float, yi: float, r: float, g: int, gx0: np.ndarray, gy0: np.ndarray,
                 gh: np.ndarray, gnx: np.ndarray, gny: np.ndarray, empty: bool,
                 rng: np.ndarray) -> None:
    """rng[g] = (cx0, cx1, cy0, cy1): the cells of grid g the square of half-side r about
    (xi, yi) overlaps (cx0 > cx1: none)."""
    fx0 = np.floor((xi - r - gx0[g]) / gh[g])
    fx1 = np.floor((xi + r - gx0[g]) / gh[g])
    fy0 = np.floor((yi - r - gy0[g]) / gh[g])
    fy1 = np.floor((yi + r - gy0[g]) / gh[g])
    if empty or fx1 < 0 or fy1 < 0 or fx0 > gnx[g] - 1 or fy0 > gny[g] - 1:
        rng[g, 0], rng[g, 1] = 1, 0
        return
    rng[g, 0] = int(max(fx0, 0.0))
    rng[g, 1] = int(min(fx1, gnx[g] - 1.0))
    rng[g, 2] = int(max(fy0, 0.0))
    rng[g, 3] = int(min(fy1, gny[g] - 1.0))


@njit(cache=True)
def _pairs_grid(pv: np.ndarray, po: np.ndarray, ov: np.ndarray, a: np.ndarray,
                b: np.ndarray, cap: np.ndarray, act: np.ndarray):
    """``candidate_pairs`` over the two grids of ``_bin_objects``: each vehicle tests the
    objects of the cells its query square min(a_i + max b of the grid, cap_i) overlaps (a
    superset of its pairs), then sorts its pairs by j."""
    n = pv.shape[0]
    m = po.shape[0]
    bmax = 0.0
    bm0 = 0.0                                   # largest b of the slow objects
    for q in range(m):
        if b[q] > bmax:
            bmax = b[q]
    for q in range(m):
        if b[q] <= 0.5 * bmax and b[q] > bm0:
            bm0 = b[q]
    rq, hmax = _query_radii(a, cap, act, bmax)
    rq0, h0 = _query_radii(a, cap, act, bm0)
    gx0, gy0, gh, gnx, gny, goff, start, objs, cnt = _bin_objects(po, b, h0, hmax)
    size = 64 if n < 16 else 4 * n
    ib = np.empty(size, np.int64)
    jb = np.empty(size, np.int64)
    db = np.empty(size)
    k = 0
    rng = np.empty((2, 4), np.int64)
    for i in range(n):
        if not act[i]:
            continue
        xi, yi, ai, ci = pv[i, 0], pv[i, 1], a[i], cap[i]
        need = 0                                # objects in the cells of both grids
        for g in range(2):
            _cell_ranges(xi, yi, rq0[i] if g == 0 else rq[i], g, gx0, gy0, gh, gnx, gny,
                         cnt[g] == 0, rng)
            if rng[g, 0] > rng[g, 1]:
                continue
            for cy in range(rng[g, 2], rng[g, 3] + 1):
                base = goff[g] + cy * gnx[g]
                need += start[base + rng[g, 1] + 1] - start[base + rng[g, 0]]
        if k + need > ib.shape[0]:
            ib, jb, db = _grow(ib, jb, db, k, k + need)
        seg = k
        for g in range(2):
            if rng[g, 0] > rng[g, 1]:
                continue
            for cy in range(rng[g, 2], rng[g, 3] + 1):
                base = goff[g] + cy * gnx[g]
                for q in range(start[base + rng[g, 0]], start[base + rng[g, 1] + 1]):
                    j = objs[q]
                    R = ai + b[j]
                    if not R < ci:
                        R = ci
                    dist = _dist_within(po[j, 0] - xi, po[j, 1] - yi, R)
                    if dist >= 0.0 and ov[j] != i:
                        ib[k], jb[k], db[k] = i, j, dist
                        k += 1
        _sort_segment(jb, db, seg, k)
    return ib[:k].copy(), jb[:k].copy(), db[:k].copy()


# ============================================================ the paper rule (Alg. 1/2)


@njit(cache=True)
def paper_reactions(pv: np.ndarray, po: np.ndarray, ov: np.ndarray, ra: np.ndarray,
                    cap: np.ndarray, act: np.ndarray, brute_max_pairs: int):
    """Algorithms 1 and 2 (executor/level2/algorithms.py) for every controlled vehicle i and
    every object j it senses, at once (reactions.fleet_reactions, mode="paper").

    The reaction holds j at p_cross: i's desired position is target + disp = p_j + (p_i -
    p_cross). Whether T_{j->i} is new (lines 7-8 / 12-14) is decided by the caller from the
    formation's edges (step.paper_rule).

    Parameters
    ----------
    pv : (N, 2) float [m], vehicle positions. po : (M, 2) float [m], sensed object
        positions. ov : (M,) int64, each object's vehicle row or -1.
    ra : (N,) float [m], the alert radii r_Vi. cap : (N,) float [m], the sensing ranges.
    act : (N,) bool, the controlled vehicles. brute_max_pairs : the pair search's threshold.

    Returns
    -------
    (i, j, target, disp, dist): (K,) int64 rows, (K, 2) target = p_j [m], (K, 2)
    disp = r_Vi unit(p_i - p_j) [m], (K,) distance [m], for every pair with
    |p_i p_j| <= r_Vi, sorted by (i, j).
    """
    zb = np.zeros(po.shape[0])
    # lines 1-5: p_Li, p_Lj and |p_Li p_Lj| <= r_Vi, for the objects within i's sensing range
    i, j, dist = candidate_pairs(pv, po, ov, ra, zb, cap, act, brute_max_pairs)
    k = i.shape[0]
    target = np.empty((k, 2))
    disp = np.empty((k, 2))
    for q in range(k):
        a, o = i[q], j[q]
        px, py = po[o, 0], po[o, 1]
        target[q, 0] = px                       # lines 9-11 / 15-17: p^d_Lj follows j
        target[q, 1] = py
        # line 6: p_cross = p_Li + r_Vi (p_Lj - p_Li) / |p_Lj - p_Li|; disp = p_Li - p_cross
        ux = pv[a, 0] - px                      # from the intruder towards i
        uy = pv[a, 1] - py
        nn = np.sqrt(ux * ux + uy * uy)
        if nn < 1e-12:
            ux, uy = -1.0, -0.0                 # p_i = p_j: hold j ahead (+x) of i
        else:
            ux = ux / nn
            uy = uy / nn
        disp[q, 0] = ra[a] * ux
        disp[q, 1] = ra[a] * uy
    return i, j, target, disp, dist


# ============================================================ the predictive extension


@njit(cache=True)
def _prediction_velocity(v: np.ndarray, vr: np.ndarray, moving_speed: float,
                        stopped_deviation: float) -> np.ndarray:
    """(N, 2) velocities the predictive extension assumes for the vehicles
    (executor/level2/predictive.py, ``_prediction_velocity``): the nominal velocity vr_i plus
    the deviation v_i - vr_i across vr_i's direction while |vr_i| > ``moving_speed``, else
    the deviation capped at ``stopped_deviation`` [m/s]."""
    n = v.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        rx = vr[i, 0]
        ry = vr[i, 1]
        dx = v[i, 0] - rx
        dy = v[i, 1] - ry
        sp = np.hypot(rx, ry)
        if sp > moving_speed:
            s = max(sp, 1e-12)
            hx = rx / s
            hy = ry / s
            along = dx * hx + dy * hy
            out[i, 0] = rx + (dx - along * hx)
            out[i, 1] = ry + (dy - along * hy)
        else:
            f = min(1.0, stopped_deviation / max(np.hypot(dx, dy), 1e-12))
            out[i, 0] = rx + dx * f
            out[i, 1] = ry + dy * f
    return out


@njit(cache=True)
def _map_reach(v: np.ndarray, danger: np.ndarray, gap: np.ndarray, max_accel: np.ndarray,
              sidestep_margin: float, squeeze_speed: float, H: float, evade_h: float,
              evade_margin: float, evade_hold: float) -> np.ndarray:
    """(N,) distance [m] within which a map element can matter to vehicle i's side-step,
    squeeze or evasion (``_policy_prelude``'s near elements): the longest side-step,
    danger_i + margin + 2 gap_i + (2 |v_i| + the fastest squeeze speed) H, or the evasion's
    reach (evasion_kernels.evasion_reach) when larger."""
    e = _evasion_reach(v, danger, max_accel, evade_h, evade_margin, evade_hold)
    out = np.empty(v.shape[0])
    for i in range(v.shape[0]):
        sp = np.hypot(v[i, 0], v[i, 1])
        r = danger[i] + sidestep_margin + 2.0 * gap[i] + (2.0 * sp + squeeze_speed) * H
        out[i] = np.nan if (np.isnan(r) or np.isnan(e[i])) else max(r, e[i])
    return out


@njit(cache=True)
def _members_alone(p: np.ndarray, R: np.ndarray, rows: np.ndarray,
                   reach: np.ndarray) -> np.ndarray:
    """(R,) bool: member rows[a] has no other member within reach[rows[a]] [m] (every
    distance sqrt(dx^2 + dy^2) to the other member b != a above it; a NaN distance counts
    as within). The other member is where rows[a] last heard of it, R[rows[a], rows[b], 0:2]
    (the radio's estimates, executor/level2/channel.py), or at p[rows[b]] when R has no
    rows (a perfect radio). The others are searched outwards in row order from a
    (neighbours in a formation are mostly neighbours in rows), stopping at the first within
    reach."""
    nr = rows.shape[0]
    heard = R.shape[0] > 0
    out = np.ones(nr, np.bool_)
    for a in range(nr):
        ia = rows[a]
        x, y, r = p[ia, 0], p[ia, 1], reach[ia]
        for s in range(1, nr):
            for b in (a + s, a - s):
                if b < 0 or b >= nr:
                    continue
                ib = rows[b]
                if heard:
                    dx, dy = x - R[ia, ib, 0], y - R[ia, ib, 1]
                else:
                    dx, dy = x - p[ib, 0], y - p[ib, 1]
                if not np.sqrt(dx * dx + dy * dy) > r:
                    out[a] = False
                    break
            if not out[a]:
                break
    return out


@njit(cache=True)
def _bbox_diagonal(p: np.ndarray, rows: np.ndarray) -> float:
    """Length [m] of the diagonal of the bounding box of positions p[rows] (at least one)."""
    lo0 = np.inf
    lo1 = np.inf
    hi0 = -np.inf
    hi1 = -np.inf
    for r in rows:
        lo0 = min(lo0, p[r, 0])
        lo1 = min(lo1, p[r, 1])
        hi0 = max(hi0, p[r, 0])
        hi1 = max(hi1, p[r, 1])
    return np.hypot(hi0 - lo0, hi1 - lo1)


@njit(cache=True)
def _cooperative(coupled: np.ndarray, vehicle: np.ndarray, v: np.ndarray, v_ref: np.ndarray,
                paper: bool, dodging_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """(coop (M,) bool, coupled (M,) int64) of the predictive policy's objects
    (executor/level2/predictive.py, ``_cooperative``): an object coupled to a controlled
    member is reacted to by the paper's rule (when ``paper``), unless that member is
    dodging, |v - v_ref| > dodging_mps (> 0; v_ref with one row per vehicle, or no rows to
    skip the test); a dodging member is uncoupled (-1)."""
    m = coupled.shape[0]
    coop = np.zeros(m, np.bool_)
    out = coupled.copy()
    if not paper:
        return coop, out
    test = v_ref.shape[0] > 0 and dodging_mps > 0.0
    for j in range(m):
        if coupled[j] >= 0:
            coop[j] = True
            if test:
                k = max(vehicle[j], 0)
                if np.hypot(v[k, 0] - v_ref[k, 0], v[k, 1] - v_ref[k, 1]) > dodging_mps:
                    coop[j] = False
                    out[j] = -1
    return coop, out


@njit(cache=True)
def _predictive_reach(vv: np.ndarray, vo: np.ndarray, ra: np.ndarray, act: np.ndarray,
                      masked: bool, H: float, gap_factor: float):
    """The pair search's reach: (a, b), a_i = r_Vi gap_factor + H |v_i - vbar|, b_j =
    H |v_j - vbar|, with vbar the mean velocity of the (active, when ``masked``) vehicles.
    Anything that can reach i's gap circle within the horizon is within a_i + b_j, since
    |v_j - v_i| <= |v_i - vbar| + |v_j - vbar|; formation members moving together are
    queried at a small radius and only fast objects (UOs) at a large one."""
    n = vv.shape[0]
    m = vo.shape[0]
    vb0 = 0.0
    vb1 = 0.0
    cnt = 0
    for i in range(n):
        if act[i] or not masked:
            vb0 += vv[i, 0]
            vb1 += vv[i, 1]
            cnt += 1
    if cnt:
        vb0 = vb0 / cnt
        vb1 = vb1 / cnt
    a = np.empty(n)
    for i in range(n):
        dx = vv[i, 0] - vb0
        dy = vv[i, 1] - vb1
        a[i] = ra[i] * gap_factor + H * np.sqrt(dx * dx + dy * dy)
    b = np.empty(m)
    for j in range(m):
        dx = vo[j, 0] - vb0
        dy = vo[j, 1] - vb1
        b[j] = H * np.sqrt(dx * dx + dy * dy)
    return a, b


@njit(cache=True, inline="always")
def _approach(r0x: float, r0y: float, vx: float, vy: float, H: float):
    """Closest approach of the relative motion r0 + vrel t: (tfull, miss_h), tfull =
    max(t*, 0) with t* = -r0.vrel / |vrel|^2 (0 when |vrel|^2 <= 1e-12), miss_h the
    distance at min(tfull, H)."""
    v2 = vx * vx + vy * vy
    tfull = 0.0
    if v2 > 1e-12:
        tstar = -(r0x * vx + r0y * vy) / v2
        tfull = tstar if tstar > 0.0 else 0.0
    th = tfull if tfull < H else H
    hx = vx * th + r0x
    hy = vy * th + r0y
    return tfull, np.sqrt(hx * hx + hy * hy)


@njit(cache=True, inline="always")
def _direction(mvx: float, mvy: float, miss: float, vx: float, vy: float):
    """Unit direction in which i opens the gap: away from the closest-approach point m
    (-m / |m|); an exact head-on approach (|m| < 1e-12) takes the left normal of vrel (i
    passes to starboard of its motion relative to j), (0, 1) when vrel = 0."""
    if miss < 1e-12:
        nx = -vy
        ny = vx
        nn = np.sqrt(nx * nx + ny * ny)
        if nn < 1e-12:
            nx, ny, nn = 0.0, 1.0, 1.0
        return nx / nn, ny / nn
    return -mvx / miss, -mvy / miss


@njit(cache=True, inline="always")
def _weight(tfull: float, miss: float, gap: float, rai: float, H_safe: float,
            full_depth: float, w_min: float, w_span: float) -> float:
    """(w_min + w_span urgency) depth, urgency = clip(1 - tfull / H, 0, 1) (sooner ->
    larger), depth = clip((gap - miss) / max(gap - full_depth r_Vi, 1e-9), 0, 1)."""
    urg = 1.0 - tfull / H_safe
    if not urg > 0.0:
        urg = 0.0
    if not urg < 1.0:
        urg = 1.0
    band = gap - full_depth * rai
    if not band > 1e-9:
        band = 1e-9
    dep = (gap - miss) / band
    if not dep > 0.0:
        dep = 0.0
    if not dep < 1.0:
        dep = 1.0
    return (w_min + w_span * urg) * dep


@njit(cache=True)
def _reaction_buffers(k: int):
    """Uninitialised fields of k reactions: (i, j, target, disp, w, target_v, dist, inside,
    t_ca, miss)."""
    return (np.empty(k, np.int64), np.empty(k, np.int64), np.empty((k, 2)), np.empty((k, 2)),
            np.empty(k), np.empty((k, 2)), np.empty(k), np.empty(k, np.bool_), np.empty(k),
            np.empty(k))


@njit(cache=True)
def _predictive_reactions(pv: np.ndarray, vv: np.ndarray, po: np.ndarray, vo: np.ndarray,
                         ov: np.ndarray, ra: np.ndarray, cap: np.ndarray, act: np.ndarray,
                         masked: bool, brute_max_pairs: int, H: float, H_safe: float,
                         gap_factor: float, full_depth: float, w_min: float, w_span: float,
                         retreat: float):
    """The predictive extension (reactions.fleet_reactions, mode="predictive"; docs/design.md).

    The pairs are ``candidate_pairs`` with the reach of ``_predictive_reach``. Per pair
    (i, j), with r0 = p_j - p_i, vrel = v_j - v_i and gap = r_Vi gap_factor:

    1. the closest approach (``_approach``): tfull, and the miss miss_h within the horizon;
    2. trigger: react when miss_h < gap or j is inside (dist <= r_Vi);
    3. direction n (``_direction``) from the unclipped closest-approach point
       m = r0 + vrel tfull;
    4. desired position of i: p_i + shift n, shift = max(gap - |m|, 0); with retreat > 0
       also + retreat shift unit(p_i - p_j) (n when p_i = p_j);
    5. weight ``_weight``.

    Returns (i, j, target = p_j, disp = desired - p_j, w, target_v = v_i, dist, inside,
    t_ca = tfull, miss = miss_h), K reacting pairs sorted by (i, j).
    """
    a, b = _predictive_reach(vv, vo, ra, act, masked, H, gap_factor)
    ci, cj, cd = candidate_pairs(pv, po, ov, a, b, cap, act, brute_max_pairs)
    kc = ci.shape[0]
    i_out, j_out, target, disp, w, tv, dist, ins, tf, ms = _reaction_buffers(kc)
    k = 0
    for q in range(kc):
        i, j = ci[q], cj[q]
        pjx, pjy = po[j, 0], po[j, 1]
        r0x = pjx - pv[i, 0]
        r0y = pjy - pv[i, 1]
        vx = vo[j, 0] - vv[i, 0]
        vy = vo[j, 1] - vv[i, 1]
        tfull, miss_h = _approach(r0x, r0y, vx, vy, H)                   # 1.
        rai = ra[i]
        gap = rai * gap_factor
        d = cd[q]
        inside = d <= rai
        if not (miss_h < gap or inside):                                 # 2.
            continue
        mvx = r0x + vx * tfull
        mvy = r0y + vy * tfull
        miss = np.sqrt(mvx * mvx + mvy * mvy)
        nx, ny = _direction(mvx, mvy, miss, vx, vy)                      # 3.
        shift = gap - miss                                               # 4.
        if not shift > 0.0:
            shift = 0.0
        dx = shift * nx + pv[i, 0]
        dy = shift * ny + pv[i, 1]
        if retreat > 0:
            ax, ay = nx, ny
            if not d < 1e-12:
                ax = -(pjx - pv[i, 0]) / d
                ay = -(pjy - pv[i, 1]) / d
            dx = dx + (retreat * shift) * ax
            dy = dy + (retreat * shift) * ay
        i_out[k], j_out[k] = i, j
        target[k, 0], target[k, 1] = pjx, pjy
        disp[k, 0], disp[k, 1] = dx - pjx, dy - pjy
        w[k] = _weight(tfull, miss, gap, rai, H_safe, full_depth, w_min, w_span)   # 5.
        tv[k, 0], tv[k, 1] = vv[i, 0], vv[i, 1]
        dist[k], ins[k], tf[k], ms[k] = d, inside, tfull, miss_h
        k += 1
    return (i_out[:k].copy(), j_out[:k].copy(), target[:k].copy(), disp[:k].copy(),
            w[:k].copy(), tv[:k].copy(), dist[:k].copy(), ins[:k].copy(), tf[:k].copy(),
            ms[:k].copy())


# ============================================================ alpha-beta filter


@njit(cache=True)
def alpha_beta_update(x: np.ndarray, v: np.ndarray, tl: np.ndarray, cnt: np.ndarray,
                      rows: np.ndarray, pos: np.ndarray, t: float, alpha: float,
                      beta: float):
    """One step of the alpha-beta filter for M sensed objects (estimation.AlphaBetaEstimator).

    x, v : (M0, D) previous position and velocity estimates; tl : (M0,) time of each one's
    last update [s]; cnt : (M0,) samples seen; rows : (M,) the previous row of each sensed
    object or -1 for a new one; pos : (M, D) sensed positions at time t [s].

    Per object: a new one starts at x = pos, v = 0 (count 1); a known one whose time has
    not advanced (t <= tl) keeps its estimate; the second sample gives the finite
    difference v = (pos - x) / dt, x = pos; later ones the alpha-beta update xp = x + v dt,
    r = pos - xp, v' = v + (beta / dt) r, x' = xp + alpha r.

    Parameters
    ----------
    x, v : (M0, D) float [m], [m/s]. tl : (M0,) float [s]. cnt : (M0,) int64.
    rows : (M,) int64. pos : (M, D) float [m]. t : float [s]. alpha, beta : the gains.

    Returns
    -------
    (x', v', tl', cnt'): the new state of the M objects, in their order.
    """
    m, d = pos.shape
    xn = np.empty((m, d))
    vn = np.empty((m, d))
    tn = np.empty(m)
    nn = np.empty(m, np.int64)
    for k in range(m):
        _alpha_beta_one(x, v, tl, cnt, rows[k], pos, k, xn, vn, tn, nn, k, t, alpha, beta)
    return xn, vn, tn, nn


@njit(cache=True, inline="always")
def _alpha_beta_one(x: np.ndarray, v: np.ndarray, tl: np.ndarray, cnt: np.ndarray, r0: int,
                    pos: np.ndarray, kp: int, xn: np.ndarray, vn: np.ndarray, tn: np.ndarray,
                    nn: np.ndarray, k: int, t: float, alpha: float, beta: float) -> None:
    """``alpha_beta_update`` of one object: previous row r0 (-1: new) of (x, v, tl, cnt),
    sensed position pos[kp], new state into row k of (xn, vn, tn, nn); the new arrays may
    be the old ones when k == r0 (every old value is read before its row is written)."""
    d = pos.shape[1]
    if r0 < 0:
        for c in range(d):
            xn[k, c] = pos[kp, c]
            vn[k, c] = 0.0
        tn[k] = t
        nn[k] = 1
        return
    dt = t - tl[r0]
    tn[k] = tl[r0]
    nn[k] = cnt[r0]
    if not dt > 0:
        for c in range(d):
            xn[k, c] = x[r0, c]
            vn[k, c] = v[r0, c]
        return
    g = beta / dt
    for c in range(d):
        if cnt[r0] == 1:
            vn[k, c] = (pos[kp, c] - x[r0, c]) / dt
            xn[k, c] = pos[kp, c]
        else:
            xp = v[r0, c] * dt + x[r0, c]
            r = pos[kp, c] - xp
            vn[k, c] = v[r0, c] + g * r
            xn[k, c] = xp + alpha * r
    tn[k] = t
    nn[k] = cnt[r0] + 1


@njit(cache=True)
def _sense_step(p: np.ndarray, uo_p: np.ndarray, vrow: np.ndarray, urow: np.ndarray,
               draws: np.ndarray, v: np.ndarray, ov: np.ndarray, comms: np.ndarray,
               sensed: np.ndarray, x: np.ndarray, ve: np.ndarray, tl: np.ndarray,
               cnt: np.ndarray, t: float, alpha: float, beta: float, uses_v: bool):
    """The Level 2 stage's sensing of one step in one call (executor/level2/stage.py,
    ``_sense``) for an unchanged set of sensed objects: the sensed positions (vehicles
    ``vrow`` then UOs ``urow``, plus the noise ``draws`` (M, 2), or none when it has no
    rows) and, with ``uses_v``, the velocities: broadcast by the members (``comms``: v of
    vehicle ov), estimated for the objects ``sensed`` by the alpha-beta filter whose state
    (x, ve, tl, cnt), one row per sensed object in order, is updated in place
    (``alpha_beta_update`` with rows 0..S-1). Returns (p_obj (M, 2), v_est (M, 2) or (0, 2))."""
    nv, nu = vrow.shape[0], urow.shape[0]
    m = nv + nu
    po = np.empty((m, 2))
    for k in range(nv):
        po[k, 0], po[k, 1] = p[vrow[k], 0], p[vrow[k], 1]
    for k in range(nu):
        po[nv + k, 0], po[nv + k, 1] = uo_p[urow[k], 0], uo_p[urow[k], 1]
    if draws.shape[0]:
        for k in range(m):
            po[k, 0] = po[k, 0] + draws[k, 0]
            po[k, 1] = po[k, 1] + draws[k, 1]
    if not uses_v or m == 0:
        return po, np.zeros((0, 2))
    vest = np.zeros((m, 2))
    for k in range(m):
        if comms[k]:
            vest[k, 0], vest[k, 1] = v[ov[k], 0], v[ov[k], 1]
    for s in range(sensed.shape[0]):
        kp = sensed[s]
        _alpha_beta_one(x, ve, tl, cnt, s, po, kp, x, ve, tl, cnt, s, t, alpha, beta)
        vest[kp, 0], vest[kp, 1] = ve[s, 0], ve[s, 1]
    return po, vest


# ============================================================ reaction events


@njit(cache=True)
def _minus(a: np.ndarray, b: np.ndarray, out: np.ndarray, k: int) -> int:
    """Append to out[k:] the elements of sorted unique a not in sorted unique b (a merge);
    returns the new k."""
    q = 0
    for x in a:
        while q < b.shape[0] and b[q] < x:
            q += 1
        if q < b.shape[0] and b[q] == x:
            continue
        out[k] = x
        k += 1
    return k


@njit(cache=True)
def _sorted_unique(key: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Sorted unique key[mask] (one pass when key is already strictly increasing)."""
    sel = key[mask]
    for q in range(1, sel.shape[0]):
        if not sel[q] > sel[q - 1]:
            return np.unique(sel)
    return sel


@njit(cache=True)
def _reaction_key_changes(key: np.ndarray, inside: np.ndarray, added: np.ndarray,
                         prev_in: np.ndarray, prev_ed: np.ndarray):
    """ReactionTracker's set arithmetic on int64 pair keys (prev_* sorted unique).

    Returns (packed, counts): packed holds, one after the other, the sorted key arrays
    in = unique key[inside], ed = unique key[added], enter = in - prev_in,
    leave = prev_in - in, add = ed - prev_ed, remove = prev_ed - ed, predicted = add - in;
    counts (7,) their lengths.
    """
    in_keys = _sorted_unique(key, inside)
    ed_keys = _sorted_unique(key, added)
    ni, ne = in_keys.shape[0], ed_keys.shape[0]
    out = np.empty(3 * (ni + ne) + prev_in.shape[0] + prev_ed.shape[0], np.int64)
    counts = np.zeros(7, np.int64)
    out[:ni] = in_keys
    out[ni:ni + ne] = ed_keys
    k = ni + ne
    counts[0], counts[1] = ni, ne
    k1 = _minus(in_keys, prev_in, out, k)
    counts[2] = k1 - k
    k2 = _minus(prev_in, in_keys, out, k1)
    counts[3] = k2 - k1
    k3 = _minus(ed_keys, prev_ed, out, k2)
    counts[4] = k3 - k2
    k4 = _minus(prev_ed, ed_keys, out, k3)
    counts[5] = k4 - k3
    k5 = _minus(out[k2:k3], in_keys, out, k4)
    counts[6] = k5 - k4
    return out[:k5], counts


@njit(cache=True)
def _any_pair(pv: np.ndarray, po: np.ndarray, ov: np.ndarray, a: np.ndarray, b: np.ndarray,
             cap: np.ndarray, act: np.ndarray) -> bool:
    """Whether ``candidate_pairs`` would find any pair (the same test, every pair, stopping
    at the first): a vehicle's quiet step is decided without building the pair lists."""
    n = pv.shape[0]
    m = po.shape[0]
    for i in range(n):
        if not act[i]:
            continue
        xi, yi, ai, ci = pv[i, 0], pv[i, 1], a[i], cap[i]
        for j in range(m):
            R = ai + b[j]
            if not R < ci:
                R = ci
            if ov[j] != i and _dist_within(po[j, 0] - xi, po[j, 1] - yi, R) >= 0.0:
                return True
    return False


@njit(cache=True)
def _rows(x: np.ndarray, sel: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` rows of x (M, 2) where sel."""
    out = np.empty((k, 2))
    q = 0
    for j in range(x.shape[0]):
        if sel[j]:
            out[q, 0] = x[j, 0]
            out[q, 1] = x[j, 1]
            q += 1
    return out


@njit(cache=True)
def _ints(x: np.ndarray, sel: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` entries of x (M,) where sel."""
    out = np.empty(k, np.int64)
    q = 0
    for j in range(x.shape[0]):
        if sel[j]:
            out[q] = x[j]
            q += 1
    return out


@njit(cache=True)
def _quiet_step(p: np.ndarray, v: np.ndarray, vv: np.ndarray, po: np.ndarray, ov: np.ndarray,
               vo: np.ndarray, orad: np.ndarray, coop: np.ndarray, ctrl: np.ndarray,
               alert: np.ndarray, coop_radius: float, cap: np.ndarray, danger: np.ndarray,
               max_accel: np.ndarray, H: float, gap_factor: float, eps: float, evasion: bool,
               evade_h: float, evade_margin: float, evade_hold: float) -> bool:
    """No pair is within reach of the paper rule's search (cooperative objects, reach
    alert_i coop_radius), the predictive extension's (the others, ``_predictive_reach`` over
    the prediction velocities vv) or the evasion's (every object, ``object_reach``), each
    reach ``eps`` wider (executor/level2/predictive.py, ``_prelude``)."""
    n = p.shape[0]
    m = po.shape[0]
    nc = 0
    for j in range(m):
        if coop[j]:
            nc += 1
    if nc:
        a = np.empty(n)
        for i in range(n):
            a[i] = alert[i] * coop_radius + eps
        if _any_pair(p, _rows(po, coop, nc), _ints(ov, coop, nc), a, np.zeros(nc), cap, ctrl):
            return False
    if nc < m:
        sel = ~coop
        masked = False
        for i in range(n):
            if not ctrl[i]:
                masked = True
        a, b = _predictive_reach(vv, _rows(vo, sel, m - nc), alert, ctrl, masked, H,
                                 gap_factor)
        for i in range(n):
            a[i] = a[i] + eps
        if _any_pair(p, _rows(po, sel, m - nc), _ints(ov, sel, m - nc), a, b, cap, ctrl):
            return False
    if evasion:
        ra, rb = _object_reach(v, ctrl, danger, max_accel, vo, orad, evade_h, evade_margin,
                               evade_hold)
        for i in range(n):
            ra[i] = ra[i] + eps
        if _any_pair(p, po, ov, ra, rb, cap, ctrl):
            return False
    return True


# ============================================================ the predictive policy's step


@njit(cache=True)
def _idx(sel: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` indices where sel."""
    out = np.empty(k, np.int64)
    q = 0
    for j in range(sel.shape[0]):
        if sel[j]:
            out[q] = j
            q += 1
    return out


@njit(cache=True)
def _held(keys: np.ndarray, key: int) -> bool:
    """``key`` is in the sorted int64 array ``keys``."""
    if keys.shape[0] == 0:
        return False
    q = np.searchsorted(keys, key)
    return q < keys.shape[0] and keys[q] == key


@njit(cache=True)
def _merged(coop: tuple, sc: np.ndarray, coop_weight: float, pred: tuple, sp: np.ndarray,
            keep: np.ndarray, kp: int, m: int):
    """The paper rule's reactions (columns ``coop``, object rows through ``sc``, weight
    ``coop_weight``) and the kept predicted ones (columns ``pred`` where ``keep``, rows
    through ``sp``) as one set of columns sorted by (i, j)."""
    ci, cjl, ctg, cdp, cdist = coop
    pi, pjl, ptg, pdp, pw, ptv, pdist, pins, ptf, pms = pred
    kc = ci.shape[0]
    k = kc + kp
    i, j, target, disp, w, tv, dist, ins, tf, ms = _reaction_buffers(k)
    for q in range(kc):
        i[q] = ci[q]
        j[q] = sc[cjl[q]]
        target[q, 0], target[q, 1] = ctg[q, 0], ctg[q, 1]
        disp[q, 0], disp[q, 1] = cdp[q, 0], cdp[q, 1]
        w[q] = coop_weight
        tv[q, 0] = 0.0
        tv[q, 1] = 0.0
        dist[q] = cdist[q]
        ins[q] = True
        tf[q] = 0.0
        ms[q] = cdist[q]
    q = kc
    for s in range(pi.shape[0]):
        if not keep[s]:
            continue
        i[q] = pi[s]
        j[q] = sp[pjl[s]]
        target[q, 0], target[q, 1] = ptg[s, 0], ptg[s, 1]
        disp[q, 0], disp[q, 1] = pdp[s, 0], pdp[s, 1]
        w[q] = pw[s]
        tv[q, 0], tv[q, 1] = ptv[s, 0], ptv[s, 1]
        dist[q] = pdist[s]
        ins[q] = pins[s]
        tf[q] = ptf[s]
        ms[q] = pms[s]
        q += 1
    if kc and kp:
        key = np.empty(k, np.int64)
        for q in range(k):
            key[q] = i[q] * (m + 1) + j[q]
        o = np.argsort(key)
        i, j, target, disp, w = i[o], j[o], target[o], disp[o], w[o]
        tv, dist, ins, tf, ms = tv[o], dist[o], ins[o], tf[o], ms[o]
    return i, j, target, disp, w, tv, dist, ins, tf, ms


@njit(cache=True)
def _damped_gap_velocity(v: np.ndarray, v_ref: np.ndarray, i: np.ndarray, j: np.ndarray,
                         coupled: np.ndarray, tv: np.ndarray, dodge_mps: float) -> None:
    """The target velocity of every reaction to an uncoupled object: v_ref_i plus i's
    velocity relative to it, damped to at most ``dodge_mps`` (in place)."""
    for q in range(i.shape[0]):
        if coupled[j[q]] < 0:
            a = i[q]
            rx = v[a, 0] - v_ref[a, 0]
            ry = v[a, 1] - v_ref[a, 1]
            f = min(1.0, dodge_mps / max(np.sqrt(rx * rx + ry * ry), 1e-12))
            tv[q, 0] = v_ref[a, 0] + rx * f
            tv[q, 1] = v_ref[a, 1] + ry * f


@njit(cache=True)
def _squeeze_possible(W: np.ndarray, i: np.ndarray, j: np.ndarray,
                      coupled: np.ndarray) -> bool:
    """Some vehicle no member reacts to (no W[:, i] > 0) has two or more reactions to
    uncoupled objects."""
    n = W.shape[0]
    followed = np.zeros(n, np.bool_)
    for a in range(n):
        for b in range(n):
            if W[a, b] > 0:
                followed[b] = True
    cnt = np.zeros(n, np.int64)
    for q in range(i.shape[0]):
        if coupled[j[q]] < 0 and not followed[i[q]]:
            cnt[i[q]] += 1
            if cnt[i[q]] >= 2:
                return True
    return False


@njit(cache=True)
def policy_reactions(pv: np.ndarray, v: np.ndarray, v_ref: np.ndarray, po: np.ndarray,
                     vo: np.ndarray, ov: np.ndarray, oid: np.ndarray, coop: np.ndarray,
                     coupled: np.ndarray, act: np.ndarray, W: np.ndarray,
                     held_keys: np.ndarray, veh: Any, c):
    """The predictive policy's reactions before the map and the squeezes
    (executor/level2/predictive.py, ``_reactions``), in one call (the step's arrays first,
    then the run's constants from ``ra`` on).

    1. Cooperative objects (``coop``) by the paper rule (``paper_reactions``) within
       r_Vi ``coop_radius``, weight ``coop_weight``;
    2. the others by the predictive extension (``_predictive_reactions`` over the prediction
       velocities vv: ``_prediction_velocity`` about the v_ref rows, or v itself without
       them; gap factor ``hold_factor``), kept where the pair was reacting at the
       last step (key row ``id_span`` + object id in the sorted ``held_keys``) or where the
       normal trigger holds: miss < r_Vi ``trig_factor`` or inside;
    3. both sorted by (i, j) when both exist; ``added``: no formation edge W[i, j] > 0;
    4. with ``v_ref`` rows: the target velocity of every reaction to an uncoupled object
       (coupled[j] < 0) is v_ref_i plus i's velocity relative to it, damped to at most
       ``dodge_mps``.

    Parameters
    ----------
    pv, v : (N, 2) float [m], [m/s], vehicle positions and velocities. v_ref : (N, 2) the
        formation velocity of each vehicle [m/s], or (0, 2). po, vo : (M, 2) float [m],
        [m/s], sensed object positions and velocities. ov : (M,) int64 vehicle row or -1.
        oid : (M,) int64 object ids. coop : (M,) bool, the objects the paper rule covers.
        coupled : (M,) int64, the controlled member each object couples to, or -1.
        act : (N,) bool, the controlled vehicles. W : (N, N) the topology's weights.
        held_keys : (H,) int64, sorted, the last step's reacting pairs.
    veh : (N,) step.VEHICLE (alert, sensing). c : a step.CONFIG record (the tuning above).

    Returns
    -------
    The Reactions fields (i, j, target, disp, w, added, target_v, dist, inside, t_ca, miss),
    their sorted keys (the next step's ``held_keys``) and whether some vehicle that no
    member reacts to (no W[:, i] > 0) has two or more reactions to uncoupled objects (a
    squeeze is possible).
    """
    ra, cap = veh.alert.copy(), veh.sensing.copy()
    id_span, brute_max_pairs = c.id_span, c.brute_max_pairs
    coop_radius, coop_weight, H = c.coop_radius, c.coop_weight, c.horizon_s
    hold_factor, trig_factor, full_depth = c.hold_factor, c.trigger_factor, c.full_depth
    w_min, w_span, retreat, dodge_mps = c.w_min, c.w_span, c.retreat, c.dodge_mps
    moving_speed, stopped_deviation = c.moving_speed, c.stopped_deviation
    n = pv.shape[0]
    m = po.shape[0]
    vv = (_prediction_velocity(v, v_ref, moving_speed, stopped_deviation)
          if v_ref.shape[0] > 0 else v)
    nc = 0
    for q in range(m):
        if coop[q]:
            nc += 1
    sc = _idx(coop, nc)
    sp = _idx(~coop, m - nc)
    # 1. the paper rule
    if nc:
        rc = np.empty(n)
        for a in range(n):
            rc[a] = ra[a] * coop_radius
        ci, cjl, ctg, cdp, cdist = paper_reactions(pv, _rows(po, coop, nc), _ints(ov, coop, nc),
                                                   rc, cap, act, brute_max_pairs)
    else:
        ci, cjl, ctg, cdp, _, _, cdist, _, _, _ = _reaction_buffers(0)
    # 2. the predictive extension, with hysteresis
    masked = False
    for a in range(n):
        if not act[a]:
            masked = True
    if m - nc:
        sel = ~coop
        (pi, pjl, ptg, pdp, pw, ptv, pdist, pins, ptf, pms) = _predictive_reactions(
            pv, vv, _rows(po, sel, m - nc), _rows(vo, sel, m - nc), _ints(ov, sel, m - nc),
            ra, cap, act, masked, brute_max_pairs, H, max(H, 1e-9), hold_factor, full_depth,
            w_min, w_span, retreat)
    else:
        pi, pjl, ptg, pdp, pw, ptv, pdist, pins, ptf, pms = _reaction_buffers(0)
    keep = np.empty(pi.shape[0], np.bool_)
    kp = 0
    for q in range(pi.shape[0]):
        a = pi[q]
        keep[q] = (_held(held_keys, a * id_span + oid[sp[pjl[q]]])
                   or pms[q] < ra[a] * trig_factor or pins[q])
        if keep[q]:
            kp += 1
    # 3. one order, the formation edges
    i, j, target, disp, w, tv, dist, ins, tf, ms = _merged(
        (ci, cjl, ctg, cdp, cdist), sc, coop_weight,
        (pi, pjl, ptg, pdp, pw, ptv, pdist, pins, ptf, pms), sp, keep, kp, m)
    k = i.shape[0]
    added = np.empty(k, np.bool_)
    for q in range(k):
        jv = ov[j[q]]
        added[q] = not (jv >= 0 and W[i[q], jv] > 0)
    # 4. the gap point's velocity
    if v_ref.shape[0] > 0:
        _damped_gap_velocity(v, v_ref, i, j, coupled, tv, dodge_mps)
    keys = np.empty(k, np.int64)
    for q in range(k):
        keys[q] = i[q] * id_span + oid[j[q]]
    keys = np.sort(keys)
    squeeze = _squeeze_possible(W, i, j, coupled)
    return i, j, target, disp, w, added, tv, dist, ins, tf, ms, keys, squeeze


@njit(cache=True)
def _feed_forward(pv: np.ndarray, i: np.ndarray, j: np.ndarray, target: np.ndarray,
                 disp: np.ndarray, t_ca: np.ndarray, coupled: np.ndarray,
                 max_accel: np.ndarray, accel_frac: float, t_frac: float,
                 t_min: float) -> np.ndarray:
    """(K, 2) the feed-forward of each reaction to an uncoupled object (coupled[j] < 0) with
    side-step s = target + disp - p_i: min(accel_frac max_accel_i, 2 |s| / T^2) along s,
    T = max(t_frac t_ca, t_min); zero rows for the others (executor/level2/predictive.py,
    ``_feed_forward``)."""
    k = i.shape[0]
    out = np.zeros((k, 2))
    for q in range(k):
        if coupled[j[q]] >= 0:
            continue
        a = i[q]
        sx = (target[q, 0] + disp[q, 0]) - pv[a, 0]
        sy = (target[q, 1] + disp[q, 1]) - pv[a, 1]
        sn = np.hypot(sx, sy)
        T = max(t_ca[q] * t_frac, t_min)
        mag = min(accel_frac * max_accel[a], 2.0 * sn / (T * T))
        f = mag / max(sn, 1e-12)
        out[q, 0] = sx * f
        out[q, 1] = sy * f
    return out


@njit(cache=True)
def _evasion_pairs(p: np.ndarray, v: np.ndarray, ctrl: np.ndarray, danger: np.ndarray,
                   max_accel: np.ndarray, po: np.ndarray, vo: np.ndarray, orad: np.ndarray,
                   ov: np.ndarray, cap: np.ndarray, H: float, margin: float, hold: float,
                   brute_max_pairs: int):
    """The pairs within the evasion's reach (``object_reach``, ``candidate_pairs`` over the
    controlled vehicles)."""
    if po.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ra, rb = _object_reach(v, ctrl, danger, max_accel, vo, orad, H, margin, hold)
    a, j, _ = candidate_pairs(p, po, ov, ra, rb, cap, ctrl, brute_max_pairs)
    return a, j


@njit(cache=True)
def _evasion_any_threat(p: np.ndarray, v: np.ndarray, ctrl: np.ndarray, danger: np.ndarray,
                       max_accel: np.ndarray, po: np.ndarray, vo: np.ndarray,
                       orad: np.ndarray, ov: np.ndarray, cap: np.ndarray, was: np.ndarray,
                       H: float, margin: float, hold: float, brute_max_pairs: int) -> bool:
    """Some pair of ``evasion_threats`` threatens (``threat_flags``): the question of most
    steps, answered without building the threatened vehicles' arrays."""
    a, j = _evasion_pairs(p, v, ctrl, danger, max_accel, po, vo, orad, ov, cap, H, margin,
                          hold, brute_max_pairs)
    thr = _threat_flags(a, j, p, v, po, vo, danger, orad, was, H, margin, margin + hold)[4]
    for q in range(thr.shape[0]):
        if thr[q]:
            return True
    return False


@njit(cache=True)
def evasion_threats(p: np.ndarray, v: np.ndarray, ctrl: np.ndarray, danger: np.ndarray,
                    max_accel: np.ndarray, po: np.ndarray, vo: np.ndarray, orad: np.ndarray,
                    ov: np.ndarray, cap: np.ndarray, was: np.ndarray, extra: np.ndarray,
                    H: float, margin: float, hold: float, brute_max_pairs: int):
    """The last-resort evasion's trigger in one call (executor/level2/evasion.py,
    ``evasion_accel``): the pairs within the evasion's reach (``_evasion_pairs``) and
    ``threatened`` over them (hold band ``margin + hold`` while evading).

    Parameters
    ----------
    p, v : (N, 2) float [m], [m/s], vehicles. ctrl : (N,) bool, controlled. danger,
        max_accel : (N,) float [m], [m/s^2]. po, vo : (M, 2) float [m], [m/s], objects.
        orad : (M,) float [m]. ov : (M,) int64 vehicle row or -1. cap : (N,) float [m],
        sensing ranges. was : (N,) bool, evading at the last step. extra : (N,) bool,
        vehicles threatened by the map.
    H, margin, hold : float [s], [m], [m], the evasion's horizon, margin and hold band.
    brute_max_pairs : the pair search's threshold.

    Returns
    -------
    (a, j, vehicles, starts, d, w, bound, dmin, idx): the pairs, then the arrays of
    evasion_kernels.threatened.
    """
    a, j = _evasion_pairs(p, v, ctrl, danger, max_accel, po, vo, orad, ov, cap, H, margin,
                          hold, brute_max_pairs)
    vehicles, starts, d, w, bound, dmin, idx = _threatened(a, j, p, v, po, vo, danger, orad,
                                                           was, H, margin, margin + hold,
                                                           extra)
    return a, j, vehicles, starts, d, w, bound, dmin, idx


@njit(cache=True)
def _map_near(p: np.ndarray, v: np.ndarray, ctrl: np.ndarray, veh: Any, c,
             E: np.ndarray):
    """The map's elements near each controlled vehicle, within its ``_map_reach``, in
    ``ObstacleField.near``'s CSR form (starts (N + 1,), elements, f_e(p_i)): none without a
    map (``c.map_kind`` 0) or, with bounds only (1), while every controlled vehicle's reach
    stays inside ``c.bounds``. ``veh``, ``c``: step.VEHICLE rows and a step.CONFIG record."""
    n = p.shape[0]
    any_ctrl = False
    for i in range(n):
        any_ctrl = any_ctrl or ctrl[i]
    if c.map_kind == 0 or not any_ctrl:
        return np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros(0)
    reach = _map_reach(v, veh.danger.copy(), veh.hold_gap.copy(), veh.max_accel.copy(),
                      c.sidestep_margin, c.squeeze_speed, c.horizon_s, c.evade_horizon,
                      c.evade_margin, c.evade_hold)
    b = c.bounds
    if c.map_kind == 1 and _inside_bounds(p, ctrl, reach, b[0], b[1], b[2], b[3]):
        return np.zeros(n + 1, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return _near_elements(p, ctrl, reach, E)


@njit(cache=True)
def _policy_prelude(p: np.ndarray, v: np.ndarray, v_ref: np.ndarray, po: np.ndarray,
                   vo: np.ndarray, ov: np.ndarray, orad: np.ndarray, coupled: np.ndarray,
                   ctrl: np.ndarray, check_quiet: bool, evading: np.ndarray, veh: Any,
                   c, E: np.ndarray):
    """The predictive policy's first questions of a step (executor/level2/step.py): the
    cooperative objects and their coupling (``_cooperative``); the map's elements near each
    controlled vehicle, within its ``_map_reach`` (``near_elements``; ``c.map_kind`` 0: no
    map; 1: bounds only, none unless some controlled vehicle's reach crosses ``c.bounds``
    (x0, y0, x1, y1), as ``ObstacleField.near`` decides; 2: map obstacles; ``E`` the map's
    element table, executor/level2/obstacles.py), and whether there are any (search); with
    ``check_quiet``, whether no object is within reach (no controlled vehicle or no object,
    or ``_quiet_step`` over the prediction velocities, v itself without ``v_ref`` rows); and,
    with ``c.evasion``, whether something threatens a controlled vehicle: on a step that is
    not quiet an object (``_evasion_any_threat``; ``evading``: the vehicles evading at the
    last step), with a map element near the map (``map_threatened``, trigger
    ``c.evade_map_trigger`` [m], the hold band added while evading). A quiet step with no
    threat has no reaction and no evasion. ``veh`` and ``c`` are step.VEHICLE rows and a
    step.CONFIG record.

    Returns (coop, coupled, search the map, quiet, threat, near (starts (N + 1,), elem,
    f_e(p_i)): empty without search)."""
    alert, danger, max_accel = veh.alert.copy(), veh.danger.copy(), veh.max_accel.copy()
    cap = veh.sensing.copy()
    coop, cpl = _cooperative(coupled, ov, v, v_ref, c.paper_rule, c.dodging_mps)
    n = p.shape[0]
    any_ctrl = False
    for i in range(n):
        if ctrl[i]:
            any_ctrl = True
    H, eh, em, ehold = c.horizon_s, c.evade_horizon, c.evade_margin, c.evade_hold
    ost, oel, odist = _map_near(p, v, ctrl, veh, c, E)
    search = oel.shape[0] > 0
    quiet = False
    if check_quiet:
        if not any_ctrl or po.shape[0] == 0:
            quiet = True
        else:
            vv = (_prediction_velocity(v, v_ref, c.moving_speed, c.stopped_deviation)
                  if v_ref.shape[0] > 0 else v)
            quiet = _quiet_step(p, v, vv, po, ov, vo, orad, coop, ctrl, alert, c.coop_radius,
                               cap, danger, max_accel, H, c.hold_factor, c.quiet_eps,
                               c.evasion, eh, em, ehold)
    threat = False
    if c.evasion and not quiet and any_ctrl:
        threat = _evasion_any_threat(p, v, ctrl, danger, max_accel, po, vo, orad, ov, cap,
                                    evading, eh, em, ehold, c.brute_max_pairs)
    if c.evasion and search and not threat:
        threat = _map_threatened(p, v, ctrl, ost, oel, E, danger, evading, eh,
                                 c.evade_map_trigger, c.evade_map_trigger + ehold)
    return coop, cpl, search, quiet, threat, (ost, oel, odist)


# ============================================================ the certificate cache


@njit(cache=True)
def _cert_key(i: np.ndarray, j: np.ndarray, oids: np.ndarray, added: np.ndarray,
             w: np.ndarray, bins: int, id_span: int, prev: np.ndarray, has_prev: bool):
    """The certificate cache's key of K reactions (executor/level2/stage.py, ``_stabilise``):
    their pair keys i id_span + oids[j] (sorted, as the reactions are), then ``added`` and
    the weight bins floor(log2(max(w, 1e-12)) ``bins``) (``bins`` per octave), as one (3K,)
    int64 array; and whether it equals ``prev`` (when ``has_prev``)."""
    k = i.shape[0]
    key = np.empty(3 * k, np.int64)
    for q in range(k):
        key[q] = i[q] * id_span + oids[j[q]]
        key[k + q] = 1 if added[q] else 0
        key[2 * k + q] = np.int64(np.floor(np.log2(max(w[q], 1e-12)) * bins))
    same = has_prev and prev.shape[0] == 3 * k
    if same:
        for q in range(3 * k):
            if key[q] != prev[q]:
                same = False
                break
    return key, same


@njit(cache=True)
def _cert_factors(pair: np.ndarray, known: np.ndarray, fac_known: np.ndarray, unseen: float):
    """The weight factor of each pair key in ``pair``: the decided one where the pair is
    among the sorted ``known`` keys, ``unseen`` elsewhere; and whether every factor is 1."""
    k = pair.shape[0]
    fac = np.empty(k)
    one = True
    for q in range(k):
        f = unseen
        if known.shape[0]:
            r = np.searchsorted(known, pair[q])
            if r < known.shape[0] and known[r] == pair[q]:
                f = fac_known[r]
        fac[q] = f
        if f != 1.0:
            one = False
    return fac, one


# ============================================================ the map


@njit(cache=True)
def _sidesteps_clear(p: np.ndarray, v: np.ndarray, v_ref: np.ndarray, i: np.ndarray,
                    j: np.ndarray, target: np.ndarray, disp: np.ndarray, tf: np.ndarray,
                    cpl: np.ndarray, ost: np.ndarray, oel: np.ndarray, E: np.ndarray,
                    veh: Any, c):
    """The predictive side-steps kept clear of the map (executor/level2/step.py): the
    reactions (i, j, target, disp, t_ca ``tf``) to objects coupled to no controlled vehicle
    (``cpl`` -1) whose vehicle has map elements near (``ost``, ``oel`` of
    ``near_elements``; ``E`` the map's element table) and asks for a side-step
    s = target + disp - p_i get the step of ``obstacle_kernels.sidesteps``
    (``obstacles.limit_sidesteps`` documents the rule): gap ``veh.hold_gap``, radius
    ``veh.danger`` + ``c.sidestep_margin``, the closest approach min(t_ca, H), the step the
    feed-forward (``c.accel_frac``, ``c.t_frac``, ``c.t_min``) delivers by then, the
    prediction velocities (v itself without ``v_ref`` rows). ``veh``, ``c``: step.VEHICLE
    rows and a step.CONFIG record.

    Returns (disp (K, 2), a new array with the changed steps' desired points, whether any
    changed, blocked (B, 3) int64 rows (vehicle, reaction, element that stopped the plain
    step or -1) of the steps the map blocks)."""
    danger, gap_all, max_accel = veh.danger.copy(), veh.hold_gap.copy(), veh.max_accel.copy()
    sidestep_margin, H = c.sidestep_margin, c.horizon_s
    moving, stopped = c.moving_speed, c.stopped_deviation
    accel_frac, t_frac, t_min = c.accel_frac, c.t_frac, c.t_min
    ray_step, length_cost = c.ray_step, c.length_cost
    K = i.shape[0]
    out_disp = disp.copy()
    ks = np.empty(K, np.int64)
    nk = 0
    sv = np.empty((K, 2))
    for q in range(K):
        a = i[q]
        sv[q, 0] = target[q, 0] + disp[q, 0] - p[a, 0]
        sv[q, 1] = target[q, 1] + disp[q, 1] - p[a, 1]
        if cpl[j[q]] < 0 and ost[a + 1] > ost[a] and (sv[q, 0] != 0.0 or sv[q, 1] != 0.0):
            ks[nk] = q
            nk += 1
    if nk == 0:
        return out_disp, False, np.zeros((0, 3), np.int64)
    ii = np.empty(nk, np.int64)
    svk = np.empty((nk, 2))
    gap = np.empty(nk)
    tc = np.empty(nk)
    s_time = np.empty(nk)
    for r in range(nk):
        q = ks[r]
        a = i[q]
        ii[r] = a
        svk[r, 0], svk[r, 1] = sv[q, 0], sv[q, 1]
        gap[r] = gap_all[a]
        tca = tf[q]
        T = tca * t_frac
        T = T if (T >= t_min or np.isnan(T)) else t_min    # np.maximum's NaN
        s_time[r] = 0.5 * accel_frac * max_accel[a] * T * T
        tc[r] = tca if (tca <= H or np.isnan(tca)) else H   # np.minimum's NaN
    vm = _prediction_velocity(v, v_ref, moving, stopped) if v_ref.shape[0] > 0 else v
    R = danger + sidestep_margin
    out = np.zeros((nk, 2))
    blocked = np.zeros(nk, np.bool_)
    label = np.full(nk, -1, np.int64)
    _sidesteps(p, vm, ii, svk, gap, tc, R, s_time, ost, oel, E, ray_step, length_cost, out,
               blocked, label)
    nb = 0
    for r in range(nk):
        if blocked[r]:
            nb += 1
    blk = np.empty((nb, 3), np.int64)
    b = 0
    changed = False
    for r in range(nk):
        q = ks[r]
        if blocked[r]:
            blk[b, 0], blk[b, 1], blk[b, 2] = ii[r], q, label[r]
            b += 1
        if out[r, 0] != svk[r, 0] or out[r, 1] != svk[r, 1]:
            a = i[q]
            out_disp[q, 0] = p[a, 0] + out[r, 0] - target[q, 0]
            out_disp[q, 1] = p[a, 1] + out[r, 1] - target[q, 1]
            changed = True
    return out_disp, changed, blk


# ============================================================ squeezes


@njit(cache=True)
def _is_squeeze(target: np.ndarray, disp: np.ndarray, w: np.ndarray, ks: np.ndarray,
                px: float, py: float, cancel: float) -> bool:
    """The side-steps ``ks`` of one vehicle at (px, py) point apart (a negative dot product
    of two directions) and cancel in their weighted mean: |sum_k w_k s_k| < cancel
    sum_k w_k |s_k|."""
    nk = ks.shape[0]
    sx, sy, sn = np.empty(nk), np.empty(nk), np.empty(nk)
    for a in range(nk):
        k = ks[a]
        sx[a] = (target[k, 0] + disp[k, 0]) - px
        sy[a] = (target[k, 1] + disp[k, 1]) - py
        sn[a] = np.hypot(sx[a], sy[a])
    apart = False
    for a in range(nk):
        na = max(sn[a], 1e-12)
        for b in range(nk):
            nb = max(sn[b], 1e-12)
            if (sx[a] / na) * (sx[b] / nb) + (sy[a] / na) * (sy[b] / nb) < 0.0:
                apart = True
    if not apart:
        return False
    mx = my = length = 0.0
    for a in range(nk):
        wk = w[ks[a]]
        mx += wk * sx[a]
        my += wk * sy[a]
        length += wk * sn[a]
    return np.hypot(mx, my) < cancel * length


@njit(cache=True)
def _squeeze_velocities(a: int, base: np.ndarray, v: np.ndarray, cand: np.ndarray,
                        hu: np.ndarray, hq: int):
    """Vehicle a's candidate velocities U (base_a + each candidate change, then its held
    squeeze velocity when ``hq`` >= 0) and the changes dv = U - v_a they ask for."""
    nc = cand.shape[0]
    nu = nc + 1 if hq >= 0 else nc
    U = np.empty((nu, 2))
    for c in range(nc):
        U[c, 0] = base[a, 0] + cand[c, 0]
        U[c, 1] = base[a, 1] + cand[c, 1]
    if hq >= 0:
        U[nc, 0], U[nc, 1] = hu[hq, 0], hu[hq, 1]
    dv = np.empty((nu, 2))
    for c in range(nu):
        dv[c, 0] = U[c, 0] - v[a, 0]
        dv[c, 1] = U[c, 1] - v[a, 1]
    return U, dv


@njit(cache=True)
def vessel_reach_path(vx: float, vy: float, ux: float, uy: float, accel: float,
                      rate: float, tg: np.ndarray, out: np.ndarray) -> None:
    """A vessel's own extra displacement on its way from one velocity to another: its speed
    moves to |u| at ``accel`` and its course turns the shorter way to u's at ``rate``, never
    sideways and never astern. Integrated with the midpoint rule in steps of at most
    VESSEL_REACH_STEP_S.

    Parameters
    ----------
    vx, vy : the current velocity [m/s]. ux, uy : the velocity to reach [m/s].
    accel : the speed change's rate [m/s^2]. rate : the course's turn rate [rad/s].
    tg : (T,) float array, ascending sample times [s] from now.
    out : (T, 2) float array, written: the displacement at each time relative to holding
        (vx, vy) [m].

    Returns
    -------
    None.
    """
    s0 = math.hypot(vx, vy)
    s1 = math.hypot(ux, uy)
    c1 = math.atan2(uy, ux) if s1 > 1e-9 else math.atan2(vy, vx)
    c0 = math.atan2(vy, vx) if s0 > 1e-9 else c1
    dc = (c1 - c0 + math.pi) % (2.0 * math.pi) - math.pi
    t_turn = abs(dc) / rate if rate > 0.0 else 0.0
    t_speed = abs(s1 - s0) / accel if accel > 0.0 else 0.0
    x = 0.0
    y = 0.0
    t = 0.0
    for q in range(tg.shape[0]):
        tq = tg[q]
        n = max(1, int(math.ceil((tq - t) / VESSEL_REACH_STEP_S - 1e-9)))
        h = (tq - t) / n
        for _ in range(n):
            tm = t + 0.5 * h
            sp = s1 if tm >= t_speed else s0 + (s1 - s0) * tm / t_speed
            co = c1 if tm >= t_turn else c0 + dc * tm / t_turn
            x += (sp * math.cos(co) - vx) * h
            y += (sp * math.sin(co) - vy) * h
            t += h
        out[q, 0] = x
        out[q, 1] = y


@njit(cache=True)
def _squeeze_costs(a: int, ks: np.ndarray, j: np.ndarray, p: np.ndarray, v: np.ndarray,
                   po: np.ndarray, vo: np.ndarray, U: np.ndarray, dv: np.ndarray,
                   base: np.ndarray, tg: np.ndarray, gap: float, accel: float,
                   speed_cost: float, turn_rate: float, vmax: float):
    """Per candidate of vehicle a: its own extra displacement at the sample times ``tg``
    (a point reaching dv at ``accel``; a vessel, ``turn_rate`` > 0, by
    :func:`vessel_reach_path`, a candidate faster than ``vmax`` out of its reach), its cost
    (speed cost + 10 x the squared gap deficits) and the gap deficit of each reaction
    ``ks``."""
    nu, nt = U.shape[0], tg.shape[0]
    own = np.empty((nu, nt, 2))
    cost = np.empty(nu)
    for c in range(nu):
        ox, oy = U[c, 0] - base[a, 0], U[c, 1] - base[a, 1]
        cost[c] = speed_cost * (ox * ox + oy * oy)
        if turn_rate > 0.0:
            vessel_reach_path(v[a, 0], v[a, 1], U[c, 0], U[c, 1], accel, turn_rate, tg,
                              own[c])
            if math.hypot(U[c, 0], U[c, 1]) > vmax * (1.0 + 1e-9):
                cost[c] = np.inf
            continue
        tau = np.hypot(dv[c, 0], dv[c, 1]) / accel
        for s in range(nt):
            tt = tg[s]
            if tt >= tau:
                fr = tt - 0.5 * tau
            else:
                fr = 0.5 * tt * tt / max(tau, 1e-9)
            own[c, s, 0] = dv[c, 0] * fr
            own[c, s, 1] = dv[c, 1] * fr
    deficits = np.empty((ks.shape[0], nu))
    for r in range(ks.shape[0]):
        jj = j[ks[r]]
        rx, ry = po[jj, 0] - p[a, 0], po[jj, 1] - p[a, 1]
        wx, wy = vo[jj, 0] - v[a, 0], vo[jj, 1] - v[a, 1]
        for c in range(nu):
            dmin = np.inf
            for s in range(nt):
                ex = (rx + wx * tg[s]) - own[c, s, 0]
                ey = (ry + wy * tg[s]) - own[c, s, 1]
                d = np.sqrt(ex * ex + ey * ey)
                if d < dmin:
                    dmin = d
            df = max(gap - dmin, 0.0)
            deficits[r, c] = df
            cost[c] = cost[c] + 10.0 * (df * df)
    return own, cost, deficits


@njit(cache=True)
def _squeeze_map(a: int, p: np.ndarray, v: np.ndarray, base: np.ndarray, own: np.ndarray,
                 tg: np.ndarray, E: np.ndarray, ost: np.ndarray, oel: np.ndarray,
                 odist: np.ndarray, radius: float):
    """The map deficit of each candidate path of vehicle a (its motion relative to the
    formation plus the candidate's own displacement) against its near elements, within
    ``radius`` (danger + margin); and its nearest element."""
    s0, s1 = ost[a], ost[a + 1]
    els = oel[s0:s1].copy()
    lim = np.empty(s1 - s0)
    best = 0
    for e in range(s1 - s0):
        lim[e] = min(odist[s0 + e], radius)
        if odist[s0 + e] < odist[s0 + best]:
            best = e
    nu, nt = own.shape[0], own.shape[1]
    path = np.empty((nu, nt, 2))
    bx, by = v[a, 0] - base[a, 0], v[a, 1] - base[a, 1]
    for c in range(nu):
        for s in range(nt):
            path[c, s, 0] = (p[a, 0] + bx * tg[s]) + own[c, s, 0]
            path[c, s, 1] = (p[a, 1] + by * tg[s]) + own[c, s, 1]
    return _path_deficits(E, els, lim, path), oel[s0 + best]


@njit(cache=True)
def _map_blocks(odef: np.ndarray, deficits: np.ndarray, c: int) -> bool:
    """The map blocks the chosen candidate c: it costs some candidate, and c cuts into it
    or keeps a gap deficit."""
    omax = 0.0
    for q in range(odef.shape[0]):
        omax = max(omax, odef[q])
    if not omax > 0.0:
        return False
    worst = 0.0
    for r in range(deficits.shape[0]):
        worst = max(worst, deficits[r, c])
    return odef[c] > 0.0 or worst > 0.0


@njit(cache=True)
def _drop_held(hr: np.ndarray, hu: np.ndarray, hn: int, hq: int) -> int:
    """Held squeeze row hq ends (when hq >= 0); the new count."""
    if hq < 0:
        return hn
    for r in range(hq, hn - 1):
        hr[r] = hr[r + 1]
        hu[r, 0], hu[r, 1] = hu[r + 1, 0], hu[r + 1, 1]
    return hn - 1


@njit(cache=True)
def _hold(hr: np.ndarray, hu: np.ndarray, hn: int, hq: int, a: int, ux: float,
          uy: float) -> int:
    """Vehicle a holds the squeeze velocity (ux, uy): row hq updated, or a new row inserted
    keeping the rows sorted; the new count."""
    if hq >= 0:
        hu[hq, 0], hu[hq, 1] = ux, uy
        return hn
    r = hn
    while r > 0 and hr[r - 1] > a:
        hr[r] = hr[r - 1]
        hu[r, 0], hu[r, 1] = hu[r - 1, 0], hu[r - 1, 1]
        r -= 1
    hr[r] = a
    hu[r, 0], hu[r, 1] = ux, uy
    return hn + 1


@njit(cache=True)
def squeeze_points(i: np.ndarray, j: np.ndarray, target: np.ndarray, disp: np.ndarray,
                   w: np.ndarray, target_v: np.ndarray, pred: np.ndarray, p: np.ndarray,
                   v: np.ndarray, po: np.ndarray, vo: np.ndarray, base: np.ndarray,
                   held_rows: np.ndarray, held_u: np.ndarray, map_near: bool, E: np.ndarray,
                   ost: np.ndarray, oel: np.ndarray, odist: np.ndarray, veh: Any, cf):
    """The squeeze resolution of executor/level2/predictive.py (``resolve_squeezes``
    documents the rule) over the reactions (i, j, target, disp, w, target_v; ``pred`` the
    predictive ones) in one call.

    Parameters
    ----------
    i, j : (K,) int64 reaction rows. target, disp, target_v : (K, 2) float [m], [m],
        [m/s]. w : (K,) float weights. pred : (K,) bool, the reactions a squeeze may move.
    p, v : (N, 2) float [m], [m/s], vehicles. po, vo : (M, 2) float [m], [m/s], objects.
    base : (N, 2) float [m/s], the formation velocity of each vehicle (or v).
    held_rows : (H,) int64 sorted, held_u : (H, 2) float [m/s]: the held squeezes.
    map_near : the map is in reach: E the field's element table, and the elements near
        each vehicle (ost, oel, odist in ``ObstacleField.near``'s form).
    veh : (N,) step.VEHICLE (alert, danger). cf : a step.CONFIG record (the squeeze's
        times, candidates and costs).

    Returns
    -------
    (disp, target_v, changed, held_rows, held_u, blocked): new arrays where ``changed``,
    the inputs otherwise; blocked (B, 3) int64 rows (vehicle, reaction, element).
    """
    alert, danger = veh.alert.copy(), veh.danger.copy()
    margin, tg, cand = cf.squeeze_margin, cf.squeeze_times.copy(), cf.squeeze_candidates.copy()
    sidestep_margin, lead, accel = cf.sidestep_margin, cf.squeeze_lead, cf.squeeze_accel
    speed_cost, switch, switch_abs = cf.squeeze_speed_cost, cf.squeeze_switch, cf.squeeze_switch_abs
    cancel, map_cost = cf.squeeze_cancel, cf.squeeze_map_cost
    K = i.shape[0]
    n = p.shape[0]
    cnt = np.zeros(n, np.int64)
    for k in range(K):
        if pred[k]:
            cnt[i[k]] += 1
    multi = np.zeros(n, np.bool_)
    for a in range(n):
        multi[a] = cnt[a] >= 2
    # held squeezes of vehicles that no longer have two predictive reactions end
    hr = np.empty(n, np.int64)
    hu = np.empty((n, 2))
    hn = 0
    for q in range(held_rows.shape[0]):
        a = held_rows[q]
        if multi[a]:
            hr[hn] = a
            hu[hn, 0], hu[hn, 1] = held_u[q, 0], held_u[q, 1]
            hn += 1
    blocked = np.empty((0, 3), np.int64)
    nb = 0
    nc = cand.shape[0]
    disp2 = disp
    tv2 = target_v
    changed = False
    for a in range(n):
        if not multi[a]:
            continue
        ks = np.empty(cnt[a], np.int64)
        q = 0
        for k in range(K):
            if i[k] == a and pred[k]:
                ks[q] = k
                q += 1
        hq = -1
        for r in range(hn):
            if hr[r] == a:
                hq = r
        if hq < 0 and not _is_squeeze(target, disp, w, ks, p[a, 0], p[a, 1], cancel):
            continue
        U, dv = _squeeze_velocities(a, base, v, cand, hu, hq)
        own, cost, deficits = _squeeze_costs(a, ks, j, p, v, po, vo, U, dv, base, tg,
                                             alert[a] * (1.0 + margin), accel, speed_cost,
                                             veh.turn_rate[a], veh.vmax[a])
        odef = np.zeros(0)
        near_el = -1
        if map_near and ost[a + 1] > ost[a]:
            odef, near_el = _squeeze_map(a, p, v, base, own, tg, E, ost, oel, odist,
                                         danger[a] + sidestep_margin)
            for c in range(U.shape[0]):
                cost[c] = cost[c] + map_cost * (odef[c] * odef[c])
        nu = U.shape[0]
        c = 0
        for q in range(1, nc):
            if cost[q] < cost[c]:
                c = q
        if hq >= 0 and cost[nu - 1] <= switch * cost[c] + switch_abs:
            c = nc
        elif c == 0:
            hn = _drop_held(hr, hu, hn, hq)
            continue
        hn = _hold(hr, hu, hn, hq, a, U[c, 0], U[c, 1])
        if odef.shape[0] and _map_blocks(odef, deficits, c):
            rb = 0
            for r in range(1, ks.shape[0]):
                if deficits[r, c] > deficits[rb, c]:
                    rb = r
            b2 = np.empty((nb + 1, 3), np.int64)
            b2[:nb] = blocked[:nb]
            b2[nb, 0], b2[nb, 1], b2[nb, 2] = a, ks[rb], near_el
            blocked = b2
            nb += 1
        if not changed:
            disp2 = disp.copy()
            tv2 = target_v.copy()
            changed = True
        gx = p[a, 0] + dv[c, 0] * lead
        gy = p[a, 1] + dv[c, 1] * lead
        for r in range(ks.shape[0]):
            k = ks[r]
            disp2[k, 0] = gx - target[k, 0]
            disp2[k, 1] = gy - target[k, 1]
            tv2[k, 0], tv2[k, 1] = U[c, 0], U[c, 1]
    return disp2, tv2, changed, hr[:hn].copy(), hu[:hn].copy(), blocked
