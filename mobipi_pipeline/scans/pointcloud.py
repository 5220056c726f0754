"""Back-projection of RGB-D (+labels) views into one coloured, labelled point cloud on a voxel grid."""

from __future__ import annotations

import numpy as np

from mobipi_pipeline.scans.nerfstudio_format import Scan


def backproject(depth: np.ndarray, K: np.ndarray, c2w: np.ndarray, max_depth: float = 12.0):
    """World points (M, 3) and pixel indices (M,) of valid depth pixels. c2w uses OpenGL axes."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    z = depth.reshape(-1)
    ok = (z > 1e-3) & (z < max_depth)
    x = (u.reshape(-1) + 0.5 - K[0, 2]) / K[0, 0] * z
    y = (v.reshape(-1) + 0.5 - K[1, 2]) / K[1, 1] * z
    cam = np.stack([x, -y, -z], 1)  # OpenCV pixel rays -> OpenGL camera axes
    pts = cam @ c2w[:3, :3].T + c2w[:3, 3]
    return pts[ok], np.nonzero(ok)[0]


def voxel_merge(points: np.ndarray, colors: np.ndarray, labels: np.ndarray, voxel: float = 0.02):
    """One point per occupied voxel: mean position and colour, majority label."""
    keys = np.floor(points / voxel).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    n = len(counts)
    pos = np.zeros((n, 3))
    col = np.zeros((n, 3))
    np.add.at(pos, inv, points)
    np.add.at(col, inv, colors.astype(np.float64))
    pos /= counts[:, None]
    col /= counts[:, None]
    # majority label per voxel
    order = np.lexsort((labels, inv))
    inv_s, lab_s = inv[order], labels[order]
    change = np.r_[True, (inv_s[1:] != inv_s[:-1]) | (lab_s[1:] != lab_s[:-1])]
    run_start = np.nonzero(change)[0]
    run_len = np.diff(np.r_[run_start, len(inv_s)])
    run_vox, run_lab = inv_s[run_start], lab_s[run_start]
    best = np.zeros(n, np.int64)
    best_len = np.zeros(n, np.int64)
    for vx, lb, ln in zip(run_vox, run_lab, run_len):
        if ln > best_len[vx]:
            best_len[vx], best[vx] = ln, lb
    return pos.astype(np.float32), col.round().astype(np.uint8), best.astype(np.int32)


def scan_point_cloud(scan: Scan, points_per_view: int = 8000, voxel: float = 0.02, seed: int = 0):
    """Merged cloud of a scan: about ``points_per_view`` random valid pixels per view, voxel-merged."""
    rng = np.random.default_rng([int(seed), 0x9C1])
    P, C, L = [], [], []
    for i in range(len(scan)):
        depth = scan.depth(i)
        if depth is None:
            continue
        pts, idx = backproject(depth, scan.K, scan.c2w[i])
        if len(idx) > points_per_view:
            keep = rng.choice(len(idx), points_per_view, replace=False)
            pts, idx = pts[keep], idx[keep]
        P.append(pts)
        C.append(scan.rgb(i).reshape(-1, 3)[idx])
        lab = scan.labels(i)
        L.append(lab.reshape(-1)[idx] if lab is not None else np.zeros(len(idx), np.int32))
    return voxel_merge(np.concatenate(P), np.concatenate(C), np.concatenate(L), voxel)
