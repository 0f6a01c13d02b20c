#!/usr/bin/env python3
"""02_configuration_barriers (Python): barriers on the joint configuration, beside a task barrier.

The same case as examples/02_configuration_barriers.cpp. The pybullet_data Panda (7 joints) moves
its end effector (position task, 3-D, so 4 joints of redundancy) through three targets: far and low
in front, next to its own base, then high behind. On the way it must respect

* the URDF joint position limits with a 0.1 rad margin (JointPositionLimits, 14 rows);
* an elbow sphere (r = 8 cm on panda_link4) above a table at z = 0.5 m (LinkSphereHalfSpace);
* a self-collision pair: a hand sphere (7 cm, panda_hand) and a base sphere (10 cm, panda_link1);
* a wall on the end-effector position, y >= -0.1 m (a task-space HalfSpace);
* the URDF joint velocity limits (the controller's default).

Kinematic simulation, q <- q + dt qdot, 15 s at dt = 5 ms. Prints one CSV line per step (the
smallest h row of each barrier, m or rad) and a summary; exits 1 if any row goes below -1e-4.

Run: python examples/02_configuration_barriers.py   (pip install rangeguard, with pybullet for the URDF)
"""

from __future__ import annotations

import sys

import numpy as np

import rangeguard as rg
from rangeguard.robot import ControllerSettings, LinkPoint, RobotModel, SafeVelocityController, make_joint_position_limits
from rangeguard._core import robot as cr

DT = 0.005  # s
STEPS = 3000
# (end of phase in steps, end-effector target in m)
TARGETS = [(800, (0.85, 0.0, 0.1)), (1600, (0.0, -0.12, 0.35)), (STEPS, (-0.2, -0.3, 1.0))]


def main() -> int:
    robot = RobotModel("pybullet_data:franka_panda/panda.urdf", joints=[f"panda_joint{i}" for i in range(1, 8)],
                       fixed_joint_positions={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02})
    task = cr.PositionTask(robot.cpp, "panda_grasptarget", "ee")

    # Collision-sphere centres on links (index = position in this list) and the configuration barriers.
    points = [LinkPoint("panda_link4", np.zeros(3), "elbow"), LinkPoint("panda_hand", np.zeros(3), "hand"),
              LinkPoint("panda_link1", np.zeros(3), "base")]
    elbow, hand, base = rg.LinkSphere(0, 0.08), rg.LinkSphere(1, 0.07), rg.LinkSphere(2, 0.10)
    configuration = [
        make_joint_position_limits(robot.cpp, margin=0.1, kappa=10.0, name="joint_limits"),
        rg.LinkSphereHalfSpace(elbow, np.array([0.0, 0.0, 1.0]), 0.5, 10.0, "elbow_table"),
        rg.LinkSpherePair(hand, base, 10.0, "hand_base"),
    ]
    wall = rg.HalfSpace(normal=np.array([0.0, 1.0, 0.0]), d=-0.1, kappa=10.0, offset=0, name="wall")

    settings = ControllerSettings()  # velocity_limits: the URDF's, by default
    settings.filter = rg.SafetyFilterSettings(task_dim=3, joint_dim=7, dt=DT)
    settings.gains = {"position": 2.0}  # 1/s
    settings.saturation = {"position": 0.25}  # m/s
    ctrl = SafeVelocityController(robot.cpp, task, settings, barriers=[wall], link_points=points,
                                  configuration_barriers=configuration)
    rows = np.cumsum([0] + [b.num_rows for b in configuration])  # each barrier's rows in configuration_h

    q = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8])  # rad
    names = ["wall"] + [b.name for b in configuration]
    print("k,t," + ",".join(f"h_{n}" for n in names))
    H = np.zeros((STEPS, len(names)))
    failed = 0
    for k in range(STEPS):
        target = next(np.array(p) for end, p in TARGETS if k < end)
        out = ctrl.step(q, target, np.zeros(3))
        failed += not out.ok
        ch = np.asarray(out.filter.configuration_h)
        H[k] = [out.filter.h[0]] + [ch[rows[i]:rows[i + 1]].min() for i in range(len(configuration))]
        print(f"{k},{k * DT:.3f}," + ",".join(f"{v:.9g}" for v in H[k]))
        q = q + DT * np.asarray(out.qdot)  # kinematic simulation
    below = int(np.sum(np.any(H < -1e-4, axis=1)))
    print(f"# steps {STEPS}, failed {failed}, steps with a row below -1e-4: {below}, min h per barrier: "
          + ", ".join(f"{n} {v:.3g}" for n, v in zip(names, H.min(axis=0))))
    return 0 if failed == 0 and below == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
