"""Algorithms 1 and 2 reproduce the paper's Tables I-IV (Figs. 5 and 6) exactly."""

from __future__ import annotations

import numpy as np
import pytest

from executor.level2.algorithms import (
    FR,
    algorithm1,
    algorithm2,
    crossing_point,
    local_representation,
    merge_local,
    react_global,
    react_local,
)
from formats.mission import parse_edges

TOL = 1e-9
R = 1.5  # alert radius r_Vi [m] (docs/formats.md default)

# ---------------------------------------------------------------- Fig. 5: 4 vehicles
FIG5_TOPOLOGY = frozenset(parse_edges(["1<->2", "2<->3", "3<->4", "4<->1", "3<->1"]))
FIG5_REF = {1: (0.0, 0.0), 2: (2.4, 0.0), 3: (1.2, 3.0), 4: (-2.0, 2.0)}
FIG5_RADII = {1: R, 2: R, 3: R}       # the alert circles drawn in Fig. 5 (vehicles 1-3)
# real positions of intruder 4: (A) in 1's alert area only, (B) in 2's only, (C) in both
FIG5_REAL4 = {"A": (-0.6, 0.9), "B": (3.0, 0.9), "C": (1.2, 0.6)}


def _assert_on_ray(pd: np.ndarray, p_i: np.ndarray, pr: np.ndarray, r: float) -> None:
    """p^d lies on i's alert circle along the ray p_Li -> p^r_Lj (paper Sec. III-B)."""
    d, ray = pd - p_i, pr - p_i
    assert abs(np.linalg.norm(d) - r) < TOL
    assert abs(d[0] * ray[1] - d[1] * ray[0]) < TOL          # collinear
    assert float(d @ ray) > 0                                 # same direction


def _fig5(stage: str) -> tuple[FR, FR]:
    orig = FR.build(FIG5_REF, FIG5_TOPOLOGY)
    real = FR.build({**FIG5_REF, 4: FIG5_REAL4[stage]}, FIG5_TOPOLOGY)
    return orig, real


def test_crossing_point_on_circle() -> None:
    p = crossing_point(np.array([1.0, 2.0]), np.array([1.6, 2.8]), 1.5)
    np.testing.assert_allclose(p, [1.0 + 0.9, 2.0 + 1.2], atol=TOL)   # 3-4-5 triangle


def test_table1_fig5a_existing_edge_changes_geometry_only() -> None:
    orig, real = _fig5("A")
    new = react_global(orig, real, FIG5_RADII)
    # Table I: topology unchanged (T_4<->1 exists), geometry {p_L1, p_L2, p_L3, p^d_L4}
    assert new.topology == FIG5_TOPOLOGY
    assert new.nodes == {1, 2, 3, 4} and new.desired == {4}
    for k in (1, 2, 3):
        np.testing.assert_array_equal(new.pos(k), FIG5_REF[k])
    _assert_on_ray(new.pos(4), np.array(FIG5_REF[1]), np.array(FIG5_REAL4["A"]), R)
    # the sequence's first two rows: FR_real and FR_ref share the original topology
    assert real.topology == orig.topology == FIG5_TOPOLOGY


def test_table2_fig5b_adds_edge_4_to_2() -> None:
    orig, real = _fig5("B")
    new = react_global(orig, real, FIG5_RADII)
    # Table II: topology gains T_4->2 (vehicle 2 had no reaction to 4)
    assert new.topology == FIG5_TOPOLOGY | {(4, 2)}
    assert new.desired == {4}
    _assert_on_ray(new.pos(4), np.array(FIG5_REF[2]), np.array(FIG5_REAL4["B"]), R)


def test_table3_fig5c_two_fold_uses_arithmetic_mean() -> None:
    orig, real = _fig5("C")
    new = react_global(orig, real, FIG5_RADII)
    # Table III: geometry (p^d1_L4 + p^d2_L4)/2, topology + T_4->2
    assert new.topology == FIG5_TOPOLOGY | {(4, 2)}
    pr = np.array(FIG5_REAL4["C"])
    pd1 = crossing_point(np.array(FIG5_REF[1]), pr, R)
    pd2 = crossing_point(np.array(FIG5_REF[2]), pr, R)
    _assert_on_ray(pd1, np.array(FIG5_REF[1]), pr, R)
    _assert_on_ray(pd2, np.array(FIG5_REF[2]), pr, R)
    np.testing.assert_allclose(new.pos(4), (pd1 + pd2) / 2, atol=TOL)
    # the local representations: vehicle 1 through its edge, vehicle 2 with a new one
    l1 = react_local(1, R, local_representation(orig, 1),
                     FR(real.geometry, local_representation(orig, 1).topology))
    l2 = react_local(2, R, local_representation(orig, 2),
                     FR(real.geometry, local_representation(orig, 2).topology))
    assert (4, 2) in l2.topology and (4, 1) in l1.topology
    assert l1.topology == local_representation(orig, 1).topology          # no new edge
    np.testing.assert_allclose(merge_local(orig, {1: l1, 2: l2}).pos(4), (pd1 + pd2) / 2,
                               atol=TOL)


@pytest.mark.parametrize("stage", ["A", "B", "C"])
def test_fig5_restores_original_when_intruder_leaves(stage: str) -> None:
    orig, real = _fig5(stage)
    assert react_global(orig, real, FIG5_RADII) != orig
    back = FR.build({**FIG5_REF, 4: (-2.0, 2.0)}, FIG5_TOPOLOGY)       # 4 back in its slot
    assert react_global(orig, back, FIG5_RADII) == orig                 # Alg. 1 line 21


def test_algorithm1_returns_reference_outside_alert_area() -> None:
    orig, real = _fig5("A")
    lfr = local_representation(orig, 2)
    assert algorithm1(2, 4, R, lfr, FR(real.geometry, lfr.topology)) is lfr


# ---------------------------------------------------------------- Fig. 6: triangle + UO 4
FIG6_TOPOLOGY = frozenset(parse_edges(["1<->2", "2<->3", "1<->3"]))
FIG6_REF = {1: (0.0, 2.6), 2: (0.0, 0.0), 3: (-3.0, 1.3)}
# the UO's sensed positions: (A) 2's alert area, (B) 2-fold 1 and 2, (C) 1's, (D) gone
FIG6_UO = {"A": (1.0, -0.3), "B": (0.3, 1.3), "C": (0.6, 3.4), "D": (1.0, 6.0)}
T12, T13, T23 = {(1, 2), (2, 1)}, {(1, 3), (3, 1)}, {(2, 3), (3, 2)}
# Table IV: expected (LFG nodes, LFT) of each vehicle at each stage
TABLE4 = {
    "A": {1: ({1, 2, 3}, T12 | T13), 2: ({1, 2, 3, 4}, T12 | T23 | {(4, 2)}),
          3: ({1, 2, 3}, T23 | T13)},
    "B": {1: ({1, 2, 3, 4}, T12 | T13 | {(4, 1)}), 2: ({1, 2, 3, 4}, T12 | T23 | {(4, 2)}),
          3: ({1, 2, 3}, T23 | T13)},
    "C": {1: ({1, 2, 3, 4}, T12 | T13 | {(4, 1)}), 2: ({1, 2, 3}, T12 | T23),
          3: ({1, 2, 3}, T23 | T13)},
    "D": {1: ({1, 2, 3}, T12 | T13), 2: ({1, 2, 3}, T12 | T23), 3: ({1, 2, 3}, T23 | T13)},
}


@pytest.mark.parametrize("stage", ["A", "B", "C", "D"])
def test_table4_fig6_local_representations(stage: str) -> None:
    orig = FR.build(FIG6_REF, FIG6_TOPOLOGY)
    real_geo = {**FIG6_REF, 4: FIG6_UO[stage]}
    for i in (1, 2, 3):
        lfr_o = local_representation(orig, i)
        real = FR.build(real_geo, lfr_o.topology)
        new = react_local(i, R, lfr_o, real, uo_ids={4})
        nodes, lft = TABLE4[stage][i]
        assert new.nodes == nodes, (stage, i)
        assert new.topology == frozenset(lft), (stage, i)
        if 4 in nodes:
            assert new.desired == {4}
            _assert_on_ray(new.pos(4), np.array(FIG6_REF[i]), np.array(FIG6_UO[stage]), R)
        else:
            assert new == lfr_o                       # the original LFR, restored


def test_table4_fig6b_global_mean_and_algorithm2_always_adds() -> None:
    orig = FR.build(FIG6_REF, FIG6_TOPOLOGY)
    real = FR.build({**FIG6_REF, 4: FIG6_UO["B"]}, FIG6_TOPOLOGY)
    new = react_global(orig, real, {1: R, 2: R, 3: R}, uo_ids={4})
    assert new.topology == FIG6_TOPOLOGY | {(4, 1), (4, 2)}
    pr = np.array(FIG6_UO["B"])
    mean = (crossing_point(np.array(FIG6_REF[1]), pr, R)
            + crossing_point(np.array(FIG6_REF[2]), pr, R)) / 2
    np.testing.assert_allclose(new.pos(4), mean, atol=TOL)
    # Algorithm 2 adds T_4->i even when asked twice (idempotent set union)
    l2 = local_representation(orig, 2)
    once = algorithm2(2, 4, R, l2, FR(real.geometry, l2.topology))
    assert algorithm2(2, 4, R, once, FR(real.geometry, l2.topology)) == once
