"""Task models: what the safety filter sees as the task vector x and its Jacobian J.

Every task maps an arm configuration q (n,) to a task vector x (m,) and a Jacobian
J = ∂x/∂q (m × n), so that ẋ = J q̇ and the filter's barriers act on blocks of x.

Task coordinates
----------------
``PositionTask(frame)``  (m = 3)
    x = p, the world-frame position of the frame origin (m). J = linear rows of the
    LOCAL_WORLD_ALIGNED frame Jacobian.

``PoseTask(frame, reference_rotation=R_ref)``  (m = 6)
    x = [p; φ] with p the world-frame position (m) and φ = log(R_refᵀ R) ∈ R³ the
    exponential coordinates (rotation vector, rad) of the frame orientation relative to
    a fixed reference rotation (default identity; choose it near the orientations the
    task visits so that ‖φ‖ stays well below π, where log is discontinuous).
    The position block comes first and is a real world position, so a half-space or
    sphere barrier on block ``offset=0`` is a real wall or obstacle.
    Rates follow paper IV-G restricted to the rotation: with R = R_ref exp(φ) and body
    angular velocity ω_b = Rᵀ ω,  φ̇ = dexp⁻¹_{−φ} ω_b = J_r⁻¹(φ) ω_b, so
    J = [J_v ; J_r⁻¹(φ) Rᵀ J_ω].
    :meth:`PoseTask.twist_to_rate` maps a (v, ω) twist to ẋ the same way.

``StackedTask([t1, t2, ...])``  (m = Σ m_i)
    The augmented task: x and J are the blocks of the tasks stacked in order;
    :meth:`StackedTask.offset` gives where each block starts (e.g. the position of
    ``panda_link4`` stacked after a 6-D pose task starts at offset 6).

Task error
----------
``task.error(x_d, x)`` is the coordinate velocity that moves x toward x_d along the
shortest path in unit time: x_d − x for position blocks, and for orientation blocks
J_r⁻¹(φ) log(Rᵀ R_d) (the geodesic error, in exponential coordinates, mapped into
coordinate rates). For small errors it equals x_d − x. The nominal task velocity of a
dynamical system is then u_nom = ẋ_d + K · error(x_d, x).

SO(3) maps (exp, log, J_r⁻¹) come from the C++ core, ``rangeguard.se3``.

Locked joints
-------------
:class:`JointSelection` removes the Jacobian columns of locked (failed, braked)
joints: the filter sees J[:, active] (m × n_active), and the resulting q̇ is expanded
back with zeros at the locked joints.
"""

from __future__ import annotations

from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
import pinocchio as pin

from ._core import se3
from .robot import RobotModel

__all__ = [
    "Task",
    "PositionTask",
    "PoseTask",
    "StackedTask",
    "JointSelection",
]


# ---------------------------------------------------------------------- SO(3)
# exp, log and J_r⁻¹ on SO(3) are the C++ core's (rangeguard.se3, docs/se3.md). Its
# bindings take float arrays of exactly shape (3,) or (3, 3).
def _vec3(v) -> np.ndarray:
    return np.asarray(v, dtype=float).reshape(3)


# ---------------------------------------------------------------------- tasks
class Task:
    """Base class: a map q → x (dim,) with Jacobian ∂x/∂q (dim × n)."""

    name: str = "task"
    dim: int = 0

    def evaluate(self, robot: RobotModel, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(x, J) at q."""
        raise NotImplementedError

    def value(self, robot: RobotModel, q: np.ndarray) -> np.ndarray:
        return self.evaluate(robot, q)[0]

    def jacobian(self, robot: RobotModel, q: np.ndarray) -> np.ndarray:
        return self.evaluate(robot, q)[1]

    def error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Coordinate error toward x_desired (dim,); x_d − x for Euclidean tasks."""
        return np.asarray(x_desired, dtype=float) - np.asarray(x, dtype=float)

    def blocks(self) -> Dict[str, Tuple[int, int]]:
        """Named blocks {name: (offset, size)} of x, e.g. {'position': (0, 3)}."""
        return {}


class PositionTask(Task):
    """World position of a frame origin (3-D). See module docstring."""

    def __init__(self, frame: str, name: Optional[str] = None) -> None:
        self.frame = frame
        self.name = name or frame
        self.dim = 3

    def evaluate(self, robot: RobotModel, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        x = robot.frame_position(q, self.frame)
        J = robot.frame_jacobian(q, self.frame, pin.LOCAL_WORLD_ALIGNED)[:3]
        return x, J

    def blocks(self) -> Dict[str, Tuple[int, int]]:
        return {"position": (0, 3)}

    def __repr__(self) -> str:
        return f"PositionTask(frame='{self.frame}', name='{self.name}')"


class PoseTask(Task):
    """6-D pose [world position; exponential coordinates of R_refᵀ R]. See module docstring."""

    def __init__(self, frame: str, reference_rotation: Optional[np.ndarray] = None, name: Optional[str] = None) -> None:
        self.frame = frame
        self.name = name or frame
        self.dim = 6
        R_ref = np.eye(3) if reference_rotation is None else np.asarray(reference_rotation, dtype=float)
        if R_ref.shape != (3, 3) or not np.allclose(R_ref.T @ R_ref, np.eye(3), atol=1e-8):
            raise ValueError("reference_rotation must be a 3x3 rotation matrix")
        self.reference_rotation = R_ref

    # coordinates <-> poses
    def coordinates(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """x = [p; log(R_refᵀ R)] of a world pose (position (3,), rotation 3 × 3)."""
        phi = se3.log_so3(self.reference_rotation.T @ np.asarray(rotation, dtype=float))
        return np.concatenate([np.asarray(position, dtype=float).reshape(3), phi])

    def rotation(self, x: np.ndarray) -> np.ndarray:
        """World rotation R = R_ref exp(φ) of task coordinates x."""
        return self.reference_rotation @ se3.exp_so3(_vec3(np.asarray(x)[3:6]))

    def twist_to_rate(self, x: np.ndarray, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """ẋ (6,) for origin velocity v and angular velocity ω, both in world axes (IV-G)."""
        R = self.rotation(x)
        phi = np.asarray(x)[3:6]
        return np.concatenate([np.asarray(v, dtype=float), se3.right_jacobian_inverse_so3(_vec3(phi)) @ (R.T @ omega)])

    def evaluate(self, robot: RobotModel, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        M = robot.frame_pose(q, self.frame)
        R = M.rotation
        x = self.coordinates(M.translation, R)
        J6 = robot.frame_jacobian(q, self.frame, pin.LOCAL_WORLD_ALIGNED)
        J = np.empty_like(J6)
        J[:3] = J6[:3]
        J[3:] = se3.right_jacobian_inverse_so3(_vec3(x[3:])) @ (R.T @ J6[3:])
        return x, J

    def error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        x_desired = np.asarray(x_desired, dtype=float)
        x = np.asarray(x, dtype=float)
        R = self.rotation(x)
        R_d = self.rotation(x_desired)
        e_body = se3.log_so3(R.T @ R_d)  # body-frame geodesic rotation error, rad
        return np.concatenate([x_desired[:3] - x[:3], se3.right_jacobian_inverse_so3(_vec3(x[3:])) @ e_body])

    def rotation_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Geodesic rotation error log(Rᵀ R_d) (3,), rad; its norm is the angle between them."""
        return se3.log_so3(self.rotation(x).T @ self.rotation(x_desired))

    def blocks(self) -> Dict[str, Tuple[int, int]]:
        return {"position": (0, 3), "orientation": (3, 3)}

    def __repr__(self) -> str:
        return f"PoseTask(frame='{self.frame}', name='{self.name}')"


class StackedTask(Task):
    """Augmented task: the tasks' x and J stacked in order (dim = Σ dims)."""

    def __init__(self, tasks: Sequence[Task], name: str = "stack") -> None:
        if not tasks:
            raise ValueError("StackedTask needs at least one task")
        names = [t.name for t in tasks]
        if len(set(names)) != len(names):
            raise ValueError(f"task names must be unique, got {names}")
        self.tasks: List[Task] = list(tasks)
        self.name = name
        self._offsets: Dict[str, int] = {}
        off = 0
        for t in self.tasks:
            self._offsets[t.name] = off
            off += t.dim
        self.dim = off

    def offset(self, task_name: str, block: Optional[str] = None) -> int:
        """Offset in x of a task (and optionally one of its named blocks, e.g. 'position')."""
        if task_name not in self._offsets:
            raise ValueError(f"no task '{task_name}' in stack; tasks: {list(self._offsets)}")
        off = self._offsets[task_name]
        if block is None:
            return off
        t = self.task(task_name)
        blocks = t.blocks()
        if block not in blocks:
            raise ValueError(f"task '{task_name}' has no block '{block}'; blocks: {list(blocks)}")
        return off + blocks[block][0]

    def task(self, task_name: str) -> Task:
        for t in self.tasks:
            if t.name == task_name:
                return t
        raise ValueError(f"no task '{task_name}' in stack")

    def slice(self, task_name: str) -> slice:
        off = self.offset(task_name)
        return slice(off, off + self.task(task_name).dim)

    def evaluate(self, robot: RobotModel, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        xs, Js = zip(*(t.evaluate(robot, q) for t in self.tasks))
        return np.concatenate(xs), np.vstack(Js)

    def error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        x_desired = np.asarray(x_desired, dtype=float)
        x = np.asarray(x, dtype=float)
        return np.concatenate([t.error(x_desired[self.slice(t.name)], x[self.slice(t.name)]) for t in self.tasks])

    def blocks(self) -> Dict[str, Tuple[int, int]]:
        out = {}
        for t in self.tasks:
            for b, (o, s) in t.blocks().items():
                out[f"{t.name}.{b}"] = (self._offsets[t.name] + o, s)
        return out

    def __repr__(self) -> str:
        return f"StackedTask({self.tasks!r})"


class JointSelection:
    """Which arm joints the filter may move; locked joints' Jacobian columns are removed.

    ``JointSelection(n, locked=[2, 4])`` locks the 3rd and 5th joints (0-based indices).
    """

    def __init__(self, n: int, locked: Iterable[int] = ()) -> None:
        locked = sorted(set(int(i) for i in locked))
        for i in locked:
            if not 0 <= i < n:
                raise ValueError(f"locked joint index {i} out of range 0..{n - 1}")
        self.n = int(n)
        self.locked = np.array(locked, dtype=int)
        self.active = np.array([i for i in range(n) if i not in locked], dtype=int)

    @classmethod
    def from_names(cls, robot: RobotModel, locked_names: Iterable[str]) -> "JointSelection":
        return cls(robot.nq, [robot.joint_index(nm) for nm in locked_names])

    @property
    def n_active(self) -> int:
        return int(self.active.size)

    def reduce(self, J: np.ndarray) -> np.ndarray:
        """J[:, active] (m × n_active)."""
        J = np.asarray(J)
        if J.shape[1] != self.n:
            raise ValueError(f"J has {J.shape[1]} columns, expected {self.n}")
        return J[:, self.active]

    def expand(self, qdot_active: np.ndarray) -> np.ndarray:
        """Full q̇ (n,) with zeros at the locked joints."""
        qdot = np.zeros(self.n)
        qdot[self.active] = qdot_active
        return qdot

    def __repr__(self) -> str:
        return f"JointSelection(n={self.n}, locked={self.locked.tolist()})"
