"""The vehicle model as a campaign axis (`models:`): the loader's one-line errors; task ids
without a model part for `[point]` (the default) and with one otherwise; the mission of an
`otter` task (vessels with the hull's radius, 1.6 / 3.0 m zones, limits within the hull's, no
water drag, slots scaled to >= 6 m apart, the same UOs); the documents of a `[point]`
campaign unchanged; a tiny real sweep over two models and its `--resume`; the report split by
model."""

from __future__ import annotations

import copy
import itertools
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import yaml

from campaign import adapters
from campaign.encounters import expand, mission_from_description, task_mission, tasks
from campaign.report import envelope, load_results, model_comparison, models, write_report
from campaign.results import read_table, write_table
from campaign.spec import DEFAULT_MODELS, load_campaign
from campaign.worker import base_row
from formats.errors import InputError
from formats.hull import builtin_hull
from formats.mission import VEHICLE_DEFAULTS, parse_mission
from formats.yamlio import Node

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "campaigns" / "smoke.yaml"
OTTER = builtin_hull("otter")


def _campaign(tmp_path: Path, doc: dict, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return p


def _smoke(**changes: Any) -> dict:
    doc = yaml.safe_load(SMOKE.read_text())
    doc.update(changes)
    return doc


def _expanded(path: Path):
    c = load_campaign(path)
    encs, bases = expand(c)
    return c, tasks(c, encs), bases


# ----------------------------------------------------------------------------- the loader

MINI = {"name": "m", "duration_s": 20, "route_m": 40, "methods": ["none"],
        "encounters": [{"standard": {"set": "imazu", "situations": [1], "t_ca": 8, "spawn_lead_s": 6}}]}


@pytest.mark.parametrize("value,where,words", [
    ("otter", "models", "expected a list"),
    ({"otter": 1}, "models", "expected a list"),
    ([], "models", "at least 1"),
    (["point", "point"], "models[1]", "model 'point' is listed twice"),
    (["otter", "boat"], "models[1]", "must be one of point, otter, got 'boat'"),
    ([3], "models[0]", "expected a non-empty string"),
    ([None], "models[0]", "expected a non-empty string"),
])
def test_models_errors_are_one_line_with_key_path(tmp_path, value, where, words):
    p = _campaign(tmp_path, {**MINI, "models": value})
    with pytest.raises(InputError) as ei:
        load_campaign(p)
    line = str(ei.value)
    assert "\n" not in line and ei.value.exit_code == 2
    assert line.startswith(f"{p}: {where}: ") and words in line, line


def test_models_values_and_default(tmp_path):
    assert load_campaign(_campaign(tmp_path, MINI)).models == DEFAULT_MODELS == ("point",)
    c = load_campaign(_campaign(tmp_path, {**MINI, "models": ["otter", "point"]}))
    assert c.models == ("otter", "point") and c.model_in_ids


def test_vessel_fleet_the_parser_rejects_stops_the_campaign(tmp_path):
    """A base whose reference speed the Otter cannot reach: one line at models[k]."""
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(
        {"name": "m", "bounds": [-30, -40, 110, 40], "start": [0, 0], "goal": [60, 0]}))
    (tmp_path / "fast.yaml").write_text(yaml.safe_dump(
        {"name": "fast", "map": "map.yaml", "reference_speed": 3.5, "vehicles": [{"id": 1}, {"id": 2}],
         "formation": {"reference": {1: [0, 0], 2: [-3, 0]}, "topology": ["1->2"]}}))
    p = _campaign(tmp_path, {**MINI, "base": "fast.yaml", "models": ["point", "otter"]})
    with pytest.raises(InputError) as ei:
        expand(load_campaign(p))
    line = str(ei.value)
    assert "\n" not in line and line.startswith(f"{p}: models[1]: ")
    assert "otter fleet" in line and "reference_speed" in line, line


# ----------------------------------------------------------------------------- task ids

def test_ids_without_models_are_the_old_ones(tmp_path):
    _, default, _ = _expanded(SMOKE)
    old = [f"{e}.{m}.s0" for e in ("imazu-01", "imazu-05", "random-s7-00000", "random-s7-00001")
           for m in ("predictive", "paper", "orca")]
    assert [t["task"] for t in default] == old
    assert {t["model"] for t in default} == {"point"}
    _, explicit, _ = _expanded(_campaign(tmp_path, _smoke(models=["point"])))
    assert [t["task"] for t in explicit] == old


def test_ids_with_models_carry_the_model(tmp_path):
    _, two, _ = _expanded(_campaign(tmp_path, _smoke(models=["point", "otter"])))
    ids = [t["task"] for t in two]
    assert len(ids) == len(set(ids)) == 24
    assert ids[:4] == ["imazu-01.predictive.point.s0", "imazu-01.predictive.otter.s0",
                       "imazu-01.paper.point.s0", "imazu-01.paper.otter.s0"]
    for t in two:
        enc, method, model, seed = t["task"].split(".")
        assert (enc, method, model, seed) == (t["encounter"]["encounter"], t["method"], t["model"],
                                             f"s{t['seed']}")
    _, one, _ = _expanded(_campaign(tmp_path, _smoke(models=["otter"]), "o.yaml"))
    assert [t["task"] for t in one] == [i for i in ids if ".otter." in i]


# ----------------------------------------------------------------------------- the otter mission

def _pairwise(ref: dict) -> list[float]:
    pts = list(ref.values())
    return [math.dist(a, b) for a, b in itertools.combinations(pts, 2)]


@pytest.fixture(scope="module")
def two_models(tmp_path_factory):
    """smoke.yaml with models [point, otter] and water drag for every point vehicle."""
    tmp = tmp_path_factory.mktemp("models")
    p = _campaign(tmp, _smoke(models=["point", "otter"], vehicle_defaults={"water_drag_per_s": 0.5}))
    return _expanded(p)


@pytest.mark.parametrize("encounter", ["imazu-05", "random-s7-00001"])
def test_otter_mission_document(two_models, encounter):
    _, ts, bases = two_models
    by = {(t["encounter"]["encounter"], t["method"], t["model"]): t for t in ts}
    point = task_mission(by[(encounter, "predictive", "point")], bases)
    otter = task_mission(by[(encounter, "predictive", "otter")], bases)
    doc = adapters.mission_document(otter)
    assert len(doc["vehicles"]) == 3
    for d in doc["vehicles"]:
        assert d["model"] == "otter" and "water_drag_per_s" not in d and "mass_kg" not in d
        assert (d["radius"], d["danger_radius"], d["alert_radius"]) == (1.14, 1.6, 3.0)
        assert d["max_speed"] <= OTTER.max_speed_mps and d["max_accel"] <= OTTER.max_accel_mps2
    assert 1.14 == math.ceil(OTTER.circumscribed_radius_m * 100) / 100
    for v in otter.vehicles:
        assert v.model == "otter" and v.hull is not None and v.hull.name == "otter"
        assert v.water_drag_per_s == 0.0 and v.mass_kg == OTTER.mass_kg
        assert v.max_speed <= OTTER.max_speed_mps and v.max_accel <= OTTER.max_accel_mps2
    assert all(v.water_drag_per_s == 0.5 and v.hull is None for v in point.vehicles)
    # the slots: one uniform factor, any two >= 2 x alert_radius apart
    ref_p, ref_o = point.formation.reference, otter.formation.reference
    k = 6.0 / min(_pairwise(ref_p))
    assert k > 1.0
    for i in ref_p:
        assert ref_o[i] == pytest.approx((k * ref_p[i][0], k * ref_p[i][1]), abs=1e-12)
    assert min(_pairwise(ref_o)) >= 6.0 - 1e-9
    assert {i: tuple(p) for i, p in doc["formation"]["reference"].items()} == dict(ref_o)
    assert otter.formation.edges == point.formation.edges
    assert otter.formation.reference_vehicle == point.formation.reference_vehicle
    # the encounter is the same, shifted by the vessels' longer start ramp: UOs and faults
    # later by the lag, the run longer by twice it (the goal ramp); map and world the same
    lag = adapters.model_lag_s(otter.vehicles, float(otter.reference_speed))
    assert lag == pytest.approx(0.5 * (1.5 * otter.reference_speed / (0.2 * min(
        v.max_accel for v in otter.vehicles)) - 2.0), rel=1e-12)
    assert 3.0 < lag < 5.0                                   # 3.95 s at 2.058 m/s
    assert adapters.model_lag_s(point.vehicles, float(point.reference_speed)) == 0.0
    assert otter.uos == tuple(replace(u, t_spawn=u.t_spawn + lag) for u in point.uos)
    assert otter.faults == tuple(replace(f, t=f.t + lag) for f in point.faults)
    assert otter.duration_s == pytest.approx(point.duration_s + 2.0 * lag, abs=1e-12)
    assert otter.map == point.map
    assert (otter.environment, otter.comms) == (point.environment, point.comms)
    # the document keeps the model: parsed again, the fleet is the same vessels
    again = parse_mission(Node(copy.deepcopy(doc), "<doc>"), map_override=otter.map)
    assert again.vehicles == otter.vehicles


def test_vessels_already_in_a_mission_are_left_alone():
    base = adapters.load_mission(ROOT / "missions" / "paper_otter.yaml")
    assert adapters.with_model(base, "otter") is base
    assert adapters.with_model(base, "point") is base
    # and their document carries the model and the reference speed
    doc = adapters.mission_document(base)
    assert [d["model"] for d in doc["vehicles"]] == ["otter"] * 3
    assert doc["reference_speed"] == base.reference_speed
    assert parse_mission(Node(doc, "<doc>"), map_override=base.map).vehicles == base.vehicles


# ----------------------------------------------------------------------------- [point] unchanged

def _old_mission_document(mission) -> dict:
    """campaign.adapters.mission_document as it was before vessel models (verbatim)."""
    vehicles = []
    for v in mission.vehicles:
        d: dict[str, Any] = {"id": int(v.id), **{k: float(getattr(v, k)) for k in VEHICLE_DEFAULTS}}
        if v.start is not None:
            d["start"] = [float(v.start[0]), float(v.start[1])]
        vehicles.append(d)
    f = mission.formation
    formation: dict[str, Any] = {
        "reference": {int(i): [float(p[0]), float(p[1])] for i, p in f.reference.items()},
        "topology": [f"{a}->{b}" for a, b in f.edges],
        "reference_vehicle": f.reference_vehicle}
    return {"name": mission.name, "map": "<map of the mission>", "vehicles": vehicles,
            "formation": formation}


def _bytes(doc: dict) -> bytes:
    return json.dumps(doc, sort_keys=True).encode()


def test_point_campaign_documents_and_rows_are_unchanged(tmp_path):
    _, default, bases_d = _expanded(SMOKE)
    _, explicit, bases_e = _expanded(_campaign(tmp_path, _smoke(models=["point"])))
    assert len(default) == len(explicit) == 12
    for td, te in zip(default, explicit):
        assert td == te                                   # the same task dicts, ids included
        before = mission_from_description(td["encounter"], bases_d)     # the old worker path
        md, me = task_mission(td, bases_d), task_mission(te, bases_e)
        assert md == before and me == before
        assert _bytes(adapters.mission_document(md)) == _bytes(_old_mission_document(before))
        assert _bytes(adapters.mission_document(me)) == _bytes(adapters.mission_document(md))
        # the same rows, and the model column
        row = base_row(td)
        assert row.pop("model") == "point"
        assert row == {k: v for k, v in base_row(te).items() if k != "model"}
    # a [point, otter] campaign's point tasks fly the same missions as the default campaign's
    _, two, bases_t = _expanded(_campaign(tmp_path, _smoke(models=["point", "otter"]), "t.yaml"))
    points = [t for t in two if t["model"] == "point"]
    for td, tp in zip(default, points):
        assert tp["task"] == td["task"].replace(".s0", ".point.s0")
        assert _bytes(adapters.mission_document(task_mission(tp, bases_t))) == \
            _bytes(adapters.mission_document(task_mission(td, bases_d)))


# ----------------------------------------------------------------------------- a real sweep

SWEEP = {"name": "models4", "duration_s": 15, "route_m": 40, "methods": ["none"],
         "models": ["point", "otter"],
         "encounters": [{"standard": {"set": "imazu", "situations": [1], "t_ca": 8, "spawn_lead_s": 6}},
                        {"random": {"count": 1, "seed": 3, "uos": [1, 1], "t_ca": [6, 10],
                                    "spawn_lead_s": 5}}]}


@pytest.mark.scenario
def test_tiny_sweep_over_two_models_and_resume(tmp_path):
    from tests.campaign.test_campaign_sweep import _sweep

    p = _campaign(tmp_path, SWEEP)
    out = tmp_path / "out"
    r = _sweep(str(p), "--out", str(out), "--workers", "1")
    assert r.returncode == 0, r.stderr
    rows = read_table(out / "results.parquet")
    keys = sorted(f"{e}.none.{m}.s0" for e in ("imazu-01", "random-s3-00000") for m in ("point", "otter"))
    assert sorted(rows) == keys and len(rows) == 4
    for k, row in rows.items():
        assert row["model"] == k.split(".")[2]
        assert row["error"] is None, row["error"]
        if row["model"] == "point":
            assert row["sim_time_s"] == 15.0
        else:                        # the run lengthened by twice the vessels' ramp lag
            base = adapters.with_model(adapters.default_base(40.0), "otter")
            lag = adapters.model_lag_s(base.vehicles, float(base.reference_speed))
            assert abs(row["sim_time_s"] - (15.0 + 2.0 * lag)) < 0.05
    assert sorted(r["model"] for r in rows.values()) == ["otter", "otter", "point", "point"]
    import pyarrow.parquet as pq

    assert str(pq.read_table(out / "results.parquet").schema.field("model").type) == "string"
    assert json.loads((out / "sweep.json").read_text())["models"] == ["point", "otter"]
    md = (out / "report.md").read_text()
    assert "| class | method | model | runs |" in md
    again = _sweep(str(p), "--out", str(out), "--workers", "1", "--resume")
    assert again.returncode == 0, again.stderr
    assert "4 tasks, 0 run now, 4 already recorded" in again.stdout
    assert read_table(out / "results.parquet") == rows


# ----------------------------------------------------------------------------- the report

def _row(task: str, model: str | None, *, danger=0, gap=0.5, error=None, gen="imazu", **p) -> dict:
    enc, method = task.split(".")[:2]
    row = {"task": task, "encounter": enc, "generator": gen, "encounter_class": "head-on",
           "method": method, "seed": 0, "error": error, "error_kind": "task" if error else None,
           "p_speed_max": 1.0, "p_situation": 1 if gen == "imazu" else None,
           "p_n_faults": 0 if gen == "random" else None}
    if model is not None:
        row["model"] = model
    if not error:
        row.update(danger_violations=danger, fleet_collisions=0, collisions=0, goal_reached=True,
                   min_separation_m=gap, max_formation_error_m=1.0, final_formation_error_m=0.01,
                   sim_time_s=60.0, extra_path_m=1.0)
    row.update(p)
    return row


def _table(md: str, title: str) -> list[list[str]]:
    part = md.split(f"## {title}\n")[1].split("\n## ")[0]
    return [[c.strip() for c in line.strip("|").split("|")] for line in part.splitlines()
            if line.startswith("|") and not line.startswith("|---")]


def test_report_splits_every_table_by_model(tmp_path):
    rows = []
    for model, danger in (("point", 0), ("otter", 1)):
        for i in range(4):
            rows.append(_row(f"imazu-{i + 1:02d}.none.{model}.s0", model, danger=int(danger and i < 2),
                             gap=0.3 if model == "point" else 0.9))
            rows.append(_row(f"random-s1-{i:05d}.none.{model}.s0", model, gen="random",
                             danger=danger, p_current_mps=0.1 * i))
            rows.append(_row(f"random-s1-{i:05d}.orca.{model}.s0", model, gen="random",
                             p_current_mps=0.1 * i))
    rows.append(_row("imazu-09.none.otter.s0", "otter", error="PlanningError: too narrow"))
    write_table(rows, tmp_path / "results.parquet")
    md = open(write_report(tmp_path), encoding="utf-8").read()
    assert "Vehicle models: point, otter." in md
    imz = _table(md, "Imazu situations")
    assert imz[0][:4] == ["class", "method", "model", "runs"]
    cells = {(r[0], r[1], r[2]): r for r in imz[1:]}
    assert list(cells) == [("head-on", "none", "point"), ("head-on", "none", "otter")]
    assert cells[("head-on", "none", "point")][3:5] == ["4", "0"]
    assert cells[("head-on", "none", "otter")][3:5] == ["4", "1"]               # 4 runs, 1 error
    assert cells[("head-on", "none", "otter")][5].startswith("2/4 = 0.500")
    assert cells[("head-on", "none", "point")][5].startswith("0/4 = 0.000")
    rnd = _table(md, "Random encounters")
    assert [r[1:3] for r in rnd[1:]] == [["none", "point"], ["none", "otter"], ["orca", "point"],
                                        ["orca", "otter"]]
    assert _table(md, "With and without a fault")[0][:4] == ["generator", "faults", "method", "model"]
    rob = _table(md, "Robustness: current, delay, loss")
    assert rob[0][:4] == ["axis", "bin", "method", "model"]
    assert {r[3] for r in rob[1:]} == {"point", "otter"}
    env = _table(md, "Robustness envelope")
    assert [r[:2] for r in env[1:]] == [["none", "point"], ["none", "otter"], ["orca", "point"],
                                       ["orca", "otter"]]
    assert _table(md, "Errors")[1] == ["none", "otter", "task", "PlanningError: too narrow", "1"]
    df = load_results(tmp_path)
    assert models(df) == ["point", "otter"]
    assert "![P(danger entry), P(fleet collision) and goal reached per method and model](models.png)" in md
    assert (tmp_path / "models.png").stat().st_size > 10_000
    comp = {(r["method"], r["model"]): r for r in model_comparison(df)}
    assert list(comp) == [("none", "point"), ("none", "otter"), ("orca", "point"), ("orca", "otter")]
    assert comp[("none", "otter")] == {"method": "none", "model": "otter", "runs": 8, "danger": 6,
                                       "collision": 0, "goal": 8}
    assert comp[("none", "point")]["danger"] == 0 and comp[("orca", "otter")]["runs"] == 4
    e = envelope(df)
    assert e[("current", "none", "otter")] is not None and e[("current", "none", "point")] is None


def test_report_with_one_model_is_as_before(tmp_path):
    rows = [_row(f"imazu-{i + 1:02d}.none.s0", "point", danger=int(i == 0)) for i in range(3)]
    rows.append(_row("imazu-04.none.s0", "point", error="RuntimeError: x"))
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    write_table(rows, tmp_path / "a" / "results.parquet")
    write_table([{k: v for k, v in r.items() if k != "model"} for r in copy.deepcopy(rows)],
                tmp_path / "b" / "results.parquet")
    a = open(write_report(tmp_path / "a"), encoding="utf-8").read()
    b = open(write_report(tmp_path / "b"), encoding="utf-8").read()
    assert a == b and "model" not in a
    assert not (tmp_path / "a" / "models.png").exists()


def test_a_vessel_only_report_names_its_model():
    """Rows of one model other than point: the tables still name the model; point rows
    alone do not get the column."""
    import pandas as pd

    from campaign.report import several_models

    assert several_models(pd.DataFrame({"method": ["none"], "model": ["otter"]}))
    assert not several_models(pd.DataFrame({"method": ["none"], "model": ["point"]}))
    assert several_models(pd.DataFrame({"method": ["none", "none"], "model": ["point", "otter"]}))


def test_the_standard_campaign_on_both_models_is_the_standard_campaign():
    """campaigns/standard_models.yaml is campaigns/standard.yaml with `models: [point,
    otter]`: the same encounter generators, methods, seeds, route and duration, so its
    point rows are the standard campaign's encounters (10,220 tasks)."""
    from campaign.spec import load_campaign

    std = load_campaign(ROOT / "campaigns" / "standard.yaml")
    both = load_campaign(ROOT / "campaigns" / "standard_models.yaml")
    assert both.models == ("point", "otter") and std.models == ("point",)
    assert both.encounters == std.encounters
    assert (both.methods, both.seeds, both.route_m, both.duration_s) == (
        std.methods, std.seeds, std.route_m, std.duration_s)
    assert both.base == std.base and both.model_in_ids
    n_enc = sum(getattr(e, "count", 0) for e in both.encounters) + 22
    assert n_enc * len(both.methods) * len(both.models) * len(both.seeds) == 10_220


def test_the_cost_campaign_is_the_standard_campaigns_first_random_encounters():
    """campaigns/models_cost.yaml (docs/performance.md, "Campaign throughput") flies random
    encounters 0-39 of the standard campaign, the same generator and base, under three
    methods on both models: 240 tasks, each id one of standard_models.yaml's."""
    from campaign.encounters import expand, tasks
    from campaign.spec import load_campaign

    std = load_campaign(ROOT / "campaigns" / "standard_models.yaml")
    cost = load_campaign(ROOT / "campaigns" / "models_cost.yaml")
    rnd = [e for e in std.encounters if hasattr(e, "count")][0]
    assert cost.encounters == (replace(rnd, count=40, where="encounters[0].random"),)
    assert (cost.base, cost.route_m, cost.duration_s, cost.models) == (
        std.base, std.route_m, std.duration_s, ("point", "otter"))
    assert cost.methods == ("predictive", "orca", "cbf")
    ids = [t["task"] for t in tasks(cost, expand(cost)[0])]
    assert len(ids) == 240 and set(ids) <= {t["task"] for t in tasks(std, expand(std)[0])}


@pytest.mark.parametrize("encounter, method, t_fleet, final_m", [
    ("imazu-07", "paper", 67.3, 0.21), ("imazu-04", "predictive", 65.5, 0.72)])
def test_a_vessel_fleet_ends_on_arrival(tmp_path, encounter, method, t_fleet, final_m):
    """A vessel cannot hold a point (the autopilot is forward-only): after arriving it
    loiters about the goal, and a vessel formation never settles to settle_tol_m. The RV's
    goal counts when it came within goal_tol_m of the goal while the nominal reference
    point was within it too (a ``goal_arrived`` event); the run ends settle_hold_s after
    every member has come within goal_tol_m of its end slot (``fleet_arrived``), as a point
    run ends when its formation has settled. Measured on Otters: under `paper` in Imazu-07
    the fleet has arrived at 67.3 s and the run ends with the RV 0.21 m off the goal; under
    `predictive` in Imazu-04 the RV passes the goal ahead of its reference, before the
    plan's arrival time (68.2 s), the fleet has arrived at 65.5 s and the RV ends 0.72 m
    off the goal."""
    import numpy as np

    from campaign.encounters import task_mission
    from campaign.methods import apply_method
    from campaign.worker import cached_schedule, run_task
    from executor.runtime import RuntimeConfig

    doc = {"name": "arrival", "route_m": 120, "duration_s": 90, "models": ["otter"],
           "methods": [method], "seeds": [0],
           "encounters": [{"standard": {"set": "imazu", "t_ca": 30, "spawn_lead_s": 20}}]}
    c, ts, bases = _expanded(_campaign(tmp_path, doc))
    task = next(t for t in ts if t["encounter"]["encounter"] == encounter)
    row = run_task(task, bases, keep_runs=True)
    assert row["error"] is None and row["goal_reached"] is True and row["completed"] is True
    files = row["_files"]
    events = [json.loads(line) for line in files["events.jsonl"].decode().splitlines()]
    arrived = [e for e in events if e["type"] == "goal_arrived"]
    fleet = [e for e in events if e["type"] == "fleet_arrived"]
    assert len(arrived) == 1 and len(fleet) == 1
    tol, hold = RuntimeConfig.goal_tol_m, RuntimeConfig.settle_hold_s
    assert arrived[0]["vehicle"] == row["reference_vehicle"] and arrived[0]["distance_m"] <= tol
    assert fleet[0]["members"] == 3 and fleet[0]["t"] >= arrived[0]["t"]
    assert fleet[0]["t"] == pytest.approx(t_fleet, abs=0.01)
    mission, _ = apply_method(method, task_mission(task, bases))
    plan, _ = adapters.nominal_plan(mission, cached_schedule(mission)[0])
    k = int(np.searchsorted(plan.t, arrived[0]["t"] - 1e-9))
    assert math.hypot(*(plan.ref_p[k] - np.array([120.0, 0.0]))) <= tol
    lines = files["trajectory.csv"].decode().splitlines()
    head = lines[0].split(",")
    last = [r.split(",") for r in lines[1:]]
    t_end = max(float(r[0]) for r in last)
    # the run ends settle_hold_s after the fleet's arrival (to the log step), long before
    # duration_s
    assert t_end == pytest.approx(fleet[0]["t"] + hold, abs=0.06)
    assert row["sim_time_s"] < mission.duration_s - 10.0
    rv = [r for r in last if float(r[0]) == t_end and r[1] == str(row["reference_vehicle"])][0]
    x, y = float(rv[head.index("x")]), float(rv[head.index("y")])
    assert math.hypot(x - 120.0, y) == pytest.approx(final_m, abs=0.05)
    if method == "predictive":
        assert arrived[0]["t"] < plan.t_arrive


def test_a_late_vessel_rv_docks(tmp_path):
    """Random encounter 45 of the standard campaign under `predictive` on Otters: the RV is
    still 4.5 m off the goal when the reference stops there. Under the formation controller
    alone it orbits the goal, from 70 s on 1.18-1.94 m out, until duration_s (97.9 s):
    turning hard needs full differential thrust, which drives the hull ahead. The terminal
    approach (executor/pipeline.py ``DockStage``) brakes, turns and steers it in from
    4.56 m (a ``terminal_approach`` event per vessel at 64.3 s, when the reference reaches
    the goal): the RV arrives at 67.8 s, the fleet at 68.8 s, and the run ends at 69.8 s
    with the goal reached and no danger entry."""
    from campaign.worker import run_task

    doc = {"name": "late", "route_m": 120, "duration_s": 90, "models": ["otter"],
           "methods": ["predictive"], "seeds": [0],
           "encounters": [{"random": {"count": 46, "seed": 1, "uos": [1, 4], "speed": [0.3, 2.0],
                                      "radius": [0.3, 0.7], "t_ca": [15, 45], "spawn_lead_s": 20,
                                      "noise": [0.0, 0.05], "faults": 0.2, "islands": 0.3,
                                      "island_radius": [2, 6]}}]}
    c, ts, bases = _expanded(_campaign(tmp_path, doc))
    task = next(t for t in ts if t["task"] == "random-s1-00045.predictive.otter.s0")
    row = run_task(task, bases, keep_runs=True)
    assert row["error"] is None and row["goal_reached"] is True
    assert row["danger_violations"] == 0 and row["fleet_collisions"] == 0
    events = [json.loads(line) for line in row["_files"]["events.jsonl"].decode().splitlines()]
    t = {e["type"]: e["t"] for e in events if e["type"] in ("goal_arrived", "fleet_arrived")}
    assert t["goal_arrived"] == pytest.approx(67.8, abs=0.1)
    assert t["fleet_arrived"] == pytest.approx(68.8, abs=0.1)
    assert row["sim_time_s"] == pytest.approx(69.8, abs=0.1)
    # every vessel starts its approach once, when the reference reaches the goal (64.3 s)
    docks = {e["vehicle"]: e for e in events if e["type"] == "terminal_approach"}
    assert sorted(docks) == [1, 2, 3] and len(docks) == sum(
        e["type"] == "terminal_approach" for e in events)
    assert all(e["t"] == pytest.approx(64.3, abs=0.05) for e in docks.values())
    assert docks[2]["distance_m"] == pytest.approx(4.56, abs=0.01)


def test_a_point_fleet_still_ends_when_settled(tmp_path):
    """The arrival end is the vessels' alone: point vehicles hold station, so a point run
    ends once every formation error has stayed below settle_tol_m for settle_hold_s, and
    logs no ``fleet_arrived`` (Imazu-07 under `paper`, as the Otters above)."""
    from campaign.worker import run_task
    from executor.runtime import RuntimeConfig

    doc = {"name": "arrival", "route_m": 120, "duration_s": 90, "models": ["point"],
           "methods": ["paper"], "seeds": [0],
           "encounters": [{"standard": {"set": "imazu", "t_ca": 30, "spawn_lead_s": 20}}]}
    c, ts, bases = _expanded(_campaign(tmp_path, doc))
    task = next(t for t in ts if t["encounter"]["encounter"] == "imazu-07")
    row = run_task(task, bases, keep_runs=True)
    assert row["error"] is None and row["goal_reached"] is True and row["completed"] is True
    types = [json.loads(line)["type"] for line in row["_files"]["events.jsonl"].decode().splitlines()]
    assert "fleet_arrived" not in types and "goal_arrived" not in types
    assert row["final_formation_error_m"] < RuntimeConfig.settle_tol_m
    assert row["sim_time_s"] < 90.0
