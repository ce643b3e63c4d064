"""The route as a smooth, arc-length-parametrised reference path (lines joined by corners).

Shared by the planner's schedule validation and the executor's virtual reference point, so
both see the same path, tangent and normal. Pure numpy; no planning, no physics.

A corner is a circular arc of radius ``R`` entered and left through two clothoids (Euler
spirals) of length ``L`` each, along which the curvature changes linearly between 0 and
1/R: the path's curvature is continuous wherever ``L > 0``. ``L = 0`` is a plain circular
fillet (curvature steps at its ends). Where ``L`` exceeds what the corner's deflection
allows (2 L / (2 R) > deflection), the spirals meet at the apex and the corner has no arc.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Default fillet radius at route corners [m] (schedules that do not list their corners).
DEFAULT_CORNER_RADIUS_M = 2.5

#: Piece kinds of :class:`RoutePath`.
_LINE, _ARC, _SPIRAL_IN, _SPIRAL_OUT = 0, 1, 2, 3


def polyline_length(points) -> float:
    """Length of a polyline.

    Parameters
    ----------
    points : (K, 2) float array-like [m], the polyline's vertices in order.

    Returns
    -------
    float [m], the sum of its segment lengths (0 for fewer than two points).
    """
    p = np.asarray(points, dtype=float)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


def _append_row(cols: tuple[list, ...], *row) -> None:
    """Append one value to each column of ``cols`` (``len(row) == len(cols)``)."""
    for col, x in zip(cols, row):
        col.append(x)


#: Terms of the clothoid series: the spiral's own turn q = u^2 / (2 R L) never exceeds
#: pi / 2 (its length is at most its corner's deflection times R), where 14 terms are exact to
#: 1e-15 (tests/core/test_path_schedule.py).
_SERIES_TERMS = 14
_SERIES_C = np.array([(-1.0) ** n / (math.factorial(2 * n) * (4 * n + 1)) for n in range(_SERIES_TERMS)])
_SERIES_S = np.array([(-1.0) ** n / (math.factorial(2 * n + 1) * (4 * n + 3)) for n in range(_SERIES_TERMS)])


def _clothoid(u: np.ndarray, rl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) [m] of a clothoid after arc length ``u`` [m] from its straight end, where the
    curvature grows as u / ``rl`` (rl = R L): x = int cos(t^2 / (2 rl)), y = int sin(...),
    by their power series in q = u^2 / (2 rl)."""
    u = np.asarray(u, float)
    q = u * u / (2.0 * np.asarray(rl, float))
    q2 = q * q
    x = np.zeros_like(u)
    y = np.zeros_like(u)
    for c, s_ in zip(_SERIES_C[::-1], _SERIES_S[::-1]):   # Horner in q^2
        x = x * q2 + c
        y = y * q2 + s_
    return u * x, u * q * y


def spiral_end(radius_m: float, spiral_m: float) -> tuple[float, float]:
    """End point of a clothoid whose curvature grows from 0 to 1 / ``radius_m``.

    Parameters
    ----------
    radius_m : float [m], > 0, radius of the arc the spiral leads into.
    spiral_m : float [m], length of the spiral (<= 0 gives the start point (0, 0)).

    Returns
    -------
    x : float [m], along the entry tangent.
    y : float [m], toward the turn.
    """
    if spiral_m <= 0.0:
        return 0.0, 0.0
    x, y = _clothoid(np.array([spiral_m]), np.array([radius_m * spiral_m]))
    return float(x[0]), float(y[0])


def corner_tangent_m(radius_m: float, spiral_m: float, deflection_rad: float) -> float:
    """Distance from a route vertex to where its spiral-arc-spiral corner leaves each leg.

    The spirals are shortened to ``deflection * radius`` when longer (no arc left).

    Parameters
    ----------
    radius_m : float [m], arc radius of the corner (<= 0: a sharp corner).
    spiral_m : float [m], length of each of the two spirals.
    deflection_rad : float [rad], the corner's deflection (its magnitude is used, capped just
        below pi).

    Returns
    -------
    float [m], the tangent length (0 for a straight-through point or radius <= 0).
    """
    th = min(abs(deflection_rad), math.pi - 1e-6)
    if th < 1e-9 or radius_m <= 0.0:
        return 0.0
    spiral = min(spiral_m, th * radius_m)
    phi = spiral / (2.0 * radius_m)
    xc, yc = spiral_end(radius_m, spiral)
    shift = yc - radius_m * (1.0 - math.cos(phi))
    return (radius_m + shift) * math.tan(th / 2.0) + xc - radius_m * math.sin(phi)


@dataclass(frozen=True)
class RoutePath:
    """Polyline ``route`` (K, 2) [m] with each corner replaced by spiral-arc-spiral.

    Two arc lengths are in play and the API keeps them apart:

    * ``s``: arc length along the *polyline* route — the schedule's coordinate
      (``length_m`` = ``route_length``);
    * ``sigma``: arc length along the *smoothed* path — what the reference point travels
      (``length``).

    On straight pieces the two differ by a constant; inside a corner, ``s`` runs linearly
    from (vertex - tangent length) to (vertex + tangent length). ``corners`` holds the
    (radius, spiral length) [m] actually built at each interior route point (scaled down
    where two corners would overlap on a short leg).
    """

    route: np.ndarray
    corner_radius_m: float
    corners: tuple[tuple[float, float], ...]
    # pieces: kind _LINE, _ARC, _SPIRAL_IN, _SPIRAL_OUT
    _kind: np.ndarray
    _sig0: np.ndarray      # (P,) sigma at piece start
    _s0: np.ndarray        # (P,) polyline s at piece start
    _ds_dsig: np.ndarray   # (P,) d s / d sigma on the piece
    _p0: np.ndarray        # (P, 2) start point (line, spiral in), arc centre, end point (spiral out)
    _dir: np.ndarray       # (P, 2) unit direction (line)
    _h0: np.ndarray        # (P,) heading at piece start (end, for a spiral out) [rad]
    _turn: np.ndarray      # (P,) +1 left / -1 right (arc, spirals)
    _rad: np.ndarray       # (P,) arc radius (arc, spirals)
    _len: np.ndarray       # (P,) piece length in sigma [m]
    _corner_sig: np.ndarray  # (K - 2, 2) sigma where each corner's curve starts and ends
    length: float
    route_length: float

    @classmethod
    def build(cls, route, corner_radius_m: float = DEFAULT_CORNER_RADIUS_M,
              corners: Sequence[tuple[float, float]] | None = None) -> RoutePath:
        """The smooth path of ``route``.

        Repeated route points are dropped first (their corners with them).

        Parameters
        ----------
        route : (K, 2) float array-like [m], K >= 2, the polyline route.
        corner_radius_m : float [m], fillet radius of every corner when ``corners`` is None
            (default ``DEFAULT_CORNER_RADIUS_M``, 2.5 m).
        corners : (radius [m], spiral length [m]) per interior route point (K - 2 of them,
            in order; radius 0 leaves a sharp corner); None (default) gives every corner a
            circular fillet of ``corner_radius_m``.

        Returns
        -------
        RoutePath.

        Raises
        ------
        ValueError
            If ``route`` is not (K >= 2, 2), ``corners`` does not list K - 2 pairs, or the
            route has zero length.
        """
        pts = np.asarray(route, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError("route must be a (K>=2, 2) array")
        if corners is not None and len(corners) != len(pts) - 2:
            raise ValueError(f"corners must list {len(pts) - 2} (radius, spiral) pairs, got {len(corners)}")
        spec = [(float(corner_radius_m), 0.0)] * (len(pts) - 2) if corners is None else \
            [(float(r), float(q)) for r, q in corners]
        keep = [0]
        for k in range(1, len(pts)):
            if np.linalg.norm(pts[k] - pts[keep[-1]]) > 1e-9:
                keep.append(k)
        spec_full = [(0.0, 0.0), *spec, (0.0, 0.0)]
        spec_full = [spec_full[k] for k in keep]
        pts = pts[keep]
        if len(pts) < 2:
            raise ValueError("route has zero length")
        seg = np.diff(pts, axis=0)
        L = np.linalg.norm(seg, axis=1)
        d = seg / L[:, None]
        S = np.concatenate([[0.0], np.cumsum(L)])
        n = len(pts)
        theta = np.zeros(n)
        for k in range(1, n - 1):
            cross = d[k - 1, 0] * d[k, 1] - d[k - 1, 1] * d[k, 0]
            dot = float(np.clip(np.dot(d[k - 1], d[k]), -1.0, 1.0))
            theta[k] = math.atan2(cross, dot)
        rad = np.array([q[0] for q in spec_full])
        spi = np.array([q[1] for q in spec_full])
        rad[0] = rad[-1] = spi[0] = spi[-1] = 0.0
        t = np.array([corner_tangent_m(rad[k], spi[k], theta[k]) if 0 < k < n - 1 else 0.0
                      for k in range(n)])
        # never let two corners (or a corner and an end) overlap on one leg: scale both (a
        # corner's tangent length is proportional to its radius and spiral length)
        for k in range(len(L)):
            a, b = t[k], t[k + 1]
            if a + b > L[k] and a + b > 0:
                scale = L[k] / (a + b)
                for v in (k, k + 1):
                    if 0 < v < n - 1 and t[v] > scale * (a if v == k else b) + 1e-15:
                        f = scale * (a if v == k else b) / t[v]
                        rad[v] *= f
                        spi[v] *= f
                        t[v] = corner_tangent_m(rad[v], spi[v], theta[v])
        # one column per piece attribute (see the field comments)
        cols: tuple[list, ...] = tuple([] for _ in range(11))
        corner_sig = np.zeros((max(n - 2, 0), 2))
        sigma = 0.0
        for k in range(len(L)):
            a = t[k] if k > 0 else 0.0
            b = t[k + 1] if k + 1 < n - 1 else 0.0
            start = pts[k] + d[k] * a
            ln = L[k] - a - b
            h_leg = math.atan2(d[k, 1], d[k, 0])
            if ln > 1e-12:
                _append_row(cols, _LINE, sigma, S[k] + a, 1.0, start, d[k], h_leg, 0.0, 0.0, ln)
                sigma += ln
            v = k + 1
            if v < n - 1:
                corner_sig[v - 1, 0] = sigma
                if t[v] > 1e-12:
                    sigma = cls._corner(cols, sigma, pts[v], d[k], d[v], theta[v], rad[v], spi[v],
                                        t[v], S[v])
                corner_sig[v - 1, 1] = sigma
        kinds, sig0, s0, ratio, p0, dirs, h0, turn, radius, plen = cols[:10]
        built = tuple((float(rad[k]), float(min(spi[k], abs(theta[k]) * rad[k])))
                      for k in range(1, n - 1))
        return cls(route=pts, corner_radius_m=float(corner_radius_m), corners=built,
                   _kind=np.array(kinds, dtype=int), _sig0=np.array(sig0), _s0=np.array(s0),
                   _ds_dsig=np.array(ratio), _p0=np.array(p0).reshape(-1, 2),
                   _dir=np.array(dirs).reshape(-1, 2), _h0=np.array(h0), _turn=np.array(turn),
                   _rad=np.array(radius), _len=np.array(plen), _corner_sig=corner_sig,
                   length=float(sigma),
                   route_length=float(S[-1]))

    @staticmethod
    def _corner(cols: tuple[list, ...], sigma: float, vertex: np.ndarray, d_in: np.ndarray,
                d_out: np.ndarray, theta: float, R: float, spiral: float, tangent: float,
                s_vertex: float) -> float:
        """Append the spiral-in, arc and spiral-out pieces of the corner at ``vertex`` (deflection
        ``theta``, radius ``R``, spiral length ``spiral``, tangent length ``tangent``) and
        return sigma after it."""
        th = min(abs(theta), math.pi - 1e-6)
        side = 1.0 if theta > 0 else -1.0
        spiral = min(spiral, th * R)
        phi = spiral / (2.0 * R)
        arc = R * (th - 2.0 * phi)
        total = 2.0 * spiral + arc
        ratio = 2.0 * tangent / total
        h_in = math.atan2(d_in[1], d_in[0])
        h_out = math.atan2(d_out[1], d_out[0])
        a_pt = vertex - d_in * tangent
        b_pt = vertex + d_out * tangent
        s_a = s_vertex - tangent
        if spiral > 1e-12:
            _append_row(cols, _SPIRAL_IN, sigma, s_a, ratio, a_pt, d_in, h_in, side, R, spiral)
            sigma += spiral
        if arc > 1e-12:
            xc, yc = spiral_end(R, spiral)
            n_in = np.array([-d_in[1], d_in[0]])
            centre = a_pt + d_in * (xc - R * math.sin(phi)) + n_in * side * (yc + R * math.cos(phi))
            _append_row(cols, _ARC, sigma, s_a + spiral * ratio, ratio, centre, d_in,
                        h_in + side * phi, side, R, arc)
            sigma += arc
        if spiral > 1e-12:
            _append_row(cols, _SPIRAL_OUT, sigma, s_a + (spiral + arc) * ratio, ratio, b_pt, d_out,
                        h_out, side, R, spiral)
            sigma += spiral
        return sigma

    def corner_sigma(self, k: int) -> tuple[float, float]:
        """Where the curve at an interior route point starts and ends.

        Parameters
        ----------
        k : int, index of the interior route point, 1..K-2 of :attr:`route`.

        Returns
        -------
        start, end : float [m], smooth arc length at the curve's ends; start == end for a
            straight-through point.
        """
        a, b = self._corner_sig[k - 1]
        return float(a), float(b)

    # ------------------------------------------------------------------ evaluation
    def _piece(self, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sig = np.clip(np.asarray(sigma, dtype=float), 0.0, self.length)
        idx = np.clip(np.searchsorted(self._sig0, sig, side="right") - 1, 0, len(self._sig0) - 1)
        return idx, sig - self._sig0[idx]

    def _spiral_xy(self, idx: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Positions (..., 2) on the spiral pieces ``idx`` at offset ``u`` (others: 0)."""
        kind = self._kind[idx]
        out = np.zeros(u.shape + (2,))
        m = (kind == _SPIRAL_IN) | (kind == _SPIRAL_OUT)
        if not m.any():
            return out
        i, uu = idx[m], u[m]
        R, Lc, side = self._rad[i], self._len[i], self._turn[i]
        inward = kind[m] == _SPIRAL_IN
        w = np.where(inward, uu, Lc - uu)
        x, y = _clothoid(w, R * Lc)
        lx = np.where(inward, x, -x)
        ly = side * y
        h = self._h0[i]
        c, s = np.cos(h), np.sin(h)
        out[m] = self._p0[i] + np.stack([c * lx - s * ly, s * lx + c * ly], axis=-1)
        return out

    def position(self, sigma) -> np.ndarray:
        """Point(s) on the smooth path.

        Parameters
        ----------
        sigma : float or (...) float array [m], smooth arc length (clipped to [0, length]).

        Returns
        -------
        (..., 2) float array [m], the positions.
        """
        idx, u = self._piece(sigma)
        kind = self._kind[idx]
        line = self._p0[idx] + self._dir[idx] * u[..., None]
        r = np.where(self._rad[idx] > 0, self._rad[idx], 1.0)
        ang = self._h0[idx] - self._turn[idx] * (math.pi / 2) + self._turn[idx] * u / r
        arc = self._p0[idx] + np.stack([np.cos(ang), np.sin(ang)], axis=-1) * self._rad[idx][..., None]
        out = np.where((kind == _ARC)[..., None], arc, line)
        spiral = (kind == _SPIRAL_IN) | (kind == _SPIRAL_OUT)
        if np.any(spiral):
            out = np.where(spiral[..., None], self._spiral_xy(idx, u), out)
        return out

    def heading(self, sigma) -> np.ndarray:
        """Tangent heading, continuous along the path.

        Parameters
        ----------
        sigma : float or (...) float array [m], smooth arc length (clipped to [0, length]).

        Returns
        -------
        (...) float array [rad], the heading in (-pi, pi].
        """
        idx, u = self._piece(sigma)
        kind = self._kind[idx]
        r = np.where(self._rad[idx] > 0, self._rad[idx], 1.0)
        rl = r * np.where(self._len[idx] > 0, self._len[idx], 1.0)
        w = self._len[idx] - u
        turn = self._turn[idx]
        dh = np.select([kind == _ARC, kind == _SPIRAL_IN, kind == _SPIRAL_OUT],
                       [turn * u / r, turn * u * u / (2.0 * rl), -turn * w * w / (2.0 * rl)], 0.0)
        h = self._h0[idx] + dh
        return np.arctan2(np.sin(h), np.cos(h))

    def curvature(self, sigma) -> np.ndarray:
        """Signed curvature (left turns positive).

        Parameters
        ----------
        sigma : float or (...) float array [m], smooth arc length (clipped to [0, length]).

        Returns
        -------
        (...) float array [1/m], the curvature (0 on straight pieces).
        """
        idx, u = self._piece(sigma)
        kind = self._kind[idx]
        r = np.where(self._rad[idx] > 0, self._rad[idx], np.inf)
        rl = r * np.where(self._len[idx] > 0, self._len[idx], 1.0)
        turn = self._turn[idx]
        return np.select([kind == _ARC, kind == _SPIRAL_IN, kind == _SPIRAL_OUT],
                         [turn / r, turn * u / rl, turn * (self._len[idx] - u) / rl], 0.0)

    def curvature_rate(self, sigma) -> np.ndarray:
        """Signed rate of change of the curvature along the path, d curvature / d sigma.

        Parameters
        ----------
        sigma : float or (...) float array [m], smooth arc length (clipped to [0, length]).

        Returns
        -------
        (...) float array [1/m^2], the rate (non-zero on spirals only).
        """
        idx, _ = self._piece(sigma)
        kind = self._kind[idx]
        rl = self._rad[idx] * np.where(self._len[idx] > 0, self._len[idx], np.inf)
        rl = np.where(rl > 0, rl, np.inf)
        turn = self._turn[idx]
        return np.select([kind == _SPIRAL_IN, kind == _SPIRAL_OUT], [turn / rl, -turn / rl], 0.0)

    def extended(self, sigma) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, heading and curvature of the path extended beyond its ends.

        Before 0 and after ``length`` the path continues straight along its end tangents
        (curvature 0 there).

        Parameters
        ----------
        sigma : float or (...) float array [m], smooth arc length, any real value.

        Returns
        -------
        position : (..., 2) float array [m].
        heading : (...) float array [rad].
        curvature : (...) float array [1/m].
        """
        sig = np.asarray(sigma, dtype=float)
        inner = np.clip(sig, 0.0, self.length)
        p = self.position(inner)
        h = self.heading(inner)
        k = self.curvature(inner)
        beyond = sig - inner
        if np.any(beyond != 0.0):
            p = p + np.stack([np.cos(h), np.sin(h)], axis=-1) * beyond[..., None]
            k = np.where(beyond != 0.0, 0.0, k)
        return p, h, k

    def route_s(self, sigma) -> np.ndarray:
        """Polyline arc length ``s`` corresponding to smooth arc length ``sigma``.

        Parameters
        ----------
        sigma : float or (...) float array [m], smooth arc length (clipped to [0, length]).

        Returns
        -------
        (...) float array [m], the polyline arc length, at most ``route_length``.
        """
        idx, u = self._piece(sigma)
        return np.minimum(self._s0[idx] + self._ds_dsig[idx] * u, self.route_length)

    def sigma_at(self, s) -> np.ndarray:
        """Inverse of :meth:`route_s`: smooth arc length at polyline arc length ``s``.

        Parameters
        ----------
        s : float or (...) float array [m], polyline arc length (clipped to [0, route_length]).

        Returns
        -------
        (...) float array [m], the smooth arc length, at most ``length``.
        """
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.route_length)
        idx = np.clip(np.searchsorted(self._s0, s, side="right") - 1, 0, len(self._s0) - 1)
        return np.minimum(self._sig0[idx] + (s - self._s0[idx]) / self._ds_dsig[idx], self.length)

    def frame(self, sigma) -> tuple[np.ndarray, np.ndarray]:
        """The path's tangent frame: x forward along the path, y to the left.

        Parameters
        ----------
        sigma : float or (...) float array [m], smooth arc length (clipped to [0, length]).

        Returns
        -------
        position : (..., 2) float array [m], the frame's origin on the path.
        rotation : (..., 2, 2) float array, frame to world; its columns are the forward and
            the left unit vectors.
        """
        h = self.heading(sigma)
        c, s = np.cos(h), np.sin(h)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        return self.position(sigma), rot
