"""Joint acceleration and jerk limits in the controller from Python (ControllerSettings.command_limits,
docs/command_limits.md "In the controller"): a Panda loop at 1 kHz with its published limits passes
check_commands and the same loop without them does not; every command inside its box, the box inside the
brief form computed here in numpy; the braking command after a failure; the command history; validation;
the scenario key."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import rangeguard as rg
import rangeguard.robot as rr
from rangeguard.command_limits import PANDA_JOINT_LIMITS_FILE, panda_joint_limits
from rangeguard import scenarios

pytest.importorskip("pybullet_data")

JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGERS = {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}
Q0 = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8])
DT = 0.001


@pytest.fixture(scope="module")
def panda():
    return rr.RobotModel("pybullet_data:franka_panda/panda.urdf", joints=JOINTS, fixed_joint_positions=FINGERS)


def settings(panda, limited=True):
    s = rr.ControllerSettings()
    f = s.filter
    f.dt = DT
    s.filter = f
    s.gains = {"position": 8.0}
    s.saturation = {"position": 1.0}
    if limited:
        s.command_limits = rr.load_command_limits(panda, PANDA_JOINT_LIMITS_FILE)
    return s


def run(ctrl, T=1000):
    q = Q0.copy()
    x0 = np.asarray(ctrl.step_nominal(q, np.zeros(3)).x)
    ctrl.reset()
    rows, boxes = [], []
    for k in range(T):
        target = x0 if k < 50 else x0 + np.array([0.15, -0.2, -0.1])
        out = ctrl.step(q, target, np.zeros(3))
        assert out.ok, (k, out.reason)
        rows.append(np.asarray(out.qdot))
        boxes.append((np.asarray(out.command_lower), np.asarray(out.command_upper)))
        q = q + DT * rows[-1]
    return np.array(rows), boxes


def test_panda_loop_meets_the_published_limits(panda):
    limits = panda_joint_limits()
    task = rr.PositionTask("panda_grasptarget")
    qd, boxes = run(rr.SafeVelocityController(panda, task, settings(panda)))
    free, _ = run(rr.SafeVelocityController(panda, task, settings(panda, limited=False)))
    r, rf = rg.check_commands(qd, DT, limits), rg.check_commands(free, DT, limits)
    assert r.ok, r.counts
    assert rf.counts["acceleration"] > 0 and rf.counts["jerk"] > 0
    # the brief form in numpy: lo = max(-v, w + dt max(-A, a - J dt)), hi = min(v, w + dt min(A, a + J dt))
    v, A, J = (np.asarray(x) for x in (limits.velocity, limits.acceleration, limits.jerk))
    w, a = np.zeros(7), np.zeros(7)
    for k, (lo, hi) in enumerate(boxes):
        blo = np.maximum(-v, w + DT * np.maximum(-A, a - J * DT))
        bhi = np.minimum(v, w + DT * np.minimum(A, a + J * DT))
        assert np.all(lo >= blo - 1e-12) and np.all(hi <= bhi + 1e-12), k
        assert np.all(qd[k] >= lo - 1e-12) and np.all(qd[k] <= hi + 1e-12), k
        a, w = (qd[k] - w) / DT, qd[k]
    assert np.abs(qd).max() > 0.2


def test_failure_brakes_and_history(panda):
    ctrl = rr.SafeVelocityController(panda, rr.PositionTask("panda_grasptarget"), settings(panda))
    out = ctrl.step_nominal(Q0, np.zeros(3))
    assert out.ok and np.abs(out.command_upper).max() <= DT * 15 + 1e-15  # from rest
    q = Q0.copy()
    for _ in range(200):
        out = ctrl.step_nominal(q, np.array([0.3, -0.3, 0.2]))
        q = q + DT * np.asarray(out.qdot)
    bad = q.copy()
    bad[1] = math.nan
    out = ctrl.step_nominal(bad, np.zeros(3))
    assert not out.ok and out.status == rg.Status.InvalidInput
    brake = np.clip(0.0, out.command_lower, out.command_upper)
    assert np.array_equal(np.asarray(out.qdot), brake) and np.abs(brake).max() > 0.05
    assert np.array_equal(np.asarray(ctrl.previous_command), brake)
    ctrl.reset_command_history(np.full(7, 0.01), np.zeros(7))
    assert np.array_equal(np.asarray(ctrl.previous_command), np.full(7, 0.01))
    with pytest.raises(ValueError, match="n_active"):
        ctrl.reset_command_history(np.zeros(6), np.zeros(7))
    ctrl.reset()
    assert not np.asarray(ctrl.previous_acceleration).any()
    plain = rr.SafeVelocityController(panda, rr.PositionTask("panda_grasptarget"), settings(panda, limited=False))
    assert np.asarray(plain.step_nominal(Q0, np.zeros(3)).command_lower).size == 0


def test_validation(panda):
    s = settings(panda)
    s.command_limits = rg.JointCommandLimits(acceleration=np.ones(6))
    with pytest.raises(ValueError, match="ControllerSettings.command_limits"):
        rr.SafeVelocityController(panda, rr.PositionTask("panda_grasptarget"), s)
    s.command_limits = rg.JointCommandLimits(jerk=np.r_[np.ones(6), 0.0])
    with pytest.raises(ValueError, match=r"jerk\[6\]"):
        rr.SafeVelocityController(panda, rr.PositionTask("panda_grasptarget"), s)
    assert rr.active_joint_names(panda) == JOINTS


def test_scenario_key(tmp_path):
    path = scenarios.scenario_path("S1") if hasattr(scenarios, "scenario_path") else None
    d = json.loads(open(path or scenarios.load_scenario("S1").path).read())
    d["command_limits"] = "panda"
    sc = scenarios.Scenario.from_dict(d)
    assert sc.command_limits == str(PANDA_JOINT_LIMITS_FILE)
    with pytest.warns(UserWarning, match="unlimited"):  # S1 runs without joint-rate limits
        ctrl = scenarios.make_controller(sc, method="strict")
    robot = scenarios.make_robot(sc)
    out = ctrl.step_nominal(np.asarray(sc.trajectory(0).q0, float), np.zeros(6))  # S1: a 6-D pose task
    active = rr.active_joint_names(robot)  # S1 locks two joints: the file's entries for them are skipped
    assert len(active) == len(np.asarray(out.command_upper)) < 7
    limits = panda_joint_limits(active)
    jerk, accel = np.asarray(limits.jerk), np.asarray(limits.acceleration)
    np.testing.assert_allclose(out.command_upper, sc.dt * np.minimum(accel, jerk * sc.dt), rtol=1e-12)
    d["command_limits"] = "missing.yaml"
    with pytest.raises(ValueError, match="command_limits"):
        scenarios.Scenario.from_dict(d, path=str(tmp_path / "s.json"))
    d["command_limits"] = 3
    with pytest.raises(ValueError, match="command_limits"):
        scenarios.Scenario.from_dict(d)
