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
3. when OMPL finds nothing, the *raster*: the exact obstacle distance at nodes
   ``RASTER_CELL_M`` apart inside the bounds, searched by Dijkstra (scipy.sparse.csgraph)
   over the nodes keeping ``clearance_m + RASTER_MARGIN_M``. Deterministic and complete at
   that resolution: it finds a way through every passage at least ``2 * (clearance_m +
   RASTER_MARGIN_M)`` wide, in ~0.15 s on a 150 x 90 m map. On corridor maps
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
6. with a preferred clearance, the leg is *centred* (:class:`_Centring`): where a segment
   passes closer than the preferred clearance to an obstacle or to the map bounds, the
   route at its closest approach is pushed away -- toward the middle of the gap there when
   the gap is narrower than twice the preferred clearance, else away from what is closest
   -- as far as that gains room, no segment losing any and all keeping ``clearance_m``.
   Gap moves come first, cheapest (length per room gained) first; the leg grows by at most
   ``PREFERRED_LENGTH_RATIO``. Vertices made redundant are dropped; start, via and goal
   points never move, and nothing moves within ``CENTRE_KEEP_OFF_M`` of them: a leg that
   keeps the preferred clearance, or cannot gain room, stays as it is.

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
from formats.maps import Box, Circle, Map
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
#: Every accepted segment keeps ``clearance_m + CHECK_MARGIN_M`` by the continuous check
#: (covers its error, SEGMENT_TOLERANCE_M).
CHECK_MARGIN_M = 10 * SEGMENT_TOLERANCE_M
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

#: Node spacing [m] of the distance raster. Its nodes carry the exact obstacle distance; a
#: path between 8-adjacent nodes is within RASTER_CELL_M / sqrt(2) of one, so the widest
#: way's clearance is known to that much and a node path keeps ``clearance_m`` when its
#: nodes keep ``clearance_m + RASTER_MARGIN_M``. 0.2 m: on the 150 x 90 m corridor maps
#: (seeds 23-43) the raster takes 5 ms, the widest way 40 ms, Dijkstra 130 ms; at 0.1 m
#: Dijkstra takes 500 ms.
RASTER_CELL_M = 0.2
RASTER_MARGIN_M = RASTER_CELL_M * math.sqrt(0.5) + CHECK_MARGIN_M
#: Distances [m] above ``clearance_m`` plus this are stored as that (the raster only needs
#: to tell where the clearance is kept, and the bottleneck search caps there too).
RASTER_CAP_M = 2.0

#: Centring lengthens a leg by at most this factor. It binds on most maps (corridor seeds
#: 0..23 and maze.yaml): the mean room along the route (capped at the preferred clearance)
#: rises by 0.23 m at 2 %, 0.30 m at 3 %, 0.47 m at 5 %.
PREFERRED_LENGTH_RATIO = 1.03
#: A centring move is taken only when the moved vertex gains at least this much room [m]
#: (or reaches the preferred clearance), and the route passes that much farther from what
#: was closest (0.1 m changes the mean room on the bench of PREFERRED_LENGTH_RATIO by < 0.01 m).
CENTRE_MIN_GAIN_M = 0.05
#: Away from gaps, the segments a move changes must gain this much [m] (where they do not end
#: at a vertex a later move pushes): tests/planner/test_route_narrow.py::
#: test_straight_legs_beside_a_block_stay_straight (a kink 1.2 m after the start would gain
#: 0.08 m).
CENTRE_OPEN_GAIN_M = 0.25
#: ... and, away from gaps, when it lengthens the leg by at most this many metres per metre
#: of room gained (a turn of up to 60 deg pushed outward costs <= 1 m/m; 0.5 or 2 change
#: the mean room of that bench by < 0.02 m).
CENTRE_COST_RATIO = 1.0
#: A centring move replaces the vertices within CENTRE_SPAN_M [m] of the closest approach it
#: pushes from (the clusters corner cutting leaves at a corner, 0.2-0.3 m apart, move as
#: one); none is made within CENTRE_KEEP_OFF_M [m] of a start, via or goal point: Table V
#: on maps/paper.yaml stays straight (tests/planner/test_route.py::
#: test_paper_map_route_is_table_v: its leg into the via (81, 24) comes closest 0.63 m
#: before it).
CENTRE_SPAN_M = 0.5
CENTRE_KEEP_OFF_M = 1.0
#: Sweeps of each phase (gaps, then all) of the centring pass; it stops earlier when a sweep
#: moves nothing. Bench of PREFERRED_LENGTH_RATIO: mean room +0.288 m with 2 sweeps, +0.300
#: with 6, +0.302 with 10.
CENTRE_SWEEPS = 6
#: Trial push distances per move (evenly spread up to the preferred clearance or the gap's
#: middle), then golden-section steps around the best: the 8 m gap of
#: tests/planner/test_route_narrow.py::test_centring_passes_a_gap_in_the_middle is passed
#: within 0.2 m of its middle.
CENTRE_TRIALS = 8
CENTRE_REFINE_STEPS = 6
#: A vertex is dropped when the segment replacing it has at most this much less room [m]
#: than the least of the segments it replaces (the disc of
#: tests/planner/test_route.py::test_preferred_clearance_kept_when_cheap keeps 1.147 m of
#: its preferred 1.2 m).
CENTRE_MERGE_TOL_M = 0.01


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
        self._raster: _Raster | None = None

    @property
    def raster(self) -> _Raster:
        if self._raster is None:
            self._raster = _Raster.build(self.mp, self.clearance_m + RASTER_CAP_M)
        return self._raster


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
        this clearance, lengthening the leg by at most ``PREFERRED_LENGTH_RATIO``.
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
    straight = [_segment_ok(world, a, b, clearance_m) for a, b in legs]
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
            leg = _centre_leg(world, leg, clearance_m, pref)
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


def polyline_length(points: np.ndarray) -> float:
    """Length [m] of a (K, 2) polyline [m]."""
    p = np.asarray(points, dtype=float)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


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
            raw = _raster_leg(ctx, a, b)
            if raw is None:
                width, where = _bottleneck(ctx, a, b)
                if width + RASTER_MARGIN_M < clr:
                    raise _no_route(ctx, a, b, time_limit_s, width, where)
        if raw is None and k > 0:
            raw = _ompl_leg(ctx, a, b, clr + TIGHT_MARGIN_M, share * TIGHT_SHARE)
        if raw is not None:
            return _shorten(ctx.world, raw, clr), k
    width, where = _bottleneck(ctx, a, b)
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


# --------------------------------------------------------------------------- the raster

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class _Raster:
    """Exact obstacle distance [m] at the nodes ``(x0 + i * cell, y0 + j * cell)`` inside the
    bounds, capped at ``cap`` (0 inside obstacles). ``field`` is (nx, ny)."""

    x0: float
    y0: float
    cell: float
    field: np.ndarray

    @staticmethod
    def build(mp: Map, cap: float, cell: float = RASTER_CELL_M) -> _Raster:
        x0, y0, x1, y1 = mp.bounds
        nx = int(math.floor((x1 - x0) / cell + 1e-9)) + 1
        ny = int(math.floor((y1 - y0) / cell + 1e-9)) + 1
        f = np.full((nx, ny), float(cap))
        xs = x0 + cell * np.arange(nx)
        ys = y0 + cell * np.arange(ny)

        def window(lo_x: float, lo_y: float, hi_x: float, hi_y: float) -> tuple[slice, slice] | None:
            i0 = max(0, int(math.floor((lo_x - cap - x0) / cell)))
            i1 = min(nx, int(math.ceil((hi_x + cap - x0) / cell)) + 1)
            j0 = max(0, int(math.floor((lo_y - cap - y0) / cell)))
            j1 = min(ny, int(math.ceil((hi_y + cap - y0) / cell)) + 1)
            return (slice(i0, i1), slice(j0, j1)) if i0 < i1 and j0 < j1 else None

        def lower(win: tuple[slice, slice] | None, d: Any) -> None:
            if win is not None:
                np.minimum(f[win], d, out=f[win])

        for ob in mp.obstacles:
            if isinstance(ob, Circle):
                cx, cy, r = float(ob.center[0]), float(ob.center[1]), float(ob.radius)
                win = window(cx - r, cy - r, cx + r, cy + r)
                if win is not None:
                    d = np.hypot(xs[win[0], None] - cx, ys[None, win[1]] - cy) - r
                    lower(win, np.maximum(d, 0.0))
            elif isinstance(ob, Box):
                # long boxes in pieces, so that each piece's window hugs it (tilted walls)
                c, s = math.cos(math.radians(ob.yaw_deg)), math.sin(math.radians(ob.yaw_deg))
                hw, hh = ob.size[0] / 2.0, ob.size[1] / 2.0
                along_x = hw >= hh
                half_long, half_short = (hw, hh) if along_x else (hh, hw)
                n = max(1, int(math.ceil(half_long / max(half_short + cap, 0.5))))
                for k in range(n):
                    mid = -half_long + half_long * (2 * k + 1) / n
                    lx, ly = (mid, 0.0) if along_x else (0.0, mid)
                    pw, ph = (half_long / n, hh) if along_x else (hw, half_long / n)
                    pcx = ob.center[0] + c * lx - s * ly
                    pcy = ob.center[1] + s * lx + c * ly
                    ex, ey = abs(c) * pw + abs(s) * ph, abs(s) * pw + abs(c) * ph
                    win = window(pcx - ex, pcy - ey, pcx + ex, pcy + ey)
                    if win is None:
                        continue
                    dx = xs[win[0], None] - pcx
                    dy = ys[None, win[1]] - pcy
                    u = np.maximum(np.abs(c * dx + s * dy) - pw, 0.0)
                    v = np.maximum(np.abs(c * dy - s * dx) - ph, 0.0)
                    lower(win, np.hypot(u, v))
            else:
                vtx = np.asarray(ob.vertices, dtype=float)
                win = window(*vtx.min(axis=0), *vtx.max(axis=0))
                if win is not None:
                    grid = np.stack(np.broadcast_arrays(xs[win[0], None], ys[None, win[1]]), axis=-1)
                    lower(win, np.maximum(ob.distance(grid), 0.0))
        return _Raster(float(x0), float(y0), float(cell), f)

    def node(self, p: np.ndarray) -> tuple[int, int]:
        """The node nearest to ``p`` (2,) [m]."""
        nx, ny = self.field.shape
        i = min(max(int(round((float(p[0]) - self.x0) / self.cell)), 0), nx - 1)
        j = min(max(int(round((float(p[1]) - self.y0) / self.cell)), 0), ny - 1)
        return i, j

    def xy(self, i: int, j: int) -> np.ndarray:
        return np.array([self.x0 + i * self.cell, self.y0 + j * self.cell])


def _bottleneck(ctx: _Context, a: np.ndarray, b: np.ndarray) -> tuple[float, tuple[float, float] | None]:
    """The widest way from ``a`` to ``b``: the largest clearance [m] a path between them can
    keep (within RASTER_MARGIN_M: raster nodes, 8-connected, bisection on the threshold) and
    the narrowest place (x, y) [m] on it; (0, None) when obstacles close every way."""
    from scipy import ndimage

    r = ctx.raster
    f = r.field
    sa, sb = r.node(a), r.node(b)
    ends = float(min(f[sa], f[sb]))

    def joined(t: float) -> tuple[bool, np.ndarray]:
        lab, _ = ndimage.label(f >= t, structure=_EIGHT)
        return bool(lab[sa] != 0 and lab[sa] == lab[sb]), lab

    ok, _ = joined(ends)
    if ok:  # an end is the narrowest place
        p = a if f[sa] <= f[sb] else b
        return float(ctx.world.clearance(p[None])[0]), (float(p[0]), float(p[1]))
    lo, hi = 0.0, ends
    ok, _ = joined(1e-9)
    if not ok:
        return 0.0, None
    for _k in range(16):
        mid = 0.5 * (lo + hi)
        ok, _ = joined(mid)
        if ok:
            lo = mid
        else:
            hi = mid
    # the saddle: nodes of the joined region at lo, outside the start's region at hi but
    # touching it; the widest of them
    _, lab_hi = joined(hi)
    side = lab_hi == lab_hi[sa]
    _, lab_lo = joined(lo)
    ring = ndimage.binary_dilation(side, structure=_EIGHT) & ~side & (lab_lo == lab_lo[sa])
    cand = np.flatnonzero(ring.ravel())
    k = int(cand[np.argmax(f.ravel()[cand])])
    i, j = np.unravel_index(k, f.shape)
    width, where = _refine_saddle(ctx, r.xy(int(i), int(j)), float(f[i, j]))
    return width, where


def _refine_saddle(ctx: _Context, p: np.ndarray, grid_width: float) -> tuple[float, tuple[float, float]]:
    """The exact narrowest place near the raster's saddle node ``p``: the closest pair of
    points across the gap there (alternating nearest points, exact for convex obstacles);
    half their distance at their middle, or -- the far side being a map bound, along which
    the route may run -- the whole distance at the bound. Falls back to the node when that
    disagrees with the raster by more than its error."""
    world = ctx.world
    fallback = (grid_width, (float(p[0]), float(p[1])))
    d, _, q1 = world.segment_nearest(p, p)
    if not math.isfinite(d):
        return fallback
    w, q2, on_bound = _across(world, q1)
    for _k in range(8):
        if on_bound or not math.isfinite(w):
            break
        _, back, back_on_bound = _across(world, q2)
        if back_on_bound or _dist(back, q1) < 1e-9:
            break
        q1 = back
        w, q2, on_bound = _across(world, q1)
    if not math.isfinite(w):
        return fallback
    width, mid = (w, q2) if on_bound else (w / 2.0, (q1 + q2) / 2.0)
    if abs(width - grid_width) > RASTER_MARGIN_M or world.clearance(mid[None])[0] < width - 1e-6:
        return fallback
    return width, (float(mid[0]), float(mid[1]))


def _across(world: CollisionWorld, q: np.ndarray) -> tuple[float, np.ndarray, bool]:
    """The far side of the gap at the obstacle point ``q``: (distance [m], nearest point (2,)
    on another obstacle or on a map bound, whether it is on a bound)."""
    w, q2 = world.nearest_across(q)
    x0, y0, x1, y1 = world.map.bounds
    on_bound = False
    for side_d, foot in ((q[0] - x0, (x0, q[1])), (x1 - q[0], (x1, q[1])),
                         (q[1] - y0, (q[0], y0)), (y1 - q[1], (q[0], y1))):
        if 1e-7 < side_d < w:
            w, q2, on_bound = float(side_d), np.array(foot, dtype=float), True
    return w, q2, on_bound


def _raster_leg(ctx: _Context, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """A path a..b (K, 2) [m] through raster nodes keeping ``clearance_m + RASTER_MARGIN_M``
    (so every segment keeps ``clearance_m``), simplified by shortcuts; None when there is none."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    r = ctx.raster
    f = r.field
    clr = ctx.clearance_m
    free = f >= clr + RASTER_MARGIN_M
    ends = [_raster_entry(ctx, free, p) for p in (a, b)]
    if ends[0] is None or ends[1] is None:
        return None
    nx, ny = f.shape
    index = np.full(f.shape, -1, dtype=np.int64)
    nodes = np.flatnonzero(free.ravel())
    index.ravel()[nodes] = np.arange(len(nodes))
    rows, cols, weights = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        j0, j1 = (0, ny - dj) if dj >= 0 else (-dj, ny)
        both = free[0:nx - di, j0:j1] & free[di:nx, j0 + dj:j1 + dj]
        rows.append(index[0:nx - di, j0:j1][both])
        cols.append(index[di:nx, j0 + dj:j1 + dj][both])
        weights.append(np.full(len(rows[-1]), r.cell * math.hypot(di, dj)))
    n = len(nodes)
    graph = csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    s0, g0 = int(index[ends[0]]), int(index[ends[1]])
    dist, pred = dijkstra(graph, directed=False, indices=s0, return_predecessors=True)
    if not np.isfinite(dist[g0]):
        return None
    chain = [g0]
    while chain[-1] != s0:
        chain.append(int(pred[chain[-1]]))
    ij = np.stack(np.unravel_index(nodes[np.array(chain[::-1])], f.shape), axis=-1)
    pts = np.column_stack([r.x0 + ij[:, 0] * r.cell, r.y0 + ij[:, 1] * r.cell])
    pts = np.vstack([a, pts, b])
    turns = [k for k in range(1, len(pts) - 1) if _turns(pts[k - 1], pts[k], pts[k + 1])]
    keep = [0, *turns, len(pts) - 1]
    return _gallop(ctx.world, pts[keep], clr)


def _raster_entry(ctx: _Context, free: np.ndarray, p: np.ndarray) -> tuple[int, int] | None:
    """The free node nearest to ``p`` (within 3 cells) that ``p`` reaches by a segment keeping
    the clearance; None if none."""
    r = ctx.raster
    i0, j0 = r.node(p)
    nx, ny = free.shape
    cands = []
    for i in range(max(0, i0 - 3), min(nx, i0 + 4)):
        for j in range(max(0, j0 - 3), min(ny, j0 + 4)):
            if free[i, j]:
                cands.append((float(np.hypot(*(r.xy(i, j) - p))), i, j))
    for _d, i, j in sorted(cands):
        if _segment_ok(ctx.world, p, r.xy(i, j), ctx.clearance_m):
            return i, j
    return None


def _turns(a: np.ndarray, v: np.ndarray, c: np.ndarray) -> bool:
    """True when the polyline a-v-c is not straight at v."""
    return abs(float((v[0] - a[0]) * (c[1] - v[1]) - (v[1] - a[1]) * (c[0] - v[0]))) > 1e-9


def _gallop(world: CollisionWorld, pts: np.ndarray, clearance_m: float) -> np.ndarray:
    """Greedy shortcuts for long polylines whose consecutive segments keep ``clearance_m``:
    from each kept vertex, the farthest vertex found by doubling the jump and then bisecting
    (O(log n) checks a step instead of O(n))."""
    n = len(pts)
    keep = [0]
    i = 0
    while i < n - 1:
        good, step = i + 1, 1
        while True:
            j = min(i + 2 * step, n - 1)
            if j <= good or not _segment_ok(world, pts[i], pts[j], clearance_m):
                bad = j if j > good else good
                break
            good, step = j, 2 * step
            if j == n - 1:
                bad = j
                break
        while bad - good > 1:
            mid = (good + bad) // 2
            if _segment_ok(world, pts[i], pts[mid], clearance_m):
                good = mid
            else:
                bad = mid
        keep.append(good)
        i = good
    return pts[keep]


# --------------------------------------------------------------------------- centring

@dataclass(frozen=True)
class _Way:
    """A direction (2,) to push a route vertex, how far [m], and whether it leads to the
    middle of a gap."""

    direction: np.ndarray
    reach: float
    to_middle: bool


@dataclass(frozen=True)
class _Move:
    """A centring move: replace the vertices ``lo..hi`` (none when lo > hi: insert before
    ``lo``) by ``point``; it lengthens the leg by ``cost`` [m] for ``gain`` [m] of room."""

    lo: int
    hi: int
    point: np.ndarray
    cost: float
    gain: float


class _Centring:
    """The centring pass of one leg (module docstring, step 6) toward ``target`` [m].

    The *room* of a point is its obstacle clearance, capped by its distance to the map bounds
    (the formation must fit inside them too) and at ``target``; a segment's room is the least
    over it (continuous). A move pushes one vertex -- inserted at a segment's closest
    approach, or the vertex there -- along the direction away from what is closest, to where
    its own room is largest, such that both segments at it keep their room and the required
    clearance; it is taken when the vertex gains CENTRE_MIN_GAIN_M of room (or reaches
    ``target``) and the leg stays within ``max_length`` [m].

    Sweeps first take only *gap* moves (the room along the push peaks below ``target``: the
    far side of a gap narrower than twice it; the vertex goes to the middle), then any.
    """

    def __init__(self, world: CollisionWorld, clearance_m: float, target: float,
                 max_length: float) -> None:
        self.world = world
        self.need = clearance_m + CHECK_MARGIN_M
        self.target = target
        self.bounds = world.map.bounds
        self.max_length = max_length
        self.length = 0.0

    def bound_gap(self, p: np.ndarray) -> float:
        x0, y0, x1, y1 = self.bounds
        return float(min(p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1]))

    def room(self, a: np.ndarray, b: np.ndarray) -> tuple[float, bool]:
        """(room [m], obstacle clearance >= the requirement) of segment a-b (a point if a is b)."""
        d = self.world.segment_clearance(a, b)
        return min(d, self.bound_gap(a), self.bound_gap(b), self.target), d >= self.need

    def closest(self, a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, list[_Way]]:
        """(room, closest point on a-b, what is closest to it (2,), the ways to push it):
        away from what is closest, and toward the middle of the gap there (if it is
        narrower than twice the target and the point is on its inner side)."""
        d, p, q = self.world.segment_nearest(a, b)
        ga, gb = self.bound_gap(a), self.bound_gap(b)
        x0, y0, x1, y1 = self.bounds
        if min(ga, gb) < d:
            p = a if ga <= gb else b
            sides = [(p[0] - x0, (1.0, 0.0)), (x1 - p[0], (-1.0, 0.0)),
                     (p[1] - y0, (0.0, 1.0)), (y1 - p[1], (0.0, -1.0))]
            room = min(ga, gb, self.target)
            gap, inward = min(sides, key=lambda s: s[0])
            foot = p - gap * np.array(inward)
            return room, p, foot, [_Way(np.array(inward), self.target - room, False)]
        room = min(d, self.target)
        away = p - q
        n = float(np.hypot(*away))
        if not n > 0:
            return room, p, q, []
        ways = [_Way(away / n, self.target - room, False)]
        w, q2, _ = _across(self.world, q)
        if w < 2.0 * self.target and float(np.dot(p - q, q2 - q)) >= 0.0:
            to_mid = (q + q2) / 2.0 - p
            dist = float(np.hypot(*to_mid))
            if dist > 1e-6:
                ways.insert(0, _Way(to_mid / dist, dist, True))
        return room, p, q, ways

    def run(self, pts: np.ndarray) -> np.ndarray:
        p = [np.asarray(v, dtype=float).copy() for v in pts]
        self.length = polyline_length(pts)
        cap = 4 * len(p) + 16  # vertices at most
        for gaps_only in (True, False):
            for _sweep in range(CENTRE_SWEEPS):
                moves = [m for i in range(len(p) - 1)
                         if (m := self._move(p, i, gaps_only)) is not None]
                # cheapest first (length per room gained), one move per stretch of the leg
                moves.sort(key=lambda m: (m.cost / m.gain, m.lo))
                taken: list[_Move] = []
                for m in moves:
                    if self.length + m.cost > self.max_length:
                        continue
                    if any(m.lo - 1 <= t.hi + 1 and t.lo - 1 <= m.hi + 1 for t in taken):
                        continue  # shares a segment with a move taken in this sweep
                    if m.lo > m.hi and len(p) + sum(t.lo > t.hi for t in taken) >= cap:
                        continue
                    taken.append(m)
                    self.length += m.cost
                if not taken:
                    break
                for m in sorted(taken, key=lambda m: -m.lo):
                    p[m.lo:m.hi + 1] = [m.point]
        return self._merge(p)

    def _move(self, p: list[np.ndarray], i: int, gaps_only: bool) -> _Move | None:
        """The move for segment i (p[i]-p[i+1]), or None: it replaces the vertices within
        CENTRE_SPAN_M of the segment's closest approach (none: a vertex is inserted) by one
        vertex pushed from there."""
        d, near, obs, ways = self.closest(p[i], p[i + 1])
        if d >= self.target - 1e-9 or not ways:
            return None
        if min(_dist(p[0], near), _dist(p[-1], near)) < CENTRE_KEEP_OFF_M:
            return None  # start, via and goal points stay, and nothing is put beside them
        lo, hi = i + 1, i  # the span p[lo..hi] to replace (empty when lo > hi)
        while lo - 1 >= 1 and _dist(p[lo - 1], near) < CENTRE_SPAN_M:
            lo -= 1
        while hi + 1 <= len(p) - 2 and _dist(p[hi + 1], near) < CENTRE_SPAN_M:
            hi += 1
        a, c = p[lo - 1], p[hi + 1]
        chain = p[lo - 1:hi + 2]
        old = min(self.room(chain[k], chain[k + 1])[0] for k in range(len(chain) - 1))
        before = sum(_dist(chain[k], chain[k + 1]) for k in range(len(chain) - 1))
        found = self._push(a, near, c, obs, ways, d, old, before, gaps_only)
        if found is None:
            return None
        q, room, to_middle = found
        # the chain must gain room (CENTRE_OPEN_GAIN_M away from gaps); where one of its new
        # segments gains less, that must be at a vertex a later move can push (not a start,
        # via or goal point)
        need = min(old + (CENTRE_MIN_GAIN_M if to_middle else CENTRE_OPEN_GAIN_M),
                   self.target - CENTRE_MIN_GAIN_M)
        for end, fixed, seg in ((a, lo - 1 == 0, (a, q)), (c, hi + 1 == len(p) - 1, (q, c))):
            r_seg, at, _ = self.world.segment_nearest(*seg)
            if min(r_seg, self.target) < need - 1e-9 and (fixed or _dist(at, end) > CENTRE_SPAN_M):
                return None
        return _Move(lo, hi, q, _dist(a, q) + _dist(q, c) - before, room - d)

    def _push(self, a: np.ndarray, v: np.ndarray, c: np.ndarray, obs: np.ndarray, ways: list[_Way],
              start: float, old: float, before: float, gaps_only: bool
              ) -> tuple[np.ndarray, float, bool] | None:
        """The point v (of room ``start``, ``obs`` closest to it) moved along one of ``ways``
        to where its room is largest, as the vertex of a-v'-c replacing a chain ``before`` [m]
        long of least room ``old``. Both new segments keep ``old`` and the required clearance,
        pass CENTRE_MIN_GAIN_M farther from ``obs`` (or at ``target``), the leg keeps its
        length cap and the move costs at most CENTRE_COST_RATIO metres per metre of room the
        point gains. Returns (v', its room, whether it went toward a gap's middle), or None
        when no such move gains CENTRE_MIN_GAIN_M (or reaches the target).
        With ``gaps_only``, only ways into the middle of a gap: toward its middle, or a push
        whose room peaks below the target."""
        x0, y0, x1, y1 = self.bounds
        spare = self.max_length - self.length + before
        best, best_s, best_mid = v, -math.inf, False

        for way in ways:
            def moved(delta: float, way: _Way = way) -> np.ndarray:
                q = v + delta * way.direction
                return np.array([min(max(q[0], x0), x1), min(max(q[1], y0), y1)])

            trials = [way.reach * (k + 1) / CENTRE_TRIALS for k in range(CENTRE_TRIALS)]
            here = [self.room(q, q)[0] for q in map(moved, trials)]
            if gaps_only and not way.to_middle:
                peak = int(np.argmax(here))
                if here[peak] >= self.target - 1e-9 or peak == len(here) - 1:
                    continue

            def score(delta: float, room_here: float | None = None,
                      moved: Any = moved, way: _Way = way) -> float:
                q = moved(delta)
                r = self.room(q, q)[0] if room_here is None else room_here
                after = _dist(a, q) + _dist(q, c)
                if (r <= start + 1e-9 or after > spare
                        or (not way.to_middle and after - before > CENTRE_COST_RATIO * (r - start))):
                    return -math.inf
                away = min(_point_segment_distance(obs, a, q), _point_segment_distance(obs, q, c))
                if away < min(start + CENTRE_MIN_GAIN_M, self.target) - 1e-9:
                    return -math.inf
                (r1, ok1), (r2, ok2) = self.room(a, q), self.room(q, c)
                if not (ok1 and ok2) or r1 < old - 1e-9 or r2 < old - 1e-9:
                    return -math.inf
                return r

            scores = [score(x, h) for x, h in zip(trials, here)]
            k = int(np.argmax(scores))
            if scores[k] == -math.inf:
                continue
            at, at_s = trials[k], scores[k]
            # golden section around the best trial
            lo = trials[k - 1] if k > 0 else 0.0
            hi = trials[k + 1] if k + 1 < len(trials) else trials[k]
            g = (math.sqrt(5.0) - 1.0) / 2.0
            u1, u2 = hi - g * (hi - lo), lo + g * (hi - lo)
            s1, s2 = score(u1), score(u2)
            for _k in range(CENTRE_REFINE_STEPS):
                if s1 >= s2:
                    hi, u2, s2 = u2, u1, s1
                    u1 = hi - g * (hi - lo)
                    s1 = score(u1)
                else:
                    lo, u1, s1 = u1, u2, s2
                    u2 = lo + g * (hi - lo)
                    s2 = score(u2)
            for x, sc in ((u1, s1), (u2, s2)):
                if sc > at_s + 1e-9:
                    at, at_s = x, sc
            if at_s > best_s + 1e-9:
                best, best_s, best_mid = moved(at), at_s, way.to_middle
        if best_s == -math.inf or (best_s - start < CENTRE_MIN_GAIN_M and best_s < self.target - 1e-9):
            return None
        return best, best_s, best_mid

    def _merge(self, p: list[np.ndarray]) -> np.ndarray:
        """Drop the vertices whose removal costs at most CENTRE_MERGE_TOL_M of room (against
        the segments of ``p`` the new one replaces)."""
        rooms = [self.room(p[k], p[k + 1])[0] for k in range(len(p) - 1)]
        out = [p[0]]
        spanned = math.inf  # least room of the segments of p from out[-1] to p[k]
        for k in range(1, len(p) - 1):
            spanned = min(spanned, rooms[k - 1])
            r, ok = self.room(out[-1], p[k + 1])
            if ok and r >= min(spanned, rooms[k]) - CENTRE_MERGE_TOL_M:
                continue
            out.append(p[k])
            spanned = math.inf
        out.append(p[-1])
        return np.array(out)


def _dist(a: np.ndarray, b: np.ndarray) -> float:
    return math.hypot(float(b[0] - a[0]), float(b[1] - a[1]))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    dx, dy = float(b[0] - a[0]), float(b[1] - a[1])
    dd = dx * dx + dy * dy
    t = ((float(p[0]) - float(a[0])) * dx + (float(p[1]) - float(a[1])) * dy) / dd if dd > 0 else 0.0
    t = min(max(t, 0.0), 1.0)
    return math.hypot(float(p[0]) - float(a[0]) - t * dx, float(p[1]) - float(a[1]) - t * dy)


def _centre_leg(world: CollisionWorld, leg: np.ndarray, clearance_m: float, pref: float) -> np.ndarray:
    """The leg (K, 2) centred toward ``pref`` (module docstring, step 6), at most
    PREFERRED_LENGTH_RATIO longer."""
    limit = PREFERRED_LENGTH_RATIO * polyline_length(leg)
    return _Centring(world, clearance_m, pref, limit).run(leg)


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
