"""Where a mission's UOs will touch the map's obstacles: one warning line per UO whose
specified path meets an obstacle.

UOs are placed kinematically on their specified motion (executor/level2/uos.py) and go through
obstacles; the runtime reports those contacts as ``uo_contact`` events, never as the fleet's
collisions. This module tells a mission author so when the mission is loaded. Pure: it
returns strings and prints nothing (the CLI prints them). Uses the map's analytic geometry
(formats/maps.py) through shapely, imported only when a mission has UOs and obstacles.

The swept path of a UO is the segment ``position + velocity (t - t_spawn)`` for t from
``t_spawn`` to the mission's ``duration_s`` (a point for a UO at rest), or its waypoint
polyline up to the arc length it covers by ``duration_s`` at its speed; either clipped to
the map bounds. It *crosses* an obstacle where the UO's body touches it: the centre comes
closer to the obstacle than the UO's radius (exact distances). The reported point is the
first such centre position along the path: exact for circles and along polygon edges;
where a polygon's corner is touched first it lies on a buffer of :data:`LOCATE_QUAD_SEGS`
segments per quarter circle (off by at most sqrt(2 r delta), delta = 7.5e-5 r the
buffer's chord error: 1.2 % of the UO radius r, at a grazing touch).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from formats.mission import Mission, UOSpec

#: Segments per quarter circle of the buffers that locate a crossing point at a polygon's
#: corner (the decision is exact; chord error r (1 - cos(pi / 256)) = 7.5e-5 r;
#: tests/planner/test_uo_paths.py checks the points to 1e-3 m).
LOCATE_QUAD_SEGS = 64


def _path(u: UOSpec, duration_s: float, bounds):
    """The UO's swept centre path during the mission: (full, clipped) shapely geometries,
    ``clipped`` = ``full`` within ``bounds`` (xmin, ymin, xmax, ymax), possibly empty."""
    from shapely.geometry import LineString, Point, box
    from shapely.ops import substring

    horizon = float(duration_s) - float(u.t_spawn)
    if horizon < 0.0:
        return Point(), Point()                          # never appears during the mission
    if u.waypoints:
        pts = [tuple(map(float, p)) for p in u.waypoints]
        travel = float(u.speed or 0.0) * horizon
        line = LineString(pts) if len(pts) > 1 else None
        if line is None or travel <= 0.0 or line.length <= 0.0:
            full = Point(pts[0])
        else:
            full = substring(line, 0.0, min(travel, line.length))
    else:
        (x, y), (vx, vy) = u.position or (0.0, 0.0), u.velocity or (0.0, 0.0)
        x1, y1 = x + vx * horizon, y + vy * horizon
        full = Point(x, y) if (x1, y1) == (x, y) else LineString([(x, y), (x1, y1)])
    return full, full.intersection(box(*bounds))


def _obstacle_shape(ob):
    """(shapely geometry, extra distance) of a formats.maps obstacle: a circle as its centre
    point and radius (exact distances), a box / polygon as its polygon."""
    from shapely.geometry import Point, Polygon

    if getattr(ob, "kind", "") == "circle":
        return Point(float(ob.center[0]), float(ob.center[1])), float(ob.radius)
    return Polygon([tuple(map(float, v)) for v in ob.vertices]), 0.0


def _entries_on_circle(path, centre, reach: float) -> list[tuple[float, float]]:
    """Exact first points within ``reach`` [m] of ``centre`` on each segment (and point)
    of ``path``."""
    import shapely

    cx, cy = centre.x, centre.y
    out = []
    for piece in shapely.get_parts(path):
        c = shapely.get_coordinates(piece)
        if len(c) == 1:
            out.append((float(c[0, 0]), float(c[0, 1])))    # (within reach: checked by the caller)
            continue
        for (ax, ay), (bx, by) in zip(c[:-1], c[1:]):
            dx, dy, fx, fy = bx - ax, by - ay, ax - cx, ay - cy
            if fx * fx + fy * fy <= reach * reach:
                out.append((float(ax), float(ay)))
                break
            # |f + s d| = reach, smallest root in [0, 1]
            qa, qb, qc = dx * dx + dy * dy, 2.0 * (fx * dx + fy * dy), fx * fx + fy * fy - reach * reach
            disc = qb * qb - 4.0 * qa * qc
            if qa > 0.0 and disc >= 0.0:
                s = (-qb - math.sqrt(disc)) / (2.0 * qa)
                if 0.0 <= s <= 1.0:
                    out.append((float(ax + s * dx), float(ay + s * dy)))
                    break
    return out


def _first_point(full, path, shape, reach: float, circle: bool) -> tuple[float, tuple[float, float]]:
    """The first point along ``path`` (a part of ``full``) within ``reach`` [m] of
    ``shape``: (arc length along ``full`` [m], (x, y) [m]). Exact for a circle (``shape``
    its centre) and on a polygon's edges; near a polygon's corner the point lies on a
    :data:`LOCATE_QUAD_SEGS` buffer."""
    import shapely
    from shapely.geometry import Point
    from shapely.ops import nearest_points

    cands = _entries_on_circle(path, shape, reach) if circle else []
    if not circle:
        hit = path.intersection(shape.buffer(reach, quad_segs=LOCATE_QUAD_SEGS))
        cands = [tuple(c) for c in shapely.get_coordinates(hit)]
    if not cands:            # within reach of the exact shape, just outside its polygonal buffer
        cands = [nearest_points(path, shape)[0].coords[0]]
    along = (lambda c: full.project(Point(c))) if full.geom_type == "LineString" else (lambda c: 0.0)
    s, c = min((along(c), c) for c in cands)
    return s, (float(c[0]), float(c[1]))


def uo_crossings(mission: Mission) -> list[tuple[int, list[tuple[int, str, tuple[float, float]]]]]:
    """Obstacles the UOs' paths cross (see the module docstring).

    Parameters
    ----------
    mission : formats.mission.Mission.

    Returns
    -------
    list of (k, hits): k the index of the UO in ``mission.uos``, hits (in the order the UO
    meets them along its path) of (obstacle index in ``mission.map.obstacles``, obstacle
    kind, first point (x, y) [m] where the UO's body touches it); only UOs with a hit.
    """
    obstacles = tuple(mission.map.obstacles)
    if not mission.uos or not obstacles:
        return []
    shapes = [_obstacle_shape(ob) for ob in obstacles]
    out = []
    for k, u in enumerate(mission.uos):
        full, path = _path(u, mission.duration_s, mission.map.bounds)
        if path.is_empty:
            continue
        hits = []
        for j, (ob, (shape, extra)) in enumerate(zip(obstacles, shapes)):
            reach = float(u.radius) + extra
            if path.distance(shape) < reach:
                s, xy = _first_point(full, path, shape, reach, ob.kind == "circle")
                hits.append((s, j, ob.kind, xy))
        if hits:
            hits.sort()
            out.append((k, [(j, kind, xy) for _, j, kind, xy in hits]))
    return out


def uo_path_warnings(mission: Mission) -> tuple[str, ...]:
    """One warning line per UO whose path crosses a map obstacle, e.g. ``missions/x.yaml:
    uos[1]: path crosses obstacle 2 (box) at (12.3, 4.0); UO contacts are reported, not
    counted as collisions`` (further obstacles of the same path are listed after the first).

    Parameters
    ----------
    mission : formats.mission.Mission.

    Returns
    -------
    tuple of str (empty when every UO path is clear, or without UOs or obstacles).
    """
    lines = []
    for k, hits in uo_crossings(mission):
        j, kind, (x, y) = hits[0]
        more = ""
        if len(hits) > 1:
            more = " and " + ", ".join(f"obstacle {j2} ({k2})" for j2, k2, _ in hits[1:])
        lines.append(f"{mission.source}: uos[{k}]: path crosses obstacle {j} ({kind}) at "
                     f"({x:.1f}, {y:.1f}){more}; UO contacts are reported, not counted as "
                     f"collisions")
    return tuple(lines)
