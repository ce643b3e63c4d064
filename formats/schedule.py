"""The geometry schedule (docs/formats.md): data model, YAML read/write, and shape-at-s lookup.

Only the format and its semantics; building a schedule is planner/api.py's job.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formats.path import DEFAULT_CORNER_RADIUS_M, RoutePath
from formats.yamlio import Node, read_yaml

Point = tuple[float, float]

#: Default distance over which the formation blends from one shape to the next [m].
DEFAULT_TRANSITION_M = 6.0


@dataclass(frozen=True)
class Segment:
    """Hold ``formation`` (name) with ``offsets`` (id -> (x fwd, y left) [m]) for polyline
    arc length ``s`` in [s_start, s_end) [m]; the shape is blended in over the first
    ``transition_m`` of the segment. ``reason`` explains every non-reference segment."""

    s_start: float
    s_end: float
    formation: str
    offsets: Mapping[int, Point]
    reason: str | None = None


@dataclass(frozen=True)
class Validation:
    """What the planner's validation measured: ``min_clearance_m`` [m] is the smallest
    obstacle clearance beyond the danger radii of the nominal slots; ``closed_loop_min_clearance_m``
    [m] the same for the executor's closed loop flown without UOs (None: not validated,
    e.g. a schedule written before closed-loop validation existed)."""

    collision_free: bool
    min_clearance_m: float
    closed_loop_min_clearance_m: float | None = None


@dataclass(frozen=True)
class Schedule:
    """A geometry schedule. ``route`` (K, 2) planned waypoints [m]; ``length_m`` polyline
    length [m]; ``segments`` cover [0, length_m] without gaps, in order; ``corners`` the
    (radius, spiral length) [m] of every interior route point's corner (None: circular
    fillets of ``corner_radius_m`` everywhere)."""

    map_name: str
    map_sha256: str
    route: tuple[Point, ...]
    length_m: float
    segments: tuple[Segment, ...]
    validation: Validation
    transition_m: float = DEFAULT_TRANSITION_M
    corner_radius_m: float = DEFAULT_CORNER_RADIUS_M
    corners: tuple[tuple[float, float], ...] | None = None
    source: str = field(default="<memory>", compare=False)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(self.segments[0].offsets.keys())

    def path(self) -> RoutePath:
        """The smooth reference path both planner and executor follow.

        Returns
        -------
        RoutePath of :attr:`route` with :attr:`corners` (or fillets of :attr:`corner_radius_m`).
        """
        return RoutePath.build(np.asarray(self.route), self.corner_radius_m, self.corners)

    def segment_index(self, s) -> np.ndarray:
        """Index of the segment holding polyline arc length ``s`` (vectorised).

        Parameters
        ----------
        s : float or (...) float array [m], polyline arc length.

        Returns
        -------
        (...) int array, index into :attr:`segments` (clipped to 0..G-1 outside [0, length_m]).
        """
        starts = np.array([g.s_start for g in self.segments])
        return np.clip(np.searchsorted(starts, np.asarray(s, dtype=float), side="right") - 1,
                       0, len(self.segments) - 1)

    def offsets_array(self) -> np.ndarray:
        """Offsets of every segment.

        Returns
        -------
        (G, N, 2) float array [m], (x forward, y left) per segment and vehicle, vehicles in
            :attr:`ids` order.
        """
        ids = self.ids
        return np.array([[g.offsets[i] for i in ids] for g in self.segments], dtype=float)

    def offsets_at(self, s) -> np.ndarray:
        """Formation offsets (..., N, 2) [m] at polyline arc length ``s`` [m], blended from the
        previous segment's shape over ``transition_m`` after a switch with a smoothstep.

        Where that blend would bring two vehicles much closer than they are in either shape
        (a lane change across another lane), the along and the cross offsets move one after
        the other instead, each over half of ``transition_m`` (e.g. in a merge to single
        file, vehicles first fall back in their lanes, then close up): see
        :func:`blend_orders`.

        Parameters
        ----------
        s : float or (...) float array [m], polyline arc length.

        Returns
        -------
        (..., N, 2) float array [m], (x forward, y left) per vehicle in :attr:`ids` order.
        """
        s = np.asarray(s, dtype=float)
        g = self.segment_index(s)
        offs = self.offsets_array()
        starts = np.array([seg.s_start for seg in self.segments])
        cur = offs[g]
        prev = offs[np.maximum(g - 1, 0)]
        if self.transition_m <= 0:
            return cur
        u = np.clip((s - starts[g]) / self.transition_m, 0.0, 1.0)
        u = np.where(g == 0, 1.0, u)
        order = np.asarray(blend_orders(offs))[g]          # 0 together, 1 along first, 2 cross first
        first = np.clip(2.0 * u, 0.0, 1.0)
        second = np.clip(2.0 * u - 1.0, 0.0, 1.0)
        wa = np.select([order == 1, order == 2], [first, second], u)
        wc = np.select([order == 1, order == 2], [second, first], u)
        w = np.stack([_smoothstep(wa), _smoothstep(wc)], axis=-1)[..., None, :]
        return prev + (cur - prev) * w


def _smoothstep(u: np.ndarray) -> np.ndarray:
    return u * u * (3.0 - 2.0 * u)


#: Samples of a switch's blend at which the pair distances are compared (blend_orders).
_BLEND_SAMPLES = 33
#: A blend that brings a pair below this fraction of its distance in both shapes moves along
#: and cross one after the other (tests/core/test_path_schedule.py: a two-lane merge to
#: single file dips to 0.5, the paper triangle's squeeze to single file to 0.95).
_BLEND_CUT = 0.75


def blend_orders(offs: np.ndarray) -> tuple[int, ...]:
    """How each segment's switch blends from the previous shape.

    Together, unless that brings some pair closer than :data:`_BLEND_CUT` times its distance
    in both shapes (a vehicle cutting across another's lane); then the order whose closest
    pair keeps the largest share of that distance.

    Parameters
    ----------
    offs : (G, N, 2) float array [m], every segment's offsets (:meth:`Schedule.offsets_array`).

    Returns
    -------
    tuple of G ints, per segment: 0 along and cross together, 1 along first, 2 cross first
        (each over half the transition). The first segment, and every segment of a fleet of
        fewer than two vehicles, is 0.
    """
    out = [0]
    n = offs.shape[1]
    if n < 2:
        return tuple(0 for _ in offs)
    iu = np.triu_indices(n, 1)
    u = np.linspace(0.0, 1.0, _BLEND_SAMPLES)
    first, second = np.clip(2.0 * u, 0.0, 1.0), np.clip(2.0 * u - 1.0, 0.0, 1.0)
    weights = ((u, u), (first, second), (second, first))       # (along, cross) per order
    for k in range(1, len(offs)):
        a, b = offs[k - 1], offs[k]
        ends = np.minimum(np.hypot(*(a[iu[0]] - a[iu[1]]).T), np.hypot(*(b[iu[0]] - b[iu[1]]).T))
        share = []
        for wa, wc in weights:
            w = np.stack([wa, wc], axis=-1)[:, None, :]
            mid = a[None] + (b - a)[None] * w                  # (S, N, 2)
            d = np.hypot(*(mid[:, iu[0]] - mid[:, iu[1]]).transpose(2, 0, 1))
            share.append(float((d.min(axis=0) / np.maximum(ends, 1e-12)).min()))
        out.append(0 if share[0] >= _BLEND_CUT else int(np.argmax(share)))
    return tuple(out)


# ------------------------------------------------------------------------ YAML I/O

def schedule_to_dict(sch: Schedule) -> dict:
    """The schedule file's document (docs/formats.md) as plain data.

    Parameters
    ----------
    sch : Schedule to write.

    Returns
    -------
    dict with keys map, map_sha256, route, length_m, transition_m, corner_radius_m, corners
        (only when :attr:`Schedule.corners` is set), segments and validation, in that order;
        numbers rounded to 4 decimals. :attr:`Schedule.source` is not written.
    """
    def num(x: float) -> float:
        return float(round(float(x), 4))

    segs = []
    for g in sch.segments:
        d = {"s_start": num(g.s_start), "s_end": num(g.s_end), "formation": g.formation,
             "offsets": {int(i): [num(p[0]), num(p[1])] for i, p in g.offsets.items()}}
        if g.reason:
            d["reason"] = g.reason
        segs.append(d)
    out = {
        "map": sch.map_name,
        "map_sha256": sch.map_sha256,
        "route": [[num(x), num(y)] for x, y in sch.route],
        "length_m": num(sch.length_m),
        "transition_m": num(sch.transition_m),
        "corner_radius_m": num(sch.corner_radius_m),
    }
    if sch.corners is not None:
        out["corners"] = [[num(r), num(q)] for r, q in sch.corners]
    out["segments"] = segs
    val = {"collision_free": bool(sch.validation.collision_free),
           "min_clearance_m": num(sch.validation.min_clearance_m)}
    if sch.validation.closed_loop_min_clearance_m is not None:
        val["closed_loop_min_clearance_m"] = num(sch.validation.closed_loop_min_clearance_m)
    out["validation"] = val
    return out


def dump_schedule(sch: Schedule, path: str | Path | None = None) -> str:
    """Serialise to YAML text (deterministic bytes); write atomically to ``path`` if given.

    Parameters
    ----------
    sch : Schedule to write.
    path : str or Path of the file (its directories are created; default None: write
        nothing).

    Returns
    -------
    str, the YAML text.
    """
    import yaml

    text = yaml.safe_dump(schedule_to_dict(sch), sort_keys=False, default_flow_style=None, width=100)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return text


def load_schedule(path: str | Path) -> Schedule:
    """Load and validate a schedule file written by ``formca plan``.

    Parameters
    ----------
    path : str or Path, the schedule YAML file.

    Returns
    -------
    Schedule, its ``source`` the file name.

    Raises
    ------
    InputError
        For anything wrong, naming the file and the key path.
    """
    path = Path(path)
    return parse_schedule(Node(read_yaml(path), str(path)))


def parse_schedule(root: Node) -> Schedule:
    """Validate an already-parsed schedule document (see :func:`load_schedule`).

    Checks, besides types and keys: ``length_m`` matches the route, the segments follow
    without gaps from 0 to ``length_m``, and every segment has offsets for the same vehicles.

    Parameters
    ----------
    root : Node of the document's top level; its file becomes :attr:`Schedule.source`.

    Returns
    -------
    Schedule, offsets ordered as in the first segment.

    Raises
    ------
    InputError
        For anything wrong, naming the file and the key path.
    """
    keys = root.mapping(required=("map", "route", "length_m", "segments", "validation"),
                        optional=("map_sha256", "transition_m", "corner_radius_m", "corners"))
    route = tuple(tuple(n.point(2)) for n in keys["route"].seq(min_len=2))
    corners = None
    if "corners" in keys:
        cn = keys["corners"]
        items = cn.seq()
        if len(items) != len(route) - 2:
            raise cn.fail(f"must list one [radius_m, spiral_m] per interior route point "
                          f"({len(route) - 2}), got {len(items)}")
        pairs = []
        for it in items:
            r, q = (x.number(nonneg=True) for x in it.seq(2, 2))
            pairs.append((r, q))
        corners = tuple(pairs)
    length = keys["length_m"].number(positive=True)
    poly = float(np.sum(np.linalg.norm(np.diff(np.asarray(route), axis=0), axis=1)))
    if abs(poly - length) > max(0.01, 1e-4 * length):
        raise keys["length_m"].fail(f"is {length:g} but the route is {poly:.3f} m long")
    segs: list[Segment] = []
    ids: list[int] | None = None
    for k, sn in enumerate(keys["segments"].seq(min_len=1)):
        sk = sn.mapping(required=("s_start", "s_end", "formation", "offsets"), optional=("reason",))
        s0, s1 = sk["s_start"].number(), sk["s_end"].number()
        if s1 <= s0:
            raise sk["s_end"].fail(f"must be > s_start ({s0:g}), got {s1:g}")
        expected = 0.0 if k == 0 else segs[-1].s_end
        if not math.isclose(s0, expected, abs_tol=1e-6):
            raise sk["s_start"].fail(f"segments must follow without gaps: expected {expected:g}, got {s0:g}")
        offs: dict[int, Point] = {}
        for vid, pn in sk["offsets"].items():
            if isinstance(vid, bool) or not isinstance(vid, int):
                raise pn.fail(f"expected a vehicle id (integer) as key, got {vid!r}")
            x, y = pn.point(2)
            offs[vid] = (x, y)
        if ids is None:
            ids = list(offs)
        elif sorted(offs) != sorted(ids):
            raise sk["offsets"].fail(f"vehicles {sorted(offs)} differ from the first segment's {sorted(ids)}")
        offs = {i: offs[i] for i in ids}
        formation = sk["formation"].string()
        reason = sk["reason"].string() if "reason" in sk else None
        segs.append(Segment(s0, s1, formation, offs, reason))
    if not math.isclose(segs[-1].s_end, length, abs_tol=max(0.01, 1e-4 * length)):
        raise keys["segments"].fail(f"last segment ends at {segs[-1].s_end:g}, route length is {length:g}")
    vk = keys["validation"].mapping(required=("collision_free", "min_clearance_m"),
                                    optional=("closed_loop_min_clearance_m",))
    cf = vk["collision_free"].value
    if not isinstance(cf, bool):
        raise vk["collision_free"].fail("expected true or false")
    val = Validation(cf, vk["min_clearance_m"].number(),
                     vk["closed_loop_min_clearance_m"].number()
                     if "closed_loop_min_clearance_m" in vk else None)
    return Schedule(
        map_name=keys["map"].string(),
        map_sha256=keys["map_sha256"].string() if "map_sha256" in keys else "",
        route=route, length_m=length, segments=tuple(segs), validation=val,  # type: ignore[arg-type]
        transition_m=(keys["transition_m"].number(nonneg=True) if "transition_m" in keys
                      else DEFAULT_TRANSITION_M),
        corner_radius_m=(keys["corner_radius_m"].number(nonneg=True) if "corner_radius_m" in keys
                         else DEFAULT_CORNER_RADIUS_M),
        corners=corners, source=root.file)
