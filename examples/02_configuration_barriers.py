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

Run: python examples/02_configuration_barriers.py   (the rangeguard package; its pybullet gives the URDF)
"""

from __future__ import annotations

import sys

import numpy as np

from rangeguard.robot import (ControllerSettings, HalfSpace, JointPositionLimits, LinkSphere, LinkSphereHalfSpace,
                              LinkSpherePair, PositionTask, RobotModel, SafeVelocityController)

DT = 0.005  # s
STEPS = 3000
# (end of phase in steps, end-effector target in m)
TARGETS = [(800, (0.85, 0.0, 0.1)), (1600, (0.0, -0.12, 0.35)), (STEPS, (-0.2, -0.3, 1.0))]


def main() -> int:
    robot = RobotModel("pybullet_data:franka_panda/panda.urdf", joints=[f"panda_joint{i}" for i in range(1, 8)],
                       fixed_joint_positions={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02})
    task = PositionTask("panda_grasptarget", name="ee")

    # Collision spheres on links, named by frame, and the barriers on the task and on the configuration.
    elbow = LinkSphere("panda_link4", radius=0.08, name="elbow")
    hand = LinkSphere("panda_hand", radius=0.07, name="hand")
    base = LinkSphere("panda_link1", radius=0.10, name="base")
    barriers = [
        HalfSpace(normal=np.array([0.0, 1.0, 0.0]), d=-0.1, kappa=10.0, offset=0, name="wall"),
        JointPositionLimits(margin=0.1, kappa=10.0, name="joint_limits"),
        LinkSphereHalfSpace(elbow, normal=[0.0, 0.0, 1.0], d=0.5, kappa=10.0, name="elbow_table"),
        LinkSpherePair(hand, base, kappa=10.0, name="hand_base"),
    ]

    settings = ControllerSettings()  # velocity_limits: the URDF's, by default
    settings.filter.dt = DT  # s: enables the kappa <= 1/dt check
    settings.gains = {"position": 2.0}  # 1/s
    settings.saturation = {"position": 0.25}  # m/s
    ctrl = SafeVelocityController(robot, task, settings, barriers)

    q = np.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8])  # rad
    names = ctrl.barrier_names  # wall, joint_limits, elbow_table, hand_base
    print("k,t," + ",".join(f"h_{n}" for n in names))
    H = np.zeros((STEPS, len(names)))
    failed = 0
    for k in range(STEPS):
        target = next(np.array(p) for end, p in TARGETS if k < end)
        out = ctrl.step(q, target, np.zeros(3))
        failed += not out.ok
        H[k] = list(ctrl.min_h(out).values())  # the smallest row of each barrier, by name
        print(f"{k},{k * DT:.3f}," + ",".join(f"{v:.9g}" for v in H[k]))
        q = q + DT * out.qdot  # kinematic simulation
    below = int(np.sum(np.any(H < -1e-4, axis=1)))
    print(f"# steps {STEPS}, failed {failed}, steps with a row below -1e-4: {below}, min h per barrier: "
          + ", ".join(f"{n} {v:.3g}" for n, v in zip(names, H.min(axis=0))))
    return 0 if failed == 0 and below == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
