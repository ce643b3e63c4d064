"""Level 2 cost per control step (zones + Algorithms 1/2 or predictive + events) for 10, 100
and 1000 objects, against ORCA (pyrvo, C++ RVO2) stepping the same agents in the same run;
plus the amortised augmented-certificate cost measured over whole Level 2 runs.

A benchmark script: prints a markdown table; it must not be imported by the library.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from executor.avoidance import AlphaBetaEstimator, ReactionTracker, fleet_reactions
from executor.zones import danger_entries


def scene(n_objects: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """80 % vehicles on a 3 m grid, 20 % UOs crossing it at 1.5 m/s (positions, velocities)."""
    n_uo = max(1, n_objects // 5)
    n_v = n_objects - n_uo
    side = int(np.ceil(np.sqrt(n_v)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n_v] * 3.0
    uo = rng.uniform(0, side * 3.0, (n_uo, 2))
    ang = rng.uniform(0, 2 * np.pi, n_uo)
    uv = 1.5 * np.stack([np.cos(ang), np.sin(ang)], 1)
    return g.astype(float), uo, uv


def time_level2(n_objects: int, steps: int, mode: str, dt: float, rng: np.random.Generator
                ) -> float:
    """Median microseconds per step: estimator (predictive) + zones/reactions + events.

    Danger-entry counting is the runtime's safety counter, timed separately (``time_danger``).
    """
    pv, uo, uv = scene(n_objects, rng)
    n = pv.shape[0]
    isv = np.r_[np.ones(n, bool), np.zeros(uo.shape[0], bool)]
    # grid topology: each vehicle reacts to its right and upper neighbours, both ways
    d = np.linalg.norm(pv[:, None] - pv[None], axis=-1) if n <= 1500 else None
    edges = np.argwhere((d > 0) & (d < 3.01)) if d is not None else np.zeros((0, 2), int)
    edges = edges[:, ::-1].copy()          # (src, dst)
    est, tr = AlphaBetaEstimator(), ReactionTracker()
    ids = list(range(n))
    oids = list(range(n + uo.shape[0]))
    vv = np.zeros_like(pv)
    out = []
    for k in range(steps):
        t = k * dt
        u = uo + uv * t
        p_obj = np.vstack([pv, u])
        t0 = time.perf_counter()
        v_obj = None
        if mode == "predictive":
            _, vu = est.update(t, oids[n:], u)
            v_obj = np.vstack([vv, vu])
        r = fleet_reactions(pv, 1.5, p_obj, isv, edges, mode=mode, v_objects_est=v_obj,
                            dt=dt, v_vehicles=vv)
        tr.update(t, r, ids, oids)
        out.append(time.perf_counter() - t0)
    return float(np.median(out) * 1e6)


def time_danger(n_objects: int, steps: int, dt: float, rng: np.random.Generator) -> float:
    """Median microseconds of ``zones.danger_entries`` (the safety counter) per step."""
    pv, uo, uv = scene(n_objects, rng)
    n = pv.shape[0]
    owner = np.r_[np.arange(n), -np.ones(len(uo), int)]
    out = []
    for k in range(steps):
        p_obj = np.vstack([pv, uo + uv * k * dt])
        t0 = time.perf_counter()
        danger_entries(pv, 0.8, p_obj, object_owner=owner)
        out.append(time.perf_counter() - t0)
    return float(np.median(out) * 1e6)


def time_orca(n_objects: int, steps: int, dt: float, rng: np.random.Generator) -> float:
    """Median microseconds of RVO2 ``do_step`` for the same agents (vehicles + UOs)."""
    from pyrvo import RVOSimulator

    pv, uo, uv = scene(n_objects, rng)
    sim = RVOSimulator(dt, 5.0, 10, 2.0, 2.0, 0.4, 4.0)
    pref = []
    for p in pv:
        sim.add_agent((float(p[0]), float(p[1])))
        pref.append((2.058, 0.0))
    for p, v in zip(uo, uv):
        sim.add_agent((float(p[0]), float(p[1])))
        pref.append((float(v[0]), float(v[1])))
    for a, pv_ in enumerate(pref):
        sim.set_agent_pref_velocity(a, pv_)
    out = []
    for _ in range(steps):
        t0 = time.perf_counter()
        sim.do_step()
        out.append(time.perf_counter() - t0)
    return float(np.median(out) * 1e6)


def time_certificate(stem: str, mode: str, t_end: float) -> dict:
    """Whole ``Level2Stage.step`` and its certificate calls over a Level 2 run of a scenario.

    Runs tests/level2/l2sim.py (numpy double integrator, the real Level2Stage) on
    missions/scenarios/<stem>.yaml and wraps ``executor.level2.certify`` (topology and
    augmented certificates, cached / rate-limited inside level2.py) with a timer.
    Returns steps, mean step [us], certify calls, certify amortised per step [us], and the
    largest single certify call [us].
    """
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root / "tests" / "level2"))
    from dataclasses import replace

    import executor.level2 as l2
    from l2sim import run
    from planner.mission import load_mission

    cert_t: list[float] = []
    step_t: list[float] = []
    certify0, step0 = l2.certify, l2.Level2Stage.step

    def certify(*a, **k):
        t0 = time.perf_counter()
        out = certify0(*a, **k)
        cert_t.append(time.perf_counter() - t0)
        return out

    def step(self, *a, **k):
        t0 = time.perf_counter()
        out = step0(self, *a, **k)
        step_t.append(time.perf_counter() - t0)
        return out

    l2.certify, l2.Level2Stage.step = certify, step
    try:
        m = replace(load_mission(root / "missions" / "scenarios" / f"{stem}.yaml"),
                    avoidance=mode)
        run(m, t_end=t_end)
    finally:
        l2.certify, l2.Level2Stage.step = certify0, step0
    s = max(len(step_t), 1)
    return {"steps": len(step_t), "step_us": float(np.sum(step_t) / s * 1e6),
            "calls": len(cert_t), "cert_us": float(np.sum(cert_t) / s * 1e6),
            "cert_max_us": float(max(cert_t, default=0.0) * 1e6),
            "n_vehicles": len(m.ids), "n_uos": len(m.uos)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=5, help="repetitions; medians reported")
    ap.add_argument("--dt", type=float, default=1 / 60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cert-scenarios", nargs="*", default=["scale_20v_10uo", "six_uos"],
                    help="missions/scenarios stems for the amortised certificate table")
    ap.add_argument("--cert-t-end", type=float, default=40.0, help="simulated s per run")
    a = ap.parse_args()
    print("| objects | Level 2 paper [us/step] | Level 2 predictive [us/step] | "
          "danger count [us/step] | ORCA pyrvo do_step [us/step] | paper / ORCA | "
          "predictive / ORCA |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for n in a.sizes:
        # rounds alternate the four timings, so a load spike on the shared box hits every
        # column alike; each entry is the median over rounds of the per-round median
        rows = []
        for _ in range(a.rounds):
            rows.append((time_level2(n, a.steps, "paper", a.dt, np.random.default_rng(a.seed)),
                         time_level2(n, a.steps, "predictive", a.dt,
                                     np.random.default_rng(a.seed)),
                         time_danger(n, a.steps, a.dt, np.random.default_rng(a.seed)),
                         time_orca(n, a.steps, a.dt, np.random.default_rng(a.seed))))
        lp, lq, dg, orca = np.median(np.array(rows), axis=0)
        print(f"| {n} | {lp:.0f} | {lq:.0f} | {dg:.0f} | {orca:.0f} | {lp / orca:.2f} | "
              f"{lq / orca:.2f} |")
    if a.cert_scenarios:
        print()
        print("| scenario | mode | vehicles + UOs | steps | Level2Stage.step mean [us] | "
              "certify calls | certify amortised [us/step] | largest certify [us] |")
        print("|---|---|---:|---:|---:|---:|---:|---:|")
        for stem in a.cert_scenarios:
            for mode in ("paper", "predictive"):
                c = time_certificate(stem, mode, a.cert_t_end)
                print(f"| {stem} | {mode} | {c['n_vehicles']} + {c['n_uos']} | {c['steps']} | "
                      f"{c['step_us']:.0f} | {c['calls']} | {c['cert_us']:.0f} | "
                      f"{c['cert_max_us']:.0f} |")


if __name__ == "__main__":
    main()
