"""Formation shapes for any number of vehicles: lateral squeezes and longitudinal lane layouts.

Pure functions over offsets (id -> (x fwd, y left) [m]); no map, no route, no scheduling here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from planner.clearance import formation_width, longitudinal_extents, side_extents

Point = tuple[float, float]

#: Added to the largest alert radius to get the smallest allowed spacing between vehicles [m].
#: With the paper's alert radius 1.5 m this gives the 2 m spacings of Fig. 7 (B) and (C).
SPACING_MARGIN_M = 0.5

#: Step between successive lateral spacings tried, from the reference spacing down [m].
LATERAL_STEP_M = 0.5

#: Two offsets closer than this in y belong to the same lane [m].
LANE_TOL_M = 1e-6


@dataclass(frozen=True)
class Shape:
    """One formation geometry.

    Attributes
    ----------
    name : "reference", "lateral-<spacing>", "lanes-<L>" or "single-file".
    kind : "reference" | "lateral" | "longitudinal".
    offsets : id -> (x forward, y left) [m]; the reference vehicle keeps its reference slot.
    lanes : number of distinct lateral positions.
    spacing_m : smallest lateral gap between adjacent lanes (lateral shapes), or the lane and
        row spacing (longitudinal shapes) [m]; inf for a single lane.
    """

    name: str
    kind: str
    offsets: Mapping[int, Point]
    lanes: int
    spacing_m: float

    def array(self, ids: Sequence[int]) -> np.ndarray:
        """The offsets as an array in the order of ``ids``.

        Parameters
        ----------
        ids : sequence of int, vehicle ids (keys of ``offsets``).

        Returns
        -------
        (N, 2) float array [m], (x forward, y left) of each vehicle.
        """
        return np.array([self.offsets[i] for i in ids], dtype=float)

    def width(self, ids: Sequence[int], danger_radii: np.ndarray) -> float:
        """w_F, the formation width (:func:`planner.clearance.formation_width`).

        Parameters
        ----------
        ids : sequence of int, vehicle ids (keys of ``offsets``).
        danger_radii : (N,) float array [m], the vehicles' danger radii in ``ids`` order.

        Returns
        -------
        float [m], lateral extent of the shape including the danger radii.
        """
        return formation_width(self.array(ids), danger_radii)

    def extents(self, ids: Sequence[int], danger_radii: np.ndarray, rv: int
                ) -> tuple[float, float, float, float]:
        """Extents of the shape relative to the RV.

        Parameters
        ----------
        ids : sequence of int, vehicle ids (keys of ``offsets``).
        danger_radii : (N,) float array [m], the vehicles' danger radii in ``ids`` order.
        rv : int, id of the reference vehicle (one of ``ids``).

        Returns
        -------
        left, right, front, rear : float [m], all relative to the RV; left / right include
            danger radii, front / rear are vehicle centres (both >= 0).
        """
        a = self.array(ids)
        k = list(ids).index(rv)
        left, right = side_extents(a, danger_radii, k)
        front, rear = longitudinal_extents(a, k)
        return left, right, front, rear


def min_spacing_m(alert_radii: Sequence[float], margin_m: float = SPACING_MARGIN_M) -> float:
    """Smallest spacing that keeps every vehicle out of every other's alert area.

    Parameters
    ----------
    alert_radii : sequence of float [m], the vehicles' alert radii (not empty).
    margin_m : float [m], added to the largest alert radius (default ``SPACING_MARGIN_M``, 0.5).

    Returns
    -------
    float [m], the largest alert radius plus ``margin_m``.
    """
    return float(max(alert_radii)) + float(margin_m)


def lane_values(offsets: Mapping[int, Point]) -> np.ndarray:
    """Distinct lateral positions (lanes) of a shape.

    Parameters
    ----------
    offsets : mapping id -> (x forward, y left) [m].

    Returns
    -------
    (L,) float array [m], the distinct y values sorted left to right (y descending); y values
    within ``LANE_TOL_M`` of the previous lane join it.
    """
    ys = sorted((float(p[1]) for p in offsets.values()), reverse=True)
    lanes: list[float] = []
    for y in ys:
        if not lanes or lanes[-1] - y > LANE_TOL_M:
            lanes.append(y)
    return np.array(lanes)


def lateral_order(offsets: Mapping[int, Point]) -> list[int]:
    """Vehicle ids in lateral order.

    Parameters
    ----------
    offsets : mapping id -> (x forward, y left) [m].

    Returns
    -------
    list of int, ids left to right (y descending, rounded to ``LANE_TOL_M``), ties front to
    back (x descending), then by id.
    """
    return sorted(offsets, key=lambda i: (-round(offsets[i][1] / LANE_TOL_M) * LANE_TOL_M,
                                          -offsets[i][0], i))


def lateral_shapes(reference: Mapping[int, Point], rv: int, min_spacing: float,
                   step_m: float = LATERAL_STEP_M) -> list[Shape]:
    """Lateral squeezes of ``reference``, widest first.

    The y offsets are scaled about the reference vehicle (x kept) so that the smallest gap
    between adjacent lanes takes the values ``g0 - step, g0 - 2 step, ...`` down to
    ``min_spacing`` (always included), where ``g0`` is the reference's smallest lane gap.
    Empty when the reference has one lane or its lanes are already ``min_spacing`` apart.

    Parameters
    ----------
    reference : mapping id -> (x forward, y left) [m], the reference formation.
    rv : int, id of the reference vehicle (the centre of the scaling).
    min_spacing : float [m], smallest lane gap produced (:func:`min_spacing_m`).
    step_m : float [m], decrement between successive gaps (default ``LATERAL_STEP_M``, 0.5).

    Returns
    -------
    list of Shape of kind "lateral", named ``lateral-<gap>``, widest first.
    """
    lanes = lane_values(reference)
    if len(lanes) < 2:
        return []
    g0 = float(np.min(-np.diff(lanes)))
    if g0 <= min_spacing + 1e-9:
        return []
    gaps: list[float] = []
    g = g0 - step_m
    while g > min_spacing + 1e-9:
        gaps.append(g)
        g -= step_m
    gaps.append(min_spacing)
    y_rv = float(reference[rv][1])
    out = []
    for gap in gaps:
        k = gap / g0
        offs = {i: (float(p[0]), y_rv + k * (float(p[1]) - y_rv)) for i, p in reference.items()}
        out.append(Shape(name=f"lateral-{gap:.1f}", kind="lateral", offsets=offs,
                         lanes=len(lanes), spacing_m=gap))
    return out


def lane_shapes(reference: Mapping[int, Point], rv: int, lanes: int, spacing: float) -> list[Shape]:
    """Rearrangements of ``reference`` into ``lanes`` lanes (rows and lanes ``spacing`` apart).

    Lane assignment preserves the vehicles' lateral order (contiguous blocks of
    :func:`lateral_order`, block sizes differing by at most one; the larger blocks go to the
    outermost lanes, split between left and right so that the RV's lane is as central as
    possible, then as evenly as possible); inside a lane, rows follow the reference's
    longitudinal order (x descending), except that the RV is moved to the front row of its
    lane. Every lane's front row is level with the RV; the RV keeps its reference slot.

    When the RV's lane cannot be central (e.g. 3 vehicles in 2 lanes), the two equally
    central layouts are both returned, the one with more lanes left of the RV first, named
    ``lanes-L-left`` / ``lanes-L-right`` (the side the extra lanes are on); otherwise one
    shape named ``lanes-L`` (``single-file`` for one lane).

    Parameters
    ----------
    reference : mapping id -> (x forward, y left) [m], the reference formation.
    rv : int, id of the reference vehicle.
    lanes : int, number of lanes, 1..N (ValueError otherwise).
    spacing : float [m], distance between adjacent lanes and between rows.

    Returns
    -------
    list of Shape of kind "longitudinal" (one or two).
    """
    ids = list(reference)
    n = len(ids)
    if not 1 <= lanes <= n:
        raise ValueError(f"lanes must be in 1..{n}, got {lanes}")
    order = lateral_order(reference)
    r = order.index(rv)
    base, extra = divmod(n, lanes)
    options: list[tuple[float, float, int, list[int]]] = []
    for j in range(extra + 1):  # j extra vehicles in the leftmost lanes, the rest rightmost
        sizes = [base + (1 if (k < j or k >= lanes - (extra - j)) else 0) for k in range(lanes)]
        k_rv = int(np.searchsorted(np.cumsum(sizes), r, side="right"))
        options.append((abs(k_rv - (lanes - 1) / 2.0), abs(2 * j - extra), k_rv, sizes))
    best = min(o[0] for o in options)
    by_krv: dict[int, tuple[float, float, int, list[int]]] = {}
    for o in options:
        if o[0] <= best + 1e-12 and (o[2] not in by_krv or o[1] < by_krv[o[2]][1]):
            by_krv[o[2]] = o
    chosen = [by_krv[k] for k in sorted(by_krv, reverse=True)]  # more lanes left of the RV first
    out = []
    for _, _, k_rv, sizes in chosen:
        if lanes == 1:
            name = "single-file"
        elif len(chosen) == 1:
            name = f"lanes-{lanes}"
        else:
            name = f"lanes-{lanes}-{'left' if k_rv > (lanes - 1) / 2.0 else 'right'}"
        out.append(_layout(reference, rv, order, sizes, spacing, lanes, name))
    return out


def lane_shape(reference: Mapping[int, Point], rv: int, lanes: int, spacing: float) -> Shape:
    """The first of :func:`lane_shapes` (the layout with more lanes left of the RV on a tie).

    Parameters
    ----------
    reference : mapping id -> (x forward, y left) [m], the reference formation.
    rv : int, id of the reference vehicle.
    lanes : int, number of lanes, 1..N.
    spacing : float [m], distance between adjacent lanes and between rows.

    Returns
    -------
    Shape of kind "longitudinal".
    """
    return lane_shapes(reference, rv, lanes, spacing)[0]


def _layout(reference: Mapping[int, Point], rv: int, order: list[int], sizes: list[int],
            spacing: float, lanes: int, name: str) -> Shape:
    blocks: list[list[int]] = []
    pos = 0
    for size in sizes:
        blocks.append(order[pos:pos + size])
        pos += size
    k_rv = next(k for k, b in enumerate(blocks) if rv in b)
    x_rv, y_rv = float(reference[rv][0]), float(reference[rv][1])
    offs: dict[int, Point] = {}
    for k, block in enumerate(blocks):
        rows = sorted(block, key=lambda i: (-reference[i][0], order.index(i)))
        if rv in rows:
            rows.remove(rv)
            rows.insert(0, rv)
        y = y_rv + (k_rv - k) * spacing
        for row, i in enumerate(rows):
            offs[i] = (x_rv - row * spacing, y)
    offs = {i: offs[i] for i in reference}
    return Shape(name=name, kind="longitudinal", offsets=offs, lanes=lanes,
                 spacing_m=spacing if lanes > 1 else math.inf)


def candidate_shapes(reference: Mapping[int, Point], rv: int, min_spacing: float,
                     step_m: float = LATERAL_STEP_M) -> list[Shape]:
    """The reference, then its lateral squeezes (widest first), then longitudinal layouts with
    ``lanes(reference) - 1`` lanes down to a single file: the order in which Level 1 tries
    them (paper Sec. III-A step 4: lateral first, longitudinal only when that is not enough).
    Widths never increase along the list (the two variants of a lane count are equally wide).

    Parameters
    ----------
    reference : mapping id -> (x forward, y left) [m], the reference formation.
    rv : int, id of the reference vehicle.
    min_spacing : float [m], smallest lateral gap of the squeezes, and the lane and row
        spacing of the longitudinal layouts.
    step_m : float [m], decrement between successive lateral gaps (default ``LATERAL_STEP_M``, 0.5).

    Returns
    -------
    list of Shape, the reference first.
    """
    ref_lanes = len(lane_values(reference))
    gaps = -np.diff(lane_values(reference))
    ref = Shape(name="reference", kind="reference", offsets=dict(reference), lanes=ref_lanes,
                spacing_m=float(gaps.min()) if len(gaps) else math.inf)
    out = [ref, *lateral_shapes(reference, rv, min_spacing, step_m)]
    for lanes in range(min(ref_lanes - 1, len(reference)), 0, -1):
        out.extend(lane_shapes(reference, rv, lanes, min_spacing))
    return out


def pairwise_min_distance(offsets: np.ndarray) -> float:
    """Smallest distance between two offsets.

    Parameters
    ----------
    offsets : (N, 2) float array [m].

    Returns
    -------
    float [m], the smallest pairwise distance (inf for N < 2).
    """
    a = np.asarray(offsets, dtype=float)
    if len(a) < 2:
        return math.inf
    d = np.linalg.norm(a[:, None, :] - a[None, :, :], axis=-1)
    return float(d[np.triu_indices(len(a), 1)].min())
