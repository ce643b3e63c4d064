"""Formation topology at run time (paper Sec. II-A): membership, join / leave, active
discard, the connectivity-keeping rebuild and the reference-vehicle handover; the roles and
the RV rule themselves are formats/roles.py's.

Pure functions over frozen dataclasses; returns event dicts, must not write files or touch
PyBullet. Edges are (src, dst) pairs: T^F_{src->dst}, dst reacts to src ("a->b").
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from formats.errors import InputError
from formats.roles import SINK, Edge, reachable, roles, select_reference_vehicle


@dataclass(frozen=True)
class TopologyState:
    """The formation's current topology, membership and reference vehicle.

    Attributes
    ----------
    vehicles : frozenset of member ids (controlled, in the topology).
    edges : frozenset of (src, dst) reaction edges among members.
    rv : id of the reference vehicle.
    discarded : frozenset of ids removed (breakdown, out of range, left).
    down_links : frozenset of (src, dst) links that carry no messages (never re-added).
    """

    vehicles: frozenset[int]
    edges: frozenset[Edge]
    rv: int
    discarded: frozenset[int] = field(default_factory=frozenset)
    down_links: frozenset[Edge] = field(default_factory=frozenset)

    @classmethod
    def create(cls, vehicles: Iterable[int], edges: Iterable[Edge],
               reference_vehicle: int | str = "auto", *, file: str = "",
               key_path: str = "formation.reference_vehicle") -> TopologyState:
        """Initial state, nothing discarded and no link down.

        Raises InputError when a given RV is not a member or is a sink (a sink is accepted
        when it is the only vehicle).

        Parameters
        ----------
        vehicles : iterable of member ids.
        edges : iterable of (src, dst) reaction edges among them.
        reference_vehicle : int id, or "auto" (default): ``select_reference_vehicle``.
        file : str, the file an InputError names (default "").
        key_path : str, the key path an InputError names (default
            "formation.reference_vehicle").

        Returns
        -------
        TopologyState.
        """
        vs = frozenset(int(v) for v in vehicles)
        es = frozenset((int(a), int(b)) for a, b in edges)
        if reference_vehicle == "auto":
            rv = select_reference_vehicle(vs, es)
        else:
            rv = int(reference_vehicle)
            if rv not in vs:
                raise InputError(file, key_path, f"reference vehicle {rv} is not a vehicle")
            if roles(vs, es)[rv] == SINK and len(vs) > 1:
                raise InputError(file, key_path,
                                 f"vehicle {rv} is a sink (only reacts); a sink cannot be RV")
        return cls(vs, es, rv)

    def roles(self) -> dict[int, str]:
        """Topological role of each member.

        Returns
        -------
        dict id -> role ("sink", "relay", "non_reaction" or "isolated"; formats/roles.py).
        """
        return roles(self.vehicles, self.edges)

    def connected(self) -> bool:
        """Every member reachable from the RV along reaction edges.

        Returns
        -------
        bool.
        """
        return reachable(self.edges, self.rv, self.vehicles) == set(self.vehicles)


def _role_events(t: float, before: TopologyState, after: TopologyState) -> list[dict]:
    ev = []
    rb, ra = before.roles(), after.roles()
    for v in sorted(after.vehicles):
        old = (rb.get(v), "rv" if v == before.rv else "nrv")
        new = (ra[v], "rv" if v == after.rv else "nrv")
        if v in before.vehicles and old != new:
            ev.append({"t": t, "type": "role_change", "vehicle": v, "from": old[1],
                       "to": new[1], "topology_role_from": old[0], "topology_role_to": new[0]})
    return ev


def _edge_events(t: float, before: frozenset[Edge], after: frozenset[Edge],
                 reason: str) -> list[dict]:
    ev = []
    for a, b in sorted(before - after):
        ev.append({"t": t, "type": "topology_remove", "edge": f"{a}->{b}", "vehicle": b,
                   "object": a, "reason": reason})
    for a, b in sorted(after - before):
        ev.append({"t": t, "type": "topology_add", "edge": f"{a}->{b}", "vehicle": b,
                   "object": a, "reason": reason})
    return ev


def rebuild(state: TopologyState, positions: Mapping[int, Sequence[float] | np.ndarray] | None = None,
            *, comm_range: float | None = None) -> TopologyState:
    """Reconnect every member to the RV (our self-construction protocol; the paper leaves it open).

    While some member is not reachable from the RV: among all (reached a, unreached b)
    pairs whose link is not down (and not longer than ``comm_range`` when positions are
    given) take the closest one (without positions: lowest (a, b) ids) and add the
    bidirectional edge a<->b. Each addition joins a whole orphaned component, because the
    edges inside it are kept. Members that cannot be reconnected this way stay unreached;
    the caller discards them (``discard(..., reason="comm_range")``).

    Parameters
    ----------
    state : TopologyState to reconnect.
    positions : mapping id -> (D,) position [m], or None (default): without the positions
        of both ends the rebuild counts a link as length 0 (lowest ids first) and ignores
        ``comm_range`` for it.
    comm_range : float [m] or None (default), the longest link the rebuild may add.

    Returns
    -------
    TopologyState, ``state`` with the added edges (members, RV and down links unchanged).
    """
    edges = set(state.edges)
    vs = set(state.vehicles)
    pos = None if positions is None else {k: np.asarray(v, float) for k, v in positions.items()}
    while True:
        reached = reachable(edges, state.rv, vs)
        unreached = vs - reached
        if not unreached:
            break
        best = None
        for a in sorted(reached):
            for b in sorted(unreached):
                if (a, b) in state.down_links or (b, a) in state.down_links:
                    continue
                d = 0.0
                if pos is not None and a in pos and b in pos:
                    d = float(np.linalg.norm(pos[a] - pos[b]))
                    if comm_range is not None and d > comm_range:
                        continue
                k = (d, a, b)
                if best is None or k < best:
                    best = k
        if best is None:
            break
        _, a, b = best
        edges |= {(a, b), (b, a)}
    return replace(state, edges=frozenset(edges))


def discard(state: TopologyState, vehicle: int, t: float, reason: str,
            positions: Mapping[int, Sequence[float] | np.ndarray] | None = None, *,
            comm_range: float | None = None) -> tuple[TopologyState, list[dict]]:
    """Active discard (breakdown, beyond comm_range, failed comms) or a granted leave.

    Removes the node and its edges; if it was the RV a new RV is selected among the rest
    (``select_reference_vehicle``: an NRV takes over and the mission continues); then
    ``rebuild`` keeps every remaining vehicle connected to the RV. Members the rebuild
    cannot reach are discarded too (reason "unreachable"). A non-member leaves the state
    unchanged, with no events.

    Parameters
    ----------
    state : TopologyState before the discard.
    vehicle : int, id of the vehicle removed.
    t : float [s], simulation time, written into the events.
    reason : str, the events' ``reason`` (e.g. "breakdown", "comm_range", "leave").
    positions : mapping id -> (D,) position [m], or None (default): without the positions
        of both ends the rebuild counts a link as length 0 (lowest ids first) and ignores
        ``comm_range`` for it.
    comm_range : float [m] or None (default), the longest link the rebuild may add.

    Returns
    -------
    (new state, events: vehicle_discarded, topology_remove/add, role_change).
    """
    if vehicle not in state.vehicles:
        return state, []
    vs = state.vehicles - {vehicle}
    es = frozenset(e for e in state.edges if vehicle not in e)
    ev: list[dict] = [{"t": float(t), "type": "vehicle_discarded", "vehicle": vehicle,
                       "reason": reason}]
    if not vs:
        new = replace(state, vehicles=vs, edges=es, discarded=state.discarded | {vehicle})
        ev += _edge_events(float(t), state.edges, es, reason)
        return new, ev
    rv = state.rv if state.rv in vs else select_reference_vehicle(vs, es)
    new = TopologyState(vs, es, rv, state.discarded | {vehicle}, state.down_links)
    new = rebuild(new, positions, comm_range=comm_range)
    if state.rv not in vs:
        # re-select on the rebuilt graph (the takeover may prefer a better-connected relay)
        rv2 = select_reference_vehicle(new.vehicles, new.edges)
        if rv2 != rv and reachable(new.edges, rv2, new.vehicles) == set(new.vehicles):
            new = replace(new, rv=rv2)
    ev += _edge_events(float(t), state.edges, new.edges, reason)
    if state.rv != new.rv:
        ev.append({"t": float(t), "type": "role_change", "vehicle": state.rv, "from": "rv",
                   "to": "discarded"})
    ev += _role_events(float(t), state, new)
    # a rebuild that cannot reach everyone (everything beyond comm_range): discard the rest
    return _discard_unreached(new, ev, t, positions, comm_range)


def _discard_unreached(new: TopologyState, ev: list[dict], t: float, positions,
                       comm_range: float | None) -> tuple[TopologyState, list[dict]]:
    """Discard every member the rebuilt graph cannot reach from the RV; events appended."""
    unreached = set(new.vehicles) - reachable(new.edges, new.rv, new.vehicles)
    for v in sorted(unreached):
        new, more = discard(new, v, t, "unreachable", positions, comm_range=comm_range)
        ev += more
    return new, ev


def link_down(state: TopologyState, link: Iterable[Edge], t: float,
              positions: Mapping[int, Sequence[float] | np.ndarray] | None = None, *,
              comm_range: float | None = None) -> tuple[TopologyState, list[dict]]:
    """A link stops carrying messages: drop its edges (both directions of "a<->b" if given),
    remember it as down (never re-added) and rebuild so every member still follows the RV.

    Members the rebuild cannot reach are discarded (reason "unreachable").

    Parameters
    ----------
    state : TopologyState before the failure.
    link : iterable of (src, dst) pairs; each is taken down in both directions.
    t : float [s], simulation time, written into the events.
    positions : mapping id -> (D,) position [m], or None (default): without the positions
        of both ends the rebuild counts a link as length 0 (lowest ids first) and ignores
        ``comm_range`` for it.
    comm_range : float [m] or None (default), the longest link the rebuild may add.

    Returns
    -------
    (new state, events: topology_remove/add with reason "link_down", role_change,
    vehicle_discarded).
    """
    down = frozenset((int(a), int(b)) for a, b in link)
    down = down | frozenset((b, a) for a, b in down)
    es = state.edges - down
    new = rebuild(replace(state, edges=es, down_links=state.down_links | down), positions,
                  comm_range=comm_range)
    ev = _edge_events(float(t), state.edges, new.edges, "link_down")
    ev += _role_events(float(t), state, new)
    return _discard_unreached(new, ev, t, positions, comm_range)


def join(state: TopologyState, vehicle: int, t: float,
         positions: Mapping[int, Sequence[float] | np.ndarray] | None = None, *, links: int = 2,
         comm_range: float | None = None) -> tuple[TopologyState, list[dict]]:
    """Positive accept of a join request: the newcomer gets bidirectional edges to its
    ``links`` nearest members (without positions: the lowest ids), so it is a relay and
    reachable from the RV. Raises ValueError if no member is within ``comm_range``.

    A vehicle that is already a member leaves the state unchanged, with no events; joining
    an empty formation makes the newcomer the RV.

    Parameters
    ----------
    state : TopologyState before the join.
    vehicle : int, id of the newcomer (removed from ``discarded`` if it was there).
    t : float [s], simulation time, written into the events.
    positions : mapping id -> (D,) position [m], or None (default); without the newcomer's
        position the links go to the lowest ids and ``comm_range`` is not checked.
    links : int, how many members it links to (default 2, at least 1).
    comm_range : float [m] or None (default), the longest link it may get.

    Returns
    -------
    (new state, events: vehicle_joined, topology_add with reason "join", role_change).
    """
    if vehicle in state.vehicles:
        return state, []
    members = sorted(state.vehicles)
    pos = None if positions is None else {k: np.asarray(v, float) for k, v in positions.items()}
    if pos is not None and vehicle in pos:
        d = {m: float(np.linalg.norm(pos[m] - pos[vehicle])) for m in members if m in pos}
        order = sorted(d, key=lambda m: (d[m], m))
        if comm_range is not None:
            order = [m for m in order if d[m] <= comm_range]
    else:
        order = members
    if members and not order:
        raise ValueError(f"vehicle {vehicle}: no member within comm_range {comm_range}")
    es = set(state.edges)
    for m in order[:max(1, links)]:
        es |= {(m, vehicle), (vehicle, m)}
    vs = state.vehicles | {vehicle}
    rv = state.rv if members else vehicle
    new = TopologyState(vs, frozenset(es), rv, state.discarded - {vehicle}, state.down_links)
    ev = [{"t": float(t), "type": "vehicle_joined", "vehicle": vehicle}]
    ev += _edge_events(float(t), state.edges, new.edges, "join")
    ev += _role_events(float(t), state, new)
    return new, ev


def leave(state: TopologyState, vehicle: int, t: float,
          positions: Mapping[int, Sequence[float] | np.ndarray] | None = None, *,
          comm_range: float | None = None) -> tuple[TopologyState, list[dict]]:
    """Positive accept of a leave request: the same removal and rebuild as ``discard``.

    Parameters
    ----------
    state : TopologyState before the leave.
    vehicle : int, id of the vehicle leaving.
    t : float [s], simulation time, written into the events.
    positions : mapping id -> (D,) position [m], or None (default): without the positions
        of both ends the rebuild counts a link as length 0 (lowest ids first) and ignores
        ``comm_range`` for it.
    comm_range : float [m] or None (default), the longest link the rebuild may add.

    Returns
    -------
    (new state, events), as ``discard`` with reason "leave".
    """
    return discard(state, vehicle, t, "leave", positions, comm_range=comm_range)


def out_of_range(state: TopologyState, positions: Mapping[int, Sequence[float] | np.ndarray],
                 comm_range: float | Mapping[int, float]) -> tuple[frozenset[Edge], list[int]]:
    """Links longer than the radio range, and members with no member in range at all.

    Parameters
    ----------
    state : TopologyState whose edges and members are checked.
    positions : id -> (D,) position [m]; ids without a position are not checked.
    comm_range : float [m] or id -> range [m] (a link works when its length is within both
        ends' ranges).

    Returns
    -------
    (edges that cannot carry messages, ids beyond range of every other member) — the
    caller passes the first to ``link_down`` and the second to ``discard(reason="comm_range")``.
    """
    pos = {k: np.asarray(v, float) for k, v in positions.items()}

    def rng(v: int) -> float:
        return float(comm_range[v]) if isinstance(comm_range, Mapping) else float(comm_range)

    def ok(a: int, b: int) -> bool:
        return float(np.linalg.norm(pos[a] - pos[b])) <= min(rng(a), rng(b))

    bad = frozenset(e for e in state.edges if e[0] in pos and e[1] in pos and not ok(*e))
    alone = [v for v in sorted(state.vehicles)
             if v in pos and len(state.vehicles) > 1
             and not any(ok(v, u) for u in state.vehicles if u != v and u in pos)]
    return bad, alone
