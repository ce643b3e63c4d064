"""FCL collision world against the maps' exact analytic distances (the independent oracle).

Real FCL, no mocks: point clearance, disc tests and continuous segment clearance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from formats.maps import Box, Circle, Map, Polygon
from planner.collision import SEGMENT_TOLERANCE_M, CollisionWorld, triangulate

# A map with every obstacle kind: a non-convex polygon, rotated and axis-aligned boxes, circles.
MIXED = Map(
    name="mixed", bounds=(0.0, 0.0, 40.0, 30.0), start=(1.0, 1.0), goal=(39.0, 29.0),
    obstacles=(
        Circle((10.0, 10.0), 3.0),
        Circle((30.0, 22.0), 1.2),
        Box((20.0, 8.0), (6.0, 2.0), 30.0),
        Box((8.0, 24.0), (4.0, 3.0), 0.0),
        Polygon(((22.0, 15.0), (32.0, 15.0), (32.0, 20.0), (27.0, 17.0), (22.0, 20.0))),  # concave
        Polygon(((34.0, 2.0), (38.0, 3.0), (36.0, 7.0))),
    ))


@pytest.fixture(scope="module")
def world() -> CollisionWorld:
    return CollisionWorld(MIXED)


def random_points(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform([-2.0, -2.0], [42.0, 32.0], (n, 2))


def test_triangulation_covers_concave_polygon() -> None:
    tri = triangulate(MIXED.obstacles[4].vertices)
    v = MIXED.obstacles[4].vertices
    def area2(p, q, r):
        return abs((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))
    area = sum(area2(v[a], v[b], v[c]) / 2 for a, b, c in tri)
    # shoelace area of the concave pentagon: 10*5 - notch triangle (10 * 3 / 2) = 35 m^2
    assert tri.shape == (3, 3)
    assert area == pytest.approx(35.0, abs=1e-9)


def test_point_clearance_matches_analytic(world: CollisionWorld) -> None:
    pts = random_points(3000, 0)
    exact = np.maximum(MIXED.distance(pts), 0.0)
    got = world.clearance(pts)
    # brief: within 1e-6 m for boxes/polygons; circles are FCL spheres (exact as well)
    assert np.max(np.abs(got - exact)) < 1e-6
    assert np.all(got[MIXED.distance(pts) < 0] == 0.0)


def test_point_clearance_per_obstacle_kind(world: CollisionWorld) -> None:
    pts = random_points(1000, 1)
    for ob in MIXED.obstacles:
        single = CollisionWorld(Map(name="one", bounds=MIXED.bounds, start=(0, 0), goal=(1, 1),
                                    obstacles=(ob,)))
        err = np.abs(single.clearance(pts) - np.maximum(ob.distance(pts), 0.0))
        assert err.max() < 1e-6, ob.kind


@pytest.mark.parametrize("radius", [0.3, 0.8, 2.5])
def test_disc_free_agrees_with_analytic(world: CollisionWorld, radius: float) -> None:
    pts = random_points(4000, 2)
    d = MIXED.distance(pts)
    sel = np.abs(d - radius) > 1e-9  # touching is measure zero; skip exact ties
    got = np.array([world.disc_free(float(x), float(y), radius) for x, y in pts[sel]])
    assert np.array_equal(got, d[sel] > radius)
    assert 0 < got.sum() < len(got)  # both outcomes exercised


def exact_segment_distance(ob, a: np.ndarray, b: np.ndarray) -> float:
    """Exact planar distance from segment a-b to an obstacle (independent of FCL)."""
    def pt_seg(p, s0, s1):
        d = s1 - s0
        t = np.clip(np.dot(p - s0, d) / max(np.dot(d, d), 1e-300), 0.0, 1.0)
        return float(np.hypot(*(p - (s0 + t * d))))

    if isinstance(ob, Circle):
        return max(pt_seg(np.asarray(ob.center), a, b) - ob.radius, 0.0)
    v = ob.vertices
    if ob.distance(a) <= 0 or ob.distance(b) <= 0:
        return 0.0
    best = math.inf
    for i in range(len(v)):
        c, e = v[i], v[(i + 1) % len(v)]
        if _cross(a, b, c, e):
            return 0.0
        best = min(best, pt_seg(a, c, e), pt_seg(b, c, e), pt_seg(c, a, b), pt_seg(e, a, b))
    return best


def _cross(a, b, c, d) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    return (orient(a, b, c) > 0) != (orient(a, b, d) > 0) and (orient(c, d, a) > 0) != (orient(c, d, b) > 0)


def test_segment_clearance_matches_exact(world: CollisionWorld) -> None:
    rng = np.random.default_rng(3)
    errs = []
    for k in range(600):
        a = rng.uniform([-2.0, -2.0], [42.0, 32.0])
        if k % 3 == 0:  # axis-aligned segments, the common case in maps
            step = rng.uniform(-10, 10)
            b = a + (np.array([step, 0.0]) if k % 2 else np.array([0.0, step]))
        else:
            b = a + rng.uniform(-10, 10, 2)
        exact = min(exact_segment_distance(ob, a, b) for ob in MIXED.obstacles)
        errs.append(abs(world.segment_clearance(a, b) - exact))
    # measured GJK (capsule-triangle) error, documented as SEGMENT_TOLERANCE_M = 1e-5 m
    assert max(errs) <= SEGMENT_TOLERANCE_M


def test_segment_clearance_dense_samples(world: CollisionWorld) -> None:
    """The continuous value is never above the analytic minimum over 1 cm samples."""
    rng = np.random.default_rng(4)
    for _ in range(200):
        a = rng.uniform([-2.0, -2.0], [42.0, 32.0])
        b = a + rng.uniform(-8, 8, 2)
        n = max(2, int(np.ceil(np.hypot(*(b - a)) / 0.01)) + 1)
        samples = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        sampled = float(np.maximum(MIXED.distance(samples), 0.0).min())
        assert world.segment_clearance(a, b) <= sampled + SEGMENT_TOLERANCE_M


def test_crossing_segment_and_inside_point_are_zero(world: CollisionWorld) -> None:
    assert world.segment_clearance(np.array([5.0, 10.0]), np.array([15.0, 10.0])) == 0.0  # through circle 0
    assert world.clearance(np.array([[10.0, 10.0], [30.0, 16.0]])).tolist() == [0.0, 0.0]
    # degenerate segment = point clearance; (10, 14.5) is 1.5 m above circle 0
    p = np.array([10.0, 14.5])
    assert world.segment_clearance(p, p.copy()) == pytest.approx(1.5, abs=1e-9)


def test_nearest_obstacle_point(world: CollisionWorld) -> None:
    d, q = world.nearest_obstacle_point(np.array([10.0, 15.0]))
    assert d == pytest.approx(2.0, abs=1e-9)           # 5 m from centre, radius 3
    assert np.allclose(q, [10.0, 13.0], atol=1e-6)


def test_empty_map_is_free_everywhere() -> None:
    w = CollisionWorld(Map(name="empty", bounds=(0.0, 0.0, 10.0, 10.0), start=(1, 1), goal=(9, 9)))
    assert w.disc_free(5.0, 5.0, 100.0)
    assert np.isinf(w.clearance(np.array([[1.0, 2.0]]))).all()
    assert math.isinf(w.segment_clearance(np.array([0.0, 0.0]), np.array([1.0, 1.0])))
