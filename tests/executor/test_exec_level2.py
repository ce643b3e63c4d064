"""The Level 2 stage slot of the runtime: with UOs in the mission the runtime runs
executor.level2.Level2Stage (auto), moves the UOs kinematically as PyBullet bodies, logs
them as `uo` rows, and the stage's topology events reach events.jsonl."""

from __future__ import annotations

import numpy as np
import pytest

from executor.safety import recount

pytestmark = pytest.mark.scenario


def test_head_on_uo_is_avoided_with_level2_on(uo_run):
    s = uo_run.summary
    assert s.details["level2"] == "on"
    assert s.collisions == 0 and s.danger_violations == 0
    tr = uo_run.traj
    uo = tr["kind"] == "uo"
    assert set(tr["id"][uo].tolist()) == {101} and set(tr["role"][uo].tolist()) == {"uo"}
    assert np.isnan(tr["formation_error"][uo]).all()
    # the UO follows its specified kinematics: x = 60 - 1.5 t (mission file)
    assert tr["x"][uo] == pytest.approx(60.0 - 1.5 * tr["t"][uo], abs=1e-3)
    types = {e["type"] for e in uo_run.events}
    assert {"topology_add", "topology_remove"} <= types
    m = uo_run.mission
    rad = {v.id: v.radius for v in m.vehicles} | {101: 0.5}
    mon = recount(tr["t"], tr["id"], np.column_stack([tr["x"], tr["y"]]), rad,
                  {v.id: v.danger_radius for v in m.vehicles}, m.map.obstacles)
    assert mon.count == 0
