"""The report: the Wilson interval against published values; report.md's tables count runs,
errors and entries right and print the right intervals; the figures are written."""

from __future__ import annotations

import math
import re

import pytest

from campaign.report import FIG_GAP, FIG_IMAZU, FIG_SPEED, imazu_grid, load_results, write_report
from campaign.results import write_table
from campaign.stats import wilson_interval


@pytest.mark.parametrize("k,n,lo,hi", [
    # Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (Wilson score)
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
    # closed forms: k = 0 -> [0, z^2 / (n + z^2)], k = n -> [n / (n + z^2), 1]
    (0, 10, 0.0, 1.959963984540054 ** 2 / (10 + 1.959963984540054 ** 2)),
    (10, 10, 10 / (10 + 1.959963984540054 ** 2), 1.0),
])
def test_wilson_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    # 4 decimals published
    assert got[0] == pytest.approx(lo, abs=5e-5) and got[1] == pytest.approx(hi, abs=5e-5)


def test_wilson_edges():
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(1 - hi, abs=1e-15)          # symmetric about 1/2
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def _row(task, method, klass, gen="random", *, danger=0, coll=0, goal=True, gap=0.5, speed=1.0,
         error=None, sit=None, t=60.0, faults=0):
    base = {"task": task, "encounter": task.split(".")[0], "generator": gen, "encounter_class": klass,
            "method": method, "seed": 0, "error": error, "error_kind": "task" if error else None,
            "p_speed_max": speed, "p_situation": sit,
            "p_n_faults": faults if gen == "random" else None}
    if error:
        return base
    base.update(danger_violations=danger, fleet_collisions=coll, collisions=coll, goal_reached=goal,
                min_separation_m=gap, max_formation_error_m=1.0 + gap, final_formation_error_m=0.01,
                sim_time_s=t, extra_path_m=2.0, rv_path_m=122.0, route_m=120.0)
    return base


@pytest.fixture()
def results_dir(tmp_path):
    rows = []
    # random crossing, predictive: 10 runs, 3 with danger entries, 1 with a fleet collision
    for i in range(10):
        rows.append(_row(f"random-s1-{i:05d}.predictive.s0", "predictive", "crossing",
                         danger=int(i < 3), coll=int(i == 0), gap=0.1 * i, speed=0.5 + 0.1 * i,
                         goal=i != 9, t=60.0 + i, faults=int(i < 2)))
    # random crossing, paper: 4 runs all with entries, plus 2 errors
    for i in range(4):
        rows.append(_row(f"random-s1-{i:05d}.paper.s0", "paper", "crossing", danger=2, gap=-0.2))
    rows.append(_row("random-s1-00004.paper.s0", "paper", "crossing", error="RuntimeError: boom"))
    rows.append(_row("random-s1-00005.paper.s0", "paper", "crossing", error="RuntimeError: boom"))
    # Imazu 1 and 2 x two methods
    rows.append(_row("imazu-01.predictive.s0", "predictive", "head-on", "imazu", sit=1))
    rows.append(_row("imazu-02.predictive.s0", "predictive", "crossing", "imazu", sit=2, danger=1))
    rows.append(_row("imazu-01.paper.s0", "paper", "head-on", "imazu", sit=1, coll=1))
    rows.append(_row("imazu-02.paper.s0", "paper", "crossing", "imazu", sit=2, error="MethodUnavailable: x"))
    write_table(rows, tmp_path / "results.parquet")
    return tmp_path


def _table(md: str, title: str) -> list[list[str]]:
    part = md.split(f"## {title}\n")[1].split("\n## ")[0]
    return [[c.strip() for c in line.strip("|").split("|")] for line in part.splitlines()
            if line.startswith("|") and not line.startswith("|---")][1:]


def test_report_tables_counts_and_intervals(results_dir):
    path = write_report(results_dir)
    md = open(path, encoding="utf-8").read()
    assert md.startswith("# Campaign report")
    assert "20 rows from `results.parquet`: 17 runs, 3 errors (3 task)." in md
    rnd = {(r[0], r[1]): r for r in _table(md, "Random encounters")}
    pred = rnd[("crossing", "predictive")]
    lo, hi = wilson_interval(3, 10)
    assert pred[2:5] == ["10", "0", f"3/10 = 0.300 [{lo:.3f}, {hi:.3f}]"]
    lo, hi = wilson_interval(1, 10)
    assert pred[5] == f"1/10 = 0.100 [{lo:.3f}, {hi:.3f}]"
    assert pred[6] == "9/10"                                    # goal reached
    assert pred[7] == "0.450 / 0.000"                           # gap median / worst
    assert pred[-2] == "64.0"                                   # median sim time of the 9 goal runs
    paper = rnd[("crossing", "paper")]
    lo, hi = wilson_interval(4, 4)
    assert paper[2:5] == ["4", "2", f"4/4 = 1.000 [{lo:.3f}, {hi:.3f}]"]
    imz = {(r[0], r[1]): r for r in _table(md, "Imazu situations")}
    assert imz[("all", "paper")][2:4] == ["1", "1"] and imz[("crossing", "paper")][2] == "0"
    err = _table(md, "Errors")
    assert ["paper", "task", "RuntimeError: boom", "2"] in err
    for fig in (FIG_SPEED, FIG_GAP, FIG_IMAZU):
        data = (results_dir / fig).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, fig
        assert f"]({fig})" in md


def test_report_splits_runs_with_and_without_a_fault(results_dir):
    md = open(write_report(results_dir), encoding="utf-8").read()
    rows = {(r[1], r[2]): r for r in _table(md, "With and without a fault")}
    assert set(rows) == {("none", "predictive"), ("one or more", "predictive"), ("none", "paper")}
    lo, hi = wilson_interval(1, 8)                  # predictive, runs 2-9: run 2 entered
    assert rows[("none", "predictive")][3:] == ["8", f"1/8 = 0.125 [{lo:.3f}, {hi:.3f}]",
                                                f"0/8 = 0.000 [0.000, {wilson_interval(0, 8)[1]:.3f}]"]
    assert rows[("one or more", "predictive")][3:5] == ["2", "2/2 = 1.000 [0.342, 1.000]"]
    assert rows[("none", "paper")][3] == "4"        # the paper's two errors are not runs
    assert all(r[0] == "Random encounters" for r in rows.values())


def test_imazu_grid_cells(results_dir):
    grid = imazu_grid(load_results(results_dir))
    assert grid == {(1, "predictive"): (1, 1, 0), (2, "predictive"): (0, 1, 0),
                    (1, "paper"): (0, 1, 0), (2, "paper"): (0, 0, 1)}


def test_report_cli_without_results_exit_2(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "formca", "report", str(tmp_path)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and re.match(r"formca report: error: .*no results\.parquet", r.stderr)
    assert r.stderr.count("\n") == 1
