"""`formca execute MISSION`: plan (unless --schedule) and run the mission in PyBullet.

Parses arguments, shows a progress bar and prints where the outputs are; the work is
executor.runtime.run. Heavy modules are imported inside run() only.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path
from typing import Any

from formats.errors import EXIT_FAILED, EXIT_OK, InputError

HELP = ("Execute a mission online: real PyBullet physics (headless by default), the EDA "
        "controller, the geometry schedule (planned first unless --schedule is given). "
        "Writes schedule.yaml, trajectory.csv, events.jsonl, summary.json and Figs. 8-10 to "
        "--out. Exit 0 on success; 1 on a fleet collision (a contact involving a vehicle), a "
        "danger-area entry or goal not reached (contacts between UOs or of a UO with an "
        "obstacle are reported, not counted); "
        "2 on bad input; 128+signal when interrupted (files are still valid).")


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def add_parser(subparsers: Any) -> None:
    """Register the ``execute`` sub-command.

    Parameters
    ----------
    subparsers : the ``add_subparsers()`` action of the ``formca`` parser.
    """
    p = subparsers.add_parser("execute", help="run a mission in PyBullet (Level 2 runtime)",
                              description=HELP)
    p.add_argument("mission", metavar="MISSION", help="mission YAML file (format: docs/formats.md)")
    p.add_argument("--schedule", metavar="FILE", default=None,
                   help="geometry schedule from `formca plan` (default: plan now)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="output directory (default: runs/<mission name>)")
    p.add_argument("--gui", action="store_true", help="open PyBullet's window (default: headless)")
    p.add_argument("--realtime", action="store_true",
                   help="with --gui: pace the simulation to wall-clock time")
    p.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    p.add_argument("--seed", type=_seed, default=None, metavar="N",
                   help="random seed (default: the mission's seed)")
    p.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="stop after S simulated seconds (default: the mission's duration_s)")
    p.add_argument("--replay", metavar="GIF", default=None, help="also write an animated replay GIF")
    p.add_argument("--level2", choices=("auto", "on", "off"), default="auto",
                   help="reactive Level 2 (Algorithms 1/2, UOs, faults): auto = on when the "
                        "mission has UOs or faults (default), on, off")


def _gap(x: float) -> str:
    """A surface gap [m] for the console ("n/a" when no such pair occurred)."""
    return f"{x:.2f} m" if math.isfinite(x) else "n/a"


def safety_figures(summary: Any, has_uos: bool, has_obstacles: bool) -> str:
    """The run's safety figures, each named plainly: fleet collisions, danger-area
    entries, the smallest vehicle-vehicle / vehicle-UO / vehicle-obstacle surface gaps and
    the UO contacts.

    Parameters
    ----------
    summary : :class:`executor.runtime.Summary` of the run.
    has_uos : bool, the mission has UOs (adds the vehicle-UO gap and the UO contacts).
    has_obstacles : bool, the map has obstacles (adds the vehicle-obstacle gap).

    Returns
    -------
    str, the figures separated by commas; gaps [m], "n/a" where no such pair occurred.
    """
    parts = [f"fleet collisions {summary.collisions}",
             f"danger-area entries {summary.danger_violations}",
             f"min vehicle-vehicle gap {_gap(summary.min_separation_m)}"]
    if has_uos:
        parts.append(f"min vehicle-UO gap {_gap(summary.min_vehicle_uo_gap_m)}")
    if has_obstacles:
        parts.append(f"min vehicle-obstacle gap {_gap(summary.min_vehicle_obstacle_gap_m)}")
    if has_uos:
        parts.append(f"UO contacts {summary.uo_contacts} (not counted against the fleet)")
    return ", ".join(parts)


def run(args: argparse.Namespace) -> int:
    """Run the mission, print where the outputs are and the run's figures.

    Parameters
    ----------
    args : argparse.Namespace of the ``execute`` sub-command (``mission``, ``schedule``,
        ``out``, ``gui``, ``realtime``, ``no_plots``, ``seed``, ``duration``, ``replay``,
        ``level2``).

    Returns
    -------
    int, the exit code: 0 on success, 1 when a requirement failed, 128 + signal when
        interrupted.

    Raises
    ------
    InputError
        For bad input: mission or schedule file, ``--out`` a file, ``--replay`` a directory.
    """
    from formats.mission import load_mission
    from formca.commands.common import ensure_kernels, print_mission_warnings

    mission = load_mission(args.mission)
    print_mission_warnings(mission)
    schedule = None
    if args.schedule is not None:
        from formats.schedule import load_schedule

        schedule = load_schedule(args.schedule)
    from executor.runtime import check_inputs, plan_schedule
    from executor.runtime import run as run_mission

    out = Path(args.out) if args.out else Path("runs") / mission.name
    if out.exists() and not out.is_dir():
        raise InputError(str(out), "", "--out must be a directory, this is a file")
    if args.replay is not None and Path(args.replay).is_dir():
        raise InputError(str(args.replay), "", "--replay must be a file name (.gif), this is a directory")
    if schedule is not None:
        check_inputs(mission, schedule)
    else:
        seed = mission.seed if args.seed is None else args.seed
        print(f"formca execute: planning {mission.map.name} ...", file=sys.stderr)
        schedule = plan_schedule(mission, seed)

    ensure_kernels()
    duration = args.duration if args.duration is not None else mission.duration_s
    bar = None
    progress = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=round(duration), unit="s sim", file=sys.stderr, leave=False,
                   desc=f"execute {mission.name}")

        def progress(t: float) -> None:
            bar.n = min(round(t), bar.total)
            bar.refresh()
    try:
        summary = run_mission(mission, schedule, out_dir=out, seed=args.seed,
                              duration_s=args.duration, gui=args.gui, plots=not args.no_plots,
                              replay_gif=args.replay, progress=progress, level2=args.level2,
                              realtime=bool(args.realtime and args.gui))
    finally:
        if bar is not None:
            bar.close()
    d = summary.as_dict()
    print(f"formca execute {args.mission}: outputs in {out}/")
    for name in ("schedule.yaml", "trajectory.csv", "events.jsonl", "summary.json",
                 "fig8_trajectories.png", "fig9_speed_heading.png", "fig10_formation_error.png"):
        if (out / name).exists():
            print(f"  {out / name}")
    if args.replay and Path(args.replay).exists():
        print(f"  {args.replay}")
    loop = float(summary.details.get("loop_wall_time_s", 0.0))
    loop_rtf = f", loop alone {summary.sim_time_s / loop:.0f}x" if loop > 0 else ""
    print(f"  sim {summary.sim_time_s:.1f} s in {summary.wall_time_s:.2f} s wall "
          f"({summary.real_time_factor:.0f}x real time incl. start-up{loop_rtf}); "
          f"{safety_figures(summary, bool(mission.uos), bool(mission.map.obstacles))}, "
          f"peak / final formation error "
          f"{summary.max_formation_error_m:.2f} / {summary.final_formation_error_m:.3f} m, "
          f"waypoints {summary.waypoints_reached}/{summary.waypoints_total}"
          + (f", oldest neighbour message {float(d.get('max_message_age_s', 0.0)):.2f} s"
             if d.get("comms") is not None else ""))
    if summary.interrupted:
        sig = int(d.get("signal", signal.SIGINT))
        print(f"formca execute: interrupted by signal {sig}; outputs hold the run so far",
              file=sys.stderr)
        return 128 + sig
    if not summary.ok:
        print(f"formca execute: FAILED: {', '.join(d.get('failures', ['requirement not met']))}",
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK
