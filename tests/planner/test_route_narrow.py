"""Narrow passages, budget escalation, the widest-way report and centring (planner/route.py),
with real OMPL and the closed-form segment check; corridor maps from tests/planner/corridors.py."""

from __future__ import annotations

import hashlib
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formats.errors import PlanningError
from formats.maps import Box, Map, load_map
from formats.mission import Mission, load_mission
from planner.api import preferred_clearance_m, route_clearance_m
from planner.centring import PREFERRED_LENGTH_RATIO
from planner.collision import CollisionWorld
from planner.route import plan_route, polyline_length
from tests.planner.corridors import generate, passable
from tests.planner.test_route import dense_min_distance

ROOT = Path(__file__).resolve().parents[2]

#: Corridor seeds (of 0..199) whose narrow passages BIT* misses at its default share on some
#: leg (the raster finds those), with 23 and 29, which BIT* routes, and a segment passing a
#: wall end at the clearance to the millimetre (29): the hard cases of the generator.
NARROW_SEEDS = (23, 28, 29, 31, 43, 56, 116, 189)




def corridor(seed: int, tmp_path: Path) -> Mission:
    _, mission_file = generate(seed).write(tmp_path / f"corridor{seed}")
    return load_mission(mission_file)


def wall_with_gap(gap_m: float, thickness_m: float = 1.0, start=(5.0, 10.0), goal=(35.0, 10.0),
                  width_m: float = 40.0) -> Map:
    """A ``width_m`` x 40 m map cut at x = width_m / 2 by a wall with one gap of ``gap_m``
    centred at y = 30."""
    lo, hi = 30.0 - gap_m / 2, 30.0 + gap_m / 2
    x = width_m / 2
    return Map(name="gap", bounds=(0.0, 0.0, width_m, 40.0), start=start, goal=goal,
               obstacles=(Box((x, lo / 2), (thickness_m, lo)),
                          Box((x, (hi + 40.0) / 2), (thickness_m, 40.0 - hi))))


def crossing_y(pts: np.ndarray, x: float) -> float:
    """y [m] where the polyline crosses the line x (the first crossing)."""
    for a, b in zip(pts[:-1], pts[1:]):
        if (a[0] - x) * (b[0] - x) <= 0 and a[0] != b[0]:
            t = (x - a[0]) / (b[0] - a[0])
            return float(a[1] + t * (b[1] - a[1]))
    raise AssertionError("the route does not cross x")


def point_to_polyline(p: np.ndarray, pts: np.ndarray) -> float:
    best = math.inf
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        t = float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
        best = min(best, float(np.hypot(*(p - a - t * ab))))
    return best


# --------------------------------------------------------------------------- narrow passages

@pytest.mark.parametrize("seed", NARROW_SEEDS)
def test_corridor_seed_routes_at_the_default_budget(seed: int, tmp_path: Path) -> None:
    mission = corridor(seed, tmp_path)
    mp = mission.map
    clr = route_clearance_m(mission)
    assert clr == pytest.approx(1.05, abs=1e-12)
    assert passable(mp, clr, cell_m=0.25)[0]  # the independent judge: a route exists
    r = plan_route(mp, clr, preferred_clearance_m=preferred_clearance_m(mission))
    assert r.escalations == 0 and r.budget_s == 1.0
    assert np.array_equal(r.points[0], np.asarray(mp.start, float))
    assert np.array_equal(r.points[-1], np.asarray(mp.goal, float))
    # every segment keeps the clearance: 1 cm analytic sampling, and the continuous value
    assert dense_min_distance(mp, r.points) >= clr
    assert r.min_clearance_m >= clr
    x0, y0, x1, y1 = mp.bounds
    assert np.all((r.points >= [x0, y0]) & (r.points <= [x1, y1]))


def _corridor_digest_subprocess(seed: int, folder: Path) -> tuple[str, bool]:
    code = ("import hashlib; from formats.mission import load_mission; "
            "from planner.api import preferred_clearance_m, route_clearance_m; "
            "from planner.route import plan_route; "
            f"m = load_mission({str(folder / 'mission.yaml')!r}); "
            "r = plan_route(m.map, route_clearance_m(m), preferred_clearance_m=preferred_clearance_m(m)); "
            "print(hashlib.sha256(r.points.tobytes()).hexdigest(), r.deterministic)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    digest, det = out.stdout.strip().splitlines()[-1].split()
    return digest, det == "True"


def test_raster_route_is_deterministic(tmp_path: Path) -> None:
    # seed 28: BIT* finds nothing at the default budget, the raster does
    mission = corridor(28, tmp_path)
    clr, pref = route_clearance_m(mission), preferred_clearance_m(mission)
    a = plan_route(mission.map, clr, preferred_clearance_m=pref)
    b = plan_route(mission.map, clr, preferred_clearance_m=pref)
    there = _corridor_digest_subprocess(28, tmp_path / "corridor28")
    if not (a.deterministic and b.deterministic and there[1]):
        pytest.skip("machine too loaded: OMPL was stopped by the wall-clock cap")
    assert a.points.tobytes() == b.points.tobytes()
    assert hashlib.sha256(a.points.tobytes()).hexdigest() == there[0]


def test_gap_a_hair_wider_than_the_clearance() -> None:
    # 2.2 m = 2 x 1.05 + 0.1: too narrow for OMPL's first radius (1.10 m) and the raster's
    # nodes (1.05 + 0.14 m); one doubling of the budget, whose tight radius fits
    mp = wall_with_gap(2.2)
    r = plan_route(mp, 1.05, seed=0)
    assert dense_min_distance(mp, r.points) >= 1.05
    assert abs(crossing_y(r.points, 20.0) - 30.0) <= 0.1 + 1e-9
    if r.deterministic:  # the work budget, not the clock, ended every OMPL run
        assert r.escalations == 1
        assert r.budget_s == pytest.approx(2.0)


# --------------------------------------------------------------------------- no way

def test_no_passable_gap_names_the_narrowest_place() -> None:
    # a 1.6 m gap at (20, 30): 0.80 m either side, the route needs 1.05 m. The raster proves
    # it (0.80 + its 0.14 m error < 1.05): no escalation
    mp = wall_with_gap(1.6)
    with pytest.raises(PlanningError) as err:
        plan_route(mp, 1.05)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("no collision-free route from (5,10) to (35,10): the widest way keeps 0.80 m "
                          "from the obstacles, at (")
    assert msg.endswith("the route needs 1.05 m (tried up to 1.0 s with planner bitstar)")
    where = err.value.where
    assert where is not None and math.dist(where, (20.0, 30.0)) <= 1.0
    assert f"at ({where[0]:.1f}, {where[1]:.1f})" in msg


def test_no_way_after_escalating_to_the_cap() -> None:
    # 1.9 m: 0.95 m either side, within the raster's error of 1.05 m, so the budget is
    # doubled up to 8x before the widest way is reported
    mp = wall_with_gap(1.9, start=(5.0, 30.0), goal=(35.0, 30.0))
    with pytest.raises(PlanningError) as err:
        plan_route(mp, 1.05, time_limit_s=0.25)
    msg = str(err.value)
    assert "the widest way keeps 0.95 m from the obstacles" in msg
    assert msg.endswith("(tried up to 2.0 s with planner bitstar)")
    assert err.value.where is not None and math.dist(err.value.where, (20.0, 30.0)) <= 1.0


# --------------------------------------------------------------------------- centring

@pytest.mark.parametrize("thickness", [1.0, 3.0])
def test_centring_passes_a_gap_in_the_middle(thickness: float) -> None:
    # an 8 m gap (y 26..34) with start and goal 4-5 m off its axis: the shortest route
    # passes its upper corner at 1.05 m; centred (preferred 4.05 m > 4 m) it passes the middle
    mp = wall_with_gap(8.0, thickness, start=(4.0, 34.5), goal=(76.0, 34.0), width_m=80.0)
    plain = plan_route(mp, 1.05)
    assert crossing_y(plain.points, 40.0) > 32.5
    r = plan_route(mp, 1.05, preferred_clearance_m=4.05)
    for x in (40.0 - thickness / 2, 40.0, 40.0 + thickness / 2):  # entry, middle, exit of the gap
        assert abs(crossing_y(r.points, x) - 30.0) <= 0.2
    assert dense_min_distance(mp, r.points) >= 1.05
    assert r.min_clearance_m >= 1.05
    assert r.length_m <= PREFERRED_LENGTH_RATIO * plain.length_m + 1e-6


def test_paper_passages_passed_in_their_middle() -> None:
    mp = load_map(ROOT / "maps" / "paper.yaml")
    # the middles of the two passages: between the centres of their wall pairs
    boxes = [ob.center for ob in mp.obstacles[:4] if isinstance(ob, Box)]
    assert len(boxes) == 4
    middles = [np.mean([boxes[0], boxes[1]], axis=0), np.mean([boxes[2], boxes[3]], axis=0)]
    for clr, pref in ((1.05, 4.05), (0.9, 4.6)):
        r = plan_route(mp, clr, preferred_clearance_m=pref)
        assert len(r.points) == 6  # Table V, unchanged by centring
        for m in middles:
            assert point_to_polyline(m, r.points) <= 0.1


def test_straight_legs_beside_a_block_stay_straight() -> None:
    # a left turn around a block whose corner is 1.2 m from both legs (the "turn" map of
    # tests/planner/test_maps.py): a kink near the start or the via would gain < 0.1 m
    mp = Map(name="turn", bounds=(-5.0, -10.0, 30.0, 30.0), start=(0.0, 0.0), goal=(20.0, 25.0),
             via=((20.0, 0.0),), obstacles=(Box((10.0, 13.1), (17.6, 23.8)),))
    r = plan_route(mp, 1.05, preferred_clearance_m=4.05)
    assert np.array_equal(r.points, np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 25.0]]))


def test_centring_keeps_its_length_cap_on_the_maze() -> None:
    mp = load_map(ROOT / "maps" / "maze.yaml")
    plain = plan_route(mp, 1.05)
    r = plan_route(mp, 1.05, preferred_clearance_m=4.05)
    assert dense_min_distance(mp, r.points) >= 1.05
    assert plain.length_m < r.length_m <= PREFERRED_LENGTH_RATIO * plain.length_m + 1e-6
    # it gains room: the mean clearance along the route (capped at the preferred one) rises
    def mean_room(pts: np.ndarray) -> float:
        s = np.vstack([a + np.linspace(0, 1, 50)[:, None] * (b - a) for a, b in zip(pts[:-1], pts[1:])])
        w = np.hypot(*np.diff(np.vstack([s[:1], s]), axis=0).T) + 1e-12
        return float(np.average(np.minimum(mp.distance(s), 4.05), weights=w))
    assert mean_room(r.points) >= mean_room(plain.points) + 0.1


# --------------------------------------------------------------------------- segment check

def test_segment_grazing_a_long_box_corner() -> None:
    # corridor seed 29: a 0.25 m segment passing the corner of a 114 m tilted wall, where
    # FCL's capsule GJK answered 1.0541 m; the closed form must give the analytic 1.0465 m
    box = Box(center=(88.518, 17.81), size=(1.966, 114.251), yaw_deg=-20.514)
    mp = Map(name="corner", bounds=(0.0, 0.0, 150.0, 90.0), start=(0.0, 0.0), goal=(1.0, 1.0),
             obstacles=(box,))
    world = CollisionWorld(mp)
    a, b = np.array([107.52208236, 72.7073715]), np.array([107.77533132, 72.69949551])
    s = a + np.linspace(0.0, 1.0, 25_001)[:, None] * (b - a)  # 10 um samples
    sampled = float(mp.distance(s).min())
    assert sampled == pytest.approx(1.046483, abs=1e-6)
    assert world.segment_clearance(a, b) == pytest.approx(sampled, abs=1e-7)
    d, p, q = world.segment_nearest(a, b)
    assert float(np.hypot(*(p - q))) == pytest.approx(d, abs=1e-12)
    assert float(mp.distance(p)) == pytest.approx(d, abs=1e-9)
    assert polyline_length(np.array([a, b])) == pytest.approx(0.2533, abs=1e-4)
