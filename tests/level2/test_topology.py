"""Roles, RV selection, join / leave, discard with connectivity-keeping rebuild (Sec. II-A)."""

from __future__ import annotations

import pytest

from executor.level2.topology import TopologyState, discard, join, leave, link_down, out_of_range
from formats.errors import InputError
from formats.mission import parse_edges
from formats.roles import NON_REACTION, RELAY, SINK, edge_text, reachable, roles, select_reference_vehicle

# Fig. 1 / eq. (2). The extracted eq. (2) prints T_1<->3, which would make vehicle 1 a
# relay; the text says vehicle 1 is the sink, so the arrow is read as T_3->1 (README).
FIG1 = parse_edges(["2->1", "3->1", "2<->3", "2<->4", "4->3", "5->4", "5->3"])
FIG5 = parse_edges(["1<->2", "2<->3", "3<->4", "4<->1", "3<->1"])
PAPER = parse_edges(["1<->2", "2<->3", "1<->3"])


def test_fig1_roles() -> None:
    r = roles(range(1, 6), FIG1)
    # paper Sec. II-A: vehicle 1 sink, 2/3/4 relay, 5 non-reaction
    assert r == {1: SINK, 2: RELAY, 3: RELAY, 4: RELAY, 5: NON_REACTION}


def test_rv_selection_rules() -> None:
    # Fig. 1 without 5: 2 is the relay with most interconnections (1, 3, 4) and reaches
    # everyone -> 2; a sink (1) is never chosen
    es = [e for e in FIG1 if 5 not in e]
    assert select_reference_vehicle(range(1, 5), es) == 2
    # Fig. 5 topology: 1 and 3 both have 3 neighbours, all relay -> lowest id 1
    assert select_reference_vehicle(range(1, 5), FIG5) == 1
    # paper triangle: all equal -> lowest id (the paper's mission names 2 explicitly)
    assert TopologyState.create([1, 2, 3], PAPER, "auto").rv == 1
    assert TopologyState.create([1, 2, 3], PAPER, 2).rv == 2


def test_fig1_rv_is_the_only_vehicle_reaching_all() -> None:
    # in Fig. 1 only vehicle 5 reaches every vehicle along reaction edges (rule 1 of our
    # ranking); our tie-break puts reachability before the relay preference
    assert reachable(FIG1, 5, range(1, 6)) == {1, 2, 3, 4, 5}
    assert reachable(FIG1, 2, range(1, 6)) == {1, 2, 3, 4}
    assert select_reference_vehicle(range(1, 6), FIG1) == 5


def test_sink_cannot_be_rv() -> None:
    with pytest.raises(InputError, match="sink"):
        TopologyState.create(range(1, 6), FIG1, 1, file="m.yaml")


def test_discard_keeps_connectivity() -> None:
    # chain 1<->2<->3<->4 with RV 1; losing 2 orphans {3, 4}: rebuild links 1<->3 (nearest)
    chain = parse_edges(["1<->2", "2<->3", "3<->4"])
    st = TopologyState.create([1, 2, 3, 4], chain, 1)
    pos = {1: (0, 0), 2: (3, 0), 3: (6, 0), 4: (9, 0)}
    new, ev = discard(st, 2, 12.0, "breakdown", pos)
    assert new.vehicles == {1, 3, 4} and new.connected()
    assert new.edges == frozenset(parse_edges(["1<->3", "3<->4"]))
    types = [e["type"] for e in ev]
    assert types[0] == "vehicle_discarded" and ev[0]["reason"] == "breakdown"
    assert {e["edge"] for e in ev if e["type"] == "topology_remove"} == {"1->2", "2->1", "2->3", "3->2"}
    assert {e["edge"] for e in ev if e["type"] == "topology_add"} == {"1->3", "3->1"}


def test_rv_breakdown_handover() -> None:
    st = TopologyState.create([1, 2, 3], PAPER, 2)
    new, ev = discard(st, 2, 40.0, "breakdown", {1: (-3, 3), 2: (0, 0), 3: (-3, -3)})
    assert new.rv == 1 and new.connected() and new.edges == frozenset({(1, 3), (3, 1)})
    rc = [e for e in ev if e["type"] == "role_change"]
    assert {"vehicle": 2, "from": "rv", "to": "discarded"}.items() <= rc[0].items()
    assert any(e["vehicle"] == 1 and e["to"] == "rv" for e in rc)


def test_rv_breakdown_in_star_rebuilds() -> None:
    # star around RV 1: every leaf only connected through 1 -> provisional RV 2 (lowest id
    # of equal isolated leaves), nearest-pair reconnection 2<->3 (2.24 m), 3<->4 (3.61 m),
    # then the RV is re-selected on the rebuilt graph: 3, the relay with most neighbours
    star = parse_edges(["1<->2", "1<->3", "1<->4"])
    pos = {1: (0, 0), 2: (1, 0), 3: (0, 2), 4: (-3, 0)}
    new, _ = discard(TopologyState.create([1, 2, 3, 4], star, 1), 1, 5.0, "breakdown", pos)
    assert new.rv in {2, 3, 4} and new.connected()
    assert new.rv == 3 and edge_text(new.edges) == ["2<->3", "3<->4"]


def test_link_down_rebuild_avoids_the_dead_link() -> None:
    st = TopologyState.create([1, 2, 3], PAPER, 2)
    new, ev = link_down(st, [(1, 3)], 50.0)
    assert new.connected() and (1, 3) not in new.edges and (3, 1) not in new.edges
    assert {e["edge"] for e in ev if e["type"] == "topology_remove"} == {"1->3", "3->1"}
    # now also 2<->3 fails: 3 can only be reached through a link that is down -> discarded
    new2, ev2 = link_down(new, [(2, 3)], 51.0)
    assert new2.vehicles == {1, 2} and new2.connected()
    assert any(e["type"] == "vehicle_discarded" and e["vehicle"] == 3 for e in ev2)


def test_join_and_leave() -> None:
    st = TopologyState.create([1, 2, 3], PAPER, 2)
    pos = {1: (-3, 3), 2: (0, 0), 3: (-3, -3), 4: (-6, 0)}
    new, ev = join(st, 4, 10.0, pos)
    assert new.vehicles == {1, 2, 3, 4} and new.connected()
    assert roles(new.vehicles, new.edges)[4] == RELAY
    assert {e["edge"] for e in ev if e["type"] == "topology_add"} == {"1->4", "4->1", "3->4", "4->3"}
    back, ev2 = leave(new, 4, 20.0, pos)
    assert back.edges == st.edges and back.rv == 2
    assert ev2[0] == {"t": 20.0, "type": "vehicle_discarded", "vehicle": 4, "reason": "leave"}


def test_out_of_range() -> None:
    st = TopologyState.create([1, 2, 3], PAPER, 2)
    pos = {1: (0, 0), 2: (50, 0), 3: (200, 0)}
    bad, alone = out_of_range(st, pos, 60.0)
    assert bad == frozenset({(1, 3), (3, 1), (2, 3), (3, 2)}) and alone == [3]
    new, ev = discard(st, 3, 30.0, "comm_range", pos, comm_range=60.0)
    assert new.vehicles == {1, 2} and new.connected()
