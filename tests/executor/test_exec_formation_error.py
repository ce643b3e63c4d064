"""The logged formation error (docs/formats.md, trajectory.csv): the nominal geometry moved to
the RV's actual position, recomputed from trajectory.csv and the plan; it does not depend on
the RV's course, so an RV that stops off course leaves its far followers' errors near zero."""

from __future__ import annotations

import numpy as np
import pytest

from executor.level2.policy import PolicyOutput
from executor.level2.reactions import Reactions
from executor.runtime import RuntimeConfig, run
from executor.sim.outputs import read_trajectory
from formats.maps import Map
from formats.mission import Formation, Mission, VehicleSpec
from formats.schedule import Schedule, Segment, Validation
from planner.nominal import build_plan, reference_profile

ROUTE_M = 40.0
SPEED = 2.058
#: followers 60 m behind the RV: a 0.02 rad frame error reads as 1.2 m there
REF = {1: (0.0, 0.0), 2: (-60.0, 0.0), 3: (-60.0, 10.0)}
#: the RV's skewed final approach: it reaches the goal along a line 0.02 rad off the path
SKEW = 0.02
SKEW_FROM_M = 20.0


def _mission() -> tuple[Mission, Schedule]:
    mp = Map("open-heading", (-80.0, -30.0, 60.0, 30.0), (0.0, 0.0), (ROUTE_M, 0.0))
    mission = Mission(name="heading_frame", map=mp,
                      vehicles=tuple(VehicleSpec(id=i, comm_range=100.0) for i in REF),
                      formation=Formation(REF, ((1, 2), (1, 3)), 1), duration_s=40.0, seed=0,
                      reference_speed=SPEED)
    sch = Schedule("open-heading", "", ((0.0, 0.0), (ROUTE_M, 0.0)), ROUTE_M,
                   (Segment(0.0, ROUTE_M, "reference", REF),), Validation(True, 0.0))
    return mission, sch


class SkewedApproach:
    """An avoidance policy that pulls the RV (row 0) onto a line 0.02 rad off the route over
    the last 20 m, ending at the goal: the RV stops with course ~0.02 rad while the
    followers, coupled to the RV in the plan's frame, sit on their slots."""

    name = "skewed"
    uses_velocities = False
    mixes_feed_forward = False

    def react(self, fleet, objects) -> PolicyOutput:
        sig, sd, _, _ = reference_profile(ROUTE_M, SPEED, RuntimeConfig().ease_s, np.array([fleet.t]))
        x, vx = float(sig[0]), float(sd[0])
        y, vy = (-SKEW * (ROUTE_M - x), SKEW * vx) if x > ROUTE_M - SKEW_FROM_M else (
            -SKEW * SKEW_FROM_M, 0.0)
        one = np.zeros((1, 2))
        r = Reactions(np.array([0]), np.array([0]), np.array([[x, y]]), one.copy(),
                      np.array([20.0]), np.array([True]), np.array([[vx, vy]]), np.zeros(1),
                      np.zeros(1, bool), np.zeros(1), np.zeros(1))
        return PolicyOutput(r, coupled=np.full(len(objects.ids), -1))

    def filter(self, fleet, objects, u):
        return None


def _recomputed_errors(tr: dict, mission: Mission, sch: Schedule) -> tuple[np.ndarray, np.ndarray]:
    """(logged, recomputed) errors of vehicles 2 and 3 from trajectory.csv, (T, 2) [m]:
    |(p_i - p_rv) - (slot_i - slot_rv)| with the plan's slots at that step."""
    cfg = RuntimeConfig()
    dtc = round(cfg.physics_hz / cfg.control_hz) / cfg.physics_hz
    ids = mission.ids
    plan = build_plan(sch, ids, 0, SPEED, dtc, mission.duration_s, cfg.ease_s,
                      max_accel=np.array([v.max_accel for v in mission.vehicles]),
                      max_speed=np.array([v.max_speed for v in mission.vehicles]))
    veh = tr["kind"] == "vehicle"
    ts = np.unique(tr["t"][veh])
    logged, mine = [], []
    for t in ts:
        rows = {int(i): r for r, i in zip(np.flatnonzero(veh & (tr["t"] == t)),
                                          tr["id"][veh & (tr["t"] == t)])}
        k = int(round(t / dtc))
        r1 = rows[1]
        p1 = np.array([tr["x"][r1], tr["y"][r1]])
        e_log, e_me = [], []
        for vid in (2, 3):
            rr = rows[vid]
            want = p1 + plan.slot[k, ids.index(vid)] - plan.slot[k, 0]
            e_me.append(float(np.hypot(tr["x"][rr] - want[0], tr["y"][rr] - want[1])))
            e_log.append(float(tr["formation_error"][rr]))
        logged.append(e_log)
        mine.append(e_me)
    return np.array(logged), np.array(mine)


@pytest.fixture(scope="module")
def skewed_run(tmp_path_factory):
    mission, sch = _mission()
    out = tmp_path_factory.mktemp("heading_skew")
    s = run(mission, sch, out_dir=out, plots=False, policy=SkewedApproach())
    return mission, sch, s, read_trajectory(out / "trajectory.csv")


def test_rv_stopping_off_course_keeps_the_error_near_zero(skewed_run):
    mission, sch, s, tr = skewed_run
    rv = (tr["id"] == 1) & (tr["kind"] == "vehicle")
    # the RV's held course at the end is off the path heading 0 by about the skew
    # (0.02 rad; 0.030 measured): between 0.01 and 0.05 rad
    assert 0.01 < tr["heading"][rv][-1] < 0.05
    # every vehicle on its slot: settled below settle_tol_m (0.05 m) -> goal reached early
    assert s.completed and s.goal_reached
    assert s.sim_time_s < mission.duration_s - 5.0
    assert s.final_formation_error_m < RuntimeConfig().settle_tol_m
    # a frame turned with the RV's course would read 60 m x 0.02 rad ~ 1.2 m there
    logged, _ = _recomputed_errors(tr, mission, sch)
    assert logged[-1].max() < RuntimeConfig().settle_tol_m


def test_logged_error_is_the_translated_nominal_geometry(skewed_run):
    # docs/formats.md formula recomputed from trajectory.csv (4-decimal positions: 1e-4 m)
    mission, sch, _, tr = skewed_run
    logged, mine = _recomputed_errors(tr, mission, sch)
    np.testing.assert_allclose(logged, mine, atol=2e-4)


def test_level2_on_and_off_write_the_same_trajectory(tmp_path):
    # level2="on" (no UOs, no reactions at 10 m spacing) runs the Level 2 stage every step,
    # "off" a static topology: the same control step, the same bytes
    mission, sch = _mission()
    tr = {}
    for mode in ("off", "on"):
        run(mission, sch, out_dir=tmp_path / mode, plots=False, level2=mode)
        tr[mode] = read_trajectory(tmp_path / mode / "trajectory.csv")
        logged, mine = _recomputed_errors(tr[mode], mission, sch)
        np.testing.assert_allclose(logged, mine, atol=2e-4)
    assert (tmp_path / "off" / "trajectory.csv").read_bytes() == \
        (tmp_path / "on" / "trajectory.csv").read_bytes()
