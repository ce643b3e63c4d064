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
