"""`formca report DIR`: tables and figures of a sweep from DIR/results.parquet.

Reads the table with pandas; writes DIR/report.md and three figures (matplotlib, Agg):
``p_danger_vs_speed.png``, ``min_gap_hist.png``, ``imazu_grid.png``; when the rows carry
disturbance axes (current, delay, loss), ``robustness.png`` with the robustness tables; with
several vehicle models, ``models.png`` (the models side by side per method). Every number is
defined in docs/campaigns.md (section "The report"). When the rows hold more than one vehicle
model (the campaign's ``models:``), every table has a ``model`` column next to ``method``
(the models of one method side by side) and the figures' series are
"method (model)"; with one model the report has no model column.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from campaign.stats import median_interval, newcombe_difference, wilson_interval
from formats.errors import InputError

REPORT = "report.md"
FIG_SPEED = "p_danger_vs_speed.png"
FIG_GAP = "min_gap_hist.png"
FIG_IMAZU = "imazu_grid.png"
FIG_ROBUST = "robustness.png"
FIG_MODELS = "models.png"

#: Gap columns shown when present (the first is always in summary.json).
GAP_COLUMNS = ("min_separation_m", "min_vehicle_uo_gap_m", "min_vehicle_obstacle_gap_m")

#: Number of UO-speed bins of the P(danger entry) figure.
SPEED_BINS = 6

#: The robustness axes of the report: (name, parameter column, label with unit).
ROBUST_AXES: tuple[tuple[str, str, str], ...] = (
    ("current", "p_current_mps", "current speed [m/s]"),
    ("delay", "p_delay_s", "message delay [s]"),
    ("loss", "p_loss", "message loss probability"),
)

#: Columns that mark a row as disturbed (value > 0) besides its own axis: a row enters an
#: axis only when none of the others disturbs it (one factor at a time). A burst channel
#: disturbs when it can enter its bad state and loses messages there.
DISTURBANCE_MARKS: tuple[tuple[str, ...], ...] = (
    ("p_current_mps",), ("p_gust_n",), ("p_delay_s",), ("p_loss",),
    ("p_burst_p_good_bad", "p_burst_loss_bad"))

#: Most bins per robustness axis; the bin width is the smallest of 1, 1.25, 2, 2.5, 5 x 10^k
#: that covers [0, largest value] in at most this many bins.
AXIS_BINS = 8
_NICE_WIDTHS = (1.0, 1.25, 2.0, 2.5, 5.0)

#: P(danger entry) above which an axis bin is outside the envelope.
ENVELOPE_P = 0.01

#: The methods compared per axis (first minus second).
COMPARE_METHODS = ("predictive", "orca")

#: The run's peak formation error (summary.json).
PEAK_ERROR_COLUMN = "max_formation_error_m"

GENERATOR_TITLES = {"imazu": "Imazu situations", "random": "Random encounters",
                    "missions": "Mission files"}
CLASS_ORDER = ("head-on", "crossing", "overtaking", "multi", "none", "mission")

#: The model of a row without a ``model`` value (results written before the column existed).
DEFAULT_MODEL = "point"


def load_results(out_dir: str | Path):
    """DIR/results.parquet as a pandas DataFrame.

    Parameters
    ----------
    out_dir : str or Path, the sweep directory DIR.

    Returns
    -------
    pandas.DataFrame, one row per task.

    Raises
    ------
    InputError
        When DIR/results.parquet is missing.
    """
    import pandas as pd

    p = Path(out_dir) / "results.parquet"
    if not p.is_file():
        raise InputError(str(out_dir), "", "no results.parquet here (run `formca sweep` first)")
    return pd.read_parquet(p)


def model_column(df):
    """The vehicle model of every row.

    Parameters
    ----------
    df : pandas.DataFrame, result rows.

    Returns
    -------
    pandas.Series of str, indexed like ``df``: the ``model`` column, :data:`DEFAULT_MODEL`
    where it is null or absent.
    """
    import pandas as pd

    if "model" not in df.columns:
        return pd.Series([DEFAULT_MODEL] * len(df), index=df.index, dtype=object)
    return df["model"].astype(object).where(df["model"].notna(), DEFAULT_MODEL)


def models(df) -> list[str]:
    """The vehicle models of the rows: :data:`DEFAULT_MODEL` first when present, then the
    others in order of appearance.

    Parameters
    ----------
    df : pandas.DataFrame, result rows.

    Returns
    -------
    list of str ([DEFAULT_MODEL] for rows without a ``model`` column, [] without rows).
    """
    seen: list[str] = []
    for m in model_column(df).tolist():
        if m not in seen:
            seen.append(m)
    return sorted(seen, key=lambda m: (m != DEFAULT_MODEL, seen.index(m)))


def several_models(df) -> bool:
    """Whether the report names the vehicle model in its tables: the rows hold more than
    one model, or one that is not :data:`DEFAULT_MODEL` (an ``[otter]`` campaign says so).

    Parameters
    ----------
    df : pandas.DataFrame, result rows.

    Returns
    -------
    bool.
    """
    mods = models(df)
    return len(mods) > 1 or (len(mods) == 1 and mods[0] != DEFAULT_MODEL)


def _by_series(df):
    """``df`` with ``method`` replaced by "method (model)" when it holds several models (the
    figures' series), its rows ordered by method (order of appearance), then model
    (:func:`models`), so a method's models come side by side; else ``df`` itself."""
    if not several_models(df):
        return df
    import numpy as np

    mcol = model_column(df)
    rank_method = {m: i for i, m in enumerate(_methods(df))}
    rank_model = {m: i for i, m in enumerate(models(df))}
    key = np.array([rank_method[a] * len(rank_model) + rank_model[b]
                    for a, b in zip(df["method"].tolist(), mcol.tolist())])
    out = df.assign(method=df["method"].astype(str) + " (" + mcol.astype(str) + ")")
    return out.iloc[np.argsort(key, kind="stable")]


def finished(df):
    """Rows with a run (no error).

    Parameters
    ----------
    df : pandas.DataFrame, result rows.

    Returns
    -------
    pandas.DataFrame, the rows whose ``error`` is null (all of them without an ``error`` column).
    """
    return df[df["error"].isna()] if "error" in df.columns else df


def passed(df):
    """Boolean Series over finished rows: no danger entry, no fleet collision, goal reached.

    Parameters
    ----------
    df : pandas.DataFrame, finished rows (:func:`finished`).

    Returns
    -------
    (len(df),) bool Series; a missing value or column counts as not passed.
    """
    import numpy as np

    dv = df["danger_violations"].fillna(1).astype(float) if "danger_violations" in df else np.ones(len(df))
    fc = df["fleet_collisions"].fillna(1).astype(float) if "fleet_collisions" in df else np.ones(len(df))
    goal = df["goal_reached"].fillna(False).astype(bool) if "goal_reached" in df else np.zeros(len(df), bool)
    return (dv == 0) & (fc == 0) & goal


def _fmt_p(k: int, n: int) -> str:
    if n == 0:
        return "-"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {k / n:.3f} [{lo:.3f}, {hi:.3f}]"


def _fmt_pair(series, worst: str = "min") -> str:
    s = series.dropna().astype(float)
    if s.empty:
        return "-"
    w = s.min() if worst == "min" else s.max()
    return f"{s.median():.3f} / {w:.3f}"


def summary_rows(df) -> list[dict[str, Any]]:
    """One dict per (generator, class, method, model) of ``df``, plus an ``all`` class per
    generator, method and model when it has several classes: the numbers of the report's
    tables.

    Parameters
    ----------
    df : pandas.DataFrame, all result rows, errors included.

    Returns
    -------
    list of dict with "generator", "class", "method", "model", "rows", "runs" (finished), "errors",
    "danger" / "collision" / "goal" (runs with a danger entry / a fleet collision / the goal
    reached), a "median / worst" text [m] per present :data:`GAP_COLUMNS` column,
    "peak_error" and "final_error" (the same [m]), "time_to_goal" [s] and "extra_path" [m]
    (medians over the runs that reached the goal, "-" without such runs).
    """
    out: list[dict[str, Any]] = []
    if df.empty:
        return out
    mods = models(df)
    mcol = model_column(df)
    for gen in sorted(df["generator"].dropna().unique(), key=lambda g: list(GENERATOR_TITLES).index(g)
                      if g in GENERATOR_TITLES else 99):
        dg = df[df["generator"] == gen]
        classes = sorted(dg["encounter_class"].dropna().unique(),
                         key=lambda c: CLASS_ORDER.index(c) if c in CLASS_ORDER else 99)
        if len(classes) > 1:
            classes = classes + ["all"]
        for klass in classes:
            dc = dg if klass == "all" else dg[dg["encounter_class"] == klass]
            for method, model in ((me, mo) for me in _methods(df) for mo in mods):
                dm = dc[(dc["method"] == method) & (mcol[dc.index] == model)]
                if dm.empty:
                    continue
                fin = finished(dm)
                n = len(fin)
                danger = int((fin["danger_violations"].fillna(0).astype(float) > 0).sum()) if n else 0
                coll = (int((fin["fleet_collisions"].fillna(0).astype(float) > 0).sum())
                        if n and "fleet_collisions" in fin else 0)
                goal = fin["goal_reached"].fillna(False).astype(bool) if n else None
                row = {"generator": gen, "class": klass, "method": method, "model": model,
                       "rows": len(dm),
                       "runs": n, "errors": int(len(dm) - n), "danger": danger, "collision": coll,
                       "goal": int(goal.sum()) if goal is not None else 0}
                for c in GAP_COLUMNS:
                    if c in fin.columns:
                        row[c] = _fmt_pair(fin[c], "min") if n else "-"
                row["peak_error"] = _fmt_pair(fin["max_formation_error_m"], "max") if n else "-"
                row["final_error"] = _fmt_pair(fin["final_formation_error_m"], "max") if n else "-"
                if goal is not None and goal.any():
                    row["time_to_goal"] = f"{fin.loc[goal, 'sim_time_s'].astype(float).median():.1f}"
                    ex = (fin.loc[goal, "extra_path_m"].dropna().astype(float)
                          if "extra_path_m" in fin else None)
                    row["extra_path"] = f"{ex.median():.2f}" if ex is not None and not ex.empty else "-"
                else:
                    row["time_to_goal"] = row["extra_path"] = "-"
                out.append(row)
    return out


def fault_rows(df) -> list[dict[str, Any]]:
    """P(danger entry) and P(fleet collision) per (generator, method, model), split by whether the
    encounter injects a fault (``p_n_faults > 0``): a runaway or broken-down vehicle is not
    under avoidance, so the no-fault rows are the method's own record. Only generators whose
    rows carry ``p_n_faults`` (the random generator) appear.

    Parameters
    ----------
    df : pandas.DataFrame, all result rows (only the finished ones are counted).

    Returns
    -------
    list of dict with "generator", "faults" ("none" or "one or more"), "method", "model", "runs",
    "danger" (runs with a danger entry) and "collision" (runs with a fleet collision).
    """
    out: list[dict[str, Any]] = []
    if df.empty or "p_n_faults" not in df:
        return out
    fin = finished(df)
    fin = fin[fin["p_n_faults"].notna()]
    mods = models(df)
    mcol = model_column(fin)
    for gen in sorted(fin["generator"].dropna().unique()):
        dg = fin[fin["generator"] == gen]
        for faulted, label in ((False, "none"), (True, "one or more")):
            dsel = dg[(dg["p_n_faults"].astype(float) > 0) == faulted]
            for method, model in ((me, mo) for me in _methods(df) for mo in mods):
                dm = dsel[(dsel["method"] == method) & (mcol[dsel.index] == model)]
                if dm.empty:
                    continue
                out.append({"generator": gen, "faults": label, "method": method, "model": model,
                            "runs": len(dm),
                            "danger": int((dm["danger_violations"].fillna(0).astype(float) > 0).sum()),
                            "collision": int((dm["fleet_collisions"].fillna(0).astype(float) > 0).sum())
                            if "fleet_collisions" in dm else 0})
    return out


def _methods(df) -> list[str]:
    seen: list[str] = []
    for m in df["method"].tolist():
        if m not in seen:
            seen.append(m)
    return seen


def write_report(out_dir: str | Path) -> str:
    """Write DIR/report.md and the figures.

    Parameters
    ----------
    out_dir : str or Path, the sweep directory DIR (results.parquet; the campaign name from
        sweep.json, "?" without it).

    Returns
    -------
    str, the path of DIR/report.md.

    Raises
    ------
    InputError
        When DIR/results.parquet is missing.
    """
    out = Path(out_dir)
    df = load_results(out)
    name = "?"
    try:
        name = json.loads((out / "sweep.json").read_text(encoding="utf-8")).get("name", "?")
    except (OSError, ValueError):
        pass
    rows = summary_rows(df)
    multi = several_models(df)
    fdf = _by_series(df)
    figs = [_fig_speed(fdf, out / FIG_SPEED), _fig_gap(fdf, out / FIG_GAP),
            _fig_imazu(fdf, out / FIG_IMAZU)]
    titles = ["P(danger entry) against UO speed", "Minimum surface gap per method",
              "Imazu situations x methods"]
    if multi:
        figs.append(_fig_models(df, out / FIG_MODELS))
        titles.append("P(danger entry), P(fleet collision) and goal reached per method and model")
    bins = axis_bins(df)
    if bins:
        figs.append(_fig_robust(fdf, axis_bins(fdf) if multi else bins, out / FIG_ROBUST))
        titles.append("P(danger entry) and peak formation error against current, delay and loss")
    n_err = int(df["error"].notna().sum()) if "error" in df else 0
    kinds = df.loc[df["error"].notna(), "error_kind"].value_counts().to_dict() if n_err else {}
    lines = [f"# Campaign report: {name}", "",
             f"{len(df)} rows from `results.parquet`: {len(df) - n_err} runs, {n_err} errors"
             + (" (" + ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())) + ")" if kinds else "") + ".",
             "",
             "P(danger entry) and P(fleet collision): runs with at least one danger-area entry / "
             "one collision involving a vehicle, as k/n = p [95 % Wilson interval]. Gaps, formation "
             "errors: median / worst over the runs [m]. Time to goal: median `sim_time_s` of the runs "
             "that reached the goal; extra path: median `extra_path_m` of those runs (RV path minus "
             "the nominal route). Errors are counted apart and excluded from every other column.", ""]
    if multi:
        lines += [f"Vehicle models: {', '.join(models(df))}. Every table has a `model` column next to "
                  "`method`; the figures' series are `method (model)`.", ""]
    gap_cols = [c for c in GAP_COLUMNS if c in df.columns]
    head = (["class", "method"] + (["model"] if multi else [])
            + ["runs", "errors", "P(danger entry)", "P(fleet collision)", "goal reached"]
            + [c.replace("_m", "").replace("_", " ") + " [m]" for c in gap_cols]
            + ["peak formation error [m]", "final formation error [m]", "time to goal [s]", "extra path [m]"])
    for gen in [g for g in GENERATOR_TITLES if any(r["generator"] == g for r in rows)] + \
            sorted({r["generator"] for r in rows} - set(GENERATOR_TITLES)):
        lines += [f"## {GENERATOR_TITLES.get(gen, gen)}", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in (r for r in rows if r["generator"] == gen):
            cells = [r["class"], r["method"]] + ([r["model"]] if multi else []) + [
                     str(r["runs"]), str(r["errors"]),
                     _fmt_p(r["danger"], r["runs"]), _fmt_p(r["collision"], r["runs"]),
                     f"{r['goal']}/{r['runs']}" if r["runs"] else "-"]
            cells += [r.get(c, "-") for c in gap_cols]
            cells += [r["peak_error"], r["final_error"], r["time_to_goal"], r["extra_path"]]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    frows = fault_rows(df)
    if frows:
        lines += ["## With and without a fault", "",
                  "| generator | faults | method | " + ("model | " if multi else "")
                  + "runs | P(danger entry) | P(fleet collision) |",
                  "|---|---|---|" + ("---|" if multi else "") + "---|---|---|"]
        for r in frows:
            lines.append(f"| {GENERATOR_TITLES.get(r['generator'], r['generator'])} | {r['faults']} "
                         f"| {r['method']} | " + (f"{r['model']} | " if multi else "")
                         + f"{r['runs']} | {_fmt_p(r['danger'], r['runs'])} "
                         f"| {_fmt_p(r['collision'], r['runs'])} |")
        lines.append("")
    if bins:
        lines += robustness_lines(df, bins)
    if n_err and multi:
        lines += ["## Errors", "", "| method | model | kind | error | rows |", "|---|---|---|---|---|"]
        bad = df[df["error"].notna()].assign(model=model_column(df))
        errs = bad.groupby(["method", "model", "error_kind", "error"], sort=False).size()
        order = {m: i for i, m in enumerate(models(df))}
        for (m, mo, k, e), c in sorted(errs.items(), key=lambda it: (it[0][0], order[it[0][1]],
                                                                       it[0][2], it[0][3])):
            lines.append(f"| {m} | {mo} | {k} | {str(e).replace('|', '/')} | {c} |")
        lines.append("")
    elif n_err:
        lines += ["## Errors", "", "| method | kind | error | rows |", "|---|---|---|---|"]
        errs = df[df["error"].notna()].groupby(["method", "error_kind", "error"]).size()
        for (m, k, e), c in errs.items():
            lines.append(f"| {m} | {k} | {str(e).replace('|', '/')} | {c} |")
        lines.append("")
    lines += ["## Figures", ""]
    for title, f in zip(titles, figs):
        lines += [f"![{title}]({Path(f).name})", ""]
    path = out / REPORT
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    tmp.replace(path)
    return str(path)


# ----------------------------------------------------------------------------- robustness

def axis_edges(values) -> list[float]:
    """Bin edges of a robustness axis: from 0 in steps of the smallest width of
    1, 1.25, 2, 2.5, 5 x 10^k that covers [0, max(values)] in at most :data:`AXIS_BINS` bins.

    Parameters
    ----------
    values : iterable of float, the axis values (>= 0).

    Returns
    -------
    list of float, the edges (one bin [0, 0] when every value is 0 or there is none).
    """
    vmax = max([float(v) for v in values] + [0.0])
    if vmax <= 0.0:
        return [0.0, 0.0]
    need = vmax / AXIS_BINS
    k = math.floor(math.log10(need))
    width = next(m * 10.0 ** e for e in (k, k + 1) for m in _NICE_WIDTHS
                 if m * 10.0 ** e >= need * (1 - 1e-12))
    n = max(1, math.ceil(vmax / width - 1e-9))
    return [round(i * width, 12) for i in range(n + 1)]


def axis_rows(df, column: str):
    """The finished rows of one robustness axis: ``column`` has a value and no other
    disturbance (:data:`DISTURBANCE_MARKS`) is above 0.

    Parameters
    ----------
    df : pandas.DataFrame, result rows.
    column : str, the axis's parameter column (:data:`ROBUST_AXES`).

    Returns
    -------
    pandas.DataFrame, those rows (empty without the column).
    """
    fin = finished(df)
    if column not in fin.columns:
        return fin.iloc[0:0]
    keep = fin[column].notna()
    for cols in DISTURBANCE_MARKS:
        if column in cols or not all(c in fin.columns for c in cols):
            continue
        keep &= ~(fin[list(cols)].astype(float).fillna(0.0) > 0).all(axis=1)
    return fin[keep]


def axis_bins(df) -> dict[str, dict[str, Any]]:
    """Per robustness axis with rows (:func:`axis_rows`): its rows, bin edges
    (:func:`axis_edges`) and each row's bin.

    Parameters
    ----------
    df : pandas.DataFrame, result rows.

    Returns
    -------
    dict, axis name -> {"column", "label", "rows" (DataFrame), "edges" (list of float),
    "bin" ((len(rows),) int array)}, in :data:`ROBUST_AXES` order; {} when no row has an axis
    (a campaign without disturbance axes).
    """
    import numpy as np

    out: dict[str, dict[str, Any]] = {}
    for name, col, label in ROBUST_AXES:
        rows = axis_rows(df, col)
        if rows.empty:
            continue
        vals = rows[col].astype(float).to_numpy()
        edges = axis_edges(vals)
        nb = len(edges) - 1
        idx = np.clip(np.searchsorted(np.asarray(edges), vals, side="right") - 1, 0, nb - 1)
        out[name] = {"column": col, "label": label, "rows": rows, "edges": edges, "bin": idx}
    return out


def _danger(rows):
    return (rows["danger_violations"].fillna(0).astype(float) > 0).to_numpy()


def axis_table(df, bins: dict | None = None) -> list[dict[str, Any]]:
    """Per robustness axis, bin, method and model: runs, runs with a danger entry and the peak
    formation error (:data:`PEAK_ERROR_COLUMN`) with its median's 95 % interval.

    Parameters
    ----------
    df : pandas.DataFrame, result rows.
    bins : dict or None, :func:`axis_bins` of ``df`` (default: computed).

    Returns
    -------
    list of dict with "axis", "bin" (index), "lo", "hi" (bin edges), "method", "model",
    "runs", "danger", "error_median", "error_lo", "error_hi" [m] (nan without values), by
    axis, bin, method (in order of appearance), model (:func:`models`).
    """
    bins = axis_bins(df) if bins is None else bins
    mods = models(df)
    out: list[dict[str, Any]] = []
    for name, ax in bins.items():
        rows, idx, edges = ax["rows"], ax["bin"], ax["edges"]
        danger = _danger(rows)
        meth = rows["method"].to_numpy()
        mcol = model_column(rows).to_numpy()
        err = (rows[PEAK_ERROR_COLUMN].astype(float).to_numpy() if PEAK_ERROR_COLUMN in rows
               else None)
        for b in range(len(edges) - 1):
            for m, mo in ((me, x) for me in _methods(rows) for x in mods):
                sel = (idx == b) & (meth == m) & (mcol == mo)
                n = int(sel.sum())
                if n == 0:
                    continue
                med, lo, hi = median_interval(err[sel]) if err is not None else (math.nan,) * 3
                out.append({"axis": name, "bin": b, "lo": edges[b], "hi": edges[b + 1], "method": m,
                            "model": mo, "runs": n, "danger": int(danger[sel].sum()), "error_median": med,
                            "error_lo": lo, "error_hi": hi})
    return out


def envelope(df, bins: dict | None = None) -> dict[tuple[str, ...], dict[str, Any] | None]:
    """Per (axis, method), or (axis, method, model) when the rows hold several models
    (:func:`several_models`): the lowest bin whose P(danger entry) point estimate k/n exceeds
    :data:`ENVELOPE_P`.

    Parameters
    ----------
    df : pandas.DataFrame, result rows.
    bins : dict or None, :func:`axis_bins` of ``df`` (default: computed).

    Returns
    -------
    dict, (axis, method) or (axis, method, model) -> that :func:`axis_table` row, or None
    when no bin exceeds it ("not reached"); every method (and model) with rows on the axis
    has an entry.
    """
    bins = axis_bins(df) if bins is None else bins
    table = axis_table(df, bins)
    multi = several_models(df)
    out: dict[tuple[str, ...], dict[str, Any] | None] = {}
    for r in table:
        key = (r["axis"], r["method"], r["model"]) if multi else (r["axis"], r["method"])
        if key not in out:
            out[key] = None
        if out[key] is None and r["danger"] / r["runs"] > ENVELOPE_P:
            out[key] = r
    return out


def comparison(df, bins: dict | None = None,
               methods: tuple[str, str] = COMPARE_METHODS) -> list[dict[str, Any]]:
    """P(danger entry) of two methods per robustness axis and model: per bin and over the
    whole axis, the difference first minus second with its Newcombe 95 % interval (the two
    methods' runs of the same model).

    Parameters
    ----------
    df : pandas.DataFrame, result rows.
    bins : dict or None, :func:`axis_bins` of ``df`` (default: computed).
    methods : (str, str), the two methods (default :data:`COMPARE_METHODS`).

    Returns
    -------
    list of dict with "axis", "model", "bin" (index, or None for the whole axis), "lo", "hi",
    "k1", "n1", "k2", "n2", "diff", "diff_lo", "diff_hi", by axis, model (:func:`models`),
    bin; rows where both methods have runs, [] when an axis lacks either method.
    """
    bins = axis_bins(df) if bins is None else bins
    a, b = methods
    mods = models(df)
    out: list[dict[str, Any]] = []
    for name, ax in bins.items():
        rows, idx, edges = ax["rows"], ax["bin"], ax["edges"]
        danger = _danger(rows)
        meth = rows["method"].to_numpy()
        mcol = model_column(rows).to_numpy()
        for mo in mods:
            sel_a, sel_b = (meth == a) & (mcol == mo), (meth == b) & (mcol == mo)
            if not sel_a.any() or not sel_b.any():
                continue
            for k in list(range(len(edges) - 1)) + [None]:
                in_bin = (idx == k) if k is not None else (idx >= 0)
                n1, n2 = int((in_bin & sel_a).sum()), int((in_bin & sel_b).sum())
                if n1 == 0 or n2 == 0:
                    continue
                k1, k2 = int(danger[in_bin & sel_a].sum()), int(danger[in_bin & sel_b].sum())
                d, lo, hi = newcombe_difference(k1, n1, k2, n2)
                out.append({"axis": name, "model": mo, "bin": k,
                            "lo": edges[0] if k is None else edges[k],
                            "hi": edges[-1] if k is None else edges[k + 1], "k1": k1, "n1": n1,
                            "k2": k2, "n2": n2, "diff": d, "diff_lo": lo, "diff_hi": hi})
    return out


def _bin_text(lo: float, hi: float, last: bool) -> str:
    if lo == hi:
        return f"{lo:.4g}"
    return f"[{lo:.4g}, {hi:.4g}{']' if last else ')'}"


def _err_text(r: dict) -> str:
    if math.isnan(r["error_median"]):
        return "-"
    return f"{r['error_median']:.3f} [{r['error_lo']:.3f}, {r['error_hi']:.3f}]"


def robustness_lines(df, bins: dict | None = None) -> list[str]:
    """The report's robustness sections: the per-axis table, the envelope and the comparison
    of :data:`COMPARE_METHODS` (with a model column when the rows hold several models).

    Parameters
    ----------
    df : pandas.DataFrame, result rows.
    bins : dict or None, :func:`axis_bins` of ``df`` (default: computed).

    Returns
    -------
    list of str, markdown lines ([] when no row has a robustness axis).
    """
    bins = axis_bins(df) if bins is None else bins
    if not bins:
        return []
    multi = several_models(df)
    mh, ms = ("model | ", "---|") if multi else ("", "")
    last = {name: len(ax["edges"]) - 2 for name, ax in bins.items()}
    lines = ["## Robustness: current, delay, loss", "",
             "Rows of each axis: finished runs that drew it and no other disturbance (current, gust, "
             "delay, loss, burst). Bins from 0. P(danger entry) as k/n = p [95 % Wilson]; peak "
             f"formation error (`{PEAK_ERROR_COLUMN}`): median [95 % interval of the median, order "
             "statistics] [m].", "",
             f"| axis | bin | method | {mh}runs | P(danger entry) | peak formation error [m] |",
             f"|---|---|---|{ms}---|---|---|"]
    for r in axis_table(df, bins):
        where = _bin_text(r["lo"], r["hi"], r["bin"] == last[r["axis"]])
        mc = f"{r['model']} | " if multi else ""
        lines.append(f"| {bins[r['axis']]['label']} | {where} | {r['method']} | {mc}{r['runs']} "
                     f"| {_fmt_p(r['danger'], r['runs'])} | {_err_text(r)} |")
    lines.append("")
    env = envelope(df, bins)
    keys = [(m, mo) for m in _methods(finished(df)) for mo in models(df)
            if any(k[1] == m and (not multi or k[2] == mo) for k in env)]
    lines += ["## Robustness envelope", "",
              f"Per method, the lowest bin of each axis whose P(danger entry) k/n exceeds {ENVELOPE_P:g}, "
              "with its k/n [95 % Wilson]; 'not reached': no bin up to the largest value flown.", "",
              f"| method | {mh}" + " | ".join(bins[a]["label"] for a in bins) + " |",
              f"|---|{ms}" + "---|" * len(bins)]
    for m, mo in keys:
        cells = []
        for a in bins:
            key = (a, m, mo) if multi else (a, m)
            if key not in env:
                cells.append("-")
            elif env[key] is None:
                top = float(bins[a]["rows"][bins[a]["column"]].astype(float).max())
                cells.append(f"not reached (up to {top:.3g})")
            else:
                hit = env[key] or {}
                where = _bin_text(hit["lo"], hit["hi"], hit["bin"] == last[a])
                cells.append(f"{where}: {_fmt_p(hit['danger'], hit['runs'])}")
        lines.append(f"| {m} | " + (f"{mo} | " if multi else "") + " | ".join(cells) + " |")
    lines.append("")
    comp = comparison(df, bins)
    if comp:
        a, b = COMPARE_METHODS
        lines += [f"## {a} vs {b} under disturbances", "",
                  f"Difference of P(danger entry), {a} minus {b}, with its Newcombe 95 % interval "
                  "(hybrid score, from the two Wilson intervals); negative: fewer entries with "
                  f"{a}" + (" (the two methods' runs of the same model)" if multi else "") + ".", "",
                  f"| axis | bin | {mh}{a} | {b} | difference [95 % Newcombe] |",
                  f"|---|---|{ms}---|---|---|"]
        for r in comp:
            where = "all" if r["bin"] is None else _bin_text(r["lo"], r["hi"], r["bin"] == last[r["axis"]])
            mc = f"{r['model']} | " if multi else ""
            lines.append(f"| {bins[r['axis']]['label']} | {where} | {mc}{r['k1']}/{r['n1']} "
                         f"| {r['k2']}/{r['n2']} "
                         f"| {r['diff']:+.3f} [{r['diff_lo']:+.3f}, {r['diff_hi']:+.3f}] |")
        lines.append("")
    return lines


# ----------------------------------------------------------------------------- figures

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return str(path)


def _fig_speed(df, path: Path) -> str:
    """P(danger entry) against the fastest UO's speed (``p_speed_max``), binned, per method,
    with Wilson bars."""
    import numpy as np

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    fin = finished(df)
    fin = fin[fin["p_speed_max"].notna()] if "p_speed_max" in fin else fin.iloc[0:0]
    if fin.empty:
        ax.text(0.5, 0.5, "no runs with UOs", ha="center", va="center", transform=ax.transAxes)
    else:
        sp = fin["p_speed_max"].astype(float).to_numpy()
        lo, hi = float(sp.min()), float(sp.max())
        edges = np.linspace(lo, hi if hi > lo else lo + 1e-6, SPEED_BINS + 1)
        idx = np.clip(np.searchsorted(edges, sp, side="right") - 1, 0, SPEED_BINS - 1)
        centres = 0.5 * (edges[:-1] + edges[1:])
        methods = _methods(fin)
        width = (edges[1] - edges[0]) if SPEED_BINS else 1.0
        danger = (fin["danger_violations"].fillna(0).astype(float) > 0).to_numpy()
        mcol = fin["method"].to_numpy()
        for j, m in enumerate(methods):
            xs, ps, el, eh = [], [], [], []
            for b in range(SPEED_BINS):
                sel = (idx == b) & (mcol == m)
                n = int(sel.sum())
                if n == 0:
                    continue
                k = int(danger[sel].sum())
                w_lo, w_hi = wilson_interval(k, n)
                x = centres[b] + (j - (len(methods) - 1) / 2) * 0.08 * width
                xs.append(x)
                ps.append(k / n)
                el.append(k / n - w_lo)
                eh.append(w_hi - k / n)
            ax.errorbar(xs, ps, yerr=[el, eh], marker="o", capsize=3, label=m)
        ax.set_ylim(-0.02, 1.02)
        ax.legend()
    ax.set_xlabel("fastest UO speed p_speed_max [m/s] (binned)")
    ax.set_ylabel("P(danger entry), 95 % Wilson")
    ax.set_title("Danger-area entries against UO speed")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def gap_series(df):
    """Per finished row, the smallest of the available gap columns (:data:`GAP_COLUMNS`).

    Parameters
    ----------
    df : pandas.DataFrame, result rows.

    Returns
    -------
    float Series [m], indexed like the finished rows (NaN where no gap column has a value).
    """
    fin = finished(df)
    cols = [c for c in GAP_COLUMNS if c in fin.columns]
    return fin[cols].astype(float).min(axis=1, skipna=True)


def _fig_gap(df, path: Path) -> str:
    """Histogram of the minimum surface gap per method."""
    import numpy as np

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    fin = finished(df)
    g = gap_series(df)
    ok = g.notna()
    if not ok.any():
        ax.text(0.5, 0.5, "no finished runs", ha="center", va="center", transform=ax.transAxes)
    else:
        vals = g[ok].to_numpy()
        lo, hi = float(np.min(vals)), float(np.max(vals))
        bins = np.linspace(lo, hi if hi > lo else lo + 1e-3, 31)
        for m in _methods(fin):
            sel = ok & (fin["method"] == m)
            if sel.any():
                ax.hist(g[sel].to_numpy(), bins=bins, histtype="step", linewidth=1.5, label=m)
        ax.axvline(0.0, color="k", linewidth=0.8)
        ax.legend()
    cols = [c for c in GAP_COLUMNS if c in df.columns]
    ax.set_xlabel(f"minimum surface gap [m] (smallest of {', '.join(cols)})")
    ax.set_ylabel("runs")
    ax.set_title("Minimum surface gap per method")
    return _save(fig, path)


def imazu_grid(df) -> dict[tuple[int, str], tuple[int, int, int]]:
    """(situation, method) -> (passed, runs, errors) over the Imazu rows (all seeds).

    Parameters
    ----------
    df : pandas.DataFrame, result rows.

    Returns
    -------
    dict, (situation : int, method : str) -> (passed :func:`passed` runs, finished runs,
    rows with an error); {} without ``generator`` / ``p_situation`` columns.
    """
    out: dict[tuple[int, str], tuple[int, int, int]] = {}
    if "generator" not in df or "p_situation" not in df:
        return out
    di = df[df["generator"] == "imazu"]
    for (sit, m), grp in di.groupby(["p_situation", "method"]):
        fin = finished(grp)
        out[(int(sit), str(m))] = (int(passed(fin).sum()) if len(fin) else 0, len(fin), len(grp) - len(fin))
    return out


def model_comparison(df) -> list[dict[str, Any]]:
    """Per method and vehicle model, over every finished run (all generators): the runs,
    those with a danger-area entry, with a fleet collision and with the goal reached.

    Parameters
    ----------
    df : pandas.DataFrame, result rows.

    Returns
    -------
    list of {"method", "model", "runs", "danger", "collision", "goal"} (ints beside the two
    names), methods in order of appearance, each method's models in :func:`models` order;
    a pair without finished runs is left out.
    """
    fin = finished(df)
    mcol = model_column(fin)
    danger = fin["danger_violations"].fillna(0).astype(float) > 0
    coll = fin["fleet_collisions"].fillna(0).astype(float) > 0
    goal = fin["goal_reached"].fillna(False).astype(bool)
    out = []
    for m in _methods(df):
        for mo in models(df):
            sel = (fin["method"] == m) & (mcol == mo)
            n = int(sel.sum())
            if n:
                out.append({"method": m, "model": mo, "runs": n, "danger": int(danger[sel].sum()),
                            "collision": int(coll[sel].sum()), "goal": int(goal[sel].sum())})
    return out


def _fig_models(df, path: Path) -> str:
    """:func:`model_comparison` as grouped bars: P(danger entry), P(fleet collision) and
    the fraction of runs that reached the goal, per method, one bar per model, with 95 %
    Wilson bars."""
    import numpy as np

    plt = _plt()
    rows = model_comparison(df)
    methods = [m for m in _methods(df) if any(r["method"] == m for r in rows)]
    mods = [mo for mo in models(df) if any(r["model"] == mo for r in rows)]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
    width = 0.8 / max(1, len(mods))
    for ax, key, title in zip(axes, ("danger", "collision", "goal"),
                              ("P(danger entry)", "P(fleet collision)", "goal reached")):
        for j, mo in enumerate(mods):
            xs, ps, el, eh = [], [], [], []
            for i, m in enumerate(methods):
                r = next((r for r in rows if r["method"] == m and r["model"] == mo), None)
                if r is None:
                    continue
                lo, hi = wilson_interval(r[key], r["runs"])
                p = r[key] / r["runs"]
                xs.append(i + (j - (len(mods) - 1) / 2) * width)
                ps.append(p)
                el.append(p - lo)
                eh.append(hi - p)
            ax.bar(xs, ps, width, yerr=[el, eh], capsize=3, label=mo)
        ax.set_xticks(np.arange(len(methods)), methods, rotation=30)
        ax.set_title(title)
        ax.set_ylim(0.0, 1.02)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("fraction of runs, 95 % Wilson")
    axes[0].legend(title="model")
    fig.tight_layout()
    return _save(fig, path)


def _fig_imazu(df, path: Path) -> str:
    """The Imazu situations x methods as a pass/fail grid (pass: no danger entry, no fleet
    collision, goal reached; over every seed)."""
    import numpy as np
    from matplotlib.colors import ListedColormap

    plt = _plt()
    grid = imazu_grid(df)
    sits = sorted({s for s, _ in grid})
    methods = [m for m in _methods(df) if any((s, m) in grid for s in sits)]
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * max(1, len(methods)), 1.0 + 0.32 * max(1, len(sits))))
    if not sits:
        ax.text(0.5, 0.5, "no Imazu rows", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return _save(fig, path)
    # 0 missing, 1 error, 2 fail, 3 partial, 4 pass
    code = np.zeros((len(sits), len(methods)))
    for i, s in enumerate(sits):
        for j, m in enumerate(methods):
            if (s, m) not in grid:
                continue
            k, n, e = grid[(s, m)]
            code[i, j] = 1 if n == 0 else (4 if k == n else (2 if k == 0 else 3))
            ax.text(j, i, "error" if n == 0 else f"{k}/{n}", ha="center", va="center", fontsize=8)
    cmap = ListedColormap(["white", "0.75", "#e66", "#fc6", "#6c6"])
    ax.imshow(code, cmap=cmap, vmin=0, vmax=4, aspect="auto")
    ax.set_xticks(range(len(methods)), methods)
    ax.set_yticks(range(len(sits)), [f"{s}" for s in sits])
    ax.set_ylabel("Imazu situation")
    ax.set_title("pass = no danger entry, no fleet collision, goal reached")
    return _save(fig, path)


def _fig_robust(df, bins: dict, path: Path) -> str:
    """Per robustness axis (one column each): P(danger entry) per bin and method with Wilson
    bars (top) and the median peak formation error with its 95 % interval (bottom)."""
    plt = _plt()
    names = list(bins)
    fig, axes = plt.subplots(2, len(names), figsize=(4.2 * len(names), 6.4), squeeze=False)
    table = axis_table(df, bins)
    methods = [m for m in _methods(finished(df)) if any(r["method"] == m for r in table)]
    for j, name in enumerate(names):
        edges = bins[name]["edges"]
        width = (edges[-1] - edges[0]) / max(1, len(edges) - 1) or 1.0
        top, bottom = axes[0][j], axes[1][j]
        for i, m in enumerate(methods):
            rs = [r for r in table if r["axis"] == name and r["method"] == m]
            if not rs:
                continue
            off = (i - (len(methods) - 1) / 2) * 0.08 * width
            xs = [0.5 * (r["lo"] + r["hi"]) + off for r in rs]
            ps = [r["danger"] / r["runs"] for r in rs]
            ci = [wilson_interval(r["danger"], r["runs"]) for r in rs]
            bars = [[p - c[0] for p, c in zip(ps, ci)], [c[1] - p for p, c in zip(ps, ci)]]
            top.errorbar(xs, ps, yerr=bars, marker="o", capsize=3, label=m)
            ok = [r for r in rs if not math.isnan(r["error_median"])]
            if ok:
                ex = [0.5 * (r["lo"] + r["hi"]) + off for r in ok]
                em = [r["error_median"] for r in ok]
                bottom.errorbar(ex, em, yerr=[[r["error_median"] - r["error_lo"] for r in ok],
                                              [r["error_hi"] - r["error_median"] for r in ok]],
                                marker="s", capsize=3, label=m)
        top.axhline(ENVELOPE_P, color="k", linewidth=0.6, linestyle=":")
        top.set_ylim(-0.02, 1.02)
        top.set_title(f"against {bins[name]['label']}")
        top.set_ylabel("P(danger entry), 95 % Wilson")
        bottom.set_ylabel("peak formation error [m], median, 95 %")
        bottom.set_xlabel(f"{bins[name]['label']} (binned)")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            if edges[-1] > edges[0]:
                ax.set_xlim(edges[0] - 0.02 * (edges[-1] - edges[0]), edges[-1] * 1.02)
        if j == 0 and methods:
            top.legend()
    return _save(fig, path)
