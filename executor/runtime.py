"""The Level 2 runtime: execute a planned mission online (PyBullet by default) and write the
outputs of docs/formats.md.

Assembly only: it builds the control step's stages (executor/pipeline.py) for a mission and
runs them: kinematic UOs -> sense -> schedule events -> Level 2 (topology and faults, the
avoidance policy) -> control (formation error + controller + overrides + safety, one
compiled call) -> record (one compiled call per logged step) -> actuate. Physics is the
simulator's (executor/sim/world.py), files the recorder's (executor/sim/outputs.py).

Documented choices (the paper is silent):

* the virtual reference point travels the schedule's smooth path at ``reference_speed``
  with a smoothstep speed ramp of ``ease_s`` (2 s) at the start and at the goal, so it lags
  a constant-speed point by ``ease_s / 2`` on the way; where a corner is so tight that
  v^2 kappa would exceed 0.6 max_accel it slows there instead (linear ramps at
  v_ref / ease_s; the paper route never needs it);
* the formation frame's x axis is the path heading at the reference point; the shape is the
  schedule's ``offsets_at(s)`` at the reference point's polyline arc length ``s``. Both are
  smoothed in time by the smallest zero-phase Gaussians that keep every nominal speed
  <= 0.95 max_speed and acceleration <= max_accel (a 2.5 m fillet would otherwise ask the
  outer vehicles for a velocity jump and 4.5 m/s); the feed-forward is clipped at
  0.8 max_accel (see :func:`build_plan`);
* desired positions, their rates and feed-forward accelerations of the nominal formation are
  precomputed on the control grid before the loop (velocities/accelerations of the slots by
  central differences, of the reference point analytically);
* the reported formation error (docs/formats.md, Fig. 10) of a non-RV is its distance to
  p_RV + R(h_RV) (offset_i - offset_RV) with the RV's *actual* position; h_RV is the RV's
  course over ground atan2(vy, vx) while the RV moves at least ``heading_hold_frac`` x
  reference speed, and the nominal plan's frame heading at that step (``plan.heading[k]``)
  while it is slower (a course held from the last fast step can be off by a few 0.01 rad,
  which a large fleet's lever arm turns into metres of apparent error at the goal). The
  trajectory.csv heading column is each vehicle's course over ground, held at its last value
  (initially the path heading) while slower than that speed. For the RV the error is the
  distance to the reference point. Metrics are sampled at the log rate;
* the mission ends when the reference point has arrived and every formation error stayed
  below ``settle_tol_m`` for ``settle_hold_s``; a fleet with vessels, which hold no station,
  ends ``settle_hold_s`` after every member has come within ``goal_tol_m`` of its end slot
  (``fleet_arrived``); otherwise at ``duration_s``. The goal is reached if
  the RV is then within ``goal_tol_m`` of the map's goal, or (a vessel RV, which holds no
  station) was within it at some log step once the nominal reference point was within it;
* Level 2 (executor/level2/stage.py) runs when the mission has UOs or faults (``level2="auto"``);
  UOs are PyBullet bodies placed kinematically on their specified motion every control
  step; after an RV handover the new RV is the formation's origin on the reference point.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from formats.errors import InputError
from formats.roles import resolve_reference_vehicle


@dataclass(frozen=True)
class RuntimeConfig:
    """Rates and tolerances of the runtime (defaults: docs/formats.md, summary keys; the world
    model: docs/design.md).

    physics_hz, control_hz, log_hz : physics, control and logging rates [Hz]
        (physics_hz / control_hz and control_hz / log_hz are rounded to integers).
    ease_s : reference speed ramp at start and goal [s].
    settle_tol_m, settle_hold_s : end-of-mission settling: every formation error below
        the tolerance [m] for this long [s].
    goal_tol_m : RV distance to the goal for "goal reached" [m].
    waypoint_tol_m : RV distance to a map waypoint for "reached" [m].
    heading_hold_frac : below this fraction of the reference speed a course over ground is
        held, not measured.
    reached_tol_m : formation error below which a shape counts as reached [m].
    summary_every_s : summary.json is rewritten (completed: false) this often [s sim].
    """

    physics_hz: float = 240.0
    control_hz: float = 60.0
    log_hz: float = 20.0
    ease_s: float = 2.0
    settle_tol_m: float = 0.05
    settle_hold_s: float = 1.0
    goal_tol_m: float = 1.0
    waypoint_tol_m: float = 1.5
    heading_hold_frac: float = 0.2
    reached_tol_m: float = 0.1
    summary_every_s: float = 10.0


@dataclass(frozen=True)
class Summary:
    """What a run produced (also written to summary.json, see :meth:`as_dict`).

    ``collisions`` counts the PyBullet contact episodes that involve a vehicle of the
    mission (fleet collisions: they fail the run); ``uo_contacts`` those between two UOs or
    a UO and an obstacle (reported, never failing). Gaps [m] are surface gaps:
    ``min_separation_m`` vehicle-vehicle, ``min_vehicle_uo_gap_m`` vehicle-UO,
    ``min_vehicle_obstacle_gap_m`` vehicle-obstacle (= ``min_obstacle_clearance_m``); inf
    (null in summary.json) when no such pair occurred.
    """

    completed: bool
    interrupted: bool
    goal_reached: bool
    sim_time_s: float
    wall_time_s: float
    min_separation_m: float
    min_obstacle_clearance_m: float
    danger_violations: int
    collisions: int
    max_formation_error_m: float
    final_formation_error_m: float
    waypoints_reached: int
    waypoints_total: int
    out_dir: str
    details: Mapping[str, Any] = field(default_factory=dict)
    uo_contacts: int = 0
    min_vehicle_uo_gap_m: float = float("inf")
    min_vehicle_obstacle_gap_m: float = float("inf")

    @property
    def ok(self) -> bool:
        """No fleet collision, no danger entry, goal reached, not interrupted (UO contacts
        do not count)."""
        return (self.completed and self.goal_reached and self.collisions == 0
                and self.danger_violations == 0)

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def as_dict(self) -> dict[str, Any]:
        """The summary.json object.

        Returns
        -------
        dict, the fields in docs/formats.md order (``out_dir`` and ``details`` left out), then
        ``real_time_factor``, then every ``details`` key.
        """
        d = {k: getattr(self, k) for k in (
            "completed", "interrupted", "goal_reached", "sim_time_s", "wall_time_s",
            "min_separation_m", "min_vehicle_uo_gap_m", "min_vehicle_obstacle_gap_m",
            "min_obstacle_clearance_m", "danger_violations", "collisions", "uo_contacts",
            "max_formation_error_m", "final_formation_error_m", "waypoints_reached",
            "waypoints_total")}
        d["real_time_factor"] = self.real_time_factor
        d.update(self.details)
        return d


from planner.nominal import build_plan, vehicle_starts  # noqa: E402

#: Safety margin on the speed bound used to skip obstacle queries (speeds are capped at
#: max_speed by the controller; contacts could add a little).
SPEED_BOUND_FACTOR = 1.5


def check_inputs(mission, schedule) -> None:
    """Raise InputError if the schedule does not fit the mission (vehicle ids).

    Parameters
    ----------
    mission : formats.mission.Mission.
    schedule : formats.schedule.Schedule; its vehicle ids must be the mission's, in any order.

    Raises
    ------
    InputError
        The two sets of vehicle ids differ.
    """
    if sorted(schedule.ids) != sorted(mission.ids):
        raise InputError(schedule.source, "segments[0].offsets",
                         f"schedule vehicles {sorted(schedule.ids)} differ from the mission's "
                         f"{sorted(mission.ids)}")


def plan_schedule(mission, seed: int):
    """Plan a schedule for ``mission`` with the Level 1 planner (planner.api.plan).

    Parameters
    ----------
    mission : formats.mission.Mission; its map and fleet are planned for (the planner's other
        options at their defaults).
    seed : int, the planner's seed.

    Returns
    -------
    formats.schedule.Schedule, validated (planner.api.plan raises PlanningError otherwise).
    """
    from planner.api import plan

    return plan(mission.map, mission, seed=seed)


def nominal_plan(mission, schedule, duration_s: float, config: RuntimeConfig = RuntimeConfig(),
                 assemble: bool = True):
    """The nominal formation motion a run of ``mission`` follows.

    Parameters
    ----------
    mission : formats.mission.Mission (fleet, reference vehicle and speed, vehicle starts).
    schedule : formats.schedule.Schedule to follow.
    duration_s : float [s], the length of the control grid.
    config : rates and ``ease_s`` (default RuntimeConfig()); the control period is
        round(physics_hz / control_hz) physics steps.
    assemble : include the assembly phase of vehicles that have starts (default True;
        False: every vehicle then begins on its slot).

    Returns
    -------
    planner.nominal.Plan on the control grid.
    """
    from executor.vehicles.model import model_of, ramp_s

    ids = mission.ids
    substeps = max(1, int(round(config.physics_hz / config.control_hz)))
    dtc = substeps / config.physics_hz
    ease = ramp_s([model_of(v) for v in mission.vehicles], float(mission.reference_speed),
                  config.ease_s)
    return build_plan(schedule, ids, ids.index(resolve_reference_vehicle(mission)),
                      float(mission.reference_speed), dtc, duration_s, ease,
                      max_accel=np.array([v.max_accel for v in mission.vehicles]),
                      max_speed=np.array([v.max_speed for v in mission.vehicles]),
                      starts=vehicle_starts(mission, ids) if assemble else None,
                      turn=fleet_turn_rates(mission))


def fleet_turn_rates(mission) -> tuple[np.ndarray, np.ndarray] | None:
    """The slowest-turning vessel's steady turn rate against speed (the planner's and the
    nominal motion's turn-rate limit), or None for a fleet of point vehicles.

    Parameters
    ----------
    mission : formats.mission.Mission.

    Returns
    -------
    (speeds (S,) [m/s], rates (S,) [rad/s]) or None.
    """
    from executor.vehicles.model import turn_rate_table, vessel_models

    vessels = vessel_models(mission)
    if not vessels:
        return None

    top = min(float(v.max_speed) for v in vessels)
    tabs = [turn_rate_table(v.hull, float(v.max_speed)) for v in vessels]
    sp = np.linspace(0.0, top, 33)
    return sp, np.min([np.interp(sp, s, r) for s, r in tabs], axis=0)


def _level2_on(mission, level2: str) -> bool:
    if level2 not in ("auto", "on", "off"):
        raise InputError("--level2", "", f"must be auto, on or off, got {level2!r}")
    return level2 == "on" or (level2 == "auto" and bool(mission.uos or mission.faults
                                                        or _radio(mission) is not None))


def _radio(mission, control_hz: float = RuntimeConfig.control_hz):
    """The mission's channel when it can delay or lose a message (else None: the perfect
    radio, every state at once)."""
    c = getattr(mission, "comms", None)
    return c if c is not None and c.imperfect(control_hz) else None


def run(mission, schedule=None, *, out_dir: str | Path, seed: int | None = None,
        duration_s: float | None = None, gui: bool = False, plots: bool = True,
        replay_gif: str | Path | None = None, progress: Callable[[float], None] | None = None,
        realtime: bool = False, config: RuntimeConfig = RuntimeConfig(),
        level2: str = "auto", command_log: list | None = None,
        simulator: Callable[..., Any] | None = None, policy: Any = None) -> Summary:
    """Execute ``mission`` following ``schedule`` (planned first when None) and write the
    outputs of docs/formats.md into ``out_dir``.

    Parameters
    ----------
    mission : formats.mission.Mission.
    schedule : formats.schedule.Schedule or None (then planned with planner.api.plan).
    out_dir : output directory (created).
    seed : overrides ``mission.seed`` (planning and sensor noise).
    duration_s : overrides ``mission.duration_s`` [s].
    gui : PyBullet GUI instead of DIRECT; ``realtime`` sleeps to wall-clock pace (GUI only).
    plots : write the three figures; replay_gif : also write an animation there.
    progress : called with the simulated time [s] about once per simulated second.
    config : rates and tolerances.
    level2 : "off" (static topology, no reactions, faults ignored), "on" (the Level 2 stage:
        faults, topology changes, the mission's avoidance policy), "auto" (on when the
        mission has UOs or faults).
    command_log : if a list, every applied acceleration (N, 2) [m/s^2] is appended (used by
        bench/exec_bench.py to replay the same motion in bare PyBullet).
    simulator : factory ``(obstacles, physics_hz=...) -> Simulator`` (executor/sim/simulator.py);
        default the PyBullet World (``gui`` applies to it only).
    policy : an avoidance policy (executor/level2/policy.py), or a factory
        ``PolicyContext -> policy``, instead of the one the mission's ``avoidance`` key
        names; Level 2 is then on.

    Returns
    -------
    Summary. Also written to out_dir/summary.json. SIGINT/SIGTERM end the loop cleanly
    (``completed: false, interrupted: true``).
    """
    seed = int(mission.seed if seed is None else seed)
    duration = float(mission.duration_s if duration_s is None else duration_s)
    if not duration > 0:
        raise InputError("--duration", "", f"must be > 0, got {duration:g}")
    full = _level2_on(mission, level2) or policy is not None
    if full and policy is None:
        from executor.level2.policy import policy_names

        if mission.avoidance not in policy_names():
            raise InputError(str(mission.source), "avoidance",
                             f"unknown avoidance policy {mission.avoidance!r}; known: "
                             f"{', '.join(policy_names())}")
    if schedule is None:
        schedule = plan_schedule(mission, seed)
    check_inputs(mission, schedule)
    plan = nominal_plan(mission, schedule, duration, config)   # PlanningError: no assembly
    fleet = _Fleet.of(mission)
    sim = _simulator(mission, config, gui, simulator)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from formats.schedule import dump_schedule

    dump_schedule(schedule, out / "schedule.yaml")
    r = _Run(mission, schedule, plan, fleet, sim, out, seed, config, full, progress,
             realtime, command_log, policy)
    with _signals() as stop:
        try:
            summ = r.loop(stop)
        finally:
            r.close()
    r.rec.summary(summ.as_dict(), durable=True)
    if plots and not summ.interrupted:
        from executor.sim.figures import make_figures

        make_figures(out, mission, schedule, replay_gif=replay_gif)
    return summ


def _simulator(mission, config: RuntimeConfig, gui: bool, factory: Callable | None):
    if factory is not None:
        return factory(mission.map.obstacles, physics_hz=config.physics_hz)
    from executor.sim.world import World

    try:
        return World(mission.map.obstacles, physics_hz=config.physics_hz, gui=gui)
    except RuntimeError as exc:  # e.g. --gui without a display: before any output is written
        raise InputError("--gui" if gui else "pybullet", "", str(exc)) from None


class _signals:
    """SIGINT / SIGTERM end the run cleanly (the loop checks the flag between steps)."""

    def __init__(self) -> None:
        self.sig: int | None = None
        self._old: dict = {}

    def __enter__(self) -> _signals:
        if threading.current_thread() is threading.main_thread():
            def handler(signum, frame):  # noqa: ARG001
                self.sig = signum
            for sg in (signal.SIGINT, signal.SIGTERM):
                self._old[sg] = signal.signal(sg, handler)
        return self

    def __exit__(self, *exc) -> None:
        for sg, h in self._old.items():
            signal.signal(sg, h)


@dataclass(frozen=True)
class _Fleet:
    """The mission's bodies as arrays: vehicles (mission order), then UOs."""

    ids: tuple
    radius: np.ndarray
    danger: np.ndarray
    max_speed: np.ndarray
    max_accel: np.ndarray
    uo_ids: tuple
    uo_radius: np.ndarray

    @classmethod
    def of(cls, mission) -> _Fleet:
        vs, us = mission.vehicles, mission.uos
        return cls(tuple(mission.ids), np.array([v.radius for v in vs], float),
                   np.array([v.danger_radius for v in vs], float),
                   np.array([v.max_speed for v in vs], float),
                   np.array([v.max_accel for v in vs], float),
                   tuple(int(u.id) for u in us),
                   np.array([float(u.radius) for u in us], float).reshape(len(us)))

    @property
    def n(self) -> int:
        return len(self.ids)

    @property
    def m(self) -> int:
        return len(self.uo_ids)


class _Run:
    """One run: the stages of the control step over a fleet state, and its summary."""

    def __init__(self, mission, schedule, plan, fleet: _Fleet, sim, out: Path, seed: int,
                 config: RuntimeConfig, full: bool, progress, realtime: bool,
                 command_log: list | None, policy: Any = None) -> None:
        from executor import pipeline as pl
        from executor.control.controller import FleetController, gains_for
        from executor.control.coupling import Coupling
        from executor.sim.outputs import Recorder
        from executor.sim.safety import ObstacleGeometry, SafetyMonitor
        from executor.sim.world import Z_TOLERANCE_M

        self.mission, self.schedule, self.plan, self.fleet, self.sim = mission, schedule, plan, fleet, sim
        self.out, self.seed, self.cfg, self.full = out, seed, config, full
        n, m = fleet.n, fleet.m
        substeps = max(1, int(round(config.physics_hz / config.control_hz)))
        self.dtc = substeps / config.physics_hz
        self.log_every = max(1, int(round(config.control_hz / config.log_hz)))
        self.wall0 = time.perf_counter()
        rv = fleet.ids.index(resolve_reference_vehicle(mission))
        self.waypoints = np.asarray(mission.map.waypoints, float).reshape(-1, 2)
        self.rec = rec = Recorder(out, n + m)
        self.monitor = SafetyMonitor(
            np.array(fleet.ids + fleet.uo_ids), np.r_[fleet.radius, fleet.uo_radius],
            np.r_[fleet.danger, np.zeros(m)],
            ObstacleGeometry.from_obstacles(mission.map.obstacles) if mission.map.obstacles else None,
            max_speed=np.r_[fleet.max_speed * SPEED_BOUND_FACTOR, np.ones(m)])
        gains = gains_for(mission)
        self.ctrl = ctrl = FleetController(n, 2, self.dtc, gains, fleet.max_accel, fleet.max_speed)
        self.state = s = pl.FleetState(n=n, m=m, rv=rv, members=np.ones(n, bool),
                                       roles=tuple("rv" if k == rv else "nrv" for k in range(n)))
        coupling = Coupling.from_topology(fleet.ids, mission.formation.edges, fleet.ids[rv])
        s.coupling = (*coupling.csr, np.ascontiguousarray(coupling.w_ref, float))
        s.yaw = np.full(n, np.nan)                   # the hull headings (NaN: point vehicles)
        s.skip = np.zeros(len(s.coupling[1]), bool)
        self.env = None
        if mission.environment is not None:
            from executor.sim.environment import EnvironmentModel

            self.env = EnvironmentModel(mission.environment, mission.vehicles, self.dtc,
                                        len(plan.t), seed)
        self._bodies(sim, plan, fleet, mission)
        self.vessels = self._vessels(plan, fleet, mission, substeps)
        self.control = self._control_stage(pl, plan, ctrl, rec, s, command_log)
        self.sched = pl.ScheduleStage(plan, schedule, rec)
        self.record = self._record_stage(pl, plan, config, rec, sim, Z_TOLERANCE_M, progress)
        self.actuate = pl.ActuateStage(sim, substeps, self.dtc, n, m, self.body_name,
                                       self.vehicle_bodies, rec, command_log,
                                       realtime, self.wall0, vessels=self.vessels,
                                       wind_force=self._wind_force())
        stages: list = []
        if m:
            from executor.level2.uos import UOSet

            present, states = UOSet(mission.uos).track(plan.t, self.park)
            if self.env is not None:
                self._drift(mission, present, states)
            stages.append(pl.UOStage(sim, present, states, np.arange(n, n + m)))
        noise_rng = np.random.default_rng(seed)
        stages.append(pl.SenseStage(sim, n, m, float(mission.sensor_noise_m), noise_rng))
        if self.env is not None:
            stages.append(pl.EnvironmentStage(self.env))
        level2 = None
        if full:
            from executor.level2.stage import Level2Stage

            level2 = Level2Stage(mission, fleet.ids, gains, self.dtc, policy=policy,
                                 vessels=self.vessels)
        self.channel = None
        radio = _radio(mission, 1.0 / self.dtc)
        if radio is not None:
            from executor.level2.channel import Channel

            self.channel = Channel(radio, np.array([v.comm_range for v in mission.vehicles]),
                                   self.dtc, seed, fleet.ids)
            faults = level2.fleet.faults if level2 is not None else None
            stages.append(pl.CommsStage(self.channel,
                                        faults.link_silent if faults is not None else None,
                                        fleet.ids))
        stages.append(self.sched)
        if level2 is not None:
            stages.append(pl.AvoidanceStage(level2, plan, ctrl, rec, rv))
        stages.append(self.control)
        if self.vessels is not None:
            from executor.vehicles.vessel import GUIDANCE_LEAD_S

            self.dock = pl.DockStage(plan, self.record.goal, config, self.record.p,
                                     self.vessels.rows, self.vessels.max_accel,
                                     [v.hull.length_m for v in self.vessels.models],
                                     float(mission.reference_speed), GUIDANCE_LEAD_S,
                                     rec, tuple(fleet.ids))
            stages.append(self.dock)
        if level2 is not None and getattr(level2.policy, "filters", True):
            stages.append(pl.FilterStage(level2))
        stages += [self.record, self.actuate]
        self.stages = stages
        self.base = {"mission": mission.name, "seed": seed, "physics_hz": config.physics_hz,
                     "control_hz": 1.0 / self.dtc, "log_hz": 1.0 / (self.dtc * self.log_every),
                     "reference_vehicle": fleet.ids[rv], "vehicles": list(fleet.ids)}
        self.steps = 0
        self.loop_wall = 0.0
        rec.summary(self.summary(False, False, False, 0.0, {}).as_dict(), durable=True)

    def _bodies(self, sim, plan, fleet: _Fleet, mission) -> None:
        """Add the vehicles (at their starts, else on their first slot) and the UOs."""
        p0 = plan.ref_p[0][None, :] + plan.slot[0]
        for k, vs in enumerate(mission.vehicles):
            if vs.start is not None:
                p0[k] = vs.start
        from formats.mission import VEHICLE_PHYSICS_DEFAULTS

        mass = [float(v.mass_kg) for v in mission.vehicles]
        hulls = [getattr(v, "hull", None) for v in mission.vehicles]
        boxes = [None if h is None else (h.length_m, h.beam_m) for h in hulls]
        if any(b is not None for b in boxes):
            vb = [b for k in range(fleet.n)
                  for b in sim.add_bodies(p0[k:k + 1], fleet.radius[k:k + 1], kind="vehicle",
                                          mass_kg=mass[k], box=boxes[k])]
        elif len(set(mass)) <= 1:
            vb = sim.add_bodies(p0, fleet.radius, kind="vehicle",
                                mass_kg=(mass[0] if mass and mass[0] != VEHICLE_PHYSICS_DEFAULTS["mass_kg"]
                                         else None))
        else:
            vb = [b for k in range(fleet.n)
                  for b in sim.add_bodies(p0[k:k + 1], fleet.radius[k:k + 1], kind="vehicle",
                                          mass_kg=mass[k])]
        if self.env is not None:
            # the vehicles start at rest in the water
            sim.set_states(np.arange(fleet.n), p0, self.env.current_at(p0, 0))
        # UOs wait far outside the map until they spawn
        self.park = np.column_stack([mission.map.bounds[2] + 1000.0 + 10.0 * np.arange(fleet.m),
                                     np.full(fleet.m, mission.map.bounds[3] + 1000.0)])
        ub = sim.add_bodies(self.park, fleet.uo_radius, kind="uo") if fleet.m else []
        self.vehicle_bodies = frozenset(vb)
        self.body_name = {b: f"obstacle {k}" for k, b in enumerate(sim.obstacle_bodies)}
        self.body_name.update({b: int(i) for b, i in zip(list(vb) + list(ub),
                                                         fleet.ids + fleet.uo_ids)})

    def _vessels(self, plan, fleet: _Fleet, mission, substeps: int):
        """The vessel rows' models (executor/vehicles/model.py), or None (point vehicles)."""
        rows = [k for k, v in enumerate(mission.vehicles) if getattr(v, "hull", None) is not None]
        if not rows:
            return None
        from executor.vehicles.model import VesselFleet, model_of

        A = self.sim.read_pv(fleet.n)
        return VesselFleet(rows, [model_of(mission.vehicles[k]) for k in rows],
                           A[rows, 0:2], np.full(len(rows), float(plan.heading[0])),
                           A[rows, 3:5], self.dtc, substeps)

    def _wind_force(self):
        """Step k -> (N, 2) wind force [N] for the vessels, or None."""
        env = self.env
        if self.vessels is None or env is None:
            return None
        mass = np.array([v.mass_kg for v in self.mission.vehicles], float)[:, None]
        return lambda k: env.wind[min(k, len(env.wind) - 1)] * mass

    def _drift(self, mission, present: np.ndarray, states: np.ndarray) -> None:
        """The drifting UOs' motion: carried by the current from their spawn on."""
        env = self.env
        if env is None:
            return
        for j, u in enumerate(mission.uos):
            if not u.drifting or not present[:, j].any():
                continue
            k0 = int(np.argmax(present[:, j]))
            p, vg = env.drift(states[k0, j, 0:2], states[:, j, 2:4], k0)
            states[k0:, j, 0:2] = p[k0:]
            states[k0:, j, 2:4] = vg[k0:]

    def _control_stage(self, pl, plan, ctrl, rec, s, command_log):
        from executor.packing import pack, preload
        from executor.sim import kernels

        n, m = self.fleet.n, self.fleet.m
        c = np.ascontiguousarray
        packed, views = pack((c(plan.slot, float), c(plan.slot_v, float), c(plan.ref_p, float),
                              c(plan.ref_v, float), c(plan.ref_a, float), c(plan.a_ff, float),
                              np.zeros((4, n, 2)), *ctrl.kernel_state(),
                              *self.monitor.kernel_state(), np.full((n, 2), np.nan),
                              np.ones(n, bool), np.ones(n + m, bool)))
        ctrl.bind_kernel_state(views[7:15])
        self.monitor.bind_kernel_state(views[15:26])
        s.override, s.active, s.present = views[26], views[27], views[28]
        A0 = np.zeros((n + m, 6))
        s.vc = np.zeros((n, 2))
        preload(kernels.control_step, 0, 0.0, A0, A0, *packed, *s.coupling, s.skip, s.ex_i,
                s.ex_f, -1, False, s.vc, s.R, np.empty((n, 2)))
        u_buf = None if command_log is not None else np.empty((n, 2))
        return pl.ControlStage(kernels.control_step, packed, self.monitor, rec,
                               self.fleet.ids, u_buf)

    def _record_stage(self, pl, plan, config, rec, sim, z_tol, progress):
        from executor.packing import pack, preload
        from executor.sim import kernels

        n = self.fleet.n
        c = np.ascontiguousarray
        self.log_pack, views = pack((c(plan.ref_p, float), c(plan.slot, float), c(self.waypoints, float),
                                     np.full(n, float(plan.heading[0])), np.zeros(n), np.zeros(n),
                                     np.full(len(self.waypoints), np.inf), np.zeros(n)))
        self.hold, self.err_max, self.track_max, self.wp_min, self.err_last = views[3:8]
        hold_speed = config.heading_hold_frac * float(self.mission.reference_speed)
        s = self.state
        preload(kernels.log_step, 0, 0.0, np.zeros((n + self.fleet.m, 6)), 0, -1, hold_speed,
                self.log_pack[0], self.log_pack[3], s.members, s.uo_present, s.yaw, rec.rows())
        goal = self.waypoints[-1] if len(self.waypoints) else np.zeros(2)
        return pl.RecordStage(kernel=kernels.log_step, packed=self.log_pack, rec=rec, sim=sim,
                              schedule_stage=self.sched, plan=plan, config=config,
                              ids=self.fleet.ids, uo_ids=self.fleet.uo_ids,
                              hold_speed=hold_speed, goal=goal, z_tol=z_tol,
                              progress=progress, vessels=self.vessels is not None,
                              summary=lambda: self.summary(False, False, False, self.state.t,
                                                           {}).as_dict())

    # ------------------------------------------------------------------ loop and summary
    def loop(self, stop: _signals) -> Summary:
        from executor.pipeline import run_steps

        s = self.state
        s.uo_present = np.zeros(self.fleet.m, bool)
        loop0 = time.perf_counter()
        self.steps = run_steps(self.stages, s, self.plan.t.tolist(), lambda: stop.sig is not None)
        self.loop_wall = time.perf_counter() - loop0
        sig = stop.sig
        interrupted = sig is not None
        done = self.record.p
        completed = (done.completed or self.steps == len(self.plan.t)) and not interrupted
        goal = done.goal
        if completed and not done.completed and self.fleet.n:
            # ran to duration_s without settling (a steady disturbance can keep the error
            # above settle_tol_m): the goal counts when the RV is within goal_tol_m of it
            g = self.record.goal
            goal = (bool(np.hypot(s.A[s.rv, 0] - g[0], s.A[s.rv, 1] - g[1]) <= self.cfg.goal_tol_m)
                    or done.arrived)
        if sig is not None:
            self.rec.event(s.t, "interrupted", signal=int(sig))
        extra = {"loop_wall_time_s": self.loop_wall, "control_steps": self.steps,
                 "loop_us_per_control_step": 1e6 * self.loop_wall / max(1, self.steps),
                 "assembly_s": self.plan.t_assembled,
                 "corner_slowdown": self.plan.corner_slowdown,
                 "offset_smoothing_s": self.plan.offset_sigma_s,
                 "planarity_corrections": done.plane_fixes}
        if sig is not None:
            extra["signal"] = int(sig)
        summ = self.summary(completed, interrupted, goal and completed, s.t, extra)
        if not summ.ok and not interrupted:
            summ = replace(summ, details={**summ.details, "failures": self._failures(summ)})
        self.rec.event(s.t, "mission_end", completed=summ.completed, goal_reached=summ.goal_reached)
        return summ

    def _failures(self, summ: Summary) -> list[str]:
        reasons = []
        if summ.collisions:
            reasons.append(f"{summ.collisions} fleet collision(s)")
        if summ.danger_violations:
            reasons.append(f"{summ.danger_violations} danger-area "
                           f"entr{'y' if summ.danger_violations == 1 else 'ies'}")
        if not summ.goal_reached:
            reasons.append("goal not reached")
        return reasons

    def summary(self, completed: bool, interrupted: bool, goal: bool, t_sim: float,
                extra: dict) -> Summary:
        """The run's Summary now (periodic rewrites and the final one)."""
        n, ids, mon = self.fleet.n, self.fleet.ids, self.monitor
        err_max, err_last, track_max = self.err_max, self.err_last, self.track_max
        counts = self.rec.counts
        finite = n and np.isfinite(err_last).any()
        return Summary(
            completed=completed, interrupted=interrupted, goal_reached=goal,
            sim_time_s=round(t_sim, 6), wall_time_s=time.perf_counter() - self.wall0,
            min_separation_m=mon.min_separation_m,
            min_obstacle_clearance_m=mon.min_obstacle_clearance_m,
            min_vehicle_uo_gap_m=mon.min_vehicle_uo_gap_m,
            min_vehicle_obstacle_gap_m=mon.min_vehicle_obstacle_gap_m,
            danger_violations=mon.count, collisions=self.actuate.collisions,
            uo_contacts=self.actuate.uo_contacts,
            max_formation_error_m=float(np.nanmax(err_max)) if n and np.isfinite(err_max).any() else 0.0,
            final_formation_error_m=float(np.nanmax(err_last)) if finite else 0.0,
            waypoints_reached=int(np.sum(self.wp_min <= self.cfg.waypoint_tol_m)),
            waypoints_total=len(self.waypoints), out_dir=str(self.out),
            details={**self.base,
                     "max_formation_error_by_vehicle_m": {str(i): float(x) for i, x in zip(ids, err_max)},
                     "final_formation_error_by_vehicle_m": {str(i): float(x) for i, x in zip(ids, err_last)},
                     "level2": "on" if self.full else "off",
                     "max_slot_tracking_error_m": float(np.nanmax(track_max)) if n else 0.0,
                     "waypoint_min_distance_m": self.wp_min.tolist(),
                     "saturated_fraction": float(self.control.saturated_steps
                                                 / max(1, self.steps * n)),
                     "formation_switches": int(counts.get("formation_switch", 0)),
                     "evasions": int(counts.get("evasion_start", 0)),
                     "environment": (self.mission.environment.echo()
                                     if self.mission.environment is not None else None),
                     "comms": (self.mission.comms.echo()
                               if self.mission.comms is not None else None),
                     "max_message_age_s": (self.channel.max_age_s
                                           if self.channel is not None else 0.0),
                     "vehicle_models": [getattr(v, "model", "point") for v in self.mission.vehicles],
                     "max_sway_speed_mps": (self.vessels.max_sway
                                            if self.vessels is not None else 0.0),
                     "max_yaw_rate_rps": (self.vessels.max_yaw_rate
                                          if self.vessels is not None else 0.0),
                     **extra})

    def close(self) -> None:
        try:
            self.rec.close()
        finally:
            self.sim.close()
