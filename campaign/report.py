"""`formca report DIR`: tables and figures of a sweep from DIR/results.parquet.

Reads the table with pandas; writes DIR/report.md and three figures (matplotlib, Agg):
``p_danger_vs_speed.png``, ``min_gap_hist.png``, ``imazu_grid.png``. Every number is
defined in docs/campaigns.md (section "The report").
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from campaign.stats import wilson_interval
from formats.errors import InputError

REPORT = "report.md"
FIG_SPEED = "p_danger_vs_speed.png"
FIG_GAP = "min_gap_hist.png"
FIG_IMAZU = "imazu_grid.png"

#: Gap columns shown when present (the first is always in summary.json).
GAP_COLUMNS = ("min_separation_m", "min_vehicle_uo_gap_m", "min_vehicle_obstacle_gap_m")

#: Number of UO-speed bins of the P(danger entry) figure.
SPEED_BINS = 6

GENERATOR_TITLES = {"imazu": "Imazu situations", "random": "Random encounters",
                    "missions": "Mission files"}
CLASS_ORDER = ("head-on", "crossing", "overtaking", "multi", "none", "mission")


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
    """One dict per (generator, class, method) of ``df``, plus an ``all`` class per generator
    and method when it has several classes: the numbers of the report's tables.

    Parameters
    ----------
    df : pandas.DataFrame, all result rows, errors included.

    Returns
    -------
    list of dict with "generator", "class", "method", "rows", "runs" (finished), "errors",
    "danger" / "collision" / "goal" (runs with a danger entry / a fleet collision / the goal
    reached), a "median / worst" text [m] per present :data:`GAP_COLUMNS` column,
    "peak_error" and "final_error" (the same [m]), "time_to_goal" [s] and "extra_path" [m]
    (medians over the runs that reached the goal, "-" without such runs).
    """
    out: list[dict[str, Any]] = []
    if df.empty:
        return out
    for gen in sorted(df["generator"].dropna().unique(), key=lambda g: list(GENERATOR_TITLES).index(g)
                      if g in GENERATOR_TITLES else 99):
        dg = df[df["generator"] == gen]
        classes = sorted(dg["encounter_class"].dropna().unique(),
                         key=lambda c: CLASS_ORDER.index(c) if c in CLASS_ORDER else 99)
        if len(classes) > 1:
            classes = classes + ["all"]
        for klass in classes:
            dc = dg if klass == "all" else dg[dg["encounter_class"] == klass]
            for method in _methods(df):
                dm = dc[dc["method"] == method]
                if dm.empty:
                    continue
                fin = finished(dm)
                n = len(fin)
                danger = int((fin["danger_violations"].fillna(0).astype(float) > 0).sum()) if n else 0
                coll = (int((fin["fleet_collisions"].fillna(0).astype(float) > 0).sum())
                        if n and "fleet_collisions" in fin else 0)
                goal = fin["goal_reached"].fillna(False).astype(bool) if n else None
                row = {"generator": gen, "class": klass, "method": method, "rows": len(dm),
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
    """P(danger entry) and P(fleet collision) per (generator, method), split by whether the
    encounter injects a fault (``p_n_faults > 0``): a runaway or broken-down vehicle is not
    under avoidance, so the no-fault rows are the method's own record. Only generators whose
    rows carry ``p_n_faults`` (the random generator) appear.

    Parameters
    ----------
    df : pandas.DataFrame, all result rows (only the finished ones are counted).

    Returns
    -------
    list of dict with "generator", "faults" ("none" or "one or more"), "method", "runs",
    "danger" (runs with a danger entry) and "collision" (runs with a fleet collision).
    """
    out: list[dict[str, Any]] = []
    if df.empty or "p_n_faults" not in df:
        return out
    fin = finished(df)
    fin = fin[fin["p_n_faults"].notna()]
    for gen in sorted(fin["generator"].dropna().unique()):
        dg = fin[fin["generator"] == gen]
        for faulted, label in ((False, "none"), (True, "one or more")):
            dsel = dg[(dg["p_n_faults"].astype(float) > 0) == faulted]
            for method in _methods(df):
                dm = dsel[dsel["method"] == method]
                if dm.empty:
                    continue
                out.append({"generator": gen, "faults": label, "method": method,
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
    figs = [_fig_speed(df, out / FIG_SPEED), _fig_gap(df, out / FIG_GAP), _fig_imazu(df, out / FIG_IMAZU)]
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
    gap_cols = [c for c in GAP_COLUMNS if c in df.columns]
    head = (["class", "method", "runs", "errors", "P(danger entry)", "P(fleet collision)", "goal reached"]
            + [c.replace("_m", "").replace("_", " ") + " [m]" for c in gap_cols]
            + ["peak formation error [m]", "final formation error [m]", "time to goal [s]", "extra path [m]"])
    for gen in [g for g in GENERATOR_TITLES if any(r["generator"] == g for r in rows)] + \
            sorted({r["generator"] for r in rows} - set(GENERATOR_TITLES)):
        lines += [f"## {GENERATOR_TITLES.get(gen, gen)}", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in (r for r in rows if r["generator"] == gen):
            cells = [r["class"], r["method"], str(r["runs"]), str(r["errors"]),
                     _fmt_p(r["danger"], r["runs"]), _fmt_p(r["collision"], r["runs"]),
                     f"{r['goal']}/{r['runs']}" if r["runs"] else "-"]
            cells += [r.get(c, "-") for c in gap_cols]
            cells += [r["peak_error"], r["final_error"], r["time_to_goal"], r["extra_path"]]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    frows = fault_rows(df)
    if frows:
        lines += ["## With and without a fault", "",
                  "| generator | faults | method | runs | P(danger entry) | P(fleet collision) |",
                  "|---|---|---|---|---|---|"]
        for r in frows:
            lines.append(f"| {GENERATOR_TITLES.get(r['generator'], r['generator'])} | {r['faults']} "
                         f"| {r['method']} | {r['runs']} | {_fmt_p(r['danger'], r['runs'])} "
                         f"| {_fmt_p(r['collision'], r['runs'])} |")
        lines.append("")
    if n_err:
        lines += ["## Errors", "", "| method | kind | error | rows |", "|---|---|---|---|"]
        errs = df[df["error"].notna()].groupby(["method", "error_kind", "error"]).size()
        for (m, k, e), c in errs.items():
            lines.append(f"| {m} | {k} | {str(e).replace('|', '/')} | {c} |")
        lines.append("")
    lines += ["## Figures", ""]
    for title, f in zip(("P(danger entry) against UO speed", "Minimum surface gap per method",
                         "Imazu situations x methods"), figs):
        lines += [f"![{title}]({Path(f).name})", ""]
    path = out / REPORT
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    tmp.replace(path)
    return str(path)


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
