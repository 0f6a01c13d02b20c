"""examples/README.md's C++ set-up, run as written: the command blocks after ``<!-- cpp-setup-pip -->`` and
``<!-- cpp-setup-system -->`` build the C++ library against this Python environment, install it, and build
and run the examples against the installed package, in a copy of the source tree.

The block's first commands make the environment (``python3 -m venv``, ``pip install``, ``apt-get``). Here
they are checked instead of run: the test runs in an environment that already has them (the ``cpp`` extra's
packages installed, the Debian packages present), and the rest of the block runs verbatim with this
environment's ``python`` first on PATH. ``RANGEGUARD_TEST_FRESH_VENV=1`` runs the pip block entirely as
written, a new virtual environment and ``pip install ".[cpp]"`` included (about 20 minutes on 2 cores).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "examples" / "README.md"

pytestmark = pytest.mark.skipif(shutil.which("cmake") is None or shutil.which("c++") is None,
                                reason="needs cmake and a C++ compiler")


def _block(marker: str):
    text = README.read_text()
    m = re.search(rf"<!-- {marker} -->\s*```sh\n(.*?)```", text, re.S)
    assert m, f"examples/README.md has no ```sh block after <!-- {marker} -->"
    return [ln for ln in m.group(1).splitlines() if ln.strip()]


def _extra_requirements(extra: str):
    import tomllib  # Python 3.11; the test environment's

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"][extra]


def _check_installed(requirements):
    from packaging.requirements import Requirement

    for text in requirements:
        req = Requirement(text)
        version = metadata.version(req.name)  # PackageNotFoundError: the extra is not installed
        assert req.specifier.contains(version, prereleases=True), f"{req.name} {version} is not {req.specifier}"


def _source_copy(dest: Path) -> Path:
    ignore = shutil.ignore_patterns(".git", "build", "results", "corpus", "__pycache__", ".venv", "*.egg-info")
    shutil.copytree(ROOT, dest, ignore=ignore)
    return dest


def _run(lines, cwd: Path, env=None, timeout=3600):
    script = "set -euxo pipefail\n" + "\n".join(lines) + "\n"
    res = subprocess.run(["bash", "-c", script], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{res.stdout[-3000:]}\n{res.stderr[-6000:]}"
    return res


def _this_environment():
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    return env


def test_readme_pip_setup_as_written(tmp_path):
    lines = _block("cpp-setup-pip")
    assert lines[0] == "python3 -m venv .venv && . .venv/bin/activate" and lines[1] == 'pip install ".[cpp]"', lines[:2]
    assert "cpp" in lines[1] and _extra_requirements("cpp"), "the cpp extra gives the headers"
    src = _source_copy(tmp_path / "rangeguard")
    if os.environ.get("RANGEGUARD_TEST_FRESH_VENV") == "1":
        env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
        _run(lines, src, env)
    else:
        _check_installed(_extra_requirements("cpp"))
        _check_installed([r for r in _runtime_requirements() if r.split("=")[0].strip() in ("pin", "libpinocchio")])
        _run(lines[2:], src, _this_environment())
    cache = (src / "build" / "examples" / "CMakeCache.txt").read_text()
    assert "rangeguard_DIR:PATH=" + str(src / "build" / "rangeguard-install") in cache


def _runtime_requirements():
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]


def _debian_installed(*packages: str) -> bool:
    if shutil.which("dpkg-query") is None:
        return False
    res = subprocess.run(["dpkg-query", "-W", "-f=${Status}\n", *packages], capture_output=True, text=True)
    return res.returncode == 0 and all(ln.endswith("installed") for ln in res.stdout.splitlines())


def test_readme_system_setup_as_written(tmp_path):
    # scripts/run-tests installs the two packages and sets RANGEGUARD_REQUIRE_SYSTEM_CPP=1: there a
    # missing package is a failure, elsewhere a skip that says what is missing.
    if not _debian_installed("libeigen3-dev", "liburdfdom-headers-dev"):
        why = "needs the Debian packages libeigen3-dev and liburdfdom-headers-dev (the block's apt-get)"
        if os.environ.get("RANGEGUARD_REQUIRE_SYSTEM_CPP") == "1":
            pytest.fail(why)
        pytest.skip(why)
    lines = _block("cpp-setup-system")
    assert lines[0].startswith("apt-get install -y ") and lines[1].startswith("python3 -m venv ")
    assert lines[2] == "pip install ."
    src = _source_copy(tmp_path / "rangeguard")
    _run(lines[3:], src, _this_environment())
    cache = (src / "build" / "cpp-system" / "CMakeCache.txt").read_text()
    assert "Eigen3_DIR:PATH=/usr/" in cache, "Eigen from the system, not from cmeel-eigen"
