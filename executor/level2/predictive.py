"""``avoidance: predictive`` (the default): the predictive extension of Algorithms 1/2 and
the last-resort evasion.

Velocities of sensed objects (broadcast by members, estimated for the others) give each
vehicle-object pair a predicted closest approach; a reaction starts when the predicted miss
within the horizon falls inside the alert radius x (1 + margin) (hysteresis to a wider gap)
and side-steps the vehicle across the relative motion, fed forward so it happens in time.
Between two controlled members the paper's rule applies, unless a member is far off its
formation velocity. Vehicles whose side-steps cancel pick one velocity instead (squeezes).
Under all of it, the last-resort evasion (executor/level2/evasion.py) overrides the
controller of a vehicle in imminent danger. docs/design.md explains each choice.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from executor.level2.evasion import EVADE_HOLD_M, EVADE_HORIZON_S, EVADE_MAP_TRIGGER_M, EVADE_MARGIN_M
from executor.level2.obstacles import (
    SIDESTEP_LENGTH_COST,
    SIDESTEP_MARGIN_M,
    SIDESTEP_RAY_STEP_M,
    ObstacleField,
)
from executor.level2.policy import FleetView, PolicyContext, PolicyOutput, SensedObjects, register_policy
from executor.level2.reactions import DEFAULT_PREDICTIVE, PredictiveParams, Reactions

__all__ = ["PredictivePolicy", "prediction_velocity", "resolve_squeezes"]

#: Predictive mode hysteresis: a reaction starts when the predicted miss distance is below
#: r_V (1 + margin) and holds (aiming at the wider gap) until it is r_V (1 + margin + this).
HOLD_MARGIN = 0.10
#: Predictive mode with ``v_ref``: the largest speed relative to the formation a dodging
#: vehicle may keep undamped [m/s] (above the 1.5 m/s UO design speed).
DODGE_SPEED_MPS = 2.0
#: Below this nominal speed [m/s] the formation counts as stopped (prediction velocity).
MOVING_SPEED_MPS = 0.2
#: While the formation is stopped, a vehicle's own deviation from it enters the prediction
#: up to this speed [m/s] (see ``prediction_velocity``).
STOPPED_DEVIATION_MPS = 0.5
#: Squeeze resolution: candidate velocity changes [m/s] (16 directions each), the
#: acceleration assumed to reach one [m/s^2], the lead time of the desired point [s] and
#: the cost of a velocity change per (m/s)^2 relative to a squared gap deficit x 10.
#: SQUEEZE_ACCEL is what the controller delivers towards a squeeze point (its reference
#: governor keeps the error in the linear range), not max_accel; these values give the
#: fewest entries over bench/level2_scale_bench.py's seeds (docs/validation.md).
SQUEEZE_SPEEDS_MPS = (0.5, 1.0, 1.5, 2.0)
SQUEEZE_ACCEL = 0.4
SQUEEZE_LEAD_S = 0.75
SQUEEZE_SPEED_COST = 0.05
#: A vehicle's side-steps count as a squeeze when their weighted sum is shorter than this
#: fraction of the sum of their weighted lengths (they cancel in the weighted mean).
SQUEEZE_CANCEL = 0.5
#: A held squeeze keeps its velocity change unless it costs more than SQUEEZE_SWITCH x the
#: cheapest plus SQUEEZE_SWITCH_ABS (costs in m^2, see ``resolve_squeezes``).
SQUEEZE_SWITCH = 1.25
SQUEEZE_SWITCH_ABS = 0.02
#: A controlled member whose velocity differs from its formation velocity (v_ref) by more
#: than this [m/s] — dodging, squeezed or racing back to its slot — is predicted by the
#: others like a non-cooperative object (predictive mode). Under the paper's rule alone its
#: neighbours see it only inside their alert circle, too late at 8 m spacing
#: (bench/level2_scale_bench.py).
DODGING_MPS = 0.5
#: Feed-forward of a predictive reaction (mixed with the plan's by weight in the control
#: stage): the side-step s (desired point - p_i) is asked for at min(REACT_ACCEL_FRAC
#: max_accel, 2 |s| / T^2) along s, T = max(REACT_T_FRAC t_ca, REACT_T_MIN_S): done by a
#: fraction of the time left to the closest approach. The feedback alone cannot deliver it
#: (the desired point moves with the vehicle, and the reference governor keeps the error in
#: its linear range). Chosen over bench/level2_scale_bench.py's seeds and the 20-vehicle
#: scenario of tests/scenarios: dense-traffic outcomes are not monotonic in these gains.
REACT_ACCEL_FRAC = 0.6
REACT_T_FRAC = 0.7
REACT_T_MIN_S = 0.25
#: Squeeze resolution near the map: cost of a candidate's map deficit (how far its predicted
#: path cuts into danger_radius + SIDESTEP_MARGIN_M of an obstacle or bound) per m^2, 10x the
#: intruders' gap deficits (10 per m^2): the map is kept first
#: (tests/level2/test_obstacles.py ``test_squeeze_keeps_off_the_wall``).
SQUEEZE_OBSTACLE_COST = 100.0
#: A quiet step's reach is this much wider than the pair searches' [m]: no reaction can
#: arise on a step no object is within it (executor/level2/kernels.py ``policy_prelude``).
QUIET_EPS_M = 1e-6

_NO_KEYS = np.zeros(0, np.int64)
_NO_ACCEL = np.zeros((0, 2))
_NO_SQUEEZES = (_NO_KEYS, _NO_ACCEL)       # no held squeeze (rows, velocities)


def prediction_velocity(v: np.ndarray, v_ref: np.ndarray) -> np.ndarray:
    """(N, 2) velocities [m/s] the predictive extension assumes for the vehicles.

    The nominal velocity ``v_ref`` plus the vehicle's own deviation from it across the
    formation's direction of motion (a side-step under way is seen); the deviation along it
    is dropped: with the actual velocity, a vehicle dodging along the track matches the
    intruder's speed, which turns the relative motion sideways and asks for more of the same
    dodge. While the formation is stopped (|v_ref| <=
    ``MOVING_SPEED_MPS``) the deviation is kept up to ``STOPPED_DEVIATION_MPS``.

    Parameters
    ----------
    v : (N, 2) float array [m/s], the vehicles' velocities.
    v_ref : (2,) or (N, 2) float array [m/s], the formation's desired velocity of each
        vehicle (broadcast to ``v``'s shape).

    Returns
    -------
    (N, 2) float array [m/s], the velocities to predict the vehicles with.
    """
    from executor.level2 import kernels as k

    v = np.ascontiguousarray(v, float)
    vr = np.asarray(v_ref, float)
    if vr.shape != v.shape:
        vr = np.array(np.broadcast_to(vr, v.shape))
    return k._prediction_velocity(v, np.ascontiguousarray(vr), MOVING_SPEED_MPS,
                                 STOPPED_DEVIATION_MPS)


def resolve_squeezes(r: Reactions, p: np.ndarray, v: np.ndarray, p_obj: np.ndarray,
                     v_obj: np.ndarray, predictive: np.ndarray, alert_radius: np.ndarray,
                     params: PredictiveParams, held: dict[int, np.ndarray] | None = None,
                     v_ref: np.ndarray | None = None, obstacles: tuple | None = None,
                     blocked: list | None = None, turn_rate: np.ndarray | None = None,
                     vmax: np.ndarray | None = None) -> Reactions:
    """One common desired point for a vehicle whose predictive side-steps conflict.

    A weighted mean of two side-steps pointing apart (two intruders passing on opposite
    sides) cancels, and the vehicle would stay in the squeeze. For every vehicle with at
    least two ``predictive`` reactions that point apart and cancel (``kernels._is_squeeze``), a
    velocity u is chosen: the formation velocity ``v_ref`` ("none") or ``v_ref`` plus one of
    ``SQUEEZE_SPEEDS_MPS`` x 16 directions, reached from the current velocity at
    ``SQUEEZE_ACCEL``, each intruder keeping its estimated velocity; cost = 10 x the squared
    gap deficits (gap r_V (1 + margin) minus the smallest predicted distance) +
    ``SQUEEZE_SPEED_COST`` |u - v_ref|^2 (+ the map's, below); the first minimum wins.
    Its reactions then aim at p_i + (u - v_i) ``SQUEEZE_LEAD_S``, the gap point moving at
    u (weights unchanged). Candidates are anchored at v_ref, so a squeeze never takes a
    vehicle more than max(``SQUEEZE_SPEEDS_MPS``) off its formation velocity.

    With ``held`` (vehicle row -> (2,) velocity u [m/s], kept by the caller across steps) a
    squeeze, once entered, is kept while the vehicle has two predictive reactions, without
    the entry test, and its velocity too unless it costs more than ``SQUEEZE_SWITCH`` x the
    cheapest + ``SQUEEZE_SWITCH_ABS``; it ends when the cheapest is "none" (without the
    hold the desired point flips between the squeeze and the separate side-steps).

    Parameters
    ----------
    r : the step's reactions (object rows ``r.j`` index ``p_obj`` / ``v_obj``).
    p, v : (N, 2) float [m], [m/s], vehicle positions and velocities.
    p_obj, v_obj : (M, 2) float [m], [m/s], sensed object positions and estimated velocities.
    predictive : (K,) bool, the predictive reactions among ``r``.
    alert_radius : (N,) float [m]. params : PredictiveParams (horizon, margin).
    held : dict vehicle row -> (2,) float [m/s], the held squeezes (updated in place), or
        None (no hold).
    v_ref : (2,) or (N, 2) float [m/s], the formation velocity of each vehicle (optional;
        without it the candidates are taken about the current velocity).
    obstacles : (ObstacleField, near, danger (N,)) or None: a vehicle with map elements near
        also pays ``SQUEEZE_OBSTACLE_COST`` x its map deficit^2 per candidate, the largest
        amount by which its path relative to the formation's motion comes closer to an
        element than danger_i + ``SIDESTEP_MARGIN_M`` (the map weighs 10x the intruders).
    blocked : list or None; a squeezed vehicle whose chosen candidate cuts into the map
        margin, or keeps a gap deficit while the map costs some candidate, appends (i, k, e):
        the reaction k with the largest deficit and the nearest element e.
    turn_rate, vmax : (N,) float [rad/s], [m/s] or None (default: point vehicles). A vessel
        (turn_rate > 0) reaches a candidate with its course turning at turn_rate and its
        speed changing at ``SQUEEZE_ACCEL``, forward only (``kernels.vessel_reach_path``);
        a candidate faster than its vmax is out of reach.

    Returns
    -------
    Reactions, ``r`` with ``disp`` [m] and ``target_v`` [m/s] of the squeezed vehicles'
    reactions replaced (aiming at the gap point moving at u); ``r`` itself when no vehicle
    is squeezed. ``held`` is updated in place with this step's squeezes.
    """
    from executor.level2 import kernels as k
    from executor.level2.step import MODE_PREDICTIVE, new_config, vehicle_records

    f64 = k.as_f64
    n, K, m = len(p), len(r), len(p_obj)
    rows, held_u = _held_arrays(held)
    base = v if v_ref is None else np.broadcast_to(np.asarray(v_ref, float), v.shape)
    if obstacles is not None:
        fld, (ost, oel, odist), dang = obstacles
        E, mp = fld.E, (np.ascontiguousarray(ost, np.int64), np.ascontiguousarray(oel, np.int64),
                        f64(odist, (len(odist),)))
        danger = f64(dang, (n,))
    else:
        E, mp = np.zeros((0, 6)), (np.zeros(n + 1, np.int64), _NO_KEYS, np.zeros(0))
        danger = np.zeros(n)
    cfg = new_config(MODE_PREDICTIVE, uses_velocities=True)
    c = cfg[0]
    for name, value in (("squeeze_margin", params.margin),
                        ("squeeze_times", _squeeze_times(float(params.horizon_s))),
                        ("squeeze_candidates", _SQUEEZE_CANDIDATES),
                        ("sidestep_margin", SIDESTEP_MARGIN_M), ("squeeze_lead", SQUEEZE_LEAD_S),
                        ("squeeze_accel", SQUEEZE_ACCEL), ("squeeze_speed_cost", SQUEEZE_SPEED_COST),
                        ("squeeze_switch", SQUEEZE_SWITCH),
                        ("squeeze_switch_abs", SQUEEZE_SWITCH_ABS),
                        ("squeeze_cancel", SQUEEZE_CANCEL),
                        ("squeeze_map_cost", SQUEEZE_OBSTACLE_COST)):
        c[name] = value
    alert = f64(alert_radius, (n,))
    veh = vehicle_records(alert, danger, np.zeros(n), np.zeros(n))
    if turn_rate is not None:
        veh["turn_rate"] = f64(turn_rate, (n,))
        veh["vmax"] = f64(vmax if vmax is not None else np.inf, (n,))
    disp, target_v, changed, hr, hu, blk = k.squeeze_points(
        np.ascontiguousarray(r.i, np.int64), np.ascontiguousarray(r.j, np.int64),
        f64(r.target, (K, 2)), f64(r.disp, (K, 2)), f64(r.w, (K,)), f64(r.target_v, (K, 2)),
        np.ascontiguousarray(predictive, bool), f64(p, (n, 2)), f64(v, (n, 2)),
        f64(p_obj, (m, 2)), f64(v_obj, (m, 2)), f64(base, (n, 2)), rows, held_u,
        obstacles is not None, np.ascontiguousarray(E, float), *mp, veh, c)
    if held is not None:
        held.clear()
        held.update({int(a): hu[q].copy() for q, a in enumerate(hr.tolist())})
    if blocked is not None:
        blocked.extend((int(a), int(kk), int(e)) for a, kk, e in blk.tolist())
    return replace(r, disp=disp, target_v=target_v) if changed else r


def _held_arrays(held: dict[int, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    """Held squeezes (vehicle row -> velocity) as (rows (H,) int64 ascending, (H, 2))."""
    if not held:
        return _NO_SQUEEZES
    rows = np.array(sorted(held), np.int64)
    return rows, np.array([held[int(a)] for a in rows], float).reshape(-1, 2)


def _squeeze_times(horizon: float) -> np.ndarray:
    """The squeeze's sample times over the horizon (31, 0 to ``horizon`` [s])."""
    tg = _TIMES.get(horizon)
    if tg is None:
        tg = _TIMES.setdefault(horizon, np.linspace(0.0, horizon, 31))
    return tg


_TIMES: dict[float, np.ndarray] = {}
#: the squeeze's candidate velocity changes [m/s]: none, then SQUEEZE_SPEEDS_MPS x 16
#: directions
_SQUEEZE_CANDIDATES = np.ascontiguousarray(np.vstack(
    [np.zeros((1, 2))] + [s * np.column_stack([np.cos(d), np.sin(d)]) for s in SQUEEZE_SPEEDS_MPS
                          for d in [np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)]]))


class PredictivePolicy:
    """The predictive extension and the last-resort evasion (``avoidance: predictive``).

    Parameters
    ----------
    ctx : the run's PolicyContext.
    params : tuning of the predictive extension.
    cooperative_rule : how a controlled vehicle reacts to another controlled member: "paper"
        (Algorithm 1: only inside the alert area, held at its boundary; default) or
        "predictive" (as to a UO; cascades through dense formations).
    cooperative_weight : weight of those member-member reactions (formation edges weigh 1;
        1 is the paper's, too weak against a neighbour pushed by a UO reaction of up to 30).
    cooperative_radius : their trigger radius as a multiple of r_Vi.
    resolve_squeezes : apply ``resolve_squeezes`` (one sampled velocity change for a vehicle
        whose side-steps cancel) to every vehicle no other member reacts to. A vehicle others
        follow (the RV of a leader-follower star) is left out: its velocity change drags
        every follower along (the 20-vehicle scenario's RV, tests/level2).
    evasion : run the last-resort evasion (executor/level2/evasion.py): a controlled vehicle
        in imminent danger its controller does not prevent leaves the controller (events
        evasion_start / evasion_end).

    The mission's map (obstacles and bounds, executor/level2/obstacles.py) is static to the
    side-steps, the squeezes and the evasion: only vehicles within reach of an element are
    checked; a step the map blocks is another step (event ``sidestep_blocked``), an evasion
    that cannot keep both the map and an object clear prefers the map's margin
    (``EVADE_OBSTACLE_WEIGHT``; event ``evasion_blocked``).
    """

    name = "predictive"
    uses_velocities = True
    mixes_feed_forward = True
    filters = False

    def __init__(self, ctx: PolicyContext, params: PredictiveParams = DEFAULT_PREDICTIVE, *,
                 cooperative_rule: str = "paper", cooperative_weight: float = 4.0,
                 cooperative_radius: float = 1.0, resolve_squeezes: bool = True,
                 evasion: bool = True) -> None:
        self.ctx = ctx
        self.params = params
        self.cooperative_rule = cooperative_rule
        self.cooperative_weight = float(cooperative_weight)
        self.cooperative_radius = float(cooperative_radius)
        self.resolve_squeezes = bool(resolve_squeezes)
        self.evasion = bool(evasion)
        n = len(ctx.ids)
        self._params_hold = replace(params, margin=params.margin + HOLD_MARGIN)
        self._evading = np.zeros(n, bool)           # read by the compiled step, kept in place
        self._evading_any = False                    # self._evading.any()
        self._vessel_hold = None                     # the vessels' last manoeuvres
        if ctx.vessels is not None and len(ctx.vessels.rows):
            from executor.level2.vessel_evasion import ManoeuvreHold
            self._vessel_hold = ManoeuvreHold(n)
        self._v_prev: np.ndarray | None = None     # velocities at the previous step
        self._t_prev = 0.0
        # the map as static objects for the side-step, the squeezes and the evasion
        mp = getattr(ctx.mission, "map", None)
        self.obstacle_field = (ObstacleField.from_map(mp)
                               if mp is not None and getattr(mp, "bounds", None) is not None
                               else None)
        self._evasion_blocked = np.zeros(n, bool)    # reported during the current evasion

    def configure(self, c: Any, veh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fill the compiled step's records with this policy's tuning.

        Parameters
        ----------
        c : a ``step.CONFIG`` record (its mode and run-wide fields already set).
        veh : (N,) ``step.VEHICLE`` rows; their ``hold_gap`` is set here.

        Returns
        -------
        (E, evading): the map's element table (L, 6) and the (N,) bool evading rows the
        step reads (updated in place by the evasion).
        """
        p, hp, fld = self.params, self._params_hold, self.obstacle_field
        veh["hold_gap"] = self.ctx.alert_radius * (1.0 + hp.margin)
        ves = self.ctx.vessels
        if ves is not None:
            # a vessel's squeeze candidates are reached the way it can: its course turns at
            # the hull's rate at the reference speed, forward only, up to its speed limit
            speed = float(self.ctx.mission.reference_speed)
            for row, m in zip(np.asarray(ves.rows).tolist(), ves.models):
                r = m.reach(speed)
                if not r.holonomic:
                    veh["turn_rate"][row] = r.turn_rate
                    veh["vmax"][row] = self.ctx.max_speed[row]
        for name, value in (
                ("evasion", self.evasion), ("paper_rule", self.cooperative_rule == "paper"),
                ("resolve_squeezes", self.resolve_squeezes),
                ("map_kind", 0 if fld is None else (2 if fld.n_obstacles else 1)),
                ("bounds", fld.bounds if fld is not None else (0.0,) * 4),
                ("horizon_s", p.horizon_s), ("hold_factor", 1.0 + hp.margin),
                ("trigger_factor", 1.0 + p.margin), ("full_depth", hp.full_depth),
                ("w_min", hp.w_min), ("w_span", hp.w_max - hp.w_min), ("retreat", hp.retreat),
                ("dodging_mps", DODGING_MPS), ("dodge_mps", DODGE_SPEED_MPS),
                ("moving_speed", MOVING_SPEED_MPS), ("stopped_deviation", STOPPED_DEVIATION_MPS),
                ("coop_radius", self.cooperative_radius),
                ("coop_weight", self.cooperative_weight), ("quiet_eps", QUIET_EPS_M),
                ("sidestep_margin", SIDESTEP_MARGIN_M), ("ray_step", SIDESTEP_RAY_STEP_M),
                ("length_cost", SIDESTEP_LENGTH_COST), ("accel_frac", REACT_ACCEL_FRAC),
                ("t_frac", REACT_T_FRAC), ("t_min", REACT_T_MIN_S),
                ("evade_horizon", self._evade_horizon()), ("evade_margin", EVADE_MARGIN_M),
                ("evade_hold", EVADE_HOLD_M), ("evade_map_trigger", EVADE_MAP_TRIGGER_M),
                ("squeeze_margin", p.margin), ("squeeze_speed", max(SQUEEZE_SPEEDS_MPS)),
                ("squeeze_lead", SQUEEZE_LEAD_S), ("squeeze_accel", SQUEEZE_ACCEL),
                ("squeeze_speed_cost", SQUEEZE_SPEED_COST), ("squeeze_switch", SQUEEZE_SWITCH),
                ("squeeze_switch_abs", SQUEEZE_SWITCH_ABS), ("squeeze_cancel", SQUEEZE_CANCEL),
                ("squeeze_map_cost", SQUEEZE_OBSTACLE_COST),
                ("squeeze_times", _squeeze_times(float(p.horizon_s))),
                ("squeeze_candidates", _SQUEEZE_CANDIDATES)):
            c[name] = value
        E = fld.E if fld is not None else np.zeros((0, 6))
        return E, self._evading

    def _evade_horizon(self) -> float:
        """The compiled step's evasion horizon [s] (its trigger gate and the reach of the
        pairs and map elements it hands over): the vessels' when the fleet has any
        (executor/level2/vessel_evasion.py)."""
        ves = self.ctx.vessels
        if ves is None or not len(ves.rows):
            return EVADE_HORIZON_S
        from executor.level2.vessel_evasion import VESSEL_EVADE_HORIZON_S

        return max(EVADE_HORIZON_S, VESSEL_EVADE_HORIZON_S)

    def finish(self, fleet: FleetView, objects: SensedObjects, reactions: Reactions,
               coupled: np.ndarray, accel: np.ndarray, near: tuple | None, evade: bool,
               blocked: np.ndarray) -> PolicyOutput:
        """What the compiled step leaves to Python: a ``sidestep_blocked`` event for each
        pair the map newly blocks, and the last-resort evasion.

        Parameters
        ----------
        fleet, objects : this step's fleet and sensed objects.
        reactions : the step's reactions (before the certificate when one is due).
        coupled : (M,) int, the coupling the step gave each object. accel : (K, 2) float
            [m/s^2], the reactions' feed-forward.
        near : the map's elements near each vehicle (``ObstacleField.near``'s form) when one
            is within reach and the evasion runs, else None. evade : the evasion runs.
        blocked : (B, 3) int64 rows (vehicle row, object id, element) of the pairs whose
            side-step or squeeze the map blocks now and did not before.

        Returns
        -------
        PolicyOutput with the evasion's overrides and resets and the events.
        """
        events: list[dict] = []
        if len(blocked):
            assert self.obstacle_field is not None   # only the map blocks
            ids = self.ctx.ids
            for a, oid, e in sorted(blocked.tolist(), key=lambda b: (ids[b[0]], b[1])):
                events.append({"t": fleet.t, "type": "sidestep_blocked", "vehicle": ids[a],
                               "object": oid,
                               "obstacle": self.obstacle_field.label_text(e)})
        override = reset = None
        if evade:
            override, reset = self._evade(fleet, objects, near, events)
        else:
            self.after_step(fleet.t, fleet.v)
        return PolicyOutput(reactions, coupled=coupled, accel=accel, override=override,
                            reset=reset, events=events)

    def after_step(self, t: float, v: np.ndarray) -> None:
        """A step without evasion: keep its velocities (the evasion's current acceleration
        is differentiated from them).

        Parameters
        ----------
        t : float [s]. v : (N, 2) float [m/s], the vehicles' velocities.
        """
        if not self.evasion:
            return
        vp = self._v_prev
        if vp is not None and vp.shape == v.shape:
            vp[...] = v
        else:
            self._v_prev = v.copy()
        self._t_prev = t

    def _evade(self, fleet: FleetView, objects: SensedObjects, near, events: list[dict]):
        """The last-resort evasion: (N, 2) overrides (NaN rows: none) and the vehicles whose
        evasion ended (their controller restarts); evasion_start / _end / _blocked events."""
        from executor.level2.evasion import evasion_accel

        assert objects.v is not None
        c, t, v, n = self.ctx, fleet.t, fleet.v, len(self.ctx.ids)
        # each vehicle's current acceleration, from its velocity one step ago
        a_now = (np.zeros_like(v) if self._v_prev is None
                 else (v - self._v_prev) / max(t - self._t_prev, 1e-9))
        self.after_step(t, v)
        info = np.full((n, 3), -1, np.int64) if near is not None else None
        evade = evasion_accel(fleet.p, v, fleet.controlled, c.danger_radius, c.max_accel,
                              c.max_speed, objects.p, objects.v, objects.radius, objects.vehicle,
                              evading=self._evading, dt=c.dt, a_now=a_now,
                              sensing_range=c.sensing_range,
                              obstacles=None if near is None else (self.obstacle_field, near),
                              info=info, vessels=c.vessels, hold=self._vessel_hold, t=t,
                              obj_ids=objects.ids)
        now = ~np.isnan(evade[:, 0])
        now_any = bool(now.any())
        if not now_any and not self._evading_any:
            # nobody evades now or did: no event, nothing to reset
            self._evasion_blocked[:] = False
            return evade, None
        # evasion_blocked: once per evasion, when the map first stands in its way
        eb = now & (info[:, 0] == 1) if info is not None else np.zeros(n, bool)
        for k in np.flatnonzero(eb & ~self._evasion_blocked):
            assert info is not None and self.obstacle_field is not None   # eb: map in play
            jo = int(info[k, 1])
            events.append({"t": t, "type": "evasion_blocked", "vehicle": c.ids[k],
                           "object": int(objects.ids[jo]) if jo >= 0 else None,
                           "obstacle": self.obstacle_field.label_text(int(info[k, 2]))})
        self._evasion_blocked = (self._evasion_blocked | eb) & now
        for k in np.flatnonzero(now & ~self._evading):
            events.append({"t": t, "type": "evasion_start", "vehicle": c.ids[k]})
        for k in np.flatnonzero(self._evading & ~now):
            events.append({"t": t, "type": "evasion_end", "vehicle": c.ids[k]})
        # back under its controller: start it afresh from where the evasion left it
        reset = self._evading & ~now & fleet.controlled
        self._evading[:] = now
        self._evading_any = now_any
        return evade, reset

    def filter(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray | None:
        """Commands unchanged (the evasion overrides commands through :meth:`finish`).

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses at this step.
        u : (N, 2) float array [m/s^2], the controller's commands.

        Returns
        -------
        None (keep ``u``).
        """
        return None


register_policy("predictive", PredictivePolicy)
