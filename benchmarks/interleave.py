"""Interleaved wall-clock comparison of two (or more) installed rangeguard builds.

On a noisy machine one run of a benchmark says little; alternating the builds in the same minutes and
taking medians over the rounds does. Each round runs, in every given Python interpreter (each with its
own rangeguard installed, e.g. two virtual environments), the 9 x 7 range_space filter call on smooth
and random J (rangeguard._timing.time_filter_calls, 20 000 calls, wall + sphere + |qdot| <= 0.5) and the
quick controller-step benchmark, and prints the medians in microseconds.

    python benchmarks/interleave.py --rounds 4 /path/to/venv-a/bin/python /path/to/venv-b/bin/python
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys

PROBE = r"""
import numpy as np
from rangeguard import _timing
from rangeguard.experiments.bench import controller_step_timings
out = []
for smooth in (True, False):
    t = _timing.time_filter_calls(9, 7, "range_space", smooth, 20000)
    out.append(float(np.median(np.asarray(t["call_us"]))))
out.append(controller_step_timings(quick=True)["cpp_step_us"]["median"])
print(" ".join(repr(v) for v in out))
"""
COLUMNS = ["9x7 smooth", "9x7 random", "controller step"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pythons", nargs="+", help="Python interpreters, each with a rangeguard installed")
    ap.add_argument("--rounds", type=int, default=4)
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1 (got {args.rounds})")
    results = {p: [] for p in args.pythons}
    for r in range(args.rounds):
        for p in args.pythons:
            try:
                run = subprocess.run([p, "-c", PROBE], capture_output=True, text=True)
            except OSError as e:
                ap.error(f"cannot run {p}: {e}")
            if run.returncode != 0:
                last = (run.stderr.strip().splitlines() or ["(no output)"])[-1]
                ap.error(f"{p} could not run the probe (does it have rangeguard installed?): {last}")
            results[p].append([float(v) for v in run.stdout.split()])
            print(f"round {r + 1}  {p}: " + "  ".join(f"{c} {v:.2f} us" for c, v in zip(COLUMNS, results[p][-1])),
                  flush=True)
    print("medians over the rounds (us):")
    for p, rows in results.items():
        print(f"  {p}: " + "  ".join(f"{c} {statistics.median(row[i] for row in rows):.2f}"
                                     for i, c in enumerate(COLUMNS)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
