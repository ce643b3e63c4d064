"""Execution benchmark: real-time factor of the paper mission and of a 50-vehicle mission, and
formca's per-control-step cost against raw PyBullet stepping the same bodies with the same
per-body calls, measured in the same run (the raw loop replays formca's own accelerations,
so its bodies take the same paths past the same obstacles).

Usage: python bench/exec_bench.py [--repeat R] [--schedule FILE]
(the paper schedule is planned with planner.api unless --schedule is given). Prints a
markdown table. The raw floor imports pybullet directly on purpose: it is what formca's
executor/sim/world.py would cost with no formca logic at all.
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

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _replay_world(obstacles, positions: np.ndarray, radii: np.ndarray, commands: list):
    """The bench world (obstacles + spheres at ``positions``) and the forces F = m u of every
    control step as PyBullet tuples. Returns (world, pybullet module, bodies, forces)."""
    import pybullet as p

    from executor.sim.world import World

    w = World(obstacles)
    w.add_bodies(positions, radii)
    forces = [[(fx, fy, 0.0) for fx, fy in (u * w.masses[:, None]).tolist()] for u in commands]
    return w, p, list(w.bodies), forces


def raw_floor(obstacles, positions: np.ndarray, radii: np.ndarray, commands: list,
              substeps: int, contacts: bool, keyword_client: bool = False) -> float:
    """Seconds per control step of bare PyBullet replaying formca's own applied
    accelerations ``commands`` (one (N, 2) array per control step) on the same world
    (obstacles + spheres at the same starts), so the bodies follow the same paths past the
    same obstacles: per control step 2 getters per body, per physics sub-step 1
    applyExternalForce per body + stepSimulation (+ getContactPoints when ``contacts``).
    The client id is passed by position where it is the next positional parameter, as
    executor/sim/world.py does (not to getContactPoints, whose first one is bodyA);
    ``keyword_client`` passes it as ``physicsClientId=`` everywhere (the floor before
    world.py switched; printed for comparison). The two timed loops are written out
    separately so neither pays for a branch the other does not make."""
    w, p, bodies, forces = _replay_world(obstacles, positions, radii, commands)
    cid = w.cid
    getp, getv, apply, stepsim, getc = (p.getBasePositionAndOrientation, p.getBaseVelocity,
                                        p.applyExternalForce, p.stepSimulation, p.getContactPoints)
    frame = p.WORLD_FRAME
    z = (0.0, 0.0, 0.0)
    t0 = time.perf_counter()
    if keyword_client:
        for F in forces:
            for b in bodies:
                getp(b, physicsClientId=cid)
                getv(b, physicsClientId=cid)
            for _ in range(substeps):
                for b, f in zip(bodies, F):
                    apply(b, -1, f, z, frame, physicsClientId=cid)
                stepsim(physicsClientId=cid)
                if contacts:
                    getc(physicsClientId=cid)
    else:
        for F in forces:
            for b in bodies:
                getp(b, cid)
                getv(b, cid)
            for _ in range(substeps):
                for b, f in zip(bodies, F):
                    apply(b, -1, f, z, frame, cid)
                stepsim(cid)
                if contacts:
                    getc(physicsClientId=cid)   # (its first positional is bodyA)
    dt = (time.perf_counter() - t0) / max(1, len(forces))
    w.close()
    return dt


def breakdown(mission, schedule) -> dict[str, float]:
    """Microseconds per control step spent in each stage of one run (wrapped timers; the
    wrappers add ~1 us per call): reading the states, the compiled control stage (formation
    error + controller + overrides + safety, executor/sim/kernels.py), the compiled log
    step and the trajectory rows, world.step (forces + physics + contacts), and the rest of
    the loop (executor/pipeline.py's stages)."""
    import executor.runtime as R
    import executor.sim.kernels as KN
    import executor.sim.outputs as O
    import executor.sim.world as W

    acc: dict[str, int] = {}
    saved = []

    def wrap(obj, name, key):
        f = getattr(obj, name)
        saved.append((obj, name, f))

        def g(*a, **k):
            t0 = time.perf_counter_ns()
            r = f(*a, **k)
            acc[key] = acc.get(key, 0) + time.perf_counter_ns() - t0
            return r
        setattr(obj, name, g)

    wrap(W.World, "read_pv", "world.read_pv (per-body getters)")
    wrap(W.World, "step", "world.step (forces + physics + contacts)")
    wrap(KN, "control_step", "control stage: formation error + controller + safety (one call)")
    wrap(KN, "log_step", "log step (one call) + trajectory rows")
    wrap(O.TrajectoryWriter, "write_rows", "log step (one call) + trajectory rows")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            summ = R.run(mission, schedule, out_dir=tmp, plots=False)
    finally:
        for obj, name, f in saved:
            setattr(obj, name, f)
    n = int(summ.details["control_steps"])
    out = {k: v / 1e3 / n for k, v in acc.items()}
    out["loop total"] = 1e6 * float(summ.details["loop_wall_time_s"]) / n
    out["rest of the loop (executor/pipeline.py)"] = out["loop total"] - sum(
        v for k, v in out.items() if k != "loop total")
    return out


def fleet_mission(n_side: tuple[int, int] = (10, 5), spacing: float = 3.0):
    """A 50-vehicle mission (10 rows x 5 columns, 3 m spacing) on an open map, 143 m with one
    gentle turn; leader-follower tree (each vehicle follows the one ahead; the front row
    follows the RV at the front centre), which is certified stable. Returns (mission,
    schedule)."""
    from formats.maps import Map
    from formats.mission import Formation, Mission, VehicleSpec
    from formats.schedule import Schedule, Segment, Validation

    rows, cols = n_side
    ids = list(range(1, rows * cols + 1))
    ref = {}
    for r in range(rows):
        for c in range(cols):
            ref[ids[r * cols + c]] = (-spacing * r, spacing * (c - (cols - 1) / 2))
    rv = ids[(cols - 1) // 2]
    edges = []
    for r in range(rows):
        for c in range(cols):
            i = ids[r * cols + c]
            if i == rv:
                continue
            src = rv if r == 0 else ids[(r - 1) * cols + c]
            edges.append((src, i))
    route = ((10.0, 100.0), (90.0, 100.0), (150.0, 120.0))
    mp = Map("open-200", (-30.0, 60.0, 170.0, 140.0), route[0], route[-1], via=(route[1],))
    mission = Mission(name="fleet50", map=mp, vehicles=tuple(VehicleSpec(id=i) for i in ids),
                      formation=Formation(ref, tuple(edges), rv), duration_s=100.0)
    L = float(np.sum(np.linalg.norm(np.diff(np.asarray(route), axis=0), axis=1)))
    sch = Schedule("open-200", "", route, L, (Segment(0.0, L, "reference", ref),),
                   Validation(True, 0.0))
    return mission, sch


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--schedule", default=None, help="paper schedule (default: plan it)")
    args = ap.parse_args(argv)

    from executor.runtime import RuntimeConfig, plan_schedule, run
    from formats.mission import load_mission
    from formats.schedule import load_schedule

    cfg = RuntimeConfig()
    substeps = int(round(cfg.physics_hz / cfg.control_hz))
    paper = load_mission(ROOT / "missions" / "paper.yaml")
    sch = load_schedule(args.schedule) if args.schedule else plan_schedule(paper, paper.seed)
    fleet, fleet_sch = fleet_mission()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, m, s in (("paper (3 vehicles)", paper, sch), ("fleet50 (50 vehicles)", fleet, fleet_sch)):
            rtf, per_step, raw_c, raw_n, raw_k = [], [], [], [], []
            for r in range(args.repeat):
                cmds: list = []
                summ = run(m, s, out_dir=Path(tmp) / f"{m.name}{r}", plots=False, command_log=cmds)
                steps = int(summ.details["control_steps"])
                loop = float(summ.details["loop_wall_time_s"])
                rtf.append(summ.sim_time_s / loop)
                per_step.append(loop / steps)
                from executor.sim.outputs import read_trajectory

                tr = read_trajectory(Path(tmp) / f"{m.name}{r}" / "trajectory.csv")
                first = tr["t"] == 0.0
                pos = np.column_stack([tr["x"][first], tr["y"][first]])
                rad = np.array([v.radius for v in m.vehicles])
                raw_c.append(raw_floor(m.map.obstacles, pos, rad, cmds, substeps, True))
                raw_n.append(raw_floor(m.map.obstacles, pos, rad, cmds, substeps, False))
                raw_k.append(raw_floor(m.map.obstacles, pos, rad, cmds, substeps, True,
                                       keyword_client=True))
            med = statistics.median
            # paired: each run against the floor measured right after it (a load spike of the
            # shared machine then hits both sides of a ratio alike)
            paired = med([f / c for f, c in zip(per_step, raw_c)])
            rows.append((name, len(m.vehicles), med(rtf), 1e6 * med(per_step), 1e6 * med(raw_c),
                         1e6 * med(raw_n), med(per_step) / med(raw_c),
                         1.0 / (cfg.control_hz * med(raw_c)), 1e6 * med(raw_k),
                         med(per_step) / med(raw_k), paired))
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    print(f"\nexecution benchmark: physics {cfg.physics_hz:g} Hz, control {cfg.control_hz:g} Hz, "
          f"log {cfg.log_hz:g} Hz, median of {args.repeat} runs (loop only, no plots); machine "
          f"load (1 / 5 / 15 min) at the end: {load}\n")
    print("| mission | N | real-time factor | formca us/step | raw PyBullet us/step (with contacts) "
          "| raw us/step (no contact query) | formca / raw | raw real-time factor "
          "| raw us/step, keyword client id | formca / keyword raw | formca / raw, median of "
          "paired runs |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.0f}x | {r[3]:.0f} | {r[4]:.0f} | {r[5]:.0f} | {r[6]:.2f}x "
              f"| {r[7]:.0f}x | {r[8]:.0f} | {r[9]:.2f}x | {r[10]:.2f}x |")
    print("\ngoal: paper mission >= 200x real time and <= 1.5x the raw floor (raw: the same "
          "calls as executor/sim/world.py, client id by position)")
    print("\nwhere the paper mission's control step goes (us per step, one instrumented run):\n")
    print("| stage | us/step |")
    print("|---|---:|")
    for k, v in breakdown(paper, sch).items():
        print(f"| {k} | {v:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
