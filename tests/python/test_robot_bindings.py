"""The C++ robot layer and configuration barriers as bound in rangeguard._core (C++ names, numpy in
and out, ValueError on bad input), and the Python wrappers rangeguard.robot / rangeguard.tasks on
top of them (one implementation: the Python classes hold the C++ objects)."""

import os
import subprocess
import sys

import numpy as np
import pytest

import rangeguard as rg
from rangeguard import _core
from rangeguard._core import robot as cr
from rangeguard.robot import RobotModel, link_points, make_joint_position_limits, resolve_urdf_path
from rangeguard.tasks import JointSelection, PoseTask, PositionTask, StackedTask

PANDA = "pybullet_data:franka_panda/panda.urdf"
IIWA = "pybullet_data:kuka_iiwa/model.urdf"
ARM = [f"panda_joint{i}" for i in range(1, 8)]
FINGERS = {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}
Q0 = np.array([0.1, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6])


@pytest.fixture(scope="module")
def panda():
    return RobotModel(PANDA, joints=ARM, fixed_joint_positions=FINGERS)


def test_extension_imports_without_pinocchio_first():
    """INSTALL_RPATH finds libpinocchio in site-packages/cmeel.prefix/lib: no `import pinocchio` needed."""
    code = ("import sys; import rangeguard._core as c; assert 'pinocchio' not in sys.modules; "
            "r = c.robot.RobotModel.from_urdf_file(sys.argv[1]); d = r.make_data(); "
            "assert r.update(d, r.neutral()) == c.Status.Solved; print(r.nq)")
    out = subprocess.run([sys.executable, "-c", code, resolve_urdf_path(IIWA)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "7"


def test_python_robot_model_is_the_cpp_one(panda):
    assert isinstance(panda.cpp, cr.RobotModel) and isinstance(panda.cpp_data, cr.RobotData)
    assert panda.joint_names == ARM == list(panda.cpp.joint_names)
    assert panda.cpp.full_nq == 9 and panda.cpp.nq == 7
    # URDF limits, velocity limits included (the controller uses them by default)
    np.testing.assert_allclose(panda.velocity_limits, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_allclose(panda.upper_limits[3], 0.0, atol=1e-4)
    assert "RobotModel(urdf='panda.urdf'" in repr(panda.cpp)
    # the kinematics never build the Python Pinocchio model
    fresh = RobotModel(PANDA, joints=ARM, fixed_joint_positions=FINGERS)
    PoseTask("panda_hand").evaluate(fresh, Q0)
    fresh.frame_jacobian(Q0, "panda_link4")
    assert fresh._pin_model is None


def test_kinematics_equal_python_pinocchio(panda):
    pin = pytest.importorskip("pinocchio")
    m = pin.buildModelFromUrdf(panda.urdf_path)
    d = m.createData()
    qf = panda.full_configuration(Q0)
    pin.computeJointJacobians(m, d, qf)
    pin.updateFramePlacements(m, d)
    for frame in ("panda_link4", "panda_hand", "panda_grasptarget"):
        fid = m.getFrameId(frame)
        R, p = panda.frame_placement(Q0, frame)
        np.testing.assert_array_equal(p, d.oMf[fid].translation)
        np.testing.assert_array_equal(R, d.oMf[fid].rotation)
        for ref in (pin.LOCAL_WORLD_ALIGNED, pin.LOCAL, pin.WORLD):
            J = pin.getFrameJacobian(m, d, fid, ref)[:, :7]
            np.testing.assert_array_equal(panda.frame_jacobian(Q0, frame, ref), J)
            np.testing.assert_array_equal(panda.frame_jacobian(Q0, frame, cr.ReferenceFrame(int(ref))), J)
    M = panda.frame_pose(Q0, "panda_hand")
    assert isinstance(M, pin.SE3)


def test_construction_errors_are_value_errors_naming_the_problem():
    with pytest.raises(ValueError, match="'nope' is not in the model; movable joints: \\['panda_joint1'"):
        RobotModel(PANDA, joints=["panda_joint1", "nope"])
    with pytest.raises(ValueError, match="listed twice"):
        RobotModel(PANDA, joints=["panda_joint1", "panda_joint1"])
    with pytest.raises(ValueError, match="locked joint 'panda_finger_joint1' is not a controlled joint"):
        RobotModel(PANDA, joints=ARM, locked_joints=["panda_finger_joint1"])
    with pytest.raises(FileNotFoundError):
        RobotModel("/does/not/exist.urdf")
    with pytest.raises(ValueError, match="no <robot> element"):
        cr.RobotModel.from_urdf_string("<nothing/>")
    r = RobotModel(PANDA, joints=ARM)
    with pytest.raises(ValueError, match="frame 'nope' is not in robot"):
        r.frame_id("nope")
    with pytest.raises(ValueError, match="not a controlled joint"):
        r.joint_index("panda_finger_joint1")
    with pytest.raises(ValueError, match="q has 3 entries, expected 7"):
        r.update(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        r.update(np.full(7, np.nan))
    with pytest.raises(ValueError, match="reference frame"):
        r.frame_jacobian(Q0, "panda_hand", "sideways")


def test_per_step_bindings_return_status_or_raise(panda):
    m, d = panda.cpp, panda.cpp.make_data()
    assert not d.updated and d.q.size == 0
    with pytest.raises(ValueError, match="never updated"):
        m.frame_pose(d, m.frame_id("panda_hand"))
    assert m.update(d, np.zeros(3)) == rg.Status.InvalidInput
    assert m.update(d, Q0) == rg.Status.Solved
    assert d.updated and np.array_equal(d.q, Q0)
    with pytest.raises(ValueError, match="invalid_input"):
        m.frame_jacobian(d, 10_000)
    # data of another model
    other = cr.RobotModel.from_urdf_file(panda.urdf_path, cr.RobotModelSettings(joints=ARM))
    d2 = other.make_data()
    assert other.update(d2, Q0) == rg.Status.Solved
    with pytest.raises(ValueError):
        m.frame_jacobian(d2, m.frame_id("panda_hand"))
    # point Jacobian: offset 0 is the frame's linear rows; active columns drop locked joints
    fid = m.frame_id("panda_hand")
    p, J3 = m.point_jacobian(d, fid)
    np.testing.assert_array_equal(J3, m.frame_jacobian(d, fid)[:3])
    off = np.array([0.0, 0.0, 0.1])
    p1, J1 = m.point_jacobian(d, fid, offset=off)
    R, p0 = m.frame_pose(d, fid)
    np.testing.assert_allclose(p1, p0 + R @ off, atol=1e-15)
    locked = cr.RobotModel.from_urdf_file(panda.urdf_path, cr.RobotModelSettings(
        joints=ARM, fixed_joint_positions=FINGERS, locked_joints=["panda_joint3", "panda_joint5"]))
    dl = locked.make_data()
    locked.update(dl, Q0)
    _, Ja = locked.point_jacobian(dl, fid, offset=off, active_columns=True)
    np.testing.assert_array_equal(Ja, J1[:, [0, 1, 3, 5, 6]])
    assert locked.joint_selection.locked == [2, 4] and locked.n_active == 5


def test_tasks_bind_to_cpp_and_keep_the_python_api(panda):
    R_ref = panda.frame_pose(Q0, "panda_grasptarget").rotation
    task = StackedTask([PoseTask("panda_grasptarget", reference_rotation=R_ref, name="ee"),
                        PositionTask("panda_link4", name="link4")], name="S3")
    assert task.dim == 9 and task.offset("link4", "position") == 6
    assert task.blocks() == {"ee.position": (0, 3), "ee.orientation": (3, 3), "link4.position": (6, 3)}
    x, J = task.evaluate(panda, Q0)
    assert x.shape == (9,) and J.shape == (9, 7)
    c = task.cpp_task(panda)
    assert isinstance(c, cr.StackedTask) and c.kind == "stack" and [t.name for t in c.tasks] == ["ee", "link4"]
    assert c.offset("link4", "position") == 6 and [b.name for b in c.blocks()] == list(task.blocks())
    assert "StackedTask(name='S3', dim=9" in repr(c)
    # the same C++ task object is reused, and rebuilt for another robot
    assert task.cpp_task(panda) is c
    other = RobotModel(PANDA, joints=ARM, fixed_joint_positions=FINGERS)
    x2, J2 = task.evaluate(other, Q0)
    np.testing.assert_array_equal(x2, x) and np.testing.assert_array_equal(J2, J)
    assert task.cpp_task(other) is not c
    # errors: bound (C++ stack) and unbound (PoseCoordinates) agree exactly
    x_d = x + 0.05
    fresh = StackedTask([PoseTask("panda_grasptarget", reference_rotation=R_ref, name="ee"),
                         PositionTask("panda_link4", name="link4")], name="S3")
    np.testing.assert_array_equal(task.error(x_d, x), fresh.error(x_d, x))
    with pytest.raises(ValueError, match="x has 8 entries, expected 9"):
        task.error(x_d, x[:8])
    with pytest.raises(ValueError, match="rotation matrix"):
        PoseTask("panda_hand", reference_rotation=np.diag([1.0, 1.0, -1.0]))  # a reflection has no log
    with pytest.raises(ValueError, match="frame 'nope' is not in robot"):
        PositionTask("nope").evaluate(panda, Q0)


def test_joint_selection_wraps_cpp():
    s = JointSelection(7, [4, 2, 2])
    assert s.locked.tolist() == [2, 4] and s.active.tolist() == [0, 1, 3, 5, 6] and s.n_active == 5
    J = np.arange(21.0).reshape(3, 7)
    np.testing.assert_array_equal(s.reduce(J), J[:, s.active])
    np.testing.assert_array_equal(s.expand(np.ones(5)), [1, 1, 0, 1, 0, 1, 1])
    np.testing.assert_array_equal(s.select(np.arange(7.0)), [0, 1, 3, 5, 6])
    with pytest.raises(ValueError, match="out of range"):
        JointSelection(3, [3])
    with pytest.raises(ValueError, match="J has 6 columns, expected 7"):
        s.reduce(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="qdot_active has 4 entries, expected 5"):
        s.expand(np.zeros(4))
    assert repr(s.cpp) == "JointSelection(n=7, locked=[2, 4])"


def test_configuration_barriers_through_the_panda(panda):
    lp = link_points(panda, [("panda_link4", [0.0, 0.0, 0.0], "elbow"), ("panda_hand", [0.0, 0.0, 0.1], "hand")])
    assert len(lp) == 2 and lp.index("hand") == 1
    table = _core.LinkSphereHalfSpace(_core.LinkSphere(point=lp.index("hand"), radius=0.05), normal=np.array([0.0, 0.0, 2.0]),
                                      d=0.0, kappa=10.0, name="table")
    np.testing.assert_allclose(table.normal, [0, 0, 1])
    limits = make_joint_position_limits(panda, margin=0.05, kappa=10.0)
    box = _core.LinkSphereBox(_core.LinkSphere(0, 0.05), center=np.array([0.5, 0, 0.3]),
                              half_extents=np.array([0.1, 0.2, 0.3]), kappa=10.0)
    pair = _core.LinkSpherePair(_core.LinkSphere(0, 0.06), _core.LinkSphere(1, 0.05), kappa=10.0)
    obstacle = _core.LinkSphereObstacle(_core.LinkSphere(1, 0.05), center=np.array([0.4, 0.3, 0.5]), radius=0.1, kappa=10.0)
    cset = _core.ConfigurationBarrierSet([limits, table, box, pair, obstacle], n_active=7, num_points=2, dt=0.005)
    assert cset.num_rows == 14 + 4 and cset.row_barrier[:14] == [0] * 14
    np.testing.assert_array_equal(cset.row_kappa, np.full(18, 10.0))

    def evaluate(q):
        panda.update(q)
        P, JP = lp.evaluate(panda.cpp, panda.cpp_data)
        return cset.evaluate(q, P, JP)

    h, dh = evaluate(Q0)
    assert h.shape == (18,) and dh.shape == (18, 7)
    P, _ = lp.evaluate(panda.cpp, panda.cpp_data)
    assert h[14] == pytest.approx(P[2, 1] - 0.05, abs=1e-15)  # table: z of the hand point minus radius
    np.testing.assert_allclose(h[:2], [Q0[0] - (panda.lower_limits[0] + 0.05), panda.upper_limits[0] - 0.05 - Q0[0]])
    eps = 1e-6
    fd = np.column_stack([(evaluate(Q0 + eps * e)[0] - evaluate(Q0 - eps * e)[0]) / (2 * eps) for e in np.eye(7)])
    np.testing.assert_allclose(dh, fd, atol=1e-7)
    Jmap = np.random.default_rng(1).standard_normal((7, 6))
    A, b = cset.constraint_rows(dh, h, Jmap)
    np.testing.assert_allclose(A, -dh @ Jmap, atol=1e-14)
    np.testing.assert_allclose(b, 10.0 * h)
    np.testing.assert_allclose(_core.ConfigurationBarrierSet.rate(dh, np.ones(7)), dh @ np.ones(7))
    # validation: kappa <= 1/dt, point indices, joint-limit size
    with pytest.raises(ValueError, match="1/dt|1/Δt|kappa"):
        _core.ConfigurationBarrierSet([table], n_active=7, num_points=2, dt=0.5)
    with pytest.raises(ValueError):
        _core.ConfigurationBarrierSet([table], n_active=7, num_points=1)
    with pytest.raises(ValueError):
        _core.ConfigurationBarrierSet([limits], n_active=5, num_points=2)
    with pytest.raises(ValueError, match="point_jacobians has shape"):
        cset.evaluate(Q0, P, np.zeros((3, 7)))
    assert "ConfigurationBarrierSet(barriers=5, rows=18" in repr(cset)
    assert "kind='link_sphere_half_space', name='table'" in repr(table)


def test_python_step_time(panda):
    """What one Python control step's robot layer costs (printed; the budget is the bench's, docs/bench.md)."""
    import time

    task = StackedTask([PoseTask("panda_grasptarget", name="ee"), PositionTask("panda_link4", name="link4")])
    sel = JointSelection(7, [2, 4])
    x_d = task.value(panda, Q0) + 0.01
    times = []
    for k in range(300):
        q = Q0 + 1e-3 * k
        t0 = time.perf_counter()
        x, J = task.evaluate(panda, q)
        sel.reduce(J)
        task.error(x_d, x)
        times.append(time.perf_counter() - t0)
    med = float(np.median(times)) * 1e6
    print(f"Python task.evaluate + reduce + error (S3 task): median {med:.1f} us")
    assert med < 2000  # a sanity bound on a loaded machine, not the benchmark


def test_pin_is_pinned_identically_for_build_and_runtime():
    """The libpinocchio .so files carry no soname version: the wheel's build and runtime pins must agree,
    and the environment must run the pinned version."""
    tomllib = pytest.importorskip("tomllib")
    from importlib import metadata

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with open(os.path.join(root, "pyproject.toml"), "rb") as fh:
        meta = tomllib.load(fh)

    def pins(reqs):
        return {r.split("==")[0]: r.split("==")[1] for r in reqs if r.startswith(("pin==", "libpinocchio=="))}

    build, run = pins(meta["build-system"]["requires"]), pins(meta["project"]["dependencies"])
    assert set(build) == {"pin", "libpinocchio"} and build == run
    assert metadata.version("libpinocchio") == run["libpinocchio"]


def test_array_properties_own_their_values():
    """Properties that return an Eigen value (a copy the getter makes) hand Python an array that owns
    its data, read after the parent is gone and the allocator has reused its memory. Built with
    nanobind 2.4, whose Eigen caster kept def_prop_ro's default reference_internal policy for a
    temporary, these arrays pointed at freed memory (PoseCoordinates.reference_rotation read back
    6.9e-310 entries) until the bindings asked for rv_policy::move."""
    R = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    J = np.arange(12.0).reshape(3, 4) + np.eye(3, 4)
    basis = _core.RangeBasis(3, 4)
    assert basis.compute(J) == rg.Status.Solved
    ref_sv = np.linalg.svd(J, compute_uv=False)
    got = {
        "reference_rotation": cr.PoseCoordinates(R, "p").reference_rotation,
        "rotation": _core.LinkSphereBox(_core.LinkSphere(0, 0.05), center=np.array([0.5, 0, 0.3]), rotation=R,
                                        half_extents=np.array([0.1, 0.2, 0.3]), kappa=10.0).rotation,
        "center": _core.LinkSphereObstacle(_core.LinkSphere(1, 0.05), center=np.array([0.4, 0.3, 0.5]), radius=0.1,
                                           kappa=10.0).center,
        "lower": _core.JointPositionLimits(np.array([-1.0, -2.0]), np.array([1.0, 2.0]), 0.0, 10.0).lower,
        "x": rg.solve_qp(np.eye(2), np.array([-1.0, -2.0]), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)),
                         np.zeros(0), np.zeros(0)).x,
        "singular_values": basis.singular_values,
    }
    del basis
    junk = [np.full(n, 7.0) for n in range(1, 400)]  # reuse freed blocks of every small size
    np.testing.assert_array_equal(got["reference_rotation"], R)
    np.testing.assert_array_equal(got["rotation"], R)
    np.testing.assert_array_equal(got["center"], [0.4, 0.3, 0.5])
    np.testing.assert_array_equal(got["lower"], [-1.0, -2.0])
    np.testing.assert_allclose(got["x"], [1.0, 2.0], atol=1e-15)
    np.testing.assert_allclose(got["singular_values"], ref_sv, rtol=1e-12)
    del junk  # held until here, so that the freed blocks stay reused while the arrays are read
