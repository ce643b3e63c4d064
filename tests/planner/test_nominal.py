"""executor/runtime.py pieces without a full mission: the reference motion and the
precomputed nominal formation."""

from __future__ import annotations

import numpy as np
import pytest

from formats.schedule import Schedule, Segment, Validation
from planner.nominal import build_plan, reference_profile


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


def _schedule(route, segs):
    L = float(np.sum(np.linalg.norm(np.diff(np.asarray(route, float), axis=0), axis=1)))
    return Schedule("t", "", tuple(route), L, tuple(segs), Validation(True, 1.0))


def test_plan_on_a_straight_route_is_the_rigid_formation():
    A = {1: (-3.0, 3.0), 2: (0.0, 0.0), 3: (-3.0, -3.0)}
    sch = _schedule([(0, 0), (0, 50)], [Segment(0.0, 50.0, "reference", A)])
    pl = build_plan(sch, (1, 2, 3), 1, 2.0, 1 / 60, 40.0, 2.0)
    # heading +90 deg: forward = +y, left = -x
    assert pl.heading[0] == pytest.approx(np.pi / 2)
    assert pl.slot[0] == pytest.approx(np.array([[-3.0, -3.0], [0.0, 0.0], [3.0, -3.0]]), abs=1e-12)
    assert np.abs(pl.slot_v).max() < 1e-9
    assert pl.heading_sigma_s == 0.0
    k = int(10 * 60)
    assert pl.a_ff[k] == pytest.approx(np.zeros((3, 2)), abs=1e-9)
    assert pl.ref_v[k] == pytest.approx([0.0, 2.0])


def test_corner_smoothing_makes_the_nominal_feasible():
    # a 90-degree corner with the 2.5 m fillet would ask the outer vehicle (4.24 m from the
    # RV) for 4.5 m/s and a velocity jump; the frame heading is smoothed (smallest width
    # first) until every nominal speed is <= 0.95 max_speed and acceleration <= max_accel
    A = {1: (-3.0, 3.0), 2: (0.0, 0.0), 3: (-3.0, -3.0)}
    sch = _schedule([(0, 0), (40, 0), (40, 40)], [Segment(0.0, 80.0, "reference", A)])
    pl = build_plan(sch, (1, 2, 3), 1, 2.058, 1 / 60, 50.0, 2.0, max_accel=3.0, max_speed=4.0)
    assert pl.heading_sigma_s > 0 and not pl.corner_slowdown  # 1.69 m/s^2 < 0.6 x 3
    v = np.hypot(*(pl.ref_v[:, None, :] + pl.slot_v).transpose(2, 0, 1))
    assert v.max() <= 0.95 * 4.0 + 1e-6
    assert np.hypot(*pl.a_ff.transpose(2, 0, 1)).max() <= 0.8 * 3.0 + 1e-9  # clipped guard
    assert np.degrees(np.unwrap(pl.heading))[-1] == pytest.approx(90.0, abs=1e-6)
    # without smoothing the same corner is infeasible
    raw = build_plan(sch, (1, 2, 3), 1, 2.058, 1 / 60, 50.0, 2.0, heading_sigma_s=0.0, offset_sigma_s=0.0)
    assert np.hypot(*(raw.ref_v[:, None, :] + raw.slot_v).transpose(2, 0, 1)).max() > 4.0


def test_tight_corners_slow_the_reference_point():
    # a 0.3 m-radius turn (tiny route segments) at 2.058 m/s would need 14 m/s^2: the
    # reference point slows so that v^2 kappa <= 0.6 max_accel, and still arrives
    A = {1: (-3.0, 0.0), 2: (0.0, 0.0)}
    sch = _schedule([(0, 0), (20, 0), (20.2, 0.05), (20.3, 0.3), (20.3, 20)],
                    [Segment(0.0, 40.0, "reference", A)])
    pl = build_plan(sch, (1, 2), 1, 2.058, 1 / 60, 60.0, 2.0, max_accel=3.0, max_speed=4.0)
    assert pl.corner_slowdown
    path = sch.path()
    kap = np.abs(path.curvature(pl.sigma))
    sd = np.hypot(pl.ref_v[:, 0], pl.ref_v[:, 1])
    assert np.max(sd * sd * kap) <= 0.6 * 3.0 * 1.05
    assert pl.sigma[-1] == pytest.approx(path.length) and pl.t_arrive < 60.0
