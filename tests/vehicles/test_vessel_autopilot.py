"""The vessel's inner loop (guidance, heading and speed autopilot, allocation) on its own:
course changes at the paper's speed and the forward-only rule (docs/validation.md, "The
vessel model"). These runs justify the autopilot's constants in executor/vehicles/vessel.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from executor.vehicles import vessel
from formats.hull import builtin_hull

HULL = builtin_hull("otter")
P = vessel.hull_params(HULL)
G = vessel.autopilot_gains(HULL, HULL.max_speed_mps)
MINV = np.linalg.inv(vessel.mass_matrix(P))
U = 2.058                       # the paper's reference speed [m/s]
DT, SUB = 1.0 / 60.0, 4


def fly(course_deg: float, seconds: float = 40.0):
    """From a straight run east at U, a desired velocity of U at ``course_deg`` held; the
    commanded acceleration is what the guidance turns back into that velocity."""
    a = math.radians(course_deg)
    want = np.array([[U * math.cos(a), U * math.sin(a)]])
    n0 = math.sqrt(HULL.damp_surge * U / 2.0 / HULL.k_forward)
    S = np.array([[0.0, 0.0, 0.0, U, 0.0, 0.0, n0, n0]])
    Z, poses, vel = np.zeros((1, 2)), np.zeros((SUB, 1, 4)), np.array([[U, 0.0, 0.0]])
    err, speed = [], []
    for _ in range(int(seconds / DT)):
        acc = (want - vel[:, :2]) / G[0]
        vessel.vessel_step(S, Z, P[None], G[None], MINV[None], acc, np.zeros((1, 2)),
                           np.zeros((1, 2)), DT, SUB, poses, vel, np.zeros(2))
        err.append(math.degrees(math.atan2(math.sin(S[0, 2] - a), math.cos(S[0, 2] - a))))
        speed.append(math.hypot(vel[0, 0], vel[0, 1]))
    return np.array(err), np.array(speed)


@pytest.mark.parametrize("course,settle_s", [(60.0, 3.9), (-60.0, 3.9), (150.0, 8.5),
                                             (-120.0, 7.0)])
def test_course_change_settles(course, settle_s):
    """A held course change first comes within 5 degrees by the measured time (+1 s),
    overshoots by less than 10.5 degrees (measured 9.3-9.8), and stays within 1 degree
    (measured 0.4) from 20 s on; the speed comes back to U within 1 %."""
    err, speed = fly(course)
    t5 = np.argmax(np.abs(err) < 5.0) * DT
    assert t5 <= settle_s + 1.0
    assert (np.sign(course) * err).max() < 10.5              # past the target
    assert np.abs(err[int(20 / DT):]).max() < 1.0
    assert abs(speed[-1] - U) / U < 0.01


def test_a_desired_velocity_behind_slows_down_and_turns():
    """Forward only: a desired course 150 degrees off slows the vessel (never astern
    through the water) while it turns, then it goes on at U."""
    err, speed = fly(150.0)
    k = int(4.0 / DT)
    assert speed[:k].min() < 0.5 * U                          # slowed while turning
    assert speed[-1] > 0.95 * U


def test_the_goal_astern_turns_one_way():
    """A vessel at rest asked to go straight astern, the command a hair to one side and
    then the other every period (the goal exactly astern, the formation controller's
    lateral part following the hull): it turns one way round instead of rocking at the
    +-180 degree seam."""
    S = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    Z, poses, vel = np.zeros((1, 2)), np.zeros((SUB, 1, 4)), np.zeros((1, 3))
    yaw = []
    for k in range(int(20.0 / DT)):
        a = S[0, 2] + math.pi + (1e-5 if k % 2 else -1e-5)
        acc = np.array([[0.85 * math.cos(a), 0.85 * math.sin(a)]])
        vessel.vessel_step(S, Z, P[None], G[None], MINV[None], acc, np.zeros((1, 2)),
                           np.zeros((1, 2)), DT, SUB, poses, vel, np.zeros(2))
        yaw.append(S[0, 2])
    turned = np.degrees(np.abs(np.unwrap(yaw)))
    assert turned[int(10.0 / DT)] > 120.0                       # measured 171 degrees
    assert turned[-1] > 300.0                                   # measured 368 degrees


def test_a_vessel_at_rest_pivots_back_to_a_goal_astern():
    """At walking speed a vessel not asked to speed up pivots with no net thrust ahead:
    at rest with its goal 1.2 m astern (a PD command toward it), it turns round and closes
    in instead of circling out on the forward push of full differential thrust (measured:
    never beyond 1.23 m, 0.16 m off at 30 s; with full differential it circles out to
    3.8 m and is 3.6 m off at 30 s)."""
    S = np.zeros((1, 8))
    Z, poses, vel = np.zeros((1, 2)), np.zeros((SUB, 1, 4)), np.zeros((1, 3))
    goal, dist = np.array([-1.2, 0.0]), []
    for _ in range(int(30.0 / DT)):
        acc = np.clip(0.5 * (goal - S[0, :2]) - 1.0 * vel[0, :2], -0.85, 0.85)[None]
        vessel.vessel_step(S, Z, P[None], G[None], MINV[None], acc, np.zeros((1, 2)),
                           np.zeros((1, 2)), DT, SUB, poses, vel, np.zeros(2))
        dist.append(float(np.hypot(*(S[0, :2] - goal))))
    assert max(dist) < 1.5 and dist[-1] < 0.3
