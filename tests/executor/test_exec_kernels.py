"""executor/sim/kernels.py: the compiled per-step kernels against plain numpy written from the
definitions (controller law, safety definitions, log-rate formation error), and the fused
runtime step against the separate calls. Tolerances: 1e-12 where only the summation order
differs; exact where the kernel and the reference do the same operations."""

from __future__ import annotations

import numpy as np
import pytest

from executor.control.controller import FleetController, GovernorParams
from executor.control.linear import PAPER_GAINS, command_peaks, controller_state_space, discretize_zoh
from executor.packing import pack
from executor.sim import kernels
from executor.sim.safety import ObstacleGeometry, SafetyMonitor
from formats.maps import load_map
from tests.executor.conftest import ROOT

DT = 1 / 60


class ReferenceController:
    """The FleetController law in plain numpy, in the unfused exact-ZOH form
    x+ = Ad x + Bd [e_c, e_c', u_ias] (executor/control/controller.py module doc)."""

    def __init__(self, n, dim, amax, vmax, governor):
        Ac, Bc, self.Cc, self.Dc = controller_state_space(PAPER_GAINS)
        self.Ad, self.Bd = discretize_zoh(Ac, Bc, DT)
        self.X = np.zeros((n, dim, Ac.shape[0]))
        self.r = np.zeros((n, dim))
        self.rd = np.zeros((n, dim))
        self.amax, self.vmax, self.g = amax, vmax, governor
        if governor is not None:
            pp, pv = command_peaks(PAPER_GAINS, DT)
            self.e_lin = governor.lin_frac * amax / pp
            self.v_lin = governor.lin_frac * amax / pv
            self.a_gov = governor.accel_frac * amax
            self.v_gov = governor.speed_frac * vmax

    @staticmethod
    def clip(x, lim):
        return x * (lim / np.maximum(np.linalg.norm(x, axis=1), lim))[:, None]

    def step(self, e, ed, v, aff, active):
        clip, g = self.clip, self.g
        if g is not None:
            ec, ecd = clip(e - self.r, self.e_lin), clip(ed - self.rd, self.v_lin)
            r, rd = e - ec, ed - ecd
            ag = clip(-g.wn ** 2 * r - 2 * g.wn * rd, self.a_gov)
        else:
            ec, ecd, ag = e, ed, 0.0
        ufb = self.X @ self.Cc[0] + self.Dc[0, 0] * ec + self.Dc[0, 1] * ecd
        u = ufb + ag + aff
        ua = clip(u, self.amax)
        vn = clip(v + ua * DT, self.vmax)
        ua = clip((vn - v) / DT, self.amax)
        inside = ((np.linalg.norm(u, axis=1) <= self.amax)
                  & (np.linalg.norm(v + u * DT, axis=1) <= self.vmax))
        ua = np.where(inside[:, None], u, ua)
        delta = ua - u
        w_ias = ufb if g is not None else ufb + delta       # anti-windup
        Bd = self.Bd
        Xn = (self.X @ self.Ad.T + ec[..., None] * Bd[:, 0] + ecd[..., None] * Bd[:, 1]
              + w_ias[..., None] * Bd[:, 2])
        act = active[:, None]
        self.X = np.where(act[..., None], Xn, self.X)
        if g is not None:
            ag = ag + delta
            rn = r + rd * DT + 0.5 * DT * DT * ag
            rdn = clip(rd + ag * DT, self.v_gov)
            self.r = np.where(act, rn, self.r)
            self.rd = np.where(act, rdn, self.rd)
        sat = (np.abs(delta).max(axis=1) > 1e-9 * (1 + self.amax)) & active
        return np.where(act, ua, 0.0), sat


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("governed", [True, False])
@pytest.mark.parametrize("err_m", [0.005, 0.5, 3.0])
def test_controller_kernel_equals_numpy_law(dim, governed, err_m):
    # random errors, velocities near the speed limit, per-vehicle limits, some inactive
    # rows: the linear range, governor action, both saturations and anti-windup all occur
    rng = np.random.default_rng(int(1000 * err_m) + dim + 7 * governed)
    n = 7
    amax = rng.uniform(2.0, 4.0, n)
    vmax = rng.uniform(3.0, 5.0, n)
    gov = GovernorParams() if governed else None
    fc = FleetController(n, dim, DT, max_accel=amax, max_speed=vmax, governor=gov)
    ref = ReferenceController(n, dim, amax, vmax, gov)
    n_sat = 0
    for _ in range(60):
        e = rng.normal(0, err_m, (n, dim))
        ed = rng.normal(0, 0.4 * err_m, (n, dim))
        v = rng.normal(0, 2.0, (n, dim))
        aff = rng.normal(0, 0.3, (n, dim))
        active = rng.random(n) > 0.15
        u = fc.step(e, ed, v, a_ff=aff, active=active)
        u_ref, sat_ref = ref.step(e, ed, v, aff, active)
        np.testing.assert_allclose(u, u_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fc.X, ref.X, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fc.r, ref.r, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fc.rd, ref.rd, rtol=1e-12, atol=1e-12)
        assert fc.saturated.tolist() == sat_ref.tolist()
        assert fc.n_saturated == int(sat_ref.sum())
        n_sat += fc.n_saturated
    if err_m >= 0.5:
        assert n_sat > 0          # the saturated branch was exercised


def test_controller_rejects_wrong_shapes():
    fc = FleetController(3, 2, DT)
    z = np.zeros((3, 2))
    with pytest.raises(ValueError):
        fc.step(np.zeros((2, 2)), z, z)
    with pytest.raises(ValueError):
        fc.step(z, z, z, active=np.ones(4, bool))


def test_controller_kernel_is_deterministic():
    rng = np.random.default_rng(11)
    seq = [(rng.normal(0, 0.6, (5, 2)), rng.normal(0, 0.3, (5, 2)), rng.normal(0, 2, (5, 2)))
           for _ in range(80)]
    outs = []
    for _ in range(2):
        fc = FleetController(5, 2, DT)
        outs.append(np.array([fc.step(e, ed, v) for e, ed, v in seq]))
    assert outs[0].tobytes() == outs[1].tobytes()


def _reference_safety(ts, P, present, radius, danger, obstacles):
    """Episodes and minima straight from the definitions (executor/sim/safety.py module doc),
    obstacle distances from formats.maps (independent of the kernel's geometry). Surface gap
    minima per class: msep vehicle-vehicle, muo vehicle-UO (a vehicle: danger radius > 0;
    UO-UO pairs count for nothing)."""
    steps, n = P.shape[:2]
    dob = np.stack([ob.distance(P.reshape(-1, 2)).reshape(steps, n) for ob in obstacles], axis=-1)
    eps, was_pair, was_ob = [], set(), set()
    msep = muo = mclear = np.inf
    for t, p, pres, dk in zip(ts, P, present, dob):
        now_pair = set()
        for i in range(n):
            for j in range(i + 1, n):
                if not (pres[i] and pres[j]):
                    continue
                d = float(np.hypot(*(p[i] - p[j])))
                nveh = int(danger[i] > 0) + int(danger[j] > 0)
                if nveh == 2:
                    msep = min(msep, d - radius[i] - radius[j])
                elif nveh == 1:
                    muo = min(muo, d - radius[i] - radius[j])
                bound = max(danger[i] + radius[j] if danger[i] > 0 else 0.0,
                            danger[j] + radius[i] if danger[j] > 0 else 0.0)
                if d < bound:
                    now_pair.add((i, j))
                    if (i, j) not in was_pair:
                        eps.append((t, i, j))
        now_ob = set()
        for a in range(n):
            if not (pres[a] and danger[a] > 0):
                continue
            for k in range(len(obstacles)):
                mclear = min(mclear, dk[a, k] - radius[a])
                if dk[a, k] < danger[a]:
                    now_ob.add((a, k))
                    if (a, k) not in was_ob:
                        eps.append((t, a, -1 - k))
        was_pair, was_ob = now_pair, now_ob
    return eps, msep, muo, mclear


def _along_route(mp, n, steps, dt, rng):
    """n objects travelling the map's waypoint route at slightly different speeds with a
    +-2 m lateral wobble: they pass each other and brush the walls of the passages."""
    wp = np.asarray(mp.waypoints, float)
    seg = np.diff(wp, axis=0)
    cum = np.r_[0.0, np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))]
    speed = rng.uniform(1.6, 2.4, n)
    t = dt * np.arange(steps)
    s = np.minimum(np.outer(t, speed) + rng.uniform(0, 4, n), cum[-1] - 1e-6)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    d = seg[k] / np.hypot(seg[k, ..., 0], seg[k, ..., 1])[..., None]
    base = wp[k] + d * (s - cum[k])[..., None]
    lat = 2.0 * np.sin(np.outer(t, rng.uniform(0.5, 1.5, n)) + rng.uniform(0, 6, n))
    return base + np.stack([-d[..., 1], d[..., 0]], axis=-1) * lat[..., None]


@pytest.mark.parametrize("name", ["paper", "canal"])
def test_safety_kernel_equals_definitions(name):
    # 3 vehicles and one UO (danger radius 0, appears late) along the route; pair and
    # obstacle entries, exits and re-entries all happen
    mp = load_map(ROOT / "maps" / f"{name}.yaml")
    rng = np.random.default_rng(5)
    n, steps, dt = 4, 1200, 0.1
    radius = np.array([0.3, 0.3, 0.4, 0.5])
    danger = np.array([0.8, 0.8, 1.0, 0.0])
    P = _along_route(mp, n, steps, dt, rng)
    present = np.ones((steps, n), bool)
    present[:100, 3] = False
    ts = dt * np.arange(steps)
    eps, msep, muo, mclear = _reference_safety(ts, P, present, radius, danger, mp.obstacles)
    assert sum(b >= 0 for _, _, b in eps) >= 3 and sum(b < 0 for _, _, b in eps) >= 3
    g = ObstacleGeometry.from_obstacles(mp.obstacles)
    vmax = float(np.hypot(*np.diff(P, axis=0).transpose(2, 0, 1)).max()) / dt
    for speed in (None, np.full(n, 1.2 * vmax)):      # a valid speed bound: skipping is exact
        mon = SafetyMonitor(np.arange(n), radius, danger, g, max_speed=speed)
        for t, pk, pres in zip(ts, P, present):
            mon.update(float(t), pk, pres)
        assert [(e.t, e.a, e.b) for e in mon.episodes] == [(float(t), a, b) for t, a, b in eps]
        assert mon.min_separation_m == pytest.approx(msep, abs=1e-9)
        assert mon.min_vehicle_uo_gap_m == pytest.approx(muo, abs=1e-9)
        assert mon.min_obstacle_clearance_m == pytest.approx(mclear, abs=1e-9)
        assert mon.min_vehicle_obstacle_gap_m == mon.min_obstacle_clearance_m


def test_log_step_equals_the_definition():
    # formation error of a non-RV: |(p_i - p_rv) - (slot_i - slot_rv)| (the nominal geometry
    # moved to the RV's actual position); RV: |p_rv - (ref_p + slot_rv)|, slots relative to
    # the new RV after a handover (rvs >= 0); non-members NaN; the present UOs follow the
    # vehicles; the heading column is the course over ground, held below the hold speed
    rng = np.random.default_rng(3)
    n, m, K, hold_speed = 5, 3, 8, 0.4
    ref_p = rng.normal(0, 10, (K, 2))
    slot = rng.normal(0, 10, (K, n, 2))
    wp = rng.normal(0, 10, (4, 2))
    hold = rng.uniform(-3, 3, n)
    err_max, track_max, wp_min = np.zeros(n), np.zeros(n), np.full(4, np.inf)
    (fb, _, _, lay), views = pack((ref_p, slot, wp, hold, err_max, track_max, wp_min, np.zeros(n)))
    hold, err_max, track_max, wp_min, err_last = views[3:8]   # the packed copies are updated
    for k in range(K):
        rv, rvs = (2, -1) if k < 4 else (0, 0)                   # a handover at k = 4
        members = np.ones(n, bool)
        members[4] = k % 2 == 0
        upres = np.array([k > 2, False, True])
        A = rng.normal(0, 5, (n + m, 6))
        A[:, 3:5] *= 0.1 if k % 3 == 0 else 1.0     # sometimes slower than the hold speed
        A[:, [2, 5]] *= 1e-7
        hold0 = hold.copy()
        em0, tm0 = err_max.copy(), track_max.copy()
        row = np.zeros((n + m, 9))
        yaw = np.full(n, np.nan)
        yaw[1] = 0.25 * k                                        # one hull heading
        emax, zmax, count = kernels.log_step(k, 0.05 * k, A, rv, rvs, hold_speed, fb, lay,
                                             members, upres, yaw, row)
        assert count == n + int(upres.sum())
        spd = np.hypot(A[:n, 3], A[:n, 4])
        h_ref = np.where(spd >= hold_speed, np.arctan2(A[:n, 4], A[:n, 3]), hold0)
        shift = slot[k, rvs] if rvs >= 0 else 0.0
        want = (A[:n, 0:2] - A[rv, 0:2]) - (slot[k] - slot[k, rv])
        want[rv] = A[rv, 0:2] - (ref_p[k] + slot[k, rv] - shift)
        err = np.where(members, np.hypot(want[:, 0], want[:, 1]), np.nan)
        np.testing.assert_allclose(row[:n, 7], err, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(err_last, row[:n, 7])
        assert np.all(row[:count, 0] == 0.05 * k)
        np.testing.assert_array_equal(row[:n, 1:5], A[:n, [0, 1, 3, 4]])
        np.testing.assert_allclose(row[:n, 5], spd, rtol=1e-15)
        np.testing.assert_allclose(row[:n, 6], h_ref, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(row[:n, 8], np.where(np.isnan(yaw), row[:n, 6], yaw))
        uo = n + np.flatnonzero(upres)
        np.testing.assert_array_equal(row[n:count, 1:5], A[uo][:, [0, 1, 3, 4]])
        np.testing.assert_allclose(row[n:count, 6], np.arctan2(A[uo, 4], A[uo, 3]), atol=1e-15)
        assert np.isnan(row[n:count, 7]).all()
        np.testing.assert_array_equal(row[n:count, 8], row[n:count, 6])
        assert emax == pytest.approx(np.nanmax(err), abs=1e-12)
        assert zmax == pytest.approx(np.abs(A[:n, [2, 5]]).max(), rel=1e-15)
        q = np.hypot(*(A[:n, 0:2] - (ref_p[k] + slot[k] - shift)).T)
        np.testing.assert_allclose(err_max, np.fmax(em0, err), atol=1e-12)
        np.testing.assert_allclose(track_max, np.where(members, np.fmax(tm0, q), tm0), atol=1e-12)
    assert np.all(err_max > 0) and np.all(np.isfinite(wp_min)) and np.all(track_max > 0)


def test_control_step_equals_the_separate_calls():
    # the runtime's one-call control stage == the numpy formation error (with reactions,
    # inactive vehicles, an RV handover and the predictive feed-forward mix) +
    # FleetController.step + the overrides + SafetyMonitor.update, on the paper map with a
    # formation drifting through obstacles; rtol 1e-12: the same operations, other order
    from executor.control.coupling import Coupling
    from tests.executor.reference import feed_forward, formation_error

    mp = load_map(ROOT / "maps" / "paper.yaml")
    g = ObstacleGeometry.from_obstacles(mp.obstacles)
    rng = np.random.default_rng(9)
    n, m, K = 4, 1, 120
    c = Coupling.from_topology((1, 2, 3, 4), [(1, 2), (2, 1), (2, 3), (3, 2), (1, 3), (2, 4)], 1)
    slot = rng.normal(0, 3, (K, n, 2))
    slot[:, 0] = 0.0
    slot_v, ref_p = rng.normal(0, 0.5, (K, n, 2)), rng.normal(30, 1, (K, 2))
    ref_v, ref_a = rng.normal(0, 1, (K, 2)), rng.normal(0, 0.3, (K, 2))
    a_ff = rng.normal(0, 0.5, (K, n, 2))
    radius, danger = np.r_[np.full(n, 0.3), 0.5], np.r_[np.full(n, 0.8), 0.0]
    mk = lambda: (FleetController(n, 2, DT), SafetyMonitor(np.arange(n + m), radius, danger, g,  # noqa: E731
                                                           max_speed=np.full(n + m, 6.0)))
    fc1, mon1 = mk()
    fc2, mon2 = mk()
    packed, views = pack((slot, slot_v, ref_p, ref_v, ref_a, a_ff, np.zeros((4, n, 2)),
                          *fc1.kernel_state(), *mon1.kernel_state(), np.full((n, 2), np.nan),
                          np.ones(n, bool), np.ones(n + m, bool)))
    assert len(views) == kernels.CONTROL_SLOTS
    fc1.bind_kernel_state(views[7:15])
    mon1.bind_kernel_state(views[15:26])
    override, active, present = views[26], views[27], views[28]
    ptr, idx, wt = c.csr
    p = np.array([[28.0, 60.0], [31.0, 62.0], [34.0, 64.0], [30.0, 58.0], [36.0, 66.0]])
    for k in range(K):
        p = p + rng.normal(0, 0.3, (n + m, 2))
        A = np.zeros((n + m, 6))
        A[:, 0:2] = p
        A[:, 3:5] = rng.normal(0, 2.0, (n + m, 2))
        As = A[:n].copy()
        As[:, 0:2] += rng.normal(0, 0.05, (n, 2))     # sensed (noisy) states
        active[:] = rng.uniform(size=n) > 0.2
        over = np.where(rng.uniform(size=(n, 1)) > 0.8, rng.normal(0, 1, (n, 2)), np.nan)
        over[~active] = rng.normal(0, 1, (int((~active).sum()), 2))
        override[:] = over
        present[n:] = k > 30
        nx = int(rng.integers(0, 4))
        ex_i = np.sort(rng.integers(0, n, nx)).astype(np.int64)
        ex_f = np.column_stack([rng.normal(30, 3, (nx, 2)), rng.normal(0, 1, (nx, 2)),
                                rng.normal(0, 1, (nx, 2)), rng.uniform(1, 30, nx),
                                rng.normal(0, 1, (nx, 2))])
        skip = rng.uniform(size=len(idx)) > 0.8
        rvs, mix = (-1 if k < 60 else 2), bool(k % 2)
        u1 = np.empty((n, 2))
        nsat, nep = kernels.control_step(k, 0.1 * k, A, As, *packed, ptr, idx, wt, c.w_ref, skip,
                                         ex_i, ex_f, rvs, mix, np.zeros((n, 2)),
                                         np.zeros((0, 0, 4)), u1)
        e, ed = formation_error(c, As, slot[k], slot_v[k], ref_p[k], ref_v[k], rvs, active, skip,
                                ex_i, ex_f)
        aff = feed_forward(c, a_ff[k], ref_a[k], rvs, skip, ex_i, ex_f, mix)
        u2 = fc2.step(e, ed, A[:n, 3:5], aff, active=active.copy())
        u2 = np.where(np.isnan(over[:, :1]), u2, over)
        new2 = mon2.update(0.1 * k, A[:, 0:2], present.copy())
        new1 = mon1.collect(0.1 * k, nep)
        np.testing.assert_allclose(u1, u2, rtol=1e-12, atol=1e-12)
        assert nsat == fc2.n_saturated
        assert [(e.t, e.a, e.b, e.distance) for e in new1] == [(e.t, e.a, e.b, e.distance) for e in new2]
    assert mon1.count > 0 and mon1.min_obstacle_clearance_m == mon2.min_obstacle_clearance_m
    assert mon1.min_separation_m == mon2.min_separation_m
    # the bound controller sees the kernel's updates of its packed state
    np.testing.assert_allclose(fc1.X, fc2.X, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(fc1.saturated, fc2.saturated)


def test_pack_views_share_the_buffers_and_keep_shapes():
    a = np.arange(12.0).reshape(2, 3, 2)
    i = np.array([[1, 2], [3, 4]], np.int64)
    b = np.array([True, False, True])
    e = np.zeros((0, 4))
    (fb, ib, bb, lay), (va, vi, vb, ve) = pack((a, i, b, e))
    assert fb.shape == (12,) and ib.shape == (4,) and bb.shape == (3,)
    assert lay.tolist() == [[0, 2, 3, 2], [0, 2, 2, 1], [0, 3, 1, 1], [12, 0, 4, 1]]
    for v, x in ((va, a), (vi, i), (vb, b), (ve, e)):
        assert v.shape == x.shape and v.dtype == x.dtype and v.flags.c_contiguous
        np.testing.assert_array_equal(v, x)
    va[1, 2, 0] = -1.0
    assert fb[10] == -1.0 and a[1, 2, 0] == 10.0        # a view of the buffer, not the input
    with pytest.raises(ValueError, match="float64 / int64 / bool"):
        pack((np.zeros(3, np.float32),))
    fc = FleetController(2, 2, DT)
    with pytest.raises(ValueError, match="array 0"):
        fc.bind_kernel_state((np.zeros((3, 2, 4)),) + fc.kernel_state()[1:])


def test_paper_run_twice_in_one_process_is_byte_identical(tmp_path, paper_run):
    # the compiled kernels keep no state between runs: a second run of the paper mission in
    # the same process writes the same trajectory.csv bytes as the session's first one
    from executor.runtime import run

    run(paper_run.mission, paper_run.schedule, out_dir=tmp_path, plots=False)
    a = (paper_run.out / "trajectory.csv").read_bytes()
    assert len(a) > 100_000 and (tmp_path / "trajectory.csv").read_bytes() == a
