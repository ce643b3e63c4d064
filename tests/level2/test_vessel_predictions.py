"""The predictive policy's squeezes on vessels (docs/design.md, "Last-resort evasion" and the
vessel model): a vessel reaches a squeeze velocity by turning at its hull's rate, forward
only, never faster than its speed limit; the compiled rule against the numpy reference of
tests/level2/reference_kernels.py."""

from __future__ import annotations

import numpy as np

from tests.level2 import reference_kernels as ref


def test_vessel_reach_path_matches_a_fine_reference() -> None:
    """``kernels.vessel_reach_path`` (midpoint rule, 0.05 s steps) against a 1 ms sampling of
    the same motion: within 1 mm over a 6 s horizon (measured 0.24 mm), for turns of up to
    180 degrees, stops, starts from rest and unchanged velocities (zero displacement)."""
    from executor.level2.kernels import vessel_reach_path

    rng = np.random.default_rng(5)
    tg = np.linspace(0.0, 6.0, 31)
    worst = 0.0
    cases = [(np.array([2.0, 0.0]), np.array([2.0, 0.0])), (np.array([2.0, 0.0]), np.zeros(2)),
             (np.zeros(2), np.array([0.0, 1.0])), (np.array([1.0, 0.0]), np.array([-1.0, 0.0]))]
    cases += [(rng.normal(0, 1.2, 2), rng.normal(0, 1.2, 2)) for _ in range(200)]
    for v0, u in cases:
        rate = float(rng.uniform(0.1, 0.4))
        got = np.zeros((len(tg), 2))
        vessel_reach_path(v0[0], v0[1], u[0], u[1], 0.4, rate, tg, got)
        want = ref.vessel_reach_path(v0, u, 0.4, rate, tg)
        worst = max(worst, float(np.abs(got - want).max()))
    assert worst < 1e-3
    same = np.zeros((len(tg), 2))
    vessel_reach_path(2.0, 0.0, 2.0, 0.0, 0.4, 0.2, tg, same)
    assert np.abs(same).max() == 0.0


def test_vessel_squeezes_match_the_reference() -> None:
    """``resolve_squeezes`` with vessel rows (turn rate 0.21 rad/s, the Otter's at 2.058 m/s,
    speed limit 2.5 m/s on two of four vehicles) against the numpy reference on random
    scenes: the same vehicles squeezed and held, the same candidates; a squeezed vessel's
    velocity never exceeds its limit, and the vessels' choices differ from a point's in
    some scenes (measured: 33 scenes squeezed, 13 differ)."""
    from executor.level2.predictive import resolve_squeezes
    from executor.level2.reactions import PredictiveParams
    from tests.level2.test_policy_kernels import _squeeze_scene

    params = PredictiveParams()
    alert = np.full(4, 1.5)
    rate = np.array([0.21, 0.0, 0.21, 0.0])
    vmax = np.array([2.5, np.inf, 2.5, np.inf])
    rng = np.random.default_rng(11)
    squeezed = differ = 0
    for trial in range(300):
        r, p, v, po, vo, pred = _squeeze_scene(rng)
        v_ref = v + rng.normal(0, 0.3, v.shape) if trial % 2 else None
        hk: dict = {}
        hr: dict = {}
        got = resolve_squeezes(r, p, v, po, vo, pred, alert, params, held=hk, v_ref=v_ref,
                               turn_rate=rate, vmax=vmax)
        want = ref.resolve_squeezes(r, p, v, po, vo, pred, alert, params, held=hr, v_ref=v_ref,
                                    turn_rate=rate, vmax=vmax)
        assert (got is r) == (want is r), trial
        np.testing.assert_allclose(got.disp, want.disp, rtol=ref.RTOL, atol=1e-6)
        np.testing.assert_allclose(got.target_v, want.target_v, rtol=ref.RTOL, atol=1e-6)
        assert sorted(hk) == sorted(hr), trial
        for a, u in hk.items():
            if rate[a] > 0:
                assert np.hypot(*u) <= vmax[a] * (1 + 1e-9)
        point = resolve_squeezes(r, p, v, po, vo, pred, alert, params, held={}, v_ref=v_ref)
        squeezed += got is not r
        differ += not np.allclose(point.target_v, got.target_v)
    assert squeezed >= 25 and differ >= 5
