"""The Level 2 stage: per control step, faults -> topology -> sensing -> the avoidance
policy -> the augmented-formation certificate -> events, for the whole fleet.

Pure numpy over the topology / coupling / certificate modules and the policy
(executor/level2/policy.py); it must not import PyBullet, run the controller or integrate
motion: the runtime's pipeline (executor/pipeline.py) turns its :class:`Level2Output` into
the control stage's inputs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np

from executor.control.coupling import Coupling
from executor.control.linear import PAPER_GAINS, ControllerGains
from executor.control.stability import certify
from executor.level2.certificate import stabilise_reactions
from executor.level2.estimation import AlphaBetaEstimator
from executor.level2.events import ReactionTracker
from executor.level2.faults import FaultSchedule, FaultStatus, coast_accel, runaway_accel
from executor.level2.policy import FleetView, PolicyContext, PolicyOutput, SensedObjects, make_policy
from executor.level2.reactions import PAIR_ID_SPAN, Reactions
from executor.level2.topology import TopologyState, discard, join, leave, link_down
from formats.roles import edge_text, select_reference_vehicle

__all__ = ["Level2Output", "Level2Stage", "SteadyStep", "spanning_tree", "LEVEL2_RNG_STREAM",
           "WEIGHT_BINS_PER_OCTAVE"]

_NO_ROWS = np.zeros((0, 2))
_NO_KEY = np.zeros(0, np.int64)
_NO_FAC = np.zeros(0)
#: per fleet size, the read-only (N, 2) NaN overrides of a step that overrides nobody
_NO_OVERRIDE: dict[int, np.ndarray] = {}
_NO_FILTER = (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64))

#: The stage's noise generator is ``default_rng([mission.seed, LEVEL2_RNG_STREAM])``.
LEVEL2_RNG_STREAM = 2
#: Pair keys of the certificate cache: vehicle row * _ID_SPAN + object id.
_ID_SPAN = PAIR_ID_SPAN
#: The augmented-topology certificate is recomputed when the reacting pairs change or a
#: reaction weight moves to another 1/WEIGHT_BINS_PER_OCTAVE-octave bin (cache key).
WEIGHT_BINS_PER_OCTAVE = 2
#: The augmented certificate is recomputed at most this often [s]; in between, new reaction
#: pairs apply as requested. Chosen when one certificate was a dense N x N eigenproblem
#: (~100 ms at N = 500); by strongly connected components it now costs ~1 ms at N = 800
#: for trees with local cycles (docs/performance.md), so this limit could be lowered (not re-validated).
CERT_MIN_INTERVAL_S = 0.25
#: The steady step's reaction buffers hold at most this many reactions (vehicles x sensed
#: objects, if fewer); a step with more is finished by Python (memory, not speed: 80 bytes
#: per reaction).
STEADY_MAX_REACTIONS = 1 << 18
@dataclass(frozen=True)
class Level2Output:
    """What the runtime needs from Level 2 for one control step (vehicles in ``ids`` order).

    coupling : Coupling for ``formation_error`` — current topology (discards, link changes,
        RV handover), uncontrolled vehicles removed, formation terms replaced by an
        existing-edge reaction (Alg. 1 lines 8-11) zeroed.
    rv_index : int, row of the current reference vehicle.
    controlled : (N,) bool, vehicles under their controller this step.
    override_accel : (N, 2) float [m/s^2], acceleration of the uncontrolled vehicles
        (coast to rest, runaway, leave / wait); NaN where ``controlled``.
    extra_i : (K,) int; extra_target, extra_target_v, extra_disp : (K, 2) float [m], [m/s],
        [m]; extra_w : (K,) float — the reaction nodes for ``formation_error``.
    events : list of dicts for events.jsonl.
    roles : tuple of N strings, 'rv' | 'nrv' | 'discarded' (trajectory.csv role column).
    reset_controller : (N,) bool, rows that regained control this step (reset their states).
    members : (N,) bool, vehicles in the formation topology.
    reactions : the applied Reactions (diagnostics).
    extra_accel : (K, 2) float [m/s^2], each reaction's feed-forward (predictive reactions
        to non-cooperative objects, ``REACT_ACCEL_FRAC``; zero otherwise).
    evade_accel : (N, 2) float [m/s^2], last-resort evasion (executor/level2/evasion.py; predictive
        mode), NaN where the vehicle keeps its controller; None when off.
    """

    coupling: Coupling
    rv_index: int
    controlled: np.ndarray
    override_accel: np.ndarray
    extra_i: np.ndarray
    extra_target: np.ndarray
    extra_target_v: np.ndarray
    extra_disp: np.ndarray
    extra_w: np.ndarray
    events: list
    roles: tuple
    reset_controller: np.ndarray
    members: np.ndarray
    reactions: Reactions = field(repr=False, default_factory=Reactions.empty)
    extra_accel: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    evade_accel: np.ndarray | None = field(repr=False, default=None)

    def overrides(self) -> np.ndarray:
        """(N, 2) commands that bypass the controller this step [m/s^2]: ``override_accel``
        for the uncontrolled vehicles, ``evade_accel`` where a controlled vehicle evades;
        NaN rows where the controller's command is applied (read-only when nobody is)."""
        if self.override_accel is _NO_OVERRIDE.get(len(self.controlled)) and (
                self.evade_accel is None):
            return self.override_accel               # read-only NaN rows: nobody overridden
        over = np.where(self.controlled[:, None], np.nan, self.override_accel)
        if self.evade_accel is not None:
            ev = ~np.isnan(self.evade_accel[:, 0])
            if ev.any():
                over[ev] = self.evade_accel[ev]
        return over


class SteadyStep(NamedTuple):
    """What a steady Level 2 step (``Level2Stage.step_steady``) gives the runtime: the
    topology and the roles are those of the last step (no reset, no event, no evasion).

    coupling : the topology's Coupling (formation terms a reaction replaces: ``skip``).
    controlled : (N,) bool. override : (N, 2) the uncontrolled vehicles' accelerations
    [m/s^2], NaN rows for the controlled (``Level2Output.overrides``, no evasion).
    ex_i : (K,) int64 reacting rows, ascending; ex_f : (K, 9) their terms [target, target
    velocity, displacement, weight, feed-forward acceleration]; skip : (E,) bool over
    ``coupling.csr``'s entries.
    """

    coupling: Coupling
    controlled: np.ndarray
    override: np.ndarray
    ex_i: np.ndarray
    ex_f: np.ndarray
    skip: np.ndarray


def spanning_tree(edges: Iterable[tuple[int, int]], root: int,
                  vehicles: Iterable[int]) -> list[tuple[int, int]]:
    """Breadth-first spanning tree of the directed reaction ``edges`` from ``root``.

    Each reached vehicle keeps one (parent, child) edge: the first by (BFS depth, parent id).
    Vehicles not reachable from ``root`` among ``vehicles`` get no edge (they track the
    reference point themselves, a stable single-vehicle loop).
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


class Level2Stage:
    """Reactive Level 2 of the whole fleet (paper Sec. II-A, III-B/C), one call per step.

    Parameters
    ----------
    mission : formats.mission.Mission (vehicles, formation, uos, faults, avoidance,
        sensor_noise_m, seed).
    ids : vehicle ids in array order; default ``mission.ids``.
    gains : controller used by every vehicle (for the stability certificate).
    dt : control period [s].
    rng : generator for the sensing noise; default ``default_rng([seed, LEVEL2_RNG_STREAM])``.
    policy : the avoidance policy (executor/level2/policy.py), or a factory ``ctx -> policy``;
        default the one the mission's ``avoidance`` key names, built with ``policy_options``.

    Vehicles sense every body in the world (other vehicles, present UOs) within their
    ``sensing_range``, positions only, with ``sensor_noise_m`` Gaussian noise (one draw per
    object per step, shared by the fleet); members' velocities come over the formation
    links, non-members' (UOs, broken-down, discarded) from an alpha-beta filter, when the
    policy uses velocities.
    """

    def __init__(self, mission: Any, ids: Sequence[int] | None = None,
                 gains: ControllerGains = PAPER_GAINS, dt: float = 1 / 60, *,
                 rng: np.random.Generator | None = None, policy: Any = None,
                 **policy_options: Any) -> None:
        from executor.level2 import kernels

        self._k = kernels                           # the compiled kernels (numba: lazily)
        self.mission = mission
        self.ids = tuple(int(i) for i in (mission.ids if ids is None else ids))
        self.n = n = len(self.ids)
        self._row = {v: k for k, v in enumerate(self.ids)}
        specs = [mission.vehicle(i) for i in self.ids]
        self.radius = np.array([s.radius for s in specs], float)
        self.comm_range = np.array([s.comm_range for s in specs], float)
        self.gains = gains
        self.dt = float(dt)
        self.context = PolicyContext(
            mission, self.ids, self.dt, self.radius,
            np.array([s.alert_radius for s in specs], float),
            np.array([s.danger_radius for s in specs], float),
            np.array([s.max_accel for s in specs], float),
            np.array([s.max_speed for s in specs], float),
            np.array([s.sensing_range for s in specs], float))
        if policy is None:
            name = str(getattr(mission, "avoidance", "predictive") or "predictive")
            policy = make_policy(name, self.context) if not policy_options else \
                _with_options(name, self.context, policy_options)
        elif not hasattr(policy, "react"):
            policy = policy(self.context)             # a factory: PolicyContext -> policy
        self.policy = policy
        self.mode = policy.name
        self.noise = float(getattr(mission, "sensor_noise_m", 0.0) or 0.0)
        self.rng = rng if rng is not None else np.random.default_rng(
            [int(getattr(mission, "seed", 0)), LEVEL2_RNG_STREAM])
        self.uo_ids = tuple(int(u.id) for u in getattr(mission, "uos", ()))
        self.uo_radius = np.array([float(u.radius) for u in getattr(mission, "uos", ())], float)
        self.faults = FaultSchedule(mission, self.ids)
        self.estimator = AlphaBetaEstimator.for_noise(self.noise, self.dt)
        self.tracker = ReactionTracker()

        member0 = self.faults.initially_member()
        mids = [v for v, m in zip(self.ids, member0) if m]
        edges = [(a, b) for a, b in mission.formation.edges if a in mids and b in mids]
        rv = mission.formation.reference_vehicle
        if rv != "auto" and int(rv) not in mids:
            rv = "auto"
        self.topology = TopologyState.create(mids, edges, rv, file=str(mission.source))
        self._prev_controlled = np.zeros(n, bool)
        self._prev_controlled_src: np.ndarray | None = None   # the array it was copied from
        self._prev_unc = True                          # some vehicle was uncontrolled
        self._no_override = _NO_OVERRIDE.setdefault(n, np.full((n, 2), np.nan))
        self._no_override.setflags(write=False)
        self.no_override = self._no_override         # ... as the runtime compares them
        self.no_reset = np.zeros(n, bool)            # Level2Output.reset_controller when nobody
        self.no_reset.setflags(write=False)
        self._all_in = np.ones(n, bool)               # every vehicle in the world
        self._all_in.setflags(write=False)
        self._cert_key: np.ndarray | None = None     # the key of the last decision
        self._cert_pairs = np.zeros(0, np.int64)      # decided pairs (i * _ID_SPAN + id), sorted
        self._cert_fac = np.zeros(0)                  # their weight factors
        self._cert_action = "as_requested"
        self._cert_t = -np.inf
        self._topo_dirty = True
        self._topo_W = np.zeros((n, n))
        self._coupling: Coupling | None = None
        self._uncontrolled_key: bytes | None = None
        self.last_status: FaultStatus | None = None
        self._last: tuple | None = None
        self._sense_key: tuple | None = None
        self._members_of: TopologyState | None = None
        self._members: tuple = ()
        # per topology: the comm-range test's member rows (int64) and their smallest
        # comm_range [m], or None with fewer than two members
        self._crd_of: TopologyState | None = None
        self._crd: tuple | None = None
        self._roles_key: tuple | None = None
        self._roles_val: tuple = ()
        self._sense_layout: tuple = ()
        self._sense_arrays: tuple = (None,) * 5   # what the layout was last looked up for
        self._sensed_ids: list = []
        self._ids_list = list(self.ids)
        # the steady step's fixed arguments: (layout, coupling, filter state, arguments)
        self._steady_fixed: tuple = (None, None, None, ())
        self._policy_steady = getattr(self.policy, "steady", None)
        # the last _topology result and what it depended on: the fault status object, the
        # topology object and the vehicles in the world (a steady step reuses it)
        self._topo_in: tuple | None = None
        self._topo_out: tuple = ()

    # ------------------------------------------------------------------ topology helpers

    def _positions(self, p: np.ndarray) -> dict[int, np.ndarray]:
        return {v: p[self._row[v]] for v in self.topology.vehicles}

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
        if self._k.bbox_diagonal(p, rows) <= reach:
            return                              # every pair within range: nobody is alone
        mem = [self.ids[k] for k in rows.tolist()]
        alone = self._k.members_alone(p, rows, self.comm_range)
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
        self._topo_W = np.array(base.W)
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
                W[unc, :] = self._topo_W[unc, :]
                W[:, unc] = self._topo_W[:, unc]
                self._topo_W = W
                events.append({"t": float(t), "type": "stability_fallback",
                               "action": "spanning_tree", "edges": edge_text(tree),
                               "stable": bool(cert2.stable),
                               "slowest_real": float(cert2.slowest.real),
                               "unstable_slowest_real": float(cert.slowest.real)})
        self._topo_dirty = False
        self._uncontrolled_key = key
        self._coupling = c
        self._cert_key = None
        return c

    # ------------------------------------------------------------------ stability cache

    def _stabilise(self, t: float, r: Reactions, coupling: Coupling, ov_ctrl: np.ndarray,
                   oids: np.ndarray, events: list[dict]) -> Reactions:
        """The reactions the augmented-formation certificate admits. A certificate is
        computed when the reacting pairs (or their weights' bins) change, at most every
        CERT_MIN_INTERVAL_S; otherwise the last decision (a factor per pair) applies: one
        comparison of the pair keys, no per-pair Python."""
        k = self._k
        if len(r) == 0:
            self._cert_key = _NO_KEY
            self._cert_pairs, self._cert_fac = _NO_KEY, _NO_FAC
            return r
        prev = self._cert_key
        key, same = k.cert_key(r.i, r.j, np.ascontiguousarray(oids, np.int64), r.added,
                               np.ascontiguousarray(r.w, float), WEIGHT_BINS_PER_OCTAVE,
                               _ID_SPAN, _NO_KEY if prev is None else prev, prev is not None)
        pair = key[:len(r)]                                      # sorted: r is sorted by (i, j)
        due = t - self._cert_t >= CERT_MIN_INTERVAL_S or prev is None
        if not same and due:
            self._cert_t = t
            out, ev = stabilise_reactions(r, certify, coupling, self.gains,
                                          object_vehicle_index=ov_ctrl, t=t, ids=self.ids)
            action = ev[-1]["action"] if ev else "as_requested"
            if action != self._cert_action:
                # log changes of the applied decision only (not every re-certification)
                events.extend(ev if ev else [{"t": float(t), "type": "augmented_stability",
                                              "action": "as_requested", "stable": True,
                                              "reactions": int(len(r))}])
                self._cert_action = action
            kept = out.i.astype(np.int64) * _ID_SPAN + oids[out.j].astype(np.int64)
            order = np.argsort(kept, kind="stable")
            w_in = r.w[np.searchsorted(pair, kept[order])]
            self._cert_pairs = kept[order]
            self._cert_fac = out.w[order] / np.maximum(w_in, 1e-300)
            self._cert_key = key
            same = True
            if not ev:
                return r
        # the decided factor of each pair; pairs the last decision did not see are applied
        # as requested between certificates (safety first), dropped right after one
        fac, one = k.cert_factors(pair, self._cert_pairs, self._cert_fac, 0.0 if same else 1.0)
        if one:
            return r
        keep = fac > 0
        return replace(r, w=r.w * fac).select(keep)

    # ------------------------------------------------------------------ the step

    def step(self, t: float, p: np.ndarray, v: np.ndarray, active: np.ndarray | None = None,
             uo_present: np.ndarray | None = None, uo_p: np.ndarray | None = None, *,
             v_ref: np.ndarray | None = None) -> Level2Output:
        """One control step of Level 2 for the whole fleet.

        Parameters
        ----------
        t : float [s], simulation time (non-decreasing between calls).
        p, v : (N, 2) float arrays [m], [m/s], true vehicle positions and velocities.
        active : (N,) bool, vehicles that exist in the world (default all).
        uo_present : (M,) bool, UOs spawned (``UOSet.state``); default all when uo_p given.
        uo_p : (M, 2) float array [m], true UO positions (the stage adds the sensing noise).
        v_ref : (2,) or (N, 2) float array [m/s], the formation's desired velocity of each
            vehicle (ref_v + slot_v), passed to the policy (the predictive policy damps a
            dodging vehicle's speed relative to it). Recommended.

        Returns
        -------
        Level2Output.
        """
        t = float(t)
        p = np.ascontiguousarray(p, float)         # one copy here, none in the kernels
        v = np.ascontiguousarray(v, float)
        inworld = self._all_in if active is None else np.asarray(active, bool)
        m = 0 if uo_p is None else int(np.asarray(uo_p).shape[0])
        uo_p = np.zeros((0, 2)) if uo_p is None else np.ascontiguousarray(uo_p, float)
        upres = np.ones(m, bool) if uo_present is None else np.asarray(uo_present, bool)
        if m != len(self.uo_ids) or upres.shape != (m,):
            raise ValueError(f"uo_p / uo_present must have one row per mission UO "
                             f"({len(self.uo_ids)}), got {m} and {upres.shape}")
        return self._step(t, p, v, inworld, upres, uo_p, v_ref, False)

    def step_steady(self, t: float, p: np.ndarray, v: np.ndarray, uo_present: np.ndarray,
                    uo_p: np.ndarray, v_ref: np.ndarray) -> Level2Output | SteadyStep:
        """:meth:`step` for the runtime's pipeline (every vehicle in the world; p, v (N, 2)
        and uo_p (M, 2) float64, C-contiguous; v_ref (N, 2)): on a step where nothing
        changes — the same topology, faults, sensed objects and policy state, no event, no
        certificate due — one compiled call (``kernels.steady_step``) and a
        :class:`SteadyStep`; otherwise the :class:`Level2Output` of :meth:`step`. Both give
        the control stage the same inputs (tests/level2/test_steady.py)."""
        return self._step(float(t), np.ascontiguousarray(p), np.ascontiguousarray(v),
                          self._all_in, uo_present, np.ascontiguousarray(uo_p), v_ref, True)

    def _step(self, t: float, p: np.ndarray, v: np.ndarray, inworld: np.ndarray,
              upres: np.ndarray, uo_p: np.ndarray, v_ref: np.ndarray | None,
              steady: bool) -> Any:
        n = self.n
        events: list[dict] = []
        st, members, controlled, coupling = self._topology(t, p, inworld, events)
        override, reset = self._uncontrolled(v, st, controlled)
        objects = out = None
        if steady and not events and reset is self.no_reset:
            objects = self._steady(t, p, v, v_ref, upres, uo_p, members, controlled,
                                   coupling, st, override)
            if type(objects) is SteadyStep:
                return objects
            if type(objects) is tuple:
                objects, out = objects        # the policy's output of this step
        if objects is None:
            objects = self._sense(t, p, v, inworld, upres, uo_p, members, controlled, st)
        vr = None
        if v_ref is not None:
            vr = np.array(v_ref, float)
            if vr.shape != (n, 2):
                vr = np.array(np.broadcast_to(vr, (n, 2)))
        fleet = FleetView(t, p, v, vr, controlled, members, self._row.get(self.topology.rv, 0),
                          self._topo_W)
        if out is None:
            out = self.policy.react(fleet, objects)
        self._last = (fleet, objects)
        coupled = objects.coupled if out.coupled is None else np.asarray(out.coupled, np.intp)
        oids = objects.ids
        # the augmented-topology certificate and its fallback: reactions to controlled
        # members that couple to them are internal edges; everything else is an exogenous
        # node (UOs, uncontrolled vehicles, reactions anchored at i's own gap point)
        r0 = out.reactions
        r = self._stabilise(t, r0, coupling, coupled, oids, events)
        accel = _rows_of(r0, r, out.accel)
        events.extend(self.tracker.update(t, r, self.ids, self._oids_list))
        if len(r) and not r.added.all():
            rp = r.replaced_pairs(coupled)
            if len(rp):
                W = np.array(coupling.W)
                W[rp[:, 0], rp[:, 1]] = 0.0
                coupling = Coupling(coupling.ids, W, coupling.w_ref, coupling.rv)
        events.extend(out.events)
        if out.reset is not None:
            reset = reset | out.reset
        rv_index = self._row[self.topology.rv] if self.topology.rv in self._row else 0
        roles = self._roles(members)
        return Level2Output(coupling, rv_index, controlled, override, r.i, r.target,
                            r.target_v, r.disp, r.w,
                            events, roles, reset, members, r, accel, out.override)

    def filter(self, u: np.ndarray) -> np.ndarray | None:
        """The policy's filter on this step's commands u (N, 2) [m/s^2] (after
        :meth:`step`): the changed commands, or None to keep them."""
        if self._last is None:
            return None
        return self.policy.filter(*self._last, u)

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
            pos[self.ids[k]] = p[k]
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

    def _sense(self, t: float, p: np.ndarray, v: np.ndarray, inworld: np.ndarray,
               upres: np.ndarray, uo_p: np.ndarray, members: np.ndarray,
               controlled: np.ndarray, st: FaultStatus) -> SensedObjects:
        """Every body in the world, positions only (+ noise); velocities broadcast by the
        members and estimated for everything else, when the policy uses them."""
        vrow, urow, oids, isveh, ov, orad, coupled, comms, sensed = self._sense_rows(
            inworld, upres, members, controlled, st)
        uses_v = self.policy.uses_velocities
        est = self.estimator.state_for(self._sensed_ids) if uses_v else None
        if est is not None or not uses_v:
            # the same objects as the last step: one compiled call
            mo = len(vrow) + len(urow)
            draws = (self.rng.normal(0.0, self.noise, (mo, 2)) if self.noise > 0 and mo
                     else _NO_ROWS)
            x, xv, tl, cnt = est if est is not None else _NO_FILTER
            p_obj, ve = self._k.sense_step(p, uo_p, self._vrow64, self._urow64, draws, v, self._ov64,
                                   comms, self._sensed64, x, xv, tl, cnt, t,
                                   self.estimator.alpha, self.estimator.beta,
                                   uses_v and est is not None)
            return SensedObjects(oids, p_obj, ve if len(ve) else None, orad, isveh, ov,
                                 coupled)
        p_obj = np.concatenate([p[vrow], uo_p[urow]]) if len(urow) else p[vrow]
        if self.noise > 0 and len(p_obj):
            p_obj = p_obj + self.rng.normal(0.0, self.noise, p_obj.shape)
        v_est = None
        if self.policy.uses_velocities and len(p_obj):
            v_est = np.zeros_like(p_obj)
            v_est[comms] = v[ov[comms]]
            if len(sensed):
                _, v_est[sensed] = self.estimator.update(t, self._sensed_ids, p_obj[sensed])
        return SensedObjects(oids, p_obj, v_est, orad, isveh, ov, coupled)

    def _sense_rows(self, inworld, upres, members, controlled, st) -> tuple:
        """The sensing layout (``_layout``) of this composition of the world, cached (the
        same arrays as the last call, the UOs present compared by value)."""
        ub = upres.tobytes()
        last = self._sense_arrays
        if (inworld is last[0] and members is last[1] and controlled is last[2]
                and st is last[3] and ub == last[4]):
            return self._sense_layout
        key = (inworld.tobytes(), ub, members.tobytes(), controlled.tobytes(),
               st.broken.tobytes())
        self._sense_arrays = (inworld if not inworld.flags.writeable else None,
                              members if not members.flags.writeable else None,
                              controlled if not controlled.flags.writeable else None, st, ub)
        if key != self._sense_key:
            self._sense_key, self._sense_layout = key, self._layout(inworld, upres, members,
                                                                    controlled, st)
        return self._sense_layout

    def _steady(self, t, p, v, v_ref, upres, uo_p, members, controlled, coupling, st,
                override):
        """The steady step (see :meth:`step_steady`): a SteadyStep; (SensedObjects,
        PolicyOutput) of this step when the kernel leaves the certificate and the events to
        Python; the SensedObjects alone when it leaves the policy too; None when the step
        cannot be steady (nothing done)."""
        pol = self._policy_steady() if self._policy_steady is not None else None
        if pol is None:
            return None
        lay = self._sense_rows(self._all_in, upres, members, controlled, st)
        vrow, urow, oids, isveh, ov, orad, coupled, comms, sensed = lay
        mo = len(oids)
        est = self.estimator.state_for(self._sensed_ids) if len(sensed) else _NO_FILTER
        track = self.tracker.keys_for(self._ids_list, self._oids_list)
        if est is None or not mo or track is None:
            return None
        held, evading, sq_held = pol
        draws = self.rng.normal(0.0, self.noise, (mo, 2)) if self.noise > 0 else _NO_ROWS
        prev = self._cert_key
        due = prev is None or t - self._cert_t >= CERT_MIN_INTERVAL_S
        fixed = self._steady_fixed
        if fixed[0] is not lay or fixed[1] is not coupling or fixed[2] is not est[0]:
            fixed = self._steady_fixed = (lay, coupling, est[0],
                                          self._steady_arguments(lay, coupling, est))
        out = fixed[3][-1]
        status, nk, k_pre, nkeys, nh, nb = self._k.steady_step(
            p, v, v_ref, uo_p, draws, t, controlled, held, evading, sq_held,
            (_NO_KEY if prev is None else prev, prev is not None, due, self._cert_pairs,
             self._cert_fac, _ID_SPAN, WEIGHT_BINS_PER_OCTAVE), track,
            fixed[3])
        objects = (SensedObjects(oids, out[0].copy(), out[1].copy(), orad, isveh, ov, coupled)
                   if status else None)
        if status == 3 or status == 4:
            # the policy's step is done: the certificate and the events are Python's
            self.policy.steady_done(t, v, out[5][:nkeys].copy(), nh, out[6], out[7],
                                    out[11][:nb])
            f, q = out[8][:nk], out[9][:nk]
            r0 = Reactions(q[:, 0].copy(), q[:, 1].copy(), f[:, 0:2].copy(), f[:, 2:4].copy(),
                           f[:, 6].copy(), q[:, 2] != 0, f[:, 4:6].copy(), f[:, 7].copy(),
                           q[:, 3] != 0, f[:, 8].copy(), f[:, 9].copy())
            return objects, PolicyOutput(r0, coupled=out[10].astype(np.intp),
                                         accel=f[:, 10:12].copy())
        if status:
            return objects
        self.policy.steady_done(t, v, out[5][:nkeys], nh, out[6], out[7], out[11][:nb])
        if not k_pre:
            self._cert_key = _NO_KEY
            self._cert_pairs, self._cert_fac = _NO_KEY, _NO_FAC
        self._last = None
        return SteadyStep(coupling, controlled, override, out[2][:nk], out[3][:nk], out[4])

    def _steady_arguments(self, lay: tuple, coupling: Coupling, est: tuple) -> tuple:
        """``kernels.steady_step``'s ``fixed`` argument for this layout of the sensed
        objects, coupling and filter state, with new output buffers."""
        vrow, urow, oids, isveh, ov, orad, coupled, comms, sensed = lay
        n, mo = self.n, len(oids)
        cap = min(n * mo, STEADY_MAX_REACTIONS)
        ptr, idx, _ = coupling.csr
        out = (np.zeros((mo, 2)), np.zeros((mo, 2)), np.zeros(cap, np.int64), np.zeros((cap, 9)),
               np.zeros(len(idx), bool), np.zeros(cap, np.int64), np.zeros(n, np.int64),
               np.zeros((n, 2)), np.zeros((cap, 12)), np.zeros((cap, 4), np.int64),
               np.zeros(mo, np.int64), np.zeros(cap, np.int64))
        sense = (self._vrow64, self._urow64, self._ov64, comms, self._sensed64, *est,
                 self.estimator.alpha, self.estimator.beta)
        objects = (self._oids64, orad, np.ascontiguousarray(coupled, np.int64))
        return (sense, objects, self._topo_W, *self.policy.steady_constants(n), ptr, idx, out)

    def _layout(self, inworld, upres, members, controlled, st):
        """The sensed objects' rows, ids and kinds for one composition of the world (cached
        while it stays the same): vehicles in the world, then the UOs present."""
        vrow = np.flatnonzero(inworld)
        urow = np.flatnonzero(upres)
        oids = np.array([self.ids[k] for k in vrow] + [self.uo_ids[k] for k in urow], int)
        isveh = np.r_[np.ones(len(vrow), bool), np.zeros(len(urow), bool)]
        ov = np.r_[vrow, -np.ones(len(urow), int)].astype(np.intp)
        orad = np.r_[self.radius[vrow], self.uo_radius[urow]] if len(upres) else self.radius[vrow]
        coupled = np.where((ov >= 0) & controlled[np.maximum(ov, 0)], ov, -1).astype(np.intp)
        # members broadcast their state (the formation's links); everything else — UOs,
        # broken-down and discarded vehicles — is tracked from sensed positions
        comms = np.r_[members[vrow] & ~st.broken[vrow], np.zeros(len(urow), bool)]
        sensed = np.flatnonzero(~comms)
        self._sensed_ids = oids[sensed].tolist()
        self._oids_list = oids.tolist()
        self._vrow64, self._urow64 = vrow.astype(np.int64), urow.astype(np.int64)
        self._ov64, self._sensed64 = ov.astype(np.int64), sensed.astype(np.int64)
        self._oids64 = np.ascontiguousarray(oids, np.int64)
        return vrow, urow, oids, isveh, ov, orad, coupled, comms, sensed


def _rows_of(before, after, accel: np.ndarray | None) -> np.ndarray:
    """The rows of ``accel`` (one per reaction of ``before``) for the reactions ``after``
    kept (the certificate keeps a subset, in order; pairs (i, j) are unique)."""
    if accel is None or not len(after):
        return np.zeros((len(after), 2))
    if len(after) == len(before):
        return np.asarray(accel, float)
    m = int(max(before.j.max(), after.j.max())) + 1
    kb = before.i.astype(np.int64) * m + before.j
    ka = after.i.astype(np.int64) * m + after.j
    return np.asarray(accel, float)[np.searchsorted(kb, ka)]


def _with_options(name: str, ctx: PolicyContext, options: dict) -> Any:
    """The built-in policy ``name`` built with keyword ``options`` (tests and benches)."""
    make_policy(name, ctx)                          # registers the built-in, checks the name
    from executor.level2.policy import _REGISTRY

    return _REGISTRY[name](ctx, **options)
