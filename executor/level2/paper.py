"""``avoidance: paper``: Algorithms 1 and 2 exactly as the paper states them, for the whole
fleet each control step.

Where to read what:

* **The algorithms, line by line:** executor/level2/algorithms.py (``algorithm1`` for a
  formation member, ``algorithm2`` for a UO, ``react_local`` for one vehicle's step), over
  the paper's local formation representations.
* **What this policy runs:** ``step.paper_rule`` (executor/level2/step.py), the same lines
  for every vehicle at once inside the compiled Level 2 step, over
  ``kernels.paper_reactions`` (annotated with their line numbers); it also marks the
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
from executor.level2.reactions import DEFAULT_PREDICTIVE, PredictiveParams, Reactions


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
        """The reactions ``step.paper_rule`` gives (the Level 2 stage runs the same rule
        inside its compiled step).

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses at this step.

        Returns
        -------
        PolicyOutput with the paper's reactions (weight ``params.w_paper``).
        """
        from executor.level2 import step

        c = self.ctx
        cfg = step.new_config(step.MODE_PAPER, uses_velocities=False,
                              w_paper=self.params.w_paper)
        veh = step.vehicle_records(c.alert_radius, c.danger_radius, c.max_accel,
                                   c.sensing_range)
        obj = step.object_records(objects.ids, objects.vehicle, objects.radius,
                                  objects.coupled, np.zeros(len(objects.ids), bool))
        cols = step.paper_rule(np.ascontiguousarray(fleet.p, float),
                               np.ascontiguousarray(objects.p, float),
                               np.ascontiguousarray(fleet.controlled, bool),
                               np.ascontiguousarray(fleet.W, float), veh, cfg[0], obj, True)
        if not len(cols[0]):
            return PolicyOutput(Reactions.empty(2))
        i, j, target, disp, w, added, tv, dist, inside, t_ca, miss = cols
        return PolicyOutput(Reactions(i.astype(np.intp), j.astype(np.intp), target, disp, w,
                                      added, tv, dist, inside, t_ca, miss))

    def filter(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray | None:
        """Commands unchanged (the paper's rule overrides no command).

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses at this step.
        u : (N, 2) float array [m/s^2], the controller's commands.

        Returns
        -------
        None (keep ``u``).
        """
        return None


register_policy("paper", PaperPolicy)
