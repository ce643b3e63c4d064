"""The predictive policy's per-step prelude (executor/level2/kernels.py ``policy_prelude``:
the cooperative objects, whether the map must be searched, the quiet-step test) and the
evasion's cheap trigger (``evasion_any_threat``) against the numpy definitions of
tests/level2/reference_reactions.py and tests/level2/reference_kernels.py, or the full trigger, on
random scenes: flags exactly, every outcome seen."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import tests.level2.reference_kernels as ref
import tests.level2.reference_reactions as avref
from executor.level2 import kernels, obstacle_kernels
from tests.level2 import records

ROOT = Path(__file__).resolve().parents[2]


def test_map_reach_and_bounds_test_match_the_reference() -> None:
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(300):
        n = int(rng.integers(1, 12))
        v = rng.normal(0, 1.5, (n, 2))
        danger, gap, amax = rng.uniform(0.3, 1.0, n), rng.uniform(1.0, 2.5, n), rng.uniform(0.5, 3, n)
        reach = kernels._map_reach(v, danger, gap, amax, 0.3, 2.0, 3.0, 1.0, 0.1, 0.1)
        np.testing.assert_allclose(reach, ref.map_reach(v, danger, gap, amax, 0.3, 2.0, 3.0,
                                                        1.0, 0.1, 0.1),
                                   rtol=ref.RTOL, atol=ref.ATOL)
        p = rng.uniform(-30, 30, (n, 2))
        act = rng.random(n) < 0.8
        act[0] = True
        b = (-float(rng.uniform(20, 60)), -float(rng.uniform(20, 60)),
             float(rng.uniform(20, 60)), float(rng.uniform(20, 60)))
        got = obstacle_kernels.inside_bounds(p, act, reach, *b)
        assert got == ref.inside_bounds(p, act, reach, *b)
        seen.add(got)
    assert seen == {True, False}


def test_policy_prelude_matches_the_reference() -> None:
    rng = np.random.default_rng(17)
    seen, kinds, maps = set(), set(), set()
    for trial in range(400):
        n, m = int(rng.integers(1, 10)), int(rng.integers(0, 10))
        spread = float(rng.choice([5.0, 30.0, 150.0]))
        p = rng.uniform(0, spread, (n, 2))
        v = rng.normal(0, 1.0, (n, 2))
        v_ref = rng.normal(0, 1.0, (n, 2)) if trial % 3 else np.zeros((0, 2))
        po, vo = rng.uniform(-10, spread + 10, (m, 2)), rng.normal(0, 1.5, (m, 2))
        ov = np.where(rng.random(m) < 0.4, rng.integers(0, n, m), -1).astype(np.int64)
        coupled = np.where((ov >= 0) & (rng.random(m) < 0.8), ov, -1).astype(np.int64)
        ctrl = rng.random(n) < 0.85
        orad = rng.uniform(0.3, 0.7, m)
        alert, cap = rng.uniform(1.0, 2.0, n), rng.uniform(10.0, 30.0, n)
        danger, amax = rng.uniform(0.5, 1.0, n), rng.uniform(1.0, 4.0, n)
        gap = alert * 1.25
        map_kind = int(rng.integers(0, 3))
        bounds = np.array([-20.0, -20.0, spread + float(rng.uniform(0, 40)), spread + 20.0])
        E = _elements(rng, map_kind, bounds, spread)
        check, paper, evasion = bool(rng.random() < 0.8), bool(rng.random() < 0.8), True
        # moving, stopped deviation, evasion H, margin, hold, map trigger
        consts = (0.2, 0.5, 1.0, 0.1, 0.1, 0.05)
        was = rng.random(n) < 0.2
        veh = records.vehicles(alert, cap, danger, amax, gap)
        c = records.config(paper_rule=paper, dodging_mps=0.5, map_kind=map_kind, bounds=bounds,
                           sidestep_margin=0.3, squeeze_speed=2.0, coop_radius=1.0,
                           horizon_s=3.0, hold_factor=1.25, quiet_eps=1e-6, evasion=evasion,
                           moving_speed=consts[0], stopped_deviation=consts[1],
                           evade_horizon=consts[2], evade_margin=consts[3],
                           evade_hold=consts[4], evade_map_trigger=consts[5])
        coop, cpl, search, quiet, threat, near = kernels._policy_prelude(
            p, v, v_ref, po, vo, ov, orad, coupled, ctrl, check, was, veh, c, E)
        wc, wcpl = avref.cooperative(coupled, ov, v, v_ref if len(v_ref) else None, paper, 0.5)
        assert np.array_equal(coop, wc) and np.array_equal(cpl, wcpl), trial
        reach = ref.map_reach(v, danger, gap, amax, 0.3, 2.0, 3.0, 1.0, 0.1, 0.1)
        want_search = (bool(ctrl.any()) and map_kind > 0
                       and len(ref.near_elements(p, ctrl, reach, E)[1]) > 0)
        assert search == want_search, trial
        if want_search:                           # the near elements, as the reference finds them
            w_near = ref.near_elements(p, ctrl, reach, E)
            np.testing.assert_array_equal(near[0], w_near[0])
            np.testing.assert_array_equal(near[1], w_near[1])
            np.testing.assert_allclose(near[2], w_near[2], rtol=ref.RTOL, atol=ref.ATOL)
        else:
            assert len(near[1]) == 0 and len(near[0]) == n + 1, trial
        if map_kind == 1 and ctrl.any() and ref.inside_bounds(p, ctrl, reach, *bounds):
            assert not search, trial             # the bounding-box test decides alone
        kinds.add((map_kind, search))
        want_quiet = False
        if check:
            vv = avref.prediction_velocity(v, v_ref, 0.2, 0.5) if len(v_ref) else v
            want_quiet = (not ctrl.any() or m == 0 or avref.quiet(
                p, v, vv, po, ov, vo, orad, wc, ctrl, alert, 1.0, cap, danger, amax, 3.0, 1.25,
                1e-6, evasion, 1.0, 0.1, 0.1))
        assert quiet == want_quiet, trial
        want_threat = (not want_quiet and bool(ctrl.any()) and kernels._evasion_any_threat(
            p, v, ctrl, danger, amax, po, vo, orad, ov, cap, was, 1.0, 0.1, 0.1,
            kernels.BRUTE_MAX_PAIRS))
        if want_search and not want_threat:
            starts, elem, _ = ref.near_elements(p, ctrl, reach, E)
            map_threat = ref.obstacle_threats(p, v, starts, elem, E, danger, was, 1.0, 0.05,
                                              0.15)[1]
            want_threat = bool((map_threat & ctrl).any())
            maps.add((want_quiet, want_threat))
        assert threat == want_threat, trial
        seen.add((search, quiet, threat))
    assert seen >= {(False, False, False), (False, True, False), (True, False, False),
                    (True, True, False), (False, False, True)}
    # a map with obstacles far from every vehicle leaves the step without the map
    assert kinds == {(0, False), (1, False), (1, True), (2, False), (2, True)}
    # with the map near: quiet or not, threatened by the map or not
    assert maps == {(False, False), (False, True), (True, False), (True, True)}


def _elements(rng: np.random.Generator, map_kind: int, bounds: np.ndarray,
              spread: float) -> np.ndarray:
    """An element table (executor/level2/obstacles.py): none (kind 0), the four bound
    half-planes (1), or 1-4 islands of 1-6 m and the bounds (2)."""
    if map_kind == 0:
        return np.zeros((0, 6))
    x0, y0, x1, y1 = bounds.tolist()
    rows = [(2.0, 1.0, 0.0, x0, 0.0, 0.0), (2.0, 0.0, 1.0, y0, 0.0, 0.0),
            (2.0, -1.0, 0.0, -x1, 0.0, 0.0), (2.0, 0.0, -1.0, -y1, 0.0, 0.0)]
    if map_kind == 2:
        for _ in range(int(rng.integers(1, 5))):
            c = rng.uniform(-60.0, spread + 60.0, 2)
            rows.insert(0, (0.0, float(c[0]), float(c[1]), float(rng.uniform(1.0, 6.0)), 0.0, 0.0))
    return np.array(rows, float)


def test_evasion_any_threat_answers_what_evasion_threats_finds() -> None:
    # the cheap question and the full trigger agree on random scenes, both outcomes seen
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(400):
        n, m = int(rng.integers(1, 8)), int(rng.integers(0, 8))
        spread = float(rng.choice([4.0, 20.0, 80.0]))
        p, v = rng.uniform(0, spread, (n, 2)), rng.normal(0, 1.0, (n, 2))
        po, vo = rng.uniform(-5, spread + 5, (m, 2)), rng.normal(0, 1.5, (m, 2))
        ov = np.where(rng.random(m) < 0.3, rng.integers(0, n, m), -1).astype(np.int64)
        ctrl = rng.random(n) < 0.85
        ctrl[0] = True
        danger, amax, orad = rng.uniform(0.5, 1.0, n), rng.uniform(1.0, 4.0, n), rng.uniform(0.3, 0.7, m)
        cap, was = rng.uniform(10.0, 30.0, n), rng.random(n) < 0.2
        consts = (1.0, 0.1, 0.1, kernels.BRUTE_MAX_PAIRS)
        got = kernels._evasion_any_threat(p, v, ctrl, danger, amax, po, vo, orad, ov, cap, was,
                                         *consts)
        full = kernels.evasion_threats(p, v, ctrl, danger, amax, po, vo, orad, ov, cap, was,
                                       np.zeros(n, bool), *consts)
        assert got == (len(full[2]) > 0)
        seen.add(got)
    assert seen == {True, False}


def _squeeze_scene(rng: np.random.Generator):
    """Random reactions of 4 vehicles to 6 objects passing them, predictive or not, the
    object rows sorted per vehicle (as the policy gives them)."""
    from executor.level2.reactions import Reactions

    n, m = 4, 6
    p = rng.uniform(-5, 5, (n, 2))
    v = rng.normal(0, 1, (n, 2))
    po = rng.uniform(-8, 8, (m, 2))
    vo = rng.normal(0, 1.5, (m, 2))
    pairs = sorted({(int(a), int(b)) for a, b in zip(rng.integers(0, n, 14),
                                                      rng.integers(0, m, 14))})
    i = np.array([a for a, _ in pairs], np.int64)
    j = np.array([b for _, b in pairs], np.int64)
    k = len(i)
    target = po[j]
    disp = rng.normal(0, 1.5, (k, 2))
    r = Reactions(i, j, target, disp, rng.uniform(0.2, 30, k), np.ones(k, bool),
                  rng.normal(0, 1, (k, 2)), np.ones(k), np.zeros(k, bool), np.ones(k),
                  np.ones(k))
    return r, p, v, po, vo, rng.random(k) < 0.8


def test_squeeze_points_match_the_reference() -> None:
    """``kernels.squeeze_points`` (through ``predictive.resolve_squeezes``) against the numpy
    definition of tests/level2/reference_kernels.py on random scenes, with and without held
    squeezes and the map: the same vehicles squeezed and held, the same candidates chosen,
    the same blocked reports; displacements and velocities at RTOL."""
    from executor.level2.obstacles import ObstacleField
    from executor.level2.predictive import resolve_squeezes
    from executor.level2.reactions import PredictiveParams
    from formats.maps import load_map

    fld = ObstacleField.from_map(load_map(ROOT / "maps" / "harbour.yaml"))
    params = PredictiveParams()
    alert = np.full(4, 1.5)
    rng = np.random.default_rng(7)
    squeezed = blocked_seen = 0
    for trial in range(300):
        r, p, v, po, vo, pred = _squeeze_scene(rng)
        v_ref = v + rng.normal(0, 0.3, v.shape) if trial % 2 else None
        held = {int(a): rng.normal(0, 1, 2) for a in rng.integers(0, 4, trial % 3)}
        obst = None
        if trial % 4 == 3:
            shift = np.asarray(fld.bounds[:2], float) + 2.0
            p, po = p - p.min(axis=0) + shift, po - p.min(axis=0) + shift
            near = fld.near(p, np.ones(4, bool), np.full(4, 12.0))
            obst = None if near is None else (fld, near, np.full(4, 0.8))
        hk, hr = dict(held), {a: u.copy() for a, u in held.items()}
        bk: list = []
        br: list = []
        got = resolve_squeezes(r, p, v, po, vo, pred, alert, params, held=hk, v_ref=v_ref,
                               obstacles=obst, blocked=bk)
        want = ref.resolve_squeezes(r, p, v, po, vo, pred, alert, params, held=hr, v_ref=v_ref,
                                    obstacles=obst, blocked=br)
        assert (got is r) == (want is r), trial
        np.testing.assert_allclose(got.disp, want.disp, rtol=ref.RTOL, atol=ref.ATOL)
        np.testing.assert_allclose(got.target_v, want.target_v, rtol=ref.RTOL, atol=ref.ATOL)
        assert sorted(hk) == sorted(hr), trial
        for a in hk:
            np.testing.assert_allclose(hk[a], hr[a], rtol=ref.RTOL, atol=ref.ATOL)
        assert bk == br, trial
        squeezed += got is not r
        blocked_seen += bool(bk)
    assert squeezed >= 30 and blocked_seen >= 1  # 64 and 5 with seed 7: rule and map exercised


def test_members_alone_matches_the_distance_matrix() -> None:
    """``kernels._members_alone`` (the stage's comm-range discards) against the nearest other
    member of the full distance matrix, on random fleets and member subsets, on the true
    positions and on what each member heard of the others (exact)."""
    rng = np.random.default_rng(3)
    for trial in range(200):
        n = int(rng.integers(2, 60))
        p = rng.uniform(0, 40 if trial % 2 else 120, (n, 2))
        reach = rng.uniform(3, 20, n)
        rows = np.flatnonzero(rng.random(n) < 0.8).astype(np.int64)
        if len(rows) < 2:
            continue
        pm = p[rows]
        d = np.linalg.norm(pm[:, None, :] - pm[None, :, :], axis=-1)
        np.fill_diagonal(d, np.inf)
        want = d.min(axis=1) > reach[rows]
        none = np.zeros((0, 0, 4))
        np.testing.assert_array_equal(kernels._members_alone(p, none, rows, reach), want)
        # what each member heard of the others: its own position against the estimates
        heard = np.zeros((n, n, 4))
        heard[..., 0:2] = p[None, :, :] + rng.normal(0.0, 8.0, (n, n, 2))
        dh = np.linalg.norm(p[rows][:, None, :] - heard[rows][:, rows, 0:2], axis=-1)
        np.fill_diagonal(dh, np.inf)
        np.testing.assert_array_equal(kernels._members_alone(p, heard, rows, reach),
                                      dh.min(axis=1) > reach[rows])
