"""python -m rangeguard.experiments.make_scenarios regenerates the committed scenarios/S1-S3.json."""

import json
import math
from pathlib import Path

import pytest

from rangeguard.experiments import make_scenarios

COMMITTED = Path(__file__).resolve().parents[2] / "scenarios"
RTOL = ATOL = 1e-12


def assert_json_equal(got, want, path="$"):
    """Same structure, key order, strings and nulls; numbers equal to RTOL/ATOL."""
    if isinstance(want, dict):
        assert isinstance(got, dict), f"{path}: expected an object, got {type(got).__name__}"
        assert list(got) == list(want), f"{path}: keys {list(got)} != {list(want)}"
        for k in want:
            assert_json_equal(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list), f"{path}: expected an array, got {type(got).__name__}"
        assert len(got) == len(want), f"{path}: length {len(got)} != {len(want)}"
        for i, (g, w) in enumerate(zip(got, want)):
            assert_json_equal(g, w, f"{path}[{i}]")
    elif isinstance(want, bool) or want is None or isinstance(want, str):
        assert got == want and type(got) is type(want), f"{path}: {got!r} != {want!r}"
    elif isinstance(want, (int, float)):
        assert isinstance(got, (int, float)) and not isinstance(got, bool), f"{path}: {got!r} is not a number"
        assert math.isclose(got, want, rel_tol=RTOL, abs_tol=ATOL), f"{path}: {got!r} != {want!r}"
    else:  # pragma: no cover - json.load yields only the types above
        raise TypeError(f"{path}: unexpected type {type(want).__name__}")


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("scenarios")
    assert make_scenarios.main(["--out", str(out), "--quiet"]) == 0
    return out


@pytest.mark.parametrize("name", ["S1", "S2", "S3"])
def test_regenerated_scenario_equals_committed_file(regenerated, name):
    with open(regenerated / f"{name}.json") as fh:
        got = json.load(fh)
    with open(COMMITTED / f"{name}.json") as fh:
        want = json.load(fh)
    assert_json_equal(got, want)


def test_only_s1_to_s3_are_written(regenerated):
    assert sorted(p.name for p in regenerated.iterdir()) == ["S1.json", "S2.json", "S3.json"]


def test_s3_walls_follow_the_no_wall_prerun_rule(regenerated):
    """S3's link-4 wall sits at 40% of the pre-run's largest +x displacement of link 4."""
    import numpy as np

    with open(regenerated / "S3.json") as fh:
        s3 = json.load(fh)
    robot = make_scenarios._robot()
    for traj in s3["trajectories"]:
        (wall,) = [b for b in traj["barriers"] if b["name"] == "link4_wall"]
        assert wall["normal"] == [-1.0, 0.0, 0.0] and wall["task"] == "link4"
        p4 = robot.frame_position(np.array(traj["q0"]), "panda_link4")
        dx = make_scenarios.link4_max_x_displacement(robot, traj["name"])
        assert dx > 0.01  # the unconstrained elbow really moves toward +x
        distance = -p4[0] - wall["d"]  # h(p4(q0)) = nᵀp4 − d
        assert distance == pytest.approx(0.4 * dx, abs=1e-4)  # d is rounded to 0.1 mm


def test_comparison_detects_differences():
    want = {"a": [1.0, 0.0, "x"], "b": None}
    assert_json_equal({"a": [1.0 + 1e-15, 0, "x"], "b": None}, want)
    for bad in ({"a": [1.0 + 1e-9, 0.0, "x"], "b": None}, {"a": [1.0, 0.0, "y"], "b": None}, {"b": None, "a": [1.0, 0.0, "x"]}, {"a": [1.0, 0.0], "b": None}):
        with pytest.raises(AssertionError):
            assert_json_equal(bad, want)
