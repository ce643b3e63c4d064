"""Route planning leg by leg (start -> via... -> goal): OMPL or a distance raster finds a way,
the continuous segment check (planner/collision.py) keeps every segment at the clearance.

Returns a polyline whose every segment keeps the required clearance; never builds schedules,
never prints, never reads files.

Per leg:

1. the straight segment, if it keeps ``clearance_m`` (continuous check), is the leg;
2. otherwise OMPL (``SimpleSetup``, path-length objective, a Python validity checker on
   :meth:`CollisionWorld.disc_free` with radius ``clearance_m + PLAN_MARGIN_M``, motion
   checks every ``MOTION_RESOLUTION_M``) plans it within a work budget (deterministic)
   under a wall-clock cap;
3. when OMPL finds nothing, the *raster* (planner/raster.py): the exact obstacle distance on
   a grid, searched by Dijkstra. Deterministic and complete at its resolution: it finds a
   way through every passage at least ``2 * (clearance_m + RASTER_MARGIN_M)`` wide, in
   ~0.15 s on a 150 x 90 m map. On corridor maps
   (tests/planner/corridors.py seeds 23, 28, 31, 43; 3 OMPL seeds each) BIT* with the
   leg's 0.8 s connects 8 of the 12 runs, and OMPL's PRM grown with its obstacle-based
   valid-state sampler for 300k validity checks (1-2.5 s) 8 as well (PRM* 5): neither
   is a dependable fallback. BIT* stays first: where it succeeds its shortened routes are
   as short, and ``--planner`` keeps its meaning;
4. the raw path is re-checked segment by segment with the continuous check; a segment that
   cuts a corner is repaired by inserting its midpoint pushed away from the obstacle
   (recursively); if that fails the leg is rejected;
5. the path is shortened deterministically: greedy shortcuts, then rounds of corner cutting
   (partial shortcuts), "string pulling" (each vertex moved toward its neighbours' chord as
   far as the continuous check allows) and shortcuts. Only moves whose segments keep
   ``clearance_m + CHECK_MARGIN_M`` are accepted;
6. with a preferred clearance, the leg is *centred* (planner/centring.py): where a segment
   passes closer than the preferred clearance to an obstacle or to the map bounds, the
   route at its closest approach is pushed away -- toward the middle of the gap there when
   the gap is narrower than twice the preferred clearance, else away from what is closest
   -- as far as that gains room, no segment losing any and all keeping ``clearance_m``.
   Gap moves come first, cheapest (length per room gained) first; the leg grows by at most
   3 %. Vertices made redundant are dropped; start, via and goal points never move, nor
   anything within 1 m of them: a leg that keeps the preferred clearance, or cannot gain
   room, stays as it is.

Then the route is rounded to 0.1 mm and every segment checked once more (``clearance_m``
plus ``SEGMENT_TOLERANCE_M``); a violation raises ``PlanningError`` (cannot happen for a route
the steps above accepted: rounding moves points by < CHECK_MARGIN_M).

When a leg finds no way at the budget, its budget is doubled (OMPL then also tries the radius
``clearance_m + TIGHT_MARGIN_M``, for passages narrower than the margins above), up to
``MAX_ESCALATIONS`` times; ``RouteResult.budget_s`` and ``escalations`` say what was used.
A leg the raster proves impossible (its widest way, the bisection of the threshold at which
the raster joins its ends, is narrower than the clearance by more than the raster's error)
is reported at once. The error names the narrowest place of the widest way
(``PlanningError.where``) and its clearance, refined to the exact closest pair across it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from formats.errors import PlanningError
from formats.maps import Map
from formats.path import polyline_length
from planner.centring import centre_leg
from planner.collision import CHECK_MARGIN_M, SEGMENT_TOLERANCE_M, CollisionWorld
from planner.raster import RASTER_MARGIN_M, RasterSearch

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
#: Validity-radius margin [m] of the escalated OMPL runs' second try, for passages too narrow
#: for PLAN_MARGIN_M and the raster
#: (tests/planner/test_route_narrow.py::test_gap_a_hair_wider_than_the_clearance), and the
#: share of the escalated budget that try gets.
TIGHT_MARGIN_M = 3e-4
TIGHT_SHARE = 0.4
#: Spacing [m] of OMPL's discrete motion checks: a motion between two checked discs of radius
#: r can cut a corner by about spacing^2 / (8 r), < 1.5 cm for r >= 0.8 m -- well inside
#: PLAN_MARGIN_M, so the continuous re-check rarely has anything to repair.
MOTION_RESOLUTION_M = 0.3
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
#: Doublings of a leg's budget when it finds no way: 8x at most, so a map without a way the
#: raster cannot rule out costs <= 15x the budget; the 2.2 m gap of
#: tests/planner/test_route_narrow.py::test_gap_a_hair_wider_than_the_clearance needs one.
MAX_ESCALATIONS = 3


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
    budget_s : the route budget [s] the route needed: ``time_limit_s`` times 2 per escalation.
    escalations : how many times the budget of the hardest leg was doubled (0: none).
    """

    points: np.ndarray
    length_m: float
    planning_time_s: float
    planner: str
    clearance_m: float
    min_clearance_m: float
    deterministic: bool = True
    budget_s: float = 0.0
    escalations: int = 0


class _Context:
    """What the legs of one :func:`plan_route` call share: the map, the world, the raster
    (built on first use) and the run statistics."""

    def __init__(self, mp: Map, world: CollisionWorld, clearance_m: float, planner: str,
                 seed: int) -> None:
        self.mp = mp
        self.world = world
        self.clearance_m = clearance_m
        self.planner = planner
        self.seed = seed
        self.stats = {"timed_out": False}
        self.search = RasterSearch(mp, world, clearance_m)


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
        run only at ``CLOCK_CAP_FACTOR`` times its share. A leg that finds no way gets its
        share doubled, up to ``MAX_ESCALATIONS`` times. The raster search and the
        deterministic post-processing are not part of the budget (typically 0.1-0.5 s).
    seed : OMPL seed (process-wide ``ompl.util.RNG.setSeed``, re-applied before every run).
    preferred_clearance_m : clearance [m] the formation would like (half its width plus the
        tracking margin). Where a leg passes closer, it is centred (module docstring) up to
        this clearance, lengthening the leg by at most
        ``planner.centring.PREFERRED_LENGTH_RATIO``.
    world : a prebuilt :class:`CollisionWorld` of ``mp`` (built when omitted).

    Returns
    -------
    RouteResult

    Raises
    ------
    PlanningError
        When a leg has no collision-free route (one line naming the narrowest place of the
        widest way, also in ``PlanningError.where``), or a waypoint is too close to an
        obstacle.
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
                f"obstacle, the route needs {clearance_m:.2f} m", where=(float(p[0]), float(p[1])))
    ctx = _Context(mp, world, float(clearance_m), planner, seed)
    legs = list(zip(waypoints[:-1], waypoints[1:]))
    straight = [world.segment_keeps(a, b, clearance_m) for a, b in legs]
    n_ompl = sum(1 for s in straight if not s)
    leg_budget = time_limit_s * OMPL_BUDGET_FRACTION / max(n_ompl, 1)
    pieces: list[np.ndarray] = []
    escalations = 0
    for (a, b), is_straight in zip(legs, straight):
        if is_straight:
            leg = np.array([a, b])
        else:
            leg, used = _find_leg(ctx, a, b, leg_budget, time_limit_s)
            escalations = max(escalations, used)
        if pref is not None:
            leg = centre_leg(world, leg, clearance_m, pref)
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
                       deterministic=not ctx.stats["timed_out"],
                       budget_s=float(time_limit_s) * 2 ** escalations, escalations=escalations)


# --------------------------------------------------------------------------- one leg

def _find_leg(ctx: _Context, a: np.ndarray, b: np.ndarray, share_s: float,
              time_limit_s: float) -> tuple[np.ndarray, int]:
    """The shortened leg a..b (K, 2) keeping the clearance, and the escalations it needed.

    Attempt k (k = 0..MAX_ESCALATIONS) gives OMPL ``share_s * 2**k``: the first attempt one
    run at the wide radius, then the raster; later ones a wide and a tight run.

    Raises
    ------
    PlanningError
        When no attempt finds a way, or the raster proves there is none.
    """
    clr = ctx.clearance_m
    for k in range(MAX_ESCALATIONS + 1):
        share = share_s * 2 ** k
        raw = _ompl_leg(ctx, a, b, clr + PLAN_MARGIN_M, share * (1.0 if k == 0 else 1.0 - TIGHT_SHARE))
        if raw is None and k == 0:
            raw = ctx.search.leg(a, b)
            if raw is None:
                width, where = ctx.search.bottleneck(a, b)
                if width + RASTER_MARGIN_M < clr:
                    raise _no_route(ctx, a, b, time_limit_s, width, where)
        if raw is None and k > 0:
            raw = _ompl_leg(ctx, a, b, clr + TIGHT_MARGIN_M, share * TIGHT_SHARE)
        if raw is not None:
            return _shorten(ctx.world, raw, clr), k
    width, where = ctx.search.bottleneck(a, b)
    raise _no_route(ctx, a, b, time_limit_s * 2 ** MAX_ESCALATIONS, width, where)


def _no_route(ctx: _Context, a: np.ndarray, b: np.ndarray, tried_s: float, width: float,
              where: tuple[float, float] | None) -> PlanningError:
    """The one-line error for a leg without a way: the widest way's clearance and where it is
    narrowest (``where`` None: obstacles close the way completely)."""
    head = f"no collision-free route from ({a[0]:g},{a[1]:g}) to ({b[0]:g},{b[1]:g})"
    tail = f"the route needs {ctx.clearance_m:.2f} m (tried up to {tried_s:.1f} s with planner {ctx.planner})"
    if where is None:
        return PlanningError(f"{head}: obstacles close every way, {tail}")
    return PlanningError(f"{head}: the widest way keeps {width:.2f} m from the obstacles, at "
                         f"({where[0]:.1f}, {where[1]:.1f}), {tail}", where=where)


def _ompl_leg(ctx: _Context, a: np.ndarray, b: np.ndarray, radius: float,
              budget_s: float) -> np.ndarray | None:
    """One OMPL run a..b with the disc ``radius`` (capped at the ends' clearance), repaired
    to keep the clearance; None when it finds nothing or the repair fails."""
    clr = ctx.clearance_m
    end_clear = float(ctx.world.clearance(np.array([a, b])).min())
    radius = max(clr, min(radius, end_clear))
    pts = _ompl_path(ctx.mp, ctx.world, a, b, radius, ctx.planner, budget_s, ctx.seed, ctx.stats)
    return None if pts is None else _repair(ctx.world, pts, clr)


# --------------------------------------------------------------------------- OMPL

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
    if world.segment_keeps(a, b, clearance_m):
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
        while j > i + 1 and not world.segment_keeps(pts[i], pts[j], clearance_m):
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
            if world.segment_keeps(a, target, clearance_m) and world.segment_keeps(target, c, clearance_m):
                lo = 1.0
            else:
                for _k in range(steps):
                    mid = (lo + hi) / 2
                    q = v + mid * step
                    if world.segment_keeps(a, q, clearance_m) and world.segment_keeps(q, c, clearance_m):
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
            if world.segment_keeps(v + f * (a - v), v + f * (c - v), clearance_m):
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
