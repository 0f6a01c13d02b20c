"""The controller's sampled-data guarantee (docs/sampled_data.md) in closed loop on the kinematic
model q_{k+1} = q_k + dt qdot: random Panda cases with a wall across the way to the target (task
barrier on the end-effector position) and a table under the wrist sphere (configuration row). With
the guarantee off the first-order rows dip below 0 while the arm slides along the wall; with it on
h >= 0 at every sample. Also reported: the margin the guarantee spends (the standoff at the wall)
against the dip it removes, and the tracking cost."""

from __future__ import annotations

import numpy as np
import pytest

import rangeguard as rg
from rangeguard._core import robot as cr
from rangeguard.robot import RobotModel

pytest.importorskip("pybullet_data")

PANDA_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
Q0 = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8])
DT = 0.01


def _panda() -> RobotModel:
    return RobotModel("pybullet_data:franka_panda/panda.urdf", joints=PANDA_JOINTS,
                      fixed_joint_positions={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02})


def _controller(robot, x0, wall_normal, wall_d, sampled: bool, kappa: float):
    task = cr.PositionTask(robot.cpp, "panda_grasptarget", "ee")
    s = cr.ControllerSettings()
    fs = s.filter
    fs.dt = DT
    s.filter = fs
    s.gains = {"position": 3.0}
    s.saturation = {"position": 0.4}
    st = s.strict  # the first-order rows, with and without the sampled-data margin
    st.enabled = False
    s.strict = st
    sd = s.sampled_data
    sd.enabled = sampled
    s.sampled_data = sd
    wall = rg.HalfSpace(normal=wall_normal, d=wall_d, kappa=kappa, offset=0, name="wall")
    points = [cr.LinkPoint("panda_link7", np.zeros(3), "wrist")]
    table = rg.LinkSphereHalfSpace(rg.LinkSphere(0, 0.08), np.array([0.0, 0.0, 1.0]), 0.05, kappa, "table")
    return cr.SafeVelocityController(robot.cpp, task, s, barriers=[wall], link_points=points,
                                     configuration_barriers=[table])


def _run(ctrl, q0, x_target, steps=250):
    q = q0.copy()
    h_task, h_conf, err, margin, fails = [], [], [], [], 0
    for _ in range(steps):
        out = ctrl.step(q, x_target, np.zeros(3))
        if not out.ok:
            fails += 1
        h_task.append(float(out.filter.h[0]))
        h_conf.append(float(out.filter.configuration_h[0]))
        err.append(float(np.linalg.norm(out.error)))
        if len(out.barrier_margin):
            margin.append(float(out.barrier_margin[0]))
        q = q + DT * np.asarray(out.qdot)  # the kinematic model (sample and hold)
    out = ctrl.step(q, x_target, np.zeros(3))  # h at the last sample
    h_task.append(float(out.filter.h[0]))
    h_conf.append(float(out.filter.configuration_h[0]))
    return np.array(h_task), np.array(h_conf), np.array(err), np.array(margin), fails


def test_sampled_data_guarantee_keeps_h_nonnegative_in_closed_loop(seed):
    robot = _panda()
    rng = np.random.default_rng(seed + 19)
    task = cr.PositionTask(robot.cpp, "panda_grasptarget", "ee")
    data = robot.cpp.make_data()
    worst_off, dips, rows = 0.0, 0, []
    for case in range(6):
        q0 = Q0 + 0.2 * rng.standard_normal(7)
        robot.cpp.update(data, q0)
        x0, _ = task.evaluate(robot.cpp, data)
        # a wall across the way to a target 0.35 m away, hit at an angle so that the arm slides along it
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        normal = -direction + 0.6 * np.cross(direction, rng.standard_normal(3))
        normal /= np.linalg.norm(normal)
        x_target = x0 + 0.35 * direction
        wall_d = float(normal @ x0) - 0.12  # h0 = 0.12 m
        kappa = float(rng.uniform(10.0, 40.0))
        off = _run(_controller(robot, x0, normal, wall_d, False, kappa), q0, x_target)
        on = _run(_controller(robot, x0, normal, wall_d, True, kappa), q0, x_target)
        assert off[4] == 0 and on[4] == 0, (case, off[4], on[4])
        # the guarantee: h >= 0 at every sample, task and configuration rows
        assert on[0].min() >= 0.0, (case, on[0].min())
        assert on[1].min() >= 0.0, (case, on[1].min())
        worst_off = min(worst_off, off[0].min(), off[1].min())
        dips += int(np.sum(off[0] < 0) + np.sum(off[1] < 0))
        active = off[0] < 1e-3
        rows.append((case, kappa, off[0].min(), on[0].min(), float(np.mean(on[0][on[0] < 2e-2])) if np.any(on[0] < 2e-2) else np.nan,
                     float(on[3].mean()), float(off[2].mean()), float(on[2].mean()), int(active.sum())))
    print("\ncase kappa  min h off    min h on   mean h on near wall  mean margin  track err off  on  (m)  steps near wall")
    for r in rows:
        print(f"{r[0]:4d} {r[1]:5.1f} {r[2]: .3e} {r[3]: .3e} {r[4]: .3e}          {r[5]:.3e}    {r[6]:.4f}  {r[7]:.4f}  {r[8]}")
    print(f"steps with h < 0 without the guarantee: {dips}, deepest {worst_off:.3e} m")
    # the cases exercise what the guarantee removes
    assert dips > 0 and worst_off < 0.0


def test_sampled_data_settings_are_validated():
    robot = _panda()
    task = cr.PositionTask(robot.cpp, "panda_grasptarget", "ee")
    s = cr.ControllerSettings()
    s.gains = {"position": 1.0}
    st = s.strict
    st.enabled = False
    s.strict = st
    sd = s.sampled_data
    sd.enabled = True
    s.sampled_data = sd
    with pytest.raises(ValueError, match="needs filter.dt > 0"):
        cr.SafeVelocityController(robot.cpp, task, s)
    fs = s.filter
    fs.dt = DT
    s.filter = fs
    sd.speed_growth = 0.5
    s.sampled_data = sd
    with pytest.raises(ValueError, match="speed_growth"):
        cr.SafeVelocityController(robot.cpp, task, s)
    sd.speed_growth = 2.0
    s.sampled_data = sd
    bad = rg.GeneralInequality(lambda x: (float(x[0]), np.array([1.0, 0.0, 0.0])), 3, 1.0)
    with pytest.raises(ValueError, match="not supported"):
        cr.SafeVelocityController(robot.cpp, task, s, barriers=[bad])
    ctrl = cr.SafeVelocityController(robot.cpp, task, s)
    out = ctrl.step(Q0, np.array([0.5, 0.0, 0.4]), np.zeros(3))
    assert out.ok and len(out.speed_box) == 7 and np.all(out.speed_box == 0.2)  # the floor at the first step
