"""rangeguard.SafetyFilter with configuration barriers from Python (the C++ filter's configuration
overload): joint position limits on a diagonal J against the closed form of docs/robot_layer.md,
u*_i = d_i clamp(u_nom,i / d_i, -κ(q_i - lo_i - δ), κ(hi_i - δ - q_i)), in every feasible mode and
the baseline; a link half-space against its one-row projection; the rows in build_problem; errors."""

from __future__ import annotations

import numpy as np
import pytest

import rangeguard as rg

MODES = ["range_space", "equality", "nullspace_pair", "none"]


def _limits(n, margin=0.05, kappa=4.0):
    return rg.JointPositionLimits(-np.ones(n), np.ones(n), margin, kappa, "limits")


@pytest.mark.parametrize("mode", MODES)
def test_joint_limits_closed_form(mode):
    rng = np.random.default_rng(11)
    n, kappa, margin = 3, 4.0, 0.05
    cfg = rg.ConfigurationBarrierSet([_limits(n, margin, kappa)], n, 0, 0.01)
    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=n, joint_dim=n, mode=rg.feasibility_mode(mode), dt=0.01),
                        [], cfg)
    assert f.num_configuration_rows == 2 * n and f.configuration.num_rows == 2 * n
    P, JP = np.zeros((3, 0)), np.zeros((0, n))
    for _ in range(50):
        d = rng.uniform(0.3, 2.0, n)
        q = rng.uniform(-0.9, 0.9, n)
        u_nom = rng.normal(0.0, 3.0, n)
        out = f.filter(np.diag(d), np.zeros(n), u_nom, q, P, JP)
        assert out.ok, out.reason
        qdot = np.clip(u_nom / d, -kappa * (q + 1 - margin), kappa * (1 - margin - q))
        np.testing.assert_allclose(out.qdot, qdot, atol=1e-9)
        np.testing.assert_allclose(out.u_exec, d * qdot, atol=1e-9)
        h = np.ravel(np.column_stack([q + 1 - margin, 1 - margin - q]))
        np.testing.assert_allclose(out.configuration_h, h, atol=1e-12)
        np.testing.assert_allclose(out.configuration_hdot, np.ravel(np.column_stack([qdot, -qdot])), atol=1e-9)


def test_link_half_space_is_a_projection():
    """One row n'Jp q̇ >= -κ h on J = I: u* is u_nom projected onto the half-space of the row."""
    rng = np.random.default_rng(5)
    n = 4
    wall = rg.LinkSphereHalfSpace(rg.LinkSphere(0, 0.1), np.array([0.0, 0.0, 1.0]), 0.2, 5.0, "table")
    cfg = rg.ConfigurationBarrierSet([wall], n, 1, 0.0)
    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=n, joint_dim=n), [], cfg)
    for _ in range(30):
        p = np.array([[0.0], [0.0], [rng.uniform(0.25, 0.6)]])
        Jp = rng.normal(size=(3, n))
        u_nom = rng.normal(0.0, 2.0, n)
        out = f.filter(np.eye(n), np.zeros(n), u_nom, np.zeros(n), p, Jp)
        h = p[2, 0] - 0.2 - 0.1
        a = Jp[2]  # dh/dq; the row: a·u >= -κ h
        viol = -5.0 * h - a @ u_nom
        want = u_nom + (viol / (a @ a)) * a if viol > 0 else u_nom
        np.testing.assert_allclose(out.u, want, atol=1e-9)
        assert out.configuration_h[0] == pytest.approx(h, abs=1e-14)
        assert bool(out.configuration_active[0]) == (viol > 1e-9) or abs(viol) < 1e-9


def test_build_problem_has_the_rows_and_errors():
    n = 3
    cfg = rg.ConfigurationBarrierSet([_limits(n)], n, 0)
    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=n, joint_dim=n, mode=rg.FeasibilityMode.Equality), [], cfg)
    plain = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=n, joint_dim=n, mode=rg.FeasibilityMode.Equality))
    q, P, JP = np.zeros(n), np.zeros((3, 0)), np.zeros((0, n))
    assert f.build_problem(np.eye(n), np.zeros(n), np.ones(n), q, P, JP).num_inequalities == \
        plain.build_problem(np.eye(n), np.zeros(n), np.ones(n)).num_inequalities + 2 * n
    out = f.filter(np.eye(n), np.zeros(n), np.ones(n))  # a configured filter without q: refused, no exception
    assert not out.ok and out.input_error == rg.InputError.ConfigurationMissing
    out = f.filter(np.eye(n), np.zeros(n), np.ones(n), np.zeros(n + 1), P, JP)
    assert not out.ok and out.input_error == rg.InputError.ConfigurationSize
    with pytest.raises(ValueError):
        rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=n, joint_dim=n + 1), [], cfg)  # n_active != joint_dim
    assert plain.configuration is None and plain.num_configuration_rows == 0
