"""The ORCA and CBF baselines (executor/level2/orca.py, cbf.py) on hand-made scenes, no
PyBullet: the barrier rows against the barrier formula written out here, the QP's result
against its constraints and an independent solver, the unfiltered command where nothing is
near, the infeasible fallback and its event, ORCA's preferred velocity, the starboard rule,
and the mission loader's `avoidance: orca` / `cbf`."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from executor.level2.cbf import CbfPolicy, solve_filter
from executor.level2.deadlock import DEADLOCK_ACCEL_FRAC, collision_course, starboard_push
from executor.level2.policy import FleetView, PolicyContext, SensedObjects, make_policy, policy_names

DT = 1.0 / 60.0
DANGER, RADIUS, AMAX, VMAX, SENSE = 0.8, 0.3, 3.0, 4.0, 30.0


def _ctx(n: int, mission=None) -> PolicyContext:
    f = lambda x: np.full(n, x, float)                            # noqa: E731
    return PolicyContext(mission or SimpleNamespace(map=None), tuple(range(1, n + 1)), DT,
                         f(RADIUS), f(1.5), f(DANGER), f(AMAX), f(VMAX), f(SENSE))


def _scene(p, v, uo_p=(), uo_v=(), uo_r=0.5, controlled=None):
    """FleetView + SensedObjects: vehicles (all controlled members unless told), then UOs."""
    p, v = np.asarray(p, float), np.asarray(v, float)
    n = len(p)
    ctrl = np.ones(n, bool) if controlled is None else np.asarray(controlled, bool)
    up = np.asarray(uo_p, float).reshape(-1, 2)
    uv = np.asarray(uo_v, float).reshape(-1, 2)
    m = len(up)
    fleet = FleetView(0.0, p, v, None, ctrl, np.ones(n, bool), 0, np.zeros((n, n)))
    objs = SensedObjects(np.r_[np.arange(1, n + 1), 101 + np.arange(m)].astype(int),
                         np.vstack([p, up]), np.vstack([v, uv]),
                         np.r_[np.full(n, RADIUS), np.full(m, uo_r)],
                         np.r_[np.ones(n, bool), np.zeros(m, bool)],
                         np.r_[np.arange(n), -np.ones(m, int)].astype(np.intp),
                         np.r_[np.where(ctrl, np.arange(n), -1), -np.ones(m, int)].astype(np.intp))
    return fleet, objs


def _formula(dp, dv, Ds, A, gamma=1.0):
    """The double-integrator barrier written out in scalars: h = sqrt(2 A (d - Ds)) +
    dp.dv / d; dh/dt >= -gamma h^3 <=> -dp.du <= gamma h^3 d + |dv|^2 - (dp.dv)^2 / d^2 +
    A dp.dv / sqrt(2 A (d - Ds))."""
    d = math.hypot(*dp)
    pv = dp[0] * dv[0] + dp[1] * dv[1]
    root = math.sqrt(2.0 * A * (d - Ds))
    h = root + pv / d
    b = gamma * h ** 3 * d + (dv[0] ** 2 + dv[1] ** 2) - pv * pv / (d * d) + A * pv / root
    return h, b


def test_barrier_rows_match_the_formula_on_a_two_vehicle_scene() -> None:
    # two controlled members closing at 3 m/s, 2.5 m apart and 0.4 m off line; a UO beside
    p = [[0.0, 0.0], [2.5, 0.4]]
    v = [[2.0, 0.0], [-1.0, 0.1]]
    pol = CbfPolicy(_ctx(2))
    fleet, objs = _scene(p, v, uo_p=[[1.0, -2.0]], uo_v=[[0.0, 1.5]])
    ri, ra, rb, robj, rel, course = pol.rows(fleet, objs, np.array([0, 1]))
    a_i = 0.5 * AMAX                                         # BRAKE_SHARE x max_accel
    Ds_vv = max(DANGER + RADIUS, DANGER + RADIUS) + 0.10     # larger danger bound + margin
    Ds_vu = DANGER + 0.5 + 0.10                              # danger_i + UO radius + margin
    rows = {(int(i), int(objs.ids[j])): (a, b) for i, j, a, b in zip(ri, robj, ra, rb)}
    # member pair: A = a_i + a_j, the decentralised split a_i / (a_i + a_j) = 1/2 each
    for i, j in ((0, 1), (1, 0)):
        dp = np.subtract(p[i], p[j])
        dv = np.subtract(v[i], v[j])
        _, b = _formula(dp, dv, Ds_vv, 2 * a_i)
        d = math.hypot(*dp)
        a, bb = rows[(i, j + 1)]
        # rows are divided by d: a = -dp / d, b = share b_ij / d (1e-12: float64 rounding)
        assert np.allclose(a, -dp / d, rtol=0, atol=1e-12)
        assert bb == pytest.approx(0.5 * b / d, rel=1e-12, abs=1e-12)
    # the UO never reacts: A = a_i and vehicle 1 takes the whole constraint (share 1)
    for i in (0, 1):
        dp = np.subtract(p[i], [1.0, -2.0])
        dv = np.subtract(v[i], [0.0, 1.5])
        _, b = _formula(dp, dv, Ds_vu, a_i)
        d = math.hypot(*dp)
        if b / d < AMAX:                                     # rows that can bind are kept
            a, bb = rows[(i, 101)]
            assert bb == pytest.approx(b / d, rel=1e-12, abs=1e-12)
        else:
            assert (i, 101) not in rows
    assert rows, "the closing pair must give rows"
    assert course[[k for k, (i, j) in enumerate(zip(ri, robj)) if objs.ids[j] == 2][0]]


def test_qp_result_satisfies_every_row_and_matches_an_independent_solver() -> None:
    from scipy.optimize import minimize

    rng = np.random.default_rng(3)
    for trial in range(20):
        q = 3
        u_nom = rng.uniform(-2.0, 2.0, (q, 2))
        k = 6
        ri = rng.integers(0, q, k)
        ang = rng.uniform(0, 2 * np.pi, k)
        ra = np.column_stack([np.cos(ang), np.sin(ang)])
        rb = rng.uniform(-1.0, 1.0, k)
        u, inf = solve_filter(u_nom, ri, ra, rb, np.full(q, AMAX))
        for i in range(q):
            ks = ri == i
            if inf[i]:
                continue
            # every barrier row and the norm limit, to 1e-6 (DAQP's primal tolerance)
            assert np.all(ra[ks] @ u[i] <= rb[ks] + 1e-6)
            assert np.hypot(*u[i]) <= AMAX + 1e-6
            # the same QP by SLSQP (2 variables, the polygon rows written out again)
            ang_p = (2 * np.arange(16) + 1) * np.pi / 16
            G = np.vstack([ra[ks], np.column_stack([np.cos(ang_p), np.sin(ang_p)])])
            h = np.r_[rb[ks], np.full(16, AMAX * np.cos(np.pi / 16))]
            ref = minimize(lambda x, u0=u_nom[i]: np.sum((x - u0) ** 2), np.zeros(2), method="SLSQP",
                           constraints=[{"type": "ineq", "fun": lambda x, h=h, G=G: h - G @ x}],
                           options={"ftol": 1e-12, "maxiter": 200})
            if ref.success and np.all(G @ ref.x <= h + 1e-7):
                # SLSQP's own tolerance: 1e-5 on the minimiser
                assert np.allclose(u[i], ref.x, atol=1e-5), (trial, i, u[i], ref.x)


def test_filter_keeps_every_row_and_leaves_the_command_alone_when_nothing_is_near() -> None:
    pol = CbfPolicy(_ctx(3), deadlock=False)
    p = [[0.0, 0.0], [-3.0, 3.0], [-3.0, -3.0]]
    v = [[2.0, 0.0]] * 3
    u_nom = np.array([[0.3, -0.1], [0.2, 0.0], [-0.1, 0.4]])
    # a UO 40 m ahead (beyond sensing), one 8 m astern and receding: nothing can bind
    fleet, objs = _scene(p, v, uo_p=[[40.0, 0.0], [-11.0, 0.0]], uo_v=[[-1.0, 0.0], [-1.0, 0.0]])
    assert pol.filter(fleet, objs, u_nom.copy()) is None        # the command unchanged
    assert pol.last["rows"] == 0
    # a UO 5 m ahead of vehicle 1 closing at 3 m/s: only vehicle 1's command changes
    fleet, objs = _scene(p, v, uo_p=[[5.0, 0.2]], uo_v=[[-1.0, 0.0]])
    out = pol.filter(fleet, objs, u_nom.copy())
    assert out is not None and pol.last["qp"] == 1 and pol.last["infeasible"] == 0
    assert np.array_equal(out[1:], u_nom[1:])                  # exactly: not in the QP
    ri, ra, rb, *_ = pol.rows(fleet, objs, np.array([0, 1, 2]))
    assert np.all(ra[:, 0] * out[ri, 0] + ra[:, 1] * out[ri, 1] <= rb + 1e-6)
    assert np.hypot(*out[0]) <= AMAX + 1e-9
    assert out[0, 0] < u_nom[0, 0] - 1.0                       # it brakes (closing 3 m/s)


def test_infeasible_barrier_brakes_fully_and_reports_once_per_episode() -> None:
    pol = CbfPolicy(_ctx(1), deadlock=False)
    u_nom = np.array([[1.0, 0.0]])
    # a UO 1.45 m ahead closing at 4 m/s: no command inside the limit keeps h >= 0
    fleet, objs = _scene([[0.0, 0.0]], [[2.0, 0.0]], uo_p=[[1.45, 0.0]], uo_v=[[-2.0, 0.0]])
    out = pol.filter(fleet, objs, u_nom)
    assert pol.last["infeasible"] == 1
    # full braking along the line of centres, away from the UO (1e-12: float rounding)
    assert np.allclose(out[0], [-AMAX, 0.0], atol=1e-12)
    ev = pol.react(fleet, objs).events
    assert [(e["type"], e["vehicle"], e["object"], e["obstacle"]) for e in ev] == [
        ("cbf_infeasible", 1, 101, None)]
    pol.filter(fleet, objs, u_nom)                             # the same episode: no event
    assert pol.react(fleet, objs).events == []
    far, objs_far = _scene([[0.0, 0.0]], [[2.0, 0.0]], uo_p=[[20.0, 0.0]], uo_v=[[-2.0, 0.0]])
    assert pol.filter(far, objs_far, u_nom) is None            # episode over
    pol.filter(fleet, objs, u_nom)
    assert len(pol.react(fleet, objs).events) == 1             # a new episode


def test_cbf_keeps_the_map_clear() -> None:
    from formats.maps import Circle, Map

    mp = Map("m", (-50.0, -50.0, 50.0, 50.0), (0.0, 0.0), (10.0, 0.0),
             obstacles=(Circle((3.0, 0.0), 1.0),))
    pol = CbfPolicy(_ctx(1, SimpleNamespace(map=mp)), deadlock=False)
    fleet, objs = _scene([[0.0, 0.0]], [[2.0, 0.0]])
    out = pol.filter(fleet, objs, np.array([[1.0, 0.0]]))
    ri, ra, rb, robj, rel, _ = pol.rows(fleet, objs, np.array([0]))
    # the island's nearest point (2, 0) is a static object: row a = -(p - q) / d = (1, 0)
    k = int(np.flatnonzero(rel == 0)[0])
    assert np.allclose(ra[k], [1.0, 0.0], atol=1e-12) and robj[k] == -1
    assert out is not None and out[0] @ ra[k] <= rb[k] + 1e-6


def test_orca_returns_the_preferred_velocity_when_nothing_is_within_the_neighbour_distance() -> None:
    pol = make_policy("orca", _ctx(1))
    u_nom = np.array([[0.7, -0.2]])
    # the UO is 35 m away: beyond the neighbour distance (sensing range 30 m)
    fleet, objs = _scene([[0.0, 0.0]], [[2.0, 0.0]], uo_p=[[35.0, 0.0]], uo_v=[[-1.0, 0.0]])
    assert pol.filter(fleet, objs, u_nom) is None              # u_nom kept, bit for bit
    got = pol.sim.get_agent_velocity(pol._agent[1]).to_tuple()
    pref = (np.array([2.0, 0.0]) + u_nom[0] * DT).astype(np.float32)
    assert got == (float(pref[0]), float(pref[1]))             # RVO2 works in float32
    assert pol.sim.get_agent_num_agent_neighbors(pol._agent[1]) == 0
    # 5 m ahead and closing at 3 m/s: ORCA changes the velocity, within max_accel
    fleet, objs = _scene([[0.0, 0.0]], [[2.0, 0.0]], uo_p=[[5.0, 0.0]], uo_v=[[-1.0, 0.0]])
    out = pol.filter(fleet, objs, u_nom)
    assert out is not None and np.hypot(*out[0]) <= AMAX * (1 + 1e-12)
    assert out[0, 0] < 0.0                                     # it slows down


def test_orca_agents_follow_the_sensed_objects() -> None:
    pol = make_policy("orca", _ctx(2))
    u = np.zeros((2, 2))
    fleet, objs = _scene([[0.0, 0.0], [0.0, 5.0]], [[1.0, 0.0]] * 2, uo_p=[[6.0, 0.0]],
                         uo_v=[[-1.0, 0.0]])
    pol.filter(fleet, objs, u)
    assert len(pol._agent) == 3 and pol.sim.get_num_agents() == 3
    # the UO is gone and vehicle 2 is no longer controlled (a passive agent): one agent parked
    fleet2, objs2 = _scene([[0.0, 0.0], [0.0, 5.0]], [[1.0, 0.0]] * 2, controlled=[True, False])
    pol.filter(fleet2, objs2, u)
    assert pol.sim.get_num_agents() == 3
    assert pol._mode[pol._agent[101]][0] == 0 and pol._mode[pol._agent[2]][0] == 1
    assert pol.sim.get_agent_position(pol._agent[101]).x > 1e5
    # it comes back: the same agent again
    pol.filter(fleet, objs, u)
    assert pol.sim.get_num_agents() == 3 and pol._mode[pol._agent[101]][0] == 1


def test_starboard_rule_on_a_head_on_course() -> None:
    dp = np.array([[-6.0, 0.0], [-6.0, 3.0], [6.0, 0.0]])     # ahead, abeam-ish, astern
    dv = np.array([[3.0, 0.0], [3.0, 0.0], [3.0, 0.0]])
    on = collision_course(dp, dv, np.full(3, 1.4), 3.0)
    assert on.tolist() == [True, False, False]
    push = starboard_push(1, np.zeros(3, np.intp), dv, on, np.array([AMAX]))
    # moving +x towards it: starboard is -y, DEADLOCK_ACCEL_FRAC x max_accel
    assert np.allclose(push[0], [0.0, -DEADLOCK_ACCEL_FRAC * AMAX], atol=1e-12)


@pytest.mark.parametrize("mode", ["orca", "cbf"])
def test_mission_loader_accepts_the_baselines(tmp_path, mode: str) -> None:
    from formats.mission import AVOIDANCE_MODES, load_mission

    root = __import__("pathlib").Path(__file__).resolve().parents[2]
    f = tmp_path / "m.yaml"
    f.write_text(f"name: m\nmap: {root / 'maps/scenarios/open.yaml'}\navoidance: {mode}\n"
                 "vehicles: [{id: 1}, {id: 2}]\nformation:\n  reference: {1: [0, 0], 2: [-3, 0]}\n"
                 "  topology: ['1->2']\n  reference_vehicle: 1\n")
    m = load_mission(f)
    assert m.avoidance == mode and mode in AVOIDANCE_MODES and mode in policy_names()
    assert make_policy(mode, _ctx(2, m)).name == mode
