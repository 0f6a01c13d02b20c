"""S1-S3 and Table II per-step logs are what the pure-Python robot layer produced, to 1e-9.

tests/python/data/robot_layer_logs.npz was recorded by data/record_robot_layer_logs.py with
robot.py and tasks.py as they were before they became bindings of the C++ robot layer (pure Python
on Python Pinocchio). Every closed-loop case (S1, S2, S3 x 4 trajectories; baseline and proposed on
the kinematic simulator, proposed on PyBullet; the first 150 / 50 steps) and the Table II stress
samples are rerun here with today's code and compared array by array.
"""

import importlib.util
import os

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "data", "robot_layer_logs.npz")
TOLERANCE = 1e-9


def _recorder():
    spec = importlib.util.spec_from_file_location("record_robot_layer_logs", os.path.join(HERE, "data", "record_robot_layer_logs.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


REC = _recorder()
CASES = list(REC.closed_loop_cases())


@pytest.fixture(scope="module")
def reference():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


def _compare(prefix, fresh, reference):
    worst = 0.0
    for field, value in fresh.items():
        ref = reference[f"{prefix}/{field}"]
        value = np.asarray(value)
        assert value.shape == ref.shape, (prefix, field, value.shape, ref.shape)
        if ref.dtype.kind == "i":  # rank, status
            np.testing.assert_array_equal(value, ref, err_msg=f"{prefix}/{field}")
            continue
        np.testing.assert_array_equal(np.isnan(value), np.isnan(ref), err_msg=f"{prefix}/{field} NaN pattern")
        np.testing.assert_allclose(value, ref, rtol=0, atol=TOLERANCE, equal_nan=True, err_msg=f"{prefix}/{field}")
        finite = ~np.isnan(ref)
        if finite.any():
            worst = max(worst, float(np.max(np.abs(value[finite] - ref[finite]))))
    return worst


def test_reference_covers_every_case(reference):
    keys = {k.rsplit("/", 1)[0] for k in reference}
    assert keys == {c[0] for c in CASES} | {"table2"}
    assert len(CASES) == 36  # 3 scenarios x 4 trajectories x (2 kinematic + 1 PyBullet)
    # The logs are not trivial: the arm moves and S2/S3 have active barriers.
    for key, *_ in CASES:
        q = reference[f"{key}/q"]
        assert np.ptp(q, axis=0).max() > 1e-3, key
    assert any(reference[f"{k}/h"].size and reference[f"{k}/h"].min() < 0.02 for k, *_ in CASES if k.startswith("S2"))


@pytest.mark.parametrize("key,name,index,method,simulator,steps", CASES, ids=[c[0] for c in CASES])
def test_closed_loop_log_unchanged(reference, key, name, index, method, simulator, steps):
    fresh = REC.run_closed_loop(name, index, method, simulator, steps)
    assert set(fresh) == set(REC.FIELDS)
    _compare(key, fresh, reference)


def test_table2_stress_samples_unchanged(reference):
    _compare("table2", REC.run_stress(), reference)
