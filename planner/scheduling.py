"""Level 1 schedule builder: narrow intervals (w_F vs w_C), shape choice, switch placement, and
the swept validation of every vehicle's scheduled position that fixes or rejects the schedule.

Works on a given route, a clearance function and the mission; no route planning, no file I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from formats.errors import PlanningError
from formats.maps import Map
from formats.mission import Mission
from formats.path import DEFAULT_CORNER_RADIUS_M, RoutePath
from formats.roles import resolve_reference_vehicle
from formats.schedule import DEFAULT_TRANSITION_M, Schedule, Segment, Validation
from planner.clearance import DEFAULT_PROFILE_STEP_M, ClearanceProfile, clearance_profile
from planner.nominal import CONTROL_DT_S, curvilinear_slots, vehicle_starts, with_assembly
from planner.shapes import (
    LANE_TOL_M,
    LATERAL_STEP_M,
    SPACING_MARGIN_M,
    Shape,
    candidate_shapes,
    min_spacing_m,
)

#: Margin added to every side-wise fit and to the danger radius before/after a narrow part,
#: covering small tracking errors of the executor [m].
TRACKING_MARGIN_M = 0.25

#: The closed loop must keep this much [m] beyond every danger radius (from obstacles, the
#: bounds and the other vehicles): the closed-loop tracking margin, which covers what the
#: executor may differ from its numpy model by (tests/planner/test_closed_loop.py measures
#: < 1 mm) and the property test's agreement with executed runs
#: (tests/planner/test_corridors.py).
CLOSED_LOOP_MARGIN_M = 0.05
#: The nominal motion and the closed loop are checked until this long [s] after the
#: reference point's arrival (the executor ends a run once the formation has settled).
SETTLE_S = 5.0
#: Rows of a sweep whose clearance is computed exactly first; the rows between are bounded
#: from them by the vehicles' speed and computed only where the bound could matter: below
#: the danger radius + EXACT_BELOW_M [m] (a failure, or one of the clearances the fixes
#: compare), or below the smallest value (so the minimum is exact)
#: (tests/planner/test_scheduling.py::test_sweep_positions_follow_the_executor_formula).
SWEEP_STRIDE = 8
EXACT_BELOW_M = 0.3

#: A start segment lasts at least this long [m] (a schedule segment has a positive
#: length); the shortest trailing segment kept is as long (shorter ones join the previous).
START_MIN_HOLD_M = 0.001

#: Relative tolerance of a vessel shape's turn at a corner: the corners are chosen with the
#: same radius rule and stored to 0.1 mm (tests/planner/test_vessel_schedule.py).
TURN_FIT_TOL = 1e-4

#: Clearance function: (K, 2) points [m] -> (K,) distance to the nearest obstacle [m], 0 inside.
ClearanceFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class ScheduleParams:
    """Knobs of the schedule builder (defaults are the documented choices)."""

    transition_m: float = DEFAULT_TRANSITION_M
    corner_radius_m: float = DEFAULT_CORNER_RADIUS_M
    #: (radius, spiral) [m] per interior route point (planner/corners.py); None: circular
    #: fillets of ``corner_radius_m``
    corners: tuple[tuple[float, float], ...] | None = None
    tracking_margin_m: float = TRACKING_MARGIN_M
    spacing_margin_m: float = SPACING_MARGIN_M
    lateral_step_m: float = LATERAL_STEP_M
    profile_step_m: float = DEFAULT_PROFILE_STEP_M
    sweep_step_m: float = 0.1
    fix_step_m: float = 1.0
    max_fixes: int = 80
    #: also sweep the executor's time-smoothed nominal positions (planner/nominal.py), so the
    #: schedule is validated on what the vehicles will follow (paper: min clearance 0.343 m
    #: instead of the rigid frame's 0.400 m; 8-vehicle canal: restore 2 m later)
    validate_nominal: bool = True


@dataclass(frozen=True)
class Window:
    """A stretch of route where a non-reference shape is scheduled.

    ``a``..``b`` [m] is the narrow interval (polyline s) the shape must be held through;
    ``shape`` indexes the candidate list; ``early`` / ``late`` [m] are extra distances the
    FCL sweep added before the switch and after the restore; ``notes`` explain sweep fixes;
    ``chained``: the switch comes straight from the previous window's shape (no reference
    formation in between, the two narrow parts being too close for a restore).
    """

    a: float
    b: float
    shape: int
    early: float = 0.0
    late: float = 0.0
    s_worst: float = math.nan
    notes: tuple[str, ...] = ()
    from_sweep: bool = False
    chained: bool = False  # switches directly from the previous window's shape


@dataclass(frozen=True)
class Sweep:
    """The executor's motion at every control step and its clearances: the nominal positions
    (rows < ``closed_from``) and the closed loop flown without UOs (rows >= ``closed_from``).

    Attributes
    ----------
    t : (K,) time of each row [s].
    s : (K,) polyline arc length of the reference point at that time [m].
    positions : (K, N, 2) vehicle positions [m] (ids in mission order).
    clearance : (K, N) what a row must keep >= 0 [m]: obstacle / bound clearance minus the
        danger radius (nominal rows), minus :data:`CLOSED_LOOP_MARGIN_M` more (closed-loop rows).
    pair_margin : (K,) smallest (distance - danger-entry distance) over vehicle pairs [m]
        (closed-loop rows: minus :data:`CLOSED_LOOP_MARGIN_M` as well).
    pair : (K, 2) rows of the closest pair (relative to its danger-entry distance).
    closed_from : index of the first closed-loop row (K: the closed loop was not flown).
    """

    t: np.ndarray
    s: np.ndarray
    positions: np.ndarray
    clearance: np.ndarray
    pair_margin: np.ndarray
    pair: np.ndarray
    closed_from: int
    #: the nominal plan the rows come from (planner.nominal.Plan)
    plan: Any = field(default=None, compare=False, repr=False)

    @property
    def min_clearance_m(self) -> float:
        """Smallest nominal obstacle clearance beyond the danger radii [m]."""
        return float(self.clearance[:self.closed_from].min())

    @property
    def closed_loop_min_clearance_m(self) -> float | None:
        """Smallest closed-loop obstacle clearance beyond the danger radii [m] (None: not flown)."""
        if self.closed_from >= len(self.t):
            return None
        return float(self.clearance[self.closed_from:].min()) + CLOSED_LOOP_MARGIN_M

    @property
    def ok(self) -> bool:
        return bool(self.clearance.min() >= 0.0 and self.pair_margin.min() >= 0.0)


@dataclass(frozen=True)
class ScheduleResult:
    """The validated schedule plus what the report and the plot need."""

    schedule: Schedule
    path: RoutePath
    profile: ClearanceProfile
    shapes: tuple[Shape, ...]
    windows: tuple[Window, ...]
    sweep: Sweep
    reference_vehicle: int
    iterations: int
    fixes: tuple[str, ...]


def analytic_clearance(mp: Map) -> ClearanceFn:
    """Exact clearance from the analytic obstacle shapes (``Map.distance``, 0 inside).

    Parameters
    ----------
    mp : formats.maps.Map, the obstacles (the bounds are not included).

    Returns
    -------
    ClearanceFn, (K, 2) points [m] -> (K,) float array [m] (inf everywhere without obstacles).
    """
    def fn(points: np.ndarray) -> np.ndarray:
        if not mp.obstacles:
            return np.full(len(points), np.inf)
        return np.maximum(mp.distance(points), 0.0)
    return fn


def build_schedule(mp: Map, mission: Mission, route: np.ndarray, clearance_fn: ClearanceFn,
                   params: ScheduleParams = ScheduleParams(), *,
                   prescreen_fn: ClearanceFn | None = None) -> ScheduleResult:
    """Build the geometry schedule along ``route`` and validate it by a dense sweep.

    Parameters
    ----------
    mp : the map.
    mission : fleet (danger/alert radii) and reference formation.
    route : (K, 2) float array [m], start to goal.
    clearance_fn : the validating clearance (FCL in production); its sweep decides
        ``validation``.
    params : builder settings.
    prescreen_fn : optional cheaper exact clearance used for the fix iterations before the
        final ``clearance_fn`` sweep (the schedule is still accepted only by ``clearance_fn``).

    Returns
    -------
    ScheduleResult whose schedule has ``validation.collision_free`` True.

    Raises
    ------
    PlanningError
        When no shape passes a narrow part, vehicles would come within each other's danger
        radius, or the fixes do not converge.
    """
    ids = list(mission.ids)
    rv = resolve_reference_vehicle(mission)
    rv_idx = ids.index(rv)
    rd = np.array([mission.vehicle(i).danger_radius for i in ids], dtype=float)
    alert = [mission.vehicle(i).alert_radius for i in ids]
    ref_xy = mission.formation.reference
    reference = {i: (float(ref_xy[i][0]), float(ref_xy[i][1])) for i in ids}
    shapes = tuple(candidate_shapes(reference, rv, min_spacing_m(alert, params.spacing_margin_m),
                                    params.lateral_step_m))
    route = np.asarray(route, dtype=float)
    path = RoutePath.build(route, params.corner_radius_m, params.corners)
    length = path.route_length
    prof = clearance_profile(mp, path, params.profile_step_m)
    ctx = _Ctx(mp, mission, ids, rv, rv_idx, rd, shapes, path, prof, params, length)

    windows = ctx.initial_windows()
    fixes: list[str] = []
    fn = prescreen_fn if prescreen_fn is not None else clearance_fn
    closed = False            # the nominal motion first; the closed loop once that passes
    nominal: Sweep | None = None
    for it in range(params.max_fixes + 1):
        sch = ctx.schedule(windows, route, Validation(True, 0.0))
        sw = sweep_schedule(sch, mission, fn, closed_loop=closed, nominal=nominal)
        nominal = None
        if sw.ok:
            if not closed:
                closed, nominal = True, sw        # the same schedule, now with the closed loop
                continue
            if fn is not clearance_fn:
                final = sweep_schedule(sch, mission, clearance_fn, closed_loop=True,
                                       prescreened=sw)
                if not final.ok:
                    fn, sw = clearance_fn, final
                    windows, note = ctx.fix(windows, sw)
                    fixes.append(note)
                    continue
                sw = final
            cl = sw.closed_loop_min_clearance_m
            sch = replace(sch, validation=Validation(
                True, float(round(sw.min_clearance_m, 4)),
                None if cl is None else float(round(cl, 4))))
            return ScheduleResult(sch, path, prof, shapes, tuple(windows), sw, rv, it, tuple(fixes))
        windows, note = ctx.fix(windows, sw)
        fixes.append(note)
    raise PlanningError(f"schedule validation did not converge after {params.max_fixes} fixes "
                        f"(last: {fixes[-1] if fixes else 'none'})", where=ctx.where)


def sweep_schedule(sch: Schedule, mission: Mission, clearance_fn: ClearanceFn, *,
                   closed_loop: bool = True, prescreened: Sweep | None = None,
                   nominal: Sweep | None = None) -> Sweep:
    """The executor's nominal motion for ``sch`` (executor.runtime.nominal_plan: curvilinear
    slots, speed profile, transitions) at every control step until :data:`SETTLE_S` after
    the reference point's arrival, and with ``closed_loop`` the assembly and the closed loop
    that flies it all (planner/closed_loop.py, no UOs), with their clearances.

    Parameters
    ----------
    sch : the schedule; mission : the fleet (radii, limits, starts, topology).
    clearance_fn : (P, 2) -> (P,) obstacle distance [m], 0 inside; the map bounds count too.
    closed_loop : bool, also sweep the assembly and the closed loop (default True).
    prescreened : a sweep of the same schedule with another exact clearance function: its
        positions are reused and ``clearance_fn`` is evaluated only where that sweep came
        within 0.5 m of failing (the FCL cross-check of the analytic sweep); default None.
    nominal : a nominal-only sweep of the same schedule (``closed_loop`` False) whose rows
        are reused: only the assembly and the closed loop are swept then; default None.

    Returns
    -------
    Sweep, the nominal rows followed (with ``closed_loop``) by the closed-loop rows from
    ``closed_from`` on; with ``prescreened``, that sweep with its clearances re-evaluated.
    """
    from executor.runtime import nominal_plan
    from planner.closed_loop import fly_mission

    ids = list(mission.ids)
    rd = np.array([mission.vehicle(i).danger_radius for i in ids], dtype=float)
    r = np.array([mission.vehicle(i).radius for i in ids], dtype=float)
    vmax = float(max(mission.vehicle(i).max_speed for i in ids))
    if prescreened is not None:
        sw = prescreened
        bounds = mission.map.bounds
        margin = np.where(np.arange(len(sw.t))[:, None] >= sw.closed_from, CLOSED_LOOP_MARGIN_M, 0.0)
        near = sw.clearance < 0.5
        clr = sw.clearance.copy()
        if near.any():
            pts = sw.positions[near]
            exact = np.minimum(np.asarray(clearance_fn(pts), float), _bound_distance(pts, bounds))
            clr[near] = (exact - np.broadcast_to(rd, clr.shape)[near]
                         - np.broadcast_to(margin, clr.shape)[near])
        return replace(sw, clearance=clr)
    # the nominal motion alone is checked with every vehicle on its slot from the start (so
    # a first shape that does not fit there is fixed like any other failure); the closed loop
    # flies the executor's own plan, assembly included
    step = 1.5 * vmax * _grid_step(nominal.plan if nominal is not None else None)
    thr = float(rd.max()) + EXACT_BELOW_M
    if nominal is None:
        plan = nominal_plan(mission, sch, float(mission.duration_s), assemble=closed_loop)
        k_end = _end_row(plan)
        rows = [plan.ref_p[:k_end, None, :] + plan.slot[:k_end]]
        clrs = [_row_clearance(rows[0], clearance_fn, mission.map.bounds, step, thr)]
    else:
        # the nominal rows already swept, shifted by the assembly phase (when there is one),
        # which is swept here
        base = nominal.plan
        starts = vehicle_starts(mission, tuple(ids))
        plan = base if starts is None else with_assembly(
            base, starts, ids.index(resolve_reference_vehicle(mission)), _grid_step(base),
            max_accel=np.array([v.max_accel for v in mission.vehicles]),
            max_speed=np.array([v.max_speed for v in mission.vehicles]))
        m = int(round(plan.t_assembled / _grid_step(base))) if plan.t_assembled > 0 else 0
        k_end = min(len(plan.t), m + nominal.closed_from)
        head = plan.ref_p[:m, None, :] + plan.slot[:m]
        rows = [np.concatenate([head, nominal.positions[:k_end - m]], axis=0)]
        done = nominal.clearance[:k_end - m] + rd[None, :]
        clrs = [np.concatenate([_row_clearance(head, clearance_fn, mission.map.bounds, step, thr),
                                done], axis=0) if m else done]
    t = plan.t[:k_end]
    s_rv = plan.s[:k_end]
    if closed_loop:
        rows.append(fly_mission(mission, sch, plan, steps=k_end).p)
        clrs.append(_row_clearance(rows[1], clearance_fn, mission.map.bounds, step, thr))
    pos = np.concatenate(rows, axis=0)
    clr = np.concatenate(clrs, axis=0) - rd[None, :]
    need = np.maximum(rd[:, None] + r[None, :], rd[None, :] + r[:, None])
    n = len(ids)
    if n > 1:
        iu = np.triu_indices(n, 1)
        d = np.hypot(*(pos[:, iu[0]] - pos[:, iu[1]]).transpose(2, 0, 1)) - need[iu][None, :]
        q = np.argmin(d, axis=1)
        pair = d[np.arange(len(d)), q]
        who = np.stack([iu[0][q], iu[1][q]], axis=1)
    else:
        pair = np.full(len(pos), np.inf)
        who = np.zeros((len(pos), 2), int)
    closed_from = k_end
    if closed_loop:
        clr[k_end:] -= CLOSED_LOOP_MARGIN_M
        pair[k_end:] -= CLOSED_LOOP_MARGIN_M
    return Sweep(t=np.concatenate([t] * len(rows)), s=np.concatenate([s_rv] * len(rows)),
                 positions=pos, clearance=clr, pair_margin=pair, pair=who,
                 closed_from=closed_from if closed_loop else len(pos), plan=plan)


def _grid_step(plan: Any) -> float:
    """The control period [s] of a nominal plan (the executor's default without one)."""
    if plan is None or len(plan.t) < 2:
        return CONTROL_DT_S
    return float(plan.t[1] - plan.t[0])


def _end_row(plan: Any) -> int:
    """Rows of ``plan`` a sweep covers: until :data:`SETTLE_S` after the reference point's
    arrival."""
    return min(len(plan.t), int(np.searchsorted(plan.t, plan.t_assembled + plan.t_arrive + SETTLE_S)) + 1)


def _bound_distance(pts: np.ndarray, bounds: Sequence[float]) -> np.ndarray:
    """(P,) distance [m] of points (P, 2) to the map bounds (0 outside)."""
    xmin, ymin, xmax, ymax = bounds
    db = np.minimum.reduce([pts[:, 0] - xmin, xmax - pts[:, 0], pts[:, 1] - ymin, ymax - pts[:, 1]])
    return np.maximum(db, 0.0)


def _row_clearance(pos: np.ndarray, clearance_fn: ClearanceFn, bounds: Sequence[float],
                   step_m: float, exact_below_m: float) -> np.ndarray:
    """(K, N) clearance [m] of positions (K, N, 2) that move at most ``step_m`` [m] per row:
    exact on every :data:`SWEEP_STRIDE`-th row and on every other row where the bound from
    those rows (their value minus ``step_m`` per row between) is below ``exact_below_m`` or
    below the smallest exact value (so the minimum is exact); elsewhere that lower bound."""
    K, n = pos.shape[:2]

    def exact(p: np.ndarray) -> np.ndarray:
        flat = p.reshape(-1, 2)
        d = np.minimum(np.asarray(clearance_fn(flat), float), _bound_distance(flat, bounds))
        return d.reshape(p.shape[:-1])

    coarse = np.arange(0, K, SWEEP_STRIDE)
    c = exact(pos[coarse])                                          # (C, N)
    k = np.arange(K)
    j = np.clip(np.round(k / SWEEP_STRIDE).astype(int), 0, len(coarse) - 1)
    lb = c[j] - step_m * np.abs(k - coarse[j])[:, None]
    out = lb.copy()
    out[coarse] = c
    low = float(c.min())
    todo = ((lb < exact_below_m) | (lb < low)) & ~np.isin(k, coarse)[:, None]
    rows = np.flatnonzero(todo.any(axis=1))
    if len(rows):
        out[rows] = exact(pos[rows])
    return out


def scheduled_positions(sch: Schedule, path: RoutePath, sigma: np.ndarray, rv_index: int) -> np.ndarray:
    """Scheduled positions with the reference point at given smooth arc lengths: every
    vehicle's curvilinear slot (planner/nominal.py ``curvilinear_slots``) of the blended
    offsets at ``route_s(sigma)``, relative to the RV.

    Parameters
    ----------
    sch : formats.schedule.Schedule.
    path : RoutePath, the schedule's smooth path.
    sigma : (K,) float array [m], smooth arc lengths of the reference point.
    rv_index : int, row of the reference vehicle in ``sch.ids``.

    Returns
    -------
    (K, N, 2) float array [m], vehicle positions (ids in ``sch.ids`` order).
    """
    sigma = np.asarray(sigma, dtype=float)
    offs = sch.offsets_at(path.route_s(sigma))  # (K, N, 2)
    rel = offs - offs[:, rv_index:rv_index + 1, :]
    return curvilinear_slots(path, sigma, rel)


# --------------------------------------------------------------------------- internals

@dataclass
class _Ctx:
    mp: Map
    mission: Mission
    ids: list[int]
    rv: int
    rv_idx: int
    rd: np.ndarray
    shapes: tuple[Shape, ...]
    path: RoutePath
    prof: ClearanceProfile
    params: ScheduleParams
    length: float
    #: (shape index, hold [m]): the fleet starts in this shape and holds it for the first
    #: ``hold`` metres of route before the schedule's next shape blends in; None while the
    #: first scheduled shape fits at the start
    start: tuple[int, float] | None = None
    #: (x, y) [m] of the last failure the sweep found (the error's ``where``)
    where: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        self.ext = [s.extents(self.ids, self.rd, self.rv) for s in self.shapes]
        self.widths = [s.width(self.ids, self.rd) for s in self.shapes]
        m = self.params.tracking_margin_m
        self.wide_fit = np.array([self.prof.fits(e[0], e[1], m) for e in self.ext])  # (S, M)
        # vessels: a shape whose outer slots cannot turn on a corner's radius does not fit
        # there (a single file, every slot on the path, always does: the speed profile
        # slows it to the hull's turn rate)
        self.turn_need = self._turn_needs()                                      # (S,)
        self.kappa = np.abs(self.path.curvature(self.path.sigma_at(self.prof.s)))  # (M,)
        self.turn_fit = self.turn_need[:, None] * self.kappa[None, :] <= 1.0 + TURN_FIT_TOL
        self.fit = self.wide_fit & self.turn_fit
        self.long_margin = float(self.rd.max()) + m
        self.reach = max(e[2] for e in self.ext) + max(e[3] for e in self.ext) \
            + self.params.transition_m + 2 * self.long_margin

    def _turn_needs(self) -> np.ndarray:
        """(S,) the smallest corner radius [m] each shape's vessels can turn on at the
        reference speed (executor/vehicles/model.py ``corner_radius_m`` with the corners'
        headroom, planner/corners.py); 0 for point fleets and for a shape with every slot
        on the path."""
        from executor.vehicles.model import corner_radius_m, vessel_models
        from planner.corners import RADIUS_HEADROOM

        models = vessel_models(self.mission)
        out = np.zeros(len(self.shapes))
        if not models:
            return out
        speed = float(self.mission.reference_speed)
        for k, shp in enumerate(self.shapes):
            y = shp.array(self.ids)[:, 1]
            c = float(np.max(np.abs(y - y[self.rv_idx])))
            if c > LANE_TOL_M:
                out[k] = corner_radius_m(models, speed, c, RADIUS_HEADROOM)
        return out

    # ---------------------------------------------------------------- windows
    def span(self, w: Window, k: int | None = None, prev: int = 0) -> tuple[float, float]:
        """(s_on, s_off) [m] for window ``w`` with shape ``k`` (default ``w.shape``), switched to
        from shape ``prev`` (default the reference) and restoring the reference."""
        k = w.shape if k is None else k
        front = max(self.ext[k][2], self.ext[0][2], self.ext[prev][2])
        rear = max(self.ext[k][3], self.ext[0][3])
        s_on = w.a - front - self.params.transition_m - self.long_margin - w.early
        s_off = w.b + rear + self.long_margin + w.late
        return _r3(max(0.0, s_on)), _r3(min(self.length, s_off))

    def choose(self, w: Window, min_index: int) -> Window:
        """The widest shape (index >= min_index) fitting every profile sample it is scheduled on."""
        s = self.prof.s
        for k in range(max(1, min_index), len(self.shapes)):
            s_on, s_off = self.span(w, k)
            mask = (s >= min(s_on, w.a) - 1e-9) & (s <= max(s_off, w.b) + 1e-9)
            if self.fit[k][mask].all():
                return replace(w, shape=k)
        j = self._worst_sample(w.a, w.b, len(self.shapes) - 1)
        last = self.shapes[-1]
        raise PlanningError(
            f"no formation shape fits the passage at s = {s[j]:.1f} m: even {last.name} needs "
            f"w_F {self.widths[-1]:.1f} m + 2 x {self.params.tracking_margin_m:g} m margin, "
            f"w_C is {self.prof.w_c[j]:.2f} m (left {self.prof.left_m[j]:.2f}, right "
            f"{self.prof.right_m[j]:.2f})", where=_xy(self.prof.points[j]))

    def initial_windows(self) -> list[Window]:
        bad = ~self.fit[0]
        out: list[Window] = []
        s = self.prof.s
        m = len(s)
        i = 0
        while i < m:
            if not bad[i]:
                i += 1
                continue
            j = i
            while j + 1 < m and bad[j + 1]:
                j += 1
            a, b = s[max(i - 1, 0)], s[min(j + 1, m - 1)]
            w = Window(a=float(a), b=float(b), shape=1)
            w = replace(w, s_worst=float(s[self._worst_sample(a, b, 0)]))
            out.append(self.choose(w, 1))
            i = j + 1
        return self.merge(out)

    def merge(self, windows: list[Window]) -> list[Window]:
        """Resolve windows whose switches would overlap: chain them (switch straight from one
        shape to the next) when the gap between their narrow parts leaves room for a whole
        transition, otherwise merge them into one window with a shape fitting both."""
        ws = sorted(windows, key=lambda w: (self.span(w)[0], w.a))
        T = self.params.transition_m
        changed = True
        while changed:
            changed = False
            ws = [replace(w, chained=False) for w in ws]
            for n in range(len(ws) - 1):
                w1, w2 = ws[n], ws[n + 1]
                on1 = self.spans(ws[:n + 1])[n][0]
                if self.span(w2)[0] >= self.span(w1)[1] + T:
                    continue
                on2, off2 = self.span(w2, prev=w1.shape)
                rear = max(self.ext[w1.shape][3], self.ext[w2.shape][3], self.ext[0][3])
                if (w1.shape != w2.shape and on2 >= w1.b + rear + self.long_margin + w1.late
                        and on2 - on1 >= T and off2 - on2 >= T):
                    ws[n + 1] = replace(w2, chained=True)
                    continue
                a, b = min(w1.a, w2.a), max(w1.b, w2.b)
                worst = w1 if self._margin_at(w1.s_worst) <= self._margin_at(w2.s_worst) else w2
                merged = Window(a=a, b=b, shape=max(w1.shape, w2.shape),
                                early=w1.early if w1.a <= w2.a else w2.early,
                                late=w2.late if w2.b >= w1.b else w1.late,
                                s_worst=worst.s_worst, notes=w1.notes + w2.notes,
                                from_sweep=w1.from_sweep and w2.from_sweep)
                ws[n:n + 2] = [self.choose(merged, merged.shape)]
                changed = True
                break
        return ws

    def spans(self, windows: list[Window]) -> list[tuple[float, float]]:
        """Effective (s_on, s_off) [m] of each window: a chained window starts from the
        previous window's shape, and the previous window ends where it starts."""
        out: list[tuple[float, float]] = []
        hold = self.start[1] if self.start is not None else 0.0
        for n, w in enumerate(windows):
            prev = windows[n - 1].shape if (n > 0 and w.chained) else 0
            if n == 0 and self.start is not None:
                prev = self.start[0]
            s_on, s_off = self.span(w, prev=prev)
            out.append((max(s_on, hold), max(s_off, hold)))
            if n > 0 and w.chained:
                out[n - 1] = (out[n - 1][0], out[n][0])
        return out

    def start_clear(self, k: int) -> bool:
        """Whether shape ``k`` fits at the route's start: every vehicle's rigid slot at
        sigma = 0 keeps its danger radius from the obstacles and the map bounds."""
        return bool(self.start_margin(k) >= 0.0)

    def start_margin(self, k: int) -> float:
        """Smallest clearance beyond the danger radius [m] of shape ``k`` held at the start."""
        return float(self._start_margins(k)[1].min())

    def _start_margins(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 2) [m] of shape ``k``'s slots at the start and their clearances
        beyond the danger radii (N,) [m] (obstacles and map bounds)."""
        shp = self.shapes[k]
        rel = shp.array(self.ids) - shp.array(self.ids)[self.rv_idx]
        pos = curvilinear_slots(self.path, np.zeros(1), rel[None])[0]
        clr = analytic_clearance(self.mp)(pos)
        xmin, ymin, xmax, ymax = self.mp.bounds
        db = np.minimum.reduce([pos[:, 0] - xmin, xmax - pos[:, 0], pos[:, 1] - ymin, ymax - pos[:, 1]])
        return pos, np.minimum(clr, db) - self.rd

    def fix(self, windows: list[Window], sw: Sweep) -> tuple[list[Window], str]:
        """Change one window (or add one) to remove the first failure of the sweep."""
        bad = (sw.clearance < 0).any(axis=1) | (sw.pair_margin < 0)
        k = int(np.argmax(bad))
        s_f = float(sw.s[k])
        step = self.params.fix_step_m
        T = self.params.transition_m
        closed = k >= sw.closed_from
        extra = CLOSED_LOOP_MARGIN_M if closed else 0.0
        at = f"at s = {s_f:.1f} m" + (f" (closed loop, t = {sw.t[k]:.1f} s)" if closed else "")
        if sw.clearance[k].min() < 0:
            i = int(np.argmin(sw.clearance[k]))
            self.where = _xy(sw.positions[k, i])
            depth = float(-sw.clearance[k, i])
            room = f" + {extra:g} m tracking margin" if closed else ""
            what = f"vehicle {self.ids[i]} {depth:.2f} m inside its danger radius{room} {at}"
        else:
            a, b = (self.ids[int(j)] for j in sw.pair[k])
            p = sw.positions[k][sw.pair[k]]
            self.where = _xy(0.5 * (p[0] + p[1]))
            what = (f"vehicles {a} and {b} {float(np.hypot(*(p[0] - p[1]))):.2f} m apart, "
                    f"{float(-sw.pair_margin[k]):.2f} m inside their danger-entry distance"
                    f"{f' + {extra:g} m' if closed else ''} {at}")
        if self.start is not None and s_f <= self.start[1] + T:
            return windows, self._fix_start_shape(s_f, what)
        best = None
        eff = self.spans(windows)
        for n in range(len(windows)):
            s_on, s_off = eff[n]
            if s_on - self.reach <= s_f <= s_off + self.reach:
                dist = max(s_on - s_f, s_f - s_off, 0.0)
                if best is None or dist < best[0]:
                    best = (dist, n)
        if best is None:
            w = Window(a=s_f, b=s_f, shape=1, s_worst=s_f, from_sweep=True,
                       notes=(f"FCL sweep: {what} in the {self.shapes[0].name} formation",))
            w = self.choose(w, 1)
            return self.merge([*windows, w]), f"new window at s = {s_f:.1f} m ({what})"
        n = best[1]
        w = windows[n]
        s_on, s_off = eff[n]
        s_fail = s_f
        if closed and s_on + T <= s_f <= s_off:
            # a closed-loop failure inside the window: the vehicles still lag the switch or
            # start the restore early, so move the nearer end away rather than narrow a
            # shape whose nominal motion passed
            if s_f - s_on < s_off - s_f:
                s_f = s_on
            else:
                s_f = s_off + step
        blocked = False
        if s_f < s_on + T:
            extra = max(step, s_on - s_f + step)
            w2 = replace(w, early=w.early + extra)
            blocked = self.spans([*windows[:n], w2, *windows[n + 1:]])[n][0] == s_on
            note = f"switch moved {w2.early:.1f} m earlier"
            if blocked and n == 0 and not self.start_clear(w.shape):
                # the window's shape does not fit at the start itself (e.g. its rear rows
                # reach behind the start): start in the widest shape that does; a window the
                # sweep opened for this same failure has nothing left to do
                if w.from_sweep and w.b <= T:
                    windows = windows[1:]
                return windows, self._fix_start_shape(s_f, what)
        elif s_f > s_off:
            extra = max(step, s_f - s_off + step)
            w2 = replace(w, late=w.late + extra)
            blocked = self.spans([*windows[:n], w2, *windows[n + 1:]])[n][1] == s_off
            note = f"restore moved {w2.late:.1f} m later"
        if blocked or s_on + T <= s_f <= s_off:
            # inside the window, or at a route end where the switch cannot move: narrower
            if w.shape + 1 >= len(self.shapes):
                end = (" (the route starts there)" if s_f < s_on + T and s_on <= 1e-9 else
                       " (the route ends there)" if s_f > s_off else "")
                if s_fail != s_f:
                    end = (f" (the switch at s = {s_on:.1f} m cannot move earlier)"
                           if s_f < s_fail else
                           f" (the restore at s = {s_off:.1f} m cannot move later)")
                raise PlanningError(f"no formation shape passes s = {s_fail:.1f} m: {what} "
                                    f"even in {self.shapes[w.shape].name}{end}", where=self.where)
            old = self.shapes[w.shape].name
            w2 = self.choose(replace(w, shape=w.shape + 1), w.shape + 1)
            note = f"narrowed from {old} ({what})"
        notes = w.notes + ((note,) if note.startswith("narrowed") else ())
        w2 = replace(w2, notes=notes)
        windows = [*windows[:n], w2, *windows[n + 1:]]
        return self.merge(windows), f"{note}; {what}"

    def _fix_start_shape(self, s_f: float, what: str) -> str:
        """Resolve a failure at the route's start, where no switch can move earlier: pick
        (or narrow) the shape the fleet starts in, or hold it longer when the failure lies
        in its transition to the next shape. Raises when no shape fits at the start."""
        step = self.params.fix_step_m
        cands = [k for k in range(len(self.shapes)) if self.start_clear(k)]
        if self.start is None:
            if not cands:
                last = len(self.shapes) - 1
                pos, marg = self._start_margins(last)
                i = int(np.argmin(marg))
                raise PlanningError(
                    f"no formation shape fits at the start (s = 0.0 m): tried "
                    f"{len(self.shapes)} shapes, {self.shapes[0].name} to "
                    f"{self.shapes[last].name}; in {self.shapes[last].name} vehicle "
                    f"{self.ids[i]} at ({pos[i, 0]:.1f}, {pos[i, 1]:.1f}) is {-marg[i]:.2f} m "
                    f"inside its danger radius", where=_xy(pos[i]))
            self.start = (cands[0], 0.0)
            return f"start in {self.shapes[cands[0]].name} ({what})"
        k0, hold = self.start
        if s_f > hold + 1e-9 and hold + step <= self.length:
            self.start = (k0, _r3(hold + step))
            return f"start shape held {self.start[1]:.1f} m ({what})"
        later = [k for k in cands if k > k0]
        if not later:
            raise PlanningError(f"no formation shape passes the start: {what} even starting in "
                                f"{self.shapes[k0].name} (the route starts there)", where=self.where)
        self.start = (later[0], 0.0)
        return f"start narrowed to {self.shapes[later[0]].name} ({what})"

    # ---------------------------------------------------------------- schedule
    def schedule(self, windows: list[Window], route: np.ndarray, val: Validation) -> Schedule:
        segs: list[Segment] = []
        ref = self.shapes[0]
        cur = 0.0
        if self.start is not None:
            k0, hold = self.start
            shp = self.shapes[k0]
            cur = max(hold, START_MIN_HOLD_M)
            segs.append(Segment(0.0, cur, shp.name, dict(shp.offsets), self.start_reason(k0, hold)))
        for w, (s_on, s_off) in zip(windows, self.spans(windows)):
            if s_on > cur + 1e-9:
                segs.append(Segment(cur, s_on, ref.name, dict(ref.offsets)))
            shp = self.shapes[w.shape]
            if s_off <= max(s_on, cur) + 1e-9:
                continue
            segs.append(Segment(max(s_on, cur), s_off, shp.name, dict(shp.offsets), self.reason(w)))
            cur = s_off
        if cur < self.length - START_MIN_HOLD_M:
            segs.append(Segment(cur, self.length, ref.name, dict(ref.offsets)))
        segs[-1] = replace(segs[-1], s_end=self.length)
        return Schedule(map_name=self.mp.name, map_sha256=self.mp.sha256,
                        route=tuple((float(x), float(y)) for x, y in route), length_m=self.length,
                        segments=tuple(segs), validation=val, transition_m=self.params.transition_m,
                        corner_radius_m=self.params.corner_radius_m, corners=self.params.corners)

    def start_reason(self, k: int, hold: float) -> str:
        """Why the fleet starts in shape ``k`` (held ``hold`` [m]): the wider shapes that do
        not fit at s = 0."""
        worse = [self.shapes[j] for j in range(k) if not self.start_clear(j)]
        if not worse:
            return f"start: the next shape cannot be reached by s = {hold:.1f} m"
        j = max(range(k), key=lambda q: self.start_margin(q))
        return (f"start: {len(worse)} wider shape(s) do not fit at s = 0.0 m (best "
                f"{self.shapes[j].name}, {-self.start_margin(j):.2f} m inside a danger radius)")

    def reason(self, w: Window) -> str:
        k = w.shape
        parts: list[str] = []
        mask = (self.prof.s >= w.a - 1e-9) & (self.prof.s <= w.b + 1e-9)
        if not w.from_sweep:
            j = self._worst_sample(w.a, w.b, 0)
            parts.append(self._why(0, j))
            idx = np.flatnonzero(mask & ~self.turn_fit[0])
            if not self.wide_fit[0][j] and len(idx):
                q = int(idx[np.argmax(self.kappa[idx])])
                parts.append(self._why(0, q) if self.wide_fit[0][q]
                             else f"a corner of radius {1.0 / float(self.kappa[q]):.1f} m at "
                                  f"s = {float(self.prof.s[q]):.1f} m")
        else:
            parts.extend(x for x in w.notes if x.startswith("FCL sweep"))
        shp = self.shapes[k]
        if shp.kind == "longitudinal":
            lat = [n for n, s in enumerate(self.shapes) if s.kind == "lateral"]
            if lat:
                n = lat[-1]
                if self.wide_fit[n][mask].all() and not self.turn_fit[n][mask].all():
                    parts.append(f"narrowest lateral shape {self.shapes[n].name} needs a "
                                 f"corner radius of {self.turn_need[n]:.1f} m")
                else:
                    parts.append(f"narrowest lateral shape {self.shapes[n].name} "
                                 f"(w_F {self.widths[n]:.1f} m) does not fit")
        parts.extend(f"FCL sweep: {x}" for x in w.notes if not x.startswith("FCL sweep"))
        if w.early > 0:
            parts.append(f"FCL sweep: switch {w.early:.1f} m earlier")
        if w.late > 0:
            parts.append(f"FCL sweep: restore {w.late:.1f} m later")
        return "; ".join(parts)

    def _why(self, k: int, j: int) -> str:
        pr = self.prof
        wf = self.widths[k]
        wc = float(pr.w_c[j])
        s = float(pr.s[j])
        if self.wide_fit[k][j] and not self.turn_fit[k][j]:
            return (f"corner radius {1.0 / float(self.kappa[j]):.1f} m at s = {s:.1f} m: the "
                    f"vessels turn {self.shapes[k].name} on {self.turn_need[k]:.1f} m or more")
        if wf >= wc:
            return f"w_F {wf:.1f} m >= w_C {wc:.1f} m at s = {s:.1f} m"
        m = self.params.tracking_margin_m
        left, right = self.ext[k][0] + m, self.ext[k][1] + m
        dl, dr = pr.left_m[j] - left, pr.right_m[j] - right
        side, need, have = ("left", left, pr.left_m[j]) if dl <= dr else ("right", right, pr.right_m[j])
        return (f"w_F {wf:.1f} m < w_C {wc:.1f} m, but the {side} side needs {need:.1f} m "
                f"(incl. {m:g} m margin) and has {have:.1f} m at s = {s:.1f} m")

    def _worst_sample(self, a: float, b: float, k: int) -> int:
        s = self.prof.s
        mask = (s >= a - 1e-9) & (s <= b + 1e-9)
        if not mask.any():
            return int(np.argmin(np.abs(s - 0.5 * (a + b))))
        # the narrowest sample (smallest w_C) where the shape does not fit; else the tightest
        idx = np.flatnonzero(mask & ~self.wide_fit[k])
        if len(idx):
            return int(idx[np.argmin(self.prof.w_c[idx])])
        idx = np.flatnonzero(mask & ~self.turn_fit[k])
        if len(idx):                                    # a corner the shape cannot turn
            return int(idx[np.argmax(self.kappa[idx])])
        m = self.params.tracking_margin_m
        marg = np.minimum(self.prof.left_m - self.ext[k][0] - m, self.prof.right_m - self.ext[k][1] - m)
        idx = np.flatnonzero(mask)
        return int(idx[np.argmin(marg[idx])])

    def _margin_at(self, s_val: float) -> float:
        if math.isnan(s_val):
            return math.inf
        j = int(np.argmin(np.abs(self.prof.s - s_val)))
        m = self.params.tracking_margin_m
        return float(min(self.prof.left_m[j] - self.ext[0][0] - m, self.prof.right_m[j] - self.ext[0][1] - m))


def _xy(p: np.ndarray) -> tuple[float, float]:
    return float(p[0]), float(p[1])


def _r3(x: float) -> float:
    """Round a switch position to 1 mm so the schedule file holds exactly what was validated."""
    return float(round(x, 3))
