"""The nominal formation motion (planner/nominal.py): the reference point's speed profile and
the curvilinear slots every vehicle follows, checked against their definitions recomputed here."""

from __future__ import annotations

import numpy as np
import pytest

from formats.path import RoutePath
from formats.schedule import Schedule, Segment, Validation
from planner.nominal import LATERAL_ACCEL_FRAC, build_plan, reference_profile


def test_reference_profile_ramps_and_arrives():
    L, v, te = 100.0, 2.058, 2.0
    t = np.arange(0, 60, 1 / 60)
    sig, sd, sdd, t_arr = reference_profile(L, v, te, t)
    assert t_arr == pytest.approx(L / v + te)
    assert sig[0] == 0.0 and sig[-1] == pytest.approx(L)
    assert np.all(np.diff(sig) >= 0)
    assert sd.max() == pytest.approx(v) and np.abs(np.diff(sd)).max() < 0.03  # continuous speed
    assert np.abs(sdd).max() == pytest.approx(1.5 * v / te, rel=1e-3)     # smoothstep peak
    mid = (t > te) & (t < t_arr - te)
    assert np.allclose(sd[mid], v) and np.allclose(sig[mid], v * te / 2 + v * (t[mid] - te))
    # sigma is the integral of sigma'
    assert np.allclose(np.cumsum(sd) / 60 - sd / 60, sig, atol=0.02)


def _schedule(route, segs, corners=None, transition=6.0):
    L = float(np.sum(np.linalg.norm(np.diff(np.asarray(route, float), axis=0), axis=1)))
    return Schedule("t", "", tuple(route), L, tuple(segs), Validation(True, 1.0),
                    transition_m=transition, corners=corners)


def _curvilinear(path: RoutePath, sigma: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """The slot definition of docs/design.md, written out: the path point at sigma + along,
    moved by cross along its left normal; straight along the end tangents beyond the ends."""
    out = np.empty(rel.shape)
    for k, sg in enumerate(sigma):
        for i, (along, cross) in enumerate(rel[k]):
            q = sg + along
            inner = min(max(q, 0.0), path.length)
            h = float(path.heading(np.array([inner]))[0])
            p = path.position(np.array([inner]))[0] + (q - inner) * np.array([np.cos(h), np.sin(h)])
            out[k, i] = p + cross * np.array([-np.sin(h), np.cos(h)])
    return out


def test_plan_on_a_straight_route_is_the_rigid_formation():
    A = {1: (-3.0, 3.0), 2: (0.0, 0.0), 3: (-3.0, -3.0)}
    sch = _schedule([(0, 0), (0, 50)], [Segment(0.0, 50.0, "reference", A)])
    pl = build_plan(sch, (1, 2, 3), 1, 2.0, 1 / 60, 40.0, 2.0)
    # heading +90 deg: forward = +y, left = -x; behind the start the path runs straight on
    assert pl.heading[0] == pytest.approx(np.pi / 2)
    assert pl.slot[0] == pytest.approx(np.array([[-3.0, -3.0], [0.0, 0.0], [3.0, -3.0]]), abs=1e-12)
    assert np.abs(pl.slot_v).max() < 1e-9
    assert not pl.corner_slowdown and pl.offset_sigma_s == 0.0
    k = int(10 * 60)
    assert pl.a_ff[k] == pytest.approx(np.zeros((3, 2)), abs=1e-9)
    assert pl.ref_v[k] == pytest.approx([0.0, 2.0])


@pytest.mark.parametrize("radius", [2.5, 6.0])
def test_slots_bend_with_the_route_at_a_corner(radius):
    # a 90-degree corner with spirals: every vehicle is on its curvilinear slot at every step
    # (no transition, no smoothing: exact to 1e-9 m), and the reference point slows where a
    # slot would need more than 0.95 max_speed or 0.6 max_accel (the 2.5 m corner), not at 6 m
    A = {1: (-3.0, 3.0), 2: (0.0, 0.0), 3: (-3.0, -3.0)}
    sch = _schedule([(0, 0), (40, 0), (40, 40)], [Segment(0.0, 80.0, "reference", A)],
                    corners=((radius, radius),))
    pl = build_plan(sch, (1, 2, 3), 1, 2.058, 1 / 60, 60.0, 2.0, max_accel=3.0, max_speed=4.0)
    path = sch.path()
    ks = np.arange(0, len(pl.t), 37)
    want = _curvilinear(path, pl.sigma[ks], pl.rel[ks])
    np.testing.assert_allclose(pl.ref_p[ks, None, :] + pl.slot[ks], want, atol=1e-9)
    assert pl.rel[0] == pytest.approx(np.array([[-3.0, 3.0], [0.0, 0.0], [-3.0, -3.0]]))
    v = np.hypot(*(pl.ref_v[:, None, :] + pl.slot_v).transpose(2, 0, 1))
    assert v.max() <= 0.95 * 4.0 * 1.01                # finite differences of the slots: 1 %
    assert np.hypot(*pl.a_ff.transpose(2, 0, 1)).max() <= 0.8 * 3.0 + 1e-9  # clipped guard
    assert pl.offset_sigma_s == 0.0
    assert pl.corner_slowdown == (radius < 5.0)
    cruise = np.hypot(*pl.ref_v.T)[(pl.t > 3.0) & (pl.t < pl.t_arrive - 3.0)]
    # 2.5 m: the outer slot (3 m outside) would need 2.058 x (1 + 3 / 2.5) = 4.5 m/s
    assert bool(cruise.min() < 1.8) == (radius < 5.0)


def test_spirals_keep_the_formation_moving_through_a_corner():
    # with circular fillets (schedules that do not list their corners) the outer slot's
    # speed would step where the curvature does: the reference point nearly stops at each
    # fillet end to keep it within the acceleration budget; spirals of the same radius let
    # it through at several times that speed (0.17 vs 0.83 m/s measured)
    A = {1: (-3.0, 3.0), 2: (0.0, 0.0), 3: (-3.0, -3.0)}
    route = [(0, 0), (40, 0), (40, 40)]
    seg = [Segment(0.0, 80.0, "reference", A)]
    slowest = {}
    for corners in (None, ((2.5, 2.5),)):
        pl = build_plan(_schedule(route, seg, corners), (1, 2, 3), 1, 2.058, 1 / 60, 80.0, 2.0,
                        max_accel=3.0, max_speed=4.0)
        cruise = (pl.t > 3.0) & (pl.t < pl.t_arrive - 3.0)
        slowest[corners is None] = float(np.hypot(*pl.ref_v[cruise].T).min())
        if corners is not None:     # every slot within max_accel (5 %: finite differences)
            a = np.gradient(pl.ref_v[:, None, :] + pl.slot_v, 1 / 60, axis=0)
            assert np.hypot(a[..., 0], a[..., 1]).max() <= 3.0 * 1.05
    assert slowest[True] < 0.3 * slowest[False]


def test_tight_corners_slow_the_reference_point():
    # a 0.3 m-radius turn (tiny route segments) at 2.058 m/s would need 14 m/s^2: the
    # reference point slows so that v^2 kappa <= 0.6 max_accel, and still arrives
    A = {1: (-3.0, 0.0), 2: (0.0, 0.0)}
    sch = _schedule([(0, 0), (20, 0), (20.2, 0.05), (20.3, 0.3), (20.3, 20)],
                    [Segment(0.0, 40.0, "reference", A)], corners=((0.3, 0.3),) * 3)
    pl = build_plan(sch, (1, 2), 1, 2.058, 1 / 60, 60.0, 2.0, max_accel=3.0, max_speed=4.0)
    assert pl.corner_slowdown
    path = sch.path()
    kap = np.abs(path.curvature(pl.sigma))
    sd = np.hypot(pl.ref_v[:, 0], pl.ref_v[:, 1])
    assert np.max(sd * sd * kap) <= LATERAL_ACCEL_FRAC * 3.0 * 1.05
    assert pl.sigma[-1] == pytest.approx(path.length) and pl.t_arrive < 60.0


def test_single_file_follows_the_route_through_a_turn():
    # the single file on a 90-degree turn: along offsets are arc length on the
    # path, so every vehicle is on the path itself (cross 0), exactly (1e-9 m)
    A = {1: (0.0, 0.0), 2: (-2.0, 0.0), 3: (-4.0, 0.0), 4: (-6.0, 0.0)}
    sch = _schedule([(0, 0), (30, 0), (30, 30)], [Segment(0.0, 60.0, "single-file", A)],
                    corners=((1.5, 1.5),))
    pl = build_plan(sch, (1, 2, 3, 4), 0, 2.058, 1 / 60, 60.0, 2.0)
    path = sch.path()
    pos = pl.ref_p[:, None, :] + pl.slot
    sg = np.linspace(-10.0, path.length, 20001)
    p, _, _ = path.extended(sg)
    d = np.hypot(*(pos[:, :, None, :] - p[None, None, ::4, :]).transpose(3, 0, 1, 2)).min(axis=2)
    assert d.max() < 0.01                          # on the path (0.002 m sample spacing)


def test_vessel_turn_rates_slow_every_slot_through_a_corner():
    """With the vessels' turn rates (a constant 0.2 rad/s here), every slot's course turns
    at most TURN_RATE_FRAC x 0.2 rad/s (5 % for the finite differences) through a 6 m
    corner with a slot 3 m outside and one 3 m inside; without them the plan is the point
    plan, which turns faster there."""
    from planner.nominal import PIVOT_SPEED_FRAC, TURN_RATE_FRAC

    A = {1: (0.0, 3.0), 2: (0.0, 0.0), 3: (0.0, -3.0)}
    sch = _schedule([(0, 0), (40, 0), (40, 40)], [Segment(0.0, 80.0, "reference", A)],
                    corners=((6.0, 0.0),))
    turn = (np.array([0.0, 4.0]), np.array([0.2, 0.2]))
    pts = build_plan(sch, (1, 2, 3), 1, 2.058, 1 / 60, 120.0, 2.0)
    ves = build_plan(sch, (1, 2, 3), 1, 2.058, 1 / 60, 120.0, 2.0, turn=turn)

    def course_rate(pl):
        q = pl.ref_p[:, None, :] + pl.slot                      # (K, N, 2)
        v = np.gradient(q, pl.t, axis=0)
        sp = np.hypot(v[..., 0], v[..., 1])
        th = np.unwrap(np.arctan2(v[..., 1], v[..., 0]), axis=0)
        rate = np.abs(np.gradient(th, pl.t, axis=0))
        ref = np.hypot(pl.ref_v[:, 0], pl.ref_v[:, 1])[:, None]
        moving = (ref > 0.2) & (sp > PIVOT_SPEED_FRAC * ref)      # not the ramps, not pivots
        return np.where(moving, rate, 0.0)

    assert course_rate(ves).max() <= TURN_RATE_FRAC * 0.2 * 1.05
    assert course_rate(pts).max() > 0.3                          # the point plan turns faster
    assert ves.corner_slowdown and ves.t_arrive > pts.t_arrive
