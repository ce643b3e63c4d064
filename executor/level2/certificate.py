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
