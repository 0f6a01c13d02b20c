"""Kinematics of any fixed-base URDF arm through Pinocchio.

A :class:`RobotModel` is loaded from a URDF file and a list of *controlled* joints
(the arm). Every other movable joint of the URDF (grippers, fingers, ...) is held at
a fixed value, so the configuration the user sees is the arm configuration
``q ∈ R^n`` (n = number of controlled joints, in the given order) while Pinocchio
works on its full vector. The mapping is generic: nothing here knows about a
particular robot.

Conventions
-----------
* Frame poses are world-frame ``pin.SE3`` placements (rotation ``R``, translation ``p``).
* :meth:`RobotModel.frame_jacobian` returns a ``6 × n`` Jacobian with rows
  ``[v; ω]`` (linear first, Pinocchio's order) and one column per controlled joint,
  in the reference frame asked for (default ``LOCAL_WORLD_ALIGNED``: the velocity of
  the frame origin and the angular velocity, both in world axes).
* Units: rad and m for revolute and prismatic joints, m/s and rad/s for velocities.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional, Sequence

import numpy as np
import pinocchio as pin

__all__ = ["RobotModel", "resolve_urdf_path", "ReferenceFrame"]

ReferenceFrame = pin.ReferenceFrame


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


@dataclass(frozen=True)
class _JointInfo:
    name: str
    idx_q: int
    idx_v: int
    lower: float
    upper: float
    velocity_limit: float


class RobotModel:
    """A fixed-base arm loaded from a URDF into Pinocchio.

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

    The model/data split follows Pinocchio: ``self.model`` is immutable, ``self.data``
    is the work memory updated by :meth:`update`.
    """

    def __init__(
        self,
        urdf_path: str,
        joints: Optional[Sequence[str]] = None,
        fixed_joint_positions: Optional[Dict[str, float]] = None,
    ) -> None:
        self.urdf_path = resolve_urdf_path(urdf_path)
        self.model = pin.buildModelFromUrdf(self.urdf_path)
        self.data = self.model.createData()
        m = self.model
        one_dof = [m.names[i] for i in range(1, m.njoints) if m.joints[i].nq == 1 and m.joints[i].nv == 1]
        if joints is None:
            joints = one_dof
        joints = list(joints)
        if len(set(joints)) != len(joints):
            raise ValueError(f"duplicate joint names in {joints}")
        infos: List[_JointInfo] = []
        for name in joints:
            if not m.existJointName(name):
                raise ValueError(f"joint '{name}' not in {self.urdf_path}; movable joints: {one_dof}")
            jid = m.getJointId(name)
            jm = m.joints[jid]
            if jm.nq != 1 or jm.nv != 1:
                raise ValueError(f"joint '{name}' has nq={jm.nq}, nv={jm.nv}; only 1-DoF joints can be controlled")
            infos.append(
                _JointInfo(
                    name=name,
                    idx_q=jm.idx_q,
                    idx_v=jm.idx_v,
                    lower=float(m.lowerPositionLimit[jm.idx_q]),
                    upper=float(m.upperPositionLimit[jm.idx_q]),
                    velocity_limit=float(m.velocityLimit[jm.idx_v]),
                )
            )
        self._joints = infos
        self.joint_names: List[str] = [j.name for j in infos]
        self._idx_q = np.array([j.idx_q for j in infos], dtype=int)
        self._idx_v = np.array([j.idx_v for j in infos], dtype=int)

        # Full configuration with the non-controlled joints held.
        q_full = pin.neutral(m).copy()
        finite = np.isfinite(m.lowerPositionLimit) & np.isfinite(m.upperPositionLimit)
        q_full[finite] = np.clip(q_full[finite], m.lowerPositionLimit[finite], m.upperPositionLimit[finite])
        self.fixed_joint_positions: Dict[str, float] = {}
        for name, value in (fixed_joint_positions or {}).items():
            if not m.existJointName(name):
                raise ValueError(f"fixed joint '{name}' not in {self.urdf_path}")
            if name in self.joint_names:
                raise ValueError(f"joint '{name}' is controlled and cannot also be fixed")
            jm = m.joints[m.getJointId(name)]
            if jm.nq != 1:
                raise ValueError(f"fixed joint '{name}' must be 1-DoF")
            q_full[jm.idx_q] = float(value)
            self.fixed_joint_positions[name] = float(value)
        self._q_full = q_full
        self._last_q: Optional[np.ndarray] = None

    # ------------------------------------------------------------------ sizes, limits
    @property
    def nq(self) -> int:
        """Number of controlled joints n."""
        return len(self._joints)

    @property
    def lower_limits(self) -> np.ndarray:
        """Lower position limits of the controlled joints (n,)."""
        return np.array([j.lower for j in self._joints])

    @property
    def upper_limits(self) -> np.ndarray:
        """Upper position limits of the controlled joints (n,)."""
        return np.array([j.upper for j in self._joints])

    @property
    def velocity_limits(self) -> np.ndarray:
        """URDF velocity limits of the controlled joints (n,), rad/s or m/s."""
        return np.array([j.velocity_limit for j in self._joints])

    def joint_index(self, name: str) -> int:
        """0-based position of a controlled joint in the arm vector q."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ValueError(f"'{name}' is not a controlled joint; controlled: {self.joint_names}") from None

    def has_frame(self, name: str) -> bool:
        return self.model.existFrame(name)

    def frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise ValueError(f"frame '{name}' not in {self.urdf_path}")
        return self.model.getFrameId(name)

    # ------------------------------------------------------------------ configuration
    def full_configuration(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (model.nq,) for arm configuration q (n,)."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape[0] != self.nq:
            raise ValueError(f"q has {q.shape[0]} entries, expected {self.nq} ({self.joint_names})")
        qf = self._q_full.copy()
        qf[self._idx_q] = q
        return qf

    def arm_configuration(self, q_full: np.ndarray) -> np.ndarray:
        """Arm configuration (n,) extracted from a full Pinocchio configuration."""
        return np.asarray(q_full, dtype=float)[self._idx_q].copy()

    def neutral(self) -> np.ndarray:
        """Neutral arm configuration (Pinocchio's neutral, clipped to the limits)."""
        return self._q_full[self._idx_q].copy()

    def update(self, q: np.ndarray) -> None:
        """Forward kinematics, frame placements and joint Jacobians at q (cached)."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if self._last_q is not None and self._last_q.shape == q.shape and np.array_equal(self._last_q, q):
            return
        qf = self.full_configuration(q)
        pin.computeJointJacobians(self.model, self.data, qf)  # also runs forward kinematics
        pin.updateFramePlacements(self.model, self.data)
        self._last_q = q.copy()

    # ------------------------------------------------------------------ kinematics
    def frame_pose(self, q: np.ndarray, frame: str) -> pin.SE3:
        """World placement of a frame at q (a copy)."""
        self.update(q)
        return pin.SE3(self.data.oMf[self.frame_id(frame)])

    def frame_position(self, q: np.ndarray, frame: str) -> np.ndarray:
        """World position (3,) of a frame's origin, m."""
        return self.frame_pose(q, frame).translation.copy()

    def frame_jacobian(
        self, q: np.ndarray, frame: str, reference: "pin.ReferenceFrame" = pin.LOCAL_WORLD_ALIGNED
    ) -> np.ndarray:
        """Frame Jacobian (6 × n), rows [v; ω], columns = controlled joints.

        ``reference``: ``pin.LOCAL_WORLD_ALIGNED`` (default: origin velocity and angular
        velocity in world axes), ``pin.LOCAL`` (body twist) or ``pin.WORLD`` (spatial twist).
        """
        self.update(q)
        Jf = pin.getFrameJacobian(self.model, self.data, self.frame_id(frame), reference)
        return np.array(Jf[:, self._idx_v])

    def __repr__(self) -> str:
        return f"RobotModel(urdf='{os.path.basename(self.urdf_path)}', joints={self.joint_names})"
