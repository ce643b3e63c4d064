"""FCL collision world of a map's static obstacles: disc tests, point and segment clearances.

Built once per map; answers geometric queries only. No planning, no schedule logic, no I/O.

Representation (all in the plane z = 0):

* ``Circle`` -> ``fcl.Sphere`` at the circle's centre (a sphere cut by z = 0 is the disc, so
  sphere-sphere and sphere-capsule distances are exact);
* ``Box`` and ``Polygon`` -> a *flat* ``fcl.BVHModel`` of the polygon's ear-cut triangulation
  (``mapbox_earcut``) at z = 0. A flat triangle set is the filled 2-D region, so a disc
  (sphere centred at z = 0) that overlaps it collides with it, and distances are planar. FCL's
  sphere-triangle routine is exact; capsule-triangle goes through GJK (libccd), measured
  within 1e-5 m of the analytic distance. FCL's ``Box`` primitive is *not* used: its
  capsule-box GJK distance was measured off by up to 5 cm.

Segments (the continuous route check, :meth:`CollisionWorld.segment_clearance` and
:meth:`CollisionWorld.segment_nearest`) are measured in closed form in the plane instead:
segment-to-segment distances against every polygon edge, segment-to-centre distances for
circles. FCL's capsule-triangle GJK agrees within 1e-5 m on random segments, but can be
7.6 mm too large for a short segment grazing the corner of a long tilted box
(tests/planner/test_route_narrow.py::test_segment_grazing_a_long_box_corner); the closed
form has no such cases and is faster from Python.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from formats.maps import Box, Circle, Map, Polygon

#: Radius [m] of the tiny sphere that stands for a point in FCL queries (added back).
PROBE_RADIUS_M = 1e-9

#: Bound [m] on the error of :meth:`CollisionWorld.segment_clearance` (closed form: rounding
#: only, ~1e-12 m) kept as the margin callers add for a strict bound.
SEGMENT_TOLERANCE_M = 1e-5
#: A route segment is accepted when it keeps ``clearance + CHECK_MARGIN_M`` by
#: :meth:`CollisionWorld.segment_clearance` (covers its error, SEGMENT_TOLERANCE_M).
CHECK_MARGIN_M = 10 * SEGMENT_TOLERANCE_M


class CollisionWorld:
    """FCL objects for the static obstacles of ``mp``, with a numpy AABB prefilter.

    Parameters
    ----------
    mp : the validated map; its obstacles are converted once.
    """

    def __init__(self, mp: Map) -> None:
        import fcl  # heavy import kept lazy (formca --help must stay instant)

        self._fcl = fcl
        self.map = mp
        objs: list[Any] = []
        boxes: list[tuple[float, float, float, float]] = []
        for ob in mp.obstacles:
            obj, aabb = _fcl_object(fcl, ob)
            objs.append(obj)
            boxes.append(aabb)
        self._objs = objs
        #: (n, 4) float array [m]: xmin, ymin, xmax, ymax of every obstacle.
        self.aabbs = np.asarray(boxes, dtype=float).reshape(-1, 4)
        self._items = [(b[0], b[1], b[2], b[3], o) for b, o in zip(boxes, objs)]
        # closed-form shapes for the segment queries (see _planar_shape)
        self._shapes = [(b[0], b[1], b[2], b[3], _planar_shape(ob)) for b, ob in zip(boxes, mp.obstacles)]
        self._disc_probe: dict[float, Any] = {}
        self._xyz = np.zeros(3)
        self._creq = fcl.CollisionRequest()

    # ----------------------------------------------------------------- hot path
    def disc_free(self, x: float, y: float, radius: float) -> bool:
        """Whether a disc touches no obstacle.

        The hot path of OMPL's validity checker: one cached FCL sphere per radius, AABB
        prefilter in plain Python, a fresh ``CollisionResult`` per FCL call.

        Parameters
        ----------
        x, y : float [m], the disc's centre.
        radius : float [m], the disc's radius.

        Returns
        -------
        bool, True when the disc touches no obstacle.
        """
        probe = self._disc_probe.get(radius)
        if probe is None:
            if len(self._disc_probe) >= 64:  # callers use a handful of radii; stay bounded
                self._disc_probe.clear()
            probe = self._fcl.CollisionObject(self._fcl.Sphere(float(radius)), self._fcl.Transform())
            self._disc_probe[radius] = probe
        placed = False
        collide, result, req = self._fcl.collide, self._fcl.CollisionResult, self._creq
        for x0, y0, x1, y1, obj in self._items:
            if x < x0 - radius or x > x1 + radius or y < y0 - radius or y > y1 + radius:
                continue
            if not placed:
                xyz = self._xyz
                xyz[0] = x
                xyz[1] = y
                probe.setTranslation(xyz)
                placed = True
            if collide(probe, obj, req, result()):
                return False
        return True

    # ----------------------------------------------------------------- distances
    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest obstacle surface.

        Parameters
        ----------
        points : (K, 2) float array [m]

        Returns
        -------
        (K,) float array [m]; 0 where a point lies inside (or on) an obstacle, ``inf`` when the
        map has no obstacles.
        """
        fcl = self._fcl
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        out = np.full(len(pts), np.inf)
        if not self._objs:
            return out
        probe = fcl.CollisionObject(fcl.Sphere(PROBE_RADIUS_M), fcl.Transform())
        lower = _aabb_point_distance(self.aabbs, pts)  # (K, n) lower bounds
        xyz = np.zeros(3)
        for k in range(len(pts)):
            xyz[0], xyz[1] = pts[k]
            probe.setTranslation(xyz)
            out[k] = self._min_distance(probe, lower[k], PROBE_RADIUS_M)
        return out

    def segment_clearance(self, a: np.ndarray, b: np.ndarray) -> float:
        """Minimum distance from the segment ``a``-``b`` to the obstacles.

        Continuous (the whole segment, not samples), in closed form (see the module
        docstring): 0 when the segment touches, crosses or lies inside an obstacle; exact to
        rounding (well inside ``SEGMENT_TOLERANCE_M``). Obstacles are visited in order of
        their AABB distance (plain Python: this runs thousands of times per route).

        Parameters
        ----------
        a, b : (2,) float arrays [m], the segment's ends.

        Returns
        -------
        float [m], the distance (inf on an empty map).
        """
        return self._nearest(float(a[0]), float(a[1]), float(b[0]), float(b[1]))[0]

    def segment_keeps(self, a: np.ndarray, b: np.ndarray, clearance_m: float) -> bool:
        """Whether a segment keeps a clearance from every obstacle, continuously.

        Parameters
        ----------
        a, b : (2,) float arrays [m], the segment's ends.
        clearance_m : float [m], the clearance to keep (:data:`CHECK_MARGIN_M` is added).

        Returns
        -------
        bool, :meth:`segment_clearance` >= ``clearance_m + CHECK_MARGIN_M``.
        """
        return self.segment_clearance(a, b) >= clearance_m + CHECK_MARGIN_M

    def segment_nearest(self, a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """Closest approach of the segment ``a``-``b`` to the obstacles.

        Parameters
        ----------
        a, b : (2,) float arrays [m], the segment's ends.

        Returns
        -------
        (distance [m], point on the segment (2,) [m], nearest obstacle point (2,) [m]);
        distance 0 (both points where the segment meets the obstacle) when it touches,
        crosses or lies inside one; (inf, a, a) on an empty map.
        """
        d, (px, py, qx, qy) = self._nearest(float(a[0]), float(a[1]), float(b[0]), float(b[1]))
        return d, np.array([px, py]), np.array([qx, qy])

    def nearest_across(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """The far side of the gap at ``q``: the nearest of the obstacles that do not touch ``q``
        (farther than 1e-7 m).

        Parameters
        ----------
        q : (2,) float array [m], a point on one obstacle's surface.

        Returns
        -------
        distance : float [m] (inf when there is no such obstacle).
        point : (2,) float array [m], the nearest point on it (``q`` when there is none).
        """
        qx, qy = float(q[0]), float(q[1])
        best, best_pt = math.inf, (qx, qy)
        for x0, y0, x1, y1, (is_circle, shape) in self._shapes:
            gx = x0 - qx if x0 > qx else (qx - x1 if qx > x1 else 0.0)
            gy = y0 - qy if y0 > qy else (qy - y1 if qy > y1 else 0.0)
            if math.hypot(gx, gy) >= best:
                continue
            fn = _segment_circle if is_circle else _segment_polygon
            d, (_px, _py, ox, oy) = fn(qx, qy, qx, qy, shape)
            if 1e-7 < d < best:
                best, best_pt = d, (ox, oy)
        return best, np.array(best_pt)

    def _nearest(self, ax: float, ay: float, bx: float, by: float
                 ) -> tuple[float, tuple[float, float, float, float]]:
        """:meth:`segment_nearest` on plain floats: (distance, (px, py, qx, qy))."""
        best, best_pts = math.inf, (ax, ay, ax, ay)
        if not self._shapes:
            return best, best_pts
        sx0, sx1 = (ax, bx) if ax <= bx else (bx, ax)
        sy0, sy1 = (ay, by) if ay <= by else (by, ay)
        order = []
        for k, (x0, y0, x1, y1, _shape) in enumerate(self._shapes):
            gx = x0 - sx1 if x0 > sx1 else (sx0 - x1 if sx0 > x1 else 0.0)
            gy = y0 - sy1 if y0 > sy1 else (sy0 - y1 if sy0 > y1 else 0.0)
            order.append((math.hypot(gx, gy), k))
        order.sort()
        for lb, k in order:
            if lb >= best:
                break
            is_circle, shape = self._shapes[k][4]
            if is_circle:
                d, pts = _segment_circle(ax, ay, bx, by, shape)
            else:
                d, pts = _segment_polygon(ax, ay, bx, by, shape)
            if d < best:
                best, best_pts = d, pts
                if d <= 0.0:
                    break
        return best, best_pts

    def polyline_clearance(self, points: np.ndarray) -> np.ndarray:
        """Continuous clearance of every segment of a polyline.

        Parameters
        ----------
        points : (K, 2) float array [m], K >= 2

        Returns
        -------
        (K-1,) float array [m]: :meth:`segment_clearance` of each segment.
        """
        p = np.asarray(points, dtype=float)
        return np.array([self.segment_clearance(p[i], p[i + 1]) for i in range(len(p) - 1)])

    def nearest_obstacle_point(self, point: np.ndarray) -> tuple[float, np.ndarray]:
        """Nearest obstacle-surface point to a point (FCL distance queries).

        Used to push a route point away from an obstacle.

        Parameters
        ----------
        point : (2,) float array [m].

        Returns
        -------
        distance : float [m] (inf on an empty map, 0 inside an obstacle).
        nearest : (2,) float array [m], the nearest obstacle-surface point (a copy of
            ``point`` on an empty map or inside an obstacle).
        """
        fcl = self._fcl
        p = np.asarray(point, dtype=float)
        if not self._objs:
            return math.inf, p.copy()
        probe = fcl.CollisionObject(fcl.Sphere(PROBE_RADIUS_M), fcl.Transform(np.array([p[0], p[1], 0.0])))
        best, best_pt = math.inf, p.copy()
        for obj in self._objs:
            req = fcl.DistanceRequest(enable_nearest_points=True)
            res = fcl.DistanceResult()
            d = fcl.distance(probe, obj, req, res)
            if d <= PROBE_RADIUS_M:
                return 0.0, p.copy()
            if d + PROBE_RADIUS_M < best:
                best = d + PROBE_RADIUS_M
                best_pt = np.asarray(res.nearest_points[1], dtype=float)[:2].copy()
        return best, best_pt

    # ----------------------------------------------------------------- internals
    def _min_distance(self, probe: Any, lower: np.ndarray, probe_radius: float) -> float:
        """Min FCL distance from ``probe`` (of radius ``probe_radius`` [m]) to all obstacles,
        skipping those whose AABB lower bound (n,) [m] already exceeds the best so far.
        Fresh request/result per query (FCL results accumulate)."""
        fcl = self._fcl
        best = math.inf
        for i in np.argsort(lower, kind="stable"):
            if lower[i] >= best:
                break
            d = fcl.distance(probe, self._objs[i], fcl.DistanceRequest(), fcl.DistanceResult())
            if d <= probe_radius:  # unsigned: -1 or ~0 (either sign) when colliding
                return 0.0
            best = min(best, d + probe_radius)
        return max(best, 0.0)


def _planar_shape(ob: Circle | Polygon | Box) -> tuple[bool, tuple[Any, ...]]:
    """(True, (cx, cy, r)) for a circle, else (False, the polygon's (x, y) vertices)."""
    if isinstance(ob, Circle):
        return True, (float(ob.center[0]), float(ob.center[1]), float(ob.radius))
    return False, tuple((float(x), float(y)) for x, y in np.asarray(ob.vertices, dtype=float))


def _point_segment(px: float, py: float, ax: float, ay: float, dx: float, dy: float,
                   dd: float) -> tuple[float, float, float]:
    """Distance [m] from (px, py) to the segment from (ax, ay) along (dx, dy) (squared length
    ``dd``), and the segment's nearest point."""
    t = ((px - ax) * dx + (py - ay) * dy) / dd if dd > 0.0 else 0.0
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
    cx, cy = ax + t * dx, ay + t * dy
    return math.hypot(px - cx, py - cy), cx, cy


def _segment_circle(ax: float, ay: float, bx: float, by: float, circle: tuple[float, ...]
                    ) -> tuple[float, tuple[float, float, float, float]]:
    """Distance [m] from segment a-b to a disc (cx, cy, r), with (segment point, disc point)."""
    cx, cy, r = circle
    dx, dy = bx - ax, by - ay
    d, px, py = _point_segment(cx, cy, ax, ay, dx, dy, dx * dx + dy * dy)
    if d <= r:
        return 0.0, (px, py, px, py)
    f = r / d
    return d - r, (px, py, cx + (px - cx) * f, cy + (py - cy) * f)


def _segment_polygon(ax: float, ay: float, bx: float, by: float, verts: tuple[tuple[float, float], ...]
                     ) -> tuple[float, tuple[float, float, float, float]]:
    """Distance [m] from segment a-b to a filled simple polygon, with (segment point, polygon
    point): 0 when the segment crosses an edge or lies inside; otherwise the least of the
    endpoint-to-edge and vertex-to-segment distances (exact for non-crossing segments)."""
    dx, dy = bx - ax, by - ay
    dd = dx * dx + dy * dy
    best, pts = math.inf, (ax, ay, ax, ay)
    n = len(verts)
    inside = False
    for i in range(n):
        cx, cy = verts[i]
        ex, ey = verts[i + 1 if i + 1 < n else 0]
        fx, fy = ex - cx, ey - cy
        o1 = dx * (cy - ay) - dy * (cx - ax)
        o2 = dx * (ey - ay) - dy * (ex - ax)
        if (o1 < 0.0 < o2) or (o2 < 0.0 < o1):
            o3 = fx * (ay - cy) - fy * (ax - cx)
            o4 = fx * (by - cy) - fy * (bx - cx)
            if (o3 < 0.0 < o4) or (o4 < 0.0 < o3):
                t = o3 / (o3 - o4)
                x, y = ax + t * dx, ay + t * dy
                return 0.0, (x, y, x, y)
        ff = fx * fx + fy * fy
        d, qx, qy = _point_segment(ax, ay, cx, cy, fx, fy, ff)
        if d < best:
            best, pts = d, (ax, ay, qx, qy)
        d, qx, qy = _point_segment(bx, by, cx, cy, fx, fy, ff)
        if d < best:
            best, pts = d, (bx, by, qx, qy)
        d, px, py = _point_segment(cx, cy, ax, ay, dx, dy, dd)
        if d < best:
            best, pts = d, (px, py, cx, cy)
        if (cy > ay) != (ey > ay) and ax < cx + (ay - cy) * fx / fy:  # even-odd test of a
            inside = not inside
    if inside or best <= 0.0:
        return 0.0, (ax, ay, ax, ay) if inside else pts
    return best, pts


def _fcl_object(fcl: Any, ob: Circle | Polygon | Box) -> tuple[Any, tuple[float, float, float, float]]:
    """FCL collision object and 2-D AABB (xmin, ymin, xmax, ymax) [m] for one obstacle."""
    if isinstance(ob, Circle):
        cx, cy, r = float(ob.center[0]), float(ob.center[1]), float(ob.radius)
        obj = fcl.CollisionObject(fcl.Sphere(r), fcl.Transform(np.array([cx, cy, 0.0])))
        return obj, (cx - r, cy - r, cx + r, cy + r)
    verts = np.asarray(ob.vertices, dtype=float)
    tris = triangulate(verts)
    model = fcl.BVHModel()
    model.beginModel(len(verts), len(tris))
    model.addSubModel(np.c_[verts, np.zeros(len(verts))], tris)
    model.endModel()
    obj = fcl.CollisionObject(model, fcl.Transform())
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    return obj, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def triangulate(vertices: np.ndarray) -> np.ndarray:
    """Ear-cut triangulation of a simple polygon.

    Parameters
    ----------
    vertices : (K, 2) float array [m], K >= 3, no repeated closing point

    Returns
    -------
    (K-2, 3) int array of vertex indices.
    """
    import mapbox_earcut as earcut

    v = np.asarray(vertices, dtype=np.float64)
    idx = np.asarray(earcut.triangulate_float64(v, np.array([len(v)], dtype=np.uint32)), dtype=np.int64)
    return idx.reshape(-1, 3)


def _aabb_point_distance(aabbs: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(K, n) distance [m] from each point (K, 2) to each AABB (n, 4): a lower bound."""
    dx = np.maximum(np.maximum(aabbs[None, :, 0] - pts[:, None, 0], pts[:, None, 0] - aabbs[None, :, 2]), 0.0)
    dy = np.maximum(np.maximum(aabbs[None, :, 1] - pts[:, None, 1], pts[:, None, 1] - aabbs[None, :, 3]), 0.0)
    return np.hypot(dx, dy)


def _aabb_aabb_distance(aabbs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(M, n) distance [m] between query boxes (M, 4) and obstacle AABBs (n, 4)."""
    dx = np.maximum(np.maximum(aabbs[None, :, 0] - boxes[:, None, 2],
                               boxes[:, None, 0] - aabbs[None, :, 2]), 0.0)
    dy = np.maximum(np.maximum(aabbs[None, :, 1] - boxes[:, None, 3],
                               boxes[:, None, 1] - aabbs[None, :, 3]), 0.0)
    return np.hypot(dx, dy)
