"""Kinematics of any fixed-base URDF arm: a thin wrapper over the C++ robot layer.

A :class:`RobotModel` is loaded from a URDF file and a list of *controlled* joints
(the arm). Every other movable joint of the URDF (grippers, fingers, ...) is held at
a fixed value, so the configuration the user sees is the arm configuration
``q ∈ R^n`` (n = number of controlled joints, in the given order) while Pinocchio
works on its full vector. The mapping is generic: nothing here knows about a
particular robot.

The kinematics are the C++ ``rangeguard::robot::RobotModel`` (bound as
``rangeguard._core.robot.RobotModel``, on Pinocchio's compiled library): this class holds one
(``cpp``) and its work memory (``cpp_data``) and adds the Python conveniences (URDF paths
``"pybullet_data:..."``, methods that take q, pinocchio.SE3 poses). The C++ objects are what
``rangeguard.tasks`` evaluates, so there is one implementation of every kinematic quantity.

Conventions
-----------
* Frame poses are world-frame placements (rotation ``R``, translation ``p``).
* :meth:`RobotModel.frame_jacobian` returns a ``6 × n`` Jacobian with rows
  ``[v; ω]`` (linear first, Pinocchio's order) and one column per controlled joint,
  in the reference frame asked for (default ``LocalWorldAligned``: the velocity of
  the frame origin and the angular velocity, both in world axes). Pinocchio's
  ``pinocchio.LOCAL_WORLD_ALIGNED`` / ``LOCAL`` / ``WORLD`` are accepted too.
* Units: rad and m for revolute and prismatic joints, m/s and rad/s for velocities.
* Limits: :attr:`RobotModel.lower_limits`, :attr:`~RobotModel.upper_limits` and
  :attr:`~RobotModel.velocity_limits` are the URDF's, for the controlled joints.
"""

from __future__ import annotations

import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ._core import Status
from ._core import robot as _cpp

__all__ = [
    "RobotModel",
    "resolve_urdf_path",
    "ReferenceFrame",
    "LinkPoint",
    "LinkPoints",
    "link_points",
    "make_joint_position_limits",
    "SafeVelocityController",
    "ControllerSettings",
    "StrictSettings",
    "SampledDataSettings",
    "ControllerOutput",
    "VelocityLimitSource",
    "velocity_limit_source",
    "DEFAULT_SINGULARITY_DAMPING",
    "DEFAULT_SINGULARITY_DAMPING_REGION",
]

ReferenceFrame = _cpp.ReferenceFrame
LinkPoint = _cpp.LinkPoint
LinkPoints = _cpp.LinkPoints
_LWA = _cpp.ReferenceFrame.LocalWorldAligned
#: The C++ controller (rangeguard/robot/controller.hpp): robot, task, filter and nominal law in one
#: step. ``ControllerSettings().velocity_limits`` is ``VelocityLimitSource.Urdf`` (the URDF's joint
#: velocity limits) by default; ``VelocityLimitSource.Unlimited`` is the explicit choice without
#: limits and issues a UserWarning when the controller is built. Give it ``robot.cpp``.
SafeVelocityController = _cpp.SafeVelocityController
ControllerSettings = _cpp.ControllerSettings
#: ControllerSettings.strict (docs/strict.md) and ControllerSettings.sampled_data (docs/sampled_data.md)
StrictSettings = _cpp.StrictSettings
SampledDataSettings = _cpp.SampledDataSettings
ControllerOutput = _cpp.ControllerOutput
VelocityLimitSource = _cpp.VelocityLimitSource
velocity_limit_source = _cpp.velocity_limit_source
#: ``ControllerSettings().filter.singularity.damping``: damped execution with λ = 0.05 by default
#: (docs/singularity.md); ``damping = 0`` turns it off (the paper's undamped QP).
DEFAULT_SINGULARITY_DAMPING = _cpp.DEFAULT_SINGULARITY_DAMPING
#: ``ControllerSettings().filter.singularity.damping_region``: the damping acts where σ < ε = 0.05
#: (J's units) by default; steps with σ_r ≥ ε are the undamped QP bit for bit.
DEFAULT_SINGULARITY_DAMPING_REGION = _cpp.DEFAULT_SINGULARITY_DAMPING_REGION


def resolve_urdf_path(path: str) -> str:
    """Resolve a URDF path.

    ``"pybullet_data:<relative path>"`` is looked up in ``pybullet_data.getDataPath()``
    (e.g. ``"pybullet_data:franka_panda/panda.urdf"``); anything else is returned as an
    absolute path. Raises ``FileNotFoundError`` if the file does not exist.
    """
    if path.startswith("pybullet_data:"):
        import pybullet_data

        path = os.path.join(pybullet_data.getDataPath(), path[len("pybullet_data:") :])
    path = os.path.abspath(os.path.expanduser(path))
    if not os.path.isfile(path):
        raise FileNotFoundError(f"URDF not found: {path}")
    return path


def _reference(reference) -> "ReferenceFrame":
    """The C++ ReferenceFrame of a C++ or Pinocchio (same numbering) reference frame."""
    if isinstance(reference, _cpp.ReferenceFrame):
        return reference
    try:
        return _cpp.ReferenceFrame(int(reference))
    except (TypeError, ValueError):
        raise ValueError(
            f"reference {reference!r} is not a reference frame; allowed: rangeguard.robot.ReferenceFrame."
            "World/Local/LocalWorldAligned or pinocchio.WORLD/LOCAL/LOCAL_WORLD_ALIGNED"
        ) from None


class RobotModel:
    """A fixed-base arm loaded from a URDF (the C++ robot layer on Pinocchio).

    Parameters
    ----------
    urdf_path:
        Path of the URDF file (``"pybullet_data:..."`` allowed, see :func:`resolve_urdf_path`).
    joints:
        Names of the controlled joints, in the order of the arm vector ``q``. Each must
        be a 1-DoF joint (revolute or prismatic). Default: every 1-DoF joint in
        Pinocchio's (depth-first) order.
    fixed_joint_positions:
        Values (rad or m) for non-controlled movable joints; any not listed are held at
        Pinocchio's neutral configuration clipped into the joint limits.
    locked_joints:
        Controlled joints the filter may not move (``cpp.joint_selection``); they stay in q and
        in every Jacobian of this class. Default: none.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` naming the argument and
    what is allowed for everything else (unknown or repeated joints, a joint with more than one
    degree of freedom, a fixed joint that is also controlled, ...).

    ``cpp`` is the immutable C++ model, ``cpp_data`` the work memory updated by :meth:`update`.
    ``model`` / ``data`` are a Python Pinocchio model of the same URDF, built on first use, for
    tools that need Pinocchio's Python API (visualizers); the kinematics here do not use them.
    """

    def __init__(
        self,
        urdf_path: str,
        joints: Optional[Sequence[str]] = None,
        fixed_joint_positions: Optional[Dict[str, float]] = None,
        locked_joints: Optional[Sequence[str]] = None,
    ) -> None:
        self.urdf_path = resolve_urdf_path(urdf_path)
        settings = _cpp.RobotModelSettings(
            joints=None if joints is None else [str(j) for j in joints],
            fixed_joint_positions=None
            if fixed_joint_positions is None
            else {str(k): float(v) for k, v in dict(fixed_joint_positions).items()},
            locked_joints=None if locked_joints is None else [str(j) for j in locked_joints],
        )
        self.cpp = _cpp.RobotModel.from_urdf_file(self.urdf_path, settings)
        self.cpp_data = self.cpp.make_data()
        self.joint_names: List[str] = list(self.cpp.joint_names)
        self.fixed_joint_positions: Dict[str, float] = dict(self.cpp.fixed_joint_positions)
        self._pin_model = None
        self._pin_data = None
        self._last_q = None  # kept for callers that reset it; the C++ update is always run

    # ------------------------------------------------------------------ sizes, limits
    @property
    def nq(self) -> int:
        """Number of controlled joints n."""
        return self.cpp.nq

    @property
    def lower_limits(self) -> np.ndarray:
        """URDF lower position limits of the controlled joints (n,), rad or m."""
        return self.cpp.lower_limits

    @property
    def upper_limits(self) -> np.ndarray:
        """URDF upper position limits of the controlled joints (n,), rad or m."""
        return self.cpp.upper_limits

    @property
    def velocity_limits(self) -> np.ndarray:
        """URDF velocity limits of the controlled joints (n,), rad/s or m/s."""
        return self.cpp.velocity_limits

    @property
    def locked_joints(self) -> List[str]:
        """Names of the locked controlled joints (the ``locked_joints`` argument)."""
        return list(self.cpp.locked_joint_names)

    def joint_index(self, name: str) -> int:
        """0-based position of a controlled joint in the arm vector q (ValueError listing them)."""
        return self.cpp.joint_index(name)

    def has_frame(self, name: str) -> bool:
        return self.cpp.has_frame(name)

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of a frame (ValueError listing the frames)."""
        return self.cpp.frame_id(name)

    @property
    def frame_names(self) -> List[str]:
        return list(self.cpp.frame_names)

    # ------------------------------------------------------------------ Python Pinocchio (optional)
    @property
    def model(self):
        """A Python ``pinocchio.Model`` of the same URDF (built on first use; not used by this class)."""
        if self._pin_model is None:
            import pinocchio as pin

            self._pin_model = pin.buildModelFromUrdf(self.urdf_path)
        return self._pin_model

    @property
    def data(self):
        """A ``pinocchio.Data`` of :attr:`model` (work memory of the Python Pinocchio model)."""
        if self._pin_data is None:
            self._pin_data = self.model.createData()
        return self._pin_data

    # ------------------------------------------------------------------ configuration
    def full_configuration(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (full_nq,) for arm configuration q (n,)."""
        return self.cpp.full_configuration(self._q(q))

    def arm_configuration(self, q_full: np.ndarray) -> np.ndarray:
        """Arm configuration (n,) extracted from a full Pinocchio configuration."""
        return self.cpp.arm_configuration(np.asarray(q_full, dtype=float).reshape(-1))

    def neutral(self) -> np.ndarray:
        """Neutral arm configuration (Pinocchio's neutral, clipped to the limits)."""
        return self.cpp.neutral()

    def _q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape[0] != self.nq:
            raise ValueError(f"q has {q.shape[0]} entries, expected {self.nq} ({self.joint_names})")
        return q

    def update(self, q: np.ndarray) -> None:
        """Forward kinematics, frame placements and joint Jacobians at q (n,) into ``cpp_data``."""
        q = self._q(q)
        status = self.cpp.update(self.cpp_data, q)
        if status != Status.Solved:
            raise ValueError(f"RobotModel.update: q must be finite (n = {self.nq}); got {q.tolist()}")

    # ------------------------------------------------------------------ kinematics
    def frame_placement(self, q: np.ndarray, frame: str) -> Tuple[np.ndarray, np.ndarray]:
        """(rotation (3, 3), translation (3,) m): world placement of a frame at q."""
        self.update(q)
        return self.cpp.frame_pose(self.cpp_data, self.frame_id(frame))

    def frame_pose(self, q: np.ndarray, frame: str):
        """World placement of a frame at q as a ``pinocchio.SE3`` (a copy)."""
        import pinocchio as pin

        R, p = self.frame_placement(q, frame)
        return pin.SE3(R, p)

    def frame_position(self, q: np.ndarray, frame: str) -> np.ndarray:
        """World position (3,) of a frame's origin, m."""
        return self.frame_placement(q, frame)[1]

    def frame_jacobian(self, q: np.ndarray, frame: str, reference=_LWA) -> np.ndarray:
        """Frame Jacobian (6 × n), rows [v; ω], columns = controlled joints.

        ``reference``: ``ReferenceFrame.LocalWorldAligned`` (default: origin velocity and angular
        velocity in world axes), ``ReferenceFrame.Local`` (body twist) or ``ReferenceFrame.World``
        (spatial twist); Pinocchio's ``pinocchio.LOCAL_WORLD_ALIGNED`` etc. are accepted.
        """
        self.update(q)
        return self.cpp.frame_jacobian(self.cpp_data, self.frame_id(frame), _reference(reference))

    def point_jacobian(self, q: np.ndarray, frame: str, offset=(0.0, 0.0, 0.0)) -> Tuple[np.ndarray, np.ndarray]:
        """(position (3,) m, J (3 × n)) of a point at ``offset`` (m, frame axes) in a frame, at q."""
        self.update(q)
        return self.cpp.point_jacobian(self.cpp_data, self.frame_id(frame), np.asarray(offset, dtype=float).reshape(3))

    def __repr__(self) -> str:
        return f"RobotModel(urdf='{os.path.basename(self.urdf_path)}', joints={self.joint_names})"


def _cpp_robot(robot):
    return robot.cpp if isinstance(robot, RobotModel) else robot


def link_points(robot, points: Sequence) -> "LinkPoints":
    """:class:`LinkPoints` (collision-sphere centres) on a robot: ``points`` are :class:`LinkPoint`
    or ``(frame, offset)`` / ``(frame, offset, name)`` tuples (offset (3,) in frame axes, m).
    Evaluate with ``lp.evaluate(robot.cpp, robot.cpp_data)`` after ``robot.update(q)``."""
    pts = []
    for p in points:
        if isinstance(p, LinkPoint):
            pts.append(p)
        else:
            frame, offset, *name = p
            pts.append(LinkPoint(frame, np.asarray(offset, dtype=float).reshape(3), *name))
    return LinkPoints(_cpp_robot(robot), pts)


def make_joint_position_limits(robot, margin: float, kappa: float, name: str = "joint_position_limits"):
    """``JointPositionLimits`` of the robot's active joints from its URDF, with a margin (rad or m)
    and κ (1/s)."""
    return _cpp.make_joint_position_limits(_cpp_robot(robot), float(margin), float(kappa), name)

