"""Seeded random strictly convex QPs, including degenerate ones, for the reference tests."""

from __future__ import annotations

import numpy as np


def random_qp(rng: np.random.Generator, max_n: int = 12, max_rows: int = 40, with_reduced: bool = False,
              identity_hessian: bool = False):
    """Returns (H, g, A_eq, b_eq, C, l, u, kind). kind names the degenerate structure used.

    With with_reduced=True a ninth item is the mathematically equivalent problem without the
    degeneracy (duplicate rows dropped, the opposite-inequality pair written as one equality),
    for references such as quadprog that reject degenerate constraint sets. identity_hessian=True
    gives H = I exactly (the built-in solver's factorization-free path)."""
    n = int(rng.integers(1, max_n + 1))
    M = rng.standard_normal((n, n))
    H = np.eye(n) if identity_hessian else M @ M.T + (0.05 + rng.random()) * np.eye(n)
    if rng.random() < 0.2 and not identity_hessian:  # badly scaled but PD
        d = 10.0 ** rng.uniform(-2, 2, n)
        H = np.diag(d) @ H @ np.diag(d)
    rows = int(rng.integers(0, max_rows + 1))
    neq = int(rng.integers(0, min(n - 1, 3) + 1)) if n > 1 and rng.random() < 0.4 else 0
    x_feas = rng.standard_normal(n)  # a point that satisfies every constraint (feasible problems)
    A_eq = rng.standard_normal((neq, n))
    b_eq = A_eq @ x_feas
    C = rng.standard_normal((rows, n))
    cx = C @ x_feas
    l = cx - rng.uniform(0.0, 2.0, rows)
    u = cx + rng.uniform(0.0, 2.0, rows)
    kind = "plain"
    drop = []  # rows the reduced problem omits
    to_eq = None  # row the reduced problem turns into an equality
    if rows:
        one_sided = rng.random(rows)
        l[one_sided < 0.3] = -np.inf
        u[(one_sided >= 0.3) & (one_sided < 0.6)] = np.inf
        r = rng.random()
        if r < 0.15 and rows >= 2:  # duplicate rows
            kind = "duplicate_rows"
            k = int(rng.integers(1, rows))
            C[k] = C[0]
            l[k], u[k] = l[0], u[0]
            drop = [k]
        elif r < 0.3 and rows >= 2:  # equality written as two opposite inequalities
            kind = "equality_as_two_inequalities"
            C[1] = -C[0]
            l[0], u[0] = cx[0], np.inf
            l[1], u[1] = -cx[0], np.inf
            drop, to_eq = [0, 1], 0
        elif r < 0.4:  # l = u rows (equalities among the inequalities)
            kind = "l_equals_u"
            k = int(rng.integers(0, rows))
            l[k] = u[k] = cx[k]
        elif r < 0.55:  # weakly active rows: g chosen so that x_feas is optimal with zero multipliers
            kind = "active_zero_multiplier"
            k = min(rows, int(rng.integers(1, n + 1)))
            l[:k] = cx[:k]
            u[:k] = np.inf
        elif r < 0.6:  # scaled copy of a row
            kind = "scaled_duplicate"
            C[-1] = 3.7 * C[0]
            l[-1], u[-1] = 3.7 * l[0], 3.7 * u[0]
            drop = [rows - 1] if rows > 1 else []
    g = rng.standard_normal(n) * 3.0
    if kind == "active_zero_multiplier":
        # x_feas is the unconstrained minimum: the active rows carry zero multipliers.
        g = -H @ x_feas
    if not with_reduced:
        return H, g, A_eq, b_eq, C, l, u, kind
    keep = [i for i in range(rows) if i not in drop]
    A_r, b_r = A_eq, b_eq
    if to_eq is not None:
        A_r = np.vstack([A_eq, C[to_eq]])
        b_r = np.concatenate([b_eq, [l[to_eq]]])
    reduced = (H, g, A_r, b_r, C[keep], l[keep], u[keep])
    return H, g, A_eq, b_eq, C, l, u, kind, reduced


def random_infeasible_qp(rng: np.random.Generator, max_n: int = 8):
    """A QP whose constraints contradict each other (c'x >= 1 and c'x <= -1 via combinations)."""
    n = int(rng.integers(1, max_n + 1))
    M = rng.standard_normal((n, n))
    H = M @ M.T + np.eye(n)
    g = rng.standard_normal(n)
    c = rng.standard_normal(n)
    extra = rng.standard_normal((int(rng.integers(0, 6)), n))
    C = np.vstack([c, -2.0 * c, extra])
    l = np.concatenate([[1.0], [2.5], np.full(len(extra), -np.inf)])  # c'x >= 1 and c'x <= -1.25
    u = np.concatenate([[np.inf], [np.inf], rng.uniform(0.0, 3.0, len(extra))])
    return H, g, np.zeros((0, n)), np.zeros(0), C, l, u
