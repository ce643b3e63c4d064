"""Missions whose formation does not fit at the start or the goal, and vehicles that start
off their slots: the fleet assembles into the schedule's first shape while the reference point
waits, then flies the schedule, with no danger-area entry (real OMPL / FCL / PyBullet; entries
recounted from trajectory.csv)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from executor.sim.safety import recount
from formats.errors import PlanningError
from formats.mission import load_mission
from planner.nominal import build_plan, vehicle_starts
from tests.executor.conftest import MISSIONS, Run, schedule_for

pytestmark = pytest.mark.scenario


def _recount(run):
    m = run.mission
    return recount(run.traj["t"], run.traj["id"], np.column_stack([run.traj["x"], run.traj["y"]]),
                   {v.id: v.radius for v in m.vehicles}, {v.id: v.danger_radius for v in m.vehicles},
                   m.map.obstacles)


@pytest.fixture(scope="module")
def corner_run(tmp_path_factory) -> Run:
    return Run("corner5", tmp_path_factory.mktemp("corner5"), plots=False)


def test_corner_start_assembles_and_flies_without_entries(corner_run):
    run = corner_run
    s = run.summary
    mon = _recount(run)
    assert mon.count == 0 and s.danger_violations == 0 and s.collisions == 0, mon.episodes[:3]
    assert s.completed and s.goal_reached
    assert s.final_formation_error_m < 0.1
    # the vehicles begin where the mission puts them (the first logged row, t = 0)
    t0 = run.traj["t"] == 0.0
    for v in run.mission.vehicles:
        if v.start is not None:
            row = np.flatnonzero(t0 & (run.traj["id"] == v.id))[0]
            assert np.hypot(run.traj["x"][row] - v.start[0], run.traj["y"][row] - v.start[1]) < 1e-3
    # the assembly takes a few seconds (quintic profile at <= 0.25 max_accel: 2.4 m -> ~3 s)
    t_asm = s.details["assembly_s"]
    assert 1.0 < t_asm < 10.0
    # at its end every vehicle is within 0.1 m of its slot of the first scheduled shape
    ids = run.mission.ids
    plan = build_plan(run.schedule, ids, ids.index(3), run.mission.reference_speed, 1 / 60,
                      run.mission.duration_s, 2.0, max_accel=np.full(5, 3.0),
                      max_speed=np.full(5, 4.0), starts=vehicle_starts(run.mission, ids))
    k = int(round(t_asm * 60))
    slots = plan.ref_p[k] + plan.slot[k]
    tl = run.traj["t"]
    tk = tl[np.argmin(np.abs(tl - t_asm))]
    for j, vid in enumerate(ids):
        row = np.flatnonzero((tl == tk) & (run.traj["id"] == vid))[0]
        assert np.hypot(run.traj["x"][row] - slots[j, 0], run.traj["y"][row] - slots[j, 1]) < 0.1
    # and the first shape is narrower than the arrow (lanes-3 between the quay walls)
    switches = [e for e in run.events if e["type"] == "formation_switch"]
    assert switches[0]["from"] != "reference" and switches[-1]["to"] == "reference"


def test_harbour_goal_single_file_without_entries(tmp_path):
    run = Run("harbour5", tmp_path, plots=False)
    s = run.summary
    assert _recount(run).count == 0 and s.danger_violations == 0 and s.collisions == 0
    assert s.completed and s.goal_reached
    assert s.details["assembly_s"] == 0.0           # no starts: no assembly
    assert [e["to"] for e in run.events if e["type"] == "formation_switch"] == ["single-file"]


def test_starts_on_the_slots_change_nothing():
    # explicit starts equal to the default slots: no assembly, the very same plan
    m = load_mission(MISSIONS / "corner5.yaml")
    sch = schedule_for(m)
    ids = m.ids
    kw = dict(max_accel=np.full(5, 3.0), max_speed=np.full(5, 4.0))
    plain = build_plan(sch, ids, 2, m.reference_speed, 1 / 60, 30.0, 2.0, **kw)
    slots = plain.ref_p[0] + plain.slot[0]
    same = build_plan(sch, ids, 2, m.reference_speed, 1 / 60, 30.0, 2.0, starts=slots, **kw)
    assert same.t_assembled == 0.0
    assert np.array_equal(same.slot, plain.slot) and np.array_equal(same.a_ff, plain.a_ff)


def test_crossing_starts_are_refused_before_any_output(tmp_path):
    # vehicles 2 and 4 start on each other's side: their straight assembly paths cross
    m = load_mission(MISSIONS / "corner5.yaml")
    vs = list(m.vehicles)
    vs[1], vs[3] = replace(vs[1], start=vs[3].start), replace(vs[3], start=vs[1].start)
    bad = replace(m, vehicles=tuple(vs))
    from executor.runtime import run

    with pytest.raises(PlanningError, match=r"vehicles \d and \d would come .* while assembling"):
        run(bad, schedule_for(m), out_dir=tmp_path / "out", plots=False)
    assert not (tmp_path / "out").exists()
    # the planner refuses it too, and the CLI says so in one line with exit code 1
    ms = tmp_path / "crossing.yaml"
    text = (MISSIONS / "corner5.yaml").read_text()
    text = text.replace("{id: 2, start: [2.4, 4.6]}", "{id: 2, start: [6.6, 4.6]}", 1)
    text = text.replace("{id: 4, start: [6.6, 4.6]}", "{id: 4, start: [2.4, 4.6]}", 1)
    ms.write_text(text.replace("../maps/corner.yaml", str(MISSIONS.parent / "maps" / "corner.yaml")))
    out = subprocess.run([sys.executable, "-m", "formca", "execute", str(ms), "--out",
                          str(tmp_path / "cli"), "--no-plots"], capture_output=True, text=True)
    assert out.returncode == 1
    assert "while assembling" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "cli" / "trajectory.csv").exists()
