"""The EWA projection of 3D Gaussians into one camera on the CPU, forward and backward, as compiled loops (numba),
with the screen radii and the visibility the compositing needs.

The same values as ``rasterizer_torch.project`` followed by the rasteriser's conic and radii (the reference a test
checks these against, value and gradient): camera point ``p = R m + t``; covariance ``J R (Rq S)(Rq S)' R' J'``
plus the 0.3 px low-pass, with gsplat's frustum clamp of ``x / z`` and ``y / z`` to 1.3 half-widths inside J;
conic = its inverse; screen mean ``(fx x / z + cx, fy y / z + cy)``; depth ``z``; radii ``ceil(3 sqrt(cov))`` per
axis; kept where ``near < z < far``, the covariance's determinant is positive and the 3-sigma box touches the
image. The torch ops build a dozen [N,3,3] tensors a camera and autograd keeps them; a loop does each Gaussian
in registers (20k random Gaussians, one core: forward 1.0 ms against 9.5 ms, forward + backward 4.9 against 19 ms).
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit, prange

from mobipi_pipeline.splats.kernel_threads import as_array, run_on_torch_threads


@njit(cache=True)
def _mm(A, B):
    """A B of 3x3 matrices held row-major in 9-tuples (no allocation: a loop body over Gaussians stays in
    registers)."""
    return (A[0] * B[0] + A[1] * B[3] + A[2] * B[6], A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
            A[0] * B[2] + A[1] * B[5] + A[2] * B[8], A[3] * B[0] + A[4] * B[3] + A[5] * B[6],
            A[3] * B[1] + A[4] * B[4] + A[5] * B[7], A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[3] + A[8] * B[6], A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
            A[6] * B[2] + A[7] * B[5] + A[8] * B[8])


@njit(cache=True)
def _tr(A):
    return (A[0], A[3], A[6], A[1], A[4], A[7], A[2], A[5], A[8])


@njit(cache=True)
def _gaussian(means, quats, scales, W, t, i, fx, fy, lim_x, lim_y, near, far):
    """Gaussian i in the camera: (camera point, valid, zs, tx, ty, clamped in x, clamped in y, J as a 3x3 tuple
    with a zero last row, camera covariance, the unit quaternion, its norm, Rq) as ``project`` builds them."""
    m0, m1, m2 = float(means[i, 0]), float(means[i, 1]), float(means[i, 2])
    p = (W[0] * m0 + W[1] * m1 + W[2] * m2 + t[0], W[3] * m0 + W[4] * m1 + W[5] * m2 + t[1],
         W[6] * m0 + W[7] * m1 + W[8] * m2 + t[2])
    z = p[2]
    valid = near < z < far
    zs = z if valid else 1.0
    ux, uy = p[0] / zs, p[1] / zs
    kx, ky = min(max(ux, -lim_x), lim_x), min(max(uy, -lim_y), lim_y)
    tx, ty = zs * kx, zs * ky
    J = (fx / zs, 0.0, -fx * tx / (zs * zs), 0.0, fy / zs, -fy * ty / (zs * zs), 0.0, 0.0, 0.0)
    n = np.sqrt(float(quats[i, 0]) ** 2 + float(quats[i, 1]) ** 2 + float(quats[i, 2]) ** 2
                + float(quats[i, 3]) ** 2)
    w, x, y, zq = quats[i, 0] / n, quats[i, 1] / n, quats[i, 2] / n, quats[i, 3] / n
    Rq = (1 - 2 * (y * y + zq * zq), 2 * (x * y - w * zq), 2 * (x * zq + w * y),
          2 * (x * y + w * zq), 1 - 2 * (x * x + zq * zq), 2 * (y * zq - w * x),
          2 * (x * zq - w * y), 2 * (y * zq + w * x), 1 - 2 * (x * x + y * y))
    s0, s1, s2 = float(scales[i, 0]), float(scales[i, 1]), float(scales[i, 2])
    M = (Rq[0] * s0, Rq[1] * s1, Rq[2] * s2, Rq[3] * s0, Rq[4] * s1, Rq[5] * s2, Rq[6] * s0, Rq[7] * s1, Rq[8] * s2)
    WM = _mm(W, M)
    cov = _mm(WM, _tr(WM))
    return p, valid, zs, tx, ty, ux != kx, uy != ky, J, cov, (w, x, y, zq), n, Rq, M


@njit(parallel=True, cache=True)
def _forward(means, quats, scales, Wa, ta, fx, fy, cx, cy, width, height, near, far, eps2d):
    N = len(means)
    dt = means.dtype
    mean2, conic = np.empty((N, 2), dt), np.empty((N, 3), dt)
    depth, radii = np.empty(N, dt), np.zeros((N, 2), np.int32)
    keep = np.zeros(N, np.bool_)
    W = (Wa[0, 0], Wa[0, 1], Wa[0, 2], Wa[1, 0], Wa[1, 1], Wa[1, 2], Wa[2, 0], Wa[2, 1], Wa[2, 2])
    t = (ta[0], ta[1], ta[2])
    lim_x, lim_y = 1.3 * 0.5 * width / fx, 1.3 * 0.5 * height / fy
    for i in prange(N):
        p, valid, zs, _, _, _, _, J, cov, _, _, _, _ = _gaussian(means, quats, scales, W, t, i, fx, fy, lim_x,
                                                                 lim_y, near, far)
        c2 = _mm(_mm(J, cov), _tr(J))
        a, b, c = c2[0] + eps2d, c2[1], c2[4] + eps2d
        det = a * c - b * b
        valid = valid and det > 0.0
        if not valid:
            det = 1.0
        conic[i, 0], conic[i, 1], conic[i, 2] = c / det, -b / det, a / det
        u, v = fx * p[0] / zs + cx, fy * p[1] / zs + cy
        mean2[i, 0], mean2[i, 1] = u, v
        depth[i] = p[2]
        rx, ry = np.ceil(3.0 * np.sqrt(max(a, 0.0))), np.ceil(3.0 * np.sqrt(max(c, 0.0)))
        if valid and rx > 0 and ry > 0 and u + rx > 0 and u - rx < width and v + ry > 0 and v - ry < height:
            keep[i] = True
            radii[i, 0], radii[i, 1] = int(rx), int(ry)
    return mean2, conic, depth, radii, keep


@njit(parallel=True, cache=True)
def _backward(means, quats, scales, Wa, ta, fx, fy, width, height, near, far, eps2d, g_mean2, g_conic, g_depth):
    """d/d means [N,3], d/d quats [N,4], d/d scales [N,3] from the gradients of screen means, conics and depths."""
    N = len(means)
    dt = means.dtype
    g_means, g_quats, g_scales = np.zeros((N, 3), dt), np.zeros((N, 4), dt), np.zeros((N, 3), dt)
    W = (Wa[0, 0], Wa[0, 1], Wa[0, 2], Wa[1, 0], Wa[1, 1], Wa[1, 2], Wa[2, 0], Wa[2, 1], Wa[2, 2])
    t = (ta[0], ta[1], ta[2])
    lim_x, lim_y = 1.3 * 0.5 * width / fx, 1.3 * 0.5 * height / fy
    for i in prange(N):
        p, valid, zs, tx, ty, clamp_x, clamp_y, J, cov, q, n, Rq, M = _gaussian(
            means, quats, scales, W, t, i, fx, fy, lim_x, lim_y, near, far)
        c2 = _mm(_mm(J, cov), _tr(J))
        a, b, c = c2[0] + eps2d, c2[1], c2[4] + eps2d
        det = a * c - b * b
        gq0, gq1, gq2 = float(g_conic[i, 0]), float(g_conic[i, 1]), float(g_conic[i, 2])
        # the conic (c, -b, a) / det -> the 2D covariance (b: its one off-diagonal value the torch graph reads)
        if valid and det > 0.0:
            d2 = det * det
            ga = -c * c / d2 * gq0 + b * c / d2 * gq1 + (1.0 / det - a * c / d2) * gq2
            gb = 2.0 * b * c / d2 * gq0 + (-1.0 / det - 2.0 * b * b / d2) * gq1 + 2.0 * a * b / d2 * gq2
            gc = (1.0 / det - a * c / d2) * gq0 + a * b / d2 * gq1 - a * a / d2 * gq2
        else:  # det replaced by 1
            ga, gb, gc = gq2, -gq1, gq0
        GS = (ga, 0.5 * gb, 0.0, 0.5 * gb, gc, 0.0, 0.0, 0.0, 0.0)  # d/d cov2, symmetric
        # cov2 = J cov J' -> cov and J; cov = (W M)(W M)' -> M = Rq diag(s) -> Rq and s
        GC = _mm(_mm(_tr(J), GS), J)
        GJ = _mm(_mm(GS, J), cov)  # (times 2)
        GM = _mm(_mm(_mm(_tr(W), GC), W), M)  # (times 2)
        s = (float(scales[i, 0]), float(scales[i, 1]), float(scales[i, 2]))
        for k in range(3):
            g_scales[i, k] = 2.0 * (GM[k] * Rq[k] + GM[3 + k] * Rq[3 + k] + GM[6 + k] * Rq[6 + k])
        G = (2 * GM[0] * s[0], 2 * GM[1] * s[1], 2 * GM[2] * s[2], 2 * GM[3] * s[0], 2 * GM[4] * s[1],
             2 * GM[5] * s[2], 2 * GM[6] * s[0], 2 * GM[7] * s[1], 2 * GM[8] * s[2])  # d/d Rq
        w, x, y, z = q
        gw = 2 * (x * (G[7] - G[5]) + y * (G[2] - G[6]) + z * (G[3] - G[1]))
        gx = 2 * (-2 * x * (G[4] + G[8]) + y * (G[3] + G[1]) + z * (G[6] + G[2]) + w * (G[7] - G[5]))
        gy = 2 * (x * (G[3] + G[1]) - 2 * y * (G[0] + G[8]) + z * (G[7] + G[5]) + w * (G[2] - G[6]))
        gz = 2 * (x * (G[6] + G[2]) + y * (G[7] + G[5]) - 2 * z * (G[0] + G[4]) + w * (G[3] - G[1]))
        dot = gw * w + gx * x + gy * y + gz * z  # the quaternion's normalisation
        g_quats[i, 0], g_quats[i, 1] = (gw - w * dot) / n, (gx - x * dot) / n
        g_quats[i, 2], g_quats[i, 3] = (gy - y * dot) / n, (gz - z * dot) / n
        # J of (zs, tx, ty) and the screen mean of (x, y, zs), tx = zs clamp(x / zs) -> the camera point
        z2, z3 = zs * zs, zs * zs * zs
        g_zs = 2 * (-fx / z2 * GJ[0] + 2 * fx * tx / z3 * GJ[2] - fy / z2 * GJ[4] + 2 * fy * ty / z3 * GJ[5])
        g_tx, g_ty = -2 * fx / z2 * GJ[2], -2 * fy / z2 * GJ[5]
        gu, gv = float(g_mean2[i, 0]), float(g_mean2[i, 1])
        gp0, gp1 = gu * fx / zs, gv * fy / zs
        g_zs += -gu * fx * p[0] / z2 - gv * fy * p[1] / z2
        if clamp_x:
            g_zs += g_tx * (tx / zs)
        else:
            gp0 += g_tx
        if clamp_y:
            g_zs += g_ty * (ty / zs)
        else:
            gp1 += g_ty
        gp2 = float(g_depth[i]) + (g_zs if valid else 0.0)
        for k in range(3):  # p = W m + t
            g_means[i, k] = W[k] * gp0 + W[3 + k] * gp1 + W[6 + k] * gp2
    return g_means, g_quats, g_scales


class _Project(torch.autograd.Function):
    @staticmethod
    def forward(ctx, means, quats, scales, camera):
        arrays = (as_array(means), as_array(quats), as_array(scales))
        mean2, conic, depth, radii, keep = run_on_torch_threads(_forward, *arrays, *camera)
        ctx.arrays, ctx.camera = arrays, camera
        radii, keep = torch.from_numpy(radii), torch.from_numpy(keep)
        ctx.mark_non_differentiable(radii, keep)
        return torch.from_numpy(mean2), torch.from_numpy(conic), torch.from_numpy(depth), radii, keep

    @staticmethod
    def backward(ctx, g_mean2, g_conic, g_depth, _radii, _keep):
        means = ctx.arrays[0]
        zeros = lambda *s: np.zeros(s, means.dtype)  # noqa: E731
        n = len(means)
        g_mean2 = zeros(n, 2) if g_mean2 is None else as_array(g_mean2)
        g_conic = zeros(n, 3) if g_conic is None else as_array(g_conic)
        g_depth = zeros(n) if g_depth is None else as_array(g_depth)
        W, t, fx, fy, _, _, width, height, near, far, eps2d = ctx.camera
        grads = run_on_torch_threads(_backward, *ctx.arrays, W, t, fx, fy, width, height, near, far, eps2d,
                                     g_mean2, g_conic, g_depth)
        return (*(torch.from_numpy(g) for g in grads), None)


def project(means, quats, scales, viewmat, K, width: int, height: int, near_plane: float = 0.01,
            far_plane: float = 1e10, eps2d: float = 0.3):
    """Screen means [N,2], conics [N,3], depths [N] (differentiable in means, quats and scales), radii [N,2] int32
    and the kept mask [N] of one camera (viewmat [4,4] world->camera, K [3,3]); CPU tensors."""
    vm = viewmat.detach().double().numpy()
    k = K.detach().double().numpy()
    camera = (np.ascontiguousarray(vm[:3, :3]), np.ascontiguousarray(vm[:3, 3]), float(k[0, 0]), float(k[1, 1]),
              float(k[0, 2]), float(k[1, 2]), int(width), int(height), float(near_plane), float(far_plane), float(eps2d))
    mean2, conic, depth, radii, keep = _Project.apply(means, quats, scales, camera)
    return mean2, conic, depth, radii, keep


def compile_kernels() -> None:
    """Compiles (or loads from numba's cache) the kernels for float32 and float64."""
    W, t = np.eye(3), np.array([0.0, 0.0, 2.0])
    for dt in (np.float32, np.float64):
        m, q, s = np.zeros((1, 3), dt), np.array([[1.0, 0, 0, 0]], dt), np.full((1, 3), 0.1, dt)
        _forward(m, q, s, W, t, 50.0, 50.0, 32.0, 32.0, 64, 64, 0.01, 1e10, 0.3)
        g = np.ones((1, 2), dt), np.ones((1, 3), dt), np.ones(1, dt)
        _backward(m, q, s, W, t, 50.0, 50.0, 64, 64, 0.01, 1e10, 0.3, *g)
