"""Pure-PyTorch 3D Gaussian rasteriser with gsplat's ``rasterization`` signature (the arguments we use).

    renders, alphas, meta = rasterization(means [N,3], quats [N,4] (wxyz), scales [N,3], opacities [N],
                                          colors [N,D] or [C,N,D], viewmats [C,4,4] (world->camera, OpenCV),
                                          Ks [C,3,3], width, height, render_mode="RGB"|"D"|"ED"|"RGB+D"|"RGB+ED",
                                          backgrounds [C,D] or None)
    renders: [C,H,W,D] (+1 depth channel for the +D / +ED modes), alphas: [C,H,W,1]
    meta: means2d [C,N,2] (non-leaf, for densification gradients), radii [C,N,2] int32, depths [C,N],
          conics [C,N,3], opacities [C,N], width, height, n_cameras, gaussian_ids None (not packed)

Steps as gsplat's classic mode: projection with the EWA Jacobian (with gsplat's frustum clamp) and a 0.3 px
low-pass, 3-sigma screen radii, 16 px tile binning, per-tile depth sort, front-to-back alpha compositing with
alpha = min(0.99, o * exp(-q/2)) and alpha < 1/255 skipped. On the CPU the projection and the compositing are
compiled loops (``project_cpu``, ``composite_cpu``; forward and backward: a 64 px training view 0.053 s against
0.19 s with torch ops, 16 views at 112 px 0.27 s against 1.06 s, one core); elsewhere, and as the reference a test
checks them against, torch ops with autograd (``screen_space``, ``composite_dense``). Used on machines without
CUDA; a GPU test checks it against gsplat.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
# exp's argument is clamped here first: below it alpha < ALPHA_MIN for any opacity <= 1 (so the pixel is skipped,
# value and gradient alike), and the CPU's exp takes ~10 times longer on arguments under about -88 (its
# underflow path): 0.47 against 4.4-5.2 ms per 512k values on one core, 12 of a 100-step training's 65 s
POWER_MIN = -30.0


def compile_cpu_kernels() -> None:
    """Compiles the CPU path's kernels (``project_cpu``, ``composite_cpu``) into numba's cache beside them, or loads
    them from it: ~40 s of CPU the first time (scripts/setup.sh runs it once), a fraction of a second after."""
    from mobipi_pipeline.splats import composite_cpu, project_cpu

    project_cpu.compile_kernels()
    composite_cpu.compile_kernels()


def quat_to_rotmat(quats: Tensor) -> Tensor:
    q = quats / quats.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1).reshape(q.shape[:-1] + (3, 3))


def project(means, quats, scales, viewmat, K, width, height, near_plane=0.01, far_plane=1e10, eps2d=0.3):
    """Screen-space means [N,2], covariances [N,2,2], depths [N] and a validity mask for one camera."""
    R, t = viewmat[:3, :3], viewmat[:3, 3]
    p = means @ R.T + t
    x, y, z = p.unbind(-1)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    Rq = quat_to_rotmat(quats)
    M = Rq * scales[:, None, :]
    cov3 = M @ M.transpose(1, 2)
    cov_cam = R @ cov3 @ R.T
    valid = (z > near_plane) & (z < far_plane)
    zs = torch.where(valid, z, torch.ones_like(z))
    lim_x = 1.3 * 0.5 * width / fx
    lim_y = 1.3 * 0.5 * height / fy
    tx = zs * torch.clamp(x / zs, -lim_x, lim_x)
    ty = zs * torch.clamp(y / zs, -lim_y, lim_y)
    zero = torch.zeros_like(zs)
    J = torch.stack([fx / zs, zero, -fx * tx / zs**2, zero, fy / zs, -fy * ty / zs**2], -1).reshape(-1, 2, 3)
    cov2 = J @ cov_cam @ J.transpose(1, 2)
    cov2 = cov2 + eps2d * torch.eye(2, dtype=means.dtype, device=means.device)
    mean2 = torch.stack([fx * x / zs + cx, fy * y / zs + cy], -1)
    return mean2, cov2, z, valid


def screen_space(means, quats, scales, viewmat, K, width, height, near_plane=0.01, far_plane=1e10, eps2d=0.3):
    """Screen means [N,2], conics [N,3], depths [N], radii [N,2] int32 (0 where not kept) and the kept mask [N]
    of one camera, as torch ops (autograd gives the backward pass; any device). ``project_cpu.project`` gives the
    same as compiled loops on the CPU."""
    mean2, cov2, z, valid = project(means, quats, scales, viewmat, K, width, height, near_plane, far_plane, eps2d)
    det = cov2[:, 0, 0] * cov2[:, 1, 1] - cov2[:, 0, 1] ** 2
    valid = valid & (det > 0)
    det = torch.where(valid, det, torch.ones_like(det))
    conic = torch.stack([cov2[:, 1, 1] / det, -cov2[:, 0, 1] / det, cov2[:, 0, 0] / det], -1)
    with torch.no_grad():
        rx = torch.ceil(3.0 * torch.sqrt(cov2[:, 0, 0].clamp(min=0)))
        ry = torch.ceil(3.0 * torch.sqrt(cov2[:, 1, 1].clamp(min=0)))
        inside = (mean2[:, 0] + rx > 0) & (mean2[:, 0] - rx < width) & (mean2[:, 1] + ry > 0) & (mean2[:, 1] - ry < height)
        keep = valid & inside & (rx > 0) & (ry > 0)
        radii = torch.stack([rx, ry], -1).to(torch.int32) * keep[:, None].to(torch.int32)
    return mean2, conic, z, radii, keep


def composite_dense(mu: Tensor, cn: Tensor, op: Tensor, feat: Tensor, x0: Tensor, x1: Tensor, y0: Tensor, y1: Tensor,
                    width: int, height: int, tile_size: int) -> tuple[Tensor, Tensor]:
    """Colour [H,W,D] and transmittance [H,W] of depth-sorted Gaussians (screen means, conics, opacities,
    features) over their tile ranges x0..x1, y0..y1: per tile, every pixel x Gaussian pair as dense tensors, the
    backward pass by autograd. On any device; the reference ``composite_cpu`` is checked against."""
    dtype, device = mu.dtype, mu.device
    ys, xs = torch.meshgrid(torch.arange(height, dtype=dtype, device=device) + 0.5,
                            torch.arange(width, dtype=dtype, device=device) + 0.5, indexing="ij")
    rows_out, rows_t = [], []
    for ty in range(math.ceil(height / tile_size)):
        row_c, row_t = [], []
        for tx in range(math.ceil(width / tile_size)):
            sel = torch.nonzero((x0 <= tx) & (x1 >= tx) & (y0 <= ty) & (y1 >= ty)).squeeze(1)
            py = ys[ty * tile_size:(ty + 1) * tile_size, tx * tile_size:(tx + 1) * tile_size]
            px = xs[ty * tile_size:(ty + 1) * tile_size, tx * tile_size:(tx + 1) * tile_size]
            th, tw = py.shape
            if len(sel) == 0:
                row_c.append(torch.zeros(th, tw, feat.shape[1], dtype=dtype, device=device))
                row_t.append(torch.ones(th, tw, dtype=dtype, device=device))
                continue
            dx = px.reshape(-1, 1) - mu[sel, 0][None]
            dy = py.reshape(-1, 1) - mu[sel, 1][None]
            a, b, cc = cn[sel, 0], cn[sel, 1], cn[sel, 2]
            power = -0.5 * (a * dx * dx + cc * dy * dy) - b * dx * dy
            alpha = torch.clamp(op[sel][None] * torch.exp(torch.clamp(power, min=POWER_MIN, max=0.0)), max=ALPHA_MAX)
            alpha = torch.where((alpha >= ALPHA_MIN) & (power <= 0), alpha, torch.zeros_like(alpha))
            trans = torch.cumprod(torch.cat([torch.ones_like(alpha[:, :1]), 1 - alpha], 1), 1)
            w = alpha * trans[:, :-1]
            row_c.append((w @ feat[sel]).reshape(th, tw, -1))
            row_t.append(trans[:, -1].reshape(th, tw))
        rows_out.append(torch.cat(row_c, 1))
        rows_t.append(torch.cat(row_t, 1))
    return torch.cat(rows_out, 0), torch.cat(rows_t, 0)


def rasterization(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, colors: Tensor, viewmats: Tensor,
                  Ks: Tensor, width: int, height: int, near_plane: float = 0.01, far_plane: float = 1e10,
                  render_mode: str = "RGB", backgrounds: Tensor | None = None, sh_degree: int | None = None,
                  packed: bool = False, tile_size: int = 16, eps2d: float = 0.3, rasterize_mode: str = "classic",
                  absgrad: bool = False, compositing: str = "auto", **unused):
    """``compositing``: "compiled" (the compiled loops of ``project_cpu`` and ``composite_cpu``, CPU tensors only),
    "dense" (``screen_space`` and ``composite_dense``: torch ops, any device) or "auto" (compiled on the CPU, dense
    elsewhere)."""
    if sh_degree is not None:
        raise NotImplementedError("the torch rasteriser takes plain colours (sh_degree=None)")
    if rasterize_mode != "classic":
        raise NotImplementedError("only rasterize_mode='classic'")
    if render_mode not in ("RGB", "D", "ED", "RGB+D", "RGB+ED"):
        raise ValueError(f"render_mode {render_mode!r}")
    N = means.shape[0]
    C = viewmats.shape[0]
    for name, t, shape in (("means", means, (N, 3)), ("quats", quats, (N, 4)), ("scales", scales, (N, 3)),
                           ("opacities", opacities, (N,))):
        if tuple(t.shape) != shape:
            raise ValueError(f"{name} has shape {tuple(t.shape)}, expected {shape}")
    if tuple(viewmats.shape[1:]) != (4, 4) or tuple(Ks.shape) != (C, 3, 3):
        raise ValueError(f"viewmats {tuple(viewmats.shape)} / Ks {tuple(Ks.shape)} must be [C,4,4] / [C,3,3]")
    if compositing not in ("auto", "compiled", "dense"):
        raise ValueError(f"compositing {compositing!r}: auto, compiled or dense")
    compiled = compositing == "compiled" or (compositing == "auto" and means.device.type == "cpu")
    screen = screen_space
    if compiled:
        from mobipi_pipeline.splats.composite_cpu import composite as composite_compiled
        from mobipi_pipeline.splats.project_cpu import project as project_compiled

        if not (viewmats.requires_grad or Ks.requires_grad):  # (the compiled projection has no camera gradient)
            screen = project_compiled
    want_depth = render_mode in ("D", "ED", "RGB+D", "RGB+ED")
    want_color = render_mode in ("RGB", "RGB+D", "RGB+ED")
    renders, alphas = [], []
    m2_all, radii_all, depths_all, conics_all, keeps = [], [], [], [], []
    for c in range(C):
        mean2, conic, z, radii, keep = screen(means, quats, scales, viewmats[c], Ks[c], width, height, near_plane,
                                              far_plane, eps2d)
        m2_all.append(mean2)
        radii_all.append(radii)
        depths_all.append(z)
        conics_all.append(conic)
        keeps.append(keep)
    # compositing reads the stacked screen means, so their gradient (used by densification) is populated
    means2d = torch.stack(m2_all)
    for c in range(C):
        col = colors[c] if colors.dim() == 3 else colors
        D = col.shape[-1] if want_color else 0
        mean2, z, conic, keep = means2d[c], depths_all[c], conics_all[c], keeps[c]
        rx, ry = radii_all[c].to(means.dtype).unbind(-1)
        out_c = torch.zeros(height, width, D + (1 if want_depth else 0), dtype=means.dtype, device=means.device)
        out_t = torch.ones(height, width, dtype=means.dtype, device=means.device)
        idx = torch.nonzero(keep).squeeze(1)
        if len(idx):
            order = idx[torch.argsort(z[idx].detach())]
            feats = [col[order]] if want_color else []
            if want_depth:
                feats.append(z[order, None])
            feat = torch.cat(feats, -1)
            mu, cn, op = mean2[order], conic[order], opacities[order]
            with torch.no_grad():
                x0 = ((mu[:, 0] - rx[order]) // tile_size).clamp(min=0)
                x1 = ((mu[:, 0] + rx[order]) // tile_size).clamp(max=(width - 1) // tile_size)
                y0 = ((mu[:, 1] - ry[order]) // tile_size).clamp(min=0)
                y1 = ((mu[:, 1] + ry[order]) // tile_size).clamp(max=(height - 1) // tile_size)
            fn = composite_compiled if compiled else composite_dense
            out_c, out_t = fn(mu, cn, op, feat, x0, x1, y0, y1, width, height, tile_size)
        alpha_img = 1.0 - out_t
        parts = []
        if want_color:
            rgb = out_c[..., :D]
            if backgrounds is not None:
                rgb = rgb + out_t[..., None] * backgrounds[c][None, None, :D]
            parts.append(rgb)
        if want_depth:
            d = out_c[..., -1:]
            if render_mode in ("ED", "RGB+ED"):
                d = d / alpha_img[..., None].clamp(min=1e-10)
            parts.append(d)
        renders.append(torch.cat(parts, -1))
        alphas.append(alpha_img[..., None])
    meta = {"means2d": means2d, "radii": torch.stack(radii_all), "depths": torch.stack(depths_all),
            "conics": torch.stack(conics_all), "opacities": opacities[None].expand(C, -1), "width": width,
            "height": height, "n_cameras": C, "tile_size": tile_size, "gaussian_ids": None, "camera_ids": None}
    return torch.stack(renders), torch.stack(alphas), meta
