"""The paper's own simulation (Yang et al. 2017, Sec. IV-B, Figs. 8-10) reproduced by the
runtime: missions/paper.yaml planned and executed once in real PyBullet (session fixture)."""

from __future__ import annotations

import numpy as np
import pytest

from executor.sim.figures import FIG8, FIG9, FIG10
from executor.sim.outputs import per_object
from executor.sim.safety import recount

pytestmark = pytest.mark.scenario

#: Table V of the paper [m].
TABLE_V = [(6, 6), (22, 45), (45, 80), (81, 80), (81, 24), (56, 6)]
V_REF = 2.058  # 4 knots [m/s], paper Sec. IV-B


def _series(run, column):
    veh = run.traj["kind"] == "vehicle"
    return per_object({k: v[veh] for k, v in run.traj.items()}, column)


def test_rv_passes_every_table_v_waypoint(paper_run):
    # Sec. IV-B: "successfully tracked the given waypoints"; tolerance 1.5 m covers
    # the 2.5 m corner fillets (1.04 m inside a 90-degree corner).
    rv = paper_run.traj["role"] == "rv"
    assert set(paper_run.traj["id"][rv].tolist()) == {2}
    xy = np.column_stack([paper_run.traj["x"][rv], paper_run.traj["y"][rv]])
    for wp in TABLE_V:
        d = float(np.min(np.hypot(*(xy - np.asarray(wp, float)).T)))
        assert d <= 1.5, f"RV misses Table V waypoint {wp} by {d:.2f} m"
    assert paper_run.summary.waypoints_reached == 6


def test_zero_collisions_and_zero_danger_entries_recounted_from_csv(paper_run):
    # paper Sec. II-A: nothing may ever enter a danger area. Counted independently from the
    # logged positions (20 Hz), not only trusted from the summary.
    m = paper_run.mission
    mon = recount(paper_run.traj["t"], paper_run.traj["id"],
                  np.column_stack([paper_run.traj["x"], paper_run.traj["y"]]),
                  {v.id: v.radius for v in m.vehicles}, {v.id: v.danger_radius for v in m.vehicles},
                  m.map.obstacles)
    assert mon.count == 0, mon.episodes[:5]
    assert paper_run.summary.danger_violations == 0
    assert paper_run.summary.collisions == 0
    assert not [e for e in paper_run.events if e["type"] in ("collision", "danger_violation")]
    # the recount agrees with the runtime's own minimum separation to 5 cm (20 Hz vs 60 Hz)
    assert mon.min_separation_m == pytest.approx(paper_run.summary.min_separation_m, abs=0.05)
    assert mon.min_separation_m > 2 * 0.8 - 2 * 0.3  # vehicles stay outside each other's danger disc


def test_intermediate_formations_active_in_the_papers_windows(paper_run):
    # Sec. IV-B: Fig. 7 (B) and (C) adopted during t = 24-36 s and 80-92 s; each end within 3 s.
    sw = [e for e in paper_run.events if e["type"] == "formation_switch"]
    windows, cur = [], None
    for e in sw:
        if e["from"] == "reference" and e["to"] != "reference":
            cur = e["t"]
        elif e["to"] == "reference" and cur is not None:
            windows.append((cur, e["t"]))
            cur = None
    assert len(windows) == 2, sw
    for (t0, t1), (p0, p1) in zip(windows, [(24.0, 36.0), (80.0, 92.0)]):
        assert abs(t0 - p0) <= 3.0 and abs(t1 - p1) <= 3.0, (t0, t1)


def test_vehicles_1_and_3_settle_before_each_switch_and_at_the_end(paper_run):
    # Sec. IV-B / Fig. 10: the errors of robots 1 and 3 converge to zero after each change.
    # Checked at the last logged sample before every formation_switch and at the end: < 0.1 m.
    t, err = _series(paper_run, "formation_error")
    switches = [e["t"] for e in paper_run.events if e["type"] == "formation_switch"]
    assert len(switches) == 4
    for ts in switches:
        k = int(np.searchsorted(t, ts - 1e-9)) - 1
        for vid in (1, 3):
            assert err[vid][k] < 0.1, \
                f"vehicle {vid} error {err[vid][k]:.3f} m at t = {t[k]:.2f} before switch {ts}"
    for vid in (1, 3):
        assert err[vid][-1] < 0.1
    assert paper_run.summary.final_formation_error_m < 0.1
    assert paper_run.summary.completed and paper_run.summary.goal_reached


def test_speeds_return_to_the_reference_speed_once_each_shape_is_reached(paper_run):
    # Sec. IV-B obs. 2: "All craft approached the reference speed of 4 knots once the new
    # formation shape was achieved." Checked on every logged sample where the shape IS
    # reached and steady; excluded, because the paper itself shows speed variation there:
    #  * the start and goal ramps of the reference point (t < ease_s + 2 s, t > arrival - ease_s),
    #  * formation changes: from each formation_switch until formation_reached + 2 s,
    #  * turns: while the path turns faster than 0.02 rad/s at the reference point (which
    #    alone moves a slot 4.24 m from the RV by 0.085 m/s) and 2 s after, and where the plan
    #    slows the reference point for a corner (docs/design.md) and 2 s after,
    #  * any sample where some vehicle's formation error was >= 0.1 m in the last 2 s.
    # What remains must cover at least 40 % of the mission (the five turns and four changes take
    # the rest); there every speed is within 10 %.
    from executor.runtime import RuntimeConfig
    from formats.roles import resolve_reference_vehicle
    from planner.nominal import build_plan

    run = paper_run
    cfg = RuntimeConfig()
    t, speed = _series(run, "speed")
    _, err = _series(run, "formation_error")
    ids = run.mission.ids
    plan = build_plan(run.schedule, ids, ids.index(resolve_reference_vehicle(run.mission)), V_REF, 1 / 60,
                      run.summary.sim_time_s, cfg.ease_s, max_accel=3.0, max_speed=4.0)
    h_rate = np.abs(np.gradient(np.unwrap(plan.heading), plan.t))
    turning = np.interp(t, plan.t, (h_rate > 0.02).astype(float)) > 0
    ok = (t > cfg.ease_s + 2.0) & (t < plan.t_arrive - cfg.ease_s)
    dt = float(np.median(np.diff(t)))
    w = int(round(2.0 / dt))

    def dilate(mask):
        out = mask.copy()
        for k in range(1, w + 1):
            out[k:] |= mask[:-k]
        return out

    slowed = np.interp(t, plan.t, (np.hypot(*plan.ref_v.T) < 0.999 * V_REF).astype(float)) > 0
    ok &= ~dilate(turning | slowed)
    emax = np.max(np.vstack([err[i] for i in ids]), axis=0)
    ok &= ~dilate(emax >= 0.1)
    evs = [e for e in run.events if e["type"] in ("formation_switch", "formation_reached")]
    for e in evs:
        if e["type"] == "formation_switch":
            nxt = [r["t"] for r in evs if r["type"] == "formation_reached" and r["t"] >= e["t"]]
            ok &= ~((t >= e["t"]) & (t <= (nxt[0] if nxt else t[-1]) + 2.0))
    assert ok.mean() >= 0.4, f"only {ok.mean():.0%} of the samples are steady"
    for vid in ids:
        s = speed[vid][ok]
        bad = np.abs(s - V_REF) > 0.1 * V_REF
        assert not bad.any(), f"vehicle {vid}: speed {s[bad][:3]} at t = {t[ok][bad][:3]}"


def test_peak_formation_error_is_reported_and_bounded(paper_run):
    # Fig. 10 shows transients of up to about 3 m; ours (relative to the RV's course over
    # ground, dominated by the RV's 2.5 m-radius corner fillets) must stay below that.
    s = paper_run.summary
    assert 0.0 < s.max_formation_error_m < 3.0
    assert set(s.details["max_formation_error_by_vehicle_m"]) == {"1", "2", "3"}
    # the RV tracks its reference point closely (it is the formation's origin)
    assert s.details["max_formation_error_by_vehicle_m"]["2"] < 0.2


def test_figures_written_and_readable(paper_run):
    for name in (FIG8, FIG9, FIG10):
        p = paper_run.out / name
        assert p.exists() and p.stat().st_size > 20_000, name
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_motion_stays_in_the_plane_and_rates_are_documented(paper_run):
    d = paper_run.summary.details
    assert d["planarity_corrections"] == 0
    assert (d["physics_hz"], d["control_hz"], d["log_hz"]) == (240.0, 60.0, 20.0)
    t = np.unique(paper_run.traj["t"])
    assert np.allclose(np.diff(t), 0.05)


def test_replay_gif(paper_run, tmp_path):
    from executor.sim.figures import make_figures

    gif = tmp_path / "replay.gif"
    make_figures(paper_run.out, paper_run.mission, paper_run.schedule, replay_gif=gif)
    from PIL import Image

    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames >= 90  # 103 s at 10x, 10 fps
