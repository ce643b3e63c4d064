"""The route as a smooth, arc-length-parametrised reference path (lines joined by fillets).

Shared by the planner's schedule validation and the executor's virtual reference point, so
both see the same formation origin and heading. Pure numpy; no planning, no physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Default fillet radius at route corners [m].
DEFAULT_CORNER_RADIUS_M = 2.5


def _append_row(cols: tuple[list, ...], *row) -> None:
    """Append one value to each column of ``cols`` (``len(row) == len(cols)``)."""
    for col, x in zip(cols, row):
        col.append(x)


@dataclass(frozen=True)
class RoutePath:
    """Polyline ``route`` (K, 2) [m] with each corner replaced by a circular arc.

    Two arc lengths are in play and the API keeps them apart:

    * ``s``: arc length along the *polyline* route — the schedule's coordinate
      (``length_m`` = ``route_length``);
    * ``sigma``: arc length along the *smoothed* path — what the reference point travels at
      constant speed (``length``).

    On straight pieces the two differ by a constant; inside a fillet, ``s`` runs linearly
    from (corner - tangent length) to (corner + tangent length).
    """

    route: np.ndarray
    corner_radius_m: float
    # pieces: kind 0 = line, 1 = arc
    _kind: np.ndarray
    _sig0: np.ndarray      # (P,) sigma at piece start
    _s0: np.ndarray        # (P,) polyline s at piece start
    _ds_dsig: np.ndarray   # (P,) d s / d sigma on the piece
    _p0: np.ndarray        # (P, 2) start point (line) or arc centre (arc)
    _dir: np.ndarray       # (P, 2) unit direction (line)
    _h0: np.ndarray        # (P,) heading at piece start [rad]
    _turn: np.ndarray      # (P,) +1 left / -1 right (arc)
    _rad: np.ndarray       # (P,) arc radius
    length: float
    route_length: float

    @classmethod
    def build(cls, route, corner_radius_m: float = DEFAULT_CORNER_RADIUS_M) -> RoutePath:
        pts = np.asarray(route, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError("route must be a (K>=2, 2) array")
        keep = [0]
        for k in range(1, len(pts)):
            if np.linalg.norm(pts[k] - pts[keep[-1]]) > 1e-9:
                keep.append(k)
        pts = pts[keep]
        if len(pts) < 2:
            raise ValueError("route has zero length")
        seg = np.diff(pts, axis=0)
        L = np.linalg.norm(seg, axis=1)
        d = seg / L[:, None]
        S = np.concatenate([[0.0], np.cumsum(L)])
        t = np.zeros(len(pts))
        theta = np.zeros(len(pts))
        for k in range(1, len(pts) - 1):
            cross = d[k - 1, 0] * d[k, 1] - d[k - 1, 1] * d[k, 0]
            dot = float(np.clip(np.dot(d[k - 1], d[k]), -1.0, 1.0))
            theta[k] = math.atan2(cross, dot)
        for k in range(1, len(pts) - 1):
            th = abs(theta[k])
            if th < 1e-9 or corner_radius_m <= 0:
                continue
            t[k] = corner_radius_m * math.tan(min(th, math.pi - 1e-6) / 2.0)
        # never let two fillets (or a fillet and an end) overlap on one leg
        for k in range(len(L)):
            a, b = t[k], t[k + 1]
            if a + b > L[k] and a + b > 0:
                scale = L[k] / (a + b)
                t[k] = min(t[k], a * scale)
                t[k + 1] = min(t[k + 1], b * scale)
        # one column per piece attribute: kind, sigma and s at its start, ds/dsigma, start
        # point, direction, heading, turn side, radius
        cols: tuple[list, ...] = tuple([] for _ in range(9))
        kinds, sig0, s0, ratio, p0, dirs, h0, turn, rad = cols
        sigma = 0.0
        for k in range(len(L)):
            # straight part of leg k
            a = t[k] if k > 0 else 0.0
            b = t[k + 1] if k + 1 < len(pts) - 1 else 0.0
            start = pts[k] + d[k] * a
            ln = L[k] - a - b
            if ln > 1e-12:
                _append_row(cols, 0, sigma, S[k] + a, 1.0, start, d[k], math.atan2(d[k, 1], d[k, 0]),
                            0.0, 0.0)
                sigma += ln
            # fillet at vertex k+1
            v = k + 1
            if v < len(pts) - 1 and t[v] > 1e-12:
                th = abs(theta[v])
                r = t[v] / math.tan(th / 2.0)
                side = 1.0 if theta[v] > 0 else -1.0
                normal = np.array([-d[k, 1], d[k, 0]]) * side
                tin = pts[v] - d[k] * t[v]
                centre = tin + normal * r
                arc = r * th
                _append_row(cols, 1, sigma, S[v] - t[v], 2.0 * t[v] / arc, centre, d[k],
                            math.atan2(d[k, 1], d[k, 0]), side, r)
                sigma += arc
        return cls(route=pts, corner_radius_m=float(corner_radius_m),
                   _kind=np.array(kinds, dtype=int), _sig0=np.array(sig0), _s0=np.array(s0),
                   _ds_dsig=np.array(ratio), _p0=np.array(p0).reshape(-1, 2),
                   _dir=np.array(dirs).reshape(-1, 2), _h0=np.array(h0), _turn=np.array(turn),
                   _rad=np.array(rad), length=float(sigma), route_length=float(S[-1]))

    # ------------------------------------------------------------------ evaluation
    def _piece(self, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sig = np.clip(np.asarray(sigma, dtype=float), 0.0, self.length)
        idx = np.clip(np.searchsorted(self._sig0, sig, side="right") - 1, 0, len(self._sig0) - 1)
        return idx, sig - self._sig0[idx]

    def position(self, sigma) -> np.ndarray:
        """Point(s) on the smooth path at ``sigma`` [m]; shape (..., 2)."""
        idx, u = self._piece(sigma)
        line = self._p0[idx] + self._dir[idx] * u[..., None]
        r = np.where(self._rad[idx] > 0, self._rad[idx], 1.0)
        ang = self._h0[idx] - self._turn[idx] * (math.pi / 2) + self._turn[idx] * u / r
        arc = self._p0[idx] + np.stack([np.cos(ang), np.sin(ang)], axis=-1) * self._rad[idx][..., None]
        return np.where((self._kind[idx] == 1)[..., None], arc, line)

    def heading(self, sigma) -> np.ndarray:
        """Tangent heading [rad] at ``sigma``, continuous along the path, in (-pi, pi]."""
        idx, u = self._piece(sigma)
        r = np.where(self._rad[idx] > 0, self._rad[idx], 1.0)
        h = self._h0[idx] + np.where(self._kind[idx] == 1, self._turn[idx] * u / r, 0.0)
        return np.arctan2(np.sin(h), np.cos(h))

    def curvature(self, sigma) -> np.ndarray:
        """Signed curvature [1/m] at ``sigma`` (left turns positive)."""
        idx, _ = self._piece(sigma)
        r = np.where(self._rad[idx] > 0, self._rad[idx], np.inf)
        return np.where(self._kind[idx] == 1, self._turn[idx] / r, 0.0)

    def route_s(self, sigma) -> np.ndarray:
        """Polyline arc length ``s`` [m] corresponding to smooth arc length ``sigma``."""
        idx, u = self._piece(sigma)
        return np.minimum(self._s0[idx] + self._ds_dsig[idx] * u, self.route_length)

    def sigma_at(self, s) -> np.ndarray:
        """Inverse of :meth:`route_s`: smooth arc length [m] at polyline arc length ``s``."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.route_length)
        idx = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._s0) - 1)
        return np.minimum(self._sig0[idx] + (s - self._s0[idx]) / self._ds_dsig[idx], self.length)

    def frame(self, sigma) -> tuple[np.ndarray, np.ndarray]:
        """(position (..., 2), rotation (..., 2, 2)) of the formation frame at ``sigma``:
        x forward along the path, y to the left."""
        h = self.heading(sigma)
        c, s = np.cos(h), np.sin(h)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        return self.position(sigma), rot
