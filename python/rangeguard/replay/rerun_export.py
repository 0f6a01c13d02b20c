"""The runs of a replay as a Rerun recording (``.rrd``), for users who live in Rerun.

Needs the optional dependency ``rerun-sdk`` (``pip install 'rangeguard[rerun]'``). Open the file with
``rerun FILE.rrd``. Entity tree (timeline ``time``, seconds of run time):

* ``world/<method>/<link>``: the link's world placement over time (Transform3D), with its URDF
  visual meshes below it (static Mesh3D, decimated as in the HTML replay; the baseline translucent);
* ``world/<method>/trail/<task>``: the task point (end effector, S3's link 4) over time and its
  whole path; ``world/<method>/target/<task>``: the target point over time;
* ``world/barriers/<name>``: walls (thin boxes in the plane nᵀp = d) and sphere obstacles;
* ``plots/h/<method>/<barrier>`` and ``plots/err_ee/<method>``: h(t) and ‖e_ee‖ at every logged step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from rangeguard.replay.meshes import decimate, load_mesh, urdf_visuals
from rangeguard.replay.page import DEFAULT_FPS, DEFAULT_MESH_CELL, _primitives, _styles
from rangeguard.replay.runs import Kinematics, RunData

__all__ = ["write_rerun"]


def _rgba(color: str, alpha: float = 1.0):
    c = color.lstrip("#")
    return [int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16), int(round(255 * alpha))]


def _normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    n = np.zeros_like(V)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    for k in range(3):
        np.add.at(n, F[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def write_rerun(runs: Sequence[RunData], path, *, fps: float = DEFAULT_FPS, mesh_cell: float = DEFAULT_MESH_CELL) -> Path:
    """Write the runs (drawn together, as in the HTML replay) to the Rerun file ``path``; returns it."""
    try:
        import rerun as rr
    except ImportError:
        raise RuntimeError("the Rerun recording needs rerun-sdk: pip install 'rangeguard[rerun]'") from None
    from rangeguard.robot import resolve_urdf_path
    from rangeguard.scenarios import position_target

    if not runs:
        raise ValueError("a recording needs at least one run")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("rangeguard_replay")
    rec.save(str(out))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    t_end = max(float(r.t[-1]) for r in runs)
    frame_times = np.arange(0.0, t_end + 1e-9, 1.0 / fps)
    if frame_times[-1] < t_end - 1e-9:
        frame_times = np.append(frame_times, t_end)
    drawn = set()
    names_used = set()
    for r, st in zip(runs, _styles(runs)):
        sc = r.scenario
        base = r.method if r.method not in names_used else f"{r.method}_{len(names_used)}"
        names_used.add(base)
        visuals = urdf_visuals(resolve_urdf_path(sc.robot["urdf"]))
        links = list(dict.fromkeys(v.link for v in visuals))
        kin = Kinematics(sc, links)
        idx = np.clip(np.searchsorted(r.t, frame_times - 1e-9), 0, len(r.t) - 1)
        frames = [t["frame"] for t in sc.tasks]
        tasks = [t.get("name", t["frame"]) for t in sc.tasks]
        P, X = kin.poses(r.q[idx], frames)
        times = [rr.TimeColumn("time", duration=frame_times)]
        alpha = st["opacity"]
        for j, link in enumerate(links):
            ent = f"world/{base}/{link}"
            rec.send_columns(ent, indexes=times,
                             columns=rr.Transform3D.columns(translation=P[:, j, :3], quaternion=P[:, j, 3:]))
            for i, v in enumerate(x for x in visuals if x.link == link):
                vent = f"{ent}/visual{i}"
                rec.log(vent, rr.Transform3D(translation=v.origin[:3], quaternion=v.origin[3:], scale=list(v.scale)), static=True)
                if v.kind != "mesh":
                    continue
                mesh = decimate(load_mesh(v.mesh_path), mesh_cell)
                for k, (F, color) in enumerate(mesh.parts):
                    c = np.asarray(color) * (np.asarray(v.color[:3]) if v.color else 1.0)
                    tint = np.asarray(_rgba(st["color"])[:3]) / 255.0
                    c = (1 - st["tint"]) * c + st["tint"] * tint
                    rec.log(f"{vent}/part{k}", rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=F,
                                                         vertex_normals=_normals(mesh.vertices, F),
                                                         albedo_factor=[int(255 * x) for x in c] + [int(255 * alpha)]),
                            static=True)
        for j, task in enumerate(tasks):
            rec.log(f"world/{base}/trail/{task}/path", rr.LineStrips3D([X[:, j]], colors=[_rgba(st["color"])], radii=[0.002]),
                    static=True)
            rec.send_columns(f"world/{base}/trail/{task}", indexes=times,
                             columns=rr.Points3D.columns(positions=X[:, j]))
            spec = sc.trajectory(r.trajectory).targets.get(task, {}).get("position")
            if spec is not None:
                pts = np.array([position_target(spec, float(t))[0] for t in r.t[idx]])
                rec.send_columns(f"world/{base}/target/{task}", indexes=times, columns=rr.Points3D.columns(positions=pts))
        first = {nm: X[0, j] for j, nm in enumerate(tasks)}
        for p in _primitives(r, first):
            if p["name"] in drawn:
                continue
            drawn.add(p["name"])
            c, q = p["pose"][:3], p["pose"][3:]
            color = _rgba(p["color"], p["opacity"])
            if p["kind"] == "plane":
                rec.log(f"world/barriers/{p['name']}", rr.Boxes3D(centers=[c], half_sizes=[[p["size"] / 2, p["size"] / 2, 0.0005]],
                                                                  quaternions=[q], colors=[color], fill_mode="solid",
                                                                  labels=[p["name"]]), static=True)
            elif p["kind"] == "sphere":
                rec.log(f"world/barriers/{p['name']}", rr.Ellipsoids3D(centers=[c], half_sizes=[[p["radius"]] * 3],
                                                                       colors=[color], fill_mode="solid",
                                                                       labels=[p["name"]]), static=True)
        full = [rr.TimeColumn("time", duration=r.t)]
        for j, nm in enumerate(r.barrier_names):
            ent = f"plots/h/{base}/{nm}"
            rec.log(ent, rr.SeriesLines(colors=[_rgba(st["color"])], names=[f"{r.method}: h {nm}"]), static=True)
            rec.send_columns(ent, indexes=full, columns=rr.Scalars.columns(scalars=r.h(nm)))
        if "err_ee" in r.columns:
            ent = f"plots/err_ee/{base}"
            rec.log(ent, rr.SeriesLines(colors=[_rgba(st["color"])], names=[f"{r.method}: ‖e_ee‖"]), static=True)
            rec.send_columns(ent, indexes=full, columns=rr.Scalars.columns(scalars=r.columns["err_ee"]))
    rec.flush()
    rec.disconnect()
    return out
