"""The test suite's one kinematic harness and its one output-file recount.

:func:`fly` runs a mission through the production runtime (executor.runtime.run: the same
pipeline, controller, Level 2 stage and files as ``formca execute``) on the numpy
double-integrator simulator (executor/sim/simulator.py), logging at the control rate, and
:class:`Flight` reads back what it wrote. :func:`recount_safety` recounts danger entries and
gaps from a trajectory.csv, independently of the runtime's own counters; the PyBullet
scenario suite (tests/scenarios) uses it too.

Test support only: nothing here re-implements a runtime stage.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: roles of formation members in trajectory.csv
MEMBER_ROLES = ("rv", "nrv")


def key_paths(doc, prefix=()):
    """Every key path of a YAML document: the root (), its leaves, and the mappings and
    lists between (the loader fuzz mutates the document at one of them)."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from key_paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from key_paths(v, prefix + (i,))


class RecordingSimulator:
    """A simulator that keeps the first ``n`` bodies' states after every control period
    (full float precision), passing every call through to ``inner``."""

    def __init__(self, inner, n: int) -> None:
        self.inner, self.n, self.states = inner, n, []

    def __getattr__(self, key):
        return getattr(self.inner, key)

    def step(self, *args, **kwargs):
        contacts = self.inner.step(*args, **kwargs)
        self.states.append(self.inner.read_pv(self.n).copy())
        return contacts


def straight_schedule(mission):
    """The geometry schedule of an obstacle-free map: the straight route start -> goal in
    the reference formation (what Level 1 plans there, without planning)."""
    from formats.schedule import Schedule, Segment, Validation

    mp = mission.map
    route = (tuple(map(float, mp.start)), tuple(map(float, mp.goal)))
    length = float(np.hypot(route[1][0] - route[0][0], route[1][1] - route[0][1]))
    offsets = {i: tuple(map(float, mission.formation.reference[i])) for i in mission.ids}
    return Schedule(mp.name, mp.sha256, route, length,
                    (Segment(0.0, length, "reference", offsets),), Validation(True, 0.0))


@dataclass
class Safety:
    """Danger entries and separations recounted from trajectory.csv.

    entries : list of (t [s], i, j) rising edges of "centre distance < danger_i + radius_j"
        for a formation member i (role rv / nrv at that row) and any other object j.
    entries_any : the same with every vehicle's danger disc (discarded / waiting too).
    min_margin_m : min over member pairs of (centre distance - danger_i - radius_j) [m].
    min_gap_m : min surface gap (centre distance - radius_i - radius_j) over vehicle pairs
        [m] (summary.json ``min_separation_m``).
    min_vehicle_uo_gap_m : the same over vehicle-UO pairs [m] (UO-UO pairs count for
        neither: UOs may touch each other).
    min_uo_dist_m, min_vv_dist_m : smallest vehicle-UO / vehicle-vehicle centre distance [m].
    """

    entries: list = field(default_factory=list)
    entries_any: list = field(default_factory=list)
    min_margin_m: float = float("inf")
    min_margin_any_m: float = float("inf")
    min_gap_m: float = float("inf")
    min_vehicle_uo_gap_m: float = float("inf")
    min_uo_dist_m: float = float("inf")
    min_vv_dist_m: float = float("inf")


def recount_safety(tr: dict, mission) -> Safety:
    """Recount (vectorised per logged step) the danger entries and gaps of trajectory
    columns ``tr`` (executor.sim.outputs.read_trajectory) for ``mission``."""
    vspec = {v.id: v for v in mission.vehicles}
    radius = {v.id: v.radius for v in mission.vehicles}
    radius.update({u.id: u.radius for u in mission.uos})
    uid = np.array(sorted(set(tr["id"].tolist())), int)
    col = {int(v): k for k, v in enumerate(uid)}
    n = len(uid)
    rad = np.array([radius[int(i)] for i in uid])
    dang = np.array([vspec[int(i)].danger_radius if int(i) in vspec else 0.0 for i in uid])
    isveh = np.array([int(i) in vspec for i in uid])
    iu, ju = np.triu_indices(n, 1)
    vv = isveh[iu] & isveh[ju]
    vu = isveh[iu] != isveh[ju]
    out = Safety()
    inside_prev = np.zeros(len(iu), bool)
    inside_any_prev = np.zeros(len(iu), bool)
    t = tr["t"]
    _, first = np.unique(t, return_index=True)
    bounds = list(np.sort(first)) + [len(t)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        rows = np.array([col[int(v)] for v in tr["id"][a:b]])
        p = np.full((n, 2), np.nan)
        p[rows, 0] = tr["x"][a:b]
        p[rows, 1] = tr["y"][a:b]
        present = np.zeros(n, bool)
        present[rows] = True
        member = np.zeros(n, bool)
        member[rows] = np.isin(tr["role"][a:b], MEMBER_ROLES)
        live = present[iu] & present[ju]
        d = np.hypot(*(p[iu] - p[ju]).T)
        gap = d - rad[iu] - rad[ju]
        # bound of the pair: the larger of danger_i + radius_j over its vehicle ends
        bi = np.where(isveh[iu], dang[iu] + rad[ju], -np.inf)
        bj = np.where(isveh[ju], dang[ju] + rad[iu], -np.inf)
        bm = np.maximum(np.where(member[iu], bi, -np.inf), np.where(member[ju], bj, -np.inf))
        ba = np.maximum(bi, bj)
        with np.errstate(invalid="ignore"):
            ins = live & (d < bm)
            ins_any = live & (d < ba)
        if (live & vv).any():
            out.min_gap_m = min(out.min_gap_m, float(gap[live & vv].min()))
            out.min_vv_dist_m = min(out.min_vv_dist_m, float(d[live & vv].min()))
        if (live & vu).any():
            out.min_vehicle_uo_gap_m = min(out.min_vehicle_uo_gap_m, float(gap[live & vu].min()))
            out.min_uo_dist_m = min(out.min_uo_dist_m, float(d[live & vu].min()))
        if live.any():
            m = live & np.isfinite(bm)
            if m.any():
                out.min_margin_m = min(out.min_margin_m, float((d - bm)[m].min()))
            m = live & np.isfinite(ba)
            if m.any():
                out.min_margin_any_m = min(out.min_margin_any_m, float((d - ba)[m].min()))
        for k in np.flatnonzero(ins & ~inside_prev):
            out.entries.append((float(t[a]), int(uid[iu[k]]), int(uid[ju[k]])))
        for k in np.flatnonzero(ins_any & ~inside_any_prev):
            out.entries_any.append((float(t[a]), int(uid[iu[k]]), int(uid[ju[k]])))
        inside_prev, inside_any_prev = ins, ins_any
    return out


class Flight:
    """The files of one finished run, parsed, and measurements from them.

    traj, events, summary : trajectory.csv columns, events.jsonl records, summary.json.
    t : (S,) logged times [s]; ids : vehicle ids; roles : (S, N) str; err : (S,) largest
    member formation error per logged step [m] (0 with no member).
    """

    def __init__(self, mission, out: Path) -> None:
        from executor.sim.outputs import read_events, read_trajectory

        self.mission = mission
        self.out = Path(out)
        self.traj = tr = read_trajectory(self.out / "trajectory.csv")
        self.events = read_events(self.out / "events.jsonl")
        self.summary = json.loads((self.out / "summary.json").read_text())
        self.ids = tuple(mission.ids)
        veh = tr["kind"] == "vehicle"
        self.t = np.unique(tr["t"][veh])
        n, s = len(self.ids), len(self.t)
        k = np.searchsorted(self.t, tr["t"][veh])
        col = np.searchsorted(np.array(self.ids), tr["id"][veh]) if n else np.zeros(0, int)
        self.roles = np.full((s, n), "", dtype=object)
        self.roles[k, col] = tr["role"][veh]
        e = np.full((s, n), np.nan)
        e[k, col] = tr["formation_error"][veh]
        member = np.isin(self.roles, MEMBER_ROLES)
        self.err = np.where(member, np.nan_to_num(e, nan=np.inf), 0.0).max(axis=1) if n else np.zeros(s)
        self._safety: Safety | None = None

    def safety(self) -> Safety:
        """:func:`recount_safety` of this run (cached)."""
        if self._safety is None:
            self._safety = recount_safety(self.traj, self.mission)
        return self._safety

    @property
    def danger_entries(self) -> list:
        """Recounted entries of members' danger areas, (t, i, j)."""
        return self.safety().entries

    @property
    def min_danger_margin(self) -> float:
        """Smallest (centre distance - danger_i - radius_j) of a member i [m]."""
        return self.safety().min_margin_m

    @property
    def collisions(self) -> list:
        """The runtime's fleet-collision events."""
        return self.of_type("collision")

    @property
    def members(self) -> np.ndarray:
        """(S, N) bool: the vehicle is a formation member (role rv / nrv)."""
        return np.isin(self.roles, MEMBER_ROLES)

    @property
    def rv(self) -> np.ndarray:
        """(S,) the RV's row at each logged step (-1 when none)."""
        isrv = self.roles == "rv"
        return np.where(isrv.any(axis=1), isrv.argmax(axis=1), -1)

    @property
    def completed(self) -> bool:
        """The run completed and the RV reached the goal."""
        return bool(self.summary["completed"] and self.summary["goal_reached"])

    def of_type(self, typ: str, **match: Any) -> list[dict]:
        """Events of type ``typ`` whose fields equal ``match``."""
        return [e for e in self.events if e.get("type") == typ
                and all(e.get(k) == v for k, v in match.items())]

    def restored_after(self, t0: float, tol: float = 0.1, hold: float = 2.0) -> float:
        """Delay [s] from t0 until every member's formation error < tol holds for ``hold``
        s (inf if never)."""
        ok = (self.err < tol) & (self.t >= t0)
        dt = self.t[1] - self.t[0]
        need = int(round(hold / dt))
        run_len = 0
        for k in np.flatnonzero(self.t >= t0):
            run_len = run_len + 1 if ok[k] else 0
            if run_len >= need:
                return float(self.t[k - need + 1] - t0)
        return np.inf


def fly(mission, *, t_end: float | None = None, policy: Any = None, schedule: Any = None,
        log_hz: float = 60.0, level2: str = "on", out: str | Path | None = None) -> Flight:
    """Run ``mission`` in the production runtime on the double-integrator simulator.

    Parameters
    ----------
    mission : formats.mission.Mission; without ``schedule`` its map must be obstacle-free
        (the straight route, :func:`straight_schedule`).
    t_end : simulated duration [s] (default the mission's ``duration_s``).
    policy : an avoidance policy or a factory ``PolicyContext -> policy`` (default: the
        mission's ``avoidance``).
    log_hz : logging rate [Hz] (default the control rate, so the recount sees every step).
    out : keep the run's files there (default a temporary directory, removed).
    """
    from executor.runtime import RuntimeConfig, run
    from executor.sim.simulator import DoubleIntegrator

    sch = straight_schedule(mission) if schedule is None else schedule
    cfg = RuntimeConfig(log_hz=log_hz)

    def go(d: Path) -> Flight:
        run(mission, sch, out_dir=d, plots=False, level2=level2, duration_s=t_end,
            config=cfg, simulator=DoubleIntegrator, policy=policy)
        return Flight(mission, d)

    if out is not None:
        return go(Path(out))
    with tempfile.TemporaryDirectory(prefix="formca-fly-") as d:
        f = go(Path(d))
        f.traj, f.events = dict(f.traj), list(f.events)      # detached from the files
        return f


#: the paper's reference speed [m/s]: the encounters' formation moves along +x at it
V_FORM = 2.058


def encounter(offsets: np.ndarray, edges: list, uos: list = (), *, t_end: float = 20.0,
              mode: str = "predictive", sensing: float = 30.0, noise: float = 0.0,
              seed: int = 0, runaway: tuple | None = None):
    """A mission on open water: N vehicles (ids 1..N, row 0 the RV) with formation slots
    ``offsets`` (N, 2) [m] and reaction edges ``edges`` (row pairs (src, dst): dst reacts to
    src), moving along +x at :data:`V_FORM` from (0, 0) for ``t_end`` s (the goal lies beyond),
    and UOs ``uos`` = [(p0 (2,), v (2,)), ...] at constant velocity from t = 0.

    runaway : (row, t0 [s], duration [s], velocity (2,)) makes that vehicle run away.
    """
    from formats.maps import Map
    from formats.mission import FaultSpec, Formation, Mission, UOSpec, VehicleSpec

    offsets = np.asarray(offsets, float).reshape(-1, 2)
    n = len(offsets)
    ids = list(range(1, n + 1))
    length = V_FORM * (t_end + 20.0)
    mp = Map("open", (-60.0, -80.0, length + 60.0, 80.0), (0.0, 0.0), (length, 0.0))
    uo = tuple(UOSpec(id=100 + k, t_spawn=0.0, radius=0.5, position=tuple(map(float, p)),
                      velocity=tuple(map(float, v))) for k, (p, v) in enumerate(uos))
    faults = ()
    if runaway is not None:
        row, t0, dur, vel = runaway
        faults = (FaultSpec(t=float(t0), kind="runaway", vehicle=ids[row],
                            velocity=tuple(map(float, vel)), duration_s=float(dur)),)
    return Mission(name="encounter", map=mp,
                   vehicles=tuple(VehicleSpec(id=i, sensing_range=sensing) for i in ids),
                   formation=Formation({i: tuple(o) for i, o in zip(ids, offsets.tolist())},
                                       tuple((ids[a], ids[b]) for a, b in edges), ids[0]),
                   duration_s=t_end, seed=seed, reference_speed=V_FORM, uos=uo, faults=faults,
                   avoidance=mode, sensor_noise_m=noise)


def slot_at(mission, row: int, t: float) -> np.ndarray:
    """Where the nominal plan puts vehicle ``row``'s slot at time ``t`` [s] on an
    :func:`encounter`'s straight route (the reference point's speed ramp included)."""
    from executor.runtime import RuntimeConfig
    from planner.nominal import reference_profile

    cfg = RuntimeConfig()
    sig = reference_profile(float(mission.map.goal[0]), V_FORM, cfg.ease_s, np.array([t]))[0]
    off = np.asarray(mission.formation.reference[mission.ids[row]], float)
    rv = np.asarray(mission.formation.reference[mission.ids[0]], float)
    return np.array([float(sig[0]), 0.0]) + off - rv
