"""Coupling between vehicles: each vehicle's formation error from its reaction neighbours.

Pure numpy over (N, D) arrays; it must not run the controller, decide roles or change the
topology (executor/level2/topology.py does that) — it only turns a topology into errors.

Reading (ours; the paper defines the local formation error but not how several reaction
nodes combine): the desired position of vehicle i is the weighted mean, over its reaction
nodes, of where each node says i should be: neighbour j says p_j - slot_j + slot_i, the
virtual reference point says ref_p + slot_i, an extra (Level 2) node k says
extra_target_k + extra_disp_k. Weights are W[i, j], w_ref[i] and extra_w[k]. A vehicle
left with no reaction node at all tracks the virtual reference point (weight 1).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["Coupling", "formation_error", "coupling_matrix"]

def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Coupling:
    """Who reacts to whom, with which weight.

    ids : vehicle ids; array row i <-> ids[i].
    W : (N, N) float array, W[i, j] >= 0 is the weight with which vehicle i reacts to j.
    w_ref : (N,) float array, weight of the virtual reference point in i's error (> 0 for
        the reference vehicle; also > 0 for any vehicle with no reaction node).
    rv : row index of the reference vehicle.
    """

    ids: tuple[int, ...]
    W: np.ndarray
    w_ref: np.ndarray
    rv: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "ids", tuple(int(i) for i in self.ids))
        object.__setattr__(self, "W", _ro(self.W))
        object.__setattr__(self, "w_ref", _ro(self.w_ref))
        n = len(self.ids)
        if self.W.shape != (n, n) or self.w_ref.shape != (n,):
            raise ValueError(f"W must be ({n}, {n}) and w_ref ({n},); got "
                             f"{self.W.shape}, {self.w_ref.shape}")
        if np.any(self.W < 0) or np.any(self.w_ref < 0) or np.any(np.diag(self.W) != 0):
            raise ValueError("weights must be >= 0 and W must have a zero diagonal")
        if n and not 0 <= self.rv < n:
            raise ValueError(f"rv index {self.rv} out of range for {n} vehicles")

    @property
    def n(self) -> int:
        return len(self.ids)

    @cached_property
    def csr(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """W in compressed sparse rows for the compiled control step: ptr (N + 1,) int64,
        idx (E,) int64 column indices, wt (E,) float64 weights (row i: whom i reacts to)."""
        rows, cols = np.nonzero(self.W)
        ptr = np.zeros(self.n + 1, np.int64)
        np.cumsum(np.bincount(rows, minlength=self.n), out=ptr[1:])
        return (ptr, np.ascontiguousarray(cols, np.int64),
                np.ascontiguousarray(self.W[rows, cols], float))

    @cached_property
    def row_weight(self) -> np.ndarray:
        """(N,) sum over j of W[i, j]."""
        return self.W.sum(axis=1)

    def index(self, vid: int) -> int:
        """Row of vehicle id ``vid``.

        Parameters
        ----------
        vid : int, a vehicle id.

        Returns
        -------
        int, its row (its position in ``ids``).

        Raises
        ------
        KeyError : ``vid`` is not a vehicle of this coupling.
        """
        try:
            return self.ids.index(int(vid))
        except ValueError:
            raise KeyError(f"unknown vehicle id {vid}") from None

    @classmethod
    def from_topology(cls, ids: Iterable[int], edges: Iterable[tuple[int, int]],
                      reference_vehicle: int,
                      weights: Mapping[tuple[int, int], float] | None = None,
                      ref_weight: float = 1.0) -> Coupling:
        """Build from (src, dst) edges meaning dst reacts to src ("a->b": b reacts to a).

        Parameters
        ----------
        ids : vehicle ids, in row order.
        edges : (src, dst) id pairs; "a<->b" is the two pairs (a, b) and (b, a).
        reference_vehicle : id of the RV; it tracks the virtual reference point with
            weight ``ref_weight`` besides its reaction edges.
        weights : optional weight per (src, dst) edge (default 1).
        ref_weight : float, weight of the virtual reference point in the RV's error
            (default 1.0).

        Returns
        -------
        Coupling; a vehicle with no reaction edge tracks the reference point with weight 1.

        Raises
        ------
        ValueError : duplicate or unknown id, self-loop, non-positive weight, or
            ``reference_vehicle`` not among ``ids``.
        """
        ids = tuple(int(i) for i in ids)
        pos = {vid: k for k, vid in enumerate(ids)}
        if len(pos) != len(ids):
            raise ValueError(f"duplicate vehicle ids in {ids}")
        n = len(ids)
        W = np.zeros((n, n))
        for src, dst in edges:
            if src not in pos or dst not in pos:
                raise ValueError(f"edge {src}->{dst} names an unknown vehicle")
            if src == dst:
                raise ValueError(f"edge {src}->{dst} is a self-loop")
            w = 1.0 if weights is None else float(weights.get((src, dst), 1.0))
            if not w > 0:
                raise ValueError(f"edge {src}->{dst} weight must be > 0, got {w}")
            W[pos[dst], pos[src]] = w
        if reference_vehicle not in pos:
            raise ValueError(f"reference vehicle {reference_vehicle} is not a vehicle")
        rv = pos[reference_vehicle]
        w_ref = np.zeros(n)
        w_ref[rv] = ref_weight
        return cls(ids, W, _orphans_track_reference(W, w_ref), rv)

    def without(self, index: int | Iterable[int] | np.ndarray) -> Coupling:
        """The coupling with vehicle row(s) ``index`` removed from the graph.

        Rows and columns are zeroed (array shapes and row order are kept); a vehicle that
        loses its last reaction node tracks the virtual reference point. A removed RV
        keeps its index in ``rv``: choosing a new RV is executor/level2/topology.py's job.

        Parameters
        ----------
        index : int, iterable of int or int array, the row(s) to remove.

        Returns
        -------
        Coupling with the same ``ids`` and ``rv``; removed rows have zero weights and w_ref 0.
        """
        idx = np.atleast_1d(np.asarray(index, dtype=int))
        W = np.array(self.W)
        w_ref = np.array(self.w_ref)
        W[idx, :] = 0.0
        W[:, idx] = 0.0
        w_ref[idx] = 0.0
        keep = np.ones(self.n, bool)
        keep[idx] = False
        w_ref = np.where(keep, _orphans_track_reference(W, w_ref), 0.0)
        return Coupling(self.ids, W, w_ref, self.rv)

    def with_reference_vehicle(self, index: int, ref_weight: float = 1.0) -> Coupling:
        """The same graph with row ``index`` as the RV (tracking the reference point).

        Only the RV ``index`` and vehicles left with no reaction node keep a reference weight;
        vehicles with no weight at all (removed ones) stay at w_ref 0.

        Parameters
        ----------
        index : int, row of the vehicle that becomes the RV.
        ref_weight : float, its weight on the virtual reference point (default 1.0).

        Returns
        -------
        Coupling with the same ``ids`` and ``W``, ``rv`` = ``index`` and a rebuilt ``w_ref``.
        """
        w_ref = np.zeros(self.n)
        w_ref[index] = ref_weight
        alive = (self.W.sum(axis=1) + self.W.sum(axis=0) + self.w_ref) > 0
        alive[index] = True
        w_ref = np.where(alive, _orphans_track_reference(self.W, w_ref), 0.0)
        return Coupling(self.ids, self.W, w_ref, int(index))


def _orphans_track_reference(W: np.ndarray, w_ref: np.ndarray) -> np.ndarray:
    out = np.array(w_ref, dtype=float)
    orphan = (W.sum(axis=1) + out) <= 0
    out[orphan] = 1.0
    return out


def coupling_matrix(c: Coupling, external: np.ndarray | None = None) -> np.ndarray:
    """M (N, N) with e = M p when every slot, the reference point and external nodes are 0.

    M = I - W / tot with tot the row sum of W plus w_ref plus ``external``. Rows of vehicles
    with no weight at all (removed vehicles) are identity rows (they are not controlled by
    the formation; their own loop is the single-vehicle loop).

    Parameters
    ----------
    c : the coupling.
    external : (N,) float array, total weight of exogenous reaction nodes (UOs) per
        vehicle; it enlarges the denominator of the weighted mean (default None: zeros).

    Returns
    -------
    (N, N) float array, the coupling matrix M.
    """
    ext = np.zeros(c.n) if external is None else np.asarray(external, float)
    tot = c.W.sum(axis=1) + c.w_ref + ext
    safe = np.where(tot > 0, tot, 1.0)
    return np.eye(c.n) - c.W / safe[:, None]


def formation_error(c: Coupling, p: np.ndarray, v: np.ndarray, slot: np.ndarray,
                    slot_v: np.ndarray, ref_p: np.ndarray, ref_v: np.ndarray, *,
                    extra_i: np.ndarray | None = None,
                    extra_target: np.ndarray | None = None,
                    extra_target_v: np.ndarray | None = None,
                    extra_disp: np.ndarray | None = None,
                    extra_w: np.ndarray | None = None,
                    active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Formation error e = p - p_des and its rate, for every vehicle at once (one call of
    the compiled kernel the control stage runs, executor/control/kernels.py).

    Parameters
    ----------
    c : the coupling.
    p, v : (N, 2) float arrays [m], [m/s] — positions and velocities.
    slot, slot_v : (N, 2) float arrays [m], [m/s] — each vehicle's desired displacement
        from the formation origin in the world frame, R(heading) (offset_i - offset_rv),
        and its rate.
    ref_p, ref_v : (2,) float arrays [m], [m/s] — the virtual reference point (where the
        RV should be) and its velocity.
    extra_i : (K,) int array — vehicle rows that react to an extra point (Level 2).
    extra_target, extra_target_v : (K, 2) float arrays [m], [m/s] — that point and its
        velocity (zeros when omitted).
    extra_disp : (K, 2) float array [m] — the vehicle wants to be at target + disp.
    extra_w : (K,) float array — weights (1 when omitted).
    active : (N,) bool array — inactive vehicles are nobody's reaction node, get e = 0.

    Returns
    -------
    e, e_dot : (N, 2) float arrays [m], [m/s].
    """
    from executor.control.kernels import formation_error as kernel

    n = c.n
    As = np.zeros((n, 6))
    As[:, 0:2] = p
    As[:, 3:5] = v
    k = 0 if extra_i is None else len(extra_i)
    ex_f = np.zeros((k, 9))
    ex_i = np.zeros(0, np.int64)
    if k:
        ex_f[:, 0:2] = extra_target
        if extra_target_v is not None:
            ex_f[:, 2:4] = extra_target_v
        if extra_disp is not None:
            ex_f[:, 4:6] = extra_disp
        ex_f[:, 6] = 1.0 if extra_w is None else extra_w
        order = np.argsort(np.asarray(extra_i), kind="stable")     # the kernel walks rows
        ex_i, ex_f = np.ascontiguousarray(np.asarray(extra_i)[order], np.int64), ex_f[order]
    ptr, idx, wt = c.csr
    act = np.ones(n, bool) if active is None else np.ascontiguousarray(active, bool)
    e, ed = np.zeros((n, 2)), np.zeros((n, 2))
    kernel(0, As, np.zeros((0, 0, 4)), np.asarray(slot, float).reshape(1, n, 2),
           np.asarray(slot_v, float).reshape(1, n, 2),
           np.asarray(ref_p, float).reshape(1, 2), np.asarray(ref_v, float).reshape(1, 2),
           ptr, idx, wt, np.ascontiguousarray(c.w_ref, float), -1, act,
           np.zeros(len(idx), bool), ex_i, ex_f, e, ed)
    return e, ed
