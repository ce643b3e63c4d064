"""Formations that bend with the route (docs/design.md): a 90-degree turn right behind a gap.
Every vehicle of the single file follows its curvilinear slot in the nominal motion, where a
formation rigid in the route's tangent frame would swing its tail across the wall."""

from __future__ import annotations

import numpy as np
import pytest

from executor.runtime import nominal_plan
from formats.maps import Box, Map
from formats.mission import load_mission
from planner.api import plan_report

pytestmark = pytest.mark.scenario

#: A north-south wall (x 29-31) pierced by a 4 m gap at y 0-4; the goal lies south of the
#: gap's east side, so the route turns right by about 80 degrees just behind the gap.
TURN = Map(name="turn-gap", bounds=(0.0, -40.0, 60.0, 40.0), start=(5.0, 2.0), goal=(37.0, -25.0),
           obstacles=(Box((30.0, 22.0), (2.0, 36.0)), Box((30.0, -22.0), (2.0, 44.0))))


def _mission():
    from dataclasses import replace
    from pathlib import Path

    base = load_mission(Path(__file__).resolve().parents[2] / "missions" / "maze5.yaml")
    return replace(base, map=TURN)


def _positions(path, sigma, rel):
    """Slots by the definition, written out: the path point at sigma + along (straight beyond
    the path's ends) moved by cross along its left normal; rows (K, N, 2)."""
    q = sigma[:, None] + rel[..., 0]
    qc = np.clip(q, 0.0, path.length)
    h = path.heading(qc)
    t = np.stack([np.cos(h), np.sin(h)], -1)
    n = np.stack([-np.sin(h), np.cos(h)], -1)
    return path.position(qc) + (q - qc)[..., None] * t + rel[..., 1:2] * n


def test_single_file_bends_with_a_turn_behind_a_gap():
    mission = _mission()
    rep = plan_report(TURN, mission)
    sch = rep.schedule
    files = [g for g in sch.segments if g.formation == "single-file"]
    assert len(files) == 1
    g = files[0]
    path = sch.path()
    # the route turns by more than 60 degrees within 10 m after the gap (x = 31)
    sig_gap = float(path.sigma_at(np.interp(31.0, np.asarray(sch.route)[:, 0], np.arange(len(sch.route)))))
    assert sig_gap > 0
    h = np.unwrap(path.heading(np.linspace(0.0, path.length, 2001)))
    assert h.max() - h.min() > np.radians(60.0)
    # the nominal: away from transitions, every vehicle within 0.05 m of its curvilinear slot
    plan = nominal_plan(mission, sch, float(mission.duration_s), assemble=False)
    ids = list(mission.ids)
    rv = ids.index(rep.result.reference_vehicle)
    steady = (plan.s >= g.s_start + sch.transition_m) & (plan.s <= g.s_end)
    assert steady.sum() > 100
    offs = sch.offsets_at(plan.s[steady])
    rel = offs - offs[:, rv:rv + 1]
    want = _positions(path, plan.sigma[steady], rel)
    got = plan.ref_p[steady, None, :] + plan.slot[steady]
    assert np.hypot(*(got - want).transpose(2, 0, 1)).max() <= 0.05
    # every vehicle keeps its danger radius from the wall there
    rd = np.array([mission.vehicle(i).danger_radius for i in ids])
    assert (TURN.distance(got) - rd[None]).min() >= 0.0
    # the same offsets rigid in the tangent frame at the RV swing the file's tail into the wall
    c, s = np.cos(path.heading(plan.sigma[steady])), np.sin(path.heading(plan.sigma[steady]))
    rigid = plan.ref_p[steady, None, :] + np.stack(
        [c[:, None] * rel[..., 0] - s[:, None] * rel[..., 1],
         s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]], -1)
    assert (TURN.distance(rigid) - rd[None]).min() < -0.5
    assert sch.validation.collision_free
    assert sch.validation.closed_loop_min_clearance_m is not None
