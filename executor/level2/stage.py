"""The Level 2 stage: per control step, faults -> topology -> sensing -> the avoidance
policy -> the augmented-formation certificate -> events, for the whole fleet.

Pure numpy over the topology / coupling / certificate modules and the policy
(executor/level2/policy.py); it must not import PyBullet, run the controller or integrate
motion: the runtime's pipeline (executor/pipeline.py) turns its :class:`Level2Output` into
the control stage's inputs.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

from executor.control.coupling import Coupling
from executor.control.linear import PAPER_GAINS, ControllerGains
from executor.control.stability import certify
from executor.level2.certificate import stabilise_reactions
from executor.level2.estimation import AlphaBetaEstimator
from executor.level2.events import ReactionTracker
from executor.level2.faults import FaultSchedule, FaultStatus, coast_accel, runaway_accel
from executor.level2.policy import (
    FleetView,
    NoAvoidance,
    PolicyContext,
    PolicyOutput,
    SensedObjects,
    make_policy,
)
from executor.level2.reactions import PAIR_ID_SPAN, Reactions
from executor.level2.topology import TopologyState, discard, join, leave, link_down
from formats.roles import edge_text, select_reference_vehicle

__all__ = ["Level2Output", "Level2Stage", "spanning_tree", "LEVEL2_RNG_STREAM",
           "WEIGHT_BINS_PER_OCTAVE"]

_NO_ROWS = np.zeros((0, 2))
_NO_KEY = np.zeros(0, np.int64)
_NO_FAC = np.zeros(0)
_NO_EXTRA = np.zeros((0, 9))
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
class Level2Output(NamedTuple):
    """What the runtime needs from Level 2 for one control step (vehicles in ``ids`` order).

    coupling : the topology's Coupling (discards, link changes, RV handover, uncontrolled
        vehicles removed); ``skip`` marks its formation terms a reaction replaces.
    rv_index : int, row of the current reference vehicle.
    controlled : (N,) bool, vehicles under their controller this step.
    override_accel : (N, 2) float [m/s^2], acceleration of the uncontrolled vehicles
        (coast to rest, runaway, leave / wait); NaN where ``controlled``.
    ex_i : (K,) int64 reacting rows; ex_f : (K, 9) float, their terms [target (2), target
        velocity (2), displacement (2), weight, feed-forward acceleration (2)] [m], [m/s],
        [m/s^2]; skip : (E,) bool over ``coupling.csr``'s entries: the formation terms
        replaced by an existing-edge reaction (Alg. 1 lines 8-11).
    events : list of dicts for events.jsonl.
    roles : tuple of N strings, 'rv' | 'nrv' | 'discarded' (trajectory.csv role column).
    reset_controller : (N,) bool, rows that regained control this step (reset their states).
    members : (N,) bool, vehicles in the formation topology.
    applied : the applied reactions, as Reactions or ``step.REACTION`` rows (read them as
        ``reactions``).
    evade_accel : (N, 2) float [m/s^2], last-resort evasion (executor/level2/evasion.py;
        predictive mode), NaN where the vehicle keeps its controller; None when off.
    """

    coupling: Coupling
    rv_index: int
    controlled: np.ndarray
    override_accel: np.ndarray
    ex_i: np.ndarray
    ex_f: np.ndarray
    skip: np.ndarray
    events: list
    roles: tuple
    reset_controller: np.ndarray
    members: np.ndarray
    applied: Any
    evade_accel: np.ndarray | None = None

    @property
    def reactions(self) -> Reactions:
        """The applied Reactions (diagnostics)."""
        a = self.applied
        return a if isinstance(a, Reactions) else _reactions_of(a)

    @property
    def extra_i(self) -> np.ndarray:
        """(K,) the reacting rows (``ex_i``)."""
        return self.ex_i

    @property
    def extra_target(self) -> np.ndarray:
        """(K, 2) each reaction's target [m]."""
        return self.ex_f[:, 0:2]

    @property
    def extra_target_v(self) -> np.ndarray:
        """(K, 2) the velocity of each reaction's desired point [m/s]."""
        return self.ex_f[:, 2:4]

    @property
    def extra_disp(self) -> np.ndarray:
        """(K, 2) each reaction's displacement from its target [m]."""
        return self.ex_f[:, 4:6]

    @property
    def extra_w(self) -> np.ndarray:
        """(K,) each reaction's weight."""
        return self.ex_f[:, 6]

    @property
    def extra_accel(self) -> np.ndarray:
        """(K, 2) each reaction's feed-forward [m/s^2]."""
        return self.ex_f[:, 7:9]

    def replaced_coupling(self) -> Coupling:
        """``coupling`` with the formation terms ``skip`` marks set to zero."""
        if not self.skip.any():
            return self.coupling
        ptr, idx, _ = self.coupling.csr
        W = np.array(self.coupling.W)
        for a in range(len(ptr) - 1):
            for e in range(ptr[a], ptr[a + 1]):
                if self.skip[e]:
                    W[a, idx[e]] = 0.0
        return Coupling(self.coupling.ids, W, self.coupling.w_ref, self.coupling.rv)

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
        self._run = self._step_buffers()
        self._k_step = self._run.kernel
        self.mode_external = bool(self._run.external)
        self._policy_after = getattr(self.policy, "after_step", None)
        self._obj = np.zeros(0)
        self._sense_state: tuple = ()
        # the last _topology result and what it depended on: the fault status object, the
        # topology object and the vehicles in the world (a steady step reuses it)
        self._topo_in: tuple | None = None
        self._topo_out: tuple = ()

    def _step_buffers(self) -> Any:
        """``step.level2_step``'s records for this run's policy: the compiled policies
        (none, paper, predictive) run in the step, any other senses there (external)."""
        from executor.level2 import step as k2
        from executor.level2.paper import PaperPolicy
        from executor.level2.predictive import PredictivePolicy

        c, pol = self.context, self.policy
        mode = {"none": k2.MODE_NONE, "paper": k2.MODE_PAPER,
                "predictive": k2.MODE_PREDICTIVE}.get(pol.name, k2.MODE_EXTERNAL)
        if not isinstance(pol, (NoAvoidance, PaperPolicy, PredictivePolicy)):
            mode = k2.MODE_EXTERNAL
        params = getattr(pol, "params", None)
        cfg = k2.new_config(mode, uses_velocities=bool(pol.uses_velocities),
                            alpha=self.estimator.alpha, beta=self.estimator.beta,
                            w_paper=params.w_paper if params is not None else 1.0)
        veh = k2.vehicle_records(c.alert_radius, c.danger_radius, c.max_accel,
                                 c.sensing_range)
        E, evading = np.zeros((0, 6)), np.zeros(self.n, bool)
        if mode == k2.MODE_PREDICTIVE:
            E, evading = pol.configure(cfg[0], veh)
        return k2.StepBuffers(veh, cfg, E, evading)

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
        n = self.n
        p = np.ascontiguousarray(p, float)         # one copy here, none in the kernels
        v = np.ascontiguousarray(v, float)
        inworld = self._all_in if active is None else np.asarray(active, bool)
        m = 0 if uo_p is None else int(np.asarray(uo_p).shape[0])
        uo_p = np.zeros((0, 2)) if uo_p is None else np.ascontiguousarray(uo_p, float)
        upres = np.ones(m, bool) if uo_present is None else np.asarray(uo_present, bool)
        if m != len(self.uo_ids) or upres.shape != (m,):
            raise ValueError(f"uo_p / uo_present must have one row per mission UO "
                             f"({len(self.uo_ids)}), got {m} and {upres.shape}")
        vr = None
        if v_ref is not None:
            vr = np.asarray(v_ref, float)
            if vr.shape != (n, 2):
                vr = np.broadcast_to(vr, (n, 2))
            vr = np.ascontiguousarray(vr)
        return self._step(float(t), p, v, inworld, upres, uo_p, vr)

    def _step(self, t: float, p: np.ndarray, v: np.ndarray, inworld: np.ndarray,
              upres: np.ndarray, uo_p: np.ndarray, v_ref: np.ndarray | None) -> Level2Output:
        """The one path: topology, then ``step.level2_step``; Python finishes what is rare."""
        events: list[dict] = []
        st, members, controlled, coupling = self._topology(t, p, inworld, events)
        override, reset = self._uncontrolled(v, st, controlled)
        lay = self._sense_rows(inworld, upres, members, controlled, st)
        run = self._run
        ptr, idx, _ = coupling.csr
        run.layout(lay, self._obj, len(idx))
        do_sense = self._sense_python(t, p, v, uo_p, lay, run.buf)
        vr = _NO_ROWS if v_ref is None else v_ref
        cert = (_NO_KEY if self._cert_key is None else self._cert_key, self._cert_pairs,
                self._cert_fac, t - self._cert_t >= CERT_MIN_INTERVAL_S)
        track = self.tracker.keys_for(self._ids_list, self._oids_list)
        forced = track is None
        if forced:
            track = (_NO_KEY, _NO_KEY)
        mo = len(lay[2])
        draws = (self.rng.normal(0.0, self.noise, (mo, 2)) if do_sense and self.noise > 0
                 and mo else _NO_ROWS)
        while True:
            self._k_step(t, p, v, vr, uo_p, draws, controlled, self._topo_W, ptr, idx,
                         run.veh, run.cfg, run.obj, self._sense_state, run.E,
                         run.mem, cert, track, run.buf, run.status, do_sense)
            (_, _, _, nrx, nterms, nnew, need, search, certify, tracked, evade,
             fresh) = run.status.item()
            if not need:
                break
            run.grow(need)
            do_sense = False
        external = self.mode_external
        rv_index = self._row[self.topology.rv] if self.topology.rv in self._row else 0
        roles = self._roles(members)
        buf = run.buf
        if not (certify or tracked or evade or nnew or external or forced):
            # the step is complete: the cached certificate applies, no reaction event
            if fresh:
                self._cert_key = _NO_KEY
                self._cert_pairs, self._cert_fac = _NO_KEY, _NO_FAC
            self._after(t, v)
            return Level2Output(coupling, rv_index, controlled, override,
                                buf[4][:nterms].copy(), buf[5][:nterms].copy(), buf[6].copy(),
                                events, roles, reset, members, buf[3][:nrx].copy())
        return self._finish(t, p, v, v_ref, lay, coupling, controlled, members, override,
                            reset, events, rv_index, roles, certify or tracked or forced,
                            search, evade, nrx, nnew, fresh)

    def _finish(self, t, p, v, v_ref, lay, coupling, controlled, members, override, reset,
                events, rv_index, roles, pending, search, evade, nrx, nnew,
                fresh) -> Level2Output:
        """A step with something rare: the certificate, the reaction events, the map's
        blocked side-steps, the evasion, or an external policy."""
        buf = self._run.buf
        vrow, urow, oids, isveh, ov, orad, coupled, comms, sensed = lay
        objects = SensedObjects(oids, buf[0].copy(), buf[1].copy() if self.policy.uses_velocities
                                else None, orad, isveh, ov, coupled)
        fleet = FleetView(t, p, v, v_ref, controlled, members,
                          self._row.get(self.topology.rv, 0), self._topo_W)
        if self.mode_external:
            out = self.policy.react(fleet, objects)
            self._last = (fleet, objects)
            pending = True
        else:
            rx = buf[3][:nrx]
            r0 = _reactions_of(rx.copy())
            cpl = buf[2].astype(np.intp)
            accel = np.ascontiguousarray(rx["accel"])
            finish = getattr(self.policy, "finish", None)
            out = (finish(fleet, objects, r0, cpl, accel, search, evade, buf[7][:nnew].copy())
                   if finish is not None else PolicyOutput(r0, coupled=cpl, accel=accel))
            if fresh and not pending:
                self._cert_key = _NO_KEY
                self._cert_pairs, self._cert_fac = _NO_KEY, _NO_FAC
        coupled = objects.coupled if out.coupled is None else np.asarray(out.coupled, np.intp)
        r0 = out.reactions
        if pending:
            r = self._stabilise(t, r0, coupling, coupled, objects.ids, events)
            accel = _rows_of(r0, r, out.accel)
            events.extend(self.tracker.update(t, r, self.ids, self._oids_list))
        else:
            r = r0
            accel = (np.zeros((len(r), 2)) if out.accel is None
                     else np.asarray(out.accel, float))
        events.extend(out.events)
        if out.reset is not None:
            reset = reset | out.reset
        ex_i, ex_f, skip = _terms(r, accel, coupled, coupling)
        return Level2Output(coupling, rv_index, controlled, override, ex_i, ex_f, skip, events,
                            roles, reset, members, r, out.override)

    def _after(self, t: float, v: np.ndarray) -> None:
        """A complete step's policy bookkeeping (the evasion's last velocities)."""
        self._last = None
        after = self._policy_after
        if after is not None:
            after(t, v)

    def filter(self, u: np.ndarray) -> np.ndarray | None:
        """The policy's filter on this step's commands u (N, 2) [m/s^2] (after
        :meth:`step`): the changed commands, or None to keep them."""
        if self._last is None:
            return None
        return self.policy.filter(*self._last, u)

    def _sense_python(self, t: float, p: np.ndarray, v: np.ndarray, uo_p: np.ndarray,
                      lay: tuple, buf: tuple) -> bool:
        """The filter state for ``level2_step``'s sensing; False when the sensed objects
        changed and Python senses them into ``buf`` (the filter re-indexes its objects)."""
        vrow, urow, oids, isveh, ov, orad, coupled, comms, sensed = lay
        uses_v = self.policy.uses_velocities
        est = (_NO_FILTER if not uses_v or not len(sensed)
               else self.estimator.state_for(self._sensed_ids))
        if est is not None:
            self._sense_state = (self._vrow64, self._urow64, self._sensed64, *est)
            return True
        p_obj = np.concatenate([p[vrow], uo_p[urow]]) if len(urow) else p[vrow]
        if self.noise > 0 and len(p_obj):
            p_obj = p_obj + self.rng.normal(0.0, self.noise, p_obj.shape)
        v_est = np.zeros_like(p_obj)
        v_est[comms] = v[ov[comms]]
        _, v_est[sensed] = self.estimator.update(t, self._sensed_ids, p_obj[sensed])
        buf[0][:], buf[1][:] = p_obj, v_est
        self._sense_state = (self._vrow64, self._urow64, self._sensed64, *_NO_FILTER)
        return False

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
        self._obj = self._run.objects(oids, ov, orad, coupled, comms)
        return vrow, urow, oids, isveh, ov, orad, coupled, comms, sensed


def _reactions_of(rows: np.ndarray) -> Reactions:
    """Reactions from ``step.REACTION`` rows (contiguous copies of the columns)."""
    if not len(rows):
        return Reactions.empty(2)
    col = np.ascontiguousarray
    return Reactions(col(rows["i"], np.intp), col(rows["j"], np.intp), col(rows["target"]),
                     col(rows["disp"]), col(rows["w"]), col(rows["added"]),
                     col(rows["target_v"]), col(rows["dist"]), col(rows["inside"]),
                     col(rows["t_ca"]), col(rows["miss"]))


def _terms(r: Reactions, accel: np.ndarray, coupled: np.ndarray,
           coupling: Coupling) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The control stage's (ex_i, ex_f, skip) of the applied reactions ``r``
    (``Level2Output``)."""
    ptr, idx, _ = coupling.csr
    skip = np.zeros(len(idx), bool)
    k = len(r)
    if not k:
        return _NO_KEY, _NO_EXTRA, skip
    ex_f = np.empty((k, 9))
    ex_f[:, 0:2], ex_f[:, 2:4], ex_f[:, 4:6] = r.target, r.target_v, r.disp
    ex_f[:, 6] = r.w
    ex_f[:, 7:9] = accel if len(accel) else 0.0
    if not r.added.all():
        for a, b in r.replaced_pairs(coupled).tolist():
            e = ptr[a] + np.flatnonzero(idx[ptr[a]:ptr[a + 1]] == b)
            skip[e] = True
    return np.ascontiguousarray(r.i, np.int64), ex_f, skip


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
