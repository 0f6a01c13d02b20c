"""Command line of rangeguard: ``rangeguard <command> [options]``; ``--help`` on each command.

Exit codes: 0 success; 1 the command ran but something failed (e.g. filter steps that did not
succeed; the results say which), or an internal error; 2 bad input (arguments, scenario files,
missing files, an output folder that cannot be written); 130 interrupted (Ctrl-C). Errors are one
line on stderr, ``rangeguard <command>: error: ...``; set RANGEGUARD_TRACEBACK=1 to see the Python
traceback of an unexpected error as well.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Sequence

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (no usage block) and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _floats(text: str) -> list[float]:
    """Comma-separated finite numbers > 0 (CBF gains)."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of numbers, got {text!r}") from exc
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    bad = [v for v in values if not (math.isfinite(v) and v > 0)]
    if bad:
        raise argparse.ArgumentTypeError(f"expected finite numbers > 0, got {text!r}")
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
        summary["runs"] = [{k: r[k] for k in ("kappa", "min_h", "safe", "kappa_above_bound", "failed_steps")}
                           for r in res["runs"]]
        summary["figure"] = str(png)
        print(json.dumps(summary, indent=2))
        return _example2_exit(res)
    print(f"Example 2: sample-and-hold, Δt = {res['dt']:g} s (bound 1/Δt = {res['bound']:g}), r = {res['radius']:g},"
          f" δ = {res['delta']:g}, u_nom = {tuple(res['u_nom'])}, {res['steps']} steps")
    print(f"  {'kappa':>7}  {'min h':>12}  h stayed >= 0")
    for r in res["runs"]:
        note = "  (kappa > 1/dt)" if r["kappa_above_bound"] else ""
        if r["failed_steps"]:
            note += f"  ({r['failed_steps']} of {res['steps']} filter steps FAILED: {', '.join(r['statuses'])})"
        print(f"  {r['kappa']:7g}  {r['min_h']:+12.4e}  {'yes' if r['safe'] else 'NO'}{note}")
    print(f"  figure: {png}")
    return _example2_exit(res)


def _example2_exit(res: dict) -> int:
    failed = sum(r["failed_steps"] for r in res["runs"])
    if failed:
        print(f"rangeguard example2: error: {failed} filter steps failed; those runs are not safe", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    import rangeguard

    parser = _Parser(prog="rangeguard", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"rangeguard {rangeguard.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p1 = sub.add_parser("example1", help="paper Example 1: pseudoinverse execution breaks the barrier")
    p1.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p1.set_defaults(func=cmd_example1)

    from rangeguard.experiments.cliutil import finite_float, positive_int

    p2 = sub.add_parser("example2", help="paper Example 2 / Fig. 3: CBF gain vs sample time")
    p2.add_argument("--kappa", type=_floats, default=[1.0, 15.0, 25.0, 40.0],
                    help="comma-separated CBF gains (default 1,15,25,40)")
    p2.add_argument("--dt", type=finite_float(0.0, strict=True), default=0.05, help="sample time in s (default 0.05)")
    p2.add_argument("--radius", type=finite_float(0.0, strict=True), default=0.20,
                    help="obstacle radius r (default 0.20)")
    p2.add_argument("--delta", type=finite_float(), default=0.02,
                    help="initial distance to the boundary δ (default 0.02; negative starts inside the obstacle)")
    p2.add_argument("--steps", type=positive_int, default=60, help="number of samples (default 60 = 3 s)")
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

    from rangeguard.experiments import campaign

    p7 = sub.add_parser("campaign", help="N random closed-loop scenarios (Panda, KUKA iiwa), baseline against proposed, "
                                         "local cores or a Ray cluster; violation statistics and worst cases")
    campaign.add_campaign_arguments(p7)
    p7.set_defaults(func=campaign.run_campaign)

    from rangeguard.replay import view

    p6 = sub.add_parser("view", help="3-D replay of saved runs (baseline beside proposed) as one offline HTML file")
    view.add_view_arguments(p6)
    p6.set_defaults(func=view.run_view)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the exit code (see the module docstring). Never shows a traceback
    for bad input; KeyboardInterrupt gives a one-line message and 130."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("rangeguard: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    name = f"rangeguard {args.command}"
    created: list = []
    rc = EXIT_FAILED
    try:
        rc = _run(args, created)
        return rc
    finally:
        if rc != EXIT_OK and created:  # a command that stopped early leaves no empty folders behind
            from rangeguard.experiments.cliutil import remove_if_empty

            remove_if_empty(created)


def _one_line_warnings(name: str):
    """warnings.showwarning that prints 'rangeguard <command>: warning: <message>', one line each (a
    configuration warning such as a scenario's "unlimited" joint velocities; Python's filters still
    decide which are shown: once per message by default)."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{name}: warning: {_one_line(message)}", file=file or sys.stderr)

    return show


def _run(args: argparse.Namespace, created: list) -> int:
    name = f"rangeguard {args.command}"
    import warnings

    warnings.showwarning = _one_line_warnings(name)
    try:
        if getattr(args, "out", None) is not None:
            from rangeguard.experiments.cliutil import prepare_output_dir

            prepare_output_dir(args.out, created)  # before any work: an unwritable folder is reported at once
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        detail = str(exc).strip()
        print(f"{name}: {detail or 'interrupted'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ValueError, OSError) as exc:  # bad input: arguments, scenario files, paths, output folders
        _maybe_traceback()
        print(f"{name}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - a bug: still one line, the traceback on request
        _maybe_traceback()
        print(f"{name}: internal error: {type(exc).__name__}: {_one_line(exc)} "
              "(set RANGEGUARD_TRACEBACK=1 for the traceback)", file=sys.stderr)
        return EXIT_FAILED


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = f"{exc.strerror}: {exc.filename}"
    return " ".join(text.split()) or type(exc).__name__


def _maybe_traceback() -> None:
    if os.environ.get("RANGEGUARD_TRACEBACK"):
        import traceback

        traceback.print_exc()


if __name__ == "__main__":
    sys.exit(main())
