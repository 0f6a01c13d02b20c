"""The C++ robot layer's reference values are today's Python robot layer.

tests/cpp/robot/python_reference.txt holds FK, frame Jacobians and S3-task values computed by
python/rangeguard/robot.py + tasks.py (make_python_reference.py); the C++ test
test_robot_python_reference compares the C++ RobotModel and tasks to it to 1e-9. This test
regenerates the values from the Python code and checks that the committed file is still what it
computes, so that C++ == file == Python. If the C++ test binary is built (build/robot, or
RANGEGUARD_ROBOT_TEST_BINARY), it is also run against the freshly generated file.
"""

import importlib.util
import os
import subprocess

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "tests", "cpp", "robot", "make_python_reference.py")
COMMITTED = os.path.join(ROOT, "tests", "cpp", "robot", "python_reference.txt")


def _generator():
    spec = importlib.util.spec_from_file_location("make_python_reference", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_reference_is_what_the_python_robot_layer_computes(tmp_path):
    gen = _generator()
    fresh = gen.generate()
    committed = gen.read(COMMITTED)
    assert set(fresh) == set(committed)
    for key, value in fresh.items():
        np.testing.assert_allclose(np.asarray(value, dtype=float).reshape(-1), committed[key], rtol=0, atol=1e-12,
                                   err_msg=key)


def test_cpp_layer_matches_fresh_python_values(tmp_path):
    binary = os.environ.get("RANGEGUARD_ROBOT_TEST_BINARY",
                            os.path.join(ROOT, "build", "robot", "test_robot_python_reference"))
    if not os.path.isfile(binary):
        pytest.skip(f"C++ robot tests not built ({binary}); ctest runs them against the committed file")
    gen = _generator()
    out = tmp_path / "reference.txt"
    gen.write(gen.generate(), str(out))
    import pybullet_data

    env = dict(os.environ, RANGEGUARD_ROBOT_REFERENCE=str(out), RANGEGUARD_PYBULLET_DATA=pybullet_data.getDataPath())
    r = subprocess.run([binary], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
