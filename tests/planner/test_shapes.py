"""Formation shapes for any N: lateral squeezes and lane assignment for 3, 5 and 8 vehicles."""

from __future__ import annotations

import numpy as np
import pytest

from planner.shapes import (
    candidate_shapes,
    lane_shape,
    lane_values,
    lateral_shapes,
    min_spacing_m,
    pairwise_min_distance,
)

# paper Fig. 7 (A): the reference triangle, 3 m spacings, robot 2 the RV
PAPER = {1: (-3.0, 3.0), 2: (0.0, 0.0), 3: (-3.0, -3.0)}
# a 5-vehicle V with the RV at the apex
VEE5 = {1: (-6.0, 6.0), 2: (-3.0, 3.0), 3: (0.0, 0.0), 4: (-3.0, -3.0), 5: (-6.0, -6.0)}
# 8 vehicles in two rows of four, RV (id 2) second from the left in the front row
GRID8 = {1: (0.0, 4.5), 2: (0.0, 1.5), 3: (0.0, -1.5), 4: (0.0, -4.5),
         5: (-3.0, 4.5), 6: (-3.0, 1.5), 7: (-3.0, -1.5), 8: (-3.0, -4.5)}
CASES = [(PAPER, 2), (VEE5, 3), (GRID8, 2)]
MIN_SP = min_spacing_m([1.5])  # paper alert radius 1.5 m + 0.5 m margin = the Fig. 7 2 m spacing


def test_min_spacing_is_paper_two_metres():
    # paper Sec. IV-B: intermediate shapes (B), (C) use 2 m spacings
    assert MIN_SP == pytest.approx(2.0, abs=1e-12)
    assert min_spacing_m([1.5, 2.5, 1.0], margin_m=0.25) == pytest.approx(2.75, abs=1e-12)


def test_paper_shapes_match_fig7():
    names = [s.name for s in candidate_shapes(PAPER, 2, MIN_SP)]
    assert names == ["reference", "lateral-2.5", "lateral-2.0", "lanes-2-left", "lanes-2-right",
                     "single-file"]
    shapes = {s.name: s for s in candidate_shapes(PAPER, 2, MIN_SP)}
    # Fig. 7 (B) reading: same rows, 2 m lateral spacing
    assert shapes["lateral-2.0"].offsets == {1: (-3.0, 2.0), 2: (0.0, 0.0), 3: (-3.0, -2.0)}
    # Fig. 7 (C) reading: single file behind the RV, 2 m apart, 1 (left) before 3 (right)
    assert shapes["single-file"].offsets == {1: (-2.0, 0.0), 2: (0.0, 0.0), 3: (-4.0, 0.0)}
    # 3 vehicles in 2 lanes: the RV's lane cannot be central; both layouts are offered
    assert shapes["lanes-2-left"].offsets == {1: (0.0, 2.0), 2: (0.0, 0.0), 3: (-2.0, 0.0)}
    assert shapes["lanes-2-right"].offsets == {1: (-2.0, 0.0), 2: (0.0, 0.0), 3: (0.0, -2.0)}


def _lane_of(offs, i, lanes):
    return int(np.argmin(np.abs(lanes - offs[i][1])))


@pytest.mark.parametrize("ref,rv", CASES, ids=["N3", "N5", "N8"])
def test_lane_assignment_structure(ref, rv):
    n = len(ref)
    ids = list(ref)
    r = np.full(n, 0.8)
    ref_lanes = len(lane_values(ref))
    shapes = candidate_shapes(ref, rv, MIN_SP)
    longi = [s for s in shapes if s.kind == "longitudinal"]
    assert sorted({s.lanes for s in longi}, reverse=True) == list(range(ref_lanes - 1, 0, -1))
    assert [s.lanes for s in longi] == sorted((s.lanes for s in longi), reverse=True)
    widths = [s.width(ids, r) for s in shapes]
    # widths decrease; the two layouts of one lane count are equally wide
    for a, b, sa, sb in zip(widths, widths[1:], shapes, shapes[1:]):
        if sa.kind == sb.kind == "longitudinal" and sa.lanes == sb.lanes:
            assert b == pytest.approx(a, abs=1e-12)
        else:
            assert b < a - 1e-9, widths
    for s in shapes[1:]:
        offs = s.offsets
        assert offs[rv] == ref[rv]  # the RV keeps its slot
        assert pairwise_min_distance(s.array(ids)) >= MIN_SP - 1e-9
        lanes = lane_values(offs)
        assert len(lanes) == s.lanes
        if s.kind == "longitudinal":
            if s.lanes > 1:
                assert np.allclose(-np.diff(lanes), MIN_SP, atol=1e-9)
            # the RV in the front row
            assert offs[rv][0] == pytest.approx(max(p[0] for p in offs.values()), abs=1e-12)
            for k in range(s.lanes):
                members = sorted((i for i in ids if _lane_of(offs, i, lanes) == k),
                                 key=lambda i: -offs[i][0])
                xs = [offs[i][0] for i in members]
                # rows MIN_SP apart, starting level with the RV
                assert np.allclose(xs, offs[rv][0] - MIN_SP * np.arange(len(xs)), atol=1e-9)
                # longitudinal order preserved among the non-RV members
                others = [i for i in members if i != rv]
                assert all(ref[a][0] >= ref[b][0] - 1e-9 for a, b in zip(others, others[1:]))
        # lateral order preserved: strictly left in the reference -> not right of it now
        for a in ids:
            for b in ids:
                if ref[a][1] > ref[b][1] + 1e-9:
                    assert offs[a][1] >= offs[b][1] - 1e-9, (s.name, a, b)


@pytest.mark.parametrize("ref,rv,lanes,expect_sizes", [
    (VEE5, 3, 3, [2, 1, 2]),       # RV in the middle lane on its own
    (GRID8, 2, 3, [2, 3, 3]),      # 8 = 2 + 3 + 3, contiguous in lateral order, RV lane central
    (GRID8, 2, 2, [4, 4]),
])
def test_lane_sizes_balanced(ref, rv, lanes, expect_sizes):
    s = lane_shape(ref, rv, lanes, MIN_SP)
    ys = lane_values(s.offsets)
    sizes = [sum(1 for p in s.offsets.values() if abs(p[1] - y) < 1e-9) for y in ys]
    assert sizes == expect_sizes


def test_lateral_shapes_scale_about_rv_and_stop_at_min_spacing():
    shapes = lateral_shapes(VEE5, 3, MIN_SP)
    assert [s.name for s in shapes] == ["lateral-2.5", "lateral-2.0"]
    last = shapes[-1].offsets
    assert last[1] == pytest.approx((-6.0, 4.0), abs=1e-12)
    assert last[5] == pytest.approx((-6.0, -4.0), abs=1e-12)
    # already at the minimum spacing: no lateral squeeze left
    assert lateral_shapes({1: (0.0, 2.0), 2: (0.0, 0.0)}, 2, MIN_SP) == []
    # a single column has no narrower shape at all
    assert [s.name for s in candidate_shapes({1: (0.0, 0.0), 2: (-2.0, 0.0)}, 1, MIN_SP)] == ["reference"]
