"""`python -m formca.demo --out DIR` (what `make demo` runs): plan and execute the paper mission
headless, write figures and logs, print where they are and the headline numbers.

A thin script over planner.api.plan and executor.runtime.run; no logic of its own.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper.yaml"


def main(argv: list[str] | None = None) -> int:
    """Plan and execute the mission, print the outputs and the headline numbers.

    Parameters
    ----------
    argv : list of str, the arguments (``--out DIR``, default out/demo; ``--mission FILE``,
        default missions/paper.yaml); default None: ``sys.argv[1:]``.

    Returns
    -------
    int, the exit code: 0 when the run met its requirements, 1 when not, or a
        :class:`FormcaError`'s ``exit_code`` (message on stderr).
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output directory (default out/demo)")
    ap.add_argument("--mission", default=str(MISSION), help="mission file (default: the paper's)")
    args = ap.parse_args(argv)

    from executor.runtime import plan_schedule, run
    from formats.errors import FormcaError
    from formats.mission import load_mission

    try:
        mission = load_mission(args.mission)
        print(f"planning {mission.name} on map {mission.map.name} ...", flush=True)
        schedule = plan_schedule(mission, mission.seed)
        for g in schedule.segments:
            print(f"  s {g.s_start:7.2f} .. {g.s_end:7.2f} m  {g.formation}"
                  + (f"  ({g.reason})" if g.reason else ""))
        print("executing headless in PyBullet ...", flush=True)
        s = run(mission, schedule, out_dir=args.out)
    except FormcaError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return exc.exit_code
    out = Path(args.out)
    print(f"\noutputs in {out}/:")
    for name in sorted(p.name for p in out.iterdir()):
        print(f"  {out / name}")
    print(f"\n  completed            {s.completed} (goal reached: {s.goal_reached})")
    print(f"  fleet collisions     {s.collisions}")
    print(f"  danger-area entries  {s.danger_violations}")
    print(f"  min separation       {s.min_separation_m:.2f} m (surface gap between vehicles)")
    print(f"  peak formation error {s.max_formation_error_m:.2f} m (paper Fig. 10: about 3 m)")
    print(f"  final formation err. {s.final_formation_error_m:.3f} m")
    print(f"  waypoints reached    {s.waypoints_reached}/{s.waypoints_total} (within 1.5 m)")
    loop = float(s.details.get("loop_wall_time_s", 0.0))
    loop_rtf = f", loop alone {s.sim_time_s / loop:.0f}x" if loop > 0 else ""
    print(f"  real-time factor     {s.real_time_factor:.0f}x ({s.sim_time_s:.1f} s sim in "
          f"{s.wall_time_s:.2f} s wall incl. start-up{loop_rtf})")
    return 0 if s.ok else 1


if __name__ == "__main__":
    sys.exit(main())
