"""`formca warmup`: compile formca's kernels into numba's on-disk cache now, so that no
later run pays for it (executor/warmup.py)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from formats.errors import EXIT_OK

HELP = ("Compile the runtime's kernels into numba's on-disk cache by running short built-in "
        "scenes (Level 2 off and on, every avoidance policy, map obstacles, faults, a "
        "100-vehicle fleet). `make venv` does this once; `formca execute` and `formca sweep` "
        "do it first when it has not been done for the installed sources. Prints each "
        "scene's time; exit 0.")


def add_parser(subparsers: Any) -> None:
    """Register the ``warmup`` sub-command.

    Parameters
    ----------
    subparsers : the ``add_subparsers()`` action of the ``formca`` parser.
    """
    p = subparsers.add_parser("warmup", help="compile the kernels ahead of use", description=HELP)
    p.add_argument("--force", action="store_true",
                   help="run the scenes even when the kernels are already compiled")


def run(args: argparse.Namespace) -> int:
    """Compile the kernels (unless already done and not ``--force``), printing each scene's time.

    Parameters
    ----------
    args : argparse.Namespace of the ``warmup`` sub-command (``force``).

    Returns
    -------
    int, the exit code: 0.
    """
    from executor import warmup

    if warmup.is_warm() and not args.force:
        print(f"formca warmup: kernels already compiled ({warmup.stamp_path().parent})")
        return EXIT_OK
    total = warmup.warm(lambda label, s: print(f"  {label:<22} {s:6.1f} s", flush=True))
    print(f"formca warmup: kernels compiled in {total:.1f} s, cached in "
          f"{warmup.stamp_path().parent}", file=sys.stdout)
    return EXIT_OK
