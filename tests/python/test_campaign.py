"""``rangeguard campaign`` (docs/campaign.md): random closed-loop scenarios on both simulators, worker-count
independence, worst cases that ``rangeguard reproduce --scenarios`` re-runs, bad options, and the Ray path
against a local Ray instance. Runs are short (0.1-0.3 s of simulated time at Δt = 5 ms)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rangeguard.cli import main
from rangeguard.experiments.campaign import CONFIGURATION_KINDS, ROBOTS, configuration_kind, random_scenario, run_one
from rangeguard.robot import RobotModel
from rangeguard.scenarios import Scenario


def _read_runs(path: Path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _without_time(rows):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


def _campaign(out: Path, *extra) -> int:
    return main(["campaign", "--out", str(out), "--quiet", *map(str, extra)])


def test_random_scenarios_are_valid_and_varied():
    """Every generated scenario passes the loader's checks; both arms, locked joints, both barrier kinds,
    rate limits and the elbow task all occur; every barrier starts satisfied and every end-effector wall
    has the whole target behind it."""
    robots = {k: RobotModel(v["urdf"], joints=v["joints"], fixed_joint_positions=v["fixed_joint_positions"])
              for k, v in ROBOTS.items()}
    seen = {"arm": set(), "locked": set(), "barrier": set(), "qlim": set(), "tasks": set(), "config": set()}
    for i in range(60):
        d = random_scenario(3, i, unlimited=0.3, urdf_limits=0.3)
        assert d == random_scenario(3, i, unlimited=0.3, urdf_limits=0.3)  # a function of (seed, index) only
        sc = Scenario.from_dict(json.loads(json.dumps(d)))
        arm = next(k for k, v in ROBOTS.items() if v["urdf"] == d["robot"]["urdf"])
        seen["arm"].add(arm)
        seen["locked"].add(len(sc.locked_joints))
        seen["qlim"].add(sc.velocity_limits)
        seen["tasks"].add(len(sc.tasks))
        tr = d["trajectories"][0]
        q0 = np.array(tr["q0"])
        frames = {t["name"]: t["frame"] for t in d["tasks"]}
        for b in tr["barriers"]:
            seen["barrier"].add(b["type"])
            p = robots[arm].frame_position(q0, frames[b["task"]])
            if b["type"] == "halfspace":
                n = np.array(b["normal"])
                assert n @ p - b["d"] > 0
                pos = tr["targets"][b["task"]]["position"]
                if b["task"] == "ee":
                    c = np.array(pos.get("point", pos.get("center")))
                    assert n @ c - b["d"] < 0  # the target is behind the wall
            else:
                assert np.linalg.norm(p - np.array(b["center"])) > b["radius"]
        _check_configuration_barriers_at_q0(robots[arm], d, seen["config"])
    assert seen["config"] == {"joint_limits", "halfspace", "box", "sphere", "pair"}
    assert seen["arm"] == {"panda", "iiwa"}
    assert seen["locked"] == {0, 1, 2}
    assert seen["barrier"] == {"halfspace", "sphere"}
    assert seen["qlim"] == {"custom", "urdf", "unlimited"} and seen["tasks"] == {1, 2}
    assert not random_scenario(3, 0, configuration=False)["configuration_barriers"]


def _box_distance(p, centre, half, rotvec):
    """Signed distance from p to a box, by its closed form in the box axes (rotation by Rodrigues)."""
    th = np.linalg.norm(rotvec)
    R = np.eye(3)
    if th > 0:
        k = np.asarray(rotvec) / th
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    local = R.T @ (np.asarray(p) - centre)
    q = np.abs(local) - half
    return np.linalg.norm(np.maximum(q, 0)) + min(np.max(q), 0.0)


def _check_configuration_barriers_at_q0(robot, d, seen):
    """Every configuration barrier of a campaign scenario starts with h > 0 (recomputed here from the
    frame positions and the URDF limits, not with the C++ barriers), and not far away (the run can reach it)."""
    q0 = np.array(d["trajectories"][0]["q0"])
    sph = {s["name"]: (robot.frame_position(q0, s["frame"]) + np.asarray(s.get("offset", [0, 0, 0])), s["radius"])
           for s in d["link_spheres"]}
    used, closest = set(), {}
    active = [j for j, name in enumerate(d["robot"]["joints"]) if name not in d["locked_joints"]]
    for b in d["configuration_barriers"]:
        seen.add(b["type"])
        if b["type"] == "joint_limits":
            qa = q0[active]
            lo, hi = np.asarray(robot.lower_limits)[active], np.asarray(robot.upper_limits)[active]
            h = min(np.min(qa - lo - b["margin"]), np.min(hi - b["margin"] - qa))
        elif b["type"] == "pair":
            (pa, ra), (pb, rb) = sph[b["spheres"][0]], sph[b["spheres"][1]]
            h = np.linalg.norm(pa - pb) - ra - rb
            used |= set(b["spheres"])
        else:
            p, r = sph[b["sphere"]]
            used.add(b["sphere"])
            if b["type"] == "sphere":
                h = np.linalg.norm(p - b["center"]) - b["radius"] - r
            elif b["type"] == "halfspace":
                n = np.asarray(b["normal"], float)
                h = n @ p / np.linalg.norm(n) - b["d"] - r
            else:
                h = _box_distance(p, np.asarray(b["center"]), np.asarray(b["half_extents"]), np.asarray(b["rotvec"])) - r
        assert h > 1e-4, (d["name"], b, h)
        closest[b["type"]] = min(h, closest.get(b["type"], np.inf))
    assert all(h < 0.15 for h in closest.values()), (d["name"], closest)
    assert used == set(sph)  # no unused link sphere

def test_campaign_both_simulators(tmp_path):
    out = tmp_path / "c"
    rc = _campaign(out, "--runs", 3, "--duration", 0.3, "--workers", 1, "--worst", 2)
    assert rc in (0, 1)
    assert not (out / "incomplete-run").exists() and not (out / "INCOMPLETE").exists()
    for f in ("campaign.md", "campaign.json", "runs.csv", "campaign.png"):
        assert (out / f).is_file(), f
    rows = _read_runs(out / "runs.csv")
    assert len(rows) == 3 * 2 * 3
    assert {(r["simulator"], r["method"]) for r in rows} == {(s, m) for s in ("kinematic", "pybullet")
                                                            for m in ("baseline", "proposed", "strict")}
    assert all(int(r["steps"]) == 60 for r in rows)
    data = json.loads((out / "campaign.json").read_text())
    assert len(data["summary"]) == 6
    for s in data["summary"]:
        assert s["runs"] == 3
        assert set(s) >= {"neg_steps", "persistent_steps", "failed_steps", "worst_h", "tracking_rms_mean"}
    prop = [s for s in data["summary"] if s["method"] == "proposed"]
    assert all(s["persistent_steps"] == 0 and s["failed_steps"] == 0 for s in prop)
    assert rc == 0
    assert data["timing"]["closed_loop_runs"] == 18 and data["timing"]["runs_per_s_per_core"] > 0
    worst = sorted((out / "worst").glob("*.json"))
    assert 1 <= len(worst) <= 3
    text = (out / "campaign.md").read_text()
    assert "persistent" in text and "worst/" in text and "runs/s per core" in text


def test_deterministic_across_worker_counts(tmp_path):
    a, b = tmp_path / "w1", tmp_path / "w2"
    args = ["--runs", 5, "--duration", 0.15, "--simulator", "kinematic", "--seed", 7]
    assert _campaign(a, *args, "--workers", 1) in (0, 1)
    assert _campaign(b, *args, "--workers", 2) in (0, 1)
    ra, rb = _read_runs(a / "runs.csv"), _read_runs(b / "runs.csv")
    assert len(ra) == 15 and _without_time(ra) == _without_time(rb)
    assert sorted(p.name for p in (a / "worst").iterdir()) == sorted(p.name for p in (b / "worst").iterdir())
    for p in (a / "worst").iterdir():
        assert p.read_text() == (b / "worst" / p.name).read_text()


def test_worst_case_reruns_through_reproduce(tmp_path):
    """A worst-case file is a scenario that ``rangeguard reproduce --scenarios`` runs, with the same result."""
    out = tmp_path / "c"
    assert _campaign(out, "--runs", 4, "--duration", 0.3, "--simulator", "kinematic", "--workers", 1,
                     "--worst", 1, "--seed", 11) in (0, 1)
    rows = _read_runs(out / "runs.csv")
    files = sorted((out / "worst").glob("*.json"))
    assert files
    with_config = [f for f in files if json.loads(f.read_text())["configuration_barriers"]]
    assert with_config  # a worst case with configuration barriers (joint limits, link spheres) re-runs too
    for f in files:
        name = f.stem
        rep = tmp_path / f"rep_{name}"
        res = subprocess.run([sys.executable, "-m", "rangeguard.cli", "reproduce", "--scenarios", str(f),
                              "--simulator", "kinematic", "--skip-examples", "--skip-table2", "--skip-bench",
                              "--no-figures", "--no-replays", "--quiet", "--out", str(rep)],
                             capture_output=True, text=True, timeout=300)
        assert res.returncode in (0, 1), res.stderr
        rr = {r["method"]: r for r in _read_runs(rep / "runs.csv")}
        for r in (r for r in rows if r["name"] == name):
            assert float(rr[r["method"]]["min_h"]) == pytest.approx(float(r["min_h"]), rel=1e-12, abs=1e-15)
            assert float(rr[r["method"]]["tracking_rms"]) == pytest.approx(float(r["tracking_rms"]), rel=1e-12)
            assert int(rr[r["method"]]["failures"]) == int(r["failed_steps"])
            # each configuration barrier's column of reproduce's per-step log (7 digits) against the campaign's
            # min h of its kind (which also includes the final state, so it can only be lower)
            d = json.loads(f.read_text())
            with open(rep / "runs" / "kinematic" / f"{name}_T1_{r['method']}.csv") as fh:
                steps = list(csv.DictReader(fh))
            for kind in CONFIGURATION_KINDS:
                cols = [f"h_{b['name']}" for b in d["configuration_barriers"] if configuration_kind(b) == kind]
                if not cols:
                    assert r[f"min_h_{kind}"] == "nan"
                    continue
                logged = min(float(s[c]) for s in steps for c in cols)
                assert float(r[f"min_h_{kind}"]) <= logged + 1e-6 * abs(logged) + 1e-12, (kind, r[f"min_h_{kind}"], logged)
                assert float(r[f"min_h_{kind}"]) >= float(r["min_h"])


def test_run_one_matches_campaign_rows():
    rows = run_one(5, 2, list(ROBOTS), 0.1, ["proposed"], ["kinematic"])
    assert len(rows) == 1 and rows[0]["steps"] == 20 and rows[0]["name"] == "C5-000002"


def _cli(*args):
    env = {k: v for k, v in os.environ.items() if k not in ("RANGEGUARD_TRACEBACK",)}
    return subprocess.run([sys.executable, "-m", "rangeguard.cli", "campaign", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=120)


@pytest.mark.parametrize("args,word", [
    (["--runs", "0"], "--runs"),
    (["--runs", "x"], "--runs"),
    (["--seed", "-1"], "--seed"),
    (["--duration", "0"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "0.001"], "--duration"),
    (["--workers", "0"], "--workers"),
    (["--worst", "-2"], "--worst"),
    (["--method", "bogus"], "bogus"),
    (["--method", "proposed,proposed"], "duplicate"),
    (["--robots", "ur5"], "ur5"),
    (["--unlimited", "1.5"], "--unlimited"),
    (["--urdf-limits", "-0.1"], "--urdf-limits"),
    (["--simulator", "mujoco"], "--simulator"),
    (["--ray", ""], "--ray"),
    (["--ray", "local", "--workers", "2"], "--workers"),
    (["--ray", "127.0.0.1:1"], "--ray"),
    (["--ray", "nonsense"], "--ray"),
])
def test_bad_options(tmp_path, args, word):
    out = tmp_path / "never"
    res = _cli("--out", out, "--quiet", *args)
    err = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, res.stderr
    assert len(err) == 1 and err[0].startswith("rangeguard campaign: error:") and "Traceback" not in res.stderr, res.stderr
    assert word in err[0], err[0]
    assert not out.exists()


def test_unwritable_out(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    res = _cli("--out", f / "sub", "--runs", 1, "--quiet")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_ray_local_instance(tmp_path):
    """The --ray path against a local Ray instance (2 CPUs): the same results as the local pool."""
    ray = pytest.importorskip("ray")
    args = ["--runs", 4, "--duration", 0.15, "--simulator", "kinematic", "--seed", 2]
    assert _campaign(tmp_path / "local", *args, "--workers", 1) in (0, 1)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert _campaign(tmp_path / "ray", *args, "--ray", "auto") in (0, 1)
        assert ray.is_initialized()  # an instance the caller started is left running
    finally:
        ray.shutdown()
    a, b = _read_runs(tmp_path / "local" / "runs.csv"), _read_runs(tmp_path / "ray" / "runs.csv")
    assert _without_time(a) == _without_time(b)
    data = json.loads((tmp_path / "ray" / "campaign.json").read_text())
    assert data["timing"]["backend"].startswith("Ray") and data["timing"]["cores"] == 2


def test_families_look_where_the_first_order_filter_is_weakest(tmp_path):
    """The families slide, parallel and inside: the first-order filter dips below walls in the first two,
    the strict method (the controller's default) never goes below 0 after a safe step, fails no step,
    gets out of every start inside a wall and tracks within 1.05x of the first-order filter."""
    out = tmp_path / "f"
    rc = _campaign(out, "--runs", 12, "--families", "slide,parallel,inside", "--simulator", "kinematic",
                   "--method", "proposed,strict", "--workers", 1, "--duration", 1.0)
    assert rc in (0, 1)
    rows = _read_runs(out / "runs.csv")
    assert {r["family"] for r in rows} == {"slide", "parallel", "inside"}
    first = [r for r in rows if r["method"] == "proposed" and r["family"] != "inside"]
    strict = [r for r in rows if r["method"] == "strict"]
    assert sum(int(r["neg_steps"]) for r in first) > 0, "the families no longer make the first-order filter dip"
    assert all(int(r["neg_steps_from_safe"]) == 0 and int(r["failed_steps"]) == 0 for r in strict)
    inside = [r for r in strict if r["family"] == "inside"]
    assert inside and all(r["safe_start"] == "False" and int(r["recovered_step"]) > 0 for r in inside)
    by = {(r["index"], r["method"]): float(r["tracking_rms"]) for r in rows}
    mean = lambda m: np.mean([v for (i, mm), v in by.items() if mm == m])  # noqa: E731
    assert mean("strict") <= 1.05 * mean("proposed")
    text = (out / "campaign.md").read_text()
    assert "family slide" in text and "Singularity damping" in text
    data = json.loads((out / "campaign.json").read_text())
    assert {s["family"] for s in data["summary"]} == {"all", "slide", "parallel", "inside"}


def test_unknown_family_is_refused(tmp_path):
    res = subprocess.run([sys.executable, "-m", "rangeguard.cli", "campaign", "--families", "random,bogus",
                          "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert res.returncode == 2 and "bogus" in res.stderr and len(res.stderr.strip().splitlines()) == 1
