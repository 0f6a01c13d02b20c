"""rangeguard.robot, the public robot-layer API: one class per concept, nothing a user needs under
rangeguard._core, frames and barriers by name, per-barrier outputs by name, the scenario's controller from
the library (rangeguard.scenarios.make_controller), and the type stubs of the extension."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import rangeguard as rg
import rangeguard.robot as rr
import rangeguard.tasks as rt
from rangeguard import scenarios

pytest.importorskip("pybullet_data")

JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGERS = {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}
Q0 = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8])


@pytest.fixture(scope="module")
def panda():
    return rr.RobotModel("pybullet_data:franka_panda/panda.urdf", joints=JOINTS, fixed_joint_positions=FINGERS)


def test_public_api_is_one_class_per_concept_outside_core():
    for name in rr.__all__:
        assert getattr(rr, name) is not None, name
    # one PositionTask: rangeguard.tasks and rangeguard.robot hold the same classes
    for name in ("Task", "PositionTask", "PoseTask", "StackedTask", "JointSelection"):
        assert getattr(rr, name) is getattr(rt, name)
    assert rr.SafeVelocityController.__module__ == "rangeguard.robot"
    assert issubclass(rr.SafeVelocityController, rg._core.robot.SafeVelocityController)
    for name in ("HalfSpace", "SphereObstacle", "GeneralInequality", "RelaxedEquality"):
        assert getattr(rr, name) is getattr(rg, name)


def _settings(dt=0.005):
    s = rr.ControllerSettings()
    s.filter.dt = dt
    s.gains = {"position": 2.0}
    s.saturation = {"position": 0.25}
    return s


def test_barriers_by_frame_and_outputs_by_name(panda):
    elbow = rr.LinkSphere("panda_link4", 0.08)
    hand, base = rr.LinkSphere("panda_hand", 0.07), rr.LinkSphere("panda_link1", 0.10)
    barriers = [rr.HalfSpace(normal=np.array([0.0, 1.0, 0.0]), d=-0.1, kappa=10.0, name="wall"),
                rr.JointPositionLimits(margin=0.1, kappa=10.0),
                rr.LinkSphereHalfSpace(elbow, [0.0, 0.0, 1.0], 0.5, 10.0, name="panda_link4/table"),
                rr.LinkSphereObstacle(elbow, [2.0, 0.0, 0.5], 0.1, 10.0),
                rr.LinkSphereBox(hand, [2.0, 2.0, 0.0], [0.1, 0.1, 0.1], 10.0),
                rr.LinkSpherePair(hand, base, 10.0)]
    ctrl = rr.SafeVelocityController(panda, rr.PositionTask("panda_grasptarget"), _settings(), barriers)
    assert ctrl.barrier_names == ["wall", "joint_position_limits", "panda_link4/table", "panda_link4/sphere",
                                  "panda_hand/box", "panda_hand/panda_link1"]
    assert [p.frame for p in ctrl.link_points] == ["panda_link4", "panda_hand", "panda_link1"]  # elbow once
    out = ctrl.step(Q0, np.array([0.5, 0.0, 0.5]), np.zeros(3))
    assert out.ok
    h = ctrl.h(out)
    assert h["joint_position_limits"].shape == (14,) and h["wall"].shape == (1,)
    ch = np.asarray(out.filter.configuration_h)  # the arrays stay
    assert np.array_equal(np.concatenate([h[n] for n in ctrl.barrier_names[1:]]), ch)
    assert ctrl.barrier_rows["panda_link4/table"] == ("configuration_h", slice(14, 15))
    # the elbow sphere's h against the table is the link origin's height above it, less the radius
    p4 = panda.frame_position(Q0, "panda_link4")
    assert h["panda_link4/table"][0] == pytest.approx(p4[2] - 0.5 - 0.08, abs=1e-12)
    assert ctrl.min_h(out)["wall"] == h["wall"][0]
    assert "wall" in repr(ctrl)


def test_same_numbers_as_the_index_based_form(panda):
    task = rr.PositionTask("panda_grasptarget", name="ee")
    elbow = rr.LinkSphere("panda_link4", 0.08, offset=[0.0, 0.0, 0.02])
    named = rr.SafeVelocityController(panda, task, _settings(),
                                      [rr.LinkSphereHalfSpace(elbow, [0, 0, 1], 0.5, 10.0, name="t")])
    low = rg._core.robot.SafeVelocityController(
        panda.cpp, task.cpp_task(panda), _settings(),
        link_points=[rr.LinkPoint("panda_link4", np.array([0.0, 0.0, 0.02]), "x")],
        configuration_barriers=[rg.LinkSphereHalfSpace(rg.LinkSphere(0, 0.08), np.array([0.0, 0.0, 1.0]), 0.5, 10.0, "t")])
    q = Q0.copy()
    for _ in range(50):
        a, b = named.step(q, np.array([0.6, 0.1, 0.2]), np.zeros(3)), low.step(q, np.array([0.6, 0.1, 0.2]), np.zeros(3))
        assert np.array_equal(a.qdot, b.qdot) and np.array_equal(a.filter.configuration_h, b.filter.configuration_h)
        q = q + 0.005 * a.qdot


def test_bad_input_names_what_exists(panda):
    task = rr.PositionTask("panda_grasptarget")
    with pytest.raises(ValueError, match=r"frame 'panda_elbow' is not a frame of panda.urdf; its frames: \[.*panda_link4"):
        rr.SafeVelocityController(panda, task, _settings(),
                                  [rr.LinkSphereHalfSpace(rr.LinkSphere("panda_elbow", 0.1), [0, 0, 1], 0.0, 1.0)])
    with pytest.raises(ValueError, match="radius"):
        rr.LinkSphere("panda_link4", -1.0)
    with pytest.raises(TypeError, match="LinkSphere"):
        rr.LinkSpherePair(rr.LinkSphere("panda_hand", 0.1), rg.LinkSphere(0, 0.1), 1.0)
    with pytest.raises(TypeError, match="not a barrier"):
        rr.SafeVelocityController(panda, task, _settings(), ["wall"])
    with pytest.raises(TypeError, match="RobotModel"):
        rr.SafeVelocityController(panda.cpp, task, _settings())
    with pytest.raises(ValueError, match="frame"):  # the task's frame: the C++ message lists the frames
        rr.SafeVelocityController(panda, rr.PositionTask("nope"), _settings())
    twice = rr.SafeVelocityController(panda, task, _settings(), [rr.JointPositionLimits(name="a"),
                                                                 rr.JointPositionLimits(margin=0.1, name="a")])
    out = twice.step(Q0, np.array([0.5, 0.0, 0.5]), np.zeros(3))
    with pytest.raises(ValueError, match=r"\['a'\] are used by more than one barrier"):
        twice.h(out)


def test_scenario_controller_from_the_library():
    sc = scenarios.load_scenario("S3")
    robot = scenarios.make_robot(sc)
    with pytest.warns(UserWarning, match="scenario 'S3': velocity_limits = unlimited"):
        ctrl = scenarios.make_controller(sc, robot, "T1", "proposed")
    assert isinstance(ctrl, rr.SafeVelocityController) and isinstance(ctrl.task, rr.StackedTask)
    assert ctrl.task.dim == ctrl.task_dim and len(ctrl.barriers) == len(sc.barriers_for(sc.trajectory("T1")))
    assert len(ctrl.configuration_barriers) == len(sc.configuration_barriers)
    with pytest.raises(ValueError, match="unknown method 'fast'; choose from"):
        scenarios.make_controller(sc, robot, "T1", "fast")
    from rangeguard.experiments import panda as experiments_panda

    assert not hasattr(experiments_panda, "make_controller") or experiments_panda.make_controller is scenarios.make_controller


def test_type_stubs_name_the_robot_classes():
    stubs = Path(rg._core.__file__).parent / "_core"  # beside the extension (site-packages/rangeguard/_core/*.pyi)
    assert (Path(rg.__file__).parent / "py.typed").is_file()
    text = (stubs / "robot.pyi").read_text()
    for name in ("RobotModel", "PositionTask", "PoseTask", "StackedTask", "SafeVelocityController",
                 "ControllerSettings", "ControllerOutput", "StrictSettings", "SampledDataSettings", "LinkPoint"):
        assert f"class {name}" in text, name
    core = (stubs / "__init__.pyi").read_text()
    for name in ("LinkSphere", "LinkSphereHalfSpace", "JointPositionLimits", "HalfSpace", "SafetyFilter"):
        assert f"class {name}" in core, name
    assert "def step(self" in text and "def h(self" not in text
