"""Campaign throughput and scheduling overhead of `formca sweep` (LocalCluster).

Runs a 200-task campaign (the 22 Imazu situations + 78 random encounters, 36 s simulated on
a 60 m open-water route, methods predictive and paper) with one worker process per core and
reports:

* throughput: runs per minute (wall) and the real-time factor per core
  (simulated seconds / (wall seconds x workers));
* scheduling overhead per task: the time a worker spends on a task outside
  executor.runtime.run (mission building, planning, row building: task_wall_s - run_wall_s)
  plus the idle gap before the worker's next task (queueing, transfer, result hand-back),
  against the task's run time. Requirement: at most 5 % of the run time;
* the per-worker schedule cache: planning time of cache misses against hits.

Usage: python bench/sweep_bench.py [--workers N] [--count N] [--duration S] [--keep DIR]
Exit 1 when the overhead exceeds 5 %.
"""

from __future__ import annotations

# isort: off
import formca  # noqa: F401  (before numpy: it pins numpy's SIMD kernels)
# isort: on
import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: The requirement checked by this bench: overhead per task <= 5 % of its run time.
MAX_OVERHEAD_FRAC = 0.05

CAMPAIGN = """\
name: sweep-bench
route_m: 60
duration_s: {duration}
encounters:
  - standard: {{set: imazu, t_ca: 15, spawn_lead_s: 10}}
  - random: {{count: {count}, seed: 1, uos: [1, 3], speed: [0.3, 2.0], t_ca: [10, 20], spawn_lead_s: 10,
             noise: [0.0, 0.05], faults: 0.2, islands: 0.3}}
methods: [predictive, paper]
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--count", type=int, default=78, help="random encounters (default 78: 200 tasks)")
    ap.add_argument("--duration", type=float, default=36.0, help="simulated seconds per run")
    ap.add_argument("--keep", default=None, help="write the sweep here (default: a temp dir)")
    args = ap.parse_args()

    import pandas as pd

    from campaign.engine import run_sweep

    tmp = Path(args.keep or tempfile.mkdtemp(prefix="sweep-bench-"))
    tmp.mkdir(parents=True, exist_ok=True)
    cfile = tmp / "campaign.yaml"
    cfile.write_text(CAMPAIGN.format(duration=args.duration, count=args.count))
    out = tmp / "out"
    t0 = time.perf_counter()
    res = run_sweep(cfile, out, workers=args.workers, progress=False)
    wall = time.perf_counter() - t0
    df = pd.read_parquet(out / "results.parquet")
    ok = df[df["error"].isna()].copy()
    n = len(ok)
    sim = float(ok["sim_time_s"].sum())
    # the loop of the sweep proper: first task start to last task end (cluster start-up excluded)
    span = float(df["finished_at"].max() - df["started_at"].min())
    gaps = []
    for _, g in ok.sort_values("started_at").groupby("worker"):
        s = g["started_at"].to_numpy()
        f = g["finished_at"].to_numpy()
        gaps += list(s[1:] - f[:-1])
    in_task = (ok["task_wall_s"] - ok["run_wall_s"]).to_numpy()
    run = ok["run_wall_s"].to_numpy()
    overhead = (float(in_task.sum()) + float(sum(gaps))) / n
    frac = overhead / float(run.mean())
    miss = ok.loc[ok["plan_cached"] == False, "plan_wall_s"]  # noqa: E712
    hit = ok.loc[ok["plan_cached"] == True, "plan_wall_s"]  # noqa: E712

    print(f"sweep bench: {res.tasks} tasks ({n} runs, {res.tasks - n} errors), {args.workers} workers, "
          f"{args.duration:g} s simulated each; load average {os.getloadavg()[0]:.1f}")
    print(f"  wall {wall:.1f} s end to end (sweep loop {span:.1f} s, cluster start-up and report the rest)")
    print(f"  throughput: {60.0 * n / span:.1f} runs/min in the loop ({60.0 * n / wall:.1f} end to end); "
          f"real-time factor per core {sim / (span * args.workers):.1f}x "
          f"(simulated {sim:.0f} s in {span:.0f} s x {args.workers} workers)")
    print(f"  run time per task: median {statistics.median(run):.2f} s, mean {run.mean():.2f} s "
          f"(executor.runtime.run)")
    print(f"  overhead per task: {1e3 * overhead:.1f} ms = {100 * frac:.2f} % of the mean run time "
          f"(in-task {1e3 * in_task.mean():.1f} ms: mission + planning + row; gaps between tasks "
          f"{1e3 * (sum(gaps) / n):.1f} ms: queueing, transfer) -> "
          f"{'OK' if frac <= MAX_OVERHEAD_FRAC else 'FAIL'} (limit {100 * MAX_OVERHEAD_FRAC:.0f} %)")
    if len(miss):
        print(f"  schedule cache: {len(miss)} misses, median {1e3 * miss.median():.1f} ms planning; "
              f"{len(hit)} hits, median {1e3 * hit.median():.3f} ms "
              f"(a miss costs {100 * miss.median() / float(run.mean()):.1f} % of a mean run)")
    print(f"  outputs in {out}")
    return 0 if frac <= MAX_OVERHEAD_FRAC else 1


if __name__ == "__main__":
    sys.exit(main())
