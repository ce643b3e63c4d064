"""The Level 1 property on many generated corridor maps: plan each one, execute the plan in
PyBullet, and tabulate what the property test (tests/planner/test_corridors.py) asserts on a
few: planned where a single vehicle can pass, executed with no danger entry and the goal
reached, and the executed clearance against the plan's closed-loop figure.

Prints the table of docs/validation.md (and one line per map that failed anything); writes
nothing unless ``--out`` is given (then each map's files and runs stay there).

Run: ``.venv/bin/python bench/plan_corridors.py [--seeds 200] [--first 0] [--workers 2]``
"""

from __future__ import annotations

# isort: off
import formca  # noqa: F401  (before numpy: it pins numpy's SIMD kernels)
# isort: on
import argparse
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def one(seed: int, root: str) -> dict:
    """Plan and fly corridor map ``seed`` under ``root``; the row of the table."""
    import numpy as np

    from executor.runtime import run
    from formats.errors import PlanningError
    from formats.mission import load_mission
    from planner.api import plan_report, route_clearance_m
    from planner.scheduling import TRACKING_MARGIN_M
    from tests.planner.corridors import generate, passable, single_file_fits_at_ends
    from tests.planner.test_corridors import executed_clearance

    case = generate(seed)
    folder = Path(root) / f"c{seed:04d}"
    _, ms_path = case.write(folder)
    mission = load_mission(ms_path)
    clr = route_clearance_m(mission)
    ok, widest = passable(mission.map, clr)
    row = {"seed": seed, "n": case.n_vehicles, "passable": ok, "widest": widest}
    try:
        plan_report(mission.map, mission)                   # warm: imports, caches
        t0 = time.perf_counter()
        rep = plan_report(mission.map, mission)
        row["plan_s"] = time.perf_counter() - t0
    except PlanningError as exc:
        row.update(planned=False, error=str(exc))
        return row
    sch = rep.schedule
    rd = max(v.danger_radius for v in mission.vehicles)
    row.update(planned=True, ends_fit=single_file_fits_at_ends(
        mission.map, np.asarray(sch.route), case.n_vehicles, rd, TRACKING_MARGIN_M),
        nominal=sch.validation.min_clearance_m, closed=sch.validation.closed_loop_min_clearance_m,
        escalations=rep.route.escalations)
    out = folder / "run"
    s = run(mission, sch, out_dir=out, plots=False)
    row.update(safe=bool(s.completed and s.goal_reached and s.danger_violations == 0
                         and s.collisions == 0),
               entries=s.danger_violations, collisions=s.collisions, goal=s.goal_reached,
               executed=executed_clearance(out, mission))
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200, help="number of maps (default 200)")
    ap.add_argument("--first", type=int, default=0, help="first seed (default 0)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--out", default=None, help="keep every map, schedule and run here")
    args = ap.parse_args(argv)
    seeds = list(range(args.first, args.first + args.seeds))
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or tmp
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as pool:
            rows = list(pool.map(one, seeds, [root] * len(seeds)))
    passable = [r for r in rows if r["passable"]]
    in_scope = [r for r in passable if r.get("planned") is False or r.get("ends_fit")]
    planned = [r for r in in_scope if r.get("planned")]
    safe = [r for r in planned if r.get("safe")]
    diff = [abs(r["executed"] - r["closed"]) for r in planned]
    t = sorted(r["plan_s"] for r in planned)

    def mm(key: str) -> str:
        v = [r[key] for r in planned]
        return f"{min(v):.3f} / {statistics.median(v):.3f}"

    print(f"corridor maps, seeds {seeds[0]}..{seeds[-1]} ({len(rows)} maps, "
          f"{sum(r['n'] for r in rows) / len(rows):.1f} vehicles on average)")
    print("| maps | passable (raster judge) | in scope (single file fits at both ends) | "
          "planned | executed safely | clearance beyond the danger radius, min / median: "
          "nominal, closed loop, executed [m] | executed - closed loop, max [m] | "
          "planning time median / p90 / max [s] |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {len(rows)} | {len(passable)} | {len(in_scope)} | {len(planned)} | {len(safe)} | "
          f"{mm('nominal')}, {mm('closed')}, {mm('executed')} | {max(diff):.4f} | "
          f"{statistics.median(t):.2f} / {t[int(0.9 * (len(t) - 1))]:.2f} / {t[-1]:.2f} |")
    esc = [r for r in planned if r.get("escalations")]
    if esc:
        print(f"budget escalations: {len(esc)} maps ({', '.join(str(r['seed']) for r in esc)})")
    for r in rows:
        if r["passable"] and not r.get("planned") and r.get("error"):
            print(f"seed {r['seed']}: not planned: {r['error']}")
        elif r.get("planned") and not r.get("safe"):
            print(f"seed {r['seed']}: {r['entries']} entries, {r['collisions']} collisions, "
                  f"goal {r['goal']}")
    return 0 if len(planned) == len(in_scope) and len(safe) == len(planned) else 1


if __name__ == "__main__":
    raise SystemExit(main())
