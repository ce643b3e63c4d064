"""The predictive policy against UOs and a runaway member, through the production runtime on
the double-integrator simulator (tests/harness.py): danger entries and the speed envelope."""

from __future__ import annotations

import numpy as np
import pytest

from executor.level2.predictive import PredictivePolicy
from executor.level2.reactions import PredictiveParams
from tests.harness import V_FORM, encounter, fly, slot_at

DANGER = 0.8 + 0.5   # danger radius 0.8 m (default) + the UOs' radius 0.5 m: an entry below
ONE = np.zeros((1, 2))
OFFS = np.array([[0.0, 0.0], [-3.0, 3.0], [-3.0, -3.0]])   # paper triangle, row 0 = RV
EDGES = [(0, 1), (1, 0), (0, 2), (2, 0), (1, 2), (2, 1)]   # 1<->2, 2<->3, 1<->3


def aimed(speed: float, angle_deg: float, *, dist0: float = 40.0, offsets=ONE, edges=(),
          aim: int = 0, settle_s: float = 8.0, **kw):
    """A UO at ``speed`` along heading ``angle_deg`` (0: the formation's heading, 180:
    head-on, 90: crossing from the right), timed to hit vehicle ``aim``'s nominal slot,
    starting ``dist0`` [m] from it in the relative motion; run until it is well past."""
    a = np.deg2rad(angle_deg)
    uv = speed * np.array([np.cos(a), np.sin(a)])
    rel = float(np.hypot(V_FORM - uv[0], uv[1]))
    t_hit = 1.0 + dist0 / max(rel, 1e-9)                 # 1 s: the start ramp's lag
    t_end = t_hit + settle_s + 6.0 / max(rel, 0.1)
    m = encounter(offsets, list(edges), t_end=t_end, **{k: v for k, v in kw.items()
                                                        if k in ("mode", "sensing", "noise", "seed")})
    p0 = slot_at(m, aim, t_hit) - uv * t_hit
    m = encounter(offsets, list(edges), [(p0, uv)], t_end=t_end,
                  **{k: v for k, v in kw.items() if k in ("mode", "sensing", "noise", "seed")})
    return fly(m, policy=kw.get("policy"))


def head_on(speed: float, **kw):
    return aimed(speed, 180.0, **kw)


def crossing(speed: float, **kw):
    return aimed(speed, 90.0, **kw)


def min_uo(f) -> float:
    return f.safety().min_uo_dist_m


def test_paper_rule_alone_lets_a_3ms_head_on_uo_into_the_danger_area() -> None:
    # the paper's rule cannot keep a fast UO out (why the predictive policy exists)
    assert min_uo(head_on(3.0, dist0=12, mode="paper")) < DANGER
    assert min_uo(crossing(3.0, dist0=12, mode="paper")) < DANGER


@pytest.mark.parametrize("angle", range(0, 360, 45))
def test_predictive_1p5_ms_from_any_direction(angle: int) -> None:
    # one vehicle, UO at 1.5 m/s aimed at it from 8 directions: never in the danger area
    f = aimed(1.5, angle, dist0=12)
    assert f.of_type("topology_add") and min_uo(f) >= DANGER
    assert f.danger_entries == [] and f.collisions == []


@pytest.mark.parametrize("angle,aim", [(180, 0), (90, 0), (180, 1), (270, 2), (0, 2)])
def test_predictive_triangle_zero_danger_entries_and_restored(angle: int, aim: int) -> None:
    f = aimed(1.5, angle, dist0=15, offsets=OFFS, edges=EDGES, aim=aim, settle_s=25.0)
    assert f.danger_entries == [] and f.collisions == []
    assert min_uo(f) >= DANGER
    # the triangle's slowest coupled mode is -0.096 1/s (tests/controller): back below
    # 0.1 m within 25 s of the UO's last reaction
    last = max(e["t"] for e in f.of_type("topology_remove"))
    assert f.restored_after(last, hold=1.0) <= 25.0


@pytest.mark.parametrize("vel,dur", [((2.058, -1.5), 6.0), ((3.558, -1.5), 3.0),
                                     ((2.058, -3.0), 3.0)])
def test_runaway_member_kept_out_of_danger_areas(vel: tuple[float, float], dur: float) -> None:
    # vehicle 2 (row 1) ignores its controller for dur s from t = 4 s, on a course through
    # vehicle 3's slot or the RV's; it keeps its formation edges, so the others' reactions
    # move desired positions (Table I) and need not show as topology events
    f = fly(encounter(OFFS, EDGES, t_end=60.0, runaway=(1, 4.0, dur, vel)))
    s = f.safety()
    assert f.danger_entries == [] and f.collisions == []
    assert s.min_vv_dist_m < 2.0                      # it did come close (slots 3-6 m apart)
    # rejoined: the triangle (slowest mode -0.096 1/s) restored within 45 s
    assert f.restored_after(4.0 + dur, hold=1.0) <= 45.0


def test_predictive_with_sensor_noise() -> None:
    for case in (head_on, crossing):
        for v, seed in ((1.5, 1), (3.0, 2)):
            f = case(v, dist0=15, noise=0.05, seed=seed)
            assert f.danger_entries == [] and min_uo(f) >= DANGER


def bisect_speed(case, lo: float, hi: float, tol: float = 0.5, **kw) -> float:
    """Highest speed in [lo, hi] with no danger entry, assuming pass below / fail above."""
    if min_uo(case(hi, **kw)) >= DANGER:
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if min_uo(case(mid, **kw)) >= DANGER:
            lo = mid
        else:
            hi = mid
    return lo


def test_speed_envelope_by_bisection() -> None:
    """Highest UO speed with no danger entry (single vehicle, formation at 2.058 m/s)."""
    env = {
        ("head_on", 30.0): bisect_speed(head_on, 1.5, 40.0, dist0=35.0),
        ("crossing", 30.0): bisect_speed(crossing, 1.5, 40.0, dist0=35.0),
        ("head_on", 10.0): bisect_speed(head_on, 1.5, 40.0, dist0=35.0, sensing=10.0),
        ("crossing", 10.0): bisect_speed(crossing, 1.5, 40.0, dist0=35.0, sensing=10.0),
    }
    print("envelope [m/s] by (case, sensing_range):", env)
    # the limit is about sensing range / (time to side-step 0.8 m + the estimator's lag);
    # docs/validation.md states the measured envelope
    assert env[("head_on", 30.0)] >= 20.0 and env[("crossing", 30.0)] >= 20.0
    assert env[("head_on", 10.0)] >= 6.0 and env[("crossing", 10.0)] >= 6.0
    assert min_uo(head_on(1.5, dist0=35.0)) >= DANGER         # the required 1.5 m/s
    assert min_uo(crossing(1.5, dist0=35.0)) >= DANGER


def _grid20() -> tuple[np.ndarray, list[tuple[int, int]]]:
    """20 vehicles on a 3 m grid behind the RV (row 0), each reacting to the neighbour in
    front and to the one beside it towards the centre line (a tree with local cycles)."""
    gx, gy = np.meshgrid(np.arange(5) * -3.0, (np.arange(4) - 1.5) * 3.0)
    offs = np.stack([gx.ravel(), gy.ravel()], 1)
    offs = offs[np.lexsort((np.abs(offs[:, 1]), -offs[:, 0]))]
    offs -= offs[0]
    edges = []
    for b in range(1, 20):
        d = np.linalg.norm(offs[:b] - offs[b], axis=1)
        edges.append((int(np.argmin(d)), b))
    return offs, edges


def _uos_at(m0, offs: np.ndarray, rng: np.random.Generator, m: int = 10, speed: float = 1.5):
    """m UOs from random directions, each aimed at a random vehicle's nominal slot 6-16 s
    after the start, starting at least 8 m from every slot."""
    out = []
    while len(out) < m:
        t_hit, a, k = rng.uniform(8, 18), rng.uniform(0, 2 * np.pi), rng.integers(0, len(offs))
        v = speed * np.array([np.cos(a), np.sin(a)])
        p = slot_at(m0, int(k), t_hit) - v * t_hit
        if np.linalg.norm(offs - p, axis=1).min() >= 8.0:
            out.append((p, v))
    return out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_twenty_vehicles_ten_uos(seed: int) -> None:
    # dense traffic on a 20-vehicle formation: zero danger entries, against UOs and mutual
    offs, edges = _grid20()
    m0 = encounter(offs, edges, t_end=30.0)
    f = fly(encounter(offs, edges, _uos_at(m0, offs, np.random.default_rng(seed)), t_end=30.0))
    assert f.danger_entries == [] and f.collisions == [], f.danger_entries[:3]


def test_policy_parameters_reach_the_runtime() -> None:
    # a policy factory with other parameters: a longer horizon reacts earlier (first
    # topology_add) to the same head-on UO
    first = []
    for h in (2.0, 4.0):
        f = aimed(1.5, 180.0, dist0=25.0, policy=lambda ctx, h=h: PredictivePolicy(
            ctx, PredictiveParams(horizon_s=h)))
        first.append(min(e["t"] for e in f.of_type("topology_add")))
    assert first[1] < first[0] - 0.5
