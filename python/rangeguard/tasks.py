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

Implementation
--------------
``rangeguard.robot`` exports these classes (the one place to import them from; this module holds their
code). Every task here is a thin wrapper over the C++ task of the robot layer
(``rangeguard._core.robot.PositionTask`` / ``PoseTask`` / ``StackedTask`` / ``JointSelection``,
include/rangeguard/robot/tasks.hpp), which is the one implementation of x, J and the errors.
A Python task is made without a robot, as before; the first ``evaluate(robot, q)`` builds the
C++ task on that robot (``task.cpp_task(robot)``) and later calls reuse it. Errors of a pose
task that was never evaluated use the same C++ maps (``PoseCoordinates``).

Locked joints
-------------
:class:`JointSelection` removes the Jacobian columns of locked (failed, braked)
joints: the filter sees J[:, active] (m × n_active), and the resulting q̇ is expanded
back with zeros at the locked joints.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from ._core import robot as _cpp

if TYPE_CHECKING:  # rangeguard.robot re-exports these classes: no import of it at run time
    from .robot import RobotModel

__all__ = [
    "Task",
    "PositionTask",
    "PoseTask",
    "StackedTask",
    "JointSelection",
]


def _vec(v, n: int, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(-1)
    if v.shape[0] != n:
        raise ValueError(f"{what} has {v.shape[0]} entries, expected {n}")
    return v


# ---------------------------------------------------------------------- tasks
class Task:
    """Base class: a map q → x (dim,) with Jacobian ∂x/∂q (dim × n), evaluated in C++."""

    name: str = "task"
    dim: int = 0

    def __init__(self) -> None:
        self._robot: Optional[RobotModel] = None
        self._cpp = None

    def _make_cpp(self, robot: RobotModel):
        raise NotImplementedError

    def cpp_task(self, robot: RobotModel):
        """The C++ task (``rangeguard._core.robot.Task``) of this task on ``robot`` (built once)."""
        if self._robot is not robot:
            self._cpp = self._make_cpp(robot)
            self._robot = robot
        return self._cpp

    def evaluate(self, robot: RobotModel, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(x (dim,), J (dim × n)) at q."""
        task = self.cpp_task(robot)
        robot.update(q)
        return task.evaluate(robot.cpp, robot.cpp_data)

    def value(self, robot: RobotModel, q: np.ndarray) -> np.ndarray:
        return self.evaluate(robot, q)[0]

    def jacobian(self, robot: RobotModel, q: np.ndarray) -> np.ndarray:
        return self.evaluate(robot, q)[1]

    def error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Coordinate error toward x_desired (dim,); x_d − x for Euclidean tasks."""
        x_desired, x = _vec(x_desired, self.dim, "x_desired"), _vec(x, self.dim, "x")
        if self._cpp is not None:
            return self._cpp.error(x_desired, x)
        return self._unbound_error(x_desired, x)

    def _unbound_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        return x_desired - x

    def blocks(self) -> Dict[str, Tuple[int, int]]:
        """Named blocks {name: (offset, size)} of x, e.g. {'position': (0, 3)}."""
        return {}


class PositionTask(Task):
    """World position of a frame origin (3-D, m). See module docstring."""

    def __init__(self, frame: str, name: Optional[str] = None) -> None:
        super().__init__()
        self.frame = frame
        self.name = name or frame
        self.dim = 3

    def _make_cpp(self, robot: RobotModel):
        return _cpp.PositionTask(robot.cpp, self.frame, self.name)

    def blocks(self) -> Dict[str, Tuple[int, int]]:
        return {"position": (0, 3)}

    def __repr__(self) -> str:
        return f"PositionTask(frame='{self.frame}', name='{self.name}')"


class PoseTask(Task):
    """6-D pose [world position (m); exponential coordinates of R_refᵀ R (rad)]. See module docstring.

    ``reference_rotation`` (3 × 3, default identity) must be a rotation (RᵀR = I to 1e-8,
    det R = +1); ValueError otherwise.
    """

    def __init__(self, frame: str, reference_rotation: Optional[np.ndarray] = None, name: Optional[str] = None) -> None:
        super().__init__()
        self.frame = frame
        self.name = name or frame
        self.dim = 6
        R_ref = np.eye(3) if reference_rotation is None else np.asarray(reference_rotation, dtype=float)
        if R_ref.shape != (3, 3):
            raise ValueError(f"reference_rotation must be a 3x3 rotation matrix, got shape {R_ref.shape}")
        self._coords = _cpp.PoseCoordinates(R_ref, f"PoseTask '{self.name}'")
        self.reference_rotation = self._coords.reference_rotation

    def _make_cpp(self, robot: RobotModel):
        return _cpp.PoseTask(robot.cpp, self.frame, self.reference_rotation, self.name)

    # coordinates <-> poses
    def coordinates(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """x = [p; log(R_refᵀ R)] (6,) of a world pose (position (3,), rotation 3 × 3)."""
        return self._coords.coordinates(_vec(position, 3, "position"), np.asarray(rotation, dtype=float))

    def rotation(self, x: np.ndarray) -> np.ndarray:
        """World rotation R = R_ref exp(φ) (3 × 3) of task coordinates x (6,)."""
        return self._coords.rotation(_vec(x, 6, "x"))

    def twist_to_rate(self, x: np.ndarray, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """ẋ (6,) for origin velocity v (m/s) and angular velocity ω (rad/s), both in world axes (IV-G)."""
        return self._coords.twist_to_rate(_vec(x, 6, "x"), _vec(v, 3, "v"), _vec(omega, 3, "omega"))

    def _unbound_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self._coords.error(x_desired, x)

    def rotation_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Geodesic rotation error log(Rᵀ R_d) (3,), rad; its norm is the angle between them."""
        return self._coords.rotation_error(_vec(x_desired, 6, "x_desired"), _vec(x, 6, "x"))

    def blocks(self) -> Dict[str, Tuple[int, int]]:
        return {"position": (0, 3), "orientation": (3, 3)}

    def __repr__(self) -> str:
        return f"PoseTask(frame='{self.frame}', name='{self.name}')"


class StackedTask(Task):
    """Augmented task: the tasks' x and J stacked in order (dim = Σ dims)."""

    def __init__(self, tasks: Sequence[Task], name: str = "stack") -> None:
        super().__init__()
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

    def _make_cpp(self, robot: RobotModel):
        return _cpp.StackedTask([t.cpp_task(robot) for t in self.tasks], self.name)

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
        raise ValueError(f"no task '{task_name}' in stack; tasks: {list(self._offsets)}")

    def slice(self, task_name: str) -> slice:
        off = self.offset(task_name)
        return slice(off, off + self.task(task_name).dim)

    def _unbound_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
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

    ``JointSelection(n, locked=[2, 4])`` locks the 3rd and 5th joints (0-based indices;
    duplicates are merged; ValueError for an index outside 0..n−1). A wrapper of the C++
    ``JointSelection`` (``cpp``).
    """

    def __init__(self, n: int, locked: Iterable[int] = ()) -> None:
        self.cpp = _cpp.JointSelection(int(n), [int(i) for i in locked])
        self.n = self.cpp.n
        self.locked = np.array(self.cpp.locked, dtype=int)
        self.active = np.array(self.cpp.active, dtype=int)

    @classmethod
    def from_names(cls, robot: RobotModel, locked_names: Iterable[str]) -> "JointSelection":
        return cls(robot.nq, [robot.joint_index(nm) for nm in locked_names])

    @property
    def n_active(self) -> int:
        return self.cpp.n_active

    def reduce(self, J: np.ndarray) -> np.ndarray:
        """J[:, active] (m × n_active) of J (m × n)."""
        return self.cpp.reduce(np.asarray(J, dtype=float))

    def select(self, v: np.ndarray) -> np.ndarray:
        """v[active] (n_active,) of v (n,), e.g. q or the joint limits."""
        return self.cpp.select(np.asarray(v, dtype=float).reshape(-1))

    def expand(self, qdot_active: np.ndarray) -> np.ndarray:
        """Full q̇ (n,) with zeros at the locked joints."""
        return self.cpp.expand(np.asarray(qdot_active, dtype=float).reshape(-1))

    def __repr__(self) -> str:
        return f"JointSelection(n={self.n}, locked={self.locked.tolist()})"
