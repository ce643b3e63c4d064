"""The distance raster of a map and the searches on it: a way through narrow passages that
sampling planners miss, and the widest way's narrowest place when there is no way.

Exact obstacle distances on a grid, scipy's Dijkstra and labelling; no OMPL, no schedules.
It is complete at its resolution: it finds a way through every passage at least
``2 * (clearance + RASTER_MARGIN_M)`` wide (planner/route.py uses it when OMPL finds none).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from formats.maps import Box, Circle, Map
from planner.collision import CHECK_MARGIN_M, CollisionWorld

#: Node spacing [m] of the distance raster. Its nodes carry the exact obstacle distance; a
#: path between 8-adjacent nodes is within RASTER_CELL_M / sqrt(2) of one, so the widest
#: way's clearance is known to that much and a node path keeps ``clearance_m`` when its
#: nodes keep ``clearance_m + RASTER_MARGIN_M``. 0.2 m: on the 150 x 90 m corridor maps
#: (seeds 23-43) the raster takes 5 ms, the widest way 40 ms, Dijkstra 130 ms; at 0.1 m
#: Dijkstra takes 500 ms.
RASTER_CELL_M = 0.2
RASTER_MARGIN_M = RASTER_CELL_M * math.sqrt(0.5) + CHECK_MARGIN_M
#: Distances [m] above ``clearance_m`` plus this are stored as that (the raster only needs
#: to tell where the clearance is kept, and the bottleneck search caps there too).
RASTER_CAP_M = 2.0


_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class Raster:
    """Exact obstacle distance [m] at the nodes ``(x0 + i * cell, y0 + j * cell)`` inside the
    bounds, capped at ``cap`` (0 inside obstacles). ``field`` is (nx, ny)."""

    x0: float
    y0: float
    cell: float
    field: np.ndarray

    @staticmethod
    def build(mp: Map, cap: float, cell: float = RASTER_CELL_M) -> Raster:
        """The raster of a map, the nodes covering the bounds from (xmin, ymin).

        Parameters
        ----------
        mp : formats.maps.Map, its obstacles (the bounds are not walls here).
        cap : float [m], distances above it are stored as ``cap``.
        cell : float [m], node spacing (default ``RASTER_CELL_M``, 0.2).

        Returns
        -------
        Raster.
        """
        x0, y0, x1, y1 = mp.bounds
        nx = int(math.floor((x1 - x0) / cell + 1e-9)) + 1
        ny = int(math.floor((y1 - y0) / cell + 1e-9)) + 1
        f = np.full((nx, ny), float(cap))
        xs = x0 + cell * np.arange(nx)
        ys = y0 + cell * np.arange(ny)

        def window(lo_x: float, lo_y: float, hi_x: float, hi_y: float) -> tuple[slice, slice] | None:
            i0 = max(0, int(math.floor((lo_x - cap - x0) / cell)))
            i1 = min(nx, int(math.ceil((hi_x + cap - x0) / cell)) + 1)
            j0 = max(0, int(math.floor((lo_y - cap - y0) / cell)))
            j1 = min(ny, int(math.ceil((hi_y + cap - y0) / cell)) + 1)
            return (slice(i0, i1), slice(j0, j1)) if i0 < i1 and j0 < j1 else None

        def lower(win: tuple[slice, slice] | None, d: Any) -> None:
            if win is not None:
                np.minimum(f[win], d, out=f[win])

        for ob in mp.obstacles:
            if isinstance(ob, Circle):
                cx, cy, r = float(ob.center[0]), float(ob.center[1]), float(ob.radius)
                win = window(cx - r, cy - r, cx + r, cy + r)
                if win is not None:
                    d = np.hypot(xs[win[0], None] - cx, ys[None, win[1]] - cy) - r
                    lower(win, np.maximum(d, 0.0))
            elif isinstance(ob, Box):
                # long boxes in pieces, so that each piece's window hugs it (tilted walls)
                c, s = math.cos(math.radians(ob.yaw_deg)), math.sin(math.radians(ob.yaw_deg))
                hw, hh = ob.size[0] / 2.0, ob.size[1] / 2.0
                along_x = hw >= hh
                half_long, half_short = (hw, hh) if along_x else (hh, hw)
                n = max(1, int(math.ceil(half_long / max(half_short + cap, 0.5))))
                for k in range(n):
                    mid = -half_long + half_long * (2 * k + 1) / n
                    lx, ly = (mid, 0.0) if along_x else (0.0, mid)
                    pw, ph = (half_long / n, hh) if along_x else (hw, half_long / n)
                    pcx = ob.center[0] + c * lx - s * ly
                    pcy = ob.center[1] + s * lx + c * ly
                    ex, ey = abs(c) * pw + abs(s) * ph, abs(s) * pw + abs(c) * ph
                    win = window(pcx - ex, pcy - ey, pcx + ex, pcy + ey)
                    if win is None:
                        continue
                    dx = xs[win[0], None] - pcx
                    dy = ys[None, win[1]] - pcy
                    u = np.maximum(np.abs(c * dx + s * dy) - pw, 0.0)
                    v = np.maximum(np.abs(c * dy - s * dx) - ph, 0.0)
                    lower(win, np.hypot(u, v))
            else:
                vtx = np.asarray(ob.vertices, dtype=float)
                win = window(*vtx.min(axis=0), *vtx.max(axis=0))
                if win is not None:
                    grid = np.stack(np.broadcast_arrays(xs[win[0], None], ys[None, win[1]]), axis=-1)
                    lower(win, np.maximum(ob.distance(grid), 0.0))
        return Raster(float(x0), float(y0), float(cell), f)

    def node(self, p: np.ndarray) -> tuple[int, int]:
        """The node nearest to a point.

        Parameters
        ----------
        p : (2,) float array [m].

        Returns
        -------
        i, j : int, the node's indices into ``field`` (clipped to the raster).
        """
        nx, ny = self.field.shape
        i = min(max(int(round((float(p[0]) - self.x0) / self.cell)), 0), nx - 1)
        j = min(max(int(round((float(p[1]) - self.y0) / self.cell)), 0), ny - 1)
        return i, j

    def xy(self, i: int, j: int) -> np.ndarray:
        """Position of a node.

        Parameters
        ----------
        i, j : int, the node's indices into ``field``.

        Returns
        -------
        (2,) float array [m], ``(x0 + i * cell, y0 + j * cell)``.
        """
        return np.array([self.x0 + i * self.cell, self.y0 + j * self.cell])


class RasterSearch:
    """The raster of one route plan (built on first use) and the searches on it: a way
    through it for a leg (:meth:`leg`) and the widest way's narrowest place
    (:meth:`bottleneck`), for a vehicle keeping ``clearance_m`` [m] in ``world``."""

    def __init__(self, mp: Map, world: CollisionWorld, clearance_m: float) -> None:
        self.mp = mp
        self.world = world
        self.clearance_m = float(clearance_m)
        self._raster: Raster | None = None

    @property
    def raster(self) -> Raster:
        if self._raster is None:
            self._raster = Raster.build(self.mp, self.clearance_m + RASTER_CAP_M)
        return self._raster

    def leg(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """A path from ``a`` to ``b`` through raster nodes keeping ``clearance_m + RASTER_MARGIN_M``
        (so every segment keeps ``clearance_m``), simplified by shortcuts.

        Parameters
        ----------
        a, b : (2,) float arrays [m], the leg's ends.

        Returns
        -------
        (K, 2) float array [m] from ``a`` to ``b``, or None when there is none.
        """
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        r = self.raster
        f = r.field
        clr = self.clearance_m
        free = f >= clr + RASTER_MARGIN_M
        ends = [self._entry(free, p) for p in (a, b)]
        if ends[0] is None or ends[1] is None:
            return None
        nx, ny = f.shape
        index = np.full(f.shape, -1, dtype=np.int64)
        nodes = np.flatnonzero(free.ravel())
        index.ravel()[nodes] = np.arange(len(nodes))
        rows, cols, weights = [], [], []
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            j0, j1 = (0, ny - dj) if dj >= 0 else (-dj, ny)
            both = free[0:nx - di, j0:j1] & free[di:nx, j0 + dj:j1 + dj]
            rows.append(index[0:nx - di, j0:j1][both])
            cols.append(index[di:nx, j0 + dj:j1 + dj][both])
            weights.append(np.full(len(rows[-1]), r.cell * math.hypot(di, dj)))
        n = len(nodes)
        graph = csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(n, n))
        s0, g0 = int(index[ends[0]]), int(index[ends[1]])
        dist, pred = dijkstra(graph, directed=False, indices=s0, return_predecessors=True)
        if not np.isfinite(dist[g0]):
            return None
        chain = [g0]
        while chain[-1] != s0:
            chain.append(int(pred[chain[-1]]))
        ij = np.stack(np.unravel_index(nodes[np.array(chain[::-1])], f.shape), axis=-1)
        pts = np.column_stack([r.x0 + ij[:, 0] * r.cell, r.y0 + ij[:, 1] * r.cell])
        pts = np.vstack([a, pts, b])
        turns = [k for k in range(1, len(pts) - 1) if _turns(pts[k - 1], pts[k], pts[k + 1])]
        keep = [0, *turns, len(pts) - 1]
        return _gallop(self.world, pts[keep], clr)

    def bottleneck(self, a: np.ndarray, b: np.ndarray) -> tuple[float, tuple[float, float] | None]:
        """The widest way from ``a`` to ``b``: the largest clearance [m] a path between them can
        keep (within RASTER_MARGIN_M: raster nodes, 8-connected, bisection on the threshold) and
        the narrowest place (x, y) [m] on it; (0, None) when obstacles close every way.

        Parameters
        ----------
        a, b : (2,) float arrays [m], the ends of the way.

        Returns
        -------
        width : float [m], the largest clearance a way can keep.
        where : (x, y) float [m], the narrowest place, or None.
        """
        from scipy import ndimage

        r = self.raster
        f = r.field
        sa, sb = r.node(a), r.node(b)
        ends = float(min(f[sa], f[sb]))

        def joined(t: float) -> tuple[bool, np.ndarray]:
            lab, _ = ndimage.label(f >= t, structure=_EIGHT)
            return bool(lab[sa] != 0 and lab[sa] == lab[sb]), lab

        ok, _ = joined(ends)
        if ok:  # an end is the narrowest place
            p = a if f[sa] <= f[sb] else b
            return float(self.world.clearance(p[None])[0]), (float(p[0]), float(p[1]))
        lo, hi = 0.0, ends
        ok, _ = joined(1e-9)
        if not ok:
            return 0.0, None
        for _k in range(16):
            mid = 0.5 * (lo + hi)
            ok, _ = joined(mid)
            if ok:
                lo = mid
            else:
                hi = mid
        # the saddle: nodes of the joined region at lo, outside the start's region at hi but
        # touching it; the widest of them
        _, lab_hi = joined(hi)
        side = lab_hi == lab_hi[sa]
        _, lab_lo = joined(lo)
        ring = ndimage.binary_dilation(side, structure=_EIGHT) & ~side & (lab_lo == lab_lo[sa])
        cand = np.flatnonzero(ring.ravel())
        k = int(cand[np.argmax(f.ravel()[cand])])
        i, j = np.unravel_index(k, f.shape)
        width, where = self._refine_saddle(r.xy(int(i), int(j)), float(f[i, j]))
        return width, where

    def _refine_saddle(self, p: np.ndarray, grid_width: float) -> tuple[float, tuple[float, float]]:
        """The exact narrowest place near the raster's saddle node ``p``: the closest pair of
        points across the gap there (alternating nearest points, exact for convex obstacles);
        half their distance at their middle, or -- the far side being a map bound, along which
        the route may run -- the whole distance at the bound. Falls back to the node when that
        disagrees with the raster by more than its error."""
        world = self.world
        fallback = (grid_width, (float(p[0]), float(p[1])))
        d, _, q1 = world.segment_nearest(p, p)
        if not math.isfinite(d):
            return fallback
        w, q2, on_bound = across(world, q1)
        for _k in range(8):
            if on_bound or not math.isfinite(w):
                break
            _, back, back_on_bound = across(world, q2)
            if back_on_bound or math.hypot(*(back - q1)) < 1e-9:
                break
            q1 = back
            w, q2, on_bound = across(world, q1)
        if not math.isfinite(w):
            return fallback
        width, mid = (w, q2) if on_bound else (w / 2.0, (q1 + q2) / 2.0)
        if abs(width - grid_width) > RASTER_MARGIN_M or world.clearance(mid[None])[0] < width - 1e-6:
            return fallback
        return width, (float(mid[0]), float(mid[1]))

    def _entry(self, free: np.ndarray, p: np.ndarray) -> tuple[int, int] | None:
        """The free node nearest to ``p`` (within 3 cells) that ``p`` reaches by a segment keeping
        the clearance; None if none."""
        r = self.raster
        i0, j0 = r.node(p)
        nx, ny = free.shape
        cands = []
        for i in range(max(0, i0 - 3), min(nx, i0 + 4)):
            for j in range(max(0, j0 - 3), min(ny, j0 + 4)):
                if free[i, j]:
                    cands.append((float(np.hypot(*(r.xy(i, j) - p))), i, j))
        for _d, i, j in sorted(cands):
            if self.world.segment_keeps(p, r.xy(i, j), self.clearance_m):
                return i, j
        return None


def across(world: CollisionWorld, q: np.ndarray) -> tuple[float, np.ndarray, bool]:
    """The far side of the gap at an obstacle point, on another obstacle or on a map bound.

    Parameters
    ----------
    world : CollisionWorld, the map's obstacles and bounds.
    q : (2,) float array [m], a point on an obstacle's surface.

    Returns
    -------
    distance : float [m] (inf when there is no other obstacle and no bound farther than 1e-7 m).
    point : (2,) float array [m], the nearest point across the gap.
    on_bound : bool, whether that point is on a map bound.
    """
    w, q2 = world.nearest_across(q)
    x0, y0, x1, y1 = world.map.bounds
    on_bound = False
    for side_d, foot in ((q[0] - x0, (x0, q[1])), (x1 - q[0], (x1, q[1])),
                         (q[1] - y0, (q[0], y0)), (y1 - q[1], (q[0], y1))):
        if 1e-7 < side_d < w:
            w, q2, on_bound = float(side_d), np.array(foot, dtype=float), True
    return w, q2, on_bound


def _turns(a: np.ndarray, v: np.ndarray, c: np.ndarray) -> bool:
    """True when the polyline a-v-c is not straight at v."""
    return abs(float((v[0] - a[0]) * (c[1] - v[1]) - (v[1] - a[1]) * (c[0] - v[0]))) > 1e-9


def _gallop(world: CollisionWorld, pts: np.ndarray, clearance_m: float) -> np.ndarray:
    """Greedy shortcuts for long polylines whose consecutive segments keep ``clearance_m``:
    from each kept vertex, the farthest vertex found by doubling the jump and then bisecting
    (O(log n) checks a step instead of O(n))."""
    n = len(pts)
    keep = [0]
    i = 0
    while i < n - 1:
        good, step = i + 1, 1
        while True:
            j = min(i + 2 * step, n - 1)
            if j <= good or not world.segment_keeps(pts[i], pts[j], clearance_m):
                bad = j if j > good else good
                break
            good, step = j, 2 * step
            if j == n - 1:
                bad = j
                break
        while bad - good > 1:
            mid = (good + bad) // 2
            if world.segment_keeps(pts[i], pts[mid], clearance_m):
                good = mid
            else:
                bad = mid
        keep.append(good)
        i = good
    return pts[keep]
