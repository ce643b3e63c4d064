"""planner/closed_loop.py is a numpy model of the executor's closed loop with Level 2 off; these
tests hold it to the executor: executor.runtime.run with the numpy double integrator and with
PyBullet (trajectory.csv rows, the applied commands, the sensed states), and FleetController
stepped directly through saturation and the reference governor. Also: it imports no numba."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from executor.control.controller import FleetController, GovernorParams
from executor.control.coupling import Coupling, formation_error
from executor.sim.simulator import DoubleIntegrator
from planner.closed_loop import fly, fly_mission

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ("paper", "corner5", "maze5")

#: trajectory.csv writes positions with %.4f: half a unit of the 4th decimal, plus slack for
#: the decimal conversion (measured 4.999e-5 m on all three missions, i.e. the rounding itself)
CSV_TOL_M = 0.5e-4 + 1e-9
#: full-precision bounds. Measured (this machine, OpenBLAS Haswell kernels): sensed positions
#: <= 3.3e-13 m, commands <= 2.2e-11 m/s^2 (double integrator), commands <= 2.0e-11 m/s^2
#: (PyBullet). The model regroups the kernels' sums into matrix products, so only rounding
#: differs; the bounds leave ~2 orders of magnitude for other BLAS kernels / CPUs.
STATE_TOL_M = 1e-10
COMMAND_TOL = 1e-9


# ---------------------------------------------------------------------- against the executor

_schedules: dict = {}


def _mission_and_schedule(name: str):
    """The mission and its Level 1 schedule (planned once per test session)."""
    from formats.mission import load_mission
    from tests.executor.conftest import schedule_for

    if name not in _schedules:
        m = load_mission(ROOT / "missions" / f"{name}.yaml")
        _schedules[name] = (m, schedule_for(m))
    return _schedules[name]


class _RecordingDI(DoubleIntegrator):
    """The double integrator, keeping every state the runtime reads (full precision)."""

    def __init__(self, obstacles, *, physics_hz: float) -> None:
        super().__init__(obstacles, physics_hz=physics_hz)
        self.sensed: list[np.ndarray] = []

    def read_pv(self, n: int | None = None) -> np.ndarray:
        A = super().read_pv(n)
        self.sensed.append(A[:, [0, 1, 3, 4]].copy())
        return A


def _execute(name: str, tmp_path: Path, simulator=None):
    from executor.runtime import run
    from executor.sim.outputs import read_trajectory

    m, sch = _mission_and_schedule(name)
    commands: list[np.ndarray] = []
    summ = run(m, sch, out_dir=tmp_path, level2="off", plots=False, simulator=simulator,
               command_log=commands)
    return m, sch, summ, read_trajectory(tmp_path / "trajectory.csv"), np.array(commands)


def _check_against_run(m, sch, summ, traj, commands) -> tuple:
    """fly_mission against one executor run: trajectory.csv rows (every log_every-th control
    step), the applied commands, the saturated fraction. Returns the model's ClosedLoop and
    the measured deviations (csv positions [m], commands [m/s^2])."""
    flown = fly_mission(m, sch)
    steps = int(summ.details["control_steps"])
    assert 0 < steps <= len(flown.t)
    n = len(m.ids)
    sel = traj["kind"] == "vehicle"
    assert (traj["id"][sel].reshape(-1, n) == np.array(m.ids)).all()
    xy = np.column_stack([traj["x"][sel], traj["y"][sel]]).reshape(-1, n, 2)
    k = np.arange(len(xy)) * 3                                # logged at 20 Hz of 60 Hz
    assert len(xy) == (steps + 2) // 3
    assert np.allclose(traj["t"][sel].reshape(-1, n)[:, 0], flown.t[k], atol=1e-3)
    dev_csv = float(np.abs(xy - flown.p[k]).max())
    # the executor applies a command at every step but the last (the run ends there)
    assert len(commands) in (steps, steps - 1)
    dev_u = float(np.abs(commands - flown.u[:len(commands)]).max())
    assert dev_csv <= CSV_TOL_M, dev_csv
    assert dev_u <= COMMAND_TOL, dev_u
    assert flown.saturated[:steps].mean() == pytest.approx(summ.details["saturated_fraction"],
                                                           abs=1e-12)
    return flown, dev_csv, dev_u


@pytest.mark.scenario
@pytest.mark.parametrize("name", MISSIONS)
def test_matches_the_executor_on_the_double_integrator(name, tmp_path):
    # obstacles=(): the double integrator has no contact response, so its obstacle contact
    # queries (the slow part, ~30 s for the paper map in Python) cannot change the motion
    sims: list[_RecordingDI] = []

    def factory(obstacles, physics_hz):
        sims.append(_RecordingDI((), physics_hz=physics_hz))
        return sims[-1]

    m, sch, summ, traj, commands = _execute(name, tmp_path, factory)
    flown, _, _ = _check_against_run(m, sch, summ, traj, commands)
    sensed = np.array(sims[0].sensed)                 # (steps, N, [x, y, vx, vy])
    steps = len(sensed)
    assert steps == summ.details["control_steps"]
    assert np.abs(sensed[:, :, 0:2] - flown.p[:steps]).max() <= STATE_TOL_M
    assert np.abs(sensed[:, :, 2:4] - flown.v[:steps]).max() <= STATE_TOL_M


@pytest.mark.scenario
@pytest.mark.parametrize("name", MISSIONS)
def test_matches_the_executor_in_pybullet(name, tmp_path):
    m, sch, summ, traj, commands = _execute(name, tmp_path)        # the default: PyBullet
    _check_against_run(m, sch, summ, traj, commands)


# ---------------------------------------------------------------------- against FleetController

def _synthetic_plan(n: int, K: int, dt: float) -> SimpleNamespace:
    """A formation that starts at rest and accelerates along a curving path while its shape
    breathes (slots and feed-forward by differences): every term of the loop is excited."""
    t = np.arange(K) * dt
    tau = 2.0
    s = 1.8 * (t - tau * (1.0 - np.exp(-t / tau)))            # speed 1.8 (1 - exp(-t / tau))
    ref_p = np.column_stack([s, 12.0 * np.sin(0.04 * s)])
    ref_v = np.gradient(ref_p, dt, axis=0)
    base = np.column_stack([-2.5 * np.arange(n), 2.5 * (np.arange(n) % 2) - 1.25])
    slot = base[None] * (1.0 + 0.15 * (1.0 - np.cos(0.3 * t)))[:, None, None]
    slot_v = np.gradient(slot, dt, axis=0)
    a_ff = np.gradient(slot_v + ref_v[:, None], dt, axis=0)
    return SimpleNamespace(t=t, ref_p=ref_p, ref_v=ref_v, ref_a=np.gradient(ref_v, dt, axis=0),
                           slot=slot, slot_v=slot_v, a_ff=a_ff)


def _reference_loop(plan, ids, edges, rv, p0, amax, vmax, governor, dt, substeps):
    """The executor's loop written out: the compiled formation error, FleetController.step,
    semi-implicit Euler (executor/sim/simulator.py). Returns positions (K, N, 2), commands
    (K, N, 2), saturated rows per step and whether the governor's offset was ever non-zero."""
    n = len(ids)
    c = Coupling.from_topology(ids, edges, ids[rv])
    ctrl = FleetController(n, 2, dt, max_accel=amax, max_speed=vmax, governor=governor)
    h = dt / substeps
    p, v = np.array(p0, float), np.zeros((n, 2))
    P, U, nsat, governed = [], [], [], False
    for k in range(len(plan.t)):
        P.append(p.copy())
        e, ed = formation_error(c, p, v, plan.slot[k], plan.slot_v[k], plan.ref_p[k],
                                plan.ref_v[k])
        u = ctrl.step(e, ed, v, plan.a_ff[k])
        U.append(u)
        nsat.append(ctrl.n_saturated)
        governed |= bool(np.any(ctrl.r != 0.0))
        for _ in range(substeps):
            v = v + u * h
            p = p + v * h
    return np.array(P), np.array(U), np.array(nsat), governed


@pytest.mark.parametrize("case", ["governor", "governor-saturated", "no-governor"])
def test_matches_fleet_controller_through_saturation_and_the_governor(case):
    n, dt, substeps, K = 5, 1 / 60, 4, 1500
    ids = (11, 12, 13, 14, 15)
    # a tree, a cross-link, and a vehicle reacting to three others
    edges = [(13, 12), (13, 14), (12, 11), (14, 15), (12, 14), (14, 12), (11, 15), (13, 15)]
    rv = 2
    plan = _synthetic_plan(n, K, dt)
    step3m = np.array([[3.0, 0.0], [0.0, -3.0], [0.0, 0.0], [-2.0, 2.0], [1.0, 2.5]])
    p0 = plan.ref_p[0] + plan.slot[0] + step3m          # errors of up to 3.2 m
    amax, vmax = np.array([3.0, 2.5, 3.0, 2.0, 3.0]), np.array([4.0, 4.0, 3.5, 4.0, 4.0])
    governor: GovernorParams | None = GovernorParams()
    if case == "governor-saturated":          # the commands clip: anti-windup through r
        amax, vmax = 0.3 * amax, 0.6 * vmax
    elif case == "no-governor":               # saturation alone, anti-windup through the
        governor = None                       # controller states; it diverges (docs/design.md)
        K = 600
        plan = _synthetic_plan(n, K, dt)
        p0 = plan.ref_p[0] + plan.slot[0] + step3m / 10
    P, U, nsat, governed = _reference_loop(plan, ids, edges, rv, p0, amax, vmax, governor,
                                           dt, substeps)
    flown = fly(plan, ids, edges, rv, max_accel=amax, max_speed=vmax, p0=p0, dt=dt,
                substeps=substeps, governor=governor)
    # measured: positions <= 3e-13 m, commands <= 5e-12 m/s^2 (diverging no-governor case:
    # <= 1e-12 m)
    assert np.abs(flown.p - P).max() <= 1e-9
    assert np.abs(flown.u - U).max() <= 1e-9
    assert (flown.saturated.sum(axis=1) == nsat).all()
    assert governed == (governor is not None)
    assert (nsat.sum() > 0) == (case != "governor")
    assert flown.saturated_fraction == pytest.approx(nsat.sum() / (K * n))


def test_fly_starts_on_the_slots_at_rest_and_records_before_the_command():
    plan = _synthetic_plan(3, 50, 1 / 60)
    flown = fly(plan, (1, 2, 3), [(1, 2), (1, 3)], 0, p0=np.array([[np.nan, np.nan],
                                                                  [5.0, 5.0], [np.nan] * 2]))
    assert flown.p.shape == flown.v.shape == flown.u.shape == flown.e.shape == (50, 3, 2)
    assert np.allclose(flown.p[0, [0, 2]], (plan.ref_p[0] + plan.slot[0])[[0, 2]], atol=0, rtol=0)
    assert np.array_equal(flown.p[0, 1], [5.0, 5.0]) and not flown.v[0].any()
    h = 1 / 240
    # one control period of semi-implicit Euler from the recorded state and command
    p1 = flown.p[0] + 4 * h * flown.v[0] + 10 * h * h * flown.u[0]
    assert np.abs(flown.p[1] - p1).max() < 1e-12
    short = fly(plan, (1, 2, 3), [(1, 2), (1, 3)], 0, steps=20)
    assert len(short.t) == 20 and short.p_end.shape == (3, 2)


# ---------------------------------------------------------------------- no numba

def test_imports_no_numba_pybullet_ompl_or_fcl():
    code = textwrap.dedent("""
        import sys
        import numpy as np
        from types import SimpleNamespace
        import planner.closed_loop as cl
        import executor.runtime, planner.nominal, formats.roles   # fly_mission's imports
        K, n, dt = 120, 3, 1 / 60
        t = np.arange(K) * dt
        ref_p = np.column_stack([2 * t, 0 * t]); ref_v = np.gradient(ref_p, dt, axis=0)
        slot = np.zeros((K, n, 2)); slot[:, :, 1] = [0.0, 3.0, -3.0]
        plan = SimpleNamespace(t=t, ref_p=ref_p, ref_v=ref_v, slot=slot,
                               slot_v=np.zeros((K, n, 2)), a_ff=np.zeros((K, n, 2)))
        r = cl.fly(plan, (1, 2, 3), [(1, 2), (1, 3)], 0, p0=[[1.0, 1.0], [np.nan] * 2, [np.nan] * 2])
        assert np.isfinite(r.p).all()
        bad = sorted(m for m in ("numba", "pybullet", "ompl", "fcl", "control")
                     if m in sys.modules or any(k.startswith(m + ".") for k in sys.modules))
        print("loaded:", bad)
        sys.exit(1 if bad else 0)
    """)
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.scenario
def test_matches_the_executor_in_the_mean_current_and_wind(tmp_path):
    # the paper mission in a uniform current on dragged vehicles with a steady wind: the
    # model flies the water-relative motion the runtime's environment stage applies
    from dataclasses import replace

    from executor.runtime import run
    from formats.environment import Current, Environment, Wind

    m, sch = _mission_and_schedule("paper")
    env = Environment(current=Current(velocity=(0.3, -0.2)), wind=Wind(force_n=(0.5, 0.2)))
    m = replace(m, environment=env, duration_s=60.0,
                vehicles=tuple(replace(v, water_drag_per_s=0.1) for v in m.vehicles))
    sims: list[_RecordingDI] = []

    def factory(obstacles, physics_hz):
        sims.append(_RecordingDI((), physics_hz=physics_hz))
        return sims[-1]

    commands: list[np.ndarray] = []
    summ = run(m, sch, out_dir=tmp_path, level2="off", plots=False, simulator=factory,
               command_log=commands)
    flown = fly_mission(m, sch)
    sensed = np.array(sims[0].sensed)
    steps = len(sensed)
    assert steps == summ.details["control_steps"]
    assert np.abs(sensed[:, :, 0:2] - flown.p[:steps]).max() <= STATE_TOL_M
    assert np.abs(sensed[:, :, 2:4] - flown.v[:steps]).max() <= STATE_TOL_M
    assert np.abs(np.array(commands) - flown.u[:len(commands)]).max() <= COMMAND_TOL
    # the vehicles start at rest in the water, and the wind moves the formation
    np.testing.assert_allclose(flown.v[0], [[0.3, -0.2]] * 3, atol=1e-12)
    calm = fly_mission(replace(m, environment=None,
                               vehicles=tuple(replace(v, water_drag_per_s=0.0)
                                              for v in m.vehicles)), sch)
    assert np.abs(flown.p[:steps] - calm.p[:steps]).max() > 0.1
