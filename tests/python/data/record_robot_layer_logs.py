#!/usr/bin/env python3
"""Per-step logs of the S1-S3 closed loops and the Table II stress path, for
tests/python/test_robot_reference_logs.py.

robot_layer_logs.npz in this folder was written by this script with the pure-Python robot layer
(python/rangeguard/robot.py and tasks.py on Python Pinocchio, commit 9bb7c0b) before they became
bindings of the C++ robot layer. It is frozen reference data: the test reruns the same cases with
today's code and compares every array to 1e-9. Do not regenerate it to make the test pass; a
deliberate change of the logs needs its own commit explaining why.

Cases (short, to keep the file small):
  * every trajectory of S1, S2, S3, methods baseline and proposed, kinematic simulator, the first
    KINEMATIC_STEPS steps;
  * the same with PyBullet (deterministic in DIRECT mode), method proposed, PYBULLET_STEPS steps;
  * the Table II stress path every STRESS_STRIDE-th sample: q, x, J, u_nom, and q̇ / u_exec of the
    task-space range_space filter.

Usage: python tests/python/data/record_robot_layer_logs.py OUT.npz
"""

from __future__ import annotations

import sys
from typing import Dict

import numpy as np

KINEMATIC_STEPS = 150
PYBULLET_STEPS = 50
STRESS_STRIDE = 10
SCENARIOS = ("S1", "S2", "S3")
# RunLog fields compared per step (all float arrays except rank and status)
FIELDS = ("q", "qdot", "x", "x_d", "u_nom", "u", "u_exec", "h", "hdot", "qp_cost", "rank", "status",
          "err_task", "err_ee", "err_pos", "err_rot")


def closed_loop_cases():
    """(key, scenario name, trajectory index, method, simulator, steps)."""
    from rangeguard.scenarios import load_scenario

    for name in SCENARIOS:
        sc = load_scenario(name)
        for i, tr in enumerate(sc.trajectories):
            for method in ("baseline", "proposed"):
                yield f"{name}/{tr.name}/{method}/kinematic", name, i, method, "kinematic", KINEMATIC_STEPS
            yield f"{name}/{tr.name}/proposed/pybullet", name, i, "proposed", "pybullet", PYBULLET_STEPS


def run_closed_loop(name: str, index: int, method: str, simulator: str, steps: int) -> Dict[str, np.ndarray]:
    from rangeguard.experiments.panda import run_trajectory
    from rangeguard.scenarios import load_scenario

    log = run_trajectory(load_scenario(name), index, method=method, simulator=simulator, steps=steps)
    return {f: np.asarray(getattr(log, f)) for f in FIELDS}


def run_stress() -> Dict[str, np.ndarray]:
    import rangeguard as rg
    from rangeguard.experiments.stress import generate_samples, load_stress_spec, make_filters

    spec = load_stress_spec()
    s = generate_samples(spec, stride=STRESS_STRIDE)
    f = make_filters(spec)["task_range"]
    qdot = np.zeros_like(s.q)
    u_exec = np.zeros_like(s.x)
    for i in range(len(s.t)):
        out = f.filter(s.J[i], s.x[i], s.u_nom[i])
        assert rg.is_success(out.status), out.status
        qdot[i], u_exec[i] = out.qdot, out.u_exec
    return {"q": s.q, "x": s.x, "J": s.J, "u_nom": s.u_nom, "singular_values": s.singular_values,
            "qdot": qdot, "u_exec": u_exec}


def record() -> Dict[str, np.ndarray]:
    out: Dict[str, np.ndarray] = {}
    for key, name, i, method, sim, steps in closed_loop_cases():
        for f, v in run_closed_loop(name, i, method, sim, steps).items():
            out[f"{key}/{f}"] = v
    for f, v in run_stress().items():
        out[f"table2/{f}"] = v
    return out


def main(argv) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    data = record()
    for k, v in data.items():  # int64 rank/status: small ints
        if v.dtype.kind == "i":
            data[k] = v.astype(np.int16)
    np.savez_compressed(argv[1], **data)
    print(f"{argv[1]}: {len(data)} arrays")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
