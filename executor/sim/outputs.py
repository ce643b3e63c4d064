"""Run outputs (docs/formats.md): streamed, flushed trajectory.csv / events.jsonl, atomic summary.json.

Only formats, writes and reads files; no simulation, no figures. Events are flushed per
write, trajectory rows at least every 50 ms of wall time, so a killed run leaves valid files
up to about that moment; summary.json is replaced atomically.
"""

from __future__ import annotations

import json
import math
import os
import queue
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

TRAJECTORY_HEADER = "t,id,kind,x,y,vx,vy,speed,heading,formation_error,role,yaw"
#: Fixed decimals: t [s] 3, positions/velocities/speeds/errors [m, m/s] 4, heading and yaw
#: [rad] 4.
_ROW = "%.3f,%d,%s,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%s,%.4f"


class TrajectoryWriter:
    """Streams trajectory.csv: one row per object per logged step.

    Rows are flushed at most every ``flush_s`` seconds of wall time (and at
    :meth:`close`), so a killed run leaves valid rows up to that moment; a torn last line is
    ignored by :func:`read_trajectory`.
    """

    def __init__(self, path: str | Path, flush_s: float = 0.05) -> None:
        self.path = Path(path)
        self._f = open(self.path, "w", encoding="utf-8", newline="\n")
        self._f.write(TRAJECTORY_HEADER + "\n")
        self._f.flush()
        self.rows = 0
        self.flush_s = float(flush_s)
        self._next_flush = time.perf_counter() + self.flush_s
        self._tmpl: dict[tuple, str] = {}
        self._batch: dict[tuple, str] = {}

    def _template(self, i: int, k: str, role: str) -> str:
        """Row template for (id, kind, role): the fixed fields preformatted once."""
        key = (i, k, role)
        tm = self._tmpl.get(key)
        if tm is None:
            tm = f"%s,{int(i)},{k},%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,{role},%.4f\n"
            self._tmpl[key] = tm
        return tm

    def write_step(self, t: float, ids: Iterable[int], kinds: Iterable[str], p: np.ndarray,
                   v: np.ndarray, speed: np.ndarray, heading: np.ndarray,
                   formation_error: np.ndarray, roles: Iterable[str],
                   yaw: np.ndarray | None = None) -> None:
        """One logged step: one row per object (flushed at most every ``flush_s`` of wall time).

        Parameters
        ----------
        t : float [s], simulation time of the step (written with 3 decimals).
        ids : N ints, the objects' ids.
        kinds : N strings, "vehicle" or "uo".
        p, v : (N, 2) float arrays [m], [m/s], positions and velocities.
        speed, heading, formation_error : (N,) float arrays [m/s], [rad], [m] (nan for objects
            without one, e.g. UOs).
        roles : N strings, "rv", "nrv", "discarded" or "uo".
        yaw : (N,) float array [rad], the hull's heading; default None: the course
            ``heading`` (point vehicles and UOs).
        """
        ts = f"{t:.3f}"
        tmpl = self._template
        p = np.asarray(p, float).tolist()
        v = np.asarray(v, float).tolist()
        text = "".join(
            tmpl(i, k, role) % (ts, px, py, vx, vy, s, h, e, w)
            for i, k, (px, py), (vx, vy), s, h, e, role, w in zip(
                ids, kinds, p, v, np.asarray(speed, float).tolist(),
                np.asarray(heading, float).tolist(), np.asarray(formation_error, float).tolist(),
                roles, np.asarray(heading if yaw is None else yaw, float).tolist()))
        self._f.write(text.replace("-0.0000,", "0.0000,"))
        now = time.perf_counter()
        if now >= self._next_flush:
            self._f.flush()
            self._next_flush = now + self.flush_s
        self.rows += len(p)

    def write_rows(self, ids: Sequence[int], kinds: Sequence[str], rows: np.ndarray,
                   roles: Sequence[str]) -> None:
        """Several logged steps of the same objects at once, formatted by one operation (the
        same bytes as :meth:`write_step` per step), flushed at once: the caller buffers them
        for at most ``flush_s`` of wall time.

        Parameters
        ----------
        ids : N ints, the objects' ids, the same at every step.
        kinds : N strings, "vehicle" or "uo".
        rows : (B, N, 9) float array, per step and object [t, x, y, vx, vy, speed, heading,
            formation_error, yaw] [s, m, m, m/s, m/s, m/s, rad, m, rad].
        roles : N strings, "rv", "nrv", "discarded" or "uo".
        """
        rows = np.asarray(rows, float)
        B, N = rows.shape[:2]
        key = (tuple(ids), tuple(kinds), tuple(roles))
        step = self._batch.get(key)                # one step's rows, t formatted as %.3f
        if step is None:
            step = self._batch[key] = "".join(self._template(i, k, r).replace("%s,", "%.3f,", 1)
                                              for i, k, r in zip(ids, kinds, roles))
        self._f.write(((step * B) % tuple(rows.reshape(-1).tolist())).replace("-0.0000,", "0.0000,"))
        self._f.flush()                            # the caller batches (runtime: <= flush_s)
        self._next_flush = time.perf_counter() + self.flush_s
        self.rows += B * N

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
        """Write one event line and flush it.

        Parameters
        ----------
        t : float [s], event time (rounded to 3 decimals).
        type_ : str, the event type (its ``type`` key).
        **fields : the event's further keys, in order; numpy numbers and arrays become JSON
            numbers and lists, floats are rounded to 4 decimals, non-finite ones become null.

        Returns
        -------
        dict, the event as written.
        """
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


def write_summary(path: str | Path, summary: Mapping[str, Any], durable: bool = True) -> None:
    """Write summary.json atomically (temp file + rename; + fsync when ``durable``).

    Without fsync the replacement is still atomic for a killed process (the page cache
    survives it), only not across an OS crash; the runtime's periodic in-run rewrites use
    that (an fsync costs about 1.5 ms), the first and the final summary are durable.

    Parameters
    ----------
    path : str or Path, the summary.json to replace (written first to a ``.tmp`` sibling).
    summary : the summary's keys and values; numpy numbers and arrays allowed, floats are
        rounded to 4 decimals, non-finite ones written as null.
    durable : fsync the temporary file before the rename (default True).
    """
    _replace_text(Path(path), _summary_text(summary), durable)


def _summary_text(summary: Mapping[str, Any]) -> str:
    return json.dumps(_jsonable(dict(summary)), indent=2) + "\n"


def _replace_text(path: Path, text: str, durable: bool) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        if durable:
            os.fsync(f.fileno())
    os.replace(tmp, path)


class SummaryRewriter:
    """The runtime's periodic (non-durable) summary.json rewrites, done in order by one
    worker thread: the rename over the previous file waits for the file system (~1 ms on
    ext4), which the control loop need not wait for. Each summary is serialised at
    :meth:`write` (the numbers of that moment); :meth:`close` waits for every queued
    rewrite and re-raises the first error. Atomicity is that of :func:`write_summary`."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._err: BaseException | None = None
        self._t = threading.Thread(target=self._run, name="formca-summary", daemon=True)
        self._t.start()

    def _run(self) -> None:
        while (item := self._q.get()) is not None:
            try:
                _replace_text(item[0], item[1], durable=False)
            except BaseException as exc:  # re-raised by close()
                self._err = self._err or exc

    def write(self, path: str | Path, summary: Mapping[str, Any]) -> None:
        """Queue one non-durable rewrite of ``path``, with ``summary`` serialised now.

        Parameters
        ----------
        path : str or Path, the summary.json to replace.
        summary : the summary's keys and values (serialised as by :func:`write_summary`).
        """
        self._q.put((Path(path), _summary_text(summary)))

    def close(self) -> None:
        if self._t.is_alive():
            self._q.put(None)
            self._t.join()
        if self._err is not None:
            err, self._err = self._err, None
            raise err


# ------------------------------------------------------------------------ the recorder

#: Logged steps buffered before the rows are formatted and written in one operation, at
#: most this many rows at a time (and at the latest ``TrajectoryWriter.flush_s`` of wall
#: time after the previous write); bench/exec_bench.py measures the loop with it.
LOG_BUFFER_ROWS = 20000


class Recorder:
    """Writes a run's outputs into ``out_dir`` as the run goes: trajectory.csv rows (one
    block per logged step, buffered while the set of logged objects stays the same),
    events.jsonl (flushed per event) and summary.json (durable at the start and the end,
    off the loop's path in between).

    Parameters
    ----------
    out_dir : the run directory (created by the caller).
    max_rows : the largest number of rows one logged step can have (vehicles + UOs).
    """

    def __init__(self, out_dir: str | Path, max_rows: int) -> None:
        self.out = Path(out_dir)
        self.traj = TrajectoryWriter(self.out / "trajectory.csv")
        self.events = EventWriter(self.out / "events.jsonl")
        self._rewriter = SummaryRewriter()
        cap = max(1, min(1000, LOG_BUFFER_ROWS // max(1, max_rows)))
        self._blk = np.zeros((cap, max(1, max_rows), 9))
        self._nb = 0
        self._rows = 0
        self._key: tuple | None = None
        self._next_write = time.perf_counter() + self.traj.flush_s

    @property
    def counts(self) -> dict[str, int]:
        """Events written so far, by type."""
        return self.events.counts

    def event(self, t: float, type_: str, **fields: Any) -> dict:
        """Write one event line (``t`` [s], ``type``, fields), flushed.

        Parameters
        ----------
        t : float [s], event time.
        type_ : str, the event type.
        **fields : the event's further keys (converted as by :meth:`EventWriter.write`).

        Returns
        -------
        dict, the event as written.
        """
        return self.events.write(t, type_, **fields)

    def write_events(self, t: float, events: Sequence[Mapping[str, Any]]) -> None:
        """Write event dicts, one line each, in order.

        Parameters
        ----------
        t : float [s], the time of the events without a ``t`` key.
        events : mappings, each with a ``type`` key and optionally ``t`` [s]; their other keys
            are the event's fields.
        """
        for ev in events:
            ev = dict(ev)
            self.events.write(ev.pop("t", t), ev.pop("type"), **ev)

    def rows(self) -> np.ndarray:
        """The block the next logged step's numbers go into; :meth:`commit` it afterwards.

        Returns
        -------
        (max_rows, 9) float array (a view into the buffer, filled in place), one row per
        object [t, x, y, vx, vy, speed, heading, formation_error, yaw] [s, m, m, m/s, m/s,
        m/s, rad, m, rad].
        """
        return self._blk[self._nb]

    def commit(self, count: int, ids: tuple, kinds: tuple, roles: tuple) -> None:
        """Take the first ``count`` rows of :meth:`rows` as this step's. Steps are buffered
        while the logged objects stay the same, and written when the buffer is full, at the
        latest ``flush_s`` of wall time after the previous write, or when the objects change.

        Parameters
        ----------
        count : int, rows of this step (objects logged).
        ids : tuple of ``count`` ints, the objects' ids, one per row.
        kinds : tuple of ``count`` strings, "vehicle" or "uo".
        roles : tuple of ``count`` strings, "rv", "nrv", "discarded" or "uo".
        """
        key = (ids, kinds, roles)
        if key != self._key:
            if self._nb:
                nb = self._nb
                self._flush_batch()                       # the steps before this one
                self._blk[0, :count] = self._blk[nb, :count]
            self._key, self._rows = key, count
        self._nb += 1
        if self._nb == len(self._blk) or time.perf_counter() >= self._next_write:
            self._flush_batch()

    def _flush_batch(self) -> None:
        if self._nb and self._key is not None:
            ids, kinds, roles = self._key
            self.traj.write_rows(ids, kinds, self._blk[:self._nb, :self._rows], roles)
        self._nb = 0
        self._next_write = time.perf_counter() + self.traj.flush_s

    def summary(self, summary: Mapping[str, Any], *, durable: bool = False) -> None:
        """Replace summary.json: durable (fsynced, now) or queued to the writer thread.

        Parameters
        ----------
        summary : the summary's keys and values (e.g. ``Summary.as_dict()`` of executor/runtime.py).
        durable : write it now with fsync; default False: queued, not fsynced.
        """
        if durable:
            write_summary(self.out / "summary.json", summary)
        else:
            self._rewriter.write(self.out / "summary.json", summary)

    def close(self) -> None:
        """Write every buffered row, close the files, wait for queued summaries."""
        try:
            self._flush_batch()
        finally:
            self.traj.close()
            self.events.close()
            self._rewriter.close()


# ------------------------------------------------------------------------ reading

def read_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """Read trajectory.csv into column arrays. A torn last line (a killed run) is ignored.

    Parameters
    ----------
    path : str or Path, a trajectory.csv.

    Returns
    -------
    dict column name -> (R,) array over the R complete rows: float t [s], x, y [m], vx, vy,
    speed [m/s], heading [rad], formation_error [m], yaw [rad]; int ``id``; str ``kind``
    and ``role``.

    Raises
    ------
    ValueError
        The first line is not :data:`TRAJECTORY_HEADER`.
    """
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip()
        if header != TRAJECTORY_HEADER:
            raise ValueError(f"{path}: unexpected header {header!r}")
        lines = f.read().split("\n")[:-1]         # the last piece is "" or a torn line
    names = TRAJECTORY_HEADER.split(",")
    rows = [ln.split(",") for ln in lines if ln]
    ri = names.index("role")
    rows = [r for r in rows
            if len(r) == len(names) and r[ri] in ("rv", "nrv", "discarded", "uo") and r[-1]]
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
    """Read events.jsonl (a torn last line is ignored).

    Parameters
    ----------
    path : str or Path, an events.jsonl.

    Returns
    -------
    list of dict, the events in file order, up to the first line that is not valid JSON.
    """
    out = []
    with open(path, encoding="utf-8") as f:
        for ln in f:
            try:
                out.append(json.loads(ln))
            except json.JSONDecodeError:
                break
    return out


def per_object(traj: Mapping[str, np.ndarray], column: str) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """One column of a trajectory, per object, on the common time axis.

    Parameters
    ----------
    traj : the columns of :func:`read_trajectory` (or a row subset of them, e.g. vehicles only).
    column : str, a float column, e.g. "x" or "speed".

    Returns
    -------
    t : (T,) float array [s], the sorted distinct logged times.
    values : dict id -> (T,) float array, each object's ``column`` at those times; an object
        present only part of the time gets nan elsewhere.
    """
    t_all = np.unique(traj["t"])
    res: dict[int, np.ndarray] = {}
    for vid in sorted(set(traj["id"].tolist())):
        sel = traj["id"] == vid
        vals = np.full(len(t_all), np.nan)
        vals[np.searchsorted(t_all, traj["t"][sel])] = traj[column][sel]
        res[int(vid)] = vals
    return t_all, res
