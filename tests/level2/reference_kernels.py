"""Plain numpy definitions of the map geometry (executor/level2/obstacle_kernels.py), the
last-resort evasion (executor/level2/evasion_kernels.py) and the squeeze resolution
(executor/level2/kernels.py ``squeeze_points``): the references the tests compare
the compiled kernels with, and measuring tools (clearances over a horizon) for the tests.

Written from the definitions (docs/design.md, the kernels' and ``evasion_accel``'s
docstrings) in whatever operation order reads best; the kernels compute the same formulas
in another order, so the tests compare with a tolerance (``RTOL``, ``ATOL``). Test helpers
only: not imported by the library.
"""

from __future__ import annotations

import math
from dataclasses import replace as _replace
from typing import Any

import numpy as np

from executor.level2.obstacles import SIDESTEP_MARGIN_M, path_deficits
from executor.level2.predictive import (
    SQUEEZE_ACCEL,
    SQUEEZE_CANCEL,
    SQUEEZE_LEAD_S,
    SQUEEZE_OBSTACLE_COST,
    SQUEEZE_SPEED_COST,
    SQUEEZE_SPEEDS_MPS,
    SQUEEZE_SWITCH,
    SQUEEZE_SWITCH_ABS,
)

#: relative tolerance of a kernel against these references: the same formulas in another
#: operation order differ by a few ulps (about 1e-15 relative) per operation
RTOL = 1e-12
#: absolute tolerance [m] for values near zero (positions of order 10 m carry ~1e-15)
ATOL = 1e-12
#: a kernel's evasive choice must score within this of the reference's best [m]: scores are
#: clearances of order 1 m, rounding ~1e-15; candidates whose scores differ by less are
#: ties (equal-length candidates in different directions), either may win
SCORE_TOL = 1e-9


# ------------------------------------------------------------------ the map's elements


def elem_dist(E: np.ndarray, e: Any, x: Any, y: Any) -> np.ndarray:
    """f_e(x, y) [m] of element rows e (broadcast with x, y): circle |p - c| - r, segment
    the distance to a -> a + e, half-plane n.p - c (obstacle_kernels' element table)."""
    R = E[np.asarray(e)]
    kind = R[..., 0]
    x, y = np.asarray(x, float), np.asarray(y, float)
    circle = np.hypot(x - R[..., 1], y - R[..., 2]) - R[..., 3]
    ee = np.where(kind == 1.0, R[..., 5], 1.0)
    t = np.clip(((x - R[..., 1]) * R[..., 3] + (y - R[..., 2]) * R[..., 4]) / ee, 0.0, 1.0)
    segment = np.hypot(x - R[..., 1] - t * R[..., 3], y - R[..., 2] - t * R[..., 4])
    plane = R[..., 1] * x + R[..., 2] * y - R[..., 3]
    return np.where(kind == 0.0, circle, np.where(kind == 1.0, segment, plane))


def near_elements(p: np.ndarray, act: np.ndarray, reach: np.ndarray, E: np.ndarray):
    """(starts (N + 1,), elem, f_e(p_i)): the elements with f_e(p_i) <= reach_i of each
    active vehicle, ascending, in CSR form."""
    n, m = len(p), len(E)
    D = elem_dist(E, np.arange(m)[None, :], p[:, 0:1], p[:, 1:2])
    ii, ee = np.nonzero(act[:, None] & (D <= reach[:, None]))
    starts = np.r_[0, np.cumsum(np.bincount(ii, minlength=n))]
    return starts, ee, D[ii, ee]


def free_distance(E, elems, o, u, smax, R, h) -> tuple[float, int]:
    """Free distance from o along unit u up to smax, sampled at s_q = min(q h, smax): the
    last sample before one where some element comes closer than min(R, its distance at o);
    and that element (the first in ``elems``), or (smax, -1)."""
    if smax <= 0.0:
        return 0.0, -1
    base = np.minimum(elem_dist(E, elems, o[0], o[1]), R)
    s = np.minimum(np.arange(1, math.ceil(smax / h) + 1) * h, smax)
    f = elem_dist(E, elems[None, :], (o[0] + s * u[0])[:, None], (o[1] + s * u[1])[:, None])
    bad = f < base[None, :]
    if not bad.any():
        return float(smax), -1
    q = int(np.argmax(bad.any(axis=1)))
    return (float(s[q - 1]) if q else 0.0), int(elems[int(np.argmax(bad[q]))])


def free_swept(E, elems, p, v, tc, u, smax, R, h) -> tuple[float, int]:
    """The smallest ``free_distance`` from p + v tau, tau = 0, tc / 2, tc (the first one
    on a tie)."""
    res = [free_distance(E, elems, p + v * tau, u, smax, R, h) for tau in (0.0, tc / 2, tc)]
    return min(res, key=lambda fe: fe[0])


def sidesteps(p, vm, ki, sv, gap, tc, R, s_time, starts, elem, E, h, length_cost):
    """executor.level2.obstacles.limit_sidesteps' rule, one reaction at a time: (out (K, 2),
    blocked (K,), label (K,))."""
    K = len(ki)
    out, blocked, label = np.array(sv, float), np.zeros(K, bool), np.full(K, -1)
    for k in range(K):
        i = int(ki[k])
        els = elem[starts[i]:starts[i + 1]]
        sa = float(np.hypot(*sv[k]))
        if sa <= 0.0 or not len(els):
            continue
        u, g = sv[k] / sa, float(gap[k])
        miss = g - sa
        fa, ea = free_swept(E, els, p[i], vm[i], tc[k], u, sa, R[i], h)
        if fa >= sa:
            continue
        label[k] = ea
        fb, _ = free_swept(E, els, p[i], vm[i], tc[k], -u, g + miss, R[i], h)
        options = []                          # (cost, step, deficit): same side first
        for sgn, sd, reach in ((1.0, fa, fa), (-1.0, fb, min(fb, s_time[k]))):
            deficit = max(g - abs(miss + sgn * reach), 0.0)
            options.append((deficit + length_cost * sd, sgn * sd * u, deficit))
        cost, step, deficit = min(options, key=lambda o: o[0])
        out[k], blocked[k] = step, deficit > 1e-9
    return out, blocked, label


def sidesteps_clear(p, vm, i, j, target, disp, tf, cpl, starts, elem, E, danger, gap_all,
                    sidestep_margin, H, amax, accel_frac, t_frac, t_min, h, length_cost):
    """kernels._sidesteps_clear: the predictive side-steps (objects coupled to nobody) of
    vehicles with map elements near kept clear of the map by the rule of :func:`sidesteps`
    (vm: the prediction velocities). Returns (disp, changed, blocked rows (vehicle,
    reaction, element))."""
    sv = target + disp - p[i]
    has = starts[i + 1] > starts[i]
    ks = np.flatnonzero((cpl[j] < 0) & has & ((sv[:, 0] != 0.0) | (sv[:, 1] != 0.0)))
    if not len(ks):
        return disp, False, []
    ii = i[ks]
    T = np.maximum(tf[ks] * t_frac, t_min)
    step, blk, lab = sidesteps(p, vm, ii, sv[ks], gap_all[ii], np.minimum(tf[ks], H),
                               danger + sidestep_margin, 0.5 * accel_frac * amax[ii] * T * T,
                               starts, elem, E, h, length_cost)
    rows = [(int(ii[k]), int(ks[k]), int(lab[k])) for k in np.flatnonzero(blk)]
    ch = np.flatnonzero((step[:, 0] != sv[ks, 0]) | (step[:, 1] != sv[ks, 1]))
    out = disp.copy()
    out[ks[ch]] = p[i[ks[ch]]] + step[ch] - target[ks[ch]]
    return out, bool(len(ch)), rows


def _segment_distance(q, a, e):
    """Distance from points q (..., 2) to the segments a -> a + e."""
    t = np.clip(((q - a) * e).sum(axis=-1) / np.maximum((e * e).sum(axis=-1), 1e-300), 0, 1)
    return np.linalg.norm(q - a - t[..., None] * e, axis=-1)


def obstacle_threats(p, v, starts, elem, E, danger, evading, H, margin, band_held):
    """The evasion's map trigger: per near element, dmin = the smallest f_e over the path
    p + v t, t in [0, H] (exact); threat[i] when an element i closes in on (its distance
    decreasing now) has dmin < danger_i + margin (+ the hold band while evading)."""
    n = len(p)
    a = np.repeat(np.arange(n), np.diff(starts))
    R = E[elem]
    kind = R[:, 0]
    P, V = p[a], v[a]
    Q = P + V * H
    # circles: the centre's closest approach to the path
    c = R[:, 1:3]
    t = np.clip(((c - P) * V).sum(axis=1) / np.maximum((V * V).sum(axis=1), 1e-12), 0, H)
    dm_c = np.linalg.norm(c - P - V * t[:, None], axis=1) - R[:, 3]
    close_c = ((c - P) * V).sum(axis=1) > 0
    # segments: the distance between two segments (0 where they cross)
    A, Ev = R[:, 1:3], R[:, 3:5]
    dm_s = np.minimum.reduce([_segment_distance(P, A, Ev), _segment_distance(Q, A, Ev),
                              _segment_distance(A, P, Q - P),
                              _segment_distance(A + Ev, P, Q - P)])

    def side(o, d, x):
        return np.sign(d[:, 0] * (x[:, 1] - o[:, 1]) - d[:, 1] * (x[:, 0] - o[:, 0]))

    cross = ((side(P, Q - P, A) * side(P, Q - P, A + Ev) < 0)
             & (side(A, Ev, P) * side(A, Ev, Q) < 0))
    dm_s = np.where(cross, 0.0, dm_s)
    tt = np.clip(((P - A) * Ev).sum(axis=1) / np.where(kind == 1.0, R[:, 5], 1.0), 0, 1)
    close_s = ((P - (A + tt[:, None] * Ev)) * V).sum(axis=1) < 0
    # half-planes: the path's ends
    nrm, off = R[:, 1:3], R[:, 3]
    dm_h = np.minimum((nrm * P).sum(axis=1) - off, (nrm * Q).sum(axis=1) - off)
    close_h = (nrm * V).sum(axis=1) < 0
    dmin = np.select([kind == 0.0, kind == 1.0], [dm_c, dm_s], dm_h)
    closing = np.select([kind == 0.0, kind == 1.0], [close_c, close_s], close_h)
    band = np.where(evading[a], band_held, margin)
    threat = np.zeros(n, bool)
    threat[a[closing & (dmin < danger[a] + band)]] = True
    return dmin, threat


# ------------------------------------------------------------------ the evasion


def closest_approach(d: np.ndarray, w: np.ndarray, horizon: float):
    """(t*, dmin) (K,) of relative positions d (K, 2) moving at w (K, 2) over [0, horizon]."""
    ww = (w * w).sum(axis=1)
    ts = np.clip(-(d * w).sum(axis=1) / np.maximum(ww, 1e-12), 0.0, horizon)
    return ts, np.linalg.norm(d + w * ts[:, None], axis=1)


def clearance(A: np.ndarray, d: np.ndarray, w: np.ndarray, bound: np.ndarray,
              tg: np.ndarray) -> np.ndarray:
    """(C,) smallest |d + w t - A t^2 / 2| - bound [m] over objects (K,) and samples tg (T,),
    for each constant acceleration A (C, 2) of the vehicle (inf without objects)."""
    if not len(d):
        return np.full(len(A), np.inf)
    rel = (d[None, :, None, :] + w[None, :, None, :] * tg[None, None, :, None]
           - 0.5 * A[:, None, None, :] * (tg * tg)[None, None, :, None])
    return (np.linalg.norm(rel, axis=-1) - bound[None, :, None]).min(axis=(1, 2))


def obstacle_clearance(A: np.ndarray, p: np.ndarray, v: np.ndarray, E: np.ndarray,
                       elems: np.ndarray, bound: float, tg: np.ndarray):
    """((C,) smallest f_e - bound [m] over elements and samples of the path p + v t +
    A t^2 / 2, (C,) the element that sets it (the first in element-major order))."""
    if not len(elems):
        return np.full(len(A), np.inf), np.full(len(A), -1)
    path = p + v * tg[:, None] + 0.5 * A[:, None, :] * (tg * tg)[None, :, None]   # (C, T, 2)
    f = elem_dist(E, elems[None, :, None], path[:, None, :, 0], path[:, None, :, 1]) - bound
    flat = f.reshape(len(A), -1)
    k = np.argmin(flat, axis=1)
    return flat[np.arange(len(A)), k], elems[k // len(tg)]


def candidates(levels, dirs: int, amax: float, a_now: np.ndarray, v: np.ndarray,
               vmax: float, dt: float) -> np.ndarray:
    """(C, 2) candidate accelerations: none, each level x amax in ``dirs`` directions, and
    a_now; each limited so that |v + a dt| <= vmax (the new velocity scaled onto the disc)."""
    ang = np.linspace(0.0, 2.0 * np.pi, dirs, endpoint=False)
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    A = np.vstack([np.zeros((1, 2))] + [lv * amax * unit for lv in levels] + [a_now[None]])
    if dt > 0:
        vn = v + A * dt
        sp = np.linalg.norm(vn, axis=1)
        vn = np.where((sp > vmax)[:, None], vn * (vmax / np.maximum(sp, 1e-300))[:, None], vn)
        A = (vn - v) / dt
    return A


def evasion(p, v, controlled, danger, max_accel, max_speed, p_obj, v_obj, obj_radius,
            obj_vehicle, *, evading=None, dt=0.0, a_now=None, sensing_range=None,
            near=None, E=None) -> dict[int, dict]:
    """The last-resort evasion's definition (executor/level2/evasion.py), per controlled
    vehicle that evades: {row: {"A": (C, 2) candidates, "score": (C,), "pair": (C,) object
    row of the smallest clearance or -1, "element": (C,) map element or -1, "short": (C,)
    bool, "map_cost": bool}}; vehicles absent keep their controller. ``near``: the
    elements near each vehicle (``ObstacleField.near``), E the element table."""
    from executor.level2 import evasion as ev

    H, margin = ev.EVADE_HORIZON_S, ev.EVADE_MARGIN_M
    n = len(p)
    was = np.zeros(n, bool) if evading is None else np.asarray(evading, bool)
    an = np.zeros((n, 2)) if a_now is None else np.asarray(a_now, float)
    an = an * np.minimum(1.0, max_accel / np.maximum(np.linalg.norm(an, axis=1), 1e-12))[:, None]
    map_thr = np.zeros(n, bool)
    odmin = None
    if near is not None:
        odmin, map_thr = obstacle_threats(p, v, near[0], near[1], E, danger, was, H,
                                          ev.EVADE_MAP_TRIGGER_M,
                                          ev.EVADE_MAP_TRIGGER_M + ev.EVADE_HOLD_M)
    out = {}
    for i in np.flatnonzero(controlled):
        js = np.array([j for j in range(len(p_obj)) if obj_vehicle[j] != i
                       and (sensing_range is None
                            or np.linalg.norm(p_obj[j] - p[i]) <= sensing_range[i])], int)
        d, w = p_obj[js] - p[i], v_obj[js] - v[i]
        bound = danger[i] + obj_radius[js]
        _, dm = closest_approach(d.reshape(-1, 2), w.reshape(-1, 2), H)
        band = margin + ev.EVADE_HOLD_M if was[i] else margin
        closing = (d.reshape(-1, 2) * w.reshape(-1, 2)).sum(axis=1) < 0
        if not (((closing | was[i]) & (dm < bound + band)).any() or map_thr[i]):
            continue
        r = _choice(i, p, v, an, max_accel[i], max_speed[i], dt, was[i], danger[i],
                    d.reshape(-1, 2), w.reshape(-1, 2), bound, dm, js, near, odmin, E)
        if r is not None:
            out[int(i)] = r
    return out


def _choice(i, p, v, an, amax, vmax, dt, was, danger, d, w, bound, dm, js, near, odmin, E):
    """The candidate choice of one threatened vehicle (``evasion`` documents the result),
    or None when its current acceleration keeps the margin(s)."""
    from executor.level2 import evasion as ev

    H, margin = ev.EVADE_HORIZON_S, ev.EVADE_MARGIN_M
    A = candidates(ev.EVADE_LEVELS, ev.EVADE_DIRS, amax, an[i], v[i], vmax, dt)
    reach = 0.5 * np.linalg.norm(A, axis=1).max() * H * H
    ks = np.flatnonzero(dm - reach < bound + margin)
    els = np.zeros(0, int)
    if near is not None:
        lo, hi = near[0][i], near[0][i + 1]
        els = near[1][lo:hi][odmin[lo:hi] - reach < danger + margin]
    wmax = max([float(np.linalg.norm(w[k])) for k in ks]
               + ([float(np.linalg.norm(v[i]))] if len(els) else []) + [0.0]) + amax * H
    ns = int(min(ev.EVADE_MAX_SAMPLES,
                 max(ev.EVADE_SAMPLES, math.ceil(H * wmax / ev.EVADE_SAMPLE_STEP_M))))
    tg = H * np.arange(1, ns + 1) / ns
    if len(els):
        A = candidates(ev.EVADE_MAP_LEVELS, ev.EVADE_DIRS, amax, an[i], v[i], vmax, dt)
    now = an[i][None]
    clear_now = clearance(now, d[ks], w[ks], bound[ks], tg)[0]
    map_now = obstacle_clearance(now, p[i], v[i], E, els, danger, tg)[0][0]
    if not was and clear_now >= margin and map_now >= margin:
        return None
    clear = clearance(A, d[ks], w[ks], bound[ks], tg)
    cmap, elem = obstacle_clearance(A, p[i], v[i], E, els, danger, tg)
    dev = np.linalg.norm(A - an[i], axis=1) / max(amax, 1e-12)
    score = np.minimum(clear, margin) - 1e-3 * dev
    if len(els):
        score = score - ev.EVADE_OBSTACLE_WEIGHT * (margin - np.minimum(cmap, margin))
    pair = np.full(len(A), -1)
    if len(ks):
        for c in range(len(A)):
            per = [clearance(A[c:c + 1], d[k:k + 1], w[k:k + 1], bound[k:k + 1], tg)[0]
                   for k in ks]
            pair[c] = js[ks[int(np.argmin(per))]]
    return {"A": A, "score": score, "pair": pair, "element": elem,
            "short": (cmap < margin) | (clear < margin), "map_cost": bool((cmap < margin).any())}


# ------------------------------------------------------------------ comparisons


def assert_evasion_matches(out: np.ndarray, want: dict, info: np.ndarray | None = None) -> None:
    """The compiled evasion ``out`` (N, 2) against ``evasion``'s ``want``: the
    same vehicles evade; each picks one of the reference's candidates (within RTOL / ATOL)
    whose reference score is within SCORE_TOL of the best (near-ties may go either way);
    with ``info``, its [blocked, pair, element] are the reference's for that candidate
    (the test's assertions)."""
    assert sorted(want) == np.flatnonzero(~np.isnan(out[:, 0])).tolist()
    for i, r in want.items():
        dist = np.abs(r["A"] - out[i]).max(axis=1)
        c = int(np.argmin(dist))
        np.testing.assert_allclose(out[i], r["A"][c], rtol=RTOL, atol=ATOL)
        assert r["score"][c] >= r["score"].max() - SCORE_TOL, (i, c)
        if info is not None and r["element"][c] >= 0:
            assert info[i].tolist() == [int(r["short"][c] and r["map_cost"]),
                                        int(r["pair"][c]), int(r["element"][c])], i


def evasion_scene(rng: np.random.Generator, shift: float = 0.0, danger: float = 0.8,
                  amax: float = 3.0, vmax: float = 4.0, dt: float = 1 / 60):
    """A random dense scene: vehicles on a 6 x 6 grid 3 m apart (moved by -shift) with
    noise and velocities, 12 UOs crossing at up to 8 m/s, bodies of 0.5 m, 10 % of the
    vehicles not controlled, 30 % evading already: (args, kwargs) of ``evasion_accel``."""
    g = np.stack(np.meshgrid(np.arange(6), np.arange(6)), -1).reshape(-1, 2) * 3.0 - shift
    p = g + rng.normal(0.0, 0.4, g.shape)
    n = len(p)
    v = rng.normal(0.0, 1.0, (n, 2))
    m = 12
    uo = rng.uniform(-2.0 - shift, 17.0 - shift, (m, 2))
    uv = rng.normal(0.0, 4.0, (m, 2))
    p_obj, v_obj = np.vstack([p, uo]), np.vstack([v, uv])
    args = (p, v, rng.random(n) < 0.9, np.full(n, danger), np.full(n, amax), np.full(n, vmax),
            p_obj, v_obj, np.full(n + m, 0.5), np.r_[np.arange(n), -np.ones(m, int)])
    kw = dict(evading=rng.random(n) < 0.3, dt=dt, a_now=rng.normal(0.0, 2.0, (n, 2)))
    return args, kw


def evasion_reach(v: np.ndarray, danger: np.ndarray, max_accel: np.ndarray, H: float,
                  margin: float, hold: float) -> np.ndarray:
    """Each vehicle's evasion reach: its path over H at its speed plus half max_accel, its
    danger radius, the margin and the hold band."""
    sp = np.hypot(v[:, 0], v[:, 1])
    return (sp + 0.5 * max_accel * H) * H + danger + margin + hold


def object_reach(v: np.ndarray, ctrl: np.ndarray, danger: np.ndarray, max_accel: np.ndarray,
                 v_obj: np.ndarray, obj_radius: np.ndarray, H: float, margin: float,
                 hold: float) -> tuple[np.ndarray, np.ndarray]:
    """The evasion's pair-search reach with speeds relative to the controlled vehicles'
    mean velocity."""
    vbar = v[ctrl].mean(axis=0)
    ra = evasion_reach(v - vbar, danger, max_accel, H, margin, hold)
    rb = np.hypot(v_obj[:, 0] - vbar[0], v_obj[:, 1] - vbar[1]) * H + obj_radius
    return ra, rb


def map_reach(v, danger, gap, max_accel, sidestep_margin, squeeze_speed, H, evade_h,
              evade_margin, evade_hold) -> np.ndarray:
    """How far a map element can matter to a vehicle: the longest side-step (danger +
    margin + two gaps + (2 |v| + the fastest squeeze speed) H) or the evasion's reach."""
    side = danger + sidestep_margin + 2.0 * gap + (2.0 * np.hypot(v[:, 0], v[:, 1])
                                                    + squeeze_speed) * H
    return np.maximum(side, evasion_reach(v, danger, max_accel, evade_h, evade_margin,
                                          evade_hold))


def inside_bounds(p, act, reach, x0, y0, x1, y1) -> bool:
    """Every active vehicle's disc of radius reach_i lies strictly inside the bounds, tested
    on the active positions' bounding box grown by the largest active reach."""
    q, r = p[act], reach[act].max()
    return bool(q[:, 0].min() - r > x0 and q[:, 1].min() - r > y0
                and q[:, 0].max() + r < x1 and q[:, 1].max() + r < y1)


# ------------------------------------------------------------------ squeezes

def resolve_squeezes(r: Any, p: np.ndarray, v: np.ndarray, p_obj: np.ndarray,
                     v_obj: np.ndarray, predictive: np.ndarray, alert_radius: np.ndarray,
                     params: Any, held: dict[int, np.ndarray] | None = None,
                     v_ref: np.ndarray | None = None, obstacles: tuple | None = None,
                     blocked: list | None = None, turn_rate: np.ndarray | None = None,
                     vmax: np.ndarray | None = None) -> Any:
    """``predictive.resolve_squeezes`` in numpy (the rule is documented there)."""
    ii = r.i[predictive]
    uniq, cnt = np.unique(ii, return_counts=True)
    multi = uniq[cnt >= 2]
    if held is not None:
        for i in set(held) - set(multi.tolist()):
            del held[i]
    if not len(multi):
        return r
    tg = np.linspace(0.0, float(params.horizon_s), 31)
    dirs = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    unit = np.column_stack([np.cos(dirs), np.sin(dirs)])
    cand = np.vstack([np.zeros((1, 2))] + [s * unit for s in SQUEEZE_SPEEDS_MPS])
    nc = len(cand)
    base = v if v_ref is None else np.broadcast_to(np.asarray(v_ref, float), v.shape)
    disp = r.disp.copy()
    target_v = r.target_v.copy()
    changed = False
    for i in multi.tolist():
        ks = np.flatnonzero((r.i == i) & predictive)
        keep = held.get(i) if held is not None else None
        if keep is None and not _is_squeeze(r, ks, p[i]):
            continue
        # candidate velocities about the base (formation) velocity, and the held one
        U = base[i] + cand
        if keep is not None:
            U = np.vstack([U, np.asarray(keep, float)[None, :]])
        dv = U - v[i]                                  # change still needed [m/s]
        gap = float(alert_radius[i]) * (1.0 + params.margin)
        vessel = None
        if turn_rate is not None and turn_rate[i] > 0:
            vessel = (float(turn_rate[i]), float(vmax[i]) if vmax is not None else np.inf)
        cost, deficits, odef, near_el = _squeeze_costs(r, ks, i, p, v, p_obj, v_obj, U, dv,
                                                       base[i], gap, tg, obstacles, vessel)
        c = int(np.argmin(cost[:nc]))
        if keep is not None and cost[-1] <= SQUEEZE_SWITCH * cost[c] + SQUEEZE_SWITCH_ABS:
            c = nc
        elif c == 0:
            if held is not None:
                held.pop(i, None)
            continue
        if held is not None:
            held[i] = U[c].copy()
        if blocked is not None and odef is not None and odef.max() > 0.0:
            dk = np.array([dd[c] for dd in deficits])
            if odef[c] > 0.0 or dk.max() > 0.0:
                blocked.append((i, int(ks[int(np.argmax(dk))]), near_el))
        disp[ks] = (p[i] + dv[c] * SQUEEZE_LEAD_S)[None, :] - r.target[ks]
        target_v[ks] = U[c][None, :]
        changed = True
    return _replace(r, disp=disp, target_v=target_v) if changed else r


def _is_squeeze(r: Any, ks: np.ndarray, p_i: np.ndarray) -> bool:
    """The side-steps ``ks`` of one vehicle point apart (a negative dot product) and cancel
    in their weighted mean (|sum_k w_k s_k| < SQUEEZE_CANCEL sum_k w_k |s_k|)."""
    sv = r.target[ks] + r.disp[ks] - p_i
    un = sv / np.maximum(np.hypot(sv[:, 0], sv[:, 1]), 1e-12)[:, None]
    if float((un @ un.T).min()) >= 0.0:
        return False
    wk = r.w[ks]
    return (float(np.hypot(*(wk[:, None] * sv).sum(axis=0)))
            < SQUEEZE_CANCEL * float((wk * np.hypot(sv[:, 0], sv[:, 1])).sum()))


def _squeeze_costs(r: Any, ks: np.ndarray, i: int, p: np.ndarray, v: np.ndarray,
                   p_obj: np.ndarray, v_obj: np.ndarray, U: np.ndarray, dv: np.ndarray,
                   base_i: np.ndarray, gap: float, tg: np.ndarray, obstacles, vessel=None):
    """The cost of every candidate velocity U (C, 2) of vehicle i (see resolve_squeezes),
    the gap deficit of each of its reactions ``ks`` per candidate, the map deficit per
    candidate (None without map elements near i) and the nearest map element (or -1).
    ``vessel``: (turn rate, vmax) of a vessel, or None."""
    off = U - base_i
    cost = SQUEEZE_SPEED_COST * (off[:, 0] ** 2 + off[:, 1] ** 2)
    if vessel is None:
        tau = np.hypot(dv[:, 0], dv[:, 1]) / SQUEEZE_ACCEL
        tt = tg[None, :]
        frac = np.where(tt >= tau[:, None], tt - 0.5 * tau[:, None],
                        0.5 * tt * tt / np.maximum(tau[:, None], 1e-9))
        own = dv[:, None, :] * frac[:, :, None]        # (C, T, 2) own extra displacement
    else:
        own = np.stack([vessel_reach_path(v[i], u, SQUEEZE_ACCEL, vessel[0], tg) for u in U])
        cost = np.where(np.hypot(U[:, 0], U[:, 1]) > vessel[1] * (1.0 + 1e-9), np.inf, cost)
    deficits = []
    for k in ks.tolist():
        j = int(r.j[k])
        rel = ((p_obj[j] - p[i])[None, None, :] + (v_obj[j] - v[i])[None, None, :]
               * tg[None, :, None] - own)
        dmin = np.sqrt((rel * rel).sum(axis=-1)).min(axis=1)
        deficits.append(np.maximum(gap - dmin, 0.0))
        cost = cost + 10.0 * deficits[-1] ** 2
    odef, near_el = None, -1
    if obstacles is not None and obstacles[1][0][i + 1] > obstacles[1][0][i]:
        fld, (ost, oel, odist), dang = obstacles
        els = oel[ost[i]:ost[i + 1]]
        # the path relative to the formation's motion (Level 1 keeps the slots clear)
        path = p[i][None, None, :] + (v[i] - base_i)[None, None, :] * tg[None, :, None] + own
        lim = np.minimum(odist[ost[i]:ost[i + 1]], float(dang[i]) + SIDESTEP_MARGIN_M)
        odef = path_deficits(fld, els, lim, path)
        cost = cost + SQUEEZE_OBSTACLE_COST * odef ** 2
        near_el = int(els[int(np.argmin(odist[ost[i]:ost[i + 1]]))])
    return cost, deficits, odef, near_el


def vessel_reach_path(v0: np.ndarray, u: np.ndarray, accel: float, rate: float,
                      tg: np.ndarray, step: float = 1e-3) -> np.ndarray:
    """``kernels.vessel_reach_path`` in numpy, by fine sampling: the speed ramps to |u| at
    ``accel``, the course turns the shorter way at ``rate``; (T, 2) displacement relative to
    holding v0 at the times ``tg``."""
    s0, s1 = float(np.hypot(*v0)), float(np.hypot(*u))
    c1 = float(np.arctan2(u[1], u[0])) if s1 > 1e-9 else float(np.arctan2(v0[1], v0[0]))
    c0 = float(np.arctan2(v0[1], v0[0])) if s0 > 1e-9 else c1
    dc = (c1 - c0 + np.pi) % (2.0 * np.pi) - np.pi
    t_turn, t_speed = abs(dc) / rate, abs(s1 - s0) / accel
    t = (np.arange(int(np.ceil(tg[-1] / step))) + 0.5) * step
    sp = np.where(t >= t_speed, s1, s0 + (s1 - s0) * t / max(t_speed, 1e-300))
    co = np.where(t >= t_turn, c1, c0 + dc * t / max(t_turn, 1e-300))
    vel = np.stack([sp * np.cos(co) - v0[0], sp * np.sin(co) - v0[1]], -1) * step
    cum = np.vstack([np.zeros((1, 2)), np.cumsum(vel, axis=0)])
    idx = np.minimum(np.rint(np.asarray(tg) / step).astype(int), len(cum) - 1)
    return cum[idx]
