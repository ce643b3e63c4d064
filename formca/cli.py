"""formca command line: `formca plan`, `formca check`, `formca execute`, `formca sweep`,
`formca report`, `formca warmup`.

Parses arguments and maps errors to one stderr line and an exit code; the work is done by
the planner and executor packages (imported lazily so `formca --help` is instant).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys

from formats.errors import EXIT_BAD_INPUT, EXIT_FAILED, FormcaError
from formca import __version__

#: Sub-commands, in help order: (name, module providing add_parser(subparsers) and run(args)).
COMMANDS = (
    ("plan", "formca.commands.plan"),
    ("check", "formca.commands.check"),
    ("execute", "formca.commands.execute"),
    ("sweep", "formca.commands.sweep"),
    ("report", "formca.commands.report"),
    ("warmup", "formca.commands.warmup"),
)


def build_parser() -> argparse.ArgumentParser:
    """The ``formca`` argument parser with its sub-commands (:data:`COMMANDS`).

    A sub-command whose module is not installed is left out.

    Returns
    -------
    argparse.ArgumentParser; each sub-command sets ``_run`` (its module's ``run``) in the
        parsed namespace.
    """
    parser = argparse.ArgumentParser(
        prog="formca",
        description="Formation-based collision avoidance for groups of autonomous vehicles "
                    "(Yang, Naeem, Fei & Tu 2017). Level 1: `formca plan MAP` (OMPL route, w_F vs "
                    "w_C geometry schedule, FCL-validated). Level 2: `formca execute MISSION` "
                    "(PyBullet, EDA controller, Algorithms 1/2). `formca check MISSION`: "
                    "formation-stability certificates. `formca sweep CAMPAIGN` / `formca report DIR`: "
                    "campaigns of encounters x avoidance methods on Dask, and their report.",
        epilog="Exit codes: 0 success; 1 the run finished but a safety or mission requirement "
               "failed (or no route exists); 2 bad input.")
    parser.add_argument("--version", action="version", version=f"formca {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS:
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            continue
        mod.add_parser(sub)
        sub.choices[name].set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one ``formca`` command; errors become one stderr line.

    Parameters
    ----------
    argv : list of str, the arguments after the program name (default None: ``sys.argv[1:]``).

    Returns
    -------
    int, the exit code: the command's own; a :class:`FormcaError`'s ``exit_code``; 0 for
        ``--help`` / ``--version``; 2 on a usage error or no command (help on stderr);
        128 + SIGINT when interrupted; 1 on a broken pipe.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or usage error (2)
        return int(exc.code or 0)
    if getattr(args, "_run", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return int(args._run(args))
    except FormcaError as exc:
        print(f"formca {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"formca {args.command}: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT
    except BrokenPipeError:
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
