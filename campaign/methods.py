"""The avoidance-method registry: the single place a method is added.

A method is a callable ``fn(mission) -> (mission, run_kwargs)``: it returns the mission to
fly (e.g. with its ``avoidance:`` mode replaced) and extra keyword arguments for
``executor.runtime.run`` (e.g. ``level2=``). Every method is one of the runtime's avoidance
policies (formats.mission.AVOIDANCE_MODES, executor/level2/policy.py): ``predictive`` and
``paper`` (formca's), ``orca`` and ``cbf`` (the field's baselines: executor/level2/orca.py,
executor/level2/cbf.py) with Level 2 on when the mission has UOs or faults, and ``none``
(formation keeping only, the control group) with Level 2 always on, so faults and topology
changes still apply.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

MethodFn = Callable[[Any], tuple[Any, dict]]


def _avoidance_mode(mode: str, level2: str = "auto") -> MethodFn:
    def method(mission):
        from campaign.adapters import with_avoidance

        return with_avoidance(mission, mode), {"level2": level2}

    method.__name__ = f"avoidance_{mode}"
    method.__doc__ = (f"The runtime's `avoidance: {mode}` policy (Level 2 "
                      + ("on with UOs or faults)." if level2 == "auto" else "on).")
                      )
    return method


#: name -> method. Add an avoidance method here (and nowhere else).
METHODS: dict[str, MethodFn] = {
    "predictive": _avoidance_mode("predictive"),
    "paper": _avoidance_mode("paper"),
    "orca": _avoidance_mode("orca"),
    "cbf": _avoidance_mode("cbf"),
    "none": _avoidance_mode("none", level2="on"),
}


def apply_method(name: str, mission) -> tuple[Any, dict]:
    """Apply method ``name`` to ``mission``.

    Parameters
    ----------
    name : str, a key of :data:`METHODS`.
    mission : formats.mission.Mission.

    Returns
    -------
    mission : formats.mission.Mission, the mission to fly.
    run_kwargs : dict, extra keyword arguments of executor.runtime.run (a copy).

    Raises
    ------
    KeyError
        For a name that is not registered.
    """
    mission, kwargs = METHODS[name](mission)
    return mission, dict(kwargs)
