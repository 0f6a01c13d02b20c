"""The robot layer against frozen values of the pure-Python robot layer it replaced.

tests/cpp/robot/python_reference.txt holds FK, frame Jacobians (3 reference frames) and S3-task
values (x, J, error, twist_to_rate, rotation error) on 5 configurations each of the Panda and the
iiwa, computed by python/rangeguard/robot.py + tasks.py when they were still Python on Python
Pinocchio (make_python_reference.py; the file is frozen since robot.py and tasks.py became
bindings of the C++ layer). Two independent checks against it:

* today's Python layer (the bindings), run through the same generator, reproduces it to 1e-9;
* the C++ test binary test_robot_python_reference (ctest runs it on every robot build) passes on it
  when it is built here (RANGEGUARD_ROBOT_TEST_BINARY, or build/tests, build/robot).
"""

import importlib.util
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "tests", "cpp", "robot", "make_python_reference.py")
FROZEN = os.path.join(ROOT, "tests", "cpp", "robot", "python_reference.txt")
TOLERANCE = 1e-9


def _generator():
    spec = importlib.util.spec_from_file_location("make_python_reference", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_python_layer_reproduces_the_frozen_reference():
    gen = _generator()
    fresh = gen.generate()
    frozen = gen.read(FROZEN)
    assert set(fresh) == set(frozen)
    worst = 0.0
    for key, value in fresh.items():
        v = np.asarray(value, dtype=float).reshape(-1)
        assert v.shape == frozen[key].shape, key
        np.testing.assert_allclose(v, frozen[key], rtol=0, atol=TOLERANCE, err_msg=key)
        worst = max(worst, float(np.max(np.abs(v - frozen[key]), initial=0.0)))
    # The data is real: Jacobians, poses and task values, not zeros.
    assert any(np.abs(frozen[k]).max() > 0.1 for k in frozen if k.endswith("/J"))
    print(f"largest difference to the frozen pure-Python reference: {worst:.3g}")


def test_generator_refuses_to_overwrite_the_frozen_file():
    r = subprocess.run([sys.executable, SCRIPT, FROZEN], capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "frozen" in (r.stdout + r.stderr)


def _cpp_binary():
    env = os.environ.get("RANGEGUARD_ROBOT_TEST_BINARY")
    if env:
        return env
    for d in ("tests", "robot"):
        p = os.path.join(ROOT, "build", d, "test_robot_python_reference")
        if os.path.isfile(p):
            return p
    return None


def test_cpp_layer_matches_the_frozen_reference():
    binary = _cpp_binary()
    if binary is None:
        pytest.skip("C++ robot tests not built (build/tests/test_robot_python_reference); ctest runs them")
    import pybullet_data

    env = dict(os.environ, RANGEGUARD_ROBOT_REFERENCE=FROZEN, RANGEGUARD_PYBULLET_DATA=pybullet_data.getDataPath())
    r = subprocess.run([binary], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "PASSED" in r.stdout
