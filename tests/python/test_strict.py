"""The strict step of the robot layer (docs/strict.md): h(q + dt qdot) >= (1 - kappa dt) h(q) at every
sample, live beside walls, recovery from inside a barrier, the actuator tracking-error setting, and the
next-step values the controller reports checked against a brute-force forward-kinematics evaluation."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import rangeguard as rg
from rangeguard._core import robot as _cr
from rangeguard.experiments.panda import run_trajectory
from rangeguard.scenarios import make_barriers, make_controller, make_robot, make_task
from rangeguard.scenarios import Scenario, load_scenario

IIWA_Q0 = [0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0]
X0 = np.array([0.668444502, 0.0, 0.546352131])  # link 7 at IIWA_Q0 (checked below)


def iiwa(kappa, wall_d, target, *, normal=(1.0, 0.0, 0.0), u=(0.0, 0.4, 0.0), speed=0.3, infeasible="least_violation",
         duration=6.0, dt=0.01):
    """KUKA iiwa at its URDF rate limits, link-7 position task, one wall n^T p >= d, an elliptic target."""
    period = 2 * math.pi * max(float(np.linalg.norm(u)), 1e-3) / speed
    return Scenario.from_dict({
        "name": "strict_case", "robot": {"urdf": "pybullet_data:kuka_iiwa/model.urdf",
                                         "joints": [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]},
        "tasks": [{"type": "position", "frame": "lbr_iiwa_link_7", "name": "ee"}], "dt": dt, "duration": duration,
        "joint_velocity_limit": "urdf", "gains": {"ee": {"position": 3.0}}, "saturation": {"ee": {"position": 1.0}},
        "infeasible": infeasible,
        "trajectories": [{"name": "T1", "q0": IIWA_Q0, "targets": {"ee": {"position": {
            "type": "ellipse", "center": list(target), "u": list(u), "v": [0.0, 0.0, 1e-4], "period": period}}},
            "barriers": [{"type": "halfspace", "task": "ee", "block": "position", "normal": list(normal), "d": wall_d,
                          "kappa": kappa, "name": "wall"}]}]})


def rms(log):
    return float(np.sqrt(np.mean(log.err_ee ** 2)))


def test_start_position():
    sc = iiwa(5.0, 0.0, X0)
    robot = make_robot(sc)
    task = make_task(sc, robot, np.array(IIWA_Q0))
    np.testing.assert_allclose(task.value(robot, np.array(IIWA_Q0)), X0, atol=1e-8)


@pytest.mark.parametrize("kappa", [1.0, 5.0, 20.0, 100.0])
def test_slide_along_a_wall_between_the_hand_and_the_base(kappa):
    """The target lies beyond a wall between the hand and the base and sweeps along it at 0.5 m/s: the
    first-order filter settles below the wall, the strict step stays on it and tracks as well."""
    sc = iiwa(kappa, X0[0] - 0.1, (X0[0] - 0.3, 0.0, X0[2]), speed=0.5)
    first = run_trajectory(sc, "T1", "proposed", "kinematic")
    strict = run_trajectory(sc, "T1", "strict", "kinematic")
    print(f"\n[slide, kappa {kappa:g}] min h first-order {np.min(first.h):+.3e} strict {np.min(strict.h):+.3e}; "
          f"tracking RMS {rms(first):.4f} / {rms(strict):.4f}")
    assert np.min(first.h) < -1e-5, "the case no longer makes the first-order filter dip"
    assert np.min(strict.h) >= 0.0 and strict.h_final.min() >= 0.0
    assert not strict.failed_steps().any()
    assert rms(strict) <= 1.15 * rms(first)


def test_parallel_to_a_wall_at_h_almost_zero_keeps_moving():
    """Planar motion beside a horizontal wall that the motion cannot approach, started at h = 1e-9."""
    sc = iiwa(5.0, X0[2] - 1e-9, X0, normal=(0.0, 0.0, 1.0), u=(0.0, 0.2, 0.0))
    first = run_trajectory(sc, "T1", "proposed", "kinematic")
    strict = run_trajectory(sc, "T1", "strict", "kinematic")
    assert np.min(strict.h) >= 0.0
    assert not strict.failed_steps().any()
    assert rms(strict) <= 1.10 * rms(first)
    assert strict.err_ee[-1] <= 1.10 * first.err_ee[-1] + 1e-4
    assert np.abs(strict.qdot).max() >= 0.9 * np.abs(first.qdot).max()


def test_recovery_from_inside_a_wall():
    """Started 1 cm inside a wall with the target on the safe side: no failed step, h rises at every step
    until it is >= 0, and it gets there; the same start with infeasible = stop is also live here because
    the rate limits allow the escape the rows ask for."""
    for infeasible in ("least_violation", "stop"):
        sc = iiwa(20.0, X0[0] + 0.01, (X0[0] + 0.1, 0.0, X0[2]), u=(0.0, 0.05, 0.0), infeasible=infeasible)
        log = run_trajectory(sc, "T1", "strict", "kinematic", steps=200)
        h = log.h[:, 0]
        assert h[0] < -9e-3
        assert not log.failed_steps().any()
        k = int(np.argmax(h >= 0.0))
        assert h[k] >= 0.0, "never left the wall"
        assert np.all(np.diff(h[: k + 1]) > 0.0)


def test_recovery_at_the_rate_limits_is_relaxed_and_monotone():
    """A wall 5 cm deep at kappa = 100 asks for 5 m/s: more than the rate limits give. The default
    (least violation) moves out at the limits (Relaxed steps), h rises at every step, no failed step."""
    sc = iiwa(100.0, X0[0] + 0.05, (X0[0] + 0.1, 0.0, X0[2]), u=(0.0, 0.05, 0.0))
    log = run_trajectory(sc, "T1", "strict", "kinematic", steps=150)
    h = log.h[:, 0]
    assert not log.failed_steps().any()
    assert (log.status == int(rg.Status.Relaxed.value)).sum() > 0
    k = int(np.argmax(h >= 0.0))
    assert h[k] >= 0.0
    assert np.all(np.diff(h[: k + 1]) > 0.0)


def _controller(kappa, wall_d, sphere=None, tracking_error=0.0):
    sc = iiwa(kappa, wall_d, X0)
    if sphere is not None:
        sc.trajectories[0].barriers.append(
            type(sc.barriers_for(sc.trajectories[0])[0])(type="sphere", task="ee", block="position",
                                                          center=list(sphere[0]), radius=sphere[1], kappa=kappa,
                                                          name="ball"))
    robot = make_robot(sc)
    task = make_task(sc, robot, np.array(IIWA_Q0))
    barriers = make_barriers(sc.barriers_for(sc.trajectories[0]), task)
    ctrl = make_controller(sc, robot, method="strict", task=task, barriers=barriers, tracking_error=tracking_error)
    return ctrl, robot, task, barriers


def test_next_step_values_against_brute_force_forward_kinematics():
    """Random configurations near a wall and a sphere, random nominal velocities: the reported h_next is
    a lower bound of h at q + dt qdot (forward kinematics here, in Python), equal to it where the step
    evaluated the kinematics, and every row meets h(q + dt qdot) >= (1 - kappa dt) h(q) where h(q) >= 0."""
    rng = np.random.default_rng(7)
    kappa, dt = 20.0, 0.01
    ctrl, robot, task, barriers = _controller(kappa, X0[0] - 0.02, sphere=(X0 + [0.0, 0.12, 0.0], 0.1))
    checked = predicted = 0
    for _ in range(400):
        q = np.array(IIWA_Q0) + rng.normal(0.0, 0.05, 7)
        x = task.value(robot, q)
        u_nom = rng.normal(0.0, 0.6, 3) + np.array([-0.5, 0.0, 0.0])
        out = ctrl.step_nominal(q, u_nom)
        assert out.ok
        q1 = q + dt * np.asarray(out.qdot)
        x1 = task.value(robot, q1)
        h0 = np.concatenate([np.atleast_1d(b.evaluate(x)[0]) for b in barriers])
        h1 = np.concatenate([np.atleast_1d(b.evaluate(x1)[0]) for b in barriers])
        hn = np.asarray(out.h_next)
        assert np.all(hn <= h1 + 1e-12)
        if out.strict_predictions > 0 and out.strict_scale == 1.0:
            np.testing.assert_allclose(hn, h1, atol=1e-12)
            predicted += 1
        safe = h0 >= 0.0
        assert np.all(h1[safe] >= (1.0 - kappa * dt) * h0[safe] - 1e-13)
        checked += int(safe.any())
    assert checked > 100 and predicted > 10


def test_tracking_error_raises_each_rows_target():
    """With a tracking-error bound the step keeps every row above h by dt e ||dh/dq||_1 more."""
    rng = np.random.default_rng(3)
    e, kappa, dt = 0.05, 20.0, 0.01
    ctrl, robot, task, barriers = _controller(kappa, X0[0] - 0.02, tracking_error=e)
    for _ in range(200):
        q = np.array(IIWA_Q0) + rng.normal(0.0, 0.03, 7)
        x, J = task.evaluate(robot, q)
        out = ctrl.step_nominal(q, np.array([-1.0, 0.0, 0.0]) + rng.normal(0.0, 0.3, 3))
        assert out.ok
        h0, G = barriers[0].evaluate(x)
        x1 = task.value(robot, q + dt * np.asarray(out.qdot))
        h1 = barriers[0].evaluate(x1)[0]
        if h0[0] >= 0.0 and out.strict_scale == 1.0:
            lag = dt * e * np.abs(np.asarray(G).reshape(1, -1) @ np.asarray(J)).sum()
            assert h1[0] >= (1.0 - kappa * dt) * h0[0] + lag - 1e-12


def test_strict_on_pybullet_with_the_measured_tracking_error():
    """S2 T2 in PyBullet: the first-order filter dips below the wall (PyBullet does not execute q-dot
    exactly); the strict method with the simulator's measured tracking-error bound does not."""
    sc = load_scenario("S2")
    first = run_trajectory(sc, "T2", "proposed", "pybullet", steps=1200)
    strict = run_trajectory(sc, "T2", "strict", "pybullet", steps=1200)
    assert np.nanmin(first.h) < 0.0
    assert np.nanmin(strict.h) >= 0.0
    assert rms(strict) <= 1.02 * rms(first)


def test_settings_are_validated():
    sc = iiwa(5.0, 0.0, X0)
    robot = make_robot(sc)
    task = make_task(sc, robot, np.array(IIWA_Q0))

    def build(**strict):
        s = _cr.ControllerSettings()
        s.filter = rg.SafetyFilterSettings(task_dim=3, joint_dim=7, dt=0.01)
        s.gains = {"ee.position": 1.0}
        st = s.strict
        for k, v in strict.items():
            setattr(st, k, v)
        s.strict = st
        return s

    assert _cr.ControllerSettings().strict.enabled  # the robot layer's default
    assert _cr.ControllerSettings().filter.infeasible == rg.InfeasibleResponse.LeastViolation
    for bad, text in ((dict(max_iterations=-1), "max_iterations"), (dict(max_iterations=21), "max_iterations"),
                      (dict(tracking_error=-1.0), "tracking_error"), (dict(tracking_error=math.nan), "tracking_error"),
                      (dict(tolerance=-1e-9), "tolerance")):
        with pytest.raises(ValueError, match=text):
            _cr.SafeVelocityController(robot.cpp, task.cpp_task(robot), build(**bad))
    s = build()
    sd = s.sampled_data
    sd.enabled = True
    s.sampled_data = sd
    with pytest.raises(ValueError, match="exclude each other"):
        _cr.SafeVelocityController(robot.cpp, task.cpp_task(robot), s)
    s = build()
    s.filter = rg.SafetyFilterSettings(task_dim=3, joint_dim=7, dt=0.0)
    with pytest.raises(ValueError, match="dt > 0"):
        _cr.SafeVelocityController(robot.cpp, task.cpp_task(robot), s)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl = _cr.SafeVelocityController(robot.cpp, task.cpp_task(robot), build(max_iterations=0))
    out = ctrl.step_nominal(np.array(IIWA_Q0), np.zeros(3))
    assert out.ok and out.strict_iterations == 0 and out.strict_scale == 1.0
    assert "StrictSettings(enabled=True" in repr(_cr.ControllerSettings().strict)


def test_scenario_fields():
    sc = iiwa(5.0, 0.0, X0)
    assert sc.infeasible == "least_violation" and sc.tracking_error == {}
    d = dict(sc.raw)
    d["infeasible"] = "pause"
    with pytest.raises(Exception, match="infeasible"):
        Scenario.from_dict(d)
    d["infeasible"] = "stop"
    d["tracking_error"] = {"mujoco": 0.1}
    with pytest.raises(Exception, match="tracking_error"):
        Scenario.from_dict(d)
    d["tracking_error"] = {"pybullet": -0.1}
    with pytest.raises(Exception, match="tracking_error"):
        Scenario.from_dict(d)
    d["tracking_error"] = {"pybullet": 0.01}
    sc2 = Scenario.from_dict(d)
    assert sc2.infeasible == "stop" and sc2.tracking_error == {"pybullet": 0.01}


def test_strict_on_pybullet_at_kappa_one_over_dt():
    """The fast slide of the KUKA iiwa in PyBullet at kappa = 1/dt (each row may ask to reach its wall
    within one step): the first-order filter dips, the strict method with PyBullet's bound does not."""
    sc = iiwa(100.0, X0[0] - 0.1, (X0[0] - 0.3, 0.0, X0[2]), speed=0.5, duration=4.0)
    first = run_trajectory(sc, "T1", "proposed", "pybullet")
    strict = run_trajectory(sc, "T1", "strict", "pybullet")
    assert np.nanmin(first.h) < 0.0
    assert np.nanmin(strict.h) >= 0.0 and not strict.failed_steps().any()
    assert rms(strict) <= 1.02 * rms(first)


def test_scenario_methods_and_infeasible_reach_reproduce(tmp_path):
    """A scenario file chooses its methods and its infeasible response; `reproduce` runs them (and
    refuses an unknown method in one line, exit 2)."""
    import csv
    import json
    import subprocess
    import sys

    d = dict(iiwa(20.0, X0[0] + 0.01, (X0[0] + 0.1, 0.0, X0[2]), u=(0.0, 0.05, 0.0)).raw)
    d["methods"] = ["proposed", "strict"]
    d["infeasible"] = "least_violation"
    f = tmp_path / "inside.json"
    f.write_text(json.dumps(d))
    cmd = [sys.executable, "-m", "rangeguard.cli", "reproduce", "--scenarios", str(f), "--simulator", "kinematic",
           "--skip-examples", "--skip-table2", "--skip-bench", "--no-replays", "--no-figures", "--steps", "60",
           "--quiet"]
    res = subprocess.run(cmd + ["--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    with open(tmp_path / "out" / "table3.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["method"] for r in rows} == {"proposed", "strict"}
    assert all(int(r["failures"]) == 0 for r in rows)
    d["methods"] = ["strict", "fastest"]
    f.write_text(json.dumps(d))
    res = subprocess.run(cmd + ["--out", str(tmp_path / "out2")], capture_output=True, text=True)
    assert res.returncode == 2 and "fastest" in res.stderr and len(res.stderr.strip().splitlines()) == 1
