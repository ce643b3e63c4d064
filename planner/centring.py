"""Centring a route leg toward the preferred clearance where there is room: a gap is passed
through its middle, a wall end rounded with room for the corner that follows.

Deterministic moves of route vertices, every segment checked in closed form
(planner/collision.py); no OMPL, no schedules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from formats.path import polyline_length
from planner.collision import CHECK_MARGIN_M, CollisionWorld
from planner.raster import across

#: Centring lengthens a leg by at most this factor. It binds on most maps (corridor seeds
#: 0..23 and maze.yaml): the mean room along the route (capped at the preferred clearance)
#: rises by 0.23 m at 2 %, 0.30 m at 3 %, 0.47 m at 5 %.
PREFERRED_LENGTH_RATIO = 1.03
#: A centring move is taken only when the moved vertex gains at least this much room [m]
#: (or reaches the preferred clearance), and the route passes that much farther from what
#: was closest (0.1 m changes the mean room on the bench of PREFERRED_LENGTH_RATIO by < 0.01 m).
CENTRE_MIN_GAIN_M = 0.05
#: Away from gaps, the segments a move changes must gain this much [m] (where they do not end
#: at a vertex a later move pushes): tests/planner/test_route_narrow.py::
#: test_straight_legs_beside_a_block_stay_straight (a kink 1.2 m after the start would gain
#: 0.08 m).
CENTRE_OPEN_GAIN_M = 0.25
#: ... and, away from gaps, when it lengthens the leg by at most this many metres per metre
#: of room gained (a turn of up to 60 deg pushed outward costs <= 1 m/m; 0.5 or 2 change
#: the mean room of that bench by < 0.02 m).
CENTRE_COST_RATIO = 1.0
#: A centring move replaces the vertices within CENTRE_SPAN_M [m] of the closest approach it
#: pushes from (the clusters corner cutting leaves at a corner, 0.2-0.3 m apart, move as
#: one); none is made within CENTRE_KEEP_OFF_M [m] of a start, via or goal point: Table V
#: on maps/paper.yaml stays straight (tests/planner/test_route.py::
#: test_paper_map_route_is_table_v: its leg into the via (81, 24) comes closest 0.63 m
#: before it).
CENTRE_SPAN_M = 0.5
CENTRE_KEEP_OFF_M = 1.0
#: Sweeps of each phase (gaps, then all) of the centring pass; it stops earlier when a sweep
#: moves nothing. Bench of PREFERRED_LENGTH_RATIO: mean room +0.288 m with 2 sweeps, +0.300
#: with 6, +0.302 with 10.
CENTRE_SWEEPS = 6
#: Trial push distances per move (evenly spread up to the preferred clearance or the gap's
#: middle), then golden-section steps around the best: the 8 m gap of
#: tests/planner/test_route_narrow.py::test_centring_passes_a_gap_in_the_middle is passed
#: within 0.2 m of its middle.
CENTRE_TRIALS = 8
CENTRE_REFINE_STEPS = 6
#: A vertex is dropped when the segment replacing it has at most this much less room [m]
#: than the least of the segments it replaces (the disc of
#: tests/planner/test_route.py::test_preferred_clearance_kept_when_cheap keeps 1.147 m of
#: its preferred 1.2 m).
CENTRE_MERGE_TOL_M = 0.01


@dataclass(frozen=True)
class _Way:
    """A direction (2,) to push a route vertex, how far [m], and whether it leads to the
    middle of a gap."""

    direction: np.ndarray
    reach: float
    to_middle: bool


@dataclass(frozen=True)
class _Move:
    """A centring move: replace the vertices ``lo..hi`` (none when lo > hi: insert before
    ``lo``) by ``point``; it lengthens the leg by ``cost`` [m] for ``gain`` [m] of room."""

    lo: int
    hi: int
    point: np.ndarray
    cost: float
    gain: float


class _Centring:
    """The centring pass of one leg (module docstring, step 6) toward ``target`` [m].

    The *room* of a point is its obstacle clearance, capped by its distance to the map bounds
    (the formation must fit inside them too) and at ``target``; a segment's room is the least
    over it (continuous). A move pushes one vertex -- inserted at a segment's closest
    approach, or the vertex there -- along the direction away from what is closest, to where
    its own room is largest, such that both segments at it keep their room and the required
    clearance; it is taken when the vertex gains CENTRE_MIN_GAIN_M of room (or reaches
    ``target``) and the leg stays within ``max_length`` [m].

    Sweeps first take only *gap* moves (the room along the push peaks below ``target``: the
    far side of a gap narrower than twice it; the vertex goes to the middle), then any.
    """

    def __init__(self, world: CollisionWorld, clearance_m: float, target: float,
                 max_length: float) -> None:
        self.world = world
        self.need = clearance_m + CHECK_MARGIN_M
        self.target = target
        self.bounds = world.map.bounds
        self.max_length = max_length
        self.length = 0.0

    def bound_gap(self, p: np.ndarray) -> float:
        x0, y0, x1, y1 = self.bounds
        return float(min(p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1]))

    def room(self, a: np.ndarray, b: np.ndarray) -> tuple[float, bool]:
        """(room [m], obstacle clearance >= the requirement) of segment a-b (a point if a is b)."""
        d = self.world.segment_clearance(a, b)
        return min(d, self.bound_gap(a), self.bound_gap(b), self.target), d >= self.need

    def closest(self, a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, list[_Way]]:
        """(room, closest point on a-b, what is closest to it (2,), the ways to push it):
        away from what is closest, and toward the middle of the gap there (if it is
        narrower than twice the target and the point is on its inner side)."""
        d, p, q = self.world.segment_nearest(a, b)
        ga, gb = self.bound_gap(a), self.bound_gap(b)
        x0, y0, x1, y1 = self.bounds
        if min(ga, gb) < d:
            p = a if ga <= gb else b
            sides = [(p[0] - x0, (1.0, 0.0)), (x1 - p[0], (-1.0, 0.0)),
                     (p[1] - y0, (0.0, 1.0)), (y1 - p[1], (0.0, -1.0))]
            room = min(ga, gb, self.target)
            gap, inward = min(sides, key=lambda s: s[0])
            foot = p - gap * np.array(inward)
            return room, p, foot, [_Way(np.array(inward), self.target - room, False)]
        room = min(d, self.target)
        away = p - q
        n = float(np.hypot(*away))
        if not n > 0:
            return room, p, q, []
        ways = [_Way(away / n, self.target - room, False)]
        w, q2, _ = across(self.world, q)
        if w < 2.0 * self.target and float(np.dot(p - q, q2 - q)) >= 0.0:
            to_mid = (q + q2) / 2.0 - p
            dist = float(np.hypot(*to_mid))
            if dist > 1e-6:
                ways.insert(0, _Way(to_mid / dist, dist, True))
        return room, p, q, ways

    def run(self, pts: np.ndarray) -> np.ndarray:
        p = [np.asarray(v, dtype=float).copy() for v in pts]
        self.length = polyline_length(pts)
        cap = 4 * len(p) + 16  # vertices at most
        for gaps_only in (True, False):
            for _sweep in range(CENTRE_SWEEPS):
                moves = [m for i in range(len(p) - 1)
                         if (m := self._move(p, i, gaps_only)) is not None]
                # cheapest first (length per room gained), one move per stretch of the leg
                moves.sort(key=lambda m: (m.cost / m.gain, m.lo))
                taken: list[_Move] = []
                for m in moves:
                    if self.length + m.cost > self.max_length:
                        continue
                    if any(m.lo - 1 <= t.hi + 1 and t.lo - 1 <= m.hi + 1 for t in taken):
                        continue  # shares a segment with a move taken in this sweep
                    if m.lo > m.hi and len(p) + sum(t.lo > t.hi for t in taken) >= cap:
                        continue
                    taken.append(m)
                    self.length += m.cost
                if not taken:
                    break
                for m in sorted(taken, key=lambda m: -m.lo):
                    p[m.lo:m.hi + 1] = [m.point]
        return self._merge(p)

    def _move(self, p: list[np.ndarray], i: int, gaps_only: bool) -> _Move | None:
        """The move for segment i (p[i]-p[i+1]), or None: it replaces the vertices within
        CENTRE_SPAN_M of the segment's closest approach (none: a vertex is inserted) by one
        vertex pushed from there."""
        d, near, obs, ways = self.closest(p[i], p[i + 1])
        if d >= self.target - 1e-9 or not ways:
            return None
        if min(_dist(p[0], near), _dist(p[-1], near)) < CENTRE_KEEP_OFF_M:
            return None  # start, via and goal points stay, and nothing is put beside them
        lo, hi = i + 1, i  # the span p[lo..hi] to replace (empty when lo > hi)
        while lo - 1 >= 1 and _dist(p[lo - 1], near) < CENTRE_SPAN_M:
            lo -= 1
        while hi + 1 <= len(p) - 2 and _dist(p[hi + 1], near) < CENTRE_SPAN_M:
            hi += 1
        a, c = p[lo - 1], p[hi + 1]
        chain = p[lo - 1:hi + 2]
        old = min(self.room(chain[k], chain[k + 1])[0] for k in range(len(chain) - 1))
        before = sum(_dist(chain[k], chain[k + 1]) for k in range(len(chain) - 1))
        found = self._push(a, near, c, obs, ways, d, old, before, gaps_only)
        if found is None:
            return None
        q, room, to_middle = found
        # the chain must gain room (CENTRE_OPEN_GAIN_M away from gaps); where one of its new
        # segments gains less, that must be at a vertex a later move can push (not a start,
        # via or goal point)
        need = min(old + (CENTRE_MIN_GAIN_M if to_middle else CENTRE_OPEN_GAIN_M),
                   self.target - CENTRE_MIN_GAIN_M)
        for end, fixed, seg in ((a, lo - 1 == 0, (a, q)), (c, hi + 1 == len(p) - 1, (q, c))):
            r_seg, at, _ = self.world.segment_nearest(*seg)
            if min(r_seg, self.target) < need - 1e-9 and (fixed or _dist(at, end) > CENTRE_SPAN_M):
                return None
        return _Move(lo, hi, q, _dist(a, q) + _dist(q, c) - before, room - d)

    def _push(self, a: np.ndarray, v: np.ndarray, c: np.ndarray, obs: np.ndarray, ways: list[_Way],
              start: float, old: float, before: float, gaps_only: bool
              ) -> tuple[np.ndarray, float, bool] | None:
        """The point v (of room ``start``, ``obs`` closest to it) moved along one of ``ways``
        to where its room is largest, as the vertex of a-v'-c replacing a chain ``before`` [m]
        long of least room ``old``. Both new segments keep ``old`` and the required clearance,
        pass CENTRE_MIN_GAIN_M farther from ``obs`` (or at ``target``), the leg keeps its
        length cap and the move costs at most CENTRE_COST_RATIO metres per metre of room the
        point gains. Returns (v', its room, whether it went toward a gap's middle), or None
        when no such move gains CENTRE_MIN_GAIN_M (or reaches the target).
        With ``gaps_only``, only ways into the middle of a gap: toward its middle, or a push
        whose room peaks below the target."""
        x0, y0, x1, y1 = self.bounds
        spare = self.max_length - self.length + before
        best, best_s, best_mid = v, -math.inf, False

        for way in ways:
            def moved(delta: float, way: _Way = way) -> np.ndarray:
                q = v + delta * way.direction
                return np.array([min(max(q[0], x0), x1), min(max(q[1], y0), y1)])

            trials = [way.reach * (k + 1) / CENTRE_TRIALS for k in range(CENTRE_TRIALS)]
            here = [self.room(q, q)[0] for q in map(moved, trials)]
            if gaps_only and not way.to_middle:
                peak = int(np.argmax(here))
                if here[peak] >= self.target - 1e-9 or peak == len(here) - 1:
                    continue

            def score(delta: float, room_here: float | None = None,
                      moved: Any = moved, way: _Way = way) -> float:
                q = moved(delta)
                r = self.room(q, q)[0] if room_here is None else room_here
                after = _dist(a, q) + _dist(q, c)
                if (r <= start + 1e-9 or after > spare
                        or (not way.to_middle and after - before > CENTRE_COST_RATIO * (r - start))):
                    return -math.inf
                away = min(_point_segment_distance(obs, a, q), _point_segment_distance(obs, q, c))
                if away < min(start + CENTRE_MIN_GAIN_M, self.target) - 1e-9:
                    return -math.inf
                (r1, ok1), (r2, ok2) = self.room(a, q), self.room(q, c)
                if not (ok1 and ok2) or r1 < old - 1e-9 or r2 < old - 1e-9:
                    return -math.inf
                return r

            scores = [score(x, h) for x, h in zip(trials, here)]
            k = int(np.argmax(scores))
            if scores[k] == -math.inf:
                continue
            at, at_s = trials[k], scores[k]
            # golden section around the best trial
            lo = trials[k - 1] if k > 0 else 0.0
            hi = trials[k + 1] if k + 1 < len(trials) else trials[k]
            g = (math.sqrt(5.0) - 1.0) / 2.0
            u1, u2 = hi - g * (hi - lo), lo + g * (hi - lo)
            s1, s2 = score(u1), score(u2)
            for _k in range(CENTRE_REFINE_STEPS):
                if s1 >= s2:
                    hi, u2, s2 = u2, u1, s1
                    u1 = hi - g * (hi - lo)
                    s1 = score(u1)
                else:
                    lo, u1, s1 = u1, u2, s2
                    u2 = lo + g * (hi - lo)
                    s2 = score(u2)
            for x, sc in ((u1, s1), (u2, s2)):
                if sc > at_s + 1e-9:
                    at, at_s = x, sc
            if at_s > best_s + 1e-9:
                best, best_s, best_mid = moved(at), at_s, way.to_middle
        if best_s == -math.inf or (best_s - start < CENTRE_MIN_GAIN_M and best_s < self.target - 1e-9):
            return None
        return best, best_s, best_mid

    def _merge(self, p: list[np.ndarray]) -> np.ndarray:
        """Drop the vertices whose removal costs at most CENTRE_MERGE_TOL_M of room (against
        the segments of ``p`` the new one replaces)."""
        rooms = [self.room(p[k], p[k + 1])[0] for k in range(len(p) - 1)]
        out = [p[0]]
        spanned = math.inf  # least room of the segments of p from out[-1] to p[k]
        for k in range(1, len(p) - 1):
            spanned = min(spanned, rooms[k - 1])
            r, ok = self.room(out[-1], p[k + 1])
            if ok and r >= min(spanned, rooms[k]) - CENTRE_MERGE_TOL_M:
                continue
            out.append(p[k])
            spanned = math.inf
        out.append(p[-1])
        return np.array(out)


def _dist(a: np.ndarray, b: np.ndarray) -> float:
    return math.hypot(float(b[0] - a[0]), float(b[1] - a[1]))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    dx, dy = float(b[0] - a[0]), float(b[1] - a[1])
    dd = dx * dx + dy * dy
    t = ((float(p[0]) - float(a[0])) * dx + (float(p[1]) - float(a[1])) * dy) / dd if dd > 0 else 0.0
    t = min(max(t, 0.0), 1.0)
    return math.hypot(float(p[0]) - float(a[0]) - t * dx, float(p[1]) - float(a[1]) - t * dy)


def centre_leg(world: CollisionWorld, leg: np.ndarray, clearance_m: float, pref: float) -> np.ndarray:
    """The leg centred toward the preferred clearance (planner/route.py module docstring,
    step 6), at most PREFERRED_LENGTH_RATIO longer.

    Parameters
    ----------
    world : CollisionWorld, the map's obstacles and bounds.
    leg : (K, 2) float array [m], the leg's points; every segment keeps ``clearance_m``.
    clearance_m : float [m], the clearance every segment must keep (plus ``CHECK_MARGIN_M``).
    pref : float [m], the preferred clearance (the room a move aims for).

    Returns
    -------
    (K', 2) float array [m], the centred leg with the same ends.
    """
    limit = PREFERRED_LENGTH_RATIO * polyline_length(leg)
    return _Centring(world, clearance_m, pref, limit).run(leg)
