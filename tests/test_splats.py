"""The torch rasteriser (gradients vs finite differences, basic geometry) and CPU splat training on a scan."""

import os

import numpy as np
import pytest
import torch

from mobipi_pipeline.features.target_masks import coverage_grid
from mobipi_pipeline.scans.nerfstudio_format import read_scan
from mobipi_pipeline.scans.scan import capture_scan
from mobipi_pipeline.splats.model import get_rasterizer, gl_c2w_to_viewmat, render
from mobipi_pipeline.splats.rasterizer_torch import rasterization
from mobipi_pipeline.splats.trainer import heldout_indices, train_splat


def _tiny(dtype=torch.float64, n=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    means = torch.cat([torch.rand(n, 2, generator=g, dtype=dtype) - 0.5, 2 + torch.rand(n, 1, generator=g, dtype=dtype)], 1)
    quats = torch.randn(n, 4, generator=g, dtype=dtype)
    scales = 0.08 + 0.1 * torch.rand(n, 3, generator=g, dtype=dtype)
    op = 0.3 + 0.5 * torch.rand(n, generator=g, dtype=dtype)
    col = torch.rand(n, 3, generator=g, dtype=dtype)
    vm = torch.eye(4, dtype=dtype)[None]
    K = torch.tensor([[[14.0, 0, 8], [0, 14.0, 8], [0, 0, 1]]], dtype=dtype)
    return means, quats, scales, op, col, vm, K


def test_single_gaussian_lands_where_projected():
    means = torch.tensor([[0.3, -0.2, 4.0]])
    K = torch.tensor([[[50.0, 0, 32], [0, 50.0, 32], [0, 0, 1]]])
    out, alpha, meta = rasterization(means, torch.tensor([[1.0, 0, 0, 0]]), torch.full((1, 3), 0.05), torch.tensor([0.9]),
                                     torch.tensor([[1.0, 0.0, 0.0]]), torch.eye(4)[None], K, 64, 64, render_mode="RGB+ED")
    u, v = 50 * 0.3 / 4 + 32, 50 * -0.2 / 4 + 32
    np.testing.assert_allclose(meta["means2d"][0, 0].detach().numpy(), [u, v], atol=1e-5)
    peak = np.unravel_index(int(alpha[0, ..., 0].argmax()), (64, 64))
    assert abs(peak[1] + 0.5 - u) <= 1 and abs(peak[0] + 0.5 - v) <= 1
    assert abs(float(out[0, peak[0], peak[1], 3]) - 4.0) < 1e-4  # expected depth = z
    assert float(out[0, peak[0], peak[1], 0]) > 0.8 and float(out[0, peak[0], peak[1], 1]) < 1e-6
    assert meta["radii"].shape == (1, 1, 2) and int(meta["radii"][0, 0, 0]) >= 1


def test_the_clamp_before_exp_changes_no_value_or_gradient(monkeypatch):
    """exp's argument is clamped at POWER_MIN (the CPU's exp is slow below about -88): the dense path's renders and
    gradients are bit for bit those of no clamp, on Gaussians from tiny to a frame's width, opaque to faint (the
    compiled path, with the same clamp, is checked against the dense one below)."""
    import mobipi_pipeline.splats.rasterizer_torch as rt

    g = torch.Generator().manual_seed(3)
    n = 300
    means = torch.cat([torch.rand(n, 2, generator=g) * 2 - 1, 1.5 + 2 * torch.rand(n, 1, generator=g)], 1)
    quats = torch.randn(n, 4, generator=g)
    scales = torch.exp(torch.empty(n, 3).uniform_(-6, -1, generator=g))
    op = torch.rand(n, generator=g) * 0.999
    col = torch.rand(n, 4, generator=g)
    vm, K = torch.eye(4)[None], torch.tensor([[[40.0, 0, 24], [0, 40.0, 24], [0, 0, 1]]])

    def run():
        params = [t.clone().requires_grad_(True) for t in (means, quats, scales, op, col)]
        out, alpha, _ = rt.rasterization(*params, vm, K, 48, 48, render_mode="RGB+ED", backgrounds=torch.ones(1, 4),
                                         compositing="dense")
        (out.square().sum() + alpha.sum()).backward()
        return [out.detach(), alpha.detach()] + [p.grad for p in params]

    clamped = run()
    assert rt.POWER_MIN > -88  # (where the slow path starts: the clamp is there to stay above it)
    monkeypatch.setattr(rt, "POWER_MIN", -float("inf"))
    for a, b in zip(clamped, run()):
        assert torch.equal(a, b)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_the_compiled_cpu_path_gives_the_dense_values_and_gradients(dtype):
    """The CPU's compiled projection and compositing (project_cpu, composite_cpu) against the torch ops (the
    projection's, then the dense per-tile tensors) with autograd, on
    Gaussians from sub-pixel to a quarter of the frame, faint to saturated (alpha clamped at 0.99), two cameras,
    colour + label channels + expected depth over a background, every output's gradient reaching the means,
    rotations, scales, opacities and features; and the screen-space means' gradient densification reads."""
    g = torch.Generator().manual_seed(7)
    n = 600
    means = torch.cat([torch.rand(n, 2, generator=g) * 2 - 1, 1.5 + 2 * torch.rand(n, 1, generator=g)], 1)
    quats = torch.randn(n, 4, generator=g)
    scales = torch.exp(torch.empty(n, 3).uniform_(-6, -1.5, generator=g))
    op = torch.cat([torch.rand(n - 50, generator=g), torch.ones(50)])  # the last 50 saturate where they peak
    col = torch.rand(n, 5, generator=g)
    vm = torch.eye(4).repeat(2, 1, 1)
    vm[1, :3, 3] = torch.tensor([0.15, -0.1, 0.2])
    K = torch.tensor([[40.0, 0, 26], [0, 40.0, 21], [0, 0, 1]]).expand(2, 3, 3)  # 52 x 40: partial tiles
    weights = torch.rand(2, 40, 52, 6, generator=g, dtype=dtype)

    def run(compositing):
        params = [t.to(dtype).clone().requires_grad_(True) for t in (means, quats, scales, op, col)]
        out, alpha, meta = rasterization(*params, vm.to(dtype), K.to(dtype), 52, 40, render_mode="RGB+ED",
                                         backgrounds=torch.full((2, 5), 0.3, dtype=dtype), compositing=compositing)
        meta["means2d"].retain_grad()
        ((out * weights).sum() + (alpha * weights[..., :1]).sum()).backward()
        return [out.detach(), alpha.detach()] + [p.grad for p in params] + [meta["means2d"].grad]

    tol = 1e-10 if dtype == torch.float64 else 2e-4
    dense, compiled = run("dense"), run("compiled")
    assert float((dense[1] > 0.5).float().mean()) > 0.2  # the frames are not empty
    for name, a, b in zip(["render", "alpha", "means", "quats", "scales", "opacities", "colours", "means2d"],
                          dense, compiled):
        scale = float(a.abs().max())
        assert scale > 0, name
        assert float((a - b).abs().max()) <= tol * max(1.0, scale), (name, float((a - b).abs().max()), scale)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32], ids=["float64", "float32"])
def test_the_compiled_projection_gives_the_torch_values_and_gradients(dtype):
    """project_cpu against the torch projection (rasterizer_torch.screen_space) with autograd: Gaussians in front
    of a rotated camera, beside it beyond gsplat's frustum clamp (x / z past 1.3 half-widths) and behind it;
    screen means, conics, depths, radii and the kept mask, and the gradients of the first three (random weights)
    reaching the means, rotations and scales."""
    from mobipi_pipeline.splats.project_cpu import project
    from mobipi_pipeline.splats.rasterizer_torch import screen_space

    g = torch.Generator().manual_seed(3)
    n = 3000
    means = ((torch.rand(n, 3, generator=g, dtype=torch.float64) - 0.5) * torch.tensor([8.0, 6.0, 6.0], dtype=torch.float64)
             + torch.tensor([0.0, 0.0, 2.0], dtype=torch.float64)).to(dtype)
    quats = torch.randn(n, 4, generator=g, dtype=torch.float64).to(dtype)
    scales = (torch.rand(n, 3, generator=g, dtype=torch.float64) * 0.2 + 0.005).to(dtype)
    a = 0.3
    vm = torch.eye(4, dtype=dtype)
    vm[:3, :3] = torch.tensor([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]], dtype=dtype)
    vm[:3, 3] = torch.tensor([0.1, -0.2, 0.5], dtype=dtype)
    K = torch.tensor([[60.0, 0, 32], [0, 55, 30], [0, 0, 1]], dtype=dtype)
    weights = [torch.randn(s, generator=g, dtype=torch.float64).to(dtype) for s in ((n, 2), (n, 3), (n,))]

    def run(fn):
        params = [t.clone().requires_grad_(True) for t in (means, quats, scales)]
        out = fn(*params, vm, K, 64, 60)
        sum((o * w).sum() for o, w in zip(out[:3], weights)).backward()
        return out, [p.grad for p in params]

    (ref, ref_grads), (got, got_grads) = run(screen_space), run(project)
    z = (means @ vm[:3, :3].T + vm[:3, 3])[:, 2]
    x_over_z = (means @ vm[:3, :3].T + vm[:3, 3])[:, 0] / z
    assert int((z < 0.01).sum()) > 300 and int(((x_over_z.abs() > 1.3 * 32 / 60) & (z > 0.01)).sum()) > 300
    assert 300 < int(ref[4].sum()) < n  # some kept, some not
    assert torch.equal(ref[4], got[4]) and torch.equal(ref[3], got[3])
    tol = 1e-12 if dtype == torch.float64 else 2e-5
    for name, a_, b_ in zip(["means2d", "conics", "depths", "d means", "d quats", "d scales"],
                            [*ref[:3], *ref_grads], [*got[:3], *got_grads]):
        scale = float(a_.detach().abs().max())
        assert scale > 0, name
        assert float((a_ - b_).detach().abs().max()) <= tol * scale, (name, float((a_ - b_).abs().max()), scale)


def test_the_compiled_kernels_leave_torchs_thread_count_as_it_was():
    """numba's OpenMP layer sets the process's OpenMP thread count to every core when it starts; torch's own
    (here 1, as a suite worker or a pool worker has it) must be the same after a render (a fresh process: the
    layer starts on its first kernel)."""
    import subprocess
    import sys

    code = ("import torch; torch.set_num_threads(1); import numba; "
            "from mobipi_pipeline.splats.rasterizer_torch import rasterization; "
            "p = [torch.tensor([[0.0, 0, 2]]), torch.tensor([[1.0, 0, 0, 0]]), torch.full((1, 3), 0.1), "
            "torch.tensor([0.5]), torch.ones(1, 3)]; "
            "out, _, _ = rasterization(*p, torch.eye(4)[None], torch.tensor([[[20.0, 0, 8], [0, 20, 8], [0, 0, 1]]]), "
            "16, 16, compositing='compiled'); "
            "print(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS, float(out.sum()) > 0)")
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")}
    env["NUMBA_NUM_THREADS"] = "2"  # (the layer starts with 2 threads even on a 1-core machine)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["1", "2", "True"], out.stdout


def test_gradients_match_finite_differences():
    means, quats, scales, op, col, vm, K = _tiny()
    params = [means, quats, scales, op, col]
    for p in params:
        p.requires_grad_(True)
    w = torch.rand(1, 16, 16, 4, generator=torch.Generator().manual_seed(1), dtype=torch.float64)

    def f():
        out, _, _ = rasterization(means, quats, scales, op, col, vm, K, 16, 16, render_mode="RGB+ED",
                                  backgrounds=torch.ones(1, 3, dtype=torch.float64))
        return (out * w).sum()

    f().backward()
    eps = 1e-6
    for p in params:
        g = p.grad.clone()
        flat = p.data.view(-1)
        for k in range(0, flat.numel(), max(flat.numel() // 7, 1)):
            old = float(flat[k])
            flat[k] = old + eps
            up = float(f())
            flat[k] = old - eps
            down = float(f())
            flat[k] = old
            fd = (up - down) / (2 * eps)
            assert abs(fd - float(g.view(-1)[k])) <= 1e-4 * max(1.0, abs(fd)), (p.shape, k, fd, float(g.view(-1)[k]))


def test_backend_choice_without_cuda():
    fn, name = get_rasterizer("auto")
    if not torch.cuda.is_available():
        assert name == "torch" and fn is rasterization
    with pytest.raises(ValueError):
        get_rasterizer("vulkan")


@pytest.fixture(scope="module")
def trained(scenes, tmp_path_factory):
    root = tmp_path_factory.mktemp("splat")
    capture_scan(scenes("train-0"), root / "scan", positions=8, size=48, seed=0)
    scan = read_scan(root / "scan")
    pts = dict(np.load(root / "scan" / "points.npz"))
    sub = np.random.default_rng(0).choice(len(pts["xyz"]), min(4000, len(pts["xyz"])), replace=False)
    pts = {k: v[sub] for k, v in pts.items()}
    res = train_splat(scan, pts, steps=300, seed=0, backend="torch", densify=False)
    return scan, res, root


def test_training_beats_initialisation(trained):
    scan, res, _ = trained
    assert res.backend == "torch" and res.steps == 300
    assert res.heldout["psnr"] > res.init_heldout["psnr"] + 1.0, (res.init_heldout, res.heldout)
    assert res.heldout["depth_l1_m"] < res.init_heldout["depth_l1_m"]
    assert res.history[-1]["loss"] < res.history[0]["loss"]


def test_rendered_depth_and_labels_match_the_simulator(trained, scenes):
    scan, res, root = trained
    spec = scenes("train-0")
    rasterize, _ = get_rasterizer("torch")
    vm = torch.tensor(gl_c2w_to_viewmat(scan.c2w), dtype=torch.float32)
    Ks = torch.tensor(np.repeat(scan.K[None], len(scan), 0), dtype=torch.float32)
    w, h = scan.size
    errs, hits, total = [], 0, 0
    target = scan.label_names.index(spec.targets["turn_on_stove"])
    with torch.no_grad():
        for i in range(len(scan)):
            _, d, lp, a, _ = render(res.params, vm[i:i + 1], Ks[i:i + 1], w, h, rasterize)
            gt = scan.depth(i)
            well = (a[0].numpy() > 0.95) & (gt > 0)
            errs.append(np.abs(d[0].numpy() - gt)[well])
            lab = scan.labels(i)
            sel = lab == target
            hits += int((lp[0].argmax(-1).numpy() == target)[sel].sum())
            total += int(sel.sum())
    err = np.concatenate(errs)
    assert len(err) > 500
    assert np.median(err) < 0.10, np.median(err)  # stated tolerance: median 10 cm where the splat is opaque
    assert total > 20 and hits / total > 0.7, (hits, total)


def test_ply_export_is_standard_3dgs_and_reads_back(trained, tmp_path):
    """The .ply of a trained splat: the reference 3DGS fields in their order (SH to degree 3, f_rest zero), the
    label channel as one extra property with its names in a header comment; read back, the same Gaussians,
    the same labels and the same renders."""
    import torch

    from mobipi_pipeline.splats.model import load_splat
    from mobipi_pipeline.splats.ply import write_ply

    scan, res, _ = trained
    write_ply(res.params, tmp_path / "s.ply", scan.label_names, background=0.25)
    head = (tmp_path / "s.ply").read_bytes()[:4000].split(b"end_header\n")[0].decode()
    names = [ln.split()[-1] for ln in head.splitlines() if ln.startswith("property")]
    assert names == (["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
                     + [f"f_rest_{i}" for i in range(45)]
                     + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3", "label"])
    assert f"element vertex {res.n_gaussians}" in head and "format binary_little_endian 1.0" in head
    assert (tmp_path / "s.ply").stat().st_size == len(head) + len("end_header\n") + res.n_gaussians * 63 * 4
    params, meta = load_splat(tmp_path / "s.ply")
    assert meta["labels"] == list(scan.label_names) and meta["background"] == 0.25 and meta["sh_degree"] == 3
    src = {k: v.detach() for k, v in res.params.items()}
    for k in ("means", "scales", "opacities"):
        torch.testing.assert_close(params[k], src[k], rtol=0, atol=0)
    torch.testing.assert_close(params["quats"], src["quats"] / src["quats"].norm(dim=1, keepdim=True))
    torch.testing.assert_close(torch.sigmoid(params["colors"]), torch.sigmoid(src["colors"]), rtol=0, atol=1e-6)
    assert torch.equal(params["labels"].argmax(1), src["labels"].argmax(1))
    rasterize, _ = get_rasterizer("torch")
    vm = torch.tensor(gl_c2w_to_viewmat(scan.c2w[:1]), dtype=torch.float32)
    K = torch.tensor(scan.K[None], dtype=torch.float32)
    w, h = scan.size
    with torch.no_grad():
        a = render(src, vm, K, w, h, rasterize)
        b = render(params, vm, K, w, h, rasterize)
    torch.testing.assert_close(b[0], a[0], rtol=0, atol=1e-5)
    # the label channel travels as each Gaussian's argmax: the blended label maps agree but at a few edges
    assert (b[2].argmax(-1) == a[2].argmax(-1)).float().mean() > 0.9


def _foreign_ply(path, n=50, degree=1, nan=0, fields=None, fmt="binary_little_endian"):
    """A .ply as the reference 3DGS code writes one: float32, no normals here, f_rest to ``degree``."""
    rng = np.random.default_rng(0)
    rest = {0: 0, 1: 9, 2: 24, 3: 45}[degree]
    names = fields or (["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2"] + [f"f_rest_{i}" for i in range(rest)]
                       + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])
    data = rng.normal(0, 0.3, (n, len(names))).astype("<f4")
    data[:, :3] = rng.uniform([0.5, 0.5, 0.2], [2.5, 2.5, 1.5], (n, 3))
    data[:nan, 0] = np.nan
    head = f"ply\nformat {fmt} 1.0\nelement vertex {n}\n" + "".join(f"property float {m}\n" for m in names)
    path.write_bytes((head + "end_header\n").encode() + data.tobytes())
    return path, data, names


def test_a_foreign_3dgs_ply_reads_without_labels_and_bad_ones_are_named(tmp_path, scenes):
    import torch

    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.splats.model import load_splat
    from mobipi_pipeline.splats.ply import SH_C0, check_frame

    path, data, names = _foreign_ply(tmp_path / "ref.ply", degree=1)
    params, meta = load_splat(path)
    assert meta["labels"] == [] and meta["sh_degree"] == 1 and params["labels"].shape == (50, 0)
    np.testing.assert_array_equal(params["means"].numpy(), data[:, :3])
    rgb = np.clip(0.5 + SH_C0 * data[:, 3:6].astype(np.float64), 1e-6, 1 - 1e-6)
    np.testing.assert_allclose(torch.sigmoid(params["colors"]).numpy(), rgb, atol=1e-6)
    np.testing.assert_allclose(params["quats"].norm(dim=1).numpy(), 1, atol=1e-6)
    check_frame(params, scenes("test-0"), path)  # inside the room
    shifted = {**params, "means": params["means"] + torch.tensor([40.0, 0, 0])}
    with pytest.raises(InputError, match=r"ref.ply: 0% of its Gaussians lie in scene test-0's room .* not in the "
                                         r"scan's world frame"):
        check_frame(shifted, scenes("test-0"), path)
    bad = {
        "nan": (_foreign_ply(tmp_path / "nan.ply", nan=3)[0], r"nan.ply: 3 of 50 Gaussians have non-finite positions"),
        "fields": (_foreign_ply(tmp_path / "pts.ply", fields=["x", "y", "z", "red"])[0],
                   r"pts.ply: not a 3D Gaussian splat: no f_dc_0, f_dc_1, f_dc_2, opacity"),
        "ascii": (_foreign_ply(tmp_path / "asc.ply", fmt="ascii")[0], r"asc.ply: PLY format 'ascii'; this reads "
                                                                       r"binary_little_endian"),
        "rest": (_foreign_ply(tmp_path / "rest.ply", fields=["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "f_rest_0",
                                                             "opacity", "scale_0", "scale_1", "scale_2", "rot_0",
                                                             "rot_1", "rot_2", "rot_3"])[0],
                 r"rest.ply: 1 f_rest_\* properties; SH degrees 0-3 have 0, 9, 24 or 45"),
    }
    trunc = tmp_path / "trunc.ply"
    trunc.write_bytes(path.read_bytes()[:-40])
    bad["trunc"] = (trunc, r"trunc.ply: truncated")
    (tmp_path / "text.ply").write_text("not a ply")
    bad["text"] = (tmp_path / "text.ply", r"text.ply: not a PLY file")
    for p, msg in bad.values():
        with pytest.raises(InputError, match=msg):
            load_splat(p)


def test_a_reference_3dgs_ply_imports_with_labels_voted_from_the_scan(trained, tmp_path, reference_ply):
    """Another tool's splat of the scanned room (the trained one, written as the reference code writes it): each
    Gaussian's label voted from the scan's label images agrees with the label training gave it, and the imported
    splat renders the held-out views as well as the trained one; the same file moved out of the scan's frame is
    refused, naming it."""
    import json

    from mobipi_pipeline.errors import InputError
    from mobipi_pipeline.splats.import_ply import import_ply, surface_votes
    from mobipi_pipeline.splats.model import load_splat
    from mobipi_pipeline.splats.ply import write_ply

    scan, res, root = trained
    ply = reference_ply(res.params, tmp_path / "room.ply")
    meta = import_ply(ply, root / "scan", tmp_path / "imported", backend="torch")
    assert (meta["labels_from"], meta["sh_degree"], meta["gaussians"]) == ("scan vote", 3, res.n_gaussians)
    assert meta["on_surface"] > 0.8, meta["on_surface"]
    assert tuple(meta["background"]) == tuple(res.background)  # the scan's, as training took it
    assert abs(meta["heldout"]["psnr"] - res.heldout["psnr"]) < 0.05, (meta["heldout"], res.heldout)
    assert meta["heldout"]["label_accuracy"] > res.heldout["label_accuracy"] - 0.05, (meta["heldout"], res.heldout)
    params, saved = load_splat(tmp_path / "imported")
    assert saved["labels"] == scan.label_names and saved["source_sha256"] == meta["source_sha256"]
    _, seen = surface_votes(res.params["means"].detach().numpy().astype(np.float64), scan, 0)
    agree = (params["labels"].argmax(1) == res.params["labels"].detach().argmax(1)).numpy()
    assert agree[seen].mean() > 0.85, agree[seen].mean()
    assert json.loads((tmp_path / "imported" / "splat.json").read_text())["imported"] is True
    # the project's own export keeps its label channel
    write_ply(res.params, tmp_path / "own.ply", scan.label_names, background=res.background)
    assert import_ply(tmp_path / "own.ply", root / "scan", tmp_path / "own", backend="torch")["labels_from"] == "ply"
    moved = reference_ply(res.params, tmp_path / "moved.ply", shift=(0.0, 0.0, 2.5))
    with pytest.raises(InputError, match=r"moved.ply: \d+\.\d% of its Gaussians lie on a surface the scan .* not in "
                                         r"the scan's world frame"):
        import_ply(moved, root / "scan", tmp_path / "moved", backend="torch")


def test_heldout_split():
    assert heldout_indices(16) == [4, 13]
    assert heldout_indices(32) == [4, 13, 22, 31]  # cameras 0, 1, 2, 3 of positions 1, 3, 5, 7
    assert heldout_indices(4) == [3]


def test_score_render_of_the_target_channel_agrees_with_the_full_label_render(trained, scenes):
    """``SplatRenderer.render_target`` (RGB + the target's label channel only, as the score renders) against
    ``render`` (every label channel, argmax per pixel): same colours, visible fractions within 1 % of the image."""
    from mobipi_pipeline.score.renderers import SplatRenderer
    from mobipi_pipeline.sim.tasks import training_base_pose

    scan, res, _ = trained
    spec = scenes("train-0")
    target = scan.label_names.index(spec.targets["turn_on_stove"])
    r = SplatRenderer(res.params, scan.label_names, size=48, backend="torch")
    pose = training_base_pose(spec, "turn_on_stove")
    poses = pose + np.random.default_rng(0).normal(0, [0.2, 0.2, 0.3], (6, 3))
    rgb, labels = r.render(poses)
    rgb_t, frac, cover = r.render_target(poses, target, grid=6)
    assert rgb_t.shape == rgb.shape and frac.shape == (6,) and cover.shape == (6, 2, 6, 6)
    assert np.abs(rgb_t.numpy().astype(int) - rgb.astype(int)).max() <= 1
    frac_argmax = (labels == target).mean(axis=(2, 3)).max(1)
    assert frac_argmax[0] > 0.02  # the stove is in view from its training pose
    assert np.abs(frac - frac_argmax).max() < 0.01, (frac, frac_argmax)
    cover_argmax = coverage_grid(labels == target, 6).numpy()
    assert np.abs(cover.numpy() - cover_argmax).max() < 0.1


def test_ssim_by_separable_blur_is_the_11x11_window():
    """The training loss's SSIM (one separable blur of the five moments) against the 11 x 11 window convolved
    moment by moment: the same value and gradient, 1 for an image against itself, lower for a noisier one."""
    import torch.nn.functional as F

    from mobipi_pipeline.splats.metrics import _window, ssim

    def windowed(a, b):
        x, y = (t.reshape(-1, *t.shape[-3:]).permute(0, 3, 1, 2) for t in (a, b))
        w = _window(channels=3, dtype=x.dtype)
        mx, my = F.conv2d(x, w, padding=5, groups=3), F.conv2d(y, w, padding=5, groups=3)
        sxx = F.conv2d(x * x, w, padding=5, groups=3) - mx**2
        syy = F.conv2d(y * y, w, padding=5, groups=3) - my**2
        sxy = F.conv2d(x * y, w, padding=5, groups=3) - mx * my
        c1, c2 = 0.01**2, 0.03**2
        return (((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx**2 + my**2 + c1) * (sxx + syy + c2))).mean()

    g = torch.Generator().manual_seed(0)
    a = torch.rand(2, 40, 56, 3, generator=g, dtype=torch.float64)
    b = (a + 0.1 * torch.randn(a.shape, generator=g, dtype=torch.float64)).clamp(0, 1)
    grads = []
    for f in (ssim, windowed):
        x = a.clone().requires_grad_(True)
        v = f(x, b)
        v.backward()
        grads.append((float(v), x.grad))
    assert grads[0][0] == pytest.approx(grads[1][0], abs=1e-12)
    torch.testing.assert_close(grads[0][1], grads[1][1], rtol=1e-9, atol=1e-12)
    assert float(ssim(a, a)) == pytest.approx(1.0, abs=1e-12)
    worse = (a + 0.3 * torch.randn(a.shape, generator=g, dtype=torch.float64)).clamp(0, 1)
    assert float(ssim(a, worse)) < grads[0][0] < 1.0
