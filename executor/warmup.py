"""Compiled kernels, ready before first use.

numba compiles each kernel on its first call and keeps the machine code in its on-disk
cache (``cache=True``: a ``__pycache__`` beside the sources, or numba's user cache when
that is read-only). Compiling all of Level 2 takes about a minute on two cores, so
:func:`warm` runs short built-in scenes through the production runtime — every kernel is
then called with the argument types a real run uses — and later processes load the cache.
``make venv`` runs it once; ``formca warmup`` runs it by hand. :func:`is_warm` tells
whether it has run for the installed sources and its cache files are still on disk
(otherwise the CLI says, in one line, that kernels compile once).

The scenes cover: Level 2 off and on; the predictive, paper, ORCA, CBF and no-avoidance
policies; map obstacles beside the route (side-steps, squeezes, evasion against the map);
a fast head-on UO (the last-resort evasion); sensor noise (the tracker); faults (runaway,
breakdown, leave, join, link down); currents, wind and a lossy, delayed radio; and a
100-vehicle fleet among 50 UOs (the grid pair search). tests/executor/test_exec_warmup.py
checks that a warmed process compiles nothing.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

#: Modules holding formca's compiled kernels.
KERNEL_MODULES = (
    "executor.packing",
    "executor.control.kernels",
    "executor.control.graph_kernels",
    "executor.sim.kernels",
    "executor.level2.kernels",
    "executor.level2.evasion_kernels",
    "executor.level2.obstacle_kernels",
    "executor.sim.environment",
    "executor.level2.channel",
    "executor.vehicles.vessel",
)


def kernels() -> Iterator[tuple[str, Any]]:
    """Every kernel defined in :data:`KERNEL_MODULES` (importing those modules).

    Yields
    ------
    name : str, the kernel's qualified name ("module.function").
    dispatcher : numba CPUDispatcher, the kernel.
    """
    from numba.core.registry import CPUDispatcher

    for mn in KERNEL_MODULES:
        mod = importlib.import_module(mn)
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mn:
                yield f"{mn}.{name}", obj


def _digest() -> str:
    """What the compiled code depends on: the kernel sources (their bytes, and the size and
    modification time numba's cache index checks), numba, Python, the CPU type."""
    import platform
    import sys

    import numba

    h = hashlib.sha256(f"{numba.__version__} {sys.version} {platform.machine()}".encode())
    for mn in KERNEL_MODULES:
        spec = importlib.util.find_spec(mn)
        if spec is not None and spec.origin:
            src = Path(spec.origin)
            st = src.stat()
            h.update(src.read_bytes())
            h.update(f"{st.st_size} {st.st_mtime}".encode())
    return h.hexdigest()


def stamp_path() -> Path:
    """The file :func:`warm` writes when done.

    Returns
    -------
    Path, formca-warm.txt in numba's cache directory of the Level 2 kernels (beside the
    sources, or numba's user cache when they are read-only).
    """
    from executor.level2 import kernels as k

    cache: Any = k._any_pair._cache  # type: ignore[attr-defined]  # numba's per-kernel cache
    return Path(cache._cache_path) / "formca-warm.txt"


def cache_files() -> list[Path]:
    """The on-disk cache files of every kernel compiled so far.

    Returns
    -------
    list of Path, per kernel with a cache index: the index (``.nbi``), then its machine code
    files (``.nbc``, one per signature, sorted).
    """
    out: list[Path] = []
    for _, d in kernels():
        index = Path(d._cache._cache_file._index_path)  # numba's per-kernel cache index
        if index.exists():
            out.append(index)
            out += sorted(index.parent.glob(index.stem + ".*.nbc"))
    return out


def signatures() -> dict[str, list[str]]:
    """The signatures this process compiled or loaded, of the kernels used so far only.

    Returns
    -------
    dict qualified kernel name -> sorted list of str, its signatures.
    """
    return {n: sorted(str(s) for s in d.signatures) for n, d in kernels() if d.signatures}


def read_stamp() -> dict[str, Any] | None:
    """What the last :func:`warm` recorded.

    Returns
    -------
    dict with "digest", "files" and "signatures", or None when there is no readable stamp.
    """
    try:
        stamp = json.loads(stamp_path().read_text())
    except (OSError, AttributeError, ValueError):
        return None
    return stamp if isinstance(stamp, dict) else None


def is_warm() -> bool:
    """Whether the kernels are warm.

    Returns
    -------
    bool, True when :func:`warm` has run for these kernel sources and this numba / Python,
    and every cache file it left is still there (a cleared cache is not warm).
    """
    stamp = read_stamp()
    if stamp is None or stamp.get("digest") != _digest() or not stamp.get("files"):
        return False
    return all(Path(f).is_file() for f in stamp["files"])


def cache_misses() -> int:
    """Kernel compilations this process did not load from the cache.

    Returns
    -------
    int, the count over every kernel and signature.
    """
    return sum(sum(d._cache_misses.values()) for _, d in kernels())


# ------------------------------------------------------------------------- the scenes

def _fleet(n: int, rows: int = 1, spacing: float = 4.0):
    """Ids 1..n in ``rows`` rows abreast (x forward, y left), vehicle 1 the RV, a
    leader-follower star."""
    ids = list(range(1, n + 1))
    cols = -(-n // rows)
    ref = {i: (-spacing * (k // cols), spacing * ((cols - 1) / 2.0 - k % cols))
           for k, i in enumerate(ids)}
    return ids, ref, tuple((1, i) for i in ids if i != 1)


def _scene(name: str, n: int, *, rows=1, spacing=4.0, obstacles=(), uos=(), faults=(),
           avoidance="predictive", noise=0.0, duration=12.0, length=80.0, half=40.0):
    """(mission, schedule) of ``n`` vehicles on a straight route of ``length`` [m], the RV
    (vehicle 1) from (0, 0), the others to its right; ``uos`` are (t_spawn, position,
    velocity) triples."""
    from formats.maps import Map
    from formats.mission import Formation, Mission, UOSpec, VehicleSpec
    from formats.schedule import Schedule, Segment, Validation

    ids, ref, edges = _fleet(n, rows, spacing)
    mp = Map(name, (-half, -half, length + half, half), (0.0, 0.0), (length, 0.0),
             obstacles=tuple(obstacles))
    mission = Mission(name=name, map=mp, vehicles=tuple(VehicleSpec(id=i) for i in ids),
                      formation=Formation(ref, edges, 1), duration_s=duration,
                      uos=tuple(UOSpec(id=1000 + k, t_spawn=t, radius=0.5, position=p,
                                       velocity=v) for k, (t, p, v) in enumerate(uos)),
                      faults=tuple(faults), avoidance=avoidance, sensor_noise_m=noise)
    sch = Schedule(name, "", ((0.0, 0.0), (length, 0.0)), length,
                   (Segment(0.0, length, "reference", ref),), Validation(True, 0.0))
    return mission, sch


def _disturbed(mission, schedule):
    """The scene with every environment and channel model on, and a drifting UO."""
    from dataclasses import replace

    from formats.environment import Burst, Comms, Current, CurrentField, Environment, Wind

    env = Environment(current=Current(velocity=(0.2, 0.1),
                                      field=CurrentField(kind="canal_jet", peak_mps=0.3,
                                                         width_m=10.0),
                                      sigma_mps=0.05, tau_s=10.0),
                      wind=Wind(force_n=(1.0, 0.0), gust_sigma_n=1.0, gust_tau_s=2.0))
    comms = Comms(delay_s=0.1, jitter_kind="normal", jitter_s=0.02, loss=0.1,
                  burst=Burst(0.05, 0.3, 0.9), range_exponent=2.0, timeout_s=1.0)
    return replace(mission, environment=env, comms=comms,
                   vehicles=tuple(replace(v, water_drag_per_s=0.2) for v in mission.vehicles),
                   uos=tuple(replace(u, drifting=True) for u in mission.uos)), schedule


def _vessel_evasion(hull) -> None:
    """Compile the vessel evasion's kernels (executor/level2/vessel_evasion.py) on a tiny
    case: a scene need not set the evasion off."""
    import numpy as np

    from executor.level2.vessel_evasion import evade_vessels
    from executor.vehicles import vessel

    P = vessel.hull_params(hull)[None]
    G = vessel.autopilot_gains(hull, hull.max_speed_mps)[None]
    Minv = np.linalg.inv(vessel.mass_matrix(P[0]))[None]
    one, zero = np.ones(1), np.zeros(1)
    i0, i1, i2, i3 = (np.zeros(1, np.int64) for _ in range(4))
    evade_vessels(np.zeros(1, np.int64), np.zeros(1, np.int64), zero, one, np.zeros((1, 2)),
                  np.ones((1, 2)), np.zeros((1, 8)), np.zeros((1, 2)), P, G, Minv,
                  np.zeros((1, 2)), one, one, one, np.zeros(1, bool), np.ones((1, 2)),
                  np.zeros((1, 2)), one, np.array([0, 1]), np.zeros(0, np.int64),
                  np.array([0, 0]), np.zeros((0, 6)), 2, 0.1, 1.0, 0.1, 10.0, np.ones(1, bool),
                  np.zeros((1, 2)), i0, i1, i2, i3, np.zeros((1, 2)))


def _terminal_approach() -> None:
    """Compile the vessels' terminal approach (executor/vehicles/vessel.py
    ``terminal_approach``) on a tiny case: a short scene does not reach its goal."""
    import numpy as np

    from executor.vehicles import vessel

    n = 2
    vessel.terminal_approach(np.arange(n, dtype=np.int64), np.ones((n, 2)), np.zeros((n, 6)),
                             np.zeros(n), np.ones(n, bool), np.ones(n, bool),
                             np.full((n, 2), np.nan), np.zeros(0, np.int64), np.zeros(n, bool),
                             np.full(n, 10.0), np.ones(n), 1.0, 1.0, np.zeros((n, 2)),
                             np.zeros(n, bool), np.zeros(n))


def _vessels(mission, schedule):
    """The scene flown by Otter vessels (executor/vehicles/vessel.py)."""
    from dataclasses import replace

    from executor.vehicles.model import turn_rate_table
    from formats.hull import builtin_hull

    h = builtin_hull("otter")
    turn_rate_table(h, h.max_speed_mps)             # the planner's corner radii
    _vessel_evasion(h)
    _terminal_approach()
    r = h.circumscribed_radius_m
    return replace(mission, vehicles=tuple(
        replace(v, model="otter", hull=h, radius=r, danger_radius=r + 0.5,
                alert_radius=r + 1.5, max_speed=h.max_speed_mps, max_accel=h.max_accel_mps2,
                mass_kg=h.mass_kg, water_drag_per_s=0.0)
        for v in mission.vehicles)), schedule


def scenes() -> list[tuple[str, Callable[[], tuple[Any, Any, str]]]]:
    """The warm-up runs, in order.

    Returns
    -------
    list of (label, builder) : str, the run's name; a callable returning (mission, schedule,
    level2) (formats.mission.Mission, formats.schedule.Schedule, "on" or "off").
    """
    import numpy as np

    from formats.maps import Box, Circle
    from formats.mission import FaultSpec

    # map elements beside the route (side-steps, squeezes and evasions see them); the fleet
    # moves at ~2 m/s along y = 0 (RV), -4, -8, ...: a UO crossing onto vehicle 2, one
    # head-on at the RV, one overtaken by it, one closing on vehicle 4 too fast to side-step
    # (the evasion), two converging on vehicle 3 (a squeeze)
    walls = (Box(center=(20.0, 5.0), size=(12.0, 3.0)), Circle(center=(30.0, -17.0), radius=2.0))
    traffic = ((0.0, (20.0, -18.6), (0.0, 1.5)), (0.0, (60.0, 0.0), (-6.0, 0.0)),
               (0.0, (14.0, 0.0), (0.5, 0.0)), (5.0, (16.3, -12.0), (-6.0, 0.0)),
               (0.0, (26.0, -2.0), (-1.0, -1.0)), (0.0, (26.0, -14.0), (-1.0, 1.0)))
    faults = (FaultSpec(t=2.0, kind="runaway", vehicle=3, velocity=(0.0, 1.0), duration_s=2.0),
              FaultSpec(t=4.0, kind="link_down", link=(1, 2)),
              FaultSpec(t=6.0, kind="breakdown", vehicle=4),
              FaultSpec(t=7.0, kind="leave", vehicle=2, velocity=(0.0, -1.0)))
    # 100 vehicles (8 m grid): 25 pairs of UOs, each pair closing on one vehicle from
    # opposite sides at 1.5 m/s over 3-8 s (squeezes, topology changes at scale)
    rng = np.random.default_rng(0)
    crowd = []
    for q in range(25):
        k, t_hit, th = int(rng.integers(0, 100)), 3.0 + 0.2 * q, float(rng.uniform(0, 2 * np.pi))
        slot = (2.058 * (t_hit - 1.0) - 8.0 * (k // 10), 8.0 * (4.5 - k % 10))
        for a in (th, th + np.pi + float(rng.uniform(-0.4, 0.4))):
            d = (1.5 * np.cos(a), 1.5 * np.sin(a))
            crowd.append((0.0, (slot[0] - d[0] * t_hit, slot[1] - d[1] * t_hit), d))

    out: list[tuple[str, Callable[[], tuple[Any, Any, str]]]] = [
        ("Level 2 off", lambda: (*_scene("warmup-off", 3, obstacles=walls, duration=4.0), "off")),
    ]

    def policy_scene(pol: str) -> Callable[[], tuple[Any, Any, str]]:
        return lambda: (*_scene(f"warmup-{pol}", 4, obstacles=walls, uos=traffic, avoidance=pol,
                                noise=0.05 if pol == "predictive" else 0.0), "on")

    for pol in ("predictive", "paper", "orca", "cbf", "none"):
        out.append((f"{pol} policy", policy_scene(pol)))
    out.append(("faults", lambda: (*_scene("warmup-faults", 5, uos=traffic[:1], faults=faults,
                                           obstacles=walls), "on")))
    out.append(("currents, wind and a lossy radio", lambda: (*_disturbed(*_scene(
        "warmup-world", 3, uos=traffic[:1], duration=4.0)), "on")))
    out.append(("Otter vessels in a current", lambda: (*_vessels(*_disturbed(*_scene(
        "warmup-vessels", 3, spacing=6.0, uos=traffic[:1], duration=4.0))), "on")))
    out.append(("100 vehicles, 50 UOs", lambda: (*_scene(
        "warmup-scale", 100, rows=10, spacing=8.0, uos=crowd, duration=10.0, half=120.0), "on")))
    return out


def warm(report: Callable[[str, float], None] | None = None) -> float:
    """Run every scene of :func:`scenes` (no files kept), then write the stamp
    (:func:`stamp_path`; not when the cache is read-only).

    Parameters
    ----------
    report : called as ``report(label, seconds)`` after each scene, with its wall time [s]
        (default None: no report).

    Returns
    -------
    float [s], the total wall time.
    """
    from executor.runtime import run

    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="formca-warmup-") as d:
        for k, (label, build) in enumerate(scenes()):
            t0 = time.perf_counter()
            mission, sch, level2 = build()
            run(mission, sch, out_dir=Path(d) / str(k), plots=False, level2=level2)
            if report is not None:
                report(label, time.perf_counter() - t0)
    try:
        stamp = {"digest": _digest(), "files": [str(f) for f in cache_files()],
                 "signatures": signatures()}
        stamp_path().write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")
    except (OSError, AttributeError):
        # a read-only cache, or a numba whose cache internals differ: no stamp, so every
        # process compiles what it uses (is_warm is False)
        pass
    return time.perf_counter() - t_all
