"""Controller core against the paper's numbers (Yang et al. 2017 eq. (4)-(7), docs/validation.md).

No simulator: the plant is the exact double integrator p'' = u integrated per step.
"""

from __future__ import annotations

import numpy as np
import pytest

from executor.control.controller import FleetController, GovernorParams
from executor.control.linear import (
    PAPER_GAINS,
    controller_state_space,
    discretize_zoh,
    hinf_norm,
    ias_matrices,
    loop_matrix,
    paper_hinf_loop,
)

DT = 1 / 60


def _paper_loop_eigs() -> np.ndarray:
    A, B, C = paper_hinf_loop(PAPER_GAINS)
    return np.linalg.eigvals(A)


def test_ias_matrices_are_eq6():
    # eq. (4)/(6): A, B1, B2 with k1 = 24.5, k2 = -2.5, k3 = 8.3 (the text's values)
    A, B1, B2 = ias_matrices(PAPER_GAINS)
    assert A[3, 2] == 24.5 and A[0, 1] == 1 and A[2, 3] == 1 and np.count_nonzero(A) == 3
    assert B1.ravel().tolist() == [0, 0, 0, 8.3]
    assert B2.ravel().tolist() == [0, 1, 0, -2.5]


def test_ias_plus_eq7_eigenvalues():
    # docs/validation.md: IAS + (7) with y = x is Hurwitz, eigenvalues between -3.8 and -5.5
    ev = _paper_loop_eigs()
    assert ev.shape == (8,)
    assert np.all(ev.real < 0)
    assert ev.real.max() == pytest.approx(-3.826, abs=0.01)
    assert ev.real.min() == pytest.approx(-5.547, abs=0.01)
    assert np.all((ev.real > -5.6) & (ev.real < -3.8))


def test_full_loop_with_pi_is_hurwitz_slowest_pair():
    # docs/validation.md: the 9-state loop (IAS + (7) + PI, w = -e) is Hurwitz,
    # slowest pair -0.66 +- 1.16j
    ev = np.linalg.eigvals(loop_matrix(PAPER_GAINS))
    assert ev.shape == (9,)
    assert np.all(ev.real < 0)
    slow = ev[np.argmax(ev.real)]
    assert slow.real == pytest.approx(-0.66, abs=0.01)
    assert abs(slow.imag) == pytest.approx(1.16, abs=0.01)


def test_hinf_norm_of_paper_loop():
    # closed-loop H-infinity norm from w to x is 2.82 at 3.65 rad/s (within 1%)
    gamma, w = hinf_norm(*paper_hinf_loop(PAPER_GAINS))
    assert gamma == pytest.approx(2.82, rel=0.01)
    assert w == pytest.approx(3.65, rel=0.01)


def test_hinf_norm_matches_frequency_sweep():
    # independent check of the Hamiltonian bisection: dense sweep around the peak
    A, B, C = paper_hinf_loop(PAPER_GAINS)
    ws = np.linspace(3.0, 4.3, 2001)
    sig = max(np.linalg.svd(C @ np.linalg.solve(1j * w * np.eye(8) - A, B),
                            compute_uv=False)[0] for w in ws)
    gamma, _ = hinf_norm(A, B, C)
    assert gamma == pytest.approx(sig, rel=1e-5)


def _sampled_loop(dt: float) -> np.ndarray:
    """Discrete loop: exact ZOH plant e'' = u, FleetController's discretised controller."""
    Ac, Bc, Cc, Dc = controller_state_space(PAPER_GAINS)
    Ad, Bd = discretize_zoh(Ac, Bc, dt)
    nc = Ac.shape[0]
    n = nc + 2
    K = np.concatenate([Dc[0], Cc[0]])
    Phi = np.zeros((n, n))
    Phi[0, 0], Phi[0, 1], Phi[1, 1] = 1.0, dt, 1.0
    Phi[0] += 0.5 * dt * dt * K
    Phi[1] += dt * K
    Phi[2:, 2:] = Ad
    Phi[2:, 0] += Bd[:, 0]
    Phi[2:, 1] += Bd[:, 1]
    Phi[2:] += np.outer(Bd[:, 2], K)
    return Phi


def test_discrete_loop_matches_continuous_at_control_rate():
    # the discrete loop at 60 Hz: every continuous mode lam maps to z ~ exp(lam dt).
    # Slow modes (|lam| dt < 0.1) within 1% of lam; the fast plant mode (-11.2) is shifted
    # by the sample-and-hold of u (measured: -12.6), so we only require |dz| < 0.02 there.
    lc = np.linalg.eigvals(loop_matrix(PAPER_GAINS))
    zd = np.linalg.eigvals(_sampled_loop(DT))
    assert np.max(np.abs(zd)) < 0.995           # discrete loop stable
    used = set()
    for lam in lc:
        z = np.exp(lam * DT)
        j = int(np.argmin(np.abs(zd - z)))
        used.add(j)
        lam_d = np.log(zd[j]) / DT
        if abs(lam) * DT < 0.1:
            assert abs(lam_d - lam) <= 0.01 * abs(lam), (lam, lam_d)
        else:
            assert abs(zd[j] - z) < 0.02, (lam, lam_d)
    assert len(used) == len(lc)


def test_fleet_controller_matches_continuous_step_response():
    # 0.1 m step, no limit reached: the 60 Hz controller's e(t) tracks the continuous loop
    from scipy.linalg import expm

    L = loop_matrix(PAPER_GAINS)
    fc = FleetController(1, 1, DT, max_accel=1e6, max_speed=1e6, governor=None)
    p, v = np.array([[0.1]]), np.array([[0.0]])
    x0 = np.zeros(L.shape[0])
    x0[0] = 0.1
    worst = 0.0
    for k in range(1, 601):
        u = fc.step(p, v, v)
        p, v = p + v * DT + 0.5 * u * DT * DT, v + u * DT
        worst = max(worst, abs(p[0, 0] - (expm(L * k * DT) @ x0)[0]) if k % 20 == 0 else 0.0)
    assert worst < 0.002          # 2 % of the step, sampled every 1/3 s over 10 s


#: The governor's documented defaults (the default of ``_simulate_step``).
DEFAULT_GOVERNOR = GovernorParams()


def _simulate_step(e0: np.ndarray, amax: float = 3.0, vmax: float = 4.0, T: float = 12.0,
                   governor: GovernorParams | None = DEFAULT_GOVERNOR):
    n, dim = e0.shape
    fc = FleetController(n, dim, DT, max_accel=amax, max_speed=vmax, governor=governor)
    p, v = e0.astype(float).copy(), np.zeros_like(e0, dtype=float)
    es, us, vs = [], [], []
    for _ in range(int(round(T / DT))):
        u = fc.step(p, v, v)
        p, v = p + v * DT + 0.5 * u * DT * DT, v + u * DT
        es.append(np.linalg.norm(p, axis=1))
        us.append(np.linalg.norm(u, axis=1))
        vs.append(np.linalg.norm(v, axis=1))
    t = DT * np.arange(1, len(es) + 1)
    return t, np.array(es), np.array(us), np.array(vs)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, -0.8)])
def test_three_metre_step_with_saturation_settles(direction):
    # from a 3 m step with 3 m/s^2 saturation, |e| < 0.05 m within 10 s,
    # no growing oscillation; limits hold at every step
    e0 = 3.0 * np.array([direction])
    t, es, us, vs = _simulate_step(e0, T=14.0)
    assert us.max() <= 3.0 + 1e-9
    assert vs.max() <= 4.0 + 1e-9
    late = t >= 10.0
    assert es[late].max() < 0.05
    # no growing oscillation: the peak error over each later 2 s window does not increase
    peaks = [es[(t >= a) & (t < a + 2.0)].max() for a in (6.0, 8.0, 10.0, 12.0)]
    assert all(b <= a + 1e-6 for a, b in zip(peaks, peaks[1:]))
    assert es[-1] < 1e-3


def test_step_without_governor_shows_why_it_exists():
    # plain saturation + anti-windup: th'' = k1 th + ... is open-loop unstable (k1 > 0),
    # so with a 3 m/s^2 limit from a 3 m step the linear controller alone does not settle
    t, es, us, _ = _simulate_step(np.array([[3.0, 0.0]]), governor=None)
    assert us.max() <= 3.0 + 1e-9
    assert es[-1] > 0.05


def test_speed_limit_and_accel_limit_per_vehicle():
    rng = np.random.default_rng(1)
    n = 50
    amax = rng.uniform(0.5, 3.0, n)
    vmax = rng.uniform(1.0, 4.0, n)
    fc = FleetController(n, 3, DT, max_accel=amax, max_speed=vmax)
    v = rng.normal(0, 1, (n, 3))
    v *= (vmax / np.linalg.norm(v, axis=1))[:, None] * 0.99
    for _ in range(30):
        e = rng.normal(0, 5, (n, 3))
        u = fc.step(e, rng.normal(0, 2, (n, 3)), v, a_ff=rng.normal(0, 1, (n, 3)))
        assert np.all(np.linalg.norm(u, axis=1) <= amax + 1e-9)
        v = v + u * DT
        assert np.all(np.linalg.norm(v, axis=1) <= vmax + 1e-9)


def test_vectorised_fleet_equals_independent_vehicles():
    # one (N, dim) step == N separate one-vehicle controllers, to 1e-12
    rng = np.random.default_rng(7)
    n, dim = 6, 3
    fleet = FleetController(n, dim, DT)
    singles = [FleetController(1, dim, DT) for _ in range(n)]
    v = np.zeros((n, dim))
    for _ in range(40):
        e = rng.normal(0, 0.5, (n, dim))
        ed = rng.normal(0, 0.3, (n, dim))
        aff = rng.normal(0, 0.2, (n, dim))
        u = fleet.step(e, ed, v, a_ff=aff)
        u1 = np.vstack([s.step(e[i:i + 1], ed[i:i + 1], v[i:i + 1], a_ff=aff[i:i + 1])
                        for i, s in enumerate(singles)])
        np.testing.assert_allclose(u, u1, rtol=0, atol=1e-12)
        v = v + u * DT


def test_axes_are_independent_in_linear_range():
    # small errors (no governor action, no saturation): x and y responses are the
    # single-axis response, i.e. the controller is identical per axis
    fc2 = FleetController(1, 2, DT, governor=None)
    fc1 = FleetController(1, 1, DT, governor=None)
    e = np.array([[0.01, -0.02]])
    for _ in range(20):
        u2 = fc2.step(e, 0 * e, 0 * e)
        ux = fc1.step(e[:, :1], 0 * e[:, :1], 0 * e[:, :1])
        assert u2[0, 0] == pytest.approx(ux[0, 0], abs=1e-12)


def test_inactive_rows_return_zero_and_freeze():
    rng = np.random.default_rng(3)
    fc = FleetController(4, 2, DT)
    z = np.zeros((4, 2))
    fc.step(rng.normal(0, 0.1, (4, 2)), z, z)
    X_before = fc.X.copy()
    r_before = fc.r.copy()
    act = np.array([True, False, True, False])
    u = fc.step(rng.normal(0, 1, (4, 2)), z, z, active=act)
    assert np.all(u[~act] == 0)
    np.testing.assert_array_equal(fc.X[~act], X_before[~act])
    np.testing.assert_array_equal(fc.r[~act], r_before[~act])
    assert np.any(fc.X[act] != X_before[act])
    fc.reset(np.array([0]))
    assert np.all(fc.X[0] == 0) and np.any(fc.X[2] != 0)
    fc.reset()
    assert np.all(fc.X == 0)


def test_anti_windup_states_see_applied_command():
    # after a saturated step the IAS states equal Ad X + Bd [e, e', u_applied - a_ff]
    fc = FleetController(1, 1, DT, max_accel=3.0, max_speed=4.0, governor=None)
    Ac, Bc, _, _ = controller_state_space(PAPER_GAINS)
    Ad, Bd = discretize_zoh(Ac, Bc, DT)
    e, ed, v, aff = np.array([[2.0]]), np.array([[0.0]]), np.array([[0.0]]), np.array([[0.5]])
    X0 = fc.X[0, 0].copy()
    u = fc.step(e, ed, v, a_ff=aff)
    assert abs(u[0, 0]) == pytest.approx(3.0)
    expect = Ad @ X0 + Bd @ np.array([2.0, 0.0, u[0, 0] - 0.5])
    np.testing.assert_allclose(fc.X[0, 0], expect, atol=1e-12)
    assert fc.saturated[0]
