"""`formca plan` as a user runs it (subprocess, real OMPL/FCL): summary, files, exit codes 0/1/2,
and nothing written on failure."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "maps" / "paper.yaml"
pytestmark = pytest.mark.scenario


def formca(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "formca.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=cwd)


def test_plan_paper_summary_schedule_and_plot(tmp_path):
    out = formca("plan", str(PAPER), "-o", "s.yaml", "--plot", "p.png", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    for needle in ("route: 206.8", "lateral-2.0: w_F 7.6 m >= w_C 6.4 m", "single-file",
                   "switches: s = ", "min clearance", "planning time", "collision_free true"):
        assert needle in text, (needle, text)
    assert len(text.splitlines()) <= 20  # "a short human summary"
    sched = (tmp_path / "s.yaml").read_text()
    assert "collision_free: true" in sched and "reason:" in sched
    png = (tmp_path / "p.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png", "s.yaml"]  # no temp left


def test_mission_flag_and_default_output(tmp_path):
    # the paper mission file gives the same fleet as the default: same schedule bytes
    a = formca("plan", str(PAPER), cwd=tmp_path)
    assert a.returncode == 0, a.stderr
    default = tmp_path / "paper.schedule.yaml"
    assert default.exists() and "paper.schedule.yaml" in a.stdout
    b = formca("plan", str(PAPER), "--mission", str(ROOT / "missions" / "paper.yaml"), "-o", "m.yaml",
               cwd=tmp_path)
    assert b.returncode == 0, b.stderr
    assert (tmp_path / "m.yaml").read_bytes() == default.read_bytes()


def test_bad_input_exit_2_and_nothing_written(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nbounds: [0, 0, 10, 10]\nstart: [1, 1]\ngoal: [9, 9]\ncolour: red\n")
    for args in ([str(bad)], [str(tmp_path / "missing.yaml")], [str(PAPER), "--planner", "Nope"],
                 [str(PAPER), "--time-limit", "0"]):
        out = formca("plan", *args, "-o", "x.yaml", "--plot", "x.png", cwd=tmp_path)
        assert out.returncode == 2, (args, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
        assert not (tmp_path / "x.yaml").exists() and not (tmp_path / "x.png").exists()
    assert "colour" in formca("plan", str(bad), cwd=tmp_path).stderr


def test_no_path_exit_1_and_no_schedule_written(tmp_path):
    # exit 1, one line; the schedule is not written; --plot draws the failure instead
    walled = tmp_path / "walled.yaml"
    walled.write_text(
        "name: walled\nbounds: [0, 0, 40, 20]\nstart: [5, 10]\ngoal: [35, 10]\n"
        "obstacles:\n  - box: {center: [20, 10], size: [2, 20]}\n")
    for plot in ((), ("--plot", "w.png")):
        out = formca("plan", str(walled), "-o", "w.yaml", *plot, "--time-limit", "0.2",
                     cwd=tmp_path)
        assert out.returncode == 1, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
        assert not (tmp_path / "w.yaml").exists()
        assert (tmp_path / "w.png").exists() == bool(plot)


def test_plot_of_a_failure_marks_the_narrowest_place(tmp_path):
    # a 2.0 m gap (the route needs 2 x 1.05 m): exit 1 naming the narrowest place, and the
    # plot marks it (red) in the gap and shows the message
    gap = tmp_path / "gap.yaml"
    gap.write_text(
        "name: gap\nbounds: [0, 0, 60, 40]\nstart: [5, 20]\ngoal: [55, 20]\nobstacles:\n"
        "  - box: {center: [30, 9.5], size: [3, 19]}\n"
        "  - box: {center: [30, 30.5], size: [3, 19]}\n")
    out = formca("plan", str(gap), "-o", "g.yaml", "--plot", "g.png", cwd=tmp_path)
    assert out.returncode == 1
    assert "the widest way keeps 1.00 m" in out.stderr and "at (2" in out.stderr
    import matplotlib.image as mpimg

    img = mpimg.imread(tmp_path / "g.png")
    red = (img[..., 0] > 0.8) & (img[..., 1] < 0.35) & (img[..., 2] < 0.35)
    assert red.sum() > 50                                    # the mark is drawn
    assert "plot of the failure written to g.png" in out.stdout


def test_passage_too_narrow_exit_1(tmp_path):
    # a 1.9 m slit: OMPL may find no route with 1.05 m clearance either way; exit 1, no file
    slit = tmp_path / "slit.yaml"
    slit.write_text(
        "name: slit\nbounds: [0, 0, 40, 20]\nstart: [5, 10]\ngoal: [35, 10]\nobstacles:\n"
        "  - box: {center: [20, 4.525], size: [4, 9.05]}\n"
        "  - box: {center: [20, 15.475], size: [4, 9.05]}\n")
    out = formca("plan", str(slit), "-o", "w.yaml", "--time-limit", "0.2", cwd=tmp_path)
    assert out.returncode == 1, out.stderr
    assert not (tmp_path / "w.yaml").exists()
