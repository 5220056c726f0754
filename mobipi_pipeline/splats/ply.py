"""Standard 3D Gaussian splatting ``.ply`` files, out and in.

Out (:func:`write_ply`): the reference 3DGS layout that viewers and the reference code read: ``x y z nx ny nz
f_dc_0..2 f_rest_0..44 opacity scale_0..2 rot_0..3``, binary little-endian float32, spherical harmonics to
degree 3 (``f_rest_*`` zero: the project's splats carry one colour a Gaussian), opacity as a logit, scales as
logs, rotations as (w, x, y, z) quaternions. The project's label channel follows as one extra property,
``label`` (the argmax label's index), and its names in a ``comment mobipi labels: [...]`` header line, with the
background colour the splat was trained against in ``comment mobipi background: ...``; readers that do not
know them skip both.

In (:func:`read_ply`): a file in that layout as the reference 3DGS code, gsplat's examples and nerfstudio's
``ns-export gaussian-splat`` write it (SH degree 0 to 3; float32 or float64 properties; the normals may be
absent). The Gaussians must be in the scene's world frame, the frame of the scan's ``transforms.json``
(z up, metres; nerfstudio's exports are in its dataparser's frame, which ``dataparser_transforms.json`` maps
back). Only the degree-0 colour is kept: the project's rasteriser draws one colour a Gaussian. A file without
the label channel has no target mask: the search then scores K_id x K_col (``search.pipeline.make_scorer``).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from mobipi_pipeline.errors import InputError

SH_C0 = 0.28209479177387814
SH_REST = {0: 0, 9: 1, 24: 2, 45: 3}  # f_rest_* count -> SH degree
REQUIRED = ("x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
            "rot_0", "rot_1", "rot_2", "rot_3")
_TYPES = {"float": "f4", "float32": "f4", "double": "f8", "float64": "f8", "uchar": "u1", "uint8": "u1",
          "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "short": "i2", "ushort": "u2", "char": "i1"}
_LABELS = re.compile(r"^comment mobipi labels: (.*)$")
_BACKGROUND = re.compile(r"^comment mobipi background: (.*)$")


def label_logits(labels: np.ndarray, n_labels: int) -> np.ndarray:
    """(n, n_labels) float32 label logits of one label index a Gaussian: +4 for its label (clipped into range),
    -4 for the others (a softmax of 0.9997 on the label)."""
    n = len(labels)
    out = np.full((n, n_labels), -4.0, np.float32)
    out[np.arange(n), np.clip(labels, 0, n_labels - 1)] = 4.0
    return out


def write_ply(params: dict, path: Path, label_names: list[str] | None = None, background=1.0) -> None:
    """``params`` (the project's splat parameters) as a standard 3DGS ``.ply`` at ``path``."""
    p = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in params.items()}
    n = len(p["means"])
    rgb = 1 / (1 + np.exp(-p["colors"]))
    q = p["quats"] / np.linalg.norm(p["quats"], axis=1, keepdims=True)
    labelled = p.get("labels") is not None and p["labels"].shape[1] > 0
    cols = [p["means"], np.zeros((n, 3), np.float32), (rgb - 0.5) / SH_C0, np.zeros((n, 45), np.float32),
            p["opacities"][:, None], p["scales"], q]
    names = (["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"] + [f"f_rest_{i}" for i in range(45)]
             + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])
    if labelled:
        cols.append(p["labels"].argmax(1)[:, None].astype(np.float32))
        names.append("label")
    header = ["ply", "format binary_little_endian 1.0"]
    if labelled and label_names:
        header.append(f"comment mobipi labels: {json.dumps(list(label_names))}")
    header.append(f"comment mobipi background: {json.dumps(background)}")
    header += [f"element vertex {n}", *(f"property float {nm}" for nm in names), "end_header"]
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode())
        f.write(np.concatenate(cols, 1).astype("<f4").tobytes())


def _header(path: Path) -> tuple[list[str], int]:
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply\n") or end < 0:
        raise InputError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header)")
    try:
        lines = head[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise InputError(f"{path}: its PLY header is not ASCII text") from None
    return lines, end + len(b"end_header\n")


def read_ply(path: Path):
    """(parameters, meta) of a standard 3DGS ``.ply``: the parameters as :func:`~splats.model.load_splat`
    returns them (``labels`` (n, L) logits, or (n, 0) without a label channel), meta with ``labels`` (names),
    ``background``, ``sh_degree`` and ``source``. Anything else is an ``InputError`` naming the file."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    lines, offset = _header(path)
    fmt = next((ln.split()[1] for ln in lines if ln.startswith("format ")), None)
    if fmt != "binary_little_endian":
        raise InputError(f"{path}: PLY format {fmt!r}; this reads binary_little_endian (as 3DGS tools write it)")
    props, count, label_names, background, in_vertex = [], None, None, None, False
    for ln in lines:
        words = ln.split()
        if words[:1] == ["element"]:
            in_vertex = words[1] == "vertex"
            if in_vertex:
                count = int(words[2])
            elif count is not None:
                break  # (elements after the vertices are not read)
        elif words[:1] == ["property"] and in_vertex:
            if words[1] == "list" or words[1] not in _TYPES:
                raise InputError(f"{path}: vertex property {' '.join(words[1:])!r} is not a plain number")
            props.append((words[2], "<" + _TYPES[words[1]]))
        elif m := _LABELS.match(ln):
            label_names = json.loads(m.group(1))
        elif m := _BACKGROUND.match(ln):
            background = json.loads(m.group(1))
    if not count:
        raise InputError(f"{path}: no vertex element (no Gaussians)")
    missing = [f for f in REQUIRED if f not in dict(props)]
    if missing:
        raise InputError(f"{path}: not a 3D Gaussian splat: no {', '.join(missing)} "
                         f"(has {', '.join(n for n, _ in props[:12])}{' ...' if len(props) > 12 else ''})")
    rest = sum(n.startswith("f_rest_") for n, _ in props)
    if rest not in SH_REST:
        raise InputError(f"{path}: {rest} f_rest_* properties; SH degrees 0-3 have 0, 9, 24 or 45")
    dtype = np.dtype(props)
    if path.stat().st_size < offset + count * dtype.itemsize:
        raise InputError(f"{path}: truncated ({path.stat().st_size:,} bytes; its header announces {count:,} "
                         f"Gaussians of {dtype.itemsize} bytes after {offset:,} bytes of header)")
    v = np.fromfile(path, dtype=dtype, count=count, offset=offset)

    def cols(*names):
        return np.stack([v[n].astype(np.float64) for n in names], 1)

    means = cols("x", "y", "z")
    bad = ~np.isfinite(means).all(1)
    if bad.any():
        raise InputError(f"{path}: {int(bad.sum()):,} of {count:,} Gaussians have non-finite positions (NaN or inf)")
    rgb = np.clip(0.5 + SH_C0 * cols("f_dc_0", "f_dc_1", "f_dc_2"), 1e-6, 1 - 1e-6)
    quats = cols("rot_0", "rot_1", "rot_2", "rot_3")
    norms = np.linalg.norm(quats, axis=1, keepdims=True)
    quats = np.where(norms > 0, quats / np.where(norms > 0, norms, 1), [1.0, 0, 0, 0])
    if "label" in v.dtype.names and label_names:
        labels = label_logits(v["label"].astype(np.int64), len(label_names))  # (indices clipped into range)
    else:
        label_names, labels = [], np.zeros((count, 0), np.float32)
    params = {"means": means, "scales": cols("scale_0", "scale_1", "scale_2"), "quats": quats,
              "opacities": v["opacity"].astype(np.float64), "colors": np.log(rgb / (1 - rgb)), "labels": labels}
    # (a file of another tool's says no background: white, and ``background_given`` False)
    meta = {"labels": list(label_names), "background": 1.0 if background is None else background,
            "background_given": background is not None, "sh_degree": SH_REST[rest],
            "source": str(path), "gaussians": int(count)}
    return {k: torch.tensor(np.asarray(a), dtype=torch.float32) for k, a in params.items()}, meta


def check_frame(params: dict, spec, path, margin_m: float = 1.0, at_least: float = 0.5) -> None:
    """An ``InputError`` unless most of the splat's Gaussians lie inside the scene's room (``spec``'s floor
    grown by ``margin_m``, 0-3 m up): a splat in another frame (a reconstruction's own normalised frame) would
    otherwise render an empty room at every pose."""
    xyz = params["means"].detach().cpu().numpy()
    inside = ((xyz[:, 0] > -margin_m) & (xyz[:, 0] < spec.width + margin_m) & (xyz[:, 1] > -margin_m)
              & (xyz[:, 1] < spec.depth + margin_m) & (xyz[:, 2] > -margin_m) & (xyz[:, 2] < 3.0 + margin_m))
    share = float(inside.mean()) if len(inside) else 0.0
    if share < at_least:
        raise not_in_frame(path, f"{share:.0%} of its Gaussians lie in scene {spec.key}'s room ({spec.width:.1f} x "
                                 f"{spec.depth:.1f} m)", xyz)


def not_in_frame(path, finding: str, xyz: np.ndarray) -> InputError:
    """The one line for a splat in another frame than the scan's: ``finding``, where its Gaussians lie, and
    the frame they must be in."""
    lo, hi = xyz.min(0), xyz.max(0)
    return InputError(f"{path}: {finding}; they span x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f}, "
                      f"z {lo[2]:.1f}..{hi[2]:.1f}: the splat is not in the scan's world frame "
                      "(transforms.json's; nerfstudio's dataparser_transforms.json maps its exports back)")
