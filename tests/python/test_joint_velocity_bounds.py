"""SafetyFilter.set_joint_velocity_bounds from Python: a box within the joint-rate limits that need
not contain 0, checked against quadprog on the problem written in joint velocities."""
import numpy as np
import pytest
import quadprog

import rangeguard as rg


def make_filter(m, n, limit, barriers, mode=rg.FeasibilityMode.RangeSpace):
    s = rg.SafetyFilterSettings(task_dim=m, joint_dim=n, mode=mode, joint_velocity_limit=np.full(n, limit), dt=0.01)
    s.infeasible = rg.InfeasibleResponse.Stop
    return rg.SafetyFilter(s, barriers)


def quadprog_qdot(J, u_nom, rows, bounds, lower, upper):
    """min ½|J q̇ − u_nom|² s.t. rows q̇ <= bounds, lower <= q̇ <= upper; None if quadprog finds it infeasible."""
    n = J.shape[1]
    H = J.T @ J
    a = J.T @ u_nom
    # quadprog: min ½xᵀGx − aᵀx s.t. Cᵀx >= b
    C = np.vstack([-rows, np.eye(n), -np.eye(n)]).T
    b = np.concatenate([-bounds, lower, -upper])
    try:
        return quadprog.solve_qp(H, a, C, b)[0]
    except ValueError:
        return None


@pytest.mark.parametrize("mode", [rg.FeasibilityMode.RangeSpace, rg.FeasibilityMode.Equality,
                                  rg.FeasibilityMode.NullspacePair])
def test_random_boxes_agree_with_quadprog(mode):
    rng = np.random.default_rng(5)
    solved = without_zero = 0
    for trial in range(60):
        n = int(rng.integers(2, 6))
        m = n + int(rng.integers(0, 3))
        x = rng.normal(size=m)
        normal = rng.normal(size=m)
        normal /= np.linalg.norm(normal)
        wall = rg.HalfSpace(normal, float(normal @ x) - 0.1, 5.0)
        f = make_filter(m, n, 1.0, [wall], mode)
        ends = rng.uniform(-1.0, 1.0, size=(2, n))
        lower, upper = ends.min(axis=0), ends.max(axis=0)
        without_zero += bool(np.any((lower > 0) | (upper < 0)))
        f.set_joint_velocity_bounds(lower, upper)
        assert np.array_equal(f.joint_velocity_lower, lower) and np.array_equal(f.joint_velocity_upper, upper)
        J = rng.normal(size=(m, n))
        u_nom = rng.normal(scale=2.0, size=m)
        out = f.filter(J, x, u_nom)
        status = out.status
        ref = quadprog_qdot(J, u_nom, (-normal @ J)[None, :], np.array([5.0 * 0.1]), lower, upper)
        if ref is None:
            assert status == rg.Status.Infeasible, trial
            continue
        assert status == rg.Status.Solved, trial
        solved += 1
        np.testing.assert_allclose(out.qdot, ref, atol=1e-7 * max(1.0, np.abs(ref).max()))
    assert solved > 30 and without_zero > 15


def test_bad_bounds_are_value_errors_and_limits_reset_them():
    f = make_filter(2, 2, 1.0, [])
    f.set_joint_velocity_bounds(np.array([0.1, -0.5]), np.array([0.2, 0.5]))
    with pytest.raises(ValueError, match="lower <= upper"):
        f.set_joint_velocity_bounds(np.array([0.3, 0.0]), np.array([0.2, 0.0]))
    with pytest.raises(ValueError, match="lower <= upper"):
        f.set_joint_velocity_bounds(np.array([-2.0, 0.0]), np.array([0.2, 0.0]))
    with pytest.raises(ValueError, match="lower <= upper"):
        f.set_joint_velocity_bounds(np.array([np.nan, 0.0]), np.array([0.2, 0.0]))
    with pytest.raises(ValueError, match="got 3 and 3, need 2"):
        f.set_joint_velocity_bounds(np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(f.joint_velocity_lower, [0.1, -0.5])  # unchanged by the refusals
    f.set_joint_velocity_limit(np.array([0.7, 0.7]))
    np.testing.assert_array_equal(f.joint_velocity_lower, [-0.7, -0.7])
    np.testing.assert_array_equal(f.joint_velocity_upper, [0.7, 0.7])
    # The properties are copies: writing into one changes nothing.
    f.joint_velocity_upper[:] = 100.0
    np.testing.assert_array_equal(f.joint_velocity_upper, [0.7, 0.7])
    s = rg.SafetyFilterSettings(task_dim=2, joint_dim=2)
    with pytest.raises(ValueError, match="without joint velocity limits"):
        rg.SafetyFilter(s, []).set_joint_velocity_bounds(np.zeros(2), np.full(2, 0.1))
