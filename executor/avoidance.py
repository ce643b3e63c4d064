"""Level 2 reactive avoidance: Algorithms 1 and 2 (paper Sec. III-B/C), fleet reactions,
the predictive extension, reaction events and the augmented-stability fallback.

Pure functions over numpy arrays and frozen dataclasses; must not import PyBullet or hold
simulation state (the two small classes keep only step-to-step memory).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

Edge = tuple[int, int]  # (src, dst): T^F_{src->dst}, dst reacts to src (SPEC "a->b")

# ============================================================ local formation representations


@dataclass(frozen=True)
class FR:
    """A formation representation: geometry + topology (global FR or local LFR_i).

    Attributes
    ----------
    geometry : tuple of (node id, position tuple [m]) sorted by id: the LFG / FG.
    topology : frozenset of (src, dst) edges, T^F_{src->dst}: the LFT / FT.
    desired : frozenset of node ids whose position is a desired p^d set by Algorithm 1/2
        (the paper's ``p^d_Lj``), empty in an original reference representation.
    """

    geometry: tuple[tuple[int, tuple[float, ...]], ...]
    topology: frozenset[Edge]
    desired: frozenset[int] = field(default_factory=frozenset)

    @classmethod
    def build(cls, geometry: Mapping[int, Sequence[float]], topology: Iterable[Edge],
              desired: Iterable[int] = ()) -> "FR":
        """Build from a mapping id -> position and (src, dst) edges."""
        geo = tuple(sorted((int(k), tuple(float(x) for x in v)) for k, v in geometry.items()))
        return cls(geo, frozenset((int(a), int(b)) for a, b in topology), frozenset(desired))

    @property
    def nodes(self) -> frozenset[int]:
        """Ids present in the geometry."""
        return frozenset(k for k, _ in self.geometry)

    def positions(self) -> dict[int, np.ndarray]:
        """id -> (D,) float array [m]."""
        return {k: np.asarray(v, dtype=float) for k, v in self.geometry}

    def pos(self, node: int) -> np.ndarray:
        """(D,) float array [m] of one node; KeyError if absent."""
        for k, v in self.geometry:
            if k == node:
                return np.asarray(v, dtype=float)
        raise KeyError(node)

    def with_position(self, node: int, p: np.ndarray, *, desired: bool = True) -> "FR":
        """Copy with ``node`` placed at ``p`` (added if absent), marked desired."""
        geo = dict(self.geometry)
        geo[int(node)] = tuple(float(x) for x in np.asarray(p, dtype=float))
        des = self.desired | {int(node)} if desired else self.desired - {int(node)}
        return FR(tuple(sorted(geo.items())), self.topology, frozenset(des))

    def with_edge(self, edge: Edge) -> "FR":
        """Copy with one more (src, dst) edge."""
        return FR(self.geometry, self.topology | {(int(edge[0]), int(edge[1]))}, self.desired)


def local_representation(fr: FR, i: int) -> FR:
    """LFR_i of vehicle i: the edges incident to i and the positions of i and its neighbours.

    Paper Table IV: LFT_1 = {T_1<->2, T_1<->3} for the triangle, LFG_1 = {p_L1, p_L2, p_L3}.
    """
    lft = frozenset(e for e in fr.topology if i in e)
    members = {i} | {a for e in lft for a in e}
    geo = tuple((k, v) for k, v in fr.geometry if k in members)
    return FR(geo, lft, fr.desired & members)


# ============================================================ Algorithm 1 / 2 building blocks


def crossing_point(p_i: np.ndarray, p_j: np.ndarray, r_i: float,
                   fallback_dir: np.ndarray | None = None) -> np.ndarray:
    """p_cross: where the ray p_i -> p_j crosses i's alert circle (Algorithm 1 line 6).

    Parameters
    ----------
    p_i, p_j : (D,) float arrays [m], vehicle i and intruder j (real positions).
    r_i : float [m], alert radius r_Vi.
    fallback_dir : (D,) direction used when p_j == p_i (the ray is undefined); default +x.

    Returns
    -------
    (D,) float array [m], p_i + r_i * (p_j - p_i) / |p_j - p_i|.
    """
    p_i = np.asarray(p_i, dtype=float)
    d = np.asarray(p_j, dtype=float) - p_i
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        d = np.zeros_like(p_i) if fallback_dir is None else np.asarray(fallback_dir, float)
        if fallback_dir is None:
            d[0] = 1.0
        n = float(np.linalg.norm(d))
    return p_i + r_i * d / n


def has_direct_reaction(topology: Iterable[Edge], i: int, j: int) -> bool:
    """True when i already reacts to j, i.e. T_{j->i} is in the topology (line 7)."""
    return (j, i) in set(topology)


def algorithm1(i: int, j: int, r_i: float, lfr_ref: FR, lfr_real: FR) -> FR:
    """Intra-group collision avoidance for vehicle i against formation member j (Alg. 1).

    Parameters
    ----------
    i, j : vehicle ids (i runs the algorithm, j is the possible intruder).
    r_i : float [m], alert radius of i.
    lfr_ref : FR, i's current reference LFR (geometry of desired positions, topology).
    lfr_real : FR, i's current real LFR (sensed positions; topology as it is).

    Returns
    -------
    The next reference LFR_i: with p^d_Lj = p_cross (and T_{j->i} added when i had no
    direct reaction to j) if |p_Li p^r_Lj| <= r_Vi, otherwise ``lfr_ref`` unchanged.
    """
    p_i = lfr_real.pos(i)                                   # line 1
    p_j = lfr_real.pos(j)                                   # line 2
    dist = float(np.linalg.norm(p_j - p_i))                 # line 4
    if dist > r_i:                                          # line 5 / 20-21
        return lfr_ref
    p_cross = crossing_point(p_i, p_j, r_i)                 # line 6
    out = lfr_ref
    if not has_direct_reaction(lfr_real.topology, i, j):    # lines 7-8, 12-14
        out = out.with_edge((j, i))
    return out.with_position(j, p_cross)                    # lines 9-11 / 15-17


def algorithm2(i: int, j: int, r_i: float, lfr_ref: FR, lfr_real: FR) -> FR:
    """External collision avoidance for vehicle i against UO j (Alg. 2).

    Same inputs and output as ``algorithm1``; a UO never has an edge, so T_{j->i} is always
    added while j is inside i's alert area (line 8) and the UO becomes a non-reaction node.
    """
    p_i = lfr_real.pos(i)
    p_j = lfr_real.pos(j)
    dist = float(np.linalg.norm(p_j - p_i))
    if dist > r_i:
        return lfr_ref
    p_cross = crossing_point(p_i, p_j, r_i)
    return lfr_ref.with_edge((j, i)).with_position(j, p_cross)


def react_local(i: int, r_i: float, lfr_original: FR, lfr_real: FR, *,
                uo_ids: Iterable[int] = ()) -> FR:
    """One control step of vehicle i against everything it senses (Alg. 1 and 2 per object).

    Every step starts again from the ORIGINAL reference LFR_i, so an intruder that has left
    the alert area is dropped: that is the restoration (Alg. 1 line 21). Objects in
    ``uo_ids`` use Algorithm 2, the others Algorithm 1.

    Parameters
    ----------
    lfr_original : FR, i's reference LFR without any intruder.
    lfr_real : FR, i's sensed geometry (all objects i senses) and current topology.
    """
    uos = set(uo_ids)
    out = lfr_original
    for j in sorted(lfr_real.nodes - {i}):
        out = (algorithm2 if j in uos else algorithm1)(i, j, r_i, out, lfr_real)
    return out


def merge_local(fr_original: FR, locals_: Mapping[int, FR]) -> FR:
    """Global FR from the vehicles' local ones (Tables I-III view).

    A node moved by several vehicles (N-fold overlap) takes the arithmetic mean of their
    candidates p^d1, p^d2, ... (paper Sec. III-B, Fig. 5 C); edges are the union.
    """
    geo = fr_original.positions()
    desired: set[int] = set()
    topo = set(fr_original.topology)
    cands: dict[int, list[np.ndarray]] = {}
    for lfr in locals_.values():
        topo |= lfr.topology
        for n in lfr.desired:
            cands.setdefault(n, []).append(lfr.pos(n))
    for n, ps in cands.items():
        geo[n] = np.mean(ps, axis=0)
        desired.add(n)
    return FR.build(geo, topo, desired)


def react_global(fr_original: FR, fr_real: FR, alert_radius: Mapping[int, float], *,
                 uo_ids: Iterable[int] = ()) -> FR:
    """Every vehicle in ``alert_radius`` runs ``react_local``; the results are merged.

    Reproduces the global sequences of Tables I-III (the reacting vehicles are those whose
    alert areas are drawn in Fig. 5; the intruder's own Algorithm 1 run is in its LFR).
    """
    uos = frozenset(uo_ids)
    locals_ = {}
    for i, r in alert_radius.items():
        lfr_o = local_representation(fr_original, i)
        real = FR(fr_real.geometry, lfr_o.topology)
        locals_[i] = react_local(i, r, lfr_o, real, uo_ids=uos)
    return merge_local(fr_original, locals_)


# ============================================================ fleet-level (runtime) function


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
    def empty(cls, dim: int = 2) -> "Reactions":
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.intp)
        zd = np.zeros((0, dim))
        return cls(zi, zi.copy(), zd, zd.copy(), z, np.zeros(0, bool), zd.copy(), z.copy(),
                   np.zeros(0, bool), z.copy(), z.copy())

    def select(self, mask: np.ndarray) -> "Reactions":
        """Subset of the entries where ``mask`` (K,) is True."""
        m = np.asarray(mask)
        return Reactions(*(getattr(self, f)[m] for f in _FIELDS))

    def desired(self) -> np.ndarray:
        """(K, D) float [m], target + disp: where each reaction wants vehicle i."""
        return self.target + self.disp

    def replaced_pairs(self, object_vehicle_index: np.ndarray) -> np.ndarray:
        """(R, 2) int (i, vehicle index of j) whose normal formation term is replaced."""
        ov = np.asarray(object_vehicle_index)
        m = ~self.added & (ov[self.j] >= 0)
        return np.stack([self.i[m], ov[self.j[m]]], axis=1)


_FIELDS = ("i", "j", "target", "disp", "w", "added", "target_v", "dist", "inside", "t_ca",
           "miss")


@dataclass(frozen=True)
class PredictiveParams:
    """Tuning of the predictive extension (mode="predictive"); defaults documented in README.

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
        measured best in tests/avoidance's 20-vehicle / 10-UO harness where members also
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


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) row-wise dot product of two (K, D) arrays (= einsum("kd,kd->k"), cheaper at D=2)."""
    if a.shape[1] == 2:
        return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]
    return np.einsum("kd,kd->k", a, b)


def _unit(v: np.ndarray, fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1)
    small = n < 1e-12
    u = np.where(small[:, None], fallback, v / np.where(small, 1.0, n)[:, None])
    return u, n


def _left_normal(v: np.ndarray) -> np.ndarray:
    """(K, D) a unit vector perpendicular to each row of v: its left normal in the plane."""
    out = np.zeros_like(v)
    out[:, 0] = -v[:, 1]
    out[:, 1] = v[:, 0]
    n = np.linalg.norm(out, axis=1)
    bad = n < 1e-12
    out[bad, 0] = 0.0
    out[bad, 1] = 1.0
    n[bad] = 1.0
    return out / n[:, None]


#: fleet_reactions broadcasts over all (vehicle, object) pairs below this many pairs and
#: uses KD-tree blocks above (measured, whole call, broadcast vs KD-tree, paper /
#: predictive mode, bench scene: 40 x 50: 41 vs 100 / 92 vs 167 us; 80 x 100: 60 vs 107 /
#: 124 vs 173 us; 120 x 150: 117 vs 113 / 206 vs 205 us).
FLEET_BRUTE_MAX_PAIRS = 12000
#: the compiled 2-D kernels test every pair below this many and use two uniform grids above
#: (measured, candidate_pairs alone on the bench scene, every pair vs grids: 1620 pairs 5.7
#: vs 7.0 us; 2880: 8.1 vs 8.8; 8000: 21 vs 19; 32000: 51 vs 25; 800000: 1113 vs 152)
FLEET_BRUTE_MAX_PAIRS_2D = 4000

#: use the compiled kernels (executor/avoid_kernels.py) in fleet_reactions (D = 2) and the
#: alpha-beta steady state; False runs the numpy reference code (tests compare the two).
#: ReactionTracker always uses its compiled key arithmetic (tested against Python sets)
USE_KERNELS = True
_KERNELS: list[Any] = []


def _kernels() -> Any:
    """executor.avoid_kernels (numba, imported on first use), or None when disabled."""
    if not USE_KERNELS:
        return None
    if not _KERNELS:
        from executor import avoid_kernels

        _KERNELS.append(avoid_kernels)
    return _KERNELS[0]


def _i64(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.int64)


def _cap_array(cap: np.ndarray | None, n: int) -> np.ndarray:
    """(N,) float sensing cap for the kernels: inf where none."""
    return np.full(n, np.inf) if cap is None else np.ascontiguousarray(cap, dtype=float)


def _act_array(act: np.ndarray | None, n: int) -> np.ndarray:
    return np.ones(n, bool) if act is None else np.ascontiguousarray(act, dtype=bool)


def _candidates(pv: np.ndarray, po: np.ndarray, ov: np.ndarray, a: np.ndarray,
                b: np.ndarray | None = None, cap: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, dist) pairs, i != the vehicle object j, with |po[j] - pv[i]| <= reach_ij,
    reach_ij = min(a_i + b_j, cap_i) [m], sorted by (i, j).

    The numpy reference (D != 2, and the tests' reference for the compiled
    ``avoid_kernels.candidate_pairs``). Small problems (N*M below
    ``FLEET_BRUTE_MAX_PAIRS``): one (N, M) superset test from a matrix product at the
    largest a_i, then the exact test on the survivors. Larger: one KD-tree over the
    vehicles; when the first N objects are the vehicles
    themselves (the runtime layout) that block is one symmetric ``query_pairs``, the other
    objects one ``sparse_distance_matrix`` against a tree of theirs, each at the block's
    largest reach; then the exact per-pair test (distances computed the same way on both
    paths) and one sort of the survivors.
    """
    n, m = pv.shape[0], po.shape[0]
    dim = pv.shape[1]
    if n * m < FLEET_BRUTE_MAX_PAIRS:
        # superset test on |p|^2 + |q|^2 - 2 p.q (one matrix product; its rounding, a few
        # eps (|p|^2 + |q|^2), is covered by ``slack``), exact distances on the survivors
        sqv = _rowdot(pv, pv) if dim == 2 else np.einsum("kd,kd->k", pv, pv)
        sqo = _rowdot(po, po) if dim == 2 else np.einsum("kd,kd->k", po, po)
        slack = 1e-9 * (float(sqv.max()) + float(sqo.max())) + 1e-12
        amax = float(a.max())
        ab = amax if b is None else amax + b
        thr = ab * ab * (1 + 1e-9) + 1e-12
        G = pv @ po.T
        G *= 2.0
        G -= sqv[:, None]
        f = np.flatnonzero(G >= sqo - thr - slack)                 # d2 <= thr (superset)
        i = f // m
        j = f - i * m
        dd = po.take(j, axis=0) - pv.take(i, axis=0)
        dist = np.sqrt(_rowdot(dd, dd) if dim == 2 else np.einsum("kd,kd->k", dd, dd))
        R = a.take(i) if b is None else a.take(i) + b.take(j)
        if cap is not None:
            R = np.minimum(R, cap.take(i))
        keep = (dist <= R) & (ov.take(j) != i)                    # never itself
        return i[keep], j[keep], dist[keep]

    from scipy.spatial import cKDTree

    bb = np.zeros(m) if b is None else b
    amax = float(a.max())
    cmax = float(cap.max()) if cap is not None else np.inf
    isv = ov >= 0
    if (m >= n and np.array_equal(ov[:n], np.arange(n)) and not isv[n:].any()
            and np.array_equal(po[:n], pv)):
        same, other = True, np.arange(n, m)
    else:
        same, other = False, np.arange(m)

    def radius(sel: np.ndarray) -> float:
        r = min(amax + float(bb[sel].max()), cmax)
        return r * (1 + 1e-9) + 1e-12

    # unbalanced, non-compact trees build ~35 % faster; queries cost the same here
    tv = cKDTree(pv, balanced_tree=False, compact_nodes=False)
    ii, jj = [], []
    if same and n > 1:
        pr = tv.query_pairs(radius(np.arange(n)), output_type="ndarray")
        ii += [pr[:, 0], pr[:, 1]]
        jj += [pr[:, 1], pr[:, 0]]
    if other.size:
        tu = cKDTree(po[other], balanced_tree=False, compact_nodes=False)
        sd = tv.sparse_distance_matrix(tu, radius(other), output_type="ndarray")
        ii.append(sd["i"])
        jj.append(other[sd["j"]])
    if not ii:
        e = np.zeros(0, dtype=np.intp)
        return e, e.copy(), np.zeros(0)
    i = np.concatenate(ii).astype(np.intp)
    j = np.concatenate(jj).astype(np.intp)
    dd = po.take(j, axis=0) - pv.take(i, axis=0)
    dist = np.sqrt(np.einsum("kd,kd->k", dd, dd))
    R = a.take(i) + bb.take(j)
    if cap is not None:
        np.minimum(R, cap.take(i), out=R)
    keep = (dist <= R) & (ov.take(j) != i)
    i, j, dist = i[keep], j[keep], dist[keep]
    order = np.argsort(i.astype(np.int64) * (m + 1) + j, kind="stable")
    return i[order], j[order], dist[order]


def fleet_reactions(p_vehicles: np.ndarray, alert_radius: float | np.ndarray,
                    p_objects: np.ndarray, object_is_vehicle: np.ndarray,
                    existing_edges: Any = None, *, active: np.ndarray | None = None,
                    mode: str = "paper", v_objects_est: np.ndarray | None = None,
                    dt: float | None = None, horizon_s: float | None = None,
                    object_vehicle_index: np.ndarray | None = None,
                    v_vehicles: np.ndarray | None = None,
                    sensing_range: float | np.ndarray | None = None,
                    params: PredictiveParams = DEFAULT_PREDICTIVE) -> Reactions:
    """Algorithms 1/2 (mode="paper") or the predictive extension for the whole fleet.

    Parameters
    ----------
    p_vehicles : (N, D) float array [m], vehicle positions.
    alert_radius : float or (N,) float array [m], r_Vi.
    p_objects : (M, D) float array [m], every object a vehicle can sense (sensed positions):
        the vehicles first (row k = vehicle k), then the UOs.
    object_is_vehicle : (M,) bool array.
    existing_edges : formation edges, either (E, 2) int pairs (src, dst) of VEHICLE
        indices (dst reacts to src) or an (N, N) float/bool matrix W with W[i, j] > 0 when i
        reacts to j (``Coupling.W``). None: no edges.
    active : (N,) bool, vehicles that react (controlled: not discarded, not runaway).
    mode : "paper" (Algorithms 1/2 exactly) or "predictive" (extension, README).
    v_objects_est : (M, D) float [m/s], estimated object velocities (predictive mode).
    dt : float [s], control period; the predicted closest approach is at least one step
        ahead of a reaction (unused in paper mode).
    horizon_s : float [s], look-ahead; default ``params.horizon_s``.
    object_vehicle_index : (M,) int, vehicle index of each object or -1 for a UO; default:
        object k is vehicle k where ``object_is_vehicle``.
    v_vehicles : (N, D) float [m/s], vehicle velocities (relative motion); default 0.
    sensing_range : float or (N,) [m]; objects farther away are not considered.
    params : PredictiveParams.

    Returns
    -------
    Reactions (K entries, sorted by (i, j)). A vehicle never reacts to itself.
    """
    pv = np.asarray(p_vehicles, dtype=float)
    po = np.asarray(p_objects, dtype=float)
    n, dim = pv.shape
    m = po.shape[0]
    isveh = np.asarray(object_is_vehicle, dtype=bool)
    if object_vehicle_index is None:
        ov = np.where(isveh, np.arange(m), -1)
    else:
        ov = np.asarray(object_vehicle_index, dtype=np.intp)
    ra = np.asarray(alert_radius, dtype=float)
    ra = np.full(n, float(ra)) if ra.ndim == 0 else np.broadcast_to(ra, (n,))
    act = None if active is None else np.asarray(active, dtype=bool)
    if act is not None and act.all():
        act = None                                  # every vehicle reacts: no masking
    if mode not in ("paper", "predictive"):
        raise ValueError(f"mode must be 'paper' or 'predictive', got {mode!r}")
    if m == 0 or n == 0:
        return Reactions.empty(dim)

    kern = _kernels() if dim == 2 else None
    if mode == "paper":
        cap = (None if sensing_range is None
               else np.broadcast_to(np.asarray(sensing_range, float), (n,)))
        if kern is not None:
            # compiled: the same candidates, filter and formulas as below (bit-identical)
            i, j, pj, disp, dist = kern.paper_reactions(
                np.ascontiguousarray(pv), np.ascontiguousarray(po), _i64(ov),
                np.ascontiguousarray(ra), _cap_array(cap, n), _act_array(act, n),
                FLEET_BRUTE_MAX_PAIRS_2D)
            added = ~_existing_mask(existing_edges, n, ov, i, j)
            k = i.shape[0]
            return Reactions(i, j, pj, disp, np.full(k, params.w_paper), added,
                             np.zeros((k, dim)), dist, np.ones(k, bool), np.zeros(k),
                             dist.copy())
        i, j, dist = _candidates(pv, po, ov, ra, None, cap)      # line 5: dist <= r_Vi
        if act is not None:
            keep = np.flatnonzero(act.take(i))
            i, j, dist = i.take(keep), j.take(keep), dist.take(keep)
        fb = np.zeros(dim)
        fb[0] = 1.0
        pj = po.take(j, axis=0)
        u, _ = _unit(pv.take(i, axis=0) - pj, -fb)  # from the intruder towards i
        disp = ra.take(i)[:, None] * u              # p_j + disp = p_i + (p_i - p_cross)...
        added = ~_existing_mask(existing_edges, n, ov, i, j)
        k = i.shape[0]
        return Reactions(i, j, pj, disp, np.full(k, params.w_paper), added,
                         np.zeros((k, dim)), dist, np.ones(k, bool), np.zeros(k), dist.copy())

    # ---------------------------------------------------------------- predictive
    H = float(params.horizon_s if horizon_s is None else horizon_s)
    vo = np.zeros_like(po) if v_objects_est is None else np.asarray(v_objects_est, float)
    vv = np.zeros_like(pv) if v_vehicles is None else np.asarray(v_vehicles, float)
    cap = (None if sensing_range is None
           else np.broadcast_to(np.asarray(sensing_range, float), (n,)))
    if kern is not None:
        # compiled (avoid_kernels.predictive_reactions): the reach below and steps 1-5,
        # written out per pair in the same floating-point order (bit-identical; this
        # numpy code is the reference)
        i, j, pj, disp, w, tv, dist, inside, tfull, miss_h = kern.predictive_reactions(
            np.ascontiguousarray(pv), np.ascontiguousarray(vv), np.ascontiguousarray(po),
            np.ascontiguousarray(vo), _i64(ov), np.ascontiguousarray(ra),
            _cap_array(cap, n), _act_array(act, n), act is not None,
            FLEET_BRUTE_MAX_PAIRS_2D, H, max(H, 1e-9), 1.0 + params.margin,
            float(params.full_depth), float(params.w_min),
            float(params.w_max - params.w_min), float(params.retreat))
        added = ~_existing_mask(existing_edges, n, ov, i, j)
        return Reactions(i, j, pj, disp, w, added, tv, dist, inside, tfull, miss_h)
    # candidate pairs: anything that can reach the gap circle within the horizon. Speeds
    # are taken relative to the fleet's mean velocity, so formation members moving together
    # are queried at a small radius and only fast objects (UOs) at a large one.
    gap_all = ra * (1.0 + params.margin)
    if act is None:
        vbar = np.add.reduce(vv, axis=0) / n                     # = vv.mean(axis=0)
    else:
        vbar = vv[act].mean(axis=0) if act.any() else np.zeros(dim)
    dvo = vo - vbar
    s_obj = np.sqrt(np.add.reduce(dvo * dvo, axis=1))           # = norm(vo - vbar, axis=1)
    dvv = vv - vbar
    s_veh = np.sqrt(np.add.reduce(dvv * dvv, axis=1))
    i, j, dist = _candidates(pv, po, ov, gap_all + H * s_veh, H * s_obj, cap)
    if act is not None:
        keep = np.flatnonzero(act.take(i))
        i, j, dist = i.take(keep), j.take(keep), dist.take(keep)
    # (take: the same gathers as fancy indexing, without its per-call overhead)
    pvi = pv.take(i, axis=0)
    vvi = vv.take(i, axis=0)
    pj = po.take(j, axis=0)
    r0 = pj - pvi                                                 # (K, D) i -> j
    vrel = vo.take(j, axis=0)
    vrel -= vvi
    v2 = _rowdot(vrel, vrel)
    moving = v2 > 1e-12
    tstar = -_rowdot(r0, vrel) / np.where(moving, v2, 1.0)
    tfull = np.where(moving, np.maximum(tstar, 0.0), 0.0)           # unclipped CA time
    # trigger: the closest approach WITHIN the horizon falls inside the gap circle
    th = np.minimum(tfull, H)
    mh = vrel * th[:, None]
    mh += r0
    miss_h = np.sqrt(_rowdot(mh, mh))
    rai = ra.take(i)
    gap = rai * (1.0 + params.margin)
    inside = dist <= rai
    react = (miss_h < gap) | inside
    if not react.all():
        sel = np.flatnonzero(react)
        i, j, dist, tfull, th, gap, miss_h, rai, inside = (
            x.take(sel) for x in (i, j, dist, tfull, th, gap, miss_h, rai, inside))
        r0, vrel, mh, pvi, vvi, pj = (
            x.take(sel, axis=0) for x in (r0, vrel, mh, pvi, vvi, pj))
    # direction in which i opens the gap: away from the (unclipped) closest-approach point,
    # i.e. across the relative motion; an exactly head-on approach (miss ~ 0) dodges to
    # starboard: the right of i's own motion relative to j (COLREGs Rule 14 style, so two
    # vehicles meeting head-on both using this rule turn apart)
    # predicted i -> j at CA: mh where the CA is within the horizon (the same numbers)
    if (tfull > th).any():
        mvec = r0 + vrel * tfull[:, None]
        miss = np.sqrt(_rowdot(mvec, mvec))
    else:
        mvec, miss = mh, miss_h
    small = miss < 1e-12
    nvec = -mvec / np.where(small, 1.0, miss)[:, None]
    if small.any():
        nvec[small] = (_left_normal(vrel[small]) if dim == 2
                       else np.eye(dim)[np.ones(int(small.sum()), int)])
    shift = np.maximum(gap - miss, 0.0)
    desired = shift[:, None] * nvec
    desired += pvi
    if params.retreat > 0:
        # every intruder also pushes i back from its current position (the paper rule's
        # direction): when the side-steps of several intruders cancel (a squeeze), their
        # retreats still add up. At t* = 0 this simply lengthens the side-step; measured:
        # limiting it to approaching intruders gave 2 danger entries in 60 harness seeds.
        away = np.where((dist < 1e-12)[:, None], nvec,
                        -r0 / np.where(dist < 1e-12, 1.0, dist)[:, None])
        desired = desired + (params.retreat * shift)[:, None] * away
    # t* = 0 (receding, or at closest approach now): the same formula is the paper rule
    # with the gap radius, p_j + gap * unit(p_i - p_j). Weight: sooner -> larger (time
    # urgency), and proportional to the gap deficit until it is deep (depth urgency)
    urgency = np.minimum(np.maximum(1.0 - tfull / max(H, 1e-9), 0.0), 1.0)   # clip to [0, 1]
    band = np.maximum(gap - params.full_depth * rai, 1e-9)
    depth = np.minimum(np.maximum((gap - miss) / band, 0.0), 1.0)
    w = (params.w_min + (params.w_max - params.w_min) * urgency) * depth
    added = ~_existing_mask(existing_edges, n, ov, i, j)
    desired -= pj
    return Reactions(i, j, pj, desired, w, added, vvi, dist, inside, tfull, miss_h)


# ============================================================ velocity estimation


class AlphaBetaEstimator:
    """Per-object alpha-beta filter: sensed positions -> position and velocity estimates.

    The paper's vehicles know UO positions only; this turns successive (noisy) sensed
    positions into a velocity estimate for the predictive mode. The first sample gives
    v = 0, the second a finite difference, later ones the alpha-beta update.

    Parameters
    ----------
    alpha, beta : filter gains (0 < alpha <= 1, 0 < beta <= 2); defaults suit noise-free or
        lightly noisy sensing at 50-100 Hz (``for_noise`` picks gains from a noise level).
    """

    def __init__(self, alpha: float = 0.6, beta: float = 0.25) -> None:
        self.alpha = float(alpha)
        self.beta = float(beta)
        self._ids: list[Any] = []
        self._row: dict[Any, int] = {}
        self._x = np.zeros((0, 0))
        self._v = np.zeros((0, 0))
        self._t = np.zeros(0)
        self._n = np.zeros(0, dtype=np.int64)

    @classmethod
    def for_noise(cls, sensor_noise_m: float, dt: float) -> "AlphaBetaEstimator":
        """Gains from Kalata's tracking index for noise std ``sensor_noise_m`` [m] at ``dt`` [s].

        The manoeuvre (process) std assumed is 1 m/s^2; with no noise it returns fast gains.
        """
        if sensor_noise_m <= 1e-9:
            return cls(0.9, 0.8)
        lam = 1.0 * dt * dt / sensor_noise_m
        r = (4 + lam - np.sqrt(8 * lam + lam * lam)) / 4
        alpha = 1 - r * r
        beta = 2 * (2 - alpha) - 4 * np.sqrt(1 - alpha)
        return cls(float(alpha), float(beta))

    def update(self, t: float, ids: Sequence[Any], positions: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Feed sensed positions at time t [s]; return (M, D) position and velocity estimates.

        ids : M object identifiers; objects not seen any more are forgotten.
        positions : (M, D) float array [m].
        """
        pos = np.asarray(positions, dtype=float)
        m = pos.shape[0]
        ids = list(ids)
        if ids == self._ids and m:
            x, v, tl, cnt = self._x, self._v, self._t, self._n
            kern = _kernels()
            if kern is not None and pos.flags.c_contiguous and x.shape == pos.shape:
                # compiled steady state: the update below, element by element (the same
                # numbers); it declines (ok False) whenever the masks below would matter
                ok, x2, v2 = kern.alpha_beta_steady(x, v, tl, cnt, pos, float(t),
                                                    self.alpha, self.beta)
                if ok:
                    self._x, self._v = x2, v2
                    return x2.copy(), v2.copy()
            dt = t - tl
            if cnt.min() > 1 and dt.min() > 0:
                # steady state (every object known, seen twice, time advanced): the
                # alpha-beta update below with every mask True, without the masks
                dts = dt[:, None]
                xp = v * dts
                xp += x
                r = pos - xp
                v = v + (self.beta / dts) * r
                x = xp + self.alpha * r
                self._n = cnt + 1
                self._t = np.full(m, float(t))
                self._x, self._v = x, v
                return x.copy(), v.copy()
            kn = np.ones(m, bool)
        else:
            rows = np.array([self._row.get(o, -1) for o in ids], dtype=np.intp)
            kn = rows >= 0
            x, v = pos.copy(), np.zeros_like(pos)
            tl, cnt = np.full(m, float(t)), np.zeros(m, dtype=np.int64)
            if kn.any():
                kr = rows[kn]
                x[kn], v[kn], tl[kn], cnt[kn] = self._x[kr], self._v[kr], self._t[kr], self._n[kr]
            self._ids = ids
            self._row = {o: k for k, o in enumerate(ids)}
        dt = t - tl
        upd = kn & (dt > 0)
        second = (upd & (cnt == 1))[:, None]
        later = (upd & (cnt > 1))[:, None]
        dts = np.where(upd, dt, 1.0)[:, None]
        # second sample: finite difference; later ones: alpha-beta
        v = np.where(second, (pos - x) / dts, v)
        xp = x + dts * v
        r = pos - xp
        v = np.where(later, v + (self.beta / dts) * r, v)
        x = np.where(later, xp + self.alpha * r, np.where(second, pos, x))
        self._n = np.where(upd, cnt + 1, np.where(kn, cnt, 1))
        self._t = np.where(upd | ~kn, float(t), tl)
        self._x, self._v = x, v
        return x.copy(), v.copy()


# ============================================================ events


class ReactionTracker:
    """Turns step-to-step changes of ``Reactions`` into events (events.jsonl records).

    alert_enter / alert_exit: object j enters / leaves vehicle i's alert area
    (``{"t", "type", "vehicle", "object"}``). topology_add / topology_remove: a new reaction
    edge T_{j->i} appears / ends (``{"t", "type", "edge": "j->i", "vehicle", "object"}``,
    plus ``"predicted": true`` when the edge was added before j entered the alert area).
    Reactions through an existing formation edge change geometry only (paper Table I) and
    emit no topology event.

    The pairs are kept as sorted int64 keys i * M + j of the step's row indices; while
    the id lists stay the same, the set differences are taken on the keys (compiled:
    avoid_kernels.reaction_key_changes) and only the pairs that changed are turned into
    ids; when the lists change, the sets of (vehicle id, object id) are compared.
    """

    def __init__(self) -> None:
        self._ids: list[Any] | None = None
        self._oids: list[Any] | None = None
        self._in_keys = np.zeros(0, np.int64)
        self._ed_keys = np.zeros(0, np.int64)

    def _pairs(self, keys: np.ndarray) -> set[tuple[Any, Any]]:
        ids, oids = self._ids or [], self._oids or []
        m = max(len(oids), 1)
        return {(ids[k // m], oids[k % m]) for k in keys.tolist()}

    def update(self, t: float, reactions: Reactions, ids: Sequence[Any],
               object_ids: Sequence[Any] | None = None) -> list[dict]:
        """Events for this step.

        ids : N vehicle ids (row i of the vehicle arrays); object_ids : M object ids (row j
        of the object arrays), default ``ids`` (objects = vehicles, then nothing).
        """
        ids_l = list(ids)
        oids_l = ids_l if object_ids is None else list(object_ids)
        m = max(len(oids_l), 1)
        key = reactions.i.astype(np.int64) * m + reactions.j
        inside = np.ascontiguousarray(reactions.inside, dtype=bool)
        added = np.ascontiguousarray(reactions.added, dtype=bool)
        if (self._ids is None and not self._in_keys.size and not self._ed_keys.size) or (
                ids_l == self._ids and oids_l == self._oids):
            from executor import avoid_kernels

            packed, counts = avoid_kernels.reaction_key_changes(key, inside, added,
                                                                self._in_keys, self._ed_keys)
            c = counts.tolist()
            if c[2] == c[3] == c[4] == c[5] == 0:
                return []                               # nothing changed: keep the state
            o = [0]
            for x in c:
                o.append(o[-1] + x)
            in_keys, ed_keys, enter_k, leave_k, add_k, remove_k, pred_k = (
                packed[o[q]:o[q + 1]] for q in range(7))
            self._ids, self._oids = ids_l, oids_l
            self._in_keys, self._ed_keys = in_keys, ed_keys

            def pairs(ks: np.ndarray) -> list[tuple[Any, Any]]:
                return [(ids_l[q // m], oids_l[q % m]) for q in ks.tolist()]

            enter, add, remove, leave = pairs(enter_k), pairs(add_k), pairs(remove_k), pairs(
                leave_k)
            predicted = set(pairs(pred_k))
        else:
            old_in, old_ed = self._pairs(self._in_keys), self._pairs(self._ed_keys)
            in_keys, ed_keys = np.unique(key[inside]), np.unique(key[added])
            self._ids, self._oids = ids_l, oids_l
            inside_p, edges = self._pairs(in_keys), self._pairs(ed_keys)
            enter, add = list(inside_p - old_in), list(edges - old_ed)
            remove, leave = list(old_ed - edges), list(old_in - inside_p)
            predicted = {p for p in add if p not in inside_p}
            self._in_keys, self._ed_keys = in_keys, ed_keys
        tt = float(t)
        ev: list[dict] = []
        for v, o in sorted(enter, key=repr):
            ev.append({"t": tt, "type": "alert_enter", "vehicle": v, "object": o})
        for v, o in sorted(add, key=repr):
            e = {"t": tt, "type": "topology_add", "edge": f"{o}->{v}", "vehicle": v, "object": o}
            if (v, o) in predicted:
                e["predicted"] = True
            ev.append(e)
        for v, o in sorted(remove, key=repr):
            ev.append({"t": tt, "type": "topology_remove", "edge": f"{o}->{v}", "vehicle": v,
                       "object": o})
        for v, o in sorted(leave, key=repr):
            ev.append({"t": tt, "type": "alert_exit", "vehicle": v, "object": o})
        return ev

    def active_edges(self) -> frozenset:
        """(vehicle id, object id) pairs whose reaction edge currently exists."""
        return frozenset(self._pairs(self._ed_keys))


# ============================================================ augmented-formation stability


def stabilise_reactions(reactions: Reactions, certify: Callable[..., Any], coupling: Any,
                        gains: Any, *, object_vehicle_index: np.ndarray | None = None,
                        t: float = 0.0, ids: Sequence[Any] | None = None,
                        factors: Sequence[float] = (0.5, 0.25, 0.1)
                        ) -> tuple[Reactions, list[dict]]:
    """Check the augmented topology and fall back to a stable one (issue 5 item 6).

    The augmented coupling gets, per reaction k: an internal edge W[i, jv] (+)= w[k] when
    the intruder is vehicle jv (replacing the formation weight where ``added`` is False), or
    an external edge (i, w[k]) when it is a UO (exogenous non-reaction node). ``certify``
    is ``executor.stability.certify(coupling, gains, external_edges=[(i, w)])`` or any
    callable with that signature returning an object with ``.stable`` (and ``.slowest``).
    When the callable has an ``augmented`` attribute (``stability.certify`` does:
    ``certify_augmented(coupling, gains, internal=[(i, jv, w, added)], external_edges)``),
    that is called instead with the same reactions, without copying W per check.

    Fallback order (first stable wins, each logged as an ``augmented_stability`` event):
    1. as requested; 2. weights of intra-group reactions scaled by each of ``factors``;
    3. mutual intra-group reactions (i reacts to j and j to i) kept only on the side with
    the larger weight (ties: lower index keeps it), UO reactions kept; 4. UO reactions only.
    If none is certified stable, option 4 is returned with ``"stable": false`` in the event
    (the caller must keep the safety counters running: safety over formation quality).

    Returns
    -------
    (reactions to apply, list of events; empty when the request was stable).
    """
    if len(reactions) == 0:
        return reactions, []
    m_obj = int(reactions.j.max()) + 1
    ov = (np.full(m_obj, -1) if object_vehicle_index is None
          else np.asarray(object_vehicle_index))
    jv = np.where(reactions.j < ov.shape[0], ov[np.minimum(reactions.j, ov.shape[0] - 1)], -1)
    intra = jv >= 0

    augmented = getattr(certify, "augmented", None)

    def check(r: Reactions, jvr: np.ndarray) -> Any:
        if augmented is not None:
            # the same certificate from the reactions as modifications of ``coupling``
            # (stability.certify_augmented: no O(N^2) copy of W per check)
            m = jvr >= 0
            internal = zip(r.i[m].tolist(), jvr[m].tolist(), r.w[m].tolist(),
                           r.added[m].tolist())
            ext = list(zip(r.i[~m].tolist(), r.w[~m].tolist()))
            return augmented(coupling, gains, internal=internal, external_edges=ext)
        W = np.array(coupling.W, dtype=float, copy=True)
        ext = []
        for k in range(len(r)):
            a = int(r.i[k])
            if jvr[k] >= 0:
                b = int(jvr[k])
                W[a, b] = (W[a, b] + r.w[k]) if r.added[k] else r.w[k]
            else:
                ext.append((a, float(r.w[k])))
        c2 = replace(coupling, W=W)
        return certify(c2, gains, external_edges=ext)

    def event(action: str, cert: Any, r: Reactions) -> dict:
        e = {"t": float(t), "type": "augmented_stability", "action": action,
             "stable": bool(cert.stable), "reactions": int(len(r))}
        sl = getattr(cert, "slowest", None)
        if sl is not None:
            e["slowest_real"] = float(np.real(sl))
        if ids is not None:
            e["vehicles"] = sorted({ids[int(a)] for a in r.i.tolist()}, key=repr)
        return e

    cert = check(reactions, jv)
    if cert.stable:
        return reactions, []
    events = [event("requested_unstable", cert, reactions)]
    for f in factors:
        w = np.where(intra, reactions.w * f, reactions.w)
        r = replace(reactions, w=w)
        c = check(r, jv)
        if c.stable:
            events.append(event(f"scale_intra_weights_{f:g}", c, r))
            return r, events
    keep = np.ones(len(reactions), bool)
    pair_w = {(int(a), int(b)): (float(w), k) for k, (a, b, w) in
              enumerate(zip(reactions.i, jv, reactions.w)) if b >= 0}
    for (a, b), (w_ab, k) in pair_w.items():
        if (b, a) in pair_w:
            w_ba = pair_w[(b, a)][0]
            if w_ab < w_ba or (w_ab == w_ba and a > b):
                keep[k] = False
    r = reactions.select(keep)
    c = check(r, jv[keep])
    if c.stable:
        events.append(event("break_mutual_reactions", c, r))
        return r, events
    r = reactions.select(~intra)
    c = check(r, jv[~intra])
    events.append(event("uo_reactions_only", c, r))
    return r, events
