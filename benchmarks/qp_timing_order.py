"""The built-in QP against DAQP on the bench's sequences, timed in three orders.

A ratio of two medians taken at different times moves with the machine's speed. This script repeats
the comparison in three orders, ROUNDS times each, and prints every round's DAQP / built-in ratio of
the median setup+solve times (each solver's own timer, as in `rangeguard bench`):

* ``passes``: one pass over the sequence per solver (all built-in solves, then all DAQP solves),
  as `rangeguard bench` timed them before 17 Dec 2026;
* ``blocks``: `rangeguard bench`'s order since then (`bench.time_solvers`): the solvers take turns
  on blocks of 64 QPs, the order swapped every block. Each solver still runs many QPs in a row, but
  both sample the same minutes;
* ``interleaved``: every QP is solved by both solvers, one right after the other, the order swapped
  every QP. Both see the same machine state, and each runs right after the other one.

    python benchmarks/qp_timing_order.py --rounds 5
    python benchmarks/qp_timing_order.py --rounds 1 --steps 20 --sequences S1
"""

from __future__ import annotations

import argparse
import statistics
import sys
from typing import Callable, Dict, List, Sequence

import numpy as np

SOLVERS = ["builtin", "daqp"]


def _setup_solve_us(name: str, P) -> float:
    from rangeguard.experiments import bench

    r = bench._solve(name, P)
    return r.time_us + float(r.extra.get("setup_time_us", 0.0))


def passes(seq, solvers: Sequence[str]) -> Dict[str, float]:
    t = {s: np.array([_setup_solve_us(s, P) for P in seq.problems]) for s in solvers}
    return {s: float(np.median(v)) for s, v in t.items()}


def blocks(seq, solvers: Sequence[str]) -> Dict[str, float]:
    from rangeguard.experiments import bench

    out = bench.time_solvers(seq, solvers)
    return {s: float(np.median(out[s]["setup_solve_us"])) for s in solvers}


def interleaved(seq, solvers: Sequence[str]) -> Dict[str, float]:
    t = {s: np.zeros(len(seq.problems)) for s in solvers}
    for i, P in enumerate(seq.problems):
        for s in (solvers if i % 2 == 0 else solvers[::-1]):
            t[s][i] = _setup_solve_us(s, P)
    return {s: float(np.median(v)) for s, v in t.items()}


ORDERS: Dict[str, Callable[..., Dict[str, float]]] = {
    "passes": passes, "blocks": blocks, "interleaved": interleaved}


def main(argv: List[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="rounds of all three orders (default 5)")
    ap.add_argument("--steps", type=int, default=None,
                    help="steps per trajectory (default: the bench's); fewer for a quick look")
    ap.add_argument("--sequences", default="S1,S2,S3", help="comma-separated, from S1, S2, S3 (default all)")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1 (got {args.rounds})")
    if args.steps is not None and args.steps < 1:
        ap.error(f"--steps must be >= 1 (got {args.steps})")
    names = [s.strip() for s in args.sequences.split(",") if s.strip()]
    bad = [s for s in names if s not in ("S1", "S2", "S3")]
    if bad or not names:
        ap.error(f"--sequences: unknown {', '.join(bad) or '(none given)'}; allowed: S1, S2, S3")

    from rangeguard.experiments import bench

    seqs = {s: bench.scenario_sequence(s, steps=args.steps) for s in names}
    ratios: Dict[str, Dict[str, List[float]]] = {o: {s: [] for s in names} for o in ORDERS}
    for r in range(args.rounds):
        for order, fn in ORDERS.items():
            cells = []
            for s in names:
                m = fn(seqs[s], SOLVERS)
                ratio = m["daqp"] / m["builtin"]
                ratios[order][s].append(ratio)
                cells.append(f"{s} {ratio:.2f} ({m['builtin']:.2f} / {m['daqp']:.2f} us)")
            print(f"round {r + 1} {order:<11s} " + "  ".join(cells), flush=True)
    print(f"DAQP / built-in, median setup+solve, over {args.rounds} round(s): median [min, max]")
    for order in ORDERS:
        cells = [f"{s} {statistics.median(v):.2f} [{min(v):.2f}, {max(v):.2f}]" for s, v in ratios[order].items()]
        print(f"{order:<11s} " + "  ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
