"""Augmented-formation stability fallback with a constructed and the real
certificate (executor/control/stability.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from executor.control.coupling import Coupling
from executor.control.linear import PAPER_GAINS
from executor.control.stability import certify
from executor.level2.certificate import stabilise_reactions
from executor.level2.reactions import Reactions


@dataclass(frozen=True)
class _Cert:
    stable: bool
    slowest: complex


def _reactions(i: list[int], j: list[int], w: list[float], added: list[bool]) -> Reactions:
    k = len(i)
    z = np.zeros((k, 2))
    return Reactions(np.array(i), np.array(j), z, z.copy(), np.array(w, float),
                     np.array(added), z.copy(), np.ones(k), np.ones(k, bool), np.zeros(k),
                     np.ones(k))


def test_constructed_certificate_fallback_order() -> None:
    c = Coupling.from_topology([1, 2, 3], [(1, 2), (2, 1), (2, 3), (3, 2)], 2)
    ov = np.array([0, 1, 2, -1])           # objects: the 3 vehicles, then one UO
    r = _reactions([0, 2, 1], [2, 0, 3], [8.0, 8.0, 5.0], [True, True, True])

    def cert_max_intra(limit: float):
        # "stable" iff every internal weight <= limit (a certify callable we control)
        def f(cp, gains, external_edges=()):
            return _Cert(bool(cp.W.max() <= limit), complex(cp.W.max() - limit, 0))
        return f

    out, ev = stabilise_reactions(r, cert_max_intra(100.0), c, None, object_vehicle_index=ov)
    assert out is r and ev == []                                  # stable as requested
    out, ev = stabilise_reactions(r, cert_max_intra(2.5), c, None, object_vehicle_index=ov)
    np.testing.assert_allclose(out.w, [2.0, 2.0, 5.0])           # intra scaled by 0.25
    assert [e["action"] for e in ev] == ["requested_unstable", "scale_intra_weights_0.25"]
    out, ev = stabilise_reactions(r, cert_max_intra(0.5), c, None, object_vehicle_index=ov)
    # 0.1 * 8 = 0.8 still > 0.5; breaking the mutual 1<->3 pair leaves one 8.0 edge ->
    # unstable too; final fallback: UO reactions only (external edges, W unchanged)
    assert ev[-1]["action"] == "uo_reactions_only" and out.j.tolist() == [3]


def test_real_certificate_on_triangle_with_reactions() -> None:
    # paper triangle (docs/validation.md: stable, slowest real part -0.10); UO reactions on 1 and 2
    c = Coupling.from_topology([1, 2, 3], [(1, 2), (2, 1), (2, 3), (3, 2), (1, 3), (3, 1)], 2)
    assert certify(c, PAPER_GAINS).stable
    r = _reactions([0, 1], [3, 3], [30.0, 4.0], [True, True])
    out, ev = stabilise_reactions(r, certify, c, PAPER_GAINS,
                                  object_vehicle_index=np.array([0, 1, 2, -1]))
    assert out is r and ev == []        # exogenous UO nodes keep the triangle stable


def test_real_certificate_unstable_ring_falls_back() -> None:
    # docs/validation.md: a 5-vehicle ring with one reference-tracking vehicle is unstable (+1.70);
    # a runaway-style intra-group reaction does not fix that: the fallback must say so
    ring = [(k, k % 5 + 1) for k in range(1, 6)]
    c = Coupling.from_topology([1, 2, 3, 4, 5], ring, 1)
    base = certify(c, PAPER_GAINS)
    assert not base.stable
    r = _reactions([2], [1], [1.0], [True])
    out, ev = stabilise_reactions(r, certify, c, PAPER_GAINS,
                                  object_vehicle_index=np.array([0, 1, 2, 3, 4]), t=3.0)
    assert ev[0]["action"] == "requested_unstable" and ev[0]["t"] == 3.0
    assert ev[-1]["action"] == "uo_reactions_only" and ev[-1]["stable"] is False
    assert len(out) == 0
