"""Campaign results: the flushed journal (DIR/results.jsonl) and the table (DIR/results.parquet).

Every finished row is appended to the journal at once (one JSON object per line, flushed and
fsynced), so nothing finished is lost to a crash or Ctrl-C; results.parquet is rewritten
from all rows atomically (temp file + os.replace), rows sorted by task key so the file does
not depend on completion order. pyarrow is imported only when the table is written.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TextIO

from campaign.encounters import DISTURBANCE_COLUMNS, PARAM_COLUMNS

JOURNAL = "results.jsonl"
TABLE = "results.parquet"

#: Columns whose values depend on wall-clock time or on where and when a task ran (every
#: other column is a function of the campaign alone): excluded when two sweeps of the same
#: campaign are compared.
WALL_CLOCK_COLUMNS: tuple[str, ...] = (
    "wall_time_s", "real_time_factor", "loop_wall_time_s", "loop_us_per_control_step",
    "task_wall_s", "run_wall_s", "plan_wall_s", "plan_cached", "worker", "started_at",
    "finished_at")

#: Columns in front, in this order; the summary.json fields follow, sorted by name.
LEADING_COLUMNS: tuple[str, ...] = (
    ("task", "encounter", "generator", "encounter_class", "method", "model", "seed", "error",
     "error_kind")
    + PARAM_COLUMNS + DISTURBANCE_COLUMNS
    + ("fleet_collisions", "uo_collisions", "rv_path_m", "route_m", "extra_path_m"))

#: results.parquet is rewritten at least this often while a sweep runs [s] (and at the end);
#: the journal already holds every row, this only bounds how stale the table can be.
REWRITE_EVERY_S = 10.0


def read_journal(path: str | Path) -> dict[str, dict]:
    """Rows of a journal by task key (a later line for a key replaces an earlier one; a torn
    or unreadable line is skipped).

    Parameters
    ----------
    path : str or Path, a results.jsonl.

    Returns
    -------
    dict, task key -> row dict ({} when the file is missing).
    """
    rows: dict[str, dict] = {}
    p = Path(path)
    if not p.exists():
        return rows
    with open(p, encoding="utf-8") as f:
        for line in f:
            try:
                row = json.loads(line)
            except ValueError:
                continue
            if isinstance(row, dict) and isinstance(row.get("task"), str):
                rows[row["task"]] = row
    return rows


def read_table(path: str | Path) -> dict[str, dict]:
    """Rows of a results.parquet by task key.

    Parameters
    ----------
    path : str or Path, a results.parquet.

    Returns
    -------
    dict, task key -> row dict, NaN floats as None ({} when the file is missing).
    """
    p = Path(path)
    if not p.exists():
        return {}
    import pyarrow.parquet as pq

    out: dict[str, dict] = {}
    for row in pq.read_table(p).to_pylist():
        clean: dict[str, Any] = {k: (None if isinstance(v, float) and math.isnan(v) else v)
                                 for k, v in row.items()}
        out[clean["task"]] = clean
    return out


class ResultStore:
    """The results of one sweep directory."""

    def __init__(self, out_dir: str | Path) -> None:
        self.dir = Path(out_dir)
        self.journal_path = self.dir / JOURNAL
        self.table_path = self.dir / TABLE
        self.rows: dict[str, dict] = {}
        self._journal: TextIO | None = None
        self._last_write = time.monotonic()
        self._dirty = False

    def load(self) -> dict[str, dict]:
        """Rows already recorded (results.parquet, then the journal on top).

        Returns
        -------
        dict, task key -> row dict (``self.rows`` itself).
        """
        self.rows = read_table(self.table_path)
        self.rows.update(read_journal(self.journal_path))
        return self.rows

    def append(self, row: dict) -> None:
        """Record one finished row: journal line (flushed, fsynced) and the in-memory table.

        Parameters
        ----------
        row : dict, the task's row (JSON-serialisable, NaN allowed), keyed by its "task".
        """
        if self._journal is None:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._journal = open(self.journal_path, "a", encoding="utf-8")
        self._journal.write(json.dumps(row, sort_keys=True, allow_nan=True) + "\n")
        self._journal.flush()
        os.fsync(self._journal.fileno())
        self.rows[row["task"]] = row
        self._dirty = True

    def maybe_rewrite(self) -> bool:
        """Rewrite results.parquet if rows arrived and :data:`REWRITE_EVERY_S` has passed
        since the last write.

        Returns
        -------
        bool, True when this call rewrote the table.
        """
        if self._dirty and time.monotonic() - self._last_write >= REWRITE_EVERY_S:
            self.write_table()
            return True
        return False

    def write_table(self) -> None:
        """Rewrite results.parquet from every row (atomic: temp file + os.replace)."""
        write_table(self.rows.values(), self.table_path)
        self._last_write = time.monotonic()
        self._dirty = False

    def close(self) -> None:
        if self._journal is not None:
            self._journal.close()
            self._journal = None


def column_order(keys: Iterable[str]) -> list[str]:
    """:data:`LEADING_COLUMNS` first (those present), then the rest sorted by name.

    Parameters
    ----------
    keys : iterable of str, column names (repeats allowed).

    Returns
    -------
    list of str, each name once.
    """
    keys = set(keys)
    lead = [c for c in LEADING_COLUMNS if c in keys]
    return lead + sorted(keys - set(lead))


def _arrow_type(values: list[Any]):
    import pyarrow as pa

    vals = [v for v in values if v is not None]
    if not vals:
        return pa.null(), values
    if all(isinstance(v, bool) for v in vals):
        return pa.bool_(), values
    if all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return pa.int64(), values
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return pa.float64(), [None if v is None else float(v) for v in values]
    return pa.string(), [None if v is None else (v if isinstance(v, str) else json.dumps(v, sort_keys=True))
                         for v in values]


def write_table(rows: Iterable[dict], path: str | Path) -> None:
    """Write ``rows`` to a parquet file atomically, sorted by task key; column types from the
    values (bool, int64, float64, else string; a column without values is null-typed).

    Parameters
    ----------
    rows : iterable of dict, rows with a "task" key; keys starting with "_" are left out, list
        and dict values of string columns are JSON-encoded.
    path : str or Path, the parquet file (written to ``<path>.tmp``, then replaced).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = sorted((r for r in rows), key=lambda r: r["task"])
    cols = column_order(k for r in rows for k in r if not k.startswith("_"))
    arrays, fields = [], []
    for c in cols:
        typ, vals = _arrow_type([r.get(c) for r in rows])
        arrays.append(pa.array(vals, type=typ))
        fields.append(pa.field(c, typ))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    pq.write_table(table, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, p)
