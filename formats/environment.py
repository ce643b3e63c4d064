"""The mission's world (docs/formats.md): ``environment:`` (currents, wind and gusts) and
``comms:`` (the radio channel between the vehicles) — typed, frozen, validated.

Parses once at the edge; no simulation here (executor/sim/environment.py and
executor/level2/channel.py run the models).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formats.errors import InputError
from formats.yamlio import Node

Point = tuple[float, float]

#: The analytic current fields and the grid (docs/formats.md "environment").
FIELD_KINDS = ("canal_jet", "shear", "vortex", "grid")
JITTER_KINDS = ("uniform", "normal")
#: Default propagation horizon of a neighbour's last message [s].
DEFAULT_HORIZON_S = 1.0
#: Default silence after which a link is down [s].
DEFAULT_TIMEOUT_S = 2.0
#: Default gust time constant [s].
DEFAULT_GUST_TAU_S = 5.0
#: Default time constant of the current's Gauss-Markov variation [s].
DEFAULT_VARIATION_TAU_S = 20.0
#: Most grid nodes a current file may hold.
MAX_GRID_NODES = 4_000_000


@dataclass(frozen=True)
class CurrentField:
    """A spatial current field added to the uniform velocity.

    kind : one of :data:`FIELD_KINDS`. canal_jet: speed ``peak_mps`` exp(-(n / width_m)^2)
    along ``direction_deg``, n the lateral offset from the line through ``center``; shear:
    velocity along ``direction_deg`` = ``rate_per_s`` * n; vortex: a counter-clockwise
    Rankine vortex at ``center``, tangential speed ``peak_mps`` at ``core_m``; grid: nodes
    ``x`` (nx,), ``y`` (ny,), velocities ``vx``, ``vy`` (ny, nx) [m/s] from ``file``,
    bilinear inside, held at the nearest edge outside.
    """

    kind: str
    center: Point = (0.0, 0.0)
    direction_deg: float = 0.0
    peak_mps: float = 0.0
    width_m: float = 1.0
    rate_per_s: float = 0.0
    core_m: float = 1.0
    file: str = ""
    x: np.ndarray = field(default_factory=lambda: np.zeros(0), compare=False, repr=False)
    y: np.ndarray = field(default_factory=lambda: np.zeros(0), compare=False, repr=False)
    vx: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), compare=False, repr=False)
    vy: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), compare=False, repr=False)

    def echo(self) -> dict:
        """The field's keys as summary.json echoes them.

        Returns
        -------
        dict of the kind and its parameters (a grid: its file and node counts).
        """
        if self.kind == "grid":
            return {"kind": "grid", "file": self.file, "nx": int(self.x.size),
                    "ny": int(self.y.size)}
        out: dict[str, Any] = {"kind": self.kind, "center": list(self.center)}
        if self.kind in ("canal_jet", "shear"):
            out["direction_deg"] = self.direction_deg
        if self.kind == "canal_jet":
            out.update(peak_mps=self.peak_mps, width_m=self.width_m)
        elif self.kind == "shear":
            out["rate_per_s"] = self.rate_per_s
        else:
            out.update(peak_mps=self.peak_mps, core_m=self.core_m)
        return out


@dataclass(frozen=True)
class Current:
    """The water's velocity: uniform ``velocity`` [m/s] plus an optional ``field``, plus a
    spatially uniform first-order Gauss-Markov variation of standard deviation
    ``sigma_mps`` [m/s] per axis and time constant ``tau_s`` [s] (``sigma_mps`` 0: none)."""

    velocity: Point = (0.0, 0.0)
    field: CurrentField | None = None
    sigma_mps: float = 0.0
    tau_s: float = DEFAULT_VARIATION_TAU_S

    def echo(self) -> dict:
        """The current's keys as summary.json echoes them.

        Returns
        -------
        dict: velocity, field (or None), variation (or None).
        """
        return {"velocity": list(self.velocity),
                "field": self.field.echo() if self.field is not None else None,
                "variation": ({"sigma_mps": self.sigma_mps, "tau_s": self.tau_s}
                              if self.sigma_mps > 0 else None)}


@dataclass(frozen=True)
class Wind:
    """Wind on every vehicle: mean force ``force_n`` [N] plus a per-vehicle first-order
    Gauss-Markov gust of standard deviation ``gust_sigma_n`` [N] per axis and time constant
    ``gust_tau_s`` [s]."""

    force_n: Point = (0.0, 0.0)
    gust_sigma_n: float = 0.0
    gust_tau_s: float = DEFAULT_GUST_TAU_S

    def echo(self) -> dict:
        """The wind's keys as summary.json echoes them.

        Returns
        -------
        dict: force_n, gust_sigma_n, gust_tau_s.
        """
        return {"force_n": list(self.force_n), "gust_sigma_n": self.gust_sigma_n,
                "gust_tau_s": self.gust_tau_s}


@dataclass(frozen=True)
class Environment:
    """``environment:`` of a mission: the current and the wind (each None when absent)."""

    current: Current | None = None
    wind: Wind | None = None

    def echo(self) -> dict:
        """The environment as summary.json echoes it.

        Returns
        -------
        dict: current, wind (each None when absent).
        """
        return {"current": self.current.echo() if self.current is not None else None,
                "wind": self.wind.echo() if self.wind is not None else None}


@dataclass(frozen=True)
class Burst:
    """A Gilbert-Elliott channel per directed link: per message, good -> bad with
    ``p_good_bad``, bad -> good with ``p_bad_good``; loss ``loss_good`` / ``loss_bad`` in
    each state."""

    p_good_bad: float
    p_bad_good: float
    loss_bad: float
    loss_good: float = 0.0


@dataclass(frozen=True)
class Comms:
    """``comms:`` of a mission: how neighbour states cross the radio (docs/formats.md).

    rate_hz : broadcast rate [Hz] (None: every control step). delay_s : constant latency
    [s]; jitter_kind / jitter_s : "uniform" (width [s], added in [0, width]) or "normal"
    (sigma [s], |N(0, sigma)| added), "" for none; reorder : a later message may arrive
    first; loss : Bernoulli loss per message; burst : Gilbert-Elliott channel or None;
    range_exponent : loss (d / comm_range)^exponent (None: no range loss); timeout_s : the
    silence after which a link is down [s]; horizon_s : how long a neighbour's estimate is
    propagated with its last velocity [s]; links : (a, b, loss) per link "a<->b" whose
    Bernoulli loss replaces ``loss`` (both directions).
    """

    rate_hz: float | None = None
    delay_s: float = 0.0
    jitter_kind: str = ""
    jitter_s: float = 0.0
    reorder: bool = False
    loss: float = 0.0
    burst: Burst | None = None
    range_exponent: float | None = None
    timeout_s: float = DEFAULT_TIMEOUT_S
    horizon_s: float = DEFAULT_HORIZON_S
    links: tuple[tuple[int, int, float], ...] = ()

    def imperfect(self, control_hz: float) -> bool:
        """Whether the channel can delay or lose a message at this control rate.

        Parameters
        ----------
        control_hz : float [Hz], the control rate.

        Returns
        -------
        bool: a latency, a jitter, a loss, bursts, range loss or a broadcast slower than
        the control rate.
        """
        slow = self.rate_hz is not None and self.rate_hz < control_hz - 1e-9
        return bool(self.delay_s > 0 or self.jitter_s > 0 or self.loss > 0
                    or self.burst is not None or self.range_exponent is not None or slow
                    or any(q > 0 for _, _, q in self.links))

    def echo(self) -> dict:
        """The channel as summary.json echoes it.

        Returns
        -------
        dict of every key with its value (defaults filled in).
        """
        return {"rate_hz": self.rate_hz, "delay_s": self.delay_s,
                "jitter": ({"kind": self.jitter_kind, "s": self.jitter_s}
                           if self.jitter_kind else None),
                "reorder": self.reorder, "loss": self.loss,
                "burst": ({"p_good_bad": self.burst.p_good_bad,
                           "p_bad_good": self.burst.p_bad_good,
                           "loss_bad": self.burst.loss_bad, "loss_good": self.burst.loss_good}
                          if self.burst is not None else None),
                "range_loss": ({"exponent": self.range_exponent}
                               if self.range_exponent is not None else None),
                "timeout_s": self.timeout_s, "horizon_s": self.horizon_s,
                "links": {f"{a}<->{b}": q for a, b, q in self.links} or None}


# --------------------------------------------------------------------------- parsing

def _prob(node: Node) -> float:
    return node.number(lo=0.0, hi=1.0)


def parse_environment(node: Node, base_dir: Path = Path(".")) -> Environment:
    """Validate ``environment:``.

    Parameters
    ----------
    node : Node of the ``environment`` mapping.
    base_dir : Path a grid file name is relative to (the mission file's folder).

    Returns
    -------
    Environment.

    Raises
    ------
    InputError
        For an unknown key or kind, a negative or non-finite rate, a missing or malformed
        grid file, naming the file and key path.
    """
    keys = node.mapping(optional=("current", "wind"))
    current = _parse_current(keys["current"], base_dir) if "current" in keys else None
    wind = None
    if "wind" in keys:
        w = keys["wind"].mapping(optional=("force_n", "gust_sigma_n", "gust_tau_s"))
        wind = Wind(force_n=tuple(w["force_n"].point(2)) if "force_n" in w else (0.0, 0.0),  # type: ignore[arg-type]
                    gust_sigma_n=w["gust_sigma_n"].number(nonneg=True) if "gust_sigma_n" in w else 0.0,
                    gust_tau_s=w["gust_tau_s"].number(positive=True) if "gust_tau_s" in w
                    else DEFAULT_GUST_TAU_S)
    return Environment(current=current, wind=wind)


def _parse_current(node: Node, base_dir: Path) -> Current:
    keys = node.mapping(optional=("velocity", "field", "variation"))
    vel = tuple(keys["velocity"].point(2)) if "velocity" in keys else (0.0, 0.0)
    fld = _parse_field(keys["field"], base_dir) if "field" in keys else None
    sigma, tau = 0.0, DEFAULT_VARIATION_TAU_S
    if "variation" in keys:
        v = keys["variation"].mapping(required=("sigma_mps",), optional=("tau_s",))
        sigma = v["sigma_mps"].number(nonneg=True)
        tau = v["tau_s"].number(positive=True) if "tau_s" in v else DEFAULT_VARIATION_TAU_S
    return Current(velocity=vel, field=fld, sigma_mps=sigma, tau_s=tau)  # type: ignore[arg-type]


def _parse_field(node: Node, base_dir: Path) -> CurrentField:
    kind = node.kind(FIELD_KINDS)
    if kind == "grid":
        keys = node.mapping(required=("kind", "file"))
        return _load_grid(keys["file"], base_dir)
    if kind == "canal_jet":
        keys = node.mapping(required=("kind", "peak_mps", "width_m"),
                            optional=("center", "direction_deg"))
        return CurrentField(kind=kind, center=_center(keys), direction_deg=_dir(keys),
                            peak_mps=keys["peak_mps"].number(),
                            width_m=keys["width_m"].number(positive=True))
    if kind == "shear":
        keys = node.mapping(required=("kind", "rate_per_s"), optional=("center", "direction_deg"))
        return CurrentField(kind=kind, center=_center(keys), direction_deg=_dir(keys),
                            rate_per_s=keys["rate_per_s"].number())
    keys = node.mapping(required=("kind", "peak_mps", "core_m"), optional=("center",))
    return CurrentField(kind=kind, center=_center(keys), peak_mps=keys["peak_mps"].number(),
                        core_m=keys["core_m"].number(positive=True))


def _center(keys: dict[str, Node]) -> Point:
    return tuple(keys["center"].point(2)) if "center" in keys else (0.0, 0.0)  # type: ignore[return-value]


def _dir(keys: dict[str, Node]) -> float:
    return keys["direction_deg"].number() if "direction_deg" in keys else 0.0


def _load_grid(node: Node, base_dir: Path) -> CurrentField:
    """A current grid file (CSV or NPZ, docs/formats.md)."""
    name = node.string()
    path = base_dir / name
    if not path.is_file():
        raise node.fail(f"current grid file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        x, y, vx, vy = _grid_csv(path, node)
    elif suffix == ".npz":
        x, y, vx, vy = _grid_npz(path, node)
    else:
        raise node.fail(f"a current grid is a .csv or .npz file, got {path.name!r}")
    for a, nm in ((x, "x"), (y, "y")):
        if a.size < 2:
            raise node.fail(f"{path.name}: {nm} needs at least 2 grid nodes, got {a.size}")
        if not np.all(np.diff(a) > 0):
            raise node.fail(f"{path.name}: {nm} must be strictly increasing")
    for a, nm in ((vx, "vx"), (vy, "vy")):
        if a.shape != (y.size, x.size):
            raise node.fail(f"{path.name}: {nm} has shape {a.shape}, expected (ny, nx) = "
                            f"({y.size}, {x.size})")
    for a, nm in ((x, "x"), (y, "y"), (vx, "vx"), (vy, "vy")):
        if not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1e12):
            raise node.fail(f"{path.name}: {nm} holds a non-finite or huge value")
    return CurrentField(kind="grid", file=name, x=x, y=y, vx=vx, vy=vy)


def _grid_npz(path: Path, node: Node) -> tuple[np.ndarray, ...]:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ("x", "y", "vx", "vy") if k not in z.files]
            if missing:
                raise node.fail(f"{path.name}: missing array(s) {', '.join(missing)}")
            arrs = [np.asarray(z[k]) for k in ("x", "y", "vx", "vy")]
    except InputError:
        raise
    except Exception as exc:  # a damaged archive: one line, no traceback
        raise node.fail(f"{path.name}: not a readable .npz file ({type(exc).__name__})") from None
    out = []
    for a, nm in zip(arrs, ("x", "y", "vx", "vy")):
        if a.dtype.kind not in "iuf":
            raise node.fail(f"{path.name}: {nm} must be numeric, got dtype {a.dtype}")
        if a.size > MAX_GRID_NODES:
            raise node.fail(f"{path.name}: {nm} has more than {MAX_GRID_NODES} values")
        out.append(a.astype(float))
    x, y, vx, vy = out
    if x.ndim != 1 or y.ndim != 1:
        raise node.fail(f"{path.name}: x and y must be 1-d arrays")
    return x, y, vx, vy


def _grid_csv(path: Path, node: Node) -> tuple[np.ndarray, ...]:
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise node.fail(f"{path.name}: not a readable CSV file ({type(exc).__name__})") from None
    if not rows or [c.strip() for c in rows[0]] != ["x", "y", "vx", "vy"]:
        raise node.fail(f"{path.name}: the first line must be the header x,y,vx,vy")
    data = []
    for k, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        if len(r) != 4:
            raise node.fail(f"{path.name}: line {k}: expected 4 values, got {len(r)}")
        try:
            vals = [float(c) for c in r]
        except ValueError:
            raise node.fail(f"{path.name}: line {k}: not a number") from None
        if not all(math.isfinite(v) for v in vals):
            raise node.fail(f"{path.name}: line {k}: non-finite value")
        data.append(vals)
        if len(data) > MAX_GRID_NODES:
            raise node.fail(f"{path.name}: more than {MAX_GRID_NODES} nodes")
    if not data:
        raise node.fail(f"{path.name}: no grid nodes")
    a = np.asarray(data)
    x, y = np.unique(a[:, 0]), np.unique(a[:, 1])
    if x.size * y.size != len(a):
        raise node.fail(f"{path.name}: {len(a)} nodes do not form a regular grid "
                        f"({x.size} x values, {y.size} y values)")
    ix, iy = np.searchsorted(x, a[:, 0]), np.searchsorted(y, a[:, 1])
    vx = np.full((y.size, x.size), np.nan)
    vy = np.full((y.size, x.size), np.nan)
    vx[iy, ix], vy[iy, ix] = a[:, 2], a[:, 3]
    if np.isnan(vx).any():
        raise node.fail(f"{path.name}: a grid node appears twice (and another is missing)")
    return x, y, vx, vy


def parse_comms(node: Node, ids: tuple[int, ...] = ()) -> Comms:
    """Validate ``comms:``.

    Parameters
    ----------
    node : Node of the ``comms`` mapping.
    ids : the mission's vehicle ids (the ``links`` keys must name two of them).

    Returns
    -------
    Comms.

    Raises
    ------
    InputError
        For an unknown key or kind, a negative or non-finite rate, a probability outside
        [0, 1], naming the file and key path.
    """
    keys = node.mapping(optional=("rate_hz", "delay_s", "jitter", "reorder", "loss", "burst",
                                  "range_loss", "timeout_s", "horizon_s", "links"))
    links: list[tuple[int, int, float]] = []
    if "links" in keys:
        from formats.mission import parse_link

        for name, ln in keys["links"].items():
            a, b = parse_link(name, ln, ids, two_way=True, where=" as key")
            links.append((a, b, _prob(ln.mapping(required=("loss",))["loss"])))
    jk, js = "", 0.0
    if "jitter" in keys:
        jn = keys["jitter"]
        jk = jn.kind(JITTER_KINDS)
        par = "width_s" if jk == "uniform" else "sigma_s"
        js = jn.mapping(required=("kind", par))[par].number(nonneg=True, hi=60.0)
    burst = None
    if "burst" in keys:
        bk = keys["burst"].mapping(required=("p_good_bad", "p_bad_good", "loss_bad"),
                                   optional=("loss_good",))
        burst = Burst(p_good_bad=_prob(bk["p_good_bad"]), p_bad_good=_prob(bk["p_bad_good"]),
                      loss_bad=_prob(bk["loss_bad"]),
                      loss_good=_prob(bk["loss_good"]) if "loss_good" in bk else 0.0)
    rexp = None
    if "range_loss" in keys:
        r = keys["range_loss"].mapping(optional=("exponent",))
        rexp = r["exponent"].number(positive=True) if "exponent" in r else 2.0
    reorder = keys["reorder"].boolean() if "reorder" in keys else False
    return Comms(
        rate_hz=keys["rate_hz"].number(positive=True) if "rate_hz" in keys else None,
        delay_s=keys["delay_s"].number(nonneg=True, hi=60.0) if "delay_s" in keys else 0.0,
        jitter_kind=jk, jitter_s=js, reorder=reorder,
        loss=_prob(keys["loss"]) if "loss" in keys else 0.0, burst=burst, range_exponent=rexp,
        timeout_s=keys["timeout_s"].number(positive=True) if "timeout_s" in keys else DEFAULT_TIMEOUT_S,
        horizon_s=keys["horizon_s"].number(nonneg=True) if "horizon_s" in keys else DEFAULT_HORIZON_S,
        links=tuple(links))
