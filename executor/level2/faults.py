"""Mission faults over time: breakdown, runaway, link_down (and the proposed leave / join).

Pure numpy state machine over ``mission.faults``; must not import PyBullet or change the
topology itself (executor/level2/stage.py turns its status into discards and rebuilds).

Semantics (docs/formats.md; the physical details are ours, docs/design.md):

* ``breakdown`` at ``t``: the vehicle loses power and comms; it coasts to rest under the
  drag law of :func:`coast_accel` and stays there, a physical obstacle, forever.
* ``runaway`` at ``t`` for ``duration_s``: the vehicle ignores its controller and is driven
  to ``velocity`` (speed capped at its ``max_speed``, acceleration at ``max_accel``) by
  :func:`runaway_accel`; at ``t + duration_s`` it is controlled again and rejoins.
* ``link_down`` at ``t``: both directions of ``a<->b`` carry no messages from ``t`` on.
* ``leave`` at ``t`` (proposed kind; the loader does not parse it yet): a positive-accept
  leave request; from ``t`` the vehicle is no member, is driven to ``velocity`` (default 0:
  it stops) like a runaway that never returns.
* ``join`` at ``t`` (proposed kind): the vehicle is not a member before ``t``; it holds
  its start (brakes to rest like a runaway with velocity 0); from ``t`` it is a member.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

__all__ = ["DRAG_TIME_CONSTANT_S", "STOP_SPEED_MPS", "FaultStatus", "FaultSchedule",
           "coast_accel", "runaway_accel"]

#: Time constant of the linear drag that brings a broken-down vehicle to rest [s]:
#: a = -v / tau, |a| <= max_accel (the paper gives no hull model; ours).
DRAG_TIME_CONSTANT_S = 1.0
#: Below this speed [m/s] a coasting vehicle is stopped within one step.
STOP_SPEED_MPS = 0.02


def _clip_norm(x: np.ndarray, limit: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1)
    s = np.minimum(1.0, np.asarray(limit, float) / np.maximum(n, 1e-300))
    return x * s[..., None]


def coast_accel(v: np.ndarray, max_accel: float | np.ndarray, dt: float,
                tau_s: float = DRAG_TIME_CONSTANT_S) -> np.ndarray:
    """Drag-to-rest acceleration of uncontrolled, unpowered vehicles.

    Parameters
    ----------
    v : (K, 2) float array [m/s], velocities.
    max_accel : float or (K,) float array [m/s^2], magnitude cap.
    dt : float [s], step; below ``STOP_SPEED_MPS`` the vehicle stops within one step.
    tau_s : drag time constant [s].

    Returns
    -------
    (K, 2) float array [m/s^2], -v / tau (capped), or -v / dt when nearly stopped.
    """
    v = np.asarray(v, float)
    a = -v / max(float(tau_s), float(dt))
    slow = np.linalg.norm(v, axis=-1) < STOP_SPEED_MPS
    a = np.where(slow[..., None], -v / float(dt), a)
    lim = np.broadcast_to(np.asarray(max_accel, float), v.shape[:-1])
    return _clip_norm(a, lim)


def runaway_accel(v: np.ndarray, v_cmd: np.ndarray, max_accel: float | np.ndarray,
                  max_speed: float | np.ndarray, dt: float) -> np.ndarray:
    """Acceleration that drives vehicles to a commanded velocity as fast as they can.

    Parameters
    ----------
    v, v_cmd : (K, 2) float arrays [m/s], current and commanded velocity.
    max_accel, max_speed : float or (K,) float arrays [m/s^2], [m/s].
    dt : float [s].

    Returns
    -------
    (K, 2) float array [m/s^2]: (clip(v_cmd, max_speed) - v) / dt capped at max_accel.
    """
    v = np.asarray(v, float)
    shape = v.shape[:-1]
    vc = _clip_norm(np.asarray(v_cmd, float), np.broadcast_to(np.asarray(max_speed, float), shape))
    return _clip_norm((vc - v) / float(dt), np.broadcast_to(np.asarray(max_accel, float), shape))


@dataclass(frozen=True)
class FaultStatus:
    """Which faults hold at one step, vehicles in ``ids`` order.

    broken : (N,) bool, broken down (at or before t).
    runaway : (N,) bool, running away now (controller ignored).
    drive_velocity : (N, 2) float [m/s], commanded velocity of runaway / departed /
        waiting vehicles (0 where none).
    driven : (N,) bool, runaway | departed | waiting: uncontrolled but powered.
    departed : (N,) bool, left the formation by a granted ``leave``.
    waiting : (N,) bool, not yet joined (``join`` later than t).
    recovered : (N,) bool, a runaway ended at this step (controller resumes now).
    joined_now, left_now, broke_now : (N,) bool, the event happened at this step.
    down_links : frozenset of (a, b) id pairs, both directions.
    new_down_links : frozenset of (a, b), links that went down at this step.
    events : list of ``{"t", "type": "fault", "kind", ...}`` dicts, one per fault start/end.
    """

    broken: np.ndarray
    runaway: np.ndarray
    drive_velocity: np.ndarray
    driven: np.ndarray
    departed: np.ndarray
    waiting: np.ndarray
    recovered: np.ndarray
    joined_now: np.ndarray
    left_now: np.ndarray
    broke_now: np.ndarray
    down_links: frozenset
    new_down_links: frozenset
    events: list = field(default_factory=list)


class FaultSchedule:
    """The mission's faults as a per-step status (state machine: each start/end fires once).

    Parameters
    ----------
    mission : formats.mission.Mission (uses ``ids`` and ``faults``); any object with
        ``ids`` and ``faults`` (FaultSpec-like: t, kind, vehicle, velocity, duration_s, link).
    ids : vehicle ids in array order; default ``mission.ids``.
    """

    KINDS = ("breakdown", "runaway", "link_down", "leave", "join")

    def __init__(self, mission: Any, ids: Sequence[int] | None = None) -> None:
        self.ids = tuple(int(i) for i in (mission.ids if ids is None else ids))
        self._row = {v: k for k, v in enumerate(self.ids)}
        self.faults = tuple(sorted(mission.faults, key=lambda f: float(f.t)))
        for f in self.faults:
            if f.kind not in self.KINDS:
                raise ValueError(f"unknown fault kind {f.kind!r}")
        self._started: set[int] = set()
        self._ended: set[int] = set()
        n = len(self.ids)
        self._broken = np.zeros(n, bool)
        self._departed = np.zeros(n, bool)
        self._down: frozenset = frozenset()
        self._join_t = np.full(n, -np.inf)
        for f in self.faults:
            if f.kind == "join":
                k = self._row[int(f.vehicle)]
                self._join_t[k] = max(self._join_t[k], float(f.t))
        # the times at which the status can change: every fault's start, every runaway's end
        self._change_times = sorted({float(f.t) for f in self.faults}
                                    | {float(f.t) + float(f.duration_s) for f in self.faults
                                       if f.kind == "runaway"})
        self._next_change = -np.inf
        self._quiet: FaultStatus | None = None
        self._silent: list[tuple[int, int, float]] = []   # links the radio found silent

    def link_silent(self, a: int, b: int, age_s: float) -> None:
        """A link the radio has not carried for longer than its timeout
        (executor/level2/channel.py): from the next :meth:`step` on it is down, with the
        same topology handling and event as a scripted ``link_down`` (the event adds
        ``source: channel`` and the last message's age). A link already down is left alone.

        Parameters
        ----------
        a, b : int, the vehicle ids of the link (either direction).
        age_s : float [s], the age of the last message that arrived over it.
        """
        self._silent.append((int(a), int(b), float(age_s)))
        self._quiet = None

    def initially_member(self) -> np.ndarray:
        """Vehicles that are members at t = 0 (not waiting for a ``join``).

        Returns
        -------
        (N,) bool array, vehicles in ``ids`` order.
        """
        return ~np.isfinite(self._join_t) | (self._join_t <= 0.0)

    def step(self, t: float) -> FaultStatus:
        """Status at time ``t`` [s]; fault events fire at the first step with t >= their time.

        Call with non-decreasing t. Between two fault times the status does not change: it
        is then returned again without recomputing it (with nothing happening "now").

        Parameters
        ----------
        t : float [s], simulation time.

        Returns
        -------
        FaultStatus at ``t``; the ``*_now`` fields, ``new_down_links`` and ``events`` hold
        what happened since the previous call.
        """
        t = float(t)
        if self._quiet is not None and t < self._next_change:
            return self._quiet
        st = self._compute(t)
        later = [x for x in self._change_times if x > t]
        self._next_change = min(later) if later else np.inf
        self._quiet = replace(st, recovered=np.zeros_like(st.recovered),
                              joined_now=np.zeros_like(st.joined_now),
                              left_now=np.zeros_like(st.left_now),
                              broke_now=np.zeros_like(st.broke_now),
                              new_down_links=frozenset(), events=[])
        return st

    def _compute(self, t: float) -> FaultStatus:
        """The status at ``t`` from the fault list."""
        n = len(self.ids)
        runaway = np.zeros(n, bool)
        vel = np.zeros((n, 2))
        recovered = np.zeros(n, bool)
        joined_now = np.zeros(n, bool)
        left_now = np.zeros(n, bool)
        broke_now = np.zeros(n, bool)
        new_down: set = set()
        ev: list[dict] = []
        for k, f in enumerate(self.faults):
            if t < float(f.t):
                break
            row = self._row.get(int(f.vehicle)) if f.vehicle is not None else None
            first = k not in self._started
            if first:
                self._started.add(k)
            if f.kind == "breakdown":
                if first:
                    self._broken[row] = True
                    broke_now[row] = True
                    ev.append({"t": t, "type": "fault", "kind": "breakdown",
                               "vehicle": int(f.vehicle)})
            elif f.kind == "runaway":
                end = float(f.t) + float(f.duration_s)
                if t < end:
                    if first:
                        ev.append({"t": t, "type": "fault", "kind": "runaway",
                                   "vehicle": int(f.vehicle),
                                   "velocity": [float(x) for x in f.velocity],
                                   "duration_s": float(f.duration_s)})
                    runaway[row] = True
                    vel[row] = np.asarray(f.velocity, float)
                elif k not in self._ended:
                    self._ended.add(k)
                    recovered[row] = True
                    ev.append({"t": t, "type": "fault", "kind": "runaway_end",
                               "vehicle": int(f.vehicle)})
            elif f.kind == "link_down":
                a, b = int(f.link[0]), int(f.link[1])
                if first:
                    new_down |= {(a, b), (b, a)}
                    ev.append({"t": t, "type": "fault", "kind": "link_down",
                               "link": f"{min(a, b)}<->{max(a, b)}"})
            elif f.kind == "leave":
                if first:
                    self._departed[row] = True
                    left_now[row] = True
                    ev.append({"t": t, "type": "fault", "kind": "leave",
                               "vehicle": int(f.vehicle)})
                if f.velocity is not None:
                    vel[row] = np.asarray(f.velocity, float)
            elif f.kind == "join":
                if first:
                    joined_now[row] = True
                    ev.append({"t": t, "type": "fault", "kind": "join",
                               "vehicle": int(f.vehicle)})
        for a, b, age in self._silent:
            if (a, b) in self._down or (a, b) in new_down:
                continue
            new_down |= {(a, b), (b, a)}
            ev.append({"t": t, "type": "fault", "kind": "link_down",
                       "link": f"{min(a, b)}<->{max(a, b)}", "source": "channel",
                       "message_age_s": age})
        self._silent = []
        self._down = self._down | frozenset(new_down)
        waiting = t < self._join_t
        runaway &= ~self._broken
        # a recovered runaway that is also still running away under a later fault stays so
        recovered &= ~runaway & ~self._broken
        departed = self._departed & ~self._broken
        driven = (runaway | departed | waiting) & ~self._broken
        vel = np.where(driven[:, None], vel, 0.0)
        return FaultStatus(self._broken.copy(), runaway, vel, driven, departed, waiting,
                           recovered, joined_now, left_now, broke_now, self._down,
                           frozenset(new_down), ev)
