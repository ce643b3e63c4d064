"""RoutePath (smooth reference path) and the Schedule model: geometry, arc-length mapping,
blended offsets, YAML round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formats.errors import InputError
from formats.path import RoutePath
from formats.schedule import Schedule, Segment, Validation, dump_schedule, load_schedule

TABLE_V = [(6, 6), (22, 45), (45, 80), (81, 80), (81, 24), (56, 6)]


def test_table_v_lengths():
    # paper Sec. IV-B: path length 206.8 m, legs 42.15, 41.88, 36.00, 56.00, 30.81 m
    p = RoutePath.build(TABLE_V, corner_radius_m=0.0)
    assert p.route_length == pytest.approx(206.84, abs=0.01)
    assert p.length == pytest.approx(p.route_length, abs=1e-9)
    legs = np.linalg.norm(np.diff(np.array(TABLE_V, float), axis=0), axis=1)
    assert legs == pytest.approx([42.15, 41.88, 36.00, 56.00, 30.81], abs=0.01)


def test_fillet_geometry_continuous_and_exact():
    r = 2.5
    p = RoutePath.build([(0, 0), (10, 0), (10, 10)], corner_radius_m=r)
    # a 90 degree corner: fillet shortens the path by 2r - r*pi/2
    assert p.length == pytest.approx(20 - (2 * r - r * math.pi / 2), abs=1e-9)
    sig = np.linspace(0, p.length, 40001)
    pts = p.position(sig)
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert steps.max() == pytest.approx(p.length / 40000, rel=1e-6)  # unit speed in sigma
    h = np.unwrap(p.heading(sig))
    assert h[0] == pytest.approx(0) and h[-1] == pytest.approx(math.pi / 2)
    assert np.abs(np.diff(h)).max() < 1.01 * (p.length / 40000) / r  # |dh/dsigma| <= 1/r
    # closest approach to the corner vertex: r (sqrt(2) - 1)
    assert np.linalg.norm(pts - [10, 0], axis=1).min() == pytest.approx(r * (math.sqrt(2) - 1), abs=1e-3)
    # curvature on the arc is +1/r (left turn)
    assert p.curvature(np.array([10 - r + r * math.pi / 4]))[0] == pytest.approx(1 / r)


def test_route_s_mapping_monotone_and_invertible():
    p = RoutePath.build(TABLE_V, corner_radius_m=2.5)
    sig = np.linspace(0, p.length, 5001)
    s = p.route_s(sig)
    assert np.all(np.diff(s) >= -1e-12)
    assert s[0] == 0 and s[-1] == pytest.approx(p.route_length)
    assert np.abs(p.sigma_at(s) - sig).max() < 1e-9
    # on straight parts, the point at sigma is the polyline point at s
    mid_leg2 = float(np.hypot(16, 39)) + 20.0  # leg 1 is (6,6)->(22,45)
    q = p.position(p.sigma_at(mid_leg2))
    d = np.array(TABLE_V[2], float) - TABLE_V[1]
    assert np.allclose(q, np.array(TABLE_V[1]) + d / np.linalg.norm(d) * 20.0, atol=1e-9)


def test_short_legs_do_not_overlap_fillets():
    p = RoutePath.build([(0, 0), (1, 0), (1, 1), (2, 1)], corner_radius_m=5.0)
    sig = np.linspace(0, p.length, 2001)
    assert np.all(np.isfinite(p.position(sig)))
    assert np.all(np.linalg.norm(np.diff(p.position(sig), axis=0), axis=1) < 2 * p.length / 2000)


def make_schedule(transition=4.0):
    ref = {1: (0.0, 0.0), 2: (-3.0, 3.0), 3: (-3.0, -3.0)}
    lat = {1: (0.0, 0.0), 2: (-3.0, 1.0), 3: (-3.0, -1.0)}
    return Schedule("t", "ab" * 32, ((0.0, 0.0), (30.0, 0.0)), 30.0,
                    (Segment(0, 10, "reference", ref),
                     Segment(10, 20, "lateral-2.0", lat, "w_F 7.6 m >= w_C 5 m at s = 15 m"),
                     Segment(20, 30, "reference", ref, None)),
                    Validation(True, 0.5), transition_m=transition)


def test_offsets_at_blends_with_smoothstep():
    sch = make_schedule()
    o = sch.offsets_at(np.array([5.0, 10.0, 12.0, 14.0, 19.0, 22.0, 25.0]))
    assert o.shape == (7, 3, 2)
    assert o[0, 1].tolist() == [-3, 3]          # reference
    assert o[1, 1].tolist() == [-3, 3]          # switch starts: still the old shape
    assert o[2, 1, 1] == pytest.approx(2.0)     # halfway: smoothstep(0.5) = 0.5
    assert o[3, 1].tolist() == [-3, 1]          # transition done after 4 m
    assert o[4, 1].tolist() == [-3, 1]
    assert o[5, 1, 1] == pytest.approx(1 + 2 * (0.5 ** 2 * 2))  # u = 0.5 -> 2.0
    assert o[6, 2].tolist() == [-3, -3]


def test_schedule_yaml_round_trip_and_bytes(tmp_path):
    sch = make_schedule()
    text1 = dump_schedule(sch, tmp_path / "a.yaml")
    back = load_schedule(tmp_path / "a.yaml")
    assert back == sch
    assert dump_schedule(back) == text1


def test_schedule_gaps_rejected(tmp_path):
    text = dump_schedule(make_schedule()).replace("s_start: 20.0", "s_start: 21.0")
    (tmp_path / "b.yaml").write_text(text)
    with pytest.raises(InputError, match=r"segments\[2\].s_start: segments must follow without gaps"):
        load_schedule(tmp_path / "b.yaml")


# ------------------------------------------------------------------ spiral corners, extension

def test_spiral_corners_are_continuous_to_the_second_derivative():
    # clothoid-arc-clothoid at every Table V corner: unit speed in sigma, heading the integral
    # of the curvature, curvature continuous (steps of at most its rate x the sample
    # spacing), and the curve leaves each leg at the tangent length the formula gives
    p = RoutePath.build(TABLE_V, 2.5, [(5.0, 5.0), (5.0, 5.0), (2.0, 2.0), (4.0, 4.0)])
    sig = np.linspace(0, p.length, 200001)
    h = sig[1] - sig[0]
    pts = p.position(sig)
    assert np.abs(np.linalg.norm(np.diff(pts, axis=0), axis=1) / h - 1.0).max() < 1e-6
    k = p.curvature(sig)
    dh = np.diff(np.unwrap(p.heading(sig))) / h
    assert np.abs(dh - 0.5 * (k[1:] + k[:-1])).max() < 1e-4
    assert np.abs(np.diff(k)).max() <= np.abs(p.curvature_rate(sig)).max() * h * 1.001 + 1e-12
    # the corners built: the radii asked for; a spiral no longer than deflection x radius
    # (the 11 deg corner at (22, 45): 0.19 rad x 5 m = 0.96 m)
    d = np.diff(np.array(TABLE_V, float), axis=0)
    hd = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(hd))))
    assert [r for r, _ in p.corners] == [5.0, 5.0, 2.0, 4.0]
    assert [q for _, q in p.corners] == pytest.approx(np.minimum([5.0, 5.0, 2.0, 4.0],
                                                                 turn * [5.0, 5.0, 2.0, 4.0]))
    # the corner at (81, 80) (90 deg): its curve starts and ends on the two legs
    a, b = p.corner_sigma(3)
    start, end = p.position(np.array([a, b]))
    assert abs(start[1] - 80.0) < 1e-9 and abs(end[0] - 81.0) < 1e-9
    from formats.path import corner_tangent_m

    T = corner_tangent_m(2.0, 2.0, math.pi / 2)
    assert start[0] == pytest.approx(81.0 - T, abs=1e-9) and end[1] == pytest.approx(80.0 - T, abs=1e-9)


def test_a_corner_without_spirals_is_the_circular_fillet():
    # corners (r, 0) are the fillets of corner_radius_m: the same path to rounding
    a = RoutePath.build(TABLE_V, 2.5)
    b = RoutePath.build(TABLE_V, 1.0, [(2.5, 0.0)] * 4)
    sig = np.linspace(0, a.length, 5001)
    assert b.length == pytest.approx(a.length, abs=1e-9)
    assert np.abs(a.position(sig) - b.position(sig)).max() < 1e-9


def test_the_path_continues_straight_beyond_its_ends():
    p = RoutePath.build([(0, 0), (10, 0), (10, 10)], 0.0, [(2.0, 2.0)])
    pos, h, k = p.extended(np.array([-3.0, p.length + 4.0]))
    assert np.allclose(pos, [[-3.0, 0.0], [10.0, 14.0]], atol=1e-9)
    assert np.allclose(h, [0.0, math.pi / 2]) and np.all(k == 0.0)


def test_schedule_corners_and_closed_loop_clearance_round_trip(tmp_path):
    sch = make_schedule()
    sch2 = Schedule(sch.map_name, sch.map_sha256, ((0.0, 0.0), (15.0, 0.0), (15.0, 15.0)), 30.0,
                    sch.segments, Validation(True, 0.5, 0.42), corners=((3.0, 3.0),))
    f = tmp_path / "s.yaml"
    dump_schedule(sch2, f)
    back = load_schedule(f)
    assert back.corners == ((3.0, 3.0),)
    assert back.validation.closed_loop_min_clearance_m == pytest.approx(0.42)
    assert dump_schedule(back) == dump_schedule(sch2)
    # a schedule without the new keys loads as before: circular fillets, no closed-loop figure
    old = tmp_path / "old.yaml"
    dump_schedule(make_schedule(), old)
    text = old.read_text()
    assert "corners" not in text and "closed_loop" not in text
    assert load_schedule(old).corners is None
    assert load_schedule(old).validation.closed_loop_min_clearance_m is None
    # corners must match the route's interior points
    bad = tmp_path / "bad.yaml"
    bad.write_text(f.read_text().replace("corners:\n- [3.0, 3.0]", "corners:\n- [3.0, 3.0]\n- [1, 1]"))
    with pytest.raises(InputError, match=r"corners: must list one \[radius_m, spiral_m\] per "
                                         r"interior route point"):
        load_schedule(bad)


def test_lane_merges_blend_along_first_and_squeezes_together():
    # two lanes merging into single file: blended together, vehicle 3 would pass 1.0 m from
    # vehicle 2 (half its distance in both shapes); along first, then cross, keeps 2 m. The
    # paper triangle's squeeze to single file dips to 0.95 of its distances: blended together
    from formats.schedule import blend_orders

    lanes = np.array([[0, 0], [-2, 0], [0, -2], [-2, -2]], float)
    file_ = np.array([[0, 0], [-2, 0], [-4, 0], [-6, 0]], float)
    assert blend_orders(np.stack([lanes, file_, lanes])) == (0, 1, 2)
    tri = np.array([[0, 0], [-3, 3], [-3, -3]], float)
    one = np.array([[0, 0], [-2, 0], [-4, 0]], float)
    assert blend_orders(np.stack([tri, one, tri])) == (0, 0, 0)
    seg = (Segment(0, 10, "lanes-2", dict(enumerate(map(tuple, lanes), 1))),
           Segment(10, 30, "single-file", dict(enumerate(map(tuple, file_), 1)), "narrow"))
    sch = Schedule("t", "", ((0.0, 0.0), (30.0, 0.0)), 30.0, seg, Validation(True, 0.5),
                   transition_m=6.0)
    o = sch.offsets_at(np.linspace(10.0, 16.0, 61))
    d = np.hypot(*(o[:, 2] - o[:, 1]).T)
    assert d.min() >= 2.0 - 1e-9
    assert o[30, 2, 1] == pytest.approx(-2.0) and o[30, 2, 0] == pytest.approx(-4.0)   # half way
