"""``avoidance: paper``: Algorithms 1 and 2 exactly as the paper states them, for the whole
fleet each control step (executor/level2/reactions.py ``fleet_reactions``, paper mode).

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
