"""Otter vessels through the production runtime: both simulators fly the same manoeuvre,
trajectory.csv records the hull's heading beside the course, the summary reports sway and
yaw rate, PyBullet's hull box is placed at the model's pose, and the inner loop's tracking
error along the paper mission is measured (docs/validation.md, "The vessel model")."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from executor import runtime
from executor.sim.outputs import read_trajectory
from formats.hull import builtin_hull
from formats.maps import Map
from formats.mission import Formation, Mission, VehicleSpec, load_mission
from formats.schedule import Schedule, Segment, Validation
from tests.harness import RecordingSimulator

ROOT = Path(__file__).resolve().parents[2]
HULL = builtin_hull("otter")


def otter(vid: int, **kw) -> VehicleSpec:
    r = HULL.circumscribed_radius_m
    return VehicleSpec(id=vid, radius=r, danger_radius=1.6, alert_radius=3.0,
                       max_speed=HULL.max_speed_mps, max_accel=HULL.max_accel_mps2,
                       mass_kg=HULL.mass_kg, model="otter", hull=HULL, **kw)


def line_mission(n: int = 2, length: float = 80.0, duration: float = 30.0, **kw):
    """n Otters abreast (6 m) on a straight 80 m route from (0, 0) east."""
    ids = list(range(1, n + 1))
    ref = {i: (0.0, -6.0 * k) for k, i in enumerate(ids)}
    mp = Map("line", (-40.0, -60.0, length + 40.0, 40.0), (0.0, 0.0), (length, 0.0))
    m = Mission(name="line", map=mp, vehicles=tuple(otter(i) for i in ids),
                formation=Formation(ref, tuple((1, i) for i in ids if i != 1), 1),
                duration_s=duration, avoidance="none", **kw)
    sch = Schedule("line", "", ((0.0, 0.0), (length, 0.0)), length,
                   (Segment(0.0, length, "reference", ref),), Validation(True, 0.0))
    return m, sch


def test_pybullet_and_numpy_simulators_fly_the_same_vessels(tmp_path):
    """The same two-vessel run (a start offset from the slots: the vessels turn in, then
    follow the line) in PyBullet and in the numpy simulator: both place the bodies at the
    model's poses, so the states agree to 1e-9 m and 1e-9 m/s at every control step."""
    from executor.sim.simulator import DoubleIntegrator
    from executor.sim.world import World

    m, sch = line_mission()
    m = replace(m, vehicles=(m.vehicles[0], replace(m.vehicles[1], start=(-4.0, -10.0))))
    rec = {}

    def factory(kind):
        def make(obstacles, physics_hz):
            sim = (DoubleIntegrator(obstacles, physics_hz=physics_hz) if kind == "di"
                   else World(obstacles, physics_hz=physics_hz))
            rec[kind] = RecordingSimulator(sim, 2)
            return rec[kind]
        return make

    sa = runtime.run(m, sch, out_dir=tmp_path / "di", plots=False, level2="off",
                     simulator=factory("di"))
    sb = runtime.run(m, sch, out_dir=tmp_path / "pb", plots=False, level2="off",
                     simulator=factory("pb"))
    a, b = np.array(rec["di"].states), np.array(rec["pb"].states)
    assert a.shape == b.shape and a.shape[0] >= 30 * 60
    assert np.abs(a[:, :, 0:2] - b[:, :, 0:2]).max() < 1e-9
    assert np.abs(a[:, :, 3:5] - b[:, :, 3:5]).max() < 1e-9
    assert sa.collisions == sb.collisions == 0
    # the offset vessel did manoeuvre: it turned by more than 20 degrees
    ta = read_trajectory(tmp_path / "di" / "trajectory.csv")
    yaw2 = ta["yaw"][ta["id"] == 2]
    assert np.abs(yaw2).max() > math.radians(20)


def test_trajectory_records_yaw_and_the_summary_sway_and_yaw_rate(tmp_path):
    """trajectory.csv's yaw is the hull heading: equal to the course on a straight run in
    calm water, different from it in a cross current (the hull crabs); the summary reports
    the largest sway speed and yaw rate: none in calm water, some in the current."""
    from formats.environment import Current, Environment

    m, sch = line_mission(n=1, duration=25.0)
    calm = runtime.run(m, sch, out_dir=tmp_path / "calm", plots=False, level2="off")
    tc = read_trajectory(tmp_path / "calm" / "trajectory.csv")
    late = tc["t"] > 5.0
    assert np.abs(tc["yaw"][late] - tc["heading"][late]).max() < 0.01
    # straight in calm water with equal thrust: no sway, no yaw at all
    assert calm.details["max_yaw_rate_rps"] == 0.0 and calm.details["max_sway_speed_mps"] == 0.0
    assert calm.details["vehicle_models"] == ["otter"]
    wet = replace(m, environment=Environment(current=Current(velocity=(0.0, 0.5))))
    s = runtime.run(wet, sch, out_dir=tmp_path / "wet", plots=False, level2="off")
    tw = read_trajectory(tmp_path / "wet" / "trajectory.csv")
    late = tw["t"] > 15.0
    crab = np.abs(np.angle(np.exp(1j * (tw["heading"][late] - tw["yaw"][late]))))
    # steady crab: the hull points into the current, sin(crab) ~ v_c / speed over ground
    assert 0.08 < float(np.median(crab)) < 0.5
    # turning into the cross current sways and yaws the hull (measured 0.033 m/s, 0.237 rad/s)
    assert 0.01 < s.details["max_sway_speed_mps"] < 0.1
    assert 0.05 < s.details["max_yaw_rate_rps"] < 0.35


def test_pybullet_hull_box_is_placed_at_the_model_pose():
    """World.step's ``placed`` bodies end the step at the given pose (position and the yaw
    quaternion): read_pv returns bit for bit the position PyBullet's getter returns and
    the given velocity (the engine holds the hull fixed: its own velocity is zero); the
    hull is its L x B box, not its circumscribed disc: a sphere ahead of the bow touches
    it, one abeam within the disc but clear of the box does not."""
    from executor.sim.world import World

    with World(()) as w:
        vb = w.add_bodies(np.array([[0.0, 0.0]]), np.array([1.14]), box=(2.0, 1.08),
                          mass_kg=80.0)
        ahead, abeam = (w.add_bodies(np.array([p]), np.array([0.3]))[0]
                        for p in ([1.6, 0.0], [0.0, 1.2]))
        poses = np.array([[[0.1 * q, 0.0, 0.0, 1.0]] for q in range(1, 5)])
        contacts = w.step(np.zeros((3, 2)), 4, placed=(np.array([0]), poses,
                                                        np.array([[1.0, 0.5, 0.3]])))
        A = w.read_pv()
        assert A[0, 0:2] == pytest.approx([0.4, 0.0], abs=1e-9)
        assert A[0, 3:5] == pytest.approx([1.0, 0.5], abs=1e-9)
        rng = np.random.default_rng(3)
        for _ in range(200):                   # the getters give back the placed doubles
            x, y, yaw = rng.uniform(-500.0, 500.0, 3)
            vel = rng.normal(0.0, 2.0, (1, 3))
            poses = np.tile([x, y, math.sin(yaw / 2), math.cos(yaw / 2)], (4, 1, 1))
            w.step(np.zeros((3, 2)), 4, placed=(np.array([0]), poses, vel))
            got = (w._p.getBasePositionAndOrientation(vb[0], physicsClientId=w.cid)[0]
                   + (vel[0, 0], vel[0, 1], 0.0))
            assert w.read_pv(1)[0].tobytes() == np.array(got).tobytes()
            assert w._p.getBaseVelocity(vb[0], physicsClientId=w.cid) == ((0.0,) * 3,) * 2
        touched = {c.b if c.a == vb[0] else c.a for c in contacts if vb[0] in (c.a, c.b)}
        assert ahead in touched and abeam not in touched     # bow at 1.4 > 1.3; 0.84 < 1.2
        poses = np.array([[[0.4, 0.0, math.sin(0.1 * q), math.cos(0.1 * q)]]
                          for q in range(1, 5)])
        w.step(np.zeros((3, 2)), 4, placed=(np.array([0]), poses, np.zeros((1, 3))))
        orn = w._p.getBasePositionAndOrientation(vb[0], physicsClientId=w.cid)[1]
        assert 2.0 * math.atan2(orn[2], orn[3]) == pytest.approx(0.8, abs=1e-9)


def test_fixed_hull_boxes_meet_every_body_and_are_never_moved():
    """The hull boxes are fixed bodies for the engine in a group that meets every body:
    two overlapping hulls, a hull on an obstacle and a hull on a sphere are each reported
    with the boxes' penetration; a sphere driven into a hull does not move it, and the
    sphere's velocity (set by the runtime, here 1 m/s) is what the contact changes; a body
    that is not a hull cannot be placed."""
    from executor.sim.world import World
    from formats.maps import Circle

    with World((Circle(center=(20.0, 0.0), radius=1.0),)) as w:
        h = w.add_bodies(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([1.14, 1.14]),
                         box=(2.0, 1.08), mass_kg=80.0)
        ball = w.add_bodies(np.array([[0.0, 10.0]]), np.array([0.5]))[0]
        rows = np.array([0, 1])
        still = np.zeros((2, 3))

        def place(a, b):
            poses = np.tile(np.array([[a[0], a[1], 0.0, 1.0], [b[0], b[1], 0.0, 1.0]]), (4, 1, 1))
            return {(c.a, c.b): c.depth for c in w.step(np.zeros((3, 2)), 4,
                                                         placed=(rows, poses, still))}

        hulls = tuple(sorted(h))
        # depths from the geometry: 2 m hulls 1.5 m apart overlap 0.5 m; a bow at 19.6 m
        # reaches 0.6 m into the obstacle's edge at 19 m; a 0.5 m sphere 0.8 m abeam reaches
        # 0.54 + 0.5 - 0.8 = 0.24 m into the 1.08 m beam
        assert place((0.0, 0.0), (1.5, 0.0))[hulls] == pytest.approx(0.5, abs=1e-3)
        got = place((18.6, 0.0), (10.0, 0.0))
        assert got[tuple(sorted((h[0], w.obstacle_bodies[0])))] == pytest.approx(0.6, abs=1e-3)
        w.set_states(np.array([2]), np.array([[0.0, 0.8]]), np.array([[0.0, -1.0]]))
        got = place((0.0, 0.0), (10.0, 0.0))
        assert got[tuple(sorted((h[0], ball)))] == pytest.approx(0.24, abs=1e-3)
        assert w.read_pv()[0, 0:2].tolist() == [0.0, 0.0]
        assert w._p.getBasePositionAndOrientation(h[0], physicsClientId=w.cid)[0] == (0.0, 0.0, 0.0)
        assert w.read_pv()[2, 4] > -1.0                 # the contact slowed the sphere
        with pytest.raises(ValueError, match="hull boxes"):
            w.step(np.zeros((3, 2)), 4, placed=(np.array([2]), np.zeros((4, 1, 4)), np.zeros((1, 3))))


def test_the_paper_mission_on_otters(tmp_path):
    """missions/paper_otter.yaml (docs/validation.md, "The vessel model"): it completes with the
    goal reached, every waypoint within 1.5 m, no collision and no danger-area entry, and
    Figs. 8-10 drawn. The inner loop's tracking error is bounded as measured: peak formation
    error below 6 m (measured 4.58 m, single file through the three tight corners), the yaw
    rate within the hull's full-differential rate, headings finite and wrapped."""
    m = load_mission(ROOT / "missions" / "paper_otter.yaml")
    s = runtime.run(m, out_dir=tmp_path / "po", plots=True)
    assert s.completed and s.goal_reached
    assert s.collisions == 0 and s.danger_violations == 0
    assert s.waypoints_reached == s.waypoints_total == 6
    assert max(s.details["waypoint_min_distance_m"]) < 1.5
    assert s.max_formation_error_m < 6.0                  # measured 4.58 m
    assert s.details["max_yaw_rate_rps"] < 0.40          # full differential: 0.343 rad/s
    for fig in ("fig8_trajectories.png", "fig9_speed_heading.png", "fig10_formation_error.png"):
        assert (tmp_path / "po" / fig).stat().st_size > 10_000
    tr = read_trajectory(tmp_path / "po" / "trajectory.csv")
    veh = tr["kind"] == "vehicle"
    assert np.isfinite(tr["yaw"][veh]).all()
    assert np.abs(tr["yaw"][veh]).max() <= math.pi + 1e-4


def test_a_vessel_fleet_eases_in_and_arrives_at_the_goal(tmp_path):
    """Vessels cannot stop on the spot: the reference ramps up and down at no more than
    RAMP_ACCEL_FRAC of the hull's max_accel (9.9 s at the paper's speed instead of 2 s).
    Two Otters abreast on 80 m then arrive on their slots: the mission ends settle_hold_s
    after every member has come within goal_tol_m of its end slot, long before its
    duration, with the goal reached (measured: ends at 46.05 s, peak error 0.12 m, final
    0.09 m; with the 2 s ramp the peak error is 1.81 m)."""
    from executor.vehicles.model import RAMP_ACCEL_FRAC, model_of, ramp_s

    m, sch = line_mission(n=2, duration=90.0)
    T = ramp_s([model_of(v) for v in m.vehicles], float(m.reference_speed), 2.0)
    assert T == pytest.approx(1.5 * float(m.reference_speed)
                              / (RAMP_ACCEL_FRAC * HULL.max_accel_mps2), rel=1e-12)
    assert ramp_s([model_of(replace(v, model="point", hull=None)) for v in m.vehicles],
                  float(m.reference_speed), 2.0) == 2.0
    s = runtime.run(m, sch, out_dir=tmp_path / "goal", plots=False, level2="off")
    assert s.ok and s.goal_reached
    assert s.sim_time_s == pytest.approx(46.05, abs=0.5)            # arrived, not timed out
    assert s.final_formation_error_m < 0.15
    assert s.max_formation_error_m < 0.5
