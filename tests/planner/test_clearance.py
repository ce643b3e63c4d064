"""w_C by exact ray casting on analytic corridors, and w_F / side extents of shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formats.maps import Box, Circle, Map, Polygon
from formats.path import RoutePath
from planner.clearance import (
    clearance_profile,
    formation_width,
    longitudinal_extents,
    ray_distances,
    side_extents,
)


def _map(obstacles, bounds=(-10.0, -30.0, 60.0, 30.0)) -> Map:
    return Map(name="t", bounds=bounds, start=(0.0, 0.0), goal=(40.0, 0.0), obstacles=tuple(obstacles))


def test_straight_box_corridor_width_exact():
    # corridor of known width 5.0 m between two boxes from x = 10 to x = 30
    # agree within 0.05 m; analytic ray casting is exact, so 1e-9)
    mp = _map([Box(center=(20.0, 2.5 + 1.0), size=(20.0, 2.0)),
               Box(center=(20.0, -2.5 - 1.5), size=(20.0, 3.0))])
    path = RoutePath.build(np.array([[0.0, 0.0], [40.0, 0.0]]))
    prof = clearance_profile(mp, path, step_m=0.5)
    assert np.max(np.diff(prof.s)) <= 0.5 + 1e-12
    inside = (prof.s >= 10.0) & (prof.s <= 30.0)
    assert inside.sum() == 41
    assert np.max(np.abs(prof.w_c[inside] - 5.0)) < 1e-9
    assert np.max(np.abs(prof.left_m[inside] - 2.5)) < 1e-9
    # outside the corridor the map bounds (y = +-30) are the walls
    assert np.max(np.abs(prof.w_c[~inside] - 60.0)) < 1e-9


def test_off_centre_route_sides_differ():
    # route 1 m left of the corridor centre: left 1.5 m, right 3.5 m, w_C still 5 m
    mp = _map([Box(center=(20.0, 3.5), size=(20.0, 2.0)), Box(center=(20.0, -3.5), size=(20.0, 2.0))])
    path = RoutePath.build(np.array([[0.0, 1.0], [40.0, 1.0]]))
    prof = clearance_profile(mp, path)
    k = np.argmin(np.abs(prof.s - 20.0))
    assert prof.left_m[k] == pytest.approx(1.5, abs=1e-9)
    assert prof.right_m[k] == pytest.approx(3.5, abs=1e-9)
    # a symmetric 4 m-wide shape (w_F 4 < w_C 5) does not fit side-wise with 0 margin
    assert not prof.fits(2.0, 2.0, 0.0)[k]
    assert prof.fits(1.4, 3.4, 0.1)[k]


def test_circle_pair_gap():
    # two circles r = 2 centred at (20, +-4.5): the gap at x = 20 is 2 * (4.5 - 2) = 5 m;
    # at x = 20 +- dx the ray hits the circle at y = 4.5 - sqrt(4 - dx^2)
    mp = _map([Circle(center=(20.0, 4.5), radius=2.0), Circle(center=(20.0, -4.5), radius=2.0)])
    path = RoutePath.build(np.array([[0.0, 0.0], [40.0, 0.0]]))
    prof = clearance_profile(mp, path, step_m=0.25)
    for dx in (0.0, 0.5, 1.0, 1.75):
        k = np.argmin(np.abs(prof.s - (20.0 + dx)))
        assert prof.s[k] == pytest.approx(20.0 + dx, abs=1e-12)
        expect = 2 * (4.5 - math.sqrt(4.0 - dx * dx))
        assert prof.w_c[k] == pytest.approx(expect, abs=1e-9)
    assert prof.w_c.min() == pytest.approx(5.0, abs=1e-9)


def test_rotated_box_and_diagonal_route():
    # route along the diagonal y = x; a box rotated 45 deg with its face 2 m left of the route
    # and a polygon 3 m right of it: w_C = 5 m across the diagonal
    u = np.array([1.0, 1.0]) / math.sqrt(2.0)
    n = np.array([-1.0, 1.0]) / math.sqrt(2.0)
    c = 20.0 * u
    box = Box(center=tuple(c + n * (2.0 + 0.5)), size=(10.0, 1.0), yaw_deg=45.0)
    tri = Polygon(points=tuple(map(tuple, [c - n * 3.0 - 6 * u, c - n * 3.0 + 6 * u, c - n * 8.0])))
    mp = Map(name="t", bounds=(-5.0, -5.0, 50.0, 50.0), start=(0.0, 0.0), goal=(35.0, 35.0),
             obstacles=(box, tri))
    path = RoutePath.build(np.array([[0.0, 0.0], [35.0, 35.0]]))
    prof = clearance_profile(mp, path)
    k = np.argmin(np.abs(prof.s - 20.0))
    assert prof.left_m[k] == pytest.approx(2.0, abs=1e-9)
    assert prof.right_m[k] == pytest.approx(3.0, abs=1e-9)
    assert prof.w_c[k] == pytest.approx(5.0, abs=1e-9)


def test_ray_inside_obstacle_and_outside_bounds_is_zero():
    mp = _map([Circle(center=(5.0, 0.0), radius=1.0)])
    d = ray_distances(mp, np.array([[5.0, 0.0], [100.0, 0.0], [0.0, 0.0]]),
                      np.array([[0.0, 1.0], [0.0, 1.0], [1.0, 0.0]]))
    assert d[0] == 0.0 and d[1] == 0.0
    assert d[2] == pytest.approx(4.0, abs=1e-12)


def test_corner_profile_uses_smooth_heading():
    # an L-shaped route: the rays turn with the fillet, so the profile is continuous
    mp = _map([], bounds=(-20.0, -20.0, 40.0, 40.0))
    path = RoutePath.build(np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]]), 2.5)
    prof = clearance_profile(mp, path)
    assert prof.heading[0] == pytest.approx(0.0, abs=1e-12)
    assert prof.heading[-1] == pytest.approx(math.pi / 2, abs=1e-12)
    assert np.max(np.abs(np.diff(prof.heading))) < 0.5 * 1.0 / 2.5 * 2 + 1e-9


def test_paper_reference_width_and_extents():
    # docs/design.md example: the paper triangle (3 m spacings) with danger radius 0.8 has w_F 7.6 m
    offs = np.array([[-3.0, 3.0], [0.0, 0.0], [-3.0, -3.0]])
    r = np.full(3, 0.8)
    assert formation_width(offs, r) == pytest.approx(7.6, abs=1e-12)
    assert side_extents(offs, r, 1) == pytest.approx((3.8, 3.8), abs=1e-12)
    assert longitudinal_extents(offs, 1) == pytest.approx((0.0, 3.0), abs=1e-12)
    # mixed danger radii: the larger disc sets its side
    r2 = np.array([1.2, 0.8, 0.5])
    assert side_extents(offs, r2, 1) == pytest.approx((4.2, 3.5), abs=1e-12)
    assert formation_width(offs, r2) == pytest.approx(7.7, abs=1e-12)
