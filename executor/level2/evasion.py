"""Last-resort evasion: a safety filter under Level 2's predictive mode (our addition).

The predictive extension (executor/level2/stage.py) reacts to an intruder by moving the vehicle's
desired point; the formation controller then follows it, through its reference governor
and within the feed-forward's share of max_accel. In dense traffic that is sometimes too
little, too late: two intruders at once, or a vehicle coming back to its slot into the next
one (100-vehicle scale bench: a few entries, 0.01-0.08 m deep, in 25 seeds).

This filter looks at every controlled vehicle's neighbourhood with the vehicles' actual
velocities and the objects' estimated ones. When an object closing in is predicted, at
constant velocities, to come within ``danger_radius_i + radius_j + EVADE_MARGIN_M`` in the
next ``EVADE_HORIZON_S``, and the vehicle's current acceleration held over the horizon does
not prevent it, the vehicle leaves its controller for that step. It takes the acceleration,
from none, the current one and ``EVADE_LEVELS`` x max_accel in ``EVADE_DIRS`` directions,
that keeps the largest clearance to every object in reach over the horizon (other vehicles
included, so it does not dodge into a neighbour). Among candidates that keep the margin, the
one closest to the current acceleration wins. The evasion lasts while the threat does, with the
trigger widened by ``EVADE_HOLD_M`` and no longer requiring the object to close in (no chatter at the edge or
past the closest approach); the controller is reset when it ends.

The map's obstacles and bounds (executor/level2/obstacles.py) are static objects here: a vehicle
whose constant-velocity path closes in on one within the horizon is threatened, and every
candidate's clearance counts them, kept ``danger_radius_i + EVADE_MARGIN_M`` away (the safety
monitor's obstacle entry is at the danger radius) and weighted ``EVADE_OBSTACLE_WEIGHT``
against the objects' margin: the evasion does not dodge a UO into an island.

The work is done by compiled (numba) kernels, loaded on first use: the pair search of
executor/level2/kernels.py, the trigger and the candidate choice of
executor/level2/evasion_kernels.py, the map's trigger in executor/level2/obstacle_kernels.py
(tests/level2/reference_kernels.py holds plain numpy definitions the tests compare with). No
PyBullet.
"""

from __future__ import annotations

import functools

import numpy as np

#: look-ahead of the trigger and of the candidate evaluation [s]
EVADE_HORIZON_S = 1.0
#: clearance kept beyond the danger bound danger_radius_i + radius_j [m]
EVADE_MARGIN_M = 0.10
#: an evasion under way holds while the predicted distance is below bound + margin + this [m]
EVADE_HOLD_M = 0.10
#: candidate accelerations: these fractions of max_accel in EVADE_DIRS directions (and none)
EVADE_LEVELS = (1.0, 0.5)
EVADE_DIRS = 16
#: a vehicle closing in on the map is threatened when its constant-velocity path comes
#: within danger_radius + this [m] of an element over the horizon (+ EVADE_HOLD_M while it
#: evades), half the side-step's margin SIDESTEP_MARGIN_M so a side-step does not set it
#: off (tests/level2/test_obstacle_runs.py, the canal runs)
EVADE_MAP_TRIGGER_M = 0.05
#: the levels of a vehicle with the map in play: next to a bank the free space is a few
#: decimetres, and 0.5 max_accel held over the horizon moves a vehicle 0.75 m
#: (tests/level2/test_obstacle_runs.py, the canal mouth)
EVADE_MAP_LEVELS = (1.0, 0.5, 0.25, 0.1)
#: time samples of the candidate evaluation over (0, EVADE_HORIZON_S]: at least this many,
#: and enough that no object moves more than EVADE_SAMPLE_STEP_M relative to the vehicle
#: between two (10 fixed samples let a 22 m/s head-on UO slip between them)
EVADE_SAMPLES = 10
EVADE_SAMPLE_STEP_M = 0.05
EVADE_MAX_SAMPLES = 2000
#: weight of a candidate's shortfall of the map margin (map obstacles and bounds kept
#: EVADE_MARGIN_M beyond the danger radius) against its shortfall of the objects' margin:
#: the map is known and static, an object's motion only estimated, so a candidate that
#: keeps the objects' margin but cuts into the map's by e loses to one that keeps the map's
#: unless that one falls short of the objects' by more than this x e
#: (tests/level2/test_obstacles.py ``test_evasion_prefers_the_map_margin``)
EVADE_OBSTACLE_WEIGHT = 10.0


@functools.lru_cache(maxsize=4)
def _unit_candidates(levels: tuple, dirs: int) -> np.ndarray:
    """(C0, 2) candidate accelerations per unit max_accel: none, then each level in ``dirs``
    directions (built once per setting, not every step)."""
    ang = np.linspace(0.0, 2.0 * np.pi, dirs, endpoint=False)
    unit = np.column_stack([np.cos(ang), np.sin(ang)])
    lv = np.r_[0.0, np.repeat(np.asarray(levels, float), dirs)]
    units = np.vstack([np.zeros((1, 2))] + [unit] * len(levels))
    A0 = np.ascontiguousarray(units * lv[:, None])
    A0.flags.writeable = False
    return A0


def evasion_reach(v: np.ndarray, danger_radius: np.ndarray, max_accel: np.ndarray
                  ) -> np.ndarray:
    """(N,) distance [m] within which a map element can matter to the evasion: the vehicle's
    own path over the horizon (constant velocity plus any candidate's displacement), its
    danger radius, the margin and the hold band.

    Parameters
    ----------
    v : (N, 2) float array [m/s], vehicle velocities.
    danger_radius : (N,) float array [m].
    max_accel : (N,) float array [m/s^2].

    Returns
    -------
    (N,) float array [m], (|v_i| + max_accel_i H / 2) H + danger_radius_i + EVADE_MARGIN_M
    + EVADE_HOLD_M, H = EVADE_HORIZON_S.
    """
    from executor.level2 import evasion_kernels as k
    from executor.level2.kernels import as_f64 as _f64

    n = len(v)
    return k.evasion_reach(_f64(v, (n, 2)), _f64(danger_radius, (n,)), _f64(max_accel, (n,)),
                           EVADE_HORIZON_S, EVADE_MARGIN_M, EVADE_HOLD_M)


def evasion_accel(p: np.ndarray, v: np.ndarray, controlled: np.ndarray,
                  danger_radius: np.ndarray, max_accel: np.ndarray, max_speed: np.ndarray,
                  p_obj: np.ndarray, v_obj: np.ndarray, obj_radius: np.ndarray,
                  obj_vehicle: np.ndarray, evading: np.ndarray | None = None,
                  dt: float = 0.0, a_now: np.ndarray | None = None,
                  sensing_range: np.ndarray | None = None, obstacles: tuple | None = None,
                  info: np.ndarray | None = None, vessels=None, hold=None, t: float = 0.0,
                  obj_ids: np.ndarray | None = None) -> np.ndarray:
    """(N, 2) evasive acceleration [m/s^2] of each vehicle, NaN where it keeps its controller.

    Parameters
    ----------
    p, v : (N, 2) float [m], [m/s], vehicle positions and (actual) velocities.
    controlled : (N,) bool, vehicles under their controller (only these evade).
    danger_radius, max_accel, max_speed : (N,) float [m], [m/s^2], [m/s].
    p_obj, v_obj : (M, 2) float [m], [m/s], sensed objects and their velocities (members'
        from their broadcast, others estimated).
    obj_radius : (M,) float [m], body radius of each object.
    obj_vehicle : (M,) int, the vehicle row an object is (-1 for UOs); a vehicle ignores
        itself.
    evading : (N,) bool, vehicles evading at the previous step (hold band), default none.
    dt : control period [s]; with dt > 0 the acceleration is limited so that
        |v + a dt| <= max_speed.
    sensing_range : (N,) float [m], what each vehicle can see (default: unlimited); objects
        further away are unknown to it.
    a_now : (N, 2) float [m/s^2], the vehicles' current acceleration (optional). A vehicle
        not yet evading whose current acceleration, held over the horizon, keeps the margin
        is left to its controller, so a side-step under way is not cut short
        (tests/level2/test_evasion.py, "a side-step under way is left alone"). Among the
        candidates that keep the margin, the one closest to it wins (default: zero, i.e. the
        smallest). The held acceleration is not a trigger: it is too pessimistic a
        prediction, and the 100-vehicle scale bench would evade hundreds of times per run.
    obstacles : (ObstacleField, near) or None: the map (executor/level2/obstacles.py) and its
        elements near each vehicle (``ObstacleField.near`` with a reach of at least
        ``evasion_reach``; None: none near). Elements are static objects: a trigger (the
        vehicle's constant-velocity path closing in on one to within ``danger_radius +
        EVADE_MAP_TRIGGER_M`` over the horizon; also while evading it must close in, else a
        vehicle gliding along a bank inside the hold band evades for ever, parked: canal
        runs) and part of every candidate's clearance, kept ``danger_radius +
        EVADE_MARGIN_M`` away and weighted ``EVADE_OBSTACLE_WEIGHT`` against the objects'
        margin.
    info : (N, 3) int64 array or None; rows of vehicles that evade with map elements in
        play get [blocked (1: the choice keeps the objects' or the map's margin short while
        the map cuts into some candidate's), object row of the closest object or -1, map
        element of the closest approach]; the others are left as they are.
    vessels : executor.vehicles.model.VesselFleet or None. Its rows evade with the manoeuvres
        the hull can fly (executor/level2/vessel_evasion.py); the other rows as above.
    hold, t, obj_ids : the vessels' last choices (executor/level2/vessel_evasion.py
        ``ManoeuvreHold``, read and updated; None: every threatened vessel chooses now), the
        time [s] and the objects' ids (M,) (default: their rows).

    Returns
    -------
    (N, 2) float array [m/s^2], the evasive acceleration of each evading vehicle; NaN rows
    for the vehicles that keep their controller.
    """
    from executor.level2 import evasion_kernels
    from executor.level2 import kernels as k

    p = np.ascontiguousarray(p, dtype=float)
    v = np.ascontiguousarray(v, dtype=float)
    n, m = len(p), len(p_obj)
    out = np.full((n, 2), np.nan)
    ctrl = np.ascontiguousarray(controlled, dtype=bool)
    near = obstacles[1] if obstacles is not None else None
    if not ctrl.any() or (not m and near is None):
        return out
    was = np.zeros(n, bool) if evading is None else np.array(evading, dtype=bool)
    danger = np.ascontiguousarray(danger_radius, dtype=float)
    if vessels is not None and len(vessels.rows):
        from executor.level2 import vessel_evasion

        is_vessel = np.zeros(n, bool)
        is_vessel[vessels.rows] = True
        vctrl = ctrl & is_vessel
        if vctrl.any():
            vessel_evasion.evade(
                out, info, vessels, p, v, vctrl, danger, k.as_f64(max_speed, (n,)),
                k.as_f64(p_obj, (m, 2)), k.as_f64(v_obj, (m, 2)), k.as_f64(obj_radius, (m,)),
                np.ascontiguousarray(obj_vehicle, np.int64),
                np.full(n, np.inf) if sensing_range is None else k.as_f64(sensing_range, (n,)),
                was, obstacles, hold, t, obj_ids)
        ctrl = ctrl & ~is_vessel
        if not ctrl.any():
            return out
    othr = odmin_all = None
    if near is not None:
        assert obstacles is not None
        odmin_all, othr = _map_threats(p, v, ctrl, danger, was, near, obstacles[0])
    extra = othr if othr is not None else np.zeros(n, bool)
    p_obj = k.as_f64(p_obj, (m, 2))
    v_obj = k.as_f64(v_obj, (m, 2))
    amax, orad = k.as_f64(max_accel, (n,)), k.as_f64(obj_radius, (m,))
    ov = np.ascontiguousarray(obj_vehicle, np.int64)
    cap = np.full(n, np.inf) if sensing_range is None else k.as_f64(sensing_range, (n,))
    consts = (float(EVADE_HORIZON_S), EVADE_MARGIN_M, EVADE_HOLD_M, k.BRUTE_MAX_PAIRS)
    if not extra.any() and not k._evasion_any_threat(p, v, ctrl, danger, amax, p_obj, v_obj,
                                                    orad, ov, cap, was, *consts):
        return out
    _, j, vehicles, starts, d, w, bound, dmin, pidx = k.evasion_threats(
        p, v, ctrl, danger, amax, p_obj, v_obj, orad, ov, cap, was, extra, *consts)
    if othr is not None and othr.any():
        vehicles, starts = _with_map_only(vehicles, starts, othr)
    if not len(vehicles):
        return out
    an = np.zeros((n, 2)) if a_now is None else np.asarray(a_now, float)
    an_n = np.hypot(an[:, 0], an[:, 1])
    an = np.ascontiguousarray(an * np.minimum(1.0, max_accel / np.maximum(an_n, 1e-12))[:, None])
    ostarts, oelem, odmin, E = _map_elements(vehicles, near, odmin_all, obstacles)
    inf_ = np.full((n, 3), -1, np.int64)
    evasion_kernels.choose(
        vehicles, starts, d, w, bound, dmin, v, an,
        np.ascontiguousarray(max_accel, dtype=float), np.ascontiguousarray(max_speed, dtype=float),
        was, float(dt), _unit_candidates(tuple(EVADE_LEVELS), int(EVADE_DIRS)),
        float(EVADE_HORIZON_S), EVADE_MARGIN_M, EVADE_SAMPLE_STEP_M, EVADE_SAMPLES,
        EVADE_MAX_SAMPLES, out, p, danger, ostarts, oelem, odmin, E,
        float(EVADE_OBSTACLE_WEIGHT), _unit_candidates(tuple(EVADE_MAP_LEVELS), int(EVADE_DIRS)),
        inf_)
    if info is not None:
        _write_info(info, inf_, j[pidx])
    return out


def _map_threats(p: np.ndarray, v: np.ndarray, ctrl: np.ndarray, danger: np.ndarray,
                 was: np.ndarray, near: tuple, field_, horizon: float = EVADE_HORIZON_S
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The map's trigger (``obstacle_kernels.obstacle_threats``) over ``horizon`` [s]:
    (constant-velocity minimum f_e of each near element (K,) [m], (N,) bool threatened
    controlled vehicles)."""
    from executor.level2 import obstacle_kernels

    ostart_all, oelem_all, _ = near
    odmin_all, othr = obstacle_kernels.obstacle_threats(
        p, v, ostart_all, oelem_all, field_.E, danger, was, float(horizon),
        EVADE_MAP_TRIGGER_M, EVADE_MAP_TRIGGER_M + EVADE_HOLD_M)
    return odmin_all, othr & ctrl


def _with_map_only(vehicles: np.ndarray, starts: np.ndarray, othr: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The threatened vehicles and their pair ranges, plus the vehicles threatened by the
    map alone (no object pair: empty ranges)."""
    allv = np.union1d(vehicles, np.flatnonzero(othr)).astype(np.int64)
    if len(allv) == len(vehicles):
        return vehicles, starts
    cnt = np.zeros(len(allv), np.int64)
    cnt[np.searchsorted(allv, vehicles)] = np.diff(starts)
    return allv, np.r_[0, np.cumsum(cnt)].astype(np.int64)


def _map_elements(vehicles: np.ndarray, near: tuple | None, odmin_all: np.ndarray | None,
                  obstacles: tuple | None):
    """The near map elements of the threatened vehicles in CSR form: (ostarts, elem, their
    constant-velocity minima, the element table)."""
    if near is None:
        return (np.zeros(len(vehicles) + 1, np.int64), np.zeros(0, np.int64), np.zeros(0),
                np.zeros((0, 6)))
    assert odmin_all is not None and obstacles is not None   # set with near
    ostart_all, oelem_all, _ = near
    o0 = ostart_all[vehicles]
    cnt = ostart_all[vehicles + 1] - o0
    ostarts = np.r_[0, np.cumsum(cnt)].astype(np.int64)
    sel = np.repeat(o0 - ostarts[:-1], cnt) + np.arange(ostarts[-1])
    return (ostarts, np.ascontiguousarray(oelem_all[sel], dtype=np.int64),
            np.ascontiguousarray(odmin_all[sel], dtype=float),
            np.ascontiguousarray(obstacles[0].E, dtype=float))


def _write_info(info: np.ndarray, inf_: np.ndarray, jj: np.ndarray) -> None:
    """Copy the choice's [blocked, pair, element] rows into ``info``, the pair as its
    object row (jj: the object of each threatened pair)."""
    hit = np.flatnonzero(inf_[:, 2] >= 0)
    if not len(hit):
        return
    kp = inf_[hit, 1]
    info[hit, 0] = inf_[hit, 0]
    info[hit, 1] = np.where(kp >= 0, jj[np.maximum(kp, 0)] if len(jj) else -1, -1)
    info[hit, 2] = inf_[hit, 2]
