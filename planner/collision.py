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
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from formats.maps import Box, Circle, Map, Polygon

#: Radius [m] of the tiny sphere that stands for a point in FCL queries (added back).
PROBE_RADIUS_M = 1e-9
#: Radius [m] of the thin capsule that stands for a segment (added back).
CAPSULE_RADIUS_M = 1e-6

#: Measured worst-case error [m] of :meth:`CollisionWorld.segment_clearance` against the
#: analytic distance (FCL capsule-triangle GJK); callers needing a strict bound add it.
SEGMENT_TOLERANCE_M = 1e-5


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
        self._disc_probe: dict[float, Any] = {}
        self._xyz = np.zeros(3)
        self._creq = fcl.CollisionRequest()

    # ----------------------------------------------------------------- hot path
    def disc_free(self, x: float, y: float, radius: float) -> bool:
        """True when the disc of ``radius`` [m] centred at (``x``, ``y``) [m] touches no obstacle.

        The hot path of OMPL's validity checker: one cached FCL sphere per radius, AABB
        prefilter in plain Python, a fresh ``CollisionResult`` per FCL call.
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
        """Minimum distance [m] from the segment ``a``-``b`` (each (2,) [m]) to the obstacles.

        Continuous (the whole segment, not samples): an FCL capsule of radius
        ``CAPSULE_RADIUS_M`` along the segment. 0 when the segment touches or crosses an
        obstacle; accurate to ``SEGMENT_TOLERANCE_M``. Obstacles are visited in order of
        their AABB distance (plain Python: this runs thousands of times per route).
        """
        fcl = self._fcl
        ax, ay = float(a[0]), float(a[1])
        bx, by = float(b[0]), float(b[1])
        if not self._items:
            return math.inf
        dx, dy = bx - ax, by - ay
        length = math.hypot(dx, dy)
        if length < 1e-9:
            return float(self.clearance(np.array([[ax, ay]]))[0])
        sx0, sx1 = (ax, bx) if ax <= bx else (bx, ax)
        sy0, sy1 = (ay, by) if ay <= by else (by, ay)
        order = []
        for k, (x0, y0, x1, y1, _obj) in enumerate(self._items):
            gx = x0 - sx1 if x0 > sx1 else (sx0 - x1 if sx0 > x1 else 0.0)
            gy = y0 - sy1 if y0 > sy1 else (sy0 - y1 if sy0 > y1 else 0.0)
            order.append((math.hypot(gx, gy), k))
        order.sort()
        ux, uy = dx / length, dy / length
        rot = np.array([[0.0, uy, ux], [0.0, -ux, uy], [1.0, 0.0, 0.0]])  # see _capsule_rotation
        probe = fcl.CollisionObject(fcl.Capsule(CAPSULE_RADIUS_M, length),
                                    fcl.Transform(rot, np.array([(ax + bx) / 2, (ay + by) / 2, 0.0])))
        best = math.inf
        distance, request, result = fcl.distance, fcl.DistanceRequest, fcl.DistanceResult
        for lb, k in order:
            if lb >= best:
                break
            d = distance(probe, self._items[k][4], request(), result())
            if d <= CAPSULE_RADIUS_M:  # unsigned: -1 or ~0 when colliding
                return 0.0
            if d + CAPSULE_RADIUS_M < best:
                best = d + CAPSULE_RADIUS_M
        return best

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
        """Distance [m] and nearest obstacle-surface point (2,) [m] to ``point`` (2,) [m].

        Used to push a route point away from an obstacle; returns (inf, point) on an empty
        map and (0, point) inside an obstacle.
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


def _capsule_rotation(dx: float, dy: float, length: float) -> np.ndarray:
    """Rotation (3, 3) taking the capsule's local z axis to the planar direction (dx, dy)."""
    ux, uy = dx / length, dy / length
    # columns: x' = (0, 0, 1), y' = z' x x' = (uy, -ux, 0), z' = (ux, uy, 0); det = +1
    return np.array([[0.0, uy, ux], [0.0, -ux, uy], [1.0, 0.0, 0.0]])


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
