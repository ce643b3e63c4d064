"""Algorithms 1 and 2 of the paper (Sec. III-B/C), as written: local formation
representations LFR_i = (LFG_i, LFT_i), the crossing point, intra-group (Algorithm 1) and
external (Algorithm 2) avoidance, and the merge of the vehicles' local views (Tables I-III).

Readable reference functions over frozen dataclasses; tests/level2/test_tables.py
reproduces Tables I-IV with them. The runtime's paper policy (executor/level2/paper.py)
computes the same reactions for the whole fleet at once (``kernels.paper_reactions``, whose
lines carry these line numbers); tests/level2/test_paper_policy.py compares the two on 200
random scenes.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

Edge = tuple[int, int]  # (src, dst): T^F_{src->dst}, dst reacts to src ("a->b")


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
    def build(cls, geometry: Mapping[int, Sequence[float] | np.ndarray], topology: Iterable[Edge],
              desired: Iterable[int] = ()) -> FR:
        """Build from a mapping id -> position and (src, dst) edges.

        Parameters
        ----------
        geometry : mapping node id -> (D,) position [m]; stored sorted by id as float tuples.
        topology : iterable of (src, dst) edges T^F_{src->dst}.
        desired : iterable of node ids whose position is a desired p^d (default none).

        Returns
        -------
        FR.
        """
        geo = tuple(sorted((int(k), tuple(float(x) for x in v)) for k, v in geometry.items()))
        return cls(geo, frozenset((int(a), int(b)) for a, b in topology), frozenset(desired))

    @property
    def nodes(self) -> frozenset[int]:
        """Ids present in the geometry."""
        return frozenset(k for k, _ in self.geometry)

    def positions(self) -> dict[int, np.ndarray]:
        """Positions of all nodes.

        Returns
        -------
        dict node id -> (D,) float array [m].
        """
        return {k: np.asarray(v, dtype=float) for k, v in self.geometry}

    def pos(self, node: int) -> np.ndarray:
        """Position of one node; KeyError if absent.

        Parameters
        ----------
        node : int, node id.

        Returns
        -------
        (D,) float array [m].
        """
        for k, v in self.geometry:
            if k == node:
                return np.asarray(v, dtype=float)
        raise KeyError(node)

    def with_position(self, node: int, p: np.ndarray, *, desired: bool = True) -> FR:
        """Copy with ``node`` placed at ``p`` (added if absent), marked desired.

        Parameters
        ----------
        node : int, node id.
        p : (D,) float array [m], its position.
        desired : bool, mark the node desired (default True); False removes the mark.

        Returns
        -------
        FR, the copy (topology unchanged).
        """
        geo = dict(self.geometry)
        geo[int(node)] = tuple(float(x) for x in np.asarray(p, dtype=float))
        des = self.desired | {int(node)} if desired else self.desired - {int(node)}
        return FR(tuple(sorted(geo.items())), self.topology, frozenset(des))

    def with_edge(self, edge: Edge) -> FR:
        """Copy with one more (src, dst) edge.

        Parameters
        ----------
        edge : (src, dst) edge T^F_{src->dst} to add.

        Returns
        -------
        FR, the copy (geometry and desired marks unchanged).
        """
        return FR(self.geometry, self.topology | {(int(edge[0]), int(edge[1]))}, self.desired)


def local_representation(fr: FR, i: int) -> FR:
    """LFR_i of vehicle i: the edges incident to i and the positions of i and its neighbours.

    Paper Table IV: LFT_1 = {T_1<->2, T_1<->3} for the triangle, LFG_1 = {p_L1, p_L2, p_L3}.

    Parameters
    ----------
    fr : FR, the global formation representation.
    i : int, vehicle id.

    Returns
    -------
    FR, LFR_i (its desired marks are those of ``fr`` among i and its neighbours).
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
    """True when i already reacts to j, i.e. T_{j->i} is in the topology (line 7).

    Parameters
    ----------
    topology : iterable of (src, dst) edges.
    i, j : int, the reacting vehicle and the object it may react to.

    Returns
    -------
    bool.
    """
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

    A UO never has an edge, so T_{j->i} is always added while j is inside i's alert area
    (line 8) and the UO becomes a non-reaction node.

    Parameters
    ----------
    i, j : vehicle id (runs the algorithm) and UO id.
    r_i : float [m], alert radius of i.
    lfr_ref : FR, i's current reference LFR (geometry of desired positions, topology).
    lfr_real : FR, i's current real LFR (sensed positions, including the UO's).

    Returns
    -------
    The next reference LFR_i: with T_{j->i} added and p^d_Lj = p_cross if
    |p_Li p^r_Lj| <= r_Vi, otherwise ``lfr_ref`` unchanged.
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
    i : int, the vehicle.
    r_i : float [m], alert radius of i.
    lfr_original : FR, i's reference LFR without any intruder.
    lfr_real : FR, i's sensed geometry (all objects i senses) and current topology.
    uo_ids : iterable of ids in ``lfr_real`` that are UOs (default none).

    Returns
    -------
    FR, i's next reference LFR, after Algorithm 1 or 2 for every sensed object in id order.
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

    Parameters
    ----------
    fr_original : FR, the global reference FR without any intruder.
    locals_ : mapping vehicle id -> that vehicle's reference LFR (``react_local``'s output).

    Returns
    -------
    FR, the global reference: original positions with every desired node moved to its mean
    candidate (and marked desired), topology the union of all edges.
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

    Parameters
    ----------
    fr_original : FR, the global reference FR without any intruder.
    fr_real : FR, the real geometry (all vehicles and UOs); its topology is not used, each
        vehicle keeps the LFT of ``fr_original``.
    alert_radius : mapping vehicle id -> alert radius r_Vi [m] of the reacting vehicles.
    uo_ids : iterable of ids in ``fr_real`` that are UOs (default none).

    Returns
    -------
    FR, the merged global reference (``merge_local``).
    """
    uos = frozenset(uo_ids)
    locals_ = {}
    for i, r in alert_radius.items():
        lfr_o = local_representation(fr_original, i)
        real = FR(fr_real.geometry, lfr_o.topology)
        locals_[i] = react_local(i, r, lfr_o, real, uo_ids=uos)
    return merge_local(fr_original, locals_)
