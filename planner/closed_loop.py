"""A numpy model of the executor's closed loop without UOs (assembly, formation controller, limits,
shape transitions), in calm water or in a mission's mean current and wind (uniform current,
mean wind force, water drag; no gusts, no variation, no spatial field): the motion Level 1
validates. It must not import pybullet, ompl or fcl, nor numba for a fleet of point masses
(vessel rows fly the executor's compiled vessel step).

It is a model, held to the executor (executor/runtime.py ``run`` with ``level2="off"``) by
tests/planner/test_closed_loop.py; ``formca plan`` uses it because it starts in milliseconds
(no numba). Per control step k (period dt, ``substeps`` physics steps of dt / substeps): the
formation error e, e' of every vehicle from the true states and the coupling of the
formation's topology (executor/control/kernels.py ``formation_error``: no reactions, no RV
handover, no sensor noise); the plan's feed-forward a_ff[k]; the FleetController law
(``controller_step``: reference governor, exact-ZOH controller update, norm saturation of the
acceleration and of the next velocity, anti-windup); then v += u h, p += v h per physics step
(executor/sim/simulator.py; PyBullet with F = m u). The law is the kernels' step for step;
its linear parts are regrouped into a few matrix products (the coupling with the physics, the
controller with the governor's acceleration, the governor's offset update) for speed, so the
two differ by rounding only.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from executor.control.controller import GovernorParams, controller_arrays
from executor.control.coupling import Coupling
from executor.control.linear import PAPER_GAINS, ControllerGains

__all__ = ["CascadeBound", "ClosedLoop", "DEFAULT_GOVERNOR", "cascade_bound", "fly",
           "fly_mission"]

#: The executor's reference governor (FleetController's default).
DEFAULT_GOVERNOR = GovernorParams()


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The executor's motion on the control grid (row k: what it senses at step k, before
    that step's command; the rows of trajectory.csv are every log_every-th of them).

    ids : vehicle ids, array row order.
    t : (K,) [s] control times (the plan's).
    p, v : (K, N, 2) positions [m] and velocities [m/s] at the start of each step.
    u : (K, N, 2) applied accelerations [m/s^2] of each step.
    e : (K, N, 2) the controller's formation error e = p - p_des at each step [m].
    saturated : (K, N) bool, the vehicle's command was clipped at that step.
    saturated_fraction : saturated.mean() (summary.json's ``saturated_fraction`` over the
        same steps).
    p_end, v_end : (N, 2) the state after the last step.
    """

    ids: tuple[int, ...]
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    u: np.ndarray
    e: np.ndarray
    saturated: np.ndarray
    saturated_fraction: float
    p_end: np.ndarray
    v_end: np.ndarray


def _row_sums(c: Coupling) -> np.ndarray:
    """(N,) the kernel's denominators rw + w_ref (CSR entries summed in order, then the
    reference)."""
    ptr, _, wt = c.csr
    s = np.zeros(c.n)
    for i in range(c.n):
        rw = 0.0
        for q in range(int(ptr[i]), int(ptr[i + 1])):
            rw += float(wt[q])
        s[i] = (rw + float(c.w_ref[i])) + 0.0
    return s


def fly(plan: Any, ids: Iterable[int], edges: Iterable[tuple[int, int]], rv: int, *,
        gains: ControllerGains = PAPER_GAINS,
        max_accel: float | np.ndarray = 3.0, max_speed: float | np.ndarray = 4.0,
        p0: np.ndarray | None = None, dt: float | None = None, substeps: int = 4,
        governor: GovernorParams | None = DEFAULT_GOVERNOR,
        steps: int | None = None, current: Any = None, wind_accel: Any = None,
        drag: Any = None, vessels: Any = None) -> ClosedLoop:
    """Fly the nominal plan with the executor's closed loop (no UOs, no Level 2).

    Parameters
    ----------
    plan : planner.nominal.Plan on the control grid (executor.runtime.nominal_plan): t (K,),
        slot, slot_v, a_ff (K, N, 2), ref_p, ref_v (K, 2).
    ids : vehicle ids in the plan's row order.
    edges : (src, dst) id pairs, dst reacts to src (``mission.formation.edges``).
    rv : row of the reference vehicle.
    gains : the linear controller (PAPER_GAINS, or executor.control.controller.gains_for).
    max_accel, max_speed : float or (N,) [m/s^2], [m/s], > 0.
    p0 : (N, 2) initial positions [m]; NaN rows (or None: all) start on their first slot
        ref_p[0] + slot[0]. Vehicles start at rest.
    dt : control period [s] (default: the plan's grid step t[1] - t[0]).
    substeps : physics steps per control step (each dt / substeps).
    governor : the controller's reference governor (the executor's default), or None.
    steps : control steps to fly (default all K).
    current : (2,) uniform water velocity [m/s] (default None: calm water). The vehicles then
        start at rest in the water, ``max_speed`` bounds their speed through the water and
        the water acts through ``drag`` (executor/sim/environment.py's model, uniform).
    wind_accel : (2,) or (N, 2) constant wind force per unit mass [m/s^2] (default none).
    drag : float or (N,) water drag [1/s] (default 0).
    vessels : (rows, models, wind force (2,) [N] or None) of the vessel rows
        (executor/vehicles/model.py VesselModels), or None (default: every row a point mass).
        Those rows fly the commands through their autopilot and hull model
        (executor/vehicles/model.py ``VesselFleet``, the executor's own compiled step; this
        imports numba), starting at rest in the water on the plan's heading, in ``current``
        and that wind (``wind_accel`` and ``drag`` apply to the point rows).

    Returns
    -------
    ClosedLoop.
    """
    ids = tuple(int(i) for i in ids)
    n = len(ids)
    t = np.asarray(plan.t, float)
    K = len(t) if steps is None else min(int(steps), len(t))
    if dt is None:
        dt = float(t[1] - t[0]) if len(t) > 1 else 1.0 / 60.0
    dt = float(dt)
    substeps = int(substeps)
    if n == 0 or K == 0 or substeps < 1 or not dt > 0:
        raise ValueError(f"need vehicles, steps, substeps >= 1 and dt > 0; got {n}, {K}, "
                         f"{substeps}, {dt}")
    h = dt / substeps                         # = 1 / physics_hz for the executor's rates
    amax = np.broadcast_to(np.asarray(max_accel, float), (n,)).copy()
    vmax = np.broadcast_to(np.asarray(max_speed, float), (n,)).copy()
    if np.any(amax <= 0) or np.any(vmax <= 0):
        raise ValueError("max_accel and max_speed must be > 0")
    M, bu, lim, par = controller_arrays(gains, dt, amax, vmax, governor)
    nc = len(bu)
    gov = governor is not None
    coupling = Coupling.from_topology(ids, edges, ids[int(rv)])
    S = _row_sums(coupling)
    WT = np.ascontiguousarray(coupling.W.T)
    m2 = 2 * n

    # Layout. Every per-step quantity is a row of 2N numbers [x of the N vehicles, y of the
    # N vehicles]; a step is ~30 ufunc / BLAS calls on small C-contiguous arrays of one
    # shape (no broadcasting, no Python scalars: ~0.5-0.9 us each). Row k of the record YW
    # holds [e, e', p, v, u, v + u dt] (6, 2N) at step k: the formation error, the state the
    # executor senses, the command it applies.
    #
    # Formation error (kernel formation_error): e_i = y_i - ((sum_j W_ij (y_j - ss_j) +
    # w_ref_i ref) / s_i + ss_i) for y = p and v, i.e. e = y MF - Q with MF = I - W^T / s
    # over the vehicles and Q = ss + (w_ref ref - ss W^T) / s from the plan.
    MF = np.eye(n) - WT / S[None, :]
    slot = np.asarray(plan.slot, float)[:K]
    SS = np.concatenate([slot, np.asarray(plan.slot_v, float)[:K]], axis=2)    # (K, N, 4)
    SS = np.ascontiguousarray(SS.transpose(0, 2, 1))                             # (K, 4, N)
    ref = np.concatenate([np.asarray(plan.ref_p, float)[:K], np.asarray(plan.ref_v, float)[:K]],
                         axis=1)                                                 # (K, 4)
    RW = ref[:, :, None] * coupling.w_ref[None, None, :]
    Q = np.empty((K + 1, 2, m2))
    Q[:K] = (SS + (RW - SS @ WT) / S[None, None, :]).reshape(K, 2, m2)
    Q[K] = Q[K - 1]
    AFF = np.ascontiguousarray(np.asarray(plan.a_ff, float)[:K].transpose(0, 2, 1))
    AFF = AFF.reshape(K, m2)

    YW = np.zeros((K + 1, 6, m2))
    start = np.asarray(plan.ref_p, float)[0][None, :] + slot[0]
    if p0 is not None:
        p0 = np.asarray(p0, float).reshape(n, 2)
        start = np.where(np.isfinite(p0), p0, start)
    YW[0, 2] = start.T.reshape(m2)
    # the water: v' = u + a_wind + drag (v_c - v) on the ground, the speed limit on v - v_c
    water = current is not None or wind_accel is not None or drag is not None
    if water:
        VC = np.repeat(np.asarray(current if current is not None else (0.0, 0.0), float), n)
        WA = np.broadcast_to(np.asarray(wind_accel if wind_accel is not None else (0.0, 0.0),
                                        float), (n, 2)).T.reshape(m2).copy()
        DR = np.tile(np.broadcast_to(np.asarray(drag if drag is not None else 0.0, float),
                                     (n,)), 2)
        AE, VR = np.zeros(m2), np.zeros(m2)
        YW[0, 3] = VC
    ves = None
    if vessels is not None and len(vessels[0]):
        from executor.vehicles.model import VesselFleet

        vrows = np.asarray(vessels[0], np.intp)
        vc0 = np.zeros((len(vrows), 2)) if current is None else np.broadcast_to(
            np.asarray(current, float), (len(vrows), 2)).copy()
        ves = VesselFleet(vrows, vessels[1], start[vrows], np.full(len(vrows),
                          float(plan.heading[0])), vc0, dt, substeps)
        YW[0, 3].reshape(2, n)[:, vrows] = vc0.T
        UN = np.zeros((n, 2))
        VCN = None if current is None else np.broadcast_to(
            np.asarray(current, float), (n, 2)).copy()
        FN = None if len(vessels) < 3 or vessels[2] is None else np.broadcast_to(
            np.asarray(vessels[2], float), (n, 2)).copy()
        PV = YW[:, 2:4].reshape(K + 1, 4, n)
    YW[0, 0:2] = (YW[0, 2:4].reshape(4, n) @ MF).reshape(2, m2) - Q[0]
    SAT = np.zeros((K, n), bool)

    # Physics: ``substeps`` s of semi-implicit Euler v += u h, p += v h (executor/sim/
    # simulator.py; PyBullet with F = m u) are p+ = p + s h v + s (s + 1) / 2 h^2 u and
    # v+ = v + s h u; with the next step's formation error, one product
    # [e+, e'+, p+, v+] = BIG [p, v, u].
    sf = float(substeps)
    phi = np.array([[1.0, sf * h, 0.5 * sf * (sf + 1.0) * h * h], [0.0, 1.0, sf * h]])
    YP = np.kron(phi, np.eye(m2))                                   # (4N, 6N)
    BIG = np.vstack([np.kron(np.eye(4), MF.T) @ YP, YP])            # (8N, 6N)

    # Controller: rows [X (nc), e_c, e_c', a_gov, rr, rr'] of 2N columns, double-buffered:
    # MC [X; e_c; e_c'; a_gov] = [X+; u_fb + a_gov] into the other buffer.
    MC = np.zeros((nc + 1, nc + 3))
    MC[:, :nc + 2] = M.T
    MC[nc, nc + 2] = 1.0
    dtc, w2, w2d = float(par[0]), float(par[1]), float(par[2])
    WG = np.array([[w2, w2d]])                                       # a_gov = w2 rr + w2d rr'
    GU = np.array([[0.5 * dtc * dtc, 1.0, dtc], [dtc, 0.0, 1.0]])   # [r; r'] of [a_gov; rr; rr']
    BN = np.kron(np.ones((2, 2)), np.eye(n))        # row @ BN: per-vehicle sums over the axes

    def rows(*vals) -> np.ndarray:                  # per-vehicle values as (len, 2N) rows
        return np.ascontiguousarray(np.stack([np.tile(np.broadcast_to(
            np.asarray(x, float), (n,)), 2) for x in vals]))

    L01 = rows(lim[:, 0], lim[:, 1])                # linear range [e_lin; v_lin]
    L01SQ = L01 * L01
    L2 = rows(lim[:, 2])                            # bound of a_gov
    L3 = rows(lim[:, 3])                            # bound of r'
    L2SQ, L3SQ = L2 * L2, L3 * L3
    AV2 = rows(lim[:, 4] * lim[:, 4], lim[:, 5] * lim[:, 5])
    DT = rows(dtc)[0]

    ZZ = np.zeros((2, nc + 5, m2))
    ZC = [z[:nc + 3] for z in ZZ]
    EC = [z[nc:nc + 2] for z in ZZ]
    AG = [z[nc + 2:nc + 3] for z in ZZ]
    RN = [z[nc + 3:nc + 5] for z in ZZ]
    AGRN = [z[nc + 2:nc + 5] for z in ZZ]
    OUT = [z[:nc + 1] for z in ZZ[::-1]]
    UFB = [z[nc] for z in ZZ[::-1]]
    XNEW = [z[:nc] for z in ZZ[::-1]]
    RR = np.zeros((2, m2))                          # governor offset [r; r']
    Rd = RR[1:2]
    SQ, NR = np.zeros((2, m2)), np.zeros((2, m2))
    SQ1, NR1 = np.zeros((1, m2)), np.zeros((1, m2))
    OK, OK1 = np.zeros((2, m2), bool), np.zeros((1, m2), bool)
    all_ok, all_ok1 = OK.tobytes().replace(b"\x00", b"\x01"), OK1.tobytes().replace(b"\x00", b"\x01")
    zero_rr = RR.tobytes()

    add, sub, mul, div = np.add, np.subtract, np.multiply, np.divide
    sqrt, maximum, le = np.sqrt, np.maximum, np.less_equal
    # bound ndarray.dot (out positional) skips np.dot's dispatcher: ~0.3 us a call
    sq_bn, sq1_bn, wg_dot, mc_dot, gu_dot, big_dot = (SQ.dot, SQ1.dot, WG.dot, MC.dot,
                                                      GU.dot, BIG.dot)
    def clip(x, sq, nr, ok, ok_all, sum_axes, bound, bound_sq) -> bool:
        """Scale each vehicle's (x, y) pair in the rows ``x`` down to its norm ``bound``
        (``sq``, ``nr``, ``ok`` are the buffers of x's shape); False when all are inside."""
        mul(x, x, sq)
        sum_axes(BN, nr)
        le(nr, bound_sq, ok)
        if ok.tobytes() == ok_all:
            return False
        sqrt(nr, nr)
        maximum(nr, bound, out=nr)
        div(bound, nr, nr)
        mul(x, nr, x)
        return True

    nsat = 0
    idle = gov                                      # the governor's offset is exactly zero
    E2 = YW[:, 0:2]
    ins = YW[:, 2:5].reshape(K + 1, 3 * m2)
    outs = YW[:, 0:4].reshape(K + 1, 4 * m2)
    eouts = outs[:, :m2 * 2].reshape(K + 1, 2, m2)
    for k, e, v, u, w, uw, x_in, x_out, e_out, q, aff, sat in zip(
            range(K), E2, YW[:, 3], YW[:, 4], YW[:, 5], YW[:, 4:6], ins, outs[1:], eouts[1:],
            Q[1:], AFF, SAT):
        b = k & 1
        ec = EC[b]
        # reference governor (kernel controller_step): project (e - r, e' - r') into the
        # linear range by moving r; r's own path back to zero is a saturated critically
        # damped PD. (A clip factor is exactly 1 inside its bound: those steps skip it; with
        # r = r' = 0 and the error inside the linear range the governor changes nothing.)
        sub(e, RR, ec)
        if gov:
            inside = not clip(ec, SQ, NR, OK, all_ok, sq_bn, L01, L01SQ)
            if not (idle and inside):
                idle = False
                rn, ag = RN[b], AG[b]
                sub(e, ec, rn)
                wg_dot(rn, ag)
                clip(ag, SQ1, NR1, OK1, all_ok1, sq1_bn, L2, L2SQ)
        # controller: [X, e_c, e_c'] M -> [X+, u_fb]; u = (u_fb + a_gov) + a_ff
        mc_dot(ZC[b], OUT[b])
        add(UFB[b], aff, u)
        # limits: |u| <= max_accel and |v + u dt| <= max_speed (v through the water)
        if water:
            sub(v, VC, VR)
            v = VR
        mul(u, DT, w)
        add(w, v, w)
        mul(uw, uw, SQ)
        sq_bn(BN, NR)
        le(NR, AV2, OK)
        if OK.tobytes() != all_ok:
            if idle:                                # a clip moves the offset: governor on
                idle = False
                sub(e, ec, RN[b])
                AG[b].fill(0.0)
            nsat += _saturate(u.reshape(2, n), v.reshape(2, n), NR[:, :n], lim, dtc, gov,
                              AG[b].reshape(2, n), XNEW[b].reshape(nc, 2, n), bu, sat)
        if not idle and gov:
            # the offset moves along its path (exact for constant a_gov), |r'| <= v_gov
            gu_dot(AGRN[b], RR)
            clip(Rd, SQ1, NR1, OK1, all_ok1, sq1_bn, L3, L3SQ)
            if RR.tobytes() == zero_rr:
                idle = True
                AG[0].fill(0.0)
                AG[1].fill(0.0)
        # physics over the control period, and the next step's formation error
        if water:
            sub(VC, YW[k, 3], AE)
            mul(AE, DR, AE)
            add(AE, WA, AE)
            add(u, AE, u)
            big_dot(x_in, x_out)
            sub(u, AE, u)
        else:
            big_dot(x_in, x_out)
        if ves is not None:
            # the vessel rows: their own model over the period, then their formation error
            UN[:] = u.reshape(2, n).T
            ves.step(UN, VCN, FN)
            nxt = PV[k + 1]
            nxt[0:2, vrows] = ves.S[:, 0:2].T
            nxt[2:4, vrows] = ves.vel[:, 0:2].T
            e_out[:] = (nxt @ MF).reshape(2, m2)
        sub(e_out, q, e_out)

    def cols(a: np.ndarray) -> np.ndarray:          # (..., 2N) rows -> (..., N, 2)
        return np.ascontiguousarray(a.reshape(a.shape[:-1] + (2, n)).swapaxes(-1, -2))

    return ClosedLoop(ids=ids, t=t[:K].copy(), p=cols(YW[:K, 2]), v=cols(YW[:K, 3]),
                      u=cols(YW[:K, 4]), e=cols(YW[:K, 0]), saturated=SAT,
                      saturated_fraction=float(nsat) / (K * n), p_end=cols(YW[K, 2]),
                      v_end=cols(YW[K, 3]))


def _factor(sq: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """The kernel's norm clip factor: 1 where |x| <= limit (|x|^2 = sq), else limit / |x|."""
    return limit / np.maximum(np.sqrt(sq), limit)


def _saturate(u: np.ndarray, v: np.ndarray, sq: np.ndarray, lim: np.ndarray, dt: float,
              gov: bool, ag: np.ndarray, xnew: np.ndarray, bu: np.ndarray,
              sat: np.ndarray) -> int:
    """The kernel's limits on a step where some vehicle exceeds them: u, v (2, N) command
    (updated in place) and velocity; sq (2, N) [|u|^2; |v + u dt|^2]. Clip the
    acceleration, then the next velocity, then the acceleration again; charge the clipped
    part to the governor's offset (``ag`` (2, N)) or, without a governor, to the next
    controller states (``xnew`` (nc, 2, N)). Writes sat (N,); returns the number of
    saturated vehicles."""
    amax, vmax = lim[:, 4], lim[:, 5]
    bad = ~((sq[0] <= amax * amax) & (sq[1] <= vmax * vmax))
    fa = _factor(sq[0], amax)
    w = v + (u * fa) * dt
    fv = _factor(w[0] * w[0] + w[1] * w[1], vmax)
    w = (w * fv - v) / dt
    fa = _factor(w[0] * w[0] + w[1] * w[1], amax)
    w = w * fa
    delta = np.where(bad, w - u, 0.0)
    np.copyto(u, w, where=bad[None, :])
    if gov:
        ag += delta
    else:
        xnew += bu[:, None, None] * delta[None]
    sat[:] = bad & (np.abs(delta).max(axis=0) > lim[:, 6])
    return int(sat.sum())


def fly_mission(mission: Any, schedule: Any, plan: Any = None, *, config: Any = None,
                steps: int | None = None, point_rows: bool = False) -> ClosedLoop:
    """:func:`fly` for ``mission`` as ``formca execute`` flies it with Level 2 off (no UOs,
    faults or sensor noise): the mission's vehicles (rows in ``mission.ids`` order),
    topology, RV, controller, limits and the starts of the vehicles that assemble (the
    others, a vehicle that joins later included, start on their slot).

    Parameters
    ----------
    mission : formats.mission.Mission, the fleet, its formation topology and starts.
    schedule : formats.schedule.Schedule, the schedule flown.
    plan : planner.nominal.Plan, the nominal plan (default None:
        executor.runtime.nominal_plan(mission, schedule, mission.duration_s, config), what
        the executor flies).
    config : executor.runtime.RuntimeConfig (default None: the executor's, 240 Hz physics,
        60 Hz control).
    steps : int, control steps to fly (default None: the whole plan).
    point_rows : bool, fly the vessels as point masses with their limits too (default False:
        their own model); the reference response :func:`cascade_bound` compares with.

    Returns
    -------
    ClosedLoop, rows in ``mission.ids`` order.
    """
    from executor.control.controller import gains_for
    from executor.runtime import RuntimeConfig, nominal_plan
    from formats.roles import resolve_reference_vehicle

    cfg = RuntimeConfig() if config is None else config
    ids = tuple(mission.ids)
    substeps = max(1, int(round(cfg.physics_hz / cfg.control_hz)))
    if plan is None:
        plan = nominal_plan(mission, schedule, float(mission.duration_s), cfg)
    vs = mission.vehicles
    # vehicles that assemble start where they are; the others (a vehicle that joins later
    # included: Level 2 handles the join) start on their slots, as in the nominal plan
    from planner.nominal import vehicle_starts

    st = vehicle_starts(mission, ids)
    p0 = np.full((len(ids), 2), np.nan) if st is None else np.asarray(st.positions, float)
    env = getattr(mission, "environment", None)
    water: dict = {}
    if env is not None:
        # the mean current (its uniform part) and the mean wind force; no gusts, no variation
        cur, wind = env.current, env.wind
        mass = np.array([v.mass_kg for v in vs], float)
        water = {"current": cur.velocity if cur is not None else (0.0, 0.0),
                 "wind_accel": (np.asarray(wind.force_n, float)[None, :] / mass[:, None]
                                if wind is not None else None),
                 "drag": np.array([v.water_drag_per_s for v in vs], float)}
    rows = [k for k, v in enumerate(vs) if getattr(v, "hull", None) is not None]
    vessels = None
    if rows and not point_rows:
        from executor.vehicles.model import model_of

        wind = env.wind if env is not None else None
        vessels = (rows, [model_of(vs[k]) for k in rows],
                   None if wind is None else np.asarray(wind.force_n, float))
    return fly(plan, ids, mission.formation.edges, ids.index(resolve_reference_vehicle(mission)),
               gains=gains_for(mission), max_accel=np.array([v.max_accel for v in vs], float),
               max_speed=np.array([v.max_speed for v in vs], float), p0=p0,
               dt=substeps / cfg.physics_hz, substeps=substeps, steps=steps, vessels=vessels,
               **water)


@dataclass(frozen=True)
class CascadeBound:
    """What the vessels' inner loop adds to the certified outer loop along a schedule's
    closed loop (:func:`cascade_bound`).

    d_max, d_rms : largest and RMS |d| [m/s^2] of the inner loop's deviation from the point
        model, d = (v_{k+1} - v_k) / dt - u_k (the acceleration the vessel did not give).
    d_l2 : L2 norm of d over the run, both axes and every vehicle [m/s^1.5].
    gamma : the outer loop's disturbance gain (executor/control/robustness.py
        ``disturbance_gain``, the sampled loop of the reference topology) [m per m/s^2].
    share_l2 : L2 norm of e - e_point [m s^0.5], the formation error minus that of the same
        plan flown by point masses: the inner loop's share of the error.
    saturated_fraction : share of vehicle steps whose command was clipped (the bound assumes
        none: the outer loop is linear then).
    duration_s : the time flown [s].
    """

    d_max: float
    d_rms: float
    d_l2: float
    gamma: float
    share_l2: float
    saturated_fraction: float
    duration_s: float

    @property
    def bound_l2(self) -> float:
        """gamma x d_l2 [m s^0.5]: the bound on ``share_l2`` while the outer loop is linear."""
        return self.gamma * self.d_l2

    @property
    def holds(self) -> bool:
        """Whether the measured share is within the bound."""
        return bool(self.share_l2 <= self.bound_l2)


def cascade_bound(mission: Any, schedule: Any, *, config: Any = None) -> CascadeBound:
    """The certificate's honest cascade figure for a mission with vessels: fly the schedule's
    closed loop (no UOs) with the vessels' model and with point masses, measure how far each
    vessel's acceleration departs from the command, and bound the error that departure causes
    by the outer loop's certified disturbance gain: ||e - e_point||_2 <= gamma ||d||_2, exact
    for the linear outer loop (no saturation, the reference governor idle) up to the
    vessels' position update within a period.

    Parameters
    ----------
    mission : formats.mission.Mission with at least one vessel.
    schedule : formats.schedule.Schedule, the schedule flown.
    config : executor.runtime.RuntimeConfig (default None: the executor's).

    Returns
    -------
    CascadeBound.
    """
    from executor.control.controller import gains_for
    from executor.control.coupling import Coupling
    from executor.control.robustness import disturbance_gain
    from executor.runtime import RuntimeConfig, nominal_plan
    from formats.roles import resolve_reference_vehicle

    cfg = RuntimeConfig() if config is None else config
    plan = nominal_plan(mission, schedule, float(mission.duration_s), cfg)
    cl = fly_mission(mission, schedule, plan, config=cfg)
    ref = fly_mission(mission, schedule, plan, config=cfg, point_rows=True)
    dt = float(cl.t[1] - cl.t[0])
    d = (cl.v[1:] - cl.v[:-1]) / dt - cl.u[:-1]
    dn = np.hypot(d[..., 0], d[..., 1])
    share = cl.e[:-1] - ref.e[:-1]
    c = Coupling.from_topology(tuple(mission.ids), mission.formation.edges,
                               resolve_reference_vehicle(mission))
    return CascadeBound(d_max=float(dn.max()), d_rms=float(np.sqrt((dn * dn).mean())),
                        d_l2=float(np.sqrt((dn * dn).sum() * dt)),
                        gamma=float(disturbance_gain(c, gains_for(mission), dt)),
                        share_l2=float(np.sqrt((share * share).sum() * dt)),
                        saturated_fraction=float(max(cl.saturated_fraction,
                                                     ref.saturated_fraction)),
                        duration_s=float(cl.t[-1]))
