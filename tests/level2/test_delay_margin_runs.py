"""The delay margin of `formca check` (executor/control/robustness.py), held to runs: a
formation flying with its neighbours' states d* control steps old settles, one step more
and it does not.

Small-signal runs of the production runtime (the radio of executor/level2/channel.py, the
compiled control step) on the numpy double integrator: a slow reference point (0.02 m/s,
so the start ramp leaves only micrometre transients) and 1e-9 m of sensor noise, which
excites every mode. Nothing saturates; at d* the commands stay below 1e-2 m/s^2. The
measure is the largest command |u| in the windows [25, 30] s and [35, 40] s: it shrinks
(ratio < 0.95) at d* and grows (ratio > 1.05) at d* + 1, the linear loop's spectral radius
being below and above 1 there.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
DT = 1.0 / 60.0


def _mission(name: str, controller: str):
    from formats.maps import Map
    from formats.mission import load_mission

    m = load_mission(ROOT / "missions" / f"{name}.yaml")
    mp = Map("open", (-20.0, -60.0, 600.0, 60.0), (0.0, 0.0), (500.0, 0.0))
    return replace(m, map=mp, controller=controller, uos=(), faults=(), duration_s=40.0,
                   sensor_noise_m=1e-9, reference_speed=0.02,
                   vehicles=tuple(replace(v, start=None) for v in m.vehicles))


def _windows(m, delay: int, every: int, tmp_path: Path) -> tuple[float, float, float]:
    """max |u| over [25, 30] s and [35, 40] s, and the saturated fraction."""
    from executor.runtime import run
    from executor.sim.simulator import DoubleIntegrator
    from formats.environment import Comms
    from tests.harness import straight_schedule

    comms = Comms(delay_s=delay * DT, rate_hz=60.0 / every) if (delay or every > 1) else None
    mm = replace(m, comms=comms)
    cmds: list[np.ndarray] = []
    s = run(mm, straight_schedule(mm), out_dir=tmp_path / f"d{delay}e{every}", plots=False,
            level2="off", command_log=cmds,
            simulator=lambda obstacles, physics_hz: DoubleIntegrator((), physics_hz=physics_hz))
    u = np.abs(np.array(cmds)).max(axis=(1, 2))
    t = np.arange(len(u)) * DT
    return (float(u[(t >= 25) & (t < 30)].max()), float(u[(t >= 35) & (t < 40)].max()),
            float(s.details["saturated_fraction"]))


@pytest.mark.scenario
@pytest.mark.parametrize("name, controller, every, expect", [
    ("paper", "paper", 1, 0),             # the paper triangle: one step of delay is too much
    ("corner5", "paper", 1, 0),           # a 5-vehicle formation
    ("paper", "synthesized", 1, 7),
    ("paper", "synthesized", 2, 7),       # broadcast at 30 Hz, half the control rate
])
def test_settles_at_the_margin_and_not_one_step_beyond(name, controller, every, expect,
                                                       tmp_path):
    from executor.control.controller import gains_for
    from executor.control.robustness import delay_margin_steps
    from executor.control.stability import mission_coupling

    m = _mission(name, controller)
    d = delay_margin_steps(mission_coupling(m), gains_for(m), DT, every=every, horizon_s=1.0)
    assert d == expect
    a0, b0, sat0 = _windows(m, d, every, tmp_path)
    a1, b1, sat1 = _windows(m, d + 1, every, tmp_path)
    assert sat0 == 0.0 and sat1 == 0.0
    assert max(a0, b0) < 1e-2
    assert b0 / a0 < 0.95, (a0, b0)
    assert b1 / a1 > 1.05, (a1, b1)
