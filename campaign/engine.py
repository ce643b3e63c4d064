"""`formca sweep`: run every task of a campaign on Dask and stream the rows to the results.

A LocalCluster of worker processes (one thread each) or an existing cluster
(``scheduler=tcp://host:port``) runs campaign.worker.run_task per (encounter, method, seed);
rows are consumed with ``as_completed`` and recorded by campaign.results.ResultStore as they
arrive. SIGINT / SIGTERM stop the sweep cleanly: every finished row is kept (journal plus a
final results.parquet rewrite) and :class:`SweepInterrupted` is raised.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formats.errors import FormcaError, InputError

STATE = "sweep.json"

#: How often the result loop looks for finished tasks and for a stop signal [s]; workers
#: never wait for it (all tasks are submitted at once; bench/sweep_bench.py: 9 ms between tasks).
POLL_S = 0.05


class SweepInterrupted(FormcaError):
    """The sweep was stopped by a signal; ``signum`` says which (exit code 128 + signum)."""

    def __init__(self, signum: int, result: SweepResult) -> None:
        self.signum = int(signum)
        self.result = result
        self.exit_code = 128 + self.signum
        super().__init__(f"interrupted by signal {self.signum}")


@dataclass
class SweepResult:
    """What a sweep did: tasks of the campaign, skipped (already recorded), run now, rows
    with an error (by kind), wall time [s], and where the outputs are."""

    campaign: str
    out_dir: str
    tasks: int = 0
    skipped: int = 0
    ran: int = 0
    errors: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    engine: str = ""
    workers: int = 0


def _check_out_dir(out: Path, campaign, resume: bool) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(str(out), "", "--out must be a directory, this is a file")
    from campaign.results import JOURNAL, TABLE

    has_rows = (out / JOURNAL).exists() or (out / TABLE).exists()
    state = out / STATE
    if has_rows and not resume:
        raise InputError(str(out), "", "already holds sweep results; pass --resume to continue "
                                       "that sweep or choose another --out")
    if resume and state.exists():
        try:
            prev = json.loads(state.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            prev = {}
        if prev.get("sha256") and prev.get("sha256") != campaign.sha256:
            raise InputError(str(out), "", f"holds results of another campaign file "
                                           f"({prev.get('campaign')}); --resume needs the same file")


def _start_client(workers: int | None, scheduler: str | None):
    """(client, cluster or None, description). The LocalCluster's processes are started with
    SIGINT ignored (they inherit it), so Ctrl-C in a terminal, which reaches the whole process
    group, stops the sweep through the driver alone instead of killing workers mid-task."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise InputError("--scheduler", "",
                             f"cannot reach the Dask scheduler at {scheduler} ({exc})") from None
        return client, None, f"scheduler {scheduler}"
    n = int(workers or os.cpu_count() or 1)
    main = threading.current_thread() is threading.main_thread()
    prev = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
    finally:
        if main:
            signal.signal(signal.SIGINT, prev)
    return Client(cluster), cluster, f"LocalCluster, {n} worker processes"


def run_sweep(campaign_path: str | Path, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, keep_runs: bool = False,
              progress: bool | None = None, log: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or resume) the campaign in ``campaign_path``, writing rows into ``out_dir``.

    Parameters
    ----------
    campaign_path : str or Path, the campaign file.
    out_dir : str or Path, the sweep directory (created).
    workers : LocalCluster worker processes (default: the core count); ignored with
        ``scheduler``.
    scheduler : address of an existing Dask scheduler (``tcp://host:port``).
    resume : skip tasks already recorded in out_dir (rows of tasks a lost worker never
        finished, ``error_kind == "lost"``, are run again).
    keep_runs : keep every task's run directory as out_dir/runs/<task>/.
    progress : progress bar on stderr (default: when stderr is a terminal).
    log : called with one-line status messages.

    Returns
    -------
    SweepResult.

    Raises
    ------
    InputError
        Bad campaign file, out_dir in use, unreachable scheduler.
    SweepInterrupted
        SIGINT / SIGTERM; every finished row is recorded first.
    """
    from campaign.encounters import expand
    from campaign.encounters import tasks as make_tasks
    from campaign.results import ResultStore
    from campaign.spec import load_campaign

    t_start = time.perf_counter()
    say = log or (lambda s: None)
    campaign = load_campaign(campaign_path)
    out = Path(out_dir)
    _check_out_dir(out, campaign, resume)
    encounters, bases = expand(campaign)
    all_tasks = make_tasks(campaign, encounters)
    store = ResultStore(out)
    done = store.load() if resume else {}
    pending = [t for t in all_tasks if t["task"] not in done or done[t["task"]].get("error_kind") == "lost"]
    result = SweepResult(campaign=str(campaign_path), out_dir=str(out), tasks=len(all_tasks),
                         skipped=len(all_tasks) - len(pending))
    _write_state(out, campaign_path, campaign, len(all_tasks))

    stop: dict[str, Any] = {"sig": None}
    old = _catch_signals(stop)
    client = cluster = None
    try:
        if pending and stop["sig"] is None:
            client, cluster, engine = _start_client(workers, scheduler)
            result.engine = engine
            result.workers = len(client.scheduler_info().get("workers", {}))
            say(f"{len(pending)} tasks on {engine} ({result.workers} workers)"
                + (f"; {result.skipped} already recorded" if result.skipped else ""))
            _run_pending(client, pending, bases, store, keep_runs, out, stop, result, progress)
    finally:
        store.write_table()
        store.close()
        for sg, h in old.items():
            signal.signal(sg, h)
        _close(client, cluster)
        result.wall_s = time.perf_counter() - t_start
        for row in store.rows.values():
            if row.get("error_kind"):
                result.errors[row["error_kind"]] = result.errors.get(row["error_kind"], 0) + 1
    if stop["sig"] is not None:
        raise SweepInterrupted(stop["sig"], result)
    return result


def _write_state(out: Path, campaign_path: str | Path, campaign: Any, n_tasks: int) -> None:
    """Create ``out`` and write its state file: the campaign, its hash, tasks, methods,
    models, seeds."""
    out.mkdir(parents=True, exist_ok=True)
    (out / STATE).write_text(json.dumps({"campaign": str(campaign_path), "name": campaign.name,
                                         "sha256": campaign.sha256, "tasks": n_tasks,
                                         "methods": list(campaign.methods),
                                         "models": list(campaign.models),
                                         "seeds": list(campaign.seeds)}, indent=2) + "\n",
                             encoding="utf-8")


def _catch_signals(stop: dict[str, Any]) -> dict[signal.Signals, Any]:
    """On the main thread, record SIGINT / SIGTERM in ``stop["sig"]`` instead of stopping;
    returns the handlers replaced (to be restored), none off the main thread."""
    old: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        def _handler(signum, frame):  # noqa: ARG001
            stop["sig"] = signum
        for sg in (signal.SIGINT, signal.SIGTERM):
            old[sg] = signal.signal(sg, _handler)
    return old


def _close(client: Any, cluster: Any) -> None:
    """Close the Dask client and the local cluster (either may be None), errors ignored."""
    if client is not None:
        try:
            client.close(timeout=10)
        except Exception:  # noqa: BLE001 - shutting down anyway
            pass
    if cluster is not None:
        try:
            cluster.close(timeout=10)
        except Exception:  # noqa: BLE001
            pass


def _run_pending(client, pending: list[dict], bases: dict, store, keep_runs: bool, out: Path,
                 stop: dict, result: SweepResult, progress: bool | None) -> None:
    from distributed import as_completed

    from campaign.worker import error_row, run_task

    [bases_f] = client.scatter([bases], broadcast=True, hash=False)
    token = uuid.uuid4().hex[:8]
    futures = {}
    for t in pending:
        f = client.submit(run_task, t, bases_f, keep_runs, key=f"formca-{t['task']}-{token}",
                          pure=False, retries=0)
        futures[f.key] = (f, t)
    show = sys.stderr.isatty() if progress is None else progress
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=len(pending), unit="task", file=sys.stderr, leave=False, desc="sweep")
    try:
        ac = as_completed([f for f, _ in futures.values()])
        remaining = len(futures)
        while remaining and stop["sig"] is None:
            batch = ac.next_batch(block=False)
            if not batch:
                time.sleep(POLL_S)
                store.maybe_rewrite()
                continue
            for fut in batch:
                _, task = futures[fut.key]
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - the task was lost, not run
                    text = f"{type(exc).__name__}: {exc}".splitlines()[0]
                    row = error_row(task, f"worker lost: {text}", "lost")
                files = row.pop("_files", None)
                if files:
                    rdir = out / "runs" / task["task"]
                    rdir.mkdir(parents=True, exist_ok=True)
                    for name, data in files.items():
                        (rdir / name).write_bytes(data)
                store.append(row)
                result.ran += 1
                remaining -= 1
                if bar is not None:
                    bar.update(1)
            store.maybe_rewrite()
        if stop["sig"] is not None:
            client.cancel([f for f, _ in futures.values()], force=True)
    finally:
        if bar is not None:
            bar.close()
