"""Last-resort evasion (executor/level2/evasion.py): small scenes, and the compiled
trigger and choice against the plain definitions of reference_kernels.py. No PyBullet."""

from __future__ import annotations

import numpy as np
import pytest

import tests.level2.reference_kernels as ref
from executor.level2.evasion import EVADE_HORIZON_S, EVADE_MARGIN_M, evasion_accel
from tests.level2.reference_kernels import clearance, closest_approach

DANGER, RADIUS, UO_R, AMAX, VMAX, DT = 0.8, 0.5, 0.5, 3.0, 4.0, 1 / 60


def _call(p, v, p_obj, v_obj, obj_radius, obj_vehicle, controlled=None, evading=None):
    n = len(p)
    return evasion_accel(np.asarray(p, float), np.asarray(v, float),
                         np.ones(n, bool) if controlled is None else controlled,
                         np.full(n, DANGER), np.full(n, AMAX), np.full(n, VMAX),
                         np.asarray(p_obj, float), np.asarray(v_obj, float),
                         np.asarray(obj_radius, float), np.asarray(obj_vehicle, np.intp),
                         evading=evading, dt=DT)


def _fly(p, v, uo_p, uo_v, steps, pull=0.0):
    """Vehicles + UOs at constant velocity; the evasion re-evaluated every step. Vehicles
    that do not evade keep their velocity, or with ``pull`` > 0 are pulled back to where they
    started by a PD law (gains ``pull``, per axis within max_accel). Returns the smallest
    vehicle-UO and vehicle-vehicle centre distances [m], the steps spent evading and the
    evasions started."""
    p, v = np.array(p, float), np.array(v, float)
    home = p.copy()
    uo_p, uo_v = np.array(uo_p, float), np.array(uo_v, float)
    n, m = len(p), len(uo_p)
    dmin_uo = dmin_vv = np.inf
    evading = np.zeros(n, bool)
    n_ev = starts = 0
    for _ in range(steps):
        a = _call(p, v, np.vstack([p, uo_p]), np.vstack([v, uo_v]),
                  np.r_[np.full(n, RADIUS), np.full(m, UO_R)], np.r_[np.arange(n), -np.ones(m)],
                  evading=evading)
        starts += int((~np.isnan(a[:, 0]) & ~evading).sum())
        evading = ~np.isnan(a[:, 0])
        n_ev += int(evading.sum())
        a = np.where(evading[:, None], a,
                     np.clip(-pull * (p - home) - pull * v, -AMAX, AMAX) if pull else 0.0)
        p = p + v * DT + 0.5 * a * DT * DT
        v = v + a * DT
        uo_p = uo_p + uo_v * DT
        dmin_uo = min(dmin_uo, float(np.linalg.norm(p[:, None] - uo_p[None], axis=-1).min()))
        if n > 1:
            dd = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(n) * 1e9
            dmin_vv = min(dmin_vv, float(dd.min()))
    return dmin_uo, dmin_vv, n_ev, starts


def test_closest_approach_matches_the_formula() -> None:
    # the measuring tool of these tests (reference_kernels.closest_approach) on known cases
    d = np.array([[4.0, 0.3], [4.0, 0.3], [-1.0, 0.0]])
    w = np.array([[-2.0, 0.0], [-2.0, 0.0], [-1.0, 0.0]])          # closing, closing, receding
    ts, dm = closest_approach(d, w, 1.0)
    np.testing.assert_allclose(ts, [1.0, 1.0, 0.0], atol=1e-12)      # clipped to the horizon
    np.testing.assert_allclose(dm, [np.hypot(2.0, 0.3), np.hypot(2.0, 0.3), 1.0], atol=1e-12)
    ts, dm = closest_approach(d[:1], w[:1], 3.0)
    np.testing.assert_allclose([ts[0], dm[0]], [2.0, 0.3], atol=1e-12)


def test_no_threat_no_evasion() -> None:
    p, v = [[0.0, 0.0]], [[2.0, 0.0]]
    # a UO 3 m to the side moving in parallel, one far ahead, one receding behind
    p_obj = [[0.0, 0.0], [0.0, 3.0], [30.0, 0.0], [-2.0, 0.0]]
    v_obj = [[2.0, 0.0], [2.0, 0.0], [-1.5, 0.0], [0.0, 0.0]]
    a = _call(p, v, p_obj, v_obj, [RADIUS, UO_R, UO_R, UO_R], [0, -1, -1, -1])
    assert np.isnan(a).all()                        # itself (row 0) ignored, nothing closing


@pytest.mark.parametrize("speed", [1.5, 3.0, 5.0])
def test_head_on_uo_is_kept_out_of_the_danger_area(speed: float) -> None:
    """A vehicle at rest, a UO coming straight at it (0.05 m off centre) from 10 m, with
    nothing else to steer the vehicle: the evasion alone keeps the UO out of the danger
    disc (bound 1.3 m) with its margin, to within 0.03 m (10 samples over the horizon)."""
    bound = DANGER + UO_R
    dmin, _, n_ev, starts = _fly([[0.0, 0.0]], [[0.0, 0.0]], [[10.0, 0.05]], [[-speed, 0.0]],
                                 int(12.0 / speed / DT))
    assert n_ev > 0 and starts == 1                     # one evasion, no flicker
    assert dmin >= bound + EVADE_MARGIN_M - 0.03
    a = _call([[0.0, 0.0]], [[0.0, 0.0]], [[0.0, 0.0], [1.2 + speed, 0.05]],
              [[0.0, 0.0], [-speed, 0.0]], [RADIUS, UO_R], [0, -1])
    assert 0.0 < np.linalg.norm(a[0]) <= AMAX + 1e-9


def test_evasion_does_not_dodge_into_a_neighbour() -> None:
    """The UO passes just left of vehicle 0, whose neighbour sits 1.6 m to its right; the
    straight dodge to the right would enter the neighbour's danger disc."""
    bound_vv = DANGER + RADIUS
    p = [[0.0, 0.0], [0.0, -1.6]]
    dmin_uo, dmin_vv, n_ev, _ = _fly(p, np.zeros((2, 2)), [[8.0, 0.4]], [[-3.0, 0.0]], 300)
    assert n_ev > 0
    assert dmin_uo >= DANGER + UO_R + EVADE_MARGIN_M - 0.03
    assert dmin_vv >= bound_vv


def test_only_controlled_vehicles_evade_and_the_hold_band_widens_the_trigger() -> None:
    bound = DANGER + UO_R
    p, v = [[0.0, 0.0]], [[0.0, 0.0]]
    # closest approach 1.47 m: above bound + margin (1.40), below it + the hold band (1.50)
    p_obj, v_obj = [[0.0, 0.0], [3.0, bound + 0.17]], [[0.0, 0.0], [-3.0, 0.0]]
    args = (p, v, p_obj, v_obj, [RADIUS, UO_R], [0, -1])
    assert np.isnan(_call(*args)).all()
    assert not np.isnan(_call(*args, evading=np.array([True]))).any()
    close = (p, v, [[0.0, 0.0], [3.0, 0.2]], v_obj, [RADIUS, UO_R], [0, -1])
    assert not np.isnan(_call(*close)).any()
    assert np.isnan(_call(*close, controlled=np.array([False]))).all()


def test_output_command_applies_override_and_evasion_rows() -> None:
    from executor.control.coupling import Coupling
    from executor.level2.stage import Level2Output

    n = 3
    cp = Coupling((1, 2, 3), np.zeros((n, n)), np.ones(n), 0)
    ev = np.full((n, 2), np.nan)
    ev[1] = [0.0, 3.0]
    ov = np.full((n, 2), np.nan)
    ov[2] = [-1.0, 0.0]
    o = Level2Output(cp, 0, np.array([True, True, False]), ov, np.zeros(0, np.int64),
                     np.zeros((0, 9)), np.zeros(0, bool), [], ("rv", "nrv", "nrv"),
                     np.zeros(n, bool), np.ones(n, bool), np.zeros(0), evade_accel=ev)
    over = o.overrides()
    u = np.where(np.isnan(over[:, :1]), 0.5, over)        # what the control stage applies
    np.testing.assert_array_equal(u, [[0.5, 0.5], [0.0, 3.0], [-1.0, 0.0]])


@pytest.mark.parametrize("speed", [0.3, 1.0])
def test_evasion_does_not_flicker_against_a_controller_pulling_back(speed: float) -> None:
    """A slow UO passes 0.8 m beside a vehicle whose own (PD) control pulls it back home,
    i.e. towards the UO, whenever it does not evade. Past the closest approach the UO no
    longer closes in; the hold band keeps the evasion on there (measured: 3-5 starts at
    0.3-1.0 m/s; requiring the object to close in also when holding: 50-200, one every
    few steps) and the margin holds within 0.01 m."""
    bound = DANGER + UO_R
    dmin, _, _, starts = _fly([[0.0, 0.0]], [[0.0, 0.0]], [[6.0, 0.8]], [[-speed, 0.0]],
                              int(14.0 / speed / DT), pull=4.0)
    assert 1 <= starts <= 8
    assert dmin >= bound + EVADE_MARGIN_M - 0.01


def test_a_side_step_under_way_is_left_alone_and_one_into_an_object_is_caught() -> None:
    """A UO 0.6 m off the vehicle's line, 3 m ahead, closing at 3 m/s: at constant velocity it
    enters the danger disc. A side-step away from it under way at max_accel keeps the margin
    (no evasion); no acceleration, or one towards the UO, does not (evasion)."""
    p, v = [[0.0, 0.0]], [[0.0, 0.0]]
    p_obj, v_obj = [[0.0, 0.0], [3.0, 0.6]], [[0.0, 0.0], [-3.0, 0.0]]
    args = (p, v, p_obj, v_obj, [RADIUS, UO_R], [0, -1])
    n = len(p)

    def with_a(a_now):
        return evasion_accel(np.asarray(p, float), np.asarray(v, float), np.ones(n, bool),
                             np.full(n, DANGER), np.full(n, AMAX), np.full(n, VMAX),
                             np.asarray(p_obj, float), np.asarray(v_obj, float),
                             np.array([RADIUS, UO_R]), np.array([0, -1]), dt=DT,
                             a_now=np.asarray(a_now, float))

    assert not np.isnan(_call(*args)).any()
    assert np.isnan(with_a([[0.0, -AMAX]])).all()          # dodging away already
    towards = with_a([[0.0, AMAX]])
    assert not np.isnan(towards).any()
    tg = np.linspace(0.01, EVADE_HORIZON_S, 100)
    d, w, b = np.array([[3.0, 0.6]]), np.array([[-3.0, 0.0]]), np.array([DANGER + UO_R])
    assert clearance(np.array([[0.0, AMAX]]), d, w, b, tg)[0] < 0.0       # would enter
    assert clearance(towards, d, w, b, tg)[0] >= EVADE_MARGIN_M - 0.01    # the evasion won't


def test_objects_beyond_the_sensing_range_are_unknown() -> None:
    """A 60 m/s UO on a collision course 40 m out: within the 1 s horizon, but beyond a 30 m
    sensing range the vehicle cannot know it."""
    p, v = np.zeros((1, 2)), np.zeros((1, 2))
    p_obj, v_obj = np.array([[0.0, 0.0], [40.0, 0.0]]), np.array([[0.0, 0.0], [-60.0, 0.0]])
    args = (p, v, np.ones(1, bool), np.full(1, DANGER), np.full(1, AMAX), np.full(1, VMAX),
            p_obj, v_obj, np.array([RADIUS, UO_R]), np.array([0, -1]))
    assert not np.isnan(evasion_accel(*args, dt=DT)).any()
    assert np.isnan(evasion_accel(*args, dt=DT, sensing_range=np.array([30.0]))).all()
    assert not np.isnan(evasion_accel(*args, dt=DT, sensing_range=np.array([50.0]))).any()


@pytest.mark.parametrize("seed", range(6))
def test_compiled_choice_matches_the_reference(seed: int) -> None:
    """Random dense scenes (``reference_kernels.evasion_scene``): the compiled trigger and
    choice against the reference's; a second call returns the same bytes."""
    args, kw = ref.evasion_scene(np.random.default_rng(seed))
    out = evasion_accel(*args, **kw)
    want = ref.evasion(*args, **kw)
    assert len(want) >= 3                                  # the scene has evasions
    ref.assert_evasion_matches(out, want)
    assert evasion_accel(*args, **kw).tobytes() == out.tobytes()


def test_reaches_match_the_reference() -> None:
    # the evasion's map reach and pair-search reach on random fleets (1-120 vehicles, some
    # uncontrolled, 0-60 objects)
    from executor.level2.evasion import EVADE_HOLD_M, evasion_reach
    from executor.level2.evasion_kernels import object_reach

    rng = np.random.default_rng(3)
    consts = (EVADE_HORIZON_S, EVADE_MARGIN_M, EVADE_HOLD_M)
    for _ in range(300):
        n, m = int(rng.integers(1, 120)), int(rng.integers(0, 60))
        v = rng.normal(0, 2.0, (n, 2))
        ctrl = rng.random(n) < 0.8
        ctrl[0] = True
        d, a = rng.uniform(0.5, 1.0, n), rng.uniform(1.0, 4.0, n)
        vo, ro = rng.normal(0, 2.0, (m, 2)), rng.uniform(0.3, 0.7, m)
        np.testing.assert_allclose(evasion_reach(v, d, a), ref.evasion_reach(v, d, a, *consts),
                                   rtol=ref.RTOL, atol=ref.ATOL)
        for got, want in zip(object_reach(v, ctrl, d, a, vo, ro, *consts),
                             ref.object_reach(v, ctrl, d, a, vo, ro, *consts)):
            np.testing.assert_allclose(got, want, rtol=ref.RTOL, atol=ref.ATOL)
