"""The compiled 2-D kernels of executor/level2/kernels.py (the pair search, the paper rule,
the predictive extension, the alpha-beta filter, the reaction events) against the plain
numpy definitions of tests/level2/reference_reactions.py on random scenes, on both paths of the
pair search (every pair / grids). Values within reference_reactions.RTOL / ATOL (the same formulas
in another operation order); pairs, flags and their order exactly. Runs repeat bytes."""

from __future__ import annotations

import numpy as np
import pytest

import tests.level2.reference_reactions as ref
from executor.level2 import kernels
from executor.level2.estimation import AlphaBetaEstimator
from executor.level2.reactions import _FIELDS, PredictiveParams, fleet_reactions
from tests.level2 import records


def _scene(rng: np.random.Generator, n: int, n_uo: int, spread: float):
    pv = rng.uniform(0, spread, (n, 2))
    if n > 3:
        pv[1] = pv[0]                                   # coincident vehicles
        pv[2] = pv[0] + [0.7, 0.0]
    po = np.vstack([pv, rng.uniform(-2, spread + 2, (n_uo, 2))])
    vv = rng.normal(0, 1.0, (n, 2)) * (rng.random((n, 1)) < 0.7)
    vo = np.vstack([vv, rng.normal(0, 1.5, (n_uo, 2))])
    if n_uo > 1:
        # an exact head-on pair (miss 0) and a UO at rest on a vehicle
        po[n] = pv[0] + [5.0, 0.0]
        vo[n] = [-2.0, 0.0]
        vv[0] = [1.0, 0.0]
        vo[0] = vv[0]
        po[n + 1] = pv[3 % n]
        vo[n + 1] = vv[3 % n]
    isv = np.r_[np.ones(n, bool), np.zeros(n_uo, bool)]
    return pv, vv, po, vo, isv


def _existing(edges, n: int, i: np.ndarray, jv: np.ndarray) -> np.ndarray:
    """Does vehicle i already react to vehicle jv (-1: a UO, never)? From (E, 2) (src,
    dst) pairs or an (N, N) matrix W[i, j] > 0."""
    e = np.asarray(edges)
    if e.ndim == 2 and e.shape == (n, n):
        have = {(int(a), int(b)) for a, b in zip(*np.nonzero(e > 0))}
    else:
        have = {(int(d), int(s)) for s, d in e.reshape(-1, 2)}
    return np.array([(int(a), int(b)) in have for a, b in zip(i, jv)], bool)


def _assert_close(out, want: dict, edges, n: int, ov: np.ndarray) -> None:
    """fleet_reactions' output against a reference dict: the same pairs in the same order,
    flags exactly, values within RTOL / ATOL."""
    np.testing.assert_array_equal(out.i, want["i"])
    np.testing.assert_array_equal(out.j, want["j"])
    for f in ("target", "disp", "dist", "w", "target_v", "t_ca", "miss"):
        if f in want:
            np.testing.assert_allclose(getattr(out, f), want[f], rtol=ref.RTOL, atol=ref.ATOL,
                                       err_msg=f)
    if "inside" in want:
        np.testing.assert_array_equal(out.inside, want["inside"])
    if edges is not None:
        np.testing.assert_array_equal(out.added, ~_existing(edges, n, out.i, ov[out.j]))


def _reference(mode: str, pv, vv, po, vo, ov, ra, kw) -> dict:
    n = len(pv)
    act, cap = kw.get("active"), kw.get("sensing_range")
    cap = None if cap is None else np.full(n, cap)
    if mode == "paper":
        return ref.paper_reactions(pv, ra, po, ov, act, cap)
    p = kw.get("params", PredictiveParams())
    return ref.predictive_reactions(pv, vv, po, vo, ov, ra, p, p.horizon_s, act, cap)


@pytest.mark.parametrize("seed", range(30))
@pytest.mark.parametrize("mode", ["paper", "predictive"])
def test_reactions_match_the_reference(seed: int, mode: str) -> None:
    rng = np.random.default_rng(seed)
    # sizes across both paths of the pair search (every pair below BRUTE_MAX_PAIRS, grids
    # above)
    n = int(rng.choice([1, 3, 8, 40, 90, 150, 400]))
    n_uo = int(rng.integers(0, max(2, n // 3)))
    pv, vv, po, vo, isv = _scene(rng, n, n_uo, float(rng.uniform(3, 4 * np.sqrt(n) + 4)))
    ra = np.full(n, rng.uniform(1.0, 2.0)) if seed % 2 else rng.uniform(1.0, 2.0, n)
    kw: dict = {"mode": mode, "v_objects_est": vo, "v_vehicles": vv}
    if seed % 3 == 0:
        kw["active"] = rng.random(n) < 0.8
    if seed % 4 == 1:
        kw["sensing_range"] = float(rng.uniform(2.0, 8.0))
    if seed % 5 == 2:
        kw["params"] = PredictiveParams(retreat=1.5)
    if seed % 2:
        d = np.linalg.norm(pv[:, None] - pv[None], axis=-1)
        edges = np.argwhere((d > 0) & (d < 4.0))[:, ::-1].copy()
    else:
        edges = np.where(rng.random((n, n)) < 0.2, 1.0, 0.0)
        np.fill_diagonal(edges, 0.0)
    ra_arg = float(ra[0]) if seed % 2 else ra
    out = fleet_reactions(pv, ra_arg, po, isv, edges, **kw)
    ov = np.where(isv, np.arange(len(po)), -1)
    _assert_close(out, _reference(mode, pv, vv, po, vo, ov, ra, kw), edges, n, ov)
    again = fleet_reactions(pv, ra_arg, po, isv, edges, **kw)        # run to run: same bytes
    assert all(getattr(out, f).tobytes() == getattr(again, f).tobytes() for f in _FIELDS)


def test_subset_objects_and_static_fleet() -> None:
    # the runtime's layout for the predictive call: a subset of objects (UOs and
    # uncooperative vehicles) with an explicit object -> vehicle index; everyone at rest
    rng = np.random.default_rng(7)
    pv = rng.uniform(0, 30, (60, 2))
    po = np.vstack([pv[[4, 9]], rng.uniform(0, 30, (15, 2))])
    ov = np.r_[4, 9, -np.ones(15, int)]
    isv = ov >= 0
    vo = np.zeros_like(po)
    vo[2:] = rng.normal(0, 1.5, (15, 2))
    ra = np.full(60, 1.5)
    for mode in ("paper", "predictive"):
        out = fleet_reactions(pv, 1.5, po, isv, None, mode=mode, object_vehicle_index=ov,
                              v_objects_est=vo)
        _assert_close(out, _reference(mode, pv, np.zeros_like(pv), po, vo, ov, ra, {}),
                      None, 60, ov)
        assert len(out) > 0 and not np.any(ov[out.j] == out.i)


def test_grid_far_outlier() -> None:
    # one object 10 km away: the grid coarsens (cell count bounded), pairs unchanged
    rng = np.random.default_rng(3)
    pv = rng.uniform(0, 60, (200, 2))
    po = np.vstack([pv, rng.uniform(0, 60, (40, 2)), [[1e4, -1e4]]])
    isv = np.r_[np.ones(200, bool), np.zeros(41, bool)]
    vo = np.zeros_like(po)
    vo[200:] = 1.5
    out = fleet_reactions(pv, 1.5, po, isv, None, mode="predictive", v_objects_est=vo)
    ov = np.where(isv, np.arange(len(po)), -1)
    _assert_close(out, _reference("predictive", pv, np.zeros_like(pv), po, vo, ov,
                                  np.full(200, 1.5), {}), None, 200, ov)
    assert len(out) > 0


@pytest.mark.parametrize("seed", range(12))
def test_pair_search_both_paths_match_the_reference(seed: int) -> None:
    """candidate_pairs forced onto every pair (threshold above N x M) and onto the grids
    (threshold 0), with per-vehicle and per-object reaches, a cap, inactive vehicles and
    objects that are vehicles: the reference's pairs exactly, distances within RTOL."""
    rng = np.random.default_rng(40 + seed)
    n, m_uo = int(rng.integers(1, 120)), int(rng.integers(0, 60))
    spread = float(rng.uniform(5.0, 60.0))
    pv = rng.uniform(0, spread, (n, 2))
    po = np.vstack([pv, rng.uniform(-3, spread + 3, (m_uo, 2))])
    ov = np.r_[np.arange(n), -np.ones(m_uo, int)].astype(np.int64)
    a = rng.uniform(0.5, 4.0, n)
    b = rng.uniform(0.0, 6.0, n + m_uo) * (rng.random(n + m_uo) < 0.5)
    cap = np.where(rng.random(n) < 0.3, rng.uniform(1.0, 5.0, n), np.inf)
    act = rng.random(n) < 0.85
    want = ref.pairs(pv, po, a, b, cap, act, ov)
    for threshold in (n * len(po) + 1, 0):
        got = kernels.candidate_pairs(pv, po, ov, a, b, cap, act, threshold)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        np.testing.assert_allclose(got[2], want[2], rtol=ref.RTOL, atol=ref.ATOL)


def test_alpha_beta_matches_the_reference() -> None:
    # objects appearing, disappearing, a repeated time stamp and noise: the compiled filter
    # and the per-id reference agree at every step (RTOL / ATOL), and a second estimator
    # fed the same samples returns the same bytes
    rng = np.random.default_rng(11)
    est, est2 = (AlphaBetaEstimator.for_noise(0.05, 1 / 60) for _ in range(2))
    want = ref.AlphaBeta(est.alpha, est.beta)
    ids = list(range(12))
    p = rng.uniform(0, 20, (30, 2))
    v = rng.normal(0, 1.5, (30, 2))
    t = 0.0
    for k in range(120):
        if k in (30, 31, 70):
            ids = sorted(rng.choice(30, int(rng.integers(5, 20)), replace=False).tolist())
        if k != 50:                                  # step 50 repeats the time stamp
            t += 1 / 60
        sensed = p[ids] + v[ids] * t + rng.normal(0, 0.05, (len(ids), 2))
        x, vx = est.update(t, ids, sensed)
        x2, vx2 = est2.update(t, ids, sensed)
        xr, vr = want.update(t, ids, sensed)
        np.testing.assert_allclose(x, xr, rtol=ref.RTOL, atol=ref.ATOL)
        # velocities divide position residuals by dt = 1/60: 60x the positions' rounding
        np.testing.assert_allclose(vx, vr, rtol=ref.RTOL, atol=60 * ref.ATOL)
        assert x.tobytes() == x2.tobytes() and vx.tobytes() == vx2.tobytes()


def test_prediction_velocity_matches_the_reference() -> None:
    # moving, stopped and in-between nominal velocities; a fleet-wide (2,) v_ref too
    from executor.level2.predictive import MOVING_SPEED_MPS, STOPPED_DEVIATION_MPS, prediction_velocity

    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(1, 40))
        v = rng.normal(0, 2.0, (n, 2))
        vr = rng.normal(0, 1.0, (n, 2)) * rng.choice([0.0, 0.1, 0.2, 1.0], (n, 1))
        for v_ref in (vr, vr[0]):
            got = prediction_velocity(v, v_ref)
            want = ref.prediction_velocity(v, v_ref, MOVING_SPEED_MPS, STOPPED_DEVIATION_MPS)
            np.testing.assert_allclose(got, want, rtol=ref.RTOL, atol=ref.ATOL)
            assert got.tobytes() == prediction_velocity(v, v_ref).tobytes()


def test_cooperative_objects_match_the_reference() -> None:
    rng = np.random.default_rng(4)
    for _ in range(300):
        n, m = int(rng.integers(1, 10)), int(rng.integers(0, 14))
        vehicle = np.where(rng.random(m) < 0.6, rng.integers(0, n, m), -1).astype(np.int64)
        coupled = np.where((vehicle >= 0) & (rng.random(m) < 0.8), vehicle, -1).astype(np.int64)
        v, v_ref = rng.normal(0, 1.0, (n, 2)), rng.normal(0, 1.0, (n, 2))
        for paper in (True, False):
            for vr in (v_ref, None):
                got = kernels._cooperative(coupled, vehicle, v,
                                          np.zeros((0, 2)) if vr is None else vr, paper, 0.5)
                want = ref.cooperative(coupled, vehicle, v, vr, paper, 0.5)
                assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_quiet_step_matches_the_reference() -> None:
    # scenes from empty of threats to crowded: the compiled quiet test agrees with the three
    # numpy pair searches, and both outcomes occur
    rng = np.random.default_rng(9)
    seen = set()
    for _ in range(400):
        n, m = int(rng.integers(1, 12)), int(rng.integers(1, 12))
        spread = float(rng.choice([5.0, 30.0, 200.0]))
        p = rng.uniform(0, spread, (n, 2))
        v, vv = rng.normal(0, 1.0, (n, 2)), rng.normal(0, 1.0, (n, 2))
        po, vo = rng.uniform(-10, spread + 10, (m, 2)), rng.normal(0, 1.5, (m, 2))
        ov = np.where(rng.random(m) < 0.3, rng.integers(0, n, m), -1).astype(np.int64)
        coop = (ov >= 0) & (rng.random(m) < 0.7)
        ctrl = rng.random(n) < 0.85
        ctrl[0] = True
        args = (p, v, vv, po, ov, vo, rng.uniform(0.3, 0.7, m), coop, ctrl,
                rng.uniform(1.0, 2.0, n), 1.0, rng.uniform(10.0, 30.0, n),
                rng.uniform(0.5, 1.0, n), rng.uniform(1.0, 4.0, n), 3.0, 1.3, 1e-6,
                bool(rng.random() < 0.8), 1.0, 0.1, 0.1)
        got = kernels._quiet_step(*args)
        assert got == ref.quiet(*args)
        seen.add(got)
    assert seen == {True, False}


class _SetTracker:
    """The straightforward reference: events from Python sets of (vehicle id, object id)."""

    def __init__(self) -> None:
        self.inside: set = set()
        self.edges: set = set()

    def update(self, t, r, ids, oids):
        inside = {(ids[a], oids[b]) for a, b, f in zip(r.i, r.j, r.inside) if f}
        edges = {(ids[a], oids[b]) for a, b, f in zip(r.i, r.j, r.added) if f}
        ev = [{"t": t, "type": "alert_enter", "vehicle": v, "object": o}
              for v, o in sorted(inside - self.inside, key=repr)]
        for v, o in sorted(edges - self.edges, key=repr):
            e = {"t": t, "type": "topology_add", "edge": f"{o}->{v}", "vehicle": v, "object": o}
            if (v, o) not in inside:
                e["predicted"] = True
            ev.append(e)
        ev += [{"t": t, "type": "topology_remove", "edge": f"{o}->{v}", "vehicle": v,
                "object": o} for v, o in sorted(self.edges - edges, key=repr)]
        ev += [{"t": t, "type": "alert_exit", "vehicle": v, "object": o}
               for v, o in sorted(self.inside - inside, key=repr)]
        self.inside, self.edges = inside, edges
        return ev


@pytest.mark.parametrize("seed", range(40))
def test_reaction_tracker_equals_set_reference(seed: int) -> None:
    # random reaction sequences, repeated steps, unsorted and duplicate-free pairs, id lists
    # that change (vehicles discarded, UOs appearing): the same events in the same order
    from executor.level2.events import ReactionTracker
    from executor.level2.reactions import Reactions

    rng = np.random.default_rng(500 + seed)
    tr, want = ReactionTracker(), _SetTracker()
    ids = list(range(100, 106))
    oids = ids + [900, 901, 902]
    pairs: list = []
    ins = add = np.zeros(0, bool)
    for step in range(40):
        changed = rng.random() < 0.1
        if changed:
            ids = sorted(rng.choice(range(100, 108), int(rng.integers(3, 7)),
                                    replace=False).tolist())
            oids = ids + [900 + k for k in range(int(rng.integers(1, 5)))]
        if changed or step == 0 or rng.random() < 0.6:
            pairs = list({(int(rng.integers(len(ids))), int(rng.integers(len(oids))))
                          for _ in range(int(rng.integers(0, 9)))})
            if rng.random() < 0.5:
                pairs.sort()
            ins, add = rng.random(len(pairs)) < 0.5, rng.random(len(pairs)) < 0.5
        k = len(pairs)
        z = np.zeros((k, 2))
        r = Reactions(np.array([p[0] for p in pairs], np.intp),
                      np.array([p[1] for p in pairs], np.intp), z, z.copy(), np.ones(k),
                      add, z.copy(), np.ones(k), ins, np.zeros(k), np.ones(k))
        t = step * 0.1
        assert tr.update(t, r, ids, oids) == want.update(t, r, ids, oids)
        assert tr.active_edges() == frozenset(want.edges)


def test_non_finite_inputs_leave_only_those_pairs_out() -> None:
    # a NaN / inf sensed position or velocity (grid-sized problem): the kernels leave those
    # pairs out and return what the reference gives with those objects far away (the
    # runtime never senses non-finite positions)
    rng = np.random.default_rng(21)
    n, n_uo = 50, 40
    pv, vv, po, vo, isv = _scene(rng, n, n_uo, 25.0)
    far_pv, far_po, far_vo = pv.copy(), po.copy(), vo.copy()
    bad = [n + 5, n + 6, n + 7, 7]
    po[n + 5] = [np.nan, 3.0]
    po[n + 6] = [np.inf, 1.0]
    vo[n + 7] = [np.nan, 0.0]
    pv[7] = [np.nan, np.nan]
    po[7] = pv[7]
    for q, b in enumerate(bad):
        far_po[b] = [1e6 + 1e3 * q, -1e6]
        far_vo[b] = 0.0
    far_pv[7] = far_po[7]
    ov = np.where(isv, np.arange(len(po)), -1)
    ra = np.full(n, 1.5)
    for mode in ("paper", "predictive"):
        out = fleet_reactions(pv, 1.5, po, isv, None, mode=mode, v_objects_est=vo,
                              v_vehicles=vv)
        want = _reference(mode, far_pv, vv, far_po, far_vo, ov, ra, {})
        _assert_close(out, want, None, n, ov)
        assert len(out) > 0 and 7 not in out.i.tolist()
        assert not set(out.j.tolist()) & set(bad)


def test_policy_reactions_match_the_reference() -> None:
    # the predictive policy's fused step: cooperative members by the paper rule, the rest
    # predicted with hysteresis, one order, the formation edges, the damped gap velocity,
    # the squeeze flag and the next step's keys; then its feed-forward
    from executor.level2.reactions import PAIR_ID_SPAN

    rng = np.random.default_rng(21)
    hold = PredictiveParams(margin=0.25)
    seen = set()
    for trial in range(300):
        n = int(rng.choice([1, 3, 6, 20, 90]))
        n_uo = int(rng.integers(0, 8))
        pv, vv, po, vo, _ = _scene(rng, n, n_uo, float(rng.uniform(3, 4 * np.sqrt(n) + 4)))
        m = len(po)
        v = vv + rng.normal(0, 0.3, (n, 2))
        v_ref = rng.normal(0, 1.0, (n, 2)) if trial % 3 else np.zeros((0, 2))
        ov = np.r_[np.arange(n), -np.ones(n_uo, np.int64)].astype(np.int64)
        oid = np.r_[np.arange(n) * 3 + 1, 1000 + np.arange(n_uo)].astype(np.int64)
        coop = (ov >= 0) & (rng.random(m) < 0.6)
        coupled = np.where(coop, ov, -1).astype(np.int64)
        ra = rng.uniform(1.0, 2.0, n)
        cap = np.full(n, float(rng.uniform(4.0, 40.0)))
        act = rng.random(n) < 0.9
        W = np.where(rng.random((n, n)) < 0.3, 1.0, 0.0)
        np.fill_diagonal(W, 0.0)
        held = np.sort(rng.integers(0, n, 6) * PAIR_ID_SPAN + rng.choice(oid, 6))
        c = records.config(coop_radius=1.5, coop_weight=4.0, horizon_s=3.0, hold_factor=1.25,
                           trigger_factor=1.15, full_depth=hold.full_depth, w_min=hold.w_min,
                           w_span=hold.w_max - hold.w_min, retreat=0.0, dodge_mps=2.0,
                           moving_speed=0.2, stopped_deviation=0.5)
        got = kernels.policy_reactions(pv, v, v_ref, po, vo, ov, oid, coop, coupled, act, W,
                                       held, records.vehicles(ra, cap), c)
        vv = ref.prediction_velocity(v, v_ref, 0.2, 0.5) if len(v_ref) else v
        want, keys, squeeze = ref.policy_reactions(pv, v, vv, v_ref, po, vo, ov, oid, coop,
                                                   coupled, ra, cap, act, W, held, PAIR_ID_SPAN,
                                                   1.5, 4.0, hold, 0.15, 2.0)
        names = ("i", "j", "target", "disp", "w", "added", "target_v", "dist", "inside",
                 "t_ca", "miss")
        for f, g in zip(names, got[:11]):
            if f in ("i", "j", "added", "inside"):
                assert np.array_equal(g, want[f]), (trial, f)
            else:
                np.testing.assert_allclose(g, want[f], rtol=ref.RTOL, atol=ref.ATOL,
                                           err_msg=f"{trial} {f}")
        assert np.array_equal(got[11], keys) and got[12] == squeeze, trial
        seen.add((len(got[0]) > 0, bool(got[12])))
        i, j, target, disp, t_ca = got[0], got[1], got[2], got[3], got[9]
        amax = rng.uniform(0.5, 2.0, n)
        ff = kernels._feed_forward(pv, i, j, target, disp, t_ca, coupled, amax, 0.6, 0.7, 0.25)
        np.testing.assert_allclose(ff, ref.feed_forward(pv, i, j, target, disp, t_ca, coupled,
                                                        amax, 0.6, 0.7, 0.25),
                                   rtol=ref.RTOL, atol=ref.ATOL)
    assert seen == {(False, False), (True, False), (True, True)}


def test_sense_step_matches_gather_noise_and_the_filter() -> None:
    # the stage's one-call sensing over 40 steps of moving objects: positions gathered and
    # noised, member velocities broadcast, the others filtered in place; against the numpy
    # gather and the reference filter
    rng = np.random.default_rng(8)
    n, mu = 5, 4
    vrow, urow = np.array([0, 1, 3, 4]), np.array([0, 2, 3])
    ov = np.r_[vrow, -np.ones(len(urow), np.int64)].astype(np.int64)
    comms = np.r_[True, True, False, True, np.zeros(len(urow), bool)]
    sensed = np.flatnonzero(~comms).astype(np.int64)
    est = AlphaBetaEstimator(0.6, 0.25)
    want_f = ref.AlphaBeta(0.6, 0.25)
    ids = [10 + int(k) for k in sensed]
    for step in range(40):
        t = 0.02 * step
        p, v = rng.uniform(0, 20, (n, 2)), rng.normal(0, 1, (n, 2))
        uo_p = rng.uniform(0, 20, (mu, 2))
        draws = rng.normal(0, 0.05, (len(vrow) + len(urow), 2))
        if step == 0:                            # the first sample by the estimator itself
            est.update(t, ids, (np.r_[p[vrow], uo_p[urow]] + draws)[sensed])
            state = est.state_for(ids)
            assert state is not None and est.state_for(list(ids)) is None
            x, xv, tl, cnt = state
            want_f.update(t, ids, (np.r_[p[vrow], uo_p[urow]] + draws)[sensed])
            continue
        po, ve = kernels._sense_step(p, uo_p, vrow, urow, draws, v, ov, comms, sensed, x, xv, tl,
                                    cnt, t, 0.6, 0.25, True)
        want_p = np.r_[p[vrow], uo_p[urow]] + draws
        assert np.array_equal(po, want_p)
        _, wv = want_f.update(t, ids, want_p[sensed])
        assert np.array_equal(ve[comms], v[ov[comms]])
        np.testing.assert_allclose(ve[sensed], wv, rtol=ref.RTOL, atol=ref.ATOL)
    po, ve = kernels._sense_step(p, uo_p, vrow, urow, np.zeros((0, 2)), v, ov, comms, sensed, x,
                                xv, tl, cnt, 1.0, 0.6, 0.25, False)
    assert np.array_equal(po, np.r_[p[vrow], uo_p[urow]]) and ve.shape == (0, 2)


def test_certificate_cache_key_and_factors_match_their_definitions() -> None:
    # the key: pair keys, added flags, weight bins concatenated; equal to the previous key
    # exactly when the bytes are; the factors: the decided factor of a known pair, else the
    # unseen one
    from executor.level2.reactions import PAIR_ID_SPAN

    rng = np.random.default_rng(12)
    prev = None
    for trial in range(300):
        k = int(rng.integers(0, 6))
        cells = np.sort(rng.choice(24, k, replace=False))   # unique (i, j), sorted
        i, j = (cells // 6).astype(np.int64), (cells % 6).astype(np.int64)
        oids = (np.arange(6) * 7 + 3).astype(np.int64)
        added = rng.random(k) < 0.5
        # weights across bins, exact powers of two (bin edges) among them
        w = np.where(rng.random(k) < 0.3, 2.0 ** rng.integers(-3, 4, k),
                     2.0 ** rng.uniform(-3.0, 3.0, k))
        wbin = np.floor(np.log2(np.maximum(w, 1e-12)) * 2).astype(np.int64)
        want = np.concatenate([i * PAIR_ID_SPAN + oids[j], added.astype(np.int64), wbin])
        key, same = kernels._cert_key(i, j, oids, added, w, 2, PAIR_ID_SPAN,
                                     np.zeros(0, np.int64) if prev is None else prev,
                                     prev is not None)
        assert np.array_equal(key, want)
        assert same == (prev is not None and prev.tobytes() == want.tobytes())
        prev = want if trial % 3 else prev             # repeats, changes and a fresh start
        known = np.sort(rng.choice(want[:k], int(rng.integers(0, k + 1)), replace=False)) \
            if k else np.zeros(0, np.int64)
        fk = rng.choice([0.0, 0.5, 1.0], len(known))
        unseen = float(rng.choice([0.0, 1.0]))
        fac, one = kernels._cert_factors(key[:k], known, fk, unseen)
        lut = dict(zip(known.tolist(), fk.tolist()))
        wf = np.array([lut.get(q, unseen) for q in key[:k].tolist()])
        assert np.array_equal(fac, wf) and one == bool(np.all(wf == 1.0))
