"""`controller: synthesized` (executor/control/synthesis.py): hinfsyn + slycot, usable at 60 Hz, cached."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("control")
pytest.importorskip("slycot")

from executor.control.controller import FleetController, gains_for  # noqa: E402
from executor.control.coupling import Coupling  # noqa: E402
from executor.control.linear import PAPER_GAINS, loop_matrix
from executor.control.stability import certify  # noqa: E402

DT = 1 / 60


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    d = tmp_path_factory.mktemp("formca-cache")
    old = os.environ.get("FORMCA_CACHE_DIR")
    os.environ["FORMCA_CACHE_DIR"] = str(d)
    yield d
    if old is None:
        del os.environ["FORMCA_CACHE_DIR"]
    else:
        os.environ["FORMCA_CACHE_DIR"] = old


@pytest.fixture(scope="module")
def synth(cache):
    from executor.control.synthesis import synthesize

    return synthesize(dt=DT)


def test_synthesized_controller_is_usable(synth, cache):
    from executor.control.synthesis import FAST_POLE_DT, sampled_loop_radius

    ev = np.linalg.eigvals(loop_matrix(synth))
    assert synth.name == "synthesized" and synth.nk >= 1
    assert np.all(ev.real < 0)
    # measured with the default weights: slowest pole -1.385 (the paper's: -0.663)
    assert ev.real.max() == pytest.approx(-1.385, abs=0.05)
    assert np.abs(np.linalg.eigvals(synth.Ak)).max() <= FAST_POLE_DT / DT
    assert sampled_loop_radius(synth, DT) < 0.99
    # the optimal central controller is stiff (poles near -1e8..-1e9);
    # we use gamma = 1.1 gamma_opt instead, recorded in the cache file
    files = list(cache.glob("hinf-*.npz"))
    assert len(files) == 1
    with np.load(files[0]) as z:
        assert float(z["raw_fastest"]) > 1e6
        assert float(z["gamma"]) == pytest.approx(1.1 * float(z["gamma_opt"]), rel=1e-9)
        assert synth.gamma == pytest.approx(float(z["gamma"]))


def test_cache_hit_does_not_import_control(synth, cache):
    code = ("import sys, time; t = time.perf_counter(); "
            "from executor.control.synthesis import synthesize; g = synthesize(); "
            "print(int('control' in sys.modules), g.nk, time.perf_counter() - t)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "FORMCA_CACHE_DIR": str(cache)}, check=True)
    imported, nk, secs = out.stdout.split()
    assert imported == "0" and int(nk) == synth.nk
    assert float(secs) < 3.0          # cache load only (hinfsyn itself takes seconds)


def test_synthesized_step_settles(synth):
    # same requirement as the paper controller: 3 m step, 3 m/s^2, < 0.05 m within 10 s
    fc = FleetController(1, 2, DT, gains=synth, max_accel=3.0, max_speed=4.0)
    p, v = np.array([[3.0, 0.0]]), np.zeros((1, 2))
    worst_late, umax = 0.0, 0.0
    for k in range(1, 721):
        u = fc.step(p, v, v)
        umax = max(umax, float(np.linalg.norm(u)))
        p, v = p + v * DT + 0.5 * u * DT * DT, v + u * DT
        if k * DT >= 10.0:
            worst_late = max(worst_late, float(np.linalg.norm(p)))
    assert umax <= 3.0 + 1e-9
    assert worst_late < 0.05


def test_synthesized_certificates(synth):
    # the triangle stays stable; the 5-ring that defeats eq. (7) (+1.70) is stable with
    # the re-synthesised controller (measured -0.066: its gain margin reaches lam ~ 1.9)
    tri = Coupling.from_topology([1, 2, 3], [(1, 2), (2, 1), (2, 3), (3, 2), (1, 3), (3, 1)], 2)
    assert certify(tri, synth).stable
    ring = [(i, i % 5 + 1) for i in range(1, 6)]
    ring += [(b, a) for a, b in ring]
    cert = certify(Coupling.from_topology(range(1, 6), ring, 1), synth)
    assert cert.stable and cert.slowest.real == pytest.approx(-0.066, abs=0.01)


def test_gains_for_and_describe(synth):
    from types import SimpleNamespace

    from executor.control.synthesis import describe

    assert gains_for(SimpleNamespace(controller="paper")) is PAPER_GAINS
    g = gains_for(SimpleNamespace(controller="synthesized"))
    np.testing.assert_allclose(g.Ak, synth.Ak)
    text = describe(g)
    assert "paper eq. (7)" in text and "synthesized" in text
    assert "2.51 at 7.44 rad/s" in text       # paper loop with PI: w -> x norm (measured)
    assert "2.82*" in text                    # IAS + (7) w -> x norm


def test_paper_path_never_imports_control():
    code = ("import sys; import numpy as np; "
            "from executor.control.controller import FleetController, gains_for; "
            "from executor.control.stability import certify; import formca.commands.check; "
            "from types import SimpleNamespace as S; g = gains_for(S(controller='paper')); "
            "f = FleetController(3); f.step(np.ones((3, 2)), np.zeros((3, 2)), np.zeros((3, 2))); "
            "print(int('control' in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "0"
