"""Largest difference between two `profile_filter --results` files of the same M x N case, for
before/after checks that are not bitwise (e.g. `--qr` against the default SVD):

    build/prof/benchmarks/profile_filter smooth 2000 9 7 --results build/svd.bin
    build/prof/benchmarks/profile_filter smooth 2000 9 7 --qr --results build/qr.bin
    python benchmarks/compare_results.py build/svd.bin build/qr.bin 9 7

Each call's record is its status, u (M), q̇ (N) and u_exec (M), as doubles. Prints the number of
calls, whether every status agrees, and max |a − b| over u, q̇, u_exec of the calls whose outputs
are finite in the first file (failed calls report NaN). Exit status 1 when a status differs.
"""

from __future__ import annotations

import argparse
import sys
from typing import List, Optional

import numpy as np


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("first")
    ap.add_argument("second")
    ap.add_argument("m", type=int, help="task dimension M of the case")
    ap.add_argument("n", type=int, help="joint dimension N of the case")
    args = ap.parse_args(argv)
    if args.m < 1 or args.n < 1:
        ap.error(f"M and N must be >= 1 (got {args.m}, {args.n})")
    width = 1 + 2 * args.m + args.n
    files = []
    for path in (args.first, args.second):
        raw = np.fromfile(path)
        if raw.size % width:
            ap.error(f"{path}: {raw.size} doubles is not a whole number of {width}-double records "
                     f"(status, u, qdot, u_exec for M = {args.m}, N = {args.n})")
        files.append(raw.reshape(-1, width))
    a, b = files
    if len(a) != len(b):
        ap.error(f"{len(a)} calls in {args.first}, {len(b)} in {args.second}")
    same_status = bool((a[:, 0] == b[:, 0]).all())
    ok = np.isfinite(a[:, 1:]).all(axis=1)
    diff = float(np.max(np.abs(a[ok, 1:] - b[ok, 1:]))) if ok.any() else 0.0
    print(f"{len(a)} calls, statuses {'equal' if same_status else 'DIFFER'}, "
          f"max |difference| in u, qdot, u_exec: {diff:.3g}")
    return 0 if same_status else 1


if __name__ == "__main__":
    sys.exit(main())
