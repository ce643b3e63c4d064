"""Mission files (docs/formats.md): fleet, formation, UOs, faults — typed, frozen, validated.

Parses once at the edge and resolves the map and hull files relative to the mission file. No
simulation here.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

from formats.environment import Comms, Environment, parse_comms, parse_environment
from formats.errors import InputError
from formats.hull import BUILTIN_HULLS, Hull, builtin_hull, load_hull
from formats.maps import Map, load_map
from formats.yamlio import Node, _kind, read_yaml

Point = tuple[float, float]

#: the documented defaults (docs/formats.md) for every vehicle key.
VEHICLE_DEFAULTS: dict[str, float] = {
    "radius": 0.3,
    "alert_radius": 1.5,
    "danger_radius": 0.8,
    "max_speed": 4.0,
    "max_accel": 3.0,
    "comm_range": 60.0,
    "sensing_range": 30.0,
}
#: the documented defaults of the vehicle keys that may be 0 (docs/formats.md): a linear drag
#: toward the water's velocity [1/s] (0: the current is a pure drift) and the mass [kg] that
#: turns the wind's force into an acceleration.
VEHICLE_PHYSICS_DEFAULTS: dict[str, float] = {
    "water_drag_per_s": 0.0,
    "mass_kg": 10.0,
}

#: The vehicle models by name (docs/formats.md, "Vehicles and formation"): ``point`` (the
#: default) and the built-in hulls; ``{file: <hull file>}`` names a hull file instead.
VEHICLE_MODELS = ("point",) + BUILTIN_HULLS
#: Tolerance [m, m/s, m/s^2] of the comparisons of a vessel's radius and limits with its hull's.
_HULL_TOL = 1e-6

CONTROLLERS = ("paper", "synthesized")
#: The avoidance policies formca ships (executor/level2/policy.py's registry decides which
#: names a run accepts; a policy added in its own module is selected by its name too).
AVOIDANCE_MODES = ("predictive", "paper", "none", "orca", "cbf")
_POLICY_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
FAULT_KINDS = ("breakdown", "runaway", "link_down", "leave", "join")

_EDGE_RE = re.compile(r"^\s*(\d+)\s*(<->|->|<-)\s*(\d+)\s*$")


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle. Radii [m]; ``max_speed`` [m/s]; ``max_accel`` [m/s^2]; ranges [m].
    ``start`` None means: its reference slot around the map's start, facing the first leg.
    ``model`` is "point" (``hull`` None) or, for a vessel, its hull's name; ``hull`` is then
    the vessel's :class:`~formats.hull.Hull` (``mass_kg`` is the hull's, and
    ``water_drag_per_s`` is 0: a vessel's damping is its hull's)."""

    id: int
    radius: float = VEHICLE_DEFAULTS["radius"]
    alert_radius: float = VEHICLE_DEFAULTS["alert_radius"]
    danger_radius: float = VEHICLE_DEFAULTS["danger_radius"]
    max_speed: float = VEHICLE_DEFAULTS["max_speed"]
    max_accel: float = VEHICLE_DEFAULTS["max_accel"]
    comm_range: float = VEHICLE_DEFAULTS["comm_range"]
    sensing_range: float = VEHICLE_DEFAULTS["sensing_range"]
    start: Point | None = None
    water_drag_per_s: float = VEHICLE_PHYSICS_DEFAULTS["water_drag_per_s"]
    mass_kg: float = VEHICLE_PHYSICS_DEFAULTS["mass_kg"]
    model: str = "point"
    hull: Hull | None = None


@dataclass(frozen=True)
class Formation:
    """Reference formation: ``reference`` maps vehicle id -> (x forward, y left) [m] in the
    formation frame; ``edges`` are (src, dst) pairs meaning dst reacts to src ("a->b");
    ``reference_vehicle`` is an id or "auto" (roles rules, formats/roles.py)."""

    reference: Mapping[int, Point]
    edges: tuple[tuple[int, int], ...]
    reference_vehicle: int | str
    topology_text: tuple[str, ...] = ()


@dataclass(frozen=True)
class UOSpec:
    """An unidentified object: constant ``velocity`` from ``position``, or ``waypoints``
    followed at ``speed``; appears at ``t_spawn`` [s]; ``drifting``: the current carries it
    as well (debris, a disabled boat)."""

    id: int
    t_spawn: float
    radius: float
    position: Point | None = None
    velocity: Point | None = None
    waypoints: tuple[Point, ...] = ()
    speed: float | None = None
    drifting: bool = False


@dataclass(frozen=True)
class FaultSpec:
    """A topology event at time ``t`` [s] (docs/formats.md):

    * ``breakdown`` of ``vehicle``: loses power and comms, coasts to rest, stays as an obstacle;
    * ``runaway`` of ``vehicle``: ignores its controller, moves at ``velocity`` for
      ``duration_s``, then is controlled again and rejoins;
    * ``link_down`` of ``link`` = (a, b): the link carries no messages from ``t`` on;
    * ``leave`` of ``vehicle`` (positive accept): it asks to leave, is removed from the
      topology and departs at ``velocity`` (default: it stops where it is);
    * ``join`` of ``vehicle`` (positive accept): the vehicle waits uncontrolled at its
      ``start`` until ``t``, then asks to join and is given its reference slot.
    """

    t: float
    kind: str
    vehicle: int | None = None
    velocity: Point | None = None
    duration_s: float | None = None
    link: tuple[int, int] | None = None


@dataclass(frozen=True)
class Mission:
    """A validated mission; ``map`` is already loaded (with the fleet's danger radius).
    :attr:`warnings` lists what is valid but worth telling (UO paths through obstacles)."""

    name: str
    map: Map
    vehicles: tuple[VehicleSpec, ...]
    formation: Formation
    duration_s: float = 120.0
    seed: int = 0
    reference_speed: float = 2.058
    uos: tuple[UOSpec, ...] = ()
    faults: tuple[FaultSpec, ...] = ()
    controller: str = "paper"
    avoidance: str = "predictive"
    sensor_noise_m: float = 0.0
    environment: Environment | None = None
    comms: Comms | None = None
    source: str = "<memory>"
    map_path: str = ""
    sha256: str = field(default="", compare=False)

    @property
    def ids(self) -> tuple[int, ...]:
        """Vehicle ids in array order (the order of ``vehicles``)."""
        return tuple(v.id for v in self.vehicles)

    def vehicle(self, vid: int) -> VehicleSpec:
        """The spec of one vehicle.

        Parameters
        ----------
        vid : int, the vehicle's id.

        Returns
        -------
        VehicleSpec.

        Raises
        ------
        KeyError
            If no vehicle has id ``vid``.
        """
        for v in self.vehicles:
            if v.id == vid:
                return v
        raise KeyError(vid)

    @property
    def max_danger_radius(self) -> float:
        return max(v.danger_radius for v in self.vehicles)

    @cached_property
    def warnings(self) -> tuple[str, ...]:
        """Findings that do not make the mission invalid, one line each naming the file and
        the key path: UOs whose path crosses a map obstacle (formats/uo_paths.py
        ``uo_path_warnings``). Computed on first use; the CLI prints them on stderr."""
        from formats.uo_paths import uo_path_warnings

        return uo_path_warnings(self)


def parse_edges(texts: list[str] | tuple[str, ...], node: Node | None = None) -> tuple[tuple[int, int], ...]:
    """``["1<->2", "2->3"]`` -> ``((1, 2), (2, 1), (2, 3))``; "a->b": b reacts to a.

    Parameters
    ----------
    texts : list or tuple of str, edges "a->b", "a<-b" or "a<->b" between two different ids
        (spaces allowed).
    node : Node of the list, so that errors name the file and key path (default None:
        errors are ValueError).

    Returns
    -------
    tuple of (src, dst) int pairs, in order of first appearance, each once.

    Raises
    ------
    InputError
        With ``node``, for an edge that does not parse or joins a vehicle to itself.
    ValueError
        The same, without ``node``.
    """
    edges: list[tuple[int, int]] = []
    for k, text in enumerate(texts):
        sub = node.child(k, text) if node is not None else None
        m = _EDGE_RE.match(text) if isinstance(text, str) else None
        if not m:
            msg = f"expected an edge like \"1<->2\" or \"1->2\", got {text!r}"
            if sub is not None:
                raise sub.fail(msg)
            raise ValueError(msg)
        a, op, b = int(m.group(1)), m.group(2), int(m.group(3))
        if a == b:
            msg = f"an edge needs two different vehicles, got {text!r}"
            if sub is not None:
                raise sub.fail(msg)
            raise ValueError(msg)
        pairs = {"->": [(a, b)], "<-": [(b, a)], "<->": [(a, b), (b, a)]}[op]
        for e in pairs:
            if e not in edges:
                edges.append(e)
    return tuple(edges)


def parse_link(text, node: Node, ids, *, two_way: bool = False,
               where: str = "") -> tuple[int, int]:
    """A link between two vehicles, ``"a<->b"`` (or, unless ``two_way``, ``"a->b"`` /
    ``"a<-b"``, naming the same link).

    Parameters
    ----------
    text : the value to parse (a str, else an error).
    node : Node the errors name.
    ids : the mission's vehicle ids.
    two_way : require the ``<->`` form (default False).
    where : words added to the parse error after the example (e.g. " as key").

    Returns
    -------
    (a, b) : int ids, a < b.

    Raises
    ------
    InputError
        For a text that is not a link, or a vehicle that is not in ``ids``.
    """
    try:
        edges = parse_edges([text]) if isinstance(text, str) else None
    except ValueError:
        edges = None
    if not edges or (two_way and "<->" not in text):
        raise node.fail(f"expected a link like \"1<->3\"{where}, got {text!r}")
    a, b = edges[0]
    for v in (a, b):
        if v not in ids:
            raise node.fail(f"vehicle {v} is not in vehicles")
    return min(a, b), max(a, b)


# --------------------------------------------------------------------------- loading

def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission file and the map it names (relative to the mission file).

    Parameters
    ----------
    path : str or Path, the mission YAML file.

    Returns
    -------
    Mission, its ``sha256`` the hex SHA-256 of the file's bytes; the map is checked against
        the fleet's largest danger radius.

    Raises
    ------
    InputError
        For anything wrong in the mission or its map, naming the file and key path.
    """
    path = Path(path)
    data = read_yaml(path)
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    return parse_mission(Node(data, str(path)), base_dir=path.parent, sha256=sha)


def parse_mission(root: Node, base_dir: Path = Path("."), sha256: str = "",
                  map_override: Map | None = None) -> Mission:
    """Validate a parsed mission document.

    Parameters
    ----------
    root : Node of the document's top level; its file becomes :attr:`Mission.source`.
    base_dir : Path the ``map:`` file name (and every other file the mission names: hull
        files, current grids) is relative to (default the current directory).
    sha256 : str, hex digest of the file stored as :attr:`Mission.sha256` (default "").
    map_override : Map to use instead of loading ``map:`` (default None: load it, checking
        start, goal and via against the fleet's largest danger radius).

    Returns
    -------
    Mission.

    Raises
    ------
    InputError
        For anything wrong in the mission or its map, naming the file and key path.
    """
    keys = root.mapping(
        required=("name", "map", "vehicles", "formation"),
        optional=("duration_s", "seed", "reference_speed", "vehicle_defaults", "uos",
                  "controller", "avoidance", "sensor_noise_m", "faults", "environment",
                  "comms"))
    name = keys["name"].string()
    map_rel = keys["map"].string()

    hulls: dict = {}  # the hulls loaded so far, by model name or file path
    defaults: dict = {**VEHICLE_DEFAULTS, **VEHICLE_PHYSICS_DEFAULTS}
    given_defaults: dict = {}
    default_nodes: dict[str, Node] = {}
    default_model: tuple[str, Hull | None] = ("point", None)
    if "vehicle_defaults" in keys:
        given_defaults, default_nodes = _vehicle_numbers(keys["vehicle_defaults"], allow_id=False,
                                                         base_dir=base_dir, hulls=hulls)
        default_model = given_defaults.pop("model", default_model)
        defaults.update(given_defaults)
    vnodes = keys["vehicles"].seq(min_len=1)
    vehicles: list[VehicleSpec] = []
    seen: set[int] = set()
    for vn in vnodes:
        vals, nodes = _vehicle_numbers(vn, allow_id=True, base_dir=base_dir, hulls=hulls)
        vid = vals.pop("id")
        if vid in seen:
            raise vn.child("id", vid).fail(f"duplicate vehicle id {vid}")
        seen.add(vid)
        start = vals.pop("start", None)
        model, hull = vals.pop("model", default_model)
        if hull is None:
            merged = {**defaults, **vals}
            vehicles.append(VehicleSpec(id=vid, start=start, **merged))
        else:
            merged = _vessel_numbers(vid, model, hull, vals, nodes, given_defaults, default_nodes,
                                     defaults_are_vessels=default_model[1] is not None)
            vehicles.append(VehicleSpec(id=vid, start=start, **merged, model=model, hull=hull))
    for v, vn in zip(vehicles, vnodes):
        if v.hull is not None:
            _check_vessel_radii(v, vn, given_defaults, vn.value)
            continue
        if v.danger_radius >= v.alert_radius:
            raise vn.fail(f"vehicle {v.id}: danger_radius {v.danger_radius:g} must be < "
                          f"alert_radius {v.alert_radius:g}")
        if v.radius > v.danger_radius:
            raise vn.fail(f"vehicle {v.id}: radius {v.radius:g} must be <= danger_radius "
                          f"{v.danger_radius:g}")

    formation = _parse_formation(keys["formation"], [v.id for v in vehicles])

    if map_override is not None:
        mp = map_override
        map_path = map_override.source
    else:
        map_file = (base_dir / map_rel)
        danger = max(v.danger_radius for v in vehicles)
        try:
            mp = load_map(map_file, danger_radius_m=danger)
        except InputError as exc:
            if exc.message == "file not found" and exc.file == str(map_file):
                raise keys["map"].fail(f"map file not found: {map_file}") from None
            raise
        map_path = str(map_file)

    uos = (tuple(_parse_uo(n) for n in keys["uos"].seq())
           if "uos" in keys and keys["uos"].value is not None else ())
    uo_ids = [u.id for u in uos]
    for k, u in enumerate(uos):
        if u.id in seen or uo_ids.count(u.id) > 1:
            raise keys["uos"].child(k, None).child("id", u.id).fail(f"id {u.id} is already used")
    faults = tuple(_parse_fault(n, set(seen)) for n in keys["faults"].seq()) \
        if "faults" in keys and keys["faults"].value is not None else ()

    mission = Mission(
        name=name, map=mp, vehicles=tuple(vehicles), formation=formation,
        duration_s=keys["duration_s"].number(positive=True) if "duration_s" in keys else 120.0,
        seed=keys["seed"].integer(nonneg=True) if "seed" in keys else 0,
        reference_speed=keys["reference_speed"].number(positive=True) if "reference_speed" in keys else 2.058,
        uos=uos, faults=faults,
        controller=keys["controller"].string(CONTROLLERS) if "controller" in keys else "paper",
        avoidance=_avoidance(keys["avoidance"]) if "avoidance" in keys else "predictive",
        sensor_noise_m=keys["sensor_noise_m"].number(nonneg=True) if "sensor_noise_m" in keys else 0.0,
        environment=(parse_environment(keys["environment"], base_dir)
                     if "environment" in keys else None),
        comms=parse_comms(keys["comms"], tuple(seen)) if "comms" in keys else None,
        source=root.file, map_path=map_path, sha256=sha256,
    )
    for v in vehicles:
        if v.hull is not None and mission.reference_speed > v.max_speed + _HULL_TOL:
            given = "reference_speed" in keys
            node = keys["reference_speed"] if given else root.child("reference_speed", None)
            raise node.fail(
                f"{_n(mission.reference_speed)} m/s{'' if given else ' (the default)'} exceeds "
                f"the max_speed {_n(v.max_speed)} m/s of vehicle {v.id} ({v.model}); the "
                f"reference speed must be one every vessel can reach")
    return mission


def _avoidance(node: Node) -> str:
    """An avoidance policy name: lower-case letters, digits and underscores."""
    name = node.string()
    if not _POLICY_NAME_RE.match(name):
        raise node.fail(f"must be a policy name such as {', '.join(AVOIDANCE_MODES)}, got {name!r}")
    return name


def _vehicle_numbers(node: Node, allow_id: bool, base_dir: Path,
                     hulls: dict) -> tuple[dict, dict[str, Node]]:
    """The keys given in a vehicle entry (or ``vehicle_defaults``): their values (``model`` as
    (name, Hull or None)) and their nodes."""
    optional = (list(VEHICLE_DEFAULTS) + list(VEHICLE_PHYSICS_DEFAULTS) + ["model"]
                + (["start"] if allow_id else []))
    keys = node.mapping(required=("id",) if allow_id else (), optional=optional)
    out: dict = {}
    if allow_id:
        out["id"] = keys["id"].integer(nonneg=True)
    for k in VEHICLE_DEFAULTS:
        if k in keys:
            out[k] = keys[k].number(positive=True)
    if "water_drag_per_s" in keys:
        out["water_drag_per_s"] = keys["water_drag_per_s"].number(nonneg=True)
    if "mass_kg" in keys:
        out["mass_kg"] = keys["mass_kg"].number(positive=True)
    if "start" in keys:
        x, y = keys["start"].point(2)
        out["start"] = (x, y)
    if "model" in keys:
        out["model"] = _vehicle_model(keys["model"], base_dir, hulls)
    return out, keys


def _vehicle_model(node: Node, base_dir: Path, hulls: dict) -> tuple[str, Hull | None]:
    """``model``: "point", a built-in hull's name, or ``{file: <hull file>}`` relative to
    ``base_dir``. Returns (model name, Hull or None); ``hulls`` caches the loaded hulls."""
    v = node.value
    if isinstance(v, str):
        if v == "point":
            return "point", None
        if v in BUILTIN_HULLS:
            if ("builtin", v) not in hulls:
                hulls[("builtin", v)] = builtin_hull(v)
            return v, hulls[("builtin", v)]
        raise node.fail(f"must be one of {', '.join(VEHICLE_MODELS)} or {{file: <hull file>}}, "
                        f"got {v!r}")
    if not isinstance(v, Mapping):
        raise node.fail(f"expected one of {', '.join(VEHICLE_MODELS)} or {{file: <hull file>}}, "
                        f"got {_kind(v)}")
    fnode = node.mapping(required=("file",))["file"]
    path = base_dir / fnode.string()
    key = ("file", str(path))
    if key not in hulls:
        if not path.is_file():
            raise fnode.fail(f"hull file not found: {path}")
        try:
            hull = load_hull(path)
        except InputError as exc:
            if exc.message == "file not found" and exc.file == str(path):
                raise fnode.fail(f"hull file not found: {path}") from None
            raise
        if hull.name == "point":
            raise fnode.fail(f"the hull in {path} is named 'point', the name of the point model; "
                             f"give it another name")
        hulls[key] = hull
    hull = hulls[key]
    return hull.name, hull


def _n(x: float) -> str:
    """A number in an error message, precise enough to compare with a hull's limits."""
    return f"{x:.7g}"


def _vessel_numbers(vid: int, model: str, hull: Hull, vals: dict, nodes: dict[str, Node],
                    given_defaults: dict, default_nodes: dict[str, Node],
                    defaults_are_vessels: bool) -> dict:
    """The VehicleSpec numbers of a vessel (docs/formats.md, "Vehicles and formation").

    ``radius``, ``max_speed`` and ``max_accel`` default to the hull's (the circumscribed
    radius, the full-thrust speed and acceleration), ``mass_kg`` is the hull's and
    ``water_drag_per_s`` is 0. A value given in the vehicle entry, or else in
    ``vehicle_defaults``, is checked against the hull: a radius below its circumscribed
    radius, a limit above the hull's, a non-zero ``water_drag_per_s`` or a different
    ``mass_kg`` is an error at the key that gave it. ``vehicle_defaults``' ``water_drag_per_s``
    and ``mass_kg`` apply to point vehicles only, unless ``vehicle_defaults`` names a vessel
    model itself (``defaults_are_vessels``).
    """
    out = {**VEHICLE_DEFAULTS, **VEHICLE_PHYSICS_DEFAULTS,
           "radius": hull.circumscribed_radius_m, "max_speed": hull.max_speed_mps,
           "max_accel": hull.max_accel_mps2, "water_drag_per_s": 0.0, "mass_kg": hull.mass_kg}
    given: dict[str, tuple[float, Node]] = {}
    for k in list(VEHICLE_DEFAULTS) + list(VEHICLE_PHYSICS_DEFAULTS):
        if k in vals:
            given[k] = (vals[k], nodes[k])
        elif k in given_defaults and (k in VEHICLE_DEFAULTS or defaults_are_vessels):
            given[k] = (given_defaults[k], default_nodes[k])
    who = f"vehicle {vid} ({model})"
    if "radius" in given:
        r, node = given["radius"]
        if r < hull.circumscribed_radius_m - _HULL_TOL:
            raise node.fail(f"{who}: radius {_n(r)} m is smaller than the hull's circumscribed "
                            f"radius {_n(hull.circumscribed_radius_m)} m")
    for k, lim, unit in (("max_speed", hull.max_speed_mps, "m/s"),
                         ("max_accel", hull.max_accel_mps2, "m/s^2")):
        if k in given:
            x, node = given[k]
            if x > lim + _HULL_TOL:
                raise node.fail(f"{who}: {k} {_n(x)} {unit} exceeds the hull's {_n(lim)} {unit} "
                                f"(a vessel may be limited below its hull, never above)")
    if "water_drag_per_s" in given:
        x, node = given["water_drag_per_s"]
        if x != 0.0:
            raise node.fail(f"{who}: water_drag_per_s applies to point vehicles only; a vessel's "
                            f"damping is its own (linear_damping in its hull file), got {_n(x)}")
        del given["water_drag_per_s"]
    if "mass_kg" in given:
        x, node = given["mass_kg"]
        if abs(x - hull.mass_kg) > 1e-9 * max(1.0, hull.mass_kg):
            raise node.fail(f"{who}: mass_kg {_n(x)} differs from the hull's mass_kg "
                            f"{_n(hull.mass_kg)}; a vessel's mass is its hull's")
        del given["mass_kg"]
    out.update({k: x for k, (x, _) in given.items()})
    return out


def _check_vessel_radii(v: VehicleSpec, vn: Node, given_defaults: dict, entry) -> None:
    """A vessel's ``radius < danger_radius < alert_radius`` (strictly), naming the vehicle."""
    def hint(k: str) -> str:
        explicit = (isinstance(entry, Mapping) and k in entry) or k in given_defaults
        return "" if explicit else f" (the default; give {k} for a vessel)"

    who = f"vehicle {v.id} ({v.model})"
    if not v.danger_radius > v.radius:
        raise vn.fail(f"{who}: danger_radius {_n(v.danger_radius)}{hint('danger_radius')} must "
                      f"be > radius {_n(v.radius)}")
    if not v.alert_radius > v.danger_radius:
        raise vn.fail(f"{who}: alert_radius {_n(v.alert_radius)}{hint('alert_radius')} must be "
                      f"> danger_radius {_n(v.danger_radius)}")


def _parse_formation(node: Node, ids: list[int]) -> Formation:
    keys = node.mapping(required=("reference", "topology"), optional=("reference_vehicle",))
    ref: dict[int, Point] = {}
    for vid, pn in keys["reference"].items():
        if isinstance(vid, bool) or not isinstance(vid, int):
            raise pn.fail(f"expected a vehicle id (integer) as key, got {vid!r}")
        if vid not in ids:
            raise pn.fail(f"vehicle {vid} is not in vehicles")
        x, y = pn.point(2)
        ref[vid] = (x, y)
    missing = [i for i in ids if i not in ref]
    if missing:
        raise keys["reference"].fail(f"no slot for vehicle(s) {', '.join(map(str, missing))}")
    pts = list(ref.items())
    for a in range(len(pts)):
        for b in range(a + 1, len(pts)):
            (ia, pa), (ib, pb) = pts[a], pts[b]
            if abs(pa[0] - pb[0]) < 1e-9 and abs(pa[1] - pb[1]) < 1e-9:
                raise keys["reference"].fail(f"vehicles {ia} and {ib} share the same slot")
    tnode = keys["topology"]
    texts = [n.string() for n in tnode.seq(min_len=1 if len(ids) > 1 else 0)]
    edges = parse_edges(texts, tnode)
    for a, b in edges:
        for v in (a, b):
            if v not in ids:
                raise tnode.fail(f"edge {a}->{b} names vehicle {v}, which is not in vehicles")
    rv: int | str = "auto"
    if "reference_vehicle" in keys:
        rn = keys["reference_vehicle"]
        if rn.value == "auto":
            rv = "auto"
        else:
            rv = rn.integer()
            if rv not in ids:
                raise rn.fail(f"vehicle {rv} is not in vehicles")
    return Formation(reference=dict(sorted(ref.items(), key=lambda kv: ids.index(kv[0]))),
                     edges=edges, reference_vehicle=rv, topology_text=tuple(texts))


def _parse_uo(node: Node) -> UOSpec:
    keys = node.mapping(required=("id", "t_spawn"),
                        optional=("position", "velocity", "waypoints", "speed", "radius",
                                  "drifting"))
    uid = keys["id"].integer(nonneg=True)
    drifting = keys["drifting"].boolean() if "drifting" in keys else False
    t_spawn = keys["t_spawn"].number(nonneg=True)
    radius = keys["radius"].number(positive=True) if "radius" in keys else 0.5
    if "waypoints" in keys:
        for k in ("position", "velocity"):
            if k in keys:
                raise keys[k].fail("give either waypoints + speed or position + velocity, not both")
        if "speed" not in keys:
            raise node.child("speed", None).fail("missing required key (waypoints need a speed)")
        wps = tuple(tuple(n.point(2)) for n in keys["waypoints"].seq(min_len=1))
        return UOSpec(id=uid, t_spawn=t_spawn, radius=radius, waypoints=wps,  # type: ignore[arg-type]
                      speed=keys["speed"].number(nonneg=True), drifting=drifting)
    if "position" not in keys:
        raise node.child("position", None).fail("missing required key (or give waypoints + speed)")
    if "speed" in keys:
        raise keys["speed"].fail("speed goes with waypoints; with position give a velocity")
    pos = tuple(keys["position"].point(2))
    vel = tuple(keys["velocity"].point(2)) if "velocity" in keys else (0.0, 0.0)
    return UOSpec(id=uid, t_spawn=t_spawn, radius=radius, position=pos, velocity=vel,  # type: ignore[arg-type]
                  drifting=drifting)


def _parse_fault(node: Node, ids: set[int]) -> FaultSpec:
    kind = node.kind(FAULT_KINDS)
    if kind == "link_down":
        keys = node.mapping(required=("t", "kind", "link"))
        ln = keys["link"]
        link = parse_link(ln.string() if isinstance(ln.value, str) else ln.value, ln, ids)
        return FaultSpec(t=keys["t"].number(nonneg=True), kind=kind, link=link)
    if kind == "runaway":
        keys = node.mapping(required=("t", "kind", "vehicle", "velocity", "duration_s"))
    elif kind == "leave":
        keys = node.mapping(required=("t", "kind", "vehicle"), optional=("velocity",))
    else:
        keys = node.mapping(required=("t", "kind", "vehicle"))
    vid = keys["vehicle"].integer()
    if vid not in ids:
        raise keys["vehicle"].fail(f"vehicle {vid} is not in vehicles")
    if kind == "runaway":
        vel = tuple(keys["velocity"].point(2))
        return FaultSpec(t=keys["t"].number(nonneg=True), kind=kind, vehicle=vid,
                         velocity=vel, duration_s=keys["duration_s"].number(positive=True))  # type: ignore[arg-type]
    if kind == "leave" and "velocity" in keys:
        return FaultSpec(t=keys["t"].number(nonneg=True), kind=kind, vehicle=vid,
                         velocity=tuple(keys["velocity"].point(2)))  # type: ignore[arg-type]
    return FaultSpec(t=keys["t"].number(nonneg=True), kind=kind, vehicle=vid)


# --------------------------------------------------------------------------- the paper fleet

#: The paper's fleet (Sec. IV-B, Fig. 7 A): robot 2 is the RV, 1 and 3 its neighbours.
PAPER_REFERENCE: dict[int, Point] = {1: (-3.0, 3.0), 2: (0.0, 0.0), 3: (-3.0, -3.0)}
PAPER_TOPOLOGY: tuple[str, ...] = ("1<->2", "2<->3", "1<->3")


def paper_mission(mp: Map) -> Mission:
    """The paper's 3-vehicle fleet and formation on a map (used by ``formca plan`` when
    no ``--mission`` is given). Must equal ``missions/paper.yaml`` (a test checks it).

    Parameters
    ----------
    mp : Map to fly on.

    Returns
    -------
    Mission with the default vehicles 1, 2, 3, :data:`PAPER_REFERENCE` and
        :data:`PAPER_TOPOLOGY`, RV 2.
    """
    return Mission(
        name="paper", map=mp,
        vehicles=tuple(VehicleSpec(id=i) for i in (1, 2, 3)),
        formation=Formation(reference=dict(PAPER_REFERENCE), edges=parse_edges(list(PAPER_TOPOLOGY)),
                            reference_vehicle=2, topology_text=PAPER_TOPOLOGY),
        duration_s=120.0, seed=0, reference_speed=2.058, source="<paper defaults>",
        map_path=mp.source)


def with_map(m: Mission, mp: Map) -> Mission:
    """A copy of a mission on another map.

    Parameters
    ----------
    m : Mission to copy.
    mp : Map to put it on (its ``source`` becomes :attr:`Mission.map_path`).

    Returns
    -------
    Mission.
    """
    return replace(m, map=mp, map_path=mp.source)
