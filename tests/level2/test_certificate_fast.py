"""The block-triangular certificate (executor/control/stability.py) against dense computations:
the full (nc + 2) N closed-loop matrix and one dense eigenproblem of the coupling matrix,
on random graphs with cycles, trees and UO (external) reactions."""

from __future__ import annotations

import numpy as np
import pytest

from executor.control.coupling import Coupling, coupling_matrix
from executor.control.linear import PAPER_GAINS, loop_matrix
from executor.control.stability import (
    _external_vector,
    certify,
    certify_augmented,
    closed_loop_matrix,
    coupling_eigenvalues,
    loop_matrices,
    slowest_eigenvalue,
    topology_text,
)


def _random_coupling(rng: np.random.Generator, n: int, p_edge: float) -> Coupling:
    W = np.where(rng.random((n, n)) < p_edge, rng.uniform(0.2, 5.0, (n, n)), 0.0)
    np.fill_diagonal(W, 0.0)
    w_ref = np.where(rng.random(n) < 0.3, rng.uniform(0.5, 2.0, n), 0.0)
    rv = int(rng.integers(n))
    w_ref[rv] = 1.0
    w_ref[W.sum(axis=1) == 0] = 1.0
    return Coupling(tuple(range(10, 10 + n)), W, w_ref, rv)


def _random_external(rng: np.random.Generator, n: int) -> list[tuple[int, float]]:
    k = int(rng.integers(0, n + 1))
    return [(int(i), float(rng.uniform(4.0, 30.0))) for i in rng.integers(0, n, k)]


def _loop_slowest(lam: complex) -> complex:
    ev = np.linalg.eigvals(loop_matrix(PAPER_GAINS, lam if lam.imag else lam.real))
    return complex(ev[np.argmax(ev.real)])


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance from an element of one multiset to the nearest of the other."""
    d = np.abs(a[:, None] - b[None, :])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


@pytest.mark.parametrize("seed", range(40))
def test_spectrum_and_slowest_match_dense_on_random_graphs(seed: int) -> None:
    # mixed graphs: some strongly connected components, some acyclic parts, UO reactions.
    # Tolerance: the dense solvers' error; 1e-6 covers their perturbation of the repeated
    # eigenvalue 1 of acyclic parts (the block method returns it exactly)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 13))
    c = _random_coupling(rng, n, float(rng.uniform(0.05, 0.5)))
    ext = _random_external(rng, n)
    dense_m = np.linalg.eigvals(coupling_matrix(c, _external_vector(c, ext)))
    fast_m = coupling_eigenvalues(c, ext)
    assert fast_m.shape == (n,)
    assert _match(fast_m, dense_m) < 1e-6
    fast = slowest_eigenvalue(c, PAPER_GAINS, external_edges=ext)
    # (a) the modal method on the dense spectrum of M (the previous implementation)
    modal = max((_loop_slowest(complex(lam)) for lam in dense_m), key=lambda z: z.real)
    assert abs(fast.real - modal.real) < 1e-6
    assert abs(fast.imag - abs(modal.imag)) < 1e-6
    # (b) the full (nc + 2) N closed loop: a repeated lam = 1 (acyclic parts) makes its
    # eigenvalue -0.66 + 1.16j defective there, which dense LAPACK perturbs by up to
    # ~1e-4 (eps^(1/k) for a Jordan block of size k); 1e-3
    ev = np.linalg.eigvals(closed_loop_matrix(c, PAPER_GAINS, external_edges=ext))
    dense = ev[np.argmax(ev.real)]
    assert abs(fast.real - dense.real) < 1e-3
    if abs(dense.real) > 1e-2:
        assert certify(c, PAPER_GAINS, external_edges=ext).stable == (dense.real < 0)


@pytest.mark.parametrize("seed", range(10))
def test_strongly_connected_graphs_match_dense_closely(seed: int) -> None:
    # one strongly connected component (generic weights: simple eigenvalues): 1e-9
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(3, 9))
    c = _random_coupling(rng, n, 0.7)
    W = np.array(c.W)
    for k in range(n):                                  # add a ring: strongly connected
        W[(k + 1) % n, k] = W[(k + 1) % n, k] or 1.0
    c = Coupling(c.ids, W, c.w_ref, c.rv)
    ext = _random_external(rng, n)
    ev = np.linalg.eigvals(closed_loop_matrix(c, PAPER_GAINS, external_edges=ext))
    dense = ev[np.argmax(ev.real)]
    fast = slowest_eigenvalue(c, PAPER_GAINS, external_edges=ext)
    assert abs(fast.real - dense.real) < 1e-9
    assert abs(fast.imag - abs(dense.imag)) < 1e-9


def test_large_tree_with_uo_reactions_is_the_single_vehicle_loop() -> None:
    # leader-follower tree of 600 vehicles + UO reactions: every block is 1 x 1 (lam = 1),
    # so the slowest eigenvalue is exactly the single-vehicle loop's
    n = 600
    edges = [(k // 2, k) for k in range(1, n)]
    c = Coupling.from_topology(tuple(range(n)), edges, 0)
    ext = [(k, 4.0 + k % 27) for k in range(0, n, 7)]
    assert np.array_equal(coupling_eigenvalues(c, ext), np.ones(n, complex))
    ev = np.linalg.eigvals(loop_matrix(PAPER_GAINS, 1.0))
    one = ev[np.argmax(ev.real)]
    got = slowest_eigenvalue(c, PAPER_GAINS, external_edges=ext)
    assert got == complex(one.real, abs(one.imag))
    assert got.real == pytest.approx(-0.6629, abs=1e-4)           # leader-follower


def test_tree_with_mutual_reactions_blocks() -> None:
    # a chain plus two mutual reactions: two 2 x 2 blocks, eigenvalues 1 +- sqrt(m_ab m_ba)
    n = 40
    c = Coupling.from_topology(tuple(range(n)), [(k - 1, k) for k in range(1, n)], 0)
    W = np.array(c.W)
    W[10, 11] = 4.0
    W[20, 21] = 4.0
    aug = Coupling(c.ids, W, c.w_ref, c.rv)
    M = coupling_matrix(aug)
    lam = np.sort_complex(coupling_eigenvalues(aug))
    want = [1 - np.sqrt(M[10, 11] * M[11, 10]), 1 + np.sqrt(M[10, 11] * M[11, 10]),
            1 - np.sqrt(M[20, 21] * M[21, 20]), 1 + np.sqrt(M[20, 21] * M[21, 20])]
    other = np.sort_complex(np.r_[np.ones(n - 4), want].astype(complex))
    np.testing.assert_allclose(lam, other, atol=1e-12)


def test_loop_matrices_equal_loop_matrix() -> None:
    lams = np.array([0.3, 1.0, 1.7])
    got = loop_matrices(PAPER_GAINS, lams)
    for k, lam in enumerate(lams):
        assert np.array_equal(got[k], loop_matrix(PAPER_GAINS, float(lam)))
    lc = np.array([0.5 + 0.2j, 1.1 - 0.7j])
    got = loop_matrices(PAPER_GAINS, lc)
    for k, lam in enumerate(lc):
        assert np.array_equal(got[k], loop_matrix(PAPER_GAINS, complex(lam)))


def _topology_text_loop(c: Coupling, ext: list[tuple[int, float]]) -> str:
    # the straightforward O(N^2) loop the vectorised topology_text replaced
    parts = []
    for a in range(c.n):
        for b in range(c.n):
            fwd, back = c.W[b, a] > 0, c.W[a, b] > 0
            if fwd and back and a < b:
                parts.append(f"{c.ids[a]}<->{c.ids[b]}")
            elif fwd and not back:
                parts.append(f"{c.ids[a]}->{c.ids[b]}")
    text = (", ".join(parts) if parts else "(no edges)") + f"; RV {c.ids[c.rv]}"
    for idx, _w in ext:
        text += f"; UO->{c.ids[int(idx)]}"
    return text


@pytest.mark.parametrize("seed", range(20))
def test_topology_text_equals_loop(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    n = int(rng.integers(1, 15))
    c = _random_coupling(rng, n, float(rng.uniform(0.0, 0.6)))
    ext = _random_external(rng, n)
    assert topology_text(c, ext) == _topology_text_loop(c, ext)


def test_external_edges_still_validated() -> None:
    c = Coupling.from_topology((1, 2), [(1, 2)], 1)
    with pytest.raises(ValueError):
        slowest_eigenvalue(c, PAPER_GAINS, external_edges=[(5, 1.0)])
    with pytest.raises(ValueError):
        certify(c, PAPER_GAINS, external_edges=[(0, 0.0)])


def _dense_augmented(c: Coupling, internal: list) -> Coupling:
    W = np.array(c.W)
    for i, j, w, added in internal:
        W[i, j] = (W[i, j] + w) if added else w
    return Coupling(c.ids, W, c.w_ref, c.rv)


@pytest.mark.parametrize("seed", range(30))
def test_certify_augmented_equals_certify_of_the_dense_augmented_coupling(seed: int) -> None:
    # reactions as modifications (added edges, replaced terms incl. weight 0, repeats):
    # the same certificate, field by field, as building the augmented W
    rng = np.random.default_rng(300 + seed)
    n = int(rng.integers(2, 30))
    c = _random_coupling(rng, n, float(rng.uniform(0.0, 0.3)))
    internal = []
    for _ in range(int(rng.integers(0, 8))):
        i, j = (int(x) for x in rng.choice(n, 2, replace=False))
        w = 0.0 if rng.random() < 0.15 else float(rng.uniform(0.5, 30.0))
        internal.append((i, j, w, bool(rng.random() < 0.6)))
    ext = _random_external(rng, n)
    fast = certify_augmented(c, PAPER_GAINS, internal=internal, external_edges=ext, name="x")
    dense = certify(_dense_augmented(c, internal), PAPER_GAINS, "x", external_edges=ext)
    assert fast == dense


def test_stabilise_reactions_fast_path_equals_dense_path() -> None:
    # the same decisions and events through certify.augmented and through a plain callable
    # (which makes stabilise_reactions build each augmented coupling)
    from executor.level2.certificate import stabilise_reactions
    from executor.level2.reactions import Reactions

    rng = np.random.default_rng(5)
    n = 12
    c = Coupling.from_topology(tuple(range(n)), [(k - 1, k) for k in range(1, n)], 0)
    fallbacks = 0
    for _trial in range(20):
        k = int(rng.integers(1, 10))
        i = rng.integers(0, n, k)
        j = rng.integers(0, n + 4, k)
        j = np.where(j == i, (j + 1) % (n + 4), j)
        z = np.zeros((k, 2))
        r = Reactions(i, j, z, z.copy(), rng.uniform(0.5, 30.0, k), rng.random(k) < 0.7,
                      z.copy(), np.ones(k), np.ones(k, bool), np.zeros(k), np.ones(k))
        ov = np.r_[np.arange(n), -np.ones(4, int)]
        out_f, ev_f = stabilise_reactions(r, certify, c, PAPER_GAINS, object_vehicle_index=ov)
        out_d, ev_d = stabilise_reactions(r, lambda *a, **kw: certify(*a, **kw), c,
                                          PAPER_GAINS, object_vehicle_index=ov)
        assert ev_f == ev_d
        fallbacks += bool(ev_f)
        for f in ("i", "j", "w", "added"):
            assert np.array_equal(getattr(out_f, f), getattr(out_d, f))
    assert 3 <= fallbacks <= 17                   # both stable and unstable requests seen


@pytest.mark.parametrize("seed", range(10))
def test_scc_kernel_equals_scipy(seed: int) -> None:
    # the compiled Tarjan against scipy's strongly connected components (same partition)
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    from executor.control.graph_kernels import scc_labels

    rng = np.random.default_rng(400 + seed)
    n = int(rng.integers(1, 300))
    e = int(rng.integers(0, 3 * n))
    a = rng.integers(0, n, e).astype(np.int64)
    b = rng.integers(0, n, e).astype(np.int64)
    k, lab = scc_labels(n, a, b)
    k2, lab2 = connected_components(csr_matrix((np.ones(e), (a, b)), shape=(n, n)),
                                    directed=True, connection="strong")
    assert k == k2
    # same partition: labels map one-to-one
    pairs = set(zip(lab.tolist(), lab2.tolist()))
    assert len(pairs) == k and len({p for p, _ in pairs}) == k
