"""Map files (docs/formats.md): typed, immutable obstacles and the loader that validates them.

Parses once at the edge; everything downstream gets frozen dataclasses. No planning here.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from formats.yamlio import Node, read_yaml

Point = tuple[float, float]

#: Danger radius used to check start/goal/via when no mission is given [m].
DEFAULT_DANGER_RADIUS_M = 0.8


@dataclass(frozen=True)
class Circle:
    """A disc obstacle. ``center`` [m], ``radius`` [m] > 0."""

    center: Point
    radius: float

    kind = "circle"

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance from points to the disc (< 0 inside).

        Parameters
        ----------
        p : (..., 2) float array [m], the points.

        Returns
        -------
        (...) float array [m], the signed distances.
        """
        p = np.asarray(p, dtype=float)
        return np.hypot(p[..., 0] - self.center[0], p[..., 1] - self.center[1]) - self.radius


@dataclass(frozen=True)
class Polygon:
    """A simple polygon obstacle; ``points`` in order (either orientation), >= 3, not closed."""

    points: tuple[Point, ...]

    kind = "polygon"

    @property
    def vertices(self) -> np.ndarray:
        """(K, 2) float array [m], counter-clockwise."""
        v = np.asarray(self.points, dtype=float)
        x, y = v[:, 0], v[:, 1]
        area2 = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
        return v if area2 > 0 else v[::-1].copy()

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance from points to the polygon (< 0 inside).

        Parameters
        ----------
        p : (..., 2) float array [m], the points.

        Returns
        -------
        (...) float array [m], the signed distances.
        """
        return _polygon_signed_distance(self.vertices, np.asarray(p, dtype=float))


@dataclass(frozen=True)
class Box:
    """A rectangle: ``center`` [m], ``size`` = (width along its x, height along its y) [m],
    rotated by ``yaw_deg`` counter-clockwise."""

    center: Point
    size: tuple[float, float]
    yaw_deg: float = 0.0

    kind = "box"

    @property
    def vertices(self) -> np.ndarray:
        """(4, 2) float array of corners [m], counter-clockwise."""
        hw, hh = self.size[0] / 2.0, self.size[1] / 2.0
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        local = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.asarray(self.center)

    def as_polygon(self) -> Polygon:
        """The box as a polygon.

        Returns
        -------
        Polygon of the four :attr:`vertices`, counter-clockwise.
        """
        return Polygon(tuple((float(x), float(y)) for x, y in self.vertices))

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance from points to the box (< 0 inside).

        Parameters
        ----------
        p : (..., 2) float array [m], the points.

        Returns
        -------
        (...) float array [m], the signed distances.
        """
        return _polygon_signed_distance(self.vertices, np.asarray(p, dtype=float))


Obstacle = Circle | Polygon | Box


@dataclass(frozen=True)
class Map:
    """A validated map. Coordinates in metres; ``bounds`` = (xmin, ymin, xmax, ymax)."""

    name: str
    bounds: tuple[float, float, float, float]
    start: Point
    goal: Point
    via: tuple[Point, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    source: str = "<memory>"
    sha256: str = field(default="", compare=False)

    @property
    def waypoints(self) -> tuple[Point, ...]:
        """start, via..., goal: the points the route must visit in order."""
        return (self.start, *self.via, self.goal)

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance from points to the nearest obstacle (< 0 inside one).

        The minimum of every obstacle's own :meth:`distance`, computed for all of them at once.

        Parameters
        ----------
        p : (..., 2) float array [m], the points.

        Returns
        -------
        (...) float array [m], the signed distances (inf if the map has no obstacles).
        """
        p = np.asarray(p, dtype=float)
        shape = p.shape[:-1]
        q = p.reshape(-1, 2)
        out = np.full(len(q), np.inf)
        circles, a, b, starts = self._stacked
        for k0 in range(0, len(q), _DISTANCE_CHUNK):
            blk = q[k0:k0 + _DISTANCE_CHUNK]
            d = out[k0:k0 + _DISTANCE_CHUNK]
            if len(circles):
                dc = np.hypot(blk[:, None, 0] - circles[None, :, 0],
                              blk[:, None, 1] - circles[None, :, 1]) - circles[None, :, 2]
                d = np.minimum(d, dc.min(axis=1))
            if len(starts):
                d = np.minimum(d, _polygons_signed_distance(a, b, starts, blk).min(axis=1))
            out[k0:k0 + _DISTANCE_CHUNK] = d
        return out.reshape(shape)

    @cached_property
    def _stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Circles (C, 3) [x, y, r] and the polygon and box edges a, b (E, 2) [m] with each
        polygon's first edge index (P,), computed once."""
        circles = [(ob.center[0], ob.center[1], ob.radius) for ob in self.obstacles
                   if isinstance(ob, Circle)]
        polys = [ob.vertices for ob in self.obstacles if not isinstance(ob, Circle)]
        starts = np.cumsum([0] + [len(v) for v in polys[:-1]]) if polys else np.zeros(0, int)
        a = np.concatenate(polys) if polys else np.zeros((0, 2))
        b = np.concatenate([np.roll(v, -1, axis=0) for v in polys]) if polys else np.zeros((0, 2))
        return (np.array(circles, dtype=float).reshape(-1, 3), a, b, np.asarray(starts, int))


#: Points per block of :meth:`Map.distance` (bounds its (points x edges) temporaries).
_DISTANCE_CHUNK = 4096


def _polygons_signed_distance(a: np.ndarray, b: np.ndarray, starts: np.ndarray,
                              q: np.ndarray) -> np.ndarray:
    """(M, P) exact signed distances (< 0 inside) from points ``q`` (M, 2) to every polygon
    whose edges a..b (E, 2) start at ``starts`` (P,): the nearest edge, and inside by the
    even-odd rule."""
    ab = b - a
    ap = q[:, None, :] - a[None, :, :]
    denom = np.maximum((ab * ab).sum(-1), 1e-300)
    t = np.clip((ap * ab[None]).sum(-1) / denom, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    d = np.minimum.reduceat(np.sqrt(((q[:, None, :] - closest) ** 2).sum(-1)), starts, axis=1)
    ay, by = a[:, 1][None], b[:, 1][None]
    ax, bx = a[:, 0][None], b[:, 0][None]
    py, px = q[:, 1][:, None], q[:, 0][:, None]
    cond = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = ax + (py - ay) * (bx - ax) / (by - ay)
    crossings = np.add.reduceat((cond & (px < xint)).astype(np.int64), starts, axis=1)
    return np.where((crossings % 2) == 1, -d, d)


def _polygon_signed_distance(v: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Exact signed distance from points (..., 2) to the polygon with vertices (K, 2)."""
    q = p.reshape(-1, 2)
    d = _polygons_signed_distance(v, np.roll(v, -1, axis=0), np.zeros(1, int), q)[:, 0]
    return d.reshape(p.shape[:-1])


# --------------------------------------------------------------------------- loading

def load_map(path: str | Path, danger_radius_m: float = DEFAULT_DANGER_RADIUS_M) -> Map:
    """Load and validate a map file.

    Parameters
    ----------
    path : map YAML file (docs/formats.md).
    danger_radius_m : start, goal and via must be at least this far from every
        obstacle [m] (the vehicle's danger radius; default ``DEFAULT_DANGER_RADIUS_M``, 0.8).

    Returns
    -------
    Map, its ``source`` the file name and ``sha256`` the hex SHA-256 of the file's bytes.

    Raises
    ------
    InputError
        For anything wrong, naming the file and the key path.
    """
    path = Path(path)
    data = read_yaml(path)
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    return parse_map(Node(data, str(path)), sha256=sha, danger_radius_m=danger_radius_m)


def parse_map(root: Node, sha256: str = "", danger_radius_m: float = DEFAULT_DANGER_RADIUS_M) -> Map:
    """Validate an already-parsed map document (see :func:`load_map`).

    Parameters
    ----------
    root : Node of the document's top level; its file becomes :attr:`Map.source`.
    sha256 : str, hex digest of the file stored as :attr:`Map.sha256` (default "").
    danger_radius_m : float [m], start, goal and via must be at least this far from every
        obstacle (default ``DEFAULT_DANGER_RADIUS_M``, 0.8) and inside the bounds.

    Returns
    -------
    Map.

    Raises
    ------
    InputError
        For anything wrong, naming the file and the key path.
    """
    keys = root.mapping(required=("name", "bounds", "start", "goal"), optional=("via", "obstacles"))
    name = keys["name"].string()
    bnode = keys["bounds"]
    b = [n.number() for n in bnode.seq(4, 4)]
    if not (b[0] < b[2]):
        raise bnode.fail(f"xmin must be < xmax, got {b[0]:g} >= {b[2]:g}")
    if not (b[1] < b[3]):
        raise bnode.fail(f"ymin must be < ymax, got {b[1]:g} >= {b[3]:g}")
    bounds = (b[0], b[1], b[2], b[3])

    obstacles: list[Obstacle] = []
    if "obstacles" in keys and keys["obstacles"].value is not None:
        for node in keys["obstacles"].seq():
            obstacles.append(_parse_obstacle(node))

    m = Map(name=name, bounds=bounds, start=_point(keys["start"]), goal=_point(keys["goal"]),
            via=(tuple(_point(n) for n in keys["via"].seq())
                 if "via" in keys and keys["via"].value is not None else ()),
            obstacles=tuple(obstacles), source=root.file, sha256=sha256)

    # placement of start / via / goal
    named: list[tuple[Node, Point]] = [(keys["start"], m.start)]
    if m.via:
        named += list(zip(keys["via"].seq(), m.via))
    named.append((keys["goal"], m.goal))
    for node, p in named:
        x, y = p
        if not (bounds[0] <= x <= bounds[2] and bounds[1] <= y <= bounds[3]):
            raise node.fail(f"point ({x:g}, {y:g}) is outside the bounds {list(bounds)}")
        for k, ob in enumerate(obstacles):
            d = float(ob.distance(np.array(p)))
            if d < danger_radius_m:
                where = "inside" if d < 0 else f"{d:.2f} m from"
                raise node.fail(
                    f"point ({x:g}, {y:g}) is {where} obstacles[{k}] ({ob.kind}); it must be at "
                    f"least the danger radius {danger_radius_m:g} m away")
    return m


def _point(node: Node) -> Point:
    x, y = node.point(2)
    return (x, y)


def _parse_obstacle(node: Node) -> Obstacle:
    kinds = ("circle", "polygon", "box")
    if not isinstance(node.value, dict) or len(node.value) != 1:
        raise node.fail(f"an obstacle is a mapping with exactly one key: {', '.join(kinds)}")
    (kind,) = node.value.keys()
    if kind not in kinds:
        raise node.child(kind, None).fail(f"unknown obstacle kind (allowed: {', '.join(kinds)})")
    body = node.child(kind, node.value[kind])
    if kind == "circle":
        k = body.mapping(required=("center", "radius"))
        return Circle(center=_point(k["center"]), radius=k["radius"].number(positive=True))
    if kind == "box":
        k = body.mapping(required=("center", "size"), optional=("yaw_deg",))
        size_nodes = k["size"].seq(2, 2)
        size = (size_nodes[0].number(positive=True), size_nodes[1].number(positive=True))
        yaw = k["yaw_deg"].number() if "yaw_deg" in k else 0.0
        return Box(center=_point(k["center"]), size=size, yaw_deg=yaw)
    k = body.mapping(required=("points",))
    pts_node = k["points"]
    pts = tuple(_point(n) for n in pts_node.seq())
    if len(pts) < 3:
        raise pts_node.fail(f"a polygon needs at least 3 points, got {len(pts)}")
    _check_simple_polygon(pts_node, pts)
    return Polygon(points=pts)


def _check_simple_polygon(node: Node, pts: tuple[Point, ...]) -> None:
    v = np.asarray(pts, dtype=float)
    n = len(v)
    for i in range(n):
        if np.allclose(v[i], v[(i + 1) % n]):
            raise node.fail(f"points {i} and {(i + 1) % n} coincide (do not repeat the first point)")
    for i in range(n):
        a, b = v[i], v[(i + 1) % n]
        for j in range(i + 1, n):
            if j == i or (j + 1) % n == i or j == (i + 1) % n:
                continue
            c, d = v[j], v[(j + 1) % n]
            if _segments_intersect(a, b, c, d):
                raise node.fail(f"polygon is self-intersecting (edge {i} crosses edge {j})")
    x, y = v[:, 0], v[:, 1]
    area2 = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    if abs(area2) < 1e-9:
        raise node.fail("polygon has zero area (points are collinear)")


def _segments_intersect(a, b, c, d) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    def on_seg(p, q, r):
        return min(p[0], r[0]) - 1e-12 <= q[0] <= max(p[0], r[0]) + 1e-12 and \
            min(p[1], r[1]) - 1e-12 <= q[1] <= max(p[1], r[1]) + 1e-12

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if (o1 > 0) != (o2 > 0) and (o3 > 0) != (o4 > 0) and o1 != 0 and o2 != 0 and o3 != 0 and o4 != 0:
        return True
    eps = 1e-12
    if abs(o1) < eps and on_seg(a, c, b):
        return True
    if abs(o2) < eps and on_seg(a, d, b):
        return True
    if abs(o3) < eps and on_seg(c, a, d):
        return True
    if abs(o4) < eps and on_seg(c, b, d):
        return True
    return False
