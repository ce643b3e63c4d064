"""Schedule builder: narrow intervals, shape choice, switch placement, merging, the sweep and its
fixes. Routes are given here (no OMPL); clearance is the exact analytic one, and one test
uses the real FCL world."""

from __future__ import annotations

import numpy as np
import pytest

from formats.errors import PlanningError
from formats.maps import Box, Circle, Map
from formats.mission import Formation, Mission, VehicleSpec, paper_mission, parse_edges
from formats.schedule import dump_schedule
from planner.scheduling import (
    CLOSED_LOOP_MARGIN_M,
    ScheduleParams,
    analytic_clearance,
    build_schedule,
    scheduled_positions,
)

STRAIGHT = np.array([[0.0, 0.0], [60.0, 0.0]])


def corridor(gap: float, x0: float = 20.0, x1: float = 35.0, extra=()) -> Map:
    """Two walls along y = +-gap/2 from x0 to x1 (the route runs along y = 0)."""
    h = 6.0
    return Map(name="corridor", bounds=(-10.0, -30.0, 70.0, 30.0), start=(0.0, 0.0), goal=(60.0, 0.0),
               obstacles=(Box(((x0 + x1) / 2, gap / 2 + h / 2), (x1 - x0, h)),
                          Box(((x0 + x1) / 2, -gap / 2 - h / 2), (x1 - x0, h)), *extra))


def fleet(mp: Map, reference: dict, rv: int) -> Mission:
    ids = list(reference)
    topo = [f"{rv}<->{i}" for i in ids if i != rv]
    return Mission(name="t", map=mp, vehicles=tuple(VehicleSpec(id=i) for i in ids),
                   formation=Formation(reference=reference, edges=parse_edges(topo),
                                       reference_vehicle=rv, topology_text=tuple(topo)))


def non_ref(sch):
    return [g for g in sch.segments if g.formation != "reference"]


def check_cover(sch):
    # docs/formats.md: segments cover [0, length_m] without gaps, in order
    assert sch.segments[0].s_start == 0.0
    assert sch.segments[-1].s_end == pytest.approx(sch.length_m, abs=1e-9)
    for g0, g1 in zip(sch.segments, sch.segments[1:]):
        assert g1.s_start == g0.s_end
        assert g0.s_end > g0.s_start
    for g in non_ref(sch):
        assert g.reason


def test_lateral_corridor_switch_placement():
    # 6.4 m gap: the paper triangle (w_F 7.6 m) must squeeze to 2 m lateral spacing (Fig. 7 B)
    mp = corridor(6.4)
    res = build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp))
    sch = res.schedule
    check_cover(sch)
    (g,) = non_ref(sch)
    assert g.formation == "lateral-2.0"
    assert g.offsets == {1: (-3.0, 2.0), 2: (0.0, 0.0), 3: (-3.0, -2.0)}
    assert g.reason == "w_F 7.6 m >= w_C 6.4 m at s = 20.0 m"
    T, rd, margin = sch.transition_m, 0.8, 0.25
    # every vehicle (front extent 0: the RV leads) holds the new shape before its danger disc
    # reaches the walls at x = 20 ...
    assert g.s_start + T + rd <= 20.0
    # ... and the switch is not needlessly early: a - T - (rd + margin), a one profile step
    # (0.5 m) before the walls
    assert g.s_start == pytest.approx(19.5 - T - rd - margin, abs=1e-9)
    # restore only after the last vehicle (3 m behind the RV) has left the walls at x = 35
    assert g.s_end - 3.0 - rd >= 35.0
    assert g.s_end == pytest.approx(35.5 + 3.0 + rd + margin, abs=1e-9)
    assert sch.validation.collision_free
    assert sch.validation.min_clearance_m == pytest.approx(3.2 - 2.0 - rd, abs=1e-3)
    assert res.sweep.pair_margin.min() >= 0.0


def test_longitudinal_when_lateral_is_not_enough():
    # 3.0 m canal: lateral-2.0 (w_F 5.6 m) and lanes-2 do not fit, a single file does
    mp = corridor(3.0)
    res = build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp))
    (g,) = non_ref(res.schedule)
    assert g.formation == "single-file"
    assert "lateral-2.0 (w_F 5.6 m) does not fit" in g.reason
    # rear extent of the single file is 4 m (2 m spacings, paper Fig. 7 C)
    assert g.s_end == pytest.approx(35.5 + 4.0 + 0.8 + 0.25, abs=1e-9)
    assert res.schedule.validation.collision_free


def test_wide_corridor_needs_no_switch():
    mp = corridor(9.0)  # w_F 7.6 m + 2 x 0.25 m margin < 9.0 m
    res = build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp))
    assert [g.formation for g in res.schedule.segments] == ["reference"]
    assert res.schedule.validation.min_clearance_m == pytest.approx(4.5 - 3.0 - 0.8, abs=1e-3)


def test_close_passages_merge_into_one_window():
    # two 6.4 m gaps 5 m apart: restoring in between would last less than a transition
    h = 6.0
    walls = []
    for x0, x1 in ((15.0, 22.0), (27.0, 34.0)):
        walls += [Box(((x0 + x1) / 2, 3.2 + h / 2), (x1 - x0, h)),
                  Box(((x0 + x1) / 2, -3.2 - h / 2), (x1 - x0, h))]
    mp = Map(name="two", bounds=(-10.0, -30.0, 70.0, 30.0), start=(0.0, 0.0), goal=(60.0, 0.0),
             obstacles=tuple(walls))
    res = build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp))
    check_cover(res.schedule)
    (g,) = non_ref(res.schedule)
    assert g.s_start < 15.0 - 6.0 and g.s_end > 34.0 + 3.0


def test_too_narrow_raises_one_line():
    mp = corridor(1.9)  # narrower than one vehicle's danger disc plus margins (2.1 m)
    with pytest.raises(PlanningError) as exc:
        build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp))
    msg = str(exc.value)
    assert "\n" not in msg and "single-file" in msg and "w_C is 1.90 m" in msg


def test_sweep_fixes_what_the_profile_cannot_see():
    # a buoy beside the straight extension behind the start: at s = 0 the triangle fits, but
    # for its first 3 m the trailing vehicle 3 (3 m behind the RV, 3 m to its right) still
    # runs behind the start and passes within its danger radius; the lateral rays begin at
    # s = 0 and never see the buoy, the sweep does and starts the fleet narrower
    mp = Map(name="buoy", bounds=(-10.0, -20.0, 50.0, 20.0), start=(0.0, 0.0), goal=(40.0, 0.0),
             obstacles=(Circle((-1.5, -4.2), 0.5),))
    res = build_schedule(mp, paper_mission(mp), STRAIGHT[:, :] * [40 / 60, 1], analytic_clearance(mp))
    assert res.fixes and "vehicle 3" in res.fixes[0]
    first = res.schedule.segments[0]
    assert first.formation != "reference" and first.reason.startswith("FCL sweep: vehicle 3")
    assert res.schedule.validation.collision_free
    assert res.sweep.clearance.min() >= 0.0


def test_sweep_positions_follow_the_executor_formula():
    # the sweep's nominal rows are the executor's plan at every control step: the path point
    # at sigma + along moved by cross along its normal, written out here; away from switches
    # (beyond the offsets' time smoothing) the offsets are the schedule's, blended at
    # route_s(sigma); then the closed loop, never closer than the margin to failing
    from executor.runtime import nominal_plan

    mp = corridor(6.4)
    mission = paper_mission(mp)
    res = build_schedule(mp, mission, np.array([[0.0, 0.0], [42.0, 0.0], [60.0, 18.0]]),
                         analytic_clearance(mp), ScheduleParams(corners=((2.5, 2.5),)))
    sch, path = res.schedule, res.path
    sw = res.sweep
    plan = nominal_plan(mission, sch, float(mission.duration_s), assemble=False)
    assert 0 < sw.closed_from < len(sw.t)
    assert np.allclose(np.diff(sw.t[:sw.closed_from]), 1 / 60)
    switches = np.array([path.sigma_at(g.s_start) for g in sch.segments[1:]])
    reach = (4.0 * plan.offset_sigma_s + 1.0) * mission.reference_speed + sch.transition_m
    checked = 0
    for k in range(0, sw.closed_from, 97):
        rel = plan.rel[k]
        q = plan.sigma[k] + rel[:, 0]
        qc = np.clip(q, 0.0, path.length)
        h = path.heading(qc)
        base = path.position(qc) + (q - qc)[:, None] * np.stack([np.cos(h), np.sin(h)], -1)
        expect = base + rel[:, 1:2] * np.stack([-np.sin(h), np.cos(h)], -1)
        assert np.allclose(sw.positions[k], expect, atol=1e-9)
        if np.all(np.abs(plan.sigma[k] - switches) > reach):
            offs = sch.offsets_at(float(plan.s[k]))
            assert np.allclose(rel, offs - offs[1], atol=1e-9)
            checked += 1
    assert checked > 10
    # scheduled_positions is the same definition at any sigma
    far = [k for k in range(0, sw.closed_from, 97) if np.all(np.abs(plan.sigma[k] - switches) > reach)]
    assert np.allclose(scheduled_positions(sch, path, plan.sigma[far], 1), sw.positions[far], atol=1e-9)
    assert sw.closed_loop_min_clearance_m is not None
    assert sw.closed_loop_min_clearance_m >= CLOSED_LOOP_MARGIN_M
    assert sch.validation.closed_loop_min_clearance_m == pytest.approx(
        sw.closed_loop_min_clearance_m, abs=1e-4)


@pytest.mark.parametrize("gap,expect", [(10.5, "lateral-2.0"), (6.5, "lanes-3"), (3.0, "single-file")])
def test_five_vehicle_vee(gap, expect):
    vee = {1: (-6.0, 6.0), 2: (-3.0, 3.0), 3: (0.0, 0.0), 4: (-3.0, -3.0), 5: (-6.0, -6.0)}
    mp = corridor(gap)
    res = build_schedule(mp, fleet(mp, vee, 3), STRAIGHT, analytic_clearance(mp))
    check_cover(res.schedule)
    assert [g.formation for g in non_ref(res.schedule)] == [expect]
    assert res.schedule.validation.collision_free and res.sweep.pair_margin.min() >= 0


def test_eight_vehicle_grid_in_a_canal():
    grid = {1: (0.0, 4.5), 2: (0.0, 1.5), 3: (0.0, -1.5), 4: (0.0, -4.5),
            5: (-3.0, 4.5), 6: (-3.0, 1.5), 7: (-3.0, -1.5), 8: (-3.0, -4.5)}
    mp = corridor(3.0, x0=25.0, x1=35.0)
    route = np.array([[0.0, 0.0], [70.0, 0.0]])
    mp = Map(name=mp.name, bounds=(-10.0, -30.0, 80.0, 30.0), start=(0.0, 0.0), goal=(70.0, 0.0),
             obstacles=mp.obstacles)
    # the placement formula, on the rigid schedule frame alone
    res = build_schedule(mp, fleet(mp, grid, 2), route, analytic_clearance(mp),
                         ScheduleParams(validate_nominal=False))
    (g,) = non_ref(res.schedule)
    assert g.formation == "single-file"
    xs = sorted(p[0] for p in g.offsets.values())
    assert np.allclose(np.diff(xs), 2.0, atol=1e-9)  # 2 m spacings, 14 m long
    formula = 35.5 + 14.0 + 0.8 + 0.25
    assert g.s_end == pytest.approx(formula, abs=1e-9)
    assert res.schedule.validation.collision_free and res.sweep.pair_margin.min() >= 0
    # default: the executor's time-smoothed nominal positions are validated too; its
    # smoothing starts the restore early, so the restore moves later (the last vehicle would
    # otherwise touch its danger radius inside the canal) and never earlier
    res2 = build_schedule(mp, fleet(mp, grid, 2), route, analytic_clearance(mp))
    (g2,) = non_ref(res2.schedule)
    assert g2.formation == "single-file" and g2.s_end >= formula - 1e-9
    assert res2.schedule.validation.collision_free


def test_deterministic_bytes():
    mp = corridor(3.0)
    a = dump_schedule(build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp)).schedule)
    b = dump_schedule(build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp)).schedule)
    assert a == b


def test_transition_parameter_moves_switch():
    mp = corridor(6.4)
    res = build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp),
                         ScheduleParams(transition_m=10.0))
    (g,) = non_ref(res.schedule)
    assert res.schedule.transition_m == 10.0
    assert g.s_start == pytest.approx(19.5 - 10.0 - 1.05, abs=1e-9)


def test_fcl_world_validates_like_the_analytic_check():
    from planner.collision import CollisionWorld

    mp = corridor(6.4, extra=(Circle((45.0, 6.0), 2.0),))
    world = CollisionWorld(mp)
    res = build_schedule(mp, paper_mission(mp), STRAIGHT, world.clearance)
    ana = build_schedule(mp, paper_mission(mp), STRAIGHT, analytic_clearance(mp))
    assert dump_schedule(res.schedule) == dump_schedule(ana.schedule)
    # FCL and the exact distance agree on the swept minimum within 1 mm
    assert res.sweep.min_clearance_m == pytest.approx(ana.sweep.min_clearance_m, abs=1e-3)


def test_close_passages_with_different_sides_are_chained():
    # a wall 1.5 m to the right (x 20-30), then one 1.5 m to the left (x 45-55): two lanes with
    # the free lane on the open side fit each; the restore in between would last less than a
    # transition, so the planner switches lanes-2-left -> lanes-2-right directly
    mp = Map(name="chain", bounds=(-10.0, -30.0, 90.0, 30.0), start=(0.0, 0.0), goal=(80.0, 0.0),
             obstacles=(Box((25.0, -4.5), (10.0, 6.0)), Box((50.0, 4.5), (10.0, 6.0))))
    res = build_schedule(mp, paper_mission(mp), np.array([[0.0, 0.0], [80.0, 0.0]]),
                         analytic_clearance(mp))
    sch = res.schedule
    check_cover(sch)
    assert [g.formation for g in sch.segments] == ["reference", "lanes-2-left", "lanes-2-right",
                                                   "reference"]
    left, right = sch.segments[1], sch.segments[2]
    # the direct switch starts after the last vehicle (2 m behind in lanes-2-left, 3 m in the
    # reference it came from) has left the first wall, and completes before the second
    assert right.s_start - 3.0 - 0.8 >= 30.0
    assert right.s_start + sch.transition_m + 0.8 <= 45.0
    assert sch.validation.collision_free and res.sweep.pair_margin.min() >= 0.0
    assert left.offsets == {1: (0.0, 2.0), 2: (0.0, 0.0), 3: (-2.0, 0.0)}


def test_the_closed_loop_margin_repairs_what_the_nominal_passed():
    # the buoy beside the start extension again, placed so that the trailing vehicle's nominal
    # path passes 0.02 m beyond its danger radius: the nominal check passes, the closed loop
    # (which must keep CLOSED_LOOP_MARGIN_M = 0.05 m) does not, and is repaired (the fleet
    # starts narrower); the result keeps the margin in the closed loop
    r = 0.5
    mp = Map(name="buoy2", bounds=(-10.0, -20.0, 50.0, 20.0), start=(0.0, 0.0), goal=(40.0, 0.0),
             obstacles=(Circle((-1.5, -3.0 - 0.8 - 0.02 - r), r),))
    res = build_schedule(mp, paper_mission(mp), STRAIGHT * [40 / 60, 1], analytic_clearance(mp))
    assert any("closed loop" in f for f in res.fixes), res.fixes
    assert res.schedule.segments[0].formation != "reference"
    v = res.schedule.validation
    assert v.collision_free and v.closed_loop_min_clearance_m >= CLOSED_LOOP_MARGIN_M
