#!/usr/bin/env python3
"""01_closed_loop (Python): a complete safe velocity-control loop for the Franka Panda.

The same case as examples/01_closed_loop.cpp, the paper's scenario S2, trajectory T1
(scenarios/S2.json): the pybullet_data Panda with joints 3 and 5 locked (a 5-joint arm for a 6-D
pose task), the end effector asked to follow a horizontal circle that lies entirely beyond a virtual
wall 5 cm ahead of it, and a kinematic simulation q <- q + dt * qdot. One SafeVelocityController.step
per 5 ms control period does forward kinematics, the pose task, the nominal law
u_nom = xdot_d + sat(K e), the safety filter (wall row, and the URDF's joint velocity limits, which
apply by default) and returns qdot.

Run:
    python examples/01_closed_loop.py [steps (default 2400 = 12 s)] [qr|svd]

The last argument chooses how the filter decomposes J: "qr" (the default) or "svd" (docs/range_basis.md).
Output: one CSV line per step (k, t, h of the wall, position error, max |qdot|, q) and a summary, the
same columns as the C++ program; tests/python/test_examples.py compares every number with the Python
run of the same case (rangeguard.experiments.panda.run_trajectory on S2 T1 with the URDF velocity limits).
"""

from __future__ import annotations

import sys

import numpy as np

import rangeguard as rg
from rangeguard.robot import ControllerSettings, HalfSpace, PoseTask, RobotModel, SafeVelocityController


def main(argv) -> int:
    steps = int(argv[1]) if len(argv) > 1 else 2400
    try:
        decomposition = rg.decomposition(argv[2] if len(argv) > 2 else "qr")  # RankSettings' default: qr
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    dt = 0.005  # s

    # Robot: the 7 arm joints are controlled, the fingers held at 2 cm, joints 3 and 5 locked.
    panda = RobotModel("pybullet_data:franka_panda/panda.urdf", joints=[f"panda_joint{i}" for i in range(1, 8)],
                       fixed_joint_positions={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
                       locked_joints=["panda_joint3", "panda_joint5"])

    # Start configuration and the end-effector orientation there.
    q = np.array([0.0, -0.6, 0.3, -2.2, -0.3, 1.6, 0.8])  # rad
    R0, _ = panda.frame_placement(q, "panda_grasptarget")

    # Task: the pose of panda_grasptarget, orientation in exponential coordinates relative to R0.
    ee = PoseTask("panda_grasptarget", reference_rotation=R0, name="ee")
    # Barrier on the task: the wall -x >= -0.4145 m (x <= 0.4145 m) on the end-effector position, kappa = 5 1/s.
    wall = HalfSpace(normal=np.array([-1.0, 0.0, 0.0]), d=-0.4145, kappa=5.0, offset=0, name="ee_wall")

    settings = ControllerSettings()
    settings.filter.dt = dt  # enables the kappa <= 1/dt check
    settings.filter.rank.decomposition = decomposition
    settings.gains = {"position": 2.0, "orientation": 2.0}  # K, 1/s
    settings.saturation = {"position": 0.2, "orientation": 0.6}  # max |K e|: m/s, rad/s
    # settings.velocity_limits = VelocityLimitSource.Urdf   # the default: the URDF's joint velocity limits
    controller = SafeVelocityController(panda, ee, settings, [wall])

    # Desired end-effector motion: a horizontal circle of radius 8 cm, period 6 s; orientation held.
    c, a, b = np.array([0.5145, 0.0591, 0.5092]), np.array([0.08, 0.0, 0.0]), np.array([0.0, 0.08, 0.0])
    w = 2.0 * np.pi / 6.0  # rad/s

    print("k,t,h_wall,err_pos,max_abs_qdot,q1,q2,q3,q4,q5,q6,q7")
    min_h, max_qdot, sum_e2, below, failed = np.inf, 0.0, 0.0, 0, 0
    for k in range(steps):
        th = w * (k * dt)
        p_d = c + a * np.cos(th) + b * np.sin(th)
        v_d = w * (-a * np.sin(th) + b * np.cos(th))
        x_d = ee.coordinates(p_d, R0)
        xdot_d = ee.twist_to_rate(x_d, v_d, np.zeros(3))

        out = controller.step(q, x_d, xdot_d)
        failed += not out.ok  # out.qdot is 0 then
        h = controller.h(out)["ee_wall"][0]  # m, >= 0 on the safe side
        err = float(np.linalg.norm(x_d[:3] - out.x[:3]))
        print(f"{k},{k * dt:.17g},{h:.17g},{err:.17g},{out.max_abs_qdot:.17g},"
              + ",".join(f"{v:.17g}" for v in q))
        min_h, max_qdot, sum_e2 = min(min_h, h), max(max_qdot, out.max_abs_qdot), sum_e2 + err * err
        below += h < -1e-4

        q = q + dt * out.qdot  # kinematic simulation (the real robot: send out.qdot)
    print(f"# steps {steps}, failed {failed}, min h {min_h:.6g} m, steps with h < -1e-4: {below}, "
          f"max |qdot| {max_qdot:.4g} rad/s, position RMS {np.sqrt(sum_e2 / max(steps, 1)):.4g} m")
    return 0 if failed == 0 and below == 0 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
