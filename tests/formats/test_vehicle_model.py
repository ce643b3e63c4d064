"""The ``model`` key of a vehicle (docs/formats.md, "Vehicles and formation") and hull files
("Hull files"): the point default unchanged, the Otter's defaults, hull files relative to
the mission, and one one-line InputError per rule, naming the file and the key path."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import yaml

from formats.errors import InputError
from formats.hull import BUILTIN_HULLS, HULL_DIR, Hull, builtin_hull, load_hull
from formats.mission import VEHICLE_DEFAULTS, VEHICLE_PHYSICS_DEFAULTS, VehicleSpec, load_mission
from tests.harness import key_paths

OTTER = builtin_hull("otter")
OTTER_RAW = yaml.safe_load((HULL_DIR / "otter.yaml").read_text())
#: radii a vessel needs around the Otter (radius 1.1365 m)
VESSEL_RADII = {"danger_radius": 1.6, "alert_radius": 2.5}

MAP = {"name": "open", "bounds": [0, 0, 100, 100], "start": [10, 10], "goal": [90, 90]}
BASE = {
    "name": "m", "map": "map.yaml",
    "vehicles": [{"id": 1, "start": [10, 13]}, {"id": 2}, {"id": 3}],
    "formation": {"reference": {1: [-3, 3], 2: [0, 0], 3: [-3, -3]},
                  "topology": ["1<->2", "2->3", "1<->3"], "reference_vehicle": 2},
}


def write_mission(tmp_path: Path, doc: dict, name: str = "mission.yaml") -> Path:
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(MAP))
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return p


def mission_doc(defaults: dict | None = None, vehicles: dict | None = None, **top) -> dict:
    """BASE with ``vehicle_defaults`` (if given), per-vehicle keys ``{id: {key: value}}``
    merged into the vehicle entries, and top-level keys."""
    doc = copy.deepcopy(BASE)
    if defaults is not None:
        doc["vehicle_defaults"] = defaults
    for v in doc["vehicles"]:
        v.update((vehicles or {}).get(v["id"], {}))
    doc.update(top)
    return doc


def load(tmp_path: Path, defaults: dict | None = None, vehicles: dict | None = None, **top):
    return load_mission(write_mission(tmp_path, mission_doc(defaults, vehicles, **top)))


def fails(tmp_path: Path, key: str, *needles: str, defaults: dict | None = None,
          vehicles: dict | None = None, file: Path | None = None, **top) -> InputError:
    """Load the mission, expect an InputError at ``key`` in ``file`` (default the mission)
    whose one line contains every needle."""
    path = write_mission(tmp_path, mission_doc(defaults, vehicles, **top))
    with pytest.raises(InputError) as ei:
        load_mission(path)
    exc = ei.value
    line = str(exc)
    assert "\n" not in line, line
    assert exc.file == str(file or path), line
    assert exc.key_path == key, line
    assert line.startswith(f"{exc.file}: {key}: "), line
    for n in needles:
        assert n in line, (n, line)
    assert exc.exit_code == 2
    return exc


def write_hull(path: Path, **changes) -> Path:
    """A copy of the built-in Otter's file with top-level keys changed (None deletes)."""
    raw = copy.deepcopy(OTTER_RAW)
    for k, v in changes.items():
        if v is None:
            del raw[k]
        else:
            raw[k] = v
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(raw))
    return path


# ----------------------------------------------------------------------------- defaults

def test_a_mission_without_model_is_unchanged(tmp_path):
    m = load(tmp_path, vehicles={2: {"max_speed": 5}})
    for v in m.vehicles:
        assert (v.model, v.hull) == ("point", None)
        assert v.radius == VEHICLE_DEFAULTS["radius"] == 0.3
        assert v.max_accel == VEHICLE_DEFAULTS["max_accel"] == 3.0
        assert v.mass_kg == VEHICLE_PHYSICS_DEFAULTS["mass_kg"]
    assert m.vehicle(1).max_speed == 4.0 and m.vehicle(2).max_speed == 5.0
    assert m.vehicle(3) == VehicleSpec(id=3)
    # the two new fields come last, the others keep their positions
    names = list(VehicleSpec.__dataclass_fields__)
    assert names[-2:] == ["model", "hull"] and names[:3] == ["id", "radius", "alert_radius"]


def test_model_point_is_the_default(tmp_path):
    plain = load(tmp_path)
    explicit = load(tmp_path, defaults={"model": "point"}, vehicles={1: {"model": "point"}})
    assert explicit.vehicles == plain.vehicles


def test_otter_defaults(tmp_path):
    m = load(tmp_path, defaults={"model": "otter", **VESSEL_RADII})
    assert "otter" in BUILTIN_HULLS
    for v in m.vehicles:
        assert v.model == "otter" and v.hull is not None and v.hull.name == "otter"
        assert v.hull == OTTER
        assert abs(v.radius - 1.1365) < 1e-3
        assert v.radius == OTTER.circumscribed_radius_m
        assert abs(v.max_speed - OTTER.max_speed_mps) < 1e-6
        assert abs(v.max_accel - OTTER.max_accel_mps2) < 1e-6
        assert v.max_speed != VEHICLE_DEFAULTS["max_speed"]
        assert v.max_accel != VEHICLE_DEFAULTS["max_accel"]
        assert v.mass_kg == OTTER.mass_kg == 80.0
        assert v.water_drag_per_s == 0.0
        assert (v.danger_radius, v.alert_radius) == (1.6, 2.5)
        assert v.comm_range == VEHICLE_DEFAULTS["comm_range"]


def test_a_vehicle_model_overrides_the_defaults_model(tmp_path):
    m = load(tmp_path, defaults={"model": "otter", **VESSEL_RADII},
             vehicles={3: {"model": "point"}})
    assert [v.model for v in m.vehicles] == ["otter", "otter", "point"]
    assert m.vehicle(3).hull is None and m.vehicle(3).radius == 0.3
    assert m.vehicle(3).max_speed == 4.0 and m.vehicle(3).mass_kg == 10.0
    m = load(tmp_path, defaults=VESSEL_RADII, vehicles={2: {"model": "otter"}})
    assert [v.model for v in m.vehicles] == ["point", "otter", "point"]
    assert m.vehicle(2).radius == OTTER.circumscribed_radius_m


def test_given_limits_lower_than_the_hull_are_kept(tmp_path):
    m = load(tmp_path, defaults={"model": "otter", **VESSEL_RADII, "max_accel": 1.0},
             vehicles={1: {"max_speed": 2.5, "radius": 1.3, "mass_kg": 80.0,
                           "water_drag_per_s": 0.0}},
             reference_speed=2.0)
    v = m.vehicle(1)
    assert (v.max_speed, v.max_accel, v.radius, v.mass_kg) == (2.5, 1.0, 1.3, 80.0)
    assert m.vehicle(2).max_speed == OTTER.max_speed_mps and m.vehicle(2).max_accel == 1.0
    # the circumscribed radius within the tolerance is accepted
    r = OTTER.circumscribed_radius_m - 5e-7
    assert load(tmp_path, defaults={"model": "otter", **VESSEL_RADII, "radius": r}).vehicle(1).radius == r


def test_model_file_relative_to_the_mission(tmp_path, monkeypatch):
    sub = tmp_path / "sub"
    sub.mkdir()
    hull_path = write_hull(sub / "hulls" / "my_hull.yaml")
    monkeypatch.chdir(tmp_path)  # not the mission's folder
    m = load(sub, defaults=VESSEL_RADII, vehicles={1: {"model": {"file": "hulls/my_hull.yaml"}}})
    v = m.vehicle(1)
    assert v.model == "otter" and v.hull.source == str(sub / "hulls" / "my_hull.yaml")
    assert hull_path.is_file()
    # the same numbers as the built-in one
    assert v.hull == Hull(**{**OTTER.__dict__, "source": v.hull.source})
    assert v.radius == OTTER.circumscribed_radius_m and v.max_speed == OTTER.max_speed_mps


def test_model_file_with_a_changed_hull(tmp_path):
    write_hull(tmp_path / "hulls" / "heavy.yaml", name="heavy_otter", mass_kg=90.0)
    m = load(tmp_path, defaults={"model": {"file": "hulls/heavy.yaml"}, **VESSEL_RADII})
    v = m.vehicle(2)
    assert v.model == "heavy_otter" and v.hull.name == "heavy_otter"
    assert v.hull.mass_kg == 90.0 and v.mass_kg == 90.0 and v.hull != OTTER
    assert v.max_accel == v.hull.max_accel_mps2 < OTTER.max_accel_mps2
    assert v.max_speed == OTTER.max_speed_mps  # thrust and surge damping unchanged


# ----------------------------------------------------------------------------- model errors

@pytest.mark.parametrize("value,needle", [
    ("catamaran", "must be one of point, otter or {file: <hull file>}, got 'catamaran'"),
    ("Otter", "got 'Otter'"),
    (3, "expected one of point, otter or {file: <hull file>}, got number 3"),
    (["otter"], "got a list"),
])
def test_unknown_model(tmp_path, value, needle):
    fails(tmp_path, "vehicles[1].model", needle, vehicles={2: {"model": value}})
    fails(tmp_path, "vehicle_defaults.model", needle, defaults={"model": value})


def test_model_mapping_has_exactly_file(tmp_path):
    fails(tmp_path, "vehicles[0].model.path", "unknown key (allowed: file)",
          vehicles={1: {"model": {"path": "x.yaml"}}})
    fails(tmp_path, "vehicles[0].model.file", "missing required key",
          vehicles={1: {"model": {}}})
    fails(tmp_path, "vehicles[0].model.file", "expected a non-empty string",
          vehicles={1: {"model": {"file": 7}}})


def test_missing_hull_file(tmp_path):
    fails(tmp_path, "vehicles[0].model.file",
          f"hull file not found: {tmp_path / 'hulls' / 'nope.yaml'}",
          vehicles={1: {"model": {"file": "hulls/nope.yaml"}}})
    (tmp_path / "adir").mkdir()
    fails(tmp_path, "vehicle_defaults.model.file", f"hull file not found: {tmp_path / 'adir'}",
          defaults={"model": {"file": "adir"}})


def test_an_error_in_the_hull_file_names_the_hull_file(tmp_path):
    hull = write_hull(tmp_path / "bad.yaml", mass_kg=None)
    fails(tmp_path, "mass_kg", "missing required key", file=hull,
          vehicles={1: {"model": {"file": "bad.yaml"}}})
    hull = write_hull(tmp_path / "bad.yaml", linear_damping={**OTTER_RAW["linear_damping"],
                                                             "yaw_nms": -2.0})
    fails(tmp_path, "linear_damping.yaw_nms", "must be > 0, got -2", file=hull,
          defaults={"model": {"file": "bad.yaml"}})


def test_a_hull_may_not_be_named_point(tmp_path):
    write_hull(tmp_path / "p.yaml", name="point")
    fails(tmp_path, "vehicles[0].model.file", "named 'point'",
          vehicles={1: {"model": {"file": "p.yaml"}}})


# ----------------------------------------------------------------------------- vessel rules

def test_radius_below_the_circumscribed_radius(tmp_path):
    fails(tmp_path, "vehicles[2].radius", "vehicle 3 (otter)", "radius 1 m", "1.136486",
          defaults=VESSEL_RADII, vehicles={3: {"model": "otter", "radius": 1.0}})
    fails(tmp_path, "vehicle_defaults.radius", "vehicle 1 (otter)", "radius 0.3 m", "1.136486",
          defaults={**VESSEL_RADII, "radius": 0.3, "model": "otter"})
    # a point fleet's radius default applies to a vessel too
    fails(tmp_path, "vehicle_defaults.radius", "vehicle 2 (otter)", "0.3", "1.136486",
          defaults={**VESSEL_RADII, "radius": 0.3}, vehicles={2: {"model": "otter"}})
    r = OTTER.circumscribed_radius_m - 2e-6
    fails(tmp_path, "vehicles[0].radius", "smaller than the hull's circumscribed radius",
          defaults=VESSEL_RADII, vehicles={1: {"model": "otter", "radius": r}})


def test_danger_radius_must_exceed_radius(tmp_path):
    fails(tmp_path, "vehicles[0]", "vehicle 1 (otter)", "danger_radius 1.2 must be > radius 1.2",
          defaults=VESSEL_RADII,
          vehicles={1: {"model": "otter", "radius": 1.2, "danger_radius": 1.2}})
    fails(tmp_path, "vehicles[1]", "danger_radius 1 must be > radius 1.136486",
          defaults={**VESSEL_RADII, "danger_radius": 1.0}, vehicles={2: {"model": "otter"}})
    # the point defaults (0.8, 1.5) do not fit a vessel: the message says so
    fails(tmp_path, "vehicles[0]", "danger_radius 0.8 (the default; give danger_radius for a "
          "vessel) must be > radius 1.136486", defaults={"model": "otter"})


def test_alert_radius_must_exceed_danger_radius(tmp_path):
    fails(tmp_path, "vehicles[0]", "vehicle 1 (otter)",
          "alert_radius 1.6 must be > danger_radius 1.6",
          defaults={"model": "otter", "danger_radius": 1.6, "alert_radius": 1.6})
    fails(tmp_path, "vehicles[2]", "alert_radius 1.5 (the default; give alert_radius for a "
          "vessel) must be > danger_radius 1.6",
          vehicles={3: {"model": "otter", "danger_radius": 1.6}})


def test_point_radius_checks_are_unchanged(tmp_path):
    # radius == danger_radius stays valid for a point vehicle
    m = load(tmp_path, vehicles={1: {"radius": 0.8}})
    assert m.vehicle(1).radius == m.vehicle(1).danger_radius == 0.8
    fails(tmp_path, "vehicles[0]", "vehicle 1: radius 0.9 must be <= danger_radius 0.8",
          vehicles={1: {"radius": 0.9}})


@pytest.mark.parametrize("key,value,limit", [
    ("max_speed", 3.5, f"{OTTER.max_speed_mps:.7g} m/s"),
    ("max_accel", 2.0, f"{OTTER.max_accel_mps2:.7g} m/s^2"),
])
def test_limits_above_the_hull(tmp_path, key, value, limit):
    fails(tmp_path, f"vehicles[1].{key}", "vehicle 2 (otter)", f"{key} {value:g}",
          f"exceeds the hull's {limit}",
          defaults={"model": "otter", **VESSEL_RADII}, vehicles={2: {key: value}})
    fails(tmp_path, f"vehicle_defaults.{key}", "vehicle 1 (otter)", f"{key} {value:g}", limit,
          defaults={"model": "otter", **VESSEL_RADII, key: value})
    # the point default 4.0 / 3.0 given in vehicle_defaults applies to a vessel as well
    fails(tmp_path, f"vehicle_defaults.{key}", "vehicle 3 (otter)", limit,
          defaults={**VESSEL_RADII, key: VEHICLE_DEFAULTS[key]}, vehicles={3: {"model": "otter"}})


def test_reference_speed_above_a_vessels_max_speed(tmp_path):
    fails(tmp_path, "reference_speed", "2 m/s exceeds the max_speed 1.5 m/s of vehicle 2 (otter)",
          defaults=VESSEL_RADII, vehicles={2: {"model": "otter", "max_speed": 1.5}},
          reference_speed=2.0)
    fails(tmp_path, "reference_speed", "3.5 m/s", f"max_speed {OTTER.max_speed_mps:.7g} m/s",
          "vehicle 1 (otter)", defaults={"model": "otter", **VESSEL_RADII}, reference_speed=3.5)
    fails(tmp_path, "reference_speed", "2.058 m/s (the default)", "max_speed 2 m/s",
          "vehicle 3 (otter)",
          defaults=VESSEL_RADII, vehicles={3: {"model": "otter", "max_speed": 2.0}})
    # point vehicles are not held to it
    m = load(tmp_path, vehicles={1: {"max_speed": 1.0}}, reference_speed=2.0)
    assert m.reference_speed == 2.0 and m.vehicle(1).max_speed == 1.0


def test_water_drag_is_for_point_vehicles_only(tmp_path):
    fails(tmp_path, "vehicles[0].water_drag_per_s", "vehicle 1 (otter)",
          "water_drag_per_s applies to point vehicles only", "damping is its own", "got 0.2",
          defaults={"model": "otter", **VESSEL_RADII}, vehicles={1: {"water_drag_per_s": 0.2}})
    fails(tmp_path, "vehicle_defaults.water_drag_per_s", "damping is its own",
          defaults={"model": "otter", **VESSEL_RADII, "water_drag_per_s": 0.2})
    # a point fleet's default drag leaves a vessel alone
    m = load(tmp_path, defaults={**VESSEL_RADII, "water_drag_per_s": 0.2},
             vehicles={2: {"model": "otter"}})
    assert m.vehicle(2).water_drag_per_s == 0.0 and m.vehicle(1).water_drag_per_s == 0.2
    m = load(tmp_path, defaults={"model": "otter", **VESSEL_RADII},
             vehicles={1: {"water_drag_per_s": 0}})
    assert m.vehicle(1).water_drag_per_s == 0.0


def test_mass_is_the_hulls(tmp_path):
    fails(tmp_path, "vehicles[0].mass_kg", "vehicle 1 (otter)", "mass_kg 12 differs from the "
          "hull's mass_kg 80", defaults={"model": "otter", **VESSEL_RADII},
          vehicles={1: {"mass_kg": 12.0}})
    fails(tmp_path, "vehicle_defaults.mass_kg", "mass_kg 12", "80",
          defaults={"model": "otter", **VESSEL_RADII, "mass_kg": 12.0})
    m = load(tmp_path, defaults={**VESSEL_RADII, "mass_kg": 12.0},
             vehicles={2: {"model": "otter"}})
    assert m.vehicle(2).mass_kg == 80.0 and m.vehicle(1).mass_kg == 12.0


# ----------------------------------------------------------------------------- hull files

def hull_fails(tmp_path: Path, raw: dict, key: str, needle: str) -> None:
    p = tmp_path / "h.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(InputError) as ei:
        load_hull(p)
    line = str(ei.value)
    assert "\n" not in line and ei.value.key_path == key, line
    assert line.startswith(f"{p}: {key}: ") and needle in line, line


def _raw(**sub) -> dict:
    raw = copy.deepcopy(OTTER_RAW)
    for path, v in sub.items():
        *parents, last = path.split("__")
        d = raw
        for k in parents:
            d = d[k]
        if v is _DELETE:
            del d[last]
        else:
            d[last] = v
    return raw


_DELETE = object()


def test_hull_file_missing_mass(tmp_path):
    hull_fails(tmp_path, _raw(mass_kg=_DELETE), "mass_kg", "missing required key")


def test_hull_file_negative_damping(tmp_path):
    hull_fails(tmp_path, _raw(linear_damping__surge_ns_per_m=-77.55),
               "linear_damping.surge_ns_per_m", "must be > 0, got -77.55")
    hull_fails(tmp_path, _raw(linear_damping__sway_ns_per_m=-1.0),
               "linear_damping.sway_ns_per_m", "must be >= 0, got -1")
    hull_fails(tmp_path, _raw(quadratic_yaw_damping_nms2=-432.0),
               "quadratic_yaw_damping_nms2", "must be >= 0")


def test_hull_file_nan_inertia(tmp_path):
    hull_fails(tmp_path, _raw(inertia_z_kgm2=math.nan), "inertia_z_kgm2", "must be finite")
    hull_fails(tmp_path, _raw(added_mass__yaw_kgm2=math.inf), "added_mass.yaw_kgm2",
               "must be finite")


def test_hull_file_string_for_a_number(tmp_path):
    hull_fails(tmp_path, _raw(length_m="2 m"), "length_m", "expected a number, got string '2 m'")
    hull_fails(tmp_path, _raw(propellers__k_forward="fast"), "propellers.k_forward",
               "expected a number")


def test_hull_file_wrong_propeller_positions(tmp_path):
    hull_fails(tmp_path, _raw(propellers__y_m=[-0.395, 0.395]), "propellers.y_m",
               "port > 0 > starboard")
    hull_fails(tmp_path, _raw(propellers__y_m=[0.395]), "propellers.y_m",
               "expected a point [x, y], got 1 values")
    hull_fails(tmp_path, _raw(propellers__y_m=[0.395, "s"]), "propellers.y_m[1]",
               "expected a number")


def test_hull_file_unknown_key(tmp_path):
    hull_fails(tmp_path, _raw(crossflow__strip=20), "crossflow.strip", "unknown key")


PATHS = [p for p in key_paths(OTTER_RAW) if p]
MUTATIONS = {"delete": _DELETE, "string": "x", "minus_one": -1, "nan": math.nan,
             "list": [1.0, 2.0]}


@pytest.mark.parametrize("mutation", list(MUTATIONS))
@pytest.mark.parametrize("where", PATHS, ids=[".".join(map(str, p)) for p in PATHS])
def test_mutated_hull_file_raises_only_input_error(tmp_path, where, mutation):
    raw = copy.deepcopy(OTTER_RAW)
    parent = raw
    for k in where[:-1]:
        parent = parent[k]
    value = MUTATIONS[mutation]
    if value is _DELETE:
        del parent[where[-1]]
    else:
        parent[where[-1]] = value
    p = tmp_path / "h.yaml"
    p.write_text(yaml.safe_dump(raw))
    try:
        hull = load_hull(p)
    except InputError as exc:
        line = str(exc)
        assert "\n" not in line and exc.file == str(p) and exc.key_path, line
        assert line.startswith(f"{p}: {exc.key_path}: ")
        return
    assert isinstance(hull, Hull)
    for x in (hull.circumscribed_radius_m, hull.max_speed_mps, hull.max_accel_mps2):
        assert math.isfinite(x) and x > 0


def test_mutations_cover_the_whole_file():
    assert ("propellers", "y_m", 1) in PATHS and ("propellers",) in PATHS
    assert len(PATHS) == 24 + 5  # 24 leaves; added_mass, linear_damping, crossflow,
    #                               propellers and propellers.y_m above them
