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


def test_no_path_exit_1_and_nothing_written(tmp_path):
    walled = tmp_path / "walled.yaml"
    walled.write_text(
        "name: walled\nbounds: [0, 0, 40, 20]\nstart: [5, 10]\ngoal: [35, 10]\n"
        "obstacles:\n  - box: {center: [20, 10], size: [2, 20]}\n")
    out = formca("plan", str(walled), "-o", "w.yaml", "--plot", "w.png", "--time-limit", "0.2",
                 cwd=tmp_path)
    assert out.returncode == 1, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert not (tmp_path / "w.yaml").exists() and not (tmp_path / "w.png").exists()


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
