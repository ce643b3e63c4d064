"""Session fixture of the scenario suite: every mission in missions/scenarios (and the Fig. 5
missions once more with the default predictive mode) runs once, two at a time.

Runs start when the first scenario test asks for one; tests then only read the files.
FORMCA_SCENARIO_WORKERS=1 runs them lazily in this process instead (debugging).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import get_context

import pytest

from tests.scenarios.sc_harness import ScenarioResult, run_keys, run_scenario


@pytest.fixture(scope="session")
def scenario(tmp_path_factory) -> Iterator[Callable[[str], ScenarioResult]]:
    """``scenario(key)`` -> the parsed ScenarioResult of that run (``name[@mode]``)."""
    root = tmp_path_factory.mktemp("scenarios")
    workers = int(os.environ.get("FORMCA_SCENARIO_WORKERS", "2"))
    pool = None
    jobs: dict[str, Future] = {}
    cache: dict[str, ScenarioResult] = {}

    def args(key: str) -> tuple[str, str, str | None]:
        name, _, mode = key.partition("@")
        return name, str(root / key.replace("@", "_")), mode or None

    if workers > 1:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))
        jobs = {k: pool.submit(run_scenario, *args(k)) for k in run_keys()}

    def get(key: str) -> ScenarioResult:
        if key not in cache:
            info = jobs[key].result() if key in jobs else run_scenario(*args(key))
            cache[key] = ScenarioResult(key.partition("@")[0], info)
        return cache[key]

    yield get
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)
