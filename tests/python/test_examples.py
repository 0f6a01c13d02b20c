"""examples/: the Python examples run and do what their header says, with the checks the C++ ones get
(tests/examples/check_examples.py; the C++ ones are CTest tests: example_01_closed_loop,
example_02_configuration_barriers, and cmake_package builds them against the installed package). They
use only the public API: nothing under rangeguard._core."""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet_data")
ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def _checks():
    spec = importlib.util.spec_from_file_location("check_examples", ROOT / "tests" / "examples" / "check_examples.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["01_closed_loop", "02_configuration_barriers"])
def test_examples_in_both_languages_use_only_the_public_api(name):
    assert (EXAMPLES / f"{name}.cpp").is_file() and (EXAMPLES / f"{name}.py").is_file()
    tree = ast.parse((EXAMPLES / f"{name}.py").read_text())
    modules = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    modules += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [m for m in modules if "_core" in (m or "")], modules
    assert ".cpp" not in (EXAMPLES / f"{name}.py").read_text().replace(f"{name}.cpp", "")


def test_01_closed_loop_py_equals_the_scenario_run():
    # every per-step number equals rangeguard.experiments.panda.run_trajectory on S2 T1 (both decompositions)
    assert _checks().check_01([sys.executable, str(EXAMPLES / "01_closed_loop.py")]) == 0


def test_02_configuration_barriers_py():
    command = [sys.executable, str(EXAMPLES / "02_configuration_barriers.py")]
    assert _checks().check_02(command) == 0
    res = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:] if not ln.startswith("#")])
    assert rows.shape == (3000, 6) and header[2:] == ["h_wall", "h_joint_limits", "h_elbow_table", "h_hand_base"]
    assert "steps with a row below -1e-4: 0" in lines[-1] and "failed 0" in lines[-1]
