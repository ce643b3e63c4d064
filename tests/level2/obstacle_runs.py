"""Runs of Level 2 next to the map in real PyBullet (executor.runtime.run), for
test_obstacle_runs.py: a triangle passing an island with UOs from the open side, and the
single-file canal with a UO overtaking the column inside it.

Test support only: the missions are built from tests/data/island.yaml and
missions/canal.yaml plus one UO; the measurements are recomputed from the written files
(trajectory.csv, events.jsonl), the runtime's own counters are reported beside them.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
ISLAND = ROOT / "tests" / "data" / "island.yaml"
CANAL = ROOT / "missions" / "canal.yaml"

#: UO speeds [m/s] and seeds of the island runs (sensor noise 0.05 m: seeds differ)
ISLAND_SPEEDS = (0.5, 1.0, 1.5, 2.0)
ISLAND_SEEDS = (0, 1, 2)
#: heading of the island UOs: from ahead and the open side (+y), this many degrees below
#: the -x axis towards the island; steeper, a UO's own path crosses the island (a contact)
ISLAND_UO_DEG = 40.0
#: x of the island's centre; vehicle 3's slot passes it at y = -3, 2.5 m from the shore
ISLAND_X = 50.0
#: canal runs: (UO speed [m/s], seed, sensor noise [m]); the UO keeps 0.9 m to port of the
#: centre line (its body 0.1 m from the north bank) and meets the last vehicle at 37 m
CANAL_CASES = ((3.0, 0, 0.0), (3.5, 0, 0.0), (3.5, 1, 0.02), (4.0, 0, 0.0), (4.0, 2, 0.02))
CANAL_UO_Y = 20.9
CANAL_HIT = (37.0, 18.0)          # x [m] and t [s] of the UO reaching the last vehicle
#: the same UO meeting the last vehicle at the canal's mouth, while the triangle still
#: closes up into single file (x = 34 m at t = 16.5 s): (speed, seed, noise)
MOUTH_CASES = ((3.0, 0, 0.0), (3.5, 1, 0.02), (4.0, 0, 0.0))
MOUTH_HIT = (34.0, 16.5)


def island_mission(speed: float, seed: int):
    """tests/data/island.yaml with one UO (id 101) at ``speed`` [m/s], aimed at vehicle 3's
    nominal slot when it is beside the island's centre, spawned 25 m (relative motion) out."""
    from formats.mission import UOSpec, load_mission
    from planner.nominal import reference_profile

    m = load_mission(ISLAND)
    v = float(m.reference_speed)
    t = np.arange(0.0, 80.0, 0.01)
    sig = reference_profile(100.0, v, 2.0, t)[0]
    t_hit = float(t[np.argmin(np.abs(sig - 3.0 - ISLAND_X))])
    ph = math.radians(ISLAND_UO_DEG)
    uv = speed * np.array([-math.cos(ph), -math.sin(ph)])
    rel = float(np.hypot(uv[0] - v, uv[1]))
    ts = t_hit - 25.0 / rel
    p0 = np.array([ISLAND_X, -3.0]) - uv * (t_hit - ts)
    uo = UOSpec(id=101, t_spawn=round(ts, 3), radius=0.5,
                position=(round(float(p0[0]), 4), round(float(p0[1]), 4)),
                velocity=(round(float(uv[0]), 4), round(float(uv[1]), 4)))
    return replace(m, uos=(uo,), seed=int(seed))


def canal_mission(speed: float, seed: int, noise: float, hit: tuple = CANAL_HIT):
    """missions/canal.yaml with one UO (id 101) overtaking the single file from behind along
    y = ``CANAL_UO_Y``, reaching the last vehicle at ``hit`` (x [m], t [s])."""
    from formats.mission import UOSpec, load_mission

    m = load_mission(CANAL)
    x_hit, t_hit = hit
    ts = 8.0
    x0 = x_hit - speed * (t_hit - ts)
    uo = UOSpec(id=101, t_spawn=ts, radius=0.5, waypoints=((x0, CANAL_UO_Y), (78.0, CANAL_UO_Y)),
                speed=speed)
    return replace(m, uos=(uo,), seed=int(seed), sensor_noise_m=float(noise))


def keys() -> list[str]:
    """Every run: ``island:<speed>:<seed>``, ``canal:<speed>:<seed>:<noise>`` and
    ``mouth:<speed>:<seed>:<noise>``."""
    return ([f"island:{s}:{k}" for s in ISLAND_SPEEDS for k in ISLAND_SEEDS]
            + [f"canal:{s}:{k}:{z}" for s, k, z in CANAL_CASES]
            + [f"mouth:{s}:{k}:{z}" for s, k, z in MOUTH_CASES])


def mission_for(key: str):
    kind, *a = key.split(":")
    if kind == "island":
        return island_mission(float(a[0]), int(a[1]))
    return canal_mission(float(a[0]), int(a[1]), float(a[2]),
                         CANAL_HIT if kind == "canal" else MOUTH_HIT)


def run_case(key: str, out_dir: str) -> dict[str, Any]:
    """Worker (also in a subprocess): run one case and measure it from its files.

    Returns
    -------
    dict: ``summary`` (summary.json), ``entries`` (recount from trajectory.csv at the log
    rate, UOs and obstacles: list of (t, a, b)), ``min_uo_margin_m`` (smallest centre
    distance - danger_i - radius_j over vehicle-UO rows), ``min_obstacle_margin_m``
    (smallest obstacle distance - danger_i), ``events`` (count per type), ``reacted`` (vehicle
    ids with a topology_add for the UO), ``blocked`` (sidestep_blocked / evasion_blocked
    events), ``wall_s``.
    """
    from executor.runtime import run
    from executor.sim.outputs import read_events, read_trajectory
    from executor.sim.safety import ObstacleGeometry, recount

    m = mission_for(key)
    t0 = time.perf_counter()
    run(m, out_dir=out_dir, plots=False)
    wall = time.perf_counter() - t0
    out = Path(out_dir)
    summ = json.loads((out / "summary.json").read_text())
    tr = read_trajectory(out / "trajectory.csv")
    ev = read_events(out / "events.jsonl")
    rad = {v.id: v.radius for v in m.vehicles} | {u.id: u.radius for u in m.uos}
    dan = {v.id: v.danger_radius for v in m.vehicles}
    xy = np.column_stack([tr["x"], tr["y"]])
    mon = recount(tr["t"], tr["id"], xy, rad, dan, m.map.obstacles)
    # margins at the log rate
    veh = tr["kind"] == "vehicle"
    geo = ObstacleGeometry.from_obstacles(m.map.obstacles)
    dmap = geo.distances(xy[veh]).min(axis=1) - np.array([dan[int(i)] for i in tr["id"][veh]])
    uo_m = np.inf
    for t in np.unique(tr["t"][~veh]):
        at = tr["t"] == t
        pv, pu = xy[at & veh], xy[at & ~veh]
        if len(pv) and len(pu):
            dv = np.array([dan[int(i)] for i in tr["id"][at & veh]])
            d = np.hypot(*(pv[:, None, :] - pu[None, :, :]).transpose(2, 0, 1))
            uo_m = min(uo_m, float((d - dv[:, None] - 0.5).min()))
    counts: dict[str, int] = {}
    for e in ev:
        counts[e["type"]] = counts.get(e["type"], 0) + 1
    return {"summary": summ, "wall_s": wall,
            "entries": [(e.t, e.a, e.b) for e in mon.episodes],
            "min_uo_margin_m": uo_m, "min_obstacle_margin_m": float(dmap.min()),
            "events": counts,
            "reacted": sorted({e["vehicle"] for e in ev if e["type"] == "topology_add"
                               and e.get("object") == 101}),
            "blocked": [e for e in ev if e["type"] in ("sidestep_blocked", "evasion_blocked")]}
