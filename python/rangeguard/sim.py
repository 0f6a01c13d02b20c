"""Simulators behind one interface, so filter effects can be told apart from physics.

Both take an arm joint-velocity command q̇ (n,) held for one sample time Δt
(sample-and-hold, paper IV-E) and report the arm configuration q (n,):

``KinematicSim``
    q ← q + Δt q̇: the exact discrete kinematic model the filter assumes.

``PyBulletSim``
    The same URDF in PyBullet (DIRECT mode, one physics client per instance, gravity
    on, fixed base). Every step the arm joints get VELOCITY_CONTROL with target q̇ and
    the URDF effort limits as maximum motor forces; all other movable joints
    (e.g. gripper fingers) are held in POSITION_CONTROL at the robot model's fixed
    values. One physics step per control step: ``setTimeStep(dt)``. PyBullet enforces
    the URDF joint limits; the kinematic simulator does not.

Use them as context managers (``with PyBulletSim(...) as sim:``) or call ``close()``.
"""

from __future__ import annotations

from typing import Dict, List, Optional

import numpy as np

from .robot import RobotModel

__all__ = ["Simulator", "KinematicSim", "PyBulletSim", "make_simulator", "SIMULATORS", "TRACKING_ERROR"]


class Simulator:
    """Interface: reset(q0), q(), step(qdot), close(). Times in s."""

    name = "simulator"

    def __init__(self, robot: RobotModel, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        self.robot = robot
        self.dt = float(dt)
        self.time = 0.0

    def reset(self, q0: np.ndarray) -> None:
        raise NotImplementedError

    def q(self) -> np.ndarray:
        """Current arm configuration (n,)."""
        raise NotImplementedError

    def step(self, qdot: np.ndarray) -> None:
        """Apply arm joint velocity qdot (n,) for one sample time."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> "Simulator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check(self, v: np.ndarray, what: str) -> np.ndarray:
        v = np.asarray(v, dtype=float).reshape(-1)
        if v.shape[0] != self.robot.nq:
            raise ValueError(f"{what} has {v.shape[0]} entries, expected {self.robot.nq}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{what} is not finite: {v}")
        return v


class KinematicSim(Simulator):
    """q ← q + Δt q̇ (exact sample-and-hold kinematics)."""

    name = "kinematic"

    def __init__(self, robot: RobotModel, dt: float, q0: Optional[np.ndarray] = None) -> None:
        super().__init__(robot, dt)
        self._q = robot.neutral() if q0 is None else self._check(q0, "q0").copy()

    def reset(self, q0: np.ndarray) -> None:
        self._q = self._check(q0, "q0").copy()
        self.time = 0.0

    def q(self) -> np.ndarray:
        return self._q.copy()

    def step(self, qdot: np.ndarray) -> None:
        self._q = self._q + self.dt * self._check(qdot, "qdot")
        self.time += self.dt

    def __repr__(self) -> str:
        return f"KinematicSim(dt={self.dt})"


class PyBulletSim(Simulator):
    """PyBullet DIRECT-mode simulation of the robot's URDF with arm velocity control."""

    name = "pybullet"

    def __init__(
        self,
        robot: RobotModel,
        dt: float,
        q0: Optional[np.ndarray] = None,
        gravity: float = -9.81,
        force_scale: float = 1.0,
    ) -> None:
        super().__init__(robot, dt)
        import pybullet as p

        self._p = p
        self._client = p.connect(p.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not connect to PyBullet in DIRECT mode")
        try:
            p.setTimeStep(self.dt, physicsClientId=self._client)
            p.setGravity(0.0, 0.0, gravity, physicsClientId=self._client)
            self._body = p.loadURDF(robot.urdf_path, useFixedBase=True, physicsClientId=self._client)
            by_name: Dict[str, int] = {}
            movable: List[int] = []
            self._max_force: Dict[int, float] = {}
            for j in range(p.getNumJoints(self._body, physicsClientId=self._client)):
                info = p.getJointInfo(self._body, j, physicsClientId=self._client)
                by_name[info[1].decode()] = j
                if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
                    movable.append(j)
                    self._max_force[j] = float(info[10]) if info[10] > 0 else 100.0
            missing = [nm for nm in robot.joint_names if nm not in by_name]
            if missing:
                raise ValueError(f"joints {missing} not found by PyBullet in {robot.urdf_path}")
            self._arm = [by_name[nm] for nm in robot.joint_names]
            self._held = [j for j in movable if j not in self._arm]
            name_of = {v: k for k, v in by_name.items()}
            q_full = robot.full_configuration(robot.neutral())
            self._held_pos = []
            for j in self._held:
                nm = name_of[j]
                jid = robot.model.getJointId(nm) if robot.model.existJointName(nm) else None
                self._held_pos.append(float(q_full[robot.model.joints[jid].idx_q]) if jid is not None else 0.0)
            self._forces = [force_scale * self._max_force[j] for j in self._arm]
            self.link_index: Dict[str, int] = {
                p.getJointInfo(self._body, j, physicsClientId=self._client)[12].decode(): j
                for j in range(p.getNumJoints(self._body, physicsClientId=self._client))
            }
        except Exception:
            p.disconnect(self._client)
            raise
        self.reset(robot.neutral() if q0 is None else q0)

    @property
    def client(self) -> int:
        return self._client

    @property
    def body(self) -> int:
        return self._body

    @property
    def arm_joint_indices(self) -> List[int]:
        return list(self._arm)

    def reset(self, q0: np.ndarray) -> None:
        q0 = self._check(q0, "q0")
        p = self._p
        for j, v in zip(self._arm, q0):
            p.resetJointState(self._body, j, float(v), 0.0, physicsClientId=self._client)
        for j, v in zip(self._held, self._held_pos):
            p.resetJointState(self._body, j, v, 0.0, physicsClientId=self._client)
        self.time = 0.0

    def q(self) -> np.ndarray:
        states = self._p.getJointStates(self._body, self._arm, physicsClientId=self._client)
        return np.array([s[0] for s in states])

    def qdot(self) -> np.ndarray:
        states = self._p.getJointStates(self._body, self._arm, physicsClientId=self._client)
        return np.array([s[1] for s in states])

    def step(self, qdot: np.ndarray) -> None:
        qdot = self._check(qdot, "qdot")
        p = self._p
        p.setJointMotorControlArray(
            self._body,
            self._arm,
            p.VELOCITY_CONTROL,
            targetVelocities=qdot.tolist(),
            forces=self._forces,
            physicsClientId=self._client,
        )
        if self._held:
            p.setJointMotorControlArray(
                self._body,
                self._held,
                p.POSITION_CONTROL,
                targetPositions=self._held_pos,
                forces=[self._max_force[j] for j in self._held],
                physicsClientId=self._client,
            )
        p.stepSimulation(physicsClientId=self._client)
        self.time += self.dt

    def close(self) -> None:
        if self._client is not None and self._client >= 0:
            try:
                self._p.disconnect(self._client)
            except Exception:
                pass
            self._client = -1

    def __del__(self) -> None:  # best effort
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"PyBulletSim(dt={self.dt}, urdf='{self.robot.urdf_path}')"


SIMULATORS = {"pybullet": PyBulletSim, "kinematic": KinematicSim}

#: Bound on each simulator's joint-velocity tracking error ``|q̇_real − q̇|`` (rad/s) that the strict method
#: (ControllerSettings.strict.tracking_error) takes by default: 0 for the kinematic model (exact); for
#: PyBullet's velocity control the 99.9th percentile of the error measured on S2 and S3 with the Panda
#: (2.4e-3 rad/s), rounded up; the few larger errors are transients at a run's first steps
#: (docs/strict.md, "Actuators that lag"; `python benchmarks/tracking_error.py` measures it).
TRACKING_ERROR = {"kinematic": 0.0, "pybullet": 0.0025}


def make_simulator(name: str, robot: RobotModel, dt: float, q0: Optional[np.ndarray] = None) -> Simulator:
    """Simulator by name: 'pybullet' or 'kinematic'."""
    try:
        cls = SIMULATORS[name]
    except KeyError:
        raise ValueError(f"unknown simulator '{name}'; choose from {sorted(SIMULATORS)}") from None
    return cls(robot, dt, q0=q0)
