"""Level 1 on maps nobody tuned it on: generated harbour-like corridor maps (walls pierced by
3.5-10 m gaps, some tilted so the route turns through them, islands, a goal in a narrow
mouth, 3-8 vehicles packed on a 3 m grid in a corner; tests/planner/corridors.py).

The property: ``plan`` succeeds on every map that a single vehicle can pass with the route
clearance (judged independently on a raster of the map, not by the planner) and where a
single file fits at both ends, and executing the plan in PyBullet has no danger-area entry,
reaches the goal, and keeps the closed-loop clearance the plan promised (within 0.05 m). A
bounded set of seeds runs here; bench/plan_corridors.py runs 200 and more
(docs/validation.md)."""

from __future__ import annotations

import numpy as np
import pytest

from executor.runtime import run
from executor.sim.outputs import read_trajectory
from formats.mission import load_mission
from planner.api import plan_report, route_clearance_m
from planner.scheduling import CLOSED_LOOP_MARGIN_M, TRACKING_MARGIN_M
from tests.planner.corridors import generate, passable, single_file_fits_at_ends

pytestmark = pytest.mark.scenario

#: Seeds covering 3-8 vehicles, tilted walls, 3.5-4 m gaps and the cases that needed a
#: sequenced assembly or a narrower shape at a corner (bench/plan_corridors.py lists all).
SEEDS = (3, 5, 8, 23, 28, 74)

#: Executed vs planned closed-loop clearance [m]: the issue's "about 0.05 m"; measured
#: agreement is < 1e-3 m (the numpy model against PyBullet).
AGREEMENT_M = 0.05


def executed_clearance(out, mission) -> float:
    """Smallest clearance beyond the danger radius [m] that the run kept from the obstacles
    (every control step: summary.json's vehicle-obstacle gap + the body radius) and from the
    map bounds (trajectory.csv, 20 Hz)."""
    import json

    summ = json.loads((out / "summary.json").read_text())
    v = mission.vehicles[0]
    best = summ["min_vehicle_obstacle_gap_m"] + v.radius - v.danger_radius
    tr = read_trajectory(out / "trajectory.csv")
    veh = tr["kind"] == "vehicle"
    x0, y0, x1, y1 = mission.map.bounds
    x, y = tr["x"][veh], tr["y"][veh]
    bounds = float(np.minimum.reduce([x - x0, x1 - x, y - y0, y1 - y]).min()) - v.danger_radius
    return min(best, bounds)


@pytest.mark.parametrize("seed", SEEDS)
def test_corridor_map_plans_and_flies_safely(seed, tmp_path):
    case = generate(seed)
    _, ms_path = case.write(tmp_path)
    mission = load_mission(ms_path)
    clr = route_clearance_m(mission)
    ok, widest = passable(mission.map, clr)
    assert ok and widest >= clr                     # in the property's scope
    rep = plan_report(mission.map, mission)
    sch = rep.schedule
    rd = max(v.danger_radius for v in mission.vehicles)
    assert single_file_fits_at_ends(mission.map, np.asarray(sch.route), case.n_vehicles, rd,
                                    TRACKING_MARGIN_M)
    v = sch.validation
    assert v.collision_free and v.min_clearance_m >= 0.0
    assert v.closed_loop_min_clearance_m is not None
    assert v.closed_loop_min_clearance_m >= CLOSED_LOOP_MARGIN_M - 1e-4
    out = tmp_path / "run"
    s = run(mission, sch, out_dir=out, plots=False)
    assert s.completed and s.goal_reached
    assert s.danger_violations == 0 and s.collisions == 0
    assert abs(executed_clearance(out, mission) - v.closed_loop_min_clearance_m) <= AGREEMENT_M
