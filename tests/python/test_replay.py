"""3-D replays (rangeguard.replay, ``rangeguard view``): meshes, poses, the page's content, and the
page as a person sees it in headless Chromium (software WebGL).

The browser test needs Debian's ``chromium`` (scripts/run-tests installs it); without it that test
is skipped and says so. Its screenshots go to ``$RANGEGUARD_TEST_RESULTS/test_replay/`` (default
``build/test-results/test_replay/`` in the repository, outside any results folder).
"""

from __future__ import annotations

import base64
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from rangeguard.experiments.panda import run_trajectory, save_run_csv
from rangeguard.replay import load_run, replay_data, write_replay
from rangeguard.replay.meshes import Mesh, decimate, encode_mesh, load_mesh, urdf_visuals
from rangeguard.scenarios import load_scenario

from headless_chromium import chromium_path, run_chromium  # (same folder)

REPO = Path(__file__).resolve().parents[2]
RESULTS = Path(os.environ.get("RANGEGUARD_TEST_RESULTS", REPO / "build" / "test-results")) / "test_replay"
STEPS = 400  # 2 s of S3/T1 at 200 Hz: the elbow reaches the wall at about 0.5 s


@pytest.fixture(scope="module")
def s3_logs(tmp_path_factory):
    """S3/T1 baseline and proposed, kinematic simulator, saved as reproduce saves them."""
    out = tmp_path_factory.mktemp("replay")
    sc = load_scenario("S3")
    paths = []
    for method in ("baseline", "proposed"):
        log = run_trajectory(sc, "T1", method, "kinematic", steps=STEPS)
        p = out / "runs" / "kinematic" / f"S3_T1_{method}.csv"
        save_run_csv(log, p)
        paths.append(p)
    return out, paths


@pytest.fixture(scope="module")
def replay_file(s3_logs):
    out, paths = s3_logs
    runs = [load_run(p) for p in paths]
    # shapes the scenarios do not have yet: a table (world box) and a collision sphere on link 4
    extra = [{"kind": "box", "name": "table", "size": [0.8, 1.2, 0.04], "pose": [0.5, 0.0, -0.02, 0, 0, 0, 1],
              "color": "#8c6d46", "opacity": 1.0},
             {"kind": "sphere", "name": "link4_sphere", "link": "panda_link4", "radius": 0.07, "pose": [0, 0, 0, 0, 0, 0, 1]}]
    return write_replay(runs, out / "S3_T1.html", extra_primitives=extra)


# ---------------------------------------------------------------------- meshes
def _decode(enc):
    q = np.frombuffer(base64.b64decode(enc["pos"]), dtype="<u2").reshape(-1, 3).astype(float)
    V = np.asarray(enc["lo"]) + q * np.asarray(enc["step"])
    F = [np.frombuffer(base64.b64decode(p["idx"]), dtype="<u4" if enc["wide"] else "<u2").reshape(-1, 3) for p in enc["parts"]]
    return V, F


def test_obj_parser_fans_polygons_and_reads_material_colours(tmp_path):
    (tmp_path / "m.mtl").write_text("newmtl dark\nKd 0.25 0.25 0.25\nnewmtl white\nKd 1 1 1\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\n"
                                    "usemtl dark\nf 1/1/1 2/2/2 3/3/3 4/4/4\nusemtl white\nf 1//1 2//2 5//5\n")
    m = load_mesh(str(tmp_path / "m.obj"))
    assert m.vertices.shape == (5, 3)
    colours = {c: F for F, c in m.parts}
    assert colours[(0.25, 0.25, 0.25)].tolist() == [[0, 1, 2], [0, 2, 3]]  # quad fanned into two triangles
    assert colours[(1.0, 1.0, 1.0)].tolist() == [[0, 1, 4]]


def test_decimation_keeps_shape_and_valid_indices():
    from rangeguard.robot import resolve_urdf_path

    vis = urdf_visuals(resolve_urdf_path(load_scenario("S3").robot["urdf"]))
    link4 = next(v for v in vis if v.link == "panda_link4")
    full = load_mesh(link4.mesh_path)
    small = decimate(full, 0.003)
    assert 0 < small.n_triangles < full.n_triangles
    for F, _ in small.parts:
        assert F.min() >= 0 and F.max() < len(small.vertices)
    # the silhouette stays: bounding boxes agree to the cell size
    assert np.allclose(small.vertices.min(0), full.vertices.min(0), atol=0.003)
    assert np.allclose(small.vertices.max(0), full.vertices.max(0), atol=0.003)
    V, F = _decode(encode_mesh(small))
    assert np.allclose(V, small.vertices, atol=np.ptp(small.vertices, axis=0).max() / 60000)
    assert sum(len(f) for f in F) == small.n_triangles


def test_urdf_visuals_of_both_robots():
    d = _pybullet_data()
    panda = urdf_visuals(os.path.join(d, "franka_panda", "panda.urdf"))
    assert [v.link for v in panda][:8] == [f"panda_link{i}" for i in range(8)]
    assert all(v.kind == "mesh" and os.path.isfile(v.mesh_path) for v in panda)
    iiwa = urdf_visuals(os.path.join(d, "kuka_iiwa", "model.urdf"))
    assert len(iiwa) == 8 and all(os.path.isfile(v.mesh_path) for v in iiwa)


def _pybullet_data() -> str:
    import pybullet_data

    return pybullet_data.getDataPath()


# ---------------------------------------------------------------------- data and page
def test_logs_identify_scenario_and_poses_match_the_robot_model(s3_logs):
    _, paths = s3_logs
    runs = [load_run(p) for p in paths]
    assert [(r.scenario.name, r.trajectory, r.method, r.simulator) for r in runs] == [
        ("S3", "T1", "baseline", "kinematic"), ("S3", "T1", "proposed", "kinematic")]
    assert runs[0].q.shape == (STEPS, 7) and runs[0].barrier_names == ["link4_wall"]
    data = replay_data(runs, fps=20)
    F = len(data["frame_times"])
    assert F == int(np.floor((STEPS - 1) * 0.005 * 20)) + 2  # every 50 ms, and the last step
    links = data["robots"][0]["links"]
    P = np.frombuffer(base64.b64decode(data["runs"][1]["poses"]), dtype="<f4").reshape(F, len(links), 7)
    # frame 10 is the logged step nearest to t = 0.5 s: link 4's placement is Pinocchio's at that q
    from rangeguard.scenarios import make_robot

    robot = make_robot(runs[1].scenario)
    k = int(np.argmin(np.abs(runs[1].t - data["frame_times"][10])))
    j = [lk["name"] for lk in links].index("panda_link4")
    M = robot.frame_pose(runs[1].q[k], "panda_link4")
    assert np.allclose(P[10, j, :3], M.translation, atol=1e-6)
    import pinocchio as pin

    assert np.allclose(pin.Quaternion(np.array(P[10, j, 3:], dtype=float)).matrix(), M.rotation, atol=1e-5)
    # the wall is drawn where the barrier is: nᵀc = d
    wall = data["primitives"][0]
    assert wall["kind"] == "plane" and wall["name"] == "link4_wall"
    assert abs(np.dot(wall["normal"], wall["pose"][:3]) - wall["d"]) < 1e-6
    assert [p["title"].split()[0] for p in data["plots"]] == ["barrier", "end-effector"]


def test_page_is_self_contained_and_small(replay_file):
    text = replay_file.read_text(encoding="utf-8")
    size_mb = replay_file.stat().st_size / 1e6
    assert size_mb < 10, size_mb
    # nothing loaded from elsewhere: no external script/style/image references, a CSP that forbids them
    assert not re.search(r"""<(script|link|img|iframe)[^>]*\s(src|href)\s*=""", text, re.I)
    assert "default-src 'none'" in text
    assert "var THREE=" in text and "OrbitControls" in text
    blob = re.search(r'<script type="application/json" id="rg-data">(.*?)</script>', text, re.S).group(1)
    data = json.loads(blob)
    assert len(data["runs"]) == 2 and data["meshes"]
    assert [p["name"] for p in data["primitives"]] == ["link4_wall", "table"]
    assert data["runs"][0]["link_primitives"][0]["link"] == 4  # panda_link4's index in the link list


def test_view_command(s3_logs, tmp_path, capsys):
    from rangeguard.cli import main

    _, paths = s3_logs
    out = tmp_path / "pair.html"
    assert main(["view", str(paths[0]), str(paths[1]), "-o", str(out), "--fps", "10"]) == 0
    assert out.is_file() and "wrote" in capsys.readouterr().out
    assert main(["view", str(paths[0]), "-o", str(tmp_path / "x.txt")]) == 2
    assert main(["view", str(tmp_path / "missing.csv")]) == 2
    with pytest.raises(SystemExit) as exc:  # argparse: exit code 2, one line on stderr
        main(["view", str(paths[0]), "--fps", "0"])
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


# ---------------------------------------------------------------------- in a browser
def _browser(url: str, *extra: str):
    """Headless Chromium with software WebGL (SwiftShader); returns (stdout, console lines, the finished
    process)."""
    res = run_chromium(url, "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--enable-logging=stderr",
                       "--v=0", "--window-size=1280,720", "--hide-scrollbars", "--virtual-time-budget=5000", *extra)
    console = [ln for ln in res.stderr.splitlines() if ":CONSOLE" in ln]
    return res.stdout, console, res


def _view_pixels(png: Path) -> np.ndarray:
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    h, w, _ = img.shape
    # the 3-D view: left 62% of the window between the header (~100 px) and the footer (~40 px)
    return img[110:h - 45, 5:int(0.60 * w)]


@pytest.mark.skipif(chromium_path() is None, reason="needs Debian's chromium (scripts/run-tests installs it)")
def test_replay_in_headless_chromium(replay_file):
    RESULTS.mkdir(parents=True, exist_ok=True)
    url = replay_file.resolve().as_uri()
    # 1. loaded without errors: the page's own status (errors caught by window.onerror / console.error),
    #    and no console message at all from the browser (a blocked fetch, a WebGL error, an exception)
    dom, console, res = _browser(url + "#t=0.5", "--dump-dom")
    m = re.search(r'<pre id="rg-status">(.*?)</pre>', dom, re.S)
    assert m, f"page did not run (rc {res.returncode}): {res.stderr[-2000:]}"
    status = json.loads(m.group(1).replace("&quot;", '"'))
    assert status["ready"] is True and status["errors"] == [], status
    assert status["frames"] > 10 and abs(status["time"] - 0.5) < 0.05, status
    assert console == [], console
    # 2. the 3-D view is not blank, 3. two slider times give different pictures; the time is set
    #    through the slider (#t= sets its value and fires its input event), without playing first
    shots = {}
    for t in (0.0, 1.9):
        png = RESULTS / f"S3_T1_t{t:.1f}.png"
        png.unlink(missing_ok=True)
        _, console, res = _browser(f"{url}#t={t}", f"--screenshot={png}")
        assert png.is_file(), res.stderr[-2000:]
        assert console == [], console
        shots[t] = _view_pixels(png)
    for t, px in shots.items():
        background = np.array([244, 245, 247])  # the scene's background colour
        differs = np.mean(np.abs(px - background).sum(axis=2) > 30)
        assert differs > 0.05, f"t={t}: only {differs:.1%} of the 3-D view is not background"
        assert px.std() > 15, f"t={t}: the 3-D view is nearly uniform (std {px.std():.1f})"
    change = np.mean(np.abs(shots[0.0] - shots[1.9]).sum(axis=2) > 30)
    assert change > 0.005, f"the pictures at t=0 and t=1.9 s differ in only {change:.2%} of the 3-D view"


# ---------------------------------------------------------------------- Rerun (optional extra)
def test_rerun_recording(s3_logs, tmp_path):
    pytest.importorskip("rerun", reason="needs the optional rerun-sdk (pip install 'rangeguard[rerun]')")
    import rerun.chunk

    from rangeguard.replay import write_rerun

    _, paths = s3_logs
    rrd = write_rerun([load_run(p) for p in paths], tmp_path / "S3_T1.rrd", fps=10)
    rows = {}
    for chunk in rerun.chunk.RrdReader(rrd).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    for method in ("baseline", "proposed"):
        assert rows[f"/world/{method}/panda_link4"] == int(np.floor((STEPS - 1) * 0.005 * 10)) + 2  # poses over time
        assert rows[f"/world/{method}/panda_link4/visual0/part0"] == 1  # its mesh, static
        assert rows[f"/plots/h/{method}/link4_wall"] >= STEPS  # h at every logged step
        assert rows[f"/plots/err_ee/{method}"] >= STEPS
        assert f"/world/{method}/target/ee" in rows and f"/world/{method}/trail/ee" in rows
    assert "/world/barriers/link4_wall" in rows


# ---------------------------------------------------------------------- reproduce, another robot
def test_reproduce_writes_and_links_replays(tmp_path):
    from rangeguard.experiments.reproduce import add_reproduce_arguments, run_reproduce

    import argparse

    common = ["--scenarios", "S2", "--trajectories", "T1", "--simulator", "kinematic", "--steps", "30",
              "--skip-examples", "--skip-table2", "--skip-bench", "--no-figures", "--quiet"]
    parser = add_reproduce_arguments(argparse.ArgumentParser())
    assert run_reproduce(parser.parse_args(common + ["--out", str(tmp_path / "a")])) == 0
    page = tmp_path / "a" / "replays" / "kinematic" / "S2_T1.html"
    assert page.is_file()
    assert "[S2_T1](replays/kinematic/S2_T1.html)" in (tmp_path / "a" / "report.md").read_text()
    blob = re.search(r'id="rg-data">(.*?)</script>', page.read_text(), re.S).group(1)
    assert [r["method"] for r in json.loads(blob)["runs"]] == ["baseline", "proposed", "strict"]
    assert run_reproduce(parser.parse_args(common + ["--out", str(tmp_path / "b"), "--no-replays"])) == 0
    assert not (tmp_path / "b" / "replays").exists()
    assert "3-D replays" not in (tmp_path / "b" / "report.md").read_text()


def test_reproduce_writes_rerun_recordings(tmp_path):
    """`reproduce --rrd`: a Rerun recording beside each replay, with every method of the trajectory."""
    pytest.importorskip("rerun", reason="needs the optional rerun-sdk (pip install 'rangeguard[rerun]')")
    import rerun.chunk

    from rangeguard.experiments.reproduce import add_reproduce_arguments, run_reproduce

    import argparse

    common = ["--scenarios", "S2", "--trajectories", "T1", "--simulator", "kinematic", "--steps", "30",
              "--skip-examples", "--skip-table2", "--skip-bench", "--no-figures", "--quiet"]
    parser = add_reproduce_arguments(argparse.ArgumentParser())
    assert run_reproduce(parser.parse_args(common + ["--out", str(tmp_path / "a"), "--rrd"])) == 0
    rrd = tmp_path / "a" / "replays" / "kinematic" / "S2_T1.rrd"
    entities = {chunk.entity_path for chunk in rerun.chunk.RrdReader(rrd).stream()}
    for method in ("baseline", "proposed"):
        assert f"/plots/err_ee/{method}" in entities and f"/world/{method}/panda_link4" in entities
    with pytest.raises(ValueError, match="--no-replays"):
        run_reproduce(parser.parse_args(common + ["--out", str(tmp_path / "b"), "--rrd", "--no-replays"]))
    assert not (tmp_path / "b").exists()


def test_replay_of_another_robot(tmp_path):
    """Nothing is Panda-specific: PyBullet's KUKA iiwa (OBJ meshes, URDF material colours)
    with a sphere obstacle, from a scenario file."""
    sc = {
        "name": "K1", "robot": {"urdf": "pybullet_data:kuka_iiwa/model.urdf"},
        "tasks": [{"type": "position", "frame": "lbr_iiwa_link_7", "name": "ee"}],
        "dt": 0.005, "duration": 0.25, "gains": {"ee": {"position": 2.0}},
        "trajectories": [{"name": "T1", "q0": [0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0],
                          "targets": {"ee": {"position": {"type": "constant", "point": [0.45, 0.1, 0.55]}}},
                          "barriers": [{"type": "sphere", "task": "ee", "center": [0.5, 0.0, 0.75], "radius": 0.05,
                                        "kappa": 5.0, "name": "ball"}]}],
    }
    path = tmp_path / "K1.json"
    path.write_text(json.dumps(sc))
    scenario = load_scenario(str(path))
    log = run_trajectory(scenario, "T1", "proposed", "kinematic")
    csv_path = tmp_path / "runs" / "kinematic" / "K1_T1_proposed.csv"
    save_run_csv(log, csv_path)
    run = load_run(csv_path, scenario=str(path))
    data = replay_data([run])
    assert [lk["name"] for lk in data["robots"][0]["links"]] == [f"lbr_iiwa_link_{i}" for i in range(8)]
    assert data["primitives"][0]["kind"] == "sphere" and data["primitives"][0]["radius"] == 0.05
    assert "#" in data["robots"][0]["links"][1]["visuals"][0]["color"]  # the URDF's material colour
    assert write_replay([run], tmp_path / "K1.html").stat().st_size < 3e6
