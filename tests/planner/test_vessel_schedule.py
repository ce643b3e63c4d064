"""Level 1 for vessels (docs/design.md, "Vessel schedules"): a shape whose outer slots cannot
turn on a corner is replaced by a single file there, transitions are long enough for the
hull's turning radius, the spacing leaves room for a hull length of along-track error, and
the closed-loop validation flies the vessel model (the executor's own step)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from formats.mission import load_mission

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def otter_mission():
    return load_mission(ROOT / "missions" / "paper_otter.yaml")


@pytest.fixture(scope="module")
def otter_report(otter_mission):
    from planner.api import plan_report

    return plan_report(otter_mission.map, otter_mission)


def point_fleet(m):
    """The same mission with point vehicles of the same radii (the point model's limits)."""
    return replace(m, vehicles=tuple(replace(v, model="point", hull=None, max_speed=4.0,
                                             max_accel=3.0) for v in m.vehicles))


def shape_at(sch, s: float) -> str:
    return next(g.formation for g in sch.segments if g.s_start <= s <= g.s_end)


def corner_s(sch) -> list[float]:
    """Polyline arc length [m] of every interior route point."""
    r = np.asarray(sch.route, float)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(r, axis=0).T))])
    return [float(x) for x in s[1:-1]]


def test_vessel_corners_the_triangle_cannot_turn_are_flown_in_single_file(otter_report,
                                                                          otter_mission):
    """paper_x2's corners get 22.6, 5.3, 1.9 and 6.0 m radii. The Otter triangle needs
    22.6 m at 2.058 m/s (executor/vehicles/model.py ``corner_radius_m`` x 1.25), so the last
    three are flown in single file, and the segment's reason names the tightest corner. The
    point fleet on the same map turns corners 2 and 3 in the reference shape."""
    from planner.api import plan_report

    sch = otter_report.schedule
    radii = [c[0] for c in sch.corners]
    assert radii == pytest.approx([22.6096, 5.3365, 1.8818, 6.0274], abs=1e-3)
    s_c = corner_s(sch)
    assert [shape_at(sch, s) for s in s_c[1:]] == ["single-file"] * 3
    offs = {g.formation: g.offsets for g in sch.segments}
    assert all(y == 0.0 for _, y in offs["single-file"].values())
    reasons = [g.reason for g in sch.segments if "corner radius" in (g.reason or "")]
    assert len(reasons) == 1
    assert "corner radius 1.9 m" in reasons[0]
    assert "the vessels turn reference on 22.6 m" in reasons[0]
    pts = plan_report(otter_mission.map, point_fleet(otter_mission)).schedule
    assert [shape_at(pts, s) for s in corner_s(pts)[1:3]] == ["reference", "reference"]


def test_vessel_transitions_follow_the_turning_radius(otter_report, otter_mission):
    """The transition is the shortest in which a 6 m lateral move (triangle to single file),
    blended by a smoothstep over half of it, bends each slot's path no more than 1 / (1.25 R),
    R the Otter's turning radius at the reference speed: 41.8 m (points: 6 m). The shapes'
    spacing is the alert radius + 0.5 m + the hull length (5.5 m)."""
    from executor.vehicles.model import corner_radius_m, model_of, transition_length_m

    sch = otter_report.schedule
    models = [model_of(v) for v in otter_mission.vehicles]
    R = corner_radius_m(models, 2.058, 0.0, 1.0)
    T = transition_length_m(models, 2.058, 6.0, 1.25)
    assert 6.0 * 6.0 / (0.5 * T) ** 2 == pytest.approx(1.0 / (1.25 * R), rel=1e-9)
    assert sch.transition_m == pytest.approx(round(T, 1), abs=1e-9)
    assert sch.transition_m == pytest.approx(41.8, abs=0.05)
    offs = {g.formation: g.offsets for g in sch.segments}
    xs = sorted(x for x, _ in offs["single-file"].values())
    assert np.diff(xs) == pytest.approx([5.5, 5.5], abs=1e-9)
    assert transition_length_m([], 2.058, 6.0, 1.25) == 0.0


def test_vessel_closed_loop_flies_the_executors_vessel_step(otter_report, otter_mission,
                                                            tmp_path):
    """Level 1's closed loop (planner/closed_loop.py) flies the vessel rows with the
    executor's compiled vessel step: over the first 60 s of the paper mission on Otters it
    is within 1 mm of formca execute (PyBullet, Level 2 off; measured 0.09 mm, the log's
    4-decimal rounding), and the schedule's closed-loop clearance is that of the vessels,
    not of point masses (measured 0.17 m, against 0.96 m for the nominal motion)."""
    from executor import runtime
    from executor.sim.outputs import read_trajectory
    from planner.closed_loop import fly_mission

    sch = otter_report.schedule
    m = replace(otter_mission, duration_s=60.0)
    runtime.run(m, sch, out_dir=tmp_path / "run", plots=False, level2="off")
    tr = read_trajectory(tmp_path / "run" / "trajectory.csv")
    cl = fly_mission(m, sch)
    veh = tr["kind"] == "vehicle"
    k = np.rint(tr["t"][veh] * 60.0).astype(int)
    i = np.searchsorted(np.asarray(m.ids), tr["id"][veh].astype(int))
    ok = k < len(cl.t)
    d = np.hypot(cl.p[k[ok], i[ok], 0] - tr["x"][veh][ok], cl.p[k[ok], i[ok], 1] - tr["y"][veh][ok])
    assert ok.sum() > 3000
    assert d.max() < 1e-3
    val = sch.validation
    assert val.closed_loop_min_clearance_m < val.min_clearance_m - 0.5
    assert val.closed_loop_min_clearance_m >= 0.0
    assert not math.isnan(val.closed_loop_min_clearance_m)


def test_the_cascade_bound_along_the_paper_mission(otter_report, otter_mission):
    """The certificates are the outer loop's (p'' = u). Along the paper mission's closed loop
    the Otters' acceleration departs from the command by d, and the error that departure
    causes is bounded by the outer loop's certified disturbance gain:
    ||e - e_point||_2 <= gamma ||d||_2 (measured: |d| up to 1.61 m/s^2, RMS 0.61; share
    13.25 against 1.013 x 18.79 = 19.04; no command saturated). For point masses d is 0 to
    rounding, and so is the share."""
    from planner.closed_loop import cascade_bound

    cb = cascade_bound(otter_mission, otter_report.schedule)
    assert cb.gamma == pytest.approx(1.0132, rel=1e-3)
    assert cb.saturated_fraction == 0.0
    assert 1.0 < cb.d_max < 2.0 and 0.3 < cb.d_rms < 0.8
    assert cb.holds and cb.share_l2 < 0.8 * cb.bound_l2
    assert cb.share_l2 > 0.5 * cb.bound_l2          # the bound is not vacuous (0.70)
    pts = point_fleet(otter_mission)
    cp = cascade_bound(pts, otter_report.schedule)
    assert cp.d_max < 1e-9 and cp.share_l2 < 1e-9


def test_level1_refuses_a_vessel_schedule_whose_closed_loop_enters_a_danger_area(otter_mission):
    """The same mission with two vessels moored off their slots (assembly first, so the
    vessels reach the canal at other times): the vessels' closed loop comes within the
    danger radius plus the closed-loop margin in the canal, already in single file, and
    Level 1 says so and where, instead of passing a schedule the vessels would not keep."""
    from formats.errors import PlanningError
    from planner.api import plan_report

    vs = list(otter_mission.vehicles)
    vs[0] = replace(vs[0], start=(4.0, 20.0))
    vs[2] = replace(vs[2], start=(20.0, 4.0))
    m = replace(otter_mission, vehicles=tuple(vs), duration_s=360.0)
    with pytest.raises(PlanningError) as exc:
        plan_report(m.map, m)
    msg = str(exc.value)
    assert "(closed loop, t = " in msg and "even in single-file" in msg
    assert "the restore at s = 413.7 m cannot move later" in msg
    s_fail = float(msg.split("passes s = ")[1].split(" m")[0])
    assert 350.0 < s_fail < 385.0                   # the canal: s = 354-371 m for the RV
