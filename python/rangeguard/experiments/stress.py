"""Near-singularity stress test: task space vs joint space (paper IV-F, Table II).

The stress trajectory (``scenarios/stress.json``)
-------------------------------------------------
A Panda joint path q(t), 12.0 s sampled at Δt = 0.005 s (2400 samples, t_k = k Δt,
k = 0..2399), that stretches the elbow almost to its singular angle twice.

*Which singularity.* With the forearm unrolled (q5 = 0) the joint-2 pivot, the elbow (joint-4)
pivot and the wrist (joint-6) pivot all lie in the arm's plane, and joints 2, 4, 6 act there as
a planar 3R chain. A planar 3R chain loses rank when its three pivots are collinear, whatever the
end point; for the Panda's URDF offsets (0.0825 m at the elbow, 0.316 m and 0.384 m links) that
happens at ``q4 = −q4_s`` with ``q4_s = atan(0.0825/0.384) + atan(0.0825/0.316) = 0.467002 rad``
(the stretched elbow). There rank J = 5 for every q1, q2, q3, q6, q7 (checked numerically:
σ₆ ≈ 3e-10 at random such postures), and close to it σ_min(J) ≈ 0.142 |q4 + q4_s| (q5 = 0).

*The path.* Waypoints joined by minimum-jerk rest-to-rest segments (q, q̇, q̈ continuous, peak
joint speed 0.41 rad/s). Waypoints 1 (t = 4 s) and 3 (t = 10 s) stop 3.5e-4 rad and 7e-4 rad
short of the stretched elbow (q5 = 0): σ_min(J) reaches ≈ 5.0e-5 and ≈ 1.0e-4 there, approached
smoothly (σ_min ∝ the remaining joint distance, which shrinks like τ³ on the last stretch).

*The nominal.* u_nom(t) = J(q) q̇_path(t) + probe(t): the path's own task velocity plus a small
task velocity whose six components are sinusoids of different periods, so that near the
singularity the nominal asks for motion along the direction the arm is losing. Realizing it
would need |J† u_nom| ≈ |u₆ᵀ probe| / σ_min ≫ 0.5 rad/s, so the joint-rate rows become active
exactly where the conditioning is worst. The QPs are evaluated open loop along the path: both
formulations see the same (q, J, x, u_nom) at every sample.

The QPs (W = I₆, |q̇_i| ≤ 0.5 rad/s, no barriers: the paper's Table II setup)
-----------------------------------------------------------------------------
* task space, ``range_space`` mode (what :class:`rangeguard.SafetyFilter` solves):
  variable z ∈ R^r, u = U_r z, H = U_rᵀ W U_r = I, rows −q̇_lim ≤ V_r Σ_r⁻¹ z ≤ q̇_lim;
* task space, the paper's literal form (9)+(11) (mode ``nullspace_pair``): variable u ∈ R⁶,
  H = W = I, rows ±Nᵀu ≤ 0 (none while rank J = 6 = m) and −q̇_lim ≤ J† u ≤ q̇_lim;
* joint space (paper 37, :class:`rangeguard.JointSpaceFilter`, no regularization): variable
  q̇ ∈ R⁷, H = JᵀWJ (rank ≤ 6: singular for every sample), g = −JᵀW u_nom, rows −q̇_lim ≤ q̇ ≤ q̇_lim.

All are built by the filters' ``build_problem`` (½xᵀHx + gᵀx form: the paper's "2W" and
"2JᵀWJ" are 2H; the condition numbers are the same).

Accuracy reference
------------------
A solution x is an *accuracy failure* when its constraint violation or its optimality gap
f(x) − f* exceeds ``accuracy_tolerance`` = 1e-4 (absolute; f = ½xᵀHx + gᵀx, violation in the
rows' units, rad/s). f* comes from high-accuracy references:

* task space (H = I, strictly convex): quadprog (Goldfarb–Idnani, exact active set) and ProxQP
  at eps_abs = 1e-12; the solution is unique, so the solution error ‖x − x_ref‖ is reported too;
* joint space (H singular, the solution q̇* is not unique, but u* = J q̇* and f* are): quadprog on
  the regularized problem H + λI, λ = 1e-10, whose exact solution x_λ satisfies
  f* ≤ f(x_λ) ≤ f* + ½ λ ‖q̇*‖² ≤ f* + 9e-11 (|q̇_i| ≤ 0.5, n = 7), and ProxQP at 1e-12 on the
  unregularized problem. f* = the smaller objective among the references whose violation is
  ≤ 1e-9; the references' disagreement is reported as a check.

Outputs (``rangeguard table2``): table2.md, table2.csv (one row per sample), table2.png (σ_min(J)
and OSQP iterations over time), table2.json (summary) and table2_config.json (the scenario used).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

__all__ = [
    "PAPER_TABLE2",
    "StressSpec",
    "StressSamples",
    "load_stress_spec",
    "elbow_singular_angle",
    "generate_samples",
    "build_problems",
    "hessian_condition",
    "accuracy_check",
    "compute_table2",
    "format_table2",
    "write_table2",
    "table2_summary",
    "add_table2_arguments",
    "run_table2",
]

#: The paper's Table II (and the text of IV-F), for side-by-side printing.
PAPER_TABLE2: Dict[str, Any] = {
    "robot_task": "Panda arm; 7 joints; 6-D pose-velocity task",
    "duration_s": 12.0,
    "dt_s": 0.005,
    "samples": 2400,
    "min_sigma_min": 5.7e-5,
    "max_cond_JtJ": 1.16e9,
    "qp_setup": "W = I6, |qdot_i| <= 0.5, OSQP tolerance 1e-6, no joint-space regularization",
    "task_cond_H": 1.0,
    "task_osqp_peak_iterations": 100,
    "task_solved": "2500/2500",
    "joint_median_cond_H": 3.12e16,
    "joint_osqp_peak_iterations": 375,
    "joint_solved": "2500/2500",
    "additional_trials": "about 5% joint-space QP accuracy failures near singularity",
}

_REG_LAMBDA = 1e-10  # regularization of the joint-space reference solve (see module docstring)
_REF_FEAS = 1e-9  # a reference point counts only if its violation is below this


# ---------------------------------------------------------------------- specification
def elbow_singular_angle() -> float:
    """q4_s = atan(0.0825/0.384) + atan(0.0825/0.316) (rad): at q4 = −q4_s, q5 = 0 the Panda's
    joint-2, joint-4 and joint-6 pivots are collinear and rank J drops to 5."""
    return math.atan2(0.0825, 0.384) + math.atan2(0.0825, 0.316)


@dataclass
class StressSpec:
    """The stress trajectory and QP setup of ``scenarios/stress.json`` (see module docstring)."""

    name: str
    robot: Dict[str, Any]
    frame: str
    reference_waypoint: int
    dt: float
    duration: float
    joint_velocity_limit: np.ndarray  # (n,), rad/s
    weight: Optional[np.ndarray]  # (m, m) or None = I
    waypoint_times: np.ndarray  # (K,), s
    waypoints: np.ndarray  # (K, n), rad
    probe_amplitude: np.ndarray  # (6,)
    probe_period: np.ndarray  # (6,), s
    probe_phase: np.ndarray  # (6,), rad
    osqp: Dict[str, float]
    accuracy_tolerance: float
    path: Optional[str] = None
    raw: Dict[str, Any] = field(default_factory=dict)

    @property
    def samples(self) -> int:
        """Number of samples N = duration / Δt (t_k = k Δt, k = 0..N−1)."""
        return int(round(self.duration / self.dt))

    @property
    def n(self) -> int:
        return int(self.waypoints.shape[1])

    def joint_path(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q(t), q̇(t)) of the minimum-jerk rest-to-rest path through the waypoints."""
        T, Q = self.waypoint_times, self.waypoints
        t = float(min(max(t, T[0]), T[-1]))
        i = int(min(np.searchsorted(T, t, side="right") - 1, len(T) - 2))
        h = T[i + 1] - T[i]
        tau = (t - T[i]) / h
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        sd = 30.0 * tau**2 * (1.0 - tau) ** 2 / h
        dq = Q[i + 1] - Q[i]
        return Q[i] + s * dq, sd * dq

    def probe(self, t: float) -> np.ndarray:
        """The probe task velocity (6,) at time t (m/s for the position rows, rad/s below)."""
        return self.probe_amplitude * np.sin(2.0 * np.pi * t / self.probe_period + self.probe_phase)


def _default_stress_path() -> Path:
    from rangeguard.scenarios import scenario_search_path

    for folder in scenario_search_path():
        p = folder / "stress.json"
        if p.is_file():
            return p
    raise ValueError(f"stress.json not found; searched {[str(s) for s in scenario_search_path()]}")


def load_stress_spec(path: Optional[str] = None) -> StressSpec:
    """Load the stress trajectory from ``path`` (default: stress.json on the scenario search path)."""
    p = Path(path) if path else _default_stress_path()
    with open(p) as fh:
        d = json.load(fh)
    for key in ("robot", "task", "dt", "duration", "joint_velocity_limit", "waypoints", "nominal"):
        if key not in d:
            raise ValueError(f"{p}: missing field {key!r}")
    if d.get("interpolation", "minimum_jerk") != "minimum_jerk":
        raise ValueError(f"{p}: interpolation must be 'minimum_jerk'")
    wps = d["waypoints"]
    T = np.array([float(w["t"]) for w in wps])
    Q = np.array([[float(v) for v in w["q"]] for w in wps])
    n = Q.shape[1]
    if len(wps) < 2 or np.any(np.diff(T) <= 0):
        raise ValueError(f"{p}: need >= 2 waypoints with increasing t")
    dt, duration = float(d["dt"]), float(d["duration"])
    if not (dt > 0 and duration > 0) or T[0] > 0 or T[-1] < duration - dt - 1e-12:
        raise ValueError(f"{p}: waypoints must cover [0, duration - dt] and dt, duration > 0")
    lim = d["joint_velocity_limit"]
    lim = np.full(n, float(lim)) if np.isscalar(lim) else np.asarray(lim, float)
    if lim.shape != (n,) or np.any(lim <= 0):
        raise ValueError(f"{p}: joint_velocity_limit must be a positive number or {n} of them")
    task = d["task"]
    if task.get("type") != "pose":
        raise ValueError(f"{p}: the stress task must be a 6-D pose task")
    ref = str(task.get("reference_rotation", "waypoint:0"))
    if not ref.startswith("waypoint:"):
        raise ValueError(f"{p}: reference_rotation must be 'waypoint:<index>'")
    nominal = d["nominal"]
    W = d.get("weight")
    return StressSpec(
        name=d.get("name", p.stem),
        robot=d["robot"],
        frame=task["frame"],
        reference_waypoint=int(ref.split(":", 1)[1]),
        dt=dt,
        duration=duration,
        joint_velocity_limit=lim,
        weight=None if W is None else np.asarray(W, float),
        waypoint_times=T,
        waypoints=Q,
        probe_amplitude=np.asarray(nominal["probe_amplitude"], float),
        probe_period=np.asarray(nominal["probe_period"], float),
        probe_phase=np.asarray(nominal.get("probe_phase", [0.0] * 6), float),
        osqp={k: float(v) for k, v in d.get("osqp", {"eps_abs": 1e-6, "eps_rel": 1e-6}).items()},
        accuracy_tolerance=float(d.get("accuracy_tolerance", 1e-4)),
        path=str(p),
        raw=d,
    )


# ---------------------------------------------------------------------- samples
@dataclass
class StressSamples:
    """Everything both filters see at the samples: arrays indexed by sample."""

    k: np.ndarray  # (N,) sample indices into the full 2400-sample trajectory
    t: np.ndarray  # (N,) s
    q: np.ndarray  # (N, n)
    qdot_path: np.ndarray  # (N, n)
    x: np.ndarray  # (N, 6)
    J: np.ndarray  # (N, 6, n)
    u_nom: np.ndarray  # (N, 6)
    singular_values: np.ndarray  # (N, 6), descending

    @property
    def sigma_min(self) -> np.ndarray:
        return self.singular_values[:, -1]

    @property
    def cond_JtJ(self) -> np.ndarray:
        """(σ_max/σ_min)² of J: the condition number of JᵀJ on its nonzero spectrum (= cond JJᵀ)."""
        return (self.singular_values[:, 0] / self.singular_values[:, -1]) ** 2


def make_robot_and_task(spec: StressSpec):
    from rangeguard.robot import RobotModel
    from rangeguard.tasks import PoseTask

    r = spec.robot
    robot = RobotModel(r["urdf"], joints=r.get("joints"), fixed_joint_positions=r.get("fixed_joint_positions"))
    if robot.nq != spec.n:
        raise ValueError(f"stress waypoints have {spec.n} joints, robot has {robot.nq}")
    R_ref = robot.frame_pose(spec.waypoints[spec.reference_waypoint], spec.frame).rotation
    return robot, PoseTask(spec.frame, reference_rotation=R_ref, name="ee")


def generate_samples(spec: StressSpec, stride: int = 1, max_samples: Optional[int] = None) -> StressSamples:
    """Evaluate the path, task and nominal at samples k = 0, stride, 2·stride, ... (< N)."""
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride must be an integer >= 1, got {stride}")
    if max_samples is not None and (int(max_samples) != max_samples or max_samples < 1):
        raise ValueError(f"max_samples must be an integer >= 1 (or None for all), got {max_samples}")
    robot, task = make_robot_and_task(spec)
    ks = np.arange(0, spec.samples, int(stride))
    if max_samples is not None:
        ks = ks[: int(max_samples)]
    N, n = len(ks), spec.n
    out = StressSamples(ks, ks * spec.dt, np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, 6)),
                        np.zeros((N, 6, n)), np.zeros((N, 6)), np.zeros((N, 6)))
    for i, k in enumerate(ks):
        t = k * spec.dt
        q, qd = spec.joint_path(t)
        x, J = task.evaluate(robot, q)
        out.q[i], out.qdot_path[i], out.x[i], out.J[i] = q, qd, x, J
        out.u_nom[i] = J @ qd + spec.probe(t)
        out.singular_values[i] = np.linalg.svd(J, compute_uv=False)
    return out


# ---------------------------------------------------------------------- QPs
FORMULATIONS = {
    "task_range": "task space, range_space mode (variable z, u = U_r z): what SafetyFilter solves",
    "task_literal": "task space, the paper's literal form (variable u, rows ±N'u <= 0 and J^+ u): mode nullspace_pair",
    "joint": "joint space, paper eq. 37 (variable qdot, H = J'WJ), no regularization",
}


def make_filters(spec: StressSpec):
    """{formulation: filter} with W, q̇ limits and Δt of the spec and no barriers. The task-space filters
    build U_r from the SVD, as the paper does (eqs. 19-22), not from the default QR: Table II's
    rounding-level columns (violations, gaps, OSQP's errors) depend on the basis the QP is written in."""
    import rangeguard as rg

    common = dict(task_dim=6, joint_dim=spec.n, weight=spec.weight, joint_velocity_limit=spec.joint_velocity_limit,
                  dt=spec.dt)
    svd = rg.RankSettings(decomposition=rg.Decomposition.Svd)
    return {
        "task_range": rg.SafetyFilter(rg.SafetyFilterSettings(mode=rg.FeasibilityMode.RangeSpace, rank=svd, **common)),
        "task_literal": rg.SafetyFilter(rg.SafetyFilterSettings(mode=rg.FeasibilityMode.NullspacePair, rank=svd,
                                                                **common)),
        "joint": rg.JointSpaceFilter(rg.JointSpaceFilterSettings(regularization=0.0, **common)),
    }


def build_problems(spec: StressSpec, samples: StressSamples) -> Dict[str, list]:
    """{formulation: [QpProblem per sample]} built by the filters' build_problem."""
    filters = make_filters(spec)
    out: Dict[str, list] = {k: [] for k in filters}
    for i in range(len(samples.t)):
        for key, f in filters.items():
            out[key].append(f.build_problem(samples.J[i], samples.x[i], samples.u_nom[i]))
    return out


def hessian_condition(H: np.ndarray) -> float:
    """2-norm condition number σ_max/σ_min of H (inf when σ_min is exactly 0), as numpy computes it."""
    s = np.linalg.svd(np.asarray(H, float), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


def _objective(H, g, x) -> float:
    return float(0.5 * x @ H @ x + g @ x)


def _violation(problem, x) -> float:
    from rangeguard.reference_solvers import kkt_residuals

    if x is None or not np.all(np.isfinite(x)):
        return math.inf
    return float(kkt_residuals(problem, x)["primal_violation"])


def reference_solution(problem, singular: bool) -> Dict[str, Any]:
    """High-accuracy reference (see module docstring): {'x', 'objective', 'sources', 'spread'}."""
    from rangeguard.reference_solvers import problem_arrays, solve_proxqp, solve_quadprog

    H, g, A_eq, b_eq, C, l, u = problem_arrays(problem)
    cands = []
    Hq = H + _REG_LAMBDA * np.eye(len(g)) if singular else H
    rq = solve_quadprog((Hq, g, A_eq, b_eq, C, l, u))
    if rq.solved:
        cands.append(("quadprog_reg" if singular else "quadprog", rq.x))
    rp = solve_proxqp((H, g, A_eq, b_eq, C, l, u), eps_abs=1e-12, eps_rel=0.0, max_iter=100000)
    if rp.solved or np.all(np.isfinite(rp.x)):
        cands.append(("proxqp_1e-12", rp.x))
    scored = [(name, x, _objective(H, g, x), _violation(problem, x)) for name, x in cands]
    good = [c for c in scored if c[3] <= _REF_FEAS]
    if not good:
        return {"x": None, "objective": math.nan, "sources": [], "spread": math.nan}
    best = min(good, key=lambda c: c[2])
    spread = max(c[2] for c in good) - min(c[2] for c in good)
    return {"x": best[1], "objective": best[2], "source": best[0], "sources": [c[0] for c in good],
            "spread": float(spread)}


def accuracy_check(problem, x, reference: Dict[str, Any], tolerance: float) -> Dict[str, float]:
    """{'violation', 'gap', 'failure'} of a solution x against a reference objective."""
    from rangeguard.reference_solvers import problem_arrays

    H, g = problem_arrays(problem)[:2]
    viol = _violation(problem, x)
    if not math.isfinite(viol):
        return {"violation": math.inf, "gap": math.inf, "failure": True}
    gap = _objective(H, g, x) - reference["objective"]
    return {"violation": viol, "gap": float(gap), "failure": bool(viol > tolerance or abs(gap) > tolerance)}


#: which solvers run on which formulation (the references run separately)
SOLVERS_FOR = {
    "task_range": ("osqp", "builtin"),
    "task_literal": ("osqp", "builtin"),
    "joint": ("osqp", "builtin", "proxqp", "quadprog", "daqp"),
}


def _run_solver(name: str, problem, spec: StressSpec):
    from rangeguard import reference_solvers as rs

    if name == "osqp":
        return rs.solve_osqp(problem, **spec.osqp)
    return rs.SOLVERS[name](problem)


def compute_table2(spec: StressSpec, stride: int = 1, max_samples: Optional[int] = None,
                   progress: bool = False) -> Dict[str, Any]:
    """Every number of Table II, plus per-sample arrays (key 'per_sample')."""
    t_start = time.perf_counter()
    S = generate_samples(spec, stride=stride, max_samples=max_samples)
    problems = build_problems(spec, S)
    N = len(S.t)
    tol = spec.accuracy_tolerance
    per: Dict[str, Dict[str, np.ndarray]] = {}
    summary_f: Dict[str, Any] = {}
    iterator = range(N)
    if progress:
        try:
            from tqdm import tqdm

            iterator = tqdm(iterator, desc="table2", unit="sample")
        except ImportError:  # pragma: no cover
            pass
    arrays = {f: {"cond_H": np.zeros(N), "n_var": np.zeros(N, int), "ref_spread": np.zeros(N),
                  "ref_objective": np.zeros(N), "active_rows": np.zeros(N, int)} for f in problems}
    for f in problems:
        for s in SOLVERS_FOR[f]:
            for key in ("iterations", "violation", "gap", "x_error", "time_us"):
                arrays[f][f"{s}_{key}"] = np.zeros(N)
            arrays[f][f"{s}_solved"] = np.zeros(N, bool)
            arrays[f][f"{s}_failure"] = np.zeros(N, bool)
            arrays[f][f"{s}_status"] = np.empty(N, dtype=object)
    for i in iterator:
        for f, plist in problems.items():
            P = plist[i]
            A = arrays[f]
            A["cond_H"][i] = hessian_condition(P.H)
            A["n_var"][i] = P.num_variables
            ref = reference_solution(P, singular=(f == "joint"))
            A["ref_spread"][i] = ref["spread"]
            A["ref_objective"][i] = ref["objective"]
            if ref["x"] is not None and P.num_inequalities:
                cx = np.asarray(P.C) @ ref["x"]
                A["active_rows"][i] = int(np.sum((cx >= np.asarray(P.u) - 1e-7) | (cx <= np.asarray(P.l) + 1e-7)))
            for s in SOLVERS_FOR[f]:
                r = _run_solver(s, P, spec)
                acc = accuracy_check(P, r.x if r.solved else None, ref, tol) if r.solved else \
                    {"violation": math.inf, "gap": math.inf, "failure": True}
                A[f"{s}_iterations"][i] = r.iterations
                A[f"{s}_solved"][i] = r.solved
                A[f"{s}_status"][i] = r.status
                A[f"{s}_violation"][i] = acc["violation"]
                A[f"{s}_gap"][i] = acc["gap"]
                A[f"{s}_failure"][i] = acc["failure"]
                A[f"{s}_time_us"][i] = r.time_us
                if f == "joint":  # q̇* is not unique; u* = J q̇* is: compare executed task velocities
                    err = (np.linalg.norm(S.J[i] @ (r.x - ref["x"])) if r.solved and ref["x"] is not None
                           else math.inf)
                else:
                    err = np.linalg.norm(r.x - ref["x"]) if r.solved and ref["x"] is not None else math.inf
                A[f"{s}_x_error"][i] = err
    for f, A in arrays.items():
        fs: Dict[str, Any] = {
            "description": FORMULATIONS[f],
            "n_var": int(np.max(A["n_var"])),
            "cond_H_median": float(np.median(A["cond_H"])),
            "cond_H_max": float(np.max(A["cond_H"])),
            "cond_H_inf_count": int(np.sum(~np.isfinite(A["cond_H"]))),
            "reference_max_spread": float(np.nanmax(A["ref_spread"])),
            "reference_missing": int(np.sum(~np.isfinite(A["ref_objective"]))),
            "samples_with_active_rows": int(np.sum(A["active_rows"] > 0)),
            "solvers": {},
        }
        for s in SOLVERS_FOR[f]:
            solved = A[f"{s}_solved"]
            it = A[f"{s}_iterations"]
            statuses: Dict[str, int] = {}
            for st in A[f"{s}_status"]:
                statuses[str(st)] = statuses.get(str(st), 0) + 1
            fin = solved & np.isfinite(A[f"{s}_gap"])
            fs["solvers"][s] = {
                "solved": int(np.sum(solved)),
                "samples": N,
                "statuses": statuses,
                "iterations_median": float(np.median(it[solved])) if solved.any() else math.nan,
                "iterations_peak": int(np.max(it[solved])) if solved.any() else 0,
                "accuracy_failures": int(np.sum(A[f"{s}_failure"] & solved)),
                "accuracy_failure_rate": float(np.sum(A[f"{s}_failure"] & solved) / max(1, int(np.sum(solved)))),
                "max_violation": float(np.max(A[f"{s}_violation"][fin])) if fin.any() else math.nan,
                "max_abs_gap": float(np.max(np.abs(A[f"{s}_gap"][fin]))) if fin.any() else math.nan,
                "max_solution_error": float(np.max(A[f"{s}_x_error"][fin])) if fin.any() else math.nan,
                "solution_error_above_tolerance": int(np.sum(solved & (A[f"{s}_x_error"] > tol))),
                "solution_error_kind": "|J (qdot - qdot_ref)| (executed task velocity)" if f == "joint"
                else "|x - x_ref|",
                "median_time_us": float(np.median(A[f"{s}_time_us"])),
            }
        summary_f[f] = fs
        per[f] = A
    result = {
        "scenario": spec.path,
        "samples": N,
        "stride": int(stride),
        "full_trajectory_samples": spec.samples,
        "dt": spec.dt,
        "duration": spec.duration,
        "sampled_duration": float(N * stride * spec.dt),
        "min_sigma_min": float(S.sigma_min.min()),
        "argmin_sigma_min_t": float(S.t[int(np.argmin(S.sigma_min))]),
        "max_cond_JtJ": float(S.cond_JtJ.max()),
        "median_sigma_min": float(np.median(S.sigma_min)),
        "samples_sigma_below_1e-3": int(np.sum(S.sigma_min < 1e-3)),
        "samples_sigma_below_1e-4": int(np.sum(S.sigma_min < 1e-4)),
        "rank_J_min": int(np.min(np.sum(S.singular_values > 1e-8 * S.singular_values[:, :1], axis=1))),
        "max_path_joint_speed": float(np.max(np.abs(S.qdot_path))),
        "joint_velocity_limit": spec.joint_velocity_limit.tolist(),
        "osqp_settings": dict(spec.osqp),
        "accuracy_tolerance": tol,
        "reference": {"task": "quadprog (exact) and ProxQP eps_abs=1e-12; f* = best feasible",
                      "joint": f"quadprog on H + {_REG_LAMBDA:g} I (f within 9e-11 of f*) and ProxQP eps_abs=1e-12 on H"},
        "formulations": summary_f,
        "wall_time_s": time.perf_counter() - t_start,
        "paper": PAPER_TABLE2,
    }
    result["per_sample"] = {"t": S.t, "sigma_min": S.sigma_min, "cond_JtJ": S.cond_JtJ, "arrays": per}
    return result


# ---------------------------------------------------------------------- reporting
def _e(v: float, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return f"{v:.{digits}e}"


def _md(text: str) -> str:
    """Escape '|' inside a Markdown table cell."""
    return str(text).replace("|", "\\|")


def _g(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:g}"


def _solver_line(s: Dict[str, Any]) -> str:
    return (f"{s['solved']}/{s['samples']} solved; iterations median {_g(s['iterations_median'])}, "
            f"peak {s['iterations_peak']}; accuracy failures {s['accuracy_failures']}")


def table2_rows(res: Dict[str, Any]) -> List[tuple]:
    """(item, paper, this run) rows of the side-by-side table."""
    P = res["paper"]
    F = res["formulations"]
    tr, tl, jt = F["task_range"], F["task_literal"], F["joint"]
    lim = res["joint_velocity_limit"][0]
    run_desc = (f"{res['samples']} samples over {res['sampled_duration']:.1f} s, dt = {res['dt']:g} s"
                + (f" (every {res['stride']}th of {res['full_trajectory_samples']})" if res["stride"] > 1 else ""))
    rows = [
        ("Robot/task", P["robot_task"], "Panda (pybullet_data URDF, Pinocchio); 7 joints; 6-D pose task at panda_grasptarget"),
        ("Stress trajectory", f"{P['duration_s']} s, dt = {P['dt_s']} s, {P['samples']} samples", run_desc),
        ("Singularity level", f"min σ_min(J) = {_e(P['min_sigma_min'])}; max cond(JᵀJ) = {_e(P['max_cond_JtJ'])}",
         f"min σ_min(J) = {_e(res['min_sigma_min'])} (t = {res['argmin_sigma_min_t']:.3f} s); "
         f"max cond(JᵀJ) = {_e(res['max_cond_JtJ'])} [(σ_max/σ_min)²]"),
        ("QP setup", P["qp_setup"],
         f"W = I6, |q̇_i| ≤ {lim:g} rad/s, OSQP eps_abs = eps_rel = {res['osqp_settings'].get('eps_abs', 1e-6):g} "
         f"(else default), no regularization, no barriers"),
        ("Task space result", f"cond(2W) = 1; peak {P['task_osqp_peak_iterations']} OSQP iterations; {P['task_solved']} solved",
         f"range_space: cond(H) = {tr['cond_H_max']:.3g} (max); OSQP {_solver_line(tr['solvers']['osqp'])}; "
         f"built-in {_solver_line(tr['solvers']['builtin'])}. Literal form (u, J†u rows): cond(H) = "
         f"{tl['cond_H_max']:.3g}; OSQP {_solver_line(tl['solvers']['osqp'])}"),
        ("Joint space result",
         f"median cond(2JᵀWJ) = {_e(P['joint_median_cond_H'])}; peak {P['joint_osqp_peak_iterations']} OSQP iterations; {P['joint_solved']} solved",
         f"median cond(JᵀWJ) = {_e(jt['cond_H_median'])} (max {_e(jt['cond_H_max'])}"
         + (f", {jt['cond_H_inf_count']} exactly singular" if jt["cond_H_inf_count"] else "") + "); "
         f"OSQP {_solver_line(jt['solvers']['osqp'])}; built-in: "
         + ", ".join(f"{k} × {v}" for k, v in jt["solvers"]["builtin"]["statuses"].items())),
        ("Accuracy failures (> 1e-4)", P["additional_trials"],
         f"joint space OSQP {jt['solvers']['osqp']['accuracy_failures']}/{jt['solvers']['osqp']['solved']} "
         f"({100 * jt['solvers']['osqp']['accuracy_failure_rate']:.1f}%); task space OSQP "
         f"{tr['solvers']['osqp']['accuracy_failures']}/{tr['solvers']['osqp']['solved']}, built-in "
         f"{tr['solvers']['builtin']['accuracy_failures']}/{tr['solvers']['builtin']['solved']}"),
    ]
    return rows


def solver_rows(res: Dict[str, Any]) -> List[List[str]]:
    """Per formulation × solver detail rows."""
    rows = []
    for f, fs in res["formulations"].items():
        for s, v in fs["solvers"].items():
            st = "; ".join(f"{k}: {n}" for k, n in v["statuses"].items())
            rows.append([f, s, f"{fs['cond_H_median']:.3g}", f"{fs['cond_H_max']:.3g}", f"{v['solved']}/{v['samples']}",
                         st, _g(v["iterations_median"]), str(v["iterations_peak"]), str(v["accuracy_failures"]),
                         _e(v["max_violation"]), _e(v["max_abs_gap"]), _e(v["max_solution_error"]),
                         str(v["solution_error_above_tolerance"])])
    return rows


_SOLVER_HEADER = ["formulation", "solver", "cond(H) median", "cond(H) max", "solved", "statuses", "iter median",
                  "iter peak", "acc. failures", "max violation", "max |gap|", "max sol. error", "sol. error > tol"]


def format_table2(res: Dict[str, Any], markdown: bool = True, command: str = "") -> str:
    rows = table2_rows(res)
    lines = []
    if markdown:
        lines.append("# Table II: near-singularity stress test (task space vs joint space)\n")
        if command:
            lines.append(f"Reproduce: `{command}`\n")
        lines.append("| Item | Paper (Table II) | rangeguard |")
        lines.append("|---|---|---|")
        for item, paper, ours in rows:
            lines.append(f"| {_md(item)} | {_md(paper)} | {_md(ours)} |")
        lines.append("")
        lines.append("Per formulation and solver (accuracy: violation or |f − f*| > "
                     f"{res['accuracy_tolerance']:g}; solution error for joint space is ‖J(q̇ − q̇_ref)‖):\n")
        lines.append("| " + " | ".join(_md(h) for h in _SOLVER_HEADER) + " |")
        lines.append("|" + "---|" * len(_SOLVER_HEADER))
        for r in solver_rows(res):
            lines.append("| " + " | ".join(_md(c) for c in r) + " |")
        lines.append("")
        lines.append(f"References: task space — {res['reference']['task']}; joint space — {res['reference']['joint']}. "
                     f"Largest spread between references: task {res['formulations']['task_range']['reference_max_spread']:.1e}, "
                     f"joint {res['formulations']['joint']['reference_max_spread']:.1e}.")
        lines.append(f"Samples with σ_min(J) < 1e-3: {res['samples_sigma_below_1e-3']}, < 1e-4: "
                     f"{res['samples_sigma_below_1e-4']}; samples with active joint-rate rows (task space): "
                     f"{res['formulations']['task_range']['samples_with_active_rows']}.")
        return "\n".join(lines) + "\n"
    w0 = max(len(r[0]) for r in rows)
    lines.append("Table II: near-singularity stress test")
    for item, paper, ours in rows:
        lines.append(f"{item:<{w0}}  paper: {paper}")
        lines.append(f"{'':<{w0}}  ours:  {ours}")
    lines.append("")
    widths = [max(len(h), *(len(r[i]) for r in solver_rows(res))) for i, h in enumerate(_SOLVER_HEADER)]
    lines.append("  ".join(h.ljust(w) for h, w in zip(_SOLVER_HEADER, widths)))
    for r in solver_rows(res):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    return "\n".join(lines) + "\n"


def _json_ready(obj):
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _json_ready(obj.tolist())
    return obj


def summary_dict(res: Dict[str, Any]) -> Dict[str, Any]:
    """The result without per-sample arrays, JSON-ready (inf → "inf", nan → null)."""
    return _json_ready({k: v for k, v in res.items() if k != "per_sample"})


def write_table2(res: Dict[str, Any], out_dir: Path, spec: StressSpec, command: str = "",
                 plot: bool = True) -> Dict[str, str]:
    """Write table2.md/.csv/.json/_config.json (and .png); returns {kind: path}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {"markdown": out_dir / "table2.md", "csv": out_dir / "table2.csv", "json": out_dir / "table2.json",
             "config": out_dir / "table2_config.json"}
    files["markdown"].write_text(format_table2(res, markdown=True, command=command))
    files["json"].write_text(json.dumps(summary_dict(res), indent=1))
    files["config"].write_text(json.dumps(spec.raw, indent=1))
    ps = res["per_sample"]
    A = ps["arrays"]
    cols = [("t", ps["t"]), ("sigma_min", ps["sigma_min"]), ("cond_JtJ", ps["cond_JtJ"])]
    for f in A:
        cols.append((f"{f}_cond_H", A[f]["cond_H"]))
        cols.append((f"{f}_active_rows", A[f]["active_rows"]))
        for s in SOLVERS_FOR[f]:
            for key in ("status", "iterations", "violation", "gap", "x_error", "failure"):
                cols.append((f"{f}_{s}_{key}", A[f][f"{s}_{key}"]))
    with open(files["csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([c[0] for c in cols])
        for i in range(len(ps["t"])):
            row = []
            for name, arr in cols:
                v = arr[i]
                if isinstance(v, (bool, np.bool_)):
                    row.append(int(v))
                elif isinstance(v, (int, np.integer)):
                    row.append(int(v))
                elif isinstance(v, str):
                    row.append(v)
                else:
                    row.append(f"{float(v):.6e}" if name != "t" else f"{float(v):.4f}")
            w.writerow(row)
    if plot:
        files["png"] = out_dir / "table2.png"
        save_table2_figure(res, files["png"])
    return {k: str(v) for k, v in files.items()}


def save_table2_figure(res: Dict[str, Any], path: Path) -> None:
    """σ_min(J) (log) and OSQP iterations of both formulations over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ps = res["per_sample"]
    A = ps["arrays"]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.semilogy(ps["t"], ps["sigma_min"], color="k", lw=1.2)
    a1.set_ylabel(r"$\sigma_{\min}(J)$")
    a1.grid(True, which="both", alpha=0.3)
    a1.set_title("Near-singularity stress trajectory (Panda, 6-D pose task)")
    a2.plot(ps["t"], A["joint"]["osqp_iterations"], label="joint space (OSQP)", color="tab:red", lw=1.0)
    a2.plot(ps["t"], A["task_range"]["osqp_iterations"], label="task space, range_space (OSQP)", color="tab:blue", lw=1.0)
    a2.plot(ps["t"], A["task_range"]["builtin_iterations"], label="task space (built-in)", color="tab:green", lw=1.0,
            ls="--")
    a2.set_ylabel("QP iterations")
    a2.set_xlabel("t [s]")
    a2.grid(True, alpha=0.3)
    a2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------- entry points
QUICK_STRIDE = 4  # quick mode: every 4th sample (600 samples; both closest approaches are multiples of 4)


def table2_summary(out_dir, quick: bool, scenario: Optional[str] = None) -> Dict[str, Any]:
    """Run Table II (quick: every 4th sample), write its files to out_dir, return the summary dict."""
    spec = load_stress_spec(scenario)
    stride = QUICK_STRIDE if quick else 1
    res = compute_table2(spec, stride=stride)
    cmd = "rangeguard table2" + (" --quick" if quick else "") + f" --out {out_dir}"
    files = write_table2(res, Path(out_dir), spec, command=cmd)
    out = summary_dict(res)
    out["files"] = files
    return out


def add_table2_arguments(parser: argparse.ArgumentParser) -> None:
    from rangeguard.experiments.cliutil import add_out_option, positive_int

    parser.add_argument("--scenario", default=None, help="stress trajectory JSON (default: scenarios/stress.json)")
    add_out_option(parser)
    parser.add_argument("--quick", action="store_true", help=f"every {QUICK_STRIDE}th sample only (600 of 2400)")
    parser.add_argument("--stride", type=positive_int, default=None,
                        help="use every k-th sample, k >= 1 (overrides --quick)")
    parser.add_argument("--samples", type=positive_int, default=None,
                        help="stop after this many samples, >= 1 (for tests)")
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG")
    parser.add_argument("--progress", action="store_true", help="show a progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON instead of the table")


def run_table2(args: argparse.Namespace) -> int:
    spec = load_stress_spec(args.scenario)
    if args.stride is not None and args.stride < 1:
        raise ValueError(f"--stride must be >= 1, got {args.stride}")
    if args.samples is not None and args.samples < 1:
        raise ValueError(f"--samples must be >= 1, got {args.samples}")
    stride = args.stride if args.stride is not None else (QUICK_STRIDE if args.quick else 1)
    res = compute_table2(spec, stride=stride, max_samples=args.samples, progress=args.progress)
    parts = ["rangeguard table2"]
    if args.scenario:
        parts.append(f"--scenario {args.scenario}")
    if args.stride:
        parts.append(f"--stride {args.stride}")
    elif args.quick:
        parts.append("--quick")
    if args.samples:
        parts.append(f"--samples {args.samples}")
    parts.append(f"--out {args.out}")
    files = write_table2(res, Path(args.out), spec, command=" ".join(parts), plot=not args.no_plot)
    if args.json:
        out = summary_dict(res)
        out["files"] = files
        print(json.dumps(out, indent=1))
        return 0
    print(format_table2(res, markdown=False))
    print("files: " + ", ".join(files.values()))
    print(f"({res['samples']} samples in {res['wall_time_s']:.1f} s)")
    return 0
