"""``avoidance: cbf``: a control-barrier-function safety filter on the formation controller's
command, the safety barrier certificates of Wang, Ames and Egerstedt for double integrators.

Reference: L. Wang, A. D. Ames, M. Egerstedt, "Safety barrier certificates for
collisions-free multirobot systems", IEEE Transactions on Robotics 33(3), 661-674, 2017,
Sec. IV (double-integrator robots, p'' = u, acceleration limits), the pairwise barrier and
its decentralised split between the two robots of a pair.

The barrier. For vehicle i and an object j, with dp = p_i - p_j, dv = v_i - v_j, d = |dp|,
a safety distance Ds and the braking deceleration A the pair can use along dp,

    h_ij = sqrt(2 A (d - Ds)) + dp.dv / d,

h_ij >= 0 means: braking at A along the line of centres stops the approach before the
centres are Ds apart. The certificate keeps it so: dh/dt >= -gamma h^3, which for double
integrators (d/dt dv = du = u_i - u_j) is, written out (derived from h above; the paper's
form with A = alpha_i + alpha_j),

    -dp.du <= b_ij = gamma h^3 d + |dv|^2 - (dp.dv)^2 / d^2 + A dp.dv / sqrt(2 A (d - Ds)).

Each row is divided by d, so the constraint on vehicle i reads n.u_i >= -s b_ij / d with n
= dp / d (a push away from j along the line of centres is always allowed) and s its share:

* **UOs, and vehicles that are not controlled members** (runaway, broken down, discarded,
  waiting) never react: u_j = 0 is assumed (they keep their estimated velocity, the
  alpha-beta estimate ``SensedObjects.v``), A = a_i and i takes the whole constraint, s = 1.
* **Other controlled members** react in the same way: A = a_i + a_j and the paper's
  decentralised split s = a_i / (a_i + a_j) (half each for equal vehicles); each member
  solves its own half with the other's broadcast state, so the pair's sum is the joint
  constraint.
* **The map** (executor/level2/obstacles.py: every circle, polygon and box edge, and the
  map bounds): the nearest point of each element within reach of the vehicle is a static
  object, u_j = 0, v_j = 0, A = a_i, s = 1.

Parameters (module constants; docs/design.md explains them):

* ``GAMMA`` = 1.0 s/m^2, the barrier gain gamma (the paper's class-K function gamma h^3).
* Ds = the danger bound of the pair + ``MARGIN_M`` (0.10 m): danger_radius_i + radius_j for
  a UO, max(danger_i + radius_j, danger_j + radius_i) for two vehicles (the safety
  monitor's bounds, executor/sim/safety.py), danger_radius_i for a map element (the
  monitor's obstacle entry). Keeping h >= 0 keeps the danger areas clear with the margin.
* a_i = ``BRAKE_SHARE`` x max_accel_i (0.5): the braking the barrier may count on. The
  rest of the acceleration stays for the formation controller and for the other
  barriers of the same vehicle.
* |u_i| <= max_accel_i: the norm limit as its inscribed regular polygon of
  ``LIMIT_SIDES`` (16) sides, 16 linear rows per vehicle (the QP stays a QP; at most 1.9 %
  of the norm limit is lost in a corner-to-facet direction). A vehicle near max_speed also
  gets the linearised speed row v_i.u_i / |v_i| <= (max_speed - |v_i|) / dt.
* The objects in reach: every sensed object within the vehicle's sensing_range, and every
  map element within ``map_reach`` (the distance at which the barrier can first bind at
  max_speed). Rows that cannot bind anywhere inside the norm limit (b / d >= max_accel) are
  dropped, exactly.

The QP. min sum_i |u_i - u_nom_i|^2 over the vehicles at once, one QP per step (2Q
variables for the Q vehicles whose nominal command violates a row) solved by DAQP through
qpsolvers (dense, dual active-set). With the split constraints every row touches one
vehicle, so the fleet QP is block diagonal: it is the decentralised controller of the paper,
every vehicle's own QP, solved in one call. A vehicle whose nominal command satisfies every
row keeps it exactly (bit for bit); the formation controller's command passes unchanged
where nothing is near.

Infeasible QP (a barrier already broken, e.g. a UO faster than the vehicle can brake, or
several objects closing from opposite sides): the vehicles concerned are found by the same QP
with one slack per vehicle on its barrier rows; a vehicle that needs slack brakes fully,
max_accel along the weighted sum of the outward normals n of the rows its nominal command
violates (weights: the violation), the manoeuvre the barrier is built on; if those cancel,
against its own velocity. Event ``cbf_infeasible`` once per episode and vehicle (fields
``vehicle``, ``object``: the sensed object of the most violated row or null, ``obstacle``: the
map element's label (obstacle index or bound name) or null). The filter has no event
channel of its own: its events go out with the next step's ``react`` output, with the time
of the step they happened.

Deadlocks: a row asks only for an acceleration along the line of centres, so a head-on
encounter gets braking, never a side-step, and the vehicle would back off in front of the
object for as long as it comes. A vehicle whose nominal command breaks a row of an object on
a collision course also turns to starboard first (executor/level2/deadlock.py, shared with
``orca``; ``deadlock=False`` gives the plain certificate).

Limitations: the barrier is pairwise and instantaneous; a vehicle between objects closing
from two sides can be left without a feasible command (the fallback above). Only controlled
members' commands are changed; uncontrolled vehicles keep their overrides.
"""

from __future__ import annotations

import math

import numpy as np

from executor.level2.deadlock import COURSE_HORIZON_S, collision_course, sensed_rows, starboard_push
from executor.level2.obstacles import ObstacleField
from executor.level2.policy import FleetView, PolicyContext, PolicyOutput, SensedObjects, register_policy
from executor.level2.reactions import Reactions

__all__ = ["CbfPolicy", "barrier", "limit_rows", "solve_filter", "GAMMA", "MARGIN_M",
           "BRAKE_SHARE", "LIMIT_SIDES"]

#: Barrier gain gamma [s/m^2] of dh/dt >= -gamma h^3
#: (tests/level2/test_baselines_runs.py: head-on and crossing UOs kept clear).
GAMMA = 1.0
#: Ds = the pair's danger bound + this [m] (tests/level2/test_baselines_runs.py).
MARGIN_M = 0.10
#: Braking deceleration the barrier counts on, a fraction of max_accel
#: (tests/level2/test_baselines_runs.py: 0 danger entries against the slow UOs).
BRAKE_SHARE = 0.5
#: Sides of the inscribed polygon that stands for |u| <= max_accel (16: 1.9 % lost at worst).
LIMIT_SIDES = 16
#: A vehicle of the slack QP counts as infeasible when its slack exceeds this [m/s^2]
#: (DAQP's primal tolerance is 1e-6; tests/level2/test_baselines_unit.py).
SLACK_TOL = 1e-6
#: Cost of the slack in the slack QP, per m/s^2 (far above any row's multiplier, |u| <= 2
#: max_accel: a feasible vehicle keeps slack 0 exactly).
SLACK_COST = 1e4


def barrier(dp: np.ndarray, dv: np.ndarray, Ds: np.ndarray, A: np.ndarray,
            gamma: float = GAMMA) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairwise barrier and its constraint for double integrators (module docstring).

    Parameters
    ----------
    dp, dv : (K, 2) float [m], [m/s], p_i - p_j and v_i - v_j.
    Ds : (K,) float [m], safety distance.
    A : (K,) float [m/s^2], the pair's braking.
    gamma : float [s/m^2], the barrier gain (default ``GAMMA``).

    Returns
    -------
    (h (K,) [m/s], b (K,) [m^2/s^2], d (K,) [m]): the constraint is -dp.(u_i - u_j) <= b.
    Where d <= Ds (the barrier's domain is left) h = -inf and b = -inf for an approach, +inf
    for a pair already separating.
    """
    d = np.hypot(dp[:, 0], dp[:, 1])
    dd = np.maximum(d, 1e-12)
    pv = dp[:, 0] * dv[:, 0] + dp[:, 1] * dv[:, 1]
    gap = d - Ds
    ok = gap > 0.0
    root = np.sqrt(2.0 * A * np.where(ok, gap, 1.0))
    h = root + pv / dd
    vv = dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1]
    b = gamma * h ** 3 * d + vv - pv * pv / (dd * dd) + A * pv / root
    h = np.where(ok, h, -np.inf)
    b = np.where(ok, b, np.where(pv >= 0.0, np.inf, -np.inf))
    return h, b, d


def limit_rows(amax: float, sides: int = LIMIT_SIDES) -> tuple[np.ndarray, np.ndarray]:
    """The inscribed regular polygon of |u| <= amax, as the rows G u <= g.

    Parameters
    ----------
    amax : float [m/s^2], the norm limit.
    sides : int, the polygon's sides (default ``LIMIT_SIDES``).

    Returns
    -------
    G : (sides, 2) float array, the facets' outward unit normals.
    g : (sides,) float array [m/s^2], amax cos(pi / sides) each.
    """
    ang = (2.0 * np.arange(sides) + 1.0) * math.pi / sides
    G = np.column_stack([np.cos(ang), np.sin(ang)])
    return G, np.full(sides, amax * math.cos(math.pi / sides))


def solve_filter(u_nom: np.ndarray, rows_i: np.ndarray, rows_a: np.ndarray,
                 rows_b: np.ndarray, amax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """min sum_i |u_i - u_nom_i|^2 s.t. rows_a[k].u_{rows_i[k]} <= rows_b[k] and the polygon
    norm limit of every vehicle in ``u_nom`` (Q vehicles, one QP, DAQP via qpsolvers).

    Parameters
    ----------
    u_nom : (Q, 2) float [m/s^2], the nominal commands.
    rows_i : (K,) int in [0, Q), the vehicle of each row.
    rows_a : (K, 2) float, the rows' coefficients.
    rows_b : (K,) float [m/s^2], the rows' bounds.
    amax : (Q,) float [m/s^2], each vehicle's norm limit (max_accel).

    Returns
    -------
    (u (Q, 2) [m/s^2], infeasible (Q,) bool): u solves the QP where it is feasible; rows of
    infeasible vehicles hold the slack QP's command (the caller replaces them).
    """
    from qpsolvers import solve_qp

    q = u_nom.shape[0]
    nv = 2 * q
    K = len(rows_i)
    Gp, gp = limit_rows(1.0)
    S = len(gp)
    G = np.zeros((K + S * q, nv))
    h = np.empty(K + S * q)
    ks = np.arange(K)
    G[ks, 2 * rows_i] = rows_a[:, 0]
    G[ks, 2 * rows_i + 1] = rows_a[:, 1]
    h[:K] = rows_b
    r = K + np.arange(S * q)
    veh = np.repeat(np.arange(q), S)
    G[r, 2 * veh] = np.tile(Gp[:, 0], q)
    G[r, 2 * veh + 1] = np.tile(Gp[:, 1], q)
    h[K:] = np.tile(gp, q) * np.repeat(amax, S)
    P = np.eye(nv)
    c = -u_nom.reshape(-1)
    x = solve_qp(P, c, G, h, solver="daqp")
    if x is not None:
        return x.reshape(q, 2), np.zeros(q, bool)
    # one slack per vehicle on its barrier rows: finds the vehicles without a feasible command
    Gs = np.zeros((K + S * q + q, nv + q))
    Gs[:K + S * q, :nv] = G
    Gs[ks, nv + rows_i] = -1.0
    Gs[K + S * q + np.arange(q), nv + np.arange(q)] = -1.0
    hs = np.r_[h, np.zeros(q)]
    Ps = np.eye(nv + q)
    Ps[nv:, nv:] *= 1e-6
    cs = np.r_[c, np.full(q, SLACK_COST)]
    xs = solve_qp(Ps, cs, Gs, hs, solver="daqp")
    if xs is None:                                  # cannot happen (always feasible); be safe
        return u_nom.copy(), np.ones(q, bool)
    return xs[:nv].reshape(q, 2), xs[nv:] > SLACK_TOL


class CbfPolicy:
    """Safety barrier certificates on the formation controller's command (``avoidance:
    cbf``; the module docstring states the method and every parameter).

    Parameters
    ----------
    ctx : PolicyContext.
    gamma : barrier gain [s/m^2]; margin : Ds margin [m]; brake_share : fraction of
        max_accel the barrier counts on; deadlock : apply the starboard rule
        (executor/level2/deadlock.py; False: the plain certificate).
    """

    name = "cbf"
    uses_velocities = True
    mixes_feed_forward = False

    def __init__(self, ctx: PolicyContext, *, gamma: float = GAMMA, margin: float = MARGIN_M,
                 brake_share: float = BRAKE_SHARE, deadlock: bool = True) -> None:
        self.ctx = ctx
        self.deadlock = bool(deadlock)
        self._row_dv = np.zeros((0, 2))
        self.gamma = float(gamma)
        self.margin = float(margin)
        self.brake = float(brake_share) * np.asarray(ctx.max_accel, float)
        n = len(ctx.ids)
        mp = getattr(ctx.mission, "map", None)
        self.obstacle_field = (ObstacleField.from_map(mp)
                               if mp is not None and getattr(mp, "bounds", None) is not None
                               else None)
        self._infeasible = np.zeros(n, bool)
        self._pending: list[dict] = []
        #: diagnostics of the last filter call: rows (K,), vehicles in the QP, infeasible
        self.last: dict = {}

    # ------------------------------------------------------------------ Level 2 hooks

    def react(self, fleet: FleetView, objects: SensedObjects) -> PolicyOutput:
        """No reaction terms (the filter does the work); the previous filter call's events.

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses (velocities included).

        Returns
        -------
        PolicyOutput with empty 2-D reactions and the pending ``cbf_infeasible`` events.
        """
        ev, self._pending = self._pending, []
        return PolicyOutput(Reactions.empty(2), events=ev)

    def filter(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray | None:
        """The controlled vehicles' commands, minimally changed to keep every barrier.

        Queues the ``cbf_infeasible`` events for the next ``react`` and records its
        diagnostics in ``self.last``.

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses (velocities included).
        u : (N, 2) float array [m/s^2], the formation controller's commands.

        Returns
        -------
        (N, 2) float array [m/s^2]: ``u`` after the starboard rule, with the rows of the
        vehicles that entered the QP (or brake as infeasible) replaced; None when nothing
        changes.
        """
        c = self.ctx
        ctrl = np.flatnonzero(fleet.controlled)
        self.last = {"rows": 0, "qp": 0, "infeasible": 0, "starboard": 0}
        if not len(ctrl):
            self._end_episodes(np.zeros(len(c.ids), bool))
            return None
        u = np.asarray(u, float)
        ri, ra, rb, robj, rel, course = self.rows(fleet, objects, ctrl)
        self.last["rows"] = len(ri)
        if not len(ri):
            self._end_episodes(np.zeros(len(c.ids), bool))
            return None
        n = len(c.ids)
        viol = ra[:, 0] * u[ri, 0] + ra[:, 1] * u[ri, 1] - rb
        if self.deadlock and (course & (viol > 0.0)).any():
            # the starboard rule (executor/level2/deadlock.py) on the nominal command
            on = course & (viol > 0.0)
            u = _clip(u + starboard_push(n, ri, self._row_dv, on, c.max_accel), c.max_accel)
            viol = ra[:, 0] * u[ri, 0] + ra[:, 1] * u[ri, 1] - rb
            self.last["starboard"] = int(np.unique(ri[on]).size)
        # vehicles whose nominal command breaks a row enter the QP; the others keep theirs.
        # A row no command inside the norm limit satisfies (b / d < -max_accel, or the
        # barrier's domain left while closing) makes its vehicle infeasible at once.
        bad = np.zeros(n, bool)
        bad[ri[viol > 0.0]] = True
        if not bad.any():
            self._end_episodes(np.zeros(n, bool))
            return u if self.last.get("starboard") else None
        broken = np.zeros(n, bool)
        broken[ri[rb < -c.max_accel[ri]]] = True
        sel = bad[ri]
        ri, ra, rb, robj, rel, viol = ri[sel], ra[sel], rb[sel], robj[sel], rel[sel], viol[sel]
        out = u.copy()
        infeasible = broken.copy()
        vq = np.flatnonzero(bad & ~broken)
        if len(vq):
            pos = np.full(n, -1, np.intp)
            pos[vq] = np.arange(len(vq))
            inq = ~broken[ri]
            qi, qa, qb = self._speed_rows(fleet, vq, ri[inq], ra[inq], rb[inq])
            uq, inf = solve_filter(u[vq], pos[qi], qa, qb, c.max_accel[vq])
            self.last["qp"] = len(vq)
            out[vq] = uq
            infeasible[vq[inf]] = True
        if infeasible.any():
            self.last["infeasible"] = int(infeasible.sum())
            out = self._brake(out, fleet, infeasible, ri, ra, viol)
            self._start_episodes(fleet.t, infeasible, ri, viol, robj, rel, objects)
        self._end_episodes(infeasible)
        return out

    # ------------------------------------------------------------------ the rows

    def map_reach(self, v: np.ndarray) -> np.ndarray:
        """Distance within which a map element can make a row bind: Ds + the braking
        distance at max_speed (or the vehicle's speed, when higher) + 1 m.

        Parameters
        ----------
        v : (N, 2) float array [m/s], vehicle velocities.

        Returns
        -------
        (N,) float array [m].
        """
        c = self.ctx
        vmax = np.maximum(np.hypot(v[:, 0], v[:, 1]), c.max_speed)
        return c.danger_radius + self.margin + vmax * vmax / (2.0 * self.brake) + 1.0

    def rows(self, fleet: FleetView, objects: SensedObjects, ctrl: np.ndarray):
        """Every barrier row of the controlled vehicles ``ctrl``; rows that cannot bind inside
        the norm limit are left out. The rows' relative velocities are kept in
        ``self._row_dv`` (K, 2).

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses (velocities included).
        ctrl : (C,) int array, rows of the controlled vehicles.

        Returns
        -------
        i : (K,) int array, the vehicle row of each barrier row.
        a, b : (K, 2) float array and (K,) float array [m/s^2], the row a.u_i <= b.
        object : (K,) int array, the row in ``objects``, or -1 (a map element).
        element : (K,) int array, the map element, or -1 (a sensed object).
        course : (K,) bool, an object on a collision course (``deadlock.collision_course``
            with R = Ds; False for map elements).
        """
        c = self.ctx
        parts = []
        if len(objects.ids):
            parts.append(self._object_rows(fleet, objects, ctrl))
        if self.obstacle_field is not None:
            mr = self._map_rows(fleet, ctrl)
            if mr is not None:
                parts.append(mr)
        if not parts:
            z = np.zeros(0)
            zi = np.zeros(0, np.intp)
            self._row_dv = np.zeros((0, 2))
            return zi, np.zeros((0, 2)), z, zi, zi.copy(), np.zeros(0, bool)
        i = np.concatenate([p[0] for p in parts])
        dp = np.concatenate([p[1] for p in parts])
        dv = np.concatenate([p[2] for p in parts])
        Ds = np.concatenate([p[3] for p in parts])
        A = np.concatenate([p[4] for p in parts])
        share = np.concatenate([p[5] for p in parts])
        jo = np.concatenate([p[6] for p in parts])
        je = np.concatenate([p[7] for p in parts])
        _, b, d = barrier(dp, dv, Ds, A, self.gamma)
        dd = np.maximum(d, 1e-12)[:, None]
        a = -dp / dd
        bb = share * b / dd[:, 0]
        keep = bb < c.max_accel[i]
        keep_o = np.flatnonzero(keep)
        course = (jo >= 0) & collision_course(dp, dv, Ds, COURSE_HORIZON_S)
        self._row_dv = dv[keep_o]
        return i[keep_o], a[keep_o], bb[keep_o], jo[keep_o], je[keep_o], course[keep_o]

    def _object_rows(self, fleet: FleetView, objects: SensedObjects, ctrl: np.ndarray):
        c = self.ctx
        I, J, ovj, dp, dv = sensed_rows(fleet.p, fleet.v, ctrl, objects, c.sensing_range)
        isv = ovj >= 0
        jv = np.maximum(ovj, 0)
        rj = np.asarray(objects.radius, float)[J]
        Ds = np.where(isv, np.maximum(c.danger_radius[I] + rj,
                                      c.danger_radius[jv] + c.radius[I]),
                      c.danger_radius[I] + rj) + self.margin
        recip = np.asarray(objects.coupled, np.intp)[J] >= 0
        ai = self.brake[I]
        aj = np.where(recip, self.brake[jv], 0.0)
        A = ai + aj
        share = ai / A
        return I, dp, dv, Ds, A, share, J.astype(np.intp), np.full(len(I), -1, np.intp)

    def _map_rows(self, fleet: FleetView, ctrl: np.ndarray):
        assert self.obstacle_field is not None       # called with a map only
        c = self.ctx
        act = np.zeros(len(c.ids), bool)
        act[ctrl] = True
        near = self.obstacle_field.near(fleet.p, act, self.map_reach(fleet.v))
        if near is None:
            return None
        starts, elem, f = near
        I = np.repeat(np.arange(len(c.ids)), np.diff(starts)).astype(np.intp)
        R = self.obstacle_field.E[elem]
        kind = R[:, 0]
        p = fleet.p[I]
        # p minus the element's nearest point: circles along the radius, segments from the
        # projection, half-planes along the inward normal
        dcx, dcy = p[:, 0] - R[:, 1], p[:, 1] - R[:, 2]
        rc = np.maximum(np.hypot(dcx, dcy), 1e-12)
        ee = np.where(kind == 1.0, R[:, 5], 1.0)
        tt = np.clip((dcx * R[:, 3] + dcy * R[:, 4]) / ee, 0.0, 1.0)
        sx, sy = dcx - tt * R[:, 3], dcy - tt * R[:, 4]
        dp = np.where((kind == 0.0)[:, None], np.column_stack([dcx, dcy]) * (f / rc)[:, None],
                      np.where((kind == 1.0)[:, None], np.column_stack([sx, sy]),
                               f[:, None] * R[:, 1:3]))
        Ds = c.danger_radius[I] + self.margin
        A = self.brake[I]
        return (I, dp, fleet.v[I], Ds, A, np.ones(len(I)), np.full(len(I), -1, np.intp),
                elem.astype(np.intp))

    def _speed_rows(self, fleet: FleetView, vq: np.ndarray, ri, ra, rb):
        """The linearised speed row of the QP vehicles near max_speed."""
        c = self.ctx
        v = fleet.v[vq]
        sp = np.hypot(v[:, 0], v[:, 1])
        near = sp + c.max_accel[vq] * c.dt > c.max_speed[vq]
        if not near.any():
            return ri, ra, rb
        k = vq[near]
        return (np.r_[ri, k], np.vstack([ra, v[near] / sp[near, None]]),
                np.r_[rb, (c.max_speed[k] - sp[near]) / c.dt])

    # ------------------------------------------------------------------ infeasible

    def _brake(self, out, fleet, infeasible, ri, ra, viol):
        """Full braking of the infeasible vehicles along their violated rows' outward normals."""
        c = self.ctx
        w = np.minimum(np.nan_to_num(np.maximum(viol, 0.0), posinf=1e6), 1e6) * infeasible[ri]
        push = np.zeros((len(c.ids), 2))
        np.add.at(push, ri, -ra * w[:, None])              # -a = n, away from the object
        for_i = np.flatnonzero(infeasible)
        pn = np.hypot(push[for_i, 0], push[for_i, 1])
        v = fleet.v[for_i]
        vn = np.hypot(v[:, 0], v[:, 1])
        dirn = np.where((pn > 1e-9)[:, None], push[for_i] / np.maximum(pn, 1e-12)[:, None],
                        -v / np.maximum(vn, 1e-12)[:, None] * (vn > 1e-9)[:, None])
        out[for_i] = dirn * c.max_accel[for_i, None]
        return out

    def _start_episodes(self, t, infeasible, ri, viol, robj, rel, objects) -> None:
        c = self.ctx
        new = infeasible & ~self._infeasible
        for i in np.flatnonzero(new).tolist():
            ks = np.flatnonzero(ri == i)
            k = int(ks[np.argmax(viol[ks])]) if len(ks) else -1
            obj = int(objects.ids[robj[k]]) if k >= 0 and robj[k] >= 0 else None
            obs = (self.obstacle_field.label_text(int(rel[k]))
                   if k >= 0 and rel[k] >= 0 and self.obstacle_field is not None else None)
            self._pending.append({"t": float(t), "type": "cbf_infeasible",
                                  "vehicle": c.ids[i], "object": obj, "obstacle": obs})
        self._infeasible = self._infeasible | infeasible

    def _end_episodes(self, infeasible: np.ndarray) -> None:
        self._infeasible = self._infeasible & infeasible


def _clip(u: np.ndarray, amax: np.ndarray) -> np.ndarray:
    """u (N, 2) [m/s^2] norm-clipped to amax (N,)."""
    un = np.hypot(u[:, 0], u[:, 1])
    return u * np.minimum(1.0, amax / np.maximum(un, 1e-300))[:, None]


register_policy("cbf", CbfPolicy)
