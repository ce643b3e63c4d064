"""Map obstacles and bounds as Level 2 sees them: static objects to keep clear of.

Level 1 keeps the formation's *slots* clear of the map; Level 2's predictive side-step, its
squeeze resolution and the last-resort evasion move vehicles off their slots, so they must
know the map too. :class:`ObstacleField` holds the map as elements (module
executor/level2/obstacle_kernels.py documents the table): every circle, every polygon / box edge
(the same geometry as the safety monitor's ``executor.sim.safety.ObstacleGeometry``) and the map
bounds as four half-planes. Elements never move and never react; a vehicle keeps its centre
``danger_radius + margin`` from them, exactly like the safety monitor's obstacle entries
(an obstacle within the danger radius of a controlled vehicle's centre).

Used by executor/level2/predictive.py (the side-step rule of ``limit_sidesteps``, whose
kernel the policy calls through ``kernels._sidesteps_clear``; ``path_deficits`` in
``resolve_squeezes``) and executor/level2/evasion.py. The geometry runs in the compiled
kernels of executor/level2/obstacle_kernels.py (tests/level2/reference_kernels.py holds plain numpy
definitions the tests compare with). Only vehicles with an element within reach pay
anything; a map whose bounds are far from the fleet costs one bounding-box test per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: the side-step keeps the vehicle's centre this far beyond its danger radius from every
#: element [m] (the evasion's EVADE_MARGIN_M: the two agree on what is clear)
SIDESTEP_MARGIN_M = 0.10
#: sample step of the side-step's free-distance rays [m] (a step is shortened by at most this)
SIDESTEP_RAY_STEP_M = 0.05
#: cost of a step's length against the gap it leaves unopened [m per m]: the other side of
#: the intruder's track, which needs a longer step, wins only when it opens clearly more of
#: the gap (tests/level2/test_obstacles.py ``test_sidestep_keeps_a_small_deficit``)
SIDESTEP_LENGTH_COST = 0.2

#: labels of the four bound half-planes (element label -1 - k)
BOUND_NAMES = ("xmin", "ymin", "xmax", "ymax")

def _kernels() -> Any:
    """executor.level2.obstacle_kernels (numba), imported on first use."""
    from executor.level2 import obstacle_kernels

    return obstacle_kernels


@dataclass(frozen=True)
class ObstacleField:
    """The map as Level 2's static elements.

    E : (M, 6) float element table (executor/level2/obstacle_kernels.py).
    label : (M,) int, the map obstacle index of each element (>= 0), or -1 - k for bound k
        of ``BOUND_NAMES``.
    bounds : (xmin, ymin, xmax, ymax) [m].
    n_obstacles : number of map obstacles (0: only the bounds).
    """

    E: np.ndarray
    label: np.ndarray
    bounds: tuple[float, float, float, float]
    n_obstacles: int
    _inner: tuple = field(default=(), repr=False, compare=False)

    @classmethod
    def from_map(cls, mp: Any) -> ObstacleField:
        """From a ``formats.maps.Map``: its obstacles (circles; polygon and box edges) and
        its bounds.

        Parameters
        ----------
        mp : formats.maps.Map (its ``bounds`` (xmin, ymin, xmax, ymax) [m] and its
            ``obstacles``, none when missing).

        Returns
        -------
        ObstacleField, with a read-only ``E``: circles, then edges of nonzero length, then the
        four bound half-planes.
        """
        from executor.sim.safety import ObstacleGeometry

        g = ObstacleGeometry.from_obstacles(tuple(getattr(mp, "obstacles", ()) or ()))
        rows, lab = [], []
        for (cx, cy, r), k in zip(g.circles.tolist(), g.circle_ob.tolist()):
            rows.append((0.0, cx, cy, r, 0.0, 0.0))
            lab.append(k)
        for (ax, ay), (bx, by), k in zip(g.edges_a.tolist(), g.edges_b.tolist(),
                                         g.edge_ob.tolist()):
            ex, ey = bx - ax, by - ay
            ee = ex * ex + ey * ey
            if ee > 0.0:
                rows.append((1.0, ax, ay, ex, ey, ee))
                lab.append(k)
        x0, y0, x1, y1 = (float(b) for b in mp.bounds)
        for k, row in enumerate(((1.0, 0.0, x0), (0.0, 1.0, y0), (-1.0, 0.0, -x1),
                                 (0.0, -1.0, -y1))):
            rows.append((2.0, *row, 0.0, 0.0))
            lab.append(-1 - k)
        E = np.ascontiguousarray(np.array(rows, float).reshape(-1, 6))
        E.flags.writeable = False
        return cls(E, np.array(lab, np.int64), (x0, y0, x1, y1), int(g.n))

    def label_text(self, e: int) -> int | str:
        """Event label of element e: the map obstacle index, or the bound's name.

        Parameters
        ----------
        e : int, element row of ``E``.

        Returns
        -------
        int, the map obstacle index (>= 0), or str, the bound's name in ``BOUND_NAMES``.
        """
        k = int(self.label[int(e)])
        return k if k >= 0 else BOUND_NAMES[-1 - k]

    def near(self, p: np.ndarray, act: np.ndarray, reach: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Elements within ``reach`` (N,) [m] of each active vehicle (``act`` (N,) bool) at
        ``p`` (N, 2) [m]: (starts (N + 1,), elem, f_e(p_i)) in CSR form, or None when no
        vehicle has one. Without map obstacles a bounding-box test of the fleet decides
        first (the usual case costs nothing else).

        Parameters
        ----------
        p : (N, 2) float array [m], vehicle positions.
        act : (N,) bool array, the vehicles to search for.
        reach : float or (N,) float array [m], the distance within which an element counts.

        Returns
        -------
        None when no active vehicle has an element within its reach, else (starts, elem,
        dist):
        starts : (N + 1,) int64 array, vehicle i's entries are starts[i]:starts[i + 1].
        elem : (K,) int64 array, element rows of ``E``, ascending per vehicle.
        dist : (K,) float array [m], f_e(p_i) of each entry.
        """
        p = np.ascontiguousarray(p, float)
        act = np.ascontiguousarray(act, bool)
        reach = np.asarray(reach, float)
        if reach.shape != act.shape:
            reach = np.broadcast_to(reach, act.shape)
        reach = np.ascontiguousarray(reach)
        if not act.any():
            return None
        k = _kernels()
        if self.n_obstacles == 0 and k.inside_bounds(p, act, reach, *self.bounds):
            return None
        starts, elem, dist = k.near_elements(p, act, reach, self.E)
        if not len(elem):
            return None
        return starts, elem, dist


# ============================================================ the side-step


def limit_sidesteps(p: np.ndarray, v_move: np.ndarray, i: np.ndarray, step: np.ndarray,
                    gap: np.ndarray, t_close: np.ndarray, danger: np.ndarray,
                    s_time: np.ndarray, near: tuple[np.ndarray, np.ndarray, np.ndarray],
                    field_: ObstacleField) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The predictive side-steps, kept clear of the map.

    A predictive reaction of vehicle i asks for a side-step s (its desired point minus p_i)
    across the intruder's relative motion, of length gap - miss (miss: the predicted
    closest-approach distance, gap: the distance it wants). The step is kept unless it
    brings the vehicle within ``danger_i + SIDESTEP_MARGIN_M`` of an element. The free
    distance along a direction is measured by rays sampled every ``SIDESTEP_RAY_STEP_M``
    from the vehicle's position now, half-way to the closest approach and at it (p_i +
    v_move t, t = 0, t_close / 2, t_close): an island ahead counts where the vehicle will
    pass it. A blocked step becomes the better of two:

    * the same side, as far as is free (a gap deficit is left: the intruder passes closer
      than wanted, the gap's margin over the danger bound absorbs part of it);
    * the other side of the intruder's track, which needs gap + miss, counted only as far
      as the vehicle can get in time (``s_time``: what the reaction's feed-forward
      delivers by the closest approach): half of it leaves the vehicle in the path.

    Cost = gap deficit left + ``SIDESTEP_LENGTH_COST`` x step length; ties keep the same
    side. Against an intruder aimed at the vehicle (miss ~ 0) next to an island this picks
    the open side; in a canal too narrow for the full step, the bank's side as far as it is
    free. A step along the relative motion (braking against a head-on or an overtaking
    intruder) changes the miss not at all, and one at an angle only by its component
    across it, so these two directions are the only ones that matter: against a crossing
    intruder the other side *is* braking (or speeding up), since the step is across the
    relative motion, not the vehicle's.

    Parameters
    ----------
    p, v_move : (N, 2) float [m], [m/s], vehicle positions and the velocities the
        prediction assumed.
    i : (K,) int, vehicle of each side-step; step : (K, 2) float [m], the side-steps.
    gap : (K,) float [m], the distance each wants; t_close : (K,) float [s], time to the
        closest approach (capped at the horizon); s_time : (K,) float [m], the step the
        vehicle can make by then.
    danger : (N,) float [m]. near : ``ObstacleField.near``'s CSR (not None).

    Returns
    -------
    (step (K, 2) float [m] to take, blocked (K,) bool: the gap cannot be opened, label (K,)
    int: the element that stopped the plain step or -1).
    """
    starts, elem, _ = near
    K = len(i)
    out = np.zeros((K, 2))
    blocked = np.zeros(K, bool)
    label = np.full(K, -1, np.int64)
    if not K:
        return out, blocked, label
    R = np.ascontiguousarray(danger, float) + SIDESTEP_MARGIN_M
    args = (np.ascontiguousarray(p, float), np.ascontiguousarray(v_move, float),
            np.ascontiguousarray(i, np.int64), np.ascontiguousarray(step, float),
            np.ascontiguousarray(gap, float), np.ascontiguousarray(t_close, float), R,
            np.ascontiguousarray(s_time, float), starts, elem, field_.E,
            SIDESTEP_RAY_STEP_M, SIDESTEP_LENGTH_COST, out,
            blocked, label)
    _kernels().sidesteps(*args)
    return out, blocked, label


def path_deficits(field_: ObstacleField, elems: np.ndarray, limit: np.ndarray,
                  path: np.ndarray) -> np.ndarray:
    """(C,) how far each of C sampled paths cuts into the map [m]: the largest
    limit[k] - f_{elems[k]}(path[c, t]) over its samples t and the elements k, at least 0.

    Parameters
    ----------
    field_ : ObstacleField, the map.
    elems : (K,) int array, element rows of ``field_.E``.
    limit : (K,) float array [m], the distance to keep from each.
    path : (C, T, 2) float array [m], C paths of T sampled positions.

    Returns
    -------
    (C,) float array [m], each path's deficit (0 for a path that keeps every limit).
    """
    return _kernels().path_deficits(field_.E, np.ascontiguousarray(elems, np.int64),
                                    np.ascontiguousarray(limit, float),
                                    np.ascontiguousarray(path, float))
