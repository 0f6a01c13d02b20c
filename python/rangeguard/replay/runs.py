"""Saved runs as the replay needs them: the per-step CSV log, the scenario it came from, and the
world placement of every link over time (Pinocchio forward kinematics at the logged q).

A run log written by ``rangeguard reproduce`` is ``<out>/runs/<simulator>/<scenario>_<trajectory>_<method>.csv``;
its scenario is looked up in ``<out>/config.json`` (the copy of the scenario files that run used),
else by name on the scenario search path (:func:`rangeguard.scenarios.load_scenario`), unless given.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

__all__ = ["RunData", "load_run", "read_log"]


@dataclass
class RunData:
    """One saved run: what the replay shows of it. Arrays are indexed by logged step k."""

    path: Path
    scenario: object  # rangeguard.scenarios.Scenario
    trajectory: str
    method: str
    simulator: str
    t: np.ndarray  # (N,) s
    q: np.ndarray  # (N, n) rad, the controlled joints in the scenario's order
    columns: Dict[str, np.ndarray] = field(default_factory=dict)  # every CSV column

    @property
    def label(self) -> str:
        return f"{self.scenario.name}/{self.trajectory} {self.method} ({self.simulator})"

    @property
    def barrier_names(self) -> List[str]:
        return [k[2:] for k in self.columns if k.startswith("h_")]

    def h(self, name: str) -> np.ndarray:
        return self.columns["h_" + name]


def read_log(path: Path) -> Dict[str, np.ndarray]:
    """A per-step CSV log as {column: (N,) array}."""
    with open(path, newline="") as fh:
        r = csv.reader(fh)
        try:
            header = next(r)
        except StopIteration:
            raise ValueError(f"{path}: empty file, not a run log") from None
        rows = [row for row in r if row]
    if "t" not in header:
        raise ValueError(f"{path}: no column 't'; not a run log written by rangeguard reproduce")
    try:
        data = np.array([[float(v) for v in row] for row in rows], dtype=float).reshape(len(rows), len(header))
    except ValueError as exc:
        raise ValueError(f"{path}: not a numeric run log ({exc})") from None
    if not len(rows):
        raise ValueError(f"{path}: the log has no steps")
    return {h: data[:, i] for i, h in enumerate(header)}


def _find_config(path: Path) -> Optional[Path]:
    for d in list(path.resolve().parents)[:4]:
        c = d / "config.json"
        if c.is_file():
            return c
    return None


def _identify(path: Path, scenario=None) -> Tuple[object, str, str, str]:
    """(Scenario, trajectory, method, simulator) of a log named <scenario>_<trajectory>_<method>.csv."""
    from rangeguard.scenarios import Scenario, list_scenarios, load_scenario

    stem = path.stem
    simulator = path.parent.name if path.parent.name in ("pybullet", "kinematic") else "?"
    candidates: List[Scenario] = []
    if scenario is not None:
        candidates = [scenario if isinstance(scenario, Scenario) else load_scenario(str(scenario))]
    else:
        cfg = _find_config(path)
        if cfg is not None:
            try:
                raw = json.loads(cfg.read_text()).get("scenarios", {})
                candidates = [Scenario.from_dict(d, path=str(cfg)) for d in raw.values()]
            except (ValueError, OSError, AttributeError):
                candidates = []
        if not candidates:
            names = sorted(list_scenarios(), key=len, reverse=True)
            candidates = [load_scenario(n) for n in names if stem.startswith(n + "_")][:1]
    for sc in candidates:
        for tr in sc.trajectories:
            pre = f"{sc.name}_{tr.name}_"
            if stem.startswith(pre) and len(stem) > len(pre):
                return sc, tr.name, stem[len(pre):], simulator
    if scenario is not None and len(candidates) == 1 and len(candidates[0].trajectories) == 1:
        return candidates[0], candidates[0].trajectories[0].name, stem, simulator
    raise ValueError(f"{path}: cannot tell which scenario and trajectory this log is; expected a name "
                     "<scenario>_<trajectory>_<method>.csv as rangeguard reproduce writes it (give --scenario)")


def load_run(path, scenario=None) -> RunData:
    """Read a run log and identify its scenario, trajectory, method and simulator (see module doc).
    ``scenario``: a Scenario, a scenario name or a JSON path, to override the lookup."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such run log", str(path))
    cols = read_log(path)
    sc, tr, method, sim = _identify(path, scenario)
    n = len(sc.robot.get("joints") or [])
    qcols = [f"q{i + 1}" for i in range(n)] if n else sorted((k for k in cols if k[:1] == "q" and k[1:].isdigit()),
                                                            key=lambda k: int(k[1:]))
    missing = [c for c in qcols if c not in cols]
    if missing or not qcols:
        raise ValueError(f"{path}: no joint positions {missing or 'q1..qn'} in the log; the replay needs them")
    q = np.column_stack([cols[c] for c in qcols])
    return RunData(path=path, scenario=sc, trajectory=tr, method=method, simulator=sim, t=cols["t"], q=q, columns=cols)


class Kinematics:
    """World placements of the links with visuals and of named frames, from Pinocchio."""

    def __init__(self, scenario, link_names: Sequence[str]) -> None:
        import pinocchio as pin

        from rangeguard.experiments.panda import make_robot

        self.pin = pin
        self.robot = make_robot(scenario)
        m = self.robot.model
        self.link_ids = []
        for name in link_names:
            if not m.existFrame(name):
                raise ValueError(f"link {name!r} has a visual but no Pinocchio frame in {self.robot.urdf_path}")
            self.link_ids.append(m.getFrameId(name))

    def poses(self, q: np.ndarray, frames: Sequence[str] = ()) -> Tuple[np.ndarray, np.ndarray]:
        """(F, L, 7) link placements [x y z qx qy qz qw] and (F, len(frames), 3) frame positions."""
        pin, robot = self.pin, self.robot
        m, d = robot.model, robot.data
        fids = [robot.frame_id(f) for f in frames]
        P = np.zeros((len(q), len(self.link_ids), 7))
        X = np.zeros((len(q), len(fids), 3))
        for k, qk in enumerate(q):
            pin.framesForwardKinematics(m, d, robot.full_configuration(qk))
            for j, fid in enumerate(self.link_ids):
                M = d.oMf[fid]
                P[k, j, :3] = M.translation
                P[k, j, 3:] = pin.Quaternion(M.rotation).coeffs()  # x y z w
            for j, fid in enumerate(fids):
                X[k, j] = d.oMf[fid].translation
        robot._last_q = None  # robot.data was written here; RobotModel's cache must not trust it
        return P, X
