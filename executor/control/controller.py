"""EDA formation controller (Yang et al. 2017, Sec. IV-A): IAS model, H-infinity eq. (7), PI.

Numpy over (N, dim) arrays, discretised once by exact ZOH; the per-step law is one compiled
call (executor/control/kernels.py ``controller_step``, looping over vehicles). It must not import
pybullet, ompl or control, nor know anything about topology (see executor/control/coupling.py).

Reading implemented (the paper is silent; tests/controller checks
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
executor/control/stability.py. Anti-windup: whatever the limits clip from the command is charged to
the governor's offset (r moves with the acceleration really applied), so the IAS states —
open-loop unstable, k1 > 0 — always see their own command and e - r evolves exactly as the
linear loop assumes; without a governor the clipped command drives the IAS states instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from executor.control.linear import (
    PAPER_GAINS,
    ControllerGains,
    command_peaks,
    controller_state_space,
    discretize_zoh,
)

__all__ = ["GovernorParams", "FleetController", "controller_arrays", "gains_for"]


def gains_for(mission: Any) -> ControllerGains:
    """Controller for ``mission.controller``: 'paper' -> PAPER_GAINS, 'synthesized' ->
    executor.control.synthesis (imported lazily; it imports python-control).

    Parameters
    ----------
    mission : object with ``controller`` ('paper' when absent or empty, or 'synthesized')
        and ``source`` (named in the error), e.g. formats.mission.Mission.

    Returns
    -------
    ControllerGains: PAPER_GAINS, or ``synthesized_gains()``.

    Raises
    ------
    InputError : any other controller name.
    """
    kind = getattr(mission, "controller", "paper") or "paper"
    if kind == "paper":
        return PAPER_GAINS
    if kind == "synthesized":
        from executor.control.synthesis import synthesized_gains

        return synthesized_gains()
    from formats.errors import InputError

    raise InputError(str(getattr(mission, "source", "mission")), "controller",
                     f"must be 'paper' or 'synthesized', got {kind!r}")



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


def controller_arrays(gains: ControllerGains, dt: float, max_accel: np.ndarray,
                      max_speed: np.ndarray, governor: GovernorParams | None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The constant arrays of the compiled controller step (the layout of
    executor/control/kernels.py ``controller_step``), for N vehicles.

    Pure numpy and scipy (no numba): :class:`FleetController` and the planner's model of the
    closed loop (planner/closed_loop.py) build their arrays here.

    Parameters
    ----------
    gains : linear controller (PAPER_GAINS or a synthesised one).
    dt : control period [s]; the controller is discretised by exact ZOH with it.
    max_accel, max_speed : (N,) float arrays [m/s^2], [m/s], > 0.
    governor : GovernorParams, or None (no reference governor).

    Returns
    -------
    M : (nc + 2, nc + 1) float array; the row [X, e_c, e_c'] times M gives [X+ (nc), u_fb],
        X+ assuming the applied feedback equals u_fb (a saturated step adds
        (u_applied - u) bu afterwards: the same exact-ZOH update).
    bu : (nc,) float array, Bd[:, 2] (the discrete input column of the command).
    lim : (N, 8) float array [e_lin, v_lin, a_gov, v_gov, max_accel, max_speed, saturation
        tolerance, 0].
    par : (4,) float array [dt, -wn^2, -2 wn, 1 if governor else 0].
    """
    max_accel = np.asarray(max_accel, float).reshape(-1)
    max_speed = np.asarray(max_speed, float).reshape(-1)
    if max_accel.shape != max_speed.shape:
        raise ValueError(f"max_accel {max_accel.shape} and max_speed {max_speed.shape} differ")
    dt = float(dt)
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    Ad, Bd = discretize_zoh(Ac, Bc, dt)
    nc = Ac.shape[0]
    dp, dv = float(Dc[0, 0]), float(Dc[0, 1])
    bu = Bd[:, 2]
    M = np.zeros((nc + 2, nc + 1))
    M[:nc, :nc] = Ad.T + np.outer(Cc[0], bu)
    M[nc, :nc] = Bd[:, 0] + dp * bu
    M[nc + 1, :nc] = Bd[:, 1] + dv * bu
    M[:nc, nc] = Cc[0]
    M[nc, nc], M[nc + 1, nc] = dp, dv
    lim = np.zeros((len(max_accel), 8))
    lim[:, 4] = max_accel
    lim[:, 5] = max_speed
    lim[:, 6] = 1e-9 * (1.0 + max_accel)   # a clip smaller than this is rounding
    par = np.array([dt, 0.0, 0.0, 0.0])
    if governor is not None:
        peak_p, peak_v = command_peaks(gains, dt)
        lim[:, 0] = governor.lin_frac * max_accel / max(peak_p, 1e-9)
        lim[:, 1] = governor.lin_frac * max_accel / max(peak_v, 1e-9)
        lim[:, 2] = governor.accel_frac * max_accel
        lim[:, 3] = governor.speed_frac * max_speed
        par[1:] = (-governor.wn ** 2, -2.0 * governor.wn, 1.0)
    return M, bu.copy(), lim, par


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
        self.max_accel = np.broadcast_to(np.asarray(max_accel, float), (self.n,)).copy()
        self.max_speed = np.broadcast_to(np.asarray(max_speed, float), (self.n,)).copy()
        if np.any(self.max_accel <= 0) or np.any(self.max_speed <= 0):
            raise ValueError("max_accel and max_speed must be > 0")
        self.governor = governor
        self._Mk, self._bu, self._lim, self._par = controller_arrays(
            gains, self.dt, self.max_accel, self.max_speed, governor)
        self.nc = nc = self._bu.shape[0]
        self._X = np.zeros((self.n, self.dim, nc))
        self.r = np.zeros((self.n, self.dim))
        self.rd = np.zeros((self.n, self.dim))
        self.saturated = np.zeros(self.n, dtype=bool)
        self._nsat = 0
        self._zero = np.zeros((self.n, self.dim))
        self._all = np.ones(self.n, dtype=bool)
        from executor.control.kernels import controller_step  # numba: with the first controller
        from executor.packing import preload

        self._kernel = controller_step
        z = self._zero
        preload(self._kernel, z, z, z, z, self._all, *self.kernel_state(), z)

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
        """Zero the internal states of vehicle rows ``index`` (all when None): controller
        states X, governor offset r and its rate rd, saturation flags.

        Parameters
        ----------
        index : int, int array of rows or (N,) bool array, or None for every row (default).
        """
        sel = slice(None) if index is None else index
        self._X[sel] = 0.0
        self.r[sel] = 0.0
        self.rd[sel] = 0.0
        self.saturated[sel] = False
        self._nsat = int(self.saturated.sum())

    def kernel_state(self) -> tuple:
        """The arrays executor/control/kernels.py's ``controller_step`` works on, after (e, ed, v,
        aff, active) (updated in place).

        Returns
        -------
        X : (N, dim, nc) float array, controller states.
        r, rd : (N, dim) float arrays [m], [m/s], governor offset and its rate.
        saturated : (N,) bool array, rows whose command the last step clipped.
        M, bu, lim, par : the constant arrays of :func:`controller_arrays`.
        """
        return (self._X, self.r, self.rd, self.saturated, self._Mk, self._bu, self._lim, self._par)

    def bind_kernel_state(self, arrays) -> None:
        """Use ``arrays`` as this controller's state for every later step.

        Parameters
        ----------
        arrays : iterable of the 8 arrays, copies of :meth:`kernel_state` (same order, shapes,
            dtypes and values, C-contiguous: e.g. views into executor.packing.pack's buffers).

        Raises
        ------
        ValueError : the arrays do not match :meth:`kernel_state` (executor.packing.check_replacement).
        """
        from executor.packing import check_replacement

        arrays = tuple(arrays)
        check_replacement(self.kernel_state(), arrays)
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
        """One control step for the whole fleet: one compiled call
        (executor/control/kernels.py ``controller_step``).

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
