"""Nominal formation motion on the control grid: the reference point's speed profile along the
schedule's smooth path, every vehicle's curvilinear slot, its rates and the feed-forward.

Pure numpy (no pybullet, no executor state): the executor follows exactly this plan
(executor/runtime.py imports it) and the planner validates the same positions
(planner/scheduling.py sweeps them), so what is checked is what is flown.

The formation lives in the route's curvilinear frame (docs/design.md, "Formations that bend
with the route"): a slot (along, cross) relative to the RV is the point of the smooth path at
arc length sigma + along, moved by cross along that point's left normal (the path continues
straight beyond its ends). The reference point travels at ``speed`` with a smoothstep ramp
of ``ease_s`` at start and goal; where the path bends or a shape change moves the slots, it
slows so that every slot's speed stays within the speed budget and its acceleration within
:data:`LATERAL_ACCEL_FRAC` max_accel (:func:`speed_limits`). Should the nominal motion still
exceed the budget, the offsets are smoothed in time by the smallest zero-phase Gaussian that
keeps it within; the feed-forward is clipped at :data:`FF_CLIP_FRAC` max_accel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formats.maps import Map

__all__ = ["reference_profile", "speed_profile", "Plan", "build_plan", "curvilinear_slots",
           "nominal_positions", "with_assembly", "Starts", "vehicle_starts", "LATERAL_ACCEL_FRAC",
           "FF_CLIP_FRAC", "OFFSET_SIGMAS_S", "CONTROL_DT_S", "EASE_S"]

#: The executor's default control period [s] (60 Hz) and speed ramp [s]; the planner
#: validates the nominal plan built with these (executor RuntimeConfig defaults).
CONTROL_DT_S = 1.0 / 60.0
EASE_S = 2.0

#: While the reference point cruises, every slot's acceleration (from the path's curvature and
#: the offsets' change along it) stays below this fraction of the smallest max_accel
#: (tests/planner/test_nominal.py).
LATERAL_ACCEL_FRAC = 0.6

#: Every slot's share of the reference point's speed changes (ramps, slowing down) stays
#: below this fraction of the smallest max_accel, the rest of the budget
#: (tests/planner/test_nominal.py).
TANGENTIAL_ACCEL_FRAC = 1.0 - LATERAL_ACCEL_FRAC
#: A vessel slot's course may turn at this fraction of the rate the hull holds at the slot's
#: speed (tests/vehicles/test_vessel_runs.py, the paper mission on Otters).
TURN_RATE_FRAC = 0.8
#: Below this fraction of the reference speed a slot counts as pivoting: its course rate is
#: taken at this speed (same test).
PIVOT_SPEED_FRAC = 0.2
#: Fixed-point passes of the turn-rate limit (the rate the hull holds rises as it slows).
TURN_ITERATIONS = 4

#: The feed-forward acceleration is clipped to this fraction of the smallest max_accel.
FF_CLIP_FRAC = 0.8

#: Candidate widths of the time smoothing of the formation offsets [s] (used only when a
#: shape change is too fast for the budget; the controller's anti-windup does not recover
#: when the feed-forward alone saturates it).
OFFSET_SIGMAS_S = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0)

#: Grid of the speed profile along the path [m].
PROFILE_STEP_M = 0.02


def reference_profile(length: float, speed: float, ease_s: float, t: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Smooth arc length travelled by the reference point.

    Speed ramps with a smoothstep over ``ease_s`` at both ends. If the path is too short for
    two full ramps the ramps are shortened.

    Parameters
    ----------
    length : float [m], smooth path length.
    speed : float [m/s], cruise speed, > 0.
    ease_s : float [s], duration of each ramp (0: no ramps).
    t : (T,) float array [s], the time grid.

    Returns
    -------
    sigma : (T,) float array [m], held at ``length`` after arrival.
    sigma' : (T,) float array [m/s].
    sigma'' : (T,) float array [m/s^2].
    t_arrive : float [s], arrival time.
    """
    t = np.asarray(t, float)
    te = min(float(ease_s), length / speed) if ease_s > 0 else 0.0
    t_arr = length / speed + te
    sig = np.empty_like(t)
    sd = np.empty_like(t)
    sdd = np.empty_like(t)
    if te > 0:
        u = np.clip(t / te, 0.0, 1.0)
        w = np.clip((t_arr - t) / te, 0.0, 1.0)
    else:
        u = np.ones_like(t)
        w = np.ones_like(t)
    a = t <= te
    c = (t > te) & (t < t_arr - te)
    b = (~a) & (~c) & (t < t_arr)
    sig[a] = speed * te * (u[a] ** 3 - 0.5 * u[a] ** 4)
    sd[a] = speed * (3 * u[a] ** 2 - 2 * u[a] ** 3)
    sdd[a] = speed / te * 6 * u[a] * (1 - u[a]) if te > 0 else 0.0
    sig[c] = speed * te / 2 + speed * (t[c] - te)
    sd[c] = speed
    sdd[c] = 0.0
    sig[b] = length - speed * te * (w[b] ** 3 - 0.5 * w[b] ** 4)
    sd[b] = speed * (3 * w[b] ** 2 - 2 * w[b] ** 3)
    sdd[b] = -speed / te * 6 * w[b] * (1 - w[b]) if te > 0 else 0.0
    done = t >= t_arr
    sig[done] = length
    sd[done] = 0.0
    sdd[done] = 0.0
    return np.minimum(sig, length), sd, sdd, t_arr


def speed_limits(schedule, path, ids: tuple[int, ...], rv: int, speed: float,
                 a_lat: float, v_budget: float, sg: np.ndarray,
                 turn: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """How fast the reference point may move at smooth arc lengths ``sg``, for every
    vehicle's slot to stay within budget: with q_i(sigma) the slot's world
    position (:func:`curvilinear_slots` of the blended offsets at sigma), its speed
    v |q_i'| <= ``v_budget`` and, while cruising, its acceleration v^2 |q_i''| <= ``a_lat``
    (derivatives in sigma, central differences on ``sg``). This covers the path's curvature
    and spirals where each slot is, the outside of a turn, and the offsets changing through a
    transition (the RV itself: |q'| = 1, |q''| = |kappa|). With ``turn`` (vessels), the
    course of each slot also turns no faster than :data:`TURN_RATE_FRAC` x the turn rate
    the vessels hold at the slot's speed: v |q' x q''| / max(|q'|, q_min)^2 <= that rate,
    with q_min = :data:`PIVOT_SPEED_FRAC` (a slot that pivots on the spot).

    Parameters
    ----------
    schedule : formats.schedule.Schedule (``path()``, ``ids``, ``offsets_at``, ``segment_index``).
    path : RoutePath, the schedule's smooth path.
    ids : tuple of int, vehicle ids (row order).
    rv : int, row of the reference vehicle in ``ids``.
    speed : float [m/s], the reference speed (the cap).
    a_lat : float [m/s^2], slot acceleration budget while cruising.
    v_budget : float [m/s], slot speed budget.
    sg : (M,) float array [m], smooth arc lengths, evenly spaced.
    turn : (speeds (S,) [m/s], rates (S,) [rad/s]) of the slowest-turning vessel
        (executor/vehicles/model.py ``turn_rate_table``), or None (point vehicles).

    Returns
    -------
    vlim : (M,) float array [m/s], the speed limit, capped at ``speed``.
    qmax : (M,) float array, max_i |q_i'| (at least 1), by which a change of the reference
        point's speed is multiplied at the fastest slot.
    """
    order = [schedule.ids.index(i) for i in ids]
    offs = schedule.offsets_at(path.route_s(sg))[:, order, :]
    rel = offs - offs[:, rv:rv + 1, :]
    q = curvilinear_slots(path, sg, rel)                      # (M, N, 2)
    h = float(sg[1] - sg[0]) if len(sg) > 1 else 1.0
    d1 = np.gradient(q, h, axis=0)
    d2 = np.gradient(d1, h, axis=0)
    f1 = np.hypot(d1[..., 0], d1[..., 1])
    f2 = np.hypot(d2[..., 0], d2[..., 1])
    # the RV's own curvature exactly, at the samples and half-way to their neighbours (a
    # corner shorter than the grid is not missed)
    kap = np.abs(path.curvature(sg))
    mid = np.abs(path.curvature(0.5 * (sg[1:] + sg[:-1])))
    kap = np.maximum(kap, np.maximum(np.r_[mid, 0.0], np.r_[0.0, mid]))
    f2 = np.maximum(f2, kap[:, None] * (np.arange(len(ids)) == rv)[None, :])
    v = np.minimum(v_budget / np.maximum(f1, 1e-12), np.sqrt(a_lat / np.maximum(f2, 1e-12)))
    if turn is not None:
        # the course rate per unit reference speed of every slot, dtheta/dsigma
        cross = np.abs(d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0])
        th = cross / np.maximum(f1, PIVOT_SPEED_FRAC) ** 2
        th = np.maximum(th, kap[:, None] * (np.arange(len(ids)) == rv)[None, :])
        sp, rate = turn
        w = np.minimum(v, speed)
        for _ in range(TURN_ITERATIONS):       # the rate grows as the slot slows: from above
            allow = TURN_RATE_FRAC * np.interp(w * f1, sp, rate)
            w = np.minimum(w, allow / np.maximum(th, 1e-12))
        v = w
    return np.minimum(v.min(axis=1), speed), np.maximum(f1.max(axis=1), 1.0)


def speed_profile(vlim: np.ndarray, sg: np.ndarray, a_t: np.ndarray, t: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Reference-point motion under speed limits, from rest to rest: forward / backward
    passes with bounded tangential acceleration, then integrated in time.

    Parameters
    ----------
    vlim : (M,) float array [m/s], speed limits at ``sg`` (the first and last are taken as 0).
    sg : (M,) float array [m], increasing smooth arc lengths, 0 to the path length.
    a_t : (M,) float array [m/s^2], largest tangential acceleration at ``sg``.
    t : (T,) float array [s], the time grid.

    Returns
    -------
    sigma, sigma', sigma'', t_arrive : like :func:`reference_profile` ((T,) arrays [m],
        [m/s], [m/s^2] and the arrival time [s]).
    """
    ds = np.diff(sg)
    w = vlim * vlim
    w[0] = 0.0
    w[-1] = 0.0
    # forward: v_i^2 = min_j<=i (vlim_j^2 + 2 (A_i - A_j)) with A the integral of a_t, i.e. a
    # running minimum; backward likewise from the end
    A = np.concatenate([[0.0], np.cumsum(0.5 * (a_t[1:] + a_t[:-1]) * ds)])
    w = np.minimum(w, 2.0 * A + np.minimum.accumulate(w - 2.0 * A))
    w = np.minimum(w, -2.0 * A + np.minimum.accumulate((w + 2.0 * A)[::-1])[::-1])
    v = np.sqrt(np.maximum(w, 0.0))
    tg = np.concatenate([[0.0], np.cumsum(2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-12))])
    t = np.asarray(t, float)
    sig = np.interp(t, tg, sg)
    sd = np.interp(t, tg, v)
    sdd = np.gradient(sd, t) if len(t) > 1 else np.zeros_like(t)
    return sig, sd, sdd, float(tg[-1])


def motion_profile(schedule, path, ids: tuple[int, ...], rv: int, speed: float, ease_s: float,
                   t: np.ndarray, a_lat: float, v_budget: float, a_tan: float,
                   turn: tuple[np.ndarray, np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]:
    """The reference point's (sigma, sigma', sigma'', arrival time) on the time grid ``t``,
    and whether it slows anywhere. The smoothstep profile of :func:`reference_profile` when
    every limit of :func:`speed_limits` allows ``speed`` everywhere and no slot moves faster
    than the reference point during its ramps (straight open water: the ramps are the RV's
    own); else :func:`speed_profile`, with the tangential acceleration speed / ease_s, at
    most ``a_tan`` [m/s^2] / max |q'| where slots move faster than the reference point.

    Parameters
    ----------
    schedule : formats.schedule.Schedule (``path()``, ``ids``, ``offsets_at``, ``segment_index``).
    path : RoutePath, the schedule's smooth path.
    ids : tuple of int, vehicle ids (row order); rv : int, row of the reference vehicle.
    speed : float [m/s], the reference speed; ease_s : float [s], ramp duration.
    t : (T,) float array [s], the time grid.
    a_lat : float [m/s^2], slot acceleration budget while cruising.
    v_budget : float [m/s], slot speed budget.
    a_tan : float [m/s^2], tangential acceleration budget of the slots.
    turn : the vessels' turn rates (:func:`speed_limits`), or None.

    Returns
    -------
    sigma, sigma', sigma'' : (T,) float arrays [m], [m/s], [m/s^2].
    t_arrive : float [s], arrival time.
    slowed : bool, whether the reference point slows anywhere (:func:`speed_profile` used).
    """
    L = float(path.length)
    m = max(2, int(math.ceil(L / PROFILE_STEP_M)) + 1)
    sg = np.linspace(0.0, L, m)
    vlim, qmax = speed_limits(schedule, path, ids, rv, speed, a_lat, v_budget, sg, turn)
    a_ramp = speed / ease_s if ease_s > 0 else speed
    ramps = (sg <= speed * ease_s) | (sg >= L - speed * ease_s)
    if float(vlim.min()) >= speed * (1.0 - 1e-9) and float(qmax[ramps].max()) <= 1.0 + 1e-6:
        return (*reference_profile(L, speed, ease_s, t), False)
    return (*speed_profile(vlim, sg, np.minimum(a_ramp, a_tan / qmax), t), True)


def curvilinear_slots(path, sigma: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """World positions of curvilinear slots: the path point at sigma + along moved by cross
    along its left normal (straight beyond the path's ends).

    Parameters
    ----------
    path : RoutePath, the smooth path.
    sigma : (K,) float array [m], smooth arc length of the reference point.
    rel : (K, N, 2) float array [m], the slots (along, cross) relative to the reference point.

    Returns
    -------
    (K, N, 2) float array [m], the slots' world positions.
    """
    at = np.asarray(sigma, float)[:, None] + rel[..., 0]
    p, h, _ = path.extended(at)
    normal = np.stack([-np.sin(h), np.cos(h)], axis=-1)
    return p + normal * rel[..., 1:2]


@dataclass(frozen=True)
class Plan:
    """The nominal formation on the control grid (precomputed before the loop).

    t : (K,) [s]; sigma, s : (K,) smooth / polyline arc length [m]; heading : (K,) path
    heading at the reference point [rad]; ref_p, ref_v, ref_a : (K, 2) reference point [m],
    [m/s], [m/s^2]; rel : (K, N, 2) curvilinear offsets (along, cross) relative to the RV's
    [m]; slot, slot_v : (K, N, 2) world-frame slots minus the reference point and their rates
    [m], [m/s]; a_ff : (K, N, 2) acceleration of ref_p + slot [m/s^2]; segment : (K,) int;
    t_arrive : arrival time of the reference point [s]; corner_slowdown : whether the
    reference point slows where the path bends; offset_sigma_s : width of the time
    smoothing of the offsets used [s] (0: none); t_assembled : end of the assembly phase [s]
    (0: every vehicle starts on its slot).
    """

    t: np.ndarray
    sigma: np.ndarray
    s: np.ndarray
    heading: np.ndarray
    ref_p: np.ndarray
    ref_v: np.ndarray
    ref_a: np.ndarray
    rel: np.ndarray
    slot: np.ndarray
    slot_v: np.ndarray
    a_ff: np.ndarray
    segment: np.ndarray
    t_arrive: float
    corner_slowdown: bool = False
    offset_sigma_s: float = 0.0
    t_assembled: float = 0.0


def build_plan(schedule, ids: tuple[int, ...], rv: int, speed: float, dt: float,
               duration_s: float, ease_s: float, *, max_accel: float | np.ndarray = 3.0,
               max_speed: float | np.ndarray = 4.0, accel_frac: float = 1.0,
               speed_frac: float = 0.95, offset_sigma_s: float | None = None,
               starts: Starts | None = None,
               turn: tuple[np.ndarray, np.ndarray] | None = None) -> Plan:
    """Precompute the nominal formation for vehicles ``ids`` (row order) with RV row ``rv``
    on the grid t = k dt, k = 0..K-1, K = floor(duration_s / dt) + 1.

    The slots are curvilinear (:func:`curvilinear_slots`) on the schedule's blended offsets
    at the reference point's polyline arc length; the reference point's speed profile is
    :func:`motion_profile`'s. Where a shape change asks for more than ``accel_frac`` x
    min(max_accel) or ``speed_frac`` x min(max_speed), the offsets are smoothed in time by
    the smallest width of (0, :data:`OFFSET_SIGMAS_S`) that keeps the nominal within budget
    (``offset_sigma_s`` forces a width). The feed-forward is finally clipped to
    :data:`FF_CLIP_FRAC` x max_accel.

    Parameters
    ----------
    schedule : formats.schedule.Schedule (``path()``, ``ids``, ``offsets_at``, ``segment_index``).
    ids : tuple of int, vehicle ids (row order).
    rv : int, row of the reference vehicle in ``ids``.
    speed : float [m/s], the reference speed.
    dt : float [s], control period.
    duration_s : float [s], length of the time grid.
    ease_s : float [s], duration of the speed ramps at start and goal.
    max_accel : float or (N,) float array [m/s^2], vehicle acceleration limits (default 3.0;
        the budgets use the smallest).
    max_speed : float or (N,) float array [m/s], vehicle speed limits (default 4.0; the
        budgets use the smallest).
    accel_frac : float, fraction of min(max_accel) a shape change may ask for (default 1.0).
    speed_frac : float, fraction of min(max_speed) a slot may move at (default 0.95).
    offset_sigma_s : float [s] or None, forced width of the offset smoothing (default None:
        the smallest width that keeps the budget).
    starts : Starts or None (default): vehicles placed off their slot first *assemble* into
        the schedule's first shape while the reference point waits at the route's start
        (:func:`with_assembly`); the whole plan is then shifted by the assembly time.
    turn : (speeds, rates) of the slowest-turning vessel (:func:`speed_limits`), or None
        (default: point vehicles).

    Returns
    -------
    Plan on the grid t = k dt.
    """
    path = schedule.path()
    K = int(math.floor(duration_s / dt + 1e-9)) + 1
    t = np.arange(K) * dt
    a_lat = LATERAL_ACCEL_FRAC * float(np.min(max_accel))
    a_budget = accel_frac * float(np.min(max_accel))
    v_budget = speed_frac * float(np.min(max_speed))
    a_tan = TANGENTIAL_ACCEL_FRAC * float(np.min(max_accel))
    sig, sd, sdd, t_arr, slowed = motion_profile(schedule, path, tuple(ids), rv, speed, ease_s,
                                                 t, a_lat, v_budget, a_tan, turn)
    s = path.route_s(sig)
    h = path.heading(sig)
    kap = path.curvature(sig)
    ref_p = path.position(sig)
    tang = np.stack([np.cos(h), np.sin(h)], -1)
    norm = np.stack([-np.sin(h), np.cos(h)], -1)
    ref_v = tang * sd[:, None]
    ref_a = tang * sdd[:, None] + norm * (sd * sd * kap)[:, None]
    order = [schedule.ids.index(i) for i in ids]
    offs = schedule.offsets_at(s)[:, order, :]                # (K, N, 2)
    rel0 = offs - offs[:, rv:rv + 1, :]
    widths = (offset_sigma_s,) if offset_sigma_s is not None else (0.0,) + OFFSET_SIGMAS_S

    bases: dict[int, np.ndarray] = {}

    def candidate(so: float, step: int):
        if step not in bases:
            bases[step] = curvilinear_slots(path, sig[::step], rel0[::step])
        return _smoothed(path, sig, rel0, bases[step], ref_p, ref_v, ref_a, dt, so, step,
                         a_budget, v_budget, OFFSET_SIGMAS_S[-1])

    # search on a 3x coarser grid: the smallest offset width that makes the nominal feasible
    # where the offsets change (smaller widths = closer to the schedule's slots); when none
    # does, the smallest that does best
    step = 3 if len(t) >= 30 else 1
    viols = []
    chosen = None
    for so in widths:
        viols.append(candidate(so, step)[0])
        if viols[-1] <= 1.0:
            chosen = so
            break
    if chosen is None:
        best = min(viols)
        chosen = next(so for so, v in zip(widths, viols) if v <= best * (1.0 + 1e-3))
    _, rel, slot, slot_v, a_ff = candidate(chosen, 1)
    # guard: the feed-forward alone never asks for more than FF_CLIP_FRAC x max_accel
    an = np.hypot(a_ff[..., 0], a_ff[..., 1])
    a_ff = a_ff * np.minimum(1.0, FF_CLIP_FRAC * float(np.min(max_accel)) / np.maximum(an, 1e-12))[..., None]
    seg = schedule.segment_index(s)
    plan = Plan(t, sig, s, h, ref_p, ref_v, ref_a, rel, slot, slot_v, a_ff,
                np.asarray(seg, int), t_arr, bool(slowed), float(chosen))
    if starts is not None:
        plan = with_assembly(plan, starts, rv, dt, max_accel=max_accel, max_speed=max_speed)
    return plan


def _smoothed(path, sig: np.ndarray, rel0: np.ndarray, base: np.ndarray, ref_p: np.ndarray,
              ref_v: np.ndarray, ref_a: np.ndarray, dt: float, so: float, step: int,
              a_budget: float, v_budget: float, reach_s: float):
    """The nominal slots for an offset smoothing width ``so`` [s] on every ``step``-th
    sample, and how far they exceed the budgets where the offsets change (within 4
    ``reach_s`` [s] of a change: max of the nominal acceleration / a_budget and speed /
    v_budget; <= 1: feasible; 0 without a change). ``base`` (K', N, 2): the world positions of
    the unsmoothed offsets on that grid (only samples whose offsets the smoothing changes are
    evaluated again)."""
    d = dt * step
    rr = rel0[::step]
    if so > 0 and len(rr) >= 3:
        rl = _gaussian(rr, so / d)
        moved = np.any(np.abs(rl - rr) > 1e-12, axis=(1, 2))
        rl[~moved] = rr[~moved]               # the smoothing leaves constant offsets alone
        world = base.copy()
        if moved.any():
            world[moved] = curvilinear_slots(path, sig[::step][moved], rl[moved])
    else:
        rl, world = rr, base
    slot = world - ref_p[::step, None, :]
    if len(rl) >= 3:
        slot_v = np.gradient(slot, d, axis=0)
        slot_a = np.gradient(slot_v, d, axis=0)
    else:
        slot_v = np.zeros_like(slot)
        slot_a = np.zeros_like(slot)
    a_ff = ref_a[::step, None, :] + slot_a
    v_nom = ref_v[::step, None, :] + slot_v
    change = np.r_[False, np.any(np.abs(np.diff(rr, axis=0)) > 1e-12, axis=(1, 2))]
    if change.any():
        r = int(math.ceil(4.0 * reach_s / d)) + 1
        c = np.concatenate([[0], np.cumsum(change)])        # changes within r samples
        k = np.arange(len(change))
        near = c[np.minimum(k + r + 1, len(change))] - c[np.maximum(k - r, 0)] > 0
        an = np.hypot(a_ff[near, :, 0], a_ff[near, :, 1])
        vn = np.hypot(v_nom[near, :, 0], v_nom[near, :, 1])
        viol = max(float(an.max()) / a_budget, float(vn.max()) / v_budget)
    else:
        viol = 0.0
    return viol, rl, slot, slot_v, a_ff


@dataclass(frozen=True)
class Starts:
    """Explicit start positions of the vehicles that assemble, and what planning their
    assembly needs (planner/assembly.py).

    positions : (N, 2) [m], NaN rows: the vehicle begins on its slot; radius, danger : (N,)
    [m]; map : formats.maps.Map; ids : vehicle ids (row order, for messages).
    """

    positions: np.ndarray
    radius: np.ndarray
    danger: np.ndarray
    map: Map
    ids: tuple[int, ...]


def with_assembly(plan: Plan, starts: Starts, rv: int, dt: float, *,
                  max_accel: float | np.ndarray = 3.0, max_speed: float | np.ndarray = 4.0
                  ) -> Plan:
    """Prepend an assembly phase to ``plan``: the reference point waits at the route's start
    while the vehicles with a start move to their first slots along the conflict-free paths
    of planner/assembly.py ``plan_assembly`` (straight lines together when they do not
    conflict, else sequenced or with detours); the rest of the plan follows, shifted by the
    assembly time (a multiple of ``dt``; the grid keeps its length). Unchanged when nobody
    needs to move.

    Parameters
    ----------
    plan : Plan, the nominal plan without assembly.
    starts : Starts, the vehicles' start positions, radii and the map.
    rv : int, row of the reference vehicle.
    dt : float [s], the plan's control period.
    max_accel : float or (N,) float array [m/s^2], vehicle acceleration limits (default 3.0).
    max_speed : float or (N,) float array [m/s], vehicle speed limits (default 4.0).

    Returns
    -------
    Plan with the assembly phase first and ``t_assembled`` its duration [s] (``plan`` itself
    when nobody needs to move).

    Raises
    ------
    PlanningError
        From ``plan_assembly``: unsafe starts, or no assembly; the message names the vehicles.
    """
    from planner.assembly import plan_assembly

    n = plan.slot.shape[1]
    am = np.broadcast_to(np.asarray(max_accel, float), (n,))
    vm = np.broadcast_to(np.asarray(max_speed, float), (n,))
    p0 = plan.ref_p[0][None, :] + plan.slot[0]
    asm = plan_assembly(np.asarray(starts.positions, float).reshape(n, 2), p0, starts.radius,
                        starts.danger, am, vm, starts.map, starts.ids, dt)
    if asm.t_end <= 0.0:
        return plan
    m = int(round(asm.t_end / dt))
    T = m * dt
    K = len(plan.t)
    src = np.maximum(np.arange(K) - m, 0)

    def shift(x: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(x[src])

    phase = np.arange(K) < m
    p, v, a = asm.state(plan.t[phase])
    slot = shift(plan.slot)
    slot_v = shift(plan.slot_v)
    a_ff = shift(plan.a_ff)
    # while the reference point waits at the start, the slots are the assembly paths
    slot[phase] = p - plan.ref_p[0][None, None, :]
    slot_v[phase] = v
    a_ff[phase] = a
    ref_v, ref_a = shift(plan.ref_v), shift(plan.ref_a)
    ref_v[phase] = 0.0
    ref_a[phase] = 0.0
    # during assembly ``rel`` holds the first shape, the one the fleet assembles into
    return Plan(plan.t, shift(plan.sigma), shift(plan.s), shift(plan.heading), shift(plan.ref_p),
                ref_v, ref_a, shift(plan.rel), slot, slot_v, a_ff,
                shift(plan.segment), plan.t_arrive + T, plan.corner_slowdown,
                plan.offset_sigma_s, T)


def _gaussian(x: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Zero-phase Gaussian smoothing along time (axis 0) of a (K, ...) signal, edges held.

    The same filter as ``scipy.ndimage.gaussian_filter1d(x, sigma, axis=0, mode="nearest")``
    (normalised kernel truncated at 4 sigma, edge samples repeated), in numpy.
    """
    x = np.asarray(x, float)
    radius = int(4.0 * float(sigma_samples) + 0.5)
    if radius < 1:
        return x.copy()
    k = np.arange(-radius, radius + 1, dtype=float)
    w = np.exp(-0.5 * (k / float(sigma_samples)) ** 2)
    w /= w.sum()
    flat = x.reshape(len(x), -1)
    pad = np.concatenate([np.repeat(flat[:1], radius, axis=0), flat,
                          np.repeat(flat[-1:], radius, axis=0)])
    out = np.empty_like(flat)
    for j in range(flat.shape[1]):
        out[:, j] = np.convolve(pad[:, j], w, mode="valid")
    return out.reshape(x.shape)


def nominal_positions(schedule, ids: tuple[int, ...], rv: int, speed: float, *,
                      max_accel: float | np.ndarray = 3.0, max_speed: float | np.ndarray = 4.0,
                      dt: float = CONTROL_DT_S, ease_s: float = EASE_S, step_m: float = 0.1,
                      turn: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the executor's nominal formation puts every vehicle, sampled along the route.

    Builds the plan the executor builds (:func:`build_plan` on the grid t = k dt, to the
    reference point's arrival) and keeps the samples nearest to smooth arc lengths at most
    ``step_m`` apart (plus the last one).

    Parameters
    ----------
    schedule : formats.schedule.Schedule (``path()``, ``ids``, ``offsets_at``, ``segment_index``).
    ids : tuple of int, vehicle ids (row order).
    rv : int, row of the reference vehicle in ``ids``.
    speed : float [m/s], the reference speed.
    max_accel : float or (N,) float array [m/s^2], vehicle acceleration limits (default 3.0).
    max_speed : float or (N,) float array [m/s], vehicle speed limits (default 4.0).
    dt : float [s], control period (default ``CONTROL_DT_S``, 1/60).
    ease_s : float [s], duration of the speed ramps (default ``EASE_S``, 2.0).
    step_m : float [m], largest spacing of the samples in smooth arc length (default 0.1).
    turn : the vessels' turn rates (:func:`speed_limits`), or None (default).

    Returns
    -------
    sigma, s : (K,) smooth / polyline arc length of the reference point [m];
    positions : (K, N, 2) nominal positions ref_p + slot [m], rows in ``ids`` order.
    """
    path = schedule.path()
    L = float(path.length)
    a_lat = LATERAL_ACCEL_FRAC * float(np.min(max_accel))
    v_budget = 0.95 * float(np.min(max_speed))
    a_tan = TANGENTIAL_ACCEL_FRAC * float(np.min(max_accel))
    t_arr = motion_profile(schedule, path, tuple(ids), rv, speed, ease_s, np.zeros(1), a_lat,
                           v_budget, a_tan, turn)[3]
    plan = build_plan(schedule, tuple(ids), rv, speed, dt, t_arr + dt, ease_s,
                      max_accel=max_accel, max_speed=max_speed, turn=turn)
    k = max(2, int(math.ceil(L / step_m - 1e-9)) + 1)
    idx = np.unique(np.minimum(np.searchsorted(plan.sigma, np.linspace(0.0, L, k)),
                               len(plan.t) - 1))
    pos = plan.ref_p[idx, None, :] + plan.slot[idx]
    return plan.sigma[idx], plan.s[idx], pos


def vehicle_starts(mission, ids: tuple[int, ...]) -> Starts | None:
    """The explicit start positions [m] of the vehicles that take part in the assembly (NaN
    rows: on their slot), in ``ids`` order, with their radii and the map; None when no vehicle
    has one. A vehicle that joins later (a ``join`` fault) waits at its start instead and is
    not assembled.

    Parameters
    ----------
    mission : formats.mission.Mission, the fleet (starts, radii, faults, map).
    ids : tuple of int, vehicle ids (row order).

    Returns
    -------
    Starts or None.
    """
    joining = {f.vehicle for f in mission.faults if f.kind == "join"}
    starts = np.full((len(ids), 2), np.nan)
    for k, vid in enumerate(ids):
        st = mission.vehicle(vid).start
        if st is not None and vid not in joining:
            starts[k] = st
    if not np.isfinite(starts).any():
        return None
    return Starts(starts, np.array([mission.vehicle(i).radius for i in ids], float),
                  np.array([mission.vehicle(i).danger_radius for i in ids], float),
                  mission.map, tuple(ids))
