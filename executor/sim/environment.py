"""The water and the air around the vehicles: currents, wind and gusts (docs/design.md
"The disturbed world").

Each vehicle's state in the simulator is its ground motion (p, v). Its actuators act
through the water: the velocity relative to the water v_r = v - v_c(p, t) obeys

    v_r' = u + F_wind / m - k v_r,     i.e.     v' = u + F_wind / m - k (v - v_c) + dv_c/dt

with u the commanded acceleration, k = ``water_drag_per_s`` and m = ``mass_kg``. So a
current is a pure drift for an undragged vehicle (k = 0: it moves with the water) and a
force k v_c for a dragged one. The disturbance acceleration (everything but u) is computed
at the control rate from the step's true states and held over the physics sub-steps (a
zero-order hold at 60 Hz; dv_c/dt is the water's velocity change along the vehicle's path
over the control period). Both simulators receive u plus this acceleration, so they apply
the same disturbance. Nothing of it reaches the controller, which only sees the motion it
causes. Waves are not modelled.

Random parts (the current's Gauss-Markov variation, the gusts) are drawn once per run from
their own seeded streams, on the control grid, so that a run is reproducible and the other
random streams (sensor noise, the channel) are unchanged by them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

__all__ = ["EnvironmentModel", "field_code", "gauss_markov", "current_kernel",
           "environment_step"]

#: numba codes of the current field kinds (formats.environment.FIELD_KINDS, 0 = none).
_FIELD_CODES = {"canal_jet": 1, "shear": 2, "vortex": 3, "grid": 4}
#: Seed-stream tags of the environment's random parts (mixed with the mission seed).
_VARIATION_STREAM = 0xC0
_GUST_STREAM = 0x61


def field_code(fld: Any) -> tuple[int, np.ndarray, tuple[np.ndarray, ...]]:
    """The kernel form of a current field.

    Parameters
    ----------
    fld : formats.environment.CurrentField or None.

    Returns
    -------
    code : int, 0 (none), 1 canal jet, 2 shear, 3 vortex, 4 grid.
    par : (6,) float array, [cx, cy, cos(direction), sin(direction), a, b] with (a, b) =
        (peak, width) for the jet, (rate, 0) for the shear, (peak, core) for the vortex.
    grid : (x (nx,), y (ny,), vx (ny, nx), vy (ny, nx)) float arrays (1-element dummies
        when not a grid).
    """
    dummy: tuple[np.ndarray, ...] = (np.zeros(1), np.zeros(1), np.zeros((1, 1)),
                                     np.zeros((1, 1)))
    if fld is None:
        return 0, np.zeros(6), dummy
    th = math.radians(fld.direction_deg)
    a, b = {"canal_jet": (fld.peak_mps, fld.width_m), "shear": (fld.rate_per_s, 0.0),
            "vortex": (fld.peak_mps, fld.core_m), "grid": (0.0, 0.0)}[fld.kind]
    par = np.array([fld.center[0], fld.center[1], math.cos(th), math.sin(th), a, b], float)
    grid: tuple[np.ndarray, ...] = dummy
    if fld.kind == "grid":
        grid = tuple(np.ascontiguousarray(g, float) for g in (fld.x, fld.y, fld.vx, fld.vy))
    return _FIELD_CODES[fld.kind], par, grid


@njit(cache=True)
def _bracket(g, x):
    """Index i and weight w with x ~ (1 - w) g[i] + w g[i + 1], held at the ends."""
    n = g.shape[0]
    if x <= g[0]:
        return 0, 0.0
    if x >= g[n - 1]:
        return n - 2, 1.0
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if g[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo, (x - g[lo]) / (g[lo + 1] - g[lo])


@njit(cache=True)
def current_kernel(px, py, code, par, gx, gy, gvx, gvy):
    """The field's water velocity at one point (without the uniform part and the variation).

    Parameters
    ----------
    px, py : float [m], the point.
    code, par, gx, gy, gvx, gvy : the field (:func:`field_code`).

    Returns
    -------
    (vx, vy) : floats [m/s].
    """
    if code == 0:
        return 0.0, 0.0
    if code == 4:
        i, wx = _bracket(gx, px)
        j, wy = _bracket(gy, py)
        a = (1.0 - wx) * (1.0 - wy)
        b = wx * (1.0 - wy)
        c = (1.0 - wx) * wy
        d = wx * wy
        vx = a * gvx[j, i] + b * gvx[j, i + 1] + c * gvx[j + 1, i] + d * gvx[j + 1, i + 1]
        vy = a * gvy[j, i] + b * gvy[j, i + 1] + c * gvy[j + 1, i] + d * gvy[j + 1, i + 1]
        return vx, vy
    dx = px - par[0]
    dy = py - par[1]
    if code == 3:
        r = math.hypot(dx, dy)
        if r < 1e-12:
            return 0.0, 0.0
        vt = par[4] * r / par[5] if r < par[5] else par[4] * par[5] / r
        return -vt * dy / r, vt * dx / r
    cs, sn = par[2], par[3]
    lat = -sn * dx + cs * dy                 # lateral offset, left of the direction positive
    if code == 1:
        s = par[4] * math.exp(-(lat / par[5]) ** 2)
    else:
        s = par[4] * lat
    return s * cs, s * sn


@njit(cache=True)
def environment_step(k, A, n, u0, code, par, gx, gy, gvx, gvy, var, wind, drag, dt, vc, dist):
    """The water velocity at every vehicle and the disturbance acceleration of control step
    k (module docstring): vc[i] = v_c(p_i, t_k), dist[i] = wind[k, i] - drag[i] (v_i -
    vc[i]) + (v_c(p_i + v_i dt, t_k+1) - vc[i]) / dt.

    Parameters
    ----------
    k : int, the control step.
    A : (>= n, 6) float array, true states [x, y, z, vx, vy, vz] [m], [m/s].
    n : int, the number of vehicles.
    u0 : (2,) float array [m/s], the uniform current.
    code, par, gx, gy, gvx, gvy : the field (:func:`field_code`).
    var : (K + 1, 2) float array [m/s], the current's variation on the control grid.
    wind : (K, n, 2) float array [m/s^2], wind and gust force per unit mass.
    drag : (n,) float array [1/s], each vehicle's water drag.
    dt : float [s], the control period.
    vc : (n, 2) float array [m/s], output: the water velocity at each vehicle.
    dist : (n, 2) float array [m/s^2], output: the disturbance acceleration.
    """
    k1 = k + 1 if k + 1 < var.shape[0] else k
    for i in range(n):
        px, py, vx, vy = A[i, 0], A[i, 1], A[i, 3], A[i, 4]
        fx, fy = current_kernel(px, py, code, par, gx, gy, gvx, gvy)
        cx = u0[0] + fx + var[k, 0]
        cy = u0[1] + fy + var[k, 1]
        nx, ny = current_kernel(px + vx * dt, py + vy * dt, code, par, gx, gy, gvx, gvy)
        nx += u0[0] + var[k1, 0]
        ny += u0[1] + var[k1, 1]
        vc[i, 0] = cx
        vc[i, 1] = cy
        dist[i, 0] = wind[k, i, 0] - drag[i] * (vx - cx) + (nx - cx) / dt
        dist[i, 1] = wind[k, i, 1] - drag[i] * (vy - cy) + (ny - cy) / dt


def gauss_markov(rng: np.random.Generator, steps: int, shape: tuple, sigma: float, tau: float,
                 dt: float) -> np.ndarray:
    """A stationary first-order Gauss-Markov process sampled every ``dt``: x_{k+1} = a x_k +
    sigma sqrt(1 - a^2) w_k, a = exp(-dt / tau), x_0 ~ N(0, sigma^2).

    Parameters
    ----------
    rng : numpy Generator (its stream is used up by this call).
    steps : int, samples.
    shape : tuple, the shape of one sample (independent components).
    sigma : float, the stationary standard deviation.
    tau : float [s], the correlation time.
    dt : float [s], the sample period.

    Returns
    -------
    (steps, *shape) float array.
    """
    from scipy.signal import lfilter

    w = rng.standard_normal((steps, *shape))
    if sigma <= 0.0 or steps == 0:
        return np.zeros((steps, *shape))
    a = math.exp(-dt / tau)
    b = math.sqrt(1.0 - a * a)
    w[1:] *= b
    x = lfilter([1.0], [1.0, -a], w, axis=0)
    return sigma * x


class EnvironmentModel:
    """The mission's current and wind on the control grid, and the per-step disturbance.

    Parameters
    ----------
    env : formats.environment.Environment.
    vehicles : the mission's VehicleSpecs (``water_drag_per_s``, ``mass_kg``).
    dt : float [s], the control period.
    steps : int, control steps of the run.
    seed : int, the run's seed (mixed with the streams' tags).
    """

    def __init__(self, env, vehicles, dt: float, steps: int, seed: int) -> None:
        n = len(vehicles)
        self.n, self.dt = n, float(dt)
        cur, wind = env.current, env.wind
        self.u0 = np.array(cur.velocity if cur is not None else (0.0, 0.0), float)
        self.code, self.par, self.grid = field_code(cur.field if cur is not None else None)
        var_rng = np.random.default_rng([int(seed), _VARIATION_STREAM])
        sig = cur.sigma_mps if cur is not None else 0.0
        tau = cur.tau_s if cur is not None else 1.0
        self.var = np.ascontiguousarray(gauss_markov(var_rng, steps + 1, (2,), sig, tau, dt))
        mass = np.array([v.mass_kg for v in vehicles], float)
        self.drag = np.array([v.water_drag_per_s for v in vehicles], float)
        force = np.zeros((steps, n, 2))
        if wind is not None:
            gust_rng = np.random.default_rng([int(seed), _GUST_STREAM])
            force += np.asarray(wind.force_n, float)
            force += gauss_markov(gust_rng, steps, (n, 2), wind.gust_sigma_n, wind.gust_tau_s, dt)
        self.wind = np.ascontiguousarray(force / mass[None, :, None])
        self.vc = np.zeros((n, 2))
        self.dist = np.zeros((n, 2))

    def current_at(self, p: np.ndarray, k: int) -> np.ndarray:
        """The water velocity at points ``p`` at control step ``k``.

        Parameters
        ----------
        p : (P, 2) float array [m].
        k : int, control step (clipped to the grid).

        Returns
        -------
        (P, 2) float array [m/s].
        """
        p = np.asarray(p, float).reshape(-1, 2)
        k = min(max(int(k), 0), len(self.var) - 1)
        out = np.empty_like(p)
        for a in range(len(p)):
            out[a] = current_kernel(p[a, 0], p[a, 1], self.code, self.par, *self.grid)
        return out + self.u0 + self.var[k]

    def step(self, k: int, A: np.ndarray) -> None:
        """The water velocity at the vehicles and their disturbance at control step ``k``
        into :attr:`vc` and :attr:`dist` (:func:`environment_step`).

        Parameters
        ----------
        k : int, the control step (< ``steps``).
        A : (>= N, 6) float array, the true states.
        """
        gx, gy, gvx, gvy = self.grid
        environment_step(k, A, self.n, self.u0, self.code, self.par, gx, gy, gvx, gvy,
                         self.var, self.wind, self.drag, self.dt, self.vc, self.dist)

    def drift(self, p0: np.ndarray, v: np.ndarray, k0: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of a body carried by the water from control step ``k0``
        on, on top of its own velocity ``v`` (explicit Euler on the control grid).

        Parameters
        ----------
        p0 : (2,) float array [m], the position at step ``k0``.
        v : (K, 2) float array [m/s], the body's own velocity at every control step.
        k0 : int, the first step.

        Returns
        -------
        p, vg : (K, 2) float arrays [m], [m/s], position and ground velocity (rows before
        ``k0``: p0 and v).
        """
        K = len(v)
        p = np.repeat(np.asarray(p0, float)[None, :], K, axis=0)
        vg = np.array(v, float)
        x = np.asarray(p0, float).copy()
        for k in range(k0, K):
            c = self.current_at(x[None, :], k)[0]
            p[k] = x
            vg[k] = v[k] + c
            x = x + vg[k] * self.dt
        return p, vg
