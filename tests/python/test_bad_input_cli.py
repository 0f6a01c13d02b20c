"""Bad input on the command line and in scenario files (docs/scenario_format.md), including values
that lie (finite-looking input that is not what it claims to be).

Every case runs the real CLI in a subprocess (``python -m rangeguard.cli``, what the ``rangeguard``
script calls) the way a person would, and checks the exit code and that stderr is one line
``rangeguard <command>: ...`` without a Python traceback. Runs are the smallest that still reach
the code under test: one trajectory, the kinematic simulator, a few steps, no examples, Table II or
benchmark, no figures.
"""

from __future__ import annotations

import copy
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rangeguard.scenarios import ScenarioError, check_name, load_scenario

# the smallest reproduce run: S2/T1 has a wall, so the barrier paths are exercised
QUICK = ["--skip-examples", "--skip-table2", "--skip-bench", "--simulator", "kinematic", "--steps", "5", "--quiet",
         "--no-figures", "--trajectories", "T1"]


def _env():
    env = dict(os.environ)
    env.pop("RANGEGUARD_SCENARIOS", None)
    env.pop("RANGEGUARD_TRACEBACK", None)
    return env


def run_cli(*args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "rangeguard.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=_env(), timeout=timeout)


def assert_one_line_error(res, *words, code=2):
    """Non-zero exit ``code``, stderr exactly one line 'rangeguard <cmd>: ...' naming ``words``, no traceback
    (besides one-line 'rangeguard <cmd>: warning: ...' lines, e.g. S1-S3's explicit unlimited joint velocities)."""
    err = res.stderr
    assert "Traceback" not in err, err
    warned = [ln for ln in err.splitlines() if ": warning: " in ln]
    assert all(ln.startswith("rangeguard ") for ln in warned), err
    lines = [ln for ln in err.splitlines() if ln.strip() and ": warning: " not in ln]
    assert len(lines) == 1, err
    assert lines[0].startswith("rangeguard"), lines[0]
    assert res.returncode == code, (res.returncode, err)
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def s2_raw():
    return json.loads(Path(load_scenario("S2").path).read_text())


@pytest.fixture
def scenario_file(tmp_path, s2_raw):
    """write(edit) -> path of a copy of S2.json changed by edit(d) (d is the parsed JSON)."""

    def write(edit, name="bad.json"):
        d = copy.deepcopy(s2_raw)
        edit(d)
        p = tmp_path / name
        p.write_text(json.dumps(d))
        return p

    return write


def reproduce_file(path, tmp_path, *extra):
    return run_cli("reproduce", "--scenarios", path, *QUICK, "--out", tmp_path / "results", *extra, cwd=tmp_path)


def assert_rejected_at_load(res, tmp_path, *words):
    line = assert_one_line_error(res, "rangeguard reproduce: error:", *words)
    assert not (tmp_path / "results").exists(), "a rejected run left an output folder"  # nothing was written
    return line


# ---------------------------------------------------------------------- output folder
def test_unwritable_out_is_one_line_error(tmp_path):
    res = run_cli("example2", "--out", "/proc/x", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard example2: error:", "/proc/x")
    res = run_cli("reproduce", *QUICK, "--out", "/proc/x", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard reproduce: error:", "/proc/x")


def test_out_that_is_a_file_is_one_line_error(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    res = run_cli("table2", "--samples", "2", "--no-plot", "--out", f, cwd=tmp_path)
    assert_one_line_error(res, "rangeguard table2: error:", "not a folder")


# ---------------------------------------------------------------------- scenario files: rejected at load time
def test_missing_robot_urdf(scenario_file, tmp_path):
    p = scenario_file(lambda d: d["robot"].pop("urdf"))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "robot", "urdf")


def test_urdf_path_that_does_not_exist(scenario_file, tmp_path):
    p = scenario_file(lambda d: d["robot"].update(urdf=str(tmp_path / "nowhere" / "arm.urdf")))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "robot.urdf", "not found")


def test_malformed_urdf_is_one_line_error_with_urdfdoms_reason(scenario_file, tmp_path):
    # A joint whose child link does not exist: urdfdom logs why before the parser throws. The reason
    # is in the one error line; nothing else reaches stderr.
    urdf = tmp_path / "broken.urdf"
    urdf.write_text('<robot name="broken"><link name="base"/>'
                    '<joint name="j1" type="revolute"><parent link="base"/><child link="missing"/>'
                    '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    p = scenario_file(lambda d: d["robot"].update(urdf=str(urdf)))
    line = assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "broken.urdf", "could not be parsed")
    assert "urdfdom:" in line and "missing" in line, line


def test_kappa_given_as_a_string(scenario_file, tmp_path):
    p = scenario_file(lambda d: d["trajectories"][0]["barriers"][0].update(kappa="20"))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "kappa", "must be a number", "'20'")


def test_period_zero(scenario_file, tmp_path):
    p = scenario_file(lambda d: d["trajectories"][0]["targets"]["ee"]["position"].update(period=0))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "period", "> 0")


@pytest.mark.parametrize("normal", [[1.0, 0.0], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
def test_halfspace_normal_of_wrong_size(scenario_file, tmp_path, normal):
    p = scenario_file(lambda d: d["trajectories"][0]["barriers"][0].update(normal=normal))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "normal", "must have 3 entries", f"got {len(normal)}")


def test_sphere_centre_with_two_entries(scenario_file, tmp_path):
    sphere = {"type": "sphere", "task": "ee", "center": [0.5, 0.0], "radius": 0.1, "kappa": 5.0, "name": "ball"}
    p = scenario_file(lambda d: d["trajectories"][0].update(barriers=[sphere]))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "center", "must have 3 entries", "got 2")


def test_negative_gain(scenario_file, tmp_path):
    p = scenario_file(lambda d: d["gains"]["ee"].update(position=-2.0))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "gains.ee.position", ">= 0")


def test_negative_saturation(scenario_file, tmp_path):
    p = scenario_file(lambda d: d["saturation"]["ee"].update(orientation=-0.6))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "saturation.ee.orientation", "> 0")


@pytest.mark.parametrize("gain", ["NaN", float("nan")])
def test_nan_gain_is_rejected(scenario_file, tmp_path, gain):
    # a NaN gain must not make every step InvalidInput while Table III says 0.00 %
    p = scenario_file(lambda d: d["gains"]["ee"].update(position=gain))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "gains.ee.position")


def test_duration_shorter_than_dt(scenario_file, tmp_path):
    p = scenario_file(lambda d: d.update(duration=0.001))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "duration", "dt")


def test_duplicate_trajectory_names(scenario_file, tmp_path):
    p = scenario_file(lambda d: d["trajectories"][1].update(name="T1"))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "duplicate", "'T1'")


def test_duplicate_scenario_names(scenario_file, tmp_path):
    same_name = scenario_file(lambda d: None, name="copy_of_s2.json")  # a second file whose "name" is also S2
    res = run_cli("reproduce", "--scenarios", f"S2,{same_name}", *QUICK, "--out", tmp_path / "results", cwd=tmp_path)
    assert_rejected_at_load(res, tmp_path, "S2", "more than once")
    res = run_cli("reproduce", "--scenarios", "S2,S2", *QUICK, "--out", tmp_path / "results", cwd=tmp_path)
    assert_rejected_at_load(res, tmp_path, "duplicate", "S2")


def test_scenario_name_cannot_leave_the_results_folder(scenario_file, tmp_path):
    p = scenario_file(lambda d: d.update(name="../../evil"))
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    res = run_cli("reproduce", "--scenarios", p, *QUICK, "--out", work / "results", cwd=work)
    assert_one_line_error(res, "rangeguard reproduce: error:", "'../../evil'", "not a valid name")
    written = [f for f in tmp_path.rglob("*") if f.is_file() and f != p]
    assert written == [], written


def test_trajectory_name_cannot_leave_the_results_folder(scenario_file, tmp_path):
    p = scenario_file(lambda d: d["trajectories"][0].update(name="../T1"))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "not a valid name")


def test_name_rules():
    for good in ("S1", "T1", "ee_wall", "run-2", "0", "x" * 64):
        assert check_name(good, "name") == good
    for bad in ("", ".", "..", "../../evil", "a/b", "a\\b", "a b", "-x", "_x", ".hidden", "x" * 65, "é", 3, None):
        with pytest.raises(ScenarioError, match="not a valid name"):
            check_name(bad, "name")


def test_empty_trajectory_list(scenario_file, tmp_path):
    p = scenario_file(lambda d: d.update(trajectories=[]))
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "trajectories", "at least one")


def test_bad_json_is_one_line_error(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{"name": "S9", ')
    assert_rejected_at_load(reproduce_file(p, tmp_path), tmp_path, "not valid JSON")


# ---------------------------------------------------------------------- command-line options
def test_unknown_trajectory(tmp_path):
    res = run_cli("reproduce", "--scenarios", "S2", *QUICK[:-1], "T9", "--out", tmp_path / "results", cwd=tmp_path)
    assert_rejected_at_load(res, tmp_path, "T9", "not found")


def test_empty_scenario_list(tmp_path):
    res = run_cli("reproduce", "--scenarios", "", *QUICK, "--out", tmp_path / "results", cwd=tmp_path)
    assert_rejected_at_load(res, tmp_path, "--scenarios", "at least one")


def test_table2_samples_zero(tmp_path):
    res = run_cli("table2", "--samples", "0", "--no-plot", "--out", tmp_path / "results", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard table2: error:", "--samples", ">= 1")
    assert not (tmp_path / "results").exists()


def test_table2_stride_zero(tmp_path):
    res = run_cli("table2", "--stride", "0", "--samples", "2", "--no-plot", "--out", tmp_path / "results", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard table2: error:", "--stride", ">= 1")
    assert not (tmp_path / "results").exists()


def test_bench_steps_zero(tmp_path):
    res = run_cli("bench", "--steps", "0", "--no-cpp", "--out", tmp_path / "results", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard bench: error:", "--steps", ">= 1")
    assert not (tmp_path / "results").exists()


def test_bench_negative_qdot_limit(tmp_path):
    res = run_cli("bench", "--qdot-limit", "-1", "--steps", "2", "--no-cpp", "--out", tmp_path / "results", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard bench: error:", "--qdot-limit", ">= 0")
    assert not (tmp_path / "results").exists()


def test_reproduce_steps_zero(tmp_path):
    res = run_cli("reproduce", *QUICK, "--steps", "0", "--out", tmp_path / "results", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard reproduce: error:", "--steps", ">= 1")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_example2_non_finite_delta_is_not_safe(tmp_path, value):
    # used to exit 0 and print "safe" (yes) for every kappa
    res = run_cli("example2", f"--delta={value}", "--out", tmp_path / "results", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard example2: error:", "--delta", "finite")
    assert "yes" not in res.stdout and "safe" not in res.stdout


@pytest.mark.parametrize("option,value", [("--dt", "0"), ("--dt", "nan"), ("--radius", "-1"), ("--steps", "0"),
                                          ("--kappa", "nan"), ("--kappa", "-5")])
def test_example2_other_bad_numbers(tmp_path, option, value):
    res = run_cli("example2", f"{option}={value}", "--out", tmp_path / "results", cwd=tmp_path)
    assert_one_line_error(res, "rangeguard example2: error:", option)


def test_example2_failed_steps_are_not_safe(tmp_path):
    # a radius the filter cannot use: either refused when the barrier is built (exit 2), or every
    # step fails (exit 1). Never "safe", never exit 0.
    res = run_cli("example2", "--radius", "1e200", "--kappa", "1", "--steps", "3", "--out", tmp_path / "results",
                  cwd=tmp_path)
    assert res.returncode in (1, 2), (res.returncode, res.stdout, res.stderr)
    assert_one_line_error(res, "rangeguard example2", code=res.returncode)
    if res.returncode == 1:
        assert "failed" in res.stderr and "FAILED" in res.stdout and " yes" not in res.stdout
        data = json.loads((tmp_path / "results" / "example2.json").read_text())
        assert all(r["failed_steps"] == 3 and r["safe"] is False for r in data["runs"])


def test_good_example2_still_exits_zero(tmp_path):
    res = run_cli("example2", "--kappa", "1,40", "--steps", "10", "--json", "--out", tmp_path / "results", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    runs = json.loads(res.stdout)["runs"]
    assert [r["failed_steps"] for r in runs] == [0, 0]
    assert (tmp_path / "results" / "example2.png").is_file()


# ---------------------------------------------------------------------- failed steps count as failures
_PATCH_NAN_TARGET = """
import sys, rangeguard.scenarios as sc
from rangeguard import cli
orig = sc.Scenario.from_dict.__func__
def patched(cls, *a, **k):
    s = orig(cls, *a, **k)
    for t in s.trajectories:  # a NaN desired position: the controller step refuses it, every step fails
        t.targets["ee"]["position"]["center"] = [float("nan")] * 3
    return s
sc.Scenario.from_dict = classmethod(patched)
sys.exit(cli.main(sys.argv[1:]))
"""


def test_failed_steps_are_violations_in_table3_and_report(tmp_path):
    # The loader refuses a NaN target (and the controller a NaN gain) now; this patches one in after
    # loading to check that the statistics themselves never call a failed step safe (a
    # run of failed steps must not read 0.00 % / min h +0.000).
    out = tmp_path / "results"
    res = subprocess.run([sys.executable, "-c", _PATCH_NAN_TARGET, "reproduce", "--scenarios", "S2", *QUICK,
                          "--method", "proposed", "--out", str(out)], capture_output=True, text=True, cwd=tmp_path,
                         env=_env(), timeout=300)
    line = assert_one_line_error(res, "rangeguard reproduce:", "5 filter steps failed", code=1)
    assert "S2/T1/proposed/kinematic" in line
    (row,) = list(csv.DictReader(open(out / "table3.csv")))
    assert float(row["violation_rate"]) == 1.0 and int(row["failures"]) == 5 and row["runs_violating"] == "1"
    (run,) = list(csv.DictReader(open(out / "runs.csv")))
    assert float(run["violation_rate"]) == 1.0 and float(run["violation_rate_tol"]) == 1.0
    report = (out / "report.md").read_text()
    assert "5 filter steps FAILED" in report and "5/5 FAILED" in report and "100.00%" in report
    assert "| yes |" not in report.split("## Claims")[1].split("##")[1]  # the 0.00 % claim is not held
    statuses = [int(r["status"]) for r in csv.DictReader(open(out / "runs" / "kinematic" / "S2_T1_proposed.csv"))]
    assert len(statuses) == 5 and all(s < 0 for s in statuses)
    assert not (out / "incomplete-run").exists()  # the results themselves are complete


# ---------------------------------------------------------------------- results folders
def _snapshot(folder: Path):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and "incomplete-run" not in p.parts}


def test_rerun_replaces_the_previous_run_without_stale_files(tmp_path):
    out = tmp_path / "results"
    res = run_cli("reproduce", "--scenarios", "S2", *QUICK[:4], "all", *QUICK[5:], "--out", out, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (out / "table3_all_simulators.csv").is_file() and (out / "runs" / "pybullet").is_dir()
    (out / "notes.txt").write_text("my own notes")  # not written by reproduce: must survive
    res = run_cli("reproduce", "--scenarios", "S2", *QUICK, "--method", "proposed", "--out", out, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert not (out / "table3_all_simulators.csv").exists() and not (out / "runs" / "pybullet").exists()
    assert sorted(p.name for p in (out / "runs" / "kinematic").iterdir()) == ["S2_T1_proposed.csv"]
    assert (out / "notes.txt").read_text() == "my own notes"
    assert not (out / "incomplete-run").exists() and not (out / "INCOMPLETE").exists()
    report = (out / "report.md").read_text()
    assert "INCOMPLETE" not in report and "baseline" not in report.split("## Table III")[1].split("## Claims")[0]


def test_ctrl_c_exits_130_and_leaves_old_results_untouched(tmp_path):
    out = tmp_path / "results"
    res = run_cli("reproduce", "--scenarios", "S2", *QUICK, "--out", out, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    before = _snapshot(out)
    assert "report.md" in before and "runs/kinematic/S2_T1_baseline.csv" in before

    long_run = ["reproduce", "--scenarios", "S2", *QUICK[:6], "100000", *QUICK[7:], "--out", str(out)]
    p = subprocess.Popen([sys.executable, "-m", "rangeguard.cli", *long_run], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=_env(),
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # as in a terminal
    marker = out / "incomplete-run" / "INCOMPLETE"
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            try:
                if json.loads(marker.read_text())["pid"] == p.pid:
                    break
            except (OSError, ValueError, KeyError):
                pass
            assert p.poll() is None, p.communicate()
            time.sleep(0.05)
        else:
            pytest.fail("the run never started its staging folder")
        time.sleep(1.5)  # inside the first closed-loop run (100000 steps take ~50 s)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    res = subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)
    line = assert_one_line_error(res, "rangeguard reproduce:", "interrupted", "incomplete-run", code=130)
    assert str(out) in line
    # the previous complete results are exactly as they were: nothing mixed in, nothing replaced
    assert _snapshot(out) == before
    # the partial run is in the staging folder, clearly marked
    state = json.loads(marker.read_text())
    assert state["state"] == "abandoned" and "interrupted" in state["reason"]
    assert (out / "incomplete-run" / "report.md").read_text().startswith("# INCOMPLETE")
    # the next complete run replaces the leftovers
    res = run_cli("reproduce", "--scenarios", "S2", *QUICK, "--out", out, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert not (out / "incomplete-run").exists() and not (out / "INCOMPLETE").exists()


def test_second_run_into_a_folder_being_written_is_refused(tmp_path):
    out = tmp_path / "results"
    staging = out / "incomplete-run"
    staging.mkdir(parents=True)
    (staging / "INCOMPLETE").write_text(json.dumps({"state": "running", "pid": os.getpid()}))  # a live process
    res = run_cli("reproduce", "--scenarios", "S2", *QUICK, "--out", out, cwd=tmp_path)
    assert_one_line_error(res, "rangeguard reproduce: error:", "another run", str(os.getpid()))
    assert json.loads((staging / "INCOMPLETE").read_text())["pid"] == os.getpid()  # left alone
    (staging / "INCOMPLETE").write_text(json.dumps({"state": "running", "pid": 2**22 + 12345}))  # no such process
    res = run_cli("reproduce", "--scenarios", "S2", *QUICK, "--out", out, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert not staging.exists() and (out / "report.md").is_file()
