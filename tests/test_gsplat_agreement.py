"""On a CUDA machine: gsplat's rasterization and the project's torch rasteriser agree on the same Gaussians and
cameras (colour within 2e-3 mean / 5e-2 max absolute, expected depth within 1 cm median where alpha > 0.5), the
rasteriser's torch ops on the GPU and its compiled CPU kernels alike."""

import math

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.gpu
cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA (gsplat has no CPU path)")


def _scene(n=4000, seed=0, device="cuda"):
    g = torch.Generator().manual_seed(seed)
    means = torch.cat([(torch.rand(n, 2, generator=g) - 0.5) * 3, 2.5 + 2 * torch.rand(n, 1, generator=g)], 1)
    quats = torch.randn(n, 4, generator=g)
    scales = 0.01 + 0.05 * torch.rand(n, 3, generator=g)
    op = 0.2 + 0.7 * torch.rand(n, generator=g)
    col = torch.rand(n, 5, generator=g)  # RGB + two label channels
    C = 3
    vms = []
    for c in range(C):
        a = 0.15 * (c - 1)
        R = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        vm = torch.eye(4)
        vm[:3, :3] = R
        vm[:3, 3] = torch.tensor([0.1 * c, -0.05 * c, 0.2 * c])
        vms.append(vm)
    K = torch.tensor([[90.0, 0, 64], [0, 90.0, 64], [0, 0, 1]]).expand(C, 3, 3).contiguous()
    return [t.to(device) for t in (means, quats, scales, op, col, torch.stack(vms), K)]


@cuda
def test_gsplat_and_torch_rasterisers_agree():
    from gsplat import rasterization as gs_rast

    from mobipi_pipeline.splats.rasterizer_torch import rasterization as torch_rast

    means, quats, scales, op, col, vm, K = _scene()
    bg = torch.ones(vm.shape[0], col.shape[1], device="cuda")
    a, aa, ma = gs_rast(means, quats, scales, op, col, vm, K, 128, 128, render_mode="RGB+ED", backgrounds=bg, packed=False)
    b, bb, mb = torch_rast(means, quats, scales, op, col, vm, K, 128, 128, render_mode="RGB+ED", backgrounds=bg)
    d_col = (a[..., :-1] - b[..., :-1]).abs()
    mask = (aa[..., 0] > 0.5) & (bb[..., 0] > 0.5)
    d_dep = (a[..., -1] - b[..., -1]).abs()[mask]
    print(f"colour mean {d_col.mean():.2e} max {d_col.max():.2e}; alpha max {(aa - bb).abs().max():.2e}; "
          f"depth median {d_dep.median():.2e} m p99 {d_dep.quantile(0.99):.2e} m")
    assert float(d_col.mean()) < 2e-3 and float(d_col.max()) < 5e-2
    assert float(d_dep.median()) < 0.01
    both = ((ma["radii"] > 0).all(-1) & (mb["radii"] > 0).all(-1)).cpu().numpy()  # gsplat zeroes culled entries
    assert both.mean() > 0.9
    np.testing.assert_allclose(ma["means2d"].cpu().numpy()[both], mb["means2d"].detach().cpu().numpy()[both], atol=1e-2)
    # the CPU's compiled projection and compositing (what a machine without CUDA renders with) against gsplat too
    c, cc, mc = torch_rast(*(t.cpu() for t in (means, quats, scales, op, col, vm, K)), 128, 128,
                           render_mode="RGB+ED", backgrounds=bg.cpu(), compositing="compiled")
    d_cpu = (a[..., :-1].cpu() - c[..., :-1]).abs()
    mask = ((aa[..., 0] > 0.5).cpu() & (cc[..., 0] > 0.5))
    d_dep = (a[..., -1].cpu() - c[..., -1]).abs()[mask]
    print(f"compiled CPU path: colour mean {d_cpu.mean():.2e} max {d_cpu.max():.2e}; depth median {d_dep.median():.2e} m")
    assert float(d_cpu.mean()) < 2e-3 and float(d_cpu.max()) < 5e-2 and float(d_dep.median()) < 0.01
    # and the same rasteriser's torch ops on the GPU (float32 on both; the CPU's projection computes in float64)
    d_ops = (b[..., :-1].cpu() - c[..., :-1]).abs()
    d_ops_dep = (b[..., -1].cpu() - c[..., -1]).abs()[mask]
    print(f"compiled CPU path vs torch ops on the GPU: colour max {d_ops.max():.2e}; depth max {d_ops_dep.max():.2e} m")
    assert float(d_ops.max()) < 2e-3 and float(d_ops_dep.max()) < 2e-3


@cuda
def test_score_renders_agree_across_backends():
    """What the score sees: ``SplatRenderer.render_target`` through gsplat and through the torch rasteriser (RGB
    within 2 uint8 levels on average, visible fractions within 1 % of the image, the target's coverage of each
    cell of an 8 x 8 grid within 5 %)."""
    from mobipi_pipeline.score.renderers import SplatRenderer

    g = torch.Generator().manual_seed(1)
    n = 3000
    means = torch.cat([1.0 + 2.0 * torch.rand(n, 1, generator=g), 2.0 * torch.rand(n, 1, generator=g) - 1.0,
                       2.0 * torch.rand(n, 1, generator=g)], 1)  # in front of a base at the origin facing +x
    labels = torch.full((n, 3), -4.0)
    labels[torch.arange(n), (means[:, 1] > 0).long() + (means[:, 0] > 2).long()] = 4.0
    params = {"means": means, "quats": torch.randn(n, 4, generator=g),
              "scales": torch.log(0.03 + 0.05 * torch.rand(n, 3, generator=g)), "opacities": torch.zeros(n),
              "colors": torch.randn(n, 3, generator=g), "labels": labels}
    poses = np.array([[0.0, 0.0, 0.0], [0.2, -0.1, 0.15], [-0.1, 0.2, -0.2]])
    names = ["a", "b", "c"]
    rgb_g, frac_g, cover_g = SplatRenderer(params, names, size=96, backend="gsplat").render_target(poses, 1, grid=8)
    rgb_t, frac_t, cover_t = SplatRenderer(params, names, size=96, backend="torch").render_target(poses, 1, grid=8)
    d = (rgb_g.cpu().float() - rgb_t.float()).abs()
    print(f"score render: rgb mean {d.mean():.2f} max {d.max():.0f} levels; fractions {frac_g} vs {frac_t}")
    assert float(d.mean()) < 2.0 and frac_g.min() > 0.01
    np.testing.assert_allclose(frac_g, frac_t, atol=0.01)
    assert cover_g.shape == cover_t.shape == (3, 2, 8, 8) and float(cover_g.max()) > 0.5
    np.testing.assert_allclose(cover_g.cpu().numpy(), cover_t.numpy(), atol=0.05)


if __name__ == "__main__":  # the GPU machine may lack pytest
    test_gsplat_and_torch_rasterisers_agree()
    test_score_renders_agree_across_backends()
    print("gsplat agreement: passed")
