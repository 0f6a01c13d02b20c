"""Robustness of the built-in QP solver on badly scaled, ill-conditioned dense QPs, beside quadprog,
ProxQP (proxsuite) and DAQP from PyPI. Prints one table; --json writes the numbers.

    python benchmarks/qp_robustness.py                 # default counts and seed
    python benchmarks/qp_robustness.py --count 200 --seed 3

Problems (seeded; every one strictly convex and feasible by construction):

- scalar:  min ½hx² + gx s.t. one row l ≤ cx ≤ u (one- or two-sided) with |g/h| = R, h = 10^U(-9, 1);
- random:  n = 2..12, H = Q diag(eig) Qᵀ · 10^U(-3, 3) with cond(H) = K (eigenvalues log-spaced),
           the unconstrained minimum x0 = -H⁻¹g of norm R in a random direction, 0..3 equality rows
           (with probability 1/2) and 1..5 general rows plus 0..4 box rows (one- or two-sided),
           all satisfied by a point x_f ~ N(0, I);
- hs:      small classic QPs of the Maros–Mészáros set, from their closed-form definitions
           (HS21, HS35, HS35MOD, HS76, HS118) and QPTEST as qpsolvers ships it.

The reference per problem is the exact solution of a verified active set: the active sets read off
each solver's x (at several thresholds) start a primal active-set iteration in np.longdouble (KKT
systems by Gaussian elimination with partial pivoting; drop the most negative multiplier, else add
the most violated side), which also runs from the equalities alone if no candidate leads anywhere.
Its answer is accepted when, in np.longdouble, stationarity holds to 1e-12 and every row and every
inequality multiplier's sign to 1e-12 relative to their scale. A solver "agrees" when its status is success and
‖x − x_ref‖∞ ≤ 1e-7 · max(1, ‖x_ref‖∞). "wrong" counts successes that do not agree.

Solver settings: built-in defaults; quadprog (success = no exception); ProxQP dense with
eps_abs = 1e-9, eps_rel = 0 (rangeguard.reference_solvers defaults),
max_iter = 500, max_iter_in = 100 (with its defaults, 1e4 x 1500, one problem with |x0| = 1e9 took
up to two minutes and was not solved either); DAQP defaults (exitflag 1).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from rangeguard.reference_solvers import solve_builtin, solve_daqp, solve_proxqp, solve_quadprog

SOLVERS = {"builtin": solve_builtin, "quadprog": solve_quadprog,
           "proxqp": lambda p: solve_proxqp(p, max_iter=500, max_iter_in=100), "daqp": solve_daqp}
AGREE_TOL = 1e-7
LD = np.longdouble


# ---------------------------------------------------------------------------------------------
# problems

def scalar_qp(rng, ratio):
    h = 10.0 ** rng.uniform(-9, 1)
    g = -np.sign(rng.standard_normal()) * ratio * h
    c = np.sign(rng.standard_normal()) * 10.0 ** rng.uniform(-2, 2)
    xf = rng.uniform(-1, 1)
    cx = c * xf
    l, u = cx - rng.uniform(0, 2), cx + rng.uniform(0, 2)
    side = rng.random()
    if side < 0.35:
        l = -np.inf
    elif side < 0.7:
        u = np.inf
    return (np.array([[h]]), np.array([g]), np.zeros((0, 1)), np.zeros(0), np.array([[c]]), np.array([l]),
            np.array([u]))


def random_qp(rng, cond, ratio):
    n = int(rng.integers(2, 13))
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = np.logspace(0.0, -np.log10(cond), n) if cond > 1 else np.ones(n)
    H = (Q * eig) @ Q.T * 10.0 ** rng.uniform(-3, 3)
    H = 0.5 * (H + H.T)
    d = rng.standard_normal(n)
    x0 = ratio * d / np.linalg.norm(d)
    g = -H @ x0
    xf = rng.standard_normal(n)
    neq = int(rng.integers(0, min(3, n - 1) + 1)) if rng.random() < 0.5 else 0
    A_eq = rng.standard_normal((neq, n))
    b_eq = A_eq @ xf
    m = int(rng.integers(1, 6))
    C = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-1, 1, (m, 1))
    nbox = int(rng.integers(0, min(4, n) + 1))
    if nbox:
        E = np.zeros((nbox, n))
        E[np.arange(nbox), rng.choice(n, nbox, replace=False)] = 1.0
        C = np.vstack([C, E])
    cx = C @ xf
    rows = len(C)
    l, u = cx - rng.uniform(0.05, 2, rows), cx + rng.uniform(0.05, 2, rows)
    side = rng.random(rows)
    l[side < 0.35] = -np.inf
    u[(side >= 0.35) & (side < 0.7)] = np.inf
    return H, g, A_eq, b_eq, C, l, u


def hs_problems():
    """(name, problem, known optimal objective without its constant) of small Maros–Mészáros QPs."""
    out = []
    inf = np.inf
    # HS21: min 0.01 x1² + x2² − 100, 10 x1 − x2 ≥ 10, 2 ≤ x1 ≤ 50, −50 ≤ x2 ≤ 50. f* = −99.96.
    out.append(("HS21", (np.diag([0.02, 2.0]), np.zeros(2), np.zeros((0, 2)), np.zeros(0),
                         np.array([[10.0, -1.0], [1, 0], [0, 1]]), np.array([10.0, 2, -50]),
                         np.array([inf, 50, 50])), -99.96 + 100))
    # HS35: min 9 − 8x1 − 6x2 − 4x3 + 2x1² + 2x2² + x3² + 2x1x2 + 2x1x3, x1 + x2 + 2x3 ≤ 3, x ≥ 0.
    # f* = 1/9 at (4/3, 7/9, 4/9).
    H35 = np.array([[4.0, 2, 2], [2, 4, 0], [2, 0, 2]])
    g35 = np.array([-8.0, -6, -4])
    C35 = np.vstack([[1.0, 1, 2], np.eye(3)])
    out.append(("HS35", (H35, g35, np.zeros((0, 3)), np.zeros(0), C35, np.array([-inf, 0, 0, 0]),
                         np.array([3.0, inf, inf, inf])), 1 / 9 - 9))
    # HS35MOD: HS35 with x2 fixed at 1/2 (bounds 1/2 ≤ x2 ≤ 1/2). f* = 1/4 at (3/2, 1/2, 1/2).
    out.append(("HS35MOD", (H35, g35, np.zeros((0, 3)), np.zeros(0), C35, np.array([-inf, 0, 0.5, 0]),
                            np.array([3.0, inf, 0.5, inf])), 0.25 - 9))
    # HS76: min x1² + ½x2² + x3² + ½x4² − x1x3 + x3x4 − x1 − 3x2 + x3 − x4,
    # x1 + 2x2 + x3 + x4 ≤ 5, 3x1 + x2 + 2x3 − x4 ≤ 4, x2 + 4x3 ≥ 1.5, x ≥ 0. f* = −4.6818181818.
    H76 = np.array([[2.0, 0, -1, 0], [0, 1, 0, 0], [-1, 0, 2, 1], [0, 0, 1, 1]])
    g76 = np.array([-1.0, -3, 1, -1])
    C76 = np.vstack([[1.0, 2, 1, 1], [3, 1, 2, -1], [0, 1, 4, 0], np.eye(4)])
    out.append(("HS76", (H76, g76, np.zeros((0, 4)), np.zeros(0), C76, np.array([-inf, -inf, 1.5, 0, 0, 0, 0]),
                         np.array([5.0, 4, inf, inf, inf, inf, inf])), -4.681818181818182))
    # HS118: 15 variables, f = Σ_k 2.3 x_{3k+1} + 1e-4 x_{3k+1}² + 1.7 x_{3k+2} + 1e-4 x_{3k+2}²
    # + 2.2 x_{3k+3} + 1.5e-4 x_{3k+3}²; ramp rows 0 ≤ x_{3j+i} − x_{3j−3+i} + 7 ≤ 13 (i = 1, 3),
    # ≤ 14 (i = 2), demand rows x_{3k+1} + x_{3k+2} + x_{3k+3} ≥ 60, 50, 70, 85, 100, bounds.
    # f* = 664.82045.
    n = 15
    H118 = np.diag(np.tile([2e-4, 2e-4, 3e-4], 5))
    g118 = np.tile([2.3, 1.7, 2.2], 5)
    rows, lo, hi = [], [], []
    for j in range(1, 5):
        for i, top in zip(range(3), (13.0, 14.0, 13.0)):
            r = np.zeros(n)
            r[3 * j + i] = 1.0
            r[3 * (j - 1) + i] = -1.0
            rows.append(r)
            lo.append(-7.0)
            hi.append(top - 7.0)
    for k, dem in enumerate((60.0, 50, 70, 85, 100)):
        r = np.zeros(n)
        r[3 * k:3 * k + 3] = 1.0
        rows.append(r)
        lo.append(dem)
        hi.append(inf)
    blo = np.array([8.0, 43, 3] + [0.0] * 12)
    bhi = np.array([21.0, 57, 16] + [90.0, 120, 60] * 4)
    C118 = np.vstack([np.array(rows), np.eye(n)])
    out.append(("HS118", (H118, g118, np.zeros((0, n)), np.zeros(0), C118, np.concatenate([lo, blo]),
                          np.concatenate([hi, bhi])), 664.82045))
    try:  # QPTEST as qpsolvers ships it (its only offline Maros–Mészáros problem)
        from qpsolvers.problems import get_qptest

        p, sol = get_qptest()
        C = np.vstack([p.G, np.eye(2)])
        l = np.concatenate([np.full(2, -inf), p.lb])
        u = np.concatenate([p.h, p.ub])
        x = sol.x
        out.append(("QPTEST", (p.P, p.q, np.zeros((0, 2)), np.zeros(0), C, l, u), 0.5 * x @ p.P @ x + p.q @ x))
    except ImportError:
        pass
    return out


# ---------------------------------------------------------------------------------------------
# reference: exact KKT solution of a verified active set, in np.longdouble

def ld_solve(K, rhs):
    """Gaussian elimination with partial pivoting in np.longdouble; None if singular."""
    A = np.array(K, dtype=LD)
    b = np.array(rhs, dtype=LD)
    m = len(b)
    for k in range(m):
        p = k + int(np.argmax(np.abs(A[k:, k])))
        if A[p, k] == 0:
            return None
        if p != k:
            A[[k, p]] = A[[p, k]]
            b[[k, p]] = b[[p, k]]
        f = A[k + 1:, k] / A[k, k]
        A[k + 1:, k:] -= np.outer(f, A[k, k:])
        b[k + 1:] -= f * b[k]
    x = np.zeros(m, dtype=LD)
    for k in range(m - 1, -1, -1):
        x[k] = (b[k] - A[k, k + 1:] @ x[k + 1:]) / A[k, k]
    return x


def kkt_solve(problem, sides):
    """x and multipliers μ (≥-form: Hx + g = Σ μ_k n_k, μ ≥ 0 on inequalities) of the active set `sides`
    ((row, +1 lower / -1 upper), equalities always active), in np.longdouble; None if singular."""
    H, g, A_eq, b_eq, C, l, u = problem
    n, neq = len(g), len(b_eq)
    rows = [A_eq[i] for i in range(neq)] + [C[j] * s for j, s in sides]
    bnds = [b_eq[i] for i in range(neq)] + [l[j] if s > 0 else -u[j] for j, s in sides]
    N = np.array(rows, dtype=LD).reshape(-1, n)
    q = len(N)
    if q > n:
        return None
    # Stationarity rows divided by s = max(1, |g|∞), unknowns (x, μ/s): with |g| = 1e9 and |x| ~ 1 the
    # unscaled system's backward error (relative to |μ| ~ 1e9) would leave 1e-10 in the active rows.
    s = LD(max(1.0, float(np.max(np.abs(g))) if n else 1.0))
    K = np.zeros((n + q, n + q), dtype=LD)
    K[:n, :n] = np.array(H, dtype=LD) / s
    K[:n, n:] = -N.T
    K[n:, :n] = N
    sol = ld_solve(K, np.concatenate([-np.array(g, dtype=LD) / s, np.array(bnds, dtype=LD)]))
    if sol is None or not np.all(np.isfinite(sol)):
        return None
    return sol[:n], sol[n:] * s, N


def kkt_check(problem, sides, solved):
    """(worst violated inactive side or None, most negative inequality multiplier index or None),
    both judged in np.longdouble to 1e-12 relative to their scale; (None, None) = verified optimum."""
    H, g, A_eq, b_eq, C, l, u = problem
    x, mu, N = solved
    neq = len(b_eq)
    Hl, gl = np.array(H, dtype=LD), np.array(g, dtype=LD)
    stat = Hl @ x + gl - N.T @ mu
    scale = 1 + np.max(np.abs(gl)) + np.max(np.abs(Hl)) * (1 + np.max(np.abs(x)))
    if np.max(np.abs(stat)) > 1e-12 * scale:
        return "stationarity", None
    Cl = np.array(C, dtype=LD)
    cx = Cl @ x
    active = {j for j, _ in sides}
    worst, pick = LD(0), None
    for j in range(len(C)):
        if j in active:
            continue
        ex = np.sum(np.abs(Cl[j] * x))  # rounding scale of c_j x
        tol = 1e-12 * (ex + (abs(l[j]) if np.isfinite(l[j]) else 0) + (abs(u[j]) if np.isfinite(u[j]) else 0)) + 1e-300
        for side, v in ((+1, LD(l[j]) - cx[j]), (-1, cx[j] - LD(u[j]))):
            if v > tol and v / tol > worst:
                worst, pick = v / tol, (j, side)
    mscale = 1 + (np.max(np.abs(mu)) if len(mu) else 0)
    neg, drop = LD(0), None
    for k, (j, _) in enumerate(sides):
        if l[j] != u[j] and mu[neq + k] < -1e-12 * mscale and mu[neq + k] < neg:
            neg, drop = mu[neq + k], k
    return pick, drop


def polish(problem, sides, max_changes=40):
    """A primal active-set iteration in np.longdouble from `sides`: drop the most negative multiplier,
    else add the most violated side, until the KKT conditions hold (returns x) or it gives up (None)."""
    sides = list(sides)
    for _ in range(max_changes):
        solved = kkt_solve(problem, sides)
        if solved is None:
            return None
        add, drop = kkt_check(problem, sides, solved)
        if add == "stationarity":
            return None
        if drop is not None:
            del sides[drop]
        elif add is not None:
            sides.append(add)
        else:
            return solved[0]
    return None


def active_guess(problem, x, rel):
    H, g, A_eq, b_eq, C, l, u = problem
    cx = C @ x
    scale = np.abs(C) @ np.abs(x) + 1 if len(C) else np.zeros(0)
    sides = []
    for j in range(len(C)):
        if l[j] == u[j]:
            sides.append((j, +1))
        elif np.isfinite(l[j]) and cx[j] - l[j] <= rel * scale[j]:
            sides.append((j, +1))
        elif np.isfinite(u[j]) and u[j] - cx[j] <= rel * scale[j]:
            sides.append((j, -1))
    return tuple(sides)


def reference(problem, candidates):
    """The verified optimum (x, how): from the active sets read off the candidates' x (several
    thresholds), polished in np.longdouble; else from every active set's polish when the rows are few."""
    tried = set()
    for x in candidates:
        if x is None or not np.all(np.isfinite(x)):
            continue
        for rel in (1e-14, 1e-11, 1e-8, 1e-5):
            s = active_guess(problem, x, rel)
            if s in tried:
                continue
            tried.add(s)
            xr = polish(problem, s)
            if xr is not None:
                return xr.astype(float), "candidate"
    xr = polish(problem, tuple((j, +1) for j in range(len(problem[4])) if problem[5][j] == problem[6][j]))
    if xr is not None:
        return xr.astype(float), "from the equalities"
    return None, "none"


# ---------------------------------------------------------------------------------------------

def run_case(problem):
    reports = {name: f(problem) for name, f in SOLVERS.items()}
    cands = [reports["builtin"].x if reports["builtin"].solved else None] + [
        r.x for k, r in reports.items() if k != "builtin" and r.solved]
    xr, how = reference(problem, cands)
    out = {"ref": how}
    for name, r in reports.items():
        err = np.inf
        if r.solved and xr is not None and np.all(np.isfinite(r.x)):
            err = np.max(np.abs(r.x - xr)) / max(1.0, np.max(np.abs(xr)))
        out[name] = (bool(r.solved), bool(err <= AGREE_TOL), r.status, err)
    return out, xr


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=100, help="problems per cell (default 100)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", help="write the table's numbers here")
    ap.add_argument("--show-failures", type=int, default=0, help="print up to this many built-in failures")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cells = []
    for ratio in (1e0, 1e3, 1e6, 1e7, 1e8, 1e9):
        cells.append((f"scalar |g/h|=1e{int(np.log10(ratio))}", lambda r=ratio: scalar_qp(rng, r)))
    for cond in (1e0, 1e2, 1e4, 1e6, 1e7, 1e8):
        for ratio in (1e0, 1e3, 1e6, 1e9):
            cells.append((f"random cond=1e{int(np.log10(cond))} |x0|=1e{int(np.log10(ratio))}",
                          lambda c=cond, r=ratio: random_qp(rng, c, r)))
    names = list(SOLVERS)
    totals = {k: [0, 0, 0] for k in names}  # solved, agree, wrong
    total_n = no_ref = 0
    table = []
    shown = 0
    t0 = time.time()
    print(f"{'cell':34s} {'n':>4s} {'ref':>4s}  " + "  ".join(f"{k + ' agree/solved':>22s}" for k in names))
    for label, make in cells:
        counts = {k: [0, 0, 0] for k in names}
        nref = 0
        for _ in range(args.count):
            problem = make()
            out, xr = run_case(problem)
            nref += xr is not None
            for k in names:
                solved, agree = out[k][:2]
                counts[k][0] += solved
                counts[k][1] += agree
                counts[k][2] += solved and xr is not None and not agree
            if shown < args.show_failures and not out["builtin"][1]:
                shown += 1
                print("  builtin:", out["builtin"], "ref:", out["ref"], repr(problem))
        for k in names:
            for i in range(3):
                totals[k][i] += counts[k][i]
        total_n += args.count
        no_ref += args.count - nref
        row = {"cell": label, "count": args.count, "with_reference": nref,
               **{k: {"solved": counts[k][0], "agree": counts[k][1], "wrong": counts[k][2]} for k in names}}
        table.append(row)
        print(f"{label:34s} {args.count:4d} {nref:4d}  " + "  ".join(
            f"{100 * counts[k][1] / args.count:6.1f}% / {100 * counts[k][0] / args.count:5.1f}%"
            + (f" w{counts[k][2]}" if counts[k][2] else "   ") for k in names))
    print(f"{'all':34s} {total_n:4d} {total_n - no_ref:4d}  " + "  ".join(
        f"{100 * totals[k][1] / total_n:6.1f}% / {100 * totals[k][0] / total_n:5.1f}%"
        + (f" w{totals[k][2]}" if totals[k][2] else "   ") for k in names))
    print("agree: success and |x - x_ref|_inf <= 1e-7 max(1, |x_ref|_inf); solved: success status; "
          "wN: N successes that disagree with a verified reference")

    print("\nsmall Maros-Meszaros QPs (closed-form definitions; QPTEST from qpsolvers):")
    print(f"{'problem':9s} {'n':>3s} {'rows':>4s} {'f* (known)':>14s} {'f(x_ref)':>16s}  " +
          "  ".join(f"{k:>18s}" for k in names))
    hs = []
    for name, p, f_known in hs_problems():
        out, xr = run_case(p)
        f_ref = 0.5 * xr @ p[0] @ xr + p[1] @ xr if xr is not None else float("nan")
        cells_txt = []
        for k in names:
            solved, agree, status, err = out[k]
            cells_txt.append(f"{('agree ' if agree else 'off ') + f'{err:.0e}' if solved else status[:18]:>18s}")
        print(f"{name:9s} {len(p[1]):3d} {len(p[4]):4d} {f_known:14.8f} {f_ref:16.10f}  " + "  ".join(cells_txt))
        hs.append({"problem": name, "f_known": f_known, "f_ref": f_ref,
                   **{k: {"solved": out[k][0], "agree": out[k][1], "status": out[k][2], "error": out[k][3]} for k in names}})
    print("agree / off: success with |x - x_ref|_inf / max(1, |x_ref|_inf) as shown (agree: <= 1e-7)")
    print(f"({time.time() - t0:.0f} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"seed": args.seed, "count": args.count, "cells": table, "hs": hs}, fh, indent=1)


if __name__ == "__main__":
    main()
