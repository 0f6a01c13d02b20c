"""Short-horizon checks of the Table II stress test and of `rangeguard bench`.

What is checked is what the code computes: the singular posture of the stress trajectory, σ_min
as reported against an independent SVD, the singular joint-space Hessian, the accuracy and
agreement counting, the C++ benchmark JSON parsing, and that every JSON output parses.
"""

import argparse
import json
import math
import os

import numpy as np
import pytest

import rangeguard as rg
from rangeguard.experiments import bench, stress


@pytest.fixture(scope="module")
def spec():
    return stress.load_stress_spec()


@pytest.fixture(scope="module")
def samples(spec):
    # 300 samples spread over the whole 12 s (both closest approaches are multiples of 8)
    return stress.generate_samples(spec, stride=8)


# ---------------------------------------------------------------------- the stress trajectory
def test_spec_is_the_table2_setup(spec):
    assert spec.samples == 2400
    assert spec.dt == pytest.approx(0.005)
    assert spec.duration == pytest.approx(12.0)
    assert spec.n == 7
    np.testing.assert_array_equal(spec.joint_velocity_limit, np.full(7, 0.5))
    assert spec.weight is None  # W = I6
    assert spec.osqp == {"eps_abs": 1e-6, "eps_rel": 1e-6}
    assert spec.accuracy_tolerance == pytest.approx(1e-4)
    assert spec.raw["elbow_singular_q4"] == pytest.approx(-stress.elbow_singular_angle(), abs=1e-12)


def test_elbow_posture_is_singular(spec):
    """q4 = −q4_s with q5 = 0 gives rank J = 5 whatever q1, q2, q3, q6, q7 (the documented family)."""
    robot, task = stress.make_robot_and_task(spec)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(0.6 * robot.lower_limits, 0.6 * robot.upper_limits)
        q[3], q[4] = -stress.elbow_singular_angle(), 0.0
        s = np.linalg.svd(task.jacobian(robot, q), compute_uv=False)
        assert s[-1] < 1e-8 * s[0], s
        q[3] -= 1e-3  # 1 mrad away: σ_min ≈ 0.142 · 1e-3
        s = np.linalg.svd(task.jacobian(robot, q), compute_uv=False)
        assert 0.5e-4 < s[-1] < 5e-4, s


def test_path_is_smooth_and_rests_at_waypoints(spec):
    for t, q in zip(spec.waypoint_times, spec.waypoints):
        qt, qd = spec.joint_path(t)
        np.testing.assert_allclose(qt, q, atol=1e-14)
        np.testing.assert_allclose(qd, 0.0, atol=1e-12)
    ts = np.arange(spec.samples) * spec.dt
    Q = np.array([spec.joint_path(t)[0] for t in ts])
    Qd = np.array([spec.joint_path(t)[1] for t in ts])
    # q̇ is the derivative of q (central differences) and stays below the joint-rate limit
    np.testing.assert_allclose((Q[2:] - Q[:-2]) / (2 * spec.dt), Qd[1:-1], atol=1e-4)
    assert np.max(np.abs(Qd)) < 0.5
    lo, hi = stress.make_robot_and_task(spec)[0].lower_limits, stress.make_robot_and_task(spec)[0].upper_limits
    assert np.all(Q >= lo) and np.all(Q <= hi)


def test_singularity_level_reached(samples):
    assert samples.sigma_min.min() < 1e-4
    assert samples.cond_JtJ.max() > 1e8
    assert samples.sigma_min.max() > 1e-2  # and well conditioned elsewhere


def test_sigma_min_equals_svd_and_filter(spec, samples):
    f = stress.make_filters(spec)["task_range"]
    fq = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=6, joint_dim=spec.n, weight=spec.weight,
                                                 joint_velocity_limit=spec.joint_velocity_limit, dt=spec.dt))
    exact = 0
    for i in range(0, len(samples.t), 17):
        J = samples.J[i]
        s = np.linalg.svd(J, compute_uv=False)
        assert samples.sigma_min[i] == pytest.approx(s[-1], rel=1e-12, abs=1e-18)
        assert samples.cond_JtJ[i] == pytest.approx((s[0] / s[-1]) ** 2, rel=1e-10)
        out = f.filter(J, samples.x[i], samples.u_nom[i])
        assert out.sigma_exact  # Table II's filters use the SVD, as the paper does (stress.make_filters)
        assert out.sigma_min == pytest.approx(s[-1], rel=1e-8, abs=1e-14)
        # The default decomposition (Qr): exact values on its SVD steps (near the singularity, where the
        # QR does not certify full rank), else the certified bound 1/‖R⁻¹‖_F ≤ σ_min ≤ √6/‖R⁻¹‖_F.
        o = fq.filter(J, samples.x[i], samples.u_nom[i])
        np.testing.assert_allclose(o.u, out.u, rtol=0, atol=1e-9 * (1 + np.max(np.abs(out.u))))
        if o.sigma_exact:
            assert o.sigma_min == pytest.approx(s[-1], rel=1e-8, abs=1e-14)
        else:
            assert o.sigma_min <= s[-1] * (1 + 1e-12) and s[-1] <= np.sqrt(6) * o.sigma_min * (1 + 1e-12)
        exact += o.sigma_exact
    assert 0 < exact < len(range(0, len(samples.t), 17))  # both kinds of step on this path
    k = int(np.argmin(samples.sigma_min))
    assert samples.t[k] == pytest.approx(4.0)


def test_problem_shapes_and_hessians(spec, samples):
    idx = [0, int(np.argmin(samples.sigma_min)), len(samples.t) - 1]
    sub = stress.StressSamples(samples.k[idx], samples.t[idx], samples.q[idx], samples.qdot_path[idx],
                               samples.x[idx], samples.J[idx], samples.u_nom[idx], samples.singular_values[idx])
    P = stress.build_problems(spec, sub)
    for i, j in enumerate(idx):
        J = samples.J[j]
        tr, tl, jt = P["task_range"][i], P["task_literal"][i], P["joint"][i]
        np.testing.assert_allclose(tr.H, np.eye(6), atol=0)
        np.testing.assert_allclose(tl.H, np.eye(6), atol=0)
        assert stress.hessian_condition(tr.H) == 1.0
        np.testing.assert_allclose(jt.H, J.T @ J, atol=1e-14)
        np.testing.assert_allclose(jt.g, -J.T @ samples.u_nom[j], atol=1e-14)
        # the joint-space Hessian is singular: rank 6 < 7, condition ~1/eps or infinite
        assert np.linalg.matrix_rank(jt.H) == 6
        assert stress.hessian_condition(jt.H) > 1e13
        np.testing.assert_allclose(jt.C, np.eye(7))
        np.testing.assert_allclose(jt.u, 0.5)
        # literal form rows are J† u (no ±Nᵀ rows while rank J = 6 = m)
        np.testing.assert_allclose(tl.C, np.linalg.pinv(J), atol=1e-6 * max(1.0, np.abs(tl.C).max()))
        res = rg.solve_qp(jt.H, jt.g, None, None, jt.C, jt.l, jt.u)
        assert res.status == rg.Status.NotPositiveDefinite
        res = rg.solve_qp(tr.H, tr.g, None, None, tr.C, tr.l, tr.u)
        assert res.status == rg.Status.Solved


# ---------------------------------------------------------------------- accuracy counting
def _box_qp():
    # min ½‖x‖² − (2, 0.3)·x s.t. −1 ≤ x ≤ 1: x* = (1, 0.3), f* = 0.5·1.09 − 2.09 = −1.545
    return (np.eye(2), np.array([-2.0, -0.3]), None, None, np.eye(2), -np.ones(2), np.ones(2))


def test_accuracy_check_counts_violation_and_gap():
    P = _box_qp()
    ref = stress.reference_solution(P, singular=False)
    np.testing.assert_allclose(ref["x"], [1.0, 0.3], atol=1e-9)
    assert ref["objective"] == pytest.approx(-1.545, abs=1e-12)
    ok = stress.accuracy_check(P, np.array([1.0, 0.3]), ref, 1e-4)
    assert not ok["failure"] and ok["violation"] == 0.0 and abs(ok["gap"]) < 1e-12
    viol = stress.accuracy_check(P, np.array([1.0 + 2e-4, 0.3]), ref, 1e-4)
    assert viol["failure"] and viol["violation"] == pytest.approx(2e-4)
    gap = stress.accuracy_check(P, np.array([0.98, 0.3]), ref, 1e-4)  # feasible, f − f* = 0.0202
    assert gap["failure"] and gap["violation"] == 0.0 and gap["gap"] == pytest.approx(0.0202, rel=1e-6)
    small = stress.accuracy_check(P, np.array([1.0, 0.3 + 1e-3]), ref, 1e-4)  # gap ½·1e-6
    assert not small["failure"]


def test_singular_reference_uses_unique_objective():
    # H = [[1, 1], [1, 1]] (rank 1): min ½(x1 + x2 − 1)² over the box; any x1 + x2 = 1 is optimal
    H = np.ones((2, 2))
    P = (H, np.array([-1.0, -1.0]), None, None, np.eye(2), -np.ones(2), np.ones(2))
    ref = stress.reference_solution(P, singular=True)
    assert ref["objective"] == pytest.approx(-0.5, abs=1e-9)
    assert sum(ref["x"]) == pytest.approx(1.0, abs=1e-6)
    assert not stress.accuracy_check(P, np.array([0.9, 0.1]), ref, 1e-4)["failure"]  # another optimum


# ---------------------------------------------------------------------- Table II end to end (short)
def test_table2_short_run_and_files(spec, tmp_path):
    res = stress.compute_table2(spec, stride=8, max_samples=150)  # t in [0, 6) s: includes t = 4 s
    N = res["samples"]
    assert N == 150
    assert res["min_sigma_min"] == pytest.approx(res["per_sample"]["sigma_min"].min())
    assert res["min_sigma_min"] < 1e-4
    F = res["formulations"]
    assert F["task_range"]["cond_H_max"] == pytest.approx(1.0)
    assert F["joint"]["cond_H_median"] > 1e13
    bi = F["joint"]["solvers"]["builtin"]
    assert bi["solved"] == 0 and bi["statuses"] == {"not_positive_definite": N}
    for f in ("task_range", "task_literal"):
        s = F[f]["solvers"]["builtin"]
        assert s["solved"] == N and s["accuracy_failures"] == 0
    o = F["joint"]["solvers"]["osqp"]
    A = res["per_sample"]["arrays"]["joint"]
    # the summary counts are the per-sample flags
    assert o["accuracy_failures"] == int(np.sum(A["osqp_failure"] & A["osqp_solved"]))
    assert o["iterations_peak"] == int(A["osqp_iterations"][A["osqp_solved"]].max())
    assert o["solved"] == int(A["osqp_solved"].sum()) <= N
    files = stress.write_table2(res, tmp_path, spec, command="rangeguard table2 --samples 150", plot=True)
    summary = json.loads(open(files["json"]).read())
    assert summary["samples"] == N and "per_sample" not in summary
    with open(files["csv"]) as fh:
        lines = fh.read().strip().splitlines()
    assert len(lines) == N + 1 and lines[0].startswith("t,sigma_min,cond_JtJ")
    md = open(files["markdown"]).read()
    assert "Table II" in md and "| Singularity level |" in md and "rangeguard table2 --samples 150" in md
    assert os.path.getsize(files["png"]) > 1000
    assert json.loads(open(files["config"]).read())["name"] == "stress"


def test_run_table2_json(tmp_path, capsys):
    p = argparse.ArgumentParser()
    stress.add_table2_arguments(p)
    args = p.parse_args(["--stride", "40", "--samples", "30", "--no-plot", "--json", "--out", str(tmp_path)])
    assert stress.run_table2(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["samples"] == 30 and out["stride"] == 40
    assert set(out["formulations"]) == {"task_range", "task_literal", "joint"}
    assert (tmp_path / "table2.md").is_file() and not (tmp_path / "table2.png").exists()


# ---------------------------------------------------------------------- bench
def test_agreement_counting(monkeypatch):
    seq = bench.stress_sequence(stride=200)  # 12 QPs
    N = len(seq.problems)
    tm = bench.time_solvers(seq, ["builtin", "quadprog"])
    assert tm["builtin"]["solved"].all() and tm["quadprog"]["solved"].all()
    assert np.all(tm["quadprog"]["diff"] <= bench.AGREEMENT_TOL)
    real = bench._solve

    def perturbed(name, P):
        r = real(name, P)
        if name == "quadprog":
            r.x = r.x + np.where(np.arange(len(r.x)) == 0, 2e-6, 0.0)  # just above the tolerance
        return r

    monkeypatch.setattr(bench, "_solve", perturbed)
    tm = bench.time_solvers(seq, ["builtin", "quadprog"])
    assert np.all(tm["quadprog"]["diff"] > bench.AGREEMENT_TOL)
    assert int(np.sum(tm["quadprog"]["diff"] > bench.AGREEMENT_TOL)) == N
    assert np.all(tm["builtin"]["diff"] == 0.0)


def test_time_solvers_takes_turns_on_blocks(monkeypatch):
    # The solvers take turns on blocks of QPs, the order reversed every block; every solver solves
    # every QP once per repeat, and the per-QP results land at the QP's index.
    seq = bench.stress_sequence(stride=200)  # 12 QPs
    N = len(seq.problems)
    calls = []
    real = bench._solve

    def recording(name, P):
        calls.append((name, next(i for i, Q in enumerate(seq.problems) if Q is P)))
        return real(name, P)

    monkeypatch.setattr(bench, "_solve", recording)
    tm = bench.time_solvers(seq, ["builtin", "quadprog", "daqp"], repeat=2, block=5)
    order = ["builtin", "quadprog", "daqp"]
    expected = []
    for rep in range(2):
        for b0 in range(0, N, 5):
            for s in (order if (b0 // 5) % 2 == 0 else order[::-1]):
                expected += [(s, i) for i in range(b0, min(N, b0 + 5))]
    assert calls == expected
    for s in order:
        assert tm[s]["solved"].all() and tm[s]["setup_solve_us"].shape == (N,)
        assert np.all(np.isfinite(tm[s]["setup_solve_us"]))
    assert np.all(tm["daqp"]["diff"] <= bench.AGREEMENT_TOL)
    with pytest.raises(ValueError, match="block must be >= 1"):
        bench.time_solvers(seq, order, block=0)


def test_scenario_sequence_is_what_the_filter_builds():
    seq = bench.scenario_sequence("S3", steps=20, qdot_limit=0.5, trajectories=["T1"])
    assert len(seq.problems) == 20 and seq.m == 9 and seq.n == 7 and seq.num_barrier_rows == 1
    P = seq.problems[5]
    assert P.num_variables == 7 and P.num_inequalities == 1 + 7  # wall + joint-rate rows
    np.testing.assert_allclose(P.u[1:], 0.5)
    fi, J, x, u_nom = seq.replay[5]
    out = seq.make_filter(fi).filter(J, x, u_nom)
    r = rg.solve_qp(P.H, P.g, None, None, P.C, P.l, P.u)
    assert out.status == rg.Status.Solved and r.status == rg.Status.Solved
    f = seq.make_filter(fi)
    f.build_problem(J, x, u_nom)
    U_r = np.asarray(f.range_basis.range)
    np.testing.assert_allclose(U_r @ r.x, out.u, atol=1e-9)


def test_cpp_filter_timings_from_the_extension():
    # The installed package times SafetyFilter::filter in C++ itself (no separately built binary).
    r = bench.cpp_filter_timings(quick=True, calls=300)
    assert r["calls"] == 300
    got = {(c["m"], c["n"], c["mode"], c["decomposition"], c["sequence"]) for c in r["cases"]}
    assert got == {(m, n, "range_space", dec, seq) for m, n in bench.CPP_SIZES for seq in ("smooth", "random")
                   for dec in ("svd", "qr")}
    for c in r["cases"]:
        assert c["failures"] == 0
        assert 0 < c["median_call_us"] <= c["p99_call_us"] <= c["max_call_us"]
        assert c["loop_us_per_call"] > 0
    goals = bench.evaluate_goals({"sequences": {}, "cpp_bench": r})
    assert set(goals) == {"median_filter_us_random_9x7", "median_filter_us_random_9x7_svd", "zero_heap_allocations"}
    for dec, suffix in (("qr", ""), ("svd", "_svd")):  # the default (Qr) and the SVD
        s3 = [c for c in r["cases"] if (c["m"], c["n"], c["sequence"], c["decomposition"]) == (9, 7, "random", dec)][0]
        assert goals["median_filter_us_random_9x7" + suffix]["value"] == s3["median_call_us"]
        assert goals["median_filter_us_random_9x7" + suffix]["goal"] == 3.0


def test_cpp_timing_loop_rejects_bad_sizes():
    from rangeguard import _timing

    for m, n, calls in ((2, 5, 10), (6, 0, 10), (6, 5, 0)):
        with pytest.raises(ValueError):
            _timing.time_filter_calls(m, n, "range_space", True, calls)
    with pytest.raises(ValueError):
        _timing.time_filter_calls(6, 5, "no_such_mode", True, 10)
    with pytest.raises(ValueError):
        _timing.time_filter_calls(6, 5, "range_space", True, 10, decomposition="lu")


def test_core_has_no_benchmark_code():
    from rangeguard import _core

    assert not hasattr(_core, "time_filter_calls")


def test_run_bench_json(tmp_path, capsys):
    p = argparse.ArgumentParser()
    bench.add_bench_arguments(p)
    args = p.parse_args(["--steps", "10", "--sequences", "S3,stress", "--quick", "--no-cpp", "--json",
                         "--out", str(tmp_path)])
    assert bench.run_bench(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["sequences"]) == {"S3", "stress"}
    s3 = out["sequences"]["S3"]
    assert s3["qps"] == 40 and set(s3["solvers"]) == set(bench.SOLVER_NAMES)
    b = s3["solvers"]["builtin"]
    assert b["ratio_to_builtin"] == pytest.approx(1.0) and b["disagreements"] == 0 and b["solved"] == 40
    assert s3["solvers"]["quadprog"]["timer"] == "wall" and s3["solvers"]["osqp"]["timer"] == "internal"
    assert s3["filter_total_us"]["median"] > 0
    assert s3["filter_total_us_svd"]["median"] > 0  # the same replay with the SVD instead of the default Qr
    assert "filter_total_us_svd" not in out["sequences"]["stress"]  # offered for the scenario sequences only
    assert "fallback" in out["end_to_end_source"]
    assert {"median_filter_us_S3_replay", "median_filter_us_S3_replay_svd"} <= set(out["goals"])
    assert (tmp_path / "bench.md").is_file()
    assert json.loads((tmp_path / "bench.json").read_text())["sequences"]["stress"]["qps"] == 600


def test_controller_step_timings():
    """The whole controller step at the S3 size with joint limits and 10 link spheres, timed in C++ and
    from Python; the C++ loop's steps are the same steps as step() (same q̇ on the same states)."""
    r = bench.controller_step_timings(steps=60)
    assert r["decomposition"] == "qr"
    assert r["steps"] == 60 and r["task_dim"] == 9 and r["n_active"] == 7
    assert r["configuration_rows"] == 2 * 7 + 10 and r["task_barrier_rows"] == 1
    assert r["failures"] == 0 and r["closed_loop_failures"] == 0
    for key in ("cpp_step_us", "cpp_filter_us", "cpp_kinematics_us", "python_step_us"):
        assert 0 < r[key]["median"] <= r[key]["p99"] <= r[key]["max"], key
    # (no comparison of timings here: on a loaded machine any order can happen; bench.md reports them)
    goals = bench.evaluate_goals({"sequences": {}, "controller": r})
    assert goals["controller_step_median_us_cpp"]["value"] == r["cpp_step_us"]["median"]
    assert goals["controller_step_median_us_python"]["goal"] == 40.0
    text = bench.format_bench({"quick": True, "repeat": 1, "machine": {"platform": "x", "cpus": 2}, "sequences": {},
                               "cpp_bench": {}, "controller": r, "goals": goals, "end_to_end_source": "x",
                               "wall_time_s": 1.0})
    assert "Whole controller step" in text and "filter alone" in text
    # The same case with RankSettings.decomposition = Svd: the same steps, reported as its own goal.
    rs = bench.controller_step_timings(steps=60, decomposition="svd")
    assert rs["decomposition"] == "svd" and rs["failures"] == 0 and rs["closed_loop_failures"] == 0
    goals = bench.evaluate_goals({"sequences": {}, "controller": r, "controller_svd": rs})
    assert goals["controller_step_median_us_cpp_svd"]["value"] == rs["cpp_step_us"]["median"]


def test_time_steps_equals_step():
    import warnings

    from rangeguard.scenarios import Scenario, make_controller, make_robot

    sc = Scenario.from_dict(bench.controller_scenario(20))
    robot = make_robot(sc)
    tr = sc.trajectories[0]
    q0 = np.asarray(tr.q0, float)
    rng = np.random.default_rng(2)
    Q = q0 + 0.05 * rng.standard_normal((5, 7))
    Xd = np.zeros((5, 9))
    outs = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(2):
            outs.append(make_controller(sc, robot, tr))
    a, b = outs
    for k in range(5):
        Xd[k] = np.asarray(a.step(Q[k], np.zeros(9), np.zeros(9)).x) + 0.01
    steps = [a.step(Q[k], Xd[k], np.zeros(9)) for k in range(5)]
    t = b.time_steps(Q, Xd, np.zeros((5, 9)))
    assert t["failures"] == 0 and t["call_us"].shape == (5,)
    last = b.step(Q[4], Xd[4], np.zeros(9))
    np.testing.assert_allclose(np.asarray(last.qdot), np.asarray(steps[4].qdot), atol=1e-12)
    with pytest.raises(ValueError, match=r"q must be \(N, 7\)"):
        b.time_steps(Q[:, :6], Xd, np.zeros((5, 9)))


def test_interleave_script_runs_each_interpreter_and_prints_medians():
    # benchmarks/interleave.py (docs/bench.md quotes its output): one round with this interpreter
    # twice, as a user compares two builds; every number it prints is a positive time.
    import re
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "interleave.py"
    out = subprocess.run([sys.executable, str(script), "--rounds", "1", sys.executable, sys.executable],
                         check=True, capture_output=True, text=True, timeout=600).stdout
    rounds = [l for l in out.splitlines() if l.startswith("round 1")]
    assert len(rounds) == 2
    medians = out.split("medians over the rounds (us):")[1].strip().splitlines()
    assert len(medians) == 1  # the same interpreter twice is one entry
    values = [float(v) for v in re.findall(r"(?:smooth|random|step) ([0-9.]+)", medians[0])]
    assert len(values) == 3 and all(v > 0 for v in values)


@pytest.mark.parametrize("args, message", [
    (["--rounds", "0", "PY"], "--rounds must be >= 1"),
    (["--rounds", "1", "/nonexistent/python"], "cannot run /nonexistent/python"),
    (["--rounds", "1", "/bin/false"], "could not run the probe"),
])
def test_interleave_script_rejects_bad_arguments(args, message):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "interleave.py"
    args = [sys.executable if a == "PY" else a for a in args]
    run = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert message in run.stderr
    assert "Traceback" not in run.stderr


def test_dump_qps_script_writes_the_sequence_in_the_profile_qp_format(tmp_path):
    # benchmarks/dump_qps.py (the input of benchmarks/profile_qp, whose instruction counts
    # docs/bench.md quotes): run as a user does, then read back by the layout of qp_dump.hpp and
    # compared with the sequence it was built from.
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "dump_qps.py"
    out = tmp_path / "s3.bin"
    run = subprocess.run([sys.executable, str(script), "S3", "2", str(out)], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    problems = bench.scenario_sequence("S3", steps=2).problems
    assert f"{len(problems)} QPs" in run.stdout
    raw = out.read_bytes()
    count = int(np.frombuffer(raw[:8], np.int64)[0])
    assert count == len(problems)
    pos = 8
    for P in problems:
        n, neq, nin = (int(v) for v in np.frombuffer(raw[pos:pos + 24], np.int64))
        pos += 24
        assert (n, neq, nin) == (P.num_variables, P.num_equalities, P.num_inequalities)
        for a, shape in ((P.H, (n, n)), (P.g, (n,)), (P.A_eq, (neq, n)), (P.b_eq, (neq,)), (P.C, (nin, n)),
                         (P.l, (nin,)), (P.u, (nin,))):
            size = int(np.prod(shape))
            got = np.frombuffer(raw[pos:pos + 8 * size], np.float64).reshape(shape, order="F")
            pos += 8 * size
            np.testing.assert_array_equal(got, np.asarray(a, float).reshape(shape))
    assert pos == len(raw)
    bad = subprocess.run([sys.executable, str(script), "S3", "0", str(out)], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "steps must be >= 1" in bad.stderr


def test_random_qps_script_writes_a_readable_dump(tmp_path):
    # benchmarks/random_qps.py (input of profile_qp --results for bitwise before/after comparisons):
    # the same seed gives the same file, and the file parses by the layout of qp_dump.hpp.
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "random_qps.py"
    outs = [tmp_path / "a.bin", tmp_path / "b.bin"]
    for out in outs:
        run = subprocess.run([sys.executable, str(script), "7", "40", str(out)], capture_output=True, text=True,
                             timeout=120)
        assert run.returncode == 0, run.stderr
        assert "40 QPs written" in run.stdout
    raw = outs[0].read_bytes()
    assert raw == outs[1].read_bytes()
    assert int(np.frombuffer(raw[:8], np.int64)[0]) == 40
    pos, kinds = 8, set()
    for _ in range(40):
        n, neq, nin = (int(v) for v in np.frombuffer(raw[pos:pos + 24], np.int64))
        pos += 24
        assert 1 <= n <= 9 and 0 <= neq <= 2 and 0 <= nin <= 11
        H = np.frombuffer(raw[pos:pos + 8 * n * n], np.float64).reshape((n, n), order="F")
        kinds.add(bool(np.array_equal(H, np.eye(n))))
        pos += 8 * (n * n + n + neq * n + neq + nin * n + 2 * nin)
    assert pos == len(raw)
    assert kinds == {True, False}  # both H = I and other Hessians
    bad = subprocess.run([sys.executable, str(script), "7", "0", str(outs[0])], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "count must be >= 1" in bad.stderr


def test_qp_timing_order_script_reports_all_three_orders():
    # benchmarks/qp_timing_order.py (docs/bench.md, "Timing order"): every round reports a positive
    # DAQP / built-in ratio for each order, and the summary lists each order once; bad arguments exit 2.
    import re
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "qp_timing_order.py"
    run = subprocess.run([sys.executable, str(script), "--rounds", "2", "--steps", "5", "--sequences", "S1"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    for order in ("passes", "blocks", "interleaved"):
        rounds = [ln for ln in lines if re.match(rf"round [12] {order} ", ln)]
        assert len(rounds) == 2, run.stdout
        for ln in rounds:
            ratio, b, d = (float(v) for v in re.search(r"S1 ([\d.]+) \(([\d.]+) / ([\d.]+) us\)", ln).groups())
            assert ratio > 0 and b > 0 and d > 0
            # the ratio of the two medians, printed rounded to 0.01
            assert (d - 0.005) / (b + 0.005) - 0.005 <= ratio <= (d + 0.005) / (b - 0.005) + 0.005
        summary = [ln for ln in lines if ln.startswith(order + " ")]
        assert len(summary) == 1 and re.search(r"S1 [\d.]+ \[[\d.]+, [\d.]+\]", summary[0]), run.stdout
    for bad, msg in ((["--rounds", "0"], "--rounds must be >= 1"), (["--steps", "0"], "--steps must be >= 1"),
                     (["--sequences", "S9"], "unknown S9")):
        r = subprocess.run([sys.executable, str(script), *bad], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and msg in r.stderr, (bad, r.stderr)


def test_profile_controller_script_reports_the_replay_and_a_reproducible_digest():
    # benchmarks/profile_controller.py (docs/bench.md, "Profiling"): the replay's timings are
    # positive, the step-call count is the documented 2 STEPS (3 STEPS with --digest), the digest is the
    # same in two runs (the controller is deterministic) and changes with the run's length; bad
    # arguments exit 2.
    import re
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "profile_controller.py"

    def run(*args):
        r = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return r.stdout

    out = run("--steps", "20")
    step, filt, kin, fails = re.search(r"replay of 20 steps: median step ([\d.]+) us, filter ([\d.]+) us, "
                                       r"kinematics ([\d.]+) us, failures (\d+)", out).groups()
    assert float(step) > 0 and float(filt) > 0 and float(kin) > 0 and int(fails) == 0
    assert "step calls 40" in out and "digest" not in out
    digests = []
    for steps in ("20", "20", "21"):
        out = run("--steps", steps, "--digest")
        assert f"step calls {3 * int(steps)}" in out
        digests.append(re.search(r"digest ([0-9a-f]{64})", out).group(1))
    assert digests[0] == digests[1] != digests[2]
    bad = subprocess.run([sys.executable, str(script), "--steps", "0"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--steps must be >= 1" in bad.stderr


def test_compare_results_script_reports_the_largest_difference_and_status_mismatches(tmp_path):
    # benchmarks/compare_results.py (docs/bench.md, "Profiling") on two synthetic profile_filter
    # --results files (status, u, qdot, u_exec per call; M = 2, N = 1): the largest difference over
    # the calls with finite outputs, exit 1 when a status differs, 2 on a malformed file.
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "compare_results.py"
    a = np.array([[0, 1.0, 2.0, 3.0, 1.0, 2.0], [0, 0.5, 0.5, 0.5, 0.5, 0.5], [5, np.nan, np.nan, np.nan, np.nan, np.nan]])
    b = a.copy()
    b[0, 3] += 3e-13
    b[1, 1] -= 1e-14
    b[2, 1:] = 7.0  # a failed call in the first file: not compared
    fa, fb = tmp_path / "a.bin", tmp_path / "b.bin"
    a.tofile(fa)
    b.tofile(fb)

    def run(*args):
        return subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True, text=True, timeout=60)

    r = run(fa, fb, 2, 1)
    assert r.returncode == 0, r.stderr
    assert "3 calls, statuses equal" in r.stdout
    assert float(r.stdout.rsplit(":", 1)[1]) == pytest.approx(3e-13, rel=1e-2)
    b[1, 0] = 2
    b.tofile(fb)
    r = run(fa, fb, 2, 1)
    assert r.returncode == 1 and "statuses DIFFER" in r.stdout
    r = run(fa, fb, 3, 1)
    assert r.returncode == 2 and "not a whole number of 8-double records" in r.stderr


def test_profile_replay_script_replays_the_bench_sequence(tmp_path):
    # benchmarks/profile_replay.py (docs/bench.md, "Profiling"): the bench's replay of a
    # sequence's filter calls, --repeat passes of it (0: only the sequence is built), with either
    # decomposition; bad arguments exit 2.
    import subprocess
    import sys
    from pathlib import Path

    from rangeguard.experiments import bench

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "profile_replay.py"
    per_pass = len(bench.scenario_sequence("S1", steps=3).replay)
    assert per_pass > 0

    def run(*args):
        return subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True, text=True, timeout=120)

    for repeat, dec in ((2, "qr"), (1, "svd"), (0, "qr")):
        r = run("S1", 3, "--repeat", repeat, "--decomposition", dec)
        assert r.returncode == 0, r.stderr
        assert f"S1: {repeat * per_pass} replayed calls ({per_pass} per pass, {dec}), 0 not ok" in r.stdout
    r = run("S1", 0)
    assert r.returncode == 2 and "steps must be >= 1" in r.stderr
    r = run("S1", 3, "--repeat", -1)
    assert r.returncode == 2 and "--repeat must be >= 0" in r.stderr
    r = run("stress", 3)
    assert r.returncode == 2 and "invalid choice" in r.stderr
