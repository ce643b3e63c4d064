"""Route planning with real OMPL and FCL: clearance (checked analytically at <= 1 cm), optimality
against analytic shortest routes, straight legs, determinism, and failure reporting."""

from __future__ import annotations

import hashlib
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formats.errors import PlanningError
from formats.maps import Box, Circle, Map, load_map
from planner.centring import PREFERRED_LENGTH_RATIO
from planner.route import PLANNERS, RouteResult, plan_route, polyline_length

ROOT = Path(__file__).resolve().parents[2]
MAZE = ROOT / "maps" / "maze.yaml"

#: One disc between start and goal: the shortest route is tangent - arc - tangent.
DISC = Map(name="disc", bounds=(-5.0, -10.0, 25.0, 10.0), start=(0.0, 0.0), goal=(20.0, 0.0),
           obstacles=(Circle((10.0, 0.0), 2.0),))


def around_disc_length(clearance_m: float) -> float:
    """Exact shortest length [m] from (0,0) to (20,0) around DISC's inflated circle."""
    r, d = 2.0 + clearance_m, 10.0
    alpha = math.acos(r / d)
    return 2.0 * math.sqrt(d * d - r * r) + r * (math.pi - 2.0 * alpha)


def dense_min_distance(mp: Map, pts: np.ndarray, spacing_m: float = 0.01) -> float:
    """Analytic minimum obstacle distance [m] over the polyline sampled every <= spacing_m."""
    best = math.inf
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / spacing_m)) + 1)
        s = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        best = min(best, float(mp.distance(s).min()))
    return best


def check_route(mp: Map, r: RouteResult, clearance_m: float) -> None:
    assert r.points.shape[1] == 2
    assert np.array_equal(r.points[0], np.asarray(mp.start, float))
    assert np.array_equal(r.points[-1], np.asarray(mp.goal, float))
    for v in mp.via:  # via points are route vertices, in order
        assert np.any(np.all(r.points == np.asarray(v, float), axis=1))
    assert r.length_m == pytest.approx(polyline_length(r.points), abs=1e-9)
    # no leg ever comes closer than the required clearance, 1 cm sampling
    d = dense_min_distance(mp, r.points)
    assert d >= clearance_m
    assert r.min_clearance_m >= clearance_m
    assert r.min_clearance_m == pytest.approx(d, abs=1e-4)  # continuous value vs sampled


@pytest.mark.parametrize("planner", PLANNERS)
def test_every_planner_near_exact_around_a_disc(planner: str) -> None:
    r = plan_route(DISC, 0.8, planner=planner, time_limit_s=0.5, seed=1)
    check_route(DISC, r, 0.8)
    exact = around_disc_length(0.8)
    # a polyline outside the inflated disc is never shorter than the geodesic; goal <= 1.01x
    assert exact - 1e-6 <= r.length_m <= 1.01 * exact
    assert r.planner == planner


def test_maze_route_keeps_clearance_and_budget() -> None:
    mp = load_map(MAZE)
    r = plan_route(mp, 0.8, seed=0)
    check_route(mp, r, 0.8)
    assert r.escalations == 0 and r.budget_s == 1.0  # found at the default budget
    # (its wall time is measured by bench/plan_bench.py, "route time against its budget")
    # bench/plan_bench.py: exact shortest (visibility graph) on maze.yaml at 0.8 m is 105.07 m
    # (a lower bound); the route must be within the 1.01x goal (hard-coded for speed)
    assert r.length_m <= 1.01 * 105.07


def test_small_time_budget_is_respected() -> None:
    mp = load_map(MAZE)
    r = plan_route(mp, 0.8, seed=1, time_limit_s=0.25)
    check_route(mp, r, 0.8)
    # the 0.25 s budget is the one used (no escalation: a route exists within it); its
    # wall time is measured by bench/plan_bench.py, "route time against its budget"
    assert r.escalations == 0 and r.budget_s == 0.25
    assert r.length_m <= 1.02 * 105.07


def test_mixed_obstacles_with_via() -> None:
    mp = Map(name="mixed", bounds=(0.0, 0.0, 40.0, 30.0), start=(2.0, 2.0), goal=(38.0, 28.0),
             via=((20.0, 26.0),),
             obstacles=(Circle((10.0, 12.0), 3.0), Box((20.0, 16.0), (14.0, 2.0), 20.0),
                        Box((30.0, 24.0), (2.0, 8.0), 0.0)))
    r = plan_route(mp, 1.0, seed=2, time_limit_s=0.6)
    check_route(mp, r, 1.0)


def test_straight_legs_returned_exactly() -> None:
    mp = Map(name="open", bounds=(0.0, 0.0, 50.0, 50.0), start=(5.0, 5.0), goal=(45.0, 5.0),
             via=((25.0, 40.0),), obstacles=(Circle((25.0, 10.0), 3.0),))
    r = plan_route(mp, 0.8)
    assert np.array_equal(r.points, np.array([[5.0, 5.0], [25.0, 40.0], [45.0, 5.0]]))
    assert r.escalations == 0 and r.budget_s == 1.0


def test_paper_map_route_is_table_v() -> None:
    # paper Table V: (6,6) (22,45) (45,80) (81,80) (81,24) (56,6), 206.8 m
    mp = load_map(ROOT / "maps" / "paper.yaml")
    r = plan_route(mp, 0.9, preferred_clearance_m=4.6)
    table_v = np.array([[6, 6], [22, 45], [45, 80], [81, 80], [81, 24], [56, 6]], dtype=float)
    assert r.points.shape == table_v.shape
    assert np.max(np.hypot(*(r.points - table_v).T)) <= 0.5
    assert r.length_m == pytest.approx(206.8, abs=0.1)


def test_preferred_clearance_kept_when_cheap() -> None:
    plain = plan_route(DISC, 0.8, seed=0, time_limit_s=0.5)
    assert plain.min_clearance_m < 0.81  # the shortest route hugs the disc
    # at 1.2 m the detour costs 1.2 % (< PREFERRED_LENGTH_RATIO 1.03): centring keeps it
    # within 6 cm (its segments are ~1 m chords between vertices pushed out to 1.2 m:
    # 4 cm sagitta, plus CENTRE_MERGE_TOL_M)
    pref = plan_route(DISC, 0.8, seed=0, time_limit_s=0.5, preferred_clearance_m=1.2)
    check_route(DISC, pref, 0.8)
    assert pref.min_clearance_m >= 1.2 - 0.06
    assert pref.length_m <= 1.01 * around_disc_length(1.2)
    # at 3 m it costs 8.5 %: centring stops at the length cap, with what room that buys
    far = plan_route(DISC, 0.8, seed=0, time_limit_s=0.5, preferred_clearance_m=3.0)
    check_route(DISC, far, 0.8)
    assert far.length_m <= PREFERRED_LENGTH_RATIO * plain.length_m + 1e-6
    assert 1.1 <= far.min_clearance_m < 3.0


def test_deterministic_in_process() -> None:
    mp = load_map(MAZE)
    a = plan_route(mp, 0.8, seed=5)
    b = plan_route(mp, 0.8, seed=5)
    # the work budget, not the clock, ended OMPL (it normally uses ~60 % of its time share)
    assert a.deterministic and b.deterministic
    assert a.points.tobytes() == b.points.tobytes()


def _route_digest_subprocess(seed: int) -> str:
    code = ("import hashlib, sys; from formats.maps import load_map; from planner.route import plan_route; "
            f"r = plan_route(load_map({str(MAZE)!r}), 0.8, seed={seed}); "
            "print(hashlib.sha256(r.points.tobytes()).hexdigest(), r.deterministic)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    digest, det = out.stdout.strip().splitlines()[-1].split()
    return digest, det == "True"


def test_deterministic_across_processes() -> None:
    mp = load_map(MAZE)
    r = plan_route(mp, 0.8, seed=7)
    here = hashlib.sha256(r.points.tobytes()).hexdigest()
    runs = [_route_digest_subprocess(7) for _ in range(2)]
    if not (r.deterministic and all(det for _, det in runs)):
        # the wall-clock safety stop (2x the budget) fired on an overloaded machine: the work
        # budget, not the clock, is what makes routes reproducible, so there is nothing to compare
        pytest.skip("machine too loaded: OMPL was stopped by the wall-clock cap")
    assert [d for d, _ in runs] == [here, here]


def test_walled_off_goal_raises_one_line() -> None:
    ring = (Box((20.0, 24.0), (10.0, 2.0)), Box((20.0, 16.0), (10.0, 2.0)),
            Box((16.0, 20.0), (2.0, 10.0)), Box((24.0, 20.0), (2.0, 10.0)))
    mp = Map(name="walled", bounds=(0.0, 0.0, 40.0, 40.0), start=(2.0, 2.0), goal=(20.0, 20.0),
             obstacles=ring)
    with pytest.raises(PlanningError) as err:
        plan_route(mp, 0.8, time_limit_s=0.2)
    msg = str(err.value)
    assert "\n" not in msg
    # the raster proves it at once: no escalation, and no narrowest place to name
    assert msg == ("no collision-free route from (2,2) to (20,20): obstacles close every way, "
                   "the route needs 0.80 m (tried up to 0.2 s with planner bitstar)")
    assert err.value.where is None


def test_waypoint_too_close_for_the_clearance() -> None:
    mp = Map(name="tight", bounds=(0.0, 0.0, 40.0, 40.0), start=(2.0, 2.0), goal=(20.0, 20.0),
             obstacles=(Circle((20.0, 22.0), 1.0),))  # goal 1.0 m from the circle
    with pytest.raises(PlanningError, match=r"waypoint \(20,20\) is 1.00 m from an obstacle"):
        plan_route(mp, 1.5)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="unknown planner"):
        plan_route(DISC, 0.8, planner="prmstar")
    with pytest.raises(ValueError):
        plan_route(DISC, 0.0)


def test_repair_fixes_a_corner_cutting_path() -> None:
    """A raw path whose vertices keep 0.8 m but whose segments cut the inflated disc (as
    OMPL's discrete motion checks allow) is repaired, not accepted."""
    from planner.collision import CollisionWorld
    from planner.route import _repair

    world = CollisionWorld(DISC)
    raw = np.array([[0.0, 0.0], [10.0, 2.85], [20.0, 0.0]])  # vertex 0.85 m from the disc
    assert dense_min_distance(DISC, raw) < 0.75              # segments come 0.74 m close
    fixed = _repair(world, raw, 0.8)
    assert fixed is not None and len(fixed) > len(raw)
    assert dense_min_distance(DISC, fixed) >= 0.8
    assert np.array_equal(fixed[0], raw[0]) and np.array_equal(fixed[-1], raw[-1])


def test_narrow_gap_off_the_straight_line() -> None:
    """A wall with a gap only 0.2 m wider than twice the clearance, away from the straight
    line: OMPL must find it, and the route keeps the clearance through it."""
    c, gap = 1.05, 2.3
    lo, hi = 30.0 - gap / 2, 30.0 + gap / 2
    mp = Map(name="gap", bounds=(0.0, 0.0, 40.0, 40.0), start=(5.0, 10.0), goal=(35.0, 10.0),
             obstacles=(Box((20.0, lo / 2), (1.0, lo)), Box((20.0, (hi + 40.0) / 2), (1.0, 40.0 - hi))))
    r = plan_route(mp, c, seed=0)
    check_route(mp, r, c)
    # shortest route through the gap's inflated corners is about 2 x hypot(15, 20) = 50 m
    assert 50.0 <= r.length_m <= 1.02 * 50.0
