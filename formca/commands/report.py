"""`formca report DIR`: the campaign report (DIR/report.md and figures) from DIR/results.parquet.

Parses arguments and prints; the work is campaign.report.write_report (pandas and
matplotlib are imported inside run()).
"""

from __future__ import annotations

import argparse
from typing import Any

from formats.errors import EXIT_OK

HELP = ("Write DIR/report.md and its figures from DIR/results.parquet (a `formca sweep` "
        "output): per method and encounter class the runs, P(danger entry) and P(fleet "
        "collision) with 95 % Wilson intervals, minimum gaps, formation errors, time to goal, "
        "extra path length; figures of P(danger entry) against UO speed, minimum-gap "
        "histograms and the Imazu pass/fail grid; with disturbance axes (current, delay, loss) "
        "P(danger entry) and peak formation error per axis bin, the envelope (where P(danger "
        "entry) first exceeds 1 %) and predictive vs orca with Newcombe intervals. Exit 0, or 2 "
        "when DIR holds no results.")


def add_parser(subparsers: Any) -> None:
    """Register the ``report`` sub-command.

    Parameters
    ----------
    subparsers : the ``add_subparsers()`` action of the ``formca`` parser.
    """
    p = subparsers.add_parser("report", help="write the report of a sweep directory", description=HELP)
    p.add_argument("dir", metavar="DIR", help="a `formca sweep --out` directory")


def run(args: argparse.Namespace) -> int:
    """Write the report and print its path.

    Parameters
    ----------
    args : argparse.Namespace of the ``report`` sub-command (``dir``).

    Returns
    -------
    int, the exit code: 0.

    Raises
    ------
    InputError
        When DIR holds no results.parquet (exit 2).
    """
    from campaign.report import write_report

    path = write_report(args.dir)
    print(f"formca report {args.dir}: {path}")
    return EXIT_OK
