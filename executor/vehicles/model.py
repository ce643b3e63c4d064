"""Vehicle models: what a vehicle can do, and how its commands become motion
(docs/design.md, "Vehicle models").

Every vehicle takes the same command from the formation controller and the avoidance
policies: a desired acceleration in the world frame (2-D today). A model turns that command
into motion in the simulator:

* ``point`` (:class:`PointModel`): the holonomic point mass. The simulator applies the
  command as an acceleration; nothing sits between.
* ``otter`` or a hull file (:class:`VesselModel`): Fossen's 3-DOF vessel
  (executor/vehicles/vessel.py). Guidance, autopilot and thrust allocation turn the command
  into propeller speeds; the model is integrated in one compiled call per control step, and
  the simulator's body is placed at the integrated pose at every physics step.

A model states its reach (:class:`Reach`: speed band, turn-rate limit, stopping distance),
which the avoidance and the planner read instead of assuming any direction of
acceleration. A new model (a 3-D point mass, a quadrotor) is one more class with
:meth:`VehicleModel.reach` and, when it is not a pass-through, a fleet layer like
:class:`VesselFleet` that advances its states and places its bodies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

import numpy as np

__all__ = ["Reach", "VehicleModel", "PointModel", "VesselModel", "VesselFleet", "model_of",
           "turn_rate_table", "corner_radius_m"]


@dataclass(frozen=True)
class Reach:
    """What a vehicle can do at a speed (the avoidance's and the planner's limits).

    Attributes
    ----------
    min_speed, max_speed : the forward-speed band [m/s] (a point model's min_speed is 0 and
        it can move in any direction).
    max_accel : the acceleration it can command in every direction it can move [m/s^2].
    turn_rate : the largest steady yaw rate at ``speed`` [rad/s] (inf: turns on the spot).
    turn_radius : speed / turn_rate [m] (0 for a point).
    stopping_distance : from ``speed`` to rest under full braking [m].
    speed : the speed these figures are for [m/s].
    holonomic : moves in any direction (no heading).
    """

    min_speed: float
    max_speed: float
    max_accel: float
    turn_rate: float
    turn_radius: float
    stopping_distance: float
    speed: float
    holonomic: bool


class VehicleModel(Protocol):
    """A vehicle model as the runtime, the avoidance and the planner use it."""

    name: str

    def reach(self, speed: float) -> Reach:
        """The model's limits at a speed.

        Parameters
        ----------
        speed : float [m/s].

        Returns
        -------
        Reach.
        """
        ...


@dataclass(frozen=True)
class PointModel:
    """The holonomic point mass: p'' = u, |u| <= max_accel, |v| <= max_speed."""

    max_speed: float
    max_accel: float
    name: str = "point"

    def reach(self, speed: float) -> Reach:
        """A point turns on the spot and brakes at ``max_accel``.

        Parameters
        ----------
        speed : float [m/s].

        Returns
        -------
        Reach (turn rate inf, stopping distance speed^2 / (2 max_accel)).
        """
        return Reach(0.0, self.max_speed, self.max_accel, math.inf, 0.0,
                     speed * speed / (2.0 * self.max_accel), float(speed), True)


@dataclass(frozen=True)
class VesselModel:
    """A 3-DOF surface vessel (executor/vehicles/vessel.py) with its autopilot.

    Parameters
    ----------
    hull : formats.hull.Hull. max_speed : the mission's speed limit [m/s] (<= the hull's).
    max_accel : the mission's acceleration limit [m/s^2] (<= the hull's).
    """

    hull: Any
    max_speed: float
    max_accel: float

    @property
    def name(self) -> str:
        return self.hull.name

    def reach(self, speed: float) -> Reach:
        """The turn rate and stopping distance at ``speed``, measured by flying the model
        (the tightest steady turn that holds the speed; full astern from it).

        Parameters
        ----------
        speed : float [m/s].

        Returns
        -------
        Reach.
        """
        rate, stop = _measured_reach(self.hull, round(float(speed), 6))
        return Reach(0.0, self.max_speed, self.max_accel, rate,
                     speed / rate if rate > 0 else math.inf, stop, float(speed), False)


@lru_cache(maxsize=256)
def _measured_reach(hull, speed: float) -> tuple[float, float]:
    """(steady turn rate [rad/s], stopping distance [m]) at ``speed``
    (executor/vehicles/vessel.py ``reach_at``, RK4 at 240 Hz)."""
    from executor.vehicles import vessel

    P = vessel.hull_params(hull)
    Minv = np.ascontiguousarray(np.linalg.inv(vessel.mass_matrix(P)))
    rate, stop = vessel.reach_at(P, Minv, float(speed), 1.0 / 240.0)
    return float(rate), float(stop)


#: Speeds [m/s] of the turn-rate table, as fractions of the top speed.
_TABLE_FRACTIONS = tuple(k / 16.0 for k in range(17))


@lru_cache(maxsize=16)
def turn_rate_table(hull, max_speed: float) -> tuple[np.ndarray, np.ndarray]:
    """The steady turn rate the hull holds at speeds from 0 to ``max_speed``.

    Parameters
    ----------
    hull : formats.hull.Hull. max_speed : float [m/s].

    Returns
    -------
    speeds (17,) [m/s], rates (17,) [rad/s] (:meth:`VesselModel.reach`).
    """
    sp = np.array([f * max_speed for f in _TABLE_FRACTIONS])
    return sp, np.array([_measured_reach(hull, round(float(u), 6))[0] for u in sp])


def corner_radius_m(models, speed: float, cross_m: float, headroom: float) -> float:
    """The smallest corner radius a rigid formation of vessels can turn on at ``speed``.

    Every slot turns at the same rate speed / R; the outer slot, at cross_m from the RV,
    moves fastest, speed (R + cross_m) / R, where a vessel turns slowest. R is the
    smallest radius at which speed / R is within every vessel's turn rate at that outer
    speed, times ``headroom``.

    Parameters
    ----------
    models : VesselModels. speed : the reference speed [m/s]. cross_m : the outermost
    slot's lateral distance from the RV [m]. headroom : factor >= 1.

    Returns
    -------
    float [m] (0 without vessels; inf when no radius works below the top speed).
    """
    best = 0.0
    c = abs(float(cross_m))
    for m in models:
        sp, rate = turn_rate_table(m.hull, float(m.max_speed))

        def ok(R: float, sp=sp, rate=rate) -> bool:
            outer = speed * (R + c) / R
            return outer < sp[-1] and speed / R <= float(np.interp(outer, sp, rate))

        lo, hi = 0.1, 1.0
        while not ok(hi):
            hi *= 2.0
            if hi > 1e4:
                return math.inf
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        best = max(best, headroom * hi)
    return best


def transition_length_m(models, speed: float, lateral_m: float, headroom: float) -> float:
    """The shortest shape transition a vessel can fly a lateral move of ``lateral_m`` in.

    A schedule blends the offsets with a cubic smoothstep over the transition, or over its
    half when the along and cross moves go one after the other (formats/schedule.py). The
    slot's path then bends by at most 6 lateral_m / (T / 2)^2; that stays within the
    curvature 1 / (``headroom`` R) a vessel turns on at ``speed``, R its turning radius
    (:func:`corner_radius_m` with every slot on the path).

    Parameters
    ----------
    models : VesselModels. speed : the reference speed [m/s]. lateral_m : the largest lateral
    move of a slot [m]. headroom : factor >= 1.

    Returns
    -------
    float [m] (0 without vessels or without a lateral move).
    """
    d = abs(float(lateral_m))
    if not models or d <= 0.0:
        return 0.0
    turn_r = corner_radius_m(models, speed, 0.0, float(headroom))
    return 2.0 * math.sqrt(6.0 * d * turn_r)


#: A vessel fleet's reference speeds up and slows down at no more than this fraction of
#: the slowest vessel's max_accel (tests/vehicles/test_vessel_runs.py, the arrival's peak error).
RAMP_ACCEL_FRAC = 0.2


def ramp_s(models, speed: float, ease_s: float) -> float:
    """The reference speed ramp at start and goal for a fleet: ``ease_s``, or longer for
    vessels, so that the smoothstep's peak acceleration 1.5 speed / T stays within
    RAMP_ACCEL_FRAC x the slowest vessel's max_accel.

    Parameters
    ----------
    models : the fleet's models (PointModel or VesselModel). speed : the reference speed
    [m/s]. ease_s : the runtime's ramp [s].

    Returns
    -------
    float [s].
    """
    acc = [float(m.max_accel) for m in models if isinstance(m, VesselModel)]
    if not acc:
        return float(ease_s)
    return max(float(ease_s), 1.5 * float(speed) / (RAMP_ACCEL_FRAC * min(acc)))


def model_of(spec) -> PointModel | VesselModel:
    """The model of a mission's vehicle.

    Parameters
    ----------
    spec : formats.mission.VehicleSpec.

    Returns
    -------
    PointModel (no hull) or VesselModel.
    """
    hull = getattr(spec, "hull", None)
    if hull is None:
        return PointModel(float(spec.max_speed), float(spec.max_accel))
    return VesselModel(hull, float(spec.max_speed), float(spec.max_accel))


def vessel_models(mission) -> list[VesselModel]:
    """The models of a mission's vessels, in vehicle order.

    Parameters
    ----------
    mission : formats.mission.Mission.

    Returns
    -------
    list of VesselModel (empty for a fleet of point vehicles).
    """
    return [VesselModel(v.hull, float(v.max_speed), float(v.max_accel))
            for v in mission.vehicles if getattr(v, "hull", None) is not None]


class VesselFleet:
    """The vessel rows of a run: their states, one compiled call per control step, and the
    figures the summary reports. ``S`` (K, 8), ``Z`` (K, 2), ``P``, ``G``, ``Minv`` are the
    kernel's records (executor/vehicles/vessel.py), ``water`` (K, 2) the water's velocity
    of the last period, ``max_accel`` (K,) the command limits: the vessel evasion
    (executor/level2/vessel_evasion.py) flies its manoeuvres from them.

    Parameters
    ----------
    rows : (K,) int, the vessels' rows among the run's vehicles.
    models : K VesselModels. p0 : (K, 2) start positions [m]. yaw0 : (K,) start headings
    [rad]. vc0 : (K, 2) the water's velocity at the start (the vessels start at rest in the
    water). dt : the control period [s]. substeps : physics steps per control period.
    """

    def __init__(self, rows, models, p0, yaw0, vc0, dt: float, substeps: int) -> None:
        from executor.vehicles import vessel

        self._kernel = vessel.vessel_step
        self.rows = np.asarray(rows, np.intp)
        k = len(self.rows)
        # the rows as a slice when they are consecutive (no fancy indexing per step)
        first = int(self.rows[0]) if k else 0
        self._sel = (slice(first, first + k) if k and np.array_equal(
            self.rows, np.arange(first, first + k)) else self.rows)
        self.models = tuple(models)
        self.P = np.ascontiguousarray([vessel.hull_params(m.hull) for m in models], float)
        self.G = np.ascontiguousarray([vessel.autopilot_gains(m.hull, m.max_speed)
                                       for m in models], float)
        self.Minv = np.ascontiguousarray([np.linalg.inv(vessel.mass_matrix(p)) for p in self.P])
        self.S = np.zeros((k, 8))
        self.S[:, 0:2] = np.asarray(p0, float).reshape(k, 2)
        self.S[:, 2] = np.asarray(yaw0, float).reshape(k)
        self.Z = np.zeros((k, 2))
        self.dt, self.substeps = float(dt), int(substeps)
        self.poses = np.zeros((self.substeps, k, 4))
        self.poses[:, :, 0:2] = self.S[None, :, 0:2]
        self.poses[:, :, 2] = np.sin(0.5 * self.S[:, 2])
        self.poses[:, :, 3] = np.cos(0.5 * self.S[:, 2])
        self.vel = np.zeros((k, 3))
        self.vel[:, 0:2] = np.asarray(vc0, float).reshape(k, 2)
        self.peak = np.zeros(2)                      # largest |sway|, |yaw rate| so far
        self._zero = np.zeros((k, 2))
        self.water = np.asarray(vc0, float).reshape(k, 2).copy()   # the last period's
        self.max_accel = np.array([float(m.max_accel) for m in models])
        self.saturated_steps = 0

    @property
    def yaw(self) -> np.ndarray:
        """(K,) hull headings [rad], in [-pi, pi)."""
        return self.S[:, 2]

    @property
    def max_sway(self) -> float:
        """The largest sway speed through the water so far [m/s]."""
        return float(self.peak[0])

    @property
    def max_yaw_rate(self) -> float:
        """The largest yaw rate so far [rad/s]."""
        return float(self.peak[1])

    def step(self, u: np.ndarray, vc: np.ndarray | None, force: np.ndarray | None) -> None:
        """One control period: autopilot and ``substeps`` RK4 steps for every vessel.

        Parameters
        ----------
        u : (N, 2) the run's commands [m/s^2] (the vessel rows are read).
        vc : (N, 2) the water's velocity at each vehicle [m/s], or None (calm).
        force : (N, 2) wind force per vehicle [N], or None.

        Returns
        -------
        None; :attr:`poses` (substeps, K, 4) and :attr:`vel` (K, 3) hold the motion.
        """
        r = self._sel
        w = self._zero if vc is None else vc[r]
        self.water[...] = w
        f = self._zero if force is None else force[r]
        self.saturated_steps += self._kernel(self.S, self.Z, self.P, self.G, self.Minv, u[r],
                                             w, f, self.dt, self.substeps, self.poses,
                                             self.vel, self.peak)
