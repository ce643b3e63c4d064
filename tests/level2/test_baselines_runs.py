"""The ORCA and CBF baselines end to end, in real PyBullet through executor.runtime.run: the
paper triangle on open water (maps/scenarios/open.yaml) meets one UO at 1 m/s, head-on
(aimed at the RV along the route) and crossing from starboard (aimed at vehicle 3, timed to
hit it at t = 20 s). Both baselines keep the UO out of every danger area, touch nothing and
reach the goal; ``avoidance: none`` (formation keeping only) lets the head-on UO in and
says so: danger entry, collisions, exit code 1 through the CLI.

Safety is read from summary.json (the runtime's monitor, every control step) and recounted
from trajectory.csv (20 Hz) here."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.scenario

ROOT = Path(__file__).resolve().parents[2]
DANGER, RADIUS, UO_RADIUS = 0.8, 0.3, 0.5
UOS = {
    "head_on": "{id: 101, t_spawn: 0, position: [60, 0], velocity: [-1.0, 0], radius: 0.5}",
    "crossing": "{id: 101, t_spawn: 0, position: [36.1, -23], velocity: [0, 1.0], radius: 0.5}",
}


def _mission(tmp: Path, case: str, mode: str) -> Path:
    f = tmp / f"{case}_{mode}.yaml"
    f.write_text(f"""name: {case}_{mode}
map: {ROOT / 'maps/scenarios/open.yaml'}
duration_s: 75
seed: 0
avoidance: {mode}
vehicles: [{{id: 1}}, {{id: 2}}, {{id: 3}}]
formation:
  reference: {{1: [-3, 3], 2: [0, 0], 3: [-3, -3]}}
  topology: ["2->1", "2->3"]
  reference_vehicle: 2
uos:
  - {UOS[case]}
""")
    return f


def _uo_margin(out: Path) -> float:
    """min over vehicles and logged steps of centre distance - (danger_radius + UO radius)
    [m], recounted from trajectory.csv."""
    with open(out / "trajectory.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    xy = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    uo = np.array([r["kind"] == "uo" for r in rows])
    best = np.inf
    for tu, pu in zip(t[uo], xy[uo]):
        veh = (~uo) & (t == tu)
        best = min(best, float(np.hypot(*(xy[veh] - pu).T).min()) - DANGER - UO_RADIUS)
    return best


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from executor.runtime import run
    from formats.mission import load_mission

    root = tmp_path_factory.mktemp("baselines")
    cache: dict = {}

    def get(case: str, mode: str) -> dict:
        if (case, mode) not in cache:
            out = root / f"{case}_{mode}"
            run(load_mission(_mission(root, case, mode)), out_dir=out, plots=False)
            s = json.loads((out / "summary.json").read_text())
            ev = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
            cache[(case, mode)] = {"summary": s, "events": ev, "margin": _uo_margin(out)}
        return cache[(case, mode)]

    return get


@pytest.mark.parametrize("case", ["head_on", "crossing"])
@pytest.mark.parametrize("mode", ["orca", "cbf"])
def test_baseline_keeps_a_slow_uo_clear_and_reaches_the_goal(runs, mode: str, case: str) -> None:
    r = runs(case, mode)
    s = r["summary"]
    assert s["danger_violations"] == 0 and s["collisions"] == 0   # the runtime's, 60 Hz
    assert s["completed"] and s["goal_reached"]
    # both keep danger_radius + UO radius + their 0.10 m margin between centres; the surface
    # gap's danger bound is 0.8 - 0.3 = 0.5 m: at least half the margin beyond it
    # (measured 0.600 / 0.600 m ORCA, 0.699 / 0.655 m CBF)
    assert s["min_vehicle_uo_gap_m"] >= DANGER - RADIUS + 0.05
    assert r["margin"] >= 0.05                                   # recount, 20 Hz
    # the filter acted: the vehicle the UO was aimed at left its slot (measured 1.5-6.3 m)
    assert s["max_formation_error_m"] > 0.5
    assert not [e for e in r["events"] if e["type"] == "cbf_infeasible"]


def test_no_avoidance_lets_the_head_on_uo_in_and_exits_1(tmp_path) -> None:
    out = tmp_path / "none"
    p = subprocess.run([sys.executable, "-m", "formca.cli", "execute",
                        str(_mission(tmp_path, "head_on", "none")), "--out", str(out),
                        "--no-plots"], capture_output=True, text=True, timeout=180)
    assert p.returncode == 1, p.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    # formation keeping only: the UO runs into the RV (measured 1 entry, 2 contacts)
    assert s["danger_violations"] >= 1 and s["collisions"] >= 1
    assert s["min_vehicle_uo_gap_m"] < 0.0
    assert _uo_margin(out) < 0.0                                  # recount, 20 Hz
