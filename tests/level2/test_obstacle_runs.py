"""Level 2 next to the map, in real PyBullet through executor.runtime.run (obstacle_runs.py):
no UO and no map obstacle inside a controlled vehicle's danger area, no contact.

* Island: the triangle of tests/data/island.yaml passes a round island 2.5 m from vehicle
  3's slot; a UO from ahead on the open side, heading 40 deg towards the island, is aimed
  at vehicle 3 as it passes the island, at 0.5 / 1.0 / 1.5 / 2.0 m/s, seeds 0-2 (sensor
  noise 0.05 m). Without the map in Level 2 the predictive side-step took vehicle 3 to
  the starboard (the island) side in about half of such runs and into the island's danger
  area: seeds 0-4, 7 of 20 runs with an obstacle entry, up to 0.24 m deep (danger radius
  0.8 m; smallest clearance of the vehicle body 0.26 m).
* Canal: missions/canal.yaml's single file, a UO overtaking it inside the canal 0.9 m to
  port of the centre line at 3.0-4.0 m/s. Without the map every vehicle's side-step left
  the canal's 3.0 m for the south bank's danger area: 3 obstacle entries per run, body
  clearance down to 0.005 m. The same UO at the canal's mouth: 7-11 entries and 9-16
  contacts with the banks per run.

Runs go two at a time (spawned processes) when the first test asks for one.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import pytest

from tests.level2.obstacle_runs import CANAL_CASES, ISLAND_SEEDS, ISLAND_SPEEDS, MOUTH_CASES, keys, run_case

pytestmark = pytest.mark.scenario


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    root = tmp_path_factory.mktemp("obstacle_runs")
    workers = int(os.environ.get("FORMCA_SCENARIO_WORKERS", "2"))
    cache: dict = {}
    pool = jobs = None
    if workers > 1:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))
        jobs = {k: pool.submit(run_case, k, str(root / k.replace(":", "_"))) for k in keys()}

    def get(key: str) -> dict:
        if key not in cache:
            cache[key] = (jobs[key].result() if jobs is not None
                          else run_case(key, str(root / key.replace(":", "_"))))
        return cache[key]

    yield get
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)


def _safe(r: dict) -> None:
    s = r["summary"]
    assert r["entries"] == [], r["entries"][:3]          # recount at 20 Hz, UOs + map
    assert s["danger_violations"] == 0 and s["collisions"] == 0   # the runtime's, 60 Hz
    assert s["completed"] and s["goal_reached"]
    # margins beyond the danger bounds at the log rate (> 0: outside; the runtime checks
    # every control step)
    assert r["min_uo_margin_m"] > 0.0 and r["min_obstacle_margin_m"] > 0.0


@pytest.mark.parametrize("seed", ISLAND_SEEDS)
@pytest.mark.parametrize("speed", ISLAND_SPEEDS)
def test_uo_from_the_open_side_next_to_an_island(result, speed: float, seed: int) -> None:
    r = result(f"island:{speed}:{seed}")
    _safe(r)
    assert 3 in r["reacted"]                              # the vehicle next to the island
    # the island's shore stays beyond the danger radius + the side-step's 0.1 m margin,
    # less the controller's overshoot (measured >= 0.1 m beyond the danger radius)
    assert r["min_obstacle_margin_m"] >= 0.05


@pytest.mark.parametrize("speed,seed,noise", CANAL_CASES)
def test_uo_overtaking_the_single_file_in_the_canal(result, speed: float, seed: int,
                                                    noise: float) -> None:
    r = result(f"canal:{speed}:{seed}:{noise}")
    _safe(r)
    assert {1, 2, 3} <= set(r["reacted"])                 # every vehicle stepped aside
    # the canal leaves less than the full side-step: the bank limited it and said so
    assert any(e["type"] == "sidestep_blocked" and e["object"] == 101 for e in r["blocked"])


@pytest.mark.parametrize("speed,seed,noise", MOUTH_CASES)
def test_uo_overtaking_at_the_canal_mouth(result, speed: float, seed: int,
                                          noise: float) -> None:
    """The UO meets the column at the canal's mouth while the triangle closes up into
    single file: the hardest case (the closing-up velocity sends some vehicles to the UO's
    side first, the evasion acts dozens of times); still no entry, no contact, and the
    formation settles at the goal."""
    _safe(result(f"mouth:{speed}:{seed}:{noise}"))
