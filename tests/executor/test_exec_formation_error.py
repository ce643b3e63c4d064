"""Formation error while the RV is slow: the frame is the nominal plan's heading, not the
RV's held course (docs/formats.md formation error; executor/runtime.py module doc)."""

from __future__ import annotations

import math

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


def _recomputed_errors(tr: dict, mission: Mission, sch: Schedule, use_plan_heading: bool
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(logged, recomputed) errors of vehicles 2 and 3 from trajectory.csv, (T, 2) [m]."""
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
        slow = tr["speed"][r1] < cfg.heading_hold_frac * SPEED
        h = plan.heading[k] if (slow and use_plan_heading) else tr["heading"][r1]
        c, s = math.cos(h), math.sin(h)
        e_log, e_me = [], []
        for vid in (2, 3):
            rr = rows[vid]
            rel = plan.rel[k, ids.index(vid)] - plan.rel[k, 0]
            want = p1 + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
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
    # the held course would have read 60 m x 0.02 rad ~ 1.2 m (> 0.8 m) at the far followers
    _, held = _recomputed_errors(tr, mission, sch, use_plan_heading=False)
    assert held[-1].max() > 0.8


def test_logged_error_uses_the_plan_heading_while_the_rv_is_slow(skewed_run):
    # docs/formats.md formula recomputed from trajectory.csv (4-decimal positions and course:
    # 5e-5 rad x 61 m -> 5e-3 m)
    mission, sch, _, tr = skewed_run
    logged, mine = _recomputed_errors(tr, mission, sch, use_plan_heading=True)
    np.testing.assert_allclose(logged, mine, atol=5e-3)


def test_level2_on_and_off_write_the_same_trajectory(tmp_path):
    # level2="on" (no UOs, no reactions at 10 m spacing) runs the Level 2 stage every step,
    # "off" a static topology: the same control step, the same bytes
    mission, sch = _mission()
    tr = {}
    for mode in ("off", "on"):
        run(mission, sch, out_dir=tmp_path / mode, plots=False, level2=mode)
        tr[mode] = read_trajectory(tmp_path / mode / "trajectory.csv")
        logged, mine = _recomputed_errors(tr[mode], mission, sch, use_plan_heading=True)
        np.testing.assert_allclose(logged, mine, atol=5e-3)
    assert (tmp_path / "off" / "trajectory.csv").read_bytes() == \
        (tmp_path / "on" / "trajectory.csv").read_bytes()
