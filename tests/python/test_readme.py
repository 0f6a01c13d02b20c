"""The README's Python quick start runs as written."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[2] / "README.md"


def test_python_quick_start_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python block"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    out = namespace["out"]
    rg = namespace["rg"]
    assert out.status == rg.Status.Solved
    assert out.qdot.shape == (5,)
    assert out.hdot[0] + 20.0 * out.h[0] >= -1e-9  # the wall row holds for the executed velocity
    assert np.max(np.abs(out.qdot)) <= 1.0 + 1e-9
