"""executor/sim/safety.py: exact obstacle distances, danger-entry episodes, recount from rows."""

from __future__ import annotations

import numpy as np
import pytest

from executor.sim.safety import ObstacleGeometry, SafetyMonitor, recount
from formats.maps import load_map
from tests.executor.conftest import ROOT


@pytest.mark.parametrize("name", ["paper", "maze", "canal"])
def test_stacked_distances_equal_map_distance(name):
    mp = load_map(ROOT / "maps" / f"{name}.yaml")
    g = ObstacleGeometry.from_obstacles(mp.obstacles)
    rng = np.random.default_rng(0)
    q = rng.uniform(mp.bounds[:2], mp.bounds[2:], size=(3000, 2))
    ref = np.stack([ob.distance(q) for ob in mp.obstacles], axis=1)
    assert np.abs(g.distances(q) - ref).max() < 1e-9


def test_pair_entries_are_counted_as_episodes():
    # danger disc 0.8 m + body 0.3 m: entry below 1.1 m centre distance; enter, stay, leave,
    # enter again = 2 episodes.
    mon = SafetyMonitor(np.array([1, 2]), np.array([0.3, 0.3]), np.array([0.8, 0.8]))
    for t, d in enumerate([3.0, 1.2, 1.05, 1.0, 1.05, 1.5, 1.09, 2.0]):
        mon.update(float(t), np.array([[0.0, 0.0], [d, 0.0]]))
    assert [e.t for e in mon.episodes] == [2.0, 6.0]
    assert mon.min_separation_m == pytest.approx(1.0 - 0.6)


def test_uo_body_entering_vehicle_danger_disc():
    # object 9 (a UO: danger radius 0) of radius 0.5 vs vehicle danger 0.8: bound 1.3 m
    mon = SafetyMonitor(np.array([1, 9]), np.array([0.3, 0.5]), np.array([0.8, 0.0]))
    mon.update(0.0, np.array([[0.0, 0.0], [1.31, 0.0]]))
    assert mon.count == 0
    mon.update(1.0, np.array([[0.0, 0.0], [1.29, 0.0]]))
    assert mon.count == 1 and (mon.episodes[0].a, mon.episodes[0].b) == (1, 9)


def test_obstacle_entries_and_skipping_keeps_exact_minimum():
    mp = load_map(ROOT / "maps" / "canal.yaml")
    g = ObstacleGeometry.from_obstacles(mp.obstacles)
    xs = np.linspace(6.0, 74.0, 2000)
    ys = 20.0 + 0.8 * np.sin(xs)  # wobbles inside the 3 m canal: comes within 0.7 m of a bank
    full = SafetyMonitor(np.array([1]), np.array([0.3]), np.array([0.8]), g)
    fast = SafetyMonitor(np.array([1]), np.array([0.3]), np.array([0.8]), g, max_speed=np.array([4.0]))
    for k, (x, y) in enumerate(zip(xs, ys)):  # 0.034 m per step at 4 m/s -> 8.5 ms
        full.update(k * 0.0085, np.array([[x, y]]))
        fast.update(k * 0.0085, np.array([[x, y]]))
    assert full.count > 0
    assert [(e.t, e.b) for e in fast.episodes] == [(e.t, e.b) for e in full.episodes]
    assert fast.min_obstacle_clearance_m == full.min_obstacle_clearance_m
    assert all(e.b < 0 for e in full.episodes)  # obstacle episodes are named -1 - index


def test_recount_from_rows():
    t = np.repeat(np.arange(4) * 0.05, 2)
    ids = np.tile([1, 2], 4)
    xy = np.array([[0, 0], [3, 0], [0, 0], [1.0, 0], [0, 0], [3, 0], [0, 0], [0.9, 0]], float)
    mon = recount(t, ids, xy, {1: 0.3, 2: 0.3}, {1: 0.8, 2: 0.8})
    assert mon.count == 2 and mon.min_separation_m == pytest.approx(0.3)


def test_per_class_gap_minima_equal_numpy():
    # 3 vehicles (danger > 0) and 3 UOs (danger 0) on a small random walk, UOs appearing
    # late, a UO pair driven through each other: the monitor's vehicle-vehicle and
    # vehicle-UO surface-gap minima equal the numpy definition over the present pairs.
    # Tolerance 1e-12 m: the kernel and numpy take the same hypot of the same differences.
    rng = np.random.default_rng(21)
    nv, nu, steps = 3, 3, 400
    radius = np.array([0.3, 0.35, 0.4, 0.5, 0.45, 0.6])
    danger = np.array([0.8, 0.9, 1.0, 0.0, 0.0, 0.0])
    P = np.cumsum(rng.normal(0, 0.15, (steps, nv + nu, 2)), axis=0) + rng.uniform(-3, 3, (nv + nu, 2))
    P[:, 4] = P[:, 3] + np.linspace(-3, 3, steps)[:, None] * [1.0, 0.0]     # UO 4 through UO 3
    present = np.ones((steps, nv + nu), bool)
    present[:50, 3:] = False
    present[:120, 5] = False
    mon = SafetyMonitor(np.arange(nv + nu), radius, danger)
    for k in range(steps):
        mon.update(0.05 * k, P[k], present[k])
    veh = danger > 0
    iu, ju = np.triu_indices(nv + nu, 1)
    d = np.hypot(P[:, iu, 0] - P[:, ju, 0], P[:, iu, 1] - P[:, ju, 1])   # (steps, pairs)
    gap = np.where(present[:, iu] & present[:, ju], d - radius[iu] - radius[ju], np.inf)
    nveh = veh[iu].astype(int) + veh[ju].astype(int)
    want_vv = gap[:, nveh == 2].min()
    want_vu = gap[:, nveh == 1].min()
    assert abs(mon.min_separation_m - want_vv) <= 1e-12
    assert abs(mon.min_vehicle_uo_gap_m - want_vu) <= 1e-12
    # the UO pair overlapped deeply, and that counts for neither minimum nor any entry
    assert gap[:, nveh == 0].min() < -0.9 and gap[:, nveh == 0].min() < min(want_vv, want_vu)
    assert all(danger[e.a] > 0 or danger[e.b] > 0 for e in mon.episodes)
    assert mon.min_vehicle_obstacle_gap_m == mon.min_obstacle_clearance_m == np.inf


def test_gap_minima_are_inf_without_a_pair_of_the_class():
    # one vehicle and no UO: no vehicle-vehicle and no vehicle-UO pair (summary.json: null)
    mon = SafetyMonitor(np.array([1]), np.array([0.3]), np.array([0.8]))
    mon.update(0.0, np.zeros((1, 2)))
    assert mon.min_separation_m == np.inf and mon.min_vehicle_uo_gap_m == np.inf
    # two UOs only: nothing monitored at all
    mon = SafetyMonitor(np.array([7, 8]), np.array([0.5, 0.5]), np.array([0.0, 0.0]))
    mon.update(0.0, np.array([[0.0, 0.0], [0.1, 0.0]]))
    assert mon.count == 0 and mon.min_separation_m == np.inf == mon.min_vehicle_uo_gap_m
