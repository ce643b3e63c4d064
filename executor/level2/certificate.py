"""The augmented-formation certificate: Level 2 reactions checked as a change of the
formation's coupling, with the documented fallbacks to a stable augmentation.

Pure functions over Reactions and a Coupling; the certificate itself is
executor/control/stability.py's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from executor.level2.reactions import Reactions


def stabilise_reactions(reactions: Reactions, certify: Callable[..., Any], coupling: Any,
                        gains: Any, *, object_vehicle_index: np.ndarray | None = None,
                        t: float = 0.0, ids: Sequence[Any] | None = None,
                        factors: Sequence[float] = (0.5, 0.25, 0.1)
                        ) -> tuple[Reactions, list[dict]]:
    """Check the augmented topology and fall back to a stable one.

    The augmented coupling gets, per reaction k: an internal edge W[i, jv] (+)= w[k] when
    the intruder is vehicle jv (replacing the formation weight where ``added`` is False), or
    an external edge (i, w[k]) when it is a UO (exogenous non-reaction node).

    Fallback order (first stable wins, each logged as an ``augmented_stability`` event):
    1. as requested; 2. weights of intra-group reactions scaled by each of ``factors``;
    3. mutual intra-group reactions (i reacts to j and j to i) kept only on the side with
    the larger weight (ties: lower index keeps it), UO reactions kept; 4. UO reactions only.
    If none is certified stable, option 4 is returned with ``"stable": false`` in the event
    (the caller must keep the safety counters running: safety over formation quality).

    Parameters
    ----------
    reactions : Reactions requested for this step (rows i: vehicle, j: object, weights w).
    certify : ``executor.control.stability.certify(coupling, gains, external_edges=[(i, w)])``
        or any callable with that signature returning an object with ``.stable`` (and
        ``.slowest``). When the callable has an ``augmented`` attribute (``stability.certify``
        does: ``certify_augmented(coupling, gains, internal=[(i, jv, w, added)],
        external_edges)``), that is called instead with the same reactions, without copying
        W per check.
    coupling : executor/control/coupling.py ``Coupling``, the formation's coupling (W).
    gains : ControllerGains of the formation controller.
    object_vehicle_index : (M,) int array, the vehicle row of each object row, -1 for a UO;
        default None: every object is a UO (objects beyond its length too).
    t : float [s], time written into the events (default 0.0).
    ids : vehicle ids by row, for the events' ``vehicles`` field (omitted when None).
    factors : the weight scales of step 2, in their order (default (0.5, 0.25, 0.1)).

    Returns
    -------
    (reactions to apply, list of events; empty when the request was stable).
    """
    if len(reactions) == 0:
        return reactions, []
    m_obj = int(reactions.j.max()) + 1
    ov = (np.full(m_obj, -1) if object_vehicle_index is None
          else np.asarray(object_vehicle_index))
    jv = np.where(reactions.j < ov.shape[0], ov[np.minimum(reactions.j, ov.shape[0] - 1)], -1)
    intra = jv >= 0

    def check(r: Reactions, jvr: np.ndarray) -> Any:
        return _certify(certify, coupling, gains, r, jvr)

    def event(action: str, cert: Any, r: Reactions) -> dict:
        return _event(t, ids, action, cert, r)

    cert = check(reactions, jv)
    if cert.stable:
        return reactions, []
    events = [event("requested_unstable", cert, reactions)]
    for f in factors:
        w = np.where(intra, reactions.w * f, reactions.w)
        r = replace(reactions, w=w)
        c = check(r, jv)
        if c.stable:
            events.append(event(f"scale_intra_weights_{f:g}", c, r))
            return r, events
    keep = np.ones(len(reactions), bool)
    pair_w = {(int(a), int(b)): (float(w), k) for k, (a, b, w) in
              enumerate(zip(reactions.i, jv, reactions.w)) if b >= 0}
    for (a, b), (w_ab, k) in pair_w.items():
        if (b, a) in pair_w:
            w_ba = pair_w[(b, a)][0]
            if w_ab < w_ba or (w_ab == w_ba and a > b):
                keep[k] = False
    r = reactions.select(keep)
    c = check(r, jv[keep])
    if c.stable:
        events.append(event("break_mutual_reactions", c, r))
        return r, events
    r = reactions.select(~intra)
    c = check(r, jv[~intra])
    events.append(event("uo_reactions_only", c, r))
    return r, events


def _certify(certify: Callable[..., Any], coupling: Any, gains: Any, r: Reactions,
             jvr: np.ndarray) -> Any:
    """The certificate of ``coupling`` augmented by the reactions ``r`` (internal edges to
    vehicle rows ``jvr`` >= 0, external nodes elsewhere)."""
    augmented = getattr(certify, "augmented", None)
    if augmented is not None:
        # the same certificate from the reactions as modifications of ``coupling``
        # (stability.certify_augmented: no O(N^2) copy of W per check)
        m = jvr >= 0
        internal = zip(r.i[m].tolist(), jvr[m].tolist(), r.w[m].tolist(), r.added[m].tolist())
        ext = list(zip(r.i[~m].tolist(), r.w[~m].tolist()))
        return augmented(coupling, gains, internal=internal, external_edges=ext)
    W = np.array(coupling.W, dtype=float, copy=True)
    ext = []
    for k in range(len(r)):
        a = int(r.i[k])
        if jvr[k] >= 0:
            b = int(jvr[k])
            W[a, b] = (W[a, b] + r.w[k]) if r.added[k] else r.w[k]
        else:
            ext.append((a, float(r.w[k])))
    return certify(replace(coupling, W=W), gains, external_edges=ext)


def _event(t: float, ids: Sequence[Any] | None, action: str, cert: Any, r: Reactions) -> dict:
    """An ``augmented_stability`` event for a decision."""
    e = {"t": float(t), "type": "augmented_stability", "action": action,
         "stable": bool(cert.stable), "reactions": int(len(r))}
    sl = getattr(cert, "slowest", None)
    if sl is not None:
        e["slowest_real"] = float(np.real(sl))
    if ids is not None:
        e["vehicles"] = sorted({ids[int(a)] for a in r.i.tolist()}, key=repr)
    return e


#: Pair keys of the certificate cache: vehicle row * PAIR_ID_SPAN + object id.
#: The augmented-topology certificate is recomputed when the reacting pairs change or a
#: reaction weight moves to another 1/WEIGHT_BINS_PER_OCTAVE-octave bin (cache key).
WEIGHT_BINS_PER_OCTAVE = 2
#: The augmented certificate is recomputed at most this often [s]; in between, new reaction
#: pairs apply as requested. Chosen when one certificate was a dense N x N eigenproblem
#: (~100 ms at N = 500); by strongly connected components it now costs ~1 ms at N = 800
#: for trees with local cycles (docs/performance.md), so this limit could be lowered (not
#: re-validated).
CERT_MIN_INTERVAL_S = 0.25

_NO_KEY = np.zeros(0, np.int64)
_NO_FAC = np.zeros(0)


class CertificateCache:
    """The augmented-formation certificate of the applied reactions, cached: a certificate
    is computed when the reacting pairs (or their weights' bins) change, at most every
    ``CERT_MIN_INTERVAL_S``; otherwise the last decision (a factor per pair) applies.

    Parameters
    ----------
    gains : the controller's gains (executor/control/linear.py), certified against.
    ids : the vehicle ids in row order (for the events).
    """

    def __init__(self, gains: Any, ids: Sequence[Any]) -> None:
        self.gains, self.ids = gains, ids
        self.key: np.ndarray | None = None   # the key of the last decision
        self.pairs = _NO_KEY                  # decided pairs (i * PAIR_ID_SPAN + id), sorted
        self.factors = _NO_FAC                # their weight factors
        self.action = "as_requested"          # the applied decision's fallback
        self.t = -np.inf                      # when the last certificate was computed

    def arguments(self, t: float) -> tuple:
        """(key, pairs, factors, due) for the compiled step (step.level2_step ``cert``).

        Parameters
        ----------
        t : float [s], the step's time.

        Returns
        -------
        The last key (empty: none), the decided pairs and factors, and whether a new
        certificate is due.
        """
        return (_NO_KEY if self.key is None else self.key, self.pairs, self.factors,
                t - self.t >= CERT_MIN_INTERVAL_S)

    def invalidate(self) -> None:
        """The coupling changed: the next reactions are certified afresh."""
        self.key = None

    def clear(self) -> None:
        """A step without reactions: nothing decided."""
        self.key, self.pairs, self.factors = _NO_KEY, _NO_KEY, _NO_FAC

    def stabilise(self, t: float, r: Reactions, coupling: Any, ov_ctrl: np.ndarray,
                  oids: np.ndarray, events: list[dict]) -> Reactions:
        """The reactions the augmented-formation certificate admits.

        Parameters
        ----------
        t : float [s]. r : the step's reactions. coupling : the topology's Coupling.
        ov_ctrl : (M,) int, the controlled member each object couples to, or -1.
        oids : (M,) int, the object ids. events : the step's events, appended to
            (``augmented_stability`` when the applied decision changes).

        Returns
        -------
        Reactions, scaled or reduced by the decision (pairs the last decision did not see
        apply as requested between certificates, and are decided at the next).
        """
        from executor.control.stability import certify
        from executor.level2 import kernels as k
        from executor.level2.reactions import PAIR_ID_SPAN

        if len(r) == 0:
            self.clear()
            return r
        prev = self.key
        key, same = k._cert_key(r.i, r.j, np.ascontiguousarray(oids, np.int64), r.added,
                               np.ascontiguousarray(r.w, float), WEIGHT_BINS_PER_OCTAVE,
                               PAIR_ID_SPAN, _NO_KEY if prev is None else prev, prev is not None)
        pair = key[:len(r)]                                      # sorted: r is sorted by (i, j)
        due = t - self.t >= CERT_MIN_INTERVAL_S or prev is None
        if not same and due:
            self.t = t
            out, ev = stabilise_reactions(r, certify, coupling, self.gains,
                                          object_vehicle_index=ov_ctrl, t=t, ids=self.ids)
            action = ev[-1]["action"] if ev else "as_requested"
            if action != self.action:
                # log changes of the applied decision only (not every re-certification)
                events.extend(ev if ev else [{"t": float(t), "type": "augmented_stability",
                                              "action": "as_requested", "stable": True,
                                              "reactions": int(len(r))}])
                self.action = action
            kept = out.i.astype(np.int64) * PAIR_ID_SPAN + oids[out.j].astype(np.int64)
            order = np.argsort(kept, kind="stable")
            w_in = r.w[np.searchsorted(pair, kept[order])]
            self.pairs = kept[order]
            self.factors = out.w[order] / np.maximum(w_in, 1e-300)
            self.key = key
            same = True
            if not ev:
                return r
        # the decided factor of each pair; pairs the last decision did not see are applied
        # as requested between certificates (safety first), dropped right after one
        fac, one = k._cert_factors(pair, self.pairs, self.factors, 0.0 if same else 1.0)
        if one:
            return r
        keep = fac > 0
        return replace(r, w=r.w * fac).select(keep)
