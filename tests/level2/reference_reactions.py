"""Plain numpy definitions of Level 2's per-step quantities: the references the tests
compare the compiled kernels of executor/level2/kernels.py with (pairs, zones, the paper
rule, the predictive extension, the alpha-beta filter).

Written from their definitions (docs/design.md, the kernels' docstrings) over dense
vehicle x object arrays, in whatever operation order reads best; the kernels compute the
same formulas in another order, so the tests compare with a tolerance (``RTOL``, ``ATOL``).
Test helpers only: not imported by the library.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

#: relative tolerance of a kernel against these references: the same formulas in another
#: operation order differ by a few ulps (about 1e-15 relative) per operation
RTOL = 1e-12
#: absolute tolerance [m, s, m/s, weight] for values near zero (a difference of positions
#: of order 100 m carries about 1e-14 of rounding)
ATOL = 1e-12


def _norm(x: np.ndarray) -> np.ndarray:
    return np.linalg.norm(x, axis=-1)


def pairs(pv: np.ndarray, po: np.ndarray, reach_a: np.ndarray,
          reach_b: np.ndarray | None = None, cap: np.ndarray | None = None,
          active: np.ndarray | None = None, owner: np.ndarray | None = None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, dist) sorted by (i, j): active vehicle i, object j that is not i itself, with
    |p_j - p_i| <= min(reach_a[i] + reach_b[j], cap[i])."""
    n = len(pv)
    D = _norm(po[None, :, :] - pv[:, None, :])
    R = np.asarray(reach_a, float)[:, None] + (0.0 if reach_b is None
                                               else np.asarray(reach_b, float)[None, :])
    if cap is not None:
        R = np.minimum(R, np.asarray(cap, float)[:, None])
    ok = D <= R
    if active is not None:
        ok &= np.asarray(active, bool)[:, None]
    if owner is not None:
        ok &= np.asarray(owner)[None, :] != np.arange(n)[:, None]
    i, j = np.nonzero(ok)                                  # row-major: sorted by (i, j)
    return i, j, D[i, j]


def zone_pairs(centres: np.ndarray, radius: np.ndarray, points: np.ndarray,
               inclusive: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, dist) with |points[b] - centres[a]| <= radius[a] (< when not inclusive)."""
    D = _norm(points[None, :, :] - centres[:, None, :])
    r = np.asarray(radius, float)[:, None]
    a, b = np.nonzero(D <= r if inclusive else D < r)
    return a, b, D[a, b]


def paper_reactions(pv: np.ndarray, ra: np.ndarray, po: np.ndarray, owner: np.ndarray,
                    active: np.ndarray | None = None, cap: np.ndarray | None = None
                    ) -> dict[str, np.ndarray]:
    """The runtime form of Algorithms 1/2: every object j within r_Vi of active vehicle i
    (and within its sensing range), target p_j, disp r_Vi unit(p_i - p_j), with -x where
    p_i = p_j (the paper's crossing point then lies at +x of i)."""
    i, j, d = pairs(pv, po, ra, None, cap, active, owner)
    u = pv[i] - po[j]
    nu = _norm(u)
    small = nu < 1e-12
    u = np.where(small[:, None], np.array([-1.0, 0.0]), u / np.where(small, 1.0, nu)[:, None])
    return {"i": i, "j": j, "target": po[j], "disp": ra[i][:, None] * u, "dist": d}


def predictive_reactions(pv: np.ndarray, vv: np.ndarray, po: np.ndarray, vo: np.ndarray,
                         owner: np.ndarray, ra: np.ndarray, params: Any, H: float,
                         active: np.ndarray | None = None, cap: np.ndarray | None = None
                         ) -> dict[str, np.ndarray]:
    """The predictive extension over every pair (docs/design.md, "The predictive
    extension"): relative motion r0 = p_j - p_i, w = v_j - v_i; t_ca = max(-r0.w / |w|^2,
    0) (0 when |w|^2 <= 1e-12); miss within the horizon |r0 + w min(t_ca, H)|; react when
    that is < gap = r_Vi (1 + margin) or j is inside (dist <= r_Vi); side-step
    max(gap - |m|, 0) away from m = r0 + w t_ca (the left normal of w, or +y, when |m| <
    1e-12), plus ``retreat`` x that away from j; weight (w_min + (w_max - w_min)
    clip(1 - t_ca / H, 0, 1)) clip((gap - |m|) / max(gap - full_depth r_Vi, 1e-9), 0, 1).
    """
    i, j, d = pairs(pv, po, np.full(len(pv), np.inf), None, cap, active, owner)
    r0 = po[j] - pv[i]
    w = vo[j] - vv[i]
    w2 = (w * w).sum(axis=1)
    moving = w2 > 1e-12
    t_ca = np.where(moving, np.maximum(-(r0 * w).sum(axis=1) / np.where(moving, w2, 1.0), 0.0),
                    0.0)
    miss_h = _norm(r0 + w * np.minimum(t_ca, H)[:, None])
    gap = ra[i] * (1.0 + params.margin)
    inside = d <= ra[i]
    react = (miss_h < gap) | inside
    i, j, d, r0, w, t_ca, miss_h, gap, inside = (x[react] for x in (i, j, d, r0, w, t_ca,
                                                                     miss_h, gap, inside))
    mvec = r0 + w * t_ca[:, None]
    miss = _norm(mvec)
    left = np.stack([-w[:, 1], w[:, 0]], axis=1)
    nl = _norm(left)
    left = np.where((nl < 1e-12)[:, None], np.array([0.0, 1.0]),
                    left / np.where(nl < 1e-12, 1.0, nl)[:, None])
    head_on = miss < 1e-12
    nvec = np.where(head_on[:, None], left, -mvec / np.where(head_on, 1.0, miss)[:, None])
    shift = np.maximum(gap - miss, 0.0)
    desired = pv[i] + shift[:, None] * nvec
    if params.retreat > 0:
        away = np.where((d < 1e-12)[:, None], nvec, -r0 / np.where(d < 1e-12, 1.0, d)[:, None])
        desired = desired + (params.retreat * shift)[:, None] * away
    urgency = np.clip(1.0 - t_ca / max(H, 1e-9), 0.0, 1.0)
    depth = np.clip((gap - miss) / np.maximum(gap - params.full_depth * ra[i], 1e-9), 0.0, 1.0)
    wgt = (params.w_min + (params.w_max - params.w_min) * urgency) * depth
    return {"i": i, "j": j, "target": po[j], "disp": desired - po[j], "w": wgt,
            "target_v": vv[i], "dist": d, "inside": inside, "t_ca": t_ca, "miss": miss_h}


class AlphaBeta:
    """The alpha-beta filter per object id (estimation.AlphaBetaEstimator's definition): a
    new object starts at its position with v = 0; while its time does not advance it keeps
    its estimate; its second sample gives the finite difference (pos - x) / dt and x = pos;
    later ones the alpha-beta update (prediction x + v dt, residual r, x += alpha r,
    v += beta r / dt). Objects not sensed are forgotten."""

    def __init__(self, alpha: float, beta: float) -> None:
        self.alpha, self.beta = alpha, beta
        self.state: dict[Any, tuple[np.ndarray, np.ndarray, float, int]] = {}

    def update(self, t: float, ids: Sequence[Any], positions: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        new = {}
        for o, z in zip(ids, np.asarray(positions, float)):
            if o not in self.state:
                new[o] = (z.copy(), np.zeros_like(z), t, 1)
                continue
            x, v, tl, count = self.state[o]
            dt = t - tl
            if dt > 0 and count == 1:
                x, v, tl, count = z.copy(), (z - x) / dt, t, 2
            elif dt > 0:
                r = z - (x + v * dt)
                x, v, tl, count = x + v * dt + self.alpha * r, v + self.beta / dt * r, t, count + 1
            new[o] = (x, v, tl, count)
        self.state = new
        d = np.asarray(positions).shape[1]
        xs = np.array([new[o][0] for o in ids]).reshape(-1, d)
        vs = np.array([new[o][1] for o in ids]).reshape(-1, d)
        return xs, vs


def prediction_velocity(v: np.ndarray, v_ref: np.ndarray, moving_speed: float,
                        stopped_deviation: float) -> np.ndarray:
    """The velocities the predictive extension assumes: v_ref plus the deviation v - v_ref
    with its component along v_ref dropped while |v_ref| > moving_speed, else the deviation
    capped at stopped_deviation."""
    vr = np.array(np.broadcast_to(np.asarray(v_ref, float), v.shape))
    dv = v - vr
    sp = np.hypot(vr[:, 0], vr[:, 1])
    h = vr / np.maximum(sp, 1e-12)[:, None]
    along = np.sum(dv * h, axis=1)
    capped = dv * np.minimum(1.0, stopped_deviation / np.maximum(_norm(dv), 1e-12))[:, None]
    return vr + np.where((sp > moving_speed)[:, None], dv - along[:, None] * h, capped)


def quiet(p, v, vv, po, ov, vo, orad, coop, ctrl, alert, coop_radius, cap, danger, max_accel,
          H, gap_factor, eps, evasion, evade_h, evade_margin, evade_hold) -> bool:
    """No pair within reach of any of the three searches of the predictive policy: the
    paper rule's over the cooperative objects (alert coop_radius), the predictive
    extension's over the others (alert gap_factor + H |vv_i - vbar| and H |vo_j - vbar|,
    vbar the controlled vehicles' mean prediction velocity, or every vehicle's when all are
    controlled) and the evasion's over every object (speeds relative to the controlled
    vehicles' mean velocity); every reach eps wider."""
    def none_within(sel, a, b):
        return not len(pairs(p, po[sel], a, b, cap, ctrl, ov[sel])[0])

    if coop.any() and not none_within(coop, alert * coop_radius + eps, np.zeros(coop.sum())):
        return False
    sel = ~coop
    if sel.any():
        vbar = vv[ctrl].mean(axis=0) if not ctrl.all() else vv.mean(axis=0)
        a = alert * gap_factor + H * _norm(vv - vbar) + eps
        if not none_within(sel, a, H * _norm(vo[sel] - vbar)):
            return False
    if evasion:
        vbar = v[ctrl].mean(axis=0)
        ra = (_norm(v - vbar) + 0.5 * max_accel * evade_h) * evade_h + danger + evade_margin
        ra = ra + evade_hold + eps
        if not none_within(np.ones(len(po), bool), ra, _norm(vo - vbar) * evade_h + orad):
            return False
    return True


def cooperative(coupled, vehicle, v, v_ref, paper: bool, dodging_mps: float):
    """Objects coupled to a member are reacted to by the paper's rule (when ``paper``),
    unless the member's speed relative to v_ref exceeds dodging_mps; those are uncoupled."""
    coupled = np.array(coupled, np.intp)
    coop = (coupled >= 0) if paper else np.zeros(len(coupled), bool)
    if v_ref is not None and coop.any():
        fast = _norm(v - v_ref) > dodging_mps
        dodging = coop & fast[np.maximum(vehicle, 0)]
        coop &= ~dodging
        coupled = np.where(dodging, -1, coupled)
    return coop, coupled


def policy_reactions(pv, v, vv, v_ref, po, vo, ov, oid, coop, coupled, ra, cap, act, W,
                     held_keys, id_span, coop_radius, coop_weight, params_hold, trig_margin,
                     dodge_mps):
    """The predictive policy's reactions before the map and the squeezes: the paper rule
    over the cooperative objects within r_Vi coop_radius (weight coop_weight, target
    velocity 0, inside, t_ca 0, miss = dist), the predictive extension (``params_hold``)
    over the others kept where held (pair key in held_keys) or triggered (miss < r_Vi (1 +
    trig_margin) or inside), sorted by (i, j); added where W[i, vehicle of j] is not > 0;
    with v_ref rows the target velocity of reactions to uncoupled objects is v_ref_i + (v_i -
    v_ref_i) min(1, dodge_mps / |v_i - v_ref_i|). Returns (dict of the fields, sorted keys,
    squeeze: a vehicle nobody follows has two reactions to uncoupled objects)."""
    n = len(pv)
    fields = ("i", "j", "target", "disp", "w", "target_v", "dist", "inside", "t_ca", "miss")
    parts = []
    sc, sp = np.flatnonzero(coop), np.flatnonzero(~coop)
    if len(sc):
        c = paper_reactions(pv, ra * coop_radius, po[sc], ov[sc], act, cap)
        k = len(c["i"])
        c.update(j=sc[c["j"]], w=np.full(k, coop_weight), target_v=np.zeros((k, 2)),
                 inside=np.ones(k, bool), t_ca=np.zeros(k), miss=c["dist"].copy())
        parts.append(c)
    if len(sp):
        p = predictive_reactions(pv, vv, po[sp], vo[sp], ov[sp], ra, params_hold,
                                 params_hold.horizon_s, act, cap)
        held = np.isin(p["i"] * id_span + oid[sp[p["j"]]], held_keys)
        keep = held | (p["miss"] < ra[p["i"]] * (1.0 + trig_margin)) | p["inside"]
        p = {f: p[f][keep] for f in fields}
        p["j"] = sp[p["j"]]
        parts.append(p)
    out = {f: np.concatenate([q[f] for q in parts]) if parts else np.zeros(0) for f in fields}
    if not parts:
        out = {f: np.zeros((0, 2)) if f in ("target", "disp", "target_v") else
               np.zeros(0, np.int64 if f in "ij" else float) for f in fields}
    order = np.lexsort((out["j"], out["i"]))
    out = {f: x[order] for f, x in out.items()}
    i, j = out["i"].astype(np.int64), out["j"].astype(np.int64)
    jv = ov[j]
    out["added"] = ~((jv >= 0) & (W[i, np.maximum(jv, 0)] > 0))
    unc = coupled[j] < 0
    if len(v_ref):
        rel = v[i] - v_ref[i]
        f = np.minimum(1.0, dodge_mps / np.maximum(_norm(rel), 1e-12))
        out["target_v"] = np.where(unc[:, None], v_ref[i] + rel * f[:, None], out["target_v"])
    followed = (W > 0).any(axis=0)
    ii = i[unc & ~followed[i]]
    squeeze = bool(len(ii)) and int(np.bincount(ii, minlength=n).max()) >= 2
    return out, np.sort(i * id_span + oid[j]), squeeze


def feed_forward(pv, i, j, target, disp, t_ca, coupled, max_accel, accel_frac, t_frac, t_min):
    """The feed-forward of each reaction to an uncoupled object: side-step s = target + disp
    - p_i, min(accel_frac max_accel_i, 2 |s| / T^2) along s, T = max(t_frac t_ca, t_min);
    zero for the others."""
    s = target + disp - pv[i]
    sn = _norm(s)
    T = np.maximum(t_ca * t_frac, t_min)
    mag = np.minimum(accel_frac * max_accel[i], 2.0 * sn / (T * T))
    return np.where((coupled[j] < 0)[:, None], s * (mag / np.maximum(sn, 1e-12))[:, None], 0.0)
