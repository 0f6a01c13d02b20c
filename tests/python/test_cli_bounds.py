"""Bounds and messages of the command line (docs/scenario_format.md): every case ends
in one line on stderr and the documented exit code (2 bad input, 130 interrupted), and the limits
are in --help (docs/scenario_format.md, "Limits of the command-line options")."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from rangeguard.scenarios import load_scenario

QUICK = ["--trajectories", "T1", "--simulator", "kinematic", "--steps", "5", "--skip-examples", "--skip-table2",
         "--skip-bench", "--no-figures", "--quiet"]


def _env():
    env = dict(os.environ)
    env.pop("RANGEGUARD_SCENARIOS", None)
    env.pop("RANGEGUARD_TRACEBACK", None)
    return env


def run_cli(*args, cwd=None, timeout=300, prelude=None):
    cmd = [sys.executable, "-m", "rangeguard.cli"] if prelude is None else [
        sys.executable, "-c", prelude + "\nimport sys\nfrom rangeguard import cli\nsys.exit(cli.main(sys.argv[1:]))"]
    return subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=_env(), timeout=timeout)


def one_line(res, *words, code=2):
    err = res.stderr
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip() and ": warning: " not in ln]
    assert len(lines) == 1, err
    assert lines[0].startswith("rangeguard"), lines[0]
    assert res.returncode == code, (res.returncode, err)
    for w in words:
        assert str(w) in lines[0], (w, lines[0])
    return lines[0]


# ---------------------------------------------------------------------- limits of the count options
@pytest.mark.parametrize("cmd,option,value,limit", [
    ("example2", "--steps", "100000000000", "100000"),
    ("reproduce", "--steps", "100000000000", "1000000"),
    ("bench", "--steps", "100000000000", "1000000"),
    ("bench", "--repeat", "1000000", "1000"),
    ("singularity", "--steps", "100000000000", "1000000"),
    ("singularity", "--runs", "1000000000", "100000"),
    ("table2", "--samples", "100000000000", "10000000"),
    ("campaign", "--runs", "1000000000", "1000000"),
    ("campaign", "--duration", "1e9", "5000"),
])
def test_count_options_have_a_documented_maximum(tmp_path, cmd, option, value, limit):
    res = run_cli(cmd, option, value, "--out", tmp_path / "o", cwd=tmp_path)
    one_line(res, f"rangeguard {cmd}: error:", option, f"at most {limit}")
    assert not (tmp_path / "o").exists()
    helptext = " ".join(run_cli(cmd, "--help").stdout.split())
    assert f"at most {limit}" in helptext


def test_runs_written_as_a_float_is_refused(tmp_path):
    one_line(run_cli("campaign", "--runs", "1e9", "--out", tmp_path / "o"), "--runs", "integer")


def test_workers_are_capped(tmp_path):
    cap = max(1, min(1024, 4 * (os.cpu_count() or 1)))
    one_line(run_cli("campaign", "--workers", "1000000", "--out", tmp_path / "o"), "--workers", f"at most {cap}")
    assert f"at most {cap}" in " ".join(run_cli("campaign", "--help").stdout.split())


def test_campaign_at_its_maximum_runs_does_not_preallocate(tmp_path):
    """--runs at the limit is accepted and starts at once (nothing per run is built before the first
    run: Ctrl-C a moment later stops it cleanly, with exit 130)."""
    _interrupt_campaign(tmp_path, ["--runs", "1000000", "--workers", "1"], wait=3.0)


def _interrupt_campaign(tmp_path, extra, wait):
    out = tmp_path / "c"
    p = subprocess.Popen([sys.executable, "-m", "rangeguard.cli", "campaign", *extra, "--simulator", "kinematic",
                          "--quiet", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=_env(), start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # as in a terminal
    marker = out / "incomplete-run" / "INCOMPLETE"
    try:
        deadline = time.time() + 120
        while not marker.exists():
            assert p.poll() is None, p.communicate()
            assert time.time() < deadline, "the campaign never started"
            time.sleep(0.05)
        time.sleep(wait)
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group: the workers too
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    res = subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)
    one_line(res, "rangeguard campaign:", "interrupted", "incomplete-run", code=130)
    state = json.loads(marker.read_text())
    assert state["state"] == "abandoned" and "interrupted" in state["reason"], state
    assert not (out / "campaign.md").exists()


def test_ctrl_c_in_a_two_worker_campaign_exits_130(tmp_path):
    """It gave exit 1 'internal error: AttributeError' (the pool's process list read after shutdown)."""
    _interrupt_campaign(tmp_path, ["--runs", "400", "--workers", "2"], wait=4.0)


# ---------------------------------------------------------------------- names and files
def test_scenario_named_with_a_page_placeholder(tmp_path):
    """A name containing __DATA__ gave 'too many values to unpack' (exit 2) after every run had finished."""
    d = json.loads(Path(load_scenario("S2").path).read_text())
    d["name"] = "X__DATA____THREE__"
    (tmp_path / "x.json").write_text(json.dumps(d))
    res = run_cli("reproduce", "--scenarios", tmp_path / "x.json", *QUICK, "--out", tmp_path / "r", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    page = tmp_path / "r" / "replays" / "kinematic" / "X__DATA____THREE___T1.html"
    assert page.is_file() and "<title>X__DATA____THREE__ / T1" in page.read_text()


def test_deeply_nested_scenario_json_is_one_line(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text('{"name": ' + "[" * 200000 + "]" * 200000 + "}")
    one_line(run_cli("reproduce", "--scenarios", deep, *QUICK, "--out", tmp_path / "r"), "nested too deeply", "deep.json")
    assert not (tmp_path / "r").exists()


@pytest.fixture(scope="module")
def s2_log(tmp_path_factory):
    from rangeguard.experiments.panda import run_trajectory, save_run_csv

    out = tmp_path_factory.mktemp("log")
    p = out / "runs" / "kinematic" / "S2_T1_proposed.csv"
    save_run_csv(run_trajectory(load_scenario("S2"), "T1", "proposed", "kinematic", steps=50), p)
    return p


def test_view_rrd_without_rerun_is_bad_input(s2_log, tmp_path):
    res = run_cli("view", s2_log, "-o", tmp_path / "a.html", "--rrd", tmp_path / "a.rrd",
                  prelude="import sys; sys.modules['rerun'] = None  # as if rerun-sdk were not installed")
    one_line(res, "rangeguard view: error:", "rerun")
    assert not (tmp_path / "a.html").exists()


def test_view_of_a_log_with_nan_q_names_file_and_column(s2_log, tmp_path):
    rows = list(csv.reader(open(s2_log, newline="")))
    rows[7][rows[0].index("q3")] = "nan"
    bad = tmp_path / "runs" / "kinematic" / "S2_T1_proposed.csv"
    bad.parent.mkdir(parents=True)
    with open(bad, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    one_line(run_cli("view", bad, "-o", tmp_path / "a.html"), "rangeguard view: error:", str(bad), "q3", "line 8")


def test_view_of_a_long_log_keeps_only_what_it_draws(s2_log, tmp_path):
    """Memory follows the page (frames and plot points), not the log: 60 000 steps here."""
    from rangeguard.replay import load_run, replay_data
    from rangeguard.replay.page import DEFAULT_MAX_FRAMES, MAX_PLOT_POINTS, load_runs

    rows = list(csv.reader(open(s2_log, newline="")))
    header, body = rows[0], rows[1:]
    it, ih = header.index("t"), header.index("h_ee_wall")
    n = 60000
    long = tmp_path / "runs" / "kinematic" / "S2_T1_proposed.csv"
    long.parent.mkdir(parents=True)
    with open(long, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for k in range(n):
            row = list(body[k % len(body)])
            row[it] = f"{k * 0.005:.4f}"
            if k == 43210:
                row[ih] = "-0.5"  # one deep violation between the plot's regular points
            w.writerow(row)
    tracemalloc.start()
    (run,) = load_runs([long], fps=30)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 15e6, f"{peak / 1e6:.1f} MB to read a {long.stat().st_size / 1e6:.0f} MB log"
    assert len(run.t) <= DEFAULT_MAX_FRAMES + MAX_PLOT_POINTS + 2
    data = replay_data([run], fps=30)
    assert len(data["frame_times"]) <= DEFAULT_MAX_FRAMES
    assert all(len(np.frombuffer(__import__("base64").b64decode(s["t"]), "<f4")) <= len(run.t)
               for p in data["plots"] for s in p["series"])
    # the same page as from the whole log: frames, and the statistics of every step
    full = replay_data([load_run(long)], fps=30)
    assert data["frame_times"] == full["frame_times"]
    assert data["runs"][0]["poses"] == full["runs"][0]["poses"]
    assert data["runs"][0]["metrics"] == pytest.approx(full["runs"][0]["metrics"])
    assert data["runs"][0]["metrics"]["min_h"] == -0.5
    h = np.frombuffer(__import__("base64").b64decode(data["plots"][0]["series"][0]["y"]), "<f4")
    assert h.min() == -0.5  # the plot shows the violation
