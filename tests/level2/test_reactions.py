"""fleet_reactions (runtime interface), the velocity estimator and the reaction event tracker."""

from __future__ import annotations

import numpy as np
import pytest

from executor.level2.algorithms import crossing_point
from executor.level2.estimation import AlphaBetaEstimator
from executor.level2.events import ReactionTracker
from executor.level2.reactions import PredictiveParams, fleet_reactions

R = 1.5   # alert radius [m], documented default


def _fleet() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pv = np.array([[0.0, 2.6], [0.0, 0.0], [-3.0, 1.3]])    # Fig. 6 triangle, ids 1, 2, 3
    uo = np.array([[0.3, 1.3]])                              # Fig. 6 (B): 2-fold 1 and 2
    po = np.vstack([pv, uo])
    isv = np.array([True, True, True, False])
    return pv, po, isv


def test_paper_mode_geometry_and_flags() -> None:
    pv, po, isv = _fleet()
    edges = np.array([(0, 1), (1, 0), (1, 2), (2, 1), (0, 2), (2, 0)])
    r = fleet_reactions(pv, R, po, isv, edges, mode="paper")
    assert list(zip(r.i.tolist(), r.j.tolist())) == [(0, 3), (1, 3)]   # Table IV (B)
    assert r.added.all()                                             # a UO never has an edge
    for k in range(len(r)):
        i, j = r.i[k], r.j[k]
        pc = crossing_point(pv[i], po[j], R)
        # i's desired position p_j + (p_i - p_cross): i holds j at its alert boundary
        np.testing.assert_allclose(r.desired()[k], po[j] + (pv[i] - pc), atol=1e-12)
        assert abs(np.linalg.norm(r.disp[k]) - R) < 1e-12
    np.testing.assert_array_equal(r.target_v, 0.0)   # paper: UO velocity unknown


def test_existing_edge_formats_and_self_and_inactive() -> None:
    pv = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]])
    isv = np.ones(3, bool)
    W = np.zeros((3, 3))
    W[0, 1] = 1.0                      # 0 reacts to 1 (T_1->0) but 1 does not react to 0
    r1 = fleet_reactions(pv, R, pv, isv, W)
    r2 = fleet_reactions(pv, R, pv, isv, np.array([[1, 0]]))
    for r in (r1, r2):
        assert list(zip(r.i.tolist(), r.j.tolist())) == [(0, 1), (1, 0)]   # never (k, k)
        assert r.added.tolist() == [False, True]     # Table I vs Table II behaviour
        np.testing.assert_array_equal(r.replaced_pairs(np.arange(3)), [[0, 1]])
    r3 = fleet_reactions(pv, R, pv, isv, W, active=np.array([False, True, True]))
    assert list(zip(r3.i.tolist(), r3.j.tolist())) == [(1, 0)]
    # per-vehicle radii: vehicle 1 with 0.9 m alert radius still sees vehicle 0 at 1 m? no
    r4 = fleet_reactions(pv, np.array([1.5, 0.9, 1.5]), pv, isv, W)
    assert list(zip(r4.i.tolist(), r4.j.tolist())) == [(0, 1)]


def test_predictive_static_intruder_inside_is_paper_direction_with_gap() -> None:
    pv = np.array([[0.0, 0.0]])
    po = np.vstack([pv, [[1.0, 0.0]]])
    r = fleet_reactions(pv, R, po, np.array([True, False]), mode="predictive",
                        v_objects_est=np.zeros((2, 2)))
    gap = R * 1.15
    # side-step to the gap circle, p_j + gap * unit(p_i - p_j) (the paper rule's direction)
    np.testing.assert_allclose(r.desired()[0], [1.0 - gap, 0.0], atol=1e-12)
    # with a retreat of 1.5, 1.5 x the 0.725 m deficit more in the same direction
    rr = fleet_reactions(pv, R, po, np.array([True, False]), mode="predictive",
                         v_objects_est=np.zeros((2, 2)), params=PredictiveParams(retreat=1.5))
    np.testing.assert_allclose(rr.desired()[0], [1.0 - gap - 1.5 * (gap - 1.0), 0.0],
                               atol=1e-12)
    # w_max at CA, scaled by the gap deficit (1.725 - 1.0) / (1.725 - 0.75)
    assert r.t_ca[0] == 0.0 and r.w[0] == pytest.approx(30.0 * 0.725 / 0.975)


def test_predictive_reacts_before_alert_entry_and_dodges_sideways() -> None:
    pv = np.array([[0.0, 0.0]])
    po = np.vstack([pv, [[6.0, 0.0]]])      # 6 m ahead, head-on at 3 m/s: CA in 2 s
    vo = np.array([[0.0, 0.0], [-3.0, 0.0]])
    r = fleet_reactions(pv, R, po, np.array([True, False]), mode="predictive",
                        v_objects_est=vo)
    assert len(r) == 1 and not r.inside[0] and r.t_ca[0] == pytest.approx(2.0)
    move = r.desired()[0] - pv[0]
    # exactly head-on: side-step to starboard, right of own relative motion +x -> -y, by the
    # gap r (1 + margin) (README)
    np.testing.assert_allclose(move, [0.0, -R * 1.15], atol=1e-12)
    assert r.w[0] == pytest.approx(4.0 + 26.0 * (1 - 2.0 / 3.0))
    # the same UO 12 m away (CA in 4 s > 3 s horizon): no reaction yet
    po[1, 0] = 12.0
    assert len(fleet_reactions(pv, R, po, np.array([True, False]), mode="predictive",
                               v_objects_est=vo)) == 0
    # a UO that will pass 3 m to the side never triggers
    po[1] = [6.0, 3.0]
    assert len(fleet_reactions(pv, R, po, np.array([True, False]), mode="predictive",
                               v_objects_est=vo)) == 0


def test_grid_path_matches_dense_pairs() -> None:
    rng = np.random.default_rng(1)
    pv = rng.uniform(0, 40, (80, 2))
    po = np.vstack([pv, rng.uniform(0, 40, (40, 2))])
    isv = np.r_[np.ones(80, bool), np.zeros(40, bool)]
    r = fleet_reactions(pv, R, po, isv, mode="paper")           # 80*120 pairs -> the grids
    d = np.linalg.norm(pv[:, None] - po[None], axis=-1)
    d[np.arange(80), np.arange(80)] = np.inf
    ii, jj = np.nonzero(d <= R)
    assert list(zip(r.i.tolist(), r.j.tolist())) == list(zip(ii.tolist(), jj.tolist()))


def test_alpha_beta_constant_velocity_and_noise() -> None:
    est = AlphaBetaEstimator()
    v = np.array([1.2, -0.5])
    for k in range(5):
        _, vs = est.update(k * 0.02, [101], (np.array([3.0, 4.0]) + v * k * 0.02)[None])
    np.testing.assert_allclose(vs[0], v, atol=1e-9)         # exact without noise
    rng = np.random.default_rng(0)
    est = AlphaBetaEstimator.for_noise(0.05, 1 / 60)
    errs = []
    for k in range(600):
        t = k / 60
        _, vs = est.update(t, [7], (v * t + rng.normal(0, 0.05, 2))[None])
        if k > 300:
            errs.append(np.linalg.norm(vs[0] - v))
    assert float(np.mean(errs)) < 0.15                       # m/s, after 5 s at 5 cm noise


def test_tracker_events_fig6_pass() -> None:
    pv = np.array([[0.0, 2.6], [0.0, 0.0], [-3.0, 1.3]])
    isv = np.array([True, True, True, False])
    ids, oids = [1, 2, 3], [1, 2, 3, 4]
    tr = ReactionTracker()
    seq = []
    for t, uo in enumerate([(1.0, -3.0), (1.0, -0.3), (0.3, 1.3), (0.6, 3.4), (1.0, 6.0)]):
        r = fleet_reactions(pv, R, np.vstack([pv, [uo]]), isv, mode="paper")
        seq += [(e["t"], e["type"], e["vehicle"]) for e in tr.update(t, r, ids, oids)]
    # Fig. 6 (A)-(D): 2 reacts, then 1 and 2, then 1, then nobody
    assert seq == [(1.0, "alert_enter", 2), (1.0, "topology_add", 2),
                   (2.0, "alert_enter", 1), (2.0, "topology_add", 1),
                   (3.0, "topology_remove", 2), (3.0, "alert_exit", 2),
                   (4.0, "topology_remove", 1), (4.0, "alert_exit", 1)]
    # an intruder through an existing edge: alert events only (Table I: topology unchanged)
    tr2 = ReactionTracker()
    W = np.zeros((3, 3))
    W[0, 1] = 1.0
    pp = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]])
    ev = tr2.update(0.0, fleet_reactions(pp, np.array([1.5, 0.5, 1.5]), pp, np.ones(3, bool), W),
                    [1, 2, 3])
    assert [(e["type"], e["vehicle"], e["object"]) for e in ev] == [("alert_enter", 1, 2)]
