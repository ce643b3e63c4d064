"""The kernel warm-up (executor/warmup.py): after `formca warmup`, a new process runs the
repository's missions without compiling a single kernel, and the CLI says what it did."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.executor.conftest import MISSIONS, ROOT

pytestmark = pytest.mark.scenario

# Every shipped mission at its full duration, and the bench scenes: bench/level2_bench.py's
# sizes (a)-(c) with Level 2 on and off and (d) shortened, bench/exec_bench.py's 50-vehicle
# fleet, 30 s of bench/level2_scale_bench.py's 100 vehicles among 50 UOs (topology changes,
# squeezes at scale), and campaign tasks as bench/sweep_bench.py runs them (Imazu, random
# encounters with faults and islands, both its methods).
CHILD = """
import sys, tempfile
from dataclasses import replace
from pathlib import Path
sys.path.insert(0, {bench!r})
from formats.mission import load_mission
from executor.runtime import run
from executor import warmup
import level2_bench, level2_scale_bench as scale, exec_bench
assert warmup.is_warm(), "not warm"
with tempfile.TemporaryDirectory() as d:
    for m in {missions!r}:
        run(load_mission(m), None, out_dir=Path(d) / Path(m).stem, plots=False)
    for size, (r, c, n_uo, every) in level2_bench.SIZES.items():
        m, sch, _ = scale.build(r, c, n_uo, 0, every, 40.0 if size != "d" else 10.0, spacing=8.0)
        for mode in ("on", "off"):
            run(m, sch, out_dir=Path(d) / (size + mode), plots=False, level2=mode)
    m, sch = exec_bench.fleet_mission()
    run(m, sch, out_dir=Path(d) / "fleet50", plots=False)
    m, sch, _ = scale.build(10, 10, 50, 0, 1.2, 30.0)
    run(m, sch, out_dir=Path(d) / "scale", plots=False)
    from campaign.encounters import expand, tasks
    from campaign.spec import load_campaign
    from campaign.worker import run_task
    Path(d, "c.yaml").write_text({campaign!r})
    camp = load_campaign(Path(d, "c.yaml"))
    encs, bases = expand(camp)
    for t in tasks(camp, encs):
        row = run_task(t, bases)
        assert row["error"] is None, row["error"]
known = {{k: set(v) for k, v in warmup.read_stamp()["signatures"].items()}}
print("misses", warmup.cache_misses())
for name, sigs in warmup.signatures().items():
    for sig in set(sigs) - known.get(name, set()):
        print("not warmed:", name, sig[:300])
"""

#: bench/sweep_bench.py's campaign, 8 encounters: Imazu situations 1 and 17 and six random
#: encounters (seed 4 draws a link loss, two breakdowns and a runaway, islands in four)
CAMPAIGN = """\
name: warm-coverage
route_m: 60
duration_s: 36
encounters:
  - standard: {set: imazu, situations: [1, 17], t_ca: 15, spawn_lead_s: 10}
  - random: {count: 6, seed: 4, uos: [1, 3], speed: [0.3, 2.0], t_ca: [10, 20], spawn_lead_s: 10,
             noise: [0.0, 0.05], faults: 0.2, islands: 0.3}
methods: [predictive, paper]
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
    missions = sorted(str(p) for p in [*MISSIONS.glob("*.yaml"), *MISSIONS.glob("scenarios/*.yaml")])
    assert len(missions) == 18
    child = subprocess.run([sys.executable, "-c", CHILD.format(
        bench=str(ROOT / "bench"), missions=missions, campaign=CAMPAIGN)],
        cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert child.returncode == 0, child.stderr[-2000:]
    # every kernel signature these runs use was compiled by the warm-up itself (not merely
    # found in a cache that earlier runs filled), and none compiled here
    assert "not warmed:" not in child.stdout, child.stdout[-3000:]
    assert "misses 0" in child.stdout, child.stdout[-2000:]


def test_a_cleared_cache_is_not_warm(tmp_path):
    # the stamp lists the cache files the warm-up left: with one of them gone (a cleared
    # __pycache__, the stamp left in place), the kernels are not warm
    from executor import warmup

    if not warmup.is_warm():
        assert _warmup().returncode == 0
    stamp = warmup.read_stamp()
    assert stamp is not None and stamp["files"] and stamp["signatures"]
    victim = Path(stamp["files"][0])
    moved = tmp_path / victim.name
    victim.rename(moved)
    try:
        assert not warmup.is_warm()
    finally:
        moved.rename(victim)
    assert warmup.is_warm()


def test_kernel_list_covers_every_module():
    from executor import warmup

    names = [n for n, _ in warmup.kernels()]
    assert len(names) == len(set(names))
    for mod in warmup.KERNEL_MODULES:
        assert any(n.startswith(mod + ".") for n in names), mod
    # a SHA-256 hex digest; the ten scenes docs/performance.md lists
    assert len(warmup._digest()) == 64 and len(warmup.scenes()) == 10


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
