"""Adapters that solve a rangeguard QP (``QpProblem`` or the same arrays) with established
solvers from PyPI: OSQP, ProxQP (proxsuite), quadprog and DAQP, plus the built-in solver.

One QP form throughout: minimize ½xᵀHx + gᵀx s.t. A_eq x = b_eq, l ≤ Cx ≤ u.
Every adapter returns a :class:`SolveReport`. Timings: OSQP and ProxQP report their own
internal solve time (``timer="internal"``); DAQP reports its internal solve time; quadprog has
no timer, so it is timed around the call (``timer="wall"``). The built-in solver reports its
internal ``solve_time_us``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ["SolveReport", "problem_arrays", "solve_builtin", "solve_osqp", "solve_proxqp", "solve_quadprog",
           "solve_daqp", "SOLVERS", "kkt_residuals"]

_BIG = 1e20  # finite stand-in for infinity where a solver needs one


@dataclass
class SolveReport:
    """Result of one solve: x (n), solved flag, status text, iterations, time in µs and its timer."""

    solver: str
    x: np.ndarray
    solved: bool
    status: str
    iterations: int
    time_us: float
    timer: str
    extra: dict = field(default_factory=dict)


def problem_arrays(problem) -> tuple[np.ndarray, ...]:
    """(H, g, A_eq, b_eq, C, l, u) as float arrays from a QpProblem or a 7-tuple."""
    if isinstance(problem, tuple):
        H, g, A_eq, b_eq, C, l, u = problem
    else:
        H, g, A_eq, b_eq, C, l, u = problem.H, problem.g, problem.A_eq, problem.b_eq, problem.C, problem.l, problem.u
    n = len(g)
    A_eq = np.zeros((0, n)) if A_eq is None else np.asarray(A_eq, float).reshape(-1, n)
    C = np.zeros((0, n)) if C is None else np.asarray(C, float).reshape(-1, n)
    b_eq = np.zeros(0) if b_eq is None else np.asarray(b_eq, float)
    l = np.full(len(C), -np.inf) if l is None else np.asarray(l, float)
    u = np.full(len(C), np.inf) if u is None else np.asarray(u, float)
    return np.asarray(H, float), np.asarray(g, float), A_eq, b_eq, C, l, u


def solve_builtin(problem, **settings) -> SolveReport:
    import rangeguard as rg

    H, g, A_eq, b_eq, C, l, u = problem_arrays(problem)
    qs = rg.QpSettings(**settings) if settings else None
    r = rg.solve_qp(H, g, A_eq, b_eq, C, l, u, settings=qs)
    return SolveReport("builtin", r.x, rg.is_success(r.status), rg.status_to_string(r.status), r.iterations,
                       r.solve_time_us, "internal")


def solve_osqp(problem, eps_abs: float = 1e-6, eps_rel: float = 1e-6, **settings) -> SolveReport:
    """OSQP with the given tolerances and otherwise default settings (polishing off by default)."""
    import osqp
    import scipy.sparse as sp

    H, g, A_eq, b_eq, C, l, u = problem_arrays(problem)
    A = np.vstack([A_eq, C])
    lo = np.concatenate([b_eq, l])
    hi = np.concatenate([b_eq, u])
    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(np.triu(H)), q=g, A=sp.csc_matrix(A), l=lo, u=hi, eps_abs=eps_abs, eps_rel=eps_rel,
                 verbose=False, **settings)
    res = solver.solve(raise_error=False)
    solved = res.info.status in ("solved",)
    x = np.asarray(res.x, float) if res.x is not None else np.full(len(g), np.nan)
    return SolveReport("osqp", x, solved, str(res.info.status), int(res.info.iter), 1e6 * res.info.solve_time,
                       "internal", {"setup_time_us": 1e6 * res.info.setup_time})


def solve_proxqp(problem, eps_abs: float = 1e-9, eps_rel: float = 0.0, **settings) -> SolveReport:
    """ProxQP dense backend (proxsuite)."""
    import proxsuite

    H, g, A_eq, b_eq, C, l, u = problem_arrays(problem)
    n, neq, nin = len(g), len(b_eq), len(l)
    qp = proxsuite.proxqp.dense.QP(n, neq, nin)
    qp.settings.eps_abs = eps_abs
    qp.settings.eps_rel = eps_rel
    qp.settings.verbose = False
    qp.settings.compute_timings = True
    for key, value in settings.items():
        setattr(qp.settings, key, value)
    qp.init(H, g, A_eq if neq else None, b_eq if neq else None, C if nin else None,
            np.clip(l, -_BIG, _BIG) if nin else None, np.clip(u, -_BIG, _BIG) if nin else None)
    qp.solve()
    status = str(qp.results.info.status)
    solved = status.endswith("PROXQP_SOLVED")
    return SolveReport("proxqp", np.array(qp.results.x), solved, status, int(qp.results.info.iter),
                       float(qp.results.info.solve_time), "internal",
                       {"setup_time_us": float(qp.results.info.setup_time)})


def solve_quadprog(problem) -> SolveReport:
    """quadprog (Goldfarb–Idnani). Two-sided rows become two one-sided ones; timed around the call."""
    import quadprog

    H, g, A_eq, b_eq, C, l, u = problem_arrays(problem)
    eq_rows = l == u  # l = u rows are equalities (as opposite inequalities quadprog may call them inconsistent)
    lo_rows = np.isfinite(l) & ~eq_rows
    hi_rows = np.isfinite(u) & ~eq_rows
    # quadprog: min ½xᵀGx − aᵀx s.t. Cqᵀx ≥ b, first meq rows equalities.
    Cq = np.vstack([A_eq, C[eq_rows], C[lo_rows], -C[hi_rows]]).T
    b = np.concatenate([b_eq, l[eq_rows], l[lo_rows], -u[hi_rows]])
    t0 = time.perf_counter()
    try:
        if Cq.shape[1] == 0:
            x = np.linalg.solve(H, -g)
            iterations = 0
        else:
            x, _, _, iters, _, _ = quadprog.solve_qp(H, -g, Cq, b, len(b_eq) + int(eq_rows.sum()))
            iterations = int(iters[0])
        elapsed = time.perf_counter() - t0
        return SolveReport("quadprog", x, True, "solved", iterations, 1e6 * elapsed, "wall")
    except ValueError as exc:  # quadprog raises on infeasible or non-PD problems
        elapsed = time.perf_counter() - t0
        return SolveReport("quadprog", np.full(len(g), np.nan), False, str(exc), 0, 1e6 * elapsed, "wall")


def solve_daqp(problem, **settings) -> SolveReport:
    """DAQP dual active-set solver; equality rows are passed with sense 'immutable active'."""
    from ctypes import c_int

    import daqp

    H, g, A_eq, b_eq, C, l, u = problem_arrays(problem)
    A = np.vstack([A_eq, C])
    hi = np.clip(np.concatenate([b_eq, u]), -_BIG, _BIG)
    lo = np.clip(np.concatenate([b_eq, l]), -_BIG, _BIG)
    sense = np.zeros(len(hi), dtype=c_int)
    sense[: len(b_eq)] = 5  # ACTIVE | IMMUTABLE: an equality
    x, _, exitflag, info = daqp.solve(np.ascontiguousarray(H), g, np.ascontiguousarray(A), hi, lo, sense, **settings)
    return SolveReport("daqp", np.asarray(x), exitflag == 1, f"exitflag {exitflag}", int(info["iterations"]),
                       1e6 * float(info["solve_time"]), "internal",
                       {"setup_time_us": 1e6 * float(info.get("setup_time", 0.0))})


SOLVERS: dict[str, Callable[..., SolveReport]] = {
    "builtin": solve_builtin,
    "osqp": solve_osqp,
    "proxqp": solve_proxqp,
    "quadprog": solve_quadprog,
    "daqp": solve_daqp,
}


def kkt_residuals(problem, x: np.ndarray) -> dict:
    """Primal violation ``max(|A_eq x − b_eq|, (l − Cx)₊, (Cx − u)₊)`` and objective at x."""
    H, g, A_eq, b_eq, C, l, u = problem_arrays(problem)
    cx = C @ x
    viol = 0.0
    if len(b_eq):
        viol = max(viol, float(np.max(np.abs(A_eq @ x - b_eq))))
    if len(l):
        viol = max(viol, float(np.max(np.maximum(l - cx, 0.0))), float(np.max(np.maximum(cx - u, 0.0))))
    return {"primal_violation": viol, "objective": float(0.5 * x @ H @ x + g @ x)}
