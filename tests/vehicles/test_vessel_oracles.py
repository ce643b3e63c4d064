"""The vessel model against balances computed independently from the hull file's numbers
(docs/validation.md, "The vessel model"): full-thrust top speed, the full-differential
turn, energy without damping and thrust, no sway from straight thrust, the allocation's
refusal of a sway force. Pure numpy/numba; no PyBullet."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from scipy.optimize import fsolve

from executor.vehicles import vessel
from formats.hull import HULL_DIR, builtin_hull

DT = 1.0 / 240.0                     # the physics period the runtime integrates at
RAW = yaml.safe_load((HULL_DIR / "otter.yaml").read_text())
HULL = builtin_hull("otter")
P = vessel.hull_params(HULL)
MINV = np.linalg.inv(vessel.mass_matrix(P))


def run(s0, ncmd, seconds, damping=True, vc=(0.0, 0.0)):
    s = np.array(s0, float)
    k = [np.empty(8) for _ in range(5)]
    for _ in range(int(round(seconds / DT))):
        vessel.rk4(P, MINV, s, np.asarray(ncmd, float), vc[0], vc[1], 0.0, 0.0, damping, DT,
                   *k)
    return s


def thrust(n):
    pr = RAW["propellers"]
    return pr["k_forward"] * n * abs(n) if n > 0 else pr["k_reverse"] * n * abs(n)


def steady_equations(x, tp, ts):
    """The 3-DOF balance at nu' = 0, written from the hull file (not from the kernel)."""
    u, v, r = x
    m, xg = RAW["mass_kg"], RAW["cg_x_m"]
    a11, a22 = RAW["added_mass"]["surge_kg"], RAW["added_mass"]["sway_kg"]
    ld = RAW["linear_damping"]
    cf = RAW["crossflow"]
    L = RAW["length_m"]
    ys = RAW["propellers"]["y_m"]
    n = cf["strips"]
    xs = -L / 2 + (np.arange(n) + 0.5) * L / n
    w = v + xs * r
    k = -0.5 * RAW["water_density_kgm3"] * cf["draft_m"] * cf["drag_coefficient"] * L / n
    Ycf, Ncf = k * np.sum(np.abs(w) * w), k * np.sum(xs * np.abs(w) * w)
    X = tp + ts + (m * (xg * r + v) + a22 * v) * r - ld["surge_ns_per_m"] * u
    Y = -(m + a11) * u * r - ld["sway_ns_per_m"] * v + Ycf
    N = (-ys[0] * tp - ys[1] * ts - (m * (xg * r + v) + a22 * v) * u + (m + a11) * u * v
         - ld["yaw_nms"] * r - RAW["quadratic_yaw_damping_nms2"] * abs(r) * r + Ncf)
    return [X, Y, N]


def test_full_thrust_reaches_the_computed_top_speed() -> None:
    """Both propellers full ahead from rest: the steady surge speed is where the thrust
    equals the surge damping, 2 k n_max^2 / X_u, within 1 %; no sway, no yaw."""
    nmax = RAW["propellers"]["n_max_rad_s"]
    want = 2.0 * thrust(nmax) / RAW["linear_damping"]["surge_ns_per_m"]
    s = run([0, 0, 0, 0, 0, 0, 0, 0], (nmax, nmax), 60.0)
    assert abs(s[3] - want) / want < 0.01
    assert abs(s[3] - HULL.max_speed_mps) / want < 1e-6      # the limit the loader derives
    assert 3.0 < want < 3.2                                  # the Otter's ~3.1 m/s
    assert abs(s[4]) < 1e-12 and abs(s[5]) < 1e-12 and abs(s[2]) < 1e-12


def test_full_differential_thrust_turns_on_the_balanced_circle() -> None:
    """Port full ahead, starboard full astern: a steady clockwise turn whose (u, v, r)
    solve the independently written balance within 1 % (and 1 mm/s in sway); the turning
    circle's radius is U / |r|."""
    pr = RAW["propellers"]
    tp, ts = thrust(pr["n_max_rad_s"]), thrust(pr["n_min_rad_s"])
    s = run([0, 0, 0, 0, 0, 0, pr["n_max_rad_s"], pr["n_min_rad_s"]],
            (pr["n_max_rad_s"], pr["n_min_rad_s"]), 90.0)
    u, v, r = fsolve(steady_equations, s[3:6], args=(tp, ts), xtol=1e-12)
    assert r < 0                                             # port ahead turns right
    assert abs(s[5] - r) / abs(r) < 0.01
    assert abs(s[3] - u) <= 0.01 * abs(u) + 1e-3
    assert abs(s[4] - v) < 1e-3
    radius = math.hypot(u, v) / abs(r)
    assert 1.0 < radius < 3.0                                # 2.01 m: nearly on the spot


def test_steady_turn_at_speed_sways() -> None:
    """Port full ahead, starboard stopped: a steady turn at speed, with sway (the physics
    of a turning hull, reported in docs/validation.md)."""
    pr = RAW["propellers"]
    s = run([0, 0, 0, 0, 0, 0, pr["n_max_rad_s"], 0.0], (pr["n_max_rad_s"], 0.0), 120.0)
    u, v, r = fsolve(steady_equations, s[3:6], args=(thrust(pr["n_max_rad_s"]), 0.0),
                     xtol=1e-12)
    assert abs(s[5] - r) / abs(r) < 0.01 and abs(s[3] - u) / u < 0.01
    assert abs(v) > 1e-3 and abs(s[4] - v) < 1e-3


def test_energy_is_conserved_without_damping_and_thrust() -> None:
    """No damping, propellers stopped: 1/2 nu^T M nu (the full skew-symmetric C, Munk
    moment included) holds to 1e-9 relative over 60 s of RK4 at 240 Hz."""
    s0 = [0, 0, 0.3, 1.5, 0.4, 0.6, 0, 0]
    e0 = vessel.kinetic_energy(P, np.array(s0, float))
    s = run(s0, (0.0, 0.0), 60.0, damping=False)
    assert abs(vessel.kinetic_energy(P, s) - e0) / e0 < 1e-9
    assert abs(s[3] - s0[3]) > 0.05                          # the motion did exchange energy


def test_equal_thrust_from_rest_gives_no_sway_and_no_yaw() -> None:
    """Equal thrust on both propellers from rest: sway and yaw stay exactly zero."""
    s = run([0, 0, 0.7, 0, 0, 0, 0, 0], (50.0, 50.0), 20.0)
    assert s[4] == 0.0 and s[5] == 0.0 and s[2] == 0.7 and s[3] > 0.5


def test_allocation_cannot_command_a_sway_force() -> None:
    """A pure sway force is not delivered: the allocation returns it as undelivered, with
    zero thrust, and flags it; X and N are delivered exactly inside the limits."""
    out = np.empty(5)
    flags = vessel.allocate(P, 0.0, 40.0, 0.0, out)
    assert flags & 4 and out[4] == 40.0 and out[0] == 0.0 and out[1] == 0.0
    flags = vessel.allocate(P, 60.0, 0.0, 10.0, out)
    assert flags == 0 and out[2] == pytest.approx(60.0, abs=1e-12)
    assert out[3] == pytest.approx(10.0, abs=1e-12)


@pytest.mark.parametrize("X,N", [(500.0, 0.0), (0.0, 200.0), (-300.0, -50.0), (200.0, 60.0)])
def test_allocation_saturates_inside_the_thrust_limits(X, N) -> None:
    """Beyond the limits: both thrusts stay within [-T_reverse, T_forward], the yaw moment
    is kept (clipped to its own limit) before the surge force."""
    out = np.empty(5)
    flags = vessel.allocate(P, X, 0.0, N, out)
    tf, tr = HULL.thrust_forward_n, HULL.thrust_reverse_n
    assert flags & 3
    assert -tr - 1e-9 <= out[0] <= tf + 1e-9 and -tr - 1e-9 <= out[1] <= tf + 1e-9
    assert abs(out[3]) == pytest.approx(min(abs(N), HULL.max_yaw_moment_nm), rel=1e-12)


def test_a_current_is_one_term() -> None:
    """In a uniform current the water-relative motion is the calm-water motion, and the
    ground track is the calm track plus v_c t."""
    s0 = [0, 0, 0.2, 0, 0, 0, 0, 0]
    calm = run(s0, (90.0, 70.0), 10.0)
    wet = run(s0, (90.0, 70.0), 10.0, vc=(0.4, -0.3))
    np.testing.assert_allclose(wet[2:], calm[2:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(wet[:2] - calm[:2], [4.0, -3.0], rtol=0, atol=1e-9)
