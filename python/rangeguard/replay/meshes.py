"""Robot visuals for the replay: URDF ``<visual>`` elements, OBJ/STL meshes, decimation, encoding.

Only what a replay needs, with no dependency beyond numpy:

* :func:`urdf_visuals` reads the ``<visual>`` elements of a URDF (link, origin, mesh file and
  scale, or a box/cylinder/sphere primitive, and the material colour);
* :func:`load_mesh` reads Wavefront OBJ (``v``/``f`` records, polygons fanned into triangles,
  ``usemtl`` colours from the ``.mtl`` file's ``Kd``) and STL (binary or ASCII);
* :func:`decimate` merges vertices on a regular grid (vertex clustering) and drops the triangles
  that collapse, which keeps the silhouette of a CAD mesh at a fraction of its size;
* :func:`encode_mesh` packs a mesh for the page: positions quantized to 16 bits within the
  bounding box, indices as 16- or 32-bit integers, both base64.
"""

from __future__ import annotations

import base64
import functools
import math
import os
import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

__all__ = ["Mesh", "Visual", "urdf_visuals", "load_mesh", "decimate", "encode_mesh", "rpy_to_quaternion"]


@dataclass
class Mesh:
    """Triangle mesh split into parts of one colour each."""

    vertices: np.ndarray  # (V, 3) float64, m
    parts: List[Tuple[np.ndarray, Tuple[float, float, float]]] = field(default_factory=list)  # (T, 3) int, rgb

    @property
    def n_triangles(self) -> int:
        return int(sum(len(f) for f, _ in self.parts))


@dataclass
class Visual:
    """One ``<visual>`` of a URDF link."""

    link: str
    origin: np.ndarray  # (7,) x y z qx qy qz qw: the visual's placement in the link frame
    kind: str  # "mesh", "box", "cylinder", "sphere"
    mesh_path: Optional[str] = None
    scale: Tuple[float, float, float] = (1.0, 1.0, 1.0)
    size: Tuple[float, ...] = ()  # box (x, y, z), cylinder (radius, length), sphere (radius,)
    color: Optional[Tuple[float, float, float, float]] = None


def rpy_to_quaternion(r: float, p: float, y: float) -> np.ndarray:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) as a quaternion (x, y, z, w)."""
    cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2),
                              math.cos(y / 2), math.sin(y / 2))
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def _floats(text: Optional[str], n: int, default: float = 0.0) -> List[float]:
    if not text:
        return [default] * n
    v = [float(s) for s in text.split()]
    return v if len(v) == n else (v * n)[:n] if len(v) == 1 else [default] * n


def _resolve(filename: str, urdf_dir: str) -> str:
    """A mesh filename of a URDF: ``package://pkg/rest`` is searched for as ``rest`` and ``pkg/rest``
    in the URDF's folder and its parents; relative paths are relative to the URDF."""
    if filename.startswith("file://"):
        return filename[len("file://"):]
    if not filename.startswith("package://"):
        return filename if os.path.isabs(filename) else os.path.normpath(os.path.join(urdf_dir, filename))
    rest = filename[len("package://"):]
    tails = [rest]
    if "/" in rest:
        tails.append(rest.split("/", 1)[1])
    d = urdf_dir
    for _ in range(4):
        for tail in tails:
            cand = os.path.join(d, tail)
            if os.path.isfile(cand):
                return cand
        d = os.path.dirname(d)
    raise FileNotFoundError(f"mesh {filename!r} of {urdf_dir}: not found in the URDF's folder or its parents")


def urdf_visuals(urdf_path: str) -> List[Visual]:
    """Every ``<visual>`` of every link of a URDF, in file order."""
    root = ET.parse(urdf_path).getroot()
    urdf_dir = os.path.dirname(os.path.abspath(urdf_path))
    materials: Dict[str, Tuple[float, ...]] = {}
    for m in root.findall("material"):
        c = m.find("color")
        if m.get("name") and c is not None:
            materials[m.get("name")] = tuple(_floats(c.get("rgba"), 4, 1.0))
    out: List[Visual] = []
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            o = vis.find("origin")
            xyz = _floats(o.get("xyz") if o is not None else None, 3)
            rpy = _floats(o.get("rpy") if o is not None else None, 3)
            origin = np.concatenate([xyz, rpy_to_quaternion(*rpy)])
            color = None
            mat = vis.find("material")
            if mat is not None:
                c = mat.find("color")
                if c is not None:
                    color = tuple(_floats(c.get("rgba"), 4, 1.0))
                elif mat.get("name") in materials:
                    color = materials[mat.get("name")]
            g = vis.find("geometry")
            if g is None or len(g) == 0:
                continue
            shape = g[0]
            v = Visual(link=link.get("name"), origin=origin, kind=shape.tag, color=color)
            if shape.tag == "mesh":
                v.mesh_path = _resolve(shape.get("filename"), urdf_dir)
                v.scale = tuple(_floats(shape.get("scale"), 3, 1.0))
            elif shape.tag == "box":
                v.size = tuple(_floats(shape.get("size"), 3))
            elif shape.tag == "cylinder":
                v.size = (float(shape.get("radius", 0)), float(shape.get("length", 0)))
            elif shape.tag == "sphere":
                v.size = (float(shape.get("radius", 0)),)
            else:
                continue
            out.append(v)
    return out


def _read_mtl(path: str) -> Dict[str, Tuple[float, float, float]]:
    colors: Dict[str, Tuple[float, float, float]] = {}
    name = None
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                s = line.split()
                if not s:
                    continue
                if s[0] == "newmtl" and len(s) > 1:
                    name = s[1]
                    colors.setdefault(name, (1.0, 1.0, 1.0))
                elif s[0] == "Kd" and name is not None and len(s) >= 4:
                    colors[name] = (float(s[1]), float(s[2]), float(s[3]))
    except OSError:
        pass
    return colors


def _load_obj(path: str) -> Mesh:
    verts: List[Tuple[float, float, float]] = []
    faces: Dict[str, List[Tuple[int, int, int]]] = {}
    mtl: Dict[str, Tuple[float, float, float]] = {}
    current = ""
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                s = line.split()
                verts.append((float(s[1]), float(s[2]), float(s[3])))
            elif line.startswith("f "):
                idx = []
                for tok in line.split()[1:]:
                    i = int(tok.split("/", 1)[0])
                    idx.append(i - 1 if i > 0 else len(verts) + i)
                lst = faces.setdefault(current, [])
                for k in range(1, len(idx) - 1):
                    lst.append((idx[0], idx[k], idx[k + 1]))
            elif line.startswith("usemtl"):
                s = line.split()
                current = s[1] if len(s) > 1 else ""
            elif line.startswith("mtllib"):
                s = line.split(None, 1)
                if len(s) > 1:
                    mtl.update(_read_mtl(os.path.join(os.path.dirname(path), s[1].strip())))
    V = np.asarray(verts, dtype=float).reshape(-1, 3)
    # one part per colour (materials of equal Kd merged)
    by_color: Dict[Tuple[float, float, float], List] = {}
    for name, f in faces.items():
        if f:
            by_color.setdefault(tuple(round(c, 3) for c in mtl.get(name, (1.0, 1.0, 1.0))), []).extend(f)
    parts = [(np.asarray(f, dtype=np.int64), c) for c, f in by_color.items()]
    return Mesh(V, parts)


def _load_stl(path: str) -> Mesh:
    with open(path, "rb") as fh:
        data = fh.read()
    if len(data) >= 84:
        (n,) = struct.unpack_from("<I", data, 80)
        if 84 + 50 * n == len(data):
            rec = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), count=n, offset=84)
            V = rec["v"].reshape(-1, 3).astype(float)
            return _weld(V, np.arange(3 * n).reshape(-1, 3))
    pts = [tuple(float(x) for x in line.split()[1:4]) for line in data.decode("utf-8", "replace").splitlines()
           if line.strip().startswith("vertex")]
    V = np.asarray(pts, dtype=float).reshape(-1, 3)
    return _weld(V, np.arange(len(V)).reshape(-1, 3))


def _weld(V: np.ndarray, F: np.ndarray) -> Mesh:
    """Merge identical vertices (STL stores three per triangle)."""
    uniq, inv = np.unique(np.round(V, 7), axis=0, return_inverse=True)
    return Mesh(uniq, [(inv.reshape(-1)[F], (1.0, 1.0, 1.0))])


@functools.lru_cache(maxsize=64)
def load_mesh(path: str) -> Mesh:
    """OBJ or STL file as a :class:`Mesh` (cached per path)."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        return _load_obj(path)
    if ext == ".stl":
        return _load_stl(path)
    raise ValueError(f"mesh {path}: only OBJ and STL are supported (got {ext!r})")


def decimate(mesh: Mesh, cell: float) -> Mesh:
    """Vertex clustering: vertices in the same cube of side ``cell`` (m) are merged into their mean,
    triangles with two corners in one cell are dropped, duplicate triangles too. ``cell <= 0``
    returns the mesh unchanged."""
    if cell <= 0 or mesh.vertices.size == 0:
        return mesh
    V = mesh.vertices
    keys = np.floor((V - V.min(axis=0)) / cell).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    newV = np.zeros((counts.size, 3))
    np.add.at(newV, cluster, V)
    newV /= counts[:, None]
    used = np.zeros(counts.size, dtype=bool)
    parts = []
    for F, color in mesh.parts:
        G = cluster[F]
        keep = (G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])
        G = G[keep]
        if G.size:
            # drop duplicates regardless of winding start (keep orientation)
            r = np.argmin(G, axis=1)
            canon = np.stack([G[np.arange(len(G)), r], G[np.arange(len(G)), (r + 1) % 3], G[np.arange(len(G)), (r + 2) % 3]], axis=1)
            _, first = np.unique(canon, axis=0, return_index=True)
            G = G[np.sort(first)]
            used[G.ravel()] = True
            parts.append((G, color))
    remap = np.cumsum(used) - 1
    return Mesh(newV[used], [(remap[G], c) for G, c in parts])


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def encode_mesh(mesh: Mesh, scale=(1.0, 1.0, 1.0)) -> Dict:
    """The mesh as the page reads it: ``lo``/``step`` dequantize the uint16 ``pos`` (x = lo + step·q),
    ``parts`` are index lists (uint16 when fewer than 65536 vertices, else uint32) with a colour."""
    V = mesh.vertices * np.asarray(scale, dtype=float)
    lo, hi = V.min(axis=0), V.max(axis=0)
    step = np.maximum(hi - lo, 1e-9) / 65535.0
    qv = np.round((V - lo) / step).astype("<u2")
    wide = len(V) >= 65536
    parts = [{"idx": _b64(F.astype("<u4" if wide else "<u2").ravel()), "color": [round(float(c), 3) for c in color]}
             for F, color in mesh.parts]
    return {"lo": lo.round(7).tolist(), "step": step.tolist(), "pos": _b64(qv.ravel()), "wide": wide, "parts": parts,
            "n_vertices": int(len(V)), "n_triangles": mesh.n_triangles}
