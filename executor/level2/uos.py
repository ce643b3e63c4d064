"""Unidentified objects (UOs) of a mission: vectorised kinematics p(t), v(t), presence.

Pure numpy over ``formats.mission.UOSpec``; must not import PyBullet (the runtime moves the
UO bodies kinematically to these states) nor tell vehicles a UO's velocity (they sense it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from formats.mission import UOSpec

__all__ = ["UOSet"]


@dataclass(frozen=True)
class _Polyline:
    """Waypoint UO ``row``: vertices (K, 2) [m], cumulative arc length (K,) [m], speed [m/s]."""

    row: int
    pts: np.ndarray
    cum: np.ndarray
    speed: float


class UOSet:
    """All UOs of a mission, in mission order (row k <-> ``ids[k]``).

    Kinematics (docs/formats.md): a UO appears at ``t_spawn`` [s]. With ``position`` +
    ``velocity`` it moves at constant velocity from ``position`` (at ``t_spawn``) forever.
    With ``waypoints`` + ``speed`` it starts at the first waypoint at ``t_spawn``, follows
    the polyline at constant ``speed`` and stops at the last waypoint (velocity 0 there on).
    Before ``t_spawn`` a UO is absent; its reported position is its spawn point, velocity 0.

    Parameters
    ----------
    uos : sequence of UOSpec (``mission.uos``).
    """

    def __init__(self, uos: Sequence[UOSpec]) -> None:
        self.specs = tuple(uos)
        m = len(self.specs)
        self.ids: tuple[int, ...] = tuple(int(u.id) for u in self.specs)
        self.radius = np.array([float(u.radius) for u in self.specs], float).reshape(m)
        self.t_spawn = np.array([float(u.t_spawn) for u in self.specs], float).reshape(m)
        self._p0 = np.zeros((m, 2))
        self._v0 = np.zeros((m, 2))
        self._const = np.zeros(m, bool)
        self._lines: list[_Polyline] = []
        for k, u in enumerate(self.specs):
            if u.waypoints:
                pts = np.asarray(u.waypoints, float).reshape(-1, 2)
                seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
                cum = np.r_[0.0, np.cumsum(seg)]
                self._p0[k] = pts[0]
                self._lines.append(_Polyline(k, pts, cum, float(u.speed or 0.0)))
            else:
                self._const[k] = True
                self._p0[k] = np.asarray(u.position if u.position is not None else (0.0, 0.0), float)
                self._v0[k] = np.asarray(u.velocity if u.velocity is not None else (0.0, 0.0), float)

    def __len__(self) -> int:
        return len(self.specs)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Presence, position and velocity of every UO at time ``t``.

        Parameters
        ----------
        t : float [s], simulation time.

        Returns
        -------
        present : (M,) bool array, ``t >= t_spawn``.
        p : (M, 2) float array [m].
        v : (M, 2) float array [m/s] (the truth; vehicles never read it).
        """
        t = float(t)
        m = len(self.specs)
        present = t >= self.t_spawn
        tau = np.maximum(t - self.t_spawn, 0.0)                        # (M,) time since spawn
        p = self._p0 + self._v0 * tau[:, None]
        v = np.where(present[:, None], self._v0, 0.0)
        for ln in self._lines:
            k = ln.row
            s = ln.speed * tau[k]
            total = float(ln.cum[-1])
            if s >= total or total <= 0.0:
                p[k] = ln.pts[-1]
                v[k] = 0.0
                continue
            seg = int(np.searchsorted(ln.cum, s, side="right") - 1)
            seg = min(max(seg, 0), len(ln.pts) - 2)
            d = ln.pts[seg + 1] - ln.pts[seg]
            L = float(ln.cum[seg + 1] - ln.cum[seg])
            u = d / L if L > 0 else np.zeros(2)
            p[k] = ln.pts[seg] + u * (s - ln.cum[seg])
            v[k] = u * ln.speed if present[k] else 0.0
        if m == 0:
            return np.zeros(0, bool), np.zeros((0, 2)), np.zeros((0, 2))
        return present, p, v

    def track(self, times: np.ndarray, park: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every UO's state at every time of ``times``, for the runtime to place the
        kinematic bodies without computing it per step.

        Parameters
        ----------
        times : (T,) float array [s], simulation times.
        park : (M, 2) float array [m], where each UO is while absent (at rest).

        Returns
        -------
        present : (T, M) bool array, ``times >= t_spawn``.
        states : (T, M, 4) float array [x, y, vx, vy] [m], [m/s].
        """
        times = np.asarray(times, float)
        m = len(self.specs)
        present = times[:, None] >= self.t_spawn[None, :]
        tau = np.maximum(times[:, None] - self.t_spawn[None, :], 0.0)       # (T, M)
        p = self._p0[None] + self._v0[None] * tau[..., None]
        v = np.broadcast_to(self._v0[None], (len(times), m, 2)).copy()
        for ln in self._lines:
            k = ln.row
            s = ln.speed * tau[:, k]
            total = float(ln.cum[-1])
            seg = np.clip(np.searchsorted(ln.cum, s, side="right") - 1, 0, max(len(ln.pts) - 2, 0))
            d = ln.pts[seg + 1] - ln.pts[seg] if len(ln.pts) > 1 else np.zeros((len(times), 2))
            L = (ln.cum[seg + 1] - ln.cum[seg]) if len(ln.pts) > 1 else np.zeros(len(times))
            u = d / np.where(L > 0, L, 1.0)[:, None] * (L > 0)[:, None]
            at_end = (s >= total) | (total <= 0.0)
            p[:, k] = np.where(at_end[:, None], ln.pts[-1], ln.pts[seg] + u * (s - ln.cum[seg])[:, None])
            v[:, k] = np.where(at_end[:, None], 0.0, u * ln.speed)
        pres = present[..., None]
        states = np.concatenate([np.where(pres, p, np.asarray(park, float)[None]),
                                 np.where(pres, v, 0.0)], axis=-1)
        return present, states
