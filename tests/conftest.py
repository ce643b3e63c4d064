"""Checks that hold for every test: every plan a test makes through planner.api keeps the
route clearance along the smooth path its vehicles follow (tests/path_check.py)."""

from __future__ import annotations

import pytest

import formca  # noqa: F401  (before numpy loads: it pins numpy's SIMD kernels)


@pytest.fixture(autouse=True)
def _plans_keep_their_route_clearance(monkeypatch):
    """Wrap the schedule builder as planner.api calls it (every plan_report / plan /
    executor.runtime.plan_schedule / in-process CLI call goes through it), so that each plan
    whose corners the planner chose is checked: its smooth path nowhere closer to an
    obstacle or the bounds than the route clearance (1e-4 m: the schedule file's rounding).
    A caller's explicit circular ``corner_radius_m`` is not held to it."""
    import planner.api as api
    from tests.path_check import path_clearance_m

    original = api.build_schedule

    def checked(mp, mission, route, clearance_fn, params, **kw):
        res = original(mp, mission, route, clearance_fn, params, **kw)
        if params.corners is not None:
            need = api.route_clearance_m(mission)
            got = path_clearance_m(res.schedule, mp)
            assert got >= need - 1e-4, (
                f"the smooth path of {mp.name} comes {got:.4f} m from an obstacle or the "
                f"bounds, below its route clearance {need:.4f} m")
        return res

    monkeypatch.setattr(api, "build_schedule", checked)
