"""How closely PyBullet's velocity control follows the controller's joint-velocity command: the input
of the strict method's actuator setting (`StrictSettings.tracking_error`, `rangeguard.sim.TRACKING_ERROR`,
docs/strict.md, "Actuators that lag").

Per run, e_k = max_i |(q_{k+1,i} − q_{k,i})/Δt − q̇_{k,i}|: the executed joint rate against the command
of step k. The script runs the first-order filter (`proposed`) and the strict method on

* the Panda: S2 and S3 (all trajectories), the scenarios of `rangeguard reproduce`;
* the KUKA iiwa: a fast slide along a wall between the hand and the base (0.5 m/s target, URDF rate
  limits, κ = 20 and 1/Δt), the case of tests/python/test_strict.py,

and prints the median, 99th percentile and maximum of e_k per arm, and the smallest h.

    python benchmarks/tracking_error.py            # all of it (about two minutes)
    python benchmarks/tracking_error.py --quick    # one trajectory per scenario, 600 steps
"""

from __future__ import annotations

import argparse
import math
import warnings

import numpy as np

from rangeguard.experiments.panda import run_trajectory
from rangeguard.scenarios import Scenario, load_scenario


def iiwa_slide(kappa: float) -> Scenario:
    """The KUKA iiwa sliding along a wall between the hand and the base (x >= 0.568 m at the start's
    x = 0.668 m), its target 0.3 m beyond the wall sweeping 0.4 m along it at 0.5 m/s."""
    x0 = np.array([0.668444502, 0.0, 0.546352131])  # link 7 at q0
    return Scenario.from_dict({
        "name": "iiwa_slide", "robot": {"urdf": "pybullet_data:kuka_iiwa/model.urdf",
                                        "joints": [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]},
        "tasks": [{"type": "position", "frame": "lbr_iiwa_link_7", "name": "ee"}], "dt": 0.01, "duration": 6.0,
        "joint_velocity_limit": "urdf", "gains": {"ee": {"position": 3.0}}, "saturation": {"ee": {"position": 1.0}},
        "trajectories": [{"name": "T1", "q0": [0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0], "targets": {"ee": {"position": {
            "type": "ellipse", "center": [x0[0] - 0.3, 0.0, x0[2]], "u": [0.0, 0.4, 0.0], "v": [0.0, 0.0, 1e-4],
            "period": 2 * math.pi * 0.4 / 0.5}}},
            "barriers": [{"type": "halfspace", "task": "ee", "block": "position", "normal": [1.0, 0.0, 0.0],
                          "d": float(x0[0] - 0.1), "kappa": kappa, "name": "wall"}]}]})


def tracking(log) -> np.ndarray:
    """e_k per step (rad/s)."""
    dq = np.diff(log.q, axis=0) / log.dt
    return np.abs(dq - log.qdot[:-1]).max(axis=1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="one trajectory per scenario, 600 steps")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore")
    steps = 600 if args.quick else None
    cases = []
    for name in ("S2", "S3"):
        sc = load_scenario(name)
        for tr in sc.trajectories[: 1 if args.quick else None]:
            cases.append(("panda", f"{name} {tr.name}", sc, tr.name))
    for kappa in (20.0, 100.0):
        cases.append(("iiwa", f"slide kappa {kappa:g}", iiwa_slide(kappa), "T1"))
    errors = {"panda": [], "iiwa": []}
    print("| arm | run | method | median e (rad/s) | p99 e | max e | min h |")
    print("|---|---|---|---|---|---|---|")
    for arm, label, sc, tr in cases:
        for method in ("proposed", "strict"):
            log = run_trajectory(sc, tr, method, "pybullet", steps=steps)
            e = tracking(log)
            errors[arm].append(e)
            print(f"| {arm} | {label} | {method} | {np.median(e):.2e} | {np.percentile(e, 99):.2e} | {e.max():.2e} "
                  f"| {np.nanmin(log.h):+.2e} |", flush=True)
    print()
    for arm, es in errors.items():
        e = np.concatenate(es)
        print(f"{arm}: {e.size} steps, median {np.median(e):.2e}, p99 {np.percentile(e, 99):.2e}, "
              f"p99.9 {np.percentile(e, 99.9):.2e}, max {e.max():.2e} rad/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
