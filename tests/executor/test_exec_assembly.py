"""Missions whose formation does not fit at the start or the goal, and vehicles that start
off their slots: the fleet assembles into the schedule's first shape while the reference point
waits (in straight lines together where they do not conflict, else sequenced or with short
detours: planner/assembly.py), then flies the schedule, with no danger-area entry (real OMPL /
FCL / PyBullet; entries recounted from trajectory.csv). Starts closer than the assembly's
separation are refused, naming both vehicles."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from executor.sim.safety import recount
from formats.mission import load_mission
from planner.nominal import Starts, build_plan, vehicle_starts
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
    starts = Starts(slots, np.full(5, 0.3), np.full(5, 0.8), m.map, tuple(ids))
    same = build_plan(sch, ids, 2, m.reference_speed, 1 / 60, 30.0, 2.0, starts=starts, **kw)
    assert same.t_assembled == 0.0
    assert np.array_equal(same.slot, plain.slot) and np.array_equal(same.a_ff, plain.a_ff)


def _swapped_corner5():
    """corner5 with vehicles 2 and 4 starting on each other's side: their straight assembly
    paths cross."""
    m = load_mission(MISSIONS / "corner5.yaml")
    vs = list(m.vehicles)
    vs[1], vs[3] = replace(vs[1], start=vs[3].start), replace(vs[3], start=vs[1].start)
    return m, replace(m, vehicles=tuple(vs))


def test_crossing_starts_are_sequenced_without_entries(tmp_path):
    # all at once on straight lines, vehicles 2 and 4 would cross: the assembly sequences
    # them (one waits, or takes a short detour) and the run has no danger-area entry
    m, crossed = _swapped_corner5()
    from executor.runtime import nominal_plan, run
    from planner.assembly import assembly_conflict, plan_assembly, simultaneous_plan

    ids = m.ids
    plan0 = nominal_plan(crossed, schedule_for(m), 30.0, assemble=False)
    slots = plan0.ref_p[0] + plan0.slot[0]
    st = vehicle_starts(crossed, ids)
    straight = simultaneous_plan(st.positions, slots, np.full(5, 3.0), np.full(5, 4.0))
    assert assembly_conflict(straight, st.radius, st.danger, m.map, ids) is not None
    asm = plan_assembly(st.positions, slots, st.radius, st.danger, np.full(5, 3.0),
                        np.full(5, 4.0), m.map, ids)
    assert asm.method == "sequenced"
    s = run(crossed, schedule_for(m), out_dir=tmp_path / "out", plots=False)
    assert s.danger_violations == 0 and s.collisions == 0 and s.completed and s.goal_reached
    assert s.details["assembly_s"] == pytest.approx(asm.t_end, abs=1e-9)


def test_packed_grid_of_eight_assembles_without_entries(tmp_path):
    # 8 vehicles on a 3 m grid in a corner (a quay) whose straight lines to their slots
    # cross; they assemble with no danger entry in PyBullet, recounted from trajectory.csv
    from tests.planner.corridors import generate

    case = next(c for c in map(generate, range(60)) if c.n_vehicles == 8)
    _, ms_path = case.write(tmp_path / "case")
    mission = load_mission(ms_path)
    from executor.runtime import nominal_plan
    from planner.api import plan
    from planner.assembly import assembly_conflict, simultaneous_plan

    sch = plan(mission.map, mission)
    ids = mission.ids
    st = vehicle_starts(mission, ids)
    p0 = nominal_plan(mission, sch, 30.0, assemble=False)
    straight = simultaneous_plan(st.positions, p0.ref_p[0] + p0.slot[0], np.full(8, 3.0),
                                 np.full(8, 4.0))
    assert assembly_conflict(straight, st.radius, st.danger, mission.map, ids) is not None
    from executor.runtime import run

    s = run(mission, sch, out_dir=tmp_path / "out", plots=False, duration_s=40.0)
    assert s.details["assembly_s"] > 0
    from executor.sim.outputs import read_events, read_trajectory

    tr = read_trajectory(tmp_path / "out" / "trajectory.csv")
    mon = recount(tr["t"], tr["id"], np.column_stack([tr["x"], tr["y"]]),
                  {v.id: v.radius for v in mission.vehicles},
                  {v.id: v.danger_radius for v in mission.vehicles}, mission.map.obstacles)
    assert mon.count == 0 and s.danger_violations == 0 and s.collisions == 0
    assert not [e for e in read_events(tmp_path / "out" / "events.jsonl")
                if e["type"] == "danger_violation"]


def test_starts_too_close_are_refused_naming_both(tmp_path):
    # two starts 1.2 m apart, below the assembly's separation (danger 0.8 + radius 0.3 +
    # 0.25 m = 1.35 m): exit 1, one line naming both vehicles, nothing written
    ms = tmp_path / "close.yaml"
    text = (MISSIONS / "corner5.yaml").read_text()
    text = text.replace("{id: 2, start: [2.4, 4.6]}", "{id: 2, start: [2.2, 3.5]}", 1)
    ms.write_text(text.replace("../maps/corner.yaml", str(MISSIONS.parent / "maps" / "corner.yaml")))
    for cmd in (["plan", str(MISSIONS.parent / "maps" / "corner.yaml"), "--mission", str(ms), "-o",
                 str(tmp_path / "s.yaml")],
                ["execute", str(ms), "--out", str(tmp_path / "cli"), "--no-plots"]):
        out = subprocess.run([sys.executable, "-m", "formca", *cmd], capture_output=True, text=True)
        assert out.returncode == 1, out.stderr
        last = out.stderr.strip().splitlines()[-1]       # (execute says "planning ..." first)
        assert "Traceback" not in out.stderr and last.startswith(f"formca {cmd[0]}: error: ")
        assert "vehicles 1 and 2" in last and "move their starts" in last
    assert not (tmp_path / "s.yaml").exists()
    assert not (tmp_path / "cli" / "trajectory.csv").exists()
