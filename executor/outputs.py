"""Run outputs (SPEC Sec. 4): streamed, flushed trajectory.csv / events.jsonl, atomic summary.json.

Only formats, writes and reads files; no simulation, no figures. Every write is flushed so
a killed run leaves valid files up to that moment; summary.json is replaced atomically.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

TRAJECTORY_HEADER = "t,id,kind,x,y,vx,vy,speed,heading,formation_error,role"
#: Fixed decimals: t [s] 3, positions/velocities/speeds/errors [m, m/s] 4, heading [rad] 4.
_ROW = "%.3f,%d,%s,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%s"


class TrajectoryWriter:
    """Streams trajectory.csv: one row per object per logged step, flushed per step."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f = open(self.path, "w", encoding="utf-8", newline="\n")
        self._f.write(TRAJECTORY_HEADER + "\n")
        self._f.flush()
        self.rows = 0

    def write_step(self, t: float, ids: Iterable[int], kinds: Iterable[str], p: np.ndarray,
                   v: np.ndarray, speed: np.ndarray, heading: np.ndarray,
                   formation_error: np.ndarray, roles: Iterable[str]) -> None:
        """One logged step. p, v : (N, 2) [m], [m/s]; speed, heading, formation_error : (N,)
        [m/s], [rad], [m] (nan for objects without one, e.g. UOs)."""
        rows = np.column_stack([p, v, speed, heading, formation_error]).tolist()
        row = _ROW
        text = "".join(
            row % (t, i, k, r[0], r[1], r[2], r[3], r[4], r[5], r[6], role) + "\n"
            for i, k, r, role in zip(ids, kinds, rows, roles))
        self._f.write(text.replace("-0.0000,", "0.0000,"))
        self._f.flush()
        self.rows += len(rows)

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


class EventWriter:
    """Streams events.jsonl: one JSON object per line with at least ``t`` [s] and ``type``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f = open(self.path, "w", encoding="utf-8", newline="\n")
        self.counts: dict[str, int] = {}

    def write(self, t: float, type_: str, **fields: Any) -> dict:
        ev = {"t": round(float(t), 3), "type": type_, **{k: _jsonable(v) for k, v in fields.items()}}
        self._f.write(json.dumps(ev, sort_keys=False) + "\n")
        self._f.flush()
        self.counts[type_] = self.counts.get(type_, 0) + 1
        return ev

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


def _jsonable(v: Any) -> Any:
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return round(f, 4) if math.isfinite(f) else None
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    return v


def write_summary(path: str | Path, summary: Mapping[str, Any]) -> None:
    """Write summary.json atomically (temp file + fsync + rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(_jsonable(dict(summary)), f, indent=2)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# ------------------------------------------------------------------------ reading

def read_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """Read trajectory.csv into column arrays: float columns t, x, y, vx, vy, speed,
    heading, formation_error; int ``id``; str ``kind`` and ``role``. A torn last line (a
    killed run) is ignored."""
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip()
        if header != TRAJECTORY_HEADER:
            raise ValueError(f"{path}: unexpected header {header!r}")
        lines = f.read().split("\n")
    names = TRAJECTORY_HEADER.split(",")
    rows = [ln.split(",") for ln in lines if ln]
    rows = [r for r in rows if len(r) == len(names) and r[-1] in ("rv", "nrv", "discarded", "uo")]
    cols = list(zip(*rows)) if rows else [()] * len(names)
    out: dict[str, np.ndarray] = {}
    for name, col in zip(names, cols):
        if name in ("kind", "role"):
            out[name] = np.array(col, dtype=str)
        elif name == "id":
            out[name] = np.array(col, dtype=int)
        else:
            out[name] = np.array(col, dtype=float)
    return out


def read_events(path: str | Path) -> list[dict]:
    """Read events.jsonl (a torn last line is ignored)."""
    out = []
    with open(path, encoding="utf-8") as f:
        for ln in f:
            try:
                out.append(json.loads(ln))
            except json.JSONDecodeError:
                break
    return out


def per_object(traj: Mapping[str, np.ndarray], column: str) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """(times (T,), {id: (T,) values}) for objects present at every logged step; objects
    present only part of the time get nan elsewhere."""
    t_all = np.unique(traj["t"])
    res: dict[int, np.ndarray] = {}
    for vid in sorted(set(traj["id"].tolist())):
        sel = traj["id"] == vid
        vals = np.full(len(t_all), np.nan)
        vals[np.searchsorted(t_all, traj["t"][sel])] = traj[column][sel]
        res[int(vid)] = vals
    return t_all, res
