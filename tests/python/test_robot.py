"""RobotModel: Pinocchio kinematics vs PyBullet and finite differences (Panda URDF from pybullet_data)."""

import numpy as np
import pinocchio as pin
import pytest

from rangeguard.robot import RobotModel, resolve_urdf_path

PANDA = "pybullet_data:franka_panda/panda.urdf"
ARM = [f"panda_joint{i}" for i in range(1, 8)]
FINGERS = {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}
FRAMES = ["panda_link4", "panda_link7", "panda_hand", "panda_grasptarget"]


@pytest.fixture(scope="module")
def robot():
    return RobotModel(PANDA, joints=ARM, fixed_joint_positions=FINGERS)


def random_q(robot, rng):
    lo, hi = robot.lower_limits, robot.upper_limits
    return lo + (hi - lo) * (0.1 + 0.8 * rng.random(robot.nq))


def test_mapping_between_arm_and_full_configuration(robot):
    assert robot.nq == 7
    assert robot.model.nq == 9  # fingers are extra joints in Pinocchio
    q = np.arange(7) * 0.1
    qf = robot.full_configuration(q)
    assert qf.shape == (9,)
    np.testing.assert_allclose(robot.arm_configuration(qf), q)
    np.testing.assert_allclose(qf[7:], [0.02, 0.02])
    with pytest.raises(ValueError):
        robot.full_configuration(np.zeros(9))


def test_errors_name_the_problem():
    with pytest.raises(ValueError, match="not in"):
        RobotModel(PANDA, joints=["panda_joint1", "nope"])
    with pytest.raises(FileNotFoundError):
        resolve_urdf_path("/does/not/exist.urdf")


def test_default_joints_are_all_one_dof_joints():
    r = RobotModel(PANDA)
    assert r.joint_names == ARM + ["panda_finger_joint1", "panda_finger_joint2"]


def test_subset_and_reordered_joints_are_generic():
    r = RobotModel(PANDA, joints=["panda_joint2", "panda_joint1"])
    full = RobotModel(PANDA)
    q = np.array([0.3, -0.2])
    qf = np.zeros(9)
    qf[[1, 0]] = q
    J = r.frame_jacobian(q, "panda_hand")
    Jf = full.frame_jacobian(qf, "panda_hand")
    np.testing.assert_allclose(J, Jf[:, [1, 0]], atol=1e-12)


@pytest.mark.parametrize("frame", FRAMES)
def test_jacobian_matches_finite_differences(robot, frame):
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = random_q(robot, rng)
        J = robot.frame_jacobian(q, frame, pin.LOCAL_WORLD_ALIGNED)
        M0 = robot.frame_pose(q, frame)
        eps = 1e-6
        Jfd = np.zeros_like(J)
        for i in range(robot.nq):
            dq = np.zeros(robot.nq)
            dq[i] = eps
            Mp, Mm = robot.frame_pose(q + dq, frame), robot.frame_pose(q - dq, frame)
            Jfd[:3, i] = (Mp.translation - Mm.translation) / (2 * eps)
            # world angular velocity: log(R+ R-ᵀ) / 2ε
            Jfd[3:, i] = pin.log3(Mp.rotation @ Mm.rotation.T) / (2 * eps)
        np.testing.assert_allclose(J, Jfd, atol=1e-6)
        assert np.allclose(M0.rotation.T @ M0.rotation, np.eye(3))


@pytest.mark.parametrize("frame", FRAMES)
def test_pose_and_jacobian_match_pybullet(robot, frame):
    import pybullet as p

    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(resolve_urdf_path(PANDA), useFixedBase=True, physicsClientId=cid)
        links = {p.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j for j in range(p.getNumJoints(body, physicsClientId=cid))}
        movable = [j for j in range(p.getNumJoints(body, physicsClientId=cid)) if p.getJointInfo(body, j, physicsClientId=cid)[2] != p.JOINT_FIXED]
        assert movable[:7] == list(range(7))  # arm joints are pybullet indices 0-6
        assert links["panda_link4"] == 3
        rng = np.random.default_rng(11)
        for _ in range(3):
            q = random_q(robot, rng)
            qf = robot.full_configuration(q)
            for j, v in zip(movable, qf):
                p.resetJointState(body, j, float(v), physicsClientId=cid)
            li = links[frame]
            st = p.getLinkState(body, li, computeForwardKinematics=True, physicsClientId=cid)
            frame_pos, frame_orn = np.array(st[4]), st[5]
            M = robot.frame_pose(q, frame)
            np.testing.assert_allclose(M.translation, frame_pos, atol=1e-6)
            R_pb = np.array(p.getMatrixFromQuaternion(frame_orn)).reshape(3, 3)
            np.testing.assert_allclose(M.rotation, R_pb, atol=1e-6)
            # calculateJacobian at the link frame origin (localPosition is taken in the URDF
            # link frame by this PyBullet; the frame origin is localPosition = 0)
            local = np.zeros(3)
            zeros = [0.0] * len(movable)
            lin, ang = p.calculateJacobian(body, li, local.tolist(), qf.tolist(), zeros, zeros, physicsClientId=cid)
            J_pb = np.vstack([np.array(lin), np.array(ang)])[:, :7]
            J = robot.frame_jacobian(q, frame, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(J, J_pb, atol=1e-6)
    finally:
        p.disconnect(cid)
