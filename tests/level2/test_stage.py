"""Level2Stage unit tests: Algorithms 1/2 outputs (Tables I-III), topology changes, faults,
sensing range and noise, stability fallback. No PyBullet: the stage is driven directly."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from executor.control.linear import PAPER_GAINS
from executor.level2.stage import Level2Stage, spanning_tree
from formats.maps import load_map
from formats.mission import FaultSpec, UOSpec, parse_mission
from formats.roles import reachable
from formats.yamlio import Node

ROOT = Path(__file__).resolve().parents[2]
OPEN = load_map(ROOT / "maps" / "scenarios" / "open.yaml")
R = 1.5          # alert radius [m] (docs/formats.md default)
TOL = 1e-9
UO = UOSpec(id=101, t_spawn=0.0, radius=0.5, position=(0.0, 0.0))

FIG5 = """
name: t
map: x
vehicles: [{id: 1}, {id: 2}, {id: 3}, {id: 4}]
formation:
  reference: {1: [0, 2.4], 2: [0, 0], 3: [-3, 1.2], 4: [3, 1.2]}
  topology: ["2->1", "2->3", "3->1", "3->4", "4->1"]
  reference_vehicle: 2
avoidance: paper
faults:                       # the intruder is a runaway member: it reacts to nothing
  - {t: 0, kind: runaway, vehicle: 4, velocity: [0, 0], duration_s: 100}
"""

TRI = """
name: t
map: x
vehicles: [{id: 1}, {id: 2}, {id: 3}]
formation:
  reference: {1: [-3, 3], 2: [0, 0], 3: [-3, -3]}
  topology: ["1<->2", "2<->3", "1<->3"]
  reference_vehicle: 2
"""


def mission(text: str, **over):
    m = parse_mission(Node(yaml.safe_load(text), "<test>"), map_override=OPEN)
    return replace(m, **over) if over else m


def slots(m) -> np.ndarray:
    return np.array([m.formation.reference[i] for i in m.ids], float)


def test_table_I_existing_edge_changes_geometry_only() -> None:
    """Fig. 5 (A) / Table I: 4 in 1's alert area, T_4->1 exists: p^d_L4 = p_cross, no new edge."""
    m = mission(FIG5)
    st = Level2Stage(m, dt=1 / 60)
    p = slots(m)
    p[3] = p[0] + np.array([0.9, -0.6])                 # 4 at 1.08 m from 1, > 1.5 from 2
    out = st.step(0.0, p, np.zeros((4, 2)))
    k = np.flatnonzero(out.extra_i == 0)
    assert len(k) == 1
    tgt, disp = out.extra_target[k[0]], out.extra_disp[k[0]]
    assert np.allclose(tgt, p[3], atol=TOL)             # reaction node = the intruder
    # i holds j at its alert circle: |p_1 - p_4| along the ray, r_V1 long
    assert np.isclose(np.linalg.norm(disp), R, atol=TOL)
    assert np.isclose(disp @ (p[0] - p[3]) / np.linalg.norm(p[0] - p[3]), R, atol=TOL)
    assert out.coupling.W[0, 3] == 0.0                  # formation term 4->1 replaced
    types = [(e["type"], e.get("vehicle"), e.get("object")) for e in out.events]
    assert ("alert_enter", 1, 4) in types
    assert not [e for e in out.events if e["type"] == "topology_add"]


def test_table_II_new_edge_added_then_removed() -> None:
    """Fig. 5 (B) / Table II: 4 in 2's alert area, no reaction 2<-4: T_4->2 added, then removed."""
    m = mission(FIG5)
    st = Level2Stage(m, dt=1 / 60)
    p = slots(m)
    p[3] = p[1] + np.array([1.0, -0.3])
    out = st.step(0.0, p, np.zeros((4, 2)))
    adds = [e for e in out.events if e["type"] == "topology_add"]
    assert [(e["edge"], e["vehicle"]) for e in adds] == [("4->2", 2)]
    assert out.coupling.W[1, 3] == 0.0                  # no formation edge: an extra node only
    p[3] = slots(m)[3]                                  # the intruder leaves
    out = st.step(1 / 60, p, np.zeros((4, 2)))
    rem = [e for e in out.events if e["type"] == "topology_remove"]
    assert [(e["edge"], e["vehicle"]) for e in rem] == [("4->2", 2)]
    assert len(out.extra_i) == 0                        # original representation restored


def test_table_III_two_fold_overlap_both_react() -> None:
    """Fig. 5 (C) / Table III: 4 in the 2-fold overlap of 1 and 2: both react, T_4->2 added."""
    m = mission(FIG5)
    st = Level2Stage(m, dt=1 / 60)
    p = slots(m)
    p[3] = (p[0] + p[1]) / 2 + np.array([0.3, 0.0])     # 1.24 m from both
    out = st.step(0.0, p, np.zeros((4, 2)))
    assert sorted(out.extra_i.tolist()) == [0, 1]
    adds = [e["edge"] for e in out.events if e["type"] == "topology_add"]
    assert adds == ["4->2"]
    # each reaction places its vehicle r_V from the intruder on its own ray (the mean of the
    # candidates is formed in formation_error as the weighted mean of the reaction terms)
    for k in range(2):
        i = out.extra_i[k]
        d = out.extra_target[k] + out.extra_disp[k] - p[3]
        assert np.isclose(np.linalg.norm(d), R, atol=TOL)
        assert np.isclose(d @ (p[i] - p[3]) / np.linalg.norm(p[i] - p[3]), R, atol=TOL)


def test_uo_within_sensing_range_only_and_roles() -> None:
    m = mission(TRI, avoidance="paper", uos=(UO,))
    m = replace(m, vehicles=tuple(replace(v, sensing_range=1.0) for v in m.vehicles))
    st = Level2Stage(m, dt=1 / 60)
    p = slots(m)
    out = st.step(0.0, p, np.zeros((3, 2)), None, np.array([True]), p[1:2] + [[1.2, 0.0]])
    assert len(out.extra_i) == 0                        # 1.2 m > sensing_range 1.0 m
    assert out.roles == ("nrv", "rv", "nrv") and out.rv_index == 1
    out = st.step(0.1, p, np.zeros((3, 2)), None, np.array([True]), p[1:2] + [[0.9, 0.0]])
    assert out.extra_i.tolist() == [1]


def test_rv_breakdown_handover_connectivity_and_coast() -> None:
    m = mission(TRI, faults=(FaultSpec(t=1.0, kind="breakdown", vehicle=2),))
    st = Level2Stage(m, dt=0.05)
    p, v = slots(m), np.tile([2.0, 0.0], (3, 1))
    st.step(0.0, p, v)
    out = st.step(1.0, p, v)
    types = [e["type"] for e in out.events]
    assert "vehicle_discarded" in types and "role_change" in types
    assert out.roles[1] == "discarded" and out.rv_index in (0, 2)
    assert not out.controlled[1] and out.controlled[[0, 2]].all()
    assert np.allclose(out.override_accel[1], (-2.0, 0.0), atol=TOL)   # drag -v / 1 s
    assert np.isnan(out.override_accel[[0, 2]]).all()
    topo = st.topology
    assert topo.rv == st.ids[out.rv_index]
    assert reachable(topo.edges, topo.rv, topo.vehicles) == set(topo.vehicles) == {1, 3}
    # 1<->3 alone is not certifiable with eq. (7): the stage reacts along a spanning tree
    fb = [e for e in out.events if e["type"] == "stability_fallback"]
    assert fb and fb[0]["stable"] and fb[0]["unstable_slowest_real"] > 0
    c = out.coupling
    assert c.W[1].sum() == 0 and c.W[:, 1].sum() == 0


def test_runaway_uncontrolled_then_reset_on_recovery() -> None:
    m = mission(TRI, faults=(FaultSpec(t=1.0, kind="runaway", vehicle=3, velocity=(3.0, 0.0),
                                       duration_s=2.0),))
    st = Level2Stage(m, dt=0.05)
    p, v = slots(m), np.zeros((3, 2))
    assert st.step(0.0, p, v).reset_controller.all()          # first step: everyone starts
    out = st.step(1.0, p, v)
    assert out.controlled.tolist() == [True, True, False]
    assert np.isclose(np.linalg.norm(out.override_accel[2]), 3.0, atol=1e-12)  # max_accel
    assert out.roles[2] == "nrv"                               # still a member
    assert out.coupling.W[:, 2].sum() == 0                     # nobody follows the runaway
    out = st.step(3.0, p, v)
    assert out.controlled.all() and out.reset_controller.tolist() == [False, False, True]


def test_link_down_rebuild_and_spanning_tree() -> None:
    m = mission(TRI, faults=(FaultSpec(t=0.5, kind="link_down", link=(1, 2)),))
    st = Level2Stage(m, dt=0.05)
    p = slots(m)
    st.step(0.0, p, np.zeros((3, 2)))
    out = st.step(0.5, p, np.zeros((3, 2)))
    rem = sorted(e["edge"] for e in out.events if e["type"] == "topology_remove")
    assert rem == ["1->2", "2->1"]
    assert (1, 2) not in st.topology.edges and (2, 1) not in st.topology.edges
    fb = [e for e in out.events if e["type"] == "stability_fallback"]
    assert fb and fb[0]["edges"] == ["2->3", "3->1"]
    W = out.coupling.W
    assert W[2, 1] > 0 and W[0, 2] > 0 and W[0, 1] == 0      # 3 follows 2, 1 follows 3


def test_comm_range_discard() -> None:
    m = mission(TRI)
    st = Level2Stage(m, dt=0.05)
    p = slots(m)
    p[0] = (-200.0, 0.0)                                       # 60 m comm_range exceeded
    out = st.step(0.0, p, np.zeros((3, 2)))
    ev = [e for e in out.events if e["type"] == "vehicle_discarded"]
    assert ev == [{"t": 0.0, "type": "vehicle_discarded", "vehicle": 1, "reason": "comm_range"}]
    assert out.roles[0] == "discarded" and not out.controlled[0]


def test_comm_range_decisions_use_what_arrived() -> None:
    """The comm-range test follows the radio, not the truth: a member truly in range that
    its neighbours were last heard of far away is discarded; a member truly far away whose
    last heard neighbours are close stays."""
    m = mission(TRI)
    p = slots(m)
    heard = np.zeros((3, 3, 4))
    heard[..., 0:2] = p[None, :, :]
    far = heard.copy()
    far[0, 1:, 0:2] = (-200.0, 0.0)                          # vehicle 1 heard 2 and 3 out there
    out = Level2Stage(m, dt=0.05).step(0.0, p, np.zeros((3, 2)), heard=far)
    ev = [e for e in out.events if e["type"] == "vehicle_discarded"]
    assert ev == [{"t": 0.0, "type": "vehicle_discarded", "vehicle": 1, "reason": "comm_range"}]
    p_far = p.copy()
    p_far[0] = (-200.0, 0.0)                                 # truly 200 m off, heard near
    near = heard.copy()
    near[0, 1:, 0:2] = p_far[0] + [[1.0, 0.0], [0.0, 1.0]]
    out = Level2Stage(m, dt=0.05).step(0.0, p_far, np.zeros((3, 2)), heard=near)
    assert not [e for e in out.events if e["type"] == "vehicle_discarded"]
    assert out.roles[0] != "discarded"


def test_rebuild_link_lengths_use_what_the_rv_heard() -> None:
    """After a link_down the rebuild takes the shortest link by what the RV heard. The
    orphan 4 is truly nearer the RV 1 (6 m) than 2 (9 m); the RV heard 4 on 2's side, 3 m
    from 2, so the rebuild links 2<->4."""
    text = """
name: t
map: x
vehicles: [{id: 1}, {id: 2}, {id: 3}, {id: 4}]
formation:
  reference: {1: [0, 0], 2: [-3, 0], 3: [3, 0], 4: [6, 0]}
  topology: ["1<->2", "1<->3", "3<->4"]
  reference_vehicle: 1
"""
    m = mission(text, faults=(FaultSpec(t=0.0, kind="link_down", link=(3, 4)),))
    p = slots(m)

    def added(out) -> list[str]:
        return sorted(e["edge"] for e in out.events if e["type"] == "topology_add")

    assert added(Level2Stage(m, dt=0.05).step(0.0, p, np.zeros((4, 2)))) == ["1->4", "4->1"]
    heard = np.zeros((4, 4, 4))
    heard[..., 0:2] = p[None, :, :]
    assert added(Level2Stage(m, dt=0.05).step(0.0, p, np.zeros((4, 2)), heard=heard)) == [
        "1->4", "4->1"]                                      # heard = truth: the same choice
    heard[0, 3, 0:2] = (-6.0, 0.0)                           # the RV heard 4 beside 2
    assert added(Level2Stage(m, dt=0.05).step(0.0, p, np.zeros((4, 2)), heard=heard)) == [
        "2->4", "4->2"]


def test_noise_is_seeded_and_has_the_stated_std() -> None:
    m = mission(TRI, avoidance="paper", sensor_noise_m=0.05, seed=7, uos=(UO,))
    p = slots(m)
    uo = p[1:2] + [[1.0, 0.0]]
    tg = []
    for _ in range(2):
        st = Level2Stage(m, dt=0.05)
        tg.append([st.step(k * 0.05, p, np.zeros((3, 2)), None, np.array([True]), uo).extra_target[0]
                   for k in range(400)])
    a = np.array(tg[0])
    assert np.array_equal(a, np.array(tg[1]))                  # same seed, same bytes
    err = a - uo[0]
    assert abs(err.std() - 0.05) < 0.005                       # 400 x 2 samples: ~2.5 % error


def test_leave_and_join_positive_accept() -> None:
    four = TRI.replace("vehicles: [{id: 1}, {id: 2}, {id: 3}]",
                       "vehicles: [{id: 1}, {id: 2}, {id: 3}, {id: 4, start: [10, 0]}]").replace(
        "reference: {1: [-3, 3], 2: [0, 0], 3: [-3, -3]}",
        "reference: {1: [-3, 3], 2: [0, 0], 3: [-3, -3], 4: [-6, 0]}")
    m = mission(four, faults=(FaultSpec(t=1.0, kind="join", vehicle=4),
                              FaultSpec(t=2.0, kind="leave", vehicle=1, velocity=(0.0, 1.0))))
    st = Level2Stage(m, dt=0.05)
    p, v = slots(m), np.zeros((4, 2))
    p[3] = (10.0, 0.0)
    out = st.step(0.0, p, v)
    assert out.roles[3] == "discarded" and not out.controlled[3] and 4 not in st.topology.vehicles
    out = st.step(1.0, p, v)
    assert out.controlled[3] and out.roles[3] == "nrv"
    assert [e for e in out.events if e["type"] == "vehicle_joined"]
    assert {e["edge"] for e in out.events if e["type"] == "topology_add"} >= {"4->2", "2->4"}
    out = st.step(2.0, p, v)
    ev = [e for e in out.events if e["type"] == "vehicle_discarded"]
    assert ev and ev[0]["vehicle"] == 1 and ev[0]["reason"] == "leave"
    assert not out.controlled[0] and out.roles[0] == "discarded"
    assert np.isclose(np.linalg.norm(out.override_accel[0]), 3.0, atol=1e-12)   # drives off
    topo = st.topology
    assert reachable(topo.edges, topo.rv, topo.vehicles) == set(topo.vehicles) == {2, 3, 4}


def test_spanning_tree_bfs_from_root() -> None:
    edges = [(1, 2), (2, 1), (2, 3), (3, 2), (1, 3), (3, 1), (3, 4)]
    assert spanning_tree(edges, 2, [1, 2, 3, 4]) == [(2, 1), (2, 3), (3, 4)]
    assert spanning_tree(edges, 2, [2, 4]) == []                   # 4 not reachable via 3


def test_gains_argument_reaches_certificate() -> None:
    st = Level2Stage(mission(TRI), gains=PAPER_GAINS, dt=0.05)
    out = st.step(0.0, slots(mission(TRI)), np.zeros((3, 2)))
    cert = [e for e in out.events if e["type"] == "topology_certificate"][0]
    # docs/validation.md: the all-bidirectional triangle with one reference-tracking RV, -0.10 1/s
    assert cert["stable"] and abs(cert["slowest_real"] - (-0.096)) < 0.005


def test_prediction_velocity_keeps_sideways_deviation_only() -> None:
    from executor.level2.predictive import STOPPED_DEVIATION_MPS, prediction_velocity

    v_ref = np.array([[2.0, 0.0], [2.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    v = np.array([[1.0, 0.7], [3.5, -0.4], [1.35, 0.0], [0.1, 0.2]])
    vp = prediction_velocity(v, v_ref)
    # moving formation: along-track deviation dropped, sideways kept exactly
    np.testing.assert_allclose(vp[0], [2.0, 0.7], atol=TOL)
    np.testing.assert_allclose(vp[1], [2.0, -0.4], atol=TOL)
    # stopped formation: the deviation is kept up to STOPPED_DEVIATION_MPS
    np.testing.assert_allclose(vp[2], [STOPPED_DEVIATION_MPS, 0.0], atol=TOL)
    np.testing.assert_allclose(vp[3], [0.1, 0.2], atol=TOL)
    # one (2,) v_ref broadcasts to every vehicle
    np.testing.assert_allclose(prediction_velocity(v[:2], np.array([2.0, 0.0])), vp[:2], atol=TOL)


def _squeeze_scene():
    """A vehicle at rest; two UOs crossing 1.0 m to its left and right, 2 s and 2.5 s ahead.
    Returns p, v, p_obj, v_obj and the predictive reactions."""
    from executor.level2.reactions import DEFAULT_PREDICTIVE, fleet_reactions

    p = np.zeros((1, 2))
    v = np.zeros((1, 2))
    p_obj = np.array([[0.0, 0.0], [-3.0, 1.0], [3.75, -1.0]])
    v_obj = np.array([[0.0, 0.0], [1.5, 0.0], [-1.5, 0.0]])
    isveh = np.array([True, False, False])
    r = fleet_reactions(p, R, p_obj, isveh, None, mode="predictive", v_objects_est=v_obj,
                        v_vehicles=v, params=DEFAULT_PREDICTIVE)
    return p, v, p_obj, v_obj, r


def test_resolve_squeezes_one_common_point_for_opposite_side_steps() -> None:
    from executor.level2.predictive import SQUEEZE_LEAD_S, SQUEEZE_SPEEDS_MPS, resolve_squeezes
    from executor.level2.reactions import DEFAULT_PREDICTIVE

    p, v, p_obj, v_obj, r = _squeeze_scene()
    assert len(r) == 2
    step = r.target + r.disp - p[0]
    assert step[0] @ step[1] < 0                         # the side-steps point apart
    out = resolve_squeezes(r, p, v, p_obj, v_obj, np.ones(2, bool), np.array([R]),
                           DEFAULT_PREDICTIVE)
    d = out.target + out.disp
    np.testing.assert_allclose(d[0], d[1], atol=TOL)     # one common desired point
    dv = (d[0] - p[0]) / SQUEEZE_LEAD_S
    assert np.isclose(np.linalg.norm(dv), SQUEEZE_SPEEDS_MPS, atol=1e-9).any()
    np.testing.assert_array_equal(out.w, r.w)            # weights unchanged
    out2 = resolve_squeezes(r, p, v, p_obj, v_obj, np.ones(2, bool), np.array([R]),
                            DEFAULT_PREDICTIVE)
    np.testing.assert_array_equal(out2.disp, out.disp)   # deterministic
    # a single reaction is returned unchanged
    one = r.select(np.array([True, False]))
    assert resolve_squeezes(one, p, v, p_obj, v_obj, np.ones(1, bool), np.array([R]),
                            DEFAULT_PREDICTIVE) is one


def test_resolve_squeezes_hold_keeps_the_squeeze_until_one_reaction_is_left() -> None:
    from executor.level2.predictive import SQUEEZE_LEAD_S, SQUEEZE_SPEEDS_MPS, resolve_squeezes
    from executor.level2.reactions import DEFAULT_PREDICTIVE

    p, v, p_obj, v_obj, r = _squeeze_scene()
    held: dict[int, np.ndarray] = {}
    out = resolve_squeezes(r, p, v, p_obj, v_obj, np.ones(2, bool), np.array([R]),
                           DEFAULT_PREDICTIVE, held=held)
    assert set(held) == {0}
    u = held[0].copy()                                   # the held absolute velocity
    assert np.isclose(np.linalg.norm(u - v[0]), SQUEEZE_SPEEDS_MPS, atol=1e-9).any()
    np.testing.assert_allclose(out.target_v, np.tile(u, (2, 1)), atol=TOL)
    d0 = out.target + out.disp
    np.testing.assert_allclose(d0[0], p[0] + u * SQUEEZE_LEAD_S, atol=TOL)
    # the same reactions with side-steps that no longer cancel (both point one way): the
    # entry test alone would leave them; the held squeeze keeps one common point
    same = replace(r, disp=np.abs(r.disp))
    assert resolve_squeezes(same, p, v, p_obj, v_obj, np.ones(2, bool), np.array([R]),
                            DEFAULT_PREDICTIVE) is same
    kept = resolve_squeezes(same, p, v, p_obj, v_obj, np.ones(2, bool), np.array([R]),
                            DEFAULT_PREDICTIVE, held=held)
    np.testing.assert_allclose(kept.target + kept.disp, d0, atol=TOL)
    # part-way to the held velocity: the point asks for the change still needed (held
    # velocity - current), not the first change again, and moves at the held velocity
    vh = 0.5 * u[None, :]
    mid = resolve_squeezes(same, p, vh, p_obj, v_obj, np.ones(2, bool), np.array([R]),
                           DEFAULT_PREDICTIVE, held=dict(held))
    hnew = dict(held)
    resolve_squeezes(same, p, vh, p_obj, v_obj, np.ones(2, bool), np.array([R]),
                     DEFAULT_PREDICTIVE, held=hnew)
    want = p[0] + (hnew[0] - vh[0]) * SQUEEZE_LEAD_S
    np.testing.assert_allclose(mid.target + mid.disp, np.tile(want, (2, 1)), atol=TOL)
    np.testing.assert_allclose(mid.target_v, np.tile(hnew[0], (2, 1)), atol=TOL)
    # one reaction left: the hold ends and the reaction is returned unchanged
    one = r.select(np.array([True, False]))
    assert resolve_squeezes(one, p, v, p_obj, v_obj, np.ones(1, bool), np.array([R]),
                            DEFAULT_PREDICTIVE, held=held) is one
    assert held == {}


def test_resolve_squeezes_chooses_a_velocity_near_the_formation_velocity() -> None:
    """With v_ref the candidates are v_ref + dv: a vehicle already 1.8 m/s slower than its
    formation is never asked to brake further than max(SQUEEZE_SPEEDS_MPS) off v_ref."""
    from executor.level2.predictive import SQUEEZE_LEAD_S, SQUEEZE_SPEEDS_MPS, resolve_squeezes
    from executor.level2.reactions import DEFAULT_PREDICTIVE

    p, v, p_obj, v_obj, r = _squeeze_scene()
    v_ref = np.array([[1.8, 0.0]])                      # the vehicle (at rest) lags 1.8 m/s
    held: dict[int, np.ndarray] = {}
    out = resolve_squeezes(r, p, v, p_obj, v_obj, np.ones(2, bool), np.array([R]),
                           DEFAULT_PREDICTIVE, held=held, v_ref=v_ref)
    assert set(held) == {0}
    off = np.linalg.norm(held[0] - v_ref[0])
    assert np.isclose(off, SQUEEZE_SPEEDS_MPS, atol=1e-9).any()
    assert off <= max(SQUEEZE_SPEEDS_MPS) + 1e-9
    want = p[0] + (held[0] - v[0]) * SQUEEZE_LEAD_S
    np.testing.assert_allclose(out.target + out.disp, np.tile(want, (2, 1)), atol=TOL)
    np.testing.assert_allclose(out.target_v, np.tile(held[0], (2, 1)), atol=TOL)


def test_reaction_feed_forward_of_predictive_side_steps() -> None:
    from executor.level2.predictive import REACT_ACCEL_FRAC, REACT_T_FRAC, REACT_T_MIN_S

    m = mission(TRI, uos=(UOSpec(id=101, t_spawn=0.0, radius=0.5, position=(4.0, 0.6),
                                 velocity=(-1.5, 0.0)),))
    st = Level2Stage(m, m.ids, PAPER_GAINS, 1 / 60)
    p = slots(m)
    v = np.zeros_like(p)
    for k in range(10):                # the UO's velocity is estimated from its positions
        t = k / 60
        o = st.step(t, p, v, None, np.ones(1, bool), np.array([[4.0 - 1.5 * t, 0.6]]),
                    v_ref=np.zeros(2))
    assert len(o.extra_i) >= 1 and 1 in o.extra_i.tolist()       # vehicle 2 (row 1)
    k = int(np.flatnonzero(o.extra_i == 1)[0])
    r = o.reactions
    s = r.target[k] + r.disp[k] - p[1]
    T = max(r.t_ca[k] * REACT_T_FRAC, REACT_T_MIN_S)
    mag = min(REACT_ACCEL_FRAC * 3.0, 2 * np.linalg.norm(s) / T ** 2)
    np.testing.assert_allclose(o.extra_accel[k], s / np.linalg.norm(s) * mag, atol=1e-12)
    # (the mix with the plan's feed-forward is the control kernel's:
    # tests/executor/test_exec_kernels.py test_control_step_equals_the_separate_calls)
    # paper mode: no reaction feed-forward
    mp = replace(m, avoidance="paper")
    op = Level2Stage(mp, mp.ids, PAPER_GAINS, 1 / 60).step(
        0.0, p, v, None, np.ones(1, bool), np.array([[0.5, 0.6]]), v_ref=np.zeros(2))
    assert len(op.extra_i) and not op.extra_accel.any()


@pytest.mark.parametrize("speed, reacts", [(0.3, False), (1.5, True)])
def test_member_far_off_its_formation_velocity_is_predicted(speed: float, reacts: bool) -> None:
    from executor.level2.predictive import DODGING_MPS

    assert 0.3 < DODGING_MPS < 1.5
    m = mission(TRI)
    st = Level2Stage(m, m.ids, PAPER_GAINS, 1 / 60)
    p = slots(m)                       # 1 at (-3, 3), 2 at (0, 0): 4.2 m apart
    v = np.zeros_like(p)
    v[0] = speed * np.array([1.0, -1.0]) / np.sqrt(2.0)          # 1 heads straight at 2
    o = st.step(0.0, p, v, v_ref=np.zeros(2))
    r = o.reactions
    hit = (r.i == 1) & (r.j == 0)      # vehicle 2 reacts to vehicle 1 (object row 0)
    assert bool(hit.any()) is reacts
    if reacts:                         # predicted (outside the alert circle), with feed-forward
        assert r.dist[hit][0] > R and np.linalg.norm(o.extra_accel[hit][0]) > 0
