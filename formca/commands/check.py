"""`formca check MISSION [--schedule FILE]`: formation-stability certificate table.

Parses arguments and prints; the certificates come from executor.control.stability, and nothing
here simulates or writes files.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from formats.errors import EXIT_FAILED, EXIT_OK

HELP = ("Certify formation stability: slowest closed-loop eigenvalue of every formation "
        "representation in the schedule and of the augmented topologies Level 2 can create, "
        "with the delay margin and disturbance gain of the sampled loop. "
        "Exit 0 when all are stable, 1 otherwise, 2 on bad input.")


def add_parser(subparsers: Any) -> None:
    """Register the ``check`` sub-command.

    Parameters
    ----------
    subparsers : the ``add_subparsers()`` action of the ``formca`` parser.
    """
    p = subparsers.add_parser("check", help="formation-stability certificates",
                              description=HELP)
    p.add_argument("mission", metavar="MISSION", help="mission YAML file (format: docs/formats.md)")
    p.add_argument("--schedule", metavar="FILE", default=None,
                   help="geometry schedule YAML (from `formca plan`); default: plan the "
                        "mission's map now")


def _schedule_for(args: argparse.Namespace, mission: Any) -> tuple[Any, str]:
    if args.schedule is not None:
        from formats.schedule import load_schedule

        return load_schedule(args.schedule), f"schedule {args.schedule}"
    from planner.api import plan

    return plan(mission.map, mission), "schedule planned now"


def _delay_text(dm: Any) -> str:
    if dm is None:
        return "-"
    if dm.steps < 0:
        return "unstable"
    if dm.capped:
        return f">= {dm.cap * dm.dt:.1f} s"
    return f"{dm.seconds:.3f} s ({dm.steps} st)"


def _gain_text(g: Any) -> str:
    if g is None:
        return "-"
    return "inf" if not math.isfinite(g) else f"{g:.3f}"


def format_table(rows: list[Any]) -> str:
    """The certificate table as fixed-width text, one row per certificate.

    Columns: representation, topology, slowest eigenvalue [1/s], delay margin (the
    longest delay of received neighbour states, in whole control steps, that keeps the
    sampled loop stable: "d s (n st)", ">= cap s" when every delay searched is stable,
    "unstable" when even no delay is), dist. gain (H-infinity norm from a force
    disturbance per unit mass to the formation error [m per m/s^2], "inf" when the sampled
    loop is unstable), stable. A row without robustness data shows "-".

    Parameters
    ----------
    rows : list of :class:`executor.control.stability.Certificate` (``name``, ``topology``,
        ``slowest`` [1/s], ``stable``, ``delay``, ``dist_gain``).

    Returns
    -------
    str, a header line, a dashed rule, then one line per row (no trailing newline).
    """
    head = ("representation", "topology", "slowest eigenvalue [1/s]", "delay margin",
            "dist. gain", "stable")
    body = []
    for r in rows:
        lam = complex(r.slowest)
        eig = f"{lam.real:+.3f} {'+-' if lam.imag else '  '} {abs(lam.imag):.3f}j"
        body.append((r.name, r.topology, eig, _delay_text(getattr(r, "delay", None)),
                     _gain_text(getattr(r, "dist_gain", None)), "yes" if r.stable else "NO"))
    widths = [max(len(x[k]) for x in [head, *body]) for k in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip()
             for row in [head, *body]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def footnote(control_hz: float) -> str:
    """What the robustness columns of :func:`format_table` mean, one paragraph.

    Parameters
    ----------
    control_hz : float [Hz], the control rate of the sampled loop.

    Returns
    -------
    str, two lines (no trailing newline).
    """
    return (f"delay margin: longest constant delay of the neighbours' states (whole "
            f"{control_hz:g} Hz steps) keeping the sampled loop stable\n"
            f"dist. gain: H-inf norm, force disturbance per unit mass -> formation error, "
            f"sampled loop at {control_hz:g} Hz [m per m/s^2]")


def run(args: argparse.Namespace) -> int:
    """Print the certificate table.

    Parameters
    ----------
    args : argparse.Namespace of the ``check`` sub-command (``mission``, ``schedule``).

    Returns
    -------
    int, the exit code: 0 when every row is stable, 1 otherwise.

    Raises
    ------
    InputError
        For a bad mission or schedule file, or a schedule whose vehicle ids differ from the
        mission's.
    """
    from executor.control.controller import gains_for
    from executor.control.stability import certificate_table
    from formats.mission import load_mission
    from formca.commands.common import print_mission_warnings

    mission = load_mission(args.mission)
    print_mission_warnings(mission)
    gains = gains_for(mission)
    schedule, what = _schedule_for(args, mission)
    if schedule is not None and set(schedule.ids) != set(mission.ids):
        from formats.errors import InputError

        raise InputError(str(args.schedule or "schedule"), "segments[0].offsets",
                         f"vehicle ids {sorted(schedule.ids)} do not match the mission's "
                         f"{sorted(mission.ids)}")
    control_hz = 60.0                     # executor.runtime.RuntimeConfig.control_hz
    rows = certificate_table(mission, schedule, gains=gains, control_hz=control_hz)
    print(f"formca check {args.mission}: controller {gains.name}, {what}")
    if gains.name != "paper":
        from executor.control.synthesis import describe

        print(describe(gains))
    print(format_table(rows))
    print(footnote(control_hz))
    vessels = sorted({v.model for v in mission.vehicles if getattr(v, "hull", None) is not None})
    if vessels:
        print(f"vessels ({', '.join(vessels)}): these certificates are the formation controller's on "
              "the point model p'' = u; the vessels' guidance, autopilot and turn-rate limits "
              "are not in them (docs/design.md, \"Guidance, autopilot and allocation\")")
        if schedule is not None:
            from planner.closed_loop import cascade_bound

            cb = cascade_bound(mission, schedule)
            lin = ("the outer loop stayed linear" if cb.saturated_fraction == 0.0 else
                   f"commands saturated in {100 * cb.saturated_fraction:.1f} % of the steps, "
                   "so the bound is indicative only")
            print(f"inner loop along the schedule's closed loop ({cb.duration_s:.0f} s, no UOs): "
                  f"the vessels' acceleration departs from the command by up to "
                  f"{cb.d_max:.2f} m/s^2 (RMS {cb.d_rms:.2f}); its share of the formation "
                  f"error, ||e - e_point||_2 = {cb.share_l2:.2f} m s^0.5, is "
                  f"{'within' if cb.holds else 'ABOVE'} gamma ||d||_2 = {cb.gamma:.3f} x "
                  f"{cb.d_l2:.2f} = {cb.bound_l2:.2f} m s^0.5 ({lin})")
    bad = [r for r in rows if not r.stable]
    if bad:
        print(f"{len(bad)} of {len(rows)} representations are NOT stable")
        return EXIT_FAILED
    print(f"all {len(rows)} representations are stable")
    return EXIT_OK
