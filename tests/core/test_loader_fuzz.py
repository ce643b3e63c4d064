"""Fuzzing the loaders: whatever the bytes, load_map / load_mission / load_schedule /
load_hull return a valid object or raise InputError (one line, exit code 2) — never another
exception."""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formats.errors import InputError
from formats.hull import HULL_DIR, Hull, load_hull
from formats.maps import Map, load_map
from formats.mission import Mission, load_mission
from formats.schedule import Schedule, load_schedule
from tests.harness import key_paths

SETTINGS = settings(max_examples=300, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

MAP = {
    "name": "fz", "bounds": [0, 0, 100, 50], "start": [5, 5], "goal": [95, 45], "via": [[50, 25]],
    "obstacles": [{"circle": {"center": [30, 30], "radius": 3}},
                  {"polygon": {"points": [[60, 5], [70, 5], [65, 15]]}},
                  {"box": {"center": [80, 30], "size": [4, 10], "yaw_deg": 30}}],
}
MISSION = {
    "name": "fz", "map": "map.yaml", "duration_s": 60, "seed": 1, "reference_speed": 2.0,
    "vehicle_defaults": {"radius": 0.3, "alert_radius": 1.5, "danger_radius": 0.8},
    "vehicles": [{"id": 1}, {"id": 2, "start": [5, 8]}, {"id": 3}],
    "formation": {"reference": {1: [-3, 3], 2: [0, 0], 3: [-3, -3]},
                  "topology": ["1<->2", "2<->3", "1<->3"], "reference_vehicle": 2},
    "uos": [{"id": 101, "t_spawn": 3, "position": [50, 20], "velocity": [1, 0]}],
    "faults": [{"t": 4, "kind": "runaway", "vehicle": 3, "velocity": [1, 0], "duration_s": 2}],
}
#: The same mission in the disturbed world: every environment and comms key.
MISSION_WORLD = {
    **MISSION,
    "vehicle_defaults": {**MISSION["vehicle_defaults"], "water_drag_per_s": 0.2, "mass_kg": 12.0},
    "uos": [{"id": 101, "t_spawn": 3, "position": [50, 20], "velocity": [1, 0], "drifting": True}],
    "environment": {
        "current": {"velocity": [0.3, -0.2],
                    "field": {"kind": "canal_jet", "center": [50, 25], "direction_deg": 10,
                              "peak_mps": 0.4, "width_m": 8},
                    "variation": {"sigma_mps": 0.05, "tau_s": 20}},
        "wind": {"force_n": [4.0, 0.0], "gust_sigma_n": 2.0, "gust_tau_s": 5.0}},
    "comms": {"rate_hz": 30, "delay_s": 0.2, "jitter": {"kind": "normal", "sigma_s": 0.05},
              "reorder": False, "loss": 0.1,
              "burst": {"p_good_bad": 0.05, "p_bad_good": 0.3, "loss_bad": 0.9, "loss_good": 0.0},
              "range_loss": {"exponent": 2.0}, "links": {"1<->3": {"loss": 1.0}},
              "timeout_s": 2.0, "horizon_s": 1.0},
}
#: The same mission with vessels: the built-in Otter by default, one vehicle on a hull file
#: (``hull.yaml``, a copy of the Otter's), one point vehicle.
MISSION_VESSELS = {
    **MISSION,
    "vehicle_defaults": {"model": "otter", "danger_radius": 1.6, "alert_radius": 2.5,
                         "max_accel": 1.2},
    "vehicles": [{"id": 1, "max_speed": 2.5}, {"id": 2, "start": [5, 8], "model": {"file": "hull.yaml"}},
                 {"id": 3, "model": "point", "radius": 0.3, "water_drag_per_s": 0.1}],
}
HULL = yaml.safe_load((HULL_DIR / "otter.yaml").read_text())
SCHEDULE = {
    "map": "fz", "map_sha256": "0" * 64, "route": [[0, 0], [10, 0], [10, 10]], "length_m": 20.0,
    "corners": [[2.5, 2.5]],
    "segments": [{"s_start": 0.0, "s_end": 8.0, "formation": "reference",
                  "offsets": {1: [0, 0], 2: [-3, 3]}},
                 {"s_start": 8.0, "s_end": 20.0, "formation": "single-file",
                  "offsets": {1: [0, 0], 2: [-2, 0]}, "reason": "narrow"}],
    "validation": {"collision_free": True, "min_clearance_m": 0.4,
                   "closed_loop_min_clearance_m": 0.35},
}

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
dict_keys = st.one_of(st.text(max_size=6), st.integers(-3, 5))
values = st.recursive(scalars, lambda ch: st.one_of(st.lists(ch, max_size=4),
                                                    st.dictionaries(dict_keys, ch, max_size=4)),
                      max_leaves=8)


def mutate(doc, data):
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(key_paths(doc))
        path = data.draw(st.sampled_from(paths))
        action = data.draw(st.sampled_from(["replace", "delete", "add"]))
        if not path:
            if action == "replace":
                doc = data.draw(values)
            continue
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if not isinstance(parent, (dict, list)):
            continue
        key = path[-1]
        if action == "replace":
            parent[key] = data.draw(values)
        elif action == "delete":
            del parent[key]
        elif isinstance(parent, dict):
            parent[data.draw(st.text(max_size=6))] = data.draw(values)
        else:
            parent.append(data.draw(values))
    return doc


def _check(fn, path: Path, ok_type):
    try:
        out = fn(path)
    except InputError as exc:
        line = str(exc)
        assert "\n" not in line and exc.file and line.startswith(exc.file + ": ")
        assert Path(exc.file).parent == path.parent  # names the file at fault (mission or its map)
        assert exc.exit_code == 2
        return
    assert isinstance(out, ok_type)


@SETTINGS
@given(raw=st.binary(max_size=300))
def test_random_bytes(tmp_path, raw):
    p = tmp_path / "x.yaml"
    p.write_bytes(raw)
    _check(load_map, p, Map)
    _check(load_schedule, p, Schedule)


@SETTINGS
@given(text=st.text(alphabet=st.sampled_from(list("{}[]:,-'\"\n #&*!|>%@`abc019.")), max_size=200))
def test_yaml_punctuation_soup(tmp_path, text):
    p = tmp_path / "x.yaml"
    p.write_text(text)
    _check(load_map, p, Map)
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(MAP))
    _check(load_mission, p, Mission)


@SETTINGS
@given(data=st.data())
def test_mutated_map(tmp_path, data):
    p = tmp_path / "map.yaml"
    p.write_text(yaml.safe_dump(mutate(MAP, data)))
    _check(load_map, p, Map)


@pytest.mark.parametrize("base", [MISSION, MISSION_WORLD, MISSION_VESSELS],
                         ids=["mission", "world", "vessels"])
@SETTINGS
@given(data=st.data())
def test_mutated_mission(tmp_path, data, base):
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(MAP))
    (tmp_path / "hull.yaml").write_text(yaml.safe_dump(HULL))
    p = tmp_path / "mission.yaml"
    p.write_text(yaml.safe_dump(mutate(base, data)))
    _check(load_mission, p, Mission)


@SETTINGS
@given(data=st.data())
def test_mutated_hull(tmp_path, data):
    p = tmp_path / "hull.yaml"
    p.write_text(yaml.safe_dump(mutate(HULL, data)))
    _check(load_hull, p, Hull)


@SETTINGS
@given(data=st.data())
def test_mutated_schedule(tmp_path, data):
    p = tmp_path / "schedule.yaml"
    p.write_text(yaml.safe_dump(mutate(SCHEDULE, data)))
    _check(load_schedule, p, Schedule)


def test_unmutated_documents_load(tmp_path):
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(MAP))
    assert isinstance(load_map(tmp_path / "map.yaml"), Map)
    (tmp_path / "mission.yaml").write_text(yaml.safe_dump(MISSION))
    assert isinstance(load_mission(tmp_path / "mission.yaml"), Mission)
    (tmp_path / "world.yaml").write_text(yaml.safe_dump(MISSION_WORLD))
    world = load_mission(tmp_path / "world.yaml")
    assert world.comms.links == ((1, 3, 1.0),) and world.environment.wind.force_n == (4.0, 0.0)
    (tmp_path / "hull.yaml").write_text(yaml.safe_dump(HULL))
    (tmp_path / "vessels.yaml").write_text(yaml.safe_dump(MISSION_VESSELS))
    vessels = load_mission(tmp_path / "vessels.yaml")
    assert [v.model for v in vessels.vehicles] == ["otter", "otter", "point"]
    assert isinstance(load_hull(tmp_path / "hull.yaml"), Hull)
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(SCHEDULE))
    assert isinstance(load_schedule(tmp_path / "s.yaml"), Schedule)


@pytest.mark.parametrize("value", [1.7e308, -1e200, 1e13])
def test_huge_numbers_are_refused_before_any_arithmetic(tmp_path, value):
    # a norm of such a route would overflow: the loader refuses the number itself, with the
    # usual one-line error naming the key path, and computes nothing
    doc = copy.deepcopy(SCHEDULE)
    doc["route"][1][0] = value
    p = tmp_path / "schedule.yaml"
    p.write_text(yaml.safe_dump(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError) as exc:
            load_schedule(p)
    assert str(exc.value) == f"{p}: route[1][0]: must be within +-1e+12, got {value:g}"
