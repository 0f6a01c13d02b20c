"""The built-in QP solver against established solvers from PyPI on seeded random QPs.

quadprog (Goldfarb–Idnani, exact active-set) is the exact reference: agreement to 1e-8.
OSQP and ProxQP are run at tight tolerances and compared to their own accuracy.
"""

import numpy as np
import pytest

import rangeguard as rg
from rangeguard.reference_solvers import kkt_residuals, solve_daqp, solve_osqp, solve_proxqp, solve_quadprog
from rangeguard.reference_solvers import solve_builtin as solve_builtin_report
from random_qp import random_infeasible_qp, random_qp


def _builtin(H, g, A_eq, b_eq, C, l, u):
    return rg.solve_qp(H, g, A_eq, b_eq, C, l, u)


def kkt_certificate(H, g, A_eq, b_eq, C, l, u, res) -> float:
    """Largest violation of the KKT conditions by the built-in solver's x, y_eq, z (an exact
    optimality certificate for a strictly convex QP)."""
    x, y, z = res.x, res.y_eq, res.z
    scale = 1.0 + np.abs(g).max() + np.abs(H).max() * (1.0 + np.abs(x).max())
    stat = H @ x + g + A_eq.T @ y + C.T @ z
    cx = C @ x
    worst = np.abs(stat).max() / scale if len(x) else 0.0
    if len(b_eq):
        worst = max(worst, np.abs(A_eq @ x - b_eq).max())
    if len(l):
        worst = max(worst, np.maximum(l - cx, 0).max(), np.maximum(cx - u, 0).max())
        # sign: z > 0 only at the upper side, z < 0 only at the lower side (complementarity)
        up_gap = np.where(np.isfinite(u), u - cx, np.inf)
        lo_gap = np.where(np.isfinite(l), cx - l, np.inf)
        zscale = 1.0 + np.abs(z).max()
        worst = max(worst, (np.maximum(z, 0) * np.minimum(up_gap, 1e300)).max() / zscale,
                    (np.maximum(-z, 0) * np.minimum(lo_gap, 1e300)).max() / zscale)
    return float(worst)


def test_against_quadprog_exact(qp_count, seed):
    rng = np.random.default_rng(seed)
    kinds = {}
    quadprog_refused = 0
    ill_conditioned = 0
    worst = 0.0
    for case in range(qp_count):
        H, g, A_eq, b_eq, C, l, u, kind, reduced = random_qp(rng, with_reduced=True)
        kinds[kind] = kinds.get(kind, 0) + 1
        res = _builtin(H, g, A_eq, b_eq, C, l, u)
        assert res.status == rg.Status.Solved, (case, kind, res)
        # quadprog gets the equivalent non-degenerate problem (it rejects opposite-row pairs)
        assert kkt_certificate(H, g, A_eq, b_eq, C, l, u, res) < 1e-8, (case, kind)
        ref = solve_quadprog(reduced)
        if not ref.solved:
            # quadprog occasionally calls a feasible problem "inconsistent"; then the KKT certificate
            # above is the exact check, and ProxQP at 1e-11 must agree with it.
            quadprog_refused += 1
            prox = solve_proxqp(reduced, eps_abs=1e-11)
            assert prox.solved and np.linalg.norm(res.x - prox.x) / (1 + np.linalg.norm(prox.x)) < 1e-6
            continue
        scale = 1.0 + np.linalg.norm(ref.x)
        err = np.linalg.norm(res.x - ref.x) / scale
        if np.linalg.cond(H) < 1e6:
            worst = max(worst, err)
            assert err < 1e-8, (case, kind, err)
        else:
            # quadprog itself loses digits on ill-conditioned H: require the built-in objective to be
            # at least as good (the KKT certificate above already proves optimality)
            obj_b = kkt_residuals(reduced, res.x)["objective"]
            obj_q = kkt_residuals(reduced, ref.x)["objective"]
            assert obj_b <= obj_q + 1e-9 * (1 + abs(obj_q)), (case, kind, obj_b, obj_q)
            ill_conditioned += 1
        assert kkt_residuals((H, g, A_eq, b_eq, C, l, u), res.x)["primal_violation"] < 1e-8
    assert quadprog_refused <= 0.01 * qp_count, quadprog_refused
    assert ill_conditioned <= 0.2 * qp_count, ill_conditioned
    # every degenerate structure was exercised
    for kind in ("duplicate_rows", "equality_as_two_inequalities", "l_equals_u", "active_zero_multiplier",
                 "scaled_duplicate", "plain"):
        assert kinds.get(kind, 0) > 0, kinds


@pytest.mark.parametrize("reference", ["osqp", "proxqp"])
def test_against_iterative_solvers(reference, seed):
    rng = np.random.default_rng(seed + 1)
    unsolved = 0
    ill_conditioned = 0
    for case in range(500):
        H, g, A_eq, b_eq, C, l, u, kind = random_qp(rng, max_n=10, max_rows=25)
        res = _builtin(H, g, A_eq, b_eq, C, l, u)
        assert res.status == rg.Status.Solved
        p = (H, g, A_eq, b_eq, C, l, u)
        assert kkt_certificate(*p, res) < 1e-8, (case, kind)  # the exact optimality proof
        if reference == "osqp":
            ref = solve_osqp(p, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True)
        else:
            ref = solve_proxqp(p, eps_abs=1e-10)
        if not ref.solved:  # an iterative solver may stall on a degenerate case; it must then say so
            unsolved += 1
            continue
        # compare objective and solution to the reference's own accuracy
        obj_b = kkt_residuals(p, res.x)["objective"]
        obj_r = kkt_residuals(p, ref.x)["objective"]
        viol_r = kkt_residuals(p, ref.x)["primal_violation"]
        assert obj_b <= obj_r + 1e-6 * (1 + abs(obj_r)) + 1e3 * viol_r, (case, kind)
        if np.linalg.cond(H) < 1e6:
            assert np.linalg.norm(res.x - ref.x) / (1 + np.linalg.norm(ref.x)) < 1e-4, (case, kind)
        else:
            # An iterative solver's x is not determined to 1e-4 by its stopping test when H is this
            # ill-conditioned: with the default seed, OSQP 1.1 stops 0.054 away in x (case 142,
            # cond(H) = 1.7e7) at an objective 7.7e-7 worse, while ProxQP and DAQP agree with the
            # built-in to every digit. There the objective (above) and the KKT certificate are the checks.
            ill_conditioned += 1
    assert unsolved <= 25, unsolved  # the reference solved at least 95% of the cases
    assert ill_conditioned <= 100, ill_conditioned  # most cases still compare x


def test_infeasible_reported(seed):
    rng = np.random.default_rng(seed + 2)
    for _ in range(300):
        H, g, A_eq, b_eq, C, l, u = random_infeasible_qp(rng)
        res = _builtin(H, g, A_eq, b_eq, C, l, u)
        assert res.status == rg.Status.Infeasible
        assert np.all(res.x == 0.0)
        assert not solve_quadprog((H, g, A_eq, b_eq, C, l, u)).solved


def test_not_positive_definite():
    J = np.random.default_rng(0).standard_normal((6, 7))
    res = rg.solve_qp(J.T @ J, np.ones(7))
    assert res.status == rg.Status.NotPositiveDefinite


def test_solve_qp_shapes_and_defaults():
    H = np.eye(2)
    g = np.array([-1.0, -1.0])
    res = rg.solve_qp(H, g)
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-12)
    res = rg.solve_qp(H, g, C=np.array([[1.0, 0.0]]), u=np.array([0.5]))  # l defaults to -inf
    np.testing.assert_allclose(res.x, [0.5, 1.0], atol=1e-12)
    assert res.iterations >= 1 and res.solve_time_us >= 0.0
    np.testing.assert_array_equal(res.dependent_slack, [0.0])  # nothing skipped as dependent
    # a row that is a near-copy of an active row plus an equality (nearly parallel): the solver may
    # skip it as dependent, and then reports the slack it holds that row to, within the documented cap
    C = np.array([[1.0, 1.0], [1.0, 1.0 + 1e-9]])
    res = rg.solve_qp(H, np.array([-2.0, -2.0]), A_eq=np.array([[1.0, -1.0]]), b_eq=np.array([0.0]),
                      C=C, u=np.array([1.0, 1.0 + 5e-10]))
    assert res.status == rg.Status.Solved and res.dependent_slack.shape == (2,)
    for row, hi, dep in zip(C, [1.0, 1.0 + 5e-10], res.dependent_slack):
        norm = np.linalg.norm(row)
        assert row @ res.x / norm <= hi / norm + max(1e-10 + 1e-12, dep)
        assert 0.0 <= dep <= 1e-6 * (1.0 + np.abs(row / norm * res.x).sum())
    with pytest.raises(ValueError):
        rg.solve_qp(np.eye(3), g)
    with pytest.raises(ValueError):
        rg.solve_qp(H, g, A_eq=np.ones((1, 2)))
    nan = rg.solve_qp(H, np.array([np.nan, 0.0]))
    assert nan.status == rg.Status.InvalidInput


def test_identity_hessian_against_quadprog_and_daqp(qp_count, seed):
    """H = I exactly (the built-in solver's factorization-free path, the range-space filter's QP): against
    quadprog (exact active set) and DAQP, both to 1e-9, and the KKT certificate."""
    rng = np.random.default_rng(seed + 3)
    compared = {"quadprog": 0, "daqp": 0}
    for case in range(qp_count):
        H, g, A_eq, b_eq, C, l, u, kind, reduced = random_qp(rng, with_reduced=True, identity_hessian=True)
        assert np.array_equal(H, np.eye(len(g)))
        res = _builtin(H, g, A_eq, b_eq, C, l, u)
        assert res.status == rg.Status.Solved, (case, kind, res)
        assert kkt_certificate(H, g, A_eq, b_eq, C, l, u, res) < 1e-8, (case, kind)
        for name, solve in (("quadprog", solve_quadprog), ("daqp", solve_daqp)):
            ref = solve(reduced)
            if not ref.solved:  # a reference may refuse a degenerate-but-feasible case; the certificate holds
                continue
            compared[name] += 1
            err = np.abs(res.x - ref.x).max() / (1.0 + np.abs(ref.x).max())
            assert err < 1e-9, (name, case, kind, err)
    assert min(compared.values()) >= 0.95 * qp_count, compared


@pytest.mark.parametrize("scenario", ["S1", "S2", "S3"])
def test_filter_qps_against_quadprog_and_daqp(scenario):
    """The QPs the range-space filter builds on S1-S3 (H = I, joint-rate rows): the built-in solver agrees
    with quadprog and DAQP to 1e-9 on every one (what `rangeguard bench` reports as qp_max_diff_vs_*)."""
    from rangeguard.experiments import bench

    seq = bench.scenario_sequence(scenario, steps=150)
    for i, P in enumerate(seq.problems):
        p = (P.H, P.g, P.A_eq, P.b_eq, P.C, P.l, P.u)
        assert np.array_equal(P.H, np.eye(P.num_variables))
        res = _builtin(*p)
        assert res.status == rg.Status.Solved, (i, res)
        for solve in (solve_quadprog, solve_daqp):
            ref = solve(p)
            assert ref.solved, (i, ref)
            assert np.abs(res.x - ref.x).max() <= 1e-9 * (1.0 + np.abs(ref.x).max()), (i, ref.solver)


# ---- far unconstrained minima and ill-conditioned H (benchmarks/qp_robustness.py) -----------------

def _robustness():
    import importlib
    import sys
    from pathlib import Path

    path = str(Path(__file__).resolve().parents[2] / "benchmarks")
    if path not in sys.path:
        sys.path.insert(0, path)
    return importlib.import_module("qp_robustness")


def test_far_unconstrained_minimum_onto_an_inequality():
    # min ½·1e-7·x² − x s.t. x ≤ 0.3: x0 = 1e7, the step onto the row leaves ~2e-9 of rounding in it;
    # the active set is refined: x = 0.3, z = 1 − 3e-8 (as an equality it was always Solved).
    H, g = np.array([[1e-7]]), np.array([-1.0])
    res = rg.solve_qp(H, g, C=np.array([[1.0]]), l=np.array([-np.inf]), u=np.array([0.3]))
    assert res.status == rg.Status.Solved
    assert abs(res.x[0] - 0.3) <= 1e-15 and abs(res.z[0] - (1 - 3e-8)) <= 1e-15
    eq = rg.solve_qp(H, g, A_eq=np.array([[1.0]]), b_eq=np.array([0.3]))
    assert eq.status == rg.Status.Solved and abs(eq.x[0] - 0.3) <= 1e-15


def test_large_ratio_scalar_qps_against_quadprog_and_daqp(seed):
    # |g/h| = 1e6 … 1e9, one row, feasible by construction: the exact answer is −g/h clamped to the
    # row's interval. The built-in solves every one to 1e-12 and at least as many as quadprog and DAQP
    # agree with to 1e-7 (measured, default seed: 600/600; quadprog 87 % and DAQP 96 % at 1e9).
    qr = _robustness()
    rng = np.random.default_rng(seed + 40)
    total, agree = 0, {"builtin": 0, "quadprog": 0, "daqp": 0}
    for ratio in (1e6, 1e7, 1e8, 1e9):
        for _ in range(150):
            p = qr.scalar_qp(rng, ratio)
            h, g, c, l, u = p[0][0, 0], p[1][0], p[4][0, 0], p[5][0], p[6][0]
            lo, hi = (l / c, u / c) if c > 0 else (u / c, l / c)
            x_star = min(max(-g / h, lo), hi)
            total += 1
            for name, solve in (("builtin", solve_builtin_report), ("quadprog", solve_quadprog),
                                ("daqp", solve_daqp)):
                r = solve(p)
                tol = 1e-12 if name == "builtin" else 1e-7
                ok = r.solved and abs(r.x[0] - x_star) <= tol * max(1.0, abs(x_star))
                agree[name] += ok
                if name == "builtin":
                    assert ok, (p, r.status, r.x, x_star)
    assert agree["builtin"] >= max(agree["quadprog"], agree["daqp"]), agree


def test_condition_sweep_against_quadprog_and_daqp(seed):
    # cond(H) = 1 … 1e8, unconstrained minimum at |x0| = 1 … 1e9, dense n ≤ 12 with equality, general
    # and box rows. Reference: the long-double verified optimum (benchmarks/qp_robustness.py). The
    # built-in agrees to 1e-7 at least as often as quadprog and DAQP, and is never Solved off it by
    # more than 1e-7 in more than one case (measured, default seed: 288/288, quadprog 95 %, DAQP 99 %).
    qr = _robustness()
    rng = np.random.default_rng(seed + 41)
    total, agree, off = 0, {"builtin": 0, "quadprog": 0, "daqp": 0}, 0
    for cond in (1.0, 1e2, 1e4, 1e6, 1e7, 1e8):
        for ratio in (1.0, 1e3, 1e6, 1e9):
            for _ in range(12):
                p = qr.random_qp(rng, cond, ratio)
                reports = {"builtin": solve_builtin_report(p), "quadprog": solve_quadprog(p), "daqp": solve_daqp(p)}
                x_ref, _ = qr.reference(p, [r.x if r.solved else None for r in reports.values()])
                assert x_ref is not None
                total += 1
                for name, r in reports.items():
                    err = np.max(np.abs(r.x - x_ref)) / max(1.0, np.max(np.abs(x_ref))) if r.solved else np.inf
                    agree[name] += err <= 1e-7
                    if name == "builtin" and r.solved and not err <= 1e-7:
                        off += 1
    assert agree["builtin"] >= 0.99 * total, agree
    assert agree["builtin"] >= max(agree["quadprog"], agree["daqp"]), agree
    assert off <= 1, off
