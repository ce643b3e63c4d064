"""Generator of harbour-like corridor maps and their missions, with an independent judge of
whether a map is passable: the property test of Level 1 (tests/planner/test_corridors.py)
and its bench (bench/plan_corridors.py) draw their cases from here.

A case is a 150 x 90 m map crossed by 2-3 walls, each pierced by one gap 3.5-10 m wide
(some walls tilted, so routes turn through gaps), a few round islands, a goal inside a
narrow mouth between two breakwaters, and a fleet of 3-8 vehicles (radius 0.3 m, danger
radius 0.8 m) starting packed on a 3 m grid in the bottom-left corner.

The judge (:func:`passable`) does not use the planner: it rasterises the map inflated by
the required clearance and searches the free cells (scipy's distance transform and a
breadth-first labelling), so a failure of ``formca plan`` on a map it calls passable is a
planner defect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Map size [m] (the harbour-like corridor maps of the property test).
WIDTH_M, HEIGHT_M = 150.0, 90.0
#: Packed start grid spacing [m] and its corner offset [m].
GRID_M = 3.0
GRID_ORIGIN_M = 3.0


@dataclass(frozen=True)
class Case:
    """One generated case: the map and mission documents (YAML-ready dicts) and what the
    generator chose."""

    seed: int
    map_doc: dict
    mission_doc: dict
    gaps_m: tuple[float, ...]
    mouth_m: float
    n_vehicles: int

    def write(self, folder: Path) -> tuple[Path, Path]:
        """Write ``map.yaml`` and ``mission.yaml`` into ``folder``; returns both paths."""
        import yaml

        folder.mkdir(parents=True, exist_ok=True)
        mp, ms = folder / "map.yaml", folder / "mission.yaml"
        mp.write_text(yaml.safe_dump(self.map_doc, sort_keys=False))
        ms.write_text(yaml.safe_dump(self.mission_doc, sort_keys=False))
        return mp, ms


def formation(n: int) -> tuple[dict[int, list[float]], list[str], int]:
    """A reference formation of ``n`` (3-8) vehicles at 3 m spacing: offsets (id -> [x, y]),
    a leader-follower topology from the RV (stable under the paper's controller: a tree)
    and the RV's id. Shapes: 3 the paper triangle, 4 a diamond, 5 an arrow, 6-8 two rows."""
    if n == 3:
        return {1: [-3.0, 3.0], 2: [0.0, 0.0], 3: [-3.0, -3.0]}, ["2->1", "2->3"], 2
    if n == 4:
        offs = {1: [0.0, 0.0], 2: [-3.0, 3.0], 3: [-3.0, -3.0], 4: [-6.0, 0.0]}
        return offs, ["1->2", "1->3", "2->4"], 1
    if n == 5:
        offs = {1: [-6.0, 6.0], 2: [-3.0, 3.0], 3: [0.0, 0.0], 4: [-3.0, -3.0], 5: [-6.0, -6.0]}
        return offs, ["3->2", "3->4", "2->1", "4->5"], 3
    front = (n + 1) // 2
    rear = n - front
    ys_f = [1.5 * (front - 1) - 3.0 * k for k in range(front)]
    ys_r = [1.5 * (rear - 1) - 3.0 * k for k in range(rear)]
    offs = {}
    vid = 1
    for y in ys_f:
        offs[vid] = [0.0, y]
        vid += 1
    for y in ys_r:
        offs[vid] = [-3.0, y]
        vid += 1
    rv = min(range(1, front + 1), key=lambda i: (abs(offs[i][1]), -offs[i][1]))
    edges = []
    # the front row chains out from the RV; each rear vehicle follows the nearest front one
    for i in range(1, front + 1):
        if i < rv:
            edges.append(f"{i + 1}->{i}")
        elif i > rv:
            edges.append(f"{i - 1}->{i}")
    for j in range(front + 1, n + 1):
        near = min(range(1, front + 1), key=lambda i: (abs(offs[i][1] - offs[j][1]), i))
        edges.append(f"{near}->{j}")
    return offs, edges, rv


def generate(seed: int, gap_range: tuple[float, float] = (3.5, 10.0)) -> Case:
    """The corridor case of ``seed`` (deterministic)."""
    rng = np.random.default_rng(seed)
    n_walls = int(rng.integers(2, 4))
    xs = np.linspace(35.0, 112.0, n_walls) + rng.uniform(-6.0, 6.0, n_walls)
    # the mouth and the goal inside it, near the east side
    mouth = float(rng.uniform(*gap_range))
    gy = float(rng.uniform(20.0, HEIGHT_M - 20.0))
    mx = WIDTH_M - 16.0
    goal = [_r(mx), _r(gy)]
    n = int(rng.integers(3, 9))
    cols = int(math.ceil(math.sqrt(n)))
    corner = GRID_ORIGIN_M + GRID_M * cols
    start = [_r(corner + 9.0), _r(corner + 9.0)]
    # walls stay this far [m] from the start, the packed grid and the goal's mouth
    clear_of = [(np.array(start), 14.0), (np.array([corner / 2, corner / 2]), corner + 8.0),
                (np.array(goal), 16.0)]
    obstacles: list[dict] = []
    gaps: list[float] = []
    gap_centres: list[tuple[float, float]] = []
    walls: list[tuple[np.ndarray, np.ndarray, float]] = []   # (point, direction, thickness)
    for x in xs:
        for _ in range(50):
            thick = float(rng.uniform(1.5, 4.0))
            tilt = float(rng.choice([0.0, 0.0, rng.uniform(-30.0, 30.0)]))
            gap = float(rng.uniform(*gap_range))
            yc = float(rng.uniform(14.0, HEIGHT_M - 14.0))
            # the wall runs along (sin(tilt), cos(tilt)) through (x, yc)
            ux, uy = math.sin(math.radians(tilt)), math.cos(math.radians(tilt))
            u = np.array([ux, uy])
            if all(abs(_cross(u, p - np.array([x, yc]))) >= d + thick / 2
                   for p, d in clear_of):
                break
        gaps.append(_r(gap))
        span = HEIGHT_M / max(uy, 0.5) + 20.0
        for side in (-1.0, 1.0):
            lo, hi = gap / 2.0, span
            mid = side * (lo + hi) / 2.0
            obstacles.append({"box": {"center": [_r(x + ux * mid), _r(yc + uy * mid)],
                                      "size": [_r(thick), _r(hi - lo)],
                                      "yaw_deg": _r(-tilt)}})
        gap_centres.append((float(x), yc))
        walls.append((np.array([x, yc]), u, thick))
    length = float(rng.uniform(8.0, 14.0))
    for side in (-1.0, 1.0):
        h = 12.0
        obstacles.append({"box": {"center": [_r(mx), _r(gy + side * (mouth / 2.0 + h / 2.0))],
                                  "size": [_r(length), h]}})
    offs, edges, rv = formation(n)
    vehicles = []
    for k, vid in enumerate(sorted(offs)):
        r, c = divmod(k, cols)
        vehicles.append({"id": vid, "start": [GRID_ORIGIN_M + GRID_M * c, GRID_ORIGIN_M + GRID_M * r]})
    # islands in open water, off the gaps, the mouth, the start and the goal
    keep_off = [(tuple(start), 14.0), (tuple(goal), 10.0), *((g, 9.0) for g in gap_centres),
                ((GRID_ORIGIN_M + 4.0, GRID_ORIGIN_M + 4.0), 12.0)]
    n_islands = int(rng.integers(2, 5))
    tries = 0
    while n_islands and tries < 200:
        tries += 1
        r = float(rng.uniform(2.0, 6.0))
        c = (float(rng.uniform(20.0, WIDTH_M - 30.0)), float(rng.uniform(10.0, HEIGHT_M - 10.0)))
        if any(math.hypot(c[0] - p[0], c[1] - p[1]) < r + d for p, d in keep_off):
            continue
        if any(abs(_cross(u, np.asarray(c) - p0)) < r + th / 2 + 4.0 for p0, u, th in walls):
            continue
        obstacles.append({"circle": {"center": [_r(c[0]), _r(c[1])], "radius": _r(r)}})
        keep_off.append((c, r + 3.0))
        n_islands -= 1
    map_doc = {"name": f"corridor{seed}", "bounds": [0.0, 0.0, WIDTH_M, HEIGHT_M],
               "start": start, "goal": goal, "obstacles": obstacles}
    mission_doc = {
        "name": f"corridor{seed}", "map": "map.yaml", "duration_s": 200.0, "seed": 0,
        "reference_speed": 2.058,
        "vehicle_defaults": {"radius": 0.3, "danger_radius": 0.8, "alert_radius": 1.5},
        "vehicles": vehicles,
        "formation": {"reference": {k: v for k, v in offs.items()}, "topology": edges,
                      "reference_vehicle": rv},
        "controller": "paper", "avoidance": "predictive"}
    return Case(seed, map_doc, mission_doc, tuple(gaps), _r(mouth), n)


def _cross(u: np.ndarray, w: np.ndarray) -> float:
    """z of the cross product of two plane vectors."""
    return float(u[0] * w[1] - u[1] * w[0])


def _r(x: float) -> float:
    """A plain float rounded to 1 mm (what the YAML documents hold)."""
    return float(round(float(x), 3))


# --------------------------------------------------------------------------- the judge

#: Cell size of the judge's raster [m].
JUDGE_CELL_M = 0.1


def passable(mp, clearance_m: float, cell_m: float = JUDGE_CELL_M) -> tuple[bool, float]:
    """Whether a disc of radius ``clearance_m`` [m] can travel start -> via... -> goal in
    ``mp`` (a formats.maps.Map) within its bounds, judged on a raster of ``cell_m`` cells
    (conservative by up to one cell diagonal), and the widest clearance [m] a path can keep
    (the bottleneck of the free space's distance field between the waypoints)."""
    from scipy import ndimage

    x0, y0, x1, y1 = mp.bounds
    nx = int(math.ceil((x1 - x0) / cell_m))
    ny = int(math.ceil((y1 - y0) / cell_m))
    xs = x0 + (np.arange(nx) + 0.5) * cell_m
    ys = y0 + (np.arange(ny) + 0.5) * cell_m
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], -1)
    d = np.full(len(pts), np.inf)
    for k in range(0, len(pts), 200_000):
        d[k:k + 200_000] = mp.distance(pts[k:k + 200_000]) if mp.obstacles else np.inf
    d = d.reshape(nx, ny)
    db = np.minimum.reduce([X - x0, x1 - X, Y - y0, y1 - Y])
    clear = np.minimum(d, db)
    # the raster's own error: a path between cell centres may cut a cell diagonal
    ok = clear >= clearance_m + cell_m * math.sqrt(0.5)
    wps = [np.asarray(p, float) for p in mp.waypoints]
    idx = [(min(nx - 1, int((p[0] - x0) / cell_m)), min(ny - 1, int((p[1] - y0) / cell_m))) for p in wps]
    lab, _ = ndimage.label(ok)
    ids = {int(lab[i, j]) for i, j in idx}
    good = 0 not in ids and len(ids) == 1
    # bottleneck: the largest threshold at which all waypoints share a component
    lo, hi = 0.0, float(min(clear[i, j] for i, j in idx))
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        lab, _ = ndimage.label(clear >= mid)
        ids = {int(lab[i, j]) for i, j in idx}
        if 0 not in ids and len(ids) == 1:
            lo = mid
        else:
            hi = mid
    return good, lo


def single_file_fits_at_ends(mp, route: np.ndarray, n: int, danger_m: float, margin_m: float,
                             spacing_m: float = 2.0) -> bool:
    """Whether a single file of ``n`` vehicles ``spacing_m`` [m] apart fits at both ends of
    ``route`` (K, 2) [m]: behind the start along the first leg's backward extension (the
    fleet's first slots) and behind the goal along the last leg, every vehicle more than
    ``danger_m`` + ``margin_m`` [m] from the obstacles and the bounds. Where it does not, no
    shape can start or end there and the map is out of the property's scope."""
    route = np.asarray(route, float)
    x0, y0, x1, y1 = mp.bounds
    k = np.arange(n)[:, None] * spacing_m
    ok = True
    # behind the start, on the first leg's extension; behind the goal, back along the last leg
    for end, toward in ((route[0], route[0] - route[1]), (route[-1], route[-2] - route[-1])):
        d = toward / max(float(np.hypot(*toward)), 1e-12)
        pts = end[None, :] + k * d[None, :]
        clr = np.minimum.reduce([pts[:, 0] - x0, x1 - pts[:, 0], pts[:, 1] - y0, y1 - pts[:, 1]])
        if mp.obstacles:
            clr = np.minimum(clr, mp.distance(pts))
        ok = ok and bool(clr.min() > danger_m + margin_m)
    return ok
