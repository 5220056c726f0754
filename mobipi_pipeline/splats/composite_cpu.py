"""Front-to-back alpha compositing of depth-sorted, tile-binned screen-space Gaussians on the CPU, forward and
backward, as compiled loops (numba, already installed as robosuite's dependency).

The same sums as the dense per-tile tensors of ``rasterizer_torch.composite_dense`` (the reference a test checks
these against, value and gradient): for each pixel, the Gaussians of its tile in depth order, power
``-(a dx^2 + c dy^2)/2 - b dx dy``, ``alpha = min(0.99, o exp(power))``, skipped where power > 0 or alpha < 1/255;
colour ``sum_i alpha_i T_i f_i`` and the transmittance ``T = prod (1 - alpha_i)`` left. A loop visits each
pixel-Gaussian pair once and skips most of them after a few operations; the dense path builds a dozen tensors of
every pair and autograd keeps them for the backward pass. The backward pass recomputes each pixel's alphas and
goes back to front (no stored per-pair state); gradients are written per tile entry and summed per Gaussian by
the caller (tiles run in parallel on torch's thread count).
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit, prange

from mobipi_pipeline.splats.kernel_threads import as_array, run_on_torch_threads

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
POWER_MIN = -30.0  # as rasterizer_torch: below it alpha < ALPHA_MIN for any opacity <= 1


@njit(cache=True)
def bin_tiles(x0, x1, y0, y1, n_tx, n_ty):
    """Tile lists of Gaussians given in depth order, each covering tiles x0..x1 by y0..y1 (inclusive): offsets
    [n_tiles + 1] and the Gaussians' indices [E], each tile's in depth order."""
    n_tiles = n_tx * n_ty
    offsets = np.zeros(n_tiles + 1, np.int64)
    for g in range(len(x0)):
        for ty in range(y0[g], y1[g] + 1):
            for tx in range(x0[g], x1[g] + 1):
                offsets[ty * n_tx + tx + 1] += 1
    for t in range(n_tiles):
        offsets[t + 1] += offsets[t]
    ids = np.empty(offsets[n_tiles], np.int64)
    fill = offsets[:n_tiles].copy()
    for g in range(len(x0)):
        for ty in range(y0[g], y1[g] + 1):
            for tx in range(x0[g], x1[g] + 1):
                t = ty * n_tx + tx
                ids[fill[t]] = g
                fill[t] += 1
    return offsets, ids


@njit(cache=True)
def _extents(conic, op):
    """Per Gaussian, the half-widths in x and y of the ellipse where its alpha reaches ALPHA_MIN (-1 where it
    never does): alpha >= ALPHA_MIN <=> q = d' conic d <= 2 ln(op / ALPHA_MIN), an ellipse whose half-width in x is
    sqrt(q0 cov_xx), cov = conic^-1."""
    n = len(op)
    ext = np.empty((n, 2), np.float64)
    for g in range(n):
        a, b, c = conic[g, 0], conic[g, 1], conic[g, 2]
        det = a * c - b * b
        q0 = 2.0 * np.log(max(op[g], 1e-30) / ALPHA_MIN)
        if q0 <= 0.0 or det <= 0.0:
            ext[g, 0] = ext[g, 1] = -1.0
        else:
            ext[g, 0] = np.sqrt(q0 * c / det)
            ext[g, 1] = np.sqrt(q0 * a / det)
    return ext


@njit(cache=True)
def _box(mu, ext, g, x_lo, x_hi, y_lo, y_hi):
    """The pixels of [x_lo, x_hi) x [y_lo, y_hi) whose centre can lie in Gaussian g's ellipse (one pixel of slack:
    the alpha test itself decides), as (x0, x1, y0, y1), empty where x1 <= x0 or y1 <= y0."""
    if ext[g, 0] < 0.0:
        return 0, 0, 0, 0
    x0 = max(x_lo, int(np.floor(mu[g, 0] - ext[g, 0] - 0.5)) - 1)
    x1 = min(x_hi, int(np.ceil(mu[g, 0] + ext[g, 0] - 0.5)) + 2)
    y0 = max(y_lo, int(np.floor(mu[g, 1] - ext[g, 1] - 0.5)) - 1)
    y1 = min(y_hi, int(np.ceil(mu[g, 1] + ext[g, 1] - 0.5)) + 2)
    return x0, x1, y0, y1


@njit(cache=True)
def _tile(t, n_tx, tile, width, height):
    """Tile t's pixel ranges [x_lo, x_hi) x [y_lo, y_hi) (the last row and column may be partial)."""
    x_lo, y_lo = (t % n_tx) * tile, (t // n_tx) * tile
    return x_lo, min(x_lo + tile, width), y_lo, min(y_lo + tile, height)


@njit(cache=True)
def _alpha(o, a, b, c, dx, dy):
    """(alpha, exp(power)) of a Gaussian (opacity o, conic a, b, c) at pixel offset (dx, dy); alpha 0 where the
    pair is skipped (power > 0 or alpha < ALPHA_MIN)."""
    power = -0.5 * (a * dx * dx + c * dy * dy) - b * dx * dy
    if power > 0.0:
        return 0.0, 0.0
    ep = np.exp(max(power, POWER_MIN))
    alpha = min(o * ep, ALPHA_MAX)
    if alpha < ALPHA_MIN:
        return 0.0, 0.0
    return alpha, ep


@njit(parallel=True, cache=True)
def _forward(mu, conic, op, feat, offsets, ids, width, height, tile):
    D = feat.shape[1]
    out = np.zeros((height, width, D), feat.dtype)
    trans = np.ones((height, width), feat.dtype)
    ext = _extents(conic, op)
    n_tx = (width + tile - 1) // tile
    n_tiles = len(offsets) - 1
    for t in prange(n_tiles):
        s, e = offsets[t], offsets[t + 1]
        if s == e:
            continue
        x_lo, x_hi, y_lo, y_hi = _tile(t, n_tx, tile, width, height)
        T = np.ones((y_hi - y_lo, x_hi - x_lo))
        acc = np.zeros((y_hi - y_lo, x_hi - x_lo, D))
        for k in range(s, e):
            g = ids[k]
            x0, x1, y0, y1 = _box(mu, ext, g, x_lo, x_hi, y_lo, y_hi)
            a, b, c, o = conic[g, 0], conic[g, 1], conic[g, 2], op[g]
            for py in range(y0, y1):
                dy = py + 0.5 - mu[g, 1]
                for px in range(x0, x1):
                    dx = px + 0.5 - mu[g, 0]
                    alpha, _ = _alpha(o, a, b, c, dx, dy)
                    if alpha == 0.0:
                        continue
                    w = alpha * T[py - y_lo, px - x_lo]
                    for d in range(D):
                        acc[py - y_lo, px - x_lo, d] += w * feat[g, d]
                    T[py - y_lo, px - x_lo] *= 1.0 - alpha
        out[y_lo:y_hi, x_lo:x_hi] = acc
        trans[y_lo:y_hi, x_lo:x_hi] = T
    return out, trans


@njit(parallel=True, cache=True)
def _backward(mu, conic, op, feat, offsets, ids, width, height, tile, g_out, g_trans):
    """Per tile entry k (Gaussian ids[k] in its tile): d/d mean [E,2], d/d conic [E,3], d/d opacity [E], d/d feat
    [E,D]. Each tile is swept front to back once more (each pixel's T before each Gaussian kept), then back to
    front with the gradients."""
    D = feat.shape[1]
    E = len(ids)
    dt = feat.dtype
    g_mu, g_conic = np.zeros((E, 2), dt), np.zeros((E, 3), dt)
    g_op, g_feat = np.zeros(E, dt), np.zeros((E, D), dt)
    ext = _extents(conic, op)
    n_tx = (width + tile - 1) // tile
    n_tiles = len(offsets) - 1
    for t in prange(n_tiles):
        s, e = offsets[t], offsets[t + 1]
        if s == e:
            continue
        x_lo, x_hi, y_lo, y_hi = _tile(t, n_tx, tile, width, height)
        n_pairs = 0
        for k in range(s, e):
            x0, x1, y0, y1 = _box(mu, ext, ids[k], x_lo, x_hi, y_lo, y_hi)
            if x1 > x0 and y1 > y0:
                n_pairs += (x1 - x0) * (y1 - y0)
        t_before = np.empty(n_pairs)  # T in front of each (Gaussian, pixel) pair visited, in visiting order
        T = np.ones((y_hi - y_lo, x_hi - x_lo))
        i = 0
        for k in range(s, e):
            g = ids[k]
            x0, x1, y0, y1 = _box(mu, ext, g, x_lo, x_hi, y_lo, y_hi)
            a, b, c, o = conic[g, 0], conic[g, 1], conic[g, 2], op[g]
            for py in range(y0, y1):
                dy = py + 0.5 - mu[g, 1]
                for px in range(x0, x1):
                    dx = px + 0.5 - mu[g, 0]
                    t_before[i] = T[py - y_lo, px - x_lo]
                    i += 1
                    alpha, _ = _alpha(o, a, b, c, dx, dy)
                    if alpha == 0.0:
                        continue
                    T[py - y_lo, px - x_lo] *= 1.0 - alpha
        # d L / d T_final x T_final per pixel (each alpha's share of it below), and the sum over the Gaussians
        # behind of w_k (f_k . g)
        tail = np.empty((y_hi - y_lo, x_hi - x_lo))
        for py in range(y_lo, y_hi):
            for px in range(x_lo, x_hi):
                tail[py - y_lo, px - x_lo] = g_trans[py, px] * T[py - y_lo, px - x_lo]
        acc = np.zeros((y_hi - y_lo, x_hi - x_lo))
        for k in range(e - 1, s - 1, -1):
            g = ids[k]
            x0, x1, y0, y1 = _box(mu, ext, g, x_lo, x_hi, y_lo, y_hi)
            if x1 <= x0 or y1 <= y0:
                continue
            i -= (x1 - x0) * (y1 - y0)
            j = i
            a, b, c, o = conic[g, 0], conic[g, 1], conic[g, 2], op[g]
            gm0 = gm1 = gc0 = gc1 = gc2 = go = 0.0
            for py in range(y0, y1):
                dy = py + 0.5 - mu[g, 1]
                for px in range(x0, x1):
                    dx = px + 0.5 - mu[g, 0]
                    Tj = t_before[j]
                    j += 1
                    alpha, ep = _alpha(o, a, b, c, dx, dy)
                    if alpha == 0.0:
                        continue
                    w = alpha * Tj
                    fg = 0.0
                    for d in range(D):
                        gd = g_out[py, px, d]
                        fg += feat[g, d] * gd
                        g_feat[k, d] += w * gd
                    q = acc[py - y_lo, px - x_lo]
                    g_alpha = Tj * fg - (q + tail[py - y_lo, px - x_lo]) / (1.0 - alpha)
                    acc[py - y_lo, px - x_lo] = q + w * fg
                    if o * ep > ALPHA_MAX:  # clamped: no gradient through alpha
                        continue
                    go += g_alpha * ep
                    g_pow = g_alpha * alpha
                    gc0 += -0.5 * dx * dx * g_pow
                    gc1 += -dx * dy * g_pow
                    gc2 += -0.5 * dy * dy * g_pow
                    gm0 += (a * dx + b * dy) * g_pow
                    gm1 += (c * dy + b * dx) * g_pow
            g_mu[k, 0], g_mu[k, 1] = gm0, gm1
            g_conic[k, 0], g_conic[k, 1], g_conic[k, 2] = gc0, gc1, gc2
            g_op[k] = go
    return g_mu, g_conic, g_op, g_feat


class _Composite(torch.autograd.Function):
    @staticmethod
    def forward(ctx, mu, conic, op, feat, offsets, ids, width, height, tile):
        arrays = (as_array(mu), as_array(conic), as_array(op), as_array(feat))
        out, trans = run_on_torch_threads(_forward, *arrays, offsets, ids, width, height, tile)
        ctx.arrays, ctx.bins = arrays, (offsets, ids, width, height, tile)
        return torch.from_numpy(out), torch.from_numpy(trans)

    @staticmethod
    def backward(ctx, g_out, g_trans):
        offsets, ids, width, height, tile = ctx.bins
        mu = ctx.arrays[0]
        dt = mu.dtype
        g_out = np.zeros((height, width, ctx.arrays[3].shape[1]), dt) if g_out is None else as_array(g_out)
        g_trans = np.zeros((height, width), dt) if g_trans is None else as_array(g_trans)
        per_entry = run_on_torch_threads(_backward, *ctx.arrays, offsets, ids, width, height, tile, g_out, g_trans)
        index = torch.from_numpy(ids)
        grads = [torch.from_numpy(p).new_zeros(a.shape).index_add_(0, index, torch.from_numpy(p))
                 for a, p in zip(ctx.arrays, per_entry)]
        return (*grads, None, None, None, None, None)


def composite(mu, conic, op, feat, x0, x1, y0, y1, width: int, height: int, tile: int):
    """Colour [H,W,D] and transmittance [H,W] of Gaussians in depth order (screen means [M,2], conics [M,3],
    opacities [M], features [M,D]) over their tile ranges x0..x1, y0..y1 (inclusive); differentiable in the
    first four."""
    n_tx, n_ty = (width + tile - 1) // tile, (height + tile - 1) // tile
    offsets, ids = bin_tiles(*(np.ascontiguousarray(v.detach().numpy().astype(np.int64)) for v in (x0, x1, y0, y1)),
                             n_tx, n_ty)
    return _Composite.apply(mu, conic, op, feat, offsets, ids, width, height, tile)


def compile_kernels() -> None:
    """Compiles (or loads from numba's cache beside this file) the kernels for float32 and float64: ~30 s of
    CPU the first time (scripts/setup.sh does it once), a fraction of a second after."""
    for dt in (np.float32, np.float64):
        mu, conic = np.array([[4.0, 4.0]], dt), np.array([[0.5, 0.0, 0.5]], dt)
        op, feat = np.array([0.5], dt), np.ones((1, 2), dt)
        offsets, ids = bin_tiles(*(np.zeros(1, np.int64),) * 4, 1, 1)
        _forward(mu, conic, op, feat, offsets, ids, 8, 8, 16)
        _backward(mu, conic, op, feat, offsets, ids, 8, 8, 16, np.ones((8, 8, 2), dt), np.ones((8, 8), dt))
