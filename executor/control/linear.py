"""The linear systems of the EDA controller (Yang et al. 2017, Sec. IV-A): the IAS model,
the H-infinity output-feedback controller of eq. (7) with the PI compensator, their closed
loops (continuous and sampled), exact zero-order-hold discretisation and the H-infinity norm.

Pure numpy / scipy over small matrices; nothing here knows about vehicles, topologies or
time steps of a run. The controller, the certificates and the re-synthesis all build on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm

__all__ = ["ControllerGains", "PAPER_GAINS", "ias_matrices", "controller_state_space",
           "loop_matrix", "discretize_zoh", "sampled_loop_matrix", "command_peaks",
           "paper_hinf_loop", "hinf_norm"]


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
    Ak=np.array([[-4.8716, -0.0372, -0.0311, 0.0],
                 [0.0634, -4.8907, -0.0142, 0.0],
                 [-0.3507, 1.1765, -4.7396, 0.0001],
                 [-0.0020, 0.0055, 0.0013, -5.0000]]),
    Bk=np.array([[9.4332, 8.2024, 29.9302, 6.0602],
                 [4.0572, 4.6614, 15.2525, 3.0928],
                 [-55.6087, -35.5943, -95.5597, -19.3688],
                 [-0.2921, -0.1942, -0.5328, -0.1080]]),
    Ck=np.array([[0.1730, -0.1674, -0.0484, 0.0]]),
    Dk=np.array([[19.1812, 16.6582, 70.1396, 14.1985]]),
    k1=24.5, k2=-2.5, k3=8.3, kp=10.0, ki=15.0, name="paper", gamma=float("nan"),
)


def ias_matrices(g: ControllerGains = PAPER_GAINS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IAS of eq. (4): x' = A x + B1 w + B2 u with x = [p, p', th, th'].

    Parameters
    ----------
    g : ControllerGains, source of the IAS parameters k1, k2, k3 (default PAPER_GAINS).

    Returns
    -------
    A : (4, 4) float array, the IAS state matrix.
    B1 : (4, 1) float array, the input column of w.
    B2 : (4, 1) float array, the input column of u.
    """
    A = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, g.k1, 0]], dtype=float)
    B1 = np.array([[0], [0], [0], [g.k3]], dtype=float)
    B2 = np.array([[0], [1], [0], [g.k2]], dtype=float)
    return A, B1, B2


def controller_state_space(g: ControllerGains = PAPER_GAINS
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Continuous controller per axis, states xc = [th, th', xk (nk), z], inputs [e, e', u].

    xc' = Ac xc + Bc [e, e', u]  and  u_fb = Cc xc + Dc [e, e'], with nc = nk + 3.
    ``u`` is the feedback command actually applied (anti-windup input); w = -e.

    Parameters
    ----------
    g : ControllerGains, the linear controller (default PAPER_GAINS).

    Returns
    -------
    Ac : (nc, nc) float array, the controller state matrix.
    Bc : (nc, 3) float array, the input columns of e [m], e' [m/s] and u [m/s^2].
    Cc : (1, nc) float array, the command row of the states.
    Dc : (1, 2) float array, the feed-through of [e, e'].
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
    """Continuous closed loop of one axis, states [p, p', xc].

    Parameters
    ----------
    g : ControllerGains, the linear controller (default PAPER_GAINS).
    lam : complex, plant gain: the controller reads e = lam * p (default 1.0: a single vehicle
        regulating its own error; lam = an eigenvalue of the coupling matrix: one mode of a
        coupled formation).

    Returns
    -------
    (nk + 5, nk + 5) float array, the state matrix (its eigenvalues in [1/s]); complex when
    lam has a nonzero imaginary part.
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
    """Exact zero-order-hold discretisation: x+ = Ad x + Bd u with u held over dt.

    Parameters
    ----------
    A : (n, n) float array, continuous state matrix of x' = A x + B u.
    B : (n, m) float array, continuous input matrix.
    dt : float [s], the hold period.

    Returns
    -------
    Ad : (n, n) float array, expm(A dt).
    Bd : (n, m) float array, the integral of expm(A s) B over s in [0, dt].
    """
    n, m = B.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = A
    blk[:n, n:] = B
    E = expm(blk * dt)
    return E[:n, :n].copy(), E[:n, n:].copy()


def sampled_loop_matrix(g: ControllerGains, dt: float, lam: float = 1.0) -> np.ndarray:
    """Single-axis loop as FleetController runs it at period dt: exact ZOH plant
    e'' = lam u and the ZOH-discretised controller. States [e, e', xc].

    Parameters
    ----------
    g : ControllerGains, the linear controller.
    dt : float [s], the control period.
    lam : float, plant gain (default 1.0: a single vehicle; an eigenvalue of the coupling
        matrix: one mode of a coupled formation).

    Returns
    -------
    (nc + 2, nc + 2) float array, the one-step transition matrix (nc = nk + 3).
    """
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
    """Peak |u| of the sampled linear loop per unit initial error and per unit initial
    error rate (sets the governor's linear range).

    Parameters
    ----------
    g : ControllerGains, the linear controller.
    dt : float [s], the control period.
    horizon_s : float [s], how long the single-vehicle loop is stepped (default 10.0).

    Returns
    -------
    peak_p : float [m/s^2 per m], peak |u| after a unit initial error (zero controller states).
    peak_v : float [m/s^2 per m/s], peak |u| after a unit initial error rate.
    """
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


def paper_hinf_loop(gains: ControllerGains) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IAS + H-infinity controller, y = x, no PI; states [x (4), xk (nk)].

    This is the loop the paper's eq. (7) was synthesised for; its w -> x norm is 2.82.

    Parameters
    ----------
    gains : ControllerGains, the IAS parameters and the controller Ak, Bk, Ck, Dk.

    Returns
    -------
    A : (4 + nk, 4 + nk) float array, the closed-loop state matrix.
    B_w : (4 + nk, 1) float array, the input column of w.
    C_x : (4, 4 + nk) float array, the output rows of x = [p, p', th, th'].
    """

    A, B1, B2 = ias_matrices(gains)
    nk = gains.nk
    Acl = np.block([[A + B2 @ gains.Dk, B2 @ gains.Ck], [gains.Bk, gains.Ak]])
    Bw = np.vstack([B1, np.zeros((nk, 1))])
    Cx = np.hstack([np.eye(4), np.zeros((4, nk))])
    return Acl, Bw, Cx


def hinf_norm(A: np.ndarray, B: np.ndarray, C: np.ndarray, *, rtol: float = 1e-9
              ) -> tuple[float, float]:
    """H-infinity norm of C (sI - A)^-1 B (A Hurwitz) and the peak frequency.

    Frequency sweep for a lower bound, then Hamiltonian bisection (gamma > norm iff
    [[A, B B^T / gamma^2], [-C^T C, -A^T]] has no imaginary-axis eigenvalue).

    Parameters
    ----------
    A : (n, n) float array, the state matrix.
    B : (n, m) float array, the input matrix.
    C : (q, n) float array, the output matrix.
    rtol : float, relative tolerance of the bisection on the norm (default 1e-9).

    Returns
    -------
    norm : float, the H-infinity norm (inf when A is not Hurwitz).
    w_peak : float [rad/s], the frequency of the peak (nan when A is not Hurwitz).
    """
    A = np.asarray(A, float)
    n = A.shape[0]
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return float("inf"), float("nan")
    ws = np.logspace(-3, 4, 1401)
    I = np.eye(n)
    sig = np.array([np.linalg.svd(C @ np.linalg.solve(1j * w * I - A, B), compute_uv=False)[0]
                    for w in ws])
    k = int(np.argmax(sig))
    lo = float(sig[k])
    w_peak = float(ws[k])
    hi = 2.0 * lo + 1.0
    BB, CC = B @ B.T, C.T @ C

    def has_imag(g: float) -> np.ndarray:
        H = np.block([[A, BB / (g * g)], [-CC, -A.T]])
        ev = np.linalg.eigvals(H)
        return ev[np.abs(ev.real) < 1e-8 * max(1.0, np.abs(ev).max())]

    while has_imag(hi).size:
        hi *= 2.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        imag = has_imag(mid)
        if imag.size:
            lo = mid
            w_peak = float(np.abs(imag.imag).min())
        else:
            hi = mid
    return 0.5 * (lo + hi), w_peak
