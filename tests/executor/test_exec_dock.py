"""The vessels' terminal approach (executor/pipeline.py ``DockStage``) on hand-made states:
no simulator, no plan from the planner."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import executor.pipeline as pl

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
    want = np.array([[pl.DOCK_GAIN * 2.0, 0.0], [pl.DOCK_GAIN * 2.25, 0.0]])
    assert s.u == pytest.approx((want - 0.5 * np.array([1.0, 0.0])) / LEAD, abs=1e-12)
    assert st.docked == 2


def test_the_speed_is_capped_and_shaped_by_the_bearing_off_the_bow():
    st, k = _stage()
    # 8 m out, the slot 45 degrees off the bow: the cap x cos^2
    p = np.array([[120.0 - 8.0 / math.sqrt(2), -8.0 / math.sqrt(2)], [200.0, 0.0]])
    s = _state(k, p, [[0.0, 0.0], [0.0, 0.0]], [0.0, 0.0])
    st.step(s)
    speed = min(pl.DOCK_GAIN * 8.0, pl.DOCK_SPEED_FRAC * 2.0) * 0.5
    assert pl.DOCK_GAIN * 8.0 > pl.DOCK_SPEED_FRAC * 2.0            # the cap binds
    assert s.u[0] == pytest.approx(speed * np.array([1.0, 1.0]) / math.sqrt(2), abs=1e-9)
    # the neighbour is 80 m off its slot, beyond DOCK_RANGE_LENGTHS hull lengths: untouched
    assert s.u[1] == pytest.approx([0.25, 0.25])


def test_under_way_with_the_slot_abeam_it_brakes_before_it_turns():
    st, k = _stage()
    # the RV at 1 m/s northwards, the goal 2 m to its west (abeam): brake on the heading
    s = _state(k, [[122.0, 0.0], [115.76, 6.24]], [[0.0, 1.0], [0.0, 0.0]],
               [math.pi / 2, 0.0])
    st.step(s)
    assert s.u[0] == pytest.approx([0.0, pl.DOCK_MIN_MPS - 1.0], abs=1e-12)
    # slow, the same geometry turns it: a creep towards the slot (the autopilot pivots)
    s = _state(k, [[122.0, 0.0], [115.76, 6.24]], [[0.0, 0.3], [0.0, 0.0]],
               [math.pi / 2, 0.0])
    st.step(s)
    assert s.u[0] == pytest.approx([-pl.DOCK_MIN_MPS, -0.3], abs=1e-12)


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
        assert s.u[1] == pytest.approx([pl.DOCK_GAIN * 2.25 - 0.5, 0.0], abs=1e-12)


def test_the_command_keeps_the_vessels_limit():
    st, k = _stage()
    s = _state(k, [[118.0, 0.0], [113.51, 4.24]], [[-3.0, 0.0], [0.5, 0.0]], [0.0, 0.0])
    st.step(s)
    assert math.hypot(*s.u[0]) == pytest.approx(1.5, abs=1e-12)
