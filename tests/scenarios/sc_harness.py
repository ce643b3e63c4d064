"""Scenario-suite harness: run missions/scenarios/*.yaml through the real runtime (PyBullet)
and measure safety, topology events and restoration from the written files themselves.

Test support only: it must not re-implement the runtime or trust its counters (every
number here is recomputed from trajectory.csv / events.jsonl / summary.json).
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from tests.harness import MEMBER_ROLES, Safety, recount_safety

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "missions" / "scenarios"
#: Formation error below which the original formation counts as restored [m].
RESTORED_TOL_M = 0.1


def scenario_names() -> list[str]:
    """Every mission file in missions/scenarios (stem names, sorted)."""
    return sorted(p.stem for p in SCENARIOS.glob("*.yaml"))


#: Fig. 5 files use ``avoidance: paper`` (the figure); they also run in predictive mode.
PREDICTIVE_VARIANTS = ("fig5a_runaway", "fig5b_runaway", "fig5c_runaway")
#: Longest runs first, so the two workers finish together.
FIRST = ("scale_20v_10uo", "fig6_uo_pass", "rv_breakdown")


def run_keys() -> list[str]:
    """``name`` or ``name@mode`` for every run of the suite."""
    names = scenario_names()
    keys = [n for n in FIRST if n in names] + [n for n in names if n not in FIRST]
    return keys + [f"{n}@predictive" for n in PREDICTIVE_VARIANTS if n in names]


def run_scenario(name: str, out_dir: str, avoidance: str | None = None) -> dict[str, Any]:
    """Worker (also in a subprocess): execute one scenario mission without plots.

    Parameters
    ----------
    name : stem of a file in missions/scenarios.
    out_dir : output directory [path].
    avoidance : None (the file's mode) or "paper" / "predictive" to override it.

    Returns
    -------
    dict with ``out_dir``, ``wall_s`` (whole call incl. planning) [s] and ``ok`` (Summary.ok).
    """
    from executor.runtime import run
    from formats.mission import load_mission

    mission = load_mission(SCENARIOS / f"{name}.yaml")
    if avoidance is not None:
        mission = replace(mission, avoidance=avoidance)
    t0 = time.perf_counter()
    summ = run(mission, out_dir=out_dir, plots=False)
    return {"out_dir": str(out_dir), "wall_s": time.perf_counter() - t0, "ok": bool(summ.ok)}


class ScenarioResult:
    """The files of one finished run, parsed, plus measurements from them."""

    def __init__(self, name: str, info: dict[str, Any]) -> None:
        from executor.sim.outputs import read_events, read_trajectory
        from formats.mission import load_mission

        self.name = name
        self.out = Path(info["out_dir"])
        self.wall_s = float(info["wall_s"])
        self.ok = bool(info["ok"])
        self.mission = load_mission(SCENARIOS / f"{name}.yaml")
        self.traj = read_trajectory(self.out / "trajectory.csv")
        self.events = read_events(self.out / "events.jsonl")
        self.summary = json.loads((self.out / "summary.json").read_text())
        self._safety: Safety | None = None

    # ------------------------------------------------------------------ events
    def of_type(self, type_: str, **match: Any) -> list[dict]:
        """Events of ``type_`` whose fields equal ``match``."""
        return [e for e in self.events if e["type"] == type_
                and all(e.get(k) == v for k, v in match.items())]

    # ------------------------------------------------------------------ safety
    def safety(self) -> Safety:
        """The one output-file recount (tests/harness.py) of this run; cached."""
        if self._safety is None:
            self._safety = recount_safety(self.traj, self.mission)
        return self._safety

    # ------------------------------------------------------------------ restoration
    def restoration_time(self, t_ref: float, tol: float = RESTORED_TOL_M) -> float:
        """Seconds after ``t_ref`` until the formation error of every member (rows with
        role rv / nrv) is below ``tol`` [m] and stays below it to the end of the log;
        inf if it never does."""
        tr = self.traj
        sel = np.isin(tr["role"], MEMBER_ROLES) & (tr["kind"] == "vehicle")
        t = tr["t"][sel]
        bad = ~(tr["formation_error"][sel] < tol)          # nan counts as not restored
        bad_t = t[bad]
        t_end = float(tr["t"].max())
        last_bad = float(bad_t.max()) if len(bad_t) else -np.inf
        if last_bad >= t_end:
            return float("inf")
        steps = np.unique(tr["t"])
        ok_from = steps[steps > last_bad][0] if last_bad > -np.inf else steps[0]
        return max(0.0, float(ok_from) - float(t_ref))

    def final_error(self, vehicle: int) -> float:
        """Formation error of ``vehicle`` at the last logged step [m]."""
        tr = self.traj
        sel = tr["id"] == vehicle
        return float(tr["formation_error"][sel][-1])

    def last_role(self, vehicle: int) -> str:
        tr = self.traj
        return str(tr["role"][tr["id"] == vehicle][-1])
