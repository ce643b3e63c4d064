"""Who is in the formation and under control at each control step: the fault schedule's
events, the topology changes they cause (active discard, positive accept, link_down, comm
range), the RV handover, the certified coupling of the controlled members, and the commands
of the vehicles that are not controlled (executor/level2/stage.py runs it first in every
step).

Pure numpy and Python over executor/level2/topology.py and executor/level2/faults.py; the
comm-range test is one compiled kernel.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np

from executor.control.coupling import Coupling
from executor.control.stability import certify
from executor.level2.faults import FaultSchedule, FaultStatus, coast_accel, runaway_accel
from executor.level2.topology import TopologyState, discard, join, leave, link_down
from formats.roles import edge_text, select_reference_vehicle

__all__ = ["Membership", "MemberStep", "spanning_tree", "no_override"]

#: per fleet size, the read-only (N, 2) NaN overrides of a step that overrides nobody
_NO_OVERRIDE: dict[int, np.ndarray] = {}


def no_override(n: int) -> np.ndarray:
    """The read-only (N, 2) NaN rows of a step that overrides nobody (compared by identity).

    Parameters
    ----------
    n : int, the number of vehicles.

    Returns
    -------
    (N, 2) float array, shared per size.
    """
    a = _NO_OVERRIDE.get(n)
    if a is None:
        a = _NO_OVERRIDE[n] = np.full((n, 2), np.nan)
        a.setflags(write=False)
    return a


class MemberStep(NamedTuple):
    """The fleet's composition at one step.

    status : the fault schedule's FaultStatus. members : (N,) bool, in the topology.
    controlled : (N,) bool, under their controller. coupling : the certified Coupling of
    the controlled members. override : (N, 2) [m/s^2], the uncontrolled vehicles'
    commands, NaN rows for the controlled (``no_override(n)`` when nobody). reset : (N,)
    bool, rows that regained control (``Membership.no_reset`` when none).
    """

    status: FaultStatus
    members: np.ndarray
    controlled: np.ndarray
    coupling: Coupling
    override: np.ndarray
    reset: np.ndarray


def spanning_tree(edges: Iterable[tuple[int, int]], root: int,
                  vehicles: Iterable[int]) -> list[tuple[int, int]]:
    """Breadth-first spanning tree of the directed reaction ``edges`` from ``root``.

    Each reached vehicle keeps one (parent, child) edge: the first by (BFS depth, parent id).
    Vehicles not reachable from ``root`` among ``vehicles`` get no edge (they track the
    reference point themselves, a stable single-vehicle loop).

    Parameters
    ----------
    edges : (parent, child) vehicle-id pairs. root : the root's id (the RV).
    vehicles : the ids that may be reached.

    Returns
    -------
    list of (parent, child) edges, in BFS order.
    """
    vs = set(vehicles)
    adj: dict[int, list[int]] = {}
    for a, b in sorted(edges):
        if a in vs and b in vs:
            adj.setdefault(a, []).append(b)
    out: list[tuple[int, int]] = []
    if root not in vs:
        return out
    seen = {root}
    frontier = [root]
    while frontier:
        nxt: list[int] = []
        for a in sorted(frontier):
            for b in adj.get(a, ()):
                if b not in seen:
                    seen.add(b)
                    out.append((a, b))
                    nxt.append(b)
        frontier = nxt
    return out


#: no rows: a perfect radio (Membership.step decides on the true positions)
_HEARD_NOTHING = np.zeros((0, 0, 4))
_HEARD_NOTHING.setflags(write=False)


class Membership:
    """The formation's topology, faults and control, one call per step (:meth:`step`).

    Parameters
    ----------
    mission : formats.mission.Mission. ids : vehicle ids in row order.
    context : the run's PolicyContext (max_accel, max_speed, dt). gains : the controller's
        gains (the topology's certificate).
    """

    def __init__(self, mission: Any, ids: Sequence[int], context: Any, gains: Any) -> None:
        from executor.level2 import kernels

        self._k = kernels
        self.ids = tuple(ids)
        self.n = n = len(self.ids)
        self._row = {v: k for k, v in enumerate(self.ids)}
        self.comm_range = np.array([mission.vehicle(i).comm_range for i in self.ids], float)
        self.context, self.gains, self.dt = context, gains, float(context.dt)
        self.faults = FaultSchedule(mission, self.ids)
        member0 = self.faults.initially_member()
        mids = [v for v, m in zip(self.ids, member0) if m]
        edges = [(a, b) for a, b in mission.formation.edges if a in mids and b in mids]
        rv = mission.formation.reference_vehicle
        if rv != "auto" and int(rv) not in mids:
            rv = "auto"
        self.topology = TopologyState.create(mids, edges, rv, file=str(mission.source))
        self.last_status: FaultStatus | None = None
        self._prev_controlled = np.zeros(n, bool)
        self._prev_controlled_src: np.ndarray | None = None   # the array it was copied from
        self._prev_unc = True                          # some vehicle was uncontrolled
        self._no_override = no_override(n)
        self.no_reset = np.zeros(n, bool)            # reset rows when nobody regains control
        self.no_reset.setflags(write=False)
        self._topo_dirty = True
        self.W = np.zeros((n, n))                    # the topology's weights (N, N)
        self._coupling: Coupling | None = None
        self._uncontrolled_key: bytes | None = None
        self._members_of: TopologyState | None = None
        self._members: tuple = ()
        # per topology: the comm-range test's member rows (int64) and their smallest
        # comm_range [m], or None with fewer than two members
        self._crd_of: TopologyState | None = None
        self._crd: tuple | None = None
        self._roles_key: tuple | None = None
        self._roles_val: tuple = ()
        # the last _topology result and what it depended on: the fault status object, the
        # topology object and the vehicles in the world (an unchanged step reuses it)
        self._topo_in: tuple | None = None
        self._topo_out: tuple = ()
        self._last_topo: tuple | None = None        # the _topology result of ``_last``
        self._last: MemberStep | None = None
        self._R: np.ndarray = _HEARD_NOTHING        # this step's radio estimates

    def step(self, t: float, p: np.ndarray, v: np.ndarray, inworld: np.ndarray,
             events: list[dict], R: np.ndarray = _HEARD_NOTHING) -> MemberStep:
        """Faults, topology, coupling and the uncontrolled vehicles' commands of one step.

        Parameters
        ----------
        t : float [s]. p, v : (N, 2) float [m], [m/s], true vehicle states (each vehicle's
            own; the uncontrolled ones' commands use them).
        inworld : (N,) bool, the vehicles in the world. events : appended to (fault and
            topology events).
        R : (N, N, 4) float [m], [m/s], what each vehicle last heard of each other
            (executor/level2/channel.py), or no rows (default: a perfect radio, the truth).
            The comm-range test of a member uses its own position and what it heard; the
            rebuild's and a join's link lengths use what the reference vehicle heard.

        Returns
        -------
        MemberStep.
        """
        self._R = R
        topo = self._topology(t, p, inworld, events)
        override, reset = self._uncontrolled(v, topo[0], topo[2])
        last = self._last
        if (last is not None and topo is self._last_topo and override is last.override
                and reset is last.reset):
            return last                                  # nothing changed: the same step
        self._last_topo = topo
        self._last = MemberStep(topo[0], topo[1], topo[2], topo[3], override, reset)
        return self._last

    def rv_row(self) -> int:
        """The reference vehicle's row (0 when it is not in the fleet).

        Returns
        -------
        int.
        """
        return self._row.get(self.topology.rv, 0)

    def roles(self, members: np.ndarray) -> tuple:
        """trajectory.csv roles (cached while the topology and the members stay the same).

        Parameters
        ----------
        members : (N,) bool.

        Returns
        -------
        tuple of N strings, 'rv' | 'nrv' | 'discarded'.
        """
        return self._roles(members)

    def _positions(self, p: np.ndarray) -> dict[int, np.ndarray]:
        """Every member's position as the reference vehicle knows it: its own, and what it
        heard of the others (the truth with a perfect radio)."""
        R, rv = self._R, self.topology.rv
        if R.shape[0] == 0 or rv not in self._row:
            return {v: p[self._row[v]] for v in self.topology.vehicles}
        seen = R[self._row[rv], :, 0:2]
        return {v: (p if v == rv else seen)[self._row[v]] for v in self.topology.vehicles}

    def _apply(self, res: tuple[TopologyState, list[dict]], events: list[dict]) -> None:
        new, ev = res
        if new != self.topology:
            self._topo_dirty = True
        self.topology = new
        events.extend(ev)

    def _member_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,) bool members of the current topology and their rows, by id (cached
        per topology)."""
        if self._members_of is not self.topology:
            members = np.array([vid in self.topology.vehicles for vid in self.ids], bool)
            members.setflags(write=False)
            rows = np.array([self._row[v] for v in sorted(self.topology.vehicles)], np.intp)
            self._members_of, self._members = self.topology, (members, rows)
        return self._members

    def _roles(self, members: np.ndarray) -> tuple:
        """trajectory.csv roles (cached while the topology and the members stay the same)."""
        key = (self.topology.rv, members.tobytes())
        if key != self._roles_key:
            self._roles_key = key
            self._roles_val = tuple("rv" if (vid == self.topology.rv and members[k]) else
                                    "nrv" if members[k] else "discarded"
                                    for k, vid in enumerate(self.ids))
        return self._roles_val

    def _comm_range_discards(self, t: float, p: np.ndarray, events: list[dict]) -> None:
        """Discard members with no other member within their comm_range (active discard)."""
        if self._crd_of is not self.topology:
            rows = self._member_rows()[1]
            self._crd_of = self.topology
            self._crd = ((np.ascontiguousarray(rows, np.int64), float(self.comm_range[rows].min()))
                         if len(rows) >= 2 else None)
        if self._crd is None:
            return                              # fewer than two members
        rows, reach = self._crd
        R = self._R
        if R.shape[0] == 0 and self._k._bbox_diagonal(p, rows) <= reach:
            return                              # every pair within range: nobody is alone
        alone = self._k._members_alone(p, R, rows, self.comm_range)
        if not alone.any():
            return
        mem = [self.ids[k] for k in rows.tolist()]
        for k in np.flatnonzero(alone):
            vid = mem[int(k)]
            self._apply(discard(self.topology, vid, t, "comm_range", self._positions(p),
                                comm_range=float(self.comm_range.min())), events)

    def _hand_over_rv(self, t: float, uncontrolled: np.ndarray, events: list[dict]) -> None:
        """An RV that is a member but not controlled (runaway) hands the role to an NRV."""
        st = self.topology
        if st.rv not in st.vehicles or not uncontrolled[self._row[st.rv]]:
            return
        cands = [v for v in st.vehicles if not uncontrolled[self._row[v]]]
        if not cands:
            return
        es = [(a, b) for a, b in st.edges if a in cands and b in cands]
        try:
            new_rv = select_reference_vehicle(cands, es)
        except ValueError:
            new_rv = min(cands)
        events.append({"t": float(t), "type": "role_change", "vehicle": st.rv, "from": "rv",
                       "to": "nrv", "reason": "rv_uncontrolled"})
        events.append({"t": float(t), "type": "role_change", "vehicle": new_rv, "from": "nrv",
                       "to": "rv", "reason": "rv_takeover"})
        self.topology = TopologyState(st.vehicles, st.edges, new_rv, st.discarded, st.down_links)
        self._topo_dirty = True

    def _coupling_for(self, t: float, uncontrolled: np.ndarray, events: list[dict]) -> Coupling:
        key = uncontrolled.tobytes()
        if not self._topo_dirty and self._coupling is not None and key == self._uncontrolled_key:
            return self._coupling
        st = self.topology
        members = np.array([v in st.vehicles for v in self.ids])
        rv = st.rv if st.rv in st.vehicles else self.ids[0]
        base = Coupling.from_topology(self.ids, st.edges, rv)
        self.W = np.array(base.W)
        drop = np.flatnonzero(~members | uncontrolled)
        c = base.without(drop) if drop.size else base
        if st.vehicles:
            cert = certify(c, self.gains, name="topology")
            if self._topo_dirty:
                events.append({"t": float(t), "type": "topology_certificate",
                               "stable": bool(cert.stable),
                               "slowest_real": float(cert.slowest.real),
                               "topology": cert.topology})
            if not cert.stable:
                # documented fallback: react along a spanning tree of the existing links,
                # rooted at the RV (every controlled vehicle reacts to one parent; the
                # coupled loop then has the single-vehicle spectrum, always certified)
                ctrl_ids = [v for k, v in enumerate(self.ids) if members[k] and not uncontrolled[k]]
                tree = spanning_tree(st.edges, rv, ctrl_ids)
                tc = Coupling.from_topology(self.ids, tree, rv)
                c = tc.without(drop) if drop.size else tc
                cert2 = certify(c, self.gains, name="spanning tree")
                W = np.array(tc.W)
                unc = ~members | uncontrolled
                W[unc, :] = self.W[unc, :]
                W[:, unc] = self.W[:, unc]
                self.W = W
                events.append({"t": float(t), "type": "stability_fallback",
                               "action": "spanning_tree", "edges": edge_text(tree),
                               "stable": bool(cert2.stable),
                               "slowest_real": float(cert2.slowest.real),
                               "unstable_slowest_real": float(cert.slowest.real)})
        self._topo_dirty = False
        self._uncontrolled_key = key
        self._coupling = c
        return c

    def _topology(self, t: float, p: np.ndarray, inworld: np.ndarray, events: list[dict]):
        """Faults -> topology changes (active discard, positive accept, link_down, comm
        range), the RV handover, and the coupling of the controlled members."""
        st = self.faults.step(t)
        self.last_status = st
        prev = self._topo_in
        steady = (prev is not None and st is prev[0] and self.topology is prev[1]
                  and (inworld is prev[2] or np.array_equal(inworld, prev[2])))
        if not steady:
            self._apply_faults(t, p, st, events)
        self._comm_range_discards(t, p, events)
        if steady and prev is not None and self.topology is prev[1]:
            # the same fault status (no fault event now), topology and world as the last
            # step: its members, controlled rows and coupling hold
            return self._topo_out

        members = self._member_rows()[0]
        uncontrolled_member = members & (st.runaway | st.broken | ~inworld)
        self._hand_over_rv(t, uncontrolled_member, events)
        controlled = members & ~st.runaway & ~st.broken & ~st.departed & ~st.waiting & inworld
        controlled.setflags(write=False)
        coupling = self._coupling_for(t, ~controlled & members, events)
        self._topo_in = (st, self.topology,
                         inworld if not inworld.flags.writeable else inworld.copy())
        self._topo_out = (st, members, controlled, coupling)
        return self._topo_out

    def _apply_faults(self, t: float, p: np.ndarray, st: FaultStatus, events: list[dict]) -> None:
        """The topology changes of this step's fault events (breakdown, leave, join,
        link_down)."""
        events.extend(st.events)
        for k in np.flatnonzero(st.broke_now):
            self._apply(discard(self.topology, self.ids[k], t, "breakdown", self._positions(p),
                                comm_range=float(self.comm_range.min())), events)
        for k in np.flatnonzero(st.left_now):
            self._apply(leave(self.topology, self.ids[k], t, self._positions(p),
                              comm_range=float(self.comm_range.min())), events)
        for k in np.flatnonzero(st.joined_now):
            if self.ids[k] in self.topology.vehicles or st.broken[k]:
                continue
            pos = self._positions(p)
            rv = self.topology.rv
            heard = self._R.shape[0] > 0 and rv in self._row
            pos[self.ids[k]] = self._R[self._row[rv], k, 0:2] if heard else p[k]
            try:
                res = join(self.topology, self.ids[k], t, pos,
                           comm_range=float(self.comm_range[k]))
            except ValueError:
                events.append({"t": t, "type": "join_refused", "vehicle": self.ids[k],
                               "reason": "comm_range"})
                continue
            self._apply(res, events)
        if st.new_down_links:
            links = [e for e in st.new_down_links if e[0] < e[1]]
            self._apply(link_down(self.topology, links, t, self._positions(p),
                                  comm_range=float(self.comm_range.min())), events)

    def _uncontrolled(self, v: np.ndarray, st: FaultStatus, controlled: np.ndarray):
        """Accelerations of the uncontrolled vehicles (coast to rest when broken down,
        driven when running away, leaving or waiting) and the rows that regained control."""
        if controlled is self._prev_controlled_src and not self._prev_unc:
            return self._no_override, self.no_reset  # the same rows, every vehicle controlled
        n = self.n
        unc = ~controlled
        self._prev_unc = bool(unc.any())
        override = self._no_override                 # read-only: nobody overridden
        if self._prev_unc:
            override = np.full((n, 2), np.nan)
            drive = unc & ~st.broken
            c = self.context
            a_drive = runaway_accel(v, st.drive_velocity, c.max_accel, c.max_speed, self.dt)
            a_coast = coast_accel(v, c.max_accel, self.dt)
            override[unc] = np.where(drive[unc, None], a_drive[unc], a_coast[unc])
        if controlled is self._prev_controlled_src:
            return override, self.no_reset         # the topology's same (read-only) rows
        reset = controlled & ~self._prev_controlled
        self._prev_controlled = controlled.copy()
        self._prev_controlled_src = controlled if not controlled.flags.writeable else None
        return override, reset

