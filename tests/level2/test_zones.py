"""Zones (paper Fig. 2), N-fold overlap counts (Fig. 3), pairs, danger entries; the
compiled pair search under them against the dense definitions of reference_reactions.py."""

from __future__ import annotations

import numpy as np
import pytest

import tests.level2.reference_reactions as ref
from executor.level2.zones import (
    ALERT,
    DANGER,
    SAFE,
    classify,
    danger_entries,
    drop_self,
    overlap_counts,
    pairs_within,
)

# Fig. 3: alert areas of vehicles i, j, k (radii may differ, Sec. II-B) and points A..F
CENTRES = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.7]])
RADII = np.array([1.5, 1.3, 1.4])
POINTS = {"A": (1.0, -0.5), "B": (0.2, 1.0), "C": (1.8, 1.0), "D": (1.0, 0.567),
          "E": (-1.0, 0.0), "F": (5.0, 5.0)}
FOLD = {"A": 2, "B": 2, "C": 2, "D": 3, "E": 1, "F": 0}    # paper text under Fig. 3


def test_fig3_overlap_counts() -> None:
    pts = np.array(list(POINTS.values()))
    got = overlap_counts(pts, CENTRES, RADII)
    assert dict(zip(POINTS, got.tolist())) == FOLD


@pytest.mark.parametrize("n", [40, 120])            # 1600 pairs: every pair; 14400: grids
@pytest.mark.parametrize("inclusive", [True, False])
def test_pairs_within_matches_the_dense_definition(n: int, inclusive: bool) -> None:
    rng = np.random.default_rng(3)
    c = rng.uniform(0, 30, (n, 2))
    r = rng.uniform(0.8, 2.0, n)
    got = pairs_within(c, r, c, inclusive=inclusive)
    a, b, d = ref.zone_pairs(c, r, c, inclusive)
    np.testing.assert_array_equal(got.a, a)                  # sorted by (a, b)
    np.testing.assert_array_equal(got.b, b)
    np.testing.assert_allclose(got.dist, d, rtol=ref.RTOL, atol=ref.ATOL)
    no_self = drop_self(got, np.arange(n))
    assert len(no_self) == len(got) - n            # exactly the n self-pairs dropped


@pytest.mark.parametrize("seed", range(4))
def test_classify_and_danger_entries_match_the_dense_definition(seed: int) -> None:
    """Random scenes, per-vehicle radii, body radii, owners and inactive vehicles: the zone
    matrix and the danger entries of the dense definitions (strict / inclusive bounds)."""
    rng = np.random.default_rng(10 + seed)
    n, m = int(rng.integers(5, 90)), int(rng.integers(1, 60))
    pv = rng.uniform(0, 20, (n, 2))
    po = np.vstack([pv, rng.uniform(0, 20, (m, 2))])
    ra, rd = rng.uniform(1.0, 2.0, n), rng.uniform(0.3, 0.9, n)
    D = np.linalg.norm(po[None] - pv[:, None], axis=-1)
    want = np.where(D < rd[:, None], DANGER, np.where(D <= ra[:, None], ALERT, SAFE))
    np.testing.assert_array_equal(classify(pv, ra, rd, po), want)
    owner = np.r_[np.arange(n), -np.ones(m, int)]
    act = rng.random(n) < 0.8
    orad = rng.uniform(0.0, 0.6, n + m)
    p = danger_entries(pv, rd, po, object_owner=owner, active=act, object_radius=orad)
    inside = ((D < rd[:, None] + orad[None, :]) & act[:, None]
              & (owner[None, :] != np.arange(n)[:, None]))
    a, b = np.nonzero(inside)
    np.testing.assert_array_equal(p.a, a)
    np.testing.assert_array_equal(p.b, b)
    np.testing.assert_allclose(p.dist, D[a, b], rtol=ref.RTOL, atol=ref.ATOL)


def test_classify_boundaries() -> None:
    c = np.zeros((1, 2))
    pts = np.array([[0.5, 0.0], [0.8, 0.0], [1.5, 0.0], [1.6, 0.0]])
    # danger strictly inside r^d = 0.8; alert up to and including r_V = 1.5 (Alg. 1 line 5)
    np.testing.assert_array_equal(classify(c, 1.5, 0.8, pts)[0], [DANGER, ALERT, ALERT, SAFE])


def test_danger_entries_skip_self_and_inactive() -> None:
    pv = np.array([[0.0, 0.0], [0.5, 0.0], [10.0, 0.0]])
    po = np.vstack([pv, [[10.3, 0.0]]])               # vehicles then one UO
    owner = np.array([0, 1, 2, -1])
    p = danger_entries(pv, 0.8, po, object_owner=owner)
    assert sorted(zip(p.a.tolist(), p.b.tolist())) == [(0, 1), (1, 0), (2, 3)]
    p2 = danger_entries(pv, 0.8, po, object_owner=owner, active=np.array([True, True, False]))
    assert sorted(zip(p2.a.tolist(), p2.b.tolist())) == [(0, 1), (1, 0)]
    assert p.dist.max() == pytest.approx(0.5, abs=1e-12)


def test_danger_entries_with_body_radii() -> None:
    pv = np.array([[0.0, 0.0]])
    po = np.array([[1.2, 0.0], [1.4, 0.0]])
    # centre criterion: none inside 0.8 m; with a 0.5 m UO body: 1.2 < 1.3 enters, 1.4 not
    assert len(danger_entries(pv, 0.8, po)) == 0
    p = danger_entries(pv, 0.8, po, object_radius=0.5)
    assert p.b.tolist() == [0] and p.dist[0] == pytest.approx(1.2, abs=1e-12)
