"""What the fleet senses at each control step: every body in the world (the vehicles in
it, then the UOs present), positions with the sensor noise, and, for a policy that uses
them, velocities (broadcast by the members, estimated by the alpha-beta filter for the
others).

The layout of the sensed objects is cached while the world's composition stays the same;
the step itself senses inside the compiled Level 2 step (executor/level2/step.py), except
on a step whose objects changed, which :meth:`Sensing.prepare` senses in Python.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from executor.level2.estimation import AlphaBetaEstimator

__all__ = ["Layout", "Sensing"]

_NO_ROWS = np.zeros((0, 2))
_NO_FILTER = (np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64))


class Layout(NamedTuple):
    """The sensed objects of one composition of the world (M rows: the vehicles in the
    world, then the UOs present).

    vrow, urow : (V,), (U,) int64, their rows in the vehicle and UO arrays. ids : (M,) int
    object ids. is_vehicle : (M,) bool. vehicle : (M,) intp, vehicle row or -1. radius :
    (M,) [m]. coupled : (M,) intp, the controlled member it is, or -1. comms : (M,) bool,
    its velocity comes over the formation's links. sensed : (S,) int64, the rows the
    alpha-beta filter tracks. sensed_ids, id_list : their ids and all ids as lists.
    records : (M,) ``step.OBJECT`` rows.
    """

    vrow: np.ndarray
    urow: np.ndarray
    ids: np.ndarray
    is_vehicle: np.ndarray
    vehicle: np.ndarray
    radius: np.ndarray
    coupled: np.ndarray
    comms: np.ndarray
    sensed: np.ndarray
    sensed_ids: list
    id_list: list
    records: np.ndarray


class Sensing:
    """The fleet's sensing.

    Parameters
    ----------
    ids, radius : the vehicles' ids and radii [m]. uo_ids, uo_radius : the mission's UOs'.
    noise : float [m], the sensor noise's standard deviation (one draw per object per step).
    rng : the noise generator. estimator : the alpha-beta filter of the tracked objects.
    uses_velocities : the policy reads velocities.
    """

    def __init__(self, ids: Sequence[int], radius: np.ndarray, uo_ids: Sequence[int],
                 uo_radius: np.ndarray, noise: float, rng: np.random.Generator,
                 estimator: AlphaBetaEstimator, uses_velocities: bool) -> None:
        self.ids, self.radius = tuple(ids), radius
        self.uo_ids, self.uo_radius = tuple(uo_ids), uo_radius
        self.noise, self.rng, self.estimator = float(noise), rng, estimator
        self.uses_velocities = bool(uses_velocities)
        self._key: tuple | None = None
        self._layout: Layout | None = None
        self._arrays: tuple = (None,) * 5   # what the layout was last looked up for

    def layout(self, inworld: np.ndarray, upres: np.ndarray, members: np.ndarray,
               controlled: np.ndarray, st: Any) -> Layout:
        """The layout of this composition of the world, cached (the same arrays as the last
        call, the UOs present compared by value).

        Parameters
        ----------
        inworld : (N,) bool. upres : (U,) bool, the UOs present. members, controlled : (N,)
            bool. st : the step's FaultStatus (``broken``).

        Returns
        -------
        Layout.
        """
        ub = upres.tobytes()
        last = self._arrays
        if (inworld is last[0] and members is last[1] and controlled is last[2]
                and st is last[3] and ub == last[4] and self._layout is not None):
            return self._layout
        key = (inworld.tobytes(), ub, members.tobytes(), controlled.tobytes(),
               st.broken.tobytes())
        self._arrays = (inworld if not inworld.flags.writeable else None,
                        members if not members.flags.writeable else None,
                        controlled if not controlled.flags.writeable else None, st, ub)
        if key != self._key or self._layout is None:
            self._key, self._layout = key, self._build(inworld, upres, members, controlled, st)
        return self._layout

    def _build(self, inworld, upres, members, controlled, st) -> Layout:
        from executor.level2.step import object_records

        vrow = np.flatnonzero(inworld)
        urow = np.flatnonzero(upres)
        oids = np.array([self.ids[k] for k in vrow] + [self.uo_ids[k] for k in urow], int)
        isveh = np.r_[np.ones(len(vrow), bool), np.zeros(len(urow), bool)]
        ov = np.r_[vrow, -np.ones(len(urow), int)].astype(np.intp)
        orad = np.r_[self.radius[vrow], self.uo_radius[urow]] if len(upres) else self.radius[vrow]
        coupled = np.where((ov >= 0) & controlled[np.maximum(ov, 0)], ov, -1).astype(np.intp)
        # members broadcast their state (the formation's links); everything else — UOs,
        # broken-down and discarded vehicles — is tracked from sensed positions
        comms = np.r_[members[vrow] & ~st.broken[vrow], np.zeros(len(urow), bool)]
        sensed = np.flatnonzero(~comms)
        return Layout(vrow.astype(np.int64), urow.astype(np.int64), oids, isveh, ov, orad,
                      coupled, comms, sensed.astype(np.int64), oids[sensed].tolist(),
                      oids.tolist(), object_records(oids, ov, orad, coupled, comms))

    def prepare(self, t: float, p: np.ndarray, v: np.ndarray, uo_p: np.ndarray, lay: Layout,
                p_obj: np.ndarray, v_est: np.ndarray) -> tuple[bool, tuple, np.ndarray]:
        """The step's sensing arguments of ``step.level2_step``.

        Parameters
        ----------
        t : float [s]. p, v : (N, 2) float [m], [m/s], true vehicle states. uo_p : (U, 2)
            true UO positions [m]. lay : this step's Layout. p_obj, v_est : (M, 2) buffers
            the sensed positions and velocities are written to when Python senses.

        Returns
        -------
        (do_sense, sense, draws): whether the compiled step senses (False: the objects
        changed and Python sensed them into the buffers, the filter re-indexing them), its
        ``sense`` tuple (rows and the filter's state) and the noise draws (M, 2) or (0, 2).
        """
        est = (_NO_FILTER if not self.uses_velocities or not len(lay.sensed)
               else self.estimator.state_for(lay.sensed_ids))
        mo = len(lay.ids)
        if est is not None:
            draws = (self.rng.normal(0.0, self.noise, (mo, 2)) if self.noise > 0 and mo
                     else _NO_ROWS)
            return True, (lay.vrow, lay.urow, lay.sensed, *est), draws
        po = np.concatenate([p[lay.vrow], uo_p[lay.urow]]) if len(lay.urow) else p[lay.vrow]
        if self.noise > 0 and len(po):
            po = po + self.rng.normal(0.0, self.noise, po.shape)
        ve = np.zeros_like(po)
        ve[lay.comms] = v[lay.vehicle[lay.comms]]
        _, ve[lay.sensed] = self.estimator.update(t, lay.sensed_ids, po[lay.sensed])
        p_obj[:], v_est[:] = po, ve
        return False, (lay.vrow, lay.urow, lay.sensed, *_NO_FILTER), _NO_ROWS
