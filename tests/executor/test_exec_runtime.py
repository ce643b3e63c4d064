"""executor/runtime.py pieces without a full mission: the reference motion and the
precomputed nominal formation."""

from __future__ import annotations

import numpy as np
import pytest

from executor.runtime import build_plan, reference_profile
from planner.schedule import Schedule, Segment, Validation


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


def test_corner_smoothing_bounds_the_slot_acceleration():
    # a 90-degree corner with the 2.5 m fillet would ask the outer vehicle for a velocity jump;
    # the frame heading is smoothed until the rotation part stays within 0.4 a_max
    A = {1: (-3.0, 3.0), 2: (0.0, 0.0), 3: (-3.0, -3.0)}
    sch = _schedule([(0, 0), (40, 0), (40, 40)], [Segment(0.0, 80.0, "reference", A)])
    pl = build_plan(sch, (1, 2, 3), 1, 2.058, 1 / 60, 50.0, 2.0, max_accel=3.0, max_speed=4.0)
    assert pl.heading_sigma_s > 0
    w = np.gradient(np.unwrap(pl.heading), pl.t)
    wd = np.gradient(w, pl.t)
    a_rot = np.hypot(3.0, 3.0) * np.sqrt(wd ** 2 + w ** 4)
    assert a_rot.max() <= 0.4 * 3.0 + 1e-9
    assert np.degrees(np.unwrap(pl.heading))[-1] == pytest.approx(90.0, abs=1e-6)
