"""The control step as a pipeline of small stages over one fleet state (struct of arrays).

Every control step runs, in order: kinematic UOs -> sense -> the water and the wind (when
the mission has an environment) -> the radio (when it has an imperfect channel) -> schedule
events -> Level 2 (topology and faults, the avoidance policy) -> control (formation error
+ controller + command overrides + safety, one compiled call) -> the vessels' terminal
approach (a fleet with vessels) -> the policy's filter (when it has one) -> record ->
actuate. A stage reads and writes :class:`FleetState`; the runtime (executor/runtime.py)
builds the stages a mission needs and loops over them (:func:`run_steps`). Stages do array
work or one compiled call per step; Python runs per event, not per vehicle.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from executor.sim.simulator import Simulator

__all__ = ["FleetState", "Stage", "run_steps", "UOStage", "SenseStage", "EnvironmentStage",
           "CommsStage", "ScheduleStage",
           "AvoidanceStage", "ControlStage", "FilterStage", "RecordStage", "DockStage",
           "ActuateStage", "end_slots"]


@dataclass(eq=False)
class FleetState:
    """The arrays of one control step (vehicles in mission order, then UOs).

    A : (N + M, 6) true states [x, y, z, vx, vy, vz] of every moving body, read this step.
    As : (>= N, 6) what the vehicles sense of their own states (A, or A plus noise).
    uo_present (M,) bool, uo_p, uo_v (M, 2): the UOs' specified motion now.
    rv : the reference vehicle's row; roles (N,) trajectory.csv roles; members (N,) bool.
    The control stage's inputs, set by the Level 2 stage (defaults: the nominal formation):
    coupling : (ptr, idx, wt, w_ref) the coupling in CSR; skip (E,) bool: its entries a
    reaction replaces; ex_i (X,) int64 / ex_f (X, 9) reaction terms; rvs : the RV row after
    a handover, else -1; mix : the predictive feed-forward mix; active (N,) bool, override
    (N, 2) (NaN rows: the controller's command), present (N + M,) bool: views into the
    control stage's packed buffers.
    The world's inputs (executor/sim/environment.py, executor/level2/channel.py): vc (N, 2)
    the water's velocity at each vehicle (zeros in calm water); dist (N, 2) the disturbance
    acceleration the simulator applies beside the commands, or None (none); R (N, N, 4) what
    each vehicle knows of each neighbour over the radio, or (0, 0, 4) (a perfect radio).
    yaw : (N,) the hull headings [rad] of vessel vehicles (NaN for point vehicles).
    u : (N, 2) applied accelerations; done : the mission ended this step.
    """

    n: int
    m: int
    k: int = 0
    t: float = 0.0
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    As: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    uo_present: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    uo_p: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    uo_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    rv: int = 0
    roles: tuple = ()
    members: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    coupling: tuple = ()
    skip: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    ex_i: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    ex_f: np.ndarray = field(default_factory=lambda: np.zeros((0, 9)))
    rvs: int = -1
    mix: bool = False
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    override: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    present: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    vc: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    dist: np.ndarray | None = None
    R: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 4)))
    yaw: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    done: bool = False


class Stage(Protocol):
    """One stage of the control step."""

    def step(self, s: FleetState) -> None:
        """Read and update ``s`` for control step ``s.k`` at time ``s.t``.

        Parameters
        ----------
        s : FleetState, the arrays of this control step (``s.k``, ``s.t`` set by
            :func:`run_steps`).

        Returns
        -------
        None; the stage writes its results into ``s``.
        """
        ...


def run_steps(stages: list, s: FleetState, times: list[float],
              stop: Callable[[], bool]) -> int:
    """Run the control steps ``times`` through ``stages`` until a stage sets ``s.done`` or
    ``stop()`` is true; returns the number of steps started.

    Parameters
    ----------
    stages : list of Stage, called in this order at every control step.
    s : FleetState, the state the stages share; ``s.k`` and ``s.t`` are set before each step.
    times : list of float [s], the simulation time of each control step (step k at
        ``times[k]``).
    stop : callable with no arguments, asked before each step; True ends the run.

    Returns
    -------
    int, the number of control steps started (the last one may have ended part-way through
    the stages, where a stage set ``s.done``).
    """
    steps = 0
    for k, t in enumerate(times):
        if stop():
            break
        s.k, s.t = k, t
        steps += 1
        for st in stages:
            st.step(s)
            if s.done:
                return steps
    return steps


# ---------------------------------------------------------------------- sense

_NO_EXTRA = np.zeros((0, 9))      # no reaction terms (writable: the kernels take it as is)


class UOStage:
    """Places the kinematic UOs on their specified motion, precomputed on the control grid
    (executor/level2/uos.py ``UOSet.track``; parked far away until they spawn)."""

    def __init__(self, sim: Simulator, present: np.ndarray, states: np.ndarray,
                 rows: np.ndarray) -> None:
        self.set_states, self.present, self.states, self.rows = sim.set_states, present, states, rows

    def step(self, s: FleetState) -> None:
        """Place the UOs in the simulator at their state of control step ``s.k``.

        Parameters
        ----------
        s : FleetState, read: ``s.k``, ``s.n``.

        Returns
        -------
        None; writes ``s.uo_present`` (M,) bool, ``s.uo_p`` (M, 2) [m] and ``s.uo_v``
        (M, 2) [m/s] (views into the precomputed states), and ``s.present[n:]``.
        """
        st = self.states[s.k]
        self.set_states(self.rows, st[:, 0:2], st[:, 2:4])
        pres = self.present[s.k]
        s.uo_present, s.uo_p, s.uo_v = pres, st[:, 0:2], st[:, 2:4]
        s.present[s.n:] = pres


class SenseStage:
    """Reads the vehicles' states (the UOs' are known: their rows come from the UO stage);
    the vehicles' own positions get the sensor noise."""

    def __init__(self, sim: Simulator, n: int, m: int, noise_m: float,
                 rng: np.random.Generator) -> None:
        self.read = sim.read_pv
        self.n, self.m = n, m
        self.A = np.zeros((n + m, 6))
        self.noise = float(noise_m)
        self.rng = rng

    def step(self, s: FleetState) -> None:
        """Read the vehicles' true states and their sensed ones.

        Parameters
        ----------
        s : FleetState, read: ``s.uo_p`` (M, 2) [m], ``s.uo_v`` (M, 2) [m/s] when there
            are UOs.

        Returns
        -------
        None; writes ``s.A`` ((N + M, 6) [x, y, z, vx, vy, vz] [m], [m/s]: the vehicles'
        rows from the simulator, the UOs' from ``s.uo_p``, ``s.uo_v``) and ``s.As`` (the
        vehicles' rows of ``s.A`` with N(0, noise) [m] added to x, y; ``s.A`` itself when
        the noise is 0).
        """
        n = self.n
        if self.m:
            A = self.A
            A[:n] = self.read(n)
            A[n:, 0:2] = s.uo_p
            A[n:, 3:5] = s.uo_v
            s.A = A
        else:
            s.A = A = self.read(n)
        if self.noise > 0:
            As = A[:n].copy()
            As[:, 0:2] += self.rng.normal(0.0, self.noise, (n, 2))
            s.As = As
        else:
            s.As = A


class EnvironmentStage:
    """The water's velocity at each vehicle (the speed limit acts through the water) and
    the disturbance acceleration of currents and wind (executor/sim/environment.py), from
    the step's true states."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def step(self, s: FleetState) -> None:
        """The current and the disturbance of control step ``s.k``.

        Parameters
        ----------
        s : FleetState, read: ``s.k``, ``s.A`` (the vehicles' true states).

        Returns
        -------
        None; writes ``s.vc`` (N, 2) [m/s] and ``s.dist`` (N, 2) [m/s^2] (the model's
        buffers).
        """
        self.model.step(s.k, s.A)
        s.vc = self.model.vc
        s.dist = self.model.dist


class CommsStage:
    """The radio (executor/level2/channel.py): each vehicle's estimate of its neighbours
    from the messages that arrived; a link silent beyond the timeout becomes the topology's
    ``link_down`` (through ``link_silent``, the Level 2 stage's fault schedule)."""

    def __init__(self, channel: Any, link_silent: Callable | None, ids: tuple) -> None:
        self.channel, self.link_silent, self.ids = channel, link_silent, ids

    def step(self, s: FleetState) -> None:
        """Advance the radio by control step ``s.k``.

        Parameters
        ----------
        s : FleetState, read: ``s.k``, ``s.t`` [s], ``s.As`` (broadcast), ``s.A`` (ranges).

        Returns
        -------
        None; writes ``s.R`` (N, N, 4) [m], [m/s] (the channel's buffer).
        """
        ch = self.channel
        nout = ch.step(s.k, s.As, s.A)
        s.R = ch.R
        if nout and self.link_silent is not None:
            for i, j, age in ch.out[:nout].tolist():
                self.link_silent(self.ids[int(i)], self.ids[int(j)], age)


class ScheduleStage:
    """formation_switch events where the nominal plan enters a new schedule segment."""

    def __init__(self, plan: Any, schedule: Any, rec: Any) -> None:
        self.seg = plan.segment.tolist()
        self.s_route = plan.s
        self.names = [g.formation for g in schedule.segments]
        self.starts = [g.s_start for g in schedule.segments]
        self.transition = float(schedule.transition_m)
        self.rec = rec
        self.prev = self.seg[0]
        #: s from which the new shape counts as reached, or None (RecordStage reads it)
        self.reach_from: float | None = None

    def step(self, s: FleetState) -> None:
        """A formation_switch event when the plan's schedule segment at step ``s.k`` differs
        from the last step's.

        Parameters
        ----------
        s : FleetState, read: ``s.k``, ``s.t`` [s].

        Returns
        -------
        None; ``s`` is not written (the switch sets ``reach_from`` [m] of the new segment).
        """
        g = self.seg[s.k]
        if g != self.prev:
            self.rec.event(s.t, "formation_switch", **{"from": self.names[self.prev],
                           "to": self.names[g], "segment": g, "s": float(self.s_route[s.k])})
            self.prev = g
            self.reach_from = self.starts[g] + self.transition


# ---------------------------------------------------------------------- Level 2

class AvoidanceStage:
    """Topology and faults, then the avoidance policy (executor/level2/stage.py's
    ``Level2Stage``), turned into the control stage's inputs: the coupling, the reaction
    terms, the feed-forward mix, which vehicles the controller drives and the overrides of
    the others."""

    def __init__(self, level2: Any, plan: Any, ctrl: Any, rec: Any, rv0: int) -> None:
        self.l2, self.plan, self.ctrl, self.rec, self.rv0 = level2, plan, ctrl, rec, rv0
        self.mixes = bool(level2.policy.mixes_feed_forward)
        self._coupling: Any = None
        # the formation's desired velocity of each vehicle at every control step
        self.v_ref = np.ascontiguousarray(np.asarray(plan.ref_v, float)[:, None, :]
                                          + np.asarray(plan.slot_v, float))   # (K, N, 2)
        # the stage's read-only "nobody regains control" rows (compared by identity)
        self._no_reset = getattr(level2, "no_reset", None)
        self._no_override = getattr(level2, "no_override", None)
        # the controlled rows the last step wrote with no override, or None
        self._nominal: Any = None

    def step(self, s: FleetState) -> None:
        """One Level 2 step (``Level2Stage.advance``): events, controller resets and the
        control stage's inputs.

        Parameters
        ----------
        s : FleetState, read: ``s.t`` [s], ``s.k``, the vehicles' rows of ``s.A``
            (positions [m], velocities [m/s]), ``s.uo_present``, ``s.uo_p`` [m].

        Returns
        -------
        None; writes ``s.rv``, ``s.roles``, ``s.members``, ``s.coupling`` (when the coupling
        changes), ``s.skip``, ``s.rvs``, ``s.ex_i``, ``s.ex_f``, ``s.mix``, and ``s.active``
        and ``s.override`` [m/s^2] in place (skipped while the step stays nominal).
        """
        n, k = s.n, s.k
        o = self.l2.advance(s.t, np.ascontiguousarray(s.A[:n, 0:2]),
                            np.ascontiguousarray(s.A[:n, 3:5]), self.l2.all_in, s.uo_present,
                            np.ascontiguousarray(s.uo_p), self.v_ref[k], s.R)
        if o.events:
            self.rec.write_events(s.t, o.events)
        if o.reset_controller is not self._no_reset and o.reset_controller.any():
            self.ctrl.reset(np.flatnonzero(o.reset_controller))
        s.rv = rv = int(o.rv_index)
        s.roles = o.roles
        s.members = o.members
        self._set_coupling(s, o.coupling)
        s.skip = o.skip
        s.rvs = rv if rv != self.rv0 else -1
        s.ex_i = o.ex_i
        s.ex_f = o.ex_f
        s.mix = self.mixes and len(o.ex_i) > 0
        nominal = o.override_accel is self._no_override and o.evade_accel is None
        if self._nominal is not o.controlled or not nominal:
            s.active[:] = o.controlled
            s.override[:] = o.overrides()
            self._nominal = o.controlled if nominal else None

    def _set_coupling(self, s: FleetState, c: Any) -> None:
        """The control stage's CSR of the coupling ``c`` (converted when it changes)."""
        if c is not self._coupling:
            self._coupling = c
            s.coupling = (*c.csr, np.ascontiguousarray(c.w_ref, float))


# ---------------------------------------------------------------------- control

class ControlStage:
    """Formation error, controller, command overrides and the safety update of every
    vehicle in one compiled call (executor/sim/kernels.py ``control_step``)."""

    def __init__(self, kernel: Callable, packed: tuple, monitor: Any, rec: Any,
                 ids: tuple, u_buf: np.ndarray | None) -> None:
        self.kernel = kernel
        self.fb, self.ib, self.bb, self.lay = packed
        self.monitor, self.rec, self.ids = monitor, rec, ids
        self.u_buf = u_buf
        self.saturated_steps = 0

    def step(self, s: FleetState) -> None:
        """The commands of every vehicle (one compiled call); danger_violation events.

        Parameters
        ----------
        s : FleetState, read: ``s.k``, ``s.t`` [s], ``s.A``, ``s.As``, ``s.coupling``,
            ``s.skip``, ``s.ex_i``, ``s.ex_f``, ``s.rvs``, ``s.mix`` (and ``s.active``,
            ``s.override``, ``s.present`` through the packed buffers).

        Returns
        -------
        None; writes ``s.u``, (N, 2) float array [m/s^2], the commands (into the stage's
        buffer when it has one).
        """
        u = np.empty((s.n, 2)) if self.u_buf is None else self.u_buf
        ptr, idx, wt, w_ref = s.coupling
        nsat, nep = self.kernel(s.k, s.t, s.A, s.As, self.fb, self.ib, self.bb, self.lay,
                                ptr, idx, wt, w_ref, s.skip, s.ex_i, s.ex_f, s.rvs, s.mix,
                                s.vc, s.R, u)
        s.u = u
        self.saturated_steps += nsat
        if nep:
            for ep in self.monitor.collect(s.t, nep):
                other = ep.b if ep.b >= 0 else f"obstacle {-1 - ep.b}"
                self.rec.event(s.t, "danger_violation", a=ep.a, b=other, distance_m=ep.distance)


class FilterStage:
    """The avoidance policy's filter on the commands (a safety filter, a velocity-obstacle
    method): after the controller, before actuation."""

    def __init__(self, level2: Any) -> None:
        self.filter = level2.filter

    def step(self, s: FleetState) -> None:
        """The avoidance policy's filter on the controller's commands.

        Parameters
        ----------
        s : FleetState, read: ``s.u`` (N, 2) [m/s^2].

        Returns
        -------
        None; writes ``s.u`` (a C-contiguous float array [m/s^2]) when the filter changes
        the commands.
        """
        u = self.filter(s.u)
        if u is not None:
            s.u = np.ascontiguousarray(u, float)


# ---------------------------------------------------------------------- record

@dataclass
class Progress:
    """What the record stage keeps track of between log steps."""

    emax: float = 0.0
    settle_since: float | None = None
    completed: bool = False
    goal: bool = False
    arrived: bool = False
    slot_arrived: np.ndarray | None = None
    fleet_arrived: float | None = None
    next_progress: float = 0.0
    next_summary: float = 0.0
    plane_fixes: int = 0


class RecordStage:
    """At the log rate: trajectory rows and the log-rate metrics (one compiled call,
    executor/sim/kernels.py ``log_step``), formation_reached events, planarity, progress,
    periodic summaries and the end of the mission (settled at the goal)."""

    def __init__(self, *, kernel: Callable, packed: tuple, rec: Any, sim: Simulator,
                 schedule_stage: ScheduleStage, plan: Any, config: Any, ids: tuple,
                 uo_ids: tuple, hold_speed: float, goal: np.ndarray, z_tol: float,
                 progress: Callable[[float], None] | None, summary: Callable[[], dict],
                 vessels: bool = False) -> None:
        self.kernel, self.vessels = kernel, vessels
        self.fb, self.lay = packed[0], packed[3]
        self.rec, self.sim, self.sched, self.plan, self.cfg = rec, sim, schedule_stage, plan, config
        self.ids, self.uo_ids = ids, uo_ids
        self.kinds_v = ("vehicle",) * len(ids)
        self.hold_speed, self.goal, self.z_tol = hold_speed, goal, z_tol
        self.log_every = max(1, int(round(config.control_hz / config.log_hz)))
        self.progress_cb, self.summary = progress, summary
        self.p = Progress(next_summary=config.summary_every_s)
        self._key: tuple | None = None
        self._uokey: tuple[tuple, tuple, tuple] = ((), (), ())   # set with _key

    def _objects(self, s: FleetState) -> tuple[tuple, tuple, tuple]:
        key = (s.roles, s.uo_present.tobytes())
        if key != self._key:
            pres = [u for u, p in zip(self.uo_ids, s.uo_present.tolist()) if p]
            self._uokey = (self.ids + tuple(pres), self.kinds_v + ("uo",) * len(pres),
                           tuple(s.roles) + ("uo",) * len(pres))
            self._key = key
        return self._uokey

    def _fleet_arrival(self, s: FleetState) -> None:
        """A fleet with vessels holds no station, so it ends on arrival: once the nominal
        reference point is within ``goal_tol_m`` of the goal, each member counts as arrived
        the first time it comes within ``goal_tol_m`` of its slot at the reference's end
        point (the RV's is the goal); when every member has, ``fleet_arrived`` is logged
        and the run ends ``settle_hold_s`` later (docs/design.md, "Arrival of a vessel").

        Parameters
        ----------
        s : FleetState, read: ``s.k``, ``s.t``, ``s.A``, ``s.rvs``, ``s.members``.

        Returns
        -------
        None; updates ``self.p.slot_arrived`` and ``self.p.fleet_arrived``.
        """
        p, tol = self.p, self.cfg.goal_tol_m
        q = end_slots(self.plan, self.goal, tol, s)
        if q is None:
            return
        n = len(self.ids)
        d = np.hypot(s.A[:n, 0] - q[:, 0], s.A[:n, 1] - q[:, 1])
        if p.slot_arrived is None:
            p.slot_arrived = np.zeros(n, bool)
        p.slot_arrived |= d <= tol
        if (p.slot_arrived | ~s.members).all() and s.members.any():
            p.fleet_arrived = s.t
            self.rec.event(s.t, "fleet_arrived", members=int(s.members.sum()))

    def step(self, s: FleetState) -> None:
        """Log one step (every ``log_every``-th control step; nothing on the others).

        Parameters
        ----------
        s : FleetState, read: ``s.k``, ``s.t`` [s], ``s.A``, ``s.rv``, ``s.rvs``,
            ``s.members``, ``s.uo_present``, ``s.roles``.

        Returns
        -------
        None; writes ``s.done`` = True once the largest member formation error has stayed
        below ``settle_tol_m`` [m] for ``settle_hold_s`` [s] after the plan's arrival time,
        or, in a fleet with vessels, ``settle_hold_s`` after every member has arrived
        (:meth:`_fleet_arrival`).
        """
        if s.k % self.log_every:
            return
        p, t = self.p, s.t
        emax, zmax, count = self.kernel(s.k, t, s.A, s.rv, s.rvs, self.hold_speed, self.fb,
                                        self.lay, s.members, s.uo_present, s.yaw, self.rec.rows())
        self.rec.commit(count, *self._objects(s))
        p.emax = emax
        if zmax > self.z_tol:
            p.plane_fixes += self.sim.keep_planar()
        sched = self.sched
        if (sched.reach_from is not None and self.plan.s[s.k] >= sched.reach_from
                and emax < self.cfg.reached_tol_m):
            self.rec.event(t, "formation_reached", formation=sched.names[sched.prev],
                           max_error_m=emax)
            sched.reach_from = None
        if not p.arrived and s.rv >= 0 and not math.isnan(s.yaw[s.rv]):
            # a vessel RV holds no station (forward-only autopilot): its goal counts on
            # arrival within goal_tol_m once the nominal reference point is within it too
            # (docs/design.md, "Arrival of a vessel")
            tol, g, rp = self.cfg.goal_tol_m, self.goal, self.plan.ref_p[s.k]
            d = math.hypot(s.A[s.rv, 0] - g[0], s.A[s.rv, 1] - g[1])
            if d <= tol and math.hypot(rp[0] - g[0], rp[1] - g[1]) <= tol:
                p.arrived = True
                self.rec.event(t, "goal_arrived", vehicle=int(self.ids[s.rv]), distance_m=d)
        if p.fleet_arrived is None and self.vessels and s.rv >= 0:
            self._fleet_arrival(s)
        # the end: settle_hold_s after the fleet's arrival (vessels), or after every error
        # has come below settle_tol_m past the plan's arrival time
        since = p.fleet_arrived
        if since is None and t >= self.plan.t_arrive:
            if emax < self.cfg.settle_tol_m:
                p.settle_since = since = t if p.settle_since is None else p.settle_since
            else:
                p.settle_since = None
        if since is not None and t - since >= self.cfg.settle_hold_s - 1e-9:
            d = math.hypot(s.A[s.rv, 0] - self.goal[0], s.A[s.rv, 1] - self.goal[1])
            p.goal = bool(d <= self.cfg.goal_tol_m) or p.arrived
            p.completed = s.done = True
        if self.progress_cb is not None and t >= p.next_progress:
            self.progress_cb(t)
            p.next_progress += 1.0
        if t >= p.next_summary:
            self.rec.summary(self.summary())
            p.next_summary += self.cfg.summary_every_s


def end_slots(plan: Any, goal: np.ndarray, tol: float, s: FleetState) -> np.ndarray | None:
    """Where each vehicle ends: its slot at the reference's end point (the RV's is the goal),
    once the nominal reference point is within ``tol`` of the goal; before that, None.

    Parameters
    ----------
    plan : the runtime's plan (``ref_p`` (K, 2), ``slot`` (K, N, 2)). goal : (2,) [m].
    tol : float, ``goal_tol_m`` [m]. s : FleetState, read: ``s.k``, ``s.rvs``.

    Returns
    -------
    (N, 2) float array [m], or None while the reference is still on its way.
    """
    rp = plan.ref_p[s.k]
    if math.hypot(rp[0] - goal[0], rp[1] - goal[1]) > tol:
        return None
    slot = plan.slot[s.k]
    off = slot - slot[s.rvs] if s.rvs >= 0 else slot
    return plan.ref_p[-1] + off


class DockStage:
    """The terminal approach of a fleet with vessels. Once the nominal reference point is
    at the goal, a vessel member that has not arrived at its end slot yet (``RecordStage``'s
    arrival latch) and that Level 2 leaves alone (controlled, no override, no reaction term)
    is steered straight to that slot: a forward-only hull cannot hold the stopped point that
    the formation controller asks for, and orbits it (docs/design.md, "Arrival of a
    vessel"; the rule and its constants: executor/vehicles/vessel.py ``terminal_approach``).
    It runs after the control stage and before the policy's filter, which acts on the
    docking commands as on the controller's.

    Parameters
    ----------
    plan : the runtime's plan. goal : (2,) the map's goal [m]. config : the run's
    configuration (``goal_tol_m``). progress : the record stage's :class:`Progress` (its
    arrival latch). rows : (K,) the vessels' rows. max_accel : (K,) their command limits
    [m/s^2]. length_m : (K,) their hull lengths [m]. speed : the reference speed [m/s].
    lead_s : the autopilot's guidance lead [s] (a command asks for velocity + command x lead).
    rec : the run's recorder, or None (no events). ids : the vehicles' ids, in row order.
    """

    def __init__(self, plan: Any, goal: np.ndarray, config: Any, progress: Progress,
                 rows: np.ndarray, max_accel: np.ndarray, length_m: Any, speed: float,
                 lead_s: float, rec: Any = None, ids: tuple = ()) -> None:
        from executor.vehicles import vessel

        self._kernel = vessel.terminal_approach
        self.plan, self.goal, self.tol, self.p = plan, goal, float(config.goal_tol_m), progress
        self.rec, self.ids = rec, ids
        self.rows = np.ascontiguousarray(rows, np.int64)
        k = len(self.rows)
        self.reach = vessel.DOCK_RANGE_LENGTHS * np.asarray(length_m, float).reshape(k)
        self.amax = np.ascontiguousarray(max_accel, float).reshape(k)
        self.vmax = vessel.DOCK_SPEED_FRAC * float(speed)
        self.lead = float(lead_s)
        self.started = np.zeros(k, bool)             # has docked
        self._logged = np.zeros(k, bool)             # its event written
        self.dist0 = np.zeros(k)                     # the distance when it first did [m]
        self._none: np.ndarray | None = None         # nobody arrived yet (N,)
        self.docked = 0                      # vessel control steps under the terminal approach

    def step(self, s: FleetState) -> None:
        """Replace the commands of the vessels on their terminal approach (one compiled
        call, executor/vehicles/vessel.py ``terminal_approach``).

        Parameters
        ----------
        s : FleetState, read: ``s.k``, ``s.rvs``, ``s.As``, ``s.yaw``, ``s.members``,
            ``s.active``, ``s.override``, ``s.ex_i``, ``s.u`` (N, 2) [m/s^2].

        Returns
        -------
        None; writes the docking vessels' rows of ``s.u`` [m/s^2], and a
        ``terminal_approach`` event the first time each vessel docks.
        """
        p = self.p
        if p.fleet_arrived is not None:
            return
        q = end_slots(self.plan, self.goal, self.tol, s)
        if q is None:
            return
        arrived = p.slot_arrived
        if arrived is None:
            if self._none is None:
                self._none = np.zeros(s.n, bool)
            arrived = self._none
        if not s.u.flags.writeable:
            s.u = s.u.copy()
        count, new = self._kernel(self.rows, q, s.As, s.yaw, s.members,
                                  s.active, s.override, s.ex_i, arrived, self.reach, self.amax,
                                  self.vmax, self.lead, s.u, self.started, self.dist0)
        self.docked += count
        if new:
            for j in np.flatnonzero(self.started & ~self._logged):
                if self.rec is not None:
                    self.rec.event(s.t, "terminal_approach",
                                   vehicle=int(self.ids[self.rows[j]]),
                                   distance_m=float(self.dist0[j]))
            self._logged[:] = self.started


# ---------------------------------------------------------------------- actuate

class ActuateStage:
    """Applies the accelerations in the simulator for one control period and turns new
    contacts into events: with a vehicle body a fleet ``collision``, between UOs or a UO
    and an obstacle a ``uo_contact`` (one per contact episode)."""

    def __init__(self, sim: Simulator, substeps: int, dt: float, n: int, m: int,
                 body_name: dict, vehicle_bodies: frozenset, rec: Any,
                 command_log: list | None, realtime: bool, wall0: float,
                 vessels: Any = None, wind_force: Callable | None = None) -> None:
        self.sim, self.substeps, self.dt, self.n = sim, substeps, dt, n
        self.vessels, self.wind_force = vessels, wind_force
        self.body_name, self.vehicle_bodies, self.rec = body_name, vehicle_bodies, rec
        self.command_log, self.realtime, self.wall0 = command_log, realtime, wall0
        self.in_contact: set = set()
        self.collisions = 0
        self.uo_contacts = 0

    def step(self, s: FleetState) -> None:
        """Apply ``s.u`` for one control period ``dt`` [s]; contact events at ``s.t + dt``
        (in real time: wait until the wall clock reaches it).

        Parameters
        ----------
        s : FleetState, read: ``s.u`` (N, 2) [m/s^2], ``s.t`` [s].

        Returns
        -------
        None; the simulator advances under ``s.u`` plus the disturbance ``s.dist`` when
        there is one; vessels (executor/vehicles/model.py ``VesselFleet``) fly ``s.u``
        through their autopilot in the water ``s.vc`` and the wind, and ``s.yaw`` gets
        their headings; the command log gets a copy of ``s.u``.
        """
        a = s.u if s.dist is None else s.u + s.dist
        ves = self.vessels
        if ves is None:
            contacts = self.sim.step(a, self.substeps)    # (the UOs are kinematic)
        else:
            # the vessels' model takes the commands, the water and the wind itself
            ves.step(s.u, s.vc if s.dist is not None else None,
                     self.wind_force(s.k) if self.wind_force is not None else None)
            contacts = self.sim.step(a, self.substeps, placed=(ves.rows, ves.poses, ves.vel))
            s.yaw[ves.rows] = ves.yaw
        if self.command_log is not None:
            self.command_log.append(s.u.copy())
        if contacts or self.in_contact:
            self._contacts(s.t + self.dt, contacts)
        if self.realtime:
            lag = (time.perf_counter() - self.wall0) - (s.t + self.dt)
            if lag < 0:
                time.sleep(-lag)

    def _contacts(self, t: float, contacts: list) -> None:
        now = set()
        for c in contacts:
            key = (c.a, c.b)
            now.add(key)
            if key not in self.in_contact:
                fleet = c.a in self.vehicle_bodies or c.b in self.vehicle_bodies
                if fleet:
                    self.collisions += 1
                else:
                    self.uo_contacts += 1
                self.rec.event(t, "collision" if fleet else "uo_contact",
                               a=self.body_name.get(c.a, c.a), b=self.body_name.get(c.b, c.b),
                               depth_m=c.depth)
        self.in_contact = now
