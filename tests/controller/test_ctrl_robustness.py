"""Delay margin and disturbance gain of the formation loop (executor/control/robustness.py)
against matrices built here from the linear primitives, the runtime's own controller step,
and python-control."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from executor.control.coupling import Coupling, coupling_matrix
from executor.control.linear import (
    PAPER_GAINS,
    controller_state_space,
    discretize_zoh,
    loop_matrix,
    sampled_loop_matrix,
)
from executor.control.robustness import (
    DEFAULT_CAP,
    delay_margin,
    delay_margin_steps,
    delayed_loop_matrix,
    disturbance_gain,
    disturbance_system,
    mode_delay_margin,
    neighbour_modes,
)
from executor.control.stability import _external_vector

ROOT = Path(__file__).resolve().parents[2]
DT = 1 / 60
TRI = [(1, 2), (2, 1), (2, 3), (3, 2), (1, 3), (3, 1)]          # missions/paper.yaml, RV 2
CORNER5 = [(3, 2), (3, 4), (2, 1), (4, 5), (2, 4), (4, 2)]      # missions/corner5.yaml, RV 3


def _tri() -> Coupling:
    return Coupling.from_topology([1, 2, 3], TRI, 2)


def _corner5() -> Coupling:
    return Coupling.from_topology([1, 2, 3, 4, 5], CORNER5, 3)


def _full_delayed(c, gains, d, every=1, ext=(), horizon_s=0.0):
    """The whole formation's sampled loop over one broadcast period, built vehicle by
    vehicle from controller_state_space and discretize_zoh: states [p_i, v_i, xc_i] of
    every vehicle, then a register of every vehicle's [p_j, v_j] at lags 1..d + every - 1.
    At step k = n every + phi vehicle i uses y_j at lag L = d + (phi - d) mod every."""
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    Ad, Bd = discretize_zoh(Ac, Bc, DT)
    nc = Ac.shape[0]
    n1 = nc + 2
    N = c.n
    A = np.eye(N) - coupling_matrix(c, _external_vector(c, ext))
    lmax = d + every - 1
    n = N * n1 + 2 * N * lmax

    def reg(lag, j, comp):
        return N * n1 + (lag - 1) * 2 * N + 2 * j + comp

    Phi = np.eye(n)
    for phi in range(every):
        lag = d + (phi - d) % every
        age = min(lag * DT, horizon_s)
        P = np.zeros((n, n))
        for i in range(N):
            e = np.zeros(n)
            ed = np.zeros(n)
            e[i * n1] += 1.0
            ed[i * n1 + 1] += 1.0
            for j in range(N):
                if A[i, j] == 0:
                    continue
                if lag == 0:
                    e[j * n1] -= A[i, j]
                    ed[j * n1 + 1] -= A[i, j]
                else:
                    e[reg(lag, j, 0)] -= A[i, j]
                    e[reg(lag, j, 1)] -= A[i, j] * age      # propagated position
                    ed[reg(lag, j, 1)] -= A[i, j]
            X = np.zeros((nc, n))
            X[:, i * n1 + 2:(i + 1) * n1] = np.eye(nc)
            u = Cc[0] @ X + Dc[0, 0] * e + Dc[0, 1] * ed
            P[i * n1 + 2:(i + 1) * n1] = (Ad @ X + np.outer(Bd[:, 0], e) + np.outer(Bd[:, 1], ed)
                                          + np.outer(Bd[:, 2], u))
            P[i * n1, i * n1] = 1.0
            P[i * n1, i * n1 + 1] = DT
            P[i * n1] += 0.5 * DT * DT * u
            P[i * n1 + 1, i * n1 + 1] = 1.0
            P[i * n1 + 1] += DT * u
        for j in range(N):
            if lmax:
                P[reg(1, j, 0), j * n1] = 1.0
                P[reg(1, j, 1), j * n1 + 1] = 1.0
            for lag in range(2, lmax + 1):
                for comp in range(2):
                    P[reg(lag, j, comp), reg(lag - 1, j, comp)] = 1.0
        Phi = P @ Phi
    return Phi


def _radius(P):
    return float(np.max(np.abs(np.linalg.eigvals(P))))


# ---------------------------------------------------------------- the delay margin, exactly

@pytest.mark.parametrize("make,ext,steps,r_in,r_out", [
    # paper triangle: one step of delay already destabilises its lam = 1.5 mode
    (_tri, (), 0, 0.998422, 1.002280),
    # the same with a UO reaction of vehicle 1 (a row of `formca check missions/paper.yaml`):
    # 3 steps are unstable by a hair (radius 1 + 4.7e-5)
    (_tri, ((0, 1.0),), 2, 0.997807, 1.000047),
    # missions/corner5.yaml (5 vehicles): its 2<->4 cycle has mu = -0.5 as well
    (_corner5, (), 0, 0.996376, 1.002280),
])
def test_delay_margin_both_sides_on_the_full_formation(make, ext, steps, r_in, r_out):
    c = make()
    got = delay_margin_steps(c, PAPER_GAINS, DT, external_edges=ext)
    assert got == steps
    inside = _radius(_full_delayed(c, PAPER_GAINS, got, ext=ext))
    outside = _radius(_full_delayed(c, PAPER_GAINS, got + 1, ext=ext))
    assert inside < 1.0 and outside > 1.0
    assert inside == pytest.approx(r_in, abs=2e-6)       # measured spectral radii
    assert outside == pytest.approx(r_out, abs=2e-6)


@pytest.mark.parametrize("every,steps", [(1, 0), (2, 0), (4, -1)])
def test_broadcast_period_margin_on_the_full_formation(every, steps):
    # paper triangle, broadcast every 1, 2, 4 control steps (held between): with 4 the
    # hold alone (ages 0..3 steps) destabilises it
    c = _tri()
    got = delay_margin_steps(c, PAPER_GAINS, DT, every=every)
    assert got == steps
    if got >= 0:
        assert _radius(_full_delayed(c, PAPER_GAINS, got, every)) < 1.0 - 1e-4
    assert _radius(_full_delayed(c, PAPER_GAINS, got + 1, every)) > 1.0 + 1e-3


@pytest.mark.parametrize("d,every,horizon_s", [(0, 1, 0.0), (1, 1, 0.0), (3, 1, 0.0),
                                                (2, 2, 0.0), (3, 3, 0.0), (2, 2, 0.05)])
def test_modal_spectrum_equals_full_formation(d, every, horizon_s):
    # block-triangular argument: the full delayed loop's spectral radius is the largest
    # over the modes mu of A = I - M of the one-mode loop
    for c in (_tri(), _corner5()):
        full = _radius(_full_delayed(c, PAPER_GAINS, d, every, horizon_s=horizon_s))
        modal = max(_radius(delayed_loop_matrix(PAPER_GAINS, DT, complex(mu), d, every,
                                                horizon_s))
                    for mu in neighbour_modes(c))
        assert modal == pytest.approx(full, abs=1e-9)


@pytest.mark.parametrize("every,horizon_s", [(1, 0.0), (2, 0.0), (3, 0.0), (1, 0.1), (2, 0.1)])
def test_mode_margin_equals_eigenvalue_scan(every, horizon_s):
    # the winding-number search against the eigenvalues of every delay 0..40
    cap = 40
    for mu in (0.879, -0.5, -0.379, 0.5 + 0.3j, -0.7, 0.95):
        scan = cap
        for d in range(0, cap + 1):
            if _radius(delayed_loop_matrix(PAPER_GAINS, DT, mu, d, every, horizon_s)) >= 1 - 1e-9:
                scan = d - 1
                break
        assert mode_delay_margin(PAPER_GAINS, DT, mu, every, cap, horizon_s) == scan


def test_undelayed_mode_is_the_sampled_loop():
    # d = 0, every = 1: the mode mu is sampled_loop_matrix with plant gain lam = 1 - mu
    for mu in (0.879, -0.5, 0.2):
        P = delayed_loop_matrix(PAPER_GAINS, DT, mu, 0)
        assert np.abs(P - sampled_loop_matrix(PAPER_GAINS, DT, 1 - mu)).max() < 1e-12


def test_runtime_controller_with_delayed_neighbours():
    # the runtime's own controller step (FleetController: exact-ZOH at 60 Hz, no governor,
    # no limits) on the paper triangle, neighbour states d steps old: the error decays at
    # d = 0 and grows at d = 1 at the rates of the spectral radii above
    from executor.control.controller import FleetController

    c = _tri()
    A = np.eye(3) - coupling_matrix(c)
    rates = []
    for d in (0, 1):
        fc = FleetController(3, dim=1, dt=DT, gains=PAPER_GAINS, max_accel=1e9,
                             max_speed=1e9, governor=None)
        p = np.array([[0.3], [-0.1], [0.2]])
        v = np.zeros((3, 1))
        hist = [(p.copy(), v.copy())] * (d + 1)
        norms = []
        for _k in range(6000):
            pd, vd = hist[-1 - d]
            e = p - A @ pd
            ed = v - A @ vd
            u = fc.step(e, ed, v)
            p = p + DT * v + 0.5 * DT * DT * u
            v = v + DT * u
            hist.append((p.copy(), v.copy()))
            norms.append(np.linalg.norm(np.r_[e, ed]) + np.linalg.norm(fc.X))
        # the envelope's growth per step: peaks of two 1500-step windows (> 2 periods of
        # the slowest oscillation, 0.61 rad/s)
        env = np.array(norms).reshape(4, 1500).max(axis=1)
        rates.append((env[3] / env[2]) ** (1 / 1500))
    assert rates[0] == pytest.approx(0.998422, abs=1e-4)
    assert rates[1] == pytest.approx(1.002280, abs=1e-4)


def test_margin_is_fast_and_capped_for_trees():
    # a leader-follower tree has mu = 0 only: no neighbour term in any mode, any delay is
    # stable (reported as the cap); the paper triangle and corner5 well under 1 s each
    tree = Coupling.from_topology(range(1, 21), [(3, i) for i in range(1, 21) if i != 3], 3)
    dm = delay_margin(tree, PAPER_GAINS, DT)
    assert dm.steps == DEFAULT_CAP and dm.capped
    assert dm.seconds == pytest.approx(10.0, abs=1e-9)
    for c in (_tri(), _corner5()):
        t0 = time.perf_counter()
        delay_margin_steps(c, PAPER_GAINS, DT, every=2)
        assert time.perf_counter() - t0 < 1.0


def test_weight_matrix_input_equals_coupling_input():
    c = _tri()
    A = np.eye(3) - coupling_matrix(c)
    assert delay_margin_steps(A, PAPER_GAINS, DT) == delay_margin_steps(c, PAPER_GAINS, DT) == 0
    with pytest.raises(ValueError, match="row sums"):
        delay_margin_steps(np.asarray(c.W), PAPER_GAINS, DT)     # unnormalised weights


# --------------------------------------------- the margin against python-control (continuous)

def _continuous_margin(control, gains, mu):
    """Smallest delay tau of the neighbour term that puts a root of the continuous mode
    loop on the imaginary axis: at each crossover |l(jw)| = 1 of l = -mu tr T(jw),
    tau = arg(l) / w (T: [p, v] per unit [e, e'] input of one vehicle's loop)."""
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    A0 = loop_matrix(gains, 1.0)
    n1 = A0.shape[0]
    Gc = np.zeros((n1, 2))
    for k in range(2):
        Gc[1, k] = Dc[0, k]
        Gc[2:, k] = Bc[:, k] + Bc[:, 2] * Dc[0, k]
    H = np.eye(2, n1)
    sys1 = control.ss(A0, Gc, H, np.zeros((2, 2)))
    w = np.logspace(-2, 3, 40001)
    T = control.frequency_response(sys1, w).complex
    ell = -mu * (T[0, 0] + T[1, 1])
    m = np.abs(ell) - 1.0
    taus = []
    for i in np.flatnonzero(np.sign(m[1:]) != np.sign(m[:-1])):
        wc = w[i] + (w[i + 1] - w[i]) * (-m[i]) / (m[i + 1] - m[i])
        lc = -mu * np.trace(H @ np.linalg.solve(1j * wc * np.eye(n1) - A0, Gc))
        taus.append((np.angle(lc) % (2 * np.pi)) / wc)
    return min(taus) if taus else np.inf, (A0, Gc, H)


def test_delay_margin_matches_continuous_pade_loop():
    # triangle + UO->1, paper controller. Continuous margin from the frequency response
    # (python-control), confirmed on the whole formation with a 6th-order Pade delay on
    # every neighbour channel (stable at 0.97 tau_c, unstable at 1.03 tau_c). The sampled
    # loop loses stability 0..2 steps earlier (the ZOH of the command lags the loop about
    # half a step and the delay acts on samples): d* + 1 within 2 steps of tau_c / dt.
    control = pytest.importorskip("control")
    c = _tri()
    ext = ((0, 1.0),)
    taus = [_continuous_margin(control, PAPER_GAINS, float(mu.real))
            for mu in neighbour_modes(c, ext)]
    tau_c, (A0, Gc, H) = min(taus, key=lambda x: x[0])
    assert tau_c == pytest.approx(0.07891, abs=1e-4)                 # 4.73 steps at 60 Hz
    n = c.n
    Aw = np.eye(n) - coupling_matrix(c, _external_vector(c, ext))
    plant = control.ss(np.kron(np.eye(n), A0), np.kron(np.eye(n), Gc), np.kron(np.eye(n), H), 0)

    def worst(tau):
        num, den = control.pade(tau, 6)
        delay = control.append(*([control.ss(control.tf(num, den))] * (2 * n)))
        gain = control.ss([], [], [], -np.kron(Aw, np.eye(2)))
        return float(np.max(control.feedback(plant, gain * delay, sign=1).poles().real))

    assert worst(0.97 * tau_c) < -1e-3 and worst(1.03 * tau_c) > 1e-3
    d = delay_margin_steps(c, PAPER_GAINS, DT, external_edges=ext)
    assert d == 2
    assert abs((d + 1) - tau_c / DT) <= 2.0


# ------------------------------------------------------------------- the disturbance gain

def _discrete_disturbance_ss(c):
    """The sampled formation loop, a held acceleration disturbance per vehicle, e = M p:
    built with Kronecker products from controller_state_space and discretize_zoh."""
    Ac, Bc, Cc, Dc = controller_state_space(PAPER_GAINS)
    Ad, Bd = discretize_zoh(Ac, Bc, DT)
    nc = Ac.shape[0]
    n1 = nc + 2
    N = c.n
    M = coupling_matrix(c)
    F = np.zeros((n1, n1))                  # one vehicle [p, v, xc] without its command
    F[0, 0] = F[1, 1] = 1.0
    F[0, 1] = DT
    F[2:, 2:] = Ad
    bu = np.r_[0.5 * DT * DT, DT, Bd[:, 2]]  # the command's column
    be = np.zeros((n1, 2))                  # the error's columns into the controller
    be[2:, :] = Bd[:, :2]
    Ku = np.r_[0.0, 0.0, Cc[0]]
    I = np.eye(N)
    Ep = np.kron(M, np.eye(2, n1))           # the state to [e_i, e_i'] of every vehicle
    U = np.kron(I, Ku[None, :]) + np.kron(I, Dc) @ Ep     # u_i = Cc xc_i + Dc [e_i, e_i']
    Phi = np.kron(I, F) + np.kron(I, bu[:, None]) @ U + np.kron(I, be) @ Ep
    Gam = np.kron(I, np.r_[0.5 * DT * DT, DT, np.zeros(nc)][:, None])
    C = np.kron(M, np.eye(1, n1))
    return Phi, Gam, C


@pytest.mark.parametrize("make,value", [(_tri, 1.01321), (_corner5, 1.65693)])
def test_disturbance_gain_matches_control_linfnorm(make, value):
    # sampled loop at 60 Hz (what the runtime runs) vs python-control's linfnorm of the
    # discrete system built here: within 1e-6 relative (measured 3e-9)
    control = pytest.importorskip("control")
    c = make()
    Phi, Gam, C = _discrete_disturbance_ss(c)
    ref = float(control.linfnorm(control.ss(Phi, Gam, C, np.zeros((c.n, c.n)), DT))[0])
    got = disturbance_gain(c, PAPER_GAINS, DT)
    assert got == pytest.approx(ref, rel=1e-6)
    assert got == pytest.approx(value, abs=1e-4)
    # the continuous loop (dt None) vs linfnorm of stability.closed_loop_matrix's system
    A, B, Cc = disturbance_system(c, PAPER_GAINS)
    ref_c = float(control.linfnorm(control.ss(A, B, Cc, np.zeros((c.n, c.n))))[0])
    assert disturbance_gain(c, PAPER_GAINS) == pytest.approx(ref_c, rel=1e-6)


def test_disturbance_system_is_the_discrete_loop_built_here():
    for c in (_tri(), _corner5()):
        Phi, Gam, C = _discrete_disturbance_ss(c)
        A, B, Cd = disturbance_system(c, PAPER_GAINS, DT)
        assert np.abs(A - Phi).max() < 1e-12
        assert np.abs(B - Gam).max() < 1e-15 and np.abs(Cd - C).max() < 1e-15


def test_disturbance_gain_methods_agree():
    # the frequency-response method (formations above FULL_STATES_MAX states) against the
    # full state-space hinf_norm: 1e-6 relative on 12 random 2..7-vehicle graphs, 60 Hz
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(40):
        n = int(rng.integers(2, 8))
        W = (rng.random((n, n)) < 0.4) * rng.uniform(0.3, 2.0, (n, n))
        np.fill_diagonal(W, 0.0)
        w_ref = np.zeros(n)
        w_ref[0] = 1.0
        c = Coupling(tuple(range(1, n + 1)), W, w_ref, 0)
        full = disturbance_gain(c, PAPER_GAINS, DT, method="full")
        if not np.isfinite(full):
            continue
        assert disturbance_gain(c, PAPER_GAINS, DT, method="sweep") == pytest.approx(full, rel=1e-6)
        checked += 1
        if checked == 12:
            break
    assert checked == 12


def test_normal_coupling_per_mode_gain():
    # a 5-ring where every vehicle also tracks the reference point: W symmetric with equal
    # row totals, so M is symmetric (normal) and the gain is the largest single-mode gain.
    # Continuous: 0.56536. At 60 Hz its lam = 1.539 mode is unstable (the sampled loop's
    # gain margin is 1.53, the continuous one 1.58): gain inf, delay margin -1.
    ring = np.array([[1.0 if abs(i - j) in (1, 4) else 0.0 for j in range(5)] for i in range(5)])
    c = Coupling(tuple(range(1, 6)), ring, np.ones(5), 0)
    modes = disturbance_gain(c, PAPER_GAINS, method="modes")
    assert modes == pytest.approx(disturbance_gain(c, PAPER_GAINS, method="full"), rel=1e-6)
    assert modes == pytest.approx(0.56536, abs=1e-4)
    assert disturbance_gain(c, PAPER_GAINS, DT) == float("inf")
    assert delay_margin_steps(c, PAPER_GAINS, DT) == -1
    with pytest.raises(ValueError, match="normal"):
        disturbance_gain(_tri(), PAPER_GAINS, method="modes")


# ------------------------------------------------------------------------- formca check

def test_check_prints_both_columns_without_control():
    code = ("import sys\nfrom formca.cli import main\nrc = main(['check', 'missions/paper.yaml'])\n"
            "print('control' in sys.modules, 'slycot' in sys.modules, rc)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120).stdout
    lines = out.splitlines()
    assert lines[-1] == "False False 0"                 # python-control never imported
    head = next(ln for ln in lines if ln.startswith("representation"))
    assert "delay margin" in head and "dist. gain" in head
    ref = [ln for ln in lines if ln.startswith("reference [")]
    assert ref and all("0.000 s (0 st)" in ln and " 1.013 " in ln for ln in ref)
    uo1 = next(ln for ln in lines if ln.startswith("reference + UO->1"))
    assert "0.033 s (2 st)" in uo1 and " 0.706 " in uo1      # 2 steps at 60 Hz
    assert "all 8 representations are stable" in out


def test_check_cli_subprocess():
    out = subprocess.run([sys.executable, "-m", "formca", "check", "missions/paper.yaml"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0
    assert out.stdout.count("0.000 s (0 st)") == 6           # 5 segments + UO->2
    assert "dist. gain" in out.stdout and "delay margin" in out.stdout


def test_synthesized_controller_gets_a_margin(tmp_path):
    # controller: synthesized (the cached re-synthesis): every stable row gets a finite
    # positive or capped margin; measured on the paper triangle with the radio's default
    # 1 s propagation 7 steps (0.117 s; 9 steps with held states), disturbance gain 0.842
    pytest.importorskip("control")
    pytest.importorskip("slycot")
    from executor.control.stability import certificate_table
    from formats.mission import load_mission

    text = (ROOT / "missions" / "paper.yaml").read_text().replace("controller: paper",
                                                                  "controller: synthesized")
    text = text.replace("../maps/paper.yaml", str(ROOT / "maps" / "paper.yaml"))
    m = tmp_path / "synth.yaml"
    m.write_text(text)
    rows = certificate_table(load_mission(m))
    assert rows[0].delay.steps == 7 and rows[0].delay.seconds == pytest.approx(7 / 60, abs=1e-9)
    assert rows[0].delay.horizon_s == 1.0
    assert rows[0].dist_gain == pytest.approx(0.8417, abs=1e-3)
    for r in rows:
        assert r.stable and (r.delay.capped or 0 < r.delay.steps < DEFAULT_CAP)
        assert 0 < r.dist_gain < np.inf
