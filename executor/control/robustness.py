"""Robustness of a formation's linear closed loop: the delay margin on received neighbour
states and the H-infinity gain from a force disturbance to the formation error.

Builds and analyses matrices only (numpy / scipy; never python-control): ``formca check``
prints both beside the stability certificate (executor/control/stability.py).

**Delay model** (per axis; the axes decouple). The runtime's controller runs at period
dt = 1 / control_hz: vehicle i is p_i'' = u_i sampled with zero-order hold, its controller
the exact-ZOH discretisation of ``linear.controller_state_space``
(``linear.sampled_loop_matrix``). At control step k its formation error is
e_i = p_i[k] - sum_j A_ij p^_j and e_i' = v_i[k] - sum_j A_ij v^_j, where A = I - M
(``coupling.coupling_matrix``: the neighbour weights divided by the row total, reference
point and external nodes included in the total) and (p^_j, v^_j) is what i has received
from j. The vehicle's own state, the reference point and external nodes (exogenous, zero
here) are not delayed. Every vehicle broadcasts y_j = (p_j, v_j) at the steps that are
multiples of ``every``; a broadcast arrives ``d`` steps later and is used until the next
one arrives, so at step k the receiver uses y_j[t], t the latest multiple of ``every``
with t <= k - d (an age of d .. d + every - 1 steps; ``every`` = 1: a constant delay of d
steps, d = 0: the undelayed sampled loop). With ``horizon_s`` > 0 the received position
is propagated with the received velocity, p^_j = p_j[t] + min((k - t) dt, horizon_s)
v_j[t], as executor/level2/channel.py estimates a neighbour. The margin d* is the largest
d such that the loop is stable (spectral radius < 1 over one broadcast period) for every
delay 0, 1, ..., d; -1 when it is unstable without delay. A delayed loop can be stable
again at longer delays (the paper triangle's second mode is unstable for 1..16 steps and
stable for 17..34); d* is the first instability minus one.

**Modal decomposition.** Every vehicle runs the same loop and the delay acts on the
neighbour terms only, so with the Schur form A = Q T Q^H the whole formation's delayed
loop is block triangular: its spectrum is the union, over the eigenvalues mu of A
(mu = 1 - lambda, lambda the eigenvalues of M, ``stability.coupling_eigenvalues``), of
one vehicle's loop with the neighbour term -mu y delayed (``delayed_loop_matrix``). Over
one broadcast period E = ``every`` that loop is time invariant: with X_n = s[n E]
(s = [p, v, xc], the single-vehicle state), b_n = H X_n = y[n E] and d = q E + r (0 <= r < E),
X_{n+1} = F^E X_n - mu (G_hi b_{n-q} + G_lo b_{n-q-1}), F the undelayed single-vehicle
loop (``sampled_loop_matrix(gains, dt, 1)``). Its unstable eigenvalues are the zeros
outside the unit circle of f(z) = det(I + mu z^-q T(z)), T(z) = H (zI - F^E)^-1
(G_hi + G_lo / z) (2 x 2), which the argument principle counts as
(unstable poles of F^E) - (winding number of f around 0 on the unit circle): the search
counts every delay this way on a dense grid of the circle (one evaluation of T per
delay class; a delay whose phase steps are not resolved is solved by eigenvalues), stops
at the first unstable delay, and confirms the boundary with the eigenvalues of the
augmented matrix (d* stable, d* + 1 unstable). Where |mu| sup |eig T| < 1 on the whole
circle (small gain) the mode is stable for every longer delay of its class. The search
stops at ``cap`` (default ``DEFAULT_CAP`` steps): a margin equal to ``cap`` means
"stable for every delay up to cap, and possibly beyond".

**Disturbance gain.** The H-infinity norm from an acceleration disturbance a_i added to
every vehicle's p_i'' = u_i + a_i (force / mass; the controller does not see it) to the
formation errors e = M p, both N-vectors per axis [m per m/s^2]. With a control period dt
(as ``formca check`` uses it) this is the sampled loop the runtime runs: a held over each
period, e at the control steps, the exact-ZOH controller (``disturbance_system``); its norm
over the unit circle is computed as the continuous norm (``linear.hinf_norm``) of its
bilinear image s = (2 / dt) (z - 1) / (z + 1), which has the same norm and no feed-through
(the response to a held acceleration has a zero at z = -1). Without dt it is the
continuous loop (``stability.closed_loop_matrix``). When M is normal (A = Q diag(mu) Q^H
with Q unitary) the transfer is unitarily block diagonal and its norm is the largest
single-mode norm (lambda p from a, the loop with plant gain lambda); otherwise the full
N (nc + 2)-state system is used, up to ``FULL_STATES_MAX`` states, and beyond that its
frequency response P M (I - L M)^-1 (P: position per unit command, L: one vehicle's
return, scalar transfers) on a grid holding every lightly damped closed-loop resonance,
refined at the peaks (the tests hold it to the state-space norm within 1e-6). Gains are
remembered per controller, dt and M up to a permutation of the vehicles (``_canonical``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from executor.control.coupling import Coupling, coupling_matrix
from executor.control.linear import (
    ControllerGains,
    controller_state_space,
    discretize_zoh,
    hinf_norm,
    loop_matrix,
    sampled_loop_matrix,
)

__all__ = ["DEFAULT_CAP", "FULL_STATES_MAX", "DelayMargin", "neighbour_modes",
           "delayed_loop_matrix", "mode_delay_margin", "delay_margin_steps", "delay_margin",
           "disturbance_system", "disturbance_gain"]

#: delays searched, in control steps (600 = 10 s at 60 Hz)
DEFAULT_CAP = 600
#: the full state-space H-infinity norm (``linear.hinf_norm``) is used up to this many states
FULL_STATES_MAX = 45
#: a loop is stable when its spectral radius is below 1 - RADIUS_TOL
RADIUS_TOL = 1e-9
#: uniform points of the grid on the unit circle (plus points clustered at the loop's poles)
_GRID = 1 << 15
#: a winding count is trusted when no phase step along the grid exceeds this [rad]
_MAX_STEP = 1.0


def _key(g: ControllerGains, dt: float) -> tuple:
    return (g.Ak.tobytes(), g.Bk.tobytes(), g.Ck.tobytes(), g.Dk.tobytes(), g.Ak.shape,
            g.k1, g.k2, g.k3, g.kp, g.ki, float(dt))


@dataclass(frozen=True, eq=False)
class _Loop:
    """One vehicle's sampled loop and its neighbour input (private).

    F : (n1, n1) undelayed single-vehicle loop (own error only), states [p, v, xc].
    G : (n1, 2) response of one step to an extra [e, e'] input (the neighbour term).
    lam, V, Vi : eigen-decomposition of F (Vi = V^-1); ``pf`` whether it is well
    conditioned enough for partial fractions.
    dt : the control period; Ad, Bd : the exact-ZOH controller (``discretize_zoh``).
    """

    F: np.ndarray
    G: np.ndarray
    lam: np.ndarray
    V: np.ndarray
    Vi: np.ndarray
    pf: bool
    dt: float
    Ad: np.ndarray
    Bd: np.ndarray

    @property
    def n1(self) -> int:
        return int(self.F.shape[0])


_LOOPS: dict[tuple, _Loop] = {}
_GRIDS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_TFS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _loop(gains: ControllerGains, dt: float) -> _Loop:
    key = _key(gains, dt)
    hit = _LOOPS.get(key)
    if hit is not None:
        return hit
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    Ad, Bd = discretize_zoh(Ac, Bc, dt)
    F = sampled_loop_matrix(gains, dt, 1.0)
    n1 = F.shape[0]
    G = np.zeros((n1, 2))
    for k in range(2):
        G[0, k] = 0.5 * dt * dt * Dc[0, k]
        G[1, k] = dt * Dc[0, k]
        G[2:, k] = Bd[:, k] + Bd[:, 2] * Dc[0, k]
    lam, V = np.linalg.eig(F)
    cond = np.linalg.cond(V)
    Vi = np.linalg.inv(V) if np.isfinite(cond) else np.full_like(V, np.nan)
    if len(_LOOPS) > 64:
        _LOOPS.clear()
        _GRIDS.clear()
        _TFS.clear()
    lp = _Loop(F=F, G=G, lam=lam, V=V, Vi=Vi, pf=bool(cond < 1e8), dt=float(dt), Ad=Ad, Bd=Bd)
    _LOOPS[key] = lp
    return lp


def _pi(lag: int, dt: float, horizon_s: float) -> np.ndarray:
    """(2, 2): the received [p, v] as used after ``lag`` steps (propagation over the age)."""
    P = np.eye(2)
    P[0, 1] = min(lag * dt, horizon_s) if horizon_s > 0 else 0.0
    return P


def _lifted(lp: _Loop, every: int, d: int, horizon_s: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """F^E, G_hi, G_lo (module docstring) and q, r with d = q E + r."""
    E = int(every)
    q, r = divmod(int(d), E)
    n1 = lp.n1
    pw = [np.eye(n1)]
    for _ in range(E):
        pw.append(lp.F @ pw[-1])
    Ghi = np.zeros((n1, 2))
    Glo = np.zeros((n1, 2))
    for phi in range(E):
        lag = d + (phi - r) % E          # the age at phase phi of the period
        term = pw[E - 1 - phi] @ lp.G @ _pi(lag, lp.dt, horizon_s)
        if phi >= r:
            Ghi += term
        else:
            Glo += term
    return pw[E], Ghi, Glo, q, r


def delayed_loop_matrix(gains: ControllerGains, dt: float, mu: complex, delay: int,
                        every: int = 1, horizon_s: float = 0.0) -> np.ndarray:
    """One mode of the delayed formation loop over one broadcast period (module docstring).

    State [X, b_{n-1}, ..., b_{n-m}]: X = [p, v, xc] of the mode at the period's first
    step, b the broadcast [p, v] samples of the last m periods (m = q, or q + 1 when
    ``delay`` is not a multiple of ``every``; d = q every + r). For ``every`` = 1 this is
    the single-step loop with a shift register of the ``delay`` past [p, v] samples.

    Parameters
    ----------
    gains : ControllerGains, the controller of every vehicle.
    dt : float [s], the control period.
    mu : complex, an eigenvalue of the neighbour weight matrix A = I - M.
    delay : int >= 0, the delay d of a broadcast [control steps].
    every : int >= 1, a broadcast every ``every`` control steps (default 1).
    horizon_s : float [s], received positions are propagated with the received velocity
        for min(age, horizon_s) (default 0: held).

    Returns
    -------
    (n1 + 2 m, n1 + 2 m) float array (complex when ``mu`` is not real), n1 = nk + 5; the
    mode is stable when its spectral radius is < 1.
    """
    if int(every) < 1 or int(delay) < 0:
        raise ValueError(f"need every >= 1 and delay >= 0, got {every}, {delay}")
    lp = _loop(gains, dt)
    FF, Ghi, Glo, q, r = _lifted(lp, int(every), int(delay), float(horizon_s))
    m = q + (1 if r else 0)
    n1 = lp.n1
    mu = complex(mu)
    dtype = complex if mu.imag != 0 else float
    mu_ = mu if dtype is complex else mu.real
    n = n1 + 2 * m
    P = np.zeros((n, n), dtype=dtype)
    P[:n1, :n1] = FF
    H = np.zeros((2, n1))
    H[0, 0] = H[1, 1] = 1.0

    def use(Gm: np.ndarray, lag: int) -> None:     # X+ -= mu Gm b_{n-lag}
        if lag == 0:
            P[:n1, :n1] -= mu_ * (Gm @ H)
        else:
            P[:n1, n1 + 2 * (lag - 1):n1 + 2 * lag] -= mu_ * Gm

    use(Ghi, q)
    if r:
        use(Glo, q + 1)
    if m:
        P[n1:n1 + 2, :n1] = H                       # b_n enters the buffer
        for k in range(1, m):
            P[n1 + 2 * k:n1 + 2 * k + 2, n1 + 2 * (k - 1):n1 + 2 * k] = np.eye(2)
    return P


def _radius(gains: ControllerGains, dt: float, mu: complex, d: int, every: int,
            horizon_s: float) -> float:
    P = delayed_loop_matrix(gains, dt, mu, d, every, horizon_s)
    return float(np.max(np.abs(np.linalg.eigvals(P))))


def _stable(rad: float) -> bool:
    return rad < 1.0 - RADIUS_TOL


def _grid(lp: _Loop, every: int) -> tuple[np.ndarray, np.ndarray]:
    """Points z = exp(j theta) on the unit circle, theta ascending in [0, 2 pi), with
    clusters at the angles of the poles of F^E near the circle."""
    key = (id(lp), every)
    hit = _GRIDS.get(key)
    if hit is not None:
        return hit
    th = [np.linspace(0.0, 2 * np.pi, _GRID, endpoint=False)]
    poles = lp.lam ** every
    for p in poles:
        if abs(p) > 0.5:
            w = max(1.0 - abs(p), 1e-9)
            th.append(np.angle(p) + w * np.tan(np.linspace(-1.5, 1.5, 121)))
    theta = np.unique(np.mod(np.concatenate(th), 2 * np.pi))
    out = (theta, np.exp(1j * theta))
    _GRIDS[key] = out
    return out


def _transfer(lp: _Loop, every: int, d: int, horizon_s: float, d_sat: int
              ) -> tuple[np.ndarray, np.ndarray] | None:
    """trace and determinant of T(z) (module docstring) on the grid, or None when F is
    too badly conditioned for partial fractions."""
    if not lp.pf:
        return None
    E = int(every)
    q, r = divmod(int(d), E)
    key = (id(lp), E, r, int(d) if int(d) < d_sat else -1, float(horizon_s))
    hit = _TFS.get(key)
    if hit is not None:
        return hit
    _FF, Ghi, Glo, _q, _r = _lifted(lp, E, int(d), horizon_s)
    _theta, z = _grid(lp, E)
    poles = lp.lam ** E
    HV = lp.V[:2, :]                                   # H V
    Rhi = HV[:, :, None] * (lp.Vi @ Ghi)[None, :, :]   # (2, n1, 2): residues a, i, b
    Rlo = HV[:, :, None] * (lp.Vi @ Glo)[None, :, :]
    inv = 1.0 / (z[:, None] - poles[None, :])          # (K, n1)
    T = (np.einsum("ki,aib->kab", inv, Rhi)
         + np.einsum("ki,aib->kab", inv / z[:, None], Rlo))
    tr = T[:, 0, 0] + T[:, 1, 1]
    det = T[:, 0, 0] * T[:, 1, 1] - T[:, 0, 1] * T[:, 1, 0]
    out = (tr, det)
    if len(_TFS) > 256:
        _TFS.clear()
    _TFS[key] = out
    return out


def _count(lp: _Loop, mu: complex, every: int, d: int, horizon_s: float, d_sat: int
           ) -> int | None:
    """Number of unstable eigenvalues of the mode at delay d by the argument principle,
    or None when the grid does not resolve it."""
    tf = _transfer(lp, every, d, horizon_s, d_sat)
    if tf is None:
        return None
    tr, det = tf
    theta, z = _grid(lp, every)
    q = d // every
    zq = np.exp(-1j * q * theta)
    f = 1.0 + mu * zq * tr + (mu * mu) * (zq * zq) * det
    if not np.all(np.isfinite(f)) or np.min(np.abs(f)) == 0.0:
        return None
    steps = np.angle(np.r_[f[1:], f[:1]] / f)
    if np.max(np.abs(steps)) > _MAX_STEP:
        return None
    wind = int(round(float(np.sum(steps)) / (2 * np.pi)))
    p_out = int(np.sum(np.abs(lp.lam) ** every > 1.0))
    return p_out - wind


def _small_gain(lp: _Loop, mu: complex, every: int, d: int, horizon_s: float, d_sat: int
                ) -> bool:
    """|mu| sup |eig T| < 1 on the grid and F^E stable: f cannot vanish for any q of this
    delay class, and shrinking mu to 0 keeps its winding number 0 (stable)."""
    tf = _transfer(lp, every, d, horizon_s, d_sat)
    if tf is None or np.any(np.abs(lp.lam) ** every >= 1.0):
        return False
    tr, det = tf
    disc = np.sqrt(tr * tr - 4 * det + 0j)
    rho = np.maximum(np.abs(tr + disc), np.abs(tr - disc)) / 2
    return bool(abs(mu) * float(np.max(rho)) < 1.0 - 1e-6)


def mode_delay_margin(gains: ControllerGains, dt: float, mu: complex, every: int = 1,
                      cap: int = DEFAULT_CAP, horizon_s: float = 0.0) -> int:
    """Delay margin of one mode: the largest d <= cap with the mode stable for 0..d.

    Parameters
    ----------
    gains : ControllerGains, the controller of every vehicle.
    dt : float [s], the control period.
    mu : complex, an eigenvalue of the neighbour weight matrix A = I - M.
    every : int >= 1, a broadcast every ``every`` control steps (default 1).
    cap : int >= 0, the longest delay searched [steps] (default ``DEFAULT_CAP``).
    horizon_s : float [s], propagation horizon of received positions (default 0: held).

    Returns
    -------
    int: -1 when the mode is unstable without delay, ``cap`` when it is stable for every
    delay 0..cap, else d* (stable at 0..d*, unstable at d* + 1).
    """
    every, cap = int(every), int(cap)
    if every < 1 or cap < 0:
        raise ValueError(f"need every >= 1 and cap >= 0, got {every}, {cap}")
    mu = complex(mu)
    if not _stable(_radius(gains, dt, mu, 0, every, horizon_s)):
        return -1
    if mu == 0:
        return cap                          # no neighbour term: the delay does not matter
    lp = _loop(gains, dt)
    d_sat = int(math.ceil(horizon_s / dt - 1e-9)) if horizon_s > 0 else 0
    small: list[bool | None] = [None] * every     # per class d % every, from d >= d_sat on
    first = None
    for d in range(1, cap + 1):
        r = d % every
        if d >= d_sat:
            # the loop's transfer no longer changes with d in this class: small gain
            # there means stable for every longer delay of the class
            if small[r] is None:
                small[r] = _small_gain(lp, mu, every, d, horizon_s, d_sat)
            if small[r]:
                if all(small):
                    break
                continue
        n = _count(lp, mu, every, d, horizon_s, d_sat)
        if n is None:
            n = 0 if _stable(_radius(gains, dt, mu, d, every, horizon_s)) else 1
        if n > 0:
            first = d
            break
    if first is None:
        return cap
    # the boundary by eigenvalues: stable at first - 1, unstable at first
    ok = (not _stable(_radius(gains, dt, mu, first, every, horizon_s))
          and (first == 1 or _stable(_radius(gains, dt, mu, first - 1, every, horizon_s))))
    if ok:
        return first - 1
    for d in range(1, cap + 1):             # the grid was misled: every delay by eigenvalues
        if not _stable(_radius(gains, dt, mu, d, every, horizon_s)):
            return d - 1
    return cap


def neighbour_modes(coupling: Coupling | np.ndarray,
                    external_edges: Iterable[tuple[int, float]] = ()) -> np.ndarray:
    """The distinct eigenvalues mu of the neighbour weight matrix A = I - M.

    Parameters
    ----------
    coupling : Coupling, or an (N, N) array: the neighbour weight matrix A itself (row i:
        the weights of i's neighbours divided by i's total weight, reference point and
        external nodes included; non-negative, row sums <= 1).
    external_edges : (vehicle row, weight > 0) pairs, reaction edges to external nodes
        (UOs), only with a Coupling (default none).

    Returns
    -------
    (K,) complex array: one of each conjugate pair (imaginary part >= 0), rounded to 12
    digits (conjugate modes have conjugate spectra).

    Raises
    ------
    ValueError : an array that is not square, has negative entries or a row sum > 1, or
        comes with external edges.
    """
    if isinstance(coupling, Coupling):
        from executor.control.stability import coupling_eigenvalues

        mu = 1.0 - coupling_eigenvalues(coupling, tuple(external_edges))
    else:
        if tuple(external_edges):
            raise ValueError("external edges need a Coupling (the weight matrix A already "
                             "includes them in its row totals)")
        A = np.asarray(coupling, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ValueError(f"the neighbour weight matrix must be square, got {A.shape}")
        if np.any(A < 0) or np.any(A.sum(axis=1) > 1 + 1e-9):
            raise ValueError("the neighbour weight matrix needs weights >= 0 and row sums "
                             "<= 1 (each row divided by its total: I - coupling_matrix(c))")
        mu = np.linalg.eigvals(A) if A.size else np.zeros(0, complex)
    mu = np.round(mu.real, 12) + 1j * np.round(np.abs(mu.imag), 12)
    return np.unique(mu)


def delay_margin_steps(coupling: Coupling | np.ndarray, gains: ControllerGains, dt: float,
                       every: int = 1, cap: int = DEFAULT_CAP, *,
                       external_edges: Iterable[tuple[int, float]] = (),
                       horizon_s: float = 0.0) -> int:
    """Delay margin of the whole formation's sampled loop [control steps] (module docstring).

    Parameters
    ----------
    coupling : Coupling, or the (N, N) neighbour weight matrix A = I - M (see
        ``neighbour_modes``).
    gains : ControllerGains, the controller of every vehicle.
    dt : float [s], the control period (1 / control_hz).
    every : int >= 1, neighbours broadcast every ``every`` control steps, held between
        (default 1: every step).
    cap : int >= 0, the longest delay searched [steps] (default ``DEFAULT_CAP``).
    external_edges : (vehicle row, weight > 0) pairs, reaction edges to UOs (Coupling only;
        default none).
    horizon_s : float [s], received positions propagated with the received velocity for
        min(age, horizon_s) (default 0: held).

    Returns
    -------
    int: d*, the largest delay d such that every delay 0..d is stable; -1 when the loop is
    unstable without delay; ``cap`` when every delay up to ``cap`` is stable (the margin is
    then at least cap steps).
    """
    best = int(cap)
    for mu in neighbour_modes(coupling, external_edges):
        best = min(best, mode_delay_margin(gains, dt, complex(mu), every, best, horizon_s))
        if best < 0:
            break
    return best


@dataclass(frozen=True)
class DelayMargin:
    """A delay margin with its units (``delay_margin``).

    steps : d* [control steps]; -1: unstable without delay; == cap: at least cap.
    dt : control period [s].  every : broadcast period [control steps].
    cap : the longest delay searched [steps].  horizon_s : propagation horizon [s].
    """

    steps: int
    dt: float
    every: int = 1
    cap: int = DEFAULT_CAP
    horizon_s: float = 0.0

    @property
    def capped(self) -> bool:
        """True when every delay up to ``cap`` is stable (the margin is at least cap)."""
        return self.steps >= self.cap

    @property
    def seconds(self) -> float:
        """d* dt [s] (nan when unstable without delay; cap dt, a lower bound, when capped)."""
        return float("nan") if self.steps < 0 else self.steps * self.dt


def delay_margin(coupling: Coupling | np.ndarray, gains: ControllerGains, dt: float,
                 every: int = 1, cap: int = DEFAULT_CAP, *,
                 external_edges: Iterable[tuple[int, float]] = (),
                 horizon_s: float = 0.0) -> DelayMargin:
    """``delay_margin_steps`` with its units.

    Parameters
    ----------
    coupling : Coupling, or the (N, N) neighbour weight matrix A = I - M.
    gains : ControllerGains, the controller of every vehicle.
    dt : float [s], the control period.
    every : int >= 1, broadcast period [control steps] (default 1).
    cap : int >= 0, the longest delay searched [steps] (default ``DEFAULT_CAP``).
    external_edges : (vehicle row, weight > 0) pairs, reaction edges to UOs (default none).
    horizon_s : float [s], propagation horizon of received positions (default 0: held).

    Returns
    -------
    DelayMargin.
    """
    steps = delay_margin_steps(coupling, gains, dt, every, cap, external_edges=external_edges,
                               horizon_s=horizon_s)
    return DelayMargin(steps=steps, dt=float(dt), every=int(every), cap=int(cap),
                       horizon_s=float(horizon_s))


def disturbance_system(c: Coupling, gains: ControllerGains, dt: float | None = None, *,
                       external_edges: Iterable[tuple[int, float]] = ()
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The formation loop from acceleration disturbances to formation errors, one axis.

    Parameters
    ----------
    c : Coupling, the formation.
    gains : ControllerGains, the controller of every vehicle.
    dt : float [s] or None (default): the control period of the sampled loop (the runtime's
        exact-ZOH controller, the disturbance held over each period); None: the continuous
        loop (``stability.closed_loop_matrix``).
    external_edges : (vehicle row, weight > 0) pairs, reaction edges to UOs (default none).

    Returns
    -------
    A : (N n1, N n1) float array, the state matrix (one-step transition when ``dt`` is
        given); vehicle-major states [p_i, p_i', xc_i], n1 = nk + 5.
    B : (N n1, N) float array, the input of the disturbances a_i [m/s^2] into p_i''.
    C : (N, N n1) float array, the formation errors e = M p [m].
    """
    from executor.control.stability import _external_vector, closed_loop_matrix

    ext = tuple((int(i), float(w)) for i, w in external_edges)
    n = c.n
    M = coupling_matrix(c, _external_vector(c, ext))
    if dt is None:
        A = closed_loop_matrix(c, gains, external_edges=ext)
        n1 = A.shape[0] // max(n, 1)
        b = np.zeros(n1)
        b[1] = 1.0
    else:
        lp = _loop(gains, dt)
        n1 = lp.n1
        H = np.zeros((2, n1))
        H[0, 0] = H[1, 1] = 1.0
        A = np.kron(np.eye(n), lp.F) - np.kron(np.eye(n) - M, lp.G @ H)
        b = np.zeros(n1)
        b[0], b[1] = 0.5 * dt * dt, dt
    B = np.kron(np.eye(n), b[:, None])
    C = np.zeros((n, n * n1))
    C[:, np.arange(n) * n1] = M
    return A, B, C


def _tustin(Ad: np.ndarray, Bd: np.ndarray, Cd: np.ndarray, dt: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The bilinear image s = (2 / dt) (z - 1) / (z + 1) of a discrete system with the same
    H-infinity norm; None when its feed-through (the discrete response at z = -1) is not
    zero, which ``hinf_norm`` cannot take."""
    alpha = 2.0 / dt
    n = Ad.shape[0]
    X = np.linalg.inv(Ad + np.eye(n))
    D = -Cd @ X @ Bd
    scale = float(np.abs(Cd).max() * np.abs(X @ Bd).max()) or 1.0
    if np.abs(D).max() > 1e-9 * scale:
        return None
    k = math.sqrt(2.0 * alpha)
    return alpha * X @ (Ad - np.eye(n)), k * X @ Bd, k * Cd @ X


def _mode_gain(gains: ControllerGains, dt: float | None, lam: complex) -> float:
    """H-infinity norm of lam p from a on p'' of one mode (plant gain lam)."""
    if dt is None:
        L = loop_matrix(gains, lam)
        b = np.zeros((L.shape[0], 1))
        b[1, 0] = 1.0
    else:
        lp = _loop(gains, dt)
        H = np.zeros((2, lp.n1))
        H[0, 0] = H[1, 1] = 1.0
        L = lp.F - (1.0 - lam) * (lp.G @ H)
        b = np.zeros((lp.n1, 1))
        b[0, 0], b[1, 0] = 0.5 * dt * dt, dt
    n1 = L.shape[0]
    Cl = np.zeros((1, n1), dtype=complex)
    Cl[0, 0] = lam
    if np.iscomplexobj(L) and np.any(L.imag != 0):
        # real form of the complex system: its norm is max(|g|, |conj g|) = |g|
        A = np.block([[L.real, -L.imag], [L.imag, L.real]])
        B = np.vstack([b, np.zeros_like(b)])
        C = np.block([[Cl.real, -Cl.imag], [Cl.imag, Cl.real]])
    else:
        A, B, C = np.real(L), b, np.real(Cl)
    if dt is not None:
        tus = _tustin(A, B, C, dt)
        if tus is None:
            raise ValueError("the sampled disturbance loop has a feed-through")
        A, B, C = tus
    return hinf_norm(A, B, C, rtol=1e-8)[0]


def _controller_tf(gains: ControllerGains, dt: float | None, x: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The loop's scalar transfers at the points x (s = j w, or z = exp(j theta)): the
    plant's position per unit command P and the command per unit error K_p, per unit error
    rate K_v (with its own command fed back, as the IAS sees it)."""
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    nc = Ac.shape[0]
    if dt is None:
        Ak, Bk = Ac, Bc
        P = 1.0 / (x * x)
        Pv = 1.0 / x
    else:
        lp = _loop(gains, dt)
        Ak, Bk = lp.Ad, lp.Bd
        P = 0.5 * dt * dt * (x + 1.0) / ((x - 1.0) ** 2)
        Pv = dt / (x - 1.0)
    R = np.linalg.solve(x[:, None, None] * np.eye(nc) - Ak,
                        np.broadcast_to(Bk, (len(x),) + Bk.shape))
    CR = np.einsum("j,kjm->km", Cc[0], R)               # (K, 3)
    den = 1.0 - CR[:, 2]
    Kp = (Dc[0, 0] + CR[:, 0]) / den
    Kv = (Dc[0, 1] + CR[:, 1]) / den
    return P, Kp * P + Kv * Pv, Kp


def _sweep_gain(gains: ControllerGains, dt: float | None, M: np.ndarray, lams: np.ndarray
                ) -> float:
    """sup sigma_max(P M (I - L M)^-1) over the imaginary axis (dt None) or the unit
    circle, on a grid holding every closed-loop pole's frequency, refined at the peaks.
    P: position per unit command, L: the loop's return per vehicle (``_controller_tf``)."""
    n = M.shape[0]
    if dt is None:
        from executor.control.stability import loop_matrices

        ev = np.concatenate([np.linalg.eigvals(loop_matrices(gains, part)).reshape(-1)
                             for part in (lams[lams.imag == 0].real, lams[lams.imag != 0])
                             if part.size])
    else:
        lp = _loop(gains, dt)
        H = np.zeros((2, lp.n1))
        H[0, 0] = H[1, 1] = 1.0
        ev = np.concatenate([np.log(np.linalg.eigvals(lp.F - (1.0 - lam) * (lp.G @ H))) / dt
                             for lam in lams])
    # lightly damped poles: a cluster of points across each resonance
    res = ev[(np.abs(ev.imag) > 1e-5) & (np.abs(ev.imag) < 1e4)
             & (np.abs(ev.real) < 0.5 * np.abs(ev.imag))]
    res = np.unique(np.round(res, 9))
    near = (np.abs(res.imag)[:, None]
            + np.abs(res.real)[:, None] * np.linspace(-3.0, 3.0, 15)[None, :]).reshape(-1)
    w = np.unique(np.concatenate([np.logspace(-4, 3, 351), near]))
    w = w[w > 0]
    if dt is not None:
        w = np.r_[w[w * dt < np.pi], np.pi / dt]
    eye = np.eye(n)

    def sig(ws: np.ndarray) -> np.ndarray:
        x = 1j * ws if dt is None else np.exp(1j * ws * dt)
        P, L, _K = _controller_tf(gains, dt, x)
        G = P[:, None, None] * (M[None] @ np.linalg.inv(eye[None] - L[:, None, None] * M[None]))
        GG = np.conj(np.swapaxes(G, 1, 2)) @ G
        return np.sqrt(np.maximum(np.linalg.eigvalsh(GG)[:, -1], 0.0))

    vals = sig(w)
    # the local maxima within 10 % of the largest (at most three), each zoomed in on by a
    # factor 4 per round
    top = float(np.max(vals))
    peaks = [k for k in np.argsort(vals)[::-1][:64]
             if vals[k] >= 0.9 * top and vals[k] >= vals[max(k - 1, 0)]
             and vals[k] >= vals[min(k + 1, len(w) - 1)]]
    brackets: list[tuple[float, float]] = []
    for k in peaks:
        if len(brackets) == 3:
            break
        if any(lo <= w[k] <= hi for lo, hi in brackets):
            continue
        brackets.append((float(w[max(k - 1, 0)]), float(w[min(k + 1, len(w) - 1)])))
    best = top
    for _ in range(12):
        if not brackets:
            break
        pts = np.concatenate([np.geomspace(lo, hi, 9) for lo, hi in brackets])
        v = sig(pts).reshape(len(brackets), 9)
        best = max(best, float(v.max()))
        pts = pts.reshape(len(brackets), 9)
        j = np.argmax(v, axis=1)
        brackets = [(float(pts[b, max(jb - 1, 0)]), float(pts[b, min(jb + 1, 8)]))
                    for b, jb in enumerate(j)]
    return best


def _canonical(M: np.ndarray) -> bytes:
    """Bytes of P M P^T for a permutation P chosen from M's weighted graph alone (colour
    refinement on the entries, ties by row): equal bytes mean permutation-similar
    matrices, whose disturbance gains are equal (P is unitary)."""
    n = M.shape[0]
    color = np.unique(np.diag(M), return_inverse=True)[1].astype(np.int64)
    rows, cols = np.nonzero(M - np.diag(np.diag(M)))
    vals = M[rows, cols]
    for _ in range(n):
        sig = []
        for i in range(n):
            out = sorted((float(v), int(color[j])) for v, j in zip(vals[rows == i], cols[rows == i]))
            inn = sorted((float(v), int(color[j])) for v, j in zip(vals[cols == i], rows[cols == i]))
            sig.append((int(color[i]), tuple(out), tuple(inn)))
        uniq = sorted(set(sig))
        new = np.array([uniq.index(x) for x in sig], dtype=np.int64)
        if len(uniq) == len(np.unique(color)):
            color = new
            break
        color = new
    order = np.lexsort((np.arange(n), color))
    return np.ascontiguousarray(M[np.ix_(order, order)]).tobytes()


#: disturbance gains per (controller, dt, canonical M); emptied when it holds 4096
_GAINS: dict[tuple, float] = {}


def disturbance_gain(c: Coupling, gains: ControllerGains, dt: float | None = None, *,
                     external_edges: Iterable[tuple[int, float]] = (),
                     method: str = "auto") -> float:
    """H-infinity norm from acceleration disturbances to formation errors (module docstring).

    Parameters
    ----------
    c : Coupling, the formation.
    gains : ControllerGains, the controller of every vehicle.
    dt : float [s] or None (default): the control period of the sampled loop the runtime
        runs (disturbance held over each period, errors at the control steps); None: the
        continuous loop.
    external_edges : (vehicle row, weight > 0) pairs, reaction edges to UOs (default none).
    method : "auto" (default): per mode when M is normal, else the full state space
        (``linear.hinf_norm``) up to ``FULL_STATES_MAX`` states, else the frequency
        response; "modes" (M must be normal), "full" or "sweep" force one.

    Returns
    -------
    float [m per m/s^2]: the worst-case ratio of the formation error's L2 norm to the
    disturbance's (both N-vectors, one axis; the axes are identical and decoupled); inf
    when the loop is not stable (continuous: an eigenvalue with real part >= -STABLE_TOL;
    sampled: a spectral radius >= 1 - RADIUS_TOL).

    Raises
    ------
    ValueError : an unknown ``method``, or "modes" with a non-normal M.
    """
    from executor.control.stability import (
        STABLE_TOL,
        _external_vector,
        coupling_eigenvalues,
        slowest_eigenvalue,
    )

    if method not in ("auto", "modes", "full", "sweep"):
        raise ValueError(f"method must be auto, modes, full or sweep, got {method!r}")
    ext = tuple((int(i), float(w)) for i, w in external_edges)
    if c.n == 0:
        return 0.0
    lams = coupling_eigenvalues(c, ext)
    lams = np.unique(np.round(lams.real, 12) + 1j * np.round(np.abs(lams.imag), 12))
    if dt is None:
        if not slowest_eigenvalue(c, gains, external_edges=ext).real < -STABLE_TOL:
            return float("inf")
    else:
        if not all(_stable(_radius(gains, dt, 1.0 - lam, 0, 1, 0.0)) for lam in lams):
            return float("inf")
    M = coupling_matrix(c, _external_vector(c, ext))
    key = None
    if method == "auto":
        key = (_key(gains, -1.0 if dt is None else dt), M.shape[0], _canonical(M))
        hit = _GAINS.get(key)
        if hit is not None:
            return hit
    normal = bool(np.allclose(M @ M.T, M.T @ M, rtol=0.0, atol=1e-12))
    if method == "modes" and not normal:
        raise ValueError("per-mode gains need a normal coupling matrix")
    if method == "modes" or (method == "auto" and normal):
        out = max(_mode_gain(gains, dt, complex(lam) if lam.imag else float(lam.real))
                  for lam in lams)
    elif method == "full" or (method == "auto" and c.n * (gains.nk + 5) <= FULL_STATES_MAX):
        A, B, C = disturbance_system(c, gains, dt, external_edges=ext)
        tus = (A, B, C) if dt is None else _tustin(A, B, C, dt)
        out = (_sweep_gain(gains, dt, M, lams) if tus is None
               else hinf_norm(*tus, rtol=1e-8)[0])
    else:
        out = _sweep_gain(gains, dt, M, lams)
    if key is not None:
        if len(_GAINS) >= 4096:
            _GAINS.clear()
        _GAINS[key] = out
    return out
