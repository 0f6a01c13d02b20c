"""Joint velocity, acceleration and jerk limits of a command stream, and the offline command checker
(docs/command_limits.md).

Everything numeric is the C++ core's: :class:`JointCommandLimits`, :func:`load_joint_limits_yaml` /
:func:`parse_joint_limits_yaml` (MoveIt's joint_limits.yaml layout) and :func:`check_commands`. This module
adds the Panda's published limits (a data file shipped with the package), reading the commands of a run
log written by ``rangeguard reproduce``, a text report, and the ``rangeguard check-commands`` command.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

from rangeguard._core import (
    COMMAND_CHECK_TOLERANCE,
    CommandCheckResult,
    CommandCheckSettings,
    CommandLimitKind,
    CommandViolation,
    JointCommandLimits,
    all_command_limit_kinds,
    check_commands,
    command_limit_kind,
    command_limit_kind_name,
    load_joint_limits_yaml,
    parse_joint_limits_yaml,
)

# The module's own names (the C++ ones imported above are documented with ``rangeguard``).
__all__ = [
    "PANDA_JOINTS",
    "PANDA_JOINT_LIMITS_FILE",
    "PANDA_PERIOD",
    "RunCommands",
    "format_report",
    "hold",
    "panda_joint_limits",
    "read_run_commands",
    "add_check_commands_arguments",
    "run_check_commands",
]

#: The Franka Emika Panda's published velocity, acceleration and jerk limits, MoveIt layout.
PANDA_JOINT_LIMITS_FILE = Path(__file__).parent / "data" / "panda_joint_limits.yaml"
PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
#: The period the Panda's limits are stated at (its 1 kHz control loop), s.
PANDA_PERIOD = 0.001
#: Resolution of the time column of a run log (4 decimals, s): steps of t agree with dt to this.
_T_RESOLUTION = 1e-4
_UNITS = {"velocity": "rad/s", "acceleration": "rad/s^2", "jerk": "rad/s^3"}


def panda_joint_limits(joint_names: Sequence[str] = PANDA_JOINTS) -> JointCommandLimits:
    """The Panda's published limits (:data:`PANDA_JOINT_LIMITS_FILE`) for ``joint_names``, any of its seven joints
    in any order (default all seven, panda_joint1..7)."""
    return load_joint_limits_yaml(str(PANDA_JOINT_LIMITS_FILE), list(joint_names), allow_unlisted_joints=True)


@dataclass
class RunCommands:
    """The joint-velocity commands of a run log: ``qdot`` (T, n) rad/s at period ``dt`` (s), ``t`` (T,) s,
    ``joint_names`` (n) when the scenario of the log is known, else None."""

    path: Path
    qdot: np.ndarray
    dt: float
    t: np.ndarray
    joint_names: Optional[List[str]]
    dt_source: str  # "scenario", "t column" or "--dt"


def read_run_commands(path, *, scenario=None, dt: Optional[float] = None) -> RunCommands:
    """The commands q̇ (columns qdot1..qdotn) of a per-step CSV log written by ``rangeguard reproduce``, with
    their period: ``dt`` if given, else the scenario's (from ``<out>/config.json`` or the scenario named in
    the file name, as ``rangeguard view`` finds it; ``scenario`` overrides), else the steps of the t column,
    which must then be uniform. The t column must agree with the period used (to its 4 decimals).
    ValueError / FileNotFoundError name the file and what is wrong."""
    from rangeguard.replay.runs import _identify, _open_log, read_log

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such run log", str(path))
    fh, _, header = _open_log(path)
    fh.close()
    cols = sorted((c for c in header if c.startswith("qdot") and c[4:].isdigit()), key=lambda c: int(c[4:]))
    if not cols or cols != [f"qdot{i + 1}" for i in range(len(cols))]:
        raise ValueError(f"{path}: no joint-velocity columns qdot1..qdotn; not a run log written by rangeguard reproduce")
    data = read_log(path, finite=["t", *cols])
    qdot = np.column_stack([data[c] for c in cols])
    t = np.asarray(data["t"], dtype=float)
    n = qdot.shape[1]
    names: Optional[List[str]] = None
    sc_dt: Optional[float] = None
    try:
        sc = _identify(path, scenario)[0]
    except ValueError:
        if scenario is not None:
            raise
        sc = None
    if sc is not None:
        joints = list(sc.robot.get("joints") or [])
        if joints and len(joints) != n:
            raise ValueError(f"{path}: {n} qdot columns, but its scenario {sc.name} has {len(joints)} joints")
        names = joints or None
        sc_dt = float(sc.dt)
    steps = np.diff(t)
    if dt is not None:
        period, source = float(dt), "--dt"
    elif sc_dt is not None:
        period, source = sc_dt, "scenario"
    elif t.size >= 2:
        period, source = float((t[-1] - t[0]) / (t.size - 1)), "t column"
    else:
        raise ValueError(f"{path}: one step and no scenario to take the period from; give --dt")
    if not (math.isfinite(period) and period > 0):
        raise ValueError(f"{path}: the period from the {source} is {period} s; give --dt")
    bad = np.flatnonzero(np.abs(steps - period) > _T_RESOLUTION * 1.5)
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"{path}: the t column steps by {steps[k]:g} s on line {k + 3}, not by the period "
                         f"{period:g} s (from the {source}); the checker needs one fixed period")
    return RunCommands(path=path, qdot=qdot, dt=period, t=t, joint_names=names, dt_source=source)


def hold(qdot: np.ndarray, dt: float, period: float) -> np.ndarray:
    """The stream a controller running at ``period`` receives when each command of a stream at ``dt`` is held
    for dt / period of its periods (zero-order hold; dt must be an integer multiple of period)."""
    m = dt / period
    r = round(m)
    if r < 1 or abs(m - r) > 1e-6 * max(1.0, m):
        raise ValueError(f"the period {dt:g} s is not an integer multiple of the hold period {period:g} s")
    return np.repeat(np.asarray(qdot, dtype=float), r, axis=0)


def format_report(result: CommandCheckResult, joint_names: Sequence[str], *, t0: float = 0.0, row_dt: float = 1.0,
                  row_of_sample: int = 1, max_lines: int = 20) -> str:
    """A text report of ``result``: per kind the count and the largest ``|value| / limit``, then the first
    ``max_lines`` violations. Samples are shown as log rows ``sample // row_of_sample`` (``row_of_sample`` > 1
    for a held stream) at t = t0 + row · row_dt."""

    def where(sample: int, joint: int) -> str:
        row = sample // row_of_sample
        return f"row {row}, t = {t0 + row * row_dt:.4f} s, {joint_names[joint]}"

    lines = []
    for kind in all_command_limit_kinds():
        name = command_limit_kind_name(kind)
        if not result.checked[name]:
            lines.append(f"  {name:<13} not checked (no {name} limits)")
            continue
        c, ratio = result.counts[name], result.max_ratio[name]
        worst = ""
        if result.max_ratio_sample[name] >= 0:
            worst = (f"; largest {ratio:.4g} x its limit ({where(result.max_ratio_sample[name], result.max_ratio_joint[name])})")
        lines.append(f"  {name:<13} {c:>8} violation{'s' if c != 1 else ''}{worst}")
    if result.violations and max_lines > 0:
        shown = result.violations[:max_lines]
        more = result.total - len(shown)
        lines.append(f"first {len(shown)} violations:" if more > 0 else "violations:")
        for v in shown:
            name = command_limit_kind_name(v.kind)
            lines.append(f"  {where(v.sample, v.joint)}: {name} {v.value:+.6g} {_UNITS[name]}, limit {v.limit:.6g} "
                         f"({abs(v.value) / v.limit:.4g} x)")
        if more > 0:
            lines.append(f"  ... {more} more")
    return "\n".join(lines)


# ---------------------------------------------------------------------- rangeguard check-commands


def add_check_commands_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from rangeguard.experiments.cliutil import finite_float, name_list, nonnegative_int, set_description

    set_description(parser, """Check the joint-velocity commands of a run log against velocity, acceleration and
        jerk limits: acceleration (q̇_k − q̇_{k−1})/Δt, jerk (a_k − a_{k−1})/Δt, from rest before the first
        row (docs/command_limits.md). Prints every kind's count and worst sample and the first violations;
        exit code 0 when there is none, 1 when there are, 2 for bad input.""")
    parser.add_argument("run", metavar="RUN", help="per-step CSV log of rangeguard reproduce "
                                                   "(<out>/runs/<simulator>/<scenario>_<trajectory>_<method>.csv)")
    parser.add_argument("--limits", required=True, metavar="FILE|panda",
                        help="a joint_limits.yaml in MoveIt's layout, or 'panda' for the Panda's published limits")
    parser.add_argument("--joints", type=name_list, default=None,
                        help="comma-separated joint names of the columns qdot1..qdotn (default: the scenario's "
                             "joints; panda_joint1..7 with --limits panda)")
    parser.add_argument("--scenario", default=None,
                        help="scenario name or JSON file of the run (default: <out>/config.json of the reproduce "
                             "run, else the scenario named in the log's file name)")
    parser.add_argument("--dt", type=finite_float(0.0, strict=True), default=None,
                        help="period of the commands in s (default: the scenario's, else the steps of the t column)")
    parser.add_argument("--hold-period", type=finite_float(0.0, strict=True), default=None, metavar="S",
                        help="check the stream as a controller at period S receives it, each command held for dt/S "
                             "periods (dt a multiple of S; the Panda's limits are stated at 0.001 s)")
    parser.add_argument("--tolerance", type=finite_float(0.0), default=COMMAND_CHECK_TOLERANCE,
                        help=f"relative tolerance: |value| > limit (1 + tolerance) is a violation "
                             f"(default {COMMAND_CHECK_TOLERANCE:g})")
    parser.add_argument("--allow-unlisted-joints", action="store_true",
                        help="skip joints of the limits file that are not among the log's joints (e.g. fingers)")
    parser.add_argument("--max-lines", type=nonnegative_int, default=20, help="violations listed (default 20; 0: counts only), in the text and the JSON")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    return parser


def run_check_commands(args: argparse.Namespace) -> int:
    run = read_run_commands(args.run, scenario=args.scenario, dt=args.dt)
    n = run.qdot.shape[1]
    names = args.joints or run.joint_names
    panda = args.limits == "panda"
    if names is None and panda and n == len(PANDA_JOINTS):
        names = list(PANDA_JOINTS)
    if names is None:
        raise ValueError(f"{run.path}: cannot tell which joints the columns qdot1..qdot{n} are (no scenario found); "
                         "give --joints or --scenario")
    if len(names) != n:
        raise ValueError(f"--joints names {len(names)} joints, the log has {n} qdot columns")
    limits_path = str(PANDA_JOINT_LIMITS_FILE) if panda else args.limits
    if panda:
        other = [nm for nm in names if nm not in PANDA_JOINTS]
        if other:
            raise ValueError(f"--limits panda: the log's joints {', '.join(other)} are not the Panda's (panda_joint1..7); "
                             "give --joints to name the columns, or a joint_limits.yaml for this robot")
    elif not Path(limits_path).is_file():
        raise FileNotFoundError(2, "No such joint limits file (a joint_limits.yaml, or 'panda')", limits_path)
    limits = load_joint_limits_yaml(limits_path, list(names), allow_unlisted_joints=panda or args.allow_unlisted_joints)
    qdot, period, per_row = run.qdot, run.dt, 1
    if args.hold_period is not None:
        qdot = hold(qdot, run.dt, args.hold_period)
        per_row = qdot.shape[0] // max(1, run.qdot.shape[0])
        period = args.hold_period
    result = check_commands(qdot, period, limits, settings=CommandCheckSettings(relative_tolerance=args.tolerance,
                                                                               max_listed=max(args.max_lines, 0)))
    t0 = float(run.t[0]) if run.t.size else 0.0
    if args.json:
        kinds = [command_limit_kind_name(k) for k in all_command_limit_kinds()]
        print(json.dumps({
            "run": str(run.path), "limits": "panda" if panda else limits_path, "joints": list(names),
            "rows": int(run.qdot.shape[0]), "dt": run.dt, "dt_source": run.dt_source,
            "hold_period": args.hold_period, "samples": int(result.samples), "tolerance": args.tolerance,
            "ok": result.ok, "counts": result.counts, "checked": result.checked,
            "max_ratio": result.max_ratio,
            "worst": {k: ({"row": result.max_ratio_sample[k] // per_row, "joint": names[result.max_ratio_joint[k]]}
                          if result.max_ratio_sample[k] >= 0 else None) for k in kinds},
            "violations": [{"row": v.sample // per_row, "sample": v.sample, "joint": names[v.joint],
                            "kind": command_limit_kind_name(v.kind), "value": v.value, "limit": v.limit}
                           for v in result.violations],
        }, indent=1))
    else:
        held = f", held at {args.hold_period:g} s ({result.samples} samples)" if args.hold_period is not None else ""
        print(f"{run.path}: {run.qdot.shape[0]} rows x {n} joints, dt = {run.dt:g} s (from the {run.dt_source}){held}; "
              f"limits {'panda (' + str(PANDA_JOINT_LIMITS_FILE) + ')' if panda else limits_path}; "
              f"tolerance {args.tolerance:g}")
        print(format_report(result, names, t0=t0, row_dt=run.dt, row_of_sample=per_row, max_lines=args.max_lines))
        print("no violations" if result.ok else f"{result.total} violations")
    return 0 if result.ok else 1
