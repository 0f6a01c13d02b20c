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
    out.mkdir(parents=True, exist_ok=True)  # (checked and recorded by _run: DIRECT_OUTPUTS)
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


#: The files the commands that write straight into --out write (reproduce and campaign stage theirs:
#: cliutil.StagedOutput). Checked before the command runs and recorded in the folder's manifest after.
DIRECT_OUTPUTS = {
    "example2": lambda a: ["example2.png", "example2.json"],
    "table2": lambda a: ["table2.md", "table2.csv", "table2.json", "table2_config.json"]
                        + ([] if getattr(a, "no_plot", False) else ["table2.png"]),
    "bench": lambda a: ["bench.md", "bench.json"],
    "singularity": lambda a: ["singularity.json"],
}


def _max_workers() -> int:
    return max(1, min(1024, 4 * (os.cpu_count() or 1)))


#: Upper bounds of the count options, per command (dest: (maximum, why)); docs/scenario_format.md,
#: "Limits of the command-line options". Each is added to the option's --help text.
LIMITS = {
    "example2": {"steps": (10**5, "every sample of every gain is kept and written to example2.json")},
    "reproduce": {"steps": (10**6, None)},
    "bench": {"steps": (10**6, None), "repeat": (1000, None)},
    "table2": {"samples": (10**7, None), "stride": (10**7, None)},
    "singularity": {"steps": (10**6, None), "runs": (10**5, None), "stride": (10**7, None)},
    "campaign": {"runs": (10**6, None), "duration": (5000.0, "10^6 steps of 5 ms"),
                 "workers": (_max_workers(), "4 per CPU core of this machine, at most 1024")},
}


def _bounded(type_, maximum, option: str):
    """argparse type: ``type_`` and then at most ``maximum``."""

    def parse(text: str):
        v = type_(text) if type_ is not None else text
        try:
            too_big = v > maximum
        except TypeError:
            return v
        if too_big:
            m = f"{maximum:g}" if isinstance(maximum, float) else str(maximum)
            raise argparse.ArgumentTypeError(f"expected at most {m}, got {text!r}")
        return v

    parse.__name__ = getattr(type_, "__name__", "value")
    return parse


def _apply_limits(sub) -> None:
    for cmd, limits in LIMITS.items():
        parser = sub.choices.get(cmd)
        if parser is None:
            continue
        for action in parser._actions:
            if action.dest in limits:
                maximum, why = limits[action.dest]
                option = action.option_strings[-1]
                action.type = _bounded(action.type, maximum, option)
                m = f"{maximum:g}" if isinstance(maximum, float) else str(maximum)
                action.help = (action.help or "") + f"; at most {m}" + (f" ({why})" if why else "")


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

    from rangeguard.experiments import singularity

    p8 = sub.add_parser("singularity", help="singularity robustness options (off, damped, rank floor) on the Table II "
                                            "stress path and random near-singular closed loops",
                        description=singularity.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    singularity.add_singularity_arguments(p8)
    p8.set_defaults(func=singularity.run_singularity)

    from rangeguard import command_limits

    p9 = sub.add_parser("check-commands", help="check a run log's joint-velocity commands against velocity, "
                                               "acceleration and jerk limits (a joint_limits.yaml, or the Panda's)")
    command_limits.add_check_commands_arguments(p9)
    p9.set_defaults(func=command_limits.run_check_commands)

    from rangeguard.replay import view

    p6 = sub.add_parser("view", help="3-D replay of saved runs (baseline beside proposed) as one offline HTML file")
    view.add_view_arguments(p6)
    p6.set_defaults(func=view.run_view)
    _apply_limits(sub)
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
            from rangeguard.experiments.cliutil import check_output_folder, direct_output, prepare_output_dir

            # before any work: an unwritable folder, or one that holds files rangeguard did not write
            # (docs/scenario_format.md, "Results folders"), is reported at once
            prepare_output_dir(args.out, created)
            check_output_folder(args.out, name)
            names = DIRECT_OUTPUTS.get(args.command)
            if names is not None:
                with direct_output(args.out, name, names(args)):
                    return int(args.func(args) or 0)
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        detail = str(exc).strip()
        print(f"{name}: {detail or 'interrupted'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except RecursionError:  # e.g. a scenario file nested thousands of levels deep
        _maybe_traceback()
        inputs = [str(v) for k in ("scenarios", "runs", "scenario") for v in _as_list(getattr(args, k, None))]
        where = f" (one of {', '.join(inputs)})" if len(inputs) > 1 else (f" ({inputs[0]})" if inputs else "")
        print(f"{name}: error: an input file is nested too deeply to read{where}: JSON with thousands of nested "
              "arrays or objects is not a scenario or run", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ValueError, OSError) as exc:  # bad input: arguments, scenario files, paths, output folders
        _maybe_traceback()
        print(f"{name}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        _maybe_traceback()
        print(f"{name}: error: out of memory (a smaller --runs, --steps or --duration?)", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # noqa: BLE001 - a bug: still one line, the traceback on request
        _maybe_traceback()
        if _interrupted(exc):  # raised while a Ctrl-C was being handled: that is what happened
            print(f"{name}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        print(f"{name}: internal error: {type(exc).__name__}: {_one_line(exc)} "
              "(set RANGEGUARD_TRACEBACK=1 for the traceback)", file=sys.stderr)
        return EXIT_FAILED


def _as_list(v) -> list:
    if isinstance(v, (list, tuple)):
        return list(v)
    return [v] if isinstance(v, str) else []


def _interrupted(exc: BaseException) -> bool:
    """A KeyboardInterrupt in the exception's context chain."""
    seen = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__context__ or e.__cause__
    return False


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
