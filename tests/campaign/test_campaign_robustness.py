"""Disturbance axes and the robustness report: generated encounters draw current, gust,
delay, loss and burst values in their ranges, after every other draw (the descriptions of a
campaign without axes are pinned), carry them as mission keys and p_* columns; the report's
per-axis tables, envelope and predictive-vs-orca comparison count a synthetic table right;
Newcombe's interval and the median interval match published values."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from campaign import adapters
from campaign.encounters import (
    DISTURBANCE_COLUMNS,
    GUST_TAU_S,
    PARAM_COLUMNS,
    BaseContexts,
    expand,
    imazu_encounters,
    mission_from_description,
    random_encounters,
    tasks,
)
from campaign.report import (
    FIG_ROBUST,
    axis_bins,
    axis_edges,
    comparison,
    envelope,
    load_results,
    write_report,
)
from campaign.results import write_table
from campaign.spec import Disturbances, ImazuSpec, RandomSpec, load_campaign
from campaign.stats import median_interval, newcombe_difference, wilson_interval
from formats.errors import InputError
from formats.mission import Mission

ROOT = Path(__file__).resolve().parents[2]

ALL_AXES = Disturbances(current=(0.2, 1.0), gust=(0.5, 2.0), delay_s=(0.1, 0.9), loss=(0.0, 0.8),
                        burst=((0.0, 0.1), (0.2, 0.5), (0.5, 1.0)))

#: The description keys of an encounter without disturbance axes.
PLAIN_KEYS = {"encounter", "generator", "class", "base", "duration_s", "uos", "faults", "islands",
              "sensor_noise_m", "params"}


@pytest.fixture(scope="module")
def ctx():
    return BaseContexts(adapters.default_base(120.0)).get(90.0)


def _mission_has_world() -> bool:
    return {"environment", "comms"} <= {f.name for f in fields(Mission)}


# ----------------------------------------------------------------------------- generation

def test_random_axes_in_range_in_columns_and_mission_keys(ctx):
    spec = RandomSpec(count=40, seed=9, uos=(1, 3), disturbances=ALL_AXES)
    encs = random_encounters(spec, ctx, vehicles={"water_drag_per_s": 0.5})
    for e in encs:
        p = e["params"]
        assert set(DISTURBANCE_COLUMNS) <= set(p) and set(p) == set(PARAM_COLUMNS) | set(DISTURBANCE_COLUMNS)
        assert 0.2 <= p["p_current_mps"] <= 1.0 and -180.0 <= p["p_current_dir_deg"] < 180.0
        assert 0.5 <= p["p_gust_n"] <= 2.0 and 0.1 <= p["p_delay_s"] <= 0.9 and 0.0 <= p["p_loss"] <= 0.8
        assert 0.0 <= p["p_burst_p_good_bad"] <= 0.1 and 0.2 <= p["p_burst_p_bad_good"] <= 0.5
        assert 0.5 <= p["p_burst_loss_bad"] <= 1.0
        a = math.radians(p["p_current_dir_deg"])
        v = e["environment"]["current"]["velocity"]
        assert v == pytest.approx([p["p_current_mps"] * math.cos(a), p["p_current_mps"] * math.sin(a)],
                                  abs=1e-12)
        assert e["environment"]["wind"] == {"force_n": [0.0, 0.0], "gust_sigma_n": p["p_gust_n"],
                                            "gust_tau_s": GUST_TAU_S}
        assert e["comms"] == {"delay_s": p["p_delay_s"], "loss": p["p_loss"],
                              "burst": {"p_good_bad": p["p_burst_p_good_bad"],
                                        "p_bad_good": p["p_burst_p_bad_good"],
                                        "loss_bad": p["p_burst_loss_bad"]}}
        assert e["vehicles"] == {"water_drag_per_s": 0.5}
    speeds = [e["params"]["p_current_mps"] for e in encs]
    assert max(speeds) - min(speeds) > 0.4                    # really drawn, not a constant
    assert json.dumps(encs) == json.dumps(random_encounters(spec, ctx, vehicles={"water_drag_per_s": 0.5}))
    other = random_encounters(replace(spec, seed=10), ctx)
    assert [e["params"]["p_loss"] for e in other] != [e["params"]["p_loss"] for e in encs]


def test_one_axis_leaves_the_others_null(ctx):
    (e,) = random_encounters(RandomSpec(count=1, seed=3, disturbances=Disturbances(loss=(0.2, 0.4))), ctx)
    p = e["params"]
    assert 0.2 <= p["p_loss"] <= 0.4
    assert all(p[c] is None for c in DISTURBANCE_COLUMNS if c != "p_loss")
    assert e["comms"] == {"loss": p["p_loss"]} and "environment" not in e and "vehicles" not in e


def test_imazu_axes_repeat_and_label(ctx):
    spec = ImazuSpec(situations=(1, 5), disturbances=Disturbances(current=(0.0, 1.0), delay_s=(0.0, 1.0)),
                     repeat=3, seed=7, label="cur")
    encs = imazu_encounters(spec, ctx, vehicles={"water_drag_per_s": 0.5})
    assert [e["encounter"] for e in encs] == [f"imazu-cur-{s:02d}-r{k:03d}" for s in (1, 5) for k in range(3)]
    plain = {e["encounter"]: e for e in imazu_encounters(ImazuSpec(situations=(1, 5)), ctx)}
    for e in encs:
        sit = e["params"]["p_situation"]
        ref = plain[f"imazu-{sit:02d}"]
        assert e["uos"] == ref["uos"] and e["class"] == ref["class"]      # the same targets
        assert e["params"]["p_index"] in (0, 1, 2) and e["params"]["p_random_seed"] == 7
        assert 0.0 <= e["params"]["p_current_mps"] <= 1.0 and 0.0 <= e["comms"]["delay_s"] <= 1.0
        assert e["params"]["p_loss"] is None and "loss" not in e["comms"]
    assert len({e["params"]["p_current_mps"] for e in encs}) == 6        # every copy draws its own
    assert json.dumps(encs) == json.dumps(imazu_encounters(spec, ctx, vehicles={"water_drag_per_s": 0.5}))


def test_mission_carries_the_keys(ctx):
    if not _mission_has_world():
        pytest.skip("formats.mission.Mission has no environment / comms fields")
    (e,) = random_encounters(RandomSpec(count=1, seed=2, disturbances=ALL_AXES), ctx,
                             vehicles={"water_drag_per_s": 0.5})
    m = mission_from_description(e, {"base": ctx.mission})
    p = e["params"]
    assert m.environment.current.velocity == tuple(e["environment"]["current"]["velocity"])
    assert m.environment.wind.gust_sigma_n == p["p_gust_n"] and m.environment.wind.gust_tau_s == GUST_TAU_S
    assert m.comms.delay_s == p["p_delay_s"] and m.comms.loss == p["p_loss"]
    assert (m.comms.burst.p_good_bad, m.comms.burst.p_bad_good, m.comms.burst.loss_bad) == \
        (p["p_burst_p_good_bad"], p["p_burst_p_bad_good"], p["p_burst_loss_bad"])
    assert {v.water_drag_per_s for v in m.vehicles} == {0.5}
    # everything else is the plain build's
    plain = mission_from_description({k: v for k, v in e.items() if k in PLAIN_KEYS}, {"base": ctx.mission})
    assert plain.environment is None and plain.comms is None
    assert replace(m, environment=None, comms=None, vehicles=plain.vehicles) == plain
    assert [replace(v, water_drag_per_s=0.0) for v in m.vehicles] == list(plain.vehicles)


def test_rejected_mission_keys_name_the_campaign(monkeypatch):
    c = load_campaign(ROOT / "campaigns" / "robustness_smoke.yaml")

    def reject(mission, **kw):
        raise InputError(f"<encounter {mission.name}>", "comms.loss", "must be <= 1, got 2")

    monkeypatch.setattr(adapters, "with_mission_keys", reject)
    with pytest.raises(InputError) as ei:
        expand(c)
    assert str(ei.value) == (f"{c.source}: encounters[0].standard: the mission parser rejects comms.loss "
                             f"of the generated encounter imazu-current-01: must be <= 1, got 2")


# ----------------------------------------------------------------------------- unchanged without the axes

def _canon(v):
    """Floats rounded to 1e-6 (platform rounding of the trigonometry stays below it)."""
    if isinstance(v, float):
        return round(v, 6) + 0.0
    if isinstance(v, dict):
        return {k: _canon(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_canon(x) for x in v]
    return v


#: SHA-256 of the descriptions of campaigns/evidence.yaml (JSON, keys sorted, floats rounded
#: by _canon).
EVIDENCE_SHA256 = "52d90701c249161a0440554b1768c81bca408a419a00a696f3a7204f5c7f8ccd"


def test_evidence_campaign_descriptions_are_pinned():
    c = load_campaign(ROOT / "campaigns" / "evidence.yaml")
    descs, _ = expand(c)
    assert len(descs) == 222
    assert all(set(d) == PLAIN_KEYS and tuple(d["params"]) == PARAM_COLUMNS for d in descs)
    text = json.dumps(_canon(descs), sort_keys=True)
    assert hashlib.sha256(text.encode()).hexdigest() == EVIDENCE_SHA256


def test_axes_are_drawn_after_every_other_draw(ctx):
    # the same generator with and without the axes: every earlier draw (targets, noise,
    # islands, faults) is the same, to the byte
    spec = RandomSpec(count=25, seed=5, uos=(0, 4), noise=(0.0, 0.05), faults=0.5, islands=0.5)
    plain = random_encounters(spec, ctx)
    drawn = random_encounters(replace(spec, disturbances=ALL_AXES), ctx, vehicles={"mass_kg": 12.0})
    for a, b in zip(plain, drawn):
        assert set(a) == PLAIN_KEYS and tuple(a["params"]) == PARAM_COLUMNS
        stripped = {k: v for k, v in b.items() if k in PLAIN_KEYS}
        stripped["params"] = {k: v for k, v in b["params"].items() if k in PARAM_COLUMNS}
        assert json.dumps(stripped) == json.dumps(a)
    assert sum(len(e["islands"]) for e in plain) > 0 and sum(len(e["faults"]) for e in plain) > 0
    im_plain = imazu_encounters(ImazuSpec(), ctx)
    im_drawn = imazu_encounters(ImazuSpec(disturbances=ALL_AXES), ctx)
    for a, b in zip(im_plain, im_drawn):
        assert set(a) == PLAIN_KEYS
        params = {k: v for k, v in b["params"].items() if k in PARAM_COLUMNS}
        params.update(p_index=None, p_random_seed=None)     # the copy and seed of the draws
        stripped = {**{k: v for k, v in b.items() if k in PLAIN_KEYS}, "params": params}
        assert json.dumps(stripped) == json.dumps(a)


# ----------------------------------------------------------------------------- campaign files

def test_robustness_campaigns_load():
    c = load_campaign(ROOT / "campaigns" / "robustness.yaml")
    assert c.methods == ("predictive", "orca", "cbf", "none")
    assert c.vehicle_defaults == {"water_drag_per_s": 0.1}
    n = sum(len(g.encounter_ids()) if isinstance(g, ImazuSpec) else g.count for g in c.encounters)
    assert n == 4330 and n * len(c.methods) == 17320
    per_axis = {"current": 0, "delay_s": 0, "loss": 0}
    for g in c.encounters:
        d = g.disturbances
        given = [k for k in ("current", "gust", "delay_s", "loss", "burst") if getattr(d, k) is not None]
        assert len(given) <= 1                                # one axis per block
        if given:
            per_axis[given[0]] += len(g.encounter_ids()) if isinstance(g, ImazuSpec) else g.count
    assert all(v >= 1000 for v in per_axis.values()), per_axis
    d = {k: getattr(g.disturbances, k) for g in c.encounters for k in per_axis if getattr(g.disturbances, k)}
    assert d == {"current": (0.0, 1.0), "delay_s": (0.0, 1.0), "loss": (0.0, 0.8)}
    traffic = [g for g in c.encounters if isinstance(g, RandomSpec) and not g.disturbances.present]
    assert len(traffic) == 1 and traffic[0].count >= 1000
    t = traffic[0]
    assert (t.uos[1], t.speed[1], t.noise[1], t.islands) == (8, 3.1, 0.15, 0.6)


def test_robustness_smoke_expands():
    c = load_campaign(ROOT / "campaigns" / "robustness_smoke.yaml")
    descs, _ = expand(c)
    assert len(descs) == 20 and len(tasks(c, descs)) == 40 and c.methods == ("predictive", "orca")
    by_axis: dict[str, int] = {}
    for e in descs:
        assert e["vehicles"] == {"water_drag_per_s": 0.1}
        p = e.get("params", {})
        axis = next((c for c in ("p_current_mps", "p_delay_s", "p_loss") if p.get(c) is not None), "traffic")
        by_axis[axis] = by_axis.get(axis, 0) + 1
    assert by_axis == {"p_current_mps": 5, "p_delay_s": 5, "p_loss": 5, "traffic": 5}


@pytest.mark.scenario
def test_disturbed_task_runs_with_its_keys(ctx):
    if not _mission_has_world():
        pytest.skip("formats.mission.Mission has no environment / comms fields")
    from campaign.worker import run_task

    short = BaseContexts(adapters.default_base(120.0)).get(6.0)
    (desc,) = imazu_encounters(ImazuSpec(situations=(1,), t_ca=4.0, spawn_lead_s=3.0, label="w",
                                         disturbances=Disturbances(current=(0.3, 0.6), delay_s=(0.2, 0.4))),
                               short, vehicles={"water_drag_per_s": 0.5})
    row = run_task({"task": "imazu-w-01.predictive.s0", "method": "predictive", "seed": 0,
                    "encounter": desc}, {"base": short.mission})
    assert row["error"] is None, row["error"]
    env, comms = json.loads(row["environment"]), json.loads(row["comms"])
    assert env["current"]["velocity"] == pytest.approx(desc["environment"]["current"]["velocity"], abs=1e-4)
    assert comms["delay_s"] == pytest.approx(desc["comms"]["delay_s"], abs=1e-4)
    assert row["p_current_mps"] == desc["params"]["p_current_mps"]


# ----------------------------------------------------------------------------- statistics

@pytest.mark.parametrize("k1,n1,k2,n2,d,lo,hi", [
    # Newcombe (1998), Statistics in Medicine 17:873, Table II, method 10
    (56, 70, 48, 80, 0.2000, 0.0524, 0.3339),
    (9, 10, 3, 10, 0.6000, 0.1705, 0.8090),
    (5, 56, 0, 29, 0.0893, -0.0381, 0.1926),
    (0, 10, 0, 20, 0.0, -0.1611, 0.2775),
    (0, 10, 0, 10, 0.0, -0.2775, 0.2775),
    (10, 10, 0, 20, 1.0, 0.6791, 1.0),
    (10, 10, 0, 10, 1.0, 0.6075, 1.0),
])
def test_newcombe_published_values(k1, n1, k2, n2, d, lo, hi):
    got = newcombe_difference(k1, n1, k2, n2)
    assert got[0] == pytest.approx(d, abs=5e-5)
    assert got[1] == pytest.approx(lo, abs=5e-5) and got[2] == pytest.approx(hi, abs=5e-5)


def test_newcombe_edges():
    assert all(math.isnan(x) for x in newcombe_difference(0, 0, 1, 2))
    d, lo, hi = newcombe_difference(48, 80, 56, 70)            # swapped: the interval mirrors
    assert (d, lo, hi) == pytest.approx((-0.2, -0.3339, -0.0524), abs=5e-5)
    with pytest.raises(ValueError):
        newcombe_difference(3, 2, 1, 2)


def test_median_interval_ranks():
    # distribution-free 95 % interval of the median: ranks (2, 9) for n = 10, (40, 61) for n = 100
    assert median_interval(range(1, 11)) == (5.5, 2.0, 9.0)
    assert median_interval(range(1, 101)) == (50.5, 40.0, 61.0)
    assert median_interval([3.0, 1.0, 2.0]) == (2.0, 1.0, 3.0)       # n < 6: the range
    assert all(math.isnan(x) for x in median_interval([]))
    assert median_interval([1.0, float("nan"), 3.0])[0] == 2.0


def test_axis_edges():
    assert axis_edges([0.998, 0.1]) == [i * 0.125 for i in range(9)]
    assert axis_edges([0.7995]) == pytest.approx([i * 0.1 for i in range(9)])
    assert axis_edges([3.1]) == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5]
    assert axis_edges([0.0, 0.0]) == [0.0, 0.0] and axis_edges([]) == [0.0, 0.0]
    assert axis_edges([1.0]) == [i * 0.125 for i in range(9)]


# ----------------------------------------------------------------------------- the report

def _row(task, method, *, danger=0, err=1.0, gen="random", **p):
    row = {"task": task, "encounter": task.split(".")[0], "generator": gen, "encounter_class": "crossing",
           "method": method, "seed": 0, "error": None, "error_kind": None, "p_speed_max": 1.0,
           "p_situation": None, "p_n_faults": 0, "danger_violations": danger, "fleet_collisions": 0,
           "collisions": 0, "goal_reached": True, "min_separation_m": 1.0, "max_formation_error_m": err,
           "final_formation_error_m": 0.01, "sim_time_s": 60.0, "extra_path_m": 1.0}
    row.update({c: None for c in DISTURBANCE_COLUMNS})
    row.update(p)
    return row


def _block(rows, method, axis, value, n, k, start, err=1.0):
    for i in range(n):
        rows.append(_row(f"random-s1-{start + i:05d}.{method}.s0", method, danger=int(i < k), err=err,
                         **{axis: value}))


@pytest.fixture()
def robust_dir(tmp_path):
    rows: list[dict] = []
    # current, predictive: 100 runs at 0.05 (none), 100 at 0.2 (1 = 0.01, not above), 50 at
    # 0.3 (2), 1 at 0.99 (0): envelope [0.25, 0.375)
    _block(rows, "predictive", "p_current_mps", 0.05, 100, 0, 0, err=1.0)
    _block(rows, "predictive", "p_current_mps", 0.2, 100, 1, 100, err=2.0)
    _block(rows, "predictive", "p_current_mps", 0.3, 50, 2, 200, err=3.0)
    _block(rows, "predictive", "p_current_mps", 0.99, 1, 0, 250)
    # current, orca: 100 runs at 0.05 with 5 entries: envelope [0, 0.125)
    _block(rows, "orca", "p_current_mps", 0.05, 100, 5, 0)
    # delay: no entries for either: not reached
    _block(rows, "predictive", "p_delay_s", 0.45, 20, 0, 300)
    _block(rows, "orca", "p_delay_s", 0.45, 20, 0, 300)
    # not on any axis: two disturbances at once, no disturbance, an error row
    rows.append(_row("random-s2-00000.predictive.s0", "predictive", danger=1, p_current_mps=0.05,
                     p_delay_s=0.3))
    rows.append(_row("random-s2-00001.predictive.s0", "predictive", danger=1))
    bad = _row("random-s2-00002.predictive.s0", "predictive", p_current_mps=0.05)
    bad.update(error="RuntimeError: x", error_kind="task")
    rows.append(bad)
    write_table(rows, tmp_path / "results.parquet")
    return tmp_path


def _table(md: str, title: str) -> list[list[str]]:
    part = md.split(f"## {title}\n")[1].split("\n## ")[0]
    return [[c.strip() for c in line.strip("|").split("|")] for line in part.splitlines()
            if line.startswith("|") and not line.startswith("|---")][1:]


def _p(k, n):
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {k / n:.3f} [{lo:.3f}, {hi:.3f}]"


def test_robustness_tables_count_right(robust_dir):
    md = open(write_report(robust_dir), encoding="utf-8").read()
    rows = {(r[0], r[1], r[2]): r for r in _table(md, "Robustness: current, delay, loss")}
    cur = "current speed [m/s]"
    assert rows[(cur, "[0, 0.125)", "predictive")][3:5] == ["100", _p(0, 100)]
    assert rows[(cur, "[0.125, 0.25)", "predictive")][3:5] == ["100", _p(1, 100)]
    assert rows[(cur, "[0.25, 0.375)", "predictive")][3:5] == ["50", _p(2, 50)]
    assert rows[(cur, "[0.875, 1]", "predictive")][3:5] == ["1", _p(0, 1)]
    assert rows[(cur, "[0, 0.125)", "orca")][3:5] == ["100", _p(5, 100)]
    # the peak formation error: the median and its order-statistic interval
    med, lo, hi = median_interval([2.0] * 100)
    assert rows[(cur, "[0.125, 0.25)", "predictive")][5] == f"{med:.3f} [{lo:.3f}, {hi:.3f}]"
    delay = "message delay [s]"
    assert rows[(delay, "[0.4, 0.5]", "orca")][3:5] == ["20", _p(0, 20)]
    assert not any(r[0] == "message loss probability" for r in rows.values())     # no loss rows
    # the rows with two disturbances, none, or an error are on no axis
    assert sum(int(r[3]) for r in rows.values() if r[0] == cur) == 351
    env = {r[0]: r for r in _table(md, "Robustness envelope")}
    assert env["predictive"][1:] == [f"[0.25, 0.375): {_p(2, 50)}", "not reached (up to 0.45)"]
    assert env["orca"][1:] == [f"[0, 0.125): {_p(5, 100)}", "not reached (up to 0.45)"]
    comp = {(r[0], r[1]): r for r in _table(md, "predictive vs orca under disturbances")}
    d, dl, dh = newcombe_difference(0, 100, 5, 100)
    assert comp[(cur, "[0, 0.125)")][2:] == ["0/100", "5/100", f"{d:+.3f} [{dl:+.3f}, {dh:+.3f}]"]
    d, dl, dh = newcombe_difference(3, 251, 5, 100)
    assert comp[(cur, "all")][2:] == ["3/251", "5/100", f"{d:+.3f} [{dl:+.3f}, {dh:+.3f}]"]
    assert (cur, "[0.125, 0.25)") not in comp                 # orca flew no run there
    data = (robust_dir / FIG_ROBUST).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and f"]({FIG_ROBUST})" in md


def test_envelope_and_comparison_functions(robust_dir):
    df = load_results(robust_dir)
    bins = axis_bins(df)
    assert list(bins) == ["current", "delay"] and bins["current"]["edges"][-1] == 1.0
    env = envelope(df, bins)
    assert env[("current", "predictive")]["bin"] == 2 and env[("current", "orca")]["bin"] == 0
    assert env[("delay", "predictive")] is None and env[("delay", "orca")] is None
    comp = comparison(df, bins)
    assert {(r["axis"], r["bin"]) for r in comp} == {("current", 0), ("current", None), ("delay", 4),
                                                     ("delay", None)}


def test_report_without_axes_prints_nothing_new(tmp_path):
    rows = [_row(f"random-s1-{i:05d}.predictive.s0", "predictive", danger=int(i == 0)) for i in range(5)]
    for r in rows:
        for c in DISTURBANCE_COLUMNS:
            del r[c]
    write_table(rows, tmp_path / "results.parquet")
    md = open(write_report(tmp_path), encoding="utf-8").read()
    assert "Robustness" not in md and "under disturbances" not in md and FIG_ROBUST not in md
    assert not (tmp_path / FIG_ROBUST).exists()
    # null columns (a mixed campaign's rows without axes) print nothing either
    rows = [_row(f"random-s1-{i:05d}.predictive.s0", "predictive") for i in range(5)]
    write_table(rows, tmp_path / "results.parquet")
    md = open(write_report(tmp_path), encoding="utf-8").read()
    assert "Robustness" not in md and axis_bins(load_results(tmp_path)) == {}
    assert np.all(np.isnan(load_results(tmp_path)["p_current_mps"].astype(float)))
