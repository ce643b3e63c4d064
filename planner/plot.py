"""Picture of a Level 1 plan: map, route, formation footprints at every switch, and the w_C / w_F
profiles along the route with the schedule's segments shaded.

Drawing only (matplotlib Agg, imported lazily); it plans nothing and changes no data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from formats.maps import Box, Circle, Map, Polygon
from planner.scheduling import scheduled_positions

_SEG_COLOURS = ("#f4a261", "#2a9d8f", "#e76f51", "#8ab17d", "#9d4edd", "#e9c46a")
_MAX_ZOOMS = 4


def plot_plan(report: Any, mp: Map, path_png: str | Path) -> Path:
    """Draw ``report`` (a :class:`planner.api.PlanReport`) on ``mp`` into ``path_png`` (PNG).

    Top: the map with obstacles, bounds, the planned route and smooth path, and the
    formation (vehicle discs = danger radius, labelled ids) where each switch completes.
    Middle: close-ups of up to four non-reference stretches. Bottom: w_C (free width across
    the route) and w_F (scheduled shape) against polyline arc length s, segments shaded.

    Parameters
    ----------
    report : planner.api.PlanReport, the plan drawn.
    mp : formats.maps.Map, the map of the plan.
    path_png : str or Path, the PNG file written (parent folders are created).

    Returns
    -------
    Path of the PNG written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.gridspec import GridSpec

    sch = report.schedule
    windows = [g for g in sch.segments if g.formation != "reference"][:_MAX_ZOOMS]
    nz = len(windows)
    fig = plt.figure(figsize=(12, 15 if nz else 12), dpi=110)
    gs = GridSpec(4 if nz else 3, max(nz, 1), figure=fig,
                  height_ratios=[3.2, 1.6, 1.3, 1.1] if nz else [3.2, 1.3, 1.1], hspace=0.36,
                  wspace=0.25)
    ax = fig.add_subplot(gs[0, :])
    pen = _Pen(report, mp)
    _draw_overview(ax, pen, report)
    for z, seg in enumerate(windows):
        _draw_zoom(fig.add_subplot(gs[1, z]), pen, seg)
    ap = fig.add_subplot(gs[-2, :])
    cap = _draw_widths(ap, pen, report)
    # side-wise view: free distance left (+) and right (-) of the route vs the shape's extents
    _draw_sideways(fig.add_subplot(gs[-1, :], sharex=ap), pen, report, cap)
    ap.set_xlabel("")
    ap.grid(alpha=0.3)

    out = Path(path_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", bbox_inches="tight")
    plt.close(fig)
    return out


class _Pen:
    """What every panel of :func:`plot_plan` draws from: the schedule, its smooth path
    (sampled), the fleet and the segment colours; draws the world and the formation."""

    def __init__(self, report: Any, mp: Map) -> None:
        import matplotlib.pyplot as plt

        self.mp = mp
        self.sch = sch = report.schedule
        res = report.result
        self.path = path = res.path
        self.mission = mission = report.mission
        self.ids = ids = list(sch.ids)
        self.rv_idx = ids.index(res.reference_vehicle)
        self.rd = np.array([mission.vehicle(i).danger_radius for i in ids], dtype=float)
        names = sorted({g.formation for g in sch.segments if g.formation != "reference"})
        self.colour = {n: _SEG_COLOURS[k % len(_SEG_COLOURS)] for k, n in enumerate(names)}
        self.colour["reference"] = "#bbbbbb"
        self.veh_col = plt.get_cmap("tab10")
        self.sig = np.linspace(0.0, path.length, max(200, int(path.length * 4)))
        self.smooth = path.position(self.sig)

    def world(self, a: Any) -> None:
        """Bounds, obstacles, the route and the smooth path coloured by segment."""
        import matplotlib.pyplot as plt

        mp, sch, smooth = self.mp, self.sch, self.smooth
        xmin, ymin, xmax, ymax = mp.bounds
        a.add_patch(plt.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, lw=1.5,
                                  ec="k"))
        for ob in mp.obstacles:
            if isinstance(ob, Circle):
                a.add_patch(plt.Circle(ob.center, ob.radius, fc="#6c757d", ec="#343a40", lw=0.8))
            elif isinstance(ob, (Polygon, Box)):
                a.add_patch(plt.Polygon(ob.vertices, closed=True, fc="#6c757d", ec="#343a40", lw=0.8))
        route = np.asarray(sch.route)
        a.plot(route[:, 0], route[:, 1], ls="--", lw=0.8, c="#1d3557", alpha=0.6)
        # the smooth path coloured by segment
        s_of = self.path.route_s(self.sig)
        gidx = sch.segment_index(s_of)
        for g, seg in enumerate(sch.segments):
            m = gidx == g
            if m.any():
                k = np.flatnonzero(m)
                k = np.arange(max(k[0] - 1, 0), k[-1] + 1)
                ref = seg.formation == "reference"
                a.plot(smooth[k, 0], smooth[k, 1], c="#1d3557" if ref else self.colour[seg.formation],
                       lw=1.4 if ref else 2.2)
        a.set_aspect("equal")

    def formation(self, a: Any, sigma: float, label_ids: bool = True, alpha: float = 0.9) -> None:
        """The scheduled formation at smooth-path arc length ``sigma`` [m]: danger discs and
        bodies, optionally labelled with the vehicle ids."""
        import matplotlib.pyplot as plt

        pos = scheduled_positions(self.sch, self.path, np.array([sigma]), self.rv_idx)[0]
        for n, vid in enumerate(self.ids):
            c = self.veh_col(n % 10)
            a.add_patch(plt.Circle(pos[n], self.rd[n], fc=c, ec=c, alpha=0.25 * alpha, lw=0.8))
            a.add_patch(plt.Circle(pos[n], self.mission.vehicle(vid).radius, fc=c, ec="k", lw=0.4,
                                   alpha=alpha))
            if label_ids:
                a.annotate(str(vid), pos[n], fontsize=7, ha="center", va="center", color="k",
                           xytext=(0, 0), textcoords="offset points")


def _draw_overview(ax: Any, pen: _Pen, report: Any) -> None:
    """The whole map: the formation where each switch completes, the switches, start, goal
    and via points, the validation in the title."""
    sch, path, mp = pen.sch, pen.path, pen.mp
    pen.world(ax)
    T = sch.transition_m
    marks = [0.0] + [min(sw.s + T, sch.length_m) for sw in report.switches]
    for s_mark in marks:
        pen.formation(ax, float(path.sigma_at(s_mark)), label_ids=False)
    for sw in report.switches:
        ax.plot(*sw.xy, marker="|", ms=10, mew=2, c="k")
        ax.annotate(f"{sw.to_formation}\nt={sw.t:.0f} s", sw.xy, fontsize=7, xytext=(6, 6),
                    textcoords="offset points",
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.6", alpha=0.85))
    for p, mk, lab in [(mp.start, "o", "start"), (mp.goal, "*", "goal")]:
        ax.plot(*p, marker=mk, ms=10, c="#e63946", mec="k", zorder=5)
        ax.annotate(lab, p, fontsize=8, xytext=(6, -10), textcoords="offset points")
    for p in mp.via:
        ax.plot(*p, marker="D", ms=5, c="#ffb703", mec="k", zorder=5)
    xmin, ymin, xmax, ymax = mp.bounds
    pad = 0.02 * max(xmax - xmin, ymax - ymin)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    v = sch.validation
    ax.set_title(f"{sch.map_name}: route {sch.length_m:.1f} m, {len(report.switches)} switches, "
                 f"collision-free {v.collision_free}, min clearance {v.min_clearance_m:.2f} m")


def _draw_zoom(az: Any, pen: _Pen, seg: Any) -> None:
    """Close-up of one non-reference segment ``seg``: the formation at five points along it."""
    sch, path = pen.sch, pen.path
    pen.world(az)
    s0, s1 = seg.s_start, seg.s_end
    for s_mark in np.linspace(s0, s1, 5):
        pen.formation(az, float(path.sigma_at(s_mark)), label_ids=(s_mark == s0 + (s1 - s0) / 2))
    pts = path.position(path.sigma_at(np.linspace(max(0.0, s0 - 4), min(sch.length_m, s1 + 4), 50)))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    half = 0.5 * max(hi[0] - lo[0], hi[1] - lo[1]) + 4.0
    cx, cy = 0.5 * (lo + hi)
    az.set_xlim(cx - half, cx + half)
    az.set_ylim(cy - half, cy + half)
    az.set_title(f"{seg.formation}, s = {s0:.0f}-{s1:.0f} m", fontsize=9)
    az.tick_params(labelsize=7)


def _draw_widths(ap: Any, pen: _Pen, report: Any) -> float:
    """w_C and w_F along the route, the non-reference segments shaded and timed; returns the
    width shown at most [m]."""
    sch, path, mission = pen.sch, pen.path, pen.mission
    prof = report.profile
    wf_ref = float(report.w_f.max()) if len(report.w_f) else 1.0
    cap = max(2.0 * wf_ref, 8.0)
    wc = np.minimum(prof.w_c, cap)
    for seg in sch.segments:
        if seg.formation != "reference":
            ap.axvspan(seg.s_start, seg.s_end, color=pen.colour[seg.formation], alpha=0.3, lw=0)
            t0 = float(path.sigma_at(seg.s_start)) / mission.reference_speed
            t1 = float(path.sigma_at(seg.s_end)) / mission.reference_speed
            ap.text(0.5 * (seg.s_start + seg.s_end), cap * 0.93, f"{seg.formation}\n"
                    f"t = {t0:.0f}-{t1:.0f} s", ha="center", va="top", fontsize=7,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8))
    ap.plot(prof.s, wc, c="#1d3557", lw=1.6,
            label=f"w_C (free width across the route, shown up to {cap:.0f} m)")
    ap.axhline(wf_ref, c="#e63946", lw=0.8, ls=":", label=f"w_F of the reference ({wf_ref:.1f} m)")
    ap.plot(prof.s, report.w_f, c="#e63946", lw=2.0, label="w_F of the scheduled shape")
    ap.set_xlim(0, sch.length_m)
    ap.set_ylim(0, cap)
    ap.set_xlabel("s along the route [m]")
    ap.set_ylabel("width [m]")
    ap.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=3, fontsize=8, frameon=False)
    return cap


def _draw_sideways(aside: Any, pen: _Pen, report: Any, cap: float) -> None:
    """Free water left (+) and right (-) of the route against the scheduled shape's side
    extents (danger radii included), both shown up to ``cap`` / 2 [m]."""
    prof, rv_idx, rd = report.profile, pen.rv_idx, pen.rd
    half = cap / 2
    aside.fill_between(prof.s, -np.minimum(prof.right_m, half), np.minimum(prof.left_m, half),
                       color="#a8dadc", alpha=0.6, lw=0, label="free water left (+) / right (-)")
    offs = pen.sch.offsets_at(prof.s)
    rel_y = offs[..., 1] - offs[:, rv_idx:rv_idx + 1, 1]
    left_ext = (rel_y + rd[None]).max(axis=1)
    right_ext = (-rel_y + rd[None]).max(axis=1)
    aside.fill_between(prof.s, -right_ext, left_ext, color="#e63946", alpha=0.45, lw=0,
                       label="scheduled shape incl. danger radii")
    aside.axhline(0.0, c="#1d3557", lw=0.8)
    aside.set_ylim(-half, half)
    aside.set_xlabel("s along the route [m]")
    aside.set_ylabel("lateral [m]")
    aside.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), ncol=2, fontsize=8, frameon=False)
    aside.grid(alpha=0.3)


def plot_failure(mp: Map, error: Any, path_png: str | Path, mission: Any = None) -> Path:
    """Draw why planning failed into ``path_png`` (PNG): the map, its start, via points and
    goal, the route found before planning failed (``error.route``, if any) with its smooth
    path, and a mark at the place that blocked it (``error.where``, if known), with the
    message as the title and the fleet's danger disc drawn there for scale.

    Parameters
    ----------
    mp : formats.maps.Map, the map planning failed on.
    error : the exception (``formats.errors.PlanningError``; ``route`` and ``where`` are
        optional attributes), its text is the title.
    path_png : str or Path, the PNG file written (parent folders are created).
    mission : formats.mission.Mission or None, gives the danger disc's radius (its largest
        danger radius; default None: 0.8 m).

    Returns
    -------
    Path of the PNG written.
    """
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 8), dpi=110)
    xmin, ymin, xmax, ymax = mp.bounds
    ax.add_patch(plt.Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, lw=1.5, ec="k"))
    for ob in mp.obstacles:
        if isinstance(ob, Circle):
            ax.add_patch(plt.Circle(ob.center, ob.radius, fc="#6c757d", ec="#343a40", lw=0.8))
        elif isinstance(ob, (Polygon, Box)):
            ax.add_patch(plt.Polygon(ob.vertices, closed=True, fc="#6c757d", ec="#343a40", lw=0.8))
    route = getattr(error, "route", None)
    if route is not None and len(route) >= 2:
        r = np.asarray(route, float)
        ax.plot(r[:, 0], r[:, 1], ls="--", lw=1.0, c="#1d3557", alpha=0.8, label="route found")
    for p, mk, lab in [(mp.start, "o", "start"), (mp.goal, "*", "goal")]:
        ax.plot(*p, marker=mk, ms=10, c="#2a9d8f", mec="k", zorder=5)
        ax.annotate(lab, p, fontsize=8, xytext=(6, -10), textcoords="offset points")
    for p in mp.via:
        ax.plot(*p, marker="D", ms=5, c="#ffb703", mec="k", zorder=5)
    where = getattr(error, "where", None)
    if where is not None:
        rd = float(mission.max_danger_radius) if mission is not None else 0.8
        ax.add_patch(plt.Circle(where, rd, fc="#e63946", ec="#e63946", alpha=0.3))
        ax.plot(*where, marker="x", ms=14, mew=3, c="#e63946", zorder=6, label="where planning failed")
        half = max(12.0, 0.08 * max(xmax - xmin, ymax - ymin))
        inset = ax.inset_axes((0.70, 0.02, 0.28, 0.40))
        for ob in mp.obstacles:
            if isinstance(ob, Circle):
                inset.add_patch(plt.Circle(ob.center, ob.radius, fc="#6c757d", ec="#343a40", lw=0.6))
            elif isinstance(ob, (Polygon, Box)):
                inset.add_patch(plt.Polygon(ob.vertices, closed=True, fc="#6c757d", ec="#343a40", lw=0.6))
        if route is not None and len(route) >= 2:
            inset.plot(r[:, 0], r[:, 1], ls="--", lw=1.0, c="#1d3557")
        inset.add_patch(plt.Circle(where, rd, fc="#e63946", ec="#e63946", alpha=0.3))
        inset.plot(*where, marker="x", ms=10, mew=2, c="#e63946")
        inset.set_xlim(where[0] - half / 3, where[0] + half / 3)
        inset.set_ylim(where[1] - half / 3, where[1] + half / 3)
        inset.set_aspect("equal")
        inset.tick_params(labelsize=6)
        inset.set_title("close-up", fontsize=7)
    pad = 0.02 * max(xmax - xmin, ymax - ymin)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("planning failed: " + "\n".join(textwrap.wrap(str(error), 110)), fontsize=9,
                 loc="left", color="#9d0208")
    if route is not None or where is not None:
        ax.legend(loc="upper left", fontsize=8)
    out = Path(path_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", bbox_inches="tight")
    plt.close(fig)
    return out
