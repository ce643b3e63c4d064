"""`controller: synthesized`: re-synthesise the H-infinity controller with python-control.

Imports `control`/`slycot` (1.3 s) and is itself imported only on this path; it must not be
imported by the executor's hot path, and it never changes PAPER_GAINS.

Generalised plant (our choice): the IAS of eq. (4) with the PI compensator
and the structural coupling w = -e already closed, states [p, p', th, th', z], so that
the synthesised K stabilises exactly the loop executor.control.stability certifies:

    p''  = u_K + Kp (th + Ki z)           th'' = k1 th - k3 p + k2 (u_K + Kp (th + Ki z)) + k3 d
    z'   = th                             y    = [p, p', th, th'] + delta n
    exogenous [d, eps * process noise on all 5 states, delta * measurement noise]
    performance z_perf = [sqrt(q) * state, rho * u_K]

Plain B1 (only d) is rejected by hinfsyn ("not full row rank"): hence eps and delta. The
optimal central controller is stiff (poles near -1e8..-1e10), so we report hinfsyn's
optimal gamma but use the central controller at gamma = GAMMA_FACTOR * gamma_opt
(slycot sb10ad, no iteration), then residualise (DC-matched singular perturbation) any pole
faster than FAST_POLE_DT / dt, and verify the 60 Hz sampled loop before accepting it.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from executor.control.linear import PAPER_GAINS, ControllerGains, loop_matrix, sampled_loop_matrix
from formats.errors import FormcaError

__all__ = ["SynthesisWeights", "SynthesisError", "generalized_plant", "synthesize",
           "synthesized_gains", "residualize", "sampled_loop_radius", "describe",
           "cache_dir"]

CACHE_VERSION = 1
#: poles faster than FAST_POLE_DT / dt [rad/s] are residualised
FAST_POLE_DT = 10.0


class SynthesisError(FormcaError):
    """hinfsyn failed or its controller is not usable at the control rate (exit code 1)."""


@dataclass(frozen=True)
class SynthesisWeights:
    """Weights of the generalised plant (docs/design.md, "Synthesis").

    q : weights on [p, p', th, th', z] in the performance output [-].
    rho : weight on the H-infinity command u_K.
    eps : process-noise gain on every state.  delta : measurement-noise gain.
    gamma_factor : central controller computed at gamma_factor * gamma_opt.
    """

    q: tuple[float, float, float, float, float] = (100.0, 1.0, 0.1, 0.1, 1.0)
    rho: float = 0.3
    eps: float = 0.3
    delta: float = 0.3
    gamma_factor: float = 1.1


def generalized_plant(base: ControllerGains = PAPER_GAINS,
                      w: SynthesisWeights = SynthesisWeights()
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The generalised plant of the module doc, states [p, p', th, th', z].

    Parameters
    ----------
    base : ControllerGains, source of k1, k2, k3, kp, ki (default PAPER_GAINS).
    w : SynthesisWeights, the weights (default SynthesisWeights()).

    Returns
    -------
    A : (5, 5) float array, the state matrix.
    B : (5, 11) float array, inputs [d, 5 process noises, 4 measurement noises, u_K].
    C : (10, 5) float array, outputs [sqrt(q) * state (5), rho * u_K, y (4)].
    D : (10, 11) float array, the feed-through.
    """
    k1, k2, k3, kp, ki = base.k1, base.k2, base.k3, base.kp, base.ki
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    A[1, 2], A[1, 4] = kp, kp * ki
    A[2, 3] = 1.0
    A[3, 0], A[3, 2], A[3, 4] = -k3, k1 + k2 * kp, k2 * kp * ki
    A[4, 2] = 1.0
    Bu = np.array([[0.0], [1.0], [0.0], [k2], [0.0]])
    Bd = np.array([[0.0], [0.0], [0.0], [k3], [0.0]])
    Bw = np.hstack([Bd, w.eps * np.eye(5), np.zeros((5, 4))])
    nw = Bw.shape[1]
    Cz = np.vstack([np.diag(np.sqrt(np.asarray(w.q, float))), np.zeros((1, 5))])
    Dzw = np.zeros((6, nw))
    Dzu = np.zeros((6, 1))
    Dzu[5, 0] = w.rho
    Cy = np.hstack([np.eye(4), np.zeros((4, 1))])
    Dyw = np.hstack([np.zeros((4, 6)), w.delta * np.eye(4)])
    B = np.hstack([Bw, Bu])
    C = np.vstack([Cz, Cy])
    D = np.block([[Dzw, Dzu], [Dyw, np.zeros((4, 1))]])
    return A, B, C, D


def residualize(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, cut: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Remove the modes with |lambda| > cut by DC-matched singular perturbation.

    Real Schur form with the slow modes first, Sylvester decoupling of the fast block,
    then D_r = D - C_f A_f^-1 B_f.

    Parameters
    ----------
    A, B, C, D : (n, n), (n, m), (q, n), (q, m) float arrays, the state-space system.
    cut : float [rad/s], modes with |lambda| above it are removed.

    Returns
    -------
    (A_r, B_r, C_r, D_r) : (r, r), (r, m), (q, r), (q, m) float arrays, r the number of
        modes with |lambda| <= cut; the inputs unchanged if no mode is faster than ``cut``.
    """
    from scipy.linalg import schur, solve_sylvester

    if A.shape[0] == 0 or np.max(np.abs(np.linalg.eigvals(A))) <= cut:
        return A, B, C, D
    T, U, n1 = schur(A, output="real", sort=lambda re, im=0.0: abs(complex(re, im)) <= cut)
    T11, T12, T22 = T[:n1, :n1], T[:n1, n1:], T[n1:, n1:]
    X = solve_sylvester(T11, -T22, -T12)
    Bt, Ct = U.T @ B, C @ U
    B1 = Bt[:n1] + X @ Bt[n1:]
    B2 = Bt[n1:]
    C1 = Ct[:, :n1]
    C2 = Ct[:, n1:] - C1 @ X
    return T11, B1, C1, D - C2 @ np.linalg.solve(T22, B2)


def sampled_loop_radius(g: ControllerGains, dt: float, lam: float = 1.0) -> float:
    """Spectral radius of the single-vehicle loop sampled at dt (ZOH plant and
    controller, as FleetController runs it); < 1 means stable at the control rate.

    Parameters
    ----------
    g : ControllerGains, the linear controller.
    dt : float [s], the control period.
    lam : float, plant gain (default 1.0: a single vehicle; see ``sampled_loop_matrix``).

    Returns
    -------
    float, the spectral radius.
    """
    return float(np.max(np.abs(np.linalg.eigvals(sampled_loop_matrix(g, dt, lam)))))


def cache_dir() -> Path:
    """The directory of the synthesis cache.

    Returns
    -------
    Path: $FORMCA_CACHE_DIR, else $XDG_CACHE_HOME/formca, else ~/.cache/formca.
    """
    if os.environ.get("FORMCA_CACHE_DIR"):
        return Path(os.environ["FORMCA_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "formca"


def _key(base: ControllerGains, w: SynthesisWeights, dt: float) -> str:
    payload = json.dumps({"v": CACHE_VERSION, "k": [base.k1, base.k2, base.k3, base.kp, base.ki],
                          "q": list(w.q), "rho": w.rho, "eps": w.eps, "delta": w.delta,
                          "gf": w.gamma_factor, "dt": dt, "cut": FAST_POLE_DT}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:20]


def _compute(base: ControllerGains, w: SynthesisWeights, dt: float) -> dict:
    import control  # heavy: only on this path
    from slycot import sb10ad

    A, B, C, D = generalized_plant(base, w)
    P = control.ss(A, B, C, D)
    try:
        K_opt, _cl, gamma_opt, _rc = control.hinfsyn(P, 4, 1)
    except Exception as exc:  # slycot raises its own error types
        raise SynthesisError(f"hinfsyn failed: {str(exc).strip().splitlines()[-1]}") from None
    raw_fastest = float(np.max(np.abs(np.linalg.eigvals(np.asarray(K_opt.A))))) \
        if np.asarray(K_opt.A).size else 0.0
    gamma = w.gamma_factor * float(gamma_opt)
    try:
        out = sb10ad(A.shape[0], B.shape[1], C.shape[0], 1, 4, gamma, A, B, C, D, job=4)
    except Exception as exc:
        raise SynthesisError(f"central controller at gamma {gamma:.3g} failed: "
                             f"{str(exc).strip().splitlines()[-1]}") from None
    Ak, Bk, Ck, Dk = (np.asarray(x, float) for x in out[1:5])
    order_raw = Ak.shape[0]
    Ak, Bk, Ck, Dk = residualize(Ak, Bk, Ck, Dk, FAST_POLE_DT / dt)
    return {"Ak": Ak, "Bk": Bk, "Ck": Ck, "Dk": Dk, "gamma": gamma,
            "gamma_opt": float(gamma_opt), "raw_fastest": raw_fastest,
            "order_raw": order_raw}


def synthesize(base: ControllerGains = PAPER_GAINS, weights: SynthesisWeights = SynthesisWeights(),
               dt: float = 1 / 60, use_cache: bool = True) -> ControllerGains:
    """Synthesise (or load from the cache) a controller for the IAS + PI; verify it.

    Parameters
    ----------
    base : ControllerGains, its k1..ki define the plant (default PAPER_GAINS).
    weights : SynthesisWeights, the generalised plant's weights (default SynthesisWeights()).
    dt : float [s], the control period: poles faster than FAST_POLE_DT / dt are residualised
        and the sampled loop is verified at it (default 1/60).
    use_cache : bool, read and write cache_dir()/hinf-<key>.npz (default True; an unreadable
        file is recomputed, an unwritable cache only costs time).

    Returns
    -------
    ControllerGains with the base's k1..ki, ``name`` "synthesized" and ``gamma``
    (gamma_factor * the optimal gamma).

    Raises
    ------
    SynthesisError : synthesis fails or the loop is not stable, continuous or sampled at dt.
    """
    path = cache_dir() / f"hinf-{_key(base, weights, dt)}.npz"
    data = None
    if use_cache and path.is_file():
        try:
            with np.load(path) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError):
            data = None
    if data is None:
        data = _compute(base, weights, dt)
        if use_cache:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
                arrays: dict[str, Any] = {k: np.asarray(v) for k, v in data.items()}
                np.savez(tmp, **arrays)
                tmp.replace(path)
            except OSError:
                pass  # a read-only cache only costs time
    g = ControllerGains(Ak=data["Ak"], Bk=data["Bk"], Ck=data["Ck"], Dk=data["Dk"],
                        k1=base.k1, k2=base.k2, k3=base.k3, kp=base.kp, ki=base.ki,
                        name="synthesized", gamma=float(data["gamma"]))
    cont = np.linalg.eigvals(loop_matrix(g)).real.max()
    if not cont < 0:
        raise SynthesisError(f"synthesised loop is unstable (max real part {cont:.3g})")
    rad = sampled_loop_radius(g, dt)
    if not rad < 1:
        raise SynthesisError(f"synthesised loop is unstable at dt = {dt:g} s "
                             f"(spectral radius {rad:.4f})")
    return g


def synthesized_gains() -> ControllerGains:
    """The default synthesised controller (cached on disk after the first call).

    Returns
    -------
    ControllerGains: ``synthesize()`` with its defaults (PAPER_GAINS, SynthesisWeights(),
    dt 1/60 s).
    """
    return synthesize()


def describe(g: ControllerGains, dt: float = 1 / 60) -> str:
    """Report gamma and closed-loop poles of ``g`` beside the paper's controller.

    Parameters
    ----------
    g : ControllerGains, the controller to report.
    dt : float [s], control period of the sampled spectral radius column (default 1/60).

    Returns
    -------
    str, a text table (controller, gamma, H-infinity w->x norm of the loop with PI, slowest
    and fastest pole [1/s], radius at 1/dt Hz), one row per controller, and a footnote.
    """
    from executor.control.linear import hinf_norm, paper_hinf_loop

    head = ("controller", "gamma", "H-inf w->x, loop with PI", "slowest pole", "fastest pole",
            f"radius at {1 / dt:.0f} Hz")
    rows = [head]
    for label, gg in (("paper eq. (7)", PAPER_GAINS), (g.name, g)):
        L = loop_matrix(gg)
        ev = np.linalg.eigvals(L)
        Bw = np.zeros((L.shape[0], 1))
        Bw[3, 0] = gg.k3                         # w enters th'' (state 3 = th')
        Cx = np.zeros((4, L.shape[0]))
        Cx[np.arange(4), np.arange(4)] = 1.0     # x = [e, e', th, th']
        hn, wpk = hinf_norm(L, Bw, Cx)
        slow = ev[np.argmax(ev.real)]
        if gg is PAPER_GAINS:
            gam = f"{hinf_norm(*paper_hinf_loop(gg))[0]:.2f}*"
        else:
            gam = f"{gg.gamma:.3g}"
        rows.append((label, gam, f"{hn:.2f} at {wpk:.2f} rad/s",
                     f"{slow.real:+.3f} +- {abs(slow.imag):.3f}j", f"{ev.real.min():+.2f}",
                     f"{sampled_loop_radius(gg, dt):.4f}"))
    widths = [max(len(r[k]) for r in rows) for k in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.append("* the paper's gamma is the w->x norm of IAS + eq. (7) without PI (2.82 at "
                 "3.65 rad/s); the synthesised gamma bounds its weighted generalised plant")
    return "\n".join(lines)
