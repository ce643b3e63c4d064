"""The last-resort evasion of vessels: manoeuvres the hull can fly, forward-simulated.

A vessel cannot accelerate sideways, turns at a limited rate and brakes worse than it
accelerates, so the point vehicles' evasion (executor/level2/evasion.py: constant
accelerations in any direction over 1 s) neither predicts what it will do nor acts early
enough. For a vessel under its controller:

* **Trigger.** The evasion's trigger (``evasion_threats``, the map's ``obstacle_threats``)
  over ``VESSEL_EVADE_HORIZON_S``: an object closing in predicted, at constant
  velocities, within ``danger_radius_i + radius_j + EVADE_MARGIN_M`` (the map within
  ``danger_radius_i + EVADE_MAP_TRIGGER_M``), with the hold band while it evades.
* **Manoeuvres.** A stop, and courses ``VESSEL_EVADE_COURSES_DEG`` off the current course
  over ground (the heading below walking speed) at ``VESSEL_EVADE_SPEEDS`` x the current
  speed (at least ``VESSEL_EVADE_MIN_SPEED_MPS``, at most the speed limit) and at the speed
  limit: each a desired ground velocity held over the horizon. The speeds span the
  forward-speed band whatever the current speed, so a vessel slowed down by its formation
  can still sprint clear.
* **Forward simulation.** Each manoeuvre is flown from the vessel's state by the model and
  its autopilot (executor/vehicles/vessel.py ``fly_step``: the guidance's command
  (v_d - v) / lead, limited to max_accel, one RK4 step every ``VESSEL_EVADE_STEP_S``), in
  the water it is in.
* **Choice** (:func:`choose_manoeuvre`). A path's clearance is the smallest to every
  object in reach (constant velocities) and to the map over the path, and over
  ``VESSEL_EVADE_TAIL_S`` more with the vessel at the path's final velocity. The
  manoeuvres are taken from the smallest change of course and speed up, and the first
  whose path keeps both margins is chosen (the others are not flown). When none does, the
  best clearance is, clipped at the margin, the map's shortfall weighted
  ``EVADE_OBSTACLE_WEIGHT``, ties to the smallest change; a path that can no longer beat
  the best so far is given up part-way (:func:`_score_path`), which leaves the choice as
  flying every path to its end would. The chosen manoeuvre's desired
  velocity is commanded as (v_d - v) / lead, which the autopilot turns back into v_d.
* **Hold** (:class:`ManoeuvreHold`). A vessel keeps its chosen desired velocity for
  ``VESSEL_EVADE_DECIDE_S`` and then chooses again from where it is, as long as the threat
  lasts; it chooses at once when an object threatens it that did not when it chose.
* **Left alone.** A vessel not yet evading whose course and speed as they are (the
  straight manoeuvre, flown) keep both margins stays under its controller, as a point
  vehicle whose current acceleration keeps them does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from executor.level2.obstacle_kernels import elem_dist
from executor.vehicles.vessel import fly_start, fly_step, guidance_command

#: Look-ahead of a vessel's trigger and manoeuvres [s]: the Otter stops from 2.06 m/s in
#: 2.0 m and turns 30 degrees in about 3 s, and a vessel slowed by its formation needs the
#: fourth second to get out of a head-on object's way (tests/vehicles/test_vessel_evasion.py,
#: "the look-ahead leaves a slow vessel a way out").
VESSEL_EVADE_HORIZON_S = 4.0
#: The forward simulation's period [s] (same test: the flown path within 0.15 m of the
#: predicted one over the horizon).
VESSEL_EVADE_STEP_S = 0.2
#: After the horizon, a manoeuvre is scored this much longer [s] with the vessel at its
#: final velocity: a stop before an object that keeps coming is not safe (same test).
VESSEL_EVADE_TAIL_S = 5.0
#: Course changes [deg] and speeds (fractions of the current speed) of the manoeuvres,
#: beside a stop; each course is also flown at the speed limit (same test, and "a slow
#: vessel sprints clear").
VESSEL_EVADE_COURSES_DEG = (0.0, 20.0, -20.0, 45.0, -45.0, 70.0, -70.0, 90.0, -90.0,
                            135.0, -135.0)
VESSEL_EVADE_SPEEDS = (1.0, 0.5)
#: A manoeuvre's speed is at least this [m/s] (a vessel at rest turns away at walking pace).
VESSEL_EVADE_MIN_SPEED_MPS = 0.7
#: A vessel under way in its manoeuvre chooses again after this long [s], and at once when
#: a new object threatens it: the period of the forward simulation, so that between two
#: choices it flies the path the first scored (bench/level2_bench.py --model otter, the
#: vessel evasion's cost; tests/vehicles/test_vessel_evasion.py, "a held manoeuvre").
VESSEL_EVADE_DECIDE_S = 0.2


_COURSES_RAD = tuple(math.radians(c) for c in VESSEL_EVADE_COURSES_DEG)


@njit(cache=True)
def manoeuvres(course: float, speed: float, vmax: float) -> tuple[np.ndarray, np.ndarray]:
    """The desired ground velocities of the manoeuvres and their change penalties.

    Parameters
    ----------
    course : the current course [rad]. speed : the current speed [m/s]. vmax : the speed
    limit [m/s].

    Returns
    -------
    vd (C, 2) [m/s], pen (C,): a stop first, then each course x speed (the
    ``VESSEL_EVADE_SPEEDS`` fractions, then ``vmax``);
    pen = 1e-3 (|course change| / pi + |speed change| / vmax).
    """
    C = 1 + (len(VESSEL_EVADE_SPEEDS) + 1) * len(_COURSES_RAD)
    vd, pen = np.zeros((C, 2)), np.empty(C)
    pen[0] = 1e-3 * speed / max(vmax, 1e-9)
    c = 1
    levels = len(VESSEL_EVADE_SPEEDS)
    for lv in range(levels + 1):
        if lv < levels:
            u = min(max(VESSEL_EVADE_SPEEDS[lv] * speed, VESSEL_EVADE_MIN_SPEED_MPS), vmax)
        else:
            u = vmax
        for dc in _COURSES_RAD:
            a = course + dc
            vd[c, 0] = u * math.cos(a)
            vd[c, 1] = u * math.sin(a)
            pen[c] = 1e-3 * (abs(dc) / math.pi + abs(u - speed) / max(vmax, 1e-9))
            c += 1
    return vd, pen


@njit(cache=True)
def _score_path(X, c, flown, s0, z0, P, G, Minv, vdx, vdy, vc, amax, dt, tail, d, w, bound,
                k0, k1, vx, vy, px, py, danger, oelem, o0, o1, E, margin, wobs, pen, best,
                map_known, W, omin, emin):
    """Path ``c`` of ``X``, flown period by period (executor/vehicles/vessel.py
    ``fly_step``; unless ``flown``) and scored as it goes: its smallest clearance to the
    objects k0:k1 and to the map elements o0:o1 over its T periods and ``tail`` seconds
    more at its final velocity (:func:`choose_manoeuvre`).

    The path is given up (``pruned``) as soon as it can neither keep both margins nor
    score above ``best``: its clearances only fall as it goes on, so its score is at most
    min(cl, margin) - wobs (margin - min(cm, margin)) - pen with the clearances so far.
    Over the map it is given up only when the map already cuts into its margin or
    ``map_known`` (no elements, or some path's margin already cut), so that whether the
    map cuts into any path's margin is known as when every path is flown to its end.
    ``omin``, ``emin`` are scratch of at least k1 - k0 and o1 - o0.

    Returns
    -------
    (pruned, cl, ck, cm, ce): the clearance to the objects [m] and the closest pair (-1:
    none), to the map [m] and the closest element (-1: none); when pruned, cl and cm are
    those so far and ck, ce are -1.
    """
    T = X.shape[1]
    no, ne = k1 - k0, o1 - o0
    for j in range(no):
        omin[j] = np.inf
    for j in range(ne):
        emin[j] = np.inf
    cl, cm = np.inf, np.inf
    if not flown:
        fly_start(s0, z0, W)
    for q in range(T):
        if not flown:
            fly_step(P, G, Minv, vdx, vdy, vc, amax, dt, W)
            X[c, q, 0] = W[0, 0] - s0[0]
            X[c, q, 1] = W[0, 1] - s0[1]
        t = dt * (q + 1)
        for k in range(k0, k1):
            wx, wy = w[k, 0] + vx, w[k, 1] + vy
            rx = d[k, 0] + wx * t - X[c, q, 0]
            ry = d[k, 1] + wy * t - X[c, q, 1]
            e = math.sqrt(rx * rx + ry * ry) - bound[k]
            if e < omin[k - k0]:
                omin[k - k0] = e
            if e < cl:
                cl = e
        for kk in range(o0, o1):
            f = elem_dist(E, oelem[kk], px + X[c, q, 0], py + X[c, q, 1]) - danger
            if f < emin[kk - o0]:
                emin[kk - o0] = f
            if f < cm:
                cm = f
        if cm < margin or (map_known and cl < margin):
            if min(cl, margin) - wobs * (margin - min(cm, margin)) - pen <= best:
                return True, cl, -1, cm, -1
    # the tail: closest approach at constant velocities over (H, H + tail]
    H = dt * T
    ntail = max(1, int(math.ceil(tail / (5.0 * dt))))
    ex, ey = X[c, T - 1, 0], X[c, T - 1, 1]
    fx = (ex - X[c, T - 2, 0]) / dt if T > 1 else ex / dt
    fy = (ey - X[c, T - 2, 1]) / dt if T > 1 else ey / dt
    for k in range(k0, k1):
        wx, wy = w[k, 0] + vx, w[k, 1] + vy
        rx = d[k, 0] + wx * H - ex
        ry = d[k, 1] + wy * H - ey
        ux, uy = wx - fx, wy - fy
        uu = ux * ux + uy * uy
        tau = 0.0 if uu < 1e-12 else min(max(-(rx * ux + ry * uy) / uu, 0.0), tail)
        e = math.hypot(rx + ux * tau, ry + uy * tau) - bound[k]
        if e < omin[k - k0]:
            omin[k - k0] = e
    for kk in range(o0, o1):
        el = oelem[kk]
        for q in range(ntail):
            t = tail * (q + 1) / ntail
            f = elem_dist(E, el, px + ex + fx * t, py + ey + fy * t) - danger
            if f < emin[kk - o0]:
                emin[kk - o0] = f
    # the closest: the first object (element) in order with the smallest clearance
    cl, ck = np.inf, -1
    for j in range(no):
        if omin[j] < cl:
            cl, ck = omin[j], k0 + j
    cm, ce = np.inf, -1
    for j in range(ne):
        if emin[j] < cm:
            cm, ce = emin[j], oelem[o0 + j]
    return False, cl, ck, cm, ce


@njit(cache=True)
def choose_manoeuvre(X: np.ndarray, flown: bool, s0: np.ndarray, z0: np.ndarray, P: np.ndarray,
                     G: np.ndarray, Minv: np.ndarray, vd: np.ndarray, vc: np.ndarray,
                     amax: float, order: np.ndarray, dt: float, tail: float, pen: np.ndarray,
                     d: np.ndarray, w: np.ndarray, bound: np.ndarray, k0: int, k1: int,
                     vx: float, vy: float, px: float, py: float, danger: float,
                     oelem: np.ndarray, o0: int, o1: int, E: np.ndarray, margin: float,
                     wobs: float, keep: int) -> tuple[int, int, int, int]:
    """The manoeuvre of one vessel: the smallest change of course and speed whose path keeps
    both margins, or else the path with the best clearance.

    The candidates are taken in ``order`` (by change penalty, smallest first), each flown
    forward (executor/vehicles/vessel.py ``fly_step``) when it is reached, and scored over
    its T periods and then over ``tail`` seconds more with the vessel at its final velocity
    (the objects at theirs): a stop in front of an object that keeps coming is not safe
    because the horizon ends first. The first that keeps both the objects' and the map's
    margin is chosen, and the rest are not flown. When none does, the best score
    min(clearance, margin) - wobs x (the map's shortfall) - penalty is chosen; a path is
    given up part-way once it can no longer beat the best so far (:func:`_score_path`),
    which leaves the choice as it is when every path is flown to its end.

    Parameters
    ----------
    X : (C, T, 2) positions relative to the vessel's [m] after each of T periods of ``dt``:
    output (a path given up part-way is filled up to there), or the paths themselves when
    ``flown``. s0, z0, P, G, Minv, vc, amax : the vessel's state, integrators, records,
    water and command limit (``fly_step``; unused when ``flown``). vd : (C, 2) the
    candidates' desired ground velocities [m/s]. order : (C,) int64, the order to take them
    in. tail : [s]. pen : (C,) change penalties. d, w, bound : the pairs' offsets p_j - p_i
    [m], relative velocities v_j - v_i [m/s] and danger bounds [m]; this vessel's are
    k0:k1. vx, vy : its velocity [m/s]; px, py : its position [m]; danger : its danger
    radius [m]. oelem : map element rows, this vessel's o0:o1, of ``E``
    (executor/level2/obstacle_kernels.py). margin : the clearance kept [m]. wobs : the map
    shortfall's weight. keep : a candidate that, when it keeps both margins, leaves the
    vessel to its controller (-1: none); it is taken first.

    Returns
    -------
    (chosen candidate, or -1 when ``keep`` keeps both margins; blocked: 1 when no candidate
    keeps both margins and the map cuts into some path's; the chosen path's closest pair or
    -1; its closest element or -1).
    """
    C = X.shape[0]
    W = np.empty((8, 8))
    omin, emin = np.empty(max(k1 - k0, 1)), np.empty(max(o1 - o0, 1))
    done = np.zeros(C, np.bool_)
    best, bc, bk, be = -np.inf, 0, -1, -1
    map_cuts = False
    for q in range(C + (1 if keep >= 0 else 0)):
        c = keep if (keep >= 0 and q == 0) else order[q - 1 if keep >= 0 else q]
        if done[c]:
            continue
        done[c] = True
        known = map_cuts or o1 == o0
        pruned, cl, ck, cm, ce = _score_path(
            X, c, flown, s0, z0, P, G, Minv, vd[c, 0], vd[c, 1], vc, amax, dt, tail, d, w,
            bound, k0, k1, vx, vy, px, py, danger, oelem, o0, o1, E, margin, wobs, pen[c],
            best, known, W, omin, emin)
        if cm < margin:
            map_cuts = True
        if pruned:
            continue
        if cl >= margin and cm >= margin:
            if c == keep:
                return -1, 0, -1, -1
            return c, 0, ck, ce
        sc = min(cl, margin) - wobs * (margin - min(cm, margin)) - pen[c]
        if sc > best:
            best, bc, bk, be = sc, c, ck, ce
    return bc, 1 if map_cuts else 0, bk, be


@njit(cache=True)
def evade_vessels(veh: np.ndarray, kv: np.ndarray, course: np.ndarray, speed: np.ndarray,
                  p: np.ndarray, v: np.ndarray, S: np.ndarray, Z: np.ndarray, P: np.ndarray,
                  G: np.ndarray, Minv: np.ndarray, water: np.ndarray, amax: np.ndarray,
                  max_speed: np.ndarray, danger: np.ndarray, was: np.ndarray, d: np.ndarray,
                  w: np.ndarray, bound: np.ndarray, starts: np.ndarray, oelem: np.ndarray,
                  ostarts: np.ndarray, E: np.ndarray, T: int, dt: float, tail: float,
                  margin: float, wobs: float, decide: np.ndarray, vdq: np.ndarray,
                  chosen: np.ndarray, blocked: np.ndarray, pair: np.ndarray,
                  elem: np.ndarray, cmd: np.ndarray) -> None:
    """The manoeuvres of all threatened vessels in one call: per vessel its
    :func:`manoeuvres`, taken in penalty order by :func:`choose_manoeuvre`, and the chosen
    one's command.

    Parameters
    ----------
    veh : (Q,) int64, the threatened vehicles' rows; kv : (Q,) int64, their rows of the
    vessel records S, Z (states, integrators), P, G, Minv, water, amax (the fleet's).
    course, speed : (Q,) the current course [rad] and speed [m/s] the manoeuvres start from.
    p, v : (N, 2) vehicle positions [m], velocities [m/s]. max_speed, danger : (N,) [m/s],
    [m]. was : (N,) evading at the last step. d, w, bound, starts : the threatened pairs
    (vessel q's are starts[q]:starts[q + 1]). oelem, ostarts, E : the map elements (vessel
    q's rows ostarts[q]:ostarts[q + 1] of oelem). T : periods of ``dt`` [s] over the
    horizon; tail [s]; margin [m]; wobs : as for :func:`choose_manoeuvre`.
    decide : (Q,) bool, the vessels that choose now; the others keep the desired velocity
    of their last choice. vdq : (Q, 2) the desired ground velocity [m/s]: read for the
    vessels that keep theirs, written for those that choose (rows with chosen -1
    untouched).
    chosen, blocked, pair, elem : (Q,) int64 outputs, :func:`choose_manoeuvre`'s four
    results per vessel that chooses (chosen -1: its course as it is keeps the margins);
    -2, 0, -1, -1 for one that keeps its desired velocity. cmd : (Q, 2) output, the
    command [m/s^2] of the desired velocity (:func:`guidance_command`; rows with chosen -1
    untouched).

    Returns
    -------
    None.
    """
    for q in range(len(veh)):
        i, k = veh[q], kv[q]
        if not decide[q]:
            chosen[q], blocked[q], pair[q], elem[q] = -2, 0, -1, -1
            ax, ay = guidance_command(vdq[q, 0], vdq[q, 1], v[i, 0], v[i, 1], G[k, 0], amax[k])
            cmd[q, 0] = ax
            cmd[q, 1] = ay
            continue
        vd, pen = manoeuvres(course[q], speed[q], max_speed[i])
        order = np.argsort(pen, kind="mergesort")            # stable: ties by index
        X = np.empty((len(vd), T, 2))
        keep = -1 if was[i] else 1          # the straight run, taken first when not evading
        c, b, kp, el = choose_manoeuvre(
            X, False, S[k], Z[k], P[k], G[k], Minv[k], vd, water[k], amax[k], order, dt,
            tail, pen, d, w, bound, starts[q], starts[q + 1], v[i, 0], v[i, 1], p[i, 0],
            p[i, 1], danger[i], oelem, ostarts[q], ostarts[q + 1], E, margin, wobs, keep)
        chosen[q], blocked[q], pair[q], elem[q] = c, b, kp, el
        if c >= 0:
            vdq[q, 0] = vd[c, 0]
            vdq[q, 1] = vd[c, 1]
            ax, ay = guidance_command(vd[c, 0], vd[c, 1], v[i, 0], v[i, 1], G[k, 0], amax[k])
            cmd[q, 0] = ax
            cmd[q, 1] = ay


class ManoeuvreHold:
    """What each vessel chose at its last decision: the desired ground velocity it keeps
    until the next one (:func:`evade`).

    Parameters
    ----------
    n : int, the fleet's rows.

    Attributes
    ----------
    vd : (n, 2) the desired ground velocity [m/s]. due : (n,) the time of the next
    decision [s]. threats : the ids of the objects that threatened each vessel when it
    chose. decisions : int, the choices made (each vessel each time it chooses).
    """

    def __init__(self, n: int) -> None:
        self.vd = np.zeros((n, 2))
        self.due = np.full(n, -np.inf)
        self.threats: list[frozenset] = [frozenset()] * n
        self.decisions = 0


def evade(out: np.ndarray, info: np.ndarray | None, vessels, p: np.ndarray, v: np.ndarray,
          vctrl: np.ndarray, danger: np.ndarray, max_speed: np.ndarray, p_obj: np.ndarray,
          v_obj: np.ndarray, orad: np.ndarray, ov: np.ndarray, cap: np.ndarray,
          was: np.ndarray, obstacles: tuple | None, hold: ManoeuvreHold | None = None,
          t: float = 0.0, obj_ids: np.ndarray | None = None) -> None:
    """Fill ``out`` rows of the threatened vessels among ``vctrl`` with their evasive
    commands [m/s^2] (the others untouched), and their ``info`` rows as
    executor/level2/evasion.py ``evasion_accel`` does.

    A vessel chooses its manoeuvre when its threat starts, every
    ``VESSEL_EVADE_DECIDE_S`` while it lasts, and at once when an object threatens it that
    did not when it last chose; in between it keeps the desired ground velocity it chose
    (``hold``), so that it flies the path its choice scored. Without ``hold`` every
    threatened vessel chooses at every call. ``info`` rows are written when a vessel
    chooses.

    Parameters
    ----------
    out : (N, 2) float, output. info : (N, 3) int64 or None. vessels :
    executor.vehicles.model.VesselFleet. p, v : (N, 2) vehicle positions [m], velocities
    [m/s]. vctrl : (N,) bool, the controlled vessels. danger, max_speed : (N,). p_obj,
    v_obj, orad, ov, cap, was : as for ``evasion_accel`` (float64 / int64 arrays). obstacles :
    (ObstacleField, near) or None. hold : ManoeuvreHold or None (read and updated).
    t : the time [s]. obj_ids : (M,) the objects' ids (default: their rows).
    """
    from executor.level2 import evasion as ev
    from executor.level2 import kernels as k

    n = len(p)
    H = VESSEL_EVADE_HORIZON_S
    near = obstacles[1] if obstacles is not None else None
    extra = np.zeros(n, bool)
    odmin_all = None
    if near is not None:
        assert obstacles is not None
        odmin_all, othr = ev._map_threats(p, v, vctrl, danger, was, near, obstacles[0], H)
        extra = othr
    amax_rows = np.zeros(n)
    amax_rows[vessels.rows] = vessels.max_accel
    consts = (float(H), ev.EVADE_MARGIN_M, ev.EVADE_HOLD_M, k.BRUTE_MAX_PAIRS)
    if not extra.any() and (not len(p_obj) or not k._evasion_any_threat(
            p, v, vctrl, danger, amax_rows, p_obj, v_obj, orad, ov, cap, was, *consts)):
        return
    _, j, veh, starts, d, w, bound, dmin, pidx = k.evasion_threats(
        p, v, vctrl, danger, amax_rows, p_obj, v_obj, orad, ov, cap, was, extra, *consts)
    if extra.any():
        veh, starts = ev._with_map_only(veh, starts, extra)
    if not len(veh):
        return
    ostarts, oelem, _, E = ev._map_elements(veh, near, odmin_all, obstacles)
    kv_of = {int(r): q for q, r in enumerate(vessels.rows.tolist())}
    rows = veh.tolist()
    kv = np.array([kv_of[i] for i in rows], np.int64)
    course, speed = np.empty(len(rows)), np.empty(len(rows))
    for q, i in enumerate(rows):
        sp = math.hypot(v[i, 0], v[i, 1])
        speed[q] = sp
        course[q] = math.atan2(v[i, 1], v[i, 0]) if sp > 0.3 else float(vessels.S[kv[q], 2])
    Q = len(rows)
    decide = np.ones(Q, bool)
    vdq = np.zeros((Q, 2))
    threats: list[frozenset] = [frozenset()] * Q
    if hold is not None:
        ids = j if obj_ids is None else np.asarray(obj_ids)[j]
        st = starts.tolist()
        for q, i in enumerate(rows):
            threats[q] = frozenset(ids[pidx[st[q]:st[q + 1]]].tolist())
            if was[i] and t < hold.due[i] - 1e-9 and threats[q] <= hold.threats[i]:
                decide[q] = False
                vdq[q] = hold.vd[i]
    chosen, blocked, pair, elem = (np.empty(Q, np.int64) for _ in range(4))
    cmd = np.empty((Q, 2))
    evade_vessels(np.asarray(veh, np.int64), kv, course, speed, p, v, vessels.S, vessels.Z,
                  vessels.P, vessels.G, vessels.Minv, vessels.water, vessels.max_accel,
                  max_speed, danger, was, d, w, bound, starts, oelem, ostarts, E,
                  int(round(H / VESSEL_EVADE_STEP_S)), VESSEL_EVADE_STEP_S, VESSEL_EVADE_TAIL_S,
                  ev.EVADE_MARGIN_M, float(ev.EVADE_OBSTACLE_WEIGHT), decide, vdq, chosen,
                  blocked, pair, elem, cmd)
    for q, i in enumerate(rows):
        if chosen[q] == -1:
            continue                             # its course as it is keeps the margins
        out[i] = cmd[q]
        if chosen[q] == -2:
            continue                             # it keeps its last choice
        if hold is not None:
            hold.decisions += 1
            hold.vd[i] = vdq[q]
            hold.due[i] = t + VESSEL_EVADE_DECIDE_S
            hold.threats[i] = threats[q]
        if info is not None and ostarts[q + 1] > ostarts[q]:
            info[i, 0] = blocked[q]
            kp = int(pair[q])
            info[i, 1] = int(j[pidx[kp]]) if kp >= 0 else -1
            info[i, 2] = elem[q]
