"""The route-clearance promise, checked independently: the smooth path a schedule's vehicles
follow (the route with its corners) keeps the route clearance from every obstacle and the
map bounds, against the analytic distance (formats/maps.py).

Test support only: tests/conftest.py applies it to every plan a test makes in process.
"""

from __future__ import annotations

import numpy as np

#: Sample spacing [m] of the first pass; the lowest samples are then resampled 200 times
#: finer, twice (final spacing 0.25 um).
SPACING_M = 0.01


def _clearance(mp, path, sg: np.ndarray) -> np.ndarray:
    p = path.position(sg)
    xmin, ymin, xmax, ymax = mp.bounds
    d = np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - ymin, ymax - p[:, 1]])
    return np.minimum(d, mp.distance(p)) if mp.obstacles else d


def path_clearance_m(schedule, mp) -> float:
    """Smallest distance [m] of ``schedule``'s smooth path to the obstacles and the bounds of
    ``mp``: sampled every :data:`SPACING_M`, every sample within a spacing of the lowest
    resampled finer, and the result lowered by half the final spacing (the distance is
    1-Lipschitz along the path, so nothing lower is missed)."""
    path = schedule.path()
    n = max(2, int(np.ceil(path.length / SPACING_M)) + 1)
    sg = np.linspace(0.0, path.length, n)
    d = np.concatenate([_clearance(mp, path, sg[k:k + 20000]) for k in range(0, n, 20000)])
    h = path.length / (n - 1)
    low = float(d.min())
    centres = sg[_minima(d) & (d <= low + h)]
    for _ in range(2):
        u = np.linspace(-h, h, 401)
        x = np.clip(centres[:, None] + u[None, :], 0.0, path.length)
        f = _clearance(mp, path, x.ravel()).reshape(x.shape)
        low = min(low, float(f.min()))
        h = 2.0 * h / 400
        centres = x[np.arange(len(x)), np.argmin(f, axis=1)]
    return low - 0.5 * h


def _minima(d: np.ndarray) -> np.ndarray:
    """Samples that are local minima of ``d`` (K,), a plateau of equal minima kept at its
    two ends and its middle (the distance along a wall-parallel stretch is flat)."""
    lo = np.r_[True, d[1:] <= d[:-1]] & np.r_[d[:-1] <= d[1:], True]
    out = np.zeros_like(lo)
    k = 0
    idx = np.flatnonzero(lo)
    while k < len(idx):
        j = k
        while j + 1 < len(idx) and idx[j + 1] == idx[j] + 1:
            j += 1
        out[[idx[k], idx[(k + j) // 2], idx[j]]] = True
        k = j + 1
    return out
