"""The runtime's paper policy (executor/level2/paper.py ``PaperPolicy.react``, the compiled
fleet-wide form) against Algorithms 1 and 2 as the paper writes them
(executor/level2/algorithms.py, one vehicle at a time over small dicts) on random scenes:
several vehicles (some not controlled), UOs, some existing reaction edges, per-vehicle
alert radii; continuous scenes and 0.5 m lattice scenes whose distances hit the alert
radius exactly (line 5 reads "<=") and put objects on top of vehicles.

For every controlled vehicle i the runtime's reactions must be exactly the intruders
Algorithm 1/2 holds at p_cross, i's desired position p_j + (p_i - p_cross) within 1e-9 m
(the two compute the same point by different formulas, ~1e-15 m apart), the edges
T_{j->i} Algorithm 1/2 adds exactly the runtime's ``added`` reactions, and the existing
edges whose desired position it moves (Table I) exactly the runtime's replaced terms.
"""

from __future__ import annotations

import numpy as np
import pytest

from executor.level2.algorithms import FR, local_representation, react_local
from executor.level2.paper import PaperPolicy
from executor.level2.policy import FleetView, PolicyContext, SensedObjects

#: desired positions agree within this [m] (the brief's bound; rounding is ~1e-15 m)
POS_TOL = 1e-9
SCENES = 200


def _scene(rng: np.random.Generator, lattice: bool):
    """(vehicle positions (N, 2), UO positions (U, 2), alert radii (N,), controlled (N,),
    edges (src, dst) set)."""
    n, u = int(rng.integers(2, 9)), int(rng.integers(0, 6))
    if lattice:
        # 0.5 m lattice, radii 1, 1.5 or 2.5 m: squared distances are exact multiples of
        # 0.25, so |p_j - p_i| = r_i happens exactly (3-4-5: 1.5, 2 -> 2.5)
        pv = rng.integers(0, 12, (n, 2)) * 0.5
        pu = rng.integers(0, 12, (u, 2)) * 0.5
        ra = rng.choice([1.0, 1.5, 2.5], n)
        if u and rng.random() < 0.5:
            pu[0] = pv[int(rng.integers(n))]                # a UO on top of a vehicle
        if rng.random() < 0.3:
            pv[1] = pv[0]                                   # two vehicles on top
    else:
        side = float(rng.uniform(3.0, 8.0))
        pv = rng.uniform(0.0, side, (n, 2))
        pu = rng.uniform(-1.0, side + 1.0, (u, 2))
        ra = rng.uniform(1.0, 2.5, n)
    controlled = rng.random(n) < 0.85
    edges = {(int(a), int(b)) for a in range(n) for b in range(n)
             if a != b and rng.random() < 0.3}
    return pv, pu.reshape(-1, 2), ra, controlled, edges


def _runtime(pv, pu, ra, controlled, edges):
    """PaperPolicy.react on the scene: (desired {(i, j): (2,)}, added {(i, j)}, replaced
    {(i, vehicle j)})."""
    n, u = len(pv), len(pu)
    po = np.vstack([pv, pu])
    ov = np.r_[np.arange(n), -np.ones(u, int)]
    W = np.zeros((n, n))
    for src, dst in edges:
        W[dst, src] = 1.0                                   # dst reacts to src
    ctx = PolicyContext(None, tuple(range(n)), 1 / 60, np.full(n, 0.5), ra, np.full(n, 0.8),
                        np.full(n, 3.0), np.full(n, 4.0), np.full(n, np.inf))
    fleet = FleetView(0.0, pv, np.zeros((n, 2)), None, controlled, np.ones(n, bool), 0, W)
    objects = SensedObjects(np.arange(n + u), po, None, np.full(n + u, 0.5), ov >= 0, ov,
                            np.where(controlled[np.maximum(ov, 0)] & (ov >= 0), ov, -1))
    r = PaperPolicy(ctx).react(fleet, objects).reactions
    desired = {(int(i), int(j)): d for i, j, d in zip(r.i, r.j, r.desired())}
    added = {(int(i), int(j)) for i, j, a in zip(r.i, r.j, r.added) if a}
    replaced = {(int(i), int(j)) for i, j in r.replaced_pairs(ov)}
    return desired, added, replaced


def _algorithms(pv, pu, ra, controlled, edges):
    """Algorithms 1/2 run by each controlled vehicle on its local representation, in the
    same form as ``_runtime``."""
    n = len(pv)
    geometry = {k: p for k, p in enumerate(np.vstack([pv, pu]))}
    fr_original = FR.build({k: pv[k] for k in range(n)}, edges)
    uos = set(range(n, n + len(pu)))
    desired, added, replaced = {}, set(), set()
    for i in np.flatnonzero(controlled).tolist():
        lfr = local_representation(fr_original, i)
        real = FR(FR.build(geometry, ()).geometry, lfr.topology)
        out = react_local(i, float(ra[i]), lfr, real, uo_ids=uos)
        for j in out.desired:
            desired[(i, j)] = geometry[j] + (pv[i] - out.pos(j))   # i holds j at p_cross
            if (j, i) in lfr.topology:
                replaced.add((i, j))                        # Table I: geometry only
        added |= {(i, j) for j, dst in out.topology - lfr.topology if dst == i}
    return desired, added, replaced


@pytest.mark.parametrize("lattice", [False, True], ids=["continuous", "lattice"])
def test_paper_policy_equals_algorithms_1_and_2(lattice: bool) -> None:
    reacting = boundary = n_added = n_replaced = 0
    for seed in range(SCENES):
        rng = np.random.default_rng(seed + (10_000 if lattice else 0))
        scene = _scene(rng, lattice)
        got_d, got_a, got_r = _runtime(*scene)
        want_d, want_a, want_r = _algorithms(*scene)
        assert set(got_d) == set(want_d), seed
        for key, d in want_d.items():
            assert np.abs(got_d[key] - d).max() <= POS_TOL, (seed, key)
        assert got_a == want_a, seed
        assert got_r == want_r, seed
        reacting, n_added, n_replaced = (reacting + len(want_d), n_added + len(want_a),
                                         n_replaced + len(want_r))
        pv, pu, ra = scene[0], scene[1], scene[2]
        po = np.vstack([pv, pu])
        boundary += sum(np.linalg.norm(po[j] - pv[i]) == ra[i] for i, j in want_d)
    # the scenes exercise the rule: many reactions, both kinds (Tables I and II), and
    # (lattice) pairs exactly at r_Vi (measured: ~1400-1500 reactions, ~300 replaced, 138
    # on the boundary)
    assert reacting >= 5 * SCENES and n_added >= 3 * SCENES and n_replaced >= SCENES
    assert boundary >= (20 if lattice else 0)
