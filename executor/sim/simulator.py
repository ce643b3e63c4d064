"""The simulator interface of the runtime, and a numpy double-integrator implementation.

The runtime talks to a physics engine only through :class:`Simulator`: bodies are discs in
the plane (vehicles driven by accelerations, UOs placed kinematically), read as one
(B, 6) array per control step, stepped a few physics sub-steps at a time, and the touching
pairs come back as :class:`Contact` records. executor/sim/world.py (PyBullet) is the
product's simulator; :class:`DoubleIntegrator` is an exact p'' = u model with no contact
response, used where a test needs the production control step without PyBullet.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["Contact", "Simulator", "DoubleIntegrator"]


@dataclass(frozen=True)
class Contact:
    """One touching pair at one sub-step: body keys ``a`` < ``b`` and penetration
    ``depth`` [m] (>= 0)."""

    a: int
    b: int
    depth: float


class Simulator(Protocol):
    """A planar physics engine as the runtime uses it.

    Attributes
    ----------
    bodies : keys of the moving bodies, in array order (vehicles first, then UOs).
    obstacle_bodies : keys of the static obstacle bodies, in map order.
    """

    bodies: list[int]
    obstacle_bodies: list[int]

    def add_bodies(self, positions: np.ndarray, radii: np.ndarray, kind: str = "vehicle",
                   mass_kg: float | None = None,
                   box: tuple[float, float] | None = None) -> list[int]:
        """Add discs (or vessel hulls, ``box``); their keys are appended to :attr:`bodies`.

        Parameters
        ----------
        positions : (K, 2) float array [m], the centres.
        radii : (K,) float array [m].
        kind : "vehicle" or "uo" (default "vehicle").
        mass_kg : mass of each disc [kg]; default the engine's own for ``kind``.
        box : (L, B) [m], a vessel's hull box, or None (discs).

        Returns
        -------
        list of K ints, the new bodies' keys.
        """
        ...

    def read_pv(self, n: int | None = None) -> np.ndarray:
        """Positions and velocities of the first ``n`` moving bodies.

        Parameters
        ----------
        n : int, how many (default all).

        Returns
        -------
        (n, 6) float array [x, y, z, vx, vy, vz] [m], [m/s], in :attr:`bodies` order.
        """
        ...

    def set_states(self, index: np.ndarray, p: np.ndarray, v: np.ndarray) -> None:
        """Place moving bodies (kinematic objects).

        Parameters
        ----------
        index : (K,) int array, the bodies' places in :attr:`bodies`.
        p : (K, 2) float array [m], positions.
        v : (K, 2) float array [m/s], velocities.
        """
        ...

    def step(self, accel: np.ndarray, substeps: int, placed: tuple | None = None) -> list[Contact]:
        """Apply accelerations to the first K moving bodies for ``substeps`` physics steps
        (the others keep their velocity: kinematic). Bodies in ``placed`` are put at the
        poses a vehicle model integrated, one per sub-step, and get no acceleration.

        Parameters
        ----------
        accel : (K, 2) float array [m/s^2].
        substeps : int, physics steps to advance.
        placed : (index (P,), poses (substeps, P, 4) [x, y, sin(yaw/2), cos(yaw/2)] after
            each sub-step, vel (P, 3) [vx, vy, yaw rate] at the end), or None.

        Returns
        -------
        list of Contact, every touching pair seen at any of the sub-steps (its deepest
        penetration).
        """
        ...

    def keep_planar(self) -> int:
        """Remove out-of-plane drift.

        Returns
        -------
        int, how many bodies needed it.
        """
        ...

    def close(self) -> None:
        """Release the engine (idempotent)."""
        ...


class DoubleIntegrator:
    """Discs with p'' = u at ``physics_hz`` (semi-implicit Euler, like PyBullet's: v += u dt,
    then p += v dt), no contact response: touching pairs are reported, never resolved.

    Parameters
    ----------
    obstacles : the map's obstacles (formats.maps Circle, Box, Polygon); contacts with them
        are reported when a disc's centre comes within its radius of the obstacle.
    physics_hz : physics rate [Hz].

    Obstacle keys are 0..O-1, moving bodies O, O+1, ... in the order added.
    """

    def __init__(self, obstacles: Sequence = (), *, physics_hz: float = 240.0) -> None:
        self.dt = 1.0 / float(physics_hz)
        self._obstacles = tuple(obstacles)
        self.obstacle_bodies = list(range(len(self._obstacles)))
        self.bodies: list[int] = []
        self._p = np.zeros((0, 2))
        self._v = np.zeros((0, 2))
        self._r = np.zeros(0)

    def add_bodies(self, positions: np.ndarray, radii: np.ndarray, kind: str = "vehicle",
                   mass_kg: float | None = None,
                   box: tuple[float, float] | None = None) -> list[int]:
        """Add discs, at rest; their keys are appended to :attr:`bodies`. A vessel
        (``box``) is its circumscribed disc here: ``radii`` is that radius.

        Parameters
        ----------
        positions : (K, 2) float array [m], the centres.
        radii : (K,) float array [m].
        kind, mass_kg, box : accepted for the :class:`Simulator` interface; unused (no
            contact response: every disc moves alike).

        Returns
        -------
        list of K ints, the new keys (consecutive, after the obstacles' and the bodies' added
        before).
        """
        positions = np.asarray(positions, float).reshape(-1, 2)
        first = len(self.obstacle_bodies) + len(self.bodies)
        keys = list(range(first, first + len(positions)))
        self.bodies += keys
        self._p = np.vstack([self._p, positions])
        self._v = np.vstack([self._v, np.zeros_like(positions)])
        self._r = np.r_[self._r, np.asarray(radii, float).reshape(-1)]
        return keys

    def read_pv(self, n: int | None = None) -> np.ndarray:
        """Positions and velocities of the first ``n`` moving bodies.

        Parameters
        ----------
        n : int, how many (default all).

        Returns
        -------
        (n, 6) float array [x, y, z, vx, vy, vz] [m], [m/s] (z and vz are 0), in
        :attr:`bodies` order.
        """
        k = len(self.bodies) if n is None else n
        out = np.zeros((k, 6))
        out[:, 0:2] = self._p[:k]
        out[:, 3:5] = self._v[:k]
        return out

    def set_states(self, index: np.ndarray, p: np.ndarray, v: np.ndarray) -> None:
        """Place moving bodies (kinematic objects).

        Parameters
        ----------
        index : (K,) int array, the bodies' places in :attr:`bodies`.
        p : (K, 2) float array [m], positions.
        v : (K, 2) float array [m/s], velocities.
        """
        idx = np.asarray(index, int)
        self._p[idx] = np.asarray(p, float)
        self._v[idx] = np.asarray(v, float)

    def step(self, accel: np.ndarray, substeps: int, placed: tuple | None = None) -> list[Contact]:
        """Advance ``substeps`` steps of v += u dt, p += v dt (u = ``accel`` for the first K
        bodies, 0 for the others), checking contacts after each. Bodies in ``placed`` are
        put at their pose of each sub-step instead, with the model's final velocity.

        Parameters
        ----------
        accel : (K, 2) float array [m/s^2], K <= the number of moving bodies.
        substeps : int, physics steps to advance.
        placed : (index (P,), poses (substeps, P, 3), vel (P, 3)) or None (Simulator.step).

        Returns
        -------
        list of Contact sorted by (a, b), at their deepest over the sub-steps: every pair of
        discs that touched (depth = radius sum - centre distance >= 0) and every obstacle and
        disc with the obstacle within the disc's radius of its centre (depth = radius -
        obstacle distance).
        """
        a = np.zeros_like(self._p)
        a[:len(accel)] = accel
        idx = None
        if placed is not None:
            idx, poses, vel = np.asarray(placed[0], int), placed[1], placed[2]
            a[idx] = 0.0
        seen: dict[tuple[int, int], float] = {}
        for q in range(int(substeps)):
            self._v = self._v + a * self.dt
            self._p = self._p + self._v * self.dt
            if idx is not None:
                self._p[idx] = poses[q, :, 0:2]
            self._contacts(seen)
        if idx is not None:
            self._v[idx] = np.asarray(vel, float)[:, 0:2]
        return [Contact(i, j, d) for (i, j), d in sorted(seen.items())]

    def _contacts(self, seen: dict[tuple[int, int], float]) -> None:
        b = len(self.bodies)
        if b == 0:
            return
        o = len(self.obstacle_bodies)
        if b > 1:
            d = np.hypot(*(self._p[:, None, :] - self._p[None, :, :]).transpose(2, 0, 1))
            pen = self._r[:, None] + self._r[None, :] - d
            for i, j in zip(*np.nonzero(np.triu(pen >= 0.0, 1))):
                key = (o + int(i), o + int(j))
                seen[key] = max(seen.get(key, 0.0), float(pen[i, j]))
        for k, ob in enumerate(self._obstacles):
            pen = self._r - ob.distance(self._p)
            for i in np.flatnonzero(pen >= 0.0):
                key = (k, o + int(i))
                seen[key] = max(seen.get(key, 0.0), float(pen[i]))

    def keep_planar(self) -> int:
        """Nothing to remove: the motion is planar by construction.

        Returns
        -------
        int, 0.
        """
        return 0

    def close(self) -> None:
        return None
