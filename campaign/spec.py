"""Campaign files (`formca sweep CAMPAIGN.yaml`): typed, frozen, validated.

Parses once at the edge with formats.yamlio (unknown keys, wrong types, non-finite numbers
are one-line errors naming the file and the key path); loads the base mission and every
mission file the ``missions:`` globs name, so bad input stops before any task runs. The
format is documented in docs/campaigns.md.
"""

from __future__ import annotations

import glob
import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formats.yamlio import Node, read_yaml

#: Imazu situations are numbered 1..22.
IMAZU_SITUATIONS = tuple(range(1, 23))

#: Defaults of the generated encounters (documented in docs/campaigns.md).
DEFAULT_DURATION_S = 90.0
DEFAULT_ROUTE_M = 120.0
DEFAULT_IMAZU_T_CA_S = 30.0
DEFAULT_SPAWN_LEAD_S = 20.0
DEFAULT_RANDOM: dict[str, Any] = {
    "uos": (1, 3), "speed": (0.5, 2.0), "radius": (0.3, 0.7), "noise": (0.0, 0.0),
    "t_ca": (15.0, 45.0), "island_radius": (2.0, 6.0),
    "faults": 0.0, "islands": 0.0,
}

#: Upper limits of the disturbance axes (sanity bounds of the campaign format): current
#: speed [m/s], gust standard deviation [N], message delay [s] (the mission format's own).
MAX_CURRENT_MPS = 20.0
MAX_GUST_N = 1000.0
MAX_DELAY_S = 60.0

#: Most copies of each Imazu situation one ``standard`` generator may draw (``repeat``).
MAX_IMAZU_REPEAT = 10000

#: Vehicle keys a campaign may set for every generated encounter (``vehicle_defaults:``):
#: key -> (whether 0 is allowed, upper limit).
VEHICLE_DEFAULT_KEYS: dict[str, tuple[bool, float]] = {
    "water_drag_per_s": (True, 100.0),        # [1/s]
    "mass_kg": (False, 1.0e6),                # [kg]
}

#: The vehicle model of every campaign without ``models:``: point vehicles (the task ids
#: then have no model part, as before the key existed).
DEFAULT_MODELS: tuple[str, ...] = ("point",)

_NAME_RE = re.compile(r"[^A-Za-z0-9_-]+")
_LABEL_RE = re.compile(r"^[A-Za-z0-9_]{1,32}$")


@dataclass(frozen=True)
class Disturbances:
    """The disturbance axes of a generator, each a range [low, high] drawn per encounter
    (None: the axis is absent and nothing is drawn for it).

    current : current speed [m/s] (the direction is uniform); gust : gust standard deviation
    [N]; delay_s : constant message latency [s]; loss : Bernoulli loss per message; burst :
    Gilbert-Elliott channel ranges (p_good_bad, p_bad_good, loss_bad), per message.
    """

    current: tuple[float, float] | None = None
    gust: tuple[float, float] | None = None
    delay_s: tuple[float, float] | None = None
    loss: tuple[float, float] | None = None
    burst: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | None = None

    @property
    def present(self) -> bool:
        """Whether any axis is given."""
        return any(v is not None for v in (self.current, self.gust, self.delay_s, self.loss,
                                           self.burst))


#: The keys of :class:`Disturbances` in a generator's mapping.
DISTURBANCE_KEYS = ("current", "gust", "delay_s", "loss", "burst")


@dataclass(frozen=True)
class ImazuSpec:
    """``standard: imazu``: the 22 Imazu situations (or a subset).

    situations : situation numbers (1..22); t_ca : closest approach time of every target [s];
    spawn_lead_s : targets appear this long before t_ca (at t = 0 if t_ca is shorter) [s];
    duration_s : simulated duration [s] (None: the campaign's); disturbances : the axes drawn
    per encounter from ``numpy.random.default_rng([seed, situation, copy])``; repeat : copies
    of each situation (each with its own draws); label : infix of the encounter ids ("" none).
    """

    situations: tuple[int, ...] = IMAZU_SITUATIONS
    t_ca: float = DEFAULT_IMAZU_T_CA_S
    spawn_lead_s: float = DEFAULT_SPAWN_LEAD_S
    duration_s: float | None = None
    disturbances: Disturbances = Disturbances()
    seed: int = 0
    repeat: int = 1
    label: str = ""
    where: str = ""

    def encounter_ids(self) -> list[tuple[int, int, str]]:
        """The encounters of this generator.

        Returns
        -------
        list of (situation, copy index, encounter id) (:func:`imazu_id`), by situation, then copy.
        """
        return [(s, k, imazu_id(s, self.label, k if self.repeat > 1 else None))
                for s in self.situations for k in range(self.repeat)]


@dataclass(frozen=True)
class RandomSpec:
    """``random: {...}``: ``count`` seeded random encounters (ranges are [low, high])."""

    count: int
    seed: int
    uos: tuple[int, int] = DEFAULT_RANDOM["uos"]
    speed: tuple[float, float] = DEFAULT_RANDOM["speed"]
    radius: tuple[float, float] = DEFAULT_RANDOM["radius"]
    noise: tuple[float, float] = DEFAULT_RANDOM["noise"]
    t_ca: tuple[float, float] = DEFAULT_RANDOM["t_ca"]
    fault_t: tuple[float, float] = (9.0, 45.0)
    island_radius: tuple[float, float] = DEFAULT_RANDOM["island_radius"]
    faults: float = 0.0
    islands: float = 0.0
    spawn_lead_s: float = DEFAULT_SPAWN_LEAD_S
    duration_s: float | None = None
    disturbances: Disturbances = Disturbances()
    where: str = ""


@dataclass(frozen=True)
class MissionsSpec:
    """``missions: [glob, ...]``: existing mission files, each flown with its own fleet.

    missions : (encounter id, file path, formats.mission.Mission) per file, in glob order.
    """

    patterns: tuple[str, ...]
    missions: tuple[tuple[str, str, Any], ...]
    where: str = ""


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file.

    base : formats.mission.Mission the generated encounters start from (default: the paper
        fleet in open water, ``route_m`` long); base_source names where it came from.
    encounters : ImazuSpec / RandomSpec / MissionsSpec, in file order.
    methods : avoidance method names (campaign.methods.METHODS); seeds : run seeds.
    vehicle_defaults : vehicle keys (:data:`VEHICLE_DEFAULT_KEYS`) set on every vehicle of
        the generated encounters (standard, random); {} when the file has none.
    models : vehicle models every (encounter, method, seed) is flown with: "point" and the
        built-in hulls (formats.hull.BUILTIN_HULLS); :data:`DEFAULT_MODELS` without ``models:``.
    """

    name: str
    source: str
    sha256: str
    base: Any
    base_source: str
    route_m: float
    duration_s: float
    encounters: tuple[Any, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    vehicle_defaults: dict[str, float] = field(default_factory=dict)
    models: tuple[str, ...] = DEFAULT_MODELS

    @property
    def model_in_ids(self) -> bool:
        """Whether the task ids carry the model (every ``models`` list but ``[point]``)."""
        return tuple(self.models) != DEFAULT_MODELS


def load_campaign(path: str | Path) -> Campaign:
    """Load and validate a campaign file (and the missions it names).

    Parameters
    ----------
    path : str or Path, the campaign YAML file (the paths in it are relative to its directory).

    Returns
    -------
    Campaign, with the SHA-256 of the file's bytes.

    Raises
    ------
    InputError
        For anything wrong, naming the file (the campaign or a mission it names) and the
        key path.
    """
    path = Path(path)
    data = read_yaml(path)
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    return parse_campaign(Node(data, str(path)), base_dir=path.parent, sha256=sha)


def parse_campaign(root: Node, base_dir: Path = Path("."), sha256: str = "") -> Campaign:
    """Validate a parsed campaign document (see :func:`load_campaign`).

    Parameters
    ----------
    root : formats.yamlio.Node, the parsed document (its file names the errors).
    base_dir : Path, directory the ``base:`` and ``missions:`` paths are relative to
        (default ".").
    sha256 : str, hex digest recorded as ``Campaign.sha256`` (default "").

    Returns
    -------
    Campaign.

    Raises
    ------
    InputError
        For anything wrong, naming the file and the key path.
    """
    from campaign.methods import METHODS

    keys = root.mapping(required=("name", "encounters", "methods"),
                        optional=("base", "seeds", "duration_s", "route_m", "vehicle_defaults",
                                  "models"))
    name = keys["name"].string()
    duration = keys["duration_s"].number(positive=True) if "duration_s" in keys else DEFAULT_DURATION_S
    route_m = keys["route_m"].number(lo=20.0, hi=10000.0) if "route_m" in keys else DEFAULT_ROUTE_M

    methods: list[str] = []
    for n in keys["methods"].seq(min_len=1):
        m = n.string(choices=list(METHODS))
        if m in methods:
            raise n.fail(f"method {m!r} is listed twice")
        methods.append(m)

    seeds: list[int] = []
    if "seeds" in keys:
        for n in keys["seeds"].seq(min_len=1):
            s = n.integer(nonneg=True)
            if s in seeds:
                raise n.fail(f"seed {s} is listed twice")
            seeds.append(s)
    else:
        seeds = [0]

    models = _models(keys["models"]) if "models" in keys else DEFAULT_MODELS

    from campaign import adapters

    if "base" in keys:
        bnode = keys["base"]
        bpath = base_dir / _path_text(bnode)
        if not bpath.is_file():
            raise bnode.fail(f"mission file not found: {bpath}")
        base = adapters.load_mission(bpath)
        base_source = str(bpath)
    else:
        base = adapters.default_base(route_m)
        base_source = f"<paper fleet in open water, {route_m:g} m route>"

    vehicle_defaults = _vehicle_defaults(keys["vehicle_defaults"]) if "vehicle_defaults" in keys else {}

    encounters: list[Any] = []
    for n in keys["encounters"].seq(min_len=1):
        encounters.append(_parse_generator(n, base_dir, duration))
    _check_unique_ids(keys["encounters"], encounters)
    return Campaign(name=name, source=root.file, sha256=sha256, base=base, base_source=base_source,
                    route_m=route_m, duration_s=duration, encounters=tuple(encounters),
                    methods=tuple(methods), seeds=tuple(seeds), vehicle_defaults=vehicle_defaults,
                    models=models)


def model_names() -> tuple[str, ...]:
    """The allowed ``models`` entries: "point" and formats.hull.BUILTIN_HULLS.

    Returns
    -------
    tuple of str.
    """
    from formats.hull import BUILTIN_HULLS

    return ("point",) + tuple(BUILTIN_HULLS)


def _models(node: Node) -> tuple[str, ...]:
    """``models:``: a non-empty list of :func:`model_names`, each once."""
    allowed = model_names()
    out: list[str] = []
    for n in node.seq(min_len=1):
        m = n.string(choices=list(allowed))
        if m in out:
            raise n.fail(f"model {m!r} is listed twice")
        out.append(m)
    return tuple(out)


def _vehicle_defaults(node: Node) -> dict[str, float]:
    keys = node.mapping(optional=tuple(VEHICLE_DEFAULT_KEYS))
    out: dict[str, float] = {}
    for k, n in keys.items():
        zero_ok, hi = VEHICLE_DEFAULT_KEYS[k]
        out[k] = n.number(nonneg=zero_ok, positive=not zero_ok, hi=hi)
    return out


# ----------------------------------------------------------------------------- generators

def _parse_generator(node: Node, base_dir: Path, duration: float) -> Any:
    kinds = ("standard", "random", "missions")
    if not isinstance(node.value, dict) or len(node.value) != 1:
        raise node.fail(f"an encounter generator is a mapping with exactly one key: {', '.join(kinds)}")
    (kind,) = node.value.keys()
    if kind not in kinds:
        raise node.child(kind, None).fail(f"unknown generator (allowed: {', '.join(kinds)})")
    body = node.child(kind, node.value[kind])
    if kind == "standard":
        return _parse_imazu(body, duration)
    if kind == "random":
        return _parse_random(body, duration)
    return _parse_missions(body, base_dir)


def _duration(keys: dict[str, Node], default: float) -> tuple[float | None, float]:
    if "duration_s" in keys:
        d = keys["duration_s"].number(positive=True)
        return d, d
    return None, default


def _parse_imazu(body: Node, duration: float) -> ImazuSpec:
    if isinstance(body.value, str):
        body.string(choices=["imazu"])
        return ImazuSpec(where=body.path)
    keys = body.mapping(required=("set",), optional=("situations", "t_ca", "spawn_lead_s", "duration_s",
                                                     "seed", "repeat", "label") + DISTURBANCE_KEYS)
    keys["set"].string(choices=["imazu"])
    dur, eff = _duration(keys, duration)
    situations = IMAZU_SITUATIONS
    if "situations" in keys:
        sel: list[int] = []
        for n in keys["situations"].seq(min_len=1):
            s = n.integer()
            if s not in IMAZU_SITUATIONS:
                raise n.fail(f"Imazu situations are numbered 1 to 22, got {s}")
            if s in sel:
                raise n.fail(f"situation {s} is listed twice")
            sel.append(s)
        situations = tuple(sel)
    t_ca = keys["t_ca"].number(positive=True) if "t_ca" in keys else DEFAULT_IMAZU_T_CA_S
    if t_ca >= eff:
        raise (keys["t_ca"] if "t_ca" in keys else body).fail(
            f"closest approach t_ca {t_ca:g} s must be before the end of the run ({eff:g} s)")
    lead = keys["spawn_lead_s"].number(positive=True) if "spawn_lead_s" in keys else DEFAULT_SPAWN_LEAD_S
    dist = _parse_disturbances(keys)
    seed = keys["seed"].integer(nonneg=True) if "seed" in keys else 0
    repeat = 1
    if "repeat" in keys:
        repeat = keys["repeat"].integer()
        if not 1 <= repeat <= MAX_IMAZU_REPEAT:
            raise keys["repeat"].fail(f"must be 1 to {MAX_IMAZU_REPEAT}, got {repeat}")
        if repeat > 1 and not dist.present:
            raise keys["repeat"].fail("copies need a disturbance axis to draw (current, gust, delay_s, "
                                      "loss or burst): without one they are the same encounter")
    label = ""
    if "label" in keys:
        label = keys["label"].string()
        if not _LABEL_RE.match(label):
            raise keys["label"].fail(f"expected 1 to 32 characters from A-Z, a-z, 0-9, _, got {label!r}")
    return ImazuSpec(situations=situations, t_ca=t_ca, spawn_lead_s=lead, duration_s=dur,
                     disturbances=dist, seed=seed, repeat=repeat, label=label, where=body.path)


def _parse_disturbances(keys: dict[str, Node]) -> Disturbances:
    """The disturbance axes of a generator's keys (absent keys: None)."""
    def rng(k: str, **kw: Any) -> tuple[float, float] | None:
        return _range(keys[k], **kw) if k in keys else None

    burst = None
    if "burst" in keys:
        b = keys["burst"].mapping(required=("p_good_bad", "p_bad_good", "loss_bad"))
        burst = (_range(b["p_good_bad"], nonneg=True, hi=1.0), _range(b["p_bad_good"], nonneg=True, hi=1.0),
                 _range(b["loss_bad"], nonneg=True, hi=1.0))
    return Disturbances(current=rng("current", nonneg=True, hi=MAX_CURRENT_MPS),
                        gust=rng("gust", nonneg=True, hi=MAX_GUST_N),
                        delay_s=rng("delay_s", nonneg=True, hi=MAX_DELAY_S),
                        loss=rng("loss", nonneg=True, hi=1.0), burst=burst)


def _range(node: Node, *, integer: bool = False, positive: bool = False, nonneg: bool = False,
           hi: float | None = None) -> tuple[Any, Any]:
    items = node.seq()
    if len(items) != 2:
        raise node.fail(f"expected a range [low, high], got {len(items)} values")
    lo_: float
    hi_: float
    if integer:
        lo_, hi_ = (n.integer(nonneg=True) for n in items)
    else:
        lo_, hi_ = (n.number(positive=positive, nonneg=nonneg, hi=hi) for n in items)
    if lo_ > hi_:
        raise node.fail(f"low {lo_:g} must be <= high {hi_:g}")
    return (lo_, hi_)


def _parse_random(body: Node, duration: float) -> RandomSpec:
    keys = body.mapping(required=("count", "seed"),
                        optional=("uos", "speed", "radius", "noise", "faults", "islands", "t_ca",
                                  "fault_t", "island_radius", "spawn_lead_s", "duration_s")
                        + DISTURBANCE_KEYS)
    count = keys["count"].integer()
    if count < 1:
        raise keys["count"].fail(f"must be >= 1, got {count}")
    if count > 1_000_000:
        raise keys["count"].fail(f"must be <= 1000000, got {count}")
    seed = keys["seed"].integer(nonneg=True)
    dur, eff = _duration(keys, duration)
    d = DEFAULT_RANDOM
    uos = _range(keys["uos"], integer=True) if "uos" in keys else d["uos"]
    if uos[1] > 50:
        raise keys["uos"].fail(f"at most 50 UOs per encounter, got {uos[1]}")
    speed = _range(keys["speed"], positive=True, hi=50.0) if "speed" in keys else d["speed"]
    radius = _range(keys["radius"], positive=True, hi=20.0) if "radius" in keys else d["radius"]
    noise = _range(keys["noise"], nonneg=True, hi=10.0) if "noise" in keys else d["noise"]
    t_ca = _range(keys["t_ca"], positive=True) if "t_ca" in keys else d["t_ca"]
    if t_ca[1] >= eff:
        raise (keys["t_ca"] if "t_ca" in keys else body).fail(
            f"closest approach times (up to {t_ca[1]:g} s) must be before the end of the run ({eff:g} s)")
    fault_t = _range(keys["fault_t"], nonneg=True) if "fault_t" in keys else (0.1 * eff, 0.5 * eff)
    if fault_t[1] >= eff:
        raise keys["fault_t"].fail(
            f"fault times (up to {fault_t[1]:g} s) must be before the end of the run ({eff:g} s)")
    island_r = (_range(keys["island_radius"], positive=True, hi=50.0) if "island_radius" in keys
                else d["island_radius"])
    faults = keys["faults"].number(lo=0.0, hi=1.0) if "faults" in keys else 0.0
    islands = keys["islands"].number(lo=0.0, hi=1.0) if "islands" in keys else 0.0
    lead = keys["spawn_lead_s"].number(positive=True) if "spawn_lead_s" in keys else DEFAULT_SPAWN_LEAD_S
    return RandomSpec(count=count, seed=seed, uos=uos, speed=speed, radius=radius, noise=noise,
                      t_ca=t_ca, fault_t=fault_t, island_radius=island_r, faults=faults,
                      islands=islands, spawn_lead_s=lead, duration_s=dur,
                      disturbances=_parse_disturbances(keys), where=body.path)


def _parse_missions(body: Node, base_dir: Path) -> MissionsSpec:
    from campaign import adapters

    patterns: list[str] = []
    found: list[tuple[str, str, Any]] = []
    seen_files: set[str] = set()
    for n in body.seq(min_len=1):
        pat = _path_text(n)
        full = str(base_dir / pat)
        files = sorted(glob.glob(full))
        files = [f for f in files if Path(f).is_file()]
        if not files:
            raise n.fail(f"no mission file matches {full}")
        patterns.append(pat)
        for f in files:
            key = str(Path(f).resolve())
            if key in seen_files:
                continue
            seen_files.add(key)
            found.append((encounter_id_for_mission(f), f, adapters.load_mission(f)))
    return MissionsSpec(patterns=tuple(patterns), missions=tuple(found), where=body.path)


def _path_text(node: Node) -> str:
    text = node.string()
    if "\x00" in text or not text.isprintable():
        raise node.fail("expected a file path or glob (printable text)")
    return text


def encounter_id_for_mission(path: str | Path) -> str:
    """``mission-<file stem>`` with every run of characters outside [A-Za-z0-9_-] replaced by '_'.

    Parameters
    ----------
    path : str or Path, a mission file.

    Returns
    -------
    str, the encounter id.
    """
    return "mission-" + _NAME_RE.sub("_", Path(path).stem)


def imazu_id(situation: int, label: str = "", copy: int | None = None) -> str:
    """``imazu-01`` .. ``imazu-22``; ``imazu-<label>-05`` with a label; ``-r<copy, 3 digits>``
    appended for a copy of a repeated situation.

    Parameters
    ----------
    situation : int, Imazu situation number (1..22).
    label : str, the generator's label (default "": none).
    copy : int or None, copy index of a repeated situation (default None: not repeated).

    Returns
    -------
    str, the encounter id.
    """
    head = f"imazu-{label}-" if label else "imazu-"
    tail = "" if copy is None else f"-r{int(copy):03d}"
    return f"{head}{int(situation):02d}{tail}"


def random_id(seed: int, index: int) -> str:
    """``random-s<seed>-<index, 5 digits>``: stable when ``count`` changes.

    Parameters
    ----------
    seed : int, the random generator's seed.
    index : int, the encounter's index in that generator.

    Returns
    -------
    str, the encounter id.
    """
    return f"random-s{int(seed)}-{int(index):05d}"


def _check_unique_ids(node: Node, gens: list[Any]) -> None:
    seen: dict[str, int] = {}
    for k, g in enumerate(gens):
        if isinstance(g, ImazuSpec):
            ids = [e[2] for e in g.encounter_ids()]
        elif isinstance(g, RandomSpec):
            ids = [random_id(g.seed, 0)]          # ids of one random generator share its seed
        else:
            ids = [e[0] for e in g.missions]
        for i in ids:
            if i in seen:
                raise node.child(k, None).fail(
                    f"encounter {i!r} is also produced by encounters[{seen[i]}] (give random "
                    f"generators different seeds, mission files different names)")
            seen[i] = k
