"""Generate the Panda scenario files scenarios/S1.json, S2.json, S3.json.

    python -m rangeguard.experiments.make_scenarios --out scenarios/

writes the three files from the design rules of docs/panda_experiments.md ("Scenarios");
tests/python/test_make_scenarios.py checks that the output equals the committed files.

Rules
-----
* Four trajectories T1–T4, each with its own initial configuration q0 (joints 3 and 5 away
  from zero). The end-effector position target is a shape (ellipse or figure eight, period
  6 s) whose centre lies ``APPROACH_DISTANCE`` = 0.15 m from the initial end-effector position
  p0 in a fixed direction per trajectory; the orientation target is the orientation at q0.
* S1: joints 3 and 5 locked, 6-D end-effector pose task, no barrier.
* S2: as S1 plus a half-space wall on the end-effector position with normal n = −direction
  (from the target centre back to p0) and h(p0) = nᵀp0 − d = ``EE_WALL_MARGIN`` = 0.05 m.
* S3: all 7 joints, task = end-effector pose + panda_link4 position (target: its initial
  position). A wall on link 4 with normal −x at ``LINK4_WALL_FRACTION`` = 40% of the largest
  +x displacement of link 4 in a **no-wall pre-run**: the S3 trajectory without barriers, run
  on the kinematic simulator with method ``proposed`` over the full duration. That places the
  wall in the elbow's actual path (see the design history in the doc).

Centres, wall normals and offsets are rounded to 4 decimals (0.1 mm), as in the files.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from rangeguard.experiments.panda import run_trajectory
from rangeguard.scenarios import make_task
from rangeguard.robot import RobotModel
from rangeguard.scenarios import Scenario

__all__ = [
    "SCENARIO_NAMES",
    "Q0",
    "EE_SHAPES",
    "build_scenarios",
    "link4_max_x_displacement",
    "write_scenarios",
    "main",
]

URDF = "pybullet_data:franka_panda/panda.urdf"
ARM = [f"panda_joint{i}" for i in range(1, 8)]
FINGERS = {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}
EE_FRAME = "panda_grasptarget"
LINK4_FRAME = "panda_link4"
LOCKED_S1_S2 = ["panda_joint3", "panda_joint5"]

DT = 0.005  # s (200 Hz)
DURATION = 12.0  # s
PERIOD = 6.0  # s, two laps per run
KAPPA = 5.0  # 1/s, every wall
APPROACH_DISTANCE = 0.15  # m, target centre from p0
EE_WALL_MARGIN = 0.05  # m, h(p0) of the S2 wall
LINK4_WALL_NORMAL = [-1.0, 0.0, 0.0]
LINK4_WALL_FRACTION = 0.4
DIGITS = 4

#: initial configurations (rad)
Q0: Dict[str, List[float]] = {
    "T1": [0.0, -0.6, 0.3, -2.2, -0.3, 1.6, 0.8],
    "T2": [0.4, -0.4, -0.3, -2.0, 0.4, 1.7, 0.5],
    "T3": [-0.4, -0.7, 0.4, -2.4, -0.2, 1.8, 1.0],
    "T4": [0.2, -0.2, -0.4, -1.8, 0.3, 1.5, 0.6],
}

#: trajectory -> (shape type, direction from p0 to the centre, u, v (m), description)
EE_SHAPES: Dict[str, tuple] = {
    "T1": ("ellipse", [1, 0, 0], [0.08, 0, 0], [0, 0.08, 0], "horizontal circle ahead of the start"),
    "T2": ("ellipse", [0, 0, -1], [0, 0, 0.06], [0.06, 0, 0], "vertical circle below the start"),
    "T3": ("figure8", [0, 1, 0], [0, 0.08, 0], [0, 0, 0.06], "figure eight to the side (+y)"),
    "T4": ("ellipse", [0, -1, 0], [0.06, 0, 0.06], [0, 0, 0], "diagonal line back and forth to the side (-y)"),
}

SCENARIO_NAMES = ("S1", "S2", "S3")

DESCRIPTIONS = {
    "S1": "Joints 3 and 5 locked (1-based); 6-D end-effector pose task on 5 joints; no barrier.",
    "S2": (
        "As S1, plus a virtual wall on the end-effector position between the initial pose (5 cm inside "
        "the safe side) and the target trajectory (entirely beyond the wall)."
    ),
    "S3": (
        "All 7 joints; task = end-effector pose (6) + panda_link4 position (3) = 9-D; link-4 target = its "
        "initial position (hold the elbow); a virtual wall in front of link 4 (normal -x) at 40% of the "
        "largest +x displacement that the unconstrained task gives link 4 (no-wall pre-run)."
    ),
}

EE_TASK = {"type": "pose", "frame": EE_FRAME, "name": "ee"}
LINK4_TASK = {"type": "position", "frame": LINK4_FRAME, "name": "link4"}
GAINS_EE = {"ee": {"position": 2.0, "orientation": 2.0}}
SATURATION_EE = {"ee": {"position": 0.2, "orientation": 0.6}}
GAINS_LINK4 = {"link4": {"position": 2.0}}
SATURATION_LINK4 = {"link4": {"position": 0.2}}

#: top-level key order of the files
KEY_ORDER = [
    "name",
    "description",
    "robot",
    "locked_joints",
    "tasks",
    "dt",
    "duration",
    "weight",
    "joint_velocity_limit",
    "singularity",
    "gains",
    "saturation",
    "barriers",
    "trajectories",
]


def _round(v: Sequence[float], digits: int = DIGITS) -> List[float]:
    # + 0.0 turns -0.0 into 0.0
    return [round(float(a), digits) + 0.0 for a in v]


def _robot() -> RobotModel:
    return RobotModel(URDF, ARM, FINGERS)


def _base() -> Dict:
    return {
        "robot": {"urdf": URDF, "joints": list(ARM), "fixed_joint_positions": dict(FINGERS)},
        "dt": DT,
        "duration": DURATION,
        "weight": None,
        "joint_velocity_limit": "unlimited",  # the paper's S1-S3 have no joint-rate limits (explicit, warned)
        "singularity": "off",  # the paper's filter is undamped (the controller's default damps: docs/singularity.md)
    }


def _s3_frame(name: str, description: str, trajectories: List[Dict]) -> Dict:
    return dict(
        name=name,
        description=description,
        **_base(),
        locked_joints=[],
        tasks=[dict(EE_TASK), dict(LINK4_TASK)],
        gains={**copy.deepcopy(GAINS_EE), **copy.deepcopy(GAINS_LINK4)},
        saturation={**copy.deepcopy(SATURATION_EE), **copy.deepcopy(SATURATION_LINK4)},
        barriers=[],
        trajectories=trajectories,
    )


def trajectory_spec(
    robot: RobotModel,
    name: str,
    ee_wall: bool = False,
    link4: bool = False,
    link4_dx: Optional[float] = None,
) -> Dict:
    """One trajectory entry. ``ee_wall``: add the S2 wall. ``link4``: add the link-4 target and,
    if ``link4_dx`` (the pre-run's largest +x displacement, m) is given, the S3 link-4 wall."""
    q0 = np.array(Q0[name], dtype=float)
    p0 = robot.frame_position(q0, EE_FRAME)
    kind, direction, u, v, description = EE_SHAPES[name]
    direction = np.array(direction, dtype=float)
    centre = p0 + APPROACH_DISTANCE * direction
    t = {
        "name": name,
        "description": description,
        "q0": list(Q0[name]),
        "targets": {
            "ee": {
                "position": {"type": kind, "center": _round(centre), "u": list(u), "v": list(v), "period": PERIOD, "phase": 0.0},
                "orientation": {"type": "initial"},
            }
        },
        "barriers": [],
    }
    if ee_wall:
        n = -direction
        d = float(n @ p0) - EE_WALL_MARGIN
        t["barriers"].append(
            {"type": "halfspace", "task": "ee", "block": "position", "normal": _round(n), "d": round(d, DIGITS), "kappa": KAPPA, "name": "ee_wall"}
        )
    if link4:
        p4 = robot.frame_position(q0, LINK4_FRAME)
        t["targets"]["link4"] = {"position": {"type": "constant", "point": _round(p4)}}
        if link4_dx is not None:
            n = np.array(LINK4_WALL_NORMAL, dtype=float)
            d = float(n @ p4) - LINK4_WALL_FRACTION * float(link4_dx)
            t["barriers"].append(
                {"type": "halfspace", "task": "link4", "block": "position", "normal": _round(n), "d": round(d, DIGITS), "kappa": KAPPA, "name": "link4_wall"}
            )
    return t


def link4_max_x_displacement(robot: RobotModel, name: str) -> float:
    """The S3 no-wall pre-run of one trajectory: largest +x displacement (m) of panda_link4 from
    its initial position, over all steps of a full-length kinematic run with method 'proposed'
    (no barriers, so every feasible method executes q̇ = J†u_nom)."""
    pre = _s3_frame("S3_no_wall_prerun", "", [trajectory_spec(robot, name, link4=True)])
    scenario = Scenario.from_dict(pre)
    log = run_trajectory(scenario, 0, "proposed", "kinematic")
    off = make_task(scenario, robot, np.array(Q0[name], dtype=float)).offset("link4", "position")
    return float(np.max(log.x[:, off] - log.x[0, off]))


def build_scenarios(robot: Optional[RobotModel] = None, verbose: bool = False) -> Dict[str, Dict]:
    """{'S1': dict, 'S2': dict, 'S3': dict}, each in the file's key order."""
    robot = robot or _robot()
    names = list(Q0)
    dx = {n: link4_max_x_displacement(robot, n) for n in names}
    if verbose:
        print("S3 pre-run, largest +x displacement of panda_link4 (m): " + ", ".join(f"{n} {v:.4f}" for n, v in dx.items()))
    s1 = dict(
        name="S1",
        description=DESCRIPTIONS["S1"],
        **_base(),
        locked_joints=list(LOCKED_S1_S2),
        tasks=[dict(EE_TASK)],
        gains=copy.deepcopy(GAINS_EE),
        saturation=copy.deepcopy(SATURATION_EE),
        barriers=[],
        trajectories=[trajectory_spec(robot, n) for n in names],
    )
    s2 = dict(copy.deepcopy(s1), name="S2", description=DESCRIPTIONS["S2"], trajectories=[trajectory_spec(robot, n, ee_wall=True) for n in names])
    s3 = _s3_frame("S3", DESCRIPTIONS["S3"], [trajectory_spec(robot, n, link4=True, link4_dx=dx[n]) for n in names])
    return {s["name"]: {k: s[k] for k in KEY_ORDER} for s in (s1, s2, s3)}


def write_scenarios(out_dir, scenarios: Dict[str, Dict]) -> List[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, d in scenarios.items():
        p = out / f"{name}.json"
        with open(p, "w") as fh:
            json.dump(d, fh, indent=2)
            fh.write("\n")
        paths.append(p)
    return paths


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rangeguard.experiments.make_scenarios", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="scenarios", help="output directory (default: ./scenarios)")
    ap.add_argument("--quiet", action="store_true", help="print nothing")
    args = ap.parse_args(argv)
    scenarios = build_scenarios(verbose=not args.quiet)
    for p in write_scenarios(args.out, scenarios):
        if not args.quiet:
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
