"""What passing named data to a compiled kernel costs: numba's dispatch of one call from
Python with the same 24 run constants (the predictive prelude's: flags, scalars and per-vehicle
arrays, N = 8) passed as positional arguments (the baseline), one tuple, one NamedTuple, a
structref, or a per-vehicle record array plus a one-row record of scalars; and 72 leaves as
nested tuples against nested NamedTuples. Median of 5 rounds of 100,000 calls, printed as
microseconds and as a ratio to the positional baseline of the same run.

Run: ``.venv/bin/python bench/kernel_dispatch_bench.py`` (about 30 s; compiles its own
throw-away kernels, no cache).
"""

from __future__ import annotations

# isort: off
import formca  # noqa: F401  (before numpy: it pins numpy's SIMD kernels)
# isort: on
import statistics
import time
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.experimental import structref

N = 8
CALLS = 100_000
ROUNDS = 5


class Constants(NamedTuple):
    """24 run constants of mixed kinds, as the predictive prelude takes them."""

    paper: bool
    dodging: float
    kind: int
    bounds: np.ndarray
    E: np.ndarray
    danger: np.ndarray
    gap: np.ndarray
    amax: np.ndarray
    margin: float
    squeeze_speed: float
    alert: np.ndarray
    coop: float
    cap: np.ndarray
    horizon: float
    gap_factor: float
    eps: float
    evasion: bool
    moving: float
    stopped: float
    evade_h: float
    evade_margin: float
    evade_hold: float
    trigger: float
    brute: int


class Nested(NamedTuple):
    """Three constant sets (72 leaves)."""

    a: Constants
    b: Constants
    c: Constants


@structref.register
class ConstantsType(types.StructRef):
    """numba type of :class:`ConstantsRef`."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class ConstantsRef(structref.StructRefProxy):
    """The constants as a structref."""


structref.define_proxy(ConstantsRef, ConstantsType, list(Constants._fields))

VEHICLE = np.dtype([("danger", "f8"), ("gap", "f8"), ("amax", "f8"), ("alert", "f8"), ("cap", "f8")])
SCALARS = np.dtype([("paper", "?"), ("dodging", "f8"), ("kind", "i8"), ("margin", "f8"),
                    ("squeeze_speed", "f8"), ("coop", "f8"), ("horizon", "f8"), ("gap_factor", "f8"),
                    ("eps", "f8"), ("evasion", "?"), ("moving", "f8"), ("stopped", "f8"),
                    ("evade_h", "f8"), ("evade_margin", "f8"), ("evade_hold", "f8"),
                    ("trigger", "f8"), ("brute", "i8")])


@njit
def k_positional(p, paper, dodging, kind, bounds, E, danger, gap, amax, margin, squeeze_speed,
                 alert, coop, cap, horizon, gap_factor, eps, evasion, moving, stopped, evade_h,
                 evade_margin, evade_hold, trigger, brute):
    return p[0, 0] + danger[0] + horizon + brute


@njit
def k_tuple(p, c):
    return p[0, 0] + c[5][0] + c[13] + c[23]


@njit
def k_named(p, c):
    return p[0, 0] + c.danger[0] + c.horizon + c.brute


@njit
def k_struct(p, c):
    return p[0, 0] + c.danger[0] + c.horizon + c.brute


@njit
def k_records(p, v, s):
    return p[0, 0] + v[0].danger + s[0].horizon + s[0].brute


@njit
def k_nested_tuple(p, f):
    return p[0, 0] + f[0][5][0] + f[1][13] + f[2][23]


@njit
def k_nested_named(p, f):
    return p[0, 0] + f.a.danger[0] + f.b.horizon + f.c.brute


def per_call_us(fn, *args) -> float:
    """Median over ROUNDS of the mean time of one call [us]."""
    fn(*args)
    out = []
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        for _ in range(CALLS):
            fn(*args)
        out.append((time.perf_counter() - t0) / CALLS * 1e6)
    return statistics.median(out)


def main() -> int:
    vals = (True, 0.5, 2, np.zeros(4), np.zeros((3, 6)), np.ones(N), np.ones(N), np.ones(N), 0.2,
            1.0, np.ones(N), 1.0, np.ones(N), 3.0, 1.2, 1e-6, True, 0.1, 0.2, 2.0, 0.1, 0.3, 0.5, 6000)
    named = Constants(*vals)
    p = np.zeros((N, 2))
    vrec, srec = np.ones(N, VEHICLE), np.zeros(1, SCALARS)
    rows = [("24 positional arguments (baseline)", per_call_us(k_positional, p, *vals)),
            ("one tuple", per_call_us(k_tuple, p, tuple(vals))),
            ("one NamedTuple", per_call_us(k_named, p, named)),
            ("one structref", per_call_us(k_struct, p, ConstantsRef(*vals))),
            ("record arrays: (N,) per vehicle + one row of scalars",
             per_call_us(k_records, p, vrec, srec)),
            ("3 nested tuples (72 leaves)", per_call_us(k_nested_tuple, p, (tuple(vals),) * 3)),
            ("3 nested NamedTuples (72 leaves)", per_call_us(k_nested_named, p, Nested(named, named, named)))]
    base = rows[0][1]
    print(f"numba dispatch of one call, N = {N}, median of {ROUNDS} x {CALLS} calls\n")
    print("| arguments | us / call | / baseline |\n|---|---:|---:|")
    for label, us in rows:
        print(f"| {label} | {us:.2f} | {us / base:.2f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
