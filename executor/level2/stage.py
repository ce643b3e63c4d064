"""The Level 2 stage: per control step, faults -> topology -> sensing -> the avoidance
policy -> the augmented-formation certificate -> events, for the whole fleet.

One path for every step and every policy (docs/design.md, "Level 2 in one compiled call"):
:class:`~executor.level2.membership.Membership` settles who is in the formation and under
control, :class:`~executor.level2.sensing.Sensing` lays out what the fleet senses, and one
compiled call (``step.level2_step``, executor/level2/step.py) senses, runs the policy and
the certificate cache; Python finishes only the rare parts (:meth:`Level2Stage._finish`).
It must not import PyBullet, run the controller or integrate motion: the runtime's pipeline
(executor/pipeline.py) turns its :class:`Level2Output` into the control stage's inputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from executor.control.coupling import Coupling
from executor.control.linear import PAPER_GAINS, ControllerGains
from executor.level2.certificate import CertificateCache
from executor.level2.estimation import AlphaBetaEstimator
from executor.level2.events import ReactionTracker
from executor.level2.membership import Membership, no_override, spanning_tree
from executor.level2.policy import (
    FleetView,
    NoAvoidance,
    PolicyContext,
    PolicyOutput,
    SensedObjects,
    make_policy,
)
from executor.level2.reactions import Reactions
from executor.level2.sensing import Sensing

__all__ = ["Level2Output", "Level2Stage", "spanning_tree", "LEVEL2_RNG_STREAM"]

_NO_HEARD = np.zeros((0, 0, 4))          # a perfect radio: the topology on the truth
_NO_ROWS = np.zeros((0, 2))
_NO_KEY = np.zeros(0, np.int64)
_NO_EXTRA = np.zeros((0, 9))

#: The stage's noise generator is ``default_rng([mission.seed, LEVEL2_RNG_STREAM])``.
LEVEL2_RNG_STREAM = 2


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
    applied : (K,) ``step.REACTION`` rows of the applied reactions (read them as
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

    def overrides(self) -> np.ndarray:
        """(N, 2) commands that bypass the controller this step [m/s^2]: ``override_accel``
        for the uncontrolled vehicles, ``evade_accel`` where a controlled vehicle evades;
        NaN rows where the controller's command is applied (read-only when nobody is).

        Returns
        -------
        (N, 2) float array [m/s^2].
        """
        if self.override_accel is no_override(len(self.controlled)) and (
                self.evade_accel is None):
            return self.override_accel               # read-only NaN rows: nobody overridden
        over = np.where(self.controlled[:, None], np.nan, self.override_accel)
        if self.evade_accel is not None:
            ev = ~np.isnan(self.evade_accel[:, 0])
            if ev.any():
                over[ev] = self.evade_accel[ev]
        return over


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
    vessels : the run's executor.vehicles.model.VesselFleet, or None (the policies'
        ``PolicyContext.vessels``).

    Vehicles sense every body in the world (other vehicles, present UOs) within their
    ``sensing_range``, positions only, with ``sensor_noise_m`` Gaussian noise (one draw per
    object per step, shared by the fleet); members' velocities come over the formation
    links, non-members' (UOs, broken-down, discarded) from an alpha-beta filter, when the
    policy uses velocities.
    """

    def __init__(self, mission: Any, ids: Sequence[int] | None = None,
                 gains: ControllerGains = PAPER_GAINS, dt: float = 1 / 60, *,
                 rng: np.random.Generator | None = None, policy: Any = None,
                 vessels: Any = None, **policy_options: Any) -> None:
        self.mission = mission
        self.ids = tuple(int(i) for i in (mission.ids if ids is None else ids))
        self.n = len(self.ids)
        specs = [mission.vehicle(i) for i in self.ids]
        self.context = PolicyContext(
            mission, self.ids, float(dt), np.array([s.radius for s in specs], float),
            np.array([s.alert_radius for s in specs], float),
            np.array([s.danger_radius for s in specs], float),
            np.array([s.max_accel for s in specs], float),
            np.array([s.max_speed for s in specs], float),
            np.array([s.sensing_range for s in specs], float), vessels)
        if policy is None:
            name = str(getattr(mission, "avoidance", "predictive") or "predictive")
            policy = make_policy(name, self.context) if not policy_options else \
                _with_options(name, self.context, policy_options)
        elif not hasattr(policy, "react") and not hasattr(policy, "configure"):
            policy = policy(self.context)             # a factory: PolicyContext -> policy
        self.policy = policy
        noise = float(getattr(mission, "sensor_noise_m", 0.0) or 0.0)
        uos = getattr(mission, "uos", ())
        self.sensing = Sensing(
            self.ids, self.context.radius, [int(u.id) for u in uos],
            np.array([float(u.radius) for u in uos], float), noise,
            rng if rng is not None else np.random.default_rng(
                [int(getattr(mission, "seed", 0)), LEVEL2_RNG_STREAM]),
            AlphaBetaEstimator.for_noise(noise, float(dt)), policy.uses_velocities)
        self.fleet = Membership(mission, self.ids, self.context, gains)
        self.cert = CertificateCache(gains, self.ids)
        self.tracker = ReactionTracker()
        self.all_in = np.ones(self.n, bool)          # every vehicle in the world (read-only)
        self.all_in.setflags(write=False)
        self._run = self._step_buffers()
        self._after = getattr(policy, "after_step", None)   # a complete step's bookkeeping
        self._seen: tuple = (None, list(self.ids))   # the last coupling, the ids as a list
        self._last: tuple | None = None              # (fleet, objects) for the filter
        #: steps taken, and those Python finished (``_finish``: something rare happened)
        self.counts = {"steps": 0, "finished_by_python": 0}

    # the figures other modules read
    topology = property(lambda self: self.fleet.topology, doc="The current TopologyState.")
    faults = property(lambda self: self.fleet.faults, doc="The FaultSchedule.")
    last_status = property(lambda self: self.fleet.last_status, doc="The last FaultStatus.")
    no_reset = property(lambda self: self.fleet.no_reset,
                        doc="The read-only reset rows of a step in which nobody regains control.")
    no_override = property(lambda self: no_override(self.n),
                           doc="The read-only NaN overrides of a step that overrides nobody.")
    radius = property(lambda self: self.context.radius, doc="(N,) vehicle radii [m].")
    comm_range = property(lambda self: self.fleet.comm_range, doc="(N,) comm ranges [m].")
    dt = property(lambda self: self.context.dt, doc="The control period [s].")
    mode = property(lambda self: self.policy.name, doc="The policy's name.")
    estimator = property(lambda self: self.sensing.estimator, doc="The alpha-beta filter.")

    def _step_buffers(self) -> Any:
        """``step.level2_step``'s records for this run's policy: the compiled policies
        (none, paper, predictive) run in the step, any other senses there (external)."""
        from executor.level2 import step as k2
        from executor.level2.paper import PaperPolicy
        from executor.level2.predictive import PredictivePolicy

        c, pol = self.context, self.policy
        mode = k2.MODE_EXTERNAL
        if isinstance(pol, (NoAvoidance, PaperPolicy, PredictivePolicy)):
            mode = {"none": k2.MODE_NONE, "paper": k2.MODE_PAPER,
                    "predictive": k2.MODE_PREDICTIVE}[pol.name]
        params = getattr(pol, "params", None)
        est = self.sensing.estimator
        cfg = k2.new_config(mode, uses_velocities=bool(pol.uses_velocities), alpha=est.alpha,
                            beta=est.beta,
                            w_paper=params.w_paper if params is not None else 1.0)
        veh = k2.vehicle_records(c.alert_radius, c.danger_radius, c.max_accel,
                                 c.sensing_range)
        E, evading = np.zeros((0, 6)), np.zeros(self.n, bool)
        if mode == k2.MODE_PREDICTIVE:
            E, evading = pol.configure(cfg[0], veh)
        return k2.StepBuffers(veh, cfg, E, evading)

    def step(self, t: float, p: np.ndarray, v: np.ndarray, active: np.ndarray | None = None,
             uo_present: np.ndarray | None = None, uo_p: np.ndarray | None = None, *,
             v_ref: np.ndarray | None = None, heard: np.ndarray | None = None) -> Level2Output:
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
        heard : (N, N, 4) float array [m], [m/s], what each vehicle last heard of each other
            over the radio (executor/level2/channel.py ``Channel.R``), which the topology's
            decisions use; default None, a perfect radio (the true states).

        Returns
        -------
        Level2Output.
        """
        n = self.n
        m = 0 if uo_p is None else int(np.asarray(uo_p).shape[0])
        upres = np.ones(m, bool) if uo_present is None else np.asarray(uo_present, bool)
        if m != len(self.sensing.uo_ids) or upres.shape != (m,):
            raise ValueError(f"uo_p / uo_present must have one row per mission UO "
                             f"({len(self.sensing.uo_ids)}), got {m} and {upres.shape}")
        vr = None
        if v_ref is not None:
            vr = np.asarray(v_ref, float)
            vr = np.ascontiguousarray(vr if vr.shape == (n, 2) else np.broadcast_to(vr, (n, 2)))
        o = self.advance(float(t), np.ascontiguousarray(p, float), np.ascontiguousarray(v, float),
                         self.all_in if active is None else np.asarray(active, bool), upres,
                         np.zeros((0, 2)) if uo_p is None else np.ascontiguousarray(uo_p, float),
                         vr, _NO_HEARD if heard is None else np.ascontiguousarray(heard, float))
        # the step's own arrays (advance's may be views of buffers the next step reuses)
        return o._replace(ex_i=o.ex_i.copy(), ex_f=o.ex_f.copy(), skip=o.skip.copy(),
                          applied=o.applied.copy())

    def advance(self, t: float, p: np.ndarray, v: np.ndarray, inworld: np.ndarray,
                upres: np.ndarray, uo_p: np.ndarray, v_ref: np.ndarray | None,
                heard: np.ndarray) -> Level2Output:
        """:meth:`step` on arguments already in shape (the runtime's pipeline). The result's
        ``ex_i``, ``ex_f``, ``skip`` and ``applied`` may be views of buffers that the next
        call overwrites: use them before it.

        Parameters
        ----------
        t : float [s]. p, v : (N, 2) float64 C-contiguous [m], [m/s]. inworld : (N,) bool.
        upres : (U,) bool, the UOs present. uo_p : (U, 2) float64 C-contiguous [m].
        v_ref : (N, 2) float64 C-contiguous [m/s], or None. heard : (N, N, 4) float64, the
            radio's estimates, or no rows (a perfect radio); see :meth:`step`.

        Returns
        -------
        Level2Output.
        """
        events: list[dict] = []
        self.counts["steps"] += 1
        fs = self.fleet.step(t, p, v, inworld, events, heard)
        coupling = fs.coupling
        if coupling is not self._seen[0]:
            self.cert.invalidate()                     # a new coupling: certify afresh
            self._seen = (coupling, self._seen[1])
        lay = self.sensing.layout(inworld, upres, fs.members, fs.controlled, fs.status)
        run = self._run
        ptr, idx, _ = coupling.csr
        run.layout(lay, lay.records, len(idx))
        do_sense, sense, draws = self.sensing.prepare(t, p, v, uo_p, lay, run.buf[0],
                                                      run.buf[1])
        track = self.tracker.keys_for(self._seen[1], lay.id_list)
        forced = track is None                         # the id lists changed
        cert = self.cert.arguments(t)
        while True:
            run.kernel(t, p, v, _NO_ROWS if v_ref is None else v_ref, uo_p, draws,
                       fs.controlled, self.fleet.W, ptr, idx, run.veh, run.cfg, run.obj, sense,
                       run.E, run.mem, cert, (_NO_KEY, _NO_KEY) if forced else track, run.buf,
                       run.status, do_sense)
            (_, _, _, nrx, nterms, nnew, need, n_near, search, certify, tracked, evade,
             fresh) = run.status.item()
            if not need:
                break
            run.grow(need)
            do_sense = False
        pending = certify or tracked or forced
        if not (pending or evade or nnew or run.external):
            # complete: the cached certificate applies, no reaction event, nothing rare
            if fresh:
                self.cert.clear()
            self._last = None
            if self._after is not None:
                self._after(t, v)
            buf = run.buf
            return Level2Output(coupling, self.fleet.rv_row(), fs.controlled, fs.override,
                                buf[4][:nterms], buf[5][:nterms], buf[6], events,
                                self.fleet.roles(fs.members), fs.reset, fs.members,
                                buf[3][:nrx])
        near = None
        if evade and search:
            starts, elem, dist = run.buf[8]
            near = (starts.copy(), elem[:n_near].copy(), dist[:n_near].copy())
        return self._finish(t, p, v, v_ref, lay, fs, events, pending, fresh, near, evade,
                            nrx, nnew, nterms)

    def _finish(self, t, p, v, v_ref, lay, fs, events, pending, fresh, near, evade, nrx,
                nnew, nterms) -> Level2Output:
        """A step with something rare: the certificate, the reaction events, the map's
        blocked side-steps, the evasion, or an external policy."""
        self.counts["finished_by_python"] += 1
        buf = self._run.buf
        objects = SensedObjects(lay.ids, buf[0].copy(),
                                buf[1].copy() if self.policy.uses_velocities else None,
                                lay.radius, lay.is_vehicle, lay.vehicle, lay.coupled)
        fleet = FleetView(t, p, v, v_ref, fs.controlled, fs.members, self.fleet.rv_row(),
                          self.fleet.W)
        rx = buf[3][:nrx]                      # the step's reactions (applied unless pending)
        if self._run.external:
            out = self.policy.react(fleet, objects)
            self._last = (fleet, objects)
            pending = True
            rx = None
        else:
            self._last = None
            r0 = _reactions_of(rx)
            cpl, accel = buf[2].astype(np.intp), np.ascontiguousarray(rx["accel"])
            finish = getattr(self.policy, "finish", None)
            out = (finish(fleet, objects, r0, cpl, accel, near, evade, buf[7][:nnew].copy())
                   if finish is not None else PolicyOutput(r0, coupled=cpl, accel=accel))
            if fresh and not pending:
                self.cert.clear()
        events_policy = out.events
        reset = fs.reset if out.reset is None else fs.reset | out.reset
        if not pending:
            # the compiled step applied the cached certificate: its terms stand
            events.extend(events_policy)
            return Level2Output(fs.coupling, self.fleet.rv_row(), fs.controlled, fs.override,
                                buf[4][:nterms], buf[5][:nterms], buf[6], events,
                                self.fleet.roles(fs.members), reset, fs.members, rx,
                                out.override)
        coupled = objects.coupled if out.coupled is None else np.asarray(out.coupled, np.intp)
        r0 = out.reactions
        r = self.cert.stabilise(t, r0, fs.coupling, coupled, objects.ids, events)
        events.extend(self.tracker.update(t, r, self.ids, lay.id_list))
        events.extend(events_policy)
        if rx is not None and r is not r0:
            rx = _kept_rows(rx, r0, r)          # the rows the certificate kept, rescaled
        elif rx is None:
            rx = _reaction_rows(r, _rows_of(r0, r, out.accel))
        ex_i, ex_f, skip = _terms(rx, coupled, fs.coupling)
        return Level2Output(fs.coupling, self.fleet.rv_row(), fs.controlled, fs.override, ex_i,
                            ex_f, skip, events, self.fleet.roles(fs.members), reset, fs.members,
                            rx, out.override)

    def filter(self, u: np.ndarray) -> np.ndarray | None:
        """The policy's filter on this step's commands (after :meth:`step`).

        Parameters
        ----------
        u : (N, 2) float [m/s^2], the controller's commands.

        Returns
        -------
        The changed commands, or None to keep them.
        """
        if self._last is None:
            return None
        return self.policy.filter(*self._last, u)


def _reactions_of(rows: np.ndarray) -> Reactions:
    """Reactions from ``step.REACTION`` rows (contiguous copies of the columns)."""
    if not len(rows):
        return Reactions.empty(2)
    col = np.ascontiguousarray
    return Reactions(col(rows["i"], np.intp), col(rows["j"], np.intp), col(rows["target"]),
                     col(rows["disp"]), col(rows["w"]), col(rows["added"]),
                     col(rows["target_v"]), col(rows["dist"]), col(rows["inside"]),
                     col(rows["t_ca"]), col(rows["miss"]))


def _terms(rows: np.ndarray, coupled: np.ndarray,
           coupling: Coupling) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The control stage's (ex_i, ex_f, skip) of the applied reactions' ``step.REACTION``
    rows (``step.control_terms``, as the compiled step writes them)."""
    from executor.level2.step import control_terms

    ptr, idx, _ = coupling.csr
    skip = np.zeros(len(idx), bool)
    k = len(rows)
    if not k:
        return _NO_KEY, _NO_EXTRA, skip
    ex_i, ex_f = np.empty(k, np.int64), np.empty((k, 9))
    control_terms(rows, k, np.ascontiguousarray(coupled, np.int64), ptr, idx, ex_i, ex_f, skip)
    return ex_i, ex_f, skip


def _kept_rows(rows: np.ndarray, before: Reactions, after: Reactions) -> np.ndarray:
    """The rows of the reactions ``after`` kept of ``before`` (a subset in order, pairs
    unique), with the weights ``after`` gives them."""
    if not len(after):
        return rows[:0]
    m = int(max(before.j.max(), after.j.max())) + 1
    kb = before.i.astype(np.int64) * m + before.j
    ka = after.i.astype(np.int64) * m + after.j
    out = rows[np.searchsorted(kb, ka)]
    out["w"] = after.w
    return out


def _reaction_rows(r: Reactions, accel: np.ndarray) -> np.ndarray:
    """``step.reaction_rows`` (imported lazily)."""
    from executor.level2.step import reaction_rows

    return reaction_rows(r, accel)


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
