"""Plans and checks how a fleet assembles from safe start positions into its first formation slots.
Pure numpy on the control grid: must not import ompl, fcl, numba, pybullet or executor.*."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from formats.errors import PlanningError

if TYPE_CHECKING:
    from formats.maps import Map

__all__ = ["ASSEMBLY_ACCEL_FRAC", "ASSEMBLY_SPEED_FRAC", "ASSEMBLY_MARGIN_M", "ASSEMBLY_MIN_M",
           "WAIT_STEP_S", "DETOUR_OFFSETS_M", "MAX_ORDERS", "PLAN_SLACK_M", "AssemblyPlan", "separation_m",
           "unsafe_starts", "simultaneous_plan", "plan_assembly", "assembly_conflict"]

#: Peak acceleration / max_accel on assembly paths (tests/executor/test_exec_assembly.py: 0 entries).
ASSEMBLY_ACCEL_FRAC = 0.25
#: Peak speed / max_speed on assembly paths (tests/executor/test_exec_assembly.py: 0 entries).
ASSEMBLY_SPEED_FRAC = 0.5
#: Danger-distance margin [m] (test_exec_assembly.py::test_corner_start_assembles_and_flies_without_entries).
ASSEMBLY_MARGIN_M = 0.25
#: No assembly below this distance [m] (test_exec_assembly.py::test_starts_on_the_slots_change_nothing).
ASSEMBLY_MIN_M = 0.01
#: Departure grid [s] of the sequenced assembly (test_assembly.py::test_packed_grid_in_a_corner_assembles).
WAIT_STEP_S = 0.25
#: Detour control-point offsets [m], both sides (test_assembly.py::test_detour_around_an_occupied_slot).
DETOUR_OFFSETS_M = (2.0, 4.0, 6.0, 9.0)
#: Priority orders tried at most (test_assembly.py::test_corridor_fleets_assemble: seeds 0-19 need <= 3).
MAX_ORDERS = 16
#: Extra distance [m] kept while moving, for between samples (test_assembly.py: 1/240 s dense re-checks).
PLAN_SLACK_M = 0.02

_G1_PEAK = 15.0 / 8.0               # peak of the quintic's first derivative (u = 1/2)
_G2_PEAK = 10.0 / math.sqrt(3.0)    # peak |second derivative| (u = (3 -+ sqrt 3) / 6)


# --------------------------------------------------------------------------- motion model

def _quintic_derivatives(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and second derivatives with respect to u of g = 10u^3 - 15u^4 + 6u^5."""
    w = 1.0 - u
    return 30.0 * u * u * w * w, 60.0 * u * w * (1.0 - 2.0 * u)


def _evaluate(s: np.ndarray, c: np.ndarray, e: np.ndarray, dep: np.ndarray, dur: np.ndarray,
              t: np.ndarray, derivatives: bool = True
              ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray]:
    """Positions, velocities, accelerations (K, N, 2) (None without ``derivatives``) and path
    parameters u (K, N) of vehicles on quadratic Bezier curves s -> c -> e, timed by the
    quintic from ``dep`` over ``dur`` (rows with dur = 0 rest at e)."""
    t = np.asarray(t, float).reshape(-1)
    moving = dur > 0.0
    T = np.where(moving, dur, 1.0)
    u = np.where(moving[None, :], np.clip((t[:, None] - dep[None, :]) / T[None, :], 0.0, 1.0), 1.0)
    u2 = u * u
    g = u2 * u * (10.0 + u * (6.0 * u - 15.0))
    h = 1.0 - g
    G, Hh = g[..., None], h[..., None]
    p = (Hh * Hh) * s + (2.0 * G * Hh) * c + (G * G) * e
    if not derivatives:
        return p, None, None, u
    g1, g2 = _quintic_derivatives(u)
    dB = (2.0 * Hh) * (c - s) + (2.0 * G) * (e - c)
    ddB = 2.0 * (s - 2.0 * c + e)
    gd = (g1 / T)[..., None]
    gdd = (g2 / (T * T))[..., None]
    return p, dB * gd, ddB * (gd * gd) + dB * gdd, u


def _peak_time(bmax: np.ndarray | float, b2: np.ndarray | float, max_accel: np.ndarray | float,
               max_speed: np.ndarray | float) -> np.ndarray:
    """Shortest duration [s] of a quintic-timed curve with |B'| <= bmax and |B''| = b2 [m]:
    peak speed 15/8 bmax / T, peak acceleration (225/64 b2 + 10/sqrt(3) bmax) / T^2."""
    bmax, b2 = np.asarray(bmax, float), np.asarray(b2, float)
    a_lim = ASSEMBLY_ACCEL_FRAC * np.asarray(max_accel, float)
    ta = np.sqrt((_G2_PEAK * bmax + _G1_PEAK * _G1_PEAK * b2) / a_lim)
    tv = _G1_PEAK * bmax / (ASSEMBLY_SPEED_FRAC * np.asarray(max_speed, float))
    return np.maximum(ta, tv)


def _steps(T: float, dt: float) -> int:
    """Duration T [s] rounded up to the control grid, in periods."""
    return int(math.ceil(float(T) / dt - 1e-9))


def _curve(s: np.ndarray, e: np.ndarray, offset: float) -> tuple[np.ndarray, float, float]:
    """Control point of the curve s -> e bulging ``offset`` [m] to the left of the line (0: the
    straight line), and its bounds max |B'| and |B''| [m]."""
    mid = 0.5 * (s + e)
    d = e - s
    L = float(np.hypot(d[0], d[1]))
    if offset == 0.0 or L == 0.0:
        return mid, L, 0.0
    c = mid + offset * np.array([-d[1], d[0]]) / L
    bmax = 2.0 * max(float(np.hypot(*(c - s))), float(np.hypot(*(e - c))))
    return c, bmax, float(2.0 * np.hypot(*(s - 2.0 * c + e)))


@dataclass(frozen=True, eq=False)
class AssemblyPlan:
    """Timed assembly paths of N vehicles (rows in the caller's vehicle order).

    Vehicle i sits at ``starts[i]`` until ``depart[i]``, follows the quadratic Bezier curve
    starts -> control -> slots timed by the quintic rest-to-rest profile over ``duration[i]``,
    then rests at ``slots[i]``. Rows with ``moving`` False sit on their slot throughout.

    Attributes
    ----------
    starts, slots, control : (N, 2) float [m]; starts of non-moving rows equal their slots;
        a straight path has its control point at the midpoint.
    depart, duration : (N,) float [s], multiples of the control period (0 for non-moving rows).
    t_end : float [s], when the last vehicle arrives (0 when nobody moves).
    moving : (N,) bool.
    method : "none" (nobody moves), "simultaneous" (all straight, departing at 0 with one
        common duration) or "sequenced" (prioritized planning).
    """

    starts: np.ndarray
    slots: np.ndarray
    control: np.ndarray
    depart: np.ndarray
    duration: np.ndarray
    t_end: float
    moving: np.ndarray
    method: str = "sequenced"

    def state(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact position, velocity and acceleration at times ``t``.

        Parameters
        ----------
        t : (K,) float [s] (a scalar is one time).

        Returns
        -------
        p, v, a : (K, N, 2) float [m], [m/s], [m/s^2].
        """
        dur = np.where(self.moving, self.duration, 0.0)
        p, v, a, _ = _evaluate(self.starts, self.control, self.slots, self.depart, dur,
                               np.atleast_1d(np.asarray(t, float)))
        assert v is not None and a is not None
        return p, v, a

    def positions(self, t: np.ndarray | float) -> np.ndarray:
        """Positions at times ``t``: the ``p`` of :meth:`state`.

        Parameters
        ----------
        t : (K,) float [s] (a scalar is one time).

        Returns
        -------
        (K, N, 2) float [m].
        """
        dur = np.where(self.moving, self.duration, 0.0)
        return _evaluate(self.starts, self.control, self.slots, self.depart, dur,
                         np.atleast_1d(np.asarray(t, float)), derivatives=False)[0]


# --------------------------------------------------------------------------- safety

def separation_m(radius: np.ndarray, danger: np.ndarray) -> np.ndarray:
    """Distance two vehicles must keep during assembly.

    Parameters
    ----------
    radius, danger : (N,) float [m], body and danger radii.

    Returns
    -------
    (N, N) float [m]: max(danger_i + radius_j, danger_j + radius_i) + ASSEMBLY_MARGIN_M.
    """
    r = np.asarray(radius, float).reshape(-1)
    rd = np.asarray(danger, float).reshape(-1)
    return np.maximum(rd[:, None] + r[None, :], rd[None, :] + r[:, None]) + ASSEMBLY_MARGIN_M


def _clearance(mp: Map, pts: np.ndarray) -> np.ndarray:
    """Signed distance [m] of points (..., 2) to the nearest obstacle or map bound."""
    pts = np.asarray(pts, float)
    xmin, ymin, xmax, ymax = mp.bounds
    clr = np.minimum(np.minimum(pts[..., 0] - xmin, xmax - pts[..., 0]),
                     np.minimum(pts[..., 1] - ymin, ymax - pts[..., 1]))
    if mp.obstacles and pts.size:
        clr = np.minimum(clr, mp.distance(pts))
    return clr


def _local_map(mp: Map, pts: np.ndarray, need: float) -> Map:
    """``mp`` with only the obstacles that can come within ``need`` [m] of the bounding box of
    ``pts`` (..., 2) (each obstacle's distance is 1-Lipschitz: taken at the box centre, minus
    the half diagonal); distances below ``need`` inside the box are unchanged."""
    if not mp.obstacles:
        return mp
    pts = np.asarray(pts, float).reshape(-1, 2)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, reach = 0.5 * (lo + hi), 0.5 * float(np.hypot(*(hi - lo)))
    keep = tuple(ob for ob in mp.obstacles if float(ob.distance(centre[None])[0]) - reach < need)
    return mp if len(keep) == len(mp.obstacles) else replace(mp, obstacles=keep)


def _block_spans(cum: np.ndarray, heads: np.ndarray, size: int) -> np.ndarray:
    """Polyline length [m] from each block head to the block's last sample (blocks of ``size``
    consecutive samples; cum: cumulative lengths): no sample of the block is farther from its
    head."""
    return cum[np.minimum(heads + size - 1, len(cum) - 1)] - cum[heads]


def _cumlen(pts: np.ndarray) -> np.ndarray:
    """Cumulative polyline length [m] along samples (L, 2), starting at 0."""
    if len(pts) < 2:
        return np.zeros(len(pts))
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])


#: Block sizes [samples] of the coarse-to-fine obstacle bounds (test_assembly.py: dense re-checks).
_BLOCKS = (128, 16, 1)


def _path_clearance(mp: Map, pts: np.ndarray, need: float) -> np.ndarray:
    """Clearance [m] of consecutive samples ``pts`` (L, 2) of one path to obstacles and bounds:
    exact wherever it is below ``need`` [m], elsewhere a lower bound >= ``need``. The obstacle
    distance is 1-Lipschitz: it is evaluated at the path's bounding-box centre, then on block
    heads of :data:`_BLOCKS`, and refined only in the blocks whose head distance minus the
    block's polyline length is below ``need``."""
    pts = np.asarray(pts, float).reshape(-1, 2)
    L = len(pts)
    xmin, ymin, xmax, ymax = mp.bounds
    out = np.minimum(np.minimum(pts[:, 0] - xmin, xmax - pts[:, 0]),
                     np.minimum(pts[:, 1] - ymin, ymax - pts[:, 1]))
    if not mp.obstacles or not L:
        return out
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    reach = 0.5 * float(np.hypot(*(hi - lo)))
    centre = float(mp.distance(0.5 * (lo + hi)[None])[0])
    if centre - reach >= need:
        return np.minimum(out, centre - reach)
    cum = _cumlen(pts)
    obst = np.empty(L)
    heads = np.arange(0, L, _BLOCKS[0])
    for k, size in enumerate(_BLOCKS):
        d = mp.distance(pts[heads])
        if size == 1:
            obst[heads] = d
            break
        low = d - _block_spans(cum, heads, size)
        idx = (heads[:, None] + np.arange(size)[None, :]).ravel()
        inside = idx < L
        obst[idx[inside]] = np.repeat(low, size)[inside]
        near = heads[low < need]
        sub = _BLOCKS[k + 1]
        heads = (near[:, None] + np.arange(0, size, sub)[None, :]).ravel()
        heads = heads[heads < L]
        if not len(heads):
            break
    return np.minimum(out, obst)


def _obstacle_need(clr_start: np.ndarray, danger: np.ndarray, extra: float = 0.0) -> np.ndarray:
    """Clearance [m] each vehicle keeps from obstacles and bounds during assembly: its danger
    radius + ASSEMBLY_MARGIN_M (+ ``extra``), or less if its start (clearance ``clr_start``
    [m]) is already closer: a safe start is >= the danger radius away, and the vehicle never
    gets closer than it starts (to 1 nm, for the rounding of positions along the way)."""
    return np.minimum(np.asarray(danger, float) + ASSEMBLY_MARGIN_M + extra, clr_start - 1e-9)


@dataclass(frozen=True)
class _Ground:
    """Clearances [m] of the (effective) starts and the slots, and the map reduced to the
    obstacles that can matter in the assembly area."""

    clr_start: np.ndarray
    clr_slot: np.ndarray
    mp: Map


def _ground(mp: Map, starts: np.ndarray, slots: np.ndarray, area: np.ndarray, need: float) -> _Ground:
    """Clearances of ``starts`` and ``slots`` (N, 2) [m] and ``mp`` reduced to the obstacles
    that can come within ``need`` [m] of the bounding box of ``area`` (..., 2) [m]."""
    n = len(starts)
    clr = _clearance(mp, np.concatenate([starts, slots]))
    return _Ground(clr[:n], clr[n:], _local_map(mp, area, need))


def _rows(starts: np.ndarray, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    slots = np.asarray(slots, float).reshape(-1, 2)
    starts = np.asarray(starts, float).reshape(slots.shape)
    given = np.isfinite(starts).all(axis=1)
    return np.where(given[:, None], starts, slots), slots, given


def unsafe_starts(starts: np.ndarray, slots: np.ndarray, radius: np.ndarray, danger: np.ndarray,
                  mp: Map, ids: Sequence[int]) -> str | None:
    """Whether the explicit starts are safe places to wait.

    A start is safe when it is at least :func:`separation_m` from every other vehicle's start
    (a vehicle without a start begins on its slot) and at least its danger radius from every
    obstacle and the map bounds.

    Parameters
    ----------
    starts : (N, 2) float [m]; NaN rows: the vehicle begins on its slot.
    slots : (N, 2) float [m], first formation slots.
    radius, danger : (N,) float [m].
    mp : the map (obstacles, bounds).
    ids : N vehicle ids, for the message.

    Returns
    -------
    One line naming the vehicles and what to change, or None when every start is safe.
    """
    eff, _, given = _rows(starts, slots)
    clr = np.full(len(eff), np.inf)
    if given.any():
        clr[given] = _clearance(mp, eff[given])
    return _unsafe(eff, given, separation_m(radius, danger), clr, danger, ids)


def _unsafe(eff: np.ndarray, given: np.ndarray, need: np.ndarray, clr: np.ndarray,
            danger: np.ndarray, ids: Sequence[int]) -> str | None:
    """:func:`unsafe_starts` on effective starts ``eff`` (N, 2) [m] (``given``: explicit),
    separations ``need`` (N, N) [m] and start clearances ``clr`` (N,) [m]."""
    diff = eff[:, None, :] - eff[None, :, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    bad = np.triu(dist < need, 1) & (given[:, None] | given[None, :])
    if bad.any():
        i, j = (int(x) for x in np.argwhere(bad)[0])
        more = int(bad.sum()) - 1
        tail = f" ({more} more pair{'s' if more > 1 else ''} too close)" if more else ""
        if given[i] and given[j]:
            return (f"vehicles {ids[i]} and {ids[j]} start {dist[i, j]:.2f} m apart (need at least "
                    f"{need[i, j]:.2f} m){tail}; move their starts")
        k, o = (i, j) if given[i] else (j, i)
        return (f"vehicle {ids[k]} starts {dist[i, j]:.2f} m from vehicle {ids[o]}, which begins on "
                f"its slot (need at least {need[i, j]:.2f} m){tail}; move its start")
    if given.any():
        rd = np.asarray(danger, float).reshape(-1)
        low = np.flatnonzero(given & (clr < rd))
        if len(low):
            i = int(low[0])
            where = (f"{clr[i]:.2f} m from an obstacle or the map bounds" if clr[i] >= 0 else
                     f"{-clr[i]:.2f} m inside an obstacle or beyond the map bounds")
            return (f"vehicle {ids[i]} starts {where} (needs at least its danger radius "
                    f"{rd[i]:.2f} m); move its start")
    return None


def _slot_problem(slots: np.ndarray, need: np.ndarray, clr: np.ndarray, obs: np.ndarray,
                  ids: Sequence[int]) -> str | None:
    """The first slots (N, 2) [m] too close to each other (separations ``need`` (N, N) [m]) or
    closer to an obstacle than ``obs`` (N,) [m] (slot clearances ``clr`` (N,) [m]): the vehicles
    rest there at the end of the assembly. One line, or None."""
    diff = slots[:, None, :] - slots[None, :, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    bad = np.argwhere(np.triu(dist < need, 1))
    if len(bad):
        i, j = (int(x) for x in bad[0])
        return (f"vehicles {ids[i]} and {ids[j]} have first slots {dist[i, j]:.2f} m apart (need at "
                f"least {need[i, j]:.2f} m to assemble); the formation's first shape is too tight")
    low = np.flatnonzero(clr < obs)
    if len(low):
        i = int(low[0])
        return (f"vehicle {ids[i]}'s first slot is {clr[i]:.2f} m from an obstacle or the map bounds "
                f"(needs {obs[i]:.2f} m); the formation's first shape does not fit at the map's start")
    return None


# --------------------------------------------------------------------------- the check

def assembly_conflict(plan: AssemblyPlan, radius: np.ndarray, danger: np.ndarray, mp: Map,
                      ids: Sequence[int], dt: float = 1.0 / 60.0) -> str | None:
    """Check an assembly on the control grid t = k dt, k = 0..ceil(t_end / dt).

    No pair may come closer than :func:`separation_m`; no vehicle may come within its danger
    radius + ASSEMBLY_MARGIN_M of an obstacle or the map bounds (or closer than its start is,
    when the start is already inside that band).

    Parameters
    ----------
    plan : the assembly.
    radius, danger : (N,) float [m].
    mp : the map.
    ids : N vehicle ids, for the message.
    dt : control period [s].

    Returns
    -------
    One line describing the first conflict, or None: the pair that first comes too close (at
    its closest approach), else the vehicle that first comes too close to an obstacle or the
    bounds (at its closest point).
    """
    if not bool(np.any(plan.moving)):
        return None
    rd = _limits(danger, len(plan.slots))
    hull = np.concatenate([plan.starts, plan.slots, plan.control])
    g = _ground(mp, plan.starts, plan.slots, hull, float(rd.max()) + ASSEMBLY_MARGIN_M)
    return _conflict(plan, separation_m(radius, rd), _obstacle_need(g.clr_start, rd), g, ids, dt)


def _m(x: float, limit: float) -> str:
    """``x`` [m] with 2 decimals, or 3 when 2 would print it equal to ``limit``."""
    return f"{x:.3f}" if f"{x:.2f}" == f"{limit:.2f}" else f"{x:.2f}"


def _conflict(plan: AssemblyPlan, need: np.ndarray, obs: np.ndarray, g: _Ground,
              ids: Sequence[int], dt: float) -> str | None:
    """:func:`assembly_conflict` with separations ``need`` (N, N) [m], obstacle clearances
    ``obs`` (N,) [m] and the plan's ground (its map covers every path of the plan)."""
    if not bool(np.any(plan.moving)):
        return None
    mp = g.mp
    K = _steps(plan.t_end, dt) + 1
    t = np.arange(K) * dt
    p = plan.positions(t)                                           # (K, N, 2)
    n = p.shape[1]
    if n > 1:
        iu = np.triu_indices(n, 1)
        nq = need[iu]
        dd = p[:, iu[0]] - p[:, iu[1]]
        d = np.hypot(dd[..., 0], dd[..., 1])                       # (K, pairs)
        bad = np.argwhere(d < nq[None, :])
        if len(bad):
            # the pair that conflicts first, at its closest approach
            q = int(bad[0][1])
            k = int(np.argmin(d[:, q]))
            return (f"vehicles {ids[iu[0][q]]} and {ids[iu[1][q]]} would come {_m(d[k, q], nq[q])} m "
                    f"apart (need {nq[q]:.2f} m) at t = {t[k]:.1f} s while assembling from their "
                    f"start positions; move their starts")
    clr = np.empty((K, n))
    dur = np.where(plan.moving, plan.duration, 0.0)
    for i in range(n):
        if not plan.moving[i]:
            clr[:, i] = g.clr_slot[i]
            continue
        inside = (t > plan.depart[i]) & (t < plan.depart[i] + dur[i])
        clr[:, i] = np.where(t <= plan.depart[i], g.clr_start[i], g.clr_slot[i])
        clr[inside, i] = _path_clearance(mp, p[inside, i], float(obs[i]))
    bad = np.argwhere(clr < obs[None, :])
    if len(bad):
        i = int(bad[0][1])
        k = int(np.argmin(clr[:, i]))
        x, y = p[k, i]
        return (f"vehicle {ids[i]} would pass within {_m(clr[k, i], obs[i])} m of an obstacle or the map "
                f"bounds at ({x:.1f}, {y:.1f}), t = {t[k]:.1f} s, while assembling from its start "
                f"position (needs {obs[i]:.2f} m); move its start")
    return None


# --------------------------------------------------------------------------- planning

def _limits(x: np.ndarray | float, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(x, float), (n,)).astype(float)


def simultaneous_plan(starts: np.ndarray, slots: np.ndarray, max_accel: np.ndarray | float,
                      max_speed: np.ndarray | float, dt: float = 1.0 / 60.0) -> AssemblyPlan:
    """Every vehicle with a start moves at once on its straight line, all with one common
    duration (the slowest vehicle's, rounded up to the control grid), unchecked.

    Parameters
    ----------
    starts : (N, 2) float [m]; NaN rows: the vehicle begins on its slot.
    slots : (N, 2) float [m].
    max_accel, max_speed : (N,) or scalar [m/s^2], [m/s].
    dt : control period [s].

    Returns
    -------
    The plan; method "none" (nobody moves) when every start is within ASSEMBLY_MIN_M of its
    slot.
    """
    eff, slots, given = _rows(starts, slots)
    n = len(slots)
    d = np.where(given, np.hypot(eff[:, 0] - slots[:, 0], eff[:, 1] - slots[:, 1]), 0.0)
    mid = 0.5 * (eff + slots)
    if not n or float(d.max()) < ASSEMBLY_MIN_M:
        z = np.zeros(n)
        return _frozen(slots.copy(), slots, slots.copy(), z, z.copy(), 0.0, np.zeros(n, bool), "none")
    T = float(np.max(_peak_time(d, 0.0, _limits(max_accel, n), _limits(max_speed, n))))
    m = _steps(T, dt)
    dur = np.where(given, m * dt, 0.0)
    return _frozen(eff, slots, mid, np.zeros(n), dur, m * dt, given.copy(), "simultaneous")


def _frozen(starts, slots, control, depart, duration, t_end, moving, method) -> AssemblyPlan:
    arrs = [np.array(a) for a in (starts, slots, control, depart, duration, moving)]
    for a in arrs:
        a.setflags(write=False)
    return AssemblyPlan(arrs[0], arrs[1], arrs[2], arrs[3], arrs[4], float(t_end), arrs[5], method)


@dataclass
class _Path:
    """One candidate path of one vehicle, sampled at the control grid from its departure."""

    control: np.ndarray    # (2,) [m]
    m: int                 # duration [periods]
    M: np.ndarray          # (m + 1, 2) samples [m]
    inner: np.ndarray      # (m + 1,) bool: strictly between departure and arrival
    cum: np.ndarray        # (m + 1,) cumulative polyline length [m]
    clear: bool            # keeps its obstacle clearance


@dataclass
class _Fleet:
    """What the sequenced planner needs about the fleet (rows in the caller's order), and the
    candidate paths already sampled (they do not depend on the priority order)."""

    s: np.ndarray          # (N, 2) effective starts [m]
    e: np.ndarray          # (N, 2) slots [m]
    need: np.ndarray       # (N, N) separation [m]
    obs: np.ndarray        # (N,) obstacle clearance kept while moving [m], slack included
    amax: np.ndarray       # (N,) [m/s^2]
    vmax: np.ndarray       # (N,) [m/s]
    mp: Map
    dt: float              # control period [s]
    w: int                 # departure grid [periods]
    paths: dict = field(default_factory=dict)

    def path(self, i: int, offset: float) -> _Path:
        """Vehicle i's path bulging ``offset`` [m] left of its line (0: straight), sampled."""
        key = (i, offset)
        got = self.paths.get(key)
        if got is None:
            s, e = self.s[i], self.e[i]
            c, bmax, b2 = _curve(s, e, offset)
            m = max(1, _steps(float(_peak_time(bmax, b2, self.amax[i], self.vmax[i])), self.dt))
            M, _, _, u = _evaluate(s[None], c[None], e[None], np.zeros(1), np.array([m * self.dt]),
                                   np.arange(m + 1) * self.dt, derivatives=False)
            M, inner = M[:, 0], (u[:, 0] > 0.0) & (u[:, 0] < 1.0)
            clear = bool((_path_clearance(self.mp, M[inner], float(self.obs[i])) >= self.obs[i]).all())
            got = _Path(c, m, M, inner, _cumlen(M), clear)
            self.paths[key] = got
        return got


@dataclass
class _Planned:
    """The vehicles planned so far, as arrays (P planned vehicles): starts, slots [m],
    departures and durations [periods], hull boxes of their paths [m], and their moving
    samples concatenated (sample q of vehicle k at period dep_k + 1 + q, global index
    off_k + q; cumulative polyline length from each vehicle's first moving sample)."""

    idx: np.ndarray        # (P,) rows
    s: np.ndarray          # (P, 2)
    e: np.ndarray          # (P, 2)
    dep: np.ndarray        # (P,) int
    m: np.ndarray          # (P,) int
    box: np.ndarray        # (P, 2, 2): min, max corner
    Q: np.ndarray          # (L, 2)
    cq: np.ndarray         # (L,)
    off: np.ndarray        # (P,) int
    n: np.ndarray          # (P,) int: moving samples of each vehicle


def _planned(f: _Fleet, done: list[int], dep: np.ndarray, chosen: dict[int, _Path]) -> _Planned:
    idx = np.asarray(done, int)
    paths = [chosen[p] for p in done]
    Qs = [P.M[1:-1] for P in paths]
    n = np.array([len(q) for q in Qs], int)
    off = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(int) if len(n) else np.zeros(0, int)
    hull = np.stack([np.stack([f.s[p], P.control, f.e[p]]) for p, P in zip(done, paths)]) \
        if done else np.zeros((0, 3, 2))
    return _Planned(idx, f.s[idx], f.e[idx], dep[idx].astype(int), np.array([P.m for P in paths], int),
                    np.stack([hull.min(axis=1), hull.max(axis=1)], axis=1),
                    np.concatenate(Qs) if done else np.zeros((0, 2)),
                    np.concatenate([P.cum[1:-1] - P.cum[1] if len(P.cum) > 2 else np.zeros(0)
                                    for P in paths]) if done else np.zeros(0),
                    off, n)


def _moving_hits(M: np.ndarray, cm: np.ndarray, pl: _Planned, sel: np.ndarray, thr: np.ndarray,
                 cand: np.ndarray, blocks: tuple[int, ...] = (64, 8)) -> np.ndarray:
    """Which departures ``cand`` (C,) [periods] bring path samples M (m + 1, 2) (sample j at
    period s + j; cm: cumulative polyline length [m]) within ``thr`` (P,) [m] of a planned
    vehicle of ``sel`` (indices into ``pl``) while it moves.

    For each departure and vehicle the samples that meet in time are compared in blocks of
    consecutive j, coarse to fine (``blocks``): the head distance minus both polyline lengths
    over a block bounds every sample pair of the block from below, so only the blocks whose
    bound is below the threshold are split, exact distances are taken in the finest ones, and
    a departure is dropped as soon as one sample pair (a block head) is too close."""
    S = np.asarray(cand, int)
    bad = np.zeros(len(S), bool)
    sel = sel[pl.n[sel] > 0]
    if not len(S) or not len(sel):
        return bad
    m1 = len(M)
    k0, L, th = pl.dep[sel] + 1, pl.n[sel], thr[sel]
    jlo = np.maximum(k0[:, None] - S[None, :], 0)[..., None]                 # (P, C, 1)
    jhi = np.minimum(k0[:, None] - S[None, :] + L[:, None] - 1, m1 - 1)[..., None]
    heads = np.arange(0, m1, blocks[0])[None, None, :]
    J0 = np.maximum(heads, jlo)
    J1 = np.minimum(heads + blocks[0] - 1, jhi)
    ok = J0 <= J1
    pi, ci, _ = np.nonzero(ok)
    j0, j1 = J0[ok], J1[ok]
    base = pl.off[sel][pi] + S[ci] - k0[pi]            # global moving-sample index = base + j
    t = th[pi]
    for k, size in enumerate(blocks):
        if k:
            sub = j0[:, None] + np.arange(0, blocks[k - 1], size)[None, :]
            keep = sub <= j1[:, None]
            rep = keep.sum(axis=1)
            j1 = np.minimum(sub + size - 1, j1[:, None])[keep]
            j0 = sub[keep]
            ci, base, t = np.repeat(ci, rep), np.repeat(base, rep), np.repeat(t, rep)
        d = M[j0] - pl.Q[base + j0]
        head = np.hypot(d[:, 0], d[:, 1])
        bad[ci[head < t]] = True                       # the head pair itself is too close
        near = (head - (cm[j1] - cm[j0]) - (pl.cq[base + j1] - pl.cq[base + j0]) < t) & ~bad[ci]
        if not near.any():
            return bad
        ci, j0, j1, base, t = ci[near], j0[near], j1[near], base[near], t[near]
    j = np.minimum(j0[:, None] + np.arange(blocks[-1])[None, :], j1[:, None])
    d = M[j] - pl.Q[base[:, None] + j]
    hit = (d[..., 0] ** 2 + d[..., 1] ** 2 < (t * t)[:, None]).any(axis=1)
    bad[ci[hit]] = True
    return bad


def _place(f: _Fleet, i: int, pl: _Planned) -> tuple[int, _Path] | None:
    """Earliest departure [periods] and path of vehicle i against the whole timelines of the
    planned vehicles ``pl``: departures on the grid of f.w periods, the straight line first,
    then the detours; None if nothing fits.

    A planned vehicle sits at its start until its departure, moves for its duration, then
    rests on its slot. The departures that would bring i too close to it are found in closed
    form for its resting phases and from sampled distances for its moving phase."""
    s, e, w = f.s[i], f.e[i], f.w
    end = int((pl.dep + pl.m).max()) if len(pl.idx) else 0
    s_max = -(-end // w) * w
    need = f.need[i, pl.idx]
    reach = need + PLAN_SLACK_M
    # i waits at its start until it departs (<= kw) and rests on its slot from its arrival (>= kr)
    kw, kr = s_max, -1
    if len(pl.Q):
        owner = np.repeat(np.arange(len(pl.idx)), pl.n)
        hit = np.flatnonzero(np.hypot(*(pl.Q - s).T) < reach[owner])
        if len(hit):
            kw = min(kw, int((pl.dep[owner[hit]] + 1 + hit - pl.off[owner[hit]]).min()))
        hit = np.flatnonzero(np.hypot(*(pl.Q - e).T) < reach[owner])
        if len(hit):
            kr = max(kr, int((pl.dep[owner[hit]] + 1 + hit - pl.off[owner[hit]]).max()))
    if len(pl.idx):
        near = np.hypot(*(pl.e - s).T) < need
        if near.any():
            kw = min(kw, int((pl.dep + pl.m)[near].min()))
        near = np.hypot(*(pl.s - e).T) < need
        if near.any():
            kr = max(kr, int(pl.dep[near].max()))
    for off in (0.0, *(sg * o for o in DETOUR_OFFSETS_M for sg in (1.0, -1.0))):
        path = f.path(i, off)
        lo = -(-max(0, kr - path.m) // w) * w
        if lo > kw or not path.clear:
            continue
        cand = np.arange(lo, kw + 1, w)
        if not len(pl.idx):
            return int(cand[0]), path
        M, inner, cm = path.M, path.inner, path.cum
        box_lo, box_hi = M.min(axis=0), M.max(axis=0)
        sel = np.flatnonzero(((pl.box[:, 1] >= box_lo - reach[:, None])
                              & (pl.box[:, 0] <= box_hi + reach[:, None])).all(axis=1))
        bad = np.zeros(len(cand), bool)
        if len(sel):
            thr = need[sel][None, :] + PLAN_SLACK_M * inner[:, None]            # (m + 1, P)
            # a planned vehicle waits at its start for k <= dep: i's sample j there: s <= dep - j
            hs = (np.hypot(*(M[:, None, :] - pl.s[sel][None]).transpose(2, 0, 1)) < thr)
            any_s = hs.any(axis=0)
            if any_s.any():
                lim = (pl.dep[sel] - np.argmax(hs, axis=0))[any_s]
                bad |= cand <= int(lim.max())
            # it rests on its slot for k >= dep + m: s >= dep + m - j
            he = (np.hypot(*(M[:, None, :] - pl.e[sel][None]).transpose(2, 0, 1)) < thr)
            any_e = he.any(axis=0)
            if any_e.any():
                last = len(M) - 1 - np.argmax(he[::-1], axis=0)
                lim = (pl.dep[sel] + pl.m[sel] - last)[any_e]
                bad |= cand >= int(lim.min())
        # while it moves: the earliest open candidate alone first (often the answer), then the rest
        for first in (True, False):
            open_ = np.flatnonzero(~bad)
            if not len(open_):
                break
            if first:
                open_ = open_[:1]
            bad[open_] |= _moving_hits(M, cm, pl, sel, reach, cand[open_])
            if not bad[open_].all():
                return int(cand[int(open_[np.argmin(bad[open_])])]), path
    return None


#: Priority orders, tried in this sequence (test_assembly.py::test_packed_grid_in_a_corner_assembles).
_ORDER_KEYS = ("front slots", "front to front", "slots away from starts", "longest trips",
               "front of the pack", "shortest trips", "rows")


def _orders(f: _Fleet, free: np.ndarray) -> list[tuple[int, ...]]:
    """The distinct priority orders of :data:`_ORDER_KEYS` for the vehicles ``free`` (row
    indices), each sorted by its first key, ties by the next, then by row: "front slots" puts
    first the vehicle whose slot lies farthest ahead along the mean start -> slot direction,
    then rearranged by the blocking precedences of :func:`_precedence`; "front to front" the
    front of the pack to the front slots; "slots away from starts" the slots farthest from the
    others' starts; "longest trips", "shortest trips"; "front of the pack" the starts farthest
    ahead; "rows" the row order."""
    s, e = f.s[free], f.e[free]
    u = (e - s).sum(axis=0)
    nu = float(np.hypot(u[0], u[1]))
    u = u / nu if nu > 1e-9 else np.array([1.0, 0.0])
    sp, ep = s @ u, e @ u
    dist = np.hypot(*(e - s).T)
    ds = np.hypot(*(e[:, None, :] - s[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(ds, np.inf)
    away = ds.min(axis=1) if len(free) > 1 else np.zeros(len(free))
    idx = np.arange(len(free))
    keys = {"front slots": (-ep, -sp), "front to front": (-(sp + ep), -ep),
            "slots away from starts": (-away, -ep), "longest trips": (-dist, -ep),
            "front of the pack": (-sp, -ep), "shortest trips": (dist, -ep), "rows": (idx,)}
    out: list[tuple[int, ...]] = []
    for name in _ORDER_KEYS:
        key = keys[name]
        order = tuple(int(free[k]) for k in np.lexsort((idx, *key[::-1])))
        if name == "front slots":
            order = _precedence(f, order)
        if order not in out:
            out.append(order)
    return out


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances [m] (N, N) from points p[j] (N, 2) to the segments a[i]-b[i] (N, 2): [i, j]."""
    d = (b - a)[:, None, :]
    w = p[None, :, :] - a[:, None, :]
    L2 = (d * d).sum(axis=-1)
    t = np.clip(np.where(L2 > 0.0, (w * d).sum(axis=-1) / np.where(L2 > 0.0, L2, 1.0), 0.0), 0.0, 1.0)
    r = w - t[..., None] * d
    return np.hypot(r[..., 0], r[..., 1])


def _precedence(f: _Fleet, order: tuple[int, ...]) -> tuple[int, ...]:
    """``order`` rearranged so that, where possible, a vehicle goes before every vehicle whose
    slot lies on its straight line (it must pass before that one rests there) and before every
    vehicle whose line passes its start (it must leave first); among the vehicles free to go
    (and to break cycles: fewest pending predecessors) the earlier one in ``order`` first."""
    ix = np.asarray(order, int)
    s, e, need = f.s[ix], f.e[ix], f.need[np.ix_(ix, ix)]
    # first[a, b]: order[a] should go before order[b]
    first = (_seg_dist(e, s, e) < need) | (_seg_dist(s, s, e).T < need)
    np.fill_diagonal(first, False)
    left = list(range(len(ix)))
    out: list[int] = []
    while left:
        pending = first[np.ix_(left, left)].sum(axis=0)
        k = left[int(np.argmin(pending))]            # fewest pending; ties: earlier in order
        out.append(int(ix[k]))
        left.remove(k)
    return tuple(out)


def _sequence(f: _Fleet, fixed: dict[int, _Path], order: tuple[int, ...]
              ) -> tuple[np.ndarray, dict[int, _Path], int | None]:
    """Plan the vehicles of ``order`` one at a time after the ``fixed`` ones (departing at 0):
    departures [periods] and paths, and the first vehicle that found no departure (planning
    stops there) or None."""
    dep = np.zeros(len(f.s), int)
    chosen = dict(fixed)
    done = list(fixed)
    for i in order:
        got = _place(f, i, _planned(f, done, dep, chosen))
        if got is None:
            return dep, chosen, i
        dep[i], chosen[i] = got
        done.append(i)
    return dep, chosen, None


def plan_assembly(starts: np.ndarray, slots: np.ndarray, radius: np.ndarray, danger: np.ndarray,
                  max_accel: np.ndarray | float, max_speed: np.ndarray | float, mp: Map,
                  ids: Sequence[int], dt: float = 1.0 / 60.0) -> AssemblyPlan:
    """Plan a conflict-free assembly of the fleet into its first slots.

    The simultaneous plan (:func:`simultaneous_plan`) is kept when it passes
    :func:`assembly_conflict`. Otherwise the vehicles are sequenced (prioritized planning):
    in a priority order (:data:`_ORDER_KEYS`), each vehicle in turn takes the earliest
    departure on a WAIT_STEP_S grid whose whole timeline (waiting at its start, moving,
    resting on its slot) keeps PLAN_SLACK_M beyond the separation from the whole timelines of
    the vehicles already planned, on its straight line with its own shortest duration, else on
    the first detour of DETOUR_OFFSETS_M that has one. Vehicles not planned yet are ignored
    until their turn. The first order that places every vehicle and passes the check is
    taken; when a vehicle finds no departure, the same order with that vehicle first is tried
    next (at most MAX_ORDERS orders).

    Parameters
    ----------
    starts : (N, 2) float [m]; NaN rows: the vehicle begins on its slot.
    slots : (N, 2) float [m], first formation slots.
    radius, danger : (N,) float [m].
    max_accel, max_speed : (N,) or scalar [m/s^2], [m/s].
    mp : the map.
    ids : N vehicle ids, for messages.
    dt : control period [s].

    Returns
    -------
    The plan; it passes :func:`assembly_conflict`.

    Raises
    ------
    PlanningError
        One line naming the vehicles: starts that are unsafe (:func:`unsafe_starts`), first
        slots too close to each other or to an obstacle, or vehicles that could not be placed.
    """
    eff, slots, given = _rows(starts, slots)
    n = len(slots)
    radius, danger = _limits(radius, n), _limits(danger, n)
    ids = tuple(int(i) for i in ids)
    raw = np.where(given[:, None], eff, np.nan)
    need = separation_m(radius, danger)
    # every candidate path stays within the largest detour's bulge of its start -> slot segment
    bulge = np.full((1, 2), max(DETOUR_OFFSETS_M))
    area = np.concatenate([eff - bulge, eff + bulge, slots - bulge, slots + bulge])
    g = _ground(mp, eff, slots, area, float(danger.max()) + ASSEMBLY_MARGIN_M + PLAN_SLACK_M)
    msg = _unsafe(eff, given, need, g.clr_start, danger, ids)
    if msg is not None:
        raise PlanningError(msg)
    first = simultaneous_plan(raw, slots, max_accel, max_speed, dt)
    if first.method == "none":
        return first
    obs = _obstacle_need(g.clr_start, danger)
    msg = _slot_problem(slots, need, g.clr_slot, obs, ids)
    if msg is not None:
        raise PlanningError(msg)
    if _conflict(first, need, obs, g, ids, dt) is None:
        return first
    amax, vmax = _limits(max_accel, n), _limits(max_speed, n)
    f = _Fleet(eff, slots, need, _obstacle_need(g.clr_start, danger, PLAN_SLACK_M), amax, vmax,
               g.mp, dt, max(1, int(round(WAIT_STEP_S / dt))))
    d = np.hypot(eff[:, 0] - slots[:, 0], eff[:, 1] - slots[:, 1])
    # vehicles on their slot, or within ASSEMBLY_MIN_M of it, are placed first, departing at 0
    tiny = given & (d < ASSEMBLY_MIN_M)
    fixed = {int(i): (f.path(int(i), 0.0) if tiny[i] else
                      _Path(slots[i], 0, slots[i][None], np.zeros(1, bool), np.zeros(1), True))
             for i in np.flatnonzero(~given | tiny)}
    free = np.flatnonzero(given & ~tiny)
    queue = _orders(f, free)
    seen = set(queue)
    failed: list[int] = []
    tried = 0
    while queue and tried < MAX_ORDERS:
        order = queue.pop(0)
        tried += 1
        dep, chosen, bad = _sequence(f, fixed, order)
        if bad is None:
            dur = np.array([chosen[i].m for i in range(n)], int)
            ctrl = np.array([chosen[i].control for i in range(n)], float).reshape(n, 2)
            plan = _frozen(eff, slots, ctrl, np.where(given, dep, 0) * dt, dur * dt,
                           int((dep + dur).max()) * dt, given.copy(), "sequenced")
            if _conflict(plan, need, obs, g, ids, dt) is None:
                return plan
            continue
        if bad == order[0]:
            # alone with the vehicles that begin on their slots, nothing fits: no order helps
            raise PlanningError(
                f"no conflict-free assembly: vehicle {ids[bad]} cannot reach its slot even with "
                f"every other vehicle waiting (its line and detours up to "
                f"{max(DETOUR_OFFSETS_M) / 2:.1f} m pass too close to an obstacle, the map bounds or "
                f"a vehicle that begins on its slot); move its start")
        if bad not in failed:
            failed.append(bad)
        # the same order with the vehicle that found no departure moved to the front, next
        bumped = (bad, *(i for i in order if i != bad))
        if bumped not in seen:
            seen.add(bumped)
            queue.insert(0, bumped)
    names = sorted(ids[i] for i in (failed or list(free)))
    one = len(names) == 1
    who = (f"vehicle {names[0]}" if one else
           "vehicles " + ", ".join(str(x) for x in names[:-1]) + f" and {names[-1]}")
    raise PlanningError(
        f"no conflict-free assembly: {who} found no departure clear of the others "
        f"({tried} priority orders, departures every {f.w * dt:.2f} s and detours up to "
        f"{max(DETOUR_OFFSETS_M) / 2:.1f} m tried); move {'its start' if one else 'their starts'}")
