"""Safety counted from positions: danger-area entries (episodes), separations, obstacle clearance.

Arrays over (N, 2) positions, one compiled call per update (executor/sim/kernels.py); used by the
runtime every control step AND by the tests on trajectory.csv (an independent recount). Must
not import pybullet (contacts are world.py's).

Definitions (paper Sec. II-B):

* a *danger entry* between objects i and j (at least one a controlled vehicle) starts when
  the centre distance becomes < danger_radius_i + radius_j for a controlled vehicle i (the
  body of j enters i's danger disc); with both controlled the larger of the two bounds
  applies. An *obstacle entry* starts when an obstacle comes within the danger radius of a
  controlled vehicle's centre. Entries are counted as episodes: one per rising edge.
* *separation* of a pair = centre distance - radius_i - radius_j (surface gap) [m], kept
  per pair class: vehicle-vehicle (``min_separation_m``) and vehicle-UO
  (``min_vehicle_uo_gap_m``); UO-UO pairs are not monitored at all (neither has a danger
  disc, and their gap says nothing about the fleet's safety);
* *obstacle clearance* = distance from a vehicle's centre to the obstacle - its radius, the
  gap between the vehicle's surface and the obstacle [m] (``min_obstacle_clearance_m``,
  also named ``min_vehicle_obstacle_gap_m``).

A *vehicle* here is an object with a danger radius > 0: every vehicle body of a mission
(member, runaway, broken down, discarded, waiting to join); UOs have danger radius 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: With speed bounds, the minimum obstacle clearance is tracked exactly below this value [m]
#: (above it, obstacle queries are skipped and the reported minimum is a sampled one).
CLEARANCE_EXACT_BELOW_M = 3.0


def _kernels():
    """executor/sim/kernels.py (imports numba; loaded on first use, not at import time)."""
    from executor.sim import kernels

    return kernels


@dataclass(frozen=True)
class ObstacleGeometry:
    """All map obstacles stacked for vectorised distance queries.

    circles : (C, 3) float array [m] — x, y, r.  circle_ob : (C,) int obstacle index.
    edges_a, edges_b : (E, 2) float arrays [m] — polygon / box edges.  edge_ob : (E,) int
    (edges of one obstacle contiguous, in obstacle order).
    n : number of obstacles.
    """

    circles: np.ndarray
    circle_ob: np.ndarray
    edges_a: np.ndarray
    edges_b: np.ndarray
    edge_ob: np.ndarray
    n: int
    # the kernel layouts, set by __post_init__
    _k_circles: np.ndarray = field(init=False, repr=False, compare=False)
    _k_edges: np.ndarray = field(init=False, repr=False, compare=False)
    _k_polys: np.ndarray = field(init=False, repr=False, compare=False)

    @classmethod
    def from_obstacles(cls, obstacles: Sequence) -> ObstacleGeometry:
        """Stack a map's obstacles: circles as circles, boxes and polygons as the closed loops
        of their ``vertices``' edges.

        Parameters
        ----------
        obstacles : sequence of formats.maps obstacles (Circle, Box, Polygon).

        Returns
        -------
        ObstacleGeometry whose obstacle k is ``obstacles[k]``.
        """
        circ: list[tuple[float, float, float]] = []
        ea: list[np.ndarray] = []
        eb: list[np.ndarray] = []
        cob: list[int] = []
        eob: list[int] = []
        for k, ob in enumerate(obstacles):
            if getattr(ob, "kind", "") == "circle":
                circ.append((ob.center[0], ob.center[1], ob.radius))
                cob.append(k)
            else:
                v = np.asarray(ob.vertices, float)
                ea.extend(v)
                eb.extend(np.roll(v, -1, axis=0))
                eob.extend([k] * len(v))
        return cls(np.array(circ, float).reshape(-1, 3), np.array(cob, int),
                   np.array(ea, float).reshape(-1, 2), np.array(eb, float).reshape(-1, 2),
                   np.array(eob, int), len(obstacles))

    def __post_init__(self) -> None:
        # the kernel layouts (executor/sim/kernels.py): circles (C, 4) [x, y, r, obstacle],
        # edges (E, 7) [ax, ay, by, abx, aby, 1 / |ab|^2, dx/dy slope], polys (Q, 3)
        # [obstacle, first edge, end edge]
        a, b = self.edges_a, self.edges_b
        ab = b - a
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(ab[:, 1] != 0, ab[:, 0] / np.where(ab[:, 1] != 0, ab[:, 1], 1.0), 0.0)
        edges = np.column_stack([a[:, 0], a[:, 1], b[:, 1], ab[:, 0], ab[:, 1],
                                 1.0 / np.maximum((ab * ab).sum(-1), 1e-300), slope])
        obs, starts = np.unique(self.edge_ob, return_index=True)
        ends = np.r_[starts[1:], len(self.edge_ob)] if len(obs) else starts
        circles = np.column_stack([self.circles, self.circle_ob.astype(float)])
        object.__setattr__(self, "_k_circles", np.ascontiguousarray(circles, float).reshape(-1, 4))
        object.__setattr__(self, "_k_edges", np.ascontiguousarray(edges, float).reshape(-1, 7))
        polys = np.column_stack([obs, starts, ends])
        object.__setattr__(self, "_k_polys", np.ascontiguousarray(polys, np.int64).reshape(-1, 3))

    def distances(self, p: np.ndarray) -> np.ndarray:
        """Signed distance from points to each obstacle.

        Parameters
        ----------
        p : (N, 2) float array [m], the points.

        Returns
        -------
        (N, n) float array [m], distance of point i to obstacle k (< 0 inside).
        """
        p = np.ascontiguousarray(p, float).reshape(-1, 2)
        return _kernels().obstacle_distances(p, self._k_circles, self._k_edges, self._k_polys,
                                             self.n)


@dataclass
class Episode:
    """A danger entry: ``t`` [s], ``a`` / ``b`` object ids (``b`` = -1 - k for obstacle k),
    ``distance`` [m] at entry (centre distance, or obstacle distance from the centre)."""

    t: float
    a: int
    b: int
    distance: float


@dataclass(eq=False)
class SafetyMonitor:
    """Incremental danger-entry counter for N objects (one compiled call per update:
    executor/sim/kernels.py ``safety_update``).

    Parameters
    ----------
    ids : (N,) object ids (vehicles and UOs).
    radius : (N,) body radii [m].
    danger_radius : (N,) danger radii [m]; use 0 for objects that are not controlled
        vehicles (UOs) — their own disc is then not a danger area.
    obstacles : ObstacleGeometry or None.
    max_speed : (N,) upper bounds of the objects' speeds [m/s], or None. With bounds the
        obstacle query is skipped while no object can have reached its danger radius or
        beaten the minimum clearance (entries stay exact, and the minimum clearance is
        exact whenever it is below :data:`CLEARANCE_EXACT_BELOW_M`); without, it runs every
        update.

    Attributes
    ----------
    episodes : list of Episode, in order. min_separation_m (vehicle-vehicle),
    min_vehicle_uo_gap_m, min_obstacle_clearance_m (= min_vehicle_obstacle_gap_m) :
    running minima [m] (inf before any pair of the class / obstacle was checked).
    """

    ids: np.ndarray
    radius: np.ndarray
    danger_radius: np.ndarray
    obstacles: ObstacleGeometry | None = None
    max_speed: np.ndarray | None = None
    episodes: list[Episode] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, int)
        self.radius = np.asarray(self.radius, float)
        self.danger_radius = np.asarray(self.danger_radius, float)
        n = len(self.ids)
        if self.radius.shape != (n,) or self.danger_radius.shape != (n,):
            raise ValueError(f"radius and danger_radius must be ({n},)")
        ctrl = self.danger_radius > 0
        # pair bound: max over the controlled members of danger_i + radius_j
        b1 = np.where(ctrl[:, None], self.danger_radius[:, None] + self.radius[None, :], 0.0)
        bound = np.maximum(b1, b1.T)
        rsum = self.radius[:, None] + self.radius[None, :]
        # pair class, once: 0 vehicle-vehicle, 1 vehicle-UO, 2 UO-UO (not monitored: no
        # danger disc, no gap of the fleet's; dropped from the kernel's pair list)
        iu = np.triu_indices(n, 1)
        cls = 2 - ctrl[iu[0]].astype(int) - ctrl[iu[1]].astype(int)
        keep = cls < 2
        iu = (iu[0][keep], iu[1][keep])
        self._pairs = np.ascontiguousarray(np.column_stack(iu), np.int64).reshape(-1, 2)
        self._pair_f = np.ascontiguousarray(np.column_stack([bound[iu], rsum[iu], cls[keep]]),
                                            float).reshape(-1, 3)
        self._pair_in = np.zeros(len(iu[0]), bool)
        if self.max_speed is not None:
            self.max_speed = np.broadcast_to(np.asarray(self.max_speed, float), (n,)).copy()
            if np.any(self.max_speed <= 0):
                raise ValueError("max_speed must be > 0")
        speed = self.max_speed if self.max_speed is not None else np.zeros(n)
        self._obj_f = np.ascontiguousarray(np.column_stack([self.radius, self.danger_radius, speed]),
                                           float).reshape(n, 3)
        g = self.obstacles if self.obstacles is not None and self.obstacles.n else None
        n_ob = g.n if g is not None else 0
        g = g if g is not None else ObstacleGeometry.from_obstacles(())
        self._geom = (g._k_circles, g._k_edges, g._k_polys)
        self._ob_in = np.zeros((n, n_ob), bool)
        # [min vehicle-vehicle gap, min obstacle clearance, next obstacle check time, exact
        # below, min vehicle-UO gap]
        self._ms = np.array([np.inf, np.inf, -np.inf, CLEARANCE_EXACT_BELOW_M, np.inf])
        cap = max(1, len(iu[0]) + n * n_ob)          # every pair and (vehicle, obstacle) at once
        self._ep_i = np.zeros((cap, 2), np.int64)
        self._ep_d = np.zeros(cap)
        self._all = np.ones(n, bool)
        kernels = _kernels()
        self._update = kernels.safety_update
        from executor.packing import preload

        preload(self._update, 0.0, np.zeros((n, 2)), self._all, *self.kernel_state())

    @property
    def min_separation_m(self) -> float:
        """Smallest surface gap between two vehicles so far [m] (inf: no pair yet)."""
        return float(self._ms[0])

    @property
    def min_vehicle_uo_gap_m(self) -> float:
        """Smallest surface gap between a vehicle and a UO so far [m] (inf: no such pair
        present yet)."""
        return float(self._ms[4])

    @property
    def min_obstacle_clearance_m(self) -> float:
        """Smallest clearance of a vehicle to an obstacle so far [m]: centre distance to the
        obstacle - radius (exact below :data:`CLEARANCE_EXACT_BELOW_M` with speed bounds;
        inf without obstacles)."""
        return float(self._ms[1])

    @property
    def min_vehicle_obstacle_gap_m(self) -> float:
        """The vehicle surface to obstacle gap [m]: :attr:`min_obstacle_clearance_m`."""
        return float(self._ms[1])

    def kernel_state(self) -> tuple:
        """The arrays executor/sim/kernels.py's ``safety_update`` works on, after (t, p,
        present): the fused runtime step updates this monitor in place with them; call
        :meth:`collect` with its episode count afterwards.

        Returns
        -------
        tuple of 11 arrays, in order: pairs (P, 2) int64 (monitored pairs i < j), pair_f
        (P, 3) float [danger bound, radius sum, class], pair_in (P,) bool, obj_f (N, 3) float
        [radius, danger radius, max speed (0: no bound)], circles (C, 4), edges (E, 7) and
        polys (Q, 3) int64 (the obstacle layouts), ob_in (N, n_obstacles) bool, ms (5,) float
        [min vehicle-vehicle gap, min obstacle clearance, next obstacle check time, exact
        below, min vehicle-UO gap], ep_i (cap, 2) int64 and ep_d (cap,) float (the episode
        rows).
        """
        return (self._pairs, self._pair_f, self._pair_in, self._obj_f, *self._geom, self._ob_in,
                self._ms, self._ep_i, self._ep_d)

    def bind_kernel_state(self, arrays) -> None:
        """Use ``arrays`` as this monitor's state from now on.

        Parameters
        ----------
        arrays : iterable of 11 arrays, copies of :meth:`kernel_state` (same order, shapes and
            dtypes, C-contiguous: e.g. views into executor.packing.pack's buffers).
        """
        arrays = tuple(arrays)
        from executor.packing import check_replacement

        check_replacement(self.kernel_state(), arrays)
        (self._pairs, self._pair_f, self._pair_in, self._obj_f, c, e, q, self._ob_in, self._ms,
         self._ep_i, self._ep_d) = arrays
        self._geom = (c, e, q)

    def update(self, t: float, p: np.ndarray, present: np.ndarray | None = None) -> list[Episode]:
        """Check the objects' positions at one time.

        Parameters
        ----------
        t : float [s], the time.
        p : (N, 2) float array [m], positions in :attr:`ids` order.
        present : (N,) bool, False for objects not in the world yet (default all present).

        Returns
        -------
        list of Episode, the episodes that start now (also appended to :attr:`episodes`).

        Raises
        ------
        ValueError
            ``p`` or ``present`` has the wrong shape.
        """
        n = len(self.ids)
        p = np.asarray(p)
        if p.dtype != float or not p.flags.c_contiguous:
            p = np.ascontiguousarray(p, float)
        if p.shape != (n, 2):
            raise ValueError(f"positions must be ({n}, 2), got {p.shape}")
        if present is None:
            present = self._all
        else:
            present = np.ascontiguousarray(present, bool)
            if present.shape != (n,):
                raise ValueError(f"present must be ({n},), got {present.shape}")
        nep = self._update(float(t), p, present, self._pairs, self._pair_f, self._pair_in,
                           self._obj_f, *self._geom, self._ob_in, self._ms, self._ep_i, self._ep_d)
        return self.collect(t, nep) if nep else []

    def collect(self, t: float, count: int) -> list[Episode]:
        """Turn the first ``count`` kernel episode rows into Episode objects (appended to
        :attr:`episodes`).

        Parameters
        ----------
        t : float [s], the time of the update that wrote them.
        count : int, the episode count the kernel returned.

        Returns
        -------
        list of Episode, the new ones.
        """
        ids = self.ids.tolist()
        new = [Episode(float(t), ids[a], ids[b] if b >= 0 else b, float(d))
               for (a, b), d in zip(self._ep_i[:count].tolist(), self._ep_d[:count].tolist())]
        self.episodes.extend(new)
        return new

    @property
    def count(self) -> int:
        return len(self.episodes)


def recount(t: np.ndarray, ids: np.ndarray, xy: np.ndarray, radius: dict[int, float],
            danger_radius: dict[int, float], obstacles: Sequence = ()) -> SafetyMonitor:
    """Recount danger entries from logged rows (e.g. trajectory.csv).

    Parameters
    ----------
    t : (R,) float array [s], the row times; one row per object per logged step, rows of
        one step contiguous.
    ids : (R,) int array, the row object ids.
    xy : (R, 2) float array [m], the row positions.
    radius, danger_radius : dict id -> [m] (danger radius 0 or absent for UOs).
    obstacles : the map's obstacles (default none).

    Returns
    -------
    SafetyMonitor after every logged step (``.episodes``, ``.min_separation_m``,
    ``.min_vehicle_uo_gap_m``, ``.min_obstacle_clearance_m``), over the ids in sorted order.
    """
    t = np.asarray(t, float)
    ids = np.asarray(ids, int)
    xy = np.asarray(xy, float)
    uid = np.array(sorted(set(ids.tolist())), int)
    mon = SafetyMonitor(uid, np.array([radius[int(i)] for i in uid]),
                        np.array([danger_radius.get(int(i), 0.0) for i in uid]),
                        ObstacleGeometry.from_obstacles(obstacles) if len(obstacles) else None)
    col = {int(v): k for k, v in enumerate(uid)}
    times, first = np.unique(t, return_index=True)
    bounds = list(first[np.argsort(first)]) + [len(t)]
    p = np.zeros((len(uid), 2))
    for a, b in zip(bounds[:-1], bounds[1:]):
        present = np.zeros(len(uid), bool)
        rows = [col[int(v)] for v in ids[a:b]]
        p[rows] = xy[a:b]
        present[rows] = True
        mon.update(float(t[a]), p, present)
    return mon
