"""Scan folder -> trained splat folder (the step shared by the ``scene_splats`` asset and ``mobipi splat train``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.splats.model import get_rasterizer, gl_c2w_to_viewmat, render, save_splat
from mobipi_pipeline.splats.trainer import heldout_indices, train_splat


def load_points(scan_dir: Path, max_points: int | None, seed: int) -> dict:
    path = Path(scan_dir) / "points.npz"
    if not path.is_file():
        from mobipi_pipeline.scans.nerfstudio_format import ScanError

        raise ScanError(f"scan {scan_dir}: points.npz (the initial point cloud) is missing")
    pts = dict(np.load(path))
    if max_points and len(pts["xyz"]) > max_points:
        sub = np.random.default_rng([int(seed), 0x5B]).choice(len(pts["xyz"]), max_points, replace=False)
        pts = {k: v[np.sort(sub)] for k, v in pts.items()}
    return pts


def heldout_grid(params, scan, backend: str, n: int = 4, background=1.0) -> np.ndarray:
    """Image grid: held-out ground truth (top row) above the splat's renders (bottom row)."""
    rasterize, used = get_rasterizer(backend)
    dev = "cuda" if used == "gsplat" else "cpu"
    idx = heldout_indices(len(scan))[:n]
    w, h = scan.size
    vm = torch.tensor(gl_c2w_to_viewmat(scan.c2w[idx]), dtype=torch.float32, device=dev)
    Ks = torch.tensor(np.repeat(scan.K[None], len(idx), 0), dtype=torch.float32, device=dev)
    with torch.no_grad():
        out, _, _, _, _ = render({k: v.to(dev) for k, v in params.items()}, vm, Ks, w, h, rasterize, with_labels=False,
                               background=background)
    renders = (out.clamp(0, 1).cpu().numpy() * 255).round().astype(np.uint8)
    top = np.concatenate([scan.rgb(i) for i in idx], 1)
    return np.concatenate([top, np.concatenate(list(renders), 1)], 0)


def train_from_scan(scan_dir: Path, out_dir: Path, steps: int, seed: int, backend: str = "auto",
                    max_points: int | None = None, progress: bool = False, on_log=None, densify: bool = True) -> dict:
    from mobipi_pipeline.sim.scene_artifacts import png_bytes

    scan = read_scan(scan_dir)
    pts = load_points(scan_dir, max_points, seed)
    res = train_splat(scan, pts, steps=steps, seed=seed, backend=backend, progress=progress, on_log=on_log,
                      densify=densify)
    meta = {"scan": str(Path(scan_dir).resolve()), "steps": steps, "seed": seed, "backend": res.backend,
            "seconds": round(res.seconds, 2), "gaussians": res.n_gaussians, "init_points": int(len(pts["xyz"])),
            "heldout": res.heldout, "init_heldout": res.init_heldout, "history": res.history,
            "width": scan.size[0], "height": scan.size[1], "densify": densify, "background": list(res.background)}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_splat(res.params, out_dir, scan.label_names, meta)
    (out_dir / "heldout_grid.png").write_bytes(png_bytes(heldout_grid(res.params, scan, res.backend,
                                                                                 background=res.background)))
    return meta
