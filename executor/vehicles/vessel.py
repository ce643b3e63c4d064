"""The underactuated surface vessel (``model: otter``): Fossen's 3-DOF manoeuvring model,
its guidance and autopilot, and the thrust allocation of two fixed propellers
(docs/design.md, "The vessel model").

Frames: the world is x east, y north; the body frame is x forward, y to the left, z up;
the heading psi is counter-clockwise from the world's x axis. The state of one vessel is

    [x, y, psi, u_r, v_r, r, n_port, n_stbd]

with nu_r = (u_r, v_r, r) the velocity relative to the water in the body frame and n the
propeller speeds [rad/s]. The model, with the water's velocity v_c at the vessel:

    M nu_r' + C(nu_r) nu_r + D(nu_r) nu_r = tau + tau_wind
    eta' = R(psi) nu_r + (v_c, 0)                   (the current's one term)
    n' = (n_cmd - n) / T_n,      thrust_i = k n_i |n_i|  (k forward or reverse)

M = M_RB + M_A (constant, symmetric, positive definite); C = C_RB + C_A, the full
skew-symmetric Coriolis-centripetal matrices (the Munk moment (a22 - a11) u v included);
D: linear damping, quadratic yaw damping and the cross-flow drag strip integral. The
relative-velocity form is the state itself, so a spatially varying, time-varying current
enters only through the kinematics.

One compiled call per control step advances every vessel by ``substeps`` RK4 steps of the
physics period, with the propeller commands of the autopilot held over the control period.
The per-vessel pieces (the dynamics, RK4, the autopilot and the allocation) are inlined
into their callers, and every kernel uses numpy's error model: no division checks, which
the hull file's checks make moot (every divisor is a positive parameter or a guarded
norm). Both leave the floating-point operations and their order as written.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["STATE", "hull_params", "autopilot_gains", "dynamics", "rk4", "allocate",
           "autopilot", "vessel_step", "kinetic_energy", "mass_matrix", "reach_at",
           "terminal_approach"]

#: The state's columns.
STATE = ("x", "y", "psi", "u_r", "v_r", "r", "n_port", "n_stbd")

# parameter record (hull_params): indices
_M, _XG, _IZ, _A11, _A22, _A66, _XU, _YV, _NR, _NRR, _TD, _CD, _NS, _RHO, _YP, _YS, \
    _KF, _KR, _NMAX, _NMIN, _TN, _L = range(22)
# gain record (autopilot_gains): indices
_G_LEAD, _G_KPSI, _G_KR, _G_KI, _G_UKP, _G_UKI, _G_UMAX, _G_CRAB0, _G_CRAB1, _G_ZMAX, \
    _G_TURN, _G_RMAX = range(12)

#: The kernels' compile options: numpy's error model, and the per-vessel pieces inlined
#: into their callers (bench/level2_bench.py --model otter, column "vessel kernel").
_kernel = njit(cache=True, error_model="numpy")
_piece = njit(cache=True, error_model="numpy", inline="always")


def hull_params(hull) -> np.ndarray:
    """The kernel's parameter record of a :class:`formats.hull.Hull`.

    Parameters
    ----------
    hull : formats.hull.Hull.

    Returns
    -------
    (22,) float array.
    """
    return np.array([hull.mass_kg, hull.cg_x_m, hull.inertia_z_kgm2, hull.added_surge_kg,
                     hull.added_sway_kg, hull.added_yaw_kgm2, hull.damp_surge, hull.damp_sway,
                     hull.damp_yaw, hull.damp_yaw_quadratic, hull.draft_m, hull.crossflow_cd,
                     float(hull.crossflow_strips), hull.water_density, hull.prop_y_m[0],
                     hull.prop_y_m[1], hull.k_forward, hull.k_reverse, hull.n_max, hull.n_min,
                     hull.prop_time_constant_s, hull.length_m], float)


def mass_matrix(P: np.ndarray) -> np.ndarray:
    """The constant mass matrix M = M_RB + M_A.

    Parameters
    ----------
    P : (22,) parameter record (:func:`hull_params`).

    Returns
    -------
    (3, 3) float array [kg, kg m, kg m^2], symmetric positive definite.
    """
    m, xg = P[_M], P[_XG]
    return np.array([[m + P[_A11], 0.0, 0.0],
                     [0.0, m + P[_A22], m * xg],
                     [0.0, m * xg, P[_IZ] + P[_A66]]])


#: Guidance lead time [s]: desired velocity = ground velocity + commanded acceleration x
#: lead (tests/vehicles/test_vessel_autopilot.py, the paper mission's tracking bound).
GUIDANCE_LEAD_S = 1.0
#: Heading loop: desired yaw rate = HEADING_GAIN x course error [1/s], capped at the hull's
#: full-differential yaw rate; the yaw-rate loop's bandwidth [rad/s] (same test).
HEADING_GAIN = 0.6
RATE_BANDWIDTH = 2.0
#: Surge speed loop bandwidth [1/s] (same test).
SPEED_BANDWIDTH = 1.0
#: Speed [m/s] below which the heading loop ignores the crab angle, and above which it
#: uses all of it (same test).
CRAB_SPEEDS = (0.3, 0.7)
#: Heading integral gain as a fraction of HEADING_GAIN^2 (same test).
HEADING_KI_FRAC = 0.1
#: Exponent of cos(heading error) that scales the desired speed while turning (0: only the
#: forward-only cut beyond 90 degrees) (same test).
TURN_SPEED_EXPONENT = 1.0
#: A course error beyond this [rad] (150 degrees) keeps the way the vessel is already
#: turning: a desired course straight astern would otherwise flip the turn's side every
#: period (tests/vehicles/test_vessel_autopilot.py, the goal astern).
TURN_HOLD_RAD = 5.0 * math.pi / 6.0


def autopilot_gains(hull, max_speed: float) -> np.ndarray:
    """The guidance-and-autopilot gains for a hull, placed from its mass and damping.

    Parameters
    ----------
    hull : formats.hull.Hull. max_speed : the mission's speed limit [m/s] (<= the hull's).

    Returns
    -------
    (12,) float array: lead [s], heading gain [1/s], yaw-rate gain [N m s], heading
    integral gain [1/s^2], speed Kp [N s/m], Ki [N/m], speed limit [m/s], crab speeds
    [m/s] (2), integrator cap, the turn-speed exponent, the yaw-rate cap [rad/s].
    """
    P = hull_params(hull)
    M = mass_matrix(P)
    m66, m11 = M[2, 2], M[0, 0]
    kr = m66 * RATE_BANDWIDTH
    ki = HEADING_KI_FRAC * HEADING_GAIN * HEADING_GAIN
    ukp = m11 * SPEED_BANDWIDTH
    uki = 0.2 * ukp * SPEED_BANDWIDTH
    # the steady yaw rate of full differential thrust: N_max = N_r r + N_rr r^2
    nmax = hull.max_yaw_moment_nm
    a, b = hull.damp_yaw_quadratic, hull.damp_yaw
    rmax = (nmax / b if a == 0.0 else (-b + math.sqrt(b * b + 4.0 * a * nmax)) / (2.0 * a))
    return np.array([GUIDANCE_LEAD_S, HEADING_GAIN, kr, ki, ukp, uki, float(max_speed),
                     CRAB_SPEEDS[0], CRAB_SPEEDS[1], 1.0, TURN_SPEED_EXPONENT, rmax], float)


@_piece
def _crossflow(P, v, r):
    """Cross-flow drag (Y [N], N [N m]): -1/2 rho T C_d integral over the length of
    |v + x r| (v + x r) (times x for the moment), midpoint strips."""
    ns = int(P[_NS])
    L = P[_L]
    dx = L / ns
    c = -0.5 * P[_RHO] * P[_TD] * P[_CD] * dx
    Y = 0.0
    N = 0.0
    for s in range(ns):
        x = -0.5 * L + (s + 0.5) * dx
        w = v + x * r
        q = abs(w) * w
        Y += q
        N += x * q
    return c * Y, c * N


@_piece
def _thrust(P, n):
    return P[_KF] * n * abs(n) if n > 0.0 else P[_KR] * n * abs(n)


@_piece
def dynamics(P, Minv, s, ncmd, vcx, vcy, fx, fy, damping, out):
    """The state derivative of one vessel (module docstring) into ``out`` (8,).

    Parameters
    ----------
    P : (22,) parameters. Minv : (3, 3) inverse mass matrix. s : (8,) state.
    ncmd : (2,) propeller commands [rad/s]. vcx, vcy : the water's velocity [m/s].
    fx, fy : external force in the world frame [N] (wind). damping : bool, False drops
        every damping term (the energy test).
    """
    psi, u, v, r = s[2], s[3], s[4], s[5]
    c, sn = math.cos(psi), math.sin(psi)
    m, xg, a11, a22 = P[_M], P[_XG], P[_A11], P[_A22]
    tp = _thrust(P, s[6])
    ts = _thrust(P, s[7])
    X = tp + ts
    Y = 0.0
    N = -P[_YP] * tp - P[_YS] * ts
    X += c * fx + sn * fy
    Y += -sn * fx + c * fy
    # C(nu_r) nu_r, C = C_RB + C_A (skew-symmetric)
    g = m * (xg * r + v) + a22 * v
    X -= -g * r
    Y -= (m + a11) * u * r
    N -= g * u - (m + a11) * u * v
    if damping:
        X -= P[_XU] * u
        Y -= P[_YV] * v
        N -= P[_NR] * r + P[_NRR] * abs(r) * r
        yc, nc = _crossflow(P, v, r)
        Y += yc
        N += nc
    out[0] = c * u - sn * v + vcx
    out[1] = sn * u + c * v + vcy
    out[2] = r
    out[3] = Minv[0, 0] * X + Minv[0, 1] * Y + Minv[0, 2] * N
    out[4] = Minv[1, 0] * X + Minv[1, 1] * Y + Minv[1, 2] * N
    out[5] = Minv[2, 0] * X + Minv[2, 1] * Y + Minv[2, 2] * N
    tn = P[_TN]
    out[6] = (ncmd[0] - s[6]) / tn
    out[7] = (ncmd[1] - s[7]) / tn


@_piece
def rk4(P, Minv, s, ncmd, vcx, vcy, fx, fy, damping, h, k1, k2, k3, k4, tmp):
    """One classical RK4 step of :func:`dynamics` on one vessel, inputs held.

    Parameters
    ----------
    P, Minv, ncmd, vcx, vcy, fx, fy, damping : as :func:`dynamics`. s : (8,) state,
        advanced in place. h : float [s], the step. k1, k2, k3, k4, tmp : (8,) scratch.
    """
    dynamics(P, Minv, s, ncmd, vcx, vcy, fx, fy, damping, k1)
    for j in range(8):
        tmp[j] = s[j] + 0.5 * h * k1[j]
    dynamics(P, Minv, tmp, ncmd, vcx, vcy, fx, fy, damping, k2)
    for j in range(8):
        tmp[j] = s[j] + 0.5 * h * k2[j]
    dynamics(P, Minv, tmp, ncmd, vcx, vcy, fx, fy, damping, k3)
    for j in range(8):
        tmp[j] = s[j] + h * k3[j]
    dynamics(P, Minv, tmp, ncmd, vcx, vcy, fx, fy, damping, k4)
    for j in range(8):
        s[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@_piece
def allocate(P, X, Y, N, out):
    """Thrust allocation of the two fixed propellers with saturation, yaw first.

    The propellers give X = T_p + T_s and N = -y_p T_p - y_s T_s, and no sway force: a
    desired Y is never delivered, and the result says so. N is clipped to the moments the
    thrust limits allow, then X to the range that keeps both thrusts within
    [-T_reverse, T_forward] at that N.

    Parameters
    ----------
    P : parameters. X, Y : desired surge and sway forces [N]. N : desired yaw moment [N m].
    out : (5,) float, output: [T_port, T_stbd] [N], the X and N delivered, the sway force
        not delivered (= Y).

    Returns
    -------
    int, bit 1: X was clipped, bit 2: N was clipped, bit 4: a sway force was asked for.
    """
    yp, ys = P[_YP], P[_YS]
    tf = P[_KF] * P[_NMAX] * P[_NMAX]
    tr = P[_KR] * P[_NMIN] * P[_NMIN]
    d = yp - ys
    flags = 4 if Y != 0.0 else 0
    nhi = yp * tr - ys * tf                   # port full astern, starboard full ahead
    nlo = -yp * tf + ys * tr                  # port full ahead, starboard full astern
    if N > nhi:
        N, flags = nhi, flags | 2
    elif N < nlo:
        N, flags = nlo, flags | 2
    # T_p = (-N - ys X) / d and T_s = (N + yp X) / d, each in [-tr, tf], bound X
    a, b = (-tr * d + N) / -ys, (tf * d + N) / -ys
    lo, hi = min(a, b), max(a, b)
    a, b = (-tr * d - N) / yp, (tf * d - N) / yp
    lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
    if X > hi:
        X, flags = hi, flags | 1
    elif X < lo:
        X, flags = lo, flags | 1
    out[0] = (-N - ys * X) / d
    out[1] = (N + yp * X) / d
    out[2] = out[0] + out[1]
    out[3] = -yp * out[0] - ys * out[1]
    out[4] = Y
    return flags


@_piece
def _ground_velocity(s, vcx, vcy):
    """The ground velocity (vx, vy) [m/s] of state ``s``: R(psi) nu_r plus the water's."""
    c, sn = math.cos(s[2]), math.sin(s[2])
    return c * s[3] - sn * s[4] + vcx, sn * s[3] + c * s[4] + vcy


@_piece
def guidance_command(vdx, vdy, vgx, vgy, lead, amax):
    """The command that asks the guidance for a desired ground velocity: (v_d - v) / lead,
    limited to ``amax`` as the runtime's commands are (the vessel evasion's,
    executor/level2/vessel_evasion.py).

    Parameters
    ----------
    vdx, vdy : the desired ground velocity [m/s]. vgx, vgy : the ground velocity [m/s].
    lead : the guidance's lead time [s]. amax : the command limit [m/s^2].

    Returns
    -------
    (ax, ay) [m/s^2].
    """
    ax = (vdx - vgx) / lead
    ay = (vdy - vgy) / lead
    an = math.hypot(ax, ay)
    if an > amax:
        ax *= amax / an
        ay *= amax / an
    return ax, ay


@_piece
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_piece
def autopilot(P, G, s, vgx, vgy, ax, ay, z, dt, ncmd, alloc):
    """Guidance and autopilot of one vessel for one control period.

    Desired velocity = ground velocity + commanded acceleration x lead, capped at the
    speed limit; course and speed from it. Forward only: a desired course more than 90
    degrees off the heading gives speed 0 (slow down and turn), and the speed is scaled
    by cos(heading error) otherwise; a course error beyond ``TURN_HOLD_RAD`` keeps the
    side the vessel is turning to. At walking speed (below the crab compensation's full
    speed) a vessel not asked to speed up pivots with no net thrust ahead. Heading PID on
    the course error (the crab angle is compensated above walking speed), surge speed PI
    with the damping as feed-forward; the integrators ``z`` (2,) [heading, speed] are
    frozen while their output saturates (anti-windup). The allocation turns (X, N) into
    propeller commands ``ncmd`` (2,).

    Parameters
    ----------
    P, G : parameters and gains. s : (8,) state. vgx, vgy : ground velocity [m/s].
    ax, ay : commanded acceleration [m/s^2]. z : (2,) integrators, updated. dt : the
    control period [s]. ncmd : (2,) output [rad/s]. alloc : (5,) scratch/output.

    Returns
    -------
    int, the allocation's saturation flags.
    """
    psi, r = s[2], s[5]
    lead = G[_G_LEAD]
    dx, dy = vgx + ax * lead, vgy + ay * lead
    ud = math.hypot(dx, dy)
    umax = G[_G_UMAX]
    if ud > umax:
        ud = umax
    speed = math.hypot(vgx, vgy)
    chi_d = math.atan2(dy, dx) if ud > 1e-6 else psi
    crab = 0.0
    if speed > G[_G_CRAB0]:
        w = min((speed - G[_G_CRAB0]) / (G[_G_CRAB1] - G[_G_CRAB0]), 1.0)
        crab = w * _wrap(math.atan2(vgy, vgx) - psi)
    e_head = _wrap(chi_d - psi)
    e = _wrap(chi_d - psi - crab)
    if abs(e) > TURN_HOLD_RAD and r * e < 0.0:
        e += 2.0 * math.pi if r > 0.0 else -2.0 * math.pi
    if abs(e_head) > 0.5 * math.pi:
        ud = 0.0
    elif G[_G_TURN] > 0.0:
        ud *= math.cos(e_head) ** G[_G_TURN]
    c, sn = math.cos(psi), math.sin(psi)
    ug = c * vgx + sn * vgy
    # heading: a desired yaw rate from the course error, capped; the rate loop feeds the
    # damping at that rate forward
    rmax = G[_G_RMAX]
    rd = G[_G_KPSI] * e + G[_G_KI] * z[0]
    rsat = rd > rmax or rd < -rmax
    rd = min(max(rd, -rmax), rmax)
    N = G[_G_KR] * (rd - r) + P[_NR] * rd + P[_NRR] * abs(rd) * rd
    eu = ud - ug
    X = P[_XU] * ud + G[_G_UKP] * eu + G[_G_UKI] * z[1]
    if X <= 0.0 and ug < G[_G_CRAB1]:
        # at walking speed and not asked to speed up: pivot with no net thrust ahead
        # (full differential would push the hull forward by T_forward - T_reverse)
        nmax = (P[_YP] - P[_YS]) * P[_KR] * P[_NMIN] * P[_NMIN]
        if N > nmax:
            N, rsat = nmax, True
        elif N < -nmax:
            N, rsat = -nmax, True
    flags = allocate(P, X, 0.0, N, alloc)
    zmax = G[_G_ZMAX]
    if not (flags & 2) and not rsat:
        z[0] = min(max(z[0] + e * dt, -zmax), zmax)
    if not (flags & 1):
        z[1] = min(max(z[1] + eu * dt, -zmax), zmax)
    for i in range(2):
        t = alloc[i]
        ncmd[i] = math.sqrt(t / P[_KF]) if t >= 0.0 else -math.sqrt(-t / P[_KR])
    return flags


@_kernel
def vessel_step(S, Z, P, G, Minv, accel, vc, force, dt, substeps, poses, vel, peak):
    """One control period for K vessels: autopilot, then ``substeps`` RK4 steps each.

    Parameters
    ----------
    S : (K, 8) states, advanced in place. Z : (K, 2) autopilot integrators, in place.
    P : (K, 22) parameters. G : (K, 12) gains. Minv : (K, 3, 3).
    accel : (K, 2) commanded accelerations [m/s^2] (NaN: propellers stopped).
    vc : (K, 2) the water's velocity [m/s] (held over the period).
    force : (K, 2) wind force [N] (held).
    dt : the control period [s]. substeps : physics steps per period.
    poses : (substeps, K, 4) output: [x, y, sin(psi/2), cos(psi/2)] after each physics
        step (the position and the yaw quaternion's z, w, as PyBullet places the hull).
    vel : (K, 3) output: ground velocity [m/s] and yaw rate [rad/s] at the end.
    peak : (2,) the largest |sway speed| [m/s] and |yaw rate| [rad/s] so far, updated at
        every physics step.

    Returns
    -------
    int, how many vessels' allocation saturated.
    """
    K = S.shape[0]
    h = dt / substeps
    k1 = np.empty(8)
    k2 = np.empty(8)
    k3 = np.empty(8)
    k4 = np.empty(8)
    tmp = np.empty(8)
    ncmd = np.empty(2)
    alloc = np.empty(5)
    nsat = 0
    for i in range(K):
        s = S[i]
        vgx, vgy = _ground_velocity(s, vc[i, 0], vc[i, 1])
        if np.isnan(accel[i, 0]) or np.isnan(accel[i, 1]):
            ncmd[0] = 0.0
            ncmd[1] = 0.0
        elif autopilot(P[i], G[i], s, vgx, vgy, accel[i, 0], accel[i, 1], Z[i], dt,
                       ncmd, alloc):
            nsat += 1
        for q in range(substeps):
            rk4(P[i], Minv[i], s, ncmd, vc[i, 0], vc[i, 1], force[i, 0], force[i, 1], True,
                h, k1, k2, k3, k4, tmp)
            poses[q, i, 0] = s[0]
            poses[q, i, 1] = s[1]
            poses[q, i, 2] = math.sin(0.5 * s[2])
            poses[q, i, 3] = math.cos(0.5 * s[2])
            if abs(s[4]) > peak[0]:
                peak[0] = abs(s[4])
            if abs(s[5]) > peak[1]:
                peak[1] = abs(s[5])
        s[2] = _wrap(s[2])
        vel[i, 0], vel[i, 1] = _ground_velocity(s, vc[i, 0], vc[i, 1])
        vel[i, 2] = s[5]
    return nsat


#: Terminal approach of a vessel within DOCK_RANGE_LENGTHS hull lengths of its end slot
#: (farther out the formation controller brings it in): desired speed DOCK_GAIN [1/s] x the
#: distance, at most DOCK_SPEED_FRAC x the reference speed, scaled by cos^2 of the bearing
#: off the bow and never below DOCK_MIN_MPS [m/s] (the direction the autopilot pivots to
#: when the slot is abaft the beam). Under way faster than DOCK_TURN_MPS [m/s] with the slot
#: more than acos(DOCK_TURN_COS) off the bow, it brakes on its heading before it turns.
#: (tests/campaign/test_campaign_models.py ``test_a_late_vessel_rv_docks``.)
DOCK_RANGE_LENGTHS = 5.0
DOCK_GAIN = 0.4
DOCK_SPEED_FRAC = 0.5
DOCK_MIN_MPS = 0.02
DOCK_TURN_MPS = 0.5
DOCK_TURN_COS = math.cos(math.radians(30.0))


@_kernel
def terminal_approach(rows, q, As, yaw, members, active, override, ex_i, arrived, reach, amax,
                      vmax, lead, u, started, dist0):
    """The terminal approach's commands (executor/pipeline.py ``DockStage``): each vessel
    row that is a member, has not arrived, is controlled with no override and no reaction
    term, and is within its reach of its end slot is asked for the velocity towards the
    slot (the module's ``DOCK_*`` rule).

    Parameters
    ----------
    rows : (K,) int64, the vessels' rows. q : (N, 2) the end slots [m]. As : (>= N, 6) the
    sensed states. yaw : (N,) the hull headings [rad]. members, arrived : (N,) bool.
    active : (N,) bool and override : (N, 2) (NaN rows: the controller's command), or
    empty (every row controlled). ex_i : (X,) int64, the rows with a reaction term.
    reach : (K,) [m]. amax : (K,) the command limits [m/s^2]. vmax : the speed cap [m/s].
    lead : the guidance lead [s]. u : (N, 2) the commands [m/s^2], the docking rows
    replaced. started : (K,) bool, set for the vessels that dock. dist0 : (K,) [m], their
    distance when they first do.

    Returns
    -------
    count : int, how many vessels dock this step. new : int, how many of them for the
    first time.
    """
    count = 0
    new = 0
    for j in range(rows.shape[0]):
        i = rows[j]
        if not members[i] or arrived[i]:
            continue
        if active.shape[0] > 0 and (not active[i] or not math.isnan(override[i, 0])):
            continue
        reacting = False
        for e in ex_i:
            if e == i:
                reacting = True
                break
        if reacting:
            continue
        dx = q[i, 0] - As[i, 0]
        dy = q[i, 1] - As[i, 1]
        dist = math.hypot(dx, dy)
        if not dist < reach[j]:
            continue
        bearing = math.atan2(dy, dx)
        ahead = math.cos(bearing - yaw[i])
        fwd = max(ahead, 0.0)
        speed = max(min(DOCK_GAIN * dist, vmax) * (fwd * fwd), DOCK_MIN_MPS)
        vx, vy = As[i, 3], As[i, 4]
        course = bearing
        if ahead < DOCK_TURN_COS and math.hypot(vx, vy) > DOCK_TURN_MPS:
            course = yaw[i]
        u[i, 0], u[i, 1] = guidance_command(math.cos(course) * speed, math.sin(course) * speed,
                                            vx, vy, lead, amax[j])
        if not started[j]:
            started[j] = True
            dist0[j] = dist
            new += 1
        count += 1
    return count, new


@_kernel
def fly_start(s0, z0, W):
    """Start a forward simulation (:func:`fly_step`).

    Parameters
    ----------
    s0 : (8,) state, z0 : (2,) autopilot integrators (both left unchanged). W : (8, 8)
    scratch, written: the simulation's state is ``W[0]``.

    Returns
    -------
    None.
    """
    W[0, :] = s0
    W[1, 0:2] = z0


@_kernel
def fly_step(P, G, Minv, vdx, vdy, vc, amax, dt, W):
    """One period of a forward simulation started by :func:`fly_start`: the
    :func:`guidance_command` for a desired ground velocity, then the autopilot and one RK4
    step.

    Parameters
    ----------
    P, G, Minv : the vessel's records. vdx, vdy : the desired ground velocity [m/s]. vc :
    (2,) the water's velocity [m/s]. amax : the command limit [m/s^2]. dt : the period [s].
    W : (8, 8) the simulation's scratch; its state ``W[0]`` is advanced (position
    ``W[0, 0:2]`` [m]).

    Returns
    -------
    None.
    """
    s, z, k1, k2, k3, k4, tmp = W[0], W[1, 0:2], W[2], W[3], W[4], W[5], W[6]
    ncmd = W[1, 2:4]
    alloc = W[7, 0:5]
    vgx, vgy = _ground_velocity(s, vc[0], vc[1])
    ax, ay = guidance_command(vdx, vdy, vgx, vgy, G[_G_LEAD], amax)
    autopilot(P, G, s, vgx, vgy, ax, ay, z, dt, ncmd, alloc)
    rk4(P, Minv, s, ncmd, vc[0], vc[1], 0.0, 0.0, True, dt, k1, k2, k3, k4, tmp)


@_kernel
def reach_at(P, Minv, speed, h):
    """The hull's reach at a speed: the steady turn rate while holding the speed, and the
    stopping distance under full astern.

    The turn: 60 s from a straight run at ``speed`` with the surge force that holds the
    speed (PI on surge, damping feed-forward) and, beside it, the largest differential
    thrust the limits allow; the rate is the mean |r| over the last 20 s. The stop: from
    ``speed`` at steady thrust, both propellers commanded to full astern, until the surge
    speed reaches 0.

    Parameters
    ----------
    P : (22,) parameters. Minv : (3, 3). speed : float [m/s]. h : float [s], the RK4 step.

    Returns
    -------
    (turn rate [rad/s], stopping distance [m]).
    """
    k1 = np.empty(8)
    k2 = np.empty(8)
    k3 = np.empty(8)
    k4 = np.empty(8)
    tmp = np.empty(8)
    tf = P[_KF] * P[_NMAX] * P[_NMAX]
    tr = P[_KR] * P[_NMIN] * P[_NMIN]
    m11 = P[_M] + P[_A11]
    s = np.zeros(8)
    s[3] = speed
    ncmd = np.zeros(2)
    z = 0.0
    steps = int(60.0 / h)
    acc = 0.0
    cnt = 0
    for k in range(steps):
        e = speed - s[3]
        z += e * h
        X = P[_XU] * speed + m11 * e + 0.2 * m11 * z
        dT = max(0.0, min(tf - 0.5 * X, 0.5 * X + tr))
        for i in range(2):
            Ti = 0.5 * X - dT if i == 0 else 0.5 * X + dT
            Ti = min(max(Ti, -tr), tf)
            ncmd[i] = math.sqrt(Ti / P[_KF]) if Ti >= 0.0 else -math.sqrt(-Ti / P[_KR])
        rk4(P, Minv, s, ncmd, 0.0, 0.0, 0.0, 0.0, True, h, k1, k2, k3, k4, tmp)
        if k * h > 40.0:
            acc += abs(s[5])
            cnt += 1
    rate = acc / cnt if cnt else 0.0
    s[:] = 0.0
    s[3] = speed
    n0 = math.sqrt(P[_XU] * speed / 2.0 / P[_KF]) if speed > 0.0 else 0.0
    s[6] = n0
    s[7] = n0
    ncmd[0] = P[_NMIN]
    ncmd[1] = P[_NMIN]
    for _ in range(steps):
        if s[3] <= 0.0:
            break
        rk4(P, Minv, s, ncmd, 0.0, 0.0, 0.0, 0.0, True, h, k1, k2, k3, k4, tmp)
    return rate, s[0]


def kinetic_energy(P: np.ndarray, s: np.ndarray) -> float:
    """The kinetic energy 1/2 nu_r^T M nu_r of one state.

    Parameters
    ----------
    P : (22,) parameter record. s : (8,) state.

    Returns
    -------
    float [J].
    """
    nu = np.asarray(s, float)[3:6]
    return 0.5 * float(nu @ mass_matrix(P) @ nu)
