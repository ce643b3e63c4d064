"""executor/sim/world.py in real PyBullet: p'' = u by forces, planar motion, contacts read from
PyBullet for every obstacle kind."""

from __future__ import annotations

import numpy as np
import pytest

from executor.sim.world import VEHICLE_MASS_KG, World, extrude_polygon
from formats.maps import Box, Circle, Polygon


def test_force_gives_commanded_acceleration_exactly():
    # F = m u at every 1/240 s sub-step, no damping: semi-implicit Euler of p'' = u, so after
    # n sub-steps v = n u dt and x = u dt^2 n (n + 1) / 2 (to float precision).
    with World() as w:
        w.add_bodies(np.array([[0.0, 0.0], [5.0, 5.0]]), np.array([0.3, 0.5]))
        assert w.masses.tolist() == [VEHICLE_MASS_KG, VEHICLE_MASS_KG]
        u = np.array([[1.5, -0.5], [0.0, 2.0]])
        for _ in range(60):
            assert w.step(u, 4) == []
        p, v = w.read_states()
        n, dt = 240, 1 / 240
        assert v == pytest.approx(u * n * dt, abs=1e-9)
        p0 = np.array([[0.0, 0.0], [5.0, 5.0]])
        assert p - p0 == pytest.approx(u * dt * dt * n * (n + 1) / 2, abs=1e-9)


@pytest.mark.parametrize("ob", [Circle((5.0, 0.0), 1.0),
                                Box((5.0, 0.0), (2.0, 3.0), 30.0),
                                Polygon(((4.0, -2.0), (6.0, -2.0), (6.0, 2.0), (5.0, 0.5), (4.0, 2.0)))],
                         ids=["circle", "box", "polygon"])
def test_contact_with_every_obstacle_kind(ob):
    # A sphere driven at the obstacle must produce a PyBullet contact, never sink into it by
    # more than 5 cm (it slides around it: no friction), and stay in the plane z = 0
    # (World.keep_planar, which the runtime calls at the log rate).
    with World([ob]) as w:
        w.add_bodies(np.array([[0.0, 0.0]]), np.array([0.3]))
        first = None
        for k in range(400):
            c = w.step(np.array([[2.0, 0.0]]), 4)
            p, _ = w.read_states()
            w.keep_planar()
            assert float(ob.distance(p[0])) > 0.3 - 0.05
            if c and first is None:
                first = k
                assert c[0].a == w.obstacle_bodies[0] and c[0].b == w.bodies[0]
                assert c[0].depth >= 0.0
        assert first is not None
        import pybullet

        pos, _ = pybullet.getBasePositionAndOrientation(w.bodies[0], physicsClientId=w.cid)
        assert abs(pos[2]) < 1e-4  # contacts drift ~1e-8 m per step; keep_planar resets it


def test_no_contact_when_apart_and_bodies_collide_with_each_other():
    with World([Circle((0.0, 10.0), 1.0)]) as w:
        w.add_bodies(np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([0.3, 0.3]))
        hits = []
        for _ in range(200):
            hits += w.step(np.array([[1.0, 0.0], [-1.0, 0.0]]), 4)
        assert hits and {(h.a, h.b) for h in hits} == {tuple(w.bodies)}


def test_extruded_polygon_mesh_is_closed():
    v, f = extrude_polygon(np.array([[0, 0], [4, 0], [4, 3], [2, 1], [0, 3]], float), 1.0)
    assert v[:, 2].min() == pytest.approx(-1.0) and v[:, 2].max() == pytest.approx(1.0)
    import trimesh

    assert trimesh.Trimesh(v, f).is_watertight
