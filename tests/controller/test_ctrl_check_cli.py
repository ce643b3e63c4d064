"""`formca check MISSION` end to end through the real CLI, mission and schedule loaders."""

from __future__ import annotations

from pathlib import Path

import pytest

from formca.cli import main

MAP = """name: open
bounds: [0, 0, 120, 40]
start: [5, 20]
goal: [110, 20]
obstacles: []
"""

SCHEDULE = """map: open
route: [[5, 20], [110, 20]]
length_m: 105
segments:
  - {s_start: 0, s_end: 40, formation: reference, offsets: {OFFS}}
  - {s_start: 40, s_end: 70, formation: lateral-2.0, offsets: {OFFS2}}
  - {s_start: 70, s_end: 105, formation: reference, offsets: {OFFS}}
validation: {collision_free: true, min_clearance_m: 1.0}
"""


def _mission(tmp: Path, reference: str, topology: str, rv: str) -> Path:
    (tmp / "open.yaml").write_text(MAP)
    m = tmp / "m.yaml"
    vehicles = ", ".join(f"{{id: {i}}}" for i in range(1, reference.count(":") + 1))
    m.write_text(f"""name: t
map: open.yaml
vehicles: [{vehicles}]
formation:
  reference: {reference}
  topology: {topology}
  reference_vehicle: {rv}
""")
    return m


def _schedule(tmp: Path, offs: str, offs2: str) -> Path:
    s = tmp / "s.yaml"
    s.write_text(SCHEDULE.replace("{OFFS}", offs).replace("{OFFS2}", offs2))
    return s


TRI_REF = "{1: [-3, 3], 2: [0, 0], 3: [-3, -3]}"
TRI_LAT = "{1: [-2, 2], 2: [0, 0], 3: [-4, 0]}"


def test_paper_triangle_certificate_table(tmp_path, capsys):
    # the paper's formation (paper Sec. IV-B): every representation and augmentation stable
    m = _mission(tmp_path, TRI_REF, '["1<->2", "2<->3", "1<->3"]', "2")
    s = _schedule(tmp_path, TRI_REF, TRI_LAT)
    rc = main(["check", str(m), "--schedule", str(s)])
    out = capsys.readouterr().out
    assert rc == 0
    rows = [ln for ln in out.splitlines() if ln.startswith(("reference", "lateral"))]
    # 3 segments + 3 "UO->i" augmentations (the triangle has no missing intra edge)
    assert len(rows) == 6
    assert sum("UO->" in r for r in rows) == 3
    assert all(r.rstrip().endswith("yes") for r in rows)
    assert "-0.096 +- 0.610j" in out          # docs/validation.md: triangle slowest real part -0.10
    assert "all 6 representations are stable" in out


def test_five_ring_fails_with_exit_1(tmp_path, capsys):
    # docs/validation.md: the 5-ring with one reference-tracking vehicle is unstable (+1.70)
    ref = "{1: [0, 0], 2: [-2, 2], 3: [-4, 1], 4: [-4, -1], 5: [-2, -2]}"
    m = _mission(tmp_path, ref, '["1<->2", "2<->3", "3<->4", "4<->5", "5<->1"]', "1")
    s = _schedule(tmp_path, ref, ref)
    rc = main(["check", str(m), "--schedule", str(s)])
    out = capsys.readouterr().out
    assert rc == 1
    assert "+1.704" in out and "NO" in out


def test_bad_input_exit_2(tmp_path, capsys):
    rc = main(["check", str(tmp_path / "missing.yaml")])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "missing.yaml" in err


def test_schedule_with_other_vehicles_is_bad_input(tmp_path, capsys):
    m = _mission(tmp_path, TRI_REF, '["1<->2", "2<->3", "1<->3"]', "2")
    offs = "{1: [-3, 3], 2: [0, 0], 4: [-3, -3]}"
    s = _schedule(tmp_path, offs, offs)
    rc = main(["check", str(m), "--schedule", str(s)])
    assert rc == 2
    assert "s.yaml" in capsys.readouterr().err


def test_certificate_table_without_schedule_adds_algorithm1_edges(tmp_path):
    # chain 2->1, 2->3 (RV 2): Level 2 may add 1->3, 3->1 (Algorithm 1) and UO edges
    from executor.control.stability import certificate_table
    from formats.mission import load_mission

    m = _mission(tmp_path, TRI_REF, '["2->1", "2->3"]', "2")
    rows = certificate_table(load_mission(m))
    names = [r.name for r in rows]
    assert names[0] == "reference"
    assert "reference + T(1->3)" in names and "reference + T(3->1)" in names
    assert len(rows) == 1 + 3 + 4     # reference, 3 UO edges, 4 missing directed edges
    assert rows[0].stable and rows[0].slowest.real == pytest.approx(-0.663, abs=0.01)


def test_paper_mission_exits_0(capsys):
    # `formca check missions/paper.yaml` prints the table, exits 0
    root = Path(__file__).resolve().parents[2]
    rc = main(["check", str(root / "missions" / "paper.yaml")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "-0.096 +- 0.610j" in out and " NO" not in out


def test_vessel_mission_says_the_certificates_are_the_outer_loops(capsys):
    # `formca check missions/paper_otter.yaml`: the point-model certificates, and one line
    # saying that the vessels' autopilot is not in them; `paper` alone has no such line
    root = Path(__file__).resolve().parents[2]
    rc = main(["check", str(root / "missions" / "paper_otter.yaml")])
    out = capsys.readouterr().out
    assert rc == 0 and "-0.096 +- 0.610j" in out
    line = [ln for ln in out.splitlines() if ln.startswith("vessels (otter):")]
    assert len(line) == 1 and "point model" in line[0] and "autopilot" in line[0]
    assert main(["check", str(root / "missions" / "paper.yaml")]) == 0
    assert "vessels (" not in capsys.readouterr().out


def test_auto_reference_vehicle_in_certificates(tmp_path):
    # reference_vehicle: auto in a leader-follower tree 1->2, 1->3: the leader is the RV
    from executor.control.stability import certificate_table
    from formats.mission import load_mission

    m = _mission(tmp_path, TRI_REF, '["1->2", "1->3"]', "auto")
    rows = certificate_table(load_mission(m))
    assert rows[0].topology == "1->2, 1->3; RV 1"
    assert rows[0].slowest.real == pytest.approx(-0.663, abs=0.01)   # docs/validation.md: LF -0.66
