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
