"""Lower-detail visual meshes for the robot, for fast software rendering.

The PandaOmron's visual meshes have ~270k triangles (the Omron base alone ~115k); at 128 px Mesa's llvmpipe
spends most of a frame on them. ``decimate_visual_meshes`` replaces every large *visual* mesh of a robot
model with a quadric-decimated copy (fast-simplification) cached on disk; collision meshes are untouched, so
physics is identical. Decimated files are written once (atomically) and reused; the result is deterministic.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from mobipi_pipeline.io.data_lake import atomic_write_bytes, cache_root

MIN_FACES = 1500
KEEP_FRACTION = 0.2


def cache_dir() -> Path:
    return cache_root() / "meshes"


def _obj_bytes(v: np.ndarray, f: np.ndarray) -> bytes:
    lines = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    return ("\n".join(lines) + "\n").encode()


def read_mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) and triangles (M, 3) of an OBJ (polygons fan-triangulated) or binary/ASCII STL file."""
    p = Path(path)
    if p.suffix.lower() == ".obj":
        verts, faces = [], []
        for line in p.read_text(errors="replace").splitlines():
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(t.split("/")[0]) for t in line.split()[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
        v, f = np.asarray(verts, np.float64), np.asarray(faces, np.int64).reshape(-1, 3)
        return _weld(v, f)
    data = p.read_bytes()
    if data[:5] == b"solid" and b"facet" in data[:1000]:
        pts = [[float(x) for x in line.split()[1:4]] for line in data.decode(errors="replace").splitlines()
               if line.strip().startswith("vertex")]
        v = np.asarray(pts, np.float64)
    else:
        n = int(np.frombuffer(data[80:84], np.uint32)[0])
        rec = np.frombuffer(data[84:84 + 50 * n], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
        v = rec["v"].reshape(-1, 3).astype(np.float64)
    return _weld(v, np.arange(len(v)).reshape(-1, 3))


def _weld(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge duplicate vertices (exported meshes repeat them per face) so decimation sees one surface."""
    uniq, inv = np.unique(v.round(6), axis=0, return_inverse=True)
    f = inv.reshape(-1)[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return uniq, f[keep]


def decimate_visual_meshes(robot_model, keep_fraction: float = KEEP_FRACTION, min_faces: int = MIN_FACES) -> int:
    """Point the robot model's large visual meshes at decimated copies; returns how many were replaced."""
    import fast_simplification

    assets = robot_model.asset.findall("mesh")
    visual_meshes = {g.get("mesh") for g in robot_model.worldbody.iter("geom")
                     if g.get("type") == "mesh" and g.get("group") == "1" and g.get("contype") == "0"}
    todo = {}
    for a in assets:
        name, file = a.get("name"), a.get("file")
        if name not in visual_meshes or not file or not os.path.exists(file):
            continue
        st = os.stat(file)
        key = hashlib.sha256(f"{file}|{st.st_size}|{a.get('scale', '1 1 1')}|{keep_fraction}|v1".encode()).hexdigest()[:20]
        todo[name] = (a, cache_dir() / f"{key}.obj")
    for n, (a, out) in todo.items():
        if out.exists():
            continue
        v, f = read_mesh(a.get("file"))
        if len(f) > min_faces:
            v, f = fast_simplification.simplify(v.astype(np.float32), f.astype(np.int32),
                                                target_reduction=1.0 - keep_fraction)
        atomic_write_bytes(out, _obj_bytes(np.asarray(v), np.asarray(f)))
    for n, (a, out) in todo.items():
        a.set("file", str(out))
    return len(todo)
