"""Formations that do not fit at the route's ends: the schedule starts (or ends) in the
widest shape that fits there and expands to the reference as soon as there is room; exit 1
only when not even single file fits. Real OMPL and FCL (planner.api.plan)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from formats.errors import PlanningError
from formats.maps import Box, Circle, Map
from formats.mission import load_mission
from planner.api import plan_report
from planner.collision import CollisionWorld
from planner.scheduling import sweep_schedule
from planner.shapes import formation_width

ROOT = Path(__file__).resolve().parents[2]


def _width(seg, mission) -> float:
    ids = list(mission.ids)
    rd = np.array([mission.vehicle(i).danger_radius for i in ids])
    return formation_width(np.array([seg.offsets[i] for i in ids], float), rd)


def _fcl_sweep(sch, mission):
    """An FCL sweep of the written schedule at every control step: the executor's nominal
    motion and its closed loop."""
    return sweep_schedule(sch, mission, CollisionWorld(mission.map).clearance, closed_loop=True)


def test_corner_start_starts_narrower_and_expands():
    mission = load_mission(ROOT / "missions" / "corner5.yaml")
    rep = plan_report(mission.map, mission)
    sch = rep.schedule
    ref_w = _width(replace(sch.segments[0], offsets=mission.formation.reference), mission)
    first, last = sch.segments[0], sch.segments[-1]
    # the arrow (w_F 11.6 m) cannot start between the quay walls: the first shape is narrower
    assert first.formation != "reference"
    assert _width(first, mission) < ref_w - 1.0
    assert first.reason and "start" in first.reason
    # ... and the reference is restored once past the pier (the last segment)
    assert last.formation == "reference"
    assert last.s_start < 0.6 * sch.length_m
    assert sch.validation.collision_free
    sw = _fcl_sweep(sch, mission)
    # collision-free: every control step keeps the danger radius (FCL)
    assert sw.ok and sw.min_clearance_m >= 0.0
    assert sw.min_clearance_m == pytest.approx(sch.validation.min_clearance_m, abs=0.02)


@pytest.mark.parametrize("name", ["harbour5"])
def test_harbour_goal_ends_in_single_file(name):
    mission = load_mission(ROOT / "missions" / f"{name}.yaml")
    sch = plan_report(mission.map, mission).schedule
    assert sch.segments[0].formation == "reference"
    assert sch.segments[-1].formation == "single-file"
    assert sch.segments[-1].s_end == pytest.approx(sch.length_m, abs=1e-9)
    sw = _fcl_sweep(sch, mission)
    assert sw.ok and sw.min_clearance_m >= 0.0


def _channel_map(start_x: float) -> Map:
    """A 3 m channel from x = 50 to the map's east bound (x = 80); the route runs west."""
    return Map(name="channel", bounds=(0.0, 0.0, 80.0, 40.0), start=(start_x, 20.0),
               goal=(10.0, 20.0),
               obstacles=(Box((65.0, 13.5), (30.0, 10.0)), Box((65.0, 26.5), (30.0, 10.0))))


def test_start_inside_a_channel_starts_in_single_file():
    # 16 m of channel behind the start: single file (8 m long) fits there
    base = load_mission(ROOT / "missions" / "harbour5.yaml")
    mission = replace(base, map=_channel_map(62.0))
    sch = plan_report(mission.map, mission).schedule
    assert sch.segments[0].formation == "single-file"
    assert sch.segments[-1].formation == "reference"
    assert _fcl_sweep(sch, mission).ok


def test_nothing_fits_at_the_start_is_exit_1_naming_the_last_shape(tmp_path):
    # 3 m behind the start the channel ends at the map bound: even single file (8 m) sticks out
    base = load_mission(ROOT / "missions" / "harbour5.yaml")
    mission = replace(base, map=_channel_map(77.0))
    with pytest.raises(PlanningError) as ei:
        plan_report(mission.map, mission)
    msg = str(ei.value)
    assert "no formation shape fits at the start" in msg
    assert "single-file" in msg and "vehicle" in msg and "(8" in msg   # the last shape, where
    # and from the command line: one line, exit 1
    mp = tmp_path / "channel.yaml"
    mp.write_text("name: channel\nbounds: [0, 0, 80, 40]\nstart: [77, 20]\ngoal: [10, 20]\n"
                  "obstacles:\n  - box: {center: [65, 13.5], size: [30, 10]}\n"
                  "  - box: {center: [65, 26.5], size: [30, 10]}\n")
    ms = tmp_path / "m.yaml"
    ms.write_text((ROOT / "missions" / "harbour5.yaml").read_text().replace(
        "../maps/harbour.yaml", "channel.yaml"))
    out = subprocess.run([sys.executable, "-m", "formca", "plan", str(mp), "--mission", str(ms),
                          "-o", str(tmp_path / "s.yaml")], capture_output=True, text=True)
    assert out.returncode == 1
    assert out.stderr.count("\n") == 1 and "no formation shape fits at the start" in out.stderr
    assert not (tmp_path / "s.yaml").exists()


def test_via_point_between_islands():
    # a via point in a 10.6 m gap between two islands: the arrow (w_F 11.6 m) squeezes
    # laterally there (lateral-2.0: 9.6 m + 2 x 0.25 m margin) and is restored after
    base = load_mission(ROOT / "missions" / "harbour5.yaml")
    mp = Map(name="via", bounds=(0.0, -20.0, 100.0, 20.0), start=(8.0, 0.0), goal=(95.0, 0.0),
             via=((50.0, 0.0),),
             obstacles=(Circle((50.0, 8.3), 3.0), Circle((50.0, -8.3), 3.0)))
    mission = replace(base, map=mp)
    sch = plan_report(mp, mission).schedule
    narrow = [g for g in sch.segments if g.formation != "reference"]
    assert [g.formation for g in narrow] == ["lateral-2.0"]
    assert narrow[0].s_start < 42.0 - 3.0 and narrow[0].s_end > 42.0 + 3.0   # via at s = 42
    assert sch.segments[0].formation == sch.segments[-1].formation == "reference"
    assert _fcl_sweep(sch, mission).ok
