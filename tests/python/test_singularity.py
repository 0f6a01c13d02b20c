"""Singularity settings and diagnostics from Python (docs/singularity.md): SingularitySettings and its
validation, FilterOutput.sigma_max / sigma_range_min / max_abs_qdot / warnings against numpy's SVD,
damped execution against quadprog on the problem written independently in q̇, and the controller
forwarding the warnings (JointRateExtreme against the URDF limits)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import rangeguard as rg


def near_singular(rng, m, n, small=1e-4):
    U, _ = np.linalg.qr(rng.standard_normal((m, m)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    p = min(m, n)
    s = np.sort(rng.uniform(0.3, 1.5, p))[::-1]
    s[-1] = small
    S = np.zeros((m, n))
    S[:p, :p] = np.diag(s)
    return U @ S @ V.T


def test_defaults_and_binding_round_trip():
    s = rg.SafetyFilterSettings(task_dim=3, joint_dim=4)
    assert s.singularity.damping == 0.0 and s.singularity.damping_region == 0.0
    assert s.singularity.warning_sigma == 1e-3 and s.singularity.warning_joint_rate.size == 0
    g = rg.SingularitySettings(damping=0.1, damping_region=0.05, warning_sigma=0.01, warning_joint_rate=np.ones(4))
    s.singularity = g
    assert s.singularity.damping == 0.1 and s.singularity.damping_region == 0.05
    np.testing.assert_array_equal(s.singularity.warning_joint_rate, np.ones(4))
    assert "damping=0.1" in repr(s)
    s.validate()
    assert int(rg.FilterWarning.NearSingular) == 1 and int(rg.FilterWarning.JointRateExtreme) == 2


@pytest.mark.parametrize(
    "kwargs, mode, match",
    [
        (dict(damping=-0.1), rg.FeasibilityMode.RangeSpace, "singularity.damping"),
        (dict(damping=float("nan")), rg.FeasibilityMode.RangeSpace, "singularity.damping"),
        (dict(damping=0.1), rg.FeasibilityMode.Equality, "needs mode = range_space"),
        (dict(damping=0.1, damping_region=-1.0), rg.FeasibilityMode.RangeSpace, "damping_region"),
        (dict(warning_sigma=-1.0), rg.FeasibilityMode.RangeSpace, "warning_sigma"),
        (dict(warning_joint_rate=np.ones(3)), rg.FeasibilityMode.RangeSpace, "warning_joint_rate has 3 entries"),
        (dict(warning_joint_rate=np.array([1.0, 0.0])), rg.FeasibilityMode.RangeSpace, r"warning_joint_rate\[1\]"),
    ],
)
def test_invalid_settings_name_the_field(kwargs, mode, match):
    s = rg.SafetyFilterSettings(task_dim=2, joint_dim=2, mode=mode, singularity=rg.SingularitySettings(**kwargs))
    with pytest.raises(ValueError, match=match):
        s.validate()
    with pytest.raises(ValueError, match=match):
        rg.SafetyFilter(s, [])


def test_diagnostics_and_warnings_against_numpy():
    rng = np.random.default_rng(12)
    for case in range(30):
        m, n = int(rng.integers(2, 7)), int(rng.integers(2, 8))
        small = 10.0 ** rng.uniform(-6, -1)
        J = near_singular(rng, m, n, small)
        level = 10.0 ** rng.uniform(-5, -1)
        rate = np.full(n, 10.0 ** rng.uniform(-1, 2))
        u_nom = rng.standard_normal(m)
        sv = np.linalg.svd(J, compute_uv=False)
        p = min(m, n)
        qdot = np.linalg.pinv(J, rcond=1e-9) @ u_nom  # no rows: q̇ = J† u_nom
        near = sv[p - 1] < level
        extreme = bool(np.any(np.abs(qdot) > rate))
        names = (["near_singular"] if near else []) + (["joint_rate_extreme"] if extreme else [])
        # The SVD reports exact singular values; the default Qr reports certified bounds on its QR steps
        # (σ_min ≥ warning_sigma certified), and the same warnings.
        for dec in (rg.Decomposition.Svd, rg.Decomposition.Qr):
            f = rg.SafetyFilter(rg.SafetyFilterSettings(
                task_dim=m, joint_dim=n, rank=rg.RankSettings(decomposition=dec),
                singularity=rg.SingularitySettings(warning_sigma=level, warning_joint_rate=rate)), [])
            out = f.filter(J, np.zeros(m), u_nom)
            assert out.ok
            assert out.sigma_exact == (not f.range_basis.used_qr) and (out.sigma_exact or dec == rg.Decomposition.Qr)
            if out.sigma_exact:
                assert out.sigma_max == pytest.approx(sv[0], rel=1e-12)
                assert out.sigma_range_min == pytest.approx(sv[p - 1], rel=1e-8, abs=1e-14)
            else:
                assert out.sigma_range_min <= sv[p - 1] * (1 + 1e-12) <= np.sqrt(p) * out.sigma_range_min * (1 + 1e-11)
                assert sv[0] <= out.sigma_max * (1 + 1e-12) <= np.sqrt(p) * sv[0] * (1 + 1e-11)
                assert out.sigma_range_min >= level  # the QR path is taken only above the warning level
            assert out.max_abs_qdot == pytest.approx(np.max(np.abs(qdot)), rel=1e-6)
            assert bool(out.warnings & rg.FilterWarning.NearSingular) == near, case
            assert bool(out.warnings & rg.FilterWarning.JointRateExtreme) == extreme, case
            assert out.warning_names == names


def _reference_damped(J, u_nom, lam, G, kh, qlim):
    """min ½‖J q̇ − u_nom‖² + ½λ²‖q̇‖² over q̇ = V_r c, s.t. −G J q̇ ≤ κh, |q̇| ≤ qlim (quadprog)."""
    import quadprog

    _, s, Vt = np.linalg.svd(J)
    r = int(np.sum(s > max(1e-12, 1e-8 * s[0])))
    Vr = Vt[:r].T
    JV = J @ Vr
    H = JV.T @ JV + lam**2 * np.eye(r)
    a = JV.T @ u_nom
    # quadprog: min ½xᵀHx − aᵀx s.t. Cᵀx ≥ b
    C = np.vstack([G @ JV, -Vr, Vr]).T
    b = np.concatenate([-kh, -qlim, -qlim])
    c = quadprog.solve_qp(H, a, C, b, 0)[0]
    return Vr @ c


def test_damped_execution_matches_quadprog_and_certifies_the_executed_velocity():
    pytest.importorskip("quadprog")
    rng = np.random.default_rng(7)
    active = 0
    for case in range(40):
        m, n = 6, int(rng.integers(5, 8))
        J = near_singular(rng, m, n, 10.0 ** rng.uniform(-5, -2))
        lam = 10.0 ** rng.uniform(-2.5, -0.5)
        normal = rng.standard_normal(3)
        normal /= np.linalg.norm(normal)
        x = rng.standard_normal(m)
        h0 = rng.uniform(0.0, 0.05)
        wall = rg.HalfSpace(normal=normal, d=float(normal @ x[:3]) - h0, kappa=10.0, offset=0, name="wall")
        qlim = np.full(n, rng.uniform(0.5, 3.0))
        f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=m, joint_dim=n, joint_velocity_limit=qlim,
                                                    singularity=rg.SingularitySettings(damping=lam)), [wall])
        u_nom = 2.0 * rng.standard_normal(m)
        out = f.filter(J, x, u_nom)
        assert out.ok, out.reason
        G = np.zeros((1, m))
        G[0, :3] = normal
        ref = _reference_damped(J, u_nom, lam, G, np.array([10.0 * h0]), qlim)
        np.testing.assert_allclose(out.qdot, ref, atol=1e-6 * (1 + np.linalg.norm(ref)))
        u_exec = J @ np.asarray(out.qdot)
        np.testing.assert_allclose(out.u_exec, u_exec, atol=1e-12 * (1 + np.linalg.norm(u_exec)))
        assert -normal @ u_exec[:3] <= 10.0 * h0 + 1e-9
        active += int(out.num_active > 0)
    assert active >= 5


def test_controller_forwards_warnings_and_checks_the_urdf_limits():
    pytest.importorskip("pybullet_data")
    from rangeguard._core import robot as cr
    from rangeguard.robot import RobotModel

    robot = RobotModel("pybullet_data:kuka_iiwa/model.urdf", locked_joints=["lbr_iiwa_joint_2"])
    q = np.array([0.3, 0.0, 0.4, 1e-3, 0.5, 0.8, 0.1])  # elbow almost straight: near its singularity
    results = {}
    for source in (cr.VelocityLimitSource.Urdf, cr.VelocityLimitSource.Unlimited):
        s = cr.ControllerSettings()
        fs = s.filter
        fs.singularity = rg.SingularitySettings(warning_sigma=1e-2)
        fs.dt = 0.01  # the control period (the controller's default strict step needs it)
        s.filter = fs
        s.velocity_limits = source
        s.gains = {"position": 1.0, "orientation": 1.0}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ctrl = cr.SafeVelocityController(robot.cpp, cr.PoseTask(robot.cpp, "lbr_iiwa_link_7", np.eye(3), "ee"), s)
        out = ctrl.step_nominal(q, np.array([0.0, 0.0, -0.3, 0.2, 0.0, 0.0]))
        assert out.ok, out.reason
        assert out.warnings == out.filter.warnings
        sv = np.linalg.svd(out.J, compute_uv=False)
        assert out.filter.sigma_range_min == pytest.approx(sv[sv > 1e-8 * sv[0]][-1], rel=1e-8)
        assert out.filter.sigma_min == pytest.approx(sv[-1], abs=1e-12)
        results[source] = out
    urdf = np.asarray(robot.velocity_limits)[[0, 2, 3, 4, 5, 6]]
    lim_out, unl_out = results[cr.VelocityLimitSource.Urdf], results[cr.VelocityLimitSource.Unlimited]
    assert lim_out.warnings & rg.FilterWarning.NearSingular
    assert not lim_out.warnings & rg.FilterWarning.JointRateExtreme
    assert np.all(np.abs(lim_out.filter.qdot) <= urdf * (1 + 1e-9))
    assert np.any(np.abs(unl_out.filter.qdot) > urdf)  # unlimited: beyond what the arm can do ...
    assert unl_out.warnings & rg.FilterWarning.JointRateExtreme  # ... and flagged


def test_singularity_command_compares_the_options(tmp_path):
    pytest.importorskip("pybullet_data")
    from rangeguard.cli import main

    assert main(["singularity", "--runs", "1", "--steps", "60", "--stride", "60", "--options",
                 "off,damped:0.05:0.05,floor:0.01", "--out", str(tmp_path)]) == 0
    import json

    res = json.loads((tmp_path / "singularity.json").read_text())
    rows = res["closed_loop"]["rows"]
    assert set(rows) == {"off (unlimited)", "off", "damped:0.05:0.05", "floor:0.01"}
    for label, r in rows.items():
        assert r["failed_runs"] == 0 and r["steps"] == 2 * 60
        assert r["max_certificate"] <= 1e-9, label  # the executed velocity satisfies the row in every option
        if label != "off (unlimited)":
            assert r["max_qdot_over_urdf"] <= 1 + 1e-9 and r["joint_rate_extreme_steps"] == 0
    stress = res["stress"]["rows"]
    assert all(r["solved"] == r["samples"] == 40 for r in stress.values())
    assert all(r["max_abs_qdot"] <= 0.5 * (1 + 1e-9) for r in stress.values())
    # the region leaves the benign samples as the paper's QP: bit for bit on the same decomposition path, to
    # rounding where the default Qr certifies a benign sample for "off" but not above the region's floor
    assert stress["damped:0.05:0.05"]["benign_rms"] == pytest.approx(stress["off"]["benign_rms"], rel=1e-12)
    with pytest.raises(SystemExit):
        main(["singularity", "--options", "damped:-1"])
