"""examples/: the Python examples run and do what their header says (the C++ ones are CTest tests:
example_01_closed_loop, example_02_configuration_barriers, and cmake_package builds them against the
installed package)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet_data")
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_02_configuration_barriers_py():
    res = subprocess.run([sys.executable, str(EXAMPLES / "02_configuration_barriers.py")], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:] if not ln.startswith("#")])
    assert rows.shape == (3000, 6) and header[2:] == ["h_wall", "h_joint_limits", "h_elbow_table", "h_hand_base"]
    H = rows[:, 2:]
    assert int(np.sum(np.any(H < -1e-4, axis=1))) == 0  # no row below -1e-4 on any step
    assert np.all(H.min(axis=0) < 0.01), H.min(axis=0)  # every barrier is approached within 1 cm / 0.01 rad
    assert "steps with a row below -1e-4: 0" in lines[-1] and "failed 0" in lines[-1]
