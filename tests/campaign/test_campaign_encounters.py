"""Encounter generators: deterministic and seeded; every Imazu target's closest approach to
the nominal formation is zero (recomputed from the executor's nominal plan and the UO's own
kinematics, not with the generator's aiming code); random encounters stay in their ranges;
islands never reach the nominal path nor change the schedule."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from campaign import adapters
from campaign.encounters import (
    IMAZU,
    TARGET_GAP_M,
    BaseContexts,
    imazu_encounters,
    mission_from_description,
    random_encounters,
    uo_positions,
)
from campaign.spec import ImazuSpec, RandomSpec
from executor.level2.uos import UOSet
from executor.runtime import RuntimeConfig
from planner.nominal import build_plan


@pytest.fixture(scope="module")
def ctx():
    return BaseContexts(adapters.default_base(120.0)).get(90.0)


@pytest.fixture(scope="module")
def imazu(ctx):
    return imazu_encounters(ImazuSpec(), ctx)


def _nominal(mission, schedule):
    """The executor's nominal positions (K, N, 2) on its control grid, built here with the
    runtime's own configuration (not campaign.adapters.nominal_plan)."""
    cfg = RuntimeConfig()
    dt = max(1, int(round(cfg.physics_hz / cfg.control_hz))) / cfg.physics_hz
    ids = mission.ids
    rv = ids.index(int(mission.formation.reference_vehicle))
    plan = build_plan(schedule, ids, rv, mission.reference_speed, dt, mission.duration_s, cfg.ease_s,
                      max_accel=np.array([v.max_accel for v in mission.vehicles]),
                      max_speed=np.array([v.max_speed for v in mission.vehicles]))
    return plan, plan.ref_p[:, None, :] + plan.slot


def test_imazu_table_shape(imazu):
    counts = [len(IMAZU[s]) for s in range(1, 23)]
    assert counts == [1] * 4 + [2] * 7 + [3] * 11          # 4 single, 7 two-target, 11 three-target
    assert [e["class"] for e in imazu[:4]] == ["head-on", "crossing", "overtaking", "crossing"]
    assert {e["class"] for e in imazu[4:]} == {"multi"}
    assert [e["encounter"] for e in imazu] == [f"imazu-{i:02d}" for i in range(1, 23)]


def test_every_imazu_target_has_zero_closest_approach(ctx, imazu):
    bases = {"base": ctx.mission}
    schedule = adapters.plan(ctx.mission)      # the encounter maps are the base's (open water)
    plan, nominal = _nominal(replace(ctx.mission, duration_s=90.0), schedule)
    for e in imazu:
        m = mission_from_description(e, bases)
        assert m.map == ctx.mission.map and len(m.uos) == len(IMAZU[int(e["encounter"][-2:])])
        uos = UOSet(m.uos)
        worst = 0.0
        for j, u in enumerate(m.uos):
            # the UO's specified motion (constant velocity from position at t_spawn) ...
            live = plan.t >= u.t_spawn
            t = plan.t[live]
            p = np.asarray(u.position) + np.asarray(u.velocity) * (t - u.t_spawn)[:, None]
            d = np.min(np.hypot(*(nominal[live] - p[:, None, :]).transpose(2, 0, 1)), axis=1)
            k = int(np.argmin(d))
            # ... is what the runtime's UO kinematics report at that step
            present, pk, _ = uos.state(float(t[k]))
            assert present[j] and np.allclose(pk[j], p[k], atol=1e-12, rtol=0)
            worst = max(worst, float(d[k]))
        # 1e-6 m: the aim point is hit at a control step exactly (floating-point rounding only)
        assert worst < 1e-6, (e["encounter"], worst)
        speeds = sorted(round(float(np.hypot(*u.velocity)), 9) for u in m.uos)
        want = sorted(round(r * 2.058, 9) for _, r in IMAZU[int(e["encounter"][-2:])])
        assert speeds == want                                 # scaled to the reference speed


def test_imazu_courses_relative_to_formation(ctx, imazu):
    # the frame heading is 0 on the straight open-water route: course c (clockwise) has
    # velocity direction -c; situation 1 is head-on, 2 crosses from starboard to port
    e1, e2 = imazu[0]["uos"][0], imazu[1]["uos"][0]
    assert np.allclose(np.array(e1["velocity"]) / 2.058, [-1.0, 0.0], atol=1e-12)
    assert np.allclose(np.array(e2["velocity"]) / 2.058, [0.0, 1.0], atol=1e-12)
    assert e2["position"][1] < 0                              # starts on the starboard side


def test_generators_are_deterministic_and_count_stable(ctx):
    spec = RandomSpec(count=12, seed=4, uos=(0, 3), faults=0.5, islands=0.5, noise=(0.0, 0.05))
    a = random_encounters(spec, ctx)
    b = random_encounters(spec, ctx)
    assert json.dumps(a) == json.dumps(b)
    more = random_encounters(replace(spec, count=20), ctx)
    assert json.dumps(more[:12]) == json.dumps(a)            # a larger count keeps the first ones
    other = random_encounters(replace(spec, seed=5), ctx)
    assert json.dumps(other) != json.dumps(a)
    bases = {"base": ctx.mission}
    assert mission_from_description(a[3], bases) == mission_from_description(b[3], bases)
    assert json.dumps(imazu_encounters(ImazuSpec(), ctx)) == json.dumps(imazu_encounters(ImazuSpec(), ctx))


def test_random_encounters_respect_their_ranges(ctx):
    spec = RandomSpec(count=60, seed=11, uos=(1, 4), speed=(0.4, 1.6), radius=(0.35, 0.55),
                      noise=(0.01, 0.04), t_ca=(20.0, 40.0), fault_t=(10.0, 30.0), faults=0.5,
                      islands=0.0)
    dt = adapters.control_period_s()
    encs = random_encounters(spec, ctx)
    n_faults = 0
    for e in encs:
        p = e["params"]
        assert 1 <= p["p_n_uos"] == len(e["uos"]) <= 4
        for u in e["uos"]:
            assert 0.4 - 1e-12 <= math.hypot(*u["velocity"]) <= 1.6 + 1e-12
            assert 0.35 <= u["radius"] <= 0.55
        assert 0.01 <= e["sensor_noise_m"] <= 0.04
        assert 20.0 - dt / 2 <= p["p_t_ca_min"] <= p["p_t_ca_max"] <= 40.0 + dt / 2   # nearest control step
        for f in e["faults"]:
            n_faults += 1
            assert f["kind"] in ("runaway", "breakdown", "link_down") and 10.0 <= f["t"] <= 30.0
            if f["kind"] == "runaway":
                assert 2.0 <= f["duration_s"] <= 6.0 and math.hypot(*f["velocity"]) <= 0.9 * 4.0 + 1e-9
        assert len({u["id"] for u in e["uos"]}) == len(e["uos"]) and min(u["id"] for u in e["uos"]) == 101
    # 60 draws at p = 0.5: 95 % of binomial(60, 0.5) lies in [22, 38]
    assert 22 <= n_faults <= 38


def test_islands_never_reach_the_nominal_path(ctx):
    spec = RandomSpec(count=10, seed=3, uos=(1, 2), islands=1.0, island_radius=(2.0, 6.0))
    encs = random_encounters(spec, ctx)
    assert sum(len(e["islands"]) for e in encs) >= 10
    base_schedule = adapters.plan(ctx.mission)
    bases = {"base": ctx.mission}
    danger = max(v.danger_radius for v in ctx.mission.vehicles)
    for e in encs:
        m = mission_from_description(e, bases)
        assert len(m.map.obstacles) == len(e["islands"])
        sch = adapters.plan(m)                       # planned on the map with the islands
        assert sch.route == base_schedule.route and sch.segments == base_schedule.segments
        _, nominal = _nominal(m, sch)
        d = m.map.distance(nominal)                  # the map's own distance function
        # danger radius + tracking margin: what the planner keeps from every obstacle
        assert float(d.min()) >= danger + adapters.tracking_margin_m(), e["encounter"]
        for u in e["uos"]:                           # targets never cross an island
            t = np.linspace(u["t_spawn"], 90.0, 2000)
            gap = float(np.min(m.map.distance(uo_positions(u, t)))) - u["radius"]
            assert gap >= TARGET_GAP_M - 0.05, (e["encounter"], gap)   # 0.05: sampling between checks


def test_campaign_task_lists_are_deterministic():
    from pathlib import Path

    from campaign.encounters import expand, tasks
    from campaign.spec import load_campaign

    c = load_campaign(Path(__file__).resolve().parents[2] / "campaigns" / "smoke.yaml")
    first = tasks(c, expand(c)[0])
    second = tasks(c, expand(c)[0])
    assert json.dumps(first) == json.dumps(second)
    assert len(first) == 12 and len({t["task"] for t in first}) == 12
    assert first[0]["task"] == "imazu-01.predictive.s0"


def test_failing_task_gives_an_error_row(ctx):
    from campaign.worker import run_task

    desc = imazu_encounters(ImazuSpec(situations=(1,)), ctx)[0]
    task = {"task": "imazu-01.predictive.s0", "method": "predictive", "seed": 0,
            "encounter": {**desc, "base": "missing"}}
    row = run_task(task, {"base": ctx.mission})
    assert row["error"] == "KeyError: 'missing'" and row["error_kind"] == "task"
    assert row["p_situation"] == 1 and row["encounter_class"] == "head-on"
    row = run_task({**task, "method": "nosuch", "encounter": desc}, {"base": ctx.mission})
    assert row["error"] == "KeyError: 'nosuch'" and row["error_kind"] == "task"


@pytest.mark.parametrize("name,level2", [("predictive", "auto"), ("paper", "auto"),
                                         ("orca", "auto"), ("cbf", "auto"), ("none", "on")])
def test_every_method_flies_its_avoidance_policy(ctx, name, level2):
    from campaign.methods import METHODS, apply_method
    from executor.level2.policy import policy_names

    assert sorted(METHODS) == ["cbf", "none", "orca", "paper", "predictive"]
    mission, kwargs = apply_method(name, ctx.mission)
    assert mission.avoidance == name and name in policy_names()
    assert kwargs == {"level2": level2}     # none: Level 2 on, so faults still apply
