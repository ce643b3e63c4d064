"""UO kinematics (docs/formats.md): constant velocity, waypoints at a speed, spawn time, stop."""

from __future__ import annotations

import numpy as np

from executor.level2.uos import UOSet
from formats.mission import UOSpec

TOL = 1e-12


def test_constant_velocity_and_spawn() -> None:
    u = UOSet([UOSpec(id=101, t_spawn=30.0, radius=0.5, position=(10.0, 2.0), velocity=(-1.5, 0.5))])
    present, p, v = u.state(29.0)
    assert not present[0]
    assert np.allclose(p[0], (10.0, 2.0), atol=TOL) and np.allclose(v[0], 0.0, atol=TOL)
    present, p, v = u.state(34.0)                       # 4 s after spawn
    assert present[0]
    assert np.allclose(p[0], (10.0 - 6.0, 2.0 + 2.0), atol=TOL)
    assert np.allclose(v[0], (-1.5, 0.5), atol=TOL)
    assert u.ids == (101,) and u.radius[0] == 0.5


def test_waypoints_at_speed_then_stop() -> None:
    # legs (0,0)->(3,4) 5 m and (3,4)->(3,10) 6 m at 2 m/s: 2.5 s + 3 s
    u = UOSet([UOSpec(id=7, t_spawn=1.0, radius=0.4, waypoints=((0, 0), (3, 4), (3, 10)), speed=2.0)])
    _, p, v = u.state(1.0 + 1.25)                       # halfway along leg 1
    assert np.allclose(p[0], (1.5, 2.0), atol=TOL)
    assert np.allclose(v[0], (1.2, 1.6), atol=TOL)
    _, p, v = u.state(1.0 + 2.5 + 1.5)                  # 3 m into leg 2
    assert np.allclose(p[0], (3.0, 7.0), atol=TOL)
    assert np.allclose(v[0], (0.0, 2.0), atol=TOL)
    _, p, v = u.state(100.0)                            # stopped at the last waypoint
    assert np.allclose(p[0], (3.0, 10.0), atol=TOL) and np.allclose(v[0], 0.0, atol=TOL)


def test_vectorised_mix_and_empty() -> None:
    specs = [UOSpec(id=1, t_spawn=0.0, radius=0.5, position=(0, 0), velocity=(1, 0)),
             UOSpec(id=2, t_spawn=5.0, radius=0.5, position=(0, 0)),
             UOSpec(id=3, t_spawn=0.0, radius=0.5, waypoints=((0, 0), (10, 0)), speed=1.0)]
    present, p, v = UOSet(specs).state(2.0)
    assert present.tolist() == [True, False, True]
    assert p.shape == (3, 2) and v.shape == (3, 2)
    assert np.allclose(p[:, 0], [2.0, 0.0, 2.0], atol=TOL)
    e = UOSet([]).state(3.0)
    assert e[0].shape == (0,) and e[1].shape == (0, 2) and e[2].shape == (0, 2)
