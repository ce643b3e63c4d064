"""Fault schedule: breakdown, runaway, link_down (docs/formats.md) and the proposed leave / join."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from executor.level2.faults import DRAG_TIME_CONSTANT_S, FaultSchedule, coast_accel, runaway_accel
from formats.mission import FaultSpec

TOL = 1e-12


def _sched(*faults: FaultSpec) -> FaultSchedule:
    return FaultSchedule(SimpleNamespace(ids=(1, 2, 3), faults=faults))


def test_breakdown_fires_once_and_stays() -> None:
    s = _sched(FaultSpec(t=10.0, kind="breakdown", vehicle=2))
    assert not s.step(9.99).broken.any()
    st = s.step(10.0)
    assert st.broken.tolist() == [False, True, False] and st.broke_now[1]
    assert st.events == [{"t": 10.0, "type": "fault", "kind": "breakdown", "vehicle": 2}]
    st = s.step(50.0)
    assert st.broken[1] and not st.broke_now.any() and st.events == []


def test_runaway_window_velocity_and_recovery() -> None:
    s = _sched(FaultSpec(t=20.0, kind="runaway", vehicle=3, velocity=(1.0, -2.0), duration_s=6.0))
    st = s.step(20.0)
    assert st.runaway.tolist() == [False, False, True] and st.driven[2]
    assert np.allclose(st.drive_velocity[2], (1.0, -2.0), atol=TOL)
    assert st.events[0]["kind"] == "runaway" and st.events[0]["duration_s"] == 6.0
    assert s.step(25.99).runaway[2]
    st = s.step(26.0)                                   # t + duration_s: controlled again
    assert not st.runaway.any() and st.recovered[2]
    assert st.events == [{"t": 26.0, "type": "fault", "kind": "runaway_end", "vehicle": 3}]
    assert not s.step(27.0).recovered.any()


def test_link_down_both_directions() -> None:
    s = _sched(FaultSpec(t=5.0, kind="link_down", link=(1, 3)))
    st = s.step(5.0)
    assert st.new_down_links == frozenset({(1, 3), (3, 1)}) and st.down_links == st.new_down_links
    assert st.events[0]["link"] == "1<->3"
    st = s.step(6.0)
    assert st.new_down_links == frozenset() and st.down_links == frozenset({(1, 3), (3, 1)})


def test_leave_and_join_proposed_kinds() -> None:
    s = _sched(FaultSpec(t=30.0, kind="leave", vehicle=1, velocity=(0.0, -1.5)),
               FaultSpec(t=15.0, kind="join", vehicle=3))
    assert s.initially_member().tolist() == [True, True, False]
    st = s.step(0.0)
    assert st.waiting.tolist() == [False, False, True] and st.driven[2]
    assert np.allclose(st.drive_velocity[2], 0.0)            # waits at rest
    st = s.step(15.0)
    assert st.joined_now[2] and not st.waiting[2]
    st = s.step(30.0)
    assert st.left_now[0] and st.departed[0] and st.driven[0]
    assert np.allclose(st.drive_velocity[0], (0.0, -1.5), atol=TOL)


def test_coast_accel_drag_law() -> None:
    v = np.array([[2.0, 0.0], [0.01, 0.0], [40.0, 0.0]])
    a = coast_accel(v, 3.0, 1 / 60)
    assert np.allclose(a[0], (-2.0 / DRAG_TIME_CONSTANT_S, 0.0), atol=TOL)   # -v / tau
    assert np.allclose(a[1], (-0.01 * 60, 0.0), atol=TOL)                    # stops in one step
    assert np.isclose(np.linalg.norm(a[2]), 3.0, atol=1e-12)                 # capped at max_accel


def test_runaway_accel_reaches_command_within_limits() -> None:
    dt = 1 / 60
    v = np.zeros((1, 2))
    for _ in range(120):
        v = v + runaway_accel(v, np.array([[3.0, 4.0]]), 3.0, 4.0, dt) * dt
    # command 5 m/s is capped at max_speed 4 m/s, same direction
    assert np.allclose(v[0], (2.4, 3.2), atol=1e-9)
    a = runaway_accel(np.zeros((1, 2)), np.array([[3.0, 4.0]]), 3.0, 4.0, dt)
    assert np.isclose(np.linalg.norm(a), 3.0, atol=1e-12)
