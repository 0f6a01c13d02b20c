"""Scenario files S1-S3, short-horizon smoke runs on both simulators, and a reduced `reproduce`."""

import argparse
import csv
import math

import numpy as np
import pytest

import rangeguard as rg
from rangeguard.experiments.panda import run_metrics, run_trajectory
from rangeguard.scenarios import make_robot, make_task
from rangeguard.experiments.reproduce import add_reproduce_arguments, run_reproduce
from rangeguard.robot import RobotModel
from rangeguard.scenarios import load_scenario, position_target
from rangeguard.sim import make_simulator
from rangeguard.tasks import PoseTask

SCENARIOS = ["S1", "S2", "S3"]
SIMS = ["kinematic", "pybullet"]


@pytest.fixture(scope="module")
def scenarios():
    return {n: load_scenario(n) for n in SCENARIOS}


def test_scenario_files_follow_the_paper(scenarios):
    s1, s2, s3 = scenarios["S1"], scenarios["S2"], scenarios["S3"]
    for s in scenarios.values():
        assert len(s.trajectories) == 4
        assert s.dt == 0.005 and s.steps == int(round(s.duration / s.dt))
        for tr in s.trajectories:
            for b in s.barriers_for(tr):
                assert b.kappa <= 1.0 / s.dt
    assert s1.locked_joints == ["panda_joint3", "panda_joint5"] == s2.locked_joints
    assert s3.locked_joints == []
    assert all(not s1.barriers_for(t) for t in s1.trajectories)
    robot = make_robot(s3)
    task = make_task(s3, robot, np.asarray(s3.trajectories[0].q0))
    assert task.dim == 9 and task.offset("link4", "position") == 6


def test_s2_wall_lies_between_start_and_target(scenarios):
    s2 = scenarios["S2"]
    robot = make_robot(s2)
    for tr in s2.trajectories:
        (wall,) = s2.barriers_for(tr)
        n = np.asarray(wall.normal)
        p0 = robot.frame_position(np.asarray(tr.q0), "panda_grasptarget")
        assert n @ p0 - wall.d > 0  # the start is safe
        spec = tr.targets["ee"]["position"]
        hs = [n @ position_target(spec, t)[0] - wall.d for t in np.linspace(0, spec["period"], 50)]
        assert max(hs) < 0  # the target trajectory lies beyond the wall


def test_position_target_velocity_is_the_derivative():
    for kind in ("ellipse", "figure8"):
        spec = {"type": kind, "center": [0.1, 0.2, 0.3], "u": [0.1, 0, 0.02], "v": [0, 0.05, 0], "period": 3.0, "phase": 0.4}
        for t in (0.0, 0.7, 2.2):
            p, v = position_target(spec, t)
            fd = (position_target(spec, t + 1e-6)[0] - position_target(spec, t - 1e-6)[0]) / 2e-6
            np.testing.assert_allclose(v, fd, atol=1e-6)


def test_bad_scenario_is_rejected(scenarios):
    from rangeguard.scenarios import Scenario

    raw = dict(scenarios["S2"].raw)
    raw["dt"] = 0.5  # κ = 5 > 1/Δt = 2
    with pytest.raises(ValueError, match="1/Δt"):
        Scenario.from_dict(raw)
    with pytest.raises(ValueError, match="not found"):
        load_scenario("S99")


@pytest.mark.parametrize("sim", SIMS)
@pytest.mark.parametrize("name", SCENARIOS)
def test_smoke_every_scenario_and_simulator(scenarios, name, sim):
    s = scenarios[name]
    for method in ("baseline", "proposed"):
        log = run_trajectory(s, 0, method, sim, steps=40)
        assert np.all(np.isfinite(log.q)) and np.all(np.isfinite(log.u_exec))
        assert np.all(log.status >= 0)
        assert np.all(log.rank == log.meta["joint_dim"])
        m = run_metrics(log)
        assert m["steps"] == 40 and m["failures"] == 0
        if method == "proposed":  # what the QP certifies is what is executed
            assert m["max_u_mismatch"] < 1e-9
        if s.barriers_for(s.trajectories[0]):
            assert log.h[0].min() > 0
        else:
            assert math.isnan(m["violation_rate"])
        # locked joints do not move
        for j in s.locked_joints:
            assert np.all(log.qdot[:, make_robot(s).joint_index(j)] == 0.0)


def test_s1_methods_execute_the_same_motion(scenarios):
    s = scenarios["S1"]
    a = run_trajectory(s, 1, "baseline", "kinematic", steps=200)
    b = run_trajectory(s, 1, "proposed", "kinematic", steps=200)
    np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-9)
    assert run_metrics(a)["qp_cost"] < 1e-12 < run_metrics(b)["qp_cost"]


def test_feasible_modes_agree(scenarios):
    s = scenarios["S2"]
    logs = [run_trajectory(s, 3, m, "kinematic", steps=150) for m in ("proposed", "equality", "nullspace_pair")]
    for other in logs[1:]:
        np.testing.assert_allclose(other.qdot, logs[0].qdot, atol=1e-6)


def test_s3_baseline_breaks_the_elbow_wall_and_proposed_does_not(scenarios):
    s = scenarios["S3"]
    base = run_metrics(run_trajectory(s, 0, "baseline", "kinematic", steps=400))
    prop = run_metrics(run_trajectory(s, 0, "proposed", "kinematic", steps=400))
    assert base["min_h"] < -1e-3
    assert prop["min_h"] > -1e-4


def test_simulators_agree_for_a_short_run(scenarios):
    s = scenarios["S3"]
    a = run_trajectory(s, 2, "proposed", "kinematic", steps=100)
    b = run_trajectory(s, 2, "proposed", "pybullet", steps=100)
    assert np.max(np.abs(a.q - b.q)) < 5e-3


def test_simulators_interface_and_another_urdf():
    r = RobotModel("pybullet_data:kuka_iiwa/model.urdf")
    assert r.nq == 7
    q0 = np.array([0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0])
    qdot = np.array([0.1, -0.1, 0.05, 0.2, -0.1, 0.1, 0.3])
    for name in SIMS:
        with make_simulator(name, r, 0.005, q0=q0) as sim:
            np.testing.assert_allclose(sim.q(), q0, atol=1e-12)
            for _ in range(20):
                sim.step(qdot)
            np.testing.assert_allclose(sim.q(), q0 + 0.1 * qdot, atol=2e-3)
            with pytest.raises(ValueError):
                sim.step(np.zeros(3))
    # a filter step on the KUKA with a pose task and a wall, nothing robot-specific
    frame = r.model.frames[-1].name
    t = PoseTask(frame, reference_rotation=r.frame_pose(q0, frame).rotation)
    x, J = t.evaluate(r, q0)
    wall = rg.HalfSpace(normal=np.array([0.0, 0.0, 1.0]), d=x[2] - 0.01, kappa=5.0, offset=0, name="floor")
    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=6, joint_dim=7, dt=0.005), [wall])
    out = f.filter(J, x, np.array([0, 0, -1.0, 0, 0, 0]))
    assert rg.is_success(out.status) and out.hdot[0] >= -5.0 * 0.01 - 1e-9


def test_reduced_reproduce(tmp_path):
    parser = add_reproduce_arguments(argparse.ArgumentParser())
    args = parser.parse_args(["--out", str(tmp_path), "--steps", "30", "--trajectories", "T1,T2", "--quiet",
                              "--quick-measurements"])
    assert run_reproduce(args) == 0
    for f in ("table3.md", "table3.csv", "table3_all_simulators.csv", "runs.csv", "report.md", "config.json",
              "example2.png", "fig5_S1.png", "fig6_S2.png", "fig7_S3.png", "fig7_S3_kinematic.png",
              "table2.md", "table2.csv", "bench.md"):
        assert (tmp_path / f).is_file(), f
    with open(tmp_path / "table3.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 3  # one per scenario x method (PyBullet)
    assert {r["simulator"] for r in rows} == {"pybullet"}
    assert {(r["scenario"], r["method"]) for r in rows} == {(s, m) for s in ("S1", "S2", "S3")
                                                           for m in ("baseline", "proposed", "strict")}
    assert {"scenario", "method", "violation_rate", "min_h", "tracking_rms", "qp_cost"} <= set(rows[0])
    with open(tmp_path / "table3_all_simulators.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 3 * 3 * 2  # scenarios x methods x simulators
    assert "Table II and solver benchmark" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "runs" / "pybullet" / "S2_T1_baseline.csv").is_file()
    assert "Table III" in (tmp_path / "report.md").read_text()
    help_text = parser.format_help()
    for opt in ("--scenarios", "--simulator", "--method", "--out"):
        assert opt in help_text
