"""Level 2's map handling through Level 1's formation changes: with Level 2 on and no UO, the
predictive policy's side-steps and the last-resort evasion treat the map as static objects
(docs/design.md, "The map in Level 2"); while the fleet squeezes through gaps, merges into a
single file and expands again, they must not push a vehicle into a danger area nor break
the schedule. Real OMPL, FCL and PyBullet (executor.runtime.run, level2="on")."""

from __future__ import annotations

from pathlib import Path

import pytest

from executor.runtime import run
from executor.sim.outputs import read_events
from formats.mission import load_mission
from planner.api import plan
from tests.planner.corridors import generate

pytestmark = pytest.mark.scenario

ROOT = Path(__file__).resolve().parents[2]


def _switches(sch) -> list[str]:
    return [g.formation for g in sch.segments[1:]]


@pytest.mark.parametrize("case", ["paper", "corridor:23", "corridor:74"])
def test_level2_map_handling_holds_through_formation_changes(case, tmp_path):
    if case == "paper":
        mission = load_mission(ROOT / "missions" / "paper.yaml")
        mission = type(mission)(**{**mission.__dict__, "avoidance": "predictive"})
    else:
        _, ms = generate(int(case.split(":")[1])).write(tmp_path / "case")
        mission = load_mission(ms)
    sch = plan(mission.map, mission)
    assert len(sch.segments) >= 2                  # at least one formation change
    out = tmp_path / "on"
    s = run(mission, sch, out_dir=out, plots=False, level2="on")
    assert s.details["level2"] == "on"
    assert s.completed and s.goal_reached
    assert s.danger_violations == 0 and s.collisions == 0
    assert s.details["evasions"] == 0
    events = read_events(out / "events.jsonl")
    # every scheduled switch happened, in order
    assert [e["to"] for e in events if e["type"] == "formation_switch"] == _switches(sch)
    assert not [e for e in events if e["type"] == "danger_violation"]
