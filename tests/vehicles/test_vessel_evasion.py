"""The vessel's last-resort evasion (executor/level2/vessel_evasion.py): its forward
simulation predicts what the runtime flies, the tail rules out a stop before an object that
keeps coming, and through the production runtime a vessel fleet evades with manoeuvres it
can fly (docs/validation.md, "The vessel model"). These justify the module's constants."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from executor import runtime
from executor.level2 import vessel_evasion as ve
from executor.level2.evasion import EVADE_MARGIN_M, EVADE_OBSTACLE_WEIGHT
from executor.level2.obstacle_kernels import elem_dist
from executor.vehicles import vessel
from formats.hull import builtin_hull
from formats.mission import UOSpec
from tests.vehicles.test_vessel_runs import line_mission

HULL = builtin_hull("otter")
P = vessel.hull_params(HULL)
G = vessel.autopilot_gains(HULL, HULL.max_speed_mps)
MINV = np.linalg.inv(vessel.mass_matrix(P))
U = 2.058


def path_clearance(X, c, dt, tail, d, w, bound, k0, k1, vx, vy, px, py, danger, oelem, o0,
                   o1, E):
    """Reference of the choice's clearances: path ``c`` of the flown paths X, objects
    k0:k1 then elements o0:o1, each over the T periods and then the tail, the first
    strictly smaller value kept: (cl, ck, cm, ce) as executor/level2/vessel_evasion.py
    ``_score_path`` returns them for a path flown to its end."""
    T = X.shape[1]
    H = dt * T
    ntail = max(1, int(math.ceil(tail / (5.0 * dt))))
    ex, ey = X[c, T - 1, 0], X[c, T - 1, 1]
    fx = (ex - X[c, T - 2, 0]) / dt if T > 1 else ex / dt
    fy = (ey - X[c, T - 2, 1]) / dt if T > 1 else ey / dt
    cl, ck = math.inf, -1
    for k in range(k0, k1):
        wx, wy = w[k, 0] + vx, w[k, 1] + vy
        for q in range(T):
            t = dt * (q + 1)
            rx = d[k, 0] + wx * t - X[c, q, 0]
            ry = d[k, 1] + wy * t - X[c, q, 1]
            e = math.sqrt(rx * rx + ry * ry) - bound[k]
            if e < cl:
                cl, ck = e, k
        rx = d[k, 0] + wx * H - ex
        ry = d[k, 1] + wy * H - ey
        ux, uy = wx - fx, wy - fy
        uu = ux * ux + uy * uy
        tau = 0.0 if uu < 1e-12 else min(max(-(rx * ux + ry * uy) / uu, 0.0), tail)
        e = math.hypot(rx + ux * tau, ry + uy * tau) - bound[k]
        if e < cl:
            cl, ck = e, k
    cm, ce = math.inf, -1
    for kk in range(o0, o1):
        el = int(oelem[kk])
        pts = [(px + X[c, q, 0], py + X[c, q, 1]) for q in range(T)]
        pts += [(px + ex + fx * (tail * (q + 1) / ntail), py + ey + fy * (tail * (q + 1) / ntail))
                for q in range(ntail)]
        for x, y in pts:
            f = elem_dist(E, el, x, y) - danger
            if f < cm:
                cm, ce = f, el
    return cl, ck, cm, ce


def choose_reference(order, keep, pen, margin, wobs, clear):
    """Reference of choose_manoeuvre on paths flown to their end: ``clear[c]`` is path c's
    (cl, ck, cm, ce) (:func:`path_clearance`)."""
    best, bc, bk, be, cuts = -math.inf, 0, -1, -1, False
    seq = ([keep] if keep >= 0 else []) + [int(c) for c in order]
    seen = set()
    for c in seq:
        if c in seen:
            continue
        seen.add(c)
        cl, ck, cm, ce = clear[c]
        if cl >= margin and cm >= margin:
            return (-1, 0, -1, -1) if c == keep else (c, 0, ck, ce)
        cuts = cuts or cm < margin
        sc = min(cl, margin) - wobs * (margin - min(cm, margin)) - pen[c]
        if sc > best:
            best, bc, bk, be = sc, c, ck, ce
    return bc, 1 if cuts else 0, bk, be


def fly_all(s0, z0, vd, amax, T, X):
    """Every candidate of ``vd`` flown to its end, T periods of ``vessel.fly_step``, into
    X (C, T, 2): the positions relative to the start."""
    W, vc = np.empty((8, 8)), np.zeros(2)
    for c in range(len(vd)):
        vessel.fly_start(s0, z0, W)
        for q in range(T):
            vessel.fly_step(P, G, MINV, vd[c, 0], vd[c, 1], vc, amax, ve.VESSEL_EVADE_STEP_S, W)
            X[c, q] = W[0, 0:2] - s0[0:2]


def test_the_forward_simulation_predicts_what_the_runtime_flies():
    """Every manoeuvre from a straight run at U, forward-simulated at VESSEL_EVADE_STEP_S
    (one RK4 step per period) against the runtime's vessel_step (60 Hz, 4 RK4 steps): the
    paths agree within 0.15 m over the horizon (measured 0.135 m over 4 s)."""
    n0 = math.sqrt(HULL.damp_surge * U / 2.0 / HULL.k_forward)
    s0, z0 = np.array([0.0, 0.0, 0.0, U, 0.0, 0.0, n0, n0]), np.zeros(2)
    vd, pen = ve.manoeuvres(0.0, U, HULL.max_speed_mps)
    assert len(vd) == 1 + (len(ve.VESSEL_EVADE_SPEEDS) + 1) * len(ve.VESSEL_EVADE_COURSES_DEG)
    assert pen.argmin() == 1 and vd[1] == pytest.approx([U, 0.0])
    T = int(round(ve.VESSEL_EVADE_HORIZON_S / ve.VESSEL_EVADE_STEP_S))
    X = np.empty((len(vd), T, 2))
    amax = HULL.max_accel_mps2
    fly_all(s0, z0, vd, amax, T, X)
    dt, sub = 1.0 / 60.0, 4
    every = int(round(ve.VESSEL_EVADE_STEP_S / dt))
    worst = 0.0
    for c in range(len(vd)):
        S, Z = s0[None].copy(), z0[None].copy()
        poses, vel = np.zeros((sub, 1, 4)), np.array([[U, 0.0, 0.0]])
        path = []
        for _ in range(T * every):
            a = (vd[c] - vel[0, :2]) / G[0]
            a *= min(1.0, amax / max(float(np.hypot(*a)), 1e-12))
            vessel.vessel_step(S, Z, P[None], G[None], MINV[None], a[None], np.zeros((1, 2)),
                               np.zeros((1, 2)), dt, sub, poses, vel, np.zeros(2))
            path.append(S[0, :2].copy())
        flown = np.array(path)[every - 1::every]
        worst = max(worst, float(np.hypot(*(flown - X[c]).T).max()))
    assert worst < 0.15
    # the manoeuvres differ: the stop ends within 2.5 m, the straight run near U x horizon
    assert np.hypot(*X[0, -1]) < 2.5 and abs(X[1, -1, 0] - U * ve.VESSEL_EVADE_HORIZON_S) < 0.5


def test_the_tail_rules_out_a_stop_before_an_object_that_keeps_coming():
    """A vessel at rest, an object 10 m ahead coming at 1.5 m/s. Two paths: stay (the stop)
    or move 4 m aside. Over the 3 s horizon both keep the margin, so without the tail the
    cheaper stop wins; with the tail the object's later approach counts and the side move
    wins."""
    T, dt = 30, 0.1
    t = dt * np.arange(1, T + 1)
    X = np.zeros((2, T, 2))
    X[1, :, 1] = 4.0 * (t / t[-1]) ** 2
    d, w, bound = np.array([[10.0, 0.0]]), np.array([[-1.5, 0.0]]), np.array([2.1])
    pen = np.array([0.0, 1e-3])
    E, oel = np.zeros((0, 6)), np.zeros(0, np.int64)
    z = np.zeros(8)
    head = (X, True, z, z[:2], P, G, MINV, np.zeros((2, 2)), z[:2], 1.0, np.arange(2))
    args = (pen, d, w, bound, 0, 1, 0.0, 0.0, 0.0, 0.0, 1.6, oel, 0, 0, E, 0.1, 10.0)
    assert ve.choose_manoeuvre(*head, dt, 0.0, *args, -1)[0] == 0
    assert ve.choose_manoeuvre(*head, dt, ve.VESSEL_EVADE_TAIL_S, *args, -1)[0] == 1
    # a path that keeps both margins leaves the vessel to its controller
    assert ve.choose_manoeuvre(*head, dt, ve.VESSEL_EVADE_TAIL_S, *args, 1)[0] == -1


def test_the_choice_is_the_smallest_change_that_keeps_both_margins():
    """Manoeuvres from a straight run at U with an object ahead coming at it: the chosen one
    is the first in penalty order whose flown path keeps both margins; flown lazily or all
    at once, the choice is the same; with no manoeuvre keeping them, the best clearance."""
    n0 = math.sqrt(HULL.damp_surge * U / 2.0 / HULL.k_forward)
    s0, z0 = np.array([0.0, 0.0, 0.0, U, 0.0, 0.0, n0, n0]), np.zeros(2)
    vd, pen = ve.manoeuvres(0.0, U, HULL.max_speed_mps)
    order = np.argsort(pen, kind="stable")
    T = int(round(ve.VESSEL_EVADE_HORIZON_S / ve.VESSEL_EVADE_STEP_S))
    Xall = np.empty((len(vd), T, 2))
    fly_all(s0, z0, vd, HULL.max_accel_mps2, T, Xall)
    E, oel = np.zeros((0, 6)), np.zeros(0, np.int64)
    for ahead, radius in ((14.0, 0.5), (9.0, 0.5), (6.0, 3.0)):    # [m]
        d, w, bound = np.array([[ahead, 0.0]]), np.array([[-1.5 - U, 0.0]]), np.array([1.6 + radius])
        rest = (ve.VESSEL_EVADE_STEP_S, ve.VESSEL_EVADE_TAIL_S, pen, d, w, bound, 0, 1, U, 0.0,
                0.0, 0.0, 1.6, oel, 0, 0, E, 0.1, 10.0, -1)
        X = np.full_like(Xall, np.nan)
        lazy = ve.choose_manoeuvre(X, False, s0, z0, P, G, MINV, vd, np.zeros(2),
                                   HULL.max_accel_mps2, order, *rest)
        full = ve.choose_manoeuvre(Xall.copy(), True, s0, z0, P, G, MINV, vd, np.zeros(2),
                                   HULL.max_accel_mps2, order, *rest)
        assert lazy == full
        flown = ~np.isnan(X[:, 0, 0])
        part = ~np.isnan(X)
        assert np.array_equal(X[part], Xall[part])      # the same paths, flown lazily
        # every path's clearance
        keeps = []
        for c in range(len(vd)):
            cl = path_clearance(Xall, c, *rest[:2], d, w, bound, 0, 1, U, 0.0, 0.0, 0.0,
                                1.6, oel, 0, 0, E)[0]
            keeps.append(cl >= 0.1)
        first = next((int(c) for c in order if keeps[c]), None)
        assert (first is not None) == (ahead == 14.0)        # measured: 4 flown; none; none
        if first is not None:
            assert lazy[0] == first and lazy[1] == 0
            assert flown.sum() == list(order).index(first) + 1   # the rest not flown
        else:
            assert flown.all()


def test_a_slow_vessel_sprints_clear():
    """A vessel slowed to 0.7 m/s, an object 8 m abeam to starboard and 2 m ahead crossing
    its track northwards at 2.0 m/s. No course at up to 1.5 x its speed keeps the margin
    (the best clearance -0.33 m); at the speed limit straight ahead it does (1.14 m), and
    that is the choice: the manoeuvres span the forward-speed band whatever the current
    speed."""
    us = 0.7
    n0 = math.sqrt(HULL.damp_surge * us / 2.0 / HULL.k_forward)
    s0, z0 = np.array([0.0, 0.0, 0.0, us, 0.0, 0.0, n0, n0]), np.zeros(2)
    vmax, amax = HULL.max_speed_mps, HULL.max_accel_mps2
    vd, pen = ve.manoeuvres(0.0, us, vmax)
    T, dt, tail = int(round(ve.VESSEL_EVADE_HORIZON_S / ve.VESSEL_EVADE_STEP_S)), \
        ve.VESSEL_EVADE_STEP_S, ve.VESSEL_EVADE_TAIL_S
    d, w, bound = np.array([[2.0, -8.0]]), np.array([[-us, 2.0]]), np.array([1.6 + 0.5])
    E, oel = np.zeros((0, 6)), np.zeros(0, np.int64)
    geo = (dt, tail, d, w, bound, 0, 1, us, 0.0, 0.0, 0.0, 1.6, oel, 0, 0, E)
    # every course at the walking-pace floor (0.5 and 1.0 x) and at 1.5 x its speed
    slow = np.array([[u * math.cos(a), u * math.sin(a)]
                     for u in (max(us, ve.VESSEL_EVADE_MIN_SPEED_MPS), 1.5 * us)
                     for a in np.radians(ve.VESSEL_EVADE_COURSES_DEG)])
    Xs = np.empty((len(slow), T, 2))
    fly_all(s0, z0, slow, amax, T, Xs)
    best_slow = max(path_clearance(Xs, c, *geo)[0] for c in range(len(slow)))
    assert best_slow == pytest.approx(-0.33, abs=0.02)
    got = ve.choose_manoeuvre(np.empty((len(vd), T, 2)), False, s0, z0, P, G, MINV, vd,
                              np.zeros(2), amax, np.argsort(pen, kind="stable"), dt, tail,
                              pen, d, w, bound, 0, 1, us, 0.0, 0.0, 0.0, 1.6, oel, 0, 0, E,
                              EVADE_MARGIN_M, 10.0, 1)
    first_full = 1 + len(ve.VESSEL_EVADE_SPEEDS) * len(ve.VESSEL_EVADE_COURSES_DEG)
    assert got == (first_full, 0, 0, -1)
    assert np.hypot(*vd[first_full]) == pytest.approx(vmax) and vd[first_full, 1] == 0.0
    X = np.empty((len(vd), T, 2))
    fly_all(s0, z0, vd, amax, T, X)
    assert path_clearance(X, first_full, *geo)[0] == pytest.approx(1.14, abs=0.02)


def test_the_look_ahead_leaves_a_slow_vessel_a_way_out():
    """A vessel slowed to 0.76 m/s, an object coming head-on at 1.9 m/s that would pass
    1.0 m abeam (danger bound 2.19 m). The trigger fires when the constant-velocity miss
    within the look-ahead comes inside the bound plus the margin. Looking 3 s ahead, it
    fires 10.0 m out and no manoeuvre keeps the margin (best clearance -0.15 m); looking
    VESSEL_EVADE_HORIZON_S = 4 s ahead, it fires 12.7 m out, a course at the speed limit
    clears it by 0.82 m, and the smallest change that keeps the margin is chosen."""
    us, lat, bound = 0.76, 1.0, 2.19
    n0 = math.sqrt(HULL.damp_surge * us / 2.0 / HULL.k_forward)
    s0, z0 = np.array([0.0, 0.0, 0.0, us, 0.0, 0.0, n0, n0]), np.zeros(2)
    vmax, amax = HULL.max_speed_mps, HULL.max_accel_mps2
    vd, pen = ve.manoeuvres(0.0, us, vmax)
    dt, tail = ve.VESSEL_EVADE_STEP_S, ve.VESSEL_EVADE_TAIL_S
    E, oel = np.zeros((0, 6)), np.zeros(0, np.int64)
    w, b = np.array([[-1.9 - us, 0.0]]), np.array([bound])
    fire = math.sqrt((bound + EVADE_MARGIN_M) ** 2 - lat * lat)   # the miss at the trigger
    best = {}
    for H in (3.0, ve.VESSEL_EVADE_HORIZON_S):
        T = int(round(H / dt))
        d = np.array([[fire - w[0, 0] * H, lat]])
        X = np.empty((len(vd), T, 2))
        fly_all(s0, z0, vd, amax, T, X)
        cl = [path_clearance(X, c, dt, tail, d, w, b, 0, 1, us, 0.0, 0.0, 0.0, 1.6, oel, 0, 0,
                             E)[0] for c in range(len(vd))]
        best[H] = (float(d[0, 0]), max(cl))
        if H == ve.VESSEL_EVADE_HORIZON_S:
            got = ve.choose_manoeuvre(np.empty((len(vd), T, 2)), False, s0, z0, P, G, MINV, vd,
                                      np.zeros(2), amax, np.argsort(pen, kind="stable"), dt,
                                      tail, pen, d, w, b, 0, 1, us, 0.0, 0.0, 0.0, 1.6, oel, 0,
                                      0, E, EVADE_MARGIN_M, 10.0, 1)
            c = got[0]
            assert c >= 0 and cl[c] >= EVADE_MARGIN_M        # the smallest change that does
            assert cl.index(max(cl)) >= 1 + len(ve.VESSEL_EVADE_SPEEDS) * len(
                ve.VESSEL_EVADE_COURSES_DEG)                 # the best is at the limit
    assert ve.VESSEL_EVADE_HORIZON_S == 4.0
    assert best[3.0][0] == pytest.approx(10.04, abs=0.01) and best[3.0][1] < EVADE_MARGIN_M
    assert best[3.0][1] == pytest.approx(-0.15, abs=0.02)
    assert best[4.0][0] == pytest.approx(12.70, abs=0.01)
    assert best[4.0][1] == pytest.approx(0.82, abs=0.02)


def test_giving_up_paths_part_way_leaves_every_choice_as_flying_them_all():
    """2,000 random situations (1-3 objects coming from anywhere, 0-2 map elements near,
    the vessel evading or not): choose_manoeuvre, which gives up a path once it cannot
    beat the best so far, returns the same four results, bit for bit, as the reference
    that flies every path to its end (measured: in 628 of them no path keeps both margins,
    the case where paths are given up part-way)."""
    rng = np.random.default_rng(7)
    T, dt, tail = int(round(ve.VESSEL_EVADE_HORIZON_S / ve.VESSEL_EVADE_STEP_S)), \
        ve.VESSEL_EVADE_STEP_S, ve.VESSEL_EVADE_TAIL_S
    margin, wobs, danger = EVADE_MARGIN_M, float(EVADE_OBSTACLE_WEIGHT), 1.6
    amax = HULL.max_accel_mps2
    blocked_all = 0
    for _ in range(2000):
        sp = float(rng.uniform(0.0, 2.5))
        yaw = float(rng.uniform(-math.pi, math.pi))
        n0 = math.sqrt(HULL.damp_surge * sp / 2.0 / HULL.k_forward)
        s0 = np.array([0.0, 0.0, yaw, sp, rng.normal(0, 0.1), rng.normal(0, 0.05), n0, n0])
        z0 = rng.normal(0.0, 0.1, 2)
        vx, vy = sp * math.cos(yaw), sp * math.sin(yaw)
        vd, pen = ve.manoeuvres(yaw, sp, HULL.max_speed_mps)
        order = np.argsort(pen, kind="stable")
        K = int(rng.integers(1, 4))
        d = rng.uniform(-12.0, 12.0, (K, 2))
        w = rng.uniform(-3.0, 3.0, (K, 2)) - np.array([vx, vy])
        bound = rng.uniform(1.8, 3.5, K)
        px, py = rng.uniform(-5.0, 5.0, 2)
        ne = int(rng.integers(0, 3))
        E = np.zeros((max(ne, 1), 6))
        for e in range(ne):
            if rng.random() < 0.5:                       # a circle
                E[e] = [0.0, px + rng.uniform(-8, 8), py + rng.uniform(-8, 8),
                        rng.uniform(0.5, 3.0), 0.0, 0.0]
            else:                                        # an edge
                a = np.array([px, py]) + rng.uniform(-8, 8, 2)
                ev = rng.uniform(-8, 8, 2)
                E[e] = [1.0, a[0], a[1], ev[0], ev[1], float(ev @ ev)]
        oelem = np.arange(ne, dtype=np.int64)
        keep = int(rng.choice([-1, 1]))
        X = np.empty((len(vd), T, 2))
        got = ve.choose_manoeuvre(X, False, s0, z0, P, G, MINV, vd, np.zeros(2), amax, order,
                                  dt, tail, pen, d, w, bound, 0, K, vx, vy, px, py, danger,
                                  oelem, 0, ne, E, margin, wobs, keep)
        Xall = np.empty((len(vd), T, 2))
        fly_all(s0, z0, vd, amax, T, Xall)
        clear = [path_clearance(Xall, c, dt, tail, d, w, bound, 0, K, vx, vy, px, py, danger,
                                oelem, 0, ne, E) for c in range(len(vd))]
        ref = choose_reference(order, keep, pen, margin, wobs, clear)
        assert tuple(int(g) for g in got) == ref
        blocked_all += all(min(cl[0::2]) < margin for cl in clear)
    assert blocked_all > 500                    # the case that gives paths up is common here


def test_all_threatened_vessels_in_one_call_choose_as_each_alone():
    """evade_vessels over three vessels (one evading already, one near an island edge)
    returns per vessel what choose_manoeuvre and guidance_command return for it alone,
    bit for bit, with the choices measured below."""
    n0 = math.sqrt(HULL.damp_surge * U / 2.0 / HULL.k_forward)
    S = np.array([[0.0, 0.0, 0.0, U, 0.0, 0.0, n0, n0],
                  [0.0, 8.0, 0.3, 1.2, 0.1, 0.02, n0, n0],
                  [7.0, -4.0, 0.2, 1.5, 0.0, 0.0, n0, n0]])
    Z = np.array([[0.0, 0.0], [0.1, -0.2], [0.0, 0.0]])
    p, yaw = S[:, :2].copy(), S[:, 2]
    v = np.stack([S[:, 3] * np.cos(yaw) - S[:, 4] * np.sin(yaw),
                  S[:, 3] * np.sin(yaw) + S[:, 4] * np.cos(yaw)], axis=1)
    Pn, Gn, Mn = (np.repeat(a[None], 3, axis=0) for a in (P, G, MINV))
    water = np.array([[0.0, 0.0], [0.2, 0.1], [0.0, 0.0]])
    amax, vmax = np.full(3, HULL.max_accel_mps2), np.full(3, HULL.max_speed_mps)
    danger, was = np.full(3, 1.6), np.array([False, True, False])
    # vessel 0: an object ahead coming at it; 1: one abeam; 2: none, heading for the island
    d = np.array([[9.0, 0.5], [0.0, -4.0]])
    w = np.array([[-1.5 - U, 0.0], [0.3, 1.0]])
    bound, starts = np.array([2.1, 2.1]), np.array([0, 1, 2, 2])
    E = np.array([[1.0, 10.0, -6.0, 0.0, 12.0, 144.0]])      # an island edge at x = 10
    oelem, ostarts = np.array([0], np.int64), np.array([0, 0, 0, 1])
    T, dt, tail = int(round(ve.VESSEL_EVADE_HORIZON_S / ve.VESSEL_EVADE_STEP_S)), \
        ve.VESSEL_EVADE_STEP_S, ve.VESSEL_EVADE_TAIL_S
    out = [np.full(3, -9, np.int64) for _ in range(4)]
    cmd = np.full((3, 2), np.nan)
    veh = np.arange(3, dtype=np.int64)
    course = np.array([math.atan2(v[i, 1], v[i, 0]) if math.hypot(*v[i]) > 0.3 else yaw[i]
                       for i in range(3)])
    speed = np.array([math.hypot(*v[i]) for i in range(3)])
    ve.evade_vessels(veh, veh, course, speed, p, v, S, Z, Pn, Gn, Mn, water, amax, vmax, danger,
                     was, d, w, bound, starts, oelem, ostarts, E, T, dt, tail, 0.1, 10.0,
                     np.ones(3, bool), np.zeros((3, 2)), *out, cmd)
    for i in range(3):
        vd, pen = ve.manoeuvres(course[i], speed[i], vmax[i])
        alone = ve.choose_manoeuvre(
            np.empty((len(vd), T, 2)), False, S[i], Z[i], P, G, MINV, vd, water[i], amax[i],
            np.argsort(pen, kind="stable"), dt, tail, pen, d, w, bound, starts[i],
            starts[i + 1], v[i, 0], v[i, 1], p[i, 0], p[i, 1], 1.6, oelem, ostarts[i],
            ostarts[i + 1], E, 0.1, 10.0, -1 if was[i] else 1)
        assert tuple(int(o[i]) for o in out) == alone
        c = alone[0]
        if c >= 0:
            assert tuple(cmd[i]) == vessel.guidance_command(vd[c, 0], vd[c, 1], v[i, 0],
                                                            v[i, 1], G[0], amax[i])
        else:
            assert np.isnan(cmd[i]).all()
    # the measured choices: vessel 0 takes -45 degrees at its speed (candidate 5) against
    # pair 0; 1 sprints ahead at the speed limit (candidate 23) clear of pair 1; 2 stops
    # short of the edge, blocked by element 0
    assert [list(o) for o in out] == [[5, 23, 0], [0, 0, 1], [0, 1, -1], [-1, -1, 0]]


def test_a_vessel_fleet_evades_with_manoeuvres_it_can_fly(tmp_path):
    """Three Otters abreast; a UO crosses the route at 2.5 m/s from the left, aimed between
    the slots. The vessels evade with forward-simulated manoeuvres: no danger entry and no
    collision (measured: 1 evasion, closest UO gap 1.64 m; the point vehicles' evasion on
    the same vessels enters a danger area once)."""
    m, sch = line_mission(n=3, duration=70.0)
    uo = UOSpec(id=101, t_spawn=0.0, radius=0.5, position=(45.0, 55.0), velocity=(0.0, -2.5))
    m = replace(m, uos=(uo,), avoidance="predictive")
    s = runtime.run(m, sch, out_dir=tmp_path / "cross", plots=False)
    assert s.collisions == 0 and s.danger_violations == 0
    assert s.details["evasions"] >= 1
    assert s.min_vehicle_uo_gap_m > 0.5


def test_a_held_manoeuvre_is_flown_until_the_next_choice():
    """One Otter at U heading east, an object 14 m ahead coming at 1.5 m/s, 0.5 m off its
    line. Under a ManoeuvreHold the vessel chooses when its threat starts, keeps the chosen
    desired ground velocity (the command asks for it) until VESSEL_EVADE_DECIDE_S later,
    chooses again then, and chooses at once when a second object threatens it."""
    from executor.vehicles.model import VesselFleet, VesselModel

    n0 = math.sqrt(HULL.damp_surge * U / 2.0 / HULL.k_forward)
    fleet = VesselFleet([0], [VesselModel(HULL, HULL.max_speed_mps, HULL.max_accel_mps2)],
                        np.zeros((1, 2)), np.zeros(1), np.zeros((1, 2)), 1.0 / 60.0, 4)
    fleet.S[0] = [0.0, 0.0, 0.0, U, 0.0, 0.0, n0, n0]
    p, v = np.zeros((1, 2)), np.array([[U, 0.0]])
    danger, vmax = np.full(1, 1.6), np.full(1, HULL.max_speed_mps)
    ctrl, cap = np.ones(1, bool), np.full(1, np.inf)
    one = (np.array([[14.0, 0.5]]), np.array([[-1.5, 0.0]]), np.full(1, 0.5),
           np.full(1, -1, np.int64))
    two = (np.array([[14.0, 0.5], [4.0, -9.0]]), np.array([[-1.5, 0.0], [0.0, 2.0]]),
           np.full(2, 0.5), np.full(2, -1, np.int64))
    hold = ve.ManoeuvreHold(1)

    def call(t, was, objs, ids):
        out = np.full((1, 2), np.nan)
        ve.evade(out, None, fleet, p, v, ctrl, danger, vmax, *objs, cap, np.array([was]),
                 None, hold, t, np.array(ids))
        return out[0]

    a0 = call(0.0, False, one, [7])
    assert hold.decisions == 1 and not np.isnan(a0).any()
    vd = hold.vd[0].copy()
    assert np.hypot(*(vd - [U, 0.0])) > 0.1                    # it changes course or speed
    assert hold.due[0] == pytest.approx(ve.VESSEL_EVADE_DECIDE_S)
    # held: the command of the same desired velocity, from the vessel's velocity now
    v[0] = [U - 0.1, 0.05]
    a1 = call(0.1, True, one, [7])
    assert hold.decisions == 1
    assert tuple(a1) == vessel.guidance_command(vd[0], vd[1], v[0, 0], v[0, 1], G[0],
                                                HULL.max_accel_mps2)
    # a second object threatens it: it chooses at once
    call(0.15, True, two, [7, 8])
    assert hold.decisions == 2 and hold.threats[0] == frozenset({7, 8})
    assert hold.due[0] == pytest.approx(0.15 + ve.VESSEL_EVADE_DECIDE_S)
    # the first object alone again: a subset of the threats it chose against, held
    call(0.2, True, one, [7])
    assert hold.decisions == 2
    # the period is up: it chooses again
    call(0.35, True, one, [7])
    assert hold.decisions == 3
    # without a hold every call chooses: as a vessel with nothing held yet does
    out = np.full((1, 2), np.nan)
    ve.evade(out, None, fleet, p, v, ctrl, danger, vmax, *one, cap, np.array([True]), None)
    fresh = ve.ManoeuvreHold(1)
    ref = np.full((1, 2), np.nan)
    ve.evade(ref, None, fleet, p, v, ctrl, danger, vmax, *one, cap, np.array([True]), None,
             fresh, 0.4, np.array([7]))
    assert fresh.decisions == 1 and not np.isnan(out).any() and tuple(out[0]) == tuple(ref[0])
