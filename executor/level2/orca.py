"""``avoidance: orca``: optimal reciprocal collision avoidance (van den Berg, Guy, Lin and
Manocha, "Reciprocal n-body collision avoidance", ISRR 2009) on the formation controller's
command, through pyrvo (the RVO2 library's C++ ORCA, Python bindings).

A filter after the controller. Each controlled vehicle's *preferred velocity* is its
formation-tracking velocity, the velocity the controller's command u_nom would give it after
one control period: v_pref = v + u_nom * ``TAU``, TAU = dt (the control period). ORCA picks the
velocity closest to it outside every neighbour's (truncated) velocity obstacle, within
max_speed; the vehicle's command is the acceleration that reaches that velocity in TAU,
norm-clipped to max_accel: u = clip((v_orca - v) / TAU, max_accel). Where ORCA leaves the
preferred velocity unchanged the command is u_nom, bit for bit.

Agents. Every sensed object is an RVO2 agent of one simulator built once per run, updated in
place every step (positions, velocities, preferred velocities):

* **controlled members** are reciprocal agents at their own (broadcast) position and
  velocity. RVO2 gives each of two agents half of the avoidance (responsibility 1/2), as
  ORCA prescribes for agents running the same method.
* **UOs and vehicles that are not controlled members** (runaway, broken down, discarded,
  waiting) never react: they are *velocity-only* agents. Their position and velocity are set
  from the sensed position and the velocity estimate (``SensedObjects.v``, alpha-beta) every
  step, their own ORCA computation is switched off (max_neighbors 0) and its result is
  discarded, so each moves at its estimated velocity. pyrvo has no per-agent responsibility:
  a controlled vehicle still plans to take only half of the avoidance of such an agent. The
  filter runs again every control step from the vehicle's actual velocity, so the half-step
  repeats; its fixed point is the boundary of the velocity obstacle itself, reached at the
  acceleration limit (a velocity change of max_accel x dt per step; the half-step only slows
  the last max_accel x dt of it). That is the documented modelling of non-reacting objects.
* Objects that leave (a vehicle out of the world) or have not yet appeared (UOs before their
  spawn) keep their agents, parked far outside every neighbour distance (RVO2 cannot remove
  one agent); a new object id adds an agent.

The map: every obstacle is an RVO2 static obstacle (a polygon as it is, a box by its
corners, a circle by its circumscribed ``CIRCLE_SIDES``-gon, so the polygon contains the
circle), and the map bounds a "negative" obstacle (the bounding rectangle, clockwise).

Parameters (module constants; docs/design.md explains them):

* neighbour distance = the vehicle's sensing_range; max neighbours = every agent.
* time horizon ``TIME_HORIZON_S`` = 3 s (the predictive policy's horizon) for agents,
  ``TIME_HORIZON_OBST_S`` = 2 s for the map.
* agent radius: a vehicle's danger_radius + ``MARGIN_M`` (0.10 m); a UO's body radius. The
  combined radius of a vehicle and a UO is then the safety monitor's danger bound (danger_i
  + radius_j) plus the margin, that of two vehicles danger_i + danger_j + 2 margin (above
  either's danger bound), and a vehicle keeps its danger radius + margin from the map
  (executor/sim/safety.py): keeping ORCA's separation keeps the danger areas clear.
* max_speed: the vehicle's max_speed.

Deadlocks: exactly head-on, the nearest exit from a truncated velocity obstacle is its
cut-off circle (braking), and the vehicle would back off in front of the object for as long
as it comes. A vehicle with a neighbour on a collision course within the horizon also turns
to starboard first (executor/level2/deadlock.py, shared with ``cbf``; ``deadlock=False`` gives
plain ORCA).

Cost: pyrvo has per-agent calls only, so a step costs about four binding calls per agent
plus one ``do_step`` (kd-trees over agents and obstacles, one small LP per agent).
Limitations: ORCA assumes velocities change at once; the acceleration limit delays them
(the horizon covers it at the UO speeds of the tests). RVO2 works in float32. pyrvo's
responsibility for non-reacting agents is 1/2 (above).
"""

from __future__ import annotations

import math

import numpy as np

from executor.level2.deadlock import collision_course, sensed_rows, starboard_push
from executor.level2.policy import FleetView, PolicyContext, PolicyOutput, SensedObjects, register_policy
from executor.level2.reactions import Reactions

__all__ = ["OrcaPolicy", "map_polygons", "TAU_STEPS", "TIME_HORIZON_S", "TIME_HORIZON_OBST_S",
           "MARGIN_M", "CIRCLE_SIDES"]

#: The preferred velocity looks this many control periods ahead: v_pref = v + u_nom TAU,
#: TAU = TAU_STEPS dt (one period: the velocity the controller's command gives next).
TAU_STEPS = 1
#: ORCA time horizon for agents [s] (the predictive policy's 3 s;
#: tests/level2/test_baselines_runs.py: head-on and crossing UOs kept clear).
TIME_HORIZON_S = 3.0
#: ORCA time horizon for the map's obstacles [s] (braking from max_speed at max_accel takes
#: 1.3 s for the default vehicle).
TIME_HORIZON_OBST_S = 2.0
#: Agent radius of a vehicle = danger_radius + this [m] (tests/level2/test_baselines_runs.py).
MARGIN_M = 0.10
#: A circle obstacle becomes its circumscribed polygon of this many sides.
CIRCLE_SIDES = 16
#: Parked agents sit this far out [m], this far apart [m] (beyond every neighbour distance).
PARK_AT_M = 1.0e6
PARK_STEP_M = 1.0e3


def map_polygons(mp) -> list[np.ndarray]:
    """The map as RVO2 obstacles.

    Parameters
    ----------
    mp : formats.maps.Map (its ``obstacles`` and ``bounds``; either may be missing).

    Returns
    -------
    list of (K, 2) float vertex arrays [m]: one per obstacle in map order, counter-clockwise
    (circles circumscribed by ``CIRCLE_SIDES``-gons), then the bounds, clockwise (RVO2's
    negative obstacle: agents stay inside) when the map has bounds.
    """
    out: list[np.ndarray] = []
    for ob in getattr(mp, "obstacles", ()) or ():
        if ob.kind == "circle":
            ang = 2.0 * math.pi * np.arange(CIRCLE_SIDES) / CIRCLE_SIDES
            rr = float(ob.radius) / math.cos(math.pi / CIRCLE_SIDES)
            out.append(np.column_stack([ob.center[0] + rr * np.cos(ang),
                                        ob.center[1] + rr * np.sin(ang)]))
        else:
            out.append(np.asarray(ob.vertices, float))
    b = getattr(mp, "bounds", None)
    if b is not None:
        x0, y0, x1, y1 = (float(c) for c in b)
        out.append(np.array([[x0, y0], [x0, y1], [x1, y1], [x1, y0]]))
    return out


class OrcaPolicy:
    """ORCA on the formation controller's command (``avoidance: orca``; the module docstring
    states the method and every parameter).

    Parameters
    ----------
    ctx : PolicyContext.
    time_horizon, time_horizon_obst : [s]; margin : [m], added to the danger radius;
    deadlock : apply the starboard rule (executor/level2/deadlock.py; False: plain ORCA).
    """

    name = "orca"
    uses_velocities = True
    mixes_feed_forward = False

    def __init__(self, ctx: PolicyContext, *, time_horizon: float = TIME_HORIZON_S,
                 time_horizon_obst: float = TIME_HORIZON_OBST_S, margin: float = MARGIN_M,
                 deadlock: bool = True) -> None:
        from pyrvo import RVOSimulator

        self.ctx = ctx
        self.deadlock = bool(deadlock)
        self.tau = TAU_STEPS * float(ctx.dt)
        self.time_horizon = float(time_horizon)
        self.time_horizon_obst = float(time_horizon_obst)
        self.margin = float(margin)
        self.sim = RVOSimulator()
        self.sim.set_time_step(float(ctx.dt))
        # defaults: a parked, passive agent (no neighbours, no speed)
        self.sim.set_agent_defaults(1.0, 0, self.time_horizon, self.time_horizon_obst, 0.01, 0.0)
        mp = getattr(ctx.mission, "map", None)
        if mp is not None:
            for poly in map_polygons(mp):
                self.sim.add_obstacle([(float(x), float(y)) for x, y in poly])
        self.sim.process_obstacles()
        self._agent: dict[int, int] = {}          # object id -> agent number
        #: agent -> (0 parked | 1 passive | 2 controlled, its max_neighbors when controlled)
        self._mode: dict[int, tuple[int, int]] = {}
        self._present: set[int] = set()
        #: diagnostics of the last filter call: vehicles whose velocity ORCA changed
        self.last: dict = {}

    # ------------------------------------------------------------------ Level 2 hooks

    def react(self, fleet: FleetView, objects: SensedObjects) -> PolicyOutput:
        """No reaction terms: ORCA acts on the command (``filter``).

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses (velocities included).

        Returns
        -------
        PolicyOutput with empty 2-D reactions, no events.
        """
        return PolicyOutput(Reactions.empty(2))

    def filter(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray | None:
        """The controlled vehicles' commands towards their ORCA velocities.

        Records its diagnostics in ``self.last``.

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses (velocities included).
        u : (N, 2) float array [m/s^2], the formation controller's commands (u_nom).

        Returns
        -------
        (N, 2) float array [m/s^2]: ``u`` after the starboard rule, with the rows of the
        vehicles whose velocity ORCA changed replaced; None when ORCA changes no preferred
        velocity and the starboard rule pushed no one.
        """
        c = self.ctx
        ctrl = fleet.controlled
        self.last = {"changed": 0, "starboard": 0}
        if not ctrl.any():
            return None
        u = np.asarray(u, float)
        if self.deadlock:
            u = self._starboard(fleet, objects, u)
        v_pref = fleet.v + u * self.tau
        agents = self._update_agents(fleet, objects, v_pref)
        self.sim.do_step()
        rows = np.flatnonzero(ctrl)
        got = np.array([self.sim.get_agent_velocity(agents[int(k)]).to_tuple() for k in rows],
                       float).reshape(-1, 2)
        same = np.all(got == v_pref[rows].astype(np.float32).astype(float), axis=1)
        same |= ~np.isfinite(got).all(axis=1)            # degenerate geometry: keep u_nom
        if same.all():
            return u if self.last.get("starboard") else None
        ch = rows[~same]
        a = (got[~same] - fleet.v[ch]) / self.tau
        an = np.hypot(a[:, 0], a[:, 1])
        a *= np.minimum(1.0, c.max_accel[ch] / np.maximum(an, 1e-300))[:, None]
        out = u.copy()
        out[ch] = a
        self.last["changed"] = int(len(ch))
        return out

    def _starboard(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray:
        """The starboard rule (executor/level2/deadlock.py): u plus the push of every
        controlled vehicle with a neighbour on a collision course within the time horizon
        (closest approach inside the combined radius), norm-clipped to max_accel."""
        c = self.ctx
        ctrl = np.flatnonzero(fleet.controlled)
        m = len(objects.ids)
        if not m:
            return u
        I, J, ovj, dp, dv = sensed_rows(fleet.p, fleet.v, ctrl, objects, c.sensing_range)
        rj = np.where(ovj >= 0, c.danger_radius[np.maximum(ovj, 0)] + self.margin,
                      np.asarray(objects.radius, float)[J])
        R = c.danger_radius[I] + self.margin + rj
        on = collision_course(dp, dv, R, self.time_horizon)
        if not on.any():
            return u
        self.last["starboard"] = int(np.unique(I[on]).size)
        out = u + starboard_push(len(c.ids), I, dv, on, c.max_accel)
        on_n = np.hypot(out[:, 0], out[:, 1])
        return out * np.minimum(1.0, c.max_accel / np.maximum(on_n, 1e-300))[:, None]

    # ------------------------------------------------------------------ the agents

    def _update_agents(self, fleet: FleetView, objects: SensedObjects,
                       v_pref: np.ndarray) -> dict[int, int]:
        """Set every agent for this step; returns vehicle row -> agent number of the
        controlled vehicles."""
        sim = self.sim
        ids = [int(x) for x in objects.ids.tolist()]
        ov = np.asarray(objects.vehicle, np.intp)
        ctrl = fleet.controlled
        v_obj = np.zeros((len(ids), 2)) if objects.v is None else objects.v
        for oid in ids:
            if oid not in self._agent:
                self._agent[oid] = sim.add_agent((PARK_AT_M, PARK_AT_M))
                self._mode[self._agent[oid]] = (0, 0)
        n_agents = len(self._agent)
        mine: dict[int, int] = {}
        present = set()
        for j, oid in enumerate(ids):
            a = self._agent[oid]
            present.add(oid)
            r = int(ov[j])
            if r >= 0 and ctrl[r]:
                mine[r] = a
                mode = 2
                p, vel, pref = fleet.p[r], fleet.v[r], v_pref[r]
            else:
                mode = 1
                p, vel = objects.p[j], v_obj[j]
                pref = vel
            if self._mode[a] != (mode, n_agents if mode == 2 else 0):
                self._set_mode(a, mode, r, float(objects.radius[j]), n_agents)
            sim.set_agent_position(a, (float(p[0]), float(p[1])))
            sim.set_agent_velocity(a, (float(vel[0]), float(vel[1])))
            sim.set_agent_pref_velocity(a, (float(pref[0]), float(pref[1])))
        for oid in self._present - present:       # gone: park it
            a = self._agent[oid]
            self._set_mode(a, 0, -1, 0.01, n_agents)
            sim.set_agent_position(a, (PARK_AT_M + PARK_STEP_M * a, PARK_AT_M))
            sim.set_agent_velocity(a, (0.0, 0.0))
            sim.set_agent_pref_velocity(a, (0.0, 0.0))
        self._present = present
        return mine

    def _set_mode(self, a: int, mode: int, row: int, radius: float, n_agents: int) -> None:
        """Agent a becomes parked (0), passive (1: moves at its set velocity) or controlled (2:
        an ORCA agent for vehicle ``row``)."""
        c, sim = self.ctx, self.sim
        if mode == 2:
            sim.set_agent_max_neighbors(a, n_agents)
            sim.set_agent_neighbor_dist(a, float(c.sensing_range[row]))
            sim.set_agent_radius(a, float(c.danger_radius[row]) + self.margin)
            sim.set_agent_max_speed(a, float(c.max_speed[row]))
        else:
            sim.set_agent_max_neighbors(a, 0)
            sim.set_agent_neighbor_dist(a, 1.0)
            rad = (float(c.danger_radius[row]) + self.margin) if row >= 0 else radius
            sim.set_agent_radius(a, rad if mode == 1 else 0.01)
            sim.set_agent_max_speed(a, 0.0)
        self._mode[a] = (mode, n_agents if mode == 2 else 0)


register_policy("orca", OrcaPolicy)
