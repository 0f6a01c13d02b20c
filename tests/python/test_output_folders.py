"""Output folders never lose a file rangeguard did not write (docs/scenario_format.md,
"Results folders").

A command writes only into a folder that is missing, empty, or rangeguard's own earlier output
(``.rangeguard-manifest.json``: every file it wrote, with its SHA-256). It replaces or deletes only
files listed there and unchanged since; anything else is refused with one line on stderr and exit
code 2 naming the file, and the folder is left exactly as it was. Every case runs the real CLI in
a subprocess with the smallest run that reaches the code under test.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MANIFEST = ".rangeguard-manifest.json"
# the smallest reproduce run (S2/T1, kinematic, 5 steps, nothing else)
QUICK = ["--scenarios", "S2", "--trajectories", "T1", "--simulator", "kinematic", "--steps", "5", "--skip-examples",
         "--skip-table2", "--skip-bench", "--no-figures", "--quiet"]
CAMPAIGN = ["--runs", "2", "--duration", "0.02", "--simulator", "kinematic", "--workers", "1", "--robots", "panda",
            "--worst", "1", "--quiet"]


def run_cli(*args, cwd=None, timeout=300):
    env = dict(os.environ)
    env.pop("RANGEGUARD_SCENARIOS", None)
    env.pop("RANGEGUARD_TRACEBACK", None)
    return subprocess.run([sys.executable, "-m", "rangeguard.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def ok(res):
    assert res.returncode == 0, res.stderr
    return res


def refused(res, *words):
    """Exit 2 and exactly one line 'rangeguard <cmd>: error: ...' naming ``words``, no traceback."""
    assert "Traceback" not in res.stderr, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and ": warning: " not in ln]
    assert len(lines) == 1, res.stderr
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert lines[0].startswith("rangeguard ") and ": error: " in lines[0], lines[0]
    for w in words:
        assert str(w) in lines[0], (w, lines[0])
    return lines[0]


def snapshot(folder: Path):
    """Every file and folder under ``folder`` with its bytes (None for folders)."""
    return {p.relative_to(folder).as_posix(): (None if p.is_dir() else p.read_bytes()) for p in sorted(folder.rglob("*"))}


def manifest(folder: Path):
    return json.loads((folder / MANIFEST).read_text())["files"]


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def assert_manifest_is_exact(folder: Path, user_files=()):
    """The manifest lists exactly the files the commands wrote (every other file is a user's), with their hashes."""
    files = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST}
    man = manifest(folder)
    assert set(man) == files - set(user_files), sorted(set(man) ^ (files - set(user_files)))
    for rel, e in man.items():
        assert e["sha256"] == sha(folder / rel), rel
        assert "also" not in e


# ---------------------------------------------------------------------- folders that are not rangeguard's
def test_out_at_a_source_folder_with_unrelated_files_is_refused(tmp_path):
    """`reproduce --out docs` in a clone deleted docs/bench.md and docs/table2.md."""
    docs = tmp_path / "docs"
    shutil.copytree(REPO / "docs", docs)
    before = snapshot(docs)
    assert "bench.md" in before and "table2.md" in before
    for cmd in (["reproduce", *QUICK], ["example2", "--steps", "5"], ["table2", "--samples", "2", "--no-plot"],
                ["campaign", *CAMPAIGN]):
        line = refused(run_cli(*cmd, "--out", docs, cwd=tmp_path), docs, "not empty", "choose another --out")
        assert line.startswith(f"rangeguard {cmd[0]}: error:")
        assert snapshot(docs) == before  # nothing written, nothing removed, no staging folder, no manifest


def test_a_folder_with_just_one_user_file_is_refused(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    (out / "table2.md").write_text("my table")
    refused(run_cli("table2", "--samples", "2", "--no-plot", "--out", out), out / "table2.md")
    refused(run_cli("reproduce", *QUICK, "--out", out), out / "table2.md")
    assert snapshot(out) == {"table2.md": b"my table"}


def test_a_manifest_this_version_cannot_read_is_refused(tmp_path):
    """A folder written before manifests had file hashes (or with an edited manifest) is not known to be ours."""
    out = tmp_path / "results"
    out.mkdir()
    (out / MANIFEST).write_text(json.dumps({"command": "rangeguard reproduce", "entries": {"report.md": {}}}))
    (out / "report.md").write_text("mine")
    before = snapshot(out)
    refused(run_cli("reproduce", *QUICK, "--out", out), MANIFEST, "move the folder away")
    assert snapshot(out) == before


def test_a_staging_folder_without_marker_is_not_replaced(tmp_path):
    out = tmp_path / "results"
    (out / "incomplete-run").mkdir(parents=True)
    (out / "incomplete-run" / "mine.txt").write_text("mine")
    before = snapshot(out)
    refused(run_cli("reproduce", *QUICK, "--out", out), out / "incomplete-run")
    assert snapshot(out) == before


# ---------------------------------------------------------------------- rangeguard's own folder
def test_clean_second_run_replaces_the_first(tmp_path):
    out = tmp_path / "results"
    ok(run_cli("reproduce", *QUICK, "--out", out))
    assert_manifest_is_exact(out)
    first = manifest(out)
    assert {"report.md", "runs.csv", "runs/kinematic/S2_T1_baseline.csv"} <= set(first)
    assert all(e["command"] == "rangeguard reproduce" for e in first.values())
    ok(run_cli("reproduce", *QUICK, "--method", "proposed", "--out", out))
    assert_manifest_is_exact(out)
    assert not (out / "runs" / "kinematic" / "S2_T1_baseline.csv").exists()  # the previous run's, removed
    assert (out / "runs" / "kinematic" / "S2_T1_proposed.csv").is_file()
    assert not (out / "incomplete-run").exists() and not (out / "INCOMPLETE").exists()
    assert "baseline" not in (out / "runs.csv").read_text()


def test_user_files_inside_output_subfolders_survive(tmp_path):
    """runs/mine/log.txt, replays/talk.html and worst/notes.txt: whole subfolders used to be replaced."""
    out = tmp_path / "results"
    ok(run_cli("reproduce", *QUICK, "--out", out))  # with replays
    assert (out / "replays" / "kinematic" / "S2_T1.html").is_file()
    mine = {"runs/mine/log.txt": "my log", "runs/kinematic/notes.txt": "notes", "replays/talk.html": "<p>talk</p>",
            "replays/kinematic/talk.html": "<p>talk 2</p>", "notes.txt": "top-level notes"}
    for rel, text in mine.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)
    ok(run_cli("reproduce", *QUICK, "--out", out))
    for rel, text in mine.items():
        assert (out / rel).read_text() == text, rel
    assert_manifest_is_exact(out, user_files=mine)
    # a run that no longer writes replays/ removes its own pages but not the talk
    ok(run_cli("reproduce", *QUICK, "--no-replays", "--out", out))
    assert not (out / "replays" / "kinematic" / "S2_T1.html").exists()
    for rel, text in mine.items():
        assert (out / rel).read_text() == text, rel
    assert_manifest_is_exact(out, user_files=mine)


def test_campaign_worst_folder_keeps_user_notes(tmp_path):
    out = tmp_path / "c"
    ok(run_cli("campaign", *CAMPAIGN, "--no-figures", "--out", out))
    worst = sorted(p.name for p in (out / "worst").iterdir())
    assert worst
    (out / "worst" / "notes.txt").write_text("why these are the worst")
    ok(run_cli("campaign", *CAMPAIGN, "--seed", "1", "--no-figures", "--out", out))
    assert (out / "worst" / "notes.txt").read_text() == "why these are the worst"
    assert_manifest_is_exact(out, user_files=["worst/notes.txt"])
    assert not (out / "report.md").exists()


@pytest.mark.parametrize("name", ["report.md", "runs.csv"])
def test_an_output_file_edited_by_the_user_is_not_overwritten(tmp_path, name):
    out = tmp_path / "results"
    ok(run_cli("reproduce", *QUICK, "--out", out))
    (out / name).write_text("edited by me")
    before = snapshot(out)
    refused(run_cli("reproduce", *QUICK, "--out", out), out / name, "changed after rangeguard reproduce wrote it",
            "move it away")
    assert snapshot(out) == before  # refused before any work: not even a staging folder


def test_campaign_png_edited_between_runs_is_kept(tmp_path):
    """StagedOutput.commit() used to delete the manifest before reading it, so an edited campaign.png
    that the next run (--no-figures) did not write was removed as stale."""
    out = tmp_path / "c"
    ok(run_cli("campaign", *CAMPAIGN, "--out", out))
    png = out / "campaign.png"
    png.write_bytes(png.read_bytes() + b"my annotation")
    before = snapshot(out)
    for extra in (["--no-figures"], []):
        refused(run_cli("campaign", *CAMPAIGN, *extra, "--out", out), png, "changed after rangeguard campaign wrote it")
        assert snapshot(out) == before


def test_a_stale_output_edited_by_the_user_is_kept(tmp_path):
    """A file the previous run wrote, this run does not, and the user changed: kept, and no longer rangeguard's."""
    out = tmp_path / "results"
    ok(run_cli("reproduce", *QUICK, "--method", "baseline,proposed", "--out", out))
    log = out / "runs" / "kinematic" / "S2_T1_baseline.csv"
    log.write_text(log.read_text() + "# my remark\n")
    ok(run_cli("reproduce", *QUICK, "--method", "proposed", "--out", out))
    assert log.read_text().endswith("# my remark\n")
    assert "runs/kinematic/S2_T1_baseline.csv" not in manifest(out)
    assert_manifest_is_exact(out, user_files=["runs/kinematic/S2_T1_baseline.csv"])
    # and a later run that writes it again refuses instead of overwriting it
    refused(run_cli("reproduce", *QUICK, "--out", out), log, "not written by rangeguard", "incomplete-run")
    assert log.read_text().endswith("# my remark\n")
    state = json.loads((out / "incomplete-run" / "INCOMPLETE").read_text())
    assert state["state"] == "complete, not moved" and "S2_T1_baseline.csv" in state["reason"]
    assert (out / "incomplete-run" / "runs" / "kinematic" / "S2_T1_baseline.csv").is_file()  # the run is not lost
    log.unlink()  # the user moves it away; the next run goes through and replaces the leftover staging folder
    ok(run_cli("reproduce", *QUICK, "--out", out))
    assert not (out / "incomplete-run").exists()
    assert_manifest_is_exact(out)


def test_a_user_file_where_the_run_needs_a_folder(tmp_path):
    out = tmp_path / "results"
    ok(run_cli("reproduce", *QUICK, "--no-replays", "--out", out))
    (out / "replays").write_text("a file of mine called replays")
    refused(run_cli("reproduce", *QUICK, "--out", out), out / "replays")  # refused before the run starts
    assert (out / "replays").read_text() == "a file of mine called replays"


# ---------------------------------------------------------------------- commands that write straight into --out
def test_direct_writers_record_exactly_what_they_write(tmp_path):
    out = tmp_path / "results"
    ok(run_cli("table2", "--samples", "2", "--out", out))
    ok(run_cli("singularity", "--runs", "1", "--steps", "2", "--skip-stress", "--out", out))
    ok(run_cli("example2", "--steps", "5", "--out", out))
    assert_manifest_is_exact(out)  # every file they wrote is listed: the declared names are complete
    assert {"table2.png", "table2.md", "singularity.json", "example2.png"} <= set(manifest(out))
    ok(run_cli("example2", "--steps", "6", "--out", out))  # its own earlier output: replaced
    assert json.loads((out / "example2.json").read_text())["steps"] == 6
    (out / "table2.md").write_text("edited")
    refused(run_cli("table2", "--samples", "2", "--out", out), out / "table2.md", "changed after rangeguard table2")
    assert (out / "table2.md").read_text() == "edited"


def test_commands_share_a_folder_and_nested_results_folders(tmp_path):
    """results/ is the default of most commands, results/campaign is campaign's: they get along."""
    out = tmp_path / "results"
    ok(run_cli("campaign", *CAMPAIGN, "--no-figures", "--out", out / "campaign"))
    ok(run_cli("example2", "--steps", "5", "--out", out))  # results/ holds only another results folder
    ok(run_cli("reproduce", *QUICK, "--out", out))
    ok(run_cli("reproduce", *QUICK, "--out", out))
    assert (out / "example2.png").is_file()  # reproduce (--skip-examples) leaves example2's files alone
    assert manifest(out)["example2.png"]["command"] == "rangeguard example2"
    assert (out / "campaign" / "campaign.md").is_file()
    assert not any(k.startswith("campaign/") for k in manifest(out))
