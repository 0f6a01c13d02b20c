"""Writes COUNT random QPs of every kind the solver meets, in the dump format of
benchmarks/qp_dump.hpp, for bitwise before/after comparisons of the built-in solver:

    python benchmarks/random_qps.py 1 20000 build/random_qps.bin
    build/tests/benchmarks/profile_qp build/random_qps.bin 1 --results build/before.bin   # one build
    build/tests/benchmarks/profile_qp build/random_qps.bin 1 --results build/after.bin    # the other
    cmp build/before.bin build/after.bin

The mix: n = 1..9, up to 2 equality rows and 11 rows of C; H = I (55%), random positive definite,
singular, or a scaled identity; zero rows, nearly parallel rows, rows scaled by 1e150 and 1e-150;
one-sided, two-sided, free and l = u rows; and now and then a NaN or infinite entry. With seed 1 and
20 000 QPs the built-in solver returns Solved 12 538 times, InvalidInput 3 110, Infeasible 2 825,
NotPositiveDefinite 1 526 and NumericalError once.
"""

from __future__ import annotations

import argparse
import os
import sys
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dump_qps import write_dump  # noqa: E402


def random_qp(rng: np.random.Generator) -> SimpleNamespace:
    n = int(rng.integers(1, 10))
    neq = int(rng.choice([0, 0, 0, 1, 2]))
    nin = int(rng.integers(0, 12))
    kind = rng.random()
    if kind < 0.55:
        H = np.eye(n)
    elif kind < 0.85:
        M = rng.standard_normal((n, n))
        H = M @ M.T + 0.1 * np.eye(n)
    elif kind < 0.95:
        M = rng.standard_normal((n, max(1, n - 1)))
        H = M @ M.T  # singular for n >= 2
    else:
        H = np.eye(n) * 10.0 ** rng.uniform(-3, 3)
    g = rng.standard_normal(n) * 10.0 ** rng.uniform(-1, 2)
    A = rng.standard_normal((neq, n))
    b = rng.standard_normal(neq) * 0.3
    C = rng.standard_normal((nin, n)) * (10.0 ** rng.uniform(-2, 2, (nin, 1)))
    for j in range(nin):
        r = rng.random()
        if r < 0.05:
            C[j] = 0.0
        elif r < 0.15 and j > 0:  # nearly parallel to the previous row
            C[j] = C[j - 1] * (1 + 1e-9 * rng.standard_normal()) + 1e-12 * rng.standard_normal(n)
        elif r < 0.17:
            C[j] *= 1e150
        elif r < 0.19:
            C[j] *= 1e-150
    lo = -np.abs(rng.standard_normal(nin)) * 0.5
    hi = np.abs(rng.standard_normal(nin)) * 0.5
    for j in range(nin):
        r = rng.random()
        if r < 0.1:
            lo[j] = -np.inf
        elif r < 0.2:
            hi[j] = np.inf
        elif r < 0.25:
            lo[j] = hi[j] = rng.standard_normal() * 0.2
        elif r < 0.28:
            lo[j], hi[j] = -np.inf, np.inf
        elif r < 0.31:
            lo[j] = abs(lo[j]) + 0.1  # 0 infeasible for this row, often with the others
    if nin and rng.random() < 0.03:
        C[rng.integers(nin), rng.integers(n)] = rng.choice([np.nan, np.inf])
    if rng.random() < 0.02:
        g[rng.integers(n)] = np.nan
    if nin and rng.random() < 0.02:
        lo[rng.integers(nin)] = np.nan
    return SimpleNamespace(H=H, g=g, A_eq=A, b_eq=b, C=C, l=lo, u=hi, num_variables=n, num_equalities=neq,
                           num_inequalities=nin)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seed", type=int)
    ap.add_argument("count", type=int, help="number of QPs (>= 1)")
    ap.add_argument("out", help="output file")
    args = ap.parse_args(argv)
    if args.count < 1:
        ap.error(f"count must be >= 1 (got {args.count})")
    rng = np.random.default_rng(args.seed)
    print(f"{write_dump([random_qp(rng) for _ in range(args.count)], args.out)} QPs written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
