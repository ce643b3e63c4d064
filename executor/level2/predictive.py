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
from executor.level2.reactions import DEFAULT_PREDICTIVE, PAIR_ID_SPAN, PredictiveParams, Reactions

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
    """
    from executor.level2 import kernels as k

    v = np.ascontiguousarray(v, float)
    vr = np.asarray(v_ref, float)
    if vr.shape != v.shape:
        vr = np.array(np.broadcast_to(vr, v.shape))
    return k.prediction_velocity(v, np.ascontiguousarray(vr), MOVING_SPEED_MPS,
                                 STOPPED_DEVIATION_MPS)


def resolve_squeezes(r: Reactions, p: np.ndarray, v: np.ndarray, p_obj: np.ndarray,
                     v_obj: np.ndarray, predictive: np.ndarray, alert_radius: np.ndarray,
                     params: PredictiveParams, held: dict[int, np.ndarray] | None = None,
                     v_ref: np.ndarray | None = None, obstacles: tuple | None = None,
                     blocked: list | None = None) -> Reactions:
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
    v_ref : (2,) or (N, 2) float [m/s], the formation velocity of each vehicle (optional;
        without it the candidates are taken about the current velocity).
    obstacles : (ObstacleField, near, danger (N,)) or None: a vehicle with map elements near
        also pays ``SQUEEZE_OBSTACLE_COST`` x its map deficit^2 per candidate, the largest
        amount by which its path relative to the formation's motion comes closer to an
        element than danger_i + ``SIDESTEP_MARGIN_M`` (the map weighs 10x the intruders).
    blocked : list or None; a squeezed vehicle whose chosen candidate cuts into the map
        margin, or keeps a gap deficit while the map costs some candidate, appends (i, k, e):
        the reaction k with the largest deficit and the nearest element e.
    """
    from executor.level2 import kernels as k

    f64 = k.as_f64
    n, K, m = len(p), len(r), len(p_obj)
    rows, held_u = _held_arrays(held)
    base = v if v_ref is None else np.broadcast_to(np.asarray(v_ref, float), v.shape)
    if obstacles is not None:
        fld, (ost, oel, odist), dang = obstacles
        E, mp = fld.E, (np.ascontiguousarray(ost, np.int64), np.ascontiguousarray(oel, np.int64),
                        f64(odist, (len(odist),)), f64(dang, (n,)))
    else:
        E, mp = np.zeros((0, 6)), (np.zeros(n + 1, np.int64), _NO_KEYS, np.zeros(0), np.zeros(n))
    disp, target_v, changed, hr, hu, blk = k.squeeze_points(
        np.ascontiguousarray(r.i, np.int64), np.ascontiguousarray(r.j, np.int64),
        f64(r.target, (K, 2)), f64(r.disp, (K, 2)), f64(r.w, (K,)), f64(r.target_v, (K, 2)),
        np.ascontiguousarray(predictive, bool), f64(p, (n, 2)), f64(v, (n, 2)),
        f64(p_obj, (m, 2)), f64(v_obj, (m, 2)), f64(base, (n, 2)), f64(alert_radius, (n,)),
        float(params.margin), _squeeze_times(float(params.horizon_s)), _SQUEEZE_CANDIDATES,
        rows, held_u, obstacles is not None, np.ascontiguousarray(E, float), *mp,
        SIDESTEP_MARGIN_M, SQUEEZE_LEAD_S, SQUEEZE_ACCEL, SQUEEZE_SPEED_COST, SQUEEZE_SWITCH,
        SQUEEZE_SWITCH_ABS, SQUEEZE_CANCEL, SQUEEZE_OBSTACLE_COST)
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
        self._held_keys = _NO_KEYS      # the last step's reacting pairs (PAIR_ID_SPAN keys)
        self._squeezes: dict[int, np.ndarray] = {}  # vehicle row -> held squeeze velocity
        # the held squeezes as the steady step left them (rows ascending, velocities), which
        # stand for _squeezes until Python's step needs the dict (``_squeeze_dict``); None:
        # _squeezes holds them
        self._sq_arrays: tuple | None = None
        self._evading = np.zeros(n, bool)
        self._evading_any = False                    # self._evading.any()
        self._v_prev: np.ndarray | None = None     # velocities at the previous step
        self._t_prev = 0.0
        # the map as static objects for the side-step, the squeezes and the evasion
        mp = getattr(ctx.mission, "map", None)
        self.obstacle_field = (ObstacleField.from_map(mp)
                               if mp is not None and getattr(mp, "bounds", None) is not None
                               else None)
        self._sidestep_blocked: set = set()   # (vehicle id, object id) reported this reaction
        self._sb_set: set | None = None       # the set _sb_keys was made of
        self._sb_keys = _NO_KEYS              # its keys row * PAIR_ID_SPAN + object id, sorted
        self._row_of = {vid: k for k, vid in enumerate(ctx.ids)}
        self._evasion_blocked = np.zeros(n, bool)    # reported during the current evasion
        self._map_gap: np.ndarray | None = None       # each hold gap r_V (1 + margin) [m]
        self._prelude_consts: tuple | None = None     # the prelude's run constants
        self._reaction_consts: tuple | None = None    # the reactions' run constants
        self._ff_consts: tuple | None = None          # the steady step's feed-forward's
        self._squeeze_consts: tuple | None = None     # ... and squeezes' constants
        from executor.level2 import kernels

        self._kernels: Any = kernels                  # the compiled kernels (numba: lazily)

    def react(self, fleet: FleetView, objects: SensedObjects) -> PolicyOutput:
        """The step's reactions: members by the paper's rule (unless dodging), everything
        else predicted; side-steps kept off the map; squeezes resolved; the feed-forward of
        each side-step; the last-resort evasion."""
        events: list[dict] = []
        coop, coupled, search, quiet, threat, near = self._prelude(fleet, objects)
        controlled = fleet.controlled
        if not search:
            near = None
        if quiet and not threat:
            # nothing within any reach, nothing held, neither an object nor the map
            # threatens: the reactions are empty and the evasion idle, as the full step
            # below would find (its pair searches are empty, so no side-step meets the map)
            self._v_prev, self._t_prev = fleet.v.copy(), fleet.t
            return PolicyOutput(Reactions.empty(2), coupled=coupled, accel=_NO_ACCEL)
        blocked: list = []
        if len(objects.ids) and controlled.any():
            r = self._reactions(fleet, objects, coop, coupled, near, blocked)
        else:
            r = Reactions.empty(2)
            self._held_keys = _NO_KEYS
        if blocked or self._sidestep_blocked:
            self._blocked_events(fleet.t, blocked, r, objects.ids, events)
        accel = self._feed_forward(fleet.p, r, coupled)
        evade = reset = None
        if self.evasion and objects.v is not None and not threat and not self._evading_any:
            # neither an object nor the map threatens, nobody evades: the evasion would
            # find nothing to do
            self._v_prev, self._t_prev = fleet.v.copy(), fleet.t
        elif self.evasion and objects.v is not None:
            evade, reset = self._evade(fleet, objects, near, events)
        return PolicyOutput(r, coupled=coupled, accel=accel, override=evade, reset=reset,
                            events=events)

    def steady(self) -> tuple | None:
        """The policy's state for ``kernels.steady_step``: (held keys, the evading rows, (the
        held squeezes' rows and velocities, the keys of the pairs whose side-step the map
        blocks)), or None when the policy holds an evasion (Python's steps)."""
        if self._evading_any:
            return None
        sb = self._sidestep_blocked
        if sb and sb is not self._sb_set:
            row = self._row_of
            self._sb_set, self._sb_keys = sb, np.array(
                sorted(row[a] * PAIR_ID_SPAN + b for a, b in sb), np.int64)
        return (self._held_keys, self._evading,
                (*(self._sq_arrays if self._sq_arrays is not None
                   else _held_arrays(self._squeezes)), self._sb_keys if sb else _NO_KEYS))

    def steady_constants(self, n: int) -> tuple:
        """The run constants of ``kernels.steady_step``: the prelude's, the reactions', the
        feed-forward's and the squeezes' (with the map's cost and the side-step's ray step
        and length cost)."""
        k = self._kernels
        if self._prelude_consts is None:
            self._prelude_consts = self._run_constants(k, n)
        if self._reaction_consts is None:
            self._reaction_consts = self._reaction_constants(k, n)
        if self._squeeze_consts is None:
            self._squeeze_consts = (
                _squeeze_times(float(self.params.horizon_s)), _SQUEEZE_CANDIDATES,
                k.as_f64(self.ctx.alert_radius, (n,)).copy(), float(self.params.margin),
                SQUEEZE_LEAD_S, SQUEEZE_ACCEL, SQUEEZE_SPEED_COST, SQUEEZE_SWITCH,
                SQUEEZE_SWITCH_ABS, SQUEEZE_CANCEL, SQUEEZE_OBSTACLE_COST, SIDESTEP_RAY_STEP_M,
                SIDESTEP_LENGTH_COST)
        return (self._prelude_consts, self._reaction_consts, self._feed_forward_constants(n),
                self._squeeze_consts)

    def _feed_forward_constants(self, n: int) -> tuple:
        """(max_accel (N,), REACT_ACCEL_FRAC, REACT_T_FRAC, REACT_T_MIN_S, resolve_squeezes):
        the feed-forward's constants in the compiled steps."""
        if self._ff_consts is None:
            self._ff_consts = (self._kernels.as_f64(self.ctx.max_accel, (n,)).copy(),
                               REACT_ACCEL_FRAC, REACT_T_FRAC, REACT_T_MIN_S,
                               self.resolve_squeezes)
        return self._ff_consts

    def steady_done(self, t: float, v: np.ndarray, keys: np.ndarray, nh: int,
                    squeeze_rows: np.ndarray, squeeze_u: np.ndarray,
                    blocked: np.ndarray) -> None:
        """The state a completed ``kernels.steady_step`` leaves: the held reaction keys, the
        held squeezes (the first ``nh`` rows of the buffers), the pairs the map blocks
        (keys) and the velocities the evasion differentiates next step."""
        self._held_keys = keys
        sb = self._sidestep_blocked
        if (sb or len(blocked)) and not (sb is self._sb_set
                                         and np.array_equal(blocked, self._sb_keys)):
            ids = self.ctx.ids
            self._sidestep_blocked = {(ids[k // PAIR_ID_SPAN], k % PAIR_ID_SPAN)
                                      for k in blocked.tolist()}
            self._sb_set, self._sb_keys = self._sidestep_blocked, blocked.copy()
        self._sq_arrays = ((squeeze_rows[:nh].copy(), squeeze_u[:nh].copy()) if nh
                           else _NO_SQUEEZES)
        if self.evasion:
            vp = self._v_prev
            if vp is not None and vp.shape == v.shape:
                vp[...] = v                     # the policy's own copy, refreshed
                self._t_prev = t
            else:
                self._v_prev, self._t_prev = v.copy(), t

    def _holds(self) -> bool:
        """Something is held from the last step: a reaction, a squeeze, a blocked side-step,
        an evasion."""
        sq = len(self._sq_arrays[0]) if self._sq_arrays is not None else self._squeezes
        return bool(len(self._held_keys) or sq or self._sidestep_blocked
                    or self._evading_any)          # blocked evasions are evasions

    def _squeeze_dict(self) -> dict[int, np.ndarray]:
        """The held squeezes as the dict Python's step updates (made from the steady
        step's arrays when those stand for them)."""
        if self._sq_arrays is not None:
            rows, u = self._sq_arrays
            self._squeezes = {int(a): u[q].copy() for q, a in enumerate(rows.tolist())}
            self._sq_arrays = None
        return self._squeezes

    def _prelude(self, fleet: FleetView, objects: SensedObjects):
        """(coop, coupled, search the map, quiet, threat, near) of ``kernels.policy_prelude``.

        coop: the objects reacted to by the paper's rule (controlled members: both react and
        both follow the formation; predicting neighbours 3 m apart makes reactions cascade
        through a formation); coupled: the coupling of each object, where a member far off
        its formation velocity (``DODGING_MPS``: dodging, squeezed) is predicted like a
        non-cooperative object, its reactions anchored at i's own gap point (exogenous);
        search: a map element is within reach; near: the map's elements within reach of each
        controlled vehicle (the longest side-step, two hold gaps from any point of the
        predicted path up to the horizon, a squeeze's path over the horizon, the evasion's
        reach: ``kernels.map_reach``), in ``ObstacleField.near``'s CSR form; quiet: nothing is
        held from the last step, and no object is within the reach of the paper rule's, the
        predictive extension's or the evasion's pair search (the same reaches, 1 um wider),
        so no reaction can arise; threat: on a step that is not quiet an object, with a map
        element near the map, threatens a controlled vehicle (the evasion's trigger,
        ``_evade``)."""
        k = self._kernels
        p, v = fleet.p, fleet.v
        n, m = len(p), len(objects.ids)
        f64 = k.as_f64
        if self._prelude_consts is None:
            self._prelude_consts = self._run_constants(k, n)
        return k.policy_prelude(
            f64(p, (n, 2)), f64(v, (n, 2)),
            f64(fleet.v_ref, (n, 2)) if fleet.v_ref is not None else np.zeros((0, 2)),
            f64(objects.p, (m, 2)), np.ascontiguousarray(objects.vehicle, np.int64),
            f64(objects.v, (m, 2)) if objects.v is not None else np.zeros((m, 2)),
            f64(objects.radius, (m,)), np.ascontiguousarray(objects.coupled, np.int64),
            np.ascontiguousarray(fleet.controlled, bool), not self._holds(), self._evading,
            *self._prelude_consts)

    def _run_constants(self, k: Any, n: int) -> tuple:
        """The prelude's constant arguments (``kernels.policy_prelude`` from ``paper`` on)."""
        c, f64, fld = self.ctx, k.as_f64, self.obstacle_field
        self._map_gap = f64(c.alert_radius * (1.0 + self._params_hold.margin), (n,))
        bounds = np.array(fld.bounds if fld is not None else (0.0,) * 4, float)
        return (self.cooperative_rule == "paper", float(DODGING_MPS),
                0 if fld is None else (2 if fld.n_obstacles else 1), bounds,
                fld.E if fld is not None else np.zeros((0, 6)),
                f64(c.danger_radius, (n,)).copy(), self._map_gap, f64(c.max_accel, (n,)).copy(),
                SIDESTEP_MARGIN_M, max(SQUEEZE_SPEEDS_MPS), f64(c.alert_radius, (n,)).copy(),
                float(self.cooperative_radius), f64(c.sensing_range, (n,)).copy(),
                float(self.params.horizon_s), 1.0 + self._params_hold.margin, 1e-6,
                bool(self.evasion), MOVING_SPEED_MPS, STOPPED_DEVIATION_MPS, EVADE_HORIZON_S,
                EVADE_MARGIN_M, EVADE_HOLD_M, EVADE_MAP_TRIGGER_M, k.BRUTE_MAX_PAIRS)

    def _reaction_constants(self, k: Any, n: int) -> tuple:
        """The reactions' constant arguments (``kernels.policy_reactions`` from ``ra`` on)."""
        c, f64, hp = self.ctx, k.as_f64, self._params_hold
        return (f64(c.alert_radius, (n,)).copy(), f64(c.sensing_range, (n,)).copy(),
                PAIR_ID_SPAN, k.BRUTE_MAX_PAIRS, self.cooperative_radius,
                self.cooperative_weight, float(hp.horizon_s), 1.0 + hp.margin,
                1.0 + self.params.margin, float(hp.full_depth), float(hp.w_min),
                float(hp.w_max - hp.w_min), float(hp.retreat), float(DODGE_SPEED_MPS),
                MOVING_SPEED_MPS, STOPPED_DEVIATION_MPS)

    def _reactions(self, fleet: FleetView, objects: SensedObjects, coop: np.ndarray,
                   coupled: np.ndarray, near, blocked: list) -> Reactions:
        """The fleet's reactions before the certificate: ``kernels.policy_reactions``
        (controlled members by the paper rule with weight ``cooperative_weight`` within
        r_Vi ``cooperative_radius``; the rest predicted over ``prediction_velocity``, with
        hysteresis: a new reaction needs the normal trigger, miss < r (1 + margin) or
        inside, an active one holds to the wider gap; the gap point of a predictive
        reaction moves with i as long as i's speed relative to the formation is at most
        ``DODGE_SPEED_MPS``, any excess damped so a dodging vehicle cannot run off), then
        side-steps kept off the map and squeezes resolved."""
        k = self._kernels
        assert objects.v is not None
        c = self.ctx
        p, v, v_ref = fleet.p, fleet.v, fleet.v_ref
        n, m = len(p), len(objects.ids)
        f64 = k.as_f64
        if self._reaction_consts is None:
            self._reaction_consts = self._reaction_constants(k, n)
        # predictive reactions see the vehicles' nominal motion plus their sideways
        # deviation from it (``prediction_velocity``, in the kernel); without v_ref, the
        # actual velocity
        (i, j, target, disp, w, added, tv, dist, inside, t_ca, miss, self._held_keys,
         squeeze) = k.policy_reactions(
            f64(p, (n, 2)), f64(v, (n, 2)),
            f64(v_ref, (n, 2)) if v_ref is not None else np.zeros((0, 2)),
            f64(objects.p, (m, 2)), f64(objects.v, (m, 2)),
            np.ascontiguousarray(objects.vehicle, np.int64),
            np.ascontiguousarray(objects.ids, np.int64), np.ascontiguousarray(coop, bool),
            np.ascontiguousarray(coupled, np.int64),
            np.ascontiguousarray(fleet.controlled, bool), f64(fleet.W, (n, n)),
            self._held_keys, *self._reaction_consts)
        r = Reactions(i, j, target, disp, w, added, tv, dist, inside, t_ca, miss)
        if not len(r):
            return r
        pred = coupled[r.j] < 0
        if near is not None:
            # side-steps that would take a vehicle into the map: another step
            r = self._sidesteps_clear(r, p, v, v_ref, coupled, near, blocked)
        if self.resolve_squeezes and not squeeze:
            self._squeeze_dict().clear()    # no vehicle has two side-steps: nothing held
        elif self.resolve_squeezes:
            followed = np.any(fleet.W > 0, axis=0)     # some member reacts to it
            r = resolve_squeezes(r, p, v, objects.p, objects.v, pred & ~followed[r.i],
                                 c.alert_radius, self.params, held=self._squeeze_dict(),
                                 v_ref=v_ref,
                                 obstacles=None if near is None else
                                 (self.obstacle_field, near, c.danger_radius),
                                 blocked=blocked)
        return r

    def _feed_forward(self, p: np.ndarray, r: Reactions, coupled: np.ndarray) -> np.ndarray:
        """(K, 2) the feed-forward of each predictive side-step s (desired point - p_i):
        min(REACT_ACCEL_FRAC max_accel, 2 |s| / T^2) along s, T = max(REACT_T_FRAC t_ca,
        REACT_T_MIN_S); zero for the paper rule's reactions (``kernels.feed_forward``)."""
        if not len(r) or REACT_ACCEL_FRAC <= 0:
            return np.zeros((len(r), 2))
        k = self._kernels
        n = len(p)
        return k.feed_forward(k.as_f64(p, (n, 2)), r.i, r.j, r.target, r.disp, r.t_ca,
                              np.ascontiguousarray(coupled, np.int64),
                              k.as_f64(self.ctx.max_accel, (n,)), REACT_ACCEL_FRAC,
                              REACT_T_FRAC, REACT_T_MIN_S)

    def _evade(self, fleet: FleetView, objects: SensedObjects, near, events: list[dict]):
        """The last-resort evasion: (N, 2) overrides (NaN rows: none) and the vehicles whose
        evasion ended (their controller restarts); evasion_start / _end / _blocked events."""
        from executor.level2.evasion import evasion_accel

        assert objects.v is not None
        c, t, v, n = self.ctx, fleet.t, fleet.v, len(self.ctx.ids)
        # each vehicle's current acceleration, from its velocity one step ago
        a_now = (np.zeros_like(v) if self._v_prev is None
                 else (v - self._v_prev) / max(t - self._t_prev, 1e-9))
        self._v_prev, self._t_prev = v.copy(), t
        info = np.full((n, 3), -1, np.int64) if near is not None else None
        evade = evasion_accel(fleet.p, v, fleet.controlled, c.danger_radius, c.max_accel,
                              c.max_speed, objects.p, objects.v, objects.radius, objects.vehicle,
                              evading=self._evading, dt=c.dt, a_now=a_now,
                              sensing_range=c.sensing_range,
                              obstacles=None if near is None else (self.obstacle_field, near),
                              info=info)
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
        self._evading, self._evading_any = now, now_any
        return evade, reset

    # ------------------------------------------------------------------ the map

    def _sidesteps_clear(self, r: Reactions, p: np.ndarray, v: np.ndarray,
                         v_ref: np.ndarray | None, coupled: np.ndarray, near,
                         blocked: list) -> Reactions:
        """Predictive side-steps kept clear of the map (``kernels.sidesteps_clear``, the
        rule of ``obstacles.limit_sidesteps``): the reactions it changes get a new desired
        point, the others keep their bytes; the blocked ones are appended to ``blocked``
        as (vehicle row, reaction, element)."""
        k = self._kernels
        n, K = len(p), len(r)
        f64 = k.as_f64
        assert self._prelude_consts is not None    # set by _prelude
        disp, changed, blk = k.sidesteps_clear(
            f64(p, (n, 2)), f64(v, (n, 2)),
            f64(v_ref, (n, 2)) if v_ref is not None else np.zeros((0, 2)),
            np.ascontiguousarray(r.i, np.int64), np.ascontiguousarray(r.j, np.int64),
            f64(r.target, (K, 2)), f64(r.disp, (K, 2)), f64(r.t_ca, (K,)),
            np.ascontiguousarray(coupled, np.int64), near[0], near[1], self._prelude_consts,
            self._feed_forward_constants(n), SIDESTEP_RAY_STEP_M, SIDESTEP_LENGTH_COST)
        if len(blk):
            blocked.extend((int(a), int(q), int(e)) for a, q, e in blk.tolist())
        return replace(r, disp=disp) if changed else r

    def _blocked_events(self, t: float, blocked: list, r: Reactions, oids: np.ndarray,
                        events: list[dict]) -> None:
        """``sidestep_blocked`` once per reaction: for (vehicle, object) pairs whose
        side-step (or squeeze) the map blocks now and had not since their reaction began."""
        assert self.obstacle_field is not None   # only the map blocks
        now: dict[tuple[int, int], int] = {}
        for i, k, e in blocked:
            key = (self.ctx.ids[i], int(oids[r.j[k]]))
            now.setdefault(key, e)
        for key in sorted(set(now) - self._sidestep_blocked):
            events.append({"t": t, "type": "sidestep_blocked", "vehicle": key[0],
                           "object": key[1],
                           "obstacle": self.obstacle_field.label_text(now[key])})
        active = {(self.ctx.ids[int(key) // PAIR_ID_SPAN], int(key) % PAIR_ID_SPAN)
                  for key in self._held_keys.tolist()}
        self._sidestep_blocked = (self._sidestep_blocked & active) | set(now)

    def filter(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray | None:
        return None


register_policy("predictive", PredictivePolicy)
