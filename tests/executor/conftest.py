"""Shared executor fixtures: each mission is planned and executed once per test session
(real OMPL / FCL / PyBullet) and several tests read its output files."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"


def schedule_for(mission):
    """The Level 1 schedule of ``mission`` from planner.api.plan (the production path).

    While the planner's route module is missing, maps whose waypoints are a valid route
    (paper, canal) fall back to the schedule builder on the straight waypoint route."""
    from executor.runtime import plan_schedule

    try:
        return plan_schedule(mission, mission.seed)
    except ModuleNotFoundError:
        import numpy as np

        from formats.errors import PlanningError
        from planner.scheduling import analytic_clearance, build_schedule

        wp = np.asarray(mission.map.waypoints, float)
        pts = np.linspace(wp[:-1], wp[1:], 200).reshape(-1, 2)
        if mission.map.obstacles and mission.map.distance(pts).min() < mission.max_danger_radius:
            pytest.skip("planner.api cannot plan yet (route module missing)")
        try:
            return build_schedule(mission.map, mission, wp, analytic_clearance(mission.map)).schedule
        except PlanningError as exc:  # pragma: no cover
            pytest.skip(f"no straight-route schedule: {exc}")


class Run:
    """A finished run: its mission, schedule, summary and output directory."""

    def __init__(self, name: str, out: Path, **kw) -> None:  # name: file under missions/
        from executor.runtime import run
        from executor.sim.outputs import read_events, read_trajectory
        from formats.mission import load_mission

        path = Path(name) if Path(name).is_absolute() else MISSIONS / f"{name}.yaml"
        self.mission = load_mission(path)
        self.schedule = schedule_for(self.mission)
        self.out = out
        self.summary = run(self.mission, self.schedule, out_dir=out, **kw)
        self.traj = read_trajectory(out / "trajectory.csv")
        self.events = read_events(out / "events.jsonl")


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory) -> Run:
    return Run("paper", tmp_path_factory.mktemp("paper"), plots=True)


@pytest.fixture(scope="session")
def canal_run(tmp_path_factory) -> Run:
    return Run("canal", tmp_path_factory.mktemp("canal"), plots=False)


@pytest.fixture(scope="session")
def maze5_run(tmp_path_factory) -> Run:
    return Run("maze5", tmp_path_factory.mktemp("maze5"), plots=False)


#: A head-on UO on open water, 100 m straight route (our own copy, so other suites' edits
#: of missions/scenarios cannot move it).
UO_MISSION = """
name: exec_uo_head_on
map: {map}
duration_s: 30
seed: 0
reference_speed: 2.058
vehicles: [{{id: 1}}, {{id: 2}}, {{id: 3}}]
formation:
  reference: {{1: [-3, 3], 2: [0, 0], 3: [-3, -3]}}
  topology: ["1<->2", "2<->3", "1<->3"]
  reference_vehicle: 2
uos:
  - {{id: 101, t_spawn: 0, position: [60, 0], velocity: [-1.5, 0], radius: 0.5}}
"""


@pytest.fixture(scope="session")
def uo_run(tmp_path_factory) -> Run:
    d = tmp_path_factory.mktemp("uo")
    f = d / "exec_uo_head_on.yaml"
    (d / "open.yaml").write_text("name: open\nbounds: [-20, -40, 140, 40]\nstart: [0, 0]\n"
                                 "goal: [100, 0]\nobstacles: []\n")
    f.write_text(UO_MISSION.format(map="open.yaml"))
    return Run(str(f), d / "out", plots=False)
