"""Assembly from explicit starts (planner/assembly.py): safe starts are accepted and planned
without conflict, unsafe ones are refused naming the vehicles. Every plan is re-checked here
independently, sampled every 1/240 s from AssemblyPlan.state (not with assembly_conflict)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formats.errors import PlanningError
from formats.maps import Box, Circle, Map
from formats.mission import load_mission
from planner.assembly import (
    ASSEMBLY_ACCEL_FRAC,
    ASSEMBLY_SPEED_FRAC,
    WAIT_STEP_S,
    assembly_conflict,
    plan_assembly,
    separation_m,
    simultaneous_plan,
    unsafe_starts,
)
from tests.planner.corridors import generate

ROOT = Path(__file__).resolve().parents[2]
DT = 1.0 / 60.0
DENSE_DT = 1.0 / 240.0
R, RD = 0.3, 0.8                  # the corridor fleets' radius and danger radius [m]
NEED = RD + R + 0.25              # separation for equal vehicles [m], written out here: 1.35


def _rot(deg: float) -> np.ndarray:
    h = math.radians(deg)
    return np.array([[math.cos(h), -math.sin(h)], [math.sin(h), math.cos(h)]])


def dense_margins(plan, radius, danger, mp) -> tuple[float, float]:
    """Smallest pair distance minus max(d_i + r_j, d_j + r_i) + 0.25 m, and smallest obstacle /
    bounds clearance minus (danger + 0.25 m), over t = 0..t_end every 1/240 s [m]."""
    t = np.arange(int(math.ceil(plan.t_end / DENSE_DT)) + 1) * DENSE_DT
    p = plan.state(t)[0]
    r, d = np.asarray(radius, float), np.asarray(danger, float)
    n = p.shape[1]
    pair = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            need = max(d[i] + r[j], d[j] + r[i]) + 0.25
            pair = min(pair, float(np.min(np.hypot(*(p[:, i] - p[:, j]).T))) - need)
    xmin, ymin, xmax, ymax = mp.bounds
    clr = np.minimum.reduce([p[..., 0] - xmin, xmax - p[..., 0], p[..., 1] - ymin, ymax - p[..., 1]])
    for ob in mp.obstacles:
        clr = np.minimum(clr, ob.distance(p))
    return pair, float(np.min(clr - d[None, :] - 0.25))


# --------------------------------------------------------------------------- a packed quay

QUAY = Map(name="quay", bounds=(0.0, 0.0, 80.0, 60.0), start=(18.0, 18.0), goal=(70.0, 50.0),
           obstacles=(Circle((30.0, 8.0), 4.0), Box((8.0, 28.0), (10.0, 4.0), 0.0)))
#: 8 vehicles on a 3 m grid in the map's corner (3 x 3 less one)
GRID = np.array([[3.0 + 3.0 * c, 3.0 + 3.0 * r] for r in range(3) for c in range(3)])[:8]
#: their slots: a 2 x 4 block at 3 m spacing around (18, 18), 9 m diagonal from the grid's
#: corner, turned to a heading of 40 degrees; vehicle k (grid order) takes block slot k
BLOCK = np.array([[1.5, y] for y in (4.5, 1.5, -1.5, -4.5)] + [[-1.5, y] for y in (4.5, 1.5, -1.5, -4.5)])
SLOTS = np.array([18.0, 18.0]) + BLOCK @ _rot(40.0).T
IDS = list(range(1, 9))


def _quay_plan():
    return plan_assembly(GRID, SLOTS, np.full(8, R), np.full(8, RD), 3.0, 4.0, QUAY, IDS, DT)


def test_packed_grid_in_a_corner_assembles():
    r, d = np.full(8, R), np.full(8, RD)
    # all at once on straight lines, the lines cross: two vehicles come within 0.2 m
    sim = simultaneous_plan(GRID, SLOTS, 3.0, 4.0, DT)
    assert sim.method == "simultaneous"
    assert dense_margins(sim, r, d, QUAY)[0] < 0.2 - NEED
    msg = assembly_conflict(sim, r, d, QUAY, IDS, DT)
    assert msg is not None and msg.startswith("vehicles ") and "move their starts" in msg
    plan = _quay_plan()
    assert plan.method == "sequenced" and plan.moving.all()
    assert assembly_conflict(plan, r, d, QUAY, IDS, DT) is None
    pair, obstacle = dense_margins(plan, r, d, QUAY)
    assert pair >= 0.0 and obstacle >= 0.0, (pair, obstacle)
    # everyone begins on its start and ends on its slot (1e-9 m); departures on the 0.25 s grid
    p0, pe = plan.state(np.array([0.0, plan.t_end]))[0]
    assert np.abs(p0 - GRID).max() < 1e-9 and np.abs(pe - SLOTS).max() < 1e-9
    assert np.abs(plan.depart / WAIT_STEP_S - np.round(plan.depart / WAIT_STEP_S)).max() < 1e-9
    assert plan.depart.max() > 0.0
    # sequencing costs little: within 5 s of the all-at-once assembly
    assert plan.t_end < sim.t_end + 5.0


def test_same_inputs_same_plan():
    a, b = _quay_plan(), _quay_plan()
    for name in ("starts", "slots", "control", "depart", "duration", "moving"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.t_end == b.t_end and a.method == b.method


# --------------------------------------------------------------------------- refused starts

OPEN = Map(name="open", bounds=(0.0, 0.0, 40.0, 40.0), start=(20.0, 20.0), goal=(35.0, 35.0),
           obstacles=(Circle((10.0, 30.0), 2.0),))


def test_starts_too_close_are_refused():
    starts = np.array([[5.0, 5.0], [6.2, 5.0], [5.0, 10.0]])
    slots = np.array([[20.0, 20.0], [20.0, 23.0], [20.0, 26.0]])
    ids = [3, 5, 7]
    r, d = np.full(3, R), np.full(3, RD)
    msg = unsafe_starts(starts, slots, r, d, OPEN, ids)
    assert msg == "vehicles 3 and 5 start 1.20 m apart (need at least 1.35 m); move their starts"
    with pytest.raises(PlanningError, match="vehicles 3 and 5 start 1.20 m apart") as err:
        plan_assembly(starts, slots, r, d, 3.0, 4.0, OPEN, ids, DT)
    assert "\n" not in str(err.value)
    # a start as close to a vehicle that begins on its slot (NaN start)
    starts = np.array([[5.0, 5.0], [np.nan, np.nan], [19.0, 23.5]])
    msg = unsafe_starts(starts, slots, r, d, OPEN, ids)
    assert msg is not None and msg.startswith("vehicle 7 starts 1.12 m from vehicle 5, which begins")
    assert msg.endswith("move its start")
    # different radii: the larger cross term counts, danger_3 + radius_5 + 0.25 = 0.9 + 0.5 + 0.25
    starts = np.array([[5.0, 5.0], [6.6, 5.0], [5.0, 10.0]])
    msg = unsafe_starts(starts, slots, np.array([0.3, 0.5, 0.3]), np.array([0.9, 0.8, 0.8]), OPEN, ids)
    assert msg is not None and "1.60 m apart (need at least 1.65 m)" in msg
    sep = separation_m(np.array([0.3, 0.5]), np.array([0.9, 0.8]))
    assert sep[0, 1] == sep[1, 0] == pytest.approx(1.65, abs=1e-12)


def test_start_near_an_obstacle_or_the_bounds_is_refused():
    slots = np.array([[20.0, 20.0], [20.0, 23.0]])
    r, d = np.full(2, R), np.full(2, RD)
    ids = [2, 4]
    # 0.62 m from the island's edge (circle of radius 2 at (10, 30))
    starts = np.array([[5.0, 5.0], [10.0, 32.62]])
    msg = unsafe_starts(starts, slots, r, d, OPEN, ids)
    assert msg == ("vehicle 4 starts 0.62 m from an obstacle or the map bounds (needs at least its "
                   "danger radius 0.80 m); move its start")
    with pytest.raises(PlanningError, match="vehicle 4 starts 0.62 m"):
        plan_assembly(starts, slots, r, d, 3.0, 4.0, OPEN, ids, DT)
    # inside the island
    starts = np.array([[5.0, 5.0], [10.5, 30.0]])
    with pytest.raises(PlanningError, match="vehicle 4 starts 1.50 m inside an obstacle"):
        plan_assembly(starts, slots, r, d, 3.0, 4.0, OPEN, ids, DT)
    # 0.5 m from the bounds
    starts = np.array([[0.5, 5.0], [10.0, 10.0]])
    with pytest.raises(PlanningError, match="vehicle 2 starts 0.50 m from an obstacle or the map bounds"):
        plan_assembly(starts, slots, r, d, 3.0, 4.0, OPEN, ids, DT)


def test_start_inside_the_margin_band_may_leave():
    # 0.9 m from the bounds: safe (>= the 0.8 m danger radius) though inside danger + 0.25 m;
    # its path moves away and never comes closer than it starts
    starts = np.array([[0.9, 10.0]])
    slots = np.array([[10.0, 10.0]])
    assert unsafe_starts(starts, slots, [R], [RD], OPEN, [1]) is None
    plan = plan_assembly(starts, slots, [R], [RD], 3.0, 4.0, OPEN, [1], DT)
    assert plan.method == "simultaneous"
    assert assembly_conflict(plan, [R], [RD], OPEN, [1], DT) is None
    # a path along the bounds at 0.9 m is refused
    slots = np.array([[0.9, 20.0]])
    plan = simultaneous_plan(starts, slots, 3.0, 4.0, DT)
    assert assembly_conflict(plan, [R], [RD], OPEN, [1], DT) is None      # never closer than its start
    slots = np.array([[0.7, 20.0]])
    with pytest.raises(PlanningError, match="vehicle 1's first slot is 0.70 m"):
        plan_assembly(starts, slots, [R], [RD], 3.0, 4.0, OPEN, [1], DT)


def test_slots_too_tight_are_refused():
    starts = np.array([[5.0, 5.0], [5.0, 10.0]])
    slots = np.array([[20.0, 20.0], [20.0, 21.0]])
    with pytest.raises(PlanningError, match="vehicles 1 and 2 have first slots 1.00 m apart"):
        plan_assembly(starts, slots, np.full(2, R), np.full(2, RD), 3.0, 4.0, OPEN, [1, 2], DT)


def test_no_departure_fits_names_the_vehicles():
    # two vehicles swap places in a canal 2.6 m wide: no wait and no detour can let them pass
    canal = Map(name="canal", bounds=(0.0, -1.3, 20.0, 1.3), start=(6.0, 0.0), goal=(18.0, 0.0))
    starts = np.array([[3.0, 0.0], [9.0, 0.0]])
    slots = np.array([[9.0, 0.0], [3.0, 0.0]])
    with pytest.raises(PlanningError, match=r"vehicles 1 and 2 found no departure.*move their starts$"):
        plan_assembly(starts, slots, np.full(2, R), np.full(2, RD), 3.0, 4.0, canal, [1, 2], DT)
    # a slot ringed by six vehicles that begin on theirs, 2.5 m apart: nobody can get in
    ring = np.array([[20.0 + 2.5 * math.cos(k * math.pi / 3), 20.0 + 2.5 * math.sin(k * math.pi / 3)]
                     for k in range(6)])
    starts = np.vstack([[[5.0, 5.0]], np.full((6, 2), np.nan)])
    slots = np.vstack([[[20.0, 20.0]], ring])
    with pytest.raises(PlanningError, match="vehicle 1 cannot reach its slot even with every other"):
        plan_assembly(starts, slots, np.full(7, R), np.full(7, RD), 3.0, 4.0, OPEN, list(range(1, 8)), DT)


# --------------------------------------------------------------------------- detours

def _detour_case():
    # vehicle 2 begins on its slot (10, 0), right on vehicle 1's line from (0, 0) to (20, 0)
    mp = Map(name="lane", bounds=(-20.0, -20.0, 40.0, 20.0), start=(10.0, 0.0), goal=(30.0, 0.0))
    starts = np.array([[0.0, 0.0], [np.nan, np.nan]])
    slots = np.array([[20.0, 0.0], [10.0, 0.0]])
    return mp, starts, slots


def test_detour_around_an_occupied_slot():
    mp, starts, slots = _detour_case()
    r, d = np.full(2, R), np.full(2, RD)
    sim = simultaneous_plan(starts, slots, 3.0, 4.0, DT)
    assert assembly_conflict(sim, r, d, mp, [1, 2], DT) is not None
    plan = plan_assembly(starts, slots, r, d, 3.0, 4.0, mp, [1, 2], DT)
    assert plan.method == "sequenced" and list(plan.moving) == [True, False]
    # curved: the control point is off the midpoint by >= 2 m, the path bulges >= 1 m
    assert np.hypot(*(plan.control[0] - [10.0, 0.0])) >= 2.0
    assert assembly_conflict(plan, r, d, mp, [1, 2], DT) is None
    pair, obstacle = dense_margins(plan, r, d, mp)
    assert pair >= 0.0 and obstacle >= 0.0
    t = np.arange(int(plan.t_end / DENSE_DT) + 1) * DENSE_DT
    p = plan.state(t)[0]
    assert np.hypot(*(p[:, 0] - [10.0, 0.0]).T).min() >= NEED
    assert np.abs(p[:, 1] - [10.0, 0.0]).max() == 0.0                  # vehicle 2 never moves
    assert np.abs(p[-1, 0] - [20.0, 0.0]).max() < 1e-9


# --------------------------------------------------------------------------- the motion model

def test_state_derivatives_are_exact_and_within_the_limits():
    mp, starts, slots = _detour_case()
    curved = plan_assembly(starts, slots, np.full(2, R), np.full(2, RD), 3.0, 4.0, mp, [1, 2], DT)
    am, vm = np.array([3.0, 2.0, 1.5]), np.array([4.0, 3.0, 2.0])
    straight = simultaneous_plan(np.array([[0.0, 0.0], [0.0, 5.0], [3.0, 12.0]]),
                                 np.array([[14.0, 3.0], [12.0, 12.0], [11.0, 18.0]]), am, vm, DT)
    rng = np.random.default_rng(7)
    for plan, amax, vmax in ((curved, np.full(2, 3.0), np.full(2, 4.0)), (straight, am, vm)):
        t = np.sort(rng.uniform(0.01, plan.t_end - 0.01, 200))
        p, v, a = plan.state(t)
        # central differences of p: truncation ~h^2 jerk, rounding ~1e-16 |p| / h (and / h^2)
        h = 1e-4
        fd_v = (plan.state(t + h)[0] - plan.state(t - h)[0]) / (2 * h)
        assert np.abs(fd_v - v).max() < 1e-6
        h = 1e-3
        fd_a = (plan.state(t + h)[0] - 2 * p + plan.state(t - h)[0]) / (h * h)
        assert np.abs(fd_a - a).max() < 1e-5
        # peak speed and acceleration within the fractions, every 1/240 s
        td = np.arange(int(plan.t_end / DENSE_DT) + 1) * DENSE_DT
        _, v, a = plan.state(td)
        sp, ac = np.hypot(v[..., 0], v[..., 1]), np.hypot(a[..., 0], a[..., 1])
        assert (sp.max(axis=0) <= ASSEMBLY_SPEED_FRAC * vmax + 1e-12).all()
        assert (ac.max(axis=0) <= ASSEMBLY_ACCEL_FRAC * amax + 1e-12).all()
        # at rest before departure and after arrival
        assert np.abs(plan.state(np.array([plan.t_end, plan.t_end + 1.0]))[1]).max() == 0.0
    # the straight plan's slowest vehicle uses its budget (up to the rounding to the grid)
    _, v, a = straight.state(np.arange(int(straight.t_end / DENSE_DT) + 1) * DENSE_DT)
    use = np.maximum(np.hypot(*v.transpose(2, 0, 1)).max(axis=0) / (ASSEMBLY_SPEED_FRAC * vm),
                     np.hypot(*a.transpose(2, 0, 1)).max(axis=0) / (ASSEMBLY_ACCEL_FRAC * am))
    assert use.max() > 0.99


def _common_time(d, am, vm):
    """The all-at-once assembly time [s] of docs/formats.md: the slowest vehicle's quintic,
    peak acceleration 10 d / (sqrt(3) T^2) <= 0.25 max_accel, peak speed 15 d / (8 T) <=
    0.5 max_speed."""
    ta = np.sqrt(10.0 / math.sqrt(3.0) * d / (ASSEMBLY_ACCEL_FRAC * am))
    tv = 15.0 / 8.0 * d / (ASSEMBLY_SPEED_FRAC * vm)
    return float(np.max(np.maximum(ta, tv)))


def test_simultaneous_plan_reproduces_the_documented_assembly_time():
    starts = np.array([[0.0, 0.0], [np.nan, np.nan], [5.0, 1.0], [30.0, 2.0]])
    slots = np.array([[6.0, 3.0], [10.0, 10.0], [9.0, 9.0], [30.0, 2.004]])
    am, vm = np.array([3.0, 3.0, 1.0, 3.0]), np.array([4.0, 4.0, 4.0, 0.5])
    d = np.nan_to_num(np.hypot(*(starts - slots).T))
    plan = simultaneous_plan(starts, slots, am, vm, DT)
    T = math.ceil(_common_time(d, am, vm) / DT - 1e-9) * DT
    assert plan.t_end == T
    assert list(plan.moving) == [True, False, True, True]
    assert np.all(plan.duration[plan.moving] == T) and np.all(plan.depart == 0.0)
    # the documented all-at-once motion: slot + (1 - g(u)) (start - slot), g the quintic, u = t / T
    t = np.linspace(0.0, T, 101)
    u = t / T
    g = 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5
    mv = plan.moving
    want = slots[mv][None] + (1.0 - g)[:, None, None] * (starts[mv] - slots[mv])[None]
    assert np.abs(plan.state(t)[0][:, mv] - want).max() < 1e-12
    # a conflict-free case keeps it: two vehicles moving side by side
    starts = np.array([[5.0, 5.0], [5.0, 8.0]])
    slots = np.array([[15.0, 6.0], [15.0, 9.0]])
    planned = plan_assembly(starts, slots, np.full(2, R), np.full(2, RD), 3.0, 4.0, OPEN, [1, 2], DT)
    assert planned.method == "simultaneous"
    d = np.hypot(*(starts - slots).T)
    assert planned.t_end == math.ceil(_common_time(d, np.full(2, 3.0), np.full(2, 4.0)) / DT - 1e-9) * DT
    # starts within 1 cm of their slots: nobody moves
    none = plan_assembly(slots + 0.005, slots, np.full(2, R), np.full(2, RD), 3.0, 4.0, OPEN, [1, 2], DT)
    assert none.method == "none" and none.t_end == 0.0 and not none.moving.any()


# --------------------------------------------------------------------------- corridor fleets

def _corridor(seed: int, tmp_path: Path):
    """The corridor case's mission, its first slots (the reference formation turned to face
    the goal from the map's start, the RV on the start) and the fleet's arrays."""
    _, ms = generate(seed).write(tmp_path / f"case{seed}")
    m = load_mission(ms)
    mp, ids = m.map, m.ids
    h = math.degrees(math.atan2(mp.goal[1] - mp.start[1], mp.goal[0] - mp.start[0]))
    rv = m.formation.reference_vehicle
    offs = np.array([m.formation.reference[i] for i in ids]) - np.array(m.formation.reference[rv])
    slots = np.asarray(mp.start) + offs @ _rot(h).T
    starts = np.array([m.vehicle(i).start for i in ids], float)
    fleet = [np.array([getattr(m.vehicle(i), k) for i in ids])
             for k in ("radius", "danger_radius", "max_accel", "max_speed")]
    return mp, ids, starts, slots, fleet


@pytest.mark.parametrize("seed", range(20))
def test_corridor_fleets_assemble(seed, tmp_path):
    mp, ids, starts, slots, (r, d, am, vm) = _corridor(seed, tmp_path)
    plan = plan_assembly(starts, slots, r, d, am, vm, mp, ids, DT)
    assert plan.moving.all()
    assert assembly_conflict(plan, r, d, mp, ids, DT) is None
    pair, obstacle = dense_margins(plan, r, d, mp)
    assert pair >= 0.0 and obstacle >= 0.0, (pair, obstacle)


def test_module_imports_no_simulator_or_planner_backend():
    code = ("import sys; import planner.assembly; "
            "bad = [k for k in sys.modules if k.split('.')[0] in "
            "('ompl', 'fcl', 'numba', 'pybullet', 'executor')]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"
