"""Figures of a run, drawn from its output files: Fig. 8 (trajectories over the map), Fig. 9
(speed and heading), Fig. 10 (formation error), and an optional replay GIF.

Reads trajectory.csv / events.jsonl only (so an old run can be redrawn); matplotlib (Agg)
and pillow are imported lazily. Must not run or change a simulation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FIG8 = "fig8_trajectories.png"
FIG9 = "fig9_speed_heading.png"
FIG10 = "fig10_formation_error.png"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colours(n: int) -> list:
    base = ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown",
            "tab:pink", "tab:olive", "tab:cyan", "tab:gray"]
    if n <= len(base):
        return base[:n]
    plt = _plt()
    cmap = plt.get_cmap("turbo")
    return [cmap(k / max(1, n - 1)) for k in range(n)]


def switch_windows(events: Sequence[dict], t_end: float) -> list[tuple[float, float, str]]:
    """Intervals during which a non-reference shape was scheduled, from the formation_switch
    events.

    Parameters
    ----------
    events : the run's events in time order (events.jsonl); only ``formation_switch`` ones
        are read.
    t_end : float [s], the end of a window still open after the last switch.

    Returns
    -------
    list of (t0, t1, formation) : float [s], float [s], str, the windows in time order.
    """
    out: list[tuple[float, float, str]] = []
    cur: str | None = None
    t0 = 0.0
    for ev in events:
        if ev.get("type") != "formation_switch":
            continue
        if cur is not None:
            out.append((t0, float(ev["t"]), cur))
            cur = None
        if ev.get("to") != "reference":
            cur, t0 = ev["to"], float(ev["t"])
    if cur is not None:
        out.append((t0, t_end, cur))
    return out


def _draw_map(ax, mp, schedule) -> None:
    from matplotlib.patches import Circle as MCircle
    from matplotlib.patches import Polygon as MPolygon

    for ob in mp.obstacles:
        if ob.kind == "circle":
            ax.add_patch(MCircle(ob.center, ob.radius, color="0.55", zorder=1))
        else:
            ax.add_patch(MPolygon(np.asarray(ob.vertices), closed=True, color="0.55", zorder=1))
    if schedule is not None:
        pth = schedule.path()
        sg = np.linspace(0.0, pth.length, 600)
        xy = pth.position(sg)
        ax.plot(xy[:, 0], xy[:, 1], ls="--", color="k", lw=0.8, zorder=2, label="reference path")
    wp = np.asarray(mp.waypoints)
    ax.plot(wp[:, 0], wp[:, 1], "k^", ms=6, zorder=5, label="waypoints")
    ax.set_xlim(mp.bounds[0], mp.bounds[2])
    ax.set_ylim(mp.bounds[1], mp.bounds[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def make_figures(out_dir: str | Path, mission, schedule=None, *, replay_gif: str | Path | None = None,
                 snapshots: int = 8) -> list[Path]:
    """Draw Figs. 8-10 (and the GIF if asked) from ``out_dir``'s trajectory.csv and
    events.jsonl (optional: without it no formation windows are shaded).

    Parameters
    ----------
    out_dir : str or Path, the run directory; the figures are written there.
    mission : formats.mission.Mission of the run (name, map, reference speed).
    schedule : formats.schedule.Schedule or None; its reference path is drawn dashed when
        given.
    replay_gif : str or Path, where to write the replay GIF (default None: no GIF).
    snapshots : int, formation outlines drawn in Fig. 8, evenly spaced in time (default 8).

    Returns
    -------
    list of Path, the written files: Figs. 8, 9, 10, then the GIF if asked.
    """
    from executor.sim.outputs import read_events, read_trajectory

    out = Path(out_dir)
    traj = read_trajectory(out / "trajectory.csv")
    events = read_events(out / "events.jsonl") if (out / "events.jsonl").exists() else []
    run = _RunSeries.of(traj, events)
    paths = [_fig8(out / FIG8, mission, schedule, traj, run, snapshots),
             _fig9(out / FIG9, mission, run), _fig10(out / FIG10, run)]
    if replay_gif is not None:
        paths.append(make_gif(Path(replay_gif), mission, schedule, run.t, run.X, run.Y, run.cols))
    return paths


@dataclass(frozen=True)
class _RunSeries:
    """The vehicles' logged series (id -> (T,) arrays on the common time axis ``t`` [s]):
    x, y [m], speed [m/s], heading [rad], formation error [m]; the RV, the colours, the
    intermediate-formation windows and whether the fleet is too big for per-vehicle labels."""

    t: np.ndarray
    X: dict
    Y: dict
    S: dict
    H: dict
    E: dict
    ids: list
    rv: int
    cols: dict
    t_end: float
    windows: list
    big: bool

    @classmethod
    def of(cls, traj: dict, events: Sequence[dict]) -> _RunSeries:
        from executor.sim.outputs import per_object

        veh = traj["kind"] == "vehicle"
        sub = {k: v[veh] for k, v in traj.items()}
        t, X = per_object(sub, "x")
        _, Y = per_object(sub, "y")
        _, S = per_object(sub, "speed")
        _, H = per_object(sub, "heading")
        _, E = per_object(sub, "formation_error")
        ids = list(X)
        rv_rows = sub["id"][sub["role"] == "rv"]
        rv = int(rv_rows[0]) if len(rv_rows) else ids[0]
        t_end = float(t[-1]) if len(t) else 0.0
        return cls(t, X, Y, S, H, E, ids, rv, dict(zip(ids, _colours(len(ids)))), t_end,
                   switch_windows(events, t_end), len(ids) > 10)


def _fig8(path: Path, mission, schedule, traj: dict, run: _RunSeries, snapshots: int) -> Path:
    """Fig. 8: the trajectories over the map, the UOs' paths and ``snapshots`` formation
    outlines."""
    plt = _plt()
    t, X, Y, ids, cols, rv, big = run.t, run.X, run.Y, run.ids, run.cols, run.rv, run.big
    bw = mission.map.bounds[2] - mission.map.bounds[0]
    bh = mission.map.bounds[3] - mission.map.bounds[1]
    fig, ax = plt.subplots(figsize=(9, float(np.clip(9 * bh / bw + 0.8, 3.5, 9.5))))
    _draw_map(ax, mission.map, schedule)
    for i in ids:
        ax.plot(X[i], Y[i], color=cols[i], lw=0.8 if big else 1.3, zorder=3,
                label=None if big else f"vehicle {i}" + (" (RV)" if i == rv else ""))
    uo = traj["kind"] == "uo"
    for j, uid in enumerate(sorted(set(traj["id"][uo].tolist()))):
        sel = uo & (traj["id"] == uid)
        ax.plot(traj["x"][sel], traj["y"][sel], color="k", ls=":", lw=1.2, zorder=3,
                label="UOs" if j == 0 else None)
        ax.plot(traj["x"][sel][-1:], traj["y"][sel][-1:], "kx", ms=6, zorder=6)
    if len(t):
        for ts in np.linspace(0.0, run.t_end, snapshots):
            _snapshot(ax, run, int(np.argmin(np.abs(t - ts))))
    ax.set_title(f"{mission.name}: trajectories of the formation (cf. paper Fig. 8)")
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    return _save(plt, fig, path)


def _snapshot(ax, run: _RunSeries, k: int) -> None:
    """The formation at log row ``k``: a closed outline through the vehicles (in angular
    order about their centre), the vehicles, and the time."""
    ids, cols = run.ids, run.cols
    px = np.array([run.X[i][k] for i in ids])
    py = np.array([run.Y[i][k] for i in ids])
    ok = np.isfinite(px)
    if ok.sum() >= 2:
        cx, cy = px[ok].mean(), py[ok].mean()
        order = np.argsort(np.arctan2(py[ok] - cy, px[ok] - cx))
        ax.fill(px[ok][order], py[ok][order], facecolor="none", edgecolor="k", lw=0.7, zorder=4)
    ax.scatter(px[ok], py[ok], c=[cols[i] for i, o in zip(ids, ok) if o], s=14, zorder=6,
               edgecolors="k", linewidths=0.4)
    ax.annotate(f"{run.t[k]:.0f} s", (px[ok].max() + 1.0, py[ok].max() + 1.0), fontsize=7, zorder=7)


def _fig9(path: Path, mission, run: _RunSeries) -> Path:
    """Fig. 9: speed and heading of every vehicle, intermediate formations shaded."""
    plt = _plt()
    t, cols, rv, big = run.t, run.cols, run.rv, run.big
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for i in run.ids:
        lab = None if big else f"vehicle {i}" + (" (RV)" if i == rv else "")
        a1.plot(t, run.S[i], color=cols[i], lw=1.0, label=lab)
        a2.plot(t, np.degrees(np.unwrap(np.nan_to_num(run.H[i]))), color=cols[i], lw=1.0, label=lab)
    a1.axhline(mission.reference_speed, color="k", ls="--", lw=0.8,
               label=f"reference {mission.reference_speed:g} m/s")
    for a in (a1, a2):
        for t0, t1, _name in run.windows:
            a.axvspan(t0, t1, color="0.9", zorder=0)
        a.grid(alpha=0.3)
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("heading [deg]")
    a2.set_xlabel("t [s]")
    a1.set_title("speed and heading of every vehicle (cf. paper Fig. 9); shaded: intermediate formations")
    a1.legend(loc="lower right", fontsize=8, ncol=2 if not big else 1)
    return _save(plt, fig, path)


def _fig10(path: Path, run: _RunSeries) -> Path:
    """Fig. 10: every vehicle's formation error (the RV's: to the reference point), the
    intermediate formations shaded and named."""
    plt = _plt()
    rv, big = run.rv, run.big
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for t0, t1, name in run.windows:
        ax.axvspan(t0, t1, color="0.88", zorder=0)
        ax.text((t0 + t1) / 2, 1.0, name, transform=ax.get_xaxis_transform(), ha="center",
                va="bottom", fontsize=8)
    for i in run.ids:
        ax.plot(run.t, run.E[i], color=run.cols[i], lw=1.0 if i != rv else 0.8,
                ls="-" if i != rv else ":",
                label=None if big else (f"vehicle {i}" + (" (RV: to reference point)" if i == rv else "")))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("formation error [m]")
    ax.set_title("formation error relative to the RV (cf. paper Fig. 10)", pad=14)
    ax.grid(alpha=0.3)
    ax.set_ylim(bottom=0.0)
    if not big:
        ax.legend(loc="upper left", fontsize=8)
    return _save(plt, fig, path)


def _save(plt, fig, path: Path) -> Path:
    """Lay out, write at 120 dpi and close ``fig``."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def make_gif(path: Path, mission, schedule, t: np.ndarray, X: dict, Y: dict, cols: dict,
             fps: int = 10, speedup: float = 10.0) -> Path:
    """Animated replay (pillow writer): one frame per ``speedup / fps`` simulated seconds.

    Parameters
    ----------
    path : Path of the GIF (its directory is created).
    mission : formats.mission.Mission of the run (name, map).
    schedule : formats.schedule.Schedule or None; its reference path is drawn dashed when
        given.
    t : (T,) float array [s], the logged times.
    X, Y : dict id -> (T,) float array [m], each vehicle's x and y at those times.
    cols : dict id -> matplotlib colour.
    fps : int, frames per second of the GIF (default 10).
    speedup : float, simulated seconds per second of replay (default 10).

    Returns
    -------
    Path, ``path``.
    """
    plt = _plt()
    from matplotlib.animation import FuncAnimation, PillowWriter

    ids = list(X)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    _draw_map(ax, mission.map, schedule)
    dots = ax.scatter([X[i][0] for i in ids], [Y[i][0] for i in ids], c=[cols[i] for i in ids],
                      s=20, zorder=6, edgecolors="k", linewidths=0.4)
    trails = {i: ax.plot([], [], color=cols[i], lw=0.8)[0] for i in ids}
    title = ax.set_title("")
    step = max(1, int(round(speedup / fps / max(np.median(np.diff(t)) if len(t) > 1 else 1.0, 1e-9))))
    frames = list(range(0, len(t), step))

    def draw(k):
        dots.set_offsets(np.column_stack([[X[i][k] for i in ids], [Y[i][k] for i in ids]]))
        for i in ids:
            trails[i].set_data(X[i][:k + 1], Y[i][:k + 1])
        title.set_text(f"{mission.name}  t = {t[k]:.1f} s")
        return [dots, title, *trails.values()]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
