"""Map loader rules (docs/formats.md): every rule rejects with InputError naming
the file and the key path; valid maps parse into frozen objects."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from formats.errors import InputError
from formats.maps import Box, Circle, Map, Polygon, load_map

VALID = """\
name: t
bounds: [0, 0, 100, 50]
start: [5, 5]
goal: [95, 45]
via: [[50, 25]]
obstacles:
  - circle: {center: [30, 30], radius: 3}
  - polygon: {points: [[60, 5], [70, 5], [65, 15]]}
  - box: {center: [80, 30], size: [4, 10], yaw_deg: 30}
"""


def write(tmp_path: Path, text: str | bytes, name: str = "m.yaml") -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


def test_valid_map_parses_frozen(tmp_path):
    m = load_map(write(tmp_path, VALID))
    assert m.name == "t" and m.bounds == (0, 0, 100, 50)
    assert m.waypoints == ((5, 5), (50, 25), (95, 45))
    assert [type(o) for o in m.obstacles] == [Circle, Polygon, Box]
    assert len(m.sha256) == 64
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.name = "x"  # type: ignore[misc]


def test_signed_distance_exact():
    c = Circle((0, 0), 2.0)
    assert c.distance(np.array([3.0, 4.0])) == pytest.approx(3.0, abs=1e-12)
    b = Box((0, 0), (2, 4), 90)  # rotated: 4 wide in x, 2 tall in y
    assert b.distance(np.array([3.0, 0.0])) == pytest.approx(1.0, abs=1e-12)
    assert b.distance(np.array([0.0, 2.0])) == pytest.approx(1.0, abs=1e-12)
    assert b.distance(np.array([0.0, 0.0])) == pytest.approx(-1.0, abs=1e-12)
    tri = Polygon(((0, 0), (4, 0), (0, 4)))  # clockwise input is normalised too
    assert tri.distance(np.array([-1.0, 1.0])) == pytest.approx(1.0, abs=1e-12)
    assert tri.distance(np.array([1.0, 1.0])) == pytest.approx(-1.0, abs=1e-12)


#: A valid map without obstacles; the cases append to it.
HEAD = "name: t\nbounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: [9, 9]\n"

CASES = [
    # (yaml text, expected key path fragment, expected message fragment)
    (HEAD + "extra: 1\n", "extra", "unknown key"),
    ("bounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: [9, 9]\n", "name", "missing required key"),
    ("name: t\nbounds: [0, 0, 10]\nstart: [1, 1]\ngoal: [9, 9]\n", "bounds", "at least 4"),
    ("name: t\nbounds: [10, 0, 0, 10]\nstart: [1, 1]\ngoal: [9, 9]\n", "bounds", "xmin must be < xmax"),
    ("name: t\nbounds: [0, 10, 10, 0]\nstart: [1, 1]\ngoal: [9, 9]\n", "bounds", "ymin must be < ymax"),
    ("name: t\nbounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: [19, 9]\n", "goal", "outside the bounds"),
    ("name: t\nbounds: [0, 0, 10, 10]\nstart: [-1, 1]\ngoal: [9, 9]\n", "start", "outside the bounds"),
    (HEAD + "via: [[5, 50]]\n", "via[0]", "outside the bounds"),
    ("name: t\nbounds: [0, 0, 10, 10]\nstart: ['a', 1]\ngoal: [9, 9]\n", "start[0]", "expected a number"),
    ("name: t\nbounds: [0, 0, 10, 10]\nstart: [1, 1, 1]\ngoal: [9, 9]\n", "start", "expected a point"),
    ("name: t\nbounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: 5\n", "goal", "expected a list"),
    ("name: 3\nbounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: [9, 9]\n", "name", "non-empty string"),
    (HEAD + "obstacles: [{circle: {center: [5, 5], radius: -1}}]\n",
     "obstacles[0].circle.radius", "must be > 0"),
    (HEAD + "obstacles: [{circle: {center: [5, 5], radius: 0}}]\n",
     "obstacles[0].circle.radius", "must be > 0"),
    (HEAD + "obstacles: [{box: {center: [5, 5], size: [1, 0]}}]\n",
     "obstacles[0].box.size[1]", "must be > 0"),
    (HEAD + "obstacles: [{box: {center: [5, 5], size: [1, 1], yaw: 3}}]\n",
     "obstacles[0].box.yaw", "unknown key"),
    (HEAD + "obstacles: [{polygon: {points: [[4, 4], [6, 4]]}}]\n",
     "obstacles[0].polygon.points", "at least 3 points"),
    (HEAD + "obstacles: [{polygon: {points: [[4, 4], [6, 6], [6, 4], [4, 6]]}}]\n",
     "obstacles[0].polygon.points", "self-intersecting"),
    (HEAD + "obstacles: [{polygon: {points: [[4, 4], [5, 5], [6, 6]]}}]\n",
     "obstacles[0].polygon.points", "zero area"),
    (HEAD + "obstacles: [{triangle: {}}]\n",
     "obstacles[0].triangle", "unknown obstacle kind"),
    (HEAD + "obstacles: [{circle: {center: [5, 5], radius: 1}, box: {}}]\n",
     "obstacles[0]", "exactly one key"),
    # start / goal / via inside an obstacle inflated by the danger radius (0.8 m)
    ("name: t\nbounds: [0, 0, 10, 10]\nstart: [5, 5]\ngoal: [9, 9]\n"
     "obstacles: [{circle: {center: [5, 5], radius: 1}}]\n",
     "start", "inside obstacles[0]"),
    (HEAD + "obstacles: [{box: {center: [9, 7.5], size: [2, 2]}}]\n",
     "goal", "0.50 m from obstacles[0]"),
    (HEAD + "via: [[5, 5.5]]\nobstacles: [{polygon: {points: [[4, 4], [6, 4], [5, 5]]}}]\n",
     "via[0]", "from obstacles[0]"),
    (HEAD + "obstacles: 5\n", "obstacles", "expected a list"),
    ("name: t\nbounds: [0, 0, .inf, 10]\nstart: [1, 1]\ngoal: [9, 9]\n", "bounds[2]", "finite"),
    ("name: t\nbounds: [0, 0, 10, 10]\nstart: [true, 1]\ngoal: [9, 9]\n", "start[0]", "expected a number"),
    ("name: t\nname: u\nbounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: [9, 9]\n", "line 2", "duplicate key"),
    ("- 1\n- 2\n", "<top level>", "expected a mapping"),
]


@pytest.mark.parametrize("text,key,msg", CASES, ids=[c[2][:24] + "|" + c[1] for c in CASES])
def test_rule_rejected_with_key_path(tmp_path, text, key, msg):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as ei:
        load_map(path)
    line = str(ei.value)
    assert "\n" not in line
    assert line.startswith(str(path) + ": ")
    assert key in ei.value.key_path, line
    assert msg in line, line
    assert ei.value.exit_code == 2


@pytest.mark.parametrize("content,msg", [
    ("", "file is empty"),
    ("   \n# only a comment\n", "file is empty"),
    (b"\x00\x01\x02binary", "binary file"),
    (b"\xff\xfe\xfa", "not UTF-8"),
    ("name: [unclosed\n", "YAML syntax error"),
    ("a: b: c\n", "YAML syntax error"),
])
def test_unreadable_files(tmp_path, content, msg):
    with pytest.raises(InputError) as ei:
        load_map(write(tmp_path, content))
    assert msg in str(ei.value)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_map(tmp_path / "nope.yaml")
    with pytest.raises(InputError, match="is a directory"):
        load_map(tmp_path)


def test_danger_radius_parameter(tmp_path):
    text = HEAD + "obstacles: [{circle: {center: [3, 1], radius: 1}}]\n"
    path = write(tmp_path, text)
    assert isinstance(load_map(path, danger_radius_m=0.8), Map)  # 1.0 m away
    with pytest.raises(InputError, match="1.00 m from obstacles"):
        load_map(path, danger_radius_m=1.2)


def test_odd_keys_stay_on_one_line(tmp_path):
    path = write(tmp_path, 'name: t\nbounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: [9, 9]\n"a\\nb": 1\n')
    with pytest.raises(InputError) as ei:
        load_map(path)
    assert "\n" not in str(ei.value) and "'a\\nb'" in str(ei.value)


def test_input_error_pickles():
    import pickle

    err = pickle.loads(pickle.dumps(InputError("m.yaml", "bounds", "bad")))
    assert isinstance(err, InputError) and str(err) == "m.yaml: bounds: bad" and err.exit_code == 2
