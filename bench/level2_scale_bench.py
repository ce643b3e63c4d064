"""Level 2 at scale: a 100-vehicle formation meets 50 UOs in real PyBullet
through the production runtime; prints sim time, wall time, real-time factor, danger
entries (runtime and recounted from trajectory.csv), collisions and separations.

Usage: python bench/level2_scale_bench.py [--rows 10 --cols 10 --uos 50 --seed 0 --out DIR
                                          --model point|otter]
The mission is built in code (straight 160 m open route, no planning): a rows x cols grid
at ``--spacing`` (8 m), RV at the front row, leader-follower star (every vehicle reacts to the RV,
as missions/scenarios/scale_20v_10uo.yaml), default predictive avoidance. Each UO moves at
1.0-1.5 m/s from a random direction, timed to hit one slot of the nominal formation (one
UO every ``--every`` s); drawn by rejection so that no two UOs come within 2 m of each other
(kinematic UOs pass through each other, PyBullet would log their contact) and none spawns
within 10 m of a slot. The mission lasts until the UO traffic has left the formation plus
a settling allowance (``traffic_end_s`` + ``SETTLE_S``) unless ``--duration`` is given. It
must not be used as a test (it takes minutes).
"""

from __future__ import annotations

# isort: off
import formca  # noqa: F401  (before numpy: it pins numpy's SIMD kernels)
# isort: on
import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: Default grid spacing [m]. At 5 m (the 20-vehicle scenario's) a 10 x 10 grid under this
#: UO traffic gets vehicle-vehicle squeezes (35 entries, 16 contacts measured); 8 m leaves
#: shallow UO entries only (README).
SPACING_M = 8.0
ROUTE_M = 160.0
SPEED_MPS = 2.058
#: Minimum centre distance between two UOs over the run [m] (radii 0.5 + 0.5 + margin).
UO_CLEAR_M = 2.0
#: Minimum distance of a UO from every nominal slot when it spawns [m].
SPAWN_CLEAR_M = 10.0
#: UOs are checked for mutual clearance over this many seconds (the longest settling runs
#: last ~160 s; two UOs meeting after the end of the check would be a PyBullet contact).
DRAW_HORIZON_S = 240.0
#: Shortest default mission duration [s].
MIN_DURATION_S = 110.0
#: Default mission duration: the last time a UO path passes within TRAFFIC_NEAR_M of a
#: nominal slot, plus SETTLE_S for the last reaction to end and the formation to settle
#: (runtime: every error < 0.05 m for 1 s), and never less than MIN_DURATION_S. The UOs keep
#: crossing the formation after it has stopped at the goal (a 72 m wide grid takes a 1 m/s UO
#: over a minute), so a fixed 110 s ends the run while the traffic is still there.
TRAFFIC_NEAR_M = 5.0
SETTLE_S = 15.0


def grid(rows: int, cols: int, spacing: float = SPACING_M
         ) -> tuple[list[int], dict[int, tuple[float, float]], int]:
    """Vehicle ids, reference offsets (x forward, y left) [m] and the RV (front row)."""
    ids = list(range(1, rows * cols + 1))
    c0 = (cols - 1) // 2
    ref = {ids[r * cols + c]: (-spacing * r, spacing * (c - c0))
           for r in range(rows) for c in range(cols)}
    return ids, ref, ids[c0]


def nominal_slots(ref: dict[int, tuple[float, float]], t: np.ndarray, ease_s: float = 2.0
                  ) -> np.ndarray:
    """(T, N, 2) nominal slot positions [m] on the straight route along +x at times t [s]."""
    from planner.nominal import reference_profile

    sig, _, _, _ = reference_profile(ROUTE_M, SPEED_MPS, ease_s, t)
    off = np.array(list(ref.values()), float)
    return np.stack([sig[:, None] + off[None, :, 0],
                     np.broadcast_to(off[:, 1], (len(t), len(off)))], axis=-1)


def draw_uos(ref: dict[int, tuple[float, float]], n_uo: int, rng: np.random.Generator,
             first_hit_s: float = 15.0, every_s: float = 1.2, lead_s: float = 20.0,
             horizon_s: float = 110.0) -> list[dict]:
    """UO specs ``{id, t_spawn, position, velocity}`` by rejection sampling (module doc)."""
    t = np.arange(0.0, horizon_s, 0.1)
    slots = nominal_slots(ref, t)                                  # (T, N, 2)
    ids = list(ref)
    chosen: list[dict] = []
    paths: list[np.ndarray] = []                                   # (T, 2), nan before spawn
    targets = rng.permutation(len(ids))
    for k in range(n_uo):
        t_hit = first_hit_s + every_s * k
        for _ in range(2000):
            j = int(targets[(k + _) % len(ids)])
            ang = rng.uniform(0.0, 2.0 * math.pi)
            spd = rng.uniform(1.0, 1.5)
            v = spd * np.array([math.cos(ang), math.sin(ang)])
            ts = max(0.0, t_hit - lead_s)
            hit = slots[int(round(t_hit / 0.1)), j]
            p0 = hit - v * (t_hit - ts)
            path = np.where((t >= ts)[:, None], p0 + v * (t - ts)[:, None], np.nan)
            k0 = int(round(ts / 0.1))
            if np.linalg.norm(slots[k0] - p0, axis=1).min() < SPAWN_CLEAR_M:
                continue
            if any(np.nanmin(np.linalg.norm(path - q, axis=1), initial=np.inf) < UO_CLEAR_M
                   for q in paths):
                continue
            paths.append(path)
            chosen.append({"id": 1000 + k, "t_spawn": round(ts, 3),
                           "position": (round(float(p0[0]), 3), round(float(p0[1]), 3)),
                           "velocity": (round(float(v[0]), 4), round(float(v[1]), 4)),
                           "slot": ids[j], "t_hit": t_hit})
            break
        else:
            raise RuntimeError(f"could not place UO {k} (try a larger --every)")
    return chosen


def traffic_end_s(ref: dict[int, tuple[float, float]], uos: list[dict],
                  near_m: float = TRAFFIC_NEAR_M, t_max: float = 600.0) -> float:
    """Last time [s] (0.1 s grid, up to t_max) a UO passes within near_m of a nominal slot."""
    t = np.arange(0.0, t_max, 0.1)
    slots = nominal_slots(ref, t)                                  # (T, N, 2)
    last = 0.0
    for u in uos:
        p = np.asarray(u["position"]) + np.asarray(u["velocity"]) * (t - u["t_spawn"])[:, None]
        d = np.linalg.norm(slots - p[:, None, :], axis=2).min(axis=1)
        near = np.flatnonzero((t >= u["t_spawn"]) & (d < near_m))
        if near.size:
            last = max(last, float(t[near[-1]]))
    return last


def build(rows: int, cols: int, n_uo: int, seed: int, every_s: float, duration_s: float | None,
          spacing: float = SPACING_M):
    """(mission, schedule, uo list) of the benchmark."""
    from formats.maps import Map
    from formats.mission import Formation, Mission, UOSpec, VehicleSpec
    from formats.schedule import Schedule, Segment, Validation

    ids, ref, rv = grid(rows, cols, spacing)
    edges = tuple((rv, i) for i in ids if i != rv)
    uos = draw_uos(ref, n_uo, np.random.default_rng(seed), every_s=every_s,
                   horizon_s=max(DRAW_HORIZON_S, duration_s or 0.0))
    if duration_s is None:
        duration_s = max(MIN_DURATION_S, round(traffic_end_s(ref, uos) + SETTLE_S, 1))
    half = spacing * max(rows, cols) + 60.0
    mp = Map("open-scale", (-half, -half, ROUTE_M + half, half), (0.0, 0.0), (ROUTE_M, 0.0))
    mission = Mission(
        name=f"scale_{len(ids)}v_{n_uo}uo", map=mp,
        vehicles=tuple(VehicleSpec(id=i) for i in ids),
        formation=Formation(ref, edges, rv), duration_s=duration_s, seed=seed,
        reference_speed=SPEED_MPS,
        uos=tuple(UOSpec(id=u["id"], t_spawn=u["t_spawn"], radius=0.5, position=u["position"],
                         velocity=u["velocity"]) for u in uos))
    route = ((0.0, 0.0), (ROUTE_M, 0.0))
    sch = Schedule("open-scale", "", route, ROUTE_M, (Segment(0.0, ROUTE_M, "reference", ref),),
                   Validation(True, 0.0))
    return mission, sch, uos


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=10)
    ap.add_argument("--cols", type=int, default=10)
    ap.add_argument("--uos", type=int, default=50)
    ap.add_argument("--every", type=float, default=1.2, help="seconds between UO hits")
    ap.add_argument("--spacing", type=float, default=SPACING_M, help="grid spacing [m]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None,
                    help="mission duration [s]; default: the UO traffic's end + SETTLE_S")
    ap.add_argument("--out", type=Path, default=None, help="keep the run's files here")
    ap.add_argument("--model", default="point",
                    help="vehicle model: point (default) or a built-in hull such as otter, "
                         "applied as a campaign's models: entry (campaign.adapters.with_model; "
                         "the schedule is then planned)")
    a = ap.parse_args(argv)

    from executor.runtime import run
    from executor.sim.outputs import read_events, read_trajectory
    from executor.sim.safety import recount

    mission, sch, uos = build(a.rows, a.cols, a.uos, a.seed, a.every, a.duration,
                              a.spacing)
    if a.model != "point":
        from campaign.adapters import with_model

        mission, sch = with_model(mission, a.model), None
    with tempfile.TemporaryDirectory() as tmp:
        out = a.out if a.out is not None else Path(tmp)
        t0 = time.perf_counter()
        s = run(mission, sch, out_dir=out, plots=False)
        wall = time.perf_counter() - t0
        tr = read_trajectory(out / "trajectory.csv")
        ev = read_events(out / "events.jsonl")
    rad = {v.id: v.radius for v in mission.vehicles} | {u.id: u.radius for u in mission.uos}
    dan = {v.id: v.danger_radius for v in mission.vehicles}
    mon = recount(tr["t"], tr["id"], np.column_stack([tr["x"], tr["y"]]), rad, dan)
    reacted = {e["object"] for e in ev if e["type"] == "topology_add" and e.get("object") in rad
               and e["object"] >= 1000}
    n_add = sum(e["type"] == "topology_add" for e in ev)
    evaders = {e["vehicle"] for e in ev if e["type"] == "evasion_start"}
    n_ev = sum(e["type"] == "evasion_start" for e in ev)
    rows = [
        ("vehicles / UOs", f"{len(mission.vehicles)} / {len(mission.uos)}"),
        ("mission duration [s]", f"{mission.duration_s:.1f}"),
        ("UOs reacted to", f"{len(reacted)}"),
        ("topology_add events", f"{n_add}"),
        ("last-resort evasions / vehicles", f"{n_ev} / {len(evaders)}"),
        ("sim time [s]", f"{s.sim_time_s:.2f}"),
        ("wall time [s]", f"{wall:.1f}"),
        ("real-time factor", f"{s.sim_time_s / wall:.2f}"),
        ("loop cost per control step [ms]", f"{s.details['loop_us_per_control_step'] / 1000:.2f}"),
        ("danger entries (runtime, 60 Hz)", f"{s.danger_violations}"),
        ("danger entries (recount, 20 Hz log)", f"{len(mon.episodes)}"),
        ("fleet collisions / UO contacts", f"{s.collisions} / {s.uo_contacts}"),
        ("min vehicle-vehicle gap [m]", f"{s.min_separation_m:.3f}"),
        ("min vehicle-UO gap [m]", f"{s.min_vehicle_uo_gap_m:.3f}"),
        ("max formation error [m]", f"{s.max_formation_error_m:.3f}"),
        ("final formation error [m]", f"{s.final_formation_error_m:.4f}"),
        ("completed / goal / ok", f"{s.completed} / {s.goal_reached} / {s.ok}"),
    ]
    print(f"| {mission.name} (seed {a.seed}) | value |\n|---|---|")
    for k, v in rows:
        print(f"| {k} | {v} |")
    if mon.episodes:
        print("first entries:", [(e.t, e.a, e.b, round(e.distance, 3)) for e in mon.episodes[:10]])
    return 0 if s.ok else 1


if __name__ == "__main__":
    sys.exit(main())
