"""Replays the SafetyFilter calls of one `rangeguard bench` sequence (S1, S2, S3), as the bench's
end-to-end replay does (each call from Python, through fresh filters), for instruction counts
under callgrind (docs/bench.md). Building the sequence runs filters too, so the count of the
replay alone is the difference of two runs, one without the replay:

    valgrind --tool=callgrind --toggle-collect='rangeguard::SafetyFilter::filter*' \\
        python benchmarks/profile_replay.py S3 100 --repeat 0 --decomposition qr
    valgrind --tool=callgrind --toggle-collect='rangeguard::SafetyFilter::filter*' \\
        python benchmarks/profile_replay.py S3 100 --repeat 5 --decomposition qr

(instructions per replayed call = difference of the two "Collected" counts / the calls printed;
add --cache-sim=yes for the L1 misses per call the same way).
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    from rangeguard.experiments import bench

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sequence", choices=[s for s in bench.SEQUENCE_NAMES if s != "stress"])
    ap.add_argument("steps", type=int, help="steps per trajectory (>= 1)")
    ap.add_argument("--repeat", type=int, default=1, help="passes over the replay (>= 0; 0 = build the sequence only)")
    ap.add_argument("--decomposition", choices=("qr", "svd"), default="qr",
                    help="RankSettings.decomposition of the replaying filters (default: qr, the library's default)")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"steps must be >= 1 (got {args.steps})")
    if args.repeat < 0:
        ap.error(f"--repeat must be >= 0 (got {args.repeat})")
    seq = bench.scenario_sequence(args.sequence, steps=args.steps)
    make = seq.make_filter_svd if args.decomposition == "svd" else seq.make_filter
    if make is None:
        ap.error(f"{args.sequence} offers no {args.decomposition} filter")
    filters = {fi: make(fi) for fi in sorted({r[0] for r in seq.replay})}
    calls = failures = 0
    for _ in range(args.repeat):
        for fi, J, x, u_nom in seq.replay:
            out = filters[fi].filter(J, x, u_nom)
            calls += 1
            failures += 0 if out.ok else 1
    print(f"{args.sequence}: {calls} replayed calls ({len(seq.replay)} per pass, {args.decomposition}), {failures} not ok")
    return 0 if failures == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
