"""Bindings: status lists, settings validation, filters from Python, examples 1 and 2, CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest

import rangeguard as rg
from rangeguard.experiments.examples import example1_result, example2_runs


def test_status_lists_match_cpp():
    cpp = list(rg.all_statuses())  # kAllStatuses from the C++ header
    bound = list(rg.Status.__members__.values())
    assert cpp == bound
    names = [rg.status_to_string(s) for s in cpp]
    assert len(set(names)) == len(names) and "unknown" not in names
    assert int(rg.Status.Solved) == 0
    assert all((int(s) >= 0) == rg.is_success(s) for s in cpp)


def test_feasibility_mode_names_round_trip():
    for mode in rg.FeasibilityMode.__members__.values():
        assert rg.feasibility_mode(rg.feasibility_mode_name(mode)) == mode
    with pytest.raises(ValueError, match="allowed: none, nullspace_pair, equality, range_space"):
        rg.feasibility_mode("projected")


def test_example1_matches_paper():
    r = example1_result()
    np.testing.assert_allclose(r["baseline"]["u_hat"], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(r["baseline"]["u_exec"], [-0.5, 0.5], atol=1e-12)
    assert not r["baseline"]["barrier_satisfied_executed"]
    np.testing.assert_allclose(r["proposed"]["u"], [-0.1, 0.1], atol=1e-12)
    np.testing.assert_allclose(r["proposed"]["u_exec"], [-0.1, 0.1], atol=1e-12)
    assert r["proposed"]["barrier_satisfied_executed"]


def test_example2_gain_bound():
    res = example2_runs()
    by_kappa = {r["kappa"]: r for r in res["runs"]}
    assert by_kappa[1.0]["safe"] and by_kappa[15.0]["safe"]
    assert not by_kappa[25.0]["safe"] and not by_kappa[40.0]["safe"]
    # kappa > 1/dt oscillates: h changes sign more than once
    for k in (25.0, 40.0):
        h = np.array(by_kappa[k]["h"])
        assert np.count_nonzero(np.diff(np.sign(h)) != 0) >= 2


def test_sample_time_guard_message():
    s = rg.SafetyFilterSettings(task_dim=2, joint_dim=2, dt=0.05)
    with pytest.raises(ValueError, match=r"1/dt = 20"):
        rg.SafetyFilter(s, [rg.SphereObstacle(center=np.zeros(2), radius=0.2, kappa=25.0)])
    s.allow_kappa_above_sample_bound = True
    rg.SafetyFilter(s, [rg.SphereObstacle(center=np.zeros(2), radius=0.2, kappa=25.0)])


def test_configuration_errors():
    with pytest.raises(ValueError, match="radius"):
        rg.SphereObstacle(center=np.zeros(3), radius=-1.0, kappa=1.0)
    with pytest.raises(ValueError, match="kappa"):
        rg.HalfSpace(normal=np.array([0.0, 0.0, 1.0]), d=0.0, kappa=0.0)
    with pytest.raises(ValueError, match="weight"):
        rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=2, weight=-np.eye(3)))
    with pytest.raises(ValueError, match="joint_velocity_limit"):
        rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=2, joint_velocity_limit=np.ones(3)))


def test_filter_from_python_modes_agree_and_invalid_input():
    rng = np.random.default_rng(3)
    J = rng.standard_normal((6, 4))
    x = rng.standard_normal(6)
    wall = rg.HalfSpace(normal=np.array([0.0, 0.0, 1.0]), d=x[2] - 0.05, kappa=2.0)
    u_nom = rng.standard_normal(6)
    outs = {}
    for name in ("nullspace_pair", "equality", "range_space"):
        f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=6, joint_dim=4, mode=rg.feasibility_mode(name),
                                                    joint_velocity_limit=np.full(4, 2.0)), [wall])
        out = f.filter(J, x, u_nom)
        assert out.status == rg.Status.Solved
        np.testing.assert_allclose(out.u_exec, out.u, atol=1e-9)
        np.testing.assert_allclose(out.hdot, [out.u_exec[2]], atol=1e-12)
        assert out.hdot[0] + 2.0 * out.h[0] >= -1e-9
        outs[name] = out.u
        prob = f.build_problem(J, x, u_nom)
        assert prob.num_variables == (4 if name == "range_space" else 6)
    np.testing.assert_allclose(outs["nullspace_pair"], outs["range_space"], atol=1e-8)
    np.testing.assert_allclose(outs["equality"], outs["range_space"], atol=1e-8)
    bad = f.filter(J, np.full(6, np.nan), u_nom)
    assert bad.status == rg.Status.InvalidInput
    assert np.all(bad.u == 0) and np.all(bad.qdot == 0)


def test_general_inequality_callback():
    # c(x) = 1 - |x|^2 >= 0 through a Python callable
    def c(x):
        return 1.0 - x @ x, -2.0 * x

    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=2, joint_dim=2), [rg.GeneralInequality(c, 2, 1.0)])
    out = f.filter(np.eye(2), np.array([0.9, 0.0]), np.array([5.0, 0.0]))
    assert out.status == rg.Status.Solved
    assert out.hdot[0] + 1.0 * out.h[0] >= -1e-9

    def broken(x):
        raise RuntimeError("sensor lost")

    f2 = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=2, joint_dim=2), [rg.GeneralInequality(broken, 2, 1.0)])
    # The step fails (InvalidInput, BarrierCallbackFailed) and the exception is re-raised (docs/robustness.md).
    with pytest.raises(RuntimeError, match="sensor lost"):
        f2.filter(np.eye(2), np.zeros(2), np.ones(2))


def test_joint_space_filter_singular_hessian():
    J = np.random.default_rng(1).standard_normal((6, 7))
    f = rg.JointSpaceFilter(rg.JointSpaceFilterSettings(task_dim=6, joint_dim=7))
    out = f.filter(J, np.zeros(6), np.ones(6))
    assert out.status == rg.Status.NotPositiveDefinite
    assert np.all(out.qdot == 0)
    f = rg.JointSpaceFilter(rg.JointSpaceFilterSettings(task_dim=6, joint_dim=7, regularization=1e-6))
    assert f.filter(J, np.zeros(6), np.ones(6)).status == rg.Status.SolvedRegularized


def test_se3_bound():
    xi = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    np.testing.assert_allclose(rg.se3.log_se3(rg.se3.exp_se3(xi)), xi, atol=1e-12)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "rangeguard.cli", *args], capture_output=True, text=True, check=True)


def test_cli_example1_json():
    data = json.loads(_cli("example1", "--json").stdout)
    np.testing.assert_allclose(data["baseline"]["u_hat"], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(data["baseline"]["u_exec"], [-0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(data["proposed"]["u"], [-0.1, 0.1], atol=1e-12)
    np.testing.assert_allclose(data["proposed"]["u_exec"], [-0.1, 0.1], atol=1e-12)


def test_cli_example2_json(tmp_path):
    data = json.loads(_cli("example2", "--json", "--out", str(tmp_path), "--kappa", "1,25").stdout)
    assert data["dt"] == 0.05
    assert [r["kappa"] for r in data["runs"]] == [1.0, 25.0]
    assert [r["safe"] for r in data["runs"]] == [True, False]
    assert (tmp_path / "example2.png").stat().st_size > 1000


def test_type_stubs_cover_public_api():
    from pathlib import Path

    stub = Path(rg._core.__file__).parent / "_core" / "__init__.pyi"  # beside the extension
    text = stub.read_text()
    assert (Path(rg.__file__).parent / "py.typed").is_file()
    assert "from . import se3" in text
    for name in rg.__all__:
        if name in ("se3", "__version__"):
            continue
        assert f"class {name}" in text or f"def {name}(" in text, name
    assert "def log_se3(" in (stub.parent / "se3.pyi").read_text()


def test_reprs_are_informative():
    s = rg.SafetyFilterSettings(task_dim=6, joint_dim=5, dt=0.005)
    assert "task_dim=6" in repr(s) and "range_space" in repr(s)
    f = rg.SafetyFilter(s, [rg.HalfSpace(normal=np.array([0.0, 0.0, 1.0]), d=0.0, kappa=1.0)])
    assert "barriers=1" in repr(f)
    assert "rank=" in repr(f.range_basis)
