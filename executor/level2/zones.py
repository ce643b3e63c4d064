"""Danger / alert / safe zones around vehicles, pairs within a radius, N-fold overlap counts.

Pure geometry in the plane (paper Sec. II-B) over the compiled pair search of
executor/level2/kernels.py (the one Level 2's reactions and evasion use); must not import
PyBullet or keep state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SAFE = 0
ALERT = 1
DANGER = 2


@dataclass(frozen=True)
class Pairs:
    """Index pairs (centre a, point b) closer than a per-centre radius.

    Attributes
    ----------
    a : (K,) int array, index into the centres.
    b : (K,) int array, index into the points.
    dist : (K,) float array [m], |points[b] - centres[a]|.
    """

    a: np.ndarray
    b: np.ndarray
    dist: np.ndarray

    def __len__(self) -> int:
        return int(self.a.shape[0])


def _as_radii(radius: float | np.ndarray, n: int) -> np.ndarray:
    r = np.asarray(radius, dtype=float)
    if r.ndim == 0:
        return np.full(n, float(r))
    if r.shape != (n,):
        raise ValueError(f"radius must be a scalar or shape ({n},), got {r.shape}")
    return r


def pairs_within(centres: np.ndarray, radius: float | np.ndarray, points: np.ndarray, *,
                 inclusive: bool = True) -> Pairs:
    """All (centre, point) pairs with |point - centre| <= radius of that centre.

    Parameters
    ----------
    centres : (N, 2) float array [m]
    radius : float or (N,) float array [m], one radius per centre (radii may differ).
    points : (M, 2) float array [m]
    inclusive : bool, ``<=`` (Algorithm 1 line 5: "if dist <= r_Vi") when True, ``<`` when
        False (a danger-area *entry* is strictly inside).

    Returns
    -------
    Pairs sorted by (a, b) (the compiled pair search, executor/level2/kernels.py
    ``find_pairs``). Self-pairs are not removed: callers that pass the same set as centres
    and points drop them (see ``drop_self``).
    """
    from executor.level2.kernels import find_pairs

    centres = np.asarray(centres, dtype=float)
    points = np.asarray(points, dtype=float)
    radii = _as_radii(radius, centres.shape[0])
    a, b, d = find_pairs(centres, points, radii)
    if not inclusive:
        keep = d < radii.take(a)
        a, b, d = a[keep], b[keep], d[keep]
    return Pairs(a, b, d)


def drop_self(p: Pairs, point_owner: np.ndarray) -> Pairs:
    """Remove pairs where point b belongs to centre a (a vehicle never senses itself).

    Parameters
    ----------
    p : Pairs (``pairs_within``'s output).
    point_owner : (M,) int array, the centre index each point belongs to, -1 for none.

    Returns
    -------
    Pairs, the others in their order.
    """
    owner = np.asarray(point_owner)
    keep = owner[p.b] != p.a
    return Pairs(p.a[keep], p.b[keep], p.dist[keep])


def classify(centres: np.ndarray, alert_radius: float | np.ndarray,
             danger_radius: float | np.ndarray, points: np.ndarray) -> np.ndarray:
    """Zone of every point with respect to every centre (paper Fig. 2).

    Parameters
    ----------
    centres : (N, 2) float array [m], vehicle positions.
    alert_radius, danger_radius : float or (N,) float arrays [m], r_Vi and r^d_Vi.
    points : (M, 2) float array [m].

    Returns
    -------
    (N, M) int8 array: DANGER (2) if |p - c| < r^d, ALERT (1) if r^d <= |p - c| <= r_V,
    SAFE (0) otherwise.
    """
    centres = np.asarray(centres, dtype=float)
    points = np.asarray(points, dtype=float)
    n = centres.shape[0]
    ra = _as_radii(alert_radius, n)
    rd = _as_radii(danger_radius, n)
    p = pairs_within(centres, np.maximum(ra, rd), points)
    z = np.full((n, points.shape[0]), SAFE, dtype=np.int8)
    alert = p.dist <= ra.take(p.a)
    z[p.a[alert], p.b[alert]] = ALERT
    danger = p.dist < rd.take(p.a)
    z[p.a[danger], p.b[danger]] = DANGER
    return z


def overlap_counts(points: np.ndarray, centres: np.ndarray,
                   alert_radius: float | np.ndarray) -> np.ndarray:
    """N-fold overlap: how many vehicles' alert areas contain each point (paper Fig. 3).

    An alert area here is the closed disc |p - c| <= r_Vi (the annulus plus the danger disc
    inside it: a point in a danger area is also alerting that vehicle).

    Parameters
    ----------
    points : (M, 2) float array [m]
    centres : (N, 2) float array [m]
    alert_radius : float or (N,) float array [m]

    Returns
    -------
    (M,) int array, 0 = safe for everyone, 1 = 1-fold, 2 = 2-fold, ...
    """
    pts = np.asarray(points, dtype=float)
    p = pairs_within(centres, alert_radius, pts)
    return np.bincount(p.b, minlength=pts.shape[0]).astype(int)


def danger_entries(p_vehicles: np.ndarray, danger_radius: float | np.ndarray,
                   p_objects: np.ndarray, *, object_owner: np.ndarray | None = None,
                   active: np.ndarray | None = None,
                   object_radius: float | np.ndarray = 0.0) -> Pairs:
    """Objects inside a controlled vehicle's danger area (must never happen).

    Parameters
    ----------
    p_vehicles : (N, 2) float array [m]
    danger_radius : float or (N,) float array [m]
    p_objects : (M, 2) float array [m], every other object (vehicles and UOs).
    object_owner : (M,) int array, vehicle index that object is (to skip itself), -1 = UO.
    active : (N,) bool array, only these vehicles' danger areas count (e.g. not discarded).
    object_radius : float or (M,) float array [m]; an object enters when its body does,
        i.e. centre distance < r^d_i + radius_j (0: centre points, the paper's figures).

    Returns
    -------
    Pairs (vehicle a, object b, centre distance) of violations.
    """
    from executor.level2.kernels import find_pairs

    pv = np.asarray(p_vehicles, dtype=float)
    po = np.asarray(p_objects, dtype=float)
    rd = _as_radii(danger_radius, pv.shape[0])
    orad = np.asarray(object_radius, dtype=float)
    orad = np.full(po.shape[0], float(orad)) if orad.ndim == 0 else orad
    a, b, d = find_pairs(pv, po, rd, orad, active=active, object_vehicle=object_owner)
    keep = d < rd.take(a) + orad.take(b)               # strictly inside (the search is <=)
    return Pairs(a[keep], b[keep], d[keep])
