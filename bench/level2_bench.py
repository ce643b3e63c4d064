"""Level 2 at the speed of the physics floor: formca's control step with Level 2 on, the same
mission with ``--level2 off``, and a raw PyBullet loop with the same bodies and calls, for
four sizes, as us per control step and as ratios (all measured in the same run).

Usage: python bench/level2_bench.py [--repeat R] [--duration S] [--sizes a,b,c,d]
                                    [--model point|otter]

With ``--model otter`` it times the sizes flown by Otter vessels (executor/vehicles/: the
autopilot, RK4 at 240 Hz and the hull boxes placed in PyBullet every physics step) against
the same missions with point vehicles, Level 2 on, alternated run by run (target: at most
1.3x per control step), prints the vessel model's own share (its kernel and its extra in
the physics step, on top of the point step), and counts the vessel evasion's choices and
held steps.

With size (a) it also times the disturbed world: the 3 + 3 mission in a current with water
drag, wind with gusts and a delayed, lossy, bursty radio, against the same mission calm
and perfectly connected (target: at most 1.2x).

Sizes: (a) 3 vehicles + 3 UOs, (b) 6 + 4, (c) 20 + 10, (d) 100 + 50: a grid formation on
a straight open route (leader-follower star, bench/level2_scale_bench.py's builder), UOs at
1.0-1.5 m/s timed to hit slots of the nominal formation. The raw loop replays formca's own
applied accelerations on the same world: per control step 2 getters per vehicle and the
kinematic UOs placed (2 calls each), per physics sub-step one applyExternalForce per
vehicle, stepSimulation and getContactPoints. Measured on ``loop_us_per_control_step``
(summary.json: the loop alone, after start-up).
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
from level2_scale_bench import build

#: size -> (rows, cols, UOs, seconds between UO hits)
SIZES = {"a": (1, 3, 3, 4.0), "b": (2, 3, 4, 3.0), "c": (4, 5, 10, 2.0), "d": (10, 10, 50, 1.2)}


def raw_floor(mission, commands: list, uo_states: list, substeps: int) -> float:
    """Seconds per control step of bare PyBullet: the same vehicles at the same starts
    replaying ``commands`` (one (N, 2) array per control step), the UOs placed at
    ``uo_states`` ((M, 4) [x, y, vx, vy] per step) as formca places them."""
    import pybullet as p

    from executor.sim.world import World

    n = len(mission.vehicles)
    w = World(mission.map.obstacles)
    starts = np.array([[0.0, 0.0]] * n)
    w.add_bodies(starts, np.array([v.radius for v in mission.vehicles]))
    m = len(mission.uos)
    if m:
        w.add_bodies(np.full((m, 2), 1e4), np.array([u.radius for u in mission.uos]), kind="uo")
    cid = w.cid
    veh, uob = list(w.bodies[:n]), list(w.bodies[n:])
    mass = float(w.masses[0])
    forces = [[(fx, fy, 0.0) for fx, fy in (u * mass).tolist()] for u in commands]
    getp, getv, apply, stepsim, getc = (p.getBasePositionAndOrientation, p.getBaseVelocity,
                                        p.applyExternalForce, p.stepSimulation, p.getContactPoints)
    resetp, resetv = p.resetBasePositionAndOrientation, p.resetBaseVelocity
    frame, z, q = p.WORLD_FRAME, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    t0 = time.perf_counter()
    for F, U in zip(forces, uo_states):
        for b, (x, y, vx, vy) in zip(uob, U):
            resetp(b, (x, y, 0.0), q, cid)
            resetv(b, (vx, vy, 0.0), z, cid)
        for b in veh:
            getp(b, cid)
            getv(b, cid)
        for _ in range(substeps):
            for b, f in zip(veh, F):
                apply(b, -1, f, z, frame, cid)
            stepsim(cid)
            getc(physicsClientId=cid)
    dt = (time.perf_counter() - t0) / max(1, len(forces))
    w.close()
    return dt


def uo_states(mission, times: list[float]) -> list[np.ndarray]:
    """(M, 4) UO [x, y, vx, vy] at each control step, parked like the runtime parks them."""
    from executor.level2.uos import UOSet

    m = len(mission.uos)
    if not m:
        return [np.zeros((0, 4))] * len(times)
    uos = UOSet(mission.uos)
    park = np.column_stack([mission.map.bounds[2] + 1000.0 + 10.0 * np.arange(m),
                            np.full(m, mission.map.bounds[3] + 1000.0)])
    out = []
    for t in times:
        pres, up, uv = uos.state(t)
        out.append(np.column_stack([np.where(pres[:, None], up, park),
                                    np.where(pres[:, None], uv, 0.0)]))
    return out


def disturbed(mission):
    """The mission in a current with water drag, wind with gusts and a lossy, delayed radio
    with bursts (every environment and channel model on)."""
    from dataclasses import replace

    from formats.environment import Burst, Comms, Current, Environment, Wind

    env = Environment(current=Current(velocity=(0.3, -0.2), sigma_mps=0.05, tau_s=20.0),
                      wind=Wind(force_n=(1.0, 0.0), gust_sigma_n=1.0, gust_tau_s=5.0))
    comms = Comms(delay_s=0.2, loss=0.1, burst=Burst(0.05, 0.3, 0.9), timeout_s=2.0)
    return replace(mission, environment=env, comms=comms,
                   vehicles=tuple(replace(v, water_drag_per_s=0.1) for v in mission.vehicles))


def measure_world(duration: float, repeat: int) -> dict:
    """Size (a) with Level 2 on, calm and perfectly connected vs :func:`disturbed`,
    alternated run by run."""
    from executor.runtime import run

    rows, cols, n_uo, every = SIZES["a"]
    mission, sch, _ = build(rows, cols, n_uo, 0, every, duration, spacing=8.0)
    world = disturbed(mission)
    calm, dist = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeat):
            for name, m, acc in (("calm", mission, calm), ("world", world, dist)):
                s = run(m, sch, out_dir=Path(tmp) / f"{name}{r}", plots=False, level2="on")
                acc.append(float(s.details["loop_us_per_control_step"]))
    return {"calm": min(calm), "world": min(dist)}


def vessels(mission):
    """The mission flown by Otter vessels (the hull's zones and limits; the 8 m grid fits
    their 3 m alert radii)."""
    from dataclasses import replace

    from formats.hull import builtin_hull

    h = builtin_hull("otter")
    r = h.circumscribed_radius_m
    return replace(mission, vehicles=tuple(
        replace(v, model="otter", hull=h, radius=r, danger_radius=1.6, alert_radius=3.0,
                max_speed=h.max_speed_mps, max_accel=h.max_accel_mps2, mass_kg=h.mass_kg)
        for v in mission.vehicles))


class _Timed:
    """Wall time spent in a few callables while active: the vessel evasion
    (``vessel_evasion.evade``), the physics step (``World.step``) and the vessels' own
    kernel (``VesselFleet.step``), in seconds; and the vessel evasion's choices and held
    steps (``evade_vessels``' ``decide`` rows, true and false)."""

    def __enter__(self):
        import inspect

        from executor.level2 import vessel_evasion
        from executor.sim.world import World
        from executor.vehicles.model import VesselFleet

        self.spent = {"evade": 0.0, "world": 0.0, "vessels": 0.0}
        self.choices = self.held = 0
        self._undo = []
        kernel = vessel_evasion.evade_vessels
        at = list(inspect.signature(kernel.py_func).parameters).index("decide")

        def counted(*a, **kw):
            decide = a[at] if len(a) > at else kw["decide"]
            n = int(np.count_nonzero(decide))
            self.choices += n
            self.held += len(decide) - n
            return kernel(*a, **kw)

        vessel_evasion.evade_vessels = counted
        self._undo.append((vessel_evasion, "evade_vessels", kernel))
        for owner, name, key in ((vessel_evasion, "evade", "evade"), (World, "step", "world"),
                                 (VesselFleet, "step", "vessels")):
            f = getattr(owner, name)

            def timed(*a, _f=f, _k=key, **kw):
                t0 = time.perf_counter()
                try:
                    return _f(*a, **kw)
                finally:
                    self.spent[_k] += time.perf_counter() - t0

            setattr(owner, name, timed)
            self._undo.append((owner, name, f))
        return self

    def __exit__(self, *exc):
        for owner, name, f in self._undo:
            setattr(owner, name, f)


def measure_model(size: str, duration: float, repeat: int) -> dict:
    """Size ``size`` with Level 2 on: point vehicles vs :func:`vessels`, alternated run by
    run, the fastest of each, with that run's time in the vessel evasion, the physics step
    and the vessels' kernel per control step [us]."""
    from executor.runtime import run

    rows, cols, n_uo, every = SIZES[size]
    mission, sch, _ = build(rows, cols, n_uo, 0, every, duration, spacing=8.0)
    ves = vessels(mission)
    runs: dict[str, list[tuple[float, float, float, int, float, int, int]]] = {
        "point": [], "otter": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeat):
            for name, m in (("point", mission), ("otter", ves)):
                with _Timed() as tm:
                    s = run(m, sch, out_dir=Path(tmp) / f"{name}{r}", plots=False, level2="on")
                k = max(1, int(s.details["control_steps"]))
                runs[name].append((float(s.details["loop_us_per_control_step"]),
                                   1e6 * tm.spent["evade"] / k, 1e6 * tm.spent["world"] / k,
                                   int(s.details["evasions"]), 1e6 * tm.spent["vessels"] / k,
                                   tm.choices, tm.held))
    pt, ot = min(runs["point"]), min(runs["otter"])
    return {"size": size, "n": len(mission.vehicles), "m": len(mission.uos),
            "point": pt[0], "otter": ot[0], "world_point": pt[2], "world_otter": ot[2],
            "evade_otter": ot[1], "evasions_point": pt[3], "evasions_otter": ot[3],
            "vessels_otter": ot[4], "choices_otter": ot[5], "held_otter": ot[6]}


def measure(size: str, duration: float, repeat: int) -> dict:
    from executor.runtime import RuntimeConfig, run

    rows, cols, n_uo, every = SIZES[size]
    mission, sch, _ = build(rows, cols, n_uo, 0, every, duration, spacing=8.0)
    cfg = RuntimeConfig()
    substeps = int(round(cfg.physics_hz / cfg.control_hz))
    on, off, raw = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeat):
            for mode, acc in (("on", on), ("off", off)):
                cmds: list = []
                s = run(mission, sch, out_dir=Path(tmp) / f"{mode}{r}", plots=False,
                        level2=mode, command_log=cmds)
                acc.append(float(s.details["loop_us_per_control_step"]))
                if mode == "on":
                    steps = int(s.details["control_steps"])
                    times = [k / cfg.control_hz for k in range(steps)]
                    raw.append(1e6 * raw_floor(mission, cmds, uo_states(mission, times), substeps))
    med = statistics.median
    return {"size": size, "n": len(mission.vehicles), "m": len(mission.uos),
            "on": med(on), "off": med(off), "raw": med(raw)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=40.0, help="simulated seconds per run")
    ap.add_argument("--sizes", default="a,b,c,d", help="comma-separated, of a, b, c, d")
    ap.add_argument("--model", choices=("point", "otter"), default="point",
                    help="otter: time the sizes flown by Otter vessels against point vehicles")
    a = ap.parse_args(argv)
    sizes = a.sizes.split(",")
    if not sizes or any(s not in SIZES for s in sizes):
        ap.error(f"--sizes: {a.sizes!r} is not a comma-separated list of a, b, c, d")
    if a.model == "otter":
        rows = [measure_model(s, a.duration, max(a.repeat, 3))
                for s in sizes]
        load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
        print(f"\nVessel bench: {a.duration:g} s simulated per run, Level 2 on, fastest of "
              f"alternated runs; machine load at the end {load}\n")
        print("| size | vehicles + UOs | point [us/step] | otter [us/step] | otter / point | "
              "model alone / point |")
        print("|---|---|---:|---:|---:|---:|")
        for r in rows:
            alone = r["point"] + r["world_otter"] - r["world_point"] + r["vessels_otter"]
            print(f"| ({r['size']}) | {r['n']} + {r['m']} | {r['point']:.0f} | "
                  f"{r['otter']:.0f} | {r['otter'] / r['point']:.2f}x | "
                  f"{alone / r['point']:.2f}x |")
        print("\ntarget: otter / point <= 1.3x. Model alone: the point step plus what the "
              "vessels add to the physics step, plus their kernel (Level 2 as for the points)")
        print("\nWhere the fastest runs spend it [us per control step]; evasions: the runs' "
              "last-resort evasions; choices, held: the vessels' manoeuvre choices and the "
              "steps a threatened vessel kept its last one:\n")
        print("| size | physics step, point | physics step, otter | vessel kernel | vessel "
              "evasion | rest, point | rest, otter | evasions, point | evasions, otter | "
              "choices | held |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            rest_p = r["point"] - r["world_point"]
            rest_o = r["otter"] - r["world_otter"] - r["evade_otter"] - r["vessels_otter"]
            print(f"| ({r['size']}) | {r['world_point']:.0f} | {r['world_otter']:.0f} | "
                  f"{r['vessels_otter']:.0f} | {r['evade_otter']:.0f} | {rest_p:.0f} | "
                  f"{rest_o:.0f} | {r['evasions_point']} | {r['evasions_otter']} | "
                  f"{r['choices_otter']} | {r['held_otter']} |")
        return 0
    rows = [measure(s, a.duration, a.repeat if s in "ab" else 1) for s in sizes]
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"\nLevel 2 bench: {a.duration:g} s simulated per run, median of {a.repeat} runs "
          f"(sizes c, d: one run); machine load at the end {load}\n")
    print("| size | vehicles + UOs | Level 2 on [us/step] | --level2 off [us/step] | raw PyBullet "
          "[us/step] | on / off | on / raw | real-time factor (on) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| ({r['size']}) | {r['n']} + {r['m']} | {r['on']:.0f} | {r['off']:.0f} | "
              f"{r['raw']:.0f} | {r['on'] / r['off']:.2f}x | {r['on'] / r['raw']:.2f}x | "
              f"{1e6 / 60.0 / r['on']:.0f}x |")
    print("\ntargets: (a), (b) on <= 1.5x off and <= 2.0x raw (real-time factor >= 150x for a); "
          "(c), (d) on <= 1.5x raw")
    if "a" in sizes:
        w = measure_world(a.duration, max(a.repeat, 3))
        print("\nThe disturbed world, size (a), Level 2 on, fastest of "
              f"{max(a.repeat, 3)} alternated runs each:\n")
        print("| calm, perfect radio [us/step] | current + drag, wind + gusts, delayed lossy "
              "bursty radio [us/step] | ratio |")
        print("|---:|---:|---:|")
        print(f"| {w['calm']:.0f} | {w['world']:.0f} | {w['world'] / w['calm']:.2f}x |")
        print("\ntarget: ratio <= 1.2x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
