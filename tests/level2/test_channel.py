"""The radio (executor/level2/channel.py): latency, jitter, loss, bursts, range loss, stale
estimates and timeouts, as a kernel (no simulator) and in runs (PyBullet, the real
topology handling)."""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from executor.level2.channel import Channel
from formats.environment import Burst, Comms

ROOT = Path(__file__).resolve().parents[2]
DT = 1.0 / 60.0


def _states(n: int, k: int, v: np.ndarray, accel: float = 0.0) -> np.ndarray:
    """States (n, 6) of vehicles moving from x = 10 i at velocity v (plus a along x)."""
    t = k * DT
    A = np.zeros((n, 6))
    A[:, 0] = 10.0 * np.arange(n) + v[0] * t + 0.5 * accel * t * t
    A[:, 1] = v[1] * t
    A[:, 3] = v[0] + accel * t
    A[:, 4] = v[1]
    return A


def _run(comms: Comms, steps: int, n: int = 3, seed: int = 0, v=(2.0, 0.5), accel: float = 0.0,
         crange: float = 60.0):
    """Every step's (latest send step, estimate) of the links, and the timeouts."""
    ch = Channel(comms, np.full(n, crange), DT, seed, tuple(range(1, n + 1)))
    latest, est, outs = [], [], []
    for k in range(steps):
        A = _states(n, k, np.asarray(v, float), accel)
        nout = ch.step(k, A, A)
        latest.append(ch.latest.copy())
        est.append(ch.R.copy())
        outs += [(k, *row) for row in ch.out[:nout].tolist()]
    return np.array(latest), np.array(est), outs, ch


def test_constant_latency_rounds_up_to_whole_steps_and_propagates_exactly():
    # 0.21 s at 60 Hz is 12.6 steps: every message arrives 13 steps after it was sent; a
    # constant-velocity sender is then estimated exactly (propagated with its velocity)
    latest, est, outs, ch = _run(Comms(delay_s=0.21), 200)
    k = np.arange(200)
    assert np.all(latest[13:, 0, 1] == k[13:] - 13)
    assert np.all(latest[:13, 0, 1] == 0)            # the initial state, known at t = 0
    truth = np.array([_states(3, kk, np.array([2.0, 0.5]))[1, :2] for kk in k])
    np.testing.assert_allclose(est[13:, 0, 1, :2], truth[13:], atol=1e-9)
    assert ch.max_age_s == pytest.approx(13 * DT, abs=1e-12)
    assert outs == []


def test_stale_estimates_are_propagated_up_to_the_horizon_then_held():
    # an accelerating sender behind a 0.5 s delay with a 0.2 s horizon: the estimate is the
    # state sent 30 steps ago propagated by 0.2 s with its velocity then
    latest, est, _, _ = _run(Comms(delay_s=0.5, horizon_s=0.2), 120, accel=0.5)
    k = 100
    s = k - 30
    sent = _states(3, s, np.array([2.0, 0.5]), 0.5)[1]
    expect = sent[0:2] + sent[3:5] * 0.2
    np.testing.assert_allclose(est[k, 0, 1, :2], expect, atol=1e-12)
    np.testing.assert_allclose(est[k, 0, 1, 2:4], sent[3:5], atol=1e-12)


def test_jitter_bounds_the_age_and_holding_order_costs_age():
    # uniform jitter in [0, 0.2] s on a 0.1 s latency: the age of the newest arrived message
    # never exceeds the rounded-up worst latency (+ one step), with or without reordering;
    # keeping the order holds early messages behind late ones, so its mean age is larger
    ages = {}
    for reorder in (False, True):
        comms = Comms(delay_s=0.1, jitter_kind="uniform", jitter_s=0.2, reorder=reorder)
        latest, _, _, _ = _run(comms, 2000, seed=4)
        off = ~np.eye(3, dtype=bool)
        age = ((np.arange(2000)[:, None, None] - latest) * DT)[100:][:, off]
        assert np.diff(latest[:, off], axis=0).min() >= 0
        bound = math.ceil((0.1 + 0.2) / DT - 1e-9) * DT
        assert age.max() <= bound + DT + 1e-12
        assert age.min() >= math.ceil(0.1 / DT - 1e-9) * DT - 1e-12
        ages[reorder] = age.mean()
    assert ages[False] > ages[True] + DT


def test_bernoulli_loss_rate_and_common_random_numbers():
    # the fraction of messages that arrive matches 1 - loss (binomial, 5 sigma), and a higher
    # loss under the same seed receives a subset of the lower loss's messages
    got = {}
    for q in (0.0, 0.2, 0.5, 0.8):
        latest, _, _, _ = _run(Comms(loss=q, timeout_s=1e6), 3000, seed=9)
        got[q] = [set(np.unique(latest[:, i, j]).tolist()) for i in range(3) for j in range(3)
                  if i != j]
        frac = np.mean([len(s) for s in got[q]]) / 3000
        n = 6 * 3000
        assert abs(frac - (1 - q)) < 5 * math.sqrt(q * (1 - q) / n) + 2e-3
    for lo, hi in ((0.0, 0.2), (0.2, 0.5), (0.5, 0.8)):
        assert all(b - {0} <= a for a, b in zip(got[lo], got[hi]))


def test_gilbert_elliott_stationary_loss_and_burst_length():
    b = Burst(p_good_bad=0.05, p_bad_good=0.25, loss_bad=0.9, loss_good=0.02)
    latest, _, _, _ = _run(Comms(burst=b, timeout_s=1e6), 20000, n=2, seed=3)
    recv = np.zeros(20000, bool)
    recv[np.unique(latest[:, 0, 1])] = True
    pi_bad = b.p_good_bad / (b.p_good_bad + b.p_bad_good)
    expect = pi_bad * b.loss_bad + (1 - pi_bad) * b.loss_good       # 0.1667
    lost = 1.0 - recv.mean()
    # bursts make the estimator's variance larger than binomial: 0.02 is ~5 of its sigmas
    assert lost == pytest.approx(expect, abs=0.02)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[1, recv.astype(int), 1]) != 0))[::2]
    assert runs.mean() > 2.0          # lost runs cluster (Bernoulli at 0.17 gives 1.2)


def test_range_loss_and_timeout_raise_once():
    # senders 10 and 20 m away from vehicle 0 with comm_range 15: beyond it nothing arrives;
    # the silent links are reported once, when their age passes the timeout
    latest, _, outs, ch = _run(Comms(range_exponent=2.0, timeout_s=0.5), 200, crange=15.0,
                               v=(0.0, 0.0))
    silent = {(int(i), int(j)) for _, i, j, _ in outs}
    assert silent == {(0, 2), (2, 0)}
    k_out = {(int(i), int(j)): k for k, i, j, _ in outs}
    assert k_out[(0, 2)] == 31                     # age 31 / 60 s > 0.5 s
    assert all(age == pytest.approx(31 * DT) for *_, age in outs)
    # within range the loss is (10 / 15)^2 = 0.44: links 0-1 and 1-2 still carry messages
    assert len(np.unique(latest[:, 0, 1])) > 60


def test_slow_broadcast_rate():
    latest, _, _, ch = _run(Comms(rate_hz=15.0), 100)
    assert ch.every == 4
    assert set(np.unique(latest[:, 0, 1]).tolist()) == set(range(0, 100, 4))
    assert ch.max_age_s == pytest.approx(3 * DT)


# ---------------------------------------------------------------------- in runs

@pytest.fixture(scope="module")
def paper():
    from executor.runtime import plan_schedule
    from formats.mission import load_mission

    m = load_mission(ROOT / "missions" / "paper.yaml")
    return m, plan_schedule(m, m.seed)


def _hashes(out: Path) -> tuple[str, str]:
    return tuple(hashlib.sha256((out / f).read_bytes()).hexdigest()
                 for f in ("events.jsonl", "trajectory.csv"))


def test_one_silent_link_reorganises_like_the_scripted_fault(tmp_path):
    from executor.runtime import run
    from executor.sim.outputs import read_events
    from formats.mission import load_mission

    m = load_mission(ROOT / "missions" / "scenarios" / "link_lost.yaml")
    m = replace(m, uos=(), duration_s=20.0)
    radio = replace(m, faults=(), comms=Comms(timeout_s=2.0, links=((1, 2, 1.0),)))
    s = run(radio, out_dir=tmp_path / "radio", plots=False)
    ev = read_events(tmp_path / "radio" / "events.jsonl")
    down = [e for e in ev if e["type"] == "fault"]
    assert len(down) == 1 and down[0]["kind"] == "link_down" and down[0]["link"] == "1<->2"
    assert down[0]["source"] == "channel"
    assert down[0]["message_age_s"] == pytest.approx(121 * DT, abs=1e-4)   # > 2.0 s
    t_down = down[0]["t"]
    assert t_down == pytest.approx(121 * DT, abs=1e-3)
    scripted = replace(m, faults=(replace(m.faults[0], t=t_down),))
    run(scripted, out_dir=tmp_path / "script", plots=False)
    ev2 = read_events(tmp_path / "script" / "events.jsonl")

    def topo(evs):
        return [(e["type"], e.get("edge"), e.get("edges"), e.get("topology"))
                for e in evs if e["type"].startswith(("topology", "stability"))]

    assert topo(ev) == topo(ev2)
    assert s.collisions == 0 and s.danger_violations == 0
    assert s.details["level2"] == "on"
    assert s.details["max_message_age_s"] == pytest.approx(121 * DT, abs=1e-3)


def test_loss_is_monotone_in_the_mean_formation_error(paper, tmp_path):
    # Bernoulli loss 0, 0.2, 0.5, 0.8 on the paper mission, 4 seeds with common random
    # numbers: the mean (over seeds) of the time-averaged formation error never decreases
    from executor.runtime import run
    from executor.sim.outputs import read_trajectory

    m, sched = paper
    means = []
    for q in (0.0, 0.2, 0.5, 0.8):
        errs = []
        for seed in range(4):
            mm = replace(m, comms=Comms(loss=q, delay_s=0.05, timeout_s=5.0), duration_s=60.0)
            out = tmp_path / f"q{q}_{seed}"
            run(mm, sched, out_dir=out, seed=seed, plots=False)
            tr = read_trajectory(out / "trajectory.csv")
            fe = tr["formation_error"][tr["kind"] == "vehicle"]
            errs.append(float(np.nanmean(fe)))
        means.append(float(np.mean(errs)))
    assert all(b >= a - 1e-9 for a, b in zip(means, means[1:])), means
    assert means[-1] > 1.5 * means[0], means


def test_same_seed_same_bytes_with_every_model_on(paper, tmp_path):
    from executor.runtime import run
    from formats.environment import Current, CurrentField, Environment, Wind

    m, sched = paper
    env = Environment(current=Current(velocity=(0.1, -0.05),
                                      field=CurrentField(kind="vortex", center=(60.0, 60.0),
                                                         peak_mps=0.2, core_m=10.0),
                                      sigma_mps=0.03, tau_s=10.0),
                      wind=Wind(force_n=(0.5, 0.0), gust_sigma_n=0.5, gust_tau_s=3.0))
    comms = Comms(delay_s=0.1, jitter_kind="normal", jitter_s=0.03, loss=0.1,
                  burst=Burst(0.05, 0.3, 0.9), range_exponent=2.0, timeout_s=3.0)
    vs = tuple(replace(v, water_drag_per_s=0.1) for v in m.vehicles)
    mm = replace(m, environment=env, comms=comms, vehicles=vs, duration_s=40.0)
    h = [_hashes(_out) for _out in (tmp_path / "a", tmp_path / "b")
         if run(mm, sched, out_dir=_out, plots=False) is not None]
    assert h[0] == h[1]
    h3 = tmp_path / "c"
    run(mm, sched, out_dir=h3, seed=1, plots=False)
    assert _hashes(h3) != h[0]


# ---------------------------------------------------------------------- input errors

COMMS_ERRORS = [
    ({"loss": 1.5}, "comms.loss: must be <= 1, got 1.5"),
    ({"delay_s": -0.1}, "comms.delay_s: must be >= 0, got -0.1"),
    ({"rate_hz": 0}, "comms.rate_hz: must be > 0, got 0"),
    ({"jitter": {"kind": "cauchy", "s": 1}},
     "comms.jitter.kind: must be one of uniform, normal, got 'cauchy'"),
    ({"jitter": {"kind": "uniform"}}, "comms.jitter.width_s: missing required key"),
    ({"burst": {"p_good_bad": 0.1, "p_bad_good": -0.2, "loss_bad": 0.5}},
     "comms.burst.p_bad_good: must be >= 0, got -0.2"),
    ({"burst": {"p_good_bad": 0.1, "loss_bad": 0.5}},
     "comms.burst.p_bad_good: missing required key"),
    ({"links": {"1-3": {"loss": 1.0}}},
     "comms.links.1-3: expected a link like \"1<->3\" as key, got '1-3'"),
    ({"links": {"1<->9": {"loss": 1.0}}}, "comms.links.1<->9: vehicle 9 is not in vehicles"),
    ({"timeout_s": 0}, "comms.timeout_s: must be > 0, got 0"),
    ({"reorder": "no"}, "comms.reorder: expected true or false, got 'no'"),
    ({"range_loss": {"exponent": -1}}, "comms.range_loss.exponent: must be > 0, got -1"),
    ({"horizon_s": float("nan")}, "comms.horizon_s: must be finite, got nan"),
]


@pytest.mark.parametrize("comms, message", COMMS_ERRORS)
def test_comms_errors_name_the_file_and_key(tmp_path, comms, message):
    import yaml

    from formats.errors import InputError
    from formats.mission import load_mission

    doc = yaml.safe_load((ROOT / "missions" / "paper.yaml").read_text())
    doc["map"] = str(ROOT / "maps" / "paper.yaml")
    doc["comms"] = comms
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError) as exc:
        load_mission(p)
    assert str(exc.value) == f"{p}: {message}"
    assert exc.value.exit_code == 2


def test_a_link_down_stays_down_when_it_is_heard_again():
    # the link 1-2 is silent for 1 s (timeout 0.5 s), then carries messages again: it is
    # reported once, stays down, and the fault schedule raises its link_down only once
    from executor.level2.faults import FaultSchedule
    from formats.mission import FaultSpec

    ch = Channel(Comms(timeout_s=0.5, links=((1, 2, 1.0),)), np.full(3, 60.0), DT, 0, (1, 2, 3))
    reports = []
    for k in range(240):
        if k == 60:
            ch.loss[:] = 0.0                          # heard again from t = 1 s
        A = _states(3, k, np.array([2.0, 0.0]))
        n = ch.step(k, A, A)
        reports += [(k, int(i), int(j)) for i, j, _ in ch.out[:n].tolist()]
    assert sorted((i, j) for _, i, j in reports) == [(0, 1), (1, 0)]
    assert all(k == 31 for k, _, _ in reports)
    assert ch.down[0, 1] and ch.down[1, 0]
    assert ch.latest[0, 1] == 239                     # the estimates resume, the link does not

    class _M:
        ids = (1, 2, 3)
        faults = (FaultSpec(t=100.0, kind="breakdown", vehicle=3),)

    fs = FaultSchedule(_M())
    fs.step(0.0)
    fs.link_silent(1, 2, 0.52)
    fs.link_silent(2, 1, 0.52)
    st = fs.step(0.6)
    assert st.new_down_links == frozenset({(1, 2), (2, 1)})
    assert [e["kind"] for e in st.events] == ["link_down"]
    fs.link_silent(1, 2, 3.0)
    assert fs.step(0.7).events == [] and fs.step(0.7).new_down_links == frozenset()
