"""Topology roles and the reference-vehicle rule (paper Sec. II-A): the meaning of a
mission's ``reference_vehicle: auto`` and the rule both levels use to pick an RV.

Pure functions over ids and (src, dst) edges, meaning dst reacts to src ("a->b" in a
mission, docs/formats.md); nothing else.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

Edge = tuple[int, int]

SINK = "sink"                  # only receives (reacts), never transmits
RELAY = "relay"                # both receives and transmits
NON_REACTION = "non_reaction"  # only transmits (a leader, a UO)
ISOLATED = "isolated"          # no edges at all


def edge_text(edges: Iterable[Edge]) -> list[str]:
    """Readable edge list, "a<->b" for both directions, sorted: ["1<->2", "2->3"].

    Parameters
    ----------
    edges : (src, dst) int pairs, dst reacting to src (duplicates count once).

    Returns
    -------
    list of str, "a->b" per one-way edge and "a<->b" (a < b) per pair of opposite edges,
        in order of (a, b).
    """
    es = set(edges)
    out = []
    for a, b in sorted(es):
        if (b, a) in es:
            if a < b:
                out.append(f"{a}<->{b}")
        else:
            out.append(f"{a}->{b}")
    return out


def roles(vehicles: Iterable[int], edges: Iterable[Edge]) -> dict[int, str]:
    """Topological role of every vehicle (paper Fig. 1).

    sink: in-edges only (only reacts); relay: in and out; non_reaction: out only;
    isolated: none.

    Parameters
    ----------
    vehicles : int vehicle ids.
    edges : (src, dst) int pairs, dst reacting to src; edges touching ids not in
        ``vehicles`` are ignored.

    Returns
    -------
    dict int -> str, each vehicle's role (:data:`SINK`, :data:`RELAY`,
        :data:`NON_REACTION` or :data:`ISOLATED`), by ascending id.
    """
    vs = set(vehicles)
    out_deg = {v: 0 for v in vs}
    in_deg = {v: 0 for v in vs}
    for a, b in edges:
        if a in vs and b in vs:
            out_deg[a] += 1
            in_deg[b] += 1
    res = {}
    for v in sorted(vs):
        i, o = in_deg[v] > 0, out_deg[v] > 0
        res[v] = RELAY if i and o else SINK if i else NON_REACTION if o else ISOLATED
    return res


def reachable(edges: Iterable[Edge], root: int, vehicles: Iterable[int]) -> set[int]:
    """Vehicles reachable from ``root`` along reaction edges (information flows src->dst).

    Parameters
    ----------
    edges : (src, dst) int pairs; edges touching ids not in ``vehicles`` are ignored.
    root : int, the vehicle to start from.
    vehicles : int vehicle ids.

    Returns
    -------
    set of int, including ``root`` itself (empty when ``root`` is not in ``vehicles``).
    """
    vs = set(vehicles)
    adj: dict[int, list[int]] = {}
    for a, b in edges:
        if a in vs and b in vs:
            adj.setdefault(a, []).append(b)
    seen = {root} if root in vs else set()
    stack = list(seen)
    while stack:
        a = stack.pop()
        for b in adj.get(a, ()):
            if b not in seen:
                seen.add(b)
                stack.append(b)
    return seen


def select_reference_vehicle(vehicles: Iterable[int], edges: Iterable[Edge]) -> int:
    """The paper's RV rules (Sec. II-A) with our documented tie-break.

    A sink is never RV. Candidates are ranked by, in order: (1) every other vehicle is
    reachable from it along reaction edges (the formation can follow it); (2) role relay
    before non-reaction before isolated; (3) most interconnections = distinct neighbours
    (either direction); (4) most directed edges (in + out); (5) lowest id.

    Parameters
    ----------
    vehicles : int vehicle ids.
    edges : (src, dst) int pairs, dst reacting to src; edges touching ids not in
        ``vehicles`` are ignored.

    Returns
    -------
    int, the RV's id.

    Raises
    ------
    ValueError if there is no vehicle, or only sinks (impossible for a graph with edges).
    """
    vs = sorted(set(vehicles))
    es = [(a, b) for a, b in edges if a in vs and b in vs]
    if not vs:
        raise ValueError("no vehicle left to be the reference vehicle")
    rl = roles(vs, es)
    nbrs: dict[int, set[int]] = {v: set() for v in vs}
    ndir = {v: 0 for v in vs}
    for a, b in es:
        nbrs[a].add(b)
        nbrs[b].add(a)
        ndir[a] += 1
        ndir[b] += 1
    rank = {RELAY: 2, NON_REACTION: 1, ISOLATED: 0}
    cands = [v for v in vs if rl[v] != SINK]
    if not cands:
        raise ValueError("only sink vehicles remain; a sink cannot be the reference vehicle")
    nall = len(vs)

    def key(v: int) -> tuple:
        return (len(reachable(es, v, vs)) == nall, rank[rl[v]], len(nbrs[v]), ndir[v], -v)

    return max(cands, key=key)


def resolve_reference_vehicle(mission: Any) -> int:
    """The RV id of a mission: its ``formation.reference_vehicle``, or
    :func:`select_reference_vehicle` over its vehicles and edges when that is "auto".

    Parameters
    ----------
    mission : a :class:`formats.mission.Mission` (anything with ``ids`` and ``formation``).

    Returns
    -------
    int, the RV's id.
    """
    rv = mission.formation.reference_vehicle
    if rv == "auto":
        return int(select_reference_vehicle(mission.ids, mission.formation.edges))
    return int(rv)
