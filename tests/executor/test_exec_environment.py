"""The disturbed world (executor/sim/environment.py, formats/environment.py) against
independent models: the formation's steady state under a constant wind against the closed
loop's DC gain, the gust response against its H-infinity norm, both simulators against each
other, pure drift, the current fields' closed forms and grids, the Gauss-Markov statistics,
drifting UOs, and the loader's one-line errors.

The linear models here are built from executor/control/linear.py ``controller_state_space``
(the controller's own matrices) and the mission's topology only: the coupling matrix, the
vehicle loops, their sampling and the disturbance inputs are assembled in this file, never
taken from the runtime. The measured numbers are in docs/validation.md.
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.linalg import expm

from executor.control.linear import controller_state_space, hinf_norm
from formats.errors import EXIT_BAD_INPUT, InputError
from formats.yamlio import Node
from tests.executor.conftest import MISSIONS, ROOT
from tests.harness import RecordingSimulator, straight_schedule

#: control period of the runtime [s] (RuntimeConfig: 60 Hz control, 4 physics sub-steps)
DT = 1.0 / 60.0
SUBSTEPS = 4


# =============================================================================== helpers

def paper_fleet(tmp_path: Path, *, duration_s: float, controller: str = "paper",
                environment: dict | None = None, seed: int = 0, vehicles: list | None = None,
                uos: list | None = None, drag: float | None = None):
    """missions/paper.yaml's fleet and formation on a 400 m straight open-water route (the
    goal lies beyond what ``duration_s`` covers, so every run lasts exactly ``duration_s``),
    with ``environment`` (a mapping, parsed by the mission loader) and extra keys."""
    from formats.mission import load_mission

    doc = yaml.safe_load((MISSIONS / "paper.yaml").read_text())
    (tmp_path / "open.yaml").write_text("name: open\nbounds: [-40, -60, 420, 60]\n"
                                        "start: [0, 0]\ngoal: [400, 0]\nobstacles: []\n")
    doc.update(map="open.yaml", duration_s=duration_s, controller=controller, seed=seed)
    if environment is not None:
        doc["environment"] = environment
    if vehicles is not None:
        doc["vehicles"] = vehicles
    if uos is not None:
        doc["uos"] = uos
    if drag is not None:
        doc["vehicle_defaults"] = {**doc["vehicle_defaults"], "water_drag_per_s": drag}
    f = tmp_path / f"env_{controller}_{seed}_{len(list(tmp_path.glob('env_*.yaml')))}.yaml"
    f.write_text(yaml.safe_dump(doc))
    return load_mission(f)


def fly(mission, out: Path, *, simulator=None, log_hz: float = 60.0, level2: str = "off"):
    """Run ``mission`` on its straight route (PyBullet unless ``simulator``); returns (t (S,),
    P (S, N, 2) vehicle positions, formation errors (S, N), trajectory columns, Summary)."""
    from executor.runtime import RuntimeConfig, run
    from executor.sim.outputs import read_trajectory

    summ = run(mission, straight_schedule(mission), out_dir=out, plots=False, level2=level2,
               config=RuntimeConfig(log_hz=log_hz), simulator=simulator)
    tr = read_trajectory(out / "trajectory.csv")
    veh = tr["kind"] == "vehicle"
    n = len(mission.vehicles)
    ids = tr["id"][veh].reshape(-1, n)
    assert (ids == np.array(mission.ids)).all()            # vehicles in mission order
    t = tr["t"][veh].reshape(-1, n)[:, 0]
    P = np.stack([tr["x"][veh].reshape(-1, n), tr["y"][veh].reshape(-1, n)], axis=-1)
    err = tr["formation_error"][veh].reshape(-1, n)
    return t, P, err, tr, summ


def coupling_of(mission) -> np.ndarray:
    """The formation's coupling matrix M = I - W / (row weight + reference weight), built
    here from the topology (docs/design.md: vehicle i's error is p_i minus the weighted mean
    of where its reaction nodes put it; the RV also weighs the reference point with 1)."""
    from formats.roles import resolve_reference_vehicle

    ids = list(mission.ids)
    n = len(ids)
    W = np.zeros((n, n))
    for src, dst in mission.formation.edges:         # "a->b": b reacts to a
        W[ids.index(dst), ids.index(src)] = 1.0
    w_ref = np.zeros(n)
    w_ref[ids.index(resolve_reference_vehicle(mission))] = 1.0
    w_ref[(W.sum(axis=1) + w_ref) == 0] = 1.0
    return np.eye(n) - W / (W.sum(axis=1) + w_ref)[:, None]


def _vehicle_rows(M: np.ndarray, Cc: np.ndarray, Dc: np.ndarray, nc: int):
    """Per-vehicle state slices of the formation loop and the command row u_i over the
    stacked state [p_i, v_i, xc_i]_i."""
    n = M.shape[0]
    s = nc + 2
    N = n * s
    rows = []
    for i in range(n):
        U = np.zeros(N)
        U[i * s + 2:i * s + 2 + nc] = Cc[0]
        for j in range(n):
            U[j * s] += Dc[0, 0] * M[i, j]          # e_i  = sum_j M_ij p_j
            U[j * s + 1] += Dc[0, 1] * M[i, j]      # e_i' = sum_j M_ij v_j
        rows.append(U)
    return s, N, rows


def formation_loop(gains, M: np.ndarray):
    """Continuous closed loop of the formation, one axis: p_i'' = u_i + d_i, u_i from the
    controller reading (e_i, e_i') = (M p, M p')_i. Input d (N,) [m/s^2], output p (N,) [m]
    (each vehicle's displacement from its nominal slot)."""
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    nc = Ac.shape[0]
    n = M.shape[0]
    s, N, rows = _vehicle_rows(M, Cc, Dc, nc)
    A, B, C = np.zeros((N, N)), np.zeros((N, n)), np.zeros((n, N))
    for i, U in enumerate(rows):
        xs = slice(i * s + 2, i * s + 2 + nc)
        A[i * s, i * s + 1] = 1.0
        A[i * s + 1] = U
        B[i * s + 1, i] = 1.0
        A[xs, xs] += Ac
        for j in range(n):
            A[xs, j * s] += Bc[:, 0] * M[i, j]
            A[xs, j * s + 1] += Bc[:, 1] * M[i, j]
        A[xs] += np.outer(Bc[:, 2], U)
        C[i, i * s] = 1.0
    return A, B, C


def sampled_formation_loop(gains, M: np.ndarray, dt: float = DT, substeps: int = SUBSTEPS):
    """The same loop as the runtime samples it: the controller discretised by exact ZOH at
    ``dt``, the command and the disturbance held over the period, the plant advanced by
    ``substeps`` semi-implicit Euler steps (v += a h, p += v h; both simulators' integrator).
    Returns (Phi, G, C): x+ = Phi x + G d, p = C x."""
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    nc = Ac.shape[0]
    n = M.shape[0]
    blk = np.zeros((nc + 3, nc + 3))
    blk[:nc, :nc], blk[:nc, nc:] = Ac, Bc
    E = expm(blk * dt)
    Ad, Bd = E[:nc, :nc], E[:nc, nc:]
    h = dt / substeps
    cp = h * h * substeps * (substeps + 1) / 2.0    # p gains sum_{m=1..S} m h^2 a
    s, N, rows = _vehicle_rows(M, Cc, Dc, nc)
    Phi, G, C = np.zeros((N, N)), np.zeros((N, n)), np.zeros((n, N))
    for i, U in enumerate(rows):
        p, v, xs = i * s, i * s + 1, slice(i * s + 2, i * s + 2 + nc)
        Phi[p, p], Phi[p, v] = 1.0, dt
        Phi[p] += cp * U
        G[p, i] = cp
        Phi[v, v] = 1.0
        Phi[v] += dt * U
        G[v, i] = dt
        Phi[xs, xs] += Ad
        for j in range(n):
            Phi[xs, j * s] += Bd[:, 0] * M[i, j]
            Phi[xs, j * s + 1] += Bd[:, 1] * M[i, j]
        Phi[xs] += np.outer(Bd[:, 2], U)
        C[i, p] = 1.0
    return Phi, G, C


def simulate(Phi, G, C, d: np.ndarray) -> np.ndarray:
    """Response of the sampled loop from rest to d (K, N, 2): p (K + 1, N, 2), p[0] = 0."""
    x = np.zeros((Phi.shape[0], 2))
    out = [C @ x]
    for dk in d:
        x = Phi @ x + G @ dk
        out.append(C @ x)
    return np.array(out)


def sampled_hinf(Phi, G, C, dt: float = DT) -> float:
    """H-infinity norm of the sampled loop (the l2 gain of the held input sequence to the
    sampled outputs): a dense sweep of the unit circle refined around its peak."""
    from scipy.optimize import minimize_scalar

    eye = np.eye(Phi.shape[0])

    def sv(w):
        return np.linalg.svd(C @ np.linalg.solve(np.exp(1j * w * dt) * eye - Phi, G),
                             compute_uv=False)[0]

    ws = np.logspace(-3, math.log10(math.pi / dt), 2000)
    val = np.array([sv(w) for w in ws])
    k = int(np.argmax(val))
    r = minimize_scalar(lambda w: -sv(w), bounds=(ws[max(k - 1, 0)], ws[min(k + 1, len(ws) - 1)]),
                        method="bounded", options={"xatol": 1e-9})
    return float(max(val[k], -r.fun))


def linear_range_m(mission) -> float:
    """The governor's linear range |e_c| [m] (GovernorParams.lin_frac max_accel / peak_p)."""
    from executor.control.controller import GovernorParams, gains_for
    from executor.control.linear import command_peaks

    peak_p, _ = command_peaks(gains_for(mission), DT)
    return GovernorParams().lin_frac * min(v.max_accel for v in mission.vehicles) / peak_p


def environment_model(env: dict, vehicles=None, steps: int = 10, seed: int = 0,
                      base_dir: Path = Path(".")):
    from executor.sim.environment import EnvironmentModel
    from formats.environment import parse_environment
    from formats.mission import VehicleSpec

    parsed = parse_environment(Node(env, "m.yaml", "environment"), base_dir)
    return EnvironmentModel(parsed, vehicles or [VehicleSpec(id=1)], DT, steps, seed)


# ====================================================== 1. constant wind: the DC gain

#: wind force [N] on every vehicle; 10 kg vehicles: 0.05, 0.03 m/s^2 (inside the linear range)
WIND_N = (0.5, 0.3)


@pytest.mark.scenario
@pytest.mark.parametrize("controller", ["paper", "synthesized"])
def test_constant_wind_steady_displacement_is_the_dc_gain(tmp_path, controller):
    # 75 s of cruise: the slowest mode (-0.096 + 0.61j /s paper, -0.122 synthesized) has
    # decayed to < 1e-3 of its start. The calm run with the same seed removes everything
    # but the wind's response (the loop is linear: the error stays in the governor's range).
    from executor.control.controller import gains_for

    calm = paper_fleet(tmp_path, duration_s=75.0, controller=controller)
    windy = paper_fleet(tmp_path, duration_s=75.0, controller=controller,
                        environment={"wind": {"force_n": list(WIND_N)}})
    t0, P0, _, _, s0 = fly(calm, tmp_path / "calm")
    t1, P1, err1, _, s1 = fly(windy, tmp_path / "wind")
    assert (t0 == t1).all() and t1[-1] == pytest.approx(75.0)
    assert s0.details["saturated_fraction"] == s1.details["saturated_fraction"] == 0.0
    dp = P1 - P0                                                  # (S, N, 2) [m]

    M = coupling_of(windy)
    gains = gains_for(windy)
    mass = np.array([v.mass_kg for v in windy.vehicles])
    d = np.asarray(WIND_N)[None, :] / mass[:, None]               # (N, 2) [m/s^2]

    # the DC gain of the continuous formation loop, two ways
    import control

    A, B, C = formation_loop(gains, M)
    assert np.linalg.eigvals(A).real.max() < -0.09
    dc = -C @ np.linalg.solve(A, B)
    assert np.asarray(control.dcgain(control.ss(A, B, C, 0))) == pytest.approx(dc, abs=1e-9)
    # = -k2/k3 M^-1: the PI integrates theta, so theta'' = 0 leaves k2 u = k3 e, u = -d
    assert dc == pytest.approx(-gains.k2 / gains.k3 * np.linalg.inv(M), abs=1e-9)
    expect = dc @ d                                               # (N, 2) [m]
    # the paper triangle under a uniform 0.05 m/s^2: 0.1355 m (1, 3), 0.1054 m (RV 2)
    assert expect[:, 0] == pytest.approx([0.13554, 0.10542, 0.13554], abs=1e-5)

    steady = dp[-1]
    assert steady == pytest.approx(expect, rel=0.02, abs=0.002)
    assert np.abs(steady - expect).max() < 5e-4                   # measured 6e-5 m

    # the formation_error column: the RV's distance to the reference point, the others'
    # distance to their slot moved to the RV (docs/formats.md)
    from formats.roles import resolve_reference_vehicle

    rv = list(windy.ids).index(resolve_reference_vehicle(windy))
    fe = np.linalg.norm(np.where(np.arange(len(M))[:, None] == rv, expect, expect - expect[rv]),
                        axis=1)
    assert err1[-1] == pytest.approx(fe, rel=0.02, abs=0.002)

    # the whole response, against the sampled loop driven by the same held force
    Phi, G, Cs = sampled_formation_loop(gains, M)
    pred = simulate(Phi, G, Cs, np.broadcast_to(d, (len(t1) - 1, *d.shape)))
    assert np.abs(pred - dp).max() < 3e-4           # 4-decimal rounding of two files: 1e-4
    assert np.abs(np.einsum("ij,kjd->kid", M, dp)).max() < linear_range_m(windy)


# ========================================= 2. gusts: bounded by the H-infinity norm

GUST_SIGMA_N, GUST_TAU_S, GUST_SEEDS, GUST_T = 0.15, 2.0, range(8), 60.0


#: H-infinity norm of the formation loop d -> p and its peak frequency [rad/s]
HINF = {"paper": (8.2605, 0.603), "synthesized": (6.8786, 0.629)}


@pytest.mark.scenario
@pytest.mark.parametrize("controller", ["paper", "synthesized"])
def test_gust_response_within_hinf_norm_times_input_norm(tmp_path, controller):
    # ||p_gust - p_calm||_2 <= gamma ||F / m||_2 over every seed, gamma the H-infinity norm
    # of the formation loop from the acceleration disturbance of every vehicle to every
    # vehicle's displacement (per axis; the two axes are the same loop). The l2 norms are
    # over vehicles, axes and the 60 Hz samples, times sqrt(dt).
    from executor.control.controller import gains_for
    from executor.sim.environment import EnvironmentModel

    probe = paper_fleet(tmp_path, duration_s=GUST_T, controller=controller)
    M = coupling_of(probe)
    gains = gains_for(probe)
    A, B, C = formation_loop(gains, M)
    gamma, w_peak = hinf_norm(A, B, C)
    Phi, G, Cs = sampled_formation_loop(gains, M)
    gamma_s = sampled_hinf(Phi, G, Cs)
    assert gamma == pytest.approx(HINF[controller][0], abs=1e-3)
    assert w_peak == pytest.approx(HINF[controller][1], abs=0.01)
    assert gamma_s == pytest.approx(gamma, rel=0.02)             # sampling adds 1.2 %
    lin = linear_range_m(probe)

    ratios = []
    for seed in GUST_SEEDS:
        calm = paper_fleet(tmp_path, duration_s=GUST_T, seed=seed, controller=controller)
        gust = paper_fleet(tmp_path, duration_s=GUST_T, seed=seed, controller=controller,
                           environment={"wind": {"gust_sigma_n": GUST_SIGMA_N,
                                                 "gust_tau_s": GUST_TAU_S}})
        t0, P0, *_ = fly(calm, tmp_path / f"calm{seed}")
        t1, P1, _, _, s1 = fly(gust, tmp_path / f"gust{seed}")
        assert (t0 == t1).all() and s1.details["saturated_fraction"] == 0.0
        dp = P1 - P0
        env = EnvironmentModel(gust.environment, gust.vehicles, DT, len(t1), seed)
        d = env.wind[:len(t1) - 1]                  # the held inputs before the last sample
        # linear regime: the sampled loop reproduces the run to the files' rounding, and the
        # local errors stay inside the governor's linear range
        assert np.abs(simulate(Phi, G, Cs, d) - dp).max() < 3e-4
        assert np.linalg.norm(np.einsum("ij,kjd->kid", M, dp), axis=-1).max() < 0.6 * lin
        u_norm = math.sqrt(float((d ** 2).sum()) * DT)
        y_norm = math.sqrt(float((dp ** 2).sum()) * DT)
        ratios.append(y_norm / (gamma * u_norm))
    ratios = np.array(ratios)
    assert ratios.max() <= 1.0          # measured 0.20 .. 0.29 (paper), 0.22 .. 0.31 (synth.)
    assert ratios.min() > 0.1                                     # the gusts did act


# ================================================== 3. both simulators, one disturbed run

DISTURBED = {"current": {"velocity": [0.2, -0.1],
                         "field": {"kind": "canal_jet", "center": [0, 2], "direction_deg": 10,
                                   "peak_mps": 0.3, "width_m": 8},
                         "variation": {"sigma_mps": 0.03, "tau_s": 5.0}},
             "wind": {"force_n": [0.4, 0.2], "gust_sigma_n": 0.3, "gust_tau_s": 2.0}}


@pytest.mark.scenario
def test_pybullet_and_double_integrator_agree_on_a_disturbed_run(tmp_path):
    # current (uniform + canal jet + Gauss-Markov variation) with drag 0.1 /s, mean wind and
    # gusts, vehicle 2 heavier: both simulators get u + the same disturbance; measured max
    # difference 8e-15 m in position, 6e-15 m/s in velocity over 20 s.
    from executor.sim.simulator import DoubleIntegrator
    from executor.sim.world import World

    veh = [{"id": 1}, {"id": 2, "mass_kg": 12.0}, {"id": 3}]
    m = paper_fleet(tmp_path, duration_s=20.0, environment=DISTURBED, vehicles=veh, drag=0.1,
                    seed=3)
    rec = {}

    def factory(kind):
        def make(obstacles, physics_hz):
            sim = (DoubleIntegrator(obstacles, physics_hz=physics_hz) if kind == "di"
                   else World(obstacles, physics_hz=physics_hz))
            rec[kind] = RecordingSimulator(sim, 3)
            return rec[kind]
        return make

    _, Pd, _, _, sd = fly(m, tmp_path / "di", simulator=factory("di"))
    _, Pb, _, _, sb = fly(m, tmp_path / "pb", simulator=factory("pb"))
    a, b = np.array(rec["di"].states), np.array(rec["pb"].states)
    assert a.shape == b.shape == (1201, 3, 6)     # every control step of 20 s
    assert np.abs(a[:, :, 0:2] - b[:, :, 0:2]).max() < 1e-13
    assert np.abs(a[:, :, 3:5] - b[:, :, 3:5]).max() < 1e-13
    assert np.abs(Pd - Pb).max() <= 1e-4                          # at most one rounding unit
    assert sd.max_formation_error_m == pytest.approx(sb.max_formation_error_m, abs=1e-9)
    # and the disturbance did move the fleet (vs no environment at all)
    _, Pc, *_ = fly(replace(m, environment=None), tmp_path / "calm",
                    simulator=lambda o, physics_hz: DoubleIntegrator(o, physics_hz=physics_hz))
    assert np.abs(Pd - Pc).max() > 0.05


# ================================================================= 4. pure drift

@pytest.mark.parametrize("sim_kind", ["double_integrator", "pybullet"])
def test_undragged_vehicle_moves_with_uniform_current(sim_kind):
    # water_drag_per_s 0, no command: the disturbance is exactly 0 and the vehicle, started
    # at rest in the water, keeps the current's velocity (exactly) and drifts p0 + v_c t
    # (measured 3e-13 m after 10 s of 2400 sub-steps).
    from executor.sim.simulator import DoubleIntegrator
    from executor.sim.world import World
    from formats.mission import VehicleSpec

    vc = np.array([0.3, -0.2])
    K = 600
    em = environment_model({"current": {"velocity": vc.tolist()}},
                           [VehicleSpec(id=1), VehicleSpec(id=2, mass_kg=3.0)], steps=K)
    sim = DoubleIntegrator((), physics_hz=240.0) if sim_kind == "double_integrator" else World()
    try:
        p0 = np.array([[0.0, 0.0], [3.0, 4.0]])
        sim.add_bodies(p0, np.array([0.3, 0.3]))
        sim.set_states(np.arange(2), p0, em.current_at(p0, 0))
        for k in range(K):
            A = sim.read_pv(2)
            em.step(k, A)
            assert (em.dist == 0.0).all()
            assert np.abs(A[:, 3:5] - vc).max() <= 1e-12
            assert np.abs(A[:, 0:2] - (p0 + k * DT * vc)).max() < 1e-11
            sim.step(em.dist.copy(), SUBSTEPS)
    finally:
        sim.close()


def test_undragged_vehicle_follows_a_vortex_to_first_order():
    # In a non-uniform current a drag-free vehicle is steered by dv_c/dt along its predicted
    # path p + v dt, which ignores the sub-steps' own displacement (5/8 dt^2 a): its velocity
    # relative to the water grows by O(dt) per second. Measured here: 4.8e-5 m/s after 10 s
    # at r = 8 m of a 0.5 m/s, 5 m core vortex (the water moves at 0.31 m/s there), and the
    # radius drifts by 3e-4 m.
    from executor.sim.simulator import DoubleIntegrator

    K = 600
    em = environment_model({"current": {"field": {"kind": "vortex", "center": [5, 0],
                                                   "peak_mps": 0.5, "core_m": 5}}}, steps=K)
    sim = DoubleIntegrator((), physics_hz=240.0)
    p0 = np.array([[-3.0, 0.0]])
    sim.add_bodies(p0, np.array([0.3]))
    sim.set_states(np.arange(1), p0, em.current_at(p0, 0))
    slip = 0.0
    for k in range(K):
        A = sim.read_pv(1)
        em.step(k, A)
        slip = max(slip, float(np.abs(A[0, 3:5] - em.current_at(A[:, 0:2], k)[0]).max()))
        sim.step(em.dist.copy(), SUBSTEPS)
    r = math.hypot(A[0, 0] - 5.0, A[0, 1])
    assert r == pytest.approx(8.0, abs=3e-3)          # it circles with the water
    assert slip < 5e-4


# ============================================================ 5. the current fields

def test_analytic_fields_match_their_closed_forms():
    # formats/environment.py CurrentField: canal_jet peak exp(-(n / width)^2) along the
    # direction, shear rate * n, vortex a counter-clockwise Rankine vortex; n the lateral
    # offset from the line through center (left positive); plus the uniform velocity.
    u0 = np.array([0.1, -0.2])
    c = np.array([3.0, -1.0])
    pts = np.array([[3.0, -1.0], [0.0, 0.0], [5.0, 4.0], [-7.0, 2.5], [3.5, -1.2],
                    [20.0, -30.0], [3.0, 1.0]])
    th = math.radians(30.0)
    dirv = np.array([math.cos(th), math.sin(th)])
    lat = (pts - c) @ np.array([-math.sin(th), math.cos(th)])

    def field(kind, **kw):
        env = {"current": {"velocity": u0.tolist(),
                           "field": {"kind": kind, "center": c.tolist(), **kw}}}
        return environment_model(env).current_at(pts, 0)

    jet = field("canal_jet", direction_deg=30.0, peak_mps=0.5, width_m=4.0)
    expect = u0 + 0.5 * np.exp(-(lat / 4.0) ** 2)[:, None] * dirv
    assert jet == pytest.approx(expect, abs=1e-12)

    shear = field("shear", direction_deg=30.0, rate_per_s=0.02)
    assert shear == pytest.approx(u0 + 0.02 * lat[:, None] * dirv, abs=1e-12)

    vortex = field("vortex", peak_mps=0.5, core_m=2.0)
    rel = pts - c
    r = np.hypot(*rel.T)
    vt = np.where(r < 2.0, 0.5 * r / 2.0, 0.5 * 2.0 / np.where(r > 0, r, 1.0))
    tang = np.column_stack([-rel[:, 1], rel[:, 0]]) / np.where(r > 0, r, 1.0)[:, None]
    assert vortex == pytest.approx(u0 + vt[:, None] * tang, abs=1e-12)
    assert vortex[0] == pytest.approx(u0, abs=0.0)               # calm at the centre
    assert np.hypot(*(vortex[-1] - u0)) == pytest.approx(0.5, abs=1e-12)   # r = core: peak
    # counter-clockwise: at (c + (0, 2)) the water flows towards -x
    assert (vortex[-1] - u0) == pytest.approx([-0.5, 0.0], abs=1e-12)


def _bilinear(x, y):
    return (np.stack([0.3 + 0.05 * x - 0.02 * y + 0.01 * x * y,
                      -0.1 + 0.03 * x + 0.04 * y - 0.005 * x * y], axis=-1))


@pytest.mark.parametrize("fmt", ["csv", "npz"])
def test_grid_field_is_bilinear_inside_and_held_at_the_edge(tmp_path, fmt):
    # A bilinear field on an uneven grid is reproduced exactly inside; outside, the value
    # at the nearest edge point (coordinates clamped) is held. CSV rows in any order.

    gx = np.array([-2.0, 0.0, 1.5, 5.0, 9.0])
    gy = np.array([-1.0, 0.5, 3.0, 4.0])
    X, Y = np.meshgrid(gx, gy)                                    # (ny, nx)
    V = _bilinear(X, Y)
    if fmt == "csv":
        rows = np.column_stack([X.ravel(), Y.ravel(), V[..., 0].ravel(), V[..., 1].ravel()])
        rows = rows[np.random.default_rng(1).permutation(len(rows))]
        (tmp_path / "cur.csv").write_text("x,y,vx,vy\n" + "\n".join(
            ",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    else:
        np.savez(tmp_path / "cur.npz", x=gx, y=gy, vx=V[..., 0], vy=V[..., 1])
    m = paper_fleet(tmp_path, duration_s=1.0, environment={
        "current": {"velocity": [0.01, 0.02], "field": {"kind": "grid", "file": f"cur.{fmt}"}}})
    fld = m.environment.current.field
    assert fld.kind == "grid" and fld.file == f"cur.{fmt}"
    assert fld.echo() == {"kind": "grid", "file": f"cur.{fmt}", "nx": 5, "ny": 4}
    from executor.sim.environment import EnvironmentModel

    em = EnvironmentModel(m.environment, m.vehicles, DT, 2, 0)
    rng = np.random.default_rng(7)
    inside = np.column_stack([rng.uniform(-2, 9, 200), rng.uniform(-1, 4, 200)])
    inside = np.vstack([inside, np.column_stack([X.ravel(), Y.ravel()])])   # the nodes too
    u0 = np.array([0.01, 0.02])
    assert em.current_at(inside, 0) == pytest.approx(_bilinear(*inside.T) + u0, abs=1e-12)
    outside = np.array([[-10.0, 0.0], [20.0, 2.0], [3.0, -7.0], [3.0, 12.0], [-5.0, -5.0],
                        [30.0, 30.0], [-3.0, 3.5]])
    clamped = np.column_stack([np.clip(outside[:, 0], -2, 9), np.clip(outside[:, 1], -1, 4)])
    assert em.current_at(outside, 0) == pytest.approx(_bilinear(*clamped.T) + u0, abs=1e-12)


# ========================================================= 6. Gauss-Markov statistics

def test_gauss_markov_std_and_lag1_autocorrelation():
    # x_{k+1} = a x_k + sigma sqrt(1 - a^2) w_k, a = exp(-dt / tau), x_0 ~ N(0, sigma^2):
    # C independent series of T samples. Estimators and their standard errors (Gaussian
    # AR(1)): s^2 = mean x^2, sd(s^2) / sigma^2 = sqrt(2 (1 + a^2) / (1 - a^2) / (C T));
    # r1 = sum x_k x_k+1 / sum x_k^2, sd(r1) = sqrt((1 - a^2) / (C T)); the std of x_0 and
    # x_T-1 across the series, sd = sigma / sqrt(2 C). Tolerance: 5 standard errors.
    from executor.sim.environment import gauss_markov

    sigma, tau, dt, T, C = 1.7, 0.5, 0.1, 400, 10_000
    a = math.exp(-dt / tau)
    x = gauss_markov(np.random.default_rng(42), T, (C,), sigma, tau, dt)
    assert x.shape == (T, C)
    s2 = float(np.mean(x ** 2))
    se_s2 = sigma ** 2 * math.sqrt(2 * (1 + a * a) / (1 - a * a) / (C * T))
    assert abs(s2 - sigma ** 2) < 5 * se_s2
    r1 = float(np.sum(x[:-1] * x[1:]) / np.sum(x[:-1] ** 2))
    assert abs(r1 - a) < 5 * math.sqrt((1 - a * a) / (C * (T - 1)))
    r2 = float(np.sum(x[:-2] * x[2:]) / np.sum(x[:-2] ** 2))
    assert abs(r2 - a * a) < 5 * math.sqrt((1 + a * a) * (1 - a * a) / (C * (T - 2)))
    for row in (x[0], x[-1]):                       # stationary from the first sample on
        assert abs(float(np.std(row)) - sigma) < 5 * sigma / math.sqrt(2 * C)
    assert abs(float(np.mean(x))) < 5 * sigma * math.sqrt((1 + a) / (1 - a) / (C * T))
    # seeded; zero sigma: zeros
    again = gauss_markov(np.random.default_rng(42), T, (C,), sigma, tau, dt)
    assert (again == x).all()
    assert (gauss_markov(np.random.default_rng(0), 5, (3, 2), 0.0, 1.0, dt) == 0).all()


def test_gusts_are_per_vehicle_and_scaled_by_mass():
    # EnvironmentModel.wind = (force_n + gust) / mass_kg per vehicle: the mean, the std
    # gust_sigma_n / mass_kg (5 standard errors, as above) and independent vehicles.
    from formats.mission import VehicleSpec

    K, tau, sig = 60_000, 0.5, 2.0
    vs = [VehicleSpec(id=1, mass_kg=10.0), VehicleSpec(id=2, mass_kg=4.0)]
    em = environment_model({"wind": {"force_n": [1.0, -2.0], "gust_sigma_n": sig,
                                     "gust_tau_s": tau}}, vs, steps=K, seed=5)
    w = em.wind * np.array([10.0, 4.0])[None, :, None]           # back to newtons
    a = math.exp(-DT / tau)
    g = w - np.array([1.0, -2.0])
    ess = K * (1 - a) / (1 + a)                                   # effective samples
    assert np.abs(g.mean(axis=0)).max() < 5 * sig / math.sqrt(ess)
    se_s = sig * math.sqrt((1 + a * a) / (1 - a * a) / (2 * K))
    assert np.abs(g.std(axis=0) - sig).max() < 5 * se_s
    corr = np.corrcoef(g.reshape(K, 4).T)
    assert np.abs(corr - np.eye(4)).max() < 5 / math.sqrt(ess)
    assert (em.wind[0, 0] * 10.0 != em.wind[0, 1] * 4.0).all()


# =========================================================== 7. drifting UOs

@pytest.mark.scenario
def test_drifting_uo_moves_with_the_current(tmp_path):
    # A drifting UO at rest is carried by the uniform current from its spawn on; a drifting
    # UO with its own velocity moves at velocity + current; a non-drifting one ignores it.
    # All three far from the route (no reaction).
    vc = np.array([0.25, 0.1])
    uos = [{"id": 91, "t_spawn": 2.0, "position": [30.0, 45.0], "drifting": True},
           {"id": 92, "t_spawn": 0.0, "position": [10.0, -45.0], "velocity": [0.5, 0.0],
            "drifting": True},
           {"id": 93, "t_spawn": 0.0, "position": [40.0, -50.0]}]
    m = paper_fleet(tmp_path, duration_s=12.0, uos=uos,
                    environment={"current": {"velocity": vc.tolist()}})
    _, _, _, tr, summ = fly(m, tmp_path / "out", level2="auto", log_hz=20.0)
    assert summ.details["level2"] == "on"
    uo = tr["kind"] == "uo"
    for uid, p0, v, t0 in ((91, (30.0, 45.0), vc, 2.0), (92, (10.0, -45.0), vc + [0.5, 0.0], 0.0),
                           (93, (40.0, -50.0), np.zeros(2), 0.0)):
        rows = uo & (tr["id"] == uid)
        t = tr["t"][rows]
        assert t[0] == pytest.approx(t0) and t[-1] == pytest.approx(12.0)
        p = np.column_stack([tr["x"][rows], tr["y"][rows]])
        assert p == pytest.approx(np.asarray(p0) + (t - t0)[:, None] * v, abs=1.5e-4)
        vel = np.column_stack([tr["vx"][rows], tr["vy"][rows]])
        assert vel == pytest.approx(np.broadcast_to(v, vel.shape), abs=1e-4)


# ========================================================= 8. loader errors

BASE = """name: e
map: open.yaml
vehicles: [{id: 1}, {id: 2}]
formation: {reference: {1: [0, 0], 2: [-3, 0]}, topology: ["1<->2"]}
"""

#: (name, extra YAML, files to write, the error after "<file>: ")
LOADER_ERRORS = [
    ("unknown_field_kind", "environment: {current: {field: {kind: tide, peak_mps: 1}}}\n", {},
     "environment.current.field.kind: must be one of canal_jet, shear, vortex, grid, got 'tide'"),
    ("negative_drag_default", "vehicle_defaults: {water_drag_per_s: -0.5}\n", {},
     "vehicle_defaults.water_drag_per_s: must be >= 0, got -0.5"),
    ("zero_mass", "vehicle_defaults: {mass_kg: 0}\n", {},
     "vehicle_defaults.mass_kg: must be > 0, got 0"),
    ("missing_grid", "environment: {current: {field: {kind: grid, file: nothere.csv}}}\n", {},
     "environment.current.field.file: current grid file not found: {dir}/nothere.csv"),
    ("csv_header", "environment: {current: {field: {kind: grid, file: g.csv}}}\n",
     {"g.csv": "x,y,u,v\n0,0,0,0\n1,0,0,0\n0,1,0,0\n1,1,0,0\n"},
     "environment.current.field.file: g.csv: the first line must be the header x,y,vx,vy"),
    ("csv_irregular", "environment: {current: {field: {kind: grid, file: g.csv}}}\n",
     {"g.csv": "x,y,vx,vy\n0,0,0,0\n1,0,0,0\n0,1,0,0\n2,1,0,0\n"},
     "environment.current.field.file: g.csv: 4 nodes do not form a regular grid "
     "(3 x values, 2 y values)"),
    ("csv_duplicate", "environment: {current: {field: {kind: grid, file: g.csv}}}\n",
     {"g.csv": "x,y,vx,vy\n0,0,0,0\n1,0,0,0\n0,1,0,0\n0,1,0,0\n"},
     "environment.current.field.file: g.csv: a grid node appears twice (and another is missing)"),
    ("npz_shape", "environment: {current: {field: {kind: grid, file: g.npz}}}\n",
     {"g.npz": dict(x=[0.0, 1.0, 2.0], y=[0.0, 1.0], vx=np.zeros((3, 2)), vy=np.zeros((2, 3)))},
     "environment.current.field.file: g.npz: vx has shape (3, 2), expected (ny, nx) = (2, 3)"),
    ("npz_order", "environment: {current: {field: {kind: grid, file: g.npz}}}\n",
     {"g.npz": dict(x=[0.0, 2.0, 1.0], y=[0.0, 1.0], vx=np.zeros((2, 3)), vy=np.zeros((2, 3)))},
     "environment.current.field.file: g.npz: x must be strictly increasing"),
    ("npz_missing_array", "environment: {current: {field: {kind: grid, file: g.npz}}}\n",
     {"g.npz": dict(x=[0.0, 1.0], y=[0.0, 1.0], vx=np.zeros((2, 2)))},
     "environment.current.field.file: g.npz: missing array(s) vy"),
    ("gust_tau_zero", "environment: {wind: {gust_sigma_n: 1.0, gust_tau_s: 0}}\n", {},
     "environment.wind.gust_tau_s: must be > 0, got 0"),
    ("unknown_env_key", "environment: {waves: {height_m: 1}}\n", {},
     "environment.waves: unknown key (allowed: current, wind)"),
    ("drifting_not_bool",
     "uos: [{id: 9, t_spawn: 0, position: [50, 20], drifting: maybe}]\n", {},
     "uos[0].drifting: expected true or false, got 'maybe'"),
]


@pytest.mark.parametrize("name,extra,files,message", LOADER_ERRORS,
                         ids=[c[0] for c in LOADER_ERRORS])
def test_bad_environment_keys_give_one_line_errors(tmp_path, name, extra, files, message):
    from formats.mission import load_mission

    (tmp_path / "open.yaml").write_text("name: open\nbounds: [-20, -40, 140, 40]\n"
                                        "start: [0, 0]\ngoal: [100, 0]\nobstacles: []\n")
    for fname, content in files.items():
        if isinstance(content, dict):
            np.savez(tmp_path / fname, **{k: np.asarray(v, float) for k, v in content.items()})
        else:
            (tmp_path / fname).write_text(content)
    f = tmp_path / f"{name}.yaml"
    f.write_text(BASE + extra)
    with pytest.raises(InputError) as ei:
        load_mission(f)
    err = ei.value
    assert str(err) == f"{f}: " + message.format(dir=tmp_path)
    assert "\n" not in str(err) and err.exit_code == EXIT_BAD_INPUT == 2
    assert err.key_path == message.split(":")[0]


def test_per_vehicle_drag_error_names_the_vehicle(tmp_path):
    from formats.mission import parse_mission

    (tmp_path / "open.yaml").write_text("name: open\nbounds: [-20, -40, 140, 40]\n"
                                        "start: [0, 0]\ngoal: [100, 0]\nobstacles: []\n")
    doc = yaml.safe_load(BASE)
    doc["vehicles"][1]["water_drag_per_s"] = -1
    with pytest.raises(InputError) as ei:
        parse_mission(Node(doc, "m.yaml"), base_dir=tmp_path)
    assert str(ei.value) == "m.yaml: vehicles[1].water_drag_per_s: must be >= 0, got -1"


@pytest.mark.scenario
def test_cli_exits_2_on_a_bad_environment(tmp_path):
    (tmp_path / "open.yaml").write_text("name: open\nbounds: [-20, -40, 140, 40]\n"
                                        "start: [0, 0]\ngoal: [100, 0]\nobstacles: []\n")
    f = tmp_path / "bad.yaml"
    f.write_text(BASE + "environment: {current: {field: {kind: vortex, peak_mps: 1, core_m: -2}}}\n")
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "formca", "execute", str(f), "--out", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and not out.exists()
    assert r.stderr.strip().splitlines() == [
        f"formca execute: error: {f}: environment.current.field.core_m: must be > 0, got -2"]
