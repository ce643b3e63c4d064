"""The shipped maps end to end (real OMPL route, real FCL validation): the paper reconstruction
meets Table V and the Sec. IV-B switch windows, the canal is passed in single file, and every
schedule is collision-free by an independent analytic check of its curvilinear slots and of
the executor's closed loop, written here."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from formats.maps import load_map
from formats.mission import paper_mission
from formats.path import RoutePath
from formats.schedule import dump_schedule, load_schedule
from planner.api import plan_report

MAPS = Path(__file__).resolve().parents[2] / "maps"
TABLE_V = np.array([(6, 6), (22, 45), (45, 80), (81, 80), (81, 24), (56, 6)], dtype=float)
V_REF = 2.058  # 4 knots (paper Sec. IV-B)

pytestmark = pytest.mark.scenario


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """Plan every shipped map once; keep the report and the schedule as written to disk."""
    out = {}
    d = tmp_path_factory.mktemp("sched")
    for name in ("paper", "maze", "canal"):
        mp = load_map(MAPS / f"{name}.yaml")
        rep = plan_report(mp, paper_mission(mp), seed=0)
        f = d / f"{name}.schedule.yaml"
        dump_schedule(rep.schedule, f)
        out[name] = (mp, rep, load_schedule(f))
    return out


def _dist_to_polyline(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0, 1)
    c = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - c, axis=-1).min(axis=1)


def executor_motion(sch, rep):
    """(K, N, 2) where the executor puts every vehicle at every control step: its nominal plan
    (executor.runtime.nominal_plan) and the closed loop that flies it (planner/closed_loop.py,
    held to the executor by tests/planner/test_closed_loop.py)."""
    from executor.runtime import nominal_plan
    from planner.closed_loop import fly_mission

    m = rep.mission
    plan = nominal_plan(m, sch, float(m.duration_s))
    k = int(np.searchsorted(plan.t, plan.t_assembled + plan.t_arrive + 5.0)) + 1
    nominal = plan.ref_p[:k, None, :] + plan.slot[:k]
    return nominal, fly_mission(m, sch, plan, steps=k).p


def independent_positions(sch, ids, rv, step=0.05):
    """Scheduled positions recomputed from the file, by the definition of docs/design.md:
    the smooth path's point at sigma + along, moved by cross along its left normal (straight
    along the end tangents beyond the path), offsets blended at route_s(sigma)."""
    path = RoutePath.build(np.asarray(sch.route), sch.corner_radius_m, sch.corners)
    sig = np.arange(0.0, path.length + step, step).clip(max=path.length)
    s = path.route_s(sig)
    offs = sch.offsets_at(s)  # (K, N, 2)
    k_rv = list(sch.ids).index(rv)
    rel = offs - offs[:, k_rv:k_rv + 1]
    q = sig[:, None] + rel[..., 0]
    qc = np.clip(q, 0.0, path.length)
    h = path.heading(qc)
    tang = np.stack([np.cos(h), np.sin(h)], -1)
    norm = np.stack([-np.sin(h), np.cos(h)], -1)
    pos = path.position(qc) + (q - qc)[..., None] * tang + rel[..., 1:2] * norm
    return path, sig, s, pos


@pytest.mark.parametrize("name", ["paper", "maze", "canal"])
def test_schedule_collision_free_by_independent_check(planned, name):
    mp, rep, sch = planned[name]
    assert sch.validation.collision_free is True
    # segments cover [0, length] without gaps (docs/formats.md)
    assert sch.segments[0].s_start == 0.0
    assert math.isclose(sch.segments[-1].s_end, sch.length_m, abs_tol=1e-6)
    assert all(a.s_end == b.s_start for a, b in zip(sch.segments, sch.segments[1:]))
    assert all(g.reason for g in sch.segments if g.formation != "reference")
    mission = rep.mission
    rd = np.array([mission.vehicle(i).danger_radius for i in sch.ids])
    r = np.array([mission.vehicle(i).radius for i in sch.ids])
    _, _, _, pos = independent_positions(sch, sch.ids, rep.result.reference_vehicle)
    nominal, closed = executor_motion(sch, rep)
    xmin, ymin, xmax, ymax = mp.bounds

    def margin(p):                     # exact analytic signed distance, not FCL; and bounds
        bound = np.minimum.reduce([p[..., 0] - xmin, xmax - p[..., 0], p[..., 1] - ymin,
                                   ymax - p[..., 1]])
        return np.minimum(mp.distance(p), bound) - rd[None]

    for p in (pos, nominal):
        assert margin(p).min() >= -1e-6, f"a danger disc overlaps an obstacle by {-margin(p).min():.3f} m"
    # the closed loop keeps the tracking margin on top (planner/scheduling.py)
    assert margin(closed).min() >= 0.05 - 1e-6
    # the recorded minima are the sweep's, at every control step: exact
    assert sch.validation.min_clearance_m == pytest.approx(margin(nominal).min(), abs=1e-4)
    assert sch.validation.closed_loop_min_clearance_m == pytest.approx(margin(closed).min(), abs=1e-4)
    # no two vehicles within their danger-entry distance, through every transition
    n = pos.shape[1]
    iu = np.triu_indices(n, 1)
    need = np.maximum(rd[:, None] + r[None], rd[None] + r[:, None])[iu]
    for p in (nominal, closed):
        d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
        assert (d[:, iu[0], iu[1]] - need).min() >= 0.0


def test_paper_route_is_table_v(planned):
    _, rep, sch = planned["paper"]
    route = np.asarray(sch.route)
    # the route equals Table V within 0.5 m (both ways)
    assert _dist_to_polyline(route, TABLE_V).max() <= 0.5
    assert _dist_to_polyline(TABLE_V, route).max() <= 0.5
    assert sch.length_m == pytest.approx(206.8, abs=0.5)  # paper Sec. IV-B


def test_paper_switch_windows(planned):
    _, rep, sch = planned["paper"]
    path = rep.result.path
    wins = [g for g in sch.segments if g.formation != "reference"]
    assert len(wins) == 2
    t = [(float(path.sigma_at(g.s_start)) / V_REF, float(path.sigma_at(g.s_end)) / V_REF) for g in wins]
    # paper Sec. IV-B: intermediate formations during t = 24-36 s and 80-92 s; each end within 3 s
    for (t0, t1), (p0, p1) in zip(t, [(24.0, 36.0), (80.0, 92.0)]):
        assert abs(t0 - p0) <= 3.0 and abs(t1 - p1) <= 3.0, t
    # the windows in s (route arc length) are where the map's passages put them: s = 49.9-74.0
    # and 165.8-190.9 m (docs/validation.md), within 0.5 m; in time within 1 s of 24.2-36.0 s
    # and 79.9-92.0 s (the corners' spirals shorten the smooth path by ~1 m before the canal)
    for g, (a, b) in zip(wins, [(49.9, 74.0), (165.8, 190.9)]):
        assert abs(g.s_start - a) <= 0.5 and abs(g.s_end - b) <= 0.5
    for (t0, t1), (p0, p1) in zip(t, [(24.2, 36.0), (79.9, 92.0)]):
        assert abs(t0 - p0) <= 1.0 and abs(t1 - p1) <= 1.0, t
    # passage 1 needs only a lateral change (Fig. 7 B), passage 2 a longitudinal one (Fig. 7 C)
    assert wins[0].formation == "lateral-2.0"
    assert wins[1].formation == "single-file"
    # the second window contains the corner at (81, 24)
    s_corner = float(np.sum(np.linalg.norm(np.diff(TABLE_V[:5], axis=0), axis=1)))
    assert wins[1].s_start < s_corner < wins[1].s_end


def test_canal_passed_in_single_file(planned):
    mp, rep, sch = planned["canal"]
    path, sig, s, pos = independent_positions(sch, sch.ids, 2)
    in_canal = ((pos[..., 0] >= 32.0 - 0.8) & (pos[..., 0] <= 48.0 + 0.8)).any(axis=1)
    assert in_canal.any()
    offs = sch.offsets_at(s[in_canal])
    # while any vehicle is within a danger radius of the banks, all hold one lane (y = 0) ...
    assert np.abs(offs[..., 1]).max() <= 1e-9
    # ... 2 m apart (paper Sec. IV-B: intermediate spacings 2 m)
    xs = np.sort(offs[..., 0], axis=1)
    assert np.allclose(np.diff(xs, axis=1), 2.0, atol=1e-9)
    assert [g.formation for g in sch.segments] == ["reference", "single-file", "reference"]


def test_maze_route_is_non_trivial(planned):
    mp, rep, sch = planned["maze"]
    straight = math.dist(mp.start, mp.goal)
    assert len(sch.route) >= 4
    assert sch.length_m > 1.2 * straight
    assert rep.route.min_clearance_m >= rep.route_clearance_m - 1e-6


def test_same_seed_same_bytes(planned):
    mp, rep, sch = planned["paper"]
    again = plan_report(mp, paper_mission(mp), seed=0)
    assert dump_schedule(again.schedule) == dump_schedule(rep.schedule)


def test_corners_keep_the_route_clearance():
    # a left turn around a block whose corner is 1.2 m from both legs: the route keeps the
    # required 1.05 m, a 2.5 m circular fillet would pass 0.66 m from the block's corner
    # (less than the RV's danger radius); the planner's corner there is small enough for
    # its curve to keep 1.05 m (tests/conftest.py checks every plan's path every 1 cm)
    from formats.maps import Box, Map

    mp = Map(name="turn", bounds=(-5.0, -10.0, 30.0, 30.0), start=(0.0, 0.0), goal=(20.0, 25.0),
             via=((20.0, 0.0),), obstacles=(Box((10.0, 13.1), (17.6, 23.8)),))
    rep = plan_report(mp, paper_mission(mp), seed=0)
    sch = rep.schedule
    assert sch.corners is not None and len(sch.corners) == len(sch.route) - 2
    assert max(r for r, _ in sch.corners) < 2.5
    from tests.path_check import path_clearance_m

    assert path_clearance_m(sch, mp) >= rep.route_clearance_m - 1e-4
    assert sch.validation.collision_free and sch.validation.min_clearance_m >= 0.0
    _, _, _, pos = independent_positions(sch, sch.ids, rep.result.reference_vehicle)
    assert (mp.distance(pos) - 0.8).min() >= -1e-6
