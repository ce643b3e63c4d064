"""The campaign package's only door into planner/ and executor/ internals.

Everything the campaign machinery needs from the mission model, the Level 1 planner and the
Level 2 runtime is imported here (lazily, inside the functions, so ``formca --help`` stays
light), so a change of package layout touches this one module.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

#: Width of the generated open-water map on each side of the route [m]: room for
#: targets to approach from the beam and for islands beside the route.
OPEN_WATER_HALF_WIDTH_M = 60.0

#: Margin of the generated open-water map before the start and after the goal [m].
OPEN_WATER_END_MARGIN_M = 60.0

#: The zones of a vehicle a campaign's vessel model turns into a vessel (:func:`with_model`)
#: [m]: those of missions/paper_otter.yaml, sized for the Otter (radius 1.14 m).
VESSEL_DANGER_RADIUS_M = 1.6
VESSEL_ALERT_RADIUS_M = 3.0


# ----------------------------------------------------------------------------- missions

def load_mission(path: str | Path):
    """A validated mission from a YAML file (formats.mission.load_mission).

    Parameters
    ----------
    path : str or Path, the mission file (the map it names is resolved relative to it).

    Returns
    -------
    formats.mission.Mission.
    """
    from formats.mission import load_mission as _load

    return _load(path)


def open_water_map(route_m: float, name: str = "open-water"):
    """A map without obstacles: a straight route along +x from (0, 0), bounds
    :data:`OPEN_WATER_END_MARGIN_M` beyond both ends and :data:`OPEN_WATER_HALF_WIDTH_M` to
    either side.

    Parameters
    ----------
    route_m : float [m], length of the route (the goal is at (route_m, 0)).
    name : str, the map's name (default "open-water").

    Returns
    -------
    formats.maps.Map, start (0, 0), goal (route_m, 0), no obstacles.
    """
    from formats.maps import Map

    L = float(route_m)
    return Map(name=name, bounds=(-OPEN_WATER_END_MARGIN_M, -OPEN_WATER_HALF_WIDTH_M,
                                  L + OPEN_WATER_END_MARGIN_M, OPEN_WATER_HALF_WIDTH_M),
               start=(0.0, 0.0), goal=(L, 0.0), obstacles=(), source=f"<open water {L:g} m>")


def default_base(route_m: float):
    """The paper's fleet (formats.mission.paper_mission) in open water (:func:`open_water_map`).

    Parameters
    ----------
    route_m : float [m], length of the open-water route.

    Returns
    -------
    formats.mission.Mission named "open-water", source "<campaign default base>".
    """
    from formats.mission import paper_mission

    m = paper_mission(open_water_map(route_m))
    return replace(m, name="open-water", source="<campaign default base>")


def with_islands(mp, islands):
    """A copy of map ``mp`` with extra circular obstacles ``islands``.

    Parameters
    ----------
    mp : formats.maps.Map, the map to extend.
    islands : sequence of (x, y, r) [m], circle centres and radii; may be empty.

    Returns
    -------
    formats.maps.Map named ``<mp.name>+islands``; ``mp`` itself when ``islands`` is empty.
    """
    from formats.maps import Circle

    if not islands:
        return mp
    extra = tuple(Circle(center=(float(x), float(y)), radius=float(r)) for x, y, r in islands)
    return replace(mp, obstacles=tuple(mp.obstacles) + extra, name=f"{mp.name}+islands")


def build_mission(base, name: str, *, duration_s: float | None = None, uos=None, faults=None,
                  islands=(), sensor_noise_m: float | None = None, environment: dict | None = None,
                  comms: dict | None = None, vehicle_keys: dict | None = None):
    """The mission of one encounter: ``base`` with the encounter's name, duration, UOs,
    faults, islands, sensor noise, environment, comms and vehicle keys (None keeps the base's
    own value).

    Parameters
    ----------
    base : formats.mission.Mission, the base mission.
    name : str, the mission's name (the encounter id).
    duration_s : float [s] or None, simulated duration.
    uos : list of dicts or None, constant-velocity UOs replacing the base's:
        [{"id", "t_spawn" [s], "position" [m], "velocity" [m/s], "radius" [m]}, ...].
    faults : list of dicts or None, faults replacing the base's:
        [{"t" [s], "kind", "vehicle"?, "velocity"? [m/s], "duration_s"? [s], "link"? (a, b)}, ...].
    islands : sequence of (x, y, r) [m], circles added to the base map (default none).
    sensor_noise_m : float [m] or None, sensor noise.
    environment, comms : dict or None, the mission's ``environment:`` / ``comms:`` sections as
        mission-file keys (docs/formats.md), replacing the base's.
    vehicle_keys : dict or None, vehicle keys (``water_drag_per_s``, ``mass_kg``) set on every
        point vehicle (a vessel keeps its hull's).

    Returns
    -------
    formats.mission.Mission.

    Raises
    ------
    InputError
        When the mission parser rejects ``environment``, ``comms`` or ``vehicle_keys``
        (:func:`with_mission_keys`).
    """
    from formats.mission import FaultSpec, UOSpec, with_map

    m = replace(base, name=name)
    if duration_s is not None:
        m = replace(m, duration_s=float(duration_s))
    if uos is not None:
        m = replace(m, uos=tuple(UOSpec(id=int(u["id"]), t_spawn=float(u["t_spawn"]),
                                        radius=float(u["radius"]),
                                        position=(float(u["position"][0]), float(u["position"][1])),
                                        velocity=(float(u["velocity"][0]), float(u["velocity"][1])))
                                  for u in uos))
    if faults is not None:
        fs = []
        for f in faults:
            vel = f.get("velocity")
            link = f.get("link")
            fs.append(FaultSpec(t=float(f["t"]), kind=str(f["kind"]),
                                vehicle=None if f.get("vehicle") is None else int(f["vehicle"]),
                                velocity=None if vel is None else (float(vel[0]), float(vel[1])),
                                duration_s=None if f.get("duration_s") is None else float(f["duration_s"]),
                                link=None if link is None else (int(link[0]), int(link[1]))))
        m = replace(m, faults=tuple(fs))
    if sensor_noise_m is not None:
        m = replace(m, sensor_noise_m=float(sensor_noise_m))
    if islands:
        m = with_map(m, with_islands(m.map, islands))
    if environment is not None or comms is not None or vehicle_keys:
        m = with_mission_keys(m, environment=environment, comms=comms, vehicle_keys=vehicle_keys)
    return m


def mission_document(mission) -> dict:
    """The mission-file document of ``mission``'s fleet: name, vehicles (id, start, the
    numeric keys of formats.mission.VEHICLE_DEFAULTS and, for a vessel, its ``model``),
    formation, and ``reference_speed`` when the fleet has a vessel (the parser checks it
    against every vessel's ``max_speed``); ``map`` is a placeholder (parse it with
    ``map_override``). A fleet of point vehicles gives the document it always gave.

    Parameters
    ----------
    mission : formats.mission.Mission.

    Returns
    -------
    dict, a document formats.mission.parse_mission accepts with ``map_override=mission.map``.
    """
    from formats.mission import VEHICLE_DEFAULTS

    vehicles = []
    for v in mission.vehicles:
        d: dict[str, Any] = {"id": int(v.id), **{k: float(getattr(v, k)) for k in VEHICLE_DEFAULTS}}
        if v.start is not None:
            d["start"] = [float(v.start[0]), float(v.start[1])]
        if v.hull is not None:
            d["model"] = _model_key(v)
        vehicles.append(d)
    f = mission.formation
    formation: dict[str, Any] = {
        "reference": {int(i): [float(p[0]), float(p[1])] for i, p in f.reference.items()},
        "topology": [f"{a}->{b}" for a, b in f.edges],
        "reference_vehicle": f.reference_vehicle}
    doc: dict[str, Any] = {"name": mission.name, "map": "<map of the mission>", "vehicles": vehicles,
                           "formation": formation}
    if any(v.hull is not None for v in mission.vehicles):
        doc["reference_speed"] = float(mission.reference_speed)
    return doc


def _model_key(v) -> Any:
    """A vessel's ``model`` as a mission-file value: the built-in hull's name, or
    ``{file: <absolute path of its hull file>}``."""
    if not v.hull.source:
        return str(v.model)
    return {"file": str(Path(v.hull.source).resolve())}


def vessel_radius_m(hull) -> float:
    """The radius a campaign gives a vessel of ``hull``: its circumscribed radius rounded up
    to 2 decimals (the Otter: 1.14 m).

    Parameters
    ----------
    hull : formats.hull.Hull.

    Returns
    -------
    float [m].
    """
    return math.ceil(hull.circumscribed_radius_m * 100.0 - 1e-9) / 100.0


def formation_scale(reference, spacing_m: float) -> float:
    """The uniform factor that brings the closest two slots of ``reference`` at least
    ``spacing_m`` apart: max(1, spacing_m / smallest pairwise slot distance) (1 with fewer
    than two slots).

    Parameters
    ----------
    reference : mapping vehicle id -> (x, y) [m], the formation's slots.
    spacing_m : float [m], the smallest distance wanted.

    Returns
    -------
    float, >= 1.
    """
    pts = np.array(list(reference.values()), float).reshape(-1, 2)
    if len(pts) < 2:
        return 1.0
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    dmin = float(np.min(d[np.triu_indices(len(pts), 1)]))
    return max(1.0, float(spacing_m) / dmin)


def with_model(mission, model: str):
    """``mission`` flown with vehicle model ``model`` (a campaign's ``models:`` entry).

    ``point``: ``mission`` itself. A hull (formats.hull.BUILTIN_HULLS): every point vehicle
    becomes a vessel of that hull with ``radius`` :func:`vessel_radius_m`, ``danger_radius``
    :data:`VESSEL_DANGER_RADIUS_M`, ``alert_radius`` :data:`VESSEL_ALERT_RADIUS_M`,
    ``max_speed`` / ``max_accel`` the smaller of its own and the hull's, the hull's mass and
    no water drag (the hull's damping is its own); its start, ranges and id stay. The
    formation's slots are scaled by :func:`formation_scale` so that any two are at least
    2 x ``alert_radius`` apart (the topology and reference vehicle stay). The UOs and faults
    are delayed by :func:`model_lag_s`, and the duration grows by twice it, so that the
    slower-ramping vessels meet every object where the points would have. Vehicles that are
    vessels already keep everything; a fleet of vessels only is ``mission`` itself. The
    map and everything else stay. The new fleet goes through the mission parser
    (formats.mission.parse_mission on :func:`mission_document`), so the vessel rules apply.

    Parameters
    ----------
    mission : formats.mission.Mission.
    model : str, "point" or a built-in hull's name.

    Returns
    -------
    formats.mission.Mission.

    Raises
    ------
    InputError
        When the parser rejects the vessel fleet (e.g. a reference speed above the hull's
        top speed); the file is ``<encounter NAME, model MODEL>``.
    ValueError
        For an unknown model name.
    """
    if model == "point":
        return mission
    from formats.hull import builtin_hull
    from formats.mission import parse_mission
    from formats.yamlio import Node

    hull = builtin_hull(model)
    convert = [v.hull is None for v in mission.vehicles]
    if not any(convert):
        return mission
    factor = formation_scale(mission.formation.reference, 2.0 * VESSEL_ALERT_RADIUS_M)
    reference = {int(i): (float(p[0]) * factor, float(p[1]) * factor)
                 for i, p in mission.formation.reference.items()}
    doc = mission_document(mission)
    radius = vessel_radius_m(hull)
    for v, d, c in zip(mission.vehicles, doc["vehicles"], convert):
        if c:
            d.update(model=model, radius=radius, danger_radius=VESSEL_DANGER_RADIUS_M,
                     alert_radius=VESSEL_ALERT_RADIUS_M,
                     max_speed=min(float(v.max_speed), hull.max_speed_mps),
                     max_accel=min(float(v.max_accel), hull.max_accel_mps2))
    doc["formation"]["reference"] = {i: [p[0], p[1]] for i, p in reference.items()}
    doc["reference_speed"] = float(mission.reference_speed)
    parsed = parse_mission(Node(doc, f"<encounter {mission.name}, model {model}>"),
                           map_override=mission.map)
    vehicles = tuple(pv if c else v for v, pv, c in zip(mission.vehicles, parsed.vehicles, convert))
    lag = model_lag_s(vehicles, float(mission.reference_speed))
    return replace(mission, vehicles=vehicles,
                   formation=replace(mission.formation, reference=reference),
                   uos=tuple(replace(u, t_spawn=float(u.t_spawn) + lag) for u in mission.uos),
                   faults=tuple(replace(f, t=float(f.t) + lag) for f in mission.faults),
                   duration_s=float(mission.duration_s) + 2.0 * lag)


def model_lag_s(vehicles, reference_speed: float) -> float:
    """How far [s] a fleet of ``vehicles`` runs behind a point fleet on the same route: half
    the difference of their start ramps (executor.vehicles.model.ramp_s; a smoothstep ramp
    of T puts the reference point T / 2 behind t = sigma / v). :func:`with_model` delays the
    UOs and faults by this and lengthens the run by twice it (the goal ramp), so every
    object meets the vessels where it would have met the points.

    Parameters
    ----------
    vehicles : formats.mission.VehicleSpec sequence. reference_speed : [m/s].

    Returns
    -------
    float [s] (0 for a fleet of point vehicles).
    """
    from executor.runtime import RuntimeConfig
    from executor.vehicles.model import model_of, ramp_s

    ease = RuntimeConfig.ease_s
    return 0.5 * (ramp_s([model_of(v) for v in vehicles], reference_speed, ease) - ease)


def with_mission_keys(mission, *, environment: dict | None = None, comms: dict | None = None,
                      vehicle_keys: dict | None = None):
    """``mission`` with an ``environment:`` and ``comms:`` section and vehicle keys, parsed
    by the mission parser (formats.mission.parse_mission on :func:`mission_document` plus
    these keys, on the mission's own map), so they are validated and defaulted as in a
    mission file. Everything else stays ``mission``'s.

    Parameters
    ----------
    mission : formats.mission.Mission.
    environment : dict or None, mission-file keys of ``environment:`` (None keeps the
        mission's).
    comms : dict or None, mission-file keys of ``comms:`` (None keeps the mission's).
    vehicle_keys : dict or None, vehicle keys (e.g. ``{"water_drag_per_s": 0.5}``) set on
        every point vehicle (None or empty keeps them; a vessel keeps its hull's).

    Returns
    -------
    formats.mission.Mission, its ``environment`` / ``comms`` the parsed sections, each point
    vehicle's fields named by ``vehicle_keys`` the parsed values.

    Raises
    ------
    InputError
        When the parser rejects a key or value (the file is ``<encounter NAME>``).
    """
    from formats.mission import parse_mission
    from formats.yamlio import Node

    doc = mission_document(mission)
    keys = dict(vehicle_keys or {})
    for v, d in zip(mission.vehicles, doc["vehicles"]):
        if v.hull is None:              # a vessel's drag and mass are its hull's
            d.update(keys)
    if environment is not None:
        doc["environment"] = environment
    if comms is not None:
        doc["comms"] = comms
    parsed = parse_mission(Node(doc, f"<encounter {mission.name}>"), map_override=mission.map)
    changes: dict[str, Any] = {}
    if environment is not None:
        changes["environment"] = parsed.environment
    if comms is not None:
        changes["comms"] = parsed.comms
    if keys:
        changes["vehicles"] = tuple(replace(v, **{k: getattr(pv, k) for k in keys})
                                    if v.hull is None else v
                                    for v, pv in zip(mission.vehicles, parsed.vehicles))
    return replace(mission, **changes)


def with_avoidance(mission, mode: str):
    """``mission`` with its ``avoidance:`` mode replaced.

    Parameters
    ----------
    mission : formats.mission.Mission.
    mode : str, one of formats.mission.AVOIDANCE_MODES.

    Returns
    -------
    formats.mission.Mission, a copy with ``avoidance = mode``.

    Raises
    ------
    ValueError
        For a mode not in AVOIDANCE_MODES.
    """
    from formats.mission import AVOIDANCE_MODES

    if mode not in AVOIDANCE_MODES:
        raise ValueError(f"unknown avoidance mode {mode!r}")
    return replace(mission, avoidance=mode)


def fleet(mission) -> dict[str, Any]:
    """What the generators need to know about a fleet.

    Parameters
    ----------
    mission : formats.mission.Mission.

    Returns
    -------
    dict with the keys:
    ids : tuple of int, vehicle ids in array order.
    rv : int, index in ``ids`` of the reference vehicle ("auto" resolved by the roles rules).
    edges : list of (a, b) int pairs, a < b, the undirected links, sorted.
    danger, radius : (N,) float arrays [m], danger radii and body radii.
    max_speed : (N,) float array [m/s], speed limits.
    reference : (N, 2) float array [m], reference slots relative to the RV (formation frame,
        x forward, y left).
    v_ref : float [m/s], the reference speed.
    """
    from formats.roles import select_reference_vehicle

    ids = tuple(mission.ids)
    rv_id = mission.formation.reference_vehicle
    if rv_id == "auto":
        rv_id = select_reference_vehicle(ids, mission.formation.edges)
    rv = ids.index(int(rv_id))
    ref = np.array([mission.formation.reference[i] for i in ids], float)
    links = sorted({(min(a, b), max(a, b)) for a, b in mission.formation.edges})
    return {"ids": ids, "rv": rv, "edges": links,
            "danger": np.array([v.danger_radius for v in mission.vehicles], float),
            "radius": np.array([v.radius for v in mission.vehicles], float),
            "max_speed": np.array([v.max_speed for v in mission.vehicles], float),
            "reference": ref - ref[rv], "v_ref": float(mission.reference_speed)}


# ----------------------------------------------------------------------------- planning

def plan(mission):
    """The geometry schedule of ``mission`` (Level 1 planner, the mission's own seed).

    Parameters
    ----------
    mission : formats.mission.Mission.

    Returns
    -------
    formats.schedule.Schedule.
    """
    from executor.runtime import plan_schedule

    return plan_schedule(mission, int(mission.seed))


def route_length_m(schedule) -> float:
    """Length of the smooth reference path the RV follows nominally.

    Parameters
    ----------
    schedule : formats.schedule.Schedule.

    Returns
    -------
    float [m], the length of ``schedule.path()``.
    """
    return float(schedule.path().length)


def nominal_plan(mission, schedule, duration_s: float | None = None):
    """The nominal formation the runtime flies for ``mission`` on ``schedule``
    (``executor.runtime.nominal_plan`` with its RuntimeConfig defaults, the assembly from
    the vehicles' starts included), on the control grid up to ``duration_s``.

    Parameters
    ----------
    mission : formats.mission.Mission.
    schedule : formats.schedule.Schedule of ``mission``.
    duration_s : float [s] or None, end of the control grid (default the mission's duration).

    Returns
    -------
    plan : planner.nominal.Plan, plan.t (K,) [s], plan.ref_p (K, 2) [m], plan.slot (K, N, 2)
        [m], plan.heading (K,) [rad]; the nominal position of vehicle row i at step k is
        ``plan.ref_p[k] + plan.slot[k, i]``.
    rv_index : int, row of the reference vehicle.
    """
    from executor.runtime import nominal_plan as runtime_plan

    duration = float(mission.duration_s if duration_s is None else duration_s)
    return runtime_plan(mission, schedule, duration), fleet(mission)["rv"]


def control_period_s() -> float:
    """The runtime's control period (RuntimeConfig: round(physics_hz / control_hz) physics steps).

    Returns
    -------
    float [s], round(physics_hz / control_hz) / physics_hz.
    """
    from executor.runtime import RuntimeConfig

    cfg = RuntimeConfig()
    return max(1, int(round(cfg.physics_hz / cfg.control_hz))) / cfg.physics_hz


def tracking_margin_m() -> float:
    """The planner's tracking margin beside the danger radius (planner.scheduling).

    Returns
    -------
    float [m], planner.scheduling.TRACKING_MARGIN_M.
    """
    from planner.scheduling import TRACKING_MARGIN_M

    return float(TRACKING_MARGIN_M)


# ----------------------------------------------------------------------------- running

def run(mission, schedule, out_dir: str | Path, **kwargs):
    """One headless production run (executor.runtime.run, no plots).

    Parameters
    ----------
    mission : formats.mission.Mission.
    schedule : formats.schedule.Schedule of ``mission``.
    out_dir : str or Path, the run's output directory (created).
    **kwargs : further keyword arguments of executor.runtime.run (``seed``, ``level2``, ...);
        ``plots`` defaults to False.

    Returns
    -------
    executor.runtime.Summary, also written to out_dir/summary.json.
    """
    from executor.runtime import run as _run

    kwargs.setdefault("plots", False)
    return _run(mission, schedule, out_dir=out_dir, **kwargs)


def rv_track_length_m(trajectory_csv: str | Path, vehicle_id: int) -> float:
    """Length of the logged path of ``vehicle_id`` in a trajectory.csv (rows of other
    objects, a torn last line and non-finite positions are skipped).

    Parameters
    ----------
    trajectory_csv : str or Path, a run's trajectory.csv (columns ``id``, ``kind``, ``x``, ``y``).
    vehicle_id : int, id of the vehicle.

    Returns
    -------
    float [m], the length of the polyline through its logged positions (0.0 with fewer than two).
    """
    xs: list[float] = []
    ys: list[float] = []
    key = str(int(vehicle_id))
    with open(trajectory_csv, encoding="utf-8") as f:
        header = f.readline().rstrip("\n").split(",")
        i_id, i_kind, i_x, i_y = (header.index(c) for c in ("id", "kind", "x", "y"))
        width = len(header)
        for line in f:
            parts = line.rstrip("\n").split(",")
            if len(parts) != width or parts[i_id] != key or parts[i_kind] != "vehicle":
                continue
            try:
                x, y = float(parts[i_x]), float(parts[i_y])
            except ValueError:
                continue
            if math.isfinite(x) and math.isfinite(y):
                xs.append(x)
                ys.append(y)
    if len(xs) < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(xs), np.diff(ys))))
