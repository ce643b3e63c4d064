"""Level 1 library API: ``plan(map, mission)`` -> validated geometry schedule (OMPL route, w_F vs
w_C shapes, FCL sweep), and ``plan_report`` with everything the CLI summary and the plot show.

No argument parsing, printing or file writing here (formca/commands/plan.py does that).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formats.errors import PlanningError
from formats.maps import Map
from formats.mission import Mission, paper_mission
from formats.path import DEFAULT_CORNER_RADIUS_M
from formats.roles import resolve_reference_vehicle
from formats.schedule import DEFAULT_TRANSITION_M, Schedule
from planner.clearance import ClearanceProfile
from planner.scheduling import (
    TRACKING_MARGIN_M,
    ScheduleParams,
    ScheduleResult,
    analytic_clearance,
    build_schedule,
)
from planner.shapes import SPACING_MARGIN_M


@dataclass(frozen=True)
class Switch:
    """A formation switch: the RV's reference point reaches polyline arc length ``s`` [m]
    (smooth arc length ``sigma`` [m], time ``t`` = sigma / reference speed [s]) at ``xy``."""

    s: float
    sigma: float
    t: float
    xy: tuple[float, float]
    from_formation: str
    to_formation: str


@dataclass(frozen=True)
class PlanReport:
    """A plan and what it took.

    Attributes
    ----------
    schedule : the validated schedule (``dump_schedule`` writes it).
    route : the route planner's result (``points`` (K, 2), ``length_m``, ``planning_time_s``,
        ``planner``, ``clearance_m``, ``min_clearance_m``).
    result : the schedule builder's result (path, shapes, windows, FCL sweep).
    profile : the clearance profile along the route (``s``, ``left_m``, ``right_m``, ``w_c``).
    w_f : (M,) w_F [m] of the scheduled (blended) shape at each ``profile.s``.
    switches : every formation switch, in order.
    timings : seconds for "route", "schedule" (incl. validation), "total".
    mission : the fleet planned for.
    route_clearance_m, preferred_clearance_m : what the route planner was asked for [m].
    """

    schedule: Schedule
    route: Any
    result: ScheduleResult
    profile: ClearanceProfile
    w_f: np.ndarray
    switches: tuple[Switch, ...]
    timings: dict[str, float] = field(default_factory=dict)
    mission: Mission | None = None
    route_clearance_m: float = 0.0
    preferred_clearance_m: float = 0.0


def route_clearance_m(mission: Mission, tracking_margin_m: float = TRACKING_MARGIN_M) -> float:
    """Clearance the route must keep from obstacles.

    Parameters
    ----------
    mission : formats.mission.Mission, the fleet.
    tracking_margin_m : float [m], added to the danger radius (default ``TRACKING_MARGIN_M``, 0.25).

    Returns
    -------
    float [m], the largest danger radius plus ``tracking_margin_m``.
    """
    return float(mission.max_danger_radius) + float(tracking_margin_m)


def preferred_clearance_m(mission: Mission, tracking_margin_m: float = TRACKING_MARGIN_M) -> float:
    """Clearance [m] the route planner should prefer where there is room: half the reference
    w_F plus the tracking margin, i.e. what a centred reference formation needs per side to
    pass the side-wise fit test of the schedule builder.

    Parameters
    ----------
    mission : formats.mission.Mission, the fleet and its reference formation.
    tracking_margin_m : float [m], added to half the width (default ``TRACKING_MARGIN_M``, 0.25).

    Returns
    -------
    float [m], half the reference w_F plus ``tracking_margin_m``.
    """
    from planner.clearance import formation_width

    ids = list(mission.ids)
    offs = np.array([mission.formation.reference[i] for i in ids], dtype=float)
    rd = np.array([mission.vehicle(i).danger_radius for i in ids], dtype=float)
    return 0.5 * formation_width(offs, rd) + float(tracking_margin_m)


def plan(mp: Map, mission: Mission | None = None, *, planner: str | None = None,
         time_limit_s: float = 1.0, seed: int = 0, transition_m: float | None = None,
         corner_radius_m: float | None = None) -> Schedule:
    """Plan the route through ``mp`` and return the validated geometry schedule.

    Parameters
    ----------
    mp : the map (loaded with the fleet's danger radius).
    mission : fleet and reference formation; default the paper's 3-vehicle fleet.
    planner : OMPL planner name (``planner.route.PLANNERS``); default its ``DEFAULT_PLANNER``.
    time_limit_s : route planning budget for the whole route [s].
    seed : OMPL seed; same map + mission + seed give the same schedule bytes.
    transition_m : blending distance after each switch [m] (default 6).
    corner_radius_m : circular fillet radius at every route corner [m]; default: each corner
        gets a spiral-arc-spiral as large as the map allows up to what the reference
        formation needs (planner/corners.py).

    Returns
    -------
    formats.schedule.Schedule, validated (``validation.collision_free`` True).

    Raises
    ------
    PlanningError
        No route, or no collision-free schedule.
    """
    return plan_report(mp, mission, planner=planner, time_limit_s=time_limit_s, seed=seed,
                       transition_m=transition_m, corner_radius_m=corner_radius_m).schedule


def plan_report(mp: Map, mission: Mission | None = None, *, planner: str | None = None,
                time_limit_s: float = 1.0, seed: int = 0, transition_m: float | None = None,
                corner_radius_m: float | None = None) -> PlanReport:
    """Like :func:`plan`, returning the full :class:`PlanReport`.

    Parameters
    ----------
    mp, mission, planner, time_limit_s, seed, transition_m, corner_radius_m : as for
        :func:`plan` (same defaults).

    Returns
    -------
    PlanReport, the schedule with the route, the builder's result, the clearance profile,
    the switches and the timings.

    Raises
    ------
    PlanningError
        No route, or no collision-free schedule; when the corners or the schedule fail, the
        error's ``route`` holds the route points (x, y) [m].
    """
    from planner.collision import CollisionWorld
    from planner.route import DEFAULT_PLANNER, plan_route

    mission = mission if mission is not None else paper_mission(mp)
    t0 = time.perf_counter()
    clr = route_clearance_m(mission)
    pref = preferred_clearance_m(mission)
    rr = plan_route(mp, clr, planner=planner or DEFAULT_PLANNER, time_limit_s=time_limit_s,
                    seed=seed, preferred_clearance_m=pref)
    t1 = time.perf_counter()
    # the schedule file stores 4 decimals: plan and validate exactly what is written
    route = np.round(np.asarray(rr.points, dtype=float), 4)
    world = CollisionWorld(mp)
    corners = None
    try:
        if corner_radius_m is None:
            route, corners = _corners(mp, mission, route, clr, world)
        params = ScheduleParams(
            transition_m=(_default_transition_m(mission) if transition_m is None
                          else float(transition_m)),
            corner_radius_m=DEFAULT_CORNER_RADIUS_M if corner_radius_m is None else float(corner_radius_m),
            corners=corners, spacing_margin_m=_spacing_margin_m(mission))
        res = build_schedule(mp, mission, route, world.clearance, params,
                             prescreen_fn=analytic_clearance(mp))
    except PlanningError as exc:       # the plot of the failure shows the route it had
        exc.route = tuple((float(x), float(y)) for x, y in route)
        raise
    t2 = time.perf_counter()
    return _report(res, rr, mission, {"route": t1 - t0, "schedule": t2 - t1, "total": t2 - t0},
                   clr, pref)


def _spacing_margin_m(mission: Mission) -> float:
    """The margin beyond the alert radius of the shapes' spacing: SPACING_MARGIN_M, plus the
    longest hull's length for vessels (their along-track error through shape changes and
    slow corners; tests/vehicles/test_vessel_runs.py, the paper mission on Otters)."""
    lengths = [float(v.hull.length_m) for v in mission.vehicles if v.hull is not None]
    return SPACING_MARGIN_M + (max(lengths) if lengths else 0.0)


def _default_transition_m(mission: Mission) -> float:
    """The transition length: DEFAULT_TRANSITION_M, or for vessels the length they can fly
    the largest lateral move of any candidate shape in (executor/vehicles/model.py
    ``transition_length_m``, with the corners' headroom)."""
    from executor.vehicles.model import transition_length_m, vessel_models
    from planner.corners import RADIUS_HEADROOM

    vessels = vessel_models(mission)
    if not vessels:
        return DEFAULT_TRANSITION_M
    from planner.shapes import candidate_shapes, min_spacing_m

    ids = list(mission.ids)
    rv = resolve_reference_vehicle(mission)
    ref = {i: (float(mission.formation.reference[i][0]), float(mission.formation.reference[i][1]))
           for i in ids}
    shapes = candidate_shapes(ref, rv, min_spacing_m([mission.vehicle(i).alert_radius
                                                      for i in ids], _spacing_margin_m(mission)))
    y0 = shapes[0].array(ids)[:, 1]
    move = max(float(np.max(np.abs(s.array(ids)[:, 1] - y0))) for s in shapes)
    return max(DEFAULT_TRANSITION_M, round(transition_length_m(
        vessels, float(mission.reference_speed), move, RADIUS_HEADROOM), 1))


def _corners(mp: Map, mission: Mission, route: np.ndarray, clearance_m: float, world: Any
             ) -> tuple[np.ndarray, tuple[tuple[float, float], ...]]:
    """The route (route points moved outward where a corner needs it) and its corners: as
    large as the map allows up to what the reference formation needs at the reference speed
    (planner/corners.py)."""
    from planner.corners import choose_corners, formation_radius_m

    ids = list(mission.ids)
    rv = resolve_reference_vehicle(mission)
    y = np.array([mission.formation.reference[i][1] for i in ids], dtype=float)
    cross = float(np.max(np.abs(y - mission.formation.reference[rv][1])))
    radius = formation_radius_m(cross, float(mission.reference_speed),
                                min(v.max_speed for v in mission.vehicles),
                                min(v.max_accel for v in mission.vehicles))
    from executor.vehicles.model import corner_radius_m, vessel_models
    from planner.corners import RADIUS_HEADROOM

    vessels = vessel_models(mission)
    if vessels:
        radius = max(radius, corner_radius_m(vessels, float(mission.reference_speed), cross,
                                             RADIUS_HEADROOM))
    waypoints = {tuple(np.round(np.asarray(p, float), 4)) for p in mp.waypoints}
    fixed = [tuple(p) in waypoints for p in route]

    def segment_ok(a: np.ndarray, b: np.ndarray) -> bool:
        return world.segment_keeps(a, b, clearance_m)

    return choose_corners(route, mp, clearance_m, radius, segment_ok, fixed)


def _report(res: ScheduleResult, rr: Any, mission: Mission, timings: dict[str, float],
            clr: float, pref: float) -> PlanReport:
    sch = res.schedule
    path = res.path
    prof = res.profile
    ids = list(sch.ids)
    rd = np.array([mission.vehicle(i).danger_radius for i in ids], dtype=float)
    offs = sch.offsets_at(prof.s)  # (M, N, 2)
    y = offs[..., 1]
    w_f = (y + rd[None]).max(axis=1) - (y - rd[None]).min(axis=1)
    switches = []
    for prev, seg in zip(sch.segments, sch.segments[1:]):
        sig = float(path.sigma_at(seg.s_start))
        xy = path.position(sig)
        switches.append(Switch(s=float(seg.s_start), sigma=sig, t=sig / mission.reference_speed,
                               xy=(float(xy[0]), float(xy[1])), from_formation=prev.formation,
                               to_formation=seg.formation))
    return PlanReport(schedule=sch, route=rr, result=res, profile=prof, w_f=w_f,
                      switches=tuple(switches), timings=timings, mission=mission,
                      route_clearance_m=clr, preferred_clearance_m=pref)
