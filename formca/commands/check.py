"""`formca check MISSION [--schedule FILE]`: formation-stability certificate table.

Parses arguments and prints; the certificates come from executor.control.stability, and nothing
here simulates or writes files.
"""

from __future__ import annotations

import argparse
from typing import Any

from formats.errors import EXIT_FAILED, EXIT_OK

HELP = ("Certify formation stability: slowest closed-loop eigenvalue of every formation "
        "representation in the schedule and of the augmented topologies Level 2 can create. "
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


def format_table(rows: list[Any]) -> str:
    """The certificate table as fixed-width text, one row per certificate.

    Parameters
    ----------
    rows : list of :class:`executor.control.stability.Certificate` (``name``, ``topology``,
        ``slowest`` [1/s], ``stable``).

    Returns
    -------
    str, a header line, a dashed rule, then one line per row (no trailing newline).
    """
    head = ("representation", "topology", "slowest eigenvalue [1/s]", "stable")
    body = []
    for r in rows:
        lam = complex(r.slowest)
        eig = f"{lam.real:+.3f} {'+-' if lam.imag else '  '} {abs(lam.imag):.3f}j"
        body.append((r.name, r.topology, eig, "yes" if r.stable else "NO"))
    widths = [max(len(x[k]) for x in [head, *body]) for k in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip()
             for row in [head, *body]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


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
    rows = certificate_table(mission, schedule, gains=gains)
    print(f"formca check {args.mission}: controller {gains.name}, {what}")
    if gains.name != "paper":
        from executor.control.synthesis import describe

        print(describe(gains))
    print(format_table(rows))
    bad = [r for r in rows if not r.stable]
    if bad:
        print(f"{len(bad)} of {len(rows)} representations are NOT stable")
        return EXIT_FAILED
    print(f"all {len(rows)} representations are stable")
    return EXIT_OK
