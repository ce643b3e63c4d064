"""Benchmark the route planners: planning time and route length against the exact shortest route.

The exact route is a visibility graph over the obstacles inflated by the clearance (shapely
buffers, finely approximated) solved with scipy's Dijkstra. Prints a table; writes nothing.

Run: ``.venv/bin/python bench/plan_bench.py [--map maps/maze.yaml] [--seeds 5] [--time-limit 1]``
"""

from __future__ import annotations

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
    args = ap.parse_args(argv)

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


if __name__ == "__main__":
    raise SystemExit(main())
