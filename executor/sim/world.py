"""The PyBullet world: static obstacle bodies, planar vehicle bodies driven by forces, contacts.

The ONLY module that imports pybullet. It knows nothing about formations or control: it takes
accelerations (N, 2) and returns states and contacts as numpy arrays / plain tuples.

Model (documented choices):

* no gravity, no ground plane; every body lives at z = 0;
* a vehicle is a sphere of the mission's ``radius`` (its equator is the vehicle's disc) and
  mass :data:`VEHICLE_MASS_KG`; linear/angular damping and friction are zero, so with the
  force F = m u applied at the centre of mass at every physics sub-step, p'' = u holds
  exactly (semi-implicit Euler at the physics rate) as long as nothing touches it;
* a vessel (``add_bodies(..., box=(L, B))``) is its hull box, a fixed (mass 0) body in a
  collision group that meets every other body, fixed ones included; a vehicle model
  integrates its motion (executor/vehicles/), and :meth:`World.step` puts the box at the
  model's pose before every sub-step (``placed``), so contacts are read at those poses, the
  engine never moves it, and the others meet it as a wall at its pose;
* obstacles are static (mass 0) bodies extruded over z in [-:data:`OBSTACLE_HALF_HEIGHT_M`,
  +...]: circle -> cylinder, box -> box (rotated by ``yaw_deg``), polygon -> extruded
  triangle mesh (trimesh + mapbox-earcut) used as a static concave mesh;
* planar motion: all contact normals between z = 0 spheres and vertical walls are
  horizontal; any residual z drift or z velocity beyond :data:`Z_TOLERANCE_M` is removed by
  :meth:`World.keep_planar` (the runtime calls it at the log rate and counts corrections);
* contacts are read from ``getContactPoints`` (contact distance <= 0), after every
  physics sub-step, never inferred from positions; every pair of bodies is reported (the
  runtime decides which are the fleet's collisions: those involving a vehicle body).

Rates: physics :data:`PHYSICS_HZ` = 240 Hz, control 60 Hz by default (the runtime chooses
``substeps`` = physics rate / control rate); both are arguments.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence

import numpy as np

from executor.sim.simulator import Contact

#: Physics rate [Hz] (PyBullet's own default time step, 1/240 s).
PHYSICS_HZ = 240.0
#: Mass of every vehicle body [kg] (the paper does not give one; only F = m u matters).
VEHICLE_MASS_KG = 10.0
#: Mass of every UO body [kg].
UO_MASS_KG = 10.0
#: Half height of the extruded obstacles [m].
OBSTACLE_HALF_HEIGHT_M = 1.0
#: Half height of a vessel's hull box [m] (its collision shape is L x B x 2h at z = 0).
HULL_HALF_HEIGHT_M = 0.3
#: Out-of-plane drift that triggers a correction [m].
Z_TOLERANCE_M = 1e-6
#: Collision group and mask of a hull box: the default group, meeting all groups (the fixed
#: obstacles' default mask leaves out only their own group).
HULL_FILTER_GROUP, HULL_FILTER_MASK = 1, -1


class World:
    """A PyBullet physics client holding the static map and the moving bodies.

    Parameters
    ----------
    obstacles : sequence of formats.maps obstacles (Circle, Box, Polygon).
    physics_hz : physics rate [Hz].
    gui : open PyBullet's window instead of the headless DIRECT client.
    """

    def __init__(self, obstacles: Sequence = (), *, physics_hz: float = PHYSICS_HZ,
                 gui: bool = False) -> None:
        import pybullet as p  # the only pybullet import in formca

        self._p = p
        self.physics_hz = float(physics_hz)
        self.dt = 1.0 / self.physics_hz
        self.gui = bool(gui)
        if gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            # PyBullet's GUI calls exit(1) itself when it cannot reach an X server
            raise RuntimeError("needs a display (DISPLAY is not set); run headless without --gui")
        self.cid = p.connect(p.GUI if gui else p.DIRECT)
        if self.cid < 0:
            raise RuntimeError("could not open the PyBullet GUI (is there a display?)" if gui
                               else "could not connect to PyBullet")
        cid = self.cid
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, 0, physicsClientId=cid)
        p.setTimeStep(self.dt, physicsClientId=cid)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=cid)
        if gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=cid)
        self.obstacle_bodies: list[int] = []
        for ob in obstacles:
            self.obstacle_bodies.append(self._add_obstacle(ob))
        self.bodies: list[int] = []          # moving bodies, array order
        self.masses = np.zeros(0)
        self.kinds: list[str] = []           # "vehicle" | "uo"
        self._zero = (0.0, 0.0, 0.0)
        self._mass_list: list[float] = []    # masses [kg] as Python floats, bodies order
        self._placed_key = None               # step(placed=...): the index array last seen
        self._pv_placed: dict[int, list] = {}  # index -> [x, y, 0, vx, vy, 0] as last placed
        self._hulls: set[int] = set()          # indices of the fixed hull boxes
        self._bind()

    def _bind(self) -> None:
        """Bind the per-step PyBullet functions once (the loop then does no attribute
        lookups)."""
        p = self._p
        self._getp, self._getv = p.getBasePositionAndOrientation, p.getBaseVelocity
        self._apply, self._stepsim, self._getc = (p.applyExternalForce, p.stepSimulation,
                                                  p.getContactPoints)
        self._frame = p.WORLD_FRAME
        self._body_mass = list(zip(self.bodies, self._mass_list))

    # ------------------------------------------------------------------ building
    def _add_obstacle(self, ob) -> int:
        p, cid = self._p, self.cid
        h = OBSTACLE_HALF_HEIGHT_M
        kind = getattr(ob, "kind", type(ob).__name__.lower())
        orn = (0.0, 0.0, 0.0, 1.0)
        if kind == "circle":
            shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=float(ob.radius), height=2 * h,
                                           physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_CYLINDER, radius=float(ob.radius), length=2 * h,
                                      rgbaColor=(0.5, 0.5, 0.5, 1), physicsClientId=cid) if self.gui else -1
            pos = (float(ob.center[0]), float(ob.center[1]), 0.0)
        elif kind == "box":
            half = (float(ob.size[0]) / 2, float(ob.size[1]) / 2, h)
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=(0.5, 0.5, 0.5, 1),
                                      physicsClientId=cid) if self.gui else -1
            pos = (float(ob.center[0]), float(ob.center[1]), 0.0)
            orn = p.getQuaternionFromEuler((0.0, 0.0, math.radians(float(ob.yaw_deg))))
        elif kind == "polygon":
            verts, faces = extrude_polygon(np.asarray(ob.vertices, float), h)
            shape = p.createCollisionShape(p.GEOM_MESH, vertices=verts.tolist(),
                                           indices=faces.reshape(-1).tolist(),
                                           flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_MESH, vertices=verts.tolist(),
                                      indices=faces.reshape(-1).tolist(),
                                      rgbaColor=(0.5, 0.5, 0.5, 1), physicsClientId=cid) if self.gui else -1
            pos = (0.0, 0.0, 0.0)
        else:  # pragma: no cover - the map loader only makes these three
            raise ValueError(f"unknown obstacle kind {kind!r}")
        body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                 baseVisualShapeIndex=vis, basePosition=pos,
                                 baseOrientation=orn, physicsClientId=cid)
        p.changeDynamics(body, -1, lateralFriction=0.0, restitution=0.0, physicsClientId=cid)
        return body

    def add_bodies(self, positions: np.ndarray, radii: np.ndarray, kind: str = "vehicle",
                   mass_kg: float | None = None,
                   box: tuple[float, float] | None = None) -> list[int]:
        """Add dynamic spheres at z = 0, at rest, without damping or friction; they are
        appended to the array order used by :meth:`read_states` and :meth:`step`. With
        ``box``, each body is instead a hull box L x B (x along the hull, half height
        :data:`HULL_HALF_HEIGHT_M`), fixed for the engine and placed by :meth:`step`'s
        ``placed`` argument (its ``mass_kg`` is recorded in :attr:`masses`, not given to
        the engine).

        Parameters
        ----------
        positions : (K, 2) float array [m], the centres.
        radii : (K,) float array [m].
        kind : "vehicle" (drawn blue) or "uo" (drawn red); default "vehicle".
        mass_kg : mass of each body [kg]; default :data:`VEHICLE_MASS_KG` for vehicles,
            :data:`UO_MASS_KG` otherwise.
        box : (L, B) [m] of a vessel's hull, or None (default: spheres).

        Returns
        -------
        list of K ints, their PyBullet body ids.
        """
        p, cid = self._p, self.cid
        default_mass = VEHICLE_MASS_KG if kind == "vehicle" else UO_MASS_KG
        mass = float(mass_kg if mass_kg is not None else default_mass)
        colour = (0.1, 0.4, 0.9, 1) if kind == "vehicle" else (0.9, 0.2, 0.1, 1)
        ids = []
        for (x, y), r in zip(np.asarray(positions, float), np.asarray(radii, float)):
            if box is None:
                shape = p.createCollisionShape(p.GEOM_SPHERE, radius=float(r),
                                               physicsClientId=cid)
                vis = p.createVisualShape(p.GEOM_SPHERE, radius=float(r), rgbaColor=colour,
                                          physicsClientId=cid) if self.gui else -1
            else:
                half = (0.5 * float(box[0]), 0.5 * float(box[1]), HULL_HALF_HEIGHT_M)
                shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=colour,
                                          physicsClientId=cid) if self.gui else -1
            body = p.createMultiBody(baseMass=mass if box is None else 0.0,
                                     baseCollisionShapeIndex=shape,
                                     baseVisualShapeIndex=vis, basePosition=(float(x), float(y), 0.0),
                                     physicsClientId=cid)
            p.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0, lateralFriction=0.0,
                             spinningFriction=0.0, rollingFriction=0.0, restitution=0.0,
                             physicsClientId=cid)
            if box is not None:
                p.setCollisionFilterGroupMask(body, -1, HULL_FILTER_GROUP, HULL_FILTER_MASK,
                                              physicsClientId=cid)
                self._hulls.add(len(self.bodies))
            ids.append(body)
            self.bodies.append(body)
            self.kinds.append(kind)
        self.masses = np.concatenate([self.masses, np.full(len(ids), mass)])
        self._mass_list = self.masses.tolist()
        self._bind()
        return ids

    # ------------------------------------------------------------------ running
    def read_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of every moving body.

        Returns
        -------
        p, v : (N, 2) float arrays [m], [m/s], in :attr:`bodies` order (views into
        :meth:`read_pv`'s array).
        """
        A = self.read_pv()
        return A[:, 0:2], A[:, 3:5]

    def read_pv(self, n: int | None = None) -> np.ndarray:
        """Positions and velocities of the first ``n`` moving bodies in one array (2 getters
        per body; a body :meth:`step` placed last is read from what it was placed at,
        which is what its getters return); :meth:`keep_planar` checks the last one read.

        Parameters
        ----------
        n : int, how many (default all).

        Returns
        -------
        (n, 6) float array [x, y, z, vx, vy, vz] [m], [m/s], in :attr:`bodies` order.
        """
        cid, getp, getv = self.cid, self._getp, self._getv
        flat: list = []
        placed = self._pv_placed
        if placed:
            for k, b in enumerate(self.bodies if n is None else self.bodies[:n]):
                row = placed.get(k)
                if row is None:
                    flat += getp(b, cid)[0]
                    flat += getv(b, cid)[0]
                else:
                    flat += row
        else:
            for b in (self.bodies if n is None else self.bodies[:n]):
                flat += getp(b, cid)[0]           # physicsClientId passed by position
                flat += getv(b, cid)[0]
        A = np.array(flat, float)
        A.shape = (-1, 6)
        self._last = A
        return A

    def keep_planar(self) -> int:
        """Put bodies that drifted out of the plane (|z| or |vz| > :data:`Z_TOLERANCE_M`) at
        the last :meth:`read_states` / :meth:`read_pv` back to z = 0, keeping x, y and the
        planar velocity (the runtime calls this at its log rate; it has never been non-zero
        in our missions).

        Returns
        -------
        int, how many bodies were put back.
        """
        A = getattr(self, "_last", None)
        if A is not None and A.size and float(np.abs(A[:, 2::3]).max()) > Z_TOLERANCE_M:
            return self._flatten(A[:, 0:3], A[:, 3:6])
        return 0

    def _flatten(self, P: np.ndarray, V: np.ndarray) -> int:
        """Put drifting bodies back into the plane z = 0 (keeps x, y and the planar velocity)."""
        bad = np.flatnonzero((np.abs(P[:, 2]) > Z_TOLERANCE_M) | (np.abs(V[:, 2]) > Z_TOLERANCE_M))
        for k in bad.tolist():
            self._place(k, float(P[k, 0]), float(P[k, 1]), float(V[k, 0]), float(V[k, 1]))
        return len(bad)

    def _place(self, k: int, x: float, y: float, vx: float, vy: float) -> None:
        """Put body ``k`` at (x, y, 0), yaw 0, moving at (vx, vy): a hull box (fixed for the
        engine) keeps the velocity where :meth:`read_pv` reads it."""
        pb, cid = self._p, self.cid
        b = self.bodies[k]
        pb.resetBasePositionAndOrientation(b, (x, y, 0.0), (0.0, 0.0, 0.0, 1.0), physicsClientId=cid)
        if k in self._hulls:
            self._pv_placed[k] = [x, y, 0.0, vx, vy, 0.0]
        else:
            self._pv_placed.pop(k, None)
            pb.resetBaseVelocity(b, (vx, vy, 0.0), (0.0, 0.0, 0.0), physicsClientId=cid)

    def set_states(self, index: np.ndarray, p: np.ndarray, v: np.ndarray) -> None:
        """Place moving bodies at z = 0 with zero angular velocity (kinematic objects: UOs).

        Parameters
        ----------
        index : (K,) int array, the bodies' places in :attr:`bodies`.
        p : (K, 2) float array [m], positions.
        v : (K, 2) float array [m/s], planar velocities.
        """
        for k, (x, y), (vx, vy) in zip(np.asarray(index).tolist(), np.asarray(p, float).tolist(),
                                       np.asarray(v, float).tolist()):
            self._place(k, x, y, vx, vy)

    def set_velocity(self, index: int, velocity: np.ndarray) -> None:
        """Set the planar velocity of one moving body (for UOs / faults).

        Parameters
        ----------
        index : int, the body's place in :attr:`bodies`.
        velocity : (2,) float array [m/s].
        """
        k = int(index)
        if k in self._hulls:
            row = self._pv_placed.get(k)
            x, y = (row[0], row[1]) if row is not None else self._getp(self.bodies[k], self.cid)[0][:2]
            self._pv_placed[k] = [x, y, 0.0, float(velocity[0]), float(velocity[1]), 0.0]
            return
        self._pv_placed.pop(k, None)
        self._p.resetBaseVelocity(self.bodies[k], (float(velocity[0]), float(velocity[1]), 0.0),
                                  (0.0, 0.0, 0.0), physicsClientId=self.cid)

    def step(self, accel: np.ndarray, substeps: int, contacts: bool = True,
             placed: tuple | None = None) -> list[Contact]:
        """Advance ``substeps`` physics steps applying F = m u to the first K bodies at every
        sub-step (the others, kinematic, keep their set velocity). Bodies in ``placed``
        (the hull boxes of vessels, whose motion a vehicle model integrates) get no force:
        before every sub-step each is put at its pose, where the contacts are read. The
        engine never moves them, so after the last sub-step each is at its last pose; the
        model's velocity is kept where :meth:`read_pv` reads it.

        Parameters
        ----------
        accel : (K, 2) float array [m/s^2], u.
        substeps : int, physics steps to advance.
        contacts : read the contact points after every sub-step (default True; False: none
            are read and none returned).
        placed : (index (P,) ints, poses (substeps, P, 4) [x, y, sin(yaw/2), cos(yaw/2)]
            after each sub-step, vel (P, 3) [vx, vy, yaw rate] at the end), or None
            (default).

        Returns
        -------
        list of Contact, every pair of bodies in contact (contact distance <= 0) at any
        sub-step, deduplicated, with its deepest penetration [m].
        """
        cid, apply, stepsim, getc = self.cid, self._apply, self._stepsim, self._getc
        # F = m u as Python floats (the same IEEE products as numpy's), one tuple per body
        ul = accel.tolist() if type(accel) is np.ndarray else np.asarray(accel, float).tolist()
        if placed is None:
            pairs = [(b, (m * ax, m * ay, 0.0)) for (b, m), (ax, ay) in zip(self._body_mass, ul)]
        else:
            idx, poses, vel = placed
            if self._placed_key is not idx:          # the placed bodies' ids, once
                self._placed_key = idx
                self._placed_rows = np.asarray(idx).tolist()
                if not self._hulls.issuperset(self._placed_rows):
                    raise ValueError("placed bodies must be hull boxes (add_bodies(box=...))")
                self._placed_bodies = [self.bodies[k] for k in self._placed_rows]
                skip = set(self._placed_bodies)
                self._placed_free = [k for k, (b, _) in enumerate(self._body_mass)
                                     if b not in skip]
            pb = self._placed_bodies
            bm, nu = self._body_mass, len(ul)
            pairs = [(bm[k][0], (bm[k][1] * ul[k][0], bm[k][1] * ul[k][1], 0.0))
                     for k in self._placed_free if k < nu]
            reset_p = self._p.resetBasePositionAndOrientation
            pl = poses.tolist()
        frame = self._frame
        pos0 = self._zero
        seen: dict[tuple[int, int], float] = {}
        for q in range(substeps):
            if placed is not None:
                for b, (x, y, sz, cz) in zip(pb, pl[q]):
                    reset_p(b, (x, y, 0.0), (0.0, 0.0, sz, cz), cid)    # (its 4th positional)
            for b, f in pairs:
                # linkIndex -1 with WORLD_FRAME: the force acts at the base's centre of mass
                # (physicsClientId passed by position where it is the next positional)
                apply(b, -1, f, pos0, frame, cid)
            stepsim(cid)
            if contacts:
                for c in getc(physicsClientId=cid):   # (its first positional is bodyA)
                    if c[8] <= 0.0:
                        key = (c[1], c[2]) if c[1] < c[2] else (c[2], c[1])
                        d = -c[8]
                        if d >= seen.get(key, -1.0):
                            seen[key] = d
        if placed is not None:
            pv = self._pv_placed
            for k, (x, y, _, _), (vx, vy, _) in zip(self._placed_rows, pl[-1],
                                                    np.asarray(vel, float).tolist()):
                pv[k] = [x, y, 0.0, vx, vy, 0.0]
        return [Contact(a, b, d) for (a, b), d in seen.items()] if seen else []

    def close(self) -> None:
        """Disconnect the physics client (idempotent)."""
        if self.cid is not None and self.cid >= 0:
            try:
                self._p.disconnect(physicsClientId=self.cid)
            except Exception:  # pragma: no cover - already gone
                pass
            self.cid = -1

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def extrude_polygon(vertices: np.ndarray, half_height: float) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of a simple polygon extruded over z in [-h, h]. Uses trimesh
    (triangulation by mapbox-earcut).

    Parameters
    ----------
    vertices : (K, 2) float array [m], the polygon's vertices in order.
    half_height : float [m], h.

    Returns
    -------
    verts : (V, 3) float array [m], the mesh vertices.
    faces : (F, 3) int array, vertex indices of each triangle (outward normals).
    """
    import trimesh.creation
    from shapely.geometry import Polygon as ShapelyPolygon

    mesh = trimesh.creation.extrude_polygon(ShapelyPolygon(np.asarray(vertices, float)), 2.0 * half_height)
    verts = np.array(mesh.vertices, dtype=float)
    verts[:, 2] -= half_height
    return verts, np.array(mesh.faces, dtype=int)
