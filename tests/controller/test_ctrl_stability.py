"""Formation-stability certificates (executor/control/stability.py) against the numbers of
docs/validation.md."""

from __future__ import annotations

import numpy as np
import pytest

from executor.control.coupling import Coupling
from executor.control.linear import PAPER_GAINS, loop_matrix
from executor.control.stability import certify, closed_loop_matrix, slowest_eigenvalue

TRI = [(1, 2), (2, 1), (2, 3), (3, 2), (1, 3), (3, 1)]
RING5 = [(i, i % 5 + 1) for i in range(1, 6)]
RING5 = RING5 + [(b, a) for a, b in RING5]


def _full_slowest(c, **kw):
    ev = np.linalg.eigvals(closed_loop_matrix(c, PAPER_GAINS, **kw))
    return ev[np.argmax(ev.real)]


def test_triangle_is_stable():
    # docs/validation.md: the all-bidirectional triangle with RV 2 is stable, slowest real part -0.10
    c = Coupling.from_topology([1, 2, 3], TRI, 2)
    cert = certify(c, PAPER_GAINS, "reference")
    assert cert.stable
    assert cert.slowest.real == pytest.approx(-0.10, abs=0.01)
    assert cert.topology == "1<->2, 1<->3, 2<->3; RV 2"


def test_leader_follower_tree_is_stable():
    # docs/validation.md: leader-follower trees are stable, slowest real part -0.66 (= one vehicle)
    c = Coupling.from_topology([1, 2, 3, 4], [(1, 2), (1, 3), (3, 4)], 1)
    cert = certify(c, PAPER_GAINS)
    assert cert.stable
    assert cert.slowest.real == pytest.approx(-0.66, abs=0.01)


def test_five_ring_is_unstable():
    # docs/validation.md: the bidirectional 5-vehicle ring with one reference-tracking vehicle is
    # unstable, slowest real part +1.70 (coupling eigenvalue 1.809 > the loop's gain margin)
    c = Coupling.from_topology([1, 2, 3, 4, 5], RING5, 1)
    cert = certify(c, PAPER_GAINS)
    assert not cert.stable
    assert cert.slowest.real == pytest.approx(1.70, abs=0.01)


def test_gain_margin_of_single_loop():
    # why the ring fails: the loop with plant gain lam is stable for lam in (0, ~1.8]
    # and unstable at lam = 2 (measured: lam = 1.5 -> -0.58, lam = 2 -> +3.19)
    def worst(lam):
        return np.linalg.eigvals(loop_matrix(PAPER_GAINS, lam)).real.max()

    assert worst(1.5) == pytest.approx(-0.575, abs=0.01)
    assert worst(2.0) == pytest.approx(3.186, abs=0.01)


DIRECTED_RING5 = [(i, i % 5 + 1) for i in range(1, 6)]


@pytest.mark.parametrize("edges,n", [(TRI, 3), (RING5, 5), (DIRECTED_RING5, 5)])
def test_modal_equals_full_matrix(edges, n):
    # Schur argument: spectrum of the 9N loop == union over eig(M) of the 9-state loop
    c = Coupling.from_topology(range(1, n + 1), edges, 1)
    full = _full_slowest(c)
    modal = slowest_eigenvalue(c, PAPER_GAINS)
    assert modal.real == pytest.approx(full.real, abs=1e-8)
    assert abs(modal.imag) == pytest.approx(abs(full.imag), abs=1e-8)
    assert closed_loop_matrix(c, PAPER_GAINS).shape == (9 * n, 9 * n)


def test_augmented_triangle_with_uo_edges():
    # Level 2 (Algorithm 2): one vehicle gains a reaction edge to a UO; the UO's motion is
    # exogenous, so it only adds weight to the mean. Triangle stays stable (measured
    # -0.190 for a non-RV, -0.155 for the RV, both faster than the bare -0.096).
    c = Coupling.from_topology([1, 2, 3], TRI, 2)
    got = [certify(c, PAPER_GAINS, external_edges=[(i, 1.0)]) for i in range(3)]
    assert all(g.stable for g in got)
    assert got[0].slowest.real == pytest.approx(-0.190, abs=0.005)
    assert got[1].slowest.real == pytest.approx(-0.155, abs=0.005)
    assert got[0].topology.endswith("; UO->1")
    full = _full_slowest(c, external_edges=[(0, 1.0)])
    assert full.real == pytest.approx(got[0].slowest.real, abs=1e-8)


def test_large_fleet_is_cheap():
    # modal method: 1000-vehicle leader-follower chain certified in well under a second
    n = 1000
    c = Coupling.from_topology(range(n), [(i, i + 1) for i in range(n - 1)], 0)
    cert = certify(c, PAPER_GAINS)
    assert cert.stable and cert.slowest.real == pytest.approx(-0.663, abs=0.01)


def test_auto_reference_vehicle_rules():
    # docs/formats.md, reference_vehicle: auto: a sink is never RV; first, every other
    # vehicle must be reachable from it; then relays before leaders, most neighbours
    from formats.roles import select_reference_vehicle

    assert select_reference_vehicle([1, 2, 3], TRI) == 1
    # 2 and 3 are relays, but only from 1 are both others reachable
    assert select_reference_vehicle([1, 2, 3], [(1, 2), (2, 3), (3, 2)]) == 1
    assert select_reference_vehicle([1, 2, 3], [(1, 2), (1, 3)]) == 1   # leader-following
    assert select_reference_vehicle([1, 2, 3], [(1, 2), (2, 1), (2, 3)]) == 2


def test_certificates_and_runtime_pick_the_same_rv():
    # one rule everywhere: formca check's coupling, the planner and the runtime all resolve
    # `auto` through formats.roles.resolve_reference_vehicle (2,000 random 5-vehicle graphs)
    from dataclasses import replace

    from executor.control.stability import mission_coupling
    from executor.level2.topology import TopologyState
    from formats.maps import Map
    from formats.mission import paper_mission
    from formats.roles import resolve_reference_vehicle, select_reference_vehicle

    rng = np.random.default_rng(7)
    base = paper_mission(Map("open", (0.0, 0.0, 10.0, 10.0), (1.0, 1.0), (9.0, 9.0)))
    ids = [1, 2, 3, 4, 5]
    for _ in range(2000):
        es = sorted({(int(a), int(b)) for a, b in rng.integers(1, 6, (rng.integers(1, 9), 2))
                     if a != b})
        try:
            rv = select_reference_vehicle(ids, es)
        except ValueError:
            continue
        ref = {i: (-float(k), 0.0) for k, i in enumerate(ids)}
        m = replace(base, vehicles=tuple(replace(base.vehicles[0], id=i) for i in ids),
                    formation=replace(base.formation, reference=ref, edges=tuple(es),
                                      reference_vehicle="auto"))
        assert resolve_reference_vehicle(m) == rv
        assert mission_coupling(m).ids[mission_coupling(m).rv] == rv
        assert TopologyState.create(ids, es, "auto").rv == rv


def test_remembered_loop_eigenvalues_equal_fresh_ones():
    """slowest_eigenvalue remembers each batch of loop eigenproblems per gains and lam values:
    the remembered answer is the fresh one, bit for bit, for trees (every lam exactly 1) and
    cyclic graphs, and other gains do not share it."""
    from dataclasses import replace

    import executor.control.stability as st

    cases = [Coupling.from_topology([1, 2, 3], [(2, 1), (2, 3)], 2),
             Coupling.from_topology([1, 2, 3], [(1, 2), (2, 1), (2, 3), (3, 2), (1, 3), (3, 1)], 2),
             Coupling.from_topology(range(1, 6), [(1, 2), (2, 3), (3, 4), (4, 5), (5, 1)], 1)]
    slower = replace(PAPER_GAINS, kp=2.0)
    for c in cases:
        st._LOOP_CACHE.clear()
        fresh = slowest_eigenvalue(c, PAPER_GAINS, external_edges=[(0, 2.5)])
        again = slowest_eigenvalue(c, PAPER_GAINS, external_edges=[(0, 2.5)])
        assert again == fresh and len(st._LOOP_CACHE) >= 1
        st._LOOP_CACHE.clear()
        other = slowest_eigenvalue(c, slower, external_edges=[(0, 2.5)])
        slowest_eigenvalue(c, PAPER_GAINS, external_edges=[(0, 2.5)])
        assert slowest_eigenvalue(c, slower, external_edges=[(0, 2.5)]) == other != fresh
