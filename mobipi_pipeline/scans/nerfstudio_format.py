"""The scan format: a nerfstudio-style ``transforms.json`` plus image / depth / label files, and its reader.

    transforms.json   camera_model OPENCV, fl_x, fl_y, cx, cy, w, h, k1..p2 = 0, frames[]: file_path,
                      depth_file_path (16-bit PNG, millimetres), label_file_path (16-bit PNG, optional),
                      transform_matrix (camera-to-world, OpenGL axes as nerfstudio), plus "labels" (id -> name)
                      and "depth_unit_scale_factor" (metres per depth unit)
    images/, depth/, labels/, points.npz (x y z, r g b, label of the 2 cm voxel cloud)

The reader accepts a user's real RGB-D scan in the same layout (labels optional) and rejects missing frames,
mismatched sizes and non-finite matrices with a clear message.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from mobipi_pipeline.errors import InputError

DEPTH_SCALE = 0.001  # metres per unit in the 16-bit depth PNGs
MAX_DEPTH = 30.0     # beyond this (sky past the walls) depth is stored as 0 = no measurement


class ScanError(InputError):
    """A scan folder is malformed; the message names the file or frame."""


def intrinsics(size: int, fovy_deg: float = 60.0) -> dict:
    fl = size / (2 * math.tan(math.radians(fovy_deg) / 2))
    return {"camera_model": "OPENCV", "fl_x": fl, "fl_y": fl, "cx": size / 2, "cy": size / 2, "w": size, "h": size,
            "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0}


def write_frame(root: Path, i: int, rgb: np.ndarray, depth: np.ndarray, labels: np.ndarray | None) -> dict:
    name = f"frame_{i:05d}.png"
    Image.fromarray(rgb).save(root / "images" / name)
    depth = np.where(np.isfinite(depth) & (depth < MAX_DEPTH), depth, 0.0)
    d = np.clip(depth / DEPTH_SCALE, 0, 65535).astype(np.uint16)
    Image.fromarray(d).save(root / "depth" / name)
    frame = {"file_path": f"images/{name}", "depth_file_path": f"depth/{name}"}
    if labels is not None:
        Image.fromarray(labels.astype(np.uint16)).save(root / "labels" / name)
        frame["label_file_path"] = f"labels/{name}"
    return frame


@dataclass
class Scan:
    root: Path
    meta: dict
    K: np.ndarray              # (3, 3) OpenCV intrinsics
    c2w: np.ndarray            # (N, 4, 4) OpenGL-axes camera-to-world
    frames: list[dict]

    @property
    def size(self) -> tuple[int, int]:
        return int(self.meta["w"]), int(self.meta["h"])

    @property
    def label_names(self) -> list[str]:
        return list(self.meta.get("labels", []))

    def __len__(self) -> int:
        return len(self.frames)

    def _image(self, i: int, key: str, mode: str | None = None) -> np.ndarray:
        """Frame ``i``'s image under ``key``, decoded; a missing or unreadable file is a ``ScanError`` naming it."""
        name = self.frames[i][key]
        path = self.root / name
        try:
            with Image.open(path) as im:
                return np.asarray(im.convert(mode) if mode else im.copy())
        except FileNotFoundError:
            raise ScanError(f"scan {self.root}: frame {i}: {name} is missing") from None
        except (OSError, SyntaxError, ValueError) as e:  # PIL's UnidentifiedImageError is an OSError
            raise ScanError(f"scan {self.root}: frame {i}: {name} is not a readable image ({e})") from None

    def rgb(self, i: int) -> np.ndarray:
        return self._image(i, "file_path", "RGB")

    def depth(self, i: int) -> np.ndarray | None:
        if "depth_file_path" not in self.frames[i]:
            return None
        return self._image(i, "depth_file_path").astype(np.float32) * float(
            self.meta.get("depth_unit_scale_factor", DEPTH_SCALE))

    def labels(self, i: int) -> np.ndarray | None:
        return None if "label_file_path" not in self.frames[i] else self._image(i, "label_file_path").astype(np.int32)


def read_scan(root: str | Path, check_images: bool = True) -> Scan:
    """Read and validate a scan folder (ours or a user's real RGB-D scan)."""
    root = Path(root)
    tf = root / "transforms.json"
    if not tf.is_file():
        raise ScanError(f"scan {root}: transforms.json is missing")
    try:
        meta = json.loads(tf.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ScanError(f"scan {root}: transforms.json is not valid JSON: {e}") from None
    for k in ("fl_x", "fl_y", "cx", "cy", "w", "h", "frames"):
        if k not in meta:
            raise ScanError(f"scan {root}: transforms.json lacks '{k}'")
    if meta.get("camera_model", "OPENCV") not in ("OPENCV", "PINHOLE"):
        raise ScanError(f"scan {root}: camera_model {meta['camera_model']!r} is not supported (OPENCV, PINHOLE)")
    frames = meta["frames"]
    if not frames:
        raise ScanError(f"scan {root}: transforms.json has no frames")
    w, h = int(meta["w"]), int(meta["h"])
    mats = []
    for i, fr in enumerate(frames):
        if "file_path" not in fr or "transform_matrix" not in fr:
            raise ScanError(f"scan {root}: frame {i} lacks file_path or transform_matrix")
        M = np.asarray(fr["transform_matrix"], dtype=np.float64)
        if M.shape != (4, 4) or not np.isfinite(M).all():
            raise ScanError(f"scan {root}: frame {i} ({fr['file_path']}) has a non-finite or non-4x4 transform_matrix")
        if abs(np.linalg.det(M[:3, :3]) - 1.0) > 1e-3:
            raise ScanError(f"scan {root}: frame {i} ({fr['file_path']}) rotation is not orthonormal")
        mats.append(M)
        if check_images:
            for key in ("file_path", "depth_file_path", "label_file_path"):
                if key not in fr:
                    continue
                p = root / fr[key]
                if not p.is_file():
                    raise ScanError(f"scan {root}: frame {i}: {fr[key]} is missing")
                try:
                    with Image.open(p) as im:
                        size = im.size
                        im.verify()  # the whole file, not just its header
                except (OSError, SyntaxError, ValueError) as e:
                    raise ScanError(f"scan {root}: frame {i}: {fr[key]} is not a readable image ({e})") from None
                if size != (w, h):
                    raise ScanError(f"scan {root}: frame {i}: {fr[key]} is {size[0]}x{size[1]}, "
                                    f"transforms.json says {w}x{h}")
    K = np.array([[meta["fl_x"], 0, meta["cx"]], [0, meta["fl_y"], meta["cy"]], [0, 0, 1.0]])
    return Scan(root=root, meta=meta, K=K, c2w=np.asarray(mats), frames=frames)
