"""Train a labelled 3D Gaussian splat from a scan (gsplat on CUDA, the torch rasteriser elsewhere).

Loss: L1 + 0.2 (1 - SSIM) on colour against the scan's background (``scan_background``), 0.1 x L1 on expected depth where the scan has
depth, 0.05 x cross-entropy of the rendered label probabilities where the scan has labels. Densification is
gsplat's ``DefaultStrategy`` (clone / split / prune from screen-space gradients), its schedule scaled to the
step budget. One view in 8 is held out for PSNR / SSIM / depth error (``heldout_indices``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from mobipi_pipeline.scans.nerfstudio_format import Scan
from mobipi_pipeline.splats.metrics import psnr, ssim
from mobipi_pipeline.splats.model import get_rasterizer, gl_c2w_to_viewmat, init_params, render

FUSED_ADAM = True  # (off: the foreach Adam, the update the splats were trained with before 2026-12-21)
LR = {"means": 1.6e-4, "scales": 5e-3, "quats": 1e-3, "opacities": 5e-2, "colors": 2.5e-3 * 4, "labels": 1e-2}


@dataclass
class SplatTrainResult:
    params: dict
    backend: str
    steps: int
    seconds: float
    n_gaussians: int
    heldout: dict
    init_heldout: dict
    history: list = field(default_factory=list)
    background: tuple = (1.0, 1.0, 1.0)


def _views(scan: Scan, device):
    rgb = torch.tensor(np.stack([scan.rgb(i) for i in range(len(scan))]), dtype=torch.float32, device=device) / 255.0
    dep = [scan.depth(i) for i in range(len(scan))]
    depth = torch.tensor(np.stack([d if d is not None else np.zeros(rgb.shape[1:3], np.float32) for d in dep]), device=device)
    lab = [scan.labels(i) for i in range(len(scan))]
    labels = torch.tensor(np.stack([l if l is not None else -np.ones(rgb.shape[1:3], np.int64) for l in lab]),
                          dtype=torch.long, device=device)
    viewmats = torch.tensor(gl_c2w_to_viewmat(scan.c2w), dtype=torch.float32, device=device)
    Ks = torch.tensor(np.repeat(scan.K[None], len(scan), 0), dtype=torch.float32, device=device)
    return rgb, depth, labels, viewmats, Ks


def scan_background(rgb: torch.Tensor, depth: torch.Tensor, min_fraction: float = 0.005) -> tuple:
    """The colour (r, g, b) in [0, 1] behind the scene: the median of the pixels with no depth (a simulated scan's
    sky beyond the far plane, black in the kitchens), or white where under ``min_fraction`` of the pixels have
    none (a scan without depth, or a closed room). Rendering a splat over white where the scan saw black sky
    cost test-1's held-out views 10 dB (docs/design/scans_and_splats.md)."""
    none = depth <= 0
    if bool(none.all()) or float(none.float().mean()) < min_fraction:
        return (1.0, 1.0, 1.0)
    return tuple(round(float(v), 4) for v in rgb[none].median(0).values)


def heldout_indices(n: int) -> list[int]:
    """One view in 8 held out, the k-th at 8 k + 4 + (k mod 4): a scan's views come 4 cameras a position, so
    the held-out views go through all four cameras (every 8th view would be camera 3 alone, the lowest one,
    looking up)."""
    return [i for i in (8 * k + 4 + k % 4 for k in range(n // 8)) if i < n] or [n - 1]


@torch.no_grad()
def evaluate(params, scan: Scan, idx: list[int], rasterize, device, views=None, background=1.0) -> dict:
    rgb, depth, labels, viewmats, Ks = views or _views(scan, device)
    w, h = scan.size
    ps, ss, de, la = [], [], [], []
    for i in idx:
        out, d, lp, _, _ = render(params, viewmats[i:i + 1], Ks[i:i + 1], w, h, rasterize, background=background)
        ps.append(psnr(out[0].clamp(0, 1), rgb[i]))
        ss.append(float(ssim(out[0].clamp(0, 1), rgb[i])))
        valid = depth[i] > 0
        de.append(float((d[0] - depth[i])[valid].abs().mean()) if valid.any() else float("nan"))
        lv = labels[i] >= 0
        if lp is not None and lv.any():
            la.append(float((lp[0].argmax(-1) == labels[i])[lv].float().mean()))
    return {"psnr": float(np.mean(ps)), "ssim": float(np.mean(ss)), "depth_l1_m": float(np.nanmean(de)),
            "label_accuracy": float(np.mean(la)) if la else float("nan"), "views": len(idx)}


def train_splat(scan: Scan, points: dict, steps: int, seed: int = 0, backend: str = "auto", batch: int = 1,
                progress: bool = False, densify: bool = True, log_every: int = 50, on_log=None) -> SplatTrainResult:
    from gsplat.strategy import DefaultStrategy

    from mobipi_pipeline.errors import InputError

    if steps < 1:
        raise InputError(f"splat training steps must be at least 1, got {steps}")
    if len(scan) < 2:
        raise InputError(f"scan {scan.root} has {len(scan)} view(s): a splat needs at least 2 (one is held out)")
    if len(points["xyz"]) == 0:
        raise InputError(f"scan {scan.root}: its point cloud (points.npz) is empty, nothing to start the splat from")
    torch.manual_seed(seed)
    rng = np.random.default_rng([int(seed), 0x59A7])
    rasterize, used = get_rasterizer(backend)
    device = "cuda" if used == "gsplat" else "cpu"
    views = _views(scan, device)
    rgb, depth, labels, viewmats, Ks = views
    w, h = scan.size
    n_labels = max(len(scan.label_names), int(points["label"].max()) + 1, 1)
    params = init_params(points["xyz"], points["rgb"], points["label"], n_labels, device)
    held = heldout_indices(len(scan))
    train_idx = [i for i in range(len(scan)) if i not in held]
    bg = scan_background(rgb, depth)
    init_metrics = evaluate(params, scan, held, rasterize, device, views, bg)
    scene_scale = float(np.linalg.norm(points["xyz"].max(0) - points["xyz"].min(0)) / 2)
    # fused Adam on CUDA: one kernel a parameter group instead of a handful (the same update to rounding)
    optim = {k: torch.optim.Adam([v], lr=LR[k] * (scene_scale if k == "means" else 1.0), eps=1e-15,
                                 fused=FUSED_ADAM and device == "cuda")
             for k, v in params.items()}
    strategy = DefaultStrategy(refine_start_iter=max(steps // 6, 20), refine_stop_iter=int(steps * 0.6),
                               refine_every=max(steps // 30, 10), reset_every=10**9, verbose=False)
    strategy.check_sanity(params, optim)
    state = strategy.initialize_state(scene_scale=scene_scale)
    history = []
    t0 = time.perf_counter()
    # every step's training views, drawn up front and copied once: a step then reads its row on the device
    all_ids = torch.as_tensor(np.stack([rng.choice(train_idx, size=min(batch, len(train_idx)), replace=False)
                                        for _ in range(steps)]), device=device)
    bar = tqdm(range(steps), desc="splat", disable=not progress)
    for step in bar:
        ids_t = all_ids[step]
        out, d, lp, _, meta = render(params, viewmats[ids_t], Ks[ids_t], w, h, rasterize, background=bg)
        if densify:
            strategy.step_pre_backward(params, optim, state, step, meta)
        target = rgb[ids_t]
        loss = (out - target).abs().mean() + 0.2 * (1 - ssim(out, target))
        # the depth and label terms as masked means (0 where no pixel has depth / a label): no host sync a step
        dep = depth[ids_t]
        dv = dep > 0
        loss = loss + 0.1 * ((d - dep).abs() * dv).sum() / dv.sum().clamp(min=1)
        if lp is not None:
            lab = labels[ids_t]
            lv = lab >= 0
            p = lp.gather(-1, lab.clamp(min=0)[..., None])[..., 0].clamp(min=1e-6)
            loss = loss + 0.05 * -(torch.log(p) * lv).sum() / lv.sum().clamp(min=1)
        loss.backward()
        for o in optim.values():
            o.step()
            o.zero_grad(set_to_none=True)
        if densify:
            strategy.step_post_backward(params, optim, state, step, meta, packed=False)
        if step % log_every == 0 or step == steps - 1:
            rec = {"step": step, "loss": float(loss.detach()), "gaussians": int(len(params["means"]))}
            history.append(rec)
            if on_log:
                on_log(rec)
            bar.set_postfix(loss=f"{rec['loss']:.4f}", n=len(params["means"]))
    if device == "cuda":
        torch.cuda.synchronize()
    seconds = time.perf_counter() - t0
    heldout = evaluate(params, scan, held, rasterize, device, views, bg)
    return SplatTrainResult(params=params, backend=used, steps=steps, seconds=seconds, n_gaussians=len(params["means"]),
                            heldout=heldout, init_heldout=init_metrics, history=history, background=bg)


