"""Route planning with OMPL, leg by leg (start -> via... -> goal), re-checked continuously with FCL.

Returns a polyline whose every segment keeps the required clearance; never builds schedules,
never prints, never reads files.

Per leg:

1. the straight segment, if it keeps ``clearance_m`` (continuous FCL check), is the leg;
2. otherwise OMPL (``SimpleSetup``, path-length objective, a Python validity checker on
   :meth:`CollisionWorld.disc_free` with radius ``clearance_m + PLAN_MARGIN_M``, motion
   checks every ``MOTION_RESOLUTION_M``) plans it within a work budget (deterministic)
   under a wall-clock cap; when that finds nothing (a passage too narrow for
   the margin), a second run uses the radius ``clearance_m + TIGHT_MARGIN_M``;
3. the raw path is re-checked segment by segment with the continuous check; a segment that
   cuts a corner is repaired by inserting its midpoint pushed away from the obstacle
   (recursively); if that fails the leg is rejected;
4. the path is shortened deterministically: greedy shortcuts, then rounds of corner cutting
   (partial shortcuts), "string pulling" (each vertex moved toward its neighbours' chord as
   far as the continuous check allows) and shortcuts. Only moves whose segments keep
   ``clearance_m + CHECK_MARGIN_M`` are accepted;
5. the route is rounded to 0.1 mm and every segment checked once more (``clearance_m`` plus
   the FCL tolerance); a violation raises ``PlanningError`` (cannot happen for a route that
   step 4 accepted: rounding moves points by < CHECK_MARGIN_M).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from formats.errors import PlanningError
from formats.maps import Map
from planner.collision import SEGMENT_TOLERANCE_M, CollisionWorld

#: Planners offered (OMPL 2.0.1 wheel class names). PRM* is left out: its roadmap thread
#: calls the Python termination condition off the main thread and deadlocks; ABIT*/AIT*
#: are not in the wheel.
PLANNERS: tuple[str, ...] = ("bitstar", "rrtstar", "informedrrtstar", "sorrtstar", "rrtconnect")
_OMPL_CLASS = {"bitstar": "BITstar", "rrtstar": "RRTstar", "informedrrtstar": "InformedRRTstar",
               "sorrtstar": "SORRTstar", "rrtconnect": "RRTConnect"}
#: Default planner: asymptotically optimal; meets <= 1.01x the exact length in 1 s (bench/).
DEFAULT_PLANNER = "bitstar"

#: Work per second of budget granted to each planner: ``time_limit_s`` is turned into a
#: budget of *work* so that the same map + seed give the same route (a clock-bounded run is
#: not reproducible). Work is counted in what grows linearly with the planner's run time,
#: measured on the 2-core reference machine: BIT* iterations (calls of the termination
#: condition: 50-60k/s, while its validity checks per second fall 10x as its graph grows),
#: and validity checks for the RRT* family (RRT* 250k/s, Informed RRT* 240k/s, SORRT*
#: 210k/s, nearly constant). The budgets are ~60 % of those rates, so a run normally ends on
#: its work count well within its time share; RRT-Connect stops at its first path anyway.
WORK_PER_SECOND: dict[str, tuple[str, int]] = {
    "bitstar": ("iterations", 30_000), "rrtstar": ("checks", 150_000),
    "informedrrtstar": ("checks", 140_000), "sorrtstar": ("checks", 125_000),
    "rrtconnect": ("checks", 150_000)}
#: The wall clock stops an OMPL run at this multiple of its time share (a slow or loaded
#: machine); the route is then still valid but ``RouteResult.deterministic`` is False.
CLOCK_CAP_FACTOR = 2.0

#: Extra radius [m] of OMPL's validity checker over the required clearance, so that OMPL's
#: discrete motion checks (which cut corners by up to ~3 cm) rarely violate it.
PLAN_MARGIN_M = 0.05
#: Validity-radius margin [m] of the second OMPL run of a leg, for passages too narrow for
#: PLAN_MARGIN_M; and the share of the leg's budget that run gets.
TIGHT_MARGIN_M = 3e-4
TIGHT_SHARE = 0.4
#: Spacing [m] of OMPL's discrete motion checks: a motion between two checked discs of radius
#: r can cut a corner by about spacing^2 / (8 r), < 1.5 cm for r >= 0.8 m -- well inside
#: PLAN_MARGIN_M, so the continuous re-check rarely has anything to repair.
MOTION_RESOLUTION_M = 0.3
#: Every accepted segment keeps ``clearance_m + CHECK_MARGIN_M`` by the FCL continuous check
#: (covers its GJK error, SEGMENT_TOLERANCE_M).
CHECK_MARGIN_M = 10 * SEGMENT_TOLERANCE_M
#: A preferred-clearance leg is kept when at most this factor longer than the plain one.
PREFERRED_LENGTH_RATIO = 1.02
#: Corner cutting skips vertices that turn by less than this [rad] (20 deg): fewer, longer
#: segments for the smooth path; costs ~0.2 % of length on maze.yaml.
MIN_CUT_TURN_RAD = math.radians(20.0)
#: After the first pass, shortcuts look at most this many vertices ahead.
SHORTCUT_WINDOW = 8
#: Route coordinates are rounded to this many decimals (0.1 mm, what schedule files keep)
#: *before* the final continuous check, so what is written is what was checked. Rounding
#: moves a point by <= 7.1e-5 m, inside CHECK_MARGIN_M.
ROUTE_DECIMALS = 4
#: Fraction of the time budget given to OMPL; the rest is headroom for post-processing.
OMPL_BUDGET_FRACTION = 0.8


@dataclass(frozen=True)
class RouteResult:
    """A planned route.

    Attributes
    ----------
    points : (K, 2) float array [m], start..goal, via points included.
    length_m : polyline length [m].
    planning_time_s : wall time of :func:`plan_route` [s].
    planner : planner name (one of ``PLANNERS``).
    clearance_m : the clearance every segment respects (continuously re-checked) [m].
    min_clearance_m : measured minimum distance of the polyline to the obstacles [m].
    deterministic : False when the clock, not the work budget, ended an OMPL run (a slow or
        loaded machine): the route is still valid but may differ between runs.
    """

    points: np.ndarray
    length_m: float
    planning_time_s: float
    planner: str
    clearance_m: float
    min_clearance_m: float
    deterministic: bool = True


def plan_route(mp: Map, clearance_m: float, *, planner: str = DEFAULT_PLANNER,
               time_limit_s: float = 1.0, seed: int = 0,
               preferred_clearance_m: float | None = None,
               world: CollisionWorld | None = None) -> RouteResult:
    """Plan the route start -> via... -> goal through ``mp`` keeping ``clearance_m``.

    Parameters
    ----------
    mp : validated map.
    clearance_m : minimum distance [m] every point of the route keeps from every obstacle
        (the vehicle's danger radius, or more).
    planner : one of ``PLANNERS``.
    time_limit_s : OMPL budget for the whole route [s], split evenly over the legs that need
        OMPL (straight legs cost nothing). Each leg's share becomes a budget of validity
        work (``WORK_PER_SECOND``) so that runs are reproducible; the wall clock stops a
        run only at ``CLOCK_CAP_FACTOR`` times its share. The deterministic shortening
        afterwards is not part of the budget (typically 0.05-0.2 s).
    seed : OMPL seed (process-wide ``ompl.util.RNG.setSeed``, re-applied before every leg).
    preferred_clearance_m : clearance [m] the formation would like (half its width plus the
        danger radius). Each OMPL leg is also planned with it; that version is kept when it
        is at most ``PREFERRED_LENGTH_RATIO`` times longer than the ``clearance_m`` version.
    world : a prebuilt :class:`CollisionWorld` of ``mp`` (built when omitted).

    Returns
    -------
    RouteResult

    Raises
    ------
    PlanningError
        When a leg has no collision-free route (one line).
    ValueError
        For an unknown planner or a non-positive clearance / time limit.
    """
    t_start = time.perf_counter()
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r} (choose from {', '.join(PLANNERS)})")
    if not clearance_m > 0 or not time_limit_s > 0:
        raise ValueError("clearance_m and time_limit_s must be > 0")
    world = world if world is not None else CollisionWorld(mp)
    pref = preferred_clearance_m if preferred_clearance_m and preferred_clearance_m > clearance_m else None
    waypoints = [np.asarray(p, dtype=float) for p in mp.waypoints]
    for p in waypoints:
        d = float(world.clearance(p[None])[0])
        if d < clearance_m:
            raise PlanningError(
                f"no collision-free route: waypoint ({p[0]:g},{p[1]:g}) is {d:.2f} m from an "
                f"obstacle, the route needs {clearance_m:.2f} m")
    legs = list(zip(waypoints[:-1], waypoints[1:]))
    straight = [_segment_ok(world, a, b, clearance_m) for a, b in legs]
    n_ompl = sum(1 for s in straight if not s)
    leg_budget = time_limit_s * OMPL_BUDGET_FRACTION / max(n_ompl, 1)
    pieces: list[np.ndarray] = []
    stats = {"timed_out": False}
    for (a, b), is_straight in zip(legs, straight):
        if is_straight:
            leg = np.array([a, b])
        else:
            leg = _plan_leg(mp, world, a, b, clearance_m, pref, planner, leg_budget, seed, stats)
        pieces.append(leg if not pieces else leg[1:])
    pts = np.round(np.concatenate(pieces, axis=0), ROUTE_DECIMALS)
    seg_clear = world.polyline_clearance(pts)
    if np.any(seg_clear < clearance_m + SEGMENT_TOLERANCE_M):
        k = int(np.argmin(seg_clear))
        raise PlanningError(
            f"route segment {k} from ({pts[k][0]:.2f},{pts[k][1]:.2f}) to ({pts[k + 1][0]:.2f},"
            f"{pts[k + 1][1]:.2f}) comes {seg_clear[k]:.3f} m from an obstacle (< {clearance_m:.3f} m)")
    return RouteResult(points=pts, length_m=polyline_length(pts),
                       planning_time_s=time.perf_counter() - t_start, planner=planner,
                       clearance_m=float(clearance_m), min_clearance_m=float(seg_clear.min()),
                       deterministic=not stats["timed_out"])


def polyline_length(points: np.ndarray) -> float:
    """Length [m] of a (K, 2) polyline [m]."""
    p = np.asarray(points, dtype=float)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


# --------------------------------------------------------------------------- one leg

def _plan_leg(mp: Map, world: CollisionWorld, a: np.ndarray, b: np.ndarray, clearance_m: float,
              pref: float | None, planner: str, budget_s: float, seed: int,
              stats: dict[str, bool]) -> np.ndarray:
    """OMPL + repair + shortening for one leg; (K, 2) polyline a..b keeping ``clearance_m``.

    With ``pref`` (and both ends at least ``pref`` from the obstacles) the leg is planned
    twice, each run with half the budget: once keeping ``pref``, once keeping
    ``clearance_m``; the ``pref`` route wins when at most ``PREFERRED_LENGTH_RATIO`` longer.
    """
    preferred: np.ndarray | None = None
    share = budget_s
    if pref is not None and float(world.clearance(np.array([a, b])).min()) >= pref:
        share = budget_s / 2
        raw = _solve_leg(mp, world, a, b, pref, planner, share, seed, stats)
        if raw is not None:
            preferred = _shorten(world, raw, pref)
    raw = _solve_leg(mp, world, a, b, clearance_m, planner, share, seed, stats)
    if raw is None:
        if preferred is not None:
            return preferred
        raise _no_route(a, b, budget_s, planner)
    plain = _shorten(world, raw, clearance_m)
    if (preferred is not None
            and polyline_length(preferred) <= PREFERRED_LENGTH_RATIO * polyline_length(plain)):
        return preferred
    return plain


def _no_route(a: np.ndarray, b: np.ndarray, budget_s: float, planner: str) -> PlanningError:
    return PlanningError(
        f"no collision-free route from ({a[0]:g},{a[1]:g}) to ({b[0]:g},{b[1]:g}) within "
        f"{budget_s:.2f} s with planner {planner}")


def _solve_leg(mp: Map, world: CollisionWorld, a: np.ndarray, b: np.ndarray, clearance_m: float,
               planner: str, budget_s: float, seed: int, stats: dict[str, bool]) -> np.ndarray | None:
    """Raw OMPL path a..b (K, 2) [m] repaired to keep ``clearance_m``, or None.

    First with the validity radius ``clearance_m + PLAN_MARGIN_M`` (``1 - TIGHT_SHARE`` of the
    budget); when that finds nothing (a passage narrower than that), again with the radius
    ``clearance_m + TIGHT_MARGIN_M`` (the rest). Sets ``stats["timed_out"]`` when the clock
    ended a run before its work budget.
    """
    end_clear = float(world.clearance(np.array([a, b])).min())
    wide = max(clearance_m, min(clearance_m + PLAN_MARGIN_M, end_clear))
    tight = max(clearance_m, min(clearance_m + TIGHT_MARGIN_M, end_clear))
    pts = _ompl_path(mp, world, a, b, wide, planner, budget_s * (1.0 - TIGHT_SHARE), seed, stats)
    if pts is not None:
        fixed = _repair(world, pts, clearance_m)
        if fixed is not None:
            return fixed
    pts = _ompl_path(mp, world, a, b, tight, planner, budget_s * TIGHT_SHARE, seed, stats)
    return None if pts is None else _repair(world, pts, clearance_m)


def _ompl_path(mp: Map, world: CollisionWorld, a: np.ndarray, b: np.ndarray, radius: float,
               planner: str, budget_s: float, seed: int, stats: dict[str, bool]) -> np.ndarray | None:
    """One OMPL run a..b with a disc of ``radius`` [m]; raw (K, 2) states [m] or None."""
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou

    # OMPL's seed is process-wide and must be set before the run's objects exist. Re-seeding
    # after the first run works (new RNGs draw from the re-seeded generator: tested in
    # process and across processes) but logs "Random number generation already started":
    # silenced for this call only. OMPL rejects seed 0, hence the +1.
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed) % 0xFFFFFFFE + 1)
        ou.setLogLevel(ou.LOG_WARN)  # no per-run Info/Debug chatter on stdout
        return _ompl_run(ob, og, mp, world, a, b, radius, planner, budget_s, stats)
    finally:
        ou.setLogLevel(level)


def _ompl_run(ob: Any, og: Any, mp: Map, world: CollisionWorld, a: np.ndarray, b: np.ndarray,
              radius: float, planner: str, budget_s: float, stats: dict[str, bool]) -> np.ndarray | None:
    """The OMPL run of :func:`_ompl_path` (seed and log level already set)."""
    x0, y0, x1, y1 = mp.bounds
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, x0)
    bounds.setLow(1, y0)
    bounds.setHigh(0, x1)
    bounds.setHigh(1, y1)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    checks = [0]
    disc_free = world.disc_free

    def valid(s: Any) -> bool:
        checks[0] += 1
        return disc_free(s[0], s[1], radius)

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    extent = math.hypot(x1 - x0, y1 - y0)
    si.setStateValidityCheckingResolution(min(MOTION_RESOLUTION_M / extent, 0.5))
    start, goal = si.allocState(), si.allocState()
    start[0], start[1] = float(a[0]), float(a[1])
    goal[0], goal[1] = float(b[0]), float(b[1])
    ss.setStartAndGoalStates(start, goal)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    ss.setPlanner(getattr(og, _OMPL_CLASS[planner])(si))
    measure, rate = WORK_PER_SECOND[planner]
    work_budget = max(int(rate * budget_s), 200)
    iterations = [0]
    work = iterations if measure == "iterations" else checks
    t0 = time.perf_counter()
    clock = [False]

    def stop() -> bool:
        iterations[0] += 1
        if work[0] >= work_budget:
            return True
        if time.perf_counter() - t0 > CLOCK_CAP_FACTOR * budget_s:
            clock[0] = True
            return True
        return False

    ss.solve(ob.PlannerTerminationCondition(stop))
    if clock[0]:
        stats["timed_out"] = True
    if not ss.haveExactSolutionPath():
        return None
    path = ss.getSolutionPath()
    pts = np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())])
    pts[0], pts[-1] = a, b
    return pts


# --------------------------------------------------------------------------- repair / shorten

def _segment_ok(world: CollisionWorld, a: np.ndarray, b: np.ndarray, clearance_m: float) -> bool:
    """True when segment a-b keeps ``clearance_m`` (+ the check margin) continuously."""
    return world.segment_clearance(a, b) >= clearance_m + CHECK_MARGIN_M


def _repair(world: CollisionWorld, pts: np.ndarray, clearance_m: float) -> np.ndarray | None:
    """Replace segments that cut corners by pushed-out midpoints; None if that fails."""
    out = [pts[0]]
    for i in range(len(pts) - 1):
        piece = _repair_segment(world, pts[i], pts[i + 1], clearance_m, depth=0)
        if piece is None:
            return None
        out.extend(piece)
    return np.array(out)


def _repair_segment(world: CollisionWorld, a: np.ndarray, b: np.ndarray, clearance_m: float,
                    depth: int) -> list[np.ndarray] | None:
    """Points after ``a`` up to ``b`` making a-...-b keep ``clearance_m``, or None."""
    if _segment_ok(world, a, b, clearance_m):
        return [b]
    if depth >= 8:
        return None
    mid = _push_out(world, (a + b) / 2, clearance_m + PLAN_MARGIN_M)
    if mid is None:
        mid = _push_out(world, (a + b) / 2, clearance_m + TIGHT_MARGIN_M)
    if mid is None:
        return None
    first = _repair_segment(world, a, mid, clearance_m, depth + 1)
    second = _repair_segment(world, mid, b, clearance_m, depth + 1)
    if first is None or second is None:
        return None
    return first + second


def _push_out(world: CollisionWorld, p: np.ndarray, radius: float) -> np.ndarray | None:
    """Move ``p`` away from its nearest obstacle (staying within the map bounds) until the
    disc of ``radius`` [m] is free; None when that does not work within 20 steps."""
    x0, y0, x1, y1 = world.map.bounds
    q = np.asarray(p, dtype=float).copy()
    for _ in range(20):
        d, near = world.nearest_obstacle_point(q)
        if d >= radius:
            return q
        if d <= 0.0:
            return None
        q = near + (q - near) * ((radius + CHECK_MARGIN_M) / d)
        q = np.array([min(max(q[0], x0), x1), min(max(q[1], y0), y1)])
    return None


def _shortcut(world: CollisionWorld, pts: np.ndarray, clearance_m: float,
              window: int | None = None) -> np.ndarray:
    """Greedy shortcuts: from each kept vertex jump to the farthest vertex (at most
    ``window`` ahead, unlimited when None) reachable by a segment that keeps ``clearance_m``."""
    keep = [0]
    i, n = 0, len(pts)
    while i < n - 1:
        j = n - 1 if window is None else min(n - 1, i + window)
        while j > i + 1 and not _segment_ok(world, pts[i], pts[j], clearance_m):
            j -= 1
        keep.append(j)
        i = j
    return pts[keep]


def _pull(world: CollisionWorld, pts: np.ndarray, clearance_m: float, sweeps: int = 4,
          steps: int = 6) -> np.ndarray:
    """String pulling: move each interior vertex toward its neighbours' chord (bisection on
    the fraction of the move) as far as both adjacent segments keep ``clearance_m``."""
    p = pts.copy()
    for _ in range(sweeps):
        moved = 0.0
        for i in range(1, len(p) - 1):
            a, v, c = p[i - 1], p[i], p[i + 1]
            ac = c - a
            t = float(np.clip(np.dot(v - a, ac) / max(float(np.dot(ac, ac)), 1e-18), 0.0, 1.0))
            target = a + t * ac
            step = target - v
            if float(np.hypot(*step)) < 1e-4:
                continue
            lo, hi = 0.0, 1.0
            if _segment_ok(world, a, target, clearance_m) and _segment_ok(world, target, c, clearance_m):
                lo = 1.0
            else:
                for _k in range(steps):
                    mid = (lo + hi) / 2
                    q = v + mid * step
                    if _segment_ok(world, a, q, clearance_m) and _segment_ok(world, q, c, clearance_m):
                        lo = mid
                    else:
                        hi = mid
            if lo > 0.0:
                p[i] = v + lo * step
                moved = max(moved, lo * float(np.hypot(*step)))
        if moved < 1e-3:
            break
    return p


def _cut_corners(world: CollisionWorld, pts: np.ndarray, clearance_m: float, steps: int = 7) -> np.ndarray:
    """Replace each interior vertex v by two points q1 (on the segment before v) and q2 (on
    the segment after), at the same fraction f <= 1/2 of each segment, with f as large as the
    continuous check of q1-q2 allows (bisection). Deterministic partial shortcutting.
    Vertices turning by less than ``MIN_CUT_TURN_RAD`` are left alone (a cut there gains
    less than r * turn^3 / 12, < 3 mm for r = 0.8 m)."""
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        a, v, c = out[-1], pts[i], pts[i + 1]
        if _turn(a, v, c) < MIN_CUT_TURN_RAD:
            out.append(v)
            continue
        f_ok = 0.0
        lo, hi = 0.0, 0.5
        for _k in range(steps):
            f = hi if _k == 0 else (lo + hi) / 2
            if _segment_ok(world, v + f * (a - v), v + f * (c - v), clearance_m):
                lo = f
                if _k == 0:
                    break
            else:
                hi = f
        f_ok = lo
        if f_ok > 0.0:
            out.extend([v + f_ok * (a - v), v + f_ok * (c - v)])
        else:
            out.append(v)
    out.append(pts[-1])
    return np.array(out)


def _turn(a: np.ndarray, v: np.ndarray, c: np.ndarray) -> float:
    """Heading change [rad] at vertex ``v`` of the polyline a-v-c."""
    h1 = math.atan2(v[1] - a[1], v[0] - a[0])
    h2 = math.atan2(c[1] - v[1], c[0] - v[0])
    return abs((h2 - h1 + math.pi) % (2 * math.pi) - math.pi)


def _shorten(world: CollisionWorld, pts: np.ndarray, clearance_m: float, rounds: int = 8) -> np.ndarray:
    """Deterministic shortening that keeps ``clearance_m``: shortcut, then rounds of
    (cut corners, pull, shortcut) while a round gains more than 1 mm."""
    best = _shortcut(world, pts, clearance_m)
    best_len = polyline_length(best)
    for _ in range(rounds):
        cut = _cut_corners(world, best, clearance_m)
        cand = _shortcut(world, _pull(world, cut, clearance_m), clearance_m, window=SHORTCUT_WINDOW)
        cand_len = polyline_length(cand)
        if cand_len < best_len:
            gain = best_len - cand_len
            best, best_len = cand, cand_len
            if gain < 1e-3:
                break
        else:
            break
    return best
