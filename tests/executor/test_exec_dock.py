"""The vessels' terminal approach (executor/pipeline.py ``DockStage``) on hand-made states:
no simulator, no plan from the planner."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import executor.pipeline as pl
from executor.vehicles import vessel

GOAL = np.array([120.0, 0.0])
OFFSETS = np.array([[0.0, 0.0], [-4.24, 4.24]])        # the RV (row 0) and one neighbour
LEAD = 1.0


def _stage(ref_end: float = 120.0, arrived=None):
    """A two-vessel fleet whose nominal reference has stopped at ``ref_end`` on the x axis."""
    k = 3
    ref_p = np.array([[100.0, 0.0], [110.0, 0.0], [ref_end, 0.0]])
    plan = SimpleNamespace(ref_p=ref_p, slot=np.repeat(OFFSETS[None], k, axis=0))
    prog = pl.Progress()
    if arrived is not None:
        prog.slot_arrived = np.asarray(arrived, bool)
    st = pl.DockStage(plan, GOAL, SimpleNamespace(goal_tol_m=1.0), prog, np.arange(2),
                      np.full(2, 1.5), np.full(2, 2.0), 2.0, LEAD)
    return st, k - 1


def _state(k, p, v, yaw, u0=0.25):
    s = pl.FleetState(n=2, m=0, k=k)
    s.As = np.zeros((2, 6))
    s.As[:, 0:2], s.As[:, 3:5] = p, v
    s.A = s.As.copy()
    s.yaw = np.asarray(yaw, float)
    s.members = np.ones(2, bool)
    s.active = np.ones(2, bool)
    s.override = np.full((2, 2), np.nan)
    s.u = np.full((2, 2), u0)
    return s


def test_it_steers_to_the_end_slot_at_a_speed_that_falls_with_the_distance():
    st, k = _stage()
    # the RV 2 m short of the goal, heading for it; the neighbour 2.25 m short of its slot
    s = _state(k, [[118.0, 0.0], [113.51, 4.24]], [[0.5, 0.0], [0.5, 0.0]], [0.0, 0.0])
    st.step(s)
    want = np.array([[vessel.DOCK_GAIN * 2.0, 0.0], [vessel.DOCK_GAIN * 2.25, 0.0]])
    assert s.u == pytest.approx((want - 0.5 * np.array([1.0, 0.0])) / LEAD, abs=1e-12)
    assert st.docked == 2


def test_the_speed_is_capped_and_shaped_by_the_bearing_off_the_bow():
    st, k = _stage()
    # 8 m out, the slot 45 degrees off the bow: the cap x cos^2
    p = np.array([[120.0 - 8.0 / math.sqrt(2), -8.0 / math.sqrt(2)], [200.0, 0.0]])
    s = _state(k, p, [[0.0, 0.0], [0.0, 0.0]], [0.0, 0.0])
    st.step(s)
    speed = min(vessel.DOCK_GAIN * 8.0, vessel.DOCK_SPEED_FRAC * 2.0) * 0.5
    assert vessel.DOCK_GAIN * 8.0 > vessel.DOCK_SPEED_FRAC * 2.0            # the cap binds
    assert s.u[0] == pytest.approx(speed * np.array([1.0, 1.0]) / math.sqrt(2), abs=1e-9)
    # the neighbour is 80 m off its slot, beyond DOCK_RANGE_LENGTHS hull lengths: untouched
    assert s.u[1] == pytest.approx([0.25, 0.25])


def test_under_way_with_the_slot_abeam_it_brakes_before_it_turns():
    st, k = _stage()
    # the RV at 1 m/s northwards, the goal 2 m to its west (abeam): brake on the heading
    s = _state(k, [[122.0, 0.0], [115.76, 6.24]], [[0.0, 1.0], [0.0, 0.0]],
               [math.pi / 2, 0.0])
    st.step(s)
    assert s.u[0] == pytest.approx([0.0, vessel.DOCK_MIN_MPS - 1.0], abs=1e-12)
    # slow, the same geometry turns it: a creep towards the slot (the autopilot pivots)
    s = _state(k, [[122.0, 0.0], [115.76, 6.24]], [[0.0, 0.3], [0.0, 0.0]],
               [math.pi / 2, 0.0])
    st.step(s)
    assert s.u[0] == pytest.approx([-vessel.DOCK_MIN_MPS, -0.3], abs=1e-12)


@pytest.mark.parametrize("case", ["on the way", "arrived", "override", "reaction", "not a member",
                                  "fleet arrived"])
def test_it_leaves_the_controller_alone(case):
    st, k = _stage(ref_end=110.0 if case == "on the way" else 120.0,
                   arrived=[True, False] if case == "arrived" else None)
    s = _state(k, [[118.0, 0.0], [113.51, 4.24]], [[0.5, 0.0], [0.5, 0.0]], [0.0, 0.0])
    if case == "override":
        s.override[0] = [1.0, 0.0]
    elif case == "reaction":
        s.ex_i = np.array([0], np.int64)
    elif case == "not a member":
        s.members[0] = False
    elif case == "fleet arrived":
        st.p.fleet_arrived = 10.0
    st.step(s)
    if case in ("on the way", "fleet arrived"):
        assert (s.u == 0.25).all() and st.docked == 0
    else:
        assert (s.u[0] == 0.25).all()                      # row 0 keeps its command
        assert s.u[1] == pytest.approx([vessel.DOCK_GAIN * 2.25 - 0.5, 0.0], abs=1e-12)


def test_the_command_keeps_the_vessels_limit():
    st, k = _stage()
    s = _state(k, [[118.0, 0.0], [113.51, 4.24]], [[-3.0, 0.0], [0.5, 0.0]], [0.0, 0.0])
    st.step(s)
    assert math.hypot(*s.u[0]) == pytest.approx(1.5, abs=1e-12)


def _reference(rows, q, As, yaw, members, active, override, ex_i, arrived, reach, amax, vmax,
               lead, u):
    """The terminal approach in numpy, to check the compiled kernel against."""
    r = np.asarray(rows)
    go = members[r] & ~arrived[r] & active[r] & np.isnan(override[r, 0]) & ~np.isin(r, ex_i)
    d = q[r] - As[r, 0:2]
    dist = np.hypot(d[:, 0], d[:, 1])
    go &= dist < reach
    r, am, d, dist = r[go], amax[go], d[go], dist[go]
    y = yaw[r]
    bearing = np.arctan2(d[:, 1], d[:, 0])
    ahead = np.cos(bearing - y)
    speed = np.maximum(np.minimum(vessel.DOCK_GAIN * dist, vmax) * np.maximum(ahead, 0.0) ** 2,
                       vessel.DOCK_MIN_MPS)
    v = As[r, 3:5]
    brake = (ahead < vessel.DOCK_TURN_COS) & (np.hypot(v[:, 0], v[:, 1]) > vessel.DOCK_TURN_MPS)
    course = np.where(brake, y, bearing)
    a = (np.stack((np.cos(course), np.sin(course)), axis=1) * speed[:, None] - v) / lead
    an = np.hypot(a[:, 0], a[:, 1])
    a *= np.minimum(1.0, am / np.maximum(an, 1e-12))[:, None]
    out = u.copy()
    out[r] = a
    return out, int(go.sum())


def test_the_kernel_matches_the_numpy_reference_bit_for_bit():
    """2,000 random fleets of 1-8 vessels around their slots, some arrived, overridden,
    reacting or not members: the compiled kernel gives the reference's commands exactly."""
    rng = np.random.default_rng(3)
    docked = 0
    for _ in range(2000):
        n = int(rng.integers(1, 9))
        rows = np.arange(n, dtype=np.int64)
        q = rng.uniform(-20, 20, (n, 2))
        As = np.zeros((n, 6))
        As[:, 0:2] = q + rng.normal(0.0, 6.0, (n, 2))
        As[:, 3:5] = rng.normal(0.0, 1.0, (n, 2))
        yaw = rng.uniform(-math.pi, math.pi, n)
        members, arrived = rng.random(n) < 0.9, rng.random(n) < 0.15
        active = rng.random(n) < 0.9
        override = np.where(rng.random((n, 1)) < 0.1, rng.normal(0.0, 1.0, (n, 2)), np.nan)
        ex_i = np.flatnonzero(rng.random(n) < 0.1).astype(np.int64)
        reach, amax = np.full(n, 10.0), rng.uniform(0.3, 2.0, n)
        u = rng.normal(0.0, 1.0, (n, 2))
        want, count = _reference(rows, q, As, yaw, members, active, override, ex_i, arrived,
                                 reach, amax, 1.03, 1.0, u)
        got = u.copy()
        c, new = vessel.terminal_approach(rows, q, As, yaw, members, active, override, ex_i,
                                          arrived, reach, amax, 1.03, 1.0, got,
                                          np.zeros(n, bool), np.zeros(n))
        assert c == new == count
        assert np.array_equal(got, want)
        docked += c
    assert docked > 3000
