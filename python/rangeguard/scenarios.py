"""Scenario files: robots, tasks, desired trajectories, barriers, gains and Δt as data.

A scenario is a JSON file (see ``scenarios/*.json`` and docs/panda_experiments.md)::

    {
      "name": "S2", "description": "...",
      "robot": {"urdf": "pybullet_data:franka_panda/panda.urdf",
                "joints": ["panda_joint1", ...],              # controlled arm joints, in order
                "fixed_joint_positions": {"panda_finger_joint1": 0.02, ...}},
      "locked_joints": ["panda_joint3", "panda_joint5"],     # Jacobian columns removed
      "tasks": [{"type": "pose", "frame": "panda_grasptarget", "name": "ee"},
                {"type": "position", "frame": "panda_link4", "name": "link4"}],
      "dt": 0.005, "duration": 10.0,                         # s
      "weight": null,                                        # task weight W (null = I)
      "joint_velocity_limit": null,                          # rad/s per active joint, or null
      "gains":      {"ee": {"position": 2.0, "orientation": 2.0}},   # K, 1/s
      "saturation": {"ee": {"position": 0.2, "orientation": 0.6}},   # max ‖K e‖ per block
      "barriers": [ ... ],                                   # shared by all trajectories
      "trajectories": [
        {"name": "T1", "q0": [...],                          # initial arm configuration, rad
         "targets": {"ee": {"position": {"type": "ellipse", ...},
                            "orientation": {"type": "initial"}}},
         "barriers": [ ... ]}                                # this trajectory's own barriers
      ]
    }

Barrier entries: ``{"type": "halfspace", "task": "ee", "block": "position",
"normal": [nx, ny, nz], "d": d, "kappa": κ, "name": "wall"}`` (h = nᵀp − d, n normalized)
or ``{"type": "sphere", "task": ..., "center": [...], "radius": ρ, "kappa": κ}``.

Position targets (``t`` in s, θ = 2π t / period + phase):

* ``{"type": "constant", "point": c}``                      p_d = c
* ``{"type": "ellipse", "center": c, "u": a, "v": b, "period": T, "phase": φ}``
  p_d = c + a cos θ + b sin θ   (a line back and forth when b = 0)
* ``{"type": "figure8", "center": c, "u": a, "v": b, "period": T, "phase": φ}``
  p_d = c + a sin θ + b sin θ cos θ  (lemniscate of Gerono)

Orientation targets: ``{"type": "initial"}`` (hold the orientation at q0) or
``{"type": "constant", "rotvec": φ}`` (world rotation exp(φ)).

The nominal task velocity per task block is u_nom = ẋ_d + sat(K e), with e the task
error (``Task.error``) and sat scaling the vector down to the block's saturation norm.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

__all__ = [
    "Scenario",
    "TrajectorySpec",
    "BarrierSpec",
    "load_scenario",
    "list_scenarios",
    "scenario_search_path",
    "position_target",
]


# ---------------------------------------------------------------------- data classes
@dataclass
class BarrierSpec:
    type: str
    task: str
    block: str = "position"
    normal: Optional[List[float]] = None
    d: float = 0.0
    center: Optional[List[float]] = None
    radius: float = 0.0
    kappa: float = 1.0
    name: str = ""

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "BarrierSpec":
        _require(d, ("type", "task", "kappa"), "barrier")
        if d["type"] not in ("halfspace", "sphere"):
            raise ValueError(f"barrier type must be 'halfspace' or 'sphere', got {d['type']!r}")
        if d["type"] == "halfspace":
            _require(d, ("normal", "d"), "halfspace barrier")
        else:
            _require(d, ("center", "radius"), "sphere barrier")
        known = {f for f in cls.__dataclass_fields__}
        extra = set(d) - known
        if extra:
            raise ValueError(f"unknown barrier fields {sorted(extra)}; allowed {sorted(known)}")
        return cls(**d)


@dataclass
class TrajectorySpec:
    name: str
    q0: List[float]
    targets: Dict[str, Dict[str, Any]]
    barriers: List[BarrierSpec] = field(default_factory=list)
    description: str = ""


@dataclass
class Scenario:
    name: str
    description: str
    robot: Dict[str, Any]
    tasks: List[Dict[str, Any]]
    dt: float
    duration: float
    gains: Dict[str, Dict[str, float]]
    saturation: Dict[str, Dict[str, float]]
    trajectories: List[TrajectorySpec]
    locked_joints: List[str] = field(default_factory=list)
    barriers: List[BarrierSpec] = field(default_factory=list)
    weight: Optional[List[float]] = None
    joint_velocity_limit: Optional[List[float]] = None
    path: Optional[str] = None
    raw: Dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))

    def barriers_for(self, trajectory: TrajectorySpec) -> List[BarrierSpec]:
        return list(self.barriers) + list(trajectory.barriers)

    def trajectory(self, name_or_index) -> TrajectorySpec:
        if isinstance(name_or_index, int):
            return self.trajectories[name_or_index]
        for t in self.trajectories:
            if t.name == name_or_index:
                return t
        raise ValueError(f"scenario {self.name} has no trajectory {name_or_index!r}")

    @classmethod
    def from_dict(cls, d: Dict[str, Any], path: Optional[str] = None) -> "Scenario":
        _require(d, ("name", "robot", "tasks", "dt", "duration", "gains", "trajectories"), "scenario")
        dt, duration = float(d["dt"]), float(d["duration"])
        if not dt > 0 or not duration > 0:
            raise ValueError(f"scenario {d['name']}: dt and duration must be > 0")
        task_names = [t.get("name", t.get("frame")) for t in d["tasks"]]
        trajs = []
        for i, t in enumerate(d["trajectories"]):
            _require(t, ("q0", "targets"), f"trajectory {i}")
            missing = [n for n in task_names if n not in t["targets"]]
            if missing:
                raise ValueError(f"scenario {d['name']} trajectory {t.get('name', i)}: no target for tasks {missing}")
            trajs.append(
                TrajectorySpec(
                    name=t.get("name", f"T{i + 1}"),
                    q0=[float(v) for v in t["q0"]],
                    targets=t["targets"],
                    barriers=[BarrierSpec.from_dict(b) for b in t.get("barriers", [])],
                    description=t.get("description", ""),
                )
            )
        sc = cls(
            name=d["name"],
            description=d.get("description", ""),
            robot=d["robot"],
            tasks=d["tasks"],
            dt=dt,
            duration=duration,
            gains=d["gains"],
            saturation=d.get("saturation", {}),
            trajectories=trajs,
            locked_joints=list(d.get("locked_joints", [])),
            barriers=[BarrierSpec.from_dict(b) for b in d.get("barriers", [])],
            weight=d.get("weight"),
            joint_velocity_limit=d.get("joint_velocity_limit"),
            path=path,
            raw=d,
        )
        for tr in sc.trajectories:
            for b in sc.barriers_for(tr):
                if b.task not in task_names:
                    raise ValueError(f"scenario {sc.name}: barrier {b.name!r} on unknown task {b.task!r}")
                if b.kappa * dt > 1.0 + 1e-12:
                    raise ValueError(f"scenario {sc.name}: barrier {b.name!r} has κ = {b.kappa} > 1/Δt = {1 / dt:g}")
        return sc


def _require(d: Dict[str, Any], keys, what: str) -> None:
    missing = [k for k in keys if k not in d]
    if missing:
        raise ValueError(f"{what}: missing fields {missing}")


# ---------------------------------------------------------------------- files
def scenario_search_path() -> List[Path]:
    """Folders searched for scenario files, in order.

    $RANGEGUARD_SCENARIOS (os.pathsep-separated), ./scenarios, the package's own
    ``rangeguard/scenarios`` data folder, and the source tree's ``scenarios/``.
    """
    out: List[Path] = []
    env = os.environ.get("RANGEGUARD_SCENARIOS")
    if env:
        out += [Path(p) for p in env.split(os.pathsep) if p]
    out.append(Path.cwd() / "scenarios")
    here = Path(__file__).resolve().parent
    out.append(here / "scenarios")
    out.append(here.parent.parent / "scenarios")
    seen, uniq = set(), []
    for p in out:
        key = str(p.resolve()) if p.exists() else str(p)
        if key not in seen:
            seen.add(key)
            uniq.append(p)
    return uniq


def list_scenarios() -> Dict[str, Path]:
    """{name: path} of the scenario files found on the search path (first wins)."""
    found: Dict[str, Path] = {}
    for folder in scenario_search_path():
        if folder.is_dir():
            for f in sorted(folder.glob("*.json")):
                found.setdefault(f.stem, f)
    return found


def load_scenario(name_or_path: str) -> Scenario:
    """Load a scenario by file path or by name (e.g. 'S2', found on :func:`scenario_search_path`)."""
    p = Path(name_or_path)
    if not (p.suffix == ".json" and p.is_file()):
        found = list_scenarios()
        if name_or_path not in found:
            raise ValueError(
                f"scenario {name_or_path!r} not found; known: {sorted(found)}; searched {[str(s) for s in scenario_search_path()]}"
            )
        p = found[name_or_path]
    with open(p) as fh:
        d = json.load(fh)
    return Scenario.from_dict(d, path=str(p))


# ---------------------------------------------------------------------- trajectories
def position_target(spec: Dict[str, Any], t: float) -> Tuple[np.ndarray, np.ndarray]:
    """Desired position p_d(t) (3,) and velocity ṗ_d(t) (3,) of a position target spec."""
    kind = spec.get("type")
    if kind == "constant":
        return np.asarray(spec["point"], dtype=float).copy(), np.zeros(3)
    if kind in ("ellipse", "figure8"):
        c = np.asarray(spec["center"], dtype=float)
        a = np.asarray(spec["u"], dtype=float)
        b = np.asarray(spec.get("v", [0.0, 0.0, 0.0]), dtype=float)
        T = float(spec["period"])
        w = 2.0 * math.pi / T
        th = w * t + float(spec.get("phase", 0.0))
        if kind == "ellipse":
            return c + a * math.cos(th) + b * math.sin(th), w * (-a * math.sin(th) + b * math.cos(th))
        return c + a * math.sin(th) + b * math.sin(th) * math.cos(th), w * (a * math.cos(th) + b * math.cos(2 * th))
    raise ValueError(f"unknown position target type {kind!r}; use constant, ellipse or figure8")
