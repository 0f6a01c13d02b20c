"""Writes the QPs of one `rangeguard bench` sequence (S1, S2, S3 or stress) in the dump format of
benchmarks/qp_dump.hpp, for benchmarks/profile_qp (instruction counts, docs/bench.md).

    python benchmarks/dump_qps.py S3 300 build/qp_S3.bin    # 300 steps per trajectory

For `stress` STEPS is checked but not used: that sequence is the fixed 2400-sample Table II
trajectory (docs/table2.md).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def write_dump(problems, path: str) -> int:
    """Writes problems (QpProblem objects) to path; returns how many."""
    with open(path, "wb") as f:
        np.array([len(problems)], np.int64).tofile(f)
        for P in problems:
            np.array([P.num_variables, P.num_equalities, P.num_inequalities], np.int64).tofile(f)
            for a in (P.H, P.g, P.A_eq, P.b_eq, P.C, P.l, P.u):
                np.asfortranarray(np.asarray(a, float)).ravel(order="F").tofile(f)
    return len(problems)


def main(argv=None) -> int:
    from rangeguard.experiments import bench

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequence", choices=list(bench.SEQUENCE_NAMES))
    ap.add_argument("steps", type=int, help="steps per trajectory (>= 1; not used for stress, a fixed 2400-sample trajectory)")
    ap.add_argument("out", help="output file")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"steps must be >= 1 (got {args.steps})")
    seq = bench.stress_sequence() if args.sequence == "stress" else bench.scenario_sequence(args.sequence, steps=args.steps)
    print(f"{write_dump(seq.problems, args.out)} QPs ({seq.size}) written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
