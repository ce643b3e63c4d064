"""The kernel warm-up (executor/warmup.py): after `formca warmup`, a new process runs the
repository's missions without compiling a single kernel, and the CLI says what it did."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.executor.conftest import MISSIONS, ROOT

pytestmark = pytest.mark.scenario

# each short enough to keep the test cheap, together they reach Level 2 off and on, the
# predictive policy with its side-steps and evasions, faults and a 20-vehicle fleet
RUNS = (("paper.yaml", 20.0), ("scenarios/six_uos.yaml", 40.0),
        ("scenarios/fig5a_runaway.yaml", 30.0), ("scenarios/scale_20v_10uo.yaml", 15.0),
        ("scenarios/rv_breakdown.yaml", 30.0), ("canal.yaml", 20.0))

CHILD = """
import sys, tempfile
from dataclasses import replace
from formats.mission import load_mission
from executor.runtime import run
from executor import warmup
assert warmup.is_warm(), "not warm"
for name, dur in {runs!r}:
    m = replace(load_mission({missions!r} + "/" + name), duration_s=dur)
    with tempfile.TemporaryDirectory() as d:
        run(m, None, out_dir=d, plots=False)
print("misses", warmup.cache_misses())
for n, disp in warmup.kernels():
    if sum(disp._cache_misses.values()):
        print("compiled", n, file=sys.stderr)
"""


def _warmup(*args):
    return subprocess.run([sys.executable, "-m", "formca", "warmup", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=900)


def test_warmed_process_compiles_no_kernel():
    r = _warmup()
    assert r.returncode == 0, r.stderr
    assert "formca warmup: kernels" in r.stdout and "Traceback" not in r.stderr
    again = _warmup()
    assert again.returncode == 0 and "already compiled" in again.stdout
    child = subprocess.run([sys.executable, "-c", CHILD.format(runs=RUNS, missions=str(MISSIONS))],
                           cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert child.returncode == 0, child.stderr[-2000:]
    assert "misses 0" in child.stdout, child.stderr[-2000:]


def test_kernel_list_covers_every_module():
    from executor import warmup

    names = [n for n, _ in warmup.kernels()]
    assert len(names) == len(set(names))
    for mod in warmup.KERNEL_MODULES:
        assert any(n.startswith(mod + ".") for n in names), mod
    # a SHA-256 hex digest; the eight scenes docs/performance.md lists
    assert len(warmup._digest()) == 64 and len(warmup.scenes()) == 8


def test_execute_warms_up_first_when_not_done(tmp_path):
    # without the warm-up stamp (a fresh install), `formca execute` runs the warm-up first,
    # says so in one line each before and after, and records it for the next process
    from executor import warmup

    if not warmup.is_warm():
        assert _warmup().returncode == 0
    stamp = warmup.stamp_path()
    saved = stamp.read_text()
    stamp.unlink()
    try:
        r = subprocess.run([sys.executable, "-m", "formca", "execute",
                            str(MISSIONS / "scenarios" / "uo_head_on.yaml"), "--duration", "5",
                            "--no-plots", "--out", str(tmp_path / "o")],
                           cwd=ROOT, capture_output=True, text=True, timeout=900)
        assert r.returncode == 1 and "goal not reached" in r.stderr, r.stderr[-2000:]  # 5 s
        lines = [ln for ln in r.stderr.splitlines() if ln.startswith("formca: ")]
        assert lines[0].startswith("formca: compiling kernels (once per install")
        assert any(ln.startswith("formca: kernels compiled in ") for ln in lines)
        assert warmup.is_warm() and (tmp_path / "o" / "summary.json").exists()
    finally:
        if not stamp.exists():
            stamp.write_text(saved)
