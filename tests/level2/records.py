"""Named records for calling the compiled Level 2 kernels directly in tests
(executor/level2/step.py ``VEHICLE`` and ``CONFIG``)."""

from __future__ import annotations

import numpy as np

from executor.level2 import step


def vehicles(alert, sensing=None, danger=None, max_accel=None, hold_gap=None) -> np.ndarray:
    """(N,) ``step.VEHICLE`` rows; unset figures are zero (hold_gap: the alert radius)."""
    alert = np.asarray(alert, float)
    z = np.zeros(len(alert))
    return step.vehicle_records(alert, z if danger is None else danger,
                                z if max_accel is None else max_accel,
                                z if sensing is None else sensing, hold_gap)


def config(**fields) -> np.void:
    """A ``step.CONFIG`` record of the predictive mode with ``fields`` set."""
    cfg = step.new_config(step.MODE_PREDICTIVE, uses_velocities=True)
    c = cfg[0]
    for name, value in fields.items():
        c[name] = value
    return c
