"""``rangeguard bench``: the built-in QP solver against established solvers on the filter's own QPs.

QP sequences ("as the filter builds them")
------------------------------------------
* ``S1``, ``S2``, ``S3``: each scenario's four trajectories are run closed loop with the proposed
  filter (mode ``range_space``) on the kinematic simulator, with joint-rate rows
  |q̇_i| ≤ ``--qdot-limit`` (default 0.5 rad/s) instead of a scenario's ``"unlimited"`` (S1–S3 are
  unlimited; the goal's S3 size is m = 9, n = 7 with a wall *and* joint limits). At every step the
  same filter's ``build_problem(J, x, u_nom)`` gives the QP (variable z ∈ R^r, H = I, rows: the
  scenario's walls and the 2·n... joint-rate rows as l ≤ C z ≤ u).
* ``stress``: the task-space (``range_space``) QPs of the Table II stress trajectory
  (:mod:`rangeguard.experiments.stress`), 6 × 7, near-singular.

Solvers and timers
------------------
=========  ==========================================================================  ==========
solver     settings                                                                    timer
=========  ==========================================================================  ==========
builtin    rangeguard's dual active-set solver, defaults                                internal (QpResult.solve_time_us)
osqp       eps_abs = eps_rel = 1e-6 (the paper's), otherwise defaults                   internal (info.solve_time; setup separately)
proxqp     dense backend, eps_abs = 1e-9                                                internal (info.solve_time; setup separately)
quadprog   Goldfarb–Idnani (two-sided rows as two one-sided)                            wall clock around the Python call
daqp       defaults                                                                     internal (solve_time; setup separately)
=========  ==========================================================================  ==========

"solve" is each solver's own solve timer. "setup+solve" adds the
solver's own setup timer (OSQP: KKT factorization; ProxQP: data copy/preconditioning; DAQP:
Cholesky of H and the dual Hessian): every filter step is a *new* QP (J changes), so a real
controller pays setup+solve each step. The built-in solver's timer covers its whole solve,
factorization included; quadprog's wall time includes its Python wrapper.

Order: the solvers take turns on blocks of 64 QPs, in an order reversed every block, so that each
solves many QPs in a row and all of them sample the same minutes of the machine. (One pass over the
sequence per solver, the order before 17 Dec 2026, let the DAQP ratio swing 2.2–6.1× between runs as
the machine's speed drifted; ``benchmarks/qp_timing_order.py`` compares the orders.)

Agreement: a solver's solution agrees with the built-in one when max_i |x_i − x_builtin,i| ≤ 1e-6.

End-to-end filter call
----------------------
``SafetyFilter::filter`` (decomposition + assembly + QP) per call, measured two ways, both inside C++:

* the extension's timing loop ``rangeguard._timing.time_filter_calls`` on the cases of
  ``benchmarks/filter_cases.hpp`` (the same cases as the Google Benchmark binary ``bench_filter``:
  6 × 5, 6 × 7, 9 × 7, wall + sphere + |q̇| ≤ 0.5, smooth and random J sequences), so the
  installed package reports it without a separately built binary;
* the filter's own ``total_time_us`` when each sequence above is replayed through a fresh filter.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

__all__ = [
    "SOLVER_NAMES",
    "SEQUENCE_NAMES",
    "QpSequence",
    "scenario_sequence",
    "stress_sequence",
    "time_solvers",
    "cpp_filter_timings",
    "compute_bench",
    "format_bench",
    "bench_summary",
    "add_bench_arguments",
    "run_bench",
]

SOLVER_NAMES = ["builtin", "osqp", "proxqp", "quadprog", "daqp"]
SEQUENCE_NAMES = ["S1", "S2", "S3", "stress"]
AGREEMENT_TOL = 1e-6
QUICK_STEPS = 300  # steps per trajectory in quick mode (of 2400)
QUICK_STRESS_STRIDE = 4
#: The speed goals (medians in one run, next to the reference solvers; docs/bench.md). Filter: the S3 size, 9 x 7, wall +
#: joint-rate limits; QP: setup+solve against DAQP and OSQP on each of S1-S3, agreement with quadprog and DAQP.
GOALS = {"median_filter_us_S3_replay": 1.5, "median_filter_us_random_9x7": 3.0, "qp_speedup_vs_daqp": 5.0,
         "qp_speedup_vs_osqp": 40.0, "qp_agreement": 1e-9, "controller_step_us_cpp": 5.0,
         "controller_step_us_python": 40.0,
         # the strict step (controller default) over the first-order step, medians of one run (docs/strict.md)
         "controller_step_strict_ratio": 1.5}
GOAL_SEQUENCES = ["S1", "S2", "S3"]


@dataclass
class QpSequence:
    """The QPs of one sequence plus what is needed to replay the filter calls."""

    name: str
    description: str
    problems: list
    m: int
    n: int
    num_barrier_rows: int
    joint_velocity_limit: Optional[float]
    replay: list = field(default_factory=list)  # [(J, x, u_nom)] for the end-to-end filter timing
    make_filter: Any = None  # (i) -> SafetyFilter with the sequence's settings
    make_filter_svd: Any = None  # (i) -> the same with RankSettings.decomposition = Svd (None: not offered)

    @property
    def size(self) -> str:
        P = self.problems[0]
        nin = max(p.num_inequalities for p in self.problems)
        return f"m={self.m}, n={self.n}, QP {P.num_variables} vars, {nin} rows"


# ---------------------------------------------------------------------- sequences
def scenario_sequence(name: str, steps: Optional[int] = None, qdot_limit: float = 0.5,
                      trajectories: Optional[Sequence[str]] = None) -> QpSequence:
    """Closed-loop runs of a scenario's trajectories (kinematic sim, proposed filter) → their QPs."""
    import rangeguard as rg
    from rangeguard.experiments.panda import run_trajectory
    from rangeguard.robot import JointSelection
    from rangeguard.scenarios import load_scenario, make_barriers, make_robot, make_task

    sc = load_scenario(name)
    robot = make_robot(sc)
    sel = JointSelection.from_names(robot, sc.locked_joints)
    added_limit = sc.velocity_limits == "unlimited" and qdot_limit is not None and qdot_limit > 0
    if added_limit:
        sc = dataclasses.replace(sc, velocity_limits="custom", joint_velocity_limit=float(qdot_limit))
    qlim = sc.velocity_limit(robot)  # what the scenario's controller uses (None: unlimited)
    problems, replay = [], []
    makers = []
    nb = 0
    m = 0
    for tr in sc.trajectories:
        if trajectories and tr.name not in trajectories:
            continue
        log = run_trajectory(sc, tr.name, method="proposed", simulator="kinematic", steps=steps, robot=robot)
        q0 = np.asarray(tr.q0, float)
        task = make_task(sc, robot, q0)
        barriers = make_barriers(sc.barriers_for(tr), task)
        common = dict(task_dim=task.dim, joint_dim=sel.n_active, mode=rg.FeasibilityMode.RangeSpace,
                      weight=None if sc.weight is None else np.diag(np.asarray(sc.weight, float)),
                      joint_velocity_limit=qlim, dt=sc.dt)
        settings = rg.SafetyFilterSettings(**common)  # the default range basis, Qr
        settings_svd = rg.SafetyFilterSettings(**common, rank=rg.RankSettings(decomposition=rg.Decomposition.Svd))
        filt = rg.SafetyFilter(settings, barriers)
        nb = filt.num_barrier_rows
        m = task.dim
        for k in range(log.t.size):
            J = sel.reduce(task.jacobian(robot, log.q[k]))
            x, u_nom = log.x[k], log.u_nom[k]
            problems.append(filt.build_problem(J, x, u_nom))
            replay.append((len(makers), J, x, u_nom))
        makers.append((settings, barriers, settings_svd))
    lim = None if qlim is None else float(qlim[0])
    desc = (f"{sc.name}: {len(makers)} trajectories x {len(problems) // max(1, len(makers))} steps, closed loop "
            f"(kinematic sim, proposed filter)" + (f", |qdot| <= {qdot_limit:g} rad/s added" if added_limit else ""))
    seq = QpSequence(sc.name, desc, problems, m, sel.n_active, nb, lim, replay)
    seq.make_filter = lambda i: rg.SafetyFilter(makers[i][0], makers[i][1])
    seq.make_filter_svd = lambda i: rg.SafetyFilter(makers[i][2], makers[i][1])
    return seq


def stress_sequence(stride: int = 1, scenario: Optional[str] = None) -> QpSequence:
    """The task-space (range_space) QPs of the Table II stress trajectory."""
    from rangeguard.experiments import stress

    spec = stress.load_stress_spec(scenario)
    S = stress.generate_samples(spec, stride=stride)
    filters = stress.make_filters(spec)
    f = filters["task_range"]
    problems = [f.build_problem(S.J[i], S.x[i], S.u_nom[i]) for i in range(len(S.t))]
    replay = [(0, S.J[i], S.x[i], S.u_nom[i]) for i in range(len(S.t))]
    seq = QpSequence("stress", f"Table II stress trajectory, task space range_space, {len(problems)} samples"
                     + (f" (every {stride}th)" if stride > 1 else ""), problems, 6, spec.n, 0,
                     float(spec.joint_velocity_limit[0]), replay)
    seq.make_filter = lambda i: stress.make_filters(spec)["task_range"]
    return seq


# ---------------------------------------------------------------------- timing
def _solve(name: str, P):
    from rangeguard import reference_solvers as rs

    if name == "osqp":
        return rs.solve_osqp(P, eps_abs=1e-6, eps_rel=1e-6)
    if name == "proxqp":
        return rs.solve_proxqp(P, eps_abs=1e-9)
    return rs.SOLVERS[name](P)


TIMING_BLOCK = 64  # QPs per solver turn in time_solvers


def time_solvers(seq: QpSequence, solvers: Sequence[str] = SOLVER_NAMES, repeat: int = 1,
                 block: int = TIMING_BLOCK) -> Dict[str, Dict[str, Any]]:
    """Solve every QP of the sequence with every solver (repeat times; per-QP median time).

    The solvers take turns on blocks of ``block`` QPs, in an order reversed every block: each solver
    still solves many QPs in a row (as one pass per solver did), and all of them sample the same
    minutes of a machine whose speed drifts (benchmarks/qp_timing_order.py, docs/bench.md)."""
    if block < 1:
        raise ValueError(f"time_solvers: block must be >= 1 (got {block})")
    N = len(seq.problems)
    width = max(p.num_variables for p in seq.problems)
    t = {s: np.full((N, repeat), np.nan) for s in solvers}
    ts = {s: np.full((N, repeat), np.nan) for s in solvers}
    solved = {s: np.zeros(N, bool) for s in solvers}
    it = {s: np.zeros(N) for s in solvers}
    X = {s: np.full((N, width), np.nan) for s in solvers}
    timer = {s: "" for s in solvers}
    for rep in range(repeat):
        for b0 in range(0, N, block):
            for s in (solvers if (b0 // block) % 2 == 0 else solvers[::-1]):
                for i in range(b0, min(N, b0 + block)):
                    r = _solve(s, seq.problems[i])
                    t[s][i, rep] = r.time_us
                    ts[s][i, rep] = r.time_us + float(r.extra.get("setup_time_us", 0.0))
                    timer[s] = r.timer
                    if rep == 0:
                        solved[s][i] = r.solved
                        it[s][i] = r.iterations
                        X[s][i, : len(r.x)] = r.x
    out: Dict[str, Dict[str, Any]] = {}
    for s in solvers:
        out[s] = {"timer": timer[s], "solve_us": np.median(t[s], axis=1), "setup_solve_us": np.median(ts[s], axis=1),
                  "solved": solved[s], "iterations": it[s]}
    base = X.get("builtin")
    for s, d in out.items():
        if base is None:
            d["diff"] = np.full(N, np.nan)
            continue
        d["diff"] = np.nanmax(np.abs(X[s] - base), axis=1)
        d["diff"][~(out["builtin"]["solved"] & d["solved"])] = np.inf
    return out


def replay_filter_times(seq: QpSequence, repeat: int = 1, svd: bool = False) -> np.ndarray:
    """(3, N): the filter's own total_time_us, decomposition_time_us (decomposition + assembly) and
    solve_time_us (QP), all timed inside the C++ call, per replayed call (median over repeats). svd: the
    filters of ``seq.make_filter_svd`` (RankSettings.decomposition = Svd) instead of the default."""
    make = seq.make_filter_svd if svd else seq.make_filter
    filters: Dict[int, Any] = {}
    T = np.full((3, len(seq.replay), repeat), np.nan)
    for rep in range(repeat):
        for i, (fi, J, x, u_nom) in enumerate(seq.replay):
            f = filters.get(fi)
            if f is None:
                f = filters[fi] = make(fi)
            o = f.filter(J, x, u_nom)
            T[:, i, rep] = (o.total_time_us, o.decomposition_time_us, o.solve_time_us)
    return np.median(T, axis=2)


def _stats(v: np.ndarray) -> Dict[str, float]:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": math.nan, "p99": math.nan, "max": math.nan}
    return {"median": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(np.max(v))}


# ---------------------------------------------------------------------- the C++ timing loop
CPP_SIZES = [(6, 5), (6, 7), (9, 7)]
CPP_MODES = ["range_space", "equality", "nullspace_pair", "none"]
CPP_CALLS = 20000  # per case; quick: CPP_QUICK_CALLS, range_space only
CPP_QUICK_CALLS = 4000


def cpp_filter_timings(quick: bool = False, calls: Optional[int] = None) -> Dict[str, Any]:
    """Per-call SafetyFilter::filter times from the extension's C++ loop (rangeguard._timing.time_filter_calls)
    for every size x mode x J sequence; {'calls', 'cases': [{m, n, mode, sequence, median_call_us, ...}]}."""
    from rangeguard import _timing

    calls = calls or (CPP_QUICK_CALLS if quick else CPP_CALLS)
    modes = CPP_MODES[:1] if quick else CPP_MODES
    cases = []
    runs = [(mode, "qr") for mode in modes] + [("range_space", "svd")]
    for smooth in (True, False):
        for mode, dec in runs:
            for m, n in CPP_SIZES:
                t = _timing.time_filter_calls(m, n, mode, smooth, calls, decomposition=dec)
                st = _stats(np.asarray(t["call_us"]))
                cases.append({"m": m, "n": n, "mode": mode, "decomposition": dec,
                              "sequence": "smooth" if smooth else "random",
                              "median_call_us": st["median"], "p99_call_us": st["p99"], "max_call_us": st["max"],
                              "loop_us_per_call": float(t["loop_us_per_call"]), "failures": int(t["failures"])})
    return {"calls": calls, "cases": cases}


# ---------------------------------------------------------------------- the whole controller step
CONTROLLER_STEPS = 2400  # steps of S3 T1 (12 s); quick: CONTROLLER_QUICK_STEPS
CONTROLLER_QUICK_STEPS = 600
#: 10 link spheres (frame, offset (m), radius (m)) of the controller benchmark, each against the table z >= 0
CONTROLLER_SPHERES = [("panda_link2", 0.0, 0.08), ("panda_link3", 0.0, 0.08), ("panda_link4", 0.0, 0.08),
                      ("panda_link5", 0.0, 0.08), ("panda_link5", -0.1, 0.07), ("panda_link6", 0.0, 0.07),
                      ("panda_link7", 0.0, 0.06), ("panda_link7", 0.05, 0.06), ("panda_hand", 0.0, 0.06),
                      ("panda_hand", 0.05, 0.05)]


def controller_scenario(steps: int = CONTROLLER_STEPS, decomposition: str = "qr") -> Dict[str, Any]:
    """The controller benchmark case as a scenario dictionary: S3 (6-D pose + link-4 position, m = 9,
    7 joints) with the URDF joint velocity limits, the URDF joint position limits (margin 0.05 rad) and
    10 link spheres against a table z >= 0 (24 configuration rows)."""
    from rangeguard.scenarios import list_scenarios

    with open(list_scenarios()["S3"], encoding="utf-8") as fh:
        d = json.load(fh)
    d["name"] = "S3-controller-bench"
    d["decomposition"] = decomposition
    d["joint_velocity_limit"] = "urdf"
    d["duration"] = steps * d["dt"]
    d["link_spheres"] = [{"name": f"s{i}", "frame": f, "offset": [0.0, 0.0, dz], "radius": r}
                         for i, (f, dz, r) in enumerate(CONTROLLER_SPHERES)]
    d["configuration_barriers"] = [{"type": "joint_limits", "margin": 0.05, "kappa": 10.0}] + [
        {"type": "halfspace", "sphere": f"s{i}", "normal": [0.0, 0.0, 1.0], "d": 0.0, "kappa": 10.0}
        for i in range(len(CONTROLLER_SPHERES))]
    return d


def strict_step_timings(quick: bool = False, steps: Optional[int] = None, block: int = 200,
                        rounds: int = 3) -> Dict[str, Any]:
    """The strict step (the controller's default, docs/strict.md) against the first-order step on the
    states of controller_step_timings's closed loop, timed in C++ (time_steps) in alternating blocks
    of ``block`` states (first order, strict, first order, ...; ``rounds`` passes over the states), so
    that both see the same machine: a drifting clock or a neighbour's load cancels in the ratio."""
    import warnings

    from rangeguard.experiments.panda import desired_state, run_trajectory
    from rangeguard.scenarios import Scenario, make_controller, make_robot

    N = steps or (CONTROLLER_QUICK_STEPS if quick else CONTROLLER_STEPS)
    sc = Scenario.from_dict(controller_scenario(N, "qr"))
    robot = make_robot(sc)
    tr = sc.trajectories[0]
    log = run_trajectory(sc, tr.name, "proposed", "kinematic", robot=robot)
    q0 = np.asarray(tr.q0, float)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the benchmark case has limits: no warning expected
        ctrls = {m: make_controller(sc, robot, tr, m) for m in ("proposed", "strict")}
    desired = desired_state(ctrls["proposed"].task, tr, robot, q0)
    Xdd = np.array([desired(t)[1] for t in log.t])
    Q, Xd = np.ascontiguousarray(log.q), np.ascontiguousarray(log.x_d)
    for c in ctrls.values():
        c.time_steps(Q[: min(N, block)], Xd[: min(N, block)], Xdd[: min(N, block)])  # warm-up
    times: Dict[str, List[np.ndarray]] = {m: [] for m in ctrls}
    its, preds = [], []
    for _ in range(rounds):
        for m, c in ctrls.items():
            c.reset()
        for a in range(0, N, block):
            sl = slice(a, min(N, a + block))
            for m, c in ctrls.items():
                times[m].append(np.asarray(c.time_steps(Q[sl], Xd[sl], Xdd[sl])["call_us"]))
    for k in range(N):  # how often the strict step needed kinematics and re-solves on these states
        out = ctrls["strict"].step(Q[k], Xd[k], Xdd[k])
        its.append(out.strict_iterations)
        preds.append(out.strict_predictions)
    first, strict = _stats(np.concatenate(times["proposed"])), _stats(np.concatenate(times["strict"]))
    return {"case": "the controller-step case (S3 T1, joint limits, 10 link spheres), method proposed and strict",
            "steps": N, "block": block, "rounds": rounds,
            "first_order_step_us": first, "strict_step_us": strict,
            "ratio": strict["median"] / first["median"] if first["median"] > 0 else math.nan,
            "strict_no_kinematics_share": float(np.mean(np.asarray(preds) == 0)),
            "strict_resolve_share": float(np.mean(np.asarray(its) > 0))}


def controller_step_timings(quick: bool = False, steps: Optional[int] = None,
                            decomposition: str = "qr") -> Dict[str, Any]:
    """The whole control step (SafeVelocityController.step: kinematics, tasks, barriers, filter) at the S3
    size with joint limits and 10 link spheres, on the states of a closed-loop run of S3 T1 (kinematic
    simulator): timed in C++ (SafeVelocityController.time_steps: each step's total_time_us, the filter
    call inside it, one preallocated output) and as the Python call ``controller.step(q, x_d, xdot_d)``
    (perf_counter around it, output included), with the paper's first-order rows (method proposed; the
    strict step: strict_step_timings). decomposition: the filter's range basis ("qr", the default, or "svd")."""
    import warnings

    from rangeguard.experiments.panda import desired_state, run_trajectory
    from rangeguard.scenarios import Scenario, make_controller, make_robot

    N = steps or (CONTROLLER_QUICK_STEPS if quick else CONTROLLER_STEPS)
    sc = Scenario.from_dict(controller_scenario(N, decomposition))
    robot = make_robot(sc)
    tr = sc.trajectories[0]
    log = run_trajectory(sc, tr.name, "proposed", "kinematic", robot=robot)
    q0 = np.asarray(tr.q0, float)

    def fresh():
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # the benchmark case has limits: no warning expected
            ctrl = make_controller(sc, robot, tr, "proposed")
        return ctrl, ctrl.task

    ctrl, task = fresh()
    desired = desired_state(task, tr, robot, q0)
    Xdd = np.array([desired(t)[1] for t in log.t])
    Q, Xd = np.ascontiguousarray(log.q), np.ascontiguousarray(log.x_d)
    ctrl.time_steps(Q[: min(N, 200)], Xd[: min(N, 200)], Xdd[: min(N, 200)])  # warm-up
    ctrl, _ = fresh()
    cpp = ctrl.time_steps(Q, Xd, Xdd)
    ctrl, _ = fresh()
    py = np.zeros(N)
    for k in range(N):
        t0 = time.perf_counter()
        ctrl.step(Q[k], Xd[k], Xdd[k])
        py[k] = (time.perf_counter() - t0) * 1e6
    return {
        "case": "S3 T1 (pose + link-4 position, m = 9, 7 joints), URDF velocity limits, URDF joint limits "
                f"(margin 0.05 rad) and {len(CONTROLLER_SPHERES)} link spheres against a table z >= 0",
        "decomposition": decomposition,
        "steps": N, "task_dim": ctrl.task_dim, "n_active": ctrl.n_active,
        "configuration_rows": ctrl.num_configuration_rows, "task_barrier_rows": ctrl.num_barrier_rows,
        "failures": int(cpp["failures"]), "closed_loop_failures": int(np.sum(log.failed_steps())),
        "cpp_step_us": _stats(cpp["call_us"]), "cpp_filter_us": _stats(cpp["filter_us"]),
        "cpp_kinematics_us": _stats(cpp["kinematics_us"]), "cpp_loop_us_per_call": float(cpp["loop_us_per_call"]),
        "python_step_us": _stats(py),
    }


# ---------------------------------------------------------------------- the whole benchmark
def compute_bench(quick: bool = False, sequences: Sequence[str] = SEQUENCE_NAMES,
                  solvers: Sequence[str] = SOLVER_NAMES, qdot_limit: float = 0.5, repeat: int = 1,
                  steps: Optional[int] = None, run_cpp: bool = True,
                  progress: bool = False) -> Dict[str, Any]:
    """All measurements of `rangeguard bench` as one dict (JSON-ready after _json_ready)."""
    import rangeguard as rg

    t0 = time.perf_counter()
    if steps is None and quick:
        steps = QUICK_STEPS
    if "builtin" not in solvers:
        solvers = ["builtin", *solvers]
    res: Dict[str, Any] = {
        "quick": bool(quick), "steps_per_trajectory": steps, "qdot_limit": qdot_limit, "repeat": repeat,
        "agreement_tolerance": AGREEMENT_TOL, "version": rg.__version__,
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count()},
        "timers": {"builtin": "internal (QpResult.solve_time_us)", "osqp": "internal (info.solve_time)",
                   "proxqp": "internal (info.solve_time)", "quadprog": "wall clock around the Python call",
                   "daqp": "internal (info solve_time)"},
        "sequences": {},
    }
    for name in sequences:
        ts = time.perf_counter()
        if name == "stress":
            seq = stress_sequence(stride=QUICK_STRESS_STRIDE if quick else 1)
        else:
            seq = scenario_sequence(name, steps=steps, qdot_limit=qdot_limit)
        if progress:
            print(f"[bench] {name}: {len(seq.problems)} QPs ({seq.size}) built in {time.perf_counter() - ts:.1f} s",
                  flush=True)
        tm = time_solvers(seq, solvers, repeat=repeat)
        filt_us = replay_filter_times(seq, repeat=max(1, repeat))
        base_med = _stats(tm["builtin"]["solve_us"])["median"]
        base_tot = _stats(tm["builtin"]["setup_solve_us"])["median"]
        srows = {}
        for s, d in tm.items():
            st = _stats(d["solve_us"])
            stt = _stats(d["setup_solve_us"])
            diff = d["diff"]
            both = np.isfinite(diff)
            srows[s] = {
                "timer": d["timer"],
                "solve_median_us": st["median"], "solve_p99_us": st["p99"], "solve_max_us": st["max"],
                "setup_solve_median_us": stt["median"], "setup_solve_p99_us": stt["p99"],
                "ratio_to_builtin": st["median"] / base_med if base_med > 0 else math.nan,
                "ratio_to_builtin_setup_solve": stt["median"] / base_tot if base_tot > 0 else math.nan,
                "solved": int(np.sum(d["solved"])), "qps": len(seq.problems),
                "iterations_median": float(np.median(d["iterations"])), "iterations_peak": int(np.max(d["iterations"])),
                "disagreements": int(np.sum(both & (diff > AGREEMENT_TOL))),
                "not_compared": int(np.sum(~both)),
                "max_diff": float(np.max(diff[both])) if both.any() else math.nan,
                "median_diff": float(np.median(diff[both])) if both.any() else math.nan,
            }
        fstats = _stats(filt_us[0])
        fstats["decomposition_median"] = _stats(filt_us[1])["median"]
        fstats["solve_median"] = _stats(filt_us[2])["median"]
        svd_stats = None
        if seq.make_filter_svd is not None:
            svd_us = replay_filter_times(seq, repeat=max(1, repeat), svd=True)
            svd_stats = {"source": "the same replay with RankSettings.decomposition = Svd", **_stats(svd_us[0]),
                         "decomposition_median": _stats(svd_us[1])["median"], "solve_median": _stats(svd_us[2])["median"]}
        res["sequences"][name] = {
            "description": seq.description, "size": seq.size, "m": seq.m, "n": seq.n,
            "qps": len(seq.problems), "num_barrier_rows": seq.num_barrier_rows,
            "joint_velocity_limit": seq.joint_velocity_limit,
            "solvers": srows,
            "filter_total_us": {"source": "SafetyFilter total_time_us (timed inside the C++ call), replayed", **fstats},
            **({"filter_total_us_svd": svd_stats} if svd_stats else {}),
            "wall_time_s": time.perf_counter() - ts,
        }
        if progress:
            print(f"[bench] {name}: done in {time.perf_counter() - ts:.1f} s", flush=True)
    # C++ end-to-end timing loop (in the extension)
    res["cpp_bench"] = cpp_filter_timings(quick=quick) if run_cpp else {"error": "not run (--no-cpp)", "cases": []}
    # The whole controller step (robot layer + filter), C++ and Python
    ts = time.perf_counter()
    res["controller"] = controller_step_timings(quick=quick) if run_cpp else {"error": "not run (--no-cpp)"}
    if run_cpp:
        res["controller_svd"] = controller_step_timings(quick=quick, decomposition="svd")
        res["controller_strict"] = strict_step_timings(quick=quick)
    if progress and run_cpp:
        print(f"[bench] controller step: done in {time.perf_counter() - ts:.1f} s", flush=True)
    res["end_to_end_source"] = ("C++ timing loop in the extension (rangeguard._timing.time_filter_calls: smooth and random "
                                "J sequences, wall + sphere + joint limits) and the replayed sequences"
                                if run_cpp else
                                "fallback: SafetyFilter total_time_us measured in C++ over the replayed sequences")
    res["goals"] = evaluate_goals(res)
    res["wall_time_s"] = time.perf_counter() - t0
    return res


def evaluate_goals(res: Dict[str, Any]) -> Dict[str, Any]:
    """The speed goals, each with the measured value (medians of this run) and met / not met."""
    g: Dict[str, Any] = {}
    # Each filter goal twice: the default decomposition (Qr) and RankSettings.decomposition = Svd (suffix _svd).
    for field_name, suffix in (("filter_total_us", ""), ("filter_total_us_svd", "_svd")):
        v = (res["sequences"].get("S3") or {}).get(field_name, {}).get("median")
        if v is not None:
            g["median_filter_us_S3_replay" + suffix] = {"value": v, "goal": GOALS["median_filter_us_S3_replay"],
                                                        "op": "<=", "met": v <= GOALS["median_filter_us_S3_replay"]}
    for c in (res.get("cpp_bench") or {}).get("cases", []):
        if (c["m"], c["n"], c["mode"], c["sequence"]) == (9, 7, "range_space", "random"):
            suffix = "_svd" if c.get("decomposition") == "svd" else ""
            g["median_filter_us_random_9x7" + suffix] = {
                "value": c["median_call_us"], "goal": GOALS["median_filter_us_random_9x7"], "op": "<=",
                "met": c["median_call_us"] <= GOALS["median_filter_us_random_9x7"]}
    for name in GOAL_SEQUENCES:
        sq = res["sequences"].get(name)
        if sq is None:
            continue
        sv = sq["solvers"]
        for solver, key in (("daqp", "qp_speedup_vs_daqp"), ("osqp", "qp_speedup_vs_osqp")):
            if solver in sv:
                r = sv[solver]["ratio_to_builtin_setup_solve"]
                g[f"{key}_setup_solve_{name}"] = {"value": r, "goal": GOALS[key], "op": ">=", "met": r >= GOALS[key]}
        for solver in ("quadprog", "daqp"):
            if solver in sv:
                d = sv[solver]
                worst = d["max_diff"] if d["not_compared"] == 0 else math.inf
                g[f"qp_max_diff_vs_{solver}_{name}"] = {
                    "value": worst, "goal": GOALS["qp_agreement"], "op": "<=", "met": worst <= GOALS["qp_agreement"],
                    **({"note": f"{d['not_compared']} QPs not solved by both"} if d["not_compared"] else {})}
    for ctl_key, suffix in (("controller", ""), ("controller_svd", "_svd")):
        ctl = res.get(ctl_key) or {}
        for key, fld, goal in (("controller_step_median_us_cpp", "cpp_step_us", "controller_step_us_cpp"),
                               ("controller_step_median_us_python", "python_step_us", "controller_step_us_python")):
            if fld in ctl:
                v = ctl[fld]["median"]
                g[key + suffix] = {"value": v, "goal": GOALS[goal], "op": "<=", "met": v <= GOALS[goal]}
    # The strict step (the controller's default) against the first-order step, same states, same run.
    r = (res.get("controller_strict") or {}).get("ratio")
    if r is not None and math.isfinite(r):
        g["controller_step_strict_over_first_order"] = {"value": r, "goal": GOALS["controller_step_strict_ratio"],
                                                        "op": "<=", "met": r <= GOALS["controller_step_strict_ratio"]}
    if res["sequences"] or res.get("cpp_bench", {}).get("cases"):
        g["zero_heap_allocations"] = {"value": None, "met": None,
                                      "note": "not measurable from Python; see the C++ no-allocation tests (tests/cpp; "
                                              "the controller step: test_robot_controller, StepAllocatesNothingAndPrintsItsTime)"}
    return g


# ---------------------------------------------------------------------- formatting
def _f(v, fmt=".2f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, fmt)


def format_bench(res: Dict[str, Any], markdown: bool = True, command: str = "") -> str:
    L: List[str] = []
    hdr = ["solver", "timer", "solve median µs", "solve p99 µs", "ratio to built-in", "setup+solve median µs",
           "setup+solve ratio", "solved", f"disagree > {AGREEMENT_TOL:g}", "max |x − x_builtin|"]
    if markdown:
        L.append("# rangeguard bench: built-in QP solver vs OSQP, ProxQP, quadprog, DAQP\n")
        if command:
            L.append(f"Reproduce: `{command}`\n")
        L.append(f"Machine: {res['machine']['platform']}, {res['machine']['cpus']} CPUs. "
                 f"{'Quick mode. ' if res['quick'] else ''}Per-QP times are medians over the sequence"
                 + (f" (each QP timed {res['repeat']}× and its median taken)" if res["repeat"] > 1 else "")
                 + f"; the solvers take turns on blocks of {TIMING_BLOCK} QPs.\n")
    for name, sq in res["sequences"].items():
        rows = []
        for s, d in sq["solvers"].items():
            rows.append([s, d["timer"], _f(d["solve_median_us"]), _f(d["solve_p99_us"]), _f(d["ratio_to_builtin"], ".1f"),
                         _f(d["setup_solve_median_us"]), _f(d["ratio_to_builtin_setup_solve"], ".1f"),
                         f"{d['solved']}/{d['qps']}", str(d["disagreements"]) + (f" (+{d['not_compared']} unsolved)" if d["not_compared"] else ""),
                         _f(d["max_diff"], ".1e")])
        ft = sq["filter_total_us"]
        title = f"{name} — {sq['description']}; {sq['size']}"
        foot = (f"End-to-end SafetyFilter call (decomposition + assembly + QP, timed inside C++, replayed over the "
                f"sequence): median {_f(ft['median'])} µs, p99 {_f(ft['p99'])} µs, max {_f(ft['max'])} µs; of which "
                f"decomposition + assembly median {_f(ft['decomposition_median'])} µs, QP median {_f(ft['solve_median'])} µs")
        fs = sq.get("filter_total_us_svd")
        if fs:
            foot += (f". With RankSettings.decomposition = Svd: median {_f(fs['median'])} µs, p99 {_f(fs['p99'])} µs, "
                     f"max {_f(fs['max'])} µs; SVD + assembly median {_f(fs['decomposition_median'])} µs")
        if markdown:
            L.append(f"## {title}\n")
            L.append("| " + " | ".join(_md(h) for h in hdr) + " |")
            L.append("|" + "---|" * len(hdr))
            L += ["| " + " | ".join(_md(c) for c in r) + " |" for r in rows]
            L.append("")
            L.append(foot + "\n")
        else:
            L.append(title)
            widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(hdr)]
            L.append("  " + "  ".join(h.ljust(w) for h, w in zip(hdr, widths)))
            L += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
            L.append("  " + foot)
            L.append("")
    cpp = res.get("cpp_bench") or {}
    if cpp.get("cases"):
        head = (f"C++ timing loop in the extension (rangeguard._timing.time_filter_calls, {cpp['calls']} calls per case): "
                "one SafetyFilter::filter call, smooth and random J sequences, wall + sphere + |qdot| <= 0.5; "
                "the Google Benchmark binary bench_filter runs the same cases")
        rows = [[str(c["m"]), str(c["n"]), str(c["mode"]), c.get("decomposition", "qr"), c["sequence"],
                 _f(c["median_call_us"]), _f(c["p99_call_us"]), _f(c["max_call_us"]), _f(c["loop_us_per_call"], ".3f"),
                 str(c["failures"])] for c in cpp["cases"]]
        h2 = ["m", "n", "mode", "decomposition", "J sequence", "median_call_us", "p99_call_us", "max_call_us",
              "loop µs/call", "failures"]
        if markdown:
            L.append("## End-to-end filter call (C++ timing loop)\n")
            L.append(head + "\n")
            L.append("| " + " | ".join(h2) + " |")
            L.append("|" + "---|" * len(h2))
            L += ["| " + " | ".join(r) + " |" for r in rows]
            L.append("")
        else:
            L.append(head)
            L += ["  " + "  ".join(r) for r in rows]
            L.append("")
    else:
        L.append(f"C++ timing loop: {cpp.get('error', 'not run')}; end-to-end numbers above are the fallback "
                 "(the filter's own total_time_us).\n")
    for ctl_key in ("controller", "controller_svd"):
        L += _format_controller(res.get(ctl_key) or {}, markdown)
    L += _format_strict(res.get("controller_strict") or {}, markdown)
    L.append("## Goals\n" if markdown else "Goals: goal, measured, met")
    grows = []
    for k, v in res["goals"].items():
        met = {True: "yes", False: "NO", None: "not measured here"}[v["met"]]
        goal = f"{v.get('op', '')} {v['goal']:g}".strip() if "goal" in v else "0"
        val = "–" if v["value"] is None else f"{v['value']:.3g}"
        grows.append([k, goal, val, met + (f" ({v['note']})" if "note" in v else "")])
    gh = ["goal", "target", "measured", "met"]
    if markdown:
        L.append("| " + " | ".join(gh) + " |")
        L.append("|" + "---|" * len(gh))
        L += ["| " + " | ".join(_md(c) for c in r) + " |" for r in grows]
    elif grows:
        widths = [max(len(h), *(len(r[i]) for r in grows)) for i, h in enumerate(gh)]
        L.append("  " + "  ".join(h.ljust(w) for h, w in zip(gh, widths)))
        L += ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in grows]
    L.append("")
    L.append(f"End-to-end source: {res['end_to_end_source']}. Total bench time {res['wall_time_s']:.1f} s.")
    return "\n".join(L) + "\n"


def _format_strict(st: Dict[str, Any], markdown: bool) -> List[str]:
    """The strict-step comparison of format_bench (nothing when it was not timed)."""
    if "strict_step_us" not in st:
        return []
    head = (f"Strict step against the first-order step ({st['case']}; {st['steps']} states, C++ time_steps in "
            f"alternating blocks of {st['block']}, {st['rounds']} rounds): ratio of medians {st['ratio']:.2f}; "
            f"{100 * st['strict_no_kinematics_share']:.0f}% of the strict steps needed no kinematics, "
            f"{100 * st['strict_resolve_share']:.0f}% a re-solve")
    rows = [["first-order step (strict.enabled = false)", st["first_order_step_us"]],
            ["strict step (the default)", st["strict_step_us"]]]
    L = ["## Strict step (docs/strict.md)", "", head, ""] if markdown else [head]
    if markdown:
        L += ["| step | median µs | p99 µs | max µs |", "|---|---|---|---|"]
        L += [f"| {n} | {_f(v['median'])} | {_f(v['p99'])} | {_f(v['max'])} |" for n, v in rows]
    else:
        L += [f"  {n}: median {_f(v['median'])} µs, p99 {_f(v['p99'])}, max {_f(v['max'])}" for n, v in rows]
    L.append("")
    return L


def _format_controller(ctl: Dict[str, Any], markdown: bool) -> List[str]:
    """The controller-step table of format_bench (nothing when the step was not timed)."""
    L: List[str] = []
    if "cpp_step_us" not in ctl:
        return L
    dec = ctl.get("decomposition", "qr")
    head = (f"Whole control step (SafeVelocityController.step: kinematics, tasks, link spheres, barriers, filter), "
            f"{ctl['case']}; m = {ctl['task_dim']}, {ctl['n_active']} joints, {ctl['configuration_rows']} "
            f"configuration rows; {ctl['steps']} states of the closed loop, {ctl['failures']} failed steps; "
            f"range basis: {dec}; method: proposed")
    rows = [["C++ step (time_steps, total_time_us)", ctl["cpp_step_us"]],
            ["  of which the filter alone (its total_time_us)", ctl["cpp_filter_us"]],
            ["  of which kinematics + tasks + link points + nominal", ctl["cpp_kinematics_us"]],
            ["Python controller.step(q, x_d, xdot_d) (perf_counter)", ctl["python_step_us"]]]
    rows = [[r[0], _f(r[1]["median"]), _f(r[1]["p99"]), _f(r[1]["max"])] for r in rows]
    h3 = ["call", "median µs", "p99 µs", "max µs"]
    if markdown:
        L.append(f"## Whole controller step (robot layer + filter), decomposition {dec}\n")
        L.append(head + "\n")
        L.append("| " + " | ".join(h3) + " |")
        L.append("|" + "---|" * len(h3))
        L += ["| " + " | ".join(_md(c) for c in r) + " |" for r in rows]
        L.append("")
    else:
        L.append(head)
        L += ["  " + "  ".join(r) for r in rows]
        L.append("")
    return L


def _md(text: str) -> str:
    return str(text).replace("|", "\\|")


def _json_ready(obj):
    from rangeguard.experiments.stress import _json_ready as jr

    return jr(obj)


def bench_summary(out_dir, quick: bool) -> Dict[str, Any]:
    """Run the benchmark (quick: 300 steps per trajectory, stress every 4th sample), write
    bench.md and bench.json to out_dir, return the JSON-ready dict."""
    res = compute_bench(quick=quick)
    cmd = "rangeguard bench" + (" --quick" if quick else "") + f" --out {out_dir}"
    _write(res, Path(out_dir), cmd)
    return _json_ready(res)


def _write(res: Dict[str, Any], out: Path, command: str) -> Dict[str, str]:
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "bench.md", out / "bench.json"
    md.write_text(format_bench(res, markdown=True, command=command))
    js.write_text(json.dumps(_json_ready(res), indent=1))
    return {"markdown": str(md), "json": str(js)}


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results", help="output folder for bench.md/bench.json (default results/)")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK_STEPS} steps per trajectory and every {QUICK_STRESS_STRIDE}th stress sample")
    parser.add_argument("--steps", type=int, default=None, help="steps per trajectory (default: the full scenario)")
    parser.add_argument("--sequences", default=",".join(SEQUENCE_NAMES),
                        help="comma-separated subset of " + ",".join(SEQUENCE_NAMES))
    parser.add_argument("--solvers", default=",".join(SOLVER_NAMES), help="comma-separated subset of " + ",".join(SOLVER_NAMES))
    parser.add_argument("--qdot-limit", type=float, default=0.5,
                        help="joint-rate limit added to scenarios without one, rad/s (default 0.5; 0 = none)")
    parser.add_argument("--repeat", type=int, default=1, help="time every QP this many times, take the median (default 1)")
    parser.add_argument("--no-cpp", action="store_true", help="do not run the C++ end-to-end filter timing loop")
    parser.add_argument("--progress", action="store_true", help="print progress to stdout")
    parser.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")


def run_bench(args: argparse.Namespace) -> int:
    seqs = [s.strip() for s in args.sequences.split(",") if s.strip()]
    bad = [s for s in seqs if s not in SEQUENCE_NAMES]
    if bad:
        raise ValueError(f"unknown sequences {bad}; choose from {SEQUENCE_NAMES}")
    solvers = [s.strip() for s in args.solvers.split(",") if s.strip()]
    bad = [s for s in solvers if s not in SOLVER_NAMES]
    if bad:
        raise ValueError(f"unknown solvers {bad}; choose from {SOLVER_NAMES}")
    if args.repeat < 1:
        raise ValueError("--repeat must be >= 1")
    if not seqs or not solvers:
        raise ValueError("--sequences and --solvers need at least one name each")
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    if not (math.isfinite(args.qdot_limit) and args.qdot_limit >= 0):
        raise ValueError(f"--qdot-limit must be a finite number >= 0 rad/s (0 = none), got {args.qdot_limit:g}")
    res = compute_bench(quick=args.quick, sequences=seqs, solvers=solvers, qdot_limit=args.qdot_limit,
                        repeat=args.repeat, steps=args.steps, run_cpp=not args.no_cpp,
                        progress=args.progress and not args.json)
    parts = ["rangeguard bench"]
    if args.quick:
        parts.append("--quick")
    if args.steps:
        parts.append(f"--steps {args.steps}")
    if seqs != SEQUENCE_NAMES:
        parts.append(f"--sequences {','.join(seqs)}")
    if solvers != SOLVER_NAMES:
        parts.append(f"--solvers {','.join(solvers)}")
    if args.qdot_limit != 0.5:
        parts.append(f"--qdot-limit {args.qdot_limit:g}")
    if args.repeat != 1:
        parts.append(f"--repeat {args.repeat}")
    if args.no_cpp:
        parts.append("--no-cpp")
    parts.append(f"--out {args.out}")
    files = _write(res, Path(args.out), " ".join(parts))
    if args.json:
        print(json.dumps(_json_ready(res), indent=1))
        return 0
    print(format_bench(res, markdown=False))
    print("files: " + ", ".join(files.values()))
    return 0
