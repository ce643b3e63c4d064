"""`formca plan MAP`: plan the route, build and validate the geometry schedule, write it (and a
plot), and print a short human summary.

Parses arguments and prints; the planning is planner.api's. Writes the schedule only after
success; with ``--plot`` a failure is drawn instead (where and why planning stopped).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from formats.errors import EXIT_OK, InputError

HELP = ("Level 1 (paper Sec. III-A): plan a route through MAP with OMPL, compare the formation's "
        "lateral width w_F with the free clearance w_C along it, and write the sequence of "
        "formation geometries, validated collision-free with FCL. Exit 0 on success, 1 when no "
        "route or no collision-free schedule exists, 2 on bad input (no file is written then).")


def add_parser(subparsers: Any) -> None:
    """Register the ``plan`` sub-command.

    Parameters
    ----------
    subparsers : the ``add_subparsers()`` action of the ``formca`` parser.
    """
    p = subparsers.add_parser("plan", help="plan the route and the geometry schedule",
                              description=HELP)
    p.add_argument("map", metavar="MAP", help="map YAML file (format: docs/formats.md)")
    p.add_argument("-o", "--output", metavar="FILE", default=None,
                   help="schedule YAML to write (default: <MAP stem>.schedule.yaml in the "
                        "current directory)")
    p.add_argument("--mission", metavar="FILE", default=None,
                   help="mission YAML giving the fleet (radii) and the reference formation; its "
                        "map: key is ignored in favour of MAP. Default: the paper's 3-vehicle "
                        "fleet and triangle")
    p.add_argument("--plot", metavar="PNG", default=None,
                   help="also draw the map, route, formation footprints at every switch and the "
                        "w_C / w_F profiles into this PNG")
    p.add_argument("--planner", metavar="NAME", default=None,
                   help="OMPL planner, case-insensitive: bitstar (default), rrtstar, rrtconnect, "
                        "...; an unknown name is rejected with the list of choices")
    p.add_argument("--time-limit", metavar="S", type=float, default=1.0,
                   help="route planning budget for the whole route in seconds (default 1)")
    p.add_argument("--seed", metavar="N", type=int, default=0,
                   help="OMPL random seed (default 0); same map, mission and seed give the same "
                        "schedule bytes")


def _load(args: argparse.Namespace) -> tuple[Any, Any]:
    from formats.maps import load_map
    from formats.mission import paper_mission, parse_mission, with_map

    if args.mission is None:
        mp = load_map(args.map)
        return mp, paper_mission(mp)
    import hashlib

    from formats.yamlio import Node, read_yaml

    mpath = Path(args.mission)
    data = read_yaml(mpath)
    # the fleet's danger radius decides the start/goal/via checks: parse the mission against
    # the map loaded leniently first, then load the map again with the fleet's radius
    mp0 = load_map(args.map, danger_radius_m=0.0)
    mission = parse_mission(Node(data, str(mpath)), base_dir=mpath.parent,
                            sha256=hashlib.sha256(mpath.read_bytes()).hexdigest(), map_override=mp0)
    mp = load_map(args.map, danger_radius_m=mission.max_danger_radius)
    return mp, with_map(mission, mp)


def _check_args(args: argparse.Namespace) -> None:
    if not args.time_limit > 0:
        raise InputError("command line", "--time-limit", f"must be > 0 seconds, got {args.time_limit:g}")
    if args.seed < 0:
        raise InputError("command line", "--seed", f"must be >= 0, got {args.seed}")
    if args.planner is not None:
        from planner.route import PLANNERS

        names = list(PLANNERS)
        by_lower = {n.lower(): n for n in names}
        if args.planner.lower() in by_lower:
            args.planner = by_lower[args.planner.lower()]
        if args.planner not in names:
            raise InputError("command line", "--planner",
                             f"unknown planner {args.planner!r} (choose from {', '.join(names)})")


def summary(report: Any, map_path: str, out: Path, plot: Path | None) -> str:
    """The human summary printed by ``formca plan`` (a few lines).

    Parameters
    ----------
    report : :class:`planner.api.PlanReport` of the plan.
    map_path : str, the MAP argument as given.
    out : Path the schedule was written to.
    plot : Path the plot was written to, or None (no plot).

    Returns
    -------
    str, the lines joined by newlines (no trailing newline).
    """
    sch = report.schedule
    res = report.result
    rr = report.route
    mission = report.mission
    path = res.path
    v = mission.reference_speed
    lines = [
        f"map {map_path} ({sch.map_name}): {len(mission.ids)} vehicles, RV {res.reference_vehicle}, "
        f"reference w_F {res.shapes[0].width(list(sch.ids), _danger(mission, sch)):.1f} m",
        f"route: {sch.length_m:.2f} m through {len(sch.route)} points, planner {rr.planner}, "
        f"clearance >= {report.route_clearance_m:.2f} m required, {rr.min_clearance_m:.2f} m kept; "
        f"{_corners(sch)}"
        + ("" if getattr(rr, "deterministic", True) else
           " (the clock ended OMPL: the route may differ between runs; raise --time-limit)"),
        *([f"route budget raised to {rr.budget_s:g} s for a narrow passage "
           f"({rr.escalations} doubling{'s' if rr.escalations > 1 else ''} of --time-limit)"]
          if getattr(rr, "escalations", 0) else []),
        "segments (s along the route; t at the reference speed "
        f"{v:g} m/s):",
    ]
    for g in sch.segments:
        t0 = float(path.sigma_at(g.s_start)) / v
        t1 = float(path.sigma_at(g.s_end)) / v
        line = f"  s {g.s_start:7.1f} - {g.s_end:7.1f} m  t {t0:5.1f} - {t1:5.1f} s  {g.formation}"
        if g.reason:
            line += f": {g.reason}"
        lines.append(line)
    if report.switches:
        sw = ", ".join(f"s = {x.s:.1f} m (t = {x.t:.1f} s) -> {x.to_formation}" for x in report.switches)
        lines.append(f"switches: {sw}")
    else:
        lines.append("switches: none (the reference formation fits everywhere)")
    val = sch.validation
    sweep = res.sweep
    steps = sweep.closed_from
    closed = ("" if val.closed_loop_min_clearance_m is None else
              f", {val.closed_loop_min_clearance_m:.2f} m closed loop")
    lines.append(f"validation: collision_free {str(val.collision_free).lower()}, min clearance "
                 f"{val.min_clearance_m:.2f} m nominal{closed} beyond the danger radii "
                 f"({sweep.positions.shape[1]} vehicles x {steps} control steps, nominal and "
                 f"closed loop; FCL near the limit"
                 f"{f'; {len(res.fixes)} fixed by the sweep' if res.fixes else ''})")
    t = report.timings
    lines.append(f"planning time: {t['total']:.2f} s (route {t['route']:.2f} s, schedule and "
                 f"validation {t['schedule']:.2f} s)")
    lines.append(f"schedule written to {out}")
    if plot is not None:
        lines.append(f"plot written to {plot}")
    return "\n".join(lines)


def _corners(sch: Any) -> str:
    """How the smooth path turns the route's corners, in a few words."""
    if sch.corners is None:
        return f"corners filleted with r = {sch.corner_radius_m:g} m"
    radii = [r for r, _ in sch.corners]
    if not radii:
        return "no corners"
    lo, hi = min(radii), max(radii)
    span = f"r = {lo:.1f} m" if hi - lo < 0.05 else f"r = {lo:.1f}-{hi:.1f} m"
    return f"{len(radii)} corners with spirals, {span}"


def _danger(mission: Any, sch: Any) -> Any:
    import numpy as np

    return np.array([mission.vehicle(i).danger_radius for i in sch.ids], dtype=float)


def run(args: argparse.Namespace) -> int:
    """Plan, write the schedule (and plot), print the summary.

    Parameters
    ----------
    args : argparse.Namespace of the ``plan`` sub-command (``map``, ``output``, ``mission``,
        ``plot``, ``planner``, ``time_limit``, ``seed``); ``planner`` is replaced by its
        canonical spelling.

    Returns
    -------
    int, the exit code: 0 on success.

    Raises
    ------
    InputError
        Bad input (exit 2); nothing is written then.
    PlanningError
        No route or no collision-free schedule (exit 1); nothing is written then but the
        failure plot when ``--plot`` is given.
    """
    _check_args(args)
    mp, mission = _load(args)
    if args.mission is not None:
        from formca.commands.common import print_mission_warnings

        print_mission_warnings(mission)
    from formats.errors import PlanningError
    from formats.schedule import dump_schedule
    from planner.api import plan_report

    try:
        report = plan_report(mp, mission, planner=args.planner, time_limit_s=args.time_limit,
                             seed=args.seed)
    except PlanningError as exc:
        if args.plot:                      # show where and why (the schedule is not written)
            from planner.plot import plot_failure

            try:
                plot_failure(mp, exc, Path(args.plot), mission)
            except OSError as err:
                raise InputError(str(args.plot), "", f"cannot write the plot ({err.strerror})") from None
            print(f"plot of the failure written to {args.plot}")
        raise
    out = Path(args.output) if args.output else Path(f"{Path(args.map).stem}.schedule.yaml")
    plot = Path(args.plot) if args.plot else None
    tmp_plot = None
    if plot is not None:
        from planner.plot import plot_plan

        tmp_plot = plot.with_name(f".{plot.name}.{os.getpid()}.tmp.png")
        try:
            plot_plan(report, mp, tmp_plot)
        except OSError as exc:
            tmp_plot.unlink(missing_ok=True)
            raise InputError(str(plot), "", f"cannot write the plot ({exc.strerror})") from None
    try:
        dump_schedule(report.schedule, out)
    except OSError as exc:
        if tmp_plot is not None:
            tmp_plot.unlink(missing_ok=True)
        raise InputError(str(out), "", f"cannot write the schedule ({exc.strerror})") from None
    if tmp_plot is not None and plot is not None:
        tmp_plot.replace(plot)
    print(summary(report, args.map, out, plot))
    return EXIT_OK
