"""Scenario files -> the C++ SafeVelocityController, with the URDF velocity limits by default (docs/scenario_format.md).

* ``joint_velocity_limit``: absent / null / "urdf" = the URDF's limits of the active joints, "unlimited" =
  none (one UserWarning naming the scenario per controller), a number or a list; bad values are refused
  with one line naming the field.
* ``link_spheres`` / ``configuration_barriers``: parsed, validated (one-line errors), built into the
  controller; in a closed loop their log columns equal h computed independently from the robot's
  frame placements, and stay >= -1e-4.
"""

from __future__ import annotations

import copy
import json
import warnings

import numpy as np
import pytest

import rangeguard as rg
from rangeguard._core import robot as cr
from rangeguard.experiments.panda import run_metrics, run_trajectory
from rangeguard.scenarios import Scenario, ScenarioError, list_scenarios, make_controller, make_robot

pytest.importorskip("pybullet_data")


def _raw(name: str) -> dict:
    with open(list_scenarios()[name]) as fh:
        return json.load(fh)


def _scenario(d: dict) -> Scenario:
    return Scenario.from_dict(json.loads(json.dumps(d)))


def _controller(sc: Scenario):
    robot = make_robot(sc)
    return robot, make_controller(sc, robot, barriers=[])


# ---------------------------------------------------------------------- velocity limits
def test_paper_scenarios_are_explicitly_unlimited():
    for name in ("S1", "S2", "S3"):
        assert _raw(name)["joint_velocity_limit"] == "unlimited"
        assert _scenario(_raw(name)).velocity_limits == "unlimited"


@pytest.mark.parametrize("value", ["absent", None, "urdf"])
def test_default_is_the_urdf_limits_of_the_active_joints(value):
    d = _raw("S2")  # joints 3 and 5 locked
    if value == "absent":
        del d["joint_velocity_limit"]
    else:
        d["joint_velocity_limit"] = value
    sc = _scenario(d)
    assert sc.velocity_limits == "urdf"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning for the default
        robot, ctrl = _controller(sc)
    urdf = np.asarray(robot.velocity_limits)
    active = [robot.joint_index(j) for j in robot.joint_names if j not in sc.locked_joints]
    np.testing.assert_array_equal(ctrl.velocity_limit, urdf[active])
    assert ctrl.velocity_limit.size == 5 and ctrl.warnings == []
    # and the closed loop respects them (S2 T1 reaches into the wall at up to ~2 rad/s unlimited)
    log = run_trajectory(sc, 0, "proposed", "kinematic", steps=200, robot=robot)
    assert np.all(np.abs(log.qdot[:, active]) <= urdf[active] * (1 + 1e-9))


def test_unlimited_warns_once_per_controller_naming_the_scenario():
    sc = _scenario(_raw("S1"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot, ctrl = _controller(sc)
        for _ in range(5):
            ctrl.step(np.asarray(sc.trajectories[0].q0, float), np.zeros(6), np.zeros(6))
    msgs = [str(w.message) for w in caught]
    assert len(msgs) == 1, msgs
    assert msgs[0].startswith("scenario 'S1': velocity_limits = unlimited") and ctrl.velocity_limit.size == 0


def test_number_and_list():
    d = _raw("S2")
    d["joint_velocity_limit"] = 0.7
    robot, ctrl = _controller(_scenario(d))
    np.testing.assert_array_equal(ctrl.velocity_limit, np.full(5, 0.7))
    d["joint_velocity_limit"] = [0.1, 0.2, 0.3, 0.4, 0.5]
    robot, ctrl = _controller(_scenario(d))
    np.testing.assert_array_equal(ctrl.velocity_limit, [0.1, 0.2, 0.3, 0.4, 0.5])


@pytest.mark.parametrize("value,match", [
    ("none", r"joint_velocity_limit: 'none' is not allowed; use \"urdf\""),
    (-1.0, r"joint_velocity_limit \(rad/s\): must be > 0"),
    (0, r"joint_velocity_limit \(rad/s\): must be > 0"),
    ([1.0] * 7, r"joint_velocity_limit \(rad/s, one per active joint\): must have 5 entries, got 7"),
    (True, r"joint_velocity_limit \(rad/s\): must be a number"),
    ({"a": 1}, r"joint_velocity_limit \(rad/s\): must be a number"),
])
def test_bad_velocity_limits_are_refused(value, match):
    d = _raw("S2")
    d["joint_velocity_limit"] = value
    with pytest.raises(ScenarioError, match=match) as exc:
        _scenario(d)
    assert "\n" not in str(exc.value)


# ---------------------------------------------------------------------- singularity damping
def test_paper_scenarios_are_explicitly_undamped():
    for name in ("S1", "S2", "S3"):
        assert _raw(name)["singularity"] == "off"
        sc = _scenario(_raw(name))
        assert sc.singularity == (0.0, 0.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the paper scenarios are unlimited (warned)
            _, ctrl = _controller(sc)
        g = ctrl.settings.filter.singularity
        assert (g.damping, g.damping_region) == (0.0, 0.0)


@pytest.mark.parametrize("value, want", [
    (None, (cr.DEFAULT_SINGULARITY_DAMPING, cr.DEFAULT_SINGULARITY_DAMPING_REGION)),  # absent: the default
    ("off", (0.0, 0.0)),
    ({"damping": 0.1}, (0.1, 0.0)),
    ({"damping": 0.02, "region": 0.08}, (0.02, 0.08)),
])
def test_singularity_reaches_the_controller(value, want):
    d = _raw("S2")
    del d["singularity"]
    if value is not None:
        d["singularity"] = value
    sc = _scenario(d)
    for method, expected in (("proposed", want), ("sampled_data", want), ("baseline", (0.0, 0.0))):
        robot = make_robot(sc)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # S2 is unlimited (warned)
            g = make_controller(sc, robot, method=method, barriers=[]).settings.filter.singularity
        assert (g.damping, g.damping_region) == expected, method
    assert cr.ControllerSettings().filter.singularity.damping == cr.DEFAULT_SINGULARITY_DAMPING == 0.05
    assert cr.ControllerSettings().filter.singularity.damping_region == cr.DEFAULT_SINGULARITY_DAMPING_REGION == 0.05
    assert rg.SafetyFilterSettings(task_dim=6, joint_dim=6).singularity.damping == 0.0  # the core filter: the paper's


@pytest.mark.parametrize("value, match", [
    ("on", r"singularity: 'on' is not allowed; use \"off\""),
    (0.05, r"singularity: 0.05 is not allowed"),
    ({}, r"singularity: missing fields \['damping'\]"),
    ({"damping": -0.1}, r"singularity.damping \(J's units, e.g. m/rad\): must be >= 0"),
    ({"damping": "0.1"}, r"singularity.damping .*: must be a number"),
    ({"damping": 0.05, "region": float("inf")}, r"singularity.region .*: must be a finite number"),
    ({"damping": 0.05, "region": -1}, r"singularity.region .*: must be >= 0"),
    ({"damping": 0.05, "epsilon": 0.05}, r"singularity: unknown fields \['epsilon'\]"),
])
def test_bad_singularity_is_refused(value, match):
    d = _raw("S2")
    d["singularity"] = value
    with pytest.raises(ScenarioError, match=match) as exc:
        _scenario(d)
    assert "\n" not in str(exc.value)


# ---------------------------------------------------------------------- configuration barriers
SPHERES = [
    {"name": "elbow", "frame": "panda_link4", "offset": [0.0, 0.0, 0.0], "radius": 0.06},
    {"name": "wrist", "frame": "panda_link7", "offset": [0.0, 0.0, 0.05], "radius": 0.05},
    {"name": "hand", "frame": "panda_hand", "radius": 0.05},
    {"name": "base", "frame": "panda_link1", "radius": 0.08},
]


def _with_configuration(barriers, spheres=SPHERES, base="S2"):
    d = _raw(base)
    d["joint_velocity_limit"] = "urdf"
    d["link_spheres"] = copy.deepcopy(spheres)
    d["configuration_barriers"] = copy.deepcopy(barriers)
    return d


# Around S2 T1 (the end effector moves +x into the wall, then circles): a ceiling over the elbow (which
# rises), a sphere ahead of the wrist, a box beside the hand (the circle moves it -y), the hand-base pair.
GOOD = [
    {"type": "joint_limits", "margin": 0.05, "kappa": 10.0},
    {"type": "halfspace", "sphere": "elbow", "normal": [0, 0, -1], "d": -0.708, "kappa": 10.0, "name": "ceiling"},
    {"type": "sphere", "sphere": "wrist", "center": [0.43, 0.13, 0.74], "radius": 0.05, "kappa": 10.0},
    {"type": "box", "sphere": "hand", "center": [0.4, -0.05, 0.6], "half_extents": [0.1, 0.05, 0.1],
     "rotvec": [0, 0, 0.1], "kappa": 10.0},
    {"type": "pair", "spheres": ["hand", "base"], "kappa": 10.0},
]


def test_configuration_entries_are_parsed_and_built():
    sc = _scenario(_with_configuration(GOOD))
    assert [b.name for b in sc.configuration_barriers] == ["joint_limits", "ceiling", "wrist_sphere", "hand_box",
                                                          "hand_base"]
    robot, ctrl = _controller(sc)
    points, barriers = sc.make_configuration_barriers(robot)
    assert [p.frame for p in points] == ["panda_link4", "panda_link7", "panda_hand", "panda_link1"]
    assert [b.kind for b in barriers] == ["joint_position_limits", "link_sphere_half_space", "link_sphere_obstacle",
                                          "link_sphere_box", "link_sphere_pair"]
    assert ctrl.num_configuration_rows == 2 * 5 + 4


def _frame_point(robot, q, frame, offset):
    R, p = robot.frame_placement(q, frame)
    return p + R @ np.asarray(offset, float)


def test_closed_loop_columns_equal_independent_values_and_hold():
    """S2 T1 with the URDF limits, joint limits, the elbow under a ceiling, the wrist away from a sphere, the
    hand out of a box and the hand away from the base: every configuration column of the log equals its h
    from the frame placements (independent of the barrier code), and none goes below -1e-4."""
    d = _with_configuration(GOOD)
    sc = _scenario(d)
    log = run_trajectory(sc, 0, "proposed", "kinematic", steps=800)
    assert log.barrier_names == ["ee_wall", "joint_limits", "ceiling", "wrist_sphere", "hand_box", "hand_base"]
    robot = make_robot(sc)
    lo, hi = np.asarray(robot.lower_limits), np.asarray(robot.upper_limits)
    active = [i for i, j in enumerate(robot.joint_names) if j not in sc.locked_joints]
    R_box = rg.se3.exp_so3(np.array([0, 0, 0.1]))
    for k in range(0, 800, 7):
        q = log.q[k]
        qa = q[active]
        jl = min(np.min(qa - lo[active] - 0.05), np.min(hi[active] - 0.05 - qa))
        elbow = _frame_point(robot, q, "panda_link4", [0, 0, 0])
        wrist = _frame_point(robot, q, "panda_link7", [0, 0, 0.05])
        hand = _frame_point(robot, q, "panda_hand", [0, 0, 0])
        base = _frame_point(robot, q, "panda_link1", [0, 0, 0])
        r = R_box.T @ (hand - np.array([0.4, -0.05, 0.6]))
        half = np.array([0.1, 0.05, 0.1])
        outside = np.linalg.norm(r - np.clip(r, -half, half))
        box = outside if outside > 0 else np.max(np.abs(r) - half)
        want = [jl, 0.708 - elbow[2] - 0.06, np.linalg.norm(wrist - [0.43, 0.13, 0.74]) - 0.05 - 0.05, box - 0.05,
                np.linalg.norm(hand - base) - 0.05 - 0.08]
        np.testing.assert_allclose(log.h[k, 1:], want, atol=1e-12)
    met = run_metrics(log)
    assert met["failures"] == 0
    assert np.min(log.h) > -1e-4 and np.min(log.h_final) > -1e-4
    for col in (2, 3, 4):  # the ceiling, the sphere and the box are reached
        assert np.min(log.h[:, col]) < 2e-3, (log.barrier_names[col], np.min(log.h[:, col]))


@pytest.mark.parametrize("mutate,match", [
    (lambda d: d["configuration_barriers"].append({"type": "cylinder", "kappa": 1.0}),
     r"configuration_barriers\[5\]\.type: must be one of \['box', 'halfspace', 'joint_limits', 'pair', 'sphere'\]"),
    (lambda d: d["configuration_barriers"][1].update(sphere="knee"),
     r"configuration_barriers\[1\]\.sphere: 'knee' is not a link sphere; link_spheres: \['base', 'elbow'"),
    (lambda d: d["configuration_barriers"][1].pop("d"), r"configuration_barriers\[1\] \(halfspace\): missing fields \['d'\]"),
    (lambda d: d["configuration_barriers"][1].update(center=[0, 0, 0]),
     r"configuration_barriers\[1\] \(halfspace\): unknown fields \['center'\]"),
    (lambda d: d["configuration_barriers"][1].update(normal=[0, 0, 0]), r"\[1\]\.normal: must not be the zero vector"),
    (lambda d: d["configuration_barriers"][1].update(kappa=500.0), r"barrier 'ceiling' has κ = 500 > 1/Δt = 200"),
    (lambda d: d["configuration_barriers"][2].update(name="ceiling"), r"duplicate barrier names"),
    (lambda d: d["configuration_barriers"][2].update(name="ee_wall"), r"duplicate barrier names"),
    (lambda d: d["configuration_barriers"][3].update(half_extents=[0.1, 0.0, 0.1]),
     r"\[3\]\.half_extents \(m\)\[1\]: must be > 0"),
    (lambda d: d["configuration_barriers"][4].update(spheres=["hand", "hand"]), r"must name 2 different link spheres"),
    (lambda d: d["configuration_barriers"][4].update(spheres=["hand"]), r"\[4\]\.spheres: must name 2 link spheres, got 1"),
    (lambda d: d["configuration_barriers"][0].update(margin=-0.1), r"\[0\]\.margin \(rad or m\): must be >= 0"),
    (lambda d: d["link_spheres"].append(dict(SPHERES[0])), r"link_spheres: duplicate name 'elbow'"),
    (lambda d: d["link_spheres"][0].update(radius=-1), r"link_spheres\[0\]\.radius \(m\): must be >= 0"),
    (lambda d: d["link_spheres"][0].pop("frame"), r"link_spheres\[0\]: missing fields \['frame'\]"),
    (lambda d: d["link_spheres"][0].update(offset=[0, 0]), r"link_spheres\[0\]\.offset \(m\): must have 3 entries"),
])
def test_bad_configuration_entries(mutate, match):
    d = _with_configuration(GOOD)
    mutate(d)
    with pytest.raises(ScenarioError, match=match) as exc:
        _scenario(d)
    assert "\n" not in str(exc.value)


def test_unknown_link_frame_is_refused_when_the_controller_is_built():
    d = _with_configuration(GOOD)
    d["link_spheres"][0]["frame"] = "panda_knee"
    sc = _scenario(d)
    with pytest.raises(ScenarioError, match=r"link_spheres\[0\]\.frame: 'panda_knee' is not a frame of panda.urdf"):
        _controller(sc)


def test_unlimited_warning_is_shown_once_per_scenario_per_process():
    """With Python's default warning filters, reproduce-like runs warn once per unlimited scenario (not per
    run, not per step); the CLI prints it as one line."""
    import subprocess
    import sys

    code = ("from rangeguard.experiments.panda import run_trajectory\n"
            "from rangeguard.scenarios import load_scenario\n"
            "for name in ('S1', 'S2', 'S1'):\n"
            "    sc = load_scenario(name)\n"
            "    for i in range(len(sc.trajectories)):\n"
            "        for m in ('baseline', 'proposed'):\n"
            "            run_trajectory(sc, i, m, 'kinematic', steps=3)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=str(list_scenarios()["S1"].parent.parent))
    assert res.returncode == 0, res.stderr
    warned = [ln for ln in res.stderr.splitlines() if "UserWarning" in ln]
    assert len(warned) == 2, res.stderr
    assert "scenario 'S1': velocity_limits = unlimited" in warned[0] and "scenario 'S2'" in warned[1]
