"""Formation-stability certificates: the coupled linear closed loop of N vehicles.

Builds and analyses matrices only; it must not simulate, plan or print (the CLI prints).

Model (per axis; the axes decouple): vehicle i is p_i'' = u_i, its controller reads
e = M p (executor/control/coupling.py ``coupling_matrix``; reference point, slots and
external nodes are exogenous and set to zero), u_i from executor/control/linear.py
``controller_state_space``. With a Schur form M = Q T Q^H the loop is block-triangular, so
its spectrum is the union over the eigenvalues lam of M of the single-vehicle loop with
plant gain lam (``linear.loop_matrix``); ``closed_loop_matrix`` builds the full (nc + 2) N
matrix for cross-checks and small N.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from executor.control.coupling import Coupling, coupling_matrix
from executor.control.linear import ControllerGains, controller_state_space
from formats.roles import resolve_reference_vehicle

if TYPE_CHECKING:
    from executor.control.robustness import DelayMargin

__all__ = ["Certificate", "STABLE_TOL", "closed_loop_matrix", "slowest_eigenvalue",
           "coupling_eigenvalues", "loop_matrices", "certify_augmented",
           "certify", "topology_text", "mission_coupling", "certificate_table",
           ]

#: a loop is certified stable when every eigenvalue has real part < -STABLE_TOL [1/s]
STABLE_TOL = 1e-6


@dataclass(frozen=True)
class Certificate:
    """One row of the certificate table.

    name : formation representation (e.g. "reference", "lateral-2.0", "reference + UO->3").
    topology : the reaction topology, e.g. "1<->2, 2<->3, 1<->3; RV 2".
    slowest : eigenvalue of the coupled loop with the largest real part [1/s].
    stable : slowest.real < -STABLE_TOL.
    delay : executor.control.robustness.DelayMargin of the sampled loop, or None (only
        ``certificate_table`` fills it).
    dist_gain : H-infinity norm from a force disturbance per unit mass to the formation
        error of the sampled loop [m per m/s^2] (inf: unstable), or None (only
        ``certificate_table`` fills it).
    """

    name: str
    topology: str
    slowest: complex
    stable: bool
    delay: DelayMargin | None = None
    dist_gain: float | None = None


def _external_vector(c: Coupling, external_edges: Iterable[tuple[int, float]]) -> np.ndarray:
    """(N,) total external (UO) reaction weight per vehicle; ValueError names the first bad
    edge (row outside 0..N-1, or weight not > 0)."""
    ext = np.zeros(c.n)
    edges = list(external_edges)
    if not edges:
        return ext
    idx = np.array([int(i) for i, _w in edges], dtype=np.int64)
    w = np.array([float(x) for _i, x in edges])
    bad_i = ~((idx >= 0) & (idx < c.n))
    bad = bad_i | ~(w > 0)
    if bad.any():
        k = int(np.argmax(bad))
        if bad_i[k]:
            raise ValueError(f"external edge names row {idx[k]}, not in 0..{c.n - 1}")
        raise ValueError(f"external edge weight must be > 0, got {edges[k][1]}")
    np.add.at(ext, idx, w)                     # in order, as ext[i] += w edge by edge
    return ext


def closed_loop_matrix(c: Coupling, gains: ControllerGains, *,
                       external_edges: Iterable[tuple[int, float]] = ()) -> np.ndarray:
    """Continuous closed loop of the whole formation, one axis.

    Parameters
    ----------
    c : coupling (topology, weights, reference vehicle).
    gains : the controller used by every vehicle.
    external_edges : (vehicle row, weight) pairs — the vehicle gains a reaction edge to an
        external non-reaction node (a UO, whose motion is exogenous), as Level 2 creates.

    Returns
    -------
    (N (nc + 2), N (nc + 2)) float array; vehicle-major state [p_i, p_i', xc_i].
    """
    M = coupling_matrix(c, _external_vector(c, external_edges))
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    nc = Ac.shape[0]
    n1 = nc + 2
    F = np.zeros((n1, n1))
    F[0, 1] = 1.0
    F[1, 2:] = Cc[0]
    F[2:, 2:] = Ac + np.outer(Bc[:, 2], Cc[0])
    G = np.zeros((n1, 2))            # input [e, e']
    G[1, :] = Dc[0]
    G[2:, :] = Bc[:, :2] + np.outer(Bc[:, 2], Dc[0])
    Ke = np.zeros((n1, n1))
    Ke[:, 0] = G[:, 0]               # e_i = sum_j M_ij p_j
    Ke[:, 1] = G[:, 1]               # e_i' = sum_j M_ij p_j'
    return np.kron(np.eye(c.n), F) + np.kron(M, Ke)


@dataclass(frozen=True)
class _Graph:
    """The reaction graph of a coupling, possibly with modified entries (private).

    a, b : (E,) int64, the entries W[a, b] > 0 in row-major order (a reacts to b, the edge
    b->a). rows(idx) : the full W rows idx, (k, N) float. mods : {(a, b): value} entries
    that differ from ``c.W`` (augmented certificates), empty for ``c`` itself.
    """

    c: Coupling
    a: np.ndarray
    b: np.ndarray
    mods: dict

    @classmethod
    def of(cls, c: Coupling, mods: dict | None = None) -> _Graph:
        mods = mods or {}
        if _BASE and _BASE[0][0] is c:
            a, b = _BASE[0][1], _BASE[0][2]         # cached: couplings are immutable
        else:
            a, b = (x.astype(np.int64) for x in np.nonzero(np.asarray(c.W)))  # W >= 0
            _BASE[:] = [(c, a, b)]
        if mods:
            n = c.n
            mk = np.array([p * n + q for p, q in mods], dtype=np.int64)
            mv = np.array(list(mods.values()), dtype=float)
            k0 = a * n + b
            keys = np.union1d(k0[~np.isin(k0, mk)], mk[mv > 0])
            a, b = keys // n, keys % n
        return cls(c, a, b, mods)

    def rows(self, idx: np.ndarray) -> np.ndarray:
        R = np.asarray(self.c.W)[idx]
        if self.mods:
            R = np.array(R)
            flat = idx.reshape(-1)
            Rf = R.reshape(-1, self.c.n)
            for (p, q), v in self.mods.items():
                Rf[flat == p, q] = v
        return R

    def has(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(K,) bool: W[p, q] > 0 in this graph."""
        if not self.mods:
            return np.asarray(self.c.W)[p, q] > 0
        n = self.c.n
        return np.isin(p.astype(np.int64) * n + q, self.a * n + self.b)


#: last coupling whose reaction pairs were computed: [(coupling, a, b)] (Level 2 certifies
#: many augmentations of one coupling; the coupling and its W are immutable)
_BASE: list = []


def coupling_eigenvalues(c: Coupling, external_edges: Iterable[tuple[int, float]] = (), *,
                         _graph: _Graph | None = None) -> np.ndarray:
    """All eigenvalues of the coupling matrix M = I - W / tot (``coupling_matrix``), (N,) complex.

    Block-triangular method: ordering the vehicles by the strongly connected components of
    the reaction graph (i -> j where W[i, j] > 0) in topological order makes M block
    triangular, so its spectrum is the union of the spectra of the diagonal blocks
    M[C, C]. A vehicle in no cycle (every vehicle of a leader-follower tree; a UO reaction
    only adds to its row's denominator) is a 1 x 1 block whose eigenvalue is exactly
    M_ii = 1; only the cycles' blocks need an eigensolver (same-size blocks in one call;
    the symmetric solver where the block's weights are symmetric).
    This is exact — and more accurate than one dense eigenproblem, which perturbs the
    defective eigenvalue 1 of a long chain by about eps^(1/chain length).

    Parameters
    ----------
    c : coupling (topology, weights, reference vehicle).
    external_edges : (vehicle row, weight > 0) pairs, reaction edges to external
        non-reaction nodes (UOs); each adds its weight to its row's denominator (default none).
    _graph : private: the reaction graph of ``c``, possibly with Level 2's modified entries
        (default None: built from ``c.W``).

    Returns
    -------
    (N,) complex array, the eigenvalues with multiplicity (the 1 x 1 blocks first).

    Raises
    ------
    ValueError : an external edge names a row outside 0..N-1 or has a weight not > 0.
    """
    n = c.n
    ext = _external_vector(c, external_edges)         # validates the edges
    if n == 0:
        return np.zeros(0, complex)
    g = _Graph.of(c) if _graph is None else _graph
    lams = np.ones(n, complex)
    if g.a.size == 0:
        return lams
    from executor.control.graph_kernels import scc_labels

    ncomp, lab = scc_labels(n, g.a, g.b)
    if ncomp == n:
        return lams                                  # acyclic: every block is 1 x 1
    size = np.bincount(lab, minlength=ncomp)
    big = np.flatnonzero(size > 1)
    order = np.argsort(lab, kind="stable")           # members of each component, ascending
    start = np.r_[0, np.cumsum(size)]
    out = [np.ones(int(np.sum(size == 1)), complex)]
    for s in np.unique(size[big]):
        comps = big[size[big] == s]
        rows = np.stack([order[start[q]:start[q] + s] for q in comps])     # (B, s)
        R = g.rows(rows)                                                   # (B, s, N)
        Wb = np.take_along_axis(R, np.broadcast_to(rows[:, None, :], R.shape[:2] + (s,)),
                                axis=2)                                    # (B, s, s)
        tot = R.sum(axis=2) + c.w_ref[rows] + ext[rows]                    # full row sums
        safe = np.where(tot > 0, tot, 1.0)
        sym = np.array_equal(Wb, Wb.transpose(0, 2, 1))
        if sym:
            # symmetric weights (two-way edges of equal weight): M_C = I - D^-1 W_C is
            # similar to I - D^-1/2 W_C D^-1/2, symmetric, so its eigenvalues are real and
            # come from the (faster, more accurate) symmetric solver
            r = 1.0 / np.sqrt(safe)
            S = np.eye(int(s)) - Wb * r[:, :, None] * r[:, None, :]
            out.append(np.linalg.eigvalsh(S).reshape(-1).astype(complex))
        else:
            Mb = np.eye(int(s)) - Wb / safe[:, :, None]
            out.append(np.linalg.eigvals(Mb).reshape(-1))
    return np.concatenate(out)


def loop_matrices(gains: ControllerGains, lams: np.ndarray) -> np.ndarray:
    """``linear.loop_matrix(gains, lam)`` for every lam at once.

    The same element operations as ``loop_matrix`` (so the same numbers); real ``lams``
    give a float stack, complex ones a complex stack.

    Parameters
    ----------
    gains : the controller used by every vehicle.
    lams : (K,) float or complex array, plant gains (eigenvalues of the coupling matrix).

    Returns
    -------
    (K, nc + 2, nc + 2) array of ``lams``' dtype, the loop state matrices over [p, p', xc].
    """
    lams = np.asarray(lams)
    Ac, Bc, Cc, Dc = controller_state_space(gains)
    nc = Ac.shape[0]
    n1 = nc + 2
    k = lams.shape[0]
    M = np.zeros((k, n1, n1), dtype=lams.dtype)
    U = np.zeros((k, n1), dtype=lams.dtype)
    U[:, 0] = Dc[0, 0] * lams
    U[:, 1] = Dc[0, 1] * lams
    U[:, 2:] = Cc[0]
    M[:, 0, 1] = 1.0
    M[:, 1, :] = U
    M[:, 2:, 2:] = Ac
    M[:, 2:, 0] += Bc[None, :, 0] * lams[:, None]
    M[:, 2:, 1] += Bc[None, :, 1] * lams[:, None]
    M[:, 2:, :] += Bc[None, :, 2, None] * U[:, None, :]
    return M


#: The slowest loop eigenvalue of a batch of distinct lam, per (gains, lam values): at most
#: this many entries (then emptied); an entry is a few hundred bytes.
LOOP_CACHE_SIZE = 4096
_LOOP_CACHE: dict[tuple, Any] = {}


def _gains_key(g: ControllerGains) -> tuple:
    """What ``loop_matrices`` depends on in ``g`` (its matrices are read-only)."""
    return (g.Ak.tobytes(), g.Bk.tobytes(), g.Ck.tobytes(), g.Dk.tobytes(), g.Ak.shape,
            g.k1, g.k2, g.k3, g.kp, g.ki)


def slowest_eigenvalue(c: Coupling, gains: ControllerGains, *,
                       external_edges: Iterable[tuple[int, float]] = (),
                       _graph: _Graph | None = None) -> complex:
    """Eigenvalue with the largest real part of the coupled loop [1/s] (modal method).

    The loop's spectrum is the union over the eigenvalues lam of M (``coupling_eigenvalues``,
    block-triangular) of the single-vehicle loop with plant gain lam; the distinct lam
    (rounded to 12 digits, one of each conjugate pair) are solved in two batched calls
    (real, complex), each remembered for its gains and lam values (``_LOOP_CACHE``: a
    leader-follower tree's lam are all exactly 1, so its certificates repeat one answer).
    Cost: O(N + edges) plus the cycles' blocks, so a leader-follower tree of any size costs
    one (nc + 2)^2 eigenproblem; one big strongly connected graph still costs its dense
    N x N eigenproblem.

    Parameters
    ----------
    c : coupling (topology, weights, reference vehicle).
    gains : the controller used by every vehicle.
    external_edges : (vehicle row, weight > 0) pairs, reaction edges to external
        non-reaction nodes (UOs); each adds its weight to its row's denominator (default none).
    _graph : private: the reaction graph of ``c``, possibly with Level 2's modified entries
        (default None: built from ``c.W``).

    Returns
    -------
    complex [1/s], the slowest eigenvalue with imaginary part >= 0 (-inf for no vehicles).
    """
    lams = coupling_eigenvalues(c, external_edges, _graph=_graph)
    if c.n == 0:
        return complex(-np.inf)
    # conjugate pairs give conjugate spectra: keep one of each
    lams = np.unique(np.round(lams.real, 12) + 1j * np.round(np.abs(lams.imag), 12))
    best = None
    gkey = _gains_key(gains)
    for part in (lams[lams.imag == 0].real, lams[lams.imag != 0]):
        if part.size == 0:
            continue
        key = (gkey, part.dtype.char, part.tobytes())
        cand = _LOOP_CACHE.get(key)
        if cand is None:
            ev = np.linalg.eigvals(loop_matrices(gains, part))        # (K, nc + 2)
            k = np.argmax(ev.real.max(axis=1))
            cand = ev[k][np.argmax(ev[k].real)]
            if len(_LOOP_CACHE) >= LOOP_CACHE_SIZE:
                _LOOP_CACHE.clear()
            _LOOP_CACHE[key] = cand
        if best is None or cand.real > best.real:
            best = cand
    assert best is not None                  # c.n > 0: some eigenvalue
    best = complex(best)
    return complex(best.real, abs(best.imag))


def topology_text(c: Coupling, external_edges: Iterable[tuple[int, float]] = (), *,
                  _graph: _Graph | None = None) -> str:
    """Human-readable topology: "1<->2, 2<->3, 1<->3; RV 2" (+ "; UO->3" per external edge).

    Edges are printed in row order of their source, a two-way pair once; "(no edges)" when
    there are none.

    Parameters
    ----------
    c : coupling (topology, weights, reference vehicle).
    external_edges : (vehicle row, weight) pairs, one "; UO->id" each (default none).
    _graph : private: the reaction graph of ``c``, possibly with Level 2's modified entries
        (default None: built from ``c.W``).

    Returns
    -------
    str, the topology text.
    """
    n = c.n
    ids = c.ids
    g = _Graph.of(c) if _graph is None else _graph
    dst, src = g.a, g.b                     # dst reacts to src: the edge src->dst
    both = g.has(src, dst)                  # src reacts to dst too: printed once, min<->max
    keep = ~both | (src < dst)
    src, dst, both = src[keep], dst[keep], both[keep]
    order = np.argsort(src * max(n, 1) + dst, kind="stable")
    parts = [f"{ids[a]}<->{ids[b]}" if m else f"{ids[a]}->{ids[b]}"
             for a, b, m in zip(src[order].tolist(), dst[order].tolist(),
                                both[order].tolist())]
    text = ", ".join(parts) if parts else "(no edges)"
    text += f"; RV {ids[c.rv]}" if n else ""
    return text + "".join(f"; UO->{ids[int(idx)]}" for idx, _w in external_edges)


def certify(c: Coupling, gains: ControllerGains, name: str = "",
            external_edges: Iterable[tuple[int, float]] = ()) -> Certificate:
    """Certificate (slowest eigenvalue, verdict) for one topology and controller.

    Parameters
    ----------
    c : coupling (topology, weights, reference vehicle).
    gains : the controller used by every vehicle.
    name : str, the row's formation representation (default "").
    external_edges : (vehicle row, weight > 0) pairs, reaction edges to external
        non-reaction nodes (UOs); each adds its weight to its row's denominator (default none).

    Returns
    -------
    Certificate.
    """
    ext = tuple((int(i), float(w)) for i, w in external_edges)
    g = _Graph.of(c)
    lam = slowest_eigenvalue(c, gains, external_edges=ext, _graph=g)
    return Certificate(name=name, topology=topology_text(c, ext, _graph=g), slowest=lam,
                       stable=bool(lam.real < -STABLE_TOL))


def certify_augmented(c: Coupling, gains: ControllerGains, *,
                      internal: Iterable[tuple[int, int, float, bool]] = (),
                      external_edges: Iterable[tuple[int, float]] = (),
                      name: str = "") -> Certificate:
    """``certify`` of c augmented by Level 2 reactions, without building the augmented W.

    The result equals ``certify(replace(c, W=W_augmented), gains, name, external_edges)``:
    the same rows, sums and blocks are used; only the O(N^2) copies and scans are skipped
    (the reaction pairs of c itself are cached while c is reused).

    Parameters
    ----------
    c : the coupling before the reactions.
    gains : the controller used by every vehicle.
    internal : (i, j, w, added) per intra-group reaction (rows i, j), applied in order as
        W[i, j] = W[i, j] + w (added: a new edge) or W[i, j] = w (replacing i's formation
        term for j) (default none).
    external_edges : (i, w) UO reactions: row i, weight w > 0 (default none).
    name : str, the row's formation representation (default "").

    Returns
    -------
    Certificate.

    Raises
    ------
    ValueError : an internal reaction with i == j or a row outside 0..N-1, or leaving a
        weight < 0; a bad external edge.
    """
    mods: dict = {}
    Wc = np.asarray(c.W)
    for i, j, w, added in internal:
        i, j = int(i), int(j)
        if i == j or not 0 <= i < c.n or not 0 <= j < c.n:
            raise ValueError(f"internal reaction ({i}, {j}) is not an edge of {c.n} vehicles")
        cur = mods.get((i, j), Wc[i, j])
        mods[(i, j)] = (cur + w) if added else w
        if not mods[(i, j)] >= 0:
            raise ValueError(f"internal reaction weight must be >= 0, got {w}")
    ext = tuple((int(i), float(w)) for i, w in external_edges)
    g = _Graph.of(c, mods)
    lam = slowest_eigenvalue(c, gains, external_edges=ext, _graph=g)
    return Certificate(name=name, topology=topology_text(c, ext, _graph=g), slowest=lam,
                       stable=bool(lam.real < -STABLE_TOL))


#: ``stabilise_reactions`` calls ``certify.augmented`` when its certify callable has one
certify.augmented = certify_augmented  # type: ignore[attr-defined]


def mission_coupling(mission: Any) -> Coupling:
    """Coupling of the mission's reference formation (all edges weight 1, RV weight 1).

    Parameters
    ----------
    mission : formats.mission.Mission (or an object with ``ids`` and ``formation.edges``,
        ``formation.reference_vehicle``: an id or "auto").

    Returns
    -------
    Coupling.
    """
    return Coupling.from_topology(tuple(mission.ids), tuple(mission.formation.edges),
                                  resolve_reference_vehicle(mission))


def certificate_table(mission: Any, schedule: Any = None,
                      gains: ControllerGains | None = None, *,
                      control_hz: float = 60.0) -> list[Certificate]:
    """Certificates for every representation of the schedule and Level 2's augmentations.

    Rows: one per schedule segment (name "formation [s0-s1 m]"; the reference formation
    alone when ``schedule`` is None) — offsets do not change the linear loop, only the
    topology does; then, for the reference topology, each vehicle gaining one reaction edge
    to an external non-reaction node (Algorithm 2, "+ UO->i"), and each missing intra-group
    edge j->i that Algorithm 1 can add ("+ T(j->i)"). Every row also carries the delay
    margin and the disturbance gain of its sampled loop at ``control_hz``
    (executor/control/robustness.py); the delay margin is that of the estimates the
    mission's radio makes (its broadcast rate and propagation horizon, or the defaults of
    formats.environment.Comms).

    Parameters
    ----------
    mission : formats.mission.Mission, its vehicles, reference formation and controller.
    schedule : formats.schedule.Schedule or None (default): its segments name the rows.
    gains : ControllerGains or None (default: ``gains_for(mission)``).
    control_hz : float [Hz], the control rate of the sampled loop (default 60.0, the
        runtime's ``RuntimeConfig.control_hz``).

    Returns
    -------
    list of Certificate, in the order above, with ``delay`` and ``dist_gain`` set.
    """
    from executor.control.robustness import delay_margin, disturbance_gain

    if gains is None:
        from executor.control.controller import gains_for

        gains = gains_for(mission)
    dt = 1.0 / float(control_hz)
    # the delay acts on the estimates the runtime's radio makes (executor/level2/channel.py):
    # the mission's broadcast rate and propagation horizon, or the defaults of formats.environment
    from formats.environment import Comms

    radio = getattr(mission, "comms", None) or Comms()
    every = 1 if radio.rate_hz is None else max(1, int(round(float(control_hz) / radio.rate_hz)))
    horizon = float(radio.horizon_s)

    def robust(cert: Certificate, cc: Coupling, ext: tuple = ()) -> Certificate:
        return replace(cert, delay=delay_margin(cc, gains, dt, every, external_edges=ext,
                                                horizon_s=horizon),
                       dist_gain=disturbance_gain(cc, gains, dt, external_edges=ext))

    c = mission_coupling(mission)
    rows: list[Certificate] = []
    base = robust(certify(c, gains, name="reference"), c)
    if schedule is None or not getattr(schedule, "segments", ()):
        rows.append(base)
    else:
        for seg in schedule.segments:
            name = f"{seg.formation} [{seg.s_start:.1f}-{seg.s_end:.1f} m]"
            rows.append(replace(base, name=name))
    for i, vid in enumerate(c.ids):
        ext = ((i, 1.0),)
        rows.append(robust(certify(c, gains, name=f"reference + UO->{vid}",
                                   external_edges=ext), c, ext))
    for i, vi in enumerate(c.ids):
        for j, vj in enumerate(c.ids):
            if i != j and c.W[i, j] == 0:
                W = np.array(c.W)
                W[i, j] = 1.0
                aug = Coupling(c.ids, W, c.w_ref, c.rv)
                rows.append(robust(certify(aug, gains, name=f"reference + T({vj}->{vi})"), aug))
    return rows
