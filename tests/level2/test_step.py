"""The one Level 2 step (executor/level2/step.py): the compiled call completes most control
steps by itself and Python finishes only the rare ones, and a run gives the same bytes
every time. Production runtime on the double-integrator simulator (tests/harness.py)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from executor.level2.stage import Level2Stage
from formats.mission import load_mission
from tests.harness import fly

ROOT = Path(__file__).resolve().parents[2]

#: (scenario, simulated seconds, sensor noise [m], least share of the steps the compiled
#: call completes alone): UOs through a formation (squeezes, certificates, reaction events),
#: sensor noise (the tracker), a breakdown with a UO (faults, the RV handover), 20 vehicles
#: among 10 UOs; then the map (tests/level2/obstacle_runs.py): a UO past a formation beside
#: an island whose side-steps the island shortens (island:1.5:1) or blocks and holds blocked
#: (island:2.0:2), and a canal whose banks block most side-steps and set off the evasion.
#: Certificates, reaction events, newly blocked side-steps and evasions are finished by
#: Python; the bounds leave room for tuning, not for losing the compiled step.
CASES = [("six_uos", 30.0, 0.05, 0.8), ("rv_breakdown", 25.0, 0.0, 0.8),
         ("scale_20v_10uo", 20.0, 0.0, 0.8), ("island:1.5:1", 30.0, 0.0, 0.85),
         ("island:2.0:2", 30.0, 0.0, 0.85), ("canal:3.5:1:0.02", 30.0, 0.0, 0.4)]


@pytest.mark.parametrize("stem,t_end,noise,share", CASES)
def test_the_compiled_call_completes_most_steps_and_runs_repeat(
        stem: str, t_end: float, noise: float, share: float, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    if ":" in stem:
        from tests.level2.obstacle_runs import mission_for

        m = mission_for(stem)
    else:
        m = load_mission(ROOT / "missions" / "scenarios" / f"{stem}.yaml")
    if noise:
        m = replace(m, sensor_noise_m=noise)
    stages: list[Level2Stage] = []
    init = Level2Stage.__init__

    def keep(self, *a, **kw):
        init(self, *a, **kw)
        stages.append(self)

    monkeypatch.setattr(Level2Stage, "__init__", keep)
    fly(m, t_end=t_end, out=tmp_path / "a")
    fly(m, t_end=t_end, out=tmp_path / "b")
    for name in ("trajectory.csv", "events.jsonl"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    c = stages[0].counts
    assert c["steps"] >= int(t_end * 60) - 1
    assert c["finished_by_python"] >= 1                   # the rare parts happen
    assert c["steps"] - c["finished_by_python"] >= share * c["steps"], c
    assert stages[1].counts == c
