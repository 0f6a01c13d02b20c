"""The bench's controller step (`rangeguard bench`, "Whole controller step"), for profiling and for
bitwise comparisons between builds.

The case is `bench.controller_step_timings`'s: S3 T1 (pose + link-4 position, m = 9, 7 joints) with
the URDF joint limits and 10 link spheres against a table. The script runs it closed loop on the
kinematic simulator (STEPS steps), then replays the recorded states through a fresh controller in
C++ (`SafeVelocityController.time_steps`), and prints

* the replay's median step, filter and kinematics times (µs, each step's own timers);
* with ``--digest``, a SHA-256 of every closed-loop state and of every output of a third pass
  (`controller.step` from Python: q̇, u, u_exec, h, the configuration rows' values and rates),
  so that two builds can be compared bit for bit;
* ``step calls N``: how many `SafeVelocityController::step` calls it made in all (2 STEPS, 3 STEPS
  with ``--digest``), the divisor for an instruction count of the whole run.

Instructions per step (valgrind's callgrind; divide by the printed number of step calls):

    valgrind --tool=callgrind --toggle-collect='*SafeVelocityController::step*' \\
        python benchmarks/profile_controller.py --steps 300
    python benchmarks/profile_controller.py --digest

``--decomposition svd`` runs the same case with RankSettings.decomposition = Svd instead of the default Qr
(docs/range_basis.md).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from typing import List, Optional

import numpy as np


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300, help="closed-loop steps (default 300)")
    ap.add_argument("--digest", action="store_true", help="also print a SHA-256 of the run's outputs")
    ap.add_argument("--decomposition", choices=("qr", "svd"), default="qr",
                    help="the filter's range basis (RankSettings.decomposition; default qr)")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"--steps must be >= 1 (got {args.steps})")

    from rangeguard.experiments import bench
    from rangeguard.experiments.panda import desired_state, run_trajectory
    from rangeguard.scenarios import Scenario, make_controller, make_robot

    sc = Scenario.from_dict(bench.controller_scenario(args.steps, args.decomposition))
    robot = make_robot(sc)
    tr = sc.trajectories[0]
    q0 = np.asarray(tr.q0, float)

    def fresh():
        ctrl = make_controller(sc, robot, tr, "proposed")
        return ctrl, ctrl.task

    log = run_trajectory(sc, tr.name, "proposed", "kinematic", robot=robot)
    ctrl, task = fresh()
    desired = desired_state(task, tr, robot, q0)
    Xdd = np.array([desired(t)[1] for t in log.t])
    Q, Xd = np.ascontiguousarray(log.q), np.ascontiguousarray(log.x_d)
    cpp = ctrl.time_steps(Q, Xd, Xdd)
    calls = 2 * len(Q)
    print(f"replay of {len(Q)} steps: median step {np.median(cpp['call_us']):.2f} us, filter "
          f"{np.median(cpp['filter_us']):.2f} us, kinematics {np.median(cpp['kinematics_us']):.2f} us, "
          f"failures {int(cpp['failures'])}")
    if args.digest:
        h = hashlib.sha256()
        for a in (log.q, log.x_d):
            h.update(np.ascontiguousarray(a, float).tobytes())
        ctrl, _ = fresh()
        for k in range(len(Q)):
            out = ctrl.step(Q[k], Xd[k], Xdd[k])
            f = out.filter
            for a in (out.qdot, f.u, f.u_exec, f.h, f.configuration_h, f.configuration_hdot):
                h.update(np.ascontiguousarray(a, float).tobytes())
        calls += len(Q)
        print(f"digest {h.hexdigest()}")
    print(f"step calls {calls}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
