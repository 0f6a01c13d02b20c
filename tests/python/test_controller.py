"""rangeguard._core.robot.SafeVelocityController (C++ controller bound to Python): the same step as the
pipeline composed by hand from the bound robot, task and filter; URDF velocity limits by default; the
explicit unlimited choice warns; configuration barriers reported per row; errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import rangeguard as rg
from rangeguard._core import robot as cr
from rangeguard.robot import RobotModel

pybullet_data = pytest.importorskip("pybullet_data")

PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
Q0 = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8])


def panda(locked=None) -> RobotModel:
    return RobotModel(
        "pybullet_data:franka_panda/panda.urdf",
        joints=PANDA_JOINTS,
        fixed_joint_positions={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
        locked_joints=locked,
    )


def settings(gain=2.0, sat=0.3, dt=0.01) -> cr.ControllerSettings:
    s = cr.ControllerSettings()
    fs = s.filter  # a copy: modified, then assigned back
    fs.dt = dt
    s.filter = fs
    s.gains = {"position": gain}
    s.saturation = {"position": sat}
    return s


def test_step_equals_the_pipeline_by_hand_with_locked_joints_and_urdf_limits():
    robot = panda(locked=["panda_joint3", "panda_joint5"])
    task = cr.PositionTask(robot.cpp, "panda_grasptarget", "ee")
    wall = rg.HalfSpace(normal=np.array([-1.0, 0, 0]), d=-0.62, kappa=20.0, offset=0, name="wall")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the default (URDF limits) does not warn
        ctrl = cr.SafeVelocityController(robot.cpp, task, settings(), barriers=[wall])
    assert ctrl.warnings == []
    active = [0, 1, 3, 5, 6]
    np.testing.assert_array_equal(ctrl.velocity_limit, robot.velocity_limits[active])
    filt = rg.SafetyFilter(
        rg.SafetyFilterSettings(task_dim=3, joint_dim=5, dt=0.01, joint_velocity_limit=robot.velocity_limits[active],
                                singularity=rg.SingularitySettings(damping=cr.DEFAULT_SINGULARITY_DAMPING,
                                                                   damping_region=cr.DEFAULT_SINGULARITY_DAMPING_REGION)),
        [wall],
    )
    data = robot.cpp.make_data()
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = Q0 + 0.3 * rng.standard_normal(7)
        xd = np.array([0.7, 0.1, 0.4]) + 0.1 * rng.standard_normal(3)
        xdd = 0.05 * rng.standard_normal(3)
        out = ctrl.step(q, xd, xdd)
        assert out.ok, out.reason
        robot.cpp.update(data, q)
        x, J = task.evaluate(robot.cpp, data)
        v = 2.0 * (xd - x)
        if np.linalg.norm(v) > 0.3:
            v *= 0.3 / np.linalg.norm(v)
        ref = filt.filter(np.ascontiguousarray(J[:, active]), x, xdd + v)
        np.testing.assert_allclose(out.u_nom, xdd + v, atol=1e-15)
        np.testing.assert_allclose(out.qdot[active], ref.qdot, atol=1e-12)
        assert out.qdot[2] == 0.0 and out.qdot[4] == 0.0
        assert out.max_abs_qdot == pytest.approx(np.max(np.abs(ref.qdot)), abs=1e-12)
        assert np.all(np.abs(out.qdot[active]) <= ctrl.velocity_limit * (1 + 1e-9))


def test_unlimited_is_an_explicit_choice_that_warns():
    robot = panda()
    task = cr.PositionTask(robot.cpp, "panda_grasptarget", "ee")
    s = settings()
    s.velocity_limits = cr.VelocityLimitSource.Unlimited
    with pytest.warns(UserWarning, match="unlimited"):
        ctrl = cr.SafeVelocityController(robot.cpp, task, s)
    assert len(ctrl.warnings) == 1 and ctrl.velocity_limit.size == 0
    assert cr.velocity_limit_source("custom") == cr.VelocityLimitSource.Custom
    with pytest.raises(ValueError, match="allowed: urdf, custom, unlimited"):
        cr.velocity_limit_source("none")


def test_configuration_rows_are_reported_and_hold_in_a_closed_loop():
    robot = panda()
    task = cr.PositionTask(robot.cpp, "panda_grasptarget", "ee")
    points = [cr.LinkPoint("panda_link4", np.zeros(3), "elbow"), cr.LinkPoint("panda_link7", np.zeros(3), "wrist")]
    s = settings(3.0, 0.5)
    limits = cr.make_joint_position_limits(robot.cpp, 0.05, 10.0)
    table = rg.LinkSphereHalfSpace(rg.LinkSphere(1, 0.08), np.array([0.0, 0, 1]), 0.15, 10.0, "wrist_table")
    ctrl = cr.SafeVelocityController(robot.cpp, task, s, link_points=points, configuration_barriers=[limits, table])
    assert ctrl.num_configuration_rows == 15
    q = Q0.copy()
    min_h, active = np.inf, 0
    for _ in range(300):
        out = ctrl.step(q, np.array([0.1, 0.2, 0.05]), np.zeros(3))
        assert out.ok, out.reason
        h = np.asarray(out.filter.configuration_h)
        assert h.shape == (15,)
        # h of the table row is the wrist sphere's height above the table, independently from FK
        robot.update(q)
        _, p = robot.frame_placement(q, "panda_link7")
        assert h[14] == pytest.approx(p[2] - 0.15 - 0.08, abs=1e-12)
        # joint-limit rows: q - (lower + margin), (upper - margin) - q
        assert h[0] == pytest.approx(q[0] - robot.lower_limits[0] - 0.05, abs=1e-12)
        np.testing.assert_allclose(out.filter.configuration_hdot[:2], [out.qdot[0], -out.qdot[0]], atol=1e-12)
        min_h = min(min_h, h.min())
        active += int(np.any(out.filter.configuration_active))
        q = q + 0.01 * np.asarray(out.qdot)
    assert min_h > -1e-4
    assert active > 10


def test_errors():
    robot = panda()
    task = cr.PoseTask(robot.cpp, "panda_grasptarget", np.eye(3), "ee")
    s = cr.ControllerSettings()
    with pytest.raises(ValueError, match="strict.enabled needs filter.dt > 0"):  # the default strict step
        s.gains = {"position": 1.0, "orientation": 1.0}
        cr.SafeVelocityController(robot.cpp, task, s)
    s = settings()
    s.gains = {"position": 1.0}
    with pytest.raises(ValueError, match="no gain for block 'orientation'"):
        cr.SafeVelocityController(robot.cpp, task, s)
    s.gains = {"position": 1.0, "orientation": 1.0}
    s.velocity_limits = cr.VelocityLimitSource.Custom
    with pytest.raises(ValueError, match="custom_velocity_limit has 0 entries"):
        cr.SafeVelocityController(robot.cpp, task, s)
    s.velocity_limits = cr.VelocityLimitSource.Urdf
    ctrl = cr.SafeVelocityController(robot.cpp, task, s)
    out = ctrl.step(Q0[:6], np.zeros(6), np.zeros(6))
    assert not out.ok and "nq entries" in out.reason and np.all(np.asarray(out.qdot) == 0)
    out = ctrl.step(Q0, np.zeros(6), np.zeros(6))
    assert out.ok


def test_gain_tables_are_read_only_mappings():
    """`s.gains["position"] = 2` would change a copy that is thrown away: the tables are read-only
    mappings, and a whole dict is assigned."""
    s = settings()
    with pytest.raises(TypeError):
        s.gains["position"] = 5.0
    with pytest.raises(TypeError):
        s.saturation["position"] = 1.0
    s.gains = {"position": 5.0}
    s.saturation = {"position": 1.0}
    assert dict(s.gains) == {"position": 5.0} and dict(s.saturation) == {"position": 1.0}
