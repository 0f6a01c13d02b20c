"""Task models: finite-difference Jacobians, locked joints, stacking.

The SO(3)/SE(3) maps the pose task uses are the core's rangeguard.se3 (test_se3_bindings.py)."""

import numpy as np
import pytest

from rangeguard import se3
from rangeguard.robot import RobotModel
from rangeguard.tasks import JointSelection, PoseTask, PositionTask, StackedTask

PANDA = "pybullet_data:franka_panda/panda.urdf"
ARM = [f"panda_joint{i}" for i in range(1, 8)]


@pytest.fixture(scope="module")
def robot():
    return RobotModel(PANDA, joints=ARM, fixed_joint_positions={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02})


Q0 = np.array([0.1, -0.5, 0.3, -2.0, 0.4, 1.5, 0.6])


def fd_jacobian(task, robot, q, eps=1e-6):
    cols = []
    for i in range(q.size):
        dq = np.zeros(q.size)
        dq[i] = eps
        cols.append((task.value(robot, q + dq) - task.value(robot, q - dq)) / (2 * eps))
    return np.column_stack(cols)


@pytest.mark.parametrize("frame", ["panda_link4", "panda_grasptarget"])
def test_position_task_jacobian_fd(robot, frame):
    t = PositionTask(frame)
    x, J = t.evaluate(robot, Q0)
    assert x.shape == (3,) and J.shape == (3, 7)
    np.testing.assert_allclose(J, fd_jacobian(t, robot, Q0), atol=1e-6)
    if frame == "panda_link4":  # the elbow position depends on joints 1-3 only
        np.testing.assert_allclose(J[:, 3:], 0.0, atol=1e-12)


def test_pose_task_jacobian_fd_with_reference_rotation(robot):
    R_ref = robot.frame_pose(Q0, "panda_grasptarget").rotation @ se3.exp_so3(np.array([0.3, -0.2, 0.5]))
    for R in (None, R_ref):
        t = PoseTask("panda_grasptarget", reference_rotation=R)
        x, J = t.evaluate(robot, Q0)
        assert x.shape == (6,) and J.shape == (6, 7)
        np.testing.assert_allclose(J, fd_jacobian(t, robot, Q0), atol=2e-6)
        # the position block is the world position of the frame
        np.testing.assert_allclose(x[:3], robot.frame_position(Q0, "panda_grasptarget"))
        np.testing.assert_allclose(t.rotation(x), robot.frame_pose(Q0, "panda_grasptarget").rotation, atol=1e-12)


def test_pose_twist_mapping_matches_jacobian(robot):
    t = PoseTask("panda_grasptarget", reference_rotation=robot.frame_pose(Q0, "panda_grasptarget").rotation)
    x, J = t.evaluate(robot, Q0 + 0.1)
    qdot = np.linspace(-1, 1, 7)
    J6 = robot.frame_jacobian(Q0 + 0.1, "panda_grasptarget")
    twist = J6 @ qdot
    np.testing.assert_allclose(t.twist_to_rate(x, twist[:3], twist[3:]), J @ qdot, atol=1e-12)


def test_pose_error_is_geodesic_and_matches_difference_for_small_errors(robot):
    t = PoseTask("panda_grasptarget", reference_rotation=se3.exp_so3(np.array([3.0, 0.1, 0.0])))
    x = t.value(robot, Q0)
    x_d = x + np.array([0.01, -0.02, 0.03, 1e-4, -2e-4, 3e-4])
    e = t.error(x_d, x)
    np.testing.assert_allclose(e[:3], x_d[:3] - x[:3])
    np.testing.assert_allclose(e[3:], x_d[3:] - x[3:], atol=1e-7)
    # large rotation error: its size is the geodesic angle
    R = t.rotation(x)
    R_d = R @ se3.exp_so3(np.array([0.0, 0.0, 1.2]))
    x_d = t.coordinates(x[:3], R_d)
    np.testing.assert_allclose(np.linalg.norm(t.rotation_error(x_d, x)), 1.2, atol=1e-9)
    # error(x, x) == 0
    np.testing.assert_allclose(t.error(x, x), 0.0, atol=1e-12)


def test_stacking(robot):
    ee = PoseTask("panda_grasptarget", name="ee")
    l4 = PositionTask("panda_link4", name="link4")
    s = StackedTask([ee, l4])
    assert s.dim == 9
    assert s.offset("link4") == 6 and s.offset("link4", "position") == 6
    assert s.offset("ee", "position") == 0 and s.offset("ee", "orientation") == 3
    x, J = s.evaluate(robot, Q0)
    x1, J1 = ee.evaluate(robot, Q0)
    x2, J2 = l4.evaluate(robot, Q0)
    np.testing.assert_allclose(x, np.concatenate([x1, x2]))
    np.testing.assert_allclose(J, np.vstack([J1, J2]))
    np.testing.assert_allclose(J, fd_jacobian(s, robot, Q0), atol=2e-6)
    x_d = x + 0.01
    np.testing.assert_allclose(s.error(x_d, x), np.concatenate([ee.error(x_d[:6], x[:6]), l4.error(x_d[6:], x[6:])]))
    assert np.linalg.matrix_rank(J) == 7  # 9-D augmented task on 7 joints: underactuated
    assert set(s.blocks()) == {"ee.position", "ee.orientation", "link4.position"}
    with pytest.raises(ValueError):
        StackedTask([ee, PoseTask("panda_hand", name="ee")])
    with pytest.raises(ValueError):
        s.offset("nope")


def test_locked_joints_remove_columns(robot):
    sel = JointSelection.from_names(robot, ["panda_joint3", "panda_joint5"])
    assert sel.locked.tolist() == [2, 4] and sel.active.tolist() == [0, 1, 3, 5, 6]
    t = PoseTask("panda_grasptarget")
    J = t.jacobian(robot, Q0)
    Jr = sel.reduce(J)
    assert Jr.shape == (6, 5)
    np.testing.assert_allclose(Jr, J[:, [0, 1, 3, 5, 6]])
    qd = sel.expand(np.arange(1.0, 6.0))
    np.testing.assert_allclose(qd, [1, 2, 0, 3, 0, 4, 5])
    # locked joints do not move: J_reduced q̇_active == J q̇_full
    np.testing.assert_allclose(Jr @ np.arange(1.0, 6.0), J @ qd)
    # a 6-D task on 5 joints is underactuated: rank 5, left nullspace of dimension 1
    assert np.linalg.matrix_rank(Jr) == 5
    with pytest.raises(ValueError):
        JointSelection(7, [7])
