"""Nothing lost, nothing bypassed: the Python side of the filter's contract.

* Every property of every class bound in rangeguard._core (and its submodules), found with dir()/inspect
  so that a new property cannot escape: a plain write, an in-place write into any array it returns and
  writes into any object it returns (aliasing) either raise or leave the object's behaviour (its next
  step / evaluate) and the property itself unchanged. Settings structs are plain data: writing them is
  allowed, and an object built from them does not change when they change afterwards.
* RobotData keeps its RobotModel alive: data used after its model was deleted is refused by any other
  model, even one loaded at the freed address.
* SafeVelocityController: Busy for concurrent and re-entrant steps (the GIL is released), every output
  field invalidated on a failed step, callback exceptions re-raised, reference cycles collected, one
  kappa rule for task and configuration barriers.
"""

from __future__ import annotations

import enum
import gc
import inspect
import subprocess
import sys
import textwrap
import threading
import types

import numpy as np
import pytest

import rangeguard._core as core
from rangeguard._core import robot as cr

pybullet_data = pytest.importorskip("pybullet_data")
PANDA = pybullet_data.getDataPath() + "/franka_panda/panda.urdf"
IIWA = pybullet_data.getDataPath() + "/kuka_iiwa/model.urdf"
PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
Q0 = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8])
J34 = np.array([[1.0, 0.0, 0.2, 0.0], [0.0, 1.0, 0.0, 0.3], [0.1, 0.0, 1.0, 0.5]])
X3 = np.array([0.3, 0.1, 0.0])
U3 = np.array([-1.0, 0.5, 0.3])


# ---- the classes and their properties, from the module ------------------------------------------------


def _modules(m):
    yield m
    for name in dir(m):
        a = getattr(m, name)
        if isinstance(a, types.ModuleType) and a.__name__.startswith(m.__name__ + "."):
            yield from _modules(a)


def bound_classes():
    out = {}
    for m in _modules(core):
        for name in dir(m):
            t = getattr(m, name)
            if isinstance(t, type) and t.__module__.startswith("rangeguard._core") and not issubclass(t, enum.Enum):
                out[f"{m.__name__}.{name}"] = t
    return out


def properties(t):
    return sorted(k for k in dir(t) if isinstance(inspect.getattr_static(t, k, None), property))


# Plain data: settings structs and descriptions, written freely and validated when an object is built
# from them. Every other class is read-only.
PLAIN = {
    "QpSettings", "QpProblem", "RankSettings", "FilterSettings", "SafetyFilterSettings", "JointSpaceFilterSettings",
    "SingularitySettings", "LinkSphere", "RobotModelSettings", "LinkPoint", "SampledDataSettings", "StrictSettings",
    "ControllerSettings", "JointCommandLimits", "CommandCheckSettings", "CollisionSettings",
}
# No constructor: covered through their subclasses' instances.
ABSTRACT = {"Barrier", "ConfigurationBarrier", "Task", "FilterSettings"}


# ---- subjects: an instance and its behaviour --------------------------------------------------------


def _panda(locked=None):
    s = cr.RobotModelSettings(joints=PANDA_JOINTS,
                              fixed_joint_positions={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
                              locked_joints=locked)
    return cr.RobotModel.from_urdf_file(PANDA, s)


def _points():
    P = np.array([[0.5, 0.4, 0.6], [0.1, -0.2, 0.0], [0.4, 0.3, 0.7]])
    rng = np.random.default_rng(0)
    return P, rng.standard_normal((9, 7))


def _config_eval(b):
    P, PJ = _points()
    return lambda: b.evaluate(Q0, P, PJ)


def _constraint(x):
    return x[0] + 0.5, np.array([1.0, 0.0, 0.0])


def _controller_settings(dt=0.01):
    s = cr.ControllerSettings()
    fs = s.filter
    fs.dt = dt
    s.filter = fs
    s.gains = {"position": 2.0}
    s.saturation = {"position": 0.3}
    return s


def _controller(robot, barriers=None, config=True, settings=None, callback=None):
    task = cr.PositionTask(robot, "panda_grasptarget", "ee")
    wall = core.HalfSpace(np.array([-1.0, 0, 0]), -0.62, 20.0, 0, "wall")
    bs = [wall] if barriers is None else barriers
    if callback is not None:
        bs = bs + [core.GeneralInequality(callback, 3, 5.0, "callback")]
    links = [cr.LinkPoint("panda_link4", np.zeros(3), "elbow")] if config else []
    cfg = [core.LinkSphereHalfSpace(core.LinkSphere(0, 0.08), np.array([0, 0, 1.0]), 0.0, 20.0, "table")] if config else []
    return cr.SafeVelocityController(robot, task, settings or _controller_settings(), barriers=bs, link_points=links,
                                     configuration_barriers=cfg)


XD = np.array([0.5, 0.1, 0.45])
XDD = np.array([0.0, 0.02, 0.0])


def _step(ctrl, q=Q0):
    ctrl.reset()
    return ctrl.step(q, XD, XDD)


# A command stream (T = 3, n = 2) with violations of every kind under _command_limits().
QDOT = np.array([[0.5, -0.2], [1.5, 0.1], [0.2, 0.1]])


def _command_limits():
    return core.JointCommandLimits(velocity=np.array([1.0, 1.0]), acceleration=np.array([50.0, 50.0]),
                                   jerk=np.array([5000.0, 5000.0]))


def subjects():
    """name -> list of (object, behaviour) for every read-only class; behaviour() is its next step."""
    robot = _panda(locked=["panda_joint5"])
    data = robot.make_data()
    assert robot.update(data, Q0[:7]) == core.Status.Solved
    sphere = core.SphereObstacle(np.array([0.5, 0.0, 0.2]), 0.1, 5.0, 0, "ball")
    wall = core.HalfSpace(np.array([0.0, 0.0, 1.0]), -0.3, 5.0, 0, "wall")
    ineq = core.GeneralInequality(_constraint, 3, 2.0)
    eq = core.RelaxedEquality(_constraint, 3, 0.1, 2.0)
    limits = core.JointPositionLimits(-2.0 * np.ones(7), 2.0 * np.ones(7), 0.05, 10.0)
    obstacle = core.LinkSphereObstacle(core.LinkSphere(0, 0.05), np.array([0.3, 0.3, 0.3]), 0.1, 10.0)
    table = core.LinkSphereHalfSpace(core.LinkSphere(1, 0.05), np.array([0.0, 0.0, 1.0]), -0.5, 10.0)
    box = core.LinkSphereBox(core.LinkSphere(2, 0.05), np.array([0.0, 0.5, 0.5]), np.array([0.1, 0.1, 0.1]), 10.0)
    pair = core.LinkSpherePair(core.LinkSphere(0, 0.05), core.LinkSphere(2, 0.05), 10.0)
    cset = core.ConfigurationBarrierSet([limits, obstacle, table, box, pair], 7, 3, 0.01)
    qp_settings = core.QpSettings()
    solver = core.QpSolver(4, 0, 3, qp_settings)
    sf = core.SafetyFilter(core.SafetyFilterSettings(task_dim=3, joint_dim=4, dt=0.01,
                                                     joint_velocity_limit=np.full(4, 1.5)), [sphere, wall, ineq, eq])
    sf_cfg = core.SafetyFilter(core.SafetyFilterSettings(task_dim=3, joint_dim=7, joint_velocity_limit=np.full(7, 1.5)),
                               [wall], core.ConfigurationBarrierSet([limits, table], 7, 3))
    jf = core.JointSpaceFilter(core.JointSpaceFilterSettings(task_dim=3, joint_dim=4, regularization=1e-3,
                                                             joint_velocity_limit=np.full(4, 1.5)), [sphere, wall])
    problem = sf.build_problem(J34, X3, U3)
    basis = core.RangeBasis(3, 4)
    basis.compute(J34)
    selection = cr.JointSelection(7, [2])
    ptask = cr.PositionTask(robot, "panda_grasptarget", "ee")
    pose = cr.PoseTask(robot, "panda_hand", np.eye(3), "hand")
    stack = cr.StackedTask([ptask, pose], "stack")
    coords = cr.PoseCoordinates(np.eye(3))
    lps = cr.LinkPoints(robot, [cr.LinkPoint("panda_link4", np.array([0.0, 0.0, 0.1]), "elbow")])
    full = _panda()
    ctrl = _controller(full)
    P, PJ = _points()
    xa, xb = np.array([0.5, 0.0, 0.4, 0.1, 0.0, 0.2]), np.array([0.4, 0.1, 0.4, 0.0, 0.1, 0.2])
    check = core.check_commands(QDOT, 0.01, _command_limits())
    cs = cr.CollisionSettings()
    shelf = cr.WorldObject.box("shelf", [0.3, 0.8, 0.02], np.array([[1.0, 0, 0, 0.45], [0, 1, 0, 0], [0, 0, 1, 0.45],
                                                                      [0, 0, 0, 1]]))
    cs.world = [shelf, cr.WorldObject.half_space("table", [0.0, 0.0, 1.0], 0.0)]
    cmodel = cr.CollisionModel.from_urdf_file(robot, PANDA, cs)
    cdata = cmodel.make_data()

    def collision_eval():
        robot.update(data, Q0)
        return cmodel.evaluate(robot, data, cdata), cdata.distance, cdata.normal
    return {
        "SphereObstacle": [(sphere, lambda: sphere.evaluate(X3))],
        "HalfSpace": [(wall, lambda: wall.evaluate(X3))],
        "GeneralInequality": [(ineq, lambda: ineq.evaluate(X3))],
        "RelaxedEquality": [(eq, lambda: eq.evaluate(X3))],
        "JointPositionLimits": [(limits, _config_eval(limits))],
        "LinkSphereObstacle": [(obstacle, _config_eval(obstacle))],
        "LinkSphereHalfSpace": [(table, _config_eval(table))],
        "LinkSphereBox": [(box, _config_eval(box))],
        "LinkSpherePair": [(pair, _config_eval(pair))],
        "ConfigurationBarrierSet": [(cset, _config_eval(cset))],
        "QpSolver": [(solver, lambda: solver.solve(problem).x)],
        "QpResult": [(solver.solve(problem), lambda: None)],
        "RangeBasis": [(basis, lambda: None)],
        "SafetyFilter": [(sf, lambda: sf.filter(J34, X3, U3)),
                         (sf_cfg, lambda: sf_cfg.filter(np.hstack([J34, np.zeros((3, 3))]), X3, U3, Q0, P, PJ))],
        "JointSpaceFilter": [(jf, lambda: jf.filter(J34, X3, U3))],
        "FilterOutput": [(sf.filter(J34, X3, U3), lambda: None)],
        "RobotModel": [(robot, lambda: (robot.update(data, Q0), robot.frame_pose(data, 5),
                                        robot.frame_jacobian(data, 5)))],
        "RobotData": [(data, lambda: (robot.update(data, Q0), data.q))],
        "JointSelection": [(selection, lambda: selection.reduce(np.arange(21.0).reshape(3, 7)))],
        "TaskBlock": [(pose.blocks()[1], lambda: None)],
        "PositionTask": [(ptask, lambda: ptask.evaluate(robot, data))],
        "PoseTask": [(pose, lambda: (pose.evaluate(robot, data), pose.error(xa, xb)))],
        "StackedTask": [(stack, lambda: stack.evaluate(robot, data))],
        "PoseCoordinates": [(coords, lambda: coords.error(xa, xb))],
        "LinkPoints": [(lps, lambda: lps.evaluate(robot, data))],
        "WorldObject": [(shelf, lambda: None)],
        "CollisionModel": [(cmodel, collision_eval)],
        "CollisionData": [(cdata, collision_eval)],
        "SafeVelocityController": [(ctrl, lambda: _step(ctrl))],
        "ControllerOutput": [(_step(ctrl), lambda: None)],
        "CommandCheckResult": [(check, lambda: None)],
        "CommandViolation": [(check.violations[0], lambda: None)],
    }


def plain_subjects():
    """name -> (make the plain object, build an object from it and return its behaviour function)."""
    robot = _panda()

    def qp_consumer(s):
        solver = core.QpSolver(4, 0, 3, s)
        problem = core.SafetyFilter(core.SafetyFilterSettings(task_dim=3, joint_dim=4), [
            core.HalfSpace(np.array([1.0, 0, 0]), -0.2, 5.0)]).build_problem(J34, X3, U3)
        return lambda: solver.solve(problem)

    def sf_consumer(s):
        f = core.SafetyFilter(s, [core.HalfSpace(np.array([1.0, 0, 0]), -0.2, 5.0)])
        return lambda: f.filter(J34, X3, U3)

    def jf_consumer(s):
        f = core.JointSpaceFilter(s, [core.HalfSpace(np.array([1.0, 0, 0]), -0.2, 5.0)])
        return lambda: f.filter(J34, X3, U3)

    def rank_consumer(s):
        b = core.RangeBasis(3, 4, s)
        return lambda: (b.compute(J34), b.range, b.pinv)

    def singularity_consumer(s):
        return sf_consumer(core.SafetyFilterSettings(task_dim=3, joint_dim=4, joint_velocity_limit=np.full(4, 2.0),
                                                     singularity=s))

    def sphere_consumer(s):
        b = core.LinkSphereObstacle(s, np.array([0.3, 0.3, 0.3]), 0.1, 10.0)
        return _config_eval(b)

    def problem_consumer(p):
        f = core.SafetyFilter(core.SafetyFilterSettings(task_dim=3, joint_dim=4), [
            core.HalfSpace(np.array([1.0, 0, 0]), -0.2, 5.0)])
        return lambda: (f.filter(J34, X3, U3), f.build_problem(J34, X3, U3))

    def robot_settings_consumer(s):
        r = cr.RobotModel.from_urdf_file(PANDA, s)
        d = r.make_data()
        return lambda: (r.update(d, Q0), r.frame_pose(d, 5), r.joint_names, r.locked_joint_names)

    def link_point_consumer(p):
        lp = cr.LinkPoints(robot, [p])
        d = robot.make_data()
        robot.update(d, Q0)
        return lambda: lp.evaluate(robot, d)

    def collision_consumer(s):
        m = cr.CollisionModel.from_urdf_file(robot, PANDA, s)
        d, cd = robot.make_data(), m.make_data()
        robot.update(d, Q0)
        return lambda: (m.evaluate(robot, d, cd), m.pair_names, m.settings.margin)

    def collision_settings():
        s = cr.CollisionSettings()
        s.world = [cr.WorldObject.sphere("ball", [0.5, 0.0, 0.5], 0.1)]
        s.margin = 0.01
        return s

    def controller_consumer(s):
        c = _controller(robot, settings=s)
        return lambda: _step(c)

    def with_sampled(sd):
        s = _controller_settings()
        st = s.strict
        st.enabled = False
        s.strict = st
        s.sampled_data = sd
        return controller_consumer(s)

    def with_strict(st):
        s = _controller_settings()
        s.strict = st
        return controller_consumer(s)

    def sampled():
        sd = cr.SampledDataSettings()
        sd.enabled = True
        return sd

    def command_limits_consumer(limits):
        result = core.check_commands(QDOT, 0.01, limits)  # built from the limits
        return lambda: result

    def command_settings_consumer(settings):
        result = core.check_commands(QDOT, 0.01, _command_limits(), settings=settings)
        return lambda: result

    return {
        "JointCommandLimits": (_command_limits, command_limits_consumer),
        "CommandCheckSettings": (lambda: core.CommandCheckSettings(max_listed=3), command_settings_consumer),
        "QpSettings": (lambda: core.QpSettings(), qp_consumer),
        "QpProblem": (lambda: core.SafetyFilter(core.SafetyFilterSettings(task_dim=3, joint_dim=4), [
            core.HalfSpace(np.array([1.0, 0, 0]), -0.2, 5.0)]).build_problem(J34, X3, U3), problem_consumer),
        "RankSettings": (lambda: core.RankSettings(), rank_consumer),
        "SafetyFilterSettings": (lambda: core.SafetyFilterSettings(task_dim=3, joint_dim=4, dt=0.01,
                                                                   joint_velocity_limit=np.full(4, 1.5),
                                                                   weight=np.eye(3)), sf_consumer),
        "JointSpaceFilterSettings": (lambda: core.JointSpaceFilterSettings(task_dim=3, joint_dim=4, regularization=1e-3,
                                                                           joint_velocity_limit=np.full(4, 1.5)),
                                     jf_consumer),
        "SingularitySettings": (lambda: core.SingularitySettings(damping=0.05, damping_region=0.05,
                                                                 warning_joint_rate=np.full(4, 1.0)),
                                singularity_consumer),
        "LinkSphere": (lambda: core.LinkSphere(0, 0.05), sphere_consumer),
        "RobotModelSettings": (lambda: cr.RobotModelSettings(
            joints=PANDA_JOINTS, fixed_joint_positions={"panda_finger_joint1": 0.02}, locked_joints=["panda_joint2"]),
            robot_settings_consumer),
        "LinkPoint": (lambda: cr.LinkPoint("panda_link4", np.array([0.0, 0.0, 0.1]), "elbow"), link_point_consumer),
        "ControllerSettings": (_controller_settings, controller_consumer),
        "SampledDataSettings": (sampled, with_sampled),
        "StrictSettings": (lambda: cr.StrictSettings(), with_strict),
        "CollisionSettings": (collision_settings, collision_consumer),
    }


# ---- fingerprints and poisoning -----------------------------------------------------------------------

SKIP = ("_us",)  # timings differ between calls


def snapshot(value, depth=0):
    """A comparable copy of a value: arrays copied, bound objects as their properties (two levels)."""
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.copy())
    if isinstance(value, enum.Enum):
        return ("enum", int(value.value) if not isinstance(value.value, int) else value.value)
    if isinstance(value, (bool, int, float, str, type(None))):
        return value
    if isinstance(value, (list, tuple)):
        return tuple(snapshot(v, depth) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((k, snapshot(v, depth)) for k, v in value.items()))
    if type(value).__module__.startswith("rangeguard._core"):
        if depth >= 2:
            return ("object", type(value).__name__)
        return ("object", type(value).__name__,
                tuple((p, snapshot(getattr(value, p), depth + 1)) for p in properties(type(value))
                      if not p.endswith(SKIP)))
    return repr(value)


def same(a, b):
    if isinstance(a, tuple) and a and a[0] == "array":
        return (isinstance(b, tuple) and b[0] == "array" and a[1:3] == b[1:3]
                and np.allclose(a[3], b[3], rtol=1e-9, atol=1e-12, equal_nan=True))
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (np.isnan(a) and np.isnan(b)) or abs(a - b) <= 1e-9 * (1 + abs(a))
    return a == b


def poison_for(v):
    if isinstance(v, bool):
        return not v
    if isinstance(v, enum.Enum):
        members = list(type(v))
        return members[(members.index(v) + 1) % len(members)]
    if isinstance(v, int):
        return 10**7
    if isinstance(v, float):
        return -0.5 if v >= 0 else float("nan")
    if isinstance(v, str):
        return v + "_poison"
    if isinstance(v, np.ndarray):
        return np.full(v.shape, 1e6, dtype=v.dtype) if v.size else v
    if isinstance(v, list):
        return []
    if isinstance(v, dict):
        return {}
    return None


def poison(value, depth=0):
    """In-place writes into every array reachable from value and plain writes into every property of every
    object reachable from it (aliasing). Raising is allowed; anything accepted must not reach the owner."""
    if depth > 2:
        return
    if isinstance(value, np.ndarray):
        for fill in (1e6, np.nan) if value.dtype.kind == "f" else (10**6,):
            try:
                value[...] = fill
            except (ValueError, TypeError):
                pass
        return
    if isinstance(value, (list, tuple)):
        for v in value:
            poison(v, depth + 1)
        if isinstance(value, list) and value:
            value.clear()
        return
    if isinstance(value, dict):
        for v in list(value.values()):
            poison(v, depth + 1)
        value.clear()
        return
    if type(value).__module__.startswith("rangeguard._core") and not isinstance(value, enum.Enum):
        for p in properties(type(value)):
            try:
                v = getattr(value, p)
            except Exception:
                continue
            poison(v, depth + 1)
            bad = poison_for(v)
            if bad is not None:
                try:
                    setattr(value, p, bad)
                except (AttributeError, TypeError, ValueError):
                    pass


def fingerprint(obj, behaviour):
    return (snapshot(behaviour()), snapshot(obj))


# ---- the walk -----------------------------------------------------------------------------------------


def test_every_bound_class_has_a_subject():
    have = set(subjects()) | set(plain_subjects())
    names = {k.rsplit(".", 1)[1] for k in bound_classes()}
    missing = sorted(names - have - ABSTRACT)
    assert missing == [], f"add a subject to tests/python/test_contract.py for {missing}"
    assert not (have - names), sorted(have - names)
    # The abstract bases are covered through their subclasses.
    objs = [o for v in subjects().values() for o, _ in v]
    for base in ABSTRACT:
        t = next(t for k, t in bound_classes().items() if k.endswith("." + base))
        assert any(isinstance(o, t) for o in objs) or base == "FilterSettings", base


def _read_only_cases():
    return [(name, i) for name, subs in subjects().items() for i in range(len(subs))]


@pytest.mark.parametrize("name,index", _read_only_cases())
def test_read_only_class_cannot_be_changed_through_its_properties(name, index):
    obj, behaviour = subjects()[name][index]
    props = properties(type(obj))
    assert props or name in {"QpSolver"}, name
    before = fingerprint(obj, behaviour)
    for p in props:
        value = getattr(obj, p)
        # a plain write raises (read-only property)
        with pytest.raises(AttributeError):
            setattr(obj, p, value)
        bad = poison_for(value)
        if bad is not None:
            with pytest.raises((AttributeError, TypeError)):
                setattr(obj, p, bad)
        # in-place writes into what it returns, and writes into objects it returns
        poison(value)
        after = fingerprint(obj, behaviour)
        assert same(before, after), f"{name}.{p}: writing into the returned value changed the object"


@pytest.mark.parametrize("name", sorted(plain_subjects()))
def test_plain_data_does_not_reach_an_object_built_from_it(name):
    make, consumer = plain_subjects()[name]
    settings = make()
    behaviour = consumer(settings)
    before = snapshot(behaviour())
    poison(settings)  # every property written, every array filled in place
    for p in properties(type(settings)):
        v = getattr(settings, p)
        bad = poison_for(v)
        if bad is not None:
            try:
                setattr(settings, p, bad)
            except (AttributeError, TypeError, ValueError):
                pass
    assert same(before, snapshot(behaviour())), f"{name}: a change of the settings reached the object built from them"


# ---- the reported bypasses, by name ---------------------------------------------------------------------


def test_reported_bypasses_are_closed():
    robot = _panda()
    ctrl = _controller(robot)
    out0 = _step(ctrl)
    v = ctrl.velocity_limit
    v[:] = 1e6
    np.testing.assert_array_equal(ctrl.velocity_limit, robot.velocity_limits)
    out1 = _step(ctrl)
    assert out1.status == out0.status
    np.testing.assert_allclose(out1.qdot, out0.qdot, rtol=1e-12, atol=1e-15)
    assert np.all(np.abs(out1.qdot) <= robot.velocity_limits + 1e-9)

    wall = core.HalfSpace(np.array([0.0, 0.0, 1.0]), -0.3, 5.0)
    n = wall.normal
    n[:] = np.nan
    np.testing.assert_array_equal(wall.normal, [0.0, 0.0, 1.0])

    table = core.LinkSphereHalfSpace(core.LinkSphere(1, 0.05), np.array([0.0, 0.0, 1.0]), -0.5, 10.0)
    h0 = _config_eval(table)()[0]
    table.sphere.radius = -0.5
    table.sphere.point = 10**7
    assert table.sphere.radius == 0.05 and table.sphere.point == 1
    np.testing.assert_array_equal(_config_eval(table)()[0], h0)

    pair = core.LinkSpherePair(core.LinkSphere(0, 0.05), core.LinkSphere(2, 0.05), 10.0)
    pair.a.point = 2
    assert pair.a.point == 0

    solver = core.QpSolver(2, 0, 1)
    solver.settings.feasibility_tolerance = float("nan")
    assert solver.settings.feasibility_tolerance == 1e-10
    with pytest.raises(AttributeError):
        solver.settings = core.QpSettings()


def test_arrays_given_to_constructors_are_copied():
    n, c, lo = np.array([0.0, 0.0, 1.0]), np.array([0.5, 0.0, 0.2]), -np.ones(7)
    wall, ball = core.HalfSpace(n, -0.3, 5.0), core.SphereObstacle(c, 0.1, 5.0)
    limits = core.JointPositionLimits(lo, np.ones(7), 0.0, 5.0)
    qlim = np.full(4, 1.5)
    f = core.SafetyFilter(core.SafetyFilterSettings(task_dim=3, joint_dim=4, joint_velocity_limit=qlim), [wall])
    before = (wall.evaluate(X3), ball.evaluate(X3), f.filter(J34, X3, 10 * U3).qdot)
    for a in (n, c, lo, qlim):
        a[:] = np.nan
    after = (wall.evaluate(X3), ball.evaluate(X3), f.filter(J34, X3, 10 * U3).qdot)
    assert same(snapshot(before), snapshot(after))
    np.testing.assert_array_equal(limits.lower, -np.ones(7))


# ---- RobotData keeps its model alive ---------------------------------------------------------------------


def test_data_used_after_its_model_was_deleted_is_refused_by_every_other_model():
    robot = _panda()
    data = robot.make_data()
    assert robot.update(data, Q0) == core.Status.Solved
    del robot
    gc.collect()
    assert data.updated
    for k in range(60):
        other = cr.RobotModel.from_urdf_file(IIWA if k % 2 else PANDA, cr.RobotModelSettings())
        q = np.zeros(other.nq)
        assert other.update(data, q) == core.Status.InvalidInput
        with pytest.raises(ValueError):
            other.frame_pose(data, 1)
        del other
        gc.collect()
    np.testing.assert_array_equal(data.q, Q0)  # the data's own model still reads


def test_same_urdf_reloaded_never_accepts_foreign_data():
    datas = []
    for _ in range(100):
        r = _panda()
        datas.append(r.make_data())
        del r
    accepted = 0
    for _ in range(100):
        r = _panda()
        for d in datas[-5:]:
            accepted += r.update(d, Q0) == core.Status.Solved
        del r
    assert accepted == 0


# ---- SafeVelocityController keeps the filter's contract -------------------------------------------------


def test_concurrent_step_and_time_steps_are_busy_or_exact():
    robot = _panda()
    shared, reference = _controller(robot), _controller(robot)
    N = 200
    rng = np.random.default_rng(7)
    Q = Q0 + 0.2 * rng.standard_normal((N, 7))
    Xd = np.tile(XD, (N, 1))
    Xdd = np.tile(XDD, (N, 1))
    results, stop = {"busy_steps": 0, "solved": 0, "errors": [], "time_steps_busy": 0}, threading.Event()

    def timer():
        while not stop.is_set():
            results["time_steps_busy"] += shared.time_steps(Q[:40], Xd[:40], Xdd[:40])["busy"]
            stop.wait(0.002)  # gaps, so that steps also find the controller free on a loaded machine

    th = threading.Thread(target=timer)
    th.start()
    try:
        for k in range(N):
            out = shared.step(Q[k], XD, XDD)
            ref = reference.step(Q[k], XD, XDD)
            if out.status == core.Status.Busy:
                results["busy_steps"] += 1
                if np.any(out.qdot != 0) or out.filter.status != core.Status.Busy or "busy" not in out.reason:
                    results["errors"].append((k, "busy with a command", out.reason))
            else:
                results["solved"] += 1
                if out.status != ref.status or not np.allclose(out.qdot, ref.qdot, rtol=1e-9, atol=1e-12):
                    results["errors"].append((k, out.status, np.abs(out.qdot - ref.qdot).max()))
    finally:
        stop.set()
        th.join()
    assert results["errors"] == []
    assert results["solved"] > 0
    # The GIL is released around both calls, so they overlap on two cores.
    print("busy steps:", results["busy_steps"], "busy in time_steps:", results["time_steps_busy"])


def test_reentrant_step_from_a_callback_is_busy():
    robot = _panda()
    seen = []
    holder = {}

    def c(x):
        inner = holder["ctrl"].step(Q0, XD, XDD)
        seen.append((inner.status, inner.qdot.copy(), inner.reason))
        with pytest.raises(RuntimeError, match="busy"):
            holder["ctrl"].reset()
        return x[2] + 1.0, np.array([0.0, 0.0, 1.0])

    ctrl = _controller(robot, callback=c)
    holder["ctrl"] = ctrl
    out = ctrl.step(Q0, XD, XDD)
    assert out.ok
    assert seen and all(s == core.Status.Busy and np.all(q == 0) and "busy" in r for s, q, r in seen)
    holder.clear()


def test_failed_step_invalidates_every_output_field():
    robot = _panda()
    ctrl = _controller(robot)
    good = ctrl.step(Q0, XD, XDD)
    assert good.ok and good.filter.status == core.Status.Solved
    q = Q0.copy()
    q[2] = np.nan
    for out in (ctrl.step(q, XD, XDD), ctrl.step_nominal(q, XDD), ctrl.step(Q0, XD, np.array([np.nan, 0, 0]))):
        assert out.status == core.Status.InvalidInput and not out.ok and out.reason
        f = out.filter
        assert f.status == core.Status.InvalidInput and not f.ok
        assert np.all(out.qdot == 0) and np.all(f.qdot == 0) and np.all(f.u == 0) and np.all(f.u_exec == 0)
        assert np.all(np.isnan(f.h)) and np.all(np.isnan(f.configuration_h))
        assert np.all(np.isnan(out.x)) and np.all(np.isnan(out.J)) and np.all(np.isnan(out.u_nom))
        assert np.all(np.isnan(out.h_next)) and np.all(np.isnan(out.configuration_h_next))
        assert out.max_abs_qdot == 0 and f.max_abs_qdot == 0 and f.num_active == 0
        assert np.all(f.barrier_active == 0) and np.all(f.hdot == 0) and np.all(f.hdot_certified == 0)


@pytest.mark.parametrize("exc", [KeyboardInterrupt, SystemExit, ZeroDivisionError])
def test_callback_exception_is_reraised_by_the_controller(exc):
    robot = _panda()

    def c(x):
        raise exc("from the callback")

    ctrl = _controller(robot, callback=c)
    with pytest.raises(exc, match="from the callback"):
        ctrl.step(Q0, XD, XDD)
    with pytest.raises(exc, match="from the callback"):
        ctrl.step_nominal(Q0, XDD)
    with pytest.raises(exc, match="from the callback"):
        ctrl.time_steps(np.tile(Q0, (3, 1)), np.tile(XD, (3, 1)), np.tile(XDD, (3, 1)))
    # The filter binding does the same (the reference behaviour).
    f = core.SafetyFilter(core.SafetyFilterSettings(task_dim=3, joint_dim=4), [core.GeneralInequality(c, 3, 1.0)])
    with pytest.raises(exc):
        f.filter(J34, X3, U3)


def test_reference_cycle_through_the_controller_is_collected(tmp_path):
    script = tmp_path / "cycle.py"
    script.write_text(textwrap.dedent(f"""
        import gc
        import numpy as np
        from rangeguard import _core as core
        from rangeguard._core import robot as cr

        def make():
            s = cr.RobotModelSettings(joints=[f"panda_joint{{i}}" for i in range(1, 8)])
            robot = cr.RobotModel.from_urdf_file({PANDA!r}, s)
            task = cr.PositionTask(robot, "panda_grasptarget", "ee")
            holder = {{}}
            def c(x):  # refers to the controller through its closure: a cycle
                return x[2] + 1.0 + 0.0 * len(holder), np.array([0.0, 0.0, 1.0])
            settings = cr.ControllerSettings()
            fs = settings.filter
            fs.dt = 0.01
            settings.filter = fs
            settings.gains = {{"position": 1.0}}
            ctrl = cr.SafeVelocityController(robot, task, settings, barriers=[core.GeneralInequality(c, 3, 5.0)])
            holder["ctrl"] = ctrl
            assert ctrl.step(np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8]), np.array([0.5, 0.0, 0.4]), np.zeros(3)).ok

        for _ in range(3):
            make()
        gc.collect()
        print("done")
        """))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "done" in r.stdout
    assert "leak" not in r.stderr, r.stderr


def test_one_kappa_rule_for_task_and_configuration_barriers():
    robot = _panda()
    task = cr.PositionTask(robot, "panda_grasptarget", "ee")
    links = [cr.LinkPoint("panda_link4", np.zeros(3), "elbow")]
    fast_wall = core.HalfSpace(np.array([-1.0, 0, 0]), -0.62, 150.0)  # kappa > 1/dt = 100
    fast_table = core.LinkSphereHalfSpace(core.LinkSphere(0, 0.08), np.array([0, 0, 1.0]), 0.0, 150.0)
    for kwargs in ({"barriers": [fast_wall]}, {"link_points": links, "configuration_barriers": [fast_table]}):
        with pytest.raises(ValueError, match="allow_kappa_above_sample_bound"):
            cr.SafeVelocityController(robot, task, _controller_settings(), **kwargs)
        s = _controller_settings()
        fs = s.filter
        fs.allow_kappa_above_sample_bound = True
        s.filter = fs
        ctrl = cr.SafeVelocityController(robot, task, s, **kwargs)
        assert ctrl.step(Q0, XD, XDD).status in (core.Status.Solved, core.Status.Relaxed)
    # The set on its own: the same rule, the same message.
    with pytest.raises(ValueError, match="allow_kappa_above_sample_bound"):
        core.ConfigurationBarrierSet([fast_table], 7, 1, 0.01)
    assert core.ConfigurationBarrierSet([fast_table], 7, 1, 0.01, allow_kappa_above_sample_bound=True).num_rows == 1


def test_huge_gain_is_saturated_not_zeroed():
    robot = _panda()
    s = _controller_settings()
    s.gains = {"position": 1e160}
    s.saturation = {"position": 0.5}
    ctrl = _controller(robot, barriers=[], config=False, settings=s)
    out = ctrl.step(Q0, XD, np.zeros(3))
    assert np.all(np.isfinite(out.u_nom))
    assert np.linalg.norm(out.u_nom) == pytest.approx(0.5, rel=1e-12)
    np.testing.assert_allclose(out.u_nom / 0.5, out.error / np.linalg.norm(out.error), rtol=1e-12)
