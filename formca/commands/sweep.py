"""`formca sweep CAMPAIGN --out DIR`: run a campaign of encounters x methods x seeds on Dask.

Parses arguments and prints; the work is campaign.engine.run_sweep (imported inside run(),
so `formca --help` stays light), then campaign.report writes DIR/report.md.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from formats.errors import EXIT_FAILED, EXIT_OK

HELP = ("Run a campaign (docs/campaigns.md): one headless production run per (encounter, "
        "method, vehicle model, seed) on a Dask LocalCluster (default) or an existing cluster "
        "(--scheduler). "
        "Rows stream into DIR/results.jsonl (journal) and DIR/results.parquet; DIR/report.md "
        "and figures are written at the end. Exit 0 when every task has a row (rows may carry "
        "a task's error); 1 when a lost worker left tasks without a run; 2 on bad input; "
        "128+signal when interrupted (finished rows are kept; --resume continues).")


def _workers(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def add_parser(subparsers: Any) -> None:
    """Register the ``sweep`` sub-command.

    Parameters
    ----------
    subparsers : the ``add_subparsers()`` action of the ``formca`` parser.
    """
    p = subparsers.add_parser("sweep", help="run a campaign of encounters x methods on Dask",
                              description=HELP)
    p.add_argument("campaign", metavar="CAMPAIGN", help="campaign YAML file")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", metavar="N", type=_workers, default=None,
                   help="LocalCluster worker processes, one thread each (default: the core count)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="submit to an existing Dask cluster, e.g. tcp://10.0.0.5:8786 "
                        "(workers need formca installed)")
    p.add_argument("--resume", action="store_true",
                   help="skip tasks already recorded in DIR (same campaign file)")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep every task's run directory as DIR/runs/<task>/")


def run(args: argparse.Namespace) -> int:
    """Run the sweep and the report, print a one-line account and the output paths.

    Parameters
    ----------
    args : argparse.Namespace of the ``sweep`` sub-command (``campaign``, ``out``,
        ``workers``, ``scheduler``, ``resume``, ``keep_runs``).

    Returns
    -------
    int, the exit code: 0 when every task has a row, 1 when a lost worker left tasks without
        a run, 128 + signal when interrupted.

    Raises
    ------
    InputError
        For a bad campaign file (before any kernel is compiled).
    """
    from campaign.engine import SweepInterrupted, run_sweep
    from campaign.spec import load_campaign
    from formca.commands.common import ensure_kernels

    load_campaign(args.campaign)     # bad input fails here, before any compiling
    ensure_kernels()                 # once, here, rather than in every worker

    def log(msg: str) -> None:
        print(f"formca sweep: {msg}", file=sys.stderr)

    try:
        res = run_sweep(args.campaign, args.out, workers=args.workers, scheduler=args.scheduler,
                        resume=args.resume, keep_runs=args.keep_runs, log=log)
    except SweepInterrupted as exc:
        r = exc.result
        print(f"formca sweep: interrupted; {r.ran} rows recorded this time in {r.out_dir}/ "
              f"(--resume continues)", file=sys.stderr)
        return exc.exit_code
    from campaign.report import write_report

    rep = write_report(res.out_dir)
    rate = 60.0 * res.ran / res.wall_s if res.wall_s > 0 else 0.0
    errs = ", ".join(f"{n} {k}" for k, n in sorted(res.errors.items())) or "none"
    print(f"formca sweep {args.campaign}: {res.tasks} tasks, {res.ran} run now"
          + (f", {res.skipped} already recorded" if res.skipped else "")
          + f", errors: {errs}; {res.wall_s:.1f} s wall ({rate:.1f} runs/min)")
    print(f"  {res.out_dir}/results.parquet")
    print(f"  {rep}")
    return EXIT_FAILED if res.errors.get("lost") else EXIT_OK
