"""Corners of the smooth path: the spiral-arc-spiral each route corner gets, as large as the
map allows up to what the formation needs, so that the filleted path keeps the route clearance.

Geometry over numpy arrays (formats/path.py builds the corners; the map's analytic distance
checks them); no OMPL, no scheduling decisions.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from formats.errors import PlanningError
from formats.maps import Map
from formats.path import DEFAULT_CORNER_RADIUS_M, RoutePath

#: Spiral length per metre of corner radius: each spiral turns the path by 0.5 rad at most
#: (tests/planner/test_corners.py: continuous curvature, no slowdown on the paper route).
SPIRAL_PER_RADIUS = 1.0
#: Smallest corner radius [m]; a corner that cannot keep the clearance with it moves its
#: route point outward instead (tests/planner/test_corners.py).
MIN_CORNER_RADIUS_M = 0.5
#: The corner radius the formation asks for is this much above the radius at which its
#: outermost slot would just reach the speed or curvature budget at the reference speed.
RADIUS_HEADROOM = 1.25
#: Sample spacing [m] of the corner clearance check. The clearance is 1-Lipschitz along the
#: curve, so no point is lower than the sampled minimum minus half a spacing; near the
#: limit, every local minimum within a spacing of the lowest is resampled finer.
CORNER_SAMPLE_M = 0.05
#: Samples per refinement round and rounds (spacing 0.05 m / 32^2: the bound is < 0.03 mm).
REFINE_SAMPLES = 64
REFINE_ROUNDS = 2
#: Bisection steps on a corner's radius (resolution (radius - 0.5 m) / 64).
RADIUS_STEPS = 6
#: Route points joined by legs shorter than this [m] are merged into one corner where the
#: legs around them meet (planner/corners.py ``merge_wraps``).
MERGE_LEG_M = 2.0
#: The smooth path passes a map waypoint's corner at most this far [m] from the waypoint
#: (the executor counts a waypoint reached within 1.5 m: executor/runtime.py RuntimeConfig).
WAYPOINT_PASS_M = 1.0
#: Outward moves [m] tried for a route point whose corner cannot keep the clearance.
PUSH_STEPS_M = (0.05, 0.1, 0.2, 0.4, 0.8, 1.6)

SegmentOk = Callable[[np.ndarray, np.ndarray], bool]


def formation_radius_m(cross_m: float, speed: float, max_speed: float, max_accel: float,
                       lateral_accel_frac: float = 0.6, speed_frac: float = 0.95) -> float:
    """Corner radius the formation asks for: the larger of the radii at which the outermost
    slot would move at ``speed_frac`` max_speed or feel ``lateral_accel_frac`` max_accel, times
    :data:`RADIUS_HEADROOM`.

    Parameters
    ----------
    cross_m : float [m], lateral distance of the outermost slot from the RV (sign ignored):
        the slot to the outside of the turn.
    speed : float [m/s], the reference speed.
    max_speed : float [m/s], vehicle speed limit; max_accel : float [m/s^2], vehicle
        acceleration limit.
    lateral_accel_frac : float, fraction of ``max_accel`` allowed as lateral acceleration
        (default 0.6).
    speed_frac : float, fraction of ``max_speed`` the outer slot may reach (default 0.95).

    Returns
    -------
    float [m], at least the default fillet radius ``DEFAULT_CORNER_RADIUS_M`` (2.5).
    """
    c = abs(float(cross_m))
    v = float(speed)
    a_lat = lateral_accel_frac * float(max_accel)
    v_b = speed_frac * float(max_speed)
    r_speed = c * v / (v_b - v) if v_b > v else math.inf
    r_acc = (v * v + math.sqrt(v ** 4 + 4.0 * a_lat * v * v * c)) / (2.0 * a_lat)
    return max(DEFAULT_CORNER_RADIUS_M, RADIUS_HEADROOM * max(r_speed, r_acc))


def path_clearance(mp: Map, path: RoutePath, sigma: np.ndarray) -> np.ndarray:
    """Distance of path points to the obstacles and the map bounds.

    Parameters
    ----------
    mp : formats.maps.Map, the obstacles and bounds.
    path : RoutePath, the smooth path.
    sigma : (K,) float array [m], smooth arc lengths of the points.

    Returns
    -------
    (K,) float array [m], signed distance to the nearest obstacle or bound (< 0 inside an
    obstacle or outside the bounds).
    """
    p = path.position(sigma)
    xmin, ymin, xmax, ymax = mp.bounds
    d = np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - ymin, ymax - p[:, 1]])
    if mp.obstacles:
        d = np.minimum(d, mp.distance(p))
    return d


def corner_clearance(mp: Map, path: RoutePath, k: int, need_m: float = math.inf) -> float:
    """Smallest clearance of the smooth path over the corner at a route point.

    Parameters
    ----------
    mp : formats.maps.Map, the obstacles and bounds.
    path : RoutePath, the smooth path.
    k : int, index of the interior route point.
    need_m : float [m], the clearance wanted (default inf); see :func:`curve_clearance`.

    Returns
    -------
    float [m], the clearance (inf when the point is passed straight).
    """
    a, b = path.corner_sigma(k)
    if b <= a:
        return math.inf
    return curve_clearance(mp, path, a, b, need_m)


def curve_clearance(mp: Map, path: RoutePath, a: float, b: float, need_m: float = math.inf) -> float:
    """Smallest clearance [m] of the smooth path between smooth arc lengths ``a`` and ``b``
    [m]: sampled every :data:`CORNER_SAMPLE_M`; when the samples stay more than half a
    spacing above ``need_m`` [m], that lower bound (sampled minimum - half a spacing) is
    returned, otherwise every local minimum within a spacing of the lowest sample is refined
    by denser resampling around it (``REFINE_SAMPLES`` points, ``REFINE_ROUNDS`` rounds) and
    the smallest value found returned.

    Parameters
    ----------
    mp : formats.maps.Map, the obstacles and bounds.
    path : RoutePath, the smooth path.
    a, b : float [m], smooth arc lengths (sigma) of the stretch, a <= b.
    need_m : float [m], the clearance wanted (default inf: always refine).

    Returns
    -------
    float [m], a lower bound of the smallest clearance over the stretch.
    """
    n = max(3, int(math.ceil((b - a) / CORNER_SAMPLE_M)) + 1)
    sg = np.linspace(a, b, n)
    h = (b - a) / (n - 1)
    d = path_clearance(mp, path, sg)
    low = float(d.min())
    if low - 0.5 * h >= need_m:
        return low - 0.5 * h
    interior = np.r_[True, d[1:-1] <= np.minimum(d[:-2], d[2:]), True]
    centres = sg[np.flatnonzero(interior & (d <= low + h))]
    for _ in range(REFINE_ROUNDS):
        u = np.linspace(-h, h, REFINE_SAMPLES)
        x = np.clip(centres[:, None] + u[None, :], a, b)
        f = path_clearance(mp, path, x.ravel()).reshape(x.shape)
        low = min(low, float(f.min()))
        h = 2.0 * h / (REFINE_SAMPLES - 1)
        centres = x[np.arange(len(x)), np.argmin(f, axis=1)]
    return low - 0.5 * h


def merge_wraps(route: np.ndarray, segment_ok: SegmentOk, fixed: Sequence[bool],
                min_leg_m: float) -> tuple[np.ndarray, list[bool]]:
    """Replace runs of route points joined by legs shorter than ``min_leg_m`` [m] (a polygon
    wrapped around an obstacle's corner) by the one point where the legs before and after the
    run meet, when both extended legs pass ``segment_ok``: one corner with room for a curve
    instead of many that have none. Map waypoints (``fixed``) are kept.

    Parameters
    ----------
    route : (K, 2) float array [m], the route points, start to goal.
    segment_ok : callable (a, b) -> bool, whether the segment between two points (2,) [m]
        is acceptable (the route planner's continuous check).
    fixed : (K,) sequence of bool, route points that must stay (map waypoints).
    min_leg_m : float [m], legs shorter than this are merged.

    Returns
    -------
    route : (K', 2) float array [m], K' <= K, merged points rounded to 4 decimals.
    fixed : list of bool, ``fixed`` for the points kept (False for merged points).
    """
    pts = [np.asarray(p, float) for p in route]
    fx = list(fixed)
    k = 1
    while k < len(pts) - 1:
        j = k
        while (j + 1 < len(pts) - 1 and not fx[j] and not fx[j + 1]
               and float(np.linalg.norm(pts[j + 1] - pts[j])) < min_leg_m):
            j += 1
        if j > k and not fx[k]:
            q = _meet(pts[k - 1], pts[k], pts[j], pts[j + 1])
            if q is not None:
                q = np.round(q, 4)
                if segment_ok(pts[k - 1], q) and segment_ok(q, pts[j + 1]):
                    pts[k:j + 1] = [q]
                    fx[k:j + 1] = [False]
        k += 1
    return np.array(pts), fx


def _meet(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray | None:
    """Where the line a->b (extended beyond b) meets the line c->d (extended before c), or
    None when they are parallel or meet behind either leg."""
    u, w = b - a, d - c
    den = u[0] * w[1] - u[1] * w[0]
    if abs(den) < 1e-12:
        return None
    r = c - a
    t = (r[0] * w[1] - r[1] * w[0]) / den
    s_ = (r[0] * u[1] - r[1] * u[0]) / den
    if t < 1.0 - 1e-9 or s_ > 1e-9:
        return None
    return a + t * u


def choose_corners(route: np.ndarray, mp: Map, clearance_m: float, radius_m: float,
                   segment_ok: SegmentOk, fixed: Sequence[bool] | None = None
                   ) -> tuple[np.ndarray, tuple[tuple[float, float], ...]]:
    """The corners of the smooth path of ``route`` (K, 2) [m]: for every interior point, the
    largest radius up to ``radius_m`` [m] (spirals :data:`SPIRAL_PER_RADIUS` times as long)
    whose curve keeps ``clearance_m`` [m] from the obstacles and bounds of ``mp``. A corner
    that cannot keep it even at :data:`MIN_CORNER_RADIUS_M` moves its route point outward
    (the two legs must still pass ``segment_ok``: the route planner's continuous check),
    unless the point is ``fixed`` (a map waypoint).

    Parameters
    ----------
    route : (K, 2) float array [m], the route points, start to goal.
    mp : formats.maps.Map, the obstacles and bounds.
    clearance_m : float [m], the clearance the smooth path must keep.
    radius_m : float [m], largest corner radius (:func:`formation_radius_m`).
    segment_ok : callable (a, b) -> bool on two points (2,) [m], whether a leg is acceptable.
    fixed : (K,) sequence of bool or None, map waypoints among the route points (default
        None: none); they are not moved or merged.

    Returns
    -------
    route : (K', 2) float array [m], the (possibly merged and moved) route; returned unchanged
        for K < 3.
    corners : tuple of (radius [m], spiral length [m]), one per interior point of ``route``
        (empty for K < 3).

    Raises
    ------
    PlanningError
        A corner keeps the clearance with no radius and no outward move; the message names
        the route point and the clearance reached.
    """
    pts = np.array(route, dtype=float)
    if len(pts) < 3:
        return pts, ()
    fixed = [False] * len(pts) if fixed is None else list(fixed)
    pts, fixed = merge_wraps(pts, segment_ok, fixed, MERGE_LEG_M)
    n = len(pts)
    corners = [(radius_m, SPIRAL_PER_RADIUS * radius_m)] * (n - 2)
    for _ in range(2):           # a later corner can shrink an earlier one on a short leg
        changed = False
        for k in range(1, n - 1):
            ok, best = _fit_corner(pts, corners, k, mp, clearance_m, radius_m, fixed[k])
            if not ok:
                pts, best = _push_corner(pts, corners, k, mp, clearance_m, segment_ok, fixed[k])
            if best != corners[k - 1]:
                corners[k - 1] = best
                changed = True
        if not changed:
            break
    return pts, tuple(corners)


def _fit_corner(pts: np.ndarray, corners: list[tuple[float, float]], k: int, mp: Map,
                clearance_m: float, radius_m: float, waypoint: bool = False
                ) -> tuple[bool, tuple[float, float]]:
    """(fits, (radius, spiral)): the largest radius <= ``radius_m`` for corner ``k`` keeping
    ``clearance_m`` (and, at a map ``waypoint``, passing it within :data:`WAYPOINT_PASS_M`),
    by bisection; (False, smallest tried) when not even the smallest does."""
    def test(r: float) -> bool:
        trial = list(corners)
        trial[k - 1] = (r, SPIRAL_PER_RADIUS * r)
        path = RoutePath.build(pts, DEFAULT_CORNER_RADIUS_M, trial)
        if waypoint and _pass_distance(path, k) > WAYPOINT_PASS_M:
            return False
        return corner_clearance(mp, path, k, clearance_m) >= clearance_m

    if test(radius_m):
        return True, (radius_m, SPIRAL_PER_RADIUS * radius_m)
    lo = MIN_CORNER_RADIUS_M
    if lo >= radius_m or not test(lo):
        return False, (lo, SPIRAL_PER_RADIUS * lo)
    hi = radius_m
    for _ in range(RADIUS_STEPS):
        mid = 0.5 * (lo + hi)
        if test(mid):
            lo = mid
        else:
            hi = mid
    r = float(round(lo, 4))
    while r > MIN_CORNER_RADIUS_M and not test(r):  # rounding must not cross the limit
        r = float(round(r - 1e-4, 4))
    return True, (r, SPIRAL_PER_RADIUS * r)


def _pass_distance(path: RoutePath, k: int) -> float:
    """How far [m] the smooth path passes from interior route point ``k``."""
    a, b = path.corner_sigma(k)
    if b <= a:
        return 0.0
    sg = np.linspace(a, b, 201)
    return float(np.hypot(*(path.position(sg) - path.route[k]).T).min())


def _push_corner(pts: np.ndarray, corners: list[tuple[float, float]], k: int, mp: Map,
                 clearance_m: float, segment_ok: SegmentOk, fixed: bool
                 ) -> tuple[np.ndarray, tuple[float, float]]:
    """Move route point ``k`` outward along its corner's bisector until the corner keeps
    ``clearance_m`` at :data:`MIN_CORNER_RADIUS_M` and both legs pass ``segment_ok``."""
    a, v, c = pts[k - 1], pts[k], pts[k + 1]
    d_in = (v - a) / max(float(np.linalg.norm(v - a)), 1e-12)
    d_out = (c - v) / max(float(np.linalg.norm(c - v)), 1e-12)
    out = d_in - d_out
    norm = float(np.linalg.norm(out))
    r = MIN_CORNER_RADIUS_M
    trial = list(corners)
    trial[k - 1] = (r, SPIRAL_PER_RADIUS * r)
    if not fixed and norm > 1e-9:
        out /= norm
        for step in PUSH_STEPS_M:
            q = pts.copy()
            q[k] = np.round(v + out * step, 4)
            if not (segment_ok(q[k - 1], q[k]) and segment_ok(q[k], q[k + 1])):
                continue
            path = RoutePath.build(q, DEFAULT_CORNER_RADIUS_M, trial)
            if corner_clearance(mp, path, k, clearance_m) >= clearance_m:
                return q, (r, SPIRAL_PER_RADIUS * r)
    got = corner_clearance(mp, RoutePath.build(pts, DEFAULT_CORNER_RADIUS_M, trial), k)
    raise PlanningError(
        f"the route's corner at ({v[0]:.2f}, {v[1]:.2f}) comes {max(got, 0.0):.2f} m from an "
        f"obstacle even with a {r:g} m radius (the route needs {clearance_m:.2f} m)"
        + (" and the point is a map waypoint" if fixed else " and no outward move helps"),
        where=(float(v[0]), float(v[1])))
