"""The scenario missions on the double-integrator simulator, through the production
runtime (tests/harness.py ``fly``): the same control step as the PyBullet suite
(tests/scenarios), cheaper, logged at the control rate.

Each asserts, from the simulated trajectories: zero danger-area entries of controlled
vehicles (centre distance < danger_radius_i + radius_j), zero collisions, topology_add and
topology_remove for the intruder, the original formation restored (error < 0.1 m, held
2 s) within the stated time after the last reaction ended, and the route completed.
Restoration times: the paper's all-bidirectional triangle (fig6_uo_pass) has a slowest
coupled mode of -0.096 1/s (tests/controller), so its limit is 30 s; leader-follower trees
(-0.66 1/s) get 10 s.
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from pathlib import Path

import pytest

from formats.mission import FaultSpec, VehicleSpec, load_mission
from tests.harness import Flight, fly

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "missions" / "scenarios"
TRIANGLE_RESTORE_S = 30.0
TREE_RESTORE_S = 10.0
JOIN_RESTORE_S = 20.0      # a joining vehicle starts 6 m from its slot, at rest
# cross current, wind and gusts hold a steady error of a few cm and the radio's stale
# estimates add to it: 11.6 s measured against the 0.1 m tolerance, bound 1.5x that
DISTURBED_RESTORE_S = 18.0

# file stem -> (intruder object ids, restoration limit [s])
CASES = {
    "fig5a_runaway": ((4,), TREE_RESTORE_S),
    "fig5b_runaway": ((4,), TREE_RESTORE_S),
    "fig5c_runaway": ((4,), TREE_RESTORE_S),
    "fig6_uo_pass": ((4,), TRIANGLE_RESTORE_S),
    "uo_head_on": ((101,), TREE_RESTORE_S),
    "uo_crossing": ((101,), TREE_RESTORE_S),
    "uo_crossing_disturbed": ((101, 102), DISTURBED_RESTORE_S),
    "six_uos": ((201, 202, 203, 204, 205, 206), TREE_RESTORE_S),
    "rv_breakdown": ((101,), TREE_RESTORE_S),
    "link_lost": ((101,), TREE_RESTORE_S),
    "scale_20v_10uo": (tuple(range(101, 111)), TREE_RESTORE_S),
    "leave_join": ((), JOIN_RESTORE_S),   # no intruder; restored after the leave/join rebuild
}


@cache
def result(stem: str, avoidance: str | None = None, t_end: float | None = None) -> Flight:
    m = load_mission(SCEN / f"{stem}.yaml")
    if avoidance is not None:
        m = replace(m, avoidance=avoidance)
    return fly(m, t_end=t_end)          # the mission's duration_s unless a test says


def reaction_objects(r: Flight, typ: str) -> set:
    """Objects of Level 2 reaction edges (not the topology rebuild's, which carry a reason)."""
    return {e["object"] for e in r.events if e["type"] == typ and "reason" not in e}


def test_every_scenario_file_loads_and_is_covered() -> None:
    stems = sorted(p.stem for p in SCEN.glob("*.yaml"))
    assert stems == sorted(CASES)
    for s in stems:
        m = load_mission(SCEN / f"{s}.yaml")
        assert m.map.name.startswith("open") and m.map.obstacles == ()


@pytest.mark.parametrize("stem", sorted(CASES))
def test_scenario_safe_reactive_restored(stem: str) -> None:
    intruders, limit = CASES[stem]
    r = result(stem)
    assert r.danger_entries == [], r.danger_entries[:3]
    assert r.collisions == []
    assert r.min_danger_margin > 0.0
    adds, rems = reaction_objects(r, "topology_add"), reaction_objects(r, "topology_remove")
    if stem == "fig5a_runaway":
        # paper Table I: 1 already reacts to 4, the intruder changes geometry only
        assert {(e["vehicle"], e["object"]) for e in r.of_type("alert_enter")} >= {(1, 4)}
        assert not [e for e in r.of_type("topology_add") if e["edge"] == "4->1"]
    else:
        assert set(intruders) <= adds and set(intruders) <= rems
    last = max(e["t"] for e in r.events if e["type"] == "topology_remove")
    assert r.restored_after(last) <= limit
    assert r.completed


def test_fig5_sequences_match_tables_I_to_III() -> None:
    """Alert / topology events of the runaway in paper mode (Tables I, II, III)."""
    a = result("fig5a_runaway")
    b = result("fig5b_runaway")
    c = result("fig5c_runaway")
    run4 = lambda r: [e for e in r.events if e.get("object") == 4 and e["t"] < 14.0]  # noqa: E731
    assert [(e["type"], e["vehicle"]) for e in run4(a)] == [("alert_enter", 1)]
    assert [(e["type"], e["vehicle"]) for e in run4(b)][:2] == [("alert_enter", 2),
                                                              ("topology_add", 2)]
    kinds = [(e["type"], e["vehicle"]) for e in run4(c)]
    assert ("alert_enter", 1) in kinds and ("alert_enter", 2) in kinds
    assert [e["edge"] for e in c.of_type("topology_add") if e["t"] < 15.0] == ["4->2"]


def test_fig5c_also_safe_in_the_default_predictive_mode() -> None:
    r = result("fig5c_runaway", "predictive", 30.0)
    assert r.danger_entries == [] and r.collisions == []
    assert r.min_danger_margin > 0.2


def test_paper_rule_alone_lets_a_crossing_uo_into_the_danger_area() -> None:
    """At 1.5 m/s the paper's rule cannot keep a UO out; the predictive policy does."""
    assert len(result("uo_crossing", "paper", 30.0).danger_entries) >= 1
    assert len(result("fig6_uo_pass", "paper", 40.0).danger_entries) >= 1
    assert result("uo_crossing").danger_entries == []


def test_rv_breakdown_handover() -> None:
    r = result("rv_breakdown")
    assert [e["vehicle"] for e in r.of_type("vehicle_discarded")] == [2]
    takeover = [e for e in r.of_type("role_change") if e.get("to") == "rv"]
    assert [e["vehicle"] for e in takeover] == [1]         # lowest id among equal relays
    assert r.rv[-1] == 0 and not r.members[-1][1]
    assert r.of_type("stability_fallback")[0]["edges"] == ["1->3"]


def test_link_lost_rebuild() -> None:
    r = result("link_lost")
    rem = sorted(e["edge"] for e in r.events if e["type"] == "topology_remove"
                 and e.get("reason") == "link_down")
    assert rem == ["1->2", "2->1"]
    assert r.of_type("stability_fallback")[0]["edges"] == ["2->3", "3->1"]


def test_vehicle_leaving_and_one_joining() -> None:
    """Positive accept (fault kinds 'join' / 'leave'): 4 waits 6 m right of the route and
    joins at t = 22 s as its slot passes; 1 leaves at t = 40 s and veers off to port at
    1.5 m/s."""
    m = load_mission(SCEN / "uo_head_on.yaml")
    ref = dict(m.formation.reference)
    ref[4] = (-6.0, 0.0)
    m = replace(m, uos=(), vehicles=m.vehicles + (VehicleSpec(id=4, start=(40.0, -6.0)),),
                formation=replace(m.formation, reference=ref),
                faults=(FaultSpec(t=22.0, kind="join", vehicle=4),
                        FaultSpec(t=40.0, kind="leave", vehicle=1, velocity=(2.058, 1.5))))
    r = fly(m)
    assert r.danger_entries == [] and r.collisions == []
    assert [e["vehicle"] for e in r.of_type("vehicle_joined")] == [4]
    assert {e["edge"] for e in r.of_type("topology_add") if e.get("reason") == "join"} == {
        "2->4", "4->2", "3->4", "4->3"}
    left = r.of_type("vehicle_discarded")
    assert [(e["vehicle"], e["reason"]) for e in left] == [(1, "leave")]
    assert not r.members[-1][0] and r.members[-1][[1, 2, 3]].all()
    assert r.restored_after(22.0) <= JOIN_RESTORE_S        # 4 reaches its slot, 6 m away
    assert r.restored_after(40.0) <= TRIANGLE_RESTORE_S    # 2<->3, 2<->4, 3<->4 after the leave
    assert r.completed
