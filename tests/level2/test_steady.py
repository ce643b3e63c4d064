"""The steady Level 2 step (``Level2Stage.step_steady``, one compiled call) gives the runtime
exactly what the general step gives it: the same trajectory and events, byte for byte, with
most steps taken by the compiled call. Production runtime on the double-integrator
simulator (tests/harness.py)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from executor.level2.stage import Level2Stage, SteadyStep
from formats.mission import load_mission
from tests.harness import fly

ROOT = Path(__file__).resolve().parents[2]

#: (scenario, simulated seconds, sensor noise [m], least share of steady steps): UOs through
#: a formation (squeezes, certificates, reaction events), sensor noise (the tracker), a
#: breakdown with a UO (faults, the RV handover), 20 vehicles among 10 UOs; then the map
#: (tests/level2/obstacle_runs.py): a UO past a formation beside an island, side-steps the
#: island shortens (island:1.5:1, 2 in the general step's run) or blocks and holds blocked
#: (island:2.0:2), and a canal whose banks block most side-steps and set off the evasion.
#: The shares measured are 0.94, 0.99, 0.98, 0.99, 0.98 and 0.54 (certificates, events,
#: newly blocked side-steps and evasions take the general path); the bounds leave room for
#: tuning, not for losing the steady step.
CASES = [("six_uos", 30.0, 0.05, 0.8), ("rv_breakdown", 25.0, 0.0, 0.8),
         ("scale_20v_10uo", 20.0, 0.0, 0.8), ("island:1.5:1", 30.0, 0.0, 0.85),
         ("island:2.0:2", 30.0, 0.0, 0.85), ("canal:3.5:1:0.02", 30.0, 0.0, 0.4)]


def _general(self, t, p, v, uo_present, uo_p, v_ref):
    """``step_steady`` replaced by the general step."""
    return self.step(t, p, v, None, uo_present, uo_p, v_ref=v_ref)


@pytest.mark.parametrize("stem,t_end,noise,share", CASES)
def test_steady_step_gives_the_same_bytes(stem: str, t_end: float, noise: float, share: float,
                                          tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    if ":" in stem:
        from tests.level2.obstacle_runs import mission_for

        m = mission_for(stem)
    else:
        m = load_mission(ROOT / "missions" / "scenarios" / f"{stem}.yaml")
    if noise:
        m = replace(m, sensor_noise_m=noise)
    counts = {"steady": 0, "steps": 0}
    step_steady, steady = Level2Stage.step_steady, Level2Stage._steady

    def counted(self, *a):
        counts["steps"] += 1
        return step_steady(self, *a)

    def counted_steady(self, *a):
        out = steady(self, *a)
        counts["steady"] += type(out) is SteadyStep
        return out

    with monkeypatch.context() as mp:
        mp.setattr(Level2Stage, "step_steady", counted)
        mp.setattr(Level2Stage, "_steady", counted_steady)
        fly(m, t_end=t_end, out=tmp_path / "steady")
    with monkeypatch.context() as mp:
        mp.setattr(Level2Stage, "step_steady", _general)
        fly(m, t_end=t_end, out=tmp_path / "general")
    for name in ("trajectory.csv", "events.jsonl"):
        a = (tmp_path / "steady" / name).read_bytes()
        b = (tmp_path / "general" / name).read_bytes()
        assert a == b, f"{stem}: {name} differs between the steady and the general step"
    assert counts["steps"] >= int(t_end * 60) - 1
    assert counts["steady"] >= share * counts["steps"], counts
