"""Fleet-level reactions of one control step: every vehicle's Algorithm 1/2 reaction
(paper mode) or the predictive extension's, for the whole fleet at once.

Pure functions over numpy arrays and frozen dataclasses; the work is done by the compiled
kernels of executor/level2/kernels.py (the pair search, the paper rule and the predictive
extension, 2-D). Must not import PyBullet or hold simulation state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

Edge = tuple[int, int]  # (src, dst): T^F_{src->dst}, dst reacts to src ("a->b" in a mission)

#: Keys of (vehicle row, object id) pairs: row * PAIR_ID_SPAN + object id (ids < 2^31).
PAIR_ID_SPAN = 1 << 31

@dataclass(frozen=True)
class Reactions:
    """Per-step reactions of the whole fleet, K entries (one per reacting pair).

    Attributes
    ----------
    i : (K,) int, index of the reacting vehicle.
    j : (K,) int, index of the intruder in the object arrays.
    target : (K, D) float [m], intruder position p_j used.
    disp : (K, D) float [m], where i wants to be relative to target: desired position of i
        is target + disp (paper mode: r_Vi * unit(p_i - p_j), i.e. i holds j at p_cross).
    w : (K,) float, weight of the reaction term (formation edges weigh 1).
    added : (K,) bool, True where T_{j->i} did not exist (a new edge); False where i
        already reacted to j: then the reaction REPLACES i's normal formation term for j
        (Alg. 1 lines 8-11, the desired position of j is moved, no new edge).
    target_v : (K, D) float [m/s], velocity to feed as the target's rate (paper mode: 0,
        the UO velocity is unknown; predictive: i's own velocity, the gap point moves with i).
    dist : (K,) float [m], current distance |p_j - p_i|.
    inside : (K,) bool, j is inside i's alert area now (|p_j - p_i| <= r_Vi).
    t_ca : (K,) float [s], predicted time to closest approach, not limited to the horizon
        (0 when receding, and in paper mode).
    miss : (K,) float [m], predicted smallest distance within the horizon, the trigger
        quantity (predictive: a reaction exists where miss < r_Vi (1 + margin) or j is
        inside; = dist in paper mode).
    """

    i: np.ndarray
    j: np.ndarray
    target: np.ndarray
    disp: np.ndarray
    w: np.ndarray
    added: np.ndarray
    target_v: np.ndarray
    dist: np.ndarray
    inside: np.ndarray
    t_ca: np.ndarray
    miss: np.ndarray

    def __len__(self) -> int:
        return int(self.i.shape[0])

    @classmethod
    def empty(cls, dim: int = 2) -> Reactions:
        """No reactions (one shared instance per dimension: its arrays are empty).

        Parameters
        ----------
        dim : int, number of coordinates D of ``target``, ``disp``, ``target_v`` (default 2).

        Returns
        -------
        Reactions with K = 0.
        """
        e = _EMPTY.get(dim)
        if e is None:
            e = _EMPTY[dim] = cls._empty(dim)
        return e

    @classmethod
    def _empty(cls, dim: int) -> Reactions:
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.intp)
        zd = np.zeros((0, dim))
        return cls(zi, zi.copy(), zd, zd.copy(), z, np.zeros(0, bool), zd.copy(), z.copy(),
                   np.zeros(0, bool), z.copy(), z.copy())

    def select(self, mask: np.ndarray) -> Reactions:
        """Subset of the entries where ``mask`` (K,) is True.

        Parameters
        ----------
        mask : (K,) bool array, the entries to keep.

        Returns
        -------
        Reactions, the kept entries in their order.
        """
        m = np.asarray(mask)
        return Reactions(*(getattr(self, f)[m] for f in _FIELDS))

    def desired(self) -> np.ndarray:
        """(K, D) float [m], target + disp: where each reaction wants vehicle i.

        Returns
        -------
        (K, D) float array [m], the desired position of vehicle i of each entry.
        """
        return self.target + self.disp

    def replaced_pairs(self, object_vehicle_index: np.ndarray) -> np.ndarray:
        """(R, 2) int (i, vehicle index of j) whose normal formation term is replaced.

        Parameters
        ----------
        object_vehicle_index : (M,) int array, vehicle index of each object row, or -1 for a
            UO.

        Returns
        -------
        (R, 2) int array, one row per entry with ``added`` False whose object is a vehicle,
        in entry order.
        """
        ov = np.asarray(object_vehicle_index)
        m = ~self.added & (ov[self.j] >= 0)
        return np.stack([self.i[m], ov[self.j[m]]], axis=1)


_EMPTY: dict[int, Reactions] = {}

_FIELDS = ("i", "j", "target", "disp", "w", "added", "target_v", "dist", "inside", "t_ca",
           "miss")


@dataclass(frozen=True)
class PredictiveParams:
    """Tuning of the predictive extension (mode="predictive"); defaults in docs/design.md,
    "The predictive extension".

    horizon_s : look-ahead for the closest approach [s].
    margin : the gap aimed at is r_Vi * (1 + margin).
    w_min, w_max : weight of a reaction whose closest approach is ``horizon_s`` away / now,
        when the predicted miss distance is at most ``full_depth`` * r_Vi; the weight then
        falls linearly to 0 as the miss distance grows to the gap radius (so a neighbour
        just inside the gap circle hardly disturbs the formation, and the weight is
        continuous where a reaction starts or ends).
    full_depth : see w_min, w_max (fraction of r_Vi).
    retreat : every intruder also moves i's gap point back, away from the intruder's
        current position, by ``retreat`` x the side-step (several intruders whose
        side-steps cancel still push i out of the squeeze). Default 0 (what the runtime's
        Level 2 scenarios are validated with, cooperative members by the paper rule); 1.5
        measured best in tests/level2's 20-vehicle / 10-UO harness where members also
        react predictively (0 danger entries in 60 seeds, vs 2 in 30 with 0).
    w_paper : weight of a reaction in mode="paper" (a formation edge weighs 1).
    """

    horizon_s: float = 3.0
    margin: float = 0.15
    w_min: float = 4.0
    w_max: float = 30.0
    full_depth: float = 0.5
    retreat: float = 0.0
    w_paper: float = 1.0


DEFAULT_PREDICTIVE = PredictiveParams()


#: lookup built from the last (E, 2) edge array seen by ``_existing_mask``: (n, shape,
#: dtype, the edges' bytes, lookup); reused while the caller passes equal edges (no sort
#: every step; equality is checked on the bytes, so an edited array is never stale)
_EDGE_LOOKUP: list[tuple[int, tuple, str, bytes, np.ndarray]] = []
#: up to this many vehicles the lookup is a dense (N, N) bool matrix (4 MB at 2048),
#: above it sorted int64 keys src * (n + 1) + dst searched with ``searchsorted``
EDGE_DENSE_MAX_N = 2048


def _edge_lookup(e: np.ndarray, n: int) -> np.ndarray:
    """(N, N) bool R[dst, src] (dst reacts to src) or sorted int64 keys src * (n + 1) + dst
    of (E, 2) vehicle-index (src, dst) edges; cached while the edges stay equal."""
    raw = e.tobytes()
    if _EDGE_LOOKUP:
        n0, s0, t0, b0, k0 = _EDGE_LOOKUP[0]
        if n0 == n and s0 == e.shape and t0 == e.dtype.str and b0 == raw:
            return k0
    e64 = e.reshape(-1, 2).astype(np.int64)
    if n <= EDGE_DENSE_MAX_N:
        look = np.zeros((n, n), dtype=bool)
        ok = (e64 >= 0).all(axis=1) & (e64 < n).all(axis=1)
        look[e64[ok, 1], e64[ok, 0]] = True
    else:
        look = np.sort(e64[:, 0] * (n + 1) + e64[:, 1])
    _EDGE_LOOKUP[:] = [(n, e.shape, e.dtype.str, raw, look)]
    return look


def _existing_mask(existing_edges: Any, n: int, ov: np.ndarray, i: np.ndarray,
                   j: np.ndarray) -> np.ndarray:
    """(K,) bool: does vehicle i[k] already react to object j[k] (a vehicle)?"""
    out = np.zeros(i.shape[0], dtype=bool)
    if existing_edges is None or i.size == 0:
        return out
    jv = ov.take(j)
    e = np.asarray(existing_edges)
    isv = jv >= 0
    if e.ndim == 2 and e.shape == (n, n) and e.dtype.kind in "bf":
        out[isv] = e[i[isv], jv[isv]] > 0          # W[i, j] > 0: i reacts to j
        return out
    if e.size == 0:
        return out
    look = _edge_lookup(e, n)                       # (src, dst) in vehicle indices
    if look.ndim == 2:
        out[isv] = look[i[isv], jv[isv]]
        return out
    q = jv[isv].astype(np.int64) * (n + 1) + i[isv]
    pos = np.searchsorted(look, q)
    np.minimum(pos, look.size - 1, out=pos)
    out[isv] = look[pos] == q
    return out


def _kernels() -> Any:
    """executor.level2.kernels (numba), imported on first use."""
    from executor.level2 import kernels

    return kernels


def fleet_reactions(p_vehicles: np.ndarray, alert_radius: float | np.ndarray,
                    p_objects: np.ndarray, object_is_vehicle: np.ndarray,
                    existing_edges: Any = None, *, active: np.ndarray | None = None,
                    mode: str = "paper", v_objects_est: np.ndarray | None = None,
                    horizon_s: float | None = None,
                    object_vehicle_index: np.ndarray | None = None,
                    v_vehicles: np.ndarray | None = None,
                    sensing_range: float | np.ndarray | None = None,
                    params: PredictiveParams = DEFAULT_PREDICTIVE) -> Reactions:
    """Algorithms 1/2 (mode="paper") or the predictive extension for the whole fleet.

    Parameters
    ----------
    p_vehicles : (N, 2) float array [m], vehicle positions.
    alert_radius : float or (N,) float array [m], r_Vi.
    p_objects : (M, 2) float array [m], every object a vehicle can sense (sensed positions):
        the vehicles first (row k = vehicle k), then the UOs.
    object_is_vehicle : (M,) bool array.
    existing_edges : formation edges, either (E, 2) int pairs (src, dst) of VEHICLE
        indices (dst reacts to src) or an (N, N) float/bool matrix W with W[i, j] > 0 when i
        reacts to j (``Coupling.W``). None: no edges.
    active : (N,) bool, vehicles that react (controlled: not discarded, not runaway).
    mode : "paper" (Algorithms 1/2 exactly) or "predictive" (extension, docs/design.md).
    v_objects_est : (M, 2) float [m/s], estimated object velocities (predictive mode).
    horizon_s : float [s], look-ahead; default ``params.horizon_s``.
    object_vehicle_index : (M,) int, vehicle index of each object or -1 for a UO; default:
        object k is vehicle k where ``object_is_vehicle``.
    v_vehicles : (N, 2) float [m/s], vehicle velocities (relative motion); default 0.
    sensing_range : float or (N,) [m]; objects farther away are not considered.
    params : PredictiveParams.

    Returns
    -------
    Reactions (K entries, sorted by (i, j)). A vehicle never reacts to itself.
    """
    pv = np.ascontiguousarray(p_vehicles, dtype=float)
    po = np.ascontiguousarray(p_objects, dtype=float)
    if pv.ndim != 2 or pv.shape[1] != 2 or po.ndim != 2 or po.shape[1] != 2:
        raise ValueError(f"p_vehicles and p_objects must be (N, 2) and (M, 2), got "
                         f"{pv.shape} and {po.shape}")
    if mode not in ("paper", "predictive"):
        raise ValueError(f"mode must be 'paper' or 'predictive', got {mode!r}")
    n, m = pv.shape[0], po.shape[0]
    if m == 0 or n == 0:
        return Reactions.empty(2)
    if object_vehicle_index is None:
        ov = np.where(np.asarray(object_is_vehicle, dtype=bool), np.arange(m), -1)
    else:
        ov = np.asarray(object_vehicle_index, dtype=np.intp)
    kern = _kernels()
    ra = kern.as_f64(alert_radius, (n,))
    cap = np.full(n, np.inf) if sensing_range is None else kern.as_f64(sensing_range, (n,))
    act = np.ones(n, bool) if active is None else np.ascontiguousarray(active, dtype=bool)
    ov64 = np.ascontiguousarray(ov, dtype=np.int64)
    if mode == "paper":
        i, j, pj, disp, dist = kern.paper_reactions(pv, po, ov64, ra, cap, act,
                                                    kern.BRUTE_MAX_PAIRS)
        k = i.shape[0]
        added = ~_existing_mask(existing_edges, n, ov, i, j)
        return Reactions(i, j, pj, disp, np.full(k, params.w_paper), added, np.zeros((k, 2)),
                         dist, np.ones(k, bool), np.zeros(k), dist.copy())
    H = float(params.horizon_s if horizon_s is None else horizon_s)
    masked = active is not None and not act.all()   # vbar over the active vehicles only
    vo = np.zeros_like(po) if v_objects_est is None else kern.as_f64(v_objects_est, po.shape)
    vv = np.zeros_like(pv) if v_vehicles is None else kern.as_f64(v_vehicles, pv.shape)
    i, j, pj, disp, w, tv, dist, inside, tfull, miss_h = kern._predictive_reactions(
        pv, vv, po, vo, ov64, ra, cap, act, masked, kern.BRUTE_MAX_PAIRS, H,
        max(H, 1e-9), 1.0 + params.margin, float(params.full_depth), float(params.w_min),
        float(params.w_max - params.w_min), float(params.retreat))
    added = ~_existing_mask(existing_edges, n, ov, i, j)
    return Reactions(i, j, pj, disp, w, added, tv, dist, inside, tfull, miss_h)
