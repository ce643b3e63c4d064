"""Campaign files: good files load with their values; every bad input is one line naming the
file and the key path (exit 2 from `formca sweep`, nothing written); fuzzed with hypothesis:
any document gives a Campaign or that one-line error, never another exception."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from campaign.spec import Campaign, load_campaign
from formats.errors import InputError
from tests.harness import key_paths

ROOT = Path(__file__).resolve().parents[2]

GOOD = {
    "name": "t", "duration_s": 60, "route_m": 100, "seeds": [0, 3],
    "encounters": [
        {"standard": {"set": "imazu", "situations": [1, 22], "t_ca": 20, "spawn_lead_s": 10}},
        {"random": {"count": 5, "seed": 2, "uos": [0, 3], "speed": [0.5, 1.5], "radius": [0.3, 0.6],
                    "noise": [0.0, 0.05], "faults": 0.5, "islands": 0.25, "t_ca": [10, 30],
                    "fault_t": [5, 25], "island_radius": [2, 4], "spawn_lead_s": 15, "duration_s": 50}},
        {"missions": ["mis*.yaml"]},
    ],
    "methods": ["predictive", "paper", "orca"],
}
MAP = {"name": "m", "bounds": [-10, -20, 80, 20], "start": [0, 0], "goal": [60, 0]}
MISSION = {"name": "one", "map": "map.yaml", "vehicles": [{"id": 1}, {"id": 2}],
           "formation": {"reference": {1: [0, 0], 2: [-3, 0]}, "topology": ["1->2"]}}


def _write(tmp: Path, doc) -> Path:
    (tmp / "map.yaml").write_text(yaml.safe_dump(MAP))
    (tmp / "mis1.yaml").write_text(yaml.safe_dump(MISSION))
    p = tmp / "campaign.yaml"
    p.write_text(yaml.safe_dump(doc) if not isinstance(doc, str) else doc)
    return p


def test_good_file_values(tmp_path):
    c = load_campaign(_write(tmp_path, GOOD))
    assert isinstance(c, Campaign)
    assert (c.name, c.duration_s, c.route_m, c.seeds) == ("t", 60.0, 100.0, (0, 3))
    assert c.methods == ("predictive", "paper", "orca")
    imazu, rnd, mis = c.encounters
    assert imazu.situations == (1, 22) and imazu.t_ca == 20.0 and imazu.spawn_lead_s == 10.0
    assert (rnd.count, rnd.seed, rnd.uos, rnd.speed, rnd.faults, rnd.islands, rnd.duration_s) == \
        (5, 2, (0, 3), (0.5, 1.5), 0.5, 0.25, 50.0)
    assert [m[0] for m in mis.missions] == ["mission-mis1"] and mis.missions[0][2].name == "one"
    assert c.base.map.goal == (100.0, 0.0)          # default base: the open-water route_m


def test_shipped_campaigns_load():
    std = load_campaign(ROOT / "campaigns" / "standard.yaml")
    assert std.methods == ("predictive", "paper", "orca", "cbf", "none")
    assert len(std.encounters[0].situations) == 22 and std.encounters[1].count == 1000
    smoke = load_campaign(ROOT / "campaigns" / "smoke.yaml")
    assert smoke.name == "smoke"


def _set(doc, path, value):
    d = copy.deepcopy(doc)
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    if value is _DELETE:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value
    return d


_DELETE = object()

# (path in GOOD, new value, key path in the error, words in the message)
BAD = [
    (("name",), _DELETE, "name", "missing required key"),
    (("colour",), "red", "colour", "unknown key"),
    (("methods",), ["predictive", "magic"], "methods[1]", "must be one of"),
    (("methods",), ["paper", "paper"], "methods[1]", "listed twice"),
    (("methods",), [], "methods", "at least 1"),
    (("seeds",), [1, 1], "seeds[1]", "listed twice"),
    (("seeds",), [-1], "seeds[0]", ">= 0"),
    (("duration_s",), float("nan"), "duration_s", "finite"),
    (("duration_s",), float("inf"), "duration_s", "finite"),
    (("duration_s",), "long", "duration_s", "expected a number"),
    (("route_m",), 5, "route_m", ">= 20"),
    (("base",), "nowhere.yaml", "base", "mission file not found"),
    (("encounters",), [], "encounters", "at least 1"),
    (("encounters", 0), {"standard": "imazu", "random": {}}, "encounters[0]", "exactly one key"),
    (("encounters", 0), {"magic": 1}, "encounters[0].magic", "unknown generator"),
    (("encounters", 0, "standard"), "colregs", "encounters[0].standard", "must be one of"),
    (("encounters", 0, "standard", "situations"), [0], "encounters[0].standard.situations[0]", "1 to 22"),
    (("encounters", 0, "standard", "situations"), [3, 3], "encounters[0].standard.situations[1]", "twice"),
    (("encounters", 0, "standard", "t_ca"), 70, "encounters[0].standard.t_ca", "before the end"),
    (("encounters", 0, "standard", "t_ca"), -1, "encounters[0].standard.t_ca", "> 0"),
    (("encounters", 0, "standard", "wind"), 3, "encounters[0].standard.wind", "unknown key"),
    (("encounters", 1, "random", "count"), 0, "encounters[1].random.count", ">= 1"),
    (("encounters", 1, "random", "seed"), _DELETE, "encounters[1].random.seed", "missing required key"),
    (("encounters", 1, "random", "uos"), [3, 1], "encounters[1].random.uos", "low 3 must be <= high 1"),
    (("encounters", 1, "random", "uos"), [1.5, 2], "encounters[1].random.uos[0]", "expected an integer"),
    (("encounters", 1, "random", "speed"), [0, 1], "encounters[1].random.speed[0]", "> 0"),
    (("encounters", 1, "random", "speed"), [1], "encounters[1].random.speed", "range [low, high]"),
    (("encounters", 1, "random", "noise"), [0, float("inf")], "encounters[1].random.noise[1]", "finite"),
    (("encounters", 1, "random", "faults"), 1.5, "encounters[1].random.faults", "<= 1"),
    (("encounters", 1, "random", "islands"), -0.1, "encounters[1].random.islands", ">= 0"),
    (("encounters", 1, "random", "t_ca"), [10, 55], "encounters[1].random.t_ca", "before the end"),
    (("encounters", 1, "random", "fault_t"), [10, 55], "encounters[1].random.fault_t", "before the end"),
    (("encounters", 2, "missions"), ["none*.yaml"], "encounters[2].missions[0]", "no mission file matches"),
    (("encounters", 2, "missions"), "mis1.yaml", "encounters[2].missions", "expected a list"),
]


def _one_line_error(tmp_path, doc, path, value, where, words):
    """The campaign ``doc`` with ``value`` at ``path`` fails in one line naming ``where``."""
    p = _write(tmp_path, _set(doc, path, value))
    with pytest.raises(InputError) as ei:
        load_campaign(p)
    line = str(ei.value)
    assert "\n" not in line and ei.value.exit_code == 2
    assert line.startswith(f"{p}: {where}: "), line
    assert words in line, line


@pytest.mark.parametrize("path,value,where,words", BAD,
                         ids=[".".join(map(str, b[0])) + f"={b[1]!r}"[:30] for b in BAD])
def test_every_error_is_one_line_with_key_path(tmp_path, path, value, where, words):
    _one_line_error(tmp_path, GOOD, path, value, where, words)


def test_duplicate_encounters_rejected(tmp_path):
    doc = copy.deepcopy(GOOD)
    doc["encounters"].append({"standard": "imazu"})          # imazu-01 / imazu-22 again
    p = _write(tmp_path, doc)
    with pytest.raises(InputError, match=r"encounters\[3\]: encounter 'imazu-01' is also produced "
                                         r"by encounters\[0\]"):
        load_campaign(p)


def test_bad_mission_file_names_that_file(tmp_path):
    p = _write(tmp_path, GOOD)
    (tmp_path / "mis2.yaml").write_text(yaml.safe_dump({**MISSION, "vehicles": [{"id": 1}]}))
    with pytest.raises(InputError) as ei:
        load_campaign(p)
    assert ei.value.file.endswith("mis2.yaml") and "formation.reference" in str(ei.value)


def test_cli_bad_campaign_exit_2_one_line_nothing_written(tmp_path):
    p = _write(tmp_path, _set(GOOD, ("methods",), ["warp"]))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "formca", "sweep", str(p), "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert r.stderr.startswith(f"formca sweep: error: {p}: methods[0]: must be one of")
    assert not out.exists()


# ----------------------------------------------------------------------------- fuzzing

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda ch: st.one_of(st.lists(ch, max_size=4),
                                                    st.dictionaries(st.text(max_size=6), ch, max_size=3)),
                      max_leaves=6)


def _mutate(doc, data):
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(list(key_paths(doc))))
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
        if action == "replace":
            parent[path[-1]] = data.draw(values)
        elif action == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[data.draw(st.text(max_size=6))] = data.draw(values)
        else:
            parent.append(data.draw(values))
    return doc


def _check(p: Path):
    try:
        out = load_campaign(p)
    except InputError as exc:
        line = str(exc)
        assert "\n" not in line and exc.exit_code == 2
        assert line.startswith(exc.file + ": ") and Path(exc.file).parent == p.parent
        return
    assert isinstance(out, Campaign)


@SETTINGS
@given(data=st.data())
def test_fuzz_mutated_campaign(tmp_path, data):
    p = _write(tmp_path, GOOD)
    p.write_text(yaml.safe_dump(_mutate(GOOD, data)))
    _check(p)


@SETTINGS
@given(text=st.text(alphabet=st.sampled_from(list("{}[]:,-'\"\n #&*!|>%@`abc019.")), max_size=200))
def test_fuzz_yaml_punctuation(tmp_path, text):
    p = _write(tmp_path, GOOD)
    p.write_text(text)
    _check(p)


# ----------------------------------------------------------------------------- disturbance axes

GOOD_DIST = {
    "name": "d", "duration_s": 60, "vehicle_defaults": {"water_drag_per_s": 0.5, "mass_kg": 12},
    "encounters": [
        {"standard": {"set": "imazu", "situations": [1, 2], "t_ca": 20, "label": "cur", "repeat": 3,
                      "seed": 4, "current": [0.0, 1.0], "gust": [0.0, 2.0]}},
        {"random": {"count": 3, "seed": 2, "current": [0.1, 0.9], "gust": [0, 1], "delay_s": [0, 1],
                    "loss": [0.0, 0.8], "burst": {"p_good_bad": [0, 0.1], "p_bad_good": [0.2, 0.5],
                                                  "loss_bad": [0.5, 1.0]}}},
        {"standard": {"set": "imazu", "situations": [1], "t_ca": 20, "label": "loss", "loss": [0, 0.5]}},
    ],
    "methods": ["predictive", "orca"],
}


def test_good_file_with_disturbance_axes(tmp_path):
    from campaign.spec import Disturbances

    from_file = load_campaign(_write(tmp_path, GOOD_DIST))
    assert from_file.vehicle_defaults == {"water_drag_per_s": 0.5, "mass_kg": 12.0}
    imazu, rnd, loss = from_file.encounters
    assert imazu.disturbances == Disturbances(current=(0.0, 1.0), gust=(0.0, 2.0))
    assert (imazu.label, imazu.repeat, imazu.seed) == ("cur", 3, 4)
    assert [e[2] for e in imazu.encounter_ids()][:2] == ["imazu-cur-01-r000", "imazu-cur-01-r001"]
    assert len(imazu.encounter_ids()) == 6
    assert rnd.disturbances.burst == ((0.0, 0.1), (0.2, 0.5), (0.5, 1.0))
    assert rnd.disturbances.delay_s == (0.0, 1.0) and rnd.disturbances.loss == (0.0, 0.8)
    assert [e[2] for e in loss.encounter_ids()] == ["imazu-loss-01"]
    assert load_campaign(ROOT / "campaigns" / "evidence.yaml").vehicle_defaults == {}
    assert not load_campaign(ROOT / "campaigns" / "evidence.yaml").encounters[1].disturbances.present


BAD_DIST = [
    (("vehicle_defaults",), {"water_drag_per_s": -1}, "vehicle_defaults.water_drag_per_s", ">= 0"),
    (("vehicle_defaults",), {"mass_kg": 0}, "vehicle_defaults.mass_kg", "> 0"),
    (("vehicle_defaults",), {"max_speed": 3}, "vehicle_defaults.max_speed", "unknown key"),
    (("vehicle_defaults",), {"water_drag_per_s": float("nan")}, "vehicle_defaults.water_drag_per_s",
     "finite"),
    (("encounters", 1, "random", "current"), [1.0, 0.5], "encounters[1].random.current",
     "low 1 must be <= high 0.5"),
    (("encounters", 1, "random", "current"), [-0.1, 0.5], "encounters[1].random.current[0]", ">= 0"),
    (("encounters", 1, "random", "current"), [0, 25], "encounters[1].random.current[1]", "<= 20"),
    (("encounters", 1, "random", "gust"), [0, float("nan")], "encounters[1].random.gust[1]", "finite"),
    (("encounters", 1, "random", "delay_s"), [0, float("inf")], "encounters[1].random.delay_s[1]", "finite"),
    (("encounters", 1, "random", "delay_s"), [0, 61], "encounters[1].random.delay_s[1]", "<= 60"),
    (("encounters", 1, "random", "delay_s"), [-1, 0], "encounters[1].random.delay_s[0]", ">= 0"),
    (("encounters", 1, "random", "loss"), [0, 1.5], "encounters[1].random.loss[1]", "<= 1"),
    (("encounters", 1, "random", "loss"), [0.5], "encounters[1].random.loss", "range [low, high]"),
    (("encounters", 1, "random", "loss"), 0.5, "encounters[1].random.loss", "expected a list"),
    (("encounters", 1, "random", "burst"), {"p_good_bad": [0, 0.1], "p_bad_good": [0.2, 0.5]},
     "encounters[1].random.burst.loss_bad", "missing required key"),
    (("encounters", 1, "random", "burst", "p_good_bad"), [0.2, 0.1],
     "encounters[1].random.burst.p_good_bad", "low 0.2 must be <= high 0.1"),
    (("encounters", 1, "random", "burst", "loss_bad"), [0, 1.2], "encounters[1].random.burst.loss_bad[1]",
     "<= 1"),
    (("encounters", 1, "random", "burst", "loss_good"), [0, 0], "encounters[1].random.burst.loss_good",
     "unknown key"),
    (("encounters", 1, "random", "wind"), [0, 1], "encounters[1].random.wind", "unknown key"),
    (("encounters", 0, "standard", "current"), [2, 1], "encounters[0].standard.current",
     "low 2 must be <= high 1"),
    (("encounters", 0, "standard", "loss"), [0, -0.5], "encounters[0].standard.loss[1]", ">= 0"),
    (("encounters", 0, "standard", "repeat"), 0, "encounters[0].standard.repeat", "must be 1 to 10000"),
    (("encounters", 0, "standard", "repeat"), 2.5, "encounters[0].standard.repeat", "expected an integer"),
    (("encounters", 0, "standard", "seed"), -3, "encounters[0].standard.seed", ">= 0"),
    (("encounters", 0, "standard", "label"), "a-b", "encounters[0].standard.label", "1 to 32 characters"),
    (("encounters", 2, "standard"), {"set": "imazu", "situations": [2], "t_ca": 20, "label": "cur",
                                     "repeat": 3, "current": [0, 1]},
     "encounters[2]", "encounter 'imazu-cur-02-r000' is also produced by encounters[0]"),
]


@pytest.mark.parametrize("path,value,where,words", BAD_DIST,
                         ids=[".".join(map(str, b[0])) + f"={b[1]!r}"[:30] for b in BAD_DIST])
def test_bad_disturbance_axis_is_one_line_with_key_path(tmp_path, path, value, where, words):
    _one_line_error(tmp_path, GOOD_DIST, path, value, where, words)


def test_repeat_needs_a_disturbance_axis(tmp_path):
    p = _write(tmp_path, _set(GOOD, ("encounters", 0, "standard", "repeat"), 2))
    with pytest.raises(InputError, match=r"encounters\[0\]\.standard\.repeat: copies need a disturbance "
                                         r"axis"):
        load_campaign(p)


def test_cli_bad_disturbance_range_exit_2(tmp_path):
    p = _write(tmp_path, _set(GOOD_DIST, ("encounters", 1, "random", "loss"), [0.9, 0.1]))
    r = subprocess.run([sys.executable, "-m", "formca", "sweep", str(p), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert r.stderr.startswith(f"formca sweep: error: {p}: encounters[1].random.loss: low 0.9 must be <= "
                               f"high 0.1")


@SETTINGS
@given(data=st.data())
def test_fuzz_mutated_campaign_with_disturbances(tmp_path, data):
    p = _write(tmp_path, GOOD_DIST)
    p.write_text(yaml.safe_dump(_mutate(GOOD_DIST, data)))
    _check(p)
