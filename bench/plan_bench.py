"""Benchmark Level 1: the route planners' time and route length against the exact shortest
route, and ``formca plan``'s whole planning time (route, corners, schedule, nominal and
closed-loop validation) on the paper map and on generated corridor maps.

The exact route is a visibility graph over the obstacles inflated by the clearance (shapely
buffers, finely approximated) solved with scipy's Dijkstra. The planning times are of a
second ``plan_report`` of each map in the same process (a warm cache: imports done, the
first call's one-off costs paid). Prints tables; writes nothing.

Run: ``.venv/bin/python bench/plan_bench.py [--map maps/maze.yaml] [--seeds 5] [--time-limit 1]
[--corridors 40]``
"""

from __future__ import annotations

# isort: off
import formca  # noqa: F401  (before numpy: it pins numpy's SIMD kernels)
# isort: on
import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def exact_shortest_length(mp, clearance_m: float, quad_segs: int = 16) -> tuple[float, np.ndarray]:
    """Length [m] and (K, 2) points of the shortest start->via->goal route keeping
    ``clearance_m`` from every obstacle and staying within the bounds.

    Obstacles are buffered by ``clearance_m`` with ``quad_segs`` segments per quarter circle
    (vertices on the true offset curve, so the polygon is inscribed: the result is a lower
    bound within ~c(1 - cos(pi/(4 quad_segs))) of the exact length per corner).
    """
    import shapely
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra
    from shapely.geometry import LineString, Point, box
    from shapely.geometry import Polygon as SPolygon
    from shapely.ops import unary_union
    from shapely.prepared import prep

    from formats.maps import Circle

    shapes = []
    for ob in mp.obstacles:
        if isinstance(ob, Circle):
            g = Point(ob.center).buffer(ob.radius + clearance_m, quad_segs=4 * quad_segs)
        else:
            g = SPolygon(ob.vertices).buffer(clearance_m, quad_segs=quad_segs)
        shapes.append(g)
    x0, y0, x1, y1 = mp.bounds
    frame = box(x0 - 1e3, y0 - 1e3, x1 + 1e3, y1 + 1e3).difference(box(x0, y0, x1, y1))
    blocked = unary_union(shapes + [frame])
    inner = prep(blocked.buffer(-1e-6))
    nodes: list[tuple[float, float]] = []
    polys = list(getattr(blocked, "geoms", [blocked]))
    for poly in polys:
        for ring in [poly.exterior, *poly.interiors]:
            nodes.extend(tuple(c) for c in list(ring.coords)[:-1])
    inside = prep(box(x0, y0, x1, y1))
    nodes = [p for p in nodes if inside.covers(Point(p))]
    total = 0.0
    route = [np.asarray(mp.start, float)]
    wps = list(mp.waypoints)
    for a, b in zip(wps[:-1], wps[1:]):
        pts = np.array([a, b, *nodes], dtype=float)
        n = len(pts)
        rows, cols, vals = [], [], []
        for i in range(n):
            for j in range(i + 1, n):
                if not inner.intersects(LineString([pts[i], pts[j]])):
                    d = float(np.hypot(*(pts[i] - pts[j])))
                    rows += [i, j]
                    cols += [j, i]
                    vals += [d, d]
        g = csr_matrix((vals, (rows, cols)), shape=(n, n))
        dist, pred = dijkstra(g, indices=0, return_predecessors=True)
        if not np.isfinite(dist[1]):
            raise RuntimeError(f"no exact route from {a} to {b}")
        total += float(dist[1])
        chain, k = [], 1
        while k != 0:
            chain.append(pts[k])
            k = pred[k]
        route.extend(chain[::-1])
    del shapely
    return total, np.array(route)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default=str(ROOT / "maps" / "maze.yaml"))
    ap.add_argument("--clearance", type=float, default=None,
                    help="route clearance [m] (default: what `formca plan` uses for the paper fleet: "
                         "danger radius 0.8 + tracking margin)")
    ap.add_argument("--time-limit", type=float, default=1.0, help="planning budget per route [s]")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--planners", default="", help="comma-separated subset (default: all offered)")
    ap.add_argument("--corridors", type=int, default=40,
                    help="corridor maps for the whole-plan timing (tests/planner/corridors.py "
                         "seeds 0..N-1; 0: skip)")
    args = ap.parse_args(argv)
    budget_times()
    plan_times(args.corridors)

    from formats.maps import load_map
    from planner.collision import CollisionWorld
    from planner.route import DEFAULT_PLANNER, PLANNERS, plan_route

    mp = load_map(args.map)
    if args.clearance is None:
        from formats.mission import paper_mission
        from planner.api import route_clearance_m

        args.clearance = route_clearance_m(paper_mission(mp))
    t0 = time.perf_counter()
    exact, _ = exact_shortest_length(mp, args.clearance)
    t_exact = time.perf_counter() - t0
    world = CollisionWorld(mp)
    planners = [p for p in args.planners.split(",") if p] or list(PLANNERS)
    print(f"map {Path(args.map).name}, clearance {args.clearance} m, budget {args.time_limit} s, "
          f"seeds 0..{args.seeds - 1}; exact shortest {exact:.3f} m ({t_exact:.1f} s to compute)")
    print(f"{'planner':<16} {'median time [s]':>15} {'max time [s]':>12} {'median length [m]':>17} "
          f"{'worst ratio':>11} {'median ratio':>12}")
    for name in planners:
        times, lengths = [], []
        for seed in range(args.seeds):
            r = plan_route(mp, args.clearance, planner=name, time_limit_s=args.time_limit, seed=seed,
                           world=world)
            times.append(r.planning_time_s)
            lengths.append(r.length_m)
        ratios = [L / exact for L in lengths]
        mark = " (default)" if name == DEFAULT_PLANNER else ""
        print(f"{name + mark:<16} {statistics.median(times):>15.3f} {max(times):>12.3f} "
              f"{statistics.median(lengths):>17.3f} {max(ratios):>11.4f} {statistics.median(ratios):>12.4f}")
        sys.stdout.flush()
    return 0


def budget_times(seeds: int = 5) -> None:
    """Route time against its budget: the default planner on maps/maze.yaml at the default
    1 s and at 0.25 s, and a map whose legs are straight (no OMPL call); seeds 0..N-1."""
    from formats.maps import Circle, Map, load_map
    from planner.route import plan_route

    maze = load_map(ROOT / "maps" / "maze.yaml")
    open_map = Map(name="open", bounds=(0.0, 0.0, 50.0, 50.0), start=(5.0, 5.0),
                   goal=(45.0, 5.0), via=((25.0, 40.0),), obstacles=(Circle((25.0, 10.0), 3.0),))
    print(f"route time against its budget (default planner, seeds 0..{seeds - 1}):")
    print(f"{'case':<28} {'budget [s]':>10} {'median [s]':>10} {'max [s]':>8} {'max / budget':>12}")
    for label, mp, budget in (("maze.yaml, default budget", maze, 1.0),
                              ("maze.yaml, --time-limit 0.25", maze, 0.25),
                              ("straight legs", open_map, 1.0)):
        times = [plan_route(mp, 0.8, seed=s, time_limit_s=budget).planning_time_s
                 for s in range(seeds)]
        print(f"{label:<28} {budget:>10.2f} {statistics.median(times):>10.3f} {max(times):>8.3f} "
              f"{max(times) / budget:>12.2f}")
    sys.stdout.flush()


def plan_times(n_corridors: int) -> None:
    """Whole-plan time (planner.api.plan_report) on the paper map and corridor maps: the
    median / p90 / max of a second plan of each map, by fleet size, with its parts."""
    import tempfile

    sys.path.insert(0, str(ROOT))
    from formats.mission import load_mission
    from planner.api import plan_report
    from tests.planner.corridors import generate

    def timed(mission) -> dict[str, float]:
        plan_report(mission.map, mission)
        return dict(plan_report(mission.map, mission).timings)

    paper = load_mission(ROOT / "missions" / "paper.yaml")
    tp = [timed(paper)["total"] for _ in range(3)]
    print(f"plan, paper map (missions/paper.yaml): {statistics.median(tp):.3f} s median of 3 "
          f"(warm)")
    if n_corridors <= 0:
        return
    rows: dict[int, list[dict[str, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(n_corridors):
            case = generate(seed)
            _, ms = case.write(Path(tmp) / f"c{seed}")
            try:
                rows.setdefault(case.n_vehicles, []).append(timed(load_mission(ms)))
            except Exception as exc:          # a failed plan is reported, not timed
                print(f"corridor seed {seed}: {exc}")
    print(f"plan, corridor maps 150 x 90 m (seeds 0..{n_corridors - 1}), warm, seconds:")
    print(f"{'vehicles':>8} {'maps':>5} {'total median':>12} {'p90':>6} {'max':>6} "
          f"{'route median':>12} {'schedule median':>15}")
    everything = []
    for n in sorted(rows):
        tt = sorted(r["total"] for r in rows[n])
        everything += tt
        print(f"{n:>8} {len(tt):>5} {statistics.median(tt):>12.3f} {tt[int(0.9 * (len(tt) - 1))]:>6.3f} "
              f"{tt[-1]:>6.3f} {statistics.median(r['route'] for r in rows[n]):>12.3f} "
              f"{statistics.median(r['schedule'] for r in rows[n]):>15.3f}")
    everything.sort()
    print(f"{'all':>8} {len(everything):>5} {statistics.median(everything):>12.3f} "
          f"{everything[int(0.9 * (len(everything) - 1))]:>6.3f} {everything[-1]:>6.3f}")
    sys.stdout.flush()


if __name__ == "__main__":
    raise SystemExit(main())
