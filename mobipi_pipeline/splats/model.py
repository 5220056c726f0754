"""Gaussian splat parameters, camera conversions, rendering through either backend, saving and loading (the
standard 3DGS .ply beside the project's own files: ``splats/ply.py``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

# splat.json's "format": 2 added the background colour the splat was trained against (before it, white)
SPLAT_FORMAT = 2


def gl_c2w_to_viewmat(c2w: np.ndarray) -> np.ndarray:
    """OpenGL-axes camera-to-world (nerfstudio) -> OpenCV world-to-camera (gsplat's viewmats)."""
    c2w = np.asarray(c2w, dtype=np.float64).reshape(-1, 4, 4) @ np.diag([1.0, -1.0, -1.0, 1.0])
    return np.linalg.inv(c2w)


def get_rasterizer(backend: str = "auto"):
    """gsplat's CUDA ``rasterization`` when asked for (or auto with CUDA), else the project's torch one."""
    if backend not in ("auto", "gsplat", "torch"):
        raise ValueError(f"backend {backend!r}: auto, gsplat or torch")
    if backend == "gsplat" or (backend == "auto" and torch.cuda.is_available()):
        from gsplat import rasterization

        return rasterization, "gsplat"
    from mobipi_pipeline.splats.rasterizer_torch import rasterization

    return rasterization, "torch"


def init_params(xyz: np.ndarray, rgb: np.ndarray, labels: np.ndarray, n_labels: int, device="cpu") -> dict:
    """Parameters from a coloured, labelled cloud: scale from the mean distance to the 3 nearest neighbours."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(xyz).query(xyz, k=4)
    scale = np.clip(d[:, 1:].mean(1), 1e-3, 0.2)
    n = len(xyz)
    from mobipi_pipeline.splats.ply import label_logits

    onehot = label_logits(labels, n_labels)
    rgbf = np.clip(rgb.astype(np.float32) / 255.0, 0.02, 0.98)
    p = {
        "means": torch.tensor(xyz, dtype=torch.float32),
        "scales": torch.tensor(np.log(np.repeat(scale[:, None], 3, 1)), dtype=torch.float32),
        "quats": torch.tensor(np.tile([1.0, 0, 0, 0], (n, 1)), dtype=torch.float32),
        "opacities": torch.full((n,), float(np.log(0.5 / 0.5)), dtype=torch.float32),  # logit(0.5)
        "colors": torch.tensor(np.log(rgbf / (1 - rgbf)), dtype=torch.float32),
        "labels": torch.tensor(onehot),
    }
    return {k: torch.nn.Parameter(v.to(device)) for k, v in p.items()}


def label_probabilities(logits: torch.Tensor) -> torch.Tensor:
    """Softmax over each Gaussian's label logits [N,L]. On the CPU over the first axis of the transposed view: torch's
    CPU softmax along a short last axis (13 labels) takes ~9 times longer (20k Gaussians: 4.0 against 0.44 ms, the
    backward 2.2 against 0.7 ms; one thread), a sixth of a training step; the same values to float rounding."""
    if logits.device.type == "cpu":
        return torch.softmax(logits.t(), 0).t()
    return torch.softmax(logits, -1)


def render(params: dict, viewmats: torch.Tensor, Ks: torch.Tensor, width: int, height: int, rasterize,
           with_labels: bool = True, background=1.0, label_subset: list[int] | None = None):
    """Render colour [C,H,W,3], expected depth [C,H,W], label probabilities [C,H,W,L] (or None), alpha, meta.
    ``background``: the colour behind the Gaussians, one grey level or (r, g, b) in [0, 1].
    ``label_subset``: render only these label channels (L = its length); the rasteriser's cost and memory grow
    with the channel count, so the score renders just its target's."""
    colors = torch.sigmoid(params["colors"])
    feats = [colors]
    if with_labels:
        probs = label_probabilities(params["labels"])
        feats.append(probs if label_subset is None else probs[:, list(label_subset)])
    feat = torch.cat(feats, -1)
    C = viewmats.shape[0]
    bg = torch.zeros(C, feat.shape[-1], device=feat.device, dtype=feat.dtype)
    bg[:, :3] = torch.as_tensor(background, dtype=feat.dtype, device=feat.device)
    out, alpha, meta = rasterize(params["means"], params["quats"], torch.exp(params["scales"]),
                                 torch.sigmoid(params["opacities"]), feat, viewmats, Ks, width, height,
                                 render_mode="RGB+ED", backgrounds=bg, packed=False)
    rgb = out[..., :3]
    labels = out[..., 3:-1] if with_labels else None
    return rgb, out[..., -1], labels, alpha[..., 0], meta


def save_splat(params: dict, out_dir: Path, label_names: list[str], meta: dict) -> None:
    out_dir = Path(out_dir)
    torch.save({k: v.detach().cpu() for k, v in params.items()}, out_dir / "splat.pt")
    (out_dir / "splat.json").write_text(json.dumps({**meta, "format": SPLAT_FORMAT, "labels": label_names}, indent=2)
                                         + "\n")
    from mobipi_pipeline.splats.ply import write_ply

    write_ply(params, out_dir / "splat.ply", label_names, meta.get("background", 1.0))


def load_splat(folder: Path, device="cpu") -> tuple[dict, dict]:
    """(parameters, splat.json) of a folder written by ``save_splat``, or of a standard 3DGS ``.ply`` file
    (``splats/ply.py``: its meta says ``labels``, ``background`` and ``sh_degree``); a folder that is not one, or
    that an older version wrote, is an ``InputError`` naming it."""
    from mobipi_pipeline.errors import InputError

    folder = Path(folder)
    if folder.suffix.lower() == ".ply":
        from mobipi_pipeline.splats.ply import read_ply

        params, meta = read_ply(folder)
        return {k: v.to(device) for k, v in params.items()}, meta
    for name in ("splat.pt", "splat.json"):
        if not (folder / name).is_file():
            raise InputError(f"splat folder {folder} has no {name}")
    try:
        meta = json.loads((folder / "splat.json").read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"splat folder {folder}: splat.json is not valid JSON ({e})") from None
    if not isinstance(meta, dict) or meta.get("format", 1) != SPLAT_FORMAT:
        got = meta.get("format", 1) if isinstance(meta, dict) else "?"
        raise InputError(f"splat folder {folder} is of format {got}, this version reads format {SPLAT_FORMAT}: "
                         f"train it again (mobipi splat train, or re-materialise scene_splats)")
    raw = torch.load(folder / "splat.pt", map_location=device, weights_only=True)
    return {k: v.to(device) for k, v in raw.items()}, meta


