"""The `sampled_data` method of `rangeguard reproduce` (docs/sampled_data.md): on the
kinematic simulator S2 and S3 have no step with h < 0 (all four trajectories, full length), and the
per-step diagnostics hold: executed ḣ ≥ certified ḣ on every barrier column, margins ≥ 0, no slack
(Stop is the default: no step is relaxed)."""

import numpy as np
import pytest

from rangeguard.experiments.panda import run_metrics, run_trajectory
from rangeguard.scenarios import make_robot
from rangeguard.scenarios import load_scenario

pytest.importorskip("pybullet_data")


@pytest.mark.parametrize("name", ["S2", "S3"])
def test_sampled_data_method_never_goes_below_zero_on_the_kinematic_simulator(name):
    sc = load_scenario(name)
    robot = make_robot(sc)
    below = {"proposed": 0, "sampled_data": 0}
    for traj in sc.trajectories:
        for method in below:
            log = run_trajectory(sc, traj.name, method, "kinematic", robot=robot)
            assert not log.failed_steps().any(), (name, traj.name, method)
            below[method] += int(np.sum(np.any(log.h < 0, axis=1)))
            if method != "sampled_data":
                continue
            assert np.min(log.h) >= 0.0 and np.min(log.h_final) >= 0.0, (traj.name, np.min(log.h))
            assert np.all(log.margin >= 0.0) and np.any(log.margin > 0.0)
            assert np.all(log.slack == 0.0)
            assert np.all(log.hdot >= log.hdot_certified - 1e-9 * (1.0 + np.abs(log.hdot_certified)))
            met = run_metrics(log)
            assert met["qdot_tracking_max"] < 1e-9  # the kinematic simulator executes q̇ exactly
            assert met["mean_margin"] > 0.0
    print(f"\n{name} kinematic: steps with h < 0: proposed {below['proposed']}, sampled_data {below['sampled_data']}")
    assert below["sampled_data"] == 0
