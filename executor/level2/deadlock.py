"""The starboard rule the ``orca`` and ``cbf`` baselines share against deadlocks.

Both filters change a vehicle's command only along the line of centres of an object on a
collision course with it: ORCA projects the relative velocity on the truncated velocity
obstacle's cut-off circle (braking), the barrier certificate's row n.u >= -b / d brakes along
n. Against an object that never turns (a UO head-on, a broken-down vehicle on the route) and
a formation controller that pulls the vehicle back onto its slot, that braking settles into
a deadlock: the vehicle backs off in front of the object for as long as it comes (with
``deadlock=False`` a 75 s head-on at 1 m/s, the setting of tests/level2/test_baselines_runs.py,
ends 116 m behind the slot). A vehicle whose filter acts against an object on a collision course
therefore also accelerates to starboard of its motion relative to that object (the
collision regulations' head-on turn), ``DEADLOCK_ACCEL_FRAC`` x max_accel across the
relative velocity, added to the formation controller's command before the filter; the
filter then keeps it safe as before. The RVO2 examples perturb preferred velocities for the
same reason; here the perturbation is deterministic and named.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DEADLOCK_ACCEL_FRAC", "COURSE_HORIZON_S", "collision_course", "starboard_push"]

#: Starboard acceleration on a collision course, a fraction of max_accel
#: (tests/level2/test_baselines_runs.py: the head-on encounters end at the goal).
DEADLOCK_ACCEL_FRAC = 0.2
#: A collision course is a closest approach inside the pair's separation within this
#: horizon [s] (the ORCA time horizon and the predictive policy's).
COURSE_HORIZON_S = 3.0


def sensed_rows(p: np.ndarray, v: np.ndarray, ctrl: np.ndarray, objects,
                sensing_range: np.ndarray):
    """Every (controlled vehicle, sensed object) pair within the vehicle's sensing range,
    the vehicle itself excluded, in (I, J) order.

    Parameters
    ----------
    p, v : (N, 2) float arrays [m], [m/s], vehicle positions and velocities.
    ctrl : (C,) int array, the controlled vehicles' rows.
    objects : executor/level2/policy.py ``SensedObjects`` (M objects; without velocities:
        at rest).
    sensing_range : (N,) float array [m], per vehicle.

    Returns
    -------
    I : (K,) int array, the vehicle rows.
    J : (K,) int array, the object rows.
    ov : (K,) int array, the vehicle row of object J, or -1 (not a vehicle).
    dp : (K, 2) float array [m], p_I - p_J.
    dv : (K, 2) float array [m/s], v_I - v_J.
    """
    m = len(objects.ids)
    I = np.repeat(ctrl, m)
    J = np.tile(np.arange(m), len(ctrl))
    ov = np.asarray(objects.vehicle, np.intp)[J]
    dp = p[I] - objects.p[J]
    vj = np.zeros((m, 2)) if objects.v is None else objects.v
    dv = v[I] - vj[J]
    keep = (ov != I) & (np.hypot(dp[:, 0], dp[:, 1]) <= sensing_range[I])
    return I[keep], J[keep], ov[keep], dp[keep], dv[keep]


def collision_course(dp: np.ndarray, dv: np.ndarray, R: np.ndarray,
                     horizon: float) -> np.ndarray:
    """Pairs whose constant-velocity closest approach comes within ``R`` within ``horizon``.

    A pair that is separating (closest approach in the past) is never on a course; one whose
    closest approach is beyond the horizon is on a course when it is within R at the horizon.

    Parameters
    ----------
    dp, dv : (K, 2) float arrays [m], [m/s], p_i - p_j and v_i - v_j.
    R : (K,) float array [m], the pairs' separations.
    horizon : float [s].

    Returns
    -------
    (K,) bool array.
    """
    vv = dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1]
    pv = dp[:, 0] * dv[:, 0] + dp[:, 1] * dv[:, 1]
    t_ca = np.where(vv > 1e-12, -pv / np.maximum(vv, 1e-12), 0.0)
    t = np.clip(t_ca, 0.0, horizon)
    mx = dp[:, 0] + dv[:, 0] * t
    my = dp[:, 1] + dv[:, 1] * t
    return (t_ca > 0.0) & (mx * mx + my * my < R * R)


def starboard_push(n: int, i: np.ndarray, dv: np.ndarray, on: np.ndarray,
                   amax: np.ndarray) -> np.ndarray:
    """The starboard push: for every vehicle with a pair ``on``, ``DEADLOCK_ACCEL_FRAC`` x
    amax along the unit sum of the starboard normals of its relative velocities dv.

    Parameters
    ----------
    n : int, the number of vehicles (output rows).
    i : (K,) int array, the vehicle row of each pair.
    dv : (K, 2) float array [m/s], the pairs' relative velocities v_i - v_j.
    on : (K,) bool, the pairs on a collision course.
    amax : (n,) float array [m/s^2], max_accel per vehicle.

    Returns
    -------
    (n, 2) float array [m/s^2], zero rows for vehicles without a pair ``on`` (and where the
    normals cancel).
    """
    out = np.zeros((n, 2))
    if not on.any():
        return out
    d = dv[on]
    dn = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)[:, None]
    sb = np.column_stack([d[:, 1], -d[:, 0]]) / dn        # the relative motion turned -90 deg
    np.add.at(out, i[on], sb)
    nn = np.hypot(out[:, 0], out[:, 1])
    has = nn > 1e-12
    out[has] *= (DEADLOCK_ACCEL_FRAC * amax[has] / nn[has])[:, None]
    return out
