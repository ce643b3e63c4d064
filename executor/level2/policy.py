"""The avoidance-policy interface of Level 2, and the registry the mission's ``avoidance:``
key selects from.

Once per control step the Level 2 stage (executor/level2/stage.py) hands the policy the
fleet as it is (:class:`FleetView`) and everything the fleet senses (:class:`SensedObjects`);
the policy's :meth:`AvoidancePolicy.react` returns the reaction terms the formation
controller adds (:class:`PolicyOutput`: desired positions, weights, target velocities,
feed-forward), any direct command override (the last-resort evasion) and its events.
After the controller, :meth:`AvoidancePolicy.filter` may change the commands of the
controlled vehicles (a safety filter, a velocity-obstacle method).

A new policy is one module that defines a class with these two methods and registers a
factory, ``register_policy("name", factory)``; add its module to :data:`BUILTIN` to make
the name known without importing it first. Policies never touch the simulator, the
controller or the files.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from executor.level2.reactions import Reactions
from formats.errors import InputError

__all__ = ["FleetView", "SensedObjects", "PolicyOutput", "AvoidancePolicy", "PolicyContext",
           "register_policy", "make_policy", "policy_names", "NoAvoidance", "BUILTIN"]


@dataclass(frozen=True)
class PolicyContext:
    """What a policy is built with, once per run.

    mission : the mission (formats.mission.Mission); ids : vehicle ids in row order;
    dt : control period [s]; radius, alert_radius, danger_radius, max_accel, max_speed,
    sensing_range : (N,) per-vehicle figures [m], [m/s^2], [m/s]; vessels : the run's
    executor.vehicles.model.VesselFleet, or None (point vehicles only).
    """

    mission: Any
    ids: tuple[int, ...]
    dt: float
    radius: np.ndarray
    alert_radius: np.ndarray
    danger_radius: np.ndarray
    max_accel: np.ndarray
    max_speed: np.ndarray
    sensing_range: np.ndarray
    vessels: Any = None


@dataclass(frozen=True)
class FleetView:
    """The fleet at one control step (vehicles in row order).

    t : time [s]; p, v : (N, 2) true positions [m] and velocities [m/s]; v_ref : (N, 2)
    the formation's desired velocity of each vehicle [m/s] (or None); controlled, members :
    (N,) bool; rv : the reference vehicle's row; W : (N, N) the topology's reaction
    weights (W[i, j] > 0: i reacts to j) before any fallback.
    """

    t: float
    p: np.ndarray
    v: np.ndarray
    v_ref: np.ndarray | None
    controlled: np.ndarray
    members: np.ndarray
    rv: int
    W: np.ndarray


@dataclass(frozen=True)
class SensedObjects:
    """Every body the fleet senses at one step: the vehicles in the world, then the UOs
    present (M rows).

    ids : (M,) object ids; p : (M, 2) sensed positions [m] (with the sensor noise); v :
    (M, 2) velocities [m/s]: broadcast by members, estimated (alpha-beta) for the others,
    or None when the policy does not use them; radius : (M,) [m]; is_vehicle : (M,) bool;
    vehicle : (M,) int, the object's vehicle row or -1; coupled : (M,) int, the row of the
    controlled member it is (a cooperative node of the formation) or -1.
    """

    ids: np.ndarray
    p: np.ndarray
    v: np.ndarray | None
    radius: np.ndarray
    is_vehicle: np.ndarray
    vehicle: np.ndarray
    coupled: np.ndarray


@dataclass(frozen=True)
class PolicyOutput:
    """What a policy asks of the formation controller for one step.

    reactions : the reaction terms (executor/level2/reactions.py ``Reactions``; vehicle i
        wants to be at target + disp with weight w, the point moving at target_v).
    coupled : (M,) int, per object row, the controlled member a reaction to it couples to
        (an internal edge of the augmented formation) or -1 (an exogenous node); defaults to
        ``SensedObjects.coupled``.
    accel : (K, 2) feed-forward acceleration of each reaction [m/s^2], mixed with the
        plan's by weight (zeros: none).
    override : (N, 2) commands that bypass the controller [m/s^2], NaN rows where the
        controller keeps its vehicle; None: none.
    reset : (N,) bool, vehicles whose controller restarts from zero now; None: none.
    events : event dicts (``t``, ``type``, fields) for events.jsonl.
    """

    reactions: Reactions
    coupled: np.ndarray | None = None
    accel: np.ndarray | None = None
    override: np.ndarray | None = None
    reset: np.ndarray | None = None
    events: list = field(default_factory=list)


class AvoidancePolicy(Protocol):
    """An avoidance method for the whole fleet.

    Attributes
    ----------
    name : the ``avoidance:`` value that selects it.
    uses_velocities : the stage estimates object velocities for it (``SensedObjects.v``).
    mixes_feed_forward : a reacting vehicle's feed-forward is the weighted mean of the
        plan's and its reactions' ``accel`` (else the plan's alone).
    filters : optional, default True: ``filter`` may change commands (the runtime calls it
        every step); False for a policy whose filter always returns None.

    The built-in ``none``, ``paper`` and ``predictive`` policies run inside the stage's
    compiled step (executor/level2/step.py); any other policy is called through ``react``.
    """

    name: str
    uses_velocities: bool
    mixes_feed_forward: bool

    def react(self, fleet: FleetView, objects: SensedObjects) -> PolicyOutput:
        """The step's reaction terms, overrides and events (called before the controller).

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses at this step.

        Returns
        -------
        PolicyOutput.
        """
        ...

    def filter(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray | None:
        """The controlled vehicles' commands after the controller (called after the
        controller, every step).

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses at this step.
        u : (N, 2) float array [m/s^2], the controller's commands.

        Returns
        -------
        (N, 2) float array [m/s^2], the commands to apply, or None to keep ``u``.
        """
        ...


class NoAvoidance:
    """``avoidance: none``: formation keeping only, no reaction to anything (the control
    group of a campaign; faults and topology changes still apply).

    Parameters
    ----------
    ctx : PolicyContext (kept as ``self.ctx``).
    """

    name = "none"
    uses_velocities = False
    mixes_feed_forward = False
    filters = False

    def __init__(self, ctx: PolicyContext) -> None:
        self.ctx = ctx

    def react(self, fleet: FleetView, objects: SensedObjects) -> PolicyOutput:
        """No reaction terms, no override, no events.

        Parameters
        ----------
        fleet : FleetView, the fleet at this control step.
        objects : SensedObjects, every body the fleet senses at this step.

        Returns
        -------
        PolicyOutput with empty 2-D reactions.
        """
        return PolicyOutput(Reactions.empty(2))

    def filter(self, fleet: FleetView, objects: SensedObjects, u: np.ndarray) -> np.ndarray | None:
        """Commands unchanged.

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


#: name -> factory(PolicyContext) -> AvoidancePolicy
_REGISTRY: dict[str, Callable[[PolicyContext], Any]] = {"none": NoAvoidance}
#: built-in policies: name -> the module that registers it (imported on first use)
BUILTIN = {"paper": "executor.level2.paper", "predictive": "executor.level2.predictive",
           "none": "executor.level2.policy", "orca": "executor.level2.orca",
           "cbf": "executor.level2.cbf"}


def register_policy(name: str, factory: Callable[[PolicyContext], Any]) -> None:
    """Make ``avoidance: name`` build its policy with ``factory(ctx)``.

    Parameters
    ----------
    name : str, the ``avoidance:`` value (a name already registered is replaced).
    factory : callable PolicyContext -> policy (e.g. the policy class).
    """
    _REGISTRY[str(name)] = factory


def policy_names() -> list[str]:
    """Every policy name known now (built-ins and registered ones), sorted.

    Returns
    -------
    list of str.
    """
    return sorted(set(_REGISTRY) | set(BUILTIN))


def make_policy(name: str, ctx: PolicyContext) -> Any:
    """The policy ``name`` for this run; InputError (the mission's ``avoidance`` key) when
    no policy of that name exists.

    A built-in policy's module is imported first when it is not registered yet.

    Parameters
    ----------
    name : str, the mission's ``avoidance`` value.
    ctx : PolicyContext the factory is called with.

    Returns
    -------
    The policy, ``factory(ctx)``.
    """
    if name not in _REGISTRY and name in BUILTIN:
        importlib.import_module(BUILTIN[name])
    if name not in _REGISTRY:
        raise InputError(str(getattr(ctx.mission, "source", "mission")), "avoidance",
                         f"unknown avoidance policy {name!r}; known: {', '.join(policy_names())}")
    return _REGISTRY[name](ctx)
