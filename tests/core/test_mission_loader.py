"""Mission loader (docs/formats.md): defaults, overrides, topology parsing, UOs, faults, and a
clear one-line InputError for every bad key."""

from __future__ import annotations

from pathlib import Path

import pytest

from formats.errors import InputError
from formats.mission import PAPER_REFERENCE, VEHICLE_DEFAULTS, load_mission, paper_mission, parse_edges

ROOT = Path(__file__).resolve().parents[2]

MAP = """\
name: open
bounds: [0, 0, 100, 100]
start: [10, 10]
goal: [90, 90]
"""

BASE = """\
name: m
map: map.yaml
vehicles: [{id: 1, start: [10, 13]}, {id: 2, max_speed: 5}, {id: 3}]
formation:
  reference: {1: [-3, 3], 2: [0, 0], 3: [-3, -3]}
  topology: ["1<->2", "2->3", "1<->3"]
  reference_vehicle: 2
"""


def mission(tmp_path: Path, text: str) -> Path:
    (tmp_path / "map.yaml").write_text(MAP)
    p = tmp_path / "mission.yaml"
    p.write_text(text)
    return p


def test_defaults_and_overrides(tmp_path):
    m = load_mission(mission(tmp_path, BASE))
    assert m.ids == (1, 2, 3)
    assert m.vehicle(1).start == (10, 13) and m.vehicle(2).start is None
    assert m.vehicle(2).max_speed == 5.0
    assert m.vehicle(3).alert_radius == VEHICLE_DEFAULTS["alert_radius"] == 1.5
    assert m.formation.edges == ((1, 2), (2, 1), (2, 3), (1, 3), (3, 1))
    assert m.formation.reference_vehicle == 2
    assert (m.controller, m.avoidance, m.duration_s, m.reference_speed) == \
        ("paper", "predictive", 120.0, 2.058)
    assert m.map.name == "open"


def test_paper_mission_file_equals_builtin_defaults():
    m = load_mission(ROOT / "missions" / "paper.yaml")
    d = paper_mission(m.map)
    assert m.vehicles == d.vehicles
    assert dict(m.formation.reference) == dict(d.formation.reference) == PAPER_REFERENCE
    assert m.formation.edges == d.formation.edges
    assert m.formation.reference_vehicle == d.formation.reference_vehicle == 2
    assert m.reference_speed == d.reference_speed == 2.058


def test_parse_edges():
    assert parse_edges(["1<->2", "3->1", "2<-4"]) == ((1, 2), (2, 1), (3, 1), (4, 2))
    with pytest.raises(ValueError):
        parse_edges(["1-2"])


def test_uos_and_faults(tmp_path):
    text = BASE + """\
uos:
  - {id: 101, t_spawn: 30, position: [50, 50], velocity: [1, 0], radius: 0.5}
  - {id: 102, t_spawn: 10, waypoints: [[1, 1], [5, 5]], speed: 1.5}
faults:
  - {t: 40, kind: breakdown, vehicle: 2}
  - {t: 20, kind: runaway, vehicle: 3, velocity: [1, 1], duration_s: 6}
  - {t: 50, kind: link_down, link: "3<->1"}
"""
    m = load_mission(mission(tmp_path, text))
    assert m.uos[0].velocity == (1, 0) and m.uos[1].waypoints == ((1, 1), (5, 5)) and m.uos[1].radius == 0.5
    assert [f.kind for f in m.faults] == ["breakdown", "runaway", "link_down"]
    assert m.faults[2].link == (1, 3) and m.faults[1].duration_s == 6


BAD = [
    (BASE + "speed: 3\n", "speed", "unknown key"),
    (BASE.replace("name: m\n", ""), "name", "missing required key"),
    (BASE.replace("map.yaml", "nope.yaml"), "map", "map file not found"),
    (BASE.replace("{id: 3}", "{id: 2}"), "vehicles[2].id", "duplicate vehicle id"),
    (BASE.replace("{id: 3}", "{id: 3, radius: -1}"), "vehicles[2].radius", "must be > 0"),
    (BASE.replace("{id: 3}", "{id: 3, alert_radius: 0.5}"), "vehicles[2]", "must be < alert_radius"),
    (BASE.replace("{id: 3}", "{id: 3, colour: red}"), "vehicles[2].colour", "unknown key"),
    (BASE.replace('"2->3"', '"2-3"'), "formation.topology[1]", "expected an edge"),
    (BASE.replace('"2->3"', '"2->7"'), "formation.topology", "not in vehicles"),
    (BASE.replace("reference_vehicle: 2", "reference_vehicle: 9"), "formation.reference_vehicle",
     "not in vehicles"),
    (BASE.replace("3: [-3, -3]", "3: [-3, 3]"), "formation.reference", "share the same slot"),
    (BASE.replace(", 3: [-3, -3]", ""), "formation.reference", "no slot for vehicle(s) 3"),
    (BASE + "controller: magic\n", "controller", "must be one of paper, synthesized"),
    (BASE + "avoidance: Predictive!\n", "avoidance", "must be a policy name"),
    (BASE + "duration_s: 0\n", "duration_s", "must be > 0"),
    (BASE + "seed: 1.5\n", "seed", "expected an integer"),
    (BASE + "uos: [{id: 2, t_spawn: 1, position: [1, 1]}]\n", "uos[0].id", "already used"),
    (BASE + "uos: [{id: 9, t_spawn: 1}]\n", "uos[0].position", "missing required key"),
    (BASE + "uos: [{id: 9, t_spawn: 1, waypoints: [[1, 1]]}]\n", "uos[0].speed", "missing required key"),
    (BASE + "faults: [{t: 1, kind: explode, vehicle: 1}]\n", "faults[0].kind", "must be one of"),
    (BASE + "faults: [{t: 1, kind: runaway, vehicle: 1}]\n", "faults[0].velocity", "missing required key"),
    (BASE + "faults: [{t: 1, kind: breakdown, vehicle: 8}]\n", "faults[0].vehicle", "not in vehicles"),
    (BASE + "faults: [{t: 1, kind: link_down, link: '1<->8'}]\n", "faults[0].link", "not in vehicles"),
    (BASE + "faults: [{t: 1, kind: link_down, link: '1-x'}]\n", "faults[0].link",
     "expected a link like"),
    (BASE + "faults: [{t: 1, kind: link_down, link: '2<->2'}]\n", "faults[0].link",
     "expected a link like"),
    (BASE + "vehicle_defaults: {radius: 0.3, id: 1}\n", "vehicle_defaults.id", "unknown key"),
]


@pytest.mark.parametrize("text,key,msg", BAD, ids=[b[1] + "|" + b[2][:20] for b in BAD])
def test_bad_missions(tmp_path, text, key, msg):
    path = mission(tmp_path, text)
    with pytest.raises(InputError) as ei:
        load_mission(path)
    line = str(ei.value)
    assert "\n" not in line and line.startswith(str(path)), line
    assert key in ei.value.key_path, line
    assert msg in line, line


def test_error_in_referenced_map_names_the_map(tmp_path):
    path = mission(tmp_path, BASE)
    (tmp_path / "map.yaml").write_text(MAP + "obstacles: [{circle: {center: [10, 10], radius: 1}}]\n")
    with pytest.raises(InputError) as ei:
        load_mission(path)
    assert ei.value.file.endswith("map.yaml") and ei.value.key_path == "start"


def test_join_and_leave_faults(tmp_path):
    text = BASE + """\
faults:
  - {t: 5, kind: leave, vehicle: 3, velocity: [0, -2]}
  - {t: 6, kind: leave, vehicle: 2}
  - {t: 9, kind: join, vehicle: 1}
"""
    m = load_mission(mission(tmp_path, text))
    assert [(f.kind, f.vehicle, f.velocity) for f in m.faults] == [
        ("leave", 3, (0, -2)), ("leave", 2, None), ("join", 1, None)]
    bad = BASE + "faults: [{t: 9, kind: join, vehicle: 1, velocity: [1, 1]}]\n"
    with pytest.raises(InputError, match=r"faults\[0\].velocity: unknown key"):
        load_mission(mission(tmp_path, bad))


def test_a_bad_link_is_named_at_its_own_key(tmp_path):
    path = mission(tmp_path, BASE + "faults: [{t: 1, kind: link_down, link: '1-x'}]\n")
    with pytest.raises(InputError) as ei:
        load_mission(path)
    assert ei.value.key_path == "faults[0].link"
    assert str(ei.value).endswith("""faults[0].link: expected a link like "1<->3", got '1-x'""")
