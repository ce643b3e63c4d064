"""One campaign task on a worker: build the encounter's mission, apply the method, plan (cached
per worker process), run headless in a temporary directory, and turn the outputs into a row.

Runs inside Dask worker processes (``run_task`` is what ``formca sweep`` submits); never
raises for a failing task: the row then carries the error text.
"""

from __future__ import annotations

import json
import os
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

#: Schedules planned in this process, keyed by what planning depends on (map, fleet,
#: formation, reference speed, planning seed). Planning is deterministic, so a cached
#: schedule is the one a fresh plan would give (bench/sweep_bench.py measures the saving).
_SCHEDULES: dict[Any, Any] = {}

#: Most schedules kept per worker process (oldest dropped first).
SCHEDULE_CACHE_SIZE = 64


def _plan_key(mission) -> tuple:
    f = mission.formation
    return (mission.map, tuple(mission.vehicles), tuple(sorted(f.reference.items())), tuple(f.edges),
            f.reference_vehicle, float(mission.reference_speed), int(mission.seed))


def cached_schedule(mission) -> tuple[Any, bool]:
    """The schedule of ``mission`` (campaign.adapters.plan) and whether it came from the
    per-process cache (at most :data:`SCHEDULE_CACHE_SIZE` entries, oldest dropped first).

    Parameters
    ----------
    mission : formats.mission.Mission.

    Returns
    -------
    schedule : formats.schedule.Schedule.
    hit : bool, whether it came from the cache.
    """
    from campaign import adapters

    key = _plan_key(mission)
    hit = key in _SCHEDULES
    if not hit:
        if len(_SCHEDULES) >= SCHEDULE_CACHE_SIZE:
            _SCHEDULES.pop(next(iter(_SCHEDULES)))
        _SCHEDULES[key] = adapters.plan(mission)
    return _SCHEDULES[key], hit


def base_row(task: dict) -> dict:
    """The columns every row has, failed or not: identity, error (None), parameters.

    Parameters
    ----------
    task : dict, {"task", "method", "seed", "encounter": description} (campaign.encounters.tasks).

    Returns
    -------
    dict with "task", "encounter", "generator", "encounter_class", "method", "model" (the
    task's vehicle model, "point" when it has none), "seed", "error", "error_kind" and the
    description's ``p_*`` columns.
    """
    enc = task["encounter"]
    row = {"task": task["task"], "encounter": enc["encounter"], "generator": enc["generator"],
           "encounter_class": enc["class"], "method": task["method"],
           "model": str(task.get("model", "point")), "seed": int(task["seed"]),
           "error": None, "error_kind": None}
    row.update(enc["params"])
    return row


def error_row(task: dict, message: str, kind: str) -> dict:
    """A row for a task that produced no run.

    Parameters
    ----------
    task : dict, the task (campaign.encounters.tasks).
    message : str, the row's ``error``.
    kind : str, the row's ``error_kind``: ``task`` (the task itself failed) or ``lost`` (the
        infrastructure lost it).

    Returns
    -------
    dict, :func:`base_row` with the error set.
    """
    row = base_row(task)
    row["error"] = message
    row["error_kind"] = kind
    return row


def flatten_summary(summary: dict) -> dict:
    """summary.json fields as row columns: scalars under their own names, lists and dicts
    JSON-encoded (keys sorted).

    Parameters
    ----------
    summary : dict, a parsed summary.json.

    Returns
    -------
    dict, column -> scalar or JSON text.
    """
    out = {}
    for k, v in summary.items():
        if isinstance(v, (list, dict)):
            out[k] = json.dumps(v, sort_keys=True, separators=(",", ":"))
        else:
            out[k] = v
    return out


def count_collisions(events_jsonl: str | Path, vehicle_ids) -> tuple[int, int]:
    """Collision events recounted from the run's events.jsonl (a torn last line is skipped).

    Parameters
    ----------
    events_jsonl : str or Path, a run's events.jsonl.
    vehicle_ids : iterable of int, the fleet's vehicle ids.

    Returns
    -------
    fleet : int, collisions involving a vehicle (as ``a`` or ``b``).
    other : int, other collisions: UO-UO, UO-obstacle.
    """
    ids = {int(i) for i in vehicle_ids}
    fleet = other = 0
    with open(events_jsonl, encoding="utf-8") as f:
        for line in f:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            if ev.get("type") != "collision":
                continue
            if any(isinstance(x, int) and not isinstance(x, bool) and x in ids
                   for x in (ev.get("a"), ev.get("b"))):
                fleet += 1
            else:
                other += 1
    return fleet, other


def run_task(task: dict, bases: dict, keep_runs: bool = False) -> dict:
    """Run one task and return its row (see docs/campaigns.md, results schema).

    Parameters
    ----------
    task : {"task", "method", "model", "seed", "encounter": description}
        (campaign.encounters.tasks).
    bases : base missions by key (campaign.encounters.expand).
    keep_runs : also return the run's files under the row key ``_files`` ({name: bytes})
        (default False).

    Returns
    -------
    dict, the row: :func:`base_row`, the summary.json fields (:func:`flatten_summary`),
    ``fleet_collisions``, ``uo_collisions``, ``rv_path_m``, ``route_m``, ``extra_path_m`` [m]
    and the worker / timing columns. A failing task sets ``error`` (exception type and first
    message line) and ``error_kind`` "task"; the columns filled before the failure stay.
    """
    from campaign import adapters
    from campaign.encounters import task_mission
    from campaign.methods import apply_method

    started = time.time()
    t0 = time.perf_counter()
    row = base_row(task)
    row.update(worker=f"{socket.gethostname()}:{os.getpid()}", started_at=started,
               plan_cached=None, plan_wall_s=None, run_wall_s=None)
    try:
        mission = task_mission(task, bases)
        mission, kwargs = apply_method(task["method"], mission)
        tp = time.perf_counter()
        schedule, hit = cached_schedule(mission)
        row["plan_wall_s"] = time.perf_counter() - tp
        row["plan_cached"] = hit
        with tempfile.TemporaryDirectory(prefix="formca-task-") as d:
            tr = time.perf_counter()
            summary = adapters.run(mission, schedule, d, seed=int(task["seed"]), **kwargs)
            row["run_wall_s"] = time.perf_counter() - tr
            with open(Path(d) / "summary.json", encoding="utf-8") as f:
                written = json.load(f)
            fields = flatten_summary(written)
            fields.pop("seed", None)            # the task's seed (the same number)
            row.update(fields)
            fleet, other = count_collisions(Path(d) / "events.jsonl", mission.ids)
            row["fleet_collisions"] = fleet
            row["uo_collisions"] = other
            rv_id = int(written.get("reference_vehicle", adapters.fleet(mission)["ids"][0]))
            rv_path = adapters.rv_track_length_m(Path(d) / "trajectory.csv", rv_id)
            route = adapters.route_length_m(schedule)
            row["rv_path_m"] = round(rv_path, 4)
            row["route_m"] = round(route, 4)
            row["extra_path_m"] = round(rv_path - route, 4)
            if keep_runs:
                row["_files"] = {p.name: p.read_bytes() for p in sorted(Path(d).iterdir()) if p.is_file()}
            del summary
    except Exception as exc:  # noqa: BLE001 - every failure becomes the row's error
        row["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0] if str(exc) else type(exc).__name__
        row["error_kind"] = "task"
    row["finished_at"] = time.time()
    row["task_wall_s"] = time.perf_counter() - t0
    return row
