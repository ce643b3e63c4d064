"""The map in Level 2 (executor/level2/obstacles.py): the obstacle-aware side-step, squeeze and
evasion on small scenes, the compiled kernels against the plain definitions of
reference_kernels.py, and runs on maps whose obstacles no vehicle comes near, byte-identical to
Level 2 without the map. No PyBullet.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

import executor.level2.evasion as ev
import executor.level2.obstacles as ob
import tests.level2.reference_kernels as ref
from executor.level2 import obstacle_kernels
from executor.level2.evasion import EVADE_MARGIN_M, evasion_accel
from executor.level2.obstacles import (
    SIDESTEP_MARGIN_M,
    SIDESTEP_RAY_STEP_M,
    ObstacleField,
    limit_sidesteps,
    path_deficits,
)
from formats.maps import Box, Circle, Map, Polygon
from tests.level2 import records
from tests.level2.reference_kernels import clearance, obstacle_clearance

DANGER, RADIUS, UO_R, AMAX, VMAX, DT = 0.8, 0.3, 0.5, 3.0, 4.0, 1 / 60
GAP = 1.5 * 1.25          # alert radius x (1 + margin + hold margin): a held reaction's gap [m]
R_MAP = DANGER + SIDESTEP_MARGIN_M


def field(*obstacles, bounds=(-50.0, -50.0, 50.0, 50.0)) -> ObstacleField:
    return ObstacleField.from_map(Map("t", bounds, (0.0, 0.0), (1.0, 0.0), obstacles=obstacles))


def h(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


# ------------------------------------------------------------------ geometry


def test_field_elements_match_the_safety_geometry() -> None:
    """Per obstacle, the smallest element distance equals executor.sim.safety's signed distance
    for points outside (to 1e-12: the same formulas); the bounds are the four half-planes."""
    from executor.sim.safety import ObstacleGeometry

    obs = (Circle((5.0, 5.0), 2.0), Box((-6.0, 4.0), (4.0, 2.0), 30.0),
           Polygon(((0.0, -8.0), (6.0, -8.0), (6.0, -3.0), (3.0, -5.0), (0.0, -3.0))))
    f = field(*obs, bounds=(-20.0, -15.0, 25.0, 18.0))
    rng = np.random.default_rng(0)
    p = rng.uniform(-19.0, 24.0, (400, 2))
    ref = ObstacleGeometry.from_obstacles(obs).distances(p)
    out = p[(ref > 0.0).all(axis=1)]
    ref = ref[(ref > 0.0).all(axis=1)]
    ee = np.broadcast_to(np.arange(len(f.E)), (len(out), len(f.E)))
    d = obstacle_kernels.distances(f.E, ee.ravel().copy(),
                                   np.repeat(out, len(f.E), axis=0)).reshape(ee.shape)
    for k in range(3):
        np.testing.assert_allclose(d[:, f.label == k].min(axis=1), ref[:, k], atol=1e-12)
    np.testing.assert_array_equal(d[:, f.label == -1][:, 0], out[:, 0] + 20.0)   # x - xmin
    np.testing.assert_array_equal(d[:, f.label == -4][:, 0], 18.0 - out[:, 1])   # ymax - y
    assert [f.label_text(e) for e in np.flatnonzero(f.label < 0)] == ["xmin", "ymin", "xmax",
                                                                      "ymax"]


def test_far_bounds_cost_one_box_test() -> None:
    f = field()
    p = np.array([[0.0, 0.0], [10.0, 3.0]])
    assert f.near(p, np.ones(2, bool), np.full(2, 20.0)) is None
    near = f.near(p, np.ones(2, bool), np.full(2, 45.0))      # xmax 50 within 45 of x = 10
    assert near is not None and near[0].tolist() == [0, 0, 1]
    assert f.label_text(int(near[1][0])) == "xmax"


def _random_field(rng: np.random.Generator) -> ObstacleField:
    obs = []
    for _ in range(int(rng.integers(1, 4))):
        obs.append(Circle(tuple(rng.uniform(-10, 10, 2)), float(rng.uniform(0.5, 3.0))))
    for _ in range(int(rng.integers(1, 3))):
        obs.append(Box(tuple(rng.uniform(-10, 10, 2)), tuple(rng.uniform(1.0, 6.0, 2)),
                       float(rng.uniform(0, 90))))
    obs.append(Polygon(((-14.0, -14.0), (-8.0, -14.0), (-8.0, -9.0), (-11.0, -12.0),
                        (-14.0, -9.0))))
    return field(*obs, bounds=(-16.0, -16.0, 16.0, 16.0))


@pytest.mark.parametrize("seed", range(8))
def test_compiled_geometry_matches_the_reference(seed: int) -> None:
    """near_elements, the element distances, the side-step choice, a squeeze's map deficit
    and the evasion's obstacle trigger on random scenes: the kernels against the reference
    (indices, flags and labels exactly, lengths within RTOL / ATOL)."""
    k = obstacle_kernels
    rng = np.random.default_rng(seed)
    f = _random_field(rng)
    n = 40
    p = rng.uniform(-15.0, 15.0, (n, 2))
    v = rng.normal(0.0, 1.5, (n, 2))
    act = rng.random(n) < 0.9
    reach = rng.uniform(1.0, 12.0, n)
    starts, elem, dist = k.near_elements(p, act, reach, f.E)
    w_starts, w_elem, w_dist = ref.near_elements(p, act, reach, f.E)
    np.testing.assert_array_equal(starts, w_starts)
    np.testing.assert_array_equal(elem, w_elem)
    np.testing.assert_allclose(dist, w_dist, rtol=ref.RTOL, atol=ref.ATOL)
    pts = rng.uniform(-15.0, 15.0, (200, 2))
    ee = rng.integers(0, len(f.E), 200)
    np.testing.assert_allclose(k.distances(f.E, ee, pts), ref.elem_dist(f.E, ee, pts[:, 0],
                                                                        pts[:, 1]),
                               rtol=ref.RTOL, atol=ref.ATOL)
    # side-steps of random reactions
    K = 60
    ki = rng.integers(0, n, K)
    ang = rng.uniform(0, 2 * np.pi, K)
    sv = rng.uniform(0.05, GAP, K)[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    gap = np.full(K, GAP)
    tc = rng.uniform(0.0, 3.0, K)
    s_time = rng.uniform(0.0, 4.0, K)
    Rv = np.full(n, R_MAP)
    o, bl, lb = np.zeros((K, 2)), np.zeros(K, bool), np.zeros(K, np.int64)
    k.sidesteps(p, v, ki, sv, gap, tc, Rv, s_time, starts, elem, f.E, SIDESTEP_RAY_STEP_M,
                ob.SIDESTEP_LENGTH_COST, o, bl, lb)
    w_o, w_bl, w_lb = ref.sidesteps(p, v, ki, sv, gap, tc, Rv, s_time, starts, elem, f.E,
                                    SIDESTEP_RAY_STEP_M, ob.SIDESTEP_LENGTH_COST)
    np.testing.assert_allclose(o, w_o, rtol=ref.RTOL, atol=ref.ATOL)
    np.testing.assert_array_equal(bl, w_bl)
    np.testing.assert_array_equal(lb, w_lb)
    assert bl.any() and (o != sv).any()                      # some steps were blocked
    # a squeeze's map deficit over sampled paths (C, T, 2)
    paths = rng.uniform(-15.0, 15.0, (9, 1, 2)) + np.cumsum(rng.normal(0, 0.3, (9, 31, 2)), 1)
    els, lim = np.arange(len(f.E)), rng.uniform(0.5, 2.0, len(f.E))
    want = np.maximum(lim[None, None, :] - ref.elem_dist(
        f.E, els[None, None, :], paths[..., 0:1], paths[..., 1:2]), 0.0).max(axis=(1, 2))
    np.testing.assert_allclose(path_deficits(f, els, lim, paths), want, rtol=ref.RTOL,
                               atol=ref.ATOL)
    assert (want > 0).any() and (want == 0).any()
    # the evasion's trigger
    was = rng.random(n) < 0.3
    args = (p, v, starts, elem, f.E, np.full(n, DANGER), was, 1.0, 0.1, 0.2)
    dmin, thr = k.obstacle_threats(*args)
    w_dmin, w_thr = ref.obstacle_threats(*args)
    np.testing.assert_allclose(dmin, w_dmin, rtol=ref.RTOL, atol=ref.ATOL)
    np.testing.assert_array_equal(thr, w_thr)


@pytest.mark.parametrize("seed", range(4))
def test_sidesteps_clear_matches_the_reference(seed: int) -> None:
    """kernels._sidesteps_clear against the reference: which reactions
    the map concerns (predictive, vehicle with elements near, a step asked), the steps it
    changes and the ones it blocks (rows exactly, desired points within RTOL / ATOL)."""
    from executor.level2 import kernels

    rng = np.random.default_rng(100 + seed)
    f = _random_field(rng)
    n, m, K = 12, 10, 40
    p = rng.uniform(-15.0, 15.0, (n, 2))
    v = rng.normal(0.0, 1.5, (n, 2))
    v_ref = rng.normal(0.0, 1.0, (n, 2)) if seed % 2 else np.zeros((0, 2))
    ctrl = rng.random(n) < 0.9
    starts, elem, _ = obstacle_kernels.near_elements(p, ctrl, rng.uniform(1.0, 8.0, n), f.E)
    i = np.sort(rng.integers(0, n, K)).astype(np.int64)
    j = rng.integers(0, m, K).astype(np.int64)
    cpl = np.where(rng.random(m) < 0.3, rng.integers(0, n, m), -1).astype(np.int64)
    target = p[i] + rng.normal(0.0, 0.5, (K, 2))
    ang = rng.uniform(0, 2 * np.pi, K)
    step = rng.uniform(0.05, GAP, K)[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    step[rng.random(K) < 0.1] = 0.0                            # no step asked
    disp = p[i] + step - target
    tf = rng.uniform(0.0, 5.0, K)
    danger, gap_all, amax = np.full(n, DANGER), np.full(n, GAP), np.full(n, AMAX)
    H = 3.0
    veh = records.vehicles(np.full(n, 1.5), np.full(n, 30.0), danger, amax, gap_all)
    c = records.config(sidestep_margin=SIDESTEP_MARGIN_M, horizon_s=H, moving_speed=0.2,
                       stopped_deviation=0.5, accel_frac=0.5, t_frac=0.4, t_min=1.0,
                       ray_step=SIDESTEP_RAY_STEP_M, length_cost=ob.SIDESTEP_LENGTH_COST)
    got, changed, blk = kernels._sidesteps_clear(p, v, v_ref, i, j, target, disp, tf, cpl,
                                                starts, elem, f.E, veh, c)
    vm = kernels._prediction_velocity(v, v_ref, 0.2, 0.5) if len(v_ref) else v
    w_disp, w_changed, w_rows = ref.sidesteps_clear(
        p, vm, i, j, target, disp, tf, cpl, starts, elem, f.E, danger, gap_all,
        SIDESTEP_MARGIN_M, H, amax, 0.5, 0.4, 1.0, SIDESTEP_RAY_STEP_M, ob.SIDESTEP_LENGTH_COST)
    assert changed == w_changed and [tuple(r) for r in blk.tolist()] == w_rows
    np.testing.assert_allclose(got, w_disp, rtol=ref.RTOL, atol=ref.ATOL)
    assert changed and len(w_rows) > 0                        # the scenes exercise both


@pytest.mark.parametrize("seed", range(6))
def test_compiled_evasion_with_the_map_matches_the_reference(seed: int) -> None:
    """Random dense scenes among obstacles (``reference_kernels.evasion_scene`` moved into the
    field): the evasion's compiled trigger and choice, with the map in play, against the
    reference's, the blocked info included; a second call returns the same bytes."""
    rng = np.random.default_rng(100 + seed)
    f = _random_field(rng)
    args, kw = ref.evasion_scene(rng, shift=7.5)
    p, v, ctrl = args[0], args[1], args[2]
    n = len(p)
    near = f.near(p, ctrl, ev.evasion_reach(v, np.full(n, DANGER), np.full(n, AMAX)))
    res = []
    for _ in range(2):
        info = np.full((n, 3), -1, np.int64)
        res.append((evasion_accel(*args, info=info, obstacles=(f, near), **kw), info))
    (out, info), (out2, info2) = res
    want = ref.evasion(*args, near=near, E=f.E, **kw)
    assert (info[:, 2] >= 0).sum() >= 3                      # the map is in play
    ref.assert_evasion_matches(out, want, info)
    assert out.tobytes() == out2.tobytes() and info.tobytes() == info2.tobytes()


# ------------------------------------------------------------------ the side-step


def _step(f: ObstacleField, p, v, sv, *, tc=2.0, s_time=10.0, gap=GAP):
    p, v = np.array([p], float), np.array([v], float)
    near = f.near(p, np.ones(1, bool), np.full(1, 20.0))
    return limit_sidesteps(p, v, np.array([0]), np.array([sv], float), np.array([gap]),
                           np.array([tc]), np.full(1, DANGER), np.array([s_time]), near, f)


#: an island whose shore is 2.5 m to the right (-y) of a vehicle at the origin moving +x
ISLAND = Circle((0.0, -5.5), 3.0)


def test_head_on_sidestep_towards_an_island_takes_the_open_side() -> None:
    """A head-on intruder (miss 0) asks for the starboard step of a full gap, 1.875 m, but
    the island leaves 2.5 - 0.9 = 1.6 m: the vehicle steps to the open side instead, the
    whole gap (bit-exact: the ray finds it free)."""
    step, blocked, label = _step(field(ISLAND), (0.0, 0.0), (2.0, 0.0), (0.0, -GAP))
    np.testing.assert_array_equal(step[0], [-0.0, GAP])
    assert not blocked[0] and label[0] == 0


def test_sidestep_keeps_a_small_deficit() -> None:
    """Miss 0.25 m on the open side: the step towards the island (1.625 m) is 0.025-0.075 m
    short of free (0.05 m rays), the other side would need 2.125 m through the intruder's
    track. The step stays on the island side, clipped to the free distance (within the
    ray step), and is reported blocked (SIDESTEP_LENGTH_COST: 0.2 x 0.5 m > the deficit)."""
    step, blocked, _ = _step(field(ISLAND), (0.0, 0.0), (2.0, 0.0), (0.0, -(GAP - 0.25)))
    assert step[0, 0] == 0.0 and -1.6 <= step[0, 1] <= -1.6 + SIDESTEP_RAY_STEP_M
    assert blocked[0]


def test_no_time_for_the_other_side_keeps_the_clipped_step() -> None:
    """As the head-on case, but the feed-forward can move the vehicle only 0.3 m by the
    closest approach: half-way across the intruder's track is worse than short on its own
    side, so the step stays towards the island, clipped (within the ray step)."""
    step, blocked, _ = _step(field(ISLAND), (0.0, 0.0), (2.0, 0.0), (0.0, -GAP), s_time=0.3)
    assert step[0, 0] == 0.0 and -1.6 <= step[0, 1] <= -1.6 + SIDESTEP_RAY_STEP_M
    assert blocked[0]


def test_overtaking_in_a_canal_is_limited_by_the_bank() -> None:
    """A 3.0 m canal (banks at y = +-1.5), an intruder overtaking 0.9 m to port: the plain
    step (0.975 m to starboard) is cut to the 0.6 m the bank leaves (within the ray step);
    the other side is no better (blocked by the other bank)."""
    canal = field(Box((0.0, 6.5), (60.0, 10.0)), Box((0.0, -6.5), (60.0, 10.0)))
    step, blocked, label = _step(canal, (0.0, 0.0), (2.0, 0.0), (0.0, -(GAP - 0.9)))
    assert step[0, 0] == 0.0 and -0.6 <= step[0, 1] <= -0.6 + SIDESTEP_RAY_STEP_M
    assert blocked[0] and canal.label[label[0]] == 1             # the south bank (obstacle 1)


def test_obstacle_ahead_is_seen_at_the_closest_approach() -> None:
    """The island is 4 m ahead: beside the vehicle only when it gets there. The rays start
    at the predicted closest-approach position too (2 s at 2 m/s), so the step towards it
    is refused there, not only where the vehicle is now."""
    f = field(Circle((4.0, -5.5), 3.0))
    step, _, _ = _step(f, (0.0, 0.0), (2.0, 0.0), (0.0, -GAP), tc=2.0)
    assert step[0, 1] > 0.0                                      # the open side
    step, _, _ = _step(f, (0.0, 0.0), (2.0, 0.0), (0.0, -GAP), tc=0.0)
    assert step[0, 1] == -GAP                                    # at the CA now: free there


def test_unblocked_sidestep_keeps_its_bytes() -> None:
    sv = (0.123456789, -1.2345678)
    step, blocked, label = _step(field(ISLAND), (0.0, 10.0), (2.0, 0.0), sv)
    assert step[0].tobytes() == np.array(sv).tobytes() and not blocked[0] and label[0] == -1


# ------------------------------------------------------------------ the evasion

#: a wall along y = 1.3 (its face 1.3 m to port of a vehicle at the origin)
WALL = Box((0.0, 3.3), (40.0, 4.0))


def _evade(f, p, v, uo_p, uo_v, evading=False, use_map=True):
    p, v = np.array([p], float), np.array([v], float)
    po = np.vstack([p, np.array(uo_p, float).reshape(-1, 2)])
    vo = np.vstack([v, np.array(uo_v, float).reshape(-1, 2)])
    near = f.near(p, np.ones(1, bool), np.full(1, 10.0)) if use_map else None
    info = np.full((1, 3), -1, np.int64)
    a = evasion_accel(p, v, np.ones(1, bool), np.full(1, DANGER), np.full(1, AMAX),
                      np.full(1, VMAX), po, vo, np.r_[RADIUS, np.full(len(po) - 1, UO_R)],
                      np.r_[0, -np.ones(len(po) - 1, int)], evading=np.array([evading]),
                      dt=DT, obstacles=None if near is None else (f, near), info=info)
    return a[0], info[0]


def _clearances(f, a, p, v, uo_p, uo_v):
    tg = np.linspace(0.01, 1.0, 100)
    cu = clearance(a[None], np.array([uo_p], float) - np.array(p), np.array([uo_v], float)
                   - np.array(v), np.array([DANGER + UO_R]), tg)[0]
    cm = obstacle_clearance(a[None], np.array(p, float), np.array(v, float), f.E,
                            np.arange(len(f.E)), DANGER, tg)[0][0]
    return cu, cm


def test_evasion_prefers_the_map_margin() -> None:
    """A UO from the north-east, aimed at a vehicle at rest 1.3 m south of a wall. Without
    the map the evasion's dodge (north-west) keeps the UO margin but takes the vehicle into
    the wall (clearance beyond its danger radius < 0: an obstacle entry); with the map it
    keeps the wall margin and still the UO margin (clearances from 100 samples over the
    horizon; 0.01 m tolerance for the evasion's own sampling)."""
    f = field(WALL)
    sc = ((0.0, 0.0), (0.0, 0.0), (2.5, 2.5), (-2.0, -2.5))
    a0, _ = _evade(f, *sc, use_map=False)
    cu0, cm0 = _clearances(f, a0, *sc)
    assert cu0 >= EVADE_MARGIN_M - 0.01 and cm0 < 0.0
    a1, info = _evade(f, *sc)
    cu1, cm1 = _clearances(f, a1, *sc)
    assert cm1 >= EVADE_MARGIN_M - 0.01 and cu1 >= EVADE_MARGIN_M - 0.01
    assert info.tolist() == [0, 1, 0]                       # not blocked; UO row 1, wall


def test_heading_into_the_map_triggers_the_evasion() -> None:
    """No object at all: a vehicle drifting towards the wall at 1.2 m/s would be inside its
    margin within the 1 s horizon; the evasion acts (away from the wall) and keeps the
    margin (0.01 m sampling tolerance). Moving along the wall it does not act."""
    f = field(WALL)
    a, info = _evade(f, (0.0, 0.0), (0.0, 1.2), np.zeros((0, 2)), np.zeros((0, 2)))
    assert not np.isnan(a).any() and a[1] < 0.0 and info[0] == 0
    _, cm = _clearances(f, a, (0.0, 0.0), (0.0, 1.2), (50.0, 50.0), (0.0, 0.0))
    assert cm >= EVADE_MARGIN_M - 0.01
    a, _ = _evade(f, (0.0, 0.0), (2.0, 0.0), np.zeros((0, 2)), np.zeros((0, 2)))
    assert np.isnan(a).all()


def test_an_evasion_along_the_map_ends_when_it_no_longer_closes_in() -> None:
    """A vehicle evading at the previous step, 0.9 m from the wall's face (inside the hold
    band, danger 0.8 + 0.05 + 0.10 m) and moving along it: the map does not come closer by
    itself, so the evasion ends (an object would hold it; a bank held it for ever). Drifting
    towards the face at 0.1 m/s it holds."""
    f = field(WALL)
    a, _ = _evade(f, (0.0, 0.4), (2.0, 0.0), np.zeros((0, 2)), np.zeros((0, 2)), evading=True)
    assert np.isnan(a).all()
    a, _ = _evade(f, (0.0, 0.4), (2.0, 0.1), np.zeros((0, 2)), np.zeros((0, 2)), evading=True)
    assert not np.isnan(a).any() and a[1] < 0.0


def test_when_nothing_keeps_both_clear_the_map_is_kept_and_reported() -> None:
    """A 2.6 m corridor (walls 1.3 m either side), a UO head-on 0.2 m off the centre line at
    3 m/s closing 5 m/s: no acceleration keeps both margins. The evasion keeps out of the
    walls' danger area (clearance >= 0) and says it is blocked (info[0] = 1), naming the
    UO (row 1) and a wall."""
    f = field(WALL, Box((0.0, -3.3), (40.0, 4.0)))
    sc = ((0.0, 0.0), (2.0, 0.0), (4.0, 0.2), (-3.0, 0.0))
    a, info = _evade(f, *sc)
    cu, cm = _clearances(f, a, *sc)
    assert cm >= 0.0 and cu < EVADE_MARGIN_M
    assert info[0] == 1 and info[1] == 1 and f.label[info[2]] in (0, 1)


# ------------------------------------------------------------------ the stage on a map


def _path(dv: np.ndarray) -> np.ndarray:
    """(31, 2) a squeeze's own displacement over the 3 s horizon reaching dv [m/s] at
    SQUEEZE_ACCEL from the formation velocity (resolve_squeezes' model)."""
    from executor.level2.predictive import SQUEEZE_ACCEL

    tg = np.linspace(0.0, 3.0, 31)
    tau = max(float(np.hypot(*dv)) / SQUEEZE_ACCEL, 1e-9)
    frac = np.where(tg >= tau, tg - 0.5 * tau, 0.5 * tg * tg / tau)
    return dv[None, :] * frac[:, None]


def test_squeeze_keeps_off_the_wall() -> None:
    """Two UOs from ahead, one either side of the route, cancel a vehicle's side-steps: the
    squeeze (executor/level2/stage.py resolve_squeezes) samples one velocity change. Without the
    map it takes the vehicle 1.6 m to starboard within its 3 s horizon; with a wall whose
    face is 1.6 m to starboard, the chosen change keeps its path (relative to the
    formation's motion) outside the wall's margin, 0.9 m from the face, and nothing is
    reported blocked."""
    from executor.level2.predictive import resolve_squeezes
    from executor.level2.reactions import PredictiveParams, fleet_reactions

    p, v = np.array([[0.0, 0.0]]), np.array([[2.058, 0.0]])
    po = np.vstack([p, [[8.88, 0.79], [9.81, -1.15]]])
    vo = np.vstack([v, [[-0.92, -0.2], [-0.66, 0.19]]])
    r = fleet_reactions(p, 1.5, po, np.array([True, False, False]), None, mode="predictive",
                        v_objects_est=vo, v_vehicles=v, params=PredictiveParams(margin=0.25))
    assert len(r) == 2
    f = field(Box((0.0, -3.6), (60.0, 4.0)))               # face at y = -1.6
    near = f.near(p, np.ones(1, bool), np.full(1, 30.0))
    kw = dict(params=PredictiveParams(), v_ref=v)
    base = resolve_squeezes(r, p, v, po, vo, np.ones(2, bool), np.array([1.5]), **kw)
    blocked: list = []
    on = resolve_squeezes(r, p, v, po, vo, np.ones(2, bool), np.array([1.5]),
                          obstacles=(f, near, np.array([DANGER])), blocked=blocked, **kw)
    assert base is not r and on is not r                    # both resolved a squeeze
    assert _path(base.target_v[0] - v[0])[:, 1].min() < -1.6 + R_MAP - 0.5
    assert _path(on.target_v[0] - v[0])[:, 1].min() >= -1.6 + R_MAP - 1e-9
    assert blocked == []


# ------------------------------------------------------------------ no map, no change

#: sha256 (first 16 hex digits) of evasion_accel's output on the random scenes of
#: test_evasion.py's bit-identity test, computed with the evasion before the map was part of
#: it (this machine: x86-64, numba without fastmath; the bytes are platform-exact)
EVASION_BEFORE = ("7e0b28b555823de2", "81a3a8ce2983313e", "8b76d9bf0eb1de7a",
                  "eb58c3cdd4add38d", "255365b1bc105424", "7113218ec05fffee")
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("where", ["none", "far"])
def test_evasion_without_the_map_in_reach_is_unchanged(seed: int, where: str) -> None:
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(6), np.arange(6)), -1).reshape(-1, 2) * 3.0
    p = g + rng.normal(0.0, 0.4, g.shape)
    n = len(p)
    v = rng.normal(0.0, 1.0, (n, 2))
    m = 12
    uo = rng.uniform(-2.0, 17.0, (m, 2))
    uv = rng.normal(0.0, 4.0, (m, 2))
    p_obj, v_obj = np.vstack([p, uo]), np.vstack([v, uv])
    args = (p, v, rng.random(n) < 0.9, np.full(n, DANGER), np.full(n, AMAX), np.full(n, VMAX),
            p_obj, v_obj, np.full(n + m, 0.5), np.r_[np.arange(n), -np.ones(m, int)])
    kw = dict(evading=rng.random(n) < 0.3, dt=DT, a_now=rng.normal(0.0, 2.0, (n, 2)))
    if where == "far":
        # an island 12 m off the grid: within the near-query's reach of some vehicles, but
        # no candidate can come within its margin
        f = field(Circle((7.5, -16.0), 3.0))
        near = f.near(p, args[2], np.full(n, 20.0))
        assert near is not None
        kw["obstacles"] = (f, near)
    assert h(evasion_accel(*args, **kw)) == EVASION_BEFORE[seed]


@pytest.mark.parametrize("stem", ["uo_head_on", "six_uos", "scale_20v_10uo"])
def test_level2_on_open_water_is_unchanged(stem: str, tmp_path) -> None:
    """Scenario missions on open water through the production runtime (tests/harness.py):
    the map bounds are 20+ m away, so the map costs nothing and changes no byte of the
    outputs against the same policy without the map."""
    from executor.level2.predictive import PredictivePolicy
    from formats.mission import load_mission
    from tests.harness import fly

    def blind(ctx):
        pol = PredictivePolicy(ctx)
        pol.obstacle_field = None
        return pol

    m = load_mission(Path(__file__).resolve().parents[2] / "missions" / "scenarios" / f"{stem}.yaml")
    fly(m, t_end=40.0, out=tmp_path / "map")
    fly(m, t_end=40.0, out=tmp_path / "blind", policy=blind)
    for name in ("trajectory.csv", "events.jsonl"):
        assert (tmp_path / "map" / name).read_bytes() == (tmp_path / "blind" / name).read_bytes()
