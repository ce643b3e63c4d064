"""``avoidance: paper``: Algorithms 1 and 2 exactly as the paper states them, for the whole
fleet each control step.

Where to read what:

* **The algorithms, line by line:** executor/level2/algorithms.py (``algorithm1`` for a
  formation member, ``algorithm2`` for a UO, ``react_local`` for one vehicle's step), over
  the paper's local formation representations.
* **What this policy runs:** ``kernels.paper_reactions`` (executor/level2/kernels.py), the
  same lines for every vehicle at once, annotated with their line numbers, called through
  ``fleet_reactions(mode="paper")`` (executor/level2/reactions.py), which also marks the
  reactions whose edge T_{j->i} is new (lines 7-8 / 12-14).
* **That the two agree:** tests/level2/test_paper_policy.py runs both on 200 random scenes
  and requires the same intruders, the same desired positions (1e-9 m) and the same added
  edges. tests/level2/test_tables.py reproduces the paper's Tables I-IV with algorithms.py.

Vehicle i holds every object within its alert radius at the point where the ray from i
through the object crosses i's alert circle (p_cross); an existing reaction edge only moves
the object's desired position (Table I), otherwise T_{j->i} is added (Table II). No
velocity is estimated and no command is overridden.
"""

from __future__ import annotations

import numpy as np

from executor.level2.policy import FleetView, PolicyContext, PolicyOutput, SensedObjects, register_policy
from executor.level2.reactions import DEFAULT_PREDICTIVE, PredictiveParams, Reactions, fleet_reactions


class PaperPolicy:
    """Algorithms 1/2 of the paper (``avoidance: paper``)."""

    name = "paper"
    uses_velocities = False
    mixes_feed_forward = False
    filters = False

    def __init__(self, ctx: PolicyContext, params: PredictiveParams = DEFAULT_PREDICTIVE) -> None:
        self.ctx = ctx
        self.params = params

    def react(self, fleet: FleetView, objects: SensedObjects) -> PolicyOutput:
        c = self.ctx
        if not len(objects.ids) or not fleet.controlled.any():
            return PolicyOutput(Reactions.empty(2))
        r = fleet_reactions(fleet.p, c.alert_radius, objects.p, objects.is_vehicle, fleet.W,
                            mode="paper", object_vehicle_index=objects.vehicle,
                            params=self.params, active=fleet.controlled,
                            v_vehicles=fleet.v, sensing_range=c.sensing_range)
        return PolicyOutput(r)

    def filter(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray | None:
        return None


register_policy("paper", PaperPolicy)
