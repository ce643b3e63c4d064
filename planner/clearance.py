"""Free clearance w_C across the route (exact analytic ray casting) and formation widths w_F.

Pure geometry over numpy arrays: no OMPL, no FCL, no scheduling decisions (planner/scheduling.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formats.maps import Box, Circle, Map, Polygon
from formats.path import RoutePath

#: Largest distance between two clearance samples along the route [m].
DEFAULT_PROFILE_STEP_M = 0.5

#: Rounding slack of the side-wise fit test [m]: a route kept at exactly the required
#: clearance must pass it.
FIT_TOLERANCE_M = 1e-6


@dataclass(frozen=True)
class ClearanceProfile:
    """Free distance to the left and right of the route, sampled along it.

    Attributes
    ----------
    s : (M,) float array [m]
        Polyline arc length of each sample (the schedule's coordinate), increasing, 0..length.
    points : (M, 2) float array [m]
        Sample positions on the smooth reference path (``RoutePath.position(sigma_at(s))``).
    heading : (M,) float array [rad]
        Tangent heading of the smooth path at each sample; the rays are cast perpendicular to it.
    left_m, right_m : (M,) float arrays [m]
        Distance along the left / right normal to the first obstacle edge or map bound
        (0 when the sample lies inside an obstacle or outside the bounds).
    """

    s: np.ndarray
    points: np.ndarray
    heading: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray

    @property
    def w_c(self) -> np.ndarray:
        """(M,) free width across the route, ``left_m + right_m`` [m]."""
        return self.left_m + self.right_m

    def fits(self, left_extent_m: float, right_extent_m: float, margin_m: float) -> np.ndarray:
        """Whether a shape fits at each sample, compared side-wise, since the route need not be
        centred in the gap.

        Parameters
        ----------
        left_extent_m, right_extent_m : float [m], the shape's extents to the left / right of
            the route (incl. danger radii, :func:`side_extents`).
        margin_m : float [m], free distance required beyond the extents on each side.

        Returns
        -------
        (M,) bool array, extent plus ``margin_m`` is within ``left_m`` / ``right_m`` (up to
        ``FIT_TOLERANCE_M``) on both sides.
        """
        tol = FIT_TOLERANCE_M
        return ((left_extent_m + margin_m <= self.left_m + tol)
                & (right_extent_m + margin_m <= self.right_m + tol))


def ray_distances(mp: Map, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Exact distance from each origin along its ray to the first obstacle or map bound.

    Parameters
    ----------
    mp : the map (circles, polygons, boxes; ``bounds`` act as walls).
    origins : (M, 2) float array [m]
    directions : (M, 2) float array, unit vectors

    Returns
    -------
    (M,) float array [m]; 0 for origins inside an obstacle (or on its boundary) or outside
    the bounds.
    """
    p = np.asarray(origins, dtype=float).reshape(-1, 2)
    d = np.asarray(directions, dtype=float).reshape(-1, 2)
    best = _bounds_hit(mp.bounds, p, d)

    circles = [ob for ob in mp.obstacles if isinstance(ob, Circle)]
    if circles:
        c = np.array([ob.center for ob in circles], dtype=float)  # (C, 2)
        r = np.array([ob.radius for ob in circles], dtype=float)  # (C,)
        pc = p[:, None, :] - c[None]  # (M, C, 2)
        b = (pc * d[:, None, :]).sum(-1)  # (M, C)
        c0 = (pc * pc).sum(-1) - r[None] ** 2
        disc = b * b - c0
        with np.errstate(invalid="ignore"):
            t1 = -b - np.sqrt(np.where(disc >= 0, disc, np.nan))
        t1 = np.where((disc >= 0) & (t1 >= 0), t1, np.inf)
        best = np.minimum(best, t1.min(axis=1))

    edges_a, edges_b = _polygon_edges(mp)
    if len(edges_a):
        e = edges_b - edges_a  # (E, 2)
        ap = edges_a[None] - p[:, None, :]  # (M, E, 2)
        den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # cross(d, e)
        num_t = ap[..., 0] * e[None, :, 1] - ap[..., 1] * e[None, :, 0]  # cross(a - p, e)
        num_u = ap[..., 0] * d[:, None, 1] - ap[..., 1] * d[:, None, 0]  # cross(a - p, d)
        ok = np.abs(den) > 1e-15
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(ok, num_t / den, np.inf)
            u = np.where(ok, num_u / den, -1.0)
        hit = ok & (t >= 0) & (u >= -1e-12) & (u <= 1 + 1e-12)
        best = np.minimum(best, np.where(hit, t, np.inf).min(axis=1))

    inside = mp.distance(p) <= 0 if mp.obstacles else np.zeros(len(p), dtype=bool)
    return np.where(inside, 0.0, np.maximum(best, 0.0))


def clearance_profile(mp: Map, path: RoutePath, step_m: float = DEFAULT_PROFILE_STEP_M) -> ClearanceProfile:
    """Sample the free clearance across the smooth route at most ``step_m`` apart in ``s``.

    Parameters
    ----------
    mp : the map.
    path : the smooth reference path (``RoutePath.build(route, corner_radius_m)``).
    step_m : largest sample spacing in polyline arc length [m], > 0.

    Returns
    -------
    ClearanceProfile with M = ceil(length / step_m) + 1 samples, first at s = 0, last at
    s = length.
    """
    if not step_m > 0:
        raise ValueError("step_m must be > 0")
    length = path.route_length
    m = max(2, int(math.ceil(length / step_m - 1e-9)) + 1)
    s = np.linspace(0.0, length, m)
    sigma = path.sigma_at(s)
    pts = path.position(sigma)
    h = path.heading(sigma)
    left_dir = np.stack([-np.sin(h), np.cos(h)], axis=-1)
    rays = ray_distances(mp, np.concatenate([pts, pts]), np.concatenate([left_dir, -left_dir]))
    return ClearanceProfile(s=s, points=pts, heading=h, left_m=rays[:m], right_m=rays[m:])


def side_extents(offsets: np.ndarray, danger_radii: np.ndarray, rv_index: int) -> tuple[float, float]:
    """Lateral extent of a shape to the left and right of the route (through the RV) [m].

    Parameters
    ----------
    offsets : (N, 2) float array [m], (x forward, y left) in the formation frame.
    danger_radii : (N,) float array [m]
    rv_index : row of the reference vehicle (the route passes through it).

    Returns
    -------
    (left, right): max over vehicles of ``y_i - y_rv + r_i`` and of ``y_rv - y_i + r_i``.
    """
    y = np.asarray(offsets, dtype=float)[:, 1] - float(offsets[rv_index][1])
    r = np.asarray(danger_radii, dtype=float)
    return float(np.max(y + r)), float(np.max(-y + r))


def formation_width(offsets: np.ndarray, danger_radii: np.ndarray) -> float:
    """w_F: lateral extent of the offsets plus each vehicle's danger radius on both sides.

    Parameters
    ----------
    offsets : (N, 2) float array [m], (x forward, y left) in the formation frame.
    danger_radii : (N,) float array [m].

    Returns
    -------
    float [m], ``max(y_i + r_i) - min(y_i - r_i)``.
    """
    y = np.asarray(offsets, dtype=float)[:, 1]
    r = np.asarray(danger_radii, dtype=float)
    return float(np.max(y + r) - np.min(y - r))


def longitudinal_extents(offsets: np.ndarray, rv_index: int) -> tuple[float, float]:
    """How far the shape's vehicle centres reach ahead of and behind the RV along the route.

    Parameters
    ----------
    offsets : (N, 2) float array [m], (x forward, y left) in the formation frame.
    rv_index : int, row of the reference vehicle.

    Returns
    -------
    front, rear : float [m], both >= 0.
    """
    x = np.asarray(offsets, dtype=float)[:, 0] - float(offsets[rv_index][0])
    return float(max(0.0, x.max())), float(max(0.0, -x.min()))


# --------------------------------------------------------------------------- helpers

def _bounds_hit(bounds: tuple[float, float, float, float], p: np.ndarray, d: np.ndarray) -> np.ndarray:
    xmin, ymin, xmax, ymax = bounds
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(d[:, 0] > 0, (xmax - p[:, 0]) / d[:, 0],
                      np.where(d[:, 0] < 0, (xmin - p[:, 0]) / d[:, 0], np.inf))
        ty = np.where(d[:, 1] > 0, (ymax - p[:, 1]) / d[:, 1],
                      np.where(d[:, 1] < 0, (ymin - p[:, 1]) / d[:, 1], np.inf))
    t = np.minimum(tx, ty)
    outside = (p[:, 0] < xmin) | (p[:, 0] > xmax) | (p[:, 1] < ymin) | (p[:, 1] > ymax)
    return np.where(outside, 0.0, t)


def _polygon_edges(mp: Map) -> tuple[np.ndarray, np.ndarray]:
    starts, ends = [], []
    for ob in mp.obstacles:
        if isinstance(ob, (Polygon, Box)):
            v = ob.vertices
            starts.append(v)
            ends.append(np.roll(v, -1, axis=0))
    if not starts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(starts), np.concatenate(ends)
