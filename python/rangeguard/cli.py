"""Command line of rangeguard: ``rangeguard <command> [options]``; ``--help`` on each command."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence


def _floats(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of numbers, got {text!r}") from exc
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def _vec(v) -> str:
    return "(" + ", ".join(f"{c:+.4f}" for c in v) + ")"


def cmd_example1(args: argparse.Namespace) -> int:
    from rangeguard.experiments.examples import example1_result

    res = example1_result()
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    b, p = res["baseline"], res["proposed"]
    print("Example 1: 1-DoF rotator at θ = π/4, J = (−1, 1)ᵀ, ∂h/∂x = (1, 0), α(h) = 0.1, u_nom = (0, 1)")
    print(f"  baseline (mode none):        û = {_vec(b['u_hat'])}   q̇ = J†û = {b['qdot'][0]:+.4f}"
          f"   u_exec = {_vec(b['u_exec'])}")
    print(f"    CBF ḣ + α ≥ 0 with û: {b['cbf_margin_optimized']:+.4f}   with u_exec: {b['cbf_margin_executed']:+.4f}"
          f"  -> {'satisfied' if b['barrier_satisfied_executed'] else 'VIOLATED after execution'}")
    print(f"  proposed (mode range_space): u* = {_vec(p['u'])}   u_exec = {_vec(p['u_exec'])}")
    print(f"    CBF ḣ + α ≥ 0 with u_exec: {p['cbf_margin_executed']:+.4f}"
          f"  -> {'satisfied' if p['barrier_satisfied_executed'] else 'VIOLATED'}")
    return 0


def cmd_example2(args: argparse.Namespace) -> int:
    from rangeguard.experiments.examples import example2_runs, save_example2_figure

    res = example2_runs(kappas=args.kappa, dt=args.dt, radius=args.radius, delta=args.delta, steps=args.steps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    png = out / "example2.png"
    save_example2_figure(res, png)
    (out / "example2.json").write_text(json.dumps(res, indent=1))
    if args.json:
        summary = {k: v for k, v in res.items() if k != "runs"}
        summary["runs"] = [{k: r[k] for k in ("kappa", "min_h", "safe", "kappa_above_bound")} for r in res["runs"]]
        summary["figure"] = str(png)
        print(json.dumps(summary, indent=2))
        return 0
    print(f"Example 2: sample-and-hold, Δt = {res['dt']:g} s (bound 1/Δt = {res['bound']:g}), r = {res['radius']:g},"
          f" δ = {res['delta']:g}, u_nom = {tuple(res['u_nom'])}, {res['steps']} steps")
    print(f"  {'kappa':>7}  {'min h':>12}  h stayed >= 0")
    for r in res["runs"]:
        note = "  (kappa > 1/dt)" if r["kappa_above_bound"] else ""
        print(f"  {r['kappa']:7g}  {r['min_h']:+12.4e}  {'yes' if r['safe'] else 'NO'}{note}")
    print(f"  figure: {png}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    import rangeguard

    parser = argparse.ArgumentParser(prog="rangeguard", description=__doc__)
    parser.add_argument("--version", action="version", version=f"rangeguard {rangeguard.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p1 = sub.add_parser("example1", help="paper Example 1: pseudoinverse execution breaks the barrier")
    p1.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p1.set_defaults(func=cmd_example1)

    p2 = sub.add_parser("example2", help="paper Example 2 / Fig. 3: CBF gain vs sample time")
    p2.add_argument("--kappa", type=_floats, default=[1.0, 15.0, 25.0, 40.0],
                    help="comma-separated CBF gains (default 1,15,25,40)")
    p2.add_argument("--dt", type=float, default=0.05, help="sample time in s (default 0.05)")
    p2.add_argument("--radius", type=float, default=0.20, help="obstacle radius r (default 0.20)")
    p2.add_argument("--delta", type=float, default=0.02, help="initial distance to the boundary δ (default 0.02)")
    p2.add_argument("--steps", type=int, default=60, help="number of samples (default 60 = 3 s)")
    p2.add_argument("--out", default="results", help="output folder for example2.png/json (default results/)")
    p2.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p2.set_defaults(func=cmd_example2)

    from rangeguard.experiments import reproduce

    p3 = sub.add_parser("reproduce", help="the main job: Examples 1-2, Table II, the solver benchmark and the "
                                          "Panda scenarios S1-S3 (Table III)")
    reproduce.add_reproduce_arguments(p3)
    p3.set_defaults(func=reproduce.run_reproduce)

    from rangeguard.experiments import bench, stress

    p4 = sub.add_parser("table2", help="paper Table II: task- vs joint-space QPs along a near-singular Panda path",
                        description=stress.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    stress.add_table2_arguments(p4)
    p4.set_defaults(func=stress.run_table2)

    p5 = sub.add_parser("bench", help="the built-in solver against OSQP, ProxQP, quadprog and DAQP on the filter's QPs",
                        description=bench.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    bench.add_bench_arguments(p5)
    p5.set_defaults(func=bench.run_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"rangeguard {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
