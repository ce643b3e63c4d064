"""Controller cost per control step for 3, 100 and 1000 vehicles, against a numpy floor.

Measures only (prints a table, writes nothing); the floor is one plain matrix multiply of
the same state size, (N dim, nc) @ (nc, nc), measured in the same run. Two regimes: errors
of 0.5 m (outside the governor's linear range of ~4 cm: governor and norm clips act) and of
5 mm (inside it, the common case of a mission: the fused fast path).
"""

from __future__ import annotations

# isort: off
import formca  # noqa: F401  (before numpy: it pins numpy's SIMD kernels)
# isort: on
import argparse
import timeit

import numpy as np

from executor.control.controller import FleetController
from executor.control.coupling import Coupling, formation_error
from executor.control.linear import PAPER_GAINS, controller_state_space, discretize_zoh


def _median_us(fn, number: int, repeat: int = 7) -> float:
    return 1e6 * float(np.median(timeit.repeat(fn, number=number, repeat=repeat))) / number


def bench(n: int, dim: int, rng: np.random.Generator, err_m: float = 0.5) -> dict:
    fc = FleetController(n, dim, 1 / 60, PAPER_GAINS)
    e = rng.normal(0, err_m, (n, dim))
    ed = rng.normal(0, 0.4 * err_m, (n, dim))
    v = rng.normal(0, 1.0 if err_m > 0.05 else 0.5, (n, dim))   # linear regime: no speed clip
    aff = rng.normal(0, 0.1, (n, dim))
    X = rng.normal(0, 1, (n * dim, fc.nc))
    Ac, Bc, _, _ = controller_state_space(PAPER_GAINS)
    AdT = discretize_zoh(Ac, Bc, 1 / 60)[0].T.copy()
    number = max(10, 20000 // max(n, 1))
    step = _median_us(lambda: fc.step(e, ed, v, a_ff=aff), number)
    floor = _median_us(lambda: X @ AdT, number)
    ids = list(range(n))
    c = Coupling.from_topology(ids, [(0, i) for i in range(1, n)], 0)
    p = rng.normal(0, 5, (n, dim))
    slot = rng.normal(0, 3, (n, dim))
    z = np.zeros((n, dim))
    ferr = _median_us(lambda: formation_error(c, p, v, slot, z, np.zeros(dim), np.zeros(dim)),
                      number)
    return {"n": n, "dim": dim, "step_us": step, "floor_us": floor, "ratio": step / floor,
            "formation_error_us": ferr}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="*", default=[3, 100, 1000])
    ap.add_argument("--dim", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"FleetController.step, paper gains, dim {args.dim}, dt 1/60 s (median of 7 repeats)")
    print(f"{'N':>6}  {'errors':>7}  {'step [us]':>10}  {'matmul floor [us]':>17}  {'ratio':>6}  "
          f"{'formation_error [us]':>20}")
    for n in args.sizes:
        for err in (0.5, 0.005):
            r = bench(n, args.dim, rng, err)
            print(f"{r['n']:>6}  {err:>5.3f} m  {r['step_us']:>10.1f}  {r['floor_us']:>17.2f}  "
                  f"{r['ratio']:>6.1f}  {r['formation_error_us']:>20.1f}")


if __name__ == "__main__":
    main()
