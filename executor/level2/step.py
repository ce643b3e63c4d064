"""One Level 2 control step of the fleet in one compiled call: sensing, the policy's
reactions (``none``, ``paper`` or ``predictive``), their feed-forward, the certificate
cache and the reaction events' test (docs/design.md, "Level 2 in one compiled call").

``level2_step`` runs every control step. It finishes the step itself when nothing rare
happens, and otherwise raises a flag in its status record and leaves the rare part to
Python (executor/level2/stage.py): a certificate to compute, reaction events to write,
a side-step the map newly blocks, an evasion to run, or buffers too small. The data it
reads and writes is named: numpy record arrays whose dtypes are defined here
(``VEHICLE``, ``CONFIG``, ``OBJECT``, ``REACTION``, ``STATUS``), so a kernel reads
``c.horizon_s`` and ``veh.danger``, not a position in a tuple.

``orca`` and ``cbf`` run the same call with ``MODE_EXTERNAL``: it senses, and Python calls
their libraries.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from executor.level2.kernels import (
    _cert_factors,
    _cert_key,
    _feed_forward,
    _policy_prelude,
    _reaction_key_changes,
    _sense_step,
    _sidesteps_clear,
    paper_reactions,
    policy_reactions,
    squeeze_points,
)

__all__ = ["VEHICLE", "CONFIG", "OBJECT", "REACTION", "STATUS", "MODE_NONE", "MODE_PAPER",
           "MODE_PREDICTIVE", "MODE_EXTERNAL", "level2_step", "paper_rule", "control_terms",
           "StepBuffers",
           "new_config", "vehicle_records", "object_records"]

#: ``CONFIG.mode``: which policy the step runs
MODE_NONE, MODE_PAPER, MODE_PREDICTIVE, MODE_EXTERNAL = 0, 1, 2, 3

#: Per vehicle (N,): alert, danger radius [m], max acceleration [m/s^2], sensing range [m],
#: the predictive hold gap r_V (1 + margin + hold margin) [m], and for a vessel the turn
#: rate [rad/s] and speed limit [m/s] its predictions use (turn_rate 0: a point vehicle).
VEHICLE = np.dtype([("alert", "f8"), ("danger", "f8"), ("max_accel", "f8"),
                    ("sensing", "f8"), ("hold_gap", "f8"), ("turn_rate", "f8"),
                    ("vmax", "f8")])

#: The run's constants (one record). The predictive extension's tuning is documented in
#: executor/level2/predictive.py, the certificate cache's in executor/level2/stage.py.
CONFIG = np.dtype([
    ("mode", "i8"), ("uses_velocities", "?"), ("evasion", "?"), ("paper_rule", "?"),
    ("resolve_squeezes", "?"), ("map_kind", "i8"), ("bounds", "f8", (4,)),
    ("brute_max_pairs", "i8"), ("id_span", "i8"), ("weight_bins", "i8"),
    ("alpha", "f8"), ("beta", "f8"), ("w_paper", "f8"),
    ("horizon_s", "f8"), ("hold_factor", "f8"), ("trigger_factor", "f8"),
    ("full_depth", "f8"), ("w_min", "f8"), ("w_span", "f8"), ("retreat", "f8"),
    ("dodging_mps", "f8"), ("dodge_mps", "f8"), ("moving_speed", "f8"),
    ("stopped_deviation", "f8"), ("coop_radius", "f8"), ("coop_weight", "f8"),
    ("quiet_eps", "f8"), ("sidestep_margin", "f8"), ("ray_step", "f8"),
    ("length_cost", "f8"), ("accel_frac", "f8"), ("t_frac", "f8"), ("t_min", "f8"),
    ("evade_horizon", "f8"), ("evade_margin", "f8"), ("evade_hold", "f8"),
    ("evade_map_trigger", "f8"), ("squeeze_margin", "f8"), ("squeeze_speed", "f8"),
    ("squeeze_lead", "f8"), ("squeeze_accel", "f8"), ("squeeze_speed_cost", "f8"),
    ("squeeze_switch", "f8"), ("squeeze_switch_abs", "f8"), ("squeeze_cancel", "f8"),
    ("squeeze_map_cost", "f8"), ("squeeze_times", "f8", (31,)),
    ("squeeze_candidates", "f8", (65, 2))])

#: Per sensed object (M,): id, vehicle row or -1, radius [m], the controlled member it is
#: or -1 (``coupled``), and whether its velocity comes over the formation's links.
OBJECT = np.dtype([("id", "i8"), ("vehicle", "i8"), ("radius", "f8"), ("coupled", "i8"),
                   ("comms", "?")])

#: One reaction: vehicle row i, object row j, desired point target + disp moving at
#: target_v, weight w, distance, inside the alert area, time to and distance of the
#: closest approach, whether its edge is new, its feed-forward [m/s^2].
REACTION = np.dtype([("i", "i8"), ("j", "i8"), ("target", "f8", (2,)), ("disp", "f8", (2,)),
                     ("target_v", "f8", (2,)), ("w", "f8"), ("dist", "f8"),
                     ("inside", "?"), ("t_ca", "f8"), ("miss", "f8"), ("added", "?"),
                     ("accel", "f8", (2,))])

#: What a step leaves (one record). The policy's memory: ``n_keys`` reacting pairs,
#: ``n_squeezes`` held squeezes, ``n_blocked`` pairs whose side-step the map blocks (in
#: the memory's buffers). The step's result: ``n_reactions`` rows of the reaction buffer
#: (before the certificate when a flag is up, else the applied ones), ``n_terms`` reaction
#: terms for the control stage, ``n_new_blocked`` rows of newly blocked pairs, ``need``
#: the buffer size a step that did not fit asks for (then nothing else is written),
#: ``n_near`` map elements near the vehicles in the near buffer (when the evasion runs),
#: the map's elements in reach (``search``) and the flags for Python: ``certify`` (a
#: certificate is due), ``track`` (the reactions' events change), ``evade`` (the evasion
#: runs), ``fresh`` (no cached certificate applies: the cache is cleared).
STATUS = np.dtype([("n_keys", "i8"), ("n_squeezes", "i8"), ("n_blocked", "i8"),
                   ("n_reactions", "i8"), ("n_terms", "i8"), ("n_new_blocked", "i8"),
                   ("need", "i8"), ("n_near", "i8"), ("search", "?"), ("certify", "?"),
                   ("track", "?"), ("evade", "?"), ("fresh", "?")])


@njit(cache=True)
def level2_step(t, p, v, v_ref, uo_p, draws, ctrl, W, ptr, idx, veh, cfg, obj, sense, E,
                mem, cert, track, buf, status, do_sense):
    """One Level 2 step of the fleet.

    Parameters
    ----------
    t : float [s]. p, v : (N, 2) float64 [m], [m/s], true vehicle states. v_ref : (N, 2)
        the formation velocity of each vehicle [m/s], or (0, 2). uo_p : (U, 2) true UO
        positions [m]. draws : (M, 2) sensor noise [m] or (0, 2). ctrl : (N,) bool,
        controlled vehicles. W : (N, N) the topology's weights; ptr, idx : the coupling's
        CSR (the formation terms ``skip`` marks).
    veh : (N,) ``VEHICLE``. cfg : (1,) ``CONFIG``. obj : (M,) ``OBJECT``.
    sense : (vrow, urow, sensed, x, xv, tl, cnt): the vehicle rows then UO rows sensed, the
        objects the alpha-beta filter tracks and its state (updated in place).
    E : (L, 6) the map's element table (executor/level2/obstacles.py).
    mem : (keys, squeeze rows, squeeze velocities, blocked keys, evading): the policy's
        memory, counts in ``status``; read at the start, written at the end.
    cert : (key, pairs, factors, due): the certificate cache's last key (empty: none), its
        decided pairs and factors, and whether a new certificate is due. track : the
        reaction tracker's (alert keys, edge keys).
    buf : (p_obj (M, 2), v_est (M, 2), coupled (M,), reactions (C,) ``REACTION``, ex_i (C,),
        ex_f (C, 9), skip (E,), new_blocked (C, 3), near (starts (N + 1,), elements (N L,),
        distances (N L,)): the map near each vehicle when the evasion runs): what the step
        writes.
    status : (1,) ``STATUS``. do_sense : sense (else p_obj, v_est hold this step's).

    Returns
    -------
    None; the results are in ``buf``, ``mem`` and ``status``.
    """
    c = cfg[0]
    s = status[0]
    p_obj, v_est, coupled, rx, ex_i, ex_f, skip, new_blocked, near_b = buf
    if do_sense:
        vrow, urow, sensed, x, xv, tl, cnt = sense
        po, vo = _sense_step(p, uo_p, vrow, urow, draws, v, obj.vehicle.copy(),
                            obj.comms.copy(), sensed, x, xv, tl, cnt, t, c.alpha, c.beta,
                            c.uses_velocities)
        p_obj[:] = po
        if vo.shape[0]:
            v_est[:] = vo
    s.n_reactions = s.n_terms = s.n_new_blocked = s.need = s.n_near = 0
    s.search = s.certify = s.track = s.evade = s.fresh = False
    coupled[:] = obj.coupled
    if c.mode == MODE_EXTERNAL:
        return
    keys, sq_rows, sq_u, sb, evading = mem
    if c.mode == MODE_PREDICTIVE:
        cols, acc, cpl, nkeys, hrows, hu, blocked, new, new_el = _predictive(
            p, v, v_ref, p_obj, v_est, ctrl, W, veh, c, obj, E, keys[:s.n_keys],
            sq_rows[:s.n_squeezes], sq_u[:s.n_squeezes], sb[:s.n_blocked], evading, near_b, s)
        coupled[:] = cpl
    else:
        cols = paper_rule(p, p_obj, ctrl, W, veh, c, obj, c.mode == MODE_PAPER)
        acc = np.zeros((cols[0].shape[0], 2))
        nkeys, hrows, hu = keys[:0], sq_rows[:0], sq_u[:0]
        blocked, new, new_el = sb[:0], np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    k = cols[0].shape[0]
    nb = new.shape[0]
    if (k > rx.shape[0] or nkeys.shape[0] > keys.shape[0] or blocked.shape[0] > sb.shape[0]
            or nb > new_blocked.shape[0]):
        s.need = max(k, nkeys.shape[0], blocked.shape[0], nb)
        return
    # the policy's memory, the newly blocked pairs, the reactions before the certificate
    s.n_keys, s.n_squeezes, s.n_blocked = nkeys.shape[0], hrows.shape[0], blocked.shape[0]
    keys[:s.n_keys] = nkeys
    sq_rows[:s.n_squeezes] = hrows
    sq_u[:s.n_squeezes] = hu
    sb[:s.n_blocked] = blocked
    for q in range(nb):
        new_blocked[q, 0], new_blocked[q, 1], new_blocked[q, 2] = new[q, 0], new[q, 1], new_el[q]
    s.n_new_blocked = nb
    _write_reactions(rx, cols, acc)
    s.n_reactions = k
    _certificate_cache(rx, k, obj, coupled, c, ptr, idx, cert, track, ex_i, ex_f, skip, s)


@njit(cache=True)
def _write_reactions(rx, cols, acc):
    """The reactions' columns (i, j, target, disp, w, added, target_v, dist, inside, t_ca,
    miss) and feed-forward ``acc`` into the first rows of ``rx``."""
    i, j, target, disp, w, added, tv, dist, ins, tf, ms = cols
    for q in range(i.shape[0]):
        e = rx[q]
        e.i, e.j, e.w, e.dist, e.inside = i[q], j[q], w[q], dist[q], ins[q]
        e.t_ca, e.miss, e.added = tf[q], ms[q], added[q]
        e.target[0], e.target[1] = target[q, 0], target[q, 1]
        e.disp[0], e.disp[1] = disp[q, 0], disp[q, 1]
        e.target_v[0], e.target_v[1] = tv[q, 0], tv[q, 1]
        e.accel[0], e.accel[1] = acc[q, 0], acc[q, 1]


@njit(cache=True)
def _no_reactions():
    """The columns of no reaction."""
    zi, zf, zb, z2 = np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.bool_), np.zeros((0, 2))
    return zi, zi, z2, z2, zf, zb, z2, zf, zb, zf, zf


@njit(cache=True)
def paper_rule(p, po, ctrl, W, veh, c, obj, paper):
    """``avoidance: paper``: Algorithms 1 and 2 (executor/level2/algorithms.py, line by
    line) for every controlled vehicle i and every object j it senses: ``paper_reactions``
    holds j at p_cross on i's alert circle (lines 1-6, 9-11, 15-17), and the reaction's
    edge T_{j->i} is new unless i already reacts to the vehicle j (W[i, j] > 0: lines 7-8,
    12-14). Nothing when not ``paper`` (``none``), without objects or controlled vehicles.

    Parameters
    ----------
    p : (N, 2) float [m], vehicle positions. po : (M, 2) float [m], sensed object positions.
    ctrl : (N,) bool, the controlled vehicles. W : (N, N) the topology's weights.
    veh : (N,) ``VEHICLE`` (alert, sensing). c : a ``CONFIG`` record (brute_max_pairs,
        w_paper). obj : (M,) ``OBJECT`` (vehicle). paper : run the rule (False: ``none``).

    Returns
    -------
    The reactions' columns (i, j, target, disp, w, added, target_v, dist, inside, t_ca,
    miss), sorted by (i, j).
    """
    n, m = p.shape[0], po.shape[0]
    any_ctrl = False
    for a in range(n):
        if ctrl[a]:
            any_ctrl = True
    if not paper or m == 0 or not any_ctrl:
        return _no_reactions()
    ov = obj.vehicle.copy()
    i, j, target, disp, dist = paper_reactions(p, po, ov, veh.alert.copy(),
                                               veh.sensing.copy(), ctrl, c.brute_max_pairs)
    k = i.shape[0]
    added = np.empty(k, np.bool_)
    for q in range(k):
        jv = ov[j[q]]
        added[q] = not (jv >= 0 and W[i[q], jv] > 0)     # lines 7-8 / 12-14: a new edge
    return (i, j, target, disp, np.full(k, c.w_paper), added, np.zeros((k, 2)), dist,
            np.ones(k, np.bool_), np.zeros(k), dist.copy())


@njit(cache=True)
def _predictive(p, v, v_ref, po, vo, ctrl, W, veh, c, obj, E, held, hrows, hu, sb,
                evading, near_b, s):
    """``avoidance: predictive`` (executor/level2/predictive.py documents each rule): the
    prelude (the cooperative objects, the map in reach, a quiet step, a threat for the
    evasion), the reactions with hysteresis, the side-steps kept off the map, the
    squeezes, the feed-forward; the pairs the map blocks (held, and new: an event each)."""
    n = p.shape[0]
    ov, orad = obj.vehicle.copy(), obj.radius.copy()
    any_evading = False
    any_ctrl = False
    for a in range(n):
        any_evading = any_evading or evading[a]
        any_ctrl = any_ctrl or ctrl[a]
    holds = held.shape[0] > 0 or hrows.shape[0] > 0 or sb.shape[0] > 0 or any_evading
    coop, cpl, search, quiet, threat, near = _policy_prelude(
        p, v, v_ref, po, vo, ov, orad, obj.coupled.copy(), ctrl, not holds, evading, veh, c, E)
    s.search = search
    s.evade = c.evasion and (threat or any_evading)
    if s.evade and search:
        _keep_near(near, near_b, s)                   # the evasion's map, for Python
    no_new, no_el = np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    if quiet and not threat:
        # nothing in reach, nothing held: no reaction, the memory unchanged
        return (_no_reactions(), np.zeros((0, 2)), cpl, held, hrows, hu, sb, no_new, no_el)
    if po.shape[0] == 0 or not any_ctrl:
        return (_no_reactions(), np.zeros((0, 2)), cpl, held[:0], hrows, hu, sb[:0], no_new,
                no_el)
    (i, j, target, disp, w, added, tv, dist, ins, tf, ms, keys,
     squeeze) = policy_reactions(p, v, v_ref, po, vo, ov, obj.id.copy(), coop, cpl, ctrl, W,
                                 held, veh, c)
    sblk = np.zeros((0, 3), np.int64)
    blk = np.zeros((0, 3), np.int64)
    ost, oel, odist = near
    if i.shape[0] and search:
        disp, _, sblk = _sidesteps_clear(p, v, v_ref, i, j, target, disp, tf, cpl, ost, oel,
                                        E, veh, c)
    if c.resolve_squeezes and i.shape[0] and not squeeze:
        hrows, hu = hrows[:0], hu[:0]                  # no vehicle has two side-steps
    elif c.resolve_squeezes and i.shape[0]:
        pred = _squeezable(W, i, j, cpl)
        base = v_ref if v_ref.shape[0] > 0 else v
        disp, tv, _, hrows, hu, blk = squeeze_points(i, j, target, disp, w, tv, pred, p, v,
                                                     po, vo, base, hrows, hu, search, E, ost,
                                                     oel, odist, veh, c)
    acc = np.zeros((i.shape[0], 2))
    if i.shape[0] and c.accel_frac > 0:
        acc = _feed_forward(p, i, j, target, disp, tf, cpl, veh.max_accel.copy(),
                           c.accel_frac, c.t_frac, c.t_min)
    cols = (i, j, target, disp, w, added, tv, dist, ins, tf, ms)
    now, now_el = _blocked_now(sblk, blk, j, obj, c.id_span)
    blocked = sb
    if sb.shape[0] or now.shape[0]:
        blocked = _kept_blocked(sb, keys)
        if now.shape[0]:
            nk = np.empty(now.shape[0], np.int64)
            for q in range(now.shape[0]):
                nk[q] = now[q, 0] * c.id_span + now[q, 1]
            blocked = np.unique(np.concatenate((blocked, nk)))
    new, new_el = _not_held(now, now_el, sb, c.id_span)
    return cols, acc, cpl, keys, hrows, hu, blocked, new, new_el


@njit(cache=True)
def _keep_near(near, near_b, s):
    """The map's elements near each vehicle (``ObstacleField.near``'s CSR form) into the
    buffers ``near_b``, ``s.n_near`` of them."""
    ost, oel, odist = near
    bs, be, bd = near_b
    bs[:] = ost
    k = min(oel.shape[0], be.shape[0])              # at most every element per vehicle
    be[:k] = oel[:k]
    bd[:k] = odist[:k]
    s.n_near = k


@njit(cache=True)
def _squeezable(W, i, j, cpl):
    """(K,) the reactions a squeeze may resolve: to uncoupled objects, of vehicles no
    member reacts to."""
    n = W.shape[0]
    followed = np.zeros(n, np.bool_)
    for a in range(n):
        for b in range(n):
            if W[a, b] > 0:
                followed[b] = True
    pred = np.empty(i.shape[0], np.bool_)
    for q in range(i.shape[0]):
        pred[q] = cpl[j[q]] < 0 and not followed[i[q]]
    return pred


@njit(cache=True)
def _blocked_now(sblk, blk, j, obj, span):
    """This step's blocked side-steps ``sblk`` then squeezes ``blk`` (rows vehicle,
    reaction, element) as unique (vehicle row, object id) pairs in first-seen order, with
    the element of each pair's first row."""
    ns = sblk.shape[0]
    nb = ns + blk.shape[0]
    pairs = np.empty((nb, 2), np.int64)
    el = np.empty(nb, np.int64)
    k = 0
    for q in range(nb):
        a = sblk[q, 0] if q < ns else blk[q - ns, 0]
        rq = sblk[q, 1] if q < ns else blk[q - ns, 1]
        e = sblk[q, 2] if q < ns else blk[q - ns, 2]
        o = obj[j[rq]].id
        dup = False
        for r in range(k):
            if pairs[r, 0] == a and pairs[r, 1] == o:
                dup = True
                break
        if not dup:
            pairs[k, 0], pairs[k, 1], el[k] = a, o, e
            k += 1
    return pairs[:k].copy(), el[:k].copy()


@njit(cache=True)
def _kept_blocked(sb, keys):
    """The held blocked pairs (sorted keys) that still react (``keys``)."""
    out = np.empty(sb.shape[0], np.int64)
    c = 0
    for q in range(sb.shape[0]):
        for r in range(keys.shape[0]):
            if keys[r] == sb[q]:
                out[c] = sb[q]
                c += 1
                break
    return out[:c].copy()


@njit(cache=True)
def _not_held(now, now_el, sb, span):
    """The pairs of ``now`` not among the held blocked keys ``sb``: an event each."""
    keep = np.zeros(now.shape[0], np.bool_)
    for q in range(now.shape[0]):
        x = now[q, 0] * span + now[q, 1]
        r = np.searchsorted(sb, x)
        keep[q] = not (r < sb.shape[0] and sb[r] == x)
    k = int(keep.sum())
    out = np.empty((k, 2), np.int64)
    el = np.empty(k, np.int64)
    c = 0
    for q in range(now.shape[0]):
        if keep[q]:
            out[c, 0], out[c, 1], el[c] = now[q, 0], now[q, 1], now_el[q]
            c += 1
    return out, el


@njit(cache=True)
def _certificate_cache(rx, k, obj, coupled, c, ptr, idx, cert, track, ex_i, ex_f, skip, s):
    """The applied reactions when the cached certificate decides them and their events do
    not change: their terms for the control stage (ex_i, ex_f [target, target_v, disp, w,
    feed-forward]), the formation terms they replace (``skip``), and ``rx`` compacted to
    them; otherwise a flag for Python (executor/level2/stage.py, ``_stabilise``)."""
    prev_key, known, known_fac, due = cert
    prev_in, prev_ed = track
    skip[:] = False
    if k == 0:
        s.fresh = True
        s.track = prev_in.shape[0] > 0 or prev_ed.shape[0] > 0
        return
    i, j = rx.i[:k].copy(), rx.j[:k].copy()
    oids = obj.id.copy()
    has_prev = prev_key.shape[0] > 0
    key, same = _cert_key(i, j, oids, rx.added[:k].copy(), rx.w[:k].copy(), c.weight_bins,
                         c.id_span, prev_key, has_prev)
    if not same and (due or not has_prev):
        s.certify = True
        return
    fac, one = _cert_factors(key[:k], known, known_fac, 0.0 if same else 1.0)
    kept = np.zeros(k, np.bool_)
    m_t = max(oids.shape[0], 1)
    tkey = np.empty(k, np.int64)
    tin = np.empty(k, np.bool_)
    tad = np.empty(k, np.bool_)
    nk = 0
    for q in range(k):
        kept[q] = one or fac[q] > 0
        if kept[q]:
            tkey[nk] = i[q] * m_t + j[q]
            tin[nk], tad[nk] = rx[q].inside, rx[q].added
            nk += 1
    _, counts = _reaction_key_changes(tkey[:nk], tin[:nk], tad[:nk], prev_in, prev_ed)
    if counts[2] or counts[3] or counts[4] or counts[5]:
        s.track = True
        return
    r = 0
    for q in range(k):
        if not kept[q]:
            continue
        if r != q:
            _copy_row(rx, r, q)
        if not one:
            rx[r].w = rx[r].w * fac[q]
        r += 1
    control_terms(rx, r, coupled, ptr, idx, ex_i, ex_f, skip)
    s.n_reactions = r
    s.n_terms = r


@njit(cache=True)
def control_terms(rx, k, coupled, ptr, idx, ex_i, ex_f, skip):
    """The control stage's terms of the applied reactions ``rx[:k]``.

    Parameters
    ----------
    rx : (C,) ``REACTION`` rows, the first k applied. k : int.
    coupled : (M,) int64, the controlled member each object couples to, or -1.
    ptr, idx : the coupling's CSR (row pointers, column indices).
    ex_i : (C,) int64; ex_f : (C, 9) float; skip : (E,) bool: written.

    Returns
    -------
    None; ex_i[:k] the reacting rows, ex_f[:k] [target (2), target velocity (2),
    displacement (2), weight, feed-forward (2)], skip the formation terms the reactions
    replace (an existing edge to a controlled member: Alg. 1 lines 8-11).
    """
    skip[:] = False
    for r in range(k):
        e = rx[r]
        a = e.i
        ex_i[r] = a
        ex_f[r, 0], ex_f[r, 1] = e.target[0], e.target[1]
        ex_f[r, 2], ex_f[r, 3] = e.target_v[0], e.target_v[1]
        ex_f[r, 4], ex_f[r, 5] = e.disp[0], e.disp[1]
        ex_f[r, 6] = e.w
        ex_f[r, 7], ex_f[r, 8] = e.accel[0], e.accel[1]
        b = coupled[e.j]
        if not e.added and b >= 0:
            for cc in range(ptr[a], ptr[a + 1]):
                if idx[cc] == b:
                    skip[cc] = True


@njit(cache=True)
def _copy_row(rx, r, q):
    """rx[r] = rx[q], field by field."""
    a, b = rx[r], rx[q]
    a.i, a.j, a.w, a.dist, a.inside = b.i, b.j, b.w, b.dist, b.inside
    a.t_ca, a.miss, a.added = b.t_ca, b.miss, b.added
    for d in range(2):
        a.target[d], a.disp[d], a.target_v[d], a.accel[d] = (b.target[d], b.disp[d],
                                                             b.target_v[d], b.accel[d])


# ---------------------------------------------------------------------- the run's records


def new_config(mode: int, *, uses_velocities: bool, alpha: float = 0.0, beta: float = 0.0,
               w_paper: float = 1.0) -> np.ndarray:
    """A (1,) ``CONFIG`` for ``mode`` with the run-wide fields set (the predictive policy
    fills its own, ``PredictivePolicy.configure``).

    Parameters
    ----------
    mode : one of ``MODE_NONE``, ``MODE_PAPER``, ``MODE_PREDICTIVE``, ``MODE_EXTERNAL``.
    uses_velocities : the step estimates object velocities.
    alpha, beta : the alpha-beta filter's gains. w_paper : the paper rule's weight.

    Returns
    -------
    (1,) ``CONFIG`` record array (the other fields zero).
    """
    from executor.level2.certificate import WEIGHT_BINS_PER_OCTAVE
    from executor.level2.kernels import BRUTE_MAX_PAIRS
    from executor.level2.reactions import PAIR_ID_SPAN

    cfg = np.zeros(1, CONFIG)
    c = cfg[0]
    c["mode"], c["uses_velocities"] = mode, uses_velocities
    c["alpha"], c["beta"], c["w_paper"] = alpha, beta, w_paper
    c["brute_max_pairs"], c["id_span"] = BRUTE_MAX_PAIRS, PAIR_ID_SPAN
    c["weight_bins"] = WEIGHT_BINS_PER_OCTAVE
    return cfg


def vehicle_records(alert: np.ndarray, danger: np.ndarray, max_accel: np.ndarray,
                    sensing: np.ndarray, hold_gap: np.ndarray | None = None) -> np.ndarray:
    """(N,) ``VEHICLE`` rows.

    Parameters
    ----------
    alert, danger : (N,) float [m]. max_accel : (N,) float [m/s^2]. sensing : (N,) float
        [m]. hold_gap : (N,) float [m] or None (the alert radius).

    Returns
    -------
    (N,) ``VEHICLE`` record array.
    """
    n = len(alert)
    veh = np.zeros(n, VEHICLE)
    veh["alert"], veh["danger"], veh["max_accel"] = alert, danger, max_accel
    veh["sensing"] = sensing
    veh["hold_gap"] = alert if hold_gap is None else hold_gap
    return veh


def object_records(ids: np.ndarray, vehicle: np.ndarray, radius: np.ndarray,
                   coupled: np.ndarray, comms: np.ndarray) -> np.ndarray:
    """(M,) ``OBJECT`` rows of the sensed objects.

    Parameters
    ----------
    ids : (M,) int object ids. vehicle : (M,) int vehicle row or -1. radius : (M,) float
        [m]. coupled : (M,) int, the controlled member it is, or -1. comms : (M,) bool, its
        velocity comes over the formation's links.

    Returns
    -------
    (M,) ``OBJECT`` record array.
    """
    obj = np.zeros(len(ids), OBJECT)
    obj["id"], obj["vehicle"], obj["radius"] = ids, vehicle, radius
    obj["coupled"], obj["comms"] = coupled, comms
    return obj


class StepBuffers:
    """What ``level2_step`` reads and writes for one run: the records, the policy's memory
    and the per-layout buffers (reallocated when the sensed objects or the coupling change,
    grown when a step asks for more rows).

    Parameters
    ----------
    veh : (N,) ``VEHICLE``. cfg : (1,) ``CONFIG``. E : (L, 6) the map's element table.
    evading : (N,) bool, the policy's evading rows (read by the step; the policy updates it
        in place).
    """

    def __init__(self, veh: np.ndarray, cfg: np.ndarray, E: np.ndarray,
                 evading: np.ndarray) -> None:
        n = len(veh)
        # a writable copy: one compiled signature whatever the map (its table is read-only)
        self.veh, self.cfg, self.E = veh, cfg, np.array(E, float, order="C")
        self.status = np.zeros(1, STATUS)
        self.cap = 64
        self.mem = (np.zeros(self.cap, np.int64), np.zeros(n, np.int64), np.zeros((n, 2)),
                    np.zeros(self.cap, np.int64), evading)
        self.obj = np.zeros(0, OBJECT)
        self.buf: tuple = ()
        self._for: tuple = (None, None)
        self.kernel = level2_step
        self.external = int(cfg[0]["mode"]) == MODE_EXTERNAL

    def layout(self, key: Any, obj: np.ndarray, n_skip: int) -> None:
        """The buffers of one layout of the sensed objects and the coupling, made when
        ``key`` changes.

        Parameters
        ----------
        key : the layout (compared by identity). obj : (M,) ``OBJECT`` rows.
        n_skip : int, the coupling's CSR entries.
        """
        if self._for[0] is key and self._for[1] == n_skip:
            return
        self._for = (key, n_skip)
        self.obj = obj
        self._alloc(len(obj), n_skip)

    def _alloc(self, m: int, n_skip: int) -> None:
        c = self.cap
        n, L = len(self.veh), len(self.E)
        near = (np.zeros(n + 1, np.int64), np.zeros(n * L, np.int64), np.zeros(n * L))
        self.buf = (np.zeros((m, 2)), np.zeros((m, 2)), np.zeros(m, np.int64),
                    np.zeros(c, REACTION), np.zeros(c, np.int64), np.zeros((c, 9)),
                    np.zeros(n_skip, bool), np.zeros((c, 3), np.int64), near)

    def grow(self, need: int) -> None:
        """Room for ``need`` reactions (the memory's rows kept, the buffers new, this step's
        sensed objects copied).

        Parameters
        ----------
        need : int, the rows the step asked for.
        """
        while self.cap < need:
            self.cap *= 2
        keys, rows, u, sb, ev = self.mem
        k2, sb2 = np.zeros(self.cap, np.int64), np.zeros(self.cap, np.int64)
        k2[:len(keys)], sb2[:len(sb)] = keys, sb
        self.mem = (k2, rows, u, sb2, ev)
        p_obj, v_est = self.buf[0], self.buf[1]
        self._alloc(len(self.obj), len(self.buf[6]))
        self.buf[0][:], self.buf[1][:] = p_obj, v_est


def reaction_rows(r: Any, accel: np.ndarray) -> np.ndarray:
    """Reactions and their feed-forward as ``REACTION`` rows.

    Parameters
    ----------
    r : executor/level2/reactions.py ``Reactions`` (K entries). accel : (K, 2) float
        [m/s^2], or (0, 2) for none.

    Returns
    -------
    (K,) ``REACTION`` record array.
    """
    rows = np.zeros(len(r), REACTION)
    for name in ("i", "j", "target", "disp", "target_v", "w", "dist", "inside", "t_ca",
                 "miss", "added"):
        rows[name] = getattr(r, name)
    if len(accel):
        rows["accel"] = accel
    return rows
