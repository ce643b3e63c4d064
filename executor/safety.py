"""Safety counted from positions: danger-area entries (episodes), separations, obstacle clearance.

Pure numpy over (N, 2) arrays; used by the runtime every control step AND by the tests on
trajectory.csv (an independent recount). Must not import pybullet (contacts are world.py's).

Definitions (SPEC Sec. 1, Sec. II-B of the paper):

* a *danger entry* between objects i and j (at least one a controlled vehicle) starts when
  the centre distance becomes < danger_radius_i + radius_j for a controlled vehicle i (the
  body of j enters i's danger disc); with both controlled the larger of the two bounds
  applies. An *obstacle entry* starts when an obstacle comes within the danger radius of a
  controlled vehicle's centre. Entries are counted as episodes: one per rising edge.
* *separation* of a pair = centre distance - radius_i - radius_j (surface gap) [m];
  *obstacle clearance* = distance from the vehicle's centre to the obstacle - radius [m].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np


#: With speed bounds, the minimum obstacle clearance is tracked exactly below this value [m]
#: (above it, obstacle queries are skipped and the reported minimum is a sampled one).
CLEARANCE_EXACT_BELOW_M = 3.0

#: Up to this many pairs (about 100 objects) pair differences are one dense product D p
#: (D: (pairs, N) of +1 / -1; 0.7 us for 3 vehicles, 10 us for 50 against 1.8 / 27 us by
#: fancy indexing), above it p[i] - p[j].
DENSE_PAIRS_MAX = 5000


@dataclass(frozen=True)
class ObstacleGeometry:
    """All map obstacles stacked for vectorised distance queries.

    circles : (C, 3) float array [m] — x, y, r.  circle_ob : (C,) int obstacle index.
    edges_a, edges_b : (E, 2) float arrays [m] — polygon / box edges.  edge_ob : (E,) int.
    n : number of obstacles.
    """

    circles: np.ndarray
    circle_ob: np.ndarray
    edges_a: np.ndarray
    edges_b: np.ndarray
    edge_ob: np.ndarray
    n: int

    @classmethod
    def from_obstacles(cls, obstacles: Sequence) -> "ObstacleGeometry":
        circ, cob, ea, eb, eob = [], [], [], [], []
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
        a, b = self.edges_a, self.edges_b
        ab = b - a
        object.__setattr__(self, "_ax", a[:, 0].copy())
        object.__setattr__(self, "_ay", a[:, 1].copy())
        object.__setattr__(self, "_by", b[:, 1].copy())
        object.__setattr__(self, "_abx", ab[:, 0].copy())
        object.__setattr__(self, "_aby", ab[:, 1].copy())
        object.__setattr__(self, "_inv", 1.0 / np.maximum((ab * ab).sum(-1), 1e-300))
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(ab[:, 1] != 0, ab[:, 0] / np.where(ab[:, 1] != 0, ab[:, 1], 1.0), 0.0)
        object.__setattr__(self, "_slope", slope)
        obs = np.unique(self.edge_ob)
        object.__setattr__(self, "_poly_obs", obs)
        object.__setattr__(self, "_starts", np.searchsorted(self.edge_ob, obs))

    def distances(self, p: np.ndarray) -> np.ndarray:
        """Signed distance (N, n_obstacles) [m] from points ``p`` (N, 2) to each obstacle
        (< 0 inside)."""
        p = np.asarray(p, float)
        out = np.empty((len(p), self.n))
        px, py = p[:, 0:1], p[:, 1:2]
        if len(self.circles):
            c = self.circles
            out[:, self.circle_ob] = np.hypot(px - c[:, 0], py - c[:, 1]) - c[:, 2]
        if len(self._ax):
            apx = px - self._ax
            apy = py - self._ay
            t = (apx * self._abx + apy * self._aby) * self._inv
            np.clip(t, 0.0, 1.0, out=t)
            d = np.hypot(apx - t * self._abx, apy - t * self._aby)      # (N, E)
            # even-odd crossing test per obstacle (edges whose y-span holds the point)
            cross = ((self._ay > py) != (self._by > py)) & (px < self._ax + apy * self._slope)
            dmin = np.minimum.reduceat(d, self._starts, axis=1)
            odd = np.add.reduceat(cross, self._starts, axis=1, dtype=np.int64) & 1
            out[:, self._poly_obs] = np.where(odd == 1, -dmin, dmin)
        return out


@dataclass
class Episode:
    """A danger entry: ``t`` [s], ``a`` / ``b`` object ids (``b`` = -1 - k for obstacle k),
    ``distance`` [m] at entry (centre distance, or obstacle distance from the centre)."""

    t: float
    a: int
    b: int
    distance: float


@dataclass
class SafetyMonitor:
    """Incremental danger-entry counter for N objects.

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
    """

    ids: np.ndarray
    radius: np.ndarray
    danger_radius: np.ndarray
    obstacles: ObstacleGeometry | None = None
    max_speed: np.ndarray | None = None
    episodes: list[Episode] = field(default_factory=list)
    min_separation_m: float = float("inf")
    min_obstacle_clearance_m: float = float("inf")

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, int)
        self.radius = np.asarray(self.radius, float)
        self.danger_radius = np.asarray(self.danger_radius, float)
        n = len(self.ids)
        ctrl = self.danger_radius > 0
        # pair bound: max over the controlled members of danger_i + radius_j
        b1 = np.where(ctrl[:, None], self.danger_radius[:, None] + self.radius[None, :], 0.0)
        self._bound = np.maximum(b1, b1.T)
        self._rsum = self.radius[:, None] + self.radius[None, :]
        iu = np.triu_indices(n, 1)
        self._iu = iu
        self._pair_bound = self._bound[iu]
        self._pair_rsum = self._rsum[iu]
        self._pair_in = np.zeros(len(iu[0]), bool)
        self._pair_any = False
        # pair differences as one product: q = D p, D (pairs, N) with +1 / -1 entries
        npair = len(iu[0])
        self._D = None
        if npair <= DENSE_PAIRS_MAX:
            self._D = np.zeros((npair, n))
            self._D[np.arange(npair), iu[0]] = 1.0
            self._D[np.arange(npair), iu[1]] = -1.0
        # squared centre distance below which a pair needs the full check (danger bound or
        # a new minimum separation); refreshed whenever the minimum changes
        self._pair_lim2 = np.full(npair, np.inf)
        self._Ds = np.zeros_like(self._D) if self._D is not None else None  # D / lim (0: lim inf)
        self._ones = np.ones(2)
        self._ob_in = np.zeros((n, self.obstacles.n if self.obstacles else 0), bool)
        self._ctrl = ctrl
        self._all_ctrl = bool(ctrl.all())
        self._ob_any = False
        self._next_obstacle_check = -np.inf
        if self.max_speed is not None:
            self.max_speed = np.broadcast_to(np.asarray(self.max_speed, float), (n,)).copy()

    def update(self, t: float, p: np.ndarray, present: np.ndarray | None = None) -> list[Episode]:
        """Check positions ``p`` (N, 2) [m] at time ``t`` [s]; ``present`` (N,) bool masks
        objects not in the world yet. Returns the episodes that start now."""
        new: list[Episode] = []
        i, j = self._iu
        if len(i) and present is None:
            # cheap screen: nothing changes unless a pair is inside its danger bound or
            # closer than the running minimum separation (then the full check below runs)
            if self._D is not None:
                q = self._Ds @ p                    # (p_i - p_j) / lim
                q *= q
                s = q @ self._ones
                hit = (min(s.tolist()) if len(s) <= 64 else float(s.min())) < 1.0
            else:
                q = p[i] - p[j]
                q *= q
                hit = bool((q.sum(axis=1) < self._pair_lim2).any())
            if not hit:
                if self._pair_any:
                    self._pair_in[:] = False
                    self._pair_any = False
                i = ()
        if len(i):
            q = p[i] - p[j]
            d = np.hypot(q[:, 0], q[:, 1])
            if present is None:
                inside = d < self._pair_bound
                m = float((d - self._pair_rsum).min())
            else:
                live = present[i] & present[j]
                inside = live & (d < self._pair_bound)
                m = float(np.where(live, d - self._pair_rsum, np.inf).min())
            if m < self.min_separation_m:
                self.min_separation_m = m
            start = inside > self._pair_in
            if start.any():
                for k in np.flatnonzero(start):
                    new.append(Episode(float(t), int(self.ids[i[k]]), int(self.ids[j[k]]), float(d[k])))
            self._pair_in = inside
            self._pair_any = bool(inside.any())
            # the danger bound with a margin (the screen errs on the safe side); the minimum
            # separation without one (a pair staying at the minimum does not re-trigger)
            lim = np.maximum(self._pair_bound * (1.0 + 1e-9),
                             self.min_separation_m + self._pair_rsum)
            self._pair_lim2 = lim * lim
            if self._D is not None:
                self._Ds = self._D / np.maximum(lim, 1e-12)[:, None]
        if self.obstacles is not None and self.obstacles.n and t >= self._next_obstacle_check:
            dob = self.obstacles.distances(p)                      # (N, M)
            if present is None and self._all_ctrl:
                self._obstacles_lean(t, dob, new)
                self.episodes.extend(new)
                return new
            ctrl = self._ctrl if present is None else (self._ctrl & present)
            clear = np.where(ctrl[:, None], dob - self.radius[:, None], np.inf)
            m = float(clear.min())
            if m < self.min_obstacle_clearance_m:
                self.min_obstacle_clearance_m = m
            self._obstacle_entries(t, ctrl[:, None] & (dob < self.danger_radius[:, None]), dob, new)
            self._next_check(t, np.where(ctrl, dob.min(axis=1), np.inf))
        self.episodes.extend(new)
        return new

    def _obstacles_lean(self, t: float, dob: np.ndarray, new: list[Episode]) -> None:
        """The obstacle part of :meth:`update` when every object is a present, controlled
        vehicle: the same numbers from the per-vehicle nearest distance ``dob.min(1)``
        (the full (N, M) test runs only while some vehicle is inside a danger radius)."""
        dmin = dob.min(axis=1)                                     # (N,)
        m = float((dmin - self.radius).min())
        if m < self.min_obstacle_clearance_m:
            self.min_obstacle_clearance_m = m
        if self._ob_any or bool((dmin < self.danger_radius).any()):
            self._obstacle_entries(t, dob < self.danger_radius[:, None], dob, new)
        self._next_check(t, dmin)

    def _obstacle_entries(self, t: float, inside: np.ndarray, dob: np.ndarray,
                          new: list[Episode]) -> None:
        """Start an episode for every (vehicle, obstacle) pair newly inside a danger radius."""
        start = inside & ~self._ob_in
        if start.any():
            for a, k in zip(*np.nonzero(start)):
                new.append(Episode(float(t), int(self.ids[a]), -1 - int(k), float(dob[a, k])))
        self._ob_in = inside
        self._ob_any = bool(inside.any())

    def _next_check(self, t: float, dmin: np.ndarray) -> None:
        """Skip the obstacle query while no vehicle (nearest obstacle distance ``dmin``, inf
        for those not checked) can have come closer than both its danger radius and the
        running minimum clearance (exact, not sampled)."""
        if self.max_speed is None:
            return
        thr = np.maximum(self.danger_radius,
                         self.radius + min(self.min_obstacle_clearance_m, CLEARANCE_EXACT_BELOW_M))
        g = float(np.min((dmin - thr) / self.max_speed))
        self._next_obstacle_check = t + g - 1e-9 if g > 0 else -np.inf

    @property
    def count(self) -> int:
        return len(self.episodes)


def recount(t: np.ndarray, ids: np.ndarray, xy: np.ndarray, radius: dict[int, float],
            danger_radius: dict[int, float], obstacles: Sequence = ()) -> SafetyMonitor:
    """Recount danger entries from logged rows (e.g. trajectory.csv).

    Parameters
    ----------
    t : (R,) float array [s]; ids : (R,) int array; xy : (R, 2) float array [m] — one row
        per object per logged step, rows of one step contiguous.
    radius, danger_radius : id -> [m] (danger radius 0 or absent for UOs).
    obstacles : the map's obstacles.

    Returns the monitor after every logged step (``.episodes``, ``.min_separation_m``,
    ``.min_obstacle_clearance_m``).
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
