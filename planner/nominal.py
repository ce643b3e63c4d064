"""Nominal formation motion on the control grid: the reference point's speed profile along the
schedule's smooth path, the time-smoothed frame heading and offsets, slots and feed-forward.

Pure numpy (no pybullet, no executor state): the executor follows exactly this plan
(executor/runtime.py imports it) and the planner validates the same positions
(planner/scheduling.py sweeps them), so what is checked is what is flown.

Documented choices (the paper is silent): the reference point travels at ``speed`` with a
smoothstep ramp of ``ease_s`` at start and goal, slowing in corners whose v^2 kappa would
exceed :data:`LATERAL_ACCEL_FRAC` max_accel; the formation frame's heading and offsets are
smoothed in time by the smallest zero-phase Gaussians that keep every nominal speed and
acceleration within budget; the feed-forward is clipped at :data:`FF_CLIP_FRAC` max_accel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["reference_profile", "curvature_limited_profile", "Plan", "build_plan",
           "nominal_positions", "with_assembly", "assembly_time", "LATERAL_ACCEL_FRAC", "FF_CLIP_FRAC",
           "OFFSET_SIGMAS_S", "HEADING_SIGMAS_S", "CONTROL_DT_S", "EASE_S"]

#: The executor's default control period [s] (60 Hz) and speed ramp [s]; the planner
#: validates the nominal plan built with these (executor RuntimeConfig defaults).
CONTROL_DT_S = 1.0 / 60.0
EASE_S = 2.0

def reference_profile(length: float, speed: float, ease_s: float, t: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Smooth arc length travelled by the reference point.

    Speed ramps with a smoothstep over ``ease_s`` at both ends. If the path is too short for
    two full ramps the ramps are shortened.

    Returns sigma (T,) [m], sigma' (T,) [m/s], sigma'' (T,) [m/s^2], arrival time [s].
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


def curvature_limited_profile(path, speed: float, ease_s: float, t: np.ndarray,
                              a_lat: float, step_m: float = 0.02
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """Speed profile of the reference point on routes whose corners are too tight for
    ``speed``: v(sigma) <= sqrt(a_lat / |curvature|), with forward / backward passes at the
    tangential acceleration ``speed / ease_s`` (also the start and goal ramps, linear here).

    Returns (sigma, sigma', sigma'', arrival time) like :func:`reference_profile`, or None
    when no corner needs it (then the smoothstep profile is used unchanged).
    """
    L = float(path.length)
    m = max(2, int(math.ceil(L / step_m)) + 1)
    sg = np.linspace(0.0, L, m)
    kap = np.abs(path.curvature(sg))
    with np.errstate(divide="ignore"):
        vlim = np.minimum(speed, np.sqrt(a_lat / np.maximum(kap, 1e-12)))
    if float(vlim.min()) >= speed * (1.0 - 1e-9):
        return None
    a_t = speed / ease_s if ease_s > 0 else speed
    ds = np.diff(sg)
    v = vlim.copy()
    v[0] = 0.0
    v[-1] = 0.0
    for i in range(m - 1):                      # forward: accelerate at most a_t
        v[i + 1] = min(v[i + 1], math.sqrt(v[i] * v[i] + 2.0 * a_t * ds[i]))
    for i in range(m - 2, -1, -1):              # backward: decelerate at most a_t
        v[i] = min(v[i], math.sqrt(v[i + 1] * v[i + 1] + 2.0 * a_t * ds[i]))
    tg = np.concatenate([[0.0], np.cumsum(2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-12))])
    t = np.asarray(t, float)
    sig = np.interp(t, tg, sg)
    sd = np.interp(t, tg, v)
    sdd = np.gradient(sd, t) if len(t) > 1 else np.zeros_like(t)
    return sig, sd, sdd, float(tg[-1])


@dataclass(frozen=True)
class Plan:
    """The nominal formation on the control grid (precomputed before the loop).

    t : (K,) [s]; sigma, s : (K,) smooth / polyline arc length [m]; heading : (K,) [rad];
    ref_p, ref_v, ref_a : (K, 2) reference point [m], [m/s], [m/s^2];
    rel : (K, N, 2) offsets relative to the RV's, formation frame [m];
    slot, slot_v : (K, N, 2) world-frame slots R(h) rel and their rates [m], [m/s];
    a_ff : (K, N, 2) acceleration of ref_p + slot [m/s^2]; segment : (K,) int;
    t_arrive : arrival time of the reference point [s];
    heading_sigma_s : width of the frame-heading smoothing used [s];
    corner_slowdown : whether the reference point slows in corners;
    offset_sigma_s : width of the time smoothing of the offsets used [s] (0: none);
    t_assembled : end of the assembly phase [s] (0: every vehicle starts on its slot).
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
    heading_sigma_s: float = 0.0
    corner_slowdown: bool = False
    offset_sigma_s: float = 0.0
    t_assembled: float = 0.0


def build_plan(schedule, ids: tuple[int, ...], rv: int, speed: float, dt: float,
               duration_s: float, ease_s: float, *, max_accel: float | np.ndarray = 3.0,
               max_speed: float | np.ndarray = 4.0, accel_frac: float = 1.0,
               speed_frac: float = 0.95, heading_sigma_s: float | None = None,
               offset_sigma_s: float | None = None, starts: np.ndarray | None = None) -> Plan:
    """Precompute the nominal formation for vehicles ``ids`` (row order) with RV row ``rv``
    on the grid t = k dt, k = 0..K-1, K = floor(duration_s / dt) + 1.

    Feasibility (our addition; the schedule's rigid frame turns on 2.5 m fillets and blends
    shapes over a few metres, which can ask vehicles for more than they can do): the frame
    heading and, if needed, the offsets are smoothed in time by zero-phase Gaussians. Of
    the widths in :data:`HEADING_SIGMAS_S` x (0, :data:`OFFSET_SIGMAS_S`) the smallest
    heading width, then the smallest offset width, that keep every nominal acceleration
    <= ``accel_frac`` x min(max_accel) and speed <= ``speed_frac`` x min(max_speed) are
    chosen (small widths stay close to the schedule's rigid positions, which the planner
    validated); ``heading_sigma_s`` / ``offset_sigma_s`` force a width. The feed-forward is
    finally clipped to :data:`FF_CLIP_FRAC` x max_accel.

    ``starts`` (N, 2) [m], NaN rows for vehicles that start on their slot: vehicles placed
    elsewhere first *assemble* into the schedule's first shape while the reference point
    waits at the route's start (:func:`with_assembly`); the whole plan is then shifted by
    the assembly time.
    """
    path = schedule.path()
    K = int(math.floor(duration_s / dt + 1e-9)) + 1
    t = np.arange(K) * dt
    a_lat = LATERAL_ACCEL_FRAC * float(np.min(max_accel))
    prof = curvature_limited_profile(path, speed, ease_s, t, a_lat)
    slowed = prof is not None
    sig, sd, sdd, t_arr = prof if prof is not None else reference_profile(path.length, speed, ease_s, t)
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
    rel = offs - offs[:, rv:rv + 1, :]
    hu = np.unwrap(h)
    rel0 = rel
    a_budget = accel_frac * float(np.min(max_accel))
    v_budget = speed_frac * float(np.min(max_speed))
    hs = (heading_sigma_s,) if heading_sigma_s is not None else HEADING_SIGMAS_S
    os_ = (offset_sigma_s,) if offset_sigma_s is not None else (0.0,) + OFFSET_SIGMAS_S

    def candidate(sh: float, so: float, step: int):
        return _smoothed(hu, rel0, ref_v, ref_a, dt, sh, so, step, a_budget, v_budget)

    # search on a 3x coarser grid: the smallest heading width, then the smallest offset
    # width, that make the nominal feasible (smaller widths = closer to the rigid schedule)
    step = 3 if len(t) >= 30 else 1
    choice, least = None, None
    for sh in hs:
        for so in os_:
            viol = candidate(sh, so, step)[0]
            if least is None or viol < least[0]:
                least = (viol, sh, so)
            if viol <= 1.0:
                choice = (sh, so)
                break
        if choice is not None:
            break
    assert least is not None                 # hs and os_ are never empty
    chosen, offs_sigma = choice if choice is not None else least[1:]
    _, hf, rel, slot, slot_v, a_ff = candidate(chosen, offs_sigma, 1)
    # guard: the feed-forward alone never asks for more than FF_CLIP_FRAC x max_accel
    an = np.hypot(a_ff[..., 0], a_ff[..., 1])
    a_ff = a_ff * np.minimum(1.0, FF_CLIP_FRAC * float(np.min(max_accel)) / np.maximum(an, 1e-12))[..., None]
    seg = schedule.segment_index(s)
    plan = Plan(t, sig, s, np.arctan2(np.sin(hf), np.cos(hf)), ref_p, ref_v, ref_a, rel, slot,
                slot_v, a_ff, np.asarray(seg, int), t_arr, float(chosen), bool(slowed),
                float(offs_sigma))
    if starts is not None:
        plan = with_assembly(plan, starts, rv, dt, max_accel=max_accel, max_speed=max_speed)
    return plan


def _smoothed(hu: np.ndarray, rel0: np.ndarray, ref_v: np.ndarray, ref_a: np.ndarray,
              dt: float, sh: float, so: float, step: int, a_budget: float, v_budget: float):
    """The nominal slots for frame-heading and offset smoothing widths (sh, so) [s] on
    every ``step``-th sample, and how far they exceed the budgets (max of the nominal
    acceleration / a_budget and speed / v_budget; <= 1: feasible)."""
    d = dt * step
    hh, rr = hu[::step], rel0[::step]
    hf = _gaussian(hh, sh / d) if sh > 0 and len(hh) >= 3 else hh
    rl = _gaussian(rr, so / d) if so > 0 and len(rr) >= 3 else rr
    slot, slot_v, slot_a = _slots(rl, hf, d)
    a_ff = ref_a[::step, None, :] + slot_a
    v_nom = ref_v[::step, None, :] + slot_v
    viol = max(float(np.max(np.hypot(a_ff[..., 0], a_ff[..., 1]), initial=0.0)) / a_budget,
               float(np.max(np.hypot(v_nom[..., 0], v_nom[..., 1]), initial=0.0)) / v_budget)
    return viol, hf, rl, slot, slot_v, a_ff


#: Assembly: vehicles that do not start on their slot move there along straight lines with a
#: quintic (rest-to-rest) profile whose peak acceleration is at most this fraction of their
#: max_accel and whose peak speed is at most ASSEMBLY_SPEED_FRAC of their max_speed
#: (tests/executor/test_exec_assembly.py: 0 entries from corner and harbour starts).
ASSEMBLY_ACCEL_FRAC = 0.25
ASSEMBLY_SPEED_FRAC = 0.5
#: A start closer to its slot than this [m] needs no assembly.
ASSEMBLY_MIN_M = 0.01


def assembly_time(d: np.ndarray, max_accel: np.ndarray, max_speed: np.ndarray) -> float:
    """Shortest common assembly time [s] for distances ``d`` (N,) [m]: the quintic profile
    has peak acceleration 10 d / (sqrt(3) T^2) and peak speed 15 d / (8 T)."""
    d = np.asarray(d, float)
    if not len(d) or float(d.max()) < ASSEMBLY_MIN_M:
        return 0.0
    ta = np.sqrt(10.0 / math.sqrt(3.0) * d / (ASSEMBLY_ACCEL_FRAC * max_accel))
    tv = 15.0 / 8.0 * d / (ASSEMBLY_SPEED_FRAC * max_speed)
    return float(np.max(np.maximum(ta, tv)))


def with_assembly(plan: Plan, starts: np.ndarray, rv: int, dt: float, *,
                  max_accel: float | np.ndarray = 3.0, max_speed: float | np.ndarray = 4.0
                  ) -> Plan:
    """Prepend an assembly phase to ``plan``: the reference point waits at the route's start
    while every vehicle with a start (``starts`` (N, 2) [m], NaN rows: on its slot; ``rv``
    the RV's row) moves to its first slot on a straight line with a quintic profile; the rest
    of the plan follows, shifted by the assembly time (rounded up to the control grid; the
    grid keeps its length). Unchanged when every start is within :data:`ASSEMBLY_MIN_M` of its slot.
    """
    starts = np.asarray(starts, float).reshape(plan.slot.shape[1], 2)
    n = starts.shape[0]
    p0 = plan.ref_p[0][None, :] + plan.slot[0]
    given = np.isfinite(starts).all(axis=1)
    delta = np.where(given[:, None], starts - p0, 0.0)
    d = np.hypot(delta[:, 0], delta[:, 1])
    am = np.broadcast_to(np.asarray(max_accel, float), (n,))
    vm = np.broadcast_to(np.asarray(max_speed, float), (n,))
    T = assembly_time(d, am, vm)
    if T <= 0.0:
        return plan
    m = int(math.ceil(T / dt - 1e-9))
    T = m * dt
    K = len(plan.t)
    src = np.maximum(np.arange(K) - m, 0)

    def shift(x: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(x[src])

    u = np.clip(np.arange(K) * dt / T, 0.0, 1.0)
    # remaining fraction of the displacement and its derivatives (quintic rest-to-rest)
    g = 1.0 - (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5)
    gd = -(30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / T
    gdd = -(60 * u - 180 * u ** 2 + 120 * u ** 3) / (T * T)
    phase = np.arange(K) < m
    slot = shift(plan.slot)
    slot_v = shift(plan.slot_v)
    a_ff = shift(plan.a_ff)
    # while the reference point waits, the first slots stand still: only the assembly moves
    slot[phase] += g[phase, None, None] * delta[None]
    slot_v[phase] = gd[phase, None, None] * delta[None]
    a_ff[phase] = gdd[phase, None, None] * delta[None]
    ref_v, ref_a = shift(plan.ref_v), shift(plan.ref_a)
    ref_v[phase] = 0.0
    ref_a[phase] = 0.0
    rel = shift(plan.rel)
    h0 = float(plan.heading[0])
    c, s_ = math.cos(h0), math.sin(h0)
    # the formation-frame offsets during assembly: where the vehicles are meant to be
    world = slot[phase] - slot[phase][:, rv:rv + 1, :]
    rel[phase] = np.stack([c * world[..., 0] + s_ * world[..., 1],
                           -s_ * world[..., 0] + c * world[..., 1]], -1)
    return Plan(plan.t, shift(plan.sigma), shift(plan.s), shift(plan.heading), shift(plan.ref_p),
                ref_v, ref_a, rel, slot, slot_v, a_ff,
                shift(plan.segment), plan.t_arrive + T, plan.heading_sigma_s,
                plan.corner_slowdown, plan.offset_sigma_s, T)



#: The reference point slows in corners so that its lateral acceleration stays below this
#: fraction of the smallest max_accel (paper route: 2.5 m fillets at 2.058 m/s need 0.56).
LATERAL_ACCEL_FRAC = 0.6

#: The feed-forward acceleration is clipped to this fraction of the smallest max_accel.
FF_CLIP_FRAC = 0.8

#: Candidate widths of the time smoothing of the formation offsets [s] (used only when a
#: shape change is too fast for the budget; the controller's anti-windup does not recover
#: when the feed-forward alone saturates it).
OFFSET_SIGMAS_S = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0)

#: Candidate widths of the frame-heading smoothing [s], smallest first.
HEADING_SIGMAS_S = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0)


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


def _slots(rel: np.ndarray, h: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame slots R(h) rel (K, N, 2) and their first / second time derivatives."""
    c, sn = np.cos(h)[:, None], np.sin(h)[:, None]
    slot = np.stack([c * rel[..., 0] - sn * rel[..., 1], sn * rel[..., 0] + c * rel[..., 1]], -1)
    if len(h) < 3:
        return slot, np.zeros_like(slot), np.zeros_like(slot)
    slot_v = np.gradient(slot, dt, axis=0)
    slot_a = np.gradient(slot_v, dt, axis=0)
    return slot, slot_v, slot_a


def nominal_positions(schedule, ids: tuple[int, ...], rv: int, speed: float, *,
                      max_accel: float | np.ndarray = 3.0, max_speed: float | np.ndarray = 4.0,
                      dt: float = CONTROL_DT_S, ease_s: float = EASE_S, step_m: float = 0.1
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the executor's nominal formation puts every vehicle, sampled along the route.

    Builds the plan the executor builds (:func:`build_plan` on the grid t = k dt, to the
    reference point's arrival) and keeps the samples nearest to smooth arc lengths at most
    ``step_m`` apart (plus the last one).

    Returns
    -------
    sigma, s : (K,) smooth / polyline arc length of the reference point [m];
    positions : (K, N, 2) nominal positions ref_p + slot [m], rows in ``ids`` order.
    """
    path = schedule.path()
    L = float(path.length)
    a_lat = LATERAL_ACCEL_FRAC * float(np.min(max_accel))
    t_guess = L / speed + 2.0 * ease_s
    grid = np.arange(int(math.ceil(t_guess / dt)) + 1) * dt
    prof = curvature_limited_profile(path, speed, ease_s, grid, a_lat)
    t_arr = prof[3] if prof is not None else reference_profile(L, speed, ease_s, grid[:1])[3]
    plan = build_plan(schedule, tuple(ids), rv, speed, dt, t_arr + dt, ease_s,
                      max_accel=max_accel, max_speed=max_speed)
    k = max(2, int(math.ceil(L / step_m - 1e-9)) + 1)
    idx = np.unique(np.minimum(np.searchsorted(plan.sigma, np.linspace(0.0, L, k)),
                               len(plan.t) - 1))
    pos = plan.ref_p[idx, None, :] + plan.slot[idx]
    return plan.sigma[idx], plan.s[idx], pos


#: Assembly paths must keep every pair this much beyond the danger-entry distance and every
#: vehicle this much beyond its danger radius from obstacles and bounds [m] (the scheduler's
#: tracking margin).
ASSEMBLY_MARGIN_M = 0.25


def vehicle_starts(mission, ids: tuple[int, ...]) -> np.ndarray | None:
    """(N, 2) explicit start positions [m] of the vehicles that take part in the assembly
    (NaN rows: on their slot), in ``ids`` order, or None when no vehicle has one. A vehicle
    that joins later (a ``join`` fault) waits at its start instead and is not assembled."""
    joining = {f.vehicle for f in mission.faults if f.kind == "join"}
    starts = np.full((len(ids), 2), np.nan)
    for k, vid in enumerate(ids):
        st = mission.vehicle(vid).start
        if st is not None and vid not in joining:
            starts[k] = st
    return starts if np.isfinite(starts).any() else None


def assembly_conflict(plan: Plan, ids: tuple[int, ...], radius: np.ndarray,
                      danger_radius: np.ndarray, mp) -> str | None:
    """Check the assembly phase of ``plan`` (positions ref_p + slot while t < t_assembled):
    no pair closer than max(danger_i + radius_j, danger_j + radius_i) + ASSEMBLY_MARGIN_M,
    no vehicle within its danger radius + ASSEMBLY_MARGIN_M of an obstacle or the bounds of
    map ``mp``. Returns a one-line description of the first conflict, or None."""
    m = int(np.searchsorted(plan.t, plan.t_assembled - 1e-9)) + 1 if plan.t_assembled > 0 else 0
    if m == 0:
        return None
    pos = plan.ref_p[:m, None, :] + plan.slot[:m]                  # (m, N, 2)
    rd = np.asarray(danger_radius, float)
    r = np.asarray(radius, float)
    n = len(ids)
    if n > 1:
        need = np.maximum(rd[:, None] + r[None, :], rd[None, :] + r[:, None]) + ASSEMBLY_MARGIN_M
        iu = np.triu_indices(n, 1)
        for k0 in range(0, m, 256):
            blk = pos[k0:k0 + 256]
            d = np.hypot(*(blk[:, iu[0]] - blk[:, iu[1]]).transpose(2, 0, 1))
            bad = np.argwhere(d < need[iu][None, :])
            if len(bad):
                k, q = bad[0]
                a, b = ids[iu[0][q]], ids[iu[1][q]]
                return (f"vehicles {a} and {b} would come {d[k, q]:.2f} m apart (need "
                        f"{need[iu][q]:.2f} m) at t = {plan.t[k0 + k]:.1f} s while assembling "
                        f"from their start positions; move their starts")
    flat = pos.reshape(-1, 2)
    xmin, ymin, xmax, ymax = mp.bounds
    clr = np.minimum.reduce([flat[:, 0] - xmin, xmax - flat[:, 0], flat[:, 1] - ymin, ymax - flat[:, 1]])
    if mp.obstacles:
        clr = np.minimum(clr, mp.distance(flat))
    margin = clr.reshape(m, n) - rd[None, :] - ASSEMBLY_MARGIN_M
    bad = np.argwhere(margin < 0)
    if len(bad):
        k, i = bad[0]
        x, y = pos[k, i]
        return (f"vehicle {ids[i]} would pass within {clr.reshape(m, n)[k, i]:.2f} m of an "
                f"obstacle or the map bounds at ({x:.1f}, {y:.1f}), t = {plan.t[k]:.1f} s, while "
                f"assembling from its start position (needs {rd[i] + ASSEMBLY_MARGIN_M:.2f} m); "
                f"move its start")
    return None
