"""EDA formation controller (Yang et al. 2017, Sec. IV-A): IAS model, H-infinity eq. (7), PI.

Pure numpy over (N, dim) arrays, discretised once by exact ZOH; it must not import
pybullet, ompl or control, nor know anything about topology (see executor/formation.py).

Reading implemented (the paper is silent; SPEC Sec. 2 offers it and tests/controller checks
it): per vehicle and per axis the IAS state is x = [p, p', th, th'] where p is the vehicle's
local formation error e = p_i - p_i^d, and th is a controller-internal state integrated from
th'' = k1 th + k2 u + k3 w with w = -e.  The command is
u = Ck xk + Dk x + Kp (th + Ki * integral(th)),  xk' = Ak xk + Bk x.
So each axis carries 7 controller states ``xc = [th, th', xk (nk), z]`` with z' = th.

Large errors (a 3 m step asks for ~57 m/s^2) are handled by a reference governor: the
controller regulates e_c = e - r, where the governor offset r (per vehicle, vector) absorbs
whatever part of the error lies outside the linear range and is then brought back to zero
along a smooth, acceleration-limited path whose acceleration is fed forward. When r = 0
and the error is within range, the loop is exactly the linear loop certified by
executor/stability.py. Anti-windup: whatever the limits clip from the command is charged to
the governor's offset (r moves with the acceleration really applied), so the IAS states —
open-loop unstable, k1 > 0 — always see their own command and e - r evolves exactly as the
linear loop assumes; without a governor the clipped command drives the IAS states instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm

__all__ = [
    "ControllerGains",
    "PAPER_GAINS",
    "gains_for",
    "ias_matrices",
    "controller_state_space",
    "loop_matrix",
    "discretize_zoh",
    "GovernorParams",
    "FleetController",
    "sampled_loop_matrix",
    "command_peaks",
]


def _ro(a: Any) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ControllerGains:
    """The linear controller, identical on every axis of every vehicle.

    Ak : (nk, nk), Bk : (nk, 4), Ck : (1, nk), Dk : (1, 4) float arrays — eq. (7) shapes
    (nk = 4 for the paper; a reduced synthesised controller may have another order).
    k1, k2, k3 : IAS parameters of eq. (3)-(6).  kp, ki : PI compensator Kp (1 + Ki / s).
    name, gamma : label and H-infinity bound (nan when unknown), for reports only.
    """

    Ak: np.ndarray
    Bk: np.ndarray
    Ck: np.ndarray
    Dk: np.ndarray
    k1: float = 24.5
    k2: float = -2.5
    k3: float = 8.3
    kp: float = 10.0
    ki: float = 15.0
    name: str = field(default="paper", compare=False)
    gamma: float = field(default=float("nan"), compare=False)

    def __post_init__(self) -> None:
        for key in ("Ak", "Bk", "Ck", "Dk"):
            object.__setattr__(self, key, _ro(getattr(self, key)))
        nk = self.Ak.shape[0]
        if (self.Ak.shape != (nk, nk) or self.Bk.shape != (nk, 4)
                or self.Ck.shape != (1, nk) or self.Dk.shape != (1, 4)):
            raise ValueError(
                f"controller shapes must be Ak (nk,nk), Bk (nk,4), Ck (1,nk), Dk (1,4); got "
                f"{self.Ak.shape} {self.Bk.shape} {self.Ck.shape} {self.Dk.shape}")

    @property
    def nk(self) -> int:
        """Order of the H-infinity controller."""
        return int(self.Ak.shape[0])


PAPER_GAINS = ControllerGains(
    # Yang et al. 2017, eq. (7)
    Ak=[[-4.8716, -0.0372, -0.0311, 0.0],
        [0.0634, -4.8907, -0.0142, 0.0],
        [-0.3507, 1.1765, -4.7396, 0.0001],
        [-0.0020, 0.0055, 0.0013, -5.0000]],
    Bk=[[9.4332, 8.2024, 29.9302, 6.0602],
        [4.0572, 4.6614, 15.2525, 3.0928],
        [-55.6087, -35.5943, -95.5597, -19.3688],
        [-0.2921, -0.1942, -0.5328, -0.1080]],
    Ck=[[0.1730, -0.1674, -0.0484, 0.0]],
    Dk=[[19.1812, 16.6582, 70.1396, 14.1985]],
    k1=24.5, k2=-2.5, k3=8.3, kp=10.0, ki=15.0, name="paper", gamma=float("nan"),
)


def gains_for(mission: Any) -> ControllerGains:
    """Controller for ``mission.controller``: 'paper' -> PAPER_GAINS, 'synthesized' ->
    executor.synthesis (imported lazily; it imports python-control)."""
    kind = getattr(mission, "controller", "paper") or "paper"
    if kind == "paper":
        return PAPER_GAINS
    if kind == "synthesized":
        from executor.synthesis import synthesized_gains

        return synthesized_gains()
    from formca.errors import InputError

    raise InputError(str(getattr(mission, "source", "mission")), "controller",
                     f"must be 'paper' or 'synthesized', got {kind!r}")


def ias_matrices(g: ControllerGains = PAPER_GAINS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IAS of eq. (4): returns A (4, 4), B1 (4, 1) (input w), B2 (4, 1) (input u)."""
    A = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, g.k1, 0]], dtype=float)
    B1 = np.array([[0], [0], [0], [g.k3]], dtype=float)
    B2 = np.array([[0], [1], [0], [g.k2]], dtype=float)
    return A, B1, B2


def controller_state_space(g: ControllerGains = PAPER_GAINS
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous controller per axis, states xc = [th, th', xk (nk), z], inputs [e, e', u].

    Returns Ac (nc, nc), Bc (nc, 3), Cc (1, nc), Dc (1, 2) with nc = nk + 3, such that
    xc' = Ac xc + Bc [e, e', u]  and  u_fb = Cc xc + Dc [e, e'].
    ``u`` is the feedback command actually applied (anti-windup input); w = -e.
    """
    nk = g.nk
    nc = nk + 3
    Ac = np.zeros((nc, nc))
    Bc = np.zeros((nc, 3))
    Ac[0, 1] = 1.0
    Ac[1, 0] = g.k1
    Bc[1, 0] = -g.k3          # k3 * w with w = -e
    Bc[1, 2] = g.k2
    # xk' = Ak xk + Bk [e, e', th, th']
    Ac[2:2 + nk, 2:2 + nk] = g.Ak
    Ac[2:2 + nk, 0:2] = g.Bk[:, 2:4]
    Bc[2:2 + nk, 0:2] = g.Bk[:, 0:2]
    Ac[nc - 1, 0] = 1.0       # z' = th
    Cc = np.zeros((1, nc))
    Cc[0, 0] = g.Dk[0, 2] + g.kp
    Cc[0, 1] = g.Dk[0, 3]
    Cc[0, 2:2 + nk] = g.Ck[0]
    Cc[0, nc - 1] = g.kp * g.ki
    Dc = g.Dk[:, 0:2].copy()
    return Ac, Bc, Cc, Dc


def loop_matrix(g: ControllerGains = PAPER_GAINS, lam: complex = 1.0) -> np.ndarray:
    """Continuous closed loop of one axis, states [p, p', xc]: (nk + 5, nk + 5).

    The controller reads e = lam * p (lam = 1: a single vehicle regulating its own error;
    lam = an eigenvalue of the coupling matrix: one mode of a coupled formation).
    Complex lam gives a complex matrix.
    """
    Ac, Bc, Cc, Dc = controller_state_space(g)
    nc = Ac.shape[0]
    dtype = complex if np.iscomplexobj(lam) and np.imag(lam) != 0 else float
    lam = lam if dtype is complex else float(np.real(lam))
    n = nc + 2
    M = np.zeros((n, n), dtype=dtype)
    # u = Cc xc + Dc [lam p, lam p']
    U = np.zeros(n, dtype=dtype)
    U[0] = Dc[0, 0] * lam
    U[1] = Dc[0, 1] * lam
    U[2:] = Cc[0]
    M[0, 1] = 1.0
    M[1, :] = U
    M[2:, 2:] = Ac
    M[2:, 0] += Bc[:, 0] * lam
    M[2:, 1] += Bc[:, 1] * lam
    M[2:, :] += np.outer(Bc[:, 2], U)
    return M


def discretize_zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: x+ = Ad x + Bd u with u held over dt [s]."""
    n, m = B.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = A
    blk[:n, n:] = B
    E = expm(blk * dt)
    return E[:n, :n].copy(), E[:n, n:].copy()


def sampled_loop_matrix(g: ControllerGains, dt: float, lam: float = 1.0) -> np.ndarray:
    """Single-axis loop as FleetController runs it at period dt [s]: exact ZOH plant
    e'' = lam u and the ZOH-discretised controller. States [e, e', xc]; (nc+2, nc+2)."""
    Ac, Bc, Cc, Dc = controller_state_space(g)
    Ad, Bd = discretize_zoh(Ac, Bc, dt)
    n = Ac.shape[0] + 2
    K = np.concatenate([lam * Dc[0], Cc[0]])
    Phi = np.zeros((n, n))
    Phi[0, 0], Phi[0, 1], Phi[1, 1] = 1.0, dt, 1.0
    Phi[0] += 0.5 * dt * dt * K
    Phi[1] += dt * K
    Phi[2:, 2:] = Ad
    Phi[2:, 0] += lam * Bd[:, 0]
    Phi[2:, 1] += lam * Bd[:, 1]
    Phi[2:] += np.outer(Bd[:, 2], K)
    return Phi


def command_peaks(g: ControllerGains, dt: float, horizon_s: float = 10.0) -> tuple[float, float]:
    """Peak |u| of the sampled linear loop per unit initial error [m/s^2 per m] and per
    unit initial error rate [m/s^2 per m/s] (sets the governor's linear range)."""
    Phi = sampled_loop_matrix(g, dt)
    Ac, Bc, Cc, Dc = controller_state_space(g)
    K = np.concatenate([Dc[0], Cc[0]])
    X = np.zeros((Phi.shape[0], 2))
    X[0, 0] = X[1, 1] = 1.0
    peak = np.zeros(2)
    for _ in range(int(np.ceil(horizon_s / dt))):
        peak = np.maximum(peak, np.abs(K @ X))
        X = Phi @ X
    return float(peak[0]), float(peak[1])


@dataclass(frozen=True)
class GovernorParams:
    """Reference governor (our addition; the paper is silent on actuator limits).

    lin_frac : fraction of max_accel the feedback may ask for from the error alone; sets
        the linear range |e_c| <= lin_frac a_max / peak_p, |e_c'| <= lin_frac a_max / peak_v
        (peak_p, peak_v: ``command_peaks``, 19.2 and 16.7 for the paper's controller).
    accel_frac : fraction of max_accel the governor's own path may use [-].
    wn : natural frequency of the governor's path back to zero [rad/s] (critically damped).
    speed_frac : cap on the governor's rate |r'| as a fraction of max_speed [-].
    """

    lin_frac: float = 0.25
    accel_frac: float = 0.5
    wn: float = 1.2
    speed_frac: float = 0.5


class FleetController:
    """The controller of every vehicle and axis, one array step per control period.

    Parameters
    ----------
    n : number of vehicles N.
    dim : number of axes (2 or 3).
    dt : control period [s]; the controller is discretised once, here.
    gains : linear controller (PAPER_GAINS or a synthesised one).
    max_accel, max_speed : float or (N,) float array [m/s^2], [m/s].
    governor : GovernorParams, or None to disable the reference governor (plain
        saturation + anti-windup only).
    """

    def __init__(self, n: int, dim: int = 2, dt: float = 1 / 60,
                 gains: ControllerGains = PAPER_GAINS,
                 max_accel: float | np.ndarray = 3.0, max_speed: float | np.ndarray = 4.0,
                 governor: GovernorParams | None = GovernorParams()) -> None:
        if n < 0 or dim < 1 or not dt > 0:
            raise ValueError(f"need n >= 0, dim >= 1, dt > 0; got {n}, {dim}, {dt}")
        self.n, self.dim, self.dt, self.gains = int(n), int(dim), float(dt), gains
        Ac, Bc, Cc, Dc = controller_state_space(gains)
        Ad, Bd = discretize_zoh(Ac, Bc, self.dt)
        self.nc = nc = Ac.shape[0]
        # row-vector forms so that X (N dim, nc) @ AdT is one matmul
        self._AdT = Ad.T.copy()
        self._BdT = Bd.T.copy()                       # (3, nc): inputs [e, e', u]
        self._cc = Cc[0].copy()
        self._dp, self._dv = float(Dc[0, 0]), float(Dc[0, 1])
        # fused product: rows [X, e_c, e_c'] (nc + 2) -> columns [X+ (nc), u_fb, unused]
        # where X+ assumes the applied feedback equals u_fb (unsaturated); a saturated step
        # adds (u_applied - u) Bd[:, 2] afterwards, which is the same exact-ZOH update.
        bu = Bd[:, 2]
        M = np.zeros((nc + 2, nc + 2))
        M[:nc, :nc] = Ad.T + np.outer(Cc[0], bu)
        M[nc, :nc] = Bd[:, 0] + self._dp * bu
        M[nc + 1, :nc] = Bd[:, 1] + self._dv * bu
        M[:nc, nc] = Cc[0]
        M[nc, nc], M[nc + 1, nc] = self._dp, self._dv
        self._M = M
        self._bu = bu.copy()
        self.max_accel = np.broadcast_to(np.asarray(max_accel, float), (self.n,)).copy()
        self.max_speed = np.broadcast_to(np.asarray(max_speed, float), (self.n,)).copy()
        if np.any(self.max_accel <= 0) or np.any(self.max_speed <= 0):
            raise ValueError("max_accel and max_speed must be > 0")
        self._sat_tol = 1e-9 * (1.0 + self.max_accel)
        self.governor = governor
        if governor is not None:
            peak_p, peak_v = command_peaks(gains, self.dt)
            self._e_lin = governor.lin_frac * self.max_accel / max(peak_p, 1e-9)
            self._v_lin = governor.lin_frac * self.max_accel / max(peak_v, 1e-9)
            self._a_gov = governor.accel_frac * self.max_accel
            self._v_gov = governor.speed_frac * self.max_speed
            self._w2 = -governor.wn ** 2
            self._2w = -2.0 * governor.wn
        rows = self.n * self.dim
        # two (N dim, nc + 2) buffers [X | e_c | e_c'], swapped every step
        self._Z = [np.zeros((rows, nc + 2)), np.zeros((rows, nc + 2))]
        self._Xv = [z[:, :nc].reshape(self.n, self.dim, nc) for z in self._Z]
        self._Ev = [z[:, nc].reshape(self.n, self.dim) for z in self._Z]
        self._EDv = [z[:, nc + 1].reshape(self.n, self.dim) for z in self._Z]
        self._cur = 0
        self.r = np.zeros((self.n, self.dim))
        self.rd = np.zeros((self.n, self.dim))
        self._r_zero = True                           # r = r' = 0 everywhere
        self._nosat = np.zeros(self.n, dtype=bool)
        self.saturated = self._nosat
        # squared limits for the fast-path test, (2, N): [error, error rate], [accel, speed]
        # a row is within its limit when |x|^2 / limit^2 <= 1; rows [0 .. N) are the first
        # quantity (error | accel), rows [N .. 2N) the second (error rate | speed)
        if governor is not None:
            self._inv_lin2 = 1.0 / np.concatenate([self._e_lin ** 2, self._v_lin ** 2])
        self._inv_lim2 = 1.0 / np.concatenate([self.max_accel ** 2, self.max_speed ** 2])
        self._ones = np.ones(self.dim)
        self._w = np.zeros((2, self.n, self.dim))
        # fast path: rows [e (N), e' (N), u (N), v + u dt (N)] in one test
        self._w4 = np.zeros((4, self.n, self.dim))
        self._inv4_nogov = np.concatenate([np.zeros(2 * self.n), self._inv_lim2])
        self._inv4 = (np.concatenate([self._inv_lin2, self._inv_lim2]) if governor is not None
                      else self._inv4_nogov)
        self._small = self.n <= 32
        if governor is not None:
            # governed test rows: [a_gov (N), u (N), v + u dt (N), r' + a_gov dt (N)]
            self._inv4_gov = 1.0 / np.concatenate([self._a_gov ** 2, self.max_accel ** 2,
                                                   self.max_speed ** 2, self._v_gov ** 2])
            self._g2 = np.zeros((2, self.n, self.dim))
            self._w2buf = np.zeros((2, self.n, self.dim))

    @property
    def n_saturated(self) -> int:
        """Number of vehicle rows whose command was clipped at the last step."""
        return 0 if self.saturated is self._nosat else int(self.saturated.sum())

    @property
    def X(self) -> np.ndarray:
        """(N, dim, nc) float array: controller states [th, th', xk, z] per vehicle and axis."""
        return self._Xv[self._cur]

    @X.setter
    def X(self, value: np.ndarray) -> None:
        self._Xv[self._cur][...] = value

    def reset(self, index: int | np.ndarray | None = None) -> None:
        """Zero the internal states of vehicle rows ``index`` (all when None)."""
        sel = slice(None) if index is None else index
        self._Xv[self._cur][sel] = 0.0
        self.r[sel] = 0.0
        self.rd[sel] = 0.0
        self._r_zero = not (self.r.any() or self.rd.any())
        self.saturated = self.saturated.copy()
        self.saturated[sel] = False

    @staticmethod
    def _clip_norm(x: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """Scale rows of x (N, dim) so that |x_i| <= limit_i (limit > 0)."""
        if x.shape[1] == 2:
            nrm = np.hypot(x[:, 0], x[:, 1])
        else:
            nrm = np.sqrt(np.einsum("ij,ij->i", x, x))
        np.maximum(nrm, limit, out=nrm)
        np.divide(limit, nrm, out=nrm)
        return x * nrm[:, None]

    def step(self, e: np.ndarray, e_dot: np.ndarray, v: np.ndarray,
             a_ff: np.ndarray | None = None, active: np.ndarray | None = None) -> np.ndarray:
        """One control step for the whole fleet.

        Parameters
        ----------
        e, e_dot : (N, dim) float arrays [m], [m/s] — formation error and its rate.
        v : (N, dim) float array [m/s] — vehicle velocity.
        a_ff : (N, dim) float array [m/s^2] or None — feed-forward acceleration of the
            desired position, added to the feedback command before saturation.
        active : (N,) bool array or None — inactive rows return 0 and keep their states.

        Returns
        -------
        (N, dim) float array [m/s^2], the applied acceleration: |u_i| <= max_accel_i and
        |v_i + u_i dt| <= max_speed_i. Internal states are updated with it (anti-windup).
        """
        nd = np.ndarray
        if type(e) is not nd or e.dtype != float:
            e = np.asarray(e, float)
        if type(e_dot) is not nd or e_dot.dtype != float:
            e_dot = np.asarray(e_dot, float)
        if type(v) is not nd or v.dtype != float:
            v = np.asarray(v, float)
        if active is not None:
            active = np.asarray(active, bool)
            if active.all():
                active = None
        gov = self.governor is not None
        if active is None and (not gov or self._r_zero):
            # fast path: r = r' = 0 and (e, e') inside the linear range -> the governor is
            # the identity; no clipping -> u_applied = u. One test checks both after the
            # product (its result lands in the other buffer, so a miss costs nothing).
            cur = self._cur
            nxt = 1 - cur
            self._Ev[cur][...] = e
            self._EDv[cur][...] = e_dot
            np.dot(self._Z[cur], self._M, out=self._Z[nxt])
            u = self._Ev[nxt] + a_ff if a_ff is not None else self._Ev[nxt].copy()
            w = self._w4
            w[0] = e
            w[1] = e_dot
            w[2] = u
            np.multiply(u, self.dt, out=w[3])
            w[3] += v
            w *= w
            s = w.reshape(-1, self.dim) @ self._ones
            s *= self._inv4 if gov else self._inv4_nogov
            if (max(s.tolist()) if self._small else float(s.max())) <= 1.0:
                self._cur = nxt
                self.saturated = self._nosat
                return u
        if active is None and gov:
            u = self._step_governed(e, e_dot, v, a_ff)
            if u is not None:
                return u
        return self._step_general(e, e_dot, v, a_ff, active)

    def _step_governed(self, e: np.ndarray, e_dot: np.ndarray, v: np.ndarray,
                       a_ff: np.ndarray | None) -> np.ndarray | None:
        """:meth:`step` with a moving governor offset when no norm clip would act: every
        clip of :meth:`_step_general` is replaced by the test |x_i| <= limit_i (a clip that
        does not act is the identity). Returns None, with no state changed, when a test
        fails (then :meth:`_step_general` runs)."""
        dim = self.dim
        ones = self._ones
        pick = max if self._small else np.max
        G = self._g2
        np.subtract(e, self.r, out=G[0])
        np.subtract(e_dot, self.rd, out=G[1])
        w = self._w2buf
        np.multiply(G, G, out=w)
        s = w.reshape(-1, dim) @ ones
        s *= self._inv_lin2
        if pick(s.tolist() if self._small else s) > 1.0:
            return None
        ec, ecd = G[0], G[1]
        r = e - ec
        rd = e_dot - ecd
        a_gov = self._w2 * r
        a_gov += self._2w * rd
        dt = self.dt
        cur = self._cur
        nxt = 1 - cur
        self._Ev[cur][...] = ec
        self._EDv[cur][...] = ecd
        np.dot(self._Z[cur], self._M, out=self._Z[nxt])
        u = self._Ev[nxt] + a_gov
        if a_ff is not None:
            u += a_ff
        rdn = a_gov * dt
        rdn += rd
        w4 = self._w4
        w4[0] = a_gov
        w4[1] = u
        np.multiply(u, dt, out=w4[2])
        w4[2] += v
        w4[3] = rdn
        w4 *= w4
        s = w4.reshape(-1, dim) @ ones
        s *= self._inv4_gov
        if pick(s.tolist() if self._small else s) > 1.0:
            return None
        rn = r + rd * dt + (0.5 * dt * dt) * a_gov
        self._cur = nxt
        self.r, self.rd = rn, rdn
        self._r_zero = not (rn.any() or rdn.any())
        self.saturated = self._nosat
        return u

    def _step_general(self, e: np.ndarray, e_dot: np.ndarray, v: np.ndarray,
                      a_ff: np.ndarray | None, active: np.ndarray | None) -> np.ndarray:
        """:meth:`step` with the governor, saturation and inactive rows (no shortcut)."""
        clip = self._clip_norm
        gov = self.governor is not None
        if gov:
            # 1. project (e - r, e' - r') into the linear range by moving the offset r
            ec = clip(e - self.r, self._e_lin)
            ecd = clip(e_dot - self.rd, self._v_lin)
            r = e - ec
            rd = e_dot - ecd
            # 2. the offset's own path back to zero: saturated critically damped PD
            a_gov = clip(self._w2 * r + self._2w * rd, self._a_gov)
        else:
            ec, ecd = e, e_dot
        cur = self._cur
        nxt = 1 - cur
        X = self._Xv[cur]
        self._Ev[cur][...] = ec
        self._EDv[cur][...] = ecd
        Zn = self._Z[nxt]
        np.dot(self._Z[cur], self._M, out=Zn)
        u_fb = self._Ev[nxt].copy()
        u = u_fb + a_gov if gov else u_fb
        if a_ff is not None:
            u = u + a_ff
        w = self._w
        w[0] = u
        np.multiply(u, self.dt, out=w[1])
        w[1] += v
        w *= w
        s = w.reshape(-1, self.dim) @ self._ones
        s *= self._inv_lim2
        if float(s.max()) <= 1.0:
            u_app = u                                 # within both limits: no clipping
        else:
            u_app = clip(u, self.max_accel)
            v_next = clip(v + u_app * self.dt, self.max_speed)
            u_app = clip((v_next - v) / self.dt, self.max_accel)
        # anti-windup: with the governor, the clipped part (u_app - u) goes to the offset r;
        # without it, to the IAS: X+ = Ad X + Bd [e_c, e_c', u_fb] + Bd[:, 2] (u_app - u)
        if u_app is u:
            sat = self._nosat
        else:
            delta = u_app - u
            sat = np.abs(delta).max(axis=-1) > self._sat_tol
            if gov:
                # the governor's offset absorbs the saturation: r moves with what was really
                # applied, so the IAS keeps its own command and e - r evolves exactly as the
                # linear loop assumes (the IAS is open-loop unstable: never starve it)
                a_gov = a_gov + delta
            else:
                Zn[:, :self.nc] += delta.reshape(-1, 1) * self._bu
        if gov:
            # the offset moves along its path (exact for constant a_gov)
            dt = self.dt
            rn = r + rd * dt + (0.5 * dt * dt) * a_gov
            rdn = clip(rd + a_gov * dt, self._v_gov)
        if active is None:
            self._cur = nxt
            if gov:
                self.r, self.rd = rn, rdn
                self._r_zero = not (rn.any() or rdn.any())
            self.saturated = sat
            return u_app
        act = active
        Xn = self._Xv[nxt]
        Xn[~act] = X[~act]
        self._cur = nxt
        if gov:
            self.r = np.where(act[:, None], rn, self.r)
            self.rd = np.where(act[:, None], rdn, self.rd)
            self._r_zero = not (self.r.any() or self.rd.any())
        self.saturated = sat & act
        return np.where(act[:, None], u_app, 0.0)
