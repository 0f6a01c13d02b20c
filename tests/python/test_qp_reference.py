"""The built-in QP solver against established solvers from PyPI on seeded random QPs.

quadprog (Goldfarb–Idnani, exact active-set) is the exact reference: agreement to 1e-8.
OSQP and ProxQP are run at tight tolerances and compared to their own accuracy.
"""

import numpy as np
import pytest

import rangeguard as rg
from rangeguard.reference_solvers import kkt_residuals, solve_osqp, solve_proxqp, solve_quadprog
from random_qp import random_infeasible_qp, random_qp


def _builtin(H, g, A_eq, b_eq, C, l, u):
    return rg.solve_qp(H, g, A_eq, b_eq, C, l, u)


def test_against_quadprog_exact(qp_count, seed):
    rng = np.random.default_rng(seed)
    kinds = {}
    worst = 0.0
    for case in range(qp_count):
        H, g, A_eq, b_eq, C, l, u, kind = random_qp(rng)
        kinds[kind] = kinds.get(kind, 0) + 1
        res = _builtin(H, g, A_eq, b_eq, C, l, u)
        assert res.status == rg.Status.Solved, (case, kind, res)
        ref = solve_quadprog((H, g, A_eq, b_eq, C, l, u))
        assert ref.solved, (case, kind, ref.status)
        scale = 1.0 + np.linalg.norm(ref.x)
        err = np.linalg.norm(res.x - ref.x) / scale
        worst = max(worst, err)
        assert err < 1e-8, (case, kind, err)
        assert kkt_residuals((H, g, A_eq, b_eq, C, l, u), res.x)["primal_violation"] < 1e-8
    # every degenerate structure was exercised
    for kind in ("duplicate_rows", "equality_as_two_inequalities", "l_equals_u", "active_zero_multiplier",
                 "scaled_duplicate", "plain"):
        assert kinds.get(kind, 0) > 0, kinds


@pytest.mark.parametrize("reference", ["osqp", "proxqp"])
def test_against_iterative_solvers(reference, seed):
    rng = np.random.default_rng(seed + 1)
    for case in range(500):
        H, g, A_eq, b_eq, C, l, u, kind = random_qp(rng, max_n=10, max_rows=25)
        res = _builtin(H, g, A_eq, b_eq, C, l, u)
        assert res.status == rg.Status.Solved
        p = (H, g, A_eq, b_eq, C, l, u)
        if reference == "osqp":
            ref = solve_osqp(p, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True)
        else:
            ref = solve_proxqp(p, eps_abs=1e-10)
        if not ref.solved:  # an iterative solver may stall on a degenerate case; it must then say so
            continue
        # compare objective and solution to the reference's own accuracy
        obj_b = kkt_residuals(p, res.x)["objective"]
        obj_r = kkt_residuals(p, ref.x)["objective"]
        viol_r = kkt_residuals(p, ref.x)["primal_violation"]
        assert obj_b <= obj_r + 1e-6 * (1 + abs(obj_r)) + 1e3 * viol_r, (case, kind)
        assert np.linalg.norm(res.x - ref.x) / (1 + np.linalg.norm(ref.x)) < 1e-4, (case, kind)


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
    with pytest.raises(ValueError):
        rg.solve_qp(np.eye(3), g)
    with pytest.raises(ValueError):
        rg.solve_qp(H, g, A_eq=np.ones((1, 2)))
    nan = rg.solve_qp(H, np.array([np.nan, 0.0]))
    assert nan.status == rg.Status.InvalidInput
