"""Velocity estimation of sensed objects: an alpha-beta filter per object (the vehicles know
UO positions only; the predictive policy needs velocities).

The update of every object is one compiled call (executor/level2/kernels.py
``alpha_beta_update``); this module keeps the state and maps object ids to rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


class AlphaBetaEstimator:
    """Per-object alpha-beta filter: sensed positions -> position and velocity estimates.

    The paper's vehicles know UO positions only; this turns successive (noisy) sensed
    positions into a velocity estimate for the predictive mode. The first sample gives
    v = 0, the second a finite difference, later ones the alpha-beta update.

    Parameters
    ----------
    alpha, beta : filter gains (0 < alpha <= 1, 0 < beta <= 2); defaults suit noise-free or
        lightly noisy sensing at 50-100 Hz (``for_noise`` picks gains from a noise level).
    """

    def __init__(self, alpha: float = 0.6, beta: float = 0.25) -> None:
        self.alpha = float(alpha)
        self.beta = float(beta)
        self._ids: list[Any] = []
        self._row: dict[Any, int] = {}
        self._x = np.zeros((0, 0))
        self._v = np.zeros((0, 0))
        self._t = np.zeros(0)
        self._n = np.zeros(0, dtype=np.int64)
        self._rows = np.zeros(0, dtype=np.int64)     # rows of an unchanged id list
        self._src: Any = None                          # the id sequence of the last update

    @classmethod
    def for_noise(cls, sensor_noise_m: float, dt: float) -> AlphaBetaEstimator:
        """Gains from Kalata's tracking index for noise std ``sensor_noise_m`` [m] at ``dt`` [s].

        The manoeuvre (process) std assumed is 1 m/s^2; with no noise it returns fast gains.

        Parameters
        ----------
        sensor_noise_m : float [m], the sensing noise std; <= 1e-9 counts as none (gains
            alpha 0.9, beta 0.8).
        dt : float [s], the sampling period.

        Returns
        -------
        AlphaBetaEstimator.
        """
        if sensor_noise_m <= 1e-9:
            return cls(0.9, 0.8)
        lam = 1.0 * dt * dt / sensor_noise_m
        r = (4 + lam - np.sqrt(8 * lam + lam * lam)) / 4
        alpha = 1 - r * r
        beta = 2 * (2 - alpha) - 4 * np.sqrt(1 - alpha)
        return cls(float(alpha), float(beta))

    def update(self, t: float, ids: Sequence[Any], positions: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Feed sensed positions at time t [s]; return the position and velocity estimates.

        A change of dimension D starts every object afresh; an object whose time has not
        advanced keeps its estimate.

        Parameters
        ----------
        t : float [s], the sampling time.
        ids : M object identifiers; objects not seen any more are forgotten, new ones start
            afresh.
        positions : (M, D) float array [m], the sensed positions, rows as ``ids``.

        Returns
        -------
        x : (M, D) float array [m], position estimates (copies), rows as ``ids``.
        v : (M, D) float array [m/s], velocity estimates (copies).
        """
        from executor.level2.kernels import alpha_beta_update

        pos = np.ascontiguousarray(positions, dtype=float)
        self._src = ids
        ids = list(ids)
        if ids == self._ids:
            rows = self._rows
        else:
            rows = np.array([self._row.get(o, -1) for o in ids], dtype=np.int64)
            self._ids = ids
            self._row = {o: k for k, o in enumerate(ids)}
            self._rows = np.arange(len(ids), dtype=np.int64)
        if self._x.shape[1:] != pos.shape[1:]:
            rows = np.full(len(ids), -1, np.int64)        # new dimension: start afresh
        self._x, self._v, self._t, self._n = alpha_beta_update(
            self._x, self._v, self._t, self._n, rows, pos, float(t), self.alpha, self.beta)
        return self._x.copy(), self._v.copy()

    def state_for(self, ids: Sequence[Any]) -> tuple[np.ndarray, ...] | None:
        """The filter's state, one row per object of ``ids`` in order, to be updated in
        place (executor/level2/kernels.py ``sense_step``).

        Parameters
        ----------
        ids : the id sequence; it must be the very sequence object of the last ``update``.

        Returns
        -------
        (x (M, 2) [m], v (M, 2) [m/s], tl (M,) [s] time of each object's last update,
        cnt (M,) int64 samples seen), the filter's own arrays (no copies), when ``ids`` is
        the last update's sequence object and its objects are 2-D; None otherwise.
        """
        if ids is not self._src or self._x.shape != (len(self._ids), 2):
            return None
        return self._x, self._v, self._t, self._n
