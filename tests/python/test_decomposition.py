"""RankSettings.decomposition from Python (docs/range_basis.md): the QR path of RangeBasis against
numpy's SVD and pinv, its fallback to the SVD, the filter's step with Qr against the default Svd, the
certified sigma bounds in FilterOutput, and the scenario file's "decomposition" entry."""

from __future__ import annotations

import numpy as np
import pytest

import rangeguard as rg


def with_singular_values(rng, m, n, s):
    U, _ = np.linalg.qr(rng.standard_normal((m, m)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    S = np.zeros((m, n))
    S[: len(s), : len(s)] = np.diag(s)
    return U @ S @ V.T


def test_settings_round_trip_and_validation():
    s = rg.RankSettings()
    assert s.decomposition == rg.Decomposition.Qr and s.qr_sigma_floor == 0.0 and s.warm_start  # the default
    assert rg.SafetyFilterSettings(task_dim=2, joint_dim=2).rank.decomposition == rg.Decomposition.Qr
    s = rg.RankSettings(decomposition=rg.decomposition("svd"), qr_sigma_floor=0.2, warm_start=False)
    assert s.decomposition == rg.Decomposition.Svd and s.qr_sigma_floor == 0.2 and not s.warm_start
    assert rg.decomposition("svd") == rg.Decomposition.Svd and rg.decomposition("qr") == rg.Decomposition.Qr
    with pytest.raises(ValueError, match="allowed: 'svd', 'qr'"):
        rg.decomposition("cholesky")
    with pytest.raises(ValueError, match="qr_sigma_floor"):
        rg.RankSettings(qr_sigma_floor=-1.0)


@pytest.mark.parametrize("m,n", [(9, 7), (6, 5), (6, 7), (7, 7), (3, 8), (10, 2)])
def test_qr_basis_against_numpy(m, n):
    rng = np.random.default_rng(1000 + 10 * m + n)
    b = rg.RangeBasis(m, n, rg.RankSettings(decomposition=rg.Decomposition.Qr))
    for _ in range(5):
        s = rng.uniform(0.2, 2.0, min(m, n))
        J = with_singular_values(rng, m, n, s)
        assert b.compute(J) == rg.Status.Solved
        assert b.used_qr and b.rank == min(m, n) and b.sweeps == 0
        assert b.range_to_joint_upper_triangular == (m >= n)  # R^-1, or J^+ when wide
        ref = np.sort(s)[::-1]
        p = min(m, n)
        assert b.sigma_min_lower_bound <= ref[-1] * (1 + 1e-12)
        assert ref[-1] <= np.sqrt(p) * b.sigma_min_lower_bound * (1 + 1e-12)
        assert ref[0] <= b.sigma_max_upper_bound * (1 + 1e-12) <= np.sqrt(p) * ref[0] * (1 + 1e-11)
        np.testing.assert_allclose(b.singular_values, ref, rtol=1e-12)  # formed on demand
        np.testing.assert_allclose(b.pinv, np.linalg.pinv(J), atol=1e-12 * np.linalg.norm(np.linalg.pinv(J)))
        Ur = b.range
        Uref = np.linalg.svd(J)[0][:, :p]
        np.testing.assert_allclose(Ur @ Ur.T, Uref @ Uref.T, atol=1e-12)
        np.testing.assert_allclose(Ur.T @ Ur, np.eye(p), atol=1e-13)
        np.testing.assert_allclose(J @ np.asarray(b.pinv) @ Ur, Ur, atol=1e-12)
        if m > n:  # the complement from the Householder vectors
            N = b.nullspace
            np.testing.assert_allclose(J.T @ N, 0.0, atol=1e-12)
            np.testing.assert_allclose(N.T @ N, np.eye(m - n), atol=1e-13)


def test_qr_falls_back_to_the_svd():
    rng = np.random.default_rng(7)
    J = with_singular_values(rng, 9, 7, [2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0])  # rank 6
    b = rg.RangeBasis(9, 7, rg.RankSettings(decomposition=rg.Decomposition.Qr))
    assert b.compute(J) == rg.Status.Solved
    assert not b.used_qr and b.rank == np.linalg.matrix_rank(J) == 6 and b.sweeps > 0
    assert not b.range_to_joint_upper_triangular
    # A floor above σ_min: the SVD as well, with its exact values as the "bounds".
    J = with_singular_values(rng, 9, 7, np.linspace(1.0, 0.1, 7))
    b = rg.RangeBasis(9, 7, rg.RankSettings(decomposition=rg.Decomposition.Qr, qr_sigma_floor=0.5))
    assert b.compute(J) == rg.Status.Solved
    assert not b.used_qr and b.sigma_min_lower_bound == b.sigma_min == pytest.approx(0.1, rel=1e-12)


def test_filter_step_with_qr_equals_svd():
    rng = np.random.default_rng(11)
    m, n = 9, 7
    wall = rg.HalfSpace(normal=np.array([0.0, 0.0, 1.0]), d=0.0, kappa=20.0, offset=0, name="wall")
    common = dict(task_dim=m, joint_dim=n, joint_velocity_limit=np.full(n, 0.5), dt=0.005)
    fs = rg.SafetyFilter(rg.SafetyFilterSettings(**common, rank=rg.RankSettings(decomposition=rg.Decomposition.Svd)),
                         [wall])
    fq = rg.SafetyFilter(rg.SafetyFilterSettings(**common), [wall])  # the default: Qr
    J0 = with_singular_values(rng, m, n, rng.uniform(0.3, 1.5, n))
    dJ = 0.02 * rng.standard_normal((m, n))
    active = 0
    for k in range(40):
        J = J0 + np.sin(0.1 * k) * dJ
        x = np.concatenate([[0.0, 0.0, 0.05 + 0.01 * np.cos(0.2 * k)], rng.standard_normal(m - 3) * 0.1])
        u_nom = rng.standard_normal(m)
        u_nom[2] = -1.0  # towards the wall: the barrier row is active at times
        a, b = fs.filter(J, x, u_nom), fq.filter(J, x, u_nom)
        assert a.status == b.status == rg.Status.Solved
        np.testing.assert_allclose(b.u, a.u, atol=1e-12)
        np.testing.assert_allclose(b.qdot, a.qdot, atol=1e-12)
        np.testing.assert_allclose(b.u_exec, a.u_exec, atol=1e-12)
        assert a.sigma_exact and not b.sigma_exact and fq.range_basis.used_qr
        sv = np.linalg.svd(J, compute_uv=False)
        assert b.sigma_min <= sv[-1] * (1 + 1e-12) and sv[-1] <= np.sqrt(n) * b.sigma_min * (1 + 1e-12)
        assert sv[0] <= b.sigma_max * (1 + 1e-12) and b.sigma_range_min == b.sigma_min
        assert a.sigma_min == pytest.approx(sv[-1], rel=1e-12)
        active += b.num_active > 0
    assert active > 0


def test_scenario_decomposition_entry():
    import warnings

    from rangeguard.experiments import bench
    from rangeguard.scenarios import Scenario, ScenarioError, make_controller, make_robot

    d = bench.controller_scenario(20, "svd")
    sc = Scenario.from_dict(d)
    assert sc.decomposition == "svd" and Scenario.from_dict(bench.controller_scenario(20)).decomposition == "qr"
    no_entry = dict(d)
    del no_entry["decomposition"]
    assert Scenario.from_dict(no_entry).decomposition == "qr"  # the default of a scenario file
    robot = make_robot(sc)
    tr = sc.trajectories[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl = make_controller(sc, robot, tr, "proposed")
    assert ctrl.settings.filter.rank.decomposition == rg.Decomposition.Svd
    bad = dict(d, decomposition="lu")
    with pytest.raises(ScenarioError, match="decomposition 'lu' is not allowed"):
        Scenario.from_dict(bad)
