"""EDA formation controller (Yang et al. 2017, Sec. IV-A): IAS model, H-infinity eq. (7), PI.

Numpy over (N, dim) arrays, discretised once by exact ZOH; the per-step law is one compiled
call (executor/kernels.py ``controller_step``, looping over vehicles). It must not import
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
        dp, dv = float(Dc[0, 0]), float(Dc[0, 1])
        # fused product: the row [X, e_c, e_c'] (nc + 2) times M (nc + 2, nc + 1) gives
        # [X+ (nc), u_fb] where X+ assumes the applied feedback equals u_fb (unsaturated);
        # a saturated step adds (u_applied - u) Bd[:, 2] afterwards (the same exact-ZOH update)
        bu = Bd[:, 2]
        M = np.zeros((nc + 2, nc + 1))
        M[:nc, :nc] = Ad.T + np.outer(Cc[0], bu)
        M[nc, :nc] = Bd[:, 0] + dp * bu
        M[nc + 1, :nc] = Bd[:, 1] + dv * bu
        M[:nc, nc] = Cc[0]
        M[nc, nc], M[nc + 1, nc] = dp, dv
        self._Mk = M
        self._bu = bu.copy()
        self.max_accel = np.broadcast_to(np.asarray(max_accel, float), (self.n,)).copy()
        self.max_speed = np.broadcast_to(np.asarray(max_speed, float), (self.n,)).copy()
        if np.any(self.max_accel <= 0) or np.any(self.max_speed <= 0):
            raise ValueError("max_accel and max_speed must be > 0")
        self.governor = governor
        # per-vehicle limits and scalars in the kernel layout (executor/kernels.py):
        # lim (N, 8) [e_lin, v_lin, a_gov, v_gov, max_accel, max_speed, sat tolerance, 0],
        # par (4,) [dt, -wn^2, -2 wn, governor on]
        lim = np.zeros((self.n, 8))
        lim[:, 4] = self.max_accel
        lim[:, 5] = self.max_speed
        lim[:, 6] = 1e-9 * (1.0 + self.max_accel)   # a clip smaller than this is rounding
        par = np.array([self.dt, 0.0, 0.0, 0.0])
        if governor is not None:
            peak_p, peak_v = command_peaks(gains, self.dt)
            lim[:, 0] = governor.lin_frac * self.max_accel / max(peak_p, 1e-9)
            lim[:, 1] = governor.lin_frac * self.max_accel / max(peak_v, 1e-9)
            lim[:, 2] = governor.accel_frac * self.max_accel
            lim[:, 3] = governor.speed_frac * self.max_speed
            par[1:] = (-governor.wn ** 2, -2.0 * governor.wn, 1.0)
        self._lim, self._par = lim, par
        self._X = np.zeros((self.n, self.dim, nc))
        self.r = np.zeros((self.n, self.dim))
        self.rd = np.zeros((self.n, self.dim))
        self.saturated = np.zeros(self.n, dtype=bool)
        self._nsat = 0
        self._zero = np.zeros((self.n, self.dim))
        self._all = np.ones(self.n, dtype=bool)
        from executor import kernels  # numba: imported with the first controller

        self._kernel = kernels.controller_step
        z = self._zero
        kernels.preload(self._kernel, z, z, z, z, self._all, *self.kernel_state(), z)

    @property
    def n_saturated(self) -> int:
        """Number of vehicle rows whose command was clipped at the last step."""
        return self._nsat

    @property
    def X(self) -> np.ndarray:
        """(N, dim, nc) float array: controller states [th, th', xk, z] per vehicle and axis."""
        return self._X

    @X.setter
    def X(self, value: np.ndarray) -> None:
        self._X[...] = value

    def reset(self, index: int | np.ndarray | None = None) -> None:
        """Zero the internal states of vehicle rows ``index`` (all when None)."""
        sel = slice(None) if index is None else index
        self._X[sel] = 0.0
        self.r[sel] = 0.0
        self.rd[sel] = 0.0
        self.saturated[sel] = False
        self._nsat = int(self.saturated.sum())

    def kernel_state(self) -> tuple:
        """The arrays executor/kernels.py's ``controller_step`` works on, after (e, ed, v,
        aff, active): X, r, rd, saturated, M, bu, lim, par (updated in place)."""
        return (self._X, self.r, self.rd, self.saturated, self._Mk, self._bu, self._lim, self._par)

    def bind_kernel_state(self, arrays) -> None:
        """Use ``arrays`` (copies of :meth:`kernel_state`, same order, shapes and dtypes,
        C-contiguous: e.g. views into kernels.pack's buffers) as this controller's state
        from now on."""
        from executor import kernels

        arrays = tuple(arrays)
        kernels.check_replacement(self.kernel_state(), arrays)
        (self._X, self.r, self.rd, self.saturated, self._Mk, self._bu, self._lim,
         self._par) = arrays

    def _arg(self, x: np.ndarray, name: str) -> np.ndarray:
        if type(x) is not np.ndarray or x.dtype != float or not x.flags.c_contiguous:
            x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (self.n, self.dim):
            raise ValueError(f"{name} must be ({self.n}, {self.dim}), got {x.shape}")
        return x

    def step(self, e: np.ndarray, e_dot: np.ndarray, v: np.ndarray,
             a_ff: np.ndarray | None = None, active: np.ndarray | None = None) -> np.ndarray:
        """One control step for the whole fleet (one compiled call, executor/kernels.py).

        Per vehicle: the governor projects (e - r, e' - r') into the linear range by moving
        r, whose own path back to zero is a saturated critically damped PD; the controller
        runs on e_c = e - r; the command u = u_fb + a_gov + a_ff is clipped to
        |u| <= max_accel and |v + u dt| <= max_speed; anti-windup as in the module doc.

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
        e = self._arg(e, "e")
        e_dot = self._arg(e_dot, "e_dot")
        v = self._arg(v, "v")
        a_ff = self._zero if a_ff is None else self._arg(a_ff, "a_ff")
        if active is None:
            active = self._all
        else:
            active = np.ascontiguousarray(active, dtype=bool)
            if active.shape != (self.n,):
                raise ValueError(f"active must be ({self.n},), got {active.shape}")
        u = np.empty((self.n, self.dim))
        self._nsat = self._kernel(e, e_dot, v, a_ff, active, self._X, self.r, self.rd,
                                  self.saturated, self._Mk, self._bu, self._lim, self._par, u)
        return u
