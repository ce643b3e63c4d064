"""Where a Level 2 control step goes: wall time per part of the step, per control step, for
one size of bench/level2_bench.py and one avoidance policy (default predictive), measured
with perf_counter wrappers around the parts (about 1 us added to each wrapped call; no
profiler).

Usage: python bench/level2_breakdown.py [--size a|b|c|d] [--duration S] [--policy NAME]

Prints how many steps the compiled step (executor/level2/step.py) completed alone (and which
rare part the others left to Python), then, for each part, us per control step, its calls, us per call and its
share of the pipeline's avoidance stage; "own" rows are a part's time outside the parts listed under it.
Parts a policy does not have are left out. One run first compiles and warms everything; the
second is measured.
"""

from __future__ import annotations

# isort: off
import formca  # noqa: F401  (before numpy: it pins numpy's SIMD kernels)
# isort: on
import argparse
import collections
import dataclasses
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: (label, class path, method, parent label): the parts, in print order
_ST, _PR = "executor.level2.stage.Level2Stage", "executor.level2.predictive.PredictivePolicy"
_L2, _FIN = "  Level2Stage (the step)", "    rare parts (Level2Stage._finish)"
PARTS = (
    ("avoidance stage", "executor.pipeline.AvoidanceStage", "step", None),
    (_L2, _ST, "advance", "avoidance stage"),
    ("    faults, topology, uncontrolled vehicles", "executor.level2.membership.Membership",
     "step", _L2),
    ("    sensed objects' layout", "executor.level2.sensing.Sensing", "layout", _L2),
    ("    sensing arguments (Python senses new objects)", "executor.level2.sensing.Sensing",
     "prepare", _L2),
    (_FIN, _ST, "_finish", _L2),
    ("      policy: blocked side-steps, evasion", _PR, "finish", _FIN),
    ("      certificate", "executor.level2.certificate.CertificateCache", "stabilise", _FIN),
    ("      reaction events", "executor.level2.events.ReactionTracker", "update", _FIN),
)
#: the pipeline's other stages, for comparison (they run with Level 2 off too)
OTHERS = (("policy filter (orca, cbf)", "executor.pipeline.FilterStage"),
          ("UO placement", "executor.pipeline.UOStage"),
          ("state read", "executor.pipeline.SenseStage"),
          ("controller", "executor.pipeline.ControlStage"),
          ("recording", "executor.pipeline.RecordStage"),
          ("physics (actuate + step)", "executor.pipeline.ActuateStage"))


def _cls(path: str):
    """The class (or module) at the dotted ``path``."""
    import importlib

    try:
        return importlib.import_module(path)
    except ImportError:
        mod, name = path.rsplit(".", 1)
        return getattr(importlib.import_module(mod), name)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", choices=["a", "b", "c", "d"], default="a")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds")
    ap.add_argument("--policy", choices=["predictive", "paper", "orca", "cbf", "none"],
                    default="predictive")
    a = ap.parse_args(argv)
    from level2_bench import SIZES
    from level2_scale_bench import build

    from executor.runtime import run

    acc: dict[str, float] = collections.defaultdict(float)
    cnt: dict[str, int] = collections.defaultdict(int)

    def wrap(cls, meth: str, label: str) -> None:
        f = getattr(cls, meth)

        def timed(*args, **kw):
            t0 = time.perf_counter()
            try:
                return f(*args, **kw)
            finally:
                acc[label] += time.perf_counter() - t0
                cnt[label] += 1
        setattr(cls, meth, timed)

    from executor.level2 import step as k2

    status: collections.Counter = collections.Counter()
    init = k2.StepBuffers.__init__

    def counted_init(self, *args, **kw):
        init(self, *args, **kw)
        kernel = self.kernel

        def counted(*a2):
            kernel(*a2)
            s = a2[-2][0]
            why = [f for f in ("certify", "track", "evade") if s[f]]
            why += ["blocked"] if s["n_new_blocked"] else []
            why += ["grow"] if s["need"] else []
            status[", ".join(why) or "complete"] += 1
        self.kernel = counted
    k2.StepBuffers.__init__ = counted_init
    for label, path, meth, _ in PARTS:
        wrap(_cls(path), meth, label)
    for label, path in OTHERS:
        wrap(_cls(path), "step", label)
    rows, cols, n_uo, every = SIZES[a.size]
    mission, sch, _ = build(rows, cols, n_uo, 0, every, a.duration, spacing=8.0)
    mission = dataclasses.replace(mission, avoidance=a.policy)
    with tempfile.TemporaryDirectory() as d:
        run(mission, sch, out_dir=d, plots=False, level2="on")
        acc.clear()
        cnt.clear()
        status.clear()
        s = run(mission, sch, out_dir=d, plots=False, level2="on")
    k = int(s.details["control_steps"])
    top = acc["avoidance stage"]
    print(f"size ({a.size}), policy {a.policy}: {len(mission.vehicles)} vehicles + "
          f"{len(mission.uos)} UOs, {k} control steps, loop "
          f"{s.details['loop_us_per_control_step']:.0f} us/step (with the wrappers)")
    if status:
        done = status["complete"]
        rest = ", ".join(f"{c} {x}" for c, x in sorted(status.items()) if c != "complete")
        print(f"steps the compiled call completed: {done} of {k} ({done / k:.0%}); with a "
              f"rare part for Python: {rest or 'none'}")
    print("\n| part | us / step | calls | us / call | share of the avoidance stage |")
    print("|---|---:|---:|---:|---:|")
    for label, _, _, _ in PARTS:
        if not cnt[label]:
            continue
        kids = [lab for lab, _, _, par in PARTS if par == label and cnt[lab]]
        own = acc[label] - sum(acc[c] for c in kids)
        print(f"| {label.strip()} | {acc[label] / k * 1e6:.1f} | {cnt[label]} | "
              f"{acc[label] / max(cnt[label], 1) * 1e6:.1f} | {acc[label] / top:.0%} |")
        if kids:
            print(f"| {label.strip()}: own | {own / k * 1e6:.1f} | | | {own / top:.0%} |")
    print("\n| other stage (also with Level 2 off) | us / step |")
    print("|---|---:|")
    for label, _ in OTHERS:
        print(f"| {label} | {acc[label] / k * 1e6:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
