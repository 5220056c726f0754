"""A standard 3DGS ``.ply`` (another tool's reconstruction) -> a splat folder like a trained one: the Gaussians
as they are, a label a Gaussian voted from the scan's label images where the file has no label channel, and the
held-out quality against the scan (what ``scene_splats`` writes for a profile's ``splat_files`` and
``mobipi splat import`` for a user's file).

The vote: each Gaussian's centre is projected into every scan view that has depth and labels; where it lands in
the image and its camera depth agrees with the scan's depth there (within ``DEPTH_TOL_M`` + ``DEPTH_TOL_REL`` of
the depth: the centre lies on the surface the camera saw), the pixel's label is one vote. A Gaussian takes its
most voted label; one never seen on a surface takes label 0 (background). The share of Gaussians seen on a
surface is also the frame check: a splat in another frame than the scan's lands on no surface.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from mobipi_pipeline.io.manifest import file_sha256
from mobipi_pipeline.scans.nerfstudio_format import Scan, read_scan
from mobipi_pipeline.splats.model import get_rasterizer, gl_c2w_to_viewmat, save_splat
from mobipi_pipeline.splats.ply import label_logits, not_in_frame, read_ply

DEPTH_TOL_M = 0.03
DEPTH_TOL_REL = 0.02
MIN_ON_SURFACE = 0.10  # below this share of Gaussians on a scan surface, the splat is not in the scan's frame
CHUNK = 1 << 18


def surface_votes(means: np.ndarray, scan: Scan, n_labels: int) -> tuple[np.ndarray, np.ndarray]:
    """(votes (n, n_labels) int32, on_surface (n,) bool): for each Gaussian centre, how many scan views saw it
    on a surface of each label; ``on_surface`` where any view saw it on a surface (labels or not)."""
    n = len(means)
    votes = np.zeros((n, max(n_labels, 1)), np.int32)
    seen = np.zeros(n, bool)
    viewmats = gl_c2w_to_viewmat(scan.c2w)
    K = scan.K
    w, h = scan.size
    for i in range(len(scan)):
        depth = scan.depth(i)
        if depth is None:
            continue
        labels = scan.labels(i) if n_labels else None
        R, t = viewmats[i][:3, :3], viewmats[i][:3, 3]
        for s in range(0, n, CHUNK):
            cam = means[s:s + CHUNK] @ R.T + t
            z = cam[:, 2]
            front = z > 1e-3
            u = np.floor(K[0, 0] * cam[:, 0] / np.where(front, z, 1) + K[0, 2]).astype(np.int64)
            v = np.floor(K[1, 1] * cam[:, 1] / np.where(front, z, 1) + K[1, 2]).astype(np.int64)
            inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            idx = np.nonzero(inside)[0]
            d = depth[v[idx], u[idx]]
            on = (d > 0) & (np.abs(z[idx] - d) < DEPTH_TOL_M + DEPTH_TOL_REL * d)
            hit = idx[on]
            seen[s + hit] = True
            if labels is not None:
                lab = labels[v[hit], u[hit]]
                ok = (lab >= 0) & (lab < n_labels)
                np.add.at(votes, (s + hit[ok], lab[ok]), 1)
    return votes, seen


def import_ply(ply_path: Path, scan_dir: Path, out_dir: Path, backend: str = "auto", frame_check=None) -> dict:
    """Write a splat folder at ``out_dir`` from the standard 3DGS ``.ply`` at ``ply_path``, framed and labelled by
    the scan at ``scan_dir``; returns its meta (``splat.json``'s). ``frame_check(params, path)``, where given,
    raises first (the scene's room box: ``ply.check_frame``). Labels: the file's own (a project export's
    ``label`` channel, named by its header) where it has them, else voted from the scan's label images, else
    none (a scan without labels: the search then scores K_id x K_col)."""
    from mobipi_pipeline.sim.scene_artifacts import png_bytes
    from mobipi_pipeline.splats.pipeline import heldout_grid
    from mobipi_pipeline.splats.trainer import _views, evaluate, heldout_indices, scan_background

    t0 = time.perf_counter()
    ply_path = Path(ply_path)
    params, pmeta = read_ply(ply_path)
    if frame_check is not None:
        frame_check(params, ply_path)
    scan = read_scan(scan_dir)
    names = scan.label_names
    has_labels = bool(names) and any("label_file_path" in f for f in scan.frames)
    means = params["means"].numpy().astype(np.float64)
    votes, seen = surface_votes(means, scan, len(names) if has_labels and not pmeta["labels"] else 0)
    share = float(seen.mean())
    if share < MIN_ON_SURFACE:
        raise not_in_frame(ply_path, f"{share:.1%} of its Gaussians lie on a surface the scan {scan_dir} saw (at "
                                     f"least {MIN_ON_SURFACE:.0%} expected)", means)
    if pmeta["labels"]:
        labels_from, names = "ply", pmeta["labels"]
    elif has_labels:
        labels_from = "scan vote"
        idx = np.where(votes.sum(1) > 0, votes.argmax(1), 0)
        params["labels"] = torch.tensor(label_logits(idx, len(names)))
    else:
        labels_from, names = "none", []
    views = _views(scan, "cpu")
    background = pmeta["background"] if pmeta["background_given"] else scan_background(views[0], views[1])
    rasterize, used = get_rasterizer(backend)
    dev = "cuda" if used == "gsplat" else "cpu"
    on_dev = {k: v.to(dev) for k, v in params.items()}
    idx = heldout_indices(len(scan))
    heldout = evaluate(on_dev, scan, idx, rasterize, dev,
                       views=tuple(v.to(dev) for v in views), background=background)
    meta = {"scan": str(Path(scan_dir).resolve()), "source": str(ply_path.resolve()), "source_sha256": file_sha256(ply_path),
            "imported": True, "sh_degree": pmeta["sh_degree"], "labels_from": labels_from,
            "on_surface": round(share, 4), "steps": 0, "seed": None, "backend": used,
            "seconds": round(time.perf_counter() - t0, 2), "gaussians": int(len(means)), "init_points": 0,
            "heldout": heldout, "init_heldout": heldout, "history": [], "width": scan.size[0],
            "height": scan.size[1], "densify": False,
            "background": list(background) if isinstance(background, (list, tuple)) else [background] * 3}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_splat(params, out_dir, names, meta)
    (out_dir / "heldout_grid.png").write_bytes(png_bytes(heldout_grid(params, scan, used, background=background)))
    return meta

