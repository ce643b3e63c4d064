"""Reaction events: alert_enter / alert_exit and topology_add / topology_remove from the
step-to-step changes of the fleet's reactions.

The set differences run on int64 pair keys in one compiled call
(executor/level2/kernels.py ``reaction_key_changes``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from executor.level2.reactions import Reactions


class ReactionTracker:
    """Turns step-to-step changes of ``Reactions`` into events (events.jsonl records).

    alert_enter / alert_exit: object j enters / leaves vehicle i's alert area
    (``{"t", "type", "vehicle", "object"}``). topology_add / topology_remove: a new reaction
    edge T_{j->i} appears / ends (``{"t", "type", "edge": "j->i", "vehicle", "object"}``,
    plus ``"predicted": true`` when the edge was added before j entered the alert area).
    Reactions through an existing formation edge change geometry only (paper Table I) and
    emit no topology event.

    The pairs are kept as sorted int64 keys i * M + j of the step's row indices; while
    the id lists stay the same, the set differences are taken on the keys (compiled:
    kernels._reaction_key_changes) and only the pairs that changed are turned into
    ids; when the lists change, the sets of (vehicle id, object id) are compared.
    """

    def __init__(self) -> None:
        self._ids: list[Any] | None = None
        self._oids: list[Any] | None = None
        self._in_keys = np.zeros(0, np.int64)
        self._ed_keys = np.zeros(0, np.int64)

    def _pairs(self, keys: np.ndarray) -> set[tuple[Any, Any]]:
        ids, oids = self._ids or [], self._oids or []
        m = max(len(oids), 1)
        return {(ids[k // m], oids[k % m]) for k in keys.tolist()}

    def update(self, t: float, reactions: Reactions, ids: Sequence[Any],
               object_ids: Sequence[Any] | None = None) -> list[dict]:
        """Events for this step.

        Parameters
        ----------
        t : float [s], simulation time, written into the events.
        reactions : Reactions of this step (rows i, j; ``inside``, ``added``).
        ids : N vehicle ids (row i of the vehicle arrays).
        object_ids : M object ids (row j of the object arrays), default ``ids`` (objects =
            vehicles, then nothing).

        Returns
        -------
        list of event dicts: alert_enter, then topology_add, topology_remove, alert_exit
        (each kind sorted by the repr of (vehicle id, object id)); empty when nothing changed.
        """
        if not len(reactions.i) and not self._in_keys.size and not self._ed_keys.size:
            return []                   # nothing reacted before or now: nothing changed
        ids_l = list(ids)
        oids_l = ids_l if object_ids is None else list(object_ids)
        m = max(len(oids_l), 1)
        key = reactions.i.astype(np.int64) * m + reactions.j
        inside = np.ascontiguousarray(reactions.inside, dtype=bool)
        added = np.ascontiguousarray(reactions.added, dtype=bool)
        if (self._ids is None and not self._in_keys.size and not self._ed_keys.size) or (
                ids_l == self._ids and oids_l == self._oids):
            from executor.level2 import kernels as avoid_kernels

            packed, counts = avoid_kernels._reaction_key_changes(key, inside, added,
                                                                self._in_keys, self._ed_keys)
            c = counts.tolist()
            if c[2] == c[3] == c[4] == c[5] == 0:
                return []                               # nothing changed: keep the state
            o = [0]
            for x in c:
                o.append(o[-1] + x)
            in_keys, ed_keys, enter_k, leave_k, add_k, remove_k, pred_k = (
                packed[o[q]:o[q + 1]] for q in range(7))
            self._ids, self._oids = ids_l, oids_l
            self._in_keys, self._ed_keys = in_keys, ed_keys

            def pairs(ks: np.ndarray) -> list[tuple[Any, Any]]:
                return [(ids_l[q // m], oids_l[q % m]) for q in ks.tolist()]

            enter, add, remove, leave = pairs(enter_k), pairs(add_k), pairs(remove_k), pairs(
                leave_k)
            predicted = set(pairs(pred_k))
        else:
            old_in, old_ed = self._pairs(self._in_keys), self._pairs(self._ed_keys)
            in_keys, ed_keys = np.unique(key[inside]), np.unique(key[added])
            self._ids, self._oids = ids_l, oids_l
            inside_p, edges = self._pairs(in_keys), self._pairs(ed_keys)
            enter, add = list(inside_p - old_in), list(edges - old_ed)
            remove, leave = list(old_ed - edges), list(old_in - inside_p)
            predicted = {p for p in add if p not in inside_p}
            self._in_keys, self._ed_keys = in_keys, ed_keys
        tt = float(t)
        ev: list[dict] = []
        for v, o in sorted(enter, key=repr):
            ev.append({"t": tt, "type": "alert_enter", "vehicle": v, "object": o})
        for v, o in sorted(add, key=repr):
            e = {"t": tt, "type": "topology_add", "edge": f"{o}->{v}", "vehicle": v, "object": o}
            if (v, o) in predicted:
                e["predicted"] = True
            ev.append(e)
        for v, o in sorted(remove, key=repr):
            ev.append({"t": tt, "type": "topology_remove", "edge": f"{o}->{v}", "vehicle": v,
                       "object": o})
        for v, o in sorted(leave, key=repr):
            ev.append({"t": tt, "type": "alert_exit", "vehicle": v, "object": o})
        return ev

    def keys_for(self, ids: list[Any], object_ids: list[Any]
                 ) -> tuple[np.ndarray, np.ndarray] | None:
        """The last step's pairs as the compiled step compares them, if keyed for these rows.

        Parameters
        ----------
        ids : list of the N vehicle ids of this step (row i).
        object_ids : list of the M object ids of this step (row j).

        Returns
        -------
        (alert-area keys, edge keys) : sorted int64 arrays of keys i * M + j, when nothing
        reacted at the last step or its id lists equal these; otherwise None (the keys
        belong to other rows, and only :meth:`update` can compare them).
        """
        if not self._in_keys.size and not self._ed_keys.size:
            return self._in_keys, self._ed_keys
        if self._oids == object_ids and self._ids == ids:
            return self._in_keys, self._ed_keys
        return None

    def active_edges(self) -> frozenset:
        """Pairs whose reaction edge currently exists.

        Returns
        -------
        frozenset of (vehicle id, object id).
        """
        return frozenset(self._pairs(self._ed_keys))
