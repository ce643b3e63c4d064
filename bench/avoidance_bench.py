"""Level 2 cost per control step (zones + Algorithms 1/2 or predictive + events + the
augmented-formation certificate, amortised) for 10, 100 and 1000 objects, against ORCA
(pyrvo, C++ RVO2) stepping the same agents in the same run; the pair search's two paths
(every pair / grids, the threshold executor/level2/kernels.py ``BRUTE_MAX_PAIRS``); the cost
of one certificate at 100 and 800 vehicles; and the amortised certificate cost over whole
Level 2 scenario runs.

A benchmark script: prints a markdown table; it must not be imported by the library.
"""

from __future__ import annotations

# isort: off
import formca  # noqa: F401  (before numpy: it pins numpy's SIMD kernels)
# isort: on
import argparse
import time
from pathlib import Path

import numpy as np

from executor.level2.certificate import stabilise_reactions
from executor.level2.estimation import AlphaBetaEstimator
from executor.level2.events import ReactionTracker
from executor.level2.reactions import fleet_reactions
from executor.level2.zones import danger_entries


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
                ) -> tuple[float, float, float]:
    """One Level 2 step: estimator (predictive) + zones/reactions + events, and the
    augmented certificate as executor/level2/stage.py schedules it.

    The formation is the 3 m grid's breadth-first spanning tree from vehicle 0 (what Level 2
    falls back to: the two-way grid itself is not certifiable with eq. (7)). The augmented
    certificate (``stabilise_reactions`` with ``stability.certify``) reruns, as in
    ``Level2Stage._stabilise``, when the reacting pairs, their ``added`` flags or a weight's
    half-octave bin change, at most every ``CERT_MIN_INTERVAL_S``.

    Returns (median us per step without the certificate, certificate us per step amortised
    = total certificate time / steps, largest single certificate us). Danger-entry counting
    is the runtime's safety counter, timed separately (``time_danger``).
    """
    from executor.control.coupling import Coupling
    from executor.control.linear import PAPER_GAINS
    from executor.control.stability import certify
    from executor.level2.certificate import CERT_MIN_INTERVAL_S, WEIGHT_BINS_PER_OCTAVE
    from executor.level2.membership import spanning_tree

    pv, uo, uv = scene(n_objects, rng)
    n = pv.shape[0]
    isv = np.r_[np.ones(n, bool), np.zeros(uo.shape[0], bool)]
    ov = np.r_[np.arange(n), -np.ones(uo.shape[0], int)]
    # grid topology: each vehicle's right / upper neighbours, both ways; Level 2 reacts
    # along its spanning tree from the RV (vehicle 0)
    grid = _grid_edges(pv)
    tree = spanning_tree(grid, 0, range(n))
    coupling = Coupling.from_topology(tuple(range(n)), tree, 0)
    edges = np.array(tree, dtype=np.int64).reshape(-1, 2)     # (src, dst)
    est, tr = AlphaBetaEstimator(), ReactionTracker()
    ids = list(range(n))
    oids = list(range(n + uo.shape[0]))
    vv = np.zeros_like(pv)
    out, cert = [], []
    cert_key, cert_t = None, -np.inf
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
                            v_vehicles=vv)
        tr.update(t, r, ids, oids)
        t1 = time.perf_counter()
        out.append(t1 - t0)
        wbin = np.floor(np.log2(np.maximum(r.w, 1e-12)) * WEIGHT_BINS_PER_OCTAVE).astype(int)
        key = tuple(zip(r.i.tolist(), r.j.tolist(), r.added.tolist(), wbin.tolist()))
        if len(r) and key != cert_key and t - cert_t >= CERT_MIN_INTERVAL_S:
            t2 = time.perf_counter()
            stabilise_reactions(r, certify, coupling, PAPER_GAINS, object_vehicle_index=ov,
                                t=t)
            cert.append(time.perf_counter() - t2)
            cert_key, cert_t = key, t
    return (float(np.median(out) * 1e6), float(np.sum(cert) / steps * 1e6),
            float(max(cert, default=0.0) * 1e6))


def _grid_edges(pv: np.ndarray) -> list[tuple[int, int]]:
    """(src, dst) pairs of vehicles 3 m apart on the grid, both directions."""
    from scipy.spatial import cKDTree

    pr = cKDTree(pv).query_pairs(3.01, output_type="ndarray")
    return sorted([(int(a), int(b)) for a, b in pr] + [(int(b), int(a)) for a, b in pr])


def time_one_certificate(n: int, reps: int = 5) -> dict:
    """Microseconds of one ``stability.certify`` call at n vehicles (median of reps):
    the grid's spanning tree with UO reactions on 20 % of the vehicles ('tree + UOs'), the
    same plus 10 mutual vehicle-vehicle reactions of weight 4 ('+ mutual'), and the
    two-way grid itself, one strongly connected graph ('two-way grid', dense N x N)."""
    from executor.control.coupling import Coupling
    from executor.control.linear import PAPER_GAINS
    from executor.control.stability import certify
    from executor.level2.stage import spanning_tree

    rng = np.random.default_rng(1)
    side = int(np.ceil(np.sqrt(n)))
    pv = (np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
          * 3.0).astype(float)
    grid = _grid_edges(pv)
    tree = Coupling.from_topology(tuple(range(n)), spanning_tree(grid, 0, range(n)), 0)
    ext = [(int(i), 4.0 + 26.0 * float(rng.random()))
           for i in rng.choice(n, max(1, n // 5), replace=False)]
    W = np.array(tree.W)
    for a in rng.choice(np.arange(1, n), min(10, n - 1), replace=False):
        W[a, a - 1] += 4.0
        W[a - 1, a] += 4.0
    mutual = Coupling(tree.ids, W, tree.w_ref, tree.rv)
    twoway = Coupling.from_topology(tuple(range(n)), grid, 0)
    out = {}
    for name, c, e in (("tree + UOs", tree, ext), ("+ mutual", mutual, ext),
                       ("two-way grid", twoway, [])):
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            certify(c, PAPER_GAINS, external_edges=e)
            ts.append(time.perf_counter() - t0)
        out[name] = float(np.median(ts) * 1e6)
    return out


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


def time_evasion(n_objects: int, steps: int, dt: float, rng: np.random.Generator
                 ) -> tuple[float, float]:
    """Median microseconds per step of the last-resort evasion (``evasion.evasion_accel``,
    predictive mode's safety filter, not part of the issue's Level 2 step) on the same scene,
    and the mean number of vehicles evading. A worst case: the vehicles never move, so the
    UOs drive through them and the filter has threats to resolve at every step (about a
    fifth of the vehicles); in the 100-vehicle runs it acts 0-18 times per run."""
    from executor.level2.evasion import evasion_accel

    pv, uo, uv = scene(n_objects, rng)
    n, m = pv.shape[0], uo.shape[0]
    ov = np.r_[np.arange(n), -np.ones(m, int)]
    vv = np.zeros_like(pv)
    alive, evading = np.ones(n, bool), np.zeros(n, bool)
    dr, am, vm, orad = np.full(n, 0.8), np.full(n, 3.0), np.full(n, 4.0), np.full(n + m, 0.5)
    out, cnt = [], []
    for k in range(steps):
        p_obj = np.vstack([pv, uo + uv * k * dt])
        v_obj = np.vstack([vv, uv])
        t0 = time.perf_counter()
        a = evasion_accel(pv, vv, alive, dr, am, vm, p_obj, v_obj, orad, ov,
                          evading=evading, dt=dt)
        out.append(time.perf_counter() - t0)
        evading = ~np.isnan(a[:, 0])
        cnt.append(int(evading.sum()))
    return float(np.median(out) * 1e6), float(np.mean(cnt))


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


def time_pair_search(n_objects: int, reps: int, rng: np.random.Generator
                     ) -> tuple[int, float, float, int]:
    """Median microseconds of the compiled pair search (``kernels.candidate_pairs``) forced
    onto every pair and onto the grids, on the bench scene with the predictive mode's reach
    (gap 1.725 m + 3 s x speed relative to the fleet: the vehicles at rest, the UOs at 1.5
    m/s). Returns (vehicle x object pairs, every pair [us], grids [us], pairs found)."""
    from executor.level2 import kernels

    pv, uo, uv = scene(n_objects, rng)
    n = pv.shape[0]
    po = np.ascontiguousarray(np.vstack([pv, uo]))
    ov = np.r_[np.arange(n), -np.ones(len(uo), int)].astype(np.int64)
    a = np.full(n, 1.5 * 1.15)
    b = np.r_[np.zeros(n), np.full(len(uo), 3.0 * 1.5)]
    cap, act = np.full(n, np.inf), np.ones(n, bool)
    out = []
    for threshold in (n * len(po) + 1, 0):
        kernels.candidate_pairs(pv, po, ov, a, b, cap, act, threshold)      # compiled
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            found = kernels.candidate_pairs(pv, po, ov, a, b, cap, act, threshold)
            ts.append(time.perf_counter() - t0)
        out.append(float(np.median(ts) * 1e6))
    return n * len(po), out[0], out[1], len(found[0])


def time_certificate(stem: str, mode: str, t_end: float) -> dict:
    """The whole Level 2 stage step (``Level2Stage._step``: one compiled call, and Python
    for the rare parts) and its certificate calls
    over a Level 2 run of a scenario.

    Runs the production runtime on the numpy double-integrator simulator
    (executor/sim/simulator.py) on missions/scenarios/<stem>.yaml twice (the first loads the
    compiled kernels) and, in the second, wraps
    ``executor.level2.certify`` and its
    ``augmented`` form (topology and augmented certificates, cached / rate-limited inside
    level2.py) with a timer; "certify calls" counts every certificate (a fallback makes
    several per decision).
    Returns steps, mean step [us], certify calls, certify amortised per step [us], and the
    largest single certify call [us].
    """
    root = Path(__file__).resolve().parents[1]
    import tempfile
    from dataclasses import replace

    import executor.level2.stage as l2
    from executor.runtime import run
    from executor.sim.simulator import DoubleIntegrator
    from formats.mission import load_mission

    cert_t: list[float] = []
    step_t: list[float] = []
    certify0, step0 = l2.certify, l2.Level2Stage._step

    def certify(*a, **k):
        t0 = time.perf_counter()
        out = certify0(*a, **k)
        cert_t.append(time.perf_counter() - t0)
        return out

    def augmented(*a, **k):           # stabilise_reactions' path (certify.augmented)
        t0 = time.perf_counter()
        out = certify0.augmented(*a, **k)
        cert_t.append(time.perf_counter() - t0)
        return out

    certify.augmented = augmented

    def step(self, *a, **k):
        t0 = time.perf_counter()
        out = step0(self, *a, **k)
        step_t.append(time.perf_counter() - t0)
        return out

    m = replace(load_mission(root / "missions" / "scenarios" / f"{stem}.yaml"), avoidance=mode)
    with tempfile.TemporaryDirectory() as d:      # first run: the kernels load from the cache
        run(m, out_dir=d, plots=False, level2="on", duration_s=t_end, simulator=DoubleIntegrator)
    l2.certify, l2.Level2Stage._step = certify, step
    try:
        with tempfile.TemporaryDirectory() as d:
            run(m, out_dir=d, plots=False, level2="on", duration_s=t_end,
                simulator=DoubleIntegrator)
    finally:
        l2.certify, l2.Level2Stage._step = certify0, step0
    s = max(len(step_t), 1)
    return {"steps": len(step_t), "step_us": float(np.sum(step_t) / s * 1e6),
            "calls": len(cert_t), "cert_us": float(np.sum(cert_t) / s * 1e6),
            "cert_max_us": float(max(cert_t, default=0.0) * 1e6),
            "n_vehicles": len(m.ids), "n_uos": len(m.uos)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="*", default=[10, 100, 1000])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=5, help="repetitions; medians reported")
    ap.add_argument("--dt", type=float, default=1 / 60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pair-sizes", type=int, nargs="*", default=[40, 60, 80, 100, 200, 1000],
                    help="object counts for the pair-search table")
    ap.add_argument("--cert-scenarios", nargs="*", default=["scale_20v_10uo", "six_uos"],
                    help="missions/scenarios stems for the amortised certificate table")
    ap.add_argument("--cert-t-end", type=float, default=40.0, help="simulated s per run")
    ap.add_argument("--cert-sizes", type=int, nargs="*", default=[100, 800],
                    help="vehicle counts for the one-certificate table")
    a = ap.parse_args()
    print("| objects | paper [us/step] | predictive [us/step] | certificate amortised "
          "paper / predictive [us/step] | danger count [us/step] | ORCA pyrvo do_step "
          "[us/step] | paper total / ORCA | predictive total / ORCA | evasion, worst case "
          "[us/step] (vehicles evading) | predictive + evasion / ORCA |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in a.sizes:
        # rounds alternate the timings, so a load spike on the shared box hits every
        # column alike; each entry is the median over rounds of the per-round figure
        rows = []
        for _ in range(a.rounds):
            lp = time_level2(n, a.steps, "paper", a.dt, np.random.default_rng(a.seed))
            lq = time_level2(n, a.steps, "predictive", a.dt, np.random.default_rng(a.seed))
            ev = time_evasion(n, a.steps, a.dt, np.random.default_rng(a.seed))
            rows.append((lp[0], lq[0], lp[1], lq[1],
                         time_danger(n, a.steps, a.dt, np.random.default_rng(a.seed)),
                         time_orca(n, a.steps, a.dt, np.random.default_rng(a.seed)),
                         ev[0], ev[1]))
        lp, lq, cp, cq, dg, orca, evt, evn = np.median(np.array(rows), axis=0)
        print(f"| {n} | {lp:.0f} | {lq:.0f} | {cp:.1f} / {cq:.1f} | {dg:.0f} | {orca:.0f} | "
              f"{(lp + cp) / orca:.2f} | {(lq + cq) / orca:.2f} | {evt:.0f} ({evn:.1f}) | "
              f"{(lq + cq + evt) / orca:.2f} |")
    if a.pair_sizes:
        print()
        print("| objects | vehicle x object pairs | every pair [us] | grids [us] | pairs found |")
        print("|---:|---:|---:|---:|---:|")
        for n in a.pair_sizes:
            nm, every, grid, k = time_pair_search(n, 200, np.random.default_rng(a.seed))
            print(f"| {n} | {nm} | {every:.1f} | {grid:.1f} | {k} |")
    if a.cert_sizes:
        print()
        print("| vehicles | one certificate: tree + UOs [us] | + 10 mutual reactions [us] | "
              "two-way grid (one strongly connected graph) [us] |")
        print("|---:|---:|---:|---:|")
        for n in a.cert_sizes:
            c = time_one_certificate(n)
            print(f"| {n} | {c['tree + UOs']:.0f} | {c['+ mutual']:.0f} | "
                  f"{c['two-way grid']:.0f} |")
    if a.cert_scenarios:
        print()
        print("| scenario | mode | vehicles + UOs | steps | Level 2 stage step mean [us] | "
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
