"""Encounter generators: the Imazu (1987) situations, seeded random encounters, mission files.

Each generator turns its part of a campaign into *encounter descriptions*: plain,
JSON-serialisable dicts (see :func:`description`) from which a worker builds the mission
(``campaign.adapters.build_mission`` on the base mission). Targets (UOs) are aimed with the
executor's own nominal plan (``campaign.adapters.nominal_plan``, planned once per base), so a
target's closest approach to the nominal formation is zero if nobody acts.

Conventions (docs/campaigns.md): a target's *course* is given relative to the formation's
course at the closest approach, in degrees, clockwise (starboard) positive, as in the
ship-collision literature: 180 = head-on, 0 = same course, -90 = crossing from starboard to
port. Speeds are [m/s], times [s] from the start of the run.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from campaign.spec import Campaign, Disturbances, ImazuSpec, MissionsSpec, RandomSpec, random_id

#: The 22 Imazu (1987) situations: per target (course [deg, clockwise, relative to the own
#: course], speed / own speed). Targets in this order are aimed at the members of
#: :func:`exposed_member`. Sources and their differences: docs/campaigns.md.
IMAZU: dict[int, tuple[tuple[float, float], ...]] = {
    1: ((180.0, 1.0),),
    2: ((-90.0, 1.0),),
    3: ((0.0, 0.5),),
    4: ((45.0, 1.0),),
    5: ((180.0, 1.0), (-90.0, 1.0)),
    6: ((-10.0, 1.0), (-45.0, 1.0)),
    7: ((0.0, 0.5), (-45.0, 1.0)),
    8: ((180.0, 1.0), (-90.0, 1.0)),
    9: ((-30.0, 1.0), (-90.0, 1.0)),
    10: ((-90.0, 1.0), (15.0, 1.0)),
    11: ((90.0, 1.0), (-30.0, 1.0)),
    12: ((180.0, 1.0), (-45.0, 1.0), (10.0, 1.0)),
    13: ((180.0, 1.0), (10.0, 1.0), (45.0, 1.0)),
    14: ((-10.0, 1.0), (-45.0, 1.0), (-90.0, 1.0)),
    15: ((0.0, 0.5), (-45.0, 1.0), (-90.0, 1.0)),
    16: ((45.0, 1.0), (90.0, 1.0), (-90.0, 1.0)),
    17: ((0.0, 0.5), (10.0, 1.0), (-45.0, 1.0)),
    18: ((-135.0, 1.0), (-15.0, 1.0), (-30.0, 1.0)),
    19: ((15.0, 1.0), (-15.0, 1.0), (-135.0, 1.0)),
    20: ((0.0, 0.5), (-15.0, 1.0), (-90.0, 1.0)),
    21: ((-15.0, 1.0), (15.0, 1.0), (-90.0, 1.0)),
    22: ((0.0, 0.5), (-45.0, 1.0), (-90.0, 1.0)),
}

#: Encounter class of the single-target situations; every other one is "multi".
IMAZU_CLASS = {1: "head-on", 2: "crossing", 3: "overtaking", 4: "crossing"}

#: Radius of the Imazu targets [m] (the runtime's default UO radius).
IMAZU_TARGET_RADIUS_M = 0.5

#: Smallest surface gap kept between a target and an obstacle or island over the whole run
#: [m]: a target is kinematic and would pass through (test_campaign_encounters checks the
#: generated paths). Targets may meet each other: rows count the collisions that involve a
#: vehicle separately (``fleet_collisions``).
TARGET_GAP_M = 0.5

#: A target is not spawned closer than danger radius + its radius + this to any nominal
#: vehicle position [m].
SPAWN_GAP_M = 1.0

#: Step by which an Imazu target's closest-approach time is delayed while its path would
#: meet an obstacle or it would appear too close to the fleet [s], and the most delays tried.
IMAZU_DELAY_STEP_S = 2.0
IMAZU_MAX_DELAYS = 10

#: Random encounters: attempts to draw a target / an island that passes every check.
RANDOM_ATTEMPTS = 100

#: Islands keep this much more than danger radius + tracking margin from every nominal
#: vehicle position, and lie this much beyond the formation's side extent + tracking
#: margin from the reference path, so they never change the schedule [m].
ISLAND_CLEARANCE_M = 1.0
ISLAND_LATERAL_SPREAD_M = 10.0

#: Random runaway faults: deviation from the nominal velocity [m/s] and duration [s].
RUNAWAY_DEVIATION_MPS = (0.5, 1.5)
RUNAWAY_DURATION_S = (2.0, 6.0)
FAULT_KINDS = ("runaway", "breakdown", "link_down")

#: The parameter columns every row carries (None where a generator has no such parameter).
PARAM_COLUMNS: tuple[str, ...] = (
    "p_situation", "p_index", "p_random_seed", "p_mission", "p_duration_s", "p_n_uos",
    "p_speed_min", "p_speed_max", "p_radius_max", "p_t_ca_min", "p_t_ca_max", "p_courses_deg",
    "p_aim_ids", "p_noise_m", "p_n_faults", "p_fault_kinds", "p_fault_t", "p_n_islands")

#: The disturbance parameter columns: in the rows of an encounter with at least one
#: disturbance axis (all of them then, None for the axes it does not draw), absent from the
#: others: a campaign without disturbance axes has none of these columns.
DISTURBANCE_COLUMNS: tuple[str, ...] = (
    "p_current_mps", "p_current_dir_deg", "p_gust_n", "p_delay_s", "p_loss",
    "p_burst_p_good_bad", "p_burst_p_bad_good", "p_burst_loss_bad")

#: Description keys that become mission keys (:func:`description`).
MISSION_KEYS = ("environment", "comms", "vehicles")

#: Time constant of the drawn wind gusts [s] (``environment.wind.gust_tau_s``).
GUST_TAU_S = 5.0


# ============================================================================ base context

@dataclass(frozen=True)
class BaseContext:
    """What the generators know of a base mission: its schedule, the nominal plan on the
    control grid up to ``duration_s``, the fleet (campaign.adapters.fleet) and the control
    period ``dt`` [s]."""

    mission: Any
    schedule: Any
    plan: Any
    rv: int
    fleet: dict
    dt: float
    duration_s: float

    def nominal(self, k: int) -> np.ndarray:
        """Nominal vehicle positions at control step ``k``.

        Parameters
        ----------
        k : int, index on the control grid, 0 <= k < K.

        Returns
        -------
        (N, 2) float array [m], rows in ``fleet["ids"]`` order.
        """
        return self.plan.ref_p[k][None, :] + self.plan.slot[k]

    def nominal_all(self) -> np.ndarray:
        """Nominal vehicle positions on the whole grid.

        Returns
        -------
        (K, N, 2) float array [m], step k, vehicle row i.
        """
        return self.plan.ref_p[:, None, :] + self.plan.slot


class BaseContexts:
    """Plans a base once per duration (the schedule once per base)."""

    def __init__(self, base) -> None:
        self.base = base
        self._schedule = None
        self._by_duration: dict[float, BaseContext] = {}

    def get(self, duration_s: float) -> BaseContext:
        """The context of the base flown for ``duration_s`` (planned on the first request).

        Parameters
        ----------
        duration_s : float [s], simulated duration.

        Returns
        -------
        BaseContext, its mission the base with that duration.
        """
        from dataclasses import replace

        from campaign import adapters

        d = float(duration_s)
        if d not in self._by_duration:
            if self._schedule is None:
                self._schedule = adapters.plan(self.base)
            mission = replace(self.base, duration_s=d)
            plan, rv = adapters.nominal_plan(mission, self._schedule, d)
            self._by_duration[d] = BaseContext(mission, self._schedule, plan, rv,
                                               adapters.fleet(mission), adapters.control_period_s(), d)
        return self._by_duration[d]


# ============================================================================ descriptions

def description(encounter: str, generator: str, klass: str, base: str, *, duration_s=None,
                uos=None, faults=None, islands=(), sensor_noise_m=None,
                params: dict | None = None, environment: dict | None = None,
                comms: dict | None = None, vehicles: dict | None = None) -> dict:
    """An encounter description (JSON-serialisable).

    Parameters
    ----------
    encounter : str, stable id (``imazu-05``, ``random-s1-00007``, ``mission-<stem>``).
    generator : str, imazu | random | missions.
    klass : str, head-on | crossing | overtaking | multi | none | mission.
    base : str, key of the base mission (``base`` or the encounter id of a mission file).
    duration_s, uos, faults, sensor_noise_m : what replaces the base's (None keeps it):
        duration [s], UO and fault dicts (campaign.adapters.build_mission), noise [m].
    islands : sequence of (x, y, r) [m], circles added to the base map (default none).
    params : dict or None, values of the ``p_*`` columns (:data:`PARAM_COLUMNS`, and
        :data:`DISTURBANCE_COLUMNS` when one of them is given; the others None).
    environment, comms : dict or None, the mission's ``environment:`` / ``comms:`` sections
        as mission-file keys (docs/formats.md); None keeps the base's.
    vehicles : dict or None, vehicle keys (e.g. ``water_drag_per_s``) set on every vehicle;
        None keeps the base's.

    Returns
    -------
    dict with the keys "encounter", "generator", "class", "base", "duration_s", "uos",
    "faults", "islands" ([[x, y, r], ...] floats), "sensor_noise_m", "params" (every column
    of :data:`PARAM_COLUMNS`, and of :data:`DISTURBANCE_COLUMNS` when one is given) and
    "environment", "comms", "vehicles" when given (not None).

    Raises
    ------
    ValueError
        For a ``params`` key that is in neither column tuple.
    """
    given = dict(params or {})
    unknown = set(given) - set(PARAM_COLUMNS) - set(DISTURBANCE_COLUMNS)
    if unknown:
        raise ValueError(f"unknown parameter columns {sorted(unknown)}")
    cols = PARAM_COLUMNS + (DISTURBANCE_COLUMNS if set(given) & set(DISTURBANCE_COLUMNS) else ())
    p = {c: None for c in cols}
    p.update(given)
    out = {"encounter": encounter, "generator": generator, "class": klass, "base": base,
           "duration_s": duration_s, "uos": uos, "faults": faults,
           "islands": [list(map(float, c)) for c in islands], "sensor_noise_m": sensor_noise_m,
           "params": p}
    for key, value in (("environment", environment), ("comms", comms), ("vehicles", vehicles)):
        if value is not None:
            out[key] = value
    return out


def draw_disturbances(rng, dist: Disturbances) -> tuple[dict | None, dict | None, dict]:
    """Draw an encounter's disturbances, in this order (an absent axis draws nothing):
    current speed, current direction (uniform in [-180, 180) deg), gust, delay, loss, burst
    (p_good_bad, p_bad_good, loss_bad); every present axis draws, also a range with
    low = high.

    Parameters
    ----------
    rng : numpy.random.Generator, the encounter's generator (after its other draws).
    dist : campaign.spec.Disturbances, the ranges.

    Returns
    -------
    environment : dict or None, ``{"current": {"velocity": [vx, vy]}, "wind": {"force_n":
        [0, 0], "gust_sigma_n": g, "gust_tau_s": GUST_TAU_S}}`` with the present parts
        (None without current and gust).
    comms : dict or None, ``{"delay_s": d, "loss": q, "burst": {"p_good_bad", "p_bad_good",
        "loss_bad"}}`` with the present parts (None without delay, loss and burst).
    params : dict, every :data:`DISTURBANCE_COLUMNS` column (None for the absent axes);
        p_current_dir_deg is the direction the current flows towards, counter-clockwise from
        the map's +x axis [deg].
    """
    params: dict[str, Any] = {c: None for c in DISTURBANCE_COLUMNS}
    env: dict[str, Any] = {}
    comms: dict[str, Any] = {}
    if dist.current is not None:
        speed = float(rng.uniform(*dist.current))
        direction = float(rng.uniform(-180.0, 180.0))
        a = math.radians(direction)
        env["current"] = {"velocity": [speed * math.cos(a), speed * math.sin(a)]}
        params.update(p_current_mps=speed, p_current_dir_deg=direction)
    if dist.gust is not None:
        g = float(rng.uniform(*dist.gust))
        env["wind"] = {"force_n": [0.0, 0.0], "gust_sigma_n": g, "gust_tau_s": GUST_TAU_S}
        params["p_gust_n"] = g
    if dist.delay_s is not None:
        d = float(rng.uniform(*dist.delay_s))
        comms["delay_s"] = d
        params["p_delay_s"] = d
    if dist.loss is not None:
        q = float(rng.uniform(*dist.loss))
        comms["loss"] = q
        params["p_loss"] = q
    if dist.burst is not None:
        gb, bg, lb = (float(rng.uniform(*r)) for r in dist.burst)
        comms["burst"] = {"p_good_bad": gb, "p_bad_good": bg, "loss_bad": lb}
        params.update(p_burst_p_good_bad=gb, p_burst_p_bad_good=bg, p_burst_loss_bad=lb)
    return (env or None), (comms or None), params


def mission_from_description(desc: dict, bases: dict) -> Any:
    """Build the encounter's formats.mission.Mission from its description and the bases.

    Parameters
    ----------
    desc : dict, an encounter description (:func:`description`).
    bases : dict, base missions by key (:func:`expand`).

    Returns
    -------
    formats.mission.Mission named after the encounter, with the description's
    ``environment``, ``comms`` and ``vehicles`` keys when it has them
    (campaign.adapters.with_mission_keys).
    """
    from campaign import adapters

    return adapters.build_mission(bases[desc["base"]], desc["encounter"],
                                  duration_s=desc["duration_s"], uos=desc["uos"],
                                  faults=desc["faults"],
                                  islands=[tuple(c) for c in desc["islands"]],
                                  sensor_noise_m=desc["sensor_noise_m"],
                                  environment=desc.get("environment"), comms=desc.get("comms"),
                                  vehicle_keys=desc.get("vehicles"))


def task_mission(task: dict, bases: dict) -> Any:
    """The mission of one task before its method: the encounter's mission
    (:func:`mission_from_description`) flown with the task's vehicle model
    (campaign.adapters.with_model; "point", the mission itself, when the task has none).

    Parameters
    ----------
    task : dict, a task (:func:`tasks`).
    bases : dict, base missions by key (:func:`expand`).

    Returns
    -------
    formats.mission.Mission.
    """
    from campaign import adapters

    mission = mission_from_description(task["encounter"], bases)
    return adapters.with_model(mission, task.get("model", "point"))


# ============================================================================ aiming

def exposed_member(ctx: BaseContext, t_ca: float, course_deg: float, speed: float) -> int:
    """Row of the member a target would reach first: the one farthest out towards the side
    the target comes from, i.e. with the largest projection of its nominal position (relative
    to the RV, at the step nearest ``t_ca``) onto the direction the target approaches from
    (minus its velocity relative to the nominal reference point). Ties within 1 mm: the RV,
    then the lower id. A target without relative motion is aimed at the RV.

    Parameters
    ----------
    ctx : BaseContext, the base's nominal plan.
    t_ca : float [s], closest-approach time (the step nearest it, clipped to the grid).
    course_deg : float [deg], target course, clockwise, relative to the nominal heading there.
    speed : float [m/s], target speed.

    Returns
    -------
    int, row of the member in ``ctx.fleet["ids"]``.
    """
    K = len(ctx.plan.t)
    k = min(max(int(round(float(t_ca) / ctx.dt)), 0), K - 1)
    theta = float(ctx.plan.heading[k]) - math.radians(float(course_deg))
    v_rel = float(speed) * np.array([math.cos(theta), math.sin(theta)]) - ctx.plan.ref_v[k]
    n = float(np.hypot(*v_rel))
    rv = ctx.rv
    if n < 1e-9:
        return rv
    pos = ctx.nominal(k)
    proj = (pos - pos[rv]) @ (-v_rel / n)
    ids = ctx.fleet["ids"]
    best = max(proj)
    cand = [i for i in range(len(ids)) if proj[i] >= best - 1e-3]
    return rv if rv in cand else min(cand, key=lambda i: ids[i])


def aim(ctx: BaseContext, member: int, t_ca: float, course_deg: float, speed: float,
        lead_s: float) -> tuple[dict, float]:
    """A constant-velocity target through the nominal position of vehicle row ``member`` at
    the control step nearest ``t_ca``: it appears ``lead_s`` before that step (at t = 0 if
    that is earlier) and passes through the aim point at that step's time (t_exact).

    Parameters
    ----------
    ctx : BaseContext, the base's nominal plan.
    member : int, row of the vehicle aimed at.
    t_ca : float [s], closest-approach time (the step nearest it, clipped to the grid).
    course_deg : float [deg], target course, clockwise, relative to the nominal frame heading
        at that step.
    speed : float [m/s], target speed.
    lead_s : float [s], time from the target's appearance to the aim point.

    Returns
    -------
    uo : dict {"t_spawn" [s], "position" [x, y] [m], "velocity" [vx, vy] [m/s]} (no id / radius yet).
    t_exact : float [s], that control step's time.
    """
    K = len(ctx.plan.t)
    k = min(max(int(round(float(t_ca) / ctx.dt)), 0), K - 1)
    tk = float(ctx.plan.t[k])
    point = ctx.plan.ref_p[k] + ctx.plan.slot[k, member]
    theta = float(ctx.plan.heading[k]) - math.radians(float(course_deg))
    vel = float(speed) * np.array([math.cos(theta), math.sin(theta)])
    t_spawn = max(0.0, tk - float(lead_s))
    pos = point - vel * (tk - t_spawn)
    return ({"t_spawn": t_spawn, "position": [float(pos[0]), float(pos[1])],
             "velocity": [float(vel[0]), float(vel[1])]}, tk)


def uo_positions(uo: dict, t: np.ndarray) -> np.ndarray:
    """Positions of a constant-velocity target at times ``t`` (its spawn point before
    ``t_spawn``, as executor.level2.uos.UOSet reports).

    Parameters
    ----------
    uo : dict with "t_spawn" [s], "position" [m] and "velocity" [m/s].
    t : (T,) float array [s], times.

    Returns
    -------
    (T, 2) float array [m].
    """
    tau = np.maximum(np.asarray(t, float) - uo["t_spawn"], 0.0)
    p0, v = np.asarray(uo["position"], float), np.asarray(uo["velocity"], float)
    return p0[None, :] + v[None, :] * tau[:, None]


def min_gap_to_map(uo: dict, mp, t_end: float, step_m: float = 0.2) -> float:
    """Smallest surface gap between a target and the map's obstacles from its spawn to
    ``t_end``.

    Parameters
    ----------
    uo : dict with "t_spawn" [s], "position" [m], "velocity" [m/s] and "radius" [m].
    mp : formats.maps.Map.
    t_end : float [s], end of the checked interval.
    step_m : float [m], sampling step along the path (default 0.2).

    Returns
    -------
    float [m], the map's signed distance minus the target's radius (negative: overlap); inf
    without obstacles.
    """
    if not mp.obstacles:
        return math.inf
    speed = float(np.hypot(*uo["velocity"]))
    span = max(0.0, t_end - uo["t_spawn"])
    n = max(2, int(math.ceil(speed * span / step_m)) + 1)
    t = np.linspace(uo["t_spawn"], t_end, n)
    return float(np.min(mp.distance(uo_positions(uo, t)))) - uo["radius"]


def spawn_gap(ctx: BaseContext, uo: dict) -> float:
    """Smallest gap between a target at its spawn and the nominal vehicles' danger discs
    (at the control step nearest ``t_spawn``).

    Parameters
    ----------
    ctx : BaseContext, the base's nominal plan.
    uo : dict with "t_spawn" [s], "position" [m] and "radius" [m].

    Returns
    -------
    float [m], negative when the target overlaps a danger disc.
    """
    k = min(max(int(round(uo["t_spawn"] / ctx.dt)), 0), len(ctx.plan.t) - 1)
    d = np.hypot(*(ctx.nominal(k) - np.asarray(uo["position"], float)[None, :]).T)
    return float(np.min(d - ctx.fleet["danger"])) - uo["radius"]


def uo_id_base(fleet: dict) -> int:
    """First UO id: the next multiple of 100 above every vehicle id, plus one.

    Parameters
    ----------
    fleet : dict of campaign.adapters.fleet (its "ids").

    Returns
    -------
    int (101 for vehicle ids up to 99).
    """
    return 100 * (max(fleet["ids"]) // 100 + 1) + 1


# ============================================================================ Imazu

def imazu_encounters(spec: ImazuSpec, ctx: BaseContext, base_key: str = "base",
                     vehicles: dict | None = None) -> list[dict]:
    """One description per selected Imazu situation (``spec.repeat`` per situation when
    repeated).

    Every target moves at its speed ratio x the base's reference speed and is aimed at the
    member it would reach first (:func:`exposed_member`) at t_ca; if its path would come within
    :data:`TARGET_GAP_M` of an obstacle or it would appear within :data:`SPAWN_GAP_M` of a
    danger disc, its closest approach is delayed by :data:`IMAZU_DELAY_STEP_S` (up to
    :data:`IMAZU_MAX_DELAYS` times; never needed in open water). With disturbance axes, each
    encounter draws them (:func:`draw_disturbances`) from its own generator
    ``numpy.random.default_rng([spec.seed, situation, copy])``.

    Parameters
    ----------
    spec : ImazuSpec, the situations, t_ca [s], spawn_lead_s [s], disturbance axes, seed,
        repeat and label.
    ctx : BaseContext of the base at the generator's duration.
    base_key : str, key of the base mission in the bases (default "base").
    vehicles : dict or None, vehicle keys set on every vehicle (the campaign's
        ``vehicle_defaults``; default None: the base's).

    Returns
    -------
    list of dict, one description (:func:`description`) per encounter, by situation in
    ``spec.situations`` order, then copy.
    """
    out = []
    ids = ctx.fleet["ids"]
    v_ref = ctx.fleet["v_ref"]
    first_id = uo_id_base(ctx.fleet)
    targets: dict[int, tuple[list[dict], list[float], list[int]]] = {}
    for sit, copy, enc_id in spec.encounter_ids():
        if sit not in targets:
            targets[sit] = _imazu_targets(spec, ctx, sit, first_id)
        uos, t_cas, aims = targets[sit]
        speeds = [ratio * v_ref for _, ratio in IMAZU[sit]]
        params = {"p_situation": sit, "p_duration_s": ctx.duration_s, "p_n_uos": len(uos),
                  "p_speed_min": min(speeds), "p_speed_max": max(speeds),
                  "p_radius_max": IMAZU_TARGET_RADIUS_M, "p_t_ca_min": min(t_cas),
                  "p_t_ca_max": max(t_cas),
                  "p_courses_deg": _json([c for c, _ in IMAZU[sit]]),
                  "p_aim_ids": _json([ids[m] for m in aims]),
                  "p_noise_m": float(ctx.mission.sensor_noise_m), "p_n_faults": 0, "p_n_islands": 0}
        env = comms = None
        if spec.disturbances.present:
            rng = np.random.default_rng([int(spec.seed), int(sit), int(copy)])
            env, comms, dparams = draw_disturbances(rng, spec.disturbances)
            params.update(dparams, p_index=copy, p_random_seed=spec.seed)
        out.append(description(enc_id, "imazu", IMAZU_CLASS.get(sit, "multi"), base_key,
                               duration_s=ctx.duration_s, uos=[dict(u) for u in uos], faults=[],
                               params=params, environment=env, comms=comms,
                               vehicles=dict(vehicles) if vehicles else None))
    return out


def _imazu_targets(spec: ImazuSpec, ctx: BaseContext, sit: int,
                   first_id: int) -> tuple[list[dict], list[float], list[int]]:
    """The targets of one situation: UO dicts, closest-approach times [s], aimed rows."""
    v_ref = ctx.fleet["v_ref"]
    uos: list[dict] = []
    t_cas: list[float] = []
    aims: list[int] = []
    for j, (course, ratio) in enumerate(IMAZU[sit]):
        for delay in range(IMAZU_MAX_DELAYS + 1):
            t_aim = spec.t_ca + delay * IMAZU_DELAY_STEP_S
            member = exposed_member(ctx, t_aim, course, ratio * v_ref)
            uo, tk = aim(ctx, member, t_aim, course, ratio * v_ref, spec.spawn_lead_s)
            uo.update(id=first_id + j, radius=IMAZU_TARGET_RADIUS_M)
            ok = min_gap_to_map(uo, ctx.mission.map, ctx.duration_s) >= TARGET_GAP_M and \
                spawn_gap(ctx, uo) >= SPAWN_GAP_M
            if ok or delay == IMAZU_MAX_DELAYS or tk + IMAZU_DELAY_STEP_S >= ctx.duration_s:
                break
        uos.append(uo)
        t_cas.append(tk)
        aims.append(member)
    return uos, t_cas, aims


# ============================================================================ random

def random_encounters(spec: RandomSpec, ctx: BaseContext, base_key: str = "base",
                      indices: Iterable[int] | None = None, vehicles: dict | None = None) -> list[dict]:
    """``spec.count`` random encounters (or those of ``indices``), each drawn from its own
    generator ``numpy.random.default_rng([spec.seed, index])`` so that changing ``count``
    does not change the earlier encounters. Draw order: number of targets, sensor noise,
    islands, fault, targets, then the disturbance axes (:func:`draw_disturbances`; see
    docs/campaigns.md).

    Parameters
    ----------
    spec : RandomSpec, the generator's seed, count and ranges.
    ctx : BaseContext of the base at the generator's duration.
    base_key : str, key of the base mission in the bases (default "base").
    indices : iterable of int or None, encounter indices to draw (default 0 .. count - 1).
    vehicles : dict or None, vehicle keys set on every vehicle (the campaign's
        ``vehicle_defaults``; default None: the base's).

    Returns
    -------
    list of dict, one description (:func:`description`) per index, in order.
    """
    idx = range(spec.count) if indices is None else indices
    return [_random_one(spec, ctx, base_key, int(i), vehicles) for i in idx]


def _random_one(spec: RandomSpec, ctx: BaseContext, base_key: str, index: int,
                vehicles: dict | None = None) -> dict:
    from campaign import adapters

    rng = np.random.default_rng([int(spec.seed), index])
    fl = ctx.fleet
    n_uos = int(rng.integers(spec.uos[0], spec.uos[1] + 1))
    noise = float(rng.uniform(*spec.noise)) if spec.noise[1] > spec.noise[0] else float(spec.noise[0])
    # ---------------------------------------------------------------- islands
    islands: list[tuple[float, float, float]] = []
    if rng.random() < spec.islands:
        n_isl = int(rng.integers(1, 3))
        for _ in range(n_isl):
            for _attempt in range(RANDOM_ATTEMPTS):
                isl = _draw_island(rng, spec, ctx)
                if isl is not None and _island_ok(ctx, islands + [isl]):
                    islands.append(isl)
                    break
    if islands and ctx.mission.map.obstacles and not _same_schedule(ctx, islands):
        islands = []
    mp = adapters.with_islands(ctx.mission.map, islands)
    # ---------------------------------------------------------------- fault
    faults: list[dict] = []
    if rng.random() < spec.faults:
        faults.append(_draw_fault(rng, spec, ctx))
    # ---------------------------------------------------------------- targets
    uos: list[dict] = []
    courses: list[float] = []
    aims: list[int] = []
    t_cas: list[float] = []
    speeds: list[float] = []
    first_id = uo_id_base(fl)
    n = len(fl["ids"])
    for j in range(n_uos):
        for _attempt in range(RANDOM_ATTEMPTS):
            speed = float(rng.uniform(*spec.speed))
            radius = float(rng.uniform(*spec.radius))
            member = int(rng.integers(0, n))
            t_ca = float(rng.uniform(*spec.t_ca))
            course = float(rng.uniform(-180.0, 180.0))
            uo, tk = aim(ctx, member, t_ca, course, speed, spec.spawn_lead_s)
            uo.update(id=first_id + j, radius=radius)
            if spawn_gap(ctx, uo) < SPAWN_GAP_M:
                continue
            if min_gap_to_map(uo, mp, ctx.duration_s) < TARGET_GAP_M:
                continue
            uos.append(uo)
            courses.append(round(course, 6))
            aims.append(fl["ids"][member])
            t_cas.append(tk)
            speeds.append(speed)
            break
    for j, u in enumerate(uos):          # ids consecutive even if a target was not placed
        u["id"] = first_id + j
    klass = _random_class(courses, speeds, fl["v_ref"])
    params = {"p_index": index, "p_random_seed": spec.seed, "p_duration_s": ctx.duration_s,
              "p_n_uos": len(uos), "p_speed_min": min(speeds) if speeds else None,
              "p_speed_max": max(speeds) if speeds else None,
              "p_radius_max": max(u["radius"] for u in uos) if uos else None,
              "p_t_ca_min": min(t_cas) if t_cas else None, "p_t_ca_max": max(t_cas) if t_cas else None,
              "p_courses_deg": _json(courses), "p_aim_ids": _json(aims), "p_noise_m": noise,
              "p_n_faults": len(faults), "p_fault_kinds": ",".join(f["kind"] for f in faults) or None,
              "p_fault_t": faults[0]["t"] if faults else None, "p_n_islands": len(islands)}
    # ---------------------------------------------------------------- disturbances (last)
    env = comms = None
    if spec.disturbances.present:
        env, comms, dparams = draw_disturbances(rng, spec.disturbances)
        params.update(dparams)
    return description(random_id(spec.seed, index), "random", klass, base_key,
                       duration_s=ctx.duration_s, uos=uos, faults=faults, islands=islands,
                       sensor_noise_m=noise, params=params, environment=env, comms=comms,
                       vehicles=dict(vehicles) if vehicles else None)


def _random_class(courses: list[float], speeds: list[float], v_ref: float) -> str:
    """none (no target), multi (several), else by the single target's course: head-on
    |course| >= 150 deg; overtaking |course| <= 30 deg with a speed ratio outside
    [0.8, 1.25] (one clearly overtakes the other); crossing otherwise."""
    if not courses:
        return "none"
    if len(courses) > 1:
        return "multi"
    c = abs(courses[0])
    ratio = speeds[0] / v_ref if v_ref > 0 else 1.0
    if c >= 150.0:
        return "head-on"
    if c <= 30.0 and (ratio < 0.8 or ratio > 1.25):
        return "overtaking"
    return "crossing"


def island_lateral_min_m(fleet: dict) -> float:
    """Smallest distance from the reference path to an island's edge [m]: the formation's
    larger side extent (slot offset + danger radius), the tracking margin and
    :data:`ISLAND_CLEARANCE_M`.

    Parameters
    ----------
    fleet : dict of campaign.adapters.fleet (its "reference" and "danger").

    Returns
    -------
    float [m].
    """
    from campaign import adapters

    y = fleet["reference"][:, 1]
    side = float(max(np.max(y + fleet["danger"]), np.max(-y + fleet["danger"])))
    return side + adapters.tracking_margin_m() + ISLAND_CLEARANCE_M


def _draw_island(rng, spec: RandomSpec, ctx: BaseContext):
    plan = ctx.plan
    k_arr = int(np.searchsorted(plan.t, plan.t_arrive))
    k_arr = min(max(k_arr, 2), len(plan.t) - 1)
    k = int(rng.integers(int(0.2 * k_arr), max(int(0.8 * k_arr), int(0.2 * k_arr) + 1)))
    side = 1.0 if rng.random() < 0.5 else -1.0
    gap = island_lateral_min_m(ctx.fleet) + float(rng.uniform(0.0, ISLAND_LATERAL_SPREAD_M))
    r = float(rng.uniform(*spec.island_radius))
    h = float(plan.heading[k])
    normal = np.array([-math.sin(h), math.cos(h)])
    c = plan.ref_p[k] + side * normal * (gap + r)
    b = ctx.mission.map.bounds
    if not (b[0] + r + 1.0 <= c[0] <= b[2] - r - 1.0 and b[1] + r + 1.0 <= c[1] <= b[3] - r - 1.0):
        return None
    return (float(c[0]), float(c[1]), r)


def _island_ok(ctx: BaseContext, islands: list[tuple[float, float, float]]) -> bool:
    """Islands never reach the nominal path: every nominal vehicle position keeps danger
    radius + tracking margin + ISLAND_CLEARANCE_M from them (the map's distance function),
    and the reference path keeps :func:`island_lateral_min_m`."""
    from dataclasses import replace

    from campaign import adapters

    only = adapters.with_islands(replace(ctx.mission.map, obstacles=()), islands)
    pos = ctx.nominal_all()
    need = ctx.fleet["danger"][None, :] + adapters.tracking_margin_m() + ISLAND_CLEARANCE_M
    if np.any(only.distance(pos) < need):
        return False
    if np.any(only.distance(ctx.plan.ref_p) < island_lateral_min_m(ctx.fleet) - 1e-9):
        return False
    wps = np.asarray(ctx.mission.map.waypoints, float)
    return bool(np.all(only.distance(wps) >= float(np.max(ctx.fleet["danger"])) + ISLAND_CLEARANCE_M))


def _same_schedule(ctx: BaseContext, islands: list[tuple[float, float, float]]) -> bool:
    """Whether the base mission with ``islands`` plans to the base's route and segments (on a
    base with obstacles the route planner may take another way; open water keeps its straight
    route by construction). The targets are aimed with the base's plan."""
    from campaign import adapters
    from formats.errors import FormcaError

    try:
        sch = adapters.plan(adapters.build_mission(ctx.mission, ctx.mission.name, islands=islands))
    except FormcaError:
        return False
    return sch.route == ctx.schedule.route and sch.segments == ctx.schedule.segments


def _draw_fault(rng, spec: RandomSpec, ctx: BaseContext) -> dict:
    fl = ctx.fleet
    kinds = FAULT_KINDS if fl["edges"] else FAULT_KINDS[:2]
    kind = kinds[int(rng.integers(0, len(kinds)))]
    t = round(float(rng.uniform(*spec.fault_t)), 3)
    n = len(fl["ids"])
    if kind == "link_down":
        a, b = fl["edges"][int(rng.integers(0, len(fl["edges"])))]
        return {"t": t, "kind": kind, "link": [int(a), int(b)]}
    row = int(rng.integers(0, n))
    if kind == "breakdown":
        return {"t": t, "kind": kind, "vehicle": int(fl["ids"][row])}
    k = min(max(int(round(t / ctx.dt)), 0), len(ctx.plan.t) - 1)
    k1 = min(k + 1, len(ctx.plan.t) - 1)
    k0 = max(k1 - 1, 0)
    nominal_v = (ctx.plan.ref_p[k1] + ctx.plan.slot[k1, row] - ctx.plan.ref_p[k0] - ctx.plan.slot[k0, row]) \
        / max(ctx.dt * (k1 - k0), 1e-9)
    ang = float(rng.uniform(-math.pi, math.pi))
    dev = float(rng.uniform(*RUNAWAY_DEVIATION_MPS)) * np.array([math.cos(ang), math.sin(ang)])
    vel = nominal_v + dev
    vmax = 0.9 * float(fl["max_speed"][row])
    sp = float(np.hypot(*vel))
    if sp > vmax:
        vel = vel * (vmax / sp)
    return {"t": t, "kind": kind, "vehicle": int(fl["ids"][row]),
            "velocity": [round(float(vel[0]), 4), round(float(vel[1]), 4)],
            "duration_s": round(float(rng.uniform(*RUNAWAY_DURATION_S)), 3)}


# ============================================================================ mission files

def mission_encounters(spec: MissionsSpec) -> list[dict]:
    """One description per mission file (its own fleet, map, UOs, faults and duration).

    Parameters
    ----------
    spec : MissionsSpec, the loaded mission files.

    Returns
    -------
    list of dict, descriptions (:func:`description`, class "mission", base = the encounter
    id) in ``spec.missions`` order.
    """
    out = []
    for enc_id, path, m in spec.missions:
        speeds = [float(np.hypot(*u.velocity)) if u.velocity is not None else float(u.speed or 0.0)
                  for u in m.uos]
        params = {"p_mission": str(path), "p_duration_s": float(m.duration_s), "p_n_uos": len(m.uos),
                  "p_speed_min": min(speeds) if speeds else None,
                  "p_speed_max": max(speeds) if speeds else None,
                  "p_radius_max": max(float(u.radius) for u in m.uos) if m.uos else None,
                  "p_noise_m": float(m.sensor_noise_m), "p_n_faults": len(m.faults),
                  "p_fault_kinds": ",".join(f.kind for f in m.faults) or None,
                  "p_fault_t": float(m.faults[0].t) if m.faults else None, "p_n_islands": 0}
        out.append(description(enc_id, "missions", "mission", enc_id, params=params))
    return out


# ============================================================================ a campaign

def expand(campaign: Campaign) -> tuple[list[dict], dict[str, Any]]:
    """Every encounter description of ``campaign`` and the base missions they name.

    The first encounter of each generator that sets mission keys (``environment``, ``comms``,
    vehicle keys) is built once here (:func:`mission_from_description`), so keys the
    mission parser rejects stop the campaign before any task runs; so is, for every vessel
    model of ``campaign.models``, the first encounter of each base mission flown with it
    (:func:`task_mission`): a fleet the parser rejects as vessels (a reference speed above
    the hull's, say) stops the campaign too.

    Parameters
    ----------
    campaign : Campaign.

    Returns
    -------
    descriptions : list of dict, in file order (:func:`description`).
    bases : dict, key -> formats.mission.Mission: "base" and one per mission file.

    Raises
    ------
    InputError
        When the mission parser rejects a generated section, naming the campaign file and
        the generator's key path (``vehicle_defaults`` for the vehicle keys), or a vessel
        fleet (``models[k]``).
    """
    bases: dict[str, Any] = {"base": campaign.base}
    contexts = BaseContexts(campaign.base)
    out: list[dict] = []
    vehicles = dict(campaign.vehicle_defaults) or None
    for gen in campaign.encounters:
        if isinstance(gen, ImazuSpec):
            descs = imazu_encounters(gen, contexts.get(gen.duration_s or campaign.duration_s),
                                     vehicles=vehicles)
        elif isinstance(gen, RandomSpec):
            descs = random_encounters(gen, contexts.get(gen.duration_s or campaign.duration_s),
                                      vehicles=vehicles)
        else:
            descs = mission_encounters(gen)
            for enc_id, _, m in gen.missions:
                bases[enc_id] = m
        _check_mission_keys(campaign, gen.where, descs, bases)
        out += descs
    _check_models(campaign, out, bases)
    return out, bases


def _check_models(campaign: Campaign, descs: list[dict], bases: dict) -> None:
    """Fly the first description of every base with every vessel model; re-raise a parser
    error as one line of the campaign file at ``models[k]``."""
    from formats.errors import InputError

    firsts: dict[str, dict] = {}
    for d in descs:
        firsts.setdefault(d["base"], d)
    for k, model in enumerate(campaign.models):
        if model == "point":
            continue
        for d in firsts.values():
            try:
                task_mission({"model": model, "encounter": d}, bases)
            except InputError as exc:
                raise InputError(campaign.source, f"models[{k}]",
                                 f"the mission parser rejects the {model} fleet of the encounter "
                                 f"{d['encounter']}: {exc.key_path}: {exc.message}") from None


def _check_mission_keys(campaign: Campaign, where: str, descs: list[dict], bases: dict) -> None:
    """Build the first description with mission keys; re-raise a parser error as one line of
    the campaign file."""
    from formats.errors import InputError

    first = next((d for d in descs if any(k in d for k in MISSION_KEYS)), None)
    if first is None:
        return
    try:
        mission_from_description(first, bases)
    except InputError as exc:
        section = exc.key_path.split(".")[0].split("[")[0]
        path = "vehicle_defaults" if section == "vehicles" else where
        raise InputError(campaign.source, path,
                         f"the mission parser rejects {exc.key_path} of the generated encounter "
                         f"{first['encounter']}: {exc.message}") from None


def task_key(encounter: str, method: str, seed: int, model: str | None = None) -> str:
    """``<encounter>.<method>.s<seed>``, or ``<encounter>.<method>.<model>.s<seed>`` with a
    model: the stable key of one task.

    Parameters
    ----------
    encounter : str, encounter id.
    method : str, method name (campaign.methods.METHODS).
    seed : int, run seed.
    model : str or None, vehicle model; None (the default: a campaign whose ``models`` is
        ``[point]``) leaves it out of the key.

    Returns
    -------
    str.
    """
    if model is None:
        return f"{encounter}.{method}.s{int(seed)}"
    return f"{encounter}.{method}.{model}.s{int(seed)}"


def tasks(campaign: Campaign, encounters: list[dict]) -> list[dict]:
    """One task per (encounter, method, model, seed).

    Parameters
    ----------
    campaign : Campaign, its methods, models and seeds.
    encounters : list of dict, encounter descriptions (:func:`expand`).

    Returns
    -------
    list of dict {"task": :func:`task_key` (the model in it unless the campaign's ``models``
    is ``[point]``), "method", "model", "seed": int, "encounter": desc}, by encounter, then
    method, then model, then seed.
    """
    in_id = campaign.model_in_ids
    return [{"task": task_key(e["encounter"], m, s, model if in_id else None), "method": m,
             "model": model, "seed": int(s), "encounter": e}
            for e in encounters for m in campaign.methods for model in campaign.models
            for s in campaign.seeds]


def _json(v) -> str:
    import json

    return json.dumps(v, separators=(",", ":"))
